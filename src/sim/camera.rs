//! The thermal camera model: a pinhole camera on the robot renders each
//! pixel's surface temperature, attenuated towards ambient by smoke (see
//! docs/simulator.md), and the door rectangles' corners in the image.
//!
//! Rendering exploits that the scene is 2.5-D: walls, doors, boxes and
//! cylinders are vertical prisms, fog volumes are boxes. A pixel's ray
//! crosses, in plan view, a sequence of prisms that depends only on its
//! horizontal direction; so per frame we cast, once per direction bin (four
//! per image column), the plan-view ray through the scene and record every
//! prism and fog volume it crosses, sorted by distance. Each pixel then only
//! walks its bin's short list with its own slope. The bin's direction is
//! within an eighth of a pixel of the pixel's own, so edges land where the
//! exact per-pixel cast puts them (the test compares the two). Spheres are
//! not prisms and are intersected per pixel, exactly. The exact per-pixel
//! cast remains the fallback for a camera pitched so steeply that rays
//! point nearly straight down or up.

use super::scenario::{HeatShape, Scenario};
use super::scene::{Hit, Scene, Surface, aabb, fog_box, heat_hit, seg_hit};
use super::sensors::{pose_at, sensor_pose};

/// A rendered thermal frame and the door rectangles in it.
pub struct ThermalRender {
    /// Centi-kelvin, row-major.
    pub centikelvin: Vec<u16>,
    /// Door corners in pixels, clockwise from the top left, per door that
    /// is fully in front of the camera.
    pub doors: Vec<(String, [[f64; 2]; 4])>,
}

/// Plan-view direction bins per image column.
const BINS_PER_COLUMN: usize = 4;

/// The camera's pose and intrinsics for one frame.
struct Camera {
    o: [f64; 3],
    fwd: [f64; 3],
    left: [f64; 3],
    up: [f64; 3],
    /// sin and cos of the pitch (positive tilts the view down).
    sp: f64,
    cp: f64,
    f: f64,
    cx: f64,
    cy: f64,
    w: usize,
    h: usize,
}

impl Camera {
    fn new(s: &Scenario, t: f64) -> Camera {
        let th = &s.sensors.thermal;
        let (o, yaw) = sensor_pose(&pose_at(s, t), &th.mount);
        let (w, h) = (th.width as usize, th.height as usize);
        let (sy, cyaw) = yaw.sin_cos();
        let (sp, cp) = th.mount.pitch_deg.to_radians().sin_cos();
        Camera {
            o,
            fwd: [cyaw * cp, sy * cp, -sp],
            left: [-sy, cyaw, 0.0],
            up: [cyaw * sp, sy * sp, cp],
            sp,
            cp,
            f: (w as f64 / 2.0) / (th.hfov_deg.to_radians() / 2.0).tan(),
            cx: w as f64 / 2.0,
            cy: h as f64 / 2.0,
            w,
            h,
        }
    }

    /// Image-plane offsets of pixel centre `u` (right) and `v` (down).
    fn xr(&self, u: usize) -> f64 {
        (u as f64 + 0.5 - self.cx) / self.f
    }
    fn yd(&self, v: usize) -> f64 {
        (v as f64 + 0.5 - self.cy) / self.f
    }

    /// The unit ray through pixel (u, v).
    fn ray(&self, u: usize, v: usize) -> [f64; 3] {
        let (xr, yd) = (self.xr(u), self.yd(v));
        let d: [f64; 3] =
            std::array::from_fn(|k| self.fwd[k] - xr * self.left[k] - yd * self.up[k]);
        let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        d.map(|x| x / n)
    }

    fn project(&self, p: [f64; 3]) -> Option<[f64; 2]> {
        let r: [f64; 3] = std::array::from_fn(|k| p[k] - self.o[k]);
        let dot = |a: [f64; 3]| r[0] * a[0] + r[1] * a[1] + r[2] * a[2];
        let zf = dot(self.fwd);
        (zf > 0.05).then(|| {
            [
                self.cx - self.f * dot(self.left) / zf,
                self.cy - self.f * dot(self.up) / zf,
            ]
        })
    }
}

