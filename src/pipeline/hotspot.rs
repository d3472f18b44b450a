//! Hotspot detection (paper Algorithm 1): points of S_Temp above T_max →
//! Euclidean cluster extraction → per hotspot the mean location, its
//! variance, the mean temperature, its variance and the point count.
//!
//! The clustering is PCL's EuclideanClusterExtraction: grow each cluster by
//! breadth-first search over neighbours within `tolerance`, keep clusters
//! of `min_points..=max_points` members. Neighbours are found in a voxel
//! hash instead of a k-d tree (see [`Clusterer`]): for a fixed radius that
//! is exact and faster. Variances are population variances (divided by n).

use rustc_hash::FxHashMap;

/// Clustering settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClusterConfig {
    /// Neighbour distance.
    pub tolerance_m: f32,
    /// Smallest cluster kept.
    pub min_points: usize,
    /// Largest cluster kept.
    pub max_points: usize,
}

impl Default for ClusterConfig {
    fn default() -> Self {
        ClusterConfig {
            tolerance_m: 0.3,
            min_points: 3,
            max_points: 100_000,
        }
    }
}

/// One hotspot feature.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Hotspot {
    /// Mean position.
    pub position: [f64; 3],
    /// Variance of the position per axis.
    pub position_variance: [f64; 3],
    /// Mean temperature (in the input's unit).
    pub mean_temperature: f64,
    /// Variance of the temperature.
    pub temperature_variance: f64,
    /// Members.
    pub points: usize,
    /// Member indices into the input, ascending.
    #[serde(skip)]
    pub members: Vec<usize>,
}

/// Reusable clustering state (no allocation once warmed up to a size).
///
/// Cells are `tolerance / √3` wide, so any two points of one cell are
/// within the tolerance and always share a cluster: clusters grow cell by
/// cell, and two cells join when any pair of their points is within the
/// tolerance (the grid trick of DBSCAN with minPts = 1). This is exactly
/// PCL's neighbourhood relation, with far fewer distance tests in dense
/// regions.
#[derive(Debug, Default)]
pub struct Clusterer {
    keys: Vec<([i32; 3], u32)>,
    columns: FxHashMap<[i32; 2], (u32, u32)>,
    /// The column table when it is dense: (first, end) cell per (x, y).
    dense: Vec<(u32, u32)>,
    ranges: Vec<(u32, u32, [i32; 3])>,
    bbox: Vec<([f32; 3], [f32; 3])>,
    visited: Vec<bool>,
    queue: Vec<u32>,
    found: Vec<Vec<u32>>,
}

/// Points farther out than this, or not finite, are invalid input: they
/// are never clustered (a saturated cell index would merge them wrongly).
const MAX_COORD_M: f32 = 1e6;

/// A dense column table up to this many entries (8 MB) is cheaper than
/// hashing.
const DENSE_COLUMNS: i64 = 1 << 20;

