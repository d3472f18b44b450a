use super::*;
use crate::pipeline::slam::PointKind;

/// A square room 6 m × 4 m with its lower-left corner at the origin, as
/// 360 returns from `robot` (map frame) in the robot's frame.
fn room(robot: &Pose) -> Vec<ScanPoint> {
    let (w, h) = (6.0, 4.0);
    (0..360)
        .filter_map(|k| {
            let a = robot.yaw + (k as f64).to_radians();
            let (s, c) = a.sin_cos();
            // The nearest wall along the beam.
            let mut best = f64::INFINITY;
            for (n, d) in [
                (c, 0.0 - robot.x),
                (c, w - robot.x),
                (s, 0.0 - robot.y),
                (s, h - robot.y),
            ] {
                if n.abs() > 1e-9 {
                    let t = d / n;
                    if t > 0.0 {
                        best = best.min(t);
                    }
                }
            }
            best.is_finite().then(|| {
                let p = robot.inverse_apply([robot.x + c * best, robot.y + s * best]);
                ScanPoint {
                    x: p[0] as f32,
                    y: p[1] as f32,
                    kind: PointKind::Lidar,
                }
            })
        })
        .collect()
}

fn scan<'a>(robot: Pose, points: &'a [ScanPoint]) -> MapScan<'a> {
    MapScan {
        t_s: 0.0,
        robot,
        lidar_mount: Pose::default(),
        slam_points: points,
        tempered: &[],
        hotspot_points: &[],
        hotspot_threshold_k: 373.15,
        smoke: &[],
        wifi_dbm: None,
        gas_ppm: &[],
    }
}

/// The cells [`walk_ray`] hands out, with their storage indices.
fn walk(g: &mut Grid, a: [f64; 2], b: [f64; 2]) -> Vec<([i32; 2], usize)> {
    let mut out = Vec::new();
    walk_ray(g, 0, a, b, None, |_, _, i| out.push(i));
    let (min, w) = (g.min(), g.size()[0]);
    out.into_iter()
        .map(|i| ([min[0] + (i % w) as i32, min[1] + (i / w) as i32], i))
        .collect()
}

#[test]
fn a_ray_crosses_every_cell_once_without_gaps() {
    let mut g = Grid::new(0.1, 1);
    let out = walk(&mut g, [0.05, 0.05], [1.23, 0.71]);
    assert_eq!(out.first().map(|w| w.0), Some([0, 0]));
    assert_eq!(out.last().map(|w| w.0), Some([12, 7]));
    for w in out.windows(2) {
        let d = (w[1].0[0] - w[0].0[0]).abs() + (w[1].0[1] - w[0].0[1]).abs();
        assert_eq!(d, 1, "{out:?}");
    }
    let out = walk(&mut g, [0.05, 0.05], [-0.55, 0.05]);
    assert_eq!(
        out.iter().map(|w| w.0).collect::<Vec<_>>(),
        (0..=6).map(|k| [-k, 0]).collect::<Vec<_>>()
    );
    // Along a diagonal through cell corners, and back down and left.
    let out = walk(&mut g, [1.25, 1.25], [0.35, 0.35]);
    assert_eq!(out.first().map(|w| w.0), Some([12, 12]));
    assert_eq!(out.last().map(|w| w.0), Some([3, 3]));
    assert_eq!(out.len(), 19);
}

#[test]
fn the_walls_of_a_room_are_occupied_and_its_floor_free() {
    let mut map = HazardMap::new(MapConfig::default());
    for (k, robot) in [Pose::new(2.0, 2.0, 0.3), Pose::new(4.0, 1.5, -1.0)]
        .iter()
        .enumerate()
    {
        let pts = room(robot);
        map.insert(k as u64, *robot, &scan(*robot, &pts));
    }
    let st = map.stitched().clone();
    let occ = st.layer("occupancy").expect("layer");
    let at = |x: f64, y: f64| {
        let (c, r) = st.cell_at([x, y]).expect("on the grid");
        occ.value[r * st.width + c]
    };
    // Inside the walls, just off them, and the floor.
    for (x, y) in [(0.0, 2.0), (5.99, 1.0), (3.0, 0.0), (3.0, 3.99)] {
        assert!(
            at(x + 0.01, y + 0.01).max(at(x - 0.01, y - 0.01)) > 0.7,
            "wall at {x},{y}"
        );
    }
    for (x, y) in [(1.0, 1.0), (3.0, 2.0), (5.0, 3.0)] {
        assert!(at(x, y) < 0.3, "floor at {x},{y}: {}", at(x, y));
    }
    // Beyond the walls nothing was seen.
    assert!(st.cell_at([-2.0, -2.0]).is_none() || at(-2.0, -2.0).is_nan());
    assert_eq!(map.restitches(), 1);
    map.stitched();
    assert_eq!(map.restitches(), 1, "nothing changed: no re-stitch");
}

