//! A submap: the grid map the paper's SLAM registers each fused scan
//! against (section II-A: "ICP registration between the fused scan
//! S_Fusion and a grid map"), kept in the submap's own frame so that the
//! pose graph can move it rigidly when a loop closes.
//!
//! Each cell that a scan point fell in keeps the mean of those points
//! (sub-cell accuracy for ICP), how many there were, which fusion cases
//! they came from, and from which of 8 viewing directions the cell has been
//! observed (the data-association rule of [`super::icp`]). Free space is not
//! ray-cast here: registration only needs surfaces, and the occupancy layer
//! with its free space belongs to the hazard map, which rebuilds it from
//! the scans and the graph's poses.
//!
//! After every insertion the cells are re-bucketed into a flat index
//! ([`BucketIndex`]): a dense array of buckets over the submap's extent,
//! each listing its cells' means. A nearest-neighbour query within the
//! bucket size then reads 3×3 buckets, with no hashing and no allocation.

use rustc_hash::FxHashMap;

use crate::pose::Pose;

use super::{PointKind, ScanPoint};

/// Viewing directions a cell distinguishes (45° sectors).
pub const VIEW_SECTORS: u32 = 8;

/// The sector (0..8) of a viewing direction given as the angle, in the
/// submap's frame, of the beam that hit the cell.
pub fn view_sector(beam_angle: f64) -> u8 {
    let a = beam_angle.rem_euclid(std::f64::consts::TAU);
    ((a / std::f64::consts::TAU * VIEW_SECTORS as f64) as u32 % VIEW_SECTORS) as u8
}

/// One observed surface cell.
#[derive(Debug, Clone, Copy, Default)]
struct Cell {
    sum_x: f64,
    sum_y: f64,
    hits: u32,
    /// Bit s: hit by a beam of sector s.
    views: u8,
    /// Hits by LiDAR (or fused) points; the rest were radar.
    lidar_hits: u32,
    /// Its surface normal when last computed ([`MapPoint::normal`]).
    normal: [f32; 2],
    /// Hit since the last rebuild (its key is in `Submap::touched`).
    fresh: bool,
    /// Its place in the index.
    slot: u32,
}

/// One cell as the matcher sees it: the mean of its points, submap frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapPoint {
    /// Mean position, submap frame, metres.
    pub x: f32,
    /// See `x`.
    pub y: f32,
    /// The viewing sectors it has been seen from (bit per sector).
    pub views: u8,
    /// Hits so far.
    pub hits: u32,
    /// Share of the hits that were LiDAR or fused points.
    pub lidar_share: f32,
    /// Unit normal of the surface through the cell and its neighbours
    /// within [`NORMAL_RADIUS_M`], or [0, 0] where they make no line (a
    /// corner, a post): lets a scan point that has no normal of its own (a
    /// sparse radar point) be matched point-to-line. Matched
    /// point-to-point against a wall's cells, such a point would pretend
    /// to know its position along the wall.
    pub normal: [f32; 2],
}

/// Cells within this of a cell make its surface, metres.
pub const NORMAL_RADIUS_M: f64 = 0.2;

/// Cells further than this from a surface's first fit are not part of
/// it, metres.
const SURFACE_THICKNESS_M: f64 = 0.03;

/// Sums over points' offsets from a reference: Σdx, Σdy, Σdx², Σdxdy,
/// Σdy² and the count.
#[derive(Debug, Clone, Copy, Default)]
pub struct Scatter {
    sx: f64,
    sy: f64,
    sxx: f64,
    sxy: f64,
    syy: f64,
    n: f64,
    points: usize,
}

impl Scatter {
    /// Adds an offset.
    #[inline]
    pub fn add(&mut self, dx: f64, dy: f64) {
        self.add_weighted(dx, dy, 1.0);
    }

    /// Adds an offset that counts `w` times.
    #[inline]
    pub fn add_weighted(&mut self, dx: f64, dy: f64, w: f64) {
        self.sx += w * dx;
        self.sy += w * dy;
        self.sxx += w * dx * dx;
        self.sxy += w * dx * dy;
        self.syy += w * dy * dy;
        self.n += w;
        self.points += 1;
    }

