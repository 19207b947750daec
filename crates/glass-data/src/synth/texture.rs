//! Procedural textures with mip-maps.
//!
//! A texture is a square image of albedo (`size x size` texels, row-major, row = v), generated
//! once per scene from a [`TextureSpec`] in linear light, mip-mapped, stored as 16-bit linear
//! values (half the memory of f32 texels, no decoding table) and sampled trilinearly with a
//! mip level chosen from the pixel footprint, so that fine stripes fade to their mean colour
//! at a distance instead of aliasing. Tiling kinds (plaster, wood, tiles, stripes, bricks, motifs,
//! carpet, plain, and for the wide variety concrete, woven fabric, plaid, chevron parquet,
//! hexagonal tiles and terrazzo) are seamless; the tiles, stripes, bricks, motifs, plaid and
//! hexagons are the deliberately repetitive patterns on which appearance-only matching is
//! ambiguous. Posters and pictures are unique and clamped.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::math::{block_index, floor_fast, lerp, log2_approx, smoothstep};

/// A colour in sRGB, each channel in [0, 1].
pub type Srgb = [f32; 3];

/// How texture coordinates outside [0, 1) are treated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wrap {
    /// Tiles seamlessly (repetitive surfaces).
    Repeat,
    /// Clamps to the border (posters: one picture per face).
    Clamp,
}

/// What a texture looks like; every colour is sRGB and every count is per texture tile.
#[derive(Debug, Clone, PartialEq)]
pub enum TextureSpec {
    /// Painted plaster: low-contrast cloudy noise.
    Plaster {
        base: Srgb,
        contrast: f32,
        seed: u32,
    },
    /// Wooden planks along v, `planks` across the tile, with grain and seams.
    Wood { base: Srgb, planks: u32, seed: u32 },
    /// Square tiles with grout lines, optionally a two-colour checkerboard.
    Tiles {
        tiles: u32,
        colour_a: Srgb,
        colour_b: Srgb,
        grout: Srgb,
        grout_width: f32,
        seed: u32,
    },
    /// Vertical wallpaper stripes of two colours with a thin pinstripe.
    Stripes {
        stripes: u32,
        colour_a: Srgb,
        colour_b: Srgb,
        duty: f32,
        seed: u32,
    },
    /// Running-bond bricks with mortar.
    Bricks {
        rows: u32,
        brick: Srgb,
        mortar: Srgb,
        seed: u32,
    },
    /// A grid of identical motifs (dots, diamonds or crosses) on a background.
    Motif {
        cells: u32,
        background: Srgb,
        ink: Srgb,
        shape: MotifShape,
        seed: u32,
    },
    /// Carpet: fine speckled noise.
    Carpet { base: Srgb, seed: u32 },
    /// Nearly uniform paint or laminate with faint noise.
    Plain { base: Srgb, seed: u32 },
    /// A unique picture: background, shapes and lines of "text"; clamped, not tiled.
    Poster { seed: u32 },
    /// Cast concrete: cloudy grey with pores and a formwork seam along the tile's edge.
    Concrete { base: Srgb, seed: u32 },
    /// Plain-weave fabric: interlaced threads of two colours, `threads` each way per tile.
    Weave {
        warp: Srgb,
        weft: Srgb,
        threads: u32,
        seed: u32,
    },
    /// Tartan: the same sequence of coloured bands across and along, `repeats` per tile.
    Plaid {
        colours: [Srgb; 3],
        repeats: u32,
        seed: u32,
    },
    /// Chevron parquet: `columns` columns (even) of planks slanted at 45 degrees, alternately
    /// up and down, `rows` planks per column and tile.
    Chevron {
        base: Srgb,
        columns: u32,
        rows: u32,
        seed: u32,
    },
    /// Hexagonal tiles with grout, `cells` across the tile (rows chosen to keep them nearly
    /// regular), optionally two colours.
    HexTiles {
        cells: u32,
        colour_a: Srgb,
        colour_b: Srgb,
        grout: Srgb,
        seed: u32,
    },
    /// Terrazzo: stone chips of two colours in a cement matrix.
    Terrazzo {
        base: Srgb,
        chips: [Srgb; 2],
        seed: u32,
    },
    /// A unique painting in a frame (a landscape or colour fields); clamped, not tiled.
    Picture { seed: u32 },
}

/// The motif of [`TextureSpec::Motif`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MotifShape {
    Dot,
    Diamond,
    Cross,
}

/// A mip-mapped texture of linear albedo.
#[derive(Debug, Clone)]
pub struct Texture {
    /// Level 0 first; level `l` is `size >> l` texels square.
    levels: Vec<MipLevel>,
    wrap: Wrap,
}

#[derive(Debug, Clone)]
struct MipLevel {
    size: usize,
    /// Linear albedo x 65535 (4th value unused, for alignment), in 4x4 blocks
    /// ([`block_index`]).
    texels: Vec<[u16; 4]>,
}

