//! Laser tables of the VLP-16 and the Puck Hi-Res.
//!
//! Elevations: ros-drivers/velodyne `params/VLP16db.yaml` and
//! `VLP16_hires_db.yaml`, VeloView `share/VLP-16.xml`. Vertical offsets:
//! VLP-16 User Manual Table 9-1 (the distance between each laser's optical
//! centre and the sensor origin, added to z). For the Hi-Res, whose manual
//! table we do not have, we use the focal-distance model velodyne_decoder
//! uses for both sensors, 41.91 mm · tan(−ω); for the VLP-16 it reproduces
//! Table 9-1 to 0.05 mm.

use serde::{Deserialize, Serialize};

/// Which laser table to use. The configured model always wins over the
/// packet's product-id byte: early VLP-16 firmware reports 0x21, the
/// HDL-32E's id, and decoding such a stream with 32 lasers would be wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Model {
    /// VLP-16 / Puck LITE: ±15° in 2° steps.
    #[default]
    Vlp16,
    /// Puck Hi-Res: ±10° in 1.333° steps.
    Vlp16Hires,
}

impl Model {
    /// The product-id byte this model normally sends.
    pub fn product_id(self) -> u8 {
        match self {
            Model::Vlp16 => 0x22,
            Model::Vlp16Hires => 0x24,
        }
    }

    /// Elevation of each laser id (firing order) in degrees.
    pub fn elevations_deg(self) -> [f64; 16] {
        match self {
            Model::Vlp16 => [
                -15.0, 1.0, -13.0, 3.0, -11.0, 5.0, -9.0, 7.0, -7.0, 9.0, -5.0, 11.0, -3.0, 13.0,
                -1.0, 15.0,
            ],
            Model::Vlp16Hires => [
                -10.0, 0.67, -8.67, 2.0, -7.33, 3.33, -6.0, 4.67, -4.67, 6.0, -3.33, 7.33, -2.0,
                8.67, -0.67, 10.0,
            ],
        }
    }

    /// Vertical offset of each laser in millimetres (added to z).
    pub fn vertical_offsets_mm(self) -> [f64; 16] {
        match self {
            Model::Vlp16 => [
                11.2, -0.7, 9.7, -2.2, 8.1, -3.7, 6.6, -5.1, 5.1, -6.6, 3.7, -8.1, 2.2, -9.7, 0.7,
                -11.2,
            ],
            Model::Vlp16Hires => {
                let el = self.elevations_deg();
                let mut o = [0.0; 16];
                for (o, e) in o.iter_mut().zip(el) {
                    *o = 41.91 * (-e.to_radians()).tan();
                }
                o
            }
        }
    }

    /// Ring (0 = lowest elevation) of each laser id. Both tables interleave
    /// low and high lasers, so the ring of laser `i` is `i/2` for even `i`
    /// and `8 + i/2` for odd `i`.
    pub fn rings(self) -> [u8; 16] {
        let mut r = [0u8; 16];
        for (i, r) in r.iter_mut().enumerate() {
            *r = if i % 2 == 0 {
                (i / 2) as u8
            } else {
                8 + (i / 2) as u8
            };
        }
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rings_sort_by_elevation() {
        for m in [Model::Vlp16, Model::Vlp16Hires] {
            let el = m.elevations_deg();
            let rings = m.rings();
            let mut by_ring = [0.0; 16];
            for i in 0..16 {
                by_ring[rings[i] as usize] = el[i];
            }
            assert!(
                by_ring.windows(2).all(|w| w[0] < w[1]),
                "{m:?}: {by_ring:?}"
            );
        }
    }

    #[test]
    fn focal_model_matches_the_manual_table() {
        let el = Model::Vlp16.elevations_deg();
        for (e, o) in el.iter().zip(Model::Vlp16.vertical_offsets_mm()) {
            let f = 41.91 * (-e.to_radians()).tan();
            assert!((f - o).abs() < 0.06, "{e}: {f} vs {o}");
        }
    }
}
