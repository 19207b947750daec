//! `glass bench train`: one training step split into its parts (sample building, each stage of
//! the forward, the losses, backward, the optimiser), median of `--steps` steps after one
//! warm-up, on the real code path (`glass_model::step::gradients_timed`, `glass_model::optim`,
//! `glass_train::sample`).
//!
//! Lines:
//! - `train_step_demo` (the `--config`, by default the demo model `demo-tiny-glass`) on a pair
//!   of a synthetic room rendered and prepared as `glass demo` does; its parts as
//!   `train_step_demo/<part>`, `train_step_demo/sample` being the sample building (left out of
//!   the step: `glass train` builds samples on a worker thread);
//! - for a GLASS config, `train_step_demo_matr`: the same config with GLASS's modules off on the
//!   same sample, beside the PyTorch anchor;
//! - `train_step_matr_small`: the matr-small fixture's model and pair, beside the anchor.
//!
//! Anchor: `scripts/anchors/pytorch_matr.py --train`, the plain-PyTorch transcription of the
//! 2D3D-MATR forward with `loss.py`'s losses, backward and `torch.optim.Adam`, on the same
//! weights, input, ground truth and thread count. The reference builds its coarse ground truth
//! inside the forward (KeOps on a GPU); the anchor is given it, as our step is given its sample.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use glass_data::matr::MatrBenchmark;
use glass_model::checkpoint::torch_python;
use glass_model::model::{MatrInput, TrainingTargets};
use glass_model::optim::Adam;
use glass_model::reference::{load_matr_small_model, read_npy, ReferencePair};
use glass_model::step::{gradients_timed, trainable};
use glass_model::{Matr, MatrConfig};
use glass_train::sample::{build_sample, SampleOptions};
use tch::{Device, Tensor};

use super::{median, Measurement, Reporter};
use crate::BadInput;

/// The parts of a step, in order (the forward's stages, then the rest).
const PARTS: [&str; 7] = [
    "image_backbone",
    "point_backbone",
    "transformer",
    "pyramid",
    "loss",
    "backward",
    "optimizer",
];

/// The bench's room: one walk of 75 frames of a room of this seed.
const ROOM_SEED: u64 = 424_242;

#[derive(Debug, Clone, clap::Args)]
pub struct TrainBenchArgs {
    /// A preset or a TOML config with neighbour limits; the demo model by default.
    #[arg(long, default_value = "demo-tiny-glass")]
    pub config: String,
    /// Intra-op CPU threads of libtorch (for us and the anchor).
    #[arg(long, default_value_t = 1)]
    pub threads: i32,
    /// Timed steps per line (after one warm-up step); the median is reported.
    #[arg(long, default_value_t = 5)]
    pub steps: usize,
    /// Rounds of (anchor, ours) per line with an anchor, alternating, so that a slow phase of
    /// a shared machine falls on both sides: the medians are over all rounds, and each
    /// round's speedup is listed (`round_speedups`).
    #[arg(long, default_value_t = 1)]
    pub rounds: usize,
    /// Where the network runs: cpu, cuda or cuda:N.
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Print one JSON object per measurement instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Skip the PyTorch anchor.
    #[arg(long)]
    pub no_anchor: bool,
    /// Skip the matr-small line (it needs shared/data/reference/matr-small).
    #[arg(long)]
    pub no_fixture: bool,
    /// The matr-small fixture folder (default: shared/data/reference/matr-small beside the
    /// repository, or under $GLASS_SHARED_DIR).
    #[arg(long)]
    pub fixture: Option<PathBuf>,
    /// The Python with torch for the anchor (default: as `glass convert-checkpoint`).
    #[arg(long)]
    pub python: Option<PathBuf>,
}

