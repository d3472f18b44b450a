//! Payloads of MPR frames (PROTOCOL.md "Types"): checked parsing into
//! views and plain encoding. Lengths are checked before any indexing.

use serde::{Deserialize, Serialize};

use crate::frame::{Frame, FrameType};

/// Why a payload did not parse.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MsgError {
    /// Too short or the wrong length for its contents.
    #[error("{what}: payload of {got} bytes, expected {expected}")]
    Length {
        /// Which message.
        what: &'static str,
        /// Bytes present.
        got: usize,
        /// Bytes needed.
        expected: usize,
    },
    /// A field has an impossible value.
    #[error("{0}")]
    Invalid(&'static str),
}

struct Reader<'a> {
    b: &'a [u8],
    what: &'static str,
}

impl<'a> Reader<'a> {
    /// `what` names the message in length errors.
    fn new(b: &'a [u8], what: &'static str) -> Reader<'a> {
        Reader { b, what }
    }
    fn take(&mut self, n: usize) -> Result<&'a [u8], MsgError> {
        if self.b.len() < n {
            return Err(MsgError::Length {
                what: self.what,
                got: self.b.len(),
                expected: n,
            });
        }
        let (h, t) = self.b.split_at(n);
        self.b = t;
        Ok(h)
    }
    fn u8(&mut self) -> Result<u8, MsgError> {
        Ok(self.take(1)?[0])
    }
    fn u16(&mut self) -> Result<u16, MsgError> {
        let b = self.take(2)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }
    fn i16(&mut self) -> Result<i16, MsgError> {
        Ok(self.u16()? as i16)
    }
    fn u32(&mut self) -> Result<u32, MsgError> {
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn u64(&mut self) -> Result<u64, MsgError> {
        let b = self.take(8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(u64::from_le_bytes(a))
    }
    fn f32(&mut self) -> Result<f32, MsgError> {
        Ok(f32::from_bits(self.u32()?))
    }
    fn string(&mut self) -> Result<String, MsgError> {
        let n = self.u8()? as usize;
        Ok(String::from_utf8_lossy(self.take(n)?).into_owned())
    }
}

/// Amplitude encoding of a sweep.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AmpFormat {
    /// u16 linear amplitude.
    U16Linear,
    /// u8 in 0.5 dB steps.
    U8HalfDb,
}

impl AmpFormat {
    fn bytes(self) -> usize {
        match self {
            AmpFormat::U16Linear => 2,
            AmpFormat::U8HalfDb => 1,
        }
    }
}

/// Sweep header length.
pub const SWEEP_HEADER_LEN: usize = 37;

/// The geometry a sweep header announces: what the device sends and what
/// [`SweepView`] reads back.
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

/// A sweep borrowed from its frame's payload.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SweepView<'a> {
    /// Device time of the first angle, µs.
    pub t_start_us: u64,
    /// Device time of the last angle, µs.
    pub t_end_us: u64,
    /// Geometry from the header.
    pub geometry: SweepGeometry,
    amps: &'a [u8],
}

