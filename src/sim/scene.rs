//! Ray casting against the scenario's 3D scene: vertical walls and doors,
//! boxes, vertical cylinders and spheres (heat sources), floor and ceiling; and the
//! path length of a ray inside the fog volumes.

use super::scenario::{HeatShape, HeatSource, Scenario};

/// What a ray hit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Surface {
    /// Wall `i`.
    Wall(usize),
    /// Box `i`.
    Box(usize),
    /// Door `i`.
    Door(usize),
    /// Heat source `i`.
    Heat(usize),
    /// The floor.
    Floor,
    /// The ceiling.
    Ceiling,
}

/// A hit: distance along the unit ray and the surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Distance.
    pub t: f64,
    /// Surface.
    pub surface: Surface,
    /// Height of the hit point.
    pub z: f64,
}

/// The static scene, prepared for casting.
#[derive(Debug, Clone)]
pub struct Scene<'a> {
    /// The scenario.
    pub s: &'a Scenario,
}

fn seg_hit(o: [f64; 3], d: [f64; 3], a: [f64; 2], b: [f64; 2]) -> Option<f64> {
    // Solve o.xy + t d.xy = a + u (b - a), t > 0, u in [0, 1].
    let e = [b[0] - a[0], b[1] - a[1]];
    let den = d[0] * e[1] - d[1] * e[0];
    if den.abs() < 1e-12 {
        return None;
    }
    let w = [a[0] - o[0], a[1] - o[1]];
    let t = (w[0] * e[1] - w[1] * e[0]) / den;
    let u = (w[0] * d[1] - w[1] * d[0]) / den;
    (t > 1e-6 && (0.0..=1.0).contains(&u)).then_some(t)
}

/// Entry and exit distances of a ray through an axis-aligned box.
pub fn aabb(o: [f64; 3], d: [f64; 3], lo: [f64; 3], hi: [f64; 3]) -> Option<(f64, f64)> {
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    for k in 0..3 {
        if d[k].abs() < 1e-12 {
            if o[k] < lo[k] || o[k] > hi[k] {
                return None;
            }
            continue;
        }
        let (mut a, mut b) = ((lo[k] - o[k]) / d[k], (hi[k] - o[k]) / d[k]);
        if a > b {
            std::mem::swap(&mut a, &mut b);
        }
        t0 = t0.max(a);
        t1 = t1.min(b);
        if t0 > t1 {
            return None;
        }
    }
    Some((t0, t1))
}

/// Distance to a heat source along unit `d`, if the ray hits it from
/// outside.
fn heat_hit(o: [f64; 3], d: [f64; 3], h: &HeatSource) -> Option<f64> {
    let c = h.centroid();
    let p = [o[0] - c[0], o[1] - c[1], o[2] - c[2]];
    // |p + t d'|² = r², over x, y only for the cylinder.
    let dims = match h.shape {
        HeatShape::Cylinder => 2,
        HeatShape::Sphere => 3,
    };
    let (mut a, mut b, mut cc) = (0.0, 0.0, -h.radius_m * h.radius_m);
    for k in 0..dims {
        a += d[k] * d[k];
        b += 2.0 * p[k] * d[k];
        cc += p[k] * p[k];
    }
    if a < 1e-12 {
        return None;
    }
    let disc = b * b - 4.0 * a * cc;
    if disc < 0.0 {
        return None;
    }
    let t = (-b - disc.sqrt()) / (2.0 * a);
    let z = o[2] + t * d[2];
    (h.shape == HeatShape::Sphere || (0.0..=h.height_m).contains(&z)).then_some(t)
}

