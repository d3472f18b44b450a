//! A short history of robot poses, so that sensors sampled at different
//! times can be brought to one instant (the radar scan to the LiDAR
//! rotation's time, for fusion). Poses come from the pose feed (the
//! simulator, odometry, later SLAM); between samples the pose is
//! interpolated linearly, the heading along the shorter way round.

use std::collections::VecDeque;

use crate::feed::protocol::Pose;

/// Poses with their host times (ns), oldest first.
#[derive(Debug, Clone)]
pub struct PoseHistory {
    buf: VecDeque<(i64, Pose)>,
    span_ns: i64,
}

/// An angle in radians brought into [−π, π).
pub fn wrap_angle(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

/// Pose `then` (x, y, yaw) expressed in the frame of pose `now`: (x
/// forward, y left, yaw), both given in one common frame.
pub fn relative(then: [f64; 3], now: [f64; 3]) -> [f64; 3] {
    let (s, c) = now[2].sin_cos();
    let (dx, dy) = (then[0] - now[0], then[1] - now[1]);
    [
        c * dx + s * dy,
        -s * dx + c * dy,
        wrap_angle(then[2] - now[2]),
    ]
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

    /// The pose at `t_ns`: interpolated inside the history, the nearest
    /// end outside it; `None` when empty.
    pub fn at(&self, t_ns: i64) -> Option<Pose> {
        let i = self.buf.partition_point(|(t, _)| *t <= t_ns);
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
    pub fn motion(&self, then_ns: i64, now_ns: i64) -> [f64; 3] {
        let (Some(a), Some(b)) = (self.at(then_ns), self.at(now_ns)) else {
            return [0.0; 3];
        };
        relative([a.x, a.y, a.yaw], [b.x, b.y, b.yaw])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(x: f64, y: f64, yaw: f64) -> Pose {
        Pose { x, y, yaw }
    }

    #[test]
    fn interpolates_and_expresses_motion_in_the_robot_frame() {
        let mut h = PoseHistory::new(1_000);
        assert_eq!(h.motion(0, 10), [0.0; 3], "no poses: no motion");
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
        assert_eq!(h.at(250), Some(pose(1.0, 0.0, -3.0)), "after: the newest");
        // Facing +y, the robot a metre to its right was 1 m further on x.
        let mut h = PoseHistory::new(1_000);
        h.push(0, pose(1.0, 0.0, 0.0));
        h.push(100, pose(0.0, 0.0, std::f64::consts::FRAC_PI_2));
        let m = h.motion(0, 100);
        assert!(
            (m[0] - 0.0).abs() < 1e-12 && (m[1] + 1.0).abs() < 1e-12,
            "{m:?}"
        );
        assert!((m[2] + std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        // Old poses age out; out-of-order ones are ignored.
        let mut h = PoseHistory::new(100);
        for t in 0..10 {
            h.push(t * 50, pose(t as f64, 0.0, 0.0));
        }
        h.push(10, pose(99.0, 0.0, 0.0));
        assert_eq!(h.at(0).unwrap().x, 7.0, "only the last 100 ns are kept");
    }
}
