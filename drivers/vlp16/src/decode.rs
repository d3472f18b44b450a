//! Point decoding: distance, azimuth interpolation, elevation, vertical
//! offset, frame convention, per-point time and return type.
//!
//! Everything the per-point loop needs is precomputed in [`Decoder::new`]
//! (a 36000-entry sine table, per-laser cos/sin of elevation and offsets),
//! so decoding a packet allocates nothing and calls no trigonometry.
//!
//! # Azimuth interpolation
//!
//! A block carries one azimuth, for its first firing; the other firings are
//! interpolated: az(b,c) = az_b + Δ·τ(c)/110.592 µs with
//! τ(c) = 2.304·(c mod 16) + 55.296·⌊c/16⌋ (VLP-16 manual §9.5). The
//! published decoders differ in Δ (`../shared/reference/vlp16.md` §5):
//!
//! - [`Interpolation::Rate`] (default, velodyne_decoder 3.x): one rotation
//!   rate per packet, from the first to the last block. We follow it in
//!   production because one corrupted block azimuth bends one block instead
//!   of two, and the fractional azimuth is kept (first-order sine
//!   correction) rather than rounded to 0.01°.
//! - [`Interpolation::PerBlock`] (ros-drivers/velodyne, Nebula): Δ to the
//!   next block (to the next pair in dual mode), the last block reusing the
//!   previous Δ, the result rounded to 0.01°. Reproduces Nebula's cloud.
//! - [`Interpolation::VeloView`]: one Δ per packet, the 7th smallest of the
//!   11 block differences, rounded; reproduces VeloView's stored points.
//! - [`Interpolation::Nebula`]: PerBlock with Nebula's dual-mode quirk (the
//!   last pair keeps its block azimuth); reproduces Nebula's ground truth.

use serde::{Deserialize, Serialize};

use crate::calib::Model;
use crate::packet::{BLOCK_LEN, BLOCKS, CHANNELS, DISTANCE_UNIT_M, DataPacket, LASERS, ReturnMode};

/// Time between two laser firings, µs.
pub const FIRING_US: f32 = 2.304;
/// Time of one firing sequence (16 firings + recharge), µs.
pub const SEQUENCE_US: f32 = 55.296;
/// Time of one block (2 firing sequences), µs.
pub const BLOCK_US: f32 = 110.592;
/// Packet period in single-return mode, µs.
pub const PACKET_US_SINGLE: f64 = 1327.104;
/// Packet period in dual-return mode, µs.
pub const PACKET_US_DUAL: f64 = 663.552;

/// Output coordinate convention.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Frame {
    /// x right, y forward, z up (the manual, VeloView).
    Velodyne,
    /// x forward, y left, z up (REP 103; ros-drivers, Nebula).
    #[default]
    Ros,
}

/// Azimuth interpolation variant (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Interpolation {
    /// One rate per packet, fractional azimuth (velodyne_decoder).
    #[default]
    Rate,
    /// Δ to the next block, rounded (ros-drivers, Nebula).
    PerBlock,
    /// 7th smallest block difference, rounded (VeloView).
    VeloView,
    /// Nebula's decoder as it is (tier4/nebula `vlp16_decoder.cpp`): like
    /// [`Interpolation::PerBlock`], but the last block (pair) is not
    /// interpolated, and in dual mode an odd block takes the *next* pair's
    /// azimuth without interpolation. A compare mode for its reference
    /// clouds, never for production.
    Nebula,
}

/// Return label of a point.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[repr(u8)]
pub enum ReturnType {
    /// Single-return mode "strongest", or the strongest of a dual pair
    /// (second strongest when the strongest is also the last: manual §9.3.2).
    Strongest = 1,
    /// Single-return mode "last", or the last of a dual pair.
    Last = 2,
    /// Dual mode, both returns identical: emitted once.
    Both = 3,
}

/// Decoder settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DecoderConfig {
    /// Laser table (overrides the packet's product id).
    pub model: Model,
    /// Coordinate convention.
    pub frame: Frame,
    /// Add the per-laser vertical offset to z.
    pub vertical_offset: bool,
    /// Returns closer than this are dropped.
    pub min_range_m: f32,
    /// Returns farther than this are dropped.
    pub max_range_m: f32,
    /// Azimuth interpolation variant.
    pub interpolation: Interpolation,
}

