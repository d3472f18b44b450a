//! Placing one submap layer's cells on the global grid: every global
//! cell whose centre falls in the submap's grid samples the submap cell
//! under it (the inverse transform stepped along the row, the row's
//! columns on the grid found first, so the inner loop has no bounds to
//! test), and adds the sample to the sums of a band of global rows
//! ([`Sums`]); only the columns over the layer's marked tiles are
//! sampled ([`Mask`]: the others would read cells never observed). A
//! layer of readings at points is placed cell by cell instead
//! ([`splats`]).

use std::ops::Range;

use super::grid::{Cell, LayerCells};
use super::stitch::{Frame, corners_box, rect_corners};
use super::{Fuse, MapSubmap};

mod mask;
mod pair;

use mask::{GROUP, Mask};
pub(super) use pair::Pair;

/// The sums of a band of global rows while the submaps over it are
/// added, row-major from the band's first row: a band is small enough to
/// stay in the cache from its reset to its finish, so the global grid is
/// written once a stitch instead of being read and written by every pass.
#[derive(Debug, Clone, Default)]
pub(super) struct Sums {
    /// The band's first global row.
    pub(super) r0: usize,
    /// Cells a row (the global grid's width).
    pub(super) width: usize,
    /// Log-odds sums, weighted sums or the latest value.
    pub(super) value: Vec<f32>,
    /// Observations.
    pub(super) count: Vec<u32>,
    /// The latest time, −∞ before any.
    pub(super) last_s: Vec<f32>,
}

impl Sums {
    /// Room for `rows` rows of `width` cells.
    pub(super) fn new(rows: usize, width: usize) -> Sums {
        let n = rows * width;
        Sums {
            r0: 0,
            width,
            value: vec![0.0; n],
            count: vec![0; n],
            last_s: vec![f32::NEG_INFINITY; n],
        }
    }

    /// Resets the columns `cols` of global row `r` (in the band): nothing
    /// added yet.
    pub(super) fn reset(&mut self, r: usize, cols: Range<usize>) {
        let span = self.span(r, cols);
        self.value[span.clone()].fill(0.0);
        self.count[span.clone()].fill(0);
        self.last_s[span].fill(f32::NEG_INFINITY);
    }

    /// The band's cells of global row `r`'s columns `cols`.
    pub(super) fn span(&self, r: usize, cols: Range<usize>) -> Range<usize> {
        let row = (r - self.r0) * self.width;
        row + cols.start..row + cols.end
    }
}

/// One submap layer's placement: which global rows its samples may land
/// on, and how to step through its cells along each of them.
pub(super) struct Placer<'a> {
    /// The layer's cells.
    cells: &'a [Cell],
    /// The global rows `[r0, r1)` the layer's part covers.
    pub(super) rows: Range<usize>,
    /// The global columns `[c0, c1)` of the submap's box: the samples of
    /// every row are those of this whole span, so a row's samples do not
    /// depend on which of its columns are fused.
    pub(super) c0: usize,
    pub(super) c1: usize,
    /// Submap cells per global column.
    step: [f64; 2],
    /// The grid's width and height, cells.
    grid: [usize; 2],
    /// The part of it read: first column, first row, width, height.
    part: [usize; 4],
    /// The global grid's lower-left corner and cell side.
    origin: [f64; 2],
    cell: f64,
    /// The submap's pose: translation, sine and cosine of its yaw.
    pose: [f64; 4],
    /// The submap's cell side and the index of its grid's corner cell.
    gcell: f64,
    min: [i32; 2],
    /// A layer of readings at points: its observed cells, each on one
    /// global cell, by row (and nothing sampled).
    splats: Option<Vec<Splat>>,
    /// Where the layer's marked tiles fall on the global grid, if it
    /// keeps them ([`super::tiles::Tiles`]).
    mask: Option<Mask>,
}

/// An observed cell of a layer of readings at points, on the global cell
/// its centre falls in.
#[derive(Debug, Clone, Copy)]
pub(super) struct Splat {
    /// The global row and column.
    pub(super) at: [usize; 2],
    /// The submap's cell.
    cell: Cell,
}

