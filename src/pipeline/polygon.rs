//! Polygons from closed pixel contours, for the rectangle test of
//! flashover detection (deliverable 3.3.1, Fig. 4: contours → polygon
//! approximation → four corners).
//!
//! Douglas–Peucker on a *closed* curve needs two anchors. Anchoring at the
//! contour's first pixel (imageproc's `approximate_polygon_dp`) ties the
//! result to where tracing started: on a door rotated by 0–2° or with
//! rounded (blurred) corners, the first pixel lies on the top edge, the
//! anchor becomes a fifth vertex in the middle of it, and the door is no
//! longer a quadrilateral. Like OpenCV's `approxPolyDP`, we anchor on a
//! far-apart pair instead, found by three rounds of "farthest point from
//! the last one" from the contour's top-left pixel, every tie broken by
//! position, so the polygon depends on the contour's points and order only,
//! never on its start.
//!
//! Beyond Fig. 4 (for corner accuracy): the DP vertices of a blurred
//! rectangle sit on its rounded corners, several pixels inside the true
//! corners. [`refine_quad`] fits a line to the middle of each side's
//! contour points (total least squares) and intersects neighbouring
//! sides, which puts the corners where the straight edges meet.

use imageproc::point::Point;

/// Squared distance between two contour points.
fn d2(a: Point<i32>, b: Point<i32>) -> i64 {
    let (dx, dy) = ((a.x - b.x) as i64, (a.y - b.y) as i64);
    dx * dx + dy * dy
}

/// Position order for ties: top first, then left.
fn key(p: Point<i32>) -> (i32, i32) {
    (p.y, p.x)
}

/// The index of the point farthest from `from`; ties go to the top-left.
fn farthest(points: &[Point<i32>], from: Point<i32>) -> usize {
    let mut best = 0;
    for (i, &p) in points.iter().enumerate() {
        let (d, bd) = (d2(p, from), d2(points[best], from));
        if d > bd || (d == bd && key(p) < key(points[best])) {
            best = i;
        }
    }
    best
}

/// Douglas–Peucker over the closed contour `points`: the indices of the
/// kept vertices, in contour order, starting at the first anchor.
/// `stack` is scratch space (reused across calls).
pub fn approximate_closed(
    points: &[Point<i32>],
    epsilon: f64,
    stack: &mut Vec<(usize, usize)>,
    out: &mut Vec<usize>,
) {
    out.clear();
    let n = points.len();
    if n < 3 {
        out.extend(0..n);
        return;
    }
    let mut a = (0..n).min_by_key(|&i| key(points[i])).unwrap_or(0);
    let mut b = farthest(points, points[a]);
    for _ in 0..2 {
        let c = farthest(points, points[b]);
        a = b;
        b = c;
    }
    if a == b {
        out.push(a);
        return;
    }
    // Arcs in unrolled index space: a..b and b..a + n.
    let (a, b) = if a < b { (a, b) } else { (b, a) };
    let eps2 = epsilon * epsilon;
    let at = |i: usize| points[i % n];
    for (s, e) in [(a, b), (b, a + n)] {
        out.push(s % n);
        let first = out.len();
        stack.clear();
        stack.push((s, e));
        while let Some((s, e)) = stack.pop() {
            let (p, q) = (at(s), at(e));
            let (dx, dy) = ((q.x - p.x) as f64, (q.y - p.y) as f64);
            let len2 = dx * dx + dy * dy;
            let mut best: Option<(usize, f64)> = None;
            for k in s + 1..e {
                let r = at(k);
                let (rx, ry) = ((r.x - p.x) as f64, (r.y - p.y) as f64);
                // Squared distance to the segment's line (to p if p == q).
                let d = if len2 > 0.0 {
                    let c = dx * ry - dy * rx;
                    c * c / len2
                } else {
                    rx * rx + ry * ry
                };
                let better =
                    best.is_none_or(|(bk, bd)| d > bd || (d == bd && key(r) < key(at(bk))));
                if better {
                    best = Some((k, d));
                }
            }
            if let Some((k, d)) = best
                && d > eps2
            {
                // Right half first on the stack: left is popped first, but
                // the vertices are sorted below anyway.
                stack.push((k, e));
                stack.push((s, k));
                out.push(k % n);
            }
        }
        let arc = &mut out[first..];
        arc.sort_unstable_by_key(|&k| (k + n - s % n) % n);
    }
}

