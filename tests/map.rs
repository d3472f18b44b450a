//! The hazard map's acceptance on simulated scenes (issue #16), through
//! the files `hazardd map` writes: the occupancy export read back as ROS
//! map_server reads it (a loader written here: YAML keys, P5 PGM,
//! `negate: 0`, the two thresholds) against the scenario's walls and boxes
//! rasterised at the map's cell size; the NPY layout; the temperature and
//! hotspot layers at the heated targets. Run with `--release` (README).

use std::path::Path;

use hazardd::config::Config;
use hazardd::offline::eval::EvalOptions;
use hazardd::sim::scenario::Scenario;

/// A map as map_server loads it: per cell (row 0 at the lowest y), +1
/// occupied, 0 free, −1 unknown.
struct RosMap {
    resolution: f64,
    origin: [f64; 2],
    width: usize,
    height: usize,
    cells: Vec<i8>,
}

fn load_ros_map(yaml: &Path) -> RosMap {
    let text = std::fs::read_to_string(yaml).expect("yaml");
    let key = |k: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix(&format!("{k}:")))
            .map(str::trim)
            .unwrap_or_else(|| panic!("{k} missing in {text}"))
            .to_string()
    };
    let resolution: f64 = key("resolution").parse().expect("resolution");
    let origin: Vec<f64> = key("origin")
        .trim_matches(|c| c == '[' || c == ']')
        .split(',')
        .map(|v| v.trim().parse().expect("origin"))
        .collect();
    assert_eq!(origin.len(), 3);
    let negate: u8 = key("negate").parse().expect("negate");
    assert_eq!(negate, 0);
    let occ_t: f64 = key("occupied_thresh").parse().expect("occupied_thresh");
    let free_t: f64 = key("free_thresh").parse().expect("free_thresh");
    let image = yaml.with_file_name(key("image"));
    let pgm = std::fs::read(&image).expect("pgm");
    // "P5\n<w> <h>\n255\n" then the pixels, top row first.
    let mut fields = Vec::new();
    let mut at = 0;
    while fields.len() < 4 {
        while pgm[at].is_ascii_whitespace() {
            at += 1;
        }
        let start = at;
        while !pgm[at].is_ascii_whitespace() {
            at += 1;
        }
        fields.push(String::from_utf8(pgm[start..at].to_vec()).expect("header"));
    }
    at += 1;
    assert_eq!(fields[0], "P5");
    let (width, height): (usize, usize) = (fields[1].parse().unwrap(), fields[2].parse().unwrap());
    assert_eq!(fields[3], "255");
    let px = &pgm[at..];
    assert_eq!(px.len(), width * height);
    let mut cells = vec![-1i8; width * height];
    for r in 0..height {
        for c in 0..width {
            // map_server: p = (255 − v) / 255 with negate 0; the image's
            // first row is the map's last.
            let v = px[(height - 1 - r) * width + c] as f64;
            let p = (255.0 - v) / 255.0;
            cells[r * width + c] = if p > occ_t {
                1
            } else if p < free_t {
                0
            } else {
                -1
            };
        }
    }
    RosMap {
        resolution,
        origin: [origin[0], origin[1]],
        width,
        height,
        cells,
    }
}

/// A float32 NPY of shape (h, w), C order.
fn load_npy(path: &Path) -> (usize, usize, Vec<f32>) {
    let b = std::fs::read(path).expect("npy");
    assert_eq!(&b[..8], b"\x93NUMPY\x01\x00");
    let hl = u16::from_le_bytes([b[8], b[9]]) as usize;
    assert_eq!((10 + hl) % 64, 0, "data aligned");
    let header = std::str::from_utf8(&b[10..10 + hl]).expect("header");
    assert!(header.contains("'descr': '<f4'") && header.contains("'fortran_order': False"));
    let shape = header
        .split("'shape': (")
        .nth(1)
        .and_then(|s| s.split(')').next())
        .expect("shape");
    let dims: Vec<usize> = shape
        .split(',')
        .filter(|s| !s.trim().is_empty())
        .map(|s| s.trim().parse().expect("dim"))
        .collect();
    let data: Vec<f32> = b[10 + hl..]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    assert_eq!(data.len(), dims[0] * dims[1]);
    (dims[0], dims[1], data)
}

