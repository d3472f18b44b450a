//! Euclidean cluster extraction, the clustering step of the paper's
//! Algorithm 1 (PCL's EuclideanClusterExtraction): the connected
//! components of the graph joining every two points within `tolerance`,
//! kept when they have `min_points..=max_points` members.
//!
//! PCL grows each cluster by breadth-first search over k-d tree radius
//! queries. We go beyond it for speed, with the same result: points are
//! binned into cells `tolerance / √3` wide, so that any two points of one
//! cell are within the tolerance and share a cluster (the grid trick of
//! DBSCAN with minPts = 1); cells are ordered by (column, height); and a
//! union-find joins each cell to the cells of its forward
//! half-neighbourhood (at most two cells away on each axis) when any pair
//! of their points is within the tolerance.
//!
//! Clouds of ordinary extent take the dense grid ([`dense`]): a radix sort,
//! a table indexed by column, and per column a bit mask of its heights.
//! Clouds too spread out for a table (hundreds of kilometres) take a sort
//! and a hash map ([`sparse`]). Clusters and members come out in PCL's
//! order: clusters by their lowest member, members ascending.

mod dense;
mod sparse;
#[cfg(test)]
mod tests;

use rustc_hash::FxHashMap;

use dense::{Column, DENSE_COLUMNS, Dense, Layout, MASK_HEIGHTS};
use sparse::Sparse;

/// Clustering settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClusterConfig {
    /// Neighbour distance.
    pub tolerance_m: f32,
    /// Smallest cluster kept.
    pub min_points: usize,
    /// Largest cluster kept.
    pub max_points: usize,
}

impl Default for ClusterConfig {
    fn default() -> Self {
        ClusterConfig {
            tolerance_m: 0.3,
            min_points: 3,
            max_points: 100_000,
        }
    }
}

/// Points farther out than this, or not finite, are invalid input: they
/// are never clustered (a saturated cell index would merge them wrongly).
const MAX_COORD_M: f32 = 1e6;

/// Marks an invalid point, or a cell or label not yet assigned.
const NONE: u32 = u32::MAX;

/// Column offsets (dx, dy) of the forward half-neighbourhood: each pair of
/// neighbouring columns is visited once, from the lower one.
const FORWARD: [(i32, i32); 12] = [
    (0, 1),
    (0, 2),
    (1, -2),
    (1, -1),
    (1, 0),
    (1, 1),
    (1, 2),
    (2, -2),
    (2, -1),
    (2, 0),
    (2, 1),
    (2, 2),
];

/// Cells in (column, z) order; a cell's points are contiguous.
#[derive(Debug, Default)]
struct Cells {
    /// Point coordinates in cell order.
    pts: Vec<[f32; 3]>,
    /// First point of each cell, plus the end.
    start: Vec<u32>,
    /// Height index of each cell (wide: the sparse path's indices span
    /// more than 32 bits for tiny tolerances over a large cloud).
    z: Vec<u64>,
    /// Column of each cell (dense index, or ordinal in the sparse path).
    col: Vec<u32>,
    /// Bounding box of each cell's points: min x, y, z, max x, y, z.
    bbox: Vec<[f32; 6]>,
}

impl Cells {
    fn clear(&mut self) {
        self.pts.clear();
        self.start.clear();
        self.z.clear();
        self.col.clear();
        self.bbox.clear();
    }

    /// Appends point `p` to the current cell, or opens a new one.
    #[inline(always)]
    fn push(&mut self, p: [f32; 3], col: u32, z: u64, new_cell: bool) {
        if new_cell {
            self.start.push(self.pts.len() as u32);
            self.z.push(z);
            self.col.push(col);
            self.bbox.push([p[0], p[1], p[2], p[0], p[1], p[2]]);
        } else if let Some(b) = self.bbox.last_mut() {
            for d in 0..3 {
                b[d] = fmin(b[d], p[d]);
                b[d + 3] = fmax(b[d + 3], p[d]);
            }
        }
        self.pts.push(p);
    }

