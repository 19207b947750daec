//! Random indoor scenes: a room with textured floor, walls and ceiling, furniture-like solids
//! (cabinets with drawers, bookshelves full of books, tables with clutter, sofas, stairs, round
//! tables, columns, bins, rows of identical crates, leaning boards, screens), posters (some
//! repeated in a row), and one or two ceiling lamps.
//!
//! Every choice comes from one ChaCha stream seeded by (seed, scene index), so a scene does not
//! depend on how many other scenes are generated or on thread scheduling. At least one large
//! surface carries a repetitive pattern (tiles, stripes, bricks or motifs), the case GLASS's
//! geometry-aware features are meant for.
//!
//! These are the narrow rooms; [`random_scene_wide`] builds the wide variety's from the same
//! furniture with wider ranges (see [`super::variety`]), and [`random_room`] picks by variety.

use std::f32::consts::{FRAC_PI_2, PI, TAU};

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::math::{M3, V3};
use super::scene::{Light, Material, RoomMaterials, Scene, SceneParts, Shape, Solid, UvMapping};
use super::texture::{MotifShape, Srgb, Texture, TextureSpec};
use super::variety::Variety;

mod furniture;
mod wide;

pub use wide::{black_body_srgb, random_scene_wide};

/// How finely a scene is sampled (the layout does not depend on it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SceneDetail {
    /// Texels per side of large-surface textures (floor, walls); the others use half.
    pub texture_size: usize,
    /// Texels per cube-face side of each light's shadow map.
    pub shadow_map_resolution: usize,
}

impl SceneDetail {
    /// What `glass synth` renders with.
    pub const FULL: SceneDetail = SceneDetail {
        texture_size: 512,
        shadow_map_resolution: 512,
    };
    /// Coarse and quick to build, for small test images.
    pub const PREVIEW: SceneDetail = SceneDetail {
        texture_size: 128,
        shadow_map_resolution: 128,
    };
}

impl Default for SceneDetail {
    fn default() -> Self {
        Self::FULL
    }
}

/// Generates scene `scene_index` of `seed` at full detail (see the module docs).
pub fn random_scene(seed: u64, scene_index: u32) -> Scene {
    random_scene_with_detail(seed, scene_index, SceneDetail::FULL)
}

