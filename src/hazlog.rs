//! The durable hazard log: append-only JSON lines in the state directory.
//!
//! Each line is exactly the feed's `hazard` message, so a replay sends the
//! stored bytes unchanged. Raise and clear events are fsynced (the operator
//! must never lose those across a crash); updates are written but synced
//! with the next raise/clear or at shutdown. Files rotate by size:
//! `hazards.jsonl` is current, `hazards.1.jsonl` the newest rotated one.
//! A torn last line (a crash mid-write) is cut off at start-up, and the seq
//! continues from the last complete record.

use std::collections::BTreeMap;
use std::fs::{self, File, OpenOptions};
use std::io::{self, BufRead, BufReader, Write};
use std::path::{Path, PathBuf};

use crate::config::HazardLogConfig;
use crate::feed::protocol::ServerMsg;
use crate::hazard::{Hazard, HazardState};

const CURRENT: &str = "hazards.jsonl";

/// What start-up found in the log.
#[derive(Debug, Default)]
pub struct Recovery {
    /// Hazards whose latest event is not `cleared`, by id.
    pub active: BTreeMap<String, (u64, Hazard)>,
    /// Bytes cut off the end of the current file (a torn write).
    pub torn_bytes: u64,
    /// Complete lines that did not parse (skipped).
    pub bad_lines: u64,
}

/// The open log.
#[derive(Debug)]
pub struct HazardLog {
    dir: PathBuf,
    cfg: HazardLogConfig,
    file: File,
    size: u64,
    last_seq: u64,
    unsynced: bool,
}

fn rotated(dir: &Path, n: usize) -> PathBuf {
    dir.join(format!("hazards.{n}.jsonl"))
}

/// Log files, oldest first.
fn files_oldest_first(dir: &Path, max_files: usize) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = (1..=max_files)
        .rev()
        .map(|n| rotated(dir, n))
        .filter(|p| p.exists())
        .collect();
    let cur = dir.join(CURRENT);
    if cur.exists() {
        v.push(cur);
    }
    v
}

fn parse_record(line: &str) -> Option<(u64, Hazard)> {
    match serde_json::from_str::<ServerMsg>(line).ok()? {
        ServerMsg::Hazard { seq, hazard } => Some((seq, hazard)),
        _ => None,
    }
}

impl HazardLog {
    /// Opens (creating) the log in `dir`, repairing a torn tail and
    /// recovering the seq and the still-active hazards.
    pub fn open(dir: &Path, cfg: HazardLogConfig) -> io::Result<(HazardLog, Recovery)> {
        fs::create_dir_all(dir)?;
        let mut rec = Recovery::default();
        let mut last_seq = 0;
        for path in files_oldest_first(dir, cfg.max_files) {
            let is_current = path.ends_with(CURRENT);
            let bytes = fs::read(&path)?;
            let mut good_end = 0usize;
            let mut pos = 0usize;
            while pos < bytes.len() {
                let Some(nl) = bytes[pos..].iter().position(|&b| b == b'\n') else {
                    break;
                };
                let line = &bytes[pos..pos + nl];
                pos += nl + 1;
                match std::str::from_utf8(line).ok().and_then(parse_record) {
                    Some((seq, h)) => {
                        last_seq = last_seq.max(seq);
                        if h.state == HazardState::Cleared {
                            rec.active.remove(&h.id);
                        } else {
                            rec.active.insert(h.id.clone(), (seq, h));
                        }
                    }
                    None if line.is_empty() => {}
                    None => rec.bad_lines += 1,
                }
                good_end = pos;
            }
            if is_current && good_end < bytes.len() {
                rec.torn_bytes = (bytes.len() - good_end) as u64;
                let f = OpenOptions::new().write(true).open(&path)?;
                f.set_len(good_end as u64)?;
                f.sync_all()?;
            }
        }
        let file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(dir.join(CURRENT))?;
        let size = file.metadata()?.len();
        Ok((
            HazardLog {
                dir: dir.to_path_buf(),
                cfg,
                file,
                size,
                last_seq,
                unsynced: false,
            },
            rec,
        ))
    }

    /// The newest seq written (0 for an empty log).
    pub fn last_seq(&self) -> u64 {
        self.last_seq
    }

    /// Appends an event, assigning the next seq; returns the seq and the
    /// exact line written (with its newline) for broadcasting.
    pub fn append(&mut self, hazard: &Hazard) -> io::Result<(u64, String)> {
        let seq = self.last_seq + 1;
        let line = ServerMsg::Hazard {
            seq,
            hazard: hazard.clone(),
        }
        .to_line();
        if self.size > 0 && self.size + line.len() as u64 > self.cfg.max_file_bytes {
            self.rotate()?;
        }
        self.file.write_all(line.as_bytes())?;
        self.size += line.len() as u64;
        self.last_seq = seq;
        if matches!(hazard.state, HazardState::Raised | HazardState::Cleared) {
            self.file.sync_data()?;
            self.unsynced = false;
        } else {
            self.unsynced = true;
        }
        Ok((seq, line))
    }

    /// Syncs pending updates (at shutdown).
    pub fn flush(&mut self) -> io::Result<()> {
        if self.unsynced {
            self.file.sync_data()?;
            self.unsynced = false;
        }
        Ok(())
    }

