//! Loop-closure search: where, within a window around the current
//! estimate, does a scan fit an older submap best? A branch-and-bound
//! correlative search over a multi-resolution grid (Olson 2009; the
//! "fast correlative scan matcher" of Cartographer, Hess et al. 2016),
//! which finds the best-scoring pose on the discretised window exactly,
//! without scoring every cell of it. The winner is then refined by ICP
//! ([`super::icp`]), whose view-direction rule the grid does not know.
//!
//! Beyond the paper, whose SLAM has no loop closure: see [`super::graph`].
//!
//! The grid: each surface cell of the submap scores 1, its neighbours
//! within two cells a Gaussian of the distance (the scan is discretised, so
//! a point a little off its surface still counts). Level k holds, per cell,
//! the maximum of level 0 over the 2ᵏ×2ᵏ block it starts: an upper bound
//! for every pose whose offset lies in that block.

use crate::pose::{Pose, wrap_angle};

use super::submap::Submap;

/// Search settings (`[slam.loop_closure]`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoopClosureConfig {
    /// Search for loop closures at all (off: scan matching alone).
    pub enabled: bool,
    /// Search every this many scans.
    pub every_n_scans: usize,
    /// Finished submaps whose origin lies within this of the estimate are
    /// searched, metres.
    pub search_radius_m: f64,
    /// Half the linear search window, metres.
    pub window_m: f64,
    /// Half the angular search window, degrees.
    pub window_deg: f64,
    /// Grid resolution of the search, metres.
    pub resolution_m: f64,
    /// Levels of the branch-and-bound grid (the coarsest block is
    /// 2^levels cells).
    pub levels: usize,
    /// Lowest mean score (0..1) for a candidate.
    pub min_score: f64,
    /// Lowest share of the scan that ICP must associate when refining.
    pub min_icp_ratio: f64,
    /// Points of the scan kept for the search (evenly decimated).
    pub max_points: usize,
    /// The angular step moves a point this far away by one cell, metres
    /// (farther points move more: the refinement takes the rest).
    pub step_range_m: f64,
    /// Optimize the graph after this many new loop closures.
    pub optimize_every: usize,
    /// A submap that gained a loop closure is not searched again for this
    /// many graph nodes (its constraint already holds the graph there).
    pub cooldown_nodes: usize,
    /// Submaps searched per search at most, nearest first.
    pub max_submaps_per_search: usize,
    /// A loop closure's residual, in its standard deviations, beyond
    /// which its pull stops growing (the graph's Huber threshold on robust
    /// edges). Cartographer's `huber_scale` is 10 too. At 1, a genuine
    /// closure correcting metres of drift along a warehouse aisle (every
    /// closure says σ 2 cm, the scan-in-submap chain claims as much) pulled
    /// with a fiftieth of its weight and was then dropped as an outlier:
    /// `tests/map.rs::after_loop_closures_the_walls_of_both_passes_coincide`,
    /// five seeds: the second pass's walls on the first's 0.885 against
    /// 0.824 on average; the scenarios' and the real logs' SLAM scores
    /// unchanged or better.
    pub huber_sigma: f64,
    /// After an optimization, a loop closure whose residual exceeds this
    /// many of its standard deviations is dropped.
    pub outlier_sigma: f64,
    /// Search grids kept (one per recently searched submap; each costs
    /// its area / resolution² × (levels + 1) bytes).
    pub grid_cache: usize,
    /// A candidate becomes a loop closure only when a second one against
    /// the same submap, within `confirm_within_nodes` graph nodes, implies
    /// the same correction of the graph within `confirm_m` and
    /// `confirm_deg` ([`consistent`]); 0 m: every candidate is taken.
    pub confirm_m: f64,
    /// See `confirm_m`, degrees.
    pub confirm_deg: f64,
    /// See `confirm_m`.
    pub confirm_within_nodes: usize,
    /// A match is ambiguous, and no loop closure, when a pose of the
    /// window at least this far from it (in x or y, metres), and nearer
    /// the prediction, scores at least `ambiguity_ratio` of its score; 0:
    /// every match is taken. On the warehouse drift lap
    /// (`tests/map.rs::after_loop_closures_the_walls_of_both_passes_coincide`,
    /// seeds 1-5) the scenario's walls after re-stitching 0.926 -> 0.946
    /// on average, the worst seed 0.848 -> 0.906; the real logs within
    /// half a millimetre. Only rivals nearer the prediction count:
    /// rejecting every near-tie broke FR079 (0.041 -> 0.17 m), whose
    /// corridors' doors make its true closures tie too.
    pub ambiguity_m: f64,
    /// See `ambiguity_m`, 0..=1.
    pub ambiguity_ratio: f64,
}