#[test]
fn moving_a_submap_moves_its_cells_in_the_stitched_map() {
    let mut map = HazardMap::new(MapConfig::default());
    let robot = Pose::new(2.0, 2.0, 0.0);
    let pts = room(&robot);
    map.insert(7, Pose::default(), &scan(robot, &pts));
    let before = map.stitched().clone();
    // The graph moves submap 7 by 1 m along x and turns it 90°.
    let moved = Pose::new(1.0, 0.0, std::f64::consts::FRAC_PI_2);
    map.sync_poses([(7u64, &moved)]);
    let after = map.stitched().clone();
    assert_eq!(map.restitches(), 2);
    // The most occupied cell within a cell of `p` (a wall on a cell
    // boundary falls on either side).
    let occ = |st: &Stitched, p: [f64; 2]| {
        let mut best = f32::NAN;
        for dx in [-1.0, 0.0, 1.0] {
            for dy in [-1.0, 0.0, 1.0] {
                if let Some((c, r)) = st.cell_at([p[0] + dx * st.cell_m, p[1] + dy * st.cell_m]) {
                    best = best.max(st.layer("occupancy").expect("layer").value[r * st.width + c]);
                }
            }
        }
        best
    };
    // The wall x = 6 (0 < y < 4) goes to y = 6 + 0 after the turn: the
    // point (6, 1) maps to (1 - 1, 6) = (0, 6).
    assert!(occ(&before, [6.0, 1.05]) > 0.7);
    assert!(occ(&after, [-0.05, 6.0]) > 0.7);
    assert!(occ(&after, [6.0, 1.05]).is_nan() || occ(&after, [6.0, 1.05]) <= 0.5);
    // A submap the SLAM no longer reports is frozen where it was.
    map.sync_poses(std::iter::empty());
    assert!(map.submaps()[0].frozen);
}

#[test]
fn temperature_is_the_latest_and_the_hotspot_layer_rises_and_falls() {
    let mut map = HazardMap::new(MapConfig::default());
    map.keep_observations(true);
    let robot = Pose::default();
    let hot = [[2.05f32, 0.05, 0.5, 600.0], [2.05, 1.05, 0.5, 300.0]];
    let members = [0usize];
    let mut s = scan(robot, &[]);
    s.tempered = &hot;
    s.hotspot_points = &members;
    for _ in 0..3 {
        map.insert(0, Pose::default(), &s);
    }
    let st = map.stitched().clone();
    let get = |st: &Stitched, name: &str, p: [f64; 2]| {
        let (c, r) = st.cell_at(p).expect("on the grid");
        st.layer(name).expect("layer").value[r * st.width + c]
    };
    let v = get(&st, "temperature", [2.05, 0.05]);
    assert!((v - 326.85).abs() < 1e-3, "{v}");
    assert!(get(&st, "hotspot", [2.05, 0.05]) > 0.9);
    assert!(get(&st, "hotspot", [2.05, 1.05]) < 0.3);
    // The fire goes out: later frames see the cell cool.
    let cool = [[2.05f32, 0.05, 0.5, 290.0]];
    s.tempered = &cool;
    s.hotspot_points = &[];
    s.t_s = 10.0;
    for _ in 0..8 {
        map.insert(0, Pose::default(), &s);
    }
    let st = map.stitched().clone();
    assert!((get(&st, "temperature", [2.05, 0.05]) - 16.85).abs() < 1e-3);
    assert!(get(&st, "hotspot", [2.05, 0.05]) < 0.5);
    let c = st.cell_at([2.05, 0.05]).expect("cell");
    assert_eq!(
        st.layer("temperature").expect("layer").last_s[c.1 * st.width + c.0],
        10.0
    );
}

