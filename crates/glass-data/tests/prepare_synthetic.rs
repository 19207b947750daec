//! `prepare rgbdv2` on a small RGB-D Scenes v2 tree generated here: a camera sliding 15 cm
//! per frame along a wall 2 m away, in scenes 01 (train), 09 (val) and 11 (test). Checks the
//! layout, the splits, refusing / resuming / overwriting an output folder, and the settings
//! checks.

use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

use glass_data::matr::MatrBenchmark;
use glass_data::prepare::manifest::OutputState;
use glass_data::prepare::{prepare, DatasetKind, PrepareConfig, PrepareReport, Progress};
use glass_data::DataError;
use image::{ImageBuffer, Luma, Rgb, RgbImage};

const W: u32 = 64;
const H: u32 = 48;
const FRAMES: u32 = 20;

fn write_scene(root: &Path, number: u32) {
    let img = root.join(format!("imgs/scene_{number:02}"));
    std::fs::create_dir_all(&img).unwrap();
    std::fs::create_dir_all(root.join("pc")).unwrap();
    let mut poses = String::new();
    for f in 0..FRAMES {
        RgbImage::from_fn(W, H, |x, y| Rgb([(x * 4) as u8, (y * 5) as u8, f as u8]))
            .save(img.join(format!("{f:05}-color.png")))
            .unwrap();
        let depth: ImageBuffer<Luma<u16>, Vec<u16>> = ImageBuffer::from_pixel(W, H, Luma([2000]));
        depth.save(img.join(format!("{f:05}-depth.png"))).unwrap();
        poses.push_str(&format!("1 0 0 0 {} 0 0\n", 0.15 * f as f64));
    }
    std::fs::write(root.join(format!("pc/{number:02}.pose")), poses).unwrap();
}

fn raw_tree(root: &Path) {
    for number in [1, 9, 11] {
        write_scene(root, number);
    }
    std::fs::write(root.join("camera-intrinsics.txt"), "50 50 32 24\n").unwrap();
}

fn config() -> PrepareConfig {
    PrepareConfig {
        frames_per_fragment: 5,
        max_fragment_gap: 2,
        // A 64x48 pixel at 2 m spans 4 cm, more than a voxel: one sample per voxel and frame.
        min_samples_per_voxel: 1,
        ..PrepareConfig::default()
    }
}

fn run(raw: &Path, out: &Path, config: &PrepareConfig) -> glass_data::Result<PrepareReport> {
    prepare(DatasetKind::RgbdV2, raw, out, config, &|_| {})
}

#[test]
fn rgbdv2_prepare_writes_the_matr_layout_with_the_paper_splits() {
    let dir = tempfile::tempdir().unwrap();
    let (raw, out) = (dir.path().join("raw"), dir.path().join("out"));
    raw_tree(&raw);
    let events = AtomicUsize::new(0);
    // At 15 cm per frame a view spans 2.56 m of wall and a fragment 3.16 m (its 5 frames
    // cover 60 cm more towards +x). Neighbouring blocks overlap by 0.55-0.78. Two blocks
    // apart, the image sees the fragment behind it (fragment block = image block - 2) by
    // about 0.53 but the one ahead only by about 0.34: a 0.4 threshold keeps the first.
    let config = PrepareConfig {
        min_overlap: Some(0.4),
        ..config()
    };
    let report = prepare(DatasetKind::RgbdV2, &raw, &out, &config, &|e| {
        if matches!(e, Progress::Fragment { .. }) {
            events.fetch_add(1, Ordering::Relaxed);
        }
    })
    .unwrap();
    eprintln!("{}", report.summary.to_text());
    assert_eq!(events.load(Ordering::Relaxed), 12);
    // 4 blocks per scene; candidates within 2 blocks, not the own block: 10 per scene.
    assert_eq!(report.summary.candidate_pairs, 30);
    for split in &report.summary.splits {
        assert!(split.pairs > 0, "{split:?}");
        assert_eq!(split.pairs_per_scene.len(), 1);
    }
    let scene_of = |split: usize| {
        report.summary.splits[split]
            .pairs_per_scene
            .keys()
            .next()
            .unwrap()
            .clone()
    };
    assert_eq!(scene_of(0), "rgbd-scenes-v2-scene_01");
    assert_eq!(scene_of(1), "rgbd-scenes-v2-scene_09");
    assert_eq!(scene_of(2), "rgbd-scenes-v2-scene_11");
    let pairs = &report.pairs;
    assert!(pairs.iter().all(|p| p.overlap >= 0.4 && p.overlap <= 1.0));
    let kept: Vec<(usize, usize)> = pairs
        .iter()
        .filter(|p| p.sequence.ends_with("_01"))
        .map(|p| (p.image_block, p.fragment_block))
        .collect();
    assert_eq!(
        kept,
        vec![
            (0, 1),
            (1, 0),
            (1, 2),
            (2, 0),
            (2, 1),
            (2, 3),
            (3, 1),
            (3, 2)
        ]
    );

    let bench = MatrBenchmark::open(&out).unwrap();
    for (split, summary) in ["train", "val", "test"].iter().zip(&report.summary.splits) {
        let entries = bench.read_split(split).unwrap();
        assert_eq!(entries.len(), summary.pairs, "{split}");
        let sample = bench.load(&entries[0]).unwrap();
        assert_eq!(sample.intrinsics.fx, 50.0);
        assert_eq!((sample.image.width(), sample.depth.height), (W, H as usize));
    }
    assert!(
        !out.join("metadata/train-full.pkl").exists(),
        "7-Scenes names only for 7-Scenes"
    );
    assert!(out
        .join("data/rgbd-scenes-v2-scene_09/cloud_003.npy")
        .is_file());
    assert!(out.join("summary.txt").is_file());
    // Atomic writes leave no temporary files behind.
    let leftovers: Vec<_> = std::fs::read_dir(out.join("data/rgbd-scenes-v2-scene_01"))
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty());
}

