//! Where a submap layer's marked tiles fall on the global grid's rows
//! ([`Mask`]): the placing samples only there.

use std::ops::Range;

use super::super::MapSubmap;
use super::super::grid::LayerCells;
use super::super::stitch::Frame;
use super::super::tiles::TILE;

/// Per group of [`GROUP`] of a placer's global rows (from its first),
/// the blocks of [`BLOCK`] columns (from its box's first) on which a
/// sample may fall on one of the layer's marked tiles, one bit a block: a
/// superset, each tile's turned square rounded out to whole blocks and
/// groups, with a cell more on every side for the samples' rounding. The
/// other samples read cells never observed, which add nothing: skipping
/// them leaves every sum as it was, bit for bit. Finer was slower on
/// the bench's clear warehouse mission (2026-12-25): each tile's exact
/// turned square, row by row, one bit a column, sampled 27 % fewer cells
/// but took 137–146 ms against 117–120 ms (the masks' building doubled,
/// the runs grew by 70 %); the same at 8 columns a bit, 13 % fewer
/// samples and 5 % slower.
#[derive(Debug, Clone)]
pub(super) struct Mask {
    /// Words a group.
    words: usize,
    bits: Vec<u64>,
}

/// Global rows a [`Mask`] group.
pub(super) const GROUP: usize = 2;

/// Global columns a [`Mask`] block.
const BLOCK: usize = 8;

impl Mask {
    /// Where the marked tiles of `layers`, layers of `sm` placed in one
    /// pass, fall on `frame`'s rows `rows` and columns `[c0, c1)`: the
    /// union of theirs (a sample off one layer's tiles but on another's
    /// reads a cell the first never observed, which adds nothing);
    /// `None` if one does not keep them (its observations were not all
    /// announced).
    pub(super) fn new(
        sm: &MapSubmap,
        layers: &[&LayerCells],
        frame: &Frame,
        rows: &Range<usize>,
        c0: usize,
        c1: usize,
    ) -> Option<Mask> {
        let keep = |l: &&LayerCells| l.bounds.is_some() && !l.tiles.all();
        if !layers.iter().all(keep) || layers.is_empty() || c1 <= c0 || rows.is_empty() {
            return None;
        }
        let words = (c1 - c0).div_ceil(BLOCK).div_ceil(64);
        let groups = rows.len().div_ceil(GROUP);
        let mut bits = vec![0u64; groups * words];
        let (s, c) = sm.pose.yaw.sin_cos();
        let (gcell, cell) = (sm.grid.cell_m(), frame.cell_m);
        let half = f64::from(TILE) / 2.0;
        // A tile's turned square lies within `h` global cells of its
        // centre along either axis; one more for the samples' rounding.
        let h = half * gcell / cell * (c.abs() + s.abs()) + 1.0;
        // The global cell (u, v) of a tile's centre, affine in the tile's
        // index.
        let to_u = |x: f64, y: f64| (sm.pose.x + c * x - s * y - frame.origin[0]) / cell - 0.5;
        let to_v = |x: f64, y: f64| (sm.pose.y + s * x + c * y - frame.origin[1]) / cell - 0.5;
        let side = f64::from(TILE) * gcell;
        let (u0, v0) = (
            to_u(half * gcell, half * gcell),
            to_v(half * gcell, half * gcell),
        );
        let (ux, vx) = (c * side / cell, s * side / cell);
        let (uy, vy) = (-s * side / cell, c * side / cell);
        let (cmax, rmax) = ((c1 - c0 - 1) as i64, (rows.len() - 1) as i64);
        let (fc, fr) = (c0 as f64, rows.start as f64);
        let mut mark = |t: [i32; 2]| {
            let (tx, ty) = (f64::from(t[0]), f64::from(t[1]));
            let u = u0 + tx * ux + ty * uy - fc;
            let v = v0 + tx * vx + ty * vy - fr;
            // The global cells whose centres lie within h of (u, v), from
            // the box's first column and the placer's first row; the
            // conversions truncate, which only widens the span (a superset
            // is all a mask needs), and need no libm call.
            let (ca, cb) = (((u - h) as i64).max(0), ((u + h) as i64).min(cmax));
            let (ra, rb) = (((v - h) as i64).max(0), ((v + h) as i64).min(rmax));
            if ca > cb || ra > rb {
                return;
            }
            let (ba, bb) = (ca as usize / BLOCK, cb as usize / BLOCK);
            let groups = ra as usize / GROUP..=rb as usize / GROUP;
            let (ka, kb) = (ba / 64, bb / 64);
            if ka == kb {
                // Nearly always: the tile's blocks in one word of each
                // group, one OR a group.
                let m = (u64::MAX >> (63 - bb % 64 + ba % 64)) << (ba % 64);
                for g in groups {
                    if let Some(w) = bits.get_mut(g * words + ka) {
                        *w |= m;
                    }
                }
            } else {
                for g in groups {
                    if let Some(row) = bits.get_mut(g * words..(g + 1) * words) {
                        set_bits(row, ba, bb);
                    }
                }
            }
        };
        for l in layers {
            l.tiles.each(&mut mark);
        }
        Some(Mask { words, bits })
    }

    /// Calls `f(from, to)` for every run of blocks of group `g`, as
    /// columns from the box's first, left to right.
    #[inline]
    pub(super) fn runs(&self, g: usize, mut f: impl FnMut(usize, usize)) {
        let Some(row) = self.bits.get(g * self.words..(g + 1) * self.words) else {
            return;
        };
        let n = row.len() * 64;
        let mut b = 0;
        while let Some(a) = next_bit(row, b, true) {
            let e = next_bit(row, a, false).unwrap_or(n);
            f(a * BLOCK, e * BLOCK);
            b = e;
        }
    }
}

/// Sets the bits `a` to `b` (inclusive) of the bit string `row`.
#[inline]
fn set_bits(row: &mut [u64], a: usize, b: usize) {
    for k in a / 64..=b / 64 {
        let lo = if k == a / 64 { a % 64 } else { 0 };
        let hi = if k == b / 64 { b % 64 } else { 63 };
        if let Some(w) = row.get_mut(k) {
            *w |= (u64::MAX >> (63 - hi + lo)) << lo;
        }
    }
}

/// The first bit from `from` of the bit string `row` that is `set`.
#[inline]
fn next_bit(row: &[u64], from: usize, set: bool) -> Option<usize> {
    let flip = if set { 0 } else { u64::MAX };
    let mut k = from / 64;
    let mut w = (row.get(k)? ^ flip) & (u64::MAX << (from % 64));
    loop {
        if w != 0 {
            return Some(k * 64 + w.trailing_zeros() as usize);
        }
        k += 1;
        w = row.get(k)? ^ flip;
    }
}