impl Default for DecoderConfig {
    fn default() -> Self {
        DecoderConfig {
            model: Model::Vlp16,
            frame: Frame::Ros,
            vertical_offset: true,
            min_range_m: 0.3,
            max_range_m: 100.0,
            interpolation: Interpolation::Rate,
        }
    }
}

/// One decoded channel.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Point {
    /// Metres, in the configured frame.
    pub x: f32,
    /// Metres.
    pub y: f32,
    /// Metres.
    pub z: f32,
    /// Range in metres.
    pub distance_m: f32,
    /// Interpolated azimuth in 0.01° (fractional with [`Interpolation::Rate`]).
    pub azimuth: f32,
    /// Reflectivity byte.
    pub intensity: u8,
    /// Ring, 0 = lowest elevation.
    pub ring: u8,
    /// Laser id in firing order.
    pub laser: u8,
    /// Block index in the packet (0..12).
    pub block: u8,
    /// Firing sequence in the block (0 or 1).
    pub sequence: u8,
    /// Return label (meaningful when `valid`).
    pub return_type: u8,
    /// Whether the distance is non-zero and within the range limits (and,
    /// in dual mode, not a duplicate of the pair's other return).
    pub valid: bool,
    /// Offset from the packet timestamp, µs.
    pub time_offset_us: f32,
}

/// Precomputed tables for one configuration.
#[derive(Debug, Clone)]
pub struct Decoder {
    cfg: DecoderConfig,
    sin_table: Box<[f32; SIN_TABLE_LEN]>,
    cos_el: [f32; LASERS],
    sin_el: [f32; LASERS],
    offset_m: [f32; LASERS],
    ring: [u8; LASERS],
    /// τ(c)/110.592 µs per channel: the fraction of a block's azimuth
    /// advance at which channel c fires.
    tau_frac: [f32; CHANNELS],
    min_raw: u32,
    max_raw: u32,
}

/// The sine table: 360° in 0.01° steps and 90° more, so that
/// cos(a) = sin(a + 90°) needs no wrap.
const SIN_TABLE_LEN: usize = 36000 + 9000;

/// τ(c) of channel c inside its block, µs.
#[inline]
fn tau(c: usize) -> f32 {
    FIRING_US * (c % LASERS) as f32 + SEQUENCE_US * (c / LASERS) as f32
}