/// Whether segments a–b and c–d cross.
fn crosses(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> bool {
    let side = |o: [f64; 2], p: [f64; 2], q: [f64; 2]| {
        (p[0] - o[0]) * (q[1] - o[1]) - (p[1] - o[1]) * (q[0] - o[0])
    };
    let (d1, d2) = (side(c, d, a), side(c, d, b));
    let (d3, d4) = (side(a, b, c), side(a, b, d));
    d1 * d2 < 0.0 && d3 * d4 < 0.0
}

/// Every cell the scenario's walls and box outlines pass through
/// (sampled at a fifth of a cell) where the robot could see them from
/// somewhere on its path (the truth, every 0.5 s: a wall behind the
/// workbench is never observed, by any map), and every cell within a cell
/// of any obstacle (walls, boxes, heat sources and people: what is not
/// free).
fn rasterise(s: &Scenario, m: &RosMap, duration_s: f64) -> (Vec<bool>, Vec<bool>) {
    let lidar = s.sensors.lidar.mount.pose();
    let path: Vec<[f64; 2]> = (0..(duration_s * 2.0) as usize)
        .map(|k| {
            let p = hazardd::sim::sensors::pose_at(s, k as f64 * 0.5).compose(&lidar);
            [p.x, p.y]
        })
        .collect();
    let mut wall = vec![false; m.width * m.height];
    let mut solid = vec![false; m.width * m.height];
    let cell = |p: [f64; 2]| {
        let c = ((p[0] - m.origin[0]) / m.resolution).floor();
        let r = ((p[1] - m.origin[1]) / m.resolution).floor();
        (c >= 0.0 && r >= 0.0 && (c as usize) < m.width && (r as usize) < m.height)
            .then_some((c as usize, r as usize))
    };
    let mut segments: Vec<([f64; 2], [f64; 2])> = s.walls.iter().map(|w| (w.from, w.to)).collect();
    for b in &s.boxes {
        let (hx, hy) = (b.size[0] / 2.0, b.size[1] / 2.0);
        let c = b.center;
        let k = [
            [c[0] - hx, c[1] - hy],
            [c[0] + hx, c[1] - hy],
            [c[0] + hx, c[1] + hy],
            [c[0] - hx, c[1] + hy],
        ];
        for i in 0..4 {
            segments.push((k[i], k[(i + 1) % 4]));
        }
    }
    let mark_solid = |p: [f64; 2], solid: &mut Vec<bool>| {
        if let Some((c, r)) = cell(p) {
            for dr in -1i64..=1 {
                for dc in -1i64..=1 {
                    let (cc, rr) = (c as i64 + dc, r as i64 + dr);
                    if cc >= 0 && rr >= 0 && (cc as usize) < m.width && (rr as usize) < m.height {
                        solid[rr as usize * m.width + cc as usize] = true;
                    }
                }
            }
        }
    };
    for (i, &(a, b)) in segments.iter().enumerate() {
        let n = (((b[0] - a[0]).hypot(b[1] - a[1]) / m.resolution) * 5.0).ceil() as usize;
        for k in 0..=n {
            let t = k as f64 / n.max(1) as f64;
            let p = [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t];
            mark_solid(p, &mut solid);
            let seen = path.iter().any(|&r| {
                // Stop just short of p, so its own segment does not hide it.
                let d = (p[0] - r[0]).hypot(p[1] - r[1]).max(1e-9);
                let q = [
                    p[0] - (p[0] - r[0]) / d * 0.02,
                    p[1] - (p[1] - r[1]) / d * 0.02,
                ];
                segments
                    .iter()
                    .enumerate()
                    .all(|(j, &(c, e))| j == i || !crosses(r, q, c, e))
            });
            if let (true, Some((c, r))) = (seen, cell(p)) {
                wall[r * m.width + c] = true;
            }
        }
    }
    for h in &s.heat_sources {
        let n = 64;
        for k in 0..n {
            let a = k as f64 / n as f64 * std::f64::consts::TAU;
            for f in [0.0, 0.5, 1.0] {
                let r = h.radius_m * f;
                mark_solid(
                    [h.center[0] + r * a.cos(), h.center[1] + r * a.sin()],
                    &mut solid,
                );
            }
        }
    }
    (wall, solid)
}

/// (share of wall cells with an occupied cell within one cell, share of
/// observed free-space cells marked occupied).
fn overlap(s: &Scenario, m: &RosMap, duration_s: f64) -> (f64, f64) {
    let (wall, solid) = rasterise(s, m, duration_s);
    let (mut walls, mut hit) = (0usize, 0usize);
    let (mut free, mut false_occ) = (0usize, 0usize);
    for r in 0..m.height {
        for c in 0..m.width {
            let i = r * m.width + c;
            if wall[i] {
                walls += 1;
                let near = (r.saturating_sub(1)..=(r + 1).min(m.height - 1)).any(|rr| {
                    (c.saturating_sub(1)..=(c + 1).min(m.width - 1))
                        .any(|cc| m.cells[rr * m.width + cc] == 1)
                });
                hit += usize::from(near);
            } else if !solid[i] && m.cells[i] != -1 {
                free += 1;
                false_occ += usize::from(m.cells[i] == 1);
            }
        }
    }
    (
        hit as f64 / walls.max(1) as f64,
        false_occ as f64 / free.max(1) as f64,
    )
}

fn build(scenario: &str, duration_s: f64, lidar_only: bool, dir: &Path) -> Scenario {
    build_out(scenario, duration_s, lidar_only, dir).0
}

fn build_out(
    scenario: &str,
    duration_s: f64,
    lidar_only: bool,
    dir: &Path,
) -> (Scenario, hazardd::offline::map::MapOut) {
    let s = Scenario::load(Path::new(scenario)).expect("scenario");
    let o = EvalOptions {
        lidar_only,
        ..EvalOptions::new(1, duration_s)
    };
    let out = hazardd::offline::map::run(&s, &Config::default(), &o, dir).expect("map");
    eprintln!(
        "{scenario} lidar_only={lidar_only}: {}",
        serde_json::to_string(&out).unwrap()
    );
    (s, out)
}

/// The foggy workshop's two circles, fused, built once for every test.
fn workshop() -> &'static (tempfile::TempDir, Scenario, hazardd::offline::map::MapOut) {
    static BUILT: std::sync::OnceLock<(
        tempfile::TempDir,
        Scenario,
        hazardd::offline::map::MapOut,
    )> = std::sync::OnceLock::new();
    BUILT.get_or_init(|| {
        let tmp = tempfile::tempdir().unwrap();
        let (s, out) = build_out(
            "config/scenarios/foggy-workshop.toml",
            72.0,
            false,
            tmp.path(),
        );
        (tmp, s, out)
    })
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "release only: cargo test --release --test map"
)]
fn the_occupancy_export_overlaps_the_walls_in_dense_fog_and_beats_lidar_only() {
    let tmp = tempfile::tempdir().unwrap();
    let lidar = tmp.path().join("lidar");
    build("config/scenarios/foggy-workshop.toml", 72.0, true, &lidar);
    let (dir, s, _) = workshop();
    let fused = dir.path().to_path_buf();
    let m = load_ros_map(&fused.join("occupancy.yaml"));
    assert!((m.resolution - Config::default().map.cell_m).abs() < 1e-12);
    let (walls, false_occ) = overlap(s, &m, 72.0);
    let l = load_ros_map(&lidar.join("occupancy.yaml"));
    let (l_walls, l_false) = overlap(s, &l, 72.0);
    eprintln!(
        "workshop, dense fog: fused walls {walls:.3}, free marked occupied {false_occ:.4}; LiDAR-only {l_walls:.3}, {l_false:.4}"
    );
    assert!(walls >= 0.95, "{walls}");
    assert!(false_occ <= 0.02, "{false_occ}");
    assert!(
        l_false > 2.0 * false_occ && l_false > false_occ + 0.005,
        "LiDAR-only must be measurably worse: {l_false} vs {false_occ}"
    );
    // The NPY is the same grid, row 0 at the lowest y, the PGM drawn
    // top-down from it.
    let (h, w, occ) = load_npy(&fused.join("occupancy.npy"));
    assert_eq!((h, w), (m.height, m.width));
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(fused.join("map.json")).unwrap()).unwrap();
    assert_eq!(meta["width"].as_u64(), Some(w as u64));
    assert_eq!(meta["height"].as_u64(), Some(h as u64));
    assert!((meta["origin"][0].as_f64().unwrap() - m.origin[0]).abs() < 1e-9);
    let mut checked = 0;
    for (i, &v) in occ.iter().enumerate() {
        let ros = m.cells[i];
        if v.is_nan() {
            assert_eq!(ros, -1);
        } else if v > 0.7 {
            assert_eq!(ros, 1);
            checked += 1;
        } else if v < 0.15 {
            assert_eq!(ros, 0);
        }
    }
    assert!(checked > 100);
    let names: Vec<&str> = meta["layers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l["name"].as_str().unwrap())
        .collect();
    for n in ["occupancy", "temperature", "smoke", "wifi", "hotspot"] {
        assert!(names.contains(&n), "{names:?}");
        assert!(fused.join(format!("{n}.png")).is_file());
    }
    // The prediction ([predict], on by default) beside the map's layers,
    // on the same grid.
    for n in [
        "smoke.predicted_T1",
        "smoke.predicted_T3",
        "temperature.predicted_T3",
    ] {
        assert!(names.contains(&n), "{names:?}");
        let (ph, pw, _) = load_npy(&fused.join(format!("{n}.npy")));
        assert_eq!((ph, pw), (h, w), "{n}");
    }
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "release only: cargo test --release --test map"
)]
fn the_fire_demo_map_overlaps_its_walls() {
    let tmp = tempfile::tempdir().unwrap();
    let s = build("config/scenarios/fire-demo.toml", 30.0, false, tmp.path());
    let m = load_ros_map(&tmp.path().join("occupancy.yaml"));
    let (walls, false_occ) = overlap(&s, &m, 30.0);
    eprintln!("fire demo: walls {walls:.3}, free marked occupied {false_occ:.4}");
    assert!(walls >= 0.95, "{walls}");
    assert!(false_occ <= 0.02, "{false_occ}");
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "release only: cargo test --release --test map"
)]
fn the_temperature_and_hotspot_layers_are_hot_at_the_targets_only() {
    let (tmp, s, out) = workshop();
    // One region of the hotspot layer per heated target, at it.
    let hot_targets: Vec<_> = s
        .heat_sources
        .iter()
        .filter(|t| t.temperature_c >= Config::default().perception.hotspot_threshold_c)
        .collect();
    eprintln!("hotspot-layer regions: {:?}", out.hotspots);
    assert_eq!(out.hotspots.len(), hot_targets.len(), "{:?}", out.hotspots);
    for t in &hot_targets {
        let d = out
            .hotspots
            .iter()
            .map(|r| (r.position[0] - t.center[0]).hypot(r.position[1] - t.center[1]))
            .fold(f64::INFINITY, f64::min);
        assert!(d < 0.3, "{} is {d} m from the nearest region", t.name);
    }
    let (h, w, temp) = load_npy(&tmp.path().join("temperature.npy"));
    let (_, _, hot) = load_npy(&tmp.path().join("hotspot.npy"));
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(tmp.path().join("map.json")).unwrap())
            .unwrap();
    let cell = meta["cell_m"].as_f64().unwrap();
    let origin = [
        meta["origin"][0].as_f64().unwrap(),
        meta["origin"][1].as_f64().unwrap(),
    ];
    let centre = |i: usize| {
        let (r, c) = (i / w, i % w);
        [
            origin[0] + (c as f64 + 0.5) * cell,
            origin[1] + (r as f64 + 0.5) * cell,
        ]
    };
    assert_eq!(temp.len(), h * w);
    let threshold = Config::default().perception.hotspot_threshold_c;
    let near = |i: usize, d: f64| {
        s.heat_sources.iter().any(|t| {
            let p = centre(i);
            (p[0] - t.center[0]).hypot(p[1] - t.center[1]) <= t.radius_m + d
        })
    };
    for t in s
        .heat_sources
        .iter()
        .filter(|t| t.temperature_c >= threshold)
    {
        let around = |i: usize| {
            let p = centre(i);
            (p[0] - t.center[0]).hypot(p[1] - t.center[1]) <= t.radius_m + 0.3
        };
        let t_max = (0..temp.len())
            .filter(|&i| around(i) && temp[i].is_finite())
            .map(|i| temp[i])
            .fold(f32::NEG_INFINITY, f32::max);
        let p_max = (0..hot.len())
            .filter(|&i| around(i) && hot[i].is_finite())
            .map(|i| hot[i])
            .fold(f32::NEG_INFINITY, f32::max);
        eprintln!(
            "{}: {} °C, layer {t_max:.1} °C, hotspot {p_max:.2}",
            t.name, t.temperature_c
        );
        assert!(t_max as f64 >= threshold, "{} reads {t_max}", t.name);
        assert!(p_max >= 0.8, "{} hotspot probability {p_max}", t.name);
    }
    // Elsewhere: ambient, and a low hotspot probability.
    let far: Vec<usize> = (0..temp.len())
        .filter(|&i| temp[i].is_finite() && !near(i, 0.6))
        .collect();
    assert!(far.len() > 200);
    let ambient = far
        .iter()
        .filter(|&&i| (temp[i] as f64 - s.ambient_c).abs() <= 3.0)
        .count();
    let high = far
        .iter()
        .filter(|&&i| hot[i].is_finite() && hot[i] >= 0.5)
        .count();
    eprintln!(
        "away from the targets: {} of {} cells within 3 °C of ambient, {high} with hotspot probability ≥ 0.5",
        ambient,
        far.len()
    );
    assert!(ambient as f64 >= 0.98 * far.len() as f64);
    assert!((high as f64) <= 0.01 * far.len() as f64);
}