/// Generates scene `scene_index` of `seed`; `detail` changes texture and shadow resolution,
/// not the layout.
pub fn random_scene_with_detail(seed: u64, scene_index: u32, detail: SceneDetail) -> Scene {
    let mut rng = super::stream_rng(seed, &[super::STREAM_SCENE, scene_index as u64]);
    let size = V3::new(
        rng.random_range(3.8..6.5),
        rng.random_range(3.8..6.5),
        rng.random_range(2.5..3.0),
    );
    let mut b = Builder::new(&mut rng, size, detail.texture_size);
    let room_materials = b.room_materials();
    let palette = b.furniture_palette();
    if b.rng.random_bool(0.7) {
        b.baseboards(&palette);
    }
    b.place_wall_items(&palette);
    if b.rng.random_bool(0.6) {
        b.rug();
    }
    b.place_middle_items(&palette);
    for _ in 0..b.rng.random_range(0..3) {
        b.wall_shelf(&palette);
    }
    b.place_posters();
    let lights = b.place_lights();
    let ambient = b.rng.random_range(0.18..0.3);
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

/// Room `scene_index` of `seed` under `variety`: [`random_scene_with_detail`] (narrow) or
/// [`random_scene_wide`].
pub fn random_room(variety: Variety, seed: u64, scene_index: u32, detail: SceneDetail) -> Scene {
    match variety {
        Variety::Narrow => random_scene_with_detail(seed, scene_index, detail),
        Variety::Wide => random_scene_wide(seed, scene_index, detail),
    }
}

/// Minimum free distance (metres) between a camera position and any solid, in plan view.
pub const CAMERA_CLEARANCE_M: f32 = 0.35;
/// Minimum distance (metres) between a camera position and the walls.
pub const CAMERA_WALL_MARGIN_M: f32 = 0.5;

/// Whether a camera may stand at `p`: inside the room, away from walls, and at least
/// `clearance_m` from every solid below `p.z + 0.3` m (plan view).
pub fn camera_position_is_free(scene: &Scene, p: V3, clearance_m: f32) -> bool {
    let s = scene.room_size_m;
    let m = CAMERA_WALL_MARGIN_M.min(clearance_m + 0.15);
    if p.x < m || p.y < m || p.x > s.x - m || p.y > s.y - m || p.z < 0.3 || p.z > s.z - 0.3 {
        return false;
    }
    scene
        .solids
        .iter()
        .filter(|solid| solid.casts_shadow)
        .all(|solid| {
            let b = solid.bounds();
            // Above head height or flat on the floor (rugs, skirting): no obstacle.
            if b.min.z > p.z + 0.3 || b.max.z < 0.12 {
                return true;
            }
            let dx = (b.min.x - p.x).max(p.x - b.max.x).max(0.0);
            let dy = (b.min.y - p.y).max(p.y - b.max.y).max(0.0);
            dx * dx + dy * dy >= clearance_m * clearance_m
        })
}

/// Materials for furniture, shared by items (tints vary per item).
struct Palette {
    wood: usize,
    paint: usize,
    fabric: usize,
    metal: usize,
    book: usize,
    pattern: usize,
    cardboard: usize,
}

/// An item's frame: origin on the floor, local x along the wall, local y into the room, z up.
#[derive(Clone, Copy)]
struct ItemFrame {
    origin: V3,
    yaw: f32,
}

impl ItemFrame {
    fn solid(&self, centre: V3, half: V3, tilt: M3, material: usize) -> Solid {
        let r = M3::yaw(self.yaw);
        Solid {
            shape: Shape::Cuboid {
                half_extents_m: half,
            },
            local_to_world: r.mul(&tilt),
            centre_m: self.origin + r.apply(centre),
            material,
            casts_shadow: true,
        }
    }

    fn cuboid(&self, centre: V3, half: V3, material: usize) -> Solid {
        self.solid(centre, half, M3::IDENTITY, material)
    }

    fn cylinder(&self, centre: V3, radius_m: f32, height_m: f32, material: usize) -> Solid {
        let r = M3::yaw(self.yaw);
        Solid {
            shape: Shape::Cylinder {
                radius_m,
                half_height_m: height_m * 0.5,
            },
            local_to_world: r,
            centre_m: self.origin + r.apply(centre),
            material,
            casts_shadow: true,
        }
    }

    fn point(&self, local: V3) -> V3 {
        self.origin + M3::yaw(self.yaw).apply(local)
    }
}

/// A placed or candidate item: its solids and the points worth looking at.
struct Item {
    solids: Vec<Solid>,
    interest: Vec<V3>,
}

struct Builder<'r> {
    rng: &'r mut ChaCha8Rng,
    size: V3,
    textures: Vec<Texture>,
    materials: Vec<Material>,
    solids: Vec<Solid>,
    /// Plan-view boxes (min x, min y, max x, max y) of the placed floor items.
    footprints: Vec<[f32; 4]>,
    /// Occupied wall spans for posters: (wall, from, to) along the wall, metres.
    wall_spans: Vec<(usize, f32, f32)>,
    interest: Vec<V3>,
    /// Texels per side of large-surface textures.
    texture_size: usize,
}

impl<'r> Builder<'r> {
    fn new(rng: &'r mut ChaCha8Rng, size: V3, texture_size: usize) -> Self {
        Builder {
            texture_size,
            rng,
            size,
            textures: Vec::new(),
            materials: Vec::new(),
            solids: Vec::new(),
            footprints: Vec::new(),
            wall_spans: Vec::new(),
            interest: Vec::new(),
        }
    }

    fn texture(&mut self, spec: TextureSpec, size: usize) -> usize {
        self.textures.push(Texture::generate(&spec, size));
        self.textures.len() - 1
    }

    fn material(&mut self, texture: usize, mapping: UvMapping, tint: [f32; 3]) -> usize {
        self.materials.push(Material {
            texture,
            mapping,
            tint,
            emission: [0.0; 3],
            depth_dropout: 0.0,
        });
        self.materials.len() - 1
    }

