//! Rigid KPConv with linear influence (vision3d `KPConv`, `KPConvBlock`, `KPResidualBlock`) and
//! the two pack-mode helpers of the point backbone (local max-pool, k-NN interpolation).
//!
//! Conventions: point features are packed `(N, C)`; a neighbour table is `(M, H)` int64 with pad
//! index `N` (the number of support points), as glass-geometry's
//! [`NeighbourTable`](glass_geometry::pyramid::NeighbourTable) builds it.

use tch::nn::Path;
use tch::{Kind, Tensor};

use super::gather_rows;
use super::init::{self, fan_in_uniform};
use super::leaky_relu_owned;
use super::linear::UnaryBlock;
use super::norm::GroupNorm;
use crate::error::Result;

/// Where the pad row of the support points sits: far enough that no kernel point reaches it.
const SHADOW_POINT: f64 = 1e6;

/// Rigid KPConv: `out_m = (1 / n_m) * sum_k sum_j w_kj f_j W_k + b`, with influence
/// `w_kj = max(0, 1 - |(x_j - q_m) - k_k| / sigma)` and `n_m` the number of neighbours whose
/// feature row-sum is positive (at least 1) — the reference's density normalisation, which counts
/// only "positive" neighbours, not all real ones.
#[derive(Debug)]
pub struct KpConv {
    /// `(K, C_in, C_out)`.
    weights: Tensor,
    /// `(C_out)`.
    bias: Tensor,
    /// `(K, 3)` kernel point offsets in m (a buffer, not trained; stored in checkpoints).
    kernel_points: Tensor,
    sigma: f64,
}

impl KpConv {
    /// Weights `weights`, `bias` and the buffer `kernel_points` under `p`. The kernel points are
    /// a fresh disposition ([`kernel_disposition`]) drawn from torch's seeded generator; a
    /// checkpoint overwrites them.
    pub fn new(
        p: &Path,
        in_dim: i64,
        out_dim: i64,
        kernel_size: i64,
        radius: f64,
        sigma: f64,
    ) -> Self {
        // PyTorch's fan-in of a (K, C_in, C_out) tensor is C_in * C_out.
        let fan_in = in_dim * out_dim;
        let weights = fan_in_uniform(p, "weights", &[kernel_size, in_dim, out_dim], fan_in);
        let bias = fan_in_uniform(p, "bias", &[out_dim], fan_in);
        let points = kernel_disposition(kernel_size, radius, p.device());
        let kernel_points = p.add("kernel_points", points, false);
        Self {
            weights,
            bias,
            kernel_points,
            sigma,
        }
    }

    /// `q_points (M, 3)`, `s_points (N, 3)`, `s_feats (N, C_in)`, `neighbours (M, H)` (pad `N`)
    /// -> `(M, C_out)`.
    pub fn forward(
        &self,
        q_points: &Tensor,
        s_points: &Tensor,
        s_feats: &Tensor,
        neighbours: &Tensor,
    ) -> Tensor {
        let influence = self.influence(q_points, s_points, neighbours); // (M, K, H)
        let pad_feat = s_feats.narrow(0, 0, 1).zeros_like();
        let padded_feats = Tensor::cat(&[s_feats, &pad_feat], 0); // (N + 1, C)
        let neighbour_feats = gather_rows(&padded_feats, neighbours); // (M, H, C)
        let weighted = influence.matmul(&neighbour_feats); // (M, K, C)
        let (m, k, c) = (weighted.size()[0], weighted.size()[1], weighted.size()[2]);
        let out = weighted
            .reshape([m, k * c])
            .matmul(&self.weights.reshape([k * c, -1])); // (M, C_out)

        // Density normalisation by the neighbours with a positive feature sum (a count: no
        // gradient; the row sums are gathered instead of summing the gathered rows).
        let count = tch::no_grad(|| {
            let sums = s_feats.sum_dim_intlist(-1, false, None);
            let padded = Tensor::cat(&[&sums, &sums.narrow(0, 0, 1).zeros_like()], 0);
            let count =
                gather_rows(&padded, neighbours)
                    .gt(0.0)
                    .sum_dim_intlist(-1, false, Kind::Int64); // (M,)
            count.clamp_min(1)
        });
        out / count.unsqueeze(1) + &self.bias
    }

