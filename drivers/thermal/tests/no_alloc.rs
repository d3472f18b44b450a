//! Frame reassembly allocates nothing per packet (counting allocator).

#[path = "../../../tests/support/counting_alloc.rs"]
mod counting_alloc;

use counting_alloc::allocations;
use thermal::gvsp::{Completed, Leader, MONO16, Reassembler, encode_frame};

#[test]
fn reassembly_allocates_nothing_per_packet() {
    let pixels: Vec<u8> = (0..640 * 480 * 2).map(|i| (i % 251) as u8).collect();
    let l = Leader {
        timestamp: 0,
        pixel_format: MONO16,
        width: 640,
        height: 480,
    };
    let mut frames = vec![];
    for b in 1..=6u16 {
        let mut pkts = vec![];
        encode_frame(b, &l, &pixels, 1364, |p| pkts.push(p.to_vec()));
        frames.push(pkts);
    }
    let mut r = Reassembler::new(1364, 640 * 480 * 2);
    let before = allocations();
    let mut done = 0;
    for f in &frames {
        for p in f {
            if let Some(Completed::Frame(i)) = r.push(p) {
                assert!(r.frame(i).complete);
                done += 1;
            }
        }
    }
    assert_eq!(done, 6);
    assert_eq!(
        allocations() - before,
        0,
        "allocations during 6 × 453 packets"
    );
}
