//! One training sample of the 2D3D-MATR benchmark as network input and targets: the pair loaded
//! from disk, resized to the config's image size, optionally augmented, with its graph pyramid,
//! ground truth (glass-data's `gt::compute` on the config's patch grid) and, when GLASS's LGE is
//! on, the coarse-node normals and the pseudo-normal labels.
//!
//! Every random choice is seeded from the `seed` argument (see [`sub_seed`]), so the same seed
//! gives the same sample.

use std::path::PathBuf;

use glass_data::gt::augment::{augment_cloud, AugmentConfig};
use glass_data::gt::normal_labels::{
    image_normal_labels, perturb_depth, read_pseudo_depth, NormalLabelMethod,
};
use glass_data::gt::pairs::PixelPointPairs;
use glass_data::gt::{self, GtConfig, PatchGrid};
use glass_data::matr::{MatrBenchmark, MatrPair, MatrSample};
use glass_geometry::{DepthMap, Intrinsics, Se3};
use glass_model::config::MatrConfig;
use glass_model::image_backbone::image_tensor;
use glass_model::loss::{sample_pair_rows, CoarseGroundTruth, FinePairs};
use glass_model::model::{MatrInput, NormalLabels, TrainingTargets};
use image::RgbImage;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tch::{Device, Kind, Tensor};

use crate::error::{bad, Result, ResultExt, TrainError};
use crate::pipeline::{
    lens_window, network_image, point_pyramid, zoom_depth, zoom_image, ZoomWindow,
};

/// How samples are built.
#[derive(Debug, Clone, PartialEq)]
pub struct SampleOptions {
    /// Training augmentation of the cloud (2D3D-MATR's small rigid perturbation and jitter).
    pub augment: bool,
    /// Keep at most this many cloud points (a seeded random subset; the reference's 30000).
    pub max_points: Option<usize>,
    /// How the pseudo-normal labels are computed from depth.
    pub label_method: NormalLabelMethod,
    /// External label depth: a `glass pseudo-depth` folder laid out like the benchmark's
    /// `data/` (the prediction of `data/<image_file>` at `<dir>/<image_file's folder>/
    /// <stem>.pseudo_depth.npy`); `None` = the pair's sensor depth.
    pub label_depth: Option<PathBuf>,
    /// Standard deviation of the Gaussian noise added to the label depth, m (0 = none).
    pub depth_noise_sigma_m: f32,
    /// Fraction of the label depth's pixels masked out (0 = none).
    pub depth_mask_ratio: f32,
    /// Resample the image (a centred crop or border, see [`lens_window`]) so that its focal
    /// length at the network's size is this many pixels: the lens the weights were trained
    /// with, for a camera with another field of view. `None` = the image as it is.
    pub lens_focal_px: Option<f64>,
    /// With `augment`: the largest zoom of the image (a seeded factor, log-uniform in
    /// `[1 / image_zoom, image_zoom]`, see [`zoom_window`]); 1 = none.
    pub image_zoom: f64,
    /// With `augment`: the size of the cloud's rigid perturbation ([`AugmentConfig::scale`]:
    /// rotations up to `scale * pi / sqrt 3` rad, translations of sigma `scale / sqrt 3` m;
    /// 2D3D-MATR's 0.1).
    pub augment_scale: f64,
}

impl Default for SampleOptions {
    fn default() -> Self {
        Self {
            augment: false,
            max_points: Some(30_000),
            label_method: NormalLabelMethod::Exact,
            label_depth: None,
            depth_noise_sigma_m: 0.0,
            depth_mask_ratio: 0.0,
            lens_focal_px: None,
            image_zoom: 1.0,
            augment_scale: AugmentConfig::default().scale,
        }
    }
}