/// Appends to `out` the observed cells of `sm`'s layer `l` (within its
/// part, [`layer_part`]), each on the cell of `frame` its centre falls
/// in (off the frame: dropped): in the order listed if the layer lists
/// every one ([`LayerCells::listed`]), else in the grid's row-major
/// order (read from the grid: a scan through the part).
pub(super) fn splats(sm: &MapSubmap, l: &LayerCells, frame: &Frame, out: &mut Vec<Splat>) {
    let Some((lo, hi)) = layer_part(sm, l) else {
        return;
    };
    let g = &sm.grid;
    let (gcell, (s, c)) = (g.cell_m(), sm.pose.yaw.sin_cos());
    let mut add = |at: [i32; 2], cell: &Cell| {
        // The cell's centre through the submap's pose ([`Pose::apply`]).
        let (x, y) = ((at[0] as f64 + 0.5) * gcell, (at[1] as f64 + 0.5) * gcell);
        let p = [sm.pose.x + c * x - s * y, sm.pose.y + s * x + c * y];
        let c = ((p[0] - frame.origin[0]) / frame.cell_m).floor();
        let r = ((p[1] - frame.origin[1]) / frame.cell_m).floor();
        if c >= 0.0 && r >= 0.0 && (c as usize) < frame.width && (r as usize) < frame.height {
            out.push(Splat {
                at: [r as usize, c as usize],
                cell: *cell,
            });
        }
    };
    if l.listed.len() == l.observed {
        for &at in &l.listed {
            if let Some(cell) = g.index(at).and_then(|i| l.cells.get(i)) {
                add(at, cell);
            }
        }
        return;
    }
    let (min, w) = (g.min(), g.size()[0]);
    for y in lo[1]..=hi[1] {
        let row = (y - min[1]) as usize * w;
        let (a, b) = (
            row + (lo[0] - min[0]) as usize,
            row + (hi[0] - min[0]) as usize,
        );
        let Some(cells) = l.cells.get(a..=b) else {
            continue;
        };
        for (x, cell) in (lo[0]..).zip(cells).filter(|(_, c)| c.count > 0) {
            add([x, y], cell);
        }
    }
}