#[test]
fn readings_at_the_robot_are_observation_weighted_means() {
    let mut map = HazardMap::new(MapConfig::default());
    map.keep_observations(true);
    let robot = Pose::new(1.0, 1.0, 0.0);
    for v in [10.0f32, 20.0, 30.0] {
        let gas = [("acetone", v)];
        let mut s = scan(robot, &[]);
        s.gas_ppm = &gas;
        s.wifi_dbm = Some(-v);
        map.insert(0, Pose::default(), &s);
    }
    let st = map.stitched().clone();
    let (c, r) = st.cell_at([1.0, 1.0]).expect("cell");
    let i = r * st.width + c;
    assert!((st.layer("acetone").expect("layer").value[i] - 20.0).abs() < 1e-4);
    assert!((st.layer("wifi").expect("layer").value[i] + 20.0).abs() < 1e-4);
    assert_eq!(st.layer("acetone").expect("layer").count[i], 3);
    assert!(st.layer("propanol").expect("layer").value[i].is_nan());
}

/// A reading is placed once in the global map however its submap is
/// turned: in submaps at 37° and 90°, every reading along the robot's
/// path is one observation of a global cell, weighing its value in the
/// cell's mean (global cells sampling the submap's would read some
/// readings twice and miss others).
#[test]
fn readings_count_once_in_a_turned_submap() {
    for yaw in [0.65, std::f64::consts::FRAC_PI_2] {
        let mut map = HazardMap::new(MapConfig::default());
        map.keep_observations(true);
        let at = Pose::new(0.33, -0.21, yaw);
        let n = 60u32;
        for k in 0..n {
            let robot = at.compose(&Pose::new(
                0.1 * k as f64 + 0.05,
                0.05 + 0.01 * k as f64,
                0.0,
            ));
            let gas = [("acetone", k as f32)];
            let mut s = scan(robot, &[]);
            s.gas_ppm = &gas;
            map.insert(0, at, &s);
        }
        let st = map.stitched();
        let l = st.layer("acetone").expect("layer");
        assert_eq!(l.count.iter().sum::<u32>(), n, "yaw {yaw}");
        // Every reading's weight in the means: a cell holding two holds
        // their mean twice.
        let total: f32 = l
            .value
            .iter()
            .zip(&l.count)
            .filter(|(_, c)| **c > 0)
            .map(|(v, c)| v * *c as f32)
            .sum();
        let expected = (0..n).map(|k| k as f32).sum::<f32>();
        assert!((total - expected).abs() < 1e-2, "yaw {yaw}: {total}");
    }
}

#[test]
fn cropping_keeps_every_observed_cell_where_it_was() {
    let mut map = HazardMap::new(MapConfig::default());
    let robot = Pose::new(2.0, 2.0, 0.0);
    let pts = room(&robot);
    // A submap turned 45°: its rectangle's corners stitch unobserved.
    map.insert(0, Pose::new(0.0, 0.0, 0.8), &scan(robot, &pts));
    let full = map.stitched().clone();
    let crop = full.cropped();
    assert!(crop.width * crop.height < full.width * full.height);
    let occ = |st: &Stitched| st.layer("occupancy").expect("layer").value.clone();
    let (a, b) = (occ(&full), occ(&crop));
    assert_eq!(
        a.iter().filter(|v| !v.is_nan()).count(),
        b.iter().filter(|v| !v.is_nan()).count()
    );
    for (i, v) in b.iter().enumerate() {
        let p = [
            crop.origin[0] + ((i % crop.width) as f64 + 0.5) * crop.cell_m,
            crop.origin[1] + ((i / crop.width) as f64 + 0.5) * crop.cell_m,
        ];
        let (c, r) = full.cell_at(p).expect("inside");
        let w = a[r * full.width + c];
        assert!(v.is_nan() && w.is_nan() || *v == w);
    }
}

