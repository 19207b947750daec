//! `glass register`: the user's own image and cloud, no depth, no ground truth. Prints the
//! pose cloud -> camera (4x4, and quaternion + translation), the inlier count and the RANSAC
//! confidence; writes into `--out` the pose (4x4 text), the correspondences (CSV, in the image's
//! own pixels), the cloud moved into the camera frame (PLY) and two pictures at the image's
//! resolution: the matches, and the cloud projected with the pose onto the image.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Result;
use glass_data::formats::read_cloud;
use glass_data::io::{write_atomic, write_png_rgb};
use glass_geometry::pnp::PnpSolution;
use glass_geometry::voxel::{voxel_downsample, CellOrder, GridAnchor};
use glass_geometry::{Intrinsics, Se3};
use glass_model::checkpoint;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tch::Device;

use crate::pictures::{match_picture, projection_picture, InlierSource, NetworkPixels, QueryView};
use crate::{BadInput, Unreliable};
use glass_train::pipeline::{
    lens_window, network_image, pnp_options, register_again, register_from_guess, zoom_image,
    Correspondences,
};
use glass_train::reliability::{read_calibration, verdict, Signals};

/// Fewer cloud points than this after voxelisation cannot fill the coarse nodes.
const MIN_CLOUD_POINTS: usize = 100;

#[derive(Debug, clap::Args)]
pub struct RegisterArgs {
    /// The image (PNG or JPEG, any size: it is resized to the network's input size).
    #[arg(long)]
    pub image: PathBuf,
    /// The point cloud (PLY, NPY (N, 3) or XYZ text; metres).
    #[arg(long)]
    pub cloud: PathBuf,
    /// The image's pinhole intrinsics: a 3x3 matrix or `fx fy cx cy`, in the image's pixels.
    #[arg(long)]
    pub intrinsics: PathBuf,
    /// A glass checkpoint (e.g. `glass train`'s last.safetensors).
    #[arg(long)]
    pub weights: PathBuf,
    /// Folder for what register writes (created; each file replaced atomically):
    /// cloud_to_camera.txt (the pose, 4x4 text, as --guess reads it), correspondences.csv
    /// (u_px, v_px in the image's own pixels; x_m, y_m, z_m in the cloud's frame; score;
    /// pnp_inlier 0/1), cloud_in_camera.ply (the input cloud moved into the camera frame,
    /// binary PLY for Open3D or CloudCompare), matches.png and projection.png.
    #[arg(long, default_value = "glass-register")]
    pub out: PathBuf,
    /// Voxel size the cloud is subsampled to before the network, m (default: the network's
    /// stage-0 voxel, from the weights' config; 0.025 for the 2D3D-MATR presets).
    #[arg(long)]
    pub voxel_m: Option<f32>,
    /// At most this many cloud points after voxelisation (a seeded random subset beyond it).
    #[arg(long, default_value_t = 30_000)]
    pub max_points: usize,
    /// Seed of the point subset and of RANSAC.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// PnP-RANSAC as the paper calls OpenCV (4-point P3P samples, confidence 0.99).
    #[arg(long)]
    pub opencv_pnp: bool,
    /// PnP-RANSAC reprojection threshold in pixels of the network image [default: 8, the
    /// paper's].
    #[arg(long, value_parser = crate::positive_px)]
    pub pnp_threshold_px: Option<f64>,
    /// Resample each query (a centred crop, or a border of its mean colour) so that its focal
    /// length at the network's size is F pixels: the lens the weights were trained with, for a
    /// camera with another field of view (the bundled models: 117 px, 585 px at 640 wide, at
    /// 128x96). The network learns its training camera's scale [default: the image as it is].
    #[arg(long, value_name = "F", value_parser = crate::positive_px)]
    pub lens_focal_px: Option<f64>,
    /// A guess of the pose cloud -> camera (a 4x4 matrix in a text file, 16 numbers): the cloud
    /// is moved into the guessed camera frame before matching and the answer composed with the
    /// guess. The network matches best with the cloud's frame turned within about 10 degrees of
    /// the camera's (a cloud in a world or map frame needs a guess) [default: the identity].
    #[arg(long, value_name = "FILE")]
    pub guess: Option<PathBuf>,
    /// Registrations: after the first, the cloud is moved into the camera frame of the last
    /// pose and matched again (a pass without a pose keeps the last one).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=10))]
    pub passes: u64,
    /// Print one JSON line instead of the text report.
    #[arg(long)]
    pub json: bool,
    /// Call the pose reliable when its success probability (P(RMSE < 0.1 m), from the
    /// calibration stored with the weights: `glass calibrate`) is at least P [default: the
    /// calibration's threshold, chosen for precision].
    #[arg(long, value_name = "P")]
    pub reliable_threshold: Option<f64>,
    /// Exit with code 3 when the pose is not reliable (after writing the report and files),
    /// for scripts; weights without a calibration always count as not reliable then.
    #[arg(long)]
    pub fail_unreliable: bool,
    /// libtorch CPU threads.
    #[arg(long, default_value_t = 2)]
    pub threads: i32,
}

