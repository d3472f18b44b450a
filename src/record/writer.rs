//! The MCAP files of one recording: opened in turn as each reaches
//! `[record] max_file_mib` or `max_file_s`, every one self-contained (its
//! own schemas and channels, the effective config and the calibration as
//! attachments and metadata), so any one of them opens alone in a viewer
//! or in `hazardd replay`. Synchronous: it runs on the recorder's own
//! thread.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use super::encode::{CHANNELS, Channel, TopicSpec, topics};

/// What every file of a recording embeds.
#[derive(Debug, Clone, Default)]
pub struct Embedded {
    /// The effective config, TOML.
    pub config_toml: String,
    /// The calibration in force (LiDAR mount, camera, decoder), JSON.
    pub calibration_json: String,
    /// Free-form facts (`hazardd_version`, `robot`), as MCAP metadata.
    pub facts: BTreeMap<String, String>,
}

/// Size and time limits of one file.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    /// Bytes of message data per file.
    pub max_bytes: u64,
    /// Nanoseconds of log time per file.
    pub max_ns: u64,
}

struct Open {
    writer: mcap::Writer<BufWriter<File>>,
    ids: Vec<u16>,
    first_ns: Option<u64>,
    bytes: u64,
    path: PathBuf,
}

/// An error writing, with whether it is the disk being full.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {source}")]
pub struct WriteError {
    /// The file.
    pub path: String,
    /// What failed.
    #[source]
    pub source: mcap::McapError,
}

impl WriteError {
    /// The disk (or the quota) is full.
    pub fn is_disk_full(&self) -> bool {
        match &self.source {
            mcap::McapError::Io(e) => {
                e.raw_os_error() == Some(libc::ENOSPC) || e.raw_os_error() == Some(libc::EDQUOT)
            }
            _ => false,
        }
    }
}

/// A recording in progress.
pub struct Recording {
    dir: PathBuf,
    stem: String,
    limits: Limits,
    embedded: Embedded,
    specs: Vec<TopicSpec>,
    open: Option<Open>,
    /// Every file opened so far.
    pub files: Vec<PathBuf>,
    /// Messages written per channel, over all files.
    pub counts: BTreeMap<&'static str, u64>,
}

impl Recording {
    /// A recording into `dir` (created) whose files are named
    /// `hazardd-STEM-NNN.mcap`; nothing is opened before the first message.
    pub fn new(
        dir: &Path,
        stem: &str,
        limits: Limits,
        embedded: Embedded,
    ) -> std::io::Result<Recording> {
        std::fs::create_dir_all(dir)?;
        Ok(Recording {
            dir: dir.to_path_buf(),
            stem: stem.into(),
            limits,
            embedded,
            specs: topics(),
            open: None,
            files: Vec::new(),
            counts: BTreeMap::new(),
        })
    }

    fn err(&self, path: &Path, source: mcap::McapError) -> WriteError {
        WriteError {
            path: path.display().to_string(),
            source,
        }
    }

