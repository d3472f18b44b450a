//! Replay parses headers instead of assuming a 42-byte offset: pcapng,
//! Linux SLL, raw IP, IPv6 and VLAN-tagged frames all yield the payload.

use std::borrow::Cow;
use std::time::Duration;

use etherparse::{LinuxSllPacketType, PacketBuilder, VlanId};
use pcap_file::DataLink;
use pcap_file::pcap::{PcapHeader, PcapPacket, PcapWriter};
use pcap_file::pcapng::PcapNgWriter;
use pcap_file::pcapng::blocks::enhanced_packet::EnhancedPacketBlock;
use pcap_file::pcapng::blocks::interface_description::InterfaceDescriptionBlock;
use vlp16::pcap::CaptureReader;
use vlp16::{DataPacket, PacketEncoder};

fn payload() -> Vec<u8> {
    let mut e = PacketEncoder::default();
    e.set_azimuth(0, 12345).set_channel(0, 0, 4321, 9);
    e.bytes().to_vec()
}

fn frames() -> Vec<(DataLink, Vec<u8>)> {
    let p = payload();
    let mut out = vec![];
    let mut f = vec![];
    PacketBuilder::ethernet2([1; 6], [2; 6])
        .single_vlan(VlanId::try_new(42).unwrap())
        .ipv6([1; 16], [2; 16], 64)
        .udp(2368, 2368)
        .write(&mut f, &p)
        .unwrap();
    out.push((DataLink::ETHERNET, f));
    let mut f = vec![];
    PacketBuilder::linux_sll(LinuxSllPacketType::HOST, 6, [1; 8])
        .ipv4([10, 0, 0, 100], [255; 4], 64)
        .udp(2368, 2368)
        .write(&mut f, &p)
        .unwrap();
    out.push((DataLink::LINUX_SLL, f));
    let mut f = vec![];
    PacketBuilder::ipv4([10, 0, 0, 100], [255; 4], 64)
        .udp(2368, 2368)
        .write(&mut f, &p)
        .unwrap();
    out.push((DataLink::RAW, f));
    out
}

fn check(path: &std::path::Path, n: usize) {
    let mut r = CaptureReader::open(path).unwrap();
    let mut buf = vec![];
    let mut got = 0;
    while let Some(d) = r.next_datagram(&mut buf) {
        let d = d.unwrap();
        assert_eq!(d.dst_port, 2368);
        assert_eq!(buf, payload());
        let p = DataPacket::parse(&buf).unwrap();
        assert_eq!((p.azimuth(0), p.distance(0, 0)), (12345, 4321));
        got += 1;
    }
    assert_eq!(got, n);
}

#[test]
fn classic_pcap_with_each_link_type() {
    let dir = tempfile::tempdir().unwrap();
    for (i, (link, frame)) in frames().into_iter().enumerate() {
        let path = dir.path().join(format!("{i}.pcap"));
        let header = PcapHeader {
            datalink: link,
            ..Default::default()
        };
        let mut w = PcapWriter::with_header(std::fs::File::create(&path).unwrap(), header).unwrap();
        for k in 0..3 {
            w.write_packet(&PcapPacket::new(
                Duration::from_millis(k),
                frame.len() as u32,
                &frame,
            ))
            .unwrap();
        }
        drop(w);
        check(&path, 3);
    }
}

#[test]
fn pcapng_with_several_interfaces_of_different_link_types() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("mixed.pcapng");
    let mut w = PcapNgWriter::new(std::fs::File::create(&path).unwrap()).unwrap();
    let frames = frames();
    for (link, _) in &frames {
        w.write_pcapng_block(InterfaceDescriptionBlock {
            linktype: *link,
            snaplen: 0,
            options: vec![],
        })
        .unwrap();
    }
    for (i, (_, frame)) in frames.iter().enumerate() {
        w.write_pcapng_block(EnhancedPacketBlock {
            interface_id: i as u32,
            timestamp: Duration::from_millis(i as u64),
            original_len: frame.len() as u32,
            data: Cow::Borrowed(frame),
            options: vec![],
        })
        .unwrap();
    }
    drop(w);
    check(&path, frames.len());
}