    fn len(&self) -> usize {
        self.z.len()
    }
}

/// The path a test forces [`Clusterer::extract`] to take.
#[cfg(test)]
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
enum Force {
    /// The one the cloud calls for.
    #[default]
    Auto,
    /// The dense grid, with window walks instead of height masks.
    Windows,
    /// The hash-map grid.
    Sparse,
}

/// Reusable clustering state: no allocation once warmed up to a size.
#[derive(Debug, Default)]
pub struct Clusterer {
    cells: Cells,
    /// Per input point: its cell, then its cluster label; [`NONE`] when
    /// invalid.
    cell_of: Vec<u32>,
    /// Dense path: each valid point's cell key (column, height) above its
    /// index, sorted by key through `spare`.
    order: Vec<u64>,
    spare: Vec<u64>,
    /// Per dense column with cells: its cell range. Only entries whose
    /// `occupied` bit is set are ever read, so the table is never cleared.
    table: Vec<Column>,
    /// Candidate cell pairs of one column (mask path).
    pairs: Vec<(u32, u32)>,
    /// A bit per dense column, set where the column has cells.
    occupied: Vec<u64>,
    /// Sparse path: cell keys, and each column's cell range.
    keys: Vec<([i64; 3], u32)>,
    columns: FxHashMap<[i64; 2], (u32, u32)>,
    column_xy: Vec<[i64; 2]>,
    parent: Vec<u32>,
    /// Per cell root: its cluster label; per label: size, then offset.
    label: Vec<u32>,
    sizes: Vec<u32>,
    members: Vec<u32>,
    /// Tests force a path on any cloud.
    #[cfg(test)]
    force: Force,
}

impl Clusterer {
    /// Euclidean cluster extraction over `pts` (x, y, z); calls `emit` with
    /// each kept cluster's member indices (ascending), clusters in the
    /// order of their lowest member (PCL's seed order).
    pub fn extract(&mut self, pts: &[[f32; 3]], cfg: &ClusterConfig, mut emit: impl FnMut(&[u32])) {
        let tol = cfg.tolerance_m.max(1e-6);
        let tol2 = tol * tol;
        // A hair under tolerance / √3, so that rounding cannot put two
        // points farther apart than the tolerance into one cell.
        let size = f64::from(tol) / 3f64.sqrt() * (1.0 - 1e-5);
        self.cells.clear();
        self.cell_of.clear();
        self.cell_of.resize(pts.len(), NONE);
        let valid = |p: &[f32; 3]| p.iter().all(|v| v.is_finite() && v.abs() <= MAX_COORD_M);
        let (mut lo, mut hi) = ([f32::MAX; 3], [f32::MIN; 3]);
        for p in pts.iter().filter(|p| valid(p)) {
            for d in 0..3 {
                lo[d] = lo[d].min(p[d]);
                hi[d] = hi[d].max(p[d]);
            }
        }
        if lo[0] > hi[0] {
            return;
        }
        let inv = 1.0 / size;
        let extent = |d: usize| ((f64::from(hi[d]) - f64::from(lo[d])) * inv) as u64 + 1;
        // Two spare columns on each side keep neighbour indices in range.
        let (w, h, zs) = (extent(0) + 4, extent(1) + 4, extent(2));
        let columns = w.saturating_mul(h);
        // Column indices are u32 (so are point indices: `emit` gives u32),
        // and so are the sort keys.
        let bits = |n: u64| 64 - n.saturating_sub(1).leading_zeros();
        let (zbits, key_bits) = (bits(zs), bits(columns) + bits(zs));
        let dense = columns <= DENSE_COLUMNS.max(2 * pts.len() as u64)
            && zs <= (1 << 16).max(pts.len() as u64)
            && key_bits <= 32;
        #[cfg(test)]
        let dense = dense && self.force != Force::Sparse;
        if dense {
            let masks = zs as usize <= MASK_HEIGHTS;
            #[cfg(test)]
            let masks = masks && self.force != Force::Windows;
            let layout = Layout {
                lo,
                inv,
                h: h as u32,
                columns: columns as usize,
                masks,
                zbits,
                key_bits,
            };
            self.bin_dense(pts, &layout, valid);
            let grid = Dense {
                table: &self.table,
                occupied: &self.occupied,
                h: h as usize,
            };
            if masks {
                grid.unite_masks(&self.cells, &mut self.parent, &mut self.pairs, tol2);
            } else {
                unite(&self.cells, &grid, &mut self.parent, tol2);
            }
        } else {
            self.bin_sparse(pts, inv, valid);
            let grid = Sparse {
                columns: &self.columns,
                xy: &self.column_xy,
            };
            unite(&self.cells, &grid, &mut self.parent, tol2);
        }
        self.label_and_emit(cfg, &mut emit);
    }

