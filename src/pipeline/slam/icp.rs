//! Scan-to-submap registration, the measurement of the paper's SLAM
//! (section II-A): "Our SLAM is based on ICP registration between the fused
//! scan S_Fusion and a grid map. The data association is based on Euclidean
//! distances and the distinction according to the fusion cases."
//!
//! Data association, per scan point:
//! - **Euclidean**: the nearest cell mean within the current association
//!   radius (it shrinks from `max_distance_m` to `min_distance_m` over the
//!   iterations, so a coarse initial guess still pulls in);
//! - **viewing direction**: a cell records from which of 8 sectors it has
//!   been seen ([`super::submap`]); a point is associated only with a cell
//!   seen from its own sector or a neighbouring one (within ±67.5° on
//!   average). The two faces of a thin wall are seen from opposite sectors,
//!   so a scan of one face never snaps onto the other;
//! - **fusion case**: the residual of a point is weighted by its case
//!   (LiDAR and fused points `weight_lidar`, default 1; radar points
//!   `weight_radar`, default 0.3: the radar's range and bearing are coarser
//!   and its echoes can come from behind a thin obstacle) and by how much
//!   of the cell was built from LiDAR: w = w_case · (w_radar + (1 − w_radar)
//!   · lidar_share). Fused points get the LiDAR weight: their position is
//!   the LiDAR's, the radar only confirms it.
//!
//! The error is point-to-line where the scan gives a line (the normal from
//! the point's scan neighbours), else where the map does (the cell's
//! surface normal, [`super::submap::MapPoint::normal`]: a sparse radar
//! point on a wall), and point-to-point elsewhere, with a Huber
//! weight. The covariance of the result is σ²·H⁻¹ (H the weighted
//! Gauss-Newton matrix, σ² the weighted residual variance): it grows where
//! the geometry constrains the pose poorly (a corridor along its axis).

use crate::pose::{Pose, wrap_angle};

use super::submap::{Scatter, Submap, VIEW_SECTORS};
use super::{PointKind, ScanPoint};

/// Registration settings (`[slam.icp]`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IcpConfig {
    /// Gauss-Newton iterations at most.
    pub iterations: usize,
    /// Association radius of the first iteration, metres. At most the
    /// submap's bucket size (`[slam] bucket_m`).
    pub max_distance_m: f64,
    /// Association radius of the last iterations, metres.
    pub min_distance_m: f64,
    /// Residual beyond which the Huber weight falls off, metres.
    pub huber_m: f64,
    /// Weight of LiDAR and fused points.
    pub weight_lidar: f64,
    /// Weight of radar points.
    pub weight_radar: f64,
    /// Stop when an iteration moves the pose less than this, metres (and
    /// the same in radians).
    pub converged_m: f64,
    /// Neighbouring residuals are correlated (one surface, one range
    /// bias), so σ²H⁻¹ over N points is too confident by about N over the
    /// number of independent ones: the covariance is scaled by
    /// N / `independent_points` (when N is larger).
    pub independent_points: f64,
    /// A direction of the pose (x, y, and yaw times `lever_m`) whose
    /// information is below this share of the best-constrained one is
    /// degenerate: the match keeps the prediction's value along it
    /// ([`remap_degenerate`]). 0 turns the rule off.
    pub degenerate_ratio: f64,
    /// Lever arm that makes yaw comparable with translation, metres.
    pub lever_m: f64,
}

impl Default for IcpConfig {
    fn default() -> Self {
        IcpConfig {
            iterations: 25,
            max_distance_m: 0.5,
            min_distance_m: 0.15,
            huber_m: 0.05,
            weight_lidar: 1.0,
            weight_radar: 0.3,
            converged_m: 1e-4,
            independent_points: 20.0,
            degenerate_ratio: 0.05,
            lever_m: 2.0,
        }
    }
}

