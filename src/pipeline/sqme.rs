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
    for c in r.iter() {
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
    for col in 0..cols {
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
