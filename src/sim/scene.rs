//! Ray casting against the scenario's 3D scene: vertical walls and doors,
//! boxes, vertical cylinders and spheres (heat sources), floor and ceiling; and the
//! path length of a ray inside the fog volumes.

use super::scenario::{Fog, HeatShape, HeatSource, Scenario};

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

/// Distance along `d` (its x, y part) to the vertical segment `a`–`b`.
pub(crate) fn seg_hit(o: [f64; 3], d: [f64; 3], a: [f64; 2], b: [f64; 2]) -> Option<f64> {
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
/// outside: the sphere, or the cylinder's side or top cap.
pub(crate) fn heat_hit(o: [f64; 3], d: [f64; 3], h: &HeatSource) -> Option<f64> {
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
    let disc = b * b - 4.0 * a * cc;
    let side = (a > 1e-12 && disc >= 0.0)
        .then(|| (-b - disc.sqrt()) / (2.0 * a))
        .filter(|&t| {
            t > 1e-6
                && (h.shape == HeatShape::Sphere || (0.0..=h.height_m).contains(&(o[2] + t * d[2])))
        });
    if h.shape == HeatShape::Sphere || d[2].abs() < 1e-12 {
        return side;
    }
    let t = (h.height_m - o[2]) / d[2];
    let (x, y) = (p[0] + t * d[0], p[1] + t * d[1]);
    let cap = (t > 1e-6 && x * x + y * y <= h.radius_m * h.radius_m).then_some(t);
    match (side, cap) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    }
}

/// Plan-view distance from `o` to the segment `a`–`b`.
fn seg_dist(o: [f64; 3], a: [f64; 2], b: [f64; 2]) -> f64 {
    let e = [b[0] - a[0], b[1] - a[1]];
    let l2 = (e[0] * e[0] + e[1] * e[1]).max(1e-12);
    let u = (((o[0] - a[0]) * e[0] + (o[1] - a[1]) * e[1]) / l2).clamp(0.0, 1.0);
    (o[0] - a[0] - u * e[0]).hypot(o[1] - a[1] - u * e[1])
}

/// Where a fog volume is at time `t_s` (corners), if it has started.
pub(crate) fn fog_box(f: &Fog, t_s: f64) -> Option<([f64; 3], [f64; 3])> {
    if t_s < f.start_s {
        return None;
    }
    let dt = match f.period_s {
        Some(p) if p > 0.0 => (t_s - f.start_s) % p,
        _ => t_s - f.start_s,
    };
    let c: [f64; 3] = std::array::from_fn(|k| f.center[k] + f.velocity[k] * dt);
    Some((
        std::array::from_fn(|k| c[k] - f.size[k] / 2.0),
        std::array::from_fn(|k| c[k] + f.size[k] / 2.0),
    ))
}

impl<'a> Scene<'a> {
    /// Wraps a scenario.
    pub fn new(s: &'a Scenario) -> Scene<'a> {
        Scene { s }
    }

    /// Every object a ray can hit, floor and ceiling included.
    pub fn objects(&self) -> impl Iterator<Item = Surface> + '_ {
        let s = self.s;
        (0..s.walls.len())
            .map(Surface::Wall)
            .chain((0..s.doors.len()).map(Surface::Door))
            .chain((0..s.boxes.len()).map(Surface::Box))
            .chain((0..s.heat_sources.len()).map(Surface::Heat))
            .chain([Surface::Floor, Surface::Ceiling])
    }

    /// Distance along unit `d` from `o` to one object, if the ray hits it.
    pub fn hit_object(&self, o: [f64; 3], d: [f64; 3], what: Surface) -> Option<f64> {
        let s = self.s;
        let z_in = |t: f64, top: f64| (0.0..=top).contains(&(o[2] + t * d[2]));
        match what {
            Surface::Wall(i) => {
                let w = s.walls.get(i)?;
                seg_hit(o, d, w.from, w.to).filter(|&t| z_in(t, s.ceiling_m))
            }
            Surface::Door(i) => {
                let door = s.doors.get(i)?;
                // Doors sit in front of their wall: win ties.
                seg_hit(o, d, door.from, door.to)
                    .filter(|&t| z_in(t, door.height_m))
                    .map(|t| t - 1e-4)
            }
            Surface::Box(i) => {
                let b = s.boxes.get(i)?;
                let (hx, hy) = (b.size[0] / 2.0, b.size[1] / 2.0);
                let lo = [b.center[0] - hx, b.center[1] - hy, 0.0];
                let hi = [b.center[0] + hx, b.center[1] + hy, b.size[2]];
                aabb(o, d, lo, hi).map(|(t0, _)| t0)
            }
            Surface::Heat(i) => heat_hit(o, d, s.heat_sources.get(i)?),
            Surface::Floor => (d[2] < -1e-9).then(|| -o[2] / d[2]),
            Surface::Ceiling => (d[2] > 1e-9).then(|| (s.ceiling_m - o[2]) / d[2]),
        }
    }

    /// The nearest hit of the ray from `o` along unit `d`.
    pub fn cast(&self, o: [f64; 3], d: [f64; 3], max_t: f64) -> Option<Hit> {
        self.cast_among(o, d, max_t, self.objects())
    }

