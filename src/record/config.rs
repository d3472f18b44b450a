//! `[record]`: MCAP recordings of the raw sensor data and the processed
//! data (see `docs/recording.md`).

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

/// `[record]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecordConfig {
    /// Record (also `hazardd run --record DIR`).
    pub enabled: bool,
    /// Where the `.mcap` files go (created if missing).
    pub dir: PathBuf,
    /// A file reaching this size is closed and the next one opened.
    pub max_file_mib: u64,
    /// A file holding this many seconds of data is closed and the next one
    /// opened.
    pub max_file_s: u64,
    /// Messages waiting for the writer thread; when the disk is slower than
    /// the sensors the newest are dropped and counted, the pipeline never
    /// waits.
    pub queue: usize,
    /// (hot) Record one thermal frame in this many.
    pub thermal_every: u32,
    /// (hot) The map's layers are recorded at most this often (they are
    /// the bulk of a file otherwise).
    pub map_period_ms: u64,
    /// Less free space than this on the recording's disk: `disk_full`,
    /// recording stops (the hazard log needs the rest), the daemon goes on.
    pub min_free_mib: u64,
}

impl Default for RecordConfig {
    fn default() -> Self {
        RecordConfig {
            enabled: false,
            dir: PathBuf::from("/var/lib/hazardd/recordings"),
            max_file_mib: 1024,
            max_file_s: 600,
            queue: 4096,
            thermal_every: 1,
            map_period_ms: 5000,
            min_free_mib: 500,
        }
    }
}

impl RecordConfig {
    /// Each key that is out of range, with why.
    pub fn problems(&self) -> Vec<(&'static str, String)> {
        let mut p = Vec::new();
        if self.max_file_mib == 0 {
            p.push(("record.max_file_mib", "must be at least 1".into()));
        }
        if self.max_file_s == 0 {
            p.push(("record.max_file_s", "must be at least 1".into()));
        }
        if self.queue == 0 {
            p.push(("record.queue", "must be at least 1".into()));
        }
        if self.thermal_every == 0 {
            p.push((
                "record.thermal_every",
                "must be at least 1 (1 records every frame)".into(),
            ));
        }
        if self.map_period_ms < 100 {
            p.push(("record.map_period_ms", "must be at least 100".into()));
        }
        p
    }
}