    /// Points added.
    pub fn count(&self) -> usize {
        self.points
    }

    /// The weighted mean offset.
    pub fn mean(&self) -> [f64; 2] {
        let k = self.n.max(f64::MIN_POSITIVE);
        [self.sx / k, self.sy / k]
    }

    /// The unit normal of the line the points make, if the smaller
    /// eigenvalue of their covariance is at most `flatness` times the
    /// larger one.
    pub fn line_normal(&self, flatness: f64) -> Option<[f64; 2]> {
        if self.points < 3 || self.n <= 0.0 {
            return None;
        }
        let k = self.n;
        let (mx, my) = (self.sx / k, self.sy / k);
        let (cxx, cxy, cyy) = (
            self.sxx / k - mx * mx,
            self.sxy / k - mx * my,
            self.syy / k - my * my,
        );
        // Eigen-decomposition of the 2×2 covariance.
        let tr = cxx + cyy;
        let det = cxx * cyy - cxy * cxy;
        let disc = (tr * tr / 4.0 - det).max(0.0).sqrt();
        let (l_small, l_big) = (tr / 2.0 - disc, tr / 2.0 + disc);
        if l_big <= 0.0 || l_small > flatness * l_big {
            return None;
        }
        // Eigenvector of l_small.
        let (nx, ny) = if cxy.abs() > 1e-12 {
            (l_small - cyy, cxy)
        } else if cxx < cyy {
            (1.0, 0.0)
        } else {
            (0.0, 1.0)
        };
        let norm = (nx * nx + ny * ny).sqrt();
        Some([nx / norm, ny / norm])
    }
}

/// Map points bucketed on a square grid of side `bucket_m`.
#[derive(Debug, Clone, Default)]
pub struct BucketIndex {
    bucket_m: f64,
    min: [i32; 2],
    size: [i32; 2],
    /// Bucket b's points are `points[start[b]..start[b + 1]]`.
    start: Vec<u32>,
    points: Vec<MapPoint>,
}

impl BucketIndex {
    /// Calls `f` for every point within the 3×3 buckets around `p`
    /// (submap frame): every point within `bucket_m` of `p`, and some more.
    #[inline]
    pub fn for_each_near(&self, p: [f64; 2], mut f: impl FnMut(&MapPoint)) {
        self.for_each_near_indexed(p, |_, m| f(m));
    }

    /// [`BucketIndex::for_each_near`], with each point's place in
    /// [`BucketIndex::points`].
    #[inline]
    pub fn for_each_near_indexed(&self, p: [f64; 2], mut f: impl FnMut(usize, &MapPoint)) {
        if self.points.is_empty() {
            return;
        }
        let bx = (p[0] / self.bucket_m).floor() as i64 - self.min[0] as i64;
        let by = (p[1] / self.bucket_m).floor() as i64 - self.min[1] as i64;
        let (w, h) = (self.size[0] as i64, self.size[1] as i64);
        for y in (by - 1).max(0)..=(by + 1).min(h - 1) {
            let row = y * w;
            let x0 = (bx - 1).max(0);
            let x1 = (bx + 1).min(w - 1);
            if x0 > x1 {
                continue;
            }
            let a = self.start[(row + x0) as usize] as usize;
            let b = self.start[(row + x1 + 1) as usize] as usize;
            for (i, m) in self.points[a..b].iter().enumerate() {
                f(a + i, m);
            }
        }
    }

    /// Every point, bucket by bucket.
    pub fn points(&self) -> &[MapPoint] {
        &self.points
    }

    /// The bucket side, metres.
    pub fn bucket_m(&self) -> f64 {
        self.bucket_m
    }
}