    fn rotate(&mut self) -> io::Result<()> {
        self.file.sync_all()?;
        let oldest = rotated(&self.dir, self.cfg.max_files);
        if oldest.exists() {
            fs::remove_file(&oldest)?;
        }
        for n in (1..self.cfg.max_files).rev() {
            let from = rotated(&self.dir, n);
            if from.exists() {
                fs::rename(&from, rotated(&self.dir, n + 1))?;
            }
        }
        let cur = self.dir.join(CURRENT);
        if self.cfg.max_files >= 1 {
            fs::rename(&cur, rotated(&self.dir, 1))?;
        }
        self.file = OpenOptions::new().create(true).append(true).open(&cur)?;
        self.size = 0;
        if let Ok(d) = File::open(&self.dir) {
            let _ = d.sync_all();
        }
        Ok(())
    }
}

/// Lines with a seq above `since`, oldest first, and whether the log still
/// reached back that far (false: older events were rotated away).
pub fn read_since(
    dir: &Path,
    max_files: usize,
    since: u64,
    limit: usize,
) -> io::Result<(Vec<(u64, String)>, bool)> {
    let mut out = Vec::new();
    let mut first_seq = None;
    for path in files_oldest_first(dir, max_files) {
        let f = match File::open(&path) {
            Ok(f) => f,
            // Rotated away between listing and opening.
            Err(e) if e.kind() == io::ErrorKind::NotFound => continue,
            Err(e) => return Err(e),
        };
        for line in BufReader::new(f).lines() {
            let line = line?;
            let Some(seq) = seq_of(&line) else { continue };
            first_seq.get_or_insert(seq);
            if seq > since && out.len() < limit {
                out.push((seq, line + "\n"));
            }
        }
    }
    let complete = first_seq.is_none_or(|f| f <= since + 1);
    Ok((out, complete))
}

/// Reads just the seq of a stored line without parsing the hazard.
fn seq_of(line: &str) -> Option<u64> {
    #[derive(serde::Deserialize)]
    struct SeqOnly {
        seq: u64,
    }
    serde_json::from_str::<SeqOnly>(line).ok().map(|s| s.seq)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hazard::{HazardKind, Level, Stamp};

    fn hz(id: &str, state: HazardState) -> Hazard {
        Hazard {
            id: id.into(),
            kind: HazardKind::CpuOverheat,
            level: Level::Warning,
            state,
            first_seen: Stamp::at(std::time::UNIX_EPOCH, None),
            last_seen: Stamp::at(std::time::UNIX_EPOCH, None),
            position: None,
            extent_m: None,
            value: None,
            sources: vec![],
            details: Default::default(),
        }
    }

    #[test]
    fn seq_continues_and_torn_tail_is_cut() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = HazardLogConfig::default();
        {
            let (mut log, _) = HazardLog::open(dir.path(), cfg.clone()).unwrap();
            assert_eq!(log.append(&hz("a", HazardState::Raised)).unwrap().0, 1);
            assert_eq!(log.append(&hz("b", HazardState::Raised)).unwrap().0, 2);
            log.append(&hz("a", HazardState::Cleared)).unwrap();
        }
        let path = dir.path().join(CURRENT);
        let mut f = OpenOptions::new().append(true).open(&path).unwrap();
        f.write_all(br#"{"type":"hazard","seq":4,"haz"#).unwrap();
        drop(f);
        let (mut log, rec) = HazardLog::open(dir.path(), cfg.clone()).unwrap();
        assert!(rec.torn_bytes > 0);
        assert_eq!(log.last_seq(), 3);
        assert_eq!(rec.active.keys().collect::<Vec<_>>(), vec!["b"]);
        assert_eq!(log.append(&hz("c", HazardState::Raised)).unwrap().0, 4);
        let (lines, complete) = read_since(dir.path(), cfg.max_files, 2, 100).unwrap();
        assert!(complete);
        assert_eq!(lines.iter().map(|l| l.0).collect::<Vec<_>>(), vec![3, 4]);
        assert!(lines.iter().all(|l| l.1.ends_with('\n')));
    }

    #[test]
    fn rotation_keeps_max_files_and_reports_truncation() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = HazardLogConfig {
            max_file_bytes: 4096,
            max_files: 2,
        };
        let (mut log, _) = HazardLog::open(dir.path(), cfg.clone()).unwrap();
        for i in 0..100 {
            log.append(&hz(&format!("h{i}"), HazardState::Updated))
                .unwrap();
        }
        assert!(rotated(dir.path(), 2).exists());
        assert!(!rotated(dir.path(), 3).exists());
        let (lines, complete) = read_since(dir.path(), cfg.max_files, 0, 1000).unwrap();
        assert!(!complete, "seq 1 was rotated away");
        let seqs: Vec<u64> = lines.iter().map(|l| l.0).collect();
        assert_eq!(*seqs.last().unwrap(), 100);
        assert!(seqs.windows(2).all(|w| w[1] == w[0] + 1), "contiguous");
        let (log2, _) = HazardLog::open(dir.path(), cfg).unwrap();
        assert_eq!(log2.last_seq(), 100);
        drop(log);
    }
}
