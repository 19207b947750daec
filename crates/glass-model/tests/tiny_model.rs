//! The `tiny` preset on CPU: shapes at every stage, gradients reach every parameter, one Adam
//! step lowers the loss on a fixed batch, and the inference path runs end to end. The sample is a
//! synthetic slanted plane seen by a 96x128 camera; its cloud is the plane's back-projection in a
//! rotated fragment frame, and its ground truth comes from glass-data's `gt::compute`.

use glass_data::gt::{self, GtConfig, PatchGrid};
use glass_geometry::pyramid::{GraphPyramid, PyramidConfig};
use glass_geometry::{DepthMap, Intrinsics, Se3};
use glass_model::config::MatrConfig;
use glass_model::image_backbone::image_tensor;
use glass_model::loss::{sample_pair_rows, CoarseGroundTruth, FinePairs};
use glass_model::model::{MatrInput, NormalLabels, TrainingTargets};
use glass_model::point_backbone::{coarse_node_normals, PointPyramid};
use glass_model::Matr;
use nalgebra::Vector3;
use tch::nn::OptimizerConfig;
use tch::{Device, Kind, Tensor};

const W: usize = 128;
const H: usize = 96;
const F: f64 = 100.0;

struct Sample {
    input: MatrInput,
    targets: TrainingTargets,
}

/// Depth of the slanted plane at pixel (u, v), m.
fn plane_depth(u: usize, v: usize) -> f32 {
    (1.8 + 0.6 * u as f64 / W as f64 + 0.2 * v as f64 / H as f64) as f32
}

fn sample(config: &MatrConfig) -> Sample {
    let intrinsics = Intrinsics::new(F, F, W as f64 / 2.0, H as f64 / 2.0).unwrap();
    let depth_m: Vec<f32> = (0..H * W).map(|i| plane_depth(i % W, i / W)).collect();
    let depth = DepthMap::from_metres(W, H, depth_m.clone()).unwrap();
    // The fragment frame: the camera frame turned by 0.1 rad about y and shifted.
    let cloud_to_camera =
        Se3::from_axis_angle(Vector3::new(0.0, 0.1, 0.0), Vector3::new(0.05, -0.02, 0.1));
    let camera_to_cloud = cloud_to_camera.inverse();
    let mut cloud = Vec::new();
    for v in (0..H).step_by(2) {
        for u in (0..W).step_by(2) {
            let z = f64::from(plane_depth(u, v));
            let p = Vector3::new(
                (u as f64 - W as f64 / 2.0) * z / F,
                (v as f64 - H as f64 / 2.0) * z / F,
                z,
            );
            let q = camera_to_cloud.apply_points(&[[p.x as f32, p.y as f32, p.z as f32]])[0];
            cloud.push(q);
        }
    }
    let limits = config
        .model
        .point_backbone
        .neighbour_limits
        .clone()
        .unwrap();
    let pyramid = GraphPyramid::build(
        &cloud,
        &PyramidConfig::matr([limits[0], limits[1], limits[2], limits[3]]),
    )
    .unwrap();
    let p = &config.model.patches;
    let gt_config = GtConfig {
        patch_grid: PatchGrid {
            rows: p.coarse_height as usize,
            cols: p.coarse_width as usize,
            num_levels: p.num_levels,
            stride: p.stride as usize,
        },
        max_points_per_patch: p.pcd_num_points_in_patch as usize,
        ..GtConfig::default()
    };
    let truth = gt::compute(
        &depth,
        &intrinsics,
        &pyramid.points[0],
        &pyramid.points[3],
        &cloud_to_camera,
        &gt_config,
    )
    .unwrap();
    assert!(
        truth.pairs.len() > 100 && truth.patch_pairs.len() > 10,
        "a usable ground truth"
    );

    let i64s = |v: &[u32]| Tensor::from_slice(&v.iter().map(|&i| i64::from(i)).collect::<Vec<_>>());
    let pixels_hw: Vec<i64> = truth
        .pairs
        .pixels_hw()
        .iter()
        .flat_map(|&[h, w]| [i64::from(h), i64::from(w)])
        .collect();
    let pixels_hw = Tensor::from_slice(&pixels_hw).view([-1, 2]);
    let rows = sample_pair_rows(
        truth.pairs.len(),
        config.loss.fine.max_correspondences,
        7,
        Device::Cpu,
    );
    let m = cloud_to_camera.matrix();
    let transform: Vec<f32> = (0..16).map(|i| m[(i / 4, i % 4)] as f32).collect();
    let targets = TrainingTargets {
        coarse: CoarseGroundTruth {
            img_nodes: i64s(&truth.patch_pairs.image_nodes),
            pcd_nodes: i64s(&truth.patch_pairs.point_nodes),
            img_overlaps: Tensor::from_slice(&truth.patch_pairs.image_overlaps),
            pcd_overlaps: Tensor::from_slice(&truth.patch_pairs.point_overlaps),
        },
        fine_pairs: FinePairs::select(&pixels_hw, &i64s(&truth.pairs.point_indices), &rows),
        depth_mm: Tensor::from_slice(&depth_m).view([H as i64, W as i64]) * 1000.0,
        intrinsics: Tensor::from_slice(&[
            F as f32,
            0.0,
            W as f32 / 2.0,
            0.0,
            F as f32,
            H as f32 / 2.0,
            0.0,
            0.0,
            1.0,
        ])
        .view([3, 3]),
        cloud_to_camera: Tensor::from_slice(&transform).view([4, 4]),
        normal_labels: Some(plane_normal_labels()),
    };
    // A textured RGB image: stripes that follow the plane.
    let rgb: Vec<u8> = (0..H * W)
        .flat_map(|i| {
            let (u, v) = (i % W, i / W);
            [
                ((u * 7 + v * 3) % 256) as u8,
                ((u * u + v) % 256) as u8,
                ((v * 11) % 256) as u8,
            ]
        })
        .collect();
    let image = image_tensor(&rgb, W, H, config.model.image_backbone.input, Device::Cpu).unwrap();
    let mut point_pyramid = PointPyramid::from_graph(&pyramid, Device::Cpu).unwrap();
    if config.model.glass.lge.enabled {
        let normals = coarse_node_normals(&pyramid, &config.model.glass.lge).unwrap();
        point_pyramid = point_pyramid.with_coarse_normals(&normals).unwrap();
    }
    Sample {
        input: MatrInput {
            image,
            pyramid: point_pyramid,
        },
        targets,
    }
}