/// Median ms of every part and of the whole step over timed steps.
#[derive(Debug, Default)]
struct StepTimes {
    parts: Vec<(&'static str, Vec<f64>)>,
    step: Vec<f64>,
    /// The losses of the first (warm-up) step, at the initial weights.
    first: glass_model::step::LossTerms,
}

impl StepTimes {
    /// Adds the timed steps of `other` (a later round); the first losses stay this one's.
    fn absorb(&mut self, other: StepTimes) {
        for (name, ms) in other.parts {
            for v in ms {
                self.push(name, v);
            }
        }
        self.step.extend(other.step);
    }

    fn push(&mut self, name: &'static str, ms: f64) {
        match self.parts.iter_mut().find(|(n, _)| *n == name) {
            Some((_, v)) => v.push(ms),
            None => self.parts.push((name, vec![ms])),
        }
    }

    fn medians(&mut self) -> (f64, Vec<(&'static str, f64)>) {
        let parts = self
            .parts
            .iter_mut()
            .map(|(n, v)| (*n, median(v)))
            .collect();
        (median(&mut self.step), parts)
    }
}

fn sync(device: Device) {
    if let Device::Cuda(i) = device {
        tch::Cuda::synchronize(i as i64);
    }
}

/// The sample of a timed step: built for it, or the same every step.
enum StepSample<'a> {
    Built(MatrInput, TrainingTargets),
    Fixed(&'a MatrInput, &'a TrainingTargets),
}

impl StepSample<'_> {
    fn parts(&self) -> (&MatrInput, &TrainingTargets) {
        match self {
            StepSample::Built(i, t) => (i, t),
            StepSample::Fixed(i, t) => (i, t),
        }
    }
}

