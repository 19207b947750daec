//! k-nearest-neighbour and radius search in 3D ([`KdTree3`]) and 2D ([`KdTree2`]).
//!
//! The tree is a balanced bucket k-d tree (median splits on the widest axis, leaves of at most
//! [`LEAF_SIZE`] points) in heap order. Its points are permuted into leaf order, a space-filling
//! order like the Morton order, so points close in space are close in memory: neighbour queries
//! are latency bound (geometry-anchors.md section 2) and this is what makes them fast. The
//! permutation is kept, so every result reports indices into the caller's original slice.
//! Leaves store their points per axis in fixed-size blocks (vectorised distance scans) with a
//! bounding box (leaves farther than the current bound are skipped).
//!
//! Queries: self-queries ([`KdTree::knn_self`], the normals) run in leaf order; batches of at
//! least 256 queries are Morton-sorted first ([`crate::morton`]); radius batches are run in
//! groups of nearby queries that share one search for candidate leaves; all of it in parallel
//! on rayon, without an allocation per k-NN query.
//!
//! Why not kiddo 6.3 (the anchors doc's pick): it allocates a result `Vec` per query and gives
//! no access to leaf positions (which the normals use to read neighbours in cache order); a
//! one-off callgrind comparison during development favoured this tree, and `glass bench
//! geometry` measures it against Open3D's nearest-neighbour search in the same run.
//!
//! Distances are **squared** Euclidean distances in m² (`sq_dist_m2`, computed in f32 as
//! `dx² + dy² + dz²`); radii are plain distances in m (`radius_m`). Results are sorted ascending
//! by distance, ties broken by ascending index, and they are exactly the k smallest by
//! (distance, index): deterministic and equal to brute force ([`knn_brute_force`]).

use std::num::NonZeroUsize;

use rayon::prelude::*;

use crate::error::{GeometryError, Result};
use crate::morton::{invert_permutation, morton_order};

/// One neighbour of a query point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neighbour {
    /// Index into the points the tree was built from (the caller's order).
    pub index: u32,
    /// Squared Euclidean distance to the query, m².
    pub sq_dist_m2: f32,
}

/// The k nearest neighbours of a batch of queries, row-major `(n_queries, k)`.
///
/// Row `q` holds the neighbours of query `q`, ascending by distance (ties by index).
#[derive(Debug, Clone, PartialEq)]
pub struct KnnTable {
    /// Neighbours per query.
    pub k: usize,
    /// `(n_queries, k)` row-major indices into the tree's points (caller's order).
    pub indices: Vec<u32>,
    /// `(n_queries, k)` row-major squared distances, m².
    pub sq_dist_m2: Vec<f32>,
}

impl KnnTable {
    /// Number of query rows.
    pub fn n_queries(&self) -> usize {
        self.indices.len().checked_div(self.k).unwrap_or(0)
    }

    /// The `k` neighbour indices of query `q`. Panics if `q >= n_queries()`, like slice indexing.
    pub fn indices_row(&self, q: usize) -> &[u32] {
        &self.indices[q * self.k..(q + 1) * self.k]
    }

    /// The `k` squared distances (m²) of query `q`. Panics if `q >= n_queries()`.
    pub fn sq_dist_row(&self, q: usize) -> &[f32] {
        &self.sq_dist_m2[q * self.k..(q + 1) * self.k]
    }
}

/// Largest coordinate magnitude accepted in a tree (m): squared distances of larger values
/// could overflow f32.
pub const MAX_COORDINATE_M: f32 = 1.0e18;
/// Most points in one leaf of the tree.
pub const LEAF_SIZE: usize = 16;

/// Batches of at least this many queries are Morton-sorted before they run.
const SORT_QUERIES_MIN: usize = 256;
/// Smallest number of queries one rayon task takes.
const QUERIES_PER_TASK: usize = 256;
/// Subtrees of at least this many points are built in parallel.
const PARALLEL_BUILD_MIN: usize = 32 * 1024;
/// Queries per parallel block when a flat radius table is put into query order.
const GATHER_BLOCK: usize = 2048;
/// Up to this k the k-NN candidates are kept sorted by insertion; above it, selected in bulk.
const INSERTION_MAX_K: usize = 16;
/// Queries per group of a grouped radius batch (one leaf search per group).
const QUERY_GROUP: usize = 32;
/// A group whose bounding box is wider than this many radii runs query by query.
const GROUP_MAX_EXTENT_RADII: f32 = 2.0;

fn invalid(name: &'static str, value: impl ToString, reason: &str) -> GeometryError {
    GeometryError::InvalidParameter {
        name,
        value: value.to_string(),
        reason: reason.to_owned(),
    }
}

/// Checks a radius for the checked radius queries: finite and > 0.
pub fn check_radius(radius_m: f32) -> Result<()> {
    if !(radius_m.is_finite() && radius_m > 0.0) {
        return Err(invalid(
            "radius_m",
            radius_m,
            "the search radius must be a finite distance > 0 m",
        ));
    }
    Ok(())
}

/// A k-NN candidate: its (distance, index) sort key ([`sort_key`]) and its leaf position.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Candidate {
    key: u64,
    /// Position in the tree's leaf order ([`KdTree::sorted_points`]).
    pub(crate) pos: u32,
}

impl Candidate {
    /// Squared distance to the query, m².
    #[inline]
    pub(crate) fn sq_dist_m2(&self) -> f32 {
        f32::from_bits((self.key >> 32) as u32)
    }

    /// Index in the caller's order.
    #[inline]
    pub(crate) fn index(&self) -> u32 {
        self.key as u32
    }
}

