//! `glass demo`: the main job on its embedded default.
//!
//! With the bundled weights (`crates/glass/assets/demo-tiny-glass.safetensors`) or `--weights`,
//! the demo renders a walk of a synthetic room that the weights were not trained on and registers
//! its pairs with the network; `--scene redkitchen` does the same on the real Red Kitchen frames
//! 600-699 with the bundled Red Kitchen model ([`crate::demo_register`]).
//! Without them, or with `--geometry`, it is the geometry core on real data: it fuses frames 0-24 of the
//! 7-Scenes Red Kitchen frames into one cloud (world frame), voxelises it at 2.5 cm, estimates PCA
//! normals oriented towards the fragment's middle camera, projects the cloud into frame 50 with a
//! z-buffer, and writes a picture: frame 50 with the projected cloud coloured by its normals (left)
//! beside frame 50's own normals from its depth map (right). It prints how well the projected depth
//! and normals agree with frame 50's depth and image normals.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use clap::ValueEnum;
use glass_data::frames::FrameFolder;
use glass_geometry::image_normals::{exact_normals, NormalOrientation};
use glass_geometry::normals::{estimate_normals, NeighbourhoodSize, NormalsConfig};
use glass_geometry::voxel::{voxel_downsample, CellOrder, GridAnchor};
use glass_geometry::{Intrinsics, Pixel, Se3};
use image::{Rgb, RgbImage};
use serde::Serialize;

use crate::BadInput;

/// Arguments of `glass demo`.
#[derive(Debug, clap::Args)]
pub struct DemoArgs {
    /// Folder of 7-Scenes-style frames (default: shared/data/real/7scenes-redkitchen found beside
    /// the repository, or $GLASS_SHARED_DIR/data/real/7scenes-redkitchen).
    #[arg(long)]
    pub frames: Option<PathBuf>,
    /// Where the pictures go (created if missing; files in it are replaced atomically).
    #[arg(long, default_value = "glass-demo")]
    pub out: PathBuf,
    /// First and last frame of the fused fragment.
    #[arg(long, num_args = 2, value_names = ["FIRST", "LAST"], default_values_t = [0u32, 24])]
    pub fragment: Vec<u32>,
    /// The query frame the fragment is projected into.
    #[arg(long, default_value_t = 50)]
    pub query: u32,
    /// Voxel size of the fused fragment in metres.
    #[arg(long, default_value_t = 0.025)]
    pub voxel_m: f32,
    /// Fixed neighbour count for the point normals (default: the GLASS paper's adaptive k, 8 or 12).
    #[arg(long)]
    pub k: Option<usize>,
    /// Print one JSON line with the figures instead of the text report.
    #[arg(long)]
    pub json: bool,
    /// The geometry demo on the real frames even when weights are available.
    #[arg(long)]
    pub geometry: bool,
    /// Weights for the learned demo (default: the bundled ones of --scene, when this build has
    /// them).
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// What the learned demo registers: walk 3 of a synthetic training room (--seed, --room),
    /// held out from the bundled synthetic model's training (the default when that model is
    /// bundled), or the real Red Kitchen frames 600-699, held out from the bundled Red Kitchen
    /// model's training (frames 0-599).
    #[arg(long, value_enum)]
    pub scene: Option<DemoSceneKind>,
    /// Seed of the learned demo's synthetic rooms (the bundled weights' training rooms).
    #[arg(long, default_value_t = crate::demo_register::DEMO_ROOMS_SEED)]
    pub seed: u64,
    /// The room (0-3) whose third walk, never trained on, the learned demo registers.
    #[arg(long, default_value_t = crate::demo_register::DEMO_ROOM)]
    pub room: u32,
}

/// The data of the learned demo.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DemoSceneKind {
    /// Real Red Kitchen frames 600-699 (shared/data/real/7scenes-redkitchen-100-699).
    Redkitchen,
    /// Walk 3 of a synthetic room.
    Synthetic,
}

