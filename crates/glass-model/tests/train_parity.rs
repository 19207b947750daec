//! Training parity with the public 2D3D-MATR code on `shared/data/reference/matr-small-train`
//! (see its README): from the matr-small weights, on the matr-small pair, with the reference's
//! sampled fine-loss rows,
//! - one forward + backward of glass's training step gives the reference's losses and every
//!   parameter's gradient (the tolerances of the fixture's README, measured there as fp32
//!   against fp64 of the same code);
//! - 20 steps of glass's Adam follow the reference's trajectory: the losses of every step and
//!   the weights after steps 1 and 20.
//!
//! Both run the code `glass train` runs: `glass_model::step::gradients` and
//! `glass_model::optim::Adam`.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Mutex;

use glass_model::checkpoint::read_tensor_file;
use glass_model::optim::Adam;
use glass_model::reference::{load_matr_small_model, read_npy, ReferencePair};
use glass_model::step::{gradients, trainable, Gradients};
use glass_model::Matr;
use tch::{Device, Kind, Tensor};

/// The two tests share the two cores: one at a time.
static SERIAL: Mutex<()> = Mutex::new(());

fn small_dir() -> PathBuf {
    glass_testkit::matr_small_dir()
}

fn train_dir() -> PathBuf {
    glass_testkit::matr_small_train_dir()
}

fn manifest() -> serde_json::Value {
    let path = train_dir().join("manifest.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

fn num(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

fn rel(ours: f64, reference: f64) -> f64 {
    (ours - reference).abs() / reference.abs()
}

/// The model, the pair and the trainable parameters, at the fixture's 2 threads.
fn setup() -> (Matr, ReferencePair, Vec<(String, Tensor)>) {
    tch::set_num_threads(2);
    let model = load_matr_small_model(&small_dir(), Device::Cpu).unwrap();
    let pair = ReferencePair::load(&small_dir(), Device::Cpu).unwrap();
    let params = trainable(&model);
    (model, pair, params)
}

/// One forward + backward with the fine-loss rows `rows`.
fn step_gradients(
    model: &Matr,
    params: &[(String, Tensor)],
    pair: &ReferencePair,
    rows: &Tensor,
) -> Gradients {
    let targets = pair.targets(rows).unwrap();
    gradients(model, params, &pair.input, &targets, 0.0).unwrap()
}

/// `||a - b||` and `||b||` in f64.
fn diff_and_norm(a: &Tensor, b: &Tensor) -> (f64, f64) {
    assert_eq!(a.size(), b.size());
    let a = a.to_kind(Kind::Double);
    let b = b.to_kind(Kind::Double);
    let d = (&a - &b).norm().double_value(&[]);
    (d, b.norm().double_value(&[]))
}

/// Module of a parameter for the report: its first two name components.
fn module_of(name: &str) -> String {
    name.split('.').take(2).collect::<Vec<_>>().join(".")
}

/// The key biases of attention: their true gradient is 0 (softmax ignores `q . b_k`).
fn is_key_bias(name: &str) -> bool {
    name.ends_with("k_token_layer.bias")
}

#[test]
fn step0_losses_and_every_gradient_match_the_reference() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (model, pair, params) = setup();
    let rows = read_npy(&small_dir(), "train_fine_sel_indices", Device::Cpu).unwrap();
    let g = step_gradients(&model, &params, &pair, &rows);

    // Losses: relative 1e-4.
    let step0 = &manifest()["step0"];
    for (what, ours, key) in [
        ("coarse", g.terms.coarse, "c_loss"),
        ("fine", g.terms.fine, "f_loss"),
        ("total", g.terms.total, "loss"),
        ("fine recall", g.fine_recall, "f_recall"),
    ] {
        let reference = num(&step0[key]);
        let e = rel(ours, reference);
        eprintln!("step-0 {what}: {ours:.9} vs {reference:.9} (rel {e:.2e})");
        assert!(e <= 1e-4, "step-0 {what} loss: rel {e:e} > 1e-4");
    }

    // The same parameters, every one with a gradient.
    let reference = read_tensor_file(&train_dir().join("grads_step0.safetensors"))
        .unwrap()
        .tensors;
    let ours: BTreeMap<&str, &Tensor> = params
        .iter()
        .zip(&g.grads)
        .map(|((n, _), g)| (n.as_str(), g))
        .collect();
    let names: Vec<&str> = ours.keys().copied().collect();
    let ref_names: Vec<&str> = reference.keys().map(String::as_str).collect();
    assert_eq!(
        names, ref_names,
        "trainable parameters differ from the reference's"
    );
    assert_eq!(names.len(), 378);

    let mut worst: BTreeMap<String, (f64, String)> = BTreeMap::new();
    let (mut sq_diff, mut sq_norm) = (0.0, 0.0);
    let (mut flips, mut values) = (0i64, 0i64);
    for (name, g_ref) in &reference {
        let g = ours[name.as_str()];
        assert!(g.defined(), "{name}: no gradient (the reference has one)");
        values += g.numel() as i64;
        // Where the reference is exactly 0 (a dead ReLU unit), ours is too; no tensor is all 0.
        let ref_zero = g_ref.eq(0.0);
        if !is_key_bias(name) {
            let ours_there = g.masked_select(&ref_zero).abs().sum(Kind::Double);
            assert_eq!(
                ours_there.double_value(&[]),
                0.0,
                "{name}: nonzero where the reference has exact zeros"
            );
        }
        assert!(
            g.abs().sum(Kind::Double).double_value(&[]) > 0.0,
            "{name}: all-zero gradient"
        );
        let (d, n) = diff_and_norm(g, g_ref);
        sq_diff += d * d;
        sq_norm += n * n;
        if is_key_bias(name) {
            let max = g.abs().max().double_value(&[]);
            eprintln!(
                "{name}: max |g| {max:.2e} (reference max {:.2e})",
                g_ref.abs().max().double_value(&[])
            );
            assert!(max <= 1e-7, "{name}: |g| {max:e} > 1e-7 (true gradient 0)");
            continue;
        }
        flips += g
            .sign()
            .ne_tensor(&g_ref.sign())
            .sum(Kind::Int64)
            .int64_value(&[]);
        let e = d / n;
        assert!(e <= 5e-3, "{name}: relative gradient error {e:e} > 5e-3");
        let entry = worst.entry(module_of(name)).or_insert((0.0, String::new()));
        if e >= entry.0 {
            *entry = (e, name.clone());
        }
    }
    eprintln!("worst relative gradient error per module (||g - g_ref|| / ||g_ref||):");
    for (module, (e, name)) in &worst {
        eprintln!("  {module:32} {e:.2e}  ({name})");
    }
    let global = (sq_diff / sq_norm).sqrt();
    let flip_fraction = flips as f64 / values as f64;
    eprintln!(
        "global relative L2 {global:.2e}, global gradient norm {:.6} (reference {:.6}), sign \
         disagreements {flips} of {values} ({:.4} %)",
        g.global_norm(),
        num(&step0["global_grad_l2"]),
        100.0 * flip_fraction
    );
    assert!(
        global <= 1e-3,
        "global relative gradient error {global:e} > 1e-3"
    );
    assert!(
        flip_fraction <= 5e-4,
        "sign disagreements {flip_fraction:e} > 0.05 %"
    );
    assert!(rel(g.global_norm(), num(&step0["global_grad_l2"])) <= 1e-3);
}

/// `(c_loss, f_loss)` of every row of `traj_losses.csv`.
fn trajectory_rows() -> Vec<(f64, f64)> {
    let path = train_dir().join("traj_losses.csv");
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (c, f) = (col("c_loss"), col("f_loss"));
    lines
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            (v[c].parse().unwrap(), v[f].parse().unwrap())
        })
        .collect()
}

