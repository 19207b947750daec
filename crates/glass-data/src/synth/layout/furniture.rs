//! Furniture-like items, each built in its own [`ItemFrame`] (local x along the wall, y into
//! the room, z up): the sizes and materials are drawn once, and the returned closure places
//! the same item at each candidate position the placement tries.

use rand::Rng;

use super::{hsv, srgb_tint, Builder, Item, ItemFrame, Palette};
use crate::synth::math::{M3, V3};
use crate::synth::scene::UvMapping;
use crate::synth::texture::TextureSpec;

impl Builder<'_> {
    pub(super) fn cabinet(&mut self, p: &Palette) {
        let w = self.rng.random_range(0.5..1.4);
        let d = self.rng.random_range(0.35..0.6);
        let h = self.rng.random_range(0.5..1.9);
        let body = if self.rng.random_bool(0.5) {
            p.wood
        } else {
            p.paint
        };
        let body = self.tinted(body, 0.3);
        let drawers = if self.rng.random_bool(0.6) {
            self.rng.random_range(2..5)
        } else {
            0
        };
        let front = self.tinted(p.paint, 0.4);
        let handle = p.metal;
        let build = move |f: &ItemFrame| {
            let mut solids = vec![f.cuboid(
                V3::new(0.0, 0.02 + d / 2.0, h / 2.0),
                V3::new(w / 2.0, d / 2.0, h / 2.0),
                body,
            )];
            let cell = h / drawers.max(1) as f32;
            for k in 0..drawers {
                let zc = cell * (k as f32 + 0.5);
                solids.push(f.cuboid(
                    V3::new(0.0, 0.02 + d + 0.008, zc),
                    V3::new(w / 2.0 - 0.03, 0.008, cell / 2.0 - 0.02),
                    front,
                ));
                solids.push(f.cuboid(
                    V3::new(0.0, 0.02 + d + 0.025, zc + cell * 0.25),
                    V3::new(0.06, 0.01, 0.01),
                    handle,
                ));
            }
            Item {
                solids,
                interest: vec![f.point(V3::new(0.0, d, h * 0.6))],
            }
        };
        self.place_on_wall(w, &build);
    }

    pub(super) fn bookshelf(&mut self, p: &Palette) {
        let w = self.rng.random_range(0.6..1.2);
        let d = self.rng.random_range(0.28..0.4);
        let h = self.rng.random_range(1.2..2.0);
        let shelves = self.rng.random_range(3..6);
        let frame_material = self.tinted(p.wood, 0.3);
        let board = 0.02;
        // Books per shelf row (x centre, width, height, depth in metres; material), chosen now
        // so that the placement retries do not consume the random stream differently.
        let row_h = (h - board) / shelves as f32;
        let mut books: Vec<Vec<Book>> = Vec::new();
        for _ in 0..shelves {
            let mut row = Vec::new();
            let mut x = -w / 2.0 + board + 0.01;
            while x < w / 2.0 - board - 0.06 {
                if self.rng.random_bool(0.12) {
                    x += self.rng.random_range(0.03..0.15);
                    continue;
                }
                let bw = self.rng.random_range(0.02..0.06);
                let bh = (row_h - board) * self.rng.random_range(0.55..0.92);
                let bd = d * self.rng.random_range(0.6..0.95);
                let colour = hsv(
                    self.rng.random(),
                    self.rng.random_range(0.3..0.8),
                    self.rng.random_range(0.25..0.9),
                );
                let m = self.tinted(p.book, 0.0);
                self.materials[m].tint = srgb_tint(colour);
                row.push(Book(x + bw / 2.0, bw, bh, bd, m));
                x += bw + 0.002;
            }
            books.push(row);
        }
        let build = move |f: &ItemFrame| {
            let yc = 0.01 + d / 2.0;
            let mut solids = vec![
                f.cuboid(
                    V3::new(-w / 2.0 + board / 2.0, yc, h / 2.0),
                    V3::new(board / 2.0, d / 2.0, h / 2.0),
                    frame_material,
                ),
                f.cuboid(
                    V3::new(w / 2.0 - board / 2.0, yc, h / 2.0),
                    V3::new(board / 2.0, d / 2.0, h / 2.0),
                    frame_material,
                ),
                f.cuboid(
                    V3::new(0.0, 0.01 + board / 2.0, h / 2.0),
                    V3::new(w / 2.0, board / 2.0, h / 2.0),
                    frame_material,
                ),
            ];
            for k in 0..=shelves {
                let z = k as f32 * row_h + board / 2.0;
                solids.push(f.cuboid(
                    V3::new(0.0, yc, z),
                    V3::new(w / 2.0 - board, d / 2.0, board / 2.0),
                    frame_material,
                ));
            }
            for (k, row) in books.iter().enumerate() {
                let z0 = k as f32 * row_h + board;
                for &Book(x, bw, bh, bd, m) in row {
                    solids.push(f.cuboid(
                        V3::new(x, 0.01 + board + bd / 2.0, z0 + bh / 2.0),
                        V3::new(bw / 2.0, bd / 2.0, bh / 2.0),
                        m,
                    ));
                }
            }
            Item {
                solids,
                interest: vec![
                    f.point(V3::new(0.0, d, h * 0.5)),
                    f.point(V3::new(0.0, d, h * 0.8)),
                ],
            }
        };
        self.place_on_wall(w, &build);
    }

    pub(super) fn stairs(&mut self, p: &Palette) {
        // At most 5 steps of 0.3 m: the stairs stay shallower than 1.5 m, leaving room to walk.
        let steps = self.rng.random_range(3..6);
        let rise = self.rng.random_range(0.15..0.2);
        let run = self.rng.random_range(0.25..0.3);
        let w = self.rng.random_range(0.8..1.2);
        let material = if self.rng.random_bool(0.5) {
            p.wood
        } else {
            p.metal
        };
        let material = self.tinted(material, 0.2);
        let build = move |f: &ItemFrame| {
            let solids = (0..steps)
                .map(|j| {
                    let height = (steps - j) as f32 * rise;
                    f.cuboid(
                        V3::new(0.0, (j as f32 + 0.5) * run, height / 2.0),
                        V3::new(w / 2.0, run / 2.0, height / 2.0),
                        material,
                    )
                })
                .collect();
            Item {
                solids,
                interest: vec![f.point(V3::new(
                    0.0,
                    steps as f32 * run * 0.5,
                    steps as f32 * rise * 0.5,
                ))],
            }
        };
        self.place_on_wall(w, &build);
    }

    pub(super) fn sofa(&mut self, p: &Palette) {
        let w = self.rng.random_range(1.3..2.0);
        let d = self.rng.random_range(0.75..0.9);
        let material = self.tinted(p.fabric, 0.3);
        let build = move |f: &ItemFrame| {
            let solids = vec![
                f.cuboid(
                    V3::new(0.0, 0.02 + d / 2.0, 0.22),
                    V3::new(w / 2.0, d / 2.0, 0.22),
                    material,
                ),
                f.cuboid(
                    V3::new(0.0, 0.02 + 0.1, 0.6),
                    V3::new(w / 2.0, 0.1, 0.2),
                    material,
                ),
                f.cuboid(
                    V3::new(-w / 2.0 + 0.1, 0.02 + d / 2.0, 0.55),
                    V3::new(0.1, d / 2.0, 0.12),
                    material,
                ),
                f.cuboid(
                    V3::new(w / 2.0 - 0.1, 0.02 + d / 2.0, 0.55),
                    V3::new(0.1, d / 2.0, 0.12),
                    material,
                ),
            ];
            Item {
                solids,
                interest: vec![f.point(V3::new(0.0, d * 0.5, 0.45))],
            }
        };
        self.place_on_wall(w, &build);
    }

    /// Identical crates in a row, sometimes stacked: repetitive geometry and texture.
    pub(super) fn crate_row(&mut self, p: &Palette) {
        let n = self.rng.random_range(3..6);
        let side = self.rng.random_range(0.3..0.5);
        let gap = self.rng.random_range(0.02..0.15);
        let stacked = self.rng.random_bool(0.4);
        let material = if self.rng.random_bool(0.6) {
            p.pattern
        } else {
            p.wood
        };
        let w = n as f32 * side + (n - 1) as f32 * gap;
        let build = move |f: &ItemFrame| {
            let mut solids = Vec::new();
            for k in 0..n {
                let x = -w / 2.0 + side / 2.0 + k as f32 * (side + gap);
                solids.push(f.cuboid(
                    V3::new(x, 0.03 + side / 2.0, side / 2.0),
                    V3::new(side / 2.0, side / 2.0, side / 2.0),
                    material,
                ));
                if stacked && k % 2 == 0 {
                    solids.push(f.cuboid(
                        V3::new(x, 0.03 + side / 2.0, side * 1.5),
                        V3::new(side / 2.0, side / 2.0, side / 2.0),
                        material,
                    ));
                }
            }
            Item {
                solids,
                interest: vec![f.point(V3::new(0.0, side, side * 0.8))],
            }
        };
        self.place_on_wall(w, &build);
    }

    /// A board leaning against the wall: a tilted plane.
    pub(super) fn leaning_board(&mut self, p: &Palette) {
        let w = self.rng.random_range(0.5..1.0);
        let h = self.rng.random_range(1.0..1.8);
        let angle = self.rng.random_range(0.12..0.35f32);
        let material = if self.rng.random_bool(0.5) {
            p.wood
        } else {
            p.pattern
        };
        let material = self.tinted(material, 0.2);
        let t = 0.02;
        let build = move |f: &ItemFrame| {
            // Lowest corner on the floor, the top edge against the wall.
            let (s, c) = angle.sin_cos();
            let centre = V3::new(
                0.0,
                h / 2.0 * s + t / 2.0 * c + 0.005,
                h / 2.0 * c + t / 2.0 * s,
            );
            let solids = vec![f.solid(
                centre,
                V3::new(w / 2.0, t / 2.0, h / 2.0),
                M3::roll_x(angle),
                material,
            )];
            Item {
                solids,
                interest: vec![f.point(centre)],
            }
        };
        self.place_on_wall(w, &build);
    }

    /// A desk against the wall with a screen (depth dropout) and clutter.
    pub(super) fn wall_table(&mut self, p: &Palette) {
        let w = self.rng.random_range(0.9..1.6);
        let d = self.rng.random_range(0.55..0.8);
        let top = self.tinted(p.wood, 0.3);
        let legs = p.metal;
        let clutter = self.clutter(w, d);
        let screen_texture = self.texture(
            TextureSpec::Plain {
                base: [0.03, 0.03, 0.035],
                seed: 1,
            },
            8,
        );
        let screen = self.material(
            screen_texture,
            UvMapping::World {
                metres_per_tile: 1.0,
            },
            [1.0; 3],
        );
        self.materials[screen].depth_dropout = 0.7;
        let with_screen = self.rng.random_bool(0.6);
        let chair = self.rng.random_bool(0.7).then(|| self.chair_spec(p));
        let build = move |f: &ItemFrame| {
            let mut item = table_solids(
                f,
                V3::new(0.0, 0.02 + d / 2.0, 0.0),
                w,
                d,
                0.74,
                top,
                legs,
                &clutter,
            );
            if with_screen {
                item.solids.push(f.cuboid(
                    V3::new(0.0, 0.12, 0.74 + 0.05 + 0.22),
                    V3::new(0.3, 0.02, 0.2),
                    screen,
                ));
                item.solids.push(f.cuboid(
                    V3::new(0.0, 0.12, 0.74 + 0.03),
                    V3::new(0.1, 0.06, 0.03),
                    legs,
                ));
            }
            if let Some(chair) = &chair {
                let at = V3::new(w * 0.1, 0.02 + d + 0.05, 0.0);
                item.solids
                    .extend(chair.solids(f, at, std::f32::consts::PI));
            }
            item
        };
        self.place_on_wall(w, &build);
    }

    pub(super) fn bins(&mut self, p: &Palette) {
        let r = self.rng.random_range(0.12..0.25);
        let h = self.rng.random_range(0.3..0.7);
        let material = if self.rng.random_bool(0.5) {
            p.metal
        } else {
            p.paint
        };
        let material = self.tinted(material, 0.5);
        let build = move |f: &ItemFrame| Item {
            solids: vec![f.cylinder(V3::new(0.0, 0.03 + r, h / 2.0), r, h, material)],
            interest: vec![f.point(V3::new(0.0, r, h))],
        };
        self.place_on_wall(2.0 * r, &build);
    }

    /// Small objects on a table top of `w x d`: (x, y, kind, size a, size b, material), with
    /// kind 0 = box (book, parcel), 1 = cylinder (cup, vase).
    pub(super) fn clutter(&mut self, w: f32, d: f32) -> Vec<(f32, f32, u8, f32, f32, usize)> {
        let n = self.rng.random_range(1..5);
        let paint = self.materials.len();
        let seed = self.seed();
        let paint_texture = self.texture(
            TextureSpec::Plain {
                base: [0.9, 0.9, 0.9],
                seed,
            },
            64,
        );
        self.material(
            paint_texture,
            UvMapping::World {
                metres_per_tile: 0.5,
            },
            [1.0; 3],
        );
        (0..n)
            .map(|_| {
                let kind = self.rng.random_range(0..2u8);
                let a = self.rng.random_range(0.04..0.15);
                let b = self.rng.random_range(0.05..0.3);
                let x = self.rng.random_range(-w / 2.0 + 0.15..w / 2.0 - 0.15);
                let y = self.rng.random_range(-d / 2.0 + 0.15..d / 2.0 - 0.1);
                let m = self.tinted(paint, 0.0);
                let colour = hsv(
                    self.rng.random(),
                    self.rng.random_range(0.2..0.9),
                    self.rng.random_range(0.3..0.95),
                );
                self.materials[m].tint = srgb_tint(colour);
                (x, y, kind, a, b, m)
            })
            .collect()
    }

    pub(super) fn middle_table(&mut self, p: &Palette) -> Box<dyn Fn(&ItemFrame) -> Item> {
        let w = self.rng.random_range(0.9..1.6);
        let d = self.rng.random_range(0.6..1.0);
        let top = self.tinted(p.wood, 0.3);
        let legs = self.tinted(p.wood, 0.5);
        let clutter = self.clutter(w, d);
        let height = self.rng.random_range(0.7..0.78);
        // Chairs on the long sides: none, one each, or two each on long tables.
        let per_side = match self.rng.random_range(0..3) {
            0 => 0,
            1 => 1,
            _ if w > 1.2 => 2,
            _ => 1,
        };
        let chair = self.chair_spec(p);
        Box::new(move |f: &ItemFrame| {
            let mut item = table_solids(f, V3::ZERO, w, d, height, top, legs, &clutter);
            for k in 0..per_side {
                let x = if per_side == 1 {
                    0.0
                } else {
                    (k as f32 - 0.5) * w * 0.5
                };
                let y = d / 2.0 + 0.1;
                item.solids
                    .extend(chair.solids(f, V3::new(x, -y, 0.0), 0.0));
                item.solids
                    .extend(chair.solids(f, V3::new(-x, y, 0.0), std::f32::consts::PI));
            }
            item
        })
    }

    /// A chair's sizes and materials.
    pub(super) fn chair_spec(&mut self, p: &Palette) -> ChairSpec {
        let wooden = self.rng.random_bool(0.5);
        ChairSpec {
            seat_m: self.rng.random_range(0.4..0.48),
            height_m: self.rng.random_range(0.43..0.48),
            back_m: self.rng.random_range(0.35..0.5),
            seat: if wooden {
                self.tinted(p.wood, 0.3)
            } else {
                self.tinted(p.fabric, 0.3)
            },
            legs: if wooden {
                self.tinted(p.wood, 0.4)
            } else {
                p.metal
            },
        }
    }

    /// Cardboard boxes against a wall, sometimes stacked.
    pub(super) fn floor_boxes(&mut self, p: &Palette) {
        let n = self.rng.random_range(1..4);
        let sizes: Vec<V3> = (0..n)
            .map(|_| {
                V3::new(
                    self.rng.random_range(0.25..0.6),
                    self.rng.random_range(0.25..0.5),
                    self.rng.random_range(0.2..0.45),
                )
            })
            .collect();
        let materials: Vec<usize> = (0..n).map(|_| self.tinted(p.cardboard, 0.25)).collect();
        let twists: Vec<f32> = (0..n).map(|_| self.rng.random_range(-0.15..0.15)).collect();
        let w = sizes.iter().map(|s| s.x).fold(0.0, f32::max);
        let build = move |f: &ItemFrame| {
            let mut z = 0.0;
            let mut solids = Vec::new();
            for ((size, &m), &twist) in sizes.iter().zip(&materials).zip(&twists) {
                let centre = V3::new(0.0, 0.03 + size.y / 2.0, z + size.z / 2.0);
                solids.push(f.solid(centre, *size * 0.5, M3::yaw(twist), m));
                z += size.z;
            }
            Item {
                interest: vec![f.point(V3::new(0.0, 0.2, z * 0.6))],
                solids,
            }
        };
        self.place_on_wall(w, &build);
    }

    /// A door in its frame, flush with the wall but for a few centimetres of relief.
    pub(super) fn door(&mut self, p: &Palette) {
        let w = self.rng.random_range(0.8..0.95);
        let h = self.rng.random_range(1.98..2.1f32).min(self.size.z - 0.2);
        let panel = if self.rng.random_bool(0.5) {
            p.wood
        } else {
            p.paint
        };
        let panel = self.tinted(panel, 0.3);
        let frame_material = self.tinted(p.paint, 0.15);
        let handle = p.metal;
        let build = move |f: &ItemFrame| {
            let jamb = V3::new(0.035, 0.025, h / 2.0 + 0.035);
            let solids = vec![
                f.cuboid(
                    V3::new(0.0, 0.0, h / 2.0),
                    V3::new(w / 2.0, 0.02, h / 2.0),
                    panel,
                ),
                f.cuboid(
                    V3::new(-w / 2.0 - 0.035, 0.0, h / 2.0 + 0.035),
                    jamb,
                    frame_material,
                ),
                f.cuboid(
                    V3::new(w / 2.0 + 0.035, 0.0, h / 2.0 + 0.035),
                    jamb,
                    frame_material,
                ),
                f.cuboid(
                    V3::new(0.0, 0.0, h + 0.035),
                    V3::new(w / 2.0 + 0.07, 0.025, 0.035),
                    frame_material,
                ),
                f.cuboid(
                    V3::new(w / 2.0 - 0.09, 0.045, 1.0),
                    V3::new(0.06, 0.02, 0.012),
                    handle,
                ),
            ];
            Item {
                solids,
                interest: vec![f.point(V3::new(0.0, 0.02, 1.1))],
            }
        };
        self.place_on_wall(w + 0.15, &build);
    }

    /// A window: a bright glass pane (which a Kinect does not see: depth holes), frame,
    /// mullion and sill.
    pub(super) fn window(&mut self, p: &Palette) {
        let w = self.rng.random_range(0.8..1.6);
        let h = self.rng.random_range(0.9..1.3);
        let sill = self
            .rng
            .random_range(0.8..1.0f32)
            .min(self.size.z - h - 0.2);
        let seed = self.seed();
        let sky_texture = self.texture(
            TextureSpec::Plaster {
                base: [0.75, 0.85, 0.95],
                contrast: 0.15,
                seed,
            },
            64,
        );
        let glass = self.material(sky_texture, UvMapping::Fit, [0.3; 3]);
        let brightness = self.rng.random_range(0.5..0.9);
        self.materials[glass].emission = [0.85 * brightness, 0.92 * brightness, brightness];
        self.materials[glass].depth_dropout = 0.95;
        let frame_material = self.tinted(p.paint, 0.1);
        let build = move |f: &ItemFrame| {
            let zc = sill + h / 2.0;
            let bar = 0.03;
            let mut solids = vec![f.cuboid(
                V3::new(0.0, 0.0, zc),
                V3::new(w / 2.0, 0.01, h / 2.0),
                glass,
            )];
            for x in [-w / 2.0, 0.0, w / 2.0] {
                solids.push(f.cuboid(
                    V3::new(x, 0.02, zc),
                    V3::new(bar, 0.02, h / 2.0 + bar),
                    frame_material,
                ));
            }
            for z in [sill, sill + h] {
                solids.push(f.cuboid(
                    V3::new(0.0, 0.02, z),
                    V3::new(w / 2.0 + bar, 0.02, bar),
                    frame_material,
                ));
            }
            solids.push(f.cuboid(
                V3::new(0.0, 0.08, sill - bar),
                V3::new(w / 2.0 + 0.06, 0.08, 0.015),
                frame_material,
            ));
            Item {
                solids,
                interest: Vec::new(),
            }
        };
        self.place_on_wall(w + 0.15, &build);
    }

    /// A rug under the middle of the room: a flat patterned slab, not an obstacle.
    pub(super) fn rug(&mut self) {
        let spec = match self.rng.random_range(0..3) {
            0 => TextureSpec::Motif {
                cells: self.rng.random_range(3..7),
                background: hsv(self.rng.random(), 0.5, 0.5),
                ink: hsv(self.rng.random(), 0.4, 0.85),
                shape: crate::synth::texture::MotifShape::Diamond,
                seed: self.rng.random(),
            },
            1 => TextureSpec::Stripes {
                stripes: self.rng.random_range(4..10),
                colour_a: hsv(self.rng.random(), 0.5, 0.6),
                colour_b: hsv(self.rng.random(), 0.3, 0.85),
                duty: 0.5,
                seed: self.rng.random(),
            },
            _ => TextureSpec::Carpet {
                base: hsv(self.rng.random(), 0.5, 0.55),
                seed: self.rng.random(),
            },
        };
        let texture = self.texture(spec, self.texture_size / 2);
        let material = self.material(texture, UvMapping::Fit, [1.0; 3]);
        let half = V3::new(
            self.rng.random_range(0.7..1.3),
            self.rng.random_range(0.5..0.9),
            0.005,
        );
        let centre = V3::new(
            self.size.x / 2.0 + self.rng.random_range(-0.4..0.4),
            self.size.y / 2.0 + self.rng.random_range(-0.4..0.4),
            0.005,
        );
        let yaw = if self.rng.random_bool(0.5) {
            0.0
        } else {
            std::f32::consts::FRAC_PI_2
        };
        let frame = ItemFrame {
            origin: V3::ZERO,
            yaw,
        };
        let mut rug = frame.cuboid(V3::ZERO, half, material);
        rug.centre_m = centre;
        self.solids.push(rug);
        self.interest.push(centre);
    }

    /// Skirting boards along the four walls.
    pub(super) fn baseboards(&mut self, p: &Palette) {
        let height = self.rng.random_range(0.06..0.1);
        let base = if self.rng.random_bool(0.6) {
            p.paint
        } else {
            p.wood
        };
        let material = self.tinted(base, 0.2);
        for wall in 0..4 {
            let length = self.wall_length(wall);
            let f = self.wall_frame(wall, length / 2.0);
            let board = f.cuboid(
                V3::new(0.0, 0.008, height / 2.0),
                V3::new(length / 2.0, 0.008, height / 2.0),
                material,
            );
            self.solids.push(board);
        }
    }

    /// A floating shelf with a few books and pots, between 1.1 and 1.7 m on a free wall span.
    pub(super) fn wall_shelf(&mut self, p: &Palette) {
        let w = self.rng.random_range(0.6..1.2);
        let d = self.rng.random_range(0.2..0.28);
        let z = self.rng.random_range(1.1..1.7);
        let shelf = self.tinted(p.wood, 0.3);
        let mut items = Vec::new();
        let mut x = -w / 2.0 + 0.05;
        while x < w / 2.0 - 0.12 {
            let colour = hsv(
                self.rng.random(),
                self.rng.random_range(0.3..0.8),
                self.rng.random_range(0.3..0.9),
            );
            let m = self.tinted(p.book, 0.0);
            self.materials[m].tint = srgb_tint(colour);
            let cylinder = self.rng.random_bool(0.3);
            let a = self.rng.random_range(0.03..0.08);
            let b = self.rng.random_range(0.12..0.25);
            items.push((x + a, cylinder, a, b, m));
            x += 2.0 * a + self.rng.random_range(0.0..0.12);
        }
        let Some((wall, s)) = self.free_wall_span(w) else {
            return;
        };
        let f = self.wall_frame(wall, s);
        self.solids.push(f.cuboid(
            V3::new(0.0, d / 2.0, z),
            V3::new(w / 2.0, d / 2.0, 0.012),
            shelf,
        ));
        for (x, cylinder, a, b, m) in items {
            let centre = V3::new(x, d * 0.5, z + 0.012 + b / 2.0);
            self.solids.push(if cylinder {
                f.cylinder(centre, a.min(d * 0.45), b, m)
            } else {
                f.cuboid(centre, V3::new(a.min(0.04), d * 0.4, b / 2.0), m)
            });
        }
        self.interest.push(f.point(V3::new(0.0, d, z + 0.1)));
    }
}

