//! What one rotation of the perception stage brings to the map, owned so
//! that it can travel from the perception task to the map task (the daemon)
//! or stay in one loop (`hazardd eval`, `hazardd map`): the obstacle scan,
//! S_Temp with the hotspots' points, and the smoke beams.
//!
//! Pure: filled from a [`Perception`] after its step, read back as a
//! [`MapScan`]. Buffers are reused when the value is.

use crate::pipeline::perception::Perception;
use crate::pipeline::slam::ScanPoint;
use crate::pose::Pose;

use super::{MapScan, SmokeBeam};

/// One rotation's map input, robot and LiDAR frames.
#[derive(Debug, Clone, Default)]
pub struct MapRotation {
    /// The fused obstacle scan, robot frame.
    pub points: Vec<ScanPoint>,
    /// S_Temp (x, y, z, K), LiDAR frame; empty without a thermal frame.
    pub tempered: Vec<[f32; 4]>,
    /// Indices into `tempered` of the hotspots' points, ascending.
    pub hot: Vec<usize>,
    /// The smoke beams; empty without radar.
    pub smoke: Vec<SmokeBeam>,
    /// The LiDAR on the robot.
    pub lidar_mount: Pose,
    /// The hotspot threshold, K.
    pub hotspot_threshold_k: f32,
}

impl MapRotation {
    /// Takes what the map needs from `perception` after its step.
    pub fn fill(&mut self, perception: &Perception) {
        let out = perception.output();
        perception.obstacle_scan(&mut self.points);
        self.smoke.clear();
        if out.radar_fused {
            let radar = &perception.fusion().radar;
            let n = radar.len();
            for (b, &lrr) in perception.lrr_bins().iter().enumerate().take(n) {
                if lrr.is_finite() && !radar.no_return[b] {
                    // The bin's centre bearing, as the virtual scan's bins
                    // run from −π.
                    self.smoke.push(SmokeBeam {
                        bearing: ((b as f32 + 0.5) / n as f32) * std::f32::consts::TAU
                            - std::f32::consts::PI,
                        range_m: radar.range[b],
                        lrr,
                    });
                }
            }
        }
        self.hot.clear();
        for h in &out.hotspots {
            self.hot.extend_from_slice(&h.hotspot.members);
        }
        self.hot.sort_unstable();
        self.tempered.clear();
        if out.thermal_used {
            self.tempered
                .extend_from_slice(&perception.tempered().points);
        }
        let cfg = perception.config();
        self.lidar_mount = Pose::from_mount(cfg.lidar_mount);
        self.hotspot_threshold_k = (cfg.hotspot_threshold_c + 273.15) as f32;
    }

    /// The rotation as the map reads it, placed at `robot` at `t_s`, with
    /// the readings taken there.
    pub fn scan<'a>(
        &'a self,
        t_s: f64,
        robot: Pose,
        wifi_dbm: Option<f32>,
        gas_ppm: &'a [(&'a str, f32)],
    ) -> MapScan<'a> {
        MapScan {
            t_s,
            robot,
            lidar_mount: self.lidar_mount,
            slam_points: &self.points,
            tempered: &self.tempered,
            hotspot_points: &self.hot,
            hotspot_threshold_k: self.hotspot_threshold_k,
            smoke: &self.smoke,
            wifi_dbm,
            gas_ppm,
        }
    }
}
