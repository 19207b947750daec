//! Scene description and analytic ray intersection: a room (floor, ceiling and four walls, the
//! inside of an axis-aligned box) holding solids (oriented boxes and cylinders), lit by point
//! lights.
//!
//! World frame: metres, z up, the room spans `[0, size_m.x] x [0, size_m.y] x [0, size_m.z]`
//! with the floor at z = 0.

use super::bvh::{Aabb, Bvh};
use super::math::{M3, V3};
use super::shadow::ShadowMap;
use super::texture::Texture;

/// The shape of a solid in its local frame (centred on the local origin).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    /// A box with half sizes along local x, y, z (metres).
    Cuboid { half_extents_m: V3 },
    /// A closed cylinder along local z.
    Cylinder { radius_m: f32, half_height_m: f32 },
}

/// A solid placed in the room.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Solid {
    pub shape: Shape,
    /// Rotation of the local frame into the world frame.
    pub local_to_world: M3,
    /// Local origin (the solid's centre) in the world frame, metres.
    pub centre_m: V3,
    /// Index into [`Scene::materials`].
    pub material: usize,
    /// False for things that must not block shadow rays (ceiling lamp fixtures).
    pub casts_shadow: bool,
}

/// How a material maps its texture onto a surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum UvMapping {
    /// One texture tile every `metres_per_tile` metres (walls, floors, furniture).
    World { metres_per_tile: f32 },
    /// The texture covers the face once (posters).
    Fit,
}

/// Surface appearance: Lambertian albedo = texture x tint, plus emission.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Material {
    /// Index into [`Scene::textures`].
    pub texture: usize,
    pub mapping: UvMapping,
    /// Linear multiplier of the texture's albedo (lets solids share a texture).
    pub tint: [f32; 3],
    /// Emitted linear radiance (lamp fixtures), added after shading.
    pub emission: [f32; 3],
    /// Probability in [0, 1] that the depth sensor returns nothing here (black, IR-absorbing
    /// surfaces such as screens).
    pub depth_dropout: f32,
}

impl Material {
    /// A plain material with world-scale mapping, white tint and no emission.
    pub fn textured(texture: usize, metres_per_tile: f32) -> Material {
        Material {
            texture,
            mapping: UvMapping::World { metres_per_tile },
            tint: [1.0; 3],
            emission: [0.0; 3],
            depth_dropout: 0.0,
        }
    }
}

/// A point light (no falloff singularity: irradiance ~ intensity / (d^2 + LIGHT_SOFTENING_M^2)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Light {
    pub position_m: V3,
    /// Linear RGB intensity (irradiance on a facing surface at 1 m).
    pub intensity: [f32; 3],
}

/// Materials of the room's six faces.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RoomMaterials {
    pub floor: usize,
    pub ceiling: usize,
    /// Walls at x = 0, x = size.x, y = 0, y = size.y.
    pub walls: [usize; 4],
}

/// A complete scene: geometry, appearance, lights and the points worth looking at.
#[derive(Debug, Clone)]
pub struct Scene {
    /// Room size (x, y, z = height), metres.
    pub room_size_m: V3,
    pub room_materials: RoomMaterials,
    pub solids: Vec<Solid>,
    pub lights: Vec<Light>,
    /// Linear irradiance of the indirect light (uniform, slightly stronger from above).
    pub ambient: f32,
    pub textures: Vec<Texture>,
    pub materials: Vec<Material>,
    /// Points of interest (object tops, posters) that cameras look at, world metres.
    pub interest_points_m: Vec<V3>,
    bvh: Bvh,
    /// One per light, same order.
    shadow_maps: Vec<ShadowMap>,
}

/// What a ray hit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum HitKind {
    /// Room face: 0 floor, 1 ceiling, 2..6 walls as in [`RoomMaterials::walls`].
    Room(u8),
    /// Solid index and part (cuboid: face `2 * axis + positive`; cylinder: 0 side, 1 bottom,
    /// 2 top).
    Solid(u32, u8),
}

/// A ray hit: `origin + t dir` (with `dir` as given, not necessarily unit).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    pub t: f32,
    pub kind: HitKind,
}

/// The surface at a hit, for shading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Surface {
    pub point_m: V3,
    /// Unit normal, facing the ray's origin side.
    pub normal: V3,
    pub material: usize,
    /// Texture coordinates in tiles (1.0 = one texture tile).
    pub uv: (f32, f32),
    /// Texture tiles per metre along the surface (for the mip level).
    pub tiles_per_m: f32,
    /// The solid's index, `None` on the room's faces.
    pub solid: Option<u32>,
}

