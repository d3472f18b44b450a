//! The global map of each layer: the submaps placed at their current
//! graph poses and fused (deliverable section 3.2: submaps "linked by
//! SLAM transforms" and stitched into one map). Always from the submaps,
//! never from an earlier stitched grid, so a loop closure that moves the
//! submaps moves their cells with them.

use std::ops::Range;

use super::grid::{Cell, Grid, LayerCells};
use super::{Fuse, LayerInfo, MapSubmap};

/// A stitched layer: per cell of the global grid, row-major, row 0 at
/// the lowest y.
#[derive(Debug, Clone, Default)]
pub struct StitchedLayer {
    /// Its name (`occupancy`, `temperature`, ...).
    pub name: String,
    /// Its unit as exported.
    pub unit: String,
    /// The value in `unit`; NaN where no submap observed the cell.
    pub value: Vec<f32>,
    /// Observations, summed over submaps; empty when no submap observed
    /// the layer at all, and in a copy of the values only
    /// ([`Stitched::cropped_values`]).
    pub count: Vec<u32>,
    /// When last observed (the latest over submaps), seconds; NaN where
    /// never; empty with `count`.
    pub last_s: Vec<f32>,
}

/// The global map.
#[derive(Debug, Clone, Default)]
pub struct Stitched {
    /// Cell side, metres.
    pub cell_m: f64,
    /// The lower-left corner of cell (0, 0), map frame, metres.
    pub origin: [f64; 2],
    /// Cells along x.
    pub width: usize,
    /// Cells along y.
    pub height: usize,
    /// One per layer, in the map's layer order.
    pub layers: Vec<StitchedLayer>,
}

impl Stitched {
    /// The layer called `name`.
    pub fn layer(&self, name: &str) -> Option<&StitchedLayer> {
        self.layers.iter().find(|l| l.name == name)
    }

    /// The smallest part of the grid holding every observed cell (of any
    /// layer), as a map of its own: the stitched grid covers the
    /// submaps' rotated rectangles, whose corners nobody observed.
    pub fn cropped(&self) -> Stitched {
        self.crop(true)
    }

    /// [`Stitched::cropped`] with the values only (no counts, no times):
    /// what the daemon hands its other tasks, which read nothing else, at
    /// a third of the copying (a long mission's map is hundreds of
    /// megabytes).
    pub fn cropped_values(&self) -> Stitched {
        self.crop(false)
    }

    fn crop(&self, with_counts: bool) -> Stitched {
        let (mut lo, mut hi) = ([usize::MAX; 2], [0usize; 2]);
        let w = self.width.max(1);
        for l in &self.layers {
            // Row by row, each row's first and last observed cell: the
            // test of a block of cells has no branch (it vectorises), and
            // a cell's column needs no division (the scan was most of a
            // long mission's copy).
            for (r, row) in l.value.chunks(w).enumerate() {
                let Some(a) = first_observed(row) else {
                    continue;
                };
                let b = last_observed(row).unwrap_or(a);
                lo = [lo[0].min(a), lo[1].min(r)];
                hi = [hi[0].max(b), hi[1].max(r)];
            }
        }
        if lo[0] > hi[0] {
            return self.clone();
        }
        let (w, h) = (hi[0] - lo[0] + 1, hi[1] - lo[1] + 1);
        let width = self.width;
        // Row by row into room made once (collecting a flattened iterator
        // grew the vector as it went: most of a long mission's copy).
        fn rows<T: Copy>(
            v: &[T],
            width: usize,
            lo: [usize; 2],
            hi: [usize; 2],
            w: usize,
        ) -> Vec<T> {
            let mut out = Vec::with_capacity(w * (hi[1] + 1 - lo[1]));
            for r in lo[1]..=hi[1] {
                out.extend_from_slice(&v[r * width + lo[0]..r * width + lo[0] + w]);
            }
            out
        }
        Stitched {
            cell_m: self.cell_m,
            origin: [
                self.origin[0] + lo[0] as f64 * self.cell_m,
                self.origin[1] + lo[1] as f64 * self.cell_m,
            ],
            width: w,
            height: h,
            layers: self
                .layers
                .iter()
                .map(|l| StitchedLayer {
                    name: l.name.clone(),
                    unit: l.unit.clone(),
                    value: rows(&l.value, width, lo, hi, w),
                    count: if l.count.is_empty() || !with_counts {
                        Vec::new()
                    } else {
                        rows(&l.count, width, lo, hi, w)
                    },
                    last_s: if l.last_s.is_empty() || !with_counts {
                        Vec::new()
                    } else {
                        rows(&l.last_s, width, lo, hi, w)
                    },
                })
                .collect(),
        }
    }

