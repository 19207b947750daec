//! Sensor models: what a Kinect-like RGB-D camera makes of the rendered radiance and depth.
//!
//! Colour: auto-exposure with a slow random drift (about +-0.3 EV), vignetting, a Gaussian
//! blur of 0.5-1.1 px (optics and motion; also anti-aliases the one-ray-per-pixel render),
//! gamma, and read + shot noise. Depth (Kinect v1 structured light, baseline 7.5 cm):
//! projector shadows beside foreground edges, no return below 0.45 m, fading returns beyond
//! 4 m, none at grazing angles or on IR-absorbing materials, a few blob and speckle holes,
//! axial noise sigma(z) = 1.2 mm + 1.9 mm (z - 0.4 m)^2 (Nguyen et al. 2012) and disparity
//! quantisation to 1/8 px. All randomness comes from per-row ChaCha streams keyed by (seed,
//! scene, sequence, frame, row), so results do not depend on thread scheduling.
//!
//! These are the narrow sensor's figures; the wide variety draws per walk the exposure target
//! and drift, white balance, blur, motion blur, vignetting, noise, depth noise level and holes
//! ([`SensorVariety`], ranges in [`super::variety`]).

use glass_geometry::Intrinsics;
use image::RgbImage;
use rand::{Rng, RngCore};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::math::{linear_to_srgb, linear_to_srgb_in, srgb_table};
use super::render::RenderedFrame;
use super::texture::value_noise_row;
use super::variety::SensorVariety;

/// Kinect v1 projector-camera baseline (metres).
pub const KINECT_BASELINE_M: f64 = 0.075;
/// Nearest depth a Kinect v1 returns (metres).
pub const KINECT_MIN_DEPTH_M: f32 = 0.45;
/// Largest depth written in millimetres (65535 means invalid in 7-Scenes).
const MAX_DEPTH_MM: f32 = 65534.0;

/// Which sensor effects are on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SensorOptions {
    /// Exposure changes, vignetting, blur and noise on the colour image.
    pub image_effects: bool,
    /// Kinect-like depth noise, quantisation and holes.
    pub depth_noise: bool,
}

impl Default for SensorOptions {
    fn default() -> Self {
        Self {
            image_effects: true,
            depth_noise: true,
        }
    }
}

impl SensorOptions {
    /// No effect at all: colour = gamma(radiance), depth = the exact render rounded to mm.
    pub const CLEAN: SensorOptions = SensorOptions {
        image_effects: false,
        depth_noise: false,
    };
}

/// The sensor of one sequence: its options and the slow random drifts of exposure and blur.
#[derive(Debug, Clone)]
pub struct SensorModel {
    pub options: SensorOptions,
    /// Key of this sequence's random streams: (seed, scene, sequence).
    stream: [u64; 3],
    /// Exposure drift: two sines (EV amplitude, angular frequency per frame, phase).
    exposure_terms: [(f32, f32, f32); 2],
    /// Blur sigma drift (px): (mean, amplitude, angular frequency per frame, phase).
    blur: (f32, f32, f32, f32),
    /// Seed of the depth hole masks of this sequence.
    mask_seed: u32,
    /// What this walk's sensor is like (the narrow default for [`SensorModel::new`]).
    variety: SensorVariety,
}

impl SensorModel {
    pub fn new(options: SensorOptions, seed: u64, scene_index: u32, sequence: u32) -> Self {
        let stream = [seed, scene_index as u64, sequence as u64];
        let mut rng = super::stream_rng(seed, &[super::STREAM_SENSOR, stream[1], stream[2]]);
        let mut term = |amplitude: f32| {
            (
                amplitude * rng.random_range(0.6..1.0f32),
                std::f32::consts::TAU / rng.random_range(80.0..400.0f32),
                rng.random_range(0.0..std::f32::consts::TAU),
            )
        };
        let exposure_terms = [term(0.2), term(0.1)];
        let blur = (
            rng.random_range(0.6..0.8f32),
            rng.random_range(0.1..0.3f32),
            std::f32::consts::TAU / rng.random_range(40.0..200.0f32),
            rng.random_range(0.0..std::f32::consts::TAU),
        );
        Self {
            options,
            stream,
            exposure_terms,
            blur,
            mask_seed: rng.random(),
            variety: SensorVariety::default(),
        }
    }

