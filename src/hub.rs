//! The hazard hub: the one place detections become hazard events.
//!
//! Detectors send [`HubInput`]s over a drop-oldest channel; the hub task
//! runs them through the [`Tracker`], appends each event to the durable
//! [`HazardLog`] (which assigns the seq) and only then broadcasts the stored
//! line, so anything a client sees live is also in the log for a later
//! `since_seq` replay.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime};

use tokio::sync::{broadcast, watch};

use crate::channel;
use crate::feed::protocol::{Pose, Reading, Topic};
use crate::hazard::{Detection, Hazard, HazardKind, HazardState, Level};
use crate::hazlog::{HazardLog, LogStatus};
use crate::health::{Registry, SystemReport};
use crate::tracker::{Now, Tracker, keyed};

/// What detectors send to the hub.
#[derive(Debug, Clone)]
pub enum HubInput {
    /// One observation.
    Detect(Detection),
    /// The detector knows the condition is over (a lost sensor is back).
    Clear {
        /// Kind of the hazard.
        kind: HazardKind,
        /// Its key.
        key: String,
    },
}

/// A line for the feed's clients.
#[derive(Debug, Clone)]
pub struct Outbound {
    /// Which topic it belongs to.
    pub topic: Topic,
    /// For hazard events, the seq (clients use it to skip replay overlap).
    pub seq: Option<u64>,
    /// The serialized message, with its newline.
    pub line: Arc<str>,
}

/// Auxiliary readings from `ingest`.
#[derive(Debug, Clone)]
pub struct IngestBatch {
    /// The readings.
    pub readings: Vec<Reading>,
    /// When they arrived, host clock, ns since the Unix epoch.
    pub received_ns: i64,
}

#[derive(Debug, Default)]
struct Active {
    seq: u64,
    hazards: BTreeMap<String, (u64, Arc<str>)>,
}

/// Shared state between the hub task, the feed and the detectors.
pub struct Hub {
    out: broadcast::Sender<Outbound>,
    active: Mutex<Active>,
    /// Where the hazard log lives (for replays).
    pub log_dir: PathBuf,
    /// `hazard_log.max_files` at start-up.
    pub log_max_files: usize,
    /// Health counters of every component.
    pub health: Arc<Registry>,
    /// Detections into the hub task.
    pub input: channel::Sender<HubInput>,
    /// `ingest` readings, for the gas monitor.
    pub readings: channel::Sender<IngestBatch>,
    /// The latest robot pose (from `ingest` until SLAM provides it); set
    /// it with [`Hub::set_pose`], which also keeps the history.
    pub pose: watch::Sender<Option<Pose>>,
    /// Recent poses with their host times, to bring sensors sampled at
    /// different times to one instant.
    pub pose_history: Mutex<crate::pose::PoseHistory>,
    /// Latest machine figures from the internal monitor.
    pub system: Mutex<SystemReport>,
    /// When each active hazard was last detected (id → UTC), refreshed
    /// every hub tick: a steady hazard sends no events, but the operator
    /// should see that it is still being detected.
    pub last_detected: Mutex<std::collections::BTreeMap<String, String>>,
    /// Latest radar scan (host time inside), for fusion.
    pub radar_scan: watch::Sender<Option<Arc<mpr::RadarScan>>>,
    /// Latest thermal frame, for temperature mapping.
    pub thermal_frame: watch::Sender<Option<Arc<thermal::ThermalFrame>>>,
    /// Virtual scans of complete rotations, for the perception task.
    pub scans: channel::Sender<LidarScan>,
    /// SLAM scans from the perception task to the SLAM task.
    pub slam_scans: channel::Sender<SlamScan>,
    /// Odometry poses with their host times (`ingest` or the simulator),
    /// for the SLAM's prediction.
    pub odometry: Mutex<OdometryFeed>,
    /// Where the published pose comes from (`slam`, `sim_truth`,
    /// `sim_odometry`, `ingest`), for health.
    pub pose_source: Mutex<&'static str>,
    /// Rotations for the map task (from the SLAM task after its step, or
    /// from perception when the SLAM is off).
    pub map_inputs: channel::Sender<MapInput>,
    /// The latest stitched map, for the feed's `map` topic.
    pub map: watch::Sender<Option<Arc<crate::tasks::map::MapSnapshot>>>,
    /// The latest prediction of the map's layers (the map task adds its
    /// layers to the snapshots it publishes).
    pub prediction: watch::Sender<Option<Arc<crate::pipeline::predict::layers::PredictedMap>>>,
    /// The monitors' latest readings, for the map's Wi-Fi and gas layers.
    pub latest_readings: Mutex<LatestReadings>,
    /// Where the sensor tasks hand raw and processed data to a running
    /// recording and live view (inactive otherwise).
    pub tap: crate::record::Tap,
}

