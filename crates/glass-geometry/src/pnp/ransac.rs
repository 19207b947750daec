//! The two RANSAC loops: the fast Lambda Twist one (SPRT + local optimisation + LM) and the
//! OpenCV `SOLVEPNP_P3P` replica.

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::data::{exceeds, inliers_of, CameraMatrix, Correspondences};
use super::epnp::epnp_indexed;
use super::p3p::{lambda_twist, P3pSolutions};
use super::refine::{refine_indexed, LmOptions};
use super::{PnpFailure, PnpRansacOptions, PnpSolution, MIN_CORRESPONDENCES};
use crate::error::{GeometryError, Result};
use crate::se3::Se3;

/// Points per Lambda Twist sample.
const LAMBDA_TWIST_SAMPLE: usize = 3;
/// Points per OpenCV P3P sample (three solve, the fourth picks the root).
const OPENCV_SAMPLE: usize = 4;

// ---------------------------------------------------------------------------------------------
// Lambda Twist RANSAC

/// 3-point RANSAC with SPRT, local optimisation on every new best hypothesis and a final LM
/// refinement on the inliers.
///
/// The SPRT checks correspondences in storage order from a random start, so the data are
/// first put in a seeded random order: inputs sorted by score, by pyramid level or with the
/// outliers in one block would otherwise bias the test.
pub(crate) fn run_lambda_twist(
    data: &Correspondences,
    options: &PnpRansacOptions,
) -> Result<PnpSolution> {
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
    let mut order: Vec<usize> = (0..data.len()).collect();
    order.shuffle(&mut rng);
    let shuffled = data.permuted(&order);
    let mut solution = run_lambda_twist_in_order(&shuffled, options, &mut rng)?;
    let mut mask = vec![false; data.len()];
    for (&original, &inlier) in order.iter().zip(&solution.inlier_mask) {
        mask[original] = inlier;
    }
    solution.inlier_mask = mask;
    Ok(solution)
}

fn run_lambda_twist_in_order(
    data: &Correspondences,
    options: &PnpRansacOptions,
    rng: &mut ChaCha8Rng,
) -> Result<PnpSolution> {
    let n = data.len();
    let threshold_sq = options.reproj_threshold_px * options.reproj_threshold_px;
    let mut sprt = Sprt::new(options.sprt);
    let mut best: Option<(Se3, usize)> = None;
    let mut max_iterations = options.max_iterations;
    let mut iterations = 0;
    while iterations < max_iterations {
        iterations += 1;
        let sample = draw_distinct::<LAMBDA_TWIST_SAMPLE>(rng, n);
        let solutions = solve_sample(data, &sample);
        for pose in solutions.as_slice() {
            let best_count = best.map_or(MIN_CORRESPONDENCES - 1, |b| b.1);
            let start = rng.random_range(0..n);
            let camera = CameraMatrix::new(pose, &data.intrinsics);
            let count = match verify(data, &camera, threshold_sq, start, &sprt, best_count) {
                Verdict::Passed { inliers } if inliers > best_count => inliers,
                Verdict::RejectedBySprt { tested, consistent } => {
                    sprt.record_rejection(tested, consistent);
                    continue;
                }
                _ => continue,
            };
            let (pose, count) = if options.local_optimisation {
                local_optimisation(data, pose, count, threshold_sq)
            } else {
                (*pose, count)
            };
            best = Some((pose, count));
            sprt.set_inlier_ratio(count as f64 / n as f64);
            let p_good = sprt.eta() * (count as f64 / n as f64).powi(LAMBDA_TWIST_SAMPLE as i32);
            max_iterations = max_iterations.min(required_iterations(options.confidence, p_good));
        }
    }
    let Some((pose, _)) = best else {
        return Err(no_consensus(0, iterations));
    };
    let pose = if options.local_optimisation {
        final_refinement(data, &pose, threshold_sq)
    } else {
        pose
    };
    let mask = inlier_mask(data, &pose, threshold_sq, false);
    let inlier_count = mask.iter().filter(|&&m| m).count();
    if inlier_count < MIN_CORRESPONDENCES {
        return Err(no_consensus(inlier_count, iterations));
    }
    let w = inlier_count as f64 / n as f64;
    let p_good = sprt.eta() * w.powi(LAMBDA_TWIST_SAMPLE as i32);
    Ok(solution(
        data,
        pose,
        mask,
        iterations,
        success_probability(p_good, iterations),
    ))
}

/// Lambda Twist on the three sampled correspondences.
fn solve_sample(data: &Correspondences, sample: &[usize; 3]) -> P3pSolutions {
    let bearings = sample.map(|i| data.bearings[i]);
    let points = sample.map(|i| data.points[i]);
    lambda_twist(&bearings, &points)
}

