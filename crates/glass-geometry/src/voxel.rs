//! Voxel-grid subsampling: one barycentre per occupied voxel.
//!
//! Three grid anchorings reproduce the tools the reference pipelines use
//! ([`GridAnchor`]); two output orders ([`CellOrder`]). Barycentres are accumulated in f64
//! and returned as f32.
//!
//! With [`GridAnchor::Open3d`] the cells are computed exactly as Open3D's
//! `voxel_down_sample` does (in f64: `floor((p - (min_bound - v/2)) / v)`), so the voxel count
//! equals Open3D's when Open3D gets the same voxel size, i.e. the f64 value of the f32
//! `voxel_m` (`float(np.float32(v))` in Python).

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hash, Hasher};

use rayon::prelude::*;

use crate::error::{check_cloud, GeometryError, Result};

/// Where the voxel grid is anchored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum GridAnchor {
    /// Origin = `min_bound - voxel/2`, as Open3D `voxel_down_sample` (cells computed in f64).
    Open3d,
    /// Cell = `floor(p / voxel)` (computed in f32, as `torch.floor(points / voxel_size)`).
    Zero,
    /// Origin = `floor(min_bound / voxel) * voxel`, cell = `floor((p - origin) / voxel)`,
    /// as KPConv's C++ `grid_subsampling` (computed in f32 like that code).
    FloorOfMin,
}

/// Order of the output voxels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CellOrder {
    /// In the order of the first input point of each cell.
    FirstOccurrence,
    /// Cells sorted by integer key (x, then y, then z), like `torch.unique`.
    Lexicographic,
}

/// A voxel grid with the point-to-voxel map.
#[derive(Debug, Clone, PartialEq)]
pub struct VoxelGrid {
    /// `(n_voxels,)` barycentre of the points in each voxel, m.
    pub centroids: Vec<[f32; 3]>,
    /// `(n_voxels,)` number of input points in each voxel.
    pub counts: Vec<u32>,
    /// `(n_voxels,)` integer cell coordinates of each voxel, in the anchor's grid.
    pub cells: Vec<[i64; 3]>,
    /// `(n_points,)` voxel index (into `centroids`) of every input point.
    pub point_to_voxel: Vec<u32>,
}

/// Below this many points everything runs on one thread, with one table.
const PARALLEL_MIN_POINTS: usize = 32 * 1024;

/// Largest number of cells per axis (2^40): beyond it the voxel is too small for the extent.
const MAX_CELLS_PER_AXIS: f64 = 1_099_511_627_776.0;

/// A small, fast multiplicative hasher for integer keys (the std SipHash is 3-4x slower here).
#[derive(Default, Clone, Copy)]
struct KeyHasher(u64);

impl Hasher for KeyHasher {
    #[inline]
    fn finish(&self) -> u64 {
        self.0
    }
    #[inline]
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(u64::from(b));
        }
    }
    #[inline]
    fn write_u64(&mut self, v: u64) {
        self.0 = (self.0.rotate_left(5) ^ v).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
        self.0 ^= self.0 >> 29;
    }
    #[inline]
    fn write_u128(&mut self, v: u128) {
        self.write_u64(v as u64);
        self.write_u64((v >> 64) as u64);
    }
}

type KeyMap<K, V> = HashMap<K, V, BuildHasherDefault<KeyHasher>>;

/// Accumulated points of one voxel.
#[derive(Clone, Copy)]
struct Acc {
    first: u32,
    count: u32,
    sum: [f64; 3],
}

/// Checks the voxel size: finite and > 0.
pub fn check_voxel_size(voxel_m: f32) -> Result<()> {
    if !(voxel_m.is_finite() && voxel_m > 0.0) {
        return Err(GeometryError::InvalidParameter {
            name: "voxel_m",
            value: voxel_m.to_string(),
            reason: "the voxel size must be a finite length > 0 m".to_owned(),
        });
    }
    Ok(())
}