/// The best k candidates of one query, reused across queries (no allocation per query).
///
/// For k <= [`INSERTION_MAX_K`] the buffer is kept sorted by insertion. For larger k,
/// candidates below the current threshold are appended unordered; when the buffer holds `2k`,
/// a selection keeps the k best and tightens the threshold: O(1) amortised per candidate,
/// against O(k) for a sorted insertion.
#[derive(Debug, Default)]
pub(crate) struct KnnScratch {
    k: usize,
    cap: usize,
    buf: Vec<Candidate>,
    /// Key of the current k-th best (`u64::MAX` while fewer than k are known).
    worst_key: u64,
    /// Its squared distance (inf while fewer than k are known), for pruning.
    worst_d: f32,
}

impl KnnScratch {
    fn reset(&mut self, k: usize) {
        self.k = k;
        self.cap = (2 * k).max(k + 16);
        self.buf.clear();
        self.worst_key = u64::MAX;
        self.worst_d = f32::INFINITY;
    }

    /// Keeps the k best and sets the threshold to the k-th.
    #[inline(never)]
    fn compact(&mut self) {
        let k = self.k;
        if self.buf.len() > k {
            self.buf.select_nth_unstable_by_key(k - 1, |c| c.key);
            self.buf.truncate(k);
        }
        if self.buf.len() == k {
            let w = self.buf.iter().fold(0u64, |m, c| m.max(c.key));
            self.worst_key = w;
            self.worst_d = f32::from_bits((w >> 32) as u32);
        }
    }

    #[inline]
    fn offer(&mut self, sq_dist_m2: f32, index: u32, pos: u32) {
        let key = sort_key(sq_dist_m2, index);
        if key >= self.worst_key {
            return;
        }
        let c = Candidate { key, pos };
        if self.k <= INSERTION_MAX_K {
            // Small k: keep the buffer sorted (insertion), at most k long.
            let v = &mut self.buf;
            if v.len() == self.k {
                v.pop();
            }
            let mut j = v.len();
            v.push(c);
            while j > 0 && v[j - 1].key > key {
                v[j] = v[j - 1];
                j -= 1;
            }
            v[j] = c;
            if v.len() == self.k {
                self.worst_key = v[self.k - 1].key;
                self.worst_d = f32::from_bits((self.worst_key >> 32) as u32);
            }
            return;
        }
        self.buf.push(c);
        let n = self.buf.len();
        if n >= self.cap || (n == self.k && self.worst_key == u64::MAX) {
            self.compact();
        }
    }

    /// The k best candidates; ascending by (distance, index) when `sorted`, in no particular
    /// order otherwise.
    pub(crate) fn result(&mut self, sorted: bool) -> &[Candidate] {
        if self.k <= INSERTION_MAX_K {
            return &self.buf;
        }
        self.compact();
        if sorted {
            self.buf.sort_unstable_by_key(|c| c.key);
        }
        &self.buf
    }
}

/// A k-d tree over `[f32; D]` points (m for 3D clouds, pixels for 2D), see the module docs.
pub struct KdTree<const D: usize> {
    /// The points in leaf order.
    pts: Vec<[f32; D]>,
    /// `ids[leaf_position] = caller_index`.
    ids: Vec<u32>,
    /// `rank[caller_index] = leaf_position`.
    rank: Vec<u32>,
    /// Split coordinate of each inner node, heap order (children of i: 2i + 1, 2i + 2).
    split: Vec<f32>,
    /// Split axis of each inner node.
    axis: Vec<u8>,
    /// `leaf_start[l]..leaf_start[l + 1]` = leaf positions of leaf `l` (left to right).
    leaf_start: Vec<u32>,
    /// Bounding box (min, max) of each leaf.
    leaf_box: Vec<([f32; D], [f32; D])>,
    /// The points of each leaf, one fixed-size coordinate block per axis (vectorised leaf
    /// scans; slots past the leaf's count are padding).
    blocks: Vec<[[f32; LEAF_SIZE]; D]>,
    /// Levels of inner nodes; leaves are at this depth.
    depth: u32,
}

/// The 3D tree over `[f32; 3]` points in m.
pub type KdTree3 = KdTree<3>;
/// The 2D tree over `[f32; 2]` points (e.g. pixels as (u, v)); same methods as [`KdTree3`].
pub type KdTree2 = KdTree<2>;

impl<const D: usize> std::fmt::Debug for KdTree<D> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("KdTree")
            .field("dim", &D)
            .field("len", &self.pts.len())
            .field("depth", &self.depth)
            .finish_non_exhaustive()
    }
}

type Entry<const D: usize> = ([f32; D], u32);

/// Inner nodes and leaf starts produced by one subtree build.
#[derive(Default)]
struct BuildOut {
    inner: Vec<(usize, f32, u8)>,
    leaves: Vec<(usize, u32)>,
}

/// Widest axis of the entries' bounding box (sampled for large slices).
fn widest_axis<const D: usize>(entries: &[Entry<D>]) -> usize {
    let stride = (entries.len() / 2048).max(1);
    let mut lo = [f32::INFINITY; D];
    let mut hi = [f32::NEG_INFINITY; D];
    for e in entries.iter().step_by(stride) {
        for a in 0..D {
            lo[a] = lo[a].min(e.0[a]);
            hi[a] = hi[a].max(e.0[a]);
        }
    }
    let mut best = 0;
    for a in 1..D {
        if hi[a] - lo[a] > hi[best] - lo[best] {
            best = a;
        }
    }
    best
}

