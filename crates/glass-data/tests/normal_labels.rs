//! Pseudo-normal labels of the Image Normal Prediction Head (`glass_data::gt::normal_labels`):
//! rendered planes, holes, block reduction, the robustness perturbations, the pseudo-depth reader
//! and a real Red Kitchen frame.

use glass_data::frames::FrameFolder;
use glass_data::gt::normal_labels::{
    cell_range, image_normal_labels, perturb_depth, pseudo_depth_path, read_pseudo_depth,
    write_pseudo_depth_npy, DepthSource, NormalLabelMethod, PseudoDepthKind, PseudoDepthManifest,
};
use glass_geometry::{DepthMap, Intrinsics};

const K: Intrinsics = Intrinsics {
    fx: 585.0,
    fy: 585.0,
    cx: 320.0,
    cy: 240.0,
};

fn normalize(n: [f64; 3]) -> [f64; 3] {
    let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    [n[0] / l, n[1] / l, n[2] / l]
}

fn angle_deg(a: [f32; 3], b: [f64; 3]) -> f64 {
    let a = normalize([a[0] as f64, a[1] as f64, a[2] as f64]);
    let b = normalize(b);
    let dot = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]).clamp(-1.0, 1.0);
    dot.acos().to_degrees()
}

/// Analytic depth of the plane through (0, 0, `z0`) with unit normal `m` (camera frame), seen
/// by the 640x480 camera `K`: z(u, v) = (m . P0) / (m . r(u, v)), r = ((u - cx)/fx, (v - cy)/fy, 1).
fn render_plane(m: [f64; 3], z0: f64) -> DepthMap {
    let (w, h) = (640, 480);
    let mut depth = Vec::with_capacity(w * h);
    for v in 0..h {
        for u in 0..w {
            let r = [(u as f64 - K.cx) / K.fx, (v as f64 - K.cy) / K.fy, 1.0];
            let z = m[2] * z0 / (m[0] * r[0] + m[1] * r[1] + m[2] * r[2]);
            assert!(z > 0.0, "the plane must be in front of the camera");
            depth.push(z as f32);
        }
    }
    DepthMap::from_metres(w, h, depth).unwrap()
}

/// A plane slanted by about 27 degrees, its normal towards the camera (z < 0).
fn tilted_normal() -> [f64; 3] {
    normalize([0.3, -0.4, -1.0])
}

#[test]
fn exact_labels_of_a_tilted_plane_are_its_normal() {
    let m = tilted_normal();
    let depth = render_plane(m, 2.0);
    let labels = image_normal_labels(&depth, &K, NormalLabelMethod::Exact, 60, 80).unwrap();
    assert_eq!(labels.normals.len(), 60 * 80);
    assert_eq!(
        labels.valid_count(),
        60 * 80,
        "a full plane has no invalid cell"
    );
    let worst = labels
        .normals
        .iter()
        .map(|&n| angle_deg(n, m))
        .fold(0.0f64, f64::max);
    eprintln!("tilted plane, Exact: worst cell {worst:.5} deg from the true normal");
    assert!(worst < 1.0, "{worst} deg");
}

#[test]
fn paper_labels_of_a_fronto_parallel_plane_are_plus_z() {
    let depth = DepthMap::from_metres(640, 480, vec![2.5; 640 * 480]).unwrap();
    let paper = image_normal_labels(&depth, &K, NormalLabelMethod::Paper, 60, 80).unwrap();
    assert_eq!(paper.valid_count(), 60 * 80);
    assert!(paper.normals.iter().all(|&n| n == [0.0, 0.0, 1.0]));
    // Exact points towards the camera: the opposite sign on the same wall.
    let exact = image_normal_labels(&depth, &K, NormalLabelMethod::Exact, 60, 80).unwrap();
    assert!(exact
        .normals
        .iter()
        .all(|&n| angle_deg(n, [0.0, 0.0, -1.0]) < 1e-3));
}