/// Times `steps` training steps (after one warm-up) of `model` on the samples `sample(i)`.
fn time_steps<'a>(
    model: &Matr,
    steps: usize,
    mut sample: impl FnMut(usize) -> Result<StepSample<'a>>,
) -> Result<StepTimes> {
    let device = model.device();
    let params = trainable(model);
    let mut adam = Adam::new(1e-4, 1e-6);
    let mut times = StepTimes::default();
    for i in 0..=steps {
        let sample = sample(i)?;
        let (input, targets) = sample.parts();
        sync(device);
        let start = Instant::now();
        let mut last = start;
        let mut marks: Vec<(&'static str, f64)> = Vec::with_capacity(PARTS.len());
        let g = gradients_timed(model, &params, input, targets, 0.0, &mut |part| {
            sync(device);
            let now = Instant::now();
            marks.push((part, (now - last).as_secs_f64() * 1e3));
            last = now;
        })?;
        if !g.terms.is_finite() {
            anyhow::bail!("the bench step's loss is not finite: {:?}", g.terms);
        }
        adam.step(&params, &g.grads)?;
        sync(device);
        let end = Instant::now();
        marks.push(("optimizer", (end - last).as_secs_f64() * 1e3));
        if i == 0 {
            times.first = g.terms;
            continue; // warm-up
        }
        for (part, ms) in marks {
            times.push(part, ms);
        }
        times.step.push((end - start).as_secs_f64() * 1e3);
    }
    Ok(times)
}

/// `args.rounds` rounds of the anchor's steps and then ours on `model`, `input`, `targets`:
/// our step times of all rounds, the anchor's figures as medians over its rounds (`None` when
/// it did not run), and each round's speedup (the anchor's step over our median step).
fn alternate_rounds(
    args: &TrainBenchArgs,
    model: &Matr,
    input: &MatrInput,
    targets: &TrainingTargets,
) -> Result<(StepTimes, Option<serde_json::Value>, Vec<f64>)> {
    let mut all = StepTimes::default();
    let mut anchors = Vec::new();
    let mut speedups = Vec::new();
    for round in 0..args.rounds.max(1) {
        // The anchor first: our steps update the weights it starts from.
        let anchor = anchor_step(args, model, input, targets);
        let times = time_steps(model, args.steps, |_| Ok(StepSample::Fixed(input, targets)))?;
        let ours = median(&mut times.step.clone());
        if let Some(a) = anchor.as_ref().and_then(|a| a["train_step"].as_f64()) {
            speedups.push(a / ours);
        }
        anchors.extend(anchor);
        if round == 0 {
            all = times;
        } else {
            all.absorb(times);
        }
    }
    Ok((all, median_object(&anchors), speedups))
}

/// The key-wise median of the anchor's JSON objects (numbers; other values from the first).
fn median_object(objects: &[serde_json::Value]) -> Option<serde_json::Value> {
    let first = objects.first()?.as_object()?;
    let mut out = first.clone();
    for (key, value) in out.iter_mut() {
        let mut numbers: Vec<f64> = objects.iter().filter_map(|o| o[key].as_f64()).collect();
        if numbers.len() == objects.len() && value.is_number() {
            *value = median(&mut numbers).into();
        }
    }
    Some(serde_json::Value::Object(out))
}

/// The anchor's step on the same model, input and ground truth (`None` when it did not run).
fn anchor_step(
    args: &TrainBenchArgs,
    model: &Matr,
    input: &MatrInput,
    targets: &TrainingTargets,
) -> Option<serde_json::Value> {
    if args.no_anchor || model.device() != Device::Cpu {
        return None;
    }
    let run = || -> Result<serde_json::Value> {
        let dir = tempfile::tempdir().context("temporary folder for the anchor inputs")?;
        super::model::write_anchor_inputs(dir.path(), model, input)?;
        write_anchor_targets(dir.path(), model.config(), targets)?;
        let python = args.python.clone().unwrap_or_else(torch_python);
        let anchor_args = vec![
            dir.path().display().to_string(),
            "--runs".into(),
            args.steps.to_string(),
            "--threads".into(),
            args.threads.to_string(),
            "--train".into(),
        ];
        super::run_python_anchor(&python, super::model::ANCHOR_SCRIPT, &anchor_args)
    };
    match run() {
        Ok(v) => Some(v),
        Err(e) => {
            eprintln!("note: the PyTorch anchor did not run ({e:#}); reporting ours only");
            None
        }
    }
}

/// The ground truth of the anchor's losses, and the loss section of its config.json.
fn write_anchor_targets(dir: &Path, config: &MatrConfig, t: &TrainingTargets) -> Result<()> {
    let save = |x: &Tensor, name: &str| -> Result<()> {
        x.to_device(Device::Cpu)
            .write_npy(dir.join(format!("{name}.npy")))
            .with_context(|| format!("writing the anchor input {name}"))
    };
    save(&t.coarse.img_nodes, "gt_img_nodes")?;
    save(&t.coarse.pcd_nodes, "gt_pcd_nodes")?;
    save(&t.coarse.img_overlaps, "gt_img_overlaps")?;
    save(&t.coarse.pcd_overlaps, "gt_pcd_overlaps")?;
    save(&t.fine_pairs.pixels_hw, "fine_pixels_hw")?;
    save(&t.fine_pairs.pcd_indices, "fine_pcd_indices")?;
    save(&t.depth_mm, "depth_mm")?;
    save(&t.intrinsics, "intrinsics")?;
    save(&t.cloud_to_camera, "transform")?;
    let path = dir.join("config.json");
    let mut json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path)?)?;
    let (c, f) = (&config.loss.coarse, &config.loss.fine);
    let circle = |p: glass_model::config::CircleLossParams| {
        serde_json::json!({"pos_margin": p.positive_margin, "neg_margin": p.negative_margin,
            "pos_optimal": p.positive_optimal, "neg_optimal": p.negative_optimal,
            "log_scale": p.log_scale})
    };
    let mut coarse = circle(c.circle());
    coarse["pos_overlap"] = c.positive_overlap.into();
    coarse["neg_overlap"] = c.negative_overlap.into();
    let mut fine = circle(f.circle());
    fine["pos_radius_3d"] = f.positive_radius_3d.into();
    fine["pos_radius_2d"] = f.positive_radius_2d.into();
    fine["neg_radius_3d"] = f.negative_radius_3d.into();
    fine["neg_radius_2d"] = f.negative_radius_2d.into();
    json["loss"] = serde_json::json!({"coarse": coarse, "fine": fine});
    std::fs::write(&path, json.to_string())?;
    Ok(())
}

