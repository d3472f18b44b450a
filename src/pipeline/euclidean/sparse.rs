//! The sparse grid, for clouds too spread out for a dense column table
//! (hundreds of kilometres): cell keys are sorted, and columns are found
//! in a hash map.

use rustc_hash::FxHashMap;

use super::{Cells, Clusterer, FORWARD, Grid};

impl Clusterer {
    /// Bins valid points into cells by sorting their cell keys: for clouds
    /// too spread out for a dense column table.
    pub(super) fn bin_sparse(
        &mut self,
        pts: &[[f32; 3]],
        inv: f64,
        valid: impl Fn(&[f32; 3]) -> bool,
    ) {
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
}

/// The sparse path's columns: a hash map from (x, y) to the cell range.
pub(super) struct Sparse<'a> {
    pub columns: &'a FxHashMap<[i64; 2], (u32, u32)>,
    pub xy: &'a [[i64; 2]],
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