    fn open_next(&mut self) -> Result<(), WriteError> {
        let path = self.dir.join(format!(
            "hazardd-{}-{:03}.mcap",
            self.stem,
            self.files.len()
        ));
        let file = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&path)
            .map_err(|e| self.err(&path, mcap::McapError::Io(e)))?;
        let mut writer = mcap::WriteOptions::new()
            .profile("")
            .library(concat!("hazardd/", env!("CARGO_PKG_VERSION")))
            .compression(None)
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(|e| self.err(&path, e))?;
        let mut ids = Vec::with_capacity(self.specs.len());
        for s in &self.specs {
            let schema = writer
                .add_schema(&s.schema.name, &s.schema.encoding, &s.schema.data)
                .map_err(|e| self.err(&path, e))?;
            ids.push(
                writer
                    .add_channel(schema, s.topic, s.message_encoding, &BTreeMap::new())
                    .map_err(|e| self.err(&path, e))?,
            );
        }
        let mut meta = self.embedded.facts.clone();
        meta.insert("file_index".into(), self.files.len().to_string());
        writer
            .write_metadata(&mcap::records::Metadata {
                name: "hazardd".into(),
                metadata: meta,
            })
            .map_err(|e| self.err(&path, e))?;
        for (name, media, data) in [
            (
                "config.toml",
                "application/toml",
                self.embedded.config_toml.as_bytes(),
            ),
            (
                "calibration.json",
                "application/json",
                self.embedded.calibration_json.as_bytes(),
            ),
        ] {
            writer
                .attach(&mcap::Attachment {
                    log_time: 0,
                    create_time: 0,
                    name: name.into(),
                    media_type: media.into(),
                    data: std::borrow::Cow::Borrowed(data),
                })
                .map_err(|e| self.err(&path, e))?;
        }
        tracing::info!(file = %path.display(), "recording to a new file");
        self.files.push(path.clone());
        self.open = Some(Open {
            writer,
            ids,
            first_ns: None,
            bytes: 0,
            path,
        });
        Ok(())
    }

    /// Writes one message, opening the next file first when this one is
    /// full.
    pub fn write(&mut self, channel: Channel, log_ns: u64, data: &[u8]) -> Result<(), WriteError> {
        let full = self.open.as_ref().is_some_and(|o| {
            o.bytes >= self.limits.max_bytes
                || o.first_ns
                    .is_some_and(|f| log_ns.saturating_sub(f) >= self.limits.max_ns)
        });
        if full {
            self.close_file()?;
        }
        if self.open.is_none() {
            self.open_next()?;
        }
        let Some(i) = CHANNELS.iter().position(|&c| c == channel) else {
            return Ok(());
        };
        let topic = self.specs[i].topic;
        let Some(o) = self.open.as_mut() else {
            return Ok(());
        };
        let id = o.ids[i];
        let seq = *self.counts.get(topic).unwrap_or(&0) as u32;
        let r = o.writer.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: id,
                sequence: seq,
                log_time: log_ns,
                publish_time: log_ns,
            },
            data,
        );
        if let Err(e) = r {
            let path = o.path.clone();
            return Err(self.err(&path, e));
        }
        o.first_ns.get_or_insert(log_ns);
        o.bytes += data.len() as u64;
        *self.counts.entry(topic).or_insert(0) += 1;
        Ok(())
    }

    fn close_file(&mut self) -> Result<(), WriteError> {
        if let Some(mut o) = self.open.take() {
            o.writer.finish().map_err(|e| self.err(&o.path, e))?;
            // Flush the buffered tail now, not when the writer drops.
            use std::io::Write;
            o.writer
                .into_inner()
                .flush()
                .map_err(|e| self.err(&o.path, mcap::McapError::Io(e)))?;
        }
        Ok(())
    }

    /// Closes the open file (its summary and index written).
    pub fn finish(&mut self) -> Result<(), WriteError> {
        self.close_file()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read_all(path: &Path) -> Vec<(String, u64, Vec<u8>)> {
        let bytes = std::fs::read(path).expect("file");
        mcap::MessageStream::new(&bytes)
            .expect("mcap")
            .map(|m| {
                let m = m.expect("message");
                (m.channel.topic.clone(), m.log_time, m.data.to_vec())
            })
            .collect()
    }

    #[test]
    fn files_rotate_by_size_and_time_and_each_opens_alone() {
        let dir = tempfile::tempdir().expect("tmp");
        let mut r = Recording::new(
            dir.path(),
            "t",
            Limits {
                max_bytes: 2000,
                max_ns: 1_000_000_000,
            },
            Embedded {
                config_toml: "[robot]\nname = \"x\"\n".into(),
                calibration_json: "{}".into(),
                facts: BTreeMap::new(),
            },
        )
        .expect("recording");
        // 1206-byte datagrams: the third goes to a second file (size);
        // one 2 s later to a third (time).
        for (k, t) in [0u64, 1, 2].iter().enumerate() {
            r.write(Channel::Vlp16Data, t * 1000, &[k as u8; 1206])
                .expect("write");
        }
        r.write(Channel::Vlp16Position, 2_000_000_000, &[9; 512])
            .expect("write");
        r.finish().expect("finish");
        assert_eq!(r.files.len(), 3);
        let per: Vec<usize> = r.files.iter().map(|f| read_all(f).len()).collect();
        assert_eq!(per, [2, 1, 1]);
        let second = read_all(&r.files[1]);
        assert_eq!(second[0].0, "/vlp16/data");
        assert_eq!(second[0].2, vec![2u8; 1206]);
        assert_eq!(r.counts.get("/vlp16/data"), Some(&3));
        // Every file has the config attached.
        let bytes = std::fs::read(&r.files[2]).expect("file");
        let summary = mcap::Summary::read(&bytes).expect("summary").expect("some");
        assert_eq!(summary.attachment_indexes.len(), 2);
        assert!(summary.channels.len() >= CHANNELS.len());
    }
}
