//! The cells of one submap: a grid in the submap's frame that grows to
//! hold what is observed (as Cartographer's probability grids do), with
//! every layer's value, observation count and last-observed time per
//! cell, so a stale value can be told from a fresh one.

use super::tiles::Tiles;

/// One cell of one layer: its value, observations and when last
/// observed, side by side, so that an update (a ray's every cell) or a
/// stitching sample (a submap read along a slant) touches one cache line,
/// not three.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cell {
    /// The value (the layer's unit; see [`super::Layer`]); meaningless
    /// where `count` is 0.
    pub value: f32,
    /// When last observed, seconds on the caller's clock; −∞ never.
    pub last_s: f32,
    /// Observations, saturating.
    pub count: u16,
}

impl Default for Cell {
    /// Never observed: value 0, count 0, before any time (stitching adds
    /// unobserved cells without a branch, see `stitch`).
    fn default() -> Cell {
        Cell {
            value: 0.0,
            last_s: f32::NEG_INFINITY,
            count: 0,
        }
    }
}

/// One layer's cells, in the grid's row-major order (row 0 at the lowest
/// y).
#[derive(Debug, Clone, Default)]
pub struct LayerCells {
    /// The cells.
    pub cells: Vec<Cell>,
    /// Cells with at least one observation (stitching skips a layer
    /// a submap never observed).
    pub observed: usize,
    /// The lowest and highest cell indices (x, y, as
    /// [`Grid::include`]'s) that may hold an observation, when every
    /// observation was announced with [`LayerCells::widen`]; `None`:
    /// anywhere in the grid. Stitching reads only this part: the Wi-Fi and
    /// gas layers hold a cell or two a scan, not the whole submap.
    pub bounds: Option<([i32; 2], [i32; 2])>,
    /// The cells (indices as [`Grid::include`]'s) in the order first
    /// observed, where every observation went through
    /// [`LayerCells::observe_listed`] (the layers of readings at points:
    /// a few cells a scan); stitching then places them without reading
    /// the grid.
    pub listed: Vec<[i32; 2]>,
    /// The tiles that may hold an observation, when every observation
    /// was announced: by [`LayerCells::widen`], or by
    /// [`LayerCells::widen_bounds`] and a [`Tiles::mark`] of each cell
    /// (the map's insertion does it). Stitching places only the samples on
    /// them where `bounds` is set.
    pub tiles: Tiles,
}

impl LayerCells {
    /// Announces that cells from `lo` to `hi` (inclusive) may be
    /// observed; only meaningful when every observation is announced
    /// (the map's insertion does it), else leave `bounds` `None`.
    #[inline]
    pub fn widen(&mut self, lo: [i32; 2], hi: [i32; 2]) {
        self.widen_bounds(lo, hi);
        self.tiles.mark_box(lo, hi);
    }

    /// [`LayerCells::widen`]'s bounds only, for a caller that marks the
    /// tiles of the cells it observes itself ([`Tiles::mark`]): a ray's
    /// box holds many more tiles than the ray crosses.
    #[inline]
    pub fn widen_bounds(&mut self, lo: [i32; 2], hi: [i32; 2]) {
        self.bounds = Some(union(self.bounds, lo, hi));
    }

    /// Counts one observation of cell `i` at `t`; its value is the
    /// caller's to set.
    #[inline]
    pub fn observe(&mut self, i: usize, t: f32) -> u16 {
        let Some(c) = self.cells.get_mut(i) else {
            return 0;
        };
        self.observed += usize::from(c.count == 0);
        c.count = c.count.saturating_add(1);
        c.last_s = t;
        c.count
    }

    /// [`LayerCells::observe`] of cell `i`, at cell index `at`, listing
    /// it when first observed ([`LayerCells::listed`]).
    #[inline]
    pub fn observe_listed(&mut self, i: usize, at: [i32; 2], t: f32) -> u16 {
        let n = self.observe(i, t);
        if n == 1 {
            self.listed.push(at);
        }
        n
    }
}

/// The smallest box (lowest, highest cell indices) holding `b` and the
/// cells from `lo` to `hi`.
#[inline]
fn union(b: Option<([i32; 2], [i32; 2])>, lo: [i32; 2], hi: [i32; 2]) -> ([i32; 2], [i32; 2]) {
    match b {
        None => (lo, hi),
        Some((a, b)) => (
            [a[0].min(lo[0]), a[1].min(lo[1])],
            [b[0].max(hi[0]), b[1].max(hi[1])],
        ),
    }
}

/// A growable grid of `layers` layers, cells of `cell_m`.
#[derive(Debug, Clone)]
pub struct Grid {
    cell_m: f64,
    /// The cell index (x, y) of cell (0, 0).
    min: [i32; 2],
    size: [usize; 2],
    /// The cells asked for so far (lowest, highest), without the growth
    /// margin: what the stitched map needs to cover.
    used: Option<([i32; 2], [i32; 2])>,
    /// Per layer.
    pub layers: Vec<LayerCells>,
    /// Per cell, the last scan whose smoke beams crossed it
    /// ([`super::HazardMap::insert`]): a scan's smoke counts once a cell.
    pub(super) smoke_scan: Vec<u32>,
}

/// Cells added on each side when the grid grows, so that a robot moving
/// along one edge does not reallocate every scan.
const GROW_CELLS: i32 = 32;

