//! After warm-up, decoding frames and converting sweeps to scans allocates
//! nothing per frame (counting global allocator).

#[path = "../../../tests/support/counting_alloc.rs"]
mod counting_alloc;

use bytes::BytesMut;
use counting_alloc::allocations;
use mpr::device::{DeviceEncoder, SweepGeometry, synth_amplitudes};
use mpr::msg::Message;
use mpr::scan::{RadarScan, ScanConfig};
use mpr::{MprCodec, SweepView};
use tokio_util::codec::Decoder;

#[test]
fn steady_state_decoding_allocates_nothing_per_frame() {
    let g = SweepGeometry::default();
    let mut dev = DeviceEncoder::new();
    let mut wire = BytesMut::new();
    let mut amps = vec![];
    for k in 0..40u64 {
        let t: Vec<Option<f32>> = (0..g.n_angles)
            .map(|a| Some(1.0 + (a as u64 + k) as f32 % 10.0))
            .collect();
        synth_amplitudes(&g, &t, 60.0, 3.0, &mut amps);
        dev.sweep(&g, k, k + 1, &amps, &mut wire);
        dev.message(&Message::Stop, &mut wire);
    }
    let wire = wire.to_vec();
    let mut codec = MprCodec::default();
    let mut buf = BytesMut::with_capacity(128 * 1024);
    let mut scan = RadarScan::default();
    let cfg = ScanConfig::default();
    let mut frames = 0;
    let mut run = |range: std::ops::Range<usize>, frames: &mut usize| {
        for c in wire[range].chunks(4096) {
            buf.extend_from_slice(c);
            while let Some(f) = codec.decode(&mut buf).unwrap() {
                *frames += 1;
                if let Ok(s) = SweepView::parse(&f.payload) {
                    scan.from_sweep(&s, &cfg, 0);
                }
            }
        }
    };
    let half = wire.len() / 2;
    run(0..half, &mut frames);
    let before = allocations();
    let warm = frames;
    run(half..wire.len(), &mut frames);
    let after = allocations();
    assert!(frames - warm >= 30, "{} frames measured", frames - warm);
    assert_eq!(
        after - before,
        0,
        "allocations while decoding {} frames",
        frames - warm
    );
    let v = std::hint::black_box(vec![0u8; 8]);
    assert!(allocations() > after, "the counter counts");
    drop(v);
}
