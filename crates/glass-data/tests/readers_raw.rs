//! The raw dataset readers (7-Scenes, RGB-D Scenes v2) on small trees generated here in each
//! layout, including malformed files.

use std::path::Path;

use glass_data::prepare::source::{rgbdv2_sequences, sevenscenes_sequences, Split};
use glass_data::{rgbdv2, sevenscenes};
use glass_geometry::Intrinsics;
use image::{GrayImage, ImageBuffer, Luma, Rgb, RgbImage};

const W: u32 = 16;
const H: u32 = 12;

fn write_color(path: &Path) {
    RgbImage::from_fn(W, H, |x, y| Rgb([x as u8 * 10, y as u8 * 10, 128]))
        .save(path)
        .unwrap();
}

fn write_depth(path: &Path, mm: u16) {
    let img: ImageBuffer<Luma<u16>, Vec<u16>> =
        ImageBuffer::from_fn(W, H, |x, _| Luma([if x == 0 { 65535 } else { mm }]));
    img.save(path).unwrap();
}

/// A 7-Scenes pose text as the originals write it: tabs, trailing tab, CRLF, exponents.
fn pose_text(tx: f64) -> String {
    format!("1.0000000e+00\t0\t0\t{tx:.7e}\t\r\n0\t1\t0\t0\t\r\n0\t0\t1\t0\t\r\n0\t0\t0\t1\t\r\n")
}

fn seven_scenes_tree(root: &Path) {
    let scene = root.join("kitchen");
    for seq in 1..=3u32 {
        let dir = scene.join(format!("seq-{seq:02}"));
        std::fs::create_dir_all(&dir).unwrap();
        for f in 0..3u32 {
            let stem = dir.join(format!("frame-{f:06}"));
            write_color(&stem.with_extension("color.png"));
            write_depth(&stem.with_extension("depth.png"), 1500);
            std::fs::write(stem.with_extension("pose.txt"), pose_text(0.01 * f as f64)).unwrap();
        }
    }
    std::fs::write(scene.join("TrainSplit.txt"), "sequence1\r\nsequence3\r\n").unwrap();
    std::fs::write(scene.join("TestSplit.txt"), "sequence2\r\n").unwrap();
}

#[test]
fn seven_scenes_tree_reads_with_splits_and_default_intrinsics() {
    let dir = tempfile::tempdir().unwrap();
    seven_scenes_tree(dir.path());
    let scenes = sevenscenes::open_root(dir.path(), None).unwrap();
    assert_eq!(scenes.len(), 1);
    assert_eq!(scenes[0].name, "kitchen");
    assert_eq!(scenes[0].sequences.len(), 3);
    let seq = &scenes[0].sequences[0];
    assert_eq!(seq.frames.intrinsics, Intrinsics::KINECT_V1);
    let frame = seq.frames.read_frame(2).unwrap();
    assert!((frame.camera_to_world.translation.x - 0.02).abs() < 1e-12);
    assert_eq!(frame.depth.get(0, 0), None, "65535 is invalid");
    assert_eq!(frame.depth.get(3, 3), Some(1.5));
    // Two train sequences: the higher-numbered one becomes val.
    let seqs = sevenscenes_sequences(dir.path(), None).unwrap();
    let splits: Vec<(String, Split)> = seqs.iter().map(|s| (s.id(), s.split)).collect();
    assert_eq!(
        splits,
        vec![
            ("kitchen/seq-01".into(), Split::Train),
            ("kitchen/seq-02".into(), Split::Test),
            ("kitchen/seq-03".into(), Split::Val),
        ]
    );
    // A scene-level camera-intrinsics.txt replaces the default.
    std::fs::write(
        dir.path().join("kitchen/camera-intrinsics.txt"),
        "500 0 8\n0 500 6\n0 0 1\n",
    )
    .unwrap();
    let scenes = sevenscenes::open_root(dir.path().join("kitchen"), None).unwrap();
    assert_eq!(scenes[0].sequences[1].frames.intrinsics.fx, 500.0);
}

#[test]
fn seven_scenes_malformed_files_are_named() {
    let dir = tempfile::tempdir().unwrap();
    seven_scenes_tree(dir.path());
    let seq = dir.path().join("kitchen/seq-01");
    // A bad pose line fails when the sequences are read, before any work.
    std::fs::write(
        seq.join("frame-000001.pose.txt"),
        "1 0 0 0\n0 1 0 0\n0 0 1 zero\n0 0 0 1\n",
    )
    .unwrap();
    let msg = sevenscenes_sequences(dir.path(), None)
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("frame-000001.pose.txt") && msg.contains("'zero'"),
        "{msg}"
    );
    // 8-bit depth.
    GrayImage::from_pixel(W, H, Luma([9]))
        .save(seq.join("frame-000002.depth.png"))
        .unwrap();
    let folder = &sevenscenes::open_root(dir.path(), None).unwrap()[0].sequences[0].frames;
    let msg = folder.read_depth(2).unwrap_err().to_string();
    assert!(
        msg.contains("frame-000002.depth.png") && msg.contains("16-bit"),
        "{msg}"
    );
    // Truncated colour PNG.
    let color = seq.join("frame-000000.color.png");
    let bytes = std::fs::read(&color).unwrap();
    std::fs::write(&color, &bytes[..bytes.len() / 2]).unwrap();
    let msg = folder.read_frame(0).unwrap_err().to_string();
    assert!(msg.contains("frame-000000.color.png"), "{msg}");
    // A split naming a sequence that is not there.
    std::fs::write(
        dir.path().join("kitchen/TestSplit.txt"),
        "sequence2\nsequence7\n",
    )
    .unwrap();
    let msg = sevenscenes::open_root(dir.path(), None)
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("TestSplit.txt") && msg.contains("seq-07"),
        "{msg}"
    );
    let msg = sevenscenes::open_root(dir.path().join("kitchen/seq-01"), None)
        .unwrap_err()
        .to_string();
    assert!(msg.contains("no 7-Scenes scene here"), "{msg}");
}

