//! LiDAR/radar fusion into S_Fusion (paper eq. 1, section II-A): the radar
//! scan is brought into the LiDAR frame, then each bin decides:
//!
//! - Type I — the LiDAR return is clearly shorter than the radar's (an echo
//!   from the aerosol): the radar point;
//! - Type II — no LiDAR return where the radar sees an obstacle: the radar
//!   point;
//! - otherwise the LiDAR point, which is more accurate (labelled `Fused`
//!   when the radar confirms it).
//!
//! Two scans come out, as in the paper: one for obstacle avoidance and
//! hazard detection (every decision above), and one for SLAM with as few
//! radar points as possible. The paper decides SLAM suitability with a line
//! segmentation we do not have; we go beyond it with a simpler rule, stated
//! here: the SLAM scan uses radar only for Type II bins and drops Type I
//! bins (their LiDAR point is aerosol, their radar point too coarse for the
//! map).

use mpr::RadarScan;

use super::virtual_scan::Scan2d;

/// Fusion settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FusionConfig {
    /// Radar position in the LiDAR frame (x, y) and yaw (degrees).
    pub radar_x_m: f32,
    /// See `radar_x_m`.
    pub radar_y_m: f32,
    /// See `radar_x_m`.
    pub radar_yaw_deg: f32,
    /// LiDAR shorter than radar by more than this: Type I.
    pub type_i_margin_m: f32,
    /// Half the radar's beam width: a beam covers the bins within it.
    pub radar_beam_half_width_deg: f32,
    /// Height given to radar points (the radar plane in the LiDAR frame).
    pub radar_z_m: f32,
}

impl Default for FusionConfig {
    fn default() -> Self {
        FusionConfig {
            radar_x_m: 0.1,
            radar_y_m: 0.0,
            radar_yaw_deg: 0.0,
            type_i_margin_m: 0.3,
            radar_beam_half_width_deg: 2.0,
            radar_z_m: -0.15,
        }
    }
}

/// Where a fused point came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Origin {
    /// LiDAR only (no radar confirmation).
    Lidar,
    /// Radar (Type I or Type II).
    Radar,
    /// LiDAR, confirmed by the radar.
    Fused,
}

/// One fused point, LiDAR frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FusedPoint {
    /// Metres.
    pub x: f32,
    /// Metres.
    pub y: f32,
    /// Metres.
    pub z: f32,
    /// Origin.
    pub origin: Origin,
}

/// Counters of one fusion.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct FusionStats {
    /// Bins where the LiDAR saw aerosol (Type I).
    pub type_i: usize,
    /// Bins where only the radar saw the obstacle (Type II).
    pub type_ii: usize,
    /// Bins where both agree.
    pub fused: usize,
    /// Bins with LiDAR only.
    pub lidar_only: usize,
}

/// Both fused scans and the radar scan binned like the LiDAR's.
#[derive(Debug, Clone, Default)]
pub struct Fusion {
    /// Radar ranges per LiDAR bin (NaN: none).
    pub radar: Scan2d,
    /// The scan for obstacle avoidance and hazard detection.
    pub obstacle: Vec<FusedPoint>,
    /// The scan for SLAM.
    pub slam: Vec<FusedPoint>,
    /// Counters.
    pub stats: FusionStats,
}

impl FusionConfig {
    /// The radar extrinsics for a radar scan taken while the robot was
    /// elsewhere: `motion` is the robot's pose at the radar scan's time in
    /// the robot frame at the LiDAR rotation's time, and `lidar_mount` the
    /// LiDAR on the robot, each (x, y, yaw in radians). The issue asks for
    /// the radar scan in the LiDAR frame "by extrinsics and timestamps": at
    /// 2.5 Hz a radar scan is up to 0.4 s old, and a robot turning at
    /// 10 °/s would otherwise see a thin target's radar echo 4° off.
    pub fn compensated(&self, motion: [f64; 3], lidar_mount: [f64; 3]) -> FusionConfig {
        use nalgebra::{Isometry2, Vector2};
        let iso = |p: [f64; 3]| Isometry2::new(Vector2::new(p[0], p[1]), p[2]);
        let e0 = iso([
            self.radar_x_m as f64,
            self.radar_y_m as f64,
            (self.radar_yaw_deg as f64).to_radians(),
        ]);
        let m = iso(lidar_mount);
        let e = m.inverse() * iso(motion) * m * e0;
        FusionConfig {
            radar_x_m: e.translation.x as f32,
            radar_y_m: e.translation.y as f32,
            radar_yaw_deg: e.rotation.angle().to_degrees() as f32,
            ..*self
        }
    }
}

/// Bins the radar scan into the LiDAR scan's bins, in the LiDAR frame.
pub fn bin_radar(radar: &RadarScan, cfg: &FusionConfig, bins: usize, out: &mut Scan2d) {
    out.reset(bins);
    let yaw = cfg.radar_yaw_deg.to_radians();
    let half = cfg.radar_beam_half_width_deg.to_radians();
    let step = std::f32::consts::TAU / bins as f32;
    for i in 0..radar.len() {
        if radar.no_return[i] {
            continue;
        }
        let (a, r) = (radar.angles_rad[i] + yaw, radar.ranges_m[i]);
        let (x, y) = (cfg.radar_x_m + r * a.cos(), cfg.radar_y_m + r * a.sin());
        let (ang, d) = (y.atan2(x), (x * x + y * y).sqrt());
        let centre = out.bin_of(ang) as isize;
        let m = (half / step).floor() as isize;
        for k in -m..=m {
            let b = (centre + k).rem_euclid(bins as isize) as usize;
            if out.no_return[b] || d < out.range[b] {
                let c = out.angle(b);
                out.range[b] = d;
                out.point[b] = [d * c.cos(), d * c.sin(), cfg.radar_z_m];
                out.no_return[b] = false;
            }
        }
    }
}

