//! Frame reassembly allocates nothing per packet (counting allocator).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use thermal::gvsp::{Completed, Leader, MONO16, Reassembler, encode_frame};

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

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
    let before = ALLOCATIONS.load(Ordering::Relaxed);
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
        ALLOCATIONS.load(Ordering::Relaxed) - before,
        0,
        "allocations during 6 × 453 packets"
    );
}