impl<'a> SweepView<'a> {
    /// Parses and checks that the amplitude block has exactly the size the
    /// header announces.
    pub fn parse(p: &'a [u8]) -> Result<SweepView<'a>, MsgError> {
        let mut r = Reader::new(p, "sweep");
        let t_start_us = r.u64()?;
        let t_end_us = r.u64()?;
        let n_angles = r.u16()?;
        let n_bins = r.u16()?;
        let r_min_m = r.f32()?;
        let bin_m = r.f32()?;
        let angle0_rad = r.f32()?;
        let dangle_rad = r.f32()?;
        let format = match r.u8()? {
            0 => AmpFormat::U16Linear,
            1 => AmpFormat::U8HalfDb,
            _ => return Err(MsgError::Invalid("sweep: unknown amplitude format")),
        };
        if ![r_min_m, bin_m, angle0_rad, dangle_rad]
            .iter()
            .all(|x| x.is_finite())
            || bin_m <= 0.0
        {
            return Err(MsgError::Invalid(
                "sweep: non-finite or non-positive geometry",
            ));
        }
        let need = n_angles as usize * n_bins as usize * format.bytes();
        if r.b.len() != need {
            return Err(MsgError::Length {
                what: "sweep amplitudes",
                got: r.b.len(),
                expected: need,
            });
        }
        Ok(SweepView {
            t_start_us,
            t_end_us,
            geometry: SweepGeometry {
                n_angles,
                n_bins,
                r_min_m,
                bin_m,
                angle0_rad,
                dangle_rad,
                format,
            },
            amps: r.b,
        })
    }

    /// Amplitude in dB of bin `bin` at angle `a` (both in range).
    #[inline]
    pub fn amplitude_db(&self, a: usize, bin: usize) -> f32 {
        let i = a * self.geometry.n_bins as usize + bin;
        match self.geometry.format {
            AmpFormat::U8HalfDb => self
                .amps
                .get(i)
                .map_or(f32::NEG_INFINITY, |&v| v as f32 * 0.5),
            AmpFormat::U16Linear => {
                let lin = self
                    .amps
                    .get(2 * i..2 * i + 2)
                    .map_or(0, |b| u16::from_le_bytes([b[0], b[1]]));
                if lin == 0 {
                    f32::NEG_INFINITY
                } else {
                    20.0 * (lin as f32).log10()
                }
            }
        }
    }

    /// The raw amplitudes of angle `a`, for fast peak search.
    pub fn row(&self, a: usize) -> &'a [u8] {
        let g = &self.geometry;
        let w = g.n_bins as usize * g.format.bytes();
        self.amps.get(a * w..(a + 1) * w).unwrap_or(&[])
    }
}

/// Builds a sweep payload.
pub fn encode_sweep(s: &SweepView<'_>, amplitudes: &[u8], out: &mut Vec<u8>) {
    out.clear();
    out.extend_from_slice(&s.t_start_us.to_le_bytes());
    out.extend_from_slice(&s.t_end_us.to_le_bytes());
    let g = &s.geometry;
    out.extend_from_slice(&g.n_angles.to_le_bytes());
    out.extend_from_slice(&g.n_bins.to_le_bytes());
    for f in [g.r_min_m, g.bin_m, g.angle0_rad, g.dangle_rad] {
        out.extend_from_slice(&f.to_le_bytes());
    }
    out.push(match g.format {
        AmpFormat::U16Linear => 0,
        AmpFormat::U8HalfDb => 1,
    });
    out.extend_from_slice(amplitudes);
}

impl<'a> SweepView<'a> {
    /// A header-only view for [`encode_sweep`] (amplitudes passed apart).
    pub fn header(t_start_us: u64, t_end_us: u64, geometry: SweepGeometry) -> SweepView<'static> {
        SweepView {
            t_start_us,
            t_end_us,
            geometry,
            amps: &[],
        }
    }
}

/// One detection.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    /// Radians, counter-clockwise.
    pub angle_rad: f32,
    /// Metres.
    pub range_m: f32,
    /// dB.
    pub amplitude_db: f32,
}

/// Decoded non-sweep messages (small; parsed into owned values).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Message {
    /// Device identity.
    Hello {
        /// Serial number.
        serial: u32,
        /// Firmware version.
        firmware: u16,
        /// Device name.
        name: String,
    },
    /// Answer to SET.
    ConfigAck {
        /// Key.
        key: u16,
        /// Value now in effect.
        value: f32,
        /// Whether it was accepted.
        accepted: bool,
    },
    /// Detections.
    Detections {
        /// Device time of the first angle.
        t_start_us: u64,
        /// Device time of the last angle.
        t_end_us: u64,
        /// The detections.
        detections: Vec<Detection>,
    },
    /// Device status.
    Status {
        /// RF front-end temperature.
        rf_temp_c: f32,
        /// Board temperature.
        board_temp_c: f32,
        /// 0 stopped, 1 starting, 2 running, 3 fault.
        motor_state: u8,
        /// Sweeps per second.
        sweep_rate_hz: f32,
        /// Bit 0 motor, 1 RF, 2 over-temperature, 3 voltage.
        error_flags: u32,
    },
    /// Device error.
    Error {
        /// Code.
        code: u16,
        /// Message.
        message: String,
    },
    /// Host command: start.
    Start,
    /// Host command: stop.
    Stop,
    /// Host command: set a parameter.
    Set {
        /// Key.
        key: u16,
        /// Value.
        value: f32,
    },
}

