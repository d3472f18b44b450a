//! `hazardd eval SCENARIO [--config FILE] [--lidar-only] [--explain]`: the
//! simulator's wire bytes run through the real decoders and the daemon's
//! own pipeline step ([`crate::pipeline::perception::Perception`]) with the
//! daemon's config, scored against the ground truth: hotspot precision,
//! recall and position error, the share of fog points that fusion
//! rejects, and for scenarios with doors the flashover timeline.
//!
//! The inputs are chosen as the daemon chooses them: each rotation is
//! processed when it completes, with the latest complete radar sweep and
//! the latest thermal frame at that instant (within `max_radar_age_ms` and
//! `max_thermal_age_ms`), the robot's pose at the rotation's middle, and
//! both older measurements brought to that pose. The extrinsics always
//! come from the scenario (as `extrinsics_from_sim = true`), the robot's
//! pose is the simulator's truth: eval scores perception, not odometry.

pub mod mapping;
mod slam;
mod truth;

use std::collections::BTreeMap;
use std::sync::Arc;

use serde::Serialize;
use vlp16::rotation::{Assembler, AssemblerConfig};
use vlp16::{DataPacket, Decoder, DecoderConfig};

use crate::config::{Config, LidarSource};
use crate::pipeline::flashover::Verdict;
use crate::pipeline::perception::{Perception, PerceptionInput, RadarInput, ThermalInput};
use crate::pipeline::virtual_scan::Scan2d;
use crate::pose::{Pose, SweepMotion};
use crate::sim::camera::render_thermal;
use crate::sim::extrinsics::perception_config;
use crate::sim::scenario::Scenario;
use crate::sim::scene::Scene;
use crate::sim::sensors::{LidarSim, pose_at, sensor_pose};
pub use truth::PointCause;
use truth::{View, classify, hot_objects};

/// How to run an evaluation.
#[derive(Debug, Clone)]
pub struct EvalOptions {
    /// Simulator seed.
    pub seed: u64,
    /// Simulated seconds.
    pub duration_s: f64,
    /// Hotspots from the pure LiDAR scan (the paper's Fig. 9b).
    pub lidar_only: bool,
    /// A detection within this of a hot object (plan view) is a true
    /// positive; the scoring's own tolerance, not a pipeline setting.
    pub match_radius_m: f64,
    /// List every false hotspot with its position and cause.
    pub explain: bool,
    /// Write each rotation's tempered scan S_Temp here, one PCD per
    /// rotation (x, y, z in the LiDAR frame, m; `temperature` in °C), for
    /// `hazardd hotspots`.
    pub export_tempered: Option<std::path::PathBuf>,
    /// Place perception with the simulator's true pose (`--pose truth`)
    /// instead of the SLAM's estimate; the SLAM is not run.
    pub pose_truth: bool,
    /// Give the SLAM the simulator's noisy odometry (off: it predicts at
    /// constant velocity).
    pub odometry: bool,
}

impl EvalOptions {
    /// `duration_s` of seed `seed`, fused, the default 0.7 m match radius,
    /// no listing of false hotspots.
    pub fn new(seed: u64, duration_s: f64) -> EvalOptions {
        EvalOptions {
            seed,
            duration_s,
            lidar_only: false,
            match_radius_m: 0.7,
            explain: false,
            export_tempered: None,
            pose_truth: false,
            odometry: true,
        }
    }
}

/// One hot object's score.
#[derive(Debug, Clone, Serialize)]
pub struct TargetScore {
    /// The scenario's name.
    pub name: String,
    /// Rotations (with a thermal frame) in which the camera could see it.
    pub in_view_rotations: usize,
    /// Whether it was ever in the camera's view: a target never seen is
    /// not a miss, and does not count in the recall.
    pub ever_in_view: bool,
    /// True positives matched to it.
    pub detections: usize,
    /// Detected at least once.
    pub found: bool,
    /// Mean plan-view distance of its detections, m.
    pub position_error_m: Option<f64>,
}

/// Hotspot scores.
#[derive(Debug, Clone, Serialize)]
pub struct HotspotScore {
    /// True positives over all detections.
    pub precision: f64,
    /// Hot objects detected at least once over those ever in view.
    pub recall: f64,
    /// Mean distance of true positives to their target (map frame, xy).
    pub position_error_m: f64,
    /// Detections over all rotations.
    pub detections: usize,
    /// Detections within the match radius of a hot object.
    pub true_positives: usize,
    /// The others.
    pub false_positives: usize,
    /// False positives by the cause of most of their points.
    pub false_by_cause: BTreeMap<PointCause, usize>,
    /// Per hot object.
    pub targets: Vec<TargetScore>,
}