    /// The linear influence `max(0, 1 - |(x_j - q_m) - k_k| / sigma)`, `(M, K, H)`. Point
    /// coordinates and kernel points carry no gradient. On the CPU it is one loop over the
    /// table ([`influence_cpu`]); elsewhere tensor ops, with the squared distance expanded as
    /// `|o|^2 - 2 o.k + |k|^2` (one matrix product instead of an `(M, H, K, 3)` difference
    /// tensor; equal to ~1e-6).
    fn influence(&self, q_points: &Tensor, s_points: &Tensor, neighbours: &Tensor) -> Tensor {
        let kernel = self.kernel_points.detach(); // (K, 3)
        if q_points.device() == tch::Device::Cpu {
            influence_cpu(q_points, s_points, neighbours, &kernel, self.sigma)
        } else {
            influence_ops(q_points, s_points, neighbours, &kernel, self.sigma)
        }
    }
}

/// [`KpConv`]'s influence in tensor ops (any device), `(M, K, H)` (a transposed view).
fn influence_ops(
    q_points: &Tensor,
    s_points: &Tensor,
    neighbours: &Tensor,
    kernel: &Tensor,
    sigma: f64,
) -> Tensor {
    {
        let pad_point = s_points.narrow(0, 0, 1).zeros_like() + SHADOW_POINT;
        let padded_points = Tensor::cat(&[s_points, &pad_point], 0); // (N + 1, 3)
        let offsets = gather_rows(&padded_points, neighbours) - q_points.unsqueeze(1); // (M, H, 3)
        let (m, h) = (offsets.size()[0], offsets.size()[1]);
        let kernel_sq = (kernel * kernel).sum_dim_intlist(1, false, None); // (K)
        let offsets_sq = (&offsets * &offsets).sum_dim_intlist(2, true, None); // (M, H, 1)
        let mut influence = offsets
            .view([m * h, 3])
            .matmul(&kernel.transpose(0, 1))
            .view([m, h, -1]); // (M, H, K): o . k
        let _ = influence.g_mul_scalar_(-2.0);
        let _ = influence.g_add_(&offsets_sq);
        let _ = influence.g_add_(&kernel_sq);
        let _ = influence.clamp_min_(0.0).sqrt_(); // |o - k|
        let _ = influence.g_mul_scalar_(-1.0 / sigma);
        let _ = influence.g_add_scalar_(1.0);
        let _ = influence.clamp_min_(0.0);
        influence.transpose(1, 2)
    }
}

/// [`KpConv`]'s influence on the CPU: `(M, K, H)` contiguous, the layout its batched product
/// reads, in one pass over the neighbour table (the exact distance, as the reference computes
/// it; pads, beyond every kernel point's reach, get 0), instead of the eight passes of the tensor
/// ops over the `(M, H, K)` tensor.
fn influence_cpu(
    q_points: &Tensor,
    s_points: &Tensor,
    neighbours: &Tensor,
    kernel: &Tensor,
    sigma: f64,
) -> Tensor {
    let host = |t: &Tensor, kind: Kind| t.to_kind(kind).contiguous();
    let (q, s, nb, kp) = (
        host(q_points, Kind::Float),
        host(s_points, Kind::Float),
        host(neighbours, Kind::Int64),
        host(kernel, Kind::Float),
    );
    let (m, h) = (nb.size()[0] as usize, nb.size()[1] as usize);
    let (n, k) = (s.size()[0] as usize, kp.size()[0] as usize);
    // SAFETY: the four tensors are contiguous CPU tensors of the kinds just set, with the
    // element counts given; they live until the end of this function and nothing writes them.
    let (q, s, nb, kp) = unsafe {
        (
            std::slice::from_raw_parts(q.data_ptr() as *const f32, m * 3),
            std::slice::from_raw_parts(s.data_ptr() as *const f32, n * 3),
            std::slice::from_raw_parts(nb.data_ptr() as *const i64, m * h),
            std::slice::from_raw_parts(kp.data_ptr() as *const f32, k * 3),
        )
    };
    // Kernel points as structure-of-arrays in lanes of 16, so that the distance of one
    // neighbour to every kernel point is a vectorised loop.
    const LANES: usize = 16;
    let chunks = k.div_ceil(LANES);
    let mut kernel_soa = vec![[[f32::INFINITY; LANES]; 3]; chunks];
    for (ki, kk) in kp.chunks_exact(3).enumerate() {
        for d in 0..3 {
            kernel_soa[ki / LANES][d][ki % LANES] = kk[d];
        }
    }
    let mut out = vec![0f32; m * k * h];
    let sigma = sigma as f32;
    for mi in 0..m {
        let qm = &q[mi * 3..mi * 3 + 3];
        let block = &mut out[mi * k * h..(mi + 1) * k * h];
        for (col, &j) in nb[mi * h..(mi + 1) * h].iter().enumerate() {
            // The pad (index n): the shadow point is beyond every kernel point's reach.
            let Some(sj) = usize::try_from(j)
                .ok()
                .filter(|&j| j < n)
                .map(|j| &s[j * 3..j * 3 + 3])
            else {
                continue;
            };
            let o = [sj[0] - qm[0], sj[1] - qm[1], sj[2] - qm[2]];
            for (chunk, lanes) in kernel_soa.iter().enumerate() {
                let mut w = [0f32; LANES];
                for l in 0..LANES {
                    let (dx, dy, dz) = (o[0] - lanes[0][l], o[1] - lanes[1][l], o[2] - lanes[2][l]);
                    w[l] = (1.0 - (dx * dx + dy * dy + dz * dz).sqrt() / sigma).max(0.0);
                }
                let base = chunk * LANES;
                for (l, &wl) in w.iter().enumerate().take(k - base) {
                    block[(base + l) * h + col] = wl;
                }
            }
        }
    }
    Tensor::from_slice(&out).view([m as i64, k as i64, h as i64])
}

