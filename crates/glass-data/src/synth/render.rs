//! The ray caster: one primary ray per pixel (rayon over rows), analytic hits, Lambertian
//! shading from the scene's point lights with hard shadows plus an ambient term.
//!
//! Pixel (u, v) = (column, row) looks along the camera-frame direction
//! ((u - cx) / fx, (v - cy) / fy, 1); because that direction has unit z, the ray parameter of
//! the hit is the depth along the optical axis, the quantity 7-Scenes depth maps store.

use glass_geometry::{Intrinsics, Se3};
use rayon::prelude::*;

use super::bvh::Aabb;
use super::math::{M3, V3};
use super::scene::{Hit, Scene, Surface};

/// Light distance softening (metres): irradiance ~ 1 / (d^2 + this^2), so that surfaces next
/// to a lamp saturate instead of diverging.
pub const LIGHT_SOFTENING_M: f32 = 0.5;

/// A pinhole camera placed in the world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderCamera {
    pub intrinsics: Intrinsics,
    /// Image width and height in pixels.
    pub width: usize,
    pub height: usize,
    pub camera_to_world: Se3,
}

impl RenderCamera {
    /// The same camera at a lower resolution (`factor` > 1 shrinks the image), intrinsics
    /// scaled so that it sees the same field of view.
    pub fn downscaled(&self, factor: usize) -> RenderCamera {
        let f = factor.max(1) as f64;
        let k = self.intrinsics;
        RenderCamera {
            intrinsics: Intrinsics {
                fx: k.fx / f,
                fy: k.fy / f,
                cx: (k.cx + 0.5) / f - 0.5,
                cy: (k.cy + 0.5) / f - 0.5,
            },
            width: (self.width / factor.max(1)).max(1),
            height: (self.height / factor.max(1)).max(1),
            camera_to_world: self.camera_to_world,
        }
    }
}

/// What one pixel saw.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PixelSample {
    /// Linear radiance (before exposure and tone mapping).
    pub radiance: [f32; 3],
    /// Depth along the optical axis in metres; 0.0 where the ray hit nothing.
    pub depth_m: f32,
    /// |cos| of the angle between the ray and the surface normal (1 = head-on).
    pub incidence_cos: f32,
    /// Probability that a depth sensor misses this surface (from its material).
    pub depth_dropout: f32,
}

/// A rendered frame: `width x height` samples, row-major (`v * width + u`).
#[derive(Debug, Clone, PartialEq)]
pub struct RenderedFrame {
    pub width: usize,
    pub height: usize,
    pub samples: Vec<PixelSample>,
}

impl RenderedFrame {
    /// The depth map in metres (0.0 = no hit), row-major.
    pub fn depth_m(&self) -> Vec<f32> {
        self.samples.iter().map(|s| s.depth_m).collect()
    }
}

/// Camera-ray generator: world-space direction of pixel (u, v), with unit camera-frame z.
struct RayGrid {
    origin: V3,
    /// World direction of pixel (0, v) minus the row term, and the per-column / per-row steps.
    base: V3,
    du: V3,
    dv: V3,
}

impl RayGrid {
    fn new(camera: &RenderCamera) -> RayGrid {
        let r = M3::from_se3(&camera.camera_to_world);
        let k = camera.intrinsics;
        let t = camera.camera_to_world.translation;
        let (fx, fy) = (k.fx as f32, k.fy as f32);
        RayGrid {
            origin: V3::new(t.x as f32, t.y as f32, t.z as f32),
            base: r.apply(V3::new(-k.cx as f32 / fx, -k.cy as f32 / fy, 1.0)),
            du: r.column(0) * (1.0 / fx),
            dv: r.column(1) * (1.0 / fy),
        }
    }

    #[inline]
    fn dir(&self, u: usize, v: usize) -> V3 {
        self.base + self.du * u as f32 + self.dv * v as f32
    }
}

/// Tile side (pixels) of the per-frame culling.
const TILE_PX: usize = 16;

