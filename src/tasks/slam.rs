//! The SLAM task: the perception task's SLAM scans and the odometry (from
//! `ingest` or the simulator, nothing else) through [`Slam::step`]; the
//! pose goes to the hub (every hazard's map position) and to the feed's
//! `pose` topic, every scan.
//!
//! The map frame is the robot's pose when the SLAM starts: `[slam]
//! initial_pose`, or, on the simulator, the scenario's pose at the first
//! scan (so that the simulator's map and the SLAM's agree; only that one
//! pose is read, never the robot's path).

use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::sync::Mutex;

use crate::channel::Receiver;
use crate::feed::protocol::{ServerMsg, Topic};
use crate::health::State;
use crate::hub::{MapInput, SlamScan};
use crate::pipeline::slam::{Slam, SlamConfig};
use crate::pose::Pose;
use crate::supervisor::TaskCtx;

/// Odometry older than this (relative to the scan) is not used: the
/// filter predicts at constant velocity instead.
const ODOMETRY_FRESH_NS: i64 = 500_000_000;

/// The start pose: on the simulator the scenario's at `device_s` (the
/// first scan's time).
fn start_pose(ctx: &TaskCtx, device_s: f64) -> anyhow::Result<Pose> {
    start_pose_for(&ctx.config(), device_s)
}

/// [`start_pose`] for a config (`hazardd replay` starts its SLAM so too).
pub(crate) fn start_pose_for(c: &crate::config::Config, device_s: f64) -> anyhow::Result<Pose> {
    if c.lidar.source == crate::config::LidarSource::Sim {
        return crate::sim::source::start_pose(&c.sim.scenario, device_s);
    }
    let [x, y, yaw_deg] = c.slam.initial_pose;
    Ok(Pose::new(x, y, yaw_deg.to_radians()))
}

/// The supervised SLAM task.
pub async fn run(ctx: TaskCtx, rx: Arc<Mutex<Receiver<SlamScan>>>) -> anyhow::Result<()> {
    let mut rx = rx.lock().await;
    let mut loaded: SlamConfig = ctx.config().slam;
    let mut slam: Option<Slam> = None;
    // Until the first scan, the robot is where the map frame starts: a
    // reading that arrives first (gas, Wi-Fi) is placed there.
    ctx.hub
        .set_pose_from(start_pose(&ctx, 0.0)?, vlp16::source::now_ns(), "slam");
    let mut tick = tokio::time::interval(Duration::from_secs(1));
    let mut reported_drops = rx.dropped();
    let mut ms_ema = 0.0f64;
    loop {
        let item = tokio::select! {
            _ = ctx.shutdown.cancelled() => return Ok(()),
            _ = tick.tick() => {
                ctx.health.beat();
                let d = rx.dropped();
                ctx.health.dropped(d - reported_drops);
                reported_drops = d;
                if ctx.config().slam != loaded {
                    loaded = ctx.config().slam;
                    if let Some(s) = slam.as_mut() {
                        s.set_config(loaded);
                    }
                }
                continue;
            }
            s = rx.recv() => s,
        };
        let Some(scan) = item else { return Ok(()) };
        let slam = match &mut slam {
            Some(s) => s,
            None => slam.insert(Slam::new(loaded, start_pose(&ctx, scan.device_s)?)),
        };
        let odom = ctx
            .hub
            .odometry
            .lock()
            .ok()
            .and_then(|o| o.at(scan.host_ns, ODOMETRY_FRESH_NS).map(|p| (p, o.source)));
        let t0 = Instant::now();
        let t_s = scan.host_ns as f64 * 1e-9;
        let out =
            crate::hub::blocking(|| slam.step(t_s, &scan.points, odom.as_ref().map(|(p, _)| p)));
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        ms_ema = if ms_ema == 0.0 {
            ms
        } else {
            0.9 * ms_ema + 0.1 * ms
        };
        ctx.hub.set_pose_from(out.pose, scan.host_ns, "slam");
        if let Some(part) = scan.map {
            ctx.hub.map_inputs.send(MapInput {
                part,
                host_ns: scan.host_ns,
                robot: out.pose,
                submap: slam
                    .submaps()
                    .last()
                    .map_or((0, Pose::default()), |s| (s.id, s.pose)),
                poses: slam.submaps().iter().map(|s| (s.id, s.pose)).collect(),
            });
        }
        let st = slam.stats();
        let msg = pose_msg(
            humantime::format_rfc3339_millis(std::time::SystemTime::now()).to_string(),
            out.pose,
            st.match_ratio,
            st.loop_closures,
        );
        ctx.hub.publish(Topic::Pose, msg.to_line());
        ctx.health.data(1);
        let odometry = odom.map_or("none (constant velocity)", |(_, s)| s);
        let text = format!(
            "pose source: slam; odometry: {odometry}; match {:.2} (rms {:.3} m); rejected {} of {}; loop closures {}; submaps {} ({} trimmed), {} nodes, {:.1} MB; {ms_ema:.2} ms per scan",
            st.match_ratio,
            st.match_rms_m,
            st.rejected_matches,
            st.scans,
            st.loop_closures,
            st.submaps,
            st.submaps_trimmed,
            st.nodes,
            slam.bytes() as f64 / 1e6,
        );
        let lost = st.scans > 10 && !out.matched && st.match_ratio < loaded.min_match_ratio;
        ctx.health
            .set(if lost { State::Degraded } else { State::Ok }, text);
    }
}

/// The feed's `pose` line for the SLAM's pose `p` at `time` (RFC 3339),
/// rounded to a millimetre and a tenth of a milliradian; `hazardd replay`
/// publishes its own with it.
pub(crate) fn pose_msg(time: String, p: Pose, match_ratio: f64, loop_closures: u64) -> ServerMsg {
    ServerMsg::Pose {
        time,
        x: (p.x * 1000.0).round() / 1000.0,
        y: (p.y * 1000.0).round() / 1000.0,
        yaw: (p.yaw * 10000.0).round() / 10000.0,
        source: "slam".into(),
        match_ratio: Some((match_ratio * 100.0).round() / 100.0),
        loop_closures: Some(loop_closures),
    }
}