    /// The cell (column, row) holding map point `p`, if on the grid.
    pub fn cell_at(&self, p: [f64; 2]) -> Option<(usize, usize)> {
        let c = ((p[0] - self.origin[0]) / self.cell_m).floor();
        let r = ((p[1] - self.origin[1]) / self.cell_m).floor();
        (c >= 0.0 && r >= 0.0 && (c as usize) < self.width && (r as usize) < self.height)
            .then_some((c as usize, r as usize))
    }
}

/// Cells tested at once when looking for an observed (non-NaN) one.
const BLOCK: usize = 16;

/// Whether a block holds a non-NaN cell (no branch: it vectorises).
fn any_observed(b: &[f32]) -> bool {
    b.iter().fold(false, |a, v| a | !v.is_nan())
}

/// The first non-NaN cell of `row`.
fn first_observed(row: &[f32]) -> Option<usize> {
    let k = row.chunks(BLOCK).position(any_observed)?;
    let from = k * BLOCK;
    row[from..]
        .iter()
        .position(|v| !v.is_nan())
        .map(|i| from + i)
}

/// The last non-NaN cell of `row`.
fn last_observed(row: &[f32]) -> Option<usize> {
    let k = row.rchunks(BLOCK).position(any_observed)?;
    let to = row.len() - k * BLOCK;
    row[..to].iter().rposition(|v| !v.is_nan())
}

/// The four corners of the used part of a submap's grid in the map frame.
fn corners(sm: &MapSubmap) -> [[f64; 2]; 4] {
    let (lo, hi) = sm.grid.used().unwrap_or(([0, 0], [-1, -1]));
    rect_corners(sm, lo, hi)
}

/// The four corners, map frame, of a submap's cells `lo` to `hi`
/// (inclusive cell indices).
fn rect_corners(sm: &MapSubmap, lo: [i32; 2], hi: [i32; 2]) -> [[f64; 2]; 4] {
    let cell = sm.grid.cell_m();
    let x0 = lo[0] as f64 * cell;
    let y0 = lo[1] as f64 * cell;
    let x1 = (hi[0] + 1) as f64 * cell;
    let y1 = (hi[1] + 1) as f64 * cell;
    [[x0, y0], [x1, y0], [x0, y1], [x1, y1]].map(|p| sm.pose.apply(p))
}

/// Stitches `submaps` at cell `cell_m` into `out` (its buffers reused).
/// Occupancy and the hotspot layer sum their log-odds (independent
/// evidence); temperature takes the most recent observation (a fire scene
/// changes: an object that cooled must read cool, and the maximum would
/// keep a fire that is out); smoke, Wi-Fi and gas take the
/// observation-weighted mean.
pub fn stitch(submaps: &[MapSubmap], layers: &[LayerInfo], cell_m: f64, out: &mut Stitched) {
    stitch_in(submaps, layers, Frame::around(submaps, cell_m, 0), out);
}

/// [`stitch`] into the global grid `frame`, which must hold every
/// submap's used cells ([`Frame::holds`]; cells outside it are dropped):
/// a frame kept from one stitch to the next lets [`stitch_region`]
/// re-stitch only what changed.
pub fn stitch_in(submaps: &[MapSubmap], layers: &[LayerInfo], frame: Frame, out: &mut Stitched) {
    stitch_covered(submaps, layers, frame, out, &mut Covered::default(), false);
}

