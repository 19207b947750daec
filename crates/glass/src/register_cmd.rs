//! `glass register`: the user's own image and cloud, no depth, no ground truth. Prints the
//! pose cloud -> camera (4x4, and quaternion + translation), the inlier count and the RANSAC
//! confidence; writes the cloud projected with that pose onto the image and the match picture.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Result;
use glass_data::formats::read_cloud;
use glass_data::io::write_png_rgb;
use glass_geometry::voxel::{voxel_downsample, CellOrder, GridAnchor};
use glass_geometry::{Intrinsics, Pixel};
use glass_model::checkpoint;
use image::Rgb;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tch::Device;

use crate::pictures::{match_picture, projection_overlay, BAD_MATCH, GOOD_MATCH};
use crate::{BadInput, Unreliable};
use glass_geometry::Se3;
use glass_train::pipeline::{
    lens_window, network_image, pnp_options, register_again, register_from_guess, zoom_image,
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
    /// Folder for the pictures (created; files in it are replaced atomically).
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
    let (net_image, net_k) = match args.lens_focal_px {
        None => network_image(image.clone(), &k, &config)?,
        Some(focal_px) => {
            let window = lens_window(
                image.width(),
                image.height(),
                &k,
                config.model.patches.image_width as usize,
                focal_px,
            )
            .map_err(|e| bad("--lens-focal-px", &args.intrinsics, e))?;
            let (zoomed, zoomed_k) = zoom_image(&image, &k, window)?;
            network_image(zoomed, &zoomed_k, &config)?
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
    let matches: Vec<(Pixel, [f32; 3])> = c
        .pixels
        .iter()
        .copied()
        .zip(c.points_m.iter().copied())
        .collect();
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
    std::fs::create_dir_all(&args.out).map_err(|e| bad("--out", &args.out, e))?;
    let colours: Vec<Rgb<u8>> = pose
        .inlier_mask
        .iter()
        .map(|&inlier| if inlier { GOOD_MATCH } else { BAD_MATCH })
        .collect();
    let picture = match_picture(
        &net_image,
        &cloud,
        &pose.cloud_to_camera,
        &net_k,
        &matches,
        &colours,
        300,
    );
    write_png_rgb(args.out.join("matches.png"), &picture)?;
    let overlay = projection_overlay(&image, &cloud, &pose.cloud_to_camera, &k, voxel_m as f64);
    write_png_rgb(args.out.join("projection.png"), &overlay)?;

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
    let t = [m[(0, 3)], m[(1, 3)], m[(2, 3)]];
    let rows: Vec<[f64; 4]> = (0..4)
        .map(|r| [m[(r, 0)], m[(r, 1)], m[(r, 2)], m[(r, 3)]])
        .collect();
    let seconds = start.elapsed().as_secs_f64();
    if args.json {
        let v = serde_json::json!({
            "cloud_to_camera": rows,
            "quaternion_wxyz": [q.w, q.i, q.j, q.k],
            "translation_m": t,
            "inliers": pose.inlier_count,
            "correspondences": c.pixels.len(),
            "ransac_confidence": pose.confidence,
            "success_probability": probability,
            "reliable": reliable,
            "reliable_threshold": threshold,
            "verdict": verdict_text,
            "signals": signals,
            "network_s": registration.network_s,
            "pnp_s": registration.pnp_s,
            "seconds": seconds,
        });
        println!("{v}");
    } else {
        println!("cloud_to_camera (maps cloud points into the camera frame, x right, y down, z forward):");
        for r in &rows {
            println!(
                "  {:>11.6} {:>11.6} {:>11.6} {:>11.6}",
                r[0], r[1], r[2], r[3]
            );
        }
        println!(
            "quaternion (w x y z) {:.6} {:.6} {:.6} {:.6}, translation {:.4} {:.4} {:.4} m",
            q.w, q.i, q.j, q.k, t[0], t[1], t[2]
        );
        println!(
            "{} inliers of {} correspondences (RANSAC's stopping confidence {:.4}); {:.2} s (network {:.2} s, PnP {:.1} ms)",
            pose.inlier_count,
            c.pixels.len(),
            pose.confidence,
            seconds,
            registration.network_s,
            registration.pnp_s * 1e3
        );
        println!(
            "wrote {}/matches.png and {}/projection.png",
            args.out.display(),
            args.out.display()
        );
        println!("{verdict_text}");
    }
    if args.fail_unreliable && !reliable {
        return Err(Unreliable(format!("the pose is not reliable: {verdict_text}")).into());
    }
    Ok(())
}