#[test]
fn output_folders_are_refused_resumed_or_overwritten() {
    let dir = tempfile::tempdir().unwrap();
    let (raw, out) = (dir.path().join("raw"), dir.path().join("out"));
    raw_tree(&raw);
    // A folder that is not empty and was not prepared by this tool.
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    let err = run(&raw, &out, &config()).unwrap_err();
    assert!(matches!(err, DataError::OutputNotEmpty { .. }), "{err}");
    std::fs::remove_file(out.join("notes.txt")).unwrap();

    let first = run(&raw, &out, &config()).unwrap();
    assert_eq!(
        (first.state, first.fragments_fused),
        (OutputState::Fresh, 12)
    );
    // An interrupted run: one fragment and the final files missing. The rerun fuses only it.
    std::fs::remove_file(out.join("data/rgbd-scenes-v2-scene_11/cloud_002.npy")).unwrap();
    std::fs::remove_file(out.join("manifest.json")).unwrap();
    let resumed = run(&raw, &out, &config()).unwrap();
    assert_eq!(resumed.state, OutputState::Resume);
    assert_eq!((resumed.fragments_fused, resumed.fragments_reused), (1, 11));
    assert_eq!(resumed.pairs, first.pairs);
    assert!(out.join("manifest.json").is_file());
    // Other settings: refused, and the message says what differs.
    let other = PrepareConfig {
        voxel_m: 0.05,
        ..config()
    };
    let msg = run(&raw, &out, &other).unwrap_err().to_string();
    assert!(
        msg.contains("voxel_m: 0.025 -> 0.05") && msg.contains("--force"),
        "{msg}"
    );
    // --force rewrites everything.
    let forced = run(
        &raw,
        &out,
        &PrepareConfig {
            force: true,
            ..other
        },
    )
    .unwrap();
    assert_eq!(
        (forced.state, forced.fragments_fused),
        (OutputState::Overwrite, 12)
    );
}

#[test]
fn bad_settings_and_unknown_scenes_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let (raw, out) = (dir.path().join("raw"), dir.path().join("out"));
    raw_tree(&raw);
    let bad = [
        PrepareConfig {
            frames_per_fragment: 0,
            ..config()
        },
        PrepareConfig {
            min_overlap: Some(1.5),
            ..config()
        },
        PrepareConfig {
            voxel_m: 0.0,
            ..config()
        },
        PrepareConfig {
            pixel_stride: 0,
            ..config()
        },
    ];
    for c in bad {
        let msg = run(&raw, &out, &c).unwrap_err().to_string();
        assert!(msg.contains("invalid parameter"), "{msg}");
    }
    let only = PrepareConfig {
        scenes: Some(vec!["rgbd-scenes-v2-scene_42".into()]),
        ..config()
    };
    let msg = run(&raw, &out, &only).unwrap_err().to_string();
    assert!(
        msg.contains("no scene 'rgbd-scenes-v2-scene_42'") && msg.contains("scene_09"),
        "{msg}"
    );
    assert!(
        !out.exists(),
        "nothing is written before the input is checked"
    );
    let only = PrepareConfig {
        scenes: Some(vec!["rgbd-scenes-v2-scene_09".into()]),
        ..config()
    };
    let report = run(&raw, &out, &only).unwrap();
    assert_eq!(report.summary.fragments, 4);
    assert_eq!(report.summary.splits[1].pairs, report.pairs.len());
}
