//! The GigE Vision client (pure Rust over tokio UDP): discovery, register
//! and memory access with request ids, retries and PENDING_ACK, the control
//! channel privilege held by a heartbeat, the GenICam XML, and the GVSP
//! stream.

use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use socket2::{Domain, Protocol, Socket, Type};
use tokio::net::UdpSocket;
use tokio::sync::Mutex;
use tokio::task::JoinHandle;

use crate::genicam::{Feature, GenApi, GenApiError, RegAccess, unzip_xml};
use crate::gvcp::{self, DeviceInfo, GVCP_PORT, MEM_CHUNK, PENDING_ACK, Status, reg};
use crate::gvsp::{Completed, Reassembler, StreamStats};

/// Errors of the GigE Vision client.
#[derive(Debug, thiserror::Error)]
pub enum GigeError {
    /// Socket error (in the message, not a source: printed once).
    #[error("GVCP socket: {0}")]
    Io(std::io::Error),
    /// No answer after all retries.
    #[error("camera {0} did not answer")]
    Timeout(SocketAddr),
    /// The camera answered with an error status.
    #[error("camera refused: {0}")]
    Status(Status),
    /// Another host holds the control channel.
    #[error("another host controls the camera")]
    ControlDenied,
    /// A malformed ack.
    #[error("malformed GVCP ack")]
    Malformed,
    /// The GenICam description.
    #[error(transparent)]
    GenApi(#[from] GenApiError),
    /// The XML URL is not a `Local:` one.
    #[error("unsupported GenICam XML location `{0}`")]
    XmlUrl(String),
    /// A memory read longer than any camera's XML or register: the length
    /// came from the camera (its XML URL or description) and is not
    /// trusted to size an allocation.
    #[error("camera memory read of {0} bytes at once (at most {MAX_READ_MEM})")]
    TooLong(usize),
}

impl From<std::io::Error> for GigeError {
    fn from(e: std::io::Error) -> GigeError {
        GigeError::Io(e)
    }
}

/// The longest READMEM sequence [`GvcpClient::read_mem`] makes: far above
/// any GenICam XML (a FLIR A655sc's zipped XML is tens of kilobytes).
pub const MAX_READ_MEM: usize = 16 << 20;

/// GVCP over one UDP socket: one request in flight at a time.
pub struct GvcpClient {
    sock: UdpSocket,
    peer: SocketAddr,
    req_id: u16,
    tx: Vec<u8>,
    rx: Vec<u8>,
    /// Time per attempt.
    pub timeout: Duration,
    /// Attempts per request.
    pub retries: u32,
}

impl GvcpClient {
    /// A socket talking to `peer` (port 3956 if 0).
    pub async fn connect(mut peer: SocketAddr) -> Result<GvcpClient, GigeError> {
        if peer.port() == 0 {
            peer.set_port(GVCP_PORT);
        }
        let bind: SocketAddr = if peer.is_ipv4() {
            (Ipv4Addr::UNSPECIFIED, 0).into()
        } else {
            "[::]:0".parse().unwrap_or(peer)
        };
        let sock = UdpSocket::bind(bind).await?;
        sock.connect(peer).await?;
        Ok(GvcpClient {
            sock,
            peer,
            req_id: 0,
            tx: Vec::with_capacity(600),
            rx: vec![0; 2048],
            timeout: Duration::from_millis(500),
            retries: 5,
        })
    }

    /// The local address the camera sees (for the stream destination).
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.sock.local_addr()
    }

    fn next_id(&mut self) -> u16 {
        self.req_id = self.req_id.wrapping_add(1);
        if self.req_id == 0 {
            self.req_id = 1;
        }
        self.req_id
    }

