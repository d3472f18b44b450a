//! Packet decoding and rotation assembly throughput, in points per second
//! (384 channel slots per packet, valid or not, as velodyne_decoder counts).

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use std::hint::black_box;
use vlp16::rotation::{Assembler, AssemblerConfig};
use vlp16::{DataPacket, Decoder, DecoderConfig, Interpolation, PacketEncoder, ReturnMode};

/// One rotation of single-return packets at 600 rpm with realistic ranges.
fn rotation_packets() -> Vec<[u8; 1206]> {
    (0..754u32)
        .map(|i| {
            let mut e = PacketEncoder::new(ReturnMode::Strongest, 0x22);
            for b in 0..12u32 {
                e.set_azimuth(b as usize, ((i * 480 + b * 40) % 36000) as u16);
                for c in 0..32u32 {
                    let d = 500 + (i * 7 + b * 13 + c * 31) % 4000;
                    e.set_channel(
                        b as usize,
                        c as usize,
                        if (i + c) % 9 == 0 { 0 } else { d as u16 },
                        c as u8,
                    );
                }
            }
            e.set_timestamp(i * 1327);
            *e.bytes()
        })
        .collect()
}

/// A 60 s stream at 600 rpm, as `hazardd decode` sees a long capture:
/// 45 240 different packets (54.6 MB, far beyond any cache), azimuth
/// advancing 0.2° per firing pair as the sensor does, ranges of a 12 × 8 m
/// room seen from off its centre (floor and ceiling for the tilted lasers),
/// 8 % dropouts. Rotation assembly cuts about 600 rotations out of it.
fn long_stream() -> Vec<[u8; 1206]> {
    let el = vlp16::Model::Vlp16.elevations_deg();
    let mut rng_state = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = move || {
        rng_state ^= rng_state << 13;
        rng_state ^= rng_state >> 7;
        rng_state ^= rng_state << 17;
        rng_state
    };
    let mut e = PacketEncoder::new(ReturnMode::Strongest, 0x22);
    (0..45_240u32)
        .map(|i| {
            e.clear_channels();
            for b in 0..12u32 {
                // 600 rpm: 0.0216° per µs, 110.592 µs between firing pairs.
                let az = ((i * 12 + b) as f64 * 110.592 * 0.0216 * 100.0) as u32 % 36000;
                e.set_azimuth(b as usize, az as u16);
                for c in 0..32u32 {
                    if next() % 100 < 8 {
                        continue;
                    }
                    let a = (az as f64 / 100.0).to_radians();
                    let w = el[(c % 16) as usize].to_radians();
                    // Walls at x = 7, -5 and y = 5, -3 from the sensor;
                    // floor 0.6 m below, ceiling 2 m above.
                    let (dx, dy) = (a.cos() * w.cos(), a.sin() * w.cos());
                    let mut r: f64 = 100.0;
                    for (d, wall) in [(dx, 7.0), (-dx, 5.0), (dy, 5.0), (-dy, 3.0)] {
                        if d > 1e-6 {
                            r = r.min(wall / d);
                        }
                    }
                    let dz = w.sin();
                    if dz < -1e-6 {
                        r = r.min(-0.6 / dz);
                    } else if dz > 1e-6 {
                        r = r.min(2.0 / dz);
                    }
                    let noise = (next() % 20) as f64 * 0.001;
                    e.set_channel(
                        b as usize,
                        c as usize,
                        ((r + noise) / 0.002) as u16,
                        (next() % 100) as u8,
                    );
                }
            }
            e.set_timestamp((i as u64 * 1327 % 3_600_000_000) as u32);
            *e.bytes()
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let pkts = rotation_packets();
    let mut g = c.benchmark_group("vlp16");
    g.throughput(Throughput::Elements(384 * pkts.len() as u64));
    for interp in [Interpolation::Rate, Interpolation::PerBlock] {
        let decoder = Decoder::new(DecoderConfig {
            interpolation: interp,
            ..Default::default()
        });
        g.bench_function(format!("decode_rotation_{interp:?}"), |b| {
            b.iter(|| {
                for p in &pkts {
                    let p = DataPacket::parse(black_box(p)).unwrap();
                    // black_box every point so that no field's computation
                    // is optimised away.
                    decoder.decode(&p, |pt| {
                        black_box(pt);
                    });
                }
            })
        });
    }
    let decoder = Decoder::new(DecoderConfig::default());
    let mut asm = Assembler::new(AssemblerConfig::default());
    g.bench_function("decode_and_assemble_rotation", |b| {
        b.iter(|| {
            let mut n = 0;
            for p in &pkts {
                let p = DataPacket::parse(black_box(p)).unwrap();
                asm.push(&decoder, &p, 0, &mut |r| n += r.points());
            }
            black_box(n)
        })
    });
    g.finish();
    // The realistic case: every packet of a long capture, once per
    // iteration, through decoding and rotation assembly.
    let stream = long_stream();
    let mut g = c.benchmark_group("vlp16_stream");
    g.sample_size(10);
    g.throughput(Throughput::Elements(384 * stream.len() as u64));
    let mut asm = Assembler::new(AssemblerConfig::default());
    g.bench_function("decode_and_assemble_60s", |b| {
        b.iter(|| {
            let (mut n, mut rotations) = (0, 0);
            for p in &stream {
                let p = DataPacket::parse(black_box(p)).unwrap();
                asm.push(&decoder, &p, 0, &mut |r| {
                    n += r.points();
                    rotations += 1;
                });
            }
            assert!(rotations >= 590, "{rotations} rotations");
            black_box(n)
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