/// Two passes through a room, the second's submap started from a
/// drifted estimate (0.3 m, 0.25 m, 2.3° off) and its scans inserted
/// where that estimate put them: stitched before the correction, the
/// second pass's walls lie off the first's; once the graph moves the
/// submap to its corrected pose (a loop closure), the re-stitched walls
/// coincide, because the cells live in their submap's frame.
#[test]
fn after_a_loop_closure_the_two_passes_walls_coincide() {
    let mut map = HazardMap::new(MapConfig::default());
    let drift = Pose::new(0.3, 0.25, 0.04);
    let origin2 = Pose::new(3.0, 2.0, 1.0);
    let route = [
        Pose::new(1.0, 1.0, 0.0),
        Pose::new(3.0, 2.0, 0.5),
        Pose::new(5.0, 3.0, 1.0),
        Pose::new(4.0, 1.0, 2.0),
    ];
    for robot in &route {
        let pts = room(robot);
        map.insert(1, Pose::default(), &scan(*robot, &pts));
        // The second pass: the same places, believed `drift` away.
        let believed = drift.compose(robot);
        map.insert(2, drift.compose(&origin2), &scan(believed, &pts));
    }
    let (pass1, pass2) = (vec![1u64], vec![2u64]);
    let before_poses: Vec<(u64, Pose)> = map.submaps().iter().map(|s| (s.id, s.pose)).collect();
    let corrected = [(1u64, Pose::default()), (2u64, origin2)];
    map.sync_poses(corrected.iter().map(|(id, p)| (*id, p)));
    let first_pose = before_poses;
    let layers = map.layers().to_vec();
    let stitch_of = |ids: &[u64], initial: bool| {
        let subs: Vec<MapSubmap> = map
            .submaps()
            .iter()
            .filter(|s| ids.contains(&s.id))
            .map(|s| {
                let mut s = s.clone();
                if initial {
                    s.pose = first_pose
                        .iter()
                        .find(|(id, _)| *id == s.id)
                        .expect("seen")
                        .1;
                }
                s
            })
            .collect();
        let mut out = Stitched::default();
        stitch::stitch(&subs, &layers, 0.1, &mut out);
        out
    };
    // Of the second pass's wall cells, the share within a cell of a
    // first-pass wall cell.
    let coincide = |initial: bool| {
        let (a, b) = (stitch_of(&pass1, initial), stitch_of(&pass2, initial));
        let occ_a = &a.layer("occupancy").expect("layer").value;
        let occ_b = &b.layer("occupancy").expect("layer").value;
        let (mut n, mut hit) = (0, 0);
        for (i, &v) in occ_b.iter().enumerate() {
            let p = [
                b.origin[0] + ((i % b.width) as f64 + 0.5) * b.cell_m,
                b.origin[1] + ((i / b.width) as f64 + 0.5) * b.cell_m,
            ];
            if v.is_nan() || v < 0.65 {
                continue;
            }
            n += 1;
            let near = (-1..=1).any(|dy| {
                (-1..=1).any(|dx| {
                    a.cell_at([p[0] + dx as f64 * a.cell_m, p[1] + dy as f64 * a.cell_m])
                        .is_some_and(|(c, r)| occ_a[r * a.width + c] >= 0.65)
                })
            });
            hit += usize::from(near);
        }
        hit as f64 / n.max(1) as f64
    };
    let (before, after) = (coincide(true), coincide(false));
    eprintln!("second pass's walls on the first's: before {before:.3}, after {after:.3}");
    assert!(after >= 0.9, "{after}");
    assert!(after > before + 0.2, "before {before}, after {after}");
}

#[test]
fn bad_values_add_nothing_and_grow_nothing() {
    let mut map = HazardMap::new(MapConfig::default());
    let far = [
        ScanPoint {
            x: f32::NAN,
            y: 0.0,
            kind: PointKind::Lidar,
        },
        ScanPoint {
            x: 1e30,
            y: 1e30,
            kind: PointKind::Radar,
        },
    ];
    let hot = [[f32::INFINITY, 0.0, 0.0, 500.0], [1.0, 1.0, 0.0, f32::NAN]];
    let mut s = scan(Pose::default(), &far);
    s.tempered = &hot;
    map.insert(0, Pose::default(), &s);
    map.insert(
        1,
        Pose::new(f64::NAN, 0.0, 0.0),
        &scan(Pose::default(), &[]),
    );
    assert_eq!(map.submaps().len(), 1);
    // Only the robot's own cell (the readings' place) was asked for.
    assert!(map.cells() < 100 * 100, "{}", map.cells());
    let st = map.stitched();
    assert!(
        st.layer("occupancy")
            .expect("layer")
            .value
            .iter()
            .all(|v| v.is_nan())
    );
}

