//! Synthetic 3D-2D correspondences with a known pose, for tests and `glass bench pnp`.
//!
//! The setup of geometry-anchors.md §3: inliers are random pixels of a `width` x `height`
//! image at a uniform depth in `depth_range_m`, back-projected and mapped into the cloud frame,
//! with Gaussian pixel noise; outliers are cloud points made the same way but paired with an
//! independent uniform random pixel. The pose is a uniform random rotation and a translation
//! in [-1, 1]^3 m. Everything is drawn from a ChaCha8 stream seeded by `seed`.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::camera::{Intrinsics, Pixel};
use crate::se3::Se3;

/// What to generate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SyntheticSpec {
    /// Total correspondences (inliers + outliers).
    pub count: usize,
    /// Fraction of outliers in [0, 1]; the inlier count is round(count * (1 - ratio)).
    pub outlier_ratio: f64,
    /// Standard deviation of the Gaussian noise added to inlier pixels (each axis), pixels.
    pub noise_px: f64,
    pub intrinsics: Intrinsics,
    /// Image size, pixels.
    pub width: u32,
    pub height: u32,
    /// Inlier depths along the optical axis, metres (min, max).
    pub depth_range_m: (f64, f64),
}

impl Default for SyntheticSpec {
    /// 2000 correspondences, 50 % outliers, 1 px noise, K = 585/585/320/240, 640 x 480,
    /// depth 0.8-4 m.
    fn default() -> Self {
        Self {
            count: 2000,
            outlier_ratio: 0.5,
            noise_px: 1.0,
            intrinsics: Intrinsics::KINECT_V1,
            width: 640,
            height: 480,
            depth_range_m: (0.8, 4.0),
        }
    }
}

/// Generated correspondences and their ground truth.
#[derive(Debug, Clone, PartialEq)]
pub struct SyntheticCorrespondences {
    /// Cloud-frame points, metres.
    pub points_cloud: Vec<[f64; 3]>,
    /// Observed pixels (u = column, v = row).
    pub pixels: Vec<Pixel>,
    /// Whether correspondence i is a true (noisy) match.
    pub is_inlier: Vec<bool>,
    /// The true pose.
    pub cloud_to_camera: Se3,
}

/// Draws correspondences per `spec` (see the module documentation), in shuffled order.
pub fn synthetic_correspondences(spec: &SyntheticSpec, seed: u64) -> SyntheticCorrespondences {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let cloud_to_camera = random_pose(&mut rng);
    let camera_to_cloud = cloud_to_camera.inverse();
    let inliers = (spec.count as f64 * (1.0 - spec.outlier_ratio.clamp(0.0, 1.0))).round() as usize;
    let mut items: Vec<([f64; 3], Pixel, bool)> = (0..spec.count)
        .map(|i| {
            let pixel = random_pixel(&mut rng, spec);
            let depth = uniform(&mut rng, spec.depth_range_m.0, spec.depth_range_m.1);
            let point_cloud = camera_to_cloud.apply(spec.intrinsics.back_project(pixel, depth));
            if i < inliers {
                let noisy = Pixel {
                    u: pixel.u + spec.noise_px * standard_normal(&mut rng),
                    v: pixel.v + spec.noise_px * standard_normal(&mut rng),
                };
                (point_cloud, noisy, true)
            } else {
                (point_cloud, random_pixel(&mut rng, spec), false)
            }
        })
        .collect();
    items.shuffle(&mut rng);
    SyntheticCorrespondences {
        points_cloud: items.iter().map(|x| x.0).collect(),
        pixels: items.iter().map(|x| x.1).collect(),
        is_inlier: items.iter().map(|x| x.2).collect(),
        cloud_to_camera,
    }
}

/// A uniform random rotation (normalised Gaussian quaternion) and a translation in [-1, 1]^3.
fn random_pose(rng: &mut ChaCha8Rng) -> Se3 {
    let q = Quaternion::new(
        standard_normal(rng),
        standard_normal(rng),
        standard_normal(rng),
        standard_normal(rng),
    );
    let rotation = UnitQuaternion::from_quaternion(q).to_rotation_matrix();
    let translation = Vector3::new(
        uniform(rng, -1.0, 1.0),
        uniform(rng, -1.0, 1.0),
        uniform(rng, -1.0, 1.0),
    );
    Se3::new(rotation, translation)
}

/// A uniform pixel position over the image (continuous, pixel centres at integers).
fn random_pixel(rng: &mut ChaCha8Rng, spec: &SyntheticSpec) -> Pixel {
    Pixel {
        u: uniform(rng, -0.5, spec.width as f64 - 0.5),
        v: uniform(rng, -0.5, spec.height as f64 - 0.5),
    }
}

/// Uniform in [lo, hi) (or (hi, lo] when reversed); unlike `random_range` it never panics on
/// an empty or reversed range.
fn uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

/// A standard normal draw (Box-Muller; rand_distr is not a dependency).
fn standard_normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1], keeps ln finite
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}
