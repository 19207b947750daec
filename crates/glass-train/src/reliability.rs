//! When a registration is not to be trusted: a calibrated success probability beside every pose.
//!
//! PnP-RANSAC's own `confidence` is its stopping rule (the chance that one sample was
//! all-inlier, *given* the inlier ratio it found): it reads 0.999 for a pose metres off that 8
//! matches agree on. What a user needs is P(RMSE < 0.1 m), the paper's registration criterion.
//! It is estimated here from what the pipeline knows without ground truth, the [`Signals`] of a
//! registration, by a logistic regression whose score is then mapped to a probability by an
//! isotonic (monotone) fit ([`Calibration`]), both fitted on evaluated pairs whose truth is
//! known (`glass eval --pairs-csv`, then `glass calibrate`), and stored in the
//! checkpoint's metadata under [`CALIBRATION_KEY`], so that the probability travels with the
//! weights it belongs to (re-training or averaging writes a checkpoint without it).
//!
//! The signals, each chosen because a failed registration shows it:
//! - `inliers` and `inlier_ratio`: few, or a small share of, matches agree on the pose;
//! - `mean_inlier_score`: the network's own match scores of the agreeing matches;
//! - `rms_reprojection_px`: how tightly they agree;
//! - `pose_spread_m`: how far a second PnP-RANSAC on the same matches (another seed) moves the
//!   inlier points: a consensus that is chance flips between hypotheses;
//! - `inlier_pixel_spread`: the inliers' spread over the image (std of their pixels over the
//!   focal length): a pose fixed by a corner of the image is poorly constrained;
//! - `tight_inlier_ratio`: the share of all matches within [`TIGHT_THRESHOLD_PX`] of their
//!   projection under the pose: on the places a model has seen, the poses that miss by 10-25
//!   cm still have 85-92 % inliers at the 8 px of RANSAC, so a tighter count is what tells them;
//! - `bootstrap_spread_m`: how far the inlier points move when the pose is refined on
//!   resamples of its inliers (seeded): the pose's own uncertainty under its residuals, large
//!   where the matches leave a direction (often the depth) poorly fixed.

use std::collections::HashMap;
use std::path::Path;

use glass_geometry::pnp::{refine_pose_lm, solve_pnp_ransac, LmOptions, PnpRansacOptions};
use glass_geometry::{Intrinsics, Pixel, Se3};
use glass_model::checkpoint::{read_tensor_file, write_tensor_file};
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{bad, Result, TrainError};
use crate::pipeline::Registration;

/// Metadata key of the calibration (JSON of [`Calibration`]) in a checkpoint.
pub const CALIBRATION_KEY: &str = "glass.reliability";

/// The registration criterion the probability is of: RMSE below this, metres (the paper's).
pub const SUCCESS_RMSE_M: f64 = 0.1;

/// Seed offset of the second PnP-RANSAC of [`Signals::pose_spread_m`].
const SPREAD_SEED_OFFSET: u64 = 0x9e37_79b9_7f4a_7c15;

/// Reprojection threshold of [`Signals::tight_inlier_ratio`], pixels of the network image.
pub const TIGHT_THRESHOLD_PX: f64 = 2.0;

/// Resamples of [`Signals::bootstrap_spread_m`].
const BOOTSTRAP_RESAMPLES: usize = 8;

/// The cap of [`Signals::pose_spread_m`] when the second RANSAC finds no pose (metres).
pub const MAX_POSE_SPREAD_M: f64 = 10.0;

/// What a registration says about itself, without ground truth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Signals {
    /// Pixel-point matches given to PnP-RANSAC.
    pub correspondences: usize,
    /// PnP-RANSAC inliers of the pose.
    pub inliers: usize,
    /// `inliers / correspondences`.
    pub inlier_ratio: f64,
    /// Mean match score (the network's cosine) of the inliers.
    pub mean_inlier_score: f64,
    /// RMS reprojection error of the inliers, pixels of the network image.
    pub rms_reprojection_px: f64,
    /// Mean distance, metres, between the inlier points moved by the pose and by a second
    /// PnP-RANSAC's pose (another seed) on the same matches; [`MAX_POSE_SPREAD_M`] when that
    /// finds none.
    pub pose_spread_m: f64,
    /// Standard deviation of the inlier pixels (both axes together) over the focal length.
    pub inlier_pixel_spread: f64,
    /// Mean distance, metres, between the inlier points moved by the pose and by the pose
    /// refined (Levenberg-Marquardt) on a resample with replacement of its inliers, over
    /// [`BOOTSTRAP_RESAMPLES`] seeded resamples (capped at [`MAX_POSE_SPREAD_M`]).
    pub bootstrap_spread_m: f64,
    /// Share of all the matches whose projection under the pose lies within
    /// [`TIGHT_THRESHOLD_PX`] of their pixel.
    pub tight_inlier_ratio: f64,
}

