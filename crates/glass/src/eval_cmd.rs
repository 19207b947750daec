//! `glass eval`: the network and PnP-RANSAC on every pair of a prepared benchmark split, with
//! the paper's per-scene tables (PIR, IR, FMR, RR, RRE / RTE mean and median) as markdown, and
//! the same as JSON and CSV; optionally every pair's correspondences. Beside them, what the
//! identity pose would score on the same pairs: benchmarks whose fragments are in a nearby
//! camera's frame (7-Scenes, `glass synth`) start close to it, and a matcher has to beat it.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use glass_data::io::{write_atomic, write_png_rgb};
use glass_data::matr::{MatrBenchmark, MatrPair};
use glass_geometry::metrics::{EvaluationReport, FixedPoseBaseline, PairMetrics};
use glass_geometry::pnp::PnpRansacOptions;
use glass_geometry::Se3;
use glass_model::config::{GuidedMatchingConfig, MatchingConfig};
use glass_model::{checkpoint, Matr};
use indicatif::{ProgressBar, ProgressStyle};

use crate::pictures::truth_match_picture;
use crate::BadInput;
use glass_train::pipeline::{
    evaluate_sample, oracle_metrics, pnp_options, Registration, SampleEvaluation,
};
use glass_train::reliability::{read_calibration, Calibration, Outcome, ReliabilityTable, Signals};
use glass_train::sample::{build_sample, SampleOptions};

#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// A glass checkpoint (safetensors with its config, e.g. `glass train`'s last.safetensors).
    #[arg(long)]
    pub weights: PathBuf,
    /// A prepared benchmark (`glass prepare` output, or the 2D3D-MATR layout).
    #[arg(long)]
    pub data: PathBuf,
    /// The split to evaluate: a name (train, val, test), several joined by commas, or `all`
    /// (every split the benchmark has).
    #[arg(long, default_value = "test")]
    pub split: String,
    /// Write the report as JSON here (atomically).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write the per-scene table as CSV here (atomically).
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Write one CSV row per pair here (atomically): image, fragment, overlap, IR, matches,
    /// PnP inliers, registered, RMSE / RRE / RTE, and the estimated cloud-to-camera pose (12
    /// numbers: the 3x4 [R | t] row-major, metres): which pairs fail and by how much.
    #[arg(long)]
    pub pairs_csv: Option<PathBuf>,
    /// Write every pair's correspondences (u, v, x, y, z, score, inlier) as CSV into this folder,
    /// with a match picture per pair (lines green within 30 px of the true projection, red
    /// otherwise).
    #[arg(long)]
    pub dump_correspondences: Option<PathBuf>,
    /// Evaluate only the first N pairs of the split.
    #[arg(long)]
    pub max_pairs: Option<usize>,
    /// PnP-RANSAC as the paper calls OpenCV (4-point P3P samples, confidence 0.99) instead of
    /// our Lambda Twist RANSAC.
    #[arg(long)]
    pub opencv_pnp: bool,
    /// PnP-RANSAC reprojection threshold in pixels of the network image [default: 8, the
    /// paper's].
    #[arg(long, value_parser = crate::positive_px)]
    pub pnp_threshold_px: Option<f64>,
    /// Resample each query (a centred crop, or a border of its mean colour) so that its focal
    /// length at the network's size is F pixels: the lens the weights were trained with, for a
    /// camera with another field of view (the bundled models: 117 px, 585 px at 640 wide, at
    /// 128x96). The network learns its training camera's scale [default: the image as it is].
    #[arg(long, value_name = "F", value_parser = crate::positive_px)]
    pub lens_focal_px: Option<f64>,
    /// Seed of the RANSAC sampler and of the point subsampling.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Where the network runs: cpu, cuda or cuda:N.
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Intra-op CPU threads of libtorch.
    #[arg(long, default_value_t = 2)]
    pub threads: i32,
    /// Keep at least this many coarse patch pairs per image (`matching.coarse.num_correspondences`;
    /// default: the weights' config, 96 in 2D3D-MATR and 32 in the tiny presets). More pairs
    /// give PnP-RANSAC more correspondences.
    #[arg(long)]
    pub coarse_correspondences: Option<i64>,
    /// Pixel stride inside an image patch for fine matching (`model.patches.stride`; default: the
    /// weights' config, 2 in every preset). 1 offers every pixel of a patch as a match candidate
    /// (4x the candidates of 2); no weight depends on it.
    #[arg(long)]
    pub patch_stride: Option<i64>,
    /// Rounds of pose-guided re-matching after PnP-RANSAC (`matching.guided`: every point
    /// paired with its most similar pixel near its projection under the last pose, then
    /// PnP-RANSAC again); 0 turns it off [default: the weights' config].
    #[arg(long)]
    pub guided_rounds: Option<usize>,
    /// Window half-width of the guided re-matching, pixels of the network image, at least 1
    /// [default: the weights' config, else 4].
    #[arg(long)]
    pub guided_radius_px: Option<i64>,
    /// Keep guided pairs with rescaled cosine (1 + cos) / 2 above this, in [0, 1) [default: the
    /// weights' config, else 0.75].
    #[arg(long)]
    pub guided_score_threshold: Option<f64>,
    /// Also run the ground-truth pixel-point pairs through the same PnP-RANSAC and metrics
    /// (the ceiling of the pose stage on this data: tells a matching failure from a pose
    /// failure), printed beside the model's scores and in the JSON as `oracle`.
    #[arg(long)]
    pub oracle: bool,
    /// Registrations per pair: after the first, the cloud is moved into the camera frame of the
    /// last pose and matched again (the network matches best in a cloud frame turned like the
    /// camera's; a pass without a pose keeps the last one). PIR stays the first pass's
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=10))]
    pub passes: u64,
    /// Call a pair reliable when its success probability is at least P, for the reliability
    /// table (weights with a calibration only) [default: the calibration's threshold].
    #[arg(long, value_name = "P")]
    pub reliable_threshold: Option<f64>,
}

