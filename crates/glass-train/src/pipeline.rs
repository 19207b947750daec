//! What every command that runs the network shares (`register`, `eval`, `demo`, training's
//! validation): the network input of an image and a cloud, the network's pixel-point matches ->
//! PnP-RANSAC -> `cloud_to_camera`, and the paper's metrics of one pair when its ground truth is
//! known.

use std::time::Instant;

use glass_geometry::metrics::{
    back_project_pixels, inlier_ratio, PairMetrics, PatchInlierRatios, PatchPairOverlap,
    RegistrationErrors, INLIER_DISTANCE_M,
};
use glass_geometry::pnp::{solve_pnp_ransac, PnpRansacOptions, PnpSolution};
use glass_geometry::pyramid::{GraphPyramid, PyramidConfig};
use glass_geometry::{DepthMap, Intrinsics, Pixel, Se3};
use glass_model::image_backbone::image_tensor;
use glass_model::loss::CoarseGroundTruth;
use glass_model::model::{MatrFeatures, MatrInput, MatrMatches};
use glass_model::point_backbone::{
    coarse_node_normals, kpconv_memory_estimate_bytes, PointPyramid,
};
use glass_model::step::LossTerms;
use glass_model::{Matr, MatrConfig};
use image::imageops::FilterType;
use image::RgbImage;
use tch::{Device, Kind, Tensor};

use crate::error::{bad, Result, TrainError};
use crate::guided::guided_correspondences;
use crate::sample::Sample;

/// The config's calibrated neighbour limits of the 4 pyramid stages (bad input without them).
pub fn neighbour_limits(config: &MatrConfig) -> Result<[usize; 4]> {
    let limits = config
        .model
        .point_backbone
        .neighbour_limits
        .clone()
        .ok_or_else(|| {
            bad(
                "the config has no model.point_backbone.neighbour_limits: calibrate them on the \
                 training set (glass_geometry::pyramid::NeighbourCalibration) and write them into \
                 the TOML config, or use a preset that has them (tiny*)",
            )
        })?;
    limits.as_slice().try_into().map_err(|_| {
        bad(format!(
            "model.point_backbone.neighbour_limits has {} values, 4 are needed",
            limits.len()
        ))
    })
}

/// The graph pyramid the config's point backbone runs on: 2D3D-MATR's, at the config's stage-0
/// voxel and KPConv radius factor (stage `i` subsampled at `voxel * 2^i`, its neighbours within
/// `voxel * factor * 2^i`: the radius its KPConv layers are built for) and its neighbour limits.
pub fn pyramid_config(config: &MatrConfig) -> Result<PyramidConfig> {
    let pb = &config.model.point_backbone;
    Ok(PyramidConfig {
        base_voxel_m: pb.base_voxel_size as f32,
        radius_factor: pb.kpconv_radius as f32,
        ..PyramidConfig::matr(neighbour_limits(config)?)
    })
}

/// The intrinsics of an image of `from` = (width, height) resized to `to` (pixel centres at
/// integer coordinates: `c' = (c + 0.5) s - 0.5`).
pub fn scale_intrinsics(
    k: &Intrinsics,
    from: (usize, usize),
    to: (usize, usize),
) -> Result<Intrinsics> {
    let sx = to.0 as f64 / from.0 as f64;
    let sy = to.1 as f64 / from.1 as f64;
    Ok(Intrinsics::new(
        k.fx * sx,
        k.fy * sy,
        (k.cx + 0.5) * sx - 0.5,
        (k.cy + 0.5) * sy - 0.5,
    )?)
}

/// A window of a full-resolution image, in its pixels: `x0, y0` the top-left corner (< 0 or
/// past the image when the window is larger: zooming out), `width, height` its size. Resizing
/// the window to the network's size is a camera of `image width / window width` times the focal
/// length.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ZoomWindow {
    pub x0: i64,
    pub y0: i64,
    pub width: u32,
    pub height: u32,
}