impl Decoder {
    /// Builds the tables (one 36000-entry sine table, 141 KiB).
    pub fn new(cfg: DecoderConfig) -> Decoder {
        let sin_table: Box<[f32; SIN_TABLE_LEN]> = (0..SIN_TABLE_LEN)
            .map(|i| ((i % 36000) as f32 * 0.01f32).to_radians().sin())
            .collect::<Box<[f32]>>()
            .try_into()
            .unwrap_or_else(|_| Box::new([0.0; SIN_TABLE_LEN]));
        let el = cfg.model.elevations_deg();
        let off = cfg.model.vertical_offsets_mm();
        let mut cos_el = [0.0; LASERS];
        let mut sin_el = [0.0; LASERS];
        let mut offset_m = [0.0; LASERS];
        for i in 0..LASERS {
            cos_el[i] = (el[i] as f32).to_radians().cos();
            sin_el[i] = (el[i] as f32).to_radians().sin();
            offset_m[i] = if cfg.vertical_offset {
                (off[i] / 1000.0) as f32
            } else {
                0.0
            };
        }
        Decoder {
            cfg,
            sin_table,
            cos_el,
            sin_el,
            offset_m,
            ring: cfg.model.rings(),
            tau_frac: std::array::from_fn(|c| tau(c) / BLOCK_US),
            min_raw: (cfg.min_range_m / DISTANCE_UNIT_M).ceil().max(1.0) as u32,
            max_raw: (cfg.max_range_m / DISTANCE_UNIT_M).floor() as u32,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &DecoderConfig {
        &self.cfg
    }

    /// sin and cos of an azimuth in 0.01° (any real value in [0, 36000)).
    #[inline]
    fn sin_cos(&self, az: f32) -> (f32, f32) {
        // az < 36000 (callers wrap it), and the table extends 90° past 360°
        // so that cos = sin(az + 90°) needs no wrap; min() keeps the index
        // provably in range without a panic path.
        // Through i32: a saturating f32 → i32 cast is two instructions,
        // f32 → usize a dozen; the fixed-size table needs no bounds check.
        let i = (az as i32).clamp(0, 35999) as usize;
        let frac = az - i as f32;
        let s = self.sin_table[i];
        let c = self.sin_table[i + 9000];
        // First-order correction: |frac| < 0.01° = 1.7e-4 rad, so the
        // neglected term is below 1.5e-8. Branchless: at an integer azimuth
        // d is 0 and the table values come back exactly, and a branch on
        // it mispredicted often enough to cost a tenth of decoding.
        let d = frac * (std::f32::consts::PI / 18000.0);
        (s + d * c, c - d * s)
    }

    /// Per-block base azimuth and increment (0.01°) for the configured variant.
    fn deltas(
        &self,
        p: &DataPacket,
        dual: bool,
        base: &mut [f32; BLOCKS],
        out: &mut [f32; BLOCKS],
    ) {
        for (b, a) in base.iter_mut().enumerate() {
            *a = p.azimuth(b) as f32;
        }
        let diff = |a: u16, b: u16| ((b as i32 - a as i32).rem_euclid(36000)) as f32;
        match self.cfg.interpolation {
            Interpolation::Rate => {
                // Rate per µs from block 0 to the last block, times one block.
                let (last, t) = if dual {
                    (BLOCKS - 2, BLOCK_US * ((BLOCKS - 2) / 2) as f32)
                } else {
                    (BLOCKS - 1, BLOCK_US * (BLOCKS - 1) as f32)
                };
                let d = diff(p.azimuth(0), p.azimuth(last)) / t * BLOCK_US;
                out.fill(d);
            }
            Interpolation::PerBlock => {
                let step = if dual { 2 } else { 1 };
                for b in 0..BLOCKS {
                    out[b] = if b + step < BLOCKS {
                        diff(p.azimuth(b), p.azimuth(b + step))
                    } else {
                        out[b - step]
                    };
                }
            }
            Interpolation::Nebula => {
                let step = if dual { 2 } else { 1 };
                for b in 0..BLOCKS {
                    if dual && b % 2 == 1 {
                        base[b] = p.azimuth((b + 1).min(BLOCKS - 1)) as f32;
                        out[b] = 0.0;
                    } else if b + step < BLOCKS {
                        out[b] = diff(p.azimuth(b), p.azimuth(b + step));
                    } else {
                        out[b] = 0.0;
                    }
                }
            }
            Interpolation::VeloView => {
                let mut d = [0f32; BLOCKS - 1];
                for (b, d) in d.iter_mut().enumerate() {
                    *d = diff(p.azimuth(b), p.azimuth(b + 1));
                }
                // std::nth_element(.., begin + 12/2, ..) in VeloView: index 6.
                let (_, nth, _) = d.select_nth_unstable_by(6, |a, b| a.total_cmp(b));
                out.fill(*nth);
            }
        }
    }

    /// Per-block base azimuth and increment (0.01°) of a packet.
    #[inline]
    pub(crate) fn block_azimuths(
        &self,
        p: &DataPacket,
        dual: bool,
    ) -> ([f32; BLOCKS], [f32; BLOCKS]) {
        let mut deltas = [0f32; BLOCKS];
        let mut base = [0f32; BLOCKS];
        self.deltas(p, dual, &mut base, &mut deltas);
        (base, deltas)
    }

    /// The azimuth (0.01°, in [0, 36000)) at which channel `c` of a block
    /// fired.
    #[inline(always)]
    pub(crate) fn channel_azimuth(&self, (az_b, delta): (f32, f32), c: usize) -> f32 {
        let mut az = az_b + delta * self.tau_frac[c % CHANNELS];
        if self.cfg.interpolation != Interpolation::Rate {
            az = az.round();
        }
        if az >= 36000.0 {
            az -= 36000.0;
        }
        az
    }

    /// [`Decoder::channel_azimuth`] of all 32 channels of a block, with the
    /// interpolation's test made once rather than per channel.
    #[inline(always)]
    pub(crate) fn block_channel_azimuths(
        &self,
        (az_b, delta): (f32, f32),
        out: &mut [f32; CHANNELS],
    ) {
        let wrap = |az: f32| if az >= 36000.0 { az - 36000.0 } else { az };
        if self.cfg.interpolation == Interpolation::Rate {
            for (o, t) in out.iter_mut().zip(&self.tau_frac) {
                *o = wrap(az_b + delta * t);
            }
        } else {
            for (o, t) in out.iter_mut().zip(&self.tau_frac) {
                *o = wrap((az_b + delta * t).round());
            }
        }
    }

    /// Channel `c`'s raw distance (2 mm units) in a block, and whether it
    /// lies within the configured range.
    #[inline(always)]
    pub(crate) fn raw_distance(&self, blk: &[u8; BLOCK_LEN], c: usize) -> (u32, bool) {
        // c % 32 keeps every index provably inside the 100-byte block.
        let i = 4 + 3 * (c % CHANNELS);
        let raw = u16::from_le_bytes([blk[i], blk[i + 1]]) as u32;
        (raw, raw >= self.min_raw && raw <= self.max_raw)
    }

    /// Channel `c`'s reflectivity in a block.
    #[inline(always)]
    pub(crate) fn intensity(blk: &[u8; BLOCK_LEN], c: usize) -> u8 {
        blk[6 + 3 * (c % CHANNELS)]
    }

    /// The point of laser `laser` at raw distance `raw` and azimuth `az`:
    /// (x, y, z) in the configured frame, and the range in metres.
    #[inline(always)]
    pub(crate) fn xyz(&self, raw: u32, laser: usize, az: f32) -> ([f32; 3], f32) {
        let laser = laser % LASERS;
        let r = raw as f32 * DISTANCE_UNIT_M;
        let (s, co) = self.sin_cos(az);
        let xy = r * self.cos_el[laser];
        let z = r * self.sin_el[laser] + self.offset_m[laser];
        if self.cfg.frame == Frame::Ros {
            ([xy * co, -xy * s, z], r)
        } else {
            ([xy * s, xy * co, z], r)
        }
    }

    /// The ring of laser `laser`.
    #[inline(always)]
    pub(crate) fn ring(&self, laser: usize) -> u8 {
        self.ring[laser % LASERS]
    }

    /// Decodes every channel of `p` (384), calling `f` for each in block,
    /// channel order (dual mode: pair, channel, block); invalid channels
    /// come with `valid == false`.
    #[inline]
    pub fn decode(&self, p: &DataPacket, mut f: impl FnMut(&Point)) {
        let dual = p.return_mode() == ReturnMode::Dual;
        let single_type = if p.return_mode() == ReturnMode::Last {
            ReturnType::Last
        } else {
            ReturnType::Strongest
        };
        let (base, deltas) = self.block_azimuths(p, dual);
        let mut pt = Point::default();
        // Dual mode interleaves a pair's two returns channel by channel, so
        // that a consumer cutting rotations at point granularity sees both
        // returns of a firing before the next firing.
        let (pairs, per_pair) = if dual { (BLOCKS / 2, 2) } else { (BLOCKS, 1) };
        for pair in 0..pairs {
            for c in 0..CHANNELS {
                for k in 0..per_pair {
                    let b = pair * per_pair + k;
                    self.point(p, b, c, dual, single_type, (base[b], deltas[b]), &mut pt);
                    f(&pt);
                }
            }
        }
    }

    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn point(
        &self,
        p: &DataPacket,
        b: usize,
        c: usize,
        dual: bool,
        single_type: ReturnType,
        block_az: (f32, f32),
        pt: &mut Point,
    ) {
        let firing_block = if dual { b / 2 } else { b };
        pt.block = b as u8;
        let laser = c % LASERS;
        let az = self.channel_azimuth(block_az, c);
        let blk = p.block(b);
        let (raw, in_range) = self.raw_distance(blk, c);
        let (return_type, duplicate) = if dual {
            let o = p.block(b ^ 1);
            let other = u16::from_le_bytes([o[4 + 3 * c], o[5 + 3 * c]]) as u32;
            if b.is_multiple_of(2) {
                let rt = if other == raw {
                    ReturnType::Both
                } else {
                    ReturnType::Last
                };
                (rt, false)
            } else {
                (ReturnType::Strongest, other == raw)
            }
        } else {
            (single_type, false)
        };
        pt.valid = in_range && !duplicate;
        let ([x, y, z], r) = self.xyz(raw, laser, az);
        (pt.x, pt.y, pt.z) = (x, y, z);
        pt.distance_m = r;
        pt.azimuth = az;
        pt.intensity = Decoder::intensity(blk, c);
        pt.ring = self.ring[laser];
        pt.laser = laser as u8;
        pt.sequence = (c / LASERS) as u8;
        pt.return_type = return_type as u8;
        pt.time_offset_us =
            SEQUENCE_US * (2 * firing_block + c / LASERS) as f32 + FIRING_US * laser as f32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::packet::PacketEncoder;

    fn packet(step: u16) -> PacketEncoder {
        let mut e = PacketEncoder::default();
        for b in 0..BLOCKS {
            e.set_azimuth(b, 35900u16.wrapping_add(step * b as u16) % 36000);
            for c in 0..CHANNELS {
                e.set_channel(b, c, 5000, 10);
            }
        }
        e
    }

    #[test]
    fn geometry_and_frames() {
        let mut e = PacketEncoder::default();
        e.set_azimuth(0, 9000).set_channel(0, 1, 5000, 7); // laser 1: +1°
        for b in 1..BLOCKS {
            e.set_azimuth(b, 9000 + 40 * b as u16);
        }
        let p = DataPacket::parse(e.bytes()).unwrap();
        for frame in [Frame::Velodyne, Frame::Ros] {
            let d = Decoder::new(DecoderConfig {
                frame,
                vertical_offset: false,
                ..Default::default()
            });
            let mut got = None;
            d.decode(&p, |pt| {
                if pt.valid {
                    got = Some(*pt);
                }
            });
            let pt = got.unwrap();
            let r = 10.0f32;
            let xy = r * 1f32.to_radians().cos();
            let az = (9000.0 + 40.0 * FIRING_US / BLOCK_US) * 0.01;
            let (ex, ey) = match frame {
                Frame::Velodyne => (xy * az.to_radians().sin(), xy * az.to_radians().cos()),
                Frame::Ros => (xy * az.to_radians().cos(), -xy * az.to_radians().sin()),
            };
            assert!(
                (pt.x - ex).abs() < 1e-5 && (pt.y - ey).abs() < 1e-5,
                "{frame:?} {pt:?}"
            );
            assert!((pt.z - r * 1f32.to_radians().sin()).abs() < 1e-6);
            assert_eq!((pt.ring, pt.laser, pt.intensity), (8, 1, 7));
            assert!((pt.time_offset_us - FIRING_US).abs() < 1e-6);
        }
    }

    #[test]
    fn interpolation_wraps_and_variants_agree_on_regular_packets() {
        let e = packet(40);
        let p = DataPacket::parse(e.bytes()).unwrap();
        let mut azs = [[0f32; 384]; 3];
        for (k, interp) in [
            Interpolation::Rate,
            Interpolation::PerBlock,
            Interpolation::VeloView,
        ]
        .into_iter()
        .enumerate()
        {
            let d = Decoder::new(DecoderConfig {
                interpolation: interp,
                ..Default::default()
            });
            let mut i = 0;
            d.decode(&p, |pt| {
                assert!((0.0..36000.0).contains(&pt.azimuth));
                azs[k][i] = pt.azimuth;
                i += 1;
            });
            assert_eq!(i, 384);
        }
        for (i, ((rate, block), vv)) in azs[0].iter().zip(&azs[1]).zip(&azs[2]).enumerate() {
            // Rounding to 0.01° moves a point by at most half a unit.
            assert!((rate - block).abs() <= 0.501, "{i}: {rate} {block}");
            assert_eq!(block, vv);
        }
        assert_eq!(azs[1][0], 35900.0);
        assert_eq!(azs[1][3 * 32], 20.0, "block 3 wrapped past 0");
    }

    #[test]
    fn range_limits_and_dual_returns() {
        let mut e = PacketEncoder::new(ReturnMode::Dual, 0x22);
        for b in 0..BLOCKS {
            e.set_azimuth(b, (b / 2 * 40) as u16);
        }
        e.set_channel(0, 0, 1000, 1).set_channel(1, 0, 1000, 1); // identical → once, Both
        e.set_channel(0, 1, 2000, 1).set_channel(1, 1, 3000, 9); // distinct → Last + Strongest
        e.set_channel(2, 2, 100, 1); // 0.2 m < min range
        let p = DataPacket::parse(e.bytes()).unwrap();
        let d = Decoder::new(DecoderConfig::default());
        let mut valid = vec![];
        d.decode(&p, |pt| {
            if pt.valid {
                valid.push((pt.block, pt.laser, pt.return_type, pt.time_offset_us));
            }
        });
        assert_eq!(
            valid,
            vec![
                (0, 0, ReturnType::Both as u8, 0.0),
                (0, 1, ReturnType::Last as u8, FIRING_US),
                (1, 1, ReturnType::Strongest as u8, FIRING_US),
            ]
        );
        let mut order = vec![];
        d.decode(&p, |pt| order.push((pt.block, pt.laser)));
        assert_eq!(
            &order[..4],
            &[(0, 0), (1, 0), (0, 1), (1, 1)],
            "pairs interleave"
        );
    }
}
