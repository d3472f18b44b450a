//! VLP-16 position packets (UDP 8308, 512 bytes): timestamp, PPS state,
//! the NMEA sentence and, on newer firmware, board temperatures.
//!
//! | offset | size | field |
//! |---|---|---|
//! | 187 / 188 | 1 each | top / bottom board temperature, °C (zero on Rev D firmware) |
//! | 198 | 4 | timestamp, µs past the hour |
//! | 202 | 1 | PPS: 0 absent, 1 synchronizing, 2 locked, 3 error |
//! | 206 | ≤ 128 | NMEA `$GPRMC` / `$GPGGA`, CR/LF terminated, NUL padded |
//!
//! [`PositionPacket::parse`] validates the whole packet before any value
//! leaves the driver: the reserved bytes are zero (0–186 and 334–511, as on
//! every capture in `../shared/data/real` and in the manual), PPS is a
//! documented state, the timestamp lies within the hour, and the NMEA field
//! is either empty or one printable sentence with a correct checksum,
//! CR/LF-terminated and NUL-padded. A random 512-byte datagram passes with
//! probability below 2^-1400, so noise on port 8308 cannot pose as a GPS fix
//! or a board temperature. Board temperatures outside what the electronics
//! survive are not reported (see [`MAX_BOARD_C`]).

use serde::{Deserialize, Serialize};

/// Payload length of a position packet.
pub const POSITION_PACKET_LEN: usize = 512;
/// Default UDP port of position packets.
pub const POSITION_PORT: u16 = 8308;
const NMEA_OFFSET: usize = 206;
/// The NMEA field's end: 128 bytes from 206; the rest is reserved.
const NMEA_END: usize = 334;
/// Bytes before the telemetry (187) are reserved on every firmware.
const TELEMETRY_OFFSET: usize = 187;
/// µs in an hour: the timestamp counts µs past the hour.
const US_PER_HOUR: u32 = 3_600_000_000;
/// Board temperatures above this are not physical readings (the VLP-16's
/// electronics are rated far below it; 206–246 °C were seen from noise).
pub const MAX_BOARD_C: f64 = 125.0;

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
    /// A reserved byte is not zero.
    #[error("reserved byte {offset} is {value:#04x}, expected 0")]
    Reserved {
        /// Offset in the payload.
        offset: u16,
        /// Its value.
        value: u8,
    },
    /// PPS byte beyond the documented states 0–3.
    #[error("PPS state {0} is undocumented")]
    BadPps(u8),
    /// Timestamp at or beyond one hour.
    #[error("timestamp {0} µs is beyond the hour")]
    BadTimestamp(u32),
    /// The NMEA field is neither empty nor one well-formed sentence.
    #[error("NMEA field: {0}")]
    BadNmea(NmeaFieldError),
}

/// What is wrong with the NMEA field of a position packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum NmeaFieldError {
    /// Text that does not start with `$`.
    #[error("no leading $")]
    NoDollar,
    /// A byte that is not printable ASCII inside the sentence.
    #[error("non-printable byte {0:#04x}")]
    NotPrintable(u8),
    /// The sentence runs to the end of the field without CR/LF.
    #[error("no CR/LF terminator")]
    Unterminated,
    /// Something other than NUL after the terminator.
    #[error("bytes after the sentence")]
    TrailingBytes,
    /// No `*hh` checksum, or one that does not match.
    #[error("missing or wrong checksum")]
    Checksum,
}

/// A position packet borrowed from a receive buffer.
#[derive(Debug, Clone, Copy)]
pub struct PositionPacket<'a> {
    bytes: &'a [u8; POSITION_PACKET_LEN],
}