    /// The sensor of a walk with `variety`'s settings: [`SensorModel::new`]'s random drifts,
    /// their exposure amplitude scaled and the blur mean replaced where `variety` says so.
    pub fn with_variety(
        options: SensorOptions,
        seed: u64,
        scene_index: u32,
        sequence: u32,
        variety: SensorVariety,
    ) -> Self {
        let mut model = Self::new(options, seed, scene_index, sequence);
        for term in &mut model.exposure_terms {
            term.0 *= variety.exposure_drift_scale;
        }
        if let Some(mean) = variety.blur_mean_px {
            model.blur.0 = mean;
        }
        model.variety = variety;
        model
    }

    /// This walk's sensor settings.
    pub fn variety(&self) -> &SensorVariety {
        &self.variety
    }

    fn row_rng(&self, purpose: u64, frame: usize, row: usize) -> ChaCha8Rng {
        super::stream_rng(
            self.stream[0],
            &[
                super::STREAM_SENSOR,
                self.stream[1],
                self.stream[2],
                purpose,
                frame as u64,
                row as u64,
            ],
        )
    }

    /// The 8-bit colour image of frame `frame` (its index in the sequence).
    pub fn image(&self, rendered: &RenderedFrame, frame: usize) -> RgbImage {
        let (w, h) = (rendered.width, rendered.height);
        let mut bytes = vec![0u8; w * h * 3];
        if self.options.image_effects {
            self.develop(rendered, frame, &mut bytes);
        } else {
            bytes
                .par_chunks_mut(w * 3)
                .zip(rendered.samples.par_chunks(w))
                .for_each(|(out, row)| {
                    for (px, s) in out.chunks_exact_mut(3).zip(row) {
                        for (channel, &radiance) in px.iter_mut().zip(&s.radiance) {
                            *channel = srgb_u8(radiance);
                        }
                    }
                });
        }
        RgbImage::from_raw(w as u32, h as u32, bytes)
            .unwrap_or_else(|| RgbImage::new(w as u32, h as u32))
    }

    /// Colour with effects, in two passes: a horizontal Gaussian blur into a buffer, then per
    /// pixel the vertical blur, exposure gain, vignetting (a smooth factor, so applying it
    /// after the blur is the same), gamma and noise.
    fn develop(&self, rendered: &RenderedFrame, frame: usize, bytes: &mut [u8]) {
        let (w, h) = (rendered.width, rendered.height);
        let gain = self.exposure_gain(rendered, frame);
        let t = frame as f32;
        let sigma = self.blur.0 + self.blur.1 * (self.blur.2 * t + self.blur.3).sin();
        // Motion blur (wide variety): an extra sigma that swells and fades with the frame,
        // mostly horizontal (hand-held walks pan more than they tilt).
        let motion = self.variety.motion_blur_px
            * (0.5 + 0.5 * (1.7 * self.blur.2 * t + self.blur.3 + 1.0).sin());
        let (sigma_u, sigma_v) = if motion > 0.0 {
            (sigma.hypot(motion), sigma.hypot(0.4 * motion))
        } else {
            (sigma, sigma)
        };
        let weights_u = gaussian_weights(sigma_u);
        let radius_u = (weights_u.len() / 2) as isize;
        let weights = gaussian_weights(sigma_v);
        let radius = (weights.len() / 2) as isize;
        let mut horizontal = vec![[0.0f32; 3]; w * h];
        horizontal
            .par_chunks_mut(w)
            .zip(rendered.samples.par_chunks(w))
            .for_each(|(out, row)| {
                for (u, o) in out.iter_mut().enumerate() {
                    let mut acc = [0.0f32; 3];
                    for (k, wk) in weights_u.iter().enumerate() {
                        let uu = (u as isize + k as isize - radius_u).clamp(0, w as isize - 1);
                        let c = row[uu as usize].radiance;
                        for ch in 0..3 {
                            acc[ch] += wk * c[ch];
                        }
                    }
                    *o = acc;
                }
            });
        let (cx, cy) = ((w as f32 - 1.0) / 2.0, (h as f32 - 1.0) / 2.0);
        let r2_max = cx * cx + cy * cy;
        let srgb = srgb_table();
        // Read noise plus shot noise growing with the signal, per 8-bit level.
        let (read, shot) = (self.variety.read_noise, self.variety.shot_noise);
        let noise_sigma: [f32; 256] =
            std::array::from_fn(|i| (read * read + shot * i as f32 / 255.0).sqrt());
        let (vignetting, balance) = (self.variety.vignetting, self.variety.white_balance);
        bytes
            .par_chunks_mut(w * 3)
            .enumerate()
            .for_each(|(v, out)| {
                let mut rng = self.row_rng(1, frame, v);
                let rows: Vec<&[[f32; 3]]> = (0..weights.len())
                    .map(|k| {
                        let vv = (v as isize + k as isize - radius).clamp(0, h as isize - 1);
                        &horizontal[vv as usize * w..(vv as usize + 1) * w]
                    })
                    .collect();
                let dy = v as f32 - cy;
                for (u, px) in out.chunks_exact_mut(3).enumerate() {
                    let dx = u as f32 - cx;
                    let k = gain * (1.0 - vignetting * (dx * dx + dy * dy) / r2_max);
                    let mut blurred = [0.0f32; 3];
                    for (row, wk) in rows.iter().zip(&weights) {
                        let c = row[u];
                        for ch in 0..3 {
                            blurred[ch] += wk * c[ch];
                        }
                    }
                    for ch in 0..3 {
                        let y = linear_to_srgb_in(srgb, blurred[ch] * k * balance[ch]);
                        let y =
                            y + noise_sigma[(y * 255.0) as usize & 255] * standard_normal(&mut rng);
                        px[ch] = (y * 255.0 + 0.5).clamp(0.0, 255.0) as u8;
                    }
                }
            });
    }