/// Per-frame culling, a cheap rasterisation of bounding boxes: for each `TILE_PX`-square tile,
/// the solids whose world box projects into it (so a ray tests a handful of solids instead of
/// descending the BVH), and the camera centre in each solid's local frame.
struct FrameBins {
    tiles_x: usize,
    /// Solid indices per tile, row-major over tiles.
    tiles: Vec<Vec<u32>>,
    local_origins: Vec<V3>,
}

impl FrameBins {
    fn new(scene: &Scene, camera: &RenderCamera, origin: V3) -> FrameBins {
        let tiles_x = camera.width.div_ceil(TILE_PX);
        let tiles_y = camera.height.div_ceil(TILE_PX);
        let mut tiles = vec![Vec::new(); tiles_x * tiles_y];
        let camera_to_world = M3::from_se3(&camera.camera_to_world);
        let k = camera.intrinsics;
        for (i, solid) in scene.solids.iter().enumerate() {
            let Some([u0, v0, u1, v1]) = project_box(&solid.bounds(), &camera_to_world, origin, &k)
            else {
                continue;
            };
            let tile = |x: f32, n: usize| ((x.max(0.0) as usize) / TILE_PX).min(n - 1);
            if u1 < 0.0 || v1 < 0.0 || u0 > camera.width as f32 || v0 > camera.height as f32 {
                continue;
            }
            for ty in tile(v0, tiles_y)..=tile(v1, tiles_y) {
                for tx in tile(u0, tiles_x)..=tile(u1, tiles_x) {
                    tiles[ty * tiles_x + tx].push(i as u32);
                }
            }
        }
        let local_origins = scene
            .solids
            .iter()
            .map(|s| s.local_origin(origin))
            .collect();
        FrameBins {
            tiles_x,
            tiles,
            local_origins,
        }
    }

    #[inline]
    fn candidates(&self, u: usize, v: usize) -> &[u32] {
        &self.tiles[(v / TILE_PX) * self.tiles_x + u / TILE_PX]
    }
}

/// Solids nearer to the camera plane than this (metres) are not drawn: the clipping plane of
/// the tile culling.
const NEAR_PLANE_M: f32 = 0.02;

/// The pixel rectangle [u0, v0, u1, v1] (one pixel of margin) covering the part of a world box
/// in front of the camera's near plane, `None` when none of it is. The box is clipped: corners
/// behind the plane are replaced by the points where its edges cross it, so that a long box
/// reaching behind the camera (skirting, a rug) covers only the tiles it can appear in.
fn project_box(b: &Aabb, camera_to_world: &M3, origin: V3, k: &Intrinsics) -> Option<[f32; 4]> {
    let corners: [V3; 8] = std::array::from_fn(|i| {
        let p = V3::new(
            if i & 1 == 0 { b.min.x } else { b.max.x },
            if i & 2 == 0 { b.min.y } else { b.max.y },
            if i & 4 == 0 { b.min.z } else { b.max.z },
        );
        camera_to_world.apply_transpose(p - origin)
    });
    let mut rect = [
        f32::INFINITY,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::NEG_INFINITY,
    ];
    let mut add = |c: V3| {
        let u = k.fx as f32 * c.x / c.z + k.cx as f32;
        let v = k.fy as f32 * c.y / c.z + k.cy as f32;
        rect = [
            rect[0].min(u),
            rect[1].min(v),
            rect[2].max(u),
            rect[3].max(v),
        ];
    };
    for c in corners.iter().filter(|c| c.z >= NEAR_PLANE_M) {
        add(*c);
    }
    // The 12 edges join corners differing in one bit.
    for i in 0..8 {
        for bit in [1, 2, 4] {
            let j = i | bit;
            if j == i {
                continue;
            }
            let (a, c) = (corners[i], corners[j]);
            if (a.z < NEAR_PLANE_M) != (c.z < NEAR_PLANE_M) {
                let t = (NEAR_PLANE_M - a.z) / (c.z - a.z);
                add(a + (c - a) * t);
            }
        }
    }
    rect[0]
        .is_finite()
        .then_some([rect[0] - 1.0, rect[1] - 1.0, rect[2] + 1.0, rect[3] + 1.0])
}