/// The feature names, in the order of [`Signals::features`].
pub const FEATURE_NAMES: [&str; 8] = [
    "ln(1 + inliers)",
    "inlier_ratio",
    "mean_inlier_score",
    "ln(1 + rms_reprojection_px)",
    "ln(0.001 + pose_spread_m)",
    "inlier_pixel_spread",
    "ln(0.001 + bootstrap_spread_m)",
    "tight_inlier_ratio",
];

impl Signals {
    /// The signals of `registration` (its pose and its correspondences, network-image pixels
    /// with `intrinsics`), or `None` without a pose. Runs PnP-RANSAC once more (`pnp` with
    /// another seed) for the pose spread.
    pub fn of(
        registration: &Registration,
        intrinsics: &Intrinsics,
        pnp: &PnpRansacOptions,
    ) -> Option<Signals> {
        let pose = registration.pose.as_ref().ok()?;
        let c = &registration.correspondences;
        let inliers: Vec<usize> = (0..c.pixels.len())
            .filter(|&i| pose.inlier_mask[i])
            .collect();
        let n = inliers.len().max(1) as f64;
        let mean_inlier_score = inliers.iter().map(|&i| f64::from(c.scores[i])).sum::<f64>() / n;
        let mean = |f: &dyn Fn(usize) -> f64| inliers.iter().map(|&i| f(i)).sum::<f64>() / n;
        let (mu, mv) = (mean(&|i| c.pixels[i].u), mean(&|i| c.pixels[i].v));
        let var = mean(&|i| (c.pixels[i].u - mu).powi(2) + (c.pixels[i].v - mv).powi(2));
        let second = PnpRansacOptions {
            seed: pnp.seed.wrapping_add(SPREAD_SEED_OFFSET),
            ..*pnp
        };
        let pose_spread_m = match solve_pnp_ransac(&c.points_m, &c.pixels, intrinsics, &second) {
            Err(_) => MAX_POSE_SPREAD_M,
            Ok(other) => {
                let points: Vec<[f32; 3]> = inliers.iter().map(|&i| c.points_m[i]).collect();
                mean_displacement_m(&points, &pose.cloud_to_camera, &other.cloud_to_camera)
                    .min(MAX_POSE_SPREAD_M)
            }
        };
        let points: Vec<[f32; 3]> = inliers.iter().map(|&i| c.points_m[i]).collect();
        let pixels: Vec<Pixel> = inliers.iter().map(|&i| c.pixels[i]).collect();
        let bootstrap_spread_m = bootstrap_spread_m(
            &points,
            &pixels,
            intrinsics,
            &pose.cloud_to_camera,
            pnp.seed,
        );
        let tight = c
            .points_m
            .iter()
            .zip(&c.pixels)
            .filter(|(p, px)| {
                let camera = pose.cloud_to_camera.apply(p.map(f64::from));
                intrinsics.project(camera, 1e-6).is_some_and(|q| {
                    (q.u - px.u).powi(2) + (q.v - px.v).powi(2)
                        <= TIGHT_THRESHOLD_PX * TIGHT_THRESHOLD_PX
                })
            })
            .count();
        Some(Signals {
            correspondences: c.pixels.len(),
            tight_inlier_ratio: tight as f64 / c.pixels.len().max(1) as f64,
            inliers: pose.inlier_count,
            inlier_ratio: pose.inlier_ratio,
            mean_inlier_score,
            rms_reprojection_px: pose.rms_reprojection_error_px,
            pose_spread_m,
            inlier_pixel_spread: var.sqrt() / intrinsics.fx,
            bootstrap_spread_m,
        })
    }

    /// The logistic regression's inputs, in the order of [`FEATURE_NAMES`].
    pub fn features(&self) -> [f64; 8] {
        [
            (1.0 + self.inliers as f64).ln(),
            self.inlier_ratio,
            self.mean_inlier_score,
            (1.0 + self.rms_reprojection_px).ln(),
            (0.001 + self.pose_spread_m.clamp(0.0, MAX_POSE_SPREAD_M)).ln(),
            self.inlier_pixel_spread,
            (0.001 + self.bootstrap_spread_m.clamp(0.0, MAX_POSE_SPREAD_M)).ln(),
            self.tight_inlier_ratio,
        ]
    }
}

