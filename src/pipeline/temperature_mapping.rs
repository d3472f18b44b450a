//! Temperature mapping (paper section II-B, eq. 2 and Fig. 4): each fused
//! scan point is projected with w̃ (u, v, 1)ᵀ = K [R | t] x̃ into the thermal
//! frame nearest in time; the same point at z_min and at z_max gives a
//! vertical segment in the image, clipped to the image, and the highest
//! temperature along it becomes the point's temperature — the tempered
//! obstacle scan S_Temp. Points whose segment misses the image carry none.
//!
//! Beyond the paper, points hidden from the camera carry none either: the
//! camera sits apart from the LiDAR and the radar, and a coarse radar
//! beam's range spread over the beam's bins puts a wall point at bearings
//! where, from the camera, a thin hot object stands in front of it — the
//! hot object's temperature would then go to the wall behind it (a false
//! hotspot). A column z-buffer over the scan's own points (each as wide as
//! `point_footprint_deg` seen from the LiDAR, each taken to fill the
//! z_min–z_max band as Fig. 4 assumes) drops points more than
//! `occlusion_margin_m` behind the nearest point in their image column.

use nalgebra::{Matrix3, Matrix3x4, Rotation3, Vector3, Vector4};
use thermal::ThermalFrame;

use super::fusion::FusedPoint;

/// Camera intrinsics and the LiDAR → camera extrinsics.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// Focal length, pixels (x).
    pub fx: f64,
    /// Focal length, pixels (y).
    pub fy: f64,
    /// Principal point.
    pub cx: f64,
    /// Principal point.
    pub cy: f64,
    /// Camera position in the LiDAR frame (x forward, y left, z up).
    pub position_m: [f64; 3],
    /// Camera yaw (left positive) and pitch (down positive) in the LiDAR frame, degrees.
    pub yaw_deg: f64,
    /// See `yaw_deg`.
    pub pitch_deg: f64,
    /// Robot height band for the vertical segment.
    pub z_min_m: f64,
    /// See `z_min_m`.
    pub z_max_m: f64,
    /// A point more than this behind the nearest scan point in its image
    /// column is hidden from the camera and gets no temperature (0: off).
    pub occlusion_margin_m: f64,
    /// The bearing width each scan point stands for (the virtual scan's
    /// bin), degrees.
    pub point_footprint_deg: f64,
}

impl CameraConfig {
    /// The extrinsics for a frame exposed while the robot was elsewhere
    /// (see [`crate::pose::extrinsics_at`]): beyond the paper, which maps
    /// each scan with the latest frame as it is. At 9–30 Hz a frame is up
    /// to 0.1 s older than the rotation; a robot turning at 10 °/s would
    /// otherwise paint a thin target's heat 1° beside it, on the wall.
    pub fn compensated(
        &self,
        motion: &crate::pose::Pose,
        lidar_mount: &crate::pose::Pose,
    ) -> CameraConfig {
        let p = self.position_m;
        let e = crate::pose::extrinsics_at(
            &crate::pose::Pose::new(p[0], p[1], self.yaw_deg.to_radians()),
            motion,
            lidar_mount,
        );
        CameraConfig {
            position_m: [e.x, e.y, p[2]],
            yaw_deg: e.yaw.to_degrees(),
            ..*self
        }
    }
}

impl Default for CameraConfig {
    /// A FLIR A655sc (640×480, 45° × 34°) 5 cm ahead of and 20 cm above the LiDAR.
    fn default() -> Self {
        // 320 / tan(22.5°) = 772.548…, rounded so the documented default
        // config states it exactly.
        CameraConfig {
            fx: 772.55,
            fy: 772.55,
            cx: 320.0,
            cy: 240.0,
            position_m: [0.05, 0.0, 0.2],
            yaw_deg: 0.0,
            pitch_deg: 0.0,
            z_min_m: -0.55,
            z_max_m: 1.2,
            occlusion_margin_m: 0.3,
            point_footprint_deg: 0.5,
        }
    }
}

