//! Morton (Z-order) codes and orderings of point clouds.
//!
//! Sorting a cloud along a Morton curve puts points that are close in space close in memory,
//! which makes k-d tree builds and neighbour queries cache friendly (measured 2.3x faster k-NN
//! on 1M random-order points, see `geometry-anchors.md` section 2). The k-d trees in
//! [`crate::knn`] sort their points this way and keep the permutation, so callers always see
//! their own indices.
//!
//! Codes are computed on a grid that spans the bounding box of the cloud with 2^21 cells per
//! axis in 3D (2^32 in 2D). Non-finite coordinates do not panic: they quantise to cell 0 (NaN)
//! or to the nearest grid end (infinities), so such points just land at an arbitrary place in
//! the order.

use rayon::prelude::*;

/// Bits per axis of a 3D Morton code (3 x 21 = 63 bits).
pub const MORTON_BITS_3D: u32 = 21;
/// Bits per axis of a 2D Morton code (2 x 32 = 64 bits).
pub const MORTON_BITS_2D: u32 = 32;

/// Below this many points the codes are computed and sorted on one thread.
const PARALLEL_MIN_POINTS: usize = 32 * 1024;

/// Spreads the low 21 bits of `v` so that there are two zero bits between each of them.
#[inline]
fn spread_bits_3d(v: u32) -> u64 {
    let mut x = u64::from(v) & 0x1f_ffff;
    x = (x | (x << 32)) & 0x001f_0000_0000_ffff;
    x = (x | (x << 16)) & 0x001f_0000_ff00_00ff;
    x = (x | (x << 8)) & 0x100f_00f0_0f00_f00f;
    x = (x | (x << 4)) & 0x10c3_0c30_c30c_30c3;
    x = (x | (x << 2)) & 0x1249_2492_4924_9249;
    x
}

/// Spreads the 32 bits of `v` so that there is one zero bit between each of them.
#[inline]
fn spread_bits_2d(v: u32) -> u64 {
    let mut x = u64::from(v);
    x = (x | (x << 16)) & 0x0000_ffff_0000_ffff;
    x = (x | (x << 8)) & 0x00ff_00ff_00ff_00ff;
    x = (x | (x << 4)) & 0x0f0f_0f0f_0f0f_0f0f;
    x = (x | (x << 2)) & 0x3333_3333_3333_3333;
    x = (x | (x << 1)) & 0x5555_5555_5555_5555;
    x
}

/// The 63-bit Morton code of an integer cell; only the low 21 bits of each axis are used.
/// Bit order from the least significant bit: x0, y0, z0, x1, y1, z1, ...
#[inline]
pub fn morton_code_3d(cell: [u32; 3]) -> u64 {
    spread_bits_3d(cell[0]) | (spread_bits_3d(cell[1]) << 1) | (spread_bits_3d(cell[2]) << 2)
}

/// The 64-bit Morton code of an integer cell. Bit order: x0, y0, x1, y1, ...
#[inline]
pub fn morton_code_2d(cell: [u32; 2]) -> u64 {
    spread_bits_2d(cell[0]) | (spread_bits_2d(cell[1]) << 1)
}

/// Per-axis minimum and the scale that maps `[min, max]` onto `[0, cells - 1]`.
fn quantiser<const D: usize>(points: &[[f32; D]], cells: f64) -> ([f64; D], [f64; D]) {
    let mut lo = [f64::INFINITY; D];
    let mut hi = [f64::NEG_INFINITY; D];
    for p in points {
        for a in 0..D {
            let v = f64::from(p[a]);
            if v.is_finite() {
                lo[a] = lo[a].min(v);
                hi[a] = hi[a].max(v);
            }
        }
    }
    let mut scale = [0.0; D];
    for a in 0..D {
        if !lo[a].is_finite() {
            lo[a] = 0.0;
            hi[a] = 0.0;
        }
        let extent = hi[a] - lo[a];
        scale[a] = if extent > 0.0 {
            (cells - 1.0) / extent
        } else {
            0.0
        };
    }
    (lo, scale)
}

/// Grid cell of one coordinate; `as` saturates, so NaN gives 0 and infinities clamp.
#[inline]
fn cell_of(v: f32, lo: f64, scale: f64) -> u32 {
    ((f64::from(v) - lo) * scale) as u32
}

/// Morton codes of a `D`-dimensional cloud on its bounding-box grid, one per point: 2^21 cells
/// per axis in 3D, 2^32 in 2D, `64 / D` bits per axis otherwise.
pub fn morton_codes<const D: usize>(points: &[[f32; D]]) -> Vec<u64> {
    let bits = match D {
        3 => MORTON_BITS_3D,
        2 => MORTON_BITS_2D,
        _ => 64 / (D.max(1) as u32),
    };
    let (lo, scale) = quantiser(points, 2f64.powi(bits as i32));
    let code = |p: &[f32; D]| {
        let cell: [u32; D] = std::array::from_fn(|a| cell_of(p[a], lo[a], scale[a]));
        match D {
            3 => morton_code_3d([cell[0], cell[1], cell[2]]),
            2 => morton_code_2d([cell[0], cell[1]]),
            _ => {
                let mut c = 0u64;
                for b in 0..bits {
                    for (a, v) in cell.iter().enumerate() {
                        c |= u64::from((v >> b) & 1) << (b as usize * D + a);
                    }
                }
                c
            }
        }
    };
    if points.len() >= PARALLEL_MIN_POINTS {
        points.par_iter().map(code).collect()
    } else {
        points.iter().map(code).collect()
    }
}

