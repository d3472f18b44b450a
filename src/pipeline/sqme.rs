//! LiDAR smoke detection near a door (deliverable 3.3.3 and 4.2): the
//! object found in the thermal image is located in the 3D LiDAR data by
//! projecting the organized cloud into the image and keeping the points
//! inside the rectangle; their bounding box, enlarged by a margin, is the
//! region where
//!
//! SQME = 1/n Σᵢ √((x_{i,t} − x_{i,t−1})² + (y_{i,t} − y_{i,t−1})² + (z_{i,t} − z_{i,t−1})²)
//!
//! is computed between consecutive rotations, pairing points by their cell
//! of the organized cloud (same laser, same column). A static scene gives a
//! low SQME; smoke makes the returns in the box jump and SQME rises (Fig. 14).
//! Cells valid in only one of the two rotations are skipped; we go beyond
//! the deliverable by also counting them, since smoke turns returns on and
//! off ([`Sqme::appeared`]).

use vlp16::rotation::Rotation;

use super::temperature_mapping::Projector;

/// An axis-aligned box in the LiDAR frame.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Box3 {
    /// Lower corner.
    pub lo: [f32; 3],
    /// Upper corner.
    pub hi: [f32; 3],
}

impl Box3 {
    fn contains(&self, p: [f32; 3]) -> bool {
        (0..3).all(|k| p[k] >= self.lo[k] && p[k] <= self.hi[k])
    }
}

/// Point-in-convex-quadrilateral (corners in order).
fn inside(q: &[[f64; 2]; 4], x: f64, y: f64) -> bool {
    let mut sign = 0.0f64;
    for i in 0..4 {
        let (a, b) = (q[i], q[(i + 1) % 4]);
        let c = (b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0]);
        if c != 0.0 {
            if sign != 0.0 && c.signum() != sign {
                return false;
            }
            sign = c.signum();
        }
    }
    true
}

/// The LiDAR points (x, y, z) of `r` that project inside the image
/// quadrilateral `corners`, into `out` (cleared first). Computed once per
/// rotation for both [`box_from_rect`] and [`door_position`]; a test
/// against the corners' bounding box comes before the exact one, as most
/// points project far from the door.
pub fn points_in_rect(
    r: &Rotation,
    proj: &Projector,
    corners: &[[f64; 2]; 4],
    out: &mut Vec<[f32; 3]>,
) {
    out.clear();
    let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
    for c in corners {
        for k in 0..2 {
            lo[k] = lo[k].min(c[k]);
            hi[k] = hi[k].max(c[k]);
        }
    }
    // First in f32 and without a division, with a pixel to spare for the
    // rounding: lo ≤ h0 / h2 ≤ hi as lo·h2 ≤ h0 ≤ hi·h2 in front of the
    // camera. Only the few points near the door take the exact test.
    let m = proj.rows_f32();
    let (lo32, hi32) = (lo.map(|v| v as f32 - 1.0), hi.map(|v| v as f32 + 1.0));
    let row = |k: usize, c: &vlp16::Cell| m[k][0] * c.x + m[k][1] * c.y + m[k][2] * c.z + m[k][3];
    // Only the columns on the bearings the door's frustum can hold (a
    // door is a few degrees of the 360 a rotation holds).
    let span = frustum_bearings(proj, corners);
    let columns = (0..r.columns()).filter(|&col| {
        span.as_ref()
            .is_none_or(|s| column_within(r, col, s) != Some(false))
    });
    for c in columns.flat_map(|col| r.column_cells(col).iter().filter(|c| c.valid)) {
        let h2 = row(2, c);
        if h2 <= 0.0 {
            continue;
        }
        let (h0, h1) = (row(0, c), row(1, c));
        let slack = 0.01 * (h0.abs() + h1.abs()) / (h2 + 1.0) + 0.1;
        if h0 < lo32[0] * h2 - slack
            || h0 > hi32[0] * h2 + slack
            || h1 < lo32[1] * h2 - slack
            || h1 > hi32[1] * h2 + slack
        {
            continue;
        }
        let Some((u, v)) = proj.project([c.x as f64, c.y as f64, c.z as f64]) else {
            continue;
        };
        if u >= lo[0] && u <= hi[0] && v >= lo[1] && v <= hi[1] && inside(corners, u, v) {
            out.push([c.x, c.y, c.z]);
        }
    }
}