/// What verifying a hypothesis against the correspondences found.
enum Verdict {
    /// Every correspondence was checked; `inliers` of them agree.
    Passed { inliers: usize },
    /// The SPRT decided the model is bad after `tested` points, `consistent` of them inliers.
    RejectedBySprt { tested: usize, consistent: usize },
    /// Too many outliers to beat the best model so far.
    CannotWin,
}

/// Scores a hypothesis from a random start (so the SPRT sees a fresh random subset each time),
/// stopping as soon as the SPRT rejects it or it can no longer beat `best_count`.
fn verify(
    data: &Correspondences,
    camera: &CameraMatrix,
    threshold_sq: f64,
    start: usize,
    sprt: &Sprt,
    best_count: usize,
) -> Verdict {
    let n = data.len();
    let max_outliers = n - best_count.min(n);
    let (mut inliers, mut outliers) = (0usize, 0usize);
    let mut log_ratio = 0.0;
    let order = data.points[start..]
        .iter()
        .zip(&data.pixels[start..])
        .chain(data.points[..start].iter().zip(&data.pixels[..start]));
    for (p, uv) in order {
        if camera.is_inlier(p, uv, threshold_sq) {
            inliers += 1;
            log_ratio += sprt.log_inlier;
            continue;
        }
        outliers += 1;
        log_ratio += sprt.log_outlier;
        if outliers >= max_outliers {
            return Verdict::CannotWin;
        }
        if sprt.active && log_ratio > sprt.log_a {
            return Verdict::RejectedBySprt {
                tested: inliers + outliers,
                consistent: inliers,
            };
        }
    }
    Verdict::Passed { inliers }
}

/// Local optimisation of a new best hypothesis: alternately collect its inliers and refit on
/// them (LM from the hypothesis, and EPnP followed by LM), keeping the candidate with the most
/// inliers, until the inlier count stops growing.
fn local_optimisation(
    data: &Correspondences,
    pose: &Se3,
    count: usize,
    threshold_sq: f64,
) -> (Se3, usize) {
    let lm = LmOptions {
        max_iterations: 10,
        relative_tolerance: 1e-6,
    };
    let mut best = (*pose, count);
    for _ in 0..4 {
        let (inliers, _) = inliers_of(data, &best.0, threshold_sq);
        let mut candidates = vec![refine_on(data, &inliers, &best.0, &lm)];
        if let Some(fit) = epnp_indexed(&data.points, &data.normalized, &inliers) {
            candidates.push(refine_on(data, &inliers, &fit, &lm));
        }
        let Some((pose, count)) = candidates
            .into_iter()
            .map(|pose| (pose, count_inliers(data, &pose, threshold_sq)))
            .max_by_key(|&(_, count)| count)
        else {
            break;
        };
        let grew = count > best.1;
        if count >= best.1 {
            best = (pose, count);
        }
        if !grew {
            break;
        }
    }
    best
}

fn refine_on(data: &Correspondences, indices: &[usize], pose: &Se3, lm: &LmOptions) -> Se3 {
    refine_indexed(
        &data.points,
        &data.pixels,
        &data.intrinsics,
        indices,
        pose,
        lm,
    )
    .cloud_to_camera
}

/// The final polish: LM to convergence on the inliers, repeated while the inlier set changes.
fn final_refinement(data: &Correspondences, pose: &Se3, threshold_sq: f64) -> Se3 {
    let lm = LmOptions::default();
    let mut pose = *pose;
    let mut inliers = inliers_of(data, &pose, threshold_sq).0;
    for _ in 0..3 {
        pose = refine_on(data, &inliers, &pose, &lm);
        let next = inliers_of(data, &pose, threshold_sq).0;
        if next == inliers {
            break;
        }
        inliers = next;
    }
    pose
}

fn count_inliers(data: &Correspondences, pose: &Se3, threshold_sq: f64) -> usize {
    let camera = CameraMatrix::new(pose, &data.intrinsics);
    data.points
        .iter()
        .zip(&data.pixels)
        .filter(|(p, uv)| camera.is_inlier(p, uv, threshold_sq))
        .count()
}

