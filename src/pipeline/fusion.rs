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
//! radar points as possible ("Only if no suitable LiDAR points are
//! available, then radar is used for SLAM"). The paper decides SLAM
//! suitability with a line segmentation we do not have; we use a simpler
//! rule, stated here: a bin's LiDAR point is suitable unless the bin is Type
//! I (an aerosol echo) or Type II (none), or fewer than `slam_min_support`
//! laser returns make its surface (beyond the paper: a lone aerosol echo
//! within the margin of the radar's range), and only then does the SLAM scan
//! take the radar point, once per radar beam (at the beam's own bearing:
//! the copies spread over its width make steps along a wall that would
//! bias the registration); unsure radar echoes never go in. In dense smoke nearly every bin is Type I, and the SLAM runs on radar
//! (the SLAM weights radar points lower: `slam::icp`).

use mpr::RadarScan;

use crate::pose::Pose;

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
    /// Half the radar beam's height, degrees: a radar point's surface is
    /// known only within it (the top given to radar points for
    /// temperature mapping). The seeds do not state the MPR's; 3° is a
    /// guess for a 94 GHz pencil beam (the simulator's beam is flat), set
    /// it to your radar's.
    pub radar_vertical_half_width_deg: f32,
    /// A radar echo is not spread towards a neighbouring beam whose range
    /// differs by more than this over `radar_beam_half_width_deg`
    /// ([`spread_sides`]); 0 turns the rule off.
    pub radar_spread_max_m: f32,
    /// The radar's detection range, metres: within it, a LiDAR echo the
    /// radar does not see at all is left out of the SLAM scan (in smoke it
    /// is the aerosol, and it moves with the robot).
    pub radar_max_range_m: f32,
    /// A LiDAR point goes into the SLAM scan only when at least this many
    /// returns make its surface ([`Scan2d::support`]); otherwise the bin is
    /// treated as Type I for SLAM (the radar point at a beam centre).
    pub slam_min_support: u8,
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
            radar_spread_max_m: 0.3,
            radar_vertical_half_width_deg: 3.0,
            radar_max_range_m: 15.0,
            slam_min_support: 4,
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
    /// Radar, an echo spread to a bearing where it may not hold (beyond an
    /// edge, along a surface seen edge-on: [`spread_sides`]). Kept for
    /// obstacle avoidance (the nearest echo is the safe answer), not given
    /// a temperature or used for SLAM.
    RadarUnsure,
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
    /// Where the surface ends above, LiDAR frame ([`Scan2d::top_z`]; for
    /// radar points the top of the radar's beam at the point's range).
    pub top_z: f32,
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
    /// Per LiDAR bin: its radar range is an echo spread to a bearing where
    /// it may not hold ([`spread_sides`]).
    pub radar_unsure: Vec<bool>,
    /// Per LiDAR bin: its radar range is its echo's own bearing.
    pub radar_centre: Vec<bool>,
    /// Per radar beam: the sides its echo holds on (scratch).
    beam_sides: Vec<u8>,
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
    pub fn compensated(&self, motion: &Pose, lidar_mount: &Pose) -> FusionConfig {
        let e0 = Pose::new(
            self.radar_x_m as f64,
            self.radar_y_m as f64,
            (self.radar_yaw_deg as f64).to_radians(),
        );
        let e = crate::pose::extrinsics_at(&e0, motion, lidar_mount);
        FusionConfig {
            radar_x_m: e.x as f32,
            radar_y_m: e.y as f32,
            radar_yaw_deg: e.yaw.to_degrees() as f32,
            ..*self
        }
    }
}

/// Per radar beam: on which sides its echo may be spread (bits below).
const LOWER_OK: u8 = 1;
const UPPER_OK: u8 = 2;