/// One false hotspot, with `--explain`.
#[derive(Debug, Clone, Serialize)]
pub struct FalseHotspot {
    /// Rotation time, s.
    pub t_s: f64,
    /// Map position (x, y).
    pub position: [f64; 2],
    /// Mean temperature, °C.
    pub mean_c: f64,
    /// Points in the cluster.
    pub points: usize,
    /// The nearest hot object and its distance.
    pub nearest: Option<(String, f64)>,
    /// Its points by what they really were.
    pub point_causes: BTreeMap<PointCause, usize>,
    /// Its points by their fusion origin (lidar, radar, fused).
    pub point_origins: BTreeMap<String, usize>,
    /// The cause of most of its points.
    pub cause: PointCause,
}

/// Fusion scores.
#[derive(Debug, Clone, Serialize)]
pub struct FusionScore {
    /// Share of LiDAR fog points (shorter than the true surface) that
    /// fusion replaced by radar.
    pub fog_points_rejected: f64,
    /// LiDAR fog points seen.
    pub fog_points: u64,
    /// Type I bins.
    pub type_i: u64,
    /// Type II bins.
    pub type_ii: u64,
    /// Mean laser-radar ratio over the run.
    pub mean_lrr: f64,
}

/// Flashover scores on a scenario with doors.
#[derive(Debug, Clone, Serialize)]
pub struct FlashoverScore {
    /// When the first smoke volume appears.
    pub smoke_onset_s: Option<f64>,
    /// First rotation with a partial indication.
    pub first_partial_s: Option<f64>,
    /// First rotation with a flashover warning.
    pub first_warning_s: Option<f64>,
    /// Warning delay after the smoke onset.
    pub warning_delay_s: Option<f64>,
    /// SQME per rotation (time, metres): the deliverable's Fig. 14.
    pub sqme: Vec<(f64, f64)>,
}

/// What `eval` prints.
#[derive(Debug, Clone, Serialize)]
pub struct EvalOut {
    /// Scenario.
    pub scenario: String,
    /// Seed.
    pub seed: u64,
    /// Whether hotspots came from pure LiDAR scans.
    pub lidar_only: bool,
    /// The hotspot threshold used, °C (from the config).
    pub hotspot_threshold_c: f64,
    /// Complete rotations processed.
    pub rotations: usize,
    /// Rotations that had a thermal frame.
    pub rotations_with_frame: usize,
    /// Hotspot scores.
    pub hotspots: HotspotScore,
    /// Fusion scores.
    pub fusion: FusionScore,
    /// Flashover scores, for scenarios with doors.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub flashover: Option<FlashoverScore>,
    /// The SLAM's trajectory error (absent with `--pose truth` or
    /// `[slam] enabled = false`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub slam: Option<slam::SlamScore>,
    /// Every false hotspot, with `--explain`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub false_hotspots: Option<Vec<FalseHotspot>>,
}

/// Plays the scenario's simulated LiDAR wire bytes for `duration_s` through
/// the real decoder and assembler, calling `f` on each complete rotation.
pub fn for_each_rotation(
    s: &Scenario,
    seed: u64,
    duration_s: f64,
    decoder: DecoderConfig,
    mut f: impl FnMut(&vlp16::Rotation),
) -> anyhow::Result<()> {
    let decoder = Decoder::new(decoder);
    let mut asm = Assembler::new(AssemblerConfig::default());
    let mut lidar = LidarSim::new(s, seed);
    let n_packets = (duration_s * 1e6 / crate::sim::sensors::PACKET_US) as usize;
    for _ in 0..n_packets {
        let (_, bytes) = lidar.next_packet();
        let p = DataPacket::parse(bytes)?;
        asm.push(&decoder, &p, 0, &mut |r| {
            if r.complete {
                f(r);
            }
        });
    }
    Ok(())
}

/// Thermal frames rendered on demand, the latest kept.
struct Frames<'a> {
    s: &'a Scenario,
    cache: Option<(u64, thermal::ThermalFrame)>,
}

impl Frames<'_> {
    fn get(&mut self, k: u64) -> &thermal::ThermalFrame {
        let th = &self.s.sensors.thermal;
        if self.cache.as_ref().is_none_or(|(ck, _)| *ck != k) {
            let ck = render_thermal(self.s, k as f64 / th.rate_hz).centikelvin;
            self.cache = Some((
                k,
                thermal::ThermalFrame::from_centikelvin(th.width, th.height, &ck),
            ));
        }
        match &mut self.cache {
            Some((_, f)) => f,
            None => unreachable!("filled above"),
        }
    }
}

