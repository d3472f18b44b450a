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
            for m in &self.points[a..b] {
                f(m);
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
}

impl Submap {
    /// An empty submap at `pose`, cells of `cell_m`, bucketed by `bucket_m`.
    pub fn new(pose: Pose, cell_m: f64, bucket_m: f64) -> Submap {
        Submap {
            pose,
            cell_m,
            cells: FxHashMap::default(),
            index: BucketIndex {
                bucket_m,
                ..BucketIndex::default()
            },
            dirty: false,
            scans: 0,
            travelled_m: 0.0,
            finished: false,
            version: 0,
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
            },
        );
        let mut fill = idx.start.clone();
        for c in self.cells.values() {
            let n = c.hits as f64;
            let slot = &mut fill[flat(bucket_of(c))];
            idx.points[*slot as usize] = MapPoint {
                x: (c.sum_x / n) as f32,
                y: (c.sum_y / n) as f32,
                views: c.views,
                hits: c.hits,
                lidar_share: c.lidar_hits as f32 / c.hits as f32,
            };
            *slot += 1;
        }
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