/// A side's fitted line: a point on it, its unit direction, its bow (px).
type SideFit = ([f64; 2], [f64; 2], f64);

/// A quadrilateral refined from a contour.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quad {
    /// Corners, in contour order.
    pub corners: [[f64; 2]; 4],
    /// Per side (from corner i to i + 1): how far it bows, pixels — the
    /// quadratic term of its contour points' distances from the fitted
    /// line, along the side (least squares over its middle), which is the
    /// sag between the side's middle and its ends. Pixel steps and noise
    /// average out; an arc does not (0 for a side too short to fit).
    pub bow_px: [f64; 4],
}

/// Refines the four corners of a quadrilateral found on `points` (its
/// vertex indices `v`, in contour order): each side's line is fitted to
/// its middle 70 % of contour points, and each corner is where
/// neighbouring sides' lines meet. A side with too few points, or
/// neighbours that are near parallel, keeps the DP vertex.
pub fn refine_quad(points: &[Point<i32>], v: [usize; 4]) -> Quad {
    let n = points.len();
    let line = |from: usize, to: usize| -> Option<SideFit> {
        let len = (to + n - from) % n;
        let trim = len * 15 / 100;
        let (s, e) = (from + trim.max(1), from + len - trim.max(1));
        if e <= s + 2 {
            return None;
        }
        let m = (e - s) as f64;
        let (mut sx, mut sy) = (0.0, 0.0);
        for k in s..e {
            let p = points[k % n];
            sx += p.x as f64;
            sy += p.y as f64;
        }
        let c = [sx / m, sy / m];
        let (mut xx, mut xy, mut yy) = (0.0, 0.0, 0.0);
        for k in s..e {
            let p = points[k % n];
            let (dx, dy) = (p.x as f64 - c[0], p.y as f64 - c[1]);
            xx += dx * dx;
            xy += dx * dy;
            yy += dy * dy;
        }
        // Principal direction of the 2×2 scatter matrix.
        let theta = 0.5 * (2.0 * xy).atan2(xx - yy);
        let u = [theta.cos(), theta.sin()];
        // Distance r from the line against τ², τ ∈ [−1, 1] along it.
        let along = |p: Point<i32>| (p.x as f64 - c[0]) * u[0] + (p.y as f64 - c[1]) * u[1];
        let half = (s..e)
            .map(|k| along(points[k % n]).abs())
            .fold(1e-9, f64::max);
        let tau2 = |p: Point<i32>| (along(p) / half).powi(2);
        let mean_t2 = (s..e).map(|k| tau2(points[k % n])).sum::<f64>() / m;
        let (mut num, mut den) = (0.0, 0.0);
        for k in s..e {
            let p = points[k % n];
            let r = (p.x as f64 - c[0]) * u[1] - (p.y as f64 - c[1]) * u[0];
            let t = tau2(p) - mean_t2;
            num += r * t;
            den += t * t;
        }
        let bow = if den > 0.0 { (num / den).abs() } else { 0.0 };
        Some((c, u, bow))
    };
    let sides: [Option<SideFit>; 4] = std::array::from_fn(|i| line(v[i], v[(i + 1) % 4]));
    let bow_px = sides.map(|s| s.map_or(0.0, |s| s.2));
    let corners = std::array::from_fn(|i| {
        let vertex = [points[v[i]].x as f64, points[v[i]].y as f64];
        // Corner i joins side i − 1 (ending at it) and side i (starting).
        let (Some((p, u, _)), Some((q, w, _))) = (sides[(i + 3) % 4], sides[i]) else {
            return vertex;
        };
        let det = u[0] * w[1] - u[1] * w[0];
        if det.abs() < 0.3 {
            return vertex;
        }
        let t = ((q[0] - p[0]) * w[1] - (q[1] - p[1]) * w[0]) / det;
        let x = [p[0] + t * u[0], p[1] + t * u[1]];
        // A fit gone astray (a ragged side) must not move a corner far.
        match (x[0] - vertex[0]).hypot(x[1] - vertex[1]) < 0.25 * side_len(points, v, i) {
            true => x,
            false => vertex,
        }
    });
    Quad { corners, bow_px }
}