/// Marks, for each radar beam, the sides (lower and higher angle) on which
/// its echo holds. A beam reports the nearest echo anywhere in its width,
/// and fusion spreads it over the bins of ±`radar_beam_half_width_deg`.
/// Towards a neighbouring beam whose range differs by more than
/// `radar_spread_max_m` over that half width, the surface ends or turns
/// edge-on within the spread: beyond a doorway's jamb, past a thin
/// object, along a corridor wall far ahead. On those bearings the true
/// surface may be much farther than the echo, and a camera column there
/// sees whatever is behind (the hot object in the room, at the corridor's
/// end). The beam's centre bin holds unless its range lies strictly
/// between both neighbours' with neither alike (a surface seen edge-on,
/// whose nearest echo comes from the beam's edge). No echo counts as
/// infinitely far; a beam at the sweep's end holds towards the end.
/// Beyond the paper, whose fused points are all tempered.
pub fn spread_sides(radar: &RadarScan, cfg: &FusionConfig, out: &mut Vec<u8>) {
    out.clear();
    out.resize(radar.len(), LOWER_OK | UPPER_OK);
    if cfg.radar_spread_max_m <= 0.0 {
        return;
    }
    let half = cfg.radar_beam_half_width_deg.to_radians();
    let range = |j: usize| {
        if radar.no_return[j] {
            f32::INFINITY
        } else {
            radar.ranges_m[j]
        }
    };
    let n = radar.len();
    for (i, flags) in out.iter_mut().enumerate() {
        if radar.no_return[i] {
            continue;
        }
        let r = radar.ranges_m[i];
        // Alike: the range change towards neighbour j over the spread.
        let alike = |j: usize| {
            let step = (radar.angles_rad[j] - radar.angles_rad[i]).abs();
            step > 0.0 && (range(j) - r).abs() / step * half <= cfg.radar_spread_max_m
        };
        let (prev, next) = (i.checked_sub(1), (i + 1 < n).then_some(i + 1));
        let (p_ok, n_ok) = (prev.is_none_or(alike), next.is_none_or(alike));
        // Which neighbour lies at the lower angle.
        let ascending = match (prev, next) {
            (_, Some(j)) => radar.angles_rad[j] > radar.angles_rad[i],
            (Some(j), None) => radar.angles_rad[j] < radar.angles_rad[i],
            (None, None) => true,
        };
        let (lower_ok, upper_ok) = if ascending {
            (p_ok, n_ok)
        } else {
            (n_ok, p_ok)
        };
        *flags = (u8::from(lower_ok) * LOWER_OK) | (u8::from(upper_ok) * UPPER_OK);
    }
}

/// Whether a beam's centre bin holds: not a surface seen edge-on (range
/// strictly between its neighbours', alike to neither).
fn centre_holds(radar: &RadarScan, i: usize, flags: u8) -> bool {
    if flags != 0 || i == 0 || i + 1 >= radar.len() {
        return true;
    }
    let range = |j: usize| {
        if radar.no_return[j] {
            f32::INFINITY
        } else {
            radar.ranges_m[j]
        }
    };
    let (a, r, b) = (range(i - 1), radar.ranges_m[i], range(i + 1));
    !(a.min(b) < r && r < a.max(b))
}