/// The parts a scene is assembled from (see [`Scene`] for the meaning of each).
#[derive(Debug, Clone, Default)]
pub struct SceneParts {
    pub room_size_m: V3,
    pub room_materials: RoomMaterials,
    pub solids: Vec<Solid>,
    pub lights: Vec<Light>,
    pub ambient: f32,
    pub textures: Vec<Texture>,
    pub materials: Vec<Material>,
    pub interest_points_m: Vec<V3>,
}

impl Scene {
    /// Assembles a scene and builds its BVH and shadow maps (`shadow_map_resolution` texels
    /// per cube-face side). Out-of-range material and texture indices are clamped to the last
    /// entry (the generator never makes them); empty lists get one grey material.
    pub fn new(parts: SceneParts, shadow_map_resolution: usize) -> Scene {
        let SceneParts {
            room_size_m,
            room_materials,
            solids,
            lights,
            ambient,
            textures,
            mut materials,
            interest_points_m,
        } = parts;
        let textures = if textures.is_empty() {
            vec![Texture::uniform([0.7; 3])]
        } else {
            textures
        };
        if materials.is_empty() {
            materials.push(Material::textured(0, 1.0));
        }
        for m in &mut materials {
            m.texture = m.texture.min(textures.len() - 1);
        }
        let last_material = materials.len() - 1;
        let clamp = |i: usize| i.min(last_material);
        let room_materials = RoomMaterials {
            floor: clamp(room_materials.floor),
            ceiling: clamp(room_materials.ceiling),
            walls: room_materials.walls.map(clamp),
        };
        let solids: Vec<Solid> = solids
            .into_iter()
            .map(|s| Solid {
                material: clamp(s.material),
                ..s
            })
            .collect();
        let boxes: Vec<Aabb> = solids.iter().map(Solid::bounds).collect();
        let bvh = Bvh::build(&boxes);
        let shadow_maps = lights
            .iter()
            .map(|light| ShadowMap::build(light.position_m, &solids, &bvh, shadow_map_resolution))
            .collect();
        Scene {
            room_size_m,
            room_materials,
            bvh,
            shadow_maps,
            solids,
            lights,
            ambient,
            textures,
            materials,
            interest_points_m,
        }
    }

    /// Whether a world point is inside the room.
    pub fn contains(&self, p: V3) -> bool {
        let s = self.room_size_m;
        p.x > 0.0 && p.y > 0.0 && p.z > 0.0 && p.x < s.x && p.y < s.y && p.z < s.z
    }

    /// The closest hit of a ray starting inside the room (`None` if it starts outside).
    pub fn intersect(&self, origin: V3, dir: V3) -> Option<Hit> {
        let (t_room, face) = self.room_exit(origin, dir)?;
        let solid = self.bvh.closest(origin, dir, 0.0, t_room, |i, t_max| {
            self.solids[i as usize].intersect(origin, dir, t_max)
        });
        Some(match solid {
            Some((t, i, part)) => Hit {
                t,
                kind: HitKind::Solid(i, part),
            },
            None => Hit {
                t: t_room,
                kind: HitKind::Room(face),
            },
        })
    }

    /// The lit fraction in [0, 1] of a surface point as seen from light `light` (shadow map
    /// look-up; see [`ShadowMap::visibility`]).
    #[inline]
    pub fn light_visibility(&self, light: usize, surface: &Surface) -> f32 {
        self.shadow_maps
            .get(light)
            .map_or(1.0, |map| map.visibility(surface.point_m, surface.solid))
    }

    /// The closest hit of a ray from `origin` (inside the room) testing only the solids in
    /// `candidates`; `local_origins[i]` is `origin` in solid i's frame
    /// ([`Solid::local_origin`]). The per-frame tile culling of the renderer supplies both.
    #[inline]
    pub fn intersect_candidates(
        &self,
        origin: V3,
        dir: V3,
        candidates: &[u32],
        local_origins: &[V3],
    ) -> Option<Hit> {
        let (mut t_max, face) = self.room_exit(origin, dir)?;
        let mut kind = HitKind::Room(face);
        for &i in candidates {
            let solid = &self.solids[i as usize];
            if let Some((t, part)) =
                solid.intersect_from_local(local_origins[i as usize], dir, t_max)
            {
                t_max = t;
                kind = HitKind::Solid(i, part);
            }
        }
        Some(Hit { t: t_max, kind })
    }