/// One registration's outcome.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Match {
    /// The scan's pose in the map frame.
    pub pose: Pose,
    /// Covariance of (x, y, yaw), m² and rad².
    pub covariance: [[f64; 3]; 3],
    /// Points associated in the last iteration.
    pub matched: usize,
    /// `matched` over the points tried: the match quality.
    pub ratio: f64,
    /// Weighted RMS residual of the associated points, metres.
    pub rms_m: f64,
    /// Iterations run.
    pub iterations: usize,
    /// The weighted Gauss-Newton matrix of the last iteration (before any
    /// regularisation): the information the scan holds about (x, y, yaw).
    pub information: [[f64; 3]; 3],
}

/// The match's pose with its components along degenerate directions
/// replaced by the prediction's (the "solution remapping" of Zhang, Kaess
/// and Singh, ICRA 2016). Beyond the paper: in a featureless corridor the
/// scan says nothing about the position along the axis, and what ICP
/// returns there is where it started (the correlative search's pick) plus
/// the pull of a few stray points; the Kalman filter would take that as a
/// measurement, the next scans would be inserted where it put them, and
/// the estimate would slide. Along such directions the odometry (or the
/// motion model) alone moves the pose.
pub fn remap_degenerate(m: &Match, prediction: &Pose, cfg: &IcpConfig) -> Pose {
    if cfg.degenerate_ratio <= 0.0 {
        return m.pose;
    }
    let l = cfg.lever_m.max(1e-3);
    // Scaled coordinates u = (x, y, l·yaw): H_u = T H T, T = diag(1, 1, 1/l).
    let t = [1.0, 1.0, 1.0 / l];
    let h = nalgebra::Matrix3::from_fn(|i, j| m.information[i][j] * t[i] * t[j]);
    let eig = nalgebra::SymmetricEigen::new(h);
    let top = eig.eigenvalues.max();
    // NaN (a broken match) keeps the prediction too.
    if top.is_nan() || top <= 0.0 {
        return *prediction;
    }
    let d = nalgebra::Vector3::new(
        m.pose.x - prediction.x,
        m.pose.y - prediction.y,
        wrap_angle(m.pose.yaw - prediction.yaw) * l,
    );
    let mut kept = nalgebra::Vector3::zeros();
    for k in 0..3 {
        if eig.eigenvalues[k] >= cfg.degenerate_ratio * top {
            let v = eig.eigenvectors.column(k);
            kept += v * v.dot(&d);
        }
    }
    Pose::new(
        prediction.x + kept[0],
        prediction.y + kept[1],
        wrap_angle(prediction.yaw + kept[2] / l),
    )
}

/// A scan ready for registration: its points with their beam angles and
/// normals, computed once per scan.
#[derive(Debug, Clone, Default)]
pub struct PreparedScan {
    /// The points, robot frame.
    pub points: Vec<ScanPoint>,
    /// Beam angle of each point, robot frame, radians.
    pub beam: Vec<f64>,
    /// Unit normal of each point (robot frame), or `None` where the
    /// neighbours do not make a line.
    pub normal: Vec<Option<[f64; 2]>>,
}

impl PreparedScan {
    /// Takes `scan` (in beam order), computing beam angles and normals
    /// from up to `half_window` neighbours on each side that lie within
    /// `neighbour_m` (scaled by range) of the point.
    pub fn prepare(&mut self, scan: &[ScanPoint], half_window: usize) {
        self.points.clear();
        self.points.extend_from_slice(scan);
        self.beam.clear();
        self.beam
            .extend(scan.iter().map(|p| (p.y as f64).atan2(p.x as f64)));
        self.normal.clear();
        let n = scan.len();
        for i in 0..n {
            let p = scan[i];
            let r = ((p.x * p.x + p.y * p.y) as f64).sqrt();
            // Neighbours further than this are another surface.
            let gap = 0.1 + 0.05 * r;
            let mut sc = Scatter::default();
            let lo = i.saturating_sub(half_window);
            let hi = (i + half_window).min(n - 1);
            for q in &scan[lo..=hi] {
                let (dx, dy) = ((q.x - p.x) as f64, (q.y - p.y) as f64);
                if dx * dx + dy * dy > gap * gap * (half_window as f64).powi(2) {
                    continue;
                }
                sc.add(dx, dy);
            }
            self.normal.push(sc.line_normal(0.05));
        }
    }

