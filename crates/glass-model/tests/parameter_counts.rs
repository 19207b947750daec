//! Parameter counts equal the public 2D3D-MATR code's, module by module.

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