/// [`Signals::bootstrap_spread_m`] of the pose `cloud_to_camera` on its inliers.
fn bootstrap_spread_m(
    points: &[[f32; 3]],
    pixels: &[Pixel],
    intrinsics: &Intrinsics,
    cloud_to_camera: &Se3,
    seed: u64,
) -> f64 {
    let n = points.len();
    if n < 4 {
        return MAX_POSE_SPREAD_M;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_add(SPREAD_SEED_OFFSET));
    let mut total = 0.0;
    for _ in 0..BOOTSTRAP_RESAMPLES {
        let pick: Vec<usize> = (0..n).map(|_| rng.random_range(0..n)).collect();
        let p: Vec<[f32; 3]> = pick.iter().map(|&i| points[i]).collect();
        let q: Vec<Pixel> = pick.iter().map(|&i| pixels[i]).collect();
        let refined = refine_pose_lm(&p, &q, intrinsics, cloud_to_camera, &LmOptions::default());
        total += mean_displacement_m(points, cloud_to_camera, &refined.cloud_to_camera);
    }
    (total / BOOTSTRAP_RESAMPLES as f64).min(MAX_POSE_SPREAD_M)
}

/// Mean distance between `points` moved by `a` and by `b`, metres.
fn mean_displacement_m(points: &[[f32; 3]], a: &Se3, b: &Se3) -> f64 {
    let sum: f64 = points
        .iter()
        .map(|p| {
            let p = p.map(f64::from);
            let (x, y) = (a.apply(p), b.apply(p));
            ((x[0] - y[0]).powi(2) + (x[1] - y[1]).powi(2) + (x[2] - y[2]).powi(2)).sqrt()
        })
        .sum();
    sum / points.len().max(1) as f64
}

/// A logistic regression of success (RMSE < 0.1 m) on the standardised [`Signals::features`],
/// with the threshold above which a pose is called reliable.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// [`FEATURE_NAMES`] when fitted: a file with other names is refused.
    pub features: Vec<String>,
    /// Per feature, the mean and standard deviation the inputs are standardised with.
    pub mean: Vec<f64>,
    /// See `mean`.
    pub std: Vec<f64>,
    /// Intercept of the logistic regression.
    pub bias: f64,
    /// Coefficient per standardised feature.
    pub weights: Vec<f64>,
    /// The isotonic map from the logistic score `z` to the probability, a step function:
    /// knots `(z_max, p)`, both increasing, `p` for every score up to `z_max` and above the
    /// previous knot's (the last `p` beyond the last knot). The
    /// logistic regression ranks the pairs; pooled over places a model has seen and scenes it
    /// fails on, its own sigmoid is too confident in the middle (ECE 0.11 on the Red Kitchen
    /// pairs), which this map, fitted on the same pairs, corrects.
    #[serde(default)]
    pub isotonic: Vec<(f64, f64)>,
    /// A pose is called reliable when its success probability is at least this.
    pub threshold: f64,
    /// What it was fitted on: per group (file stem), its pairs and its successes.
    pub fitted_on: Vec<FitGroup>,
}

/// One group of fitting pairs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitGroup {
    /// The group's name (the pairs CSV's file stem).
    pub name: String,
    /// Pairs fitted on (with a pose).
    pub pairs: usize,
    /// Of them, registered (RMSE < 0.1 m).
    pub successes: usize,
}

impl Calibration {
    /// P(RMSE < 0.1 m) of a registration with `signals`; 0 without a pose.
    pub fn probability(&self, signals: Option<&Signals>) -> f64 {
        let Some(s) = signals else { return 0.0 };
        let z = self.score(s);
        if self.isotonic.is_empty() {
            return sigmoid(z);
        }
        interpolate(&self.isotonic, z)
    }

    /// The logistic regression's score (log-odds) of `signals`.
    pub fn score(&self, signals: &Signals) -> f64 {
        let x = signals.features();
        self.bias
            + x.iter()
                .zip(&self.mean)
                .zip(&self.std)
                .zip(&self.weights)
                .map(|(((x, m), sd), w)| w * (x - m) / sd)
                .sum::<f64>()
    }

