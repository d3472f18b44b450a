//! Euclidean cluster extraction, the clustering step of the paper's
//! Algorithm 1 (PCL's EuclideanClusterExtraction): the connected
//! components of the graph joining every two points within `tolerance`,
//! kept when they have `min_points..=max_points` members.
//!
//! PCL grows each cluster by breadth-first search over k-d tree radius
//! queries. We go beyond it for speed, with the same result: points are
//! binned into cells `tolerance / √3` wide, so that any two points of one
//! cell are within the tolerance and share a cluster (the grid trick of
//! DBSCAN with minPts = 1); cells are counting-sorted by (column, height)
//! in two linear passes; and a union-find joins each cell to the cells of
//! its forward half-neighbourhood (at most two cells away on each axis)
//! when any pair of their points is within the tolerance. A dense column
//! table and a bit per column find the non-empty neighbour columns with
//! three word reads; clouds too spread out for it (hundreds of
//! kilometres) fall back to a sort and a hash map.
//! Clusters and members come out in PCL's order: clusters by their lowest
//! member, members ascending.

use rustc_hash::FxHashMap;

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

/// The dense column table is used up to this many columns (16 MB), or
/// eight per point where that is more.
const DENSE_COLUMNS: u64 = 1 << 22;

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

/// The dense path's grid: cell index `floor((v - lo) · inv)` per axis,
/// columns `(x + 2) · h + y + 2` of `columns`, heights `0..zs`.
#[derive(Debug, Clone, Copy)]
struct Layout {
    lo: [f32; 3],
    inv: f64,
    h: u32,
    columns: usize,
    zs: usize,
}

/// A point on its way through the dense path's counting sort.
#[derive(Debug, Default, Clone, Copy)]
struct Binned {
    p: [f32; 3],
    /// Index in the input.
    i: u32,
    col: u32,
    z: u32,
}

