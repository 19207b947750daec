//! `glass register` through the binary on a synthetic frame and fragment (random tiny-glass
//! weights, so the pose itself means nothing here): the report or the "no pose" failure, the
//! pictures, and inputs that do not fit together.

use std::path::Path;

mod common;

use common::{glass, random_weights, stderr, tiny_benchmark};

fn write(path: &Path, text: &str) -> String {
    std::fs::write(path, text).unwrap();
    path.to_str().unwrap().to_string()
}

#[test]
fn register_reports_a_pose_or_a_clear_failure_and_rejects_misfits() {
    let dir = tempfile::tempdir().unwrap();
    let prepared = tiny_benchmark(dir.path(), 60, 1, 31);
    let seq = prepared.join("data/synth-000/seq-01");
    let image = seq.join("color_001.png");
    let cloud = seq.join("cloud_000.npy");
    let (image, cloud) = (image.to_str().unwrap(), cloud.to_str().unwrap());
    let k = write(&dir.path().join("k.txt"), "585 585 320 240\n");
    let weights = random_weights(&dir.path().join("tiny.safetensors"), "tiny-glass", 5);
    let weights = weights.as_str();
    let out_dir = dir.path().join("pictures");
    let base = |k: &str, cloud: &str| {
        vec![
            "register".to_string(),
            "--image".into(),
            image.into(),
            "--cloud".into(),
            cloud.into(),
            "--intrinsics".into(),
            k.into(),
            "--weights".into(),
            weights.into(),
            "--out".into(),
            out_dir.to_str().unwrap().into(),
            "--json".into(),
        ]
    };
    let args = base(&k, cloud);
    let out = glass(&args.iter().map(String::as_str).collect::<Vec<_>>());
    match out.status.code() {
        Some(0) => {
            let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
            assert_eq!(v["cloud_to_camera"].as_array().unwrap().len(), 4);
            assert!(v["inliers"].as_u64().unwrap() >= 4);
            assert!(
                out_dir.join("matches.png").is_file() && out_dir.join("projection.png").is_file()
            );
        }
        Some(1) => assert!(stderr(&out).contains("no pose"), "{}", stderr(&out)),
        other => panic!("exit {other:?}: {}", stderr(&out)),
    }

    // The lens option: the query brought to another focal length registers the same way
    // (a pose or a clear failure); one that needs more than a 4x zoom is bad input.
    let mut args = base(&k, cloud);
    args.extend(["--lens-focal-px".to_string(), "130".into()]);
    let out = glass(&args.iter().map(String::as_str).collect::<Vec<_>>());
    match out.status.code() {
        Some(0) => assert!(out_dir.join("matches.png").is_file()),
        Some(1) => assert!(stderr(&out).contains("no pose"), "{}", stderr(&out)),
        other => panic!("exit {other:?}: {}", stderr(&out)),
    }
    let mut args = base(&k, cloud);
    args.extend(["--lens-focal-px".to_string(), "5000".into()]);
    let out = glass(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("--lens-focal-px") && stderr(&out).contains("zoom"));

    // Inputs that do not fit together: exit 2, one line naming the file.
    let wrong_k = write(&dir.path().join("k_wrong.txt"), "585 585 1320 240\n");
    let args = base(&wrong_k, cloud);
    let out = glass(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("k_wrong.txt") && stderr(&out).contains("principal point"));
    let tiny_cloud = write(&dir.path().join("tiny.xyz"), "0 0 1\n0.1 0 1\n0 0.1 1\n");
    let args = base(&k, &tiny_cloud);
    let out = glass(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("tiny.xyz") && stderr(&out).contains("at least"));
    let zero_f = write(&dir.path().join("k_zero.txt"), "0 585 320 240\n");
    let args = base(&zero_f, cloud);
    let out = glass(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    // The memory guard: a limit far below the point backbone's estimate is bad input that
    // names the limit and how to raise it, before anything big is allocated.
    let args = base(&k, cloud);
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_glass"))
        .args(&args)
        .env("GLASS_MAX_MEMORY_GB", "0.001")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("GLASS_MAX_MEMORY_GB") && stderr(&out).contains("GB"));
    let args = base(&k, "/nonexistent.ply");
    let out = glass(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("/nonexistent.ply"));
}