/// The reference's 15-point disposition with a centre point (vision3d's
/// `k_015_center_3D.ply`, unit ball): recovered from the 11 KPConv layers of the matr-small
/// fixture by `scripts/fixtures/recover_kernel_disposition.py` (the layers aligned by rotations
/// about z and averaged, which leaves their N(0, 0.01) jitter at 0.003; the centre set to 0 and
/// the shell points projected onto the disposition's 0.66 sphere).
pub const REFERENCE_DISPOSITION_15: [[f64; 3]; 15] = [
    [0.000000, 0.000000, 0.000000],
    [0.352348, -0.545540, 0.117630],
    [0.330339, 0.258703, -0.509460],
    [0.442203, 0.477426, 0.110095],
    [-0.249985, 0.183863, -0.582496],
    [-0.525014, -0.251424, -0.311040],
    [0.630499, -0.109756, -0.161320],
    [0.456794, 0.007909, 0.476316],
    [-0.039406, -0.277873, 0.597356],
    [-0.114496, 0.404262, 0.508982],
    [-0.557448, 0.353123, -0.012483],
    [0.113510, -0.397237, -0.514702],
    [-0.549189, -0.109964, 0.349141],
    [-0.067928, 0.644005, -0.127452],
    [-0.229289, -0.617233, 0.045272],
];

/// A KPConv disposition of `kernel_size` points in a ball of `radius` (m), placed as the
/// reference's `load_kernels` places them: its disposition file (for the 2D3D-MATR kernel of 15
/// points, [`REFERENCE_DISPOSITION_15`]; for other sizes, for which the reference would optimise
/// a new file, the centre and `kernel_size - 1` points on a Fibonacci sphere of radius 0.66),
/// jittered by N(0, 0.01), turned by a random rotation about z and scaled by `radius`. Draws
/// from the seeded initialisation generator ([`super::init`]).
pub fn kernel_disposition(kernel_size: i64, radius: f64, device: tch::Device) -> Tensor {
    let unit: Vec<[f64; 3]> = if kernel_size == 15 {
        REFERENCE_DISPOSITION_15.to_vec()
    } else {
        fibonacci_disposition(kernel_size.max(0) as usize)
    };
    let theta = f64::from(init::uniform(1, 0.0, 2.0 * std::f64::consts::PI)[0]);
    let (s, c) = theta.sin_cos();
    let noise = init::standard_normal(unit.len() * 3);
    let mut coords = Vec::with_capacity(unit.len() * 3);
    for (i, point) in unit.iter().enumerate() {
        let [x, y, z] = std::array::from_fn(|d| point[d] + 0.01 * f64::from(noise[i * 3 + d]));
        // Row vector times the reference's R = [[c, -s, 0], [s, c, 0], [0, 0, 1]].
        for v in [x * c + y * s, -x * s + y * c, z] {
            coords.push((v * radius) as f32);
        }
    }
    Tensor::from_slice(&coords)
        .view([unit.len() as i64, 3])
        .to_device(device)
}

