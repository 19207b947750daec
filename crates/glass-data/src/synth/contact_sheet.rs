//! A picture for a person: a grid of frames, each colour image beside its depth as a colour map.

use glass_geometry::DepthMap;
use image::{Rgb, RgbImage};

/// Depth shown as the turbo colour map from `near_m` (blue) to `far_m` (red); invalid
/// pixels are black. Output size = depth size.
pub fn depth_colour(depth: &DepthMap, near_m: f32, far_m: f32) -> RgbImage {
    RgbImage::from_fn(depth.width as u32, depth.height as u32, |u, v| match depth
        .get(u as usize, v as usize)
    {
        Some(d) => turbo(((d - near_m) / (far_m - near_m).max(1e-6)).clamp(0.0, 1.0)),
        None => Rgb([0, 0, 0]),
    })
}

/// The turbo colour map at x in [0, 1] (polynomial fit by A. Mikhailov, Google, 2019).
pub fn turbo(x: f32) -> Rgb<u8> {
    let x = x as f64;
    let poly = |c: [f64; 6]| {
        let v = c[0] + x * (c[1] + x * (c[2] + x * (c[3] + x * (c[4] + x * c[5]))));
        (v.clamp(0.0, 1.0) * 255.0).round() as u8
    };
    Rgb([
        poly([
            0.13572138,
            4.61539260,
            -42.66032258,
            132.13108234,
            -152.94239396,
            59.28637943,
        ]),
        poly([
            0.09140261,
            2.19418839,
            4.84296658,
            -14.18503333,
            4.27729857,
            2.82956604,
        ]),
        poly([
            0.10667330,
            12.64194608,
            -60.58204836,
            110.36276771,
            -89.90310912,
            27.34824973,
        ]),
    ])
}

/// Shrinks an image by an integer `factor` (box filter); factor 1 copies.
pub fn shrink(image: &RgbImage, factor: u32) -> RgbImage {
    let f = factor.max(1);
    let (w, h) = ((image.width() / f).max(1), (image.height() / f).max(1));
    RgbImage::from_fn(w, h, |x, y| {
        let mut sum = [0u32; 3];
        let mut n = 0;
        for dy in 0..f {
            for dx in 0..f {
                let (sx, sy) = (x * f + dx, y * f + dy);
                if sx < image.width() && sy < image.height() {
                    let p = image.get_pixel(sx, sy).0;
                    for c in 0..3 {
                        sum[c] += p[c] as u32;
                    }
                    n += 1;
                }
            }
        }
        Rgb(sum.map(|s| (s / n.max(1)) as u8))
    })
}

/// Lays out frames as a grid: each cell is the colour image and its depth colour map side by
/// side, `per_row` cells per row, tiles shrunk to at most 320 px wide, 6 px dark gaps.
pub fn contact_sheet(
    frames: &[(RgbImage, DepthMap)],
    per_row: usize,
    near_m: f32,
    far_m: f32,
) -> RgbImage {
    contact_sheet_sized(frames, per_row, near_m, far_m, 320)
}

/// [`contact_sheet`] with tiles shrunk (by a whole factor) to at most `max_tile_px` wide.
pub fn contact_sheet_sized(
    frames: &[(RgbImage, DepthMap)],
    per_row: usize,
    near_m: f32,
    far_m: f32,
    max_tile_px: u32,
) -> RgbImage {
    let gap = 6u32;
    let per_row = per_row.max(1);
    let Some((first, _)) = frames.first() else {
        return RgbImage::new(1, 1);
    };
    let factor = first.width().div_ceil(max_tile_px.max(1)).max(1);
    let (tw, th) = (
        (first.width() / factor).max(1),
        (first.height() / factor).max(1),
    );
    let rows = frames.len().div_ceil(per_row) as u32;
    let cols = per_row.min(frames.len()) as u32;
    let width = cols * (2 * tw + gap) + gap;
    let height = rows * (th + gap) + gap;
    let mut sheet = RgbImage::from_pixel(width, height, Rgb([40, 40, 40]));
    for (i, (rgb, depth)) in frames.iter().enumerate() {
        let (col, row) = ((i % per_row) as u32, (i / per_row) as u32);
        let x = gap + col * (2 * tw + gap);
        let y = gap + row * (th + gap);
        paste(&mut sheet, &shrink(rgb, factor), x, y, tw, th);
        paste(
            &mut sheet,
            &shrink(&depth_colour(depth, near_m, far_m), factor),
            x + tw,
            y,
            tw,
            th,
        );
    }
    sheet
}

fn paste(sheet: &mut RgbImage, tile: &RgbImage, x: u32, y: u32, w: u32, h: u32) {
    for ty in 0..h.min(tile.height()) {
        for tx in 0..w.min(tile.width()) {
            sheet.put_pixel(x + tx, y + ty, *tile.get_pixel(tx, ty));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sheet_has_two_tiles_per_frame() {
        let rgb = RgbImage::from_pixel(64, 48, Rgb([200, 10, 10]));
        let depth = DepthMap::from_metres(64, 48, vec![1.0; 64 * 48]).unwrap();
        let frames = vec![(rgb.clone(), depth.clone()); 3];
        let sheet = contact_sheet(&frames, 2, 0.5, 5.0);
        assert_eq!(
            (sheet.width(), sheet.height()),
            (2 * (128 + 6) + 6, 2 * (48 + 6) + 6)
        );
        assert_eq!(sheet.get_pixel(6, 6).0, [200, 10, 10]);
        assert_eq!(*sheet.get_pixel(6 + 64, 6), turbo(0.5 / 4.5));
    }
}
