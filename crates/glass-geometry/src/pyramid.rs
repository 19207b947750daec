//! The KPConv graph pyramid of 2D3D-MATR (vision3d `build_grid_and_radius_graph_pyramid_pack_mode`)
//! and the calibration of its neighbour limits (vision3d `calibrate_neighbors_pack_mode`).
//!
//! For `S` stages (4 in 2D3D-MATR), base voxel `v` (0.025 m) and radius factor `f` (2.5):
//! - stage 0 is the input cloud **as given** (no voxelisation, same order);
//! - stage `i > 0` is stage `i - 1` grid-subsampled at voxel `v * 2^i` (5 / 10 / 20 cm), one
//!   barycentre per occupied voxel ([`crate::voxel::voxel_downsample`]);
//! - radius `r_i = v * f * 2^i` (6.25 / 12.5 / 25 / 50 cm);
//! - `neighbours[i]`: stage `i` queries into stage `i` within `r_i`, limit `limits[i]`;
//! - `subsampling[i]` (`i < S - 1`): stage `i + 1` queries into stage `i` within `r_i`, limit
//!   `limits[i]`;
//! - `upsampling[i]` (`i < S - 1`): stage `i` queries into stage `i + 1` within `2 r_i`, limit
//!   `limits[i + 1]`.
//!
//! Every row lists the support points within the radius (distance <= r) ascending by distance,
//! ties by index (so a point is its own first neighbour), truncated to the limit and padded with the
//! **pad index = number of support points** (the network appends a shadow row there). Tables are
//! `i64`, as the network's index tensors.
//!
//! Table width: as the reference, `min(limit, largest row count)` ([`TableWidth::Reference`]); the
//! reference's C++ `radius_neighbors` sizes its table by the largest row and then slices `[:, :limit]`.
//! The width is not cosmetic: the strided blocks max-pool over `subsampling` rows with a zero pad
//! row, so a pad column that the reference does not have changes the max of full rows.
//! [`TableWidth::Limit`] always gives `limit` columns (fixed shapes), for callers that want them.
//!
//! Differences from the reference, all measure-zero for real data: a support point at exactly
//! distance `r` is included here (nanoflann uses `< r`); ties in distance are ordered by index
//! (nanoflann's `std::sort` leaves them in an unspecified order); stage points of the subsampled
//! stages come in [`CellOrder`] order, while vision3d's C++ `grid_subsampling` emits its
//! `std::unordered_map` iteration order (reproduced in `tests/pyramid_matr_parity.rs`), and the
//! barycentres are averaged in f64 (the C++ sums in f32), which moves them by ~1e-8 m.

use std::io::Write;
use std::path::Path;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{check_cloud, GeometryError, Result};
use crate::knn::KdTree3;
use crate::voxel::{voxel_downsample, CellOrder, GridAnchor};

/// 2D3D-MATR's base voxel (`backbone.init_voxel_size`), m.
pub const MATR_BASE_VOXEL_M: f32 = 0.025;
/// 2D3D-MATR's KPConv radius factor (`backbone.kpconv_radius`): `r_0 = 0.025 * 2.5 = 0.0625` m.
pub const MATR_RADIUS_FACTOR: f32 = 2.5;
/// Number of pyramid stages of 2D3D-MATR.
pub const MATR_NUM_STAGES: usize = 4;
/// Neighbour limits for benchmarks and tests when no calibration is at hand: GeoTransformer's
/// "default setting in 3DMatch" (its demo script), the size `calibrate_neighbors_pack_mode` gives
/// on 2.5 cm-voxelised indoor fragments. Not a calibration of 7-Scenes or RGB-D Scenes v2:
/// calibrate ([`NeighbourCalibration::calibrate`]) for training and keep the result.
pub const BENCH_NEIGHBOUR_LIMITS: [usize; 4] = [38, 36, 36, 38];

/// How many columns a neighbour table has.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TableWidth {
    /// `min(limit, largest row count)`, as the reference (see the module docs).
    #[default]
    Reference,
    /// Always `limit` columns.
    Limit,
}

/// Parameters of the graph pyramid.
#[derive(Debug, Clone, PartialEq)]
pub struct PyramidConfig {
    /// Voxel of stage 0 in m; stage `i > 0` is subsampled at `base_voxel_m * 2^i`.
    pub base_voxel_m: f32,
    /// Radius of stage `i` = `base_voxel_m * radius_factor * 2^i` (m).
    pub radius_factor: f32,
    /// Neighbour limit of each stage (>= 1); the number of stages is its length (>= 1).
    pub neighbour_limits: Vec<usize>,
    /// Voxel-grid anchoring of the subsampled stages ([`GridAnchor::FloorOfMin`] = the reference's).
    pub grid_anchor: GridAnchor,
    /// Order of the subsampled stage points.
    pub cell_order: CellOrder,
    /// Width of the neighbour tables.
    pub table_width: TableWidth,
}

