//! One entry point per parser that sees bytes from outside, for the
//! libFuzzer targets in `fuzz/` (nightly, `cargo fuzz run NAME`) and for
//! `tests/fuzz_corpus.rs`, which replays every checked-in corpus file on
//! the stable toolchain in CI. Each function must return for any input:
//! a panic, an abort or a hang is the bug the fuzzer looks for.
//!
//! Inputs that carry several datagrams (a UDP or GVSP stream) are split by
//! a 2-byte big-endian length prefix ([`datagrams`]), so the fuzzer can
//! shape sequences as well as single packets.

use bytes::BytesMut;
use tokio_util::codec::Decoder;

/// A fuzz entry point: any bytes in, nothing out, never a panic.
pub type Target = fn(&[u8]);

/// Every target, by the name of its `fuzz/fuzz_targets` file and corpus
/// folder.
pub const TARGETS: [(&str, Target); 10] = [
    ("vlp16_data", vlp16_data),
    ("vlp16_position", vlp16_position),
    ("mpr_stream", mpr_stream),
    ("gvcp", gvcp),
    ("gvsp", gvsp),
    ("genicam_xml", genicam_xml),
    ("pcd", pcd),
    ("thermal_frame", thermal_frame),
    ("feed_line", feed_line),
    ("config", config),
];

/// Splits `data` into datagrams, each preceded by its u16 BE length; a
/// short tail is the last datagram.
pub fn datagrams(mut data: &[u8]) -> impl Iterator<Item = &[u8]> {
    std::iter::from_fn(move || {
        if data.is_empty() {
            return None;
        }
        let Some((len, rest)) = data.split_first_chunk::<2>() else {
            let all = data;
            data = &[];
            return Some(all);
        };
        let n = (u16::from_be_bytes(*len) as usize).min(rest.len());
        let (d, tail) = rest.split_at(n);
        data = tail;
        Some(d)
    })
}

/// VLP-16 data packets: parsed, decoded and assembled into rotations.
pub fn vlp16_data(data: &[u8]) {
    let dec = vlp16::Decoder::new(vlp16::DecoderConfig::default());
    let mut asm = vlp16::rotation::Assembler::new(vlp16::rotation::AssemblerConfig {
        max_columns: 64,
        ..Default::default()
    });
    for (i, d) in datagrams(data).enumerate() {
        if let Ok(p) = vlp16::DataPacket::parse(d) {
            asm.push(&dec, &p, i as i64 * 1_327_104, &mut |r| {
                std::hint::black_box(r.points());
            });
        }
    }
    asm.flush(&mut |_| {});
}

/// VLP-16 position packets and their NMEA sentence.
pub fn vlp16_position(data: &[u8]) {
    use vlp16::position::{PositionPacket, parse_nmea};
    if let Ok(p) = PositionPacket::parse(data) {
        let _ = p.nmea().map(parse_nmea);
        std::hint::black_box((p.pps(), p.timestamp_us(), p.board_temperatures_c()));
    }
    let _ = parse_nmea(&String::from_utf8_lossy(data));
}

/// The MPR serial stream: resynchronising frame codec, messages, sweeps
/// and the polar scan.
pub fn mpr_stream(data: &[u8]) {
    let mut codec = mpr::MprCodec::new(64 * 1024);
    let mut scan = mpr::RadarScan::default();
    let cfg = mpr::ScanConfig::default();
    // Fed in two parts: a frame split across reads is the common case.
    let (a, b) = data.split_at(data.len() / 2);
    let mut buf = BytesMut::new();
    for part in [a, b] {
        buf.extend_from_slice(part);
        while let Ok(Some(f)) = codec.decode(&mut buf) {
            let _ = mpr::Message::parse(&f);
            if let Ok(s) = mpr::SweepView::parse(&f.payload) {
                scan.from_sweep(&s, &cfg, 0);
            }
        }
    }
    let _ = codec.decode_eof(&mut buf);
}

/// GVCP acknowledgements, discovery answers and the XML URL they carry.
pub fn gvcp(data: &[u8]) {
    use thermal::gvcp;
    let _ = gvcp::parse_ack(data);
    let _ = gvcp::parse_discovery(data);
    let _ = gvcp::parse_local_url(&String::from_utf8_lossy(data));
}

/// GVSP datagrams through the frame reassembler. Frames up to 64 KB (a
/// 1 MB buffer pair per input made the fuzzer run 20× fewer inputs; the
/// bounds are the same code at any size).
pub fn gvsp(data: &[u8]) {
    let mut r = thermal::gvsp::Reassembler::new(1400, 64 << 10);
    for d in datagrams(data) {
        if let Some(f) = r.push(d) {
            std::hint::black_box(f);
        }
    }
    let _ = r.abandon();
}

/// GenICam XML (the GenApi subset) and zipped XML.
pub fn genicam_xml(data: &[u8]) {
    let _ = thermal::genicam::GenApi::parse(&String::from_utf8_lossy(data));
    let _ = thermal::genicam::unzip_xml(data);
}

/// PCD point clouds (`hazardd hotspots`).
pub fn pcd(data: &[u8]) {
    let _ = crate::pcd::PointCloud::parse(data);
}

/// Thermal frames from files: 16-bit PGM and PNG.
pub fn thermal_frame(data: &[u8]) {
    let _ = thermal::ThermalFrame::parse(data, "fuzz");
}

/// The feed's lines, both ways: client messages (the server parses them)
/// and server messages (`hazardctl` parses them).
pub fn feed_line(data: &[u8]) {
    let _ = serde_json::from_slice::<crate::feed::protocol::ClientMsg>(data);
    let _ = serde_json::from_slice::<crate::feed::protocol::ServerMsg>(data);
}

/// Config files: parsing, every-key reporting and validation.
pub fn config(data: &[u8]) {
    if let Ok(s) = std::str::from_utf8(data) {
        let _ = crate::config::Config::from_str_at(s, std::path::Path::new("fuzz.toml"));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn datagrams_split_by_length_prefix() {
        let d = [0, 2, 7, 8, 0, 1, 9, 0];
        assert_eq!(
            datagrams(&d).collect::<Vec<_>>(),
            vec![&[7u8, 8][..], &[9][..], &[0][..]]
        );
        assert_eq!(datagrams(&[0, 9, 1]).collect::<Vec<_>>(), vec![&[1u8][..]]);
        assert_eq!(datagrams(&[]).count(), 0);
    }
}
