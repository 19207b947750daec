//! Pseudo-normal labels `N_I'` of GLASS's Image Normal Prediction Head (paper, Sec. "Local
//! Geometry Enhancement Module"): per-pixel normals of a depth map, reduced to the coarse image
//! feature grid (`out_h x out_w`, e.g. 60 x 80 for a 480 x 640 image).
//!
//! # Conventions
//!
//! - Camera frame: x right, y down, z forward (see [`glass_geometry::camera`]); pixel `u` =
//!   column, `v` = row; labels are row-major `i * out_w + j`.
//! - [`NormalLabelMethod::Exact`] (the default) is the exact normal of the back-projected surface
//!   ([`exact_normals`]), **oriented towards the camera** (`n . P < 0` along the viewing ray, as
//!   the point-cloud normals of [`glass_geometry::normals`] are oriented towards the camera
//!   centre): a fronto-parallel wall gives `(0, 0, -1)`.
//! - [`NormalLabelMethod::Paper`] is the paper's formula as printed, `normalize(-dD/du, -dD/dv,
//!   1)` ([`paper_normals`], [`DepthGradient::PaperSpan`]). Its z is always positive, i.e. it points
//!   **away from the camera**: a fronto-parallel wall gives `(0, 0, 1)`. It mixes pixels and
//!   metres and ignores the focal length, so on metric depth its normals stay close to
//!   `(0, 0, 1)` on slanted planes too (see `tests/normal_labels.rs`). It is kept as written; negate
//!   it to compare it with `Exact`.
//!
//! # Reduction to the output grid
//!
//! Output cell `(i, j)` covers the pixel rows `[i H / out_h, (i + 1) H / out_h)` and columns
//! `[j W / out_w, (j + 1) W / out_w)` (integer division, so sizes that are not multiples give
//! blocks whose sides differ by at most one pixel, and every pixel belongs to exactly one cell).
//! Its label is the mean of the valid unit normals of its block, renormalised. A cell is valid
//! when at least half of its pixels have a valid normal and the mean's norm is > 0.5 (normals in
//! the block roughly agree). Invalid cells hold `[0, 0, 0]`; invalid depth (0, NaN, negative)
//! never gives a NaN.
//!
//! # Label depth
//!
//! [`DepthSource`] says where the depth comes from: the dataset's sensor depth
//! (`frame-XXXXXX.depth.png`, u16 mm) or a folder written by `glass pseudo-depth` (Depth Anything
//! v2 predictions, `frame-XXXXXX.pseudo_depth.npy` at the colour image's relative path, with a
//! `pseudo_depth.json` manifest at its root; [`read_pseudo_depth`]). A relative model predicts
//! affine-invariant inverse depth (disparity); it is read as `depth = 1 / disparity` (arbitrary
//! scale, which the exact normals do not depend on; the shift of the affine ambiguity is ignored).
//!
//! [`perturb_depth`] adds the paper's robustness perturbations (Gaussian depth noise, random
//! masking) before the labels are computed.

use std::path::{Path, PathBuf};

use glass_geometry::image_normals::{
    exact_normals, paper_normals, DepthGradient, ImageNormals, NormalOrientation,
};
use glass_geometry::{DepthMap, Intrinsics};
use ndarray::Array2;
use ndarray_npy::{ReadNpyExt, WriteNpyExt};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::augment::standard_normal;
use super::invalid;
use crate::error::{DataError, Result};
use crate::frames::FrameFolder;

/// How per-pixel normals are computed from depth.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NormalLabelMethod {
    /// Normals of the back-projected 3D points (needs the intrinsics), towards the camera. Gives a
    /// plane its true normal.
    #[default]
    Exact,
    /// The paper's finite differences `normalize(-dD/du, -dD/dv, 1)` (away from the camera).
    Paper,
}

/// Where the depth of the labels comes from.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase", tag = "kind")]
pub enum DepthSource {
    /// The dataset's sensor depth (`frame-XXXXXX.depth.png`, u16 mm).
    #[default]
    Sensor,
    /// A folder written by `glass pseudo-depth` (see [`read_pseudo_depth`]).
    External { dir: PathBuf },
}

