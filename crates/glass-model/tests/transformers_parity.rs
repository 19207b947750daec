//! Parity of the DINOv2 and Depth Anything forwards with Hugging Face transformers (5.27.1) on
//! tiny random models, from the fixtures of `scripts/fixtures/make_transformers_fixture.py`
//! (weights, HF config.json, inputs and outputs), and the errors of loading and input checks.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use glass_model::checkpoint::{read_tensor_file, write_tensor_file};
use glass_model::depth_anything::{
    preprocess_to, DepthAnything, DepthAnythingConfig, DepthEstimationType, ResizeRule,
};
use glass_model::dinov2::{Dinov2, Dinov2Config};
use glass_model::ModelError;
use tch::{Device, Kind, Tensor};

const TOL: f64 = 1e-4;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/transformers")
        .join(name)
}

fn io(name: &str) -> BTreeMap<String, Tensor> {
    read_tensor_file(&fixture(&format!("{name}_io.safetensors")))
        .unwrap()
        .tensors
}

fn max_abs_err(got: &Tensor, want: &Tensor) -> f64 {
    assert_eq!(got.size(), want.size(), "shapes differ");
    (got - want).abs().max().double_value(&[])
}

fn check(what: &str, got: &Tensor, want: &Tensor) {
    let err = max_abs_err(got, want);
    println!("{what}: max abs error {err:.3e}");
    assert!(err < TOL, "{what}: max abs error {err} >= {TOL}");
}

fn dinov2(name: &str) -> Dinov2 {
    let config = Dinov2Config::from_hf_json(&fixture(&format!("{name}_config.json"))).unwrap();
    Dinov2::load(
        &fixture(&format!("{name}.safetensors")),
        &config,
        Device::Cpu,
    )
    .unwrap()
}

#[test]
fn hf_config_json_maps_to_our_configs() {
    let c = Dinov2Config::from_hf_json(&fixture("dinov2_tiny_config.json")).unwrap();
    assert_eq!(c, Dinov2Config::tiny());
    let s = Dinov2Config::from_hf_json(&fixture("dinov2_swiglu_tiny_config.json")).unwrap();
    assert!(s.use_swiglu_ffn);
    assert_eq!(s.mlp_hidden_size(), 48);
    let d = DepthAnythingConfig::from_hf_json(&fixture("depth_anything_tiny_config.json")).unwrap();
    assert_eq!(d.out_indices, vec![1, 2, 3, 4]);
    assert_eq!(d.reassemble_factors, vec![4.0, 2.0, 1.0, 0.5]);
    assert_eq!(d.neck_hidden_sizes, vec![4, 8, 12, 16]);
    assert_eq!(d.backbone.hidden_size, 16);
    assert_eq!(d.depth_estimation_type, DepthEstimationType::Relative);
    let m = DepthAnythingConfig::from_hf_json(&fixture("depth_anything_tiny_metric_config.json"))
        .unwrap();
    assert_eq!(m.depth_estimation_type, DepthEstimationType::Metric);
    assert_eq!(m.max_depth, 20.0);
}

#[test]
fn dinov2_matches_transformers() {
    let model = dinov2("dinov2_tiny");
    let io = io("dinov2_tiny");
    let x = &io["pixel_values"];
    tch::no_grad(|| {
        let last = model.forward(x).unwrap();
        check("dinov2 last_hidden_state", &last, &io["last_hidden_state"]);

        // The map is the normalised patch tokens, row by row: (B, d, 3, 4).
        let map = model.patch_feature_map(x).unwrap();
        let want = io["last_hidden_state"]
            .narrow(1, 1, 12)
            .reshape([2, 3, 4, 32])
            .permute([0, 3, 1, 2]);
        check("dinov2 patch_feature_map", &map, &want);

        // HF hidden_states: embeddings, then each block, before the final layernorm.
        let states = model.hidden_states(x, &[0, 1, 2], false).unwrap();
        for (i, s) in states.iter().enumerate() {
            check(
                &format!("dinov2 hidden_states.{i}"),
                s,
                &io[&format!("hidden_states.{i}")],
            );
        }
    });
}

#[test]
fn dinov2_swiglu_matches_transformers_in_both_weight_layouts() {
    let io = io("dinov2_swiglu_tiny");
    let config = Dinov2Config::from_hf_json(&fixture("dinov2_swiglu_tiny_config.json")).unwrap();
    for file in [
        "dinov2_swiglu_tiny.safetensors",
        "dinov2_swiglu_tiny_published.safetensors",
    ] {
        let model = Dinov2::load(&fixture(file), &config, Device::Cpu).unwrap();
        let last = tch::no_grad(|| model.forward(&io["pixel_values"]).unwrap());
        check(
            &format!("dinov2 swiglu ({file})"),
            &last,
            &io["last_hidden_state"],
        );
        let square = tch::no_grad(|| model.forward(&io["pixel_values_square"]).unwrap());
        check(
            &format!("dinov2 swiglu 56 x 56 ({file})"),
            &square,
            &io["last_hidden_state_square"],
        );
    }
}

