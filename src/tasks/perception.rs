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
use crate::hub::LidarScan;
use crate::pipeline::fusion::{FusedPoint, Fusion, fuse, lidar_only};
use crate::pipeline::hotspot::{Clusterer, detect};
use crate::pipeline::lrr::laser_radar_ratio;
use crate::pipeline::temperature_mapping::{Projector, Tempered, temper};
use crate::supervisor::TaskCtx;

fn age_ms(host_ns: i64) -> u64 {
    (vlp16::source::now_ns() - host_ns).max(0) as u64 / 1_000_000
}

/// Applies `[perception] extrinsics_from_sim`.
fn effective(ctx: &TaskCtx) -> anyhow::Result<PerceptionConfig> {
    let c = ctx.config();
    let mut p = c.perception.clone();
    if p.extrinsics_from_sim {
        let s = crate::sim::scenario::Scenario::load(&c.sim.scenario)?;
        let (vs, fu, cam) = crate::offline::eval::settings(&s);
        let m = s.sensors.lidar.mount;
        p.virtual_scan = vs;
        p.fusion = fu;
        p.camera = cam;
        p.lidar_mount = [m.x, m.y, m.z, m.yaw_deg];
    }
    Ok(p)
}

/// The supervised perception task.
pub async fn run(ctx: TaskCtx, rx: Arc<Mutex<Receiver<LidarScan>>>) -> anyhow::Result<()> {
    let mut rx = rx.lock().await;
    let mut cfg = effective(&ctx)?;
    let mut loaded = ctx.config().perception.clone();
    let mut proj = Projector::new(cfg.camera);
    let (mut fusion, mut pts, mut tempered) = (
        Fusion::default(),
        Vec::<FusedPoint>::new(),
        Tempered::default(),
    );
    let (mut clusterer, mut hot, mut idx, mut lrr) =
        (Clusterer::default(), Vec::new(), Vec::new(), Vec::new());
    let mut tick = tokio::time::interval(Duration::from_secs(1));
    let mut reported_drops = rx.dropped();
    let mut flashover = Flashover::new(&cfg.flashover);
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
                    cfg = effective(&ctx)?;
                    proj = Projector::new(cfg.camera);
                }
                continue;
            }
            s = rx.recv() => s,
        };
        let Some(LidarScan {
            scan,
            rotation,
            host_ns,
        }) = item
        else {
            return Ok(());
        };
        let t0 = Instant::now();
        let mut notes = Vec::new();
        let radar = ctx.hub.radar_scan.borrow().clone();
        let radar = radar.filter(|r| age_ms(r.host_ns) <= cfg.max_radar_age_ms);
        let robot = *ctx.hub.pose.borrow();
        let [mx, my, _, myaw] = cfg.lidar_mount;
        // LiDAR frame → map frame through the robot pose and the mount.
        let to_map = |x: f64, y: f64| -> Option<[f64; 3]> {
            let p = robot?;
            let (s, c) = p.yaw.sin_cos();
            let (sx, sy) = (p.x + c * mx - s * my, p.y + s * mx + c * my);
            let (s2, c2) = (p.yaw + myaw.to_radians()).sin_cos();
            Some([sx + c2 * x - s2 * y, sy + s2 * x + c2 * y, 0.0])
        };
        match &radar {
            Some(r) => {
                // The radar scan at the rotation's time: mid-sweep (it
                // arrives when complete) to mid-rotation (10 Hz), through
                // the pose history.
                let radar_ns =
                    r.host_ns - (r.t_end_us.saturating_sub(r.t_start_us) as i64) * 1000 / 2;
                let motion = ctx
                    .hub
                    .pose_history
                    .lock()
                    .map(|h| h.motion(radar_ns, host_ns + 50_000_000))
                    .unwrap_or([0.0; 3]);
                let fusion_cfg = cfg.fusion.compensated(motion, [mx, my, myaw.to_radians()]);
                fuse(&scan, r, &fusion_cfg, &mut fusion);
                pts.clear();
                pts.extend_from_slice(&fusion.obstacle);
                if let Some(m) = laser_radar_ratio(&scan, &fusion.radar, &mut lrr) {
                    let smoke = 1.0 - m as f64;
                    if smoke >= cfg.low_visibility_level {
                        let pos = robot.map(|p| [p.x, p.y, 0.0]);
                        ctx.hub.detect(
                            Detection::new(
                                HazardKind::RemoteLowVisibility,
                                "lidar_radar",
                                Level::Warning,
                            )
                            .with_value((smoke * 100.0).round() / 100.0, "smoke_level")
                            .with_source("vlp16")
                            .with_source("mpr")
                            .with_detail("lrr", (m as f64 * 100.0).round() / 100.0)
                            .with_detail("type_i_bins", fusion.stats.type_i as u64)
                            .with_detail("type_ii_bins", fusion.stats.type_ii as u64)
                            .at(pos),
                        );
                    }
                }
            }
            None => {
                lidar_only(&scan, &mut pts);
                notes.push("fusion: no recent radar scan, LiDAR only".to_string());
            }
        }
        let frame = ctx.hub.thermal_frame.borrow().clone();
        match frame.filter(|f| age_ms(f.host_ns) <= cfg.max_thermal_age_ms && f.radiometric) {
            Some(f) => {
                flashover.check(&ctx, &cfg, &proj, &f, &rotation, &to_map);
                temper(&proj, &f, &pts, &mut tempered);
                let t_max = (cfg.hotspot_threshold_c + 273.15) as f32;
                for h in detect(
                    &mut clusterer,
                    &tempered.points,
                    t_max,
                    &cfg.cluster,
                    &mut hot,
                    &mut idx,
                ) {
                    let Some(pos) = to_map(h.position[0], h.position[1]) else {
                        notes.push("hotspot without a robot pose".into());
                        continue;
                    };
                    let c = h.mean_temperature - 273.15;
                    let level = if c >= 200.0 {
                        Level::Critical
                    } else {
                        Level::Warning
                    };
                    ctx.hub.detect(
                        Detection::new(HazardKind::RemoteHotspot, "", level)
                            .with_value((c * 10.0).round() / 10.0, "degC")
                            .with_source("vlp16")
                            .with_source("thermal")
                            .with_detail("points", h.points as u64)
                            .with_detail("position_variance", h.position_variance.to_vec())
                            .with_detail("temperature_variance", h.temperature_variance)
                            // Algorithm 1's per-hotspot frame and stamp: the
                            // position is in the map frame (the LiDAR-frame
                            // mean is kept too), the time is the rotation's.
                            .with_detail("frame", "map")
                            .with_detail("lidar_position", h.position.to_vec())
                            .with_sensor_time(rotation_time_s(&rotation))
                            .at(Some(pos)),
                    );
                }
            }
            None => notes.push("temperature mapping paused: no recent thermal frame".into()),
        }
        ctx.health.data(1);
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        let msg = format!(
            "{ms:.2} ms per rotation; type I {} type II {} of {} bins; scan age {} ms{}{}",
            fusion.stats.type_i,
            fusion.stats.type_ii,
            scan.len(),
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
    }
}

