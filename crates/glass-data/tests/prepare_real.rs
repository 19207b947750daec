//! `glass prepare 7scenes` as a library call on the real Red Kitchen frames 0-99
//! (shared/data/real), arranged as a one-sequence 7-Scenes tree.
//!
//! The fragments are fused from every 4th pixel (`pixel_stride = 4`) so that the test stays
//! within a few seconds in the test profile. With the voxel support scaled by the stride
//! (`prepare::fusion`), the overlaps agree with full-resolution fusion within about 0.01
//! (`glass bench data` measures the full-resolution pair).

use std::path::Path;

use glass_data::matr::MatrBenchmark;
use glass_data::prepare::manifest::OutputState;
use glass_data::prepare::{prepare, DatasetKind, PrepareConfig};

/// redkitchen/seq-01/ with symlinks to the real frames 0-99, TrainSplit = sequence1, an
/// empty TestSplit.
fn arrange_tree(root: &Path) {
    let real = glass_testkit::real_redkitchen_dir();
    let seq = root.join("redkitchen/seq-01");
    std::fs::create_dir_all(&seq).unwrap();
    for f in 0..100 {
        for suffix in ["color.jpg", "depth.png", "pose.txt"] {
            let name = format!("frame-{f:06}.{suffix}");
            std::os::unix::fs::symlink(real.join(&name), seq.join(&name)).unwrap();
        }
    }
    std::fs::write(root.join("redkitchen/TrainSplit.txt"), "sequence1\r\n").unwrap();
    std::fs::write(root.join("redkitchen/TestSplit.txt"), "").unwrap();
}

#[test]
fn real_redkitchen_fragment_0_24_pairs_with_image_50() {
    let dir = tempfile::tempdir().unwrap();
    let raw = dir.path().join("raw");
    let out = dir.path().join("out");
    arrange_tree(&raw);
    let config = PrepareConfig {
        pixel_stride: 4,
        ..PrepareConfig::default()
    };
    let start = std::time::Instant::now();
    let report = prepare(DatasetKind::SevenScenes, &raw, &out, &config, &|_| {}).unwrap();
    let seconds = start.elapsed().as_secs_f64();
    assert_eq!(report.state, OutputState::Fresh);
    assert_eq!(report.fragments_fused, 4);
    eprintln!("prepared in {seconds:.2} s:\n{}", report.summary.to_text());
    for p in &report.pairs {
        eprintln!(
            "  image {:>2} (frame {:>2}) x fragment {} (frames {}-{}): overlap {:.3} (cloud {:.3}, image {:.3})",
            p.image_block,
            p.image_frame,
            p.fragment_block,
            25 * p.fragment_block,
            25 * p.fragment_block + 24,
            p.overlap,
            p.ratio_cloud,
            p.ratio_image
        );
    }
    // The pair of the issue: fragment of frames 0-24 with the image of frame 50.
    let pair = report
        .pairs
        .iter()
        .find(|p| p.image_frame == 50 && p.fragment_block == 0)
        .expect("fragment 0-24 x image 50 passes the 0.5 threshold");
    assert!(
        (0.6..=0.9).contains(&pair.overlap),
        "overlap {} (cloud {}, image {})",
        pair.overlap,
        pair.ratio_cloud,
        pair.ratio_image
    );
    // One sequence in TrainSplit: everything is train.
    assert_eq!(report.summary.splits[0].pairs, report.pairs.len());

    // The written benchmark reads back with the 2D3D-MATR reader.
    let bench = MatrBenchmark::open(&out).unwrap();
    let train = bench.read_split("train").unwrap();
    assert_eq!(train.len(), report.pairs.len());
    assert!(bench.read_split("test").unwrap().is_empty());
    let entry = train
        .iter()
        .find(|e| {
            e.image_file.ends_with("color_002.jpg") && e.cloud_file.ends_with("cloud_000.npy")
        })
        .unwrap();
    assert_eq!(entry.overlap, pair.overlap);
    let sample = bench.load(entry).unwrap();
    assert_eq!(sample.intrinsics, glass_geometry::Intrinsics::KINECT_V1);
    // cloud_to_image = inverse(pose_50) * pose_0: the fragment's origin (frame 0's camera) lands
    // where frame 0's camera centre is seen from frame 50.
    let real = glass_testkit::real_redkitchen_dir();
    let pose_0 = glass_data::io::read_pose(real.join("frame-000000.pose.txt")).unwrap();
    let pose_50 = glass_data::io::read_pose(real.join("frame-000050.pose.txt")).unwrap();
    let want = pose_50.inverse() * pose_0;
    assert!(sample.pair.cloud_to_image.rotation_error_deg(&want) < 1e-9);
    assert!(sample.pair.cloud_to_image.translation_error_m(&want) < 1e-12);
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(manifest["fragments"].as_array().unwrap().len(), 4);
    assert!(out.join("metadata/trainval-full.pkl").is_file());

    // A rerun resumes: every fragment is kept, the pairs are the same.
    let again = prepare(DatasetKind::SevenScenes, &raw, &out, &config, &|_| {}).unwrap();
    assert_eq!(again.state, OutputState::Resume);
    assert_eq!((again.fragments_fused, again.fragments_reused), (0, 4));
    assert_eq!(again.pairs, report.pairs);
    eprintln!(
        "pair frames 0-24 x image 50: overlap {:.3} (cloud side {:.3}, image side {:.3}); {} pairs",
        pair.overlap,
        pair.ratio_cloud,
        pair.ratio_image,
        report.pairs.len()
    );
}