#[test]
fn the_published_layout_is_our_variable_naming() {
    // A published hub file loads with no renaming: its keys are our variable names.
    let config = Dinov2Config::from_hf_json(&fixture("dinov2_swiglu_tiny_config.json")).unwrap();
    let model = Dinov2::new(&config, Device::Cpu).unwrap();
    let file = read_tensor_file(&fixture("dinov2_swiglu_tiny_published.safetensors")).unwrap();
    let ours: Vec<String> = {
        let mut v: Vec<String> = model.var_store().variables().into_keys().collect();
        v.sort();
        v
    };
    let theirs: Vec<String> = file.tensors.into_keys().collect();
    assert_eq!(ours, theirs);
    assert!(ours.contains(&"encoder.layer.0.attention.attention.query.weight".to_string()));
}

#[test]
fn a_dinov2_prefix_is_accepted() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("prefixed.safetensors");
    let file = read_tensor_file(&fixture("dinov2_tiny.safetensors")).unwrap();
    let mut tensors: BTreeMap<String, Tensor> = file
        .tensors
        .into_iter()
        .map(|(k, t)| (format!("dinov2.{k}"), t))
        .collect();
    // A classification head beside the backbone is ignored.
    tensors.insert(
        "classifier.weight".into(),
        Tensor::zeros([2, 64], (Kind::Float, Device::Cpu)),
    );
    write_tensor_file(&path, &tensors, Default::default()).unwrap();
    let model = Dinov2::load(&path, &Dinov2Config::tiny(), Device::Cpu).unwrap();
    let io = io("dinov2_tiny");
    let last = tch::no_grad(|| model.forward(&io["pixel_values"]).unwrap());
    check("dinov2 (dinov2. prefix)", &last, &io["last_hidden_state"]);
}

fn depth_anything(config_name: &str) -> DepthAnything {
    let config =
        DepthAnythingConfig::from_hf_json(&fixture(&format!("{config_name}_config.json"))).unwrap();
    DepthAnything::load(
        &fixture("depth_anything_tiny.safetensors"),
        &config,
        Device::Cpu,
    )
    .unwrap()
}

#[test]
fn depth_anything_matches_transformers() {
    for name in ["depth_anything_tiny", "depth_anything_tiny_metric"] {
        let model = depth_anything(name);
        let io = io(name);
        let x = &io["pixel_values"];
        tch::no_grad(|| {
            let stages = model.backbone_stages(x).unwrap();
            assert_eq!(stages.len(), 4);
            for (i, s) in stages.iter().enumerate() {
                check(&format!("{name} stage.{i}"), s, &io[&format!("stage.{i}")]);
            }
            let depth = model.forward(x).unwrap();
            assert_eq!(depth.size(), vec![1, 42, 56]);
            check(
                &format!("{name} predicted_depth"),
                &depth,
                &io["predicted_depth"],
            );
        });
    }
}

#[test]
fn preprocess_matches_the_hf_image_processor() {
    let io = io("preprocess");
    let image = io["image"].to_kind(Kind::Uint8);
    let got = preprocess_to(&image, 56, 56, ResizeRule::HfKeepAspect).unwrap();
    assert_eq!(got.size(), vec![1, 3, 42, 56]);
    check("preprocess pixel_values", &got, &io["pixel_values"]);
}

fn expect_checkpoint_error(result: glass_model::Result<Dinov2>, path: &Path, needles: &[&str]) {
    match result {
        Err(ModelError::Checkpoint { path: p, reason }) => {
            assert_eq!(p, path, "the error names the file");
            for needle in needles {
                assert!(reason.contains(needle), "{reason:?} lacks {needle:?}");
            }
            println!("error: {}", ModelError::Checkpoint { path: p, reason });
        }
        other => panic!("expected a checkpoint error, got {other:?}"),
    }
}

#[test]
fn a_missing_key_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("missing.safetensors");
    let mut tensors = read_tensor_file(&fixture("dinov2_tiny.safetensors"))
        .unwrap()
        .tensors;
    assert!(tensors.remove("layernorm.weight").is_some());
    write_tensor_file(&path, &tensors, Default::default()).unwrap();
    let result = Dinov2::load(&path, &Dinov2Config::tiny(), Device::Cpu);
    expect_checkpoint_error(result, &path, &["layernorm.weight", "missing"]);
}