    /// Auto-exposure (towards a mid-grey mean, damped) times the slow random drift.
    fn exposure_gain(&self, rendered: &RenderedFrame, frame: usize) -> f32 {
        // A sequential mean over a subsample: a parallel float sum would depend on scheduling.
        let (mut sum, mut n) = (0.0f64, 0usize);
        for c in rendered.samples.iter().step_by(7).map(|s| s.radiance) {
            sum += (0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]) as f64;
            n += 1;
        }
        let mean = (sum / n.max(1) as f64) as f32;
        let target = self.variety.exposure_target;
        let auto = (target / mean.max(1e-3)).powf(0.6).clamp(0.6, 2.0);
        let t = frame as f32;
        let ev: f32 = self
            .exposure_terms
            .iter()
            .map(|(a, w, phi)| a * (w * t + phi).sin())
            .sum();
        auto * ev.exp2()
    }

    /// Raw 16-bit depth in millimetres (0 = invalid), row-major, of frame `frame`.
    pub fn depth_mm(
        &self,
        rendered: &RenderedFrame,
        intrinsics: &Intrinsics,
        frame: usize,
    ) -> Vec<u16> {
        let w = rendered.width;
        let mut out = vec![0u16; w * rendered.height];
        let fb_px_m = (intrinsics.fx * KINECT_BASELINE_M) as f32;
        out.par_chunks_mut(w)
            .zip(rendered.samples.par_chunks(w))
            .enumerate()
            .for_each(|(v, (out_row, row))| {
                if !self.options.depth_noise {
                    for (o, s) in out_row.iter_mut().zip(row) {
                        *o = to_mm(s.depth_m);
                    }
                    return;
                }
                let shadowed = projector_shadow(row, fb_px_m);
                let masks = self.hole_masks(w, v, frame);
                let mut rng = self.row_rng(2, frame, v);
                let holes = (self.variety.hole_threshold, self.variety.speckle);
                let noise_scale = self.variety.depth_noise_scale;
                for (u, (o, s)) in out_row.iter_mut().zip(row).enumerate() {
                    let keep = !shadowed[u] && returns(s, masks.0[u], masks.1[u], holes, &mut rng);
                    *o = if keep {
                        to_mm(kinect_noise(s.depth_m, fb_px_m, noise_scale, &mut rng))
                    } else {
                        0
                    };
                }
            });
        out
    }

    /// Row `v` of the two low-frequency hole masks in [0, 1]: blobs (23 px cells, drifting
    /// slowly with the frame) and far-range patches (6 px cells).
    fn hole_masks(&self, w: usize, v: usize, frame: usize) -> (Vec<f32>, Vec<f32>) {
        let seed = self.mask_seed;
        let drift = frame as f32 * 0.02;
        let blob = value_noise_row(
            drift,
            1.0 / 23.0,
            v as f32 / 23.0,
            w,
            1 << 20,
            seed ^ 0xb10b,
        );
        let patch = value_noise_row(0.0, 1.0 / 6.0, v as f32 / 6.0, w, 1 << 20, seed ^ 0xfa7);
        (blob, patch)
    }
}

