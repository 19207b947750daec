//! Pictures of a registration, drawn at the query image's own resolution (the 640x480 frame,
//! not the network's 128x96 input; a network image alone is drawn enlarged):
//! - [`match_picture`]: the query beside a rendering of the cloud, with a seeded sample of at
//!   most [`MAX_MATCH_LINES`] matches spread over the image, each a dot at its pixel and a line
//!   to its point's projection, green where inlier and red where not, a caption with the counts
//!   and a legend;
//! - [`projection_picture`]: the cloud rendered over the query by one or more poses (the
//!   estimate, and the truth where there is one), coloured by camera depth (viridis), with a
//!   colour bar.
//!
//! Text is drawn with the 8x8 bitmap font of the `font8x8` crate (MIT), so that a picture needs
//! no font file outside the binary.

use glass_geometry::{Intrinsics, Pixel, Se3};
use glass_train::pipeline::{scale_intrinsics, Correspondences, ZoomWindow};
use image::{Rgb, RgbImage};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// A match is a true one when its point, moved by the true pose, projects within this many
/// pixels of the network image of its pixel: the paper's PnP-RANSAC threshold, so that green
/// means the same against the truth as a PnP inlier means against the estimate.
pub const TRUE_MATCH_NETWORK_PX: f64 = 8.0;

/// At most this many match lines in [`match_picture`]: more hide each other.
pub const MAX_MATCH_LINES: usize = 150;

/// Height of the caption band under every picture, px: the pictures are `panels x width` by
/// `height + CAPTION_PX` for a `width x height` query.
pub const CAPTION_PX: u32 = 64;

/// A query narrower than this (a network image alone) is drawn enlarged by a whole factor to at
/// least this width, so that its caption fits.
pub const MIN_PANEL_WIDTH_PX: u32 = 640;

/// Colour of an inlier match.
pub const GOOD_MATCH: Rgb<u8> = Rgb([40, 220, 60]);
/// Colour of an outlier match.
pub const BAD_MATCH: Rgb<u8> = Rgb([235, 40, 40]);

/// A rendered point is a square this many times its spacing (the voxel) across, so that
/// neighbours overlap into surfaces instead of a mosaic with gaps.
const SPLAT_PER_POINT: f64 = 1.5;

const CAPTION_BACKGROUND: Rgb<u8> = Rgb([24, 24, 24]);
const CAPTION_TEXT: Rgb<u8> = Rgb([235, 235, 235]);
const EMPTY_RENDER: Rgb<u8> = Rgb([16, 16, 16]);

/// Where the network image's pixels lie in the query image: the network image is `window` of
/// the query (all of it, or the `--lens-focal-px` window of `lens_window`) resized to
/// `network_width x network_height`, as `network_image` does with `scale_intrinsics`'s
/// pixel-centre convention (`u_network + 0.5 = (u_window + 0.5) * network_width / window.width`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NetworkPixels {
    pub window: ZoomWindow,
    pub network_width: u32,
    pub network_height: u32,
}

impl NetworkPixels {
    /// The whole `query_width x query_height` image resized to the network's size.
    pub fn whole_image(
        query_width: u32,
        query_height: u32,
        network_width: u32,
        network_height: u32,
    ) -> Self {
        Self {
            window: ZoomWindow {
                x0: 0,
                y0: 0,
                width: query_width,
                height: query_height,
            },
            network_width,
            network_height,
        }
    }

    /// Query-image pixels of this many per network-image pixel (across).
    pub fn query_px_per_network_px(&self) -> f64 {
        f64::from(self.window.width) / f64::from(self.network_width)
    }

    /// A network-image pixel in the query image's pixels.
    pub fn to_query(self, p: Pixel) -> Pixel {
        let sx = f64::from(self.network_width) / f64::from(self.window.width);
        let sy = f64::from(self.network_height) / f64::from(self.window.height);
        Pixel {
            u: (p.u + 0.5) / sx - 0.5 + self.window.x0 as f64,
            v: (p.v + 0.5) / sy - 0.5 + self.window.y0 as f64,
        }
    }
}