/// The paper's finite-difference normal of the plane's depth (constant over the image), on the
/// 12x16 coarse grid.
fn plane_normal_labels() -> NormalLabels {
    let (du, dv) = (0.6 / W as f32, 0.2 / H as f32);
    let n = [-du, -dv, 1.0];
    let norm = (n[0] * n[0] + n[1] * n[1] + 1.0).sqrt();
    let n = n.map(|c| c / norm);
    NormalLabels {
        normals: Tensor::from_slice(&n).view([1, 3]).repeat([12 * 16, 1]),
        valid: Tensor::ones([12 * 16], (Kind::Bool, Device::Cpu)),
    }
}

/// `tiny-glass` with every fine match kept (score threshold 0), so that GDC has matches even
/// with random weights.
fn tiny_glass() -> MatrConfig {
    let mut config = MatrConfig::preset("tiny-glass").unwrap();
    config.matching.fine.score_threshold = 0.0;
    config
}

#[test]
fn tiny_shapes_at_every_stage() {
    let config = MatrConfig::tiny();
    let model = Matr::new(&config, Device::Cpu, 1).unwrap();
    let s = sample(&config);
    let (f, m) = model.forward(&s.input).unwrap();
    let n: Vec<i64> = (0..4).map(|i| s.input.pyramid.len(i)).collect();
    assert_eq!(f.image.coarse.size(), [1, 64, 12, 16]);
    assert_eq!(f.image.latent_s3.size(), [1, 32, 24, 32]);
    assert_eq!(f.image.latent_s2.size(), [1, 16, 48, 64]);
    // forward computes the fine image features on demand; features gives the whole map.
    assert!(f.image.fine.full().is_err() && f.img_feats_f.full().is_err());
    let every = model.features(&s.input).unwrap();
    assert_eq!(every.image.fine.full().unwrap().size(), [1, 16, 96, 128]);
    assert_eq!(f.points.coarse.size(), [n[3], 512]);
    assert_eq!(f.points.latent_s3.size(), [n[2], 256]);
    assert_eq!(f.points.latent_s2.size(), [n[1], 128]);
    assert_eq!(f.points.fine.size(), [n[0], 16]);
    assert_eq!(f.tokens.img.size(), [1, 192, 32]);
    assert_eq!(f.tokens.pcd.size(), [1, n[3], 32]);
    let levels: Vec<Vec<i64>> = f.img_levels.iter().map(Tensor::size).collect();
    assert_eq!(
        levels,
        vec![vec![1, 32, 12, 16], vec![1, 32, 6, 8], vec![1, 32, 3, 4]]
    );
    assert_eq!(f.img_feats_c.size(), [252, 32]);
    assert_eq!(f.pcd_feats_c.size(), [n[3], 32]);
    assert_eq!(every.img_feats_f.full().unwrap().size(), [96 * 128, 16]);
    assert_eq!(f.pcd_feats_f.size(), [n[0], 16]);
    let norms = f.img_feats_c.norm_scalaropt_dim(2.0, [1], false);
    assert!(
        (norms - 1.0).abs().max().double_value(&[]) < 1e-5,
        "unit node features"
    );
    let sizes: Vec<Vec<i64>> = m
        .img_patches
        .levels
        .iter()
        .map(|l| l.pixel_indices.size())
        .collect();
    assert_eq!(sizes, vec![vec![192, 16], vec![48, 64], vec![12, 256]]);
    assert_eq!(m.pcd_patches.knn_indices.size()[0], n[3]);
    let p = m.coarse.img_nodes.size()[0];
    assert!(p > 0 && p <= 32, "{p} coarse pairs");
    assert_eq!(m.coarse.pcd_nodes.size(), [p]);
    assert_eq!(m.fine.pcd_points.size(), m.fine.img_pixels.size());
    assert_eq!(m.fine.pixels_hw(128).size(), [m.fine.len(), 2]);
}