impl Grid {
    /// An empty grid of `layers` layers.
    pub fn new(cell_m: f64, layers: usize) -> Grid {
        Grid {
            cell_m,
            min: [0, 0],
            size: [0, 0],
            used: None,
            layers: vec![LayerCells::default(); layers],
            smoke_scan: Vec::new(),
        }
    }

    /// The cell side, metres.
    pub fn cell_m(&self) -> f64 {
        self.cell_m
    }

    /// Width and height in cells.
    pub fn size(&self) -> [usize; 2] {
        self.size
    }

    /// The cell index of cell (0, 0): its lower-left corner is
    /// `min × cell_m` in the submap frame.
    pub fn min(&self) -> [i32; 2] {
        self.min
    }

    /// The cell index holding `p` (submap frame, metres).
    #[inline]
    pub fn cell_of(&self, p: [f64; 2]) -> [i32; 2] {
        [
            (p[0] / self.cell_m).floor() as i32,
            (p[1] / self.cell_m).floor() as i32,
        ]
    }

    /// The storage index of cell `c`, if the grid holds it.
    #[inline]
    pub fn index(&self, c: [i32; 2]) -> Option<usize> {
        let x = c[0].checked_sub(self.min[0])?;
        let y = c[1].checked_sub(self.min[1])?;
        if x < 0 || y < 0 || x as usize >= self.size[0] || y as usize >= self.size[1] {
            return None;
        }
        Some(y as usize * self.size[0] + x as usize)
    }

    /// The lowest and highest cell indices asked for by
    /// [`Grid::include`], if any.
    pub fn used(&self) -> Option<([i32; 2], [i32; 2])> {
        self.used
    }

    /// Grows the grid (keeping every value) so it holds the cells from
    /// `lo` to `hi` inclusive.
    pub fn include(&mut self, lo: [i32; 2], hi: [i32; 2]) {
        self.used = Some(union(self.used, lo, hi));
        let empty = self.size[0] == 0;
        let max = [
            self.min[0] + self.size[0] as i32 - 1,
            self.min[1] + self.size[1] as i32 - 1,
        ];
        if !empty
            && lo[0] >= self.min[0]
            && lo[1] >= self.min[1]
            && hi[0] <= max[0]
            && hi[1] <= max[1]
        {
            return;
        }
        let (nmin, nmax) = if empty {
            (
                [lo[0] - GROW_CELLS, lo[1] - GROW_CELLS],
                [hi[0] + GROW_CELLS, hi[1] + GROW_CELLS],
            )
        } else {
            let grow = |v: i32, edge: i32, below: bool| {
                if below && v < edge {
                    v - GROW_CELLS
                } else if !below && v > edge {
                    v + GROW_CELLS
                } else {
                    edge
                }
            };
            (
                [
                    grow(lo[0], self.min[0], true),
                    grow(lo[1], self.min[1], true),
                ],
                [grow(hi[0], max[0], false), grow(hi[1], max[1], false)],
            )
        };
        let nsize = [
            (nmax[0] - nmin[0] + 1) as usize,
            (nmax[1] - nmin[1] + 1) as usize,
        ];
        let (ox, oy) = (
            (self.min[0] - nmin[0]) as usize,
            (self.min[1] - nmin[1]) as usize,
        );
        let mut marks = vec![0u32; nsize[0] * nsize[1]];
        for row in 0..self.size[1] {
            let src = row * self.size[0]..(row + 1) * self.size[0];
            let dst = (row + oy) * nsize[0] + ox;
            if let Some(from) = self.smoke_scan.get(src) {
                marks[dst..dst + self.size[0]].copy_from_slice(from);
            }
        }
        self.smoke_scan = marks;
        for l in &mut self.layers {
            let mut cells = vec![Cell::default(); nsize[0] * nsize[1]];
            for row in 0..self.size[1] {
                let src = row * self.size[0]..(row + 1) * self.size[0];
                let dst = (row + oy) * nsize[0] + ox;
                if let Some(from) = l.cells.get(src) {
                    cells[dst..dst + self.size[0]].copy_from_slice(from);
                }
            }
            l.cells = cells;
            l.tiles.regrid(nmin, nmax);
        }
        self.min = nmin;
        self.size = nsize;
    }

    /// Bytes held.
    pub fn bytes(&self) -> usize {
        self.layers
            .iter()
            .map(|l| l.cells.capacity() * std::mem::size_of::<Cell>() + l.tiles.bytes())
            .sum::<usize>()
            + self.smoke_scan.capacity() * 4
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn growing_keeps_every_value_in_its_cell() {
        let mut g = Grid::new(0.1, 2);
        g.include([0, 0], [3, 3]);
        let i = g.index([2, 3]).expect("held");
        g.layers[1].cells[i].value = 7.0;
        g.layers[1].observe(i, 2.0);
        // Beyond the margin on both sides.
        g.include([-100, -5], [200, 90]);
        let j = g.index([2, 3]).expect("held");
        let c = g.layers[1].cells[j];
        assert_eq!((c.value, c.count, c.last_s), (7.0, 1, 2.0));
        assert_eq!(
            g.layers[1]
                .cells
                .iter()
                .map(|c| c.count as u32)
                .sum::<u32>(),
            1
        );
        assert!(
            g.layers[1]
                .cells
                .iter()
                .filter(|c| c.count == 0)
                .all(|c| *c == Cell::default())
        );
        assert!(g.index([-100, -5]).is_some() && g.index([200, 90]).is_some());
        assert!(g.index([-200, 0]).is_none());
        assert_eq!(g.cell_of([-0.05, 0.25]), [-1, 2]);
    }
}