fn bad(what: &str, path: &std::path::Path, e: impl std::fmt::Display) -> anyhow::Error {
    BadInput(format!("{what} {}: {e}", path.display())).into()
}

fn check_intrinsics_fit(
    k: &Intrinsics,
    width: u32,
    height: u32,
    path: &std::path::Path,
) -> Result<()> {
    let (w, h) = (width as f64, height as f64);
    if !(k.cx > 0.0 && k.cx < w && k.cy > 0.0 && k.cy < h) {
        return Err(BadInput(format!(
            "--intrinsics {}: the principal point ({}, {}) lies outside the {width}x{height} \
             image; are these the intrinsics of this image (or of another resolution)?",
            path.display(),
            k.cx,
            k.cy
        ))
        .into());
    }
    Ok(())
}

pub fn run(args: &RegisterArgs) -> Result<()> {
    let start = Instant::now();
    tch::set_num_threads(args.threads.max(1));
    for (flag, path) in [
        ("--image", &args.image),
        ("--cloud", &args.cloud),
        ("--intrinsics", &args.intrinsics),
        ("--weights", &args.weights),
    ] {
        crate::require_file(flag, path)?;
    }
    let guess = match &args.guess {
        None => Se3::identity(),
        Some(path) => {
            crate::require_file("--guess", path)?;
            Se3::read_matrix_file(path).map_err(|e| BadInput(format!("--guess: {e}")))?
        }
    };
    let model = checkpoint::load(&args.weights, Device::Cpu)
        .map_err(|e| BadInput(format!("--weights: {e}")))?;
    let calibration =
        read_calibration(&args.weights).map_err(|e| BadInput(format!("--weights: {e}")))?;
    if let Some(p) = args.reliable_threshold {
        crate::eval_cmd::check_probability("--reliable-threshold", p)?;
    }
    let config = model.config().clone();
    let image = crate::read_image("--image", &args.image)?;
    let k = Intrinsics::read(&args.intrinsics).map_err(|e| BadInput(e.to_string()))?;
    check_intrinsics_fit(&k, image.width(), image.height(), &args.intrinsics)?;
    let raw_cloud = read_cloud(&args.cloud).map_err(|e| BadInput(e.to_string()))?;
    let voxel_m = args
        .voxel_m
        .unwrap_or(config.model.point_backbone.base_voxel_size as f32);
    let mut cloud = voxel_downsample(
        &raw_cloud,
        voxel_m,
        GridAnchor::Open3d,
        CellOrder::FirstOccurrence,
    )
    .map_err(|e| bad("--cloud", &args.cloud, e))?;
    if cloud.len() < MIN_CLOUD_POINTS {
        return Err(bad(
            "--cloud",
            &args.cloud,
            format!(
                "{} points after {} m voxelisation, at least {MIN_CLOUD_POINTS} are needed",
                cloud.len(),
                voxel_m
            ),
        ));
    }
    if cloud.len() > args.max_points {
        let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
        let mut keep = rand::seq::index::sample(&mut rng, cloud.len(), args.max_points).into_vec();
        keep.sort_unstable();
        cloud = keep.into_iter().map(|i| cloud[i]).collect();
    }
    let network_size = (
        config.model.patches.image_width as u32,
        config.model.patches.image_height as u32,
    );
    let whole = NetworkPixels::whole_image(
        image.width(),
        image.height(),
        network_size.0,
        network_size.1,
    );
    let (net_image, net_k, network_pixels) = match args.lens_focal_px {
        None => {
            let (net_image, net_k) = network_image(image.clone(), &k, &config)?;
            (net_image, net_k, whole)
        }
        Some(focal_px) => {
            let window = lens_window(
                image.width(),
                image.height(),
                &k,
                network_size.0 as usize,
                focal_px,
            )
            .map_err(|e| bad("--lens-focal-px", &args.intrinsics, e))?;
            let (zoomed, zoomed_k) = zoom_image(&image, &k, window)?;
            let (net_image, net_k) = network_image(zoomed, &zoomed_k, &config)?;
            let pixels = NetworkPixels { window, ..whole };
            (net_image, net_k, pixels)
        }
    };
    let pnp = pnp_options(args.opencv_pnp, args.seed, args.pnp_threshold_px);
    let first = register_from_guess(&model, &net_image, &cloud, &guess, &net_k, &pnp)?;
    let registration = register_again(
        &model,
        first,
        args.passes as usize,
        &net_image,
        &cloud,
        &net_k,
        &pnp,
    )?;
    let c = &registration.correspondences;
    let pose = match &registration.pose {
        Ok(p) => p,
        Err(reason) => {
            anyhow::bail!(
                "no pose: {reason} ({} correspondences from the network); the image and the \
                 cloud may not show the same place, or the weights do not fit this data",
                c.pixels.len()
            );
        }
    };
    let view = QueryView {
        image,
        intrinsics: k,
        network: network_pixels,
    };
    let files = write_outputs(
        &args.out,
        &view,
        &raw_cloud,
        &cloud,
        voxel_m as f64,
        c,
        pose,
        args.seed,
    )?;

    let signals = Signals::of(&registration, &net_k, &pnp);
    let threshold = args
        .reliable_threshold
        .or(calibration.as_ref().map(|c| c.threshold));
    let probability = calibration
        .as_ref()
        .map(|c| c.probability(signals.as_ref()));
    let reliable = matches!((probability, threshold), (Some(p), Some(t)) if p >= t);
    let verdict_text = match (probability, threshold) {
        (Some(p), Some(t)) => verdict(signals.as_ref(), p, t),
        _ => "no success probability: these weights carry no reliability calibration (glass \
              calibrate fits one)"
            .to_string(),
    };

    let m = pose.cloud_to_camera.matrix();
    let q = pose.cloud_to_camera.quaternion();
    let report = RegisterReport {
        cloud_to_camera: (0..4)
            .map(|r| [m[(r, 0)], m[(r, 1)], m[(r, 2)], m[(r, 3)]])
            .collect(),
        quaternion_wxyz: [q.w, q.i, q.j, q.k],
        translation_m: [m[(0, 3)], m[(1, 3)], m[(2, 3)]],
        inliers: pose.inlier_count,
        correspondences: c.pixels.len(),
        ransac_confidence: pose.confidence,
        success_probability: probability,
        reliable,
        reliable_threshold: threshold,
        verdict: verdict_text,
        signals,
        network_s: registration.network_s,
        pnp_s: registration.pnp_s,
        seconds: start.elapsed().as_secs_f64(),
        files,
    };
    report.print(args.json)?;
    if args.fail_unreliable && !report.reliable {
        return Err(Unreliable(format!("the pose is not reliable: {}", report.verdict)).into());
    }
    Ok(())
}

