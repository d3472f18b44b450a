//! The dense grid, for clouds of ordinary extent: points are binned by an
//! LSD radix sort of their cell keys, each column's cells are found in a
//! table indexed by column, and (for grids at most [`MASK_HEIGHTS`] cells
//! high) each column's heights are a bit mask, so that a cell's candidate
//! neighbours are listed with shifts instead of data-dependent loops.

use super::{Cells, Clusterer, Grid, box_gap, join};

/// The dense column table is used up to this many columns (16 MB of
/// [`Column`]s), or two per point where that is more.
pub(super) const DENSE_COLUMNS: u64 = 1 << 20;

/// Grids up to this many cells high take the height-mask path: a column's
/// heights, shifted up by the two below the lowest, fit one `u64`.
pub(super) const MASK_HEIGHTS: usize = 62;

/// Room for one column's candidate pairs on the mask path: up to 62 cells,
/// each with 2 + 12 × 5 candidates, plus the slot written past the last; a
/// power of two, so that masked indices need no bounds check.
const PAIRS: usize = 4096;

/// Radix digits of the sort: 2¹¹ counters (8 KB) stay in L1.
const DIGIT_BITS: u32 = 11;

/// Radix passes: enough for the keys, which are 32 bits at most.
const PASSES: usize = 3;

/// The dense path's grid: cell index `floor((v - lo) · inv)` per axis,
/// columns `(x + 2) · h + y + 2` of `columns`; a cell's sort key is
/// `column << zbits | height`, `key_bits` (≤ 32) wide; `masks` where the
/// columns' height masks are built and used (at most [`MASK_HEIGHTS`]
/// heights).
#[derive(Debug, Clone, Copy)]
pub(super) struct Layout {
    pub lo: [f32; 3],
    pub inv: f64,
    pub h: u32,
    pub columns: usize,
    pub masks: bool,
    pub zbits: u32,
    pub key_bits: u32,
}

/// A dense column's cells: their range, and a bit per height where the
/// grid is at most [`MASK_HEIGHTS`] high.
#[derive(Debug, Default, Clone, Copy)]
pub(super) struct Column {
    first: u32,
    end: u32,
    heights: u64,
}

impl Clusterer {
    /// Bins valid points into cells with an LSD radix sort of their cell
    /// keys (two or three passes over 8-byte records, with counters that
    /// stay in L1 however many columns the grid has), in linear time.
    pub(super) fn bin_dense(
        &mut self,
        pts: &[[f32; 3]],
        g: &Layout,
        valid: impl Fn(&[f32; 3]) -> bool,
    ) {
        const MASK: u64 = (1 << DIGIT_BITS) - 1;
        let q = |v: f32, d: usize| ((f64::from(v) - f64::from(g.lo[d])) * g.inv) as u32;
        let passes = (g.key_bits.div_ceil(DIGIT_BITS) as usize).min(PASSES);
        let mut hist = [[0u32; 1 << DIGIT_BITS]; PASSES];
        // Each valid point's key above its index: the sort moves 8 bytes.
        self.order.clear();
        for (i, p) in pts.iter().enumerate() {
            if valid(p) {
                let col = (q(p[0], 0) + 2) * g.h + q(p[1], 1) + 2;
                let key = u64::from(col << g.zbits | q(p[2], 2));
                for (k, counts) in hist.iter_mut().enumerate().take(passes) {
                    counts[(key >> (k as u32 * DIGIT_BITS) & MASK) as usize] += 1;
                }
                self.order.push(key << 32 | i as u64);
            }
        }
        let m = self.order.len();
        self.spare.clear();
        self.spare.resize(m, 0);
        for (k, counts) in hist.iter_mut().enumerate().take(passes) {
            // A digit all keys share orders nothing.
            if counts.iter().any(|&c| c as usize == m) {
                continue;
            }
            exclusive_prefix(counts);
            let shift = 32 + k as u32 * DIGIT_BITS;
            for &e in &self.order {
                let slot = &mut counts[(e >> shift & MASK) as usize];
                self.spare[*slot as usize] = e;
                *slot += 1;
            }
            std::mem::swap(&mut self.order, &mut self.spare);
        }
        let mut prev = u64::MAX;
        for &e in &self.order {
            let (key, i) = (e >> 32, e as u32 as usize);
            let (col, z) = ((key >> g.zbits) as u32, key & ((1 << g.zbits) - 1));
            self.cells.push(pts[i], col, z, key != prev);
            prev = key;
            self.cell_of[i] = self.cells.len() as u32 - 1;
        }
        self.cells.start.push(self.cells.pts.len() as u32);
        // Each column's cells, and a bit per column with cells. Only the
        // entries of columns whose bit is set are ever read, so the table
        // is never cleared.
        if self.table.len() < g.columns {
            self.table.resize(g.columns, Column::default());
        }
        self.occupied.clear();
        self.occupied.resize(g.columns / 64 + 2, 0);
        let col = &self.cells.col;
        let mut c0 = 0;
        while c0 < col.len() {
            let c = col[c0];
            let c1 = c0 + col[c0..].iter().take_while(|&&x| x == c).count();
            let heights = if g.masks {
                self.cells.z[c0..c1].iter().fold(0, |m, &z| m | 1 << z)
            } else {
                0
            };
            self.table[c as usize] = Column {
                first: c0 as u32,
                end: c1 as u32,
                heights,
            };
            self.occupied[c as usize / 64] |= 1 << (c % 64);
            c0 = c1;
        }
    }
}

