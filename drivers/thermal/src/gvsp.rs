//! GVSP, the GigE Vision stream protocol: packet parsing and frame
//! reassembly into preallocated buffers. Pure: datagrams in, frames out.
//!
//! | packet | layout (big-endian) |
//! |---|---|
//! | header, 8 B | u16 status, u16 block_id, u8 format (bit 7: extended ids), u24 packet_id |
//! | extended header, 20 B | u16 status, u16 flags, u32 (bit 31 EI \| format << 24), u64 block_id, u32 packet_id |
//! | leader | header + u16 flags, u16 payload_type, u32 ts_hi, u32 ts_lo, u32 pixel_format, u32 width, u32 height, u32 offset_x, u32 offset_y, u16 padding_x, u16 padding_y |
//! | payload | header + pixels |
//! | trailer | header + u16 reserved, u16 payload_type, (u32 size_y) |

use serde::Serialize;

/// PFNC Mono16.
pub const MONO16: u32 = 0x0110_0007;
/// PFNC Mono8.
pub const MONO8: u32 = 0x0108_0001;
/// PFNC Mono14.
pub const MONO14: u32 = 0x0110_0025;

/// Bytes per pixel of a PFNC format (bits in bits 16..23).
pub fn bytes_per_pixel(pixel_format: u32) -> usize {
    (((pixel_format >> 16) & 0xFF) as usize).div_ceil(8)
}

/// Packet type (low 4 bits of the format byte).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// Frame start with geometry.
    Leader,
    /// Frame end.
    Trailer,
    /// Pixels.
    Payload,
    /// Anything else (H.264, multipart, ...): unsupported.
    Other(u8),
}

/// A parsed packet header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Header {
    /// Status (0 = success, 0x0100 = resent packet).
    pub status: u16,
    /// Frame id.
    pub block_id: u64,
    /// Packet index in the block (0 = leader).
    pub packet_id: u32,
    /// Type.
    pub kind: Kind,
    /// Extended-id format.
    pub extended: bool,
}

/// Parses a GVSP header; returns it and the rest of the packet.
pub fn parse(b: &[u8]) -> Option<(Header, &[u8])> {
    if b.len() < 8 {
        return None;
    }
    let status = u16::from_be_bytes([b[0], b[1]]);
    let fmt = b[4];
    let extended = fmt & 0x80 != 0;
    let kind = match fmt & 0x0F {
        1 => Kind::Leader,
        2 => Kind::Trailer,
        3 => Kind::Payload,
        x => Kind::Other(x),
    };
    if extended {
        if b.len() < 20 {
            return None;
        }
        let mut id = [0u8; 8];
        id.copy_from_slice(&b[8..16]);
        let packet_id = u32::from_be_bytes([b[16], b[17], b[18], b[19]]);
        return Some((
            Header {
                status,
                block_id: u64::from_be_bytes(id),
                packet_id,
                kind,
                extended,
            },
            &b[20..],
        ));
    }
    let block_id = u16::from_be_bytes([b[2], b[3]]) as u64;
    let packet_id = u32::from_be_bytes([0, b[5], b[6], b[7]]);
    Some((
        Header {
            status,
            block_id,
            packet_id,
            kind,
            extended,
        },
        &b[8..],
    ))
}

/// Geometry from a leader.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct Leader {
    /// Device timestamp (ticks).
    pub timestamp: u64,
    /// PFNC pixel format.
    pub pixel_format: u32,
    /// Width.
    pub width: u32,
    /// Height.
    pub height: u32,
}

/// Parses a leader's body (after the header).
pub fn parse_leader(body: &[u8]) -> Option<Leader> {
    if body.len() < 20 {
        return None;
    }
    let u = |i: usize| u32::from_be_bytes([body[i], body[i + 1], body[i + 2], body[i + 3]]);
    let payload_type = u16::from_be_bytes([body[2], body[3]]);
    // 0x0001 image, 0x4001 image with extended chunk data.
    if payload_type & 0x3FFF != 0x0001 {
        return None;
    }
    Some(Leader {
        timestamp: ((u(4) as u64) << 32) | u(8) as u64,
        pixel_format: u(12),
        width: u(16),
        height: body.get(20..24).map(|_| u(20)).unwrap_or(0),
    })
}

/// Counters of the receive path.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct StreamStats {
    /// Datagrams handled.
    pub packets: u64,
    /// Complete frames delivered.
    pub frames: u64,
    /// Frames that missed packets.
    pub incomplete_frames: u64,
    /// Payload packets never received.
    pub missing_packets: u64,
    /// Packets that arrived through PACKETRESEND.
    pub resent_packets: u64,
    /// Packets that were malformed, of unknown type, or did not fit.
    pub bad_packets: u64,
}