/// A book on a shelf: x centre, width, height, depth (metres), material.
#[derive(Clone, Copy)]
struct Book(f32, f32, f32, f32, usize);

/// A chair's sizes (metres) and materials.
#[derive(Clone, Copy)]
pub(super) struct ChairSpec {
    seat_m: f32,
    height_m: f32,
    back_m: f32,
    seat: usize,
    legs: usize,
}

impl ChairSpec {
    /// The chair standing at `at` (item frame) and facing local +y turned by `yaw`.
    fn solids(&self, f: &ItemFrame, at: V3, yaw: f32) -> Vec<crate::synth::scene::Solid> {
        let c = ItemFrame {
            origin: f.point(at),
            yaw: f.yaw + yaw,
        };
        let (s, h) = (self.seat_m / 2.0, self.height_m);
        let mut solids = vec![
            c.cuboid(V3::new(0.0, 0.0, h - 0.02), V3::new(s, s, 0.02), self.seat),
            c.cuboid(
                V3::new(0.0, -s + 0.015, h + self.back_m / 2.0),
                V3::new(s, 0.015, self.back_m / 2.0),
                self.seat,
            ),
        ];
        for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
            let leg = V3::new(sx * (s - 0.02), sy * (s - 0.02), (h - 0.04) / 2.0);
            solids.push(c.cuboid(leg, V3::new(0.017, 0.017, (h - 0.04) / 2.0), self.legs));
        }
        solids
    }
}