impl Default for LoopClosureConfig {
    fn default() -> Self {
        LoopClosureConfig {
            enabled: true,
            every_n_scans: 5,
            search_radius_m: 10.0,
            window_m: 3.0,
            window_deg: 25.0,
            resolution_m: 0.1,
            levels: 6,
            min_score: 0.65,
            min_icp_ratio: 0.6,
            max_points: 120,
            step_range_m: 10.0,
            optimize_every: 4,
            cooldown_nodes: 10,
            max_submaps_per_search: 8,
            huber_sigma: 10.0,
            outlier_sigma: 25.0,
            grid_cache: 128,
            confirm_m: 0.5,
            confirm_deg: 5.0,
            confirm_within_nodes: 20,
            ambiguity_m: 1.0,
            ambiguity_ratio: 0.95,
        }
    }
}

/// Whether two loop-closure candidates against one submap agree: each
/// says where its node lies in the submap's frame (`measured`), the graph
/// says where it lies now (`estimated`). Taking the first measurement and
/// the graph's motion from the first node to the second predicts the
/// second measurement; it must agree within `max_m` and `max_rad` (at the
/// second node, so that a small rotation does not count by the distance
/// to the submap's origin). Beyond Cartographer, which takes every
/// candidate above its score: a scan can fit a wrong place of a repetitive
/// building well (Killian's corridors gave a false closure of metres),
/// but two scans taken apart rarely fit the same wrong place consistently
/// with the motion between them; a true closure repeats.
pub fn consistent(a: (&Pose, &Pose), b: (&Pose, &Pose), max_m: f64, max_rad: f64) -> bool {
    let motion = b.1.relative_to(a.1);
    let predicted = a.0.compose(&motion);
    let d = predicted.relative_to(b.0);
    d.x.hypot(d.y) <= max_m && wrap_angle(d.yaw).abs() <= max_rad
}

/// A preference for poses near the initial guess: a candidate's score is
/// multiplied by exp(−((Δt·`per_m`)² + (Δθ·`per_rad`)²)), as Cartographer's
/// real-time correlative matcher does. Where the geometry leaves a
/// direction free (a featureless corridor along its axis) every offset
/// scores alike and the bare search would take whichever it met first, up
/// to the window's edge; with the prior the guess keeps that direction.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Prior {
    /// Cost per metre of offset.
    pub per_m: f64,
    /// Cost per radian of offset.
    pub per_rad: f64,
}

impl Prior {
    /// No preference: the loop-closure search, which must find the pose
    /// anywhere in its window.
    pub const NONE: Prior = Prior {
        per_m: 0.0,
        per_rad: 0.0,
    };

    fn factor(&self, dt_m: f64, dyaw: f64) -> f64 {
        if self.per_m == 0.0 && self.per_rad == 0.0 {
            return 1.0;
        }
        (-((dt_m * self.per_m).powi(2) + (dyaw * self.per_rad).powi(2))).exp()
    }
}

/// The multi-resolution grid of one submap (its frame).
#[derive(Debug, Clone)]
pub struct SearchGrid {
    res: f64,
    origin: [f64; 2],
    w: usize,
    h: usize,
    /// `levels[k][y * w + x]`, 0..=255.
    levels: Vec<Vec<u8>>,
    /// The submap version it was built from.
    pub version: u64,
}