/// The 3D box around `points` (those of [`points_in_rect`]), enlarged by
/// `margin_m`; `None` without points.
pub fn box_from_rect(points: &[[f32; 3]], margin_m: f32) -> Option<Box3> {
    let (mut lo, mut hi) = ([f32::MAX; 3], [f32::MIN; 3]);
    for p in points {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    (!points.is_empty()).then(|| Box3 {
        lo: lo.map(|x| x - margin_m),
        hi: hi.map(|x| x + margin_m),
    })
}

/// Where the door is, LiDAR frame (x, y), from the points behind its
/// rectangle ([`points_in_rect`]): the mean of those on the farthest
/// surface (within 0.3 m of the 90th percentile of their ranges). Smoke
/// pours out in front of a door, so the box's centre moves towards the
/// robot as it thickens; the door's own surface does not. `None` without
/// points.
pub fn door_position(points: &[[f32; 3]]) -> Option<[f32; 2]> {
    let mut pts: Vec<(f32, f32, f32)> = points
        .iter()
        .map(|p| (p[0].hypot(p[1]), p[0], p[1]))
        .collect();
    if pts.is_empty() {
        return None;
    }
    let k = (pts.len() * 9 / 10).min(pts.len() - 1);
    let (_, far, _) = pts.select_nth_unstable_by(k, |a, b| a.0.total_cmp(&b.0));
    let far = far.0;
    let (mut sx, mut sy, mut n) = (0.0f32, 0.0f32, 0usize);
    for &(d, x, y) in &pts {
        if (d - far).abs() <= 0.3 {
            (sx, sy, n) = (sx + x, sy + y, n + 1);
        }
    }
    (n > 0).then(|| [sx / n as f32, sy / n as f32])
}

/// SQME of one pair of rotations.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Sqme {
    /// The mean displacement of paired cells, metres.
    pub sqme: f64,
    /// Cells valid in both rotations inside the box.
    pub pairs: usize,
    /// Cells valid in only one of them inside the box.
    pub appeared: usize,
}

/// SQME over the cells inside `b` of two consecutive rotations.
pub fn sqme(prev: &Rotation, cur: &Rotation, b: &Box3) -> Option<Sqme> {
    let cols = prev.columns().min(cur.columns());
    let (mut sum, mut pairs, mut appeared) = (0.0f64, 0usize, 0usize);
    let span = Bearings::of(b);
    for col in 0..cols {
        // A column is a bearing: one whose first return in both rotations
        // is nowhere near the box's has nothing in it (the box is a door's
        // few degrees; testing every cell was most of the flashover's
        // time).
        if let Some(span) = &span
            && [prev, cur]
                .iter()
                .all(|r| column_within(r, col, span) != Some(true))
        {
            continue;
        }
        // The first return of each ring (slot 0 of every SLOTS cells).
        let (ca, cc) = (prev.column_cells(col), cur.column_cells(col));
        for (a, c) in ca
            .iter()
            .step_by(vlp16::rotation::SLOTS)
            .zip(cc.iter().step_by(vlp16::rotation::SLOTS))
        {
            if !a.valid && !c.valid {
                continue;
            }
            let (pa, pc) = ([a.x, a.y, a.z], [c.x, c.y, c.z]);
            match (a.valid && b.contains(pa), c.valid && b.contains(pc)) {
                (true, true) => {
                    let d = ((pa[0] - pc[0]).powi(2)
                        + (pa[1] - pc[1]).powi(2)
                        + (pa[2] - pc[2]).powi(2))
                    .sqrt();
                    sum += d as f64;
                    pairs += 1;
                }
                (true, false) | (false, true) => appeared += 1,
                (false, false) => {}
            }
        }
    }
    (pairs > 0).then(|| Sqme {
        sqme: sum / pairs as f64,
        pairs,
        appeared,
    })
}

/// The bearings a box's points can have, widened by
/// [`BEARING_MARGIN_RAD`]: between two unit vectors less than π apart.
struct Bearings {
    lo: [f32; 2],
    hi: [f32; 2],
}

/// How far a return's bearing may be from its column's first return's: the
/// column's lasers fire within 55 µs (0.2° at 20 Hz), and a calibration may
/// give each laser an azimuth offset of its own (a degree or so).
const BEARING_MARGIN_RAD: f32 = 0.05;

impl Bearings {
    /// `None` when the box holds the LiDAR's axis or spans nearly π
    /// (every column is tested then).
    fn of(b: &Box3) -> Option<Bearings> {
        if b.lo[0] <= 0.0 && b.hi[0] >= 0.0 && b.lo[1] <= 0.0 && b.hi[1] >= 0.0 {
            return None;
        }
        Bearings::around(&[
            [b.lo[0], b.lo[1]],
            [b.hi[0], b.lo[1]],
            [b.lo[0], b.hi[1]],
            [b.hi[0], b.hi[1]],
        ])
    }