fn build_rec<const D: usize>(
    entries: &mut [Entry<D>],
    node: usize,
    level: u32,
    depth: u32,
    offset: usize,
    out: &mut BuildOut,
) {
    if level == depth {
        let n_inner = (1usize << depth) - 1;
        out.leaves.push((node - n_inner, offset as u32));
        return;
    }
    let axis = widest_axis(entries);
    let mid = entries.len() / 2;
    let split = if entries.is_empty() {
        0.0
    } else {
        entries.select_nth_unstable_by(mid, |a, b| a.0[axis].total_cmp(&b.0[axis]));
        entries[mid].0[axis]
    };
    out.inner.push((node, split, axis as u8));
    let (left, right) = entries.split_at_mut(mid);
    if left.len() + right.len() >= PARALLEL_BUILD_MIN {
        let (mut lo, mut ro) = (BuildOut::default(), BuildOut::default());
        rayon::join(
            || build_rec(left, 2 * node + 1, level + 1, depth, offset, &mut lo),
            || build_rec(right, 2 * node + 2, level + 1, depth, offset + mid, &mut ro),
        );
        out.inner.append(&mut lo.inner);
        out.inner.append(&mut ro.inner);
        out.leaves.append(&mut lo.leaves);
        out.leaves.append(&mut ro.leaves);
    } else {
        build_rec(left, 2 * node + 1, level + 1, depth, offset, out);
        build_rec(right, 2 * node + 2, level + 1, depth, offset + mid, out);
    }
}

#[inline]
fn sq_dist<const D: usize>(p: &[f32; D], q: &[f32; D]) -> f32 {
    let mut d = 0.0f32;
    for a in 0..D {
        let t = p[a] - q[a];
        d += t * t;
    }
    d
}

impl<const D: usize> KdTree<D> {
    /// Builds the tree.
    ///
    /// Errors: empty cloud, a NaN/infinite coordinate, a coordinate beyond
    /// [`MAX_COORDINATE_M`], more than `u32::MAX` points.
    pub fn new(points: &[[f32; D]]) -> Result<Self> {
        Self::check_points(points, "k-d tree points")?;
        let n = points.len();
        let mut depth = 0u32;
        while n.div_ceil(1usize << depth) > LEAF_SIZE {
            depth += 1;
        }
        let n_inner = (1usize << depth) - 1;
        let mut entries: Vec<Entry<D>> = if n >= PARALLEL_BUILD_MIN {
            points
                .par_iter()
                .enumerate()
                .map(|(i, p)| (*p, i as u32))
                .collect()
        } else {
            points
                .iter()
                .enumerate()
                .map(|(i, p)| (*p, i as u32))
                .collect()
        };
        let mut out = BuildOut::default();
        build_rec(&mut entries, 0, 0, depth, 0, &mut out);
        let mut split = vec![0f32; n_inner];
        let mut axis = vec![0u8; n_inner];
        for (node, s, a) in out.inner {
            split[node] = s;
            axis[node] = a;
        }
        let mut leaf_start = vec![n as u32; (1usize << depth) + 1];
        for (leaf, start) in out.leaves {
            leaf_start[leaf] = start;
        }
        let pts: Vec<[f32; D]> = entries.iter().map(|e| e.0).collect();
        let ids: Vec<u32> = entries.iter().map(|e| e.1).collect();
        let rank = invert_permutation(&ids);
        let blocks = leaf_start
            .windows(2)
            .map(|w| {
                let mut b = [[0f32; LEAF_SIZE]; D];
                for (j, p) in pts[w[0] as usize..w[1] as usize].iter().enumerate() {
                    for a in 0..D {
                        b[a][j] = p[a];
                    }
                }
                b
            })
            .collect();
        let leaf_box = leaf_start
            .windows(2)
            .map(|w| {
                let mut lo = [f32::INFINITY; D];
                let mut hi = [f32::NEG_INFINITY; D];
                for p in &pts[w[0] as usize..w[1] as usize] {
                    for a in 0..D {
                        lo[a] = lo[a].min(p[a]);
                        hi[a] = hi[a].max(p[a]);
                    }
                }
                (lo, hi)
            })
            .collect();
        Ok(Self {
            pts,
            ids,
            rank,
            split,
            axis,
            leaf_start,
            leaf_box,
            blocks,
            depth,
        })
    }

    fn check_points(points: &[[f32; D]], what: &'static str) -> Result<()> {
        if points.is_empty() {
            return Err(GeometryError::EmptyCloud { what });
        }
        if points.len() > u32::MAX as usize {
            return Err(invalid(
                "points",
                points.len(),
                "a k-d tree holds at most u32::MAX points",
            ));
        }
        for (index, p) in points.iter().enumerate() {
            if p.iter().any(|c| !c.is_finite()) {
                let c = |a: usize| p.get(a).map_or(0.0, |&v| f64::from(v));
                return Err(GeometryError::NonFinitePoint {
                    what,
                    index,
                    x: c(0),
                    y: c(1),
                    z: c(2),
                });
            }
            if p.iter().any(|c| c.abs() > MAX_COORDINATE_M) {
                return Err(invalid(
                    "point coordinate",
                    format!("{p:?} (point {index})"),
                    "coordinates beyond 1e18 m are not supported",
                ));
            }
        }
        Ok(())
    }

    fn check_k(&self, k: usize) -> Result<NonZeroUsize> {
        let nz = NonZeroUsize::new(k)
            .ok_or_else(|| invalid("k", 0, "at least one neighbour must be requested"))?;
        if k > self.pts.len() {
            return Err(GeometryError::KTooLarge {
                what: "k-d tree query",
                k,
                available: self.pts.len(),
            });
        }
        Ok(nz)
    }

    /// Number of points in the tree.
    pub fn len(&self) -> usize {
        self.pts.len()
    }

    /// Always false: a tree cannot be built from an empty cloud.
    pub fn is_empty(&self) -> bool {
        self.pts.is_empty()
    }

    /// The points in the tree's internal (leaf) order.
    pub fn sorted_points(&self) -> &[[f32; D]] {
        &self.pts
    }

    /// `sorted_to_original()[internal_position] = original_index`.
    pub fn sorted_to_original(&self) -> &[u32] {
        &self.ids
    }

    /// `original_to_sorted()[original_index] = internal_position`.
    pub fn original_to_sorted(&self) -> &[u32] {
        &self.rank
    }