/// `query_every`: every 5th frame of a block is a query image too. The first frames keep their
/// names and pairs (a superset of the default preparation); a later query of a block pairs with
/// `cloud_to_image = inverse(pose_of_that_frame) * pose_of_the_fragment's_first_frame`.
#[test]
fn real_redkitchen_more_query_images_per_fragment() {
    let dir = tempfile::tempdir().unwrap();
    let raw = dir.path().join("raw");
    arrange_tree(&raw);
    let base = PrepareConfig {
        pixel_stride: 4,
        ..PrepareConfig::default()
    };
    let one = prepare(
        DatasetKind::SevenScenes,
        &raw,
        &dir.path().join("one"),
        &base,
        &|_| {},
    )
    .unwrap();
    let config = PrepareConfig {
        query_every: 5,
        ..base
    };
    let out = dir.path().join("five");
    let five = prepare(DatasetKind::SevenScenes, &raw, &out, &config, &|_| {}).unwrap();
    assert_eq!(
        five.summary.images,
        4 * 5,
        "5 query images in each of the 4 blocks"
    );
    assert!(
        five.pairs.len() > one.pairs.len(),
        "{} vs {}",
        five.pairs.len(),
        one.pairs.len()
    );
    for p in &one.pairs {
        assert!(
            five.pairs.contains(p),
            "the first-frame pair {p:?} is kept as it was"
        );
    }
    let extra = five
        .pairs
        .iter()
        .find(|p| p.image_frame % 25 != 0)
        .expect("a pair of a later query image");
    assert_eq!(extra.image_block, extra.image_frame as usize / 25);
    assert!(extra.image_file.ends_with(&format!(
        "color_{:03}_{:02}.jpg",
        extra.image_block,
        extra.image_frame % 25
    )));
    let real = glass_testkit::real_redkitchen_dir();
    let pose =
        |f: u32| glass_data::io::read_pose(real.join(format!("frame-{f:06}.pose.txt"))).unwrap();
    let bench = MatrBenchmark::open(&out).unwrap();
    let entry = bench
        .read_split("train")
        .unwrap()
        .into_iter()
        .find(|e| e.image_file == extra.image_file && e.cloud_file == extra.cloud_file)
        .unwrap();
    let want = pose(extra.image_frame).inverse() * pose(25 * extra.fragment_block as u32);
    assert!(entry.cloud_to_image.rotation_error_deg(&want) < 1e-9);
    assert!(entry.cloud_to_image.translation_error_m(&want) < 1e-9);
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(manifest["settings"]["query_every"], 5);
    assert!(manifest["pairing_rule"]
        .as_str()
        .unwrap()
        .contains("every 5-th frame"));
}