/// Bad input unless `p` is a probability.
pub fn check_probability(flag: &str, p: f64) -> Result<()> {
    if !(0.0..=1.0).contains(&p) {
        return Err(BadInput(format!("{flag} {p}: must be in [0, 1]")).into());
    }
    Ok(())
}

/// The evaluation of one split.
#[derive(Debug)]
pub struct Evaluation {
    pub report: EvaluationReport,
    pub pairs: Vec<PairMetrics>,
    /// Per pair, in the order of `pairs`: what it was and what the matcher gave PnP.
    pub pair_rows: Vec<PairRow>,
    /// The identity pose's scores on the same pairs.
    pub identity: FixedPoseBaseline,
    /// With `--oracle`: the ground-truth pixel-point pairs through the same PnP-RANSAC.
    pub oracle: Option<EvaluationReport>,
    pub seconds: f64,
    /// Mean seconds per pair in the network and in PnP-RANSAC.
    pub network_s: f64,
    pub pnp_s: f64,
    /// With a calibration: every pair's success probability, in the order of `pairs`.
    pub probabilities: Option<Vec<f64>>,
    /// With a calibration: predicted against observed success.
    pub reliability: Option<ReliabilityTable>,
}

/// One evaluated pair's inputs and matcher output, beside its [`PairMetrics`].
#[derive(Debug, Clone)]
pub struct PairRow {
    pub image_file: String,
    pub cloud_file: String,
    pub overlap: f64,
    /// Pixel-point matches the network gave PnP-RANSAC.
    pub correspondences: usize,
    /// PnP-RANSAC inliers (0 without a pose).
    pub pnp_inliers: usize,
    /// The estimated pose, when PnP-RANSAC found one.
    pub cloud_to_camera: Option<Se3>,
    /// What the registration says about itself (`None` without a pose).
    pub signals: Option<Signals>,
}

