//! The learned `glass demo`: renders a walk the bundled weights never saw (the third walk of a
//! room of their training rooms, the 7-Scenes protocol: same scenes, other sequences), prepares
//! it into benchmark pairs as `glass prepare 7scenes` does, registers the pair with the most
//! overlap with the network and PnP-RANSAC, prints the errors against the ground truth and
//! writes the match and projection pictures.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use glass_data::io::write_png_rgb;
use glass_data::matr::MatrBenchmark;
use glass_data::prepare::overlap::OverlapParams;
use glass_data::prepare::{prepare, DatasetKind, PrepareConfig};
use glass_data::synth::{write_dataset, SensorOptions, SynthConfig, WalkPlan};
use glass_geometry::metrics::RegistrationErrors;
use glass_model::{checkpoint, MatrConfig};
use serde::Serialize;
use tch::Device;

use crate::pictures::{
    match_picture, projection_picture, true_match_mask, InlierSource, NetworkPixels, QueryView,
};
use crate::BadInput;
use glass_train::pipeline::{evaluate_sample, SampleEvaluation};
use glass_train::sample::{build_sample, Sample, SampleOptions};

/// The bundled synthetic model: demo-tiny-glass trained on walks 1-2 of the 4 shared-tour rooms
/// of [`held_out_walk`] (README, "Training on this machine"), looked up in the source tree the
/// binary was built from.
pub fn bundled_weights() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/demo-tiny-glass.safetensors")
}

/// The bundled Red Kitchen model: demo-tiny-glass trained on the real frames 0-599.
pub fn bundled_redkitchen_weights() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/redkitchen-tiny-glass.safetensors")
}

/// Which held-out data the learned demo registers.
#[derive(Debug, Clone)]
pub enum DemoScene {
    /// Walk 3 of room `room` of the synthetic rooms of `seed`.
    Synthetic { seed: u64, room: u32 },
    /// The real Red Kitchen frames 600-699 in `frames` (frame-000600.* .. frame-000699.*).
    RedKitchen { frames: PathBuf },
}

/// The Red Kitchen frames the demo registers: the validation part of the track.
const REDKITCHEN_FRAMES: std::ops::Range<u32> = 600..700;

/// Seed of the synthetic rooms of the bundled weights (`scripts/protocol-data.sh`: 4 rooms of
/// `glass synth --seed 1000 --frames 1500 --shared-tour`, walks 1-2 trained on, walk 3 held out).
pub const DEMO_ROOMS_SEED: u64 = 1000;
/// How many rooms those are.
pub const DEMO_ROOMS: u32 = 4;
/// The demo's room of them (0-based) and its held-out walk (0-based: walk 3).
pub const DEMO_ROOM: u32 = 0;
const HELD_OUT_WALK: u32 = 2;

/// What the learned demo measured.
#[derive(Debug, Serialize)]
pub struct RegisterDemoReport {
    pub weights: PathBuf,
    /// What was registered (the held-out data).
    pub scene: String,
    pub image: String,
    pub cloud: String,
    pub overlap: f64,
    pub correspondences: usize,
    pub inliers: usize,
    pub confidence: f64,
    pub rre_deg: f64,
    pub rte_m: f64,
    pub rmse_m: f64,
    pub registered: bool,
    /// The errors of the identity pose on the same pair (the fragment is in a nearby camera's
    /// frame): the bar a matcher has to clear.
    pub identity_rre_deg: f64,
    pub identity_rte_m: f64,
    pub identity_rmse_m: f64,
    /// Every pair of the held-out data through the same registration: how many there are,
    /// how many register (RMSE < 0.1 m), with the model and with the identity pose, and the
    /// model's median errors over them.
    pub held_out_pairs: usize,
    pub held_out_registered: usize,
    pub held_out_identity_registered: usize,
    pub held_out_median_rre_deg: f64,
    pub held_out_median_rte_m: f64,
    pub matches_png: PathBuf,
    pub projection_png: PathBuf,
    pub seconds: f64,
    pub network_s: f64,
}

/// What the model and the identity pose score on every held-out pair.
struct HeldOutSummary {
    registered: usize,
    identity_registered: usize,
    /// Over the pairs with a pose (NaN when none has one).
    median_rre_deg: f64,
    median_rte_m: f64,
}

/// Every held-out pair through the network and PnP-RANSAC once: the summary, and the sample
/// and evaluation of pair `shown` (the one the demo prints and draws).
fn evaluate_held_out(
    model: &glass_model::Matr,
    bench: &MatrBenchmark,
    pairs: &[glass_data::matr::MatrPair],
    shown: usize,
    pnp: &glass_geometry::pnp::PnpRansacOptions,
) -> Result<(HeldOutSummary, Sample, SampleEvaluation)> {
    let (mut registered, mut identity_registered) = (0, 0);
    let (mut rre, mut rte) = (Vec::new(), Vec::new());
    let mut kept = None;
    for (index, pair) in pairs.iter().enumerate() {
        let options = SampleOptions::default();
        let sample = build_sample(bench, pair, model.config(), &options, 0, Device::Cpu)?;
        let e = evaluate_sample(model, &sample, &pair.scene_name, pnp, None, 1)?;
        registered += usize::from(e.metrics.registered());
        identity_registered += usize::from(e.identity.is_registered());
        if let Some(r) = &e.metrics.registration {
            rre.push(r.rre_deg);
            rte.push(r.rte_m);
        }
        if index == shown {
            kept = Some((sample, e));
        }
    }
    let (sample, evaluation) =
        kept.ok_or_else(|| anyhow::anyhow!("pair {shown} is not among the held-out pairs"))?;
    let summary = HeldOutSummary {
        registered,
        identity_registered,
        median_rre_deg: crate::bench::median(&mut rre),
        median_rte_m: crate::bench::median(&mut rte),
    };
    Ok((summary, sample, evaluation))
}

