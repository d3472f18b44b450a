//! Flashover indicators in the thermal image (deliverable 3.3.1 and
//! 3.3.2): rectangular objects (doors) and the vertical temperature
//! gradient on them.
//!
//! Object detection follows Fig. 4: temperature threshold → contours →
//! polygon approximation → keep convex four-corner polygons with
//! near-right angles, a minimum area and a plausible aspect ratio. The
//! gradient samples n values T_0..T_n along the rectangle's vertical centre
//! line, top to bottom, and computes T′; the deliverable detects a gradient
//! when every T′[i] ≤ 0. We go beyond it in two stated ways: T′[i] may be
//! up to `noise_tolerance_c` above 0 (sensor noise), and the whole profile
//! must drop by at least `min_drop_c` (a uniformly warm plate has every
//! T′ = 0 and is no gradient). The polygon approximation is anchored on a
//! far-apart pair of contour points and its corners are refined by line
//! fits (`super::polygon`), so a door is found wherever the contour's
//! tracing starts and its corners sit where its edges meet. Then, beyond
//! Fig. 4, each side is moved to where the temperature crosses half-way
//! between the wall and the door ([`half_contrast_edges`]): a threshold
//! contour lies where the blurred edge crosses the *threshold*, which on a
//! hot door is far out on its skirt (2–3 px at σ = 2 px).

use imageproc::point::Point;

use super::polygon::{approximate_closed, refine_quad};
use thermal::ThermalFrame;

use super::contours::BorderFollower;

/// Detection settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DoorConfig {
    /// Pixels at or above this temperature form objects.
    pub threshold_c: f32,
    /// Smallest rectangle area, pixels.
    pub min_area_px: f64,
    /// Corners must be within this many degrees of 90°.
    pub angle_tolerance_deg: f64,
    /// Height / width of a door-like rectangle.
    pub min_aspect: f64,
    /// See `min_aspect`.
    pub max_aspect: f64,
    /// A side may bow (sag between its middle and its ends) at most this
    /// many pixels plus `max_bow_frac` of its length. Beyond Fig. 4: a
    /// door is planar, so a camera images its sides as straight lines; the
    /// side of a cylinder or a blob is an arc, which a 2 %-of-perimeter
    /// polygon approximation alone lets through.
    pub max_bow_px: f64,
    /// See `max_bow_px`.
    pub max_bow_frac: f64,
    /// Samples along the centre line.
    pub samples: usize,
    /// T′[i] may exceed 0 by this much.
    pub noise_tolerance_c: f32,
    /// The profile must fall by at least this much, top to bottom.
    pub min_drop_c: f32,
}

impl Default for DoorConfig {
    fn default() -> Self {
        DoorConfig {
            threshold_c: 30.0,
            min_area_px: 400.0,
            angle_tolerance_deg: 15.0,
            min_aspect: 1.2,
            max_aspect: 4.0,
            max_bow_px: 1.2,
            max_bow_frac: 0.003,
            samples: 8,
            noise_tolerance_c: 0.5,
            min_drop_c: 2.0,
        }
    }
}

/// A detected rectangle and its gradient test.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct DoorRect {
    /// Corners [x, y], clockwise from the top left.
    pub corners: [[f64; 2]; 4],
    /// Temperatures along the vertical centre line, top to bottom, °C.
    pub profile_c: Vec<f32>,
    /// Hotter at the top: every T′ ≤ tolerance and a total drop.
    pub gradient: bool,
}

impl DoorRect {
    /// The hottest sample of the profile, °C.
    pub fn hottest_c(&self) -> f32 {
        self.profile_c.iter().copied().fold(f32::MIN, f32::max)
    }
}