    /// Points in the scan.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// No points.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
}

fn case_weight(kind: PointKind, cfg: &IcpConfig) -> f64 {
    match kind {
        PointKind::Lidar | PointKind::Fused => cfg.weight_lidar,
        PointKind::Radar => cfg.weight_radar,
    }
}

/// The sectors a beam of angle `a` (submap frame) may associate with: its
/// own and both neighbours.
#[inline]
fn compatible_sectors(a: f64) -> u8 {
    let s = super::submap::view_sector(a) as u32;
    let n = VIEW_SECTORS;
    ((1u32 << s) | (1u32 << ((s + 1) % n)) | (1u32 << ((s + n - 1) % n))) as u8
}

/// Registers `scan` against `submap` (its index must be built), starting
/// from `initial` (map frame). `None` when too few points associate to
/// constrain the pose.
pub fn register(
    scan: &PreparedScan,
    submap: &Submap,
    initial: &Pose,
    cfg: &IcpConfig,
) -> Option<Match> {
    let index = submap.built_index();
    let max_d = cfg.max_distance_m.min(index.bucket_m());
    let mut local = initial.relative_to(&submap.pose);
    let mut last = None;
    let iterations = cfg.iterations.max(1);
    for it in 0..iterations {
        // Linear shrink of the association radius over the first 2/3.
        let f = (it as f64 / (iterations as f64 * 2.0 / 3.0).max(1.0)).min(1.0);
        let radius = max_d + (cfg.min_distance_m.min(max_d) - max_d) * f;
        let r2 = radius * radius;
        let (s, c) = local.yaw.sin_cos();
        let mut h = [[0.0f64; 3]; 3];
        let mut g = [0.0f64; 3];
        let (mut matched, mut sum_wr2, mut sum_w) = (0usize, 0.0, 0.0);
        for (i, p) in scan.points.iter().enumerate() {
            let (px, py) = (p.x as f64, p.y as f64);
            let qx = local.x + c * px - s * py;
            let qy = local.y + s * px + c * py;
            let mask = compatible_sectors(scan.beam[i] + local.yaw);
            let mut best = r2;
            let mut hit = None;
            index.for_each_near([qx, qy], |m| {
                if m.views & mask == 0 {
                    return;
                }
                let (dx, dy) = (qx - m.x as f64, qy - m.y as f64);
                let d2 = dx * dx + dy * dy;
                if d2 < best {
                    best = d2;
                    hit = Some(*m);
                }
            });
            let Some(m) = hit else { continue };
            matched += 1;
            let w_case = case_weight(p.kind, cfg)
                * (cfg.weight_radar + (1.0 - cfg.weight_radar) * m.lidar_share as f64);
            // d(q)/d(yaw) = (-(qy - ty), qx - tx).
            let (jx, jy) = (-(qy - local.y), qx - local.x);
            let (ex, ey) = (qx - m.x as f64, qy - m.y as f64);
            let mut add = |j: [f64; 3], e: f64| {
                let ae = e.abs();
                let w = w_case
                    * if ae <= cfg.huber_m {
                        1.0
                    } else {
                        cfg.huber_m / ae
                    };
                for a in 0..3 {
                    g[a] += w * j[a] * e;
                    for b in 0..3 {
                        h[a][b] += w * j[a] * j[b];
                    }
                }
                sum_wr2 += w * e * e;
                sum_w += w;
            };
            let map_normal =
                (m.normal != [0.0; 2]).then(|| [m.normal[0] as f64, m.normal[1] as f64]);
            match (scan.normal[i], map_normal) {
                (Some([nx0, ny0]), _) => {
                    let (nx, ny) = (c * nx0 - s * ny0, s * nx0 + c * ny0);
                    add([nx, ny, nx * jx + ny * jy], nx * ex + ny * ey);
                }
                (None, Some([nx, ny])) => {
                    add([nx, ny, nx * jx + ny * jy], nx * ex + ny * ey);
                }
                (None, None) => {
                    add([1.0, 0.0, jx], ex);
                    add([0.0, 1.0, jy], ey);
                }
            }
        }
        if matched < 6 {
            return None;
        }
        // A direction the geometry does not constrain (a corridor's
        // axis) gets a tiny stiffness: the step stays put along it and the
        // covariance says it is unknown, rather than the match failing.
        let information = h;
        let eps = 1e-6 * (h[0][0] + h[1][1] + h[2][2]) / 3.0;
        for (k, row) in h.iter_mut().enumerate() {
            row[k] += eps;
        }
        let hi = invert3(&h)?;
        let d = [
            -(hi[0][0] * g[0] + hi[0][1] * g[1] + hi[0][2] * g[2]),
            -(hi[1][0] * g[0] + hi[1][1] * g[1] + hi[1][2] * g[2]),
            -(hi[2][0] * g[0] + hi[2][1] * g[1] + hi[2][2] * g[2]),
        ];
        // The yaw Jacobian is about the scan's own origin (t fixed), so
        // the step adds to each component.
        local = Pose::new(local.x + d[0], local.y + d[1], wrap_angle(local.yaw + d[2]));
        let dof = (sum_w.max(1e-9) * (matched as f64 - 3.0).max(1.0) / matched as f64).max(1e-9);
        let sigma2 =
            (sum_wr2 / dof).max(1e-4) * (matched as f64 / cfg.independent_points.max(1.0)).max(1.0);
        let mut cov = hi;
        for row in &mut cov {
            for v in row.iter_mut() {
                *v *= sigma2;
            }
        }
        last = Some(Match {
            pose: submap.pose.compose(&local),
            covariance: cov,
            matched,
            ratio: matched as f64 / scan.len().max(1) as f64,
            rms_m: (sum_wr2 / sum_w.max(1e-12)).sqrt(),
            iterations: it + 1,
            information,
        });
        let moved = (d[0] * d[0] + d[1] * d[1]).sqrt().max(d[2].abs());
        if moved < cfg.converged_m && f >= 1.0 {
            break;
        }
    }
    last
}