impl DepthSource {
    /// The label depth of frame `index` of `frames`, a sequence folder under the raw 7-Scenes
    /// tree `data_root` (the external files sit at the colour image's path relative to it).
    pub fn read_depth(
        &self,
        data_root: &Path,
        frames: &FrameFolder,
        index: u32,
    ) -> Result<DepthMap> {
        match self {
            DepthSource::Sensor => frames.read_depth(index),
            DepthSource::External { dir } => {
                let color = frames.color_path(index);
                let relative = color
                    .strip_prefix(data_root)
                    .map_err(|_| DataError::Format {
                        path: color.clone(),
                        reason: format!("is not under the data root {}", data_root.display()),
                    })?;
                read_pseudo_depth(dir, relative)
            }
        }
    }
}

/// Labels on the output grid.
#[derive(Debug, Clone, PartialEq)]
pub struct NormalLabels {
    pub out_h: usize,
    pub out_w: usize,
    /// Unit normals (camera frame), `out_h * out_w`, row-major; `[0, 0, 0]` where invalid.
    pub normals: Vec<[f32; 3]>,
    /// `true` where the label is usable, same layout.
    pub valid: Vec<bool>,
}

impl NormalLabels {
    /// Number of valid cells.
    pub fn valid_count(&self) -> usize {
        self.valid.iter().filter(|&&ok| ok).count()
    }

    /// The label of cell (row `i`, column `j`), `None` when invalid or outside.
    pub fn get(&self, i: usize, j: usize) -> Option<[f32; 3]> {
        if i >= self.out_h || j >= self.out_w {
            return None;
        }
        let k = i * self.out_w + j;
        self.valid[k].then_some(self.normals[k])
    }
}

/// Per-pixel normals of `depth` in the camera frame with `method` (see the module docs for the
/// orientation of each).
pub fn pixel_normals(
    depth: &DepthMap,
    intrinsics: &Intrinsics,
    method: NormalLabelMethod,
) -> Result<ImageNormals> {
    Ok(match method {
        NormalLabelMethod::Exact => {
            exact_normals(depth, intrinsics, NormalOrientation::TowardsCamera)?
        }
        NormalLabelMethod::Paper => paper_normals(depth, DepthGradient::PaperSpan)?,
    })
}

/// The pseudo-normal labels of `depth` on an `out_h x out_w` grid (see the module docs).
///
/// Errors: an inconsistent depth map or intrinsics, or an output grid that is empty or larger than
/// the image.
pub fn image_normal_labels(
    depth: &DepthMap,
    intrinsics: &Intrinsics,
    method: NormalLabelMethod,
    out_h: usize,
    out_w: usize,
) -> Result<NormalLabels> {
    if out_h == 0 || out_w == 0 || out_h > depth.height || out_w > depth.width {
        return Err(invalid(format!(
            "normal labels: output grid {out_h}x{out_w} (h x w) must be non-empty and at most the \
             image's {}x{}",
            depth.height, depth.width
        )));
    }
    let pixels = pixel_normals(depth, intrinsics, method)?;
    Ok(reduce_to_grid(&pixels, out_h, out_w))
}

/// The pixels (rows or columns) that output cell `index` of `cells` covers along an axis of
/// `len` pixels: `[index * len / cells, (index + 1) * len / cells)`. The cells partition the
/// axis; their sizes differ by at most one when `cells` does not divide `len`.
pub fn cell_range(index: usize, len: usize, cells: usize) -> std::ops::Range<usize> {
    index * len / cells..(index + 1) * len / cells
}