/// Documents where the paper's formula differs from the exact normal: on a slanted plane with
/// metric depth and f = 585 px its gradient is ~1e-3 m per pixel, so the labels stay within a
/// fraction of a degree of +z (away from the camera), whatever the slant.
#[test]
fn paper_labels_of_a_tilted_plane_stay_near_plus_z() {
    let m = tilted_normal();
    let depth = render_plane(m, 2.0);
    let paper = image_normal_labels(&depth, &K, NormalLabelMethod::Paper, 60, 80).unwrap();
    assert_eq!(paper.valid_count(), 60 * 80);
    let away = [-m[0], -m[1], -m[2]]; // the true normal, flipped to the paper's orientation
    let from_z = paper
        .normals
        .iter()
        .map(|&n| angle_deg(n, [0.0, 0.0, 1.0]))
        .fold(0.0f64, f64::max);
    let from_true = paper
        .normals
        .iter()
        .map(|&n| angle_deg(n, away))
        .fold(f64::INFINITY, f64::min);
    let slant = angle_deg([0.0, 0.0, 1.0], away);
    eprintln!(
        "tilted plane (slant {slant:.1} deg), Paper: at most {from_z:.3} deg from +z, at least \
         {from_true:.1} deg from the true normal"
    );
    assert!(from_z < 1.0, "{from_z}");
    assert!(from_true > 25.0, "{from_true}");
}

#[test]
fn holes_make_cells_invalid_not_nan() {
    let m = tilted_normal();
    let mut depth = render_plane(m, 2.0);
    // A hole of zeros over cells (10..20, 10..30) and one of NaN (the fields are public, so a
    // NaN can reach the labels) over cells (40..50, 50..70); 8x8 pixel blocks.
    for v in 80..160 {
        for u in 80..240 {
            depth.depth_m[v * 640 + u] = 0.0;
        }
    }
    for v in 320..400 {
        for u in 400..560 {
            depth.depth_m[v * 640 + u] = f32::NAN;
        }
    }
    for method in [NormalLabelMethod::Exact, NormalLabelMethod::Paper] {
        let labels = image_normal_labels(&depth, &K, method, 60, 80).unwrap();
        assert!(labels.normals.iter().flatten().all(|c| c.is_finite()));
        for i in 0..60 {
            for j in 0..80 {
                let in_hole = (10..20).contains(&i) && (10..30).contains(&j)
                    || (40..50).contains(&i) && (50..70).contains(&j);
                let k = i * 80 + j;
                assert_eq!(labels.valid[k], !in_hole, "{method:?} cell ({i}, {j})");
                if in_hole {
                    assert_eq!(labels.normals[k], [0.0, 0.0, 0.0]);
                }
            }
        }
        assert_eq!(labels.valid_count(), 60 * 80 - 200 - 200);
    }
    // No valid pixel at all: every cell invalid, all zeros.
    let empty = DepthMap::from_metres(64, 48, vec![0.0; 64 * 48]).unwrap();
    let labels = image_normal_labels(&empty, &K, NormalLabelMethod::Exact, 6, 8).unwrap();
    assert_eq!(labels.valid_count(), 0);
    assert!(labels.normals.iter().all(|&n| n == [0.0, 0.0, 0.0]));
}