/// The files `glass register` writes into `--out` (paths as given under it).
#[derive(Debug, serde::Serialize)]
struct OutputFiles {
    /// The pose, 4x4 text ([`POSE_FILE`]).
    cloud_to_camera: PathBuf,
    /// Every correspondence ([`CORRESPONDENCES_FILE`]).
    correspondences: PathBuf,
    /// The input cloud in the camera frame ([`CLOUD_IN_CAMERA_FILE`]).
    cloud_in_camera: PathBuf,
    matches_png: PathBuf,
    projection_png: PathBuf,
}

/// What `glass register` found: printed as one JSON line or as the text report, here only.
#[derive(Debug, serde::Serialize)]
struct RegisterReport {
    cloud_to_camera: Vec<[f64; 4]>,
    quaternion_wxyz: [f64; 4],
    translation_m: [f64; 3],
    inliers: usize,
    correspondences: usize,
    /// PnP-RANSAC's stopping confidence (not the chance that the pose is right).
    ransac_confidence: f64,
    /// P(RMSE < 0.1 m) from the weights' calibration (`None`: the weights carry none).
    success_probability: Option<f64>,
    /// `success_probability` at least `reliable_threshold`.
    reliable: bool,
    reliable_threshold: Option<f64>,
    /// The verdict in words.
    verdict: String,
    /// What the registration says about itself, the calibration's inputs.
    signals: Option<Signals>,
    network_s: f64,
    pnp_s: f64,
    seconds: f64,
    files: OutputFiles,
}