/// Block-averages per-pixel normals onto `out_h x out_w` cells (callers check the sizes).
fn reduce_to_grid(pixels: &ImageNormals, out_h: usize, out_w: usize) -> NormalLabels {
    let (height, width) = (pixels.height, pixels.width);
    let mut normals = vec![[0.0f32; 3]; out_h * out_w];
    let mut valid = vec![false; out_h * out_w];
    for i in 0..out_h {
        let rows = cell_range(i, height, out_h);
        for j in 0..out_w {
            let cols = cell_range(j, width, out_w);
            let total = rows.len() * cols.len();
            let mut sum = [0.0f64; 3];
            let mut count = 0usize;
            for v in rows.clone() {
                for u in cols.clone() {
                    if let Some(n) = pixels.get(u, v) {
                        for c in 0..3 {
                            sum[c] += f64::from(n[c]);
                        }
                        count += 1;
                    }
                }
            }
            if count == 0 || 2 * count < total {
                continue;
            }
            let mean = sum.map(|s| s / count as f64);
            let norm = (mean[0] * mean[0] + mean[1] * mean[1] + mean[2] * mean[2]).sqrt();
            if !(norm.is_finite() && norm > 0.5) {
                continue;
            }
            let k = i * out_w + j;
            normals[k] = mean.map(|m| (m / norm) as f32);
            valid[k] = true;
        }
    }
    NormalLabels {
        out_h,
        out_w,
        normals,
        valid,
    }
}

/// The paper's supervision perturbations, in place and seeded (ChaCha8): Gaussian noise of
/// standard deviation `noise_sigma_m` metres added to every valid depth (a depth that becomes
/// <= 0 is invalid), then `round(mask_ratio * H * W)` distinct pixels, drawn uniformly, set
/// invalid (0). The same seed gives the same result.
///
/// Errors: `noise_sigma_m` negative or not finite, `mask_ratio` outside `[0, 1]` (or NaN), an
/// inconsistent depth map.
pub fn perturb_depth(
    depth: &mut DepthMap,
    noise_sigma_m: f32,
    mask_ratio: f32,
    seed: u64,
) -> Result<()> {
    if !(noise_sigma_m.is_finite() && noise_sigma_m >= 0.0) {
        return Err(invalid(format!(
            "depth noise sigma {noise_sigma_m} m must be finite and >= 0"
        )));
    }
    if !(0.0..=1.0).contains(&mask_ratio) {
        return Err(invalid(format!(
            "depth mask ratio {mask_ratio} must be in [0, 1]"
        )));
    }
    let n = depth.depth_m.len();
    if depth.width * depth.height != n {
        return Err(invalid(format!(
            "depth map of {}x{} holds {n} values",
            depth.width, depth.height
        )));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    if noise_sigma_m > 0.0 {
        let sigma = f64::from(noise_sigma_m);
        for d in depth.depth_m.iter_mut() {
            if d.is_finite() && *d > 0.0 {
                let noisy = (f64::from(*d) + sigma * standard_normal(&mut rng)) as f32;
                *d = if noisy > 0.0 { noisy } else { 0.0 };
            } else {
                *d = 0.0;
            }
        }
    }
    let masked = ((f64::from(mask_ratio) * n as f64).round() as usize).min(n);
    if masked > 0 {
        for i in rand::seq::index::sample(&mut rng, n, masked) {
            depth.depth_m[i] = 0.0;
        }
    }
    Ok(())
}

/// The manifest of a `glass pseudo-depth` folder.
pub const PSEUDO_DEPTH_MANIFEST: &str = "pseudo_depth.json";

/// What the stored predictions are.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PseudoDepthKind {
    /// Affine-invariant inverse depth (disparity) of Depth Anything's relative models.
    Relative,
    /// Depth in metres (metric models).
    Metric,
}

/// `pseudo_depth.json` at the root of a `glass pseudo-depth` folder.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PseudoDepthManifest {
    /// "relative" (disparity) or "metric" (metres).
    pub model_kind: PseudoDepthKind,
    /// The weights file name (no folder).
    pub weights: String,
    /// Number of colour images with a prediction.
    pub image_count: usize,
}

impl PseudoDepthManifest {
    /// Reads `dir/pseudo_depth.json`; errors name the file.
    pub fn read(dir: impl AsRef<Path>) -> Result<Self> {
        let path = dir.as_ref().join(PSEUDO_DEPTH_MANIFEST);
        let text = std::fs::read_to_string(&path).map_err(|source| DataError::Io {
            path: path.clone(),
            source,
        })?;
        serde_json::from_str(&text).map_err(|e| DataError::Format {
            path,
            reason: format!("not a pseudo-depth manifest: {e}"),
        })
    }

