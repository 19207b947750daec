//! `glass bench synth`: the synthetic-data renderer at 640x480 (no anchor).
//!
//! Measurements (median over `--runs` frames at different poses along a trajectory of scene 0
//! of the bench seed, full detail):
//! - `synth_frame_640x480`: ray casting + colour and depth sensor effects, in memory (the
//!   figure the 50 ms target is about);
//! - `synth_render_640x480`: ray casting and shading only;
//! - `synth_frame_640x480_png`: the frame plus its colour and 16-bit depth PNG encoding;
//! - `synth_sensor_rgb_640x480`, `synth_sensor_depth_640x480`: the colour and depth sensor
//!   models alone, on one rendered frame;
//! - `synth_scene_build`: generating a room (layout, textures, BVH, shadow maps);
//! - `synth_frame_640x480_wide`, `synth_scene_build_wide`: the same for room 0 of the bench
//!   seed with the wide variety (its own intrinsics and walk sensor).
//!
//! Each also reports `cpu_ms`, the process CPU time per call (user + system, Linux): on a
//! machine that other work loads, wall time overstates the cost and `cpu_ms / threads` is
//! what an idle machine would take.

use anyhow::Result;
use glass_data::synth::writer::{encode_depth_png, sensor_frame};
use glass_data::synth::{
    hand_held, random_scene, random_scene_wide, render, RenderCamera, SceneDetail, SensorModel,
    SensorOptions, SensorVariety, SynthConfig, Variety,
};

use super::{time_median, BenchOptions, Measurement, Reporter};

/// Seed of the bench scene.
const SEED: u64 = 20_260;
/// Poses along the bench trajectory; runs cycle through them.
const POSES: usize = 120;

pub fn run(opts: &BenchOptions) -> Result<()> {
    let mut reporter = Reporter::new(opts.json);
    let runs = if opts.quick {
        opts.runs.min(5)
    } else {
        opts.runs.max(9)
    };
    let threads = rayon::current_num_threads();
    // One untimed build and one timed: a room takes a good fraction of a second.
    let (scene_ms, scene_cpu_ms, scene) = timed(1, || random_scene(SEED, 0));
    let config = SynthConfig::default();
    let trajectory = hand_held(&scene, config.camera(), POSES, SEED, 0, 0);
    let sensor = SensorModel::new(SensorOptions::default(), SEED, 0, 0);
    let camera = |i: usize| RenderCamera {
        intrinsics: config.intrinsics,
        width: config.width,
        height: config.height,
        camera_to_world: trajectory.camera_to_world[i % POSES],
    };
    let mut next = 0usize;
    let mut pose = || {
        next = (next + 37) % POSES;
        next
    };
    let render_only = timed(runs, || render(&scene, &camera(pose())));
    let frame = timed(runs, || {
        let i = pose();
        sensor_frame(&scene, &camera(i), &sensor, i)
    });
    let with_png = timed(runs, || {
        let i = pose();
        let (rgb, depth_mm) = sensor_frame(&scene, &camera(i), &sensor, i);
        let mut colour = Vec::new();
        let encoded = rgb.write_to(
            &mut std::io::Cursor::new(&mut colour),
            image::ImageFormat::Png,
        );
        let path = std::path::Path::new("bench.depth.png");
        let depth = encode_depth_png(path, &depth_mm, config.width, config.height);
        (
            encoded.is_ok(),
            depth.map(|d| d.len()).unwrap_or(0) + colour.len(),
        )
    });
    let rendered = render(&scene, &camera(0));
    let rgb = timed(runs, || sensor.image(&rendered, 0));
    let depth = timed(runs, || sensor.depth_mm(&rendered, &config.intrinsics, 0));
    let (wide_scene_ms, wide_scene_cpu_ms, wide_scene) =
        timed(1, || random_scene_wide(SEED, 0, SceneDetail::FULL));
    let wide_config = SynthConfig {
        variety: Variety::Wide,
        seed: SEED,
        ..SynthConfig::default()
    };
    let wide_camera = wide_config.room_camera(0);
    let wide_trajectory = hand_held(&wide_scene, wide_camera, POSES, SEED, 0, 0);
    let wide_sensor = SensorModel::with_variety(
        SensorOptions::default(),
        SEED,
        0,
        0,
        SensorVariety::draw(Variety::Wide, SEED, 0, 0),
    );
    let wide_frame = timed(runs, || {
        let i = pose();
        let camera = RenderCamera {
            intrinsics: wide_camera.intrinsics,
            width: config.width,
            height: config.height,
            camera_to_world: wide_trajectory.camera_to_world[i % POSES],
        };
        sensor_frame(&wide_scene, &camera, &wide_sensor, i)
    });
    let size = format!("{}x{}", config.width, config.height);
    for (name, (ms, cpu_ms, _)) in [
        ("synth_frame_640x480", (frame.0, frame.1, ())),
        ("synth_render_640x480", (render_only.0, render_only.1, ())),
        ("synth_frame_640x480_png", (with_png.0, with_png.1, ())),
        ("synth_sensor_rgb_640x480", (rgb.0, rgb.1, ())),
        ("synth_sensor_depth_640x480", (depth.0, depth.1, ())),
        ("synth_scene_build", (scene_ms, scene_cpu_ms, ())),
        ("synth_frame_640x480_wide", (wide_frame.0, wide_frame.1, ())),
        (
            "synth_scene_build_wide",
            (wide_scene_ms, wide_scene_cpu_ms, ()),
        ),
    ] {
        let mut m = Measurement::new(name, ms).with_extra("threads", threads);
        if let Some(cpu) = cpu_ms {
            m = m.with_extra("cpu_ms", (cpu * 10.0).round() / 10.0);
        }
        let solids = if name.ends_with("_wide") {
            wide_scene.solids.len()
        } else {
            scene.solids.len()
        };
        if !name.starts_with("synth_scene_build") {
            m = m
                .with_extra("size", size.clone())
                .with_extra("solids", solids);
        }
        reporter.report(&m)?;
    }
    Ok(())
}

/// [`time_median`] plus the mean process CPU time per call (warm-up included), ms.
fn timed<T>(runs: usize, f: impl FnMut() -> T) -> (f64, Option<f64>, T) {
    let before = process_cpu_ms();
    let (ms, last) = time_median(runs, f);
    let cpu = before
        .zip(process_cpu_ms())
        .map(|(a, b)| (b - a) / (runs.max(1) + 1) as f64);
    (ms, cpu, last)
}

/// CPU time (user + system) this process has used so far, ms: fields 14 and 15 of
/// /proc/self/stat, in clock ticks of 10 ms (Linux's USER_HZ). `None` elsewhere.
fn process_cpu_ms() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // The command name (field 2) may hold spaces: count from the ')' that closes it.
    let fields: Vec<&str> = stat
        .get(stat.rfind(')')? + 1..)?
        .split_whitespace()
        .collect();
    let ticks = |field: usize| fields.get(field - 3)?.parse::<f64>().ok();
    Some((ticks(14)? + ticks(15)?) * 10.0)
}
