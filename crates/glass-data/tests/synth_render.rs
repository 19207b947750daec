//! The synthetic renderer against analytic geometry and physics: depth equals ray-plane
//! distances, two frames' depth agrees under their poses, shading follows the normals.
//! Images are 160x120 (the Kinect intrinsics scaled by 1/4) to keep the tests fast.

use glass_data::synth::math::{M3, V3};
use glass_data::synth::render::RenderCamera;
use glass_data::synth::scene::{Light, Material, RoomMaterials, SceneParts, Shape, Solid};
use glass_data::synth::texture::Texture;
use glass_data::synth::{
    hand_held, random_scene_with_detail, render, CameraModel, Scene, SceneDetail, SensorModel,
    SensorOptions,
};
use glass_geometry::{DepthDecoding, DepthMap, Intrinsics, Pixel, Se3};
use nalgebra::{Matrix3, Rotation3, Vector3};

const W: usize = 160;
const H: usize = 120;

/// Kinect v1 intrinsics for a 160x120 image.
fn small_intrinsics() -> Intrinsics {
    RenderCamera {
        intrinsics: Intrinsics::KINECT_V1,
        width: 640,
        height: 480,
        camera_to_world: Se3::identity(),
    }
    .downscaled(4)
    .intrinsics
}

/// A white room of `size` with one light and the given solids (all the same albedo).
fn white_room(size: V3, light: V3, solids: Vec<Solid>) -> Scene {
    let parts = SceneParts {
        room_size_m: size,
        room_materials: RoomMaterials::default(),
        solids,
        lights: vec![Light {
            position_m: light,
            intensity: [3.0; 3],
        }],
        ambient: 0.05,
        textures: vec![Texture::uniform([0.8; 3])],
        materials: vec![Material::textured(0, 1.0)],
        interest_points_m: Vec::new(),
    };
    Scene::new(parts, 128)
}

/// Camera-to-world rotation looking along `look` with world z up (x right, y down).
fn looking(look: Vector3<f64>) -> Rotation3<f64> {
    let z = look.normalize();
    let x = z.cross(&Vector3::z()).normalize();
    let y = z.cross(&x);
    Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]))
}

fn camera(camera_to_world: Se3) -> RenderCamera {
    RenderCamera {
        intrinsics: small_intrinsics(),
        width: W,
        height: H,
        camera_to_world,
    }
}

/// Depth (along the optical axis) at which pixel (u, v) meets the world plane n . x = d.
fn plane_depth(k: &Intrinsics, pose: &Se3, u: usize, v: usize, n: Vector3<f64>, d: f64) -> f64 {
    let ray_camera = k.back_project(
        Pixel {
            u: u as f64,
            v: v as f64,
        },
        1.0,
    );
    let ray_world = pose.rotation * Vector3::new(ray_camera[0], ray_camera[1], ray_camera[2]);
    (d - n.dot(&pose.translation)) / n.dot(&ray_world)
}

#[test]
fn depth_of_a_facing_wall_is_its_distance() {
    // Room 8 x 6 x 4; camera at y = 1.5 looking along +y at the wall y = 6, 4.5 m away; the
    // wall fills the whole view.
    let scene = white_room(V3::new(8.0, 6.0, 4.0), V3::new(4.0, 3.0, 3.8), Vec::new());
    let pose = Se3::new(looking(Vector3::y()), Vector3::new(4.0, 1.5, 2.0));
    let frame = render(&scene, &camera(pose));
    for s in &frame.samples {
        assert!((s.depth_m - 4.5).abs() < 1e-5, "{}", s.depth_m);
    }
    let sensor = SensorModel::new(SensorOptions::CLEAN, 0, 0, 0);
    let depth_mm = sensor.depth_mm(&frame, &small_intrinsics(), 0);
    assert!(depth_mm.iter().all(|&d| d == 4500));
}

