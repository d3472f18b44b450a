//! Test fixtures: a corridor ring, a ray-cast 2D scan of it, and a lap
//! round it (shared by the SLAM's and the map's tests).

use super::{PointKind, ScanPoint};
use crate::pose::Pose;

pub(crate) type Seg = ([f64; 2], [f64; 2]);

/// A square corridor ring (outer 0..12, inner 3..9) with notches on
/// its walls every few metres, so that its axis is constrained.
pub(crate) fn ring() -> Vec<Seg> {
    let mut w: Vec<Seg> = Vec::new();
    let sq = |a: f64, b: f64| -> [Seg; 4] {
        [
            ([a, a], [b, a]),
            ([b, a], [b, b]),
            ([b, b], [a, b]),
            ([a, b], [a, a]),
        ]
    };
    w.extend(sq(0.0, 12.0));
    w.extend(sq(3.0, 9.0));
    for k in 1..6 {
        let t = k as f64 * 2.0;
        // Pillars of 0.3 m against the outer walls.
        for (cx, cy) in [(t, 0.15), (t, 11.85), (0.15, t), (11.85, t)] {
            w.extend(sq(0.0, 0.3).iter().map(|(a, b)| {
                (
                    [a[0] + cx - 0.15, a[1] + cy - 0.15],
                    [b[0] + cx - 0.15, b[1] + cy - 0.15],
                )
            }));
        }
    }
    w
}

pub(crate) fn cast(walls: &[Seg], robot: &Pose, beams: usize) -> Vec<ScanPoint> {
    let mut out = Vec::new();
    for k in 0..beams {
        let a = robot.yaw - std::f64::consts::PI + k as f64 * std::f64::consts::TAU / beams as f64;
        let (dx, dy) = (a.cos(), a.sin());
        let mut best = 15.0f64;
        for (p, q) in walls {
            let (ex, ey) = (q[0] - p[0], q[1] - p[1]);
            let den = dx * ey - dy * ex;
            if den.abs() < 1e-12 {
                continue;
            }
            let (wx, wy) = (p[0] - robot.x, p[1] - robot.y);
            let t = (wx * ey - wy * ex) / den;
            let u = (wx * dy - wy * dx) / den;
            if t > 0.05 && (0.0..=1.0).contains(&u) && t < best {
                best = t;
            }
        }
        if best < 15.0 {
            let rel = a - robot.yaw;
            out.push(ScanPoint {
                x: (best * rel.cos()) as f32,
                y: (best * rel.sin()) as f32,
                kind: PointKind::Lidar,
            });
        }
    }
    out
}

/// The robot's true poses round the ring's centre line, every 0.2 m.
pub(crate) fn lap() -> Vec<Pose> {
    let corners: [[f64; 2]; 6] = [
        [1.5, 1.5],
        [10.5, 1.5],
        [10.5, 10.5],
        [1.5, 10.5],
        [1.5, 1.5],
        [10.5, 1.5],
    ];
    let mut out = Vec::new();
    for w in corners.windows(2) {
        let (a, b) = (w[0], w[1]);
        let yaw = (b[1] - a[1]).atan2(b[0] - a[0]);
        let n = ((b[0] - a[0]).hypot(b[1] - a[1]) / 0.2) as usize;
        for k in 0..n {
            let t = k as f64 / n as f64;
            out.push(Pose::new(
                a[0] + (b[0] - a[0]) * t,
                a[1] + (b[1] - a[1]) * t,
                yaw,
            ));
        }
    }
    out
}
