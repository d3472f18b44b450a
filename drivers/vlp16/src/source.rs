//! Live UDP source and loopback replay.
//!
//! The receive socket is made with socket2 so that we can ask for a large
//! `SO_RCVBUF` (the Linux default of ~212 KiB holds only ~170 packets, a
//! quarter of a second: ouster-ros #247) and report what the kernel granted,
//! join a multicast group, and share the port (`SO_REUSEADDR`). A read
//! timeout is a normal event ([`Received::Timeout`]), never an error.

use std::io;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::Path;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use serde::{Deserialize, Serialize};
use socket2::{Domain, Protocol, Socket, Type};
use tokio::net::UdpSocket;

use crate::pcap::CaptureReader;
use crate::position::POSITION_PORT;

/// Socket settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UdpConfig {
    /// Local address to bind (0.0.0.0 for broadcast from the sensor).
    pub bind: IpAddr,
    /// Data port (2368; 0 picks a free port, for tests).
    pub data_port: u16,
    /// Position port (8308; `None` to not listen).
    pub position_port: Option<u16>,
    /// Requested `SO_RCVBUF`.
    pub rcvbuf_bytes: usize,
    /// Multicast group to join, if the sensor sends to one.
    pub multicast_group: Option<Ipv4Addr>,
    /// Local interface address for the multicast join (unspecified: the
    /// kernel's choice by route).
    pub multicast_interface: Ipv4Addr,
    /// Accept datagrams only from this sender address.
    pub source_filter: Option<IpAddr>,
}

impl Default for UdpConfig {
    fn default() -> Self {
        UdpConfig {
            bind: IpAddr::V4(Ipv4Addr::UNSPECIFIED),
            data_port: crate::packet::DATA_PORT,
            position_port: Some(POSITION_PORT),
            rcvbuf_bytes: 4 << 20,
            multicast_group: None,
            multicast_interface: Ipv4Addr::UNSPECIFIED,
            source_filter: None,
        }
    }
}

/// What one receive call produced.
#[derive(Debug)]
pub enum Received<'a> {
    /// A datagram on the data port.
    Data {
        /// Payload.
        payload: &'a [u8],
        /// Sender.
        from: SocketAddr,
        /// Host receive time, ns since the Unix epoch.
        host_ns: i64,
    },
    /// A datagram on the position port.
    Position {
        /// Payload.
        payload: &'a [u8],
        /// Sender.
        from: SocketAddr,
        /// Host receive time, ns since the Unix epoch.
        host_ns: i64,
    },
    /// Nothing arrived within the timeout.
    Timeout,
    /// A datagram from a sender other than the configured source (dropped).
    Filtered(SocketAddr),
}

/// Host time now, ns since the Unix epoch.
pub fn now_ns() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as i64)
        .unwrap_or(0)
}

fn udp_socket(addr: SocketAddr, cfg: &UdpConfig) -> io::Result<(UdpSocket, usize)> {
    let s = Socket::new(Domain::for_address(addr), Type::DGRAM, Some(Protocol::UDP))?;
    s.set_reuse_address(true)?;
    // The kernel may grant less (net.core.rmem_max) or double it (Linux
    // books its overhead); we report what it says.
    let _ = s.set_recv_buffer_size(cfg.rcvbuf_bytes);
    let granted = s.recv_buffer_size().unwrap_or(0);
    s.bind(&addr.into())?;
    if let Some(group) = cfg.multicast_group {
        s.join_multicast_v4(&group, &cfg.multicast_interface)?;
    }
    s.set_nonblocking(true)?;
    Ok((UdpSocket::from_std(s.into())?, granted))
}

/// Receives data and position packets.
pub struct UdpSource {
    cfg: UdpConfig,
    data: UdpSocket,
    position: Option<UdpSocket>,
    data_buf: Box<[u8; 2048]>,
    position_buf: Box<[u8; 2048]>,
    /// `SO_RCVBUF` granted on the data socket.
    pub granted_rcvbuf: usize,
}