#[test]
fn block_reduction_with_sizes_that_do_not_divide() {
    // The cells partition each axis, their sizes differing by at most one.
    for (len, cells) in [(7, 3), (10, 4), (480, 60), (481, 60), (5, 5), (13, 1)] {
        let ranges: Vec<_> = (0..cells).map(|i| cell_range(i, len, cells)).collect();
        assert_eq!(ranges[0].start, 0);
        assert_eq!(ranges[cells - 1].end, len);
        for pair in ranges.windows(2) {
            assert_eq!(pair[0].end, pair[1].start);
        }
        let sizes: Vec<usize> = ranges.iter().map(|r| r.len()).collect();
        let (lo, hi) = (sizes.iter().min().unwrap(), sizes.iter().max().unwrap());
        assert!(hi - lo <= 1 && *lo >= 1, "{len} / {cells}: {sizes:?}");
    }
    assert_eq!(cell_range(2, 7, 3), 4..7);

    // A 10 x 7 (w x h) wall on a 3 x 4 grid: rows [0,2) [2,4) [4,7), columns [0,2) [2,5) [5,7)
    // [7,10). Cell (1, 1) = rows 2-3 x columns 2-4, six pixels.
    let (w, h) = (10, 7);
    let wall = DepthMap::from_metres(w, h, vec![1.5; w * h]).unwrap();
    let labels = image_normal_labels(&wall, &K, NormalLabelMethod::Paper, 3, 4).unwrap();
    assert_eq!(labels.valid_count(), 12);
    // Half of cell (1, 1) invalid (row 2): the three pixels of row 3 still have normals (one-
    // sided vertical differences), 3 of 6 = half -> valid.
    let mut half = wall.clone();
    for u in 2..5 {
        half.depth_m[2 * w + u] = 0.0;
    }
    let labels = image_normal_labels(&half, &K, NormalLabelMethod::Paper, 3, 4).unwrap();
    assert_eq!(labels.valid_count(), 12);
    assert_eq!(labels.get(1, 1), Some([0.0, 0.0, 1.0]));
    // One more pixel: 2 of 6 < half -> invalid, and only that cell.
    half.depth_m[3 * w + 2] = 0.0;
    let labels = image_normal_labels(&half, &K, NormalLabelMethod::Paper, 3, 4).unwrap();
    assert_eq!(labels.valid_count(), 11);
    assert_eq!(labels.get(1, 1), None);
    assert_eq!(labels.normals[4 + 1], [0.0, 0.0, 0.0]);

    // Grids larger than the image, or empty, are errors.
    for (oh, ow) in [(8, 4), (3, 11), (0, 4), (3, 0)] {
        let msg = image_normal_labels(&wall, &K, NormalLabelMethod::Exact, oh, ow)
            .unwrap_err()
            .to_string();
        assert!(msg.contains("output grid"), "{msg}");
    }
}

#[test]
fn exact_labels_do_not_depend_on_the_depth_scale() {
    let m = tilted_normal();
    let depth = render_plane(m, 2.0);
    let mut scaled = depth.clone();
    scaled.depth_m.iter_mut().for_each(|d| *d *= 7.0);
    let a = image_normal_labels(&depth, &K, NormalLabelMethod::Exact, 60, 80).unwrap();
    let b = image_normal_labels(&scaled, &K, NormalLabelMethod::Exact, 60, 80).unwrap();
    let worst = a
        .normals
        .iter()
        .zip(&b.normals)
        .map(|(&x, &y)| angle_deg(x, [y[0] as f64, y[1] as f64, y[2] as f64]))
        .fold(0.0f64, f64::max);
    assert!(worst < 1e-2, "{worst}");
}

#[test]
fn perturb_depth_is_seeded_and_masks_the_ratio() {
    let base = DepthMap::from_metres(640, 480, vec![2.0; 640 * 480]).unwrap();
    let n = base.depth_m.len();
    let run = |sigma: f32, ratio: f32, seed: u64| {
        let mut d = base.clone();
        perturb_depth(&mut d, sigma, ratio, seed).unwrap();
        d
    };
    let a = run(0.01, 0.3, 7);
    assert_eq!(a, run(0.01, 0.3, 7), "same seed, same result");
    assert_ne!(a, run(0.01, 0.3, 8), "another seed, another result");
    let masked = n - a.valid_count();
    assert_eq!(masked, (0.3 * n as f64).round() as usize);
    // The noise on the surviving pixels has the requested sigma.
    let residuals: Vec<f64> = a
        .depth_m
        .iter()
        .filter(|&&d| d > 0.0)
        .map(|&d| d as f64 - 2.0)
        .collect();
    let mean = residuals.iter().sum::<f64>() / residuals.len() as f64;
    let sd = (residuals
        .iter()
        .map(|r| (r - mean) * (r - mean))
        .sum::<f64>()
        / residuals.len() as f64)
        .sqrt();
    eprintln!("perturb: masked {masked} of {n}, noise mean {mean:.2e} m, sd {sd:.5} m");
    assert!(mean.abs() < 1e-4 && (sd - 0.01).abs() < 5e-4, "{mean} {sd}");
    // Masking alone, on a map with holes: the masked pixels are counted over the whole image.
    let mut holes = base.clone();
    holes.depth_m[..1000].fill(0.0);
    perturb_depth(&mut holes, 0.0, 0.1, 3).unwrap();
    let invalid = n - holes.valid_count();
    assert!(invalid >= (0.1 * n as f64).round() as usize && invalid <= 1000 + n / 10 + 1);
    assert!(holes.depth_m.iter().all(|&d| d == 0.0 || d == 2.0));
    // Nothing requested, nothing changed.
    assert_eq!(run(0.0, 0.0, 1), base);
    // Bad settings are errors.
    let mut d = base.clone();
    for (sigma, ratio) in [
        (-0.1, 0.0),
        (f32::NAN, 0.0),
        (f32::INFINITY, 0.0),
        (0.0, 1.5),
        (0.0, -0.1),
        (0.0, f32::NAN),
    ] {
        let msg = perturb_depth(&mut d, sigma, ratio, 0)
            .unwrap_err()
            .to_string();
        assert!(msg.contains("sigma") || msg.contains("ratio"), "{msg}");
    }
    assert_eq!(d, base, "a rejected call changes nothing");
}

