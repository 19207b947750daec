//! `glass viz`: pictures for a person.
//!
//! `glass viz gt` fuses a fragment of a 7-Scenes-style frame folder (frames FIRST-LAST, every
//! `--stride`-th pixel, voxelised at 2.5 cm, expressed in the first frame's camera = the fragment
//! frame), computes the 2D3D-MATR ground truth against a query image (the pose difference gives
//! `cloud_to_image`), prints the patch pairs per level and draws the positive ones over the
//! query image: one panel per pyramid level; each image patch with a positive match (min
//! overlap above 0.3) is tinted and outlined in the colour of its best point patch, with a dot at
//! that point patch's projected centroid and a line from the patch centre to it.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use glass_data::frames::FrameFolder;
use glass_data::gt::{self, GroundTruth, GtConfig};
use glass_geometry::pyramid::{PyramidConfig, BENCH_NEIGHBOUR_LIMITS};
use glass_geometry::voxel::{voxel_downsample, CellOrder, GridAnchor};
use glass_geometry::{Intrinsics, Se3};
use image::{Rgb, RgbImage};

use crate::BadInput;

/// Arguments of `glass viz`.
#[derive(Debug, clap::Args)]
pub struct VizArgs {
    #[command(subcommand)]
    pub picture: VizPicture,
}

/// What to draw.
#[derive(Debug, clap::Subcommand)]
pub enum VizPicture {
    /// Ground-truth patch matches of a fused fragment and a query image (2D3D-MATR's bilateral
    /// patch overlap), one panel per pyramid level.
    Gt(GtArgs),
    /// The paper's modality figure: a joint t-SNE of a pair's image and point features and
    /// their MMD.
    Features(crate::viz_features::FeatureArgs),
}

/// Arguments of `glass viz gt`.
#[derive(Debug, clap::Args)]
pub struct GtArgs {
    /// Folder of 7-Scenes-style frames (default: shared/data/real/7scenes-redkitchen found beside
    /// the repository, or $GLASS_SHARED_DIR/data/real/7scenes-redkitchen).
    #[arg(long)]
    pub frames: Option<PathBuf>,
    /// First and last frame of the fused fragment; the fragment frame is FIRST's camera.
    #[arg(long, num_args = 2, value_names = ["FIRST", "LAST"], default_values_t = [0u32, 24])]
    pub fragment: Vec<u32>,
    /// The query (image) frame.
    #[arg(long, default_value_t = 50)]
    pub query: u32,
    /// The PNG to write (its folder is created if missing; the file is replaced atomically).
    #[arg(long, default_value = "glass-viz-gt.png")]
    pub out: PathBuf,
    /// Voxel size of the fused fragment in metres.
    #[arg(long, default_value_t = 0.025)]
    pub voxel_m: f32,
    /// Fuse every STRIDE-th pixel of the fragment's depth maps.
    #[arg(long, default_value_t = 2)]
    pub stride: usize,
}

pub fn run(args: &VizArgs) -> Result<()> {
    match &args.picture {
        VizPicture::Gt(gt_args) => run_gt(gt_args),
        VizPicture::Features(feature_args) => crate::viz_features::run(feature_args),
    }
}