    /// Checks the calibration fits this build's signals (names, lengths, finite numbers).
    pub fn validate(&self) -> std::result::Result<(), String> {
        if self.features != FEATURE_NAMES {
            return Err(format!(
                "its features {:?} are not this build's {FEATURE_NAMES:?}: refit it with glass \
                 calibrate",
                self.features
            ));
        }
        let n = FEATURE_NAMES.len();
        if self.mean.len() != n || self.std.len() != n || self.weights.len() != n {
            return Err(format!("it needs {n} means, stds and weights"));
        }
        let numbers = self.mean.iter().chain(&self.weights).chain([&self.bias]);
        if !numbers.clone().all(|v| v.is_finite()) || !self.std.iter().all(|s| *s > 0.0) {
            return Err("it holds a non-finite number or a non-positive std".to_string());
        }
        let knots_ok = self
            .isotonic
            .windows(2)
            .all(|w| w[0].0 < w[1].0 && w[0].1 <= w[1].1)
            && self
                .isotonic
                .iter()
                .all(|(z, p)| z.is_finite() && (0.0..=1.0).contains(p));
        if !knots_ok {
            return Err("its isotonic knots are not increasing probabilities".to_string());
        }
        if !(0.0..=1.0).contains(&self.threshold) {
            return Err(format!("threshold {} is not in [0, 1]", self.threshold));
        }
        Ok(())
    }
}

/// The step function of `knots` at `z`: the `p` of the first knot whose `z_max` is at least
/// `z`, the last one's beyond. (Linear interpolation between block means gave the failures
/// spread across a wide first block probabilities up to its neighbour's.)
fn interpolate(knots: &[(f64, f64)], z: f64) -> f64 {
    let i = knots.partition_point(|k| k.0 < z).min(knots.len() - 1);
    knots[i].1
}

/// Isotonic regression of the outcomes on the scores (pool-adjacent-violators), as the steps of
/// [`interpolate`]: each pooled block's largest score and probability. The pairs enter in runs of [`isotonic_run`] consecutive
/// scores, so that no block is smaller than that: with a few hundred pairs, blocks of one or
/// two pairs make steps that the next pairs do not follow (on the Red Kitchen pairs, held-out
/// ECE 0.05-0.15 over split seeds without it). A block's probability is
/// (successes + 0.5) / (pairs + 1): a block of 5 failures says 8 %, not 0.
fn isotonic_knots(mut scored: Vec<(f64, bool)>) -> Vec<(f64, f64)> {
    scored.sort_by(|a, b| a.0.total_cmp(&b.0));
    let successes = scored.iter().filter(|s| s.1).count();
    let run = isotonic_run(successes, scored.len() - successes);
    // (largest score, successes, pairs) per block.
    let mut blocks: Vec<(f64, f64, f64)> = Vec::new();
    for chunk in scored.chunks(run) {
        let z = chunk[chunk.len() - 1].0;
        let y: f64 = chunk.iter().map(|c| f64::from(u8::from(c.1))).sum();
        blocks.push((z, y, chunk.len() as f64));
        while blocks.len() > 1 {
            let (b, a) = (blocks[blocks.len() - 1], blocks[blocks.len() - 2]);
            if a.1 / a.2 < b.1 / b.2 {
                break;
            }
            blocks.pop();
            let last = blocks.len() - 1;
            blocks[last] = (b.0, a.1 + b.1, a.2 + b.2);
        }
    }
    let mut knots: Vec<(f64, f64)> = blocks
        .iter()
        .map(|&(z, s, n)| (z, (s + 0.5) / (n + 1.0)))
        .collect();
    // The smoothing can put a small block above the next one: keep the map non-decreasing.
    for i in 1..knots.len() {
        knots[i].1 = knots[i].1.max(knots[i - 1].1);
    }
    knots.dedup_by(|b, a| b.0 <= a.0);
    knots
}

/// Pairs per run of [`isotonic_knots`]: a tenth of the rarer outcome's pairs, at least 1. (A
/// share of all pairs made runs of 59 for the Red Kitchen model, whose 1,400 failures in
/// other scenes left its 90 successes two runs.)
fn isotonic_run(successes: usize, failures: usize) -> usize {
    (successes.min(failures) / 10).max(1)
}

fn sigmoid(z: f64) -> f64 {
    if z >= 0.0 {
        1.0 / (1.0 + (-z).exp())
    } else {
        let e = z.exp();
        e / (1.0 + e)
    }
}