/// Reusable clustering state: no allocation once warmed up to a size.
#[derive(Debug, Default)]
pub struct Clusterer {
    cells: Cells,
    /// Per input point: its cell, then its cluster label; [`NONE`] when
    /// invalid.
    cell_of: Vec<u32>,
    /// Valid points with their column and height (dense path), and the
    /// buffer the counting sort moves them through.
    binned: Vec<Binned>,
    spare: Vec<Binned>,
    /// Counting-sort tables: by height, then by column (which ends as
    /// each column's end position).
    hist_z: Vec<u32>,
    hist_col: Vec<u32>,
    /// Cell of each sorted position.
    cell_of_pos: Vec<u32>,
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
    /// Tests take the sparse path on any cloud.
    #[cfg(test)]
    sparse_only: bool,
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
        // Column indices are u32 (so are point indices: `emit` gives u32).
        let dense = columns
            <= DENSE_COLUMNS
                .max(8 * pts.len() as u64)
                .min(u64::from(u32::MAX))
            && zs <= (1 << 16).max(pts.len() as u64);
        #[cfg(test)]
        let dense = dense && !self.sparse_only;
        if dense {
            let layout = Layout {
                lo,
                inv,
                h: h as u32,
                columns: columns as usize,
                zs: zs as usize,
            };
            self.bin_dense(pts, &layout, valid);
            let grid = Dense {
                table: &self.hist_col,
                cell_of_pos: &self.cell_of_pos,
                occupied: &self.occupied,
                h: h as usize,
            };
            unite(&self.cells, &grid, &mut self.parent, tol2);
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

    /// Bins valid points into cells with two counting sorts (height, then
    /// column), in linear time.
    fn bin_dense(&mut self, pts: &[[f32; 3]], g: &Layout, valid: impl Fn(&[f32; 3]) -> bool) {
        let Layout {
            lo,
            inv,
            h,
            columns,
            zs,
        } = *g;
        let q = |v: f32, d: usize| ((f64::from(v) - f64::from(lo[d])) * inv) as u32;
        self.hist_z.clear();
        self.hist_z.resize(zs, 0);
        self.hist_col.clear();
        self.hist_col.resize(columns, 0);
        // The points travel with their keys, so that no pass gathers.
        self.binned.clear();
        for (i, p) in pts.iter().enumerate() {
            if valid(p) {
                let col = (q(p[0], 0) + 2) * h + q(p[1], 1) + 2;
                let z = q(p[2], 2);
                self.hist_z[z as usize] += 1;
                self.hist_col[col as usize] += 1;
                self.binned.push(Binned {
                    p: *p,
                    i: i as u32,
                    col,
                    z,
                });
            }
        }
        exclusive_prefix(&mut self.hist_z);
        exclusive_prefix(&mut self.hist_col);
        let m = self.binned.len();
        self.spare.clear();
        self.spare.resize(m, Binned::default());
        for b in &self.binned {
            let slot = &mut self.hist_z[b.z as usize];
            self.spare[*slot as usize] = *b;
            *slot += 1;
        }
        for b in &self.spare {
            let slot = &mut self.hist_col[b.col as usize];
            self.binned[*slot as usize] = *b;
            *slot += 1;
        }
        self.cell_of_pos.clear();
        let mut prev = (NONE, NONE);
        for b in &self.binned {
            let new_cell = (b.col, b.z) != prev;
            prev = (b.col, b.z);
            self.cells.push(b.p, b.col, u64::from(b.z), new_cell);
            let cell = self.cells.len() as u32 - 1;
            self.cell_of_pos.push(cell);
            self.cell_of[b.i as usize] = cell;
        }
        self.cells.start.push(self.cells.pts.len() as u32);
        // Which columns have cells: forward neighbours are found from
        // these bits, and only non-empty ones are looked up.
        self.occupied.clear();
        self.occupied.resize(self.hist_col.len() / 64 + 2, 0);
        for &c in &self.cells.col {
            self.occupied[c as usize / 64] |= 1 << (c % 64);
        }
    }

    /// Bins valid points into cells by sorting their cell keys: for clouds
    /// too spread out for a dense column table.
    fn bin_sparse(&mut self, pts: &[[f32; 3]], inv: f64, valid: impl Fn(&[f32; 3]) -> bool) {
        // |v| ≤ 1e6 m and tolerance ≥ 1 µm: indices stay far inside i64.
        let cell = |v: f32| (f64::from(v) * inv).floor() as i64;
        self.keys.clear();
        self.keys.extend(
            pts.iter()
                .enumerate()
                .filter(|(_, p)| valid(p))
                .map(|(i, p)| ([cell(p[0]), cell(p[1]), cell(p[2])], i as u32)),
        );
        self.keys.sort_unstable();
        self.columns.clear();
        self.column_xy.clear();
        let mut prev = None;
        for &(k, i) in &self.keys {
            let new_cell = prev != Some(k);
            if prev.is_none_or(|p: [i64; 3]| p[..2] != k[..2]) {
                let first = self.cells.len() as u32;
                self.columns.insert([k[0], k[1]], (first, first));
                self.column_xy.push([k[0], k[1]]);
            }
            prev = Some(k);
            let col = self.column_xy.len() as u32 - 1;
            // Heights offset to be non-negative, so that they order as u64.
            let z = (k[2] as u64) ^ (1 << 63);
            self.cells.push(pts[i as usize], col, z, new_cell);
            let c = self.cells.len() as u32 - 1;
            self.cell_of[i as usize] = c;
            if let Some(r) = self.columns.get_mut(&[k[0], k[1]]) {
                r.1 = c + 1;
            }
        }
        self.cells.start.push(self.cells.pts.len() as u32);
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

/// In place: counts become the start of each bucket.
fn exclusive_prefix(v: &mut [u32]) {
    let mut sum = 0;
    for x in v {
        let n = *x;
        *x = sum;
        sum += n;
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

/// The dense column table: each column's end position after the counting
/// sort, the cell of each sorted position, and a bit per column set where
/// it has cells.
struct Dense<'a> {
    table: &'a [u32],
    cell_of_pos: &'a [u32],
    occupied: &'a [u64],
    h: usize,
}

impl Dense<'_> {
    /// The occupancy bits of columns `first..first + 5`.
    #[inline(always)]
    fn five(&self, first: usize) -> u32 {
        let (w, s) = (first / 64, first % 64);
        let pair = u128::from(self.occupied[w]) | u128::from(self.occupied[w + 1]) << 64;
        ((pair >> s) & 0x1f) as u32
    }
}

impl Grid for Dense<'_> {
    #[inline]
    fn forward(&self, cells: &Cells, cell: usize, out: &mut [(u32, u32); 12]) -> usize {
        // The margins keep every index within 1..columns. Rows dx = 1, 2
        // hold five columns each (dy = -2..=2), row dx = 0 the two above.
        let col = cells.col[cell] as usize;
        let mut n = 0;
        for (base, mut bits) in [
            (col + 1, self.five(col + 1) & 0b11),
            (col + self.h - 2, self.five(col + self.h - 2)),
            (col + 2 * self.h - 2, self.five(col + 2 * self.h - 2)),
        ] {
            while bits != 0 {
                let c = base + bits.trailing_zeros() as usize;
                bits &= bits - 1;
                // Column c's points end at table[c] and start where
                // column c - 1's end.
                let (s, e) = (self.table[c - 1] as usize, self.table[c] as usize);
                out[n] = (self.cell_of_pos[s], self.cell_of_pos[e - 1] + 1);
                n += 1;
            }
        }
        n
    }
}

/// The sparse path's columns: a hash map from (x, y) to the cell range.
struct Sparse<'a> {
    columns: &'a FxHashMap<[i64; 2], (u32, u32)>,
    xy: &'a [[i64; 2]],
}

impl Grid for Sparse<'_> {
    fn forward(&self, cells: &Cells, cell: usize, out: &mut [(u32, u32); 12]) -> usize {
        let [x, y] = self.xy[cells.col[cell] as usize];
        let mut n = 0;
        for &(dx, dy) in &FORWARD {
            if let Some(&r) = self.columns.get(&[x + i64::from(dx), y + i64::from(dy)]) {
                out[n] = r;
                n += 1;
            }
        }
        n
    }
}