    /// Labels clusters in the order of their lowest member and emits the
    /// kept ones with ascending members (a counting sort by label).
    fn label_and_emit(&mut self, cfg: &ClusterConfig, emit: &mut impl FnMut(&[u32])) {
        for c in 0..self.parent.len() as u32 {
            let r = find(&mut self.parent, c);
            self.parent[c as usize] = r;
        }
        self.label.clear();
        self.label.resize(self.parent.len(), NONE);
        self.sizes.clear();
        // Each point's cell becomes its cluster label.
        for c in self.cell_of.iter_mut() {
            if *c == NONE {
                continue;
            }
            let r = self.parent[*c as usize] as usize;
            if self.label[r] == NONE {
                self.label[r] = self.sizes.len() as u32;
                self.sizes.push(0);
            }
            *c = self.label[r];
            self.sizes[*c as usize] += 1;
        }
        // Sizes become offsets into `members`; dropped clusters get NONE.
        let mut total = 0u32;
        for s in self.sizes.iter_mut() {
            let n = *s as usize;
            if (cfg.min_points..=cfg.max_points).contains(&n) {
                *s = total;
                total += n as u32;
            } else {
                *s = NONE;
            }
        }
        self.members.clear();
        self.members.resize(total as usize, 0);
        let mut next = std::mem::take(&mut self.sizes);
        for (i, &l) in self.cell_of.iter().enumerate() {
            let Some(slot) = next.get_mut(l as usize) else {
                continue;
            };
            // Invalid points (NONE) have no slot; dropped clusters' is NONE.
            if *slot != NONE {
                self.members[*slot as usize] = i as u32;
                *slot += 1;
            }
        }
        // `next` now holds each kept cluster's end: walk them in label order.
        let mut begin = 0usize;
        for &end in &next {
            if end != NONE {
                emit(&self.members[begin..end as usize]);
                begin = end as usize;
            }
        }
        self.sizes = next;
    }
}

/// The union-find root of `x`, halving the path on the way.
#[inline]
fn find(parent: &mut [u32], mut x: u32) -> u32 {
    while parent[x as usize] != x {
        let g = parent[parent[x as usize] as usize];
        parent[x as usize] = g;
        x = g;
    }
    x
}

/// How [`unite`] finds a cell's column neighbours.
trait Grid {
    /// Writes the cell ranges of the non-empty forward columns (of
    /// [`FORWARD`]) of `cell`'s column into `out`; returns how many.
    fn forward(&self, cells: &Cells, cell: usize, out: &mut [(u32, u32); 12]) -> usize;
}