fn rgbdv2_tree(root: &Path, scenes: &[u32], frames: u32) {
    for &s in scenes {
        let img = root.join(format!("imgs/scene_{s:02}"));
        std::fs::create_dir_all(&img).unwrap();
        std::fs::create_dir_all(root.join("pc")).unwrap();
        let mut pose = String::new();
        for f in 0..frames {
            write_color(&img.join(format!("{f:05}-color.png")));
            write_depth(&img.join(format!("{f:05}-depth.png")), 2000);
            // Quaternion scalar first, then the position; a small turn about y.
            let half = 0.01 * f as f64;
            pose.push_str(&format!(
                "{} 0 {} 0 {} 0.5 -0.25\n",
                half.cos(),
                half.sin(),
                0.1 * f as f64
            ));
        }
        std::fs::write(root.join(format!("pc/{s:02}.pose")), pose).unwrap();
    }
}

#[test]
fn rgbdv2_tree_reads_with_poses_and_splits() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("rgbd-scenes-v2");
    rgbdv2_tree(&root, &[1, 9, 14], 4);
    // The parent of rgbd-scenes-v2/ is accepted too.
    let scenes = rgbdv2::open_root(dir.path(), None).unwrap();
    assert_eq!(
        scenes.iter().map(|s| s.number).collect::<Vec<_>>(),
        vec![1, 9, 14]
    );
    assert_eq!(scenes[0].name, "rgbd-scenes-v2-scene_01");
    assert_eq!(scenes[0].intrinsics, rgbdv2::RGBDV2_INTRINSICS);
    let f3 = &scenes[0].frames[3];
    assert_eq!(
        f3.camera_to_world.apply([0.0; 3]),
        [0.30000000000000004, 0.5, -0.25]
    );
    let angle = f3.camera_to_world.rotation.angle();
    assert!((angle - 0.06).abs() < 1e-12, "{angle}");
    let seqs = rgbdv2_sequences(&root, None).unwrap();
    let splits: Vec<Split> = seqs.iter().map(|s| s.split).collect();
    assert_eq!(splits, vec![Split::Train, Split::Val, Split::Test]);
}

#[test]
fn rgbdv2_malformed_files_are_named() {
    let dir = tempfile::tempdir().unwrap();
    rgbdv2_tree(dir.path(), &[2], 3);
    let pose = dir.path().join("pc/02.pose");
    std::fs::write(&pose, "1 0 0 0 0 0 0\n1 0 0 0 0 0\n1 0 0 0 0 0 0\n").unwrap();
    let msg = rgbdv2::open_root(dir.path(), None).unwrap_err().to_string();
    assert!(
        msg.contains("02.pose") && msg.contains("line 2") && msg.contains("found 6"),
        "{msg}"
    );
    std::fs::write(&pose, "1 0 0 0 0 0 0\n1 0 0 0 0 0 0\n").unwrap();
    let msg = rgbdv2::open_root(dir.path(), None).unwrap_err().to_string();
    assert!(
        msg.contains("holds 2 poses") && msg.contains("3 frames"),
        "{msg}"
    );
    std::fs::write(&pose, "1 0 0 0 0 0 0\n1 0 0 0 0 0 0\n1 0 0 0 0 0 0\n").unwrap();
    std::fs::remove_file(dir.path().join("imgs/scene_02/00001-color.png")).unwrap();
    let msg = rgbdv2::open_root(dir.path(), None).unwrap_err().to_string();
    assert!(
        msg.contains("00001-color.png") && msg.contains("missing"),
        "{msg}"
    );
    write_color(&dir.path().join("imgs/scene_02/00001-color.png"));
    rgbdv2_tree(dir.path(), &[15], 1);
    let msg = rgbdv2_sequences(dir.path(), None).unwrap_err().to_string();
    assert!(msg.contains("scene_15") && msg.contains("01-14"), "{msg}");
    let msg = rgbdv2::open_root(dir.path().join("imgs"), None)
        .unwrap_err()
        .to_string();
    assert!(msg.contains("not an RGB-D Scenes v2 folder"), "{msg}");
}