/// K [R | t], ready to project LiDAR-frame points.
#[derive(Debug, Clone, Copy)]
pub struct Projector {
    p: Matrix3x4<f64>,
    cfg: CameraConfig,
}

impl Projector {
    /// Builds the projection matrix.
    pub fn new(cfg: CameraConfig) -> Projector {
        let k = Matrix3::new(cfg.fx, 0.0, cfg.cx, 0.0, cfg.fy, cfg.cy, 0.0, 0.0, 1.0);
        // Camera axes (x right, y down, z forward) in LiDAR coordinates.
        let r_cam = Matrix3::new(0.0, -1.0, 0.0, 0.0, 0.0, -1.0, 1.0, 0.0, 0.0);
        let r_mount =
            Rotation3::from_euler_angles(0.0, cfg.pitch_deg.to_radians(), cfg.yaw_deg.to_radians());
        let r = r_cam * r_mount.matrix().transpose();
        let t = -(r * Vector3::from(cfg.position_m));
        let mut rt = Matrix3x4::zeros();
        rt.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
        rt.set_column(3, &t);
        Projector { p: k * rt, cfg }
    }

    /// The camera's centre and the direction of the ray through pixel
    /// (u, v) at depth 1, LiDAR frame: every point projecting there is
    /// centre + depth × direction. `None` for a singular calibration.
    pub fn ray(&self, u: f64, v: f64) -> Option<([f64; 3], [f64; 3])> {
        let m = self.p.fixed_view::<3, 3>(0, 0).into_owned();
        let inv = m.try_inverse()?;
        let c = -(inv * self.p.column(3));
        let d = inv * Vector3::new(u, v, 1.0);
        Some(([c[0], c[1], c[2]], [d[0], d[1], d[2]]))
    }

    /// The projection matrix's rows in f32, for a prefilter that must
    /// test many points and can afford to be coarse
    /// ([`crate::pipeline::sqme::points_in_rect`]).
    pub fn rows_f32(&self) -> [[f32; 4]; 3] {
        std::array::from_fn(|r| std::array::from_fn(|c| self.p[(r, c)] as f32))
    }

    /// Projects a point; `None` behind the camera.
    pub fn project(&self, x: [f64; 3]) -> Option<(f64, f64)> {
        self.project_depth(x).map(|(u, v, _)| (u, v))
    }

    /// Projects a point: image coordinates and depth along the optical
    /// axis; `None` behind the camera.
    pub fn project_depth(&self, x: [f64; 3]) -> Option<(f64, f64, f64)> {
        let h = self.p * Vector4::new(x[0], x[1], x[2], 1.0);
        (h[2] > 1e-3).then(|| (h[0] / h[2], h[1] / h[2], h[2]))
    }

    /// The image columns a scan point covers (its footprint's two edges at
    /// its own height) and its depth; `None` behind the camera.
    fn footprint(&self, p: &FusedPoint) -> Option<(f64, f64, f64)> {
        let (x, y, z) = (p.x as f64, p.y as f64, p.z as f64);
        let (_, _, depth) = self.project_depth([x, y, z])?;
        let (s, c) = (self.cfg.point_footprint_deg.to_radians() / 2.0).sin_cos();
        let (ua, _, _) = self.project_depth([c * x - s * y, s * x + c * y, z])?;
        let (ub, _, _) = self.project_depth([c * x + s * y, -s * x + c * y, z])?;
        Some((ua.min(ub), ua.max(ub), depth))
    }