/// The centred window of a `width x height` image with intrinsics `k` that, resized to
/// `network_width` pixels, has a focal length of `focal_px` pixels (from `k.fx`; the aspect
/// ratio kept). The network learns its training camera's scale: on the synthetic dev split a
/// 5 % zoom of every query costs 14-31 points of RR, so a camera with another field of view is
/// brought to the training lens this way. Bad input when that needs a zoom beyond 4x either way.
pub fn lens_window(
    width: u32,
    height: u32,
    k: &Intrinsics,
    network_width: usize,
    focal_px: f64,
) -> Result<ZoomWindow> {
    let zoom = focal_px * f64::from(width) / (k.fx * network_width as f64);
    if !(zoom.is_finite() && (0.25..=4.0).contains(&zoom)) {
        return Err(bad(format!(
            "a lens of {focal_px} px at {network_width} px wide needs a zoom of {zoom:.3} of an              image of {width} px with fx {} px (at most 4x either way)",
            k.fx
        )));
    }
    let size = |n: u32| ((f64::from(n) / zoom).round() as u32).max(1);
    let (wc, hc) = (size(width), size(height));
    let corner = |n: u32, c: u32| (i64::from(n) - i64::from(c)).div_euclid(2);
    Ok(ZoomWindow {
        x0: corner(width, wc),
        y0: corner(height, hc),
        width: wc,
        height: hc,
    })
}

/// `image` seen through `window`, with its intrinsics; outside the image its mean colour. (A
/// black border is far from anything the network trained on: on the synthetic dev split a
/// 5 % zoom-out of every query registered 46.6 % of the pairs with a black border, 72.9 % with
/// the mean colour, 67.9 % with the edge pixels repeated, 77.4 % unzoomed.)
pub fn zoom_image(
    image: &RgbImage,
    k: &Intrinsics,
    window: ZoomWindow,
) -> Result<(RgbImage, Intrinsics)> {
    let inside = window.x0 >= 0
        && window.y0 >= 0
        && window.x0 + i64::from(window.width) <= i64::from(image.width())
        && window.y0 + i64::from(window.height) <= i64::from(image.height());
    let fill = if inside {
        image::Rgb([0, 0, 0])
    } else {
        mean_colour(image)
    };
    let mut canvas = RgbImage::from_pixel(window.width, window.height, fill);
    image::imageops::replace(&mut canvas, image, -window.x0, -window.y0);
    let k = Intrinsics::new(k.fx, k.fy, k.cx - window.x0 as f64, k.cy - window.y0 as f64)?;
    Ok((canvas, k))
}

/// The mean colour of `image`, rounded (black when empty).
fn mean_colour(image: &RgbImage) -> image::Rgb<u8> {
    let n = u64::from(image.width()) * u64::from(image.height());
    if n == 0 {
        return image::Rgb([0, 0, 0]);
    }
    let mut sum = [0u64; 3];
    for p in image.pixels() {
        for c in 0..3 {
            sum[c] += u64::from(p[c]);
        }
    }
    image::Rgb(sum.map(|s| ((s + n / 2) / n) as u8))
}

/// `depth` (registered to the image of `window`) seen through `window`; outside it invalid.
pub fn zoom_depth(depth: &DepthMap, window: ZoomWindow) -> DepthMap {
    let (dw, dh) = (window.width as usize, window.height as usize);
    let mut out = vec![0.0f32; dw * dh];
    for (v, row) in out.chunks_mut(dw).enumerate() {
        let sv = v as i64 + window.y0;
        if sv < 0 || sv >= depth.height as i64 {
            continue;
        }
        for (u, d) in row.iter_mut().enumerate() {
            let su = u as i64 + window.x0;
            if su >= 0 && su < depth.width as i64 {
                *d = depth.depth_m[sv as usize * depth.width + su as usize];
            }
        }
    }
    DepthMap {
        width: dw,
        height: dh,
        depth_m: out,
    }
}

/// `image` resized (bilinear) to the config's network image size, with its intrinsics.
pub fn network_image(
    image: RgbImage,
    intrinsics: &Intrinsics,
    config: &MatrConfig,
) -> Result<(RgbImage, Intrinsics)> {
    let p = &config.model.patches;
    let (w, h) = (p.image_width as usize, p.image_height as usize);
    let from = (image.width() as usize, image.height() as usize);
    if from == (w, h) {
        return Ok((image, *intrinsics));
    }
    let resized = image::imageops::resize(&image, w as u32, h as u32, FilterType::Triangle);
    Ok((resized, scale_intrinsics(intrinsics, from, (w, h))?))
}

