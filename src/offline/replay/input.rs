//! What a replay reads: the raw channels of an MCAP recording (and the
//! pose inputs), or the VLP-16 datagrams of a pcap, as one sequence in
//! receive-time order.

use std::path::Path;

use foxglove::Decode;
use foxglove::messages::RawImage;

use crate::pose::Pose;

/// One input message.
#[derive(Debug, Clone, PartialEq)]
pub enum Input {
    /// A VLP-16 data datagram's payload.
    Vlp16Data(Vec<u8>),
    /// A VLP-16 position datagram's payload.
    Vlp16Position(Vec<u8>),
    /// MPR frame bytes.
    RadarFrame(Vec<u8>),
    /// A thermal frame, centi-kelvin (`radiometric`) or raw counts.
    Thermal {
        /// Pixels per row.
        width: u32,
        /// Rows.
        height: u32,
        /// The pixels.
        pixels: Vec<u16>,
    },
    /// Odometry, with who sent it.
    Odometry(Pose, String),
    /// The robot's pose as given to the daemon (SLAM off).
    Pose(Pose, String),
    /// A batch of gas readings as the monitors got it.
    Readings(Vec<crate::feed::protocol::Reading>),
}

/// A message with its receive time, ns since the Unix epoch.
#[derive(Debug, Clone, PartialEq)]
pub struct Stamped {
    /// Receive time.
    pub log_ns: i64,
    /// The message.
    pub input: Input,
}

/// A recording's inputs and what it embeds.
#[derive(Debug, Default)]
pub struct Inputs {
    /// In receive-time order (stable: equal times keep the file's order).
    pub messages: Vec<Stamped>,
    /// The effective config the recording was made with, if embedded.
    pub config_toml: Option<String>,
    /// Messages on channels a replay does not read (processed data).
    pub skipped: u64,
}

fn pose_of(data: &[u8]) -> Option<(Pose, String)> {
    let v: serde_json::Value = serde_json::from_slice(data).ok()?;
    Some((
        Pose::new(v["x"].as_f64()?, v["y"].as_f64()?, v["yaw"].as_f64()?),
        v["source"].as_str().unwrap_or("").to_string(),
    ))
}

/// Reads an MCAP recording's raw channels.
pub fn read_mcap(path: &Path, into: &mut Inputs) -> anyhow::Result<()> {
    let bytes = std::fs::read(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    if into.config_toml.is_none()
        && let Ok(Some(summary)) = mcap::Summary::read(&bytes)
    {
        for a in &summary.attachment_indexes {
            if a.name == "config.toml"
                && let Ok(att) = mcap::read::attachment(&bytes, a)
            {
                into.config_toml = Some(String::from_utf8_lossy(&att.data).into_owned());
            }
        }
    }
    let stream = mcap::MessageStream::new(&bytes)
        .map_err(|e| anyhow::anyhow!("{}: not an MCAP file: {e}", path.display()))?;
    let start = into.messages.len();
    for m in stream {
        let m = m.map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        let data = &m.data[..];
        let input = match m.channel.topic.as_str() {
            "/vlp16/data" => Input::Vlp16Data(data.to_vec()),
            "/vlp16/position" => Input::Vlp16Position(data.to_vec()),
            "/radar/frame" => Input::RadarFrame(data.to_vec()),
            "/thermal/image" => match RawImage::decode(data) {
                Ok(img) if img.encoding == "mono16" => Input::Thermal {
                    width: img.width,
                    height: img.height,
                    pixels: img
                        .data
                        .chunks_exact(2)
                        .map(|p| u16::from_le_bytes([p[0], p[1]]))
                        .collect(),
                },
                _ => {
                    into.skipped += 1;
                    continue;
                }
            },
            "/input/odometry" => match pose_of(data) {
                Some((p, s)) => Input::Odometry(p, s),
                None => {
                    into.skipped += 1;
                    continue;
                }
            },
            "/input/pose" => match pose_of(data) {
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
                match serde_json::from_slice::<Batch>(data) {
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

/// Reads a pcap's VLP-16 datagrams (position packets by port or length).
pub fn read_pcap(path: &Path, position_port: u16, into: &mut Inputs) -> anyhow::Result<()> {
    let mut reader = vlp16::pcap::CaptureReader::open(path)
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let mut buf = Vec::new();
    let start = into.messages.len();
    while let Some(dg) = reader.next_datagram(&mut buf) {
        let dg = dg.map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        let payload = buf.clone();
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

/// Reads each file by its content (MCAP magic, else a capture).
pub fn read(paths: &[std::path::PathBuf], position_port: u16) -> anyhow::Result<Inputs> {
    let mut inputs = Inputs::default();
    for p in paths {
        let mut magic = [0u8; 8];
        let n = {
            use std::io::Read;
            std::fs::File::open(p)
                .and_then(|mut f| f.read(&mut magic))
                .map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?
        };
        if n == 8 && &magic == b"\x89MCAP0\r\n" {
            read_mcap(p, &mut inputs)?;
        } else {
            read_pcap(p, position_port, &mut inputs)?;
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
        let got = read(&r.files, 8308).expect("read");
        assert_eq!(got.config_toml.as_deref(), Some("[robot]\nname = \"r\"\n"));
        assert_eq!(got.skipped, 1, "health is not an input");
        assert_eq!(got.messages.len(), 3);
        assert_eq!(got.messages[0].log_ns, 10);
        assert_eq!(got.messages[0].input, Input::Odometry(odo, "sim".into()));
        assert_eq!(got.messages[1].input, Input::Vlp16Data(vec![1; 1206]));
        assert_eq!(got.messages[2].input, Input::Readings(vec![reading]));
    }
}
