//! `hazardd hotspots` and the clustering under it against PCL itself: the
//! same clusters with the same members as PCL's EuclideanClusterExtraction
//! on the same clouds (a simulated VLP-16 rotation, random blobs). The PCL
//! side is tests/pcl/euclidean.cpp, built here with g++ where libpcl-dev is
//! installed, twice: against the installed libraries, and from PCL's
//! headers alone, its fastest build here (see `Harness`). .ci/run installs
//! PCL and sets HAZARDD_REQUIRE_PCL=1, so that a missing PCL fails CI
//! instead of skipping.

#[path = "support/output.rs"]
mod output;

use std::path::{Path, PathBuf};
use std::process::Command;

use hazardd::pcd::{FieldType, PcdWriter};
use hazardd::pipeline::hotspot::{ClusterConfig, Clusterer};
use hazardd::sim::samples;
use hazardd::sim::scenario::Scenario;

/// The PCL harness, in two builds.
struct Harness {
    /// Linked against the installed PCL libraries (Debian's build, whose
    /// FLANN opens an OpenMP parallel region in every radius search).
    shipped: PathBuf,
    /// With PCL_NO_PRECOMPILE: PCL's and FLANN's templates compiled here
    /// at -O2 without OpenMP, the fastest PCL this machine can run.
    headers: PathBuf,
}

/// The PCL harness, built once for all tests of this binary (they run
/// concurrently: one must not run it while another is still writing it);
/// `None` (with a visible message) where PCL is not installed, unless
/// HAZARDD_REQUIRE_PCL is set.
fn pcl_harness() -> Option<&'static Harness> {
    static HARNESS: std::sync::OnceLock<Option<Harness>> = std::sync::OnceLock::new();
    HARNESS.get_or_init(build_pcl_harness).as_ref()
}

fn build_pcl_harness() -> Option<Harness> {
    let pkgs = Command::new("pkg-config").arg("--list-all").output().ok();
    let listed = pkgs
        .map(|o| String::from_utf8_lossy(&o.stdout).to_string())
        .unwrap_or_default();
    let Some(seg) = listed
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .find(|n| n.starts_with("pcl_segmentation"))
    else {
        assert!(
            std::env::var_os("HAZARDD_REQUIRE_PCL").is_none(),
            "HAZARDD_REQUIRE_PCL is set but PCL (libpcl-dev) is not installed"
        );
        eprintln!("SKIPPED: PCL is not installed (apt-get install libpcl-dev)");
        return None;
    };
    let version = seg.trim_start_matches("pcl_segmentation");
    let flags = Command::new("pkg-config")
        .args(["--cflags", "--libs"])
        .args(
            [
                "pcl_segmentation",
                "pcl_io",
                "pcl_search",
                "pcl_kdtree",
                "pcl_common",
            ]
            .map(|p| format!("{p}{version}")),
        )
        .output()
        .expect("pkg-config");
    let flags = output::stdout(&flags).to_string();
    let build = |name: &str, defines: &[&str]| -> PathBuf {
        let bin = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
        let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/pcl/euclidean.cpp");
        let fresh = |b: &Path| {
            let (Ok(b), Ok(s)) = (b.metadata(), src.metadata()) else {
                return false;
            };
            matches!((b.modified(), s.modified()), (Ok(b), Ok(s)) if b >= s)
        };
        if fresh(&bin) {
            return bin;
        }
        // Built beside and renamed into place, so that another test
        // process never sees a half-written binary.
        let tmp = bin.with_extension(format!("tmp{}", std::process::id()));
        let out = Command::new("g++")
            .args(["-O2", "-std=c++17"])
            .args(defines)
            .arg("-o")
            .arg(&tmp)
            .arg(&src)
            .args(flags.split_whitespace())
            .output()
            .expect("g++");
        output::stdout(&out);
        std::fs::rename(&tmp, &bin).expect("moving the PCL harness into place");
        bin
    };
    Some(Harness {
        shipped: build("pcl_euclidean", &[]),
        headers: build("pcl_euclidean_headers", &["-DPCL_NO_PRECOMPILE"]),
    })
}