fn loss_value(model: &Matr, s: &Sample) -> f64 {
    let f = model.features(&s.input).unwrap();
    model
        .loss(&f, &s.input.pyramid, &s.targets, 0.0)
        .unwrap()
        .total
        .double_value(&[])
}

#[test]
fn tiny_gradients_reach_every_parameter() {
    let config = MatrConfig::tiny();
    let model = Matr::new(&config, Device::Cpu, 2).unwrap();
    let s = sample(&config);
    let f = model.features(&s.input).unwrap();
    let losses = model.loss(&f, &s.input.pyramid, &s.targets, 0.0).unwrap();
    assert!(losses.coarse.double_value(&[]) > 0.0 && losses.fine.double_value(&[]) > 0.0);
    losses.total.backward();
    let mut missing = Vec::new();
    let mut names: Vec<(String, Tensor)> = model.var_store().variables().into_iter().collect();
    names.sort_by(|a, b| a.0.cmp(&b.0));
    let mut trainable = 0;
    for (name, var) in &names {
        if !var.requires_grad() {
            assert!(name.ends_with("kernel_points"), "{name} is frozen");
            continue;
        }
        trainable += 1;
        let grad = var.grad();
        let ok = grad.defined()
            && grad.isfinite().all().int64_value(&[]) == 1
            && grad.abs().max().double_value(&[]) > 0.0;
        if !ok {
            missing.push(name.clone());
        }
    }
    assert!(trainable > 200);
    assert!(missing.is_empty(), "no gradient reaches {missing:?}");
}

#[test]
fn tiny_one_adam_step_lowers_the_loss() {
    let config = MatrConfig::tiny();
    let mut model = Matr::new(&config, Device::Cpu, 3).unwrap();
    let s = sample(&config);
    let before = loss_value(&model, &s);
    let mut opt = tch::nn::Adam {
        wd: 1e-6,
        ..Default::default()
    }
    .build(model.var_store_mut(), 1e-3)
    .unwrap();
    let f = model.features(&s.input).unwrap();
    let loss = model
        .loss(&f, &s.input.pyramid, &s.targets, 0.0)
        .unwrap()
        .total;
    opt.backward_step(&loss);
    let after = loss_value(&model, &s);
    eprintln!("loss before {before}, after one step {after}");
    assert!(after < before, "loss {before} -> {after}");
}

#[test]
fn tiny_inference_is_deterministic_and_gradient_free() {
    let config = MatrConfig::tiny();
    let a = Matr::new(&config, Device::Cpu, 4).unwrap();
    let b = Matr::new(&config, Device::Cpu, 4).unwrap();
    let s = sample(&config);
    let (fa, ma) = a.forward(&s.input).unwrap();
    let (fb, mb) = b.forward(&s.input).unwrap();
    assert!(!fa.img_feats_c.requires_grad());
    assert!(
        fa.img_feats_c.equal(&fb.img_feats_c),
        "same seed, same weights"
    );
    assert!(ma.fine.img_pixels.equal(&mb.fine.img_pixels));
    assert_eq!(ma.coarse.distances.kind(), Kind::Float);
}