/// One frame buffer, allocated once.
#[derive(Debug, Clone)]
pub struct FrameBuf {
    /// Pixel bytes (the first `size` are valid).
    pub data: Vec<u8>,
    /// Valid bytes.
    pub size: usize,
    /// Geometry.
    pub leader: Leader,
    /// Frame id.
    pub block_id: u64,
    /// All payload packets arrived.
    pub complete: bool,
    /// Payload packets missing.
    pub missing: u32,
    received: Vec<bool>,
    n_payload: u32,
    got: u32,
    active: bool,
    trailer_seen: bool,
}

impl FrameBuf {
    fn new(max_bytes: usize, max_packets: usize) -> FrameBuf {
        FrameBuf {
            data: vec![0; max_bytes],
            size: 0,
            leader: Leader::default(),
            block_id: 0,
            complete: false,
            missing: 0,
            received: vec![false; max_packets + 2],
            n_payload: 0,
            got: 0,
            active: false,
            trailer_seen: false,
        }
    }

    /// Missing payload packet ids, as inclusive ranges (for PACKETRESEND).
    pub fn missing_ranges(&self, out: &mut Vec<(u32, u32)>) {
        out.clear();
        let mut start = None;
        for p in 1..=self.n_payload {
            let have = self.received.get(p as usize).copied().unwrap_or(true);
            match (have, start) {
                (false, None) => start = Some(p),
                (true, Some(s)) => {
                    out.push((s, p - 1));
                    start = None;
                }
                _ => {}
            }
        }
        if let Some(s) = start {
            out.push((s, self.n_payload));
        }
    }
}

/// What a packet completed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Completed {
    /// The frame in buffer `i` is done (complete or not: see the buffer).
    Frame(usize),
    /// The trailer came but packets are missing, and the reassembler holds
    /// the frame open for a PACKETRESEND ([`Reassembler::set_hold`]).
    Missing,
}

/// Reassembles frames; two buffers alternate so that a delivered frame
/// stays valid while the next one fills.
#[derive(Debug)]
pub struct Reassembler {
    bufs: [FrameBuf; 2],
    cur: usize,
    payload_size: usize,
    hold: bool,
    /// Counters.
    pub stats: StreamStats,
}

impl Reassembler {
    /// `payload_size`: pixel bytes per payload packet (SCPS − 36);
    /// `max_frame_bytes`: the largest frame expected.
    pub fn new(payload_size: usize, max_frame_bytes: usize) -> Reassembler {
        let payload_size = payload_size.max(1);
        let max_packets = max_frame_bytes.div_ceil(payload_size);
        Reassembler {
            bufs: [
                FrameBuf::new(max_frame_bytes, max_packets),
                FrameBuf::new(max_frame_bytes, max_packets),
            ],
            cur: 0,
            payload_size,
            hold: false,
            stats: StreamStats::default(),
        }
    }

    /// Holds frames with missing packets open after their trailer, for a
    /// PACKETRESEND (use where the camera supports it).
    pub fn set_hold(&mut self, hold: bool) {
        self.hold = hold;
    }

    /// A delivered frame.
    pub fn frame(&self, i: usize) -> &FrameBuf {
        &self.bufs[i & 1]
    }

    /// The frame being filled, if any (for resend requests).
    pub fn current(&self) -> Option<&FrameBuf> {
        let b = &self.bufs[self.cur];
        b.active.then_some(b)
    }

    fn finish(&mut self) -> Completed {
        let i = self.cur;
        let b = &mut self.bufs[i];
        b.active = false;
        b.missing = b.n_payload.saturating_sub(b.got);
        b.complete = b.missing == 0 && b.n_payload > 0;
        if b.complete {
            self.stats.frames += 1;
        } else {
            self.stats.incomplete_frames += 1;
            self.stats.missing_packets += b.missing as u64;
        }
        self.cur ^= 1;
        Completed::Frame(i)
    }

    /// Gives up on the frame being filled (e.g. after a resend timeout).
    pub fn abandon(&mut self) -> Option<Completed> {
        self.bufs[self.cur].active.then(|| self.finish())
    }

