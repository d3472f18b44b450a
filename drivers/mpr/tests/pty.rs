//! The serial source over a real pseudo-terminal pair, with a device-side
//! writer that paces bytes at the baud rate (a pty does not throttle).

#[path = "../../../tests/support/pty.rs"]
mod pty_support;

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use pty_support::{BAUD, Pty};

use bytes::BytesMut;
use mpr::device::{DeviceEncoder, SweepGeometry, synth_amplitudes};
use mpr::frame::{FrameType, encode_frame};
use mpr::msg::Message;
use mpr::scan::{RadarScan, ScanConfig};
use mpr::source::{Event, SerialConfig, SerialSource};
use mpr::{MprCodec, SweepView};
use tokio_util::codec::Decoder;

fn source(link: &Path) -> SerialSource {
    SerialSource::new(SerialConfig {
        path: link.to_path_buf(),
        baud: BAUD,
        max_payload: 64 * 1024,
        reopen_min: Duration::from_millis(20),
        reopen_max: Duration::from_millis(200),
    })
}

async fn connect(src: &mut SerialSource) {
    for _ in 0..50 {
        if let Event::Connected = src.next(Duration::from_millis(100)).await {
            return;
        }
    }
    panic!("did not connect");
}

/// Collects frames until `n` arrived (or a timeout).
async fn frames(src: &mut SerialSource, n: usize) -> Vec<mpr::Frame> {
    let mut out = vec![];
    let end = Instant::now() + Duration::from_secs(10);
    while out.len() < n && Instant::now() < end {
        match src.next(Duration::from_millis(200)).await {
            Event::Frame(f) => out.push(f),
            Event::Timeout => {}
            other => panic!("unexpected {other:?}"),
        }
    }
    out
}

fn targets(g: &SweepGeometry, k: usize) -> Vec<Option<f32>> {
    (0..g.n_angles as usize)
        .map(|a| {
            if a % 7 == 3 {
                None
            } else {
                Some(1.0 + ((a + k) % 40) as f32 * 0.3)
            }
        })
        .collect()
}

