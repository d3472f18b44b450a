//! Recording: the raw sensor data exactly as received and the processed
//! data, into MCAP files a mission engineer scrubs in Foxglove or
//! Lichtblick and `hazardd replay` feeds back through the pipeline
//! (`docs/recording.md` lists the topics and their encodings).
//!
//! The sensor tasks hand what they receive to a [`Tap`]; it only queues
//! (a bounded queue, newest dropped and counted when full), and one writer
//! thread encodes and writes ([`writer::Recording`]), so a slow disk
//! never stalls a packet path. Encoding is pure ([`encode`]).

pub mod config;
pub mod encode;
pub mod writer;

use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::mpsc::{SyncSender, TrySendError};
use std::sync::{Arc, Mutex};

pub use config::RecordConfig;

use crate::feed::protocol::Topic;
use crate::pipeline::map::rotation::MapRotation;
use crate::pose::Pose;

/// The raw channels: bytes exactly as received.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RawTopic {
    /// A VLP-16 data datagram (the UDP payload, 1206 bytes).
    Vlp16Data,
    /// A VLP-16 position datagram (the UDP payload, 512 bytes).
    Vlp16Position,
    /// One MPR frame as on the serial line (header, payload, CRC).
    RadarFrame,
}

/// One message for the writer thread. Times are host receive times, ns
/// since the Unix epoch (the MCAP log time).
#[derive(Debug, Clone)]
pub enum Item {
    /// Raw bytes.
    Raw {
        /// Which channel.
        topic: RawTopic,
        /// Receive time.
        log_ns: u64,
        /// The bytes.
        data: Vec<u8>,
    },
    /// A thermal frame (recorded as centi-kelvin `mono16`).
    Thermal(Arc<thermal::ThermalFrame>),
    /// A complete VLP-16 rotation (its decoded point cloud).
    Cloud(Arc<vlp16::Rotation>),
    /// One rotation's fused obstacle scan and tempered scan, with the
    /// robot's pose.
    Scans {
        /// The rotation's host time.
        log_ns: u64,
        /// The robot in the map frame.
        robot: Pose,
        /// The scans.
        rotation: Box<MapRotation>,
    },
    /// A feed line (hazard event, health report, pose).
    Line {
        /// Its topic.
        topic: Topic,
        /// When it was published.
        log_ns: u64,
        /// The JSON line.
        line: Arc<str>,
    },
    /// A pose the pipeline was given, not one it estimated: odometry
    /// (`odometry`), or the robot's pose from the simulator or `ingest`
    /// with the SLAM off (`pose`). Inputs, so a replay has them.
    PoseInput {
        /// Odometry (true) or the robot's pose (false).
        odometry: bool,
        /// Its host time.
        log_ns: u64,
        /// The pose.
        pose: Pose,
        /// Who sent it (`sim`, `ingest`, `sim_truth`, ...).
        source: &'static str,
    },
    /// A batch of auxiliary readings (gas), as the monitors got it: an
    /// input, so a replay has it.
    Readings {
        /// When it arrived.
        log_ns: u64,
        /// The readings as JSON (`{"readings":[...]}`).
        json: String,
    },
    /// The stitched map.
    Map {
        /// When it was taken.
        log_ns: u64,
        /// The map.
        snapshot: Arc<crate::tasks::map::MapSnapshot>,
    },
}

/// Counters shared by the taps, the writer thread and the record task.
#[derive(Debug, Default)]
pub struct Stats {
    /// Messages written.
    pub written: AtomicU64,
    /// Messages dropped: the queue was full (a slow disk).
    pub dropped: AtomicU64,
    /// Bytes of message data written.
    pub bytes: AtomicU64,
    /// Files opened.
    pub files: AtomicU64,
}

impl Stats {
    /// Written and dropped since `reported` into `health`'s counters;
    /// gives (written, dropped) so far.
    pub fn report(
        &self,
        health: &crate::health::Component,
        reported: &mut (u64, u64),
    ) -> (u64, u64) {
        let (w, d) = (
            self.written.load(Ordering::Relaxed),
            self.dropped.load(Ordering::Relaxed),
        );
        health.data(w.saturating_sub(reported.0));
        health.dropped(d.saturating_sub(reported.1));
        *reported = (w, d);
        (w, d)
    }
}