/// The calibration stored in the checkpoint at `path`, if it has one.
pub fn read_calibration(path: &Path) -> Result<Option<Calibration>> {
    let file = read_tensor_file(path)?;
    let Some(text) = file.metadata.get(CALIBRATION_KEY) else {
        return Ok(None);
    };
    let calibration: Calibration = serde_json::from_str(text).map_err(|e| {
        bad(format!(
            "{}: the reliability calibration in its metadata is malformed: {e}",
            path.display()
        ))
    })?;
    calibration.validate().map_err(|e| {
        bad(format!(
            "{}: the reliability calibration in its metadata: {e}",
            path.display()
        ))
    })?;
    Ok(Some(calibration))
}

/// Writes the checkpoint `weights` with `calibration` in its metadata to `out` (atomically;
/// the tensors and the other metadata unchanged, a previous calibration replaced).
pub fn write_calibrated(weights: &Path, calibration: &Calibration, out: &Path) -> Result<()> {
    let file = read_tensor_file(weights)?;
    let mut metadata: HashMap<String, String> = file.metadata;
    let json = serde_json::to_string(calibration).expect("a calibration holds numbers and names");
    metadata.insert(CALIBRATION_KEY.to_string(), json);
    write_tensor_file(out, &file.tensors, metadata)?;
    Ok(())
}

/// One pair to fit or check on: its signals (`None`: no pose) and whether it registered.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outcome {
    pub signals: Option<Signals>,
    pub success: bool,
}

/// L2 penalty of the fit, on the standardised coefficients (not the intercept), per pair.
const RIDGE_PER_PAIR: f64 = 1e-3;

/// Fits the logistic regression on the pairs with a pose (a pair without one has probability 0
/// by definition) by Newton's method with a small ridge, then picks the threshold: the lowest
/// of 0.50, 0.51, ..., 0.99 at which at least `precision_target` of the fitting pairs called
/// reliable registered (0.99 when none reaches it). Bad input with fewer than 10 posed pairs or
/// without both outcomes among them.
pub fn fit(groups: &[(String, Vec<Outcome>)], precision_target: f64) -> Result<Calibration> {
    let posed: Vec<(&Signals, bool)> = groups
        .iter()
        .flat_map(|(_, o)| o.iter())
        .filter_map(|o| o.signals.as_ref().map(|s| (s, o.success)))
        .collect();
    let successes = posed.iter().filter(|(_, y)| *y).count();
    if posed.len() < 10 || successes == 0 || successes == posed.len() {
        return Err(bad(format!(
            "{} pairs with a pose, {successes} of them registered: fitting needs at least 10, \
             with both successes and failures among them",
            posed.len()
        )));
    }
    let n = posed.len();
    let d = FEATURE_NAMES.len();
    let raw: Vec<[f64; 8]> = posed.iter().map(|(s, _)| s.features()).collect();
    let mean: Vec<f64> = (0..d)
        .map(|j| raw.iter().map(|x| x[j]).sum::<f64>() / n as f64)
        .collect();
    let std: Vec<f64> = (0..d)
        .map(|j| {
            let v = raw.iter().map(|x| (x[j] - mean[j]).powi(2)).sum::<f64>() / n as f64;
            if v.sqrt() > 1e-9 {
                v.sqrt()
            } else {
                1.0
            }
        })
        .collect();
    // Design matrix with the intercept in column 0.
    let x = DMatrix::from_fn(n, d + 1, |i, j| {
        if j == 0 {
            1.0
        } else {
            (raw[i][j - 1] - mean[j - 1]) / std[j - 1]
        }
    });
    let y = DVector::from_fn(n, |i, _| f64::from(u8::from(posed[i].1)));
    let lambda = RIDGE_PER_PAIR * n as f64;
    let mut beta = DVector::zeros(d + 1);
    for _ in 0..100 {
        let p = (&x * &beta).map(sigmoid);
        let w = p.map(|p| (p * (1.0 - p)).max(1e-12));
        let mut gradient = x.transpose() * (&y - &p);
        let mut hessian = x.transpose() * DMatrix::from_diagonal(&w) * &x;
        for j in 1..=d {
            gradient[j] -= lambda * beta[j];
            hessian[(j, j)] += lambda;
        }
        let step = hessian
            .cholesky()
            .ok_or_else(|| TrainError::Failed("the logistic fit's Hessian is singular".into()))?
            .solve(&gradient);
        beta += &step;
        if step.amax() < 1e-10 {
            break;
        }
    }
    let mut calibration = Calibration {
        features: FEATURE_NAMES.iter().map(|s| s.to_string()).collect(),
        mean,
        std,
        bias: beta[0],
        weights: beta.iter().skip(1).copied().collect(),
        isotonic: Vec::new(),
        threshold: 0.99,
        fitted_on: groups
            .iter()
            .map(|(name, o)| FitGroup {
                name: name.clone(),
                pairs: o.iter().filter(|o| o.signals.is_some()).count(),
                successes: o
                    .iter()
                    .filter(|o| o.signals.is_some() && o.success)
                    .count(),
            })
            .collect(),
    };
    calibration.isotonic = isotonic_knots(
        posed
            .iter()
            .map(|(s, y)| (calibration.score(s), *y))
            .collect(),
    );
    let outcomes: Vec<Outcome> = groups.iter().flat_map(|(_, o)| o.iter().copied()).collect();
    calibration.threshold = (50..100)
        .map(|t| f64::from(t) / 100.0)
        .find(|&t| {
            let table = ReliabilityTable::of(&calibration, &outcomes, t);
            table.reliable > 0 && table.precision() >= precision_target
        })
        .unwrap_or(0.99);
    Ok(calibration)
}

