//! Shadow cube maps: for each light, the first shadow-casting solid seen in every direction,
//! traced once per scene, so that shading a pixel costs a few table look-ups instead of a
//! shadow ray through the BVH (the scene is static; hundreds of frames share the maps).
//!
//! Each texel keeps the distance (metres) to the first solid hit and that solid's index. A
//! point is lit by a texel when the texel saw the point's own solid (solids are convex, so a
//! solid never shadows itself where it faces the light, and no depth bias is needed there) or
//! nothing nearer than the point minus a small bias. Four texels are blended bilinearly
//! (percentage-closer filtering), which also softens shadow edges a little.

use rayon::prelude::*;

use super::bvh::Bvh;
use super::math::{block_index, V3};
use super::scene::Solid;

/// Texels per cube-face side.
pub const SHADOW_MAP_RESOLUTION: usize = 512;
/// Depth bias (metres) against receivers that touch another solid (a book beside a book).
const BIAS_M: f32 = 0.02;
/// No solid in this direction; also stored for solids beyond the 16-bit range (scenes hold a
/// few hundred), which then rely on the depth bias alone against self-shadowing.
const NONE: u16 = u16::MAX;
/// Distances are stored in millimetres; this means "nothing" (65.5 m, beyond any room).
const FAR_MM: u16 = u16::MAX;

/// The shadow cube map of one light.
#[derive(Debug, Clone)]
pub struct ShadowMap {
    pub light_m: V3,
    resolution: usize,
    /// Per face (+x, -x, +y, -y, +z, -z), `[t][s]` in 4x4 blocks ([`block_index`]):
    /// (distance in mm, solid index). 4 bytes a texel: the look-ups miss the cache less.
    texels: Vec<(u16, u16)>,
}

impl ShadowMap {
    /// Traces the map of a light at `light_m` over the shadow-casting `solids` (indexed by `bvh`).
    pub fn build(light_m: V3, solids: &[Solid], bvh: &Bvh, resolution: usize) -> ShadowMap {
        let r = resolution.max(4).next_multiple_of(4);
        let texels = (0..6 * r * r)
            .into_par_iter()
            .with_min_len(r)
            .map(|i| {
                // Texels are stored in 4x4 blocks (see `block_index`): decode (face, t, s).
                let (face, within_face) = (i / (r * r), i % (r * r));
                let (block, within) = (within_face / 16, within_face % 16);
                let s = (block % (r / 4)) * 4 + within % 4;
                let t = (block / (r / 4)) * 4 + within / 4;
                let sc = (s as f32 + 0.5) / r as f32 * 2.0 - 1.0;
                let tc = (t as f32 + 0.5) / r as f32 * 2.0 - 1.0;
                let dir = face_direction(face, sc, tc);
                let hit = bvh.closest(light_m, dir, 0.0, f32::INFINITY, |k, t_max| {
                    let solid = &solids[k as usize];
                    if solid.casts_shadow {
                        solid.intersect(light_m, dir, t_max)
                    } else {
                        None
                    }
                });
                match hit {
                    Some((t, k, _)) => {
                        let mm = (t * dir.norm() * 1000.0).min(FAR_MM as f32 - 1.0) as u16;
                        (mm, u16::try_from(k).unwrap_or(NONE))
                    }
                    None => (FAR_MM, NONE),
                }
            })
            .collect();
        ShadowMap {
            light_m,
            resolution: r,
            texels,
        }
    }

