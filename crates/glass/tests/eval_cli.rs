//! `glass eval` through the binary on a tiny synthetic benchmark (1 room, 3 walks of 40 frames,
//! prepared with `glass prepare 7scenes`) with random tiny-glass weights: the per-scene table,
//! the JSON and CSV reports, the correspondence dumps, and bad input.

mod common;

use common::{glass, ok, random_weights, tiny_benchmark};

#[test]
fn eval_prints_the_tables_and_writes_the_reports() {
    let dir = tempfile::tempdir().unwrap();
    let data = tiny_benchmark(dir.path(), 150, 3, 21);
    let data = data.to_str().unwrap().to_string();
    let weights = dir.path().join("tiny.safetensors");
    random_weights(&weights, "tiny-glass", 3);
    let json = dir.path().join("report.json");
    let csv = dir.path().join("report.csv");
    let pairs_csv = dir.path().join("pairs.csv");
    let dump = dir.path().join("matches");
    let stdout = ok(&glass(&[
        "eval",
        "--weights",
        weights.to_str().unwrap(),
        "--data",
        &data,
        "--split",
        "test",
        "--max-pairs",
        "2",
        "--json",
        json.to_str().unwrap(),
        "--csv",
        csv.to_str().unwrap(),
        "--pairs-csv",
        pairs_csv.to_str().unwrap(),
        "--dump-correspondences",
        dump.to_str().unwrap(),
        "--oracle",
    ]));
    eprintln!("{stdout}");
    assert!(stdout.contains("synth-000"), "{stdout}");
    assert!(stdout.contains("IR") && stdout.contains("RR"), "{stdout}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(report.is_object());
    // The identity pose's errors are those of the ground-truth transforms themselves (no
    // augmentation in eval): their median over the 2 pairs.
    assert!(stdout.contains("The identity pose"), "{stdout}");
    // The oracle: the ground-truth pairs through PnP-RANSAC register (nearly) every pair, with
    // every correspondence an inlier by construction.
    assert!(stdout.contains("The oracle"), "{stdout}");
    let oracle = &report["oracle"];
    assert!(
        oracle["registration_recall"].as_f64().unwrap() >= 0.5,
        "{oracle}"
    );
    assert!(oracle["inlier_ratio"].as_f64().unwrap() > 0.9, "{oracle}");
    assert!(oracle["pir_gt_membership"].is_null(), "{oracle}");
    let identity = &report["identity_pose"];
    assert_eq!(identity["pairs"], 2, "{identity}");
    let bench = glass_data::matr::MatrBenchmark::open(std::path::Path::new(&data)).unwrap();
    let truth = bench.read_split("test").unwrap();
    let none = glass_geometry::Se3::identity();
    let half_sum = |f: &dyn Fn(&glass_geometry::Se3) -> f64| {
        (f(&truth[0].cloud_to_image) + f(&truth[1].cloud_to_image)) / 2.0
    };
    let rre = half_sum(&|t| glass_geometry::metrics::relative_rotation_error_deg(t, &none));
    let rte = half_sum(&|t| glass_geometry::metrics::relative_translation_error_m(t, &none));
    let got = |k: &str| identity[k].as_f64().unwrap();
    assert!(
        (got("rre_median_deg") - rre).abs() < 1e-6,
        "{identity} vs {rre}"
    );
    assert!(
        (got("rte_median_m") - rte).abs() < 1e-6,
        "{identity} vs {rte}"
    );
    assert!(
        rre > 0.0 && rte > 0.0,
        "the test pairs are not at the identity"
    );
    assert!(std::fs::read_to_string(&csv).unwrap().lines().count() >= 2);
    let dumps = std::fs::read_dir(&dump).unwrap().count();
    assert_eq!(dumps, 4, "one correspondence file and one picture per pair");
    assert!(dump.join("pair_00001.png").is_file());
    let first = std::fs::read_to_string(dump.join("pair_00000.csv")).unwrap();
    assert!(first.starts_with("u,v,x_m,y_m,z_m,score,pnp_inlier"));
    // One row per pair: its files as the split names them, and as many matches as its dump.
    let rows = std::fs::read_to_string(&pairs_csv).unwrap();
    let rows: Vec<Vec<&str>> = rows.lines().map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 3, "a header and 2 pairs: {rows:?}");
    assert_eq!(rows[0][..3], ["scene", "image_file", "cloud_file"]);
    check_pose_column(&rows, &truth);
    let dumped = first.lines().count() - 1;
    assert_eq!(
        rows[1][5].parse::<usize>().unwrap(),
        dumped,
        "{:?}",
        rows[1]
    );
    let inliers: usize = rows[1][6].parse().unwrap();
    assert!(inliers <= dumped, "{:?}", rows[1]);

    // The bundled model gives poses (wrong ones in this new room, but poses): the pose
    // column carries them.
    let bundled = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("assets")
        .join("demo-tiny-glass.safetensors");
    let bundled_csv = dir.path().join("pairs-bundled.csv");
    ok(&glass(&[
        "eval",
        "--weights",
        bundled.to_str().unwrap(),
        "--data",
        &data,
        "--split",
        "test",
        "--max-pairs",
        "2",
        "--pairs-csv",
        bundled_csv.to_str().unwrap(),
    ]));
    let text = std::fs::read_to_string(&bundled_csv).unwrap();
    let rows: Vec<Vec<&str>> = text.lines().map(|l| l.split(',').collect()).collect();
    assert!(check_pose_column(&rows, &truth) >= 1, "{rows:?}");

    // Several splits at once: `all` is train, val and test in that order.
    let all = ok(&glass(&[
        "eval",
        "--weights",
        weights.to_str().unwrap(),
        "--data",
        &data,
        "--split",
        "all",
        "--max-pairs",
        "3",
    ]));
    assert!(all.starts_with("3 pairs of split all"), "{all}");

    // More coarse patch pairs than the weights' config keeps: never fewer correspondences.
    let eval_with = |extra: &[&str]| {
        let mut args = vec![
            "eval",
            "--weights",
            weights.to_str().unwrap(),
            "--data",
            &data,
        ];
        args.extend_from_slice(extra);
        glass(&args)
    };
    let dump_more = dir.path().join("matches-more");
    ok(&eval_with(&[
        "--split",
        "test",
        "--max-pairs",
        "1",
        "--coarse-correspondences",
        "128",
        "--dump-correspondences",
        dump_more.to_str().unwrap(),
    ]));
    let rows = |d: &std::path::Path| {
        std::fs::read_to_string(d.join("pair_00000.csv"))
            .unwrap()
            .lines()
            .count()
    };
    assert!(
        rows(&dump_more) >= rows(&dump),
        "{} rows with 128 coarse pairs, {} with the config's 32",
        rows(&dump_more),
        rows(&dump)
    );
    let zero = eval_with(&["--coarse-correspondences", "0"]);
    assert_eq!(zero.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&zero.stderr).contains("--coarse-correspondences 0"));

    // Fine matching at pixel stride 1: the config's stride 2 offers only even pixels of the
    // 8x8 patches, stride 1 all of them; 3 does not divide a patch.
    let parities = |d: &std::path::Path| -> Vec<bool> {
        std::fs::read_to_string(d.join("pair_00000.csv"))
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| {
                let mut f = l.split(',').map(|x| x.parse::<i64>().unwrap());
                (f.next().unwrap() % 2 == 1) || (f.next().unwrap() % 2 == 1)
            })
            .collect()
    };
    assert!(
        !parities(&dump).iter().any(|&odd| odd),
        "stride 2 matched an odd pixel"
    );
    let dump_s1 = dir.path().join("matches-stride1");
    ok(&eval_with(&[
        "--split",
        "test",
        "--max-pairs",
        "1",
        "--patch-stride",
        "1",
        "--dump-correspondences",
        dump_s1.to_str().unwrap(),
    ]));
    assert!(
        parities(&dump_s1).iter().any(|&odd| odd),
        "stride 1 matched no odd pixel"
    );
    let three = eval_with(&["--patch-stride", "3"]);
    assert_eq!(three.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&three.stderr).contains("--patch-stride 3"));

    // Pose-guided re-matching runs (its pairing: the unit test in glass-train's guided.rs);
    // bad settings are bad input.
    let guided_csv = dir.path().join("guided.csv");
    ok(&eval_with(&[
        "--split",
        "test",
        "--max-pairs",
        "2",
        "--guided-rounds",
        "2",
        "--guided-score-threshold",
        "0.5",
        "--pairs-csv",
        guided_csv.to_str().unwrap(),
    ]));
    assert_eq!(
        std::fs::read_to_string(&guided_csv)
            .unwrap()
            .lines()
            .count(),
        3
    );
    for (flag, value) in [
        ("--guided-radius-px", "0"),
        ("--guided-score-threshold", "1.5"),
    ] {
        let bad = eval_with(&["--max-pairs", "1", flag, value]);
        assert_eq!(bad.status.code(), Some(2), "{flag} {value}");
        assert!(
            String::from_utf8_lossy(&bad.stderr).contains(flag),
            "{flag}"
        );
    }

    // A second pass from the first pose runs and reports the same pairs; 0 passes is bad input.
    let passes_csv = dir.path().join("passes.csv");
    ok(&eval_with(&[
        "--split",
        "test",
        "--max-pairs",
        "2",
        "--passes",
        "2",
        "--pairs-csv",
        passes_csv.to_str().unwrap(),
    ]));
    assert_eq!(
        std::fs::read_to_string(&passes_csv)
            .unwrap()
            .lines()
            .count(),
        3
    );
    let bad = eval_with(&["--max-pairs", "1", "--passes", "0"]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--passes"));

    // The modality figure of the first test pair.
    let picture = dir.path().join("features.png");
    let viz = ok(&glass(&[
        "viz",
        "features",
        "--weights",
        weights.to_str().unwrap(),
        "--data",
        &data,
        "--out",
        picture.to_str().unwrap(),
    ]));
    assert!(viz.contains("MMD^2") && picture.is_file(), "{viz}");

    // Bad input: exit code 2 and one line naming the problem.
    let w = weights.to_str().unwrap();
    let no_gpu = glass(&[
        "eval",
        "--weights",
        w,
        "--data",
        &data,
        "--device",
        "cuda:7",
    ]);
    assert_eq!(no_gpu.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&no_gpu.stderr).contains("--device cuda:7"));
    let bad_device = glass(&["eval", "--weights", w, "--data", &data, "--device", "tpu"]);
    assert_eq!(bad_device.status.code(), Some(2));
    let no_pair = glass(&[
        "viz",
        "features",
        "--weights",
        w,
        "--data",
        &data,
        "--pair",
        "999",
    ]);
    assert_eq!(no_pair.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&no_pair.stderr).contains("--pair 999"));
    let missing = glass(&[
        "eval",
        "--weights",
        "/nonexistent.safetensors",
        "--data",
        &data,
    ]);
    assert_eq!(missing.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&missing.stderr).contains("/nonexistent.safetensors"));
    let no_split = glass(&[
        "eval",
        "--weights",
        weights.to_str().unwrap(),
        "--data",
        &data,
        "--split",
        "nope",
    ]);
    assert_eq!(
        no_split.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&no_split.stderr)
    );
}