    /// Where a ray from inside leaves the room: (t, face), faces as in [`HitKind::Room`].
    fn room_exit(&self, o: V3, d: V3) -> Option<(f32, u8)> {
        if !self.contains(o) {
            return None;
        }
        let s = self.room_size_m;
        // Per axis, the wall the ray heads for; faces: z-: 0, z+: 1, x-: 2, x+: 3, y-: 4, y+: 5.
        let axis_exit = |o: f32, d: f32, size: f32, neg: u8, pos: u8| -> (f32, u8) {
            if d > 0.0 {
                ((size - o) / d, pos)
            } else if d < 0.0 {
                (-o / d, neg)
            } else {
                (f32::INFINITY, pos)
            }
        };
        let candidates = [
            axis_exit(o.z, d.z, s.z, 0, 1),
            axis_exit(o.x, d.x, s.x, 2, 3),
            axis_exit(o.y, d.y, s.y, 4, 5),
        ];
        candidates
            .into_iter()
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .filter(|(t, _)| t.is_finite())
    }

    /// The surface at a hit of the ray `origin + t dir`.
    pub fn surface(&self, origin: V3, dir: V3, hit: &Hit) -> Surface {
        let point_m = origin + dir * hit.t;
        match hit.kind {
            HitKind::Room(face) => self.room_surface(point_m, face),
            HitKind::Solid(i, part) => {
                let solid = &self.solids[i as usize];
                let mapping = self.materials[solid.material].mapping;
                Surface {
                    solid: Some(i),
                    ..solid.surface(point_m, part, mapping)
                }
            }
        }
    }

    fn room_surface(&self, p: V3, face: u8) -> Surface {
        let m = &self.room_materials;
        let (normal, material, a, b) = match face {
            0 => (V3::new(0.0, 0.0, 1.0), m.floor, p.x, p.y),
            1 => (V3::new(0.0, 0.0, -1.0), m.ceiling, p.x, p.y),
            2 => (V3::new(1.0, 0.0, 0.0), m.walls[0], p.y, -p.z),
            3 => (V3::new(-1.0, 0.0, 0.0), m.walls[1], -p.y, -p.z),
            4 => (V3::new(0.0, 1.0, 0.0), m.walls[2], -p.x, -p.z),
            _ => (V3::new(0.0, -1.0, 0.0), m.walls[3], p.x, -p.z),
        };
        let tiles_per_m = match self.materials[material].mapping {
            UvMapping::World { metres_per_tile } => 1.0 / metres_per_tile,
            UvMapping::Fit => 1.0 / self.room_size_m.x.max(self.room_size_m.y),
        };
        Surface {
            point_m: p,
            normal,
            material,
            uv: (a * tiles_per_m, b * tiles_per_m),
            tiles_per_m,
            solid: None,
        }
    }
}

impl Solid {
    /// A world-space box containing the solid.
    pub fn bounds(&self) -> Aabb {
        let half = match self.shape {
            Shape::Cuboid { half_extents_m } => half_extents_m,
            Shape::Cylinder {
                radius_m,
                half_height_m,
            } => V3::new(radius_m, radius_m, half_height_m),
        };
        let r = &self.local_to_world;
        let abs_row = |row: V3| V3::new(row.x.abs(), row.y.abs(), row.z.abs()).dot(half);
        let extent = V3::new(abs_row(r.rows[0]), abs_row(r.rows[1]), abs_row(r.rows[2]));
        Aabb {
            min: self.centre_m - extent,
            max: self.centre_m + extent,
        }
    }

    /// The entry hit (t, part) of the ray `origin + t dir` with t in (0, `t_max`).
    #[inline]
    pub fn intersect(&self, origin: V3, dir: V3, t_max: f32) -> Option<(f32, u8)> {
        self.intersect_from_local(self.local_origin(origin), dir, t_max)
    }

    /// A world point in the solid's local frame.
    #[inline]
    pub fn local_origin(&self, origin: V3) -> V3 {
        self.local_to_world.apply_transpose(origin - self.centre_m)
    }

