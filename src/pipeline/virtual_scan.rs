//! Virtual 2D scan from the organized VLP-16 rotation (paper section II-A,
//! after [17]): per azimuth bin, the nearest obstacle point whose height
//! lies in the robot's band [z_min, z_max], with a "no return" flag per bin
//! (the Type II candidates). Pure, over preallocated buffers.

use vlp16::packet::LASERS;
use vlp16::rotation::Rotation;

use crate::pose::Pose;

/// Virtual scan settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VirtualScanConfig {
    /// Lowest obstacle height, LiDAR frame.
    pub z_min_m: f32,
    /// Highest obstacle height, LiDAR frame.
    pub z_max_m: f32,
    /// Angular bins over 360°.
    pub bins: usize,
    /// Points closer than this are the robot itself.
    pub min_range_m: f32,
    /// Returns up to this far behind a bin's nearest belong to its surface
    /// (for the height the surface reaches, [`Scan2d::top_z`]).
    pub surface_depth_m: f32,
    /// Returns within this of a bin's nearest (in plan range) are the same
    /// surface seen by another laser or firing ([`Scan2d::support`]).
    pub surface_tolerance_m: f32,
}

impl Default for VirtualScanConfig {
    fn default() -> Self {
        VirtualScanConfig {
            z_min_m: -0.45,
            z_max_m: 0.6,
            bins: 720,
            min_range_m: 0.3,
            surface_depth_m: 0.3,
            surface_tolerance_m: 0.05,
        }
    }
}

/// One 2D scan in the LiDAR frame: bin i covers angles
/// [−π + i·Δ, −π + (i+1)·Δ), Δ = 2π / bins.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Scan2d {
    /// Range in the xy plane per bin (NaN: no return).
    pub range: Vec<f32>,
    /// The chosen point per bin (x, y, z).
    pub point: Vec<[f32; 3]>,
    /// No point in the height band at this bin.
    pub no_return: Vec<bool>,
    /// The highest return (z, LiDAR frame) on the bin's nearest surface:
    /// where the obstacle ends above. Infinite where it may go on above
    /// what the LiDAR saw (its top laser still hit it) or is unknown
    /// (radar).
    pub top_z: Vec<f32>,
    /// Returns (any laser, any height) within `surface_tolerance_m` of the
    /// bin's nearest, itself included: a wall or a post is hit by several
    /// lasers at one plan range, an aerosol echo by one. `u8::MAX` where it
    /// is not counted (a radar scan, a scan built by hand).
    pub support: Vec<u8>,
    /// Working memory of [`virtual_scan_moving`].
    pub placed: Scratch,
}

impl Scan2d {
    /// Bins.
    pub fn len(&self) -> usize {
        self.range.len()
    }

    /// Whether there are no bins.
    pub fn is_empty(&self) -> bool {
        self.range.is_empty()
    }

    /// Centre angle of bin `i`.
    pub fn angle(&self, i: usize) -> f32 {
        let d = std::f32::consts::TAU / self.len() as f32;
        -std::f32::consts::PI + (i as f32 + 0.5) * d
    }

    /// Resets to `bins` empty bins (no allocation once sized).
    pub fn reset(&mut self, bins: usize) {
        self.range.clear();
        self.range.resize(bins, f32::NAN);
        self.point.clear();
        self.point.resize(bins, [f32::NAN; 3]);
        self.no_return.clear();
        self.no_return.resize(bins, true);
        self.top_z.clear();
        self.top_z.resize(bins, f32::INFINITY);
        self.support.clear();
        self.support.resize(bins, u8::MAX);
    }

    /// The bin of a bearing in [−π, π] (an atan2), without the
    /// wrapping of [`Scan2d::bin_of`]; `per_rad` is bins / 2π.
    #[inline]
    fn bin_of_bearing(&self, bearing: f32, per_rad: f32) -> usize {
        (((bearing + std::f32::consts::PI) * per_rad) as usize).min(self.len() - 1)
    }

