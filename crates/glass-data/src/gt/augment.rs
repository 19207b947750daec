//! Training augmentation of the point cloud (reference-2d3dmatr.md §4; vision3d
//! `random_sample_small_transform` as the 7-Scenes / RGB-D v2 datasets use it).
//!
//! 1. A small rigid perturbation `A` about the cloud's centroid `c`: `A p = R (p - c) + c + t`
//!    with `R` a rotation by `theta ~ U[0, scale * pi / sqrt 3]` (<= 10.4 deg for scale 0.1)
//!    about an axis drawn as the reference does (longitude `U[0, 2 pi)`, colatitude `U[0, pi)`),
//!    and `t ~ N(0, (scale / sqrt 3)^2)` per axis (sigma = 5.8 cm).
//! 2. The ground-truth transform is updated so the perturbed cloud still lands where the
//!    original did: `cloud_to_camera <- cloud_to_camera * A^-1`.
//! 3. Per-coordinate jitter `U[-noise/2, noise/2]` (noise 5 mm: +-2.5 mm), after the transform
//!    update (it is noise, not motion).
//!
//! Seeded: the same seed gives the same output (ChaCha8).

use glass_geometry::Se3;
use nalgebra::{Rotation3, Unit, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{check_points, check_transform, invalid};
use crate::error::Result;

/// Augmentation settings. [`Default`] = 2D3D-MATR's (scale 0.1, noise 5 mm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AugmentConfig {
    /// Rotation up to `scale * pi / sqrt 3` rad, translation sigma `scale / sqrt 3` m (0.1).
    pub scale: f64,
    /// Full width of the uniform per-coordinate jitter, m (0.005: +-2.5 mm).
    pub noise_m: f64,
}

impl Default for AugmentConfig {
    fn default() -> Self {
        Self {
            scale: 0.1,
            noise_m: 0.005,
        }
    }
}

/// An augmented cloud with its updated ground truth.
#[derive(Debug, Clone, PartialEq)]
pub struct AugmentedCloud {
    /// `(N, 3)` perturbed and jittered points (the new fragment frame), m.
    pub points: Vec<[f32; 3]>,
    /// The updated `cloud_to_camera` (= old `cloud_to_camera` * `original_to_augmented`^-1).
    pub cloud_to_camera: Se3,
    /// The rigid perturbation `A` (original fragment frame -> augmented frame; no jitter).
    pub original_to_augmented: Se3,
}