/// The rotation's sensor time, s since the Unix epoch (the device clock's
/// hour resolved by the driver).
fn rotation_time_s(r: &vlp16::Rotation) -> f64 {
    r.stamp.device_ns as f64 * 1e-9
}

/// Flashover indicators across rotations (see
/// [`crate::pipeline::flashover::FlashoverMonitor`]), raised as hazards.
struct Flashover {
    monitor: crate::pipeline::flashover::FlashoverMonitor,
}

impl Flashover {
    fn new(cfg: &crate::pipeline::flashover::FlashoverConfig) -> Flashover {
        Flashover {
            monitor: crate::pipeline::flashover::FlashoverMonitor::new(cfg),
        }
    }

    fn check(
        &mut self,
        ctx: &TaskCtx,
        cfg: &PerceptionConfig,
        proj: &Projector,
        frame: &thermal::ThermalFrame,
        rotation: &Arc<vlp16::Rotation>,
        to_map: &dyn Fn(f64, f64) -> Option<[f64; 3]>,
    ) {
        use crate::pipeline::flashover::Verdict;
        let doors = crate::pipeline::doors::detect(frame, &cfg.doors);
        let Some(a) = self.monitor.step(&doors, rotation, proj, &cfg.flashover) else {
            return;
        };
        let (v, door, smoke, bbox) = (a.verdict, &a.door, a.smoke, a.bbox);
        if v == Verdict::None {
            return;
        }
        let pos = bbox.and_then(|b| {
            to_map(
                ((b.lo[0] + b.hi[0]) / 2.0) as f64,
                ((b.lo[1] + b.hi[1]) / 2.0) as f64,
            )
        });
        let level = if v == Verdict::Warning {
            Level::Critical
        } else {
            Level::Info
        };
        let mut d = Detection::new(HazardKind::FlashoverWarning, "", level)
            .with_value((door.hottest_c() * 10.0).round() as f64 / 10.0, "degC")
            .with_source("thermal")
            .with_source("vlp16")
            .with_detail("rectangle", true)
            .with_detail("gradient", door.gradient)
            .with_detail("smoke", smoke)
            .with_detail(
                "profile_c",
                door.profile_c
                    .iter()
                    .map(|t| (*t * 10.0).round() as f64 / 10.0)
                    .collect::<Vec<_>>(),
            )
            .with_detail("hot", door.hottest_c() >= cfg.flashover.flashover_c)
            .at(pos);
        // Explicitly null when not measured: the tracker merges details.
        d = d.with_detail("sqme_m", a.sqme.map(|q| (q * 1000.0).round() / 1000.0));
        ctx.hub.detect(d);
    }
}