/// Number of equal-width probability bins of a [`ReliabilityTable`].
pub const BINS: usize = 10;

/// Predicted against observed success, in bins, and what `reliable` at a threshold gets right.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReliabilityTable {
    /// Pairs in the table (with and without a pose).
    pub pairs: usize,
    /// Of them, registered.
    pub successes: usize,
    /// The threshold `reliable` was called at.
    pub threshold: f64,
    /// Pairs called reliable, and of them registered.
    pub reliable: usize,
    /// See `reliable`.
    pub reliable_successes: usize,
    /// Per bin `[k / 10, (k + 1) / 10)` (the last one closed): pairs, mean predicted
    /// probability, observed share registered.
    pub bins: Vec<Bin>,
    /// Expected calibration error: sum over bins of (pairs / all) |predicted - observed|.
    pub expected_calibration_error: f64,
    /// Pairs whose registration failed and that were called reliable anyway.
    pub failures_called_reliable: usize,
}

/// One bin of a [`ReliabilityTable`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Bin {
    pub pairs: usize,
    pub predicted: f64,
    pub observed: f64,
}

impl ReliabilityTable {
    /// The table of `outcomes` under `calibration`, `reliable` called at `threshold`.
    pub fn of(calibration: &Calibration, outcomes: &[Outcome], threshold: f64) -> Self {
        let mut sums = [(0usize, 0.0f64, 0usize); BINS];
        let (mut reliable, mut reliable_successes) = (0, 0);
        for o in outcomes {
            let p = calibration.probability(o.signals.as_ref());
            let bin = ((p * BINS as f64) as usize).min(BINS - 1);
            sums[bin].0 += 1;
            sums[bin].1 += p;
            sums[bin].2 += usize::from(o.success);
            if p >= threshold {
                reliable += 1;
                reliable_successes += usize::from(o.success);
            }
        }
        let pairs = outcomes.len();
        let bins: Vec<Bin> = sums
            .iter()
            .map(|&(k, p, s)| Bin {
                pairs: k,
                predicted: if k > 0 { p / k as f64 } else { 0.0 },
                observed: if k > 0 { s as f64 / k as f64 } else { 0.0 },
            })
            .collect();
        let expected_calibration_error = bins
            .iter()
            .map(|b| b.pairs as f64 / pairs.max(1) as f64 * (b.predicted - b.observed).abs())
            .sum();
        ReliabilityTable {
            pairs,
            successes: outcomes.iter().filter(|o| o.success).count(),
            threshold,
            reliable,
            reliable_successes,
            bins,
            expected_calibration_error,
            failures_called_reliable: reliable - reliable_successes,
        }
    }

    /// Share of the pairs called reliable that registered (1 when none was called reliable:
    /// no claim, no wrong claim).
    pub fn precision(&self) -> f64 {
        if self.reliable == 0 {
            1.0
        } else {
            self.reliable_successes as f64 / self.reliable as f64
        }
    }

