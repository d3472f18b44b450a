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

/// `n` points uniformly in a box of `size` metres centred on the origin.
fn centred(n: usize, size: [f32; 3], seed: u64) -> Vec<[f32; 3]> {
    let mut pts = crate::sim::samples::uniform(n, size, seed);
    for p in &mut pts {
        for d in 0..3 {
            p[d] -= size[d] / 2.0;
        }
    }
    pts
}

#[test]
fn equals_the_brute_force_reference_including_negative_coordinates() {
    let pts = centred(3000, [20.0, 20.0, 2.0], 5);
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

/// The clusters by every path: the one the cloud calls for, window walks
/// on the dense grid, and the sparse grid.
fn all_paths(pts: &[[f32; 3]], cfg: &ClusterConfig) -> [Vec<Vec<u32>>; 3] {
    [Force::Auto, Force::Windows, Force::Sparse].map(|force| {
        let mut c = Clusterer {
            force,
            ..Clusterer::default()
        };
        let mut got = vec![];
        c.extract(pts, cfg, |m| got.push(m.to_vec()));
        // Clusters come in the order of their lowest member.
        assert!(got.windows(2).all(|w| w[0][0] < w[1][0]));
        assert!(got.iter().all(|m| m.windows(2).all(|w| w[0] < w[1])));
        got.sort();
        got
    })
}

#[test]
fn every_path_equals_the_reference() {
    let pts = centred(2000, [12.0, 12.0, 3.0], 9);
    let cfg = ClusterConfig {
        tolerance_m: 0.5,
        min_points: 1,
        max_points: usize::MAX,
    };
    let want = brute(&pts, &cfg);
    assert!(
        want.len() > 50 && want.iter().any(|m| m.len() > 20),
        "a mixed cloud"
    );
    for got in all_paths(&pts, &cfg) {
        assert_eq!(got, want);
    }
}

#[test]
fn clouds_spread_over_a_thousand_kilometres_stay_exact() {
    // Blobs 400 km apart: too spread out for the dense column table.
    let mut rng = fastrand::Rng::with_seed(3);
    let centres = [[0.0, 0.0, 0.0], [4e5, -4e5, 10.0], [-4e5, 4e5, -4e5]];
    let pts: Vec<[f32; 3]> = (0..900)
        .map(|i| {
            let c: [f32; 3] = centres[i % 3];
            [0, 1, 2].map(|d| c[d] + rng.f32() * 2.0)
        })
        .collect();
    for tol in [0.05, 0.2, 1.0] {
        let cfg = ClusterConfig {
            tolerance_m: tol,
            min_points: 2,
            max_points: 400,
        };
        let want = brute(&pts, &cfg);
        for got in all_paths(&pts, &cfg) {
            assert_eq!(got, want, "tolerance {tol}");
        }
    }
}

#[test]
fn towers_at_the_height_masks_limit_and_beyond_stay_exact() {
    // Dense towers from 50 to 75 cells high: the height masks hold 62, so
    // these take both dense paths on their own, at and past the edge.
    let tol = 0.1f32;
    let cell = tol / 3f32.sqrt();
    for levels in [50, 60, 61, 62, 63, 64, 75] {
        let high = cell * levels as f32 - 0.5 * cell;
        let pts = crate::sim::samples::uniform(1500, [0.8, 0.8, high], levels);
        let cfg = ClusterConfig {
            tolerance_m: tol,
            min_points: 1,
            max_points: usize::MAX,
        };
        let want = brute(&pts, &cfg);
        for got in all_paths(&pts, &cfg) {
            assert_eq!(got, want, "{levels} levels");
        }
    }
}

use proptest::prelude::*;

proptest! {
    #[test]
    fn random_clouds_equal_the_reference(
        pts in prop::collection::vec(
            (-3.0f32..3.0, -3.0f32..3.0, -1.0f32..1.0).prop_map(|(x, y, z)| [x, y, z]),
            0..250,
        ),
        tol in 0.05f32..1.5,
        min_points in 1usize..5,
        extra in 0usize..100,
    ) {
        let cfg = ClusterConfig { tolerance_m: tol, min_points, max_points: min_points + extra };
        let want = brute(&pts, &cfg);
        for got in all_paths(&pts, &cfg) {
            prop_assert_eq!(&got, &want);
        }
    }
}
