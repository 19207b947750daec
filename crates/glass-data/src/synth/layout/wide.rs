//! Rooms of the wide variety ([`crate::synth::variety`]): the narrow rooms' furniture, with
//! room size, shape, furniture counts and kinds, materials and lights drawn over wider ranges.
//! Everything comes from the `[STREAM_WIDE_SCENE, room]` stream, so narrow rooms are untouched.

use rand::Rng;

use super::{hsv, wood_colour, Builder, Palette, SceneDetail};
use crate::synth::math::{M3, V3};
use crate::synth::scene::{Light, RoomMaterials, Scene, SceneParts, Shape, Solid, UvMapping};
use crate::synth::texture::{MotifShape, Srgb, TextureSpec};
use crate::synth::variety::{
    STREAM_WIDE_SCENE, WIDE_AMBIENT, WIDE_LIGHT_KELVIN, WIDE_LIGHT_POWER, WIDE_ROOM_HEIGHT_M,
    WIDE_ROOM_SIDE_M,
};

/// Floor families of the wide rooms.
const FLOOR_KINDS: u32 = 8;
/// Wall families of the wide rooms.
const WALL_KINDS: u32 = 10;
/// Kinds of furniture along the walls (see [`Builder::wide_wall_item`]).
const WALL_ITEM_KINDS: usize = 9;

/// Generates wide-variety room `scene_index` of `seed` (see the module docs of
/// [`crate::synth::variety`] for the ranges).
pub fn random_scene_wide(seed: u64, scene_index: u32, detail: SceneDetail) -> Scene {
    let mut rng = crate::synth::stream_rng(seed, &[STREAM_WIDE_SCENE, scene_index as u64]);
    let size = V3::new(
        rng.random_range(WIDE_ROOM_SIDE_M),
        rng.random_range(WIDE_ROOM_SIDE_M),
        rng.random_range(WIDE_ROOM_HEIGHT_M),
    );
    let mut b = Builder::new(&mut rng, size, detail.texture_size);
    let room_materials = b.wide_room_materials();
    let palette = b.wide_palette();
    b.room_shape(&room_materials);
    if b.rng.random_bool(0.6) {
        b.baseboards(&palette);
    }
    b.wide_wall_items(&palette);
    if b.rng.random_bool(0.5) {
        b.rug();
    }
    let middle = if size.x * size.y > 30.0 { 0..5 } else { 0..3 };
    for _ in 0..b.rng.random_range(middle) {
        let item = match b.rng.random_range(0..4) {
            0 | 1 => b.middle_table(&palette),
            2 => b.round_table(&palette),
            _ => b.column(&palette),
        };
        b.place_middle_item(item);
    }
    for _ in 0..b.rng.random_range(0..4) {
        b.wall_shelf(&palette);
    }
    let posters = b.rng.random_range(0..8);
    b.posters(posters, 0.5);
    let lights = b.wide_lights();
    let ambient = b.rng.random_range(WIDE_AMBIENT);
    let parts = SceneParts {
        room_size_m: size,
        room_materials,
        solids: b.solids,
        lights,
        ambient,
        textures: b.textures,
        materials: b.materials,
        interest_points_m: b.interest,
    };
    Scene::new(parts, detail.shadow_map_resolution)
}

/// A light colour: an sRGB hue over the whole circle at saturation `s` and value `v`.
fn any_colour(rng: &mut impl Rng, s: std::ops::Range<f32>, v: std::ops::Range<f32>) -> Srgb {
    hsv(rng.random(), rng.random_range(s), rng.random_range(v))
}

/// The colour of a black body at `kelvin` as an sRGB camera would show it unbalanced (Tanner
/// Helland's fit, 1000-40000 K), each channel in [0, 1].
pub fn black_body_srgb(kelvin: f32) -> Srgb {
    let t = kelvin / 100.0;
    let red = if t <= 66.0 {
        255.0
    } else {
        329.699 * (t - 60.0).powf(-0.133_204_76)
    };
    let green = if t <= 66.0 {
        99.470_8 * t.ln() - 161.119_57
    } else {
        288.122_16 * (t - 60.0).powf(-0.075_514_85)
    };
    let blue = if t >= 66.0 {
        255.0
    } else if t <= 19.0 {
        0.0
    } else {
        138.517_73 * (t - 10.0).ln() - 305.044_8
    };
    [red, green, blue].map(|c| (c / 255.0).clamp(0.0, 1.0))
}