fn run_gt(args: &GtArgs) -> Result<()> {
    let start = Instant::now();
    let frames_dir = match &args.frames {
        Some(dir) => {
            crate::require_dir("--frames", dir)?;
            dir.clone()
        }
        None => crate::demo::default_frames_dir()?,
    };
    let (first, last) = (args.fragment[0], args.fragment[1]);
    if first > last {
        return Err(BadInput(format!(
            "--fragment {first} {last}: FIRST must not exceed LAST"
        ))
        .into());
    }
    if args.stride == 0 || !(args.voxel_m.is_finite() && args.voxel_m > 0.0) {
        return Err(BadInput(format!(
            "--stride {} / --voxel-m {}: need a stride >= 1 and a voxel > 0 m",
            args.stride, args.voxel_m
        ))
        .into());
    }
    let folder = FrameFolder::open(&frames_dir, None)?;
    folder.check_frames((first..=last).chain([args.query]))?;
    eprintln!(
        "[glass viz gt] fusing frames {first}-{last} of {}",
        frames_dir.display()
    );
    let fragment: Vec<u32> = (first..=last).collect();
    let cloud_world = folder.fuse_world(&fragment, args.stride)?;
    let first_to_world = folder.read_pose(first)?;
    let cloud_fragment = first_to_world.inverse().apply_points(&cloud_world);
    let points = voxel_downsample(
        &cloud_fragment,
        args.voxel_m,
        GridAnchor::Open3d,
        CellOrder::FirstOccurrence,
    )?;
    let nodes = coarse_nodes(&points)?;
    let fused_s = start.elapsed().as_secs_f64();

    let query = folder.read_frame(args.query)?;
    let cloud_to_image = query.camera_to_world.inverse() * first_to_world;
    let k = &folder.intrinsics;
    let (w, h) = (query.rgb.width(), query.rgb.height());
    if !(k.cx > 0.0 && k.cx < f64::from(w) && k.cy > 0.0 && k.cy < f64::from(h)) {
        return Err(BadInput(format!(
            "{}: the principal point ({}, {}) lies outside the {w}x{h} images",
            frames_dir.join("camera-intrinsics.txt").display(),
            k.cx,
            k.cy
        ))
        .into());
    }
    if cloud_to_image
        .apply_points(&points)
        .iter()
        .all(|p| p[2] <= 0.0 || p[2].is_nan())
    {
        return Err(BadInput(format!(
            "{}: the fragment (frames {first}-{last}) lies entirely behind the camera of frame \
             {}; check the poses",
            frames_dir
                .join(format!("frame-{:06}.pose.txt", args.query))
                .display(),
            args.query
        ))
        .into());
    }
    let t = Instant::now();
    let truth = gt::compute(
        &query.depth,
        &folder.intrinsics,
        &points,
        &nodes,
        &cloud_to_image,
        &GtConfig::default(),
    )?;
    let gt_s = t.elapsed().as_secs_f64();

    let picture = draw(
        &query.rgb,
        &truth,
        &points,
        &cloud_to_image,
        &folder.intrinsics,
    );
    glass_data::io::write_png_rgb(&args.out, &picture)
        .with_context(|| format!("writing the ground-truth picture {}", args.out.display()))?;

    let valid_nodes = truth.point_patches.masks.iter().filter(|&&m| m).count();
    println!(
        "fragment            frames {first}-{last}: {} fused points, {} after the {:.1} cm voxel grid, {} nodes ({valid_nodes} valid)",
        cloud_world.len(),
        points.len(),
        args.voxel_m * 100.0,
        nodes.len()
    );
    println!(
        "query frame         {}: {} pixel-point pairs (mutual nearest, < 3.75 cm, < 8 px)",
        args.query,
        truth.pairs.len()
    );
    let c = &truth.patch_pairs;
    let positives = c.count_above_per_level(0.3, truth.image_patches.levels.len());
    for level in &truth.image_patches.levels {
        let pairs = c
            .levels
            .iter()
            .filter(|&&l| l as usize == level.level)
            .count();
        println!(
            "patch pairs level {} {}x{} patches of {} px: {pairs} with both overlaps > 0, {} positive (min overlap > 0.3)",
            level.level, level.rows, level.cols, level.block_width_px, positives[level.level]
        );
    }
    println!(
        "time                {:.2} s (fuse + voxel + nodes {fused_s:.2}, ground truth {gt_s:.3})",
        start.elapsed().as_secs_f64()
    );
    println!("picture             {}", args.out.display());
    Ok(())
}