/// Reports a step line, its parts and the anchor's figures beside them.
fn report_step(
    reporter: &mut Reporter,
    name: &str,
    times: &mut StepTimes,
    anchor: Option<&serde_json::Value>,
    extra: &[(&str, serde_json::Value)],
) -> Result<()> {
    let (step_ms, parts) = times.medians();
    let mut m = Measurement::new(name, step_ms)
        .with_extra("c_loss", times.first.coarse)
        .with_extra("f_loss", times.first.fine);
    if let Some(a) = anchor {
        m = m.with_anchor("pytorch", a["train_step"].as_f64());
        for key in ["c_loss", "f_loss"] {
            if let Some(v) = a[key].as_f64() {
                m = m.with_extra(&format!("anchor_{key}"), v);
            }
        }
    }
    for (k, v) in extra {
        m = m.with_extra(k, v.clone());
    }
    reporter.report(&m)?;
    // The anchor's parts: its forward (the four stages together), loss, backward, optimiser.
    let anchor_part = |part: &str| -> Option<f64> {
        let key = match part {
            "loss" => "train_loss",
            "backward" => "train_backward",
            "optimizer" => "train_optimizer",
            _ => return None,
        };
        anchor.and_then(|a| a[key].as_f64())
    };
    let forward: f64 = parts
        .iter()
        .filter(|(p, _)| PARTS[..4].contains(p))
        .map(|(_, ms)| ms)
        .sum();
    let mut forward_line = Measurement::new(format!("{name}/forward"), forward);
    if let Some(a) = anchor {
        forward_line = forward_line.with_anchor("pytorch", a["train_forward"].as_f64());
    }
    for (part, ms) in &parts {
        let mut line = Measurement::new(format!("{name}/{part}"), *ms);
        if let Some(a) = anchor_part(part) {
            line = line.with_anchor("pytorch", Some(a));
        }
        reporter.report(&line)?;
        if *part == "pyramid" {
            reporter.report(&forward_line)?;
        }
    }
    Ok(())
}

/// The matr-small folder: --fixture or shared/ beside the repository.
fn fixture_dir(args: &TrainBenchArgs) -> PathBuf {
    if let Some(dir) = &args.fixture {
        return dir.clone();
    }
    let shared = std::env::var_os("GLASS_SHARED_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared"));
    shared.join("data/reference/matr-small")
}

