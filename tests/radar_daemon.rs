//! The daemon's radar task over a real pseudo-terminal, and `radar-dump`.

mod common;
#[path = "support/output.rs"]
mod output;
#[path = "support/pty.rs"]
mod pty_support;

use std::time::Duration;

use bytes::BytesMut;
use common::{Daemon, Fixtures, wait_hazard};
use hazardd::health::State;
use mpr::device::{DeviceEncoder, SweepGeometry, synth_amplitudes};
use mpr::frame::{FrameType, encode_frame};
use mpr::msg::Message;
use pty_support::Pty;

const T: Duration = Duration::from_secs(10);

fn sweeps(dev: &mut DeviceEncoder, n: usize) -> Vec<u8> {
    let g = SweepGeometry::default();
    let mut wire = BytesMut::new();
    let mut amps = vec![];
    for k in 0..n {
        let t: Vec<Option<f32>> = (0..g.n_angles)
            .map(|a| Some(1.0 + (a as usize % 30) as f32 * 0.25))
            .collect();
        synth_amplitudes(&g, &t, 60.0, 4.0, &mut amps);
        dev.sweep(
            &g,
            k as u64 * 400_000,
            k as u64 * 400_000 + 399_000,
            &amps,
            &mut wire,
        );
    }
    wire.to_vec()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn radar_sweeps_health_lost_and_back() {
    let dir = tempfile::tempdir().unwrap();
    let fx = Fixtures::new(dir.path());
    let link = dir.path().join("ttyMPR0");
    let mut pty = Pty::open(&link);
    let extra = format!(
        "[radar]\nenabled = true\ndevice = \"{}\"\ntimeout_ms = 600\n",
        link.display()
    );
    let d = Daemon::start(dir.path(), &fx.config(&extra));
    let mut c = d.subscriber(None).await;
    // Silent at first: the radar is lost.
    let (_, lost) = wait_hazard(&mut c, "sensor_lost", "raised", T).await;
    assert_eq!(lost.details["key"], "radar");
    let mut dev = DeviceEncoder::new();
    let bytes = sweeps(&mut dev, 4);
    let writer = std::thread::spawn(move || {
        pty.paced_write(&bytes);
        pty
    });
    let (_, back) = wait_hazard(&mut c, "sensor_lost", "cleared", T).await;
    assert_eq!(back.id, lost.id);
    let mut pty = writer.join().unwrap();
    let h = loop {
        let h = common::component_health(&mut c, "radar").await;
        if h.items >= 4 {
            break h;
        }
    };
    assert_eq!(h.items, 4);
    assert_eq!(h.expected_hz, Some(2.5));
    assert!(h.message.contains("last scan 180 beams"), "{}", h.message);
    // Corruption is counted, not fatal.
    let mut bad = BytesMut::new();
    encode_frame(FrameType::Status, 1, b"xx", &mut bad);
    let n = bad.len();
    bad[n - 1] ^= 1;
    let mut wire = bad.to_vec();
    wire.extend_from_slice(b"garbage");
    wire.extend(sweeps(&mut dev, 1));
    pty.paced_write(&wire);
    let h = loop {
        let h = common::component_health(&mut c, "radar").await;
        if h.items >= 5 {
            break h;
        }
    };
    assert!(h.drops >= 1, "{h:?}");
    assert!(h.message.contains("1 crc errors"), "{}", h.message);
    // A device error flag degrades health.
    let mut wire = BytesMut::new();
    dev.message(
        &Message::Status {
            rf_temp_c: 30.0,
            board_temp_c: 30.0,
            motor_state: 3,
            sweep_rate_hz: 0.0,
            error_flags: 1,
        },
        &mut wire,
    );
    wire.extend_from_slice(&sweeps(&mut dev, 1));
    pty.paced_write(&wire);
    let mut state = State::Ok;
    for _ in 0..20 {
        state = common::component_health(&mut c, "radar").await.state;
        if state == State::Degraded {
            break;
        }
    }
    assert_eq!(state, State::Degraded);
    // Unplugged: lost again.
    drop(pty);
    std::fs::remove_file(&link).unwrap();
    let (_, again) = wait_hazard(&mut c, "sensor_lost", "raised", T).await;
    assert_eq!(again.details["key"], "radar");
}

#[test]
fn radar_dump_of_a_file_with_garbage_gives_frames_and_counts() {
    let dir = tempfile::tempdir().unwrap();
    let mut dev = DeviceEncoder::new();
    let mut wire = b"\x01\x02junk".to_vec();
    wire.extend(sweeps(&mut dev, 2));
    let mut m = BytesMut::new();
    dev.message(
        &Message::Hello {
            serial: 9,
            firmware: 3,
            name: "bench".into(),
        },
        &mut m,
    );
    wire.extend_from_slice(&m);
    let mut bad = BytesMut::new();
    encode_frame(FrameType::Status, 9, b"abc", &mut bad);
    let n = bad.len();
    bad[n - 3] ^= 0x10;
    wire.extend_from_slice(&bad);
    wire.extend_from_slice(&[0xA5, 0x5A, 1, 0x10, 0, 0, 0xff, 0xff, 0xff, 0xff]);
    let path = dir.path().join("capture.bin");
    std::fs::write(&path, &wire).unwrap();
    let out = std::process::Command::new(common::bin("hazardd"))
        .args(["radar-dump"])
        .arg(&path)
        .output()
        .unwrap();
    let lines = output::json_lines(&out);
    assert_eq!(lines.len(), 4);
    assert_eq!(lines[0]["frame_type"], "sweep");
    assert_eq!(lines[0]["sweep"]["returns"], 180);
    assert_eq!(lines[2]["message"]["name"], "bench");
    let s = &lines[3];
    assert_eq!(s["type"], "summary");
    assert_eq!(s["frames"], 3);
    assert_eq!(s["crc_errors"], 1);
    assert_eq!(s["oversize"], 1);
    assert!(s["garbage_bytes"].as_u64().unwrap() >= 6);
    // Pure garbage: counts, exit 0, no crash.
    std::fs::write(&path, vec![0xA5u8; 5000]).unwrap();
    let out = std::process::Command::new(common::bin("hazardd"))
        .arg("radar-dump")
        .arg(&path)
        .output()
        .unwrap();
    let last = output::json_lines(&out).pop().unwrap();
    assert_eq!(last["frames"], 0);
}

#[test]
fn radar_dump_of_a_live_device() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("ttyMPR0");
    let mut pty = Pty::open(&link);
    let child = std::process::Command::new(common::bin("hazardd"))
        .arg("radar-dump")
        .arg(&link)
        .args(["--frames", "2", "--duration-s", "10"])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let mut dev = DeviceEncoder::new();
    pty.paced_write(&sweeps(&mut dev, 2));
    let out = child.wait_with_output().unwrap();
    let text = output::stdout(&out);
    assert!(
        text.lines().next().unwrap().contains("\"connected\""),
        "{text}"
    );
    assert_eq!(
        text.matches("\"frame_type\":\"sweep\"").count(),
        2,
        "{text}"
    );
    assert!(text.lines().last().unwrap().contains("\"summary\""));
}
