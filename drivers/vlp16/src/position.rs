//! VLP-16 position packets (UDP 8308, 512 bytes): timestamp, PPS state,
//! the NMEA sentence and, on newer firmware, board temperatures.
//!
//! | offset | size | field |
//! |---|---|---|
//! | 187 / 188 | 1 each | top / bottom board temperature, °C (zero on Rev D firmware) |
//! | 198 | 4 | timestamp, µs past the hour |
//! | 202 | 1 | PPS: 0 absent, 1 synchronizing, 2 locked, 3 error |
//! | 206 | ≤ 306 | NMEA `$GPRMC` / `$GPGGA`, CR/LF terminated, NUL padded |

use serde::{Deserialize, Serialize};

/// Payload length of a position packet.
pub const POSITION_PACKET_LEN: usize = 512;
/// Default UDP port of position packets.
pub const POSITION_PORT: u16 = 8308;
const NMEA_OFFSET: usize = 206;

/// PPS synchronisation state (byte 202).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PpsStatus {
    /// No PPS signal.
    Absent,
    /// Locking on.
    Synchronizing,
    /// Locked: the device clock follows GPS.
    Locked,
    /// Error.
    Error,
    /// Undocumented value.
    Unknown(u8),
}

impl PpsStatus {
    fn from_byte(b: u8) -> PpsStatus {
        match b {
            0 => PpsStatus::Absent,
            1 => PpsStatus::Synchronizing,
            2 => PpsStatus::Locked,
            3 => PpsStatus::Error,
            x => PpsStatus::Unknown(x),
        }
    }
}

/// Why a payload is not a position packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PositionError {
    /// Not 512 bytes.
    #[error("position packet is {0} bytes, expected 512")]
    BadLength(usize),
}

/// A position packet borrowed from a receive buffer.
#[derive(Debug, Clone, Copy)]
pub struct PositionPacket<'a> {
    bytes: &'a [u8; POSITION_PACKET_LEN],
}

impl<'a> PositionPacket<'a> {
    /// Checks the length.
    pub fn parse(bytes: &'a [u8]) -> Result<PositionPacket<'a>, PositionError> {
        let bytes = bytes
            .try_into()
            .map_err(|_| PositionError::BadLength(bytes.len()))?;
        Ok(PositionPacket { bytes })
    }

    /// µs past the hour.
    pub fn timestamp_us(&self) -> u32 {
        let b = &self.bytes[198..202];
        u32::from_le_bytes([b[0], b[1], b[2], b[3]])
    }

    /// PPS state.
    pub fn pps(&self) -> PpsStatus {
        PpsStatus::from_byte(self.bytes[202])
    }

    /// The NMEA sentence without its line ending, if any (ASCII only).
    pub fn nmea(&self) -> Option<&'a str> {
        let rest = &self.bytes[NMEA_OFFSET..];
        let end = rest
            .iter()
            .position(|&b| b == 0 || b == b'\r' || b == b'\n')
            .unwrap_or(rest.len());
        let s = std::str::from_utf8(&rest[..end]).ok()?;
        (s.starts_with('$') && s.is_ascii()).then_some(s)
    }

    /// Top and bottom board temperatures in °C, where the firmware sends
    /// them (both bytes zero on older firmware).
    pub fn board_temperatures_c(&self) -> Option<(f64, f64)> {
        let (top, bottom) = (self.bytes[187], self.bytes[188]);
        (top != 0 || bottom != 0).then_some((top as f64, bottom as f64))
    }
}

/// Why an NMEA sentence was rejected.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NmeaError {
    /// No `*hh` checksum.
    #[error("no checksum")]
    NoChecksum,
    /// The checksum does not match.
    #[error("checksum {found:02X}, computed {computed:02X}")]
    BadChecksum {
        /// In the sentence.
        found: u8,
        /// Over the characters between `$` and `*`.
        computed: u8,
    },
    /// Neither GPRMC nor GPGGA, or a field does not parse.
    #[error("unsupported or malformed sentence: {0}")]
    Malformed(&'static str),
}

/// The time fields of a GPRMC or GPGGA sentence.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NmeaTime {
    /// Seconds since midnight UTC.
    pub time_of_day_s: f64,
    /// (year, month, day), GPRMC only.
    pub date: Option<(i32, u32, u32)>,
    /// GPRMC status `A` (or a GPGGA fix quality above 0).
    pub valid: bool,
}

impl NmeaTime {
    /// Seconds since the Unix epoch, when the sentence carried a date.
    pub fn unix_s(&self) -> Option<f64> {
        let (y, m, d) = self.date?;
        Some(days_from_civil(y, m, d) as f64 * 86400.0 + self.time_of_day_s)
    }
}