/// Wald's sequential probability ratio test for RANSAC (Matas & Chum 2005; Chum & Matas
/// 2008). Each checked correspondence multiplies the likelihood ratio "bad model / good model"
/// by delta / epsilon (inlier) or (1 - delta) / (1 - epsilon) (outlier); the model is rejected
/// once the ratio exceeds A. epsilon is the inlier ratio of a good model (the best so far),
/// delta the chance that a bad model agrees with a correspondence (estimated from the rejected
/// models). A good model is falsely rejected with probability about 1/A.
struct Sprt {
    enabled: bool,
    active: bool,
    epsilon: f64,
    delta: f64,
    log_inlier: f64,
    log_outlier: f64,
    log_a: f64,
    a: f64,
    rejected_tested: usize,
    rejected_consistent: usize,
    rejections_since_update: usize,
}

/// Cost of computing one Lambda Twist hypothesis in units of verifying one correspondence
/// (measured: about 0.5 us against 3 ns), and the mean number of hypotheses per sample.
const SPRT_MODEL_COST: f64 = 150.0;
const SPRT_MODELS_PER_SAMPLE: f64 = 2.0;
/// Starting guesses: epsilon low so that good models are not rejected before a first best is
/// known; delta for an 8 px disc in a VGA image plus slack.
const SPRT_INITIAL_EPSILON: f64 = 0.1;
const SPRT_INITIAL_DELTA: f64 = 0.01;

impl Sprt {
    fn new(enabled: bool) -> Self {
        let mut sprt = Self {
            enabled,
            active: false,
            epsilon: SPRT_INITIAL_EPSILON,
            delta: SPRT_INITIAL_DELTA,
            log_inlier: 0.0,
            log_outlier: 0.0,
            log_a: f64::INFINITY,
            a: f64::INFINITY,
            rejected_tested: 0,
            rejected_consistent: 0,
            rejections_since_update: 0,
        };
        sprt.design();
        sprt
    }

    /// Recomputes the per-point log factors and the threshold A (A = t_M C / m_S + 1 + ln A,
    /// by fixed-point iteration), or switches the test off when it cannot separate.
    fn design(&mut self) {
        let (e, d) = (self.epsilon, self.delta);
        self.active = self.enabled && e > 1.5 * d && e < 1.0 && d > 0.0;
        if !self.active {
            self.a = f64::INFINITY;
            self.log_a = f64::INFINITY;
            return;
        }
        self.log_inlier = (d / e).ln();
        self.log_outlier = ((1.0 - d) / (1.0 - e)).ln();
        let c = (1.0 - d) * self.log_outlier + d * self.log_inlier;
        let k = SPRT_MODEL_COST * c / SPRT_MODELS_PER_SAMPLE + 1.0;
        let mut a = k;
        for _ in 0..10 {
            a = k + a.ln();
        }
        self.a = a.max(1.5);
        self.log_a = self.a.ln();
    }

    /// The probability that a good model passes: 1 - 1/A (1 without the test).
    fn eta(&self) -> f64 {
        if self.active {
            1.0 - 1.0 / self.a
        } else {
            1.0
        }
    }

    fn set_inlier_ratio(&mut self, ratio: f64) {
        let epsilon = ratio.max(SPRT_INITIAL_EPSILON);
        if epsilon != self.epsilon {
            self.epsilon = epsilon;
            self.design();
        }
    }

    /// Updates the delta estimate from the models the test rejected (every 32 rejections, when
    /// it moved by more than 10 %).
    fn record_rejection(&mut self, tested: usize, consistent: usize) {
        self.rejected_tested += tested;
        self.rejected_consistent += consistent;
        self.rejections_since_update += 1;
        if self.rejections_since_update < 32 {
            return;
        }
        self.rejections_since_update = 0;
        let delta = (self.rejected_consistent as f64 / self.rejected_tested as f64).max(1e-4);
        if (delta - self.delta).abs() > 0.1 * self.delta {
            self.delta = delta;
            self.design();
        }
    }
}

// ---------------------------------------------------------------------------------------------
// OpenCV SOLVEPNP_P3P replica

