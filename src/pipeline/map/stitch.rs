//! The global map of each layer: the submaps placed at their current
//! graph poses and fused (deliverable section 3.2: submaps "linked by
//! SLAM transforms" and stitched into one map). Always from the submaps,
//! never from an earlier stitched grid, so a loop closure that moves the
//! submaps moves their cells with them.

use std::ops::Range;

use super::covered::Covered;
use super::finish::{finish, unobserved};
use super::place::{Pair, Placer, Sums, layer_part};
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
    /// Observations, summed over submaps, where the map keeps them
    /// ([`Stitched::observations`]); empty when it does not, or no
    /// submap observed the layer at all.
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
    /// Whether a stitch into this map also keeps each cell's observations
    /// and last time (`count`, `last_s`), as the submaps' cells always
    /// do; set by the caller before stitching. Off, a stitch writes the
    /// values only: a third of the bytes (the daemon's tasks and the
    /// exports read nothing else, and the global grid of a long mission
    /// is hundreds of megabytes).
    pub observations: bool,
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
            observations: with_counts && self.observations,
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
pub(super) fn rect_corners(sm: &MapSubmap, lo: [i32; 2], hi: [i32; 2]) -> [[f64; 2]; 4] {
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
/// `covered`: then only those cells and the ones covered now are
/// re-made, the others already hold an unobserved cell (the frame's
/// margin, the corners of rotated submaps and the readings' layers away
/// from the readings: on the map bench's mission 29 % of the cells in
/// the layers observed along the rays, nearly all in the readings').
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
            // Room only: every cell is written below, once (filling the
            // grid first, then its covered cells again, was a quarter of
            // a long mission's stitch).
            let counted = out.observations && observed(submaps, k);
            resize(&mut l.value, n, f32::NAN);
            resize(&mut l.count, if counted { n } else { 0 }, 0);
            resize(&mut l.last_s, if counted { n } else { 0 }, f32::NAN);
        }
        *covered = Covered::default();
    }
    let mut now = Covered::new(out);
    for sm in submaps.iter().filter(|s| s.grid.size()[0] > 0) {
        now.add(sm, layers, out);
    }
    let mut remake = now.clone();
    remake.hull(covered);
    restitch(submaps, layers, out, Cells::Covered(&remake, !kept));
    *covered = now;
}

/// `v` holding `n` elements, written only when it did not (`fill`).
fn resize<T: Copy>(v: &mut Vec<T>, n: usize, fill: T) {
    if v.len() != n {
        v.clear();
        v.resize(n, fill);
    }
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
    if region[2] > region[0] && region[3] > region[1] {
        restitch(submaps, layers, out, Cells::Region(region));
    }
}

/// The cells a [`restitch`] re-makes.
enum Cells<'a> {
    /// Per layer, the covered ones; with `true` every other cell is set
    /// unobserved (a new frame), else kept.
    Covered(&'a Covered, bool),
    /// The cells `[c0, r0, c1, r1)` of every layer with counts.
    Region([usize; 4]),
}

/// Bytes of band sums ([`Sums`]): with the submap cells streaming
/// through, a band stays in a 1 MB L2 from its reset to its finish.
const SUMS_BYTES: usize = 768 << 10;