impl SearchGrid {
    /// Builds the grid of `submap` (its index must be built).
    pub fn build(submap: &Submap, res: f64, levels: usize) -> SearchGrid {
        let pts = submap.built_index().points();
        let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
        for p in pts {
            lo[0] = lo[0].min(p.x as f64);
            lo[1] = lo[1].min(p.y as f64);
            hi[0] = hi[0].max(p.x as f64);
            hi[1] = hi[1].max(p.y as f64);
        }
        if pts.is_empty() {
            lo = [0.0; 2];
            hi = [0.0; 2];
        }
        let margin = 3.0 * res;
        let origin = [lo[0] - margin, lo[1] - margin];
        let w = (((hi[0] - lo[0]) + 2.0 * margin) / res).ceil() as usize + 1;
        let h = (((hi[1] - lo[1]) + 2.0 * margin) / res).ceil() as usize + 1;
        let mut base = vec![0u8; w * h];
        // Gaussian of the distance in cells, σ = 1 cell.
        let kernel: [[u8; 5]; 5] = std::array::from_fn(|dy| {
            std::array::from_fn(|dx| {
                let d2 = ((dx as f64 - 2.0).powi(2) + (dy as f64 - 2.0).powi(2)) / 2.0;
                (255.0 * (-d2).exp()).round() as u8
            })
        });
        for p in pts {
            let cx = ((p.x as f64 - origin[0]) / res) as usize;
            let cy = ((p.y as f64 - origin[1]) / res) as usize;
            for (ky, row) in kernel.iter().enumerate() {
                let y = (cy + ky).wrapping_sub(2);
                if y >= h {
                    continue;
                }
                for (kx, &v) in row.iter().enumerate() {
                    let x = (cx + kx).wrapping_sub(2);
                    if x < w {
                        let c = &mut base[y * w + x];
                        *c = (*c).max(v);
                    }
                }
            }
        }
        let mut all = Vec::with_capacity(levels + 1);
        all.push(base);
        let mut rows = vec![0u8; w * h];
        for k in 1..=levels {
            let prev = &all[k - 1];
            let step = 1usize << (k - 1);
            // Separable: the max over [x, x + step] along each row, then
            // over [y, y + step] down the columns, as slices the compiler
            // vectorises (the grid is rebuilt every few scans).
            for (src, dst) in prev.chunks_exact(w).zip(rows.chunks_exact_mut(w)) {
                dst.copy_from_slice(src);
                if step < w {
                    for (d, &s) in dst[..w - step].iter_mut().zip(&src[step..]) {
                        *d = (*d).max(s);
                    }
                }
            }
            let mut next = rows.clone();
            if step < h {
                for (d, &s) in next[..(h - step) * w].iter_mut().zip(&rows[step * w..]) {
                    *d = (*d).max(s);
                }
            }
            all.push(next);
        }
        SearchGrid {
            res,
            origin,
            w,
            h,
            levels: all,
            version: submap.version,
        }
    }

    /// Bytes held.
    pub fn bytes(&self) -> usize {
        self.levels.iter().map(Vec::len).sum()
    }