/// What the demo measured.
#[derive(Debug, Serialize)]
struct DemoReport {
    fragment_frames: [u32; 2],
    query_frame: u32,
    fused_points: usize,
    voxel_points: usize,
    /// Pixels of the query image covered by the projected (splatted, z-buffered) cloud.
    covered_pixels: usize,
    median_abs_dz_m: f64,
    share_within_5cm: f64,
    /// Mean |cos| between projected point normals and frame 50's image normals at the same pixels.
    mean_abs_cos_normals: f64,
    overlay_png: PathBuf,
    seconds: f64,
    stage_seconds: StageSeconds,
}

#[derive(Debug, Default, Serialize)]
struct StageSeconds {
    fuse: f64,
    voxel: f64,
    normals: f64,
    project: f64,
    picture: f64,
}

pub fn run(args: &DemoArgs) -> Result<()> {
    if !args.geometry {
        use crate::demo_register::{bundled_redkitchen_weights, bundled_weights};
        let kind = args.scene.unwrap_or(
            if !bundled_weights().is_file() && bundled_redkitchen_weights().is_file() {
                DemoSceneKind::Redkitchen
            } else {
                DemoSceneKind::Synthetic
            },
        );
        let bundled = match kind {
            DemoSceneKind::Redkitchen => bundled_redkitchen_weights(),
            DemoSceneKind::Synthetic => bundled_weights(),
        };
        let weights = args
            .weights
            .clone()
            .or_else(|| bundled.is_file().then(|| bundled.clone()));
        if let Some(weights) = weights {
            return run_learned(args, kind, &weights);
        }
        if args.scene.is_some() {
            return Err(BadInput(format!(
                "--scene {}: this build bundles no model for it ({}); give --weights",
                kind.to_possible_value()
                    .map_or("?".into(), |v| v.get_name().to_string()),
                bundled.display()
            ))
            .into());
        }
        progress(args, "no bundled weights in this build: the geometry demo");
    }
    run_geometry(args)
}

fn run_learned(args: &DemoArgs, kind: DemoSceneKind, weights: &Path) -> Result<()> {
    let scene = match kind {
        DemoSceneKind::Synthetic => crate::demo_register::DemoScene::Synthetic {
            seed: args.seed,
            room: args.room,
        },
        DemoSceneKind::Redkitchen => crate::demo_register::DemoScene::RedKitchen {
            frames: shared_data_dir("data/real/7scenes-redkitchen-100-699")?,
        },
    };
    let r = crate::demo_register::run(weights, &args.out, &scene, args.json)?;
    if args.json {
        println!("{}", serde_json::to_string(&r)?);
        return Ok(());
    }
    println!(
        "registered {} to {} ({}, overlap {:.2}) with {}",
        r.image,
        r.cloud,
        r.scene,
        r.overlap,
        r.weights.display()
    );
    println!(
        "  rotation error {:.2} deg, translation error {:.3} m, RMSE {:.3} m ({})",
        r.rre_deg,
        r.rte_m,
        r.rmse_m,
        if r.registered {
            "registered: RMSE < 0.1 m"
        } else {
            "not registered: RMSE >= 0.1 m"
        }
    );
    println!(
        "  the identity pose on the same pair: {:.2} deg, {:.3} m, RMSE {:.3} m",
        r.identity_rre_deg, r.identity_rte_m, r.identity_rmse_m
    );
    println!(
        "  all {} held-out pairs: {} registered (the identity pose: {}), median {:.2} deg / {:.3} m",
        r.held_out_pairs,
        r.held_out_registered,
        r.held_out_identity_registered,
        r.held_out_median_rre_deg,
        r.held_out_median_rte_m
    );
    println!(
        "  {} inliers of {} correspondences, RANSAC confidence {:.4}; {:.1} s ({:.2} s in the network)",
        r.inliers, r.correspondences, r.confidence, r.seconds, r.network_s
    );
    println!(
        "  wrote {} and {}",
        r.matches_png.display(),
        r.projection_png.display()
    );
    Ok(())
}

