//! The durable hazard log: append-only JSON lines in the state directory.
//!
//! Each line is exactly the feed's `hazard` message, so a replay sends the
//! stored bytes unchanged. Raise and clear events are fsynced (the operator
//! must never lose those across a crash); updates are written but synced
//! with the next raise/clear or at shutdown. Files rotate by size:
//! `hazards.jsonl` is current, `hazards.1.jsonl` the newest rotated one.
//! A torn last line (a crash mid-write) is cut off at start-up, and the seq
//! continues from the last complete record.
//!
//! A failed write (a full disk, an I/O error) loses nothing and stops
//! nothing: the event still gets its seq and its line, which the hub
//! broadcasts; the line waits in a bounded queue ([`MAX_PENDING_BYTES`])
//! with everything after it, in seq order, and [`HazardLog::retry`] writes
//! them when space returns. Because a failed write may have left part of a
//! line, the file is first truncated back to its last complete record, so
//! no record is ever appended onto a torn one. While anything waits,
//! [`HazardLog::status`] says how much and why, for health and the
//! `disk_full` hazard.
//!
//! The state directory is locked ([`StateLock`]): two daemons appending to
//! one log would interleave and repeat seqs.

use std::collections::{BTreeMap, VecDeque};
use std::fs::{self, File, OpenOptions};
use std::io::{self, BufRead, BufReader, Write};
use std::path::{Path, PathBuf};

use crate::config::HazardLogConfig;
use crate::feed::protocol::ServerMsg;
use crate::hazard::{Hazard, HazardState};

const CURRENT: &str = "hazards.jsonl";
const LOCK: &str = "hazardd.lock";

/// Lines waiting for the disk are bounded by bytes (about 20 000 events):
/// past it the oldest waiting lines are dropped, and counted.
pub const MAX_PENDING_BYTES: usize = 16 << 20;

/// An exclusive lock on the state directory, held for the daemon's life
/// (the kernel drops it when the process dies, however it dies).
#[derive(Debug)]
pub struct StateLock {
    _file: File,
}

impl StateLock {
    /// Locks `dir/hazardd.lock` and writes our pid into it; fails at once,
    /// naming the holder's pid, when another process holds it.
    pub fn acquire(dir: &Path) -> io::Result<StateLock> {
        fs::create_dir_all(dir)?;
        let path = dir.join(LOCK);
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)?;
        match file.try_lock() {
            Ok(()) => {}
            Err(fs::TryLockError::WouldBlock) => {
                let holder = fs::read_to_string(&path).unwrap_or_default();
                let holder = holder.trim();
                let who = if holder.is_empty() {
                    "another process".to_string()
                } else {
                    format!("pid {holder}")
                };
                return Err(io::Error::new(
                    io::ErrorKind::WouldBlock,
                    format!(
                        "{} is locked by {who}: another hazardd runs on this state_dir",
                        path.display()
                    ),
                ));
            }
            Err(fs::TryLockError::Error(e)) => return Err(e),
        }
        file.set_len(0)?;
        writeln!(file, "{}", std::process::id())?;
        file.sync_data()?;
        Ok(StateLock { _file: file })
    }
}

/// What [`HazardLog::append`] did with one event.
#[derive(Debug, Clone)]
pub struct Appended {
    /// Its seq.
    pub seq: u64,
    /// The line (with its newline), for broadcasting.
    pub line: String,
    /// Written (and, for raise and clear, fsynced) before returning.
    pub durable: bool,
}

/// Whether everything is on disk.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LogStatus {
    /// Events waiting to be written.
    pub pending: usize,
    /// Events dropped from a full waiting queue since start-up.
    pub lost: u64,
    /// The last write error, while anything waits.
    pub error: Option<String>,
}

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
    /// Bytes of complete records in the current file.
    size: u64,
    last_seq: u64,
    /// Records written since the last fsync.
    unsynced: bool,
    /// A raise or clear was written but its fsync failed.
    sync_owed: bool,
    /// A write failed after `size`: part of a line may be there.
    torn_tail: bool,
    /// Events with their seq and line, not yet written, oldest first.
    pending: VecDeque<(u64, String)>,
    pending_bytes: usize,
    lost: u64,
    error: Option<String>,
    #[cfg(test)]
    fault: Option<Fault>,
}

