//! The ground truth `eval` scores against: which objects of the scenario
//! are hot enough to be hotspots, whether the camera could see each one,
//! and, for a hotspot that matches none, what its points really were.

use serde::Serialize;

use crate::pose::Pose;
use crate::sim::scenario::{HeatShape, Scenario};
use crate::sim::scene::{Scene, Surface};

/// An object of the scenario whose surface is above the hotspot threshold
/// at some time of the run: a heat source, or a hot door, box or wall.
#[derive(Debug, Clone)]
pub struct HotObject {
    /// The scenario's name for it.
    pub name: String,
    /// Its surface in the scene.
    pub surface: Surface,
    /// Its footprint: a disc (centre, radius) or a segment (two ends).
    footprint: Footprint,
    /// Heights (m above the floor) its hot part spans.
    z: (f64, f64),
}

#[derive(Debug, Clone, Copy)]
enum Footprint {
    Disc([f64; 2], f64),
    Segment([f64; 2], [f64; 2]),
}

/// Distance from `p` to the segment `a`–`b`.
fn segment_distance(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
    let l2 = ex * ex + ey * ey;
    let f = if l2 > 0.0 {
        (((p[0] - a[0]) * ex + (p[1] - a[1]) * ey) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p[0] - a[0] - f * ex).hypot(p[1] - a[1] - f * ey)
}

impl HotObject {
    /// Plan-view distance from `p` to the object: to a disc's centre (a
    /// hotspot's mean position is near the axis of a thin target), to a
    /// flat object's nearest point.
    pub fn distance(&self, p: [f64; 2]) -> f64 {
        match self.footprint {
            Footprint::Disc(c, _) => (p[0] - c[0]).hypot(p[1] - c[1]),
            Footprint::Segment(a, b) => segment_distance(p, a, b),
        }
    }

    /// Points on the object's surface facing `eye` at three heights of
    /// its hot part: where a camera at `eye` would look to see it.
    fn facing_points(&self, eye: [f64; 3]) -> impl Iterator<Item = [f64; 3]> + '_ {
        let xy = match self.footprint {
            Footprint::Disc(c, r) => {
                let (dx, dy) = (eye[0] - c[0], eye[1] - c[1]);
                let n = dx.hypot(dy).max(1e-9);
                [c[0] + r * 0.9 * dx / n, c[1] + r * 0.9 * dy / n]
            }
            Footprint::Segment(a, b) => [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0],
        };
        let (lo, hi) = self.z;
        [0.25, 0.5, 0.75]
            .into_iter()
            .map(move |f| [xy[0], xy[1], lo + (hi - lo) * f])
    }
}

/// The objects of `s` hotter than `threshold_c` at any time up to
/// `duration_s`.
pub fn hot_objects(s: &Scenario, threshold_c: f64, duration_s: f64) -> Vec<HotObject> {
    let mut out = Vec::new();
    for (i, h) in s.heat_sources.iter().enumerate() {
        if h.temperature_c > threshold_c {
            let bottom = match h.shape {
                HeatShape::Sphere => (h.height_m - 2.0 * h.radius_m).max(0.0),
                _ => 0.0,
            };
            out.push(HotObject {
                name: h.name.clone(),
                surface: Surface::Heat(i),
                footprint: Footprint::Disc(h.center, h.radius_m),
                z: (bottom, h.height_m),
            });
        }
    }
    for (i, d) in s.doors.iter().enumerate() {
        let hottest = d.top_c.max(d.bottom_c) + d.rise_c_per_s.max(0.0) * duration_s;
        if hottest > threshold_c {
            out.push(HotObject {
                name: d.name.clone(),
                surface: Surface::Door(i),
                footprint: Footprint::Segment(d.from, d.to),
                z: (0.0, d.height_m),
            });
        }
    }
    for (i, w) in s.walls.iter().enumerate() {
        if w.temperature_c.is_some_and(|t| t > threshold_c) {
            out.push(HotObject {
                name: format!("wall-{i}"),
                surface: Surface::Wall(i),
                footprint: Footprint::Segment(w.from, w.to),
                z: (0.0, s.ceiling_m),
            });
        }
    }
    for (i, b) in s.boxes.iter().enumerate() {
        if b.temperature_c.is_some_and(|t| t > threshold_c) {
            out.push(HotObject {
                name: b.name.clone(),
                surface: Surface::Box(i),
                footprint: Footprint::Disc(b.center, b.size[0].max(b.size[1]) / 2.0),
                z: (0.0, b.size[2]),
            });
        }
    }
    out
}

