//! Tensor helpers with the reference's exact arithmetic (vision3d `ops`): pairwise distances,
//! rigid transforms, projection and back-projection. Pixels are `(h, w)` = (row, column) here,
//! as in the reference; the flat pixel index is `h * W + w`.

use tch::{Kind, Tensor};

/// vision3d `pairwise_distance(x, y)` (non-strict, squared): `clamp(|x|^2 - 2 x.y + |y|^2, 0)`.
/// `x (N, C)`, `y (M, C)` -> `(N, M)`.
pub fn pairwise_sq_distance(x: &Tensor, y: &Tensor) -> Tensor {
    let xy = x.matmul(&y.transpose(-1, -2));
    let x2 = x
        .pow_tensor_scalar(2)
        .sum_dim_intlist(-1, false, None)
        .unsqueeze(-1);
    let y2 = y
        .pow_tensor_scalar(2)
        .sum_dim_intlist(-1, false, None)
        .unsqueeze(-2);
    (x2 - xy * 2.0 + y2).clamp_min(0.0)
}

/// vision3d `pairwise_distance(x, y, normalized=True)` for unit rows: `clamp(2 - 2 x.y, 0)`
/// (squared). `(N, C)`, `(M, C)` -> `(N, M)`.
pub fn pairwise_sq_distance_unit(x: &Tensor, y: &Tensor) -> Tensor {
    let xy = x.matmul(&y.transpose(-1, -2));
    (-(xy * 2.0) + 2.0).clamp_min(0.0)
}

/// vision3d `pairwise_distance(x, y, squared=False, strict=True)`: exact `|x_i - y_j|`.
/// `(N, C)`, `(M, C)` -> `(N, M)`.
pub fn pairwise_distance_strict(x: &Tensor, y: &Tensor) -> Tensor {
    (x.unsqueeze(-2) - y.unsqueeze(-3)).linalg_norm(2.0, [-1i64].as_slice(), false, None::<Kind>)
}

/// vision3d `apply_transform` for a `(4, 4)` transform: `points R^T + t`. `(N, 3)` -> `(N, 3)`.
pub fn apply_transform(points: &Tensor, transform: &Tensor) -> Tensor {
    let rotation = transform.narrow(0, 0, 3).narrow(1, 0, 3);
    let translation = transform.narrow(0, 0, 3).select(1, 3).unsqueeze(0); // (1, 3)
    points.reshape([-1, 3]).matmul(&rotation.transpose(-1, -2)) + translation
}

/// vision3d `render(points, K, T, rounding=False)`: the `(h, w)` pixel of every point,
/// `w = fx x / max(z, 1e-8) + cx`, `h = fy y / max(z, 1e-8) + cy` in the camera frame `T p`.
/// `points (N, 3)`, `intrinsics (3, 3)`, `transform (4, 4)` -> `(N, 2)` float.
pub fn render(points: &Tensor, intrinsics: &Tensor, transform: &Tensor) -> Tensor {
    let cam = apply_transform(points, transform);
    let (x, y, z) = (cam.select(-1, 0), cam.select(-1, 1), cam.select(-1, 2));
    let k = |r: i64, c: i64| intrinsics.select(-2, r).select(-1, c).unsqueeze(-1);
    let z = z.clamp_min(1e-8);
    let w = k(0, 0) * x / &z + k(0, 2);
    let h = k(1, 1) * y / &z + k(1, 2);
    Tensor::stack(&[h, w], -1)
}

/// vision3d `back_project(depth, K, depth_limit, transposed=True, return_mask=True)` for one
/// image: depth in mm `(H, W)` -> camera points `(H * W, 3)` (m, 0 where invalid) and validity
/// `(H * W)` bool (depth in (0, depth_limit_m]).
pub fn back_project(
    depth_mm: &Tensor,
    intrinsics: &Tensor,
    depth_limit_m: f64,
) -> (Tensor, Tensor) {
    let size = depth_mm.size();
    let (h, w) = (size[0], size[1]);
    let coords = Tensor::arange(h * w, (Kind::Int64, depth_mm.device())).view([h, w]);
    let u = coords.remainder(w);
    let v = coords.divide_scalar_mode(w, "floor");
    let z = depth_mm / 1000.0;
    let z = z.masked_fill(&z.gt(depth_limit_m), 0.0);
    let k = |r: i64, c: i64| intrinsics.narrow(-2, r, 1).narrow(-1, c, 1);
    let x = (u - k(0, 2)) * &z / k(0, 0);
    let y = (v - k(1, 2)) * &z / k(1, 1);
    let mask = z.gt(0.0).view([-1]);
    (Tensor::stack(&[x, y, z], -1).view([-1, 3]), mask)
}

/// vision3d `create_meshgrid(H, W)` as float: `(H * W, 2)` rows `(h, w)`, row-major.
pub fn pixel_grid(h: i64, w: i64, device: tch::Device) -> Tensor {
    let hs = Tensor::arange(h, (Kind::Int64, device));
    let ws = Tensor::arange(w, (Kind::Int64, device));
    Tensor::cartesian_prod(&[hs, ws]).to_kind(Kind::Float)
}
