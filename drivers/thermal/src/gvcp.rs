//! GVCP, the GigE Vision control protocol (UDP 3956): commands and acks
//! as pure functions over byte buffers. Headers are big-endian.
//!
//! | item | layout |
//! |---|---|
//! | command header | u8 0x42, u8 flags (0x01 ack required, 0x10 broadcast ack), u16 command, u16 length, u16 req_id |
//! | ack header | u16 status, u16 ack command, u16 length, u16 ack_id (= req_id) |

/// The camera's GVCP port.
pub const GVCP_PORT: u16 = 3956;
/// Largest READMEM/WRITEMEM chunk (Aravis uses 512).
pub const MEM_CHUNK: usize = 512;

/// GVCP commands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u16)]
pub enum Command {
    /// Who is there?
    Discovery = 0x0002,
    /// Re-send stream packets.
    PacketResend = 0x0040,
    /// Read registers.
    ReadReg = 0x0080,
    /// Write registers.
    WriteReg = 0x0082,
    /// Read memory.
    ReadMem = 0x0084,
    /// Write memory.
    WriteMem = 0x0086,
}

/// Ack code of PENDING_ACK: the device needs more time.
pub const PENDING_ACK: u16 = 0x0089;

/// GVCP status codes as typed errors.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Status {
    /// 0x8001
    #[error("not implemented")]
    NotImplemented,
    /// 0x8002
    #[error("invalid parameter")]
    InvalidParameter,
    /// 0x8003
    #[error("invalid address")]
    InvalidAddress,
    /// 0x8004
    #[error("write protect")]
    WriteProtect,
    /// 0x8005
    #[error("bad alignment")]
    BadAlignment,
    /// 0x8006: another host holds the control channel.
    #[error("access denied (another host has control)")]
    AccessDenied,
    /// 0x8007
    #[error("busy")]
    Busy,
    /// 0x800C
    #[error("packet unavailable")]
    PacketUnavailable,
    /// Anything else.
    #[error("status {0:#06x}")]
    Other(u16),
}

impl Status {
    /// `None` for success (0).
    pub fn from_code(c: u16) -> Option<Status> {
        Some(match c {
            0 => return None,
            0x8001 => Status::NotImplemented,
            0x8002 => Status::InvalidParameter,
            0x8003 => Status::InvalidAddress,
            0x8004 => Status::WriteProtect,
            0x8005 => Status::BadAlignment,
            0x8006 => Status::AccessDenied,
            0x8007 => Status::Busy,
            0x800C => Status::PacketUnavailable,
            x => Status::Other(x),
        })
    }
}

/// Appends a command header and payload to `out` (cleared first).
pub fn command(cmd: Command, flags: u8, req_id: u16, payload: &[u8], out: &mut Vec<u8>) {
    out.clear();
    out.push(0x42);
    out.push(flags);
    out.extend_from_slice(&(cmd as u16).to_be_bytes());
    out.extend_from_slice(&(payload.len() as u16).to_be_bytes());
    out.extend_from_slice(&req_id.to_be_bytes());
    out.extend_from_slice(payload);
}

/// READREG of several addresses.
pub fn readreg(req_id: u16, addrs: &[u32], out: &mut Vec<u8>) {
    let p: Vec<u8> = addrs.iter().flat_map(|a| a.to_be_bytes()).collect();
    command(Command::ReadReg, 0x01, req_id, &p, out);
}

/// WRITEREG of (address, value) pairs.
pub fn writereg(req_id: u16, pairs: &[(u32, u32)], out: &mut Vec<u8>) {
    let p: Vec<u8> = pairs
        .iter()
        .flat_map(|(a, v)| [a.to_be_bytes(), v.to_be_bytes()])
        .flatten()
        .collect();
    command(Command::WriteReg, 0x01, req_id, &p, out);
}

/// READMEM of `count` bytes (a multiple of 4, ≤ 512).
pub fn readmem(req_id: u16, addr: u32, count: u16, out: &mut Vec<u8>) {
    let mut p = addr.to_be_bytes().to_vec();
    p.extend_from_slice(&0u16.to_be_bytes());
    p.extend_from_slice(&count.to_be_bytes());
    command(Command::ReadMem, 0x01, req_id, &p, out);
}

/// WRITEMEM of `data` (a multiple of 4, ≤ 512).
pub fn writemem(req_id: u16, addr: u32, data: &[u8], out: &mut Vec<u8>) {
    let mut p = addr.to_be_bytes().to_vec();
    p.extend_from_slice(data);
    command(Command::WriteMem, 0x01, req_id, &p, out);
}

/// PACKETRESEND for packets `first..=last` of `block_id` (no ack).
pub fn packet_resend(req_id: u16, block_id: u16, first: u32, last: u32, out: &mut Vec<u8>) {
    let mut p = (block_id as u32).to_be_bytes().to_vec();
    p.extend_from_slice(&(first & 0xFF_FFFF).to_be_bytes());
    p.extend_from_slice(&(last & 0xFF_FFFF).to_be_bytes());
    command(Command::PacketResend, 0x00, req_id, &p, out);
}

/// DISCOVERY (broadcast ack allowed).
pub fn discovery(req_id: u16, out: &mut Vec<u8>) {
    command(Command::Discovery, 0x11, req_id, &[], out);
}