    /// The bearings of the convex hull of `corners` (at least one); `None`
    /// when they span nearly π or more, as they do when the hull holds the
    /// LiDAR's axis (every column is tested then).
    fn around(corners: &[[f32; 2]]) -> Option<Bearings> {
        let first = corners.first()?;
        let from = first[1].atan2(first[0]);
        // A hull off the origin spans less than π: relative to one corner
        // the others lie within (−π, π), and one around the origin spans
        // more than π.
        let (mut lo, mut hi) = (0.0f32, 0.0f32);
        for c in &corners[1..] {
            let d = wrap(c[1].atan2(c[0]) - from);
            lo = lo.min(d);
            hi = hi.max(d);
        }
        let (lo, hi) = (lo - BEARING_MARGIN_RAD, hi + BEARING_MARGIN_RAD);
        if hi - lo >= std::f32::consts::PI - 0.01 {
            return None;
        }
        let unit = |a: f32| [a.cos(), a.sin()];
        Some(Bearings {
            lo: unit(from + lo),
            hi: unit(from + hi),
        })
    }

    /// Whether the bearing of (x, y) is within: left of `lo`, right of
    /// `hi` (cross products, no arctangent per column).
    fn holds(&self, x: f32, y: f32) -> bool {
        self.lo[0] * y - self.lo[1] * x >= 0.0 && x * self.hi[1] - y * self.hi[0] >= 0.0
    }
}

/// An angle brought into [−π, π).
fn wrap(a: f32) -> f32 {
    use std::f32::consts::{PI, TAU};
    (a + PI).rem_euclid(TAU) - PI
}

/// The bearings of every point in front of the camera that projects into
/// the quadrilateral `corners`: that part of space (up to 10 km) is the
/// convex hull of the camera's centre and its four corner rays' far ends,
/// so its plan view is the hull of their plan positions. `None` when that
/// spans nearly π or more.
fn frustum_bearings(proj: &Projector, corners: &[[f64; 2]; 4]) -> Option<Bearings> {
    const FAR: f64 = 1e4;
    let mut hull = [[0.0f32; 2]; 5];
    for (k, c) in corners.iter().enumerate() {
        let (o, d) = proj.ray(c[0], c[1])?;
        hull[0] = [o[0] as f32, o[1] as f32];
        hull[k + 1] = [(o[0] + FAR * d[0]) as f32, (o[1] + FAR * d[1]) as f32];
    }
    if hull[0] == [0.0, 0.0] {
        return None;
    }
    Bearings::around(&hull)
}

/// Whether a column's first return lies within `span`: `None` for a
/// column without returns.
fn column_within(r: &Rotation, col: usize, span: &Bearings) -> Option<bool> {
    r.column_cells(col)
        .iter()
        .find(|c| c.valid && (c.x != 0.0 || c.y != 0.0))
        .map(|c| span.holds(c.x, c.y))
}

/// Smoke decision against a baseline learned while the scene is static.
#[derive(Debug, Clone, Default)]
pub struct SmokeDetector {
    baseline: Vec<f64>,
    /// Rotations used for the baseline.
    pub baseline_len: usize,
}

impl SmokeDetector {
    /// A detector that learns its baseline from the first `n` values.
    pub fn new(n: usize) -> SmokeDetector {
        SmokeDetector {
            baseline: Vec::with_capacity(n),
            baseline_len: n.max(1),
        }
    }