    /// [`Solid::intersect`] with the ray origin already in the local frame (rays of one
    /// camera share it).
    #[inline]
    pub fn intersect_from_local(&self, o: V3, dir: V3, t_max: f32) -> Option<(f32, u8)> {
        let d = self.local_to_world.apply_transpose(dir);
        let hit = match self.shape {
            Shape::Cuboid { half_extents_m } => intersect_cuboid(o, d, half_extents_m),
            Shape::Cylinder {
                radius_m,
                half_height_m,
            } => intersect_cylinder(o, d, radius_m, half_height_m),
        };
        hit.filter(|&(t, _)| t > 0.0 && t < t_max)
    }

    /// The surface at world point `p` on `part`.
    fn surface(&self, p: V3, part: u8, mapping: UvMapping) -> Surface {
        let local = self.local_to_world.apply_transpose(p - self.centre_m);
        let (normal_local, a, b, extent) = match self.shape {
            Shape::Cuboid { half_extents_m: h } => cuboid_face(local, part, h, mapping),
            Shape::Cylinder {
                radius_m,
                half_height_m,
            } => cylinder_part(local, part, radius_m, half_height_m, mapping),
        };
        let tiles_per_m = match mapping {
            UvMapping::World { metres_per_tile } => 1.0 / metres_per_tile,
            UvMapping::Fit => 1.0 / extent.max(1e-3),
        };
        let uv = match mapping {
            UvMapping::World { .. } => (a * tiles_per_m, b * tiles_per_m),
            UvMapping::Fit => (a, b),
        };
        Surface {
            point_m: p,
            normal: self.local_to_world.apply(normal_local),
            material: self.material,
            uv,
            tiles_per_m,
            solid: None,
        }
    }
}

/// Slab test against the box [-h, h]: (t, face) of the entry point, face = 2 * axis + positive.
#[inline]
fn intersect_cuboid(o: V3, d: V3, h: V3) -> Option<(f32, u8)> {
    let mut enter = f32::NEG_INFINITY;
    let mut exit = f32::INFINITY;
    let mut face = 0u8;
    for axis in 0..3 {
        let (oa, da, ha) = (o.get(axis), d.get(axis), h.get(axis));
        if da == 0.0 {
            if oa.abs() > ha {
                return None;
            }
            continue;
        }
        let inv = 1.0 / da;
        let (t0, t1) = ((-ha - oa) * inv, (ha - oa) * inv);
        let (near, far, near_face) = if t0 < t1 {
            (t0, t1, 2 * axis as u8)
        } else {
            (t1, t0, 2 * axis as u8 + 1)
        };
        if near > enter {
            enter = near;
            face = near_face;
        }
        exit = exit.min(far);
    }
    (enter <= exit && enter > 0.0).then_some((enter, face))
}

/// Entry hit of the closed cylinder x^2 + y^2 <= r^2, |z| <= hz: part 0 side, 1 bottom, 2 top.
#[inline]
fn intersect_cylinder(o: V3, d: V3, r: f32, hz: f32) -> Option<(f32, u8)> {
    let mut best: Option<(f32, u8)> = None;
    let a = d.x * d.x + d.y * d.y;
    if a > 0.0 {
        let b = o.x * d.x + o.y * d.y;
        let c = o.x * o.x + o.y * o.y - r * r;
        let disc = b * b - a * c;
        if disc >= 0.0 {
            let t = (-b - disc.sqrt()) / a;
            if t > 0.0 && (o.z + t * d.z).abs() <= hz {
                best = Some((t, 0));
            }
        }
    }
    if d.z != 0.0 {
        for (z, part) in [(-hz, 1u8), (hz, 2u8)] {
            let t = (z - o.z) / d.z;
            let (x, y) = (o.x + t * d.x, o.y + t * d.y);
            if t > 0.0 && x * x + y * y <= r * r && best.is_none_or(|(bt, _)| t < bt) {
                best = Some((t, part));
            }
        }
    }
    best
}

/// (local normal, texture coordinate a, b, face extent for `Fit`) of a cuboid face. Vertical
/// faces run `b` downwards so that textures stand upright.
fn cuboid_face(p: V3, face: u8, h: V3, mapping: UvMapping) -> (V3, f32, f32, f32) {
    let axis = (face / 2) as usize;
    let sign = if face % 2 == 1 { 1.0 } else { -1.0 };
    let mut normal = V3::ZERO;
    match axis {
        0 => normal.x = sign,
        1 => normal.y = sign,
        _ => normal.z = sign,
    }
    let (a, b, ha, hb) = match axis {
        0 => (p.y * sign, -p.z, h.y, h.z),
        1 => (-p.x * sign, -p.z, h.x, h.z),
        _ => (p.x, p.y, h.x, h.y),
    };
    match mapping {
        UvMapping::World { .. } => (normal, a, b, 0.0),
        UvMapping::Fit => (
            normal,
            (a + ha) / (2.0 * ha),
            (b + hb) / (2.0 * hb),
            2.0 * ha.max(hb),
        ),
    }
}

