//! Writes the seeds made by glass's own writers into `fuzz/seeds/<target>/`:
//!
//!     cargo run -p glass-fuzz --example make_seeds -- fuzz/seeds
//!
//! (needs the libtorch runtime of `glass_need_torch` for the checkpoint seed). Python's writers
//! (pickle, numpy.save) make the rest: `fuzz/make_python_seeds.py`. With `--check DIR` it
//! parses every seed with the product's parser instead and fails unless all are valid.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use glass_data::formats::ply;
use glass_model::checkpoint::{write_tensor_file, CONFIG_KEY, FORMAT_KEY, FORMAT_MATR_V1};
use glass_model::config::MatrConfig;
use image::{ImageBuffer, Luma};
use tch::Tensor;

fn write(root: &Path, target: &str, name: &str, bytes: &[u8]) {
    let dir = root.join(target);
    std::fs::create_dir_all(&dir).expect("create the seed folder");
    std::fs::write(dir.join(name), bytes).expect("write a seed");
}

/// Parses every seed of `root` with its target's product parser; the names of invalid ones.
fn check(root: &Path) -> Vec<String> {
    let mut bad = Vec::new();
    let mut targets: Vec<_> = std::fs::read_dir(root)
        .expect("read the seed folder")
        .filter_map(|e| e.ok())
        .collect();
    targets.sort_by_key(|e| e.file_name());
    for target in targets {
        let name = target.file_name().to_string_lossy().into_owned();
        for seed in std::fs::read_dir(target.path()).expect("read a target's seeds") {
            let path = seed.expect("a seed entry").path();
            let bytes = std::fs::read(&path).expect("read a seed");
            let text = || String::from_utf8(bytes.clone()).map_err(|e| e.to_string());
            let file = path.file_name().unwrap_or_default().to_string_lossy();
            let result: Result<(), String> = match name.as_str() {
                "ply" => ply::parse_ply(&bytes).map(drop),
                "npy" if file.starts_with("pseudo_depth") => {
                    glass_data::gt::normal_labels::parse_pseudo_depth_npy(&bytes).map(drop)
                }
                "npy" => glass_data::formats::npy::parse_npy_points(&bytes).map(drop),
                "pickle_metadata" => glass_data::matr::parse_metadata(&bytes)
                    .map(drop)
                    .map_err(|e| format!("{e:?}")),
                "pose_text" if file.ends_with(".pose") => text().and_then(|t| {
                    t.lines()
                        .try_for_each(|l| glass_data::rgbdv2::parse_pose_line(l).map(drop))
                }),
                "pose_text" => {
                    text().and_then(|t| glass_geometry::Se3::parse_matrix_text(&t).map(drop))
                }
                "intrinsics_text" => {
                    text().and_then(|t| glass_geometry::camera::Intrinsics::parse(&t).map(drop))
                }
                "depth_png" => glass_data::io::parse_depth_png(
                    &bytes,
                    glass_geometry::DepthDecoding::default(),
                    None,
                )
                .map(drop),
                "config_toml" => text().and_then(|t| {
                    MatrConfig::from_toml_str(&t)
                        .map(drop)
                        .map_err(|e| e.to_string())
                }),
                "checkpoint_header" => {
                    glass_model::checkpoint::parse_tensor_file_header(&bytes).map(drop)
                }
                "xyz" => text().and_then(|t| glass_data::formats::xyz::parse_xyz(&t).map(drop)),
                other => Err(format!("no parser for target '{other}'")),
            };
            if let Err(e) = result {
                bad.push(format!("{}: {e}", path.display()));
            }
        }
    }
    bad
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.first().map(String::as_str) == Some("--check") {
        let root = PathBuf::from(args.get(1).map_or("fuzz/seeds", String::as_str));
        let bad = check(&root);
        for b in &bad {
            eprintln!("invalid seed {b}");
        }
        if !bad.is_empty() {
            std::process::exit(1);
        }
        println!("every seed under {} parses", root.display());
        return;
    }
    let root = PathBuf::from(args.first().map_or("fuzz/seeds", String::as_str));
    let points = [[0.0f32, 0.5, 1.0], [1.25, -2.0, 3.5], [-0.75, 4.0, 0.125]];

    // PLY: ASCII with an extra property and a face element, binary little and big endian.
    let ascii = "ply\nformat ascii 1.0\ncomment glass fuzz seed\nelement vertex 3\n\
                 property float x\nproperty float y\nproperty float z\nproperty uchar red\n\
                 element face 1\nproperty list uchar int vertex_indices\nend_header\n\
                 0 0.5 1 255\n1.25 -2 3.5 0\n-0.75 4 0.125 9\n3 0 1 2\n";
    write(&root, "ply", "ascii_faces.ply", ascii.as_bytes());
    write(&root, "ply", "binary_le.ply", &ply::to_binary_le(&points));
    let mut big = b"ply\nformat binary_big_endian 1.0\nelement vertex 3\nproperty double x\n\
                    property double y\nproperty double z\nproperty list uchar float extra\n\
                    end_header\n"
        .to_vec();
    for p in &points {
        for c in p {
            big.extend_from_slice(&f64::from(*c).to_be_bytes());
        }
        big.push(1);
        big.extend_from_slice(&2.5f32.to_be_bytes());
    }
    write(&root, "ply", "binary_be_double_list.ply", &big);

    // NPY from glass's writer (numpy.save's seeds are in make_python_seeds.py).
    write(
        &root,
        "npy",
        "glass_writer.npy",
        &glass_data::formats::npy::to_npy_bytes(&points),
    );

    // XYZ, poses, intrinsics.
    write(
        &root,
        "xyz",
        "points.xyz",
        b"# x y z r g b\n0 0.5 1 255 0 0\n1.25,-2,3.5\n\n// c\n-0.75 4 0.125\n",
    );
    write(
        &root,
        "pose_text",
        "seven_scenes.pose.txt",
        b" 9.9935108e-001\t-2.9570999e-002\t 2.0152999e-002\t 1.0837000e-002\t\r\n \
          3.1085000e-002\t 9.9569505e-001\t-8.7158002e-002\t 1.0536000e-002\t\r\n\
          -1.7495001e-002\t 8.7715000e-002\t 9.9600798e-001\t 2.1849999e-002\t\r\n \
          0.0000000e+000\t 0.0000000e+000\t 0.0000000e+000\t 1.0000000e+000\t\r\n",
    );
    write(
        &root,
        "pose_text",
        "rgbdv2.pose",
        b"0.9998 0.0100 -0.0150 0.0050 0.1 -0.2 1.5\n1 0 0 0 0 0 0\n",
    );
    write(
        &root,
        "intrinsics_text",
        "matrix.txt",
        b"585 0 320\n0 585 240\n0 0 1\n",
    );
    write(
        &root,
        "intrinsics_text",
        "four.txt",
        b"525.0 525.0 319.5 239.5\n",
    );

    // A 16-bit depth PNG, 8x6 pixels (mm, with invalid 0 and 65535).
    let depth: ImageBuffer<Luma<u16>, Vec<u16>> = ImageBuffer::from_fn(8, 6, |x, y| match (x, y) {
        (0, _) => Luma([0]),
        (_, 5) => Luma([65535]),
        _ => Luma([800 + 100 * y as u16 + x as u16]),
    });
    let mut png = Vec::new();
    depth
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .expect("encode the depth PNG");
    write(&root, "depth_png", "depth_8x6.png", &png);

    // The tiny preset and a glass-tagged safetensors file embedding it.
    let toml = MatrConfig::tiny().to_toml_string();
    write(&root, "config_toml", "tiny.toml", toml.as_bytes());
    let tensors = BTreeMap::from([
        (
            "a.weight".to_string(),
            Tensor::from_slice(&[1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0]).reshape([2, 3]),
        ),
        ("b.steps".to_string(), Tensor::from_slice(&[7i64])),
    ]);
    let metadata = HashMap::from([
        (FORMAT_KEY.to_string(), FORMAT_MATR_V1.to_string()),
        (CONFIG_KEY.to_string(), toml),
    ]);
    let dir = root.join("checkpoint_header");
    std::fs::create_dir_all(&dir).expect("create the seed folder");
    write_tensor_file(&dir.join("tiny_glass.safetensors"), &tensors, metadata)
        .expect("write the checkpoint seed");
    write_tensor_file(
        &dir.join("no_metadata.safetensors"),
        &tensors,
        HashMap::new(),
    )
    .expect("write the checkpoint seed");
    println!("seeds written under {}", root.display());
}
