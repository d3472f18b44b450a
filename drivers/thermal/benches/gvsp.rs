//! The receive path over prepared packets: 640×480 Mono16 frames (453
//! packets each) through the reassembler. At 50 Hz the camera sends
//! 22 650 packets/s; the budget is 5 % of a core.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use std::hint::black_box;
use thermal::gvsp::{Completed, Leader, MONO16, Reassembler, encode_frame};

fn bench(c: &mut Criterion) {
    let pixels: Vec<u8> = (0..640 * 480 * 2).map(|i| (i % 253) as u8).collect();
    let l = Leader {
        timestamp: 1,
        pixel_format: MONO16,
        width: 640,
        height: 480,
    };
    let mut frames: Vec<Vec<Vec<u8>>> = Vec::new();
    for b in 1..=4u16 {
        let mut pkts = vec![];
        encode_frame(b, &l, &pixels, 1364, |p| pkts.push(p.to_vec()));
        frames.push(pkts);
    }
    let mut g = c.benchmark_group("gvsp");
    g.throughput(Throughput::Elements(frames.len() as u64));
    let mut r = Reassembler::new(1364, 640 * 480 * 2);
    g.bench_function("reassemble_640x480_mono16_frames", |b| {
        b.iter(|| {
            let mut n = 0;
            for f in &frames {
                for p in f {
                    if let Some(Completed::Frame(i)) = r.push(black_box(p)) {
                        n += r.frame(i).size;
                    }
                }
            }
            black_box(n)
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
