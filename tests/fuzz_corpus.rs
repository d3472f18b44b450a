//! The fuzz corpus, replayed on the stable toolchain: every file under
//! `fuzz/corpus/TARGET/` (seeds from our own encoders, inputs libFuzzer
//! found new coverage with, and `crash-*` regressions of bugs it found)
//! goes through the same `hazardd::fuzzing` entry point the fuzz target
//! calls. A parser that panics on any of them fails here, in CI.
//!
//! The fuzzing itself runs on nightly: `cargo +nightly fuzz run TARGET`
//! (README, "Fuzzing").

use std::path::{Path, PathBuf};

use hazardd::fuzzing::TARGETS;

fn corpus(target: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fuzz/corpus")
        .join(target)
}

#[test]
fn every_corpus_file_replays_without_a_panic() {
    for (name, run) in TARGETS {
        let dir = corpus(name);
        let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .map(|e| e.unwrap().path())
            .collect();
        files.sort();
        assert!(!files.is_empty(), "{name}: no corpus in {}", dir.display());
        for f in &files {
            let bytes = std::fs::read(f).unwrap();
            let r = std::panic::catch_unwind(|| run(&bytes));
            assert!(r.is_ok(), "{name}: {} panics", f.display());
        }
        eprintln!("{name}: {} inputs", files.len());
    }
}

#[test]
fn every_target_has_a_fuzz_target_file() {
    for (name, _) in TARGETS {
        let f = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("fuzz/fuzz_targets/{name}.rs"));
        let text = std::fs::read_to_string(&f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        assert!(
            text.contains(&format!("hazardd::fuzzing::{name}(")),
            "{}",
            f.display()
        );
    }
}

