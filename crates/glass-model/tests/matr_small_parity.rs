//! Stage-by-stage parity with the public 2D3D-MATR code on the reduced-width fixture
//! `shared/data/reference/matr-small` (see its README): the fixture's PyTorch weights load through
//! the name map, and every stage, fed the fixture's own inputs for that stage, reproduces the
//! fixture's outputs (features within 1e-4 absolute, identical match indices, losses within 1e-4
//! relative with the reference code's negative rule).

use std::path::PathBuf;
use std::sync::{Mutex, OnceLock};

use glass_model::checkpoint::load_reference_state_dict;
use glass_model::config::{MatrConfig, NegativeOverlapRule};
use glass_model::fusion::{image_tokens, normalized_grid, FusedTokens};
use glass_model::layers::l2_normalize;
use glass_model::loss::{coarse_loss, fine_loss, CoarseGroundTruth, FineLossInputs, FinePairs};
use glass_model::matching::{coarse_matching, fine_matching, CoarseMatches};
use glass_model::model::{Matr, DEPTH_LIMIT_M};
use glass_model::ops::{back_project, pixel_grid, render};
use glass_model::patches::{point_patches, ImagePatches};
use glass_model::point_backbone::PointPyramid;
use glass_model::pyramid::image_node_features;
use tch::{Device, Kind, Tensor};

fn dir() -> PathBuf {
    glass_testkit::matr_small_dir()
}

