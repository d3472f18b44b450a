//! Steady-state decoding and assembly allocate nothing per packet, checked
//! with a counting global allocator.

#[path = "../../../tests/support/counting_alloc.rs"]
mod counting_alloc;

use counting_alloc::allocations;
use vlp16::rotation::{Assembler, AssemblerConfig};
use vlp16::{DataPacket, Decoder, DecoderConfig, PacketEncoder, ReturnMode};

fn packets(mode: ReturnMode) -> Vec<[u8; 1206]> {
    // Three rotations at 600 rpm: 0.4° per block (0.2° per pair in dual... same per packet time).
    let per_block: u32 = if mode == ReturnMode::Dual { 0 } else { 40 };
    let n = 760 * 3;
    let mut az: u32 = 0;
    let mut ts: u32 = 0;
    (0..n)
        .map(|i| {
            let mut e = PacketEncoder::new(mode, 0x22);
            for b in 0..12 {
                let a = if mode == ReturnMode::Dual {
                    az + 40 * (b as u32 / 2)
                } else {
                    az + per_block * b as u32
                };
                e.set_azimuth(b, (a % 36000) as u16);
                for c in 0..32 {
                    e.set_channel(
                        b,
                        c,
                        1000 + ((i + c) % 500) as u16
                            + if b % 2 == 1 && c % 3 == 0 { 7 } else { 0 },
                        c as u8,
                    );
                }
            }
            e.set_timestamp(ts);
            az += if mode == ReturnMode::Dual { 240 } else { 480 };
            ts += if mode == ReturnMode::Dual { 664 } else { 1327 };
            *e.bytes()
        })
        .collect()
}

#[test]
fn decode_and_assembly_allocate_nothing_per_packet() {
    for mode in [ReturnMode::Strongest, ReturnMode::Dual] {
        let pkts = packets(mode);
        let decoder = Decoder::new(DecoderConfig::default());
        let mut asm = Assembler::new(AssemblerConfig::default());
        let mut rotations = 0;
        let mut points = 0;
        // Warm-up: one rotation.
        for p in &pkts[..800] {
            let p = DataPacket::parse(p).unwrap();
            asm.push(&decoder, &p, 0, &mut |r| rotations += r.points().min(1));
        }
        let before = allocations();
        for p in &pkts[800..] {
            let p = DataPacket::parse(p).unwrap();
            asm.push(&decoder, &p, 0, &mut |r| {
                rotations += 1;
                points += r.iter().count();
            });
        }
        let after = allocations();
        assert!(rotations >= 2, "{mode:?}: {rotations} rotations");
        assert!(points > 0);
        assert_eq!(after - before, 0, "{mode:?}: allocations in steady state");
        // The counter itself works.
        let v = std::hint::black_box(vec![1u8; 16]);
        assert!(allocations() > after);
        drop(v);
    }
}