/// The graph pyramid of `cloud` (m) with the config's limits, as tensors, with the coarse-node
/// normals when LGE is on; bad input when the point backbone would not fit in memory (see
/// [`check_memory`]).
pub fn point_pyramid(
    cloud: &[[f32; 3]],
    config: &MatrConfig,
    training: bool,
    device: Device,
) -> Result<(GraphPyramid, PointPyramid)> {
    let graph = GraphPyramid::build(cloud, &pyramid_config(config)?)?;
    let mut pyramid = PointPyramid::from_graph(&graph, device)?;
    check_memory(config, &pyramid, training)?;
    let lge = &config.model.glass.lge;
    if lge.enabled {
        pyramid = pyramid.with_coarse_normals(&coarse_node_normals(&graph, lge)?)?;
    }
    Ok((graph, pyramid))
}

/// Environment variable that sets the memory limit of [`check_memory`], in GB.
pub const MEMORY_LIMIT_ENV: &str = "GLASS_MAX_MEMORY_GB";

/// The memory limit in bytes: `GLASS_MAX_MEMORY_GB`, else 90 % of the available memory
/// (`MemAvailable` of /proc/meminfo), else no limit.
pub fn memory_limit_bytes() -> Result<Option<u64>> {
    if let Ok(text) = std::env::var(MEMORY_LIMIT_ENV) {
        let gb: f64 = text
            .trim()
            .parse()
            .ok()
            .filter(|g: &f64| *g > 0.0)
            .ok_or_else(|| {
                bad(format!(
                    "{MEMORY_LIMIT_ENV}={text}: expected a positive number of GB"
                ))
            })?;
        return Ok(Some((gb * 1e9) as u64));
    }
    let meminfo = std::fs::read_to_string("/proc/meminfo").unwrap_or_default();
    let available_kb = meminfo
        .lines()
        .find_map(|l| l.strip_prefix("MemAvailable:"))
        .and_then(|v| v.split_whitespace().next()?.parse::<u64>().ok());
    Ok(available_kb.map(|kb| kb * 1024 / 10 * 9))
}

/// Errors (bad input) when the point backbone's estimated memory on `pyramid`
/// ([`kpconv_memory_estimate_bytes`]) exceeds [`memory_limit_bytes`], before anything big is
/// allocated: running out of memory on large scenes is what users of the reference code meet.
pub fn check_memory(config: &MatrConfig, pyramid: &PointPyramid, training: bool) -> Result<()> {
    let Some(limit) = memory_limit_bytes()? else {
        return Ok(());
    };
    let need = kpconv_memory_estimate_bytes(&config.model.point_backbone, pyramid, training);
    if need > limit {
        return Err(bad(format!(
            "the point cloud needs about {:.1} GB in the point backbone ({} points at stage 0, \
             {}), more than the {:.1} GB limit ({MEMORY_LIMIT_ENV} or 90 % of the free memory): \
             subsample the cloud (a larger voxel, fewer points) or raise {MEMORY_LIMIT_ENV}",
            need as f64 / 1e9,
            pyramid.len(0),
            if training { "training" } else { "inference" },
            limit as f64 / 1e9
        )));
    }
    Ok(())
}

/// The network input of an image already at the network size and a cloud.
pub fn network_input(
    image: &RgbImage,
    cloud: &[[f32; 3]],
    config: &MatrConfig,
    device: Device,
) -> Result<(GraphPyramid, MatrInput)> {
    let (w, h) = (image.width() as usize, image.height() as usize);
    let tensor = image_tensor(
        image.as_raw(),
        w,
        h,
        config.model.image_backbone.input,
        device,
    )?;
    let (graph, pyramid) = point_pyramid(cloud, config, false, device)?;
    Ok((
        graph,
        MatrInput {
            image: tensor,
            pyramid,
        },
    ))
}

/// Pixel-point correspondences of one forward pass.
#[derive(Debug, Clone, Default)]
pub struct Correspondences {
    /// Matched pixels, `u` = column, `v` = row, in the network image's pixels.
    pub pixels: Vec<Pixel>,
    /// Matched fragment points, m, fragment (cloud) frame.
    pub points_m: Vec<[f32; 3]>,
    /// Match scores (cosine of the fine features; GDC's refined ones when it is on).
    pub scores: Vec<f32>,
}

