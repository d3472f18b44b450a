//! What of the tapped data reaches the live view: a viewer's link is a
//! Wi-Fi hop from a robot in a burning building, not the robot's bus. The
//! raw datagrams and the pose inputs stay in the recording; point clouds
//! and thermal images are rate-limited and clouds thinned; scans, the
//! pose, hazards and health pass (they are small).

use super::VizConfig;
use crate::record::Item;

/// A rate limit per channel, on the items' own (host receive) clocks, so
/// it is deterministic and a replay decimates like live.
#[derive(Debug, Default, Clone)]
pub struct Decimator {
    last_cloud_ns: Option<u64>,
    last_thermal_ns: Option<u64>,
}

/// Whether an item at `t` is due, `period` after the last one passed.
/// 10 % slack: a 10 Hz sensor at 5 Hz passes every second rotation even
/// with jitter, not every third. A clock that went back passes (and
/// restarts the limit).
fn due(last: &mut Option<u64>, t: u64, period: u64) -> bool {
    let ok = match *last {
        Some(l) if t >= l => t - l + period / 10 >= period,
        _ => true,
    };
    if ok {
        *last = Some(t);
    }
    ok
}

impl Decimator {
    /// Whether `item` goes to the viewers.
    pub fn admit(&mut self, cfg: &VizConfig, item: &Item) -> bool {
        match item {
            Item::Raw { .. } | Item::PoseInput { .. } | Item::Readings { .. } => false,
            Item::Cloud(r) => due(
                &mut self.last_cloud_ns,
                r.stamp.host_ns.max(0) as u64,
                (1e9 / cfg.points_hz.max(1e-3)) as u64,
            ),
            Item::Thermal(f) => due(
                &mut self.last_thermal_ns,
                f.host_ns.max(0) as u64,
                cfg.thermal_period_ms.saturating_mul(1_000_000),
            ),
            Item::Scans { .. } | Item::Line { .. } | Item::Map { .. } => true,
        }
    }
}

/// Every how many points a cloud of `points` is thinned to at most `max`.
pub fn thin_step(points: usize, max: usize) -> usize {
    points.div_ceil(max.max(1)).max(1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    fn thermal_at(ms: u64) -> Item {
        let mut f = thermal::ThermalFrame::from_centikelvin(1, 1, &[29315]);
        f.host_ns = (ms * 1_000_000) as i64;
        Item::Thermal(Arc::new(f))
    }

    #[test]
    fn thermal_frames_are_rate_limited_with_slack_for_jitter() {
        let cfg = VizConfig {
            thermal_period_ms: 500,
            ..VizConfig::default()
        };
        let mut d = Decimator::default();
        // 9 Hz with jitter for 10 s: 2 a second pass.
        let passed = (0..90u64)
            .filter(|k| d.admit(&cfg, &thermal_at(k * 111 + (k % 3) * 4)))
            .count();
        assert!((18..=21).contains(&passed), "{passed}");
        // A clock that went back is not a frozen view.
        assert!(d.admit(&cfg, &thermal_at(10)));
    }

    #[test]
    fn raw_data_and_pose_inputs_stay_out_lines_pass() {
        let cfg = VizConfig::default();
        let mut d = Decimator::default();
        let raw = Item::Raw {
            topic: crate::record::RawTopic::Vlp16Data,
            log_ns: 1,
            data: vec![0; 4],
        };
        assert!(!d.admit(&cfg, &raw));
        let line = Item::Line {
            topic: crate::feed::protocol::Topic::Hazards,
            log_ns: 1,
            line: "{}".into(),
        };
        for _ in 0..100 {
            assert!(d.admit(&cfg, &line));
        }
    }

    #[test]
    fn thinning_keeps_a_cloud_under_its_bound() {
        assert_eq!(thin_step(28_800, 10_000), 3);
        assert_eq!(thin_step(10_000, 10_000), 1);
        assert_eq!(thin_step(0, 10_000), 1);
        for n in [1, 999, 28_801, 57_600] {
            let k = thin_step(n, 1000);
            assert!(n.div_ceil(k) <= 1000 && (k == 1 || n.div_ceil(k - 1) > 1000));
        }
    }
}