fn bounds(points: &[[f32; 3]]) -> ([f32; 3], [f32; 3]) {
    type Box3 = ([f32; 3], [f32; 3]);
    let merge = |a: Box3, b: Box3| -> Box3 {
        (
            [0, 1, 2].map(|i| a.0[i].min(b.0[i])),
            [0, 1, 2].map(|i| a.1[i].max(b.1[i])),
        )
    };
    let init: Box3 = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    if points.len() >= PARALLEL_MIN_POINTS {
        points
            .par_iter()
            .fold(|| init, |b, p| merge(b, (*p, *p)))
            .reduce(|| init, merge)
    } else {
        points.iter().fold(init, |b, p| merge(b, (*p, *p)))
    }
}

/// How a point maps to its integer cell.
#[derive(Clone, Copy)]
enum CellFn {
    /// f64: floor((p - origin) / v).
    Open3d { origin: [f64; 3], v: f64 },
    /// f32: floor(p / v).
    Zero { v: f32 },
    /// f32: floor((p - origin) / v).
    FloorOfMin { origin: [f32; 3], v: f32 },
}

/// `floor(x)` as an integer without a libm call (the baseline x86-64 target has no rounding
/// instruction); exact for |x| < 2^62, which the span check guarantees.
#[inline]
fn floor_f64(x: f64) -> i64 {
    let i = x as i64;
    i - i64::from((i as f64) > x)
}

/// `floor(x)` of an f32 as an integer (exact: below 2^23 the truncation is exact in f32,
/// above it every f32 is an integer).
#[inline]
fn floor_f32(x: f32) -> i64 {
    let i = x as i64;
    i - i64::from((i as f32) > x)
}

impl CellFn {
    #[inline(always)]
    fn cell(&self, p: &[f32; 3]) -> [i64; 3] {
        match *self {
            CellFn::Open3d { origin, v } => [
                floor_f64((f64::from(p[0]) - origin[0]) / v),
                floor_f64((f64::from(p[1]) - origin[1]) / v),
                floor_f64((f64::from(p[2]) - origin[2]) / v),
            ],
            CellFn::Zero { v } => [
                floor_f32(p[0] / v),
                floor_f32(p[1] / v),
                floor_f32(p[2] / v),
            ],
            CellFn::FloorOfMin { origin, v } => [
                floor_f32((p[0] - origin[0]) / v),
                floor_f32((p[1] - origin[1]) / v),
                floor_f32((p[2] - origin[2]) / v),
            ],
        }
    }
}

/// Packs a cell (offset from the minimum cell) into an integer key whose order is
/// lexicographic (x, then y, then z).
trait CellKey: Copy + Eq + Hash + Ord + Send + Sync {
    fn pack(offset: [u64; 3], shifts: [u32; 2]) -> Self;
}
impl CellKey for u64 {
    #[inline]
    fn pack(o: [u64; 3], s: [u32; 2]) -> Self {
        (o[0] << s[0]) | (o[1] << s[1]) | o[2]
    }
}
impl CellKey for u128 {
    #[inline]
    fn pack(o: [u64; 3], s: [u32; 2]) -> Self {
        (u128::from(o[0]) << s[0]) | (u128::from(o[1]) << s[1]) | u128::from(o[2])
    }
}

/// Voxel-grid subsampling: the barycentre of the points in each occupied voxel of size
/// `voxel_m` (m), in the order `order`.
///
/// Errors: empty cloud, non-finite point, `voxel_m` not finite or not > 0, or a voxel so small
/// that the cloud spans more than 2^40 cells on an axis.
pub fn voxel_downsample(
    points: &[[f32; 3]],
    voxel_m: f32,
    anchor: GridAnchor,
    order: CellOrder,
) -> Result<Vec<[f32; 3]>> {
    Ok(build(points, voxel_m, anchor, order, false)?.centroids)
}

/// [`voxel_downsample`] that also returns the counts, the integer cells and the
/// point-to-voxel map.
pub fn voxel_grid(
    points: &[[f32; 3]],
    voxel_m: f32,
    anchor: GridAnchor,
    order: CellOrder,
) -> Result<VoxelGrid> {
    build(points, voxel_m, anchor, order, true)
}

