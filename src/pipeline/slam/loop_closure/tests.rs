use super::super::{PointKind, ScanPoint};
use super::*;

/// The search's floor is `floor` to the bit, at and around integers,
/// at halves, tiny and huge magnitudes, infinities and NaN.
#[test]
fn the_fast_floor_is_floor() {
    let mut xs = vec![
        0.0,
        -0.0,
        1e-300,
        -1e-300,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NAN,
    ];
    xs.extend([
        1e19,
        -1e19,
        9.3e18,
        -9.3e18,
        4503599627370497.0,
        -4503599627370497.0,
    ]);
    for k in -50..=50 {
        let v = k as f64 * 0.5;
        xs.extend([v, v.next_up(), v.next_down()]);
    }
    for x in xs {
        assert_eq!(floor_i64(x), x.floor() as i64, "{x:e}");
    }
}

/// Map point `p` as a LiDAR return seen from `robot`.
fn seen_from(robot: &Pose, p: [f64; 2]) -> ScanPoint {
    let q = robot.inverse_apply(p);
    ScanPoint {
        x: q[0] as f32,
        y: q[1] as f32,
        kind: PointKind::Lidar,
    }
}

/// A room with an irregular outline, as seen from `robot`.
fn room_scan(robot: &Pose) -> Vec<ScanPoint> {
    let mut out = Vec::new();
    let walls = [
        ([-3.0, -2.0], [4.0, -2.0]),
        ([4.0, -2.0], [4.0, 1.0]),
        ([4.0, 1.0], [2.0, 3.0]),
        ([2.0, 3.0], [-3.0, 3.0]),
        ([-3.0, 3.0], [-3.0, -2.0]),
        ([0.5, 0.5], [1.2, 0.5]),
    ];
    for (a, b) in walls {
        let n = 200;
        for k in 0..n {
            let t = k as f64 / n as f64;
            let p = [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t];
            out.push(seen_from(robot, p));
        }
    }
    out
}

#[test]
fn the_search_finds_a_pose_far_from_the_guess() {
    let mut m = Submap::new(Pose::default(), 0.05, 0.3);
    m.insert(&Pose::default(), &room_scan(&Pose::default()));
    m.index();
    let cfg = LoopClosureConfig::default();
    let grid = SearchGrid::build(&m, 0.05, 6);
    let truth = Pose::new(0.8, -0.4, 0.2);
    let pts: Vec<[f64; 2]> = room_scan(&truth)
        .iter()
        .step_by(6)
        .map(|p| [p.x as f64, p.y as f64])
        .collect();
    let guess = Pose::new(-0.9, 0.9, 0.2 - 15f64.to_radians());
    let mut scratch = SearchScratch::default();
    let (p, score) = grid
        .search(&pts, &guess, &cfg, Prior::NONE, &mut scratch)
        .expect("found");
    assert!(score > 0.8, "{score}");
    assert!(
        (p.x - truth.x).abs() < 0.06 && (p.y - truth.y).abs() < 0.06,
        "{p:?}"
    );
    assert!(wrap_angle(p.yaw - truth.yaw).abs() < 0.02, "{p:?}");
}

