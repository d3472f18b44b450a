//! `hazardd decode`: a pcap/pcapng of VLP-16 traffic → one file per
//! rotation and a JSON summary, for the engineer analysing recordings.

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde::Serialize;
use vlp16::pcap::CaptureReader;
use vlp16::position::POSITION_PORT;
use vlp16::rotation::{Assembler, AssemblerConfig, Rotation};
use vlp16::{DataPacket, Decoder, DecoderConfig};

use crate::pcd::{FieldType, PcdWriter};

/// Output format for the per-rotation files.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// Binary PCD with x y z intensity ring time return_type.
    Pcd,
    /// CSV with a header row.
    Csv,
    /// Only the summary.
    None,
}

/// What `decode` prints.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Summary {
    /// Data packets (port 2368 or any 1206-byte payload).
    pub packets: u64,
    /// Position packets (port 8308).
    pub position_packets: u64,
    /// Rotations, partial first and last included.
    pub rotations: usize,
    /// Valid returns per rotation, in order.
    pub points_per_rotation: Vec<usize>,
    /// Whether each rotation was cut at both ends without loss.
    pub complete: Vec<bool>,
    /// Return mode of the first data packet.
    pub return_mode: Option<vlp16::ReturnMode>,
    /// Product id byte of the first data packet (the configured model wins).
    pub product_id: Option<u8>,
    /// Packets missing according to the timestamps.
    pub lost_packets: u64,
    /// Malformed data packets, counted and skipped.
    pub bad_packets: u64,
    /// UDP datagrams on other ports, or non-UDP frames.
    pub other_datagrams: u64,
    /// Decode and assembly time, excluding file reading and writing.
    pub decode_ms: f64,
    /// Files written, in rotation order.
    pub files: Vec<PathBuf>,
}

/// Options of `decode`.
#[derive(Debug, Clone)]
pub struct Options {
    /// Decoder settings.
    pub decoder: DecoderConfig,
    /// Rotation cutting.
    pub assembler: AssemblerConfig,
    /// Output files.
    pub format: Format,
    /// Directory for the files.
    pub out: Option<PathBuf>,
}

/// Decodes a capture.
pub fn decode(path: &Path, opts: &Options) -> anyhow::Result<Summary> {
    // Read everything first so decode_ms measures decoding only.
    let mut reader = CaptureReader::open(path)?;
    let mut buf = Vec::new();
    let mut data: Vec<(Duration, Vec<u8>)> = Vec::new();
    let mut position_packets = 0;
    let mut other = 0;
    while let Some(d) = reader.next_datagram(&mut buf) {
        let d = d?;
        if d.dst_port == POSITION_PORT || buf.len() == vlp16::position::POSITION_PACKET_LEN {
            position_packets += 1;
        } else if buf.len() == vlp16::packet::DATA_PACKET_LEN
            || d.dst_port == vlp16::packet::DATA_PORT
        {
            data.push((d.time, buf.clone()));
        } else {
            other += 1;
        }
    }
    other += reader.skipped;
    if let Some(dir) = &opts.out {
        std::fs::create_dir_all(dir)?;
    }
    let decoder = Decoder::new(opts.decoder);
    let mut asm = Assembler::new(opts.assembler);
    let mut s = Summary {
        packets: 0,
        position_packets,
        rotations: 0,
        points_per_rotation: Vec::new(),
        complete: Vec::new(),
        return_mode: None,
        product_id: None,
        lost_packets: 0,
        bad_packets: 0,
        other_datagrams: other,
        decode_ms: 0.0,
        files: Vec::new(),
    };
    let mut write_time = Duration::ZERO;
    let mut write_error: Option<anyhow::Error> = None;
    let mut on_rotation = |r: &Rotation| {
        s.points_per_rotation.push(r.points());
        s.complete.push(r.complete);
        let t = Instant::now();
        if let (Some(dir), false) = (&opts.out, opts.format == Format::None) {
            let name = format!(
                "rotation_{:05}.{}",
                s.files.len(),
                if opts.format == Format::Pcd {
                    "pcd"
                } else {
                    "csv"
                }
            );
            let p = dir.join(name);
            if let Err(e) = write_rotation(&p, r, opts.format) {
                write_error.get_or_insert(e);
            }
            s.files.push(p);
        }
        write_time += t.elapsed();
    };
    let start = Instant::now();
    for (time, bytes) in &data {
        s.packets += 1;
        match DataPacket::parse(bytes) {
            Ok(p) => {
                s.return_mode.get_or_insert(p.return_mode());
                s.product_id.get_or_insert(p.product_id());
                asm.push(&decoder, &p, time.as_nanos() as i64, &mut on_rotation);
            }
            Err(_) => s.bad_packets += 1,
        }
    }
    asm.flush(&mut on_rotation);
    let elapsed = start.elapsed().saturating_sub(write_time);
    if let Some(e) = write_error {
        return Err(e);
    }
    s.rotations = s.points_per_rotation.len();
    s.lost_packets = asm.stats().lost_packets;
    s.decode_ms = (elapsed.as_secs_f64() * 1e6).round() / 1e3;
    Ok(s)
}

/// The PCD layout of decoded rotations.
pub const PCD_FIELDS: &[(&str, FieldType)] = &[
    ("x", FieldType::F(4)),
    ("y", FieldType::F(4)),
    ("z", FieldType::F(4)),
    ("intensity", FieldType::U(1)),
    ("ring", FieldType::U(1)),
    ("time", FieldType::F(4)),
    ("return_type", FieldType::U(1)),
];

/// Writes one rotation; `time` is seconds after the rotation's first firing.
pub fn write_rotation(path: &Path, r: &Rotation, format: Format) -> anyhow::Result<()> {
    let mut w = BufWriter::new(std::fs::File::create(path)?);
    match format {
        Format::Pcd => {
            PcdWriter { fields: PCD_FIELDS }.header(r.points(), &mut w)?;
            for c in r.iter_firing_order() {
                w.write_all(&c.x.to_le_bytes())?;
                w.write_all(&c.y.to_le_bytes())?;
                w.write_all(&c.z.to_le_bytes())?;
                w.write_all(&[c.intensity, c.ring])?;
                w.write_all(&(c.time_offset_us * 1e-6).to_le_bytes())?;
                w.write_all(&[c.return_type])?;
            }
        }
        Format::Csv => {
            writeln!(w, "x,y,z,intensity,ring,time,return_type")?;
            for c in r.iter_firing_order() {
                writeln!(
                    w,
                    "{},{},{},{},{},{},{}",
                    c.x,
                    c.y,
                    c.z,
                    c.intensity,
                    c.ring,
                    c.time_offset_us * 1e-6,
                    c.return_type
                )?;
            }
        }
        Format::None => {}
    }
    w.flush()?;
    Ok(())
}
