//! `write_dataset`: the 7-Scenes layout reads back through the ordinary readers, the same
//! seed gives the same bytes (whatever the number of scenes or threads), and an existing
//! output is not overwritten by accident. Small images (160x120, preview detail) keep it fast.

use std::collections::BTreeMap;
use std::path::Path;

use glass_data::frames::FrameFolder;
use glass_data::synth::render::RenderCamera;
use glass_data::synth::{
    hand_held, random_scene_with_detail, write_dataset, SceneDetail, SensorOptions, SynthConfig,
    WalkPlan,
};
use glass_data::DataError;
use glass_geometry::{Intrinsics, Se3};

fn small_config(scenes: u32, frames: u32, sequences: u32, seed: u64) -> SynthConfig {
    let intrinsics = RenderCamera {
        intrinsics: Intrinsics::KINECT_V1,
        width: 640,
        height: 480,
        camera_to_world: Se3::identity(),
    }
    .downscaled(4)
    .intrinsics;
    SynthConfig {
        scenes,
        frames_per_scene: frames,
        sequences,
        seed,
        width: 160,
        height: 120,
        intrinsics,
        sensor: SensorOptions::default(),
        detail: SceneDetail::PREVIEW,
        only_walk: None,
        walks: WalkPlan::Roaming,
        ..SynthConfig::default()
    }
}

/// Every file under `dir` by relative path.
fn tree(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut files = BTreeMap::new();
    let mut stack = vec![dir.to_owned()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                let rel = path
                    .strip_prefix(dir)
                    .unwrap()
                    .to_string_lossy()
                    .into_owned();
                files.insert(rel, std::fs::read(&path).unwrap());
            }
        }
    }
    files
}

#[test]
fn written_dataset_reads_back_through_frame_folder() {
    let out = tempfile::tempdir().unwrap();
    let config = small_config(1, 6, 2, 3);
    let frames_done = std::sync::atomic::AtomicUsize::new(0);
    let summary = write_dataset(out.path(), &config, false, &|| {
        frames_done.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    })
    .unwrap();
    assert_eq!(summary.frames_written, 6);
    assert_eq!(frames_done.into_inner(), 6);
    let scene_dir = out.path().join("synth-000");
    let read = |name: &str| std::fs::read_to_string(scene_dir.join(name)).unwrap();
    assert_eq!(read("TrainSplit.txt"), "sequence1\n");
    assert_eq!(read("TestSplit.txt"), "sequence2\n");
    let k = Intrinsics::read(scene_dir.join("camera-intrinsics.txt")).unwrap();
    assert_eq!(k, config.intrinsics);

    // The poses written are the trajectory's, camera-to-world.
    let scene = random_scene_with_detail(3, 0, SceneDetail::PREVIEW);
    let trajectory = hand_held(&scene, config.camera(), 3, 3, 0, 0);
    let folder = FrameFolder::open(scene_dir.join("seq-01"), None).unwrap();
    assert_eq!(folder.indices, vec![0, 1, 2]);
    assert_eq!(folder.intrinsics, config.intrinsics);
    for &index in &folder.indices {
        let frame = folder.read_frame(index).unwrap();
        assert_eq!((frame.rgb.width(), frame.rgb.height()), (160, 120));
        assert!(
            frame.depth.valid_count() > 160 * 120 / 2,
            "frame {index}: {} valid",
            frame.depth.valid_count()
        );
        let expected = trajectory.camera_to_world[index as usize];
        assert!(frame.camera_to_world.translation_error_m(&expected) < 1e-6);
        assert!(frame.camera_to_world.rotation_error_deg(&expected) < 1e-5);
    }
    assert_eq!(
        FrameFolder::open(scene_dir.join("seq-02"), None)
            .unwrap()
            .indices
            .len(),
        3
    );
    // The fused cloud of a sequence lies inside the room, up to the Kinect-like noise (a
    // few cm, disparity steps of 7 cm at 5 m).
    let cloud = folder.fuse_world(&folder.indices, 4).unwrap();
    let size = scene.room_size_m;
    let margin = 0.05;
    let inside = cloud
        .iter()
        .filter(|p| {
            p[0] > -margin
                && p[1] > -margin
                && p[2] > -margin
                && p[0] < size.x + margin
                && p[1] < size.y + margin
                && p[2] < size.z + margin
        })
        .count();
    assert!(
        inside as f64 > 0.97 * cloud.len() as f64,
        "{inside} of {}",
        cloud.len()
    );
    let sheet = glass_data::io::read_rgb(out.path().join("contact-sheet.png")).unwrap();
    assert!(sheet.width() > 320 && sheet.height() > 120);
}