    /// Sends the command in `self.tx` and returns the ack payload.
    async fn transact(&mut self, req_id: u16) -> Result<Vec<u8>, GigeError> {
        // An ICMP "port unreachable" (nobody at the camera's address) is
        // the same as no answer: retry, then time out.
        let refused = |e: &std::io::Error| e.kind() == std::io::ErrorKind::ConnectionRefused;
        for _ in 0..self.retries.max(1) {
            match self.sock.send(&self.tx).await {
                Err(e) if refused(&e) => {
                    tokio::time::sleep(self.timeout).await;
                    continue;
                }
                r => r?,
            };
            let mut deadline = tokio::time::Instant::now() + self.timeout;
            loop {
                let n = match tokio::time::timeout_at(deadline, self.sock.recv(&mut self.rx)).await
                {
                    Err(_) => break,
                    Ok(Err(e)) if refused(&e) => {
                        tokio::time::sleep_until(deadline).await;
                        break;
                    }
                    Ok(r) => r?,
                };
                let Some(ack) = gvcp::parse_ack(&self.rx[..n]) else {
                    continue;
                };
                if ack.ack_id != req_id {
                    continue; // a late answer to an earlier attempt
                }
                if ack.command == PENDING_ACK {
                    // The device asks for more time: u16 reserved, u16 ms.
                    let ms = ack
                        .payload
                        .get(2..4)
                        .map_or(0, |b| u16::from_be_bytes([b[0], b[1]]));
                    deadline = tokio::time::Instant::now()
                        + Duration::from_millis(ms as u64)
                        + self.timeout;
                    continue;
                }
                if let Some(s) = Status::from_code(ack.status) {
                    return Err(GigeError::Status(s));
                }
                return Ok(ack.payload.to_vec());
            }
        }
        Err(GigeError::Timeout(self.peer))
    }

    /// READREG of one register.
    pub async fn read_reg(&mut self, addr: u32) -> Result<u32, GigeError> {
        let id = self.next_id();
        gvcp::readreg(id, &[addr], &mut self.tx);
        let p = self.transact(id).await?;
        let b = p.get(..4).ok_or(GigeError::Malformed)?;
        Ok(u32::from_be_bytes([b[0], b[1], b[2], b[3]]))
    }

    /// WRITEREG of one register.
    pub async fn write_reg(&mut self, addr: u32, value: u32) -> Result<(), GigeError> {
        let id = self.next_id();
        gvcp::writereg(id, &[(addr, value)], &mut self.tx);
        self.transact(id).await.map(|_| ())
    }

    /// READMEM of up to [`MAX_READ_MEM`] bytes, in ≤ 512-byte aligned
    /// chunks.
    pub async fn read_mem(&mut self, addr: u32, len: usize) -> Result<Vec<u8>, GigeError> {
        if len > MAX_READ_MEM {
            return Err(GigeError::TooLong(len));
        }
        let mut out = Vec::with_capacity(len);
        let mut a = addr;
        while out.len() < len {
            let want = (len - out.len()).min(MEM_CHUNK);
            let count = want.div_ceil(4) * 4;
            let id = self.next_id();
            gvcp::readmem(id, a, count as u16, &mut self.tx);
            let p = self.transact(id).await?;
            let data = p.get(4..4 + want).ok_or(GigeError::Malformed)?;
            out.extend_from_slice(data);
            a += count as u32;
        }
        Ok(out)
    }

    /// WRITEMEM (data padded to a multiple of 4 by the caller).
    pub async fn write_mem(&mut self, addr: u32, data: &[u8]) -> Result<(), GigeError> {
        for (i, chunk) in data.chunks(MEM_CHUNK).enumerate() {
            let id = self.next_id();
            gvcp::writemem(id, addr + (i * MEM_CHUNK) as u32, chunk, &mut self.tx);
            self.transact(id).await?;
        }
        Ok(())
    }

    /// PACKETRESEND (no ack).
    pub async fn packet_resend(
        &mut self,
        block_id: u16,
        first: u32,
        last: u32,
    ) -> Result<(), GigeError> {
        let id = self.next_id();
        gvcp::packet_resend(id, block_id, first, last, &mut self.tx);
        self.sock.send(&self.tx).await?;
        Ok(())
    }
}