#[test]
fn tiny_loss_without_fine_pairs_or_positives_stays_finite() {
    let config = MatrConfig::tiny();
    let model = Matr::new(&config, Device::Cpu, 5).unwrap();
    let mut s = sample(&config);
    let empty = Tensor::zeros([0], (Kind::Int64, Device::Cpu));
    s.targets.fine_pairs = FinePairs {
        pixels_hw: Tensor::zeros([0, 2], (Kind::Int64, Device::Cpu)),
        pcd_indices: empty.shallow_clone(),
    };
    s.targets.coarse = CoarseGroundTruth {
        img_nodes: empty.shallow_clone(),
        pcd_nodes: empty,
        img_overlaps: Tensor::zeros([0], (Kind::Float, Device::Cpu)),
        pcd_overlaps: Tensor::zeros([0], (Kind::Float, Device::Cpu)),
    };
    let f = model.features(&s.input).unwrap();
    let l = model.loss(&f, &s.input.pyramid, &s.targets, 0.0).unwrap();
    // No anchor has a positive: the reference would return NaN; we return 0.
    assert_eq!(l.total.double_value(&[]), 0.0);
    l.total.backward();
}

#[test]
fn tiny_rejects_inputs_of_the_wrong_size() {
    let config = MatrConfig::tiny();
    let model = Matr::new(&config, Device::Cpu, 6).unwrap();
    let s = sample(&config);
    let wrong = MatrInput {
        image: Tensor::zeros([1, 3, 64, 64], (Kind::Float, Device::Cpu)),
        pyramid: s.input.pyramid,
    };
    let err = model.features(&wrong).unwrap_err().to_string();
    assert!(err.contains("96") && err.contains("128"), "{err}");
    let gray = Tensor::zeros([1, 1, 96, 128], (Kind::Float, Device::Cpu));
    assert!(
        model.image_stage(&gray).is_err(),
        "an RGB model refuses grey input"
    );
}

#[test]
fn tiny_glass_losses_follow_the_warmup_and_reach_the_glass_modules() {
    let config = tiny_glass();
    let model = Matr::new(&config, Device::Cpu, 7).unwrap();
    let s = sample(&config);
    let f = model.features(&s.input).unwrap();
    assert_eq!(f.image.normals.as_ref().unwrap().size(), [1, 3, 12, 16]);
    let early = model.loss(&f, &s.input.pyramid, &s.targets, 0.0).unwrap();
    assert!(early.normal.double_value(&[]) > 0.0);
    assert_eq!(
        early.consistency.double_value(&[]),
        0.0,
        "L_C is off before epoch 10"
    );
    let mid = model.loss(&f, &s.input.pyramid, &s.targets, 15.0).unwrap();
    let late = model.loss(&f, &s.input.pyramid, &s.targets, 25.0).unwrap();
    let (mid_c, late_c) = (
        mid.consistency.double_value(&[]),
        late.consistency.double_value(&[]),
    );
    assert!(late_c > 0.0, "L_C after the warm-up: {late_c}");
    assert!(
        (mid_c - 0.5 * late_c).abs() <= 1e-6 * late_c.max(1.0),
        "half way: {mid_c} vs {late_c}"
    );
    late.total.backward();
    let vars = model.var_store().variables();
    for prefix in [
        "lge.normal_head.",
        "lge.img_fusion.",
        "lge.pcd_fusion.",
        "gdc.img_gat.",
        "gdc.pcd_gate.",
    ] {
        let reached = vars.iter().any(|(name, var)| {
            name.starts_with(prefix) && {
                let g = var.grad();
                g.defined() && g.abs().max().double_value(&[]) > 0.0
            }
        });
        assert!(reached, "no gradient reaches {prefix}*");
    }
}

#[test]
fn tiny_glass_inference_rescores_matches_with_unit_cosines() {
    let config = tiny_glass();
    let model = Matr::new(&config, Device::Cpu, 8).unwrap();
    let s = sample(&config);
    let (_, m) = model.forward(&s.input).unwrap();
    assert!(m.fine.len() > 1);
    let scores = &m.fine.scores;
    assert!(scores.abs().max().double_value(&[]) <= 1.0 + 1e-5);
    assert_eq!(scores.isfinite().all().int64_value(&[]), 1);
}