/// The query a picture is drawn on: the image at its own resolution, its intrinsics, and where
/// the network image's pixels (those of the matches) lie in it.
#[derive(Debug, Clone)]
pub struct QueryView {
    pub image: RgbImage,
    pub intrinsics: Intrinsics,
    pub network: NetworkPixels,
}

impl QueryView {
    /// A network image alone (no full-resolution query at hand, as in `glass eval --dump`):
    /// enlarged by the smallest whole factor that makes it [`MIN_PANEL_WIDTH_PX`] wide (drawn
    /// as it is should its intrinsics not scale, which valid ones always do).
    pub fn of_network_image(image: &RgbImage, intrinsics: &Intrinsics) -> Self {
        let (w, h) = (image.width().max(1), image.height().max(1));
        let factor = MIN_PANEL_WIDTH_PX.div_ceil(w).max(1);
        let (wq, hq) = (w * factor, h * factor);
        match scale_intrinsics(
            intrinsics,
            (w as usize, h as usize),
            (wq as usize, hq as usize),
        ) {
            Ok(k) => Self {
                image: image::imageops::resize(
                    image,
                    wq,
                    hq,
                    image::imageops::FilterType::Triangle,
                ),
                intrinsics: k,
                network: NetworkPixels::whole_image(wq, hq, w, h),
            },
            Err(_) => Self {
                image: image.clone(),
                intrinsics: *intrinsics,
                network: NetworkPixels::whole_image(w, h, w, h),
            },
        }
    }

    /// The matched pixels in the query's pixels.
    pub fn query_pixels(&self, correspondences: &Correspondences) -> Vec<Pixel> {
        correspondences
            .pixels
            .iter()
            .map(|&p| self.network.to_query(p))
            .collect()
    }
}

/// What decided which matches are inliers, for the legend.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InlierSource {
    /// [`true_match_mask`]: the ground truth.
    Truth,
    /// The final pose's PnP-RANSAC inlier mask (no ground truth).
    EstimatedPose,
}

/// Viridis (matplotlib's perceptually uniform map) over `t` in [0, 1], dark blue-violet to
/// yellow, by linear steps between nine of its entries.
pub fn viridis(t: f64) -> Rgb<u8> {
    const STOPS: [[u8; 3]; 9] = [
        [68, 1, 84],
        [71, 44, 122],
        [59, 81, 139],
        [44, 113, 142],
        [33, 144, 141],
        [39, 173, 129],
        [92, 200, 99],
        [170, 220, 50],
        [253, 231, 37],
    ];
    let x = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) } * (STOPS.len() - 1) as f64;
    let i = (x.floor() as usize).min(STOPS.len() - 2);
    let f = x - i as f64;
    Rgb(std::array::from_fn(|c| {
        (f64::from(STOPS[i][c]) * (1.0 - f) + f64::from(STOPS[i + 1][c]) * f).round() as u8
    }))
}

/// Camera-frame depth per pixel (`v * width + u`, infinity = empty) of `cloud` (m) seen through
/// `cloud_to_camera`, each point a square of about `point_m` on the image (z-buffered).
pub fn depth_render(
    cloud: &[[f32; 3]],
    cloud_to_camera: &Se3,
    k: &Intrinsics,
    width: usize,
    height: usize,
    point_m: f64,
) -> Vec<f32> {
    let mut depth = vec![f32::INFINITY; width * height];
    for p in cloud {
        let pc = cloud_to_camera.apply([p[0] as f64, p[1] as f64, p[2] as f64]);
        let Some(Pixel { u, v }) = k.project(pc, 0.05) else {
            continue;
        };
        // At most 24 px across a half square: a point a hand away from the lens covers no more.
        let r = ((0.5 * point_m * k.fx / pc[2]).round() as i64).clamp(0, 24);
        let (uc, vc) = (u.round() as i64, v.round() as i64);
        for vv in (vc - r).max(0)..=(vc + r).min(height as i64 - 1) {
            for uu in (uc - r).max(0)..=(uc + r).min(width as i64 - 1) {
                let i = vv as usize * width + uu as usize;
                depth[i] = depth[i].min(pc[2] as f32);
            }
        }
    }
    depth
}

