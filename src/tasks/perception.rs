//! The perception task: virtual scans from the LiDAR task, the latest radar
//! scan and thermal frame from theirs, through fusion, the laser-radar
//! ratio, temperature mapping and hotspot detection into hazards.
//!
//! Policies when a sensor is missing: without a radar scan younger than
//! `max_radar_age_ms`, fusion falls back to LiDAR only and health says so;
//! without a thermal frame younger than `max_thermal_age_ms`, temperature
//! mapping (and with it hotspot detection) pauses.

use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::sync::Mutex;

use crate::channel::Receiver;
use crate::config::PerceptionConfig;
use crate::hazard::{Detection, HazardKind, Level};
use crate::health::State;
use crate::hub::{LidarScan, MapInput, MapPart};
use crate::pipeline::flashover::Verdict;
use crate::pipeline::map::rotation::MapRotation;
use crate::pipeline::perception::{
    FlashoverReading, MapHotspot, Perception, PerceptionInput, RadarInput, SmokeReading,
    ThermalInput,
};
use crate::pose::SweepMotion;
use crate::supervisor::TaskCtx;

fn age_ms(host_ns: i64) -> u64 {
    (vlp16::source::now_ns() - host_ns).max(0) as u64 / 1_000_000
}

/// Applies `[perception] extrinsics_from_sim` (the simulated sensors'
/// mounts, as `hazardd eval` takes them).
fn effective(ctx: &TaskCtx) -> anyhow::Result<PerceptionConfig> {
    let c = ctx.config();
    if c.perception.extrinsics_from_sim {
        return crate::sim::source::mounts(&c.sim.scenario, &c.perception);
    }
    Ok(c.perception.clone())
}