    fn world_material(&mut self, spec: TextureSpec, size: usize, metres_per_tile: f32) -> usize {
        let t = self.texture(spec, size);
        self.material(t, UvMapping::World { metres_per_tile }, [1.0; 3])
    }

    /// A material sharing `base`'s texture with a random tint around `spread`.
    fn tinted(&mut self, base: usize, spread: f32) -> usize {
        let mut m = self.materials[base];
        let k = 1.0 - spread * self.rng.random::<f32>();
        m.tint = [
            k * (1.0 - spread * 0.3 * self.rng.random::<f32>()),
            k * (1.0 - spread * 0.3 * self.rng.random::<f32>()),
            k * (1.0 - spread * 0.3 * self.rng.random::<f32>()),
        ];
        self.materials.push(m);
        self.materials.len() - 1
    }

    fn seed(&mut self) -> u32 {
        self.rng.random()
    }

    // ---- room surfaces ----

    fn room_materials(&mut self) -> RoomMaterials {
        let floor_kind = self.rng.random_range(0..3);
        let wall_kind = self.rng.random_range(0..4);
        // Guarantee a repetitive surface: wood or carpet floors get patterned walls.
        let wall_kind = if floor_kind != 1 && wall_kind == 0 {
            self.rng.random_range(1..4)
        } else {
            wall_kind
        };
        let floor = self.floor_material(floor_kind);
        let main_wall = self.wall_material(wall_kind);
        let mut walls = [main_wall; 4];
        if self.rng.random_bool(0.5) {
            let accent_kind = (wall_kind + self.rng.random_range(1..4)) % 4;
            let accent = self.wall_material(accent_kind);
            walls[self.rng.random_range(0..4)] = accent;
        }
        let ceiling_spec = TextureSpec::Plaster {
            base: [0.9, 0.9, 0.88],
            contrast: 0.08,
            seed: self.seed(),
        };
        let ceiling = self.world_material(ceiling_spec, self.texture_size / 2, 3.0);
        RoomMaterials {
            floor,
            ceiling,
            walls,
        }
    }

    /// 0 wood planks, 1 tiles, 2 carpet.
    fn floor_material(&mut self, kind: u32) -> usize {
        let seed = self.seed();
        match kind {
            0 => {
                let base = wood_colour(self.rng);
                let planks = self.rng.random_range(4..8);
                let spec = TextureSpec::Wood { base, planks, seed };
                let plank_width = self.rng.random_range(0.12..0.22);
                self.world_material(spec, self.texture_size, plank_width * planks as f32)
            }
            1 => {
                let tiles = self.rng.random_range(2..5) * 2;
                let colour_a = hsv(
                    self.rng.random(),
                    self.rng.random_range(0.0..0.3),
                    self.rng.random_range(0.5..0.9),
                );
                let colour_b = if self.rng.random_bool(0.5) {
                    colour_a
                } else {
                    hsv(
                        self.rng.random(),
                        self.rng.random_range(0.0..0.4),
                        self.rng.random_range(0.2..0.6),
                    )
                };
                let grout = hsv(0.1, 0.05, self.rng.random_range(0.3..0.7));
                let spec = TextureSpec::Tiles {
                    tiles,
                    colour_a,
                    colour_b,
                    grout,
                    grout_width: self.rng.random_range(0.03..0.08),
                    seed,
                };
                let tile_m = self.rng.random_range(0.2..0.5);
                self.world_material(spec, self.texture_size, tile_m * tiles as f32)
            }
            _ => {
                let base = hsv(
                    self.rng.random(),
                    self.rng.random_range(0.1..0.5),
                    self.rng.random_range(0.3..0.7),
                );
                self.world_material(TextureSpec::Carpet { base, seed }, self.texture_size, 1.5)
            }
        }
    }