/// The centre and `n - 1` points on a Fibonacci sphere of radius 0.66 (the shell of the
/// reference's optimised dispositions).
fn fibonacci_disposition(n: usize) -> Vec<[f64; 3]> {
    let n_shell = n.saturating_sub(1);
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    let mut unit = vec![[0f64; 3]];
    for i in 0..n_shell {
        let y = 1.0 - 2.0 * (i as f64 + 0.5) / n_shell as f64;
        let r = (1.0 - y * y).sqrt();
        let phi = golden * i as f64;
        unit.push([0.66 * r * phi.cos(), 0.66 * y, 0.66 * r * phi.sin()]);
    }
    unit.truncate(n);
    unit
}

/// vision3d `KPConvBlock`: KPConv (`conv`) - GroupNorm (`norm.norm`) - LeakyReLU(0.2).
#[derive(Debug)]
pub struct KpConvBlock {
    conv: KpConv,
    norm: GroupNorm,
}

impl KpConvBlock {
    /// `in -> out` at the given radius (kernel extent) and sigma (influence distance), m.
    pub fn new(
        p: &Path,
        in_dim: i64,
        out_dim: i64,
        kernel_size: i64,
        radius: f64,
        sigma: f64,
    ) -> Result<Self> {
        Ok(Self {
            conv: KpConv::new(&(p / "conv"), in_dim, out_dim, kernel_size, radius, sigma),
            norm: GroupNorm::new(&(p / "norm" / "norm"), out_dim)?,
        })
    }

    /// As [`KpConv::forward`].
    pub fn forward(&self, q: &Tensor, s: &Tensor, feats: &Tensor, neighbours: &Tensor) -> Tensor {
        let y = self.conv.forward(q, s, feats, neighbours);
        leaky_relu_owned(self.norm.forward_packed(&y))
    }
}

/// vision3d `KPResidualBlock` (bottleneck): `unary1` (in -> out/4) - `conv` KPConvBlock -
/// `unary2` (out/4 -> out, no activation); shortcut = local max-pool over the neighbour table
/// when strided, then `unary_shortcut` (in -> out, no activation) when the widths differ;
/// output LReLU(residual + shortcut).
#[derive(Debug)]
pub struct KpResidualBlock {
    unary1: UnaryBlock,
    conv: KpConvBlock,
    unary2: UnaryBlock,
    unary_shortcut: Option<UnaryBlock>,
    strided: bool,
}

/// Widths and geometry of one residual block.
#[derive(Debug, Clone, Copy)]
pub struct KpBlockSpec {
    /// Input width.
    pub in_dim: i64,
    /// Output width (the bottleneck is a quarter of it).
    pub out_dim: i64,
    /// Kernel points.
    pub kernel_size: i64,
    /// Kernel radius, m.
    pub radius: f64,
    /// Influence distance, m.
    pub sigma: f64,
    /// Queries are the next (coarser) stage, the table is a subsampling table.
    pub strided: bool,
}

impl KpResidualBlock {
    /// Weights under `p.unary1`, `p.conv`, `p.unary2`, `p.unary_shortcut`.
    pub fn new(p: &Path, spec: KpBlockSpec) -> Result<Self> {
        let mid = spec.out_dim / 4;
        let unary_shortcut = if spec.in_dim != spec.out_dim {
            Some(UnaryBlock::new(
                &(p / "unary_shortcut"),
                spec.in_dim,
                spec.out_dim,
                false,
            )?)
        } else {
            None
        };
        Ok(Self {
            unary1: UnaryBlock::new(&(p / "unary1"), spec.in_dim, mid, true)?,
            conv: KpConvBlock::new(
                &(p / "conv"),
                mid,
                mid,
                spec.kernel_size,
                spec.radius,
                spec.sigma,
            )?,
            unary2: UnaryBlock::new(&(p / "unary2"), mid, spec.out_dim, false)?,
            unary_shortcut,
            strided: spec.strided,
        })
    }

    /// `q (M, 3)`, `s (N, 3)`, `feats (N, in)`, `neighbours (M, H)` -> `(M, out)`.
    pub fn forward(&self, q: &Tensor, s: &Tensor, feats: &Tensor, neighbours: &Tensor) -> Tensor {
        let residual = self.unary1.forward(feats);
        let residual = self.conv.forward(q, s, &residual, neighbours);
        let residual = self.unary2.forward(&residual);
        let shortcut = if self.strided {
            local_max_pool(feats, neighbours)
        } else {
            feats.shallow_clone()
        };
        let shortcut = match &self.unary_shortcut {
            Some(unary) => unary.forward(&shortcut),
            None => shortcut,
        };
        leaky_relu_owned(residual + shortcut)
    }
}