    /// Share of the registered pairs called reliable (1 when none registered).
    pub fn recall(&self) -> f64 {
        if self.successes == 0 {
            1.0
        } else {
            self.reliable_successes as f64 / self.successes as f64
        }
    }

    /// Share of the failed pairs called unreliable (1 when none failed).
    pub fn failures_flagged(&self) -> f64 {
        let failures = self.pairs - self.successes;
        if failures == 0 {
            1.0
        } else {
            1.0 - self.failures_called_reliable as f64 / failures as f64
        }
    }

    /// The table as markdown, with the summary lines under it.
    pub fn to_markdown(&self) -> String {
        let mut out = String::from(
            "| predicted P(RMSE < 0.1 m) | pairs | mean predicted | observed RR |\n\
             |---|---:|---:|---:|\n",
        );
        for (k, b) in self.bins.iter().enumerate() {
            if b.pairs == 0 {
                continue;
            }
            out.push_str(&format!(
                "| {:.1}-{:.1} | {} | {:.3} | {:.3} |\n",
                k as f64 / BINS as f64,
                (k + 1) as f64 / BINS as f64,
                b.pairs,
                b.predicted,
                b.observed
            ));
        }
        out.push_str(&format!(
            "\nECE {:.3} over {} pairs ({} registered). Called reliable at p >= {:.2}: {} \
             pairs, {} of them registered (their RR, the precision of `reliable`: {:.1} %; \
             recall {:.1} % of the registered); {} of {} failures flagged unreliable ({:.1} \
             %).\n",
            self.expected_calibration_error,
            self.pairs,
            self.successes,
            self.threshold,
            self.reliable,
            self.reliable_successes,
            100.0 * self.precision(),
            100.0 * self.recall(),
            self.pairs - self.successes - self.failures_called_reliable,
            self.pairs - self.successes,
            100.0 * self.failures_flagged()
        ));
        out
    }
}

