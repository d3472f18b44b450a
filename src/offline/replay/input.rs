//! What a replay reads: the raw channels of an MCAP recording (and the
//! pose inputs), or the VLP-16 datagrams of a pcap, as one sequence in
//! receive-time order.

use std::borrow::Cow;
use std::path::{Path, PathBuf};

use crate::pose::Pose;

/// One input message; its bytes are borrowed from the mapped recording
/// where they can be (an MCAP's uncompressed chunks), so a replay of an
/// hour's recording holds an index of it, not its copy.
#[derive(Debug, Clone, PartialEq)]
pub enum Input<'a> {
    /// A VLP-16 data datagram's payload.
    Vlp16Data(Cow<'a, [u8]>),
    /// A VLP-16 position datagram's payload.
    Vlp16Position(Cow<'a, [u8]>),
    /// MPR frame bytes.
    RadarFrame(Cow<'a, [u8]>),
    /// A thermal frame as recorded: a Foxglove `RawImage` (protobuf),
    /// mono16 centi-kelvin; decoded when the replay reaches it.
    Thermal(Cow<'a, [u8]>),
    /// Odometry, with who sent it.
    Odometry(Pose, String),
    /// The robot's pose as given to the daemon (SLAM off).
    Pose(Pose, String),
    /// A batch of gas readings as the monitors got it.
    Readings(Vec<crate::feed::protocol::Reading>),
}

/// A message with its receive time, ns since the Unix epoch.
#[derive(Debug, Clone, PartialEq)]
pub struct Stamped<'a> {
    /// Receive time.
    pub log_ns: i64,
    /// The message.
    pub input: Input<'a>,
}

/// A recording's inputs and what it embeds.
#[derive(Debug, Default)]
pub struct Inputs<'a> {
    /// In receive-time order (stable: equal times keep the file's order).
    pub messages: Vec<Stamped<'a>>,
    /// The effective config the recording was made with, if embedded.
    pub config_toml: Option<String>,
    /// Messages on channels a replay does not read (processed data).
    pub skipped: u64,
    /// Recordings that end inside a record (their writer stopped
    /// mid-write): replayed up to it.
    pub cut_short: Vec<PathBuf>,
}

/// A file to replay, opened: an MCAP recording mapped into memory, or a
/// capture (read datagram by datagram, as its reader does).
pub enum Source {
    /// An MCAP recording and its mapping.
    Mcap(PathBuf, memmap2::Mmap),
    /// A pcap or pcapng capture.
    Pcap(PathBuf),
}

impl Source {
    /// Opens `path`, telling an MCAP recording by its magic.
    pub fn open(path: &Path) -> anyhow::Result<Source> {
        let err = |e: std::io::Error| anyhow::anyhow!("{}: {e}", path.display());
        let f = std::fs::File::open(path).map_err(err)?;
        let mut magic = [0u8; 8];
        let n = {
            use std::io::Read;
            (&f).read(&mut magic).map_err(err)?
        };
        if n == 8 && &magic == b"\x89MCAP0\r\n" {
            // SAFETY: the mapping is read-only and private to us; the
            // recording is a finished file nobody writes while it is
            // replayed (a recording being written is not replayable: its
            // summary is missing). Were it truncated under us, reading the
            // lost pages would end the process (SIGBUS), as the read of a
            // vanished file would end the replay with an error.
            let map = unsafe { memmap2::Mmap::map(&f) }.map_err(err)?;
            // Read front to back, twice at most (index, then replay).
            let _ = map.advise(memmap2::Advice::Sequential);
            Ok(Source::Mcap(path.to_path_buf(), map))
        } else {
            Ok(Source::Pcap(path.to_path_buf()))
        }
    }
}

fn pose_of(data: &[u8]) -> Option<(Pose, String)> {
    let v: serde_json::Value = serde_json::from_slice(data).ok()?;
    Some((
        Pose::new(v["x"].as_f64()?, v["y"].as_f64()?, v["yaw"].as_f64()?),
        v["source"].as_str().unwrap_or("").to_string(),
    ))
}

/// Reads an MCAP recording's raw channels (`bytes`, from `path`).
pub fn read_mcap<'a>(path: &Path, bytes: &'a [u8], into: &mut Inputs<'a>) -> anyhow::Result<()> {
    if into.config_toml.is_none()
        && let Ok(Some(summary)) = mcap::Summary::read(bytes)
    {
        for a in &summary.attachment_indexes {
            if a.name == "config.toml"
                && let Ok(att) = mcap::read::attachment(bytes, a)
            {
                into.config_toml = Some(String::from_utf8_lossy(&att.data).into_owned());
            }
        }
    }
    let start = into.messages.len();
    let mut topics: std::collections::HashMap<u16, String> = Default::default();
    let mut messages: Vec<(u64, u16, Cow<'a, [u8]>)> = Vec::new();
    let cut = walk(bytes, &mut topics, &mut messages)
        .map_err(|e| anyhow::anyhow!("{}: not a readable MCAP file: {e}", path.display()))?;
    if let Some(why) = cut {
        // A daemon that lost power leaves its last chunk half written:
        // the mission before it is replayed, not refused.
        tracing::warn!(
            file = %path.display(),
            "{why}: the recording ends there (replaying the {} messages before it)",
            messages.len()
        );
        into.cut_short.push(path.to_path_buf());
    }
    for (log_time, channel, data) in messages {
        let topic = topics.get(&channel).map_or("", String::as_str);
        let m = RawMessage { log_time, data };
        let input = match topic {
            "/vlp16/data" => Input::Vlp16Data(m.data),
            "/vlp16/position" => Input::Vlp16Position(m.data),
            "/radar/frame" => Input::RadarFrame(m.data),
            "/thermal/image" => Input::Thermal(m.data),
            "/input/odometry" => match pose_of(&m.data) {
                Some((p, s)) => Input::Odometry(p, s),
                None => {
                    into.skipped += 1;
                    continue;
                }
            },
            "/input/pose" => match pose_of(&m.data) {
                Some((p, s)) => Input::Pose(p, s),
                None => {
                    into.skipped += 1;
                    continue;
                }
            },
            "/input/readings" => {
                #[derive(serde::Deserialize)]
                struct Batch {
                    readings: Vec<crate::feed::protocol::Reading>,
                }
                match serde_json::from_slice::<Batch>(&m.data) {
                    Ok(b) => Input::Readings(b.readings),
                    Err(_) => {
                        into.skipped += 1;
                        continue;
                    }
                }
            }
            _ => {
                into.skipped += 1;
                continue;
            }
        };
        into.messages.push(Stamped {
            log_ns: m.log_time as i64,
            input,
        });
    }
    // The writer thread writes in queue order, which interleaves sensors
    // by a few milliseconds.
    into.messages[start..].sort_by_key(|m| m.log_ns);
    Ok(())
}

/// A message as [`walk`] found it.
struct RawMessage<'a> {
    log_time: u64,
    data: Cow<'a, [u8]>,
}

