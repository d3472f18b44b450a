//! The hazard map: every layer updated from one VLP-16 rotation of the
//! simulated workshop (its 720-bin scan ray-cast into occupancy, a
//! tempered scan of the same points, a smoke beam per bin, the readings),
//! and re-stitching 100 submaps of 20 m × 20 m at 5 cm cells (issue
//! targets: under 1 ms and under 50 ms on one core): dense (every cell of
//! two layers observed), with readings, and as a mission builds them
//! (each layer holding only what the robot observed); values only, as
//! the daemon's map stitches, and keeping every cell's observations and
//! last time (`_with_observations`); the foggy workshop's mission and a
//! clear warehouse's (`_clear`: rays to the far walls).

use criterion::measurement::WallTime;
use criterion::{BenchmarkGroup, Criterion, criterion_group, criterion_main};
use hazardd::pipeline::map::grid::{Cell, Grid};
use hazardd::pipeline::map::hotspots::HotspotRegions;
use hazardd::pipeline::map::stitch::{Frame, Stitched, stitch, stitch_in};
use hazardd::pipeline::map::{HazardMap, LayerInfo, MapConfig, MapScan, MapSubmap, SmokeBeam};
use hazardd::pipeline::slam::{PointKind, ScanPoint};
use hazardd::pipeline::virtual_scan::{Scan2d, VirtualScanConfig, virtual_scan};
use hazardd::pose::Pose;
use hazardd::sim::samples;
use hazardd::sim::scenario::Scenario;
use std::hint::black_box;

/// One VLP-16 rotation of a scenario as the map takes it: its 720-bin
/// virtual scan's returns, a tempered scan of the same points at a few
/// hundred kelvin with a hot patch among them, one smoke beam per bin at
/// the wall's range.
struct Rotation {
    points: Vec<ScanPoint>,
    tempered: Vec<[f32; 4]>,
    hot: Vec<usize>,
    smoke: Vec<SmokeBeam>,
    robot: Pose,
    mount: Pose,
}

impl Rotation {
    fn of(scenario: &str) -> Rotation {
        let s = Scenario::load(std::path::Path::new(scenario)).unwrap();
        let rots = samples::rotations(&s, 1, 2);
        let mut v = Scan2d::default();
        virtual_scan(&rots[1], &VirtualScanConfig::default(), &mut v);
        let n = v.len();
        let points: Vec<ScanPoint> = (0..n)
            .filter(|&b| !v.no_return[b])
            .map(|b| ScanPoint {
                x: v.point[b][0],
                y: v.point[b][1],
                kind: PointKind::Lidar,
            })
            .collect();
        let tempered: Vec<[f32; 4]> = (0..n)
            .filter(|&b| !v.no_return[b])
            .map(|b| {
                let p = v.point[b];
                [p[0], p[1], p[2], if b % 97 < 4 { 500.0 } else { 293.0 }]
            })
            .collect();
        let hot: Vec<usize> = (0..tempered.len())
            .filter(|&i| tempered[i][3] > 400.0)
            .collect();
        let smoke: Vec<SmokeBeam> = (0..n)
            .filter(|&b| !v.no_return[b])
            .map(|b| SmokeBeam {
                bearing: (b as f32 + 0.5) / n as f32 * std::f32::consts::TAU - std::f32::consts::PI,
                range_m: v.range[b],
                lrr: 0.8,
            })
            .collect();
        Rotation {
            points,
            tempered,
            hot,
            smoke,
            robot: hazardd::sim::sensors::pose_at(&s, 0.1),
            mount: s.sensors.lidar.mount.pose(),
        }
    }

    fn scan<'a>(&'a self, gas: &'a [(&'a str, f32)]) -> MapScan<'a> {
        MapScan {
            t_s: 1.0,
            robot: self.robot,
            lidar_mount: self.mount,
            slam_points: &self.points,
            tempered: &self.tempered,
            hotspot_points: &self.hot,
            hotspot_threshold_k: 373.15,
            smoke: &self.smoke,
            wifi_dbm: Some(-55.0),
            gas_ppm: gas,
        }
    }
}

