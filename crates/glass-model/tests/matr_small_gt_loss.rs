//! The training losses of the matr-small fixture from OUR ground truth (glass-data's `gt`):
//! the recomputed pixel-point pairs and patch correspondences equal the reference's, and fed to
//! our losses (with the reference code's negative rule and the fixture's sampled rows) they give
//! the reference's `train_c_loss` / `train_f_loss` within 1e-4 relative.

use glass_data::gt::{self, GtConfig, RowConvention};
use glass_geometry::{DepthMap, Intrinsics, Se3};
use glass_model::config::{MatrConfig, NegativeOverlapRule};
use glass_model::fusion::FusedTokens;
use glass_model::layers::l2_normalize;
use glass_model::loss::{coarse_loss, CoarseGroundTruth, FinePairs};
use glass_model::model::{FineImageFeatures, MatrFeatures, TrainingTargets};
use glass_model::point_backbone::PointPyramid;
use glass_model::pyramid::image_node_features;
use nalgebra::{Matrix3, Rotation3, Vector3};
use tch::{Device, Tensor};

fn npy(name: &str) -> Tensor {
    let path = glass_testkit::matr_small_dir().join(format!("{name}.npy"));
    Tensor::read_npy(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn vec_f32(t: &Tensor) -> Vec<f32> {
    Vec::try_from(t.reshape([-1])).unwrap()
}

fn points(name: &str) -> Vec<[f32; 3]> {
    vec_f32(&npy(name))
        .chunks_exact(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect()
}

fn scalar(name: &str) -> f64 {
    npy(name).reshape([-1]).double_value(&[0])
}

#[test]
fn losses_from_our_ground_truth_match_reference() {
    // Ground truth from the fixture's raw inputs.
    let depth_mm = vec_f32(&npy("in_depth"));
    let depth_m = depth_mm
        .iter()
        .map(|&mm| (f64::from(mm) / 1000.0) as f32)
        .collect();
    let depth = DepthMap::from_metres(640, 480, depth_m).unwrap();
    let k = vec_f32(&npy("in_intrinsics"));
    let intrinsics = Intrinsics::new(k[0].into(), k[4].into(), k[2].into(), k[5].into()).unwrap();
    let t = vec_f32(&npy("in_transform"));
    let m = |r: usize, c: usize| f64::from(t[r * 4 + c]);
    let cloud_to_camera = Se3::new(
        Rotation3::from_matrix_unchecked(Matrix3::from_fn(m)),
        Vector3::new(m(0, 3), m(1, 3), m(2, 3)),
    );
    let config = GtConfig {
        row_convention: RowConvention::ReferenceTrueDivision,
        ..GtConfig::default()
    };
    let truth = gt::compute(
        &depth,
        &intrinsics,
        &points("in_points_0"),
        &points("in_points_3"),
        &cloud_to_camera,
        &config,
    )
    .unwrap();

    // Identical pixel-point pairs, in the same order.
    let pixels_hw: Vec<i64> = truth
        .pairs
        .pixels_hw()
        .iter()
        .flat_map(|&[h, w]| [h as i64, w as i64])
        .collect();
    let pixels_hw = Tensor::from_slice(&pixels_hw).view([-1, 2]);
    let pcd_indices = Tensor::from_slice(
        &truth
            .pairs
            .point_indices
            .iter()
            .map(|&i| i as i64)
            .collect::<Vec<_>>(),
    );
    assert!(
        pixels_hw.equal(&npy("gt_img_corr_pixels")),
        "pixel-point pairs (pixels)"
    );
    assert!(
        pcd_indices.equal(&npy("gt_pcd_corr_indices")),
        "pixel-point pairs (points)"
    );
    let pp = &truth.patch_pairs;
    assert_eq!(pp.len(), 2415);
    let coarse = CoarseGroundTruth {
        img_nodes: Tensor::from_slice(
            &pp.image_nodes.iter().map(|&i| i as i64).collect::<Vec<_>>(),
        ),
        pcd_nodes: Tensor::from_slice(
            &pp.point_nodes.iter().map(|&i| i as i64).collect::<Vec<_>>(),
        ),
        img_overlaps: Tensor::from_slice(&pp.image_overlaps),
        pcd_overlaps: Tensor::from_slice(&pp.point_overlaps),
    };

    // Features: the fixture's stage outputs (their parity is tested in matr_small_parity.rs).
    let mut mc = MatrConfig::paper_7scenes();
    mc.model.image_backbone.init_dim = 16;
    mc.model.image_backbone.output_dim = 16;
    mc.model.point_backbone.init_dim = 32;
    mc.model.point_backbone.output_dim = 16;
    mc.model.transformer.hidden_dim = 32;
    mc.model.transformer.output_dim = 32;
    mc.loss.coarse.negative_rule = NegativeOverlapRule::ReferenceCode;
    let path = glass_testkit::matr_small_dir().join("model_state_dict.safetensors");
    let model =
        glass_model::checkpoint::load_reference_state_dict(&path, &mc, Device::Cpu).unwrap();
    let pyramid = PointPyramid::new(
        (0..4).map(|i| npy(&format!("in_points_{i}"))).collect(),
        (0..4).map(|i| npy(&format!("in_neighbors_{i}"))).collect(),
        (0..3)
            .map(|i| npy(&format!("in_subsampling_{i}")))
            .collect(),
        (0..3).map(|i| npy(&format!("in_upsampling_{i}"))).collect(),
    )
    .unwrap();
    let image = tch::no_grad(|| model.image_stage(&npy("in_image").unsqueeze(1)).unwrap());
    let points_f = tch::no_grad(|| model.point_stage(&pyramid).unwrap());
    let levels: Vec<Tensor> = (0..3)
        .map(|l| npy(&format!("img_pyramid_out_{l}")))
        .collect();
    let features = MatrFeatures {
        img_feats_f: FineImageFeatures::Full {
            raw: image
                .fine
                .full()
                .unwrap()
                .squeeze_dim(0)
                .view([16, -1])
                .transpose(0, 1),
            table: std::sync::OnceLock::new(),
        },
        pcd_feats_f: l2_normalize(&npy("pcd_backbone_out_fine"), 1),
        img_feats_c: image_node_features(&levels),
        pcd_feats_c: npy("out_pcd_feats_c"),
        img_levels: levels,
        tokens: FusedTokens {
            img: npy("transformer_out_img"),
            pcd: npy("transformer_out_pcd"),
        },
        image,
        points: points_f,
    };
    let targets = TrainingTargets {
        fine_pairs: FinePairs::select(&pixels_hw, &pcd_indices, &npy("train_fine_sel_indices")),
        coarse,
        depth_mm: npy("in_depth").squeeze_dim(0),
        intrinsics: npy("in_intrinsics"),
        cloud_to_camera: npy("in_transform"),
        normal_labels: None,
    };
    let losses = model.loss(&features, &pyramid, &targets, 0.0).unwrap();
    let rel = |ours: &Tensor, name: &str| {
        let (a, b) = (ours.double_value(&[]), scalar(name));
        eprintln!("{name}: ours {a} reference {b}");
        (a - b).abs() / b.abs()
    };
    assert!(rel(&losses.coarse, "train_c_loss") < 1e-4);
    assert!(rel(&losses.fine, "train_f_loss") < 1e-4);
    assert!(rel(&losses.total, "train_loss") < 1e-4);
    assert!(rel(&losses.fine_recall, "train_f_recall") < 1e-4);

    // The same ground truth through the paper's negatives differs from the code's.
    let paper = coarse_loss(
        &features.img_feats_c,
        &features.pcd_feats_c,
        &targets.coarse,
        &MatrConfig::paper_7scenes().loss.coarse,
    );
    assert!((paper.double_value(&[]) - losses.coarse.double_value(&[])).abs() > 1e-6);
}