/// vision3d `local_maxpool_pack_mode`: `feats (N, C)`, `neighbours (M, H)` -> `(M, C)`, the max
/// over each row with a zero pad row (so a row's max is never below 0 when it has pads). One
/// `embedding_bag` (max) instead of an `(M, H, C)` gather: the same values, and the gradient of
/// a row goes to its arg-max.
///
/// On the CPU the arg-max rows are found by one loop over the table (no gradient) and the
/// maxima gathered from them: the same values and gradient routing (the first maximum of a row
/// wins, as in `embedding_bag`), but a backward of `M C` scattered elements instead of the
/// bag's sorted `M H` rows (a fifth of the time on the demo fragments).
pub fn local_max_pool(feats: &Tensor, neighbours: &Tensor) -> Tensor {
    let pad = feats.narrow(0, 0, 1).zeros_like();
    let padded = Tensor::cat(&[feats, &pad], 0);
    if padded.device() == tch::Device::Cpu && padded.kind() == Kind::Float {
        let rows = tch::no_grad(|| argmax_rows_cpu(&padded, neighbours));
        return padded.gather(0, &rows, false);
    }
    bag(&padded, neighbours, None, BAG_MAX)
}

/// Per row `m` of `neighbours (M, H)` and channel `c`, the row `j` of `feats (N, C)` (float)
/// among those the table names whose `feats[j, c]` is largest, the first on ties: `(M, C)`
/// int64.
fn argmax_rows_cpu(feats: &Tensor, neighbours: &Tensor) -> Tensor {
    let f = feats.detach().contiguous();
    let nb = neighbours.to_kind(Kind::Int64).contiguous();
    let (n, c) = (f.size()[0] as usize, f.size()[1] as usize);
    let (m, h) = (nb.size()[0] as usize, nb.size()[1] as usize);
    // SAFETY: both tensors are contiguous CPU tensors of the kinds and element counts given;
    // they live until the end of this function and nothing writes them.
    let (f, nb) = unsafe {
        (
            std::slice::from_raw_parts(f.data_ptr() as *const f32, n * c),
            std::slice::from_raw_parts(nb.data_ptr() as *const i64, m * h),
        )
    };
    let mut rows = vec![0i64; m * c];
    let mut best = vec![0f32; c];
    for (mi, out) in rows.chunks_exact_mut(c.max(1)).enumerate().take(m) {
        let table = &nb[mi * h..(mi + 1) * h];
        for (col, &j) in table.iter().enumerate() {
            let ju = j.clamp(0, n as i64 - 1) as usize;
            let row = &f[ju * c..(ju + 1) * c];
            if col == 0 {
                best.copy_from_slice(row);
                out.fill(ju as i64);
                continue;
            }
            // Branch-free (selects): which row wins is data-dependent, a branch mispredicts.
            let ju = ju as i64;
            for ((b, o), &v) in best.iter_mut().zip(out.iter_mut()).zip(row) {
                let take = v > *b;
                *b = if take { v } else { *b };
                *o = if take { ju } else { *o };
            }
        }
    }
    Tensor::from_slice(&rows).view([m as i64, c as i64])
}

/// `embedding_bag` modes.
const BAG_SUM: i64 = 0;
const BAG_MAX: i64 = 2;

/// Per row of `neighbours (M, H)`, the `mode` reduction (sum weighted by `weights (M, H)`, or
/// max) of the rows of `feats (N, C)` it names: `(M, C)`, without materialising the `(M, H, C)`
/// gather (the cost of the decoder's interpolation at the wide stages).
fn bag(feats: &Tensor, neighbours: &Tensor, weights: Option<&Tensor>, mode: i64) -> Tensor {
    let (m, h) = (neighbours.size()[0], neighbours.size()[1]);
    let offsets = Tensor::arange_start_step(0, m * h, h.max(1), (Kind::Int64, neighbours.device()));
    let per_sample = weights.map(|w| w.reshape([-1]));
    let (out, _, _, _) = Tensor::embedding_bag(
        feats,
        &neighbours.reshape([-1]),
        &offsets,
        false,
        mode,
        false,
        per_sample.as_ref(),
        false,
    );
    out
}