/// A fixture array.
fn npy(name: &str) -> Tensor {
    let path = dir().join(format!("{name}.npy"));
    Tensor::read_npy(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn manifest() -> serde_json::Value {
    let text = std::fs::read_to_string(dir().join("manifest.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

/// The fixture's config: paper-7scenes with the reduced widths of `manifest.config_differences`.
fn fixture_config() -> MatrConfig {
    let mut c = MatrConfig::paper_7scenes();
    c.model.image_backbone.init_dim = 16;
    c.model.image_backbone.output_dim = 16;
    c.model.point_backbone.init_dim = 32;
    c.model.point_backbone.output_dim = 16;
    c.model.point_backbone.neighbour_limits = Some(vec![5, 11, 20, 25]);
    c.model.transformer.hidden_dim = 32;
    c.model.transformer.output_dim = 32;
    c
}

fn model() -> Matr {
    let path = dir().join("model_state_dict.safetensors");
    load_reference_state_dict(&path, &fixture_config(), Device::Cpu).unwrap()
}

fn max_abs(a: &Tensor, b: &Tensor) -> f64 {
    assert_eq!(a.size(), b.size(), "shapes differ");
    (a - b).abs().max().double_value(&[])
}

fn assert_close(name: &str, ours: &Tensor, reference: &Tensor, tol: f64) {
    let err = max_abs(ours, reference);
    eprintln!("{name}: max |ours - reference| = {err:.3e}");
    assert!(err <= tol, "{name}: max abs error {err:e} > {tol:e}");
}

fn assert_same_i64(name: &str, ours: &Tensor, reference: &Tensor) {
    let a: Vec<i64> = Vec::try_from(ours.reshape([-1])).unwrap();
    let b: Vec<i64> = Vec::try_from(reference.reshape([-1])).unwrap();
    assert_eq!(a, b, "{name}");
    eprintln!("{name}: {} indices identical", a.len());
}

/// `t[..., rows, cols]` for NCHW maps.
fn crop(t: &Tensor, r0: i64, r1: i64, c0: i64, c1: i64) -> Tensor {
    t.narrow(2, r0, r1 - r0).narrow(3, c0, c1 - c0)
}

fn assert_stats(name: &str, ours: &Tensor) {
    let stats = &manifest()["stats"][name];
    let sum = stats["sum"].as_f64().unwrap();
    let abs_sum = stats["abs_sum"].as_f64().unwrap();
    let o = ours.to_kind(Kind::Double);
    let (s, a) = (
        o.sum(Kind::Double).double_value(&[]),
        o.abs().sum(Kind::Double).double_value(&[]),
    );
    let n = ours.numel() as f64;
    eprintln!("{name}: sum {s} vs {sum}, abs_sum {a} vs {abs_sum}");
    // 1e-4 per element bounds the sums by 1e-4 * n.
    assert!(
        (s - sum).abs() <= 1e-4 * n && (a - abs_sum).abs() <= 1e-4 * n,
        "{name} stats"
    );
}

fn fixture_pyramid() -> PointPyramid {
    let list = |name: &str, n: usize| {
        (0..n)
            .map(|i| npy(&format!("{name}_{i}")))
            .collect::<Vec<_>>()
    };
    PointPyramid::new(
        list("in_points", 4),
        list("in_neighbors", 4),
        list("in_subsampling", 3),
        list("in_upsampling", 3),
    )
    .unwrap()
}

/// Our image backbone on the fixture image, computed once: `(coarse, fine)`.
fn image_outputs() -> (Tensor, Tensor) {
    static CACHE: OnceLock<Mutex<(Tensor, Tensor)>> = OnceLock::new();
    let cell = CACHE.get_or_init(|| {
        let image = npy("in_image").unsqueeze(1);
        let f = tch::no_grad(|| model().image_stage(&image).unwrap());
        Mutex::new((f.coarse, f.fine.full().unwrap().shallow_clone()))
    });
    let guard = cell.lock().unwrap();
    (guard.0.shallow_clone(), guard.1.shallow_clone())
}

/// Our normalised `(H*W, 16)` fine image features.
fn fine_image_feats() -> Tensor {
    let (_, fine) = image_outputs();
    l2_normalize(&fine.squeeze_dim(0).view([16, -1]).transpose(0, 1), 1)
}

#[test]
fn weights_load_and_count_1_934_304_parameters() {
    let m = model();
    let counts = m.parameter_counts();
    assert_eq!(counts.total, 1_934_304);
    assert_eq!(m.var_store().variables().len(), 389);
}

#[test]
fn image_backbone_matches_reference() {
    let image = npy("in_image").unsqueeze(1);
    let f = tch::no_grad(|| model().image_stage(&image).unwrap());
    assert_close(
        "latent_s4 crop",
        &crop(&f.coarse, 20, 40, 30, 50),
        &npy("img_backbone_out_s4_crop"),
        1e-4,
    );
    assert_close(
        "latent_s3 crop",
        &crop(&f.latent_s3, 40, 60, 60, 80),
        &npy("img_backbone_out_s3_crop"),
        1e-4,
    );
    assert_close(
        "latent_s2 crop",
        &crop(&f.latent_s2, 100, 124, 140, 172),
        &npy("img_backbone_out_s2_crop"),
        1e-4,
    );
    assert_close(
        "fine crop",
        &crop(f.fine.full().unwrap(), 220, 260, 300, 340),
        &npy("img_backbone_out_fine_crop"),
        1e-4,
    );
    let fine = f.fine.full().unwrap();
    let stride16 = fine
        .index_select(
            2,
            &Tensor::arange_start_step(0, 480, 16, (Kind::Int64, Device::Cpu)),
        )
        .index_select(
            3,
            &Tensor::arange_start_step(0, 640, 16, (Kind::Int64, Device::Cpu)),
        );
    assert_close(
        "fine stride 16",
        &stride16,
        &npy("img_backbone_out_fine_stride16"),
        1e-4,
    );
    assert_stats("img_backbone_out_s4", &f.coarse);
    assert_stats("img_backbone_out_s3", &f.latent_s3);
    assert_stats("img_backbone_out_s2", &f.latent_s2);
    assert_stats("img_backbone_out_fine", fine);
    // The image tokens: the coarse map resized to 24 x 32 and flattened.
    assert_close(
        "image tokens",
        &image_tokens(&f.coarse, 24, 32),
        &npy("transformer_in_img_feats"),
        1e-4,
    );
}

#[test]
fn point_backbone_matches_reference() {
    let pyramid = fixture_pyramid();
    let f = tch::no_grad(|| model().point_stage(&pyramid).unwrap());
    let every16 = |t: &Tensor| {
        let n = t.size()[0];
        t.index_select(
            0,
            &Tensor::arange_start_step(0, n, 16, (Kind::Int64, Device::Cpu)),
        )
    };
    assert_close("fine", &f.fine, &npy("pcd_backbone_out_fine"), 1e-4);
    assert_close(
        "decoder3 rows",
        &every16(&f.latent_s3),
        &npy("pcd_backbone_out_s3_every16"),
        1e-4,
    );
    assert_close(
        "decoder2 rows",
        &every16(&f.latent_s2),
        &npy("pcd_backbone_out_s2_every16"),
        1e-4,
    );
    assert_close(
        "coarse",
        &f.coarse,
        &npy("transformer_in_pcd_feats").squeeze_dim(0),
        1e-4,
    );
}

#[test]
fn transformer_matches_reference() {
    let pixels = npy("transformer_in_img_pixels");
    assert_close(
        "normalised grid",
        &normalized_grid(24, 32, Device::Cpu).unsqueeze(0),
        &pixels,
        0.0,
    );
    let out = tch::no_grad(|| {
        model()
            .fuse(
                &npy("transformer_in_img_feats"),
                &pixels,
                &npy("transformer_in_pcd_feats"),
                &npy("transformer_in_pcd_points"),
            )
            .unwrap()
    });
    assert_close(
        "image tokens out",
        &out.img,
        &npy("transformer_out_img"),
        1e-4,
    );
    assert_close(
        "point tokens out",
        &out.pcd,
        &npy("transformer_out_pcd"),
        1e-4,
    );
}

#[test]
fn image_pyramid_and_node_features_match_reference() {
    let tokens = FusedTokens {
        img: npy("transformer_out_img"),
        pcd: npy("transformer_out_pcd"),
    };
    let (levels, _img_c, pcd_c) = tch::no_grad(|| model().pyramid_stage(&tokens));
    for (l, level) in levels.iter().enumerate() {
        assert_close(
            &format!("pyramid level {l}"),
            level,
            &npy(&format!("img_pyramid_out_{l}")),
            1e-4,
        );
    }
    assert_close("point node features", &pcd_c, &npy("out_pcd_feats_c"), 1e-4);
}

#[test]
fn patches_match_reference() {
    let points = npy("in_points_0");
    let nodes = npy("in_points_3");
    let p = point_patches(&points, &nodes, 128, 5).unwrap();
    assert_same_i64("node sizes", &p.node_sizes, &npy("pcd_node_sizes"));
    assert!(
        p.node_masks.equal(&npy("pcd_node_masks")),
        "point node masks"
    );
    let ids = npy("matched_pcd_node_ids");
    assert_same_i64(
        "matched node knn",
        &p.knn_indices.index_select(0, &ids),
        &npy("matched_pcd_node_knn_indices"),
    );
    // Image patch validity from the depth (the reference's training / evaluation masks).
    let (_, valid) = back_project(
        &npy("in_depth").squeeze_dim(0),
        &npy("in_intrinsics"),
        DEPTH_LIMIT_M,
    );
    let patches =
        ImagePatches::new(&fixture_config().model.patches, Some(&valid), Device::Cpu).unwrap();
    assert!(
        patches.node_masks.equal(&npy("img_node_masks")),
        "image node masks"
    );
}

fn fixture_node_features() -> (Tensor, Tensor) {
    let levels: Vec<Tensor> = (0..3)
        .map(|l| npy(&format!("img_pyramid_out_{l}")))
        .collect();
    (image_node_features(&levels), npy("out_pcd_feats_c"))
}

#[test]
fn coarse_matching_matches_reference() {
    let (img_c, pcd_c) = fixture_node_features();
    let config = fixture_config();
    let patches = ImagePatches::new(&config.model.patches, None, Device::Cpu).unwrap();
    let m = coarse_matching(
        &img_c,
        &pcd_c,
        &npy("img_node_masks"),
        &npy("pcd_node_masks"),
        &patches.node_levels,
        &config.matching.coarse,
    );
    assert_same_i64(
        "coarse image nodes",
        &m.img_nodes,
        &npy("out_img_node_corr_indices"),
    );
    assert_same_i64(
        "coarse point nodes",
        &m.pcd_nodes,
        &npy("out_pcd_node_corr_indices"),
    );
    assert_same_i64(
        "coarse levels",
        &m.img_levels,
        &npy("out_img_node_corr_levels"),
    );
    assert_close(
        "coarse scores",
        &m.distances,
        &npy("out_node_corr_scores"),
        1e-4,
    );
}

#[test]
fn fine_matching_matches_reference() {
    let config = fixture_config();
    let img_f = fine_image_feats();
    let used = npy("fine_used_pixel_indices");
    assert_close(
        "fine image features read by the matcher",
        &img_f.index_select(0, &used),
        &npy("fine_used_img_feats"),
        1e-4,
    );
    let pcd_f = l2_normalize(&npy("pcd_backbone_out_fine"), 1);
    let points = npy("in_points_0");
    let pcd_patches = point_patches(&points, &npy("in_points_3"), 128, 5).unwrap();
    let img_patches = ImagePatches::new(&config.model.patches, None, Device::Cpu).unwrap();
    let coarse = CoarseMatches {
        img_nodes: npy("out_img_node_corr_indices"),
        pcd_nodes: npy("out_pcd_node_corr_indices"),
        distances: npy("out_node_corr_scores"),
        img_levels: npy("out_img_node_corr_levels"),
    };
    let (depth, k, t) = (
        npy("in_depth").squeeze_dim(0),
        npy("in_intrinsics"),
        npy("in_transform"),
    );
    let (img_points, _) = back_project(&depth, &k, DEPTH_LIMIT_M);
    let img_pixels = pixel_grid(480, 640, Device::Cpu);
    let pcd_pixels = render(&points, &k, &t);
    for (prefix, threshold) in [("out", 0.75), ("variant_finethr0.5", 0.5)] {
        let mut fine_config = config.matching.fine.clone();
        fine_config.score_threshold = threshold;
        let m = fine_matching(
            &img_f,
            &pcd_f,
            &coarse,
            &img_patches,
            &pcd_patches,
            &fine_config,
        );
        assert_same_i64(
            &format!("{prefix} pixels"),
            &m.img_pixels,
            &npy(&format!("{prefix}_img_corr_indices")),
        );
        assert_same_i64(
            &format!("{prefix} points"),
            &m.pcd_points,
            &npy(&format!("{prefix}_pcd_corr_indices")),
        );
        assert_close(
            &format!("{prefix} scores"),
            &m.scores,
            &npy(&format!("{prefix}_corr_scores")),
            1e-4,
        );
        let f = |name: &str| npy(&format!("{prefix}_{name}"));
        assert_close(
            "pixels (h, w)",
            &img_pixels.index_select(0, &m.img_pixels),
            &f("img_corr_pixels"),
            0.0,
        );
        assert_close(
            "image points",
            &img_points.index_select(0, &m.img_pixels),
            &f("img_corr_points"),
            1e-6,
        );
        assert_close(
            "cloud points",
            &points.index_select(0, &m.pcd_points),
            &f("pcd_corr_points"),
            0.0,
        );
        assert_close(
            "cloud pixels",
            &pcd_pixels.index_select(0, &m.pcd_points),
            &f("pcd_corr_pixels"),
            1e-3,
        );
    }
}

fn rel_err(ours: &Tensor, reference: &Tensor) -> f64 {
    let (a, b) = (
        ours.double_value(&[]),
        reference.reshape([-1]).double_value(&[0]),
    );
    (a - b).abs() / b.abs()
}

#[test]
fn losses_match_reference() {
    let mut config = fixture_config();
    config.loss.coarse.negative_rule = NegativeOverlapRule::ReferenceCode;
    let (img_c, pcd_c) = fixture_node_features();
    let gt = CoarseGroundTruth {
        img_nodes: npy("gt_img_node_corr_indices"),
        pcd_nodes: npy("gt_pcd_node_corr_indices"),
        img_overlaps: npy("gt_img_node_corr_overlaps"),
        pcd_overlaps: npy("gt_pcd_node_corr_overlaps"),
    };
    let c_loss = coarse_loss(&img_c, &pcd_c, &gt, &config.loss.coarse);
    let e = rel_err(&c_loss, &npy("train_c_loss"));
    eprintln!(
        "coarse loss {} vs {}: rel {e:.2e}",
        c_loss.double_value(&[]),
        npy("train_c_loss").double_value(&[0])
    );
    assert!(e < 1e-4);

    // The paper's negatives give a different (here larger or equal) negative set, so a different loss.
    let mut paper = config.loss.coarse.clone();
    paper.negative_rule = NegativeOverlapRule::Paper;
    let p_loss = coarse_loss(&img_c, &pcd_c, &gt, &paper).double_value(&[]);
    eprintln!("coarse loss with the paper's negatives: {p_loss}");
    assert!(p_loss.is_finite());

    let (depth, k, t) = (
        npy("in_depth").squeeze_dim(0),
        npy("in_intrinsics"),
        npy("in_transform"),
    );
    let (img_points, _) = back_project(&depth, &k, DEPTH_LIMIT_M);
    let points = npy("in_points_0");
    let pcd_pixels = render(&points, &k, &t);
    let img_f = fine_image_feats();
    let pcd_f = l2_normalize(&npy("pcd_backbone_out_fine"), 1);
    let inputs = FineLossInputs {
        img_points: &img_points,
        img_feats: &img_f,
        pcd_points: &points,
        pcd_pixels: &pcd_pixels,
        pcd_feats: &pcd_f,
        cloud_to_camera: &t,
        image_width: 640,
    };
    let pairs = FinePairs::select(
        &npy("gt_img_corr_pixels"),
        &npy("gt_pcd_corr_indices"),
        &npy("train_fine_sel_indices"),
    );
    let (f_loss, recall) = fine_loss(&inputs, &pairs, &config.loss.fine).unwrap();
    let e = rel_err(&f_loss, &npy("train_f_loss"));
    eprintln!(
        "fine loss {} vs {}: rel {e:.2e}",
        f_loss.double_value(&[]),
        npy("train_f_loss").double_value(&[0])
    );
    assert!(e < 1e-4);
    assert!(rel_err(&recall, &npy("train_f_recall")) < 1e-4);
    let total = &c_loss + &f_loss;
    assert!(rel_err(&total, &npy("train_loss")) < 1e-4);
}