/// Reading only the part of each layer its observations were announced
/// in gives the same stitched map as reading every cell, with submaps
/// turned, moved and holding readings at a few places only.
#[test]
fn stitching_within_the_layers_bounds_reads_every_observation() {
    let mut map = HazardMap::new(MapConfig::default());
    map.keep_observations(true);
    for (k, (robot, at)) in [
        (Pose::new(2.0, 2.0, 0.3), Pose::new(0.0, 0.0, 0.0)),
        (Pose::new(4.0, 1.5, -1.0), Pose::new(0.2, -0.1, 0.7)),
        (Pose::new(3.0, 3.0, 2.0), Pose::new(-0.3, 0.4, -2.5)),
    ]
    .iter()
    .enumerate()
    {
        let pts = room(robot);
        let gas = [("acetone", 10.0 * (k + 1) as f32)];
        let smoke: Vec<SmokeBeam> = (0..90)
            .map(|b| SmokeBeam {
                bearing: b as f32 * 0.07 - 3.1,
                range_m: 2.5,
                lrr: 0.6,
            })
            .collect();
        let mut s = scan(*robot, &pts);
        s.gas_ppm = &gas;
        s.wifi_dbm = Some(-40.0 - k as f32);
        s.smoke = &smoke;
        map.insert(k as u64, *at, &s);
    }
    let bounded = map.stitched().clone();
    let wifi = map.layers().iter().position(|l| l.name == "wifi");
    let submap = &map.submaps()[0].grid;
    let b = wifi
        .and_then(|k| submap.layers[k].bounds)
        .expect("announced");
    assert_eq!(b.0, b.1, "one reading: one cell");
    let mut all: Vec<MapSubmap> = map.submaps().to_vec();
    for sm in &mut all {
        for l in &mut sm.grid.layers {
            l.bounds = None;
        }
    }
    let mut every = Stitched {
        observations: true,
        ..Stitched::default()
    };
    stitch::stitch_in(&all, map.layers(), stitch::Frame::of(&bounded), &mut every);
    assert_same_bits(&bounded, &every);
}