/// The records of an MCAP file after its magic, or of an uncompressed
/// chunk: (opcode, body) pairs, borrowed. The `mcap` crate's readers copy
/// every record out of the buffer (its sans-io reader); walking the
/// framing here (an opcode byte and a little-endian u64 length per
/// record, MCAP spec "Records") and handing each body to the crate's
/// `parse_record` reads the messages in place.
fn records(mut buf: &[u8]) -> impl Iterator<Item = Result<(u8, &[u8]), String>> {
    std::iter::from_fn(move || {
        if buf.is_empty() {
            return None;
        }
        let head = buf
            .get(..9)
            .and_then(|h| Some((h[0], u64::from_le_bytes(h[1..].try_into().ok()?))));
        let Some((op, len)) = head else {
            buf = &[];
            return Some(Err("a record's header is cut short".to_string()));
        };
        let end = usize::try_from(len).ok().and_then(|l| l.checked_add(9));
        let Some(body) = end.and_then(|e| buf.get(9..e)) else {
            buf = &[];
            return Some(Err(format!("a record (opcode {op:#04x}) is cut short")));
        };
        buf = &buf[9 + body.len()..];
        Some(Ok((op, body)))
    })
}

/// Every channel's topic and every message of the MCAP file `bytes`,
/// in file order; messages borrowed from `bytes` where their chunk is not
/// compressed. A file that ends inside a record (its writer stopped
/// mid-write) gives what came before it and why it ends.
fn walk<'a>(
    bytes: &'a [u8],
    topics: &mut std::collections::HashMap<u16, String>,
    messages: &mut Vec<(u64, u16, Cow<'a, [u8]>)>,
) -> Result<Option<String>, String> {
    use mcap::records::{Record, op};
    let body = bytes.get(mcap::MAGIC.len()..).ok_or("no magic")?;
    let mut visit = |r: Record<'a>| match r {
        Record::Channel(c) => {
            topics.insert(c.id, c.topic);
        }
        Record::Message { header, data } => {
            messages.push((header.log_time, header.channel_id, data))
        }
        _ => {}
    };
    for rec in records(body) {
        let (opcode, body) = match rec {
            Ok(r) => r,
            Err(why) => return Ok(Some(why)),
        };
        match opcode {
            op::FOOTER => break,
            op::CHANNEL | op::MESSAGE | op::CHUNK => {}
            _ => continue,
        }
        match mcap::parse_record(opcode, body).map_err(|e| e.to_string())? {
            Record::Chunk { header, data } if header.compression.is_empty() => {
                let Cow::Borrowed(inner) = data else {
                    return Err("a chunk not read in place".into());
                };
                for rec in records(inner) {
                    let (opcode, body) = rec?;
                    if opcode == op::CHANNEL || opcode == op::MESSAGE {
                        visit(mcap::parse_record(opcode, body).map_err(|e| e.to_string())?);
                    }
                }
            }
            Record::Chunk { header, data } => {
                // Compressed (by another writer): the crate decompresses,
                // where built with that codec, into records of its own.
                let reader =
                    mcap::read::ChunkReader::new(header, &data).map_err(|e| e.to_string())?;
                for r in reader {
                    visit(r.map_err(|e| e.to_string())?.into_owned());
                }
            }
            r => visit(r),
        }
    }
    Ok(None)
}