/// [`stitch_in`], also leaving in `covered` the cells the submaps may
/// have placed samples on. With `kept`, `out` is already a stitch in
/// `frame` with the same layers observed, whose placed cells lie within
/// `covered`: then only those cells and the ones covered now are reset
/// and finished, not the whole grid (the frame's margin, the corners of
/// rotated submaps and the readings' layers away from the route: on the
/// map bench's mission 29 % of the cells in the layers observed along
/// the rays, 62 % in the readings').
pub(super) fn stitch_covered(
    submaps: &[MapSubmap],
    layers: &[LayerInfo],
    frame: Frame,
    out: &mut Stitched,
    covered: &mut Covered,
    kept: bool,
) {
    let kept = kept && Frame::of(out) == frame && out.layers.len() == layers.len();
    if !kept {
        let n = frame.width * frame.height;
        out.cell_m = frame.cell_m;
        out.origin = frame.origin;
        out.width = frame.width;
        out.height = frame.height;
        out.layers.resize_with(layers.len(), StitchedLayer::default);
        for (k, (l, info)) in out.layers.iter_mut().zip(layers).enumerate() {
            l.name.clone_from(&info.name);
            l.unit.clone_from(&info.unit);
            l.value.clear();
            l.count.clear();
            l.last_s.clear();
            l.value.resize(n, f32::NAN);
            if observed(submaps, k) {
                // What [`finish`] leaves in an unobserved cell, so that
                // only the covered cells need resetting and finishing.
                l.count.resize(n, 0);
                l.last_s.resize(n, f32::NAN);
            }
        }
        *covered = Covered::default();
    }
    let mut now = Covered::new(out);
    for sm in submaps.iter().filter(|s| s.grid.size()[0] > 0) {
        now.add(sm, out);
    }
    let mut reset = now.clone();
    reset.hull(covered);
    reset.each(out, |_, l, span| {
        l.value[span.clone()].fill(0.0);
        l.count[span.clone()].fill(0);
        l.last_s[span].fill(f32::NEG_INFINITY);
    });
    // Submap by submap. Tiling the global grid (each tile's cells kept
    // in the cache while every submap over it is added) was measured
    // slower: 482 ms against 399 ms on the benchmark, 196 against 150 ms
    // with no rotation, as the submaps are then read in short runs; bands
    // of 8 to 64 whole rows were no faster either (268 ms unbanded, 284 to
    // 309 ms banded, with the prefetch below).
    for sm in submaps.iter().filter(|s| s.grid.size()[0] > 0) {
        let b = global_box(sm, out);
        place(sm, layers, out, b, b);
    }
    let fuse: Vec<Fuse> = layers.iter().map(|l| l.fuse).collect();
    reset.each(out, |k, l, span| finish_cells(fuse[k], l, span));
    *covered = now;
}