impl Builder<'_> {
    pub(super) fn round_table(&mut self, p: &Palette) -> Box<dyn Fn(&ItemFrame) -> Item> {
        let r = self.rng.random_range(0.3..0.5);
        let h = self.rng.random_range(0.5..0.78);
        let top = self.tinted(p.paint, 0.3);
        let stem = p.metal;
        Box::new(move |f: &ItemFrame| Item {
            solids: vec![
                f.cylinder(V3::new(0.0, 0.0, h - 0.02), r, 0.04, top),
                f.cylinder(V3::new(0.0, 0.0, (h - 0.04) / 2.0), 0.04, h - 0.04, stem),
                f.cylinder(V3::new(0.0, 0.0, 0.015), 0.25, 0.03, stem),
            ],
            interest: vec![f.point(V3::new(0.0, 0.0, h))],
        })
    }

    pub(super) fn column(&mut self, p: &Palette) -> Box<dyn Fn(&ItemFrame) -> Item> {
        let r = self.rng.random_range(0.12..0.25);
        let h = self.size.z;
        let material = self.tinted(p.paint, 0.2);
        Box::new(move |f: &ItemFrame| Item {
            solids: vec![f.cylinder(V3::new(0.0, 0.0, h / 2.0), r, h, material)],
            interest: vec![f.point(V3::new(0.0, 0.0, 1.0))],
        })
    }
}