/// Unicast discovery of the camera at `addr`.
pub async fn discover(addr: SocketAddr) -> Result<DeviceInfo, GigeError> {
    let mut c = GvcpClient::connect(addr).await?;
    let id = c.next_id();
    gvcp::discovery(id, &mut c.tx);
    let p = c.transact(id).await?;
    gvcp::parse_discovery(&p).ok_or(GigeError::Malformed)
}

/// A camera under our control.
pub struct Camera {
    gvcp: Arc<Mutex<GvcpClient>>,
    /// The device description.
    pub genapi: GenApi,
    /// The GenICam XML as fetched from the camera.
    pub xml: String,
    /// Identity.
    pub info: DeviceInfo,
    /// GVCP capability bits.
    pub capabilities: u32,
    /// Heartbeat timeout the camera applies, ms.
    pub heartbeat_timeout_ms: u32,
    control_lost: Arc<AtomicBool>,
    heartbeat: JoinHandle<()>,
}

impl Camera {
    /// Discovers, takes the control channel privilege, starts the
    /// heartbeat and fetches the GenICam XML.
    pub async fn open(addr: SocketAddr) -> Result<Camera, GigeError> {
        let info = discover(addr).await?;
        let mut c = GvcpClient::connect(addr).await?;
        match c.write_reg(reg::CCP, 0x2).await {
            Ok(()) => {}
            // A real camera answers ACCESS_DENIED; Aravis' fake stays silent.
            Err(GigeError::Status(Status::AccessDenied)) | Err(GigeError::Timeout(_)) => {
                return Err(GigeError::ControlDenied);
            }
            Err(e) => return Err(e),
        }
        let heartbeat_timeout_ms = c
            .read_reg(reg::HEARTBEAT_TIMEOUT)
            .await
            .unwrap_or(3000)
            .max(500);
        let capabilities = c.read_reg(reg::GVCP_CAPABILITY).await.unwrap_or(0);
        let url_bytes = c.read_mem(reg::XML_URL, 512).await?;
        let url = String::from_utf8_lossy(&url_bytes)
            .trim_end_matches('\0')
            .to_string();
        let (name, xml_addr, xml_len) =
            gvcp::parse_local_url(&url).ok_or_else(|| GigeError::XmlUrl(url.clone()))?;
        let raw = c.read_mem(xml_addr, xml_len as usize).await?;
        let xml = if name.to_ascii_lowercase().ends_with(".zip") {
            unzip_xml(&raw)?
        } else {
            String::from_utf8_lossy(&raw)
                .trim_end_matches('\0')
                .to_string()
        };
        let genapi = GenApi::parse(&xml)?;
        let xml_text = xml;
        let gvcp = Arc::new(Mutex::new(c));
        let control_lost = Arc::new(AtomicBool::new(false));
        // Heartbeat at a third of the timeout: two can be lost in a row.
        let period = Duration::from_millis(heartbeat_timeout_ms as u64 / 3);
        let heartbeat = tokio::spawn({
            let gvcp = gvcp.clone();
            let lost = control_lost.clone();
            async move {
                let mut t = tokio::time::interval(period);
                loop {
                    t.tick().await;
                    let r = gvcp.lock().await.read_reg(reg::CCP).await;
                    match r {
                        Ok(v) if v & 0x3 != 0 => lost.store(false, Ordering::Relaxed),
                        Ok(_) | Err(_) => {
                            if !lost.swap(true, Ordering::Relaxed) {
                                tracing::warn!("camera control channel lost");
                            }
                        }
                    }
                }
            }
        });
        Ok(Camera {
            gvcp,
            genapi,
            xml: xml_text,
            info,
            capabilities,
            heartbeat_timeout_ms,
            control_lost,
            heartbeat,
        })
    }

    /// Whether the heartbeat found the privilege gone.
    pub fn control_lost(&self) -> bool {
        self.control_lost.load(Ordering::Relaxed)
    }