    /// Squared distance from `q` to the bounding box of leaf `leaf`.
    #[inline(always)]
    fn leaf_box_sq_dist(&self, leaf: usize, q: &[f32; D]) -> f32 {
        let (lo, hi) = &self.leaf_box[leaf];
        let mut d = 0.0f32;
        for a in 0..D {
            let t = (lo[a] - q[a]).max(q[a] - hi[a]).max(0.0);
            d += t * t;
        }
        d
    }

    /// Squared distances from `q` to the points of leaf `leaf` (vectorised over the
    /// per-axis arrays): (distances, first leaf position, count).
    #[inline(always)]
    fn leaf_sq_dists(&self, leaf: usize, q: &[f32; D]) -> ([f32; LEAF_SIZE], usize, usize) {
        let start = self.leaf_start[leaf] as usize;
        let end = self.leaf_start[leaf + 1] as usize;
        let len = (end - start).min(LEAF_SIZE);
        let block = &self.blocks[leaf];
        let mut d = [0f32; LEAF_SIZE];
        for a in 0..D {
            let qa = q[a];
            for (dj, &cj) in d.iter_mut().zip(block[a].iter()) {
                let t = cj - qa;
                *dj += t * t;
            }
        }
        (d, start, len)
    }

    /// Offers the points of a leaf node to `top`, unless its box is farther than the k-th best.
    #[inline]
    fn scan_leaf(&self, node: usize, q: &[f32; D], top: &mut KnnScratch) {
        let leaf = node + 1 - (1usize << self.depth);
        if self.leaf_box_sq_dist(leaf, q) > top.worst_d {
            return;
        }
        let (d, start, len) = self.leaf_sq_dists(leaf, q);
        for (j, &dj) in d[..len].iter().enumerate() {
            if dj <= top.worst_d {
                let pos = start + j;
                top.offer(dj, self.ids[pos], pos as u32);
            }
        }
    }

    fn knn_rec(
        &self,
        node: usize,
        level: u32,
        rd: f32,
        off: &mut [f32; D],
        q: &[f32; D],
        top: &mut KnnScratch,
    ) {
        if level == self.depth {
            self.scan_leaf(node, q, top);
            return;
        }
        let a = self.axis[node] as usize;
        let diff = q[a] - self.split[node];
        let (near, far) = if diff < 0.0 {
            (2 * node + 1, 2 * node + 2)
        } else {
            (2 * node + 2, 2 * node + 1)
        };
        self.knn_rec(near, level + 1, rd, off, q, top);
        let old = off[a];
        let far_rd = rd - old * old + diff * diff;
        if far_rd <= top.worst_d {
            off[a] = diff;
            self.knn_rec(far, level + 1, far_rd, off, q, top);
            off[a] = old;
        }
    }

    /// The k nearest of `query` into `top` (k checked by the caller).
    #[inline]
    pub(crate) fn knn_into(&self, query: &[f32; D], k: NonZeroUsize, top: &mut KnnScratch) {
        top.reset(k.get());
        let mut off = [0f32; D];
        self.knn_rec(0, 0, 0.0, &mut off, query, top);
    }

    /// The `k` nearest neighbours of `query`, ascending by distance (ties by index).
    ///
    /// Errors: `k = 0` (InvalidParameter), `k > len()` (KTooLarge), a non-finite query.
    pub fn knn(&self, query: [f32; D], k: usize) -> Result<Vec<Neighbour>> {
        let nz = self.check_k(k)?;
        Self::check_points(std::slice::from_ref(&query), "k-d tree query")?;
        let mut top = KnnScratch::default();
        self.knn_into(&query, nz, &mut top);
        Ok(top
            .result(true)
            .iter()
            .map(|c| Neighbour {
                index: c.index(),
                sq_dist_m2: c.sq_dist_m2(),
            })
            .collect())
    }

    /// Fills rows of a table: row r belongs to query `query_of(r)`.
    fn fill_table(
        &self,
        n_rows: usize,
        k: NonZeroUsize,
        query_of: impl Fn(usize) -> [f32; D] + Sync,
    ) -> (Vec<u32>, Vec<f32>) {
        let k = k.get();
        let mut indices = vec![0u32; n_rows * k];
        let mut sq_dist_m2 = vec![0f32; n_rows * k];
        let nz = NonZeroUsize::new(k).unwrap_or(NonZeroUsize::MIN);
        indices
            .par_chunks_mut(k)
            .zip(sq_dist_m2.par_chunks_mut(k))
            .enumerate()
            .with_min_len(QUERIES_PER_TASK)
            .for_each_init(KnnScratch::default, |top, (r, (idx_row, dist_row))| {
                self.knn_into(&query_of(r), nz, top);
                for (j, c) in top.result(true).iter().enumerate() {
                    idx_row[j] = c.index();
                    dist_row[j] = c.sq_dist_m2();
                }
            });
        (indices, sq_dist_m2)
    }

    /// The `k` nearest neighbours of every query, in parallel; row `q` of the table
    /// belongs to `queries[q]`.
    ///
    /// Errors: as [`Self::knn`]; an empty `queries` gives an empty table.
    pub fn knn_batch(&self, queries: &[[f32; D]], k: usize) -> Result<KnnTable> {
        let nz = self.check_k(k)?;
        if queries.is_empty() {
            return Ok(KnnTable {
                k,
                indices: Vec::new(),
                sq_dist_m2: Vec::new(),
            });
        }
        Self::check_points(queries, "k-d tree queries")?;
        if queries.len() < SORT_QUERIES_MIN {
            let (indices, sq_dist_m2) = self.fill_table(queries.len(), nz, |r| queries[r]);
            return Ok(KnnTable {
                k,
                indices,
                sq_dist_m2,
            });
        }
        let order = morton_order(queries);
        let (indices, sq_dist_m2) =
            self.fill_table(queries.len(), nz, |r| queries[order[r] as usize]);
        let rank = invert_permutation(&order);
        let (indices, sq_dist_m2) = unpermute_rows(&indices, &sq_dist_m2, k, &rank);
        Ok(KnnTable {
            k,
            indices,
            sq_dist_m2,
        })
    }

