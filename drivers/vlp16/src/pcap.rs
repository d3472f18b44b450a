//! pcap / pcapng replay and recording of the raw UDP payloads.
//!
//! Headers are parsed with etherparse (Ethernet, VLAN, Linux SLL, raw IPv4
//! or IPv6, BSD loopback), never skipped at a fixed 42-byte offset, so that
//! captures from `tcpdump -i any`, IPv6 or tagged networks replay too.
//! Recordings are classic pcap with synthesised Ethernet/IPv4/UDP headers
//! (the receive socket only sees payloads), readable by Wireshark and
//! VeloView, and rotated by size.

use std::fs::File;
use std::io::{BufReader, BufWriter, Read};
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::{Path, PathBuf};
use std::time::Duration;

use etherparse::{EtherType, LaxNetSlice, LaxSlicedPacket, TransportSlice};
use pcap_file::pcap::{PcapHeader, PcapPacket, PcapReader, PcapWriter};
use pcap_file::pcapng::{Block, PcapNgReader};
use pcap_file::{DataLink, TsResolution};

/// Errors reading or writing captures.
#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    /// Opening or reading the file.
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        error: std::io::Error,
    },
    /// The pcap structure is broken.
    #[error("{path}: {}", with_causes(error))]
    Pcap {
        /// The file.
        path: PathBuf,
        /// pcap-file's error.
        error: pcap_file::PcapError,
    },
}

/// pcap-file's message and its causes ("Error reading bytes" alone does not
/// say which): the chain is printed here, not exposed as a source, so that
/// a caller printing the chain does not print it twice.
fn with_causes(e: &pcap_file::PcapError) -> String {
    let mut s = e.to_string();
    let mut cause = std::error::Error::source(e);
    while let Some(c) = cause {
        s += &format!(": {c}");
        cause = c.source();
    }
    s
}

/// One UDP datagram from a capture; the payload is in the caller's buffer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Datagram {
    /// Capture time since the Unix epoch.
    pub time: Duration,
    /// Sender.
    pub src: SocketAddr,
    /// Destination port (2368 data, 8308 position).
    pub dst_port: u16,
    /// Payload length (in the buffer passed to `next_datagram`).
    pub len: usize,
}

enum Inner {
    Pcap(PcapReader<BufReader<File>>, DataLink),
    /// pcapng and the link types of the interfaces seen so far (kept here
    /// because the reader's own list cannot be read while a block borrows it).
    Ng(PcapNgReader<BufReader<File>>, Vec<DataLink>),
}

/// Reads UDP datagrams from a pcap or pcapng file.
pub struct CaptureReader {
    path: PathBuf,
    inner: Inner,
    /// Frames that were not UDP over IP (ARP, TCP, truncated...), skipped.
    pub skipped: u64,
}

/// Extracts the UDP payload of one captured frame.
///
/// Parsed leniently (etherparse's "lax" slicing): an IPv4 total length
/// larger than the frame is tolerated, because real sensors send it — the
/// position packets of VeloView's 2014 VLP-16 capture claim 1234 bytes in a
/// 554-byte frame. The UDP length still bounds the payload.
pub fn udp_payload(link: DataLink, frame: &[u8]) -> Option<(SocketAddr, u16, &[u8])> {
    let sliced = match link {
        DataLink::ETHERNET => LaxSlicedPacket::from_ethernet(frame).ok()?,
        DataLink::LINUX_SLL => {
            // 16-byte cooked header; the protocol (EtherType) is at 14..16.
            let proto = u16::from_be_bytes([*frame.get(14)?, *frame.get(15)?]);
            LaxSlicedPacket::from_ether_type(EtherType(proto), frame.get(16..)?)
        }
        DataLink::RAW | DataLink::IPV4 | DataLink::IPV6 => LaxSlicedPacket::from_ip(frame).ok()?,
        // BSD loopback: a 4-byte address family, then IP.
        DataLink::NULL | DataLink::LOOP => LaxSlicedPacket::from_ip(frame.get(4..)?).ok()?,
        _ => return None,
    };
    let ip: IpAddr = match sliced.net? {
        LaxNetSlice::Ipv4(v4) => v4.header().source_addr().into(),
        LaxNetSlice::Ipv6(v6) => v6.header().source_addr().into(),
        LaxNetSlice::Arp(_) => return None,
    };
    match sliced.transport? {
        TransportSlice::Udp(u) => Some((
            SocketAddr::new(ip, u.source_port()),
            u.destination_port(),
            u.payload(),
        )),
        _ => None,
    }
}

impl CaptureReader {
    /// Opens a pcap or pcapng file (told apart by the magic number).
    pub fn open(path: &Path) -> Result<CaptureReader, CaptureError> {
        let io = |error| CaptureError::Io {
            path: path.to_path_buf(),
            error,
        };
        let pcap_err = |error| CaptureError::Pcap {
            path: path.to_path_buf(),
            error,
        };
        let mut magic = [0u8; 4];
        File::open(path)
            .and_then(|mut f| f.read_exact(&mut magic))
            .map_err(io)?;
        let file = BufReader::new(File::open(path).map_err(io)?);
        let inner = if magic == [0x0a, 0x0d, 0x0d, 0x0a] {
            Inner::Ng(PcapNgReader::new(file).map_err(pcap_err)?, Vec::new())
        } else {
            let r = PcapReader::new(file).map_err(pcap_err)?;
            let link = r.header().datalink;
            Inner::Pcap(r, link)
        };
        Ok(CaptureReader {
            path: path.to_path_buf(),
            inner,
            skipped: 0,
        })
    }