fn build(
    points: &[[f32; 3]],
    voxel_m: f32,
    anchor: GridAnchor,
    order: CellOrder,
    with_map: bool,
) -> Result<VoxelGrid> {
    check_voxel_size(voxel_m)?;
    check_cloud(points, "voxel grid input")?;
    let (lo, hi) = bounds(points);
    let cell_fn = match anchor {
        GridAnchor::Open3d => {
            let v = f64::from(voxel_m);
            CellFn::Open3d {
                origin: lo.map(|m| f64::from(m) - v * 0.5),
                v,
            }
        }
        GridAnchor::Zero => CellFn::Zero { v: voxel_m },
        GridAnchor::FloorOfMin => CellFn::FloorOfMin {
            origin: lo.map(|m| (m * (1.0 / voxel_m)).floor() * voxel_m),
            v: voxel_m,
        },
    };
    // Span check in f64 before any cell is computed, so the i64 casts cannot saturate. The
    // Zero and FloorOfMin grids count cells from 0, so their magnitude is checked too.
    for a in 0..3 {
        let v = f64::from(voxel_m);
        let (l, h) = (f64::from(lo[a]), f64::from(hi[a]));
        let mut cells = (h - l) / v;
        if anchor != GridAnchor::Open3d {
            cells = cells.max(l.abs().max(h.abs()) / v);
        }
        if !(cells.is_finite() && cells < MAX_CELLS_PER_AXIS) {
            return Err(GeometryError::InvalidParameter {
                name: "voxel_m",
                value: voxel_m.to_string(),
                reason: format!(
                    "the voxel is too small for the cloud: {cells:.3e} cells on axis {a} (at most 2^40)"
                ),
            });
        }
    }
    let min_cell = cell_fn.cell(&lo);
    let max_cell = cell_fn.cell(&hi);
    // Bits per axis for offsets in [0, max - min + 1] (the +1 absorbs rounding at the ends).
    let bits = [0, 1, 2].map(|a| {
        let span = (max_cell[a] - min_cell[a]).unsigned_abs() + 2;
        64 - span.leading_zeros()
    });
    let shifts = [bits[1] + bits[2], bits[2]];
    if points.len() > u32::MAX as usize {
        return Err(GeometryError::InvalidParameter {
            name: "points",
            value: points.len().to_string(),
            reason: "a voxel grid takes at most u32::MAX points".to_owned(),
        });
    }
    if let Some(dims) = dense_dims(points.len(), &min_cell, &max_cell) {
        return Ok(run_dense(points, cell_fn, min_cell, dims, order, with_map));
    }
    if bits.iter().sum::<u32>() <= 64 {
        run::<u64>(points, cell_fn, min_cell, shifts, order, with_map)
    } else {
        run::<u128>(points, cell_fn, min_cell, shifts, order, with_map)
    }
}

#[inline]
fn key_of<K: CellKey>(cell_fn: &CellFn, min_cell: &[i64; 3], shifts: [u32; 2], p: &[f32; 3]) -> K {
    let c = cell_fn.cell(p);
    // Offsets are >= 0 up to rounding at the minimum; saturate at 0 to be safe.
    let off = [
        (c[0] - min_cell[0]).max(0) as u64,
        (c[1] - min_cell[1]).max(0) as u64,
        (c[2] - min_cell[2]).max(0) as u64,
    ];
    K::pack(off, shifts)
}

fn accumulate<K: CellKey>(
    points: &[[f32; 3]],
    base: usize,
    cell_fn: &CellFn,
    min_cell: &[i64; 3],
    shifts: [u32; 2],
) -> KeyMap<K, Acc> {
    // One map probe per point, the accumulator inline (a second array indexed by cell id
    // costs a second cache miss per point and was measured 2x slower).
    let mut map: KeyMap<K, Acc> = KeyMap::default();
    for (i, p) in points.iter().enumerate() {
        let key = key_of::<K>(cell_fn, min_cell, shifts, p);
        let acc = map.entry(key).or_insert(Acc {
            first: (base + i) as u32,
            count: 0,
            sum: [0.0; 3],
        });
        acc.count += 1;
        acc.sum[0] += f64::from(p[0]);
        acc.sum[1] += f64::from(p[1]);
        acc.sum[2] += f64::from(p[2]);
    }
    map
}