/// Writes x y z (and a constant temperature) as a binary PCD.
fn write_pcd(path: &Path, pts: &[[f32; 3]], temperature: f32) {
    let w = PcdWriter {
        fields: &[
            ("x", FieldType::F(4)),
            ("y", FieldType::F(4)),
            ("z", FieldType::F(4)),
            ("temperature", FieldType::F(4)),
        ],
    };
    let mut bytes = Vec::new();
    w.header(pts.len(), &mut bytes).unwrap();
    for p in pts {
        for v in [p[0], p[1], p[2], temperature] {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    }
    std::fs::write(path, bytes).unwrap();
}

/// PCL's clusters (members ascending, clusters sorted) and its times:
/// with the kd-tree build, and over a tree built beforehand with unsorted
/// radius searches (PCL at its fastest).
fn pcl_clusters(
    bin: &Path,
    pcd: &Path,
    cfg: &ClusterConfig,
    repeats: usize,
) -> (Vec<Vec<u32>>, [f64; 2]) {
    let out = Command::new(bin)
        .arg(pcd)
        .arg(cfg.tolerance_m.to_string())
        .arg(cfg.min_points.to_string())
        .arg(cfg.max_points.min(i32::MAX as usize).to_string())
        .arg(repeats.to_string())
        .output()
        .unwrap();
    let mut lines = output::stdout(&out).lines();
    let mut time = |label: &str| -> f64 {
        let line = lines.next().unwrap_or_default();
        let value = line.strip_prefix(label).and_then(|v| v.strip_prefix(' '));
        value
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("PCL harness: expected {label}, got {line:?}"))
    };
    let ms = [time("ms"), time("search_ms")];
    let mut clusters: Vec<Vec<u32>> = lines
        .map(|l| l.split_whitespace().map(|i| i.parse().unwrap()).collect())
        .collect();
    clusters.sort();
    (clusters, ms)
}

fn ours(pts: &[[f32; 3]], cfg: &ClusterConfig) -> Vec<Vec<u32>> {
    let mut out = Vec::new();
    Clusterer::default().extract(pts, cfg, |m| out.push(m.to_vec()));
    out.sort();
    out
}

/// Points of one simulated VLP-16 rotation of the foggy workshop (fog
/// echoes included).
fn rotation() -> Vec<[f32; 3]> {
    let s = Scenario::load(Path::new("config/scenarios/foggy-workshop.toml")).unwrap();
    let mut out = Vec::new();
    hazardd::offline::eval::for_each_rotation(
        &s,
        7,
        0.25,
        hazardd::sim::extrinsics::sim_decoder(),
        |r| {
            if out.is_empty() {
                out.extend(r.iter().map(|c| [c.x, c.y, c.z]));
            }
        },
    )
    .unwrap();
    out
}

/// Blobs of different densities and sizes, and scattered points.
fn blobs() -> Vec<[f32; 3]> {
    let mut rng = fastrand::Rng::with_seed(21);
    let mut pts = Vec::new();
    for _ in 0..40 {
        let c = [
            rng.f32() * 20.0 - 10.0,
            rng.f32() * 20.0 - 10.0,
            rng.f32() * 3.0,
        ];
        let (n, r) = (rng.usize(1..400), 0.05 + rng.f32() * 0.6);
        for _ in 0..n {
            pts.push([
                c[0] + (rng.f32() - 0.5) * r,
                c[1] + (rng.f32() - 0.5) * r,
                c[2] + (rng.f32() - 0.5) * r,
            ]);
        }
    }
    pts
}