/// Joins every pair of neighbouring cells that hold two points within the
/// tolerance, walking each neighbour column's cells for a cell's
/// five-high window: for the sparse grid, and dense grids too high for
/// height masks. (Pruning candidates by how far each cell's points reach
/// into the grid cut the pair tests by a third but cost more than it
/// saved; so did full finds before the bounding boxes.)
fn unite(cells: &Cells, grid: &impl Grid, parent: &mut Vec<u32>, tol2: f32) {
    let n = cells.len();
    parent.clear();
    parent.extend(0..n as u32);
    let mut c0 = 0;
    while c0 < n {
        let col = cells.col[c0];
        let mut c1 = c0 + 1;
        while c1 < n && cells.col[c1] == col {
            c1 += 1;
        }
        // The same column: the next two cells up at most.
        for a in c0..c1 {
            for nb in a + 1..(a + 3).min(c1) {
                if cells.z[nb] <= cells.z[a] + 2 {
                    join(cells, parent, tol2, a, nb);
                }
            }
        }
        // Forward columns: both are sorted by height, so one cursor per
        // column pair finds each cell's five-high window.
        let mut ranges = [(0, 0); 12];
        let k = grid.forward(cells, c0, &mut ranges);
        for &(d0, d1) in &ranges[..k] {
            let (mut first, d1) = (d0 as usize, d1 as usize);
            for a in c0..c1 {
                let za = cells.z[a];
                while first < d1 && cells.z[first] + 2 < za {
                    first += 1;
                }
                let mut nb = first;
                while nb < d1 && cells.z[nb] <= za + 2 {
                    join(cells, parent, tol2, a, nb);
                    nb += 1;
                }
            }
        }
        c0 = c1;
    }
}

/// The squared distance between two bounding boxes.
#[inline(always)]
fn box_gap(ba: &[f32; 6], bb: &[f32; 6]) -> f32 {
    let mut gap = 0f32;
    for d in 0..3 {
        let g = fmax(fmax(bb[d] - ba[d + 3], ba[d] - bb[d + 3]), 0.0);
        gap += g * g;
    }
    gap
}

/// The squared distance between the farthest corners of two bounding
/// boxes: every pair of their points is at most this far apart.
#[inline(always)]
fn box_span(ba: &[f32; 6], bb: &[f32; 6]) -> f32 {
    let mut span = 0f32;
    for d in 0..3 {
        let w = fmax(bb[d + 3] - ba[d], ba[d + 3] - bb[d]);
        span += w * w;
    }
    span
}

/// The larger of two finite values: one `maxss`, where `f32::max` also
/// handles NaN (cells hold finite points only).
#[inline(always)]
fn fmax(a: f32, b: f32) -> f32 {
    if a > b { a } else { b }
}

/// The smaller of two finite values (see [`fmax`]).
#[inline(always)]
fn fmin(a: f32, b: f32) -> f32 {
    if a < b { a } else { b }
}

/// Unites cells `a` and `b` when they are not yet one cluster and hold two
/// points within the tolerance.
#[inline(always)]
fn join(cells: &Cells, parent: &mut [u32], tol2: f32, a: usize, b: usize) {
    // Same parent, same cluster: the trees are shallow (a cell joins as a
    // root, under the other root), so this one read skips most pairs
    // already joined; a full find waits until the boxes are close.
    if parent[a] == parent[b] {
        return;
    }
    // Bounding boxes next: too far apart, or so close that every pair is
    // within the tolerance.
    let (ba, bb) = (&cells.bbox[a], &cells.bbox[b]);
    if box_gap(ba, bb) > tol2 {
        return;
    }
    let (ra, rb) = (find(parent, a as u32), find(parent, b as u32));
    if ra == rb {
        return;
    }
    let near = box_span(ba, bb) <= tol2 || {
        let pa = &cells.pts[cells.start[a] as usize..cells.start[a + 1] as usize];
        let pb = &cells.pts[cells.start[b] as usize..cells.start[b + 1] as usize];
        pa.iter().any(|p| {
            pb.iter().any(|q| {
                (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2) <= tol2
            })
        })
    };
    if near {
        let (lo, hi) = (ra.min(rb), ra.max(rb));
        parent[hi as usize] = lo;
    }
}
