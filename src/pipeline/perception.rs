//! One LiDAR rotation through the paper's section II chain, as one pure
//! step: LiDAR/radar fusion (eq. 1) and the laser-radar ratio, temperature
//! mapping (eq. 2, Fig. 4), hotspot detection (Algorithm 1) and the
//! flashover indicators (deliverable 3.3), with every result placed in the
//! map frame through the robot's pose and the LiDAR's mount.
//!
//! The daemon's perception task, `hazardd eval` and the coming SLAM and
//! map all call [`Perception::step`] with the same [`PerceptionConfig`], so
//! what eval scores is what the robot runs. Choosing the inputs (which
//! radar scan and thermal frame are recent enough, where the robot is) is
//! the caller's: the daemon reads clocks and channels, eval reads the
//! simulator's timeline; both apply `max_radar_age_ms` and
//! `max_thermal_age_ms`.

use std::sync::Arc;

use mpr::RadarScan;
use thermal::ThermalFrame;

use super::doors::detect as detect_doors;
use super::flashover::{Assessment, FlashoverMonitor};
use super::fusion::{FusedPoint, Fusion, FusionStats, Origin, fuse, lidar_only};
use super::hotspot::{Clusterer, Hotspot, detect};
use super::lrr::laser_radar_ratio;
use super::slam::{PointKind as SlamKind, ScanPoint as SlamPoint};
use super::temperature_mapping::{Projector, Tempered, temper};
use super::virtual_scan::{Scan2d, virtual_scan, virtual_scan_moving};
use crate::config::PerceptionConfig;
use crate::pose::{Pose, SweepMotion, extrinsics_at};

/// The radar scan to fuse and where the robot was when it was taken.
#[derive(Debug, Clone, Copy)]
pub struct RadarInput<'a> {
    /// The latest complete sweep.
    pub scan: &'a RadarScan,
    /// The robot's pose at the sweep's time in the robot's frame at the
    /// rotation's time ([`crate::pose::PoseHistory::motion`]); identity when
    /// unknown.
    pub motion: Pose,
}

/// The thermal frame to map with and where the robot was at its exposure.
#[derive(Debug, Clone, Copy)]
pub struct ThermalInput<'a> {
    /// A recent radiometric frame.
    pub frame: &'a ThermalFrame,
    /// The robot's pose at the exposure in the robot's frame at the
    /// rotation's time; identity when unknown.
    pub motion: Pose,
}

/// One rotation's inputs.
#[derive(Debug, Clone, Copy)]
pub struct PerceptionInput<'a> {
    /// The organised rotation.
    pub rotation: &'a Arc<vlp16::Rotation>,
    /// The robot's motion across the rotation: its pose `t_us` after the
    /// first firing in its frame at the rotation's middle; `None` when
    /// unknown (the rotation is taken as a snapshot).
    pub sweep: Option<&'a SweepMotion>,
    /// A recent radar scan; without one, fusion falls back to LiDAR only.
    pub radar: Option<RadarInput<'a>>,
    /// A recent radiometric frame; without one, temperature mapping, hotspot
    /// and flashover detection pause.
    pub thermal: Option<ThermalInput<'a>>,
    /// The robot's pose in the map frame at the rotation's time.
    pub robot: Option<Pose>,
}

/// A hotspot of Algorithm 1 with its map position and level.
#[derive(Debug, Clone, PartialEq)]
pub struct MapHotspot {
    /// The feature, LiDAR frame (kelvin).
    pub hotspot: Hotspot,
    /// Its mean position in the map frame (z 0); `None` without a pose.
    pub map_position: Option<[f64; 3]>,
    /// Mean temperature, °C.
    pub celsius: f64,
    /// At or above `hotspot_critical_c`.
    pub critical: bool,
    /// Within a metre of the door the flashover detector watches (the
    /// same object as that warning).
    pub on_door: bool,
}

/// The smoke indicator of one fused rotation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SmokeReading {
    /// Laser-radar ratio over the bins both saw.
    pub lrr: f32,
    /// 1 − LRR.
    pub level: f64,
    /// At or above `low_visibility_level`: a remote low-visibility hazard.
    pub raised: bool,
}

/// The flashover assessment of one rotation's hottest door.
#[derive(Debug, Clone)]
pub struct FlashoverReading {
    /// The indicators and the verdict.
    pub assessment: Assessment,
    /// The centre of the LiDAR box behind the door, map frame.
    pub map_position: Option<[f64; 3]>,
}

/// What one rotation produced.
#[derive(Debug, Clone, Default)]
pub struct PerceptionOutput {
    /// Hotspots (empty without a thermal frame).
    pub hotspots: Vec<MapHotspot>,
    /// Smoke, when a radar scan was fused.
    pub smoke: Option<SmokeReading>,
    /// The hottest door's assessment (any verdict), when a frame showed one.
    pub flashover: Option<FlashoverReading>,
    /// Fusion's counters (zero without radar).
    pub fusion: FusionStats,
    /// A radar scan was fused.
    pub radar_fused: bool,
    /// A thermal frame was used.
    pub thermal_used: bool,
}