    /// Writes `dir/pseudo_depth.json` atomically.
    pub fn write(&self, dir: impl AsRef<Path>) -> Result<()> {
        let text = serde_json::to_string_pretty(self).expect("the manifest serialises");
        crate::io::write_atomic(dir.as_ref().join(PSEUDO_DEPTH_MANIFEST), text.as_bytes())
    }
}

/// The prediction file of a colour image: `dir/<relative folder>/frame-XXXXXX.pseudo_depth.npy`
/// for `color_relative` = `<relative folder>/frame-XXXXXX.color.{png,jpg}`.
pub fn pseudo_depth_path(dir: impl AsRef<Path>, color_relative: impl AsRef<Path>) -> PathBuf {
    let color_relative = color_relative.as_ref();
    let name = color_relative
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let stem = name
        .strip_suffix(".color.png")
        .or_else(|| name.strip_suffix(".color.jpg"))
        .unwrap_or_else(|| name.split('.').next().unwrap_or(&name));
    dir.as_ref()
        .join(color_relative)
        .with_file_name(format!("{stem}.pseudo_depth.npy"))
}

/// Writes a raw prediction `(height, width)` row-major as a float32 `.npy`, atomically.
pub fn write_pseudo_depth_npy(
    path: impl AsRef<Path>,
    width: usize,
    height: usize,
    values: &[f32],
) -> Result<()> {
    let path = path.as_ref();
    let array = Array2::from_shape_vec((height, width), values.to_vec()).map_err(|e| {
        DataError::Format {
            path: path.to_owned(),
            reason: format!(
                "{} values for a {height}x{width} prediction: {e}",
                values.len()
            ),
        }
    })?;
    let mut bytes = Vec::new();
    array
        .write_npy(&mut bytes)
        .expect("writing to memory cannot fail");
    crate::io::write_atomic(path, &bytes)
}

/// Reads a raw prediction: `(width, height, values)` of an `(H, W)` float32 `.npy`.
pub fn read_pseudo_depth_npy(path: impl AsRef<Path>) -> Result<(usize, usize, Vec<f32>)> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|source| DataError::Io {
        path: path.to_owned(),
        source,
    })?;
    parse_pseudo_depth_npy(&bytes).map_err(|reason| DataError::Format {
        path: path.to_owned(),
        reason: format!("NPY: {reason}"),
    })
}

/// Parses the bytes of a raw prediction: `(width, height, values)` of an `(H, W)` float32
/// `.npy` (the in-memory half of [`read_pseudo_depth_npy`]).
pub fn parse_pseudo_depth_npy(
    bytes: &[u8],
) -> std::result::Result<(usize, usize, Vec<f32>), String> {
    // Refuse a declared shape larger than the data before the reader allocates it.
    crate::formats::npy::check_npy_sizes(bytes, 4)?;
    let array = Array2::<f32>::read_npy(bytes)
        .map_err(|e| format!("expected an (H, W) float32 array: {e}"))?;
    let (height, width) = array.dim();
    let values = array.as_standard_layout().iter().copied().collect();
    Ok((width, height, values))
}

/// The depth map of a colour image from a `glass pseudo-depth` folder `dir` (its manifest says
/// the kind): metric predictions are metres; relative ones (disparity) become `1 / disparity`,
/// invalid where the disparity is <= 0 or not finite (arbitrary scale).
pub fn read_pseudo_depth(
    dir: impl AsRef<Path>,
    color_relative: impl AsRef<Path>,
) -> Result<DepthMap> {
    let dir = dir.as_ref();
    let manifest = PseudoDepthManifest::read(dir)?;
    let path = pseudo_depth_path(dir, color_relative);
    let (width, height, values) = read_pseudo_depth_npy(&path)?;
    let depth_m = match manifest.model_kind {
        PseudoDepthKind::Metric => values,
        PseudoDepthKind::Relative => values
            .into_iter()
            .map(|disparity| {
                if disparity.is_finite() && disparity > 0.0 {
                    1.0 / disparity
                } else {
                    0.0
                }
            })
            .collect(),
    };
    // Non-finite results (1 / tiny disparity) become invalid here.
    DepthMap::from_metres(width, height, depth_m).map_err(|e| DataError::Format {
        path,
        reason: e.to_string(),
    })
}
