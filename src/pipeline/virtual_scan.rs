//! Virtual 2D scan from the organized VLP-16 rotation (paper section II-A,
//! after [17]): per azimuth bin, the nearest obstacle point whose height
//! lies in the robot's band [z_min, z_max], with a "no return" flag per bin
//! (the Type II candidates). Pure, over preallocated buffers.

use vlp16::rotation::{Rotation, SLOTS};

/// Virtual scan settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VirtualScanConfig {
    /// Lowest obstacle height, LiDAR frame.
    pub z_min_m: f32,
    /// Highest obstacle height, LiDAR frame.
    pub z_max_m: f32,
    /// Angular bins over 360°.
    pub bins: usize,
    /// Points closer than this are the robot itself.
    pub min_range_m: f32,
}

impl Default for VirtualScanConfig {
    fn default() -> Self {
        VirtualScanConfig {
            z_min_m: -0.45,
            z_max_m: 0.6,
            bins: 720,
            min_range_m: 0.3,
        }
    }
}

/// One 2D scan in the LiDAR frame: bin i covers angles
/// [−π + i·Δ, −π + (i+1)·Δ), Δ = 2π / bins.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Scan2d {
    /// Range in the xy plane per bin (NaN: no return).
    pub range: Vec<f32>,
    /// The chosen point per bin (x, y, z).
    pub point: Vec<[f32; 3]>,
    /// No point in the height band at this bin.
    pub no_return: Vec<bool>,
}

impl Scan2d {
    /// Bins.
    pub fn len(&self) -> usize {
        self.range.len()
    }

    /// Whether there are no bins.
    pub fn is_empty(&self) -> bool {
        self.range.is_empty()
    }

    /// Centre angle of bin `i`.
    pub fn angle(&self, i: usize) -> f32 {
        let d = std::f32::consts::TAU / self.len() as f32;
        -std::f32::consts::PI + (i as f32 + 0.5) * d
    }

    /// Resets to `bins` empty bins (no allocation once sized).
    pub fn reset(&mut self, bins: usize) {
        self.range.clear();
        self.range.resize(bins, f32::NAN);
        self.point.clear();
        self.point.resize(bins, [f32::NAN; 3]);
        self.no_return.clear();
        self.no_return.resize(bins, true);
    }

    /// The bin of an angle.
    pub fn bin_of(&self, angle: f32) -> usize {
        let n = self.len();
        let f = (angle + std::f32::consts::PI) / std::f32::consts::TAU;
        ((f.rem_euclid(1.0) * n as f32) as usize).min(n - 1)
    }
}

/// Builds the virtual scan of a rotation into `out`.
pub fn virtual_scan(r: &Rotation, cfg: &VirtualScanConfig, out: &mut Scan2d) {
    out.reset(cfg.bins.max(1));
    let min2 = cfg.min_range_m * cfg.min_range_m;
    for col in 0..r.columns() {
        for ring in 0..16 {
            for slot in 0..SLOTS {
                let Some(c) = r.cell(ring, col, slot) else {
                    continue;
                };
                if !c.valid || c.z < cfg.z_min_m || c.z > cfg.z_max_m {
                    continue;
                }
                let d2 = c.x * c.x + c.y * c.y;
                if d2 < min2 {
                    continue;
                }
                let b = out.bin_of(c.y.atan2(c.x));
                let d = d2.sqrt();
                if out.no_return[b] || d < out.range[b] {
                    out.range[b] = d;
                    out.point[b] = [c.x, c.y, c.z];
                    out.no_return[b] = false;
                }
            }
        }
    }
}
