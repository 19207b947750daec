//! `glass synth` output goes through `glass prepare 7scenes` unchanged and yields train and test
//! pairs above the 7-Scenes overlap threshold, whose ground truth (glass-data's `gt::compute`)
//! has pixel-point pairs and positive patch pairs. A small clean render (1 scene, 2 walks of
//! 50 frames) keeps it within seconds; a wide-variety render at 320x240 goes through too.

mod common;

use common::tiny_benchmark;
use glass_data::gt::{self, GtConfig};
use glass_data::matr::MatrBenchmark;
use glass_geometry::pyramid::{GraphPyramid, PyramidConfig, BENCH_NEIGHBOUR_LIMITS};

#[test]
fn synthetic_scenes_prepare_into_pairs_with_ground_truth() {
    let dir = tempfile::tempdir().unwrap();
    let out = tiny_benchmark(dir.path(), 100, 2, 11);
    let bench = MatrBenchmark::open(&out).unwrap();
    let train = bench.read_split("train").unwrap();
    let test = bench.read_split("test").unwrap();
    assert!(
        !train.is_empty() && !test.is_empty(),
        "{} train, {} test pairs",
        train.len(),
        test.len()
    );
    let mut overlaps: Vec<f64> = train.iter().chain(&test).map(|e| e.overlap).collect();
    overlaps.sort_by(f64::total_cmp);
    eprintln!(
        "{} train / {} test pairs; overlap min {:.3} median {:.3} max {:.3}",
        train.len(),
        test.len(),
        overlaps[0],
        overlaps[overlaps.len() / 2],
        overlaps[overlaps.len() - 1]
    );
    assert!(
        overlaps[0] >= 0.5,
        "7-Scenes keeps pairs with overlap >= 0.5"
    );

    // Ground truth of the best pair.
    let best = train
        .iter()
        .chain(&test)
        .max_by(|a, b| a.overlap.total_cmp(&b.overlap))
        .unwrap();
    let sample = bench.load(best).unwrap();
    let pyramid =
        GraphPyramid::build(&sample.cloud, &PyramidConfig::matr(BENCH_NEIGHBOUR_LIMITS)).unwrap();
    let truth = gt::compute(
        &sample.depth,
        &sample.intrinsics,
        &pyramid.points[0],
        &pyramid.points[3],
        &best.cloud_to_image,
        &GtConfig::default(),
    )
    .unwrap();
    let positives = truth
        .patch_pairs
        .image_overlaps
        .iter()
        .zip(&truth.patch_pairs.point_overlaps)
        .filter(|(a, b)| a.min(**b) > 0.3)
        .count();
    eprintln!(
        "best pair (overlap {:.3}): {} pixel-point pairs, {} patch pairs, {positives} with overlap > 0.3",
        best.overlap,
        truth.pairs.len(),
        truth.patch_pairs.len()
    );
    assert!(
        truth.pairs.len() > 500,
        "{} pixel-point pairs",
        truth.pairs.len()
    );
    assert!(positives > 10, "{positives} positive patch pairs");
}

/// `--shared-tour` reaches the trajectories: the same seed gives other camera paths than the
/// default roaming walks, and every walk's frames are written.
#[test]
fn shared_tour_walks_are_other_paths_than_roaming_ones() {
    let dir = tempfile::tempdir().unwrap();
    let render = |name: &str, extra: &[&str]| {
        let out = dir.path().join(name);
        let mut args = vec![
            "synth",
            "--out",
            out.to_str().unwrap(),
            "--scenes",
            "1",
            "--frames",
            "6",
            "--sequences",
            "3",
            "--seed",
            "1000",
            "--clean",
        ];
        args.extend_from_slice(extra);
        common::ok(&common::glass(&args));
        out.join("synth-000")
    };
    let (roaming, tour) = (render("roaming", &[]), render("tour", &["--shared-tour"]));
    for seq in ["seq-01", "seq-02", "seq-03"] {
        let pose = |room: &std::path::Path, frame: u32| {
            std::fs::read_to_string(room.join(seq).join(format!("frame-{frame:06}.pose.txt")))
                .unwrap()
        };
        assert!((0..2).all(|f| !pose(&tour, f).is_empty()), "{seq}");
        assert_ne!(pose(&roaming, 0), pose(&tour, 0), "{seq}");
    }
}

/// `--variety wide --width 320 --height 240` reaches the renderer, and `glass prepare 7scenes`
/// reads what it writes: the room's own camera (fx = fy in 480-640 px at 640x480, so 240-320
/// at 320x240), 320x240 images, train and test pairs.
#[test]
fn a_wide_variety_render_at_320x240_prepares_into_pairs() {
    let dir = tempfile::tempdir().unwrap();
    let (raw, prepared) = (dir.path().join("raw"), dir.path().join("prepared"));
    let (raw_s, out_s) = (raw.to_str().unwrap(), prepared.to_str().unwrap());
    common::ok(&common::glass(&[
        "synth",
        "--out",
        raw_s,
        "--scenes",
        "1",
        "--frames",
        "100",
        "--sequences",
        "2",
        "--seed",
        "5000",
        "--variety",
        "wide",
        "--width",
        "320",
        "--height",
        "240",
    ]));
    let settings = std::fs::read_to_string(raw.join("synth.txt")).unwrap();
    assert!(settings.contains("variety: wide"), "{settings}");
    let k = glass_geometry::Intrinsics::read(raw.join("synth-000/camera-intrinsics.txt")).unwrap();
    assert!(k.fx == k.fy && (240.0..320.0).contains(&k.fx), "{k:?}");
    common::ok(&common::glass(&[
        "prepare",
        "7scenes",
        "--raw",
        raw_s,
        "--out",
        out_s,
        "--pixel-stride",
        "2",
    ]));
    let bench = MatrBenchmark::open(&prepared).unwrap();
    let (train, test) = (
        bench.read_split("train").unwrap(),
        bench.read_split("test").unwrap(),
    );
    assert!(
        !train.is_empty() && !test.is_empty(),
        "{} train, {} test pairs",
        train.len(),
        test.len()
    );
    let sample = bench.load(&train[0]).unwrap();
    assert_eq!(sample.intrinsics, k);
    assert_eq!((sample.image.width(), sample.image.height()), (320, 240));
}
