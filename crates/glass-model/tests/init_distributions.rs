//! `Matr::new` draws every tensor as the reference's PyTorch modules do by default:
//! - `nn.Conv2d`, `nn.Linear` and KPConv weights: `kaiming_uniform_(a = sqrt(5))` =
//!   U(-1/sqrt(fan_in), 1/sqrt(fan_in)), PyTorch's fan-in being `size(1) * prod(size(2..))`
//!   (for KPConv's `(K, C_in, C_out)` tensor: `C_in * C_out`); their biases U(+-1/sqrt(fan_in))
//!   with the weight's fan-in;
//! - GroupNorm and LayerNorm: weight 1, bias 0;
//! - KPConv kernel points: the reference's disposition, jittered by N(0, 0.01), turned about z,
//!   times the radius.
//!
//! The matr-small weights ARE the reference's initialisation (`create_model` after seed 0, see
//! the matr-small-train manifest's `checks.init_recipe`), so every rule is checked on them too:
//! the formula is the reference's, and ours follows it.

use std::collections::BTreeMap;

use glass_model::config::MatrConfig;
use glass_model::layers::kpconv::REFERENCE_DISPOSITION_15;
use glass_model::reference::{load_matr_small_model, matr_small_config};
use glass_model::Matr;
use tch::{Device, Kind, Tensor};

/// A tensor's values as f64.
fn values(t: &Tensor) -> Vec<f64> {
    Vec::try_from(t.to_kind(Kind::Double).reshape([-1])).unwrap()
}

fn named(model: &Matr) -> BTreeMap<String, Tensor> {
    model.var_store().variables().into_iter().collect()
}

/// Norm layers' parameters: the module holding them is a norm (`.norm.weight`,
/// `attn_norm.bias`, ...).
fn is_norm_param(name: &str) -> bool {
    let parts: Vec<&str> = name.split('.').collect();
    parts.len() >= 2 && parts[parts.len() - 2].contains("norm")
}

/// PyTorch's fan-in of a weight tensor: `size(1) * prod(size(2..))`.
fn fan_in(weight_shape: &[i64]) -> i64 {
    weight_shape[1..].iter().product()
}

/// The bound `1 / sqrt(fan_in)` of a weight or bias (a bias takes its sibling weight's fan-in).
fn uniform_bound(name: &str, tensors: &BTreeMap<String, Tensor>) -> f64 {
    let weight_shape = if name.ends_with(".bias") {
        let stem = name.strip_suffix("bias").unwrap();
        let sibling = [format!("{stem}weight"), format!("{stem}weights")]
            .into_iter()
            .find(|n| tensors.contains_key(n))
            .unwrap_or_else(|| panic!("{name}: no sibling weight"));
        tensors[&sibling].size()
    } else {
        tensors[name].size()
    };
    1.0 / (fan_in(&weight_shape) as f64).sqrt()
}

/// What the rules found over one model.
#[derive(Default)]
struct Checked {
    uniform_tensors: usize,
    /// `x / bound` of the tensors too small for their own spread check.
    pooled_small: Vec<f64>,
    norm_tensors: usize,
}

/// Below this many values a tensor's sample std is too noisy for a 5 % check of its own
/// (relative standard error of a uniform's sample std: 0.45 / sqrt(n)); those are pooled.
const OWN_SPREAD_MIN_VALUES: usize = 2000;

/// Checks every trainable tensor of `tensors` (kernel points excepted) against the rules;
/// `who` names the model in messages.
fn check_rules(who: &str, tensors: &BTreeMap<String, Tensor>) -> Checked {
    let mut out = Checked::default();
    for (name, t) in tensors {
        if name.ends_with("kernel_points") {
            continue;
        }
        let v = values(t);
        if is_norm_param(name) {
            let want = if name.ends_with("weight") { 1.0 } else { 0.0 };
            assert!(
                v.iter().all(|&x| x == want),
                "{who} {name}: a norm {} is not all {want}",
                if want == 1.0 { "weight" } else { "bias" }
            );
            out.norm_tensors += 1;
            continue;
        }
        let bound = uniform_bound(name, tensors);
        let max = v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        assert!(
            max <= bound * (1.0 + 1e-6),
            "{who} {name}: |x| {max} beyond the bound {bound}"
        );
        if v.len() >= OWN_SPREAD_MIN_VALUES {
            let mean = v.iter().sum::<f64>() / v.len() as f64;
            let std = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
            let want = bound / 3f64.sqrt();
            let e = std / want - 1.0;
            assert!(
                e.abs() <= 0.05,
                "{who} {name}: std {std:.5} vs U(+-{bound:.5})'s {want:.5} ({:+.1} %)",
                100.0 * e
            );
            assert!(
                mean.abs() <= 0.05 * want,
                "{who} {name}: mean {mean} is not ~0"
            );
        } else {
            out.pooled_small.extend(v.iter().map(|x| x / bound));
        }
        out.uniform_tensors += 1;
    }
    let n = out.pooled_small.len() as f64;
    let std = (out.pooled_small.iter().map(|x| x * x).sum::<f64>() / n).sqrt();
    let e = std * 3f64.sqrt() - 1.0;
    eprintln!(
        "{who}: {} uniform tensors, {} norm tensors; pooled small tensors ({} values): std / \
         (bound / sqrt 3) - 1 = {:+.2} %",
        out.uniform_tensors,
        out.norm_tensors,
        out.pooled_small.len(),
        100.0 * e
    );
    assert!(
        e.abs() <= 0.05,
        "{who}: pooled small tensors spread {:+.1} %",
        100.0 * e
    );
    out
}