/// An aisle with posts every 1.5 m, and a box at one place: from the
/// box, the scan fits there best, and 1.5 m on almost as well. Taken
/// where the guess lies nearer that rival, the match is ambiguous; where
/// the guess lies nearest the best, or with the check off, it is taken.
#[test]
fn a_match_with_a_nearer_rival_is_ambiguous() {
    let mut world: Vec<[f64; 2]> = Vec::new();
    let square = |c: [f64; 2], side: f64, out: &mut Vec<[f64; 2]>| {
        for k in 0..8 {
            let t = -side / 2.0 + side * k as f64 / 8.0;
            let h = side / 2.0;
            out.extend([
                [c[0] + t, c[1] - h],
                [c[0] + h, c[1] + t],
                [c[0] - t, c[1] + h],
                [c[0] - h, c[1] - t],
            ]);
        }
    };
    for k in 0..500 {
        let x = -10.0 + 0.04 * k as f64;
        world.extend([[x, -1.0], [x, 1.0]]);
    }
    for k in -6..=6 {
        for y in [-0.9, 0.9] {
            square([1.5 * k as f64, y], 0.2, &mut world);
        }
    }
    // A quarter of a post's points.
    let mut boxed = Vec::new();
    square([0.4, 0.5], 0.12, &mut boxed);
    world.extend(boxed.iter().step_by(4));
    let scan = |robot: &Pose, reach: f64| -> Vec<ScanPoint> {
        world
            .iter()
            .filter(|p| (p[0] - robot.x).abs() < reach)
            .map(|&p| seen_from(robot, p))
            .collect()
    };
    let mut m = Submap::new(Pose::default(), 0.05, 0.3);
    m.insert(&Pose::default(), &scan(&Pose::default(), 20.0));
    m.index();
    let grid = SearchGrid::build(&m, 0.05, 6);
    let pts: Vec<[f64; 2]> = scan(&Pose::default(), 3.0)
        .iter()
        .map(|p| [p.x as f64, p.y as f64])
        .collect();
    let cfg = LoopClosureConfig::default();
    let mut scratch = SearchScratch::default();
    let search = |guess: Pose, cfg: &LoopClosureConfig, scratch: &mut SearchScratch| {
        grid.search(&pts, &guess, cfg, Prior::NONE, scratch)
    };
    // The rival at 1.5 m lies 0.3 m from this guess, the box's place
    // 1.2 m.
    let far = Pose::new(1.2, 0.05, 0.0);
    assert!(search(far, &cfg, &mut scratch).is_none());
    assert_eq!(scratch.ambiguous, 1);
    let off = LoopClosureConfig {
        ambiguity_m: 0.0,
        ..cfg
    };
    let (p, _) = search(far, &off, &mut scratch).expect("taken with the check off");
    assert!(p.x.abs() < 0.06 && p.y.abs() < 0.06, "{p:?}");
    let (p, _) = search(Pose::new(0.3, 0.05, 0.0), &cfg, &mut scratch).expect("the nearest");
    assert!(p.x.abs() < 0.06 && p.y.abs() < 0.06, "{p:?}");
    assert_eq!(scratch.ambiguous, 1);
}

/// A corridor scores the same all along its axis; the prior keeps the
/// guess there, and still finds the offset across it.
#[test]
fn the_prior_keeps_the_guess_along_a_corridor() {
    let wall = |y: f64, robot: &Pose| -> Vec<ScanPoint> {
        (0..400)
            .map(|k| seen_from(robot, [-10.0 + 0.05 * k as f64, y]))
            .collect()
    };
    let mut m = Submap::new(Pose::default(), 0.05, 0.3);
    let mut v = wall(-1.0, &Pose::default());
    v.extend(wall(1.0, &Pose::default()));
    m.insert(&Pose::default(), &v);
    m.index();
    let grid = SearchGrid::build(&m, 0.05, 4);
    let truth = Pose::new(0.0, 0.1, 0.0);
    let mut s = wall(-1.0, &truth);
    s.extend(wall(1.0, &truth));
    let pts: Vec<[f64; 2]> = s
        .iter()
        .filter(|p| p.x.abs() < 4.0)
        .map(|p| [p.x as f64, p.y as f64])
        .collect();
    let cfg = LoopClosureConfig {
        window_m: 0.3,
        window_deg: 5.0,
        min_score: 0.3,
        ..LoopClosureConfig::default()
    };
    let guess = Pose::new(0.02, 0.0, 0.0);
    let prior = Prior {
        per_m: 1.0,
        per_rad: 0.0,
    };
    let (p, _) = grid
        .search(&pts, &guess, &cfg, prior, &mut SearchScratch::default())
        .expect("found");
    assert!((p.x - guess.x).abs() < 0.026, "{p:?}");
    assert!((p.y - truth.y).abs() < 0.026, "{p:?}");
}