fn cylinder_part(p: V3, part: u8, r: f32, hz: f32, mapping: UvMapping) -> (V3, f32, f32, f32) {
    match part {
        0 => {
            let angle = p.y.atan2(p.x);
            let normal = V3::new(p.x, p.y, 0.0).normalized();
            match mapping {
                UvMapping::World { .. } => (normal, angle * r, -p.z, 0.0),
                UvMapping::Fit => (
                    normal,
                    angle / std::f32::consts::TAU + 0.5,
                    (hz - p.z) / (2.0 * hz),
                    std::f32::consts::TAU * r,
                ),
            }
        }
        _ => {
            let normal = V3::new(0.0, 0.0, if part == 2 { 1.0 } else { -1.0 });
            match mapping {
                UvMapping::World { .. } => (normal, p.x, p.y, 0.0),
                UvMapping::Fit => (
                    normal,
                    (p.x + r) / (2.0 * r),
                    (p.y + r) / (2.0 * r),
                    2.0 * r,
                ),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn empty_room() -> Scene {
        let rm = RoomMaterials {
            floor: 0,
            ceiling: 0,
            walls: [0; 4],
        };
        let parts = SceneParts {
            room_size_m: V3::new(4.0, 5.0, 3.0),
            room_materials: rm,
            ambient: 0.3,
            ..Default::default()
        };
        Scene::new(parts, 16)
    }

    #[test]
    fn room_exit_picks_the_nearest_face() {
        let scene = empty_room();
        let hit = scene
            .intersect(V3::new(1.0, 1.0, 1.5), V3::new(0.0, 1.0, 0.0))
            .unwrap();
        assert_eq!(hit.kind, HitKind::Room(5));
        assert!((hit.t - 4.0).abs() < 1e-6);
        let down = scene
            .intersect(V3::new(1.0, 1.0, 1.5), V3::new(0.1, 0.0, -1.0))
            .unwrap();
        assert_eq!(down.kind, HitKind::Room(0));
        assert!((down.t - 1.5).abs() < 1e-6);
        assert!(scene.intersect(V3::new(-1.0, 1.0, 1.0), V3::Z).is_none());
    }

    #[test]
    fn rotated_cuboid_and_cylinder_hits() {
        let cube = Solid {
            shape: Shape::Cuboid {
                half_extents_m: V3::new(0.5, 0.5, 0.5),
            },
            local_to_world: M3::yaw(std::f32::consts::FRAC_PI_4),
            centre_m: V3::new(3.0, 0.0, 0.0),
            material: 0,
            casts_shadow: true,
        };
        // Rotated 45 degrees about z, the box's edge points at the ray: entry at 3 - sqrt(0.5).
        let (t, _) = cube
            .intersect(V3::ZERO, V3::new(1.0, 0.0, 0.0), 10.0)
            .unwrap();
        assert!((t - (3.0 - 0.5f32.sqrt())).abs() < 1e-5, "{t}");
        let s = cube.surface(
            V3::new(t, 0.0, 0.0),
            cube.intersect(V3::ZERO, V3::new(1.0, 0.0, 0.0), 10.0)
                .unwrap()
                .1,
            UvMapping::Fit,
        );
        assert!(s.normal.x < 0.0 && (s.normal.norm() - 1.0).abs() < 1e-5);
        let can = Solid {
            shape: Shape::Cylinder {
                radius_m: 0.5,
                half_height_m: 1.0,
            },
            ..cube
        };
        let (t, part) = can
            .intersect(V3::ZERO, V3::new(1.0, 0.0, 0.0), 10.0)
            .unwrap();
        assert!((t - 2.5).abs() < 1e-5 && part == 0);
        let (t, part) = can
            .intersect(V3::new(3.0, 0.2, 5.0), V3::new(0.0, 0.0, -1.0), 10.0)
            .unwrap();
        assert!((t - 4.0).abs() < 1e-5 && part == 2);
        assert!(can
            .intersect(V3::ZERO, V3::new(1.0, 0.0, 0.0), 2.0)
            .is_none());
    }
}