#[test]
fn depth_of_tilted_planes_matches_ray_plane_intersection() {
    // A camera turned 30 degrees and pitched 20 degrees down sees the far wall y = 6 as a
    // tilted plane, and in the middle of the view a board leaning back by 0.5 rad.
    let k = small_intrinsics();
    let look = Vector3::new(30f64.to_radians().sin(), 30f64.to_radians().cos(), -0.36);
    let pose = Se3::new(looking(look), Vector3::new(15.0, 1.0, 15.0));
    let board_centre = pose.translation + look.normalize() * 2.0;
    let tilt = 0.5f32;
    let board = Solid {
        shape: Shape::Cuboid {
            half_extents_m: V3::new(0.5, 0.02, 0.5),
        },
        local_to_world: M3::roll_x(tilt),
        centre_m: V3::from_f64([board_centre.x, board_centre.y, board_centre.z]),
        material: 0,
        casts_shadow: true,
    };
    let scene = white_room(
        V3::new(30.0, 6.0, 30.0),
        V3::new(15.0, 3.0, 29.0),
        vec![board],
    );
    let frame = render(&scene, &camera(pose));
    // The board's face towards the camera: local -y, i.e. normal (0, -cos, -sin) in the world.
    let n_board = Vector3::new(0.0, -(tilt as f64).cos(), -(tilt as f64).sin());
    let front = board_centre + n_board * 0.02;
    let d_board = n_board.dot(&front);
    // Every pixel lies on the wall or on the board's face, except the few that see the
    // board's 4 cm edges.
    let (mut wall_pixels, mut board_pixels, mut edge_pixels) = (0, 0, 0);
    for v in 0..H {
        for u in 0..W {
            let depth = frame.samples[v * W + u].depth_m as f64;
            let wall = plane_depth(&k, &pose, u, v, Vector3::y(), 6.0);
            let on_board = plane_depth(&k, &pose, u, v, n_board, d_board);
            if (depth - wall).abs() < 1e-4 * wall {
                wall_pixels += 1;
            } else if (depth - on_board).abs() < 1e-4 * on_board {
                board_pixels += 1;
            } else {
                edge_pixels += 1;
            }
        }
    }
    let centre = frame.samples[(H / 2) * W + W / 2].depth_m as f64;
    assert!((centre - plane_depth(&k, &pose, W / 2, H / 2, n_board, d_board)).abs() < 1e-4);
    assert!(wall_pixels > W * H / 4, "{wall_pixels} wall pixels");
    assert!(board_pixels > W * H / 20, "{board_pixels} board pixels");
    assert!(
        edge_pixels < W * H / 50,
        "{edge_pixels} pixels on neither plane"
    );
}

/// Inverse depth bilinearly interpolated at (u, v) (exact on planes), when all four
/// neighbours are valid and within 2% of each other.
fn interpolate_depth(depth: &DepthMap, u: f64, v: f64) -> Option<f64> {
    if u < 0.0 || v < 0.0 {
        return None;
    }
    let (u0, v0) = (u.floor() as usize, v.floor() as usize);
    let (fu, fv) = (u - u0 as f64, v - v0 as f64);
    let z = [
        depth.get(u0, v0)?,
        depth.get(u0 + 1, v0)?,
        depth.get(u0, v0 + 1)?,
        depth.get(u0 + 1, v0 + 1)?,
    ]
    .map(|z| z as f64);
    let (lo, hi) = z
        .iter()
        .fold((f64::MAX, 0.0f64), |(a, b), &x| (a.min(x), b.max(x)));
    if hi > lo * 1.02 {
        return None;
    }
    let inv = |z: f64| 1.0 / z;
    let top = inv(z[0]) * (1.0 - fu) + inv(z[1]) * fu;
    let bottom = inv(z[2]) * (1.0 - fu) + inv(z[3]) * fu;
    Some(1.0 / (top * (1.0 - fv) + bottom * fv))
}