impl Texture {
    /// Generates a texture of `size x size` texels (`size` is rounded up to a power of two).
    pub fn generate(spec: &TextureSpec, size: usize) -> Texture {
        let size = size.max(4).next_power_of_two();
        let (texels, wrap) = match spec {
            TextureSpec::Poster { seed } => (paint_poster(size, *seed), Wrap::Clamp),
            TextureSpec::Picture { seed } => (paint_picture(size, *seed), Wrap::Clamp),
            _ => (tiling_texels(spec, size), Wrap::Repeat),
        };
        Texture::from_level0(size, texels, wrap)
    }

    /// A texture of one colour (tests, emissive fixtures).
    pub fn uniform(colour: Srgb) -> Texture {
        Texture::from_level0(1, vec![srgb_to_linear(colour)], Wrap::Repeat)
    }

    fn from_level0(size: usize, texels: Vec<[f32; 3]>, wrap: Wrap) -> Texture {
        let mut linear = vec![(size, texels)];
        while let Some((n, last)) = linear.last() {
            if *n == 1 {
                break;
            }
            let half = half_size(*n, last);
            linear.push((*n / 2, half));
        }
        let levels = linear
            .into_iter()
            .map(|(size, texels)| {
                let q = |x: f32| (x.clamp(0.0, 1.0) * 65535.0 + 0.5) as u16;
                let mut blocked = vec![[0u16; 4]; size * size];
                for (i, c) in texels.iter().enumerate() {
                    blocked[block_index(i % size, i / size, size)] = [q(c[0]), q(c[1]), q(c[2]), 0];
                }
                MipLevel {
                    size,
                    texels: blocked,
                }
            })
            .collect();
        Texture { levels, wrap }
    }

    /// Level-0 width (= height) in texels.
    pub fn size(&self) -> usize {
        self.levels[0].size
    }

    /// Mean linear albedo (the coarsest mip level).
    pub fn mean(&self) -> [f32; 3] {
        let t = self.levels[self.levels.len() - 1].texels[0];
        [t[0], t[1], t[2]].map(|c| c as f32 / 65535.0)
    }

    /// Linear albedo at texture coordinates (`u`, `v`) (1.0 = one texture tile) for a pixel
    /// that covers `footprint_texels` level-0 texels: trilinear between the two mip levels
    /// around log2(footprint).
    #[inline]
    pub fn sample(&self, u: f32, v: f32, footprint_texels: f32) -> [f32; 3] {
        let max_level = (self.levels.len() - 1) as f32;
        let lambda = log2_approx(footprint_texels.max(1.0)).min(max_level);
        let l0 = floor_fast(lambda);
        // Blend two levels only in the middle of the interval; near a level, that level alone
        // (half the fetches; the seam this leaves is invisible after the camera blur).
        let frac = ((lambda - l0 - 0.25) * 2.0).clamp(0.0, 1.0);
        if frac <= 0.0 || l0 >= max_level {
            return self.levels[l0 as usize].bilinear(u, v, self.wrap);
        }
        if frac >= 1.0 {
            return self.levels[l0 as usize + 1].bilinear(u, v, self.wrap);
        }
        let a = self.levels[l0 as usize].bilinear(u, v, self.wrap);
        let b = self.levels[l0 as usize + 1].bilinear(u, v, self.wrap);
        [
            lerp(a[0], b[0], frac),
            lerp(a[1], b[1], frac),
            lerp(a[2], b[2], frac),
        ]
    }
}

/// The next mip level of a `size x size` linear image: 2x2 box filter.
fn half_size(size: usize, texels: &[[f32; 3]]) -> Vec<[f32; 3]> {
    let half = size / 2;
    let mut out = Vec::with_capacity(half * half);
    for y in 0..half {
        for x in 0..half {
            let mut sum = [0.0f32; 3];
            for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                let t = texels[(2 * y + dy) * size + 2 * x + dx];
                for c in 0..3 {
                    sum[c] += 0.25 * t[c];
                }
            }
            out.push(sum);
        }
    }
    out
}

impl MipLevel {
    #[inline]
    fn bilinear(&self, u: f32, v: f32, wrap: Wrap) -> [f32; 3] {
        let n = self.size as i32;
        let x = u * n as f32 - 0.5;
        let y = v * n as f32 - 0.5;
        // Integer floor without a libm call (|x| stays far below 2^31).
        let (xi, yi) = (x as i32, y as i32);
        let (x0, y0) = (xi - (xi as f32 > x) as i32, yi - (yi as f32 > y) as i32);
        let (fx, fy) = (x - x0 as f32, y - y0 as f32);
        // Sizes are powers of two: wrapping is a mask.
        let index = |i: i32| -> usize {
            match wrap {
                Wrap::Repeat => (i & (n - 1)) as usize,
                Wrap::Clamp => i.clamp(0, n - 1) as usize,
            }
        };
        let (xa, xb, ya, yb) = (index(x0), index(x0 + 1), index(y0), index(y0 + 1));
        let at = |x: usize, y: usize| self.texels[block_index(x, y, self.size)];
        let (p, q, r, s) = (at(xa, ya), at(xb, ya), at(xa, yb), at(xb, yb));
        let mut out = [0.0f32; 3];
        for c in 0..3 {
            let top = lerp(p[c] as f32, q[c] as f32, fx);
            let bottom = lerp(r[c] as f32, s[c] as f32, fx);
            out[c] = lerp(top, bottom, fy) * (1.0 / 65535.0);
        }
        out
    }
}

