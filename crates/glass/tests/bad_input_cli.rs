//! The bad-input matrix of the `glass` binary: for every command, files that are missing, a
//! folder where a file is expected (and a file where a folder is), truncated or corrupt
//! images, depth that is 8-bit or of the wrong size, clouds with NaN or no points, intrinsics
//! that cannot be right, checkpoints that do not fit their config, config files with unknown
//! keys. Each case must exit with code 2 (bad input) or 1 (the work ran but failed) with one
//! `error:` line that names the file and the problem, never panic, and leave no output behind.
//!
//! Tests run as root, so `chmod 000` does not make a file unreadable: the "unreadable" cases
//! are a folder given as a file and a file given as a folder.

use std::path::{Path, PathBuf};

mod common;

use common::{assert_fails, assert_no_output, files_under, glass, ok, random_weights, stderr};
use image::{ImageBuffer, Luma, RgbImage};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Copies a folder tree.
fn copy_tree(from: &Path, to: &Path) {
    for rel in files_under(from) {
        let target = to.join(&rel);
        std::fs::create_dir_all(target.parent().unwrap()).unwrap();
        std::fs::copy(from.join(&rel), target).unwrap();
    }
}

/// The first half of a file's bytes.
fn truncate(path: &Path) {
    let bytes = std::fs::read(path).unwrap();
    std::fs::write(path, &bytes[..bytes.len() / 2]).unwrap();
}

/// 4 KiB of seeded random bytes.
fn garbage(path: &Path) {
    let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
    let bytes: Vec<u8> = (0..4096)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x as u8
        })
        .collect();
    std::fs::write(path, bytes).unwrap();
}

fn write_depth16(path: &Path, w: u32, h: u32, mm: u16) {
    ImageBuffer::<Luma<u16>, Vec<u16>>::from_pixel(w, h, Luma([mm]))
        .save(path)
        .unwrap();
}

fn write_depth8(path: &Path, w: u32, h: u32) {
    ImageBuffer::<Luma<u8>, Vec<u8>>::from_pixel(w, h, Luma([100]))
        .save(path)
        .unwrap();
}

fn write_text(path: &Path, text: &str) -> String {
    std::fs::write(path, text).unwrap();
    s(path).to_string()
}

/// A raw synthetic room (`glass synth --clean`) in `dir/raw`.
fn raw_room(dir: &Path, frames: u32, sequences: u32) -> PathBuf {
    let raw = dir.join("raw");
    ok(&glass(&[
        "synth",
        "--out",
        s(&raw),
        "--scenes",
        "1",
        "--frames",
        &frames.to_string(),
        "--sequences",
        &sequences.to_string(),
        "--seed",
        "5",
        "--clean",
    ]));
    raw
}

/// A checkpoint whose tensors are those of `tiny` but whose embedded config is `tiny-glass`'s.
fn mismatched_checkpoint(dir: &Path) -> String {
    use glass_model::checkpoint::{read_tensor_file, write_tensor_file, CONFIG_KEY};
    let tiny = dir.join("tiny-weights.safetensors");
    random_weights(&tiny, "tiny", 1);
    let mut file = read_tensor_file(&tiny).unwrap();
    let other = glass_model::MatrConfig::preset("tiny-glass").unwrap();
    file.metadata
        .insert(CONFIG_KEY.to_string(), other.to_toml_string());
    let path = dir.join("mismatched.safetensors");
    write_tensor_file(&path, &file.tensors, file.metadata).unwrap();
    s(&path).to_string()
}

/// Weights that are a folder, random bytes, and tensors that do not fit the embedded config,
/// each with the word its message must hold.
fn bad_weights(dir: &Path) -> Vec<(String, &'static str)> {
    let folder = dir.join("w-dir.safetensors");
    std::fs::create_dir_all(&folder).unwrap();
    let noise = dir.join("noise.safetensors");
    garbage(&noise);
    vec![
        (
            s(&dir.join("absent.safetensors")).to_string(),
            "no such file",
        ),
        (s(&folder).to_string(), "folder"),
        (s(&noise).to_string(), "noise.safetensors"),
        (mismatched_checkpoint(dir), "mismatched.safetensors"),
    ]
}