/// vision3d `knn_interpolate_pack_mode` over all columns of an upsampling table: weights
/// `1 / (d^2 + 1e-8)` on real neighbours, normalised by their sum + 1e-8.
/// `q_points (N, 3)`, `s_points (M, 3)`, `s_feats (M, C)`, `neighbours (N, H)` (pad `M`) ->
/// `(N, C)`. The weights depend on the points only (no gradient); the weighted sum is one
/// `embedding_bag` over the features, the pads pointing at row 0 with weight 0.
pub fn knn_interpolate(
    q_points: &Tensor,
    s_points: &Tensor,
    s_feats: &Tensor,
    neighbours: &Tensor,
) -> Tensor {
    let (weights, real) = if q_points.device() == tch::Device::Cpu {
        interpolation_weights_cpu(q_points, s_points, neighbours)
    } else {
        interpolation_weights_ops(q_points, s_points, neighbours)
    };
    bag(s_feats, &real, Some(&weights), BAG_SUM)
}

/// [`knn_interpolate`]'s weights `(N, H)` and pad-free table in tensor ops (any device).
fn interpolation_weights_ops(
    q_points: &Tensor,
    s_points: &Tensor,
    neighbours: &Tensor,
) -> (Tensor, Tensor) {
    let n_support = s_points.size()[0];
    let weights = tch::no_grad(|| {
        let padded_points = Tensor::cat(&[s_points, &s_points.narrow(0, 0, 1).zeros_like()], 0);
        let knn_points = gather_rows(&padded_points, neighbours); // (N, H, 3)
        let sq = (q_points.unsqueeze(1) - knn_points)
            .pow_tensor_scalar(2)
            .sum_dim_intlist(-1, false, None); // (N, H)
        let masks = neighbours.ne(n_support).to_kind(Kind::Float);
        let weights = masks / (sq + 1e-8);
        &weights / (weights.sum_dim_intlist(1, true, None) + 1e-8)
    });
    let real = neighbours.masked_fill(&neighbours.eq(n_support), 0);
    (weights, real)
}