/// The linear albedo of a tiling texture, `size x size` texels, row-major.
fn tiling_texels(spec: &TextureSpec, size: usize) -> Vec<[f32; 3]> {
    (0..size * size)
        .into_par_iter()
        .with_min_len(size)
        .map(|i| {
            let x = ((i % size) as f32 + 0.5) / size as f32;
            let y = ((i / size) as f32 + 0.5) / size as f32;
            srgb_to_linear(texel_srgb(spec, x, y))
        })
        .collect()
}

/// sRGB (gamma 2.2 approximation) to linear light.
#[inline]
pub fn srgb_to_linear(c: Srgb) -> [f32; 3] {
    [c[0].powf(2.2), c[1].powf(2.2), c[2].powf(2.2)]
}

/// The sRGB colour of a tiling texture at (x, y) in [0, 1)^2 (one tile).
fn texel_srgb(spec: &TextureSpec, x: f32, y: f32) -> Srgb {
    match *spec {
        TextureSpec::Plaster {
            base,
            contrast,
            seed,
        } => {
            let n = fbm(x, y, 4, 5, seed) - 0.5;
            let grain = hash_unit((x * 4096.0) as i32, (y * 4096.0) as i32, seed ^ 0x55) - 0.5;
            scale(base, 1.0 + contrast * n + 0.03 * grain)
        }
        TextureSpec::Wood { base, planks, seed } => wood(base, planks.max(1), seed, x, y),
        TextureSpec::Tiles {
            tiles,
            colour_a,
            colour_b,
            grout,
            grout_width,
            seed,
        } => {
            let n = tiles.max(1) as f32;
            let (cx, cy) = ((x * n).floor(), (y * n).floor());
            let (fx, fy) = (x * n - cx, y * n - cy);
            let edge = fx.min(1.0 - fx).min(fy.min(1.0 - fy));
            if edge < grout_width * 0.5 {
                return grout;
            }
            let checker = (cx as i32 + cy as i32) % 2 == 0;
            let colour = if checker { colour_a } else { colour_b };
            let mottle = fbm(x, y, 8, 3, seed) - 0.5;
            scale(colour, 1.0 + 0.12 * mottle)
        }
        TextureSpec::Stripes {
            stripes,
            colour_a,
            colour_b,
            duty,
            seed,
        } => {
            let s = x * stripes.max(1) as f32;
            let f = s - s.floor();
            let mut colour = if f < duty { colour_a } else { colour_b };
            if (f - duty * 0.5).abs() < 0.03 {
                colour = scale(colour_b, 0.8);
            }
            scale(colour, 1.0 + 0.05 * (fbm(x, y, 4, 3, seed) - 0.5))
        }
        TextureSpec::Bricks {
            rows,
            brick,
            mortar,
            seed,
        } => bricks(rows.max(1), brick, mortar, seed, x, y),
        TextureSpec::Motif {
            cells,
            background,
            ink,
            shape,
            seed,
        } => {
            let n = cells.max(1) as f32;
            let (fx, fy) = (x * n - (x * n).floor() - 0.5, y * n - (y * n).floor() - 0.5);
            let inside = match shape {
                MotifShape::Dot => fx * fx + fy * fy < 0.09,
                MotifShape::Diamond => fx.abs() + fy.abs() < 0.3,
                MotifShape::Cross => {
                    (fx.abs() < 0.07 || fy.abs() < 0.07) && fx.abs().max(fy.abs()) < 0.35
                }
            };
            let colour = if inside { ink } else { background };
            scale(colour, 1.0 + 0.05 * (fbm(x, y, 4, 3, seed) - 0.5))
        }
        TextureSpec::Carpet { base, seed } => {
            let coarse = fbm(x, y, 16, 3, seed) - 0.5;
            let fine = hash_unit((x * 512.0) as i32, (y * 512.0) as i32, seed) - 0.5;
            scale(base, 1.0 + 0.25 * coarse + 0.35 * fine)
        }
        TextureSpec::Plain { base, seed } => {
            scale(base, 1.0 + 0.06 * (fbm(x, y, 2, 3, seed) - 0.5))
        }
        TextureSpec::Concrete { base, seed } => concrete(base, seed, x, y),
        TextureSpec::Weave {
            warp,
            weft,
            threads,
            seed,
        } => weave(warp, weft, threads.max(1), seed, x, y),
        TextureSpec::Plaid {
            colours,
            repeats,
            seed,
        } => plaid(&colours, repeats.max(1), seed, x, y),
        TextureSpec::Chevron {
            base,
            columns,
            rows,
            seed,
        } => chevron(
            base,
            columns.max(1).next_multiple_of(2),
            rows.max(1),
            seed,
            x,
            y,
        ),
        TextureSpec::HexTiles {
            cells,
            colour_a,
            colour_b,
            grout,
            seed,
        } => hex_tiles(cells.max(1), colour_a, colour_b, grout, seed, x, y),
        TextureSpec::Terrazzo { base, chips, seed } => terrazzo(base, &chips, seed, x, y),
        // Posters and pictures are painted whole by `paint_poster` and `paint_picture`; this
        // value is never used.
        TextureSpec::Poster { .. } | TextureSpec::Picture { .. } => [0.5; 3],
    }
}