/// Two candidates of one true closure agree whatever the graph's
/// drift; a second one that fits another place does not.
#[test]
fn candidates_agree_only_when_the_motion_between_them_does() {
    let (ta, tb) = (Pose::new(8.0, 1.0, 0.3), Pose::new(8.9, 1.4, 0.35));
    // The graph has drifted 0.4 m and 3° by now, the same for both.
    let drift = Pose::new(0.4, -0.2, 3f64.to_radians());
    let (ea, eb) = (drift.compose(&ta), drift.compose(&tb));
    let (max_m, max_rad) = (0.5, 5f64.to_radians());
    assert!(consistent((&ta, &ea), (&tb, &eb), max_m, max_rad));
    // The second scan fits one door further down the corridor.
    let wrong = tb.compose(&Pose::new(2.0, 0.0, 0.0));
    assert!(!consistent((&ta, &ea), (&wrong, &eb), max_m, max_rad));
    let turned = Pose::new(tb.x, tb.y, tb.yaw + 0.2);
    assert!(!consistent((&ta, &ea), (&turned, &eb), max_m, max_rad));
}

#[test]
fn nothing_is_found_where_nothing_fits() {
    let mut m = Submap::new(Pose::default(), 0.05, 0.3);
    m.insert(&Pose::default(), &room_scan(&Pose::default()));
    m.index();
    let cfg = LoopClosureConfig::default();
    let grid = SearchGrid::build(&m, 0.05, 6);
    // A scan of a different place: one long straight wall far away.
    let pts: Vec<[f64; 2]> = (0..100).map(|k| [8.0, -5.0 + 0.1 * k as f64]).collect();
    assert!(
        grid.search(
            &pts,
            &Pose::default(),
            &cfg,
            Prior::NONE,
            &mut SearchScratch::default()
        )
        .is_none()
    );
}

/// Branch and bound returns the best of all level-0 candidates, and
/// the per-angle sorting of points (always on the grid, always off,
/// either) scores each exactly as a plain per-point lookup does, with
/// a scan that sticks out of the submap on two sides.
#[test]
fn the_search_is_exact_with_points_off_the_grid() {
    let mut m = Submap::new(Pose::default(), 0.05, 0.3);
    m.insert(&Pose::default(), &room_scan(&Pose::default()));
    m.index();
    let cfg = LoopClosureConfig {
        window_m: 0.5,
        window_deg: 6.0,
        ..LoopClosureConfig::default()
    };
    let grid = SearchGrid::build(&m, 0.1, 3);
    let truth = Pose::new(0.3, -0.2, 0.05);
    let mut pts: Vec<[f64; 2]> = room_scan(&truth)
        .iter()
        .step_by(8)
        .map(|p| [p.x as f64, p.y as f64])
        .collect();
    // Beyond the room: off the grid whatever the offset, and at its
    // edge, where the offset decides.
    pts.extend((0..20).map(|k| [9.0, -2.0 + 0.2 * k as f64]));
    pts.extend((0..20).map(|k| [-2.0 + 0.2 * k as f64, 3.3]));
    let guess = Pose::new(0.1, 0.0, 0.0);
    let mut scratch = SearchScratch::default();
    let (_, found) = grid
        .search(&pts, &guess, &cfg, Prior::NONE, &mut scratch)
        .expect("found");
    assert!(!scratch.cells.is_empty(), "no point needed clamping");
    let n_lin = (cfg.window_m / grid.res).ceil() as i64;
    let base = &grid.levels[0];
    let mut best = 0.0f64;
    for (ai, r) in scratch.rotated.iter().enumerate() {
        let (s, c) = r.yaw.sin_cos();
        for ox in -n_lin..=n_lin {
            for oy in -n_lin..=n_lin {
                let cand = Candidate {
                    angle: ai,
                    ox,
                    oy,
                    score: 0.0,
                };
                let fast = grid.score(0, &scratch, &cand, &Prior::NONE);
                let mut sum = 0u32;
                for p in &pts {
                    let x = guess.x + c * p[0] - s * p[1];
                    let y = guess.y + s * p[0] + c * p[1];
                    let cx = ((x - grid.origin[0]) / grid.res).floor() as i64 + ox;
                    let cy = ((y - grid.origin[1]) / grid.res).floor() as i64 + oy;
                    if (0..grid.w as i64).contains(&cx) && (0..grid.h as i64).contains(&cy) {
                        sum += base[cy as usize * grid.w + cx as usize] as u32;
                    }
                }
                let plain = sum as f64 / (255.0 * pts.len() as f64);
                assert!((fast - plain).abs() < 1e-12, "{fast} vs {plain}");
                best = best.max(plain);
            }
        }
    }
    assert!((found - best).abs() < 1e-12, "{found} vs {best}");
}