/// The pipeline's state across rotations: reusable buffers, the camera
/// projection and the flashover monitor's history.
pub struct Perception {
    cfg: PerceptionConfig,
    scan: Scan2d,
    /// The camera as configured, and as placed for the last frame.
    proj: Projector,
    frame_proj: Projector,
    fusion: Fusion,
    points: Vec<FusedPoint>,
    tempered: Tempered,
    clusterer: Clusterer,
    hot: Vec<[f32; 3]>,
    hot_index: Vec<usize>,
    lrr: Vec<f32>,
    flashover: FlashoverMonitor,
    /// The doors of the last frame (its host time and id): a 9 Hz camera
    /// gives a 10 Hz LiDAR the same frame twice, and the doors are the
    /// frame's alone.
    doors: Option<((i64, u64), Vec<super::doors::DoorRect>)>,
    out: PerceptionOutput,
    /// Hotspots from the pure LiDAR scan even when radar is fused (the
    /// paper's Fig. 9b comparison; eval's `--lidar-only`). Fusion still
    /// runs, so its counters and the smoke indicator are unchanged.
    pub lidar_only: bool,
}

impl Perception {
    /// A pipeline for `cfg` (the effective config: extrinsics resolved).
    pub fn new(cfg: &PerceptionConfig) -> Perception {
        Perception {
            cfg: cfg.clone(),
            scan: Scan2d::default(),
            proj: Projector::new(cfg.camera),
            frame_proj: Projector::new(cfg.camera),
            fusion: Fusion::default(),
            points: Vec::new(),
            tempered: Tempered::default(),
            clusterer: Clusterer::default(),
            hot: Vec::new(),
            hot_index: Vec::new(),
            lrr: Vec::new(),
            flashover: FlashoverMonitor::new(&cfg.flashover),
            doors: None,
            out: PerceptionOutput::default(),
            lidar_only: false,
        }
    }

    /// Takes a changed config (hot reload). The flashover monitor restarts
    /// its baseline only when its own thresholds changed.
    pub fn reconfigure(&mut self, cfg: &PerceptionConfig) {
        if cfg.flashover != self.cfg.flashover {
            self.flashover = FlashoverMonitor::new(&cfg.flashover);
        }
        self.proj = Projector::new(cfg.camera);
        self.doors = None;
        self.cfg = cfg.clone();
    }

    /// The config in use.
    pub fn config(&self) -> &PerceptionConfig {
        &self.cfg
    }

    /// The camera projection of the last frame (its extrinsics brought to
    /// the rotation's time), or the configured one before any frame.
    pub fn projector(&self) -> &Projector {
        &self.frame_proj
    }

    /// The last virtual 2D scan (LiDAR frame, at the rotation's middle).
    pub fn scan(&self) -> &Scan2d {
        &self.scan
    }

    /// The last fusion (radar binned like the LiDAR, both fused scans).
    pub fn fusion(&self) -> &Fusion {
        &self.fusion
    }

    /// The last scan that went into temperature mapping (fused, or LiDAR
    /// only), LiDAR frame.
    pub fn points(&self) -> &[FusedPoint] {
        &self.points
    }

    /// The last fused rotation's laser-radar ratio per bin (NaN where the
    /// radar saw nothing); stale when the last step fused no radar.
    pub fn lrr_bins(&self) -> &[f32] {
        &self.lrr
    }

    /// The last tempered scan S_Temp (x, y, z, kelvin), LiDAR frame.
    pub fn tempered(&self) -> &Tempered {
        &self.tempered
    }

    /// The LiDAR's pose in the map frame for a robot pose.
    pub fn lidar_pose(&self, robot: &Pose) -> Pose {
        robot.compose(&Pose::from_mount(self.cfg.lidar_mount))
    }

    /// The last step's SLAM scan in the robot's frame: fusion's SLAM scan
    /// (as few radar points as possible; unsure radar echoes left out)
    /// when radar was fused, the LiDAR's virtual scan otherwise.
    pub fn slam_scan(&self, out: &mut Vec<SlamPoint>) {
        self.fused_scan(&self.fusion.slam, out);
    }

    /// The last step's obstacle scan in the robot's frame: fusion's
    /// obstacle scan (aerosol echoes in front of the radar's range replaced
    /// by the radar's; unsure radar echoes left out, they may lie off
    /// their bearing) when radar was fused, the LiDAR's virtual scan
    /// otherwise. The map's occupancy layer is built from it:
    /// in dense fog the SLAM scan keeps the fog's edge wherever enough
    /// laser returns make it a surface.
    pub fn obstacle_scan(&self, out: &mut Vec<SlamPoint>) {
        self.fused_scan(&self.fusion.obstacle, out);
    }

