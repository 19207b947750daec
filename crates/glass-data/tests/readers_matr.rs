//! The 2D3D-MATR benchmark reader on pickles written by Python itself (fixtures made by
//! scripts/fixtures/make_matr_pickle_fixture.py: protocols 2, 4 and 5, numpy float64/float32,
//! C and Fortran order, numpy scalars), and the pickle writer checked by Python's
//! `pickle.load` when the anchors venv is there.

use std::path::{Path, PathBuf};
use std::process::Command;

use glass_data::formats::pickle::{self, Value};
use glass_data::matr::{read_metadata, write_metadata, MatrBenchmark, MatrPair};
use glass_geometry::Se3;
use nalgebra::Vector3;

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/matr")
}

fn expected() -> serde_json::Value {
    let text = std::fs::read_to_string(fixture().join("metadata/expected.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

#[test]
fn python_pickles_decode_to_the_values_python_wrote() {
    let expected = expected();
    for name in ["test.pkl", "val.pkl", "train-full.pkl"] {
        let value = pickle::read_file(fixture().join("metadata").join(name)).unwrap();
        let Value::List(entries) = value else {
            panic!("{name}: not a list")
        };
        let want = expected[name].as_array().unwrap();
        assert_eq!(entries.len(), want.len(), "{name}");
        for (entry, want) in entries.iter().zip(want) {
            for key in ["scene_name", "image_file", "depth_file", "cloud_file"] {
                assert_eq!(
                    entry.get(key),
                    Some(&Value::Str(want[key].as_str().unwrap().to_owned())),
                    "{name} {key}"
                );
            }
            assert_eq!(
                entry.get("overlap").and_then(Value::as_f64),
                want["overlap"].as_f64(),
                "{name}"
            );
            let Some(Value::Array(m)) = entry.get("cloud_to_image") else {
                panic!("{name}: cloud_to_image is not an array")
            };
            assert_eq!(m.shape, vec![4, 4]);
            let want_m: Vec<f64> = want["cloud_to_image"]
                .as_array()
                .unwrap()
                .iter()
                .flat_map(|row| row.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()))
                .collect();
            assert_eq!(m.data, want_m, "{name}: {}", m.dtype);
        }
    }
}

#[test]
fn benchmark_reader_loads_splits_and_a_sample() {
    let bench = MatrBenchmark::open(fixture()).unwrap();
    let test = bench.read_split("test").unwrap();
    assert_eq!(test.len(), 3);
    assert_eq!(test[1].overlap, 0.75);
    assert_eq!(test[1].image_file, "scene_a/seq-01/color_001.png");
    // train is only there under its 7-Scenes name, train-full.pkl.
    assert_eq!(bench.read_split("train").unwrap()[0].overlap, 0.3125);
    assert_eq!(bench.read_split("val").unwrap().len(), 1);
    let sample = bench.load(&test[0]).unwrap();
    assert_eq!((sample.image.width(), sample.image.height()), (8, 6));
    assert_eq!(sample.depth.get(2, 1), Some(1.021));
    assert_eq!(sample.cloud.len(), 3);
    assert_eq!(sample.intrinsics.fx, 8.0);
    let t = sample.pair.cloud_to_image.apply([0.0; 3]);
    assert!((t[2] - 1.5).abs() < 1e-12);
    let msg = bench.read_split("trainval").unwrap_err().to_string();
    assert!(msg.contains("no metadata for split 'trainval'"), "{msg}");
}

#[test]
fn missing_key_names_file_entry_and_key() {
    let msg = read_metadata(fixture().join("metadata/missing_key.pkl"))
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("missing_key.pkl") && msg.contains("entry 1") && msg.contains("'cloud_file'"),
        "{msg}"
    );
}

#[test]
fn truncated_and_foreign_pickles_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(fixture().join("metadata/test.pkl")).unwrap();
    let cut = dir.path().join("cut.pkl");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let msg = read_metadata(&cut).unwrap_err().to_string();
    assert!(
        msg.contains("cut.pkl") && msg.contains("truncated"),
        "{msg}"
    );
    // pickle.dumps(os.system) style: a global that is not data.
    let evil = dir.path().join("evil.pkl");
    std::fs::write(&evil, b"\x80\x02cos\nsystem\nX\x02\x00\x00\x00lsq\x85R.").unwrap();
    let msg = read_metadata(&evil).unwrap_err().to_string();
    assert!(msg.contains("os.system"), "{msg}");
    let msg = read_metadata(dir.path().join("absent.pkl"))
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("absent.pkl") && msg.contains("cannot read"),
        "{msg}"
    );
}