impl RegisterReport {
    fn print(&self, json: bool) -> Result<()> {
        if json {
            println!("{}", serde_json::to_string(self)?);
            return Ok(());
        }
        println!(
            "cloud_to_camera (maps cloud points into the camera frame, x right, y down, z forward):"
        );
        for r in &self.cloud_to_camera {
            println!(
                "  {:>11.6} {:>11.6} {:>11.6} {:>11.6}",
                r[0], r[1], r[2], r[3]
            );
        }
        let (q, t) = (self.quaternion_wxyz, self.translation_m);
        println!(
            "quaternion (w x y z) {:.6} {:.6} {:.6} {:.6}, translation {:.4} {:.4} {:.4} m",
            q[0], q[1], q[2], q[3], t[0], t[1], t[2]
        );
        println!(
            "{} inliers of {} correspondences (RANSAC's stopping confidence {:.4}); {:.2} s (network {:.2} s, PnP {:.1} ms)",
            self.inliers,
            self.correspondences,
            self.ransac_confidence,
            self.seconds,
            self.network_s,
            self.pnp_s * 1e3
        );
        let f = &self.files;
        println!(
            "wrote {} (the pose, 4x4, for --guess)",
            f.cloud_to_camera.display()
        );
        println!(
            "      {} (pixel u, v in the image; point x, y, z in the cloud frame, m; score; PnP inlier)",
            f.correspondences.display()
        );
        println!(
            "      {} (the cloud moved into the camera frame)",
            f.cloud_in_camera.display()
        );
        println!(
            "      {} and {}",
            f.matches_png.display(),
            f.projection_png.display()
        );
        println!("{}", self.verdict);
        Ok(())
    }
}

/// The pose cloud -> camera, 4x4 text, one row a line: what `--guess` reads.
pub const POSE_FILE: &str = "cloud_to_camera.txt";
/// The correspondences, CSV with a header row ([`correspondences_csv`]).
pub const CORRESPONDENCES_FILE: &str = "correspondences.csv";
/// The input cloud moved by the pose into the camera frame, binary PLY.
pub const CLOUD_IN_CAMERA_FILE: &str = "cloud_in_camera.ply";