impl<'a> Placer<'a> {
    /// How layer `k` of `sm` lands on `frame`, if it observed anything
    /// there; `b` is the submap's global box ([`super::stitch::global_box`]);
    /// `points`: the layer holds readings at points
    /// ([`super::LayerInfo::points`]).
    pub(super) fn new(
        sm: &'a MapSubmap,
        k: usize,
        frame: &Frame,
        b: [usize; 4],
        points: bool,
    ) -> Option<Placer<'a>> {
        let l = sm.grid.layers.get(k)?;
        if l.observed == 0 {
            return None;
        }
        Placer::over(sm, &[l], layer_part(sm, l)?, frame, b, points)
    }

    /// How `layers[0]`, a layer of `sm`, lands on `frame` when the cells
    /// `lo` to `hi` of the grid are read and the marked tiles of all of
    /// `layers` are sampled (see [`Placer::new`]).
    fn over(
        sm: &'a MapSubmap,
        layers: &[&'a LayerCells],
        (lo, hi): ([i32; 2], [i32; 2]),
        frame: &Frame,
        b: [usize; 4],
        points: bool,
    ) -> Option<Placer<'a>> {
        let g = &sm.grid;
        let l = *layers.first()?;
        let (min, size) = (g.min(), g.size());
        if size[0] == 0 || size[1] == 0 {
            return None;
        }
        let [c0, r0, c1, r1] = b;
        let (cell, gcell) = (frame.cell_m, g.cell_m());
        let (s, c) = sm.pose.yaw.sin_cos();
        // Only the part of the grid the layer may have observed, and the
        // global rows over it.
        let (w, h) = (size[0], size[1]);
        let (x0, y0) = ((lo[0] - min[0]) as usize, (lo[1] - min[1]) as usize);
        let (x1, y1) = ((hi[0] + 1 - min[0]) as usize, (hi[1] + 1 - min[1]) as usize);
        let (lr0, lr1) = if (x0, y0, x1, y1) == (0, 0, w, h) {
            (r0, r1)
        } else {
            let p = corners_box(&rect_corners(sm, lo, hi), frame);
            (p[1].max(r0), p[3].min(r1))
        };
        if lr1 <= lr0 {
            return None;
        }
        // A layer observed on the walls only (temperature, the hotspot
        // layer) was also placed from its observed cells, each one's few
        // candidate global cells tested (the same sums): 50 % slower on
        // the clear warehouse mission (2026-12-25), every observed cell a
        // cache miss even taken in row order; its tiles are sampled.
        let splats = if points {
            let mut v = Vec::new();
            splats(sm, l, frame, &mut v);
            // Stable: a cell's readings keep the grid's order.
            v.sort_by_key(|s| s.at[0]);
            Some(v)
        } else {
            None
        };
        let rows = match &splats {
            Some(v) => v.first()?.at[0]..v.last()?.at[0] + 1,
            None => lr0..lr1,
        };
        let mask = if points {
            None
        } else {
            Mask::new(sm, layers, frame, &rows, c0, c1)
        };
        Some(Placer {
            cells: &l.cells,
            rows,
            c0,
            c1,
            step: [c * cell / gcell, -s * cell / gcell],
            grid: [w, h],
            part: [x0, y0, x1 - x0, y1 - y0],
            origin: frame.origin,
            cell,
            pose: [sm.pose.x, sm.pose.y, s, c],
            gcell,
            min,
            splats,
            mask,
        })
    }

    /// The submap position of row `r`'s column `c0`.
    /// (Computed, not stepped from row to row, so that a row's samples
    /// are the same whichever band or region it is placed for.)
    #[inline]
    fn row_start(&self, r: usize) -> [f64; 2] {
        let [tx, ty, s, c] = self.pose;
        let (dx, dy) = (
            self.origin[0] + (self.c0 as f64 + 0.5) * self.cell - tx,
            self.origin[1] + (r as f64 + 0.5) * self.cell - ty,
        );
        [
            (c * dx + s * dy) / self.gcell - self.min[0] as f64,
            (-s * dx + c * dy) / self.gcell - self.min[1] as f64,
        ]
    }

    /// Adds the samples of the global rows `rows` (within the band of
    /// `sums`) and columns `cols` to `sums` under rule `fuse`, the latest
    /// times too if `times` (the latest value needs them anyway).
    pub(super) fn add(
        &self,
        fuse: Fuse,
        times: bool,
        sums: &mut Sums,
        rows: Range<usize>,
        cols: [usize; 2],
    ) {
        if let Some(splats) = &self.splats {
            let from = splats.partition_point(|s| s.at[0] < rows.start);
            let within = splats[from..].iter().take_while(|s| s.at[0] < rows.end);
            for s in within.filter(|s| (cols[0]..cols[1]).contains(&s.at[1])) {
                let i = sums.span(s.at[0], s.at[1]..s.at[1] + 1).start;
                let Cell {
                    value: v,
                    count: n,
                    last_s: t,
                } = s.cell;
                let ot = &mut sums.last_s[i];
                let ov = &mut sums.value[i];
                match fuse {
                    Fuse::LogOdds => *ov += v,
                    Fuse::Mean => *ov += v * n as f32,
                    Fuse::Latest => {
                        if t >= *ot {
                            *ov = v;
                        }
                    }
                }
                sums.count[i] += n as u32;
                *ot = ot.max(t);
            }
            return;
        }
        // One loop per fusion rule and need of times, so the inner loop
        // has no match and no test in it.
        match (fuse, times) {
            (Fuse::LogOdds, true) => self.each::<true>(sums, rows, cols, |ov, v, _, _, _| *ov += v),
            (Fuse::LogOdds, false) => {
                self.each::<false>(sums, rows, cols, |ov, v, _, _, _| *ov += v)
            }
            (Fuse::Mean, true) => {
                self.each::<true>(sums, rows, cols, |ov, v, n, _, _| *ov += v * n)
            }
            (Fuse::Mean, false) => {
                self.each::<false>(sums, rows, cols, |ov, v, n, _, _| *ov += v * n)
            }
            (Fuse::Latest, _) => self.each::<true>(sums, rows, cols, |ov, v, _, t, ot| {
                if t >= ot {
                    *ov = v;
                }
            }),
        }
    }

    /// Calls `fuse(sum, value, count, time, latest time)` for every
    /// global cell on a source cell, then adds the count and (`TIMES`)
    /// keeps the latest time. Unobserved source cells hold value 0, count
    /// 0 and a time of −∞: they add nothing, so no branch skips them (a
    /// branch per sample the predictor cannot guess cost more than the
    /// adds). Tried and dropped on 2026-12-25 (the bench's clear
    /// warehouse mission; the same sums bit for bit): eight samples at a
    /// time with AVX2 gathers, no faster (120–130 ms against 117–148 ms;
    /// with every source read made a hit in L1 the stitch was only a
    /// quarter faster, so the gathers' own throughput is the floor);
    /// the scalar loop on huge pages, no faster either (the TLB is not
    /// what it waits on).
    #[inline(always)]
    fn each<const TIMES: bool>(
        &self,
        sums: &mut Sums,
        rows: Range<usize>,
        cols: [usize; 2],
        fuse: impl Fn(&mut f32, f32, f32, f32, f32),
    ) {
        self.runs(rows, cols, |r, on, f, d, ahead| {
            self.samples::<TIMES>(sums, r, on, f, d, ahead, &fuse)
        });
    }

    /// Calls `place(row, columns, position, step, ahead)` for every run
    /// of samples of the global rows `rows` and columns `cols` that lie
    /// on the part read (and on the marked tiles): the first sample's
    /// fixed-point grid position, each next `step` on, and the offset of
    /// the cell to prefetch for each (see [`Placer::samples`]).
    #[inline(always)]
    fn runs(
        &self,
        rows: Range<usize>,
        cols: [usize; 2],
        mut place: impl FnMut(usize, Range<usize>, [i64; 2], [i64; 2], isize),
    ) {
        let one = (1i64 << FRAC) as f64;
        let (dx, dy) = (
            (self.step[0] * one).round() as i64,
            (self.step[1] * one).round() as i64,
        );
        let [x0, y0, pw, ph] = self.part;
        let inv = self
            .step
            .map(|d| if d.abs() < 1e-12 { 0.0 } else { 1.0 / d });
        let rows = rows.start.max(self.rows.start)..rows.end.min(self.rows.end);
        for r in rows {
            let p0 = self.row_start(r);
            // The row's columns whose samples fall on the part read.
            let (from, to) = inside(
                [p0[0] - x0 as f64, p0[1] - y0 as f64],
                self.step,
                inv,
                self.c0,
                self.c1,
                [pw as f64, ph as f64],
            );
            let (from, to) = (from.max(cols[0]), to.min(cols[1]));
            if from >= to {
                continue;
            }
            // The same columns `AHEAD` rows on, to be prefetched: a
            // rotated submap is read along a slant, a new cache line every
            // few samples, and with no hint the loop waits on each in turn
            // (perf: 39 % of the stitch's samples on the source loads;
            // with the hint 25 % faster on a rotated submap, and no clamp
            // another 10 %). Rows are parallel, so the cell `AHEAD` rows on
            // is this one's plus a step the same all along the row (to a
            // cell's rounding, which a hint can afford).
            let pa = self.row_start(r + AHEAD);
            let ahead = ((pa[1] - p0[1]).round() as isize)
                .wrapping_mul(self.grid[0] as isize)
                .wrapping_add((pa[0] - p0[0]).round() as isize);
            // Every run of the row on marked tiles, or all of it.
            let mut run = |from: usize, to: usize| {
                // Fixed-point positions in the whole grid's cells, stepped from
                // the box's first column: a sample's position is the same
                // whichever part, band or region it is placed for.
                let skip = (from - self.c0) as i64;
                let mut fx = (p0[0] * one) as i64 + skip * dx;
                let mut fy = (p0[1] * one) as i64 + skip * dy;
                // The samples are linear in the column, so if the first and
                // the last lie on the part, all do, and the inner loop needs
                // no clamp; `inside` found the span in floating point, so a
                // sample within rounding of the part's edge may lie off it:
                // such a one is dropped (it would have read an unobserved
                // margin cell, or the grid's own edge cell by a hair).
                let on = |x: i64, y: i64| {
                    let (cx, cy) = (x >> FRAC, y >> FRAC);
                    cx >= x0 as i64
                        && cx < (x0 + pw) as i64
                        && cy >= y0 as i64
                        && cy < (y0 + ph) as i64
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
                    return;
                }
                place(r, from..to, [fx, fy], [dx, dy], ahead);
            };
            match &self.mask {
                None => run(from, to),
                Some(m) => m.runs((r - self.rows.start) / GROUP, |a, b| {
                    let (a, b) = ((self.c0 + a).max(from), (self.c0 + b).min(to));
                    if a < b {
                        run(a, b);
                    }
                }),
            }
        }
    }

    /// Adds the samples of global row `r`'s columns `cols`, the first at
    /// fixed-point grid position `f` and each next `d` on, all on the
    /// part read, to `sums` (see [`Placer::each`]); `ahead` is the offset
    /// of the cell prefetched for each.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn samples<const TIMES: bool>(
        &self,
        sums: &mut Sums,
        r: usize,
        cols: Range<usize>,
        f: [i64; 2],
        d: [i64; 2],
        ahead: isize,
        fuse: &impl Fn(&mut f32, f32, f32, f32, f32),
    ) {
        // Locals, not the captures of a closure: the loop keeps them in
        // registers (perf: reloaded from the stack every sample).
        let ([mut fx, mut fy], [dx, dy]) = (f, d);
        let cells: &[Cell] = self.cells;
        let (gw, base) = (self.grid[0], cells.as_ptr());
        let span = sums.span(r, cols);
        let Sums {
            value,
            count,
            last_s,
            ..
        } = sums;
        let (value, count) = (&mut value[span.clone()], &mut count[span.clone()]);
        // The sample `k` on is at its column's cell; every one lies on the
        // part read (the caller checked the first and the last, and a
        // sample's cell is monotonic in k along either axis).
        let mut at = || {
            let src = (fy >> FRAC) as usize * gw + (fx >> FRAC) as usize;
            fx += dx;
            fy += dy;
            // One prefetch a sample: every other was measured 20-30 %
            // slower, every fourth 70 %.
            prefetch(base.wrapping_offset(ahead.wrapping_add(src as isize)));
            src
        };
        if TIMES {
            let dst = value.iter_mut().zip(count).zip(&mut last_s[span]);
            for ((ov, oc), ot) in dst {
                let Cell {
                    value: v,
                    count: n,
                    last_s: t,
                } = cells[at()];
                fuse(ov, v, n as f32, t, *ot);
                *oc += n as u32;
                *ot = ot.max(t);
            }
        } else {
            for (ov, oc) in value.iter_mut().zip(count) {
                let Cell {
                    value: v, count: n, ..
                } = cells[at()];
                fuse(ov, v, n as f32, f32::NEG_INFINITY, f32::NEG_INFINITY);
                *oc += n as u32;
            }
        }
    }
}

