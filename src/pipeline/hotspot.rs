//! Hotspot detection (paper Algorithm 1): points of S_Temp above T_max →
//! Euclidean cluster extraction → per hotspot the mean location, its
//! variance, the mean temperature, its variance and the point count.
//!
//! The clustering is PCL's EuclideanClusterExtraction: grow each cluster by
//! breadth-first search over neighbours within `tolerance`, keep clusters
//! of `min_points..=max_points` members. Neighbours are found in a voxel
//! hash (cell = tolerance, 27 cells searched) instead of a k-d tree: for a
//! fixed radius that is exact and faster. Variances are population
//! variances (divided by n).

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
#[derive(Debug, Default)]
pub struct Clusterer {
    keys: Vec<(u64, u32)>,
    cells: FxHashMap<u64, (u32, u32)>,
    visited: Vec<bool>,
    queue: Vec<u32>,
}

fn key(c: [i32; 3]) -> u64 {
    ((c[0] as u64 & 0x1F_FFFF) << 42)
        | ((c[1] as u64 & 0x1F_FFFF) << 21)
        | (c[2] as u64 & 0x1F_FFFF)
}

impl Clusterer {
    /// Euclidean cluster extraction over `pts` (x, y, z); calls `emit` with
    /// each kept cluster's member indices (ascending).
    pub fn extract(&mut self, pts: &[[f32; 3]], cfg: &ClusterConfig, mut emit: impl FnMut(&[u32])) {
        let tol = cfg.tolerance_m.max(1e-6);
        let tol2 = tol * tol;
        let cell = |p: &[f32; 3]| {
            [
                (p[0] / tol).floor() as i32,
                (p[1] / tol).floor() as i32,
                (p[2] / tol).floor() as i32,
            ]
        };
        self.keys.clear();
        self.keys.extend(
            pts.iter()
                .enumerate()
                .map(|(i, p)| (key(cell(p)), i as u32)),
        );
        self.keys.sort_unstable();
        self.cells.clear();
        let mut i = 0;
        while i < self.keys.len() {
            let k = self.keys[i].0;
            let start = i;
            while i < self.keys.len() && self.keys[i].0 == k {
                i += 1;
            }
            self.cells.insert(k, (start as u32, i as u32));
        }
        self.visited.clear();
        self.visited.resize(pts.len(), false);
        for seed in 0..pts.len() {
            if self.visited[seed] {
                continue;
            }
            self.visited[seed] = true;
            self.queue.clear();
            self.queue.push(seed as u32);
            let mut head = 0;
            while head < self.queue.len() {
                let p = pts[self.queue[head] as usize];
                head += 1;
                let c = cell(&p);
                for dx in -1..=1 {
                    for dy in -1..=1 {
                        for dz in -1..=1 {
                            let Some(&(a, b)) =
                                self.cells.get(&key([c[0] + dx, c[1] + dy, c[2] + dz]))
                            else {
                                continue;
                            };
                            for &(_, j) in &self.keys[a as usize..b as usize] {
                                if self.visited[j as usize] {
                                    continue;
                                }
                                let q = pts[j as usize];
                                let d2 = (p[0] - q[0]).powi(2)
                                    + (p[1] - q[1]).powi(2)
                                    + (p[2] - q[2]).powi(2);
                                if d2 <= tol2 {
                                    self.visited[j as usize] = true;
                                    self.queue.push(j);
                                }
                            }
                        }
                    }
                }
            }
            if (cfg.min_points..=cfg.max_points).contains(&self.queue.len()) {
                self.queue.sort_unstable();
                emit(&self.queue);
            }
        }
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