impl Builder<'_> {
    // ---- surfaces ----

    fn wide_room_materials(&mut self) -> RoomMaterials {
        let floor_kind = self.rng.random_range(0..FLOOR_KINDS);
        let floor = self.wide_floor(floor_kind);
        let wall_kind = self.rng.random_range(0..WALL_KINDS);
        let main_wall = self.wide_wall(wall_kind);
        let mut walls = [main_wall; 4];
        if self.rng.random_bool(0.5) {
            let accent_kind = (wall_kind + self.rng.random_range(1..WALL_KINDS)) % WALL_KINDS;
            let accent = self.wide_wall(accent_kind);
            walls[self.rng.random_range(0..4)] = accent;
        }
        let seed = self.seed();
        let half = self.texture_size / 2;
        let ceiling = match self.rng.random_range(0..20) {
            0..=14 => {
                let base = hsv(
                    self.rng.random(),
                    self.rng.random_range(0.0..0.12),
                    self.rng.random_range(0.78..0.95),
                );
                let contrast = self.rng.random_range(0.03..0.15);
                let spec = TextureSpec::Plaster {
                    base,
                    contrast,
                    seed,
                };
                self.world_material(spec, half, 3.0)
            }
            15 | 16 => {
                let grey = self.rng.random_range(0.5..0.75);
                let spec = TextureSpec::Concrete {
                    base: [grey, grey, grey * 0.97],
                    seed,
                };
                self.world_material(spec, half, 1.5)
            }
            17 | 18 => {
                let base = wood_colour(self.rng);
                let planks = self.rng.random_range(4..8);
                self.world_material(TextureSpec::Wood { base, planks, seed }, half, 1.2)
            }
            _ => {
                let base = any_colour(self.rng, 0.1..0.5, 0.5..0.9);
                self.world_material(TextureSpec::Plain { base, seed }, half, 2.0)
            }
        };
        RoomMaterials {
            floor,
            ceiling,
            walls,
        }
    }

    /// 0 wood planks, 1 chevron parquet, 2 square tiles, 3 hexagonal tiles, 4 carpet,
    /// 5 concrete, 6 terrazzo, 7 plain vinyl.
    fn wide_floor(&mut self, kind: u32) -> usize {
        let seed = self.seed();
        let size = self.texture_size;
        match kind {
            0 => {
                let base = self.wide_wood_colour();
                let planks = self.rng.random_range(3..9);
                let plank_m = self.rng.random_range(0.08..0.3);
                let spec = TextureSpec::Wood { base, planks, seed };
                self.world_material(spec, size, plank_m * planks as f32)
            }
            1 => {
                let base = self.wide_wood_colour();
                let columns = self.rng.random_range(2..5) * 2;
                let rows = self.rng.random_range(4..10);
                let column_m = self.rng.random_range(0.25..0.5);
                let spec = TextureSpec::Chevron {
                    base,
                    columns,
                    rows,
                    seed,
                };
                self.world_material(spec, size, column_m * columns as f32)
            }
            2 => {
                let tiles = self.rng.random_range(2..6) * 2;
                let colour_a = any_colour(self.rng, 0.0..0.5, 0.25..0.95);
                let colour_b = if self.rng.random_bool(0.6) {
                    colour_a
                } else {
                    any_colour(self.rng, 0.0..0.6, 0.1..0.9)
                };
                let grout = hsv(0.1, 0.05, self.rng.random_range(0.2..0.8));
                let spec = TextureSpec::Tiles {
                    tiles,
                    colour_a,
                    colour_b,
                    grout,
                    grout_width: self.rng.random_range(0.02..0.1),
                    seed,
                };
                let tile_m = self.rng.random_range(0.1..0.6);
                self.world_material(spec, size, tile_m * tiles as f32)
            }
            3 => self.hex_material(seed, 0.08..0.3),
            4 => {
                let base = any_colour(self.rng, 0.05..0.6, 0.2..0.75);
                let tile_m = self.rng.random_range(0.8..2.0);
                self.world_material(TextureSpec::Carpet { base, seed }, size, tile_m)
            }
            5 => {
                let grey = self.rng.random_range(0.35..0.7);
                let warm = self.rng.random_range(0.95..1.05);
                let spec = TextureSpec::Concrete {
                    base: [grey * warm, grey, grey / warm],
                    seed,
                };
                let tile_m = self.rng.random_range(1.0..2.5);
                self.world_material(spec, size, tile_m)
            }
            6 => {
                let base = any_colour(self.rng, 0.0..0.25, 0.55..0.9);
                let chips = [
                    any_colour(self.rng, 0.0..0.6, 0.1..0.5),
                    any_colour(self.rng, 0.0..0.6, 0.5..0.95),
                ];
                let tile_m = self.rng.random_range(0.6..1.2);
                self.world_material(TextureSpec::Terrazzo { base, chips, seed }, size, tile_m)
            }
            _ => {
                let base = any_colour(self.rng, 0.0..0.5, 0.3..0.85);
                self.world_material(TextureSpec::Plain { base, seed }, size, 2.0)
            }
        }
    }

    /// 0 plaster, 1 plain paint (almost no texture), 2 stripes, 3 bricks, 4 motif wallpaper,
    /// 5 concrete, 6 woven fabric, 7 plaid wallpaper, 8 square tiles, 9 wood panelling.
    fn wide_wall(&mut self, kind: u32) -> usize {
        let seed = self.seed();
        let size = self.texture_size;
        let light = any_colour(self.rng, 0.0..0.45, 0.45..0.95);
        match kind {
            0 => {
                let contrast = self.rng.random_range(0.05..0.35);
                let spec = TextureSpec::Plaster {
                    base: light,
                    contrast,
                    seed,
                };
                let tile_m = self.rng.random_range(1.5..3.5);
                self.world_material(spec, size, tile_m)
            }
            1 => self.world_material(TextureSpec::Plain { base: light, seed }, size, 3.0),
            2 => {
                let stripes = self.rng.random_range(4..20);
                let other = any_colour(self.rng, 0.05..0.6, 0.3..0.9);
                let spec = TextureSpec::Stripes {
                    stripes,
                    colour_a: light,
                    colour_b: other,
                    duty: self.rng.random_range(0.2..0.8),
                    seed,
                };
                let stripe_m = self.rng.random_range(0.04..0.3);
                self.world_material(spec, size, stripe_m * stripes as f32)
            }
            3 => {
                let rows = self.rng.random_range(6..12) * 2;
                let brick = if self.rng.random_bool(0.7) {
                    hsv(
                        self.rng.random_range(0.0..0.1),
                        self.rng.random_range(0.2..0.75),
                        self.rng.random_range(0.3..0.85),
                    )
                } else {
                    // Painted brick.
                    light
                };
                let mortar = hsv(0.1, 0.05, self.rng.random_range(0.4..0.9));
                let spec = TextureSpec::Bricks {
                    rows,
                    brick,
                    mortar,
                    seed,
                };
                let row_m = self.rng.random_range(0.06..0.1);
                self.world_material(spec, size, row_m * rows as f32)
            }
            4 => {
                let cells = self.rng.random_range(3..12);
                let ink = any_colour(self.rng, 0.1..0.8, 0.15..0.8);
                let shape = [MotifShape::Dot, MotifShape::Diamond, MotifShape::Cross]
                    [self.rng.random_range(0..3)];
                let spec = TextureSpec::Motif {
                    cells,
                    background: light,
                    ink,
                    shape,
                    seed,
                };
                let cell_m = self.rng.random_range(0.06..0.3);
                self.world_material(spec, size, cell_m * cells as f32)
            }
            5 => {
                let grey = self.rng.random_range(0.45..0.8);
                let spec = TextureSpec::Concrete {
                    base: [grey, grey, grey * 0.98],
                    seed,
                };
                let tile_m = self.rng.random_range(1.0..2.5);
                self.world_material(spec, size, tile_m)
            }
            6 => {
                let warp = light;
                let weft = any_colour(self.rng, 0.0..0.5, 0.4..0.95);
                let threads = self.rng.random_range(48..128);
                let spec = TextureSpec::Weave {
                    warp,
                    weft,
                    threads,
                    seed,
                };
                let tile_m = self.rng.random_range(0.6..1.5);
                self.world_material(spec, size, tile_m)
            }
            7 => {
                let colours = [
                    light,
                    any_colour(self.rng, 0.2..0.8, 0.2..0.8),
                    any_colour(self.rng, 0.2..0.8, 0.3..0.9),
                ];
                let repeats = self.rng.random_range(2..6);
                let spec = TextureSpec::Plaid {
                    colours,
                    repeats,
                    seed,
                };
                let repeat_m = self.rng.random_range(0.15..0.5);
                self.world_material(spec, size, repeat_m * repeats as f32)
            }
            8 => {
                let tiles = self.rng.random_range(3..8) * 2;
                let grout = hsv(0.1, 0.03, self.rng.random_range(0.5..0.9));
                let spec = TextureSpec::Tiles {
                    tiles,
                    colour_a: light,
                    colour_b: light,
                    grout,
                    grout_width: self.rng.random_range(0.02..0.06),
                    seed,
                };
                let tile_m = self.rng.random_range(0.1..0.3);
                self.world_material(spec, size, tile_m * tiles as f32)
            }
            _ => {
                let base = self.wide_wood_colour();
                let planks = self.rng.random_range(4..12);
                let spec = TextureSpec::Wood { base, planks, seed };
                let plank_m = self.rng.random_range(0.08..0.2);
                self.world_material(spec, size, plank_m * planks as f32)
            }
        }
    }

    /// Hexagonal tiles of `cell_m` metres across.
    fn hex_material(&mut self, seed: u32, cell_m: std::ops::Range<f32>) -> usize {
        let cells = self.rng.random_range(4..10);
        let colour_a = any_colour(self.rng, 0.0..0.6, 0.2..0.95);
        let colour_b = if self.rng.random_bool(0.5) {
            colour_a
        } else {
            any_colour(self.rng, 0.0..0.6, 0.2..0.95)
        };
        let grout = hsv(0.1, 0.05, self.rng.random_range(0.2..0.85));
        let spec = TextureSpec::HexTiles {
            cells,
            colour_a,
            colour_b,
            grout,
            seed,
        };
        let cell = self.rng.random_range(cell_m);
        self.world_material(spec, self.texture_size, cell * cells as f32)
    }

    /// Wood from pale birch to dark walnut, sometimes grey-stained.
    fn wide_wood_colour(&mut self) -> Srgb {
        if self.rng.random_bool(0.15) {
            hsv(
                self.rng.random_range(0.05..0.15),
                self.rng.random_range(0.0..0.15),
                self.rng.random_range(0.3..0.8),
            )
        } else {
            hsv(
                self.rng.random_range(0.04..0.12),
                self.rng.random_range(0.25..0.75),
                self.rng.random_range(0.2..0.9),
            )
        }
    }

    fn wide_palette(&mut self) -> Palette {
        let small = self.texture_size / 2;
        let wood_spec = TextureSpec::Wood {
            base: self.wide_wood_colour(),
            planks: self.rng.random_range(2..6),
            seed: self.seed(),
        };
        let tile_m = self.rng.random_range(0.6..1.4);
        let wood = self.world_material(wood_spec, small, tile_m);
        let paint_spec = if self.rng.random_bool(0.5) {
            TextureSpec::Plain {
                base: [0.92, 0.92, 0.9],
                seed: self.seed(),
            }
        } else {
            TextureSpec::Plain {
                base: any_colour(self.rng, 0.0..0.6, 0.2..0.95),
                seed: self.seed(),
            }
        };
        let paint = self.world_material(paint_spec, small, 1.0);
        let fabric_base = any_colour(self.rng, 0.1..0.7, 0.2..0.8);
        let fabric_spec = match self.rng.random_range(0..3) {
            0 => TextureSpec::Carpet {
                base: fabric_base,
                seed: self.seed(),
            },
            1 => TextureSpec::Weave {
                warp: fabric_base,
                weft: any_colour(self.rng, 0.1..0.7, 0.2..0.8),
                threads: self.rng.random_range(24..64),
                seed: self.seed(),
            },
            _ => TextureSpec::Plaid {
                colours: [
                    fabric_base,
                    any_colour(self.rng, 0.2..0.8, 0.2..0.8),
                    any_colour(self.rng, 0.2..0.8, 0.5..0.95),
                ],
                repeats: self.rng.random_range(2..5),
                seed: self.seed(),
            },
        };
        let tile_m = self.rng.random_range(0.4..0.9);
        let fabric = self.world_material(fabric_spec, small, tile_m);
        let grey = self.rng.random_range(0.3..0.85);
        let metal_spec = TextureSpec::Plaster {
            base: [grey, grey * 1.02, grey * 1.06],
            contrast: self.rng.random_range(0.05..0.25),
            seed: self.seed(),
        };
        let metal = self.world_material(metal_spec, small, 1.0);
        let book_spec = TextureSpec::Plain {
            base: [0.9, 0.9, 0.9],
            seed: self.seed(),
        };
        let book = self.world_material(book_spec, small / 2, 0.3);
        let seed = self.seed();
        let colour_a = any_colour(self.rng, 0.3..0.8, 0.4..0.9);
        let colour_b = any_colour(self.rng, 0.0..0.2, 0.8..0.98);
        let pattern_spec = match self.rng.random_range(0..4) {
            0 => TextureSpec::Tiles {
                tiles: 4,
                colour_a,
                colour_b,
                grout: [0.2, 0.2, 0.2],
                grout_width: 0.04,
                seed,
            },
            1 => TextureSpec::Stripes {
                stripes: self.rng.random_range(3..9),
                colour_a,
                colour_b,
                duty: 0.5,
                seed,
            },
            2 => TextureSpec::Motif {
                cells: self.rng.random_range(2..6),
                background: colour_b,
                ink: colour_a,
                shape: MotifShape::Dot,
                seed,
            },
            _ => TextureSpec::HexTiles {
                cells: 4,
                colour_a,
                colour_b,
                grout: [0.2, 0.2, 0.2],
                seed,
            },
        };
        let pattern = self.world_material(pattern_spec, small, 0.4);
        let cardboard_spec = TextureSpec::Carpet {
            base: [0.62, 0.48, 0.32],
            seed: self.seed(),
        };
        let cardboard = self.world_material(cardboard_spec, small / 2, 0.5);
        Palette {
            wood,
            paint,
            fabric,
            metal,
            book,
            pattern,
            cardboard,
        }
    }

    // ---- shape ----

    /// Floor-to-ceiling blocks that make the box another shape: a corner cut out (an L-shaped
    /// room, 25 %), a chimney breast or pillar against a wall (20 %), both (15 %), or none
    /// (40 %).
    /// Each block wears the material of the wall it stands against, takes floor space (no
    /// furniture or camera inside it) and reserves the wall behind it (no posters there).
    fn room_shape(&mut self, materials: &RoomMaterials) {
        let shape = self.rng.random_range(0..20);
        if shape < 8 {
            return;
        }
        // 8-12: an L; 13-16: a chimney breast; 17-19: both.
        if !(13..17).contains(&shape) {
            let corner = self.rng.random_range(0..4);
            let (bx, by) = (
                self.size.x * self.rng.random_range(0.2..0.42),
                self.size.y * self.rng.random_range(0.2..0.42),
            );
            let x0 = if corner % 2 == 0 {
                0.0
            } else {
                self.size.x - bx
            };
            let y0 = if corner < 2 { 0.0 } else { self.size.y - by };
            // Against wall x = 0 or x = size.x: that wall's material.
            let wall = if corner % 2 == 0 { 0 } else { 1 };
            self.block([x0, y0, x0 + bx, y0 + by], materials.walls[wall]);
        }
        if shape >= 13 {
            let wall = self.rng.random_range(0..4);
            let length = self.wall_length(wall);
            let width = self.rng.random_range(0.5..1.6f32).min(length * 0.3);
            let depth = self.rng.random_range(0.25..0.7);
            let s = self
                .rng
                .random_range(0.3 + width / 2.0..length - 0.3 - width / 2.0);
            let frame = self.wall_frame(wall, s);
            let (a, b) = (
                frame.point(V3::new(-width / 2.0, 0.0, 0.0)),
                frame.point(V3::new(width / 2.0, depth, 0.0)),
            );
            let plan = [a.x.min(b.x), a.y.min(b.y), a.x.max(b.x), a.y.max(b.y)];
            if self.fits(plan) {
                self.block(plan, materials.walls[wall]);
            }
        }
    }

    /// A floor-to-ceiling block over the plan box `[x0, y0, x1, y1]`.
    fn block(&mut self, plan: [f32; 4], material: usize) {
        let [x0, y0, x1, y1] = plan;
        let h = self.size.z;
        self.solids.push(Solid {
            shape: Shape::Cuboid {
                half_extents_m: V3::new((x1 - x0) / 2.0, (y1 - y0) / 2.0, h / 2.0),
            },
            local_to_world: M3::IDENTITY,
            centre_m: V3::new((x0 + x1) / 2.0, (y0 + y1) / 2.0, h / 2.0),
            material,
            casts_shadow: true,
        });
        self.footprints.push(plan);
        // The walls it covers: positions along each wall as `wall_frame` counts them.
        let (w, d, eps) = (self.size.x, self.size.y, 0.01);
        if x0 < eps {
            self.wall_spans.push((0, d - y1, d - y0));
        }
        if x1 > w - eps {
            self.wall_spans.push((1, y0, y1));
        }
        if y0 < eps {
            self.wall_spans.push((2, x0, x1));
        }
        if y1 > d - eps {
            self.wall_spans.push((3, w - x1, w - x0));
        }
    }

    // ---- furniture ----

    /// A door (70 %), 0-3 windows, then 2-11 pieces of furniture whose kinds follow this
    /// room's own weights (squared uniform draws: most rooms favour a few kinds).
    fn wide_wall_items(&mut self, p: &Palette) {
        if self.rng.random_bool(0.7) {
            self.door(p);
        }
        for _ in 0..self.rng.random_range(0..4) {
            self.window(p);
        }
        let weights: [f32; WALL_ITEM_KINDS] = std::array::from_fn(|_| {
            let u: f32 = self.rng.random();
            0.02 + u * u
        });
        let total: f32 = weights.iter().sum();
        let mut stairs_done = false;
        for _ in 0..self.rng.random_range(2..12) {
            let mut pick = self.rng.random::<f32>() * total;
            let mut kind = WALL_ITEM_KINDS - 1;
            for (k, w) in weights.iter().enumerate() {
                if pick < *w {
                    kind = k;
                    break;
                }
                pick -= w;
            }
            if kind == 2 && stairs_done {
                kind = 0;
            }
            stairs_done |= kind == 2;
            self.wide_wall_item(kind, p);
        }
    }

    /// Wall furniture of kind `kind` (0 cabinet, 1 bookshelf, 2 stairs, 3 sofa, 4 crate row,
    /// 5 leaning board, 6 wall table with chairs, 7 floor boxes, 8 bins).
    fn wide_wall_item(&mut self, kind: usize, p: &Palette) {
        match kind {
            0 => self.cabinet(p),
            1 => self.bookshelf(p),
            2 => self.stairs(p),
            3 => self.sofa(p),
            4 => self.crate_row(p),
            5 => self.leaning_board(p),
            6 => self.wall_table(p),
            7 => self.floor_boxes(p),
            _ => self.bins(p),
        }
    }

    // ---- lights ----

    /// 1-4 lamps of one colour temperature (each lamp within 300 K of it), 80 % on the
    /// ceiling and 20 % wall lamps at 1.6-2.1 m; the total power in [`WIDE_LIGHT_POWER`]
    /// scaled by sqrt(floor area / 25 m^2), shared unevenly. A lamp's colour is half way from
    /// white to the black body's: cameras' auto white balance removes most of a cast.
    fn wide_lights(&mut self) -> Vec<Light> {
        let n = self.rng.random_range(1..=4usize);
        let kelvin = self.rng.random_range(WIDE_LIGHT_KELVIN);
        let area_scale = (self.size.x * self.size.y / 25.0).sqrt();
        let total = self.rng.random_range(WIDE_LIGHT_POWER) * area_scale;
        let shares: Vec<f32> = (0..n).map(|_| self.rng.random_range(0.6..1.4)).collect();
        let share_sum: f32 = shares.iter().sum();
        let fixture_texture = self.texture(
            TextureSpec::Plain {
                base: [1.0, 1.0, 1.0],
                seed: 0,
            },
            4,
        );
        let mut lights: Vec<Light> = Vec::new();
        for share in shares {
            let lamp_kelvin = kelvin + self.rng.random_range(-300.0..300.0);
            let colour = black_body_srgb(lamp_kelvin).map(|c| 0.5 + 0.5 * c);
            let power = total * share / share_sum;
            let on_wall = self.rng.random_bool(0.2);
            let Some(position) = self.lamp_position(on_wall, &lights) else {
                continue;
            };
            lights.push(Light {
                position_m: position,
                intensity: colour.map(|c| c * power),
            });
            let material = self.material(
                fixture_texture,
                UvMapping::World {
                    metres_per_tile: 1.0,
                },
                [1.0; 3],
            );
            self.materials[material].emission = colour.map(|c| c * 1.5);
            let (radius_m, half_height_m, centre_z) = if on_wall {
                (0.1, 0.09, position.z + 0.06)
            } else {
                let r = self.rng.random_range(0.1..0.3);
                (r, 0.02, self.size.z - 0.02)
            };
            self.solids.push(Solid {
                shape: Shape::Cylinder {
                    radius_m,
                    half_height_m,
                },
                local_to_world: M3::IDENTITY,
                centre_m: V3::new(position.x, position.y, centre_z),
                material,
                casts_shadow: false,
            });
        }
        if lights.is_empty() {
            // Every try fell inside furniture: one lamp in the middle of the ceiling.
            let colour = black_body_srgb(kelvin).map(|c| 0.5 + 0.5 * c);
            lights.push(Light {
                position_m: V3::new(self.size.x / 2.0, self.size.y / 2.0, self.size.z - 0.12),
                intensity: colour.map(|c| c * total),
            });
        }
        lights
    }

    /// A lamp position clear of solids and at least 1 m from the other lamps: under the
    /// ceiling, or 0.25 m in front of a wall at 1.6-2.1 m. `None` after 30 failed tries.
    fn lamp_position(&mut self, on_wall: bool, others: &[Light]) -> Option<V3> {
        for _ in 0..30 {
            let p = if on_wall {
                let wall = self.rng.random_range(0..4);
                let length = self.wall_length(wall);
                let s = self.rng.random_range(0.4..length - 0.4);
                let z = self.rng.random_range(1.6..2.1f32).min(self.size.z - 0.3);
                self.wall_frame(wall, s).point(V3::new(0.0, 0.25, z))
            } else {
                V3::new(
                    self.size.x * self.rng.random_range(0.15..0.85),
                    self.size.y * self.rng.random_range(0.15..0.85),
                    self.size.z - 0.12,
                )
            };
            let inside = self.solids.iter().any(|s| {
                let b = s.bounds();
                p.x > b.min.x - 0.2
                    && p.x < b.max.x + 0.2
                    && p.y > b.min.y - 0.2
                    && p.y < b.max.y + 0.2
                    && p.z > b.min.z - 0.2
                    && p.z < b.max.z + 0.2
            });
            let crowded = others.iter().any(|l| {
                let d = l.position_m - p;
                d.dot(d) < 1.0
            });
            if !inside && !crowded {
                return Some(p);
            }
        }
        None
    }
}