/// Renders radiance and depth of every pixel.
pub fn render(scene: &Scene, camera: &RenderCamera) -> RenderedFrame {
    let grid = RayGrid::new(camera);
    let bins = FrameBins::new(scene, camera, grid.origin);
    let focal_px = camera.intrinsics.fx.max(camera.intrinsics.fy) as f32;
    let mut samples = vec![PixelSample::default(); camera.width * camera.height];
    samples
        .par_chunks_mut(camera.width)
        .enumerate()
        .for_each(|(v, row)| {
            for (u, sample) in row.iter_mut().enumerate() {
                let dir = grid.dir(u, v);
                let hit = scene.intersect_candidates(
                    grid.origin,
                    dir,
                    bins.candidates(u, v),
                    &bins.local_origins,
                );
                *sample = hit.map_or_else(PixelSample::default, |hit| {
                    shade(scene, grid.origin, dir, &hit, focal_px)
                });
            }
        });
    RenderedFrame {
        width: camera.width,
        height: camera.height,
        samples,
    }
}

/// Depth only (metres along the optical axis, 0.0 = no hit), row-major: cheap view checks.
pub fn render_depth(scene: &Scene, camera: &RenderCamera) -> Vec<f32> {
    let grid = RayGrid::new(camera);
    (0..camera.width * camera.height)
        .into_par_iter()
        .with_min_len(camera.width)
        .map(|i| {
            let dir = grid.dir(i % camera.width, i / camera.width);
            scene.intersect(grid.origin, dir).map_or(0.0, |h| h.t)
        })
        .collect()
}

/// The sample of a primary ray's hit: texture and shading.
#[inline]
fn shade(scene: &Scene, origin: V3, dir: V3, hit: &Hit, focal_px: f32) -> PixelSample {
    let surface = scene.surface(origin, dir, hit);
    let material = &scene.materials[surface.material];
    let dir_norm = dir.norm();
    let distance_m = hit.t * dir_norm;
    let incidence_cos = (surface.normal.dot(dir) / dir_norm).abs();
    // The pixel covers about distance / focal metres across the ray, stretched by 1/cos along
    // the surface: the geometric mean of the two axes picks the mip level.
    let footprint_m = distance_m / focal_px / incidence_cos.max(0.05).sqrt();
    let texture = &scene.textures[material.texture];
    let footprint_texels = footprint_m * surface.tiles_per_m * texture.size() as f32;
    let texel = texture.sample(surface.uv.0, surface.uv.1, footprint_texels);
    let albedo = [
        texel[0] * material.tint[0],
        texel[1] * material.tint[1],
        texel[2] * material.tint[2],
    ];
    let irradiance = irradiance(scene, &surface);
    PixelSample {
        radiance: [
            albedo[0] * irradiance[0] + material.emission[0],
            albedo[1] * irradiance[1] + material.emission[1],
            albedo[2] * irradiance[2] + material.emission[2],
        ],
        depth_m: hit.t,
        incidence_cos,
        depth_dropout: material.depth_dropout,
    }
}

/// Linear irradiance at a surface point: ambient (a little stronger on upward faces, as
/// indirect light in a lit room is) plus, per light, its visible fraction times
/// intensity * cos(angle to the light) / (d^2 + softening^2): Lambert's law.
pub fn irradiance(scene: &Scene, surface: &Surface) -> [f32; 3] {
    let normal = surface.normal;
    let ambient = scene.ambient * (0.85 + 0.15 * normal.z) * room_occlusion(scene, surface);
    let mut e = [ambient; 3];
    for (i, light) in scene.lights.iter().enumerate() {
        let to_light = light.position_m - surface.point_m;
        let d2 = to_light.dot(to_light);
        let cos = normal.dot(to_light) / d2.sqrt();
        if cos <= 0.0 {
            continue;
        }
        let visible = scene.light_visibility(i, surface);
        if visible <= 0.0 {
            continue;
        }
        let w = visible * cos / (d2 + LIGHT_SOFTENING_M * LIGHT_SOFTENING_M);
        for (e, intensity) in e.iter_mut().zip(light.intensity) {
            *e += intensity * w;
        }
    }
    e
}