/// [`knn_interpolate`]'s weights on the CPU in one loop over the table: `(N, H)` float weights
/// and the table with its pads pointing at row 0 (weight 0).
fn interpolation_weights_cpu(
    q_points: &Tensor,
    s_points: &Tensor,
    neighbours: &Tensor,
) -> (Tensor, Tensor) {
    let host = |t: &Tensor, kind: Kind| t.detach().to_kind(kind).contiguous();
    let (q, s, nb) = (
        host(q_points, Kind::Float),
        host(s_points, Kind::Float),
        host(neighbours, Kind::Int64),
    );
    let (n, h) = (nb.size()[0] as usize, nb.size()[1] as usize);
    let m = s.size()[0] as usize;
    // SAFETY: the three tensors are contiguous CPU tensors of the kinds just set, with the
    // element counts given; they live until the end of this function and nothing writes them.
    let (q, s, nb) = unsafe {
        (
            std::slice::from_raw_parts(q.data_ptr() as *const f32, n * 3),
            std::slice::from_raw_parts(s.data_ptr() as *const f32, m * 3),
            std::slice::from_raw_parts(nb.data_ptr() as *const i64, n * h),
        )
    };
    let mut weights = vec![0f32; n * h];
    let mut real = vec![0i64; n * h];
    for i in 0..n {
        let qi = &q[i * 3..i * 3 + 3];
        let (w, r) = (
            &mut weights[i * h..(i + 1) * h],
            &mut real[i * h..(i + 1) * h],
        );
        let mut sum = 0f32;
        for col in 0..h {
            let j = nb[i * h + col];
            let Some(j) = usize::try_from(j).ok().filter(|&j| j < m) else {
                continue; // a pad: weight 0 on row 0
            };
            let sj = &s[j * 3..j * 3 + 3];
            let (dx, dy, dz) = (qi[0] - sj[0], qi[1] - sj[1], qi[2] - sj[2]);
            w[col] = 1.0 / (dx * dx + dy * dy + dz * dz + 1e-8);
            r[col] = j as i64;
            sum += w[col];
        }
        let norm = sum + 1e-8;
        for x in w.iter_mut() {
            *x /= norm;
        }
    }
    (
        Tensor::from_slice(&weights).view([n as i64, h as i64]),
        Tensor::from_slice(&real).view([n as i64, h as i64]),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::nn::VarStore;
    use tch::Device;

    fn values(t: &Tensor) -> Vec<f64> {
        Vec::<f64>::try_from(t.to_kind(Kind::Double).reshape([-1])).unwrap()
    }

    /// KPConv equals a direct loop over its formula, including the pad rows and the reference's
    /// "positive feature sum" density normalisation.
    #[test]
    fn kpconv_equals_a_direct_loop() {
        init::seed(11);
        let vs = VarStore::new(Device::Cpu);
        let (k, c_in, c_out, radius, sigma) = (15i64, 2i64, 3i64, 0.1, 0.08);
        let conv = KpConv::new(&vs.root(), c_in, c_out, k, radius, sigma);
        let (n, m, h) = (6i64, 4i64, 3i64);
        let s_points =
            Tensor::from_slice(&init::uniform((n * 3) as usize, -0.08, 0.08)).view([n, 3]);
        let q_points =
            Tensor::from_slice(&init::uniform((m * 3) as usize, -0.05, 0.05)).view([m, 3]);
        // Feature rows 1 and 4 sum to a negative value: they are real neighbours that the density
        // normalisation does not count.
        let feats = Tensor::from_slice(&[
            0.5f32, 0.2, -0.9, 0.1, 0.3, 0.3, 1.0, -0.4, -0.2, -0.3, 0.7, 0.7,
        ])
        .view([n, c_in]);
        let table = Tensor::from_slice(&[0i64, 1, 2, 3, 4, n, 5, n, n, 1, 4, n]).view([m, h]);
        let out = values(&conv.forward(&q_points, &s_points, &feats, &table));

        let (sp, qp, f) = (values(&s_points), values(&q_points), values(&feats));
        let (kp, w, b) = (
            values(&conv.kernel_points),
            values(&conv.weights),
            values(&conv.bias),
        );
        let idx: Vec<i64> = Vec::try_from(table.reshape([-1])).unwrap();
        for qi in 0..m as usize {
            let mut acc = vec![0f64; c_out as usize];
            let mut count = 0;
            for col in 0..h as usize {
                let j = idx[qi * h as usize + col];
                if j == n {
                    continue; // the shadow point is beyond every kernel point's reach
                }
                let j = j as usize;
                let fj = &f[j * c_in as usize..(j + 1) * c_in as usize];
                if fj.iter().sum::<f64>() > 0.0 {
                    count += 1;
                }
                for kk in 0..k as usize {
                    let d2: f64 = (0..3)
                        .map(|a| (sp[j * 3 + a] - qp[qi * 3 + a] - kp[kk * 3 + a]).powi(2))
                        .sum();
                    let infl = (1.0 - d2.sqrt() / sigma).max(0.0);
                    for (d, slot) in acc.iter_mut().enumerate() {
                        for c in 0..c_in as usize {
                            *slot +=
                                infl * fj[c] * w[(kk * c_in as usize + c) * c_out as usize + d];
                        }
                    }
                }
            }
            for d in 0..c_out as usize {
                let want = acc[d] / count.max(1) as f64 + b[d];
                let got = out[qi * c_out as usize + d];
                assert!(
                    (got - want).abs() < 1e-5,
                    "query {qi} channel {d}: {got} vs {want}"
                );
            }
        }
        // Some influence is non-zero, so the test is not vacuous.
        assert!(out
            .iter()
            .zip(b.iter().cycle())
            .any(|(o, b)| (o - b).abs() > 1e-4));
    }

    /// The CPU loop and the tensor ops (the path of other devices) give the same influence.
    #[test]
    fn influence_cpu_equals_the_tensor_ops() {
        init::seed(3);
        let (n, m, h) = (40i64, 25i64, 6i64);
        let s_points = Tensor::from_slice(&init::uniform((n * 3) as usize, -0.1, 0.1)).view([n, 3]);
        let q_points = s_points.narrow(0, 0, m) * 0.9;
        let cols: Vec<i64> = init::uniform((m * h) as usize, 0.0, (n + 1) as f64)
            .iter()
            .map(|&x| (x as i64).min(n))
            .collect();
        let table = Tensor::from_slice(&cols).view([m, h]);
        let kernel = kernel_disposition(15, 0.08, Device::Cpu);
        let a = influence_cpu(&q_points, &s_points, &table, &kernel, 0.06);
        let b = influence_ops(&q_points, &s_points, &table, &kernel, 0.06);
        assert_eq!(a.size(), b.size());
        let err = (&a - &b).abs().max().double_value(&[]);
        assert!(err < 1e-5, "max |cpu - ops| = {err}");
        assert!(
            a.gt(0.0).sum(Kind::Int64).int64_value(&[]) > 100,
            "non-trivial influence"
        );
    }

    #[test]
    fn kernel_disposition_is_seeded_and_scaled() {
        init::seed(5);
        let a = values(&kernel_disposition(15, 0.0625, Device::Cpu));
        init::seed(5);
        let b = values(&kernel_disposition(15, 0.0625, Device::Cpu));
        assert_eq!(a, b);
        assert_eq!(a.len(), 45);
        let norm =
            |i: usize| (a[i * 3].powi(2) + a[i * 3 + 1].powi(2) + a[i * 3 + 2].powi(2)).sqrt();
        assert!(
            norm(0) < 0.01 * 0.0625 * 5.0,
            "the first point is the centre"
        );
        for i in 1..15 {
            assert!(
                (norm(i) - 0.66 * 0.0625).abs() < 0.05 * 0.0625,
                "shell point {i}"
            );
        }
    }

    /// The CPU max-pool (arg-max loop and gather) equals the bag's in values and gradients,
    /// and the CPU interpolation weights equal the tensor ops'.
    #[test]
    fn cpu_max_pool_and_interpolation_weights_equal_the_tensor_ops() {
        init::seed(8);
        let (n, m, h, c) = (30i64, 12i64, 5i64, 7i64);
        let feats = Tensor::from_slice(&init::uniform((n * c) as usize, -1.0, 1.0))
            .view([n, c])
            .set_requires_grad(true);
        let cols: Vec<i64> = init::uniform((m * h) as usize, 0.0, (n + 1) as f64)
            .iter()
            .map(|&x| (x as i64).min(n))
            .collect();
        let table = Tensor::from_slice(&cols).view([m, h]);
        let upstream = Tensor::from_slice(&init::uniform((m * c) as usize, -1.0, 1.0)).view([m, c]);
        let ours = local_max_pool(&feats, &table);
        let ours_grad = Tensor::run_backward(
            &[&(&ours * &upstream).sum(Kind::Float)],
            &[&feats],
            false,
            false,
        );
        let padded = Tensor::cat(&[&feats, &feats.narrow(0, 0, 1).zeros_like()], 0);
        let want = bag(&padded, &table, None, BAG_MAX);
        let want_grad = Tensor::run_backward(
            &[&(&want * &upstream).sum(Kind::Float)],
            &[&feats],
            false,
            false,
        );
        assert!(ours.equal(&want), "max-pool values");
        assert!(ours_grad[0].equal(&want_grad[0]), "max-pool gradients");
        assert!(ours_grad[0].abs().sum(Kind::Float).double_value(&[]) > 0.0);

        let s_points = Tensor::from_slice(&init::uniform((n * 3) as usize, -0.1, 0.1)).view([n, 3]);
        let q_points = s_points.narrow(0, 0, m) * 0.9 + 0.01;
        let (w_cpu, r_cpu) = interpolation_weights_cpu(&q_points, &s_points, &table);
        let (w_ops, r_ops) = interpolation_weights_ops(&q_points, &s_points, &table);
        assert!(r_cpu.equal(&r_ops), "pad-free tables");
        let err = (&w_cpu - &w_ops).abs().max().double_value(&[]);
        assert!(err < 1e-6, "max |cpu - ops| weight = {err}");
    }

    #[test]
    fn max_pool_and_interpolation_use_the_pad_rows() {
        let feats = Tensor::from_slice(&[-1.0f32, -2.0, 3.0, -4.0]).view([2, 2]);
        let table = Tensor::from_slice(&[0i64, 2, 0, 1]).view([2, 2]);
        // Row 0 has a pad: max(-1, 0) = 0, max(-2, 0) = 0.
        let pooled: Vec<f32> = Vec::try_from(local_max_pool(&feats, &table).reshape([-1])).unwrap();
        assert_eq!(pooled, vec![0.0, 0.0, 3.0, -2.0]);
        let s = Tensor::from_slice(&[0.0f32, 0., 0., 1., 0., 0.]).view([2, 3]);
        let q = Tensor::from_slice(&[0.25f32, 0., 0.]).view([1, 3]);
        let up = knn_interpolate(&q, &s, &feats, &Tensor::from_slice(&[0i64, 1]).view([1, 2]));
        // Weights 1/0.0625 and 1/0.5625, normalised: 0.9 and 0.1.
        let v: Vec<f32> = Vec::try_from(up.reshape([-1])).unwrap();
        assert!((v[0] - (-0.9 + 0.1 * 3.0)).abs() < 1e-5, "{v:?}");
    }
}