/// `--pairs-csv`: one row per pair; the error and pose columns are empty where no pose was
/// estimated. The pose is one column of 12 space-separated numbers, `[R | t]` row-major. The
/// registration's [`Signals`] follow (empty without a pose: what `glass calibrate` fits on),
/// then the success probability where the weights carry a calibration.
fn pairs_csv(eval: &Evaluation) -> String {
    let mut out = String::from(
        "scene,image_file,cloud_file,overlap,inlier_ratio,correspondences,pnp_inliers,\
         registered,rmse_m,rre_deg,rte_m,cloud_to_camera,",
    );
    out.push_str(SIGNAL_COLUMNS);
    out.push_str(",success_probability\n");
    for (i, (row, m)) in eval.pair_rows.iter().zip(&eval.pairs).enumerate() {
        let errors = m.registration.map_or(",,".to_string(), |r| {
            format!("{:.5},{:.4},{:.5}", r.rmse_m, r.rre_deg, r.rte_m)
        });
        let pose = row.cloud_to_camera.as_ref().map_or(String::new(), |t| {
            let m = t.matrix();
            (0..3)
                .flat_map(|i| (0..4).map(move |j| (i, j)))
                .map(|(i, j)| format!("{:.7}", m[(i, j)]))
                .collect::<Vec<_>>()
                .join(" ")
        });
        let probability = eval
            .probabilities
            .as_ref()
            .map_or(String::new(), |p| format!("{:.4}", p[i]));
        out.push_str(&format!(
            "{},{},{},{:.4},{:.5},{},{},{},{errors},{pose},{},{probability}\n",
            m.scene,
            row.image_file,
            row.cloud_file,
            row.overlap,
            m.inlier_ratio,
            row.correspondences,
            row.pnp_inliers,
            u8::from(m.registered()),
            signal_cells(row.signals.as_ref()),
        ));
    }
    out
}

/// The signal columns of `--pairs-csv`, in [`signal_cells`]' order (read back by
/// `glass calibrate`).
pub const SIGNAL_COLUMNS: &str = "signal_inliers,signal_inlier_ratio,signal_mean_inlier_score,\
     signal_rms_reprojection_px,signal_pose_spread_m,signal_inlier_pixel_spread,\
     signal_bootstrap_spread_m,signal_tight_inlier_ratio";

/// One pair's signal cells (empty without a pose), at full f64 precision so that a fit from
/// the CSV gives the probabilities eval computes.
fn signal_cells(signals: Option<&Signals>) -> String {
    signals.map_or(",,,,,,,".to_string(), |s| {
        format!(
            "{},{},{},{},{},{},{},{}",
            s.inliers,
            s.inlier_ratio,
            s.mean_inlier_score,
            s.rms_reprojection_px,
            s.pose_spread_m,
            s.inlier_pixel_spread,
            s.bootstrap_spread_m,
            s.tight_inlier_ratio
        )
    })
}

fn correspondences_csv(r: &Registration) -> String {
    let mask = r.pose.as_ref().ok().map(|p| &p.inlier_mask);
    let mut out = String::from("u,v,x_m,y_m,z_m,score,pnp_inlier\n");
    let c = &r.correspondences;
    for i in 0..c.pixels.len() {
        let inlier = mask.map_or(String::new(), |m| u8::from(m[i]).to_string());
        let [x, y, z] = c.points_m[i];
        out.push_str(&format!(
            "{},{},{x},{y},{z},{},{inlier}\n",
            c.pixels[i].u, c.pixels[i].v, c.scores[i]
        ));
    }
    out
}

/// The pairs of `split`: one split, several joined by commas (in that order), or `all` (train,
/// val and test, those the benchmark has).
fn read_splits(bench: &MatrBenchmark, split: &str) -> Result<Vec<MatrPair>> {
    let names: Vec<&str> = if split == "all" {
        ["train", "val", "test"]
            .into_iter()
            .filter(|s| bench.metadata_path(s).is_ok())
            .collect()
    } else {
        split.split(',').map(str::trim).collect()
    };
    let mut pairs = Vec::new();
    for name in names {
        pairs.extend(
            bench
                .read_split(name)
                .map_err(|e| BadInput(e.to_string()))?,
        );
    }
    Ok(pairs)
}

