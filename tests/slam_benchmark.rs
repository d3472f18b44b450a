//! The SLAM on the real 2D SLAM benchmark (../shared/data/real/slam/, see
//! its PROVENANCE.md) against the targets of the SLAM issue, and on the
//! static real VLP-16 captures. Whole logs take seconds in a release
//! build and minutes in a debug one: these run with
//! `cargo test --release --test slam_benchmark` (the README's test
//! command) and are ignored in debug builds.

#[path = "support/real_data.rs"]
mod support;

use hazardd::offline::slam::logs::{parse_carmen, parse_g2o};
use hazardd::offline::slam::{SlamArgs, SlamReport, read_log, run, run_scans};
use hazardd::pipeline::slam::{PointKind, ScanPoint, Slam, SlamConfig};
use hazardd::pose::Pose;

fn args(log: std::path::PathBuf, relations: std::path::PathBuf) -> SlamArgs {
    SlamArgs {
        log,
        format: None,
        relations: Some(relations),
        time_offset_s: 0.0,
        no_odometry: false,
        scan_matching_only: false,
        config: None,
        out: None,
    }
}

fn report(name: &str, a: &SlamArgs) -> SlamReport {
    let r = run(a, SlamConfig::default()).expect("the log runs");
    let m = r.metric.expect("relations given");
    let sm = run(
        &SlamArgs {
            scan_matching_only: true,
            ..a.clone()
        },
        SlamConfig::default(),
    )
    .expect("the log runs")
    .metric
    .expect("relations given");
    eprintln!(
        "{name}: exact {} relations {:.4} ± {:.4} m, {:.3} ± {:.3}°; all {} relations {:.4} ± {:.4} m, {:.3} ± {:.3}°; \
         {} loop closures, {:.0} scans/s | scan matching alone: exact {:.4} m, all {:.4} m",
        m.exact_relations,
        m.exact.trans_m.mean,
        m.exact.trans_m.std,
        m.exact.rot_deg.mean,
        m.exact.rot_deg.std,
        m.relations,
        m.all.trans_m.mean,
        m.all.trans_m.std,
        m.all.rot_deg.mean,
        m.all.rot_deg.std,
        r.loop_closures,
        r.scans_per_s,
        sm.exact.trans_m.mean,
        sm.all.trans_m.mean,
    );
    assert!(
        m.all.trans_m.mean < sm.all.trans_m.mean,
        "{name}: loop closure must beat scan matching alone"
    );
    r
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "release only: cargo test --release --test slam_benchmark"
)]
fn intel_keyframes_with_raw_odometry() {
    let (Some(log), Some(rel)) = (
        support::real_file("slam/intel_lab_2000/intel_keyframes_odom.derived.clf"),
        support::real_file("slam/intel_lab_2000/intel.relations"),
    ) else {
        return;
    };
    let r = report("intel", &args(log, rel));
    let m = r.metric.expect("metric");
    assert_eq!(m.exact_relations, 97);
    // GMapping's own trajectory: 0.036 m; graph mapping published 0.031 m.
    assert!(m.exact.trans_m.mean <= 0.030, "{:?}", m.exact);
    assert!(m.exact.rot_deg.mean <= 0.6, "{:?}", m.exact);
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "release only: cargo test --release --test slam_benchmark"
)]
fn mit_killian_with_sequential_edges_as_odometry() {
    let (Some(log), Some(rel)) = (
        support::real_file("slam/mit_killian_2002/killian.g2o.zip"),
        support::real_file("slam/mit_killian_2002/mit-killian.relations"),
    ) else {
        return;
    };
    let r = report("killian", &args(log, rel));
    let m = r.metric.expect("metric");
    assert_eq!(m.exact_relations, 658);
    // The published graph-mapping figure; the reference graph: 0.039 m.
    assert!(m.exact.trans_m.mean <= 0.050, "{:?}", m.exact);
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "release only: cargo test --release --test slam_benchmark"
)]
fn freiburg_079_without_odometry() {
    let (Some(log), Some(rel)) = (
        support::real_file("slam/freiburg_079/freiburg-079-corrected.log.gz"),
        support::real_file("slam/freiburg_079/fr079.relations"),
    ) else {
        return;
    };
    let a = SlamArgs {
        no_odometry: true,
        time_offset_s: 1211.364,
        ..args(log, rel)
    };
    let r = report("fr079", &a);
    let m = r.metric.expect("metric");
    assert_eq!(m.relations, 1685);
    // GMapping's trajectory: 0.050 m.
    assert!(m.all.trans_m.mean <= 0.060, "{:?}", m.all);
}