/// Re-makes `cells` of `out` from every submap over them, layer by layer
/// and band of rows by band: each band's sums are reset, every submap
/// over the band added in the submaps' order, and the sums turned into
/// the exported cells (NaN where unobserved, probabilities from log-odds,
/// means from weighted sums), so the global grid is written once, not
/// filled, added into and finished in three passes over memory.
fn restitch(submaps: &[MapSubmap], layers: &[LayerInfo], out: &mut Stitched, cells: Cells) {
    let frame = Frame::of(out);
    let width = out.width;
    let (rows, cols) = match cells {
        Cells::Region(r) => (r[1]..r[3], r[0]..r[2]),
        Cells::Covered(..) => (0..out.height, 0..width),
    };
    let band = (SUMS_BYTES / (12 * width.max(1))).clamp(1, 256);
    // No taller than the rows re-made: a tick's region is a few dozen.
    let tallest = band.min(rows.len().max(1));
    let mut sums = [Sums::new(tallest, width), Sums::new(tallest, width)];
    // The submaps over the cells (a region's are a few of them).
    let boxes: Vec<Option<[usize; 4]>> = submaps
        .iter()
        .map(|sm| (sm.grid.size()[0] > 0).then(|| global_box(sm, out)))
        .map(|b| {
            b.filter(|b| {
                b[0] < cols.end && cols.start < b[2] && b[1] < rows.end && rows.start < b[3]
            })
        })
        .collect();
    let keep = out.observations;
    let fill = matches!(cells, Cells::Covered(_, true));
    let spans = |k: usize, r: usize, f: &mut dyn FnMut(Range<usize>)| match cells {
        Cells::Covered(c, _) => c.spans(k, r, width, f),
        Cells::Region(_) => f(cols.clone()),
    };
    for group in pairs(submaps, layers) {
        let ks = group.as_slice();
        if let [k] = ks
            && !observed(submaps, *k)
        {
            if fill && let Some(l) = out.layers.get_mut(*k) {
                l.value.fill(f32::NAN);
            }
            continue;
        }
        // Both layers' bands in the cache at once: half as tall.
        let band = (band / ks.len()).clamp(1, tallest);
        let mut placed = Vec::new();
        for (sm, b) in submaps.iter().zip(&boxes) {
            let Some(b) = *b else { continue };
            if let [ka, kb] = ks
                && let Some(p) = Pair::new(sm, [*ka, *kb], &frame, b)
            {
                placed.push(Placed::Two(p));
                continue;
            }
            for (j, &k) in ks.iter().enumerate() {
                let points = layers.get(k).is_some_and(|i| i.points);
                if let Some(p) = Placer::new(sm, k, &frame, b, points) {
                    placed.push(Placed::One(j, p));
                }
            }
        }
        placed.retain(|p| {
            let (c0, c1) = p.cols();
            c0 < cols.end && cols.start < c1
        });
        let fuse: Vec<Fuse> = ks
            .iter()
            .filter_map(|&k| layers.get(k))
            .map(|i| i.fuse)
            .collect();
        for b0 in rows.clone().step_by(band) {
            let b1 = (b0 + band).min(rows.end);
            let mut any = false;
            for (&k, sums) in ks.iter().zip(&mut sums) {
                sums.r0 = b0;
                for r in b0..b1 {
                    spans(k, r, &mut |span| {
                        sums.reset(r, span);
                        any = true;
                    });
                }
            }
            if any {
                for p in placed.iter().filter(|p| {
                    let r = p.rows();
                    r.start < b1 && b0 < r.end
                }) {
                    let cs = [cols.start, cols.end];
                    match p {
                        Placed::One(j, p) => {
                            if let (Some(s), Some(&f)) = (sums.get_mut(*j), fuse.get(*j)) {
                                p.add(f, keep, s, b0..b1, cs);
                            }
                        }
                        Placed::Two(p) => {
                            if let ([sa, sb], [fa, fb]) = (&mut sums, fuse.as_slice()) {
                                p.add([*fa, *fb], keep, [sa, sb], b0..b1, cs);
                            }
                        }
                    }
                }
            }
            for (&k, sums) in ks.iter().zip(&sums) {
                let (Some(l), Some(info)) = (out.layers.get_mut(k), layers.get(k)) else {
                    continue;
                };
                for r in b0..b1 {
                    let mut done = 0;
                    spans(k, r, &mut |span| {
                        if fill {
                            unobserved(l, r * width + done..r * width + span.start);
                        }
                        done = span.end;
                        finish(info.fuse, keep, sums, r, span, l);
                    });
                    if fill {
                        unobserved(l, r * width + done..r * width + width);
                    }
                }
            }
        }
    }
}

/// One submap's placing in a [`restitch`] of a group of layers: one of
/// them (its place in the group) alone, or the two together.
enum Placed<'a> {
    One(usize, Placer<'a>),
    Two(Pair<'a>),
}

impl Placed<'_> {
    /// The global rows its samples may land on.
    fn rows(&self) -> &Range<usize> {
        match self {
            Placed::One(_, p) => &p.rows,
            Placed::Two(p) => p.rows(),
        }
    }

    /// The global columns `[c0, c1)` of its submap's box.
    fn cols(&self) -> (usize, usize) {
        match self {
            Placed::One(_, p) => (p.c0, p.c1),
            Placed::Two(p) => p.cols(),
        }
    }
}

/// The layers of a stitch in the groups they are stitched in: the
/// sampled layers (not [`LayerInfo::points`]) two by two where a pair
/// marks nearly as many tiles over all the submaps (then likely the same
/// ones: the rays' layers, the walls'; [`Pair`] checks each submap's), the
/// others one by one; every layer once, in a group in ascending order.
pub(super) fn pairs(submaps: &[MapSubmap], layers: &[LayerInfo]) -> Vec<Vec<usize>> {
    // Per sampled layer that keeps its tiles in every submap, how many
    // it marks in all.
    let mut tiles: Vec<(usize, usize)> = Vec::new();
    let mut groups = Vec::new();
    for (k, info) in layers.iter().enumerate() {
        if info.points {
            groups.push(vec![k]);
            continue;
        }
        let mut n = Some(0usize);
        for l in submaps.iter().filter_map(|s| s.grid.layers.get(k)) {
            if l.observed > 0 {
                n = n
                    .filter(|_| l.bounds.is_some() && !l.tiles.all())
                    .map(|n| n + l.tiles.count());
            }
        }
        match n {
            Some(n) if n > 0 => tiles.push((n, k)),
            _ => groups.push(vec![k]),
        }
    }
    tiles.sort_unstable();
    let mut i = 0;
    while i < tiles.len() {
        match (tiles.get(i), tiles.get(i + 1)) {
            (Some(&(na, a)), Some(&(nb, b))) if na as f64 >= PAIR_TILES * nb as f64 => {
                groups.push(vec![a.min(b), a.max(b)]);
                i += 2;
            }
            (Some(&(_, a)), _) => {
                groups.push(vec![a]);
                i += 1;
            }
            _ => break,
        }
    }
    groups
}

/// The share of another layer's marked tiles a layer's must have, over
/// all the submaps, for the two to be stitched together ([`pairs`]).
const PAIR_TILES: f64 = 0.8;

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
pub(super) fn corners_box(corners: &[[f64; 2]; 4], out: &Frame) -> [usize; 4] {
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