/// Whether the sensor returns a depth for a pixel: not nearer than 0.45 m, rarely at grazing
/// angles or on IR-absorbing materials, in patches beyond 4 m and never past 5 m, not in the
/// blob holes (`blob` above `holes.0`; narrow 0.965: about 1% of the image), and a speckle of
/// `holes.1` (narrow 0.2%).
fn returns(
    s: &super::render::PixelSample,
    blob: f32,
    patch: f32,
    holes: (f32, f32),
    rng: &mut ChaCha8Rng,
) -> bool {
    let p: f32 = rng.random();
    if s.depth_m < KINECT_MIN_DEPTH_M || blob > holes.0 {
        return false;
    }
    let grazing_loss = ((0.2 - s.incidence_cos) / 0.1).clamp(0.0, 1.0);
    let loss = grazing_loss.max(s.depth_dropout).max(holes.1);
    let far_loss = (s.depth_m - 4.0).clamp(0.0, 1.0);
    p >= loss && patch + 0.2 * (p - 0.5) >= far_loss * 1.1
}

/// Metres to 16-bit millimetres (0 = invalid, never 65535).
fn to_mm(z: f32) -> u16 {
    if z > 0.0 {
        // + 0.5 then truncation rounds (positive values) without a libm call.
        (z * 1000.0 + 0.5).min(MAX_DEPTH_MM) as u16
    } else {
        0
    }
}

/// Pixels of one row that the projector (offset by the baseline to the camera's right) cannot
/// light: pixel u is shadowed when a pixel to its right has a smaller projector column
/// u' - f b / z(u'), i.e. a foreground surface blocks the projector's ray.
fn projector_shadow(row: &[super::render::PixelSample], fb_px_m: f32) -> Vec<bool> {
    let mut shadowed = vec![false; row.len()];
    let mut min_right = f32::INFINITY;
    for u in (0..row.len()).rev() {
        let z = row[u].depth_m;
        if z <= 0.0 {
            continue;
        }
        let projector_u = u as f32 - fb_px_m / z;
        // Half a pixel of tolerance keeps tilted planes from shadowing themselves.
        shadowed[u] = min_right < projector_u - 0.5;
        min_right = min_right.min(projector_u);
    }
    shadowed
}

/// Axial Gaussian noise (`scale` times Nguyen et al.'s sigma) then disparity quantisation to
/// 1/8 px.
fn kinect_noise(z: f32, fb_px_m: f32, scale: f32, rng: &mut ChaCha8Rng) -> f32 {
    let sigma = (0.0012 + 0.0019 * (z - 0.4) * (z - 0.4)) * scale;
    let noisy = (z + sigma * standard_normal(rng)).max(KINECT_MIN_DEPTH_M);
    let disparity = ((fb_px_m / noisy * 8.0 + 0.5) as u32) as f32 / 8.0;
    if disparity > 0.0 {
        fb_px_m / disparity
    } else {
        0.0
    }
}

/// A near-Gaussian draw with mean 0 and variance 1: the standardised sum of four uniform
/// bytes of one 32-bit word (Irwin-Hall, bounded at +-3.5). Sensor noise needs the shape, not
/// the tails, and this is several times cheaper than Box-Muller per pixel.
#[inline]
fn standard_normal(rng: &mut ChaCha8Rng) -> f32 {
    let w = rng.next_u32();
    let sum = (w & 0xff) + ((w >> 8) & 0xff) + ((w >> 16) & 0xff) + (w >> 24);
    // Each byte: mean 127.5, variance (256^2 - 1) / 12.
    const SD: f32 = 147.8019; // sqrt(4 * (65536 - 1) / 12)
    (sum as f32 - 510.0) / SD
}

