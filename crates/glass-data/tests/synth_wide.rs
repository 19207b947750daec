//! The wide variety (`SynthConfig::variety = Wide`): the same seed gives the same bytes
//! whatever the thread count, rooms and cameras differ from the narrow ones and from each
//! other, the drawn figures stay in their documented ranges over many rooms, and a small
//! render at 320x240 goes through `prepare` (7-Scenes) into pairs.

use std::collections::BTreeMap;
use std::path::Path;

use glass_data::matr::MatrBenchmark;
use glass_data::prepare::{prepare, DatasetKind, PrepareConfig};
use glass_data::synth::variety::{
    WIDE_AMBIENT, WIDE_FOCAL_PX, WIDE_PRINCIPAL_JITTER_PX, WIDE_ROOM_HEIGHT_M, WIDE_ROOM_SIDE_M,
};
use glass_data::synth::{
    random_scene_wide, scale_intrinsics, write_dataset, SceneDetail, SynthConfig, Variety,
};
use glass_geometry::Intrinsics;

fn wide(scenes: u32, frames: u32, sequences: u32, width: usize, height: usize) -> SynthConfig {
    SynthConfig {
        scenes,
        frames_per_scene: frames,
        sequences,
        seed: 5000,
        width,
        height,
        intrinsics: scale_intrinsics(&Intrinsics::KINECT_V1, width, height),
        detail: SceneDetail::PREVIEW,
        variety: Variety::Wide,
        ..SynthConfig::default()
    }
}

fn tree(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut files = BTreeMap::new();
    let mut stack = vec![dir.to_owned()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                let rel = path.strip_prefix(dir).unwrap();
                files.insert(
                    rel.to_string_lossy().into_owned(),
                    std::fs::read(&path).unwrap(),
                );
            }
        }
    }
    files
}

fn render(config: &SynthConfig, threads: usize) -> BTreeMap<String, Vec<u8>> {
    let out = tempfile::tempdir().unwrap();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| write_dataset(out.path(), config, false, &|| {}))
        .unwrap();
    tree(out.path())
}

#[test]
fn wide_renders_are_deterministic_and_differ_from_narrow_ones() {
    let config = wide(2, 4, 2, 160, 120);
    let a = render(&config, 1);
    let b = render(&config, 3);
    assert_eq!(a.len(), b.len());
    for (path, bytes) in &a {
        assert!(b[path] == *bytes, "{path} differs between 1 and 3 threads");
    }
    let narrow = render(
        &SynthConfig {
            variety: Variety::Narrow,
            ..config.clone()
        },
        2,
    );
    let colour = "synth-000/seq-01/frame-000000.color.png";
    assert_ne!(a[colour], narrow[colour]);
    // Each room has its own camera, written where `prepare` reads it.
    let k = |files: &BTreeMap<String, Vec<u8>>, room: &str| {
        Intrinsics::parse(
            std::str::from_utf8(&files[&format!("{room}/camera-intrinsics.txt")]).unwrap(),
        )
        .unwrap()
    };
    assert_ne!(k(&a, "synth-000"), k(&a, "synth-001"));
    assert_eq!(
        k(&a, "synth-000"),
        Intrinsics::parse(
            std::str::from_utf8(&a["synth-000/seq-02/camera-intrinsics.txt"]).unwrap()
        )
        .unwrap()
    );
    assert_eq!(
        k(&narrow, "synth-001"),
        scale_intrinsics(&Intrinsics::KINECT_V1, 160, 120)
    );
    let settings = std::str::from_utf8(&a["synth.txt"]).unwrap();
    assert!(settings.contains("variety: wide"), "{settings}");
    assert!(!std::str::from_utf8(&narrow["synth.txt"])
        .unwrap()
        .contains("variety"));
}