fn run<K: CellKey>(
    points: &[[f32; 3]],
    cell_fn: CellFn,
    min_cell: [i64; 3],
    shifts: [u32; 2],
    order: CellOrder,
    with_map: bool,
) -> Result<VoxelGrid> {
    let map: KeyMap<K, Acc> = if points.len() >= PARALLEL_MIN_POINTS {
        // One table per thread over a contiguous chunk, merged (keeping the smallest first
        // index). Routing points into cache-sized buckets first was measured slower here.
        let chunk = points.len().div_ceil(rayon::current_num_threads().max(1));
        let maps: Vec<KeyMap<K, Acc>> = points
            .par_chunks(chunk)
            .enumerate()
            .map(|(c, pts)| accumulate::<K>(pts, c * chunk, &cell_fn, &min_cell, shifts))
            .collect();
        let mut maps = maps.into_iter();
        let mut merged = maps.next().unwrap_or_default();
        for m in maps {
            for (key, acc) in m {
                merged
                    .entry(key)
                    .and_modify(|a| {
                        a.first = a.first.min(acc.first);
                        a.count += acc.count;
                        a.sum[0] += acc.sum[0];
                        a.sum[1] += acc.sum[1];
                        a.sum[2] += acc.sum[2];
                    })
                    .or_insert(acc);
            }
        }
        merged
    } else {
        accumulate::<K>(points, 0, &cell_fn, &min_cell, shifts)
    };
    let mut cells: Vec<(K, Acc)> = map.into_iter().collect();
    match order {
        CellOrder::FirstOccurrence => cells.sort_unstable_by_key(|(_, a)| a.first),
        CellOrder::Lexicographic => cells.sort_unstable_by_key(|(k, _)| *k),
    }
    let point_to_voxel = if with_map {
        let index: KeyMap<K, u32> = cells
            .iter()
            .enumerate()
            .map(|(i, (k, _))| (*k, i as u32))
            .collect();
        let lookup = |p: &[f32; 3]| {
            let key = key_of::<K>(&cell_fn, &min_cell, shifts, p);
            index.get(&key).copied().unwrap_or(0)
        };
        if points.len() >= PARALLEL_MIN_POINTS {
            points.par_iter().map(lookup).collect()
        } else {
            points.iter().map(lookup).collect()
        }
    } else {
        Vec::new()
    };
    let accs: Vec<Acc> = cells.into_iter().map(|(_, a)| a).collect();
    Ok(finish(points, &cell_fn, &accs, point_to_voxel))
}

/// The dense table is used while it has at most this many cells per input point (or
/// `DENSE_MIN_CELLS`, whichever is larger) and at most `DENSE_MAX_CELLS` cells (a u32 each).
const DENSE_CELLS_PER_POINT: u64 = 16;
const DENSE_MIN_CELLS: u64 = 1 << 20;
const DENSE_MAX_CELLS: u64 = 1 << 25;

/// Cells per axis `(x, y, z)` of the box of occupied cells, when a dense table of them is
/// small enough (see `DENSE_CELLS_PER_POINT`).
fn dense_dims(n_points: usize, min_cell: &[i64; 3], max_cell: &[i64; 3]) -> Option<[usize; 3]> {
    let dims = [0, 1, 2].map(|a| (max_cell[a] - min_cell[a]).max(0) as u64 + 1);
    let total = dims.iter().try_fold(1u64, |acc, &d| acc.checked_mul(d))?;
    let limit = (n_points as u64)
        .saturating_mul(DENSE_CELLS_PER_POINT)
        .clamp(DENSE_MIN_CELLS, DENSE_MAX_CELLS);
    (total <= limit).then(|| dims.map(|d| d as usize))
}

