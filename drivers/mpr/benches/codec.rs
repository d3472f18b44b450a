//! Decoder throughput over a realistic byte stream (default sweeps plus
//! status frames), in bytes per second: a 4 Mbit/s line is 400 000 B/s.

use bytes::BytesMut;
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use mpr::device::{DeviceEncoder, SweepGeometry, synth_amplitudes};
use mpr::msg::Message;
use mpr::scan::{RadarScan, ScanConfig};
use mpr::{MprCodec, SweepView};
use std::hint::black_box;
use tokio_util::codec::Decoder;

fn stream() -> Vec<u8> {
    let g = SweepGeometry::default();
    let mut dev = DeviceEncoder::new();
    let mut out = BytesMut::new();
    let mut amps = Vec::new();
    for k in 0..10 {
        let targets: Vec<Option<f32>> = (0..g.n_angles)
            .map(|a| Some(2.0 + ((a + k) % 50) as f32 * 0.2))
            .collect();
        synth_amplitudes(&g, &targets, 60.0, 5.0, &mut amps);
        dev.sweep(
            &g,
            k as u64 * 400_000,
            k as u64 * 400_000 + 399_000,
            &amps,
            &mut out,
        );
        dev.message(
            &Message::Status {
                rf_temp_c: 40.0,
                board_temp_c: 35.0,
                motor_state: 2,
                sweep_rate_hz: 2.5,
                error_flags: 0,
            },
            &mut out,
        );
    }
    out.to_vec()
}

fn bench(c: &mut Criterion) {
    let bytes = stream();
    let mut g = c.benchmark_group("mpr");
    g.throughput(Throughput::Bytes(bytes.len() as u64));
    let mut codec = MprCodec::default();
    let mut buf = BytesMut::with_capacity(64 * 1024);
    g.bench_function("decode_frames", |b| {
        b.iter(|| {
            let mut n = 0;
            // Arrives in 4 KiB reads, as from a serial port.
            for chunk in bytes.chunks(4096) {
                buf.extend_from_slice(chunk);
                while let Some(f) = codec.decode(&mut buf).unwrap() {
                    n += f.payload.len();
                }
            }
            black_box(n)
        })
    });
    let mut scan = RadarScan::default();
    let cfg = ScanConfig::default();
    g.bench_function("decode_frames_and_scans", |b| {
        b.iter(|| {
            for chunk in bytes.chunks(4096) {
                buf.extend_from_slice(chunk);
                while let Some(f) = codec.decode(&mut buf).unwrap() {
                    if let Ok(s) = SweepView::parse(&f.payload) {
                        scan.from_sweep(&s, &cfg, 0);
                    }
                }
            }
            black_box(scan.len())
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
