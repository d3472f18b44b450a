//! The SLAM: one scan-to-submap registration of a virtual-scan-sized (720
//! bins) fused scan of the simulated workshop, the correlative local
//! search before it, the pose-graph optimization of a 4000-node graph with
//! loop closures, and the whole Intel keyframe log (910 scans; issue
//! target: faster than 200 scans per second; Cartographer's paper reports
//! roughly 76–180 scans per second offline on a workstation).

use criterion::{Criterion, criterion_group, criterion_main};
use hazardd::pipeline::slam::graph::{Edge, PoseGraph};
use hazardd::pipeline::slam::icp::{IcpConfig, PreparedScan, register};
use hazardd::pipeline::slam::loop_closure::{LoopClosureConfig, Prior, SearchGrid, SearchScratch};
use hazardd::pipeline::slam::{PointKind, ScanPoint, Slam, SlamConfig};
use hazardd::pipeline::virtual_scan::{Scan2d, VirtualScanConfig, virtual_scan};
use hazardd::pose::Pose;
use hazardd::sim::samples;
use hazardd::sim::scenario::Scenario;
use std::hint::black_box;

fn scan_points(s: &Scan2d) -> Vec<ScanPoint> {
    (0..s.len())
        .filter(|&b| !s.no_return[b])
        .map(|b| ScanPoint {
            x: s.point[b][0],
            y: s.point[b][1],
            kind: PointKind::Lidar,
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("slam");
    // The workshop without its fog: 720-bin LiDAR scans of a room.
    let mut s =
        Scenario::load(std::path::Path::new("config/scenarios/foggy-workshop.toml")).unwrap();
    s.fog.clear();
    let rots = samples::rotations(&s, 1, 30);
    let vcfg = VirtualScanConfig::default();
    let scans: Vec<Vec<ScanPoint>> = rots
        .iter()
        .map(|r| {
            let mut v = Scan2d::default();
            virtual_scan(r, &vcfg, &mut v);
            scan_points(&v)
        })
        .collect();
    let mut slam = Slam::new(SlamConfig::default(), Pose::default());
    for (k, sc) in scans.iter().enumerate().take(25) {
        slam.step(k as f64 * 0.1, sc, None);
    }
    let target = &slam.submaps()[0];
    let last = &scans[29];
    let mut prepared = PreparedScan::default();
    prepared.prepare(last, 2);
    let guess = slam.pose().compose(&Pose::new(0.05, -0.03, 0.02));
    let icp = IcpConfig::default();
    eprintln!(
        "scan: {} points, submap: {} cells",
        last.len(),
        target.len()
    );
    g.bench_function("register_720_bin_scan", |b| {
        b.iter(|| register(black_box(&prepared), target, &guess, &icp))
    });
    g.bench_function("prepare_720_bin_scan", |b| {
        b.iter(|| prepared.prepare(black_box(last), 2))
    });
    let cfg = SlamConfig::default();
    let ls = cfg.local_search;
    let grid = SearchGrid::build(target, ls.resolution_m, ls.levels);
    let window = LoopClosureConfig {
        window_m: ls.window_m,
        window_deg: ls.window_deg,
        min_score: ls.min_score,
        step_range_m: ls.step_range_m,
        ..cfg.loop_closure
    };
    let pts: Vec<[f64; 2]> = last
        .iter()
        .step_by(5)
        .map(|p| [p.x as f64, p.y as f64])
        .collect();
    let local = guess.relative_to(&target.pose);
    let mut scratch = SearchScratch::default();
    g.bench_function("local_search_150_points", |b| {
        b.iter(|| {
            grid.search(
                black_box(&pts),
                &local,
                &window,
                Prior {
                    per_m: ls.translation_cost_per_m,
                    per_rad: ls.rotation_cost_per_rad,
                },
                &mut scratch,
            )
        })
    });
    g.bench_function("local_search_grid_build", |b| {
        b.iter(|| SearchGrid::build(black_box(target), ls.resolution_m, ls.levels))
    });
    // A lawnmower path of 4000 nodes with a loop edge every 4 nodes to the
    // lane before, the odometry bent by a yaw bias.
    let mut graph = PoseGraph::new(1.0);
    let info = [[2500.0, 0.0, 0.0], [0.0, 2500.0, 0.0], [0.0, 0.0, 13000.0]];
    let lane = 100;
    let truth: Vec<Pose> = (0..4000)
        .map(|k| {
            let (l, i) = (k / lane, k % lane);
            let x = if l % 2 == 0 {
                i as f64 * 0.2
            } else {
                (lane - 1 - i) as f64 * 0.2
            };
            Pose::new(
                x,
                l as f64 * 2.0,
                if l % 2 == 0 {
                    0.0
                } else {
                    std::f64::consts::PI
                },
            )
        })
        .collect();
    let mut est = truth[0];
    graph.add_node(est);
    for k in 1..truth.len() {
        let z = truth[k].relative_to(&truth[k - 1]);
        est = est.compose(&Pose::new(z.x, z.y, z.yaw + 0.001));
        graph.add_node(est);
        graph.add_edge(Edge {
            i: k - 1,
            j: k,
            z,
            info,
            robust: false,
        });
        if k >= lane && k % 4 == 0 {
            let j = (k / lane) * lane - 1 - (k % lane);
            graph.add_edge(Edge {
                i: j,
                j: k,
                z: truth[k].relative_to(&truth[j]),
                info,
                robust: true,
            });
        }
    }
    g.sample_size(10);
    g.bench_function("optimize_4000_nodes", |b| {
        b.iter(|| {
            let mut gr = graph.clone();
            black_box(gr.optimize(20))
        })
    });
    let log = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data/real/slam/intel_lab_2000/intel_keyframes_odom.derived.clf");
    match hazardd::offline::slam::read_log(&log) {
        Ok(text) => {
            let scans = hazardd::offline::slam::logs::parse_carmen(&text, true).unwrap();
            g.bench_function("intel_910_keyframes", |b| {
                b.iter(|| {
                    hazardd::offline::slam::run_scans(black_box(&scans), SlamConfig::default())
                        .0
                        .len()
                })
            });
        }
        Err(e) => eprintln!("SKIPPED intel_910_keyframes: {e}"),
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