/// The columns `[from, to)` of a row whose samples `p0 + k × step`
/// (k = column − first) lie within `[0, size[0]) × [0, size[1])`; `inv`
/// is `1 / step` (0 where the step is 0): a row is set up with no
/// division (the setup of the rows was a tenth of a stitch).
fn inside(
    p0: [f64; 2],
    step: [f64; 2],
    inv: [f64; 2],
    first: usize,
    last: usize,
    size: [f64; 2],
) -> (usize, usize) {
    let (mut lo, mut hi) = (first as f64, last as f64);
    for d in 0..2 {
        let p = p0[d];
        if step[d].abs() < 1e-12 {
            if !(p >= 0.0 && p < size[d]) {
                return (first, first);
            }
            continue;
        }
        // 0 <= p + (col - first) step < size.
        let (a, b) = ((0.0 - p) * inv[d], (size[d] - p) * inv[d]);
        let (a, b) = if step[d] > 0.0 { (a, b) } else { (b, a) };
        lo = lo.max(first as f64 + a.ceil());
        hi = hi.min(first as f64 + b.ceil());
    }
    if hi <= lo {
        return (first, first);
    }
    (lo as usize, hi as usize)
}

/// The cells `lo` to `hi` (inclusive, the grid's indices) of a submap's
/// grid that layer `l` is read from: its bounds with a margin of
/// unobserved cells (so that a sample rounded onto the part's edge adds
/// nothing, as one on the grid's edge), within the grid; `None` if empty.
pub(super) fn layer_part(sm: &MapSubmap, l: &LayerCells) -> Option<([i32; 2], [i32; 2])> {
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

/// How many global rows ahead the source cells are prefetched: far
/// enough for a line to arrive (a row is a few hundred samples), near
/// enough for the lines of the rows between to stay in L2.
const AHEAD: usize = 2;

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