    /// The best pose (submap frame) of `points` (robot frame) within the
    /// window around `initial` (submap frame), with its mean score 0..1,
    /// if any scores at least `min_score` (scores weighted by `prior`) and
    /// no rival place makes it ambiguous ([`LoopClosureConfig::ambiguity_m`];
    /// counted in `scratch.ambiguous`).
    pub fn search(
        &self,
        points: &[[f64; 2]],
        initial: &Pose,
        cfg: &LoopClosureConfig,
        prior: Prior,
        scratch: &mut SearchScratch,
    ) -> Option<(Pose, f64)> {
        if points.is_empty() {
            return None;
        }
        let depth = self.levels.len() - 1;
        let max_r = points
            .iter()
            .map(|p| (p[0] * p[0] + p[1] * p[1]).sqrt())
            .fold(0.0, f64::max)
            .min(cfg.step_range_m)
            .max(self.res);
        // The angle that moves the farthest point by one cell.
        let dtheta = (1.0 - self.res * self.res / (2.0 * max_r * max_r))
            .clamp(-1.0, 1.0)
            .acos();
        let n_theta = (cfg.window_deg.to_radians() / dtheta).ceil() as i64;
        let n_lin = (cfg.window_m / self.res).ceil() as i64;
        let top = 1i64 << depth;
        scratch.cells.clear();
        scratch.linear.clear();
        scratch.rotated.clear();
        scratch.candidates.clear();
        scratch.n_points = points.len();
        let (w, h) = (self.w as i64, self.h as i64);
        // Each angle's scan, discretised relative to the initial position
        // and sorted once by what every offset in the window makes of a
        // point: on the grid for all (a linear index: one add and one load
        // per score), off it for all (dropped: it scores 0 everywhere), or
        // either (clamped per score).
        for a in -n_theta..=n_theta {
            let yaw = initial.yaw + a as f64 * dtheta;
            let (s, c) = yaw.sin_cos();
            let (lin, amb) = (scratch.linear.len(), scratch.cells.len());
            for p in points {
                let x = initial.x + c * p[0] - s * p[1];
                let y = initial.y + s * p[0] + c * p[1];
                let cell = [
                    floor_i64((x - self.origin[0]) / self.res),
                    floor_i64((y - self.origin[1]) / self.res),
                ];
                let inside = |v: i64, n: i64| v - n_lin >= 0 && v + n_lin < n;
                let outside = |v: i64, n: i64| v + n_lin <= -top || v - n_lin >= n;
                if inside(cell[0], w) && inside(cell[1], h) {
                    scratch.linear.push(cell[1] * w + cell[0]);
                } else if !(outside(cell[0], w) || outside(cell[1], h)) {
                    scratch.cells.push(cell);
                }
            }
            scratch.rotated.push(Rotated {
                yaw,
                dyaw: a as f64 * dtheta,
                linear: lin..scratch.linear.len(),
                clamped: amb..scratch.cells.len(),
            });
        }
        for (ai, _) in scratch.rotated.iter().enumerate() {
            let mut ox = -n_lin;
            while ox <= n_lin {
                let mut oy = -n_lin;
                while oy <= n_lin {
                    scratch.candidates.push(Candidate {
                        angle: ai,
                        ox,
                        oy,
                        score: 0.0,
                    });
                    oy += top;
                }
                ox += top;
            }
        }
        let mut cands = std::mem::take(&mut scratch.candidates);
        for c in &mut cands {
            c.score = self.score(depth, scratch, c, &prior);
        }
        cands.sort_by(|a, b| b.score.total_cmp(&a.score));
        let mut best = Candidate {
            angle: 0,
            ox: 0,
            oy: 0,
            score: cfg.min_score,
        };
        let mut found = false;
        self.branch(
            depth, &cands, scratch, &prior, &mut best, &mut found, n_lin, None,
        );
        if found && cfg.ambiguity_m > 0.0 {
            // Beyond Cartographer, which takes the best match: where
            // another place of the window, nearer the prediction, fits
            // almost as well (a warehouse aisle's racks, a corridor's
            // doors), the scan cannot tell the two apart, and taking the
            // farther is a bet against the graph's estimate; a false
            // closure of metres along an aisle came so. The rival search
            // starts at the ambiguity bound, so it prunes nearly all.
            let r = (cfg.ambiguity_m / self.res).ceil() as i64;
            let mut rival = Candidate {
                score: best.score * cfg.ambiguity_ratio,
                ..best
            };
            let mut ambiguous = false;
            let away = Some(Away {
                ox: best.ox,
                oy: best.oy,
                r,
            });
            self.branch(
                depth,
                &cands,
                scratch,
                &prior,
                &mut rival,
                &mut ambiguous,
                n_lin,
                away,
            );
            if ambiguous {
                scratch.candidates = cands;
                scratch.ambiguous += 1;
                return None;
            }
        }
        scratch.candidates = cands;
        if !found {
            return None;
        }
        let yaw = scratch.rotated[best.angle].yaw;
        Some((
            Pose::new(
                initial.x + best.ox as f64 * self.res,
                initial.y + best.oy as f64 * self.res,
                wrap_angle(yaw),
            ),
            best.score,
        ))
    }

    #[allow(clippy::too_many_arguments)]
    fn branch(
        &self,
        level: usize,
        cands: &[Candidate],
        scratch: &SearchScratch,
        prior: &Prior,
        best: &mut Candidate,
        found: &mut bool,
        n_lin: i64,
        away: Option<Away>,
    ) {
        for c in cands {
            if c.score <= best.score {
                // Sorted: no later candidate can beat it either.
                break;
            }
            if level == 0 {
                if away.is_some_and(|a| !a.rivals(c)) {
                    continue;
                }
                *best = *c;
                *found = true;
                continue;
            }
            let half = 1i64 << (level - 1);
            let mut kids = Vec::with_capacity(4);
            for (dx, dy) in [(0, 0), (half, 0), (0, half), (half, half)] {
                let (ox, oy) = (c.ox + dx, c.oy + dy);
                if ox > n_lin || oy > n_lin {
                    continue;
                }
                let mut k = Candidate { ox, oy, ..*c };
                k.score = self.score(level - 1, scratch, &k, prior);
                kids.push(k);
            }
            kids.sort_by(|a, b| b.score.total_cmp(&a.score));
            self.branch(level - 1, &kids, scratch, prior, best, found, n_lin, away);
        }
    }