/// Writes the seed inputs, from the project's own encoders and files.
/// Ignored: run it when a format changes, then commit the files.
#[test]
#[ignore]
fn write_seed_corpus() {
    use hazardd::sim::scenario::Scenario;
    use hazardd::sim::sensors::{LidarSim, RadarSim, position_packet};
    let write = |target: &str, name: &str, bytes: &[u8]| {
        let dir = corpus(target);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join(format!("seed-{name}")), bytes).unwrap();
    };
    let prefixed = |dgrams: &mut dyn Iterator<Item = Vec<u8>>| {
        let mut out = Vec::new();
        for d in dgrams {
            out.extend_from_slice(&(d.len() as u16).to_be_bytes());
            out.extend_from_slice(&d);
        }
        out
    };
    let s = Scenario::load(Path::new("config/scenarios/foggy-workshop.toml")).unwrap();
    let mut lidar = LidarSim::new(&s, 1);
    let one = lidar.next_packet().1.to_vec();
    write("vlp16_data", "one-packet", &one);
    let mut packets = (0..80).map(|_| lidar.next_packet().1.to_vec());
    write("vlp16_data", "80-packets", &prefixed(&mut packets));
    let mut pos = [0u8; 512];
    position_packet(12.5, &mut pos);
    write("vlp16_position", "gprmc-locked", &pos);
    let mut radar = RadarSim::new(&s, 1);
    let mut stream = bytes::BytesMut::new();
    radar.sweep(0, &mut stream);
    write("mpr_stream", "one-sweep", &stream);
    let mut ack = vec![0, 0, 0, 0x81, 0, 4, 0, 1];
    ack.extend_from_slice(&0x12345678u32.to_be_bytes());
    write("gvcp", "readreg-ack", &ack);
    let mut disc = vec![0, 0, 0, 0x03, 0, 248, 0, 1];
    disc.resize(8 + 248, 0);
    write("gvcp", "discovery-ack", &disc);
    write("gvcp", "local-url", b"Local:flir.zip;10000000;4a3b");
    let leader = thermal::gvsp::Leader {
        timestamp: 1,
        pixel_format: 0x0110_0007,
        width: 16,
        height: 4,
    };
    let pixels: Vec<u8> = (0..16 * 4 * 2).map(|i| i as u8).collect();
    let mut dg = Vec::new();
    thermal::gvsp::encode_frame(1, &leader, &pixels, 64, |p| dg.push(p.to_vec()));
    write("gvsp", "16x4-mono16", &prefixed(&mut dg.into_iter()));
    write(
        "genicam_xml",
        "minimal",
        br#"<?xml version="1.0"?><RegisterDescription ModelName="Fake" VendorName="hazardd"><Integer Name="Width"><pValue>WidthReg</pValue></Integer><IntReg Name="WidthReg"><Address>0x100</Address><Length>4</Length><AccessMode>RW</AccessMode><pPort>Device</pPort><Sign>Unsigned</Sign><Endianess>BigEndian</Endianess></IntReg><Enumeration Name="PixelFormat"><EnumEntry Name="Mono16"><Value>17825799</Value></EnumEntry><pValue>PfReg</pValue></Enumeration><IntReg Name="PfReg"><Address>0x104</Address><Length>4</Length><AccessMode>RW</AccessMode><pPort>Device</pPort></IntReg><Command Name="AcquisitionStart"><pValue>AcqReg</pValue><CommandValue>1</CommandValue></Command><IntReg Name="AcqReg"><Address>0x108</Address><Length>4</Length><AccessMode>WO</AccessMode><pPort>Device</pPort></IntReg></RegisterDescription>"#,
    );
    write(
        "pcd",
        "ascii",
        b"VERSION 0.7\nFIELDS x y z temperature\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\nWIDTH 3\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\nDATA ascii\n1 2 0.5 80\n1.1 2 0.5 85\n5 5 1 20\n",
    );
    let mut bin = Vec::new();
    hazardd::pcd::PcdWriter {
        fields: &[
            ("x", hazardd::pcd::FieldType::F(4)),
            ("y", hazardd::pcd::FieldType::F(4)),
            ("z", hazardd::pcd::FieldType::F(4)),
            ("temperature", hazardd::pcd::FieldType::F(4)),
        ],
    }
    .header(2, &mut bin)
    .unwrap();
    for v in [1.0f32, 2.0, 0.5, 80.0, 1.1, 2.0, 0.5, 85.0] {
        bin.extend_from_slice(&v.to_le_bytes());
    }
    write("pcd", "binary", &bin);
    let ck: Vec<u16> = (0..12).map(|i| 29_315 + i * 100).collect();
    let f = thermal::ThermalFrame::from_centikelvin(4, 3, &ck);
    let dir = tempfile::tempdir().unwrap();
    for ext in ["pgm", "png"] {
        let p = dir.path().join(format!("f.{ext}"));
        match ext {
            "pgm" => f.write_pgm(&p).unwrap(),
            _ => f.write_png(&p).unwrap(),
        }
        write("thermal_frame", ext, &std::fs::read(&p).unwrap());
    }
    for (name, line) in [
        (
            "subscribe",
            r#"{"type":"subscribe","topics":["hazards","health"],"since_seq":41}"#,
        ),
        (
            "auth",
            r#"{"type":"auth","token":"replace-with-a-long-random-token"}"#,
        ),
        (
            "ingest",
            r#"{"type":"ingest","readings":[{"sensor":"gas0","species":"CO","ppm":120.5,"position":[1,2,0]}],"pose":{"x":1,"y":2,"yaw":0.5}}"#,
        ),
        (
            "hazard",
            r#"{"type":"hazard","seq":7,"hazard":{"id":"a-1","kind":"remote_hotspot","level":"critical","state":"raised","first_seen":{"utc":"2026-12-18T10:00:00Z"},"last_seen":{"utc":"2026-12-18T10:00:01Z"},"position":[1,2,0.5],"value":{"value":300.0,"unit":"degC"},"sources":["thermal"],"details":{}}}"#,
        ),
    ] {
        write("feed_line", name, line.as_bytes());
    }
    write("config", "demo", hazardd::config::DEMO_TOML.as_bytes());
    write(
        "config",
        "problems",
        b"[feed]\nmax_clints = 3\n[tracker]\nraise_after = 0\n[bogus]\nx = 1\n",
    );
}