/// A parsed ack header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Ack<'a> {
    /// Raw status (0 = success).
    pub status: u16,
    /// Ack command code.
    pub command: u16,
    /// Request id it answers.
    pub ack_id: u16,
    /// Payload after the header.
    pub payload: &'a [u8],
}

/// Parses an ack; `None` when too short or the length field lies.
pub fn parse_ack(b: &[u8]) -> Option<Ack<'_>> {
    if b.len() < 8 {
        return None;
    }
    let status = u16::from_be_bytes([b[0], b[1]]);
    let command = u16::from_be_bytes([b[2], b[3]]);
    let len = u16::from_be_bytes([b[4], b[5]]) as usize;
    let ack_id = u16::from_be_bytes([b[6], b[7]]);
    let payload = b.get(8..8 + len)?;
    Some(Ack {
        status,
        command,
        ack_id,
        payload,
    })
}

/// Identity from a DISCOVERY ack (bootstrap 0x00–0xF7).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct DeviceInfo {
    /// Current IPv4.
    pub ip: std::net::Ipv4Addr,
    /// Manufacturer name.
    pub manufacturer: String,
    /// Model name.
    pub model: String,
    /// Serial number.
    pub serial: String,
    /// User-defined name.
    pub user_name: String,
}

fn cstr(b: &[u8]) -> String {
    let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
    String::from_utf8_lossy(&b[..end]).trim().to_string()
}

/// Parses the DISCOVERY ack payload.
pub fn parse_discovery(p: &[u8]) -> Option<DeviceInfo> {
    if p.len() < 0xF8 {
        return None;
    }
    Some(DeviceInfo {
        ip: std::net::Ipv4Addr::new(p[0x24], p[0x25], p[0x26], p[0x27]),
        manufacturer: cstr(&p[0x48..0x68]),
        model: cstr(&p[0x68..0x88]),
        serial: cstr(&p[0xD8..0xE8]),
        user_name: cstr(&p[0xE8..0xF8]),
    })
}

/// Bootstrap register addresses used by the client.
pub mod reg {
    /// First XML URL (512 bytes).
    pub const XML_URL: u32 = 0x0200;
    /// GVCP capability bits.
    pub const GVCP_CAPABILITY: u32 = 0x0934;
    /// Heartbeat timeout, ms.
    pub const HEARTBEAT_TIMEOUT: u32 = 0x0938;
    /// Control channel privilege.
    pub const CCP: u32 = 0x0A00;
    /// Stream channel 0 host port.
    pub const SC0_PORT: u32 = 0x0D00;
    /// Stream channel 0 packet size.
    pub const SC0_PACKET_SIZE: u32 = 0x0D04;
    /// Stream channel 0 packet delay.
    pub const SC0_DELAY: u32 = 0x0D08;
    /// Stream channel 0 destination address.
    pub const SC0_DEST: u32 = 0x0D18;
    /// Capability bit: PACKETRESEND supported.
    pub const CAP_RESEND: u32 = 1 << 2;
    /// Capability bit: PENDING_ACK supported.
    pub const CAP_PENDING_ACK: u32 = 1 << 5;
}

/// Parses the XML URL `Local:<file>;<addr hex>;<len hex>`.
pub fn parse_local_url(url: &str) -> Option<(String, u32, u32)> {
    let rest = url.trim_end_matches('\0').trim().strip_prefix("Local:")?;
    let rest = rest.trim_start_matches('/');
    let mut it = rest.split(';');
    let name = it.next()?.to_string();
    let addr = u32::from_str_radix(it.next()?.trim().trim_start_matches("0x"), 16).ok()?;
    let len = u32::from_str_radix(it.next()?.trim().trim_start_matches("0x"), 16).ok()?;
    Some((name, addr, len))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_and_acks() {
        let mut out = vec![];
        discovery(1, &mut out);
        assert_eq!(out, [0x42, 0x11, 0x00, 0x02, 0x00, 0x00, 0x00, 0x01]);
        readreg(7, &[0x0A00, 0x0938], &mut out);
        assert_eq!(&out[..8], &[0x42, 0x01, 0x00, 0x80, 0x00, 0x08, 0x00, 0x07]);
        let ack = [0x80, 0x06, 0x00, 0x83, 0x00, 0x04, 0x00, 0x07, 0, 0, 0, 0];
        let a = parse_ack(&ack).unwrap();
        assert_eq!(Status::from_code(a.status), Some(Status::AccessDenied));
        assert_eq!((a.command, a.ack_id, a.payload.len()), (0x83, 7, 4));
        assert!(
            parse_ack(&ack[..10]).is_none(),
            "length field longer than the datagram"
        );
    }

    #[test]
    fn xml_urls() {
        assert_eq!(
            parse_local_url("Local:arv-fake-camera.xml;10000;3e67\0\0"),
            Some(("arv-fake-camera.xml".into(), 0x10000, 0x3e67))
        );
        assert_eq!(
            parse_local_url("local:x.zip;0x8000;0x100"),
            None,
            "scheme is case-sensitive per the standard"
        );
        assert_eq!(
            parse_local_url("Local:FLIR.zip;0x80000;0x1F00"),
            Some(("FLIR.zip".into(), 0x80000, 0x1f00))
        );
    }
}
