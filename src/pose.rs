//! The one 2D pose type (x, y, yaw in a common frame) with its
//! arithmetic, and a short history of robot poses so that sensors sampled
//! at different times can be brought to one instant (the radar scan to the
//! LiDAR rotation's time, for fusion). Poses come from the pose feed (the
//! simulator, odometry, later SLAM); between samples the pose is
//! interpolated linearly, the heading along the shorter way round.

use std::collections::VecDeque;

use nalgebra::{Isometry2, Vector2};
use serde::{Deserialize, Serialize};

/// A pose in the plane: a position and a heading. The robot in the map
/// frame, a sensor on the robot, one pose relative to another: every 2D
/// frame change in the pipeline, the simulator and the feed goes through
/// this type, so there is one convention (x forward, y left, yaw
/// counter-clockwise from x).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pose {
    /// Metres.
    pub x: f64,
    /// Metres.
    pub y: f64,
    /// Radians, counter-clockwise from the frame's x axis.
    #[serde(default)]
    pub yaw: f64,
}

impl Pose {
    /// The pose at (x, y) with heading `yaw` (radians).
    pub const fn new(x: f64, y: f64, yaw: f64) -> Pose {
        Pose { x, y, yaw }
    }

    /// A mount on the robot given as (x, y, z, yaw in degrees), as the
    /// config writes it; z is dropped.
    pub fn from_mount(m: [f64; 4]) -> Pose {
        Pose::new(m[0], m[1], m[3].to_radians())
    }

    /// The rigid transform this pose stands for (local → parent frame).
    pub fn isometry(&self) -> Isometry2<f64> {
        Isometry2::new(Vector2::new(self.x, self.y), self.yaw)
    }

    /// The pose of a rigid transform.
    pub fn from_isometry(i: &Isometry2<f64>) -> Pose {
        Pose::new(i.translation.x, i.translation.y, i.rotation.angle())
    }

    /// `local`, given in this pose's frame, in this pose's parent frame
    /// (self ⊕ local).
    pub fn compose(&self, local: &Pose) -> Pose {
        let (s, c) = self.yaw.sin_cos();
        Pose::new(
            self.x + c * local.x - s * local.y,
            self.y + s * local.x + c * local.y,
            self.yaw + local.yaw,
        )
    }

    /// The parent frame seen from this pose (⊖self).
    pub fn inverse(&self) -> Pose {
        Pose::default().relative_to(self)
    }

    /// A point given in this pose's frame, in the parent frame.
    pub fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.yaw.sin_cos();
        [self.x + c * p[0] - s * p[1], self.y + s * p[0] + c * p[1]]
    }

    /// A point given in the parent frame, in this pose's frame.
    pub fn inverse_apply(&self, p: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.yaw.sin_cos();
        let (dx, dy) = (p[0] - self.x, p[1] - self.y);
        [c * dx + s * dy, -s * dx + c * dy]
    }

    /// This pose expressed in the frame of `now` (both given in one common
    /// frame): where the robot was, seen from where it is (⊖now ⊕ self).
    pub fn relative_to(&self, now: &Pose) -> Pose {
        let [x, y] = now.inverse_apply([self.x, self.y]);
        Pose::new(x, y, wrap_angle(self.yaw - now.yaw))
    }
}

/// The extrinsics (in the LiDAR frame) of a sensor whose measurement was
/// taken while the robot was elsewhere: `extrinsics` is the sensor in the
/// LiDAR frame, `motion` the robot's pose at the measurement's time in the
/// robot frame now, `lidar_mount` the LiDAR on the robot. The measurement,
/// placed with the result, lands where the robot sees its objects now.
pub fn extrinsics_at(extrinsics: &Pose, motion: &Pose, lidar_mount: &Pose) -> Pose {
    let m = lidar_mount.isometry();
    Pose::from_isometry(&(m.inverse() * motion.isometry() * m * extrinsics.isometry()))
}

/// A sensor's motion across one sweep, sampled: its pose at `SWEEP_SAMPLES`
/// evenly spaced instants over `span_us`, each in the sensor's frame at the
/// reference instant. Looking up the nearest sample per point costs no
/// trigonometry; at 45 °/s and a 0.1 s sweep the samples are 0.23° apart.
#[derive(Debug, Clone, Copy)]
pub struct SweepMotion {
    poses: [Pose; SWEEP_SAMPLES],
    step_us: f32,
}