impl Clusterer {
    /// Euclidean cluster extraction over `pts` (x, y, z); calls `emit` with
    /// each kept cluster's member indices (ascending), clusters in the
    /// order of their lowest member (PCL's seed order).
    pub fn extract(&mut self, pts: &[[f32; 3]], cfg: &ClusterConfig, mut emit: impl FnMut(&[u32])) {
        let tol = cfg.tolerance_m.max(1e-6);
        let tol2 = tol * tol;
        let size = tol / 3f32.sqrt() * (1.0 - 1e-5);
        let cell = |p: &[f32; 3]| {
            [
                (p[0] / size).floor() as i32,
                (p[1] / size).floor() as i32,
                (p[2] / size).floor() as i32,
            ]
        };
        self.keys.clear();
        self.keys.extend(
            pts.iter()
                .enumerate()
                .filter(|(_, p)| p.iter().all(|v| v.is_finite() && v.abs() <= MAX_COORD_M))
                .map(|(i, p)| (cell(p), i as u32)),
        );
        self.keys.sort_unstable();
        self.ranges.clear();
        self.bbox.clear();
        let mut i = 0;
        while i < self.keys.len() {
            let k = self.keys[i].0;
            let start = i;
            while i < self.keys.len() && self.keys[i].0 == k {
                i += 1;
            }
            let c = cell(&pts[self.keys[start].1 as usize]);
            let (mut lo, mut hi) = ([f32::MAX; 3], [f32::MIN; 3]);
            for &(_, p) in &self.keys[start..i] {
                let p = pts[p as usize];
                for d in 0..3 {
                    lo[d] = lo[d].min(p[d]);
                    hi[d] = hi[d].max(p[d]);
                }
            }
            self.ranges.push((start as u32, i as u32, c));
            self.bbox.push((lo, hi));
        }
        // Cells are sorted by (x, y, z): the cells of one (x, y) column are
        // contiguous and sorted by z, so a neighbourhood is 25 column
        // lookups, each followed by a short scan in z.
        self.columns.clear();
        // A dense (x, y) table when the columns' extent is small enough
        // (every real scan), else the hash map: one array read per lookup.
        let (mut lo, mut hi) = ([i64::MAX; 2], [i64::MIN; 2]);
        for r in &self.ranges {
            for d in 0..2 {
                lo[d] = lo[d].min(r.2[d] as i64);
                hi[d] = hi[d].max(r.2[d] as i64);
            }
        }
        // Two spare columns on each side: neighbour lookups stay inside.
        let (dw, dh) = if self.ranges.is_empty() {
            (0, 0)
        } else {
            (hi[0] - lo[0] + 5, hi[1] - lo[1] + 5)
        };
        let dense = dw
            .checked_mul(dh)
            .is_some_and(|n| n > 0 && n <= DENSE_COLUMNS.max(8 * self.ranges.len() as i64));
        self.dense.clear();
        if dense {
            self.dense.resize((dw * dh) as usize, (0, 0));
        }
        let origin = [lo[0] - 2, lo[1] - 2];
        let mut j = 0;
        while j < self.ranges.len() {
            let c = self.ranges[j].2;
            let first = j;
            while j < self.ranges.len()
                && self.ranges[j].2[0] == c[0]
                && self.ranges[j].2[1] == c[1]
            {
                j += 1;
            }
            if dense {
                let k = (c[0] as i64 - origin[0]) * dh + (c[1] as i64 - origin[1]);
                self.dense[k as usize] = (first as u32, j as u32);
            } else {
                self.columns.insert([c[0], c[1]], (first as u32, j as u32));
            }
        }
        let column =
            |dense_tab: &[(u32, u32)], map: &FxHashMap<[i32; 2], (u32, u32)>, col: [i32; 2]| {
                if dense {
                    let (x, y) = (col[0] as i64 - origin[0], col[1] as i64 - origin[1]);
                    if x < 0 || y < 0 || x >= dw || y >= dh {
                        return None;
                    }
                    let e = dense_tab[(x * dh + y) as usize];
                    (e.1 > e.0).then_some(e)
                } else {
                    map.get(&col).copied()
                }
            };
        self.visited.clear();
        self.visited.resize(self.ranges.len(), false);
        let mut found = std::mem::take(&mut self.found);
        let mut used = 0;
        for seed in 0..self.ranges.len() {
            if self.visited[seed] {
                continue;
            }
            self.visited[seed] = true;
            self.queue.clear();
            self.queue.push(seed as u32);
            let mut head = 0;
            while head < self.queue.len() {
                let a = self.queue[head] as usize;
                head += 1;
                let (a0, a1, c) = self.ranges[a];
                let (alo, ahi) = self.bbox[a];
                // Per axis and offset, the squared gap between this cell's
                // points and the neighbour cell: skip cells out of reach
                // without a lookup.
                let mut g = [[0f32; 5]; 3];
                for (d, gd) in g.iter_mut().enumerate() {
                    for (o, v) in gd.iter_mut().enumerate() {
                        let lo = (c[d] as f32 + o as f32 - 2.0) * size;
                        let x = (lo - ahi[d]).max(alo[d] - (lo + size)).max(0.0);
                        *v = x * x;
                    }
                }
                for dx in -2..=2 {
                    for dy in -2..=2 {
                        let gxy = g[0][(dx + 2) as usize] + g[1][(dy + 2) as usize];
                        if gxy > tol2 {
                            continue;
                        }
                        let col = [c[0].saturating_add(dx), c[1].saturating_add(dy)];
                        let Some((f, e)) = column(&self.dense, &self.columns, col) else {
                            continue;
                        };
                        for b in f..e {
                            let dz = self.ranges[b as usize].2[2] as i64 - c[2] as i64;
                            if self.visited[b as usize]
                                || !(-2..=2).contains(&dz)
                                || gxy + g[2][(dz + 2) as usize] > tol2
                            {
                                continue;
                            }
                            let (b0, b1, _) = self.ranges[b as usize];
                            // Bounding boxes first: too far apart, or so
                            // close that every pair is within the tolerance.
                            let (blo, bhi) = self.bbox[b as usize];
                            let (mut gap, mut span) = (0f32, 0f32);
                            for d in 0..3 {
                                let g = (blo[d] - ahi[d]).max(alo[d] - bhi[d]).max(0.0);
                                let w = (bhi[d] - alo[d]).max(ahi[d] - blo[d]);
                                gap += g * g;
                                span += w * w;
                            }
                            if gap > tol2 {
                                continue;
                            }
                            let near = span <= tol2
                                || self.keys[a0 as usize..a1 as usize].iter().any(|&(_, p)| {
                                    let p = pts[p as usize];
                                    self.keys[b0 as usize..b1 as usize].iter().any(|&(_, q)| {
                                        let q = pts[q as usize];
                                        (p[0] - q[0]).powi(2)
                                            + (p[1] - q[1]).powi(2)
                                            + (p[2] - q[2]).powi(2)
                                            <= tol2
                                    })
                                });
                            if near {
                                self.visited[b as usize] = true;
                                self.queue.push(b);
                            }
                        }
                    }
                }
            }
            let n: usize = self
                .queue
                .iter()
                .map(|&c| (self.ranges[c as usize].1 - self.ranges[c as usize].0) as usize)
                .sum();
            if (cfg.min_points..=cfg.max_points).contains(&n) {
                if found.len() <= used {
                    found.push(Vec::new());
                }
                let m = &mut found[used];
                m.clear();
                for &c in &self.queue {
                    let (s0, s1, _) = self.ranges[c as usize];
                    m.extend(self.keys[s0 as usize..s1 as usize].iter().map(|&(_, p)| p));
                }
                m.sort_unstable();
                used += 1;
            }
        }
        found[..used].sort_unstable_by_key(|m| m[0]);
        for m in &found[..used] {
            emit(m);
        }
        self.found = found;
    }
}

