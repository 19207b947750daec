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