/// Renders the thermal camera's view at time `t`.
pub fn render_thermal(s: &Scenario, t: f64) -> ThermalRender {
    let cam = Camera::new(s, t);
    let mut out = vec![0u16; cam.w * cam.h];
    if !render_binned(s, t, &cam, &mut out) {
        render_exact(s, t, &cam, &mut out);
    }
    let mut doors = Vec::new();
    for d in &s.doors {
        let c = [
            cam.project([d.from[0], d.from[1], d.height_m]),
            cam.project([d.to[0], d.to[1], d.height_m]),
            cam.project([d.to[0], d.to[1], 0.0]),
            cam.project([d.from[0], d.from[1], 0.0]),
        ];
        if let [Some(a), Some(b), Some(cc), Some(dd)] = c {
            // Clockwise from the top left in image coordinates.
            let mut pts = [a, b, cc, dd];
            if pts[0][0] > pts[1][0] {
                pts = [b, a, dd, cc];
            }
            doors.push((d.name.clone(), pts));
        }
    }
    ThermalRender {
        centikelvin: out,
        doors,
    }
}

/// The radiometric value of a surface seen through smoke of optical
/// depth `optical`.
fn centikelvin(s: &Scenario, t_surf: f64, optical: f64) -> u16 {
    let temp = if optical > 0.0 {
        let tau = (-s.sensors.thermal.smoke_attenuation * optical).exp();
        tau * t_surf + (1.0 - tau) * s.ambient_c
    } else {
        t_surf
    };
    // Rounds half up (non-negative after the clamp) without a libm call.
    (((temp + 273.15) * 100.0).clamp(0.0, 65535.0) + 0.5) as u16
}

/// The reference renderer: one full 3-D cast per pixel.
fn render_exact(s: &Scenario, t: f64, cam: &Camera, out: &mut [u16]) {
    let scene = Scene::new(s);
    let mut fog = Vec::new();
    for v in 0..cam.h {
        for u in 0..cam.w {
            let d = cam.ray(u, v);
            out[v * cam.w + u] = match scene.cast(cam.o, d, 100.0) {
                Some(hit) => {
                    scene.fog_segments(cam.o, d, hit.t, t, &mut fog);
                    let optical: f64 = fog.iter().map(|(a, b, dens)| dens * (b - a)).sum();
                    centikelvin(s, scene.temperature_c(&hit, t), optical)
                }
                None => centikelvin(s, s.ambient_c, 0.0),
            };
        }
    }
}

/// A prism (or fog volume) crossed by a plan-view ray: horizontal entry
/// and exit distances and the heights it occupies.
#[derive(Debug, Clone, Copy)]
struct Crossing {
    s0: f64,
    s1: f64,
    zlo: f64,
    zhi: f64,
    /// The surface, or `None` for fog.
    what: Option<Surface>,
    density: f64,
}

impl Crossing {
    /// Where a ray starting at height `oz` and rising `m` per horizontal
    /// metre first meets the prism: its side at entry, or its top (bottom)
    /// while passing over (under) it.
    fn first_hit(&self, oz: f64, m: f64) -> Option<f64> {
        let z0 = oz + m * self.s0;
        if (self.zlo..=self.zhi).contains(&z0) {
            return Some(self.s0);
        }
        let s = if z0 > self.zhi && m < 0.0 {
            self.s0 + (self.zhi - z0) / m
        } else if z0 < self.zlo && m > 0.0 {
            self.s0 + (self.zlo - z0) / m
        } else {
            return None;
        };
        (s <= self.s1).then_some(s)
    }

    /// Horizontal length of the part of `[s0, min(s1, end)]` that lies in
    /// the z range.
    fn inside_len(&self, oz: f64, m: f64, end: f64) -> f64 {
        let (mut a, mut b) = (self.s0, self.s1.min(end));
        if m.abs() < 1e-12 {
            if !(self.zlo..=self.zhi).contains(&oz) {
                return 0.0;
            }
        } else {
            let (p, q) = ((self.zlo - oz) / m, (self.zhi - oz) / m);
            a = a.max(p.min(q));
            b = b.min(p.max(q));
        }
        (b - a).max(0.0)
    }
}