/// Fuses a LiDAR virtual scan with a radar scan.
pub fn fuse(lidar: &Scan2d, radar: &RadarScan, cfg: &FusionConfig, out: &mut Fusion) {
    bin_radar(radar, cfg, lidar.len(), &mut out.radar);
    out.obstacle.clear();
    out.slam.clear();
    out.stats = FusionStats::default();
    for b in 0..lidar.len() {
        let (lr, rr) = (lidar.range[b], out.radar.range[b]);
        let (lp, rp) = (lidar.point[b], out.radar.point[b]);
        let lidar_pt = |origin| FusedPoint {
            x: lp[0],
            y: lp[1],
            z: lp[2],
            origin,
        };
        let radar_pt = FusedPoint {
            x: rp[0],
            y: rp[1],
            z: rp[2],
            origin: Origin::Radar,
        };
        match (lidar.no_return[b], out.radar.no_return[b]) {
            (false, false) if lr < rr - cfg.type_i_margin_m => {
                out.stats.type_i += 1;
                out.obstacle.push(radar_pt);
            }
            (true, false) => {
                out.stats.type_ii += 1;
                out.obstacle.push(radar_pt);
                out.slam.push(radar_pt);
            }
            (false, false) if (lr - rr).abs() <= cfg.type_i_margin_m => {
                out.stats.fused += 1;
                out.obstacle.push(lidar_pt(Origin::Fused));
                out.slam.push(lidar_pt(Origin::Fused));
            }
            (false, _) => {
                out.stats.lidar_only += 1;
                out.obstacle.push(lidar_pt(Origin::Lidar));
                out.slam.push(lidar_pt(Origin::Lidar));
            }
            (true, true) => {}
        }
    }
}

/// The LiDAR-only scan (the paper's Fig. 9b comparison): every LiDAR point.
pub fn lidar_only(lidar: &Scan2d, out: &mut Vec<FusedPoint>) {
    out.clear();
    for b in 0..lidar.len() {
        if !lidar.no_return[b] {
            let p = lidar.point[b];
            out.push(FusedPoint {
                x: p[0],
                y: p[1],
                z: p[2],
                origin: Origin::Lidar,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn radar_at(ranges: &[(f32, f32)]) -> RadarScan {
        let mut r = RadarScan::default();
        let d: Vec<mpr::msg::Detection> = ranges
            .iter()
            .map(|&(a, rr)| mpr::msg::Detection {
                angle_rad: a,
                range_m: rr,
                amplitude_db: 50.0,
            })
            .collect();
        r.from_detections(0, 0, &d, 0);
        r
    }

    /// A radar scan taken 1 m back and 90° to the right brings its echo to
    /// where the robot sees it now.
    #[test]
    fn motion_compensation_moves_the_radar_to_the_rotations_time() {
        let cfg = FusionConfig {
            radar_x_m: 0.1,
            ..Default::default()
        };
        let lidar = [0.1, 0.0, 0.0];
        assert_eq!(cfg.compensated([0.0; 3], lidar), cfg, "no motion");
        let c = cfg.compensated([-1.0, 0.0, -std::f64::consts::FRAC_PI_2], lidar);
        // The robot's old centre is 1 m behind its current centre; the
        // LiDAR is 0.1 m ahead of the centre, the radar 0.1 m ahead of the
        // LiDAR, and the radar was turned 90° to the right.
        assert!((c.radar_x_m - (-1.0 + 0.0 - 0.1)).abs() < 1e-5, "{c:?}");
        assert!((c.radar_y_m - (-0.2)).abs() < 1e-5, "{c:?}");
        assert!((c.radar_yaw_deg + 90.0).abs() < 1e-4, "{c:?}");
    }

    #[test]
    fn type_i_type_ii_and_agreement() {
        let mut l = Scan2d::default();
        l.reset(360);
        let cfg = FusionConfig {
            radar_x_m: 0.0,
            radar_z_m: 0.0,
            ..Default::default()
        };
        let b0 = l.bin_of(0.0);
        let b1 = l.bin_of(1.0);
        let b2 = l.bin_of(2.0);
        // b0: LiDAR echo from fog at 1 m, wall at 5 m (Type I).
        l.range[b0] = 1.0;
        l.point[b0] = [1.0, 0.0, 0.0];
        l.no_return[b0] = false;
        // b1: nothing from the LiDAR (Type II). b2: both at 3 m.
        l.range[b2] = 3.0;
        l.point[b2] = [3.0 * 2f32.cos(), 3.0 * 2f32.sin(), 0.0];
        l.no_return[b2] = false;
        let r = radar_at(&[(l.angle(b0), 5.0), (l.angle(b1), 4.0), (l.angle(b2), 3.1)]);
        let mut f = Fusion::default();
        fuse(
            &l,
            &r,
            &FusionConfig {
                radar_beam_half_width_deg: 0.1,
                ..cfg
            },
            &mut f,
        );
        assert_eq!((f.stats.type_i, f.stats.type_ii, f.stats.fused), (1, 1, 1));
        assert_eq!(f.obstacle.len(), 3);
        assert_eq!(f.slam.len(), 2, "Type I bins are left out of the SLAM scan");
        let radar_pts = f
            .obstacle
            .iter()
            .filter(|p| p.origin == Origin::Radar)
            .count();
        assert_eq!(radar_pts, 2);
        let o = f
            .obstacle
            .iter()
            .find(|p| p.origin == Origin::Fused)
            .unwrap();
        assert!(
            (o.x - 3.0 * 2f32.cos()).abs() < 1e-6,
            "the LiDAR point is kept"
        );
    }
}