/// Where the camera is and what it sees: its optical centre in the map
/// frame, and the pipeline's projection (LiDAR frame) with the LiDAR's
/// map pose, so a map point can be tested against the image bounds.
pub struct View<'a> {
    /// The scene, for lines of sight.
    pub scene: &'a Scene<'a>,
    /// Camera centre, map frame.
    pub eye: [f64; 3],
    /// The LiDAR's pose in the map frame and its height above the floor.
    pub lidar: Pose,
    /// See `lidar`.
    pub lidar_z: f64,
    /// The pipeline's projection.
    pub proj: &'a crate::pipeline::temperature_mapping::Projector,
    /// Image size.
    pub size: (u32, u32),
}

impl View<'_> {
    /// Whether a map point projects inside the image.
    fn in_image(&self, p: [f64; 3]) -> bool {
        let [x, y] = self.lidar.inverse_apply([p[0], p[1]]);
        self.proj
            .project([x, y, p[2] - self.lidar_z])
            .is_some_and(|(u, v)| {
                (0.0..self.size.0 as f64).contains(&u) && (0.0..self.size.1 as f64).contains(&v)
            })
    }

    /// What the camera's ray towards map point `p` hits first.
    fn sees(&self, p: [f64; 3]) -> Option<Surface> {
        let d = [p[0] - self.eye[0], p[1] - self.eye[1], p[2] - self.eye[2]];
        let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        if n < 1e-6 {
            return None;
        }
        let d = d.map(|x| x / n);
        self.scene.cast(self.eye, d, n + 1.0).map(|h| h.surface)
    }

    /// Whether the object is in the image and in the camera's line of
    /// sight (not behind a wall, a box or another object).
    pub fn can_see(&self, o: &HotObject) -> bool {
        o.facing_points(self.eye)
            .any(|p| self.in_image(p) && self.sees(p) == Some(o.surface))
    }
}

/// What one point of a false hotspot really was.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PointCause {
    /// A LiDAR echo from the aerosol, short of the true surface (Type I
    /// not removed): it takes the temperature of whatever hot object the
    /// camera sees behind it.
    Aerosol,
    /// Farther than the true surface along its bearing (a radar point
    /// placed in a bin its echo did not come from).
    BeyondSurface,
    /// On a cool surface while the camera's segment above it sees a hot
    /// object (parallax between camera and LiDAR, a stale frame, or the
    /// segment's height band reaching over a nearer object).
    CoolSurfaceSeesHot,
    /// On a cool surface and the camera sees nothing hot there (noise or
    /// a mapping error).
    CoolSurface,
    /// On a hot object (one too far from the hotspot's mean to match).
    HotObject,
}

/// Classifies a hotspot member at map point `p` (z above the floor) at
/// time `t_s`; surfaces hotter than `threshold_c` count as hot.
pub fn classify(
    view: &View,
    hot: &[HotObject],
    p: [f64; 3],
    t_s: f64,
    threshold_c: f64,
) -> PointCause {
    let scene = view.scene;
    let origin = {
        let l = view.lidar;
        [l.x, l.y, view.lidar_z]
    };
    let d = [p[0] - origin[0], p[1] - origin[1], p[2] - origin[2]];
    let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-9);
    let dir = d.map(|x| x / n);
    let Some(hit) = scene.cast(origin, dir, 200.0) else {
        return PointCause::BeyondSurface;
    };
    if n < hit.t - 0.3 {
        return PointCause::Aerosol;
    }
    if n > hit.t + 0.3 {
        return PointCause::BeyondSurface;
    }
    if hot.iter().any(|o| o.surface == hit.surface) || scene.temperature_c(&hit, t_s) > threshold_c
    {
        return PointCause::HotObject;
    }
    // The camera's view of the point's column (the robot's height band,
    // 0.1–1.8 m in the simulator): does any height of it see a hot object?
    let sees_hot = (0..=8).any(|k| {
        let z = 0.1 + 1.7 * k as f64 / 8.0;
        view.sees([p[0], p[1], z])
            .is_some_and(|s| hot.iter().any(|o| o.surface == s))
    });
    if sees_hot {
        PointCause::CoolSurfaceSeesHot
    } else {
        PointCause::CoolSurface
    }
}