/// The gas layer holds the simulator's field where the robot went: each
/// observed cell's mean lies within what the field held at that cell
/// (its corners and centre: the field's own cells are 0.25 m) while the
/// robot could have been there; placed with the true pose, so the SLAM's
/// few centimetres do not move a reading into the next cell.
#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "release only: cargo test --release --test map"
)]
fn the_gas_layer_reproduces_the_field_along_the_path() {
    let s = Scenario::load(Path::new("config/scenarios/foggy-workshop.toml")).unwrap();
    let species = s.gas[0].species.clone();
    let mut cfg = Config::default();
    cfg.map.gas_species = vec![species.clone()];
    let duration = 72.0;
    let o = EvalOptions {
        pose_truth: true,
        ..EvalOptions::new(1, duration)
    };
    let mut m = hazardd::offline::eval::mapping::EvalMap::new(&s, cfg.map.clone());
    hazardd::offline::eval::eval_with_map(&s, &cfg, &o, Some(&mut m)).unwrap();
    let st = m.map.stitched().clone();
    let layer = st.layer(&species).expect("gas layer");
    let cells: Vec<usize> = (0..layer.value.len())
        .filter(|&i| !layer.value[i].is_nan())
        .collect();
    let (mut lo, mut hi) = (
        vec![f64::INFINITY; cells.len()],
        vec![f64::NEG_INFINITY; cells.len()],
    );
    let mut field = hazardd::sim::gas::GasField::new(&s);
    let steps = (duration / 0.05) as usize;
    for k in 0..=steps {
        field.advance_to(k as f64 * 0.05);
        for (j, &i) in cells.iter().enumerate() {
            let (c, r) = ((i % st.width) as f64, (i / st.width) as f64);
            for (fx, fy) in [
                (0.5, 0.5),
                (0.02, 0.02),
                (0.98, 0.02),
                (0.02, 0.98),
                (0.98, 0.98),
            ] {
                let v = field.ppm(
                    &species,
                    st.origin[0] + (c + fx) * st.cell_m,
                    st.origin[1] + (r + fy) * st.cell_m,
                );
                lo[j] = lo[j].min(v);
                hi[j] = hi[j].max(v);
            }
        }
    }
    let inside = cells
        .iter()
        .enumerate()
        .filter(|&(j, &i)| {
            let v = layer.value[i] as f64;
            v >= lo[j] - 1e-3 * hi[j].abs() - 1e-6 && v <= hi[j] * (1.0 + 1e-3) + 1e-6
        })
        .count();
    let peak = cells.iter().map(|&i| layer.value[i]).fold(0.0f32, f32::max);
    eprintln!(
        "{species}: {} cells along the path, {inside} within the field's range there, peak {peak:.1} ppm",
        cells.len()
    );
    assert!(cells.len() > 50);
    assert!(peak > 1.0, "the gas must reach the path: {peak}");
    assert_eq!(inside, cells.len());
}