/// Everything the plan-view ray from `o` along unit `u` crosses, sorted by
/// entry distance: prisms into `solid`, fog into `fog`.
fn cast_plan(
    s: &Scenario,
    t: f64,
    o: [f64; 3],
    u: [f64; 2],
    solid: &mut Vec<Crossing>,
    fog: &mut Vec<Crossing>,
) {
    let d = [u[0], u[1], 0.0];
    let thin = |s0: f64, zhi: f64, what: Surface| Crossing {
        s0,
        s1: s0,
        zlo: 0.0,
        zhi,
        what: Some(what),
        density: 0.0,
    };
    let start = solid.len();
    for (i, w) in s.walls.iter().enumerate() {
        if let Some(t) = seg_hit(o, d, w.from, w.to) {
            solid.push(thin(t, s.ceiling_m, Surface::Wall(i)));
        }
    }
    for (i, door) in s.doors.iter().enumerate() {
        if let Some(t) = seg_hit(o, d, door.from, door.to) {
            // Doors sit in front of their wall: win ties.
            solid.push(thin(t - 1e-4, door.height_m, Surface::Door(i)));
        }
    }
    // A plan-view slab test: the z extent is checked per pixel.
    let footprint =
        |lo: [f64; 2], hi: [f64; 2]| aabb(o, d, [lo[0], lo[1], f64::MIN], [hi[0], hi[1], f64::MAX]);
    for (i, b) in s.boxes.iter().enumerate() {
        let (hx, hy) = (b.size[0] / 2.0, b.size[1] / 2.0);
        let (cx, cy) = (b.center[0], b.center[1]);
        if let Some((s0, s1)) = footprint([cx - hx, cy - hy], [cx + hx, cy + hy]) {
            solid.push(Crossing {
                s0,
                s1,
                zlo: 0.0,
                zhi: b.size[2],
                what: Some(Surface::Box(i)),
                density: 0.0,
            });
        }
    }
    for (i, h) in s.heat_sources.iter().enumerate() {
        if h.shape != HeatShape::Cylinder {
            continue;
        }
        let (px, py) = (o[0] - h.center[0], o[1] - h.center[1]);
        let b = px * u[0] + py * u[1];
        let disc = b * b - (px * px + py * py - h.radius_m * h.radius_m);
        if disc < 0.0 {
            continue;
        }
        let (s0, s1) = (-b - disc.sqrt(), -b + disc.sqrt());
        if s1 > 1e-6 {
            solid.push(Crossing {
                s0: s0.max(0.0),
                s1,
                zlo: 0.0,
                zhi: h.height_m,
                what: Some(Surface::Heat(i)),
                density: 0.0,
            });
        }
    }
    solid[start..].sort_by(|a, b| a.s0.total_cmp(&b.s0));
    for f in &s.fog {
        let Some((lo, hi)) = fog_box(f, t) else {
            continue;
        };
        if let Some((s0, s1)) = footprint([lo[0], lo[1]], [hi[0], hi[1]]) {
            fog.push(Crossing {
                s0,
                s1,
                zlo: lo[2],
                zhi: hi[2],
                what: None,
                density: f.density,
            });
        }
    }
}