/// The shorter of the two sides meeting at corner `i`, pixels.
fn side_len(points: &[Point<i32>], v: [usize; 4], i: usize) -> f64 {
    let d = |a: usize, b: usize| (d2(points[v[a]], points[v[b]]) as f64).sqrt();
    d((i + 3) % 4, i).min(d(i, (i + 1) % 4))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The border of an axis-aligned w × h block at (x0, y0), clockwise
    /// from `start` (an index into the traced order).
    fn block(x0: i32, y0: i32, w: i32, h: i32, start: usize) -> Vec<Point<i32>> {
        let mut v = Vec::new();
        for x in x0..x0 + w {
            v.push(Point::new(x, y0));
        }
        for y in y0 + 1..y0 + h {
            v.push(Point::new(x0 + w - 1, y));
        }
        for x in (x0..x0 + w - 1).rev() {
            v.push(Point::new(x, y0 + h - 1));
        }
        for y in (y0 + 1..y0 + h - 1).rev() {
            v.push(Point::new(x0, y));
        }
        let n = v.len();
        v.rotate_left(start % n);
        v
    }

    fn corners(points: &[Point<i32>], eps: f64) -> Vec<(i32, i32)> {
        let (mut stack, mut out) = (Vec::new(), Vec::new());
        approximate_closed(points, eps, &mut stack, &mut out);
        let mut c: Vec<(i32, i32)> = out.iter().map(|&i| (points[i].x, points[i].y)).collect();
        c.sort();
        c
    }

    #[test]
    fn a_rectangle_is_four_corners_wherever_tracing_starts() {
        let first = corners(&block(10, 20, 40, 90, 0), 2.0);
        assert_eq!(first, vec![(10, 20), (10, 109), (49, 20), (49, 109)]);
        let n = block(10, 20, 40, 90, 0).len();
        for start in 0..n {
            assert_eq!(
                corners(&block(10, 20, 40, 90, start), 2.0),
                first,
                "start {start}"
            );
        }
    }

    #[test]
    fn refined_corners_of_a_rounded_rectangle_are_where_the_sides_meet() {
        // Corners cut by 6 px diagonals (a blurred door's rounded corners).
        let pts: Vec<Point<i32>> = block(0, 0, 60, 120, 0)
            .into_iter()
            .filter(|p| {
                let (x, y) = (p.x.min(59 - p.x), p.y.min(119 - p.y));
                x + y >= 6
            })
            .collect();
        let (mut stack, mut out) = (Vec::new(), Vec::new());
        approximate_closed(&pts, 0.02 * 360.0, &mut stack, &mut out);
        assert_eq!(out.len(), 4, "{out:?}");
        let v = [out[0], out[1], out[2], out[3]];
        let r = refine_quad(&pts, v);
        assert!(r.bow_px.iter().all(|&b| b < 0.01), "straight sides: {r:?}");
        let mut q = r.corners;
        q.sort_by(|a, b| (a[0] + 1e3 * a[1]).total_cmp(&(b[0] + 1e3 * b[1])));
        let truth = [[0.0, 0.0], [59.0, 0.0], [0.0, 119.0], [59.0, 119.0]];
        for (c, t) in q.iter().zip(truth) {
            assert!((c[0] - t[0]).hypot(c[1] - t[1]) < 0.5, "{q:?}");
        }
    }
}