    /// The `k` nearest neighbours of every point of the tree itself (the point is its own
    /// first neighbour, at distance 0, unless it has duplicates of lower index); row `i`
    /// belongs to point `i` of the caller's slice. Faster than `knn_batch(points, k)`: the
    /// queries run in leaf order without a sort.
    pub fn knn_self(&self, k: usize) -> Result<KnnTable> {
        let nz = self.check_k(k)?;
        let (indices, sq_dist_m2) = self.fill_table(self.pts.len(), nz, |r| self.pts[r]);
        let (indices, sq_dist_m2) = unpermute_rows(&indices, &sq_dist_m2, k, &self.rank);
        Ok(KnnTable {
            k,
            indices,
            sq_dist_m2,
        })
    }

    // The recursion carries its whole state explicitly so that it allocates nothing.
    #[allow(clippy::too_many_arguments)]
    fn within_rec(
        &self,
        node: usize,
        level: u32,
        rd: f32,
        off: &mut [f32; D],
        q: &[f32; D],
        r2: f32,
        out: &mut Vec<u64>,
    ) {
        if level == self.depth {
            let leaf = node + 1 - (1usize << self.depth);
            self.collect_leaf(leaf, q, r2, out);
            return;
        }
        let a = self.axis[node] as usize;
        let diff = q[a] - self.split[node];
        let (near, far) = if diff < 0.0 {
            (2 * node + 1, 2 * node + 2)
        } else {
            (2 * node + 2, 2 * node + 1)
        };
        self.within_rec(near, level + 1, rd, off, q, r2, out);
        let old = off[a];
        let far_rd = rd - old * old + diff * diff;
        if far_rd <= r2 {
            off[a] = diff;
            self.within_rec(far, level + 1, far_rd, off, q, r2, out);
            off[a] = old;
        }
    }

    /// Appends the (distance, index) keys ([`sort_key`]) of the points of `leaf` within `r2`
    /// (squared) of `q`, unless the leaf's box is farther.
    #[inline]
    fn collect_leaf(&self, leaf: usize, q: &[f32; D], r2: f32, out: &mut Vec<u64>) {
        if self.leaf_box_sq_dist(leaf, q) > r2 {
            return;
        }
        let (d, start, len) = self.leaf_sq_dists(leaf, q);
        let ids = &self.ids[start..start + len];
        // Branch-free compaction: the taken/not-taken pattern is unpredictable.
        let mut keys = [0u64; LEAF_SIZE];
        let mut count = 0usize;
        for (&dj, &id) in d[..len].iter().zip(ids) {
            keys[count] = sort_key(dj, id);
            count += usize::from(dj <= r2);
        }
        out.extend_from_slice(&keys[..count]);
    }

    /// All points with distance <= `radius_m` of `query`, ascending by distance (ties by
    /// index), truncated to `limit` entries when given.
    ///
    /// Infallible by contract: a negative or NaN radius, or a non-finite query, matches
    /// nothing (empty result). Use [`Self::within_sorted_checked`] to get errors.
    pub fn within_sorted(
        &self,
        query: [f32; D],
        radius_m: f32,
        limit: Option<usize>,
    ) -> Vec<Neighbour> {
        let mut out = Vec::new();
        self.within_into(&query, radius_m, limit, &mut out);
        out
    }

    /// [`Self::within_sorted`] into a reused buffer (cleared first).
    pub fn within_into(
        &self,
        query: &[f32; D],
        radius_m: f32,
        limit: Option<usize>,
        out: &mut Vec<Neighbour>,
    ) {
        out.clear();
        if radius_m.is_nan()
            || radius_m < 0.0
            || limit == Some(0)
            || query.iter().any(|c| !c.is_finite())
        {
            return;
        }
        let r2 = radius_m * radius_m;
        let mut off = [0f32; D];
        let mut keys = Vec::new();
        self.within_rec(0, 0, 0.0, &mut off, query, r2, &mut keys);
        finish_within(&mut keys, limit, out);
    }

    /// Leaves whose box is within `r2` (squared) of the box `lo..hi`, in leaf order.
    #[allow(clippy::too_many_arguments)]
    fn leaves_near_box_rec(
        &self,
        node: usize,
        level: u32,
        rd: f32,
        off: &mut [f32; D],
        lo: &[f32; D],
        hi: &[f32; D],
        r2: f32,
        out: &mut Vec<u32>,
    ) {
        if level == self.depth {
            let leaf = node + 1 - (1usize << self.depth);
            let (blo, bhi) = &self.leaf_box[leaf];
            let mut d = 0.0f32;
            for a in 0..D {
                let t = (blo[a] - hi[a]).max(lo[a] - bhi[a]).max(0.0);
                d += t * t;
            }
            if d <= r2 {
                out.push(leaf as u32);
            }
            return;
        }
        let a = self.axis[node] as usize;
        let s = self.split[node];
        let old = off[a];
        // Gap from the box to the left (x <= s) and right (x >= s) half-spaces.
        for (child, gap) in [
            (2 * node + 1, (lo[a] - s).max(0.0)),
            (2 * node + 2, (s - hi[a]).max(0.0)),
        ] {
            let g = gap.max(old);
            let child_rd = rd - old * old + g * g;
            if child_rd <= r2 {
                off[a] = g;
                self.leaves_near_box_rec(child, level + 1, child_rd, off, lo, hi, r2, out);
                off[a] = old;
            }
        }
    }