    /// The highest temperature (K) along the point's vertical segment from
    /// z_min to z_max, clipped to the image; `None` outside the view.
    ///
    /// Beyond the paper's Fig. 4, the segment stops where the LiDAR saw the
    /// point's surface end ([`FusedPoint::top_z`], plus the gap to the next
    /// laser up, 2°): above a desk the camera sees what is behind it.
    pub fn temperature(&self, frame: &ThermalFrame, p: &FusedPoint) -> Option<f32> {
        let (x, y) = (p.x as f64, p.y as f64);
        let gap = x.hypot(y) * 2f64.to_radians().tan() + 0.05;
        let top = (p.top_z as f64 + gap).min(self.cfg.z_max_m);
        let a = self.project([x, y, self.cfg.z_min_m])?;
        let b = self.project([x, y, top.max(self.cfg.z_min_m)])?;
        let (w, h) = (frame.width as f64, frame.height as f64);
        let (a, b) = clip(a, b, w, h)?;
        let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).max(1);
        // A pixel a step (no division per pixel); dead pixels read 0 K and
        // never win the maximum.
        let (du, dv) = ((b.0 - a.0) / n as f64, (b.1 - a.1) / n as f64);
        let mut best = 0.0f32;
        for i in 0..=n {
            let (u, v) = (a.0 + du * i as f64, a.1 + dv * i as f64);
            let (u, v) = (
                (u as u32).min(frame.width - 1),
                (v as u32).min(frame.height - 1),
            );
            if let Some(&k) = frame.kelvin.get((v * frame.width + u) as usize) {
                best = best.max(k);
            }
        }
        (best > 0.0).then_some(best)
    }
}

/// Liang–Barsky clipping of a segment to [0, w) × [0, h).
fn clip(a: (f64, f64), b: (f64, f64), w: f64, h: f64) -> Option<((f64, f64), (f64, f64))> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [
        (-dx, a.0),
        (dx, w - 1e-6 - a.0),
        (-dy, a.1),
        (dy, h - 1e-6 - a.1),
    ] {
        if p.abs() < 1e-12 {
            if q < 0.0 {
                return None;
            }
            continue;
        }
        let r = q / p;
        if p < 0.0 {
            t0 = t0.max(r);
        } else {
            t1 = t1.min(r);
        }
        if t0 > t1 {
            return None;
        }
    }
    Some((
        (a.0 + t0 * dx, a.1 + t0 * dy),
        (a.0 + t1 * dx, a.1 + t1 * dy),
    ))
}

/// One tempered scan point: x, y, z and temperature in K.
pub type TemperedPoint = [f32; 4];

/// S_Temp and the buffer that builds it, reused across rotations.
#[derive(Debug, Clone, Default)]
pub struct Tempered {
    /// The tempered points, in scan order.
    pub points: Vec<TemperedPoint>,
    /// For each tempered point, its index in the input scan (to find its
    /// fusion origin or its bin).
    pub index: Vec<u32>,
    /// Nearest depth per image column.
    zbuf: Vec<f32>,
}

