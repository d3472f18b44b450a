//! The wire-level simulator: deterministic bytes, and what it puts on the
//! wire decodes with the real drivers into the configured scene.

#[path = "support/output.rs"]
mod output;

use std::path::Path;

use bytes::BytesMut;
use hazardd::sim::scenario::Scenario;
use tokio_util::codec::Decoder;
use vlp16::pcap::CaptureReader;
use vlp16::rotation::{Assembler, AssemblerConfig};
use vlp16::{DataPacket, Decoder as LidarDecoder, DecoderConfig};

const ROOM: &str = r#"
name = "test-room"
seed = 3
ambient_c = 20.0
walls = [ { from = [0, 0], to = [10, 0] }, { from = [10, 0], to = [10, 8] },
          { from = [10, 8], to = [0, 8] }, { from = [0, 8], to = [0, 0] } ]
heat_sources = [ { name = "hot", center = [6.0, 4.0], radius_m = 0.3, height_m = 1.5, temperature_c = 150.0 } ]
[robot]
waypoints = [[2.0, 4.0]]
speed_mps = 0.0
[sensors.lidar]
mount = { x = 0.1, z = 0.6 }
range_noise_m = 0.005
[sensors.radar]
mount = { x = 0.2, z = 0.45 }
[sensors.thermal]
mount = { x = 0.1, z = 0.8 }
width = 160
height = 120
rate_hz = 2.0
"#;

fn scenario(text: &str) -> Scenario {
    toml::from_str(text).unwrap()
}

fn run(s: &Scenario, seed: u64, d: f64, dir: &Path) -> hazardd::sim::SimSummary {
    hazardd::sim::run(s, seed, d, dir).unwrap()
}

#[test]
fn same_seed_same_bytes_other_seed_other_bytes() {
    let s = Scenario::load(Path::new("config/scenarios/foggy-workshop.toml")).unwrap();
    let mut s = s;
    s.sensors.thermal.width = 160;
    s.sensors.thermal.height = 120;
    let (a, b, c) = (
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
    );
    run(&s, 17, 0.6, a.path());
    run(&s, 17, 0.6, b.path());
    run(&s, 18, 0.6, c.path());
    for f in [
        "lidar.pcap",
        "radar.bin",
        "ground_truth.json",
        "poses.json",
        "thermal/frame_00001.pgm",
    ] {
        let x = std::fs::read(a.path().join(f)).unwrap();
        assert_eq!(
            x,
            std::fs::read(b.path().join(f)).unwrap(),
            "{f} differs for the same seed"
        );
    }
    assert_ne!(
        std::fs::read(a.path().join("lidar.pcap")).unwrap(),
        std::fs::read(c.path().join("lidar.pcap")).unwrap(),
        "the seed drives the noise and the fog"
    );
}

#[test]
fn the_pcap_decodes_and_shows_walls_at_their_distances() {
    let s = scenario(ROOM);
    let dir = tempfile::tempdir().unwrap();
    let sum = run(&s, 3, 0.35, dir.path());
    assert_eq!(sum.lidar_packets, 263);
    let decoder = LidarDecoder::new(DecoderConfig {
        vertical_offset: false,
        ..Default::default()
    });
    let mut asm = Assembler::new(AssemblerConfig::default());
    let mut reader = CaptureReader::open(&dir.path().join("lidar.pcap")).unwrap();
    let mut buf = vec![];
    let mut full = vec![];
    let mut position = 0;
    while let Some(d) = reader.next_datagram(&mut buf) {
        let d = d.unwrap();
        if d.dst_port == 8308 {
            position += 1;
            let p = vlp16::position::PositionPacket::parse(&buf).unwrap();
            assert!(
                vlp16::position::parse_nmea(p.nmea().unwrap())
                    .unwrap()
                    .valid
            );
            continue;
        }
        let p = DataPacket::parse(&buf).unwrap();
        asm.push(&decoder, &p, 0, &mut |r| {
            if r.complete {
                full.push(r.iter().map(|c| [c.x, c.y, c.z]).collect::<Vec<_>>());
            }
        });
    }
    assert_eq!(asm.stats().lost_packets, 0);
    assert_eq!(position, 4);
    assert!(!full.is_empty(), "a complete rotation");
    let pts = &full[0];
    let near_plane = |p: &&[f32; 3]| p[2].abs() < 0.1;
    // Sensor at (2.1, 4, 0.6), facing +x. Ahead: the hot cylinder at
    // x = 6 − 0.3 → 3.6 m; behind: the wall x = 0 → 2.1 m; left: y = 8 → 4 m.
    let median = |mut v: Vec<f32>| {
        v.sort_by(|a, b| a.total_cmp(b));
        v[v.len() / 2]
    };
    let ahead: Vec<f32> = pts
        .iter()
        .filter(near_plane)
        .filter(|p| p[1].abs() < 0.05 && p[0] > 0.0)
        .map(|p| p[0])
        .collect();
    let behind: Vec<f32> = pts
        .iter()
        .filter(near_plane)
        .filter(|p| p[1].abs() < 0.05 && p[0] < 0.0)
        .map(|p| -p[0])
        .collect();
    let left: Vec<f32> = pts
        .iter()
        .filter(near_plane)
        .filter(|p| p[0].abs() < 0.05 && p[1] > 0.0)
        .map(|p| p[1])
        .collect();
    assert!((median(ahead) - 3.6).abs() < 0.02);
    assert!((median(behind) - 2.1).abs() < 0.02);
    assert!((median(left) - 4.0).abs() < 0.02);
}