pub fn run(args: &TrainBenchArgs) -> Result<()> {
    if args.threads < 1 || args.steps < 1 || args.rounds < 1 {
        return Err(BadInput("--threads, --steps and --rounds must be >= 1".into()).into());
    }
    tch::set_num_threads(args.threads);
    let device = crate::parse_device(&args.device)?;
    let config =
        MatrConfig::from_name_or_file(&args.config).map_err(|e| BadInput(e.to_string()))?;
    if config.model.point_backbone.neighbour_limits.is_none() {
        return Err(BadInput(format!(
            "--config {}: no model.point_backbone.neighbour_limits",
            args.config
        ))
        .into());
    }
    let mut reporter = Reporter::new(args.json);

    // The demo line: a pair of a synthetic room, a new sample (augmented) every step.
    let work = tempfile::tempdir().context("a temporary folder for the bench room")?;
    let (raw, prepared) = (work.path().join("raw"), work.path().join("prepared"));
    let synth = glass_data::synth::SynthConfig {
        scenes: 1,
        frames_per_scene: 75,
        sequences: 1,
        seed: ROOM_SEED,
        ..glass_data::synth::SynthConfig::default()
    };
    crate::demo_register::demo_room(&raw, &prepared, &config, &synth)?;
    let bench = MatrBenchmark::open(&prepared)?;
    let pairs = bench.read_split("train")?;
    let pair = pairs
        .iter()
        .max_by(|a, b| a.overlap.total_cmp(&b.overlap))
        .context("the bench room gave no image-cloud pair")?;
    let options = SampleOptions {
        augment: true,
        ..SampleOptions::default()
    };
    let model = Matr::new(&config, device, 7351)?;
    let mut sample_ms = Vec::new();
    let mut points = 0;
    let mut times = time_steps(&model, args.steps, |i| {
        let start = Instant::now();
        let s = build_sample(&bench, pair, &config, &options, i as u64, device)?;
        if i > 0 {
            sample_ms.push(start.elapsed().as_secs_f64() * 1e3);
        }
        points = s.input.pyramid.len(0);
        Ok(StepSample::Built(s.input, s.targets))
    })?;
    let has_glass = config.has_glass_modules();
    let extra = [
        ("threads", args.threads.into()),
        ("points", points.into()),
        ("config", args.config.clone().into()),
    ];
    report_step(&mut reporter, "train_step_demo", &mut times, None, &extra)?;
    reporter.report(
        &Measurement::new("train_step_demo/sample", median(&mut sample_ms))
            .with_extra("note", "built on a worker thread by glass train"),
    )?;
    if has_glass {
        let base_config = config.clone().without_glass_modules();
        let base = Matr::new(&base_config, device, 7351)?;
        let sample = build_sample(&bench, pair, &base_config, &options, 0, device)?;
        let (mut times, anchor, speedups) =
            alternate_rounds(args, &base, &sample.input, &sample.targets)?;
        let mut extra = extra.to_vec();
        extra.push(("round_speedups", speedups.into()));
        report_step(
            &mut reporter,
            "train_step_demo_matr",
            &mut times,
            anchor.as_ref(),
            &extra,
        )?;
    }

    if !args.no_fixture {
        let dir = fixture_dir(args);
        let model = load_matr_small_model(&dir, device)
            .map_err(|e| BadInput(format!("{e} (pass --fixture DIR or --no-fixture)")))?;
        let pair = ReferencePair::load(&dir, device)?;
        let rows = read_npy(&dir, "train_fine_sel_indices", device)?;
        let targets = pair.targets(&rows)?;
        let (mut times, anchor, speedups) = alternate_rounds(args, &model, &pair.input, &targets)?;
        let extra = [
            ("threads", args.threads.into()),
            ("points", pair.input.pyramid.len(0).into()),
            ("round_speedups", speedups.into()),
        ];
        report_step(
            &mut reporter,
            "train_step_matr_small",
            &mut times,
            anchor.as_ref(),
            &extra,
        )?;
    }
    if !args.json {
        println!(
            "{} timed steps after one warm-up, median, {} thread(s), {} round(s) of anchor and \
             ours alternating; sample building is not in the step",
            args.steps, args.threads, args.rounds
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Numbers become their median over the rounds; other values stay the first round's.
    #[test]
    fn median_object_takes_the_median_of_each_number() {
        let rounds = [
            serde_json::json!({"train_step": 30.0, "c_loss": 1.5, "device": "cpu"}),
            serde_json::json!({"train_step": 10.0, "c_loss": 1.5, "device": "other"}),
            serde_json::json!({"train_step": 20.0, "c_loss": 1.5, "device": "other"}),
        ];
        let m = median_object(&rounds).unwrap();
        assert_eq!(m["train_step"].as_f64(), Some(20.0));
        assert_eq!(m["c_loss"].as_f64(), Some(1.5));
        assert_eq!(m["device"], "cpu");
        assert!(median_object(&[]).is_none());
    }
}