/// A 64-bit mix of `seed` and `salt` (SplitMix64 finaliser): independent seeds for every
/// random choice, e.g. `sub_seed(sub_seed(run_seed, epoch), pair_index)`.
pub fn sub_seed(seed: u64, salt: u64) -> u64 {
    let mut z = seed
        .wrapping_add(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(salt.wrapping_mul(0xBF58_476D_1CE4_E5B9));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

const SALT_SUBSAMPLE: u64 = 1;
const SALT_AUGMENT: u64 = 2;
const SALT_FINE_PAIRS: u64 = 3;
const SALT_DEPTH: u64 = 4;
const SALT_ZOOM: u64 = 5;

/// The seeded window of a `width x height` image that an image zoom shows: a factor `z`
/// log-uniform in `[1 / max_zoom, max_zoom]` (> 1 zooms in: a crop; < 1 zooms out: the image
/// inside a border of its mean colour), the window `1 / z` of the image's size at a uniform position that
/// keeps the image inside it or it inside the image. Resizing the window to the network's size
/// is a camera of `z` times the focal length: the same cloud at other apparent sizes, which the
/// fixed intrinsics of one benchmark never show (the matches of near misses are off by a zoom).
pub fn zoom_window(width: u32, height: u32, max_zoom: f64, seed: u64) -> ZoomWindow {
    use rand::Rng;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let log_max = max_zoom.max(1.0).ln();
    let z = if log_max > 0.0 {
        rng.random_range(-log_max..=log_max).exp()
    } else {
        1.0
    };
    let size = |n: u32| ((f64::from(n) / z).round() as u32).max(1);
    let (wc, hc) = (size(width), size(height));
    let mut corner = |n: u32, c: u32| {
        let slack = i64::from(n) - i64::from(c);
        let (lo, hi) = (slack.min(0), slack.max(0));
        rng.random_range(lo..=hi)
    };
    let x0 = corner(width, wc);
    let y0 = corner(height, hc);
    ZoomWindow {
        x0,
        y0,
        width: wc,
        height: hc,
    }
}

/// The image, depth and intrinsics seen through `window` (see [`zoom_image`], [`zoom_depth`]);
/// the depth is registered to the image (the benchmark loader checks its size).
fn apply_zoom(
    image: &RgbImage,
    depth: &DepthMap,
    intrinsics: &Intrinsics,
    window: ZoomWindow,
) -> Result<(RgbImage, DepthMap, Intrinsics)> {
    if (depth.width, depth.height) != (image.width() as usize, image.height() as usize) {
        return Err(bad(format!(
            "image zoom: depth {}x{} for an image of {}x{}",
            depth.width,
            depth.height,
            image.width(),
            image.height()
        )));
    }
    let (image, k) = zoom_image(image, intrinsics, window)?;
    Ok((image, zoom_depth(depth, window), k))
}

/// The loaded pair's image, depth and intrinsics replaced by their view through `window`.
fn zoom_sample(sample: &mut MatrSample, window: ZoomWindow) -> Result<()> {
    let (image, depth, intrinsics) =
        apply_zoom(&sample.image, &sample.depth, &sample.intrinsics, window)?;
    (sample.image, sample.depth, sample.intrinsics) = (image, depth, intrinsics);
    Ok(())
}

/// Nearest-neighbour resize of a depth map (pixel centres aligned, as the image resize).
fn resize_depth_nearest(depth: &DepthMap, width: usize, height: usize) -> DepthMap {
    let mut out = Vec::with_capacity(width * height);
    for v in 0..height {
        let sv = (((v as f64 + 0.5) * depth.height as f64 / height as f64) as usize)
            .min(depth.height - 1);
        for u in 0..width {
            let su = (((u as f64 + 0.5) * depth.width as f64 / width as f64) as usize)
                .min(depth.width - 1);
            out.push(depth.depth_m[sv * depth.width + su]);
        }
    }
    DepthMap {
        width,
        height,
        depth_m: out,
    }
}

fn i64_tensor(v: &[u32], device: Device) -> Tensor {
    Tensor::from_slice(&v.iter().map(|&i| i64::from(i)).collect::<Vec<_>>()).to_device(device)
}

/// One pair ready for the network, with what it was built from at the network's size.
#[derive(Debug)]
pub struct Sample {
    /// The network input.
    pub input: MatrInput,
    /// The training targets (ground truth).
    pub targets: TrainingTargets,
    /// The image at the network's size.
    pub image: RgbImage,
    /// The depth at the network's size, m.
    pub depth: DepthMap,
    /// The intrinsics of `image`.
    pub intrinsics: Intrinsics,
    /// The (subsampled, possibly augmented) cloud = the pyramid's stage 0, m.
    pub cloud: Vec<[f32; 3]>,
    /// The true cloud -> camera transform of `cloud`.
    pub cloud_to_camera: Se3,
    /// Every ground-truth pixel-point pair (the fine loss samples at most
    /// `loss.fine.max_correspondences` of them): what an oracle matcher would return.
    pub truth_pairs: PixelPointPairs,
}

/// The pair's network input and training targets (see the module docs). Errors name the pair.
pub fn build_sample(
    bench: &MatrBenchmark,
    pair: &MatrPair,
    config: &MatrConfig,
    opts: &SampleOptions,
    seed: u64,
    device: Device,
) -> Result<Sample> {
    build(bench, pair, config, opts, seed, device).with_context(|| {
        format!(
            "sample {} / {} ({})",
            pair.image_file,
            pair.cloud_file,
            bench.root.display()
        )
    })
}

fn build(
    bench: &MatrBenchmark,
    pair: &MatrPair,
    config: &MatrConfig,
    opts: &SampleOptions,
    seed: u64,
    device: Device,
) -> Result<Sample> {
    let mut sample = bench.load(pair)?;
    let p = &config.model.patches;
    if let Some(focal_px) = opts.lens_focal_px {
        let window = lens_window(
            sample.image.width(),
            sample.image.height(),
            &sample.intrinsics,
            p.image_width as usize,
            focal_px,
        )?;
        zoom_sample(&mut sample, window)?;
    }
    if opts.augment && opts.image_zoom > 1.0 {
        let window = zoom_window(
            sample.image.width(),
            sample.image.height(),
            opts.image_zoom,
            sub_seed(seed, SALT_ZOOM),
        );
        zoom_sample(&mut sample, window)?;
    }
    let (w, h) = (p.image_width as usize, p.image_height as usize);
    let depth = if (sample.depth.width, sample.depth.height) == (w, h) {
        sample.depth
    } else {
        resize_depth_nearest(&sample.depth, w, h)
    };
    let (image, intrinsics) = network_image(sample.image, &sample.intrinsics, config)?;

    // The cloud: seeded subset, then the training augmentation.
    let mut cloud = sample.cloud;
    if let Some(max) = opts.max_points {
        if cloud.len() > max {
            let mut rng = ChaCha8Rng::seed_from_u64(sub_seed(seed, SALT_SUBSAMPLE));
            let mut keep = rand::seq::index::sample(&mut rng, cloud.len(), max).into_vec();
            keep.sort_unstable();
            cloud = keep.into_iter().map(|i| cloud[i]).collect();
        }
    }
    let mut cloud_to_camera = pair.cloud_to_image;
    if opts.augment {
        let augmented = augment_cloud(
            &cloud,
            &cloud_to_camera,
            &AugmentConfig {
                scale: opts.augment_scale,
                ..AugmentConfig::default()
            },
            sub_seed(seed, SALT_AUGMENT),
        )?;
        cloud = augmented.points;
        cloud_to_camera = augmented.cloud_to_camera;
    }

    // Augmented samples are the training ones: their memory guard counts the backward pass.
    let (pyramid, point_pyramid) = point_pyramid(&cloud, config, opts.augment, device)?;
    let gt_config = GtConfig {
        patch_grid: PatchGrid {
            rows: p.coarse_height as usize,
            cols: p.coarse_width as usize,
            num_levels: p.num_levels,
            stride: p.stride as usize,
        },
        max_points_per_patch: p.pcd_num_points_in_patch as usize,
        // The pixel-point pairs are the fine loss's positives (0.0375 m in 2D3D-MATR, where both
        // are hard-coded); one number keeps them equal when a config scales the voxel.
        radius_3d_m: config.loss.fine.positive_radius_3d,
        ..GtConfig::default()
    };
    let truth = gt::compute(
        &depth,
        &intrinsics,
        &pyramid.points[0],
        &pyramid.points[3],
        &cloud_to_camera,
        &gt_config,
    )?;

    let pixels_hw: Vec<i64> = truth
        .pairs
        .pixels_hw()
        .iter()
        .flat_map(|&[r, c]| [i64::from(r), i64::from(c)])
        .collect();
    let pixels_hw = Tensor::from_slice(&pixels_hw)
        .view([-1, 2])
        .to_device(device);
    let rows = sample_pair_rows(
        truth.pairs.len(),
        config.loss.fine.max_correspondences,
        sub_seed(seed, SALT_FINE_PAIRS),
        device,
    );
    let m = cloud_to_camera.matrix();
    let transform: Vec<f32> = (0..16).map(|i| m[(i / 4, i % 4)] as f32).collect();
    let k = &intrinsics;
    let k_flat = [
        k.fx as f32,
        0.0,
        k.cx as f32,
        0.0,
        k.fy as f32,
        k.cy as f32,
        0.0,
        0.0,
        1.0,
    ];
    let lge = &config.model.glass.lge;
    let normal_labels = if lge.enabled {
        Some(normal_labels(
            bench,
            pair,
            &depth,
            &intrinsics,
            config,
            opts,
            seed,
            device,
        )?)
    } else {
        None
    };
    let targets = TrainingTargets {
        coarse: CoarseGroundTruth {
            img_nodes: i64_tensor(&truth.patch_pairs.image_nodes, device),
            pcd_nodes: i64_tensor(&truth.patch_pairs.point_nodes, device),
            img_overlaps: Tensor::from_slice(&truth.patch_pairs.image_overlaps).to_device(device),
            pcd_overlaps: Tensor::from_slice(&truth.patch_pairs.point_overlaps).to_device(device),
        },
        fine_pairs: FinePairs::select(
            &pixels_hw,
            &i64_tensor(&truth.pairs.point_indices, device),
            &rows,
        ),
        depth_mm: (Tensor::from_slice(&depth.depth_m).view([h as i64, w as i64]) * 1000.0)
            .to_device(device),
        intrinsics: Tensor::from_slice(&k_flat).view([3, 3]).to_device(device),
        cloud_to_camera: Tensor::from_slice(&transform)
            .view([4, 4])
            .to_device(device),
        normal_labels,
    };

    let image_input = image_tensor(
        image.as_raw(),
        w,
        h,
        config.model.image_backbone.input,
        device,
    )?;
    Ok(Sample {
        input: MatrInput {
            image: image_input,
            pyramid: point_pyramid,
        },
        targets,
        image,
        depth,
        intrinsics,
        cloud,
        cloud_to_camera,
        truth_pairs: truth.pairs,
    })
}

/// GLASS's pseudo-normal labels on the backbone's coarse map (H/8 x W/8), from the sensor depth (already at the
/// network's size) or the external label depth, after the optional perturbations.
#[allow(clippy::too_many_arguments)]
fn normal_labels(
    bench: &MatrBenchmark,
    pair: &MatrPair,
    depth: &DepthMap,
    intrinsics: &Intrinsics,
    config: &MatrConfig,
    opts: &SampleOptions,
    seed: u64,
    device: Device,
) -> Result<NormalLabels> {
    let mut label_depth = match &opts.label_depth {
        None => depth.clone(),
        Some(dir) => {
            let external = read_pseudo_depth(dir, &pair.image_file).with_context(|| {
                format!(
                    "label depth of {} in {} (the folder must mirror {})",
                    pair.image_file,
                    dir.display(),
                    bench.root.join("data").display()
                )
            })?;
            if external.width == 0 || external.height == 0 {
                return Err(bad(format!("empty label depth for {}", pair.image_file)));
            }
            resize_depth_nearest(&external, depth.width, depth.height)
        }
    };
    if opts.depth_noise_sigma_m > 0.0 || opts.depth_mask_ratio > 0.0 {
        perturb_depth(
            &mut label_depth,
            opts.depth_noise_sigma_m,
            opts.depth_mask_ratio,
            sub_seed(seed, SALT_DEPTH),
        )?;
    }
    // At the resolution the normals are predicted at (the paper's L_N: every position of F_I),
    // which is the patch grid's only when the grid is H/8 x W/8.
    let (mh, mw) = config.model.patches.coarse_map();
    let (gh, gw) = (mh as usize, mw as usize);
    let labels = image_normal_labels(&label_depth, intrinsics, opts.label_method, gh, gw)?;
    if labels.normals.len() != gh * gw {
        return Err(TrainError::Failed(format!(
            "normal labels of {} cells for a {gh}x{gw} map",
            labels.normals.len()
        )));
    }
    let flat: Vec<f32> = labels.normals.iter().flatten().copied().collect();
    let valid: Vec<u8> = labels.valid.iter().map(|&b| u8::from(b)).collect();
    Ok(NormalLabels {
        normals: Tensor::from_slice(&flat).view([-1, 3]).to_device(device),
        valid: Tensor::from_slice(&valid)
            .to_kind(Kind::Bool)
            .to_device(device),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn train_sub_seeds_differ_and_repeat() {
        assert_eq!(sub_seed(7, 1), sub_seed(7, 1));
        assert_ne!(sub_seed(7, 1), sub_seed(7, 2));
        assert_ne!(sub_seed(7, 1), sub_seed(8, 1));
    }

    #[test]
    fn train_zoom_windows_repeat_and_keep_the_image_inside_or_around() {
        assert_eq!(
            zoom_window(640, 480, 1.0, 3),
            ZoomWindow {
                x0: 0,
                y0: 0,
                width: 640,
                height: 480
            }
        );
        let (mut zoomed_in, mut zoomed_out) = (0, 0);
        for seed in 0..200 {
            let w = zoom_window(640, 480, 1.25, seed);
            assert_eq!(w, zoom_window(640, 480, 1.25, seed));
            let z = 640.0 / f64::from(w.width);
            assert!((0.799..=1.251).contains(&z), "zoom {z}");
            assert!((f64::from(w.height) - 480.0 / z).abs() <= 1.0);
            let (right, bottom) = (w.x0 + i64::from(w.width), w.y0 + i64::from(w.height));
            if w.width <= 640 {
                zoomed_in += 1;
                assert!(
                    w.x0 >= 0 && w.y0 >= 0 && right <= 640 && bottom <= 480,
                    "{w:?}"
                );
            } else {
                zoomed_out += 1;
                assert!(
                    w.x0 <= 0 && w.y0 <= 0 && right >= 640 && bottom >= 480,
                    "{w:?}"
                );
            }
        }
        assert!(
            zoomed_in > 50 && zoomed_out > 50,
            "{zoomed_in} / {zoomed_out}"
        );
    }

    #[test]
    fn train_zoom_moves_pixels_depth_and_principal_point_together() {
        let (w, h) = (40u32, 30u32);
        let image = RgbImage::from_fn(w, h, |u, v| image::Rgb([u as u8, v as u8, 7]));
        let depth_m: Vec<f32> = (0..w * h).map(|i| 1.0 + i as f32 * 1e-3).collect();
        let depth = DepthMap::from_metres(w as usize, h as usize, depth_m).unwrap();
        let k = Intrinsics::new(30.0, 31.0, 19.5, 14.5).unwrap();
        let point = [0.1, -0.05, 1.3];
        let project = |k: &Intrinsics| {
            (
                k.fx * point[0] / point[2] + k.cx,
                k.fy * point[1] / point[2] + k.cy,
            )
        };
        let (u, v) = project(&k);
        for window in [
            ZoomWindow {
                x0: 5,
                y0: 3,
                width: 32,
                height: 24,
            },
            ZoomWindow {
                x0: -4,
                y0: -2,
                width: 48,
                height: 36,
            },
        ] {
            let (zi, zd, zk) = apply_zoom(&image, &depth, &k, window).unwrap();
            assert_eq!((zi.width(), zi.height()), (window.width, window.height));
            assert_eq!(
                (zd.width, zd.height),
                (window.width as usize, window.height as usize)
            );
            let (zu, zv) = project(&zk);
            assert!((zu - (u - window.x0 as f64)).abs() < 1e-12);
            assert!((zv - (v - window.y0 as f64)).abs() < 1e-12);
            // The pixel under the projection shows the same content and depth as before.
            let (pu, pv) = (u.round() as u32, v.round() as u32);
            let (qu, qv) = (zu.round() as u32, zv.round() as u32);
            assert_eq!(zi.get_pixel(qu, qv), image.get_pixel(pu, pv));
            assert_eq!(
                zd.depth_m[qv as usize * zd.width + qu as usize],
                depth.depth_m[(pv * w + pu) as usize]
            );
        }
        // Zoomed out: the border has the image's mean colour and invalid depth.
        let out = ZoomWindow {
            x0: -4,
            y0: -2,
            width: 48,
            height: 36,
        };
        let (zi, zd, _) = apply_zoom(&image, &depth, &k, out).unwrap();
        // Mean of u = 0..39 is 19.5, of v = 0..29 is 14.5 (rounded half up).
        assert_eq!(zi.get_pixel(1, 1), &image::Rgb([20, 15, 7]));
        assert_eq!(zd.depth_m[zd.width + 1], 0.0);
        assert_eq!(zi.get_pixel(4, 2), image.get_pixel(0, 0));
        let mismatched = DepthMap::from_metres(20, 15, vec![1.0; 300]).unwrap();
        assert!(apply_zoom(&image, &mismatched, &k, out).is_err());
    }

    #[test]
    fn train_depth_resize_and_intrinsics_scale_consistently() {
        let depth = DepthMap::from_metres(4, 2, (1..=8).map(|x| x as f32).collect()).unwrap();
        let half = resize_depth_nearest(&depth, 2, 1);
        assert_eq!(half.depth_m, vec![6.0, 8.0]);
        let k = Intrinsics::new(100.0, 100.0, 319.5, 239.5).unwrap();
        let s = crate::pipeline::scale_intrinsics(&k, (640, 480), (128, 96)).unwrap();
        assert!((s.fx - 20.0).abs() < 1e-12 && (s.cx - 63.5).abs() < 1e-12);
        assert!((s.cy - 47.5).abs() < 1e-12);
    }
}