/// Renders the walks `synth` asks for into `raw` and prepares them into `prepared` as `glass
/// prepare 7scenes` does, with fragments at `config`'s stage-0 voxel and pixels overlapping
/// points within the radius of its ground truth: the settings its training benchmark was
/// prepared with (scripts/protocol-data.sh).
pub fn demo_room(
    raw: &Path,
    prepared: &Path,
    config: &MatrConfig,
    synth: &SynthConfig,
) -> Result<()> {
    write_dataset(raw, synth, false, &|| {}).context("rendering the demo scene")?;
    prepare(
        DatasetKind::SevenScenes,
        raw,
        prepared,
        &prepare_config(config),
        &|_| {},
    )
    .context("preparing the demo scene")?;
    Ok(())
}

/// Fragments at `config`'s stage-0 voxel, pixels overlapping points within the radius of its
/// ground truth (the settings of its training data), every 2nd pixel fused (faster).
fn prepare_config(config: &MatrConfig) -> PrepareConfig {
    PrepareConfig {
        pixel_stride: 2,
        voxel_m: config.model.point_backbone.base_voxel_size as f32,
        overlap: OverlapParams {
            tolerance_m: config.loss.fine.positive_radius_3d,
            ..OverlapParams::default()
        },
        ..PrepareConfig::default()
    }
}

/// A 7-Scenes raw tree of the Red Kitchen frames 600-699 of `frames` (links) in `raw`, prepared
/// into `prepared` at the model's voxel (one query image per fragment, the paper's).
fn redkitchen_pairs(frames: &Path, raw: &Path, prepared: &Path, config: &MatrConfig) -> Result<()> {
    let seq = raw.join("redkitchen").join("seq-01");
    std::fs::create_dir_all(&seq).with_context(|| format!("creating {}", seq.display()))?;
    for f in REDKITCHEN_FRAMES {
        for suffix in ["color.jpg", "depth.png", "pose.txt"] {
            let name = format!("frame-{f:06}.{suffix}");
            let source = frames.join(&name);
            if !source.is_file() {
                return Err(BadInput(format!(
                    "{}: missing {name} (the Red Kitchen frames 600-699 of \
                     shared/data/real/7scenes-redkitchen-100-699)",
                    frames.display()
                ))
                .into());
            }
            std::os::unix::fs::symlink(&source, seq.join(&name))
                .with_context(|| format!("linking {}", source.display()))?;
        }
    }
    std::fs::copy(
        frames.join("camera-intrinsics.txt"),
        raw.join("redkitchen/camera-intrinsics.txt"),
    )
    .with_context(|| format!("{}: camera-intrinsics.txt", frames.display()))?;
    std::fs::write(raw.join("redkitchen/TrainSplit.txt"), "sequence1\n")?;
    std::fs::write(raw.join("redkitchen/TestSplit.txt"), "")?;
    prepare(
        DatasetKind::SevenScenes,
        raw,
        prepared,
        &prepare_config(config),
        &|_| {},
    )
    .context("preparing the Red Kitchen frames")?;
    Ok(())
}

/// The held-out walk (walk 3) of room `room` of the rooms of `seed` (`glass synth --seed SEED
/// --scenes 4 --frames 1500 --shared-tour`: 3 walks of 500 frames that tour the same stations
/// of their room), alone: the same frames as in the whole dataset.
pub fn held_out_walk(seed: u64, room: u32) -> SynthConfig {
    SynthConfig {
        scenes: DEMO_ROOMS,
        frames_per_scene: 1500,
        sequences: 3,
        seed,
        sensor: SensorOptions::default(),
        only_walk: Some((room, HELD_OUT_WALK)),
        walks: WalkPlan::SharedTour,
        ..SynthConfig::default()
    }
}

