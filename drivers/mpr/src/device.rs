//! The device side: encodes what an MPR sends, for tests and the simulator.

use bytes::BytesMut;

use crate::frame::{FrameType, encode_frame};
use crate::msg::{AmpFormat, Message, SweepView, encode_sweep};

/// Builds device frames with a running sequence number, reusing buffers.
#[derive(Debug, Default)]
pub struct DeviceEncoder {
    seq: u16,
    payload: Vec<u8>,
}

/// Geometry of a sweep the device sends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SweepGeometry {
    /// Angles per sweep.
    pub n_angles: u16,
    /// Range bins per angle.
    pub n_bins: u16,
    /// Range of bin 0.
    pub r_min_m: f32,
    /// Range step.
    pub bin_m: f32,
    /// First angle, radians.
    pub angle0_rad: f32,
    /// Angle step, radians.
    pub dangle_rad: f32,
    /// Amplitude format.
    pub format: AmpFormat,
}

impl Default for SweepGeometry {
    /// The default of PROTOCOL.md's link budget: 180 × 2° over 360°, 148 bins
    /// of 10 cm from 0.2 m, u8 dB.
    fn default() -> Self {
        SweepGeometry {
            n_angles: 180,
            n_bins: 148,
            r_min_m: 0.2,
            bin_m: 0.1,
            angle0_rad: -std::f32::consts::PI,
            dangle_rad: 2f32.to_radians(),
            format: AmpFormat::U8HalfDb,
        }
    }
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
        let h = SweepView::header(
            t_start_us,
            t_end_us,
            g.n_angles,
            g.n_bins,
            g.r_min_m,
            g.bin_m,
            g.angle0_rad,
            g.dangle_rad,
            g.format,
        );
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