fn run_geometry(args: &DemoArgs) -> Result<()> {
    let start = Instant::now();
    let mut stage = StageSeconds::default();
    let frames_dir = match &args.frames {
        Some(dir) => dir.clone(),
        None => default_frames_dir()?,
    };
    let (first, last) = (args.fragment[0], args.fragment[1]);
    if first > last {
        return Err(BadInput(format!(
            "--fragment {first} {last}: FIRST must not exceed LAST"
        ))
        .into());
    }
    let folder = FrameFolder::open(&frames_dir, None)?;
    folder.check_frames((first..=last).chain([args.query]))?;
    progress(
        args,
        &format!("fusing frames {first}-{last} of {}", frames_dir.display()),
    );

    let t = Instant::now();
    let fragment: Vec<u32> = (first..=last).collect();
    let cloud_world = folder.fuse_world(&fragment, 2)?;
    stage.fuse = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let voxels_world = voxel_downsample(
        &cloud_world,
        args.voxel_m,
        GridAnchor::Open3d,
        CellOrder::FirstOccurrence,
    )?;
    stage.voxel = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let middle = fragment[fragment.len() / 2];
    let middle_camera_centre = folder.read_pose(middle)?.translation;
    let viewpoint = [
        middle_camera_centre.x as f32,
        middle_camera_centre.y as f32,
        middle_camera_centre.z as f32,
    ];
    let config = match args.k {
        Some(k) => NormalsConfig {
            neighbours: NeighbourhoodSize::Fixed(k),
            viewpoint_m: Some(viewpoint),
        },
        None => NormalsConfig::glass(viewpoint),
    };
    let normals_world = estimate_normals(&voxels_world, &config)?.normals;
    stage.normals = t.elapsed().as_secs_f64();
    progress(
        args,
        &format!(
            "{} fused points -> {} voxels; projecting into frame {}",
            cloud_world.len(),
            voxels_world.len(),
            args.query
        ),
    );

    let t = Instant::now();
    let query = folder.read_frame(args.query)?;
    let world_to_camera = query.camera_to_world.inverse();
    let projection = project_with_zbuffer(
        &voxels_world,
        &normals_world,
        &world_to_camera,
        &folder.intrinsics,
        query.depth.width,
        query.depth.height,
    );
    let image_normals = exact_normals(
        &query.depth,
        &folder.intrinsics,
        NormalOrientation::TowardsCamera,
    )?;
    let agreement = agreement(&projection, &query.depth, &image_normals);
    stage.project = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let picture = side_by_side(&query.rgb, &projection, &image_normals);
    let overlay_png = args.out.join("overlay.png");
    glass_data::io::write_png_rgb(&overlay_png, &picture)
        .with_context(|| format!("writing the demo picture into {}", args.out.display()))?;
    stage.picture = t.elapsed().as_secs_f64();

    let report = DemoReport {
        fragment_frames: [first, last],
        query_frame: args.query,
        fused_points: cloud_world.len(),
        voxel_points: voxels_world.len(),
        covered_pixels: agreement.covered_pixels,
        median_abs_dz_m: agreement.median_abs_dz_m,
        share_within_5cm: agreement.share_within_5cm,
        mean_abs_cos_normals: agreement.mean_abs_cos_normals,
        overlay_png,
        seconds: start.elapsed().as_secs_f64(),
        stage_seconds: stage,
    };
    print_report(args, &report)
}

fn progress(args: &DemoArgs, message: &str) {
    if !args.json {
        eprintln!("[glass demo] {message}");
    }
}