    /// The bin of an angle.
    pub fn bin_of(&self, angle: f32) -> usize {
        let n = self.len();
        let f = (angle + std::f32::consts::PI) / std::f32::consts::TAU;
        ((f.rem_euclid(1.0) * n as f32) as usize).min(n - 1)
    }
}

/// Builds the virtual scan of a rotation into `out`, as if the LiDAR had
/// stood still.
pub fn virtual_scan(r: &Rotation, cfg: &VirtualScanConfig, out: &mut Scan2d) {
    virtual_scan_moving(r, cfg, |_| Pose::default(), out);
}

/// Builds the virtual scan of a rotation taken while the robot moved:
/// `motion(t_us)` is the LiDAR's pose `t_us` after the rotation's first
/// firing, in the LiDAR frame at the reference instant (the rotation's
/// middle, for the pipeline), taken at each column's first return. Every
/// column is moved by its own pose, so a robot turning at 45 °/s does not
/// smear its 0.1 s rotation over 4.5° (beyond the paper, which takes each
/// rotation as a snapshot).
pub fn virtual_scan_moving(
    r: &Rotation,
    cfg: &VirtualScanConfig,
    motion: impl Fn(f32) -> Pose,
    out: &mut Scan2d,
) {
    out.reset(cfg.bins.max(1));
    let min2 = cfg.min_range_m * cfg.min_range_m;
    // A cell moved by the motion at its time, with its squared range and
    // its bin; `None` when it is the robot itself. The columns of a few
    // milliseconds share one pose of the motion: its sine and cosine are
    // taken once per pose, not per point (with the arctangent they were
    // 40 % of a replay's time).
    let mut mover = Mover::default();
    let per_rad = out.len() as f32 / std::f32::consts::TAU;
    // Each cell is placed once (its pose, bin and range) and kept for the
    // surface pass below, which needs every bin's nearest first.
    let Scratch { placed, edges } = &mut out.placed;
    let mut placed = std::mem::take(placed);
    let mut edges = std::mem::take(edges);
    placed.clear();
    placed.reserve(r.points());
    bin_edges(out.len(), &mut edges);
    for col in 0..r.columns() {
        let cells = r.column_cells(col);
        // One pose per column: its lasers fire within 55 µs, the motion
        // is sampled every few milliseconds.
        let Some(first) = cells.iter().find(|c| c.valid) else {
            continue;
        };
        mover.set(motion(first.time_offset_us));
        // The column's returns share a bearing but for the motion's
        // parallax: the bin of the one before, if the point lies between
        // its edges (held here, two cross products), saves the
        // arctangent. The zero edges of no bin hold no point.
        let (mut b, mut lo, mut hi) = (0usize, [0.0f32; 2], [0.0f32; 2]);
        for c in cells {
            if !c.valid {
                continue;
            }
            let (x, y) = mover.apply(c.x, c.y);
            let d2 = x * x + y * y;
            if d2 < min2 {
                continue;
            }
            if !(lo[0] * y - lo[1] * x >= 0.0 && hi[0] * y - hi[1] * x < 0.0) {
                b = out.bin_of_bearing(fast_atan2(y, x), per_rad);
                (lo, hi) = match (edges.get(b), edges.get(b + 1)) {
                    (Some(l), Some(h)) => (*l, *h),
                    _ => ([0.0; 2], [0.0; 2]),
                };
            }
            let d = d2.sqrt();
            placed.push(Placed {
                bin: b as u32,
                d,
                z: c.z,
                top: c.ring >= (LASERS - 1) as u8,
            });
            if c.z < cfg.z_min_m || c.z > cfg.z_max_m {
                continue;
            }
            if out.no_return[b] || d < out.range[b] {
                out.range[b] = d;
                out.point[b] = [x, y, c.z];
                out.no_return[b] = false;
            }
        }
    }
    // Beyond the paper: how high each bin's surface reaches, so that
    // temperature mapping's vertical segment (Fig. 4) can stop at a low
    // obstacle's top instead of reading what the camera sees over it (a
    // hot object behind a desk). Returns of any height count; a surface
    // that the top laser still hits may go on above.
    for b in 0..out.len() {
        if !out.no_return[b] {
            out.top_z[b] = f32::NEG_INFINITY;
            out.support[b] = 0;
        }
    }
    for p in &placed {
        let (b, d) = (p.bin as usize, p.d);
        if out.no_return[b] || d > out.range[b] + cfg.surface_depth_m {
            continue;
        }
        // Beyond the paper: the support of the bin's surface, so that the
        // SLAM scan can tell a surface from an aerosol echo that happens to
        // lie within the fusion margin of the radar's range ([`super::fusion`]).
        if d <= out.range[b] + cfg.surface_tolerance_m {
            out.support[b] = out.support[b].saturating_add(1);
        }
        out.top_z[b] = if p.top {
            f32::INFINITY
        } else {
            out.top_z[b].max(p.z)
        };
    }
    out.placed = Scratch { placed, edges };
}