/// The coarse nodes: stage 3 of 2D3D-MATR's graph pyramid (grid subsampling at 5, 10, 20 cm),
/// without the radius tables `GraphPyramid::build` would also compute.
fn coarse_nodes(points: &[[f32; 3]]) -> Result<Vec<[f32; 3]>> {
    let config = PyramidConfig::matr(BENCH_NEIGHBOUR_LIMITS);
    let mut stage = points.to_vec();
    for i in 1..config.num_stages() {
        stage = voxel_downsample(
            &stage,
            config.voxel_m(i),
            config.grid_anchor,
            config.cell_order,
        )?;
    }
    Ok(stage)
}

const PANEL_GAP_PX: u32 = 8;
const BANNER_PX: u32 = 24;
const FOOTER_PX: u32 = 24;

/// A distinct colour per point node (golden-ratio hue steps).
fn node_colour(node: u32) -> [u8; 3] {
    let hue = (f64::from(node) * 0.618_033_988_75).fract() * 6.0;
    let (s, v) = (0.85, 1.0);
    let c = v * s;
    let x = c * (1.0 - (hue % 2.0 - 1.0).abs());
    let (r, g, b) = match hue as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    [r, g, b].map(|ch| ((ch + m) * 255.0).round() as u8)
}

fn blend(a: [u8; 3], b: [u8; 3], alpha_b: f32) -> [u8; 3] {
    std::array::from_fn(|i| (a[i] as f32 * (1.0 - alpha_b) + b[i] as f32 * alpha_b).round() as u8)
}

fn put(img: &mut RgbImage, x: i64, y: i64, c: [u8; 3]) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, Rgb(c));
    }
}

fn disc(img: &mut RgbImage, (cx, cy): (i64, i64), radius: i64, fill: [u8; 3]) {
    for y in -radius - 1..=radius + 1 {
        for x in -radius - 1..=radius + 1 {
            let r2 = x * x + y * y;
            if r2 <= radius * radius {
                put(img, cx + x, cy + y, fill);
            } else if r2 <= (radius + 1) * (radius + 1) {
                put(img, cx + x, cy + y, [0, 0, 0]);
            }
        }
    }
}