/// Per-target tallies.
#[derive(Debug, Clone, Default)]
struct Tally {
    in_view: usize,
    tp: usize,
    err: f64,
}

/// Runs the evaluation of scenario `s` with the daemon config `cfg`.
pub fn eval(s: &Scenario, cfg: &Config, o: &EvalOptions) -> anyhow::Result<EvalOut> {
    eval_with_map(s, cfg, o, None)
}

/// [`eval`], building the hazard map into `map` as it goes.
pub fn eval_with_map(
    s: &Scenario,
    cfg: &Config,
    o: &EvalOptions,
    mut map: Option<&mut mapping::EvalMap>,
) -> anyhow::Result<EvalOut> {
    let pcfg = perception_config(s, &cfg.perception);
    let mut perception = Perception::new(&pcfg);
    perception.lidar_only = o.lidar_only;
    let lidar_cfg = crate::config::LidarConfig {
        source: LidarSource::Sim,
        ..cfg.lidar.clone()
    };
    let period_s = 60.0 / s.sensors.lidar.rpm.max(1.0);
    let threshold_c = pcfg.hotspot_threshold_c;
    let hot = hot_objects(s, threshold_c, o.duration_s);
    let scene = Scene::new(s);
    let rate = s.sensors.radar.sweep_rate_hz;
    let sweeps = (o.duration_s * rate).floor() as usize;
    let scans = crate::sim::samples::radar_scans(s, o.seed, sweeps)?;
    let th = &s.sensors.thermal;
    let mut frames = Frames { s, cache: None };
    let lidar_mount = &s.sensors.lidar.mount;
    if let Some(dir) = &o.export_tempered {
        std::fs::create_dir_all(dir).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
    }
    let mut export_error: Option<anyhow::Error> = None;
    let mut exported = 0usize;
    let mut tally = vec![Tally::default(); hot.len()];
    let (mut fp, mut false_by_cause) = (0usize, BTreeMap::new());
    let mut explained = Vec::new();
    let (mut fog_points, mut fog_rejected, mut type_i, mut type_ii) = (0u64, 0u64, 0u64, 0u64);
    let (mut lrr_sum, mut lrr_n) = (0.0f64, 0usize);
    let (mut rotations, mut with_frame) = (0usize, 0usize);
    let mut flash = FlashoverScore {
        smoke_onset_s: s.fog.iter().map(|f| f.start_s).reduce(f64::min),
        first_partial_s: None,
        first_warning_s: None,
        warning_delay_s: None,
        sqme: Vec::new(),
    };
    let mut slam = (cfg.slam.enabled && !o.pose_truth)
        .then(|| slam::EvalSlam::new(s, cfg.slam, o.seed, o.odometry));
    for_each_rotation(s, o.seed, o.duration_s, lidar_cfg.decoder_config(), |r| {
        rotations += 1;
        let t0 = r.stamp.device_us_past_hour as f64 * 1e-6;
        let (t_mid, t_done) = (t0 + period_s / 2.0, t0 + period_s);
        // Where perception believes the robot is: the SLAM's estimate, or
        // the truth with `--pose truth`; its motion between two instants
        // (de-skew, the radar's and the camera's times) from the odometry
        // when there is some, as in the daemon.
        if let Some(e) = slam.as_mut() {
            e.advance(t_mid);
        }
        let robot = slam
            .as_ref()
            .map_or_else(|| pose_at(s, t_mid), |e| e.pose_at(t_mid));
        let motion = |then: f64| match &slam {
            Some(e) => e.motion(then, t_mid),
            None => pose_at(s, then).relative_to(&robot),
        };
        let sweep = SweepMotion::new((period_s * 1e6) as f32, |t_us| {
            motion(t0 + t_us as f64 * 1e-6)
        });
        // The latest complete sweep when the rotation completes (sweep k
        // ends at (k + 1) / rate), taken mid-sweep.
        let radar = ((t_done * rate).floor() as usize)
            .checked_sub(1)
            .filter(|k| t_done - (*k + 1) as f64 / rate <= pcfg.max_radar_age_ms as f64 / 1e3)
            .and_then(|k| scans.get(k).map(|sc| (k, sc)))
            .map(|(k, scan)| RadarInput {
                scan,
                motion: motion((k as f64 + 0.5) / rate),
            });
        // The latest frame, exposed at k / rate.
        let fk = (t_done * th.rate_hz).floor() as u64;
        let ft = fk as f64 / th.rate_hz;
        let use_frame = t_done - ft <= pcfg.max_thermal_age_ms as f64 / 1e3;
        let frame = use_frame.then(|| frames.get(fk));
        with_frame += usize::from(frame.is_some());
        let rotation = Arc::new(r.snapshot());
        // The scoring's own geometry is the truth's.
        let truth_robot = pose_at(s, t_mid);
        let lidar_pose = truth_robot.compose(&lidar_mount.pose());
        let out = perception.step(&PerceptionInput {
            rotation: &rotation,
            sweep: Some(&sweep),
            radar,
            thermal: frame.map(|frame| ThermalInput {
                frame,
                motion: motion(ft),
            }),
            robot: Some(robot),
        });
        type_i += out.fusion.type_i as u64;
        type_ii += out.fusion.type_ii as u64;
        if let Some(m) = out.smoke {
            lrr_sum += m.lrr as f64;
            lrr_n += 1;
        }
        if let Some(f) = &out.flashover {
            let a = &f.assessment;
            if let Some(q) = a.sqme {
                flash.sqme.push((t0, q));
            }
            match a.verdict {
                Verdict::Warning => {
                    flash.first_warning_s.get_or_insert(t0);
                }
                Verdict::Partial => {
                    flash.first_partial_s.get_or_insert(t0);
                }
                Verdict::None => {}
            }
        }
        let out = out.clone();
        if let Some(e) = slam.as_mut() {
            e.step(&perception, t_mid);
        }
        if let Some(m) = map.as_deref_mut() {
            // Placed with the SLAM's estimate after this rotation's step.
            let placed = slam.as_ref().map_or(robot, |e| e.pose_at(t_mid));
            m.add(
                s,
                &perception,
                slam.as_ref().map(|e| e.slam()),
                placed,
                truth_robot,
                t_mid,
            );
        }
        let vscan = perception.scan();
        let fog = fog_bins(&scene, vscan, &lidar_pose, lidar_mount.z);
        fog_points += fog.len() as u64;
        if out.radar_fused {
            let radar = &perception.fusion().radar;
            let margin = pcfg.fusion.type_i_margin_m;
            fog_rejected += fog
                .iter()
                .filter(|&&b| !radar.no_return[b] && vscan.range[b] < radar.range[b] - margin)
                .count() as u64;
        }
        let Some(frame) = frame else {
            return;
        };
        if let Some(dir) = &o.export_tempered {
            let path = dir.join(format!("tempered_{exported:05}.pcd"));
            exported += 1;
            if let Err(e) = write_tempered(&path, &perception.tempered().points) {
                export_error.get_or_insert(e);
            }
        }
        let (eye, _) = sensor_pose(&truth_robot, &th.mount);
        let view = View {
            scene: &scene,
            eye,
            lidar: lidar_pose,
            lidar_z: lidar_mount.z,
            proj: perception.projector(),
            size: (frame.width, frame.height),
        };
        for (t, obj) in tally.iter_mut().zip(&hot) {
            t.in_view += usize::from(view.can_see(obj));
        }
        for h in &out.hotspots {
            let Some([x, y, _]) = h.map_position else {
                continue;
            };
            let best = hot
                .iter()
                .enumerate()
                .map(|(i, obj)| (i, obj.distance([x, y])))
                .min_by(|a, b| a.1.total_cmp(&b.1));
            if let Some((i, d)) = best.filter(|(_, d)| *d <= o.match_radius_m) {
                tally[i].tp += 1;
                tally[i].err += d;
                continue;
            }
            fp += 1;
            let (mut causes, mut origins) = (BTreeMap::new(), BTreeMap::new());
            for &m in &h.hotspot.members {
                let tempered = perception.tempered();
                let Some(p) = tempered.points.get(m) else {
                    continue;
                };
                if let Some(q) = tempered
                    .index
                    .get(m)
                    .and_then(|&i| perception.points().get(i as usize))
                {
                    let o = format!("{:?}", q.origin).to_lowercase();
                    *origins.entry(o).or_insert(0usize) += 1;
                }
                let [mx, my] = lidar_pose.apply([p[0] as f64, p[1] as f64]);
                let c = classify(
                    &view,
                    &hot,
                    [mx, my, p[2] as f64 + lidar_mount.z],
                    t_mid,
                    threshold_c,
                );
                *causes.entry(c).or_insert(0usize) += 1;
            }
            let cause = causes
                .iter()
                .max_by_key(|(_, n)| **n)
                .map(|(c, _)| *c)
                .unwrap_or(PointCause::CoolSurface);
            *false_by_cause.entry(cause).or_insert(0usize) += 1;
            if o.explain {
                explained.push(FalseHotspot {
                    t_s: t_mid,
                    position: [x, y],
                    mean_c: (h.celsius * 10.0).round() / 10.0,
                    points: h.hotspot.points,
                    nearest: best.map(|(i, d)| (hot[i].name.clone(), (d * 100.0).round() / 100.0)),
                    point_causes: causes,
                    point_origins: origins,
                    cause,
                });
            }
        }
    })?;
    if let Some(e) = export_error {
        return Err(e);
    }
    // The run is over: the loop closures still pending are optimized, and
    // the map placed with them (the online ATE above is not changed).
    if let Some(e) = slam.as_mut() {
        e.finish();
        if let Some(m) = map {
            m.sync_poses(e.slam());
        }
    }
    flash.warning_delay_s = match (flash.first_warning_s, flash.smoke_onset_s) {
        (Some(w), Some(o)) => Some(w - o),
        _ => None,
    };
    let tp: usize = tally.iter().map(|t| t.tp).sum();
    let err: f64 = tally.iter().map(|t| t.err).sum();
    let det = tp + fp;
    let targets: Vec<TargetScore> = hot
        .iter()
        .zip(&tally)
        .map(|(obj, t)| TargetScore {
            name: obj.name.clone(),
            in_view_rotations: t.in_view,
            ever_in_view: t.in_view > 0,
            detections: t.tp,
            found: t.tp > 0,
            position_error_m: (t.tp > 0).then(|| t.err / t.tp as f64),
        })
        .collect();
    let seen = targets.iter().filter(|t| t.ever_in_view || t.found).count();
    let found = targets.iter().filter(|t| t.found).count();
    Ok(EvalOut {
        scenario: s.name.clone(),
        seed: o.seed,
        lidar_only: o.lidar_only,
        hotspot_threshold_c: threshold_c,
        rotations,
        rotations_with_frame: with_frame,
        slam: slam.as_ref().map(slam::EvalSlam::score),
        hotspots: HotspotScore {
            precision: if det > 0 { tp as f64 / det as f64 } else { 1.0 },
            recall: if seen > 0 {
                found as f64 / seen as f64
            } else {
                1.0
            },
            position_error_m: if tp > 0 { err / tp as f64 } else { 0.0 },
            detections: det,
            true_positives: tp,
            false_positives: fp,
            false_by_cause,
            targets,
        },
        fusion: FusionScore {
            fog_points_rejected: if fog_points > 0 {
                fog_rejected as f64 / fog_points as f64
            } else {
                1.0
            },
            fog_points,
            type_i,
            type_ii,
            mean_lrr: if lrr_n > 0 {
                lrr_sum / lrr_n as f64
            } else {
                1.0
            },
        },
        flashover: (!s.doors.is_empty()).then_some(flash),
        false_hotspots: o.explain.then_some(explained),
    })
}