#[test]
fn tiny_glass_needs_point_normals_and_labels() {
    let config = tiny_glass();
    let model = Matr::new(&config, Device::Cpu, 9).unwrap();
    let plain = sample(&MatrConfig::tiny());
    let err = model.features(&plain.input).unwrap_err().to_string();
    assert!(err.contains("coarse-node normals"), "{err}");
    let mut s = sample(&config);
    s.targets.normal_labels = None;
    let f = model.features(&s.input).unwrap();
    let err = model
        .loss(&f, &s.input.pyramid, &s.targets, 0.0)
        .unwrap_err()
        .to_string();
    assert!(err.contains("normal labels"), "{err}");
}

#[test]
fn tiny_ablation_rows_build_their_modules() {
    for (row, [lge, gdc, gat, dino]) in glass_model::config::ABLATION_ROWS {
        let config = MatrConfig::preset(&format!("tiny-{row}")).unwrap();
        let model = Matr::new(&config, Device::Cpu, 10).unwrap();
        let counts = model.parameter_counts().modules;
        let has = |name: &str| counts.iter().find(|(n, _)| n == name).map(|(_, c)| *c);
        assert_eq!(has("lge").is_some(), lge, "{row}");
        // GDC without LightGAT has no weights (L_C on the original features).
        assert_eq!(has("gdc").is_some(), gdc, "{row}");
        assert_eq!(has("gdc").is_some_and(|c| c > 0), gdc && gat, "{row}");
        assert_eq!(has("dino").is_some(), dino, "{row}");
    }
}

/// Length of the mean of the unit rows of `x (N, C)`: 1 when every row is the same direction.
fn mean_resultant(x: &Tensor) -> f64 {
    x.mean_dim(0, false, Kind::Float).norm().double_value(&[])
}

#[test]
fn tiny_centred_features_remove_the_modality_mean() {
    let plain = MatrConfig::tiny();
    let mut centred = plain.clone();
    centred.model.center_features = true;
    let s = sample(&plain);
    // The switch adds no parameters: the same seed gives the same weights.
    let fp = Matr::new(&plain, Device::Cpu, 6)
        .unwrap()
        .features(&s.input)
        .unwrap();
    let (fc, _) = Matr::new(&centred, Device::Cpu, 6)
        .unwrap()
        .forward(&s.input)
        .unwrap();
    assert!(fp.points.fine.equal(&fc.points.fine));
    for (name, p, c) in [
        ("image coarse", &fp.img_feats_c, &fc.img_feats_c),
        ("point coarse", &fp.pcd_feats_c, &fc.pcd_feats_c),
        (
            "image fine",
            fp.img_feats_f.full().unwrap(),
            fc.img_feats_f.full().unwrap(),
        ),
        ("point fine", &fp.pcd_feats_f, &fc.pcd_feats_f),
    ] {
        let norms = c.norm_scalaropt_dim(2.0, [1], false);
        assert!(
            (norms - 1.0).abs().max().double_value(&[]) < 1e-4,
            "{name}: unit rows"
        );
        let (rp, rc) = (mean_resultant(p), mean_resultant(c));
        eprintln!("{name}: mean resultant {rp:.3} plain, {rc:.3} centred");
        assert!(rc < rp && rc < 0.5, "{name}: {rp} plain, {rc} centred");
    }
}

/// Inference computes the fine image features only where fine matching reads them: the same
/// values as the full map's at every pixel (borders included), and the same matches.
#[test]
fn on_demand_fine_features_equal_the_full_map() {
    // tiny-glass: GDC re-scores the matches from the on-demand features too.
    for preset in ["tiny", "tiny-glass"] {
        on_demand_fine_features_equal_the_full_map_in(preset);
    }
}