fn args<'a>(base: &'a [String], extra: &[&'a str]) -> Vec<&'a str> {
    let mut v: Vec<&str> = base.iter().map(String::as_str).collect();
    v.extend_from_slice(extra);
    v
}

#[test]
fn prepare_and_viz_gt_reject_bad_raw_frames() {
    let dir = tempfile::tempdir().unwrap();
    let raw = raw_room(dir.path(), 50, 2);
    let seq = Path::new("synth-000/seq-01");
    let case = |name: &str, break_it: &dyn Fn(&Path), needles: &[&str]| {
        let copy = dir.path().join(format!("raw-{name}"));
        copy_tree(&raw, &copy);
        break_it(&copy.join(seq));
        let out = dir.path().join(format!("prepared-{name}"));
        assert_fails(
            &[
                "prepare",
                "7scenes",
                "--raw",
                s(&copy),
                "--out",
                s(&out),
                "--pixel-stride",
                "4",
            ],
            2,
            needles,
        );
        assert_no_output(&out);
        // The same frames through viz gt (fragment 0-4, query 0).
        let picture = dir.path().join(format!("gt-{name}/gt.png"));
        assert_fails(
            &[
                "viz",
                "gt",
                "--frames",
                s(&copy.join(seq)),
                "--fragment",
                "0",
                "4",
                "--query",
                "0",
                "--out",
                s(&picture),
            ],
            2,
            needles,
        );
        assert_no_output(picture.parent().unwrap());
    };
    case(
        "cut-color",
        &|d| truncate(&d.join("frame-000000.color.png")),
        &["frame-000000.color.png"],
    );
    case(
        "noise-color",
        &|d| garbage(&d.join("frame-000000.color.png")),
        &["frame-000000.color.png", "image"],
    );
    case(
        "cut-depth",
        &|d| truncate(&d.join("frame-000000.depth.png")),
        &["frame-000000.depth.png"],
    );
    case(
        "depth8",
        &|d| write_depth8(&d.join("frame-000003.depth.png"), 640, 480),
        &["frame-000003.depth.png", "16-bit"],
    );
    case(
        "depth-size",
        &|d| write_depth16(&d.join("frame-000000.depth.png"), 320, 240, 2000),
        &["frame-000000.depth.png", "320x240"],
    );
    case(
        "depth-folder",
        &|d| {
            let p = d.join("frame-000002.depth.png");
            std::fs::remove_file(&p).unwrap();
            std::fs::create_dir(&p).unwrap();
        },
        &["frame-000002.depth.png"],
    );
    case(
        "nan-pose",
        &|d| {
            write_text(
                &d.join("frame-000001.pose.txt"),
                "nan 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n",
            );
        },
        &["frame-000001.pose.txt"],
    );
    case(
        "zero-focal",
        &|d| {
            write_text(
                &d.join("camera-intrinsics.txt"),
                "0 0 320\n0 585 240\n0 0 1\n",
            );
        },
        &["camera-intrinsics.txt", "focal"],
    );
    case(
        "outside-principal-point",
        &|d| {
            write_text(
                &d.join("camera-intrinsics.txt"),
                "585 0 1320\n0 585 240\n0 0 1\n",
            );
        },
        &["camera-intrinsics.txt", "principal point"],
    );

    // A depth file cut short after a valid header, in the middle of a block: found by the
    // fusion, after the earlier fragments were written. Exit 2 naming it; what is left are
    // complete files (no temporary ones), and the rerun after the fix resumes them.
    let cut = dir.path().join("raw-cut-depth-later");
    copy_tree(&raw, &cut);
    let later = cut.join("synth-000/seq-02/frame-000010.depth.png");
    let good = std::fs::read(&later).unwrap();
    truncate(&later);
    let out = dir.path().join("prepared-cut-depth-later");
    let prepare = [
        "prepare",
        "7scenes",
        "--raw",
        s(&cut),
        "--out",
        s(&out),
        "--pixel-stride",
        "4",
    ];
    assert_fails(&prepare, 2, &["frame-000010.depth.png"]);
    let left = files_under(&out);
    assert!(
        left.iter()
            .all(|f| !f.file_name().unwrap().to_string_lossy().starts_with('.')),
        "{left:?}"
    );
    std::fs::write(&later, good).unwrap();
    let rerun = ok(&glass(&prepare));
    assert!(rerun.contains("kept from the earlier run"), "{rerun}");

    // A query camera turned around: the fragment lies behind it (viz gt knows the pose).
    let turned = dir.path().join("raw-turned");
    copy_tree(&raw, &turned);
    let pose = turned.join(seq).join("frame-000010.pose.txt");
    let m = glass_data::io::read_pose(&pose).unwrap().matrix();
    // Rotate the camera half a turn about its own y axis: camera x and z flip.
    let mut text = String::new();
    for r in 0..4 {
        let row = [-m[(r, 0)], m[(r, 1)], -m[(r, 2)], m[(r, 3)]];
        let row = if r == 3 { [0.0, 0.0, 0.0, 1.0] } else { row };
        text += &format!("{} {} {} {}\n", row[0], row[1], row[2], row[3]);
    }
    write_text(&pose, &text);
    let picture = dir.path().join("gt-turned/gt.png");
    assert_fails(
        &[
            "viz",
            "gt",
            "--frames",
            s(&turned.join(seq)),
            "--fragment",
            "0",
            "4",
            "--query",
            "10",
            "--out",
            s(&picture),
        ],
        2,
        &["frame 10", "behind"],
    );
    assert_no_output(picture.parent().unwrap());

    // Missing and misplaced folders.
    let out = dir.path().join("prepared-none");
    let absent = dir.path().join("no-such-raw");
    for dataset in ["7scenes", "rgbdv2"] {
        assert_fails(
            &["prepare", dataset, "--raw", s(&absent), "--out", s(&out)],
            2,
            &["no-such-raw"],
        );
        assert_no_output(&out);
        let file = dir.path().join("raw-is-a-file");
        write_text(&file, "not a folder");
        assert_fails(
            &["prepare", dataset, "--raw", s(&file), "--out", s(&out)],
            2,
            &["raw-is-a-file", "folder"],
        );
        assert_no_output(&out);
    }
    // An RGB-D v2 root without its pose files.
    let v2 = dir.path().join("rgbdv2");
    std::fs::create_dir_all(v2.join("imgs/scene_01")).unwrap();
    std::fs::copy(
        raw.join(seq).join("frame-000000.color.png"),
        v2.join("imgs/scene_01/00000-color.png"),
    )
    .unwrap();
    std::fs::copy(
        raw.join(seq).join("frame-000000.depth.png"),
        v2.join("imgs/scene_01/00000-depth.png"),
    )
    .unwrap();
    assert_fails(
        &["prepare", "rgbdv2", "--raw", s(&v2), "--out", s(&out)],
        2,
        &["pc"],
    );
    assert_no_output(&out);
    let k = dir.path().join("k-zero.txt");
    write_text(&k, "0 585 320 240\n");
    assert_fails(
        &[
            "prepare",
            "7scenes",
            "--raw",
            s(&raw),
            "--out",
            s(&out),
            "--intrinsics",
            s(&k),
        ],
        2,
        &["k-zero.txt", "focal"],
    );
    assert_no_output(&out);
    let frames_file = dir.path().join("frames-file");
    write_text(&frames_file, "x");
    assert_fails(
        &[
            "viz",
            "gt",
            "--frames",
            s(&frames_file),
            "--out",
            s(&dir.path().join("gt.png")),
        ],
        2,
        &["frames-file"],
    );
    assert_fails(
        &[
            "viz",
            "gt",
            "--frames",
            s(&absent),
            "--out",
            s(&dir.path().join("gt.png")),
        ],
        2,
        &["no-such-raw"],
    );
    assert!(!dir.path().join("gt.png").exists());
}

#[test]
fn register_info_demo_and_convert_reject_bad_files() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let raw = raw_room(d, 25, 1);
    let frames = raw.join("synth-000/seq-01");
    let image = frames.join("frame-000000.color.png");
    // A cloud of the frame's depth, camera frame (register's pose is cloud -> camera).
    let folder = glass_data::frames::FrameFolder::open(&frames, None).unwrap();
    let depth = folder.read_depth(0).unwrap();
    let (points, _) = depth.back_project(&folder.intrinsics, 4);
    let cloud = d.join("cloud.xyz");
    let text: String = points
        .iter()
        .map(|p| format!("{} {} {}\n", p[0], p[1], p[2]))
        .collect();
    write_text(&cloud, &text);
    let k = write_text(&d.join("k.txt"), "585 585 320 240\n");
    let weights = random_weights(&d.join("tiny.safetensors"), "tiny", 3);
    let out = d.join("register-out");
    let base = |image: &str, cloud: &str, k: &str, weights: &str| -> Vec<String> {
        [
            "register",
            "--image",
            image,
            "--cloud",
            cloud,
            "--intrinsics",
            k,
            "--weights",
            weights,
            "--out",
            s(&out),
            "--threads",
            "1",
        ]
        .map(String::from)
        .to_vec()
    };
    let (image_s, cloud_s) = (s(&image).to_string(), s(&cloud).to_string());
    let register_fails = |a: Vec<String>, code: i32, needles: &[&str]| {
        assert_fails(&args(&a, &[]), code, needles);
        assert_no_output(&out);
    };

    // Images: missing, a folder, cut PNG and JPEG, random bytes.
    let cut_png = d.join("cut.png");
    std::fs::copy(&image, &cut_png).unwrap();
    truncate(&cut_png);
    let rgb: RgbImage = image::open(&image).unwrap().to_rgb8();
    let cut_jpg = d.join("cut.jpg");
    rgb.save(&cut_jpg).unwrap();
    truncate(&cut_jpg);
    let noise = d.join("noise.png");
    garbage(&noise);
    let image_folder = d.join("image-dir.png");
    std::fs::create_dir_all(&image_folder).unwrap();
    for (bad_image, needle) in [
        (d.join("absent.png"), "no such file"),
        (image_folder.clone(), "folder"),
        (cut_png, "image"),
        (cut_jpg, "image"),
        (noise, "image"),
    ] {
        let name = bad_image.file_name().unwrap().to_str().unwrap().to_string();
        register_fails(
            base(s(&bad_image), &cloud_s, &k, &weights),
            2,
            &[&name, needle],
        );
    }

    // Clouds: missing, a folder, NaN / inf coordinates, empty, random bytes.
    let nan = write_text(&d.join("nan.xyz"), &(text.clone() + "nan 0 1\n"));
    let inf = write_text(&d.join("inf.xyz"), &(text.clone() + "0 inf 1\n"));
    let empty = write_text(&d.join("empty.xyz"), "");
    let noise_ply = d.join("noise.ply");
    garbage(&noise_ply);
    let noise_npy = d.join("noise.npy");
    garbage(&noise_npy);
    let cloud_folder = d.join("cloud-dir.ply");
    std::fs::create_dir_all(&cloud_folder).unwrap();
    for (bad_cloud, needles) in [
        (
            s(&d.join("absent.ply")).to_string(),
            ["absent.ply", "no such file"],
        ),
        (s(&cloud_folder).to_string(), ["cloud-dir.ply", "folder"]),
        (nan, ["nan.xyz", "finite"]),
        (inf, ["inf.xyz", "finite"]),
        (empty, ["empty.xyz", "point"]),
        (s(&noise_ply).to_string(), ["noise.ply", "ply"]),
        (s(&noise_npy).to_string(), ["noise.npy", "npy"]),
    ] {
        register_fails(base(&image_s, &bad_cloud, &k, &weights), 2, &needles);
    }

    // Intrinsics: zero focal length, principal point outside, unparsable, a folder.
    for (name, content, needle) in [
        ("k-zero.txt", "0 585 320 240\n", "focal"),
        ("k-outside.txt", "585 585 320 1240\n", "principal point"),
        ("k-words.txt", "five hundred\n", "k-words.txt"),
    ] {
        let bad_k = write_text(&d.join(name), content);
        register_fails(
            base(&image_s, &cloud_s, &bad_k, &weights),
            2,
            &[name, needle],
        );
    }
    let k_folder = d.join("k-dir");
    std::fs::create_dir_all(&k_folder).unwrap();
    register_fails(
        base(&image_s, &cloud_s, s(&k_folder), &weights),
        2,
        &["k-dir", "folder"],
    );

    // PnP thresholds: zero, negative, not a number, infinite.
    for bad_px in ["0", "-1", "eight", "inf"] {
        let flag = format!("--pnp-threshold-px={bad_px}");
        let mut a = base(&image_s, &cloud_s, &k, &weights);
        a.push(flag.clone());
        register_fails(a, 2, &["--pnp-threshold-px", &format!("'{bad_px}'")]);
    }

    // Lens focal lengths: zero, negative, not a number (eval takes the same parser).
    for bad_px in ["0", "-117", "wide"] {
        let mut a = base(&image_s, &cloud_s, &k, &weights);
        a.push(format!("--lens-focal-px={bad_px}"));
        register_fails(a, 2, &["--lens-focal-px", &format!("'{bad_px}'")]);
    }

    // Weights: missing, a folder, random bytes, tensors that do not fit the embedded config;
    // the same files through info and the demo.
    for (bad, needle) in bad_weights(d) {
        let name = Path::new(&bad)
            .file_name()
            .unwrap()
            .to_str()
            .unwrap()
            .to_string();
        register_fails(base(&image_s, &cloud_s, &k, &bad), 2, &[&name, needle]);
        assert_fails(&["info", "--weights", &bad], 2, &[&name, needle]);
        let demo_out = d.join("demo-out");
        assert_fails(
            &["demo", "--weights", &bad, "--out", s(&demo_out)],
            2,
            &[&name, needle],
        );
        assert_no_output(&demo_out);
    }

    // Too few correspondences for PnP: a cloud far smaller than the image's view (a few
    // hundred points in a 1 m cube far off the optical axis) gives the network few matches;
    // registration fails with exit code 1 and says why, or succeeds.
    let few: String = (0..6)
        .flat_map(|i| (0..6).flat_map(move |j| (0..6).map(move |l| (i, j, l))))
        .map(|(i, j, l)| {
            format!(
                "{} {} {}\n",
                i as f32 * 0.2,
                j as f32 * 0.2,
                3.0 + l as f32 * 0.2
            )
        })
        .collect();
    let few = write_text(&d.join("few.xyz"), &few);
    let run = glass(&args(&base(&image_s, &few, &k, &weights), &[]));
    let err = stderr(&run);
    eprintln!(
        "MATRIX register (few points) | {:?} | {err}",
        run.status.code()
    );
    assert!(!err.contains("panicked"), "{err}");
    match run.status.code() {
        Some(0) => {}
        Some(1) => {
            assert!(
                err.contains("no pose") && err.contains("correspondences"),
                "{err}"
            );
            assert_no_output(&out);
        }
        other => panic!("exit {other:?}: {err}"),
    }

    // Config files with unknown keys (info --config, convert-checkpoint --config).
    let toml = d.join("typo.toml");
    let mut text = glass_model::MatrConfig::preset("tiny")
        .unwrap()
        .to_toml_string();
    text.push_str("\n[model.no_such_section]\nlerning_rate = 1\n");
    write_text(&toml, &text);
    assert_fails(
        &["info", "--config", s(&toml)],
        2,
        &["typo.toml", "unknown"],
    );
    let converted = d.join("converted/out.safetensors");
    assert_fails(
        &[
            "convert-checkpoint",
            "--input",
            &weights,
            "--output",
            s(&converted),
            "--config",
            s(&toml),
        ],
        2,
        &["typo.toml", "unknown"],
    );
    // convert-checkpoint inputs: missing, a folder, random bytes.
    for (input, needle) in [
        (s(&d.join("absent.pth")).to_string(), "absent.pth"),
        (s(&k_folder).to_string(), "k-dir: a folder"),
        (
            s(&d.join("noise.safetensors")).to_string(),
            "noise.safetensors",
        ),
    ] {
        assert_fails(
            &[
                "convert-checkpoint",
                "--input",
                &input,
                "--output",
                s(&converted),
                "--config",
                "tiny",
            ],
            2,
            &[needle],
        );
        assert_no_output(converted.parent().unwrap());
    }
}