/// The inverse of a symmetric 3×3 matrix, `None` if it is singular.
pub fn invert3(m: &[[f64; 3]; 3]) -> Option<[[f64; 3]; 3]> {
    let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    let scale = m[0][0].abs() * m[1][1].abs() * m[2][2].abs();
    if !det.is_finite() || det.abs() <= 1e-12 * scale.max(1e-300) {
        return None;
    }
    let inv = 1.0 / det;
    Some([
        [
            (m[1][1] * m[2][2] - m[1][2] * m[2][1]) * inv,
            (m[0][2] * m[2][1] - m[0][1] * m[2][2]) * inv,
            (m[0][1] * m[1][2] - m[0][2] * m[1][1]) * inv,
        ],
        [
            (m[1][2] * m[2][0] - m[1][0] * m[2][2]) * inv,
            (m[0][0] * m[2][2] - m[0][2] * m[2][0]) * inv,
            (m[0][2] * m[1][0] - m[0][0] * m[1][2]) * inv,
        ],
        [
            (m[1][0] * m[2][1] - m[1][1] * m[2][0]) * inv,
            (m[0][1] * m[2][0] - m[0][0] * m[2][1]) * inv,
            (m[0][0] * m[1][1] - m[0][1] * m[1][0]) * inv,
        ],
    ])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::Pose;

    /// Points every 2 cm along the segment a–b, seen from `robot`.
    fn segment(robot: &Pose, a: [f64; 2], b: [f64; 2], out: &mut Vec<ScanPoint>) {
        let n = ((b[0] - a[0]).hypot(b[1] - a[1]) / 0.02) as usize;
        for k in 0..=n {
            let t = k as f64 / n as f64;
            let q = robot.inverse_apply([a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t]);
            out.push(ScanPoint {
                x: q[0] as f32,
                y: q[1] as f32,
                kind: PointKind::Lidar,
            });
        }
    }

    fn room(robot: &Pose) -> Vec<ScanPoint> {
        let mut v = Vec::new();
        for (a, b) in [
            ([-2.0, -1.5], [3.0, -1.5]),
            ([3.0, -1.5], [3.0, 2.0]),
            ([3.0, 2.0], [0.5, 2.5]),
            ([0.5, 2.5], [-2.0, 2.0]),
            ([-2.0, 2.0], [-2.0, -1.5]),
        ] {
            segment(robot, a, b, &mut v);
        }
        // Beam order, as a scanner gives them.
        v.sort_by(|p, q| p.y.atan2(p.x).total_cmp(&q.y.atan2(q.x)));
        v
    }

    /// A featureless corridor 8 m long and 2 m wide, seen from its middle,
    /// and its submap.
    fn corridor() -> (Vec<ScanPoint>, Submap) {
        let origin = Pose::default();
        let mut v = Vec::new();
        segment(&origin, [-4.0, -1.0], [4.0, -1.0], &mut v);
        segment(&origin, [-4.0, 1.0], [4.0, 1.0], &mut v);
        let map = map_of(&v, &origin);
        (v, map)
    }

    fn map_of(scan: &[ScanPoint], at: &Pose) -> Submap {
        let mut m = Submap::new(Pose::default(), 0.05, 0.5);
        m.insert(at, scan);
        m.index();
        m
    }

    #[test]
    fn a_known_transform_is_recovered() {
        let origin = Pose::default();
        let map = map_of(&room(&origin), &origin);
        let truth = Pose::new(0.3, -0.2, 0.12);
        let mut scan = PreparedScan::default();
        scan.prepare(&room(&truth), 2);
        // Started 15 cm and 3° off.
        let guess = Pose::new(0.42, -0.1, 0.12 + 3f64.to_radians());
        let m = register(&scan, &map, &guess, &IcpConfig::default()).expect("matches");
        assert!(
            (m.pose.x - truth.x).abs() < 0.01 && (m.pose.y - truth.y).abs() < 0.01,
            "{m:?}"
        );
        assert!(
            wrap_angle(m.pose.yaw - truth.yaw).abs() < 0.3f64.to_radians(),
            "{m:?}"
        );
        assert!(m.ratio > 0.9, "{m:?}");
        assert!(m.covariance[0][0] > 0.0 && m.covariance[2][2] > 0.0);
    }

    #[test]
    fn the_two_faces_of_a_thin_wall_are_not_confused() {
        // A 10 cm wall, x = 1.0 (its left face) to 1.1 (its right face),
        // mapped from both sides; each side with a floor-plan corner, so
        // that the pose is constrained along the wall too.
        let (left, right) = (
            Pose::new(0.0, 0.0, 0.0),
            Pose::new(2.1, 0.0, std::f64::consts::PI),
        );
        let mut map = Submap::new(Pose::default(), 0.05, 0.5);
        let mut l = Vec::new();
        segment(&left, [-1.0, -1.5], [1.0, -1.5], &mut l);
        segment(&left, [1.0, -1.5], [1.0, 1.5], &mut l);
        let mut r = Vec::new();
        segment(&right, [1.1, -1.5], [1.1, 1.5], &mut r);
        segment(&right, [1.1, 1.5], [3.0, 1.5], &mut r);
        map.insert(&left, &l);
        map.insert(&right, &r);
        map.index();
        // The left face again from the left, the guess 8 cm too far right:
        // its points land 2 cm from the right face, 8 cm from their own.
        // (Without the viewing-direction rule this snaps to the right face.)
        let mut scan = PreparedScan::default();
        scan.prepare(&l, 2);
        let guess = Pose::new(0.08, 0.0, 0.0);
        let m = register(&scan, &map, &guess, &IcpConfig::default()).expect("matches");
        assert!(m.pose.x.abs() < 0.01, "snapped to the wrong face: {m:?}");
    }

    #[test]
    fn a_corridor_is_uncertain_along_its_axis() {
        let (v, map) = corridor();
        let mut scan = PreparedScan::default();
        scan.prepare(&v, 2);
        let m = register(
            &scan,
            &map,
            &Pose::new(0.0, 0.05, 0.0),
            &IcpConfig::default(),
        )
        .expect("matches");
        assert!(m.pose.y.abs() < 0.01, "{m:?}");
        assert!(m.covariance[0][0] > 100.0 * m.covariance[1][1], "{m:?}");
    }

    /// Radar points every 80 cm along a corridor's walls have no scan
    /// neighbours to make a line with; matched point-to-point against the
    /// wall's cells they would pin the position along the axis to a cell.
    /// With the map's surface normals they say nothing about it.
    #[test]
    fn sparse_points_on_a_wall_take_the_maps_normal() {
        let (v, map) = corridor();
        let sparse: Vec<ScanPoint> = v
            .iter()
            .step_by(40)
            .map(|p| ScanPoint {
                kind: PointKind::Radar,
                ..*p
            })
            .collect();
        let mut scan = PreparedScan::default();
        scan.prepare(&sparse, 2);
        assert!(
            scan.normal.iter().all(Option::is_none),
            "too sparse for lines"
        );
        let m = register(
            &scan,
            &map,
            &Pose::new(0.0, 0.03, 0.0),
            &IcpConfig::default(),
        )
        .expect("matches");
        assert!(m.pose.y.abs() < 0.01, "{m:?}");
        assert!(
            m.information[0][0] < 1e-3 * m.information[1][1],
            "no information along the axis: {m:?}"
        );
    }

    /// In a corridor, whatever ICP returns along the axis is replaced by
    /// the prediction; across it, the match stands.
    #[test]
    fn a_degenerate_direction_keeps_the_prediction() {
        let (v, map) = corridor();
        let mut scan = PreparedScan::default();
        scan.prepare(&v, 2);
        let cfg = IcpConfig::default();
        let mut m = register(&scan, &map, &Pose::new(0.0, 0.04, 0.0), &cfg).expect("matches");
        // As if the search had started it 20 cm along the axis.
        m.pose.x += 0.2;
        let prediction = Pose::new(0.05, 0.04, 0.0);
        let z = remap_degenerate(&m, &prediction, &cfg);
        assert!((z.x - prediction.x).abs() < 1e-3, "{z:?}");
        assert!(z.y.abs() < 0.01, "the measured offset across stands: {z:?}");
        assert!(z.yaw.abs() < 1e-3, "{z:?}");
        // A room constrains every direction: nothing is replaced.
        let origin = Pose::default();
        let room_map = map_of(&room(&origin), &origin);
        let mut room_scan = PreparedScan::default();
        room_scan.prepare(&room(&origin), 2);
        let r =
            register(&room_scan, &room_map, &Pose::new(0.03, 0.02, 0.01), &cfg).expect("matches");
        let z = remap_degenerate(&r, &Pose::new(0.03, 0.02, 0.01), &cfg);
        assert!(
            (z.x - r.pose.x).abs() < 1e-9 && (z.y - r.pose.y).abs() < 1e-9,
            "{z:?} {r:?}"
        );
    }

    #[test]
    fn radar_points_weigh_less_than_lidar_points() {
        let cfg = IcpConfig::default();
        assert!(case_weight(PointKind::Radar, &cfg) < case_weight(PointKind::Lidar, &cfg));
        assert_eq!(
            case_weight(PointKind::Fused, &cfg),
            case_weight(PointKind::Lidar, &cfg)
        );
    }
}