/// The depth range (5th to 95th percentile) of renders, for the colour map.
fn depth_range<'a>(renders: impl IntoIterator<Item = &'a [f32]>) -> (f64, f64) {
    let mut z: Vec<f32> = renders
        .into_iter()
        .flat_map(|r| r.iter().copied().filter(|z| z.is_finite()))
        .collect();
    if z.is_empty() {
        return (0.0, 1.0);
    }
    z.sort_by(f32::total_cmp);
    let lo = z[z.len() / 20] as f64;
    let hi = z[z.len() * 19 / 20] as f64;
    (lo, hi.max(lo + 1e-3))
}

/// Draws a line (Bresenham), clipped to the image.
pub fn draw_line(img: &mut RgbImage, from: (i64, i64), to: (i64, i64), colour: Rgb<u8>) {
    draw_thick_line(img, from, to, colour, 1);
}

/// A line `width` pixels thick (a square brush along the Bresenham path), clipped.
fn draw_thick_line(
    img: &mut RgbImage,
    from: (i64, i64),
    to: (i64, i64),
    colour: Rgb<u8>,
    width: i64,
) {
    let (mut x, mut y) = from;
    let (dx, dy) = ((to.0 - x).abs(), -(to.1 - y).abs());
    let (sx, sy) = (if x < to.0 { 1 } else { -1 }, if y < to.1 { 1 } else { -1 });
    let mut err = dx + dy;
    loop {
        for by in 0..width {
            for bx in 0..width {
                put(img, x + bx, y + by, colour);
            }
        }
        if (x, y) == to {
            break;
        }
        let e2 = 2 * err;
        if e2 >= dy {
            err += dy;
            x += sx;
        }
        if e2 <= dx {
            err += dx;
            y += sy;
        }
    }
}

fn put(img: &mut RgbImage, x: i64, y: i64, colour: Rgb<u8>) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, colour);
    }
}

/// A filled disc with a dark rim, so that it reads on any background.
fn dot(img: &mut RgbImage, (cx, cy): (i64, i64), radius: i64, fill: Rgb<u8>) {
    for y in -radius - 1..=radius + 1 {
        for x in -radius - 1..=radius + 1 {
            let r2 = x * x + y * y;
            if r2 <= radius * radius {
                put(img, cx + x, cy + y, fill);
            } else if r2 <= (radius + 1) * (radius + 1) {
                put(img, cx + x, cy + y, Rgb([0, 0, 0]));
            }
        }
    }
}

/// Width of a glyph cell of the 8x8 font at `scale`, px.
fn glyph_px(scale: u32) -> u32 {
    8 * scale
}

/// Width of `s` drawn at `scale`, px.
pub fn text_width(s: &str, scale: u32) -> u32 {
    s.chars().count() as u32 * glyph_px(scale)
}

/// Draws `s` with its top-left corner at (x, y), the 8x8 font scaled by `scale`; characters
/// outside ASCII are drawn as `?`. Returns the x just past the text.
pub fn draw_text(img: &mut RgbImage, x: u32, y: u32, s: &str, colour: Rgb<u8>, scale: u32) -> u32 {
    let scale = scale.max(1);
    for (n, ch) in s.chars().enumerate() {
        let code = if ch.is_ascii() {
            ch as usize
        } else {
            '?' as usize
        };
        let rows = font8x8::legacy::BASIC_LEGACY[code];
        let gx = i64::from(x) + (n as u32 * glyph_px(scale)) as i64;
        for (r, bits) in rows.iter().enumerate() {
            for col in 0..8 {
                // Bit 0 is the leftmost column.
                if bits & (1 << col) == 0 {
                    continue;
                }
                for dy in 0..scale {
                    for dx in 0..scale {
                        put(
                            img,
                            gx + i64::from(col * scale + dx),
                            i64::from(y) + (r as u32 * scale + dy) as i64,
                            colour,
                        );
                    }
                }
            }
        }
    }
    x + text_width(s, scale)
}

/// The largest scale (2 or 1) at which `s` fits in `width` px.
fn fitting_scale(s: &str, width: u32) -> u32 {
    if text_width(s, 2) <= width {
        2
    } else {
        1
    }
}