#[test]
fn back_projected_depth_agrees_between_frames() {
    let scene = random_scene_with_detail(21, 0, SceneDetail::PREVIEW);
    let k = small_intrinsics();
    let model = CameraModel {
        intrinsics: k,
        width: W,
        height: H,
    };
    let trajectory = hand_held(&scene, model, 31, 21, 0, 0);
    let sensor = SensorModel::new(SensorOptions::CLEAN, 21, 0, 0);
    let depth_of = |index: usize| {
        let frame = render(&scene, &camera(trajectory.camera_to_world[index]));
        let raw = sensor.depth_mm(&frame, &k, index);
        DepthMap::from_u16(W, H, &raw, DepthDecoding::default()).unwrap()
    };
    for (a, b) in [(0, 10), (0, 30)] {
        let (depth_a, depth_b) = (depth_of(a), depth_of(b));
        let a_to_world = trajectory.camera_to_world[a];
        let world_to_b = trajectory.camera_to_world[b].inverse();
        let (points_a, _) = depth_a.back_project(&k, 1);
        let points_b = (world_to_b * a_to_world).apply_points(&points_a);
        let mut errors: Vec<f64> = points_b
            .iter()
            .filter_map(|p| {
                let p = [p[0] as f64, p[1] as f64, p[2] as f64];
                let pixel = k.project(p, 0.1)?;
                Some((interpolate_depth(&depth_b, pixel.u, pixel.v)? - p[2]).abs())
            })
            .collect();
        assert!(
            errors.len() > points_a.len() / 3,
            "frames {a}, {b}: {} of {} compared",
            errors.len(),
            points_a.len()
        );
        errors.sort_by(|x, y| x.total_cmp(y));
        let median = errors[errors.len() / 2];
        assert!(median < 1e-3, "frames {a}, {b}: median |dz| = {median} m");
    }
}

#[test]
fn shading_follows_the_normals() {
    // A 0.6 m white cube under a lamp 2.3 m above its top: the top faces the light
    // (cos 0.98), the side facing the camera sees it at a grazing angle (cos 0.1). Same
    // albedo, similar distance: the top must be much brighter, in radiance and in the image.
    let cube = Solid {
        shape: Shape::Cuboid {
            half_extents_m: V3::new(0.3, 0.3, 0.3),
        },
        local_to_world: M3::IDENTITY,
        centre_m: V3::new(3.0, 3.0, 1.0),
        material: 0,
        casts_shadow: true,
    };
    let light = V3::new(3.4, 3.0, 3.6);
    let scene = white_room(V3::new(6.0, 6.0, 4.0), light, vec![cube]);
    let eye = Vector3::new(5.0, 3.0, 2.2);
    let target = Vector3::new(3.0, 3.0, 1.1);
    let pose = Se3::new(looking(target - eye), eye);
    let frame = render(&scene, &camera(pose));
    let sensor = SensorModel::new(SensorOptions::CLEAN, 0, 0, 0);
    let image = sensor.image(&frame, 0);
    let sample_at = |world: Vector3<f64>| {
        let p = pose.inverse().apply([world.x, world.y, world.z]);
        let pixel = small_intrinsics().project(p, 0.1).unwrap();
        let (u, v) = (pixel.u.round() as usize, pixel.v.round() as usize);
        (
            frame.samples[v * W + u],
            image.get_pixel(u as u32, v as u32).0,
        )
    };
    let (top, top_rgb) = sample_at(Vector3::new(3.0, 3.0, 1.3));
    let (side, side_rgb) = sample_at(Vector3::new(3.3, 3.0, 1.0));
    // Both samples lie on the cube (depth between 1.5 and 3 m).
    assert!(top.depth_m > 1.0 && side.depth_m > 1.0 && top.depth_m < 3.0 && side.depth_m < 3.0);
    assert!(
        top.radiance[0] > 2.5 * side.radiance[0],
        "{:?} vs {:?}",
        top.radiance,
        side.radiance
    );
    assert!(
        top_rgb[0] as f32 > 1.3 * side_rgb[0] as f32,
        "{top_rgb:?} vs {side_rgb:?}"
    );
    // Grey stays grey: the same albedo in every channel.
    assert_eq!(top_rgb[0], top_rgb[1]);
}