fn concrete(base: Srgb, seed: u32, x: f32, y: f32) -> Srgb {
    let cloud = fbm(x, y, 4, 5, seed) - 0.5;
    let fine = hash_unit((x * 2048.0) as i32, (y * 2048.0) as i32, seed ^ 0x77) - 0.5;
    // Pores: a few dark texel clusters on a 256 grid.
    let pore = hash_unit((x * 256.0) as i32, (y * 256.0) as i32, seed ^ 0x1234) > 0.985;
    // The formwork seam: a thin darker line along the tile's bottom edge.
    let seam = y.min(1.0 - y) < 0.004;
    let k = 1.0 + 0.22 * cloud + 0.06 * fine - if pore { 0.35 } else { 0.0 };
    scale(base, if seam { k * 0.7 } else { k })
}

fn weave(warp: Srgb, weft: Srgb, threads: u32, seed: u32, x: f32, y: f32) -> Srgb {
    let n = threads as f32;
    let (ix, iy) = ((x * n).floor(), (y * n).floor());
    let (fx, fy) = (x * n - ix, y * n - iy);
    // Plain weave: the warp (vertical threads) is on top where the cell parity is even.
    let warp_on_top = (ix as i32 + iy as i32) % 2 == 0;
    let (colour, across) = if warp_on_top { (warp, fx) } else { (weft, fy) };
    let profile = 0.72 + 0.28 * (across * std::f32::consts::PI).sin();
    let fibre = hash_unit((x * 1024.0) as i32, (y * 1024.0) as i32, seed) - 0.5;
    let slub = fbm(x, y, 8, 2, seed ^ 0x51) - 0.5;
    scale(colour, profile * (1.0 + 0.1 * fibre + 0.12 * slub))
}

/// The band colour (0, 1 or 2) at `t` in one plaid repeat: six bands of seeded widths.
fn plaid_band(t: f32, seed: u32) -> usize {
    let widths: [f32; 6] = std::array::from_fn(|i| 0.3 + hash_unit(i as i32, 3, seed));
    let total: f32 = widths.iter().sum();
    let mut edge = 0.0;
    for (i, w) in widths.iter().enumerate() {
        edge += w / total;
        if t < edge {
            return [0, 1, 0, 2, 0, 1][i];
        }
    }
    0
}

fn plaid(colours: &[Srgb; 3], repeats: u32, seed: u32, x: f32, y: f32) -> Srgb {
    let n = repeats as f32;
    let (tx, ty) = ((x * n).fract(), (y * n).fract());
    let (a, b) = (colours[plaid_band(tx, seed)], colours[plaid_band(ty, seed)]);
    // Twill: the across or the along band shows, on diagonal lines of threads.
    let twill = ((x + y) * 512.0).floor() as i32 % 2 == 0;
    let c = if twill {
        mix(a, b, 0.35)
    } else {
        mix(a, b, 0.65)
    };
    let fibre = hash_unit((x * 1024.0) as i32, (y * 1024.0) as i32, seed ^ 9) - 0.5;
    scale(c, 1.0 + 0.08 * fibre)
}

fn chevron(base: Srgb, columns: u32, rows: u32, seed: u32, x: f32, y: f32) -> Srgb {
    let (nc, nr) = (columns as f32, rows as f32);
    let column = (x * nc).floor();
    let fx = x * nc - column;
    let up = column as i32 % 2 == 0;
    // Plank boundaries are lines y +- x = const: slanted by 45 degrees in each column.
    let slant = (if up { fx } else { 1.0 - fx }) / nc;
    let r = (y + slant) * nr;
    let plank = r.floor();
    let along = r - plank;
    if !(0.015..=0.985).contains(&fx) || along < 0.03 {
        return scale(base, 0.45);
    }
    let id = hash_unit(column as i32, (plank as i32).rem_euclid(rows as i32), seed);
    let grain = ((along * 7.0 + fbm(x, y, 4, 3, seed ^ 0x31) * 2.0) * std::f32::consts::TAU).sin();
    let streak = hash_unit((x * 1024.0) as i32, (y * 64.0) as i32, seed ^ 0x5) - 0.5;
    scale(
        base,
        (0.82 + 0.32 * id) * (1.0 + 0.05 * grain + 0.06 * streak),
    )
}