impl PyramidConfig {
    /// 2D3D-MATR's pyramid: base voxel 0.025 m, radius factor 2.5, 4 stages, the reference's grid
    /// anchoring (`FloorOfMin`), lexicographic cell order (deterministic, independent of the input
    /// order), reference table widths.
    pub fn matr(neighbour_limits: [usize; 4]) -> Self {
        Self {
            base_voxel_m: MATR_BASE_VOXEL_M,
            radius_factor: MATR_RADIUS_FACTOR,
            neighbour_limits: neighbour_limits.to_vec(),
            grid_anchor: GridAnchor::FloorOfMin,
            cell_order: CellOrder::Lexicographic,
            table_width: TableWidth::Reference,
        }
    }

    /// This config with the limits of a calibration, after checking that the calibration was made
    /// with the same voxel, radius factor and number of stages.
    pub fn with_calibration(&self, calibration: &NeighbourCalibration) -> Result<Self> {
        calibration.validate()?;
        let same = calibration.base_voxel_m == self.base_voxel_m
            && calibration.radius_factor == self.radius_factor
            && calibration.neighbour_limits.len() == self.num_stages();
        if !same {
            return Err(invalid(
                "neighbour calibration",
                format!(
                    "voxel {} m, radius factor {}, {} stages",
                    calibration.base_voxel_m,
                    calibration.radius_factor,
                    calibration.neighbour_limits.len()
                ),
                &format!(
                    "it does not match the pyramid (voxel {} m, radius factor {}, {} stages)",
                    self.base_voxel_m,
                    self.radius_factor,
                    self.num_stages()
                ),
            ));
        }
        Ok(Self {
            neighbour_limits: calibration.neighbour_limits.clone(),
            ..self.clone()
        })
    }

    /// Number of stages.
    pub fn num_stages(&self) -> usize {
        self.neighbour_limits.len()
    }

    /// Voxel of stage `stage` in m: `base_voxel_m * 2^stage` (stage 0 is not subsampled).
    pub fn voxel_m(&self, stage: usize) -> f32 {
        self.base_voxel_m * 2f32.powi(stage as i32)
    }

    /// Search radius of stage `stage` in m: `base_voxel_m * radius_factor * 2^stage`, computed in
    /// f64 (as the Python config) and rounded to f32 (as the C++ search).
    pub fn radius_m(&self, stage: usize) -> f32 {
        (f64::from(self.base_voxel_m) * f64::from(self.radius_factor) * 2f64.powi(stage as i32))
            as f32
    }

    /// Checks the parameters: positive finite voxel and factor, at least one stage, limits >= 1.
    pub fn validate(&self) -> Result<()> {
        check_positive("base_voxel_m", self.base_voxel_m)?;
        check_positive("radius_factor", self.radius_factor)?;
        if self.neighbour_limits.is_empty() {
            return Err(invalid(
                "neighbour_limits",
                "[]",
                "the pyramid needs at least one stage",
            ));
        }
        if let Some(stage) = self.neighbour_limits.iter().position(|&l| l == 0) {
            return Err(invalid(
                "neighbour_limits",
                format!("{:?}", self.neighbour_limits),
                &format!("the limit of stage {stage} is 0; every stage needs at least 1"),
            ));
        }
        let last = self.num_stages() - 1;
        if !(self.radius_m(last) * 2.0).is_finite() || self.radius_m(0) <= 0.0 {
            return Err(invalid(
                "radius_factor",
                self.radius_factor,
                "the stage radii overflow or underflow f32",
            ));
        }
        Ok(())
    }
}

/// A dense radius-neighbour table: `(n_queries, width)` row-major, pad = `n_support`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NeighbourTable {
    /// Number of query rows.
    pub n_queries: usize,
    /// Number of columns (<= the stage's limit).
    pub width: usize,
    /// Number of support points; also the pad index.
    pub n_support: usize,
    /// `(n_queries, width)` row-major indices into the support points, ascending by distance
    /// (ties by index), then padded with `n_support`.
    pub indices: Vec<i64>,
}

impl NeighbourTable {
    /// The pad index (= number of support points).
    pub fn pad_index(&self) -> i64 {
        self.n_support as i64
    }

    /// Row `q` (`width` entries). Panics if `q >= n_queries`, like slice indexing.
    pub fn row(&self, q: usize) -> &[i64] {
        &self.indices[q * self.width..(q + 1) * self.width]
    }

    /// Number of real (non-pad) neighbours in row `q`. Panics if `q >= n_queries`.
    pub fn row_count(&self, q: usize) -> usize {
        let pad = self.pad_index();
        self.row(q).iter().take_while(|&&i| i != pad).count()
    }