#[test]
fn a_wrong_shape_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("shape.safetensors");
    let mut tensors = read_tensor_file(&fixture("dinov2_tiny.safetensors"))
        .unwrap()
        .tensors;
    tensors.insert(
        "encoder.layer.1.mlp.fc1.weight".into(),
        Tensor::zeros([100, 32], (Kind::Float, Device::Cpu)),
    );
    write_tensor_file(&path, &tensors, Default::default()).unwrap();
    let result = Dinov2::load(&path, &Dinov2Config::tiny(), Device::Cpu);
    expect_checkpoint_error(
        result,
        &path,
        &["encoder.layer.1.mlp.fc1.weight", "[128, 32]", "[100, 32]"],
    );
}

#[test]
fn a_file_for_a_deeper_config_is_refused() {
    // A 3-block config against the 2-block file: the first missing block is named.
    let path = fixture("dinov2_tiny.safetensors");
    let config = Dinov2Config {
        num_hidden_layers: 3,
        ..Dinov2Config::tiny()
    };
    let result = Dinov2::load(&path, &config, Device::Cpu);
    expect_checkpoint_error(result, &path, &["encoder.layer.2."]);
    // And a 1-block config: the file's extra block is named.
    let config = Dinov2Config {
        num_hidden_layers: 1,
        ..Dinov2Config::tiny()
    };
    let result = Dinov2::load(&path, &config, Device::Cpu);
    expect_checkpoint_error(result, &path, &["encoder.layer.1.", "not a weight"]);
}

#[test]
fn an_input_not_a_multiple_of_14_says_what_to_do() {
    let model = dinov2("dinov2_tiny");
    let x = Tensor::zeros([1, 3, 42, 50], (Kind::Float, Device::Cpu));
    let err = model.forward(&x).unwrap_err();
    let text = err.to_string();
    println!("error: {text}");
    assert!(matches!(err, ModelError::Input(_)));
    for needle in [
        "42 x 50",
        "multiples of the patch size 14",
        "resize_to_patch_multiple",
        "42 x 56",
    ] {
        assert!(text.contains(needle), "{text:?} lacks {needle:?}");
    }
    let da = depth_anything("depth_anything_tiny");
    assert!(matches!(da.forward(&x), Err(ModelError::Input(_))));
    // The helper fixes it.
    let fixed = glass_model::dinov2::resize_to_patch_multiple(&x, 14);
    assert_eq!(fixed.size(), vec![1, 3, 42, 56]);
    assert!(model.forward(&fixed).is_ok());
}

fn parameter_count(vs: &tch::nn::VarStore) -> i64 {
    vs.variables().values().map(|t| t.numel() as i64).sum()
}

#[test]
fn small_presets_have_the_published_parameter_counts() {
    // Counts of transformers' `Dinov2Model` / `DepthAnythingForDepthEstimation` built from the
    // published configs (dinov2-small, Depth-Anything-V2-Small-hf: 22.1 M and 24.8 M).
    let d = Dinov2::new(&Dinov2Config::vit_small_14(), Device::Cpu).unwrap();
    assert_eq!(parameter_count(d.var_store()), 22_056_576);
    let a = DepthAnything::new(&DepthAnythingConfig::small(), Device::Cpu).unwrap();
    assert_eq!(parameter_count(a.var_store()), 24_785_089);
}

#[test]
fn the_glass_dino_branch_loads_hf_weights() {
    let mut config = glass_model::MatrConfig::preset("tiny-glass-dino").unwrap();
    config.model.glass.dino.backbone =
        Dinov2Config::from_hf_json(&fixture("dinov2_tiny_config.json")).unwrap();
    let mut model = glass_model::Matr::new(&config, Device::Cpu, 0).unwrap();
    let weights = fixture("dinov2_tiny.safetensors");
    model.load_dinov2(&weights).unwrap();
    let standalone =
        Dinov2::load(&weights, &config.model.glass.dino.backbone, Device::Cpu).unwrap();
    let ours = model.var_store().variables();
    let theirs = standalone.var_store().variables();
    let mut compared = 0;
    for (name, want) in &theirs {
        let got = &ours[&format!("dino.vit.{name}")];
        assert!(got.equal(want), "dino.vit.{name} differs from the file");
        compared += 1;
    }
    assert!(compared > 10);
    // A file of another model: the error names the file and a key.
    let other = fixture("depth_anything_tiny.safetensors");
    let err = model.load_dinov2(&other).unwrap_err().to_string();
    assert!(err.contains("depth_anything_tiny.safetensors"), "{err}");
    // A model without the branch refuses.
    let mut plain =
        glass_model::Matr::new(&glass_model::MatrConfig::tiny(), Device::Cpu, 0).unwrap();
    let err = plain.load_dinov2(&weights).unwrap_err().to_string();
    assert!(err.contains("no DINOv2 branch"), "{err}");
}
