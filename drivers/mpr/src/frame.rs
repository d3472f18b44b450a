//! The MPR frame codec (PROTOCOL.md): a pure `tokio_util::codec` Decoder
//! and Encoder over `BytesMut`, with no I/O.
//!
//! The decoder never fails on bad input: garbage between frames, CRC
//! errors, unsupported versions and oversize lengths are counted in
//! [`CodecStats`] and skipped by resynchronising on the next sync word. The
//! only errors it returns are the transport's.

use bytes::{Buf, BufMut, Bytes, BytesMut};
use serde::{Deserialize, Serialize};
use tokio_util::codec::{Decoder, Encoder};

/// The sync word.
pub const SYNC: [u8; 2] = [0xA5, 0x5A];
/// Protocol version this codec speaks.
pub const VERSION: u8 = 1;
/// Bytes before the payload.
pub const HEADER_LEN: usize = 10;
/// Bytes after the payload.
pub const TRAILER_LEN: usize = 4;
/// Default maximum payload length.
pub const DEFAULT_MAX_PAYLOAD: usize = 1 << 20;

/// Frame types (PROTOCOL.md "Types").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FrameType {
    /// Device identity.
    Hello,
    /// Answer to SET.
    ConfigAck,
    /// Range-bin amplitudes per angle.
    Sweep,
    /// Per-angle ranges and amplitudes.
    Detections,
    /// Temperatures, motor state, error flags.
    Status,
    /// Device error.
    Error,
    /// Host: start sweeping.
    Start,
    /// Host: stop sweeping.
    Stop,
    /// Host: set a parameter.
    Set,
    /// A type this host does not know (ignored, counted).
    Unknown(u8),
}

impl FrameType {
    /// From the type byte.
    pub fn from_byte(b: u8) -> FrameType {
        match b {
            0x01 => FrameType::Hello,
            0x02 => FrameType::ConfigAck,
            0x10 => FrameType::Sweep,
            0x12 => FrameType::Detections,
            0x20 => FrameType::Status,
            0x7F => FrameType::Error,
            0x81 => FrameType::Start,
            0x82 => FrameType::Stop,
            0x83 => FrameType::Set,
            x => FrameType::Unknown(x),
        }
    }

    /// To the type byte.
    pub fn to_byte(self) -> u8 {
        match self {
            FrameType::Hello => 0x01,
            FrameType::ConfigAck => 0x02,
            FrameType::Sweep => 0x10,
            FrameType::Detections => 0x12,
            FrameType::Status => 0x20,
            FrameType::Error => 0x7F,
            FrameType::Start => 0x81,
            FrameType::Stop => 0x82,
            FrameType::Set => 0x83,
            FrameType::Unknown(x) => x,
        }
    }
}

/// One frame. The payload shares the receive buffer (no copy).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frame {
    /// Type.
    pub ty: FrameType,
    /// Sender's sequence number.
    pub seq: u16,
    /// Payload bytes.
    pub payload: Bytes,
}

/// What the decoder saw and rejected.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CodecStats {
    /// Frames decoded.
    pub frames: u64,
    /// Bytes skipped while searching for a sync word.
    pub garbage_bytes: u64,
    /// Frames whose CRC did not match.
    pub crc_errors: u64,
    /// Headers announcing a payload above the maximum.
    pub oversize: u64,
    /// Headers with an unsupported protocol version.
    pub bad_version: u64,
    /// Frames missing according to the sequence numbers.
    pub seq_gaps: u64,
}

impl CodecStats {
    /// Sum of every kind of error.
    pub fn errors(&self) -> u64 {
        self.crc_errors + self.oversize + self.bad_version
    }

    /// Adds another codec's counts (after a reconnect).
    pub fn add(&mut self, o: &CodecStats) {
        self.frames += o.frames;
        self.garbage_bytes += o.garbage_bytes;
        self.crc_errors += o.crc_errors;
        self.oversize += o.oversize;
        self.bad_version += o.bad_version;
        self.seq_gaps += o.seq_gaps;
    }
}

/// Decoder and encoder of MPR frames.
#[derive(Debug, Clone)]
pub struct MprCodec {
    max_payload: usize,
    /// Counters.
    pub stats: CodecStats,
    last_seq: Option<u16>,
    next_tx_seq: u16,
}

impl Default for MprCodec {
    fn default() -> Self {
        MprCodec::new(DEFAULT_MAX_PAYLOAD)
    }
}

impl MprCodec {
    /// A codec rejecting payloads above `max_payload` bytes.
    pub fn new(max_payload: usize) -> MprCodec {
        MprCodec {
            max_payload,
            stats: CodecStats::default(),
            last_seq: None,
            next_tx_seq: 0,
        }
    }

    /// Drops bytes up to the next sync word (keeping a trailing `A5`, which
    /// may be the first half of one).
    fn resync(&mut self, src: &mut BytesMut) {
        let pos = src.windows(2).position(|w| w == SYNC);
        let skip = match pos {
            Some(p) => p,
            None if src.last() == Some(&SYNC[0]) => src.len() - 1,
            None => src.len(),
        };
        if skip > 0 {
            self.stats.garbage_bytes += skip as u64;
            src.advance(skip);
        }
    }

    fn track_seq(&mut self, seq: u16) {
        if let Some(last) = self.last_seq {
            let gap = seq.wrapping_sub(last).wrapping_sub(1);
            // A jump backwards or huge gap is a device restart, not loss.
            if gap > 0 && gap < 1024 {
                self.stats.seq_gaps += gap as u64;
            }
        }
        self.last_seq = Some(seq);
    }
}

fn crc(bytes: &[u8]) -> u32 {
    crc32fast::hash(bytes)
}