/// Voxel grid over a dense cell table (one u32 voxel id per cell of the occupied box): one
/// array probe per point instead of a hash probe, and voxel ids come out in first-occurrence
/// order without a sort (`voxel_100k` of `glass bench geometry` went from 5.8 to 2.1 ms with it).
fn run_dense(
    points: &[[f32; 3]],
    cell_fn: CellFn,
    min_cell: [i64; 3],
    dims: [usize; 3],
    order: CellOrder,
    with_map: bool,
) -> VoxelGrid {
    // Linear index in x-major order, so sorting by it is the lexicographic cell order.
    let linear = |p: &[f32; 3]| -> u32 {
        let c = cell_fn.cell(p);
        // Cells of points inside the bounds lie in [min_cell, max_cell] (floor is monotone);
        // the clamp only guards the table.
        let o = [0, 1, 2].map(|a| ((c[a] - min_cell[a]).max(0) as usize).min(dims[a] - 1));
        ((o[0] * dims[1] + o[1]) * dims[2] + o[2]) as u32
    };
    let cell_ids: Vec<u32> = if points.len() >= PARALLEL_MIN_POINTS {
        points.par_iter().map(linear).collect()
    } else {
        points.iter().map(linear).collect()
    };
    let mut table = vec![u32::MAX; dims[0] * dims[1] * dims[2]];
    let mut accs: Vec<Acc> = Vec::new();
    let mut point_to_voxel = Vec::with_capacity(if with_map { points.len() } else { 0 });
    for (i, (p, &cell)) in points.iter().zip(&cell_ids).enumerate() {
        let slot = &mut table[cell as usize];
        if *slot == u32::MAX {
            *slot = accs.len() as u32;
            accs.push(Acc {
                first: i as u32,
                count: 0,
                sum: [0.0; 3],
            });
        }
        let voxel = *slot;
        let acc = &mut accs[voxel as usize];
        acc.count += 1;
        acc.sum[0] += f64::from(p[0]);
        acc.sum[1] += f64::from(p[1]);
        acc.sum[2] += f64::from(p[2]);
        if with_map {
            point_to_voxel.push(voxel);
        }
    }
    if order == CellOrder::Lexicographic {
        let mut by_cell: Vec<u32> = (0..accs.len() as u32).collect();
        by_cell.sort_unstable_by_key(|&v| cell_ids[accs[v as usize].first as usize]);
        let mut rank = vec![0u32; accs.len()];
        for (r, &v) in by_cell.iter().enumerate() {
            rank[v as usize] = r as u32;
        }
        accs = by_cell.iter().map(|&v| accs[v as usize]).collect();
        for v in &mut point_to_voxel {
            *v = rank[*v as usize];
        }
    }
    finish(points, &cell_fn, &accs, point_to_voxel)
}