/// Zeroes every number of the given fields of the lines starting with
/// `tag` (fields counted from 0 = the tag).
fn zero_fields(text: &str, tag: &str, fields: impl Fn(usize) -> std::ops::Range<usize>) -> String {
    text.lines()
        .map(|l| {
            let mut t: Vec<&str> = l.split_ascii_whitespace().collect();
            if t.first() == Some(&tag) {
                let r = fields(t.len());
                for f in r {
                    t[f] = "0";
                }
            }
            t.join(" ")
        })
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "release only: cargo test --release --test slam_benchmark"
)]
fn killian_reference_poses_are_never_read() {
    let Some(log) = support::real_file("slam/mit_killian_2002/killian.g2o.zip") else {
        return;
    };
    let text = read_log(&log).expect("reads");
    // VERTEX_SE2 id x y theta: x, y, theta. ROBOTLASER1 (no remissions):
    // the laser and robot poses are the 6 fields after the remission
    // count, i.e. 14..8 from the end (5 velocity/safety fields, the
    // timestamp, the host, the logger timestamp follow).
    let zeroed = zero_fields(&text, "VERTEX_SE2", |_| 2..5);
    let zeroed = zero_fields(&zeroed, "ROBOTLASER1", |n| n - 14..n - 8);
    assert_ne!(text, zeroed);
    let a = parse_g2o(&text, true).expect("parses");
    let b = parse_g2o(&zeroed, true).expect("parses");
    assert_eq!(
        a, b,
        "the parsed scans and odometry do not depend on the reference poses"
    );
    let (ta, _, _) = run_scans(&a[..400], SlamConfig::default());
    let (tb, _, _) = run_scans(&b[..400], SlamConfig::default());
    assert_eq!(ta, tb);
}

#[test]
fn fr079_estimates_are_never_read_without_odometry() {
    let Some(log) = support::real_file("slam/freiburg_079/freiburg-079-corrected.log.gz") else {
        return;
    };
    let text = read_log(&log).expect("reads");
    let head: String = text.lines().take(400).collect::<Vec<_>>().join("\n");
    // FLASER n r1..rn x y theta odom_x odom_y odom_theta ipc host logger.
    let zeroed = zero_fields(&head, "FLASER", |n| n - 9..n - 3);
    assert_ne!(head, zeroed);
    assert_eq!(
        parse_carmen(&head, false).expect("parses"),
        parse_carmen(&zeroed, false).expect("parses")
    );
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "release only: cargo test --release --test slam_benchmark"
)]
fn static_vlp16_captures_do_not_drift() {
    use hazardd::pipeline::virtual_scan::{Scan2d, VirtualScanConfig, virtual_scan};
    use vlp16::pcap::CaptureReader;
    use vlp16::rotation::{Assembler, AssemblerConfig};
    use vlp16::{DataPacket, Decoder, DecoderConfig};
    for rel in [
        "vlp16/mrpt_vlp16_gps_2016/sample_velodyne_vlp16_gps.pcap",
        "vlp16/einride_vlp16_2019/recording.derived.pcap",
    ] {
        let Some(path) = support::real_file(rel) else {
            continue;
        };
        let decoder = Decoder::new(DecoderConfig::default());
        let mut asm = Assembler::new(AssemblerConfig::default());
        let cfg = VirtualScanConfig::default();
        let mut reader = CaptureReader::open(&path).expect("opens");
        let mut buf = Vec::new();
        let mut scans: Vec<Vec<ScanPoint>> = Vec::new();
        while let Some(d) = reader.next_datagram(&mut buf) {
            if d.expect("reads").dst_port != 2368 {
                continue;
            }
            let p = DataPacket::parse(&buf).expect("real packets are valid");
            asm.push(&decoder, &p, 0, &mut |r| {
                if r.complete {
                    let mut s = Scan2d::default();
                    virtual_scan(r, &cfg, &mut s);
                    scans.push(
                        (0..s.len())
                            .filter(|&b| !s.no_return[b])
                            .map(|b| ScanPoint {
                                x: s.point[b][0],
                                y: s.point[b][1],
                                kind: PointKind::Lidar,
                            })
                            .collect(),
                    );
                }
            });
        }
        assert!(scans.len() >= 3, "{rel}: {} rotations", scans.len());
        let mut slam = Slam::new(SlamConfig::default(), Pose::default());
        let mut worst = 0.0f64;
        for (k, s) in scans.iter().enumerate() {
            let p = slam.step(k as f64 * 0.1, s, None).pose;
            worst = worst.max(p.x.hypot(p.y));
        }
        eprintln!(
            "{rel}: {} rotations, largest drift {:.4} m",
            scans.len(),
            worst
        );
        assert!(worst < 0.02, "{rel}: drifted {worst} m");
    }
}