impl Decoder for MprCodec {
    type Item = Frame;
    type Error = std::io::Error;

    fn decode(&mut self, src: &mut BytesMut) -> Result<Option<Frame>, std::io::Error> {
        loop {
            self.resync(src);
            if src.len() < HEADER_LEN {
                return Ok(None);
            }
            if src[2] != VERSION {
                self.stats.bad_version += 1;
                // Skip this sync word and look for the next one.
                src.advance(2);
                self.stats.garbage_bytes += 2;
                continue;
            }
            let len = u32::from_le_bytes([src[6], src[7], src[8], src[9]]) as usize;
            if len > self.max_payload {
                self.stats.oversize += 1;
                src.advance(2);
                self.stats.garbage_bytes += 2;
                continue;
            }
            let total = HEADER_LEN + len + TRAILER_LEN;
            if src.len() < total {
                src.reserve(total - src.len());
                return Ok(None);
            }
            let body_end = HEADER_LEN + len;
            let expected = u32::from_le_bytes([
                src[body_end],
                src[body_end + 1],
                src[body_end + 2],
                src[body_end + 3],
            ]);
            if crc(&src[2..body_end]) != expected {
                self.stats.crc_errors += 1;
                src.advance(2);
                self.stats.garbage_bytes += 2;
                continue;
            }
            let ty = FrameType::from_byte(src[3]);
            let seq = u16::from_le_bytes([src[4], src[5]]);
            let mut frame = src.split_to(total);
            frame.advance(HEADER_LEN);
            frame.truncate(len);
            self.stats.frames += 1;
            self.track_seq(seq);
            return Ok(Some(Frame {
                ty,
                seq,
                payload: frame.freeze(),
            }));
        }
    }
}

/// Appends one frame to `dst` (used by both sides).
pub fn encode_frame(ty: FrameType, seq: u16, payload: &[u8], dst: &mut BytesMut) {
    dst.reserve(HEADER_LEN + payload.len() + TRAILER_LEN);
    let start = dst.len();
    dst.put_slice(&SYNC);
    dst.put_u8(VERSION);
    dst.put_u8(ty.to_byte());
    dst.put_u16_le(seq);
    dst.put_u32_le(payload.len() as u32);
    dst.put_slice(payload);
    let c = crc(&dst[start + 2..]);
    dst.put_u32_le(c);
}

/// Host-side encoding: (type, payload) with the codec's own sequence.
impl Encoder<(FrameType, &[u8])> for MprCodec {
    type Error = std::io::Error;

    fn encode(
        &mut self,
        item: (FrameType, &[u8]),
        dst: &mut BytesMut,
    ) -> Result<(), std::io::Error> {
        if item.1.len() > self.max_payload {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("payload of {} bytes exceeds the maximum", item.1.len()),
            ));
        }
        encode_frame(item.0, self.next_tx_seq, item.1, dst);
        self.next_tx_seq = self.next_tx_seq.wrapping_add(1);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(ty: FrameType, seq: u16, payload: &[u8]) -> BytesMut {
        let mut b = BytesMut::new();
        encode_frame(ty, seq, payload, &mut b);
        b
    }

    #[test]
    fn round_trip_and_resync_after_garbage() {
        let mut c = MprCodec::default();
        let mut buf = BytesMut::new();
        buf.extend_from_slice(b"\x00\x11garbage\xA5");
        buf.extend_from_slice(&frame(FrameType::Status, 7, b"hello"));
        buf.extend_from_slice(&[0xA5, 0x5A, 9, 9]); // wrong version
        buf.extend_from_slice(&frame(FrameType::Sweep, 8, &[1, 2, 3]));
        let f = c.decode(&mut buf).unwrap().unwrap();
        assert_eq!(
            (f.ty, f.seq, &f.payload[..]),
            (FrameType::Status, 7, &b"hello"[..])
        );
        let f = c.decode(&mut buf).unwrap().unwrap();
        assert_eq!(
            (f.ty, f.seq, &f.payload[..]),
            (FrameType::Sweep, 8, &[1u8, 2, 3][..])
        );
        assert!(c.decode(&mut buf).unwrap().is_none());
        assert_eq!(c.stats.frames, 2);
        assert_eq!(c.stats.bad_version, 1);
        assert_eq!(c.stats.garbage_bytes, 10 + 4);
    }

    #[test]
    fn crc_errors_and_oversize_are_counted_and_skipped() {
        let mut c = MprCodec::new(100);
        let mut bad = frame(FrameType::Status, 1, b"abc");
        let n = bad.len();
        bad[n - 1] ^= 0xFF;
        let mut buf = BytesMut::new();
        buf.extend_from_slice(&bad);
        buf.extend_from_slice(&[0xA5, 0x5A, 1, 0x10, 0, 0, 0xFF, 0xFF, 0xFF, 0x7F]);
        buf.extend_from_slice(&frame(FrameType::Status, 2, b"ok"));
        let f = c.decode(&mut buf).unwrap().unwrap();
        assert_eq!(&f.payload[..], b"ok");
        assert_eq!((c.stats.crc_errors, c.stats.oversize), (1, 1));
        assert!(buf.capacity() < 1 << 20, "oversize length did not allocate");
    }

    #[test]
    fn sequence_gaps_are_counted() {
        let mut c = MprCodec::default();
        let mut buf = BytesMut::new();
        for s in [1u16, 2, 5, 6] {
            buf.extend_from_slice(&frame(FrameType::Status, s, b""));
        }
        while c.decode(&mut buf).unwrap().is_some() {}
        assert_eq!(c.stats.seq_gaps, 2);
    }
}
