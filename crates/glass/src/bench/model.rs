//! `glass bench model`: forward time of the network per stage (image backbone, point backbone,
//! transformer, image pyramid, matching) and of the whole forward, median of `--runs` after one
//! warm-up, with the peak resident memory of each measurement; and `register_total`, what
//! `glass register` takes end to end (the image and the cloud in, the pose out: the network input
//! with its graph pyramid, the forward, PnP-RANSAC; no anchor: the reference runs PnP offline).
//!
//! Input: a 480x640 grey/RGB image with a seeded random texture and a seeded synthetic room
//! corner (floor and two walls of 2.5 m, `--points` points, 25k by default: the density of a
//! 2.5 cm-voxelised fragment) with its graph pyramid (the config's neighbour limits, else
//! glass-geometry's `BENCH_NEIGHBOUR_LIMITS`). Weights are random (timing does not depend on
//! them), unless `--weights` names a checkpoint.
//!
//! Anchor: `scripts/anchors/pytorch_matr.py`, a plain-PyTorch transcription of the 2D3D-MATR
//! forward (the public code's modules and ops; its own package needs vision3d's CUDA extensions,
//! for data loading only), run in the same process layout with the same weights, inputs and
//! thread count, with the torch venv's Python. Its coarse and fine match checksums are compared
//! with ours (`matches_equal`). With `paper-7scenes` on 2 threads the times recorded for the
//! public code on this machine kind are added as `recorded_pytorch_ms`.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use glass_geometry::pyramid::{GraphPyramid, PyramidConfig, BENCH_NEIGHBOUR_LIMITS};
use glass_model::checkpoint::{torch_python, write_tensor_file};
use glass_model::config::AttentionBlock;
use glass_model::image_backbone::image_tensor;
use glass_model::model::{MatrInput, MatrMatches};
use glass_model::point_backbone::{coarse_node_normals, PointPyramid};
use glass_model::{checkpoint, Matr, MatrConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tch::{Device, Tensor};

use super::{median, Measurement, Reporter};
use crate::BadInput;

const SEED: u64 = 2026;

#[derive(Debug, Clone, clap::Args)]
pub struct ModelBenchArgs {
    /// A preset (paper-7scenes, paper-rgbdv2, tiny, <base>-glass, <base>-glass-dino,
    /// <base>-m1 .. m8) or a TOML config file. GLASS configs are timed beside their 2D3D-MATR
    /// baseline (the same config with GLASS's modules off) in the same run.
    #[arg(long, default_value = "paper-7scenes")]
    pub config: String,
    /// A glass checkpoint to time instead (its embedded config is used).
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// DINOv2 weights (a Hugging Face `Dinov2Model` safetensors file) for configs with the
    /// DINOv2 branch; without it the branch keeps random weights (timing does not depend on them).
    #[arg(long)]
    pub dinov2: Option<PathBuf>,
    /// Intra-op CPU threads of libtorch.
    #[arg(long, default_value_t = 2)]
    pub threads: i32,
    /// Timed repetitions per measurement (the median is reported).
    #[arg(long, default_value_t = 3)]
    pub runs: usize,
    /// Points of the synthetic fragment.
    #[arg(long, default_value_t = 25_000)]
    pub points: usize,
    /// Where the network runs: cpu, cuda or cuda:N (bad input when absent).
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Print one JSON object per measurement instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Skip the PyTorch anchor.
    #[arg(long)]
    pub no_anchor: bool,
    /// The Python with torch for the anchor (default: as `glass convert-checkpoint`).
    #[arg(long)]
    pub python: Option<PathBuf>,
}

/// The PyTorch anchor script.
pub const ANCHOR_SCRIPT: &str = include_str!("../../../../scripts/anchors/pytorch_matr.py");

/// Peak resident set size of this process in MB (`VmHWM`), if readable.
fn peak_rss_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// Resets `VmHWM` to the current RSS (Linux `clear_refs` 5); ignored where unsupported.
fn reset_peak_rss() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

/// A room corner: floor z = 0 and walls x = 0, y = 0, each 2.5 m wide (walls 2 m high), uniform.
fn room_corner(n: usize) -> Vec<[f32; 3]> {
    let mut rng = ChaCha8Rng::seed_from_u64(SEED);
    (0..n)
        .map(|i| {
            let (a, b) = (rng.random_range(0.0..2.5f32), rng.random_range(0.0..2.5f32));
            match i % 3 {
                0 => [a, b, 0.0],
                1 => [0.0, a, b * 0.8],
                _ => [a, 0.0, b * 0.8],
            }
        })
        .map(|[x, y, z]| [x - 1.25, y - 1.25, z + 2.0])
        .collect()
}

fn sync(device: Device) {
    if let Device::Cuda(i) = device {
        tch::Cuda::synchronize(i as i64);
    }
}

/// Median ms of `runs` calls after one warm-up, and the peak RSS (MB) over the timed calls.
fn measure<T>(runs: usize, device: Device, mut f: impl FnMut() -> T) -> (f64, Option<f64>) {
    drop(f());
    sync(device);
    reset_peak_rss();
    let mut times = Vec::with_capacity(runs.max(1));
    for _ in 0..runs.max(1) {
        let start = Instant::now();
        let out = f();
        sync(device);
        times.push(start.elapsed().as_secs_f64() * 1e3);
        drop(out);
    }
    (median(&mut times), peak_rss_mb())
}

/// The reference's forward on this machine kind, 2 threads (ms), and its peak memory (MB).
const RECORDED_PYTORCH_MS: [(&str, f64); 5] = [
    ("image_backbone", 5500.0),
    ("point_backbone", 1500.0),
    ("transformer", 110.0),
    ("matching", 80.0),
    ("forward_total", 10500.0),
];
const RECORDED_PYTORCH_PEAK_MB: f64 = 2300.0;

pub fn run(args: &ModelBenchArgs) -> Result<()> {
    tch::set_num_threads(args.threads.max(1));
    let device = crate::parse_device(&args.device)?;
    let mut model = match &args.weights {
        Some(path) => checkpoint::load(path, device).map_err(|e| BadInput(e.to_string()))?,
        None => {
            let config =
                MatrConfig::from_name_or_file(&args.config).map_err(|e| BadInput(e.to_string()))?;
            Matr::new(&config, device, SEED).map_err(|e| BadInput(e.to_string()))?
        }
    };
    if let Some(path) = &args.dinov2 {
        model
            .load_dinov2(path)
            .map_err(|e| BadInput(format!("--dinov2: {e}")))?;
    }
    let config = model.config().clone();
    let p = &config.model.patches;
    let (w, h) = (p.image_width as usize, p.image_height as usize);
    let mut rng = ChaCha8Rng::seed_from_u64(SEED);
    let rgb: Vec<u8> = (0..w * h * 3).map(|_| rng.random()).collect();
    let image = image_tensor(&rgb, w, h, config.model.image_backbone.input, device)?;
    let limits = match &config.model.point_backbone.neighbour_limits {
        Some(l) => [l[0], l[1], l[2], l[3]],
        None => BENCH_NEIGHBOUR_LIMITS,
    };
    let cloud = room_corner(args.points.max(16));
    let pyramid_config = PyramidConfig {
        neighbour_limits: limits.to_vec(),
        ..glass_train::pipeline::pyramid_config(&config_with_limits(&config, limits))?
    };
    let graph = GraphPyramid::build(&cloud, &pyramid_config)
        .context("building the bench fragment's graph pyramid")?;
    let glass = &config.model.glass;
    let has_glass = config.has_glass_modules();
    let base_pyramid = PointPyramid::from_graph(&graph, device)?;
    let stage_points: Vec<i64> = (0..4).map(|i| base_pyramid.len(i)).collect();
    let mut results: Vec<(&str, f64, Option<f64>)> = Vec::new();
    let pyramid = if glass.lge.enabled {
        let normals = coarse_node_normals(&graph, &glass.lge)?;
        let (ms, peak) = measure(args.runs, device, || {
            coarse_node_normals(&graph, &glass.lge)
        });
        results.push(("point_normals", ms, peak));
        PointPyramid::from_graph(&graph, device)?.with_coarse_normals(&normals)?
    } else {
        PointPyramid::from_graph(&graph, device)?
    };
    let input = MatrInput {
        image: image.shallow_clone(),
        pyramid,
    };
    // GLASS configs: the 2D3D-MATR baseline (the same config with GLASS's modules off) in the
    // same run, the two timed in alternation (baseline, GLASS, baseline, GLASS) so that a
    // drift of the machine's state does not land on one of them; per stage the median.
    let (stages, checksums, baseline) = if has_glass {
        let config = config.clone().without_glass_modules();
        let base_model = Matr::new(&config, device, SEED).map_err(|e| BadInput(e.to_string()))?;
        let base_input = MatrInput {
            image: image.shallow_clone(),
            pyramid: base_pyramid,
        };
        let mut ours = Vec::new();
        let mut theirs = Vec::new();
        let mut checksums = None;
        for _ in 0..ALTERNATIONS {
            theirs.push(time_stages(&base_model, &base_input, args.runs, device)?.0);
            let (stages, sums) = time_stages(&model, &input, args.runs, device)?;
            ours.push(stages);
            checksums = Some(sums);
        }
        let sums = checksums.expect("at least one alternation");
        (median_stages(ours), sums, Some(median_stages(theirs)))
    } else {
        let (stages, sums) = time_stages(&model, &input, args.runs, device)?;
        (stages, sums, None)
    };
    results.extend(stages);
    // End to end, as `glass register` runs: the image bytes and the cloud in, the pose out
    // (network input with the graph pyramid and normals, forward, PnP-RANSAC).
    let picture =
        image::RgbImage::from_raw(w as u32, h as u32, rgb.clone()).context("the bench image")?;
    let k = glass_train::pipeline::scale_intrinsics(
        &glass_geometry::Intrinsics::KINECT_V1,
        (640, 480),
        (w, h),
    )?;
    let pnp = glass_train::pipeline::pnp_options(false, SEED, None);
    let register_config = config_with_limits(&config, limits);
    let register_once = || -> Result<()> {
        let (_, input) =
            glass_train::pipeline::network_input(&picture, &cloud, &register_config, device)?;
        glass_train::pipeline::register(&model, &input, &k, &pnp)?;
        Ok(())
    };
    // A failure is reported, not timed.
    register_once().context("register_total")?;
    let (ms, peak) = measure(args.runs, device, register_once);
    results.push(("register_total", ms, peak));

    let anchor = if args.no_anchor || device != Device::Cpu {
        None
    } else if has_glass {
        eprintln!(
            "note: the PyTorch anchor transcribes 2D3D-MATR only; GLASS's stages are reported \
             beside the baseline instead"
        );
        None
    } else {
        let python = args.python.clone().unwrap_or_else(torch_python);
        let dir = tempfile::tempdir().context("temporary folder for the anchor inputs")?;
        write_anchor_inputs(dir.path(), &model, &input)?;
        let anchor_args = vec![
            dir.path().display().to_string(),
            "--runs".into(),
            args.runs.to_string(),
            "--threads".into(),
            args.threads.to_string(),
        ];
        match super::run_python_anchor(&python, ANCHOR_SCRIPT, &anchor_args) {
            Ok(v) => Some(v),
            Err(e) => {
                eprintln!("note: the PyTorch anchor did not run ({e:#}); reporting ours only");
                None
            }
        }
    };

    let mut reporter = Reporter::new(args.json);
    let recorded = args.config == "paper-7scenes"
        && args.weights.is_none()
        && args.threads == 2
        && device == Device::Cpu;
    for (name, ms, peak) in results {
        let mut m = Measurement::new(name, ms)
            .with_extra("threads", args.threads)
            .with_extra("device", format!("{device:?}"))
            .with_extra("points", stage_points[0]);
        if let Some(mb) = peak {
            m = m.with_extra("peak_rss_mb", (mb * 10.0).round() / 10.0);
        }
        if let Some(base) = &baseline {
            if let Some((_, base_ms, _)) = base.iter().find(|(n, _, _)| *n == name) {
                m = m
                    .with_anchor("matr_baseline", Some(*base_ms))
                    .with_extra("overhead_x", ((ms / base_ms) * 1000.0).round() / 1000.0);
            }
        }
        if name == "matching" || name == "forward_total" {
            // The same on every device within round-off: `scripts/device-check.sh` compares them.
            m = m
                .with_extra("coarse_matches", checksums.0)
                .with_extra("coarse_key_sum", checksums.1)
                .with_extra("fine_matches", checksums.2);
        }
        if let Some(a) = &anchor {
            m = m.with_anchor("pytorch", a[name].as_f64());
            if let Some(mb) = a[format!("{name}_peak_mb")].as_f64() {
                m = m.with_extra("anchor_peak_rss_mb", (mb * 10.0).round() / 10.0);
            }
            if name == "matching" || name == "forward_total" {
                let theirs = ["num_coarse", "coarse_key_sum", "num_fine", "fine_key_sum"]
                    .map(|k| a[k].as_i64());
                let ours = [checksums.0, checksums.1, checksums.2, checksums.3].map(Some);
                m = m.with_extra("matches_equal", theirs == ours);
            }
        }
        if recorded {
            if let Some((_, r)) = RECORDED_PYTORCH_MS.iter().find(|(n, _)| *n == name) {
                m = m.with_extra("recorded_pytorch_ms", *r);
            }
            if name == "forward_total" {
                m = m.with_extra("recorded_pytorch_peak_mb", RECORDED_PYTORCH_PEAK_MB);
            }
        }
        reporter.report(&m)?;
    }
    if !args.json {
        println!(
            "fragment: {} / {} / {} / {} points per stage, limits {:?}; {} runs, median",
            stage_points[0], stage_points[1], stage_points[2], stage_points[3], limits, args.runs
        );
    }
    Ok(())
}

/// `config` with `limits` as its neighbour limits (the bench's stand-in when it has none).
fn config_with_limits(config: &MatrConfig, limits: [usize; 4]) -> MatrConfig {
    let mut c = config.clone();
    c.model.point_backbone.neighbour_limits = Some(limits.to_vec());
    c
}

/// Stage times (name, median ms, peak RSS MB) of one model on one input, each stage fed the
/// previous stages' outputs computed once, and the match checksums.
type StageTimes = Vec<(&'static str, f64, Option<f64>)>;
fn time_stages(
    model: &Matr,
    input: &MatrInput,
    runs: usize,
    device: Device,
) -> Result<(StageTimes, (i64, i64, i64, i64))> {
    let mut results: StageTimes = Vec::new();
    let n0 = input.pyramid.len(0);
    tch::no_grad(|| -> Result<_> {
        // As inference runs them: the fine image features computed where matching reads them.
        let image_f = model.image_stage_with(&input.image, true)?;
        let (ms, peak) = measure(runs, device, || model.image_stage_with(&input.image, true));
        results.push(("image_backbone", ms, peak));
        let points_f = model.point_stage(&input.pyramid)?;
        let (ms, peak) = measure(runs, device, || model.point_stage(&input.pyramid));
        results.push(("point_backbone", ms, peak));
        let tokens = model.transformer_stage(&image_f, &points_f, &input.pyramid)?;
        let (ms, peak) = measure(runs, device, || {
            model.transformer_stage(&image_f, &points_f, &input.pyramid)
        });
        results.push(("transformer", ms, peak));
        let (ms, peak) = measure(runs, device, || model.pyramid_stage(&tokens));
        results.push(("pyramid", ms, peak));
        drop((image_f, points_f, tokens));
        let features = model.features_for_matching(input)?;
        let matches = model.matching_stage(&features, &input.pyramid, None)?;
        let (ms, peak) = measure(runs, device, || {
            model.matching_stage(&features, &input.pyramid, None)
        });
        results.push(("matching", ms, peak));
        drop(features);
        let (ms, peak) = measure(runs, device, || model.forward(input));
        results.push(("forward_total", ms, peak));
        Ok((results, match_checksums(&matches, n0)))
    })
}

/// Rounds of baseline / GLASS timing (see `run`).
const ALTERNATIONS: usize = 2;

/// Per stage, the median over rounds of the per-round medians (ms) and the largest peak RSS.
fn median_stages(rounds: Vec<StageTimes>) -> StageTimes {
    let Some(first) = rounds.first() else {
        return Vec::new();
    };
    first
        .iter()
        .map(|(name, _, _)| {
            let mut ms: Vec<f64> = rounds
                .iter()
                .filter_map(|r| r.iter().find(|(n, _, _)| n == name).map(|(_, t, _)| *t))
                .collect();
            let peak = rounds
                .iter()
                .filter_map(|r| {
                    r.iter()
                        .find(|(n, _, _)| n == name)
                        .and_then(|(_, _, p)| *p)
                })
                .reduce(f64::max);
            (*name, median(&mut ms), peak)
        })
        .collect()
}

/// `(coarse pairs, sum of img * 100000 + pcd, fine pairs, sum of pixel * N0 + point)`: the
/// checksums the anchor prints too.
fn match_checksums(m: &MatrMatches, n0: i64) -> (i64, i64, i64, i64) {
    let sum = |t: Tensor| t.sum(tch::Kind::Int64).int64_value(&[]);
    let coarse = &m.coarse.img_nodes * 100_000 + &m.coarse.pcd_nodes;
    let fine = &m.fine.img_pixels * n0 + &m.fine.pcd_points;
    (
        m.coarse.img_nodes.numel() as i64,
        sum(coarse),
        m.fine.len(),
        sum(fine),
    )
}

/// The anchor's inputs: its config numbers, our weights (the reference's names), the image and
/// the graph pyramid.
pub fn write_anchor_inputs(dir: &Path, model: &Matr, input: &MatrInput) -> Result<()> {
    let m = &model.config().model;
    let mt = &model.config().matching;
    let blocks: Vec<&str> = m
        .transformer
        .blocks
        .iter()
        .map(|b| match b {
            AttentionBlock::SelfAttention => "self",
            AttentionBlock::Cross => "cross",
        })
        .collect();
    let config = serde_json::json!({
        "image_backbone": {"in": m.image_backbone.input.channels(), "out": m.image_backbone.output_dim,
            "init": m.image_backbone.init_dim, "dilation": m.image_backbone.dilation},
        "point_backbone": {"in": m.point_backbone.input_dim, "out": m.point_backbone.output_dim,
            "init": m.point_backbone.init_dim, "kernel": m.point_backbone.kernel_size,
            "sigma": m.point_backbone.sigma_m(0)},
        "transformer": {"out": m.transformer.output_dim, "hidden": m.transformer.hidden_dim,
            "heads": m.transformer.num_heads, "blocks": blocks, "length": m.transformer.embedding_length},
        "patches": {"height": m.patches.image_height, "width": m.patches.image_width,
            "grid": [m.patches.coarse_height, m.patches.coarse_width], "levels": m.patches.num_levels,
            "stride": m.patches.stride, "points_in_patch": m.patches.pcd_num_points_in_patch,
            "min_node_size": m.patches.pcd_min_node_size},
        "matching": {"coarse_topk": mt.coarse.topk, "coarse_threshold": mt.coarse.distance_threshold,
            "coarse_num": mt.coarse.num_correspondences, "fine_topk": mt.fine.topk,
            "fine_threshold": mt.fine.score_threshold},
    });
    std::fs::write(dir.join("config.json"), config.to_string())?;
    let tensors: BTreeMap<String, Tensor> = model.var_store().variables().into_iter().collect();
    write_tensor_file(&dir.join("weights.safetensors"), &tensors, HashMap::new())?;
    let save = |t: &Tensor, name: String| -> Result<()> {
        t.to_device(Device::Cpu)
            .write_npy(dir.join(format!("{name}.npy")))
            .with_context(|| format!("writing the anchor input {name}"))
    };
    save(&input.image, "image".into())?;
    let p = &input.pyramid;
    for i in 0..4 {
        save(&p.points[i], format!("points_{i}"))?;
        save(&p.neighbours[i], format!("neighbors_{i}"))?;
    }
    for i in 0..3 {
        save(&p.subsampling[i], format!("subsampling_{i}"))?;
        save(&p.upsampling[i], format!("upsampling_{i}"))?;
    }
    Ok(())
}