/// Per layer and global row, the blocks of columns a stitch's submaps
/// may place samples on (a superset: the rows of the rotated rectangle
/// each layer reads, rounded out to whole blocks), one bit a block: a
/// route that winds leaves most of a row's width between its submaps
/// uncovered, which one span a row would cover; empty for a layer with
/// no counts.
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
            rows: out
                .layers
                .iter()
                .map(|l| {
                    if l.count.is_empty() {
                        Vec::new()
                    } else {
                        vec![0; out.height]
                    }
                })
                .collect(),
        }
    }

    /// Adds what submap `sm` covers of `out`.
    pub(super) fn add(&mut self, sm: &MapSubmap, out: &Stitched) {
        let b = global_box(sm, out);
        let frame = Frame::of(out);
        let block = self.block.max(1);
        for (l, rows) in sm.grid.layers.iter().zip(&mut self.rows) {
            if l.observed == 0 || rows.is_empty() {
                continue;
            }
            let Some((lo, hi)) = layer_part(sm, l) else {
                continue;
            };
            let quad = rect_corners(sm, lo, hi);
            let ylo = quad.iter().map(|p| p[1]).fold(f64::INFINITY, f64::min);
            let yhi = quad.iter().map(|p| p[1]).fold(f64::NEG_INFINITY, f64::max);
            let rlo = ((ylo - frame.origin[1]) / frame.cell_m).floor().max(0.0) as usize;
            let rhi = ((yhi - frame.origin[1]) / frame.cell_m).ceil().max(0.0) as usize;
            for r in rlo.max(b[1])..rhi.min(b[3]).min(rows.len()) {
                let y = frame.origin[1] + r as f64 * frame.cell_m;
                let Some((x0, x1)) = band(&quad, y, y + frame.cell_m) else {
                    continue;
                };
                // A column more on each side for the rounding of the
                // samples' positions.
                let from = ((x0 - frame.origin[0]) / frame.cell_m).floor() - 1.0;
                let to = ((x1 - frame.origin[0]) / frame.cell_m).ceil() + 1.0;
                let from = (from.max(0.0) as usize).max(b[0]);
                let to = (to.max(0.0) as usize).min(b[2]);
                if from < to {
                    let (first, last) = (from / block, ((to - 1) / block).min(63));
                    rows[r] |= (u64::MAX >> (63 - last + first)) << first;
                }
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

    /// Calls `f(layer's index, layer, cells)` for every run of covered
    /// blocks.
    fn each(&self, out: &mut Stitched, mut f: impl FnMut(usize, &mut StitchedLayer, Range<usize>)) {
        let (width, block) = (out.width, self.block);
        for (k, (l, rows)) in out.layers.iter_mut().zip(&self.rows).enumerate() {
            for (r, &mask) in rows.iter().enumerate() {
                let mut m = mask;
                while m != 0 {
                    let first = m.trailing_zeros() as usize;
                    let run = (m >> first).trailing_ones() as usize;
                    m &= !((u64::MAX >> (64 - run)) << first);
                    let (from, to) = (first * block, ((first + run) * block).min(width));
                    if from < to {
                        f(k, l, r * width + from..r * width + to);
                    }
                }
            }
        }
    }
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

/// Whether any submap observed layer `k`.
pub(super) fn observed(submaps: &[MapSubmap], k: usize) -> bool {
    submaps
        .iter()
        .any(|s| s.grid.layers.get(k).is_some_and(|c| c.observed > 0))
}

/// Re-stitches the global cells `region` ([c0, r0, c1, r1)) of `out`, a
/// stitch of `submaps` in its frame whose layers observed then what they
/// observe now, from every submap over it: the cells come out bit for
/// bit as a whole [`stitch_in`] of the same frame would make them (each
/// cell fuses the same samples in the same submap order; a sample's
/// position does not depend on the region), and the cells outside are
/// kept. Beyond the deliverable: between loop closures only the newest
/// submap changes, and re-stitching what it covers instead of the whole
/// map keeps the daemon's map current at a fraction of the cost.
pub fn stitch_region(
    submaps: &[MapSubmap],
    layers: &[LayerInfo],
    region: [usize; 4],
    out: &mut Stitched,
) {
    let region = [
        region[0].min(out.width),
        region[1].min(out.height),
        region[2].min(out.width),
        region[3].min(out.height),
    ];
    let [c0, r0, c1, r1] = region;
    if c1 <= c0 || r1 <= r0 {
        return;
    }
    let width = out.width;
    for l in out.layers.iter_mut().filter(|l| !l.count.is_empty()) {
        for r in r0..r1 {
            let span = r * width + c0..r * width + c1;
            l.value[span.clone()].fill(0.0);
            l.count[span.clone()].fill(0);
            l.last_s[span].fill(f32::NEG_INFINITY);
        }
    }
    for sm in submaps.iter().filter(|s| s.grid.size()[0] > 0) {
        let b = global_box(sm, out);
        if b[0] < c1 && c0 < b[2] && b[1] < r1 && r0 < b[3] {
            place(sm, layers, out, b, region);
        }
    }
    finish(layers, out, region);
}

/// Turns the sums of the cells `region` ([c0, r0, c1, r1)) into the
/// exported values: NaN where unobserved, probabilities from log-odds,
/// means from weighted sums.
fn finish(layers: &[LayerInfo], out: &mut Stitched, region: [usize; 4]) {
    let [c0, r0, c1, r1] = region;
    let width = out.width;
    for (l, info) in out.layers.iter_mut().zip(layers) {
        if l.count.is_empty() {
            continue;
        }
        for r in r0..r1 {
            finish_cells(info.fuse, l, r * width + c0..r * width + c1);
        }
    }
}

/// [`finish`] of the cells `span` of one layer.
fn finish_cells(fuse: Fuse, l: &mut StitchedLayer, span: Range<usize>) {
    let cells = l.value[span.clone()]
        .iter_mut()
        .zip(&l.count[span.clone()])
        .zip(&mut l.last_s[span]);
    for ((v, &c), t) in cells {
        if c == 0 {
            *v = f32::NAN;
            *t = f32::NAN;
            continue;
        }
        *v = match fuse {
            Fuse::LogOdds => 1.0 - 1.0 / (1.0 + v.exp()),
            Fuse::Latest => *v,
            Fuse::Mean => *v / c as f32,
        };
    }
}

/// The columns `[from, to)` of a row whose samples `p0 + k × step`
/// (k = column − first) lie within `[0, w) × [0, h)`.
fn inside(
    p0: [f64; 2],
    step: [f64; 2],
    first: usize,
    last: usize,
    w: f64,
    h: f64,
) -> (usize, usize) {
    let (mut lo, mut hi) = (first as f64, last as f64);
    for (p, d, n) in [(p0[0], step[0], w), (p0[1], step[1], h)] {
        if d.abs() < 1e-12 {
            if !(p >= 0.0 && p < n) {
                return (first, first);
            }
            continue;
        }
        // 0 <= p + (col - first) d < n.
        let (a, b) = ((0.0 - p) / d, (n - p) / d);
        let (a, b) = if d > 0.0 { (a, b) } else { (b, a) };
        lo = lo.max(first as f64 + a.ceil());
        hi = hi.min(first as f64 + b.ceil());
    }
    if hi <= lo {
        return (first, first);
    }
    (lo as usize, hi as usize)
}

/// The global cells `[c0, r0, c1, r1)` a submap's used grid covers.
pub(super) fn global_box(sm: &MapSubmap, out: &Stitched) -> [usize; 4] {
    corners_box(&corners(sm), &Frame::of(out))
}

/// The global cells `[c0, r0, c1, r1)` holding every sample a submap's
/// layers place (the parts of its grid they are read from, within its
/// box), if any layer observed anything.
pub(super) fn placed_box(sm: &MapSubmap, out: &Stitched) -> Option<[usize; 4]> {
    let frame = Frame::of(out);
    let b = global_box(sm, out);
    sm.grid
        .layers
        .iter()
        .filter(|l| l.observed > 0)
        .filter_map(|l| layer_part(sm, l))
        .map(|(lo, hi)| corners_box(&rect_corners(sm, lo, hi), &frame))
        .map(|p| {
            [
                p[0].max(b[0]),
                p[1].max(b[1]),
                p[2].min(b[2]),
                p[3].min(b[3]),
            ]
        })
        .reduce(|a, p| {
            [
                a[0].min(p[0]),
                a[1].min(p[1]),
                a[2].max(p[2]),
                a[3].max(p[3]),
            ]
        })
}

/// The global grid's geometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    /// Cell side, metres.
    pub cell_m: f64,
    /// The lower-left corner of cell (0, 0), map frame, metres: a whole
    /// number of cells.
    pub origin: [f64; 2],
    /// Cells along x.
    pub width: usize,
    /// Cells along y.
    pub height: usize,
}

impl Frame {
    /// The frame of a stitched map.
    pub fn of(st: &Stitched) -> Frame {
        Frame {
            cell_m: st.cell_m,
            origin: st.origin,
            width: st.width,
            height: st.height,
        }
    }

    /// The smallest frame of `cell_m` cells on the map frame's lattice
    /// holding every submap's used cells, with `pad` more cells on every
    /// side (one cell at the origin when there is nothing).
    pub fn around(submaps: &[MapSubmap], cell_m: f64, pad: usize) -> Frame {
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for sm in submaps.iter().filter(|s| s.grid.size()[0] > 0) {
            for p in corners(sm) {
                for d in 0..2 {
                    lo[d] = lo[d].min(p[d]);
                    hi[d] = hi[d].max(p[d]);
                }
            }
        }
        if !lo[0].is_finite() {
            lo = [0.0; 2];
            hi = [0.0; 2];
        }
        // Rounding noise in the corners must not add a row or a column.
        let first = lo.map(|v| (v / cell_m + 1e-6).floor() - pad as f64);
        let origin = first.map(|k| k * cell_m);
        let cells =
            |d: usize| ((((hi[d] - origin[d]) / cell_m - 1e-6).ceil() as usize) + pad).max(1);
        Frame {
            cell_m,
            origin,
            width: cells(0),
            height: cells(1),
        }
    }

    /// The index of cell (0, 0) on the map frame's lattice.
    fn first(&self) -> [i64; 2] {
        self.origin.map(|o| (o / self.cell_m).round() as i64)
    }

    /// Whether every cell of `other` (same cell size) is one of this
    /// frame's.
    pub fn holds(&self, other: &Frame) -> bool {
        if self.cell_m != other.cell_m {
            return false;
        }
        let (a, b) = (self.first(), other.first());
        let (sa, sb) = (
            [self.width as i64, self.height as i64],
            [other.width as i64, other.height as i64],
        );
        (0..2).all(|d| a[d] <= b[d] && b[d] + sb[d] <= a[d] + sa[d])
    }
}

/// The global cells `[c0, r0, c1, r1)` that four map-frame corners cover.
fn corners_box(corners: &[[f64; 2]; 4], out: &Frame) -> [usize; 4] {
    let cell = out.cell_m;
    let (lo, hi) = corners.iter().fold(
        ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]),
        |(lo, hi), p| {
            (
                [lo[0].min(p[0]), lo[1].min(p[1])],
                [hi[0].max(p[0]), hi[1].max(p[1])],
            )
        },
    );
    [
        (((lo[0] - out.origin[0]) / cell).floor().max(0.0)) as usize,
        (((lo[1] - out.origin[1]) / cell).floor().max(0.0)) as usize,
        ((((hi[0] - out.origin[0]) / cell).ceil().max(0.0)) as usize).min(out.width),
        ((((hi[1] - out.origin[1]) / cell).ceil().max(0.0)) as usize).min(out.height),
    ]
}