/// Placing only the samples on each sampled layer's marked tiles
/// ([`tiles::Tiles`]) gives the same stitched map, bit for bit, as
/// placing every sample within the layers' bounds: submaps turned every
/// which way (a quarter turn's half included), global cells of the
/// submaps' size and of others, and beams sparse enough that most tiles
/// within the bounds are left unmarked.
#[test]
fn stitching_only_the_marked_tiles_reads_every_observation() {
    // Tiles of 20 cm: a star of 10 beams crosses few of a room's.
    let cfg = MapConfig {
        cell_m: 0.025,
        ..MapConfig::default()
    };
    let mut map = HazardMap::new(cfg.clone());
    let yaws = [0.0, 0.3, std::f64::consts::FRAC_PI_4, 2.0, -2.5, 3.1];
    for (k, yaw) in yaws.iter().enumerate() {
        let at = Pose::new(0.3 * k as f64, -0.2 * k as f64, *yaw);
        for j in 0..3 {
            let robot = Pose::new(1.5 + j as f64, 1.0 + 0.5 * j as f64, 0.4 * j as f64 + yaw);
            let pts: Vec<ScanPoint> = room(&robot).into_iter().step_by(36).collect();
            let tempered: Vec<[f32; 4]> = pts
                .iter()
                .enumerate()
                .map(|(i, p)| [p.x, p.y, 0.0, if i % 5 == 0 { 500.0 } else { 293.0 }])
                .collect();
            let hot: Vec<usize> = (0..tempered.len()).filter(|i| i % 5 == 0).collect();
            let smoke: Vec<SmokeBeam> = pts
                .iter()
                .map(|p| SmokeBeam {
                    bearing: p.y.atan2(p.x),
                    range_m: p.x.hypot(p.y),
                    lrr: 0.7,
                })
                .collect();
            let mut s = scan(robot, &pts);
            s.t_s = (k * 3 + j) as f64;
            s.tempered = &tempered;
            s.hotspot_points = &hot;
            s.smoke = &smoke;
            map.insert(k as u64, at, &s);
        }
    }
    let marked = map.submaps().to_vec();
    // Not a vacuous comparison: most of the bounds' tiles unmarked in
    // the layers sampled (the others are placed cell by cell).
    for sm in &marked {
        for name in ["occupancy", "smoke"] {
            let k = map.layers().iter().position(|l| l.name == name);
            let l = &sm.grid.layers[k.expect("layer")];
            let (lo, hi) = l.bounds.expect("announced");
            let within = ((hi[0] >> 3) - (lo[0] >> 3) + 1) * ((hi[1] >> 3) - (lo[1] >> 3) + 1);
            let mut n = 0;
            l.tiles.each(|_| n += 1);
            assert!(
                !l.tiles.all() && 0 < n && n * 2 < within,
                "{name}: {n} of {within}"
            );
        }
    }
    let mut every = marked.clone();
    for sm in &mut every {
        for l in &mut sm.grid.layers {
            // A cell off the tiles: any tile may hold an observation.
            l.tiles.mark([i32::MAX / 2, 0]);
            assert!(l.tiles.all());
        }
    }
    for cell in [cfg.cell_m, 0.03, 0.07] {
        let mut a = Stitched {
            observations: true,
            ..Stitched::default()
        };
        let mut b = a.clone();
        stitch::stitch(&marked, map.layers(), cell, &mut a);
        stitch::stitch(&every, map.layers(), cell, &mut b);
        assert_same_bits(&a, &b);
        // Both ways of placing: `marked`'s with two layers in one pass
        // over the union of their tiles (`every`'s mark every tile, and
        // each layer is placed alone).
        let frame = stitch::Frame::of(&a);
        let paired = stitch::pairs(&marked, map.layers())
            .into_iter()
            .filter_map(|g| <[usize; 2]>::try_from(g).ok())
            .filter(|&k| {
                marked.iter().any(|sm| {
                    let b = stitch::global_box(sm, &a);
                    place::Pair::new(sm, k, &frame, b).is_some()
                })
            })
            .count();
        assert!(paired > 0, "no layers placed together at {cell} m");
        assert!(
            stitch::pairs(&every, map.layers())
                .iter()
                .all(|g| g.len() == 1)
        );
        for name in ["occupancy", "smoke", "temperature", "hotspot"] {
            let l = a.layer(name).expect("layer");
            assert!(l.value.iter().any(|v| !v.is_nan()), "{name} at {cell} m");
        }
    }
}

/// Two stitched maps of one frame hold the same bits in every cell of
/// every layer (NaN equal to NaN).
fn assert_same_bits(a: &Stitched, b: &Stitched) {
    assert_eq!(stitch::Frame::of(a), stitch::Frame::of(b));
    assert_eq!(a.layers.len(), b.layers.len());
    assert_eq!(a.observations, b.observations);
    let same = |a: &[f32], b: &[f32]| {
        a.len() == b.len()
            && a.iter()
                .zip(b)
                .all(|(x, y)| x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan()))
    };
    let kept = a.observations;
    for (a, b) in a.layers.iter().zip(&b.layers) {
        let observed = a.value.iter().any(|v| !v.is_nan());
        if kept && observed {
            assert_eq!(a.count.len(), a.value.len(), "{}: no counts", a.name);
        }
        if !kept {
            assert!(a.count.is_empty() && a.last_s.is_empty(), "{}", a.name);
        }
        assert_eq!(a.count.len(), b.count.len(), "{}", a.name);
        let differs = a.count.iter().zip(&b.count).position(|(x, y)| x != y);
        assert_eq!(differs, None, "{}: counts differ", a.name);
        assert!(same(&a.value, &b.value), "{}: values differ", a.name);
        assert!(same(&a.last_s, &b.last_s), "{}: times differ", a.name);
    }
}