/// The monitors' latest readings with their host times (ns).
#[derive(Debug, Clone, Default)]
pub struct LatestReadings {
    /// Wi-Fi signal, dBm.
    pub wifi_dbm: Option<(i64, f32)>,
    /// Gas concentration per species, ppm.
    pub gas_ppm: BTreeMap<String, (i64, f32)>,
}

/// What perception adds for the map to one rotation.
#[derive(Debug, Clone)]
pub struct MapPart {
    /// The obstacle scan, S_Temp, the hotspots' points, the smoke beams.
    pub rotation: crate::pipeline::map::rotation::MapRotation,
    /// The rotation's hotspot features as perception would raise them
    /// (Algorithm 1's details); the map task raises one hazard per region
    /// of its hotspot layer and carries the nearest feature's details.
    pub features: Vec<Detection>,
    /// The door the flashover detector watches, map frame.
    pub door: Option<[f64; 3]>,
}

/// One rotation for the map task, placed.
#[derive(Debug, Clone)]
pub struct MapInput {
    /// What perception made of it.
    pub part: Box<MapPart>,
    /// Host time of the rotation's middle, ns.
    pub host_ns: i64,
    /// The robot in the map frame then (the SLAM's estimate after this
    /// rotation's step, or the simulator's truth without SLAM).
    pub robot: Pose,
    /// The submap it goes into: the SLAM's newest (id, origin), or (0,
    /// the map frame) without SLAM.
    pub submap: (u64, Pose),
    /// Every SLAM submap's (id, origin) after the step; empty without SLAM.
    pub poses: Vec<(u64, Pose)>,
}

/// One rotation's SLAM scan (the fused scan with as few radar points as
/// possible), in the robot's frame.
#[derive(Debug, Clone)]
pub struct SlamScan {
    /// Host time of the rotation's middle, ns.
    pub host_ns: i64,
    /// The rotation's middle on the LiDAR's clock, seconds past the hour
    /// (on the simulator: the scenario's time).
    pub device_s: f64,
    /// The points, in bearing order.
    pub points: Vec<crate::pipeline::slam::ScanPoint>,
    /// For the map task, when `[map] enabled`: the SLAM task forwards it
    /// with its pose.
    pub map: Option<Box<MapPart>>,
}

/// Odometry as it arrives.
#[derive(Debug, Clone)]
pub struct OdometryFeed {
    /// Poses in the odometry's own frame, by host time.
    pub history: crate::pose::PoseHistory,
    /// Who sends it (`ingest`, `sim`).
    pub source: &'static str,
    /// Host time of the newest, ns (0: none yet).
    pub last_ns: i64,
}

impl OdometryFeed {
    /// The odometry pose at `t_ns`, if odometry arrived within `fresh_ns`
    /// of it.
    pub fn at(&self, t_ns: i64, fresh_ns: i64) -> Option<crate::pose::Pose> {
        if self.last_ns == 0 || (t_ns - self.last_ns).abs() > fresh_ns {
            return None;
        }
        self.history.at(t_ns)
    }
}