/// The network's answer for one image-cloud pair.
#[derive(Debug)]
pub struct Registration {
    /// What the network matched.
    pub correspondences: Correspondences,
    /// `(image node, point node)` of every coarse (patch) match.
    pub patch_pairs: Vec<(usize, usize)>,
    /// The pose, or why there is none (too few matches, no consensus).
    pub pose: std::result::Result<PnpSolution, String>,
    /// Seconds in the network (forward) and in PnP-RANSAC (with `matching.guided`, its rounds
    /// of re-matching too).
    pub network_s: f64,
    /// See `network_s`.
    pub pnp_s: f64,
}

/// A tensor's values on the host as `kind`, flattened.
pub fn to_cpu_vec<T: tch::kind::Element>(t: &Tensor, kind: Kind) -> Result<Vec<T>> {
    let flat = t
        .to_device(Device::Cpu)
        .to_kind(kind)
        .contiguous()
        .view([-1]);
    let n = flat.numel();
    let mut out = vec![T::ZERO; n];
    flat.f_copy_data(&mut out, n)
        .map_err(|e| TrainError::Context {
            context: "reading a tensor back from libtorch".to_string(),
            source: Box::new(e.into()),
        })?;
    Ok(out)
}

/// The correspondences of `matches` on the input's stage-0 points.
pub fn correspondences(
    matches: &MatrMatches,
    input: &MatrInput,
    image_width: i64,
) -> Result<Correspondences> {
    let hw: Vec<i64> = to_cpu_vec(&matches.fine.pixels_hw(image_width), Kind::Int64)?;
    let points = input.pyramid.points[0].index_select(0, &matches.fine.pcd_points);
    let xyz: Vec<f32> = to_cpu_vec(&points, Kind::Float)?;
    Ok(Correspondences {
        pixels: hw
            .chunks_exact(2)
            .map(|p| Pixel {
                u: p[1] as f64,
                v: p[0] as f64,
            })
            .collect(),
        points_m: xyz.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect(),
        scores: to_cpu_vec(&matches.fine.scores, Kind::Float)?,
    })
}

/// Runs the network on `input` and PnP-RANSAC on its matches; `intrinsics` are those of the
/// network image (scaled with it when the image was resized).
pub fn register(
    model: &Matr,
    input: &MatrInput,
    intrinsics: &Intrinsics,
    pnp: &PnpRansacOptions,
) -> Result<Registration> {
    let start = Instant::now();
    let (features, matches) = model.forward(input)?;
    register_matches(model, input, &features, &matches, intrinsics, pnp, start)
}

/// PnP-RANSAC on the matches of a forward that began at `forward_start`; with
/// `matching.guided`, then its rounds of re-matching under the last pose and PnP-RANSAC (a
/// round that finds no pose keeps the previous one).
pub fn register_matches(
    model: &Matr,
    input: &MatrInput,
    features: &MatrFeatures,
    matches: &MatrMatches,
    intrinsics: &Intrinsics,
    pnp: &PnpRansacOptions,
    forward_start: Instant,
) -> Result<Registration> {
    let width = model.config().model.patches.image_width;
    let mut correspondences = correspondences(matches, input, width)?;
    let img: Vec<i64> = to_cpu_vec(&matches.coarse.img_nodes, Kind::Int64)?;
    let pcd: Vec<i64> = to_cpu_vec(&matches.coarse.pcd_nodes, Kind::Int64)?;
    let patch_pairs = img
        .iter()
        .zip(&pcd)
        .map(|(&i, &p)| (i as usize, p as usize))
        .collect();
    let network_s = forward_start.elapsed().as_secs_f64();
    let start = Instant::now();
    let mut pose = solve_pnp_ransac(
        &correspondences.points_m,
        &correspondences.pixels,
        intrinsics,
        pnp,
    )
    .map_err(|e| e.to_string());
    if let (Some(guided), Ok(_)) = (&model.config().matching.guided, &pose) {
        let points: Vec<f32> = to_cpu_vec(&input.pyramid.points[0], Kind::Float)?;
        let points: Vec<[f32; 3]> = points.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect();
        let p = &model.config().model.patches;
        for _ in 0..guided.rounds {
            let Ok(last) = &pose else { break };
            let again = guided_correspondences(
                &points,
                &features.pcd_feats_f,
                &features.img_feats_f,
                (p.image_height, p.image_width),
                intrinsics,
                &last.cloud_to_camera,
                guided,
            )?;
            match solve_pnp_ransac(&again.points_m, &again.pixels, intrinsics, pnp) {
                Ok(found) => {
                    pose = Ok(found);
                    correspondences = again;
                }
                Err(_) => break,
            }
        }
    }
    Ok(Registration {
        correspondences,
        patch_pairs,
        pose,
        network_s,
        pnp_s: start.elapsed().as_secs_f64(),
    })
}