/// The supervised perception task.
pub async fn run(ctx: TaskCtx, rx: Arc<Mutex<Receiver<LidarScan>>>) -> anyhow::Result<()> {
    let mut rx = rx.lock().await;
    let mut loaded = ctx.config().perception.clone();
    let mut perception = Perception::new(&effective(&ctx)?);
    let mut tick = tokio::time::interval(Duration::from_secs(1));
    let mut reported_drops = rx.dropped();
    let mut slam_points = Vec::new();
    loop {
        let item = tokio::select! {
            _ = ctx.shutdown.cancelled() => return Ok(()),
            _ = tick.tick() => {
                ctx.health.beat();
                if !ctx.config().perception.enabled {
                    ctx.health.set(State::Disabled, "disabled in config");
                }
                let d = rx.dropped();
                ctx.health.dropped(d - reported_drops);
                reported_drops = d;
                // Hot reload: re-derive when the file's table changed.
                if ctx.config().perception != loaded {
                    loaded = ctx.config().perception.clone();
                    perception.reconfigure(&effective(&ctx)?);
                }
                continue;
            }
            s = rx.recv() => s,
        };
        let Some(LidarScan { rotation, host_ns }) = item else {
            return Ok(());
        };
        let t0 = Instant::now();
        let cfg = perception.config();
        let radar = ctx.hub.radar_scan.borrow().clone();
        let radar = radar.filter(|r| age_ms(r.host_ns) <= cfg.max_radar_age_ms);
        let frame = ctx.hub.thermal_frame.borrow().clone();
        let frame = frame.filter(|f| age_ms(f.host_ns) <= cfg.max_thermal_age_ms && f.radiometric);
        // Everything is brought to the rotation's middle (its first packet's
        // host time + half a rotation at the configured rpm): the robot's pose there, and
        // where it was when the radar swept (mid-sweep: a scan arrives when
        // complete) and when the frame was exposed.
        let rotation_ns = (60e9 / ctx.config().lidar.rpm.max(1.0)) as i64;
        let mid_ns = host_ns + rotation_ns / 2;
        let history = ctx.hub.pose_history.lock().ok();
        let robot = history
            .as_ref()
            .and_then(|h| h.at(mid_ns))
            .or(*ctx.hub.pose.borrow());
        // Motion over a fraction of a second (de-skew, the radar's and
        // the camera's times) from the odometry when it is fresh: it is
        // smooth where the SLAM's estimate jitters by a match, and a
        // compensation built on the SLAM's own estimate would feed its
        // errors back into the next scan.
        let odometry = ctx
            .hub
            .odometry
            .lock()
            .ok()
            .filter(|o| o.at(mid_ns, 500_000_000).is_some());
        let motion_source = odometry.as_ref().map(|o| &o.history).or(history.as_deref());
        let flashover_c = cfg.flashover.flashover_c;
        let (radar_input, thermal_input, sweep) = motion_inputs(
            motion_source,
            host_ns,
            rotation_ns,
            radar.as_deref(),
            frame.as_deref(),
        );
        drop(odometry);
        drop(history);
        let bins = perception.config().virtual_scan.bins;
        // A rotation is milliseconds of CPU work: off the async workers,
        // so that the hub and the feed never wait behind it.
        let input = PerceptionInput {
            rotation: &rotation,
            sweep: sweep.as_ref(),
            radar: radar_input,
            thermal: thermal_input,
            robot,
        };
        crate::hub::blocking(|| {
            perception.step(&input);
        });
        let out = perception.output();
        let mut notes = Vec::new();
        if !out.radar_fused {
            notes.push("fusion: no recent radar scan, LiDAR only".to_string());
        }
        if !out.thermal_used {
            notes.push("temperature mapping paused: no recent thermal frame".into());
        }
        let position = robot.map(|p| [p.x, p.y, 0.0]);
        if let Some(smoke) = out.smoke.filter(|s| s.raised) {
            ctx.hub.detect(smoke_detection(&smoke, out, position));
        }
        if let Some(f) = out
            .flashover
            .as_ref()
            .filter(|f| f.assessment.verdict != Verdict::None)
        {
            ctx.hub.detect(flashover_detection(f, flashover_c));
        }
        let sensor_time = rotation_time_s(&rotation);
        // With the map on, the map task raises the remote hotspots from its
        // hotspot layer (one per object, not one per frame's cluster).
        let map_on = ctx.config().map.enabled;
        let mut features = Vec::new();
        for h in &out.hotspots {
            match hotspot_detection(h, sensor_time) {
                Some(d) if map_on => features.push(d),
                Some(d) => ctx.hub.detect(d),
                None => notes.push("hotspot without a robot pose".into()),
            }
        }
        let map_part = map_on.then(|| {
            let mut rotation = MapRotation::default();
            rotation.fill(&perception);
            Box::new(MapPart {
                rotation,
                features,
                door: out.flashover.as_ref().and_then(|f| f.map_position),
            })
        });
        ctx.health.data(1);
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        let msg = format!(
            "{ms:.2} ms per rotation; type I {} type II {} of {} bins; scan age {} ms{}{}",
            out.fusion.type_i,
            out.fusion.type_ii,
            bins,
            age_ms(host_ns),
            if notes.is_empty() { "" } else { "; " },
            notes.join("; ")
        );
        ctx.health.set(
            if notes.is_empty() {
                State::Ok
            } else {
                State::Degraded
            },
            msg,
        );
        if ctx.config().slam.enabled {
            perception.slam_scan(&mut slam_points);
            ctx.hub.slam_scans.send(crate::hub::SlamScan {
                host_ns: mid_ns,
                device_s: rotation.stamp.device_us_past_hour as f64 * 1e-6
                    + rotation_ns as f64 * 0.5e-9,
                points: std::mem::take(&mut slam_points),
                map: map_part,
            });
        } else if let (Some(part), Some(robot)) = (map_part, robot) {
            // No SLAM: the pose perception used (the simulator's truth or
            // `ingest`), one submap in the map frame.
            ctx.hub.map_inputs.send(MapInput {
                part,
                host_ns: mid_ns,
                robot,
                submap: (0, crate::pose::Pose::default()),
                poses: Vec::new(),
            });
        }
    }
}