/// Runs the learned demo into `out` with `weights`.
pub fn run(
    weights: &Path,
    out: &Path,
    scene: &DemoScene,
    quiet: bool,
) -> Result<RegisterDemoReport> {
    let start = Instant::now();
    crate::require_file("--weights", weights)?;
    tch::set_num_threads(1);
    let model = checkpoint::load(weights, Device::Cpu).map_err(|e| BadInput(e.to_string()))?;
    let work = tempfile::tempdir().context("a temporary folder for the demo scene")?;
    let raw = work.path().join("raw");
    let prepared = work.path().join("prepared");
    let say = |m: &str| {
        if !quiet {
            eprintln!("{m}");
        }
    };
    let model_config = model.config();
    let (split, scene_name) = match scene {
        DemoScene::Synthetic { seed, room } => {
            say(&format!(
                "rendering walk 3 of room {room} of the synthetic rooms of seed {seed} (a walk \
                 the bundled synthetic model was not trained on)"
            ));
            let synth = held_out_walk(*seed, *room);
            synth
                .validate()
                .map_err(|e| BadInput(format!("--room {room}: {e}")))?;
            say("fusing fragments and pairing them with images (glass prepare 7scenes)");
            demo_room(&raw, &prepared, model_config, &synth)?;
            (
                "test",
                format!("synthetic room {room} of seed {seed}, walk 3"),
            )
        }
        DemoScene::RedKitchen { frames } => {
            say(&format!(
                "fusing fragments of the real Red Kitchen frames {}-{} of {} (frames the bundled \
                 Red Kitchen model was not trained on) and pairing them with images",
                REDKITCHEN_FRAMES.start,
                REDKITCHEN_FRAMES.end - 1,
                frames.display()
            ));
            redkitchen_pairs(frames, &raw, &prepared, model_config)?;
            (
                "train",
                format!(
                    "real Red Kitchen frames {}-{}",
                    REDKITCHEN_FRAMES.start,
                    REDKITCHEN_FRAMES.end - 1
                ),
            )
        }
    };
    let bench = MatrBenchmark::open(&prepared)?;
    let pairs = bench.read_split(split)?;
    let shown = (0..pairs.len())
        .max_by(|&a, &b| pairs[a].overlap.total_cmp(&pairs[b].overlap))
        .ok_or_else(|| anyhow::anyhow!("the demo scene ({scene_name}) gave no image-cloud pair"))?;
    let pair = &pairs[shown];
    say(&format!(
        "registering all {} held-out pairs; shown: {} to {} (overlap {:.2})",
        pairs.len(),
        pair.image_file,
        pair.cloud_file,
        pair.overlap
    ));
    let pnp = glass_train::pipeline::pnp_options(false, 0, None);
    let (held_out, sample, evaluation) = evaluate_held_out(&model, &bench, &pairs, shown, &pnp)?;
    let k = sample.intrinsics;
    let registration = &evaluation.registration;
    let identity = &evaluation.identity;
    let pose = registration.pose.as_ref().map_err(|reason| {
        anyhow::anyhow!(
            "no pose: {reason} ({} correspondences)",
            registration.correspondences.pixels.len()
        )
    })?;
    let errors = RegistrationErrors::compute(
        &sample.cloud,
        &sample.cloud_to_camera,
        &pose.cloud_to_camera,
    );
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let c = &registration.correspondences;
    // The pictures at the query's own resolution: the network image is the whole query
    // resized (the demo's samples have no lens window).
    let query = bench.load(pair)?;
    let patches = &model_config.model.patches;
    let view = QueryView {
        network: NetworkPixels::whole_image(
            query.image.width(),
            query.image.height(),
            patches.image_width as u32,
            patches.image_height as u32,
        ),
        image: query.image,
        intrinsics: query.intrinsics,
    };
    let point_m = model_config.model.point_backbone.base_voxel_size;
    let matches_png = out.join("matches.png");
    let picture = match_picture(
        &view,
        &query.cloud,
        &sample.cloud_to_camera,
        point_m,
        c,
        &true_match_mask(c, &sample.cloud_to_camera, &k),
        InlierSource::Truth,
        0,
    );
    write_png_rgb(&matches_png, &picture)?;
    let projection_png = out.join("projection.png");
    let estimate = format!(
        "estimated pose: {:.1} deg, {:.1} cm off",
        errors.rre_deg,
        errors.rte_m * 100.0
    );
    let overlay = projection_picture(
        &view,
        &query.cloud,
        &[
            (estimate.as_str(), pose.cloud_to_camera),
            ("true pose", sample.cloud_to_camera),
        ],
        point_m,
    );
    write_png_rgb(&projection_png, &overlay)?;
    Ok(RegisterDemoReport {
        weights: weights.to_path_buf(),
        scene: scene_name,
        image: pair.image_file.clone(),
        cloud: pair.cloud_file.clone(),
        overlap: pair.overlap,
        correspondences: c.pixels.len(),
        inliers: pose.inlier_count,
        confidence: pose.confidence,
        rre_deg: errors.rre_deg,
        rte_m: errors.rte_m,
        rmse_m: errors.rmse_m,
        registered: errors.is_registered(),
        identity_rre_deg: identity.rre_deg,
        identity_rte_m: identity.rte_m,
        identity_rmse_m: identity.rmse_m,
        held_out_pairs: pairs.len(),
        held_out_registered: held_out.registered,
        held_out_identity_registered: held_out.identity_registered,
        held_out_median_rre_deg: held_out.median_rre_deg,
        held_out_median_rte_m: held_out.median_rte_m,
        matches_png,
        projection_png,
        seconds: start.elapsed().as_secs_f64(),
        network_s: registration.network_s,
    })
}