/// Corner angle in degrees at `b` between `a` and `c`.
fn angle(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> f64 {
    let (u, v) = ([a[0] - b[0], a[1] - b[1]], [c[0] - b[0], c[1] - b[1]]);
    let d = (u[0] * v[0] + u[1] * v[1]) / ((u[0].hypot(u[1]) * v[0].hypot(v[1])).max(1e-9));
    d.clamp(-1.0, 1.0).acos().to_degrees()
}

/// Orders four corners clockwise (in image coordinates, y down) starting
/// at the top left.
fn order(mut p: [[f64; 2]; 4]) -> [[f64; 2]; 4] {
    let (cx, cy) = (
        p.iter().map(|q| q[0]).sum::<f64>() / 4.0,
        p.iter().map(|q| q[1]).sum::<f64>() / 4.0,
    );
    // atan2 with y down: increasing angle is clockwise on screen.
    p.sort_by(|a, b| {
        (a[1] - cy)
            .atan2(a[0] - cx)
            .total_cmp(&(b[1] - cy).atan2(b[0] - cx))
    });
    let tl = (0..4)
        .min_by(|&i, &j| (p[i][0] + p[i][1]).total_cmp(&(p[j][0] + p[j][1])))
        .unwrap_or(0);
    [p[tl], p[(tl + 1) % 4], p[(tl + 2) % 4], p[(tl + 3) % 4]]
}

/// Samples the temperature profile down the rectangle's centre line.
pub fn profile(frame: &ThermalFrame, c: &[[f64; 2]; 4], n: usize) -> Vec<f32> {
    let top = [(c[0][0] + c[1][0]) / 2.0, (c[0][1] + c[1][1]) / 2.0];
    let bottom = [(c[3][0] + c[2][0]) / 2.0, (c[3][1] + c[2][1]) / 2.0];
    let n = n.max(2);
    (0..n)
        .filter_map(|i| {
            // Inset 10 % from the edges: the border pixels mix with the wall.
            let f = 0.1 + 0.8 * i as f64 / (n - 1) as f64;
            let (x, y) = (
                top[0] + (bottom[0] - top[0]) * f,
                top[1] + (bottom[1] - top[1]) * f,
            );
            frame.celsius(x.round().max(0.0) as u32, y.round().max(0.0) as u32)
        })
        .collect()
}

/// The gradient test on a profile (top to bottom).
pub fn has_gradient(p: &[f32], cfg: &DoorConfig) -> bool {
    p.len() >= 2
        && p.windows(2).all(|w| w[1] - w[0] <= cfg.noise_tolerance_c)
        && p[0] - p[p.len() - 1] >= cfg.min_drop_c
}

/// Bilinear temperature at (x, y) in kelvin; None off the frame.
fn kelvin_at(frame: &ThermalFrame, x: f64, y: f64) -> Option<f32> {
    let (w, h) = (frame.width as usize, frame.height as usize);
    if !(x >= 0.0 && y >= 0.0 && x <= (w - 1) as f64 && y <= (h - 1) as f64) {
        return None;
    }
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
    let k = |xx: usize, yy: usize| frame.kelvin[yy * w + xx];
    let top = k(x0, y0) + (k(x1, y0) - k(x0, y0)) * fx;
    let bottom = k(x0, y1) + (k(x1, y1) - k(x0, y1)) * fx;
    Some(top + (bottom - top) * fy)
}

/// How far each side's normal is sampled on either side of it, pixels.
const EDGE_REACH_PX: f64 = 6.0;
/// Sample step along the normal, pixels.
const EDGE_STEP_PX: f64 = 0.25;
/// Positions sampled along each side.
const EDGE_SAMPLES: usize = 9;

/// Moves each side of the quadrilateral `q` (in contour order) to where
/// the temperature along its normal crosses half-way between the inside
/// (the door) and the outside (the wall), the median over positions along
/// the middle of the side, and re-intersects the sides. A side whose
/// profile shows no clear edge (off the frame, too little contrast) stays.
pub fn half_contrast_edges(frame: &ThermalFrame, q: [[f64; 2]; 4]) -> [[f64; 2]; 4] {
    let c = [
        q.iter().map(|p| p[0]).sum::<f64>() / 4.0,
        q.iter().map(|p| p[1]).sum::<f64>() / 4.0,
    ];
    // Side i: from corner i to i + 1, its unit direction and its outward
    // normal (away from the centroid).
    let side = |i: usize| {
        let (a, b) = (q[i], q[(i + 1) % 4]);
        let len = (b[0] - a[0]).hypot(b[1] - a[1]).max(1e-9);
        let u = [(b[0] - a[0]) / len, (b[1] - a[1]) / len];
        let mut n = [u[1], -u[0]];
        let mid = [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0];
        if (mid[0] - c[0]) * n[0] + (mid[1] - c[1]) * n[1] < 0.0 {
            n = [-n[0], -n[1]];
        }
        (a, b, u, n)
    };
    let shift: [f64; 4] = std::array::from_fn(|i| {
        let (a, b, _, n) = side(i);
        // Not further inside than a quarter of the door's other extent.
        let other = (q[(i + 2) % 4][0] - a[0]) * n[0] + (q[(i + 2) % 4][1] - a[1]) * n[1];
        let reach = EDGE_REACH_PX.min(other.abs() / 4.0);
        let mut found = [0.0f64; EDGE_SAMPLES];
        let mut count = 0;
        let crossings = (0..EDGE_SAMPLES).filter_map(|k| {
            let f = 0.15 + 0.7 * k as f64 / (EDGE_SAMPLES - 1) as f64;
            let p = [a[0] + (b[0] - a[0]) * f, a[1] + (b[1] - a[1]) * f];
            let at = |d: f64| kelvin_at(frame, p[0] + n[0] * d, p[1] + n[1] * d);
            let (inside, outside) = (at(-reach)?, at(reach)?);
            if (inside - outside).abs() < 2.0 {
                return None;
            }
            let half = (inside + outside) / 2.0;
            let steps = (2.0 * reach / EDGE_STEP_PX) as usize;
            let mut prev = (-reach, inside);
            for s in 1..=steps {
                let d = -reach + s as f64 * EDGE_STEP_PX;
                let t = at(d)?;
                if (prev.1 - half) * (t - half) <= 0.0 && prev.1 != t {
                    let frac = ((half - prev.1) / (t - prev.1)) as f64;
                    return Some(prev.0 + frac * EDGE_STEP_PX);
                }
                prev = (d, t);
            }
            None
        });
        for d in crossings {
            found[count] = d;
            count += 1;
        }
        if count < EDGE_SAMPLES / 2 {
            return 0.0;
        }
        let found = &mut found[..count];
        found.sort_by(f64::total_cmp);
        found[count / 2]
    });
    // Side i, shifted along its normal, meets side i − 1 at corner i.
    let line = |i: usize| {
        let (a, _, u, n) = side(i);
        ([a[0] + n[0] * shift[i], a[1] + n[1] * shift[i]], u)
    };
    std::array::from_fn(|i| {
        let ((p, u), (r, w)) = (line((i + 3) % 4), line(i));
        let det = u[0] * w[1] - u[1] * w[0];
        if det.abs() < 0.3 {
            return q[i];
        }
        let t = ((r[0] - p[0]) * w[1] - (r[1] - p[1]) * w[0]) / det;
        [p[0] + t * u[0], p[1] + t * u[1]]
    })
}

/// Pixel rectangle `[x0, y0, x1, y1)` of the frame.
type Region = [usize; 4];

/// The hot-pixel mask (1 at or above `t` kelvin) and the regions that hold
/// every connected hot area, each grown by one pixel (clamped to the frame)
/// so that contour tracing inside a region sees what it would see in the
/// whole frame.
///
/// This goes beyond Fig. 4 for speed only: instead of tracing contours over
/// the whole 640×480 frame (OpenCV's findContours, or imageproc's, scans
/// and copies every pixel), a cheap X–Y cut splits the mask at empty rows
/// and then at empty columns, and the tracer runs on those crops. 8-connected
/// contours cannot cross an empty row or column, so the result is the same.
fn hot_regions(frame: &ThermalFrame, t: f32, mask: &mut Vec<u8>, out: &mut Vec<Region>) {
    let (w, h) = (frame.width as usize, frame.height as usize);
    // 0 or 255, as the contour tracer's input; OR-folds (no early exit) so
    // the scans vectorise.
    let any = |s: &[u8]| s.iter().fold(0u8, |a, &m| a | m) != 0;
    mask.clear();
    mask.extend(frame.kelvin.iter().map(|&k| if k >= t { 255u8 } else { 0 }));
    out.clear();
    let mut cols = vec![0u8; w];
    let mut y = 0;
    while y < h {
        if !any(&mask[y * w..(y + 1) * w]) {
            y += 1;
            continue;
        }
        let y0 = y;
        while y < h && any(&mask[y * w..(y + 1) * w]) {
            y += 1;
        }
        // Band y0..y: which columns hold a hot pixel.
        cols.iter_mut().for_each(|c| *c = 0);
        for row in mask[y0 * w..y * w].chunks_exact(w) {
            cols.iter_mut().zip(row).for_each(|(c, &m)| *c |= m);
        }
        let mut x = 0;
        while x < w {
            if cols[x] == 0 {
                x += 1;
                continue;
            }
            let x0 = x;
            while x < w && cols[x] != 0 {
                x += 1;
            }
            // Tighten the rows to those hot within these columns.
            let hot = |r: usize| any(&mask[r * w + x0..r * w + x]);
            let (mut r0, mut r1) = (y0, y);
            while r0 < r1 && !hot(r0) {
                r0 += 1;
            }
            while r1 > r0 && !hot(r1 - 1) {
                r1 -= 1;
            }
            out.push([
                x0.saturating_sub(1),
                r0.saturating_sub(1),
                (x + 1).min(w),
                (r1 + 1).min(h),
            ]);
        }
    }
}

/// Finds door-like rectangles in a radiometric frame.
pub fn detect(frame: &ThermalFrame, cfg: &DoorConfig) -> Vec<DoorRect> {
    let (mut mask, mut regions) = (Vec::new(), Vec::new());
    hot_regions(frame, cfg.threshold_c + 273.15, &mut mask, &mut regions);
    let w = frame.width as usize;
    let (mut follower, mut contours, mut crop) =
        (BorderFollower::default(), Vec::new(), Vec::new());
    for &[x0, y0, x1, y1] in &regions {
        crop.clear();
        for r in y0..y1 {
            crop.extend_from_slice(&mask[r * w + x0..r * w + x1]);
        }
        follower.outer_borders(
            &crop,
            x1 - x0,
            y1 - y0,
            (x0 as i32, y0 as i32),
            &mut contours,
        );
    }
    rectangles(frame, cfg, &contours)
}

/// The door-like rectangles among traced contours (frame coordinates),
/// for callers that trace the contours themselves.
pub fn rectangles(
    frame: &ThermalFrame,
    cfg: &DoorConfig,
    contours: &[Vec<Point<i32>>],
) -> Vec<DoorRect> {
    let mut out = Vec::new();
    let (mut stack, mut vertices) = (Vec::new(), Vec::new());
    for points in contours {
        if points.len() < 8 {
            continue;
        }
        // Closed: the last point joins the first.
        let perimeter: f64 = points
            .iter()
            .zip(points.iter().cycle().skip(1))
            .map(|(a, b)| ((b.x - a.x) as f64).hypot((b.y - a.y) as f64))
            .sum();
        approximate_closed(points, 0.02 * perimeter, &mut stack, &mut vertices);
        let [a, b, c, d] = vertices[..] else {
            continue;
        };
        let quad = refine_quad(points, [a, b, c, d]);
        let straight = (0..4).all(|i| {
            let (p, r) = (quad.corners[i], quad.corners[(i + 1) % 4]);
            let len = (r[0] - p[0]).hypot(r[1] - p[1]);
            quad.bow_px[i] <= cfg.max_bow_px + cfg.max_bow_frac * len
        });
        if !straight {
            continue;
        }
        let q = order(half_contrast_edges(frame, quad.corners));
        let right = (0..4).all(|i| {
            (angle(q[(i + 3) % 4], q[i], q[(i + 1) % 4]) - 90.0).abs() <= cfg.angle_tolerance_deg
        });
        let (w, h) = (
            ((q[1][0] - q[0][0]).hypot(q[1][1] - q[0][1])
                + (q[2][0] - q[3][0]).hypot(q[2][1] - q[3][1]))
                / 2.0,
            ((q[3][0] - q[0][0]).hypot(q[3][1] - q[0][1])
                + (q[2][0] - q[1][0]).hypot(q[2][1] - q[1][1]))
                / 2.0,
        );
        let aspect = h / w.max(1e-9);
        if !right || w * h < cfg.min_area_px || aspect < cfg.min_aspect || aspect > cfg.max_aspect {
            continue;
        }
        let profile_c = profile(frame, &q, cfg.samples);
        let gradient = has_gradient(&profile_c, cfg);
        out.push(DoorRect {
            corners: q,
            profile_c,
            gradient,
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{GrayImage, Luma};
    use imageproc::contours::{BorderType, find_contours};

    /// A 20 °C frame with painted regions.
    fn frame(paint: impl Fn(u32, u32) -> Option<f32>) -> ThermalFrame {
        let (w, h) = (320u32, 240u32);
        let ck: Vec<u16> = (0..w * h)
            .map(|i| {
                let c = paint(i % w, i / w).unwrap_or(20.0);
                ((c + 273.15) * 100.0).round() as u16
            })
            .collect();
        ThermalFrame::from_centikelvin(w, h, &ck)
    }

    fn door(x: u32, y: u32, top: f32, bottom: f32) -> Option<f32> {
        ((100..160).contains(&x) && (40..200).contains(&y))
            .then(|| top + (bottom - top) * (y - 40) as f32 / 160.0)
    }

    #[test]
    fn verdicts_on_synthetic_frames() {
        let cfg = DoorConfig::default();
        // A door hot at the top, and a warm round blob beside it.
        let f = frame(|x, y| {
            door(x, y, 300.0, 80.0).or_else(|| {
                let (dx, dy) = (x as f32 - 250.0, y as f32 - 120.0);
                (dx * dx + dy * dy < 900.0).then_some(60.0)
            })
        });
        let r = detect(&f, &cfg);
        assert_eq!(r.len(), 1, "the blob is not a rectangle: {r:?}");
        assert!(r[0].gradient, "{:?}", r[0].profile_c);
        let c = r[0].corners;
        assert!(
            c[0][0] < c[1][0] && c[0][1] < c[3][1],
            "clockwise from the top left: {c:?}"
        );
        assert!(
            (c[0][0] - 100.0).abs() <= 2.0 && (c[0][1] - 40.0).abs() <= 2.0,
            "{c:?}"
        );
        assert_eq!(r[0].profile_c.len(), 8);
        // Hot at the bottom: a rectangle, no gradient.
        let r = detect(&frame(|x, y| door(x, y, 80.0, 300.0)), &cfg);
        assert_eq!(r.len(), 1);
        assert!(!r[0].gradient);
        // Uniformly warm: no gradient either.
        let r = detect(&frame(|x, y| door(x, y, 90.0, 90.0)), &cfg);
        assert!(!r[0].gradient);
        // No door.
        assert!(detect(&frame(|_, _| None), &cfg).is_empty());
    }

    #[test]
    fn cropping_finds_what_the_whole_frame_finds() {
        // Rectangles and blobs at random places, touching the borders too.
        let mut rng = fastrand::Rng::with_seed(7);
        let cfg = DoorConfig {
            min_area_px: 50.0,
            ..DoorConfig::default()
        };
        let mut found = 0;
        for _ in 0..40 {
            let shapes: Vec<[i64; 5]> = (0..rng.usize(1..6))
                .map(|_| {
                    [
                        rng.i64(-20..320),
                        rng.i64(-20..240),
                        rng.i64(5..60),
                        rng.i64(10..120),
                        rng.i64(0..2),
                    ]
                })
                .collect();
            let f = frame(|x, y| {
                let (x, y) = (x as i64, y as i64);
                shapes.iter().find_map(|&[x0, y0, sw, sh, round]| {
                    let inside = if round == 1 {
                        let (dx, dy) = (x - x0 - sw / 2, y - y0 - sh / 2);
                        dx * dx * sh * sh + dy * dy * sw * sw <= sw * sw * sh * sh / 4
                    } else {
                        (x0..x0 + sw).contains(&x) && (y0..y0 + sh).contains(&y)
                    };
                    inside.then(|| 200.0 - (y - y0) as f32)
                })
            });
            let t = cfg.threshold_c + 273.15;
            let mask = GrayImage::from_fn(f.width, f.height, |x, y| {
                Luma([if f.kelvin[(y * f.width + x) as usize] >= t {
                    255
                } else {
                    0
                }])
            });
            let outer: Vec<Vec<Point<i32>>> = find_contours::<i32>(&mask)
                .into_iter()
                .filter(|c| c.border_type == BorderType::Outer)
                .map(|c| c.points)
                .collect();
            let whole = rectangles(&f, &cfg, &outer);
            let mut cropped = detect(&f, &cfg);
            let key = |r: &DoorRect| (r.corners[0][1] as i64, r.corners[0][0] as i64);
            let mut whole = whole;
            whole.sort_by_key(key);
            cropped.sort_by_key(key);
            assert_eq!(cropped, whole);
            found += whole.len();
        }
        assert!(found > 20, "the test must see rectangles: {found}");
    }
}