fn pair(i: usize) -> MatrPair {
    MatrPair {
        scene_name: "rgbd-scenes-v2-scene_11".into(),
        image_file: format!("rgbd-scenes-v2-scene_11/color_{i:03}.png"),
        depth_file: format!("rgbd-scenes-v2-scene_11/depth_{i:03}.png"),
        cloud_file: format!("rgbd-scenes-v2-scene_11/cloud_{:03}.npy", i + 1),
        overlap: 0.3 + 0.1 * i as f64,
        cloud_to_image: Se3::from_axis_angle(
            Vector3::new(0.2, 0.1 * i as f64, -0.3),
            Vector3::new(0.5, -1.0, 2.0 + i as f64),
        ),
    }
}

/// The anchors venv's Python, when it exists and has numpy.
fn python() -> Option<PathBuf> {
    let candidates = [
        std::env::var_os("GLASS_PYTHON").map(PathBuf::from),
        std::env::var_os("HOME").map(|h| Path::new(&h).join(".cache/glass/anchors/bin/python")),
    ];
    candidates.into_iter().flatten().find(|p| {
        Command::new(p)
            .args(["-c", "import numpy"])
            .output()
            .is_ok_and(|o| o.status.success())
    })
}

#[test]
fn python_pickle_load_reads_what_the_writer_wrote() {
    let pairs: Vec<MatrPair> = (0..3).map(pair).collect();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("test.pkl");
    write_metadata(&path, &pairs).unwrap();
    let Some(python) = python() else {
        eprintln!("no Python with numpy (anchors venv): Python check skipped");
        return;
    };
    let script = r#"
import json, pickle, sys, warnings
import numpy as np
warnings.simplefilter("error")
with open(sys.argv[1], "rb") as f:
    entries = pickle.load(f)
assert isinstance(entries, list)
out = []
for e in entries:
    assert isinstance(e, dict) and list(e) == ["scene_name", "image_file", "depth_file", "cloud_file", "overlap", "cloud_to_image"], list(e)
    m = e["cloud_to_image"]
    assert isinstance(m, np.ndarray) and m.dtype == np.float64 and m.shape == (4, 4), (type(m), m.dtype, m.shape)
    assert type(e["overlap"]) is float and all(type(e[k]) is str for k in ["scene_name", "image_file", "depth_file", "cloud_file"])
    # Bit-exact: the float64 bytes as hex (JSON decimal text may round in the reader).
    out.append({**{k: e[k] for k in ["scene_name", "image_file", "depth_file", "cloud_file"]},
                "overlap": np.float64(e["overlap"]).tobytes().hex(), "cloud_to_image": m.astype("<f8").tobytes().hex()})
print(json.dumps(out))
"#;
    let output = Command::new(&python)
        .args(["-c", script])
        .arg(&path)
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "python: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let loaded: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let f64s = |hex: &serde_json::Value| -> Vec<f64> {
        let hex = hex.as_str().unwrap();
        (0..hex.len() / 16)
            .map(|i| {
                let bytes: Vec<u8> = (0..8)
                    .map(|b| {
                        u8::from_str_radix(&hex[16 * i + 2 * b..16 * i + 2 * b + 2], 16).unwrap()
                    })
                    .collect();
                f64::from_le_bytes(bytes.try_into().unwrap())
            })
            .collect()
    };
    for (want, got) in pairs.iter().zip(loaded.as_array().unwrap()) {
        assert_eq!(got["image_file"], want.image_file.as_str());
        assert_eq!(got["scene_name"], want.scene_name.as_str());
        assert_eq!(f64s(&got["overlap"]), vec![want.overlap]);
        let m = want.cloud_to_image.matrix();
        let rows: Vec<f64> = (0..16).map(|i| m[(i / 4, i % 4)]).collect();
        assert_eq!(f64s(&got["cloud_to_image"]), rows);
    }
    eprintln!(
        "Python {} loaded the pickle the writer wrote: {} entries equal",
        python.display(),
        pairs.len()
    );
}