/// Normalised Gaussian weights of standard deviation `sigma_px`, out to 2.5 sigma (at least
/// the centre tap).
fn gaussian_weights(sigma_px: f32) -> Vec<f32> {
    if sigma_px < 0.1 {
        return vec![1.0];
    }
    let radius = (2.5 * sigma_px).ceil() as i32;
    let weights: Vec<f32> = (-radius..=radius)
        .map(|i| (-(i * i) as f32 / (2.0 * sigma_px * sigma_px)).exp())
        .collect();
    let norm: f32 = weights.iter().sum();
    weights.iter().map(|x| x / norm).collect()
}

/// Linear light to an 8-bit sRGB value, as the clean sensor writes it.
pub fn srgb_u8(linear: f32) -> u8 {
    (linear_to_srgb(linear) * 255.0 + 0.5) as u8
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::render::PixelSample;

    fn flat_frame(w: usize, h: usize, depth_m: f32) -> RenderedFrame {
        let sample = PixelSample {
            radiance: [0.2; 3],
            depth_m,
            incidence_cos: 1.0,
            depth_dropout: 0.0,
        };
        RenderedFrame {
            width: w,
            height: h,
            samples: vec![sample; w * h],
        }
    }

    #[test]
    fn clean_sensor_is_exact() {
        let frame = flat_frame(8, 4, 1.2345);
        let sensor = SensorModel::new(SensorOptions::CLEAN, 1, 0, 0);
        let depth = sensor.depth_mm(&frame, &Intrinsics::KINECT_V1, 0);
        assert!(depth.iter().all(|&d| d == 1235));
        let image = sensor.image(&frame, 0);
        assert!(image.pixels().all(|p| p.0 == [srgb_u8(0.2); 3]));
    }

    #[test]
    fn kinect_noise_grows_with_depth_and_keeps_the_mean() {
        let sensor = SensorModel::new(SensorOptions::default(), 1, 0, 0);
        let spread = |z: f32| {
            let frame = flat_frame(160, 120, z);
            let d: Vec<f64> = sensor
                .depth_mm(&frame, &Intrinsics::KINECT_V1, 0)
                .into_iter()
                .filter(|&d| d > 0)
                .map(|d| d as f64 / 1000.0)
                .collect();
            let mean = d.iter().sum::<f64>() / d.len() as f64;
            let var = d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / d.len() as f64;
            (mean, var.sqrt(), d.len())
        };
        let (mean_near, sd_near, n_near) = spread(1.0);
        let (mean_far, sd_far, _) = spread(3.0);
        assert!(
            (mean_near - 1.0).abs() < 0.003 && (mean_far - 3.0).abs() < 0.01,
            "{mean_near} {mean_far}"
        );
        assert!(sd_far > 2.0 * sd_near, "{sd_near} {sd_far}");
        // Holes: some, but few, on a plain wall at 1 m.
        assert!(
            n_near > 160 * 120 * 9 / 10 && n_near < 160 * 120,
            "{n_near}"
        );
    }

    #[test]
    fn projector_shadow_lies_left_of_a_foreground_edge() {
        // Background at 3 m, a foreground object at 1 m from column 50 on.
        let mut row = vec![
            PixelSample {
                depth_m: 3.0,
                ..Default::default()
            };
            100
        ];
        for s in &mut row[50..] {
            s.depth_m = 1.0;
        }
        let fb = (585.0 * KINECT_BASELINE_M) as f32;
        let shadowed = projector_shadow(&row, fb);
        // Band width f b (1/1 - 1/3) = 29.25 px (less the half-pixel tolerance), just left of
        // the edge: columns 22..=49.
        let band: Vec<usize> = (0..100).filter(|&u| shadowed[u]).collect();
        assert_eq!(band.first(), Some(&22));
        assert_eq!(band.last(), Some(&49));
    }
}