/// Per-tensor statistics of `ours` against the reference state `reference` with the start
/// `theta0`: `(||ours - ref|| / ||ref - theta0||, max |ours - ref|, values beyond 1e-6, beyond
/// 1e-4)`.
struct StateComparison {
    overall: f64,
    worst_tensor: (f64, String),
    max_abs: f64,
    beyond_1e6: i64,
    beyond_1e4: i64,
    values: i64,
}

fn compare_state(
    params: &[(String, Tensor)],
    theta0: &BTreeMap<String, Tensor>,
    reference: &BTreeMap<String, Tensor>,
) -> StateComparison {
    let mut out = StateComparison {
        overall: 0.0,
        worst_tensor: (0.0, String::new()),
        max_abs: 0.0,
        beyond_1e6: 0,
        beyond_1e4: 0,
        values: 0,
    };
    let (mut sq_diff, mut sq_moved) = (0.0, 0.0);
    for (name, p) in params {
        let r = &reference[name];
        let (d, _) = diff_and_norm(p, r);
        let (moved, _) = diff_and_norm(r, &theta0[name]);
        sq_diff += d * d;
        sq_moved += moved * moved;
        let e = d / moved.max(1e-30);
        if e > out.worst_tensor.0 {
            out.worst_tensor = (e, name.clone());
        }
        let abs = (p - r).abs();
        out.max_abs = out.max_abs.max(abs.max().double_value(&[]));
        out.beyond_1e6 += abs.gt(1e-6).sum(Kind::Int64).int64_value(&[]);
        out.beyond_1e4 += abs.gt(1e-4).sum(Kind::Int64).int64_value(&[]);
        out.values += p.numel() as i64;
    }
    out.overall = (sq_diff / sq_moved).sqrt();
    out
}