/// The unit vectors of the bins' edges, −π + k·2π/bins for k in
/// 0..=bins (kept while the bin count is the same).
fn bin_edges(bins: usize, edges: &mut Vec<[f32; 2]>) {
    if edges.len() == bins + 1 {
        return;
    }
    edges.clear();
    edges.extend((0..=bins).map(|k| {
        let a = -std::f64::consts::PI + k as f64 * std::f64::consts::TAU / bins as f64;
        [a.cos() as f32, a.sin() as f32]
    }));
}

/// One return placed by [`virtual_scan_moving`]: its bin, plan range and
/// height, and whether the top laser fired it.
#[derive(Debug, Clone, Copy)]
struct Placed {
    bin: u32,
    d: f32,
    z: f32,
    top: bool,
}

/// The placed returns of the last scan and the bins' edges, buffers kept
/// between scans (no allocation per rotation once grown); not part of
/// what a scan is, so it compares equal whatever it holds.
#[derive(Debug, Clone, Default)]
pub struct Scratch {
    placed: Vec<Placed>,
    edges: Vec<[f32; 2]>,
}

impl PartialEq for Scratch {
    fn eq(&self, _: &Scratch) -> bool {
        true
    }
}

/// A pose with its sine and cosine, kept while it is the same pose.
struct Mover {
    pose: Pose,
    s: f64,
    c: f64,
    identity: bool,
}

impl Default for Mover {
    fn default() -> Mover {
        Mover {
            pose: Pose::default(),
            s: 0.0,
            c: 1.0,
            identity: true,
        }
    }
}

impl Mover {
    #[inline]
    fn set(&mut self, p: Pose) {
        if p != self.pose {
            (self.s, self.c) = p.yaw.sin_cos();
            self.identity = p == Pose::default();
            self.pose = p;
        }
    }

    /// [`Pose::apply`], bit for bit, with the sine and cosine kept.
    #[inline]
    fn apply(&self, x: f32, y: f32) -> (f32, f32) {
        if self.identity {
            return (x, y);
        }
        let (x, y) = (x as f64, y as f64);
        (
            (self.pose.x + self.c * x - self.s * y) as f32,
            (self.pose.y + self.s * x + self.c * y) as f32,
        )
    }
}