    /// The lit fraction in [0, 1] of world point `point_m` lying on solid `solid` (`None` for
    /// the room's faces, which cast no shadow inside the convex room).
    #[inline]
    pub fn visibility(&self, point_m: V3, solid: Option<u32>) -> f32 {
        let d = point_m - self.light_m;
        let distance = d.norm();
        let (face, sc, tc) = face_coordinates(d);
        let r = self.resolution;
        let x = (sc + 1.0) * 0.5 * r as f32 - 0.5;
        let y = (tc + 1.0) * 0.5 * r as f32 - 0.5;
        let (x0, y0) = (x.max(0.0) as usize, y.max(0.0) as usize);
        let (fx, fy) = (
            (x - x0 as f32).clamp(0.0, 1.0),
            (y - y0 as f32).clamp(0.0, 1.0),
        );
        let (x0, y0) = (x0.min(r - 1), y0.min(r - 1));
        let (x1, y1) = ((x0 + 1).min(r - 1), (y0 + 1).min(r - 1));
        let own = solid
            .and_then(|k| u16::try_from(k).ok())
            .unwrap_or(NONE - 1);
        let limit_mm = (distance - BIAS_M - distance * 2.0 / r as f32) * 1000.0;
        let base = face * r * r;
        let lit = |xi: usize, yi: usize| -> f32 {
            let (t_mm, k) = self.texels[base + block_index(xi, yi, r)];
            if k == own || t_mm as f32 >= limit_mm {
                1.0
            } else {
                0.0
            }
        };
        let top = lit(x0, y0) * (1.0 - fx) + lit(x1, y0) * fx;
        let bottom = lit(x0, y1) * (1.0 - fx) + lit(x1, y1) * fx;
        top * (1.0 - fy) + bottom * fy
    }
}

/// The (unnormalised) direction of face coordinates (s, t) in [-1, 1] on cube face `face`.
fn face_direction(face: usize, s: f32, t: f32) -> V3 {
    match face {
        0 => V3::new(1.0, s, t),
        1 => V3::new(-1.0, s, t),
        2 => V3::new(s, 1.0, t),
        3 => V3::new(s, -1.0, t),
        4 => V3::new(s, t, 1.0),
        _ => V3::new(s, t, -1.0),
    }
}

/// The cube face of direction `d` and its face coordinates (inverse of [`face_direction`]).
#[inline]
fn face_coordinates(d: V3) -> (usize, f32, f32) {
    let (ax, ay, az) = (d.x.abs(), d.y.abs(), d.z.abs());
    if ax >= ay && ax >= az {
        let inv = 1.0 / ax.max(1e-12);
        (if d.x > 0.0 { 0 } else { 1 }, d.y * inv, d.z * inv)
    } else if ay >= az {
        let inv = 1.0 / ay.max(1e-12);
        (if d.y > 0.0 { 2 } else { 3 }, d.x * inv, d.z * inv)
    } else {
        let inv = 1.0 / az.max(1e-12);
        (if d.z > 0.0 { 4 } else { 5 }, d.x * inv, d.y * inv)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::bvh::Bvh;
    use crate::synth::math::M3;
    use crate::synth::scene::Shape;

    #[test]
    fn face_coordinates_invert_face_direction() {
        for face in 0..6 {
            let d = face_direction(face, 0.3, -0.7) * 2.5;
            let (f, s, t) = face_coordinates(d);
            assert_eq!(f, face);
            assert!((s - 0.3).abs() < 1e-6 && (t + 0.7).abs() < 1e-6);
        }
    }

    #[test]
    fn a_box_shadows_the_floor_below_it_but_not_itself() {
        let table = Solid {
            shape: Shape::Cuboid {
                half_extents_m: V3::new(0.5, 0.5, 0.02),
            },
            local_to_world: M3::IDENTITY,
            centre_m: V3::new(0.0, 0.0, 1.0),
            material: 0,
            casts_shadow: true,
        };
        let solids = [table];
        let bvh = Bvh::build(&[table.bounds()]);
        let map = ShadowMap::build(V3::new(0.0, 0.0, 2.5), &solids, &bvh, 128);
        assert_eq!(map.visibility(V3::new(0.0, 0.0, 0.0), None), 0.0);
        assert_eq!(map.visibility(V3::new(2.0, 0.0, 0.0), None), 1.0);
        assert_eq!(map.visibility(V3::new(0.2, 0.1, 1.02), Some(0)), 1.0);
    }
}