/// A submap: its origin in the map frame and its surface cells.
#[derive(Debug, Clone)]
pub struct Submap {
    /// Its origin in the map frame; the graph moves it.
    pub pose: Pose,
    cell_m: f64,
    cells: FxHashMap<(i32, i32), Cell>,
    /// Cells hit since the last rebuild.
    touched: Vec<(i32, i32)>,
    /// Scratch of the normal fit.
    near: Vec<[f64; 3]>,
    /// Per index point: its normal must be refitted.
    stale: Vec<bool>,
    index: BucketIndex,
    dirty: bool,
    /// Scans inserted.
    pub scans: usize,
    /// Metres the robot travelled while it was being built.
    pub travelled_m: f64,
    /// No more scans go in (loop closures may now be searched in it).
    pub finished: bool,
    /// Counter bumped on every change (stitching and caches compare it).
    pub version: u64,
    /// Its number in the order submaps were started: stays when older
    /// ones are trimmed (their place in [`super::Slam::submaps`] does not).
    pub id: u64,
}

impl Submap {
    /// An empty submap at `pose`, cells of `cell_m`, bucketed by `bucket_m`.
    pub fn new(pose: Pose, cell_m: f64, bucket_m: f64) -> Submap {
        Submap {
            pose,
            cell_m,
            cells: FxHashMap::default(),
            touched: Vec::new(),
            near: Vec::new(),
            stale: Vec::new(),
            index: BucketIndex {
                bucket_m,
                ..BucketIndex::default()
            },
            dirty: false,
            scans: 0,
            travelled_m: 0.0,
            finished: false,
            version: 0,
            id: 0,
        }
    }

    /// Inserts a scan taken at `robot` (map frame); the points are in the
    /// robot's frame.
    pub fn insert(&mut self, robot: &Pose, scan: &[ScanPoint]) {
        let local = robot.relative_to(&self.pose);
        let (s, c) = local.yaw.sin_cos();
        for p in scan {
            let (x, y) = (p.x as f64, p.y as f64);
            let lx = local.x + c * x - s * y;
            let ly = local.y + s * x + c * y;
            let key = (
                (lx / self.cell_m).floor() as i32,
                (ly / self.cell_m).floor() as i32,
            );
            let sector = view_sector((ly - local.y).atan2(lx - local.x));
            let cell = self.cells.entry(key).or_default();
            if !cell.fresh {
                cell.fresh = true;
                self.touched.push(key);
            }
            cell.sum_x += lx;
            cell.sum_y += ly;
            cell.hits += 1;
            cell.views |= 1 << sector;
            if p.kind != PointKind::Radar {
                cell.lidar_hits += 1;
            }
        }
        self.scans += 1;
        self.dirty = true;
        self.version += 1;
    }

    /// The bucket index, rebuilt if scans went in since the last call.
    pub fn index(&mut self) -> &BucketIndex {
        if self.dirty {
            self.rebuild();
        }
        &self.index
    }

    /// The bucket index as last built (call [`Submap::index`] after
    /// inserting).
    pub fn built_index(&self) -> &BucketIndex {
        &self.index
    }

    /// Bytes held (its cells, their index and scratch), for health.
    pub fn bytes(&self) -> usize {
        use std::mem::size_of;
        self.cells.capacity() * (size_of::<((i32, i32), Cell)>() + 1)
            + self.touched.capacity() * size_of::<(i32, i32)>()
            + self.near.capacity() * size_of::<[f64; 3]>()
            + self.stale.capacity()
            + self.index.start.capacity() * size_of::<u32>()
            + self.index.points.capacity() * size_of::<MapPoint>()
    }

    /// Surface cells so far.
    pub fn len(&self) -> usize {
        self.cells.len()
    }

    /// No surface yet.
    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// The cell side, metres.
    pub fn cell_m(&self) -> f64 {
        self.cell_m
    }