/// Checks the `--pairs-csv` rows (header first) against the split's truth: 12 columns, the
/// pose column `[R | t]` row-major whose rotation and translation errors against the truth are
/// the row's RRE and RTE, empty exactly where no pose was estimated, then the 8 signal columns
/// (empty likewise) and the success probability (empty for weights without a calibration, as
/// the random ones; the bundled weights carry one).
/// Returns the rows with a pose.
fn check_pose_column(rows: &[Vec<&str>], truth: &[glass_data::matr::MatrPair]) -> usize {
    let mut posed = 0;
    assert_eq!(rows[0].len(), 21);
    assert_eq!(rows[0][11], "cloud_to_camera");
    assert_eq!(rows[0][12], "signal_inliers");
    assert_eq!(rows[0][20], "success_probability");
    for (row, pair) in rows[1..].iter().zip(truth) {
        assert_eq!(row.len(), 21, "{row:?}");
        assert!(
            row[20].is_empty() || (0.0..=1.0).contains(&row[20].parse::<f64>().unwrap()),
            "{row:?}"
        );
        assert_eq!(row[12].is_empty(), row[11].is_empty(), "{row:?}");
        assert_eq!(row[1], pair.image_file);
        assert_eq!(row[2], pair.cloud_file);
        if row[11].is_empty() {
            assert!(row[9].is_empty(), "no pose, no errors: {row:?}");
            continue;
        }
        posed += 1;
        assert_eq!(row[11].split(' ').count(), 12, "{row:?}");
        let pose = glass_geometry::Se3::parse_matrix_text(&format!("{} 0 0 0 1", row[11])).unwrap();
        let rre = glass_geometry::metrics::relative_rotation_error_deg(&pair.cloud_to_image, &pose);
        let rte =
            glass_geometry::metrics::relative_translation_error_m(&pair.cloud_to_image, &pose);
        assert!(
            (rre - row[9].parse::<f64>().unwrap()).abs() < 1e-3,
            "{rre} {row:?}"
        );
        assert!(
            (rte - row[10].parse::<f64>().unwrap()).abs() < 1e-4,
            "{rte} {row:?}"
        );
    }
    posed
}