#[test]
fn wide_rooms_stay_in_their_ranges_and_vary() {
    let (mut sizes, mut light_counts, mut solid_counts) = (Vec::new(), Vec::new(), Vec::new());
    for room in 0..24 {
        let scene = random_scene_wide(
            77,
            room,
            SceneDetail {
                texture_size: 16,
                shadow_map_resolution: 8,
            },
        );
        let s = scene.room_size_m;
        assert!(
            WIDE_ROOM_SIDE_M.contains(&s.x)
                && WIDE_ROOM_SIDE_M.contains(&s.y)
                && WIDE_ROOM_HEIGHT_M.contains(&s.z),
            "room {room}: {s:?}"
        );
        assert!(WIDE_AMBIENT.contains(&scene.ambient));
        assert!((1..=4).contains(&scene.lights.len()), "room {room}");
        for light in &scene.lights {
            assert!(scene.contains(light.position_m), "room {room}: {light:?}");
            assert!(light.intensity.iter().all(|&c| c > 0.0 && c.is_finite()));
        }
        for solid in &scene.solids {
            let b = solid.bounds();
            assert!(
                b.min.z >= -1e-3 && b.max.z <= s.z + 1e-3,
                "room {room}: {b:?}"
            );
        }
        assert!(scene.interest_points_m.len() >= 2, "room {room}");
        sizes.push(s.x * s.y);
        light_counts.push(scene.lights.len());
        solid_counts.push(scene.solids.len());
    }
    sizes.sort_by(f32::total_cmp);
    assert!(sizes[0] < 20.0 && sizes[23] > 35.0, "floor areas {sizes:?}");
    light_counts.sort();
    assert!(
        light_counts[0] == 1 && light_counts[23] >= 3,
        "{light_counts:?}"
    );
    solid_counts.sort();
    assert!(solid_counts[23] > 2 * solid_counts[0], "{solid_counts:?}");
}

#[test]
fn wide_intrinsics_files_stay_in_range_over_many_rooms() {
    let out = tempfile::tempdir().unwrap();
    // One frame per room: the intrinsics do not depend on the frames.
    let mut config = wide(40, 1, 1, 64, 48);
    config.detail = SceneDetail {
        texture_size: 16,
        shadow_map_resolution: 8,
    };
    write_dataset(out.path(), &config, false, &|| {}).unwrap();
    let s = 64.0 / 640.0;
    for room in 0..40 {
        let k = Intrinsics::read(
            out.path()
                .join(format!("synth-{room:03}/camera-intrinsics.txt")),
        )
        .unwrap();
        assert_eq!(k.fx, k.fy);
        assert!(
            k.fx >= WIDE_FOCAL_PX.start * s - 1e-9 && k.fx < WIDE_FOCAL_PX.end * s,
            "room {room}: {k:?}"
        );
        let j = WIDE_PRINCIPAL_JITTER_PX * s + 1e-9;
        assert!(
            ((k.cx + 0.5) - 32.0).abs() <= j && ((k.cy + 0.5) - 24.0).abs() <= j,
            "room {room}: {k:?}"
        );
    }
}

#[test]
fn a_wide_render_at_320x240_prepares_into_pairs() {
    let dir = tempfile::tempdir().unwrap();
    let (raw, prepared) = (dir.path().join("raw"), dir.path().join("prepared"));
    let config = wide(1, 100, 2, 320, 240);
    write_dataset(&raw, &config, false, &|| {}).unwrap();
    let prepare_config = PrepareConfig {
        pixel_stride: 2,
        min_samples_per_voxel: 2,
        ..PrepareConfig::default()
    };
    let report = prepare(
        DatasetKind::SevenScenes,
        &raw,
        &prepared,
        &prepare_config,
        &|_| {},
    )
    .unwrap();
    let bench = MatrBenchmark::open(&prepared).unwrap();
    let train = bench.read_split("train").unwrap();
    let test = bench.read_split("test").unwrap();
    assert!(
        !train.is_empty() && !test.is_empty(),
        "{} train, {} test pairs ({} in the report)",
        train.len(),
        test.len(),
        report.pairs.len()
    );
    // The prepared scene carries the room's own camera, at 320x240.
    let sample = bench.load(&train[0]).unwrap();
    let k = Intrinsics::read(raw.join("synth-000/camera-intrinsics.txt")).unwrap();
    assert_eq!(sample.intrinsics, k);
    assert_eq!((sample.depth.width, sample.depth.height), (320, 240));
}