    fn rebuild(&mut self) {
        self.dirty = false;
        let idx = &mut self.index;
        let b = idx.bucket_m;
        let (mut lo, mut hi) = ([i32::MAX; 2], [i32::MIN; 2]);
        let bucket_of = |c: &Cell| {
            let n = c.hits as f64;
            [
                ((c.sum_x / n) / b).floor() as i32,
                ((c.sum_y / n) / b).floor() as i32,
            ]
        };
        for c in self.cells.values() {
            let k = bucket_of(c);
            for a in 0..2 {
                lo[a] = lo[a].min(k[a]);
                hi[a] = hi[a].max(k[a]);
            }
        }
        idx.points.clear();
        idx.start.clear();
        if self.cells.is_empty() {
            idx.size = [0, 0];
            return;
        }
        idx.min = lo;
        idx.size = [hi[0] - lo[0] + 1, hi[1] - lo[1] + 1];
        let n_buckets = idx.size[0] as usize * idx.size[1] as usize;
        // Counting sort: sizes, prefix sums, then placement.
        idx.start.resize(n_buckets + 1, 0);
        let flat = |k: [i32; 2]| ((k[1] - lo[1]) * (hi[0] - lo[0] + 1) + (k[0] - lo[0])) as usize;
        for c in self.cells.values() {
            idx.start[flat(bucket_of(c)) + 1] += 1;
        }
        for i in 0..n_buckets {
            idx.start[i + 1] += idx.start[i];
        }
        idx.points.resize(
            self.cells.len(),
            MapPoint {
                x: 0.0,
                y: 0.0,
                views: 0,
                hits: 0,
                lidar_share: 0.0,
                normal: [0.0; 2],
            },
        );
        let mut fill = idx.start.clone();
        for c in self.cells.values_mut() {
            let n = c.hits as f64;
            let slot = &mut fill[flat(bucket_of(c))];
            idx.points[*slot as usize] = MapPoint {
                x: (c.sum_x / n) as f32,
                y: (c.sum_y / n) as f32,
                views: c.views,
                hits: c.hits,
                lidar_share: c.lidar_hits as f32 / c.hits as f32,
                normal: c.normal,
            };
            c.slot = *slot;
            *slot += 1;
        }
        // Normals only for the cells hit since the last rebuild and their
        // neighbours (whose surface those hits change): the rest keep
        // theirs, so a rebuild costs about the scan's cells, not the
        // submap's.
        self.stale.clear();
        self.stale.resize(idx.points.len(), false);
        let r2 = NORMAL_RADIUS_M * NORMAL_RADIUS_M;
        for key in self.touched.drain(..) {
            let Some(cell) = self.cells.get_mut(&key) else {
                continue;
            };
            cell.fresh = false;
            let Some(p) = idx.points.get(cell.slot as usize) else {
                continue;
            };
            let (px, py) = (p.x as f64, p.y as f64);
            let stale = &mut self.stale;
            idx.for_each_near_indexed([px, py], |i, q| {
                let (dx, dy) = (q.x as f64 - px, q.y as f64 - py);
                if dx * dx + dy * dy <= r2 {
                    stale[i] = true;
                }
            });
        }
        for i in 0..idx.points.len() {
            if self.stale[i] {
                let p = &idx.points[i];
                idx.points[i].normal =
                    surface_normal(idx, [p.x as f64, p.y as f64], &mut self.near);
            }
        }
        // The cells keep their normals for the next rebuild.
        for c in self.cells.values_mut() {
            if let Some(p) = idx.points.get(c.slot as usize) {
                c.normal = p.normal;
            }
        }
    }
}