/// atan2 to within 1e-5 rad (a minimax polynomial on [0, 1] and the
/// octant folded in): a bin is 0.5°, 900 times wider, and libm's atan2f
/// was a quarter of the virtual scan's time. Same signs and quadrants as
/// `f32::atan2` away from the axes' zeros, which the range limit excludes.
#[inline]
pub fn fast_atan2(y: f32, x: f32) -> f32 {
    use std::f32::consts::{FRAC_PI_2, PI};
    let (ax, ay) = (x.abs(), y.abs());
    let (mn, mx) = if ax < ay { (ax, ay) } else { (ay, ax) };
    if mx == 0.0 {
        return 0.0;
    }
    let a = mn / mx;
    let s = a * a;
    let mut r = ((((-0.013_480_47 * s + 0.057_477_314) * s - 0.121_239_07) * s + 0.195_635_38) * s
        - 0.332_994_57)
        * s
        * a
        + a;
    if ay > ax {
        r = FRAC_PI_2 - r;
    }
    if x < 0.0 {
        r = PI - r;
    }
    if y < 0.0 { -r } else { r }
}

#[cfg(test)]
mod tests {
    #[test]
    fn fast_atan2_is_within_its_bound_all_around() {
        let mut worst = 0.0f32;
        for k in 0..100_000 {
            let t = -std::f32::consts::PI + k as f32 * 6.283e-5;
            for r in [0.3f32, 7.0, 120.0] {
                let (y, x) = (r * t.sin(), r * t.cos());
                worst = worst.max((fast_atan2(y, x) - y.atan2(x)).abs());
            }
        }
        assert!(worst < 2e-5, "{worst}");
        assert_eq!(fast_atan2(0.0, 0.0), 0.0);
        assert!((fast_atan2(0.0, -1.0) - std::f32::consts::PI).abs() < 1e-6);
    }

    use super::*;
    use crate::sim::scenario::Scenario;

    /// Each bin holds the nearest in-band return whose bearing (libm's
    /// atan2) falls in it, moved or not: the bin shared along a column
    /// is only a shortcut. Returns within 1e-5 rad of an edge may go
    /// either way.
    #[test]
    fn every_bin_holds_the_nearest_return_on_its_bearing() {
        let s = scenario("[robot]\nwaypoints = [[0, 0], [3, 2]]\nspeed_mps = 0.8");
        let r = &crate::sim::samples::rotations(&s, 3, 2)[1];
        let cfg = VirtualScanConfig::default();
        let turn = Pose::new(0.02, -0.01, 0.05);
        for motion in [Pose::default(), turn] {
            // The motion grows over the rotation's 0.1 s.
            let at = |t: f32| {
                let k = f64::from(t) / 1e5;
                Pose::new(motion.x * k, motion.y * k, motion.yaw * k)
            };
            let mut out = Scan2d::default();
            virtual_scan_moving(r, &cfg, at, &mut out);
            let n = out.len();
            let delta = std::f32::consts::TAU / n as f32;
            let mut nearest = vec![f32::INFINITY; n];
            let mut ambiguous = vec![false; n];
            for col in 0..r.columns() {
                let cells = r.column_cells(col);
                let Some(first) = cells.iter().find(|c| c.valid) else {
                    continue;
                };
                let m = at(first.time_offset_us);
                for c in cells.iter().filter(|c| c.valid) {
                    let [x, y] = m.apply([c.x as f64, c.y as f64]).map(|v| v as f32);
                    let d = x.hypot(y);
                    if d < cfg.min_range_m || c.z < cfg.z_min_m || c.z > cfg.z_max_m {
                        continue;
                    }
                    let f = (y.atan2(x) + std::f32::consts::PI) / delta;
                    let b = (f as usize).min(n - 1);
                    let edge = (f - f.round()).abs() * delta < 1e-5;
                    ambiguous[b] |= edge;
                    ambiguous[(b + 1) % n] |= edge;
                    ambiguous[(b + n - 1) % n] |= edge;
                    nearest[b] = nearest[b].min(d);
                }
            }
            let mut checked = 0;
            for b in (0..n).filter(|&b| !ambiguous[b]) {
                if nearest[b].is_finite() {
                    assert!((out.range[b] - nearest[b]).abs() < 1e-4, "bin {b}");
                    checked += 1;
                } else {
                    assert!(out.no_return[b], "bin {b}");
                }
            }
            assert!(checked > n / 2, "{checked} of {n}");
        }
    }