/// Algorithm 1 over tempered points (x, y, z, T): threshold, cluster, and
/// summarise each cluster.
pub fn detect(
    clusterer: &mut Clusterer,
    tempered: &[[f32; 4]],
    t_max: f32,
    cfg: &ClusterConfig,
    hot: &mut Vec<[f32; 3]>,
    hot_index: &mut Vec<usize>,
) -> Vec<Hotspot> {
    hot.clear();
    hot_index.clear();
    for (i, p) in tempered.iter().enumerate() {
        if p[3] > t_max {
            hot.push([p[0], p[1], p[2]]);
            hot_index.push(i);
        }
    }
    let mut out = Vec::new();
    clusterer.extract(hot, cfg, |members| {
        let n = members.len() as f64;
        let mut mean = [0.0f64; 4];
        for &m in members {
            let p = tempered[hot_index[m as usize]];
            for k in 0..4 {
                mean[k] += p[k] as f64 / n;
            }
        }
        let mut var = [0.0f64; 4];
        for &m in members {
            let p = tempered[hot_index[m as usize]];
            for k in 0..4 {
                var[k] += (p[k] as f64 - mean[k]).powi(2) / n;
            }
        }
        out.push(Hotspot {
            position: [mean[0], mean[1], mean[2]],
            position_variance: [var[0], var[1], var[2]],
            mean_temperature: mean[3],
            temperature_variance: var[3],
            points: members.len(),
            members: members.iter().map(|&m| hot_index[m as usize]).collect(),
        });
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// PCL's algorithm by brute force: the reference the fast one must equal.
    fn brute(pts: &[[f32; 3]], cfg: &ClusterConfig) -> Vec<Vec<u32>> {
        let mut seen = vec![false; pts.len()];
        let mut out = vec![];
        for s in 0..pts.len() {
            if seen[s] {
                continue;
            }
            seen[s] = true;
            let mut q = vec![s];
            let mut h = 0;
            while h < q.len() {
                let p = pts[q[h]];
                h += 1;
                for j in 0..pts.len() {
                    let d = (p[0] - pts[j][0]).powi(2)
                        + (p[1] - pts[j][1]).powi(2)
                        + (p[2] - pts[j][2]).powi(2);
                    if !seen[j] && d <= cfg.tolerance_m * cfg.tolerance_m {
                        seen[j] = true;
                        q.push(j);
                    }
                }
            }
            if (cfg.min_points..=cfg.max_points).contains(&q.len()) {
                let mut m: Vec<u32> = q.into_iter().map(|x| x as u32).collect();
                m.sort_unstable();
                out.push(m);
            }
        }
        out.sort();
        out
    }

    #[test]
    fn equals_the_brute_force_reference_including_negative_coordinates() {
        let mut rng = fastrand::Rng::with_seed(5);
        let pts: Vec<[f32; 3]> = (0..3000)
            .map(|_| {
                [
                    rng.f32() * 20.0 - 10.0,
                    rng.f32() * 20.0 - 10.0,
                    rng.f32() * 2.0 - 1.0,
                ]
            })
            .collect();
        for tol in [0.2, 0.35, 0.8] {
            let cfg = ClusterConfig {
                tolerance_m: tol,
                min_points: 2,
                max_points: 500,
            };
            let mut got = vec![];
            Clusterer::default().extract(&pts, &cfg, |m| got.push(m.to_vec()));
            got.sort();
            assert_eq!(got, brute(&pts, &cfg), "tolerance {tol}");
        }
    }

    #[test]
    fn empty_and_extreme_inputs_do_not_panic() {
        let mut c = Clusterer::default();
        let mut n = 0;
        c.extract(&[], &ClusterConfig::default(), |_| n += 1);
        assert_eq!(n, 0);
        let far = [
            [-1e9, 0.0, 0.0],
            [1e9, 0.0, 0.0],
            [f32::INFINITY, 0.0, 0.0],
            [0.0, 0.0, 0.0],
        ];
        c.extract(
            &far,
            &ClusterConfig {
                tolerance_m: 0.1,
                min_points: 1,
                max_points: 10,
            },
            |_| n += 1,
        );
        assert_eq!(n, 1, "only the finite, in-range point is clustered");
    }

    #[test]
    fn hotspot_features() {
        let tempered = [
            [1.0, 0.0, 0.0, 400.0],
            [1.1, 0.0, 0.0, 420.0],
            [1.2, 0.0, 0.0, 410.0],
            [5.0, 5.0, 0.0, 300.0], // cold
            [8.0, 0.0, 0.0, 500.0], // hot but alone
        ];
        let (mut h, mut i) = (vec![], vec![]);
        let hs = detect(
            &mut Clusterer::default(),
            &tempered,
            350.0,
            &ClusterConfig {
                tolerance_m: 0.15,
                min_points: 2,
                max_points: 10,
            },
            &mut h,
            &mut i,
        );
        assert_eq!(hs.len(), 1);
        let s = &hs[0];
        assert_eq!(s.points, 3);
        assert!((s.position[0] - 1.1).abs() < 1e-6);
        assert!((s.mean_temperature - 410.0).abs() < 1e-4);
        assert!((s.temperature_variance - 200.0 / 3.0).abs() < 1e-3);
        assert!((s.position_variance[0] - 0.02 / 3.0).abs() < 1e-6);
        assert_eq!(s.members, vec![0, 1, 2]);
    }
}