/// The verdict of one registration in words, e.g. "registered (estimated 97 % chance that the
/// pose is within 10 cm)" or "not reliable: 8 inliers of 20, estimated 3 % chance ...".
pub fn verdict(signals: Option<&Signals>, probability: f64, threshold: f64) -> String {
    let chance = format!(
        "estimated {:.0} % chance that the pose is within {:.0} cm",
        100.0 * probability,
        100.0 * SUCCESS_RMSE_M
    );
    match signals {
        Some(_) if probability >= threshold => format!("registered ({chance})"),
        Some(s) => format!(
            "not reliable: {} inliers of {}, {chance} (reliable from {:.0} %)",
            s.inliers,
            s.correspondences,
            100.0 * threshold
        ),
        None => "not reliable: no pose".to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn signals(inliers: usize, spread_m: f64) -> Signals {
        Signals {
            correspondences: 100,
            inliers,
            inlier_ratio: inliers as f64 / 100.0,
            mean_inlier_score: 0.5 + inliers as f64 / 400.0,
            rms_reprojection_px: 2.0,
            pose_spread_m: spread_m,
            inlier_pixel_spread: 0.3,
            bootstrap_spread_m: spread_m / 2.0,
            tight_inlier_ratio: inliers as f64 / 200.0,
        }
    }

    /// Pairs whose success is a known logistic function of the inlier count.
    fn synthetic_outcomes(n: usize, seed: u64) -> Vec<Outcome> {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                let inliers = rng.random_range(4..80usize);
                let p = sigmoid((inliers as f64 - 30.0) / 5.0);
                Outcome {
                    signals: Some(signals(inliers, 0.05)),
                    success: rng.random::<f64>() < p,
                }
            })
            .collect()
    }

    #[test]
    fn the_fit_is_calibrated_on_pairs_drawn_from_a_logistic_truth() {
        let fit_pairs = synthetic_outcomes(2000, 1);
        let calibration = fit(&[("train".into(), fit_pairs)], 0.95).unwrap();
        calibration.validate().unwrap();
        let check = synthetic_outcomes(2000, 2);
        let table = ReliabilityTable::of(&calibration, &check, calibration.threshold);
        assert!(
            table.expected_calibration_error < 0.03,
            "{}",
            table.to_markdown()
        );
        assert!(table.precision() >= 0.93, "{}", table.to_markdown());
        // The probability rises with the inliers, as the truth does.
        let low = calibration.probability(Some(&signals(10, 0.05)));
        let high = calibration.probability(Some(&signals(60, 0.05)));
        assert!(low < 0.1 && high > 0.9, "{low} {high}");
        assert_eq!(calibration.probability(None), 0.0);
    }

    #[test]
    fn the_threshold_is_the_lowest_that_reaches_the_precision_asked() {
        let pairs = synthetic_outcomes(1000, 3);
        let c = fit(&[("a".into(), pairs.clone())], 0.98).unwrap();
        let at = ReliabilityTable::of(&c, &pairs, c.threshold);
        assert!(at.precision() >= 0.98, "{}", at.to_markdown());
        if c.threshold > 0.5 {
            let below = ReliabilityTable::of(&c, &pairs, c.threshold - 0.01);
            assert!(below.precision() < 0.98, "{}", below.to_markdown());
        }
    }

    #[test]
    fn fitting_needs_both_outcomes() {
        let all_good: Vec<Outcome> = (0..50)
            .map(|i| Outcome {
                signals: Some(signals(20 + i, 0.01)),
                success: true,
            })
            .collect();
        let err = fit(&[("x".into(), all_good)], 0.95).unwrap_err();
        assert!(
            err.to_string().contains("both successes and failures"),
            "{err}"
        );
    }

    #[test]
    fn the_table_counts_bins_precision_and_flagged_failures() {
        let c = Calibration {
            features: FEATURE_NAMES.iter().map(|s| s.to_string()).collect(),
            mean: vec![0.0; 8],
            std: vec![1.0; 8],
            bias: 0.0,
            weights: vec![0.0; 8],
            isotonic: vec![],
            threshold: 0.5,
            fitted_on: vec![],
        };
        // Every posed pair gets p = 0.5 (zero weights); a pair without a pose 0.
        let outcomes = [
            Outcome {
                signals: Some(signals(10, 0.1)),
                success: true,
            },
            Outcome {
                signals: Some(signals(10, 0.1)),
                success: false,
            },
            Outcome {
                signals: None,
                success: false,
            },
        ];
        let t = ReliabilityTable::of(&c, &outcomes, 0.5);
        assert_eq!(
            (t.pairs, t.successes, t.reliable, t.reliable_successes),
            (3, 1, 2, 1)
        );
        assert_eq!(t.bins[5].pairs, 2);
        assert_eq!(t.bins[0].pairs, 1);
        // |0.5 - 0.5| * 2/3 + |0 - 0| * 1/3.
        assert!(t.expected_calibration_error.abs() < 1e-12);
        assert_eq!(t.failures_called_reliable, 1);
        assert!((t.failures_flagged() - 0.5).abs() < 1e-12);
        assert!((t.precision() - 0.5).abs() < 1e-12);
        assert_eq!(
            verdict(Some(&signals(8, 1.0)), 0.03, 0.5),
            "not reliable: 8 inliers of 100, estimated 3 % chance that the pose is within 10 cm \
             (reliable from 50 %)"
        );
    }

    #[test]
    fn the_isotonic_map_is_monotone_and_pools_violators() {
        // Scores 1..6 with outcomes 0 1 0 1 1 1: (2, 3) pool into one block of 1 in 2.
        let scored: Vec<(f64, bool)> = [0, 1, 0, 1, 1, 1]
            .iter()
            .enumerate()
            .map(|(i, &y)| ((i + 1) as f64, y == 1))
            .collect();
        let knots = isotonic_knots(scored);
        assert_eq!(knots.len(), 3, "{knots:?}");
        assert!((knots[0].0 - 1.0).abs() < 1e-12 && (knots[0].1 - 0.25).abs() < 1e-12);
        assert!((knots[1].0 - 3.0).abs() < 1e-12 && (knots[1].1 - 0.5).abs() < 1e-12);
        assert!((knots[2].0 - 6.0).abs() < 1e-12 && (knots[2].1 - 3.5 / 4.0).abs() < 1e-12);
        assert!((interpolate(&knots, 0.0) - 0.25).abs() < 1e-12);
        assert!((interpolate(&knots, 2.5) - 0.5).abs() < 1e-12);
        assert!((interpolate(&knots, 3.5) - 0.875).abs() < 1e-12);
        assert!((interpolate(&knots, 9.0) - 0.875).abs() < 1e-12);
    }

    #[test]
    fn a_calibration_with_other_features_is_refused() {
        let mut c = fit(&[("a".into(), synthetic_outcomes(200, 4))], 0.95).unwrap();
        c.features[0] = "something else".into();
        assert!(c.validate().unwrap_err().contains("refit"));
    }
}