fn print_report(args: &DemoArgs, r: &DemoReport) -> Result<()> {
    if args.json {
        println!("{}", serde_json::to_string(r)?);
        return Ok(());
    }
    println!(
        "fragment            frames {}-{}: {} fused points, {} after the {:.1} cm voxel grid",
        r.fragment_frames[0],
        r.fragment_frames[1],
        r.fused_points,
        r.voxel_points,
        args.voxel_m * 100.0
    );
    println!(
        "query frame         {}: {} pixels covered by the projected cloud (z-buffered)",
        r.query_frame, r.covered_pixels
    );
    println!(
        "depth agreement     median |dz| = {:.1} mm, {:.1} % within 5 cm",
        r.median_abs_dz_m * 1e3,
        r.share_within_5cm * 100.0
    );
    println!(
        "normal agreement    mean |cos(point normal, image normal)| = {:.3}",
        r.mean_abs_cos_normals
    );
    let s = &r.stage_seconds;
    println!("time                {:.2} s (fuse {:.2}, voxel {:.2}, normals {:.2}, project {:.2}, picture {:.2})", r.seconds, s.fuse, s.voxel, s.normals, s.project, s.picture);
    println!("picture             {}", r.overlay_png.display());
    Ok(())
}

/// The real frames beside the repository: $GLASS_SHARED_DIR, else the first `shared/` found above
/// the working directory or the executable.
pub(crate) fn default_frames_dir() -> Result<PathBuf> {
    shared_data_dir("data/real/7scenes-redkitchen")
}

/// `shared/<relative>`: under $GLASS_SHARED_DIR, else in the first `shared/` found above the
/// working directory or the executable that has it.
pub(crate) fn shared_data_dir(relative: &str) -> Result<PathBuf> {
    let relative = Path::new(relative);
    if let Some(shared) = std::env::var_os("GLASS_SHARED_DIR") {
        return Ok(PathBuf::from(shared).join(relative));
    }
    let mut starts = vec![std::env::current_dir()?];
    if let Ok(exe) = std::env::current_exe() {
        starts.push(exe);
    }
    for start in &starts {
        for ancestor in start.ancestors() {
            let candidate = ancestor.join("shared").join(relative);
            if candidate.is_dir() {
                return Ok(candidate);
            }
        }
    }
    Err(BadInput(format!(
        "cannot find shared/{} above {}; pass --frames DIR or set GLASS_SHARED_DIR",
        relative.display(),
        starts[0].display()
    ))
    .into())
}

/// The cloud as seen from the query camera: for each pixel the nearest point, if any.
struct Projection {
    width: usize,
    /// Camera-frame depth of the nearest point per pixel, `v * width + u`; infinity = none.
    depth_m: Vec<f32>,
    /// Its normal in the camera frame.
    normal_camera: Vec<[f32; 3]>,
}

/// Projects points with a z-buffer. Each point covers a small square so that 2.5 cm voxels
/// fill the image at Kinect resolution (its footprint in pixels: voxel size * f / z).
fn project_with_zbuffer(
    points_world: &[[f32; 3]],
    normals_world: &[[f32; 3]],
    world_to_camera: &Se3,
    k: &Intrinsics,
    width: usize,
    height: usize,
) -> Projection {
    let mut depth_m = vec![f32::INFINITY; width * height];
    let mut normal_camera = vec![[0.0f32; 3]; width * height];
    for (p, n) in points_world.iter().zip(normals_world) {
        let pc = world_to_camera.apply([p[0] as f64, p[1] as f64, p[2] as f64]);
        let Some(Pixel { u, v }) = k.project(pc, 0.1) else {
            continue;
        };
        let radius_px = ((0.0125 * k.fx / pc[2]).round() as i64).clamp(0, 6);
        let nc = world_to_camera.rotate([n[0] as f64, n[1] as f64, n[2] as f64]);
        let (uc, vc) = (u.round() as i64, v.round() as i64);
        for vv in (vc - radius_px)..=(vc + radius_px) {
            for uu in (uc - radius_px)..=(uc + radius_px) {
                if uu < 0 || vv < 0 || uu >= width as i64 || vv >= height as i64 {
                    continue;
                }
                let i = vv as usize * width + uu as usize;
                if (pc[2] as f32) < depth_m[i] {
                    depth_m[i] = pc[2] as f32;
                    normal_camera[i] = [nc[0] as f32, nc[1] as f32, nc[2] as f32];
                }
            }
        }
    }
    Projection {
        width,
        depth_m,
        normal_camera,
    }
}