fn hex_tiles(
    cells: u32,
    colour_a: Srgb,
    colour_b: Srgb,
    grout: Srgb,
    seed: u32,
    x: f32,
    y: f32,
) -> Srgb {
    // Pointy-top hexagons: centres on two rectangular lattices, B offset by half a cell each
    // way. A regular hexagon needs rows 1/sqrt(3) of the columns: rounded to a whole number
    // per tile (tiling), so the hexagons are stretched by a few percent.
    let n = cells as f32;
    let rows = (n / 3f32.sqrt()).round().max(1.0);
    let (pw, ph) = (1.0 / n, 1.0 / rows);
    // Isotropic units: x in cell widths; y scaled so a regular hexagon's row pitch is sqrt(3).
    let (u, v) = (x / pw, y / ph * 3f32.sqrt());
    let pitch = 3f32.sqrt();
    let a = (u.round(), (v / pitch).round() * pitch);
    let b = (
        (u - 0.5).round() + 0.5,
        ((v / pitch - 0.5).round() + 0.5) * pitch,
    );
    let d = |c: (f32, f32)| (u - c.0).powi(2) + (v - c.1).powi(2);
    let (centre, lattice) = if d(a) <= d(b) { (a, 0) } else { (b, 1) };
    let (qx, qy) = ((u - centre.0).abs(), (v - centre.1).abs());
    // Distance to the hexagon's edge (inradius 0.5 cell): vertical sides and 60-degree ones.
    let edge = 0.5 - qx.max(0.5 * qx + 0.866 * qy);
    if edge < 0.035 {
        return grout;
    }
    let ix = ((centre.0 - 0.5 * lattice as f32).round() as i32).rem_euclid(cells as i32);
    let iy = ((centre.1 / pitch - 0.5 * lattice as f32).round() as i32).rem_euclid(rows as i32);
    let id = hash_unit(ix * 2 + lattice, iy, seed);
    let colour = if id < 0.5 { colour_a } else { colour_b };
    scale(
        colour,
        0.92 + 0.16 * hash_unit(ix, iy * 2 + lattice, seed ^ 0x3)
            + 0.08 * (fbm(x, y, 8, 2, seed) - 0.5),
    )
}

fn terrazzo(base: Srgb, chips: &[Srgb; 2], seed: u32, x: f32, y: f32) -> Srgb {
    const CELLS: i32 = 24;
    let (gx, gy) = (x * CELLS as f32, y * CELLS as f32);
    let (cx, cy) = (gx.floor() as i32, gy.floor() as i32);
    for dy in -1..=1 {
        for dx in -1..=1 {
            let (ix, iy) = (cx + dx, cy + dy);
            let (hx, hy) = (ix.rem_euclid(CELLS), iy.rem_euclid(CELLS));
            if hash_unit(hx, hy, seed ^ 0xc41) > 0.7 {
                continue; // no chip in this cell
            }
            let px = ix as f32 + hash_unit(hx, hy, seed ^ 0xa1);
            let py = iy as f32 + hash_unit(hx, hy, seed ^ 0xa2);
            let radius = 0.15 + 0.45 * hash_unit(hx, hy, seed ^ 0xa3);
            // Angular chips: a blend of the round and the diamond distance.
            let (ex, ey) = ((gx - px).abs(), (gy - py).abs());
            let round = (ex * ex + ey * ey).sqrt();
            let k = hash_unit(hx, hy, seed ^ 0xa4);
            if round * (1.0 - k) + (ex + ey) * 0.8 * k < radius {
                let which = (hash_unit(hx, hy, seed ^ 0xa5) < 0.6) as usize;
                return scale(chips[which], 0.85 + 0.3 * hash_unit(hx, hy, seed ^ 0xa6));
            }
        }
    }
    let speck = hash_unit((x * 1024.0) as i32, (y * 1024.0) as i32, seed) - 0.5;
    scale(
        base,
        1.0 + 0.1 * speck + 0.1 * (fbm(x, y, 4, 3, seed ^ 0x9) - 0.5),
    )
}

/// Paints a unique framed picture of `size x size` texels (linear albedo): a landscape (sky,
/// sun, layered hills) or soft colour fields, inside a plain frame.
fn paint_picture(size: usize, seed: u32) -> Vec<[f32; 3]> {
    let mut rng = ChaCha8Rng::seed_from_u64(0x91c7_0e00 ^ seed as u64);
    let colour = |rng: &mut ChaCha8Rng, s: std::ops::Range<f32>, v: std::ops::Range<f32>| {
        hsv_colour(rng.random(), rng.random_range(s), rng.random_range(v))
    };
    let frame_width = rng.random_range(0.03..0.09f32);
    let frame_colour = colour(&mut rng, 0.0..0.5, 0.1..0.9);
    let landscape = rng.random_bool(0.6);
    let sky = [
        colour(&mut rng, 0.2..0.6, 0.6..1.0),
        colour(&mut rng, 0.1..0.5, 0.7..1.0),
    ];
    let sun = (
        rng.random_range(0.2..0.8f32),
        rng.random_range(0.15..0.4f32),
    );
    let sun_radius = rng.random_range(0.03..0.08f32);
    let sun_colour = colour(&mut rng, 0.2..0.7, 0.85..1.0);
    let hills: Vec<(f32, f32, Srgb, u32)> = (0..rng.random_range(2..5))
        .map(|k| {
            (
                0.4 + 0.12 * k as f32 + rng.random_range(-0.04..0.04f32),
                rng.random_range(0.05..0.2f32),
                colour(&mut rng, 0.2..0.8, 0.15..0.75),
                rng.random(),
            )
        })
        .collect();
    let fields: Vec<(f32, Srgb)> = (0..rng.random_range(2..5))
        .map(|_| {
            (
                rng.random_range(0.1..0.9f32),
                colour(&mut rng, 0.2..0.9, 0.2..0.95),
            )
        })
        .collect();
    let mut texels = vec![[0.0f32; 3]; size * size];
    for (i, texel) in texels.iter_mut().enumerate() {
        let x = ((i % size) as f32 + 0.5) / size as f32;
        let y = ((i / size) as f32 + 0.5) / size as f32;
        let border = x.min(1.0 - x).min(y.min(1.0 - y));
        let c = if border < frame_width {
            scale(frame_colour, 0.9 + 0.2 * (border / frame_width))
        } else if landscape {
            let mut c = mix(sky[0], sky[1], y * 1.4);
            let (dx, dy) = (x - sun.0, y - sun.1);
            if dx * dx + dy * dy < sun_radius * sun_radius {
                c = sun_colour;
            }
            for (base, amplitude, hill, hill_seed) in &hills {
                let ridge = base - amplitude * value_noise(x * 6.0, 0.5, 1 << 10, *hill_seed);
                if y > ridge {
                    c = scale(*hill, 1.0 + 0.4 * (y - ridge));
                }
            }
            c
        } else {
            // Soft horizontal colour fields (a Rothko-like abstract).
            let mut c = fields[0].1;
            for (edge, field) in &fields[1..] {
                c = mix(
                    c,
                    *field,
                    smoothstep(((y - edge) * 25.0 + 0.5).clamp(0.0, 1.0)),
                );
            }
            scale(c, 1.0 + 0.08 * (fbm(x, y, 8, 3, seed) - 0.5))
        };
        *texel = srgb_to_linear(c);
    }
    texels
}

