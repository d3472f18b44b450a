//! `hazardd radar-dump DEVICE|FILE`: decoded MPR frames as JSON lines and a
//! final summary with frame and error counts, for field debugging. Garbage
//! input gives counts, never a crash.

use std::io::Write;
use std::path::Path;
use std::time::{Duration, Instant};

use bytes::BytesMut;
use mpr::msg::{Message, SweepView};
use mpr::scan::{RadarScan, ScanConfig};
use mpr::source::{Event, SerialConfig, SerialSource};
use mpr::{CodecStats, Frame, MprCodec};
use serde_json::json;
use tokio_util::codec::Decoder;

/// Counts of a dump.
#[derive(Debug, Default, Clone, Copy, PartialEq)]
pub struct DumpCounts {
    /// Codec counters.
    pub codec: CodecStats,
    /// Frames whose payload did not parse.
    pub malformed: u64,
}

fn frame_json(f: &Frame, scan: &mut RadarScan, counts: &mut DumpCounts) -> serde_json::Value {
    let mut v = json!({
        "type": "frame",
        "frame_type": f.ty,
        "seq": f.seq,
        "len": f.payload.len(),
    });
    if f.ty == mpr::FrameType::Sweep {
        match SweepView::parse(&f.payload) {
            Ok(s) => {
                scan.from_sweep(&s, &ScanConfig::default(), 0);
                let returns = scan.no_return.iter().filter(|n| !**n).count();
                v["sweep"] = json!({
                    "t_start_us": s.t_start_us,
                    "t_end_us": s.t_end_us,
                    "n_angles": s.geometry.n_angles,
                    "n_bins": s.geometry.n_bins,
                    "r_min_m": s.geometry.r_min_m,
                    "bin_m": s.geometry.bin_m,
                    "format": s.geometry.format,
                    "returns": returns,
                });
            }
            Err(e) => {
                counts.malformed += 1;
                v["error"] = json!(e.to_string());
            }
        }
    } else {
        match Message::parse(f) {
            Ok(Some(m)) => v["message"] = json!(m),
            Ok(None) => {}
            Err(e) => {
                counts.malformed += 1;
                v["error"] = json!(e.to_string());
            }
        }
    }
    v
}

fn summary(c: &DumpCounts) -> serde_json::Value {
    json!({
        "type": "summary",
        "frames": c.codec.frames,
        "garbage_bytes": c.codec.garbage_bytes,
        "crc_errors": c.codec.crc_errors,
        "oversize": c.codec.oversize,
        "bad_version": c.codec.bad_version,
        "seq_gaps": c.codec.seq_gaps,
        "malformed": c.malformed,
    })
}

/// Dumps a file of raw serial bytes.
pub fn dump_file(path: &Path, out: &mut impl Write) -> anyhow::Result<DumpCounts> {
    let bytes = std::fs::read(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let mut codec = MprCodec::default();
    let mut buf = BytesMut::new();
    let mut counts = DumpCounts::default();
    let mut scan = RadarScan::default();
    for chunk in bytes.chunks(64 * 1024) {
        buf.extend_from_slice(chunk);
        while let Some(f) = codec.decode(&mut buf)? {
            writeln!(out, "{}", frame_json(&f, &mut scan, &mut counts))?;
        }
    }
    // Bytes left over are an incomplete frame or garbage.
    codec.stats.garbage_bytes += buf.len() as u64;
    counts.codec = codec.stats;
    writeln!(out, "{}", summary(&counts))?;
    Ok(counts)
}

/// Dumps a live serial device for `duration` (or until `frames` frames).
pub async fn dump_device(
    path: &Path,
    baud: u32,
    duration: Option<Duration>,
    frames: Option<u64>,
    out: &mut impl Write,
) -> anyhow::Result<DumpCounts> {
    let mut src = SerialSource::new(SerialConfig {
        path: path.to_path_buf(),
        baud,
        max_payload: mpr::frame::DEFAULT_MAX_PAYLOAD,
        reopen_min: Duration::from_millis(100),
        reopen_max: Duration::from_secs(2),
    });
    let start = Instant::now();
    let mut counts = DumpCounts::default();
    let mut scan = RadarScan::default();
    let mut n = 0u64;
    loop {
        if duration.is_some_and(|d| start.elapsed() >= d) || frames.is_some_and(|f| n >= f) {
            break;
        }
        match src.next(Duration::from_millis(200)).await {
            Event::Frame(f) => {
                n += 1;
                writeln!(out, "{}", frame_json(&f, &mut scan, &mut counts))?;
            }
            Event::Connected => writeln!(out, "{}", json!({"type": "connected", "device": path}))?,
            Event::Disconnected(why) => {
                writeln!(out, "{}", json!({"type": "disconnected", "reason": why}))?
            }
            Event::Timeout => {}
        }
    }
    counts.codec = src.stats();
    writeln!(out, "{}", summary(&counts))?;
    Ok(counts)
}