/// Adds one submap's cells within `part` ([c0, r0, c1, r1), its global
/// box) to the global cells `clip` of the grid: every global cell whose
/// centre falls in the submap's grid samples the submap cell under it
/// (the inverse transform stepped along the row, the row's columns on the
/// grid found first, so the inner loop has no bounds to test), one pass
/// per layer the submap observed.
fn place(
    sm: &MapSubmap,
    layers: &[LayerInfo],
    out: &mut Stitched,
    part: [usize; 4],
    clip: [usize; 4],
) {
    let g: &Grid = &sm.grid;
    let (cell, gcell) = (out.cell_m, g.cell_m());
    let [c0, r0, c1, r1] = part;
    let (s, c) = sm.pose.yaw.sin_cos();
    let (min, size) = (g.min(), g.size());
    if size[0] == 0 || size[1] == 0 {
        return;
    }
    // Submap-frame position, in submap cells relative to the grid's
    // corner, of a map point: R⁻¹ (p − t) / gcell − min.
    let to_local = |x: f64, y: f64| {
        let (dx, dy) = (x - sm.pose.x, y - sm.pose.y);
        [
            (c * dx + s * dy) / gcell - min[0] as f64,
            (-s * dx + c * dy) / gcell - min[1] as f64,
        ]
    };
    let step = [c * cell / gcell, -s * cell / gcell];
    let (w, h) = (size[0], size[1]);
    let frame = Frame::of(out);
    for ((l, info), o) in g.layers.iter().zip(layers).zip(out.layers.iter_mut()) {
        if l.observed == 0 || o.count.is_empty() {
            continue;
        }
        // Only the part of the grid the layer may have observed, and the
        // global rows over it.
        let Some((lo, hi)) = layer_part(sm, l) else {
            continue;
        };
        let (x0, y0) = ((lo[0] - min[0]) as usize, (lo[1] - min[1]) as usize);
        let (x1, y1) = ((hi[0] + 1 - min[0]) as usize, (hi[1] + 1 - min[1]) as usize);
        let (lr0, lr1) = if (x0, y0, x1, y1) == (0, 0, w, h) {
            (r0, r1)
        } else {
            let b = corners_box(&rect_corners(sm, lo, hi), &frame);
            (b[1].max(r0), b[3].min(r1))
        };
        let (lr0, lr1) = (lr0.max(clip[1]), lr1.min(clip[3]));
        if lr1 <= lr0 {
            continue;
        }
        let rows = Rows {
            r0: lr0,
            r1: lr1,
            c0,
            c1,
            cols: [clip[0], clip[2]],
            step,
            grid: [w, h],
            part: [x0, y0, x1 - x0, y1 - y0],
            width: out.width,
            row_start: &|r: usize| {
                let y = out.origin[1] + (r as f64 + 0.5) * cell;
                to_local(out.origin[0] + (c0 as f64 + 0.5) * cell, y)
            },
        };
        // One loop per fusion rule, so the inner loop has no match in it.
        match info.fuse {
            Fuse::LogOdds => rows.each(l, o, |ov, v, _, _, _| *ov += v),
            Fuse::Mean => rows.each(l, o, |ov, v, n, _, _| *ov += v * n),
            Fuse::Latest => rows.each(l, o, |ov, v, _, t, ot| {
                if t >= ot {
                    *ov = v;
                }
            }),
        }
    }
}