/// Reads a pcap's VLP-16 datagrams (position packets by port or length).
pub fn read_pcap(path: &Path, position_port: u16, into: &mut Inputs<'_>) -> anyhow::Result<()> {
    let mut reader = vlp16::pcap::CaptureReader::open(path)
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let mut buf = Vec::new();
    let start = into.messages.len();
    while let Some(dg) = reader.next_datagram(&mut buf) {
        let dg = dg.map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        let payload: Cow<'_, [u8]> = Cow::Owned(buf.clone());
        let input = if dg.dst_port == position_port
            || payload.len() == vlp16::position::POSITION_PACKET_LEN
        {
            Input::Vlp16Position(payload)
        } else {
            Input::Vlp16Data(payload)
        };
        into.messages.push(Stamped {
            log_ns: dg.time.as_nanos() as i64,
            input,
        });
    }
    into.messages[start..].sort_by_key(|m| m.log_ns);
    Ok(())
}

/// Opens each file ([`Source::open`]).
pub fn open(paths: &[PathBuf]) -> anyhow::Result<Vec<Source>> {
    paths.iter().map(|p| Source::open(p)).collect()
}

/// Reads the opened files' inputs, merged in receive-time order.
pub fn read(sources: &[Source], position_port: u16) -> anyhow::Result<Inputs<'_>> {
    let mut inputs = Inputs::default();
    for s in sources {
        match s {
            Source::Mcap(p, map) => read_mcap(p, map, &mut inputs)?,
            Source::Pcap(p) => read_pcap(p, position_port, &mut inputs)?,
        }
    }
    inputs.messages.sort_by_key(|m| m.log_ns);
    Ok(inputs)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::encode::{Channel, pose_json};
    use crate::record::writer::{Embedded, Limits, Recording};

    #[test]
    fn a_recordings_raw_channels_come_back_in_time_order_with_its_config() {
        let dir = tempfile::tempdir().expect("tmp");
        let mut r = Recording::new(
            dir.path(),
            "t",
            Limits {
                max_bytes: u64::MAX,
                max_ns: u64::MAX,
            },
            Embedded {
                config_toml: "[robot]\nname = \"r\"\n".into(),
                ..Default::default()
            },
        )
        .expect("recording");
        let odo = Pose::new(1.0, 2.0, 0.5);
        // Out of order, as the writer thread interleaves sensors.
        r.write(Channel::Vlp16Data, 20, &[1; 1206]).expect("write");
        r.write(Channel::Odometry, 10, pose_json(&odo, "sim").as_bytes())
            .expect("write");
        r.write(Channel::Health, 15, b"{}").expect("write");
        let reading = crate::feed::protocol::Reading {
            sensor: "gas0".into(),
            species: Some("CO".into()),
            ppm: Some(120.0),
            position: None,
            sensor_time_s: Some(1.5),
        };
        let item = crate::record::Item::Readings {
            log_ns: 30,
            json: serde_json::json!({ "readings": [reading.clone()] }).to_string(),
        };
        crate::record::encode::encode(&item, &mut Vec::new(), &mut |c, t, d| {
            r.write(c, t, d).expect("write");
        });
        r.finish().expect("finish");
        let files = open(&r.files).expect("open");
        let got = read(&files, 8308).expect("read");
        assert_eq!(got.config_toml.as_deref(), Some("[robot]\nname = \"r\"\n"));
        assert_eq!(got.skipped, 1, "health is not an input");
        assert_eq!(got.messages.len(), 3);
        assert_eq!(got.messages[0].log_ns, 10);
        assert_eq!(got.messages[0].input, Input::Odometry(odo, "sim".into()));
        assert_eq!(
            got.messages[1].input,
            Input::Vlp16Data(Cow::Owned(vec![1; 1206]))
        );
        assert!(
            matches!(got.messages[1].input, Input::Vlp16Data(Cow::Borrowed(_))),
            "read in place from the mapping"
        );
        assert_eq!(got.messages[2].input, Input::Readings(vec![reading]));
        // Cut inside its records (the writer lost power), the file gives
        // what lies before the cut, never reading past its end: nothing
        // of the only chunk at 20 bytes or half-way, all of it once the
        // chunk is whole (the cut in its summary).
        let whole = std::fs::read(&r.files[0]).expect("read");
        for (cut, kept) in [
            (12, 0),
            (20, 0),
            (whole.len() / 2, 0),
            (whole.len() - 40, 3),
        ] {
            let p = dir.path().join(format!("cut-{cut}.mcap"));
            std::fs::write(&p, &whole[..cut]).expect("write");
            let files = open(std::slice::from_ref(&p)).expect("open");
            let got = read(&files, 8308).expect("a cut file reads up to its cut");
            assert_eq!(got.cut_short, vec![p.clone()], "{cut}");
            assert_eq!(got.messages.len(), kept, "{cut}");
        }
        assert!(got.cut_short.is_empty());
    }
}
