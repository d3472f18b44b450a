//! Two layers of one submap placed in one pass ([`Pair`]): a sample's
//! source cell is the same index in every layer of a grid, so its
//! position, index and prefetch are worked out once for both, and the
//! sample loop does the two layers' fusions. Beyond the deliverable,
//! which stitches layer by layer: the rays' two layers (occupancy,
//! smoke) are observed on nearly the same tiles, as are the walls' two
//! (temperature, the hotspot layer), and the index arithmetic was a third
//! of a sample's instructions.

use std::ops::Range;

use super::super::grid::{Cell, LayerCells};
use super::super::stitch::Frame;
use super::super::{Fuse, MapSubmap};
use super::{FRAC, Placer, Sums, layer_part, prefetch};

/// Layers `a` and `b` of one submap placed together: `placer` reads the
/// part holding both layers' parts and samples the union of their marked
/// tiles. A sample off one layer's part or tiles reads a cell that layer
/// never observed (value 0, count 0, time −∞), which adds nothing: each
/// layer's sums are bit for bit those of placing it alone.
pub(crate) struct Pair<'a> {
    placer: Placer<'a>,
    other: &'a [Cell],
}

/// The union of two layers' marked tiles, at most this many times the
/// larger's, for them to be placed together: beyond it the extra samples
/// cost more than the shared arithmetic saves.
const UNION: f64 = 1.25;

impl<'a> Pair<'a> {
    /// Layers `k` (`[a, b]`) of `sm` placed together on `frame` (`b` the
    /// submap's global box), if both observed something, keep their
    /// marked tiles, and mark nearly the same ones ([`UNION`]).
    pub(crate) fn new(
        sm: &'a MapSubmap,
        k: [usize; 2],
        frame: &Frame,
        b: [usize; 4],
    ) -> Option<Pair<'a>> {
        let (la, lb) = (sm.grid.layers.get(k[0])?, sm.grid.layers.get(k[1])?);
        if !worth(la, lb) {
            return None;
        }
        let ((a0, a1), (b0, b1)) = (layer_part(sm, la)?, layer_part(sm, lb)?);
        let part = (
            [a0[0].min(b0[0]), a0[1].min(b0[1])],
            [a1[0].max(b1[0]), a1[1].max(b1[1])],
        );
        let placer = Placer::over(sm, &[la, lb], part, frame, b, false)?;
        // Both masks were kept (`worth`), so the union's was too.
        placer.mask.as_ref()?;
        Some(Pair {
            placer,
            other: &lb.cells,
        })
    }

    /// The global rows the pair's samples may land on.
    pub(crate) fn rows(&self) -> &Range<usize> {
        &self.placer.rows
    }

    /// The global columns `[c0, c1)` of its submap's box.
    pub(crate) fn cols(&self) -> (usize, usize) {
        (self.placer.c0, self.placer.c1)
    }

    /// Adds the samples of the global rows `rows` and columns `cols` to
    /// `sums[0]` under `fuse[0]` (layer a) and to `sums[1]` under
    /// `fuse[1]` (layer b), as [`Placer::add`] does for each alone, times
    /// too if `times`.
    pub(crate) fn add(
        &self,
        fuse: [Fuse; 2],
        times: bool,
        sums: [&mut Sums; 2],
        rows: Range<usize>,
        cols: [usize; 2],
    ) {
        // The latest value needs the times, kept or not.
        let [ta, tb] = fuse.map(|f| times || f == Fuse::Latest);
        macro_rules! go {
            ($a:ty, $b:ty) => {
                match (ta, tb) {
                    (true, true) => self.each::<$a, $b, true, true>(sums, rows, cols),
                    (true, false) => self.each::<$a, $b, true, false>(sums, rows, cols),
                    (false, true) => self.each::<$a, $b, false, true>(sums, rows, cols),
                    (false, false) => self.each::<$a, $b, false, false>(sums, rows, cols),
                }
            };
        }
        match fuse {
            [Fuse::LogOdds, Fuse::LogOdds] => go!(LogOdds, LogOdds),
            [Fuse::LogOdds, Fuse::Mean] => go!(LogOdds, Mean),
            [Fuse::LogOdds, Fuse::Latest] => go!(LogOdds, Latest),
            [Fuse::Mean, Fuse::LogOdds] => go!(Mean, LogOdds),
            [Fuse::Mean, Fuse::Mean] => go!(Mean, Mean),
            [Fuse::Mean, Fuse::Latest] => go!(Mean, Latest),
            [Fuse::Latest, Fuse::LogOdds] => go!(Latest, LogOdds),
            [Fuse::Latest, Fuse::Mean] => go!(Latest, Mean),
            [Fuse::Latest, Fuse::Latest] => go!(Latest, Latest),
        }
    }

    #[inline(always)]
    fn each<A: Rule, B: Rule, const TA: bool, const TB: bool>(
        &self,
        [sa, sb]: [&mut Sums; 2],
        rows: Range<usize>,
        cols: [usize; 2],
    ) {
        self.placer.runs(rows, cols, |r, on, f, d, ahead| {
            self.samples::<A, B, TA, TB>([&mut *sa, &mut *sb], r, on, f, d, ahead)
        });
    }

    /// [`Placer::samples`] for both layers: one position, index and
    /// prefetch a sample, two fusions; the latest times of layer a kept
    /// if `TA`, of layer b if `TB`.
    #[inline(always)]
    fn samples<A: Rule, B: Rule, const TA: bool, const TB: bool>(
        &self,
        [sa, sb]: [&mut Sums; 2],
        r: usize,
        cols: Range<usize>,
        f: [i64; 2],
        d: [i64; 2],
        ahead: isize,
    ) {
        let ([mut fx, mut fy], [dx, dy]) = (f, d);
        let (ca, cb): (&[Cell], &[Cell]) = (self.placer.cells, self.other);
        let gw = self.placer.grid[0];
        let (pa, pb) = (ca.as_ptr(), cb.as_ptr());
        let span = sa.span(r, cols);
        let mut at = || {
            let src = (fy >> FRAC) as usize * gw + (fx >> FRAC) as usize;
            fx += dx;
            fy += dy;
            let next = ahead.wrapping_add(src as isize);
            prefetch(pa.wrapping_offset(next));
            prefetch(pb.wrapping_offset(next));
            src
        };
        // One length for both (`worth`): one bounds check a sample.
        let n = ca.len().min(cb.len());
        let (ca, cb) = (&ca[..n], &cb[..n]);
        let a = sa.value[span.clone()]
            .iter_mut()
            .zip(&mut sa.count[span.clone()])
            .zip(&mut sa.last_s[span.clone()]);
        let b = sb.value[span.clone()]
            .iter_mut()
            .zip(&mut sb.count[span.clone()])
            .zip(&mut sb.last_s[span]);
        for (((va, na), ta), ((vb, nb), tb)) in a.zip(b) {
            let i = at();
            let (x, y) = (ca[i], cb[i]);
            A::fuse(va, &x, *ta);
            *na += u32::from(x.count);
            B::fuse(vb, &y, *tb);
            *nb += u32::from(y.count);
            if TA {
                *ta = ta.max(x.last_s);
            }
            if TB {
                *tb = tb.max(y.last_s);
            }
        }
    }
}