    /// The next UDP datagram, its payload copied into `buf` (reused).
    pub fn next_datagram(&mut self, buf: &mut Vec<u8>) -> Option<Result<Datagram, CaptureError>> {
        loop {
            let (time, link, frame_result) = match &mut self.inner {
                Inner::Pcap(r, link) => match r.next_packet()? {
                    Ok(p) => (p.timestamp, *link, copy_udp(*link, &p.data, buf)),
                    Err(e) => return Some(Err(self.err(e))),
                },
                Inner::Ng(r, links) => {
                    let block = match r.next_block()? {
                        Ok(b) => b,
                        Err(e) => {
                            let path = self.path.clone();
                            return Some(Err(CaptureError::Pcap { path, error: e }));
                        }
                    };
                    match block {
                        Block::InterfaceDescription(i) => {
                            links.push(i.linktype);
                            continue;
                        }
                        Block::EnhancedPacket(p) => {
                            let Some(&link) = links.get(p.interface_id as usize) else {
                                self.skipped += 1;
                                continue;
                            };
                            (p.timestamp, link, copy_udp(link, &p.data, buf))
                        }
                        Block::SimplePacket(p) => {
                            let link = links.first().copied().unwrap_or(DataLink::ETHERNET);
                            (Duration::ZERO, link, copy_udp(link, &p.data, buf))
                        }
                        _ => continue,
                    }
                }
            };
            let _ = link;
            match frame_result {
                Some((src, dst_port, len)) => {
                    return Some(Ok(Datagram {
                        time,
                        src,
                        dst_port,
                        len,
                    }));
                }
                None => self.skipped += 1,
            }
        }
    }

    fn err(&self, error: pcap_file::PcapError) -> CaptureError {
        CaptureError::Pcap {
            path: self.path.clone(),
            error,
        }
    }
}

fn copy_udp(link: DataLink, frame: &[u8], buf: &mut Vec<u8>) -> Option<(SocketAddr, u16, usize)> {
    let (src, dst, payload) = udp_payload(link, frame)?;
    buf.clear();
    buf.extend_from_slice(payload);
    Some((src, dst, payload.len()))
}

/// Writes received payloads as a pcap file, rotated by size.
pub struct CaptureWriter {
    base: PathBuf,
    max_bytes: u64,
    index: u32,
    written: u64,
    writer: Option<PcapWriter<BufWriter<File>>>,
    frame: Vec<u8>,
}

impl CaptureWriter {
    /// Creates `base` (then `base.1`, `base.2`, ... on rotation).
    pub fn create(base: &Path, max_bytes: u64) -> std::io::Result<CaptureWriter> {
        Ok(CaptureWriter {
            base: base.to_path_buf(),
            max_bytes: max_bytes.max(64 * 1024),
            index: 0,
            written: 0,
            writer: Some(Self::open(base)?),
            frame: Vec::with_capacity(1600),
        })
    }

    fn open(path: &Path) -> std::io::Result<PcapWriter<BufWriter<File>>> {
        let header = PcapHeader {
            datalink: DataLink::ETHERNET,
            ts_resolution: TsResolution::MicroSecond,
            ..Default::default()
        };
        PcapWriter::with_header(BufWriter::new(File::create(path)?), header)
            .map_err(std::io::Error::other)
    }

    /// The file currently written.
    pub fn current_path(&self) -> PathBuf {
        if self.index == 0 {
            self.base.clone()
        } else {
            let mut s = self.base.clone().into_os_string();
            s.push(format!(".{}", self.index));
            PathBuf::from(s)
        }
    }

    /// Appends one datagram with synthesised Ethernet/IPv4/UDP headers.
    pub fn write(
        &mut self,
        time: Duration,
        src: SocketAddr,
        dst_port: u16,
        payload: &[u8],
    ) -> std::io::Result<()> {
        let src_v4 = match src.ip() {
            IpAddr::V4(a) => a,
            IpAddr::V6(_) => Ipv4Addr::LOCALHOST,
        };
        let builder = etherparse::PacketBuilder::ethernet2([0x60, 0x76, 0x88, 0, 0, 1], [0xff; 6])
            .ipv4(src_v4.octets(), [255, 255, 255, 255], 64)
            .udp(src.port(), dst_port);
        self.frame.clear();
        builder
            .write(&mut self.frame, payload)
            .map_err(std::io::Error::other)?;
        if self.written > 0 && self.written + self.frame.len() as u64 + 16 > self.max_bytes {
            self.index += 1;
            let path = self.current_path();
            if let Some(old) = self.writer.replace(Self::open(&path)?) {
                close(old)?;
            }
            self.written = 0;
        }
        let packet = PcapPacket::new(time, self.frame.len() as u32, &self.frame);
        let Some(w) = self.writer.as_mut() else {
            return Err(std::io::Error::other("capture writer is closed"));
        };
        let n = w.write_packet(&packet).map_err(std::io::Error::other)?;
        self.written += n as u64;
        Ok(())
    }

    /// Flushes and closes the current file.
    pub fn close(mut self) -> std::io::Result<()> {
        match self.writer.take() {
            Some(w) => close(w),
            None => Ok(()),
        }
    }
}

fn close(w: PcapWriter<BufWriter<File>>) -> std::io::Result<()> {
    use std::io::Write;
    let mut f = w.into_writer();
    f.flush()?;
    f.get_ref().sync_data()
}

impl Drop for CaptureWriter {
    fn drop(&mut self) {
        if let Some(w) = self.writer.take() {
            let _ = close(w);
        }
    }
}