/// Draws the ground truth: one panel per level, banner with the counts, legend at the bottom.
fn draw(
    rgb: &RgbImage,
    truth: &GroundTruth,
    points: &[[f32; 3]],
    cloud_to_image: &Se3,
    k: &Intrinsics,
) -> RgbImage {
    let (w, h) = (rgb.width(), rgb.height());
    let levels = &truth.image_patches.levels;
    let n = levels.len() as u32;
    let width = n * w + (n - 1) * PANEL_GAP_PX;
    let mut out = RgbImage::from_pixel(width, BANNER_PX + h + FOOTER_PX, Rgb([24, 24, 24]));
    let camera_points = cloud_to_image.apply_points(points);
    let c = &truth.patch_pairs;
    let positives = c.count_above_per_level(0.3, levels.len());
    for level in levels {
        let x0 = level.level as u32 * (w + PANEL_GAP_PX);
        // Best positive pair (largest min overlap) of every image patch of this level.
        let mut best: Vec<Option<(f32, u32)>> = vec![None; level.num_nodes()];
        for i in 0..c.len() {
            if c.levels[i] as usize != level.level || c.min_overlap(i) <= 0.3 {
                continue;
            }
            let slot = &mut best[c.image_nodes[i] as usize - level.first_node];
            if slot.is_none_or(|(m, _)| c.min_overlap(i) > m) {
                *slot = Some((c.min_overlap(i), c.point_nodes[i]));
            }
        }
        let mut panel = RgbImage::from_fn(w, h, |x, y| {
            Rgb(rgb.get_pixel(x, y).0.map(|ch| (ch as f32 * 0.45) as u8))
        });
        let thickness = if level.level == 0 { 1 } else { 2 };
        let mut marks = Vec::new();
        for (local, entry) in best.iter().enumerate() {
            let Some((_, point_node)) = *entry else {
                continue;
            };
            let colour = node_colour(point_node);
            let [u0, v0, u1, v1] = level.bounds_uv(level.first_node + local);
            for v in v0..v1 {
                for u in u0..u1 {
                    let (u, v) = (u as u32, v as u32);
                    let edge = u < u0 as u32 + thickness
                        || v < v0 as u32 + thickness
                        || u >= u1 as u32 - thickness
                        || v >= v1 as u32 - thickness;
                    let base = rgb.get_pixel(u, v).0.map(|ch| (ch as f32 * 0.75) as u8);
                    let px = if edge {
                        colour
                    } else {
                        blend(base, colour, 0.35)
                    };
                    panel.put_pixel(u, v, Rgb(px));
                }
            }
            let patch = truth.point_patches.patch(point_node as usize);
            let mut centroid = [0.0f64; 3];
            for &j in patch {
                for (a, x) in centroid.iter_mut().enumerate() {
                    *x += f64::from(camera_points[j as usize][a]) / patch.len() as f64;
                }
            }
            if let Some(px) = k.project(centroid, 0.05) {
                let centre = (((u0 + u1) / 2) as i64, ((v0 + v1) / 2) as i64);
                marks.push((centre, (px.u.round() as i64, px.v.round() as i64), colour));
            }
        }
        let radius = 2 + level.level as i64;
        for &(centre, centroid, _) in &marks {
            crate::pictures::draw_line(&mut panel, centre, centroid, Rgb([255, 255, 255]));
        }
        for &(_, centroid, colour) in &marks {
            disc(&mut panel, centroid, radius, colour);
        }
        image::imageops::replace(&mut out, &panel, i64::from(x0), i64::from(BANNER_PX));
        let pairs = c
            .levels
            .iter()
            .filter(|&&l| l as usize == level.level)
            .count();
        let label = format!(
            "LEVEL {}: {}X{} PATCHES, {} POSITIVE / {} PAIRS",
            level.level, level.rows, level.cols, positives[level.level], pairs
        );
        text(&mut out, x0 + 4, 5, &label, [255, 255, 255], 2);
    }
    let legend = "TINT + OUTLINE: IMAGE PATCH WITH A POSITIVE MATCH (MIN OVERLAP > 0.3), COLOUR = \
                  ITS BEST POINT PATCH. DOT: PROJECTED CENTROID OF THAT POINT PATCH.";
    text(&mut out, 4, BANNER_PX + h + 5, legend, [220, 220, 220], 2);
    out
}

