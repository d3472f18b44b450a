//! Arbitrary datagrams never panic the GVSP reassembler or the GVCP parser,
//! and frames survive any packet order.

use proptest::prelude::*;
use thermal::gvsp::{Completed, Leader, MONO16, Reassembler, encode_frame};

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn arbitrary_datagrams_never_panic(pkts in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..200), 0..50)) {
        let mut r = Reassembler::new(64, 4096);
        for p in &pkts {
            let _ = r.push(p);
            let _ = thermal::gvcp::parse_ack(p);
            let _ = thermal::gvcp::parse_discovery(p);
        }
        let _ = r.abandon();
    }

    #[test]
    fn any_order_reassembles(w in 1u32..40, h in 1u32..40, seed in any::<u64>()) {
        let pixels: Vec<u8> = (0..w * h * 2).map(|i| (i as u64 ^ seed) as u8).collect();
        let l = Leader { timestamp: seed, pixel_format: MONO16, width: w, height: h };
        let mut pkts = vec![];
        encode_frame(3, &l, &pixels, 100, |p| pkts.push(p.to_vec()));
        let trailer = pkts.pop().unwrap();
        let mut body = pkts.split_off(1);
        // A deterministic shuffle from the seed.
        let mut s = seed | 1;
        for i in (1..body.len()).rev() {
            s ^= s << 13; s ^= s >> 7; s ^= s << 17;
            body.swap(i, (s % (i as u64 + 1)) as usize);
        }
        let mut r = Reassembler::new(100, 40 * 40 * 2);
        r.push(&pkts[0]);
        for p in &body { prop_assert!(r.push(p).is_none()); }
        let Some(Completed::Frame(i)) = r.push(&trailer) else { panic!("no frame") };
        prop_assert!(r.frame(i).complete);
        prop_assert_eq!(&r.frame(i).data[..r.frame(i).size], &pixels[..]);
    }
}