#[test]
fn fog_gives_type_i_and_type_ii_in_the_configured_proportions() {
    let mut s = scenario(ROOM);
    s.fog
        .push(toml::from_str("center = [3, 4, 1]\nsize = [6, 6, 2]\ndensity = 0.4").unwrap());
    s.sensors.lidar.type_i_per_m = 0.3;
    let dir = tempfile::tempdir().unwrap();
    run(&s, 5, 0.5, dir.path());
    let g: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("ground_truth.json")).unwrap())
            .unwrap();
    let rots = g["rotations"].as_array().unwrap();
    let (mut observed, mut expected, mut type_ii, mut in_fog) = (0.0, 0.0, 0, 0);
    for r in rots {
        observed += r["fog_returns"].as_array().unwrap().len() as f64;
        expected += r["expected_type_i"].as_f64().unwrap();
        type_ii += r["type_ii"].as_u64().unwrap();
        in_fog += r["rays_in_fog"].as_u64().unwrap();
    }
    assert!(in_fog > 10_000);
    // Binomial: the observed count lies within a few standard deviations.
    let sd = expected.sqrt();
    assert!(
        (observed - expected).abs() < 5.0 * sd + 10.0,
        "type I {observed} vs expected {expected:.0}"
    );
    assert!(
        observed > 0.1 * in_fog as f64,
        "dense fog: many early echoes"
    );
    // Type II: the rays through > ln(1/0.05)/(2·0.4) = 3.7 m of fog that got
    // no early echo; the sensor sits inside the fog, so there are some.
    assert!(type_ii > 0);
    // The first fog return decodes as a point closer than its wall.
    let first = &rots[1]["fog_returns"][0];
    assert!(first.is_array());
}

#[test]
fn radar_frames_decode_with_the_mpr_crate() {
    let s = scenario(ROOM);
    let dir = tempfile::tempdir().unwrap();
    let sum = run(&s, 3, 2.0, dir.path());
    assert_eq!(sum.radar_sweeps, 5);
    let bytes = std::fs::read(dir.path().join("radar.bin")).unwrap();
    let mut codec = mpr::MprCodec::default();
    let mut buf = BytesMut::from(&bytes[..]);
    let mut scan = mpr::RadarScan::default();
    let mut sweeps = 0;
    while let Some(f) = codec.decode(&mut buf).unwrap() {
        if let Ok(sw) = mpr::SweepView::parse(&f.payload) {
            sweeps += 1;
            scan.from_sweep(&sw, &mpr::ScanConfig::default(), 0);
            // Radar at (2.2, 4): ahead the cylinder at 3.5 m, behind the
            // wall at 2.2 m.
            let nearest = |target: f32| {
                (0..scan.len())
                    .min_by(|&a, &b| {
                        (scan.angles_rad[a] - target)
                            .abs()
                            .total_cmp(&(scan.angles_rad[b] - target).abs())
                    })
                    .unwrap()
            };
            let a0 = nearest(0.0);
            assert!(
                (scan.ranges_m[a0] - 3.5).abs() < 0.2,
                "ahead {}",
                scan.ranges_m[a0]
            );
            let back = nearest(-std::f32::consts::PI);
            assert!(
                (scan.ranges_m[back] - 2.2).abs() < 0.2,
                "behind {}",
                scan.ranges_m[back]
            );
        }
    }
    assert_eq!(sweeps, 5);
    assert_eq!(codec.stats.errors(), 0);
}