/// Bins the radar scan into the LiDAR scan's bins, in the LiDAR frame;
/// `sides` (from [`spread_sides`]) says where each echo holds,
/// `unsure[b]` is set where bin b's range is an echo spread to a bearing
/// where it may not hold, and `centre[b]` where bin b holds its echo's
/// own bearing (not a copy spread over the beam width).
pub fn bin_radar(
    radar: &RadarScan,
    cfg: &FusionConfig,
    bins: usize,
    sides: &[u8],
    out: &mut Scan2d,
    unsure: &mut Vec<bool>,
    centre_bin: &mut Vec<bool>,
) {
    out.reset(bins);
    unsure.clear();
    unsure.resize(bins, false);
    centre_bin.clear();
    centre_bin.resize(bins, false);
    let yaw = cfg.radar_yaw_deg.to_radians();
    let half = cfg.radar_beam_half_width_deg.to_radians();
    let step = std::f32::consts::TAU / bins as f32;
    for i in 0..radar.len() {
        if radar.no_return[i] {
            continue;
        }
        let flags = sides.get(i).copied().unwrap_or(LOWER_OK | UPPER_OK);
        let centre_ok = centre_holds(radar, i, flags);
        let (a, r) = (radar.angles_rad[i] + yaw, radar.ranges_m[i]);
        let (x, y) = (cfg.radar_x_m + r * a.cos(), cfg.radar_y_m + r * a.sin());
        let (ang, d) = (y.atan2(x), (x * x + y * y).sqrt());
        let centre = out.bin_of(ang) as isize;
        let m = (half / step).floor() as isize;
        for k in -m..=m {
            let b = (centre + k).rem_euclid(bins as isize) as usize;
            if out.no_return[b] || d < out.range[b] {
                let c = out.angle(b);
                unsure[b] = match k.cmp(&0) {
                    std::cmp::Ordering::Less => flags & LOWER_OK == 0,
                    std::cmp::Ordering::Equal => !centre_ok,
                    std::cmp::Ordering::Greater => flags & UPPER_OK == 0,
                };
                centre_bin[b] = k == 0;
                out.range[b] = d;
                out.point[b] = [d * c.cos(), d * c.sin(), cfg.radar_z_m];
                out.no_return[b] = false;
            }
        }
    }
}