/// The normal of the surface through `p` from the index's cells within
/// [`NORMAL_RADIUS_M`], or [0, 0]. Cell means are averages over many scans,
/// so their surface is much smoother than one scan's. Each cell counts by
/// its hits, a radar hit a tenth, and the line is fitted twice, the second
/// time through the cells within [`SURFACE_THICKNESS_M`] of the first fit
/// only: a wall's well-seen cells make the line, not the stray cells a
/// noisy radar echo or a lone aerosol echo left in front of it.
fn surface_normal(idx: &BucketIndex, p: [f64; 2], near: &mut Vec<[f64; 3]>) -> [f32; 2] {
    let r2 = NORMAL_RADIUS_M * NORMAL_RADIUS_M;
    near.clear();
    let mut first = Scatter::default();
    idx.for_each_near(p, |q| {
        let (dx, dy) = (q.x as f64 - p[0], q.y as f64 - p[1]);
        if dx * dx + dy * dy <= r2 {
            let lidar = q.lidar_share as f64;
            let w = q.hits as f64 * (lidar + 0.1 * (1.0 - lidar));
            first.add_weighted(dx, dy, w);
            near.push([dx, dy, w]);
        }
    });
    let Some(n1) = first.line_normal(0.5) else {
        return [0.0; 2];
    };
    let c = first.mean();
    let mut second = Scatter::default();
    for &[dx, dy, w] in near.iter() {
        if (n1[0] * (dx - c[0]) + n1[1] * (dy - c[1])).abs() <= SURFACE_THICKNESS_M {
            second.add_weighted(dx, dy, w);
        }
    }
    match second.line_normal(0.05) {
        Some(n) if second.count() >= 4 => [n[0] as f32, n[1] as f32],
        _ => [0.0; 2],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wall(x: f32) -> Vec<ScanPoint> {
        (0..40)
            .map(|i| ScanPoint {
                x,
                y: -1.0 + i as f32 * 0.05,
                kind: PointKind::Lidar,
            })
            .collect()
    }

    /// A wall seen many times, with a few lone echoes a little in front of
    /// it: its cells' normal is still the wall's.
    #[test]
    fn a_walls_normal_ignores_stray_cells_in_front() {
        let mut m = Submap::new(Pose::default(), 0.05, 0.5);
        for _ in 0..10 {
            m.insert(&Pose::default(), &wall(1.0));
        }
        let strays: Vec<ScanPoint> = (0..8)
            .map(|i| ScanPoint {
                x: 0.88 + 0.02 * (i % 3) as f32,
                y: -0.2 + 0.05 * i as f32,
                kind: PointKind::Lidar,
            })
            .collect();
        m.insert(&Pose::default(), &strays);
        let idx = m.index();
        let on_wall: Vec<_> = idx
            .points()
            .iter()
            .filter(|p| (p.x - 1.0).abs() < 0.01 && p.y.abs() < 0.5)
            .collect();
        assert!(!on_wall.is_empty());
        for p in on_wall {
            assert!(p.normal[0].abs() > 0.99, "{p:?}");
        }
    }

    #[test]
    fn sectors_cover_the_circle() {
        assert_eq!(view_sector(0.0), 0);
        assert_eq!(view_sector(0.1), 0);
        assert_eq!(view_sector(std::f64::consts::FRAC_PI_2 + 0.01), 2);
        assert_eq!(view_sector(-0.01), 7);
        assert_eq!(view_sector(std::f64::consts::PI), 4);
    }

    #[test]
    fn every_point_is_found_in_its_buckets() {
        let mut m = Submap::new(Pose::new(1.0, 2.0, 0.3), 0.05, 0.3);
        m.insert(&Pose::new(1.0, 2.0, 0.3), &wall(2.0));
        m.insert(&Pose::new(1.5, 2.0, 0.3), &wall(1.0));
        let idx = m.index().clone();
        assert_eq!(idx.points().len(), m.len());
        for p in idx.points() {
            let mut seen = false;
            idx.for_each_near([p.x as f64 + 0.29, p.y as f64 - 0.29], |q| {
                seen |= q == p;
            });
            assert!(seen, "{p:?} not found from a neighbouring bucket");
        }
    }

    #[test]
    fn a_wall_seen_from_the_front_records_its_sector() {
        let mut m = Submap::new(Pose::default(), 0.05, 0.3);
        m.insert(&Pose::default(), &wall(2.0));
        let idx = m.index();
        assert!(idx.points().iter().all(|p| p.views & 0b1000_0001 != 0));
        assert!(idx.points().iter().all(|p| p.views & 0b0111_1110 == 0));
    }
}