/// 100 submaps of (at least) 20 m × 20 m at 5 cm along a winding route,
/// each `scan` inserted from ten poses along 9 m of it, turning as it
/// goes, so each layer holds what a robot observes (occupancy and smoke
/// along the rays, temperature and the hotspot layer on the walls, the
/// readings on the path).
fn build_mission(cfg: &MapConfig, scan: &MapScan) -> HazardMap {
    let mut mission = HazardMap::new(cfg.clone());
    for k in 0..100u64 {
        let a = k as f64 * 0.3;
        let at = Pose::new(8.0 * (k / 10) as f64, 8.0 * (k % 10) as f64 + a.sin(), a);
        for j in 0..10 {
            let robot = at.compose(&Pose::new(j as f64 - 4.5, (j as f64).sin(), j as f64 * 0.6));
            let s = MapScan {
                t_s: (k * 10 + j) as f64 * 0.1,
                robot,
                ..*scan
            };
            mission.insert(k, at, &s);
        }
    }
    mission
}

/// The submaps of `mission`, each grown to at least 20 m × 20 m.
fn grown(mission: &HazardMap) -> Vec<MapSubmap> {
    let mut built = mission.submaps().to_vec();
    for sm in &mut built {
        sm.grid.include([-200, -200], [199, 199]);
    }
    built
}

/// Prints how much of the submaps' cells each layer observed, its bounds
/// hold (what stitching read before the tiles) and its marked tiles hold
/// (what it reads).
fn describe(name: &str, built: &[MapSubmap], layers: &[LayerInfo]) {
    let cells: usize = built
        .iter()
        .map(|s| s.grid.size()[0] * s.grid.size()[1])
        .sum();
    for (k, l) in layers.iter().enumerate() {
        let (mut seen, mut bounded, mut tiled) = (0usize, 0usize, 0usize);
        for sm in built {
            let lc = &sm.grid.layers[k];
            seen += lc.observed;
            if let Some((lo, hi)) = lc.bounds {
                bounded += ((hi[0] - lo[0] + 1) * (hi[1] - lo[1] + 1)) as usize;
            }
            lc.tiles.each(|_| tiled += 64);
        }
        let pc = |n: usize| 100.0 * n as f64 / cells as f64;
        eprintln!(
            "{name} mission: {} observed in {:.1} % of {cells} cells, bounds {:.1} %, marked tiles {:.1} %",
            l.name,
            pc(seen),
            pc(bounded),
            pc(tiled)
        );
    }
}

/// A loop closure: the SLAM corrects every submap's pose of `mission`
/// (the route turned by a third of a degree about its start and shifted
/// 5 cm, as a closure after drift does), and the map re-stitches them
/// all, in the frame it kept; alternately back, so every iteration is
/// one.
fn loop_closure(g: &mut BenchmarkGroup<WallTime>, name: &str, mission: &mut HazardMap) {
    let poses: Vec<(u64, Pose)> = mission.submaps().iter().map(|s| (s.id, s.pose)).collect();
    let fix = Pose::new(0.05, -0.05, 0.006);
    let corrected: Vec<(u64, Pose)> = poses.iter().map(|(id, p)| (*id, fix.compose(p))).collect();
    let mut flip = false;
    g.bench_function(name, |b| {
        b.iter(|| {
            flip = !flip;
            let to = if flip { &corrected } else { &poses };
            mission.sync_poses(to.iter().map(|(id, p)| (*id, p)));
            black_box(mission.stitched().width)
        })
    });
}