#[test]
fn same_clusters_with_the_same_members_as_pcl() {
    let Some(pcl) = pcl_harness() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    for (name, pts, cfg) in [
        (
            "rotation",
            rotation(),
            ClusterConfig {
                tolerance_m: 0.15,
                min_points: 1,
                max_points: usize::MAX,
            },
        ),
        (
            "blobs",
            blobs(),
            ClusterConfig {
                tolerance_m: 0.08,
                min_points: 5,
                max_points: 300,
            },
        ),
    ] {
        assert!(pts.len() > 1000, "{name}: {}", pts.len());
        let pcd = dir.path().join(format!("{name}.pcd"));
        write_pcd(&pcd, &pts, 100.0);
        let (theirs, [ms, _]) = pcl_clusters(&pcl.shipped, &pcd, &cfg, 5);
        eprintln!(
            "{name}: {} points, {} clusters; PCL {ms:.2} ms",
            pts.len(),
            theirs.len()
        );
        assert!(
            theirs.len() > 5,
            "{name}: PCL found {} clusters",
            theirs.len()
        );
        assert_eq!(
            ours(&pts, &cfg),
            theirs,
            "{name}: members differ from PCL's"
        );

        // The command line: every point is hot, so its hotspots are PCL's
        // clusters — same sizes, same means.
        let out = Command::new(env!("CARGO_BIN_EXE_hazardd"))
            .arg("hotspots")
            .arg(&pcd)
            .args([
                "--threshold",
                "50",
                "--tolerance-m",
                &cfg.tolerance_m.to_string(),
            ])
            .args(["--min-points", &cfg.min_points.to_string()])
            .args([
                "--max-points",
                &cfg.max_points.min(u32::MAX as usize).to_string(),
            ])
            .output()
            .unwrap();
        let v = output::json(&out);
        let mut got: Vec<(u64, [i64; 3])> = v["hotspots"]
            .as_array()
            .unwrap()
            .iter()
            .map(|h| {
                let p = &h["position"];
                let mm = |k: usize| (p[k].as_f64().unwrap() * 1000.0).round() as i64;
                (h["points"].as_u64().unwrap(), [mm(0), mm(1), mm(2)])
            })
            .collect();
        let mut want: Vec<(u64, [i64; 3])> = theirs
            .iter()
            .map(|m| {
                let mean = |k: usize| {
                    let s: f64 = m.iter().map(|&i| pts[i as usize][k] as f64).sum();
                    (s / m.len() as f64 * 1000.0).round() as i64
                };
                (m.len() as u64, [mean(0), mean(1), mean(2)])
            })
            .collect();
        got.sort();
        want.sort();
        assert_eq!(got, want, "{name}: hazardd hotspots vs PCL");
    }
}

/// The clouds `cargo bench --bench pipeline -- euclidean` times, clustered
/// as both PCL builds cluster them; prints PCL's times on each (the median
/// of HAZARDD_PCL_REPEATS runs, default 1: with the kd-tree build, and over
/// a prebuilt unsorted kd-tree) beside ours, the figures the README
/// compares (`HAZARDD_PCL_REPEATS=5 cargo test --release --test pcl --
/// --nocapture benchmark`).
#[test]
fn benchmark_clouds_are_clustered_as_pcl_clusters_them() {
    let Some(pcl) = pcl_harness() else {
        return;
    };
    let repeats: usize = std::env::var("HAZARDD_PCL_REPEATS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1);
    let s = Scenario::load(Path::new("config/scenarios/foggy-workshop.toml")).unwrap();
    let cfg = ClusterConfig {
        tolerance_m: 0.15,
        min_points: 1,
        max_points: usize::MAX,
    };
    let dir = tempfile::tempdir().unwrap();
    for (name, pts) in samples::clustering_benchmark_clouds(&s) {
        let pcd = dir.path().join(format!("{name}.pcd"));
        write_pcd(&pcd, &pts, 100.0);
        let start = std::time::Instant::now();
        let got = ours(&pts, &cfg);
        let ours_ms = start.elapsed().as_secs_f64() * 1e3;
        for (build, bin) in [
            ("installed PCL", &pcl.shipped),
            ("PCL from its headers", &pcl.headers),
        ] {
            let (theirs, [pcl_ms, search_ms]) = pcl_clusters(bin, &pcd, &cfg, repeats);
            eprintln!(
                "{name}: {} points, {} clusters; {build} {pcl_ms:.1} ms ({search_ms:.1} ms \
                 over a prebuilt unsorted kd-tree), ours {ours_ms:.1} ms (this build)",
                pts.len(),
                theirs.len()
            );
            assert_eq!(got.len(), theirs.len(), "{name}: cluster counts ({build})");
            assert!(got == theirs, "{name}: members differ from {build}'s");
        }
    }
}