struct Agreement {
    /// Pixels of the query image covered by the projected (splatted, z-buffered) cloud.
    covered_pixels: usize,
    median_abs_dz_m: f64,
    share_within_5cm: f64,
    mean_abs_cos_normals: f64,
}

/// Compares the projection with the query's own depth and image normals, pixel by pixel.
fn agreement(
    projection: &Projection,
    depth: &glass_geometry::DepthMap,
    image_normals: &glass_geometry::image_normals::ImageNormals,
) -> Agreement {
    let mut abs_dz = Vec::new();
    let mut cos_sum = 0.0;
    let mut cos_count = 0usize;
    for (i, &z) in projection.depth_m.iter().enumerate() {
        if !z.is_finite() {
            continue;
        }
        let (u, v) = (i % projection.width, i / projection.width);
        let Some(d) = depth.get(u, v) else { continue };
        let dz = (z - d).abs() as f64;
        abs_dz.push(dz);
        if dz < 0.05 {
            if let Some(n) = image_normals.get(u, v) {
                let m = projection.normal_camera[i];
                cos_sum += (n[0] * m[0] + n[1] * m[1] + n[2] * m[2]).abs() as f64;
                cos_count += 1;
            }
        }
    }
    let within = abs_dz.iter().filter(|&&dz| dz < 0.05).count();
    let n = abs_dz.len();
    abs_dz.sort_by(|a, b| a.total_cmp(b));
    Agreement {
        covered_pixels: projection.depth_m.iter().filter(|z| z.is_finite()).count(),
        median_abs_dz_m: if n > 0 { abs_dz[n / 2] } else { f64::NAN },
        share_within_5cm: if n > 0 { within as f64 / n as f64 } else { 0.0 },
        mean_abs_cos_normals: if cos_count > 0 {
            cos_sum / cos_count as f64
        } else {
            f64::NAN
        },
    }
}

/// Colour of a unit normal: (n + 1) / 2 per axis, the usual normal-map colouring.
fn normal_colour(n: [f32; 3]) -> Rgb<u8> {
    let c = |x: f32| (((x + 1.0) * 0.5).clamp(0.0, 1.0) * 255.0).round() as u8;
    Rgb([c(n[0]), c(n[1]), c(n[2])])
}

/// Left: the query image with the projected cloud's normals blended in; right: the query's own
/// normals from its depth map (black where invalid).
fn side_by_side(
    rgb: &RgbImage,
    projection: &Projection,
    image_normals: &glass_geometry::image_normals::ImageNormals,
) -> RgbImage {
    let (w, h) = (rgb.width(), rgb.height());
    let mut out = RgbImage::new(2 * w, h);
    for v in 0..h {
        for u in 0..w {
            let i = v as usize * projection.width + u as usize;
            let base = rgb.get_pixel(u, v).0;
            let left = if projection.depth_m[i].is_finite() {
                let n = normal_colour(projection.normal_camera[i]).0;
                Rgb(std::array::from_fn(|c| {
                    ((base[c] as u16 * 2 + n[c] as u16 * 3) / 5) as u8
                }))
            } else {
                Rgb(base.map(|x| x / 2))
            };
            out.put_pixel(u, v, left);
            let right = image_normals
                .get(u as usize, v as usize)
                .map_or(Rgb([0, 0, 0]), normal_colour);
            out.put_pixel(w + u, v, right);
        }
    }
    out
}
