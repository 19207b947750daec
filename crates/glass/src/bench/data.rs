//! `glass bench data`: the steps of preparing one benchmark pair (`glass prepare`) on the real
//! 7-Scenes Red Kitchen frames: the fragment of frames 0-24 and the image of frame 50 (no
//! anchor; Open3D's voxel grid is compared in `glass bench geometry`).
//!
//! Measurements (median of `--runs`):
//! - `data_fusion_25frames`: decode 25 depth PNGs, back-project every pixel, map into the
//!   fragment frame (parallel over frames);
//! - `data_voxel`: the 2.5 cm voxel grid of the fused points (voxels with >= 8 samples);
//! - `data_fragment_tree`: the fragment's k-d tree (built once per fragment, reused for every
//!   image it is tried against);
//! - `data_overlap`: both sides of the overlap of the pair (per candidate pair);
//! - `data_gt_pairs`: the pixel-point ground truth of the pair (`glass_data::gt`, mutual
//!   nearest neighbours, 3.75 cm / 8 px).

use anyhow::{Context, Result};
use glass_data::frames::FrameFolder;
use glass_data::gt::{pixel_point_pairs, GtConfig};
use glass_data::prepare::fusion::{fuse_points, min_support, voxelize};
use glass_data::prepare::overlap::{overlap, OverlapParams};
use glass_data::prepare::source::frames_of_folder;
use glass_geometry::knn::KdTree3;
use glass_geometry::DepthDecoding;

use super::{time_median, BenchOptions, Measurement, Reporter};

/// Frames fused into the fragment, and the image frame.
const FRAGMENT_FRAMES: std::ops::Range<usize> = 0..25;
const IMAGE_FRAME: usize = 50;
const VOXEL_M_F64: f64 = 0.025;
const VOXEL_M: f32 = VOXEL_M_F64 as f32;
/// `glass prepare`'s default voxel support.
const MIN_SAMPLES_PER_VOXEL: usize = 8;

pub fn run(opts: &BenchOptions) -> Result<()> {
    let mut reporter = Reporter::new(opts.json);
    let runs = if opts.quick {
        opts.runs.min(3)
    } else {
        opts.runs
    };
    let threads = rayon::current_num_threads();
    let dir = crate::demo::default_frames_dir()?;
    let folder = FrameFolder::open(&dir, None)
        .with_context(|| format!("opening the real frames in {}", dir.display()))?;
    let frames = frames_of_folder(&folder)?;
    anyhow::ensure!(
        frames.len() > IMAGE_FRAME,
        "{} holds {} frames; the bench needs frames 0-{IMAGE_FRAME}",
        dir.display(),
        frames.len()
    );
    let fragment_frames = &frames[FRAGMENT_FRAMES];
    let k = folder.intrinsics;
    let decoding = DepthDecoding::default();

    let (fusion_ms, fused) = time_median(runs, || fuse_points(fragment_frames, &k, decoding, 1));
    let fused = fused?;
    let min_points = min_support(MIN_SAMPLES_PER_VOXEL, 1);
    let (voxel_ms, fragment) = time_median(runs, || voxelize(&fused, VOXEL_M, min_points));
    let fragment = fragment?;
    let (tree_ms, tree) = time_median(runs, || KdTree3::new(&fragment));
    let tree = tree?;

    let image = &frames[IMAGE_FRAME];
    let depth = folder.read_depth(image.index)?;
    let cloud_to_image = image.camera_to_world.inverse() * fragment_frames[0].camera_to_world;
    let params = OverlapParams::default();
    let (overlap_ms, pair_overlap) = time_median(runs, || {
        overlap(&fragment, &tree, &depth, &k, &cloud_to_image, &params)
    });
    let pair_overlap = pair_overlap?;
    let gt_config = GtConfig::default();
    let (gt_ms, gt) = time_median(runs, || {
        pixel_point_pairs(&depth, &k, &fragment, &cloud_to_image, &gt_config)
    });
    let gt = gt?;

    let measurements = [
        Measurement::new("data_fusion_25frames", fusion_ms)
            .with_extra("fused_points", fused.len())
            .with_extra("pixel_stride", 1),
        Measurement::new("data_voxel", voxel_ms)
            .with_extra("points_in", fused.len())
            .with_extra("voxels", fragment.len())
            .with_extra("voxel_m", VOXEL_M_F64)
            .with_extra("min_samples", MIN_SAMPLES_PER_VOXEL),
        Measurement::new("data_fragment_tree", tree_ms).with_extra("points", fragment.len()),
        Measurement::new("data_overlap", overlap_ms)
            .with_extra("overlap", pair_overlap.ratio())
            .with_extra("ratio_cloud", pair_overlap.ratio_cloud)
            .with_extra("ratio_image", pair_overlap.ratio_image),
        Measurement::new("data_gt_pairs", gt_ms).with_extra("pairs", gt.len()),
    ];
    for m in measurements {
        reporter.report(&m.with_extra("threads", threads))?;
    }
    Ok(())
}