/// HSV (each in [0, 1]) to sRGB.
pub fn hsv_colour(h: f32, s: f32, v: f32) -> Srgb {
    let h6 = (h.rem_euclid(1.0)) * 6.0;
    let c = v * s;
    let x = c * (1.0 - ((h6 % 2.0) - 1.0).abs());
    let (r, g, b) = match h6 as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    [r + m, g + m, b + m]
}

fn wood(base: Srgb, planks: u32, seed: u32, x: f32, y: f32) -> Srgb {
    let n = planks as f32;
    let plank = (x * n).floor();
    let fx = x * n - plank;
    // Each plank has its own length offset so that end joints are staggered.
    let offset = hash_unit(plank as i32, 7, seed);
    let along = (y + offset).fract();
    let piece = hash_unit(plank as i32, (y + offset).floor() as i32, seed ^ 0x99);
    if !(0.02..=0.98).contains(&fx) || along < 0.004 {
        return scale(base, 0.45);
    }
    // Growth rings: fine, warped stripes along the plank; streaks: constant along it.
    let warp = fbm(x, y, 4, 3, seed ^ 0x31);
    let grain = ((fx * 9.0 + warp * 3.0) * std::f32::consts::TAU).sin();
    let streak = hash_unit((x * 1024.0) as i32, 0, seed ^ 0x5) - 0.5;
    let tint = 0.85 + 0.3 * piece;
    scale(
        base,
        tint * (1.0 + 0.05 * grain + 0.08 * (warp - 0.5) + 0.08 * streak),
    )
}

fn bricks(rows: u32, brick: Srgb, mortar: Srgb, seed: u32, x: f32, y: f32) -> Srgb {
    let n = rows as f32;
    let row = (y * n).floor();
    let fy = y * n - row;
    // Bricks are twice as wide as tall: `rows / 2` bricks per row, odd rows shifted by half.
    let per_row = (rows / 2).max(1) as f32;
    let shift = if row as i32 % 2 == 1 { 0.5 } else { 0.0 };
    let bx = x * per_row + shift;
    let col = bx.floor();
    let fx = bx - col;
    let mortar_h = 0.08;
    let mortar_w = 0.04;
    if fy < mortar_h || fx < mortar_w {
        return mortar;
    }
    let id = hash_unit((col as i32).rem_euclid(per_row as i32), row as i32, seed);
    let speckle = hash_unit((x * 1024.0) as i32, (y * 1024.0) as i32, seed ^ 3) - 0.5;
    scale(brick, 0.8 + 0.35 * id + 0.08 * speckle)
}