    /// 0 plaster, 1 stripes, 2 bricks, 3 motif wallpaper.
    fn wall_material(&mut self, kind: u32) -> usize {
        let seed = self.seed();
        let light = wall_colour(self.rng);
        match kind {
            0 => {
                let contrast = self.rng.random_range(0.1..0.3);
                let spec = TextureSpec::Plaster {
                    base: light,
                    contrast,
                    seed,
                };
                self.world_material(spec, self.texture_size, 2.5)
            }
            1 => {
                let stripes = self.rng.random_range(6..16);
                let other = hsv(
                    self.rng.random(),
                    self.rng.random_range(0.1..0.5),
                    self.rng.random_range(0.4..0.85),
                );
                let spec = TextureSpec::Stripes {
                    stripes,
                    colour_a: light,
                    colour_b: other,
                    duty: self.rng.random_range(0.3..0.7),
                    seed,
                };
                let stripe_m = self.rng.random_range(0.06..0.2);
                self.world_material(spec, self.texture_size, stripe_m * stripes as f32)
            }
            2 => {
                let rows = self.rng.random_range(6..12) * 2;
                let brick = hsv(
                    self.rng.random_range(0.0..0.08),
                    self.rng.random_range(0.3..0.7),
                    self.rng.random_range(0.4..0.8),
                );
                let mortar = hsv(0.1, 0.05, self.rng.random_range(0.6..0.85));
                let spec = TextureSpec::Bricks {
                    rows,
                    brick,
                    mortar,
                    seed,
                };
                let row_m = self.rng.random_range(0.065..0.09);
                self.world_material(spec, self.texture_size, row_m * rows as f32)
            }
            _ => {
                let cells = self.rng.random_range(4..10);
                let ink = hsv(
                    self.rng.random(),
                    self.rng.random_range(0.2..0.7),
                    self.rng.random_range(0.2..0.6),
                );
                let shape = [MotifShape::Dot, MotifShape::Diamond, MotifShape::Cross]
                    [self.rng.random_range(0..3)];
                let spec = TextureSpec::Motif {
                    cells,
                    background: light,
                    ink,
                    shape,
                    seed,
                };
                let cell_m = self.rng.random_range(0.1..0.25);
                self.world_material(spec, self.texture_size, cell_m * cells as f32)
            }
        }
    }

