//! Which tiles of 8 × 8 cells of a submap layer may hold an observation,
//! one bit a tile, kept as the layer is observed. Beyond the deliverable:
//! stitching places only the samples that fall on marked tiles. A layer's
//! bounds are a rectangle. A clear building's rays fill most of a
//! submap's rectangle while observing a third of it, and the walls
//! (temperature, hotspots) a sixth. Sampling the whole rectangle spent
//! most of a stitch on cells that add nothing.

/// log2 of a tile's side, cells.
pub const TILE_SHIFT: u32 = 3;

/// A tile's side, cells.
pub const TILE: i32 = 1 << TILE_SHIFT;

/// The marked tiles of a layer over a grid's tiles. A tile is named by
/// its index (x, y): the cells (x, y) × 8 to (x, y) × 8 + 7 (cell indices
/// as [`super::grid::Grid::include`]'s).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Tiles {
    /// The index of the first tile (bit 0).
    min: [i32; 2],
    /// Tiles along x and y.
    size: [usize; 2],
    /// Words a row of tiles.
    stride: usize,
    /// Row by row, one bit a tile, each row from a word's first bit (so
    /// a tile's index needs no division).
    bits: Vec<u64>,
    /// A cell off the tiles was marked: any tile may hold an observation.
    all: bool,
}

impl Tiles {
    /// Spans the tiles of the cells `lo` to `hi` (inclusive) instead,
    /// keeping the marks of `self`: one that falls off the new tiles
    /// marks them all ([`Tiles::all`]), as a cell off them would.
    pub fn regrid(&mut self, lo: [i32; 2], hi: [i32; 2]) {
        let min = lo.map(|v| v >> TILE_SHIFT);
        let max = hi.map(|v| v >> TILE_SHIFT);
        let size = [
            (max[0] - min[0] + 1).max(0) as usize,
            (max[1] - min[1] + 1).max(0) as usize,
        ];
        let stride = size[0].div_ceil(64);
        let mut next = Tiles {
            min,
            size,
            stride,
            bits: vec![0; stride * size[1]],
            all: self.all,
        };
        self.each(|t| next.mark_tile(t));
        *self = next;
    }

    /// Marks the tile of cell `c`.
    #[inline]
    pub fn mark(&mut self, c: [i32; 2]) {
        self.mark_tile([c[0] >> TILE_SHIFT, c[1] >> TILE_SHIFT]);
    }

    /// Marks every tile holding a cell from `lo` to `hi` (inclusive).
    pub fn mark_box(&mut self, lo: [i32; 2], hi: [i32; 2]) {
        for y in lo[1] >> TILE_SHIFT..=hi[1] >> TILE_SHIFT {
            for x in lo[0] >> TILE_SHIFT..=hi[0] >> TILE_SHIFT {
                self.mark_tile([x, y]);
            }
        }
    }

    /// Marks tile `t` (off the tiles: every tile, [`Tiles::all`]).
    #[inline]
    fn mark_tile(&mut self, t: [i32; 2]) {
        let Some((i, bit)) = self.bit(t) else {
            self.all = true;
            return;
        };
        if let Some(w) = self.bits.get_mut(i) {
            *w |= bit;
        }
    }

    /// The word and the bit in it of tile `t`; `None` off the tiles.
    #[inline]
    fn bit(&self, t: [i32; 2]) -> Option<(usize, u64)> {
        let (x, y) = (
            t[0].wrapping_sub(self.min[0]),
            t[1].wrapping_sub(self.min[1]),
        );
        if x < 0 || y < 0 || x as usize >= self.size[0] || y as usize >= self.size[1] {
            return None;
        }
        let (x, y) = (x as usize, y as usize);
        Some((y * self.stride + x / 64, 1 << (x % 64)))
    }

    /// Whether any tile may hold an observation (a cell off the tiles was
    /// marked): then the marks say nothing.
    pub fn all(&self) -> bool {
        self.all
    }

    /// Calls `f(tile index)` for every marked tile, row by row.
    pub fn each(&self, mut f: impl FnMut([i32; 2])) {
        let stride = self.stride.max(1);
        for (y, row) in self.bits.chunks(stride).enumerate() {
            for (k, &word) in row.iter().enumerate() {
                let mut m = word;
                while m != 0 {
                    let x = k * 64 + m.trailing_zeros() as usize;
                    m &= m - 1;
                    f([self.min[0] + x as i32, self.min[1] + y as i32]);
                }
            }
        }
    }

    /// Bytes held.
    pub fn bytes(&self) -> usize {
        self.bits.capacity() * 8
    }

    /// How many tiles are marked.
    pub fn count(&self) -> usize {
        self.bits.iter().map(|w| w.count_ones() as usize).sum()
    }

    /// Whether tile `t` is marked (or, [`Tiles::all`], may hold an
    /// observation).
    pub fn marked(&self, t: [i32; 2]) -> bool {
        self.all
            || self
                .bit(t)
                .is_some_and(|(i, bit)| self.bits.get(i).is_some_and(|w| w & bit != 0))
    }

    /// How many tiles `self` or `other` marks (both over the same grid's
    /// tiles).
    pub fn union_count(&self, other: &Tiles) -> usize {
        let mut both = 0;
        self.each(|t| both += usize::from(other.marked(t)));
        self.count() + other.count() - both
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn marked(t: &Tiles) -> Vec<[i32; 2]> {
        let mut v = Vec::new();
        t.each(|x| v.push(x));
        v
    }

    #[test]
    fn marks_name_their_tile_and_survive_a_regrid() {
        let mut t = Tiles::default();
        t.regrid([-20, -20], [19, 19]);
        t.mark([-1, -1]);
        t.mark([-8, -1]);
        t.mark([7, 0]);
        t.mark([8, 15]);
        t.mark([9, 14]);
        assert_eq!(marked(&t), vec![[-1, -1], [0, 0], [1, 1]]);
        assert!(!t.all());
        t.regrid([-100, -5], [300, 40]);
        assert_eq!(marked(&t), vec![[-1, -1], [0, 0], [1, 1]]);
        t.mark_box([30, 30], [33, 40]);
        assert_eq!(marked(&t).len(), 3 + 2 * 3);
        assert!(!t.all());
        // A cell off the tiles: the marks no longer say where.
        t.mark([1000, 0]);
        assert!(t.all());
        t.regrid([-100, -5], [3000, 40]);
        assert!(t.all(), "kept through a regrid");
        assert!(Tiles::default().bits.is_empty());
    }

    #[test]
    fn the_union_of_two_layers_tiles_counts_each_tile_once() {
        let (mut a, mut b) = (Tiles::default(), Tiles::default());
        a.regrid([-20, -20], [19, 19]);
        b.regrid([-40, 0], [19, 39]);
        a.mark_box([-16, -16], [7, 7]);
        b.mark_box([0, 0], [15, 15]);
        b.mark([-33, 30]);
        assert_eq!((a.count(), b.count()), (9, 5));
        assert!(a.marked([0, 0]) && b.marked([0, 0]) && !a.marked([1, 1]));
        assert!(!a.marked([-5, 0]) && !b.marked([100, 100]));
        assert_eq!(a.union_count(&b), 9 + 5 - 1);
        assert_eq!(b.union_count(&a), 13);
        a.mark([1000, 0]);
        assert!(a.marked([100, 100]), "all: any tile may be");
    }
}
