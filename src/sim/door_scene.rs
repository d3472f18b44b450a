//! Synthetic radiometric frames for door detection: a rotated door with a
//! vertical temperature profile on a wall, warm distractors (round and
//! star-shaped blobs, small rectangles), optics blur and sensor noise.
//! The property tests of `tests/doors.rs` and the cluttered-frame
//! benchmark render their frames here, with the true corners to score
//! against.
//!
//! Coordinates: pixel (i, j) is centred at (i, j) and covers ±0.5 px, so a
//! contour's integer points and the true corners share one frame. Edge
//! pixels are anti-aliased by 4 × 4 supersampling; the blur is a separable
//! Gaussian restricted to the shapes' surroundings (the wall is uniform).

use thermal::ThermalFrame;

/// A warm object that is not a door.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Distractor {
    /// A disc: centre [x, y], radius, °C.
    Disc([f64; 2], f64, f32),
    /// A star: centre, outer and inner radius, points, °C.
    Star([f64; 2], f64, f64, u32, f32),
    /// An axis-aligned rectangle: top-left, [w, h], °C.
    Rect([f64; 2], [f64; 2], f32),
}

impl Distractor {
    /// Its bounding box.
    fn bbox(&self) -> Bbox {
        match *self {
            Distractor::Disc(o, r, _) | Distractor::Star(o, r, _, _, _) => {
                [o[0] - r, o[1] - r, o[0] + r, o[1] + r]
            }
            Distractor::Rect(o, s, _) => [o[0], o[1], o[0] + s[0], o[1] + s[1]],
        }
    }

    /// Its temperature at (x, y), or None outside it.
    fn at(&self, x: f64, y: f64) -> Option<f32> {
        match *self {
            Distractor::Disc(o, r, c) => ((x - o[0]).hypot(y - o[1]) <= r).then_some(c),
            Distractor::Star(o, ro, ri, k, c) => {
                let (dx, dy) = (x - o[0], y - o[1]);
                let a = dy.atan2(dx).rem_euclid(std::f64::consts::TAU);
                let sector = std::f64::consts::TAU / k.max(2) as f64;
                // The outline's radius at this bearing: linear from a tip
                // (outer) to a notch (inner).
                let f = ((a / sector).fract() - 0.5).abs() * 2.0;
                (dx.hypot(dy) <= ri + (ro - ri) * f).then_some(c)
            }
            Distractor::Rect(o, s, c) => {
                (x >= o[0] && x <= o[0] + s[0] && y >= o[1] && y <= o[1] + s[1]).then_some(c)
            }
        }
    }
}

/// One scene.
#[derive(Debug, Clone, PartialEq)]
pub struct DoorScene {
    /// Frame size, pixels.
    pub width: u32,
    /// See `width`.
    pub height: u32,
    /// The wall, °C.
    pub wall_c: f32,
    /// Door centre [x, y], pixels.
    pub center: [f64; 2],
    /// Door [width, height], pixels.
    pub size: [f64; 2],
    /// Door rotation, degrees (positive: clockwise on screen, y down).
    pub angle_deg: f64,
    /// Door temperature at its top edge, °C.
    pub top_c: f32,
    /// Door temperature at its bottom edge, °C.
    pub bottom_c: f32,
    /// Other warm objects.
    pub distractors: Vec<Distractor>,
    /// Optics blur, Gaussian σ in pixels (0: none).
    pub blur_px: f64,
    /// Sensor noise, Gaussian σ in kelvin (0: none).
    pub noise_k: f64,
    /// Noise seed.
    pub seed: u64,
}

impl DoorScene {
    /// The cluttered scene at any resolution: a 21 °C wall, an
    /// upright door 52 % of the frame high (aspect 1.92, the 130 × 250 px
    /// door of a 640 × 480 frame), 112 °C at the top and 52 °C at the
    /// bottom, a wobbly warm blob, a star, a disc and a small lamp, blur
    /// σ = 1 px per 480 rows (at most 2), 0.35 K of noise.
    pub fn cluttered(width: u32, height: u32) -> DoorScene {
        let (w, h) = (width as f64, height as f64);
        let s = h / 480.0;
        DoorScene {
            width,
            height,
            wall_c: 21.0,
            center: [0.42 * w, 0.5 * h],
            size: [0.52 * h / 1.92, 0.52 * h],
            angle_deg: 0.0,
            top_c: 112.0,
            bottom_c: 52.0,
            distractors: vec![
                Distractor::Star([0.8 * w, 0.3 * h], 40.0 * s, 34.0 * s, 9, 45.0),
                Distractor::Star([0.82 * w, 0.75 * h], 30.0 * s, 14.0 * s, 5, 60.0),
                Distractor::Disc([0.12 * w, 0.2 * h], 18.0 * s, 50.0),
                Distractor::Rect([0.1 * w, 0.8 * h], [12.0, 16.0], 70.0),
            ],
            blur_px: s.min(2.0),
            noise_k: 0.35,
            seed: 3,
        }
    }

    /// The door's corners, clockwise on screen from the top left.
    pub fn corners(&self) -> [[f64; 2]; 4] {
        let (s, c) = self.angle_deg.to_radians().sin_cos();
        let [hw, hh] = [self.size[0] / 2.0, self.size[1] / 2.0];
        [[-hw, -hh], [hw, -hh], [hw, hh], [-hw, hh]].map(|[u, v]| {
            [
                self.center[0] + u * c - v * s,
                self.center[1] + u * s + v * c,
            ]
        })
    }