/// A table of `w x d` with its top at `height` (metres), four legs and clutter on top.
#[allow(clippy::too_many_arguments)]
fn table_solids(
    f: &ItemFrame,
    centre: V3,
    w: f32,
    d: f32,
    height: f32,
    top: usize,
    legs: usize,
    clutter: &[(f32, f32, u8, f32, f32, usize)],
) -> Item {
    let t = 0.035;
    let mut solids = vec![f.cuboid(
        centre + V3::new(0.0, 0.0, height - t / 2.0),
        V3::new(w / 2.0, d / 2.0, t / 2.0),
        top,
    )];
    for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
        let leg = centre
            + V3::new(
                sx * (w / 2.0 - 0.06),
                sy * (d / 2.0 - 0.06),
                (height - t) / 2.0,
            );
        solids.push(f.cuboid(leg, V3::new(0.025, 0.025, (height - t) / 2.0), legs));
    }
    for &(x, y, kind, a, b, m) in clutter {
        let base = centre + V3::new(x, y, height);
        solids.push(match kind {
            0 => f.cuboid(
                base + V3::new(0.0, 0.0, a * 0.4),
                V3::new(b * 0.5, a, a * 0.4),
                m,
            ),
            _ => f.cylinder(base + V3::new(0.0, 0.0, b * 0.5), a * 0.5, b, m),
        });
    }
    Item {
        solids,
        interest: vec![f.point(centre + V3::new(0.0, 0.0, height))],
    }
}