/// Re-stitching only the cells of the submaps that changed (scans added
/// to the newest, a submap moved, a new one begun, a layer first
/// observed), or, after a loop closure that moves them all, only the
/// cells they covered or cover, gives after every step the map a whole
/// stitch of the same frame gives: with the re-stitcher's own choice of
/// which, and taking the partial one whenever it can.
#[test]
fn restitching_what_changed_is_a_whole_restitch() {
    let (whole, kept, partial) = restitch_steps(true, true);
    assert!(partial >= 6, "{whole} whole, {partial} partial");
    assert!(
        whole >= 2,
        "the first stitch and the first readings: {whole}"
    );
    assert!(kept >= 2, "the loop closures in the kept frame: {kept}");
    let (whole, kept, _) = restitch_steps(false, true);
    assert!(kept >= 2, "the loop closures in the kept frame: {kept}");
    assert!(whole >= 3, "{whole} whole");
    // And a map of values only (the daemon's).
    let (_, kept, partial) = restitch_steps(true, false);
    assert!(kept >= 2 && partial >= 6, "{kept} kept, {partial} partial");
}

/// The steps of [`restitching_what_changed_is_a_whole_restitch`], each
/// checked, with the observations and times kept or values only; the
/// (whole, kept, partial) re-stitches done.
fn restitch_steps(prefer_partial: bool, observations: bool) -> (u64, u64, u64) {
    let mut map = HazardMap::new(MapConfig::default());
    map.keep_observations(observations);
    map.restitcher.prefer_partial = prefer_partial;
    let smoke: Vec<SmokeBeam> = (0..60)
        .map(|b| SmokeBeam {
            bearing: b as f32 * 0.1 - 3.0,
            range_m: 1.5 + (b % 7) as f32 * 0.2,
            lrr: 0.3 + (b % 5) as f32 * 0.1,
        })
        .collect();
    let check = |map: &mut HazardMap| {
        let got = map.stitched().clone();
        let frame = stitch::Frame::of(&got);
        let mut whole = Stitched {
            observations,
            ..Stitched::default()
        };
        stitch::stitch_in(map.submaps(), map.layers(), frame, &mut whole);
        assert_same_bits(&got, &whole);
        // Keeping the observations changes no value.
        let mut other = Stitched {
            observations: !observations,
            ..Stitched::default()
        };
        stitch::stitch_in(map.submaps(), map.layers(), frame, &mut other);
        let values = |st: &Stitched| {
            let mut st = st.clone();
            st.observations = false;
            for l in &mut st.layers {
                l.count.clear();
                l.last_s.clear();
            }
            st
        };
        assert_same_bits(&values(&got), &values(&other));
    };
    // Submap k at `at`, the robot at `robot`: scans along the room.
    let steps: [(u64, Pose, Pose, bool); 9] = [
        (0, Pose::new(0.0, 0.0, 0.0), Pose::new(1.0, 1.0, 0.1), false),
        (0, Pose::new(0.0, 0.0, 0.0), Pose::new(1.5, 1.2, 0.4), false),
        (
            1,
            Pose::new(0.3, -0.2, 0.5),
            Pose::new(2.5, 1.5, -0.6),
            true,
        ),
        (
            1,
            Pose::new(0.3, -0.2, 0.5),
            Pose::new(3.0, 2.0, 1.2),
            false,
        ),
        (1, Pose::new(0.3, -0.2, 0.5), Pose::new(3.5, 2.5, 2.0), true),
        (
            2,
            Pose::new(-0.4, 0.3, -1.0),
            Pose::new(4.5, 2.0, 2.8),
            false,
        ),
        (
            2,
            Pose::new(-0.4, 0.3, -1.0),
            Pose::new(5.0, 1.0, -2.0),
            true,
        ),
        (
            2,
            Pose::new(-0.4, 0.3, -1.0),
            Pose::new(5.2, 3.0, 0.0),
            false,
        ),
        (
            2,
            Pose::new(-0.4, 0.3, -1.0),
            Pose::new(4.0, 3.5, 1.0),
            false,
        ),
    ];
    for (n, (id, at, robot, readings)) in steps.iter().enumerate() {
        let pts = room(robot);
        let gas = [("acetone", 5.0 + n as f32)];
        let mut s = scan(*robot, &pts);
        s.t_s = n as f64;
        s.smoke = &smoke;
        if *readings {
            s.gas_ppm = &gas;
            s.wifi_dbm = Some(-50.0 + n as f32);
        }
        map.insert(*id, *at, &s);
        check(&mut map);
        if n == 4 {
            // A small correction of the first submap (a loop closure
            // that moves one).
            let moved = Pose::new(0.05, -0.03, 0.02);
            map.sync_poses([(0u64, &moved)]);
            check(&mut map);
        }
    }
    // A loop closure that moves every submap: a whole re-stitch in the
    // kept frame, then another back (cells covered before, not now, must
    // come out unobserved).
    for (n, (dx, dyaw)) in [(0.8, 0.02), (-0.8, -0.02), (0.8, 0.02)]
        .into_iter()
        .enumerate()
    {
        let moved: Vec<(u64, Pose)> = map
            .submaps()
            .iter()
            .map(|s| {
                let p = s.pose;
                (s.id, Pose::new(p.x + dx, p.y - dx, p.yaw + dyaw))
            })
            .collect();
        map.sync_poses(moved.iter().map(|(id, p)| (*id, p)));
        check(&mut map);
        if n == 0 {
            // Between closures, a submap grows (a partial re-stitch), so
            // the next closure must reset what it added. (The room seen
            // from 5 m further: walls where none was.)
            let pts = room(&Pose::new(1.0, 1.0, 0.0));
            let mut s = scan(Pose::new(6.0, 1.0, 0.0), &pts);
            s.t_s = 20.0;
            map.insert(0, map.submaps()[0].pose, &s);
            check(&mut map);
        }
    }
    let (whole, kept, partial) = map.restitch_kinds();
    assert_eq!(whole + partial, map.restitches());
    (whole, kept, partial)
}