    /// Handles one datagram; may complete a frame.
    pub fn push(&mut self, pkt: &[u8]) -> Option<Completed> {
        self.stats.packets += 1;
        let Some((h, body)) = parse(pkt) else {
            self.stats.bad_packets += 1;
            return None;
        };
        if h.status == 0x0100 {
            self.stats.resent_packets += 1;
        }
        let mut done = None;
        match h.kind {
            Kind::Leader => {
                let Some(l) = parse_leader(body) else {
                    self.stats.bad_packets += 1;
                    return None;
                };
                // Dimensions come off the wire: a product that overflows is
                // as oversize as one that does not fit the buffer.
                let size = (l.width as usize)
                    .checked_mul(l.height as usize)
                    .and_then(|n| n.checked_mul(bytes_per_pixel(l.pixel_format)))
                    .unwrap_or(usize::MAX);
                if self.bufs[self.cur].active {
                    // A new frame while the previous one is open: it lost
                    // its trailer (or packets) and is delivered incomplete.
                    done = Some(self.finish());
                }
                let b = &mut self.bufs[self.cur];
                if size > b.data.len() || size == 0 {
                    self.stats.bad_packets += 1;
                    return done;
                }
                b.leader = l;
                b.block_id = h.block_id;
                b.size = size;
                b.n_payload = size.div_ceil(self.payload_size) as u32;
                b.got = 0;
                b.trailer_seen = false;
                b.received[..b.n_payload as usize + 2].fill(false);
                b.received[0] = true;
                b.active = true;
            }
            Kind::Payload => {
                let b = &mut self.bufs[self.cur];
                if !b.active
                    || h.block_id != b.block_id
                    || h.packet_id == 0
                    || h.packet_id > b.n_payload
                {
                    self.stats.bad_packets += 1;
                    return None;
                }
                let off = (h.packet_id as usize - 1) * self.payload_size;
                let n = body.len().min(b.size.saturating_sub(off));
                if n == 0 {
                    self.stats.bad_packets += 1;
                    return None;
                }
                if !b.received[h.packet_id as usize] {
                    b.data[off..off + n].copy_from_slice(&body[..n]);
                    b.received[h.packet_id as usize] = true;
                    b.got += 1;
                    if b.trailer_seen && b.got == b.n_payload {
                        done = Some(self.finish());
                    }
                }
            }
            Kind::Trailer => {
                let hold = self.hold;
                let b = &mut self.bufs[self.cur];
                if b.active && h.block_id == b.block_id {
                    if hold && b.got < b.n_payload {
                        b.trailer_seen = true;
                        return Some(Completed::Missing);
                    }
                    done = Some(self.finish());
                } else {
                    self.stats.bad_packets += 1;
                }
            }
            Kind::Other(_) => self.stats.bad_packets += 1,
        }
        done
    }
}

