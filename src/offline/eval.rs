//! `hazardd eval SCENARIO [--lidar-only]`: the simulator's wire bytes run
//! through the real decoders and the pipeline stages, scored against the
//! ground truth: hotspot precision, recall and position error, and the
//! share of fog points that fusion rejects.

use serde::Serialize;
use vlp16::rotation::{Assembler, AssemblerConfig};
use vlp16::{DataPacket, Decoder, DecoderConfig};

use crate::pipeline::fusion::{FusedPoint, Fusion, FusionConfig, fuse, lidar_only};
use crate::pipeline::hotspot::{ClusterConfig, Clusterer, detect};
use crate::pipeline::lrr::laser_radar_ratio;
use crate::pipeline::temperature_mapping::{CameraConfig, Projector, Tempered, temper};
use crate::pipeline::virtual_scan::{Scan2d, VirtualScanConfig, virtual_scan};
use crate::sim::camera::render_thermal;
use crate::sim::scenario::Scenario;
use crate::sim::scene::Scene;
use crate::sim::sensors::{LidarSim, pose_at, sensor_pose};

/// Hotspot scores.
#[derive(Debug, Clone, Serialize)]
pub struct HotspotScore {
    /// True positives over all detections.
    pub precision: f64,
    /// Hot targets detected at least once over all hot targets.
    pub recall: f64,
    /// Mean distance of true positives to their target (map frame, xy).
    pub position_error_m: f64,
    /// Detections over all rotations.
    pub detections: usize,
    /// Detections within the match radius of a hot target.
    pub true_positives: usize,
    /// The others.
    pub false_positives: usize,
    /// Per target: name and whether it was found.
    pub targets: Vec<(String, bool)>,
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

/// What `eval` prints.
#[derive(Debug, Clone, Serialize)]
pub struct EvalOut {
    /// Scenario.
    pub scenario: String,
    /// Whether hotspots came from pure LiDAR scans.
    pub lidar_only: bool,
    /// Complete rotations processed.
    pub rotations: usize,
    /// Hotspot scores.
    pub hotspots: HotspotScore,
    /// Fusion scores.
    pub fusion: FusionScore,
    /// Flashover scores, for scenarios with doors.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub flashover: Option<FlashoverScore>,
}

/// Pipeline settings for a scenario: the camera and radar extrinsics come
/// from the scenario's mounts relative to the LiDAR's.
pub fn settings(s: &Scenario) -> (VirtualScanConfig, FusionConfig, CameraConfig) {
    let (l, r, t) = (
        &s.sensors.lidar.mount,
        &s.sensors.radar.mount,
        &s.sensors.thermal,
    );
    let vs = VirtualScanConfig {
        z_min_m: 0.1 - l.z as f32,
        z_max_m: 1.8 - l.z as f32,
        ..Default::default()
    };
    let fu = FusionConfig {
        radar_x_m: (r.x - l.x) as f32,
        radar_y_m: (r.y - l.y) as f32,
        radar_yaw_deg: (r.yaw_deg - l.yaw_deg) as f32,
        radar_z_m: (r.z - l.z) as f32,
        ..Default::default()
    };
    let f = (t.width as f64 / 2.0) / (t.hfov_deg.to_radians() / 2.0).tan();
    let cam = CameraConfig {
        fx: f,
        fy: f,
        cx: t.width as f64 / 2.0,
        cy: t.height as f64 / 2.0,
        position_m: [t.mount.x - l.x, t.mount.y - l.y, t.mount.z - l.z],
        yaw_deg: t.mount.yaw_deg - l.yaw_deg,
        pitch_deg: t.mount.pitch_deg,
        z_min_m: vs.z_min_m as f64,
        z_max_m: vs.z_max_m as f64,
        ..CameraConfig::default()
    };
    (vs, fu, cam)
}

/// The simulator's sensor geometry: no vertical offset (its beams start at
/// the optical centre).
pub fn sim_decoder() -> DecoderConfig {
    DecoderConfig {
        vertical_offset: false,
        ..Default::default()
    }
}

/// Plays the scenario's simulated LiDAR wire bytes for `duration_s` through
/// the real decoder and assembler, calling `f` on each complete rotation:
/// the replay both evaluations score.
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

/// Runs the evaluation.
pub fn eval(
    s: &Scenario,
    seed: u64,
    duration_s: f64,
    lidar_only_mode: bool,
) -> anyhow::Result<EvalOut> {
    let (vs_cfg, fu_cfg, cam_cfg) = settings(s);
    let t_max_k = 60.0 + 273.15;
    let cluster = ClusterConfig {
        tolerance_m: 0.35,
        min_points: 2,
        max_points: 10_000,
    };
    let match_radius = 0.7;
    // Radar scans, decoded from the simulated serial stream.
    let sweeps = (duration_s * s.sensors.radar.sweep_rate_hz).floor() as usize;
    let scans = crate::sim::samples::radar_scans(s, seed, sweeps)?;
    // Thermal frames.
    let th = &s.sensors.thermal;
    let frames: Vec<(f64, thermal::ThermalFrame)> = (0..(duration_s * th.rate_hz).floor() as usize)
        .map(|k| {
            let t = k as f64 / th.rate_hz;
            (
                t,
                thermal::ThermalFrame::from_centikelvin(
                    th.width,
                    th.height,
                    &render_thermal(s, t).centikelvin,
                ),
            )
        })
        .collect();
    let proj = Projector::new(cam_cfg);
    let scene = Scene::new(s);
    let targets: Vec<&crate::sim::scenario::HeatSource> = s
        .heat_sources
        .iter()
        .filter(|h| h.temperature_c + 273.15 > t_max_k as f64)
        .collect();
    let mut found = vec![false; targets.len()];
    let (mut tp, mut fp, mut err_sum) = (0usize, 0usize, 0.0f64);
    let (mut fog_points, mut fog_rejected, mut type_i, mut type_ii) = (0u64, 0u64, 0u64, 0u64);
    let (mut lrr_sum, mut lrr_n) = (0.0f64, 0usize);
    let mut rotations = 0;
    let (mut vscan, mut fusion, mut pts, mut tempered) = (
        Scan2d::default(),
        Fusion::default(),
        Vec::<FusedPoint>::new(),
        Tempered::default(),
    );
    let (mut clusterer, mut hot, mut hot_idx, mut lrr) =
        (Clusterer::default(), Vec::new(), Vec::new(), Vec::new());
    let decoder = DecoderConfig {
        min_range_m: 0.3,
        ..sim_decoder()
    };
    for_each_rotation(s, seed, duration_s, decoder, |r| {
        rotations += 1;
        let t = r.stamp.device_us_past_hour as f64 * 1e-6 + 0.05;
        let pose = pose_at(s, t);
        let (origin, yaw) = sensor_pose(&pose, &s.sensors.lidar.mount);
        virtual_scan(r, &vs_cfg, &mut vscan);
        // The latest complete sweep, as the daemon would have it, brought
        // to the rotation's time through the poses (mid-sweep to now).
        let rate = s.sensors.radar.sweep_rate_hz;
        let radar_k = ((t * rate).floor() as usize)
            .checked_sub(1)
            .map(|k| k.min(scans.len().saturating_sub(1)));
        let radar_scan = radar_k.and_then(|k| scans.get(k));
        let fu_cfg = {
            let rp = pose_at(s, (radar_k.unwrap_or(0) as f64 + 0.5) / rate);
            let l = &s.sensors.lidar.mount;
            fu_cfg.compensated(
                crate::pose::relative([rp.x, rp.y, rp.yaw], [pose.x, pose.y, pose.yaw]),
                [l.x, l.y, l.yaw_deg.to_radians()],
            )
        };
        // Fog points: LiDAR ranges clearly shorter than the true surface.
        let mut is_fog = vec![false; vscan.len()];
        for (b, fog) in is_fog.iter_mut().enumerate() {
            if vscan.no_return[b] {
                continue;
            }
            let q = vscan.point[b];
            let n = ((q[0] * q[0] + q[1] * q[1] + q[2] * q[2]) as f64).sqrt();
            let (sy, cy) = yaw.sin_cos();
            let (qx, qy, qz) = (q[0] as f64, q[1] as f64, q[2] as f64);
            let d = [(cy * qx - sy * qy) / n, (sy * qx + cy * qy) / n, qz / n];
            if let Some(h) = scene.cast(origin, d, 130.0)
                && n < h.t - 0.3
            {
                *fog = true;
                fog_points += 1;
            }
        }
        match radar_scan {
            Some(rs) => {
                fuse(&vscan, rs, &fu_cfg, &mut fusion);
                type_i += fusion.stats.type_i as u64;
                type_ii += fusion.stats.type_ii as u64;
                for (b, _) in is_fog.iter().enumerate().filter(|(_, f)| **f) {
                    if !fusion.radar.no_return[b]
                        && vscan.range[b] < fusion.radar.range[b] - fu_cfg.type_i_margin_m
                    {
                        fog_rejected += 1;
                    }
                }
                if let Some(m) = laser_radar_ratio(&vscan, &fusion.radar, &mut lrr) {
                    lrr_sum += m as f64;
                    lrr_n += 1;
                }
            }
            None => fusion.obstacle.clear(),
        }
        if lidar_only_mode || radar_scan.is_none() {
            lidar_only(&vscan, &mut pts);
        } else {
            pts.clear();
            pts.extend_from_slice(&fusion.obstacle);
        }
        let Some((_, frame)) = frames
            .iter()
            .min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()))
            .filter(|(ft, _)| (ft - t).abs() <= 0.25)
        else {
            return;
        };
        temper(&proj, frame, &pts, &mut tempered);
        for h in detect(
            &mut clusterer,
            &tempered.points,
            t_max_k,
            &cluster,
            &mut hot,
            &mut hot_idx,
        ) {
            let (sy, cy) = yaw.sin_cos();
            let (hx, hy) = (h.position[0], h.position[1]);
            let m = [origin[0] + cy * hx - sy * hy, origin[1] + sy * hx + cy * hy];
            let best = targets
                .iter()
                .enumerate()
                .map(|(i, tg)| (i, (tg.center[0] - m[0]).hypot(tg.center[1] - m[1])))
                .min_by(|a, b| a.1.total_cmp(&b.1));
            match best {
                Some((i, d)) if d <= match_radius => {
                    tp += 1;
                    err_sum += d;
                    found[i] = true;
                }
                _ => fp += 1,
            }
        }
    })?;
    let det = tp + fp;
    Ok(EvalOut {
        scenario: s.name.clone(),
        lidar_only: lidar_only_mode,
        rotations,
        hotspots: HotspotScore {
            precision: if det > 0 { tp as f64 / det as f64 } else { 1.0 },
            recall: if targets.is_empty() {
                1.0
            } else {
                found.iter().filter(|f| **f).count() as f64 / targets.len() as f64
            },
            position_error_m: if tp > 0 { err_sum / tp as f64 } else { 0.0 },
            detections: det,
            true_positives: tp,
            false_positives: fp,
            targets: targets
                .iter()
                .zip(&found)
                .map(|(t, f)| (t.name.clone(), *f))
                .collect(),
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
        flashover: None,
    })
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

/// Runs door detection, the gradient, SQME and the flashover verdict on
/// every complete rotation of the simulated scenario.
pub fn eval_flashover(
    s: &Scenario,
    seed: u64,
    duration_s: f64,
    cfg: &crate::pipeline::flashover::FlashoverConfig,
) -> anyhow::Result<FlashoverScore> {
    use crate::pipeline::doors::{DoorConfig, detect as detect_doors};
    use crate::pipeline::flashover::{FlashoverMonitor, Verdict};
    use std::sync::Arc;
    let (_, _, cam) = settings(s);
    let proj = Projector::new(cam);
    let th = &s.sensors.thermal;
    let mut monitor = FlashoverMonitor::new(cfg);
    let mut out = FlashoverScore {
        smoke_onset_s: s.fog.iter().map(|f| f.start_s).reduce(f64::min),
        first_partial_s: None,
        first_warning_s: None,
        warning_delay_s: None,
        sqme: Vec::new(),
    };
    let mut frame_cache: Option<(usize, thermal::ThermalFrame)> = None;
    for_each_rotation(s, seed, duration_s, sim_decoder(), |r| {
        let t = r.stamp.device_us_past_hour as f64 * 1e-6;
        let k = (t * th.rate_hz).round() as usize;
        if frame_cache.as_ref().is_none_or(|(fk, _)| *fk != k) {
            let ft = k as f64 / th.rate_hz;
            let ck = render_thermal(s, ft).centikelvin;
            frame_cache = Some((
                k,
                thermal::ThermalFrame::from_centikelvin(th.width, th.height, &ck),
            ));
        }
        let Some((_, frame)) = frame_cache.as_ref() else {
            return;
        };
        let doors = detect_doors(frame, &DoorConfig::default());
        let Some(a) = monitor.step(&doors, &Arc::new(r.clone()), &proj, cfg) else {
            return;
        };
        if let Some(q) = a.sqme {
            out.sqme.push((t, q));
        }
        match a.verdict {
            Verdict::Warning => {
                out.first_warning_s.get_or_insert(t);
            }
            Verdict::Partial => {
                out.first_partial_s.get_or_insert(t);
            }
            Verdict::None => {}
        }
    })?;
    out.warning_delay_s = match (out.first_warning_s, out.smoke_onset_s) {
        (Some(w), Some(o)) => Some(w - o),
        _ => None,
    };
    Ok(out)
}