    /// The table of `queries` among the points of `tree` (`n_support` of them) within
    /// `radius_m`, at most `limit` wide.
    fn search(
        tree: &KdTree3,
        queries: &[[f32; 3]],
        radius_m: f32,
        limit: usize,
        n_support: usize,
        width_rule: TableWidth,
    ) -> Self {
        let fit_widest = width_rule == TableWidth::Reference;
        let table =
            tree.within_batch_padded(queries, radius_m, limit, n_support as i64, fit_widest);
        Self {
            n_queries: queries.len(),
            width: table.width,
            n_support,
            indices: table.indices,
        }
    }
}

/// The graph pyramid of one cloud.
#[derive(Debug, Clone, PartialEq)]
pub struct GraphPyramid {
    /// `points[i]`: `(n_i, 3)` stage-`i` points in m (stage 0 = the input).
    pub points: Vec<Vec<[f32; 3]>>,
    /// `neighbours[i]`: `(n_i, w)` stage `i` among stage `i` within `r_i`, pad = `n_i`.
    pub neighbours: Vec<NeighbourTable>,
    /// `subsampling[i]`: `(n_{i+1}, w)` stage `i + 1` among stage `i` within `r_i`, pad = `n_i`.
    pub subsampling: Vec<NeighbourTable>,
    /// `upsampling[i]`: `(n_i, w)` stage `i` among stage `i + 1` within `2 r_i`, pad = `n_{i+1}`.
    pub upsampling: Vec<NeighbourTable>,
    /// `radii_m[i]` = `r_i`, the search radius of stage `i`, m.
    pub radii_m: Vec<f32>,
}

impl GraphPyramid {
    /// Builds the pyramid of `points` (stage 0, m): subsampled stages, then the radius tables.
    ///
    /// Cost: dominated by the ten radius searches ([`KdTree3::within_batch_padded`],
    /// parallel); `glass bench geometry` times it as `pyramid_30k`.
    ///
    /// Errors: invalid config (no stage, a zero limit, bad voxel or factor), empty cloud, a
    /// non-finite point.
    pub fn build(points: &[[f32; 3]], config: &PyramidConfig) -> Result<GraphPyramid> {
        config.validate()?;
        check_cloud(points, "graph pyramid input")?;
        let mut stages = Vec::with_capacity(config.num_stages());
        stages.push(points.to_vec());
        for stage in 1..config.num_stages() {
            let next = voxel_downsample(
                &stages[stage - 1],
                config.voxel_m(stage),
                config.grid_anchor,
                config.cell_order,
            )?;
            stages.push(next);
        }
        Self::tables(stages, config)
    }

    /// The radius tables over given stage points (`stages[i]` = stage `i`, m), e.g. the
    /// reference's own stages. Subsampling is not checked: any non-empty finite clouds work.
    ///
    /// Errors: invalid config, `stages.len() != config.num_stages()`, an empty stage or a
    /// non-finite point.
    pub fn from_stages(stages: Vec<Vec<[f32; 3]>>, config: &PyramidConfig) -> Result<GraphPyramid> {
        config.validate()?;
        if stages.len() != config.num_stages() {
            return Err(invalid(
                "stages",
                stages.len(),
                &format!("the config has {} stages", config.num_stages()),
            ));
        }
        for stage in &stages {
            check_cloud(stage, "graph pyramid stage")?;
        }
        Self::tables(stages, config)
    }

    /// Number of stages.
    pub fn num_stages(&self) -> usize {
        self.points.len()
    }

    fn tables(stages: Vec<Vec<[f32; 3]>>, config: &PyramidConfig) -> Result<GraphPyramid> {
        let num_stages = stages.len();
        let trees: Vec<KdTree3> = stages
            .par_iter()
            .map(|s| KdTree3::new(s))
            .collect::<Result<_>>()?;
        let limits = &config.neighbour_limits;
        let width = config.table_width;
        let radii_m: Vec<f32> = (0..num_stages).map(|i| config.radius_m(i)).collect();
        let search = |tree: usize, queries: usize, radius_m: f32, limit: usize| {
            let n_support = stages[tree].len();
            NeighbourTable::search(
                &trees[tree],
                &stages[queries],
                radius_m,
                limit,
                n_support,
                width,
            )
        };
        let neighbours = (0..num_stages)
            .map(|i| search(i, i, radii_m[i], limits[i]))
            .collect();
        let subsampling = (0..num_stages - 1)
            .map(|i| search(i, i + 1, radii_m[i], limits[i]))
            .collect();
        let upsampling = (0..num_stages - 1)
            .map(|i| search(i + 1, i, radii_m[i + 1], limits[i + 1]))
            .collect();
        Ok(GraphPyramid {
            points: stages,
            neighbours,
            subsampling,
            upsampling,
            radii_m,
        })
    }
}