/// A virtual 2D scan of one complete rotation.
#[derive(Debug, Clone)]
pub struct LidarScan {
    /// The organized rotation (the perception task builds its virtual
    /// scan, moved by the robot's motion, and SQME pairs its cells).
    pub rotation: Arc<vlp16::Rotation>,
    /// Host time of the rotation's first packet.
    pub host_ns: i64,
}

/// The receiving ends the hub's tasks consume.
pub struct HubReceivers {
    /// Detections for the hub task.
    pub input: channel::Receiver<HubInput>,
    /// Readings for the gas monitor.
    pub readings: channel::Receiver<IngestBatch>,
    /// Virtual scans for the perception task.
    pub scans: channel::Receiver<LidarScan>,
    /// SLAM scans.
    pub slam_scans: channel::Receiver<SlamScan>,
    /// Rotations for the map task.
    pub map_inputs: channel::Receiver<MapInput>,
}

impl Hub {
    /// Whether the SLAM published a pose within the last second: an
    /// ingested `pose` is then ignored (the SLAM owns the pose).
    pub fn slam_owns_pose(&self, now_ns: i64) -> bool {
        let slam = self.pose_source.lock().is_ok_and(|s| *s == "slam");
        slam && self
            .pose_history
            .lock()
            .ok()
            .and_then(|h| h.newest_ns())
            .is_some_and(|t| now_ns - t < 1_000_000_000)
    }

    /// Records an odometry pose from `source` at host time `host_ns`.
    pub fn push_odometry(&self, p: Pose, host_ns: i64, source: &'static str) {
        self.tap.pose_input(true, host_ns, p, source);
        if let Ok(mut o) = self.odometry.lock() {
            o.history.push(host_ns, p);
            o.source = source;
            o.last_ns = host_ns;
        }
    }

    /// Publishes the robot pose from `source`, measured at `host_ns`.
    pub fn set_pose_from(&self, p: Pose, host_ns: i64, source: &'static str) {
        if source != "slam" {
            self.tap.pose_input(false, host_ns, p, source);
        }
        if let Ok(mut s) = self.pose_source.lock() {
            *s = source;
        }
        self.set_pose(p, host_ns);
    }

    /// Publishes the robot pose, measured at host time `host_ns`.
    pub fn set_pose(&self, p: Pose, host_ns: i64) {
        if let Ok(mut h) = self.pose_history.lock() {
            h.push(host_ns, p);
        }
        self.pose.send_replace(Some(p));
    }

    /// Creates the hub; `client_queue` sizes the per-client backlog.
    pub fn new(
        log_dir: PathBuf,
        log_max_files: usize,
        last_seq: u64,
        client_queue: usize,
        channel_capacity: usize,
        health: Arc<Registry>,
    ) -> (Arc<Hub>, HubReceivers) {
        let (out, _) = broadcast::channel(client_queue.max(2));
        let (input, input_rx) = channel::channel(channel_capacity);
        let (readings, readings_rx) = channel::channel(channel_capacity);
        let (pose, _) = watch::channel(None);
        let (radar_scan, _) = watch::channel(None);
        let (thermal_frame, _) = watch::channel(None);
        // A few rotations: perception that falls behind drops the oldest.
        let (scans, scans_rx) = channel::channel(4);
        // The SLAM keeps up or drops the oldest scans (and says so).
        let (slam_scans, slam_scans_rx) = channel::channel(8);
        let (map_inputs, map_inputs_rx) = channel::channel(8);
        let (map, _) = watch::channel(None);
        let (prediction, _) = watch::channel(None);
        let hub = Arc::new(Hub {
            out,
            active: Mutex::new(Active {
                seq: last_seq,
                hazards: BTreeMap::new(),
            }),
            log_dir,
            log_max_files,
            health,
            input,
            readings,
            pose,
            pose_history: Mutex::new(crate::pose::PoseHistory::new(5_000_000_000)),
            system: Mutex::new(SystemReport::default()),
            last_detected: Mutex::new(Default::default()),
            radar_scan,
            thermal_frame,
            scans,
            slam_scans,
            odometry: Mutex::new(OdometryFeed {
                history: crate::pose::PoseHistory::new(5_000_000_000),
                source: "none",
                last_ns: 0,
            }),
            pose_source: Mutex::new("none"),
            map_inputs,
            map,
            prediction,
            latest_readings: Mutex::new(LatestReadings::default()),
            tap: crate::record::Tap::default(),
        });
        (
            hub,
            HubReceivers {
                input: input_rx,
                readings: readings_rx,
                scans: scans_rx,
                slam_scans: slam_scans_rx,
                map_inputs: map_inputs_rx,
            },
        )
    }