/// The dense column table, and a bit per column set where it has cells.
pub(super) struct Dense<'a> {
    pub table: &'a [Column],
    pub occupied: &'a [u64],
    pub h: usize,
}

impl Dense<'_> {
    /// The occupancy bits of columns `first..first + 5`.
    #[inline(always)]
    fn five(&self, first: usize) -> u32 {
        let (w, s) = (first / 64, first % 64);
        let pair = u128::from(self.occupied[w]) | u128::from(self.occupied[w + 1]) << 64;
        ((pair >> s) & 0x1f) as u32
    }

    /// Calls `f` with each non-empty forward column (of
    /// [`super::FORWARD`]) of column `col`.
    #[inline(always)]
    fn each_forward(&self, col: usize, mut f: impl FnMut(&Column)) {
        // The margins keep every index within 1..columns. Rows dx = 1, 2
        // hold five columns each (dy = -2..=2), row dx = 0 the two above.
        for (base, mut bits) in [
            (col + 1, self.five(col + 1) & 0b11),
            (col + self.h - 2, self.five(col + self.h - 2)),
            (col + 2 * self.h - 2, self.five(col + 2 * self.h - 2)),
        ] {
            while bits != 0 {
                f(&self.table[base + bits.trailing_zeros() as usize]);
                bits &= bits - 1;
            }
        }
    }

    /// Joins every pair of neighbouring cells that hold two points within
    /// the tolerance, for grids at most [`MASK_HEIGHTS`] high: a cell's
    /// five-high window in a neighbour column is a shift of that column's
    /// height mask, so the candidate pairs are listed without a
    /// data-dependent branch, then filtered without one.
    pub(super) fn unite_masks(
        &self,
        cells: &Cells,
        parent: &mut Vec<u32>,
        pairs: &mut Vec<(u32, u32)>,
        tol2: f32,
    ) {
        let n = cells.len();
        parent.clear();
        parent.extend(0..n as u32);
        pairs.resize(PAIRS, (0, 0));
        let Some(pairs) = pairs.first_chunk_mut::<PAIRS>() else {
            return;
        };
        let slot = |i: usize| i & (PAIRS - 1);
        let mut c0 = 0;
        while c0 < n {
            let col = cells.col[c0] as usize;
            let here = self.table[col];
            // The forward columns' first cells and heights, shifted up two
            // so that the window of height z starts at bit z.
            let mut fw = [(0u32, 0u64); 12];
            let mut k = 0;
            // A forward column none of whose cells is within two heights
            // of one here gives no candidate: it is skipped as a whole
            // (a quarter of the rotation's column pairs, most of a sparse
            // cloud's), instead of writing a window's slots per cell.
            let h2 = here.heights << 2;
            let reach = h2 | h2 << 1 | h2 << 2 | h2 >> 1 | h2 >> 2;
            self.each_forward(col, |c| {
                let m2 = c.heights << 2;
                fw[k] = (c.first, m2);
                k += usize::from(m2 & reach != 0);
            });
            // A slot is written for every window position; only those with
            // a cell advance `len`.
            let mut len = 0;
            for a in c0..here.end as usize {
                let za = cells.z[a] as u32;
                let a32 = a as u32;
                // The same column: the cells one and two up, when present.
                let up = (here.heights >> za >> 1) & 0b11;
                pairs[slot(len)] = (a32, a32 + 1);
                len += (up & 1) as usize;
                pairs[slot(len)] = (a32, a32 + 1 + (up & 1) as u32);
                len += (up >> 1) as usize;
                for &(first, m2) in &fw[..k] {
                    let window = (m2 >> za) & 0x1f;
                    // Cells are in height order: those below the window
                    // come first.
                    let mut b = first + (m2 & ((1u64 << za) - 1)).count_ones();
                    for bit in 0..5 {
                        let present = ((window >> bit) & 1) as u32;
                        pairs[slot(len)] = (a32, b);
                        len += present as usize;
                        b += present;
                    }
                }
            }
            // Most candidates are already joined or too far apart, and
            // which is unpredictable: both tests run for every pair, without
            // a branch, and only the survivors go on.
            let mut kept = 0;
            for i in 0..len {
                let (a, b) = pairs[slot(i)];
                let (a, b) = (a as usize, b as usize);
                let live = parent[a] != parent[b];
                let close = box_gap(&cells.bbox[a], &cells.bbox[b]) <= tol2;
                pairs[slot(kept)] = pairs[slot(i)];
                kept += (live & close) as usize;
            }
            for &(a, b) in &pairs[..kept] {
                join(cells, parent, tol2, a as usize, b as usize);
            }
            c0 = here.end as usize;
        }
    }
}

impl Grid for Dense<'_> {
    #[inline]
    fn forward(&self, cells: &Cells, cell: usize, out: &mut [(u32, u32); 12]) -> usize {
        let mut n = 0;
        self.each_forward(cells.col[cell] as usize, |c| {
            out[n] = (c.first, c.end);
            n += 1;
        });
        n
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
