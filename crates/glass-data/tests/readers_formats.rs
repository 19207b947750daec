//! The point cloud readers on files written by other tools (Python/numpy, Open3D; made by
//! scripts/fixtures/make_matr_pickle_fixture.py), including malformed ones.

use std::path::{Path, PathBuf};

use glass_data::formats::read_cloud;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/clouds")
        .join(name)
}

fn expected() -> Vec<[f32; 3]> {
    let text = std::fs::read_to_string(fixture("expected.json")).unwrap();
    let value: serde_json::Value = serde_json::from_str(&text).unwrap();
    value["points"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            let c = p.as_array().unwrap();
            [0, 1, 2].map(|i| c[i].as_f64().unwrap() as f32)
        })
        .collect()
}

#[test]
fn every_format_reads_the_same_points() {
    let want = expected();
    let mut files = vec![
        "ascii.ply",
        "binary_le_double.ply",
        "binary_be_float.ply",
        "points_f32.npy",
        "points_f64_fortran.npy",
        "points.xyz",
    ];
    if fixture("open3d.ply").exists() {
        files.push("open3d.ply");
    }
    for name in files {
        let got = read_cloud(fixture(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(got, want, "{name}");
    }
}

fn error_of(name: &str) -> String {
    read_cloud(fixture(name)).unwrap_err().to_string()
}

#[test]
fn malformed_clouds_say_what_and_where() {
    let msg = error_of("wrong_count.ply");
    assert!(
        msg.contains("wrong_count.ply") && msg.contains("row 4 of the 5"),
        "{msg}"
    );
    let msg = error_of("wrong_shape.npy");
    assert!(
        msg.contains("wrong_shape.npy") && msg.contains("(N, 3)") && msg.contains("[4, 2]"),
        "{msg}"
    );
    let msg = error_of("bad_number.xyz");
    assert!(
        msg.contains("bad_number.xyz") && msg.contains("line 3") && msg.contains("'1O'"),
        "{msg}"
    );
    let msg = read_cloud(fixture("points.obj")).unwrap_err().to_string();
    assert!(msg.contains("unknown point cloud extension 'obj'"), "{msg}");
    let msg = read_cloud(fixture("absent.ply")).unwrap_err().to_string();
    assert!(
        msg.contains("absent.ply") && msg.contains("cannot read"),
        "{msg}"
    );
}

#[test]
fn truncated_binary_ply_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(fixture("binary_le_double.ply")).unwrap();
    let cut = dir.path().join("cut.ply");
    std::fs::write(&cut, &bytes[..bytes.len() - 5]).unwrap();
    let msg = read_cloud(&cut).unwrap_err().to_string();
    assert!(
        msg.contains("cut.ply") && msg.contains("ends inside 'vertex' row 3"),
        "{msg}"
    );
}
