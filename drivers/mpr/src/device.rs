//! The device side: encodes what an MPR sends, for tests and the simulator.

use bytes::BytesMut;

use crate::frame::{FrameType, encode_frame};
pub use crate::msg::SweepGeometry;
use crate::msg::{Message, SweepView, encode_sweep};

/// Builds device frames with a running sequence number, reusing buffers.
#[derive(Debug, Default)]
pub struct DeviceEncoder {
    seq: u16,
    payload: Vec<u8>,
}

impl DeviceEncoder {
    /// Starts at sequence 0.
    pub fn new() -> DeviceEncoder {
        DeviceEncoder::default()
    }

    fn next_seq(&mut self) -> u16 {
        let s = self.seq;
        self.seq = self.seq.wrapping_add(1);
        s
    }

    /// Appends a message frame.
    pub fn message(&mut self, m: &Message, out: &mut BytesMut) {
        let ty = m.encode(&mut self.payload);
        let seq = self.next_seq();
        encode_frame(ty, seq, &self.payload, out);
    }

    /// Appends a sweep frame; `amplitudes` is angle-major, n_angles × n_bins
    /// values in the geometry's format.
    pub fn sweep(
        &mut self,
        g: &SweepGeometry,
        t_start_us: u64,
        t_end_us: u64,
        amplitudes: &[u8],
        out: &mut BytesMut,
    ) {
        let h = SweepView::header(t_start_us, t_end_us, *g);
        encode_sweep(&h, amplitudes, &mut self.payload);
        let seq = self.next_seq();
        encode_frame(FrameType::Sweep, seq, &self.payload, out);
    }

    /// Skips sequence numbers (tests of loss accounting).
    pub fn skip(&mut self, n: u16) {
        self.seq = self.seq.wrapping_add(n);
    }
}

/// u8 half-dB amplitudes for point targets: `targets[a]` is the range of
/// the return at angle `a` (None: nothing), with `peak_db` at the target and
/// a noise floor elsewhere — what a simulated MPR puts on the wire.
pub fn synth_amplitudes(
    g: &SweepGeometry,
    targets: &[Option<f32>],
    peak_db: f32,
    floor_db: f32,
    out: &mut Vec<u8>,
) {
    out.clear();
    let q = |db: f32| (db * 2.0).round().clamp(0.0, 255.0) as u8;
    for a in 0..g.n_angles as usize {
        let t = targets.get(a).copied().flatten();
        for b in 0..g.n_bins as usize {
            let r = g.r_min_m + b as f32 * g.bin_m;
            let db = match t {
                // A main lobe about one bin wide, 6 dB down at ±half a bin.
                Some(tr) => {
                    let d = (r - tr) / g.bin_m;
                    (peak_db - 24.0 * d * d).max(floor_db)
                }
                None => floor_db,
            };
            out.push(q(db));
        }
    }
}