/// Options of the neighbour-limit calibration (vision3d's defaults).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationOptions {
    /// Fraction of neighbourhoods a limit keeps whole (0.8).
    pub keep_ratio: f64,
    /// Samples are read until every stage has more than this many counted neighbourhoods (2000).
    pub sample_threshold: usize,
}

impl Default for CalibrationOptions {
    fn default() -> Self {
        Self {
            keep_ratio: 0.8,
            sample_threshold: 2000,
        }
    }
}

/// Calibrated neighbour limits and the histograms they come from; save it with the model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NeighbourCalibration {
    /// One limit per stage.
    pub neighbour_limits: Vec<usize>,
    /// Base voxel the calibration ran with, m.
    pub base_voxel_m: f32,
    /// Radius factor the calibration ran with.
    pub radius_factor: f32,
    /// [`CalibrationOptions::keep_ratio`] used.
    pub keep_ratio: f64,
    /// [`CalibrationOptions::sample_threshold`] used.
    pub sample_threshold: usize,
    /// Histogram length `ceil(4/3 pi (radius_factor + 1)^3)` (180 for 2D3D-MATR).
    pub hist_n: usize,
    /// Samples read before the threshold was passed (or all of them).
    pub samples_used: usize,
    /// `(num_stages, hist_n)`: `histograms[i][c]` = number of stage-`i` points with exactly `c`
    /// neighbours within `r_i` (counts of `hist_n` or more are not counted, as in the reference).
    pub histograms: Vec<Vec<u64>>,
}

/// `ceil(4/3 pi (radius / voxel + 1)^3)`: the reference's bound on a neighbourhood's size.
pub fn histogram_len(radius_factor: f32) -> usize {
    let r = f64::from(radius_factor) + 1.0;
    (4.0 / 3.0 * std::f64::consts::PI * r * r * r).ceil() as usize
}

impl NeighbourCalibration {
    /// Calibrates the neighbour limits of `config`'s pyramid (its voxel, radius factor, number of
    /// stages, anchor and order; its limit values are not used) on `samples`, faithfully to
    /// vision3d's `calibrate_neighbors_pack_mode`:
    /// 1. `hist_n = ceil(4/3 pi (r_0 / v + 1)^3)`;
    /// 2. for each sample in turn: build its stages, count each stage point's neighbours within
    ///    `r_i` (capped at `hist_n`), add the counts below `hist_n` to stage `i`'s histogram; stop
    ///    once every stage's histogram holds more than `sample_threshold` entries;
    /// 3. `limit_i` = the number of bins `c` whose cumulative count is `< keep_ratio * total_i`,
    ///    i.e. the smallest neighbour count that covers `keep_ratio` of the neighbourhoods.
    ///
    /// The samples are what the training loader gives (the reference calibrates on the augmented
    /// training set). Errors: no sample, an invalid sample cloud, bad options or config, or a stage
    /// whose limit comes out 0.
    pub fn calibrate<I, S>(
        samples: I,
        config: &PyramidConfig,
        options: &CalibrationOptions,
    ) -> Result<NeighbourCalibration>
    where
        I: IntoIterator<Item = S>,
        S: AsRef<[[f32; 3]]>,
    {
        let hist_n = histogram_len(config.radius_factor);
        let counting = PyramidConfig {
            neighbour_limits: vec![hist_n; config.num_stages()],
            ..config.clone()
        };
        counting.validate()?;
        if !(options.keep_ratio.is_finite()
            && options.keep_ratio > 0.0
            && options.keep_ratio <= 1.0)
        {
            return Err(invalid(
                "keep_ratio",
                options.keep_ratio,
                "must be in (0, 1]",
            ));
        }
        let num_stages = counting.num_stages();
        let mut histograms = vec![vec![0u64; hist_n]; num_stages];
        let mut samples_used = 0;
        for sample in samples {
            let points = sample.as_ref();
            check_cloud(points, "calibration sample")?;
            let mut stage = points.to_vec();
            for (i, hist) in histograms.iter_mut().enumerate() {
                if i > 0 {
                    stage = voxel_downsample(
                        &stage,
                        counting.voxel_m(i),
                        counting.grid_anchor,
                        counting.cell_order,
                    )?;
                }
                let tree = KdTree3::new(&stage)?;
                let lists = tree.within_batch(&stage, counting.radius_m(i), Some(hist_n));
                for list in &lists {
                    if let Some(bin) = hist.get_mut(list.len()) {
                        *bin += 1;
                    }
                }
            }
            samples_used += 1;
            let fewest = histograms
                .iter()
                .map(|h| h.iter().sum::<u64>())
                .min()
                .unwrap_or(0);
            if fewest > options.sample_threshold as u64 {
                break;
            }
        }
        if samples_used == 0 {
            return Err(invalid(
                "samples",
                0,
                "the calibration needs at least one sample",
            ));
        }
        let neighbour_limits: Vec<usize> = histograms
            .iter()
            .map(|h| limit_from_histogram(h, options.keep_ratio))
            .collect();
        let calibration = NeighbourCalibration {
            neighbour_limits,
            base_voxel_m: config.base_voxel_m,
            radius_factor: config.radius_factor,
            keep_ratio: options.keep_ratio,
            sample_threshold: options.sample_threshold,
            hist_n,
            samples_used,
            histograms,
        };
        calibration.validate()?;
        Ok(calibration)
    }