/// Unit tests: the file system has `bytes_left` of space, then ENOSPC.
#[cfg(test)]
#[derive(Debug, Clone, Copy)]
struct Fault {
    bytes_left: u64,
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
                sync_owed: false,
                torn_tail: false,
                pending: VecDeque::new(),
                pending_bytes: 0,
                lost: 0,
                error: None,
                #[cfg(test)]
                fault: None,
            },
            rec,
        ))
    }

    /// The newest seq written (0 for an empty log).
    pub fn last_seq(&self) -> u64 {
        self.last_seq
    }

    /// Appends an event, assigning the next seq. It is written at once
    /// when the disk allows; otherwise it waits (module doc) and `durable`
    /// is false. Either way the line is the one the log will hold.
    pub fn append(&mut self, hazard: &Hazard) -> Appended {
        let seq = self.last_seq + 1;
        self.last_seq = seq;
        let line = ServerMsg::Hazard {
            seq,
            hazard: hazard.clone(),
        }
        .to_line();
        self.pending_bytes += line.len();
        self.pending.push_back((seq, line.clone()));
        while self.pending_bytes > MAX_PENDING_BYTES {
            let Some((_, old)) = self.pending.pop_front() else {
                break;
            };
            self.pending_bytes -= old.len();
            self.lost += 1;
        }
        let must_sync = matches!(hazard.state, HazardState::Raised | HazardState::Cleared);
        let durable = self.drain(must_sync).is_ok();
        Appended { seq, line, durable }
    }

    /// Writes what waits (the hub calls it on every tick); Ok when
    /// everything is on disk.
    pub fn retry(&mut self) -> io::Result<()> {
        if self.pending.is_empty() && !self.sync_owed && !self.torn_tail {
            return Ok(());
        }
        self.drain(true)
    }

    /// What waits for the disk.
    pub fn status(&self) -> LogStatus {
        LogStatus {
            pending: self.pending.len(),
            lost: self.lost,
            error: self.error.clone(),
        }
    }

    /// Syncs pending updates (at shutdown); an error when events could
    /// not be written.
    pub fn flush(&mut self) -> io::Result<()> {
        // Writes what waits, then fsyncs everything written.
        self.drain(true)
    }

    /// Writes the waiting lines in order, after truncating a torn tail;
    /// fsyncs when `sync` (or a sync is owed). Records the error.
    fn drain(&mut self, sync: bool) -> io::Result<()> {
        let r = self.try_drain(sync || self.sync_owed);
        match &r {
            Ok(()) => self.error = None,
            Err(e) => self.error = Some(e.to_string()),
        }
        r
    }

    fn try_drain(&mut self, sync: bool) -> io::Result<()> {
        if self.torn_tail {
            self.file.set_len(self.size)?;
            self.torn_tail = false;
        }
        while let Some((seq, line)) = self.pending.pop_front() {
            if let Err(e) = self.write_record(line.as_bytes()) {
                self.pending.push_front((seq, line));
                return Err(e);
            }
            self.pending_bytes -= line.len();
        }
        if sync && self.unsynced {
            self.sync_owed = true;
            self.file.sync_data()?;
            self.unsynced = false;
            self.sync_owed = false;
        }
        Ok(())
    }

    /// One complete record at the end of the file, rotating first if it
    /// would overflow it.
    fn write_record(&mut self, line: &[u8]) -> io::Result<()> {
        let len = line.len() as u64;
        if self.size > 0 && self.size + len > self.cfg.max_file_bytes {
            self.rotate()?;
        }
        self.torn_tail = true;
        self.write(line)?;
        self.torn_tail = false;
        self.size += len;
        self.unsynced = true;
        Ok(())
    }

    #[cfg(not(test))]
    fn write(&mut self, line: &[u8]) -> io::Result<()> {
        self.file.write_all(line)
    }

    /// With a fault set, writes what fits (a torn line) and then fails as
    /// a full disk does.
    #[cfg(test)]
    fn write(&mut self, line: &[u8]) -> io::Result<()> {
        let Some(f) = &mut self.fault else {
            return self.file.write_all(line);
        };
        let fits = (f.bytes_left as usize).min(line.len());
        f.bytes_left -= fits as u64;
        self.file.write_all(&line[..fits])?;
        if fits < line.len() {
            return Err(io::Error::from_raw_os_error(libc::ENOSPC));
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
    // Nothing was rotated away that the caller lacks: the oldest kept
    // event follows `since` (saturating: since_seq may be u64::MAX).
    let complete = first_seq.is_none_or(|f| f <= since.saturating_add(1));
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
            assert_eq!(log.append(&hz("a", HazardState::Raised)).seq, 1);
            assert_eq!(log.append(&hz("b", HazardState::Raised)).seq, 2);
            assert!(log.append(&hz("a", HazardState::Cleared)).durable);
        }
        let path = dir.path().join(CURRENT);
        let mut f = OpenOptions::new().append(true).open(&path).unwrap();
        f.write_all(br#"{"type":"hazard","seq":4,"haz"#).unwrap();
        drop(f);
        let (mut log, rec) = HazardLog::open(dir.path(), cfg.clone()).unwrap();
        assert!(rec.torn_bytes > 0);
        assert_eq!(log.last_seq(), 3);
        assert_eq!(rec.active.keys().collect::<Vec<_>>(), vec!["b"]);
        assert_eq!(log.append(&hz("c", HazardState::Raised)).seq, 4);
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
            assert!(
                log.append(&hz(&format!("h{i}"), HazardState::Updated))
                    .durable
            );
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

    /// Every line of the current file parses as one record; their seqs.
    fn seqs_on_disk(dir: &Path) -> Vec<u64> {
        let text = fs::read_to_string(dir.join(CURRENT)).unwrap();
        assert!(text.is_empty() || text.ends_with('\n'), "a torn tail");
        text.lines()
            .map(|l| {
                parse_record(l)
                    .unwrap_or_else(|| panic!("not one record: {l:?}"))
                    .0
            })
            .collect()
    }

    #[test]
    fn a_full_disk_loses_nothing_and_never_appends_onto_a_torn_line() {
        let dir = tempfile::tempdir().unwrap();
        let (mut log, _) = HazardLog::open(dir.path(), HazardLogConfig::default()).unwrap();
        assert!(log.append(&hz("a", HazardState::Raised)).durable);
        // Room for half a record: the next write tears.
        log.fault = Some(Fault { bytes_left: 40 });
        let mut broadcast = vec![1];
        for (i, state) in [
            HazardState::Raised,
            HazardState::Updated,
            HazardState::Cleared,
        ]
        .into_iter()
        .enumerate()
        {
            let a = log.append(&hz(&format!("b{i}"), state));
            assert!(!a.durable);
            assert!(a.line.ends_with('\n'));
            broadcast.push(a.seq);
            if i == 0 {
                let raw = fs::read(dir.path().join(CURRENT)).unwrap();
                assert!(!raw.ends_with(b"\n"), "the failed write left a torn line");
            }
        }
        assert_eq!(
            broadcast,
            vec![1, 2, 3, 4],
            "seqs go on while the disk is full"
        );
        let st = log.status();
        assert_eq!(st.pending, 3);
        assert!(st.error.as_deref().unwrap().contains("No space"), "{st:?}");
        assert!(log.retry().is_err(), "still full");
        // Space returns.
        log.fault = None;
        log.retry().unwrap();
        assert_eq!(log.status(), LogStatus::default());
        assert!(log.append(&hz("c", HazardState::Raised)).durable);
        broadcast.push(5);
        assert_eq!(
            seqs_on_disk(dir.path()),
            broadcast,
            "every broadcast event, in order"
        );
        // And a restart sees them all.
        drop(log);
        let (log, rec) = HazardLog::open(dir.path(), HazardLogConfig::default()).unwrap();
        assert_eq!((log.last_seq(), rec.torn_bytes, rec.bad_lines), (5, 0, 0));
    }

    #[test]
    fn the_waiting_queue_is_bounded_and_counts_what_it_drops() {
        let dir = tempfile::tempdir().unwrap();
        let (mut log, _) = HazardLog::open(dir.path(), HazardLogConfig::default()).unwrap();
        log.fault = Some(Fault { bytes_left: 0 });
        let line = log.append(&hz("x", HazardState::Updated)).line.len();
        let n = MAX_PENDING_BYTES / line + 10;
        for _ in 1..n {
            log.append(&hz("x", HazardState::Updated));
        }
        let st = log.status();
        // Lines grow with their seq's digits: at least the 10 over.
        assert!(st.lost >= 10, "{st:?}");
        assert!(log.pending_bytes <= MAX_PENDING_BYTES);
        assert_eq!(st.pending as u64 + st.lost, n as u64);
        log.fault = None;
        log.retry().unwrap();
        let seqs = seqs_on_disk(dir.path());
        assert_eq!(*seqs.last().unwrap(), n as u64, "the newest kept");
        assert!(seqs.windows(2).all(|w| w[1] == w[0] + 1));
    }

    #[test]
    fn a_second_lock_on_the_state_dir_names_the_holder() {
        let dir = tempfile::tempdir().unwrap();
        let held = StateLock::acquire(dir.path()).unwrap();
        // flock locks belong to the open file: a second open is refused
        // even within one process, as a second daemon would be.
        let e = StateLock::acquire(dir.path()).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains(&format!("pid {}", std::process::id())),
            "{msg}"
        );
        drop(held);
        StateLock::acquire(dir.path()).unwrap();
    }
}