/// Registers `cloud` `(N, 3)` (m, cloud frame) to `image` (at the network's size) with the
/// cloud first moved into the camera frame of `cloud_to_camera_guess`, then the answer taken
/// back: matched points in the cloud frame again, the pose `found * guess`. The network's
/// matches depend on how the cloud's frame is turned against the camera's (it is trained on
/// clouds within 10 degrees of their own camera's frame), so a pose guess, or a first pass's
/// pose, puts the cloud where the network matches it. Coarse patch pairs are those of the
/// moved cloud's nodes.
pub fn register_from_guess(
    model: &Matr,
    image: &RgbImage,
    cloud: &[[f32; 3]],
    cloud_to_camera_guess: &Se3,
    intrinsics: &Intrinsics,
    pnp: &PnpRansacOptions,
) -> Result<Registration> {
    let moved = cloud_to_camera_guess.apply_points(cloud);
    let (_, input) = network_input(image, &moved, model.config(), model.device())?;
    let mut registration = tch::no_grad(|| register(model, &input, intrinsics, pnp))?;
    let camera_to_cloud = cloud_to_camera_guess.inverse();
    let c = &mut registration.correspondences;
    c.points_m = camera_to_cloud.apply_points(&c.points_m);
    if let Ok(found) = &mut registration.pose {
        found.cloud_to_camera = found.cloud_to_camera * *cloud_to_camera_guess;
    }
    Ok(registration)
}

/// `passes - 1` further registrations of `cloud` to `image`, each from the last pose
/// ([`register_from_guess`]), after `first`; a pass that finds no pose ends it with the last
/// one. Seconds add up over the passes; the patch pairs stay the first pass's (those of the
/// cloud's own nodes, which PIR's ground truth is built on).
pub fn register_again(
    model: &Matr,
    first: Registration,
    passes: usize,
    image: &RgbImage,
    cloud: &[[f32; 3]],
    intrinsics: &Intrinsics,
    pnp: &PnpRansacOptions,
) -> Result<Registration> {
    let mut last = first;
    for _ in 1..passes {
        let Ok(pose) = &last.pose else { break };
        let again =
            register_from_guess(model, image, cloud, &pose.cloud_to_camera, intrinsics, pnp)?;
        if again.pose.is_err() {
            break;
        }
        last = Registration {
            patch_pairs: std::mem::take(&mut last.patch_pairs),
            network_s: last.network_s + again.network_s,
            pnp_s: last.pnp_s + again.pnp_s,
            ..again
        };
    }
    Ok(last)
}

/// PnP-RANSAC settings of the commands: ours (Lambda Twist, SPRT, local optimisation) or, with
/// `opencv`, the paper's `cv2.solvePnPRansac` call; seeded. The reprojection threshold is the
/// paper's 8 px unless `threshold_px` (pixels of the network image) overrides it: 8 px stays
/// the default at the small image sizes too, where on the Red Kitchen frames 600-699 scaling
/// it to the width (1.6 px at 128) lost half the registrations (README, "Training on this
/// machine").
pub fn pnp_options(opencv: bool, seed: u64, threshold_px: Option<f64>) -> PnpRansacOptions {
    let base = if opencv {
        PnpRansacOptions::opencv_compatible()
    } else {
        PnpRansacOptions::default()
    };
    PnpRansacOptions {
        seed,
        reproj_threshold_px: threshold_px.unwrap_or(base.reproj_threshold_px),
        ..base
    }
}

/// The ground-truth patch pairs of a training target as the metrics take them.
pub fn patch_overlaps(coarse: &CoarseGroundTruth) -> Result<Vec<PatchPairOverlap>> {
    let img: Vec<i64> = to_cpu_vec(&coarse.img_nodes, Kind::Int64)?;
    let pcd: Vec<i64> = to_cpu_vec(&coarse.pcd_nodes, Kind::Int64)?;
    let io: Vec<f64> = to_cpu_vec(&coarse.img_overlaps, Kind::Double)?;
    let po: Vec<f64> = to_cpu_vec(&coarse.pcd_overlaps, Kind::Double)?;
    Ok((0..img.len())
        .map(|i| PatchPairOverlap {
            image_patch: img[i] as usize,
            cloud_patch: pcd[i] as usize,
            image_overlap: io[i],
            cloud_overlap: po[i],
        })
        .collect())
}