    fn scenario(extra: &str) -> Scenario {
        toml::from_str(&format!(
            r#"
name = "t"
walls = [
  {{ from = [-5, -5], to = [5, -5] }}, {{ from = [5, -5], to = [5, 5] }},
  {{ from = [5, 5], to = [-5, 5] }}, {{ from = [-5, 5], to = [-5, -5] }},
]
boxes = [ {{ name = "desk", center = [2.0, 0.0], size = [0.6, 1.6, 0.75] }} ]
[sensors.lidar]
mount = {{ x = 0.0, z = 0.6 }}
range_noise_m = 0.0
{extra}
"#
        ))
        .unwrap()
    }

    /// The desk ahead ends at its top (0.75 m, 0.15 m above the LiDAR);
    /// a wall the top laser still hits may go on above.
    #[test]
    fn each_bin_knows_where_its_surface_ends_above() {
        let s = scenario("[robot]\nwaypoints = [[0, 0]]\nspeed_mps = 0");
        let r = &crate::sim::samples::rotations(&s, 1, 1)[0];
        let mut out = Scan2d::default();
        virtual_scan(r, &VirtualScanConfig::default(), &mut out);
        let desk = out.bin_of(0.0);
        assert!((out.range[desk] - 1.7).abs() < 0.05, "{}", out.range[desk]);
        let top = out.top_z[desk];
        assert!(
            top > 0.15 - 1.7 * 2f32.to_radians().tan() - 0.02 && top <= 0.151,
            "desk top {top}"
        );
        let wall = out.bin_of(std::f32::consts::FRAC_PI_2);
        assert!(out.top_z[wall].is_infinite(), "{}", out.top_z[wall]);
        // A wall 5 m away, floor to ceiling: every laser of the bin's
        // firings returns from it.
        assert!(out.support[wall] >= 16, "{}", out.support[wall]);
        assert!(out.support[desk] >= 4, "{}", out.support[desk]);
    }

    /// A robot turning on the spot at 90 °/s sweeps a wall 9° across one
    /// rotation; moved by its motion, the wall is straight again.
    #[test]
    fn a_turning_robots_rotation_is_de_skewed() {
        let s = scenario(
            "[robot]\ncircle_center = [0, 0]\ncircle_radius_m = 0.001\nspeed_mps = 0.00157\n",
        );
        let r = &crate::sim::samples::rotations(&s, 1, 2)[1];
        let t0 = r.stamp.device_us_past_hour as f64 * 1e-6;
        let pose = |t: f64| crate::sim::sensors::pose_at(&s, t);
        let mid = pose(t0 + 0.05);
        let sweep = crate::pose::SweepMotion::new(100_000.0, |t_us| {
            pose(t0 + t_us as f64 * 1e-6).relative_to(&mid)
        });
        let cfg = VirtualScanConfig::default();
        let (mut raw, mut moved) = (Scan2d::default(), Scan2d::default());
        virtual_scan(r, &cfg, &mut raw);
        virtual_scan_moving(r, &cfg, |t| sweep.at(t), &mut moved);
        // Distance of each point, in the map, to the nearest wall line.
        let error = |scan: &Scan2d| {
            let mut worst = 0.0f64;
            for b in 0..scan.len() {
                if scan.no_return[b] {
                    continue;
                }
                let p = scan.point[b];
                let [x, y] = mid.apply([p[0] as f64, p[1] as f64]);
                if x.abs() < 4.5 && y.abs() < 4.5 {
                    continue; // the desk
                }
                worst = worst.max((5.0 - x.abs()).abs().min((5.0 - y.abs()).abs()));
            }
            worst
        };
        let (before, after) = (error(&raw), error(&moved));
        assert!(before > 0.2, "skewed: {before}");
        assert!(after < 0.1, "de-skewed: {after} (was {before})");
    }
}