    async fn read_access(&self, r: &RegAccess) -> Result<Vec<u8>, GigeError> {
        let mut g = self.gvcp.lock().await;
        if r.len == 4 && r.addr.is_multiple_of(4) && r.big_endian {
            Ok(g.read_reg(r.addr as u32).await?.to_be_bytes().to_vec())
        } else {
            g.read_mem(r.addr as u32, r.len as usize).await
        }
    }

    async fn write_access(&self, r: &RegAccess, bytes: &[u8]) -> Result<(), GigeError> {
        let mut g = self.gvcp.lock().await;
        // WRITEREG carries big-endian words: use it for aligned big-endian
        // registers, WRITEMEM (raw bytes) for anything else.
        if bytes.len() == 4 && r.addr.is_multiple_of(4) && r.big_endian {
            let v = u32::from_be_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]);
            g.write_reg(r.addr as u32, v).await
        } else {
            g.write_mem(r.addr as u32, bytes).await
        }
    }

    fn reg_bytes(r: &RegAccess, word_be: Vec<u8>) -> Vec<u8> {
        word_be.into_iter().take(r.len as usize).collect()
    }

    /// Reads an integer feature.
    pub async fn get_int(&self, name: &str) -> Result<i64, GigeError> {
        match self.genapi.feature(name)? {
            Feature::Int(r) | Feature::Enum(r, _) => {
                Ok(r.decode_int(&Self::reg_bytes(&r, self.read_access(&r).await?)))
            }
            Feature::Const(v) => Ok(v as i64),
            _ => Err(GenApiError::Malformed {
                name: name.into(),
                what: "is not an integer".into(),
            }
            .into()),
        }
    }

    /// Writes an integer feature.
    pub async fn set_int(&self, name: &str, v: i64) -> Result<(), GigeError> {
        match self.genapi.feature(name)? {
            Feature::Int(r) | Feature::Enum(r, _) => self.write_int(&r, v).await,
            _ => Err(GenApiError::Malformed {
                name: name.into(),
                what: "is not a writable integer".into(),
            }
            .into()),
        }
    }

    async fn write_int(&self, r: &RegAccess, v: i64) -> Result<(), GigeError> {
        let old = if r.mask.is_some() {
            self.read_access(r).await?
        } else {
            vec![]
        };
        self.write_access(r, &r.encode_int(v, &old)).await
    }

    /// Sets an enumeration by entry name.
    pub async fn set_enum(&self, name: &str, entry: &str) -> Result<(), GigeError> {
        let (r, v) = self.genapi.enum_entry(name, entry)?;
        self.write_int(&r, v).await
    }

    /// Reads an enumeration's entry name.
    pub async fn get_enum(&self, name: &str) -> Result<String, GigeError> {
        let Feature::Enum(r, entries) = self.genapi.feature(name)? else {
            return Err(GenApiError::Malformed {
                name: name.into(),
                what: "is not an Enumeration".into(),
            }
            .into());
        };
        let v = r.decode_int(&Self::reg_bytes(&r, self.read_access(&r).await?));
        Ok(entries
            .into_iter()
            .find(|e| e.1 == v)
            .map(|e| e.0)
            .unwrap_or_else(|| v.to_string()))
    }

    /// Runs a command feature.
    pub async fn execute(&self, name: &str) -> Result<(), GigeError> {
        match self.genapi.feature(name)? {
            Feature::Command(r, v) => self.write_int(&r, v).await,
            _ => Err(GenApiError::Malformed {
                name: name.into(),
                what: "is not a Command".into(),
            }
            .into()),
        }
    }

    /// Writes a float feature (FloatReg, or an integer register).
    pub async fn set_float(&self, name: &str, v: f64) -> Result<(), GigeError> {
        match self.genapi.feature(name)? {
            Feature::Float(r) if r.float => self.write_access(&r, &r.encode_float(v)).await,
            Feature::Float(r) | Feature::Int(r) => self.write_int(&r, v.round() as i64).await,
            _ => Err(GenApiError::Malformed {
                name: name.into(),
                what: "is not a writable number".into(),
            }
            .into()),
        }
    }

    /// Selects the FLIR frame rate (IRFrameRate: index 0 = 50 Hz, 1 = 25,
    /// 2 = 12.5, 3 = 6.25, 4 = 3.12; FLIR SC65x/A65x driver). Accepts the
    /// feature as an Enumeration or an Integer.
    pub async fn set_frame_rate_hz(&self, hz: f64) -> Result<(), GigeError> {
        const RATES: [f64; 5] = [50.0, 25.0, 12.5, 6.25, 3.12];
        let Some(index) = RATES.iter().position(|r| (r - hz).abs() < 0.01) else {
            return Err(GenApiError::Malformed {
                name: "IRFrameRate".into(),
                what: format!("{hz} Hz is not one of {RATES:?}"),
            }
            .into());
        };
        self.set_int("IRFrameRate", index as i64).await
    }

    /// Opens the stream channel towards a local UDP socket with a large
    /// receive buffer.
    pub async fn open_stream(
        &self,
        packet_size: u32,
        rcvbuf: usize,
        max_frame_bytes: usize,
    ) -> Result<GvspStream, GigeError> {
        let local_ip = match self.gvcp.lock().await.local_addr()?.ip() {
            IpAddr::V4(a) if !a.is_unspecified() => a,
            _ => Ipv4Addr::LOCALHOST,
        };
        let s = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP))?;
        let _ = s.set_recv_buffer_size(rcvbuf);
        let granted_rcvbuf = s.recv_buffer_size().unwrap_or(0);
        s.bind(&SocketAddr::from((local_ip, 0)).into())?;
        s.set_nonblocking(true)?;
        let sock = UdpSocket::from_std(s.into())?;
        let port = sock.local_addr()?.port();
        let scps = {
            let mut g = self.gvcp.lock().await;
            g.write_reg(reg::SC0_PACKET_SIZE, packet_size & 0xFFFF)
                .await?;
            g.write_reg(reg::SC0_DEST, u32::from(local_ip)).await?;
            g.write_reg(reg::SC0_PORT, port as u32).await?;
            g.read_reg(reg::SC0_PACKET_SIZE)
                .await
                .map(|v| v & 0xFFFF)
                .unwrap_or(packet_size)
        };
        let payload = (scps as usize).saturating_sub(36).max(64);
        Ok(GvspStream {
            sock,
            reasm: Reassembler::new(payload, max_frame_bytes),
            buf: vec![0; 9000],
            gvcp: self.gvcp.clone(),
            resend: self.capabilities & reg::CAP_RESEND != 0,
            resends: 0,
            granted_rcvbuf,
        })
    }

    /// Releases the control channel and stops the heartbeat.
    pub async fn close(self) -> Result<(), GigeError> {
        self.heartbeat.abort();
        // Wait until the heartbeat task is gone so that it cannot re-read
        // the privilege after we released it.
        while !self.heartbeat.is_finished() {
            tokio::task::yield_now().await;
        }
        self.gvcp.lock().await.write_reg(reg::CCP, 0).await
    }
}