/// Paints a unique poster of `size x size` texels (linear albedo): a background gradient, a
/// few filled shapes and a block of dark bars standing for lines of text.
fn paint_poster(size: usize, seed: u32) -> Vec<[f32; 3]> {
    let mut rng = ChaCha8Rng::seed_from_u64(0x9057_e700 ^ seed as u64);
    let random_colour = |rng: &mut ChaCha8Rng| -> Srgb {
        [
            rng.random::<f32>(),
            rng.random::<f32>(),
            rng.random::<f32>(),
        ]
    };
    let top = random_colour(&mut rng);
    let bottom = random_colour(&mut rng);
    let margin = rng.random_range(0.03..0.08f32);
    let mut shapes: Vec<(u8, [f32; 4], Srgb)> = Vec::new();
    for _ in 0..rng.random_range(3..9) {
        let kind = rng.random_range(0..3u8);
        let geometry = [
            rng.random_range(0.1..0.9f32),
            rng.random_range(0.1..0.75f32),
            rng.random_range(0.05..0.3f32),
            rng.random_range(0.05..0.3f32),
        ];
        shapes.push((kind, geometry, random_colour(&mut rng)));
    }
    let text_top = rng.random_range(0.72..0.8f32);
    let line_lengths: Vec<f32> = (0..rng.random_range(2..6))
        .map(|_| rng.random_range(0.3..0.85f32))
        .collect();
    let ink = scale(random_colour(&mut rng), 0.3);
    let mut texels = vec![[0.0f32; 3]; size * size];
    for (i, texel) in texels.iter_mut().enumerate() {
        let x = ((i % size) as f32 + 0.5) / size as f32;
        let y = ((i / size) as f32 + 0.5) / size as f32;
        let mut c = if x < margin || x > 1.0 - margin || y < margin || y > 1.0 - margin {
            [0.95, 0.95, 0.93]
        } else {
            mix(top, bottom, y)
        };
        for (kind, g, colour) in &shapes {
            let (dx, dy) = (x - g[0], y - g[1]);
            let inside = match kind {
                0 => dx.abs() < g[2] && dy.abs() < g[3],
                1 => dx * dx + dy * dy < g[2] * g[2],
                _ => dy.abs() < g[3] && dx.abs() < g[2] * (1.0 - (dy / g[3] + 1.0) * 0.5),
            };
            if inside && x > margin && x < 1.0 - margin {
                c = *colour;
            }
        }
        for (k, &length) in line_lengths.iter().enumerate() {
            let y0 = text_top + k as f32 * 0.045;
            if y > y0
                && y < y0 + 0.022
                && x > margin * 2.0
                && x < margin * 2.0 + length * (1.0 - 4.0 * margin)
            {
                c = ink;
            }
        }
        *texel = srgb_to_linear(c);
    }
    texels
}

fn scale(c: Srgb, s: f32) -> Srgb {
    [
        (c[0] * s).clamp(0.0, 1.0),
        (c[1] * s).clamp(0.0, 1.0),
        (c[2] * s).clamp(0.0, 1.0),
    ]
}

fn mix(a: Srgb, b: Srgb, t: f32) -> Srgb {
    [
        lerp(a[0], b[0], t),
        lerp(a[1], b[1], t),
        lerp(a[2], b[2], t),
    ]
}

/// A hash of integer lattice coordinates to [0, 1) (deterministic, seed-dependent).
#[inline]
pub fn hash_unit(ix: i32, iy: i32, seed: u32) -> f32 {
    let mut h = (ix as u32).wrapping_mul(0x8da6_b343)
        ^ (iy as u32).wrapping_mul(0xd816_3841)
        ^ seed.wrapping_mul(0xcb1a_b31f);
    h ^= h >> 15;
    h = h.wrapping_mul(0x2c1b_3c6d);
    h ^= h >> 12;
    h = h.wrapping_mul(0x297a_2d39);
    h ^= h >> 15;
    (h >> 8) as f32 / (1u32 << 24) as f32
}

/// Value noise at (x, y) in lattice units, periodic with `period` cells (seamless tiling;
/// `period` is rounded up to a power of two so that wrapping is a mask, not a division).
#[inline]
pub fn value_noise(x: f32, y: f32, period: i32, seed: u32) -> f32 {
    let (x0, y0) = (floor_fast(x), floor_fast(y));
    let (fx, fy) = (smoothstep(x - x0), smoothstep(y - y0));
    let (ix, iy) = (x0 as i32, y0 as i32);
    let mask = (period.max(1) as u32).next_power_of_two() as i32 - 1;
    let h = |a: i32, b: i32| hash_unit(a & mask, b & mask, seed);
    lerp(
        lerp(h(ix, iy), h(ix + 1, iy), fx),
        lerp(h(ix, iy + 1), h(ix + 1, iy + 1), fx),
        fy,
    )
}

/// `count` samples of [`value_noise`] along a row: at (x0 + i x_step, y) for i in 0..count.
/// Lattice columns are interpolated once per cell instead of four hashes per sample.
pub fn value_noise_row(
    x0: f32,
    x_step: f32,
    y: f32,
    count: usize,
    period: i32,
    seed: u32,
) -> Vec<f32> {
    let y0 = floor_fast(y);
    let (iy, fy) = (y0 as i32, smoothstep(y - y0));
    let mask = (period.max(1) as u32).next_power_of_two() as i32 - 1;
    let column = |ix: i32| {
        let (a, b) = (
            hash_unit(ix & mask, iy & mask, seed),
            hash_unit(ix & mask, (iy + 1) & mask, seed),
        );
        lerp(a, b, fy)
    };
    let (mut cell, mut left, mut right) = (i32::MIN, 0.0, 0.0);
    (0..count)
        .map(|i| {
            let x = x0 + i as f32 * x_step;
            let xf = floor_fast(x);
            if xf as i32 != cell {
                cell = xf as i32;
                (left, right) = (column(cell), column(cell + 1));
            }
            lerp(left, right, smoothstep(x - xf))
        })
        .collect()
}