fn bench(c: &mut Criterion) {
    let workshop = Rotation::of("config/scenarios/foggy-workshop.toml");
    let gas = [("acetone", 12.0f32), ("propanol", 3.0)];
    let scan = workshop.scan(&gas);
    let (points, tempered, smoke) = (&workshop.points, &workshop.tempered, &workshop.smoke);
    let mut map = HazardMap::new(MapConfig::default());
    map.insert(0, Pose::default(), &scan);
    eprintln!(
        "one rotation: {} returns, {} tempered, {} smoke beams",
        points.len(),
        tempered.len(),
        smoke.len()
    );
    let mut g = c.benchmark_group("map");
    g.bench_function("update_all_layers_one_rotation", |b| {
        b.iter(|| map.insert(0, Pose::default(), black_box(&scan)))
    });
    // 100 submaps of 400 × 400 cells at 5 cm along a winding route, every
    // cell observed in occupancy and temperature.
    let cfg = MapConfig {
        cell_m: 0.05,
        ..MapConfig::default()
    };
    let layers = HazardMap::new(cfg.clone()).layers().to_vec();
    let submaps: Vec<MapSubmap> = (0..100)
        .map(|k| {
            let mut grid = Grid::new(0.05, layers.len());
            grid.include([-200, -200], [199, 199]);
            for l in [0, 1] {
                let cells = &mut grid.layers[l];
                for (i, c) in cells.cells.iter_mut().enumerate() {
                    *c = Cell {
                        value: (i % 7) as f32 - 3.0,
                        last_s: k as f32,
                        count: 1,
                    };
                }
                cells.observed = cells.cells.len();
            }
            let a = k as f64 * 0.3;
            MapSubmap {
                id: k,
                pose: Pose::new(8.0 * (k / 10) as f64, 8.0 * (k % 10) as f64 + a.sin(), a),
                grid,
                frozen: false,
            }
        })
        .collect();
    let mut out = Stitched::default();
    stitch(&submaps, &layers, 0.05, &mut out);
    eprintln!(
        "stitched: {} × {} cells from {} submaps",
        out.width,
        out.height,
        submaps.len()
    );
    g.sample_size(10);
    g.bench_function("restitch_100_submaps_20m_5cm", |b| {
        b.iter(|| stitch(black_box(&submaps), &layers, 0.05, &mut out))
    });
    let mut full = Stitched {
        observations: true,
        ..Stitched::default()
    };
    g.bench_function("restitch_100_submaps_20m_5cm_with_observations", |b| {
        b.iter(|| stitch(black_box(&submaps), &layers, 0.05, &mut full))
    });
    drop(full);
    // As a mission's submaps also hold them: the Wi-Fi level and the two
    // gases at the robot, a reading every 5 cm along a 10 m path per
    // submap, announced as the map's insertion does (LayerCells::widen),
    // so that stitching reads only their part; and the same unannounced
    // (the whole grid read for each, as before the bounds).
    let named = |n: &str| layers.iter().position(|l| l.name == n).expect("layer");
    let readings = [named("wifi"), named("acetone"), named("propanol")];
    let mut with_readings = submaps.clone();
    for sm in &mut with_readings {
        for &k in &readings {
            for step in 0..200 {
                let c = [-100 + step, (step / 4) - 25];
                let Some(i) = sm.grid.index(c) else { continue };
                let l = &mut sm.grid.layers[k];
                l.cells[i] = Cell {
                    value: -50.0,
                    last_s: 1.0,
                    count: 1,
                };
                l.observed += 1;
                l.widen(c, c);
            }
        }
    }
    let mut unannounced = with_readings.clone();
    for sm in &mut unannounced {
        for l in &mut sm.grid.layers {
            l.bounds = None;
        }
    }
    g.bench_function("restitch_100_submaps_20m_5cm_with_readings", |b| {
        b.iter(|| stitch(black_box(&with_readings), &layers, 0.05, &mut out))
    });
    g.bench_function(
        "restitch_100_submaps_20m_5cm_with_readings_whole_grids",
        |b| b.iter(|| stitch(black_box(&unannounced), &layers, 0.05, &mut out)),
    );
    // As a mission builds them ([`build_mission`]), so stitching reads only
    // what each layer observed. The workshop's fog shortens the rays:
    // sparser than a clear building (`_clear` below).
    let mut mission = build_mission(&cfg, &scan);
    let built = grown(&mission);
    describe("workshop", &built, &layers);
    g.bench_function("restitch_100_submaps_20m_5cm_as_built", |b| {
        b.iter(|| stitch(black_box(&built), &layers, 0.05, &mut out))
    });
    // The same keeping every cell's observations and last time in the
    // global map too (the daemon's map keeps values only).
    let mut full = Stitched {
        observations: true,
        ..Stitched::default()
    };
    g.bench_function(
        "restitch_100_submaps_20m_5cm_as_built_with_observations",
        |b| b.iter(|| stitch(black_box(&built), &layers, 0.05, &mut full)),
    );
    drop(full);
    // The daemon's tick between loop closures: one more rotation into the
    // newest submap, then the map brought up to date, only that submap's
    // cells re-stitched (`restitch`); against a whole re-stitch of the
    // same submaps in the same frame.
    let frame = Frame::of(mission.stitched());
    g.bench_function(
        "restitch_whole_100_submaps_20m_5cm_as_built_in_frame",
        |b| b.iter(|| stitch_in(black_box(mission.submaps()), &layers, frame, &mut out)),
    );
    let newest = Pose::new(8.0 * 9.0, 8.0 * 9.0 + (99.0f64 * 0.3).sin(), 99.0 * 0.3);
    let mut j = 0u64;
    g.bench_function(
        "insert_and_restitch_newest_of_100_submaps_20m_5cm_as_built",
        |b| {
            b.iter(|| {
                j += 1;
                let x = (j % 10) as f64;
                let robot = newest.compose(&Pose::new(x - 4.5, x.sin(), x * 0.6));
                let s = MapScan {
                    t_s: 100.0 + j as f64 * 0.1,
                    robot,
                    ..scan
                };
                mission.insert(99, newest, &s);
                black_box(mission.stitched().width)
            })
        },
    );
    // And what the daemon's map task does with the map then: the
    // hotspot layer's regions, and the cropped copy it hands out.
    let mut regions = HotspotRegions::new(0.5, 0.5);
    g.bench_function("hotspot_regions_100_submaps_20m_5cm_as_built", |b| {
        b.iter(|| regions.update(black_box(mission.stitched())).len())
    });
    eprintln!(
        "mission map: {} hot regions in the hotspot layer",
        regions.update(mission.stitched()).len()
    );
    g.bench_function("cropped_values_100_submaps_20m_5cm_as_built", |b| {
        b.iter(|| black_box(mission.stitched()).cropped_values().width)
    });
    let (whole, kept, partial) = mission.restitch_kinds();
    eprintln!(
        "mission map: {whole} whole ({kept} in a kept frame) and {partial} partial re-stitches"
    );
    loop_closure(
        &mut g,
        "loop_closure_restitch_100_submaps_20m_5cm_as_built",
        &mut mission,
    );
    let (whole_after, kept_after, _) = mission.restitch_kinds();
    eprintln!(
        "loop closures: {} whole re-stitches, {} in the kept frame",
        whole_after - whole,
        kept_after - kept
    );
    drop(mission);
    // A clear building's: the warehouse's rays reach its far walls, so
    // its submaps observe three times the workshop's cells, within bounds
    // that are most of each submap.
    let warehouse = Rotation::of("config/scenarios/warehouse-racks.toml");
    let mut clear = build_mission(&cfg, &warehouse.scan(&gas));
    let built = grown(&clear);
    describe("warehouse", &built, &layers);
    g.bench_function("restitch_100_submaps_20m_5cm_as_built_clear", |b| {
        b.iter(|| stitch(black_box(&built), &layers, 0.05, &mut out))
    });
    drop(built);
    // Stitched once, so every iteration below is a closure's re-stitch in
    // the kept frame, not the first stitch.
    black_box(clear.stitched().width);
    loop_closure(
        &mut g,
        "loop_closure_restitch_100_submaps_20m_5cm_as_built_clear",
        &mut clear,
    );
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