    fn furniture_palette(&mut self) -> Palette {
        let small = self.texture_size / 2;
        let wood_spec = TextureSpec::Wood {
            base: wood_colour(self.rng),
            planks: 3,
            seed: self.seed(),
        };
        let wood = self.world_material(wood_spec, small, 1.0);
        let paint_spec = TextureSpec::Plain {
            base: [0.92, 0.92, 0.9],
            seed: self.seed(),
        };
        let paint = self.world_material(paint_spec, small, 1.0);
        let fabric_spec = TextureSpec::Carpet {
            base: hsv(
                self.rng.random(),
                self.rng.random_range(0.2..0.6),
                self.rng.random_range(0.3..0.7),
            ),
            seed: self.seed(),
        };
        let fabric = self.world_material(fabric_spec, small, 0.6);
        let metal_spec = TextureSpec::Plaster {
            base: [0.55, 0.57, 0.6],
            contrast: 0.15,
            seed: self.seed(),
        };
        let metal = self.world_material(metal_spec, small, 1.0);
        let book_spec = TextureSpec::Plain {
            base: [0.9, 0.9, 0.9],
            seed: self.seed(),
        };
        let book = self.world_material(book_spec, small / 2, 0.3);
        let pattern_spec = TextureSpec::Tiles {
            tiles: 4,
            colour_a: hsv(self.rng.random(), 0.5, 0.8),
            colour_b: [0.95, 0.95, 0.92],
            grout: [0.2, 0.2, 0.2],
            grout_width: 0.04,
            seed: self.seed(),
        };
        let pattern = self.world_material(pattern_spec, small, 0.4);
        let cardboard_spec = TextureSpec::Carpet {
            base: [0.62, 0.48, 0.32],
            seed: self.seed(),
        };
        let cardboard = self.world_material(cardboard_spec, small / 2, 0.5);
        self.materials[cardboard].tint = [1.0, 1.0, 1.0];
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

    // ---- placement ----

    fn wall_length(&self, wall: usize) -> f32 {
        if wall < 2 {
            self.size.y
        } else {
            self.size.x
        }
    }

    /// The frame on wall `wall` at distance `s` along it (see [`ItemFrame`]).
    fn wall_frame(&self, wall: usize, s: f32) -> ItemFrame {
        let (w, d) = (self.size.x, self.size.y);
        match wall {
            0 => ItemFrame {
                origin: V3::new(0.0, d - s, 0.0),
                yaw: -FRAC_PI_2,
            },
            1 => ItemFrame {
                origin: V3::new(w, s, 0.0),
                yaw: FRAC_PI_2,
            },
            2 => ItemFrame {
                origin: V3::new(s, 0.0, 0.0),
                yaw: 0.0,
            },
            _ => ItemFrame {
                origin: V3::new(w - s, d, 0.0),
                yaw: PI,
            },
        }
    }

    fn footprint(solids: &[Solid]) -> [f32; 4] {
        solids.iter().fold(
            [
                f32::INFINITY,
                f32::INFINITY,
                f32::NEG_INFINITY,
                f32::NEG_INFINITY,
            ],
            |f, s| {
                let b = s.bounds();
                [
                    f[0].min(b.min.x),
                    f[1].min(b.min.y),
                    f[2].max(b.max.x),
                    f[3].max(b.max.y),
                ]
            },
        )
    }

    fn fits(&self, f: [f32; 4]) -> bool {
        let margin = 0.05;
        let inside =
            f[0] > -0.05 && f[1] > -0.05 && f[2] < self.size.x + 0.05 && f[3] < self.size.y + 0.05;
        inside
            && self.footprints.iter().all(|g| {
                f[2] + margin < g[0]
                    || g[2] + margin < f[0]
                    || f[3] + margin < g[1]
                    || g[3] + margin < f[1]
            })
    }

    fn commit(&mut self, item: Item) {
        self.footprints.push(Self::footprint(&item.solids));
        self.solids.extend(item.solids);
        self.interest.extend(item.interest);
    }

    /// Tries random wall positions for an item of `width_m` built by `build`.
    fn place_on_wall(&mut self, width_m: f32, build: &dyn Fn(&ItemFrame) -> Item) -> bool {
        for _ in 0..40 {
            let wall = self.rng.random_range(0..4);
            let length = self.wall_length(wall);
            if length < width_m + 0.2 {
                continue;
            }
            let s = self
                .rng
                .random_range(0.1 + width_m / 2.0..length - 0.1 - width_m / 2.0);
            let item = build(&self.wall_frame(wall, s));
            if self.fits(Self::footprint(&item.solids)) {
                // Keep posters off the wall behind tall furniture.
                let top = item
                    .solids
                    .iter()
                    .fold(0.0f32, |z, s| z.max(s.bounds().max.z));
                if top > 1.0 {
                    self.wall_spans
                        .push((wall, s - width_m / 2.0, s + width_m / 2.0));
                }
                self.commit(item);
                return true;
            }
        }
        false
    }

    /// Openings first (a door, windows), then 5-8 pieces of furniture along the walls.
    fn place_wall_items(&mut self, p: &Palette) {
        if self.rng.random_bool(0.7) {
            self.door(p);
        }
        for _ in 0..self.rng.random_range(0..3) {
            self.window(p);
        }
        let count = self.rng.random_range(5..9);
        let mut stairs_done = false;
        for _ in 0..count {
            match self.rng.random_range(0..11) {
                0 | 1 => self.cabinet(p),
                2 => self.bookshelf(p),
                3 if !stairs_done => {
                    stairs_done = true;
                    self.stairs(p)
                }
                3 | 4 => self.sofa(p),
                5 => self.crate_row(p),
                6 => self.leaning_board(p),
                7 => self.wall_table(p),
                8 => self.floor_boxes(p),
                9 => self.bookshelf(p),
                _ => self.bins(p),
            }
        }
    }

    fn place_middle_items(&mut self, p: &Palette) {
        let area = self.size.x * self.size.y;
        let count = if area > 24.0 {
            self.rng.random_range(1..3)
        } else {
            self.rng.random_range(0..2)
        };
        for _ in 0..count {
            let kind = self.rng.random_range(0..3);
            let item = match kind {
                0 => self.middle_table(p),
                1 => self.round_table(p),
                _ => self.column(p),
            };
            self.place_middle_item(item);
        }
    }

    /// Tries up to 30 random positions and headings in the middle of the room for `item`;
    /// keeps the first that fits and leaves at least 2 m^2 of free floor for the camera.
    fn place_middle_item(&mut self, item: Box<dyn Fn(&ItemFrame) -> Item>) {
        for _ in 0..30 {
            let origin = V3::new(
                self.rng.random_range(0.8..self.size.x - 0.8),
                self.rng.random_range(0.8..self.size.y - 0.8),
                0.0,
            );
            let frame = ItemFrame {
                origin,
                yaw: self.rng.random_range(0.0..TAU),
            };
            let candidate = item(&frame);
            if !self.fits(Self::footprint(&candidate.solids)) {
                continue;
            }
            let (solids, footprints, interest) = (
                self.solids.len(),
                self.footprints.len(),
                self.interest.len(),
            );
            self.commit(candidate);
            if self.free_area_m2() >= 2.0 {
                break;
            }
            // Leave room to walk: undo.
            self.solids.truncate(solids);
            self.footprints.truncate(footprints);
            self.interest.truncate(interest);
        }
    }

    /// Plan-view area (m^2) where a camera may stand, on a 0.2 m grid.
    fn free_area_m2(&self) -> f32 {
        let step = 0.2;
        let probe = Scene::new(
            SceneParts {
                room_size_m: self.size,
                solids: self.solids.clone(),
                ..Default::default()
            },
            1,
        );
        let (nx, ny) = ((self.size.x / step) as usize, (self.size.y / step) as usize);
        let free = (0..nx * ny)
            .filter(|i| {
                let p = V3::new(
                    (i % nx) as f32 * step + step / 2.0,
                    (i / nx) as f32 * step + step / 2.0,
                    1.4,
                );
                camera_position_is_free(&probe, p, CAMERA_CLEARANCE_M)
            })
            .count();
        free as f32 * step * step
    }

    // ---- walls and ceiling ----

    /// Posters on the walls between 1.0 and 2.3 m, sometimes several identical ones in a row.
    fn place_posters(&mut self) {
        let count = self.rng.random_range(2..6);
        self.posters(count, 0.0);
    }

    /// `count` posters; each is a painted picture ([`TextureSpec::Picture`]) with probability
    /// `picture_share` (no draw when it is 0, as in the narrow rooms).
    fn posters(&mut self, count: u32, picture_share: f64) {
        for _ in 0..count {
            let repeated = self.rng.random_bool(0.3);
            let copies = if repeated {
                self.rng.random_range(3..5)
            } else {
                1
            };
            let w = self.rng.random_range(0.3..0.8);
            let h = self.rng.random_range(0.3..0.9);
            let gap = self.rng.random_range(0.1..0.3);
            let thickness = self.rng.random_range(0.005..0.025);
            let z = self
                .rng
                .random_range((1.0 + h / 2.0)..(self.size.z - 0.15 - h / 2.0).max(1.05 + h / 2.0));
            let span = copies as f32 * w + (copies - 1) as f32 * gap;
            let seed = self.seed();
            let spec = if picture_share > 0.0 && self.rng.random_bool(picture_share) {
                TextureSpec::Picture { seed }
            } else {
                TextureSpec::Poster { seed }
            };
            let texture = self.texture(spec, self.texture_size / 2);
            let material = self.material(texture, UvMapping::Fit, [1.0; 3]);
            let Some((wall, s)) = self.free_wall_span(span) else {
                continue;
            };
            let frame = self.wall_frame(wall, s);
            for k in 0..copies {
                let x = -span / 2.0 + w / 2.0 + k as f32 * (w + gap);
                let centre = V3::new(x, thickness / 2.0, z);
                let half = V3::new(w / 2.0, thickness / 2.0, h / 2.0);
                self.solids.push(frame.cuboid(centre, half, material));
                self.interest.push(frame.point(centre));
            }
        }
    }

    /// A random free stretch of `span` metres of wall above furniture height, reserved:
    /// (wall, position of its centre along the wall).
    fn free_wall_span(&mut self, span: f32) -> Option<(usize, f32)> {
        for _ in 0..20 {
            let wall = self.rng.random_range(0..4);
            let length = self.wall_length(wall);
            if length < span + 0.4 {
                continue;
            }
            let s = self
                .rng
                .random_range(0.2 + span / 2.0..length - 0.2 - span / 2.0);
            let (lo, hi) = (s - span / 2.0, s + span / 2.0);
            let taken = self
                .wall_spans
                .iter()
                .any(|&(w2, a, b)| w2 == wall && lo < b + 0.1 && a < hi + 0.1);
            if !taken {
                self.wall_spans.push((wall, lo, hi));
                return Some((wall, s));
            }
        }
        None
    }

    /// One or two ceiling lamps: an emissive disc (casting no shadow) with the light just below.
    fn place_lights(&mut self) -> Vec<Light> {
        let n = if self.rng.random_bool(0.5) { 1 } else { 2 };
        let fixture_texture = self.texture(
            TextureSpec::Plain {
                base: [1.0, 1.0, 1.0],
                seed: 0,
            },
            4,
        );
        let mut lights = Vec::new();
        for k in 0..n {
            let (x0, x1) = if n == 1 {
                (0.35, 0.65)
            } else if k == 0 {
                (0.2, 0.45)
            } else {
                (0.55, 0.8)
            };
            let position = V3::new(
                self.size.x * self.rng.random_range(x0..x1),
                self.size.y * self.rng.random_range(0.3..0.7),
                self.size.z - 0.12,
            );
            let warmth = self.rng.random_range(0.0..0.15);
            let power = self.rng.random_range(5.0..7.0) / n as f32 * if n == 2 { 1.3 } else { 1.0 };
            let colour = [1.0, 1.0 - warmth * 0.5, 1.0 - warmth];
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
            let r = self.rng.random_range(0.12..0.22);
            self.solids.push(Solid {
                shape: Shape::Cylinder {
                    radius_m: r,
                    half_height_m: 0.02,
                },
                local_to_world: M3::IDENTITY,
                centre_m: V3::new(position.x, position.y, self.size.z - 0.02),
                material,
                casts_shadow: false,
            });
        }
        lights
    }
}

/// HSV (each in [0, 1]) to sRGB.
fn hsv(h: f32, s: f32, v: f32) -> Srgb {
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

/// A light, mostly desaturated wall colour.
fn wall_colour(rng: &mut ChaCha8Rng) -> Srgb {
    hsv(
        rng.random(),
        rng.random_range(0.03..0.3),
        rng.random_range(0.7..0.93),
    )
}

fn wood_colour(rng: &mut ChaCha8Rng) -> Srgb {
    hsv(
        rng.random_range(0.05..0.11),
        rng.random_range(0.35..0.7),
        rng.random_range(0.35..0.8),
    )
}

/// The linear multiplier that turns a white texture into sRGB `colour`.
fn srgb_tint(colour: Srgb) -> [f32; 3] {
    colour.map(|c| c.powf(2.2) / 0.9f32.powf(2.2))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn random_scene(seed: u64, index: u32) -> Scene {
        random_scene_with_detail(seed, index, SceneDetail::PREVIEW)
    }

    #[test]
    fn scenes_are_reproducible_and_differ_by_index() {
        let a = random_scene(5, 1);
        let b = random_scene(5, 1);
        let c = random_scene(5, 2);
        assert_eq!(a.solids, b.solids);
        assert_eq!(a.room_size_m, b.room_size_m);
        assert_ne!(a.solids, c.solids);
    }

    #[test]
    fn scenes_have_content_and_room_to_walk() {
        for index in 0..4 {
            let scene = random_scene(11, index);
            assert!(
                scene.solids.len() >= 5,
                "scene {index}: {} solids",
                scene.solids.len()
            );
            assert!(scene.interest_points_m.len() >= 3);
            assert!(!scene.lights.is_empty() && scene.lights.len() <= 2);
            for s in &scene.solids {
                let b = s.bounds();
                assert!(
                    b.min.z >= -1e-4 && b.max.z <= scene.room_size_m.z + 1e-4,
                    "{b:?}"
                );
            }
        }
    }
}