/// Days since 1970-01-01 (H. Hinnant's `days_from_civil`).
fn days_from_civil(y: i32, m: u32, d: u32) -> i64 {
    let y = if m <= 2 { y - 1 } else { y } as i64;
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let m = m as i64;
    let doy = (153 * (if m > 2 { m - 3 } else { m + 9 }) + 2) / 5 + d as i64 - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// Verifies the checksum and reads the time of a GPRMC or GPGGA sentence.
pub fn parse_nmea(s: &str) -> Result<NmeaTime, NmeaError> {
    let body = s.strip_prefix('$').ok_or(NmeaError::Malformed("no $"))?;
    let (body, sum) = body.split_once('*').ok_or(NmeaError::NoChecksum)?;
    let found = u8::from_str_radix(sum.get(..2).ok_or(NmeaError::NoChecksum)?, 16)
        .map_err(|_| NmeaError::NoChecksum)?;
    let computed = body.bytes().fold(0u8, |a, b| a ^ b);
    if found != computed {
        return Err(NmeaError::BadChecksum { found, computed });
    }
    let mut f = body.split(',');
    let kind = f.next().unwrap_or_default();
    let hms = f.next().ok_or(NmeaError::Malformed("no time"))?;
    let time_of_day_s = parse_hms(hms).ok_or(NmeaError::Malformed("bad time"))?;
    if kind.ends_with("RMC") {
        let status = f.next().unwrap_or_default();
        let date = f.nth(6).ok_or(NmeaError::Malformed("no date"))?;
        let date = parse_date(date).ok_or(NmeaError::Malformed("bad date"))?;
        Ok(NmeaTime {
            time_of_day_s,
            date: Some(date),
            valid: status == "A",
        })
    } else if kind.ends_with("GGA") {
        let quality = f.nth(4).unwrap_or_default();
        Ok(NmeaTime {
            time_of_day_s,
            date: None,
            valid: quality.parse::<u32>().is_ok_and(|q| q > 0),
        })
    } else {
        Err(NmeaError::Malformed("not GPRMC or GPGGA"))
    }
}

fn parse_hms(s: &str) -> Option<f64> {
    let h: f64 = s.get(0..2)?.parse().ok()?;
    let m: f64 = s.get(2..4)?.parse().ok()?;
    let sec: f64 = s.get(4..)?.parse().ok()?;
    (h < 24.0 && m < 60.0 && sec < 61.0).then_some(h * 3600.0 + m * 60.0 + sec)
}

fn parse_date(s: &str) -> Option<(i32, u32, u32)> {
    let d: u32 = s.get(0..2)?.parse().ok()?;
    let m: u32 = s.get(2..4)?.parse().ok()?;
    let y: i32 = s.get(4..6)?.parse().ok()?;
    ((1..=31).contains(&d) && (1..=12).contains(&m)).then_some((2000 + y, m, d))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nmea_checksum_and_time() {
        // Built by hand: "$GPRMC,081802.00,A,...,210116,..." with its checksum.
        let body = "GPRMC,081802.00,A,3649.7478558,N,00224.4542928,W,0.0,0.0,210116,,,A";
        let sum = body.bytes().fold(0u8, |a, b| a ^ b);
        let s = format!("${body}*{sum:02X}");
        let t = parse_nmea(&s).unwrap();
        assert_eq!(t.date, Some((2016, 1, 21)));
        assert!(t.valid);
        assert_eq!(t.unix_s(), Some(1_453_364_282.0));
        let bad = format!("${body}*{:02X}", sum ^ 1);
        assert!(matches!(
            parse_nmea(&bad),
            Err(NmeaError::BadChecksum { .. })
        ));
        assert!(parse_nmea("$GPRMC,1").is_err());
        assert!(parse_nmea("").is_err());
    }

    #[test]
    fn position_packet_fields() {
        let mut b = [0u8; 512];
        b[198..202].copy_from_slice(&1_082_342_001u32.to_le_bytes());
        b[202] = 2;
        b[187] = 41;
        b[188] = 38;
        let n = b"$GPGGA,081802.00,,,,,1,,,,,,,,*5C\r\n";
        b[206..206 + n.len()].copy_from_slice(n);
        let p = PositionPacket::parse(&b).unwrap();
        assert_eq!(p.timestamp_us(), 1_082_342_001);
        assert_eq!(p.pps(), PpsStatus::Locked);
        assert_eq!(p.nmea(), Some("$GPGGA,081802.00,,,,,1,,,,,,,,*5C"));
        assert_eq!(p.board_temperatures_c(), Some((41.0, 38.0)));
        assert!(PositionPacket::parse(&b[..511]).is_err());
    }
}