/// Fuses a LiDAR virtual scan with a radar scan.
pub fn fuse(lidar: &Scan2d, radar: &RadarScan, cfg: &FusionConfig, out: &mut Fusion) {
    spread_sides(radar, cfg, &mut out.beam_sides);
    bin_radar(
        radar,
        cfg,
        lidar.len(),
        &out.beam_sides,
        &mut out.radar,
        &mut out.radar_unsure,
        &mut out.radar_centre,
    );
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
            top_z: lidar.top_z.get(b).copied().unwrap_or(f32::INFINITY),
            origin,
        };
        let unsure = out.radar_unsure[b];
        // The radar saw something in its beam's height at this range;
        // above that, nothing is known of this surface.
        let radar_top =
            rp[2] + out.radar.range[b] * cfg.radar_vertical_half_width_deg.to_radians().tan();
        let radar_pt = FusedPoint {
            x: rp[0],
            y: rp[1],
            z: rp[2],
            top_z: radar_top,
            origin: if unsure {
                Origin::RadarUnsure
            } else {
                Origin::Radar
            },
        };
        // At grazing incidence the radar's wide beam returns the wall's
        // near edge, short of the wall at the bin's bearing, and an aerosol
        // echo just in front of the wall falls within the margin: a
        // `Fused` point that is smoke, and moves with the robot. One laser's
        // return alone is not taken as a surface for SLAM.
        let surface = lidar.support.get(b).copied().unwrap_or(u8::MAX) >= cfg.slam_min_support;
        let radar_for_slam = !unsure && out.radar_centre[b];
        match (lidar.no_return[b], out.radar.no_return[b]) {
            (false, false) if lr < rr - cfg.type_i_margin_m => {
                out.stats.type_i += 1;
                out.obstacle.push(radar_pt);
                if radar_for_slam {
                    out.slam.push(radar_pt);
                }
            }
            (true, false) => {
                out.stats.type_ii += 1;
                out.obstacle.push(radar_pt);
                if radar_for_slam {
                    out.slam.push(radar_pt);
                }
            }
            (false, false) if (lr - rr).abs() <= cfg.type_i_margin_m => {
                out.stats.fused += 1;
                out.obstacle.push(lidar_pt(Origin::Fused));
                if surface {
                    out.slam.push(lidar_pt(Origin::Fused));
                } else if radar_for_slam {
                    out.slam.push(radar_pt);
                }
            }
            (false, radar_silent) => {
                out.stats.lidar_only += 1;
                out.obstacle.push(lidar_pt(Origin::Lidar));
                if surface && !(radar_silent && lr < cfg.radar_max_range_m) {
                    out.slam.push(lidar_pt(Origin::Lidar));
                } else if !surface && !radar_silent && radar_for_slam {
                    out.slam.push(radar_pt);
                }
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
                top_z: lidar.top_z.get(b).copied().unwrap_or(f32::INFINITY),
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

    /// Bins 0.5° apart, radar beams 2° apart spread over ±2°: which bins
    /// each kind of surface leaves unsure.
    fn unsure_bins(beams: &[(f32, f32)]) -> (Scan2d, Vec<bool>) {
        let r = radar_at(
            &beams
                .iter()
                .map(|&(deg, range)| (deg.to_radians(), range))
                .collect::<Vec<_>>(),
        );
        let cfg = FusionConfig {
            radar_x_m: 0.0,
            ..Default::default()
        };
        let (mut sides, mut out, mut unsure) = (Vec::new(), Scan2d::default(), Vec::new());
        spread_sides(&r, &cfg, &mut sides);
        bin_radar(
            &r,
            &cfg,
            720,
            &sides,
            &mut out,
            &mut unsure,
            &mut Vec::new(),
        );
        (out, unsure)
    }

    fn unsure_at(scan: &Scan2d, unsure: &[bool], deg: f32) -> bool {
        unsure[scan.bin_of(deg.to_radians() + 0.001)]
    }

    #[test]
    fn echoes_are_spread_only_where_their_surface_is() {
        // A wall square-on at 5 m: every bin holds.
        let wall: Vec<(f32, f32)> = (-3..=3)
            .map(|k| (2.0 * k as f32, 5.0 / (2.0 * k as f32).to_radians().cos()))
            .collect();
        let (s, u) = unsure_bins(&wall);
        assert!(!u.iter().any(|x| *x), "a square-on wall is sure");
        assert!(!s.no_return[s.bin_of(0.0)]);
        // A corridor wall 1 m to the side, far ahead: its range changes by
        // metres per beam, so the middle beams hold nowhere.
        let grazing: Vec<(f32, f32)> = [8.0f32, 10.0, 12.0, 14.0]
            .iter()
            .map(|&deg| (deg, 1.0 / deg.to_radians().sin()))
            .collect();
        let (s, u) = unsure_bins(&grazing);
        for deg in [10.0, 11.0, 12.0, 13.0] {
            assert!(unsure_at(&s, &u, deg), "grazing at {deg}°");
        }
        // A jamb: the wall (3 m) ends between the beams at 4° and 6°,
        // beyond it the room (8 m). The jamb's echo holds towards the wall
        // and at its centre, not spread into the doorway.
        let jamb = [(0.0, 3.0), (2.0, 3.0), (4.0, 3.0), (6.0, 8.0), (8.0, 8.0)];
        let (s, u) = unsure_bins(&jamb);
        assert!(!unsure_at(&s, &u, 3.0) && !unsure_at(&s, &u, 4.0));
        assert!(unsure_at(&s, &u, 5.0), "spread into the doorway");
        assert!((s.range[s.bin_of(5.0f32.to_radians() + 0.001)] - 3.0).abs() < 0.01);
        // A thin post nearer than both neighbours: its centre holds.
        let post = [(0.0, 8.0), (2.0, 3.0), (4.0, 8.0)];
        let (s, u) = unsure_bins(&post);
        assert!(!unsure_at(&s, &u, 2.0) && unsure_at(&s, &u, 1.0) && unsure_at(&s, &u, 3.0));
        // Off, nothing is unsure.
        let r = radar_at(&[(0.14, 7.1), (0.17, 5.8), (0.21, 4.8)]);
        let cfg = FusionConfig {
            radar_spread_max_m: 0.0,
            ..Default::default()
        };
        let mut sides = Vec::new();
        spread_sides(&r, &cfg, &mut sides);
        assert!(sides.iter().all(|&f| f == LOWER_OK | UPPER_OK));
    }

    /// Unsure radar points stay obstacles but leave the SLAM scan, which
    /// takes one point per radar beam (its centre, not the copies spread
    /// over the beam's width); radar points carry the beam's top as their
    /// height.
    #[test]
    fn unsure_radar_points_are_obstacles_only() {
        let mut l = Scan2d::default();
        l.reset(720);
        let beams: Vec<(f32, f32)> = [8.0f32, 10.0, 12.0, 14.0]
            .iter()
            .map(|&deg| (deg.to_radians(), 1.0 / deg.to_radians().sin()))
            .collect();
        let mut f = Fusion::default();
        fuse(&l, &radar_at(&beams), &FusionConfig::default(), &mut f);
        let unsure = f
            .obstacle
            .iter()
            .filter(|p| p.origin == Origin::RadarUnsure)
            .count();
        assert!(unsure > 0, "{:?}", f.obstacle);
        assert!(f.slam.iter().all(|p| p.origin != Origin::RadarUnsure));
        let sure_centres = (0..720)
            .filter(|&b| !f.radar.no_return[b] && f.radar_centre[b] && !f.radar_unsure[b])
            .count();
        assert!(sure_centres > 0 && sure_centres < beams.len() + 1);
        assert_eq!(f.slam.len(), sure_centres);
        assert!(f.obstacle.len() > f.slam.len() + unsure);
        let cfg = FusionConfig::default();
        for p in &f.obstacle {
            let top = cfg.radar_z_m
                + p.x.hypot(p.y) * cfg.radar_vertical_half_width_deg.to_radians().tan();
            assert!((p.top_z - top).abs() < 1e-3, "{p:?}");
        }
    }

    /// A radar scan taken 1 m back and 90° to the right brings its echo to
    /// where the robot sees it now.
    #[test]
    fn motion_compensation_moves_the_radar_to_the_rotations_time() {
        let cfg = FusionConfig {
            radar_x_m: 0.1,
            ..Default::default()
        };
        let lidar = Pose::new(0.1, 0.0, 0.0);
        assert_eq!(cfg.compensated(&Pose::default(), &lidar), cfg, "no motion");
        let c = cfg.compensated(&Pose::new(-1.0, 0.0, -std::f64::consts::FRAC_PI_2), &lidar);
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
        assert_eq!(
            f.slam.len(),
            3,
            "Type I and II bins give the SLAM radar points"
        );
        assert_eq!(
            f.slam.iter().filter(|p| p.origin == Origin::Radar).count(),
            2
        );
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

    /// An aerosol echo a little in front of a wall that the radar's wide
    /// beam sees at its near edge: within the margin, so the obstacle scan
    /// keeps it as `Fused`; but only one laser returned from there, so the
    /// SLAM scan takes the radar's point instead. The wall's bin, hit by
    /// many lasers, keeps its LiDAR point in both.
    #[test]
    fn a_lone_echo_within_the_margin_stays_out_of_the_slam_scan() {
        let mut l = Scan2d::default();
        l.reset(360);
        let cfg = FusionConfig {
            radar_x_m: 0.0,
            radar_z_m: 0.0,
            radar_beam_half_width_deg: 0.1,
            ..Default::default()
        };
        let (echo, wall) = (l.bin_of(0.5), l.bin_of(-0.5));
        for (b, support) in [(echo, 1), (wall, 12)] {
            let a = l.angle(b);
            l.range[b] = 2.8;
            l.point[b] = [2.8 * a.cos(), 2.8 * a.sin(), 0.0];
            l.no_return[b] = false;
            l.support[b] = support;
        }
        let r = radar_at(&[(l.angle(echo), 3.0), (l.angle(wall), 2.85)]);
        let mut f = Fusion::default();
        fuse(&l, &r, &cfg, &mut f);
        assert_eq!(f.stats.fused, 2);
        assert!(f.obstacle.iter().all(|p| p.origin == Origin::Fused));
        let kinds: Vec<_> = f.slam.iter().map(|p| (p.origin, p.y > 0.0)).collect();
        assert_eq!(kinds.len(), 2, "{kinds:?}");
        assert!(kinds.contains(&(Origin::Radar, true)), "{kinds:?}");
        assert!(kinds.contains(&(Origin::Fused, false)), "{kinds:?}");
    }
}