/// Whether layers `a` and `b` of one grid are worth placing together:
/// both observed, both keep their marked tiles, and the union of the
/// tiles is little more than the larger set ([`UNION`]).
fn worth(a: &LayerCells, b: &LayerCells) -> bool {
    let kept = |l: &LayerCells| l.observed > 0 && l.bounds.is_some() && !l.tiles.all();
    if !kept(a) || !kept(b) || a.cells.len() != b.cells.len() {
        return false;
    }
    let most = a.tiles.count().max(b.tiles.count());
    (a.tiles.union_count(&b.tiles) as f64) <= UNION * most as f64
}

/// A fusion rule for [`Pair`]'s loop: the arithmetic of
/// [`Placer::add`]'s closures, so that the sums are the same bit for bit.
trait Rule {
    /// Fuses source cell `c` into the sum `v`, whose latest time so far
    /// is `t` (read by [`Latest`] only, which always keeps the times).
    fn fuse(v: &mut f32, c: &Cell, t: f32);
}

/// [`Fuse::LogOdds`].
struct LogOdds;

/// [`Fuse::Mean`].
struct Mean;

/// [`Fuse::Latest`].
struct Latest;

impl Rule for LogOdds {
    #[inline(always)]
    fn fuse(v: &mut f32, c: &Cell, _: f32) {
        *v += c.value;
    }
}

impl Rule for Mean {
    #[inline(always)]
    fn fuse(v: &mut f32, c: &Cell, _: f32) {
        *v += c.value * c.count as f32;
    }
}

impl Rule for Latest {
    #[inline(always)]
    fn fuse(v: &mut f32, c: &Cell, t: f32) {
        if c.last_s >= t {
            *v = c.value;
        }
    }
}