    /// Radius queries of a run of spatially ordered queries (`run` = indices into `queries`,
    /// e.g. in Morton order), grouped greedily: consecutive queries join a group while its
    /// bounding box stays within [`GROUP_MAX_EXTENT_RADII`] radii and [`QUERY_GROUP`] queries;
    /// the candidate leaves are found once per group. `emit` gets each query's sorted,
    /// truncated list, in `run` order.
    fn within_run(
        &self,
        queries: &[[f32; D]],
        run: &[u32],
        radius_m: f32,
        limit: Option<usize>,
        scratch: &mut WithinScratch,
        mut emit: impl FnMut(&[Neighbour]),
    ) {
        if radius_m.is_nan() || radius_m < 0.0 || limit == Some(0) {
            for _ in run {
                emit(&[]);
            }
            return;
        }
        let max_extent = GROUP_MAX_EXTENT_RADII * radius_m;
        let mut start = 0;
        while start < run.len() {
            let first = &queries[run[start] as usize];
            if first.iter().any(|c| !c.is_finite()) {
                emit(&[]);
                start += 1;
                continue;
            }
            let mut lo = *first;
            let mut hi = *first;
            let mut end = start + 1;
            while end < run.len() && end - start < QUERY_GROUP {
                let q = &queries[run[end] as usize];
                if q.iter().any(|c| !c.is_finite()) {
                    break;
                }
                let mut fits = true;
                for a in 0..D {
                    if hi[a].max(q[a]) - lo[a].min(q[a]) > max_extent {
                        fits = false;
                    }
                }
                if !fits {
                    break;
                }
                for a in 0..D {
                    lo[a] = lo[a].min(q[a]);
                    hi[a] = hi[a].max(q[a]);
                }
                end += 1;
            }
            self.within_group(
                queries,
                &run[start..end],
                (&lo, &hi),
                radius_m,
                limit,
                scratch,
                &mut emit,
            );
            start = end;
        }
    }

    /// Radius queries of one group of finite queries with bounding box `bounds`.
    #[allow(clippy::too_many_arguments)]
    fn within_group(
        &self,
        queries: &[[f32; D]],
        group: &[u32],
        bounds: (&[f32; D], &[f32; D]),
        radius_m: f32,
        limit: Option<usize>,
        scratch: &mut WithinScratch,
        emit: &mut impl FnMut(&[Neighbour]),
    ) {
        let (lo, hi) = bounds;
        let r2 = radius_m * radius_m;
        scratch.leaves.clear();
        let mut off = [0f32; D];
        self.leaves_near_box_rec(0, 0, 0.0, &mut off, lo, hi, r2, &mut scratch.leaves);
        for &g in group {
            let q = &queries[g as usize];
            scratch.keys.clear();
            for &leaf in &scratch.leaves {
                self.collect_leaf(leaf as usize, q, r2, &mut scratch.keys);
            }
            finish_within(&mut scratch.keys, limit, &mut scratch.buf);
            emit(&scratch.buf);
        }
    }

    /// [`Self::within_sorted`] with errors: radius not finite or not > 0
    /// (InvalidParameter), non-finite query (NonFinitePoint).
    pub fn within_sorted_checked(
        &self,
        query: [f32; D],
        radius_m: f32,
        limit: Option<usize>,
    ) -> Result<Vec<Neighbour>> {
        check_radius(radius_m)?;
        Self::check_points(std::slice::from_ref(&query), "k-d tree query")?;
        Ok(self.within_sorted(query, radius_m, limit))
    }

    /// [`Self::within_sorted`] for every query, in parallel; entry `q` belongs to
    /// `queries[q]`. [`Self::within_batch_flat`] returns the same lists without one allocation
    /// per query.
    pub fn within_batch(
        &self,
        queries: &[[f32; D]],
        radius_m: f32,
        limit: Option<usize>,
    ) -> Vec<Vec<Neighbour>> {
        let run = |q: &[f32; D], buf: &mut Vec<Neighbour>| {
            self.within_into(q, radius_m, limit, buf);
            buf.to_vec()
        };
        if queries.len() < SORT_QUERIES_MIN {
            return queries
                .par_iter()
                .with_min_len(QUERIES_PER_TASK / 4)
                .map_init(Vec::new, |buf, q| run(q, buf))
                .collect();
        }
        let order = morton_order(queries);
        let grouped: Vec<Vec<Vec<Neighbour>>> = order
            .par_chunks(QUERIES_PER_TASK)
            .map_init(WithinScratch::default, |scratch, run| {
                let mut lists = Vec::with_capacity(run.len());
                self.within_run(queries, run, radius_m, limit, scratch, |l| {
                    lists.push(l.to_vec())
                });
                lists
            })
            .collect();
        let mut out: Vec<Vec<Neighbour>> = vec![Vec::new(); queries.len()];
        for (lists, group) in grouped.into_iter().zip(order.chunks(QUERIES_PER_TASK)) {
            for (list, &q) in lists.into_iter().zip(group) {
                out[q as usize] = list;
            }
        }
        out
    }