#[test]
fn pseudo_depth_reader_inverts_disparity_and_reads_metres() {
    let dir = tempfile::tempdir().unwrap();
    let rel = "scene/seq-01/frame-000004.color.png";
    let path = pseudo_depth_path(dir.path(), rel);
    assert_eq!(
        path,
        dir.path()
            .join("scene/seq-01/frame-000004.pseudo_depth.npy")
    );
    assert_eq!(
        pseudo_depth_path(dir.path(), "s/seq-02/frame-000009.color.jpg"),
        dir.path().join("s/seq-02/frame-000009.pseudo_depth.npy")
    );
    // (2, 3): disparities with a zero, a negative, a NaN and an infinity.
    let values = [0.5f32, 2.0, 0.0, -1.0, f32::NAN, f32::INFINITY];
    write_pseudo_depth_npy(&path, 3, 2, &values).unwrap();
    // No manifest yet: the error names it.
    let msg = read_pseudo_depth(dir.path(), rel).unwrap_err().to_string();
    assert!(msg.contains("pseudo_depth.json"), "{msg}");
    let mut manifest = PseudoDepthManifest {
        model_kind: PseudoDepthKind::Relative,
        weights: "model.safetensors".into(),
        image_count: 1,
    };
    manifest.write(dir.path()).unwrap();
    assert_eq!(PseudoDepthManifest::read(dir.path()).unwrap(), manifest);
    let text = std::fs::read_to_string(dir.path().join("pseudo_depth.json")).unwrap();
    assert!(text.contains("\"relative\""), "{text}");
    let d = read_pseudo_depth(dir.path(), rel).unwrap();
    assert_eq!((d.width, d.height), (3, 2));
    // 1 / inf = 0 is invalid too.
    assert_eq!(d.depth_m, vec![2.0, 0.5, 0.0, 0.0, 0.0, 0.0]);
    manifest.model_kind = PseudoDepthKind::Metric;
    manifest.write(dir.path()).unwrap();
    let d = read_pseudo_depth(dir.path(), rel).unwrap();
    assert_eq!(d.depth_m, vec![0.5, 2.0, 0.0, 0.0, 0.0, 0.0]);
    // A wrong array names the file.
    glass_data::io::write_atomic(&path, b"garbage").unwrap();
    let msg = read_pseudo_depth(dir.path(), rel).unwrap_err().to_string();
    assert!(msg.contains("frame-000004.pseudo_depth.npy"), "{msg}");
}