    /// Checks internal consistency: limits >= 1, one histogram of `hist_n` bins per stage.
    pub fn validate(&self) -> Result<()> {
        if self.neighbour_limits.is_empty() {
            return Err(invalid(
                "neighbour_limits",
                "[]",
                "a calibration has at least one stage",
            ));
        }
        if let Some(stage) = self.neighbour_limits.iter().position(|&l| l == 0) {
            return Err(invalid(
                "neighbour_limits",
                format!("{:?}", self.neighbour_limits),
                &format!("the limit of stage {stage} is 0 (no neighbourhood was counted)"),
            ));
        }
        let shape_ok = self.histograms.len() == self.neighbour_limits.len()
            && self.histograms.iter().all(|h| h.len() == self.hist_n);
        if !shape_ok {
            return Err(invalid(
                "histograms",
                format!("{} histograms", self.histograms.len()),
                &format!(
                    "expected {} histograms of {} bins",
                    self.neighbour_limits.len(),
                    self.hist_n
                ),
            ));
        }
        check_positive("base_voxel_m", self.base_voxel_m)?;
        check_positive("radius_factor", self.radius_factor)?;
        Ok(())
    }

    /// Writes the calibration as JSON, atomically (a temporary file in the same folder, then a
    /// rename), so a reader never sees a half-written file.
    pub fn save_json(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let io_err = |source| GeometryError::Io {
            path: path.to_owned(),
            source,
        };
        let text = serde_json::to_string_pretty(self)
            .map_err(|e| io_err(std::io::Error::other(e.to_string())))?;
        let file_name = path
            .file_name()
            .ok_or_else(|| io_err(std::io::Error::other("the path has no file name")))?;
        let mut tmp_name = std::ffi::OsString::from(".");
        tmp_name.push(file_name);
        tmp_name.push(format!(".tmp.{}", std::process::id()));
        let tmp = path.with_file_name(tmp_name);
        let write = || -> std::io::Result<()> {
            let mut file = std::fs::File::create(&tmp)?;
            file.write_all(text.as_bytes())?;
            file.write_all(b"\n")?;
            file.sync_all()?;
            std::fs::rename(&tmp, path)
        };
        write().map_err(|e| {
            // Best effort: leave no temporary file behind.
            let _ = std::fs::remove_file(&tmp);
            io_err(e)
        })
    }

    /// Reads a calibration written by [`Self::save_json`] and validates it; errors name the file.
    pub fn load_json(path: impl AsRef<Path>) -> Result<NeighbourCalibration> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| GeometryError::Io {
            path: path.to_owned(),
            source,
        })?;
        let calibration: NeighbourCalibration =
            serde_json::from_str(&text).map_err(|e| GeometryError::ParseFile {
                path: path.to_owned(),
                reason: e.to_string(),
            })?;
        calibration
            .validate()
            .map_err(|e| GeometryError::ParseFile {
                path: path.to_owned(),
                reason: e.to_string(),
            })?;
        Ok(calibration)
    }
}

/// `sum(cumsum(hist) < keep_ratio * total)`: the reference's limit rule.
fn limit_from_histogram(hist: &[u64], keep_ratio: f64) -> usize {
    let total: u64 = hist.iter().sum();
    let bound = keep_ratio * total as f64;
    let mut cumulative = 0u64;
    hist.iter()
        .filter(|&&h| {
            cumulative += h;
            (cumulative as f64) < bound
        })
        .count()
}

fn invalid(name: &'static str, value: impl ToString, reason: &str) -> GeometryError {
    GeometryError::InvalidParameter {
        name,
        value: value.to_string(),
        reason: reason.to_owned(),
    }
}

