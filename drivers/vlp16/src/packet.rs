//! VLP-16 data packets: a checked, zero-copy view and an encoder.
//!
//! Layout (VLP-16 User Manual 63-9243 Rev E §9, `../shared/reference/vlp16.md` §1),
//! little-endian, 1206-byte UDP payload on port 2368:
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 + 100·b, b = 0..11 | 2 | block flag `FF EE` |
//! | 2 + 100·b | 2 | azimuth of the block's first firing, 0.01°, 0..35999 |
//! | 4 + 100·b + 3·c, c = 0..31 | 2 | distance, 2 mm units; 0 = no return |
//! | 6 + 100·b + 3·c | 1 | reflectivity |
//! | 1200 | 4 | timestamp, µs past the top of the hour |
//! | 1204 | 1 | return mode: 0x37 strongest, 0x38 last, 0x39 dual |
//! | 1205 | 1 | product id (0x22 VLP-16, 0x24 Puck Hi-Res, 0x21 on early VLP-16 firmware) |
//!
//! The view is built by [`DataPacket::parse`], which checks the length and
//! every block flag first; accessors then index without further checks
//! that could fail.

/// Payload length of a data packet.
pub const DATA_PACKET_LEN: usize = 1206;
/// Blocks per packet.
pub const BLOCKS: usize = 12;
/// Channels (distance/reflectivity pairs) per block: 2 firing sequences × 16 lasers.
pub const CHANNELS: usize = 32;
/// Lasers per firing sequence.
pub const LASERS: usize = 16;
/// Bytes per block.
pub const BLOCK_LEN: usize = 100;
/// The block flag as read little-endian (`FF EE` on the wire).
pub const BLOCK_FLAG: u16 = 0xEEFF;
/// Distance unit in metres.
pub const DISTANCE_UNIT_M: f32 = 0.002;
/// Default UDP port of data packets.
pub const DATA_PORT: u16 = 2368;

/// Why a payload is not a valid data packet. Small and `Copy`: callers count
/// these, they are not exceptional.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PacketError {
    /// The payload is not 1206 bytes.
    #[error("data packet is {0} bytes, expected 1206")]
    BadLength(usize),
    /// A block does not start with `FF EE`.
    #[error("block {block} has flag {flag:#06x}, expected 0xeeff")]
    BadFlag {
        /// Which block.
        block: u8,
        /// What was there.
        flag: u16,
    },
    /// A block azimuth is above 36000.
    #[error("block {block} azimuth {azimuth} is out of range")]
    BadAzimuth {
        /// Which block.
        block: u8,
        /// The raw value.
        azimuth: u16,
    },
}

/// Return mode from factory byte 1204.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReturnMode {
    /// 0x37.
    Strongest,
    /// 0x38.
    Last,
    /// 0x39: blocks come in pairs with the same azimuth.
    Dual,
    /// Anything else (pre-3.0.29 firmware has no factory bytes).
    Unknown(u8),
}

impl ReturnMode {
    /// From the raw byte.
    pub fn from_byte(b: u8) -> ReturnMode {
        match b {
            0x37 => ReturnMode::Strongest,
            0x38 => ReturnMode::Last,
            0x39 => ReturnMode::Dual,
            other => ReturnMode::Unknown(other),
        }
    }

    /// To the raw byte.
    pub fn to_byte(self) -> u8 {
        match self {
            ReturnMode::Strongest => 0x37,
            ReturnMode::Last => 0x38,
            ReturnMode::Dual => 0x39,
            ReturnMode::Unknown(b) => b,
        }
    }

    /// Whether blocks come in pairs.
    pub fn is_dual(self) -> bool {
        self == ReturnMode::Dual
    }
}

#[inline]
fn u16_at(b: &[u8], i: usize) -> u16 {
    u16::from_le_bytes([b[i], b[i + 1]])
}

/// A validated data packet borrowed from a receive buffer.
#[derive(Debug, Clone, Copy)]
pub struct DataPacket<'a> {
    bytes: &'a [u8; DATA_PACKET_LEN],
}

impl<'a> DataPacket<'a> {
    /// Checks length, every block flag and every azimuth.
    pub fn parse(bytes: &'a [u8]) -> Result<DataPacket<'a>, PacketError> {
        let bytes: &[u8; DATA_PACKET_LEN] = bytes
            .try_into()
            .map_err(|_| PacketError::BadLength(bytes.len()))?;
        for b in 0..BLOCKS {
            let flag = u16_at(bytes, b * BLOCK_LEN);
            if flag != BLOCK_FLAG {
                return Err(PacketError::BadFlag {
                    block: b as u8,
                    flag,
                });
            }
            let azimuth = u16_at(bytes, b * BLOCK_LEN + 2);
            // Real sensors occasionally send exactly 36000 (VeloView's 2014
            // capture has one): that is 0°. Anything larger is corruption.
            if azimuth > 36000 {
                return Err(PacketError::BadAzimuth {
                    block: b as u8,
                    azimuth,
                });
            }
        }
        Ok(DataPacket { bytes })
    }

    /// The raw payload.
    pub fn bytes(&self) -> &'a [u8] {
        self.bytes
    }

    /// Azimuth of block `b` (< 12) in 0.01°, reduced to 0..36000.
    #[inline]
    pub fn azimuth(&self, b: usize) -> u16 {
        let a = u16_at(self.bytes, b * BLOCK_LEN + 2);
        if a >= 36000 { a - 36000 } else { a }
    }