/// Morton codes of a 3D cloud (2^21 cells per axis over its bounding box), one per point.
pub fn morton_codes_3d(points: &[[f32; 3]]) -> Vec<u64> {
    morton_codes(points)
}

/// Morton codes of a 2D cloud (2^32 cells per axis over its bounding box), one per point.
pub fn morton_codes_2d(points: &[[f32; 2]]) -> Vec<u64> {
    morton_codes(points)
}

/// The permutation that sorts `codes` ascending (ties by index, so it is deterministic):
/// `order[sorted_position] = original_index`.
///
/// Panics only if there are more than `u32::MAX` codes (the k-d trees check this first).
pub fn order_by_codes(codes: &[u64]) -> Vec<u32> {
    assert!(
        codes.len() <= u32::MAX as usize,
        "order_by_codes: more than u32::MAX points"
    );
    let mut keyed: Vec<(u64, u32)> = codes
        .iter()
        .enumerate()
        .map(|(i, &c)| (c, i as u32))
        .collect();
    if keyed.len() >= PARALLEL_MIN_POINTS {
        keyed.par_sort_unstable();
    } else {
        keyed.sort_unstable();
    }
    keyed.into_iter().map(|(_, i)| i).collect()
}

/// Morton order of a `D`-dimensional cloud: `order[sorted_position] = original_index`.
pub fn morton_order<const D: usize>(points: &[[f32; D]]) -> Vec<u32> {
    order_by_codes(&morton_codes(points))
}

/// Morton order of a 3D cloud: `order[sorted_position] = original_index`.
pub fn morton_order_3d(points: &[[f32; 3]]) -> Vec<u32> {
    order_by_codes(&morton_codes_3d(points))
}

/// Morton order of a 2D cloud: `order[sorted_position] = original_index`.
pub fn morton_order_2d(points: &[[f32; 2]]) -> Vec<u32> {
    order_by_codes(&morton_codes_2d(points))
}

/// The inverse of a permutation: `inverse[order[i]] = i`.
///
/// `order` must be a permutation of `0..order.len()`; indices out of range are ignored.
pub fn invert_permutation(order: &[u32]) -> Vec<u32> {
    let mut inverse = vec![0u32; order.len()];
    for (pos, &orig) in order.iter().enumerate() {
        if let Some(slot) = inverse.get_mut(orig as usize) {
            *slot = pos as u32;
        }
    }
    inverse
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_interleave_bits() {
        assert_eq!(morton_code_3d([1, 0, 0]), 0b001);
        assert_eq!(morton_code_3d([0, 1, 0]), 0b010);
        assert_eq!(morton_code_3d([0, 0, 1]), 0b100);
        assert_eq!(morton_code_3d([2, 0, 0]), 0b001_000);
        assert_eq!(morton_code_3d([0x1f_ffff; 3]), (1u64 << 63) - 1);
        assert_eq!(morton_code_2d([1, 0]), 0b01);
        assert_eq!(morton_code_2d([0, 1]), 0b10);
        assert_eq!(morton_code_2d([u32::MAX, u32::MAX]), u64::MAX);
    }

    #[test]
    fn order_is_a_permutation_and_groups_neighbours() {
        // Two far-apart clusters, interleaved in the input: the order must keep each cluster
        // contiguous.
        let points: Vec<[f32; 3]> = (0..200)
            .map(|i| {
                let c = if i % 2 == 0 { 0.0 } else { 10.0 };
                [c + (i as f32) * 1e-3, c, c]
            })
            .collect();
        let order = morton_order_3d(&points);
        let mut seen = order.clone();
        seen.sort_unstable();
        assert_eq!(seen, (0..200).collect::<Vec<u32>>());
        let first_half: Vec<bool> = order[..100].iter().map(|&i| i % 2 == 0).collect();
        assert!(first_half.iter().all(|&b| b == first_half[0]));
        let inverse = invert_permutation(&order);
        for (pos, &orig) in order.iter().enumerate() {
            assert_eq!(inverse[orig as usize] as usize, pos);
        }
    }

    #[test]
    fn non_finite_and_degenerate_inputs_do_not_panic() {
        let points = [
            [f32::NAN, 0.0, 1.0],
            [f32::INFINITY, 2.0, 1.0],
            [0.0, 0.0, 1.0],
        ];
        assert_eq!(morton_order_3d(&points).len(), 3);
        assert_eq!(morton_order_3d(&[]).len(), 0);
        assert_eq!(morton_order_2d(&[[1.0, 1.0]; 5]), vec![0, 1, 2, 3, 4]);
    }
}
