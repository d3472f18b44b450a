use super::fixtures::{cast, lap, ring};
use super::*;

/// Runs the SLAM round the ring with odometry that over-turns by 2 %
/// and creeps sideways; returns (final error of the SLAM, of the
/// odometry, the SLAM's counters).
fn run(loop_closure: bool) -> (f64, f64, SlamStats) {
    let walls = ring();
    let truth = lap();
    let mut cfg = SlamConfig::default();
    cfg.loop_closure.enabled = loop_closure;
    cfg.submap_length_m = 6.0;
    let mut slam = Slam::new(cfg, truth[0]);
    let mut odom = truth[0];
    for (k, p) in truth.iter().enumerate() {
        if k > 0 {
            let d = p.relative_to(&truth[k - 1]);
            odom = odom.compose(&Pose::new(
                d.x,
                d.y + 0.01 * d.x,
                d.yaw * 1.02 + 0.004 * d.x,
            ));
        }
        slam.step(k as f64 * 0.5, &cast(&walls, p, 360), Some(&odom));
    }
    slam.finish();
    let end = truth[truth.len() - 1];
    let est = slam.trajectory().last().map(|(_, p)| p).unwrap_or_default();
    (
        (est.x - end.x).hypot(est.y - end.y),
        (odom.x - end.x).hypot(odom.y - end.y),
        slam.stats(),
    )
}

#[test]
fn a_corridor_loop_closes() {
    let (err, odom_err, st) = run(true);
    assert!(odom_err > 0.5, "the odometry drifts: {odom_err}");
    assert!(st.loop_closures > 0, "{st:?}");
    assert!(
        err < 0.05,
        "loop closed to {err} m (odometry {odom_err} m), {st:?}"
    );
    let (sm_err, _, sm) = run(false);
    eprintln!(
        "end error: odometry {odom_err:.3} m, scan matching alone {sm_err:.3} m, with loop closure {err:.3} m"
    );
    assert_eq!(sm.loop_closures, 0);
    assert!(err < sm_err, "loop closure must beat scan matching alone");
}

/// Two and a half laps of the ring: trimmed, the graph keeps about one lap's
/// submaps and nodes, where untrimmed it keeps them all, and the
/// estimate stays as good; every scan keeps a pose.
#[test]
fn circling_the_same_ring_keeps_the_graph_bounded() {
    let walls = ring();
    let one = lap();
    let lap_len = one.len() * 4 / 5; // the lap without its second pass
    let truth: Vec<Pose> = one[..lap_len]
        .iter()
        .cycle()
        .take(2 * lap_len + lap_len / 2)
        .copied()
        .collect();
    let run = |trim: bool| {
        let cfg = SlamConfig {
            submap_length_m: 6.0,
            trim: trim::TrimConfig {
                enabled: trim,
                min_nodes: 0,
                ..trim::TrimConfig::default()
            },
            ..SlamConfig::default()
        };
        let mut slam = Slam::new(cfg, truth[0]);
        let mut odom = truth[0];
        let mut worst = 0.0f64;
        for (k, p) in truth.iter().enumerate() {
            if k > 0 {
                let d = p.relative_to(&truth[k - 1]);
                odom = odom.compose(&Pose::new(d.x, d.y + 0.01 * d.x, d.yaw * 1.02));
            }
            let out = slam.step(k as f64 * 0.5, &cast(&walls, p, 180), Some(&odom));
            worst = worst.max((out.pose.x - p.x).hypot(out.pose.y - p.y));
        }
        assert_eq!(slam.trajectory().count(), truth.len());
        (worst, slam.stats(), slam.bytes())
    };
    let (kept_err, kept, kept_bytes) = run(false);
    let (err, st, bytes) = run(true);
    eprintln!(
        "untrimmed: {} submaps, {} nodes, {kept_bytes} B, worst {kept_err:.3} m; trimmed: {} submaps, {} nodes, {bytes} B, worst {err:.3} m",
        kept.submaps, kept.nodes, st.submaps, st.nodes
    );
    assert!(st.submaps_trimmed > 0, "{st:?}");
    assert!(st.nodes * 2 < kept.nodes, "{st:?} vs {kept:?}");
    assert!(bytes * 2 < kept_bytes, "{bytes} vs {kept_bytes}");
    assert!(err < 0.1 && err < kept_err + 0.05, "{err} vs {kept_err}");
}

#[test]
fn a_robot_at_rest_adds_no_nodes_and_does_not_drift() {
    let walls = ring();
    let p = Pose::new(1.5, 1.5, 0.3);
    let mut slam = Slam::new(SlamConfig::default(), p);
    let scan = cast(&walls, &p, 360);
    for k in 0..50 {
        slam.step(k as f64 * 0.1, &scan, None);
    }
    let e = slam.pose();
    assert!((e.x - p.x).hypot(e.y - p.y) < 0.005, "{e:?}");
    // One submap origin and one scan node.
    assert_eq!(slam.stats().nodes, 2);
}

#[test]
fn broken_values_name_their_key() {
    let cfg = SlamConfig {
        bucket_m: 0.1,
        ..SlamConfig::default()
    };
    let p = cfg.problems();
    assert!(p.iter().any(|(k, _)| *k == "slam.bucket_m"), "{p:?}");
    assert!(SlamConfig::default().problems().is_empty());
}