/// The cells `lo` to `hi` (inclusive, the grid's indices) of a submap's
/// grid that layer `l` is read from: its bounds with a margin of
/// unobserved cells (so that a sample rounded onto the part's edge adds
/// nothing, as one on the grid's edge), within the grid; `None` if empty.
fn layer_part(sm: &MapSubmap, l: &LayerCells) -> Option<([i32; 2], [i32; 2])> {
    let (min, size) = (sm.grid.min(), sm.grid.size());
    let (w, h) = (size[0] as i32, size[1] as i32);
    let (x0, y0, x1, y1) = match l.bounds {
        Some((lo, hi)) => (
            (lo[0] - min[0] - BOUNDS_MARGIN).clamp(0, w),
            (lo[1] - min[1] - BOUNDS_MARGIN).clamp(0, h),
            (hi[0] - min[0] + 1 + BOUNDS_MARGIN).clamp(0, w),
            (hi[1] - min[1] + 1 + BOUNDS_MARGIN).clamp(0, h),
        ),
        None => (0, 0, w, h),
    };
    (x1 > x0 && y1 > y0).then(|| {
        (
            [min[0] + x0, min[1] + y0],
            [min[0] + x1 - 1, min[1] + y1 - 1],
        )
    })
}

/// The global rows a submap covers, and how to step through its cells
/// along each of them.
struct Rows<'a> {
    r0: usize,
    r1: usize,
    c0: usize,
    c1: usize,
    /// The global columns written, `[from, to)`: the samples are those
    /// of the whole box `c0..c1`, only these columns of them fused.
    cols: [usize; 2],
    /// Submap cells per global column.
    step: [f64; 2],
    /// The grid's width and height, cells.
    grid: [usize; 2],
    /// The part of it read: first column, first row, width, height.
    part: [usize; 4],
    /// Global cells per row.
    width: usize,
    /// The submap position (in its cells) of row `r`'s column `c0`.
    row_start: &'a dyn Fn(usize) -> [f64; 2],
}