/// One consumer of the tapped data (the recording, the live view): a
/// bounded queue to its own thread, and its counters.
#[derive(Debug, Default)]
pub struct Sink {
    active: AtomicBool,
    tx: Mutex<Option<SyncSender<Item>>>,
    /// The counters of the running (or last) consumer.
    pub stats: Arc<Stats>,
}

impl Sink {
    /// Whether it is fed.
    #[inline]
    pub fn active(&self) -> bool {
        self.active.load(Ordering::Relaxed)
    }

    /// Starts feeding `tx`.
    pub fn start(&self, tx: SyncSender<Item>) {
        if let Ok(mut g) = self.tx.lock() {
            *g = Some(tx);
        }
        self.active.store(true, Ordering::Relaxed);
    }

    /// Stops feeding (the consumer's thread then drains its queue).
    pub fn stop(&self) {
        self.active.store(false, Ordering::Relaxed);
        if let Ok(mut g) = self.tx.lock() {
            *g = None;
        }
    }

    /// Hands one line of the hub's broadcast to this consumer (its map
    /// topic is taken from the hub's map instead, at the consumer's own
    /// rate); a broadcast this consumer fell behind counts as dropped.
    /// False once the broadcast has closed.
    pub fn feed_line(
        &self,
        received: Result<crate::hub::Outbound, tokio::sync::broadcast::error::RecvError>,
    ) -> bool {
        use tokio::sync::broadcast::error::RecvError;
        match received {
            Ok(o) if o.topic != Topic::Map => self.send(Item::Line {
                topic: o.topic,
                log_ns: vlp16::source::now_ns().max(0) as u64,
                line: o.line,
            }),
            Ok(_) => {}
            Err(RecvError::Lagged(n)) => {
                self.stats.dropped.fetch_add(n, Ordering::Relaxed);
            }
            Err(RecvError::Closed) => return false,
        }
        true
    }

    /// Queues `item`; a full queue drops it (counted).
    pub fn send(&self, item: Item) {
        if !self.active() {
            return;
        }
        let Ok(g) = self.tx.lock() else { return };
        let Some(tx) = g.as_ref() else { return };
        match tx.try_send(item) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => {
                self.stats.dropped.fetch_add(1, Ordering::Relaxed);
            }
            // The consumer stopped (disk full, write error): its task
            // reports it; nothing more to queue.
            Err(TrySendError::Disconnected(_)) => {
                self.active.store(false, Ordering::Relaxed);
            }
        }
    }
}

/// Where the sensor tasks hand their data to the recording and the live
/// view. Inactive (two relaxed loads per call) unless one of them runs.
/// The raw datagrams go to the recording only: the live view shows
/// processed data.
#[derive(Debug, Default)]
pub struct Tap {
    /// The MCAP recording.
    pub record: Sink,
    /// The Foxglove WebSocket live view.
    pub viz: Sink,
    thermal_every: AtomicU32,
    thermal_seen: AtomicU64,
}

impl Tap {
    /// Whether a recording or a live view runs.
    #[inline]
    pub fn active(&self) -> bool {
        self.record.active() || self.viz.active()
    }

    /// Starts the recording into `tx`.
    pub fn start(&self, tx: SyncSender<Item>, thermal_every: u32) {
        self.set_thermal_every(thermal_every);
        self.record.start(tx);
    }

    /// Stops the recording (the writer thread then drains and closes its
    /// file).
    pub fn stop(&self) {
        self.record.stop();
    }

    /// `[record] thermal_every`, hot.
    pub fn set_thermal_every(&self, n: u32) {
        self.thermal_every.store(n.max(1), Ordering::Relaxed);
    }