fn on_demand_fine_features_equal_the_full_map_in(preset: &str) {
    use glass_model::matching::PixelRows;
    let mut config = MatrConfig::preset(preset).unwrap();
    config.matching.coarse.num_correspondences = 24;
    // Random weights: every top-k candidate counts, so that there are matches to compare.
    config.matching.fine.score_threshold = 0.0;
    config.matching.fine.mutual = false;
    let model = Matr::new(&config, Device::Cpu, 8).unwrap();
    let s = sample(&config);
    let (on_demand, matches) = model.forward(&s.input).unwrap();
    let every = tch::no_grad(|| model.features(&s.input)).unwrap();
    let table = every.img_feats_f.full().unwrap();
    let (h, w) = (96i64, 128i64);
    // Every pixel of the first and last rows and columns, and a stride through the inside.
    let mut pixels: Vec<i64> = (0..w).chain((h - 1) * w..h * w).collect();
    pixels.extend((0..h).flat_map(|y| [y * w, y * w + w - 1]));
    pixels.extend((0..h * w).step_by(37));
    let pixels = Tensor::from_slice(&pixels);
    let ours = tch::no_grad(|| on_demand.img_feats_f.rows(&pixels));
    let want = table.index_select(0, &pixels);
    let err = (&ours - &want).abs().max().double_value(&[]);
    eprintln!(
        "{preset}: on-demand fine features: max abs error {err:.2e} over {} pixels",
        pixels.size()[0]
    );
    assert!(err <= 1e-5, "max abs error {err}");
    // Asked for most pixels, the head computes the whole map at once: the same values.
    let all = Tensor::arange(h * w, (Kind::Int64, Device::Cpu));
    let whole = tch::no_grad(|| on_demand.img_feats_f.rows(&all));
    let whole_err = (&whole - table).abs().max().double_value(&[]);
    assert!(whole_err <= 1e-5, "whole map: max abs error {whole_err}");
    // (P, K) index tables come back as (P, K, C).
    let table2 = pixels.narrow(0, 0, 12).view([3, 4]);
    assert_eq!(on_demand.img_feats_f.rows(&table2).size(), [3, 4, 16]);

    let full = tch::no_grad(|| model.matching_stage(&every, &s.input.pyramid, None)).unwrap();
    assert!(!matches.fine.is_empty(), "the sample gives fine matches");
    assert!(matches.fine.img_pixels.equal(&full.fine.img_pixels));
    assert!(matches.fine.pcd_points.equal(&full.fine.pcd_points));
    let score_err = (&matches.fine.scores - &full.fine.scores)
        .abs()
        .max()
        .double_value(&[]);
    assert!(score_err <= 1e-5, "scores differ by {score_err}");
}

/// One `glass train` step (the step module's gradients, the optim module's Adam) of tiny-glass
/// with the EfficientNet-Lite0 branch: the encoder's variables before and after, by name.
fn effnet_step(freeze: bool) -> Vec<(String, Tensor, Tensor)> {
    let mut config = tiny_glass();
    config.model.glass.efficientnet.enabled = true;
    config.model.glass.efficientnet.freeze = freeze;
    let model = Matr::new(&config, Device::Cpu, 5).unwrap();
    let s = sample(&config);
    let before: Vec<(String, Tensor)> = model
        .var_store()
        .variables()
        .into_iter()
        .filter(|(n, _)| n.starts_with("effnet."))
        .map(|(n, t)| (n, t.detach().copy()))
        .collect();
    let params = glass_model::step::trainable(&model);
    let g = glass_model::step::gradients(&model, &params, &s.input, &s.targets, 0.0).unwrap();
    assert!(!g.grads.is_empty(), "the step has gradients");
    let mut adam = glass_model::optim::Adam::new(1e-3, 0.0);
    adam.step(&params, &g.grads).unwrap();
    let after = model.var_store().variables();
    before
        .into_iter()
        .map(|(n, b)| {
            let a = after[&n].detach().copy();
            (n, b, a)
        })
        .collect()
}

#[test]
fn tiny_effnet_frozen_step_leaves_the_encoder_and_trains_its_projections() {
    let vars = effnet_step(true);
    let mut projections = 0;
    for (name, before, after) in &vars {
        if name.starts_with("effnet.net.") {
            assert!(before.equal(after), "{name} changed although frozen");
        } else {
            assert!(!before.equal(after), "{name} (a projection) did not train");
            projections += 1;
        }
    }
    assert_eq!(projections, 4, "proj8 and proj16, weight and bias");
}

#[test]
fn tiny_effnet_fine_tuned_step_changes_the_encoder_but_not_its_bn_statistics() {
    let vars = effnet_step(false);
    let (mut changed, mut trainable) = (0, 0);
    for (name, before, after) in &vars {
        if !name.starts_with("effnet.net.") {
            continue;
        }
        if name.ends_with("running_mean") || name.ends_with("running_var") {
            // BatchNorm stays in eval mode: its statistics are ImageNet's.
            assert!(before.equal(after), "{name} changed");
            continue;
        }
        trainable += 1;
        if !before.equal(after) {
            changed += 1;
        }
    }
    eprintln!("{changed} of {trainable} encoder weights changed");
    // The stem (conv, BN weight and bias), _blocks.0 (2 convs, 2 BNs), _blocks.1-10 (3 + 3 BNs).
    assert_eq!(trainable, 3 + 6 + 10 * 9);
    assert_eq!(
        changed, trainable,
        "every encoder weight trains when not frozen"
    );
}
