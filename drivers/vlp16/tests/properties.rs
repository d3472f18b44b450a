//! Property tests: encode → decode round trip; arbitrary bytes never panic.

use proptest::prelude::*;
use vlp16::position::{PositionPacket, parse_nmea};
use vlp16::rotation::{Assembler, AssemblerConfig};
use vlp16::{DataPacket, Decoder, DecoderConfig, Frame, PacketEncoder, ReturnMode};

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn encode_then_decode_round_trips(
        azimuth0 in 0u16..36000,
        step in 1u16..100,
        ts in 0u32..3_600_000_000,
        dist in proptest::collection::vec(0u16..65535, 384),
        refl in proptest::collection::vec(any::<u8>(), 384),
    ) {
        let mut e = PacketEncoder::new(ReturnMode::Strongest, 0x22);
        for b in 0..12 {
            e.set_azimuth(b, ((azimuth0 as u32 + step as u32 * b as u32) % 36000) as u16);
            for c in 0..32 {
                e.set_channel(b, c, dist[b * 32 + c], refl[b * 32 + c]);
            }
        }
        e.set_timestamp(ts);
        let p = DataPacket::parse(e.bytes()).unwrap();
        prop_assert_eq!(p.timestamp_us(), ts);
        let d = Decoder::new(DecoderConfig { frame: Frame::Velodyne, vertical_offset: false, min_range_m: 0.0, max_range_m: 200.0, ..Default::default() });
        let mut i = 0;
        d.decode(&p, |pt| {
            let raw = dist[i];
            assert_eq!(pt.intensity, refl[i]);
            assert_eq!(pt.valid, raw > 0 && raw as f32 * 0.002 <= 200.0);
            // The range is recovered from the coordinates.
            let r = (pt.x * pt.x + pt.y * pt.y + pt.z * pt.z).sqrt();
            assert!((r - raw as f32 * 0.002).abs() < 1e-3 + raw as f32 * 1e-6, "{r} vs {raw}");
            i += 1;
        });
        prop_assert_eq!(i, 384);
    }

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..1400)) {
        let d = Decoder::new(DecoderConfig::default());
        let mut asm = Assembler::new(AssemblerConfig { max_columns: 64, ..Default::default() });
        if let Ok(p) = DataPacket::parse(&bytes) {
            asm.push(&d, &p, 0, &mut |_| {});
        }
        if let Ok(p) = PositionPacket::parse(&bytes) {
            let _ = p.nmea().map(parse_nmea);
            let _ = (p.pps(), p.timestamp_us(), p.board_temperatures_c());
        }
        let _ = parse_nmea(&String::from_utf8_lossy(&bytes));
    }

    /// Noise on the position port cannot pose as a position packet (and so
    /// as a GPS fix or a board temperature).
    #[test]
    fn no_random_512_byte_buffer_is_a_position_packet(bytes in proptest::collection::vec(any::<u8>(), 512)) {
        prop_assert!(PositionPacket::parse(&bytes).is_err());
    }

    /// Nor can noise confined to the fields a real packet uses (the
    /// reserved bytes zero): the NMEA field's shape and checksum reject it.
    #[test]
    fn noise_in_the_used_fields_is_not_a_position_packet(
        used in proptest::collection::vec(any::<u8>(), 334 - 187),
    ) {
        let mut b = [0u8; 512];
        b[187..187 + used.len()].copy_from_slice(&used);
        prop_assume!(b[206] != 0);
        prop_assert!(PositionPacket::parse(&b).is_err());
    }

    #[test]
    fn valid_flags_with_random_contents_decode_and_assemble(
        body in proptest::collection::vec(any::<u8>(), 1206),
        ts in proptest::collection::vec(any::<u32>(), 1..20),
    ) {
        let mut bytes = body;
        for b in 0..12 {
            bytes[b * 100] = 0xFF;
            bytes[b * 100 + 1] = 0xEE;
            let az = u16::from_le_bytes([bytes[b * 100 + 2], bytes[b * 100 + 3]]) % 36000;
            bytes[b * 100 + 2..b * 100 + 4].copy_from_slice(&az.to_le_bytes());
        }
        let d = Decoder::new(DecoderConfig::default());
        let mut asm = Assembler::new(AssemblerConfig { max_columns: 128, ..Default::default() });
        for t in ts {
            bytes[1200..1204].copy_from_slice(&t.to_le_bytes());
            let p = DataPacket::parse(&bytes).unwrap();
            asm.push(&d, &p, 0, &mut |r| { let _ = r.iter().count(); });
        }
        asm.flush(&mut |r| { let _ = r.iter_firing_order().count(); });
    }

    #[test]
    fn truncated_packets_are_length_errors(len in 0usize..1206) {
        let e = PacketEncoder::default();
        prop_assert!(DataPacket::parse(&e.bytes()[..len]).is_err());
    }
}