#[test]
fn eval_train_and_viz_features_reject_a_broken_benchmark() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let data = common::tiny_benchmark(d, 100, 2, 11);
    let weights = random_weights(&d.join("tiny.safetensors"), "tiny", 3);
    let bench = glass_data::matr::MatrBenchmark::open(&data).unwrap();
    // Every pair's files are broken (train reads a seeded choice of them).
    let mut pairs = bench.read_split("test").unwrap();
    pairs.extend(bench.read_split("train").unwrap());
    let reports = d.join("reports");
    let eval = |data: &Path, weights: &str| -> Vec<String> {
        [
            "eval",
            "--weights",
            weights,
            "--data",
            s(data),
            "--max-pairs",
            "1",
            "--threads",
            "1",
            "--json",
            s(&reports.join("r.json")),
            "--csv",
            s(&reports.join("r.csv")),
            "--dump-correspondences",
            s(&reports.join("dump")),
        ]
        .map(String::from)
        .to_vec()
    };
    let features = |data: &Path, weights: &str| -> Vec<String> {
        [
            "viz",
            "features",
            "--weights",
            weights,
            "--data",
            s(data),
            "--out",
            s(&reports.join("features.png")),
        ]
        .map(String::from)
        .to_vec()
    };
    let train = |data: &Path, config: &str| -> Vec<String> {
        [
            "train",
            "--config",
            config,
            "--data",
            s(data),
            "--out",
            s(&reports.join("run")),
            "--epochs",
            "1",
            "--max-pairs",
            "1",
            "--threads",
            "1",
        ]
        .map(String::from)
        .to_vec()
    };

    // Weights.
    for (bad, needle) in bad_weights(d) {
        let name = Path::new(&bad)
            .file_name()
            .unwrap()
            .to_str()
            .unwrap()
            .to_string();
        assert_fails(&args(&eval(&data, &bad), &[]), 2, &[&name, needle]);
        assert_fails(&args(&features(&data, &bad), &[]), 2, &[&name, needle]);
        assert_no_output(&reports);
    }
    // The benchmark folder: missing, a file.
    let absent = d.join("no-such-benchmark");
    let file = d.join("benchmark-file");
    write_text(&file, "x");
    for (bad, needle) in [(&absent, "no-such-benchmark"), (&file, "benchmark-file")] {
        assert_fails(&args(&eval(bad, &weights), &[]), 2, &[needle]);
        assert_fails(&args(&features(bad, &weights), &[]), 2, &[needle]);
        assert_fails(&args(&train(bad, "tiny"), &[]), 2, &[needle]);
        assert_no_output(&reports);
    }

    // Broken files of the first test pair (eval, viz features) and the first train pair.
    let case =
        |name: &str, break_it: &dyn Fn(&Path, &glass_data::matr::MatrPair), needles: &[&str]| {
            let copy = d.join(format!("bench-{name}"));
            copy_tree(&data, &copy);
            for pair in &pairs {
                break_it(&copy.join("data"), pair);
            }
            assert_fails(&args(&eval(&copy, &weights), &[]), 2, needles);
            assert_no_output(&reports);
            assert_fails(&args(&features(&copy, &weights), &[]), 2, needles);
            assert_no_output(&reports);
            assert_fails(&args(&train(&copy, "tiny"), &[]), 2, needles);
            assert_no_output(&reports);
        };
    case(
        "cut-color",
        &|data, p| truncate(&data.join(&p.image_file)),
        &["color_"],
    );
    case(
        "noise-color",
        &|data, p| garbage(&data.join(&p.image_file)),
        &["color_", "image"],
    );
    case(
        "depth8",
        &|data, p| write_depth8(&data.join(&p.depth_file), 640, 480),
        &["depth_", "16-bit"],
    );
    case(
        "depth-size",
        &|data, p| write_depth16(&data.join(&p.depth_file), 320, 240, 2000),
        &["depth_", "320x240"],
    );
    case(
        "nan-cloud",
        &|data, p| {
            let path = data.join(&p.cloud_file);
            let mut points = glass_data::formats::npy::read_npy_points(&path).unwrap_or_default();
            if points.is_empty() {
                points.push([0.0; 3]);
            }
            points[0][1] = f32::NAN;
            glass_data::formats::npy::write_npy_points(&path, &points).unwrap();
        },
        &["cloud_", "finite"],
    );
    case(
        "empty-cloud",
        &|data, p| {
            glass_data::formats::npy::write_npy_points(data.join(&p.cloud_file), &[]).unwrap()
        },
        &["cloud_", "point"],
    );
    case(
        "missing-cloud",
        &|data, p| {
            let _ = std::fs::remove_file(data.join(&p.cloud_file));
        },
        &["cloud_"],
    );
    case(
        "zero-focal",
        &|data, p| {
            write_text(
                &data.join(&p.scene_name).join("camera-intrinsics.txt"),
                "0 0 320\n0 585 240\n0 0 1\n",
            );
        },
        &["camera-intrinsics.txt", "focal"],
    );

    // A config file with unknown keys; a run of another config resumed with this one.
    let toml = d.join("typo.toml");
    let mut text = glass_model::MatrConfig::preset("tiny")
        .unwrap()
        .to_toml_string();
    text.push_str("\nlerning_rate = 1\n");
    write_text(&toml, &text);
    assert_fails(
        &args(&train(&data, s(&toml)), &[]),
        2,
        &["typo.toml", "lerning_rate"],
    );
    assert_no_output(&reports);
    assert_fails(
        &args(&train(&data, "tiny"), &["--max-val-pairs", "0"]),
        2,
        &["--max-val-pairs 0", ">= 1"],
    );
    assert_no_output(&reports);
    assert_fails(
        &args(&train(&data, "tiny"), &["--epoch-pairs", "0"]),
        2,
        &["--epoch-pairs 0", ">= 1"],
    );
    assert_no_output(&reports);
}