fn dir() -> (tempfile::TempDir, PathBuf) {
    let d = tempfile::tempdir().unwrap();
    let link = d.path().join("ttyMPR0");
    (d, link)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sweeps_arrive_paced_and_give_scans_and_start_is_sent() {
    let (_d, link) = dir();
    let mut pty = Pty::open(&link);
    let mut src = source(&link);
    connect(&mut src).await;
    // The host sent START.
    let mut buf = [0u8; 64];
    let n = pty.master.read(&mut buf).unwrap();
    let mut codec = MprCodec::default();
    let mut b = BytesMut::from(&buf[..n]);
    assert_eq!(codec.decode(&mut b).unwrap().unwrap().ty, FrameType::Start);

    let g = SweepGeometry::default();
    let mut dev = DeviceEncoder::new();
    let mut wire = BytesMut::new();
    dev.message(
        &Message::Hello {
            serial: 7,
            firmware: 0x0100,
            name: "MPR sim".into(),
        },
        &mut wire,
    );
    let mut amps = vec![];
    for k in 0..3 {
        synth_amplitudes(&g, &targets(&g, k), 60.0, 4.0, &mut amps);
        dev.sweep(
            &g,
            k as u64 * 400_000,
            k as u64 * 400_000 + 399_000,
            &amps,
            &mut wire,
        );
    }
    dev.message(
        &Message::Status {
            rf_temp_c: 41.0,
            board_temp_c: 38.5,
            motor_state: 2,
            sweep_rate_hz: 2.5,
            error_flags: 0,
        },
        &mut wire,
    );
    let bytes = wire.to_vec();
    let t0 = Instant::now();
    let writer = std::thread::spawn(move || {
        pty.paced_write(&bytes);
        pty
    });
    let got = frames(&mut src, 5).await;
    let elapsed = t0.elapsed();
    let _pty = writer.join().unwrap();
    assert_eq!(got.len(), 5);
    assert_eq!(
        got.iter().map(|f| f.ty).collect::<Vec<_>>(),
        vec![
            FrameType::Hello,
            FrameType::Sweep,
            FrameType::Sweep,
            FrameType::Sweep,
            FrameType::Status
        ]
    );
    // 3 × 26.7 kB at 92 160 B/s: the line, not the decoder, sets the pace.
    assert!(elapsed >= Duration::from_millis(800), "{elapsed:?}");
    let mut scan = RadarScan::default();
    for (k, f) in got[1..4].iter().enumerate() {
        let s = SweepView::parse(&f.payload).unwrap();
        scan.from_sweep(&s, &ScanConfig::default(), 0);
        for (a, t) in targets(&g, k).iter().enumerate() {
            match t {
                Some(r) => assert!(
                    (scan.ranges_m[a] - r).abs() < 0.02,
                    "angle {a}: {} vs {r}",
                    scan.ranges_m[a]
                ),
                None => assert!(scan.no_return[a]),
            }
        }
    }
    assert_eq!(src.stats().errors(), 0);
    assert_eq!(src.stats().seq_gaps, 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn garbage_crc_errors_oversize_and_splits_at_every_byte() {
    let (_d, link) = dir();
    let mut pty = Pty::open(&link);
    let mut src = source(&link);
    connect(&mut src).await;
    let mut wire = BytesMut::new();
    let mut dev = DeviceEncoder::new();
    let status = Message::Status {
        rf_temp_c: 20.0,
        board_temp_c: 21.0,
        motor_state: 2,
        sweep_rate_hz: 2.5,
        error_flags: 0,
    };
    wire.extend_from_slice(b"\x00\xffnoise\xa5\xa5");
    dev.message(&status, &mut wire);
    // A frame with a corrupted CRC.
    let mut bad = BytesMut::new();
    encode_frame(FrameType::Status, 99, b"corrupt", &mut bad);
    let n = bad.len();
    bad[n - 2] ^= 0x55;
    wire.extend_from_slice(&bad);
    // A header announcing 2 GiB.
    wire.extend_from_slice(&[0xA5, 0x5A, 1, 0x10, 0, 0, 0, 0, 0, 0x80]);
    dev.message(&status, &mut wire);
    let bytes = wire.to_vec();
    pty.paced_write(&bytes);
    let got = frames(&mut src, 2).await;
    assert_eq!(got.len(), 2);
    let s = src.stats();
    assert_eq!((s.crc_errors, s.oversize), (1, 1), "{s:?}");
    assert!(s.garbage_bytes >= 9, "{s:?}");

    // One small frame, split at every byte position.
    let mut one = BytesMut::new();
    dev.message(&status, &mut one);
    for k in 1..one.len() {
        pty.master.write_all(&one[..k]).unwrap();
        pty.master.flush().unwrap();
        tokio::time::sleep(Duration::from_millis(2)).await;
        pty.master.write_all(&one[k..]).unwrap();
        let f = frames(&mut src, 1).await;
        assert_eq!(f.len(), 1, "split at {k}");
        assert_eq!(Message::parse(&f[0]).unwrap(), Some(status.clone()));
    }
    assert_eq!(src.stats().errors(), 2, "no new errors from splits");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_device_vanishes_and_comes_back() {
    let (_d, link) = dir();
    let pty = Pty::open(&link);
    let mut src = source(&link);
    connect(&mut src).await;
    // Unplugged: the pty goes away and its by-id link with it.
    drop(pty);
    std::fs::remove_file(&link).unwrap();
    let mut disconnected = 0;
    let end = Instant::now() + Duration::from_secs(5);
    while disconnected < 3 && Instant::now() < end {
        match src.next(Duration::from_millis(100)).await {
            Event::Disconnected(why) => {
                disconnected += 1;
                assert!(!why.is_empty());
            }
            Event::Timeout => {}
            other => panic!("unexpected {other:?}"),
        }
    }
    assert!(disconnected >= 3, "retries while gone");
    assert!(!src.is_connected());
    // Plugged in again (a new pty behind the same link).
    let mut pty = Pty::open(&link);
    connect(&mut src).await;
    assert_eq!(src.connects, 2);
    let mut wire = BytesMut::new();
    DeviceEncoder::new().message(
        &Message::Error {
            code: 3,
            message: "motor restart".into(),
        },
        &mut wire,
    );
    pty.paced_write(&wire);
    let f = frames(&mut src, 1).await;
    assert_eq!(f[0].ty, FrameType::Error);
}
