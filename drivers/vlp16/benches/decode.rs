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
}

criterion_group!(benches, bench);
criterion_main!(benches);