/// One tempered scan as a binary PCD: x, y, z (m) and temperature (°C).
fn write_tempered(path: &std::path::Path, points: &[[f32; 4]]) -> anyhow::Result<()> {
    use crate::pcd::{FieldType, PcdWriter};
    use std::io::Write;
    let fields = [
        ("x", FieldType::F(4)),
        ("y", FieldType::F(4)),
        ("z", FieldType::F(4)),
        ("temperature", FieldType::F(4)),
    ];
    let file =
        std::fs::File::create(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let mut w = std::io::BufWriter::new(file);
    PcdWriter { fields: &fields }.header(points.len(), &mut w)?;
    for p in points {
        for v in [p[0], p[1], p[2], p[3] - 273.15] {
            w.write_all(&v.to_le_bytes())?;
        }
    }
    w.flush()?;
    Ok(())
}

/// The bins of `scan` whose LiDAR range is clearly (0.3 m) short of the
/// true surface along the same ray: echoes from the aerosol.
fn fog_bins(scene: &Scene, scan: &Scan2d, lidar: &Pose, lidar_z: f64) -> Vec<usize> {
    let origin = [lidar.x, lidar.y, lidar_z];
    let (sy, cy) = lidar.yaw.sin_cos();
    (0..scan.len())
        .filter(|&b| {
            if scan.no_return[b] {
                return false;
            }
            let q = scan.point[b];
            let n = ((q[0] * q[0] + q[1] * q[1] + q[2] * q[2]) as f64).sqrt();
            let (qx, qy, qz) = (q[0] as f64, q[1] as f64, q[2] as f64);
            let d = [(cy * qx - sy * qy) / n, (sy * qx + cy * qy) / n, qz / n];
            scene.cast(origin, d, 130.0).is_some_and(|h| n < h.t - 0.3)
        })
        .collect()
}