    /// Feeds one SQME; `Some(true)` means smoke, `None` while learning.
    /// Smoke is SQME above `factor` × the baseline median plus `floor_m`.
    pub fn push(&mut self, s: f64, factor: f64, floor_m: f64) -> Option<bool> {
        if self.baseline.len() < self.baseline_len {
            self.baseline.push(s);
            return None;
        }
        let mut b = self.baseline.clone();
        b.sort_by(f64::total_cmp);
        let median = b[b.len() / 2];
        Some(s > factor * median + floor_m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// SQME by its definition: every first return of every column.
    fn reference(prev: &Rotation, cur: &Rotation, b: &Box3) -> Option<Sqme> {
        let (mut sum, mut pairs, mut appeared) = (0.0f64, 0usize, 0usize);
        for col in 0..prev.columns().min(cur.columns()) {
            for ring in 0..vlp16::packet::LASERS {
                let (Some(a), Some(c)) = (prev.cell(ring, col, 0), cur.cell(ring, col, 0)) else {
                    continue;
                };
                let (pa, pc) = ([a.x, a.y, a.z], [c.x, c.y, c.z]);
                match (a.valid && b.contains(pa), c.valid && b.contains(pc)) {
                    (true, true) => {
                        let d = (0..3).map(|k| (pa[k] - pc[k]).powi(2)).sum::<f32>().sqrt();
                        sum += d as f64;
                        pairs += 1;
                    }
                    (true, false) | (false, true) => appeared += 1,
                    (false, false) => {}
                }
            }
        }
        (pairs > 0).then(|| Sqme {
            sqme: sum / pairs as f64,
            pairs,
            appeared,
        })
    }

    /// The f32 prefilter and the columns skipped off the door's frustum
    /// drop no point the exact projection keeps, for quadrilaterals all
    /// over the image and cameras turned all around (across ±π), pitched,
    /// off the LiDAR's axis behind it and on it.
    #[test]
    fn points_in_rect_keeps_every_point_that_projects_inside() {
        use crate::pipeline::temperature_mapping::{CameraConfig, Projector};
        let s = crate::sim::scenario::Scenario::load(std::path::Path::new(
            "config/scenarios/foggy-workshop.toml",
        ))
        .expect("scenario");
        let r = &crate::sim::samples::rotations(&s, 2, 1)[0];
        let mut got = Vec::new();
        let (mut total, mut culled) = (0, 0);
        for (yaw_deg, pitch_deg, position_m) in [
            (0.0, 0.0, CameraConfig::default().position_m),
            (90.0, -20.0, [0.1, 0.0, -0.1]),
            (179.0, 10.0, [-0.2, 0.05, 0.1]),
            (-135.0, 0.0, [0.0, 0.0, 0.2]),
            (-60.0, 30.0, [0.3, -0.2, 0.0]),
        ] {
            let proj = Projector::new(CameraConfig {
                yaw_deg,
                pitch_deg,
                position_m,
                ..CameraConfig::default()
            });
            for (u, v, w) in [
                (100.0, 80.0, 40.0),
                (320.0, 240.0, 200.0),
                (600.0, 400.0, 30.0),
                (-50.0, -50.0, 800.0),
            ] {
                let q = [[u, v], [u + w, v + 5.0], [u + w, v + w], [u - 3.0, v + w]];
                culled += usize::from(frustum_bearings(&proj, &q).is_some());
                points_in_rect(r, &proj, &q, &mut got);
                let want: Vec<[f32; 3]> = r
                    .iter()
                    .filter(|c| {
                        proj.project([c.x as f64, c.y as f64, c.z as f64])
                            .is_some_and(|(x, y)| inside(&q, x, y))
                    })
                    .map(|c| [c.x, c.y, c.z])
                    .collect();
                assert_eq!(got, want, "{yaw_deg}° {pitch_deg}° {position_m:?} {q:?}");
                total += want.len();
            }
        }
        assert!(total > 100, "{total}");
        // The columns were skipped for most (not on the axis, not the
        // whole image from a pitched camera).
        assert!(culled >= 12, "{culled} of 20 culled");
    }

    /// Skipping the columns off the box's bearings changes nothing, for
    /// boxes all around, across ±π, and around the LiDAR itself.
    #[test]
    fn the_columns_skipped_hold_nothing_of_the_box() {
        let s = crate::sim::scenario::Scenario::load(std::path::Path::new(
            "config/scenarios/foggy-workshop.toml",
        ))
        .expect("scenario");
        let r = crate::sim::samples::rotations(&s, 2, 2);
        let (prev, cur) = (&r[0], &r[1]);
        let mut checked = 0;
        for k in 0..16 {
            let a = k as f32 * std::f32::consts::TAU / 16.0 + 0.01;
            for (d, half) in [(2.0f32, 0.4f32), (5.0, 1.5), (0.5, 1.0)] {
                let (x, y) = (d * a.cos(), d * a.sin());
                let b = Box3 {
                    lo: [x - half, y - half, -1.0],
                    hi: [x + half, y + half, 2.0],
                };
                let (got, want) = (sqme(prev, cur, &b), reference(prev, cur, &b));
                assert_eq!(
                    got.map(|q| (q.pairs, q.appeared)),
                    want.map(|q| (q.pairs, q.appeared)),
                    "box at {a} rad, {d} m"
                );
                if let (Some(g), Some(w)) = (got, want) {
                    assert!((g.sqme - w.sqme).abs() < 1e-9);
                    checked += 1;
                }
            }
        }
        assert!(checked > 20, "{checked}");
    }
}