/// What `cv::solvePnPRansac(..., SOLVEPNP_P3P)` does: 4-point samples (P3P on the first three,
/// the fourth picks the root), inlier counting with `cv::projectPoints` semantics (no depth
/// check), a new model only when it has strictly more inliers (at least 4), OpenCV's
/// `RANSACUpdateNumIters`, then EPnP on the consensus set. With exactly 4 correspondences it
/// returns the P3P pose of all four, as OpenCV does.
pub(crate) fn run_opencv_p3p(
    data: &Correspondences,
    options: &PnpRansacOptions,
) -> Result<PnpSolution> {
    let n = data.len();
    let threshold_sq = options.reproj_threshold_px * options.reproj_threshold_px;
    if n == OPENCV_SAMPLE {
        let pose = p3p_with_fourth(data, &[0, 1, 2, 3]).ok_or_else(|| no_consensus(0, 1))?;
        return Ok(solution(data, pose, vec![true; n], 1, 1.0));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
    let mut best: Option<(Se3, usize)> = None;
    let mut max_iterations = options.max_iterations;
    let mut iterations = 0;
    while iterations < max_iterations {
        iterations += 1;
        let sample = draw_distinct::<OPENCV_SAMPLE>(&mut rng, n);
        let Some(pose) = p3p_with_fourth(data, &sample) else {
            continue;
        };
        let best_count = best.map_or(OPENCV_SAMPLE - 1, |b| b.1);
        let Some(count) = count_opencv(data, &pose, threshold_sq, best_count) else {
            continue;
        };
        best = Some((pose, count));
        let outlier_ratio = (n - count) as f64 / n as f64;
        max_iterations = opencv_update_num_iters(
            options.confidence,
            outlier_ratio,
            OPENCV_SAMPLE,
            max_iterations,
        );
    }
    let Some((ransac_pose, count)) = best else {
        return Err(no_consensus(0, iterations));
    };
    let mask = inlier_mask(data, &ransac_pose, threshold_sq, true);
    let inliers: Vec<usize> = (0..n).filter(|&i| mask[i]).collect();
    // OpenCV refits with EPnP on the RANSAC inliers; if EPnP has no answer (planar inliers),
    // we keep the RANSAC pose rather than return garbage.
    let pose = epnp_indexed(&data.points, &data.normalized, &inliers).unwrap_or(ransac_pose);
    let w = count as f64 / n as f64;
    let confidence = success_probability(w.powi(OPENCV_SAMPLE as i32), iterations);
    Ok(solution(data, pose, mask, iterations, confidence))
}

/// P3P on the first three of `sample`; the fourth correspondence picks the root with the
/// smallest reprojection error.
fn p3p_with_fourth(data: &Correspondences, sample: &[usize; 4]) -> Option<Se3> {
    let solutions = solve_sample(data, &[sample[0], sample[1], sample[2]]);
    let (p, uv) = (&data.points[sample[3]], &data.pixels[sample[3]]);
    solutions
        .as_slice()
        .iter()
        .map(|pose| {
            let (du, dv, c) = CameraMatrix::new(pose, &data.intrinsics).scaled_residual(p, uv);
            let error = (du * du + dv * dv) / (c * c);
            (*pose, if error.is_nan() { f64::INFINITY } else { error })
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(pose, _)| pose)
}

/// OpenCV's inlier count, `None` as soon as it cannot exceed `best_count` (which does not
/// change the outcome: OpenCV only takes strictly better models).
fn count_opencv(
    data: &Correspondences,
    pose: &Se3,
    threshold_sq: f64,
    best_count: usize,
) -> Option<usize> {
    let camera = CameraMatrix::new(pose, &data.intrinsics);
    let n = data.len();
    let max_outliers = n - best_count.min(n);
    let mut outliers = 0;
    for (p, uv) in data.points.iter().zip(&data.pixels) {
        if !camera.is_inlier_any_depth(p, uv, threshold_sq) {
            outliers += 1;
            if outliers >= max_outliers {
                return None;
            }
        }
    }
    Some(n - outliers)
}

/// OpenCV's `RANSACUpdateNumIters(p, ep, modelPoints, maxIters)`.
fn opencv_update_num_iters(
    confidence: f64,
    outlier_ratio: f64,
    model_points: usize,
    max_iterations: usize,
) -> usize {
    let p = confidence.clamp(0.0, 1.0);
    let ep = outlier_ratio.clamp(0.0, 1.0);
    let num = (1.0 - p).max(f64::MIN_POSITIVE);
    let denom = 1.0 - (1.0 - ep).powi(model_points as i32);
    if denom < f64::MIN_POSITIVE {
        return 0;
    }
    let (num, denom) = (num.ln(), denom.ln());
    if denom >= 0.0 || -num >= max_iterations as f64 * -denom {
        max_iterations
    } else {
        (num / denom).round_ties_even() as usize
    }
}

// ---------------------------------------------------------------------------------------------
// Shared pieces

/// `K` distinct indices below `n` (n >= K), uniformly.
fn draw_distinct<const K: usize>(rng: &mut ChaCha8Rng, n: usize) -> [usize; K] {
    let mut sample = [0usize; K];
    let mut filled = 0;
    while filled < K {
        let candidate = rng.random_range(0..n);
        if !sample[..filled].contains(&candidate) {
            sample[filled] = candidate;
            filled += 1;
        }
    }
    sample
}

/// Samples needed to draw a good one with probability `confidence` when one sample is good
/// with probability `p_good`.
fn required_iterations(confidence: f64, p_good: f64) -> usize {
    if p_good >= 1.0 {
        return 1;
    }
    if !exceeds(p_good, 0.0) {
        return usize::MAX;
    }
    let n = (1.0 - confidence).ln() / (-p_good).ln_1p();
    if n.is_finite() {
        n.ceil().max(1.0) as usize
    } else {
        usize::MAX
    }
}

/// 1 - (1 - p_good)^iterations.
fn success_probability(p_good: f64, iterations: usize) -> f64 {
    if !exceeds(p_good, 0.0) {
        return 0.0;
    }
    let log_fail = (-p_good.min(1.0)).ln_1p() * iterations as f64;
    (1.0 - log_fail.exp()).clamp(0.0, 1.0)
}

fn inlier_mask(
    data: &Correspondences,
    pose: &Se3,
    threshold_sq: f64,
    any_depth: bool,
) -> Vec<bool> {
    let camera = CameraMatrix::new(pose, &data.intrinsics);
    data.points
        .iter()
        .zip(&data.pixels)
        .map(|(p, uv)| {
            if any_depth {
                camera.is_inlier_any_depth(p, uv, threshold_sq)
            } else {
                camera.is_inlier(p, uv, threshold_sq)
            }
        })
        .collect()
}

fn solution(
    data: &Correspondences,
    pose: Se3,
    inlier_mask: Vec<bool>,
    iterations: usize,
    confidence: f64,
) -> PnpSolution {
    let camera = CameraMatrix::new(&pose, &data.intrinsics);
    let (mut sum_sq, mut count) = (0.0, 0usize);
    for ((p, uv), &inlier) in data.points.iter().zip(&data.pixels).zip(&inlier_mask) {
        if inlier {
            let (du, dv, c) = camera.scaled_residual(p, uv);
            sum_sq += (du * du + dv * dv) / (c * c);
            count += 1;
        }
    }
    PnpSolution {
        cloud_to_camera: pose,
        inlier_count: count,
        inlier_ratio: count as f64 / data.len() as f64,
        rms_reprojection_error_px: if count > 0 {
            (sum_sq / count as f64).sqrt()
        } else {
            f64::NAN
        },
        inlier_mask,
        iterations,
        confidence,
    }
}

fn no_consensus(best_inliers: usize, hypotheses: usize) -> GeometryError {
    GeometryError::PnpFailed(PnpFailure::NoConsensus {
        best_inliers,
        hypotheses,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn opencv_iteration_update_matches_the_table() {
        // geometry-anchors.md lists the ceilings (2876, 72, 46050); OpenCV rounds to nearest:
        // 2875.96 -> 2876, 71.36 -> 71, 46049.4 -> 46049.
        assert_eq!(opencv_update_num_iters(0.99, 0.8, 4, 50_000), 2876);
        assert_eq!(opencv_update_num_iters(0.99, 0.5, 4, 50_000), 71);
        assert_eq!(opencv_update_num_iters(0.99, 0.9, 4, 50_000), 46_049);
        assert_eq!(opencv_update_num_iters(0.99, 0.0, 4, 50_000), 0);
        assert_eq!(opencv_update_num_iters(0.99, 0.999, 4, 1000), 1000);
    }

    #[test]
    fn required_iterations_matches_the_table() {
        // s = 3, p = 0.999: w = 0.5 -> 52, w = 0.2 -> 861, w = 0.1 -> 6905.
        assert_eq!(required_iterations(0.999, 0.5f64.powi(3)), 52);
        assert_eq!(required_iterations(0.999, 0.2f64.powi(3)), 861);
        assert_eq!(required_iterations(0.999, 0.1f64.powi(3)), 6905);
        assert_eq!(required_iterations(0.999, 0.0), usize::MAX);
        assert_eq!(required_iterations(0.999, 1.0), 1);
    }

    #[test]
    fn sprt_threshold_is_sane() {
        let sprt = Sprt::new(true);
        assert!(sprt.active);
        assert!(sprt.a > 2.0 && sprt.a < 1e4, "A = {}", sprt.a);
        assert!(sprt.log_inlier < 0.0 && sprt.log_outlier > 0.0);
        assert!(!Sprt::new(false).active);
    }

    #[test]
    fn draws_distinct_indices() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..1000 {
            let s = draw_distinct::<4>(&mut rng, 4);
            let mut sorted = s;
            sorted.sort_unstable();
            assert_eq!(sorted, [0, 1, 2, 3]);
        }
    }
}