    fn fused_scan(&self, fused: &[FusedPoint], out: &mut Vec<SlamPoint>) {
        out.clear();
        let mount = Pose::from_mount(self.cfg.lidar_mount);
        let (s, c) = mount.yaw.sin_cos();
        let mut push = |x: f32, y: f32, kind: SlamKind| {
            let (x, y) = (x as f64, y as f64);
            out.push(SlamPoint {
                x: (mount.x + c * x - s * y) as f32,
                y: (mount.y + s * x + c * y) as f32,
                kind,
            });
        };
        if self.out.radar_fused && !self.lidar_only {
            for p in fused {
                let kind = match p.origin {
                    Origin::Lidar => SlamKind::Lidar,
                    Origin::Fused => SlamKind::Fused,
                    Origin::Radar => SlamKind::Radar,
                    Origin::RadarUnsure => continue,
                };
                push(p.x, p.y, kind);
            }
        } else {
            for b in 0..self.scan.len() {
                if !self.scan.no_return[b] {
                    let p = self.scan.point[b];
                    push(p[0], p[1], SlamKind::Lidar);
                }
            }
        }
    }

    /// What the last [`Perception::step`] returned.
    pub fn output(&self) -> &PerceptionOutput {
        &self.out
    }

    /// Runs one rotation.
    pub fn step(&mut self, input: &PerceptionInput) -> &PerceptionOutput {
        let cfg = &self.cfg;
        let out = &mut self.out;
        out.hotspots.clear();
        out.smoke = None;
        out.flashover = None;
        out.fusion = FusionStats::default();
        out.radar_fused = input.radar.is_some();
        out.thermal_used = input.thermal.is_some();
        let mount = Pose::from_mount(cfg.lidar_mount);
        let lidar = input.robot.map(|r| r.compose(&mount));
        match input.sweep {
            Some(sweep) => {
                // The robot's motion as the LiDAR's, in its own frame.
                let l = SweepMotion::new(sweep.span_us(), |t| {
                    extrinsics_at(&Pose::default(), &sweep.at(t), &mount)
                });
                virtual_scan_moving(
                    input.rotation,
                    &cfg.virtual_scan,
                    |t| l.at(t),
                    &mut self.scan,
                );
            }
            None => virtual_scan(input.rotation, &cfg.virtual_scan, &mut self.scan),
        }
        let scan = &self.scan;
        let to_map = |x: f64, y: f64| lidar.map(|l| l.apply([x, y])).map(|[x, y]| [x, y, 0.0]);
        match &input.radar {
            Some(r) => {
                let fcfg = cfg.fusion.compensated(&r.motion, &mount);
                fuse(scan, r.scan, &fcfg, &mut self.fusion);
                out.fusion = self.fusion.stats;
                if let Some(m) = laser_radar_ratio(scan, &self.fusion.radar, &mut self.lrr) {
                    let level = 1.0 - m as f64;
                    out.smoke = Some(SmokeReading {
                        lrr: m,
                        level,
                        raised: level >= cfg.low_visibility_level,
                    });
                }
                if self.lidar_only {
                    lidar_only(scan, &mut self.points);
                } else {
                    // Unsure radar echoes are obstacles, but maybe not on
                    // the bearing the camera's column is read at
                    // (fusion::spread_sides).
                    self.points.clear();
                    self.points.extend(
                        self.fusion
                            .obstacle
                            .iter()
                            .filter(|p| p.origin != Origin::RadarUnsure),
                    );
                }
            }
            None => lidar_only(scan, &mut self.points),
        }
        let Some(ThermalInput { frame, motion }) = input.thermal else {
            self.tempered.points.clear();
            self.tempered.index.clear();
            return out;
        };
        self.frame_proj = if motion == Pose::default() {
            self.proj
        } else {
            Projector::new(cfg.camera.compensated(&motion, &mount))
        };
        // Flashover first: it needs only the frame and the rotation.
        let key = (frame.host_ns, frame.frame_id);
        if self.doors.as_ref().is_none_or(|(k, _)| *k != key) {
            self.doors = Some((key, detect_doors(frame, &cfg.doors)));
        }
        let doors = self.doors.as_ref().map_or(&[][..], |(_, d)| &d[..]);
        if let Some(a) =
            self.flashover
                .step(doors, input.rotation, &self.frame_proj, &cfg.flashover)
        {
            // The door itself, not the middle of the box (which the smoke
            // in front of it pulls towards the robot).
            let map_position = super::sqme::door_position(self.flashover.door_points())
                .and_then(|[x, y]| to_map(x as f64, y as f64));
            out.flashover = Some(FlashoverReading {
                assessment: a,
                map_position,
            });
        }
        temper(&self.frame_proj, frame, &self.points, &mut self.tempered);
        let t_max = (cfg.hotspot_threshold_c + 273.15) as f32;
        for h in detect(
            &mut self.clusterer,
            &self.tempered.points,
            t_max,
            &cfg.cluster,
            &mut self.hot,
            &mut self.hot_index,
        ) {
            let celsius = h.mean_temperature - 273.15;
            let map_position = to_map(h.position[0], h.position[1]);
            let door = out.flashover.as_ref().and_then(|f| f.map_position);
            let on_door = match (map_position, door) {
                (Some(p), Some(d)) => (p[0] - d[0]).hypot(p[1] - d[1]) <= 1.0,
                _ => false,
            };
            out.hotspots.push(MapHotspot {
                map_position,
                celsius,
                critical: celsius >= cfg.hotspot_critical_c,
                on_door,
                hotspot: h,
            });
        }
        out
    }
}