/// Barycentres, counts and cells of the accumulated voxels, in the order of `accs`.
fn finish(
    points: &[[f32; 3]],
    cell_fn: &CellFn,
    accs: &[Acc],
    point_to_voxel: Vec<u32>,
) -> VoxelGrid {
    let centroids = accs
        .iter()
        .map(|a| {
            let n = f64::from(a.count);
            [
                (a.sum[0] / n) as f32,
                (a.sum[1] / n) as f32,
                (a.sum[2] / n) as f32,
            ]
        })
        .collect();
    VoxelGrid {
        centroids,
        counts: accs.iter().map(|a| a.count).collect(),
        cells: accs
            .iter()
            .map(|a| cell_fn.cell(&points[a.first as usize]))
            .collect(),
        point_to_voxel,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn anchors_differ_as_documented() {
        // Points at x = 0.00, 0.04, 0.06 with a 0.1 m voxel.
        let pts = [[0.0, 0.0, 0.0], [0.04, 0.0, 0.0], [0.06, 0.0, 0.0]];
        // Open3D: origin -0.05 -> cells 0, 0, 1.
        let g = voxel_grid(&pts, 0.1, GridAnchor::Open3d, CellOrder::FirstOccurrence).unwrap();
        assert_eq!(g.counts, vec![2, 1]);
        assert_eq!(g.point_to_voxel, vec![0, 0, 1]);
        // Zero: all in cell 0.
        let g = voxel_grid(&pts, 0.1, GridAnchor::Zero, CellOrder::FirstOccurrence).unwrap();
        assert_eq!(g.counts, vec![3]);
        assert!((g.centroids[0][0] - 0.1 / 3.0).abs() < 1e-6);
    }

    #[test]
    fn lexicographic_order_sorts_cells() {
        let pts = [
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
            [0.0, 0.0, -1.0],
        ];
        let g = voxel_grid(&pts, 0.5, GridAnchor::Zero, CellOrder::Lexicographic).unwrap();
        assert_eq!(g.cells, vec![[0, 0, -2], [0, 0, 2], [0, 2, 0], [2, 0, 0]]);
        assert_eq!(g.point_to_voxel, vec![3, 2, 1, 0]);
        let g = voxel_grid(&pts, 0.5, GridAnchor::Zero, CellOrder::FirstOccurrence).unwrap();
        assert_eq!(g.cells, vec![[2, 0, 0], [0, 2, 0], [0, 0, 2], [0, 0, -2]]);
    }

    /// Both table kinds on the same cloud: the dense table (chosen for compact clouds) and the
    /// hash table (for sparse ones) must give the same grid.
    fn both_paths(points: &[[f32; 3]], voxel_m: f32, anchor: GridAnchor, order: CellOrder) {
        let via_api = voxel_grid(points, voxel_m, anchor, order).unwrap();
        let (lo, hi) = bounds(points);
        let v = f64::from(voxel_m);
        let cell_fn = match anchor {
            GridAnchor::Open3d => CellFn::Open3d {
                origin: lo.map(|m| f64::from(m) - v * 0.5),
                v,
            },
            GridAnchor::Zero => CellFn::Zero { v: voxel_m },
            GridAnchor::FloorOfMin => CellFn::FloorOfMin {
                origin: lo.map(|m| (m * (1.0 / voxel_m)).floor() * voxel_m),
                v: voxel_m,
            },
        };
        let (min_cell, max_cell) = (cell_fn.cell(&lo), cell_fn.cell(&hi));
        let dims = dense_dims(points.len(), &min_cell, &max_cell).expect("compact test cloud");
        let dense = run_dense(points, cell_fn, min_cell, dims, order, true);
        let hash = run::<u64>(points, cell_fn, min_cell, [40, 20], order, true).unwrap();
        assert_eq!(dense.counts, hash.counts);
        assert_eq!(dense.cells, hash.cells);
        assert_eq!(dense.point_to_voxel, hash.point_to_voxel);
        for (a, b) in dense.centroids.iter().zip(&hash.centroids) {
            for k in 0..3 {
                assert!((a[k] - b[k]).abs() <= 1e-6, "{a:?} vs {b:?}");
            }
        }
        assert_eq!(via_api.counts, dense.counts);
    }

    fn scattered(n: usize, seed: u64) -> Vec<[f32; 3]> {
        let mut state = seed;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 40) as f32) / (1u64 << 24) as f32
        };
        (0..n)
            .map(|_| [next() * 2.0 - 1.0, next() * 1.5, next() * 0.7 + 0.2])
            .collect()
    }

    #[test]
    fn dense_and_hash_tables_agree() {
        for (n, seed) in [(5_000, 1), (70_000, 2)] {
            let pts = scattered(n, seed);
            for anchor in [GridAnchor::Open3d, GridAnchor::Zero, GridAnchor::FloorOfMin] {
                for order in [CellOrder::FirstOccurrence, CellOrder::Lexicographic] {
                    both_paths(&pts, 0.05, anchor, order);
                }
            }
        }
    }

    #[test]
    fn sparse_clouds_take_the_hash_table() {
        // Two points 1 km apart at 1 cm: 1e15 cells, far beyond the dense limit.
        assert!(dense_dims(2, &[0, 0, 0], &[100_000, 100_000, 100_000]).is_none());
        let pts = [[0.0, 0.0, 0.0], [1000.0, 1000.0, 1000.0], [0.001, 0.0, 0.0]];
        let g = voxel_grid(&pts, 0.01, GridAnchor::Open3d, CellOrder::FirstOccurrence).unwrap();
        assert_eq!(g.counts, vec![2, 1]);
        assert_eq!(g.point_to_voxel, vec![0, 1, 0]);
    }
}
