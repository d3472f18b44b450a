//! Radar scans: the pipeline-facing output of the MPR driver (the adapter
//! boundary: a different radar protocol only needs to fill a `RadarScan`).
//!
//! Per angle, the strongest range bin above the threshold and beyond the
//! minimum range is the return; its range is refined by fitting a parabola
//! through the peak and its neighbours (in dB), which recovers sub-bin
//! ranges for the FMCW spectrum's peak. An angle with no bin above the
//! threshold is flagged as having no return.

use serde::{Deserialize, Serialize};

use crate::msg::{AmpFormat, Detection, SweepView};

/// Peak detection settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ScanConfig {
    /// A return must be at least this strong.
    pub threshold_db: f32,
    /// Bins closer than this are ignored (antenna leakage, the robot).
    pub min_range_m: f32,
    /// Bins farther than this are ignored.
    pub max_range_m: f32,
}

impl Default for ScanConfig {
    fn default() -> Self {
        ScanConfig {
            threshold_db: 20.0,
            min_range_m: 0.2,
            max_range_m: 15.0,
        }
    }
}

/// One polar scan, reused from sweep to sweep (no allocation once the
/// vectors reached the sweep's size).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RadarScan {
    /// Device time of the first angle, µs.
    pub t_start_us: u64,
    /// Device time of the last angle, µs.
    pub t_end_us: u64,
    /// Host time the sweep arrived, ns since the Unix epoch.
    pub host_ns: i64,
    /// Angle of each beam, radians, counter-clockwise in the radar frame.
    pub angles_rad: Vec<f32>,
    /// Range of the return, metres (NaN where `no_return`).
    pub ranges_m: Vec<f32>,
    /// Amplitude of the return, dB (−∞ where `no_return`).
    pub amplitudes_db: Vec<f32>,
    /// No bin above the threshold at this angle.
    pub no_return: Vec<bool>,
}

impl RadarScan {
    /// Beams in the scan.
    pub fn len(&self) -> usize {
        self.angles_rad.len()
    }

    /// Whether the scan has no beams.
    pub fn is_empty(&self) -> bool {
        self.angles_rad.is_empty()
    }

    fn clear(&mut self) {
        self.angles_rad.clear();
        self.ranges_m.clear();
        self.amplitudes_db.clear();
        self.no_return.clear();
    }

    fn push(&mut self, angle: f32, range: Option<(f32, f32)>) {
        self.angles_rad.push(angle);
        match range {
            Some((r, a)) => {
                self.ranges_m.push(r);
                self.amplitudes_db.push(a);
                self.no_return.push(false);
            }
            None => {
                self.ranges_m.push(f32::NAN);
                self.amplitudes_db.push(f32::NEG_INFINITY);
                self.no_return.push(true);
            }
        }
    }

    /// Fills the scan from a sweep.
    pub fn from_sweep(&mut self, s: &SweepView<'_>, cfg: &ScanConfig, host_ns: i64) {
        self.clear();
        self.t_start_us = s.t_start_us;
        self.t_end_us = s.t_end_us;
        self.host_ns = host_ns;
        let g = &s.geometry;
        let n = g.n_bins as usize;
        let first = (((cfg.min_range_m - g.r_min_m) / g.bin_m).ceil().max(0.0) as usize).min(n);
        let last = (((cfg.max_range_m - g.r_min_m) / g.bin_m).floor().max(-1.0) as isize + 1)
            .clamp(0, n as isize) as usize;
        for a in 0..g.n_angles as usize {
            let angle = g.angle0_rad + g.dangle_rad * a as f32;
            let peak = peak_bin(s, a, first, last);
            let ret = peak.and_then(|(bin, db)| {
                if db < cfg.threshold_db {
                    return None;
                }
                // Parabolic refinement through the neighbours (in dB).
                let off = if bin > first && bin + 1 < last {
                    let l = s.amplitude_db(a, bin - 1);
                    let r = s.amplitude_db(a, bin + 1);
                    let den = l - 2.0 * db + r;
                    if den.is_finite() && den < 0.0 {
                        (0.5 * (l - r) / den).clamp(-0.5, 0.5)
                    } else {
                        0.0
                    }
                } else {
                    0.0
                };
                Some((g.r_min_m + (bin as f32 + off) * g.bin_m, db))
            });
            self.push(angle, ret);
        }
    }

    /// Fills the scan from a detections message (one beam per detection).
    pub fn from_detections(
        &mut self,
        t_start_us: u64,
        t_end_us: u64,
        d: &[Detection],
        host_ns: i64,
    ) {
        self.clear();
        self.t_start_us = t_start_us;
        self.t_end_us = t_end_us;
        self.host_ns = host_ns;
        for x in d {
            self.push(x.angle_rad, Some((x.range_m, x.amplitude_db)));
        }
    }
}

