//! Outer borders of a binary image by Suzuki–Abe border following — the
//! algorithm of OpenCV's findContours and of imageproc's `find_contours`,
//! followed step by step so that every outer border comes out with the same
//! points in the same order as imageproc's (a test holds the two equal).
//!
//! Why not call imageproc: door detection needs this on every thermal
//! frame, and imageproc copies each pixel through a bounds-checked generic
//! accessor, turns its direction ring with a `VecDeque`, and tracks border
//! parents we do not use; that made it 80 % of the detector's time. This
//! version labels a plain `i32` buffer, indexes directions by number and
//! keeps no hierarchy (hole borders are still followed, because their
//! labels decide where outer borders start).

use imageproc::point::Point;

/// The 8 neighbour offsets in imageproc's order: w, nw, n, ne, e, se, s, sw
/// (clockwise on screen, y down).
const DIRS: [(i32, i32); 8] = [
    (-1, 0),
    (-1, -1),
    (0, -1),
    (1, -1),
    (1, 0),
    (1, 1),
    (0, 1),
    (-1, 1),
];

/// Index of the offset `d` in [`DIRS`].
fn dir_index(d: (i32, i32)) -> usize {
    DIRS.iter().position(|&x| x == d).unwrap_or(0)
}

/// Reusable state: the label buffer.
#[derive(Debug, Default)]
pub struct BorderFollower {
    labels: Vec<i32>,
}

impl BorderFollower {
    /// The outer borders of the `w`×`h` image `mask` (non-zero is
    /// foreground), each as its points, offset by `origin`; appended to
    /// `out` in raster order of their starting pixels.
    pub fn outer_borders(
        &mut self,
        mask: &[u8],
        w: usize,
        h: usize,
        origin: (i32, i32),
        out: &mut Vec<Vec<Point<i32>>>,
    ) {
        if w == 0 || h == 0 || mask.len() < w * h {
            return;
        }
        self.labels.clear();
        self.labels
            .extend(mask[..w * h].iter().map(|&m| i32::from(m != 0)));
        let mut nbd = 1;
        for y in 0..h {
            for x in 0..w {
                let v = self.labels[y * w + x];
                if v == 0 {
                    continue;
                }
                let start = if v == 1 && x > 0 && self.labels[y * w + x - 1] == 0 {
                    Some(((-1, 0), true))
                } else if v > 0 && x + 1 < w && self.labels[y * w + x + 1] == 0 {
                    Some(((1, 0), false))
                } else {
                    None
                };
                if let Some((adj, outer)) = start {
                    nbd += 1;
                    let pts = self.follow(w, h, (x as i32, y as i32), adj, nbd);
                    if outer {
                        out.push(
                            pts.into_iter()
                                .map(|(px, py)| Point::new(px + origin.0, py + origin.1))
                                .collect(),
                        );
                    }
                }
            }
        }
    }

    /// Follows one border from `start`, whose background neighbour is at
    /// offset `adj`, labelling it `nbd` (imageproc's steps 3.1–3.5).
    fn follow(
        &mut self,
        w: usize,
        h: usize,
        start: (i32, i32),
        adj: (i32, i32),
        nbd: i32,
    ) -> Vec<(i32, i32)> {
        let at = |p: (i32, i32)| -> Option<usize> {
            (p.0 >= 0 && p.1 >= 0 && (p.0 as usize) < w && (p.1 as usize) < h)
                .then(|| p.1 as usize * w + p.0 as usize)
        };
        let labels = &mut self.labels;
        let set = |p: (i32, i32)| at(p).is_some_and(|i| labels[i] != 0);
        let step = |p: (i32, i32), k: usize| (p.0 + DIRS[k % 8].0, p.1 + DIRS[k % 8].1);
        let s = dir_index(adj);
        // Clockwise from the background neighbour: the first foreground one.
        let Some(pos1) = (0..8).map(|k| step(start, s + k)).find(|&p| set(p)) else {
            if let Some(i) = at(start) {
                labels[i] = -nbd;
            }
            return vec![start];
        };
        let mut points = Vec::new();
        let (mut pos2, mut pos3) = (pos1, start);
        loop {
            points.push(pos3);
            let s = dir_index((pos2.0 - pos3.0, pos2.1 - pos3.1));
            // Counter-clockwise from just before pos2; note whether the east
            // neighbour was passed (background) on the way.
            let mut right_edge = false;
            let mut pos4 = pos2;
            for k in (0..8).rev() {
                let d = (s + k) % 8;
                let p = step(pos3, d);
                let fg = at(p).is_some_and(|i| labels[i] != 0);
                if fg {
                    pos4 = p;
                    break;
                }
                if d == 4 {
                    right_edge = true;
                }
            }
            if let Some(i) = at(pos3) {
                if pos3.0 as usize + 1 == w || right_edge {
                    labels[i] = -nbd;
                } else if labels[i] == 1 {
                    labels[i] = nbd;
                }
            }
            if pos4 == start && pos3 == pos1 {
                break;
            }
            (pos2, pos3) = (pos3, pos4);
        }
        points
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::GrayImage;
    use imageproc::contours::{BorderType, find_contours};

    /// Random blobs, rings (holes), single pixels and shapes touching the
    /// image's edges: the same outer borders as imageproc, point for point.
    #[test]
    fn outer_borders_equal_imageprocs() {
        let mut rng = fastrand::Rng::with_seed(11);
        let mut f = BorderFollower::default();
        let mut total = 0;
        for _ in 0..200 {
            let (w, h) = (rng.usize(1..40), rng.usize(1..30));
            let mut m = vec![0u8; w * h];
            for _ in 0..rng.usize(0..6) {
                let (cx, cy, r) = (
                    rng.i32(-3..w as i32 + 3),
                    rng.i32(-3..h as i32 + 3),
                    rng.i32(0..9),
                );
                let hole = rng.i32(-4..r.max(1));
                for y in 0..h as i32 {
                    for x in 0..w as i32 {
                        let d = (x - cx).pow(2) + (y - cy).pow(2);
                        if d <= r * r && d > hole * hole.max(0) {
                            m[y as usize * w + x as usize] = 255;
                        }
                    }
                }
            }
            for _ in 0..rng.usize(0..4) {
                m[rng.usize(0..w * h)] = 255;
            }
            let img = GrayImage::from_raw(w as u32, h as u32, m.clone()).unwrap();
            let want: Vec<Vec<Point<i32>>> = find_contours::<i32>(&img)
                .into_iter()
                .filter(|c| c.border_type == BorderType::Outer)
                .map(|c| c.points)
                .collect();
            let mut got = Vec::new();
            f.outer_borders(&m, w, h, (0, 0), &mut got);
            assert_eq!(got, want, "{w}×{h}: {m:?}");
            total += want.len();
        }
        assert!(total > 300, "the test must see borders: {total}");
    }
}