/// 5x7 glyphs, one row per byte, bit 4 = leftmost column.
fn glyph(c: char) -> [u8; 7] {
    match c {
        '0' => [0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E],
        '1' => [0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E],
        '2' => [0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F],
        '3' => [0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E],
        '4' => [0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02],
        '5' => [0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E],
        '6' => [0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E],
        '7' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08],
        '8' => [0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E],
        '9' => [0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C],
        'A' => [0x0E, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'B' => [0x1E, 0x11, 0x11, 0x1E, 0x11, 0x11, 0x1E],
        'C' => [0x0E, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0E],
        'D' => [0x1C, 0x12, 0x11, 0x11, 0x11, 0x12, 0x1C],
        'E' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x1F],
        'F' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x10],
        'G' => [0x0E, 0x11, 0x10, 0x17, 0x11, 0x11, 0x0F],
        'H' => [0x11, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'I' => [0x0E, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0E],
        'J' => [0x07, 0x02, 0x02, 0x02, 0x02, 0x12, 0x0C],
        'K' => [0x11, 0x12, 0x14, 0x18, 0x14, 0x12, 0x11],
        'L' => [0x10, 0x10, 0x10, 0x10, 0x10, 0x10, 0x1F],
        'M' => [0x11, 0x1B, 0x15, 0x15, 0x11, 0x11, 0x11],
        'N' => [0x11, 0x11, 0x19, 0x15, 0x13, 0x11, 0x11],
        'O' => [0x0E, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'P' => [0x1E, 0x11, 0x11, 0x1E, 0x10, 0x10, 0x10],
        'R' => [0x1E, 0x11, 0x11, 0x1E, 0x14, 0x12, 0x11],
        'S' => [0x0F, 0x10, 0x10, 0x0E, 0x01, 0x01, 0x1E],
        'T' => [0x1F, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04],
        'U' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'V' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x0A, 0x04],
        'W' => [0x11, 0x11, 0x11, 0x15, 0x15, 0x15, 0x0A],
        'X' => [0x11, 0x11, 0x0A, 0x04, 0x0A, 0x11, 0x11],
        'Y' => [0x11, 0x11, 0x0A, 0x04, 0x04, 0x04, 0x04],
        '.' => [0, 0, 0, 0, 0, 0x0C, 0x0C],
        ',' => [0, 0, 0, 0, 0x0C, 0x04, 0x08],
        ':' => [0, 0x0C, 0x0C, 0, 0x0C, 0x0C, 0],
        '\'' => [0x04, 0x04, 0x08, 0, 0, 0, 0],
        '-' => [0, 0, 0, 0x1F, 0, 0, 0],
        '=' => [0, 0, 0x1F, 0, 0x1F, 0, 0],
        '/' => [0, 0x01, 0x02, 0x04, 0x08, 0x10, 0],
        '+' => [0, 0x04, 0x04, 0x1F, 0x04, 0x04, 0],
        '>' => [0x08, 0x04, 0x02, 0x01, 0x02, 0x04, 0x08],
        '(' => [0x02, 0x04, 0x08, 0x08, 0x08, 0x04, 0x02],
        ')' => [0x08, 0x04, 0x02, 0x02, 0x02, 0x04, 0x08],
        _ => [0; 7],
    }
}

/// Draws `s` (upper case) at (x, y) with 5x7 glyphs scaled by `scale`.
fn text(img: &mut RgbImage, x: u32, y: u32, s: &str, colour: [u8; 3], scale: u32) {
    let scale = scale.max(1) as i64;
    for (n, ch) in s.chars().enumerate() {
        let rows = glyph(ch.to_ascii_uppercase());
        let gx = i64::from(x) + n as i64 * 6 * scale;
        for (r, bits) in rows.iter().enumerate() {
            for col in 0..5 {
                if bits & (0x10 >> col) != 0 {
                    for dy in 0..scale {
                        for dx in 0..scale {
                            put(
                                img,
                                gx + col * scale + dx,
                                i64::from(y) + r as i64 * scale + dy,
                                colour,
                            );
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn viz_gt_on_the_real_frames_writes_a_picture() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("sub").join("gt.png");
        let args = VizArgs {
            picture: VizPicture::Gt(GtArgs {
                frames: Some(glass_testkit::real_redkitchen_dir()),
                fragment: vec![0, 24],
                query: 50,
                out: out.clone(),
                voxel_m: 0.025,
                stride: 4,
            }),
        };
        run(&args).unwrap();
        let img = image::open(&out).unwrap().to_rgb8();
        assert_eq!(
            (img.width(), img.height()),
            (3 * 640 + 2 * PANEL_GAP_PX, BANNER_PX + 480 + FOOTER_PX)
        );
    }

    #[test]
    fn bad_arguments_are_bad_input() {
        let args = |fragment: Vec<u32>, query: u32| VizArgs {
            picture: VizPicture::Gt(GtArgs {
                frames: Some(glass_testkit::real_redkitchen_dir()),
                fragment,
                query,
                out: PathBuf::from("unused.png"),
                voxel_m: 0.025,
                stride: 2,
            }),
        };
        for bad in [args(vec![5, 1], 50), args(vec![0, 24], 5000)] {
            let err = run(&bad).unwrap_err();
            assert!(crate::is_bad_input(&err), "{err:#}");
        }
    }

    #[test]
    fn colours_are_distinct_for_neighbouring_nodes() {
        assert_ne!(node_colour(0), node_colour(1));
        assert_ne!(node_colour(1), node_colour(2));
    }
}