/// Builds S_Temp from a fused scan and the thermal frame.
pub fn temper(proj: &Projector, frame: &ThermalFrame, scan: &[FusedPoint], out: &mut Tempered) {
    out.points.clear();
    out.index.clear();
    let margin = proj.cfg.occlusion_margin_m;
    let w = frame.width as usize;
    if margin > 0.0 {
        out.zbuf.clear();
        out.zbuf.resize(w, f32::INFINITY);
        for p in scan {
            let Some((u0, u1, d)) = proj.footprint(p) else {
                continue;
            };
            let (c0, c1) = (u0.floor().max(0.0), u1.ceil().min(w as f64 - 1.0));
            if c0 <= c1 {
                for z in &mut out.zbuf[c0 as usize..=c1 as usize] {
                    *z = z.min(d as f32);
                }
            }
        }
    }
    for (i, p) in scan.iter().enumerate() {
        if margin > 0.0 {
            let hidden = proj
                .project_depth([p.x as f64, p.y as f64, p.z as f64])
                .is_some_and(|(u, _, d)| {
                    let c = u.floor();
                    (0.0..w as f64).contains(&c) && d > out.zbuf[c as usize] as f64 + margin
                });
            if hidden {
                continue;
            }
        }
        if let Some(t) = proj.temperature(frame, p) {
            out.points.push([p.x, p.y, p.z, t]);
            out.index.push(i as u32);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::fusion::Origin;

    #[test]
    fn projection_and_max_along_the_segment() {
        let proj = Projector::new(CameraConfig {
            position_m: [0.0; 3],
            ..Default::default()
        });
        let (u, v) = proj.project([5.0, 0.0, 0.0]).unwrap();
        assert!((u - 320.0).abs() < 1e-9 && (v - 240.0).abs() < 1e-9);
        let (u, _) = proj.project([5.0, 1.0, 0.0]).unwrap();
        assert!(u < 320.0, "left is to the left");
        assert!(proj.project([-1.0, 0.0, 0.0]).is_none());
        // A frame at 20 °C with one hot pixel high up in the centre column.
        let mut ck = vec![29315u16; 640 * 480];
        ck[100 * 640 + 320] = 42315;
        let f = ThermalFrame::from_centikelvin(640, 480, &ck);
        let p = FusedPoint {
            x: 3.0,
            y: 0.0,
            z: 0.0,
            top_z: f32::INFINITY,
            origin: Origin::Fused,
        };
        let t = proj.temperature(&f, &p).unwrap();
        assert!(
            (t - 423.15).abs() < 0.01,
            "the hottest pixel on the segment: {t}"
        );
        let off = FusedPoint {
            x: 0.5,
            y: 5.0,
            z: 0.0,
            top_z: f32::INFINITY,
            origin: Origin::Lidar,
        };
        assert!(
            proj.temperature(&f, &off).is_none(),
            "outside the field of view"
        );
    }

    /// Over a low obstacle the segment stops at its top: a desk point does
    /// not take the heat of what the camera sees above it.
    #[test]
    fn the_segment_stops_at_the_surfaces_top() {
        let proj = Projector::new(CameraConfig {
            position_m: [0.0; 3],
            ..Default::default()
        });
        // Hot rows in the upper half of the image only.
        let mut ck = vec![29315u16; 640 * 480];
        ck[..640 * 200].fill(42315);
        let f = ThermalFrame::from_centikelvin(640, 480, &ck);
        let mut p = FusedPoint {
            x: 2.0,
            y: 0.0,
            z: -0.3,
            top_z: f32::INFINITY,
            origin: Origin::Fused,
        };
        assert!(proj.temperature(&f, &p).unwrap() > 420.0, "full band");
        p.top_z = -0.3;
        assert!(
            proj.temperature(&f, &p).unwrap() < 300.0,
            "clipped at the top"
        );
    }

    /// A wall point straight behind a thin hot post gets no temperature
    /// (the camera cannot see it); beside the post it does; with the
    /// filter off it would take the post's temperature.
    #[test]
    fn points_hidden_behind_nearer_points_get_no_temperature() {
        let cfg = CameraConfig {
            position_m: [0.0; 3],
            ..Default::default()
        };
        // The post fills the centre columns of the image, 150 °C.
        let mut ck = vec![29315u16; 640 * 480];
        for row in ck.chunks_exact_mut(640) {
            row[300..340].fill(42315);
        }
        let f = ThermalFrame::from_centikelvin(640, 480, &ck);
        let pt = |x: f32, y: f32| FusedPoint {
            x,
            y,
            z: 0.0,
            top_z: f32::INFINITY,
            origin: Origin::Radar,
        };
        let scan = [pt(2.0, 0.0), pt(5.0, 0.01), pt(5.0, 1.0)];
        let mut out = Tempered::default();
        temper(&Projector::new(cfg), &f, &scan, &mut out);
        let kept: Vec<[f32; 2]> = out.points.iter().map(|p| [p[0], p[1]]).collect();
        assert_eq!(
            kept,
            vec![[2.0, 0.0], [5.0, 1.0]],
            "the wall behind the post is hidden"
        );
        assert!(out.points[0][3] > 420.0 && out.points[1][3] < 300.0);
        let off = CameraConfig {
            occlusion_margin_m: 0.0,
            ..cfg
        };
        temper(&Projector::new(off), &f, &scan, &mut out);
        assert_eq!(out.points.len(), 3);
        assert!(
            out.points[1][3] > 420.0,
            "unfiltered, the wall takes the post's heat"
        );
    }
}