/// Samples of a [`SweepMotion`].
pub const SWEEP_SAMPLES: usize = 21;

impl SweepMotion {
    /// Samples `pose(t_us)` for t_us in 0..=span_us.
    pub fn new(span_us: f32, pose: impl Fn(f32) -> Pose) -> SweepMotion {
        let step_us = span_us.max(1.0) / (SWEEP_SAMPLES - 1) as f32;
        SweepMotion {
            poses: std::array::from_fn(|k| pose(k as f32 * step_us)),
            step_us,
        }
    }

    /// The span sampled, µs.
    pub fn span_us(&self) -> f32 {
        self.step_us * (SWEEP_SAMPLES - 1) as f32
    }

    /// The pose nearest `t_us` after the sweep's start (clamped to it).
    pub fn at(&self, t_us: f32) -> Pose {
        // Half up by truncation (t ≥ 0 after the clamp): `round` is a libm
        // call on the x86-64 baseline, and this runs once per point.
        let k = ((t_us / self.step_us).max(0.0) + 0.5) as usize;
        self.poses[k.min(SWEEP_SAMPLES - 1)]
    }
}

/// An angle in radians brought into [−π, π).
pub fn wrap_angle(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

/// How far past its newest pose a [`PoseHistory`] extrapolates, ns.
pub const EXTRAPOLATE_NS: i64 = 250_000_000;

/// Poses with their host times (ns), oldest first.
#[derive(Debug, Clone)]
pub struct PoseHistory {
    buf: VecDeque<(i64, Pose)>,
    span_ns: i64,
}

impl PoseHistory {
    /// Keeps poses for `span_ns` back from the newest.
    pub fn new(span_ns: i64) -> PoseHistory {
        PoseHistory {
            buf: VecDeque::new(),
            span_ns,
        }
    }

    /// Records the pose at host time `t_ns` (ignored unless newer than the
    /// last, or a different pose at the same time).
    pub fn push(&mut self, t_ns: i64, p: Pose) {
        if let Some(&(last_t, last)) = self.buf.back()
            && (t_ns < last_t || (t_ns == last_t && last == p))
        {
            return;
        }
        self.buf.push_back((t_ns, p));
        while self
            .buf
            .front()
            .is_some_and(|(t, _)| *t < t_ns - self.span_ns)
        {
            self.buf.pop_front();
        }
    }

    /// Host time of the newest pose.
    pub fn newest_ns(&self) -> Option<i64> {
        self.buf.back().map(|(t, _)| *t)
    }

    /// The pose at `t_ns`: interpolated inside the history; after the
    /// newest, extrapolated from the last two poses for up to
    /// [`EXTRAPOLATE_NS`] (a pose source one scan behind, the SLAM, still
    /// places this scan's hazards where the robot is now), then held;
    /// before the oldest, the oldest; `None` when empty.
    pub fn at(&self, t_ns: i64) -> Option<Pose> {
        let i = self.buf.partition_point(|(t, _)| *t <= t_ns);
        if i == self.buf.len() && i >= 2 {
            let (ta, a) = self.buf[i - 2];
            let (tb, b) = self.buf[i - 1];
            let ahead = (t_ns - tb).min(EXTRAPOLATE_NS);
            if ahead > 0 && tb > ta && tb - ta <= EXTRAPOLATE_NS {
                let f = ahead as f64 / (tb - ta) as f64;
                return Some(Pose {
                    x: b.x + (b.x - a.x) * f,
                    y: b.y + (b.y - a.y) * f,
                    yaw: wrap_angle(b.yaw + wrap_angle(b.yaw - a.yaw) * f),
                });
            }
        }
        match (
            i.checked_sub(1).and_then(|j| self.buf.get(j)),
            self.buf.get(i),
        ) {
            (Some(&(ta, a)), Some(&(tb, b))) => {
                let f = (t_ns - ta) as f64 / (tb - ta).max(1) as f64;
                Some(Pose {
                    x: a.x + (b.x - a.x) * f,
                    y: a.y + (b.y - a.y) * f,
                    yaw: a.yaw + wrap_angle(b.yaw - a.yaw) * f,
                })
            }
            (Some(&(_, a)), None) => Some(a),
            (None, Some(&(_, b))) => Some(b),
            (None, None) => None,
        }
    }

    /// Where the robot was at `then_ns`, in its own frame at `now_ns`:
    /// (x forward, y left, yaw) — identity without poses.
    pub fn motion(&self, then_ns: i64, now_ns: i64) -> Pose {
        let (Some(a), Some(b)) = (self.at(then_ns), self.at(now_ns)) else {
            return Pose::default();
        };
        a.relative_to(&b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(x: f64, y: f64, yaw: f64) -> Pose {
        Pose::new(x, y, yaw)
    }

    #[test]
    fn compose_and_relative_are_inverse_and_agree_with_nalgebra() {
        let a = Pose::new(1.0, -2.0, 0.7);
        let b = Pose::new(-0.3, 0.5, -2.9);
        let ab = a.compose(&b);
        let want = Pose::from_isometry(&(a.isometry() * b.isometry()));
        assert!((ab.x - want.x).abs() < 1e-12 && (ab.y - want.y).abs() < 1e-12);
        assert!(wrap_angle(ab.yaw - want.yaw).abs() < 1e-12);
        let back = ab.relative_to(&a);
        assert!((back.x - b.x).abs() < 1e-12 && (back.y - b.y).abs() < 1e-12);
        assert!(wrap_angle(back.yaw - b.yaw).abs() < 1e-12);
        let p = a.apply([0.4, 0.9]);
        let q = a.inverse_apply(p);
        assert!((q[0] - 0.4).abs() < 1e-12 && (q[1] - 0.9).abs() < 1e-12);
    }

    #[test]
    fn interpolates_and_expresses_motion_in_the_robot_frame() {
        let mut h = PoseHistory::new(1_000);
        assert_eq!(h.motion(0, 10), Pose::default(), "no poses: no motion");
        h.push(100, pose(0.0, 0.0, 3.0));
        h.push(200, pose(1.0, 0.0, -3.0));
        // Half way; the heading across ±π the short way.
        let p = h.at(150).unwrap();
        assert!((p.x - 0.5).abs() < 1e-12);
        assert!(
            (wrap_angle(p.yaw - std::f64::consts::PI)).abs() < 1e-9,
            "{}",
            p.yaw
        );
        assert_eq!(h.at(50), Some(pose(0.0, 0.0, 3.0)), "before: the oldest");
        // After: extrapolated from the last two (the yaw across ±π too).
        let p = h.at(250).unwrap();
        assert!((p.x - 1.5).abs() < 1e-12, "{p:?}");
        // ... but not from poses further apart than EXTRAPOLATE_NS, nor
        // further ahead than it.
        let mut far = PoseHistory::new(i64::MAX);
        far.push(0, pose(0.0, 0.0, 0.0));
        far.push(EXTRAPOLATE_NS * 2, pose(1.0, 0.0, 0.0));
        assert_eq!(
            far.at(EXTRAPOLATE_NS * 3),
            Some(pose(1.0, 0.0, 0.0)),
            "held"
        );
        let mut near = PoseHistory::new(i64::MAX);
        near.push(0, pose(0.0, 0.0, 0.0));
        near.push(100_000_000, pose(0.1, 0.0, 0.0));
        let p = near.at(10_000_000_000).unwrap();
        assert!(
            (p.x - 0.35).abs() < 1e-9,
            "at most EXTRAPOLATE_NS ahead: {p:?}"
        );
        // Facing +y, the robot a metre to its right was 1 m further on x.
        let mut h = PoseHistory::new(1_000);
        h.push(0, pose(1.0, 0.0, 0.0));
        h.push(100, pose(0.0, 0.0, std::f64::consts::FRAC_PI_2));
        let m = h.motion(0, 100);
        assert!(
            (m.x - 0.0).abs() < 1e-12 && (m.y + 1.0).abs() < 1e-12,
            "{m:?}"
        );
        assert!((m.yaw + std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        // Old poses age out; out-of-order ones are ignored.
        let mut h = PoseHistory::new(100);
        for t in 0..10 {
            h.push(t * 50, pose(t as f64, 0.0, 0.0));
        }
        h.push(10, pose(99.0, 0.0, 0.0));
        assert_eq!(h.at(0).unwrap().x, 7.0, "only the last 100 ns are kept");
    }
}