impl<'a> PositionPacket<'a> {
    /// Checks the length and validates every field (module doc).
    pub fn parse(bytes: &'a [u8]) -> Result<PositionPacket<'a>, PositionError> {
        let bytes: &[u8; POSITION_PACKET_LEN] = bytes
            .try_into()
            .map_err(|_| PositionError::BadLength(bytes.len()))?;
        let reserved = (0..TELEMETRY_OFFSET).chain(NMEA_END..POSITION_PACKET_LEN);
        if let Some(offset) = reserved.into_iter().find(|&i| bytes[i] != 0) {
            return Err(PositionError::Reserved {
                offset: offset as u16,
                value: bytes[offset],
            });
        }
        let p = PositionPacket { bytes };
        if let PpsStatus::Unknown(b) = p.pps() {
            return Err(PositionError::BadPps(b));
        }
        if p.timestamp_us() >= US_PER_HOUR {
            return Err(PositionError::BadTimestamp(p.timestamp_us()));
        }
        check_nmea_field(&bytes[NMEA_OFFSET..NMEA_END]).map_err(PositionError::BadNmea)?;
        Ok(p)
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

    /// The NMEA sentence without its line ending, if any (validated by
    /// [`PositionPacket::parse`]: printable ASCII with a correct checksum).
    pub fn nmea(&self) -> Option<&'a str> {
        let rest = &self.bytes[NMEA_OFFSET..NMEA_END];
        let end = rest
            .iter()
            .position(|&b| b == 0 || b == b'\r' || b == b'\n')
            .unwrap_or(rest.len());
        let s = std::str::from_utf8(&rest[..end]).ok()?;
        (s.starts_with('$') && s.is_ascii()).then_some(s)
    }

    /// Top and bottom board temperatures in °C, where the firmware sends
    /// them (both bytes zero on older firmware) and both are physical
    /// (at most [`MAX_BOARD_C`]).
    pub fn board_temperatures_c(&self) -> Option<(f64, f64)> {
        let (top, bottom) = (self.bytes[187] as f64, self.bytes[188] as f64);
        let sent = top != 0.0 || bottom != 0.0;
        (sent && top <= MAX_BOARD_C && bottom <= MAX_BOARD_C).then_some((top, bottom))
    }
}

/// The NMEA field is all NUL (no GPS) or `$`, printable ASCII, `*hh` with
/// the right checksum, CR/LF, then NUL to the end.
fn check_nmea_field(field: &[u8]) -> Result<(), NmeaFieldError> {
    if field.first().is_none_or(|&b| b == 0) {
        return match field.iter().all(|&b| b == 0) {
            true => Ok(()),
            false => Err(NmeaFieldError::NoDollar),
        };
    }
    if field[0] != b'$' {
        return Err(NmeaFieldError::NoDollar);
    }
    let end = field
        .iter()
        .position(|&b| b == b'\r')
        .ok_or(NmeaFieldError::Unterminated)?;
    if let Some(&b) = field[..end].iter().find(|b| !(0x20..0x7f).contains(*b)) {
        return Err(NmeaFieldError::NotPrintable(b));
    }
    if field.get(end + 1) != Some(&b'\n') {
        return Err(NmeaFieldError::Unterminated);
    }
    if field[end + 2..].iter().any(|&b| b != 0) {
        return Err(NmeaFieldError::TrailingBytes);
    }
    let body = &field[1..end];
    let star = body
        .iter()
        .rposition(|&b| b == b'*')
        .ok_or(NmeaFieldError::Checksum)?;
    let found = std::str::from_utf8(&body[star + 1..])
        .ok()
        .filter(|h| h.len() == 2)
        .and_then(|h| u8::from_str_radix(h, 16).ok())
        .ok_or(NmeaFieldError::Checksum)?;
    let computed = body[..star].iter().fold(0u8, |a, b| a ^ b);
    (found == computed)
        .then_some(())
        .ok_or(NmeaFieldError::Checksum)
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
        let n = b"$GPGGA,081802.00,,,,,1,,,,,,,,*4A\r\n";
        b[206..206 + n.len()].copy_from_slice(n);
        let p = PositionPacket::parse(&b).unwrap();
        assert_eq!(p.timestamp_us(), 1_082_342_001);
        assert_eq!(p.pps(), PpsStatus::Locked);
        assert_eq!(p.nmea(), Some("$GPGGA,081802.00,,,,,1,,,,,,,,*4A"));
        assert_eq!(p.board_temperatures_c(), Some((41.0, 38.0)));
        assert!(PositionPacket::parse(&b[..511]).is_err());
    }

    /// A valid packet: locked, GPRMC with its checksum, board telemetry.
    fn valid() -> [u8; 512] {
        let mut b = [0u8; 512];
        b[198..202].copy_from_slice(&1_082_342_001u32.to_le_bytes());
        b[202] = 2;
        b[187] = 41;
        b[188] = 38;
        let body = "GPRMC,081802.00,A,3649.7478558,N,00224.4542928,W,0.0,0.0,210116,,,A";
        let sum = body.bytes().fold(0u8, |a, b| a ^ b);
        let n = format!("${body}*{sum:02X}\r\n");
        b[206..206 + n.len()].copy_from_slice(n.as_bytes());
        b
    }

    #[test]
    fn every_field_is_validated() {
        assert!(PositionPacket::parse(&valid()).is_ok());
        let no_gps = {
            let mut b = valid();
            b[206..334].fill(0);
            b
        };
        assert!(PositionPacket::parse(&no_gps).is_ok());
        let with = |f: &dyn Fn(&mut [u8; 512])| {
            let mut b = valid();
            f(&mut b);
            PositionPacket::parse(&b).map(|_| ())
        };
        assert_eq!(
            with(&|b| b[0] = 1),
            Err(PositionError::Reserved {
                offset: 0,
                value: 1
            })
        );
        assert!(matches!(
            with(&|b| b[400] = 7),
            Err(PositionError::Reserved { offset: 400, .. })
        ));
        assert_eq!(with(&|b| b[202] = 4), Err(PositionError::BadPps(4)));
        assert!(matches!(
            with(&|b| b[198..202].copy_from_slice(&3_600_000_000u32.to_le_bytes())),
            Err(PositionError::BadTimestamp(_))
        ));
        let nmea = |e| Err(PositionError::BadNmea(e));
        assert_eq!(with(&|b| b[206] = b'#'), nmea(NmeaFieldError::NoDollar));
        assert_eq!(with(&|b| b[210] ^= 1), nmea(NmeaFieldError::Checksum));
        assert_eq!(
            with(&|b| b[210] = 0x07),
            nmea(NmeaFieldError::NotPrintable(0x07))
        );
        let end = 206 + valid()[206..].iter().position(|&c| c == b'\r').unwrap();
        assert_eq!(
            with(&|b| b[end + 3] = b'x'),
            nmea(NmeaFieldError::TrailingBytes)
        );
        assert_eq!(
            with(&|b| b[end..end + 2].copy_from_slice(b"AA")),
            nmea(NmeaFieldError::Unterminated)
        );
        assert_eq!(
            with(&|b| b[300] = b'$'),
            nmea(NmeaFieldError::TrailingBytes)
        );
    }

    #[test]
    fn board_temperatures_beyond_the_electronics_are_not_reported() {
        let mut b = valid();
        b[187] = 206;
        assert_eq!(
            PositionPacket::parse(&b).unwrap().board_temperatures_c(),
            None
        );
        b[187] = 125;
        assert_eq!(
            PositionPacket::parse(&b).unwrap().board_temperatures_c(),
            Some((125.0, 38.0))
        );
    }
}
