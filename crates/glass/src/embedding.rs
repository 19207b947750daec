//! The paper's modality figure: an exact t-SNE of image and point features in one embedding, and
//! their maximum mean discrepancy.
//!
//! Exact t-SNE (van der Maaten and Hinton 2008), written here because the published crates draw
//! their initialisation from an unseeded generator and every random choice here takes a seed:
//! perplexity-calibrated affinities (binary search per point), symmetrised; Student-t similarities
//! in 2D; gradient descent with per-coordinate gains, momentum 0.5 then 0.8 and early
//! exaggeration 12 for the first 250
//! iterations; initial points uniform in [-0.01, 0.01]^2 from a seeded ChaCha8. O(n^2) per iteration, meant for
//! a few thousand points at most.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Settings of [`tsne`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TsneOptions {
    pub perplexity: f64,
    pub iterations: usize,
    pub learning_rate: f64,
    pub seed: u64,
}

impl Default for TsneOptions {
    fn default() -> Self {
        Self {
            perplexity: 30.0,
            iterations: 1000,
            learning_rate: 200.0,
            seed: 0,
        }
    }
}

fn sq_dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// Row `i` of the conditional affinities p_{j|i} with the entropy of `perplexity`.
fn conditional_row(d2: &[f64], i: usize, perplexity: f64) -> Vec<f64> {
    let target = perplexity.ln();
    let (mut lo, mut hi, mut beta) = (0.0f64, f64::INFINITY, 1.0f64);
    let mut row = vec![0.0; d2.len()];
    for _ in 0..64 {
        let mut sum = 0.0;
        for (j, p) in row.iter_mut().enumerate() {
            *p = if j == i { 0.0 } else { (-beta * d2[j]).exp() };
            sum += *p;
        }
        let sum = sum.max(1e-300);
        let entropy = sum.ln() + beta * row.iter().zip(d2).map(|(p, d)| p * d).sum::<f64>() / sum;
        for p in &mut row {
            *p /= sum;
        }
        if (entropy - target).abs() < 1e-5 {
            break;
        }
        if entropy > target {
            lo = beta;
            beta = if hi.is_finite() {
                (beta + hi) / 2.0
            } else {
                beta * 2.0
            };
        } else {
            hi = beta;
            beta = (beta + lo) / 2.0;
        }
    }
    row
}

