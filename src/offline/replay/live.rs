//! A served replay's processed data, handed to its hub as the daemon's
//! tasks hand theirs: the point clouds, thermal frames and placed scans
//! to the tap (so `--viz` serves the live view from a replay, decimated
//! on the recording's clock like live), the pose to the feed's `pose`
//! topic, the stitched map to the feed's `map` topic.
//!
//! What the live view then shows carries the recording's receive times
//! (the clouds, scans and transforms) beside the replaying machine's
//! (the hazards and health lines, stamped as they are published), as a
//! viewer of the live daemon sees host times throughout: scrubbing a
//! mission by its own times is the MCAP file's job, opened in the viewer.

use std::sync::Arc;
use std::time::{Duration, SystemTime};

use vlp16::rotation::Rotation;

use crate::feed::protocol::Topic;
use crate::hub::Hub;
use crate::pipeline::map::rotation::MapRotation;
use crate::pipeline::map::stitch::Stitched;
use crate::pose::Pose;
use crate::tasks::map::MapState;

/// The hub a served replay feeds, and when it last announced a map.
pub(super) struct Live {
    hub: Arc<Hub>,
    /// The last `map_info` announced: (version, recording time, ns).
    announced: Option<(u64, i64)>,
}

impl Live {
    pub(super) fn new(hub: Arc<Hub>) -> Live {
        Live {
            hub,
            announced: None,
        }
    }

    /// A complete rotation, as the LiDAR task taps it.
    pub(super) fn cloud(&self, r: &Arc<Rotation>) {
        self.hub.tap.cloud(r);
    }

    /// A thermal frame, as the thermal task taps it.
    pub(super) fn thermal(&self, f: &Arc<thermal::ThermalFrame>) {
        self.hub.tap.thermal(f);
    }

    /// One rotation's placed scans, as the map task taps them.
    pub(super) fn scans(&self, host_ns: i64, robot: Pose, rotation: &MapRotation) {
        self.hub.tap.scans(host_ns, robot, rotation);
    }

    /// The SLAM's pose at `host_ns` (recording time), as the SLAM task
    /// publishes it.
    pub(super) fn pose(&self, host_ns: i64, p: Pose, match_ratio: f64, loop_closures: u64) {
        self.hub.set_pose(p, host_ns);
        let msg = crate::tasks::slam::pose_msg(rfc3339(host_ns), p, match_ratio, loop_closures);
        self.hub.publish(Topic::Pose, msg.to_line());
    }

    /// A new stitched map (cropped), version `version`, at `now_ns`
    /// (recording time): the hub's map for `map` requests and the live
    /// view; `map_info` announced at most every `period_ms` of the
    /// recording, as the map task announces it.
    pub(super) fn map(
        &mut self,
        state: &MapState,
        st: &Stitched,
        version: u64,
        now_ns: i64,
        period_ms: u64,
    ) {
        let mut snap = state.snapshot(st.clone(), version);
        // The recording's time, as the pose's.
        snap.time = rfc3339(now_ns);
        let snap = Arc::new(snap);
        let period_ns = period_ms.saturating_mul(1_000_000) as i64;
        let due = self
            .announced
            .is_none_or(|(v, at)| v != version && now_ns - at >= period_ns);
        if due {
            self.hub.publish(Topic::Map, snap.info_line());
            self.announced = Some((version, now_ns));
        }
        self.hub.map.send_replace(Some(snap));
    }
}

/// A recording time (ns since the epoch) as RFC 3339, milliseconds.
fn rfc3339(ns: i64) -> String {
    let at = SystemTime::UNIX_EPOCH + Duration::from_nanos(ns.max(0) as u64);
    humantime::format_rfc3339_millis(at).to_string()
}