/// A standard normal sample (Box-Muller).
pub(crate) fn standard_normal(rng: &mut impl Rng) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1]
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Augments `points` `(N, 3)` (fragment frame, m) seen through `cloud_to_camera`.
///
/// Errors: empty or non-finite points, a non-finite transform, a negative or non-finite scale
/// or noise.
pub fn augment_cloud(
    points: &[[f32; 3]],
    cloud_to_camera: &Se3,
    config: &AugmentConfig,
    seed: u64,
) -> Result<AugmentedCloud> {
    check_points(points, "points to augment")?;
    check_transform(cloud_to_camera)?;
    for (name, x) in [("scale", config.scale), ("noise_m", config.noise_m)] {
        if !(x.is_finite() && x >= 0.0) {
            return Err(invalid(format!(
                "augmentation {name} = {x} must be finite and >= 0"
            )));
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // Axis as vision3d's random_sample_direction: phi ~ U[0, 2 pi), theta ~ U[0, pi).
    let phi = rng.random::<f64>() * std::f64::consts::TAU;
    let theta = rng.random::<f64>() * std::f64::consts::PI;
    let axis = Unit::new_normalize(Vector3::new(
        theta.sin() * phi.cos(),
        theta.sin() * phi.sin(),
        theta.cos(),
    ));
    let angle = rng.random::<f64>() * config.scale * std::f64::consts::PI / 3f64.sqrt();
    let sigma = config.scale / 3f64.sqrt();
    let t = Vector3::new(
        standard_normal(&mut rng) * sigma,
        standard_normal(&mut rng) * sigma,
        standard_normal(&mut rng) * sigma,
    );
    let rotation = Rotation3::from_axis_angle(&axis, angle);
    let n = points.len() as f64;
    let mut centre = Vector3::zeros();
    for p in points {
        centre += Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])) / n;
    }
    // A = translate(c) * [R | t] * translate(-c): p -> R (p - c) + t + c.
    let original_to_augmented = Se3::new(rotation, centre + t - rotation * centre);
    let mut out = original_to_augmented.apply_points(points);
    if config.noise_m > 0.0 {
        for p in &mut out {
            for c in p.iter_mut() {
                *c += ((rng.random::<f64>() - 0.5) * config.noise_m) as f32;
            }
        }
    }
    Ok(AugmentedCloud {
        points: out,
        cloud_to_camera: *cloud_to_camera * original_to_augmented.inverse(),
        original_to_augmented,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use glass_geometry::Intrinsics;

    fn cloud() -> Vec<[f32; 3]> {
        (0..500)
            .map(|i| {
                let f = i as f32;
                [
                    (f * 0.37).sin() * 0.8,
                    (f * 0.11).cos() * 0.5,
                    1.0 + (f * 0.05).sin() * 0.3,
                ]
            })
            .collect()
    }

    fn camera() -> Se3 {
        Se3::from_axis_angle(Vector3::new(0.1, -0.2, 0.05), Vector3::new(0.2, -0.1, 1.5))
    }

    #[test]
    fn same_seed_same_output() {
        let c = AugmentConfig::default();
        let a = augment_cloud(&cloud(), &camera(), &c, 11).unwrap();
        let b = augment_cloud(&cloud(), &camera(), &c, 11).unwrap();
        assert_eq!(a, b);
        let other = augment_cloud(&cloud(), &camera(), &c, 12).unwrap();
        assert_ne!(a.points, other.points);
    }

    #[test]
    fn perturbation_is_small_and_ground_truth_stays_consistent() {
        let pts = cloud();
        let k = Intrinsics::KINECT_V1;
        let max_angle = 0.1 * std::f64::consts::PI / 3f64.sqrt();
        let mut translations = Vec::new();
        for seed in 0..64 {
            // Without jitter the perturbed cloud under the updated transform projects exactly
            // where the original did.
            let exact = AugmentConfig {
                noise_m: 0.0,
                ..AugmentConfig::default()
            };
            let a = augment_cloud(&pts, &camera(), &exact, seed).unwrap();
            assert!(a.original_to_augmented.rotation.angle() <= max_angle + 1e-12);
            let n = pts.len() as f64;
            let c = pts.iter().fold([0.0f64; 3], |acc, p| {
                [
                    acc[0] + p[0] as f64 / n,
                    acc[1] + p[1] as f64 / n,
                    acc[2] + p[2] as f64 / n,
                ]
            });
            let moved = a.original_to_augmented.apply(c);
            translations.push(Vector3::new(
                moved[0] - c[0],
                moved[1] - c[1],
                moved[2] - c[2],
            ));
            for (p, q) in pts.iter().zip(&a.points) {
                let before = camera().apply([p[0] as f64, p[1] as f64, p[2] as f64]);
                let after = a
                    .cloud_to_camera
                    .apply([q[0] as f64, q[1] as f64, q[2] as f64]);
                let (pb, pa) = (
                    k.project(before, 0.1).unwrap(),
                    k.project(after, 0.1).unwrap(),
                );
                assert!((pb.u - pa.u).abs() < 1e-3 && (pb.v - pa.v).abs() < 1e-3);
            }
            // With the default jitter every coordinate moves by at most 2.5 mm more.
            let a = augment_cloud(&pts, &camera(), &AugmentConfig::default(), seed).unwrap();
            let clean = a.original_to_augmented.apply_points(&pts);
            for (q, c) in a.points.iter().zip(&clean) {
                for i in 0..3 {
                    assert!((q[i] - c[i]).abs() <= 0.0025 + 1e-6);
                }
            }
        }
        // The centroid moves by t: its spread is of the order of sigma = 5.8 cm, not more.
        let centroid_shift: f64 = translations.iter().map(|t| t.norm()).sum::<f64>() / 64.0;
        assert!(
            centroid_shift > 0.02 && centroid_shift < 0.2,
            "{centroid_shift}"
        );
    }

    #[test]
    fn rejects_bad_settings() {
        let bad = AugmentConfig {
            noise_m: -1.0,
            ..AugmentConfig::default()
        };
        assert!(augment_cloud(&cloud(), &camera(), &bad, 0).is_err());
        assert!(augment_cloud(&[], &camera(), &AugmentConfig::default(), 0).is_err());
    }
}