    /// The newest seq.
    pub fn seq(&self) -> u64 {
        self.active.lock().unwrap_or_else(|p| p.into_inner()).seq
    }

    /// A live receiver of everything broadcast from now on.
    pub fn subscribe(&self) -> broadcast::Receiver<Outbound> {
        self.out.subscribe()
    }

    /// Hands a batch of auxiliary readings (gas: the feed's `ingest`, the
    /// simulated gas sensor) to the monitors, and to a running recording
    /// (`/input/readings`: they are inputs, so a replay has them). A full
    /// queue drops the batch (counted by the gas monitor's health).
    pub fn push_readings(&self, readings: Vec<Reading>) {
        let received_ns = vlp16::source::now_ns();
        self.tap.readings(received_ns, &readings);
        self.readings.send(IngestBatch {
            readings,
            received_ns,
        });
    }

    /// Broadcasts a non-hazard line (health). Nobody listening is fine.
    pub fn publish(&self, topic: Topic, line: String) {
        let _ = self.out.send(Outbound {
            topic,
            seq: None,
            line: line.into(),
        });
    }

    /// The active hazards' latest events and the seq they are current at.
    pub fn snapshot(&self) -> (u64, Vec<(u64, Arc<str>)>) {
        let a = self.active.lock().unwrap_or_else(|p| p.into_inner());
        let mut v: Vec<_> = a.hazards.values().cloned().collect();
        v.sort_by_key(|x| x.0);
        (a.seq, v)
    }

    /// Count of active hazards.
    pub fn active_count(&self) -> usize {
        self.active
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .hazards
            .len()
    }

    /// The current robot position, when known.
    pub fn position(&self) -> Option<[f64; 3]> {
        self.pose.borrow().map(|p| [p.x, p.y, 0.0])
    }

    /// Sends a detection to the hub task (never blocks).
    pub fn detect(&self, det: Detection) {
        self.input.send(HubInput::Detect(det));
    }

    /// Tells the hub a condition is over.
    pub fn clear(&self, kind: HazardKind, key: &str) {
        self.input.send(HubInput::Clear {
            kind,
            key: key.to_string(),
        });
    }

    fn record(&self, seq: u64, hazard: &Hazard, line: String) {
        let line: Arc<str> = line.into();
        {
            let mut a = self.active.lock().unwrap_or_else(|p| p.into_inner());
            a.seq = seq;
            if hazard.state == HazardState::Cleared {
                a.hazards.remove(&hazard.id);
            } else {
                a.hazards.insert(hazard.id.clone(), (seq, line.clone()));
            }
        }
        let _ = self.out.send(Outbound {
            topic: Topic::Hazards,
            seq: Some(seq),
            line,
        });
    }
}

/// Says a hazard event in the daemon's log: raised and cleared at info (an
/// integrator reading journald sees what the operator saw), updates at
/// debug (they come every second).
fn log_event(h: &Hazard) {
    let value = h
        .value
        .as_ref()
        .map(|m| format!("{} {}", m.value, m.unit))
        .unwrap_or_default();
    let level = format!("{:?}", h.level).to_lowercase();
    match h.state {
        HazardState::Raised => tracing::info!(
            id = %h.id, level = %level, value = %value, position = ?h.position, "hazard raised"
        ),
        HazardState::Cleared => tracing::info!(id = %h.id, "hazard cleared"),
        HazardState::Updated => tracing::debug!(
            id = %h.id, level = %level, value = %value, position = ?h.position, "hazard updated"
        ),
    }
}