/// What is known of a pair's truth.
#[derive(Debug)]
pub struct PairTruth<'a> {
    /// Scene name (the tables are per scene).
    pub scene: &'a str,
    /// Depth of the network image (metres; at the network image's size).
    pub depth: &'a DepthMap,
    /// Intrinsics of the network image.
    pub intrinsics: &'a Intrinsics,
    /// The true cloud -> camera transform.
    pub cloud_to_camera: &'a Se3,
    /// The fragment points (m, cloud frame) for the RMSE.
    pub fragment_points: &'a [[f32; 3]],
    /// Ground-truth patch pairs, for PIR (`None`: PIR left out).
    pub patch_pairs: Option<&'a [PatchPairOverlap]>,
}

/// The paper's metrics of one registered pair: PIR, IR (5 cm), and the registration errors
/// when a pose was found.
pub fn pair_metrics(registration: &Registration, truth: &PairTruth) -> PairMetrics {
    let c = &registration.correspondences;
    let camera_points = back_project_pixels(&c.pixels, truth.depth, truth.intrinsics);
    PairMetrics {
        scene: truth.scene.to_string(),
        pir: truth
            .patch_pairs
            .map(|gt| PatchInlierRatios::compute(&registration.patch_pairs, gt)),
        inlier_ratio: inlier_ratio(
            &c.points_m,
            &camera_points,
            truth.cloud_to_camera,
            INLIER_DISTANCE_M,
        ),
        registration: registration.pose.as_ref().ok().map(|p| {
            RegistrationErrors::compute(
                truth.fragment_points,
                truth.cloud_to_camera,
                &p.cloud_to_camera,
            )
        }),
    }
}

/// One evaluated sample: what eval reports of a pair and what validation logs.
#[derive(Debug)]
pub struct SampleEvaluation {
    /// The network's matches and the pose.
    pub registration: Registration,
    /// The paper's metrics of the pair.
    pub metrics: PairMetrics,
    /// What the identity pose scores on it.
    pub identity: RegistrationErrors,
    /// The training losses of the same forward (when asked for).
    pub losses: Option<LossTerms>,
}

/// The network (no gradient) and PnP-RANSAC on a sample with its ground truth, scored; with
/// `loss_epoch`, also the training losses of the same forward at that (fractional) epoch; with
/// `passes` above 1, the further registrations of [`register_again`] before the scoring (the
/// losses stay the first forward's).
pub fn evaluate_sample(
    model: &Matr,
    sample: &Sample,
    scene: &str,
    pnp: &PnpRansacOptions,
    loss_epoch: Option<f64>,
    passes: usize,
) -> Result<SampleEvaluation> {
    let (registration, losses) = tch::no_grad(|| -> Result<_> {
        let start = Instant::now();
        // The losses read every pixel's fine features; matching alone, only the patches'.
        let features = match loss_epoch {
            Some(_) => model.features(&sample.input)?,
            None => model.features_for_matching(&sample.input)?,
        };
        let matches = model.matching_stage(&features, &sample.input.pyramid, None)?;
        let registration = register_matches(
            model,
            &sample.input,
            &features,
            &matches,
            &sample.intrinsics,
            pnp,
            start,
        )?;
        let losses = match loss_epoch {
            None => None,
            Some(epoch) => {
                let l = model.loss(&features, &sample.input.pyramid, &sample.targets, epoch)?;
                Some(LossTerms::of(&l))
            }
        };
        Ok((registration, losses))
    })?;
    let registration = register_again(
        model,
        registration,
        passes,
        &sample.image,
        &sample.cloud,
        &sample.intrinsics,
        pnp,
    )?;
    let overlaps = patch_overlaps(&sample.targets.coarse)?;
    let metrics = pair_metrics(
        &registration,
        &PairTruth {
            scene,
            depth: &sample.depth,
            intrinsics: &sample.intrinsics,
            cloud_to_camera: &sample.cloud_to_camera,
            fragment_points: &sample.cloud,
            patch_pairs: Some(&overlaps),
        },
    );
    let identity =
        RegistrationErrors::compute(&sample.cloud, &sample.cloud_to_camera, &Se3::identity());
    Ok(SampleEvaluation {
        registration,
        metrics,
        identity,
        losses,
    })
}