    /// The 100 bytes of block `b` (< 12), for loops that index channels.
    #[inline]
    pub fn block(&self, b: usize) -> &'a [u8; BLOCK_LEN] {
        let start = b * BLOCK_LEN;
        self.bytes[start..start + BLOCK_LEN]
            .try_into()
            .unwrap_or(&[0; BLOCK_LEN])
    }

    /// Raw distance (2 mm units) of block `b`, channel `c` (< 32).
    #[inline]
    pub fn distance(&self, b: usize, c: usize) -> u16 {
        u16_at(self.bytes, b * BLOCK_LEN + 4 + 3 * c)
    }

    /// Reflectivity of block `b`, channel `c`.
    #[inline]
    pub fn reflectivity(&self, b: usize, c: usize) -> u8 {
        self.bytes[b * BLOCK_LEN + 6 + 3 * c]
    }

    /// Timestamp of the first firing, µs past the top of the hour.
    #[inline]
    pub fn timestamp_us(&self) -> u32 {
        u32::from_le_bytes([
            self.bytes[1200],
            self.bytes[1201],
            self.bytes[1202],
            self.bytes[1203],
        ])
    }

    /// Factory byte 1204.
    pub fn return_mode(&self) -> ReturnMode {
        ReturnMode::from_byte(self.bytes[1204])
    }

    /// Factory byte 1205 (see [`crate::calib::Model`] for why it is not trusted).
    pub fn product_id(&self) -> u8 {
        self.bytes[1205]
    }
}

/// Builds data packets (tests and the simulator).
#[derive(Debug, Clone)]
pub struct PacketEncoder {
    buf: [u8; DATA_PACKET_LEN],
}

impl Default for PacketEncoder {
    fn default() -> Self {
        PacketEncoder::new(ReturnMode::Strongest, 0x22)
    }
}

impl PacketEncoder {
    /// An encoder with all distances zero and valid flags.
    pub fn new(mode: ReturnMode, product_id: u8) -> PacketEncoder {
        let mut buf = [0u8; DATA_PACKET_LEN];
        for b in 0..BLOCKS {
            buf[b * BLOCK_LEN..b * BLOCK_LEN + 2].copy_from_slice(&BLOCK_FLAG.to_le_bytes());
        }
        buf[1204] = mode.to_byte();
        buf[1205] = product_id;
        PacketEncoder { buf }
    }

    /// Sets block `b`'s azimuth (0.01°, reduced mod 36000).
    pub fn set_azimuth(&mut self, b: usize, azimuth: u16) -> &mut Self {
        let i = b * BLOCK_LEN + 2;
        self.buf[i..i + 2].copy_from_slice(&(azimuth % 36000).to_le_bytes());
        self
    }

    /// Sets one channel's raw distance and reflectivity.
    pub fn set_channel(
        &mut self,
        b: usize,
        c: usize,
        distance: u16,
        reflectivity: u8,
    ) -> &mut Self {
        let i = b * BLOCK_LEN + 4 + 3 * c;
        self.buf[i..i + 2].copy_from_slice(&distance.to_le_bytes());
        self.buf[i + 2] = reflectivity;
        self
    }

    /// Sets the timestamp (µs past the hour).
    pub fn set_timestamp(&mut self, us: u32) -> &mut Self {
        self.buf[1200..1204].copy_from_slice(&us.to_le_bytes());
        self
    }

    /// Clears every distance and reflectivity.
    pub fn clear_channels(&mut self) -> &mut Self {
        for b in 0..BLOCKS {
            let i = b * BLOCK_LEN + 4;
            self.buf[i..i + 3 * CHANNELS].fill(0);
        }
        self
    }

    /// The packet bytes.
    pub fn bytes(&self) -> &[u8; DATA_PACKET_LEN] {
        &self.buf
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encoded_packets_parse_back() {
        let mut e = PacketEncoder::new(ReturnMode::Dual, 0x24);
        e.set_azimuth(3, 35999)
            .set_channel(3, 31, 1234, 77)
            .set_timestamp(3_599_999_999);
        let p = DataPacket::parse(e.bytes()).unwrap();
        assert_eq!(p.azimuth(3), 35999);
        assert_eq!(p.distance(3, 31), 1234);
        assert_eq!(p.reflectivity(3, 31), 77);
        assert_eq!(p.timestamp_us(), 3_599_999_999);
        assert_eq!(p.return_mode(), ReturnMode::Dual);
        assert_eq!(p.product_id(), 0x24);
    }

    #[test]
    fn bad_packets_are_errors() {
        assert_eq!(
            DataPacket::parse(&[]).unwrap_err(),
            PacketError::BadLength(0)
        );
        let mut e = PacketEncoder::default();
        let mut bytes = *e.bytes();
        bytes[700] = 0;
        assert!(matches!(
            DataPacket::parse(&bytes),
            Err(PacketError::BadFlag { block: 7, .. })
        ));
        let mut bytes = *e.set_azimuth(0, 0).bytes();
        bytes[2..4].copy_from_slice(&36000u16.to_le_bytes());
        assert_eq!(
            DataPacket::parse(&bytes).unwrap().azimuth(0),
            0,
            "36000 is 0°"
        );
        bytes[2..4].copy_from_slice(&36001u16.to_le_bytes());
        assert!(matches!(
            DataPacket::parse(&bytes),
            Err(PacketError::BadAzimuth {
                block: 0,
                azimuth: 36001
            })
        ));
    }
}