impl Drop for Camera {
    fn drop(&mut self) {
        self.heartbeat.abort();
    }
}

/// The receive side of the stream channel.
pub struct GvspStream {
    sock: UdpSocket,
    reasm: Reassembler,
    buf: Vec<u8>,
    gvcp: Arc<Mutex<GvcpClient>>,
    resend: bool,
    /// PACKETRESEND requests sent.
    pub resends: u64,
    /// `SO_RCVBUF` granted.
    pub granted_rcvbuf: usize,
}

impl GvspStream {
    /// Counters.
    pub fn stats(&self) -> StreamStats {
        self.reasm.stats
    }

    /// Waits for the next frame (complete or not — see its `complete`);
    /// `None` on timeout. Where the camera supports PACKETRESEND, a frame
    /// missing packets at its trailer is held for up to `RESEND_WAIT` while
    /// the missing ranges are requested again.
    pub async fn next_frame(
        &mut self,
        timeout: Duration,
    ) -> Result<Option<&crate::gvsp::FrameBuf>, GigeError> {
        const RESEND_WAIT: Duration = Duration::from_millis(30);
        self.reasm.set_hold(self.resend);
        let mut deadline = tokio::time::Instant::now() + timeout;
        let mut missing = Vec::new();
        let mut holding = false;
        loop {
            let n = match tokio::time::timeout_at(deadline, self.sock.recv(&mut self.buf)).await {
                Err(_) if holding => match self.reasm.abandon() {
                    Some(Completed::Frame(i)) => return Ok(Some(self.reasm.frame(i))),
                    _ => return Ok(None),
                },
                Err(_) => return Ok(None),
                Ok(r) => r?,
            };
            match self.reasm.push(&self.buf[..n]) {
                Some(Completed::Frame(i)) => return Ok(Some(self.reasm.frame(i))),
                Some(Completed::Missing) => {
                    if let Some(f) = self.reasm.current() {
                        f.missing_ranges(&mut missing);
                        let block = f.block_id as u16;
                        let mut g = self.gvcp.lock().await;
                        for &(a, b) in &missing {
                            g.packet_resend(block, a, b).await?;
                            self.resends += 1;
                        }
                    }
                    holding = true;
                    deadline = deadline.min(tokio::time::Instant::now() + RESEND_WAIT);
                }
                None => {}
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A one-shot GVCP responder: ignores the first request (a lost
    /// datagram), answers the retry with PENDING_ACK, then with the ack.
    #[tokio::test]
    async fn retries_and_pending_ack() {
        let dev = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let addr = dev.local_addr().unwrap();
        let server = tokio::spawn(async move {
            let mut b = [0u8; 600];
            let (_, _) = dev.recv_from(&mut b).await.unwrap(); // dropped
            let (n, peer) = dev.recv_from(&mut b).await.unwrap();
            assert_eq!(n, 12, "READREG of one address");
            let id = [b[6], b[7]];
            let pending = [0, 0, 0x00, 0x89, 0, 4, id[0], id[1], 0, 0, 0x01, 0xF4]; // 500 ms more
            dev.send_to(&pending, peer).await.unwrap();
            tokio::time::sleep(Duration::from_millis(300)).await;
            let ack = [0, 0, 0x00, 0x81, 0, 4, id[0], id[1], 0x12, 0x34, 0x56, 0x78];
            dev.send_to(&ack, peer).await.unwrap();
            // A refusal for the next request.
            let (_, peer) = dev.recv_from(&mut b).await.unwrap();
            let id = [b[6], b[7]];
            let denied = [0x80, 0x06, 0x00, 0x83, 0, 4, id[0], id[1], 0, 0, 0, 0];
            dev.send_to(&denied, peer).await.unwrap();
        });
        let mut c = GvcpClient::connect(addr).await.unwrap();
        c.timeout = Duration::from_millis(200);
        assert_eq!(
            c.read_reg(0x0A00).await.unwrap(),
            0x1234_5678,
            "PENDING_ACK extended the wait past 200 ms"
        );
        assert!(matches!(
            c.write_reg(0x0A00, 2).await,
            Err(GigeError::Status(Status::AccessDenied))
        ));
        server.await.unwrap();
        c.retries = 2;
        let r = c.read_reg(0).await;
        assert!(
            matches!(r, Err(GigeError::Timeout(_))),
            "nobody answers any more: {r:?}"
        );
    }

    /// A length the camera gave (its XML URL says 4 GB) is refused before
    /// anything is allocated or asked for; the camera sees no request.
    #[tokio::test]
    async fn a_camera_given_length_over_the_limit_is_refused() {
        let dev = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let mut c = GvcpClient::connect(dev.local_addr().unwrap())
            .await
            .unwrap();
        let r = c.read_mem(0x1_0000, u32::MAX as usize).await;
        assert!(
            matches!(r, Err(GigeError::TooLong(n)) if n == u32::MAX as usize),
            "{r:?}"
        );
        let mut b = [0u8; 16];
        assert!(dev.try_recv_from(&mut b).is_err(), "a request was sent");
    }
}