/// The radar scan and the frame with the robot's motion since they were
/// taken, and the motion across the rotation (for de-skewing), all
/// relative to the rotation's middle, from the pose history `h` (the
/// odometry's when fresh): what the perception task and `hazardd
/// replay` give perception.
pub(crate) fn motion_inputs<'a>(
    h: Option<&crate::pose::PoseHistory>,
    host_ns: i64,
    rotation_ns: i64,
    radar: Option<&'a mpr::RadarScan>,
    frame: Option<&'a thermal::ThermalFrame>,
) -> (
    Option<RadarInput<'a>>,
    Option<ThermalInput<'a>>,
    Option<SweepMotion>,
) {
    let mid_ns = host_ns + rotation_ns / 2;
    let motion = |then_ns: i64| h.map(|h| h.motion(then_ns, mid_ns)).unwrap_or_default();
    let radar = radar.map(|r| RadarInput {
        scan: r,
        // Mid-sweep: a scan arrives when complete.
        motion: motion(r.host_ns - (r.t_end_us.saturating_sub(r.t_start_us) as i64) * 1000 / 2),
    });
    let thermal = frame.map(|f| ThermalInput {
        frame: f,
        motion: motion(f.host_ns),
    });
    // The robot's motion across the rotation (10 Hz), for de-skewing.
    let sweep = h.and_then(|h| {
        let mid = h.at(mid_ns)?;
        Some(SweepMotion::new(rotation_ns as f32 * 1e-3, |t_us| {
            h.at(host_ns + (t_us * 1e3) as i64)
                .map(|p| p.relative_to(&mid))
                .unwrap_or_default()
        }))
    });
    (radar, thermal, sweep)
}

/// A remote low-visibility hazard at the robot's position.
pub(crate) fn smoke_detection(
    s: &SmokeReading,
    out: &crate::pipeline::perception::PerceptionOutput,
    position: Option<[f64; 3]>,
) -> Detection {
    Detection::new(
        HazardKind::RemoteLowVisibility,
        "lidar_radar",
        Level::Warning,
    )
    .with_value((s.level * 100.0).round() / 100.0, "smoke_level")
    .with_source("vlp16")
    .with_source("mpr")
    .with_detail("lrr", (s.lrr as f64 * 100.0).round() / 100.0)
    .with_detail("type_i_bins", out.fusion.type_i as u64)
    .with_detail("type_ii_bins", out.fusion.type_ii as u64)
    .at(position)
}

/// A remote hotspot; `None` without a map position.
pub(crate) fn hotspot_detection(m: &MapHotspot, sensor_time_s: f64) -> Option<Detection> {
    let pos = m.map_position?;
    let h = &m.hotspot;
    let level = if m.critical {
        Level::Critical
    } else {
        Level::Warning
    };
    Some(
        Detection::new(HazardKind::RemoteHotspot, "", level)
            .with_value((m.celsius * 10.0).round() / 10.0, "degC")
            .with_source("vlp16")
            .with_source("thermal")
            .with_detail("points", h.points as u64)
            .with_detail("position_variance", h.position_variance.to_vec())
            .with_detail("temperature_variance", h.temperature_variance)
            // Algorithm 1's per-hotspot frame and stamp: the position is in
            // the map frame (the LiDAR-frame mean is kept too), the time is
            // the rotation's.
            .with_detail("frame", "map")
            .with_detail("lidar_position", h.position.to_vec())
            // The same object as the flashover_warning at this door.
            .with_detail("on_door", m.on_door)
            .with_sensor_time(sensor_time_s)
            .at(Some(pos)),
    )
}

/// A flashover warning (critical) or partial indication (info).
pub(crate) fn flashover_detection(f: &FlashoverReading, flashover_c: f32) -> Detection {
    let a = &f.assessment;
    let door = &a.door;
    let level = if a.verdict == Verdict::Warning {
        Level::Critical
    } else {
        Level::Info
    };
    Detection::new(HazardKind::FlashoverWarning, "", level)
        .with_value((door.hottest_c() * 10.0).round() as f64 / 10.0, "degC")
        .with_source("thermal")
        .with_source("vlp16")
        .with_detail("rectangle", true)
        .with_detail("gradient", door.gradient)
        .with_detail("smoke", a.smoke)
        .with_detail(
            "profile_c",
            door.profile_c
                .iter()
                .map(|t| (*t * 10.0).round() as f64 / 10.0)
                .collect::<Vec<_>>(),
        )
        .with_detail("hot", door.hottest_c() >= flashover_c)
        // Explicitly null when not measured: the tracker merges details.
        .with_detail("sqme_m", a.sqme.map(|q| (q * 1000.0).round() / 1000.0))
        .at(f.map_position)
}

/// The rotation's sensor time, s since the Unix epoch (the device clock's
/// hour resolved by the driver).
pub(crate) fn rotation_time_s(r: &vlp16::Rotation) -> f64 {
    r.stamp.device_ns as f64 * 1e-9
}