    /// [`Self::within_batch`] as one flat table (CSR): the neighbours of query `q` are
    /// `neighbours[offsets[q]..offsets[q + 1]]`, ascending by distance (ties by index),
    /// truncated to `limit`. Same semantics as [`Self::within_sorted`] per query.
    pub fn within_batch_flat(
        &self,
        queries: &[[f32; D]],
        radius_m: f32,
        limit: Option<usize>,
    ) -> RadiusTable {
        let order: Vec<u32> = if queries.len() >= SORT_QUERIES_MIN {
            morton_order(queries)
        } else {
            (0..queries.len() as u32).collect()
        };
        let grouped = queries.len() >= SORT_QUERIES_MIN;
        // Per task of run-order queries: (counts, neighbours); a small batch keeps its order.
        let chunks: Vec<(Vec<u32>, Vec<Neighbour>)> = order
            .par_chunks(QUERIES_PER_TASK)
            .map_init(WithinScratch::default, |scratch, task| {
                let mut counts = Vec::with_capacity(task.len());
                let mut flat = Vec::new();
                let mut emit = |l: &[Neighbour]| {
                    counts.push(l.len() as u32);
                    flat.extend_from_slice(l);
                };
                if grouped {
                    self.within_run(queries, task, radius_m, limit, scratch, &mut emit);
                } else {
                    for &q in task {
                        self.within_into(&queries[q as usize], radius_m, limit, &mut scratch.buf);
                        emit(&scratch.buf);
                    }
                }
                (counts, flat)
            })
            .collect();
        // Run-order offsets (run row r = order[r]).
        let mut run_offsets = Vec::with_capacity(queries.len() + 1);
        run_offsets.push(0usize);
        for (counts, _) in &chunks {
            for &c in counts {
                let last = run_offsets[run_offsets.len() - 1];
                run_offsets.push(last + c as usize);
            }
        }
        let total = run_offsets[queries.len()];
        // Query-order offsets.
        let rank = invert_permutation(&order);
        let mut offsets = Vec::with_capacity(queries.len() + 1);
        offsets.push(0usize);
        for &r in &rank {
            let r = r as usize;
            let last = offsets[offsets.len() - 1];
            offsets.push(last + run_offsets[r + 1] - run_offsets[r]);
        }
        // Gather the rows into query order, in parallel over blocks of queries.
        let row_of = |r: usize| -> &[Neighbour] {
            let c = r / QUERIES_PER_TASK;
            let base = run_offsets[c * QUERIES_PER_TASK];
            &chunks[c].1[run_offsets[r] - base..run_offsets[r + 1] - base]
        };
        let mut neighbours = vec![
            Neighbour {
                index: 0,
                sq_dist_m2: 0.0
            };
            total
        ];
        let mut blocks: Vec<(usize, &mut [Neighbour])> = Vec::new();
        let mut rest: &mut [Neighbour] = &mut neighbours;
        for q0 in (0..queries.len()).step_by(GATHER_BLOCK) {
            let q1 = (q0 + GATHER_BLOCK).min(queries.len());
            let (head, tail) = rest.split_at_mut(offsets[q1] - offsets[q0]);
            blocks.push((q0, head));
            rest = tail;
        }
        blocks.into_par_iter().for_each(|(q0, out)| {
            let mut at = 0;
            let q1 = (q0 + GATHER_BLOCK).min(queries.len());
            for &r in &rank[q0..q1] {
                let row = row_of(r as usize);
                out[at..at + row.len()].copy_from_slice(row);
                at += row.len();
            }
        });
        RadiusTable {
            offsets,
            neighbours,
        }
    }

    /// The radius neighbours of every query as a padded table (the KPConv neighbour-table
    /// layout of [`crate::pyramid`]): row `q` lists the indices of `queries[q]`'s neighbours
    /// within `radius_m`, ascending by distance (ties by index), at most `limit`, padded with
    /// `pad`. The table is `limit` wide, or with `fit_widest` as wide as its longest row (at
    /// most `limit`). The same rows as [`Self::within_batch`], written straight into the table
    /// without a list per query.
    pub fn within_batch_padded(
        &self,
        queries: &[[f32; D]],
        radius_m: f32,
        limit: usize,
        pad: i64,
        fit_widest: bool,
    ) -> PaddedTable {
        if limit == 0 || queries.is_empty() {
            return PaddedTable {
                width: if fit_widest { 0 } else { limit },
                indices: vec![pad; if fit_widest { 0 } else { queries.len() * limit }],
            };
        }
        let order: Vec<u32> = if queries.len() >= SORT_QUERIES_MIN {
            morton_order(queries)
        } else {
            (0..queries.len() as u32).collect()
        };
        let grouped = queries.len() >= SORT_QUERIES_MIN;
        // Per task of run-order queries: its rows (`limit` wide) and its longest row.
        let blocks: Vec<(Vec<i64>, usize)> = order
            .par_chunks(QUERIES_PER_TASK)
            .map_init(WithinScratch::default, |scratch, task| {
                let mut block = vec![pad; task.len() * limit];
                let mut widest = 0;
                let mut rows = block.chunks_mut(limit);
                let mut emit = |l: &[Neighbour]| {
                    widest = widest.max(l.len());
                    if let Some(row) = rows.next() {
                        for (slot, n) in row.iter_mut().zip(l) {
                            *slot = i64::from(n.index);
                        }
                    }
                };
                if grouped {
                    self.within_run(queries, task, radius_m, Some(limit), scratch, &mut emit);
                } else {
                    for &q in task {
                        let q = &queries[q as usize];
                        self.within_into(q, radius_m, Some(limit), &mut scratch.buf);
                        emit(&scratch.buf);
                    }
                }
                (block, widest)
            })
            .collect();
        let width = if fit_widest {
            blocks.iter().map(|(_, w)| *w).max().unwrap_or(0)
        } else {
            limit
        };
        let mut indices = vec![0i64; queries.len() * width];
        if width > 0 {
            // Gather into query order (run row r = order[r]).
            let rank = invert_permutation(&order);
            indices
                .par_chunks_mut(width)
                .zip(rank.par_iter())
                .with_min_len(512)
                .for_each(|(row, &r)| {
                    let r = r as usize;
                    let at = (r % QUERIES_PER_TASK) * limit;
                    row.copy_from_slice(&blocks[r / QUERIES_PER_TASK].0[at..at + width]);
                });
        }
        PaddedTable { width, indices }
    }

    /// [`Self::within_batch`] with errors, as [`Self::within_sorted_checked`].
    pub fn within_batch_checked(
        &self,
        queries: &[[f32; D]],
        radius_m: f32,
        limit: Option<usize>,
    ) -> Result<Vec<Vec<Neighbour>>> {
        check_radius(radius_m)?;
        if !queries.is_empty() {
            Self::check_points(queries, "k-d tree queries")?;
        }
        Ok(self.within_batch(queries, radius_m, limit))
    }
}