impl UdpSource {
    /// Binds the sockets.
    pub fn bind(cfg: UdpConfig) -> io::Result<UdpSource> {
        let (data, granted) = udp_socket(SocketAddr::new(cfg.bind, cfg.data_port), &cfg)?;
        let position = match cfg.position_port {
            Some(p) => Some(udp_socket(SocketAddr::new(cfg.bind, p), &cfg)?.0),
            None => None,
        };
        Ok(UdpSource {
            cfg,
            data,
            position,
            data_buf: Box::new([0; 2048]),
            position_buf: Box::new([0; 2048]),
            granted_rcvbuf: granted,
        })
    }

    /// Where the data socket is bound (tests bind port 0).
    pub fn data_addr(&self) -> io::Result<SocketAddr> {
        self.data.local_addr()
    }

    /// Where the position socket is bound.
    pub fn position_addr(&self) -> Option<SocketAddr> {
        self.position.as_ref().and_then(|s| s.local_addr().ok())
    }

    /// Waits up to `timeout` for the next datagram on either port.
    pub async fn recv(&mut self, timeout: Duration) -> io::Result<Received<'_>> {
        let UdpSource {
            cfg,
            data,
            position,
            data_buf,
            position_buf,
            ..
        } = self;
        let pos_recv = async {
            match position {
                Some(p) => p.recv_from(&mut position_buf[..]).await,
                None => std::future::pending().await,
            }
        };
        let result = tokio::select! {
            r = data.recv_from(&mut data_buf[..]) => r.map(|(n, from)| (true, n, from)),
            r = pos_recv => r.map(|(n, from)| (false, n, from)),
            _ = tokio::time::sleep(timeout) => return Ok(Received::Timeout),
        };
        let (is_data, n, from) = result?;
        if cfg.source_filter.is_some_and(|f| f != from.ip()) {
            return Ok(Received::Filtered(from));
        }
        let host_ns = now_ns();
        Ok(if is_data {
            Received::Data {
                payload: &data_buf[..n],
                from,
                host_ns,
            }
        } else {
            Received::Position {
                payload: &position_buf[..n],
                from,
                host_ns,
            }
        })
    }
}

/// What a replay sent.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct ReplayStats {
    /// Data packets sent.
    pub data: u64,
    /// Position packets sent.
    pub position: u64,
    /// Other datagrams in the file (not sent).
    pub skipped: u64,
}

/// Sends a capture's VLP-16 datagrams to UDP addresses, at the recorded
/// pacing divided by `rate` (`rate <= 0`: as fast as possible).
pub async fn replay(
    path: &Path,
    data_to: SocketAddr,
    position_to: SocketAddr,
    rate: f64,
) -> Result<ReplayStats, crate::pcap::CaptureError> {
    let io_err = |error| crate::pcap::CaptureError::Io {
        path: path.to_path_buf(),
        error,
    };
    let bind: SocketAddr = if data_to.is_ipv4() {
        (Ipv4Addr::UNSPECIFIED, 0).into()
    } else {
        (std::net::Ipv6Addr::UNSPECIFIED, 0).into()
    };
    let sock = UdpSocket::bind(bind).await.map_err(io_err)?;
    let mut reader = CaptureReader::open(path)?;
    let mut buf = Vec::new();
    let mut stats = ReplayStats::default();
    let start = Instant::now();
    let mut first: Option<Duration> = None;
    while let Some(d) = reader.next_datagram(&mut buf) {
        let d = d?;
        let to = if d.dst_port == POSITION_PORT {
            position_to
        } else if buf.len() == crate::packet::DATA_PACKET_LEN {
            data_to
        } else {
            stats.skipped += 1;
            continue;
        };
        if rate > 0.0 {
            let t0 = *first.get_or_insert(d.time);
            let due = start + d.time.saturating_sub(t0).div_f64(rate);
            tokio::time::sleep_until(due.into()).await;
        }
        sock.send_to(&buf, to).await.map_err(io_err)?;
        if to == position_to {
            stats.position += 1;
        } else {
            stats.data += 1;
        }
    }
    stats.skipped += reader.skipped;
    Ok(stats)
}