fn check_positive(name: &'static str, value: f32) -> Result<()> {
    if !(value.is_finite() && value > 0.0) {
        return Err(invalid(name, value, "must be finite and > 0"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::seq::SliceRandom;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn limit_rule_matches_numpy() {
        // np.sum(np.cumsum(h) < 0.8 * h.sum()) for h = [0, 1, 3, 4, 2]: cumsum 0 1 4 8 10, bound 8.
        assert_eq!(limit_from_histogram(&[0, 1, 3, 4, 2], 0.8), 3);
        assert_eq!(limit_from_histogram(&[0, 0, 10], 0.8), 2);
        assert_eq!(limit_from_histogram(&[0; 5], 0.8), 0);
        assert_eq!(histogram_len(2.5), 180);
    }

    #[test]
    fn radii_and_voxels_follow_the_reference() {
        let c = PyramidConfig::matr(BENCH_NEIGHBOUR_LIMITS);
        assert_eq!(c.num_stages(), 4);
        let radii: Vec<f32> = (0..4).map(|i| c.radius_m(i)).collect();
        assert_eq!(radii, vec![0.0625, 0.125, 0.25, 0.5]);
        let voxels: Vec<f32> = (1..4).map(|i| c.voxel_m(i)).collect();
        assert_eq!(voxels, vec![0.05f32, 0.1, 0.2]);
        // The C++ receives float(0.025 * 2^i) from Python's doubles: the same values.
        assert_eq!(voxels[0], 0.05f64 as f32);
        assert_eq!(voxels[2], 0.2f64 as f32);
    }

    #[test]
    fn zero_width_tables_are_allowed() {
        // Queries 10 m from the three support points: no neighbours within 1 m.
        let tree = KdTree3::new(&[[0.0; 3], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0]]).unwrap();
        let far = [[10.0, 0.0, 0.0], [0.0, 10.0, 0.0]];
        let t = NeighbourTable::search(&tree, &far, 1.0, 5, 3, TableWidth::Limit);
        assert_eq!(t.indices, vec![3; 10]);
        assert_eq!(t.row_count(1), 0);
        let t = NeighbourTable::search(&tree, &far, 1.0, 5, 3, TableWidth::Reference);
        assert_eq!((t.n_queries, t.width, t.indices.len()), (2, 0, 0));
    }

    /// Random points on three planes of a 1.2 m box corner, 2 mm noise.
    fn corner_cloud(n: usize, seed: u64) -> Vec<[f32; 3]> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|i| {
                let (a, b) = (rng.random_range(0.0..1.2f32), rng.random_range(0.0..1.2f32));
                let e = rng.random_range(-0.002..0.002f32);
                match i % 3 {
                    0 => [a, b, e],
                    1 => [a, e, b],
                    _ => [e, a, b],
                }
            })
            .collect()
    }

    fn sq(a: [f32; 3], b: [f32; 3]) -> f32 {
        (0..3).map(|k| (a[k] - b[k]) * (a[k] - b[k])).sum()
    }

    /// Checks one table against brute force: pad, width, sorted rows, the nearest within radius.
    fn check_table(
        t: &NeighbourTable,
        queries: &[[f32; 3]],
        support: &[[f32; 3]],
        radius_m: f32,
        limit: usize,
    ) {
        assert_eq!(t.n_queries, queries.len());
        assert_eq!(t.pad_index(), support.len() as i64);
        assert_eq!(t.indices.len(), t.n_queries * t.width);
        assert!(t.width <= limit);
        let r2 = radius_m * radius_m;
        let mut widest = 0;
        for (q, &query) in queries.iter().enumerate() {
            let row = t.row(q);
            let n = t.row_count(q);
            assert!(
                row[n..].iter().all(|&i| i == t.pad_index()),
                "pads only at the end"
            );
            let mut inside: Vec<(f32, i64)> = support
                .iter()
                .enumerate()
                .map(|(j, &p)| (sq(query, p), j as i64))
                .filter(|&(d, _)| d <= r2 * (1.0 + 1e-6))
                .collect();
            inside.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            assert_eq!(n, inside.len().min(t.width), "row {q}");
            let dists: Vec<f32> = row[..n]
                .iter()
                .map(|&i| sq(query, support[i as usize]))
                .collect();
            assert!(dists.windows(2).all(|w| w[0] <= w[1]), "row {q} not sorted");
            // The kept entries are the nearest: the last kept is no farther than the first dropped.
            if let (Some(&last), Some(&(dropped, _))) = (dists.last(), inside.get(n)) {
                assert!(last <= dropped);
            }
            widest = widest.max(inside.len().min(limit));
        }
        assert_eq!(t.width, widest, "reference width = min(limit, largest row)");
    }

    #[test]
    fn tables_are_padded_sorted_and_truncated_to_the_limits() {
        let cloud = corner_cloud(2500, 1);
        let limits = [7, 9, 12, 15];
        let config = PyramidConfig::matr(limits);
        let p = GraphPyramid::build(&cloud, &config).unwrap();
        assert_eq!(p.num_stages(), 4);
        assert_eq!(p.points[0], cloud);
        assert_eq!(
            (p.neighbours.len(), p.subsampling.len(), p.upsampling.len()),
            (4, 3, 3)
        );
        for i in 1..4 {
            assert!(
                p.points[i].len() < p.points[i - 1].len(),
                "stage {i} is subsampled"
            );
        }
        for (i, (t, &limit)) in p.neighbours.iter().zip(&limits).enumerate() {
            check_table(t, &p.points[i], &p.points[i], p.radii_m[i], limit);
            // A point is its own first neighbour (no duplicate points here).
            assert!((0..t.n_queries).all(|q| t.row(q)[0] == q as i64));
        }
        for i in 0..3 {
            let (s, u) = (&p.subsampling[i], &p.upsampling[i]);
            check_table(s, &p.points[i + 1], &p.points[i], p.radii_m[i], limits[i]);
            check_table(
                u,
                &p.points[i],
                &p.points[i + 1],
                2.0 * p.radii_m[i],
                limits[i + 1],
            );
        }
        // Fixed-width tables: same rows, padded to the limit.
        let fixed = PyramidConfig {
            table_width: TableWidth::Limit,
            ..config
        };
        let q = GraphPyramid::build(&cloud, &fixed).unwrap();
        for ((a, b), &limit) in q.neighbours.iter().zip(&p.neighbours).zip(&limits) {
            assert_eq!(a.width, limit);
            for r in 0..a.n_queries {
                assert_eq!(&a.row(r)[..b.width], b.row(r));
                assert!(a.row(r)[b.width..].iter().all(|&i| i == a.pad_index()));
            }
        }
    }

    #[test]
    fn bad_input_is_a_typed_error() {
        let config = PyramidConfig::matr(BENCH_NEIGHBOUR_LIMITS);
        assert!(matches!(
            GraphPyramid::build(&[], &config),
            Err(GeometryError::EmptyCloud { .. })
        ));
        let nan = [[0.0, 0.0, 0.0], [f32::NAN, 0.0, 0.0]];
        assert!(matches!(
            GraphPyramid::build(&nan, &config),
            Err(GeometryError::NonFinitePoint { index: 1, .. })
        ));
        let cloud = corner_cloud(100, 2);
        let zero = PyramidConfig::matr([5, 0, 20, 25]);
        let err = GraphPyramid::build(&cloud, &zero).unwrap_err();
        assert!(matches!(
            err,
            GeometryError::InvalidParameter {
                name: "neighbour_limits",
                ..
            }
        ));
        assert!(err.to_string().contains("stage 1"), "{err}");
        let no_stage = PyramidConfig {
            neighbour_limits: vec![],
            ..config.clone()
        };
        assert!(GraphPyramid::build(&cloud, &no_stage).is_err());
        for bad in [0.0, -0.025, f32::NAN, f32::INFINITY] {
            let c = PyramidConfig {
                base_voxel_m: bad,
                ..config.clone()
            };
            assert!(matches!(
                GraphPyramid::build(&cloud, &c),
                Err(GeometryError::InvalidParameter {
                    name: "base_voxel_m",
                    ..
                })
            ));
            let c = PyramidConfig {
                radius_factor: bad,
                ..config.clone()
            };
            assert!(GraphPyramid::build(&cloud, &c).is_err());
        }
        assert!(GraphPyramid::from_stages(vec![cloud.clone()], &config).is_err());
        let stages = vec![cloud.clone(), cloud.clone(), vec![], cloud.clone()];
        assert!(matches!(
            GraphPyramid::from_stages(stages, &config),
            Err(GeometryError::EmptyCloud { .. })
        ));
        // A single-point cloud is fine: every stage holds that point.
        let p = GraphPyramid::build(&[[1.0, 2.0, 3.0]], &config).unwrap();
        assert!(p.points.iter().all(|s| s == &vec![[1.0, 2.0, 3.0]]));
        assert!(p.neighbours.iter().all(|t| t.indices == vec![0]));
    }

    /// A 3.2 m x 3.2 m plane sampled on a 2.5 cm lattice (1 mm jitter) placed so that every
    /// stage's voxels hold whole 2^i x 2^i blocks (in z, 1.0125 m is >= 12.5 mm from every voxel
    /// boundary): stage i is again a lattice (spacing 2.5 cm * 2^i) and an interior point has
    /// exactly the 21 lattice points with a^2 + b^2 <= 2.5^2 within r_i.
    fn lattice_sample(seed: u64) -> Vec<[f32; 3]> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let shift = [rng.random_range(-5..5), rng.random_range(-5..5)].map(|k| k as f32 * 0.2);
        let mut points: Vec<[f32; 3]> = (0..128)
            .flat_map(|a| (0..128).map(move |b| (a, b)))
            .map(|(a, b)| {
                let jitter = |rng: &mut ChaCha8Rng| rng.random_range(-0.001..0.001f32);
                [
                    shift[0] + 0.00625 + 0.025 * a as f32 + jitter(&mut rng),
                    shift[1] + 0.00625 + 0.025 * b as f32 + jitter(&mut rng),
                    1.0125 + jitter(&mut rng),
                ]
            })
            .collect();
        points.shuffle(&mut rng);
        points
    }

    #[test]
    fn calibration_gives_stable_limits_and_round_trips_through_json() {
        let config = PyramidConfig::matr(BENCH_NEIGHBOUR_LIMITS);
        let options = CalibrationOptions::default();
        let run = |first_seed: u64| {
            let samples = (first_seed..first_seed + 20).map(lattice_sample);
            NeighbourCalibration::calibrate(samples, &config, &options).unwrap()
        };
        let a = run(0);
        // Stage 3 has 16 x 16 = 256 points per sample: 8 samples pass the 2000 threshold.
        assert_eq!(a.samples_used, 8);
        assert_eq!(a.hist_n, 180);
        assert_eq!(a.neighbour_limits, vec![21; 4]);
        for h in &a.histograms {
            assert_eq!(h.iter().sum::<u64>() % 8, 0);
            assert_eq!(
                h.iter().skip(22).sum::<u64>(),
                0,
                "no point has more than 21"
            );
        }
        let b = run(100);
        assert_eq!(
            b.neighbour_limits, a.neighbour_limits,
            "stable across sample sets"
        );

        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("neighbour_limits.json");
        a.save_json(&path).unwrap();
        let back = NeighbourCalibration::load_json(&path).unwrap();
        assert_eq!(back, a);
        let leftovers: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(leftovers.len(), 1, "no temporary file left behind");
        // Overwrite in place.
        b.save_json(&path).unwrap();
        assert_eq!(NeighbourCalibration::load_json(&path).unwrap(), b);

        let reused = config.with_calibration(&back).unwrap();
        assert_eq!(reused.neighbour_limits, vec![21; 4]);
        let other = PyramidConfig {
            base_voxel_m: 0.03,
            ..config.clone()
        };
        assert!(other.with_calibration(&back).is_err());

        // Bad files name the file.
        std::fs::write(&path, "{ not json").unwrap();
        let err = NeighbourCalibration::load_json(&path).unwrap_err();
        assert!(matches!(err, GeometryError::ParseFile { .. }));
        assert!(err.to_string().contains("neighbour_limits.json"), "{err}");
        let mut zero = a.clone();
        zero.neighbour_limits[2] = 0;
        std::fs::write(&path, serde_json::to_string(&zero).unwrap()).unwrap();
        assert!(matches!(
            NeighbourCalibration::load_json(&path),
            Err(GeometryError::ParseFile { .. })
        ));
        assert!(matches!(
            NeighbourCalibration::load_json(dir.path().join("missing.json")),
            Err(GeometryError::Io { .. })
        ));
        assert!(matches!(
            a.save_json(dir.path().join("no/such/dir/x.json")),
            Err(GeometryError::Io { .. })
        ));
    }

    #[test]
    fn calibration_rejects_bad_input() {
        let config = PyramidConfig::matr(BENCH_NEIGHBOUR_LIMITS);
        let options = CalibrationOptions::default();
        let none: Vec<Vec<[f32; 3]>> = vec![];
        assert!(matches!(
            NeighbourCalibration::calibrate(none, &config, &options),
            Err(GeometryError::InvalidParameter {
                name: "samples",
                ..
            })
        ));
        let empty: Vec<Vec<[f32; 3]>> = vec![vec![]];
        assert!(matches!(
            NeighbourCalibration::calibrate(empty, &config, &options),
            Err(GeometryError::EmptyCloud { .. })
        ));
        for keep_ratio in [0.0, 1.5, f64::NAN] {
            let o = CalibrationOptions {
                keep_ratio,
                ..options
            };
            let r = NeighbourCalibration::calibrate([corner_cloud(50, 3)], &config, &o);
            assert!(matches!(
                r,
                Err(GeometryError::InvalidParameter {
                    name: "keep_ratio",
                    ..
                })
            ));
        }
        // Too few samples for the threshold: all of them are used, as in the reference.
        let c = NeighbourCalibration::calibrate([corner_cloud(300, 4)], &config, &options).unwrap();
        assert_eq!(c.samples_used, 1);
        assert!(c.neighbour_limits.iter().all(|&l| l >= 1));
    }
}
