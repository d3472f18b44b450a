//! Property tests: encode → decode round trip under any chunking and with
//! garbage in between; arbitrary bytes never panic.

use bytes::BytesMut;
use mpr::MprCodec;
use mpr::frame::{FrameType, encode_frame};
use mpr::msg::{Message, SweepView};
use proptest::prelude::*;
use tokio_util::codec::Decoder;

fn frame_strategy() -> impl Strategy<Value = (u8, u16, Vec<u8>)> {
    (
        any::<u8>(),
        any::<u16>(),
        proptest::collection::vec(any::<u8>(), 0..600),
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn round_trip_with_garbage_and_any_chunking(
        frames in proptest::collection::vec(frame_strategy(), 1..8),
        garbage in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..40), 8),
        chunk in 1usize..700,
    ) {
        let mut wire = Vec::new();
        for (i, (ty, seq, payload)) in frames.iter().enumerate() {
            // Garbage without the sync word, so it cannot start a frame.
            wire.extend(garbage[i].iter().copied().filter(|&b| b != 0xA5));
            let mut b = BytesMut::new();
            encode_frame(FrameType::from_byte(*ty), *seq, payload, &mut b);
            wire.extend_from_slice(&b);
        }
        let mut codec = MprCodec::new(1024);
        let mut buf = BytesMut::new();
        let mut got = Vec::new();
        for c in wire.chunks(chunk) {
            buf.extend_from_slice(c);
            while let Some(f) = codec.decode(&mut buf).unwrap() {
                got.push((f.ty.to_byte(), f.seq, f.payload.to_vec()));
            }
        }
        prop_assert_eq!(got, frames);
        prop_assert_eq!(codec.stats.errors(), 0);
    }

    #[test]
    fn arbitrary_bytes_never_panic_and_never_grow_unbounded(
        bytes in proptest::collection::vec(any::<u8>(), 0..4096),
        chunk in 1usize..512,
    ) {
        let mut codec = MprCodec::new(2048);
        let mut buf = BytesMut::new();
        for c in bytes.chunks(chunk) {
            buf.extend_from_slice(c);
            while let Some(f) = codec.decode(&mut buf).unwrap() {
                let _ = Message::parse(&f);
                let _ = SweepView::parse(&f.payload);
            }
            prop_assert!(buf.len() <= 2048 + 14 + chunk);
        }
    }

    #[test]
    fn arbitrary_payloads_never_panic(ty in any::<u8>(), payload in proptest::collection::vec(any::<u8>(), 0..200)) {
        let f = mpr::Frame { ty: FrameType::from_byte(ty), seq: 0, payload: payload.clone().into() };
        let _ = Message::parse(&f);
        if let Ok(s) = SweepView::parse(&payload) {
            let mut scan = mpr::RadarScan::default();
            scan.from_sweep(&s, &mpr::ScanConfig::default(), 0);
        }
    }
}