/// What [`evaluate`] does besides running the model.
#[derive(Debug, Clone, Copy)]
pub struct EvalOptions<'a> {
    /// A split, several joined by commas, or `all`.
    pub split: &'a str,
    /// At most this many pairs of it.
    pub max_pairs: Option<usize>,
    pub pnp: &'a PnpRansacOptions,
    /// Seed of the point subsampling.
    pub seed: u64,
    /// Write every pair's correspondences and match picture into this folder.
    pub dump: Option<&'a Path>,
    /// Also score the ground-truth pairs through the same PnP-RANSAC.
    pub oracle: bool,
    /// Bring each query to this focal length at the network's size, px (`SampleOptions`).
    pub lens_focal_px: Option<f64>,
    /// Registrations per pair, each after the first from the last pose (`register_again`).
    pub passes: usize,
    /// The weights' reliability calibration: each pair's success probability and the
    /// reliability table.
    pub calibration: Option<&'a Calibration>,
    /// Call a pair reliable at this probability [default: the calibration's threshold].
    pub reliable_threshold: Option<f64>,
}

/// Evaluates `model` on the split of `bench` that `o` names, with a progress bar.
pub fn evaluate(model: &Matr, bench: &MatrBenchmark, o: &EvalOptions<'_>) -> Result<Evaluation> {
    let EvalOptions {
        split,
        max_pairs,
        pnp,
        seed,
        dump,
        oracle,
        lens_focal_px,
        passes,
        calibration,
        reliable_threshold,
    } = *o;
    let start = Instant::now();
    let mut pairs = read_splits(bench, split)?;
    if let Some(n) = max_pairs {
        pairs.truncate(n);
    }
    if pairs.is_empty() {
        return Err(BadInput(format!(
            "split {split} of {} has no pairs",
            bench.root.display()
        ))
        .into());
    }
    let bar = ProgressBar::new(pairs.len() as u64).with_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} pairs, {per_sec}, eta {eta} {msg}")
            .expect("a valid template"),
    );
    let device = model.device();
    let options = SampleOptions {
        augment: false,
        lens_focal_px,
        ..SampleOptions::default()
    };
    let mut metrics = Vec::with_capacity(pairs.len());
    let mut pair_rows = Vec::with_capacity(pairs.len());
    let mut identity_errors = Vec::with_capacity(pairs.len());
    let mut oracle_pairs = Vec::new();
    let (mut network_s, mut pnp_s) = (0.0, 0.0);
    for (i, pair) in pairs.iter().enumerate() {
        let sample = build_sample(bench, pair, model.config(), &options, seed, device)?;
        let SampleEvaluation {
            registration,
            metrics: m,
            identity,
            ..
        } = evaluate_sample(model, &sample, &pair.scene_name, pnp, None, passes)?;
        let signals = Signals::of(&registration, &sample.intrinsics, pnp);
        pair_rows.push(PairRow {
            image_file: pair.image_file.clone(),
            cloud_file: pair.cloud_file.clone(),
            overlap: pair.overlap,
            correspondences: registration.correspondences.pixels.len(),
            pnp_inliers: registration.pose.as_ref().map_or(0, |p| p.inlier_count),
            cloud_to_camera: registration.pose.as_ref().ok().map(|p| p.cloud_to_camera),
            signals,
        });
        network_s += registration.network_s;
        pnp_s += registration.pnp_s;
        identity_errors.push(identity);
        if oracle {
            oracle_pairs.push(oracle_metrics(&sample, &pair.scene_name, pnp));
        }
        if let Some(dir) = dump {
            let name = format!("pair_{i:05}.csv");
            write_atomic(
                dir.join(name),
                correspondences_csv(&registration).as_bytes(),
            )?;
            let picture = truth_match_picture(
                &sample.image,
                &sample.intrinsics,
                &registration.correspondences,
                &sample.cloud,
                &sample.cloud_to_camera,
            );
            write_png_rgb(dir.join(format!("pair_{i:05}.png")), &picture)?;
        }
        bar.set_message(format!(
            "IR {:.1}% {}",
            100.0 * m.inlier_ratio,
            if m.registered() { "registered" } else { "" }
        ));
        bar.inc(1);
        metrics.push(m);
    }
    bar.finish_and_clear();
    let outcomes: Vec<Outcome> = pair_rows
        .iter()
        .zip(&metrics)
        .map(|(row, m)| Outcome {
            signals: row.signals,
            success: m.registered(),
        })
        .collect();
    let probabilities = calibration.map(|c| {
        outcomes
            .iter()
            .map(|o| c.probability(o.signals.as_ref()))
            .collect()
    });
    let reliability = calibration
        .map(|c| ReliabilityTable::of(c, &outcomes, reliable_threshold.unwrap_or(c.threshold)));
    Ok(Evaluation {
        probabilities,
        reliability,
        report: EvaluationReport::from_pairs(&metrics),
        oracle: oracle.then(|| EvaluationReport::from_pairs(&oracle_pairs)),
        identity: FixedPoseBaseline::of(&identity_errors).expect("at least one pair"),
        network_s: network_s / metrics.len() as f64,
        pnp_s: pnp_s / metrics.len() as f64,
        pairs: metrics,
        pair_rows,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// The report's JSON (`scenes`, `mean`) with the identity pose's scores as `identity_pose`.
fn report_json(eval: &Evaluation) -> String {
    let mut json =
        serde_json::to_value(&eval.report).expect("the report holds numbers and strings");
    json["identity_pose"] =
        serde_json::to_value(eval.identity).expect("the baseline holds numbers");
    if let Some(oracle) = &eval.oracle {
        json["oracle"] = serde_json::to_value(&oracle.mean).expect("the report holds numbers");
    }
    if let Some(table) = &eval.reliability {
        let mut t = serde_json::to_value(table).expect("the table holds numbers");
        t["precision"] = table.precision().into();
        t["recall"] = table.recall().into();
        t["failures_flagged"] = table.failures_flagged().into();
        json["reliability"] = t;
    }
    serde_json::to_string_pretty(&json).expect("a JSON value")
}

/// The weights' matching settings with the `--guided-*` flags applied, or `None` without them.
fn guided_override(
    mut matching: MatchingConfig,
    args: &EvalArgs,
) -> Result<Option<MatchingConfig>> {
    if args.guided_rounds.is_none()
        && args.guided_radius_px.is_none()
        && args.guided_score_threshold.is_none()
    {
        return Ok(None);
    }
    let base = matching.guided.clone().unwrap_or_default();
    let guided = GuidedMatchingConfig {
        rounds: args.guided_rounds.unwrap_or(base.rounds),
        radius_px: args.guided_radius_px.unwrap_or(base.radius_px),
        score_threshold: args.guided_score_threshold.unwrap_or(base.score_threshold),
    };
    if guided.rounds == 0 {
        matching.guided = None;
        return Ok(Some(matching));
    }
    guided.validate().map_err(|e| {
        BadInput(format!(
            "--guided-radius-px / --guided-score-threshold: {e}"
        ))
    })?;
    matching.guided = Some(guided);
    Ok(Some(matching))
}

pub fn run(args: &EvalArgs) -> Result<()> {
    tch::set_num_threads(args.threads.max(1));
    let device = crate::parse_device(&args.device)?;
    crate::require_file("--weights", &args.weights)?;
    let mut model = checkpoint::load(&args.weights, device).map_err(|e| BadInput(e.to_string()))?;
    if let Some(n) = args.coarse_correspondences {
        if n < 1 {
            return Err(BadInput(format!("--coarse-correspondences {n}: must be >= 1")).into());
        }
        let mut matching = model.config().matching.clone();
        matching.coarse.num_correspondences = n;
        model.set_matching(matching);
    }
    if let Some(stride) = args.patch_stride {
        let mut config = model.config().clone();
        config.model.patches.stride = stride;
        config
            .validate()
            .and_then(|()| model.set_patch_geometry(config.model.patches))
            .map_err(|e| BadInput(format!("--patch-stride {stride}: {e}")))?;
    }
    if let Some(matching) = guided_override(model.config().matching.clone(), args)? {
        model.set_matching(matching);
    }
    let bench = MatrBenchmark::open(&args.data).map_err(|e| BadInput(e.to_string()))?;
    if let Some(dir) = &args.dump_correspondences {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating --dump-correspondences {}", dir.display()))?;
    }
    let pnp = pnp_options(args.opencv_pnp, args.seed, args.pnp_threshold_px);
    let calibration = read_calibration(&args.weights).map_err(|e| BadInput(e.to_string()))?;
    if let Some(t) = args.reliable_threshold {
        if calibration.is_none() {
            return Err(BadInput(format!(
                "--reliable-threshold: {} carries no reliability calibration (glass calibrate \
                 writes one)",
                args.weights.display()
            ))
            .into());
        }
        check_probability("--reliable-threshold", t)?;
    }
    let eval = evaluate(
        &model,
        &bench,
        &EvalOptions {
            split: &args.split,
            max_pairs: args.max_pairs,
            pnp: &pnp,
            seed: args.seed,
            dump: args.dump_correspondences.as_deref(),
            oracle: args.oracle,
            lens_focal_px: args.lens_focal_px,
            passes: args.passes as usize,
            calibration: calibration.as_ref(),
            reliable_threshold: args.reliable_threshold,
        },
    )?;
    println!(
        "{} pairs of split {} ({}), weights {}, {:.1} s ({:.2} s network + {:.1} ms PnP per pair)",
        eval.pairs.len(),
        args.split,
        args.data.display(),
        args.weights.display(),
        eval.seconds,
        eval.network_s,
        eval.pnp_s * 1e3
    );
    println!("{}", eval.report.to_markdown());
    let id = &eval.identity;
    println!(
        "The identity pose (the cloud's frame taken as the camera's) on the same pairs: RR \
         {:.1} %, RRE median {:.1} deg, RTE median {:.3} m.",
        100.0 * id.registration_recall,
        id.rre_median_deg,
        id.rte_median_m
    );
    if let Some(oracle) = &eval.oracle {
        let m = &oracle.mean;
        let pct =
            |x: Option<f64>, unit: &str| x.map_or("-".to_string(), |v| format!("{v:.3}{unit}"));
        println!(
            "The oracle (the ground-truth pixel-point pairs through the same PnP-RANSAC) on the \
             same pairs: IR {:.1} %, FMR {:.1} %, RR {:.1} %, RRE median {}, RTE median {} (of \
             the registered pairs).",
            100.0 * m.inlier_ratio,
            100.0 * m.feature_matching_recall,
            100.0 * m.registration_recall,
            pct(m.rre_median_deg, " deg"),
            pct(m.rte_median_m, " m")
        );
    }
    match &eval.reliability {
        Some(table) => println!(
            "\nCalibration of the success probability (the weights' logistic fit) on these \
             pairs:\n{}",
            table.to_markdown()
        ),
        None => println!(
            "\nThese weights carry no reliability calibration: no success probability \
             (`glass calibrate` fits one from `--pairs-csv` files)."
        ),
    }
    if let Some(path) = &args.json {
        write_atomic(path, report_json(&eval).as_bytes())?;
    }
    if let Some(path) = &args.csv {
        write_atomic(path, eval.report.to_csv().as_bytes())?;
    }
    if let Some(path) = &args.pairs_csv {
        write_atomic(path, pairs_csv(&eval).as_bytes())?;
    }
    Ok(())
}