#[test]
fn the_reference_init_and_ours_follow_pytorch_defaults() {
    let reference = load_matr_small_model(&glass_testkit::matr_small_dir(), Device::Cpu).unwrap();
    let reference = named(&reference);
    let ours = named(&Matr::new(&matr_small_config(), Device::Cpu, 7351).unwrap());
    let names = |m: &BTreeMap<String, Tensor>| m.keys().cloned().collect::<Vec<_>>();
    assert_eq!(names(&ours), names(&reference));
    let r = check_rules("reference", &reference);
    let o = check_rules("ours", &ours);
    assert_eq!(
        (r.uniform_tensors, r.norm_tensors),
        (o.uniform_tensors, o.norm_tensors)
    );
    assert!(r.norm_tensors > 100 && r.uniform_tensors > 200);
}

#[test]
fn glass_modules_follow_pytorch_defaults() {
    for preset in ["tiny-glass", "paper-7scenes-glass"] {
        let config = MatrConfig::preset(preset).unwrap();
        let tensors = named(&Matr::new(&config, Device::Cpu, 3).unwrap());
        let glass: BTreeMap<String, Tensor> = tensors
            .iter()
            .filter(|(n, _)| n.starts_with("lge.") || n.starts_with("gdc."))
            .map(|(n, t)| (n.clone(), t.shallow_clone()))
            .collect();
        assert!(glass.len() >= 10, "{preset}: {} GLASS tensors", glass.len());
        check_rules(preset, &glass);
    }
}

/// `p (15, 3)` in unit-ball coordinates turned about z onto `onto` (index correspondences):
/// the RMS distance left.
fn residual_after_z_rotation(p: &[[f64; 3]], onto: &[[f64; 3]]) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for (a, b) in p.iter().zip(onto) {
        num += a[0] * b[1] - a[1] * b[0];
        den += a[0] * b[0] + a[1] * b[1];
    }
    let (s, c) = num.atan2(den).sin_cos();
    let sq: f64 = p
        .iter()
        .zip(onto)
        .map(|(a, b)| {
            let r = [a[0] * c - a[1] * s, a[0] * s + a[1] * c, a[2]];
            (0..3).map(|d| (r[d] - b[d]).powi(2)).sum::<f64>()
        })
        .sum();
    (sq / p.len() as f64).sqrt()
}

/// Every layer's kernel points / radius, by layer name.
fn unit_kernels(
    tensors: &BTreeMap<String, Tensor>,
    config: &MatrConfig,
) -> Vec<(String, Vec<[f64; 3]>)> {
    tensors
        .iter()
        .filter(|(n, _)| n.ends_with("kernel_points"))
        .map(|(n, t)| {
            let block = n.split('.').nth(1).unwrap();
            // encoderS_B: radius r0 * 2^(S-1), except the first (strided) block of a stage,
            // which runs at the previous stage's radius.
            let stage: i32 = block[7..8].parse().unwrap();
            let first = block.ends_with("_1");
            let level = if first && stage > 1 {
                stage - 2
            } else {
                stage - 1
            };
            let radius = config.model.point_backbone.radius_m(level as usize);
            let v = values(t);
            (
                n.clone(),
                v.chunks_exact(3)
                    .map(|c| [c[0] / radius, c[1] / radius, c[2] / radius])
                    .collect(),
            )
        })
        .collect()
}

#[test]
fn kernel_points_are_the_reference_disposition_jittered_and_turned() {
    // Pure N(0, 0.01) jitter of 3-D points leaves an RMS of 0.01 * sqrt(3) = 0.017.
    let config = matr_small_config();
    let reference =
        named(&load_matr_small_model(&glass_testkit::matr_small_dir(), Device::Cpu).unwrap());
    let ours = named(&Matr::new(&config, Device::Cpu, 11).unwrap());
    for (who, tensors) in [("reference", &reference), ("ours", &ours)] {
        let layers = unit_kernels(tensors, &config);
        assert_eq!(layers.len(), 11);
        for (name, p) in layers {
            let e = residual_after_z_rotation(&p, &REFERENCE_DISPOSITION_15);
            eprintln!("{who} {name}: RMS {e:.4} from the disposition after the best z rotation");
            assert!(
                (0.008..0.03).contains(&e),
                "{who} {name}: RMS {e} from the reference disposition"
            );
        }
    }
    // A different placement (the same points in another order, or another disposition) is far.
    let mut shuffled = REFERENCE_DISPOSITION_15;
    shuffled.swap(1, 2);
    assert!(residual_after_z_rotation(&shuffled, &REFERENCE_DISPOSITION_15) > 0.1);
}
