//! Hotspot detection (paper Algorithm 1): points of S_Temp above T_max →
//! Euclidean cluster extraction → per hotspot the mean location, its
//! variance, the mean temperature, its variance and the point count.
//!
//! The clustering is PCL's EuclideanClusterExtraction, computed another
//! way with the same result (see [`super::euclidean`]). Variances are
//! population variances (divided by n).

pub use super::euclidean::{ClusterConfig, Clusterer};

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
