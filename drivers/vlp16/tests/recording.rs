//! Recording: raw payloads written as pcap, rotated by size, read back
//! byte-identical with their ports and times.

use std::net::SocketAddr;
use std::time::Duration;

use vlp16::PacketEncoder;
use vlp16::pcap::{CaptureReader, CaptureWriter};

#[test]
fn recordings_rotate_by_size_and_read_back_identically() {
    let dir = tempfile::tempdir().unwrap();
    let base = dir.path().join("rec.pcap");
    let mut w = CaptureWriter::create(&base, 64 * 1024).unwrap();
    let from: SocketAddr = "192.168.1.201:2368".parse().unwrap();
    let mut sent = vec![];
    for i in 0..200u32 {
        let mut e = PacketEncoder::default();
        e.set_timestamp(i * 1327).set_channel(0, 0, i as u16, 7);
        let t = Duration::from_micros(1_700_000_000_000_000 + i as u64 * 1327);
        if i % 13 == 0 {
            let pos = [i as u8; 512];
            w.write(t, from, 8308, &pos).unwrap();
            sent.push((8308, pos.to_vec(), t));
        } else {
            w.write(t, from, 2368, e.bytes()).unwrap();
            sent.push((2368, e.bytes().to_vec(), t));
        }
    }
    w.close().unwrap();
    let mut files: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort_by_key(|p| {
        let s = p.to_string_lossy().to_string();
        (s.len(), s)
    });
    assert!(files.len() >= 3, "rotated: {files:?}");
    let mut got = vec![];
    for f in &files {
        assert!(std::fs::metadata(f).unwrap().len() <= 64 * 1024 + 1300);
        let mut r = CaptureReader::open(f).unwrap();
        let mut buf = vec![];
        while let Some(d) = r.next_datagram(&mut buf) {
            let d = d.unwrap();
            assert_eq!(d.src, from);
            got.push((d.dst_port, buf.clone(), d.time));
        }
    }
    assert_eq!(got, sent);
}
