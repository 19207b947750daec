//! `glass prepare 7scenes` through the built binary, on the real Red Kitchen frames 0-99
//! arranged as a one-sequence 7-Scenes tree (symlinks). Fused with `--pixel-stride 4` to keep
//! the test within a few seconds (see crates/glass-data/tests/prepare_real.rs).

use std::path::Path;
use std::process::{Command, Output};

use glass_data::matr::MatrBenchmark;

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
    std::fs::write(root.join("redkitchen/TrainSplit.txt"), "sequence1\n").unwrap();
    std::fs::write(root.join("redkitchen/TestSplit.txt"), "").unwrap();
}

fn glass(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_glass"))
        .args(args)
        .output()
        .expect("the glass binary runs")
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

#[test]
fn prepare_7scenes_on_real_frames_through_the_binary() {
    let dir = tempfile::tempdir().unwrap();
    let raw = dir.path().join("raw");
    let out = dir.path().join("out");
    arrange_tree(&raw);
    let (raw_s, out_s) = (raw.to_str().unwrap(), out.to_str().unwrap());
    let base = [
        "prepare",
        "7scenes",
        "--raw",
        raw_s,
        "--out",
        out_s,
        "--pixel-stride",
        "4",
    ];

    let first = glass(&base);
    let stdout = text(&first.stdout);
    assert!(first.status.success(), "{stdout}\n{}", text(&first.stderr));
    assert!(
        stdout.contains("4 fragments fused") && stdout.contains("redkitchen"),
        "{stdout}"
    );
    eprintln!("{stdout}");

    let bench = MatrBenchmark::open(&out).unwrap();
    let train = bench.read_split("train").unwrap();
    let pair = train
        .iter()
        .find(|e| {
            e.image_file == "redkitchen/seq-01/color_002.jpg"
                && e.cloud_file == "redkitchen/seq-01/cloud_000.npy"
        })
        .expect("fragment 0-24 x image 50 passes the 0.5 threshold");
    eprintln!(
        "binary: fragment 0-24 x image 50 overlap {:.3}; {} train pairs",
        pair.overlap,
        train.len()
    );
    assert!((0.6..=0.9).contains(&pair.overlap), "{}", pair.overlap);

    // The same command again resumes.
    let again = glass(&base);
    assert!(again.status.success(), "{}", text(&again.stderr));
    assert!(text(&again.stdout).contains("4 fragments kept from the earlier run"));

    // Other settings: bad input (exit 2) that names --force; with --force it runs.
    let mut other = base.to_vec();
    other.extend(["--voxel-m", "0.05"]);
    let refused = glass(&other);
    assert_eq!(refused.status.code(), Some(2));
    let stderr = text(&refused.stderr);
    assert!(
        stderr.contains("voxel_m: 0.025 -> 0.05") && stderr.contains("--force"),
        "{stderr}"
    );
    other.push("--force");
    let forced = glass(&other);
    assert!(forced.status.success(), "{}", text(&forced.stderr));
}

#[test]
fn prepare_refuses_bad_input_with_exit_code_2() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let out_s = out.to_str().unwrap();
    let missing = dir.path().join("no-such-raw");
    let r = glass(&[
        "prepare",
        "rgbdv2",
        "--raw",
        missing.to_str().unwrap(),
        "--out",
        out_s,
    ]);
    assert_eq!(r.status.code(), Some(2));
    let stderr = text(&r.stderr);
    assert!(stderr.contains("not an RGB-D Scenes v2 folder"), "{stderr}");
    // A non-empty folder that this tool did not write is left alone.
    let raw = dir.path().join("raw");
    arrange_tree(&raw);
    let raw_s = raw.to_str().unwrap();
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("keep.txt"), "mine").unwrap();
    let r = glass(&["prepare", "7scenes", "--raw", raw_s, "--out", out_s]);
    assert_eq!(r.status.code(), Some(2));
    let stderr = text(&r.stderr);
    assert!(
        stderr.contains("refusing to overwrite") && stderr.contains("--force"),
        "{stderr}"
    );
    assert_eq!(
        std::fs::read_to_string(out.join("keep.txt")).unwrap(),
        "mine"
    );
    let r = glass(&[
        "prepare",
        "7scenes",
        "--raw",
        raw_s,
        "--out",
        out_s,
        "--min-overlap",
        "2",
    ]);
    assert_eq!(r.status.code(), Some(2), "{}", text(&r.stderr));
}
