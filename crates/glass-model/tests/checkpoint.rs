//! Checkpoints: save / load round trip with the embedded config, clear errors for a checkpoint of
//! another config, and the .pth conversion of a nested 2D3D-MATR checkpoint.

use std::path::Path;

use glass_model::checkpoint::{self, convert_reference_checkpoint, torch_python};
use glass_model::config::MatrConfig;
use glass_model::Matr;
use tch::{Device, Tensor};

fn same_weights(a: &Matr, b: &Matr) -> bool {
    let vb = b.var_store().variables();
    a.var_store()
        .variables()
        .iter()
        .all(|(name, t)| vb.get(name).is_some_and(|u| t.equal(u)))
}

#[test]
fn save_and_load_round_trip_with_the_embedded_config() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("tiny.safetensors");
    let mut config = MatrConfig::tiny();
    config.model.point_backbone.neighbour_limits = Some(vec![12, 13, 14, 15]);
    let model = Matr::new(&config, Device::Cpu, 9).unwrap();
    checkpoint::save(&model, &path).unwrap();
    let loaded = checkpoint::load(&path, Device::Cpu).unwrap();
    assert_eq!(
        loaded.config(),
        &config,
        "the config (with its neighbour limits) travels along"
    );
    assert!(
        same_weights(&model, &loaded),
        "weights and kernel points are restored"
    );
}

#[test]
fn a_checkpoint_of_another_config_names_the_file_and_tensor() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("tiny.safetensors");
    checkpoint::save(
        &Matr::new(&MatrConfig::tiny(), Device::Cpu, 1).unwrap(),
        &path,
    )
    .unwrap();
    let mut other = MatrConfig::tiny();
    other.model.image_backbone.init_dim = 32;
    let err = checkpoint::load_reference_state_dict(&path, &other, Device::Cpu)
        .unwrap_err()
        .to_string();
    assert!(err.contains("tiny.safetensors"), "{err}");
    assert!(
        err.contains("img_backbone.") && err.contains("shape"),
        "{err}"
    );
    // A file that is no checkpoint at all.
    let junk = dir.path().join("junk.safetensors");
    std::fs::write(&junk, b"not a checkpoint").unwrap();
    let err = checkpoint::load(&junk, Device::Cpu)
        .unwrap_err()
        .to_string();
    assert!(err.contains("junk.safetensors"), "{err}");
    // A raw state dict without a config.
    let fixture = glass_testkit::matr_small_dir().join("model_state_dict.safetensors");
    let err = checkpoint::load(&fixture, Device::Cpu)
        .unwrap_err()
        .to_string();
    assert!(err.contains("no embedded config"), "{err}");
}

fn fixture_config() -> MatrConfig {
    let mut c = MatrConfig::paper_7scenes();
    c.model.image_backbone.init_dim = 16;
    c.model.image_backbone.output_dim = 16;
    c.model.point_backbone.init_dim = 32;
    c.model.point_backbone.output_dim = 16;
    c.model.transformer.hidden_dim = 32;
    c.model.transformer.output_dim = 32;
    c
}

/// A nested `{"model": state_dict, "epoch": ..}` .pth made with torch from the fixture's weights
/// converts back to the same weights.
#[test]
fn a_nested_pth_converts_to_the_same_weights() {
    let python = torch_python();
    let dir = tempfile::tempdir().unwrap();
    let fixture = glass_testkit::matr_small_dir().join("model_state_dict.safetensors");
    let pth = dir.path().join("2d3dmatr.pth");
    let make = format!(
        "import torch; from safetensors.torch import load_file; \
         torch.save({{'model': load_file(r'{}'), 'epoch': 20, 'iteration': 1}}, r'{}')",
        fixture.display(),
        pth.display()
    );
    let status = std::process::Command::new(&python)
        .args(["-c", &make])
        .status()
        .unwrap();
    assert!(
        status.success(),
        "{} could not write the test .pth",
        python.display()
    );
    let out = dir.path().join("converted.safetensors");
    let counts =
        convert_reference_checkpoint(&pth, &fixture_config(), &out, &python, false).unwrap();
    assert_eq!(counts.total, 1_934_304);
    let converted = checkpoint::load(&out, Device::Cpu).unwrap();
    let direct =
        checkpoint::load_reference_state_dict(&fixture, &fixture_config(), Device::Cpu).unwrap();
    assert!(same_weights(&converted, &direct));
    // A .pth for the wrong config fails with the user's file name.
    let err = convert_reference_checkpoint(&pth, &MatrConfig::tiny(), &out, &python, false)
        .unwrap_err()
        .to_string();
    assert!(err.contains("2d3dmatr.pth"), "{err}");
    let _ = Tensor::zeros([1], (tch::Kind::Float, Device::Cpu));
    assert!(Path::new(&out).exists());
}