    /// The door's temperature at (x, y), or None outside it.
    fn door_at(&self, x: f64, y: f64) -> Option<f32> {
        let (s, c) = self.angle_deg.to_radians().sin_cos();
        let (dx, dy) = (x - self.center[0], y - self.center[1]);
        let (u, v) = (dx * c + dy * s, -dx * s + dy * c);
        let [hw, hh] = [self.size[0] / 2.0, self.size[1] / 2.0];
        (u.abs() <= hw && v.abs() <= hh).then(|| {
            let f = ((v + hh) / self.size[1]) as f32;
            self.top_c + (self.bottom_c - self.top_c) * f
        })
    }

    /// Renders the scene.
    pub fn render(&self) -> ThermalFrame {
        let (w, h) = (self.width as usize, self.height as usize);
        let mut t = vec![self.wall_c; w * h];
        let corners = self.corners();
        let door_box = bbox(corners.iter().copied());
        self.paint(&mut t, door_box, |x, y| self.door_at(x, y));
        for d in &self.distractors {
            self.paint(&mut t, d.bbox(), |x, y| d.at(x, y));
        }
        if self.blur_px > 0.05 {
            let mut region = door_box;
            for d in &self.distractors {
                let b = d.bbox();
                region = [
                    region[0].min(b[0]),
                    region[1].min(b[1]),
                    region[2].max(b[2]),
                    region[3].max(b[3]),
                ];
            }
            blur(&mut t, w, h, self.blur_px, region);
        }
        let mut rng = fastrand::Rng::with_seed(self.seed);
        let ck: Vec<u16> = t
            .iter()
            .map(|&c| {
                let n = if self.noise_k > 0.0 {
                    super::sensors::gauss(&mut rng) * self.noise_k
                } else {
                    0.0
                };
                (((c as f64 + 273.15 + n) * 100.0).round()).clamp(0.0, 65535.0) as u16
            })
            .collect();
        ThermalFrame::from_centikelvin(self.width, self.height, &ck)
    }

    /// Paints `f` (a temperature inside the shape) over the box, with
    /// 4 × 4 supersampled coverage.
    fn paint(&self, t: &mut [f32], b: Bbox, f: impl Fn(f64, f64) -> Option<f32>) {
        let (w, h) = (self.width as i64, self.height as i64);
        let x0 = (b[0].floor() as i64 - 1).clamp(0, w);
        let x1 = (b[2].ceil() as i64 + 2).clamp(0, w);
        let y0 = (b[1].floor() as i64 - 1).clamp(0, h);
        let y1 = (b[3].ceil() as i64 + 2).clamp(0, h);
        for y in y0..y1 {
            for x in x0..x1 {
                let (mut sum, mut hits) = (0.0f32, 0u32);
                for sy in 0..4 {
                    for sx in 0..4 {
                        let (px, py) = (
                            x as f64 - 0.375 + 0.25 * sx as f64,
                            y as f64 - 0.375 + 0.25 * sy as f64,
                        );
                        if let Some(c) = f(px, py) {
                            sum += c;
                            hits += 1;
                        }
                    }
                }
                if hits > 0 {
                    let i = (y * w + x) as usize;
                    let cover = hits as f32 / 16.0;
                    t[i] = t[i] * (1.0 - cover) + (sum / hits as f32) * cover;
                }
            }
        }
    }
}

/// [x0, y0, x1, y1], pixels.
type Bbox = [f64; 4];

fn bbox(points: impl Iterator<Item = [f64; 2]>) -> Bbox {
    points.fold([f64::MAX, f64::MAX, f64::MIN, f64::MIN], |b, p| {
        [
            b[0].min(p[0]),
            b[1].min(p[1]),
            b[2].max(p[0]),
            b[3].max(p[1]),
        ]
    })
}

/// Separable Gaussian blur of `t` inside `region` grown by 4σ.
fn blur(t: &mut [f32], w: usize, h: usize, sigma: f64, region: Bbox) {
    let r = (3.0 * sigma).ceil() as i64;
    let k: Vec<f32> = (-r..=r)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp() as f32)
        .collect();
    let norm: f32 = k.iter().sum();
    let grow = r + 2;
    let clamp = |v: f64, hi: usize| (v as i64).clamp(0, hi as i64) as usize;
    let (x0, x1) = (
        clamp(region[0] - grow as f64, w),
        clamp(region[2] + grow as f64 + 1.0, w),
    );
    let (y0, y1) = (
        clamp(region[1] - grow as f64, h),
        clamp(region[3] + grow as f64 + 1.0, h),
    );
    // One pass along a line of `len` samples: `line` holds it, `i` in
    // `from..to` are written back through `put`.
    let pass = |line: &[f32], from: usize, to: usize, put: &mut dyn FnMut(usize, f32)| {
        let len = line.len() as i64;
        for i in from..to {
            let s: f32 = k
                .iter()
                .enumerate()
                .map(|(j, kv)| kv * line[(i as i64 + j as i64 - r).clamp(0, len - 1) as usize])
                .sum();
            put(i, s / norm);
        }
    };
    let mut line = Vec::new();
    for y in y0..y1 {
        line.clear();
        line.extend_from_slice(&t[y * w..(y + 1) * w]);
        pass(&line, x0, x1, &mut |x, v| t[y * w + x] = v);
    }
    for x in x0..x1 {
        line.clear();
        line.extend((0..h).map(|y| t[y * w + x]));
        pass(&line, y0, y1, &mut |y, v| t[y * w + x] = v);
    }
}