/// `--guess` moves the cloud into the guessed camera frame and composes the answer with it:
/// the identity guess changes nothing (bit for bit), and a second pass (`--passes 2`) is a
/// registration from the first pass's pose as a guess.
#[test]
fn register_from_a_guess_composes_the_pose_with_it() {
    let dir = tempfile::tempdir().unwrap();
    let prepared = tiny_benchmark(dir.path(), 60, 1, 31);
    let seq = prepared.join("data/synth-000/seq-01");
    let image = seq.join("color_001.png");
    let cloud = seq.join("cloud_000.npy");
    let k = write(&dir.path().join("k.txt"), "585 585 320 240\n");
    let weights = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/assets/demo-tiny-glass.safetensors"
    );
    let out_dir = dir.path().join("pictures");
    let run = |extra: &[&str]| {
        let mut args = vec![
            "register",
            "--image",
            image.to_str().unwrap(),
            "--cloud",
            cloud.to_str().unwrap(),
            "--intrinsics",
            &k,
            "--weights",
            weights,
            "--out",
            out_dir.to_str().unwrap(),
            "--json",
            "--threads",
            "1",
            // Loose enough that every pass finds a pose (these weights never saw this room).
            "--pnp-threshold-px",
            "30",
        ];
        args.extend_from_slice(extra);
        glass(&args)
    };
    let pose_of = |out: &std::process::Output| -> Vec<f64> {
        assert_eq!(out.status.code(), Some(0), "{}", stderr(out));
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        v["cloud_to_camera"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|row| row.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()))
            .collect()
    };
    let plain = pose_of(&run(&[]));
    let identity = write(
        &dir.path().join("identity.txt"),
        "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n",
    );
    assert_eq!(pose_of(&run(&["--guess", &identity])), plain);

    let text: String = plain
        .chunks(4)
        .map(|row| format!("{} {} {} {}\n", row[0], row[1], row[2], row[3]))
        .collect();
    let first_pose = write(&dir.path().join("first.txt"), &text);
    let twice = pose_of(&run(&["--passes", "2"]));
    let from_first = run(&["--guess", &first_pose]);
    eprintln!(
        "first pose {plain:?}; from it: exit {:?}; two passes {twice:?}",
        from_first.status.code()
    );
    let from_first = pose_of(&from_first);
    for (a, b) in twice.iter().zip(&from_first) {
        assert!(
            (a - b).abs() < 1e-3,
            "--passes 2 {twice:?} against --guess {from_first:?}"
        );
    }
    assert_ne!(twice, plain, "the second pass matched again");

    // A guess that is not a 4x4 matrix, or no file: exit 2 naming it.
    let short = write(&dir.path().join("short.txt"), "1 0 0 0\n0 1 0 0\n0 0 1 0\n");
    let out = run(&["--guess", &short]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("--guess") && stderr(&out).contains("short.txt"));
    let out = run(&["--guess", "/nonexistent-guess.txt"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("/nonexistent-guess.txt"));
    let out = run(&["--passes", "0"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
}

/// Height of the caption band under every picture (`pictures::CAPTION_PX`): a 640x480 query
/// gives 1280x544 matches (query beside the rendering) and 640x544 projection pictures.
const CAPTION_PX: u32 = 64;

/// What register writes for a user to take further: the pose as 4x4 text that reads back to
/// the JSON's, every correspondence as CSV in the query's own pixels (the network's 128x96
/// mapped back: inliers reproject within the PnP threshold, 30 network px = 150 px here), the
/// input cloud moved by the pose as a PLY, and the pictures at the query's resolution; with
/// `--lens-focal-px` too (a zoomed network image mapped back through its window).
#[test]
fn register_writes_the_pose_the_correspondences_and_the_moved_cloud() {
    let dir = tempfile::tempdir().unwrap();
    let prepared = tiny_benchmark(dir.path(), 60, 1, 31);
    let seq = prepared.join("data/synth-000/seq-01");
    let image = seq.join("color_001.png");
    let cloud = seq.join("cloud_000.npy");
    let k = write(&dir.path().join("k.txt"), "585 585 320 240\n");
    let weights = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/assets/demo-tiny-glass.safetensors"
    );
    let intrinsics = glass_geometry::Intrinsics::new(585.0, 585.0, 320.0, 240.0).unwrap();
    let input_cloud = glass_data::formats::read_cloud(&cloud).unwrap();
    for (name, extra) in [("plain", vec![]), ("lens", vec!["--lens-focal-px", "125"])] {
        let out_dir = dir.path().join(name);
        let mut args = vec![
            "register",
            "--image",
            image.to_str().unwrap(),
            "--cloud",
            cloud.to_str().unwrap(),
            "--intrinsics",
            &k,
            "--weights",
            weights,
            "--out",
            out_dir.to_str().unwrap(),
            "--json",
            "--threads",
            "1",
            "--pnp-threshold-px",
            "30",
        ];
        args.extend(extra);
        let out = glass(&args);
        assert_eq!(out.status.code(), Some(0), "{name}: {}", stderr(&out));
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let files = &v["files"];
        let file = |key: &str| std::path::PathBuf::from(files[key].as_str().unwrap());
        let json_pose: Vec<f64> = v["cloud_to_camera"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|row| row.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()))
            .collect();

        // The pose file: what --guess reads, equal to the JSON's pose.
        assert_eq!(file("cloud_to_camera"), out_dir.join("cloud_to_camera.txt"));
        let pose = glass_geometry::Se3::read_matrix_file(file("cloud_to_camera")).unwrap();
        let m = pose.matrix();
        for (i, x) in json_pose.iter().enumerate() {
            assert!(
                (m[(i / 4, i % 4)] - x).abs() < 1e-9,
                "{name}: {m} vs {json_pose:?}"
            );
        }

        // The correspondences: a header and one row per correspondence of the JSON, the
        // inlier count its inliers; pixels in the 640x480 image, inliers where the pose
        // projects their points.
        let csv = std::fs::read_to_string(file("correspondences")).unwrap();
        let mut lines = csv.lines();
        assert_eq!(lines.next(), Some("u_px,v_px,x_m,y_m,z_m,score,pnp_inlier"));
        let rows: Vec<Vec<f64>> = lines
            .map(|l| l.split(',').map(|x| x.parse::<f64>().unwrap()).collect())
            .collect();
        assert_eq!(rows.len() as u64, v["correspondences"].as_u64().unwrap());
        assert!(rows.iter().all(|r| r.len() == 7));
        let inliers: Vec<&Vec<f64>> = rows.iter().filter(|r| r[6] == 1.0).collect();
        assert_eq!(inliers.len() as u64, v["inliers"].as_u64().unwrap());
        assert!(rows
            .iter()
            .all(|r| (-0.5..639.5).contains(&r[0]) && (-0.5..479.5).contains(&r[1])));
        assert!(
            rows.iter().any(|r| r[0] > 200.0),
            "{name}: pixels in the query's 640 px, not the network's 128"
        );
        for r in &inliers {
            let pc = pose.apply([r[2], r[3], r[4]]);
            let q = intrinsics.project(pc, 1e-6).unwrap();
            let error_px = (q.u - r[0]).hypot(q.v - r[1]);
            assert!(
                error_px <= 150.0 + 1e-3,
                "{name}: inlier {r:?} {error_px} px off"
            );
        }

        // The moved cloud: every input point, moved by the pose.
        let moved = glass_data::formats::ply::read_ply(file("cloud_in_camera")).unwrap();
        assert_eq!(moved.len(), input_cloud.len());
        for (p, q) in input_cloud.iter().zip(&moved) {
            let e = pose.apply([p[0] as f64, p[1] as f64, p[2] as f64]);
            for a in 0..3 {
                assert!((e[a] - q[a] as f64).abs() < 1e-5, "{name}: {p:?} -> {q:?}");
            }
        }

        // The pictures at the query's resolution.
        let size = |key: &str| image::image_dimensions(file(key)).unwrap();
        assert_eq!(size("matches_png"), (2 * 640, 480 + CAPTION_PX));
        assert_eq!(size("projection_png"), (640, 480 + CAPTION_PX));
    }
}