/// The strongest bin in [first, last) of angle `a`, with its dB value;
/// compares raw values (monotonic in dB) to avoid a logarithm per bin.
fn peak_bin(s: &SweepView<'_>, a: usize, first: usize, last: usize) -> Option<(usize, f32)> {
    if first >= last {
        return None;
    }
    let row = s.row(a);
    // The first bin holding the maximum: the maximum in one pass (it
    // vectorises), then where it first is; an argmax with its tie-break
    // in one pass was a thirtieth of a replay.
    let best = match s.geometry.format {
        AmpFormat::U8HalfDb => {
            let bins = row.get(first..last)?;
            let max = bins.iter().copied().max()?;
            bins.iter().position(|&v| v == max)? + first
        }
        AmpFormat::U16Linear => {
            let bins = row.get(2 * first..2 * last)?;
            let value = |b: &[u8]| u16::from_le_bytes([b[0], b[1]]);
            let max = bins.chunks_exact(2).map(value).max()?;
            bins.chunks_exact(2).position(|b| value(b) == max)? + first
        }
    };
    Some((best, s.amplitude_db(a, best)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::{SweepGeometry, encode_sweep};

    fn sweep(format: AmpFormat, amps: &[u8], n_angles: u16, n_bins: u16) -> Vec<u8> {
        let h = SweepView::header(
            100,
            400_000,
            SweepGeometry {
                n_angles,
                n_bins,
                r_min_m: 0.2,
                bin_m: 0.1,
                angle0_rad: -1.0,
                dangle_rad: 0.5,
                format,
            },
        );
        let mut out = vec![];
        encode_sweep(&h, amps, &mut out);
        out
    }

    /// Of equal strongest bins the nearest is the peak, in both formats.
    #[test]
    fn a_tie_goes_to_the_nearest_bin() {
        let mut u8s = vec![0u8; 2 * 20];
        u8s[7] = 80;
        u8s[12] = 80;
        u8s[20 + 15] = 90;
        let p = sweep(AmpFormat::U8HalfDb, &u8s, 2, 20);
        let s = SweepView::parse(&p).unwrap();
        assert_eq!(peak_bin(&s, 0, 0, 20).map(|p| p.0), Some(7));
        assert_eq!(peak_bin(&s, 0, 8, 20).map(|p| p.0), Some(12));
        assert_eq!(peak_bin(&s, 1, 0, 20).map(|p| p.0), Some(15));
        assert_eq!(peak_bin(&s, 1, 3, 3), None);
        let mut u16s = vec![0u8; 2 * 2 * 20];
        for (bin, v) in [(4usize, 700u16), (9, 700), (20 + 2, 300), (20 + 3, 301)] {
            u16s[2 * bin..2 * bin + 2].copy_from_slice(&v.to_le_bytes());
        }
        let p = sweep(AmpFormat::U16Linear, &u16s, 2, 20);
        let s = SweepView::parse(&p).unwrap();
        assert_eq!(peak_bin(&s, 0, 0, 20).map(|p| p.0), Some(4));
        assert_eq!(peak_bin(&s, 0, 5, 20).map(|p| p.0), Some(9));
        assert_eq!(peak_bin(&s, 1, 0, 20).map(|p| p.0), Some(3));
    }

    #[test]
    fn strongest_bin_with_subbin_refinement_and_no_return() {
        // Angle 0: symmetric peak at bin 10 (range 1.2 m); angle 1: nothing;
        // angle 2: a strong return inside the minimum range is ignored.
        let mut amps = vec![0u8; 3 * 40];
        amps[10] = 100;
        amps[9] = 60;
        amps[11] = 60;
        amps[2 * 40] = 250;
        amps[2 * 40 + 30] = 90;
        let p = sweep(AmpFormat::U8HalfDb, &amps, 3, 40);
        let s = SweepView::parse(&p).unwrap();
        let mut scan = RadarScan::default();
        let cfg = ScanConfig {
            threshold_db: 20.0,
            min_range_m: 0.25,
            max_range_m: 15.0,
        };
        scan.from_sweep(&s, &cfg, 5);
        assert_eq!(scan.len(), 3);
        assert!((scan.ranges_m[0] - 1.2).abs() < 1e-5);
        assert_eq!(scan.amplitudes_db[0], 50.0);
        assert!(scan.no_return[1] && scan.ranges_m[1].is_nan());
        assert!(
            (scan.ranges_m[2] - 3.2).abs() < 1e-5,
            "{}",
            scan.ranges_m[2]
        );
        assert_eq!(scan.angles_rad, vec![-1.0, -0.5, 0.0]);
        // An asymmetric peak moves towards the stronger neighbour.
        amps[11] = 90;
        let p = sweep(AmpFormat::U8HalfDb, &amps, 3, 40);
        scan.from_sweep(&SweepView::parse(&p).unwrap(), &cfg, 5);
        assert!(
            scan.ranges_m[0] > 1.2 && scan.ranges_m[0] < 1.25,
            "{}",
            scan.ranges_m[0]
        );
    }

    #[test]
    fn linear_format_and_threshold() {
        let mut amps = vec![0u8; 2 * 2 * 20];
        amps[2 * 5..2 * 5 + 2].copy_from_slice(&1000u16.to_le_bytes()); // 60 dB
        amps[2 * (20 + 7)..2 * (20 + 7) + 2].copy_from_slice(&5u16.to_le_bytes()); // 14 dB
        let p = sweep(AmpFormat::U16Linear, &amps, 2, 20);
        let mut scan = RadarScan::default();
        scan.from_sweep(&SweepView::parse(&p).unwrap(), &ScanConfig::default(), 0);
        assert!((scan.ranges_m[0] - 0.7).abs() < 1e-5);
        assert!((scan.amplitudes_db[0] - 60.0).abs() < 1e-3);
        assert!(scan.no_return[1], "14 dB is below the 20 dB threshold");
    }
}