/// Joins every pair of neighbouring cells that hold two points within the
/// tolerance. (Pruning candidates by how far each cell's points reach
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
    let (mut gap, mut span) = (0f32, 0f32);
    for d in 0..3 {
        let g = fmax(fmax(bb[d] - ba[d + 3], ba[d] - bb[d + 3]), 0.0);
        let w = fmax(bb[d + 3] - ba[d], ba[d + 3] - bb[d]);
        gap += g * g;
        span += w * w;
    }
    if gap > tol2 {
        return;
    }
    let (ra, rb) = (find(parent, a as u32), find(parent, b as u32));
    if ra == rb {
        return;
    }
    let near = span <= tol2 || {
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

#[cfg(test)]
mod tests {
    use super::*;

    /// PCL's algorithm by brute force: the reference the fast one must equal.
    fn brute(pts: &[[f32; 3]], cfg: &ClusterConfig) -> Vec<Vec<u32>> {
        let mut seen = vec![false; pts.len()];
        let mut out = vec![];
        for s in 0..pts.len() {
            if seen[s] {
                continue;
            }
            seen[s] = true;
            let mut q = vec![s];
            let mut h = 0;
            while h < q.len() {
                let p = pts[q[h]];
                h += 1;
                for j in 0..pts.len() {
                    let d = (p[0] - pts[j][0]).powi(2)
                        + (p[1] - pts[j][1]).powi(2)
                        + (p[2] - pts[j][2]).powi(2);
                    if !seen[j] && d <= cfg.tolerance_m * cfg.tolerance_m {
                        seen[j] = true;
                        q.push(j);
                    }
                }
            }
            if (cfg.min_points..=cfg.max_points).contains(&q.len()) {
                let mut m: Vec<u32> = q.into_iter().map(|x| x as u32).collect();
                m.sort_unstable();
                out.push(m);
            }
        }
        out.sort();
        out
    }

    #[test]
    fn equals_the_brute_force_reference_including_negative_coordinates() {
        let mut rng = fastrand::Rng::with_seed(5);
        let pts: Vec<[f32; 3]> = (0..3000)
            .map(|_| {
                [
                    rng.f32() * 20.0 - 10.0,
                    rng.f32() * 20.0 - 10.0,
                    rng.f32() * 2.0 - 1.0,
                ]
            })
            .collect();
        for tol in [0.2, 0.35, 0.8] {
            let cfg = ClusterConfig {
                tolerance_m: tol,
                min_points: 2,
                max_points: 500,
            };
            let mut got = vec![];
            Clusterer::default().extract(&pts, &cfg, |m| got.push(m.to_vec()));
            got.sort();
            assert_eq!(got, brute(&pts, &cfg), "tolerance {tol}");
        }
    }

    #[test]
    fn empty_and_extreme_inputs_do_not_panic() {
        let mut c = Clusterer::default();
        let mut n = 0;
        c.extract(&[], &ClusterConfig::default(), |_| n += 1);
        assert_eq!(n, 0);
        let far = [
            [-1e9, 0.0, 0.0],
            [1e9, 0.0, 0.0],
            [f32::INFINITY, 0.0, 0.0],
            [0.0, 0.0, 0.0],
        ];
        c.extract(
            &far,
            &ClusterConfig {
                tolerance_m: 0.1,
                min_points: 1,
                max_points: 10,
            },
            |_| n += 1,
        );
        assert_eq!(n, 1, "only the finite, in-range point is clustered");
    }

    fn both_paths(pts: &[[f32; 3]], cfg: &ClusterConfig) -> [Vec<Vec<u32>>; 2] {
        [false, true].map(|sparse_only| {
            let mut c = Clusterer {
                sparse_only,
                ..Clusterer::default()
            };
            let mut got = vec![];
            c.extract(pts, cfg, |m| got.push(m.to_vec()));
            // Clusters come in the order of their lowest member.
            assert!(got.windows(2).all(|w| w[0][0] < w[1][0]));
            assert!(got.iter().all(|m| m.windows(2).all(|w| w[0] < w[1])));
            got.sort();
            got
        })
    }

    #[test]
    fn the_sparse_path_equals_the_reference_too() {
        let mut rng = fastrand::Rng::with_seed(9);
        let pts: Vec<[f32; 3]> = (0..2000)
            .map(|_| {
                [
                    rng.f32() * 12.0 - 6.0,
                    rng.f32() * 12.0 - 6.0,
                    rng.f32() * 3.0 - 1.5,
                ]
            })
            .collect();
        let cfg = ClusterConfig {
            tolerance_m: 0.5,
            min_points: 1,
            max_points: usize::MAX,
        };
        let want = brute(&pts, &cfg);
        assert!(
            want.len() > 50 && want.iter().any(|m| m.len() > 20),
            "a mixed cloud"
        );
        for got in both_paths(&pts, &cfg) {
            assert_eq!(got, want);
        }
    }

    #[test]
    fn clouds_spread_over_a_thousand_kilometres_stay_exact() {
        // Blobs 400 km apart: too spread out for the dense column table.
        let mut rng = fastrand::Rng::with_seed(3);
        let centres = [[0.0, 0.0, 0.0], [4e5, -4e5, 10.0], [-4e5, 4e5, -4e5]];
        let pts: Vec<[f32; 3]> = (0..900)
            .map(|i| {
                let c: [f32; 3] = centres[i % 3];
                [0, 1, 2].map(|d| c[d] + rng.f32() * 2.0)
            })
            .collect();
        for tol in [0.05, 0.2, 1.0] {
            let cfg = ClusterConfig {
                tolerance_m: tol,
                min_points: 2,
                max_points: 400,
            };
            let want = brute(&pts, &cfg);
            for got in both_paths(&pts, &cfg) {
                assert_eq!(got, want, "tolerance {tol}");
            }
        }
    }

    use proptest::prelude::*;

    proptest! {
        #[test]
        fn random_clouds_equal_the_reference(
            pts in prop::collection::vec(
                (-3.0f32..3.0, -3.0f32..3.0, -1.0f32..1.0).prop_map(|(x, y, z)| [x, y, z]),
                0..250,
            ),
            tol in 0.05f32..1.5,
            min_points in 1usize..5,
            extra in 0usize..100,
        ) {
            let cfg = ClusterConfig { tolerance_m: tol, min_points, max_points: min_points + extra };
            let want = brute(&pts, &cfg);
            for got in both_paths(&pts, &cfg) {
                prop_assert_eq!(&got, &want);
            }
        }
    }
}