    /// The mean grid value of candidate `c` at `level`, times the prior's
    /// factor at the block's offset nearest the guess: at a coarse level
    /// both are upper bounds over the block, so the search stays exact.
    fn score(&self, level: usize, scratch: &SearchScratch, c: &Candidate, prior: &Prior) -> f64 {
        let r = &scratch.rotated[c.angle];
        let grid = &self.levels[level];
        // A block starting left of (or below) the grid still covers its
        // first cells: the block at 0 bounds it.
        let reach = 1i64 << level;
        let nearest = |o: i64| 0i64.clamp(o, o + reach - 1) as f64;
        let (nx, ny) = (nearest(c.ox), nearest(c.oy));
        let factor = prior.factor((nx * nx + ny * ny).sqrt() * self.res, r.dyaw);
        let base = c.oy * self.w as i64 + c.ox;
        let mut sum = 0u32;
        for &i in &scratch.linear[r.linear.clone()] {
            sum += grid.get((i + base) as usize).copied().unwrap_or(0) as u32;
        }
        let clamp = |v: i64, n: usize| -> Option<usize> {
            if v >= n as i64 || v <= -reach {
                None
            } else {
                Some(v.max(0) as usize)
            }
        };
        for cell in &scratch.cells[r.clamped.clone()] {
            if let (Some(x), Some(y)) =
                (clamp(cell[0] + c.ox, self.w), clamp(cell[1] + c.oy, self.h))
            {
                sum += grid[y * self.w + x] as u32;
            }
        }
        factor * sum as f64 / (255.0 * scratch.n_points as f64)
    }
}

/// The square of offsets (in search cells) around a match that count as
/// the same place, the match's own offset from the prediction bounding
/// a rival's.
#[derive(Debug, Clone, Copy)]
struct Away {
    ox: i64,
    oy: i64,
    r: i64,
}

impl Away {
    /// Whether leaf `c` is another place, nearer the prediction.
    fn rivals(&self, c: &Candidate) -> bool {
        let other = (c.ox - self.ox).abs() > self.r || (c.oy - self.oy).abs() > self.r;
        other && c.ox * c.ox + c.oy * c.oy < self.ox * self.ox + self.oy * self.oy
    }
}

#[derive(Debug, Clone, Copy)]
struct Candidate {
    angle: usize,
    ox: i64,
    oy: i64,
    score: f64,
}

/// One angle of a search: its points' cells in `SearchScratch`.
#[derive(Debug, Clone)]
struct Rotated {
    yaw: f64,
    /// Its offset from the guess's yaw.
    dyaw: f64,
    /// Its range in `SearchScratch::linear`.
    linear: std::ops::Range<usize>,
    /// Its range in `SearchScratch::cells`.
    clamped: std::ops::Range<usize>,
}

/// Buffers a search reuses.
#[derive(Debug, Default)]
pub struct SearchScratch {
    cells: Vec<[i64; 2]>,
    /// Cells on the grid at every offset, as `y * w + x`.
    linear: Vec<i64>,
    /// The points each angle places.
    n_points: usize,
    rotated: Vec<Rotated>,
    candidates: Vec<Candidate>,
    /// Searches that found a match and rejected it as ambiguous (see
    /// [`LoopClosureConfig::ambiguity_m`]), over this scratch's life.
    pub ambiguous: u64,
}

/// `x.floor() as i64`, to the bit (saturating, NaN to 0), without the
/// call to libm's `floor` that x86-64's baseline (no SSE4.1 `roundsd`)
/// makes of it: 2 % of a replay, every point at every search angle.
#[inline(always)]
fn floor_i64(x: f64) -> i64 {
    let t = x as i64;
    if (t as f64) > x {
        t.saturating_sub(1)
    } else {
        t
    }
}

#[cfg(test)]
mod tests;