/// The oracle of a sample: its ground-truth pixel-point pairs as the correspondences, through
/// the same PnP-RANSAC and metrics (no PIR): the ceiling of the pose stage on that pair, which
/// tells a matching failure from a pose failure.
pub fn oracle_registration(sample: &Sample, pnp: &PnpRansacOptions) -> Registration {
    let start = Instant::now();
    let pairs = &sample.truth_pairs;
    let correspondences = Correspondences {
        pixels: pairs
            .pixels_uv
            .iter()
            .map(|&[u, v]| Pixel {
                u: f64::from(u),
                v: f64::from(v),
            })
            .collect(),
        points_m: pairs
            .point_indices
            .iter()
            .map(|&i| sample.cloud[i as usize])
            .collect(),
        scores: vec![1.0; pairs.point_indices.len()],
    };
    let pose = solve_pnp_ransac(
        &correspondences.points_m,
        &correspondences.pixels,
        &sample.intrinsics,
        pnp,
    )
    .map_err(|e| e.to_string());
    Registration {
        correspondences,
        patch_pairs: Vec::new(),
        pose,
        network_s: 0.0,
        pnp_s: start.elapsed().as_secs_f64(),
    }
}

/// The oracle's metrics of a sample ([`oracle_registration`]).
pub fn oracle_metrics(sample: &Sample, scene: &str, pnp: &PnpRansacOptions) -> PairMetrics {
    let registration = oracle_registration(sample, pnp);
    pair_metrics(
        &registration,
        &PairTruth {
            scene,
            depth: &sample.depth,
            intrinsics: &sample.intrinsics,
            cloud_to_camera: &sample.cloud_to_camera,
            fragment_points: &sample.cloud,
            patch_pairs: None,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lens_windows_bring_the_network_image_to_the_asked_focal_length() {
        let k = Intrinsics::new(585.0, 585.0, 320.0, 240.0).unwrap();
        // The training lens itself: the whole image.
        let same = lens_window(640, 480, &k, 128, 117.0).unwrap();
        assert_eq!(
            same,
            ZoomWindow {
                x0: 0,
                y0: 0,
                width: 640,
                height: 480
            }
        );
        let image = RgbImage::from_pixel(640, 480, image::Rgb([9, 8, 7]));
        let config = MatrConfig::preset("tiny").unwrap();
        let w = config.model.patches.image_width as usize;
        for (fx, focal_px) in [(585.0, 117.0 * 1.1), (520.0, 117.0), (650.0, 117.0)] {
            let k = Intrinsics::new(fx, fx, 319.5, 239.5).unwrap();
            let window = lens_window(640, 480, &k, w, focal_px * w as f64 / 128.0).unwrap();
            // Centred: equal margins (to a pixel) on both sides.
            let right = 640 - (window.x0 + i64::from(window.width));
            assert!((window.x0 - right).abs() <= 1, "{window:?}");
            let (zoomed, zk) = zoom_image(&image, &k, window).unwrap();
            let (net, nk) = network_image(zoomed, &zk, &config).unwrap();
            assert_eq!(net.width() as usize, w);
            let want = focal_px * w as f64 / 128.0;
            assert!((nk.fx / want - 1.0).abs() < 2e-3, "fx {} for {want}", nk.fx);
            assert!((nk.fy / want - 1.0).abs() < 5e-3, "fy {} for {want}", nk.fy);
            // The principal point stays at the centre (to half a source pixel).
            assert!((nk.cx + 0.5 - w as f64 / 2.0).abs() < 0.15, "cx {}", nk.cx);
        }
        assert!(lens_window(640, 480, &k, 128, 117.0 * 5.0).is_err());
    }

    #[test]
    fn pnp_options_keep_the_papers_threshold_unless_told() {
        for opencv in [false, true] {
            let paper = pnp_options(opencv, 3, None);
            assert_eq!(paper.reproj_threshold_px, 8.0);
            assert_eq!(paper.seed, 3);
            let told = pnp_options(opencv, 3, Some(12.5));
            assert_eq!(told.reproj_threshold_px, 12.5);
            // Only the threshold moves: the sampler is still the one `opencv` picks.
            assert_eq!(told.mode, paper.mode);
            assert_eq!(told.confidence, paper.confidence);
        }
    }
}