#[test]
fn same_seed_gives_the_same_bytes() {
    let write = |scenes: u32, seed: u64, threads: usize| {
        let out = tempfile::tempdir().unwrap();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            write_dataset(out.path(), &small_config(scenes, 3, 1, seed), false, &|| {})
        })
        .unwrap();
        let files = tree(out.path());
        files
            .into_iter()
            .filter(|(path, _)| path.starts_with("synth-000"))
            .collect::<BTreeMap<_, _>>()
    };
    let two_scenes = write(2, 5, 2);
    let one_scene_one_thread = write(1, 5, 1);
    assert_eq!(
        two_scenes.len(),
        1 + 2 + 1 + 3 * 3,
        "{:?}",
        two_scenes.keys()
    );
    assert_eq!(two_scenes, one_scene_one_thread);
    let other_seed = write(1, 6, 2);
    for name in [
        "synth-000/seq-01/frame-000000.color.png",
        "synth-000/seq-01/frame-000002.depth.png",
    ] {
        assert_ne!(two_scenes[name], other_seed[name], "{name}");
    }
}

#[test]
fn an_existing_output_is_kept_unless_overwrite() {
    let out = tempfile::tempdir().unwrap();
    std::fs::write(out.path().join("notes.txt"), "mine").unwrap();
    let config = small_config(1, 2, 1, 1);
    let err = write_dataset(out.path(), &config, false, &|| {}).unwrap_err();
    assert!(matches!(err, DataError::OutputNotEmpty { .. }), "{err}");
    assert!(err.to_string().contains("not an empty folder"), "{err}");
    // A stale frame from an earlier, longer run is removed; other files are kept.
    let seq = out.path().join("synth-000/seq-01");
    std::fs::create_dir_all(&seq).unwrap();
    std::fs::write(seq.join("frame-000099.depth.png"), "old").unwrap();
    write_dataset(out.path(), &config, true, &|| {}).unwrap();
    assert!(!seq.join("frame-000099.depth.png").exists());
    assert_eq!(
        std::fs::read_to_string(out.path().join("notes.txt")).unwrap(),
        "mine"
    );
    assert_eq!(FrameFolder::open(&seq, None).unwrap().indices, vec![0, 1]);
    // A file where the output folder should be is refused too.
    let file = out.path().join("notes.txt");
    assert!(matches!(
        write_dataset(&file, &config, true, &|| {}),
        Err(DataError::OutputNotEmpty { .. })
    ));
}

/// One walk alone (`only_walk`) is the same frames, byte for byte, as that walk of the whole
/// dataset, with roaming walks and with a shared tour (what `glass demo --scene synthetic`
/// renders), and its room's split files list only it.
#[test]
fn one_walk_alone_equals_that_walk_of_the_dataset() {
    for walks in [WalkPlan::Roaming, WalkPlan::SharedTour] {
        let dir = tempfile::tempdir().unwrap();
        let (all, one) = (dir.path().join("all"), dir.path().join("one"));
        let whole = SynthConfig {
            walks,
            ..small_config(2, 9, 3, 17)
        };
        write_dataset(&all, &whole, false, &|| {}).unwrap();
        let config = SynthConfig {
            only_walk: Some((1, 2)),
            ..whole.clone()
        };
        write_dataset(&one, &config, false, &|| {}).unwrap();
        let (all, one) = (tree(&all), tree(&one));
        let walk: Vec<&String> = one.keys().filter(|k| k.contains("seq-03")).collect();
        assert!(
            walk.len() >= 3 * 3,
            "{walks:?}: 3 frames of colour, depth and pose: {walk:?}"
        );
        for name in &walk {
            assert_eq!(one[*name], all[*name], "{walks:?}: {name}");
        }
        assert!(one.keys().all(|k| !k.starts_with("synth-000")));
        assert!(one
            .keys()
            .all(|k| !k.contains("seq-01") && !k.contains("seq-02")));
        assert_eq!(one["synth-001/TestSplit.txt"], b"sequence3\n");
        assert_eq!(one["synth-001/TrainSplit.txt"], b"");
    }
    let bad = SynthConfig {
        only_walk: Some((2, 0)),
        ..small_config(2, 9, 3, 17)
    };
    assert!(bad.validate().is_err());
}