/// Fractal value noise over one tile, (x, y) in [0, 1): `octaves` octaves starting with
/// `cells` lattice cells per tile, each octave twice as fine and half as strong. Range [0, 1].
pub fn fbm(x: f32, y: f32, cells: i32, octaves: u32, seed: u32) -> f32 {
    let (mut sum, mut weight, mut total) = (0.0, 1.0, 0.0);
    let mut period = cells.max(1);
    for octave in 0..octaves {
        sum += weight
            * value_noise(
                x * period as f32,
                y * period as f32,
                period,
                seed.wrapping_add(octave),
            );
        total += weight;
        weight *= 0.5;
        period *= 2;
    }
    sum / total
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tiling_textures_are_seamless() {
        let spec = TextureSpec::Plaster {
            base: [0.8, 0.7, 0.6],
            contrast: 0.5,
            seed: 3,
        };
        let tex = Texture::generate(&spec, 64);
        // Sampling across the tile border equals sampling at the opposite border.
        let a = tex.sample(0.0, 0.3, 1.0);
        let b = tex.sample(1.0, 0.3, 1.0);
        for c in 0..3 {
            assert!((a[c] - b[c]).abs() < 1e-6);
        }
    }

    #[test]
    fn the_wide_families_tile_seamlessly_and_are_not_flat() {
        let (a, b, c) = ([0.8, 0.6, 0.4], [0.2, 0.3, 0.5], [0.5, 0.8, 0.3]);
        let specs = [
            TextureSpec::Concrete { base: a, seed: 1 },
            TextureSpec::Weave {
                warp: a,
                weft: b,
                threads: 32,
                seed: 2,
            },
            TextureSpec::Plaid {
                colours: [a, b, c],
                repeats: 3,
                seed: 3,
            },
            TextureSpec::Chevron {
                base: a,
                columns: 4,
                rows: 6,
                seed: 4,
            },
            TextureSpec::HexTiles {
                cells: 6,
                colour_a: a,
                colour_b: b,
                grout: c,
                seed: 5,
            },
            TextureSpec::Terrazzo {
                base: a,
                chips: [b, c],
                seed: 6,
            },
        ];
        for spec in &specs {
            let tex = Texture::generate(spec, 128);
            // Across the tile border the pattern goes on: the step between the last and the
            // first column (row) is no larger than the largest step between two inside.
            let level = &tex.levels[0];
            let at = |x: usize, y: usize| level.texels[block_index(x % 128, y % 128, 128)];
            for across in [false, true] {
                let step = |k: usize| -> f32 {
                    (0..128)
                        .map(|j| {
                            let (p, q) = if across {
                                (at(j, k), at(j, k + 1))
                            } else {
                                (at(k, j), at(k + 1, j))
                            };
                            (0..3)
                                .map(|c| (p[c] as f32 - q[c] as f32).abs())
                                .sum::<f32>()
                        })
                        .sum::<f32>()
                };
                let inside = (0..127).map(step).fold(0.0f32, f32::max);
                assert!(step(127) <= inside, "{spec:?}: {} vs {inside}", step(127));
            }
            let mean = tex.mean();
            let spread = (0..128 * 128)
                .map(|i| {
                    let t = level.texels[i];
                    (t[0] as f32 / 65535.0 - mean[0]).abs()
                })
                .sum::<f32>()
                / (128.0 * 128.0);
            assert!(spread > 0.005, "{spec:?}: flat ({spread})");
        }
    }

    #[test]
    fn coarse_mip_level_is_the_mean() {
        let spec = TextureSpec::Stripes {
            stripes: 8,
            colour_a: [1.0, 1.0, 1.0],
            colour_b: [0.0, 0.0, 0.0],
            duty: 0.5,
            seed: 1,
        };
        let tex = Texture::generate(&spec, 64);
        let far = tex.sample(0.37, 0.61, 1e6);
        let mean = tex.mean();
        assert_eq!(far, mean);
        // Half of each stripe period is white, half black less a dark pinstripe (6%): the
        // mean is just under mid-grey in linear light.
        assert!((mean[0] - 0.47).abs() < 0.05, "{mean:?}");
        // Near, the stripes are resolved: samples differ a lot across half a stripe.
        let a = tex.sample(0.5 / 16.0, 0.5, 1.0);
        let b = tex.sample(1.5 / 16.0, 0.5, 1.0);
        assert!((a[0] - b[0]).abs() > 0.5, "{a:?} {b:?}");
    }

    #[test]
    fn value_noise_rows_match_point_samples() {
        let row = value_noise_row(0.3, 1.0 / 7.0, 2.6, 50, 1 << 10, 9);
        for (i, &x) in row.iter().enumerate() {
            let point = value_noise(0.3 + i as f32 / 7.0, 2.6, 1 << 10, 9);
            assert!((x - point).abs() < 1e-5, "{i}: {x} vs {point}");
        }
    }

    #[test]
    fn textures_are_deterministic_and_seed_dependent() {
        let spec = |seed| TextureSpec::Poster { seed };
        let a = Texture::generate(&spec(1), 32);
        let b = Texture::generate(&spec(1), 32);
        let c = Texture::generate(&spec(2), 32);
        assert_eq!(a.levels[0].texels, b.levels[0].texels);
        assert_ne!(a.levels[0].texels, c.levels[0].texels);
    }
}