/// Occupied cells (p ≥ 0.65) of `b` that have an occupied cell of `a`
/// within one cell, among those `a` observed: how well the walls of two
/// passes coincide.
fn coincide(
    a: &hazardd::pipeline::map::stitch::Stitched,
    b: &hazardd::pipeline::map::stitch::Stitched,
) -> f64 {
    let (la, lb) = (a.layer("occupancy").unwrap(), b.layer("occupancy").unwrap());
    let occupied_a = |p: [f64; 2]| {
        a.cell_at(p)
            .map(|(c, r)| la.value[r * a.width + c])
            .filter(|v| !v.is_nan())
    };
    let (mut hit, mut n) = (0usize, 0usize);
    for r in 0..b.height {
        for c in 0..b.width {
            let v = lb.value[r * b.width + c];
            if v.is_nan() || v < 0.65 {
                continue;
            }
            let p = [
                b.origin[0] + (c as f64 + 0.5) * b.cell_m,
                b.origin[1] + (r as f64 + 0.5) * b.cell_m,
            ];
            if occupied_a(p).is_none() {
                continue;
            }
            n += 1;
            let d = a.cell_m;
            let near = [-d, 0.0, d].iter().any(|dx| {
                [-d, 0.0, d]
                    .iter()
                    .any(|dy| occupied_a([p[0] + dx, p[1] + dy]).is_some_and(|v| v >= 0.65))
            });
            hit += usize::from(near);
        }
    }
    hit as f64 / n.max(1) as f64
}