impl Message {
    /// Parses any non-sweep frame; `Ok(None)` for sweeps and unknown types.
    pub fn parse(f: &Frame) -> Result<Option<Message>, MsgError> {
        let p = &f.payload[..];
        let m = match f.ty {
            FrameType::Hello => {
                let mut r = Reader::new(p, "hello");
                Message::Hello {
                    serial: r.u32()?,
                    firmware: r.u16()?,
                    name: r.string()?,
                }
            }
            FrameType::ConfigAck => {
                let mut r = Reader::new(p, "config_ack");
                Message::ConfigAck {
                    key: r.u16()?,
                    value: r.f32()?,
                    accepted: r.u8()? != 0,
                }
            }
            FrameType::Detections => {
                let mut r = Reader::new(p, "detections");
                let t_start_us = r.u64()?;
                let t_end_us = r.u64()?;
                let n = r.u16()? as usize;
                if r.b.len() != 12 * n {
                    return Err(MsgError::Length {
                        what: "detections",
                        got: r.b.len(),
                        expected: 12 * n,
                    });
                }
                let mut detections = Vec::with_capacity(n);
                for _ in 0..n {
                    detections.push(Detection {
                        angle_rad: r.f32()?,
                        range_m: r.f32()?,
                        amplitude_db: r.f32()?,
                    });
                }
                Message::Detections {
                    t_start_us,
                    t_end_us,
                    detections,
                }
            }
            FrameType::Status => {
                let mut r = Reader::new(p, "status");
                Message::Status {
                    rf_temp_c: r.i16()? as f32 / 100.0,
                    board_temp_c: r.i16()? as f32 / 100.0,
                    motor_state: r.u8()?,
                    sweep_rate_hz: r.u16()? as f32 / 100.0,
                    error_flags: r.u32()?,
                }
            }
            FrameType::Error => {
                let mut r = Reader::new(p, "error");
                Message::Error {
                    code: r.u16()?,
                    message: r.string()?,
                }
            }
            FrameType::Start => Message::Start,
            FrameType::Stop => Message::Stop,
            FrameType::Set => {
                let mut r = Reader::new(p, "set");
                Message::Set {
                    key: r.u16()?,
                    value: r.f32()?,
                }
            }
            FrameType::Sweep | FrameType::Unknown(_) => return Ok(None),
        };
        Ok(Some(m))
    }