    /// Queues an item to every running consumer (`make` is called once
    /// per consumer, so an item is only built when someone takes it).
    pub fn send_with(&self, make: impl Fn() -> Item) {
        if self.record.active() {
            self.record.send(make());
        }
        if self.viz.active() {
            self.viz.send(make());
        }
    }

    /// Queues `item` to the recording.
    pub fn send(&self, item: Item) {
        self.record.send(item);
    }

    /// Raw bytes received at `host_ns`.
    #[inline]
    pub fn raw(&self, topic: RawTopic, host_ns: i64, data: &[u8]) {
        if self.record.active() {
            self.record.send(Item::Raw {
                topic,
                log_ns: host_ns.max(0) as u64,
                data: data.to_vec(),
            });
        }
    }

    /// A thermal frame: to the recording decimated by `[record]
    /// thermal_every`, to the live view all (it decimates by time).
    pub fn thermal(&self, frame: &Arc<thermal::ThermalFrame>) {
        if self.record.active() {
            let k = self.thermal_seen.fetch_add(1, Ordering::Relaxed);
            if k.is_multiple_of(u64::from(self.thermal_every.load(Ordering::Relaxed).max(1))) {
                self.record.send(Item::Thermal(frame.clone()));
            }
        }
        if self.viz.active() {
            self.viz.send(Item::Thermal(frame.clone()));
        }
    }

    /// A complete rotation.
    pub fn cloud(&self, rotation: &Arc<vlp16::Rotation>) {
        self.send_with(|| Item::Cloud(rotation.clone()));
    }

    /// A pose input (see [`Item::PoseInput`]).
    pub fn pose_input(&self, odometry: bool, host_ns: i64, pose: Pose, source: &'static str) {
        // The live view draws the estimated pose (`/tf`), not the inputs.
        self.record.send(Item::PoseInput {
            odometry,
            log_ns: host_ns.max(0) as u64,
            pose,
            source,
        });
    }

    /// A batch of auxiliary readings (to the recording only).
    pub fn readings(&self, host_ns: i64, readings: &[crate::feed::protocol::Reading]) {
        if self.record.active() {
            self.record.send(Item::Readings {
                log_ns: host_ns.max(0) as u64,
                json: serde_json::json!({ "readings": readings }).to_string(),
            });
        }
    }

    /// One rotation's scans, placed.
    pub fn scans(&self, host_ns: i64, robot: Pose, rotation: &MapRotation) {
        self.send_with(|| Item::Scans {
            log_ns: host_ns.max(0) as u64,
            robot,
            rotation: Box::new(rotation.clone()),
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_queue_drops_and_counts_and_never_waits() {
        let tap = Tap::default();
        // Off: nothing is queued, nothing counted.
        tap.raw(RawTopic::Vlp16Data, 1, &[0; 4]);
        assert_eq!(tap.record.stats.dropped.load(Ordering::Relaxed), 0);
        let (tx, rx) = std::sync::mpsc::sync_channel(2);
        tap.start(tx, 1);
        // Nobody reads: two fit, the rest are dropped at once.
        for k in 0..10 {
            tap.raw(RawTopic::Vlp16Data, k, &[k as u8; 4]);
        }
        assert_eq!(tap.record.stats.dropped.load(Ordering::Relaxed), 8);
        let got: Vec<u64> = rx
            .try_iter()
            .map(|i| match i {
                Item::Raw { log_ns, .. } => log_ns,
                _ => u64::MAX,
            })
            .collect();
        assert_eq!(got, [0, 1]);
        // The writer gone (a failed disk): the tap turns itself off.
        drop(rx);
        tap.raw(RawTopic::Vlp16Data, 11, &[0; 4]);
        assert!(!tap.active());
    }

    #[test]
    fn thermal_frames_are_decimated() {
        let tap = Tap::default();
        let (tx, rx) = std::sync::mpsc::sync_channel(100);
        tap.start(tx, 3);
        let f = Arc::new(thermal::ThermalFrame::from_centikelvin(1, 1, &[29315]));
        for _ in 0..9 {
            tap.thermal(&f);
        }
        assert_eq!(rx.try_iter().count(), 3);
    }
}