/// In the warehouse with five times the shipped odometry noise the SLAM's
/// front end drifts by up to half a metre along its serpentine route; the
/// route's last leg runs back down the west wall to the start, where the
/// loop closes. Re-stitched at the graph's poses, the second pass's walls
/// must land on the first pass's better than as built, and the map on the
/// scenario's walls better.
///
/// Measured (2026-12-24, the 189.3 s lap, seeds 1–5, with the
/// ambiguity check, `slam.loop_closure.ambiguity_m` 1 m): second-pass
/// walls on the first's 0.878 → 0.927, 0.854 → 0.928, 0.840 → 0.886,
/// 0.820 → 0.901, 0.683 → 0.850; scenario walls occupied 0.769 → 0.976,
/// 0.776 → 0.906, 0.973 → 0.975, 0.895 → 0.919, 0.873 → 0.954. Without
/// it (`huber_sigma` 10), re-stitched: 0.916, 0.916, 0.893, 0.828, 0.874
/// and 0.970, 0.869, 0.971, 0.848, 0.972; seed 4 was then worse against
/// the scenario than as built (0.884), having taken closures a stretch of
/// aisle off. With the Huber threshold at 1σ as before, re-stitched:
/// 0.903, 0.772, 0.885, 0.822, 0.736 and 0.968, 0.775, 0.972, 0.934,
/// 0.917. Until 2026-12-24
/// this test ran 172 s, the route's length at its speed without its turns
/// on the spot, so it stopped 8 m short of the start, before the closures
/// that matter.
///
/// Seed 4's false closures, as diagnosed on 2026-12-22 (each closure's
/// constraint against the truth, seeds 1–4): in the aisles the refining
/// ICP's least-constrained direction (along the aisle) holds under 0.09 of
/// the best one's information, and the search takes whichever stretch of
/// the aisle it meets (seed 4 accepted ten closures 2–4 m off, confirmed
/// in pairs). Tried and not kept then: rejecting candidates under a ratio
/// of 0.1 (Killian 0.16 m and FR079 0.13 m, over their targets: their
/// corridor closures are degenerate too and needed); under 0.02 (no
/// change); the stiffness left out along the free direction only (a false
/// match's lateral and heading parts still pull). What is left is a gate
/// on the correction a closure implies against the graph's own
/// uncertainty between the submap and the node (marginal covariances),
/// which the graph does not compute yet. What was done instead
/// (2026-12-24): a match with a rival place nearer the estimate that
/// scores 95 % of it is ambiguous and not taken (rejecting every
/// near-tie broke FR079, whose corridor closures tie too).
#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "release only: cargo test --release --test map"
)]
fn after_loop_closures_the_walls_of_both_passes_coincide() {
    use hazardd::offline::eval::{eval_with_map, mapping::EvalMap};
    use hazardd::pipeline::map::stitch::{Stitched, stitch};
    let text = std::fs::read_to_string("config/scenarios/warehouse-racks.toml")
        .unwrap()
        .replace("odometry_noise = 0.01", "odometry_noise = 0.05");
    assert!(text.contains("odometry_noise = 0.05"));
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("drift.toml");
    std::fs::write(&path, text).unwrap();
    let s = Scenario::load(&path).unwrap();
    let cfg = Config::default();
    // The whole lap, back at the start.
    let start = s.robot.waypoints[0];
    let duration = (1..4000)
        .map(|k| k as f64 * 0.1)
        .find(|&t| {
            let p = hazardd::sim::sensors::pose_at(&s, t);
            t > 10.0 && (p.x - start[0]).hypot(p.y - start[1]) < 0.05
        })
        .expect("the lap ends");
    let mut m = EvalMap::new(&s, cfg.map.clone());
    let ev = eval_with_map(&s, &cfg, &EvalOptions::new(1, duration), Some(&mut m)).unwrap();
    let closures = ev.slam.as_ref().map_or(0, |x| x.loop_closures);
    assert!(closures > 0, "no loop closure to test");
    let layers = m.map.layers().to_vec();
    // The submaps of one pass (or both), at their graph poses or where
    // they were built.
    let placed = |pass: Option<bool>, built: bool| {
        let subs: Vec<_> = m
            .map
            .submaps()
            .iter()
            .filter(|sm| pass.is_none_or(|second| (m.built[&sm.id].1 >= duration / 2.0) == second))
            .map(|sm| {
                let mut sm = sm.clone();
                if built {
                    sm.pose = m.built[&sm.id].0;
                }
                sm
            })
            .collect();
        assert!(!subs.is_empty());
        let mut st = Stitched::default();
        stitch(&subs, &layers, cfg.map.cell_m, &mut st);
        st.cropped()
    };
    let against_scenario = |built: bool| {
        let st = placed(None, built);
        let dir = tmp.path().join(if built { "built" } else { "restitched" });
        let json = hazardd::pipeline::map::info::map_json(&m.map, &st);
        hazardd::offline::map::write_all(&json, &st, &dir).unwrap();
        overlap(&s, &load_ros_map(&dir.join("occupancy.yaml")), duration)
    };
    let before = coincide(&placed(Some(false), true), &placed(Some(true), true));
    let after = coincide(&placed(Some(false), false), &placed(Some(true), false));
    let (walls_before, _) = against_scenario(true);
    let (walls_after, _) = against_scenario(false);
    eprintln!(
        "loop closures {closures}, {} submaps; second-pass walls on the first's: {before:.3} as built, {after:.3} re-stitched; scenario walls occupied: {walls_before:.3} as built, {walls_after:.3} re-stitched",
        m.map.submaps().len()
    );
    assert!(after >= 0.9 && after > before, "{before} → {after}");
    assert!(
        walls_after >= walls_before,
        "{walls_before} → {walls_after}"
    );
}