/// `n` with commas between thousands: 1712 -> "1,712".
pub fn thousands(n: usize) -> String {
    let digits = n.to_string();
    let mut out = String::new();
    for (i, c) in digits.chars().enumerate() {
        if i > 0 && (digits.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(c);
    }
    out
}

/// A picture `panels` query-widths wide with the caption band under it.
fn canvas(view: &QueryView, panels: u32) -> RgbImage {
    let (w, h) = (view.image.width(), view.image.height());
    RgbImage::from_pixel(panels * w, h + CAPTION_PX, CAPTION_BACKGROUND)
}

/// Top of caption line `line` (0-2), px.
fn caption_y(view: &QueryView, line: u32) -> u32 {
    view.image.height() + 4 + line * 20
}

/// At most `max` indices of `pixels` (query pixels), spread over the `width x height` image:
/// the image is cut into about `max` cells, each cell's matches are shuffled (seeded), and the
/// cells are taken from in turns, so that a crowded corner cannot fill the sample. Sorted.
pub fn spread_sample(
    pixels: &[Pixel],
    width: u32,
    height: u32,
    max: usize,
    seed: u64,
) -> Vec<usize> {
    if pixels.len() <= max {
        return (0..pixels.len()).collect();
    }
    let aspect = f64::from(width.max(1)) / f64::from(height.max(1));
    let cols = ((max as f64 * aspect).sqrt().round() as usize).max(1);
    let rows = max.div_ceil(cols).max(1);
    let cell = |p: &Pixel| {
        let c = ((p.u / f64::from(width.max(1))) * cols as f64).floor();
        let r = ((p.v / f64::from(height.max(1))) * rows as f64).floor();
        let c = if c.is_finite() {
            c.clamp(0.0, (cols - 1) as f64)
        } else {
            0.0
        } as usize;
        let r = if r.is_finite() {
            r.clamp(0.0, (rows - 1) as f64)
        } else {
            0.0
        } as usize;
        r * cols + c
    };
    let mut cells: Vec<Vec<usize>> = vec![Vec::new(); rows * cols];
    for (i, p) in pixels.iter().enumerate() {
        cells[cell(p)].push(i);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for c in &mut cells {
        c.shuffle(&mut rng);
    }
    let mut taken = Vec::with_capacity(max);
    let mut round = 0;
    while taken.len() < max {
        let before = taken.len();
        for c in &cells {
            if let Some(&i) = c.get(round) {
                if taken.len() < max {
                    taken.push(i);
                }
            }
        }
        if taken.len() == before {
            break;
        }
        round += 1;
    }
    taken.sort_unstable();
    taken
}

/// Whether each match is a true one: its point, moved by `cloud_to_camera_gt`, projects (with
/// the network image's intrinsics `k`) within [`TRUE_MATCH_NETWORK_PX`] of its pixel.
pub fn true_match_mask(
    correspondences: &Correspondences,
    cloud_to_camera_gt: &Se3,
    k: &Intrinsics,
) -> Vec<bool> {
    let c = correspondences;
    c.pixels
        .iter()
        .zip(&c.points_m)
        .map(|(pixel, p)| {
            let pc = cloud_to_camera_gt.apply([p[0] as f64, p[1] as f64, p[2] as f64]);
            k.project(pc, 1e-6)
                .is_some_and(|q| (q.u - pixel.u).hypot(q.v - pixel.v) <= TRUE_MATCH_NETWORK_PX)
        })
        .collect()
}

/// The depth render of `cloud` by `pose` at the query's size, coloured over `lo..hi` m, with
/// `background(u, v)` where no point lands.
fn coloured_render(
    view: &QueryView,
    depth: &[f32],
    (lo, hi): (f64, f64),
    background: impl Fn(u32, u32) -> Rgb<u8>,
) -> RgbImage {
    let (w, h) = (view.image.width(), view.image.height());
    RgbImage::from_fn(w, h, |u, v| {
        let z = depth[(v * w + u) as usize];
        if z.is_finite() {
            viridis((f64::from(z) - lo) / (hi - lo))
        } else {
            background(u, v)
        }
    })
}

/// Left: the query image; right: `cloud` rendered from `render_pose` (the truth where known,
/// else the estimate), grey by depth; on both, for each of a sample of the matches
/// ([`spread_sample`] of [`MAX_MATCH_LINES`], seeded by `seed`) a dot at its pixel and a line
/// to where `render_pose` projects its point (short for a true match), green where
/// `inliers[i]`, red where not; under them the counts and a legend.
/// `2 * width x (height + CAPTION_PX)` for a `width x height` query.
#[allow(clippy::too_many_arguments)]
pub fn match_picture(
    view: &QueryView,
    cloud: &[[f32; 3]],
    render_pose: &Se3,
    point_m: f64,
    correspondences: &Correspondences,
    inliers: &[bool],
    source: InlierSource,
    seed: u64,
) -> RgbImage {
    let (w, h) = (view.image.width(), view.image.height());
    let k = &view.intrinsics;
    let depth = depth_render(
        cloud,
        render_pose,
        k,
        w as usize,
        h as usize,
        SPLAT_PER_POINT * point_m,
    );
    // Grey by depth (near bright), so that the green and red lines stand out on it.
    let (lo, hi) = depth_range([depth.as_slice()]);
    let render = RgbImage::from_fn(w, h, |u, v| {
        let z = depth[(v * w + u) as usize];
        if z.is_finite() {
            let t = ((f64::from(z) - lo) / (hi - lo)).clamp(0.0, 1.0);
            Rgb([(230.0 - 160.0 * t).round() as u8; 3])
        } else {
            EMPTY_RENDER
        }
    });
    // The photo a little darker, so that the lines stand out on bright walls.
    let photo = RgbImage::from_fn(w, h, |u, v| {
        Rgb(view
            .image
            .get_pixel(u, v)
            .0
            .map(|c| (u16::from(c) * 4 / 5) as u8))
    });
    let pixels = view.query_pixels(correspondences);
    let shown = spread_sample(&pixels, w, h, MAX_MATCH_LINES, seed);
    let mut lines = Vec::with_capacity(shown.len());
    for &i in &shown {
        let p = correspondences.points_m[i];
        let pc = render_pose.apply([p[0] as f64, p[1] as f64, p[2] as f64]);
        let Some(q) = k.project(pc, 0.05) else {
            continue;
        };
        let from = (pixels[i].u.round() as i64, pixels[i].v.round() as i64);
        let to = (q.u.round() as i64, q.v.round() as i64);
        lines.push((from, to, inliers.get(i).copied().unwrap_or(false)));
    }
    // The same lines on both panels, the photo's and the rendering's: a line across from the
    // pixel to its point's rendering would be as long as a panel for every match, true or
    // false, and 150 of them hide each other. Outliers first, so that the inliers' green is
    // on top where they cross.
    lines.sort_by_key(|&(_, _, inlier)| inlier);
    let mut out = canvas(view, 2);
    for (n, mut panel) in [photo, render].into_iter().enumerate() {
        for &(from, to, inlier) in &lines {
            let colour = if inlier { GOOD_MATCH } else { BAD_MATCH };
            draw_thick_line(&mut panel, from, to, colour, 2);
        }
        for &(from, _, inlier) in &lines {
            dot(
                &mut panel,
                from,
                3,
                if inlier { GOOD_MATCH } else { BAD_MATCH },
            );
        }
        image::imageops::replace(&mut out, &panel, n as i64 * i64::from(w), 0);
    }
    // The panels' seam.
    for v in 0..h {
        out.put_pixel(w, v, CAPTION_BACKGROUND);
    }

    let n = correspondences.pixels.len();
    let n_inliers = inliers.iter().filter(|&&x| x).count();
    let shown_inliers = lines.iter().filter(|l| l.2).count();
    let share = if n > 0 {
        100.0 * n_inliers as f64 / n as f64
    } else {
        0.0
    };
    let counts = format!(
        "{} of {} matches shown, {} of them inliers; {} inliers of {} ({share:.1} %)",
        thousands(lines.len()),
        thousands(n),
        thousands(shown_inliers),
        thousands(n_inliers),
        thousands(n)
    );
    let width = 2 * w - 16;
    draw_text(
        &mut out,
        8,
        caption_y(view, 0),
        &counts,
        CAPTION_TEXT,
        fitting_scale(&counts, width),
    );
    let threshold_px = TRUE_MATCH_NETWORK_PX * view.network.query_px_per_network_px();
    let (good, bad, right) = match source {
        InlierSource::Truth => (
            format!(
                "true match: within {TRUE_MATCH_NETWORK_PX} px of the network image \
                 ({threshold_px:.0} px here) of the true projection"
            ),
            "false match".to_string(),
            "the true pose projects its point",
        ),
        InlierSource::EstimatedPose => (
            "PnP-RANSAC inlier of the estimated pose".to_string(),
            "outlier".to_string(),
            "the estimated pose projects its point",
        ),
    };
    let legend = format!("    {good}     {bad}");
    let scale = fitting_scale(&legend, width);
    let y = caption_y(view, 1);
    let swatch = glyph_px(scale) * 2 + glyph_px(scale) / 2;
    let x = legend_swatch(&mut out, 8, y, scale, GOOD_MATCH);
    let x = draw_text(&mut out, x + 4, y, &good, CAPTION_TEXT, scale);
    let x = legend_swatch(&mut out, x + swatch, y, scale, BAD_MATCH);
    draw_text(&mut out, x + 4, y, &bad, CAPTION_TEXT, scale);
    let sides = format!(
        "dot: a matched pixel; line: to where {right}; left: the query, right: the cloud \
         seen from that pose (grey: near bright)"
    );
    draw_text(
        &mut out,
        8,
        caption_y(view, 2),
        &sides,
        CAPTION_TEXT,
        fitting_scale(&sides, width),
    );
    out
}

/// A short thick line in `colour` as a legend entry at (x, y) for text of `scale`; returns the
/// x past it.
fn legend_swatch(img: &mut RgbImage, x: u32, y: u32, scale: u32, colour: Rgb<u8>) -> u32 {
    let len = glyph_px(scale) * 3;
    let mid = i64::from(y + 4 * scale - 1);
    draw_thick_line(
        img,
        (i64::from(x), mid),
        (i64::from(x + len), mid),
        colour,
        2 * i64::from(scale),
    );
    x + len + glyph_px(scale) / 2
}

/// The cloud rendered over the query by each of `poses` (`(caption, cloud_to_camera)`, one
/// panel each, side by side: the estimate, then the truth where there is one), each point a
/// square of about `point_m`, coloured by its camera depth (viridis, one range for all panels)
/// over the darkened photo; under them the captions and the colour bar.
/// `poses.len() * width x (height + CAPTION_PX)` for a `width x height` query.
pub fn projection_picture(
    view: &QueryView,
    cloud: &[[f32; 3]],
    poses: &[(&str, Se3)],
    point_m: f64,
) -> RgbImage {
    let (w, h) = (view.image.width(), view.image.height());
    let depths: Vec<Vec<f32>> = poses
        .iter()
        .map(|(_, pose)| {
            let (w, h) = (w as usize, h as usize);
            depth_render(
                cloud,
                pose,
                &view.intrinsics,
                w,
                h,
                SPLAT_PER_POINT * point_m,
            )
        })
        .collect();
    let range = depth_range(depths.iter().map(Vec::as_slice));
    let mut out = canvas(view, poses.len().max(1) as u32);
    for (n, ((caption, _), depth)) in poses.iter().zip(&depths).enumerate() {
        // Points at 60 % over the photo, so that its edges show through where the cloud
        // should meet them; the photo at half brightness where no point lands.
        let panel = coloured_render(view, depth, range, |u, v| {
            Rgb(view.image.get_pixel(u, v).0.map(|c| c / 2))
        });
        let panel = RgbImage::from_fn(w, h, |u, v| {
            let (p, base) = (panel.get_pixel(u, v).0, view.image.get_pixel(u, v).0);
            if depth[(v * w + u) as usize].is_finite() {
                Rgb(std::array::from_fn(|c| {
                    ((u16::from(p[c]) * 3 + u16::from(base[c]) * 2) / 5) as u8
                }))
            } else {
                Rgb(p)
            }
        });
        let x0 = n as u32 * w;
        image::imageops::replace(&mut out, &panel, i64::from(x0), 0);
        draw_text(
            &mut out,
            x0 + 8,
            caption_y(view, 0),
            caption,
            CAPTION_TEXT,
            fitting_scale(caption, w.saturating_sub(16)),
        );
    }
    // The colour bar: near (left) to far (right), with its end depths.
    let scale = if w >= 480 { 2 } else { 1 };
    let y = caption_y(view, 1) + 4;
    let label = "camera depth ";
    let x = draw_text(&mut out, 8, y, label, CAPTION_TEXT, scale);
    let x = draw_text(
        &mut out,
        x,
        y,
        &format!("{:.2} m ", range.0),
        CAPTION_TEXT,
        scale,
    );
    let far = format!(" {:.2} m", range.1);
    // A third of a panel, less where a narrow picture would cut the far label off.
    let room_px = (poses.len().max(1) as u32 * w)
        .saturating_sub(x + 4 + text_width(&far, scale) + 8)
        .max(16);
    let bar_px = (w / 3).min(room_px);
    for dx in 0..bar_px {
        let c = viridis(f64::from(dx) / f64::from(bar_px - 1));
        for dy in 0..8 * scale {
            put(&mut out, i64::from(x + dx), i64::from(y + dy), c);
        }
    }
    draw_text(&mut out, x + bar_px + 4, y, &far, CAPTION_TEXT, scale);
    out
}

/// The match picture of a pair whose truth is known, drawn on its network image enlarged
/// ([`QueryView::of_network_image`]): the cloud rendered from the true pose, the matches green
/// where [`true_match_mask`] says so. For a full-resolution query, build a [`QueryView`] and
/// call [`match_picture`].
pub fn truth_match_picture(
    image: &RgbImage,
    k: &Intrinsics,
    correspondences: &Correspondences,
    cloud: &[[f32; 3]],
    cloud_to_camera_gt: &Se3,
) -> RgbImage {
    let view = QueryView::of_network_image(image, k);
    let inliers = true_match_mask(correspondences, cloud_to_camera_gt, k);
    match_picture(
        &view,
        cloud,
        cloud_to_camera_gt,
        0.025,
        correspondences,
        &inliers,
        InlierSource::Truth,
        0,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn correspondences(pixels: Vec<Pixel>, points_m: Vec<[f32; 3]>) -> Correspondences {
        let scores = vec![1.0; pixels.len()];
        Correspondences {
            pixels,
            points_m,
            scores,
        }
    }

    #[test]
    fn lines_reach_both_ends_and_clip() {
        let mut img = RgbImage::new(10, 5);
        draw_line(&mut img, (0, 0), (9, 4), Rgb([255, 0, 0]));
        assert_eq!(img.get_pixel(0, 0).0, [255, 0, 0]);
        assert_eq!(img.get_pixel(9, 4).0, [255, 0, 0]);
        draw_line(&mut img, (-5, 2), (20, 2), Rgb([0, 255, 0]));
        assert_eq!(img.get_pixel(5, 2).0, [0, 255, 0]);
    }

    #[test]
    fn true_matches_are_within_the_pnp_threshold_of_the_true_projection() {
        let k = Intrinsics::new(100.0, 100.0, 50.0, 50.0).unwrap();
        let p = [0.0f32, 0.0, 2.0]; // projects to (50, 50)
        let c = correspondences(
            vec![Pixel { u: 57.0, v: 50.0 }, Pixel { u: 59.0, v: 50.0 }],
            vec![p, p],
        );
        assert_eq!(true_match_mask(&c, &Se3::identity(), &k), vec![true, false]);
    }

    /// A point projected with the network image's intrinsics, taken to the query's pixels,
    /// lands where the query's own intrinsics project it: for the whole image resized, and for
    /// a lens window (a crop) of it resized.
    #[test]
    fn network_pixels_map_back_through_the_resize_and_the_lens_window() {
        let k = Intrinsics::new(585.0, 585.0, 320.0, 240.0).unwrap();
        let point = [0.3, -0.2, 2.0];
        let expected = k.project(point, 0.0).unwrap();
        let whole = NetworkPixels::whole_image(640, 480, 128, 96);
        let net_k = scale_intrinsics(&k, (640, 480), (128, 96)).unwrap();
        let back = whole.to_query(net_k.project(point, 0.0).unwrap());
        assert!((back.u - expected.u).abs() < 1e-9 && (back.v - expected.v).abs() < 1e-9);

        let window = glass_train::pipeline::lens_window(640, 480, &k, 128, 140.0).unwrap();
        let crop_k =
            Intrinsics::new(k.fx, k.fy, k.cx - window.x0 as f64, k.cy - window.y0 as f64).unwrap();
        let size = (window.width as usize, window.height as usize);
        let net_k = scale_intrinsics(&crop_k, size, (128, 96)).unwrap();
        let lens = NetworkPixels {
            window,
            network_width: 128,
            network_height: 96,
        };
        let back = lens.to_query(net_k.project(point, 0.0).unwrap());
        assert!((back.u - expected.u).abs() < 1e-9 && (back.v - expected.v).abs() < 1e-9);
    }

    #[test]
    fn the_sample_is_capped_spread_and_seeded() {
        // 2,000 matches crowded into the top-left corner, 50 spread over the rest.
        let mut pixels: Vec<Pixel> = (0..2000)
            .map(|i| Pixel {
                u: (i % 40) as f64,
                v: (i / 40) as f64 * 0.5,
            })
            .collect();
        pixels.extend((0..50).map(|i| Pixel {
            u: 100.0 + (i % 10) as f64 * 50.0,
            v: 100.0 + (i / 10) as f64 * 70.0,
        }));
        let a = spread_sample(&pixels, 640, 480, 150, 7);
        assert_eq!(a.len(), 150);
        assert!(a.windows(2).all(|w| w[0] < w[1]));
        // Every one of the 50 lonely matches is in; the corner cannot fill the sample.
        assert_eq!(a.iter().filter(|&&i| i >= 2000).count(), 50);
        assert_eq!(spread_sample(&pixels, 640, 480, 150, 7), a);
        assert_ne!(spread_sample(&pixels, 640, 480, 150, 8), a);
        assert_eq!(spread_sample(&pixels[..20], 640, 480, 150, 7).len(), 20);
    }

    #[test]
    fn pictures_are_the_query_size_with_the_caption_band() {
        let k = Intrinsics::new(585.0, 585.0, 319.5, 239.5).unwrap();
        let view = QueryView {
            image: RgbImage::from_pixel(640, 480, Rgb([120, 120, 120])),
            intrinsics: k,
            network: NetworkPixels::whole_image(640, 480, 128, 96),
        };
        let cloud: Vec<[f32; 3]> = (0..400)
            .map(|i| {
                [
                    (i % 20) as f32 * 0.1 - 1.0,
                    (i / 20) as f32 * 0.1 - 1.0,
                    2.5,
                ]
            })
            .collect();
        let c = correspondences(
            vec![Pixel { u: 64.0, v: 48.0 }; 3],
            vec![cloud[0], cloud[200], cloud[399]],
        );
        let m = match_picture(
            &view,
            &cloud,
            &Se3::identity(),
            0.05,
            &c,
            &[true, false, true],
            InlierSource::EstimatedPose,
            0,
        );
        assert_eq!(m.dimensions(), (2 * 640, 480 + CAPTION_PX));
        let p = projection_picture(
            &view,
            &cloud,
            &[("estimate", Se3::identity()), ("truth", Se3::identity())],
            0.05,
        );
        assert_eq!(p.dimensions(), (2 * 640, 480 + CAPTION_PX));
        // A network image alone is drawn enlarged to 640 wide.
        let small = QueryView::of_network_image(&RgbImage::new(128, 96), &k);
        assert_eq!(small.image.dimensions(), (640, 480));
    }

    #[test]
    fn thousands_are_separated() {
        assert_eq!(thousands(0), "0");
        assert_eq!(thousands(999), "999");
        assert_eq!(thousands(1712), "1,712");
        assert_eq!(thousands(1_234_567), "1,234,567");
    }

    #[test]
    fn viridis_runs_from_violet_to_yellow() {
        assert_eq!(viridis(0.0).0, [68, 1, 84]);
        assert_eq!(viridis(1.0).0, [253, 231, 37]);
        assert_eq!(viridis(f64::NAN).0, [68, 1, 84]);
    }
}