/// How many global rows ahead the source cells are prefetched: far
/// enough for a line to arrive (a row is a few hundred samples), near
/// enough for the lines of the rows between to stay in L2.
const AHEAD: usize = 2;

/// How many global rows ahead the global cells are prefetched.
const OUT_AHEAD: usize = 1;

/// Four-byte cells per cache line.
const LINE: usize = 16;

/// Asks for the cache line holding `p` without waiting for it.
#[inline(always)]
fn prefetch<T>(p: *const T) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a prefetch is a hint: it never faults, whatever the
    // address (`p` is computed with wrapping arithmetic and never
    // dereferenced), and it reads nothing into the program and writes
    // nothing.
    unsafe {
        std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(p.cast());
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = p;
}

/// Unobserved cells kept around a layer's bounds when only they are read.
const BOUNDS_MARGIN: i32 = 2;

/// Fixed-point fraction bits of the stepping (a 566-column row drifts by
/// 0.01 cell at most).
const FRAC: u32 = 16;

impl Rows<'_> {
    /// Calls `fuse(out value, value, count, time, out time)` for every
    /// global cell on a source cell, then adds the count and keeps the
    /// latest time. Unobserved source cells hold value 0, count 0 and a
    /// time of −∞: they add nothing, so no branch skips them (a branch per
    /// sample the predictor cannot guess cost more than the adds).
    #[inline(always)]
    fn each(
        &self,
        l: &LayerCells,
        o: &mut StitchedLayer,
        fuse: impl Fn(&mut f32, f32, f32, f32, f32),
    ) {
        let one = (1i64 << FRAC) as f64;
        let (dx, dy) = (
            (self.step[0] * one).round() as i64,
            (self.step[1] * one).round() as i64,
        );
        let [x0, y0, pw, ph] = self.part;
        let whole = self.part == [0, 0, self.grid[0], self.grid[1]];
        for r in self.r0..self.r1 {
            let p0 = (self.row_start)(r);
            // The row's columns on the grid, as if the whole grid were
            // read, then those on the part: the samples' positions are
            // the whole grid's to the bit, so reading a part changes
            // nothing but what is skipped.
            let (first, last) = inside(
                p0,
                self.step,
                self.c0,
                self.c1,
                self.grid[0] as f64,
                self.grid[1] as f64,
            );
            let (from, to) = if whole {
                (first, last)
            } else {
                let (a, b) = inside(
                    [p0[0] - x0 as f64, p0[1] - y0 as f64],
                    self.step,
                    self.c0,
                    self.c1,
                    pw as f64,
                    ph as f64,
                );
                (a.max(first), b.min(last))
            };
            let (from, to) = (from.max(self.cols[0]), to.min(self.cols[1]));
            if from >= to {
                continue;
            }
            let k0 = (first - self.c0) as f64;
            let skip = (from - first) as i64;
            // Fixed-point positions in the whole grid's cells.
            let mut fx = ((p0[0] + k0 * self.step[0]) * one) as i64 + skip * dx;
            let mut fy = ((p0[1] + k0 * self.step[1]) * one) as i64 + skip * dy;
            // The samples are linear in the column, so if the first and
            // the last lie on the part, all do, and the inner loop needs
            // no clamp; `inside` found the span in floating point, so a
            // sample within rounding of the part's edge may lie off it:
            // such a one is dropped (it would have read an unobserved
            // margin cell, or the grid's own edge cell by a hair).
            let on = |x: i64, y: i64| {
                let (cx, cy) = (x >> FRAC, y >> FRAC);
                cx >= x0 as i64 && cx < (x0 + pw) as i64 && cy >= y0 as i64 && cy < (y0 + ph) as i64
            };
            let (mut from, mut to) = (from, to);
            while from < to && !on(fx, fy) {
                fx += dx;
                fy += dy;
                from += 1;
            }
            while from < to
                && !on(
                    fx + (to - from - 1) as i64 * dx,
                    fy + (to - from - 1) as i64 * dy,
                )
            {
                to -= 1;
            }
            if from >= to {
                continue;
            }
            // The same columns `AHEAD` rows on, to be prefetched: a
            // rotated submap is read along a slant, a new cache line every
            // few samples, and with no hint the loop waits on each in turn
            // (perf: 39 % of the stitch's samples on the source loads;
            // with the hint 25 % faster on a rotated submap, and no clamp
            // another 10 %).
            let pa = (self.row_start)(r + AHEAD);
            let mut ax = ((pa[0] + (from - self.c0) as f64 * self.step[0]) * one) as i64;
            let mut ay = ((pa[1] + (from - self.c0) as f64 * self.step[1]) * one) as i64;
            let base = l.cells.as_ptr();
            let gw = self.grid[0];
            let row = r * self.width;
            // The global cells the next rows will add into, asked for
            // now: a row of a submap is a few dozen cache lines of each
            // of the three arrays, too short a run for the hardware's
            // prefetcher to find before it ends (perf put most of the
            // as-built stitch's samples on those loads).
            let next = row + OUT_AHEAD * self.width;
            for i in (next + from.saturating_sub(LINE)..next + to + LINE).step_by(LINE) {
                prefetch(o.value.as_ptr().wrapping_add(i));
                prefetch(o.count.as_ptr().wrapping_add(i));
                prefetch(o.last_s.as_ptr().wrapping_add(i));
            }
            let span = row + from..row + to;
            let dst = o.value[span.clone()]
                .iter_mut()
                .zip(&mut o.count[span.clone()])
                .zip(&mut o.last_s[span]);
            for ((ov, oc), ot) in dst {
                let ahead = ((ay >> FRAC) as usize)
                    .wrapping_mul(gw)
                    .wrapping_add((ax >> FRAC) as usize);
                ax += dx;
                ay += dy;
                prefetch(base.wrapping_add(ahead));
                let src = (fy >> FRAC) as usize * gw + (fx >> FRAC) as usize;
                fx += dx;
                fy += dy;
                let Cell {
                    value: v,
                    count: n,
                    last_s: t,
                } = l.cells[src];
                fuse(ov, v, n as f32, t, *ot);
                *oc += n as u32;
                *ot = ot.max(t);
            }
        }
    }
}