/// Writes the pose, the correspondences, the moved cloud and the pictures into `out`, each
/// file atomically (a temporary file renamed over the old one).
#[allow(clippy::too_many_arguments)]
fn write_outputs(
    out: &Path,
    view: &QueryView,
    raw_cloud: &[[f32; 3]],
    cloud: &[[f32; 3]],
    voxel_m: f64,
    c: &Correspondences,
    pose: &PnpSolution,
    seed: u64,
) -> Result<OutputFiles> {
    std::fs::create_dir_all(out).map_err(|e| bad("--out", out, e))?;
    let files = OutputFiles {
        cloud_to_camera: out.join(POSE_FILE),
        correspondences: out.join(CORRESPONDENCES_FILE),
        cloud_in_camera: out.join(CLOUD_IN_CAMERA_FILE),
        matches_png: out.join("matches.png"),
        projection_png: out.join("projection.png"),
    };
    write_atomic(
        &files.cloud_to_camera,
        pose_text(&pose.cloud_to_camera).as_bytes(),
    )?;
    write_atomic(
        &files.correspondences,
        correspondences_csv(view, c, &pose.inlier_mask).as_bytes(),
    )?;
    let moved = pose.cloud_to_camera.apply_points(raw_cloud);
    write_atomic(&files.cloud_in_camera, &ply_bytes(&moved))?;
    let matches = match_picture(
        view,
        cloud,
        &pose.cloud_to_camera,
        voxel_m,
        c,
        &pose.inlier_mask,
        InlierSource::EstimatedPose,
        seed,
    );
    write_png_rgb(&files.matches_png, &matches)?;
    let projection = projection_picture(
        view,
        cloud,
        &[("the cloud from the estimated pose", pose.cloud_to_camera)],
        voxel_m,
    );
    write_png_rgb(&files.projection_png, &projection)?;
    Ok(files)
}

/// `cloud_to_camera` as 4 lines of 4 numbers (shortest text that reads back to the same f64).
fn pose_text(cloud_to_camera: &Se3) -> String {
    let m = cloud_to_camera.matrix();
    (0..4)
        .map(|r| format!("{} {} {} {}\n", m[(r, 0)], m[(r, 1)], m[(r, 2)], m[(r, 3)]))
        .collect()
}

/// One row per correspondence: `u_px,v_px` its pixel in the query image's own pixels (column,
/// row; the network image's pixels mapped back through the resize and any lens window),
/// `x_m,y_m,z_m` its point in the cloud's frame, `score` the network's, `pnp_inlier` 0/1.
fn correspondences_csv(view: &QueryView, c: &Correspondences, inlier_mask: &[bool]) -> String {
    let mut out = String::from("u_px,v_px,x_m,y_m,z_m,score,pnp_inlier\n");
    for (i, pixel) in view.query_pixels(c).iter().enumerate() {
        let [x, y, z] = c.points_m[i];
        let inlier = u8::from(inlier_mask.get(i).copied().unwrap_or(false));
        out.push_str(&format!(
            "{},{},{x},{y},{z},{},{inlier}\n",
            pixel.u, pixel.v, c.scores[i]
        ));
    }
    out
}

/// `points` (m) as a binary little-endian PLY of float `x y z` vertices (what Open3D's
/// `read_point_cloud` and CloudCompare open).
fn ply_bytes(points: &[[f32; 3]]) -> Vec<u8> {
    let header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment written by glass register: the cloud in \
         the camera frame (x right, y down, z forward), m\nelement vertex {}\nproperty float x\n\
         property float y\nproperty float z\nend_header\n",
        points.len()
    );
    let mut bytes = Vec::with_capacity(header.len() + 12 * points.len());
    bytes.extend_from_slice(header.as_bytes());
    for p in points {
        for x in p {
            bytes.extend_from_slice(&x.to_le_bytes());
        }
    }
    bytes
}