/// Radius-search results of a batch as one flat table (compressed rows).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RadiusTable {
    /// `(n_queries + 1,)`: the neighbours of query `q` are `neighbours[offsets[q]..offsets[q + 1]]`.
    pub offsets: Vec<usize>,
    /// All neighbours, query after query, each row ascending by distance (ties by index).
    pub neighbours: Vec<Neighbour>,
}

impl RadiusTable {
    /// Number of queries.
    pub fn n_queries(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }

    /// The neighbours of query `q`. Panics if `q >= n_queries()`, like slice indexing.
    pub fn row(&self, q: usize) -> &[Neighbour] {
        &self.neighbours[self.offsets[q]..self.offsets[q + 1]]
    }
}

/// A padded neighbour table: `(n_queries, width)` row-major indices (see
/// [`KdTree::within_batch_padded`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PaddedTable {
    /// Columns.
    pub width: usize,
    /// `(n_queries * width,)` neighbour indices, padded.
    pub indices: Vec<i64>,
}

/// One u64 that orders like (distance, index): squared distances are >= +0, and the bits of
/// non-negative f32 order like their values.
#[inline]
fn sort_key(sq_dist_m2: f32, index: u32) -> u64 {
    (u64::from(sq_dist_m2.to_bits()) << 32) | u64::from(index)
}

/// Sorts radius-query keys ([`sort_key`]), truncates them to `limit` and writes the
/// neighbours into `out` (cleared first).
fn finish_within(keys: &mut Vec<u64>, limit: Option<usize>, out: &mut Vec<Neighbour>) {
    match limit {
        Some(l) if l < keys.len() => {
            keys.select_nth_unstable(l.saturating_sub(1));
            keys.truncate(l);
            keys.sort_unstable();
        }
        _ => keys.sort_unstable(),
    }
    out.clear();
    out.extend(keys.iter().map(|&k| Neighbour {
        index: k as u32,
        sq_dist_m2: f32::from_bits((k >> 32) as u32),
    }));
}

/// Scratch of grouped radius queries.
#[derive(Default)]
struct WithinScratch {
    leaves: Vec<u32>,
    keys: Vec<u64>,
    buf: Vec<Neighbour>,
}

/// Reorders rows: output row `i` = input row `rank[i]`.
fn unpermute_rows(
    indices: &[u32],
    sq_dist_m2: &[f32],
    k: usize,
    rank: &[u32],
) -> (Vec<u32>, Vec<f32>) {
    let mut out_idx = vec![0u32; indices.len()];
    let mut out_dist = vec![0f32; sq_dist_m2.len()];
    out_idx
        .par_chunks_mut(k)
        .zip(out_dist.par_chunks_mut(k))
        .zip(rank.par_iter())
        .with_min_len(QUERIES_PER_TASK)
        .for_each(|((oi, od), &r)| {
            let r = r as usize;
            oi.copy_from_slice(&indices[r * k..(r + 1) * k]);
            od.copy_from_slice(&sq_dist_m2[r * k..(r + 1) * k]);
        });
    (out_idx, out_dist)
}

/// Brute-force k nearest neighbours (O(n) per query), ascending by distance, ties by index;
/// the reference the tests and small callers use. Returns fewer than `k` when `points` holds
/// fewer.
pub fn knn_brute_force<const D: usize>(
    points: &[[f32; D]],
    query: [f32; D],
    k: usize,
) -> Vec<Neighbour> {
    let mut all: Vec<Neighbour> = points
        .iter()
        .enumerate()
        .map(|(i, p)| Neighbour {
            index: i as u32,
            sq_dist_m2: sq_dist(p, &query),
        })
        .collect();
    all.sort_unstable_by(|a, b| {
        a.sq_dist_m2
            .total_cmp(&b.sq_dist_m2)
            .then(a.index.cmp(&b.index))
    });
    all.truncate(k);
    all
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(n: usize) -> Vec<[f32; 3]> {
        let mut pts = Vec::new();
        for i in 0..n {
            for j in 0..n {
                pts.push([
                    i as f32 * 0.1,
                    j as f32 * 0.1,
                    ((i * 7 + j * 3) % 5) as f32 * 0.01,
                ]);
            }
        }
        pts
    }

    #[test]
    fn knn_matches_brute_force_on_a_grid_with_ties() {
        let pts = grid(20);
        let tree = KdTree3::new(&pts).unwrap();
        for q in [[0.0, 0.0, 0.0], [0.95, 1.05, 0.02], [3.0, -1.0, 0.5]] {
            let got = tree.knn(q, 9).unwrap();
            let want = knn_brute_force(&pts, q, 9);
            let gd: Vec<f32> = got.iter().map(|n| n.sq_dist_m2).collect();
            let wd: Vec<f32> = want.iter().map(|n| n.sq_dist_m2).collect();
            assert_eq!(gd, wd);
        }
    }

    #[test]
    fn single_point_and_identical_points() {
        let tree = KdTree3::new(&[[1.0, 2.0, 3.0]]).unwrap();
        assert_eq!(tree.len(), 1);
        assert!(!tree.is_empty());
        let nn = tree.knn([0.0, 0.0, 0.0], 1).unwrap();
        assert_eq!(nn[0].index, 0);
        assert!((nn[0].sq_dist_m2 - 14.0).abs() < 1e-5);

        let same = vec![[0.5f32, 0.5, 0.5]; 100];
        let tree = KdTree3::new(&same).unwrap();
        let nn = tree.knn([0.5, 0.5, 0.5], 10).unwrap();
        let idx: Vec<u32> = nn.iter().map(|n| n.index).collect();
        assert_eq!(idx.len(), 10);
        assert!(nn.iter().all(|n| n.sq_dist_m2 == 0.0));
        let all = tree.within_sorted([0.5, 0.5, 0.5], 0.0, None);
        let idx: Vec<u32> = all.iter().map(|n| n.index).collect();
        assert_eq!(idx, (0..100).collect::<Vec<u32>>());
    }
}