/// A scan's smoke beams count once in each cell they cross: next to the
/// robot all 90 of them cross its cell, one observation a scan.
#[test]
fn a_scans_smoke_counts_once_a_cell() {
    let mut map = HazardMap::new(MapConfig::default());
    map.keep_observations(true);
    let robot = Pose::new(1.0, 1.0, 0.0);
    let smoke: Vec<SmokeBeam> = (0..90)
        .map(|b| SmokeBeam {
            bearing: b as f32 * 0.07 - 3.1,
            range_m: 2.0,
            lrr: if b == 0 { 0.2 } else { 0.8 },
        })
        .collect();
    for _ in 0..2 {
        let mut s = scan(robot, &[]);
        s.smoke = &smoke;
        map.insert(0, Pose::default(), &s);
    }
    let st = map.stitched();
    let (c, r) = st.cell_at([1.05, 1.05]).expect("cell");
    let l = st.layer("smoke").expect("layer");
    assert_eq!(l.count[r * st.width + c], 2);
    // The first beam's, both times.
    assert!((l.value[r * st.width + c] - 0.2).abs() < 1e-6);
    // Far out the beams part: 2 m along the last one, its own value.
    let (c, r) = st
        .cell_at([
            1.0 + 1.9 * (89.0f64 * 0.07 - 3.1).cos(),
            1.0 + 1.9 * (89.0f64 * 0.07 - 3.1).sin(),
        ])
        .expect("cell");
    assert!((l.value[r * st.width + c] - 0.8).abs() < 1e-6);
}

/// The stitch's own exp is libm's to a few ulp over every log-odds a
/// map holds, and saturates (a probability of 0 or 1) beyond ±87.
#[test]
fn the_stitchs_exp_is_libms_to_a_few_ulp() {
    let mut worst = 0.0f64;
    for k in -870_000..=870_000 {
        let x = k as f32 * 1e-4;
        let want = (x as f64).exp();
        let got = finish::exp(x) as f64;
        worst = worst.max((got - want).abs() / want);
    }
    assert!(
        worst < 4.0 * f32::EPSILON as f64,
        "relative error {worst:e}"
    );
    let p = |l: f32| 1.0 - 1.0 / (1.0 + finish::exp(l));
    assert_eq!((p(-1e4), p(1e4)), (0.0, 1.0));
    assert!((p(0.0) - 0.5).abs() < 1e-7);
}