/// Indirect light reaches the room's corners and edges less (ambient occlusion, analytic for
/// the box room): 1 - 0.6 (1 - d / 0.6 m)^2 within 0.6 m of the nearest edge of the face, d the
/// distance to it; 1 on solids.
#[inline]
fn room_occlusion(scene: &Scene, surface: &Surface) -> f32 {
    if surface.solid.is_some() {
        return 1.0;
    }
    let (p, r, n) = (surface.point_m, scene.room_size_m, surface.normal);
    let (dx, dy, dz) = (p.x.min(r.x - p.x), p.y.min(r.y - p.y), p.z.min(r.z - p.z));
    let d = if n.z.abs() > 0.5 {
        dx.min(dy)
    } else if n.x.abs() > 0.5 {
        dy.min(dz)
    } else {
        dx.min(dz)
    };
    let k = (1.0 - d / 0.6).max(0.0);
    1.0 - 0.6 * k * k
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::scene::{Light, Material, RoomMaterials, SceneParts};
    use crate::synth::texture::Texture;

    fn lit_room() -> Scene {
        let rm = RoomMaterials {
            floor: 0,
            ceiling: 0,
            walls: [0; 4],
        };
        let light = Light {
            position_m: V3::new(2.0, 2.0, 2.5),
            intensity: [2.0; 3],
        };
        let parts = SceneParts {
            room_size_m: V3::new(4.0, 4.0, 3.0),
            room_materials: rm,
            lights: vec![light],
            ambient: 0.1,
            textures: vec![Texture::uniform([0.8; 3])],
            materials: vec![Material::textured(0, 1.0)],
            ..Default::default()
        };
        Scene::new(parts, 16)
    }

    /// A surface point 1 m below the light and at least 1.5 m from every room edge (no
    /// ambient occlusion whatever its normal).
    fn floor_point(normal: V3) -> Surface {
        Surface {
            point_m: V3::new(2.0, 2.0, 1.5),
            normal,
            material: 0,
            uv: (0.0, 0.0),
            tiles_per_m: 1.0,
            solid: None,
        }
    }

    #[test]
    fn irradiance_follows_lamberts_cosine_law() {
        let scene = lit_room();
        let facing = irradiance(&scene, &floor_point(V3::Z));
        let tilted_normal = V3::new(60f32.to_radians().sin(), 0.0, 60f32.to_radians().cos());
        let tilted = irradiance(&scene, &floor_point(tilted_normal));
        let ambient = |n: V3| scene.ambient * (0.85 + 0.15 * n.z);
        let direct_ratio = (tilted[0] - ambient(tilted_normal)) / (facing[0] - ambient(V3::Z));
        assert!((direct_ratio - 0.5).abs() < 1e-3, "{direct_ratio}");
        let away = irradiance(&scene, &floor_point(-V3::Z));
        assert!((away[0] - ambient(-V3::Z)).abs() < 1e-6);
    }

    #[test]
    fn downscaled_camera_keeps_the_field_of_view() {
        let camera = RenderCamera {
            intrinsics: Intrinsics::KINECT_V1,
            width: 640,
            height: 480,
            camera_to_world: Se3::identity(),
        };
        let small = camera.downscaled(4);
        assert_eq!((small.width, small.height), (160, 120));
        // The image corners map to the same rays.
        let k = small.intrinsics;
        assert!(((-0.5 - k.cx) / k.fx - (-0.5 - 320.0) / 585.0).abs() < 1e-12);
    }
}