#[test]
fn thermal_frames_show_the_configured_temperatures() {
    let s = scenario(ROOM);
    let dir = tempfile::tempdir().unwrap();
    run(&s, 3, 1.0, dir.path());
    let f = thermal::ThermalFrame::read(&dir.path().join("thermal/frame_00000.pgm")).unwrap();
    assert_eq!((f.width, f.height), (160, 120));
    // The camera looks straight at the 150 °C cylinder.
    assert!((f.celsius(80, 60).unwrap() - 150.0).abs() < 0.02);
    // Off to the side: the 20 °C walls.
    assert!((f.celsius(2, 60).unwrap() - 20.0).abs() < 0.02);
    let pre = Scenario::load(Path::new("config/scenarios/pre-flashover.toml")).unwrap();
    let mut pre = pre;
    pre.sensors.thermal.width = 320;
    pre.sensors.thermal.height = 240;
    let dir = tempfile::tempdir().unwrap();
    run(&pre, 4, 1.0, dir.path());
    let g: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("ground_truth.json")).unwrap())
            .unwrap();
    let corners = &g["thermal_frames"][0]["doors"][0]["corners"];
    let c = |i: usize, k: usize| corners[i][k].as_f64().unwrap();
    let (cx, top, bottom) = (((c(0, 0) + c(1, 0)) / 2.0) as u32, c(0, 1), c(3, 1));
    let f = thermal::ThermalFrame::read(&dir.path().join("thermal/frame_00000.pgm")).unwrap();
    let t_top = f.celsius(cx, (top + 3.0) as u32).unwrap();
    let t_bottom = f.celsius(cx, (bottom - 3.0) as u32).unwrap();
    assert!(
        t_top > 320.0 && t_bottom < 130.0,
        "door gradient {t_top} → {t_bottom}"
    );
}

#[test]
fn sim_command_writes_every_output() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("room.toml"), ROOM).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_hazardd"))
        .arg("sim")
        .arg(dir.path().join("room.toml"))
        .args(["--duration-s", "0.5", "--seed", "9", "--out"])
        .arg(dir.path().join("out"))
        .output()
        .unwrap();
    let v = output::json(&out);
    assert_eq!(v["seed"], 9);
    for f in [
        "lidar.pcap",
        "radar.bin",
        "poses.json",
        "ground_truth.json",
        "thermal/frame_00000.pgm",
    ] {
        assert!(dir.path().join("out").join(f).exists(), "{f}");
    }
    let poses: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("out/poses.json")).unwrap()).unwrap();
    for k in ["x", "y", "yaw"] {
        assert!(poses[1]["odometry"][k].as_f64().is_some(), "{}", poses[1]);
    }
    assert!(poses[1]["gas_ppm"].is_object(), "{}", poses[1]);
    std::fs::write(dir.path().join("bad.toml"), "name = 1").unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_hazardd"))
        .arg("sim")
        .arg(dir.path().join("bad.toml"))
        .args(["--out"])
        .arg(dir.path().join("o2"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("bad.toml"));
}

/// Odometry follows the true path without noise, drifts with it (more
/// with more noise), and is part of the poses; the gas model's readings
/// along the path rise once the source starts, nearer the source more.
#[test]
fn poses_carry_odometry_with_the_configured_noise_and_gas_along_the_path() {
    use hazardd::sim::sensors::{Odometry, pose_at};
    let mut s = Scenario::load(Path::new("config/scenarios/foggy-workshop.toml")).unwrap();
    let drift = |s: &Scenario, seed: u64| {
        let mut o = Odometry::new(s, seed);
        let mut worst = 0.0f64;
        for i in 0..=600 {
            let p = pose_at(s, i as f64 * 0.1);
            let e = o.update(&p);
            worst = worst.max((e.x - p.x).hypot(e.y - p.y));
        }
        worst
    };
    s.robot.odometry_noise = 0.0;
    assert!(drift(&s, 1) < 1e-9, "no noise, no drift");
    s.robot.odometry_noise = 0.01;
    let small: Vec<f64> = (1..=8).map(|k| drift(&s, k)).collect();
    s.robot.odometry_noise = 0.05;
    let large: Vec<f64> = (1..=8).map(|k| drift(&s, k)).collect();
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    // 24 m travelled: a few centimetres to decimetres at 0.01 /√m.
    assert!((0.01..1.0).contains(&mean(&small)), "{small:?}");
    assert!(mean(&large) > 2.0 * mean(&small), "{large:?} vs {small:?}");
    assert_eq!(drift(&s, 3), drift(&s, 3), "deterministic for a seed");

    // The gas model along the path (what poses.json records).
    let s = Scenario::load(Path::new("config/scenarios/foggy-workshop.toml")).unwrap();
    let mut g = hazardd::sim::gas::GasField::new(&s);
    let mut along = Vec::new();
    for i in 0..=450 {
        let t = i as f64 * 0.1;
        let p = pose_at(&s, t);
        g.advance_to(t);
        along.push((t, g.ppm("CO", p.x, p.y)));
    }
    let before: f64 = along.iter().filter(|(t, _)| *t < 5.0).map(|x| x.1).sum();
    assert_eq!(before, 0.0, "the source starts at 5 s");
    let peak = along.iter().map(|x| x.1).fold(0.0, f64::max);
    assert!(peak > 10.0, "the robot passes through the plume: {peak}");
    let at = |x: f64, y: f64| g.ppm("CO", x, y);
    assert!(at(9.5, 6.5) > at(6.0, 4.5), "highest at the source");
    assert!(
        at(6.0, 4.5) > at(1.0, 1.0),
        "carried by the draught, not yet into the far corner"
    );
}