    /// The nearest hit among `objects` (for instance those `cull` kept).
    pub fn cast_among(
        &self,
        o: [f64; 3],
        d: [f64; 3],
        max_t: f64,
        objects: impl IntoIterator<Item = Surface>,
    ) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        for surface in objects {
            if let Some(t) = self.hit_object(o, d, surface)
                && t > 1e-6
                && t < max_t
                && best.is_none_or(|b| t < b.t)
            {
                best = Some(Hit {
                    t,
                    surface,
                    z: o[2] + t * d[2],
                });
            }
        }
        best
    }

    /// The objects a ray from `o` may hit when its plan-view bearing
    /// (radians, counter-clockwise from the map's x axis) is within `half`
    /// of `bearing`: a conservative cull by each object's bearing range as
    /// seen from `o`, widened by `margin`. Objects within `near` of `o` and
    /// the floor and ceiling are always kept.
    pub fn cull(&self, o: [f64; 3], bearing: f64, half: f64, margin: f64, out: &mut Vec<Surface>) {
        let s = self.s;
        let near = 0.5;
        let bear = |p: [f64; 2]| (p[1] - o[1]).atan2(p[0] - o[0]);
        let dist = |p: [f64; 2]| (p[0] - o[0]).hypot(p[1] - o[1]);
        let wrap = crate::pose::wrap_angle;
        // The bearing range covering points `ps`, as (centre, half-width);
        // `None` (keep) if any is near.
        let range = |ps: &[[f64; 2]]| -> Option<(f64, f64)> {
            let b0 = bear(ps[0]);
            let (mut lo, mut hi) = (0.0f64, 0.0f64);
            for &p in ps {
                if dist(p) < near {
                    return None;
                }
                let r = wrap(bear(p) - b0);
                (lo, hi) = (lo.min(r), hi.max(r));
            }
            Some((b0 + (lo + hi) / 2.0, (hi - lo) / 2.0))
        };
        let keep = |r: Option<(f64, f64)>| {
            r.is_none_or(|(c, h)| wrap(c - bearing).abs() <= h + half + margin)
        };
        out.clear();
        for (i, w) in s.walls.iter().enumerate() {
            if keep(range(&[w.from, w.to]).filter(|_| seg_dist(o, w.from, w.to) >= near)) {
                out.push(Surface::Wall(i));
            }
        }
        for (i, d) in s.doors.iter().enumerate() {
            if keep(range(&[d.from, d.to]).filter(|_| seg_dist(o, d.from, d.to) >= near)) {
                out.push(Surface::Door(i));
            }
        }
        for (i, b) in s.boxes.iter().enumerate() {
            let (hx, hy) = (b.size[0] / 2.0 + near, b.size[1] / 2.0 + near);
            let inside = (o[0] - b.center[0]).abs() < hx && (o[1] - b.center[1]).abs() < hy;
            let (hx, hy) = (b.size[0] / 2.0, b.size[1] / 2.0);
            let (cx, cy) = (b.center[0], b.center[1]);
            let corners = [
                [cx - hx, cy - hy],
                [cx + hx, cy - hy],
                [cx + hx, cy + hy],
                [cx - hx, cy + hy],
            ];
            if inside || keep(range(&corners)) {
                out.push(Surface::Box(i));
            }
        }
        for (i, h) in s.heat_sources.iter().enumerate() {
            let dc = dist(h.center);
            let r = (dc > h.radius_m + near).then(|| (bear(h.center), (h.radius_m / dc).asin()));
            if keep(r) {
                out.push(Surface::Heat(i));
            }
        }
        out.extend([Surface::Floor, Surface::Ceiling]);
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
            let Some((lo, hi)) = fog_box(f, t_s) else {
                continue;
            };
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

    /// Culling by bearing never changes what a ray hits.
    #[test]
    fn culled_casts_hit_what_full_casts_hit() {
        let s = room();
        let sc = Scene::new(&s);
        let mut rng = fastrand::Rng::with_seed(3);
        let mut kept = Vec::new();
        let (mut rays, mut tested) = (0, 0);
        for _ in 0..300 {
            let o = [rng.f64() * 10.0, rng.f64() * 8.0, rng.f64() * 2.0];
            let (bearing, half) = (rng.f64() * 7.0 - 3.5, rng.f64() * 0.1);
            sc.cull(o, bearing, half, 0.01, &mut kept);
            for _ in 0..20 {
                let a = bearing + (rng.f64() * 2.0 - 1.0) * half;
                let e: f64 = rng.f64() * 0.6 - 0.3;
                let d = [e.cos() * a.cos(), e.cos() * a.sin(), e.sin()];
                assert_eq!(
                    sc.cast_among(o, d, 100.0, kept.iter().copied()),
                    sc.cast(o, d, 100.0),
                    "{o:?} {d:?} {kept:?}"
                );
                rays += 1;
                tested += kept.len();
            }
        }
        let all = sc.objects().count();
        assert!(
            tested * 2 < rays * all,
            "culling keeps {tested} of {}",
            rays * all
        );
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
