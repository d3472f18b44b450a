//! Which global cells a stitch's submaps may place samples on, per
//! layer: what a whole re-stitch in a kept frame resets and finishes.

use std::ops::Range;

use super::place::{layer_part, splats};
use super::stitch::{Frame, Stitched, global_box, rect_corners};
use super::{LayerInfo, MapSubmap};

/// Per layer and global row, the blocks of columns a stitch's submaps
/// may place samples on (a superset: the rows of the rotated rectangle
/// each layer reads, rounded out to whole blocks; for readings at points
/// the blocks of the cells they are placed on), one bit a block: a
/// route that winds leaves most of a row's width between its submaps
/// uncovered, which one span a row would cover.
#[derive(Debug, Clone, Default)]
pub(super) struct Covered {
    /// Columns a block (a bit): the row's width over 64, at least 16.
    block: usize,
    rows: Vec<Vec<u64>>,
}

impl Covered {
    /// Nothing covered, for the layers of `out`.
    pub(super) fn new(out: &Stitched) -> Covered {
        Covered {
            block: out.width.div_ceil(64).max(16),
            rows: vec![vec![0; out.height]; out.layers.len()],
        }
    }

    /// Adds what submap `sm` covers of `out`, whose layers are `layers`.
    pub(super) fn add(&mut self, sm: &MapSubmap, layers: &[LayerInfo], out: &Stitched) {
        let b = global_box(sm, out);
        let frame = Frame::of(out);
        let block = self.block.max(1);
        // The layers observed along the rays mostly read the same part of
        // the grid: its rows' blocks are found once.
        let mut parts: Vec<(Part, Vec<(usize, u64)>)> = Vec::new();
        let mut splat = Vec::new();
        let layers = sm.grid.layers.iter().zip(layers).zip(&mut self.rows);
        for ((l, info), rows) in layers {
            if l.observed == 0 || rows.is_empty() {
                continue;
            }
            if info.points {
                splat.clear();
                splats(sm, l, &frame, &mut splat);
                for s in &splat {
                    let [r, c] = s.at;
                    if let Some(m) = rows.get_mut(r) {
                        *m |= 1 << (c / block).min(63);
                    }
                }
                continue;
            }
            let Some(part) = layer_part(sm, l) else {
                continue;
            };
            let masks = match parts.iter().position(|(p, _)| *p == part) {
                Some(i) => &parts[i].1,
                None => {
                    parts.push((part, blocks(sm, part, &frame, b, block, rows.len())));
                    &parts[parts.len() - 1].1
                }
            };
            for &(r, m) in masks {
                rows[r] |= m;
            }
        }
    }

    /// Covers also what `other` covers (same layers and frame, or
    /// nothing).
    pub(super) fn hull(&mut self, other: &Covered) {
        for (a, b) in self.rows.iter_mut().zip(&other.rows) {
            for (a, b) in a.iter_mut().zip(b) {
                *a |= *b;
            }
        }
    }

    /// Cells covered in the layer that covers most.
    pub(super) fn cells(&self) -> usize {
        self.rows
            .iter()
            .map(|rows| rows.iter().map(|m| m.count_ones() as usize).sum::<usize>())
            .max()
            .unwrap_or(0)
            * self.block
    }

    /// Calls `f(columns)` for every run of covered blocks of layer `k`'s
    /// row `r`, left to right, in a grid `width` cells wide.
    pub(super) fn spans(&self, k: usize, r: usize, width: usize, mut f: impl FnMut(Range<usize>)) {
        let block = self.block;
        let mut m = self
            .rows
            .get(k)
            .and_then(|rows| rows.get(r))
            .copied()
            .unwrap_or(0);
        while m != 0 {
            let first = m.trailing_zeros() as usize;
            let run = (m >> first).trailing_ones() as usize;
            m &= !((u64::MAX >> (64 - run)) << first);
            let (from, to) = (first * block, ((first + run) * block).min(width));
            if from < to {
                f(from..to);
            }
        }
    }
}

/// A part of a submap's grid: its lowest and highest cell indices.
type Part = ([i32; 2], [i32; 2]);

/// Per global row of `frame` (below `height`, within the submap's box
/// `b`), the blocks of `block` columns the part `lo`–`hi` of `sm`'s grid
/// covers, with a column more on each side for the rounding of the
/// samples' positions.
fn blocks(
    sm: &MapSubmap,
    (lo, hi): Part,
    frame: &Frame,
    b: [usize; 4],
    block: usize,
    height: usize,
) -> Vec<(usize, u64)> {
    let quad = rect_corners(sm, lo, hi);
    let ylo = quad.iter().map(|p| p[1]).fold(f64::INFINITY, f64::min);
    let yhi = quad.iter().map(|p| p[1]).fold(f64::NEG_INFINITY, f64::max);
    let rlo = ((ylo - frame.origin[1]) / frame.cell_m).floor().max(0.0) as usize;
    let rhi = ((yhi - frame.origin[1]) / frame.cell_m).ceil().max(0.0) as usize;
    let mut out = Vec::new();
    for r in rlo.max(b[1])..rhi.min(b[3]).min(height) {
        let y = frame.origin[1] + r as f64 * frame.cell_m;
        let Some((x0, x1)) = band(&quad, y, y + frame.cell_m) else {
            continue;
        };
        let from = ((x0 - frame.origin[0]) / frame.cell_m).floor() - 1.0;
        let to = ((x1 - frame.origin[0]) / frame.cell_m).ceil() + 1.0;
        let from = (from.max(0.0) as usize).max(b[0]);
        let to = (to.max(0.0) as usize).min(b[2]);
        if from < to {
            let (first, last) = (from / block, ((to - 1) / block).min(63));
            out.push((r, (u64::MAX >> (63 - last + first)) << first));
        }
    }
    out
}

/// The x extent of convex quadrilateral `quad` (in [`rect_corners`]'
/// order) between the lines y = `y0` and y = `y1`, if it reaches them.
fn band(quad: &[[f64; 2]; 4], y0: f64, y1: f64) -> Option<(f64, f64)> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for (a, b) in [(0, 1), (1, 3), (3, 2), (2, 0)] {
        let (p, q) = (quad[a], quad[b]);
        if p[1].max(q[1]) < y0 || p[1].min(q[1]) > y1 {
            continue;
        }
        let dy = q[1] - p[1];
        let (t0, t1) = if dy.abs() < 1e-12 {
            (0.0, 1.0)
        } else {
            let (a, b) = ((y0 - p[1]) / dy, (y1 - p[1]) / dy);
            (a.min(b).clamp(0.0, 1.0), a.max(b).clamp(0.0, 1.0))
        };
        for t in [t0, t1] {
            let x = p[0] + t * (q[0] - p[0]);
            lo = lo.min(x);
            hi = hi.max(x);
        }
    }
    (lo <= hi).then_some((lo, hi))
}