#[test]
fn depth_source_reads_sensor_or_external_depth() {
    let root = tempfile::tempdir().unwrap();
    let seq = root.path().join("room/seq-01");
    std::fs::create_dir_all(&seq).unwrap();
    let raw =
        image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_pixel(4, 3, image::Luma([1500]));
    raw.save(seq.join("frame-000000.depth.png")).unwrap();
    image::RgbImage::new(4, 3)
        .save(seq.join("frame-000000.color.png"))
        .unwrap();
    let frames = FrameFolder::open(&seq, Some(K)).unwrap();
    let sensor = DepthSource::Sensor
        .read_depth(root.path(), &frames, 0)
        .unwrap();
    assert_eq!(sensor.depth_m, vec![1.5; 12]);

    let ext = tempfile::tempdir().unwrap();
    let out = pseudo_depth_path(ext.path(), "room/seq-01/frame-000000.color.png");
    write_pseudo_depth_npy(&out, 4, 3, &[0.25; 12]).unwrap();
    PseudoDepthManifest {
        model_kind: PseudoDepthKind::Relative,
        weights: "w.safetensors".into(),
        image_count: 1,
    }
    .write(ext.path())
    .unwrap();
    let source = DepthSource::External {
        dir: ext.path().to_owned(),
    };
    let external = source.read_depth(root.path(), &frames, 0).unwrap();
    assert_eq!(external.depth_m, vec![4.0; 12]);
    // Serde names.
    assert_eq!(
        serde_json::to_string(&DepthSource::Sensor).unwrap(),
        r#"{"kind":"sensor"}"#
    );
    assert_eq!(
        serde_json::to_string(&NormalLabelMethod::Exact).unwrap(),
        r#""exact""#
    );
    assert_eq!(
        serde_json::from_str::<NormalLabelMethod>(r#""paper""#).unwrap(),
        NormalLabelMethod::Paper
    );
    assert_eq!(NormalLabelMethod::default(), NormalLabelMethod::Exact);
}

#[test]
fn real_redkitchen_frame_50_gives_mostly_valid_unit_labels() {
    let frames = FrameFolder::open(glass_testkit::real_redkitchen_dir(), None).unwrap();
    let depth = frames.read_depth(50).unwrap();
    assert_eq!((depth.width, depth.height), (640, 480));
    for method in [NormalLabelMethod::Exact, NormalLabelMethod::Paper] {
        let labels = image_normal_labels(&depth, &frames.intrinsics, method, 60, 80).unwrap();
        let ratio = labels.valid_count() as f64 / (60.0 * 80.0);
        let worst_unit = labels
            .normals
            .iter()
            .zip(&labels.valid)
            .filter(|(_, &ok)| ok)
            .map(|(n, _)| ((n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt() - 1.0).abs())
            .fold(0.0f32, f32::max);
        // Share of valid cells whose normal faces the camera: n . r < 0 for the ray r through
        // the cell's centre.
        let k = frames.intrinsics;
        let mut facing = 0usize;
        for i in 0..60 {
            for j in 0..80 {
                if let Some(n) = labels.get(i, j) {
                    let (u, v) = ((j as f64 + 0.5) * 8.0 - 0.5, (i as f64 + 0.5) * 8.0 - 0.5);
                    let r = [(u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0];
                    let dot = n[0] as f64 * r[0] + n[1] as f64 * r[1] + n[2] as f64 * r[2];
                    facing += usize::from(dot < 0.0);
                }
            }
        }
        let facing = facing as f64 / labels.valid_count() as f64;
        eprintln!(
            "Red Kitchen frame 50, {method:?}: {:.1}% valid cells of 60x80 (pixels {:.1}% valid), \
             worst |n| - 1 = {worst_unit:.1e}, {:.1}% facing the camera",
            100.0 * ratio,
            100.0 * depth.valid_count() as f64 / (640.0 * 480.0),
            100.0 * facing
        );
        assert!(ratio >= 0.6, "{method:?}: {ratio}");
        assert!(worst_unit < 1e-5, "{worst_unit}");
        assert!(labels.normals.iter().flatten().all(|c| c.is_finite()));
        match method {
            // Towards the camera (a cell mean can tip over at an occluding edge).
            NormalLabelMethod::Exact => assert!(facing > 0.99, "{facing}"),
            // z > 0 everywhere: away from the camera except at the image's far sides.
            NormalLabelMethod::Paper => {
                assert!(labels
                    .normals
                    .iter()
                    .zip(&labels.valid)
                    .all(|(n, &ok)| !ok || n[2] > 0.0))
            }
        }
    }
}
