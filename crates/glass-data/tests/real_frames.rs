//! Reality check on real 7-Scenes Red Kitchen frames (shared/data/real): depth decoding, the
//! camera model, pose direction (camera-to-world) and re-orthonormalisation must all be right
//! for a cloud fused from frames 0-24 to land on frame 50's depth.

use glass_data::frames::FrameFolder;
use glass_geometry::Pixel;

fn median(values: &mut [f64]) -> f64 {
    values.sort_by(|a, b| a.total_cmp(b));
    values[values.len() / 2]
}

#[test]
fn fused_fragment_reprojects_onto_frame_50_depth() {
    let folder = FrameFolder::open(glass_testkit::real_redkitchen_dir(), None).unwrap();
    assert_eq!(folder.indices.len(), 100);
    let fragment: Vec<u32> = (0..25).collect();
    let cloud_world = folder.fuse_world(&fragment, 4).unwrap();
    assert!(cloud_world.len() > 300_000, "{} points", cloud_world.len());

    let query_depth = folder.read_depth(50).unwrap();
    let world_to_camera = folder.read_pose(50).unwrap().inverse();
    let k = folder.intrinsics;
    let mut abs_dz = Vec::new();
    let mut in_view = 0usize;
    for p in world_to_camera.apply_points(&cloud_world) {
        let p = [p[0] as f64, p[1] as f64, p[2] as f64];
        let Some(Pixel { u, v }) = k.project(p, 0.1) else {
            continue;
        };
        let (u, v) = (u.round(), v.round());
        if u < 0.0 || v < 0.0 {
            continue;
        }
        if let Some(d) = query_depth.get(u as usize, v as usize) {
            in_view += 1;
            abs_dz.push((p[2] - d as f64).abs());
        }
    }
    let share_in_view = in_view as f64 / cloud_world.len() as f64;
    let median_dz_m = median(&mut abs_dz);
    let share_agree = abs_dz.iter().filter(|&&dz| dz < 0.05).count() as f64 / abs_dz.len() as f64;
    eprintln!(
        "in view {share_in_view:.3}, median |dz| {median_dz_m:.4} m, within 5 cm {share_agree:.3}"
    );
    assert!(median_dz_m < 0.03, "median |dz| = {median_dz_m} m");
    assert!(
        share_in_view > 0.5,
        "only {share_in_view} of the fragment falls in frame 50"
    );
    assert!(share_agree > 0.6, "only {share_agree} agree within 5 cm");
}

#[test]
fn wrong_pose_direction_would_fail() {
    // The same check with the pose used the wrong way round must not pass: guards the
    // camera-to-world convention of the pose files.
    let folder = FrameFolder::open(glass_testkit::real_redkitchen_dir(), None).unwrap();
    let cloud_world = folder.fuse_world(&[0], 8).unwrap();
    let query_depth = folder.read_depth(50).unwrap();
    let camera_to_world = folder.read_pose(50).unwrap();
    let mut abs_dz = Vec::new();
    for p in camera_to_world.apply_points(&cloud_world) {
        let p = [p[0] as f64, p[1] as f64, p[2] as f64];
        if let Some(Pixel { u, v }) = folder.intrinsics.project(p, 0.1) {
            if u >= 0.0 && v >= 0.0 {
                if let Some(d) = query_depth.get(u.round() as usize, v.round() as usize) {
                    abs_dz.push((p[2] - d as f64).abs());
                }
            }
        }
    }
    let m = median(&mut abs_dz);
    assert!(
        m > 0.2,
        "swapped pose direction still fits (median |dz| = {m} m): the check is blind"
    );
}

#[test]
fn png_colour_folder_reads_with_same_camera() {
    let folder = FrameFolder::open(glass_testkit::real_redkitchen_png_dir(), None).unwrap();
    assert_eq!(folder.indices.first(), Some(&150));
    let frame = folder.read_frame(150).unwrap();
    assert_eq!((frame.rgb.width(), frame.rgb.height()), (640, 480));
    assert!(frame.depth.valid_count() > 200_000);
}