#[test]
fn synth_and_pseudo_depth_reject_bad_arguments() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let file = d.join("a-file");
    write_text(&file, "x");
    assert_fails(
        &[
            "synth",
            "--out",
            s(&file.join("sub")),
            "--scenes",
            "1",
            "--frames",
            "25",
        ],
        2,
        &["a-file"],
    );
    assert_fails(
        &[
            "synth",
            "--out",
            s(&file),
            "--scenes",
            "1",
            "--frames",
            "25",
        ],
        2,
        &["a-file"],
    );
    let out = d.join("synth-out");
    assert_fails(
        &["synth", "--out", s(&out), "--scenes", "0", "--frames", "25"],
        2,
        &["scene"],
    );
    assert_no_output(&out);

    // pseudo-depth: weights missing, a folder, random bytes; --data missing or a file.
    let data = d.join("data");
    std::fs::create_dir_all(data.join("scene")).unwrap();
    let rgb = RgbImage::from_pixel(32, 24, image::Rgb([90, 90, 90]));
    rgb.save(data.join("scene/color_000.png")).unwrap();
    let pd_out = d.join("pseudo");
    let weights_folder = d.join("da-dir.safetensors");
    std::fs::create_dir_all(&weights_folder).unwrap();
    let noise = d.join("da-noise.safetensors");
    garbage(&noise);
    write_text(
        &d.join("config.json"),
        "{\"not\": \"a depth anything config\"}",
    );
    for (weights, needle) in [
        (d.join("absent.safetensors"), "absent.safetensors"),
        (weights_folder, "da-dir.safetensors: a folder"),
        (noise, "da-noise.safetensors"),
    ] {
        assert_fails(
            &[
                "pseudo-depth",
                "--weights",
                s(&weights),
                "--data",
                s(&data),
                "--out",
                s(&pd_out),
            ],
            2,
            &[needle],
        );
        assert_no_output(&pd_out);
    }
    for bad in [d.join("absent-data"), file.clone()] {
        assert_fails(
            &[
                "pseudo-depth",
                "--weights",
                s(&d.join("x.safetensors")),
                "--data",
                s(&bad),
                "--out",
                s(&pd_out),
            ],
            2,
            &[bad.file_name().unwrap().to_str().unwrap()],
        );
        assert_no_output(&pd_out);
    }
}
