//! Pictures of a registration: the cloud projected onto the image with a pose, and the matches
//! as lines between the image and a rendering of the cloud.

use glass_geometry::{Intrinsics, Pixel, Se3};
use image::{Rgb, RgbImage};

use glass_train::pipeline::Correspondences;

/// Green: a match within this many pixels of its true projection (or a PnP inlier when the
/// truth is unknown); red otherwise.
pub const MATCH_OK_PX: f64 = 30.0;

/// Colour of a good match (within [`MATCH_OK_PX`], or a PnP inlier).
pub const GOOD_MATCH: Rgb<u8> = Rgb([40, 220, 60]);
/// Colour of a bad match.
pub const BAD_MATCH: Rgb<u8> = Rgb([230, 40, 40]);

/// A blue (near) -> green -> red (far) ramp over `t` in [0, 1].
pub fn ramp(t: f64) -> Rgb<u8> {
    let t = t.clamp(0.0, 1.0);
    let c = |x: f64| (x.clamp(0.0, 1.0) * 255.0).round() as u8;
    Rgb([
        c(2.0 * t - 0.5),
        c(1.5 - (2.0 * t - 1.0).abs() * 1.5),
        c(1.5 - 2.0 * t),
    ])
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
        let r = ((0.5 * point_m * k.fx / pc[2]).round() as i64).clamp(0, 8);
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

/// The depth range (5th to 95th percentile) of a render, for the colour ramp.
fn depth_range(depth: &[f32]) -> (f64, f64) {
    let mut z: Vec<f32> = depth.iter().copied().filter(|z| z.is_finite()).collect();
    if z.is_empty() {
        return (0.0, 1.0);
    }
    z.sort_by(f32::total_cmp);
    let lo = z[z.len() / 20] as f64;
    let hi = z[z.len() * 19 / 20] as f64;
    (lo, hi.max(lo + 1e-3))
}

/// `image` with the cloud projected by `cloud_to_camera`, coloured by depth, blended in.
pub fn projection_overlay(
    image: &RgbImage,
    cloud: &[[f32; 3]],
    cloud_to_camera: &Se3,
    k: &Intrinsics,
    point_m: f64,
) -> RgbImage {
    let (w, h) = (image.width() as usize, image.height() as usize);
    let depth = depth_render(cloud, cloud_to_camera, k, w, h, point_m);
    let (lo, hi) = depth_range(&depth);
    let mut out = image.clone();
    for (i, z) in depth.iter().enumerate() {
        let (u, v) = ((i % w) as u32, (i / w) as u32);
        let base = image.get_pixel(u, v).0;
        let px = if z.is_finite() {
            let c = ramp((*z as f64 - lo) / (hi - lo)).0;
            Rgb(std::array::from_fn(|j| {
                ((base[j] as u16 + 2 * c[j] as u16) / 3) as u8
            }))
        } else {
            Rgb(base.map(|x| x / 2))
        };
        out.put_pixel(u, v, px);
    }
    out
}

/// Draws a line (Bresenham), clipped to the image.
pub fn draw_line(img: &mut RgbImage, from: (i64, i64), to: (i64, i64), colour: Rgb<u8>) {
    let (mut x, mut y) = from;
    let (dx, dy) = ((to.0 - x).abs(), -(to.1 - y).abs());
    let (sx, sy) = (if x < to.0 { 1 } else { -1 }, if y < to.1 { 1 } else { -1 });
    let mut err = dx + dy;
    loop {
        if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
            img.put_pixel(x as u32, y as u32, colour);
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

/// Left: `image` (the network image); right: the cloud rendered by depth through
/// `render_pose`; a line per match from its pixel to its point's projection, coloured
/// `colours[i]`. At most `max_lines` lines (evenly spaced over the matches).
pub fn match_picture(
    image: &RgbImage,
    cloud: &[[f32; 3]],
    render_pose: &Se3,
    k: &Intrinsics,
    matches: &[(Pixel, [f32; 3])],
    colours: &[Rgb<u8>],
    max_lines: usize,
) -> RgbImage {
    let (w, h) = (image.width(), image.height());
    let depth = depth_render(cloud, render_pose, k, w as usize, h as usize, 0.025);
    let (lo, hi) = depth_range(&depth);
    let mut out = RgbImage::new(2 * w, h);
    for v in 0..h {
        for u in 0..w {
            out.put_pixel(u, v, *image.get_pixel(u, v));
            let z = depth[(v * w + u) as usize];
            let c = if z.is_finite() {
                ramp((z as f64 - lo) / (hi - lo))
            } else {
                Rgb([0, 0, 0])
            };
            out.put_pixel(w + u, v, c);
        }
    }
    let step = matches.len().div_ceil(max_lines.max(1)).max(1);
    for (i, (pixel, point)) in matches.iter().enumerate().step_by(step) {
        let pc = render_pose.apply([point[0] as f64, point[1] as f64, point[2] as f64]);
        let Some(q) = k.project(pc, 0.05) else {
            continue;
        };
        let from = (pixel.u.round() as i64, pixel.v.round() as i64);
        let to = (q.u.round() as i64 + w as i64, q.v.round() as i64);
        draw_line(&mut out, from, to, colours[i]);
    }
    out
}

/// Match colours: green within [`MATCH_OK_PX`] of the true projection, red otherwise.
pub fn truth_colours(
    matches: &[(Pixel, [f32; 3])],
    cloud_to_camera_gt: &Se3,
    k: &Intrinsics,
) -> Vec<Rgb<u8>> {
    matches
        .iter()
        .map(|(pixel, p)| {
            let pc = cloud_to_camera_gt.apply([p[0] as f64, p[1] as f64, p[2] as f64]);
            let ok = k
                .project(pc, 1e-6)
                .is_some_and(|q| (q.u - pixel.u).hypot(q.v - pixel.v) <= MATCH_OK_PX);
            if ok {
                GOOD_MATCH
            } else {
                BAD_MATCH
            }
        })
        .collect()
}

/// The match picture of a pair whose truth is known: the cloud rendered with the true pose,
/// lines coloured by [`truth_colours`], at most 300 of them.
pub fn truth_match_picture(
    image: &RgbImage,
    k: &Intrinsics,
    correspondences: &Correspondences,
    cloud: &[[f32; 3]],
    cloud_to_camera_gt: &Se3,
) -> RgbImage {
    let c = correspondences;
    let matches: Vec<(Pixel, [f32; 3])> = c
        .pixels
        .iter()
        .copied()
        .zip(c.points_m.iter().copied())
        .collect();
    let colours = truth_colours(&matches, cloud_to_camera_gt, k);
    match_picture(image, cloud, cloud_to_camera_gt, k, &matches, &colours, 300)
}

#[cfg(test)]
mod tests {
    use super::*;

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
    fn truth_colours_follow_the_30_px_rule() {
        let k = Intrinsics::new(100.0, 100.0, 50.0, 50.0).unwrap();
        let p = [0.0f32, 0.0, 2.0]; // projects to (50, 50)
        let near = (Pixel { u: 70.0, v: 50.0 }, p);
        let far = (Pixel { u: 85.0, v: 50.0 }, p);
        let c = truth_colours(&[near, far], &Se3::identity(), &k);
        assert_eq!(c[0], GOOD_MATCH);
        assert_eq!(c[1], BAD_MATCH);
    }
}