/// The 2D t-SNE embedding of `points` (`n` rows of equal length): `n` points `[x, y]`.
/// Fewer than 3 points give the origin.
pub fn tsne(points: &[Vec<f64>], options: &TsneOptions) -> Vec<[f64; 2]> {
    let n = points.len();
    if n < 3 {
        return vec![[0.0, 0.0]; n];
    }
    // The perplexity cannot exceed what n - 1 neighbours carry.
    let perplexity = options.perplexity.min((n - 1) as f64 / 3.0).max(1.0);
    let mut p = vec![0.0; n * n];
    for i in 0..n {
        let d2: Vec<f64> = points.iter().map(|q| sq_dist(&points[i], q)).collect();
        let row = conditional_row(&d2, i, perplexity);
        p[i * n..(i + 1) * n].copy_from_slice(&row);
    }
    for i in 0..n {
        for j in (i + 1)..n {
            let s = ((p[i * n + j] + p[j * n + i]) / (2.0 * n as f64)).max(1e-12);
            p[i * n + j] = s;
            p[j * n + i] = s;
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
    let mut y: Vec<[f64; 2]> = (0..n)
        .map(|_| [rng.random_range(-0.01..0.01), rng.random_range(-0.01..0.01)])
        .collect();
    let mut velocity = vec![[0.0f64; 2]; n];
    let mut gains = vec![[1.0f64; 2]; n];
    let mut num = vec![0.0; n * n];
    for it in 0..options.iterations {
        let exaggeration = if it < 250 { 12.0 } else { 1.0 };
        let momentum = if it < 250 { 0.5 } else { 0.8 };
        let mut z = 0.0;
        for i in 0..n {
            for j in (i + 1)..n {
                let q = 1.0 / (1.0 + sq_dist(&y[i], &y[j]));
                num[i * n + j] = q;
                num[j * n + i] = q;
                z += 2.0 * q;
            }
        }
        for i in 0..n {
            let mut grad = [0.0; 2];
            for j in 0..n {
                if i == j {
                    continue;
                }
                let q = num[i * n + j];
                let f = 4.0 * (exaggeration * p[i * n + j] - q / z) * q;
                grad[0] += f * (y[i][0] - y[j][0]);
                grad[1] += f * (y[i][1] - y[j][1]);
            }
            for a in 0..2 {
                // Per-coordinate gains (the reference implementation's delta-bar-delta).
                gains[i][a] = if (grad[a] > 0.0) != (velocity[i][a] > 0.0) {
                    gains[i][a] + 0.2
                } else {
                    (gains[i][a] * 0.8).max(0.01)
                };
                velocity[i][a] =
                    momentum * velocity[i][a] - options.learning_rate * gains[i][a] * grad[a];
            }
        }
        for (yi, vi) in y.iter_mut().zip(&velocity) {
            yi[0] += vi[0];
            yi[1] += vi[1];
        }
    }
    y
}

/// Squared maximum mean discrepancy (biased V-statistic) between the samples `a` and `b` with
/// the Gaussian kernel `exp(-|x - y|^2 / (2 sigma^2))`; `sigma` = the median distance over the
/// pooled samples when `None` (the median heuristic). 0 for identical samples.
pub fn mmd2_rbf(a: &[Vec<f64>], b: &[Vec<f64>], sigma: Option<f64>) -> f64 {
    if a.is_empty() || b.is_empty() {
        return 0.0;
    }
    let sigma = sigma.unwrap_or_else(|| {
        let pooled: Vec<&Vec<f64>> = a.iter().chain(b).collect();
        let mut d: Vec<f64> = Vec::new();
        for i in 0..pooled.len() {
            for j in (i + 1)..pooled.len() {
                d.push(sq_dist(pooled[i], pooled[j]).sqrt());
            }
        }
        d.sort_by(f64::total_cmp);
        d.get(d.len() / 2).copied().unwrap_or(1.0).max(1e-12)
    });
    let gamma = 1.0 / (2.0 * sigma * sigma);
    let mean_k = |x: &[Vec<f64>], y: &[Vec<f64>]| {
        let mut s = 0.0;
        for p in x {
            for q in y {
                s += (-gamma * sq_dist(p, q)).exp();
            }
        }
        s / (x.len() * y.len()) as f64
    };
    (mean_k(a, a) + mean_k(b, b) - 2.0 * mean_k(a, b)).max(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cluster(n: usize, centre: f64, seed: u64) -> Vec<Vec<f64>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                (0..8)
                    .map(|_| centre + rng.random_range(-0.5..0.5))
                    .collect()
            })
            .collect()
    }

    #[test]
    fn tsne_keeps_two_separated_clusters_apart_and_is_seeded() {
        let mut points = cluster(40, 0.0, 1);
        points.extend(cluster(40, 5.0, 2));
        let options = TsneOptions::default();
        let y = tsne(&points, &options);
        // Nearest neighbour in the embedding from the same cluster for (almost) every point.
        let mut same = 0;
        for i in 0..80 {
            let j = (0..80)
                .filter(|&j| j != i)
                .min_by(|&a, &b| sq_dist(&y[i], &y[a]).total_cmp(&sq_dist(&y[i], &y[b])))
                .unwrap();
            same += usize::from((i < 40) == (j < 40));
        }
        assert!(same >= 78, "{same} of 80 neighbours in the same cluster");
        assert_eq!(tsne(&points, &options), y, "same seed, same embedding");
        assert!(y.iter().all(|p| p[0].is_finite() && p[1].is_finite()));
    }

    #[test]
    fn mmd_is_zero_for_the_same_sample_and_grows_with_a_shift() {
        let a = cluster(30, 0.0, 3);
        assert!(mmd2_rbf(&a, &a, None) < 1e-12);
        let near = cluster(30, 0.1, 4);
        let far = cluster(30, 2.0, 5);
        let sigma = Some(1.0);
        assert!(mmd2_rbf(&a, &far, sigma) > mmd2_rbf(&a, &near, sigma));
        // By hand: one point each at distance 1, sigma 1: 1 + 1 - 2 exp(-1/2).
        let by_hand = mmd2_rbf(&[vec![0.0]], &[vec![1.0]], Some(1.0));
        assert!((by_hand - (2.0 - 2.0 * (-0.5f64).exp())).abs() < 1e-12);
    }
}