/// Builds GVSP packets (tests, benchmarks, the simulator).
pub fn encode_frame(
    block_id: u16,
    leader: &Leader,
    pixels: &[u8],
    payload_size: usize,
    mut emit: impl FnMut(&[u8]),
) {
    let mut buf = Vec::with_capacity(payload_size + 44);
    let header = |buf: &mut Vec<u8>, fmt: u8, pid: u32| {
        buf.clear();
        buf.extend_from_slice(&0u16.to_be_bytes());
        buf.extend_from_slice(&block_id.to_be_bytes());
        buf.push(fmt);
        buf.extend_from_slice(&pid.to_be_bytes()[1..]);
    };
    header(&mut buf, 1, 0);
    buf.extend_from_slice(&0u16.to_be_bytes());
    buf.extend_from_slice(&1u16.to_be_bytes());
    buf.extend_from_slice(&((leader.timestamp >> 32) as u32).to_be_bytes());
    buf.extend_from_slice(&(leader.timestamp as u32).to_be_bytes());
    for v in [leader.pixel_format, leader.width, leader.height, 0, 0] {
        buf.extend_from_slice(&v.to_be_bytes());
    }
    buf.extend_from_slice(&[0; 4]);
    emit(&buf);
    let mut pid = 1;
    for chunk in pixels.chunks(payload_size) {
        header(&mut buf, 3, pid);
        buf.extend_from_slice(chunk);
        emit(&buf);
        pid += 1;
    }
    header(&mut buf, 2, pid);
    buf.extend_from_slice(&[0, 0, 0, 1]);
    buf.extend_from_slice(&leader.height.to_be_bytes());
    emit(&buf);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame_packets(block: u16, w: u32, h: u32) -> (Vec<Vec<u8>>, Vec<u8>) {
        let pixels: Vec<u8> = (0..w * h * 2).map(|i| (i * 7 % 251) as u8).collect();
        let l = Leader {
            timestamp: 42,
            pixel_format: MONO16,
            width: w,
            height: h,
        };
        let mut pkts = vec![];
        encode_frame(block, &l, &pixels, 1364, |p| pkts.push(p.to_vec()));
        (pkts, pixels)
    }

    #[test]
    fn reassembles_in_any_order_and_detects_loss() {
        let mut r = Reassembler::new(1364, 640 * 480 * 2);
        let (mut pkts, pixels) = frame_packets(1, 640, 480);
        assert_eq!(pkts.len(), 453, "1 + 451 + 1 packets as Aravis sends them");
        let trailer = pkts.pop().unwrap();
        pkts[1..].reverse();
        for p in &pkts {
            assert!(r.push(p).is_none());
        }
        let Some(Completed::Frame(i)) = r.push(&trailer) else {
            panic!()
        };
        let f = r.frame(i);
        assert!(f.complete);
        assert_eq!(&f.data[..f.size], &pixels[..]);
        assert_eq!(
            (f.leader.width, f.leader.height, f.leader.timestamp),
            (640, 480, 42)
        );
        // Loss: drop payload packets 10..=12 and 300.
        let (pkts, _) = frame_packets(2, 640, 480);
        let mut done = None;
        for (k, p) in pkts.iter().enumerate() {
            if (10..=12).contains(&k) || k == 300 {
                continue;
            }
            done = r.push(p).or(done);
        }
        let Some(Completed::Frame(i)) = done else {
            panic!("{done:?}")
        };
        let f = r.frame(i);
        assert!(!f.complete);
        assert_eq!(f.missing, 4);
        assert_eq!(r.stats.incomplete_frames, 1);
        assert_eq!(r.stats.missing_packets, 4);
    }

    #[test]
    fn missing_trailer_is_detected_by_the_next_leader_and_ranges_are_listed() {
        let mut r = Reassembler::new(1364, 64 * 64 * 2);
        let (mut a, _) = frame_packets(5, 64, 64);
        a.pop();
        a.remove(2);
        for p in &a {
            r.push(p);
        }
        let mut ranges = vec![];
        r.current().unwrap().missing_ranges(&mut ranges);
        assert_eq!(ranges, vec![(2, 2)]);
        let (b, _) = frame_packets(6, 64, 64);
        assert!(matches!(r.push(&b[0]), Some(Completed::Frame(_))));
        assert_eq!(r.stats.incomplete_frames, 1);
        assert!(r.push(&[1, 2, 3]).is_none());
        assert_eq!(r.stats.bad_packets, 1);
    }

    #[test]
    fn leaders_whose_size_overflows_are_counted_as_bad() {
        let mut r = Reassembler::new(1364, 64 * 64 * 2);
        let (mut pkts, _) = frame_packets(3, 64, 64);
        // Width and height at the leader's body offsets 16 and 20, after
        // the 8-byte header.
        pkts[0][24..28].copy_from_slice(&u32::MAX.to_be_bytes());
        pkts[0][28..32].copy_from_slice(&u32::MAX.to_be_bytes());
        assert!(r.push(&pkts[0]).is_none());
        assert_eq!(r.stats.bad_packets, 1);
        assert!(r.current().is_none(), "no frame opened");
    }

    #[test]
    fn extended_id_headers() {
        let mut p = vec![0, 0, 0, 0, 0x80 | 3, 0, 0, 0];
        p.extend_from_slice(&0x1_0000_0002u64.to_be_bytes());
        p.extend_from_slice(&7u32.to_be_bytes());
        p.extend_from_slice(&[9, 9]);
        let (h, body) = parse(&p).unwrap();
        assert!(h.extended);
        assert_eq!(
            (h.block_id, h.packet_id, h.kind),
            (0x1_0000_0002, 7, Kind::Payload)
        );
        assert_eq!(body, &[9, 9]);
        assert!(parse(&p[..19]).is_none());
    }

    #[test]
    fn held_frames_complete_when_resent_packets_arrive() {
        let mut r = Reassembler::new(1364, 64 * 64 * 2);
        r.set_hold(true);
        let (pkts, pixels) = frame_packets(9, 64, 64);
        let lost = pkts[3].clone();
        for (k, p) in pkts.iter().enumerate() {
            if k == 3 {
                continue;
            }
            let c = r.push(p);
            if k == pkts.len() - 1 {
                assert_eq!(c, Some(Completed::Missing));
            }
        }
        let mut resent = lost.clone();
        resent[0..2].copy_from_slice(&0x0100u16.to_be_bytes());
        let Some(Completed::Frame(i)) = r.push(&resent) else {
            panic!()
        };
        assert!(r.frame(i).complete);
        assert_eq!(&r.frame(i).data[..r.frame(i).size], &pixels[..]);
        assert_eq!(r.stats.resent_packets, 1);
    }
}