#[test]
fn twenty_adam_steps_follow_the_reference_trajectory() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (model, pair, params) = setup();
    let m = manifest();
    let opt = &m["optimizer"];
    let mut adam = Adam::new(
        num(&opt["lr"]["trajectory"]),
        num(&opt["from_config"]["optimizer.weight_decay"]),
    );
    adam.beta1 = num(&opt["betas"][0]);
    adam.beta2 = num(&opt["betas"][1]);
    adam.eps = num(&opt["eps"]);
    let theta0: BTreeMap<String, Tensor> = params
        .iter()
        .map(|(n, t)| (n.clone(), t.detach().copy()))
        .collect();
    // Row t of the overfit draws is the fine-loss sample at the weights after t updates
    // (np.random.seed(t)); the trajectory's rows are its first 20.
    let draws = read_npy(&train_dir(), "overfit_fine_sel_indices", Device::Cpu).unwrap();
    let traj = read_npy(&train_dir(), "traj_fine_sel_indices", Device::Cpu).unwrap();
    assert!(draws.narrow(0, 0, 20).equal(&traj));
    let rows = trajectory_rows();
    assert_eq!(rows.len(), 21);

    let (mut worst_c, mut worst_f) = (0.0f64, 0.0f64);
    for (t, &(c_ref, f_ref)) in rows.iter().enumerate() {
        let sample = draws.get(t as i64);
        let g = if t < 20 {
            step_gradients(&model, &params, &pair, &sample)
        } else {
            tch::no_grad(|| step_gradients(&model, &params, &pair, &sample))
        };
        let (ec, ef) = (rel(g.terms.coarse, c_ref), rel(g.terms.fine, f_ref));
        eprintln!(
            "step {t:2}: coarse {:.6} (ref {c_ref:.6}, rel {ec:.1e}), fine {:.6} (ref {f_ref:.6}, rel {ef:.1e})",
            g.terms.coarse, g.terms.fine
        );
        worst_c = worst_c.max(ec);
        worst_f = worst_f.max(ef);
        if t < 20 {
            adam.step(&params, &g.grads).unwrap();
        }
        if t == 0 {
            let reference = read_tensor_file(&train_dir().join("state_after_1.safetensors"))
                .unwrap()
                .tensors;
            let s = compare_state(&params, &theta0, &reference);
            let within = 1.0 - s.beyond_1e6 as f64 / s.values as f64;
            eprintln!(
                "after 1 update: {:.4} % of values within 1e-6 ({} beyond), max |diff| {:.2e}",
                100.0 * within,
                s.beyond_1e6,
                s.max_abs
            );
            assert!(within >= 0.9995, "after 1 update only {within} within 1e-6");
            assert!(
                s.max_abs <= 2.1e-4,
                "after 1 update max |diff| {:e}",
                s.max_abs
            );
        }
    }
    eprintln!("trajectory: worst relative loss error coarse {worst_c:.2e}, fine {worst_f:.2e}");
    assert!(
        worst_c <= 2e-4,
        "coarse loss off the trajectory: rel {worst_c:e} > 2e-4"
    );
    assert!(
        worst_f <= 2e-3,
        "fine loss off the trajectory: rel {worst_f:e} > 2e-3"
    );

    let reference = read_tensor_file(&train_dir().join("state_after_20.safetensors"))
        .unwrap()
        .tensors;
    let s = compare_state(&params, &theta0, &reference);
    let beyond = s.beyond_1e4 as f64 / s.values as f64;
    eprintln!(
        "after 20 updates: ||theta - theta_ref|| / ||theta_ref - theta_0|| = {:.2} % overall, \
         worst tensor {:.2} % ({}), max |diff| {:.2e}, {:.4} % of values beyond 1e-4",
        100.0 * s.overall,
        100.0 * s.worst_tensor.0,
        s.worst_tensor.1,
        s.max_abs,
        100.0 * beyond
    );
    assert!(
        s.overall <= 0.03,
        "after 20 updates: overall {:e} > 3 %",
        s.overall
    );
    assert!(
        s.worst_tensor.0 <= 0.10,
        "after 20 updates: {} off by {:e} > 10 %",
        s.worst_tensor.1,
        s.worst_tensor.0
    );
    assert!(
        s.max_abs <= 1e-3,
        "after 20 updates: max |diff| {:e} > 1e-3",
        s.max_abs
    );
    assert!(
        beyond <= 1e-3,
        "after 20 updates: {beyond:e} of values beyond 1e-4"
    );
    // The kernel points are buffers: never trained.
    for (name, t) in model.var_store().variables() {
        if name.ends_with("kernel_points") {
            assert!(t.equal(&reference[&name]), "{name} changed");
        }
    }
}