/// Runs blocking file I/O (or a long computation) without stalling the
/// other tasks on this worker.
pub(crate) fn blocking<R>(f: impl FnOnce() -> R) -> R {
    use tokio::runtime::{Handle, RuntimeFlavor};
    match Handle::try_current() {
        Ok(h) if h.runtime_flavor() == RuntimeFlavor::MultiThread => tokio::task::block_in_place(f),
        _ => f(),
    }
}

/// The hub's processing state, owned by the hub task.
pub struct HubCore {
    /// The tracker.
    pub tracker: Tracker,
    /// The log.
    pub log: HazardLog,
    origin: Instant,
}

impl HubCore {
    /// Wraps a tracker and an open log.
    pub fn new(tracker: Tracker, log: HazardLog) -> HubCore {
        HubCore {
            tracker,
            log,
            origin: Instant::now(),
        }
    }

    /// Now, for the tracker.
    pub fn now(&self) -> Now {
        Now {
            mono: self.origin.elapsed(),
            utc: SystemTime::now(),
        }
    }

    /// Processes one input; events are logged then broadcast.
    pub fn handle(&mut self, hub: &Hub, input: HubInput) {
        let now = self.now();
        let event = match input {
            HubInput::Detect(d) => self.tracker.observe(keyed(d), now),
            HubInput::Clear { kind, key } => self.tracker.clear_key(kind, &key),
        };
        if let Some(h) = event {
            self.emit(hub, &h);
        }
    }

    /// Ages tracks and emits clears; retries the log's waiting events and
    /// raises (or clears) `disk_full` for the log. Returns the log's status.
    pub fn tick(&mut self, hub: &Hub) -> LogStatus {
        let failing = blocking(|| self.log.retry()).is_err();
        let now = self.now();
        let det = failing.then(|| {
            let st = self.log.status();
            Detection::new(HazardKind::DiskFull, LOG_KEY, Level::Critical)
                .with_source("hazard_log")
                .with_detail("pending_events", st.pending as u64)
                .with_detail("lost_events", st.lost)
                .with_detail("error", st.error.unwrap_or_default())
        });
        let event = match det {
            Some(d) => self.tracker.observe(keyed(d), now),
            None => self.tracker.clear_key(HazardKind::DiskFull, LOG_KEY),
        };
        if let Some(h) = event {
            self.emit(hub, &h);
        }
        for h in self.tracker.tick(now) {
            self.emit(hub, &h);
        }
        let seen = self
            .tracker
            .active()
            .map(|h| (h.id.clone(), h.last_seen.utc.clone()))
            .collect();
        *hub.last_detected.lock().unwrap_or_else(|p| p.into_inner()) = seen;
        self.log.status()
    }

    /// Logs and broadcasts one event. Broadcast whether or not the disk
    /// took it: the operator's live list never waits for a disk (the log
    /// writes it later, in order; docs/protocol.md, durability).
    pub fn emit(&mut self, hub: &Hub, h: &Hazard) {
        log_event(h);
        let a = blocking(|| self.log.append(h));
        if !a.durable {
            tracing::debug!(seq = a.seq, "hazard event not yet durable");
        }
        hub.record(a.seq, h, a.line);
    }

    /// Puts hazards that were active at the last stop back in place.
    pub fn adopt(&mut self, hub: &Hub, active: Vec<(u64, Hazard)>) {
        let now = self.now();
        for (seq, h) in active {
            let line = crate::feed::protocol::ServerMsg::Hazard {
                seq,
                hazard: h.clone(),
            }
            .to_line();
            hub.active
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .hazards
                .insert(h.id.clone(), (seq, line.into()));
            self.tracker.adopt(h, now);
        }
    }
}

/// The key of the hazard log's own `disk_full`.
const LOG_KEY: &str = "hazard_log";

/// How often the hub ages its tracks.
pub const TICK: Duration = Duration::from_millis(100);