/// Renders through plan-view direction bins; false if the camera's pitch
/// makes the bins degenerate (the caller renders exactly instead).
fn render_binned(s: &Scenario, t: f64, cam: &Camera, out: &mut [u16]) -> bool {
    // Pixel (u, v)'s ray in plan view is A·forward + B·left with
    // A = cos p − yd·sin p and B = −xr; its bearing is q = B / A.
    let a_of = |v: usize| cam.cp - cam.yd(v) * cam.sp;
    let a_min = a_of(0).min(a_of(cam.h.saturating_sub(1)));
    if a_min < 0.05 || cam.w == 0 || cam.h == 0 {
        return false;
    }
    let xr_max = cam.xr(0).abs().max(cam.xr(cam.w - 1).abs());
    let q_lo = -xr_max / a_min;
    let bins = BINS_PER_COLUMN * cam.w;
    let dq = 2.0 * xr_max / a_min / bins as f64;
    let yaw_dir = [cam.fwd[0] / cam.cp, cam.fwd[1] / cam.cp];
    let left = [cam.left[0], cam.left[1]];
    let (mut solid, mut fog) = (Vec::new(), Vec::new());
    let (mut solid_at, mut fog_at) = (Vec::with_capacity(bins + 1), Vec::with_capacity(bins + 1));
    // 1 / |(1, q)| per bin: the pixel's own q differs by under half a bin,
    // a relative slope error below 1e-4.
    let mut inv_norm = Vec::with_capacity(bins);
    for k in 0..bins {
        solid_at.push(solid.len());
        fog_at.push(fog.len());
        let q = q_lo + (k as f64 + 0.5) * dq;
        let inv = 1.0 / (1.0 + q * q).sqrt();
        inv_norm.push(inv);
        let u = [
            (yaw_dir[0] + q * left[0]) * inv,
            (yaw_dir[1] + q * left[1]) * inv,
        ];
        cast_plan(s, t, cam.o, u, &mut solid, &mut fog);
    }
    solid_at.push(solid.len());
    fog_at.push(fog.len());
    let scene = Scene::new(s);
    let spheres: Vec<usize> = (0..s.heat_sources.len())
        .filter(|&i| s.heat_sources[i].shape == HeatShape::Sphere)
        .collect();
    let xr: Vec<f64> = (0..cam.w).map(|u| cam.xr(u)).collect();
    let inv_dq = 1.0 / dq;
    let oz = cam.o[2];
    for v in 0..cam.h {
        let inv_a = 1.0 / a_of(v);
        let dz = -cam.sp - cam.yd(v) * cam.cp;
        let row = &mut out[v * cam.w..(v + 1) * cam.w];
        for (u, px) in row.iter_mut().enumerate() {
            let q = -xr[u] * inv_a;
            let k = (((q - q_lo) * inv_dq) as usize).min(bins - 1);
            // Rise per horizontal metre.
            let m = dz * inv_a * inv_norm[k];
            let (mut best, mut what) = (f64::INFINITY, None);
            if m < -1e-12 {
                (best, what) = (-oz / m, Some(Surface::Floor));
            } else if m > 1e-12 {
                (best, what) = ((s.ceiling_m - oz) / m, Some(Surface::Ceiling));
            }
            for c in &solid[solid_at[k]..solid_at[k + 1]] {
                if c.s0 >= best {
                    break;
                }
                if let Some(sh) = c.first_hit(oz, m)
                    && sh < best
                {
                    (best, what) = (sh, c.what);
                }
            }
            // 3-D length per horizontal metre.
            let stretch = || (1.0 + m * m).sqrt();
            if !spheres.is_empty() {
                let d = cam.ray(u, v);
                for &i in &spheres {
                    if let Some(hit) = heat_hit(cam.o, d, &s.heat_sources[i]) {
                        let sh = hit / stretch();
                        if sh < best {
                            (best, what) = (sh, Some(Surface::Heat(i)));
                        }
                    }
                }
            }
            *px = match what {
                Some(surface) => {
                    let hit = Hit {
                        t: best * stretch(),
                        surface,
                        z: oz + m * best,
                    };
                    let t_surf = scene.temperature_c(&hit, t);
                    // Smoke only matters where the surface is not at ambient.
                    let fogs = &fog[fog_at[k]..fog_at[k + 1]];
                    let optical: f64 = if t_surf == s.ambient_c || fogs.is_empty() {
                        0.0
                    } else {
                        fogs.iter()
                            .map(|f| f.density * f.inside_len(oz, m, best))
                            .sum::<f64>()
                            * stretch()
                    };
                    centikelvin(s, t_surf, optical)
                }
                None => centikelvin(s, s.ambient_c, 0.0),
            };
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    /// The binned renderer matches the per-pixel cast everywhere but at a
    /// few edge pixels, for a moving robot, fog and smoke, a door, spheres.
    #[test]
    fn binned_rendering_matches_the_exact_cast() {
        for (file, times) in [
            ("config/scenarios/pre-flashover.toml", [0.0, 6.0, 9.0]),
            ("config/scenarios/foggy-workshop.toml", [0.0, 3.3, 14.0]),
        ] {
            let mut s = Scenario::load(Path::new(file)).unwrap();
            s.sensors.thermal.width = 320;
            s.sensors.thermal.height = 240;
            let mut warm = 0;
            for t in times {
                let cam = Camera::new(&s, t);
                let (mut fast, mut exact) = (vec![0; 320 * 240], vec![0; 320 * 240]);
                assert!(render_binned(&s, t, &cam, &mut fast));
                render_exact(&s, t, &cam, &mut exact);
                let off = fast
                    .iter()
                    .zip(&exact)
                    .filter(|(a, b)| a.abs_diff(**b) > 20)
                    .count();
                warm += exact.iter().filter(|&&c| c > 30_000 + 2815).count();
                eprintln!("{file} at {t}: {off} pixels off");
                assert!(
                    off * 1000 < fast.len(),
                    "{file} at {t}: {off} pixels differ by more than 0.2 K"
                );
            }
            assert!(warm > 1000, "{file}: hot things came into view");
        }
    }
}