impl<'a> Scene<'a> {
    /// Wraps a scenario.
    pub fn new(s: &'a Scenario) -> Scene<'a> {
        Scene { s }
    }

    /// The nearest hit of the ray from `o` along unit `d`.
    pub fn cast(&self, o: [f64; 3], d: [f64; 3], max_t: f64) -> Option<Hit> {
        let s = self.s;
        let mut best: Option<Hit> = None;
        let mut consider = |t: f64, surface: Surface| {
            if t > 1e-6 && t < max_t && best.is_none_or(|b| t < b.t) {
                best = Some(Hit {
                    t,
                    surface,
                    z: o[2] + t * d[2],
                });
            }
        };
        for (i, w) in s.walls.iter().enumerate() {
            if let Some(t) = seg_hit(o, d, w.from, w.to) {
                let z = o[2] + t * d[2];
                if (0.0..=s.ceiling_m).contains(&z) {
                    consider(t, Surface::Wall(i));
                }
            }
        }
        for (i, door) in s.doors.iter().enumerate() {
            if let Some(t) = seg_hit(o, d, door.from, door.to) {
                let z = o[2] + t * d[2];
                if (0.0..=door.height_m).contains(&z) {
                    // Doors sit in front of their wall: win ties.
                    consider(t - 1e-4, Surface::Door(i));
                }
            }
        }
        for (i, b) in s.boxes.iter().enumerate() {
            let lo = [
                b.center[0] - b.size[0] / 2.0,
                b.center[1] - b.size[1] / 2.0,
                0.0,
            ];
            let hi = [
                b.center[0] + b.size[0] / 2.0,
                b.center[1] + b.size[1] / 2.0,
                b.size[2],
            ];
            if let Some((t0, _)) = aabb(o, d, lo, hi) {
                consider(t0, Surface::Box(i));
            }
        }
        for (i, h) in s.heat_sources.iter().enumerate() {
            if let Some(t) = heat_hit(o, d, h) {
                consider(t, Surface::Heat(i));
            }
        }
        if d[2] < -1e-9 {
            consider(-o[2] / d[2], Surface::Floor);
        } else if d[2] > 1e-9 {
            consider((s.ceiling_m - o[2]) / d[2], Surface::Ceiling);
        }
        best
    }

    /// Surface temperature at a hit, °C, at time `t_s`.
    pub fn temperature_c(&self, hit: &Hit, t_s: f64) -> f64 {
        let s = self.s;
        match hit.surface {
            Surface::Wall(i) => s.walls[i].temperature_c.unwrap_or(s.ambient_c),
            Surface::Box(i) => s.boxes[i].temperature_c.unwrap_or(s.ambient_c),
            Surface::Door(i) => {
                let d = &s.doors[i];
                let f = (hit.z / d.height_m).clamp(0.0, 1.0);
                d.bottom_c + (d.top_c - d.bottom_c) * f + d.rise_c_per_s * t_s
            }
            Surface::Heat(i) => s.heat_sources[i].temperature_c,
            Surface::Floor | Surface::Ceiling => s.ambient_c,
        }
    }

    /// The fog segments the ray crosses before `max_t`, at time `t_s`:
    /// (entry, exit, density) each.
    pub fn fog_segments(
        &self,
        o: [f64; 3],
        d: [f64; 3],
        max_t: f64,
        t_s: f64,
        out: &mut Vec<(f64, f64, f64)>,
    ) {
        out.clear();
        for f in &self.s.fog {
            if t_s < f.start_s {
                continue;
            }
            let dt = t_s - f.start_s;
            let c = [
                f.center[0] + f.velocity[0] * dt,
                f.center[1] + f.velocity[1] * dt,
                f.center[2] + f.velocity[2] * dt,
            ];
            let lo = [
                c[0] - f.size[0] / 2.0,
                c[1] - f.size[1] / 2.0,
                c[2] - f.size[2] / 2.0,
            ];
            let hi = [
                c[0] + f.size[0] / 2.0,
                c[1] + f.size[1] / 2.0,
                c[2] + f.size[2] / 2.0,
            ];
            if let Some((a, b)) = aabb(o, d, lo, hi)
                && a < max_t
            {
                out.push((a, b.min(max_t), f.density));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn room() -> Scenario {
        toml::from_str(
            r#"
name = "box room"
walls = [ { from = [0, 0], to = [10, 0] }, { from = [10, 0], to = [10, 8] },
          { from = [10, 8], to = [0, 8] }, { from = [0, 8], to = [0, 0] } ]
boxes = [ { name = "cupboard", center = [5, 4], size = [1, 1, 2] } ]
heat_sources = [ { name = "t1", center = [2, 4], radius_m = 0.2, height_m = 1.0, temperature_c = 150 },
                 { name = "ball", center = [2, 6], radius_m = 0.5, height_m = 1.5, temperature_c = 60, shape = "sphere" } ]
doors = [ { name = "d", from = [9.99, 2], to = [9.99, 3], height_m = 2.0, top_c = 80, bottom_c = 20 } ]
fog = [ { center = [7, 4, 1], size = [2, 2, 2], density = 1.0 } ]
[robot]
waypoints = [[1, 1]]
speed_mps = 0
"#,
        )
        .unwrap()
    }

    #[test]
    fn casts_hit_the_right_things_at_the_right_distance() {
        let s = room();
        let sc = Scene::new(&s);
        let h = sc.cast([1.0, 1.0, 1.0], [1.0, 0.0, 0.0], 100.0).unwrap();
        assert_eq!(h.surface, Surface::Wall(1));
        assert!((h.t - 9.0).abs() < 1e-9);
        let h = sc.cast([0.5, 4.0, 0.5], [1.0, 0.0, 0.0], 100.0).unwrap();
        assert_eq!(h.surface, Surface::Heat(0));
        assert!((h.t - 1.3).abs() < 1e-9);
        assert_eq!(sc.temperature_c(&h, 0.0), 150.0);
        // The sphere (centre z = 1.0): hit at its equator, missed above its
        // top where a cylinder of the same height would be hit.
        let h = sc.cast([0.5, 6.0, 1.0], [1.0, 0.0, 0.0], 100.0).unwrap();
        assert_eq!(h.surface, Surface::Heat(1));
        assert!((h.t - 1.0).abs() < 1e-9);
        let h = sc.cast([0.5, 6.45, 1.4], [1.0, 0.0, 0.0], 100.0).unwrap();
        assert_eq!(
            h.surface,
            Surface::Wall(1),
            "outside the sphere's silhouette"
        );
        let h = sc.cast([0.5, 6.0, 1.4], [1.0, 0.0, 0.0], 100.0).unwrap();
        assert_eq!(h.surface, Surface::Heat(1));
        assert!((h.t - (1.5 - 0.3)).abs() < 1e-9, "{h:?}");
        let h = sc.cast([3.0, 4.0, 1.0], [1.0, 0.0, 0.0], 100.0).unwrap();
        assert_eq!(h.surface, Surface::Box(0));
        assert!((h.t - 1.5).abs() < 1e-9);
        let h = sc.cast([8.0, 2.5, 1.5], [1.0, 0.0, 0.0], 100.0).unwrap();
        assert_eq!(h.surface, Surface::Door(0));
        assert!((sc.temperature_c(&h, 0.0) - 65.0).abs() < 1e-6, "gradient");
        let h = sc.cast([1.0, 1.0, 1.0], [0.0, 0.0, -1.0], 100.0).unwrap();
        assert_eq!((h.surface, h.t), (Surface::Floor, 1.0));
        let mut segs = vec![];
        sc.fog_segments([1.0, 4.0, 1.0], [1.0, 0.0, 0.0], 9.0, 0.0, &mut segs);
        assert_eq!(segs, vec![(5.0, 7.0, 1.0)]);
    }
}