    /// Frame type and payload of this message.
    pub fn encode(&self, out: &mut Vec<u8>) -> FrameType {
        out.clear();
        let s = |out: &mut Vec<u8>, t: &str| {
            let b = &t.as_bytes()[..t.len().min(255)];
            out.push(b.len() as u8);
            out.extend_from_slice(b);
        };
        match self {
            Message::Hello {
                serial,
                firmware,
                name,
            } => {
                out.extend_from_slice(&serial.to_le_bytes());
                out.extend_from_slice(&firmware.to_le_bytes());
                s(out, name);
                FrameType::Hello
            }
            Message::ConfigAck {
                key,
                value,
                accepted,
            } => {
                out.extend_from_slice(&key.to_le_bytes());
                out.extend_from_slice(&value.to_le_bytes());
                out.push(u8::from(*accepted));
                FrameType::ConfigAck
            }
            Message::Detections {
                t_start_us,
                t_end_us,
                detections,
            } => {
                out.extend_from_slice(&t_start_us.to_le_bytes());
                out.extend_from_slice(&t_end_us.to_le_bytes());
                out.extend_from_slice(&(detections.len().min(65535) as u16).to_le_bytes());
                for d in detections.iter().take(65535) {
                    for f in [d.angle_rad, d.range_m, d.amplitude_db] {
                        out.extend_from_slice(&f.to_le_bytes());
                    }
                }
                FrameType::Detections
            }
            Message::Status {
                rf_temp_c,
                board_temp_c,
                motor_state,
                sweep_rate_hz,
                error_flags,
            } => {
                out.extend_from_slice(&((rf_temp_c * 100.0).round() as i16).to_le_bytes());
                out.extend_from_slice(&((board_temp_c * 100.0).round() as i16).to_le_bytes());
                out.push(*motor_state);
                out.extend_from_slice(&((sweep_rate_hz * 100.0).round() as u16).to_le_bytes());
                out.extend_from_slice(&error_flags.to_le_bytes());
                FrameType::Status
            }
            Message::Error { code, message } => {
                out.extend_from_slice(&code.to_le_bytes());
                s(out, message);
                FrameType::Error
            }
            Message::Start => FrameType::Start,
            Message::Stop => FrameType::Stop,
            Message::Set { key, value } => {
                out.extend_from_slice(&key.to_le_bytes());
                out.extend_from_slice(&value.to_le_bytes());
                FrameType::Set
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bytes::Bytes;

    #[test]
    fn messages_round_trip() {
        let msgs = [
            Message::Hello {
                serial: 42,
                firmware: 0x0102,
                name: "MPR-1".into(),
            },
            Message::ConfigAck {
                key: 1,
                value: 2.5,
                accepted: true,
            },
            Message::Detections {
                t_start_us: 1,
                t_end_us: 2,
                detections: vec![Detection {
                    angle_rad: 0.5,
                    range_m: 3.25,
                    amplitude_db: 40.0,
                }],
            },
            Message::Status {
                rf_temp_c: 41.5,
                board_temp_c: -3.25,
                motor_state: 2,
                sweep_rate_hz: 2.5,
                error_flags: 5,
            },
            Message::Error {
                code: 7,
                message: "motor stall".into(),
            },
            Message::Start,
            Message::Stop,
            Message::Set {
                key: 3,
                value: 180.0,
            },
        ];
        let mut out = vec![];
        for m in msgs {
            let ty = m.encode(&mut out);
            let f = Frame {
                ty,
                seq: 0,
                payload: Bytes::copy_from_slice(&out),
            };
            assert_eq!(Message::parse(&f).unwrap(), Some(m));
        }
    }

    #[test]
    fn sweeps_check_their_size() {
        let h = SweepView::header(
            10,
            20,
            SweepGeometry {
                n_angles: 3,
                n_bins: 4,
                r_min_m: 0.2,
                bin_m: 0.1,
                angle0_rad: 0.0,
                dangle_rad: 0.1,
                format: AmpFormat::U8HalfDb,
            },
        );
        let mut out = vec![];
        encode_sweep(&h, &[0u8; 12], &mut out);
        let s = SweepView::parse(&out).unwrap();
        assert_eq!(
            (s.geometry.n_angles, s.geometry.n_bins, s.t_end_us),
            (3, 4, 20)
        );
        out.pop();
        assert!(matches!(
            SweepView::parse(&out),
            Err(MsgError::Length { .. })
        ));
        assert!(SweepView::parse(&[]).is_err());
        let h = SweepView::header(
            0,
            0,
            SweepGeometry {
                n_angles: 1,
                n_bins: 1,
                r_min_m: 0.2,
                bin_m: 0.0,
                angle0_rad: 0.0,
                dangle_rad: 0.1,
                format: AmpFormat::U16Linear,
            },
        );
        encode_sweep(&h, &[1, 0], &mut out);
        assert!(
            matches!(SweepView::parse(&out), Err(MsgError::Invalid(_))),
            "zero bin size"
        );
    }
}
