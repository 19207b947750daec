//! Ground truth on a real pair: the fragment fused from 7-Scenes Red Kitchen frames 0-24
//! (every 4th pixel, voxelised at 2.5 cm, in the fragment frame = frame 0's camera) against
//! image frame 50, with the coarse nodes of the 2D3D-MATR graph pyramid (stage 3, 20 cm).

use std::time::Instant;

use glass_data::frames::FrameFolder;
use glass_data::gt::{self, CoarseMaskConfig, FineMaskConfig, GtConfig};
use glass_geometry::pyramid::{GraphPyramid, PyramidConfig, BENCH_NEIGHBOUR_LIMITS};
use glass_geometry::voxel::{voxel_downsample, CellOrder, GridAnchor};

#[test]
fn red_kitchen_fragment_0_24_against_frame_50() {
    let folder = FrameFolder::open(glass_testkit::real_redkitchen_dir(), None).unwrap();
    let fragment: Vec<u32> = (0..=24).collect();
    let cloud_world = folder.fuse_world(&fragment, 4).unwrap();
    let frame0_to_world = folder.read_pose(0).unwrap();
    let cloud_fragment = frame0_to_world.inverse().apply_points(&cloud_world);
    let points = voxel_downsample(
        &cloud_fragment,
        0.025,
        GridAnchor::Open3d,
        CellOrder::FirstOccurrence,
    )
    .unwrap();
    let pyramid =
        GraphPyramid::build(&points, &PyramidConfig::matr(BENCH_NEIGHBOUR_LIMITS)).unwrap();
    let nodes = &pyramid.points[3];
    let depth = folder.read_depth(50).unwrap();
    // cloud (frame 0 camera) -> world -> frame 50 camera.
    let cloud_to_camera = folder.read_pose(50).unwrap().inverse() * frame0_to_world;

    let start = Instant::now();
    let truth = gt::compute(
        &depth,
        &folder.intrinsics,
        &points,
        nodes,
        &cloud_to_camera,
        &GtConfig::default(),
    )
    .unwrap();
    let seconds = start.elapsed().as_secs_f64();

    let c = &truth.patch_pairs;
    let pairs_per_level = (0..3)
        .map(|l| c.levels.iter().filter(|&&x| x == l).count())
        .collect::<Vec<_>>();
    let positives = c.count_above_per_level(0.3, 3);
    let valid_nodes = truth.point_patches.masks.iter().filter(|&&m| m).count();
    eprintln!(
        "Red Kitchen fragment 0-24 ({} points, {} nodes, {valid_nodes} valid) vs frame 50: {} \
         pixel-point pairs; patch pairs per level {pairs_per_level:?}, positive (min overlap > \
         0.3) per level {positives:?}; ground truth in {seconds:.3} s",
        points.len(),
        nodes.len(),
        truth.pairs.len()
    );
    // Frames 0-24 and frame 50 share most of the view (the demo reprojects 0-24 onto 50).
    assert!(truth.pairs.len() > 5_000, "{} pairs", truth.pairs.len());
    assert!(positives[0] >= 100, "level 0: {positives:?}");
    assert!(positives[1] >= 30, "level 1: {positives:?}");
    assert!(positives[2] >= 5, "level 2: {positives:?}");

    // Every positive pair is geometrically consistent: its point patch's centroid projects
    // into frame 50 near its image patch (a 20 cm node is 50-100 px at 1-2 m).
    let k = folder.intrinsics;
    let camera_points = cloud_to_camera.apply_points(&points);
    for i in (0..c.len()).filter(|&i| c.min_overlap(i) > 0.3) {
        let patch = truth.point_patches.patch(c.point_nodes[i] as usize);
        let mut centroid = [0.0f64; 3];
        for &j in patch {
            for (a, x) in centroid.iter_mut().enumerate() {
                *x += f64::from(camera_points[j as usize][a]) / patch.len() as f64;
            }
        }
        let px = k.project(centroid, 0.1).expect("in front of the camera");
        let level = truth
            .image_patches
            .level_of(c.image_nodes[i] as usize)
            .unwrap();
        let [u0, v0, u1, v1] = level.bounds_uv(c.image_nodes[i] as usize);
        let slack = 100.0;
        assert!(
            px.u > u0 as f64 - slack
                && px.u < u1 as f64 + slack
                && px.v > v0 as f64 - slack
                && px.v < v1 as f64 + slack,
            "pair {i}: centroid at {px:?}, image patch {:?}",
            [u0, v0, u1, v1]
        );
    }
    // The loss masks: as many coarse positives as positive pairs; the sampled fine pairs are
    // (nearly all) positives with themselves.
    let coarse = truth.coarse_masks(&CoarseMaskConfig::default()).unwrap();
    let (pos, neg, safe) = coarse.counts();
    assert_eq!(pos, positives.iter().sum::<usize>());
    assert!(neg > 100 * pos && safe > 0, "{pos} {neg} {safe}");
    let selected = gt::sample_fine_pairs(truth.pairs.len(), 256, 0);
    let fine = gt::fine_masks(
        &truth.pairs,
        &selected,
        &depth,
        &folder.intrinsics,
        &points,
        &cloud_to_camera,
        &FineMaskConfig::default(),
    )
    .unwrap();
    let diagonal = (0..fine.len())
        .filter(|&r| fine.positive[r * fine.len() + r])
        .count();
    assert_eq!(fine.len(), 256);
    assert!(
        diagonal >= 250,
        "{diagonal} of 256 sampled pairs are positives"
    );
    // Pixel-point pairs agree with frame 50's depth.
    let mut within_2cm = 0;
    for (&[u, v], &j) in truth.pairs.pixels_uv.iter().zip(&truth.pairs.point_indices) {
        let z = depth.get(u as usize, v as usize).unwrap();
        if (camera_points[j as usize][2] - z).abs() < 0.02 {
            within_2cm += 1;
        }
    }
    assert!(within_2cm as f64 > 0.9 * truth.pairs.len() as f64);
}
