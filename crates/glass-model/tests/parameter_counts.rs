//! Parameter counts equal the public 2D3D-MATR code's, module by module; GLASS adds its modules
//! on top.

use glass_model::config::MatrConfig;
use glass_model::Matr;
use tch::Device;

#[test]
fn paper_7scenes_counts_equal_the_reference() {
    let model = Matr::new(&MatrConfig::paper_7scenes(), Device::Cpu, 0).unwrap();
    let counts = model.parameter_counts();
    let modules: Vec<(&str, i64)> = counts
        .modules
        .iter()
        .map(|(n, c)| (n.as_str(), *c))
        .collect();
    assert_eq!(
        modules,
        vec![
            ("img_backbone", 17_588_096),
            ("pcd_backbone", 6_076_160),
            ("transformer", 3_649_536),
            ("img_pyramid", 3_740_928),
        ]
    );
    assert_eq!(counts.total, 31_054_720);
    // Without the KPConv layers: the paper's 28.2 M.
    assert_eq!(counts.total_without_kpconv(), 28_134_144);
}

#[test]
fn rgbdv2_has_the_same_network() {
    let a = Matr::new(&MatrConfig::paper_rgbdv2(), Device::Cpu, 0).unwrap();
    assert_eq!(a.parameter_counts().total, 31_054_720);
}

#[test]
fn glass_adds_lge_and_gdc_to_the_core() {
    let core = Matr::new(&MatrConfig::paper_7scenes(), Device::Cpu, 0)
        .unwrap()
        .parameter_counts();
    let glass = Matr::new(
        &MatrConfig::preset("paper-7scenes-glass").unwrap(),
        Device::Cpu,
        0,
    )
    .unwrap()
    .parameter_counts();
    let module = |name: &str| {
        glass
            .modules
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, c)| *c)
            .unwrap()
    };
    // LGE: head 512 -> 128 -> 3 (66,051); image fusion 3 -> 64 -> 64, 576 -> 256 -> 512
    // (283,712); point fusion 3 -> 64 -> 64, 1088 -> 256 -> 1024 (546,368). GDC: LightGAT
    // 3 x (128 x 128 + 128) and gate 256 -> 128 per modality (164,864).
    assert_eq!(module("lge"), 66_051 + 283_712 + 546_368);
    assert_eq!(module("gdc"), 164_864);
    assert_eq!(glass.total, core.total + module("lge") + module("gdc"));
    assert_eq!(glass.kpconv, core.kpconv);
    eprintln!(
        "GLASS without DINOv2: {} ({} without KPConv); 2D3D-MATR {} ({})",
        glass.total,
        glass.total_without_kpconv(),
        core.total,
        core.total_without_kpconv()
    );
}

#[test]
fn the_dino_branch_adds_the_vit_and_its_projection() {
    // ViT-S/14 here (22,056,576 weights, as transformers counts it) to keep the test light;
    // `glass info --config paper-7scenes-glass-dino` prints the ViT-L/14 figure.
    let mut config = MatrConfig::preset("paper-7scenes-glass-dino").unwrap();
    config.model.glass.dino.backbone = glass_model::dinov2::Dinov2Config::vit_small_14();
    let counts = Matr::new(&config, Device::Cpu, 0)
        .unwrap()
        .parameter_counts();
    let dino = counts.modules.iter().find(|(n, _)| n == "dino").unwrap().1;
    assert_eq!(dino, 22_056_576 + 384 * 512 + 512);
}
