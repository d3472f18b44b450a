//! `hazardd replay FILE... [--config C] [--rate R|--fast] [--out
//! EVENTS.ndjson | --feed ADDR [--viz[=ADDR]]]`: a recording (the MCAP
//! files of `[record]`, or a pcap from any VLP-16) through the same
//! decoders and pipeline stages as the daemon, on the recording's own
//! clock.
//!
//! One loop, one thread, in receive-time order: the VLP-16 decoder and
//! rotation assembler of the LiDAR task, the MPR codec and sweep parser of
//! the radar task, perception, the SLAM and the tracker, each stepped as
//! their tasks step them, with "now" the receive time of the message being
//! processed. Nothing depends on the machine's clock or its speed, so a
//! `--fast` replay gives the same events byte for byte every time (hazard
//! ids start with the recording's first receive time, as the daemon's
//! start with its start-up time).
//!
//! The policies of missing sensors are the daemon's: fusion falls back to
//! LiDAR only without a recent radar scan, temperature mapping pauses
//! without a recent frame, and a sensor the config enables that stays
//! silent raises `sensor_lost`.
//!
//! The events go to a file, or (without `--out`) to the feed, served like
//! the daemon's ([`serve`]) so an operator station or `hazardctl` can
//! watch a mission again; served, the pose and the stitched map go to the
//! feed too, and with `--viz` the live view shows the replay as it shows
//! the daemon ([`live`]).
//!
//! With `[map] enabled` the placed rotations go into the map task's own
//! state ([`crate::tasks::map::MapState`]), re-stitched every `[map]
//! update_period_ms` of the recording's time, and the remote hotspots are
//! its hotspot layer's objects, as live. The recorded gas readings go
//! through the gas monitor's own thresholds ([`crate::monitors::gas::
//! GasMonitor`]) and into the map's gas layers. With `[predict] enabled`
//! the prediction task's state ([`crate::tasks::predict::PredictState`])
//! diffuses the stitched map every `[predict] period_ms` of the
//! recording's time and raises its `predicted` warnings, as live. Not
//! replayed: the Wi-Fi, ambient and internal monitors (they read the
//! robot's own files, which are not recorded).

mod cli;
pub mod input;
mod live;
mod serve;

pub use cli::{ReplayArgs, cli};

use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime};

use bytes::BytesMut;
use foxglove::Decode as _;
use tokio_util::codec::Decoder as _;
use vlp16::rotation::{Assembler, AssemblerConfig, Rotation};
use vlp16::{DataPacket, Decoder};

use crate::config::Config;
use crate::hazard::{Detection, Hazard, HazardKind, Level};
use crate::pipeline::flashover::Verdict;
use crate::pipeline::perception::{Perception, PerceptionInput};
use crate::pipeline::slam::Slam;
use crate::pose::{Pose, PoseHistory};
use crate::tasks::{Silence, SilenceWatch};
use crate::tracker::{Now, Tracker, keyed};
use input::{Input, Stamped};

/// How long pose and odometry histories reach back (the hub's).
const HISTORY_NS: i64 = 5_000_000_000;
/// Rotations kept for reuse ([`Replay::push`]): the pipeline holds one or
/// two (the flashover's previous one), the rest come back free.
const RECYCLE: usize = 4;
/// Odometry older than this is not used (the SLAM and perception tasks').
const ODOMETRY_FRESH_NS: i64 = 500_000_000;

/// What a replay went through.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct ReplaySummary {
    /// Input messages.
    pub messages: u64,
    /// Rotations the assembler closed (complete or not).
    pub rotations: u64,
    /// Complete rotations (the pipeline's input).
    pub complete_rotations: u64,
    /// Radar sweeps parsed.
    pub radar_scans: u64,
    /// Thermal frames.
    pub thermal_frames: u64,
    /// Datagrams or frames that did not parse (counted, dropped).
    pub malformed: u64,
    /// Hazard events written.
    pub events: u64,
    /// Receive time covered, s.
    pub recorded_s: f64,
    /// Wall time of the replay proper (decoders and pipeline), s.
    pub wall_s: f64,
    /// How much faster than real time the replay proper ran
    /// (`recorded_s / wall_s`).
    pub speedup: f64,
    /// Wall time opening and indexing the files before it, s.
    pub read_s: f64,
    /// The whole command's pace: `recorded_s / (read_s + wall_s)`.
    pub speedup_with_read: f64,
    /// Recordings that end inside a record (their writer stopped
    /// mid-write), replayed up to it.
    pub cut_short: Vec<String>,
    /// The SLAM ran (else the recorded pose inputs were used).
    pub slam: bool,
}

impl ReplaySummary {
    /// With what reading the files found: the time it took before the
    /// replay (`read_s`), so the whole command's pace, and the files cut
    /// short.
    pub fn with_read(mut self, read_s: f64, inputs: &input::Inputs<'_>) -> ReplaySummary {
        self.read_s = read_s;
        self.cut_short = inputs
            .cut_short
            .iter()
            .map(|p| p.display().to_string())
            .collect();
        let total = read_s + self.wall_s;
        self.speedup_with_read = if total > 0.0 {
            self.recorded_s / total
        } else {
            0.0
        };
        self
    }
}

/// The pipeline state of one replay.
pub struct Replay {
    cfg: Config,
    decoder: Decoder,
    assembler: Assembler,
    codec: mpr::MprCodec,
    wire: BytesMut,
    radar: Option<Arc<mpr::RadarScan>>,
    scan: mpr::RadarScan,
    thermal: Option<Arc<thermal::ThermalFrame>>,
    perception: Perception,
    slam: Option<Slam>,
    slam_points: Vec<crate::pipeline::slam::ScanPoint>,
    poses: PoseHistory,
    /// The newest pose (the hub's `pose`).
    latest_pose: Option<Pose>,
    odometry: PoseHistory,
    odometry_ns: i64,
    tracker: Tracker,
    seq: u64,
    t0_ns: i64,
    now_ns: i64,
    next_tick_ns: i64,
    base: Instant,
    watches: Vec<(SilenceWatch, Duration)>,
    pending: Vec<Arc<Rotation>>,
    /// The last rotations handed to the pipeline, and the spare to leave
    /// in the assembler for the next one taken whole.
    recycle: Vec<Arc<Rotation>>,
    spare: Option<Rotation>,
    /// The gas monitor, on the recorded readings.
    gas: crate::monitors::gas::GasMonitor,
    /// The latest gas reading at the robot per species (time, ppm), for
    /// the map's gas layers.
    gas_at_robot: std::collections::BTreeMap<String, (i64, f32)>,
    /// The map task's state, with `[map] enabled`.
    map: Option<crate::tasks::map::MapState>,
    next_map_ns: i64,
    /// The latest stitched map (cropped) and how many there were, for
    /// the prediction.
    stitched: Option<(u64, crate::pipeline::map::stitch::Stitched)>,
    /// The prediction task's state, with `[predict] enabled` and the map.
    predict: Option<crate::tasks::predict::PredictState>,
    next_predict_ns: i64,
    /// Serving: the hub its processed data go to, as the tasks' go to
    /// theirs (the live view, the feed's pose and map).
    live: Option<live::Live>,
    /// Counters so far.
    pub summary: ReplaySummary,
}

impl Replay {
    /// A replay with `cfg` whose clock starts at `t0_ns` (the first
    /// message's receive time).
    pub fn new(cfg: Config, t0_ns: i64) -> anyhow::Result<Replay> {
        let pcfg = if cfg.perception.extrinsics_from_sim {
            crate::sim::source::mounts(&cfg.sim.scenario, &cfg.perception)?
        } else {
            cfg.perception.clone()
        };
        let base = Instant::now();
        let mut watches = Vec::new();
        for (on, key, source, ms) in [
            (true, "lidar", "vlp16", cfg.lidar.timeout_ms),
            (cfg.radar.enabled, "radar", "mpr", cfg.radar.timeout_ms),
            (
                cfg.thermal.enabled,
                "thermal",
                "thermal",
                cfg.thermal.timeout_ms,
            ),
        ] {
            if on {
                watches.push((
                    SilenceWatch::new(key, source, base),
                    Duration::from_millis(ms),
                ));
            }
        }
        Ok(Replay {
            decoder: Decoder::new(cfg.lidar.decoder_config()),
            assembler: Assembler::new(AssemblerConfig {
                cut_angle_deg: cfg.lidar.cut_angle_deg,
                ..Default::default()
            }),
            codec: mpr::MprCodec::new(cfg.radar.max_frame_bytes),
            wire: BytesMut::new(),
            radar: None,
            scan: mpr::RadarScan::default(),
            thermal: None,
            perception: Perception::new(&pcfg),
            slam: None,
            slam_points: Vec::new(),
            poses: PoseHistory::new(HISTORY_NS),
            latest_pose: None,
            odometry: PoseHistory::new(HISTORY_NS),
            odometry_ns: 0,
            tracker: Tracker::new(cfg.tracker.clone(), format!("{:x}", t0_ns / 1_000_000)),
            seq: 0,
            t0_ns,
            now_ns: t0_ns,
            next_tick_ns: t0_ns,
            base,
            watches,
            pending: Vec::new(),
            recycle: Vec::new(),
            spare: None,
            map: cfg
                .map
                .enabled
                .then(|| crate::tasks::map::MapState::new(cfg.map.clone(), t0_ns)),
            next_map_ns: t0_ns,
            stitched: None,
            predict: (cfg.map.enabled && cfg.predict.enabled)
                .then(crate::tasks::predict::PredictState::new),
            next_predict_ns: t0_ns,
            live: None,
            gas: Default::default(),
            gas_at_robot: Default::default(),
            summary: ReplaySummary {
                slam: cfg.slam_running(),
                ..Default::default()
            },
            cfg,
        })
    }

    fn instant(&self, ns: i64) -> Instant {
        self.base + Duration::from_nanos((ns - self.t0_ns).max(0) as u64)
    }

    fn now(&self) -> Now {
        Now {
            mono: Duration::from_nanos((self.now_ns - self.t0_ns).max(0) as u64),
            utc: SystemTime::UNIX_EPOCH + Duration::from_nanos(self.now_ns.max(0) as u64),
        }
    }

    /// Valid data from sensor `key` now; true when its `sensor_lost` is to
    /// be cleared.
    fn alive(&mut self, key: &str) -> bool {
        let now = self.instant(self.now_ns);
        let mut cleared = false;
        if let Some((w, _)) = self.watches.iter_mut().find(|(w, _)| w.key() == key) {
            cleared = w.valid_at(now);
        }
        cleared
    }

    /// [`Replay::alive`], clearing the sensor's `sensor_lost` at once.
    fn back(&mut self, key: &'static str, out: &mut dyn FnMut(u64, &Hazard)) {
        if self.alive(key) {
            let e = self.tracker.clear_key(HazardKind::SensorLost, key);
            self.emit_opt(e, out);
        }
    }

    fn emit_opt(&mut self, h: Option<Hazard>, out: &mut dyn FnMut(u64, &Hazard)) {
        if let Some(h) = h {
            self.seq += 1;
            self.summary.events += 1;
            out(self.seq, &h);
        }
    }

    fn detect(&mut self, d: Detection, out: &mut dyn FnMut(u64, &Hazard)) {
        let e = self.tracker.observe(keyed(d), self.now());
        self.emit_opt(e, out);
    }

    /// Ticks the tracker and the silence watches up to `ns` (every
    /// [`crate::hub::TICK`], as the hub task does).
    fn advance(&mut self, ns: i64, out: &mut dyn FnMut(u64, &Hazard)) {
        let tick = crate::hub::TICK.as_nanos() as i64;
        while self.next_tick_ns <= ns {
            self.now_ns = self.next_tick_ns;
            let now = self.instant(self.now_ns);
            let position = self.poses.at(self.now_ns).map(|p| [p.x, p.y, 0.0]);
            let mut lost = Vec::new();
            for (w, timeout) in &mut self.watches {
                if let Silence::Lost { quiet, invalid, .. } = w.poll_at(now, *timeout) {
                    lost.push((w.key(), w.source(), quiet, invalid));
                }
            }
            for (key, source, quiet, invalid) in lost {
                let d = Detection::new(HazardKind::SensorLost, key, Level::Critical)
                    .with_source(source)
                    .with_detail("silent_ms", quiet.as_millis() as u64)
                    .with_detail(
                        "cause",
                        if invalid > 0 {
                            "only_invalid_data"
                        } else {
                            "silent"
                        },
                    )
                    .with_detail("invalid_items", invalid)
                    .at(position);
                self.detect(d, out);
            }
            for h in self.tracker.tick(self.now()) {
                self.emit_opt(Some(h), out);
            }
            if self.next_tick_ns >= self.next_map_ns
                && let Some(map) = self.map.as_mut()
            {
                self.next_map_ns += (self.cfg.map.update_period_ms.max(1) * 1_000_000) as i64;
                let (dets, st) =
                    map.update_at(self.cfg.perception.hotspot_critical_c, self.now_ns, None);
                for d in dets {
                    self.detect(d, out);
                }
                if let Some(st) = st {
                    let version = self.stitched.as_ref().map_or(0, |(v, _)| v + 1);
                    if let (Some(live), Some(map)) = (self.live.as_mut(), self.map.as_ref()) {
                        live.map(
                            map,
                            &st,
                            version + 1,
                            self.now_ns,
                            self.cfg.map.publish_period_ms,
                        );
                    }
                    self.stitched = Some((version, st));
                }
            }
            // The prediction task's second-by-second loop.
            if self.next_tick_ns >= self.next_predict_ns
                && let Some(predict) = self.predict.as_mut()
            {
                self.next_predict_ns += 1_000_000_000;
                if let Some((version, st)) = &self.stitched {
                    predict.step_at(self.now_ns, *version, st, &self.cfg.predict);
                }
                let dets: Vec<Detection> = predict.detections().collect();
                for d in dets {
                    self.detect(d, out);
                }
            }
            self.next_tick_ns += tick;
        }
        self.now_ns = ns;
    }

    /// Processes one message; hazard events go to `out` as (seq, hazard).
    pub fn push(&mut self, m: &Stamped<'_>, out: &mut dyn FnMut(u64, &Hazard)) {
        self.advance(m.log_ns, out);
        self.summary.messages += 1;
        self.summary.recorded_s = (m.log_ns - self.t0_ns) as f64 * 1e-9;
        match &m.input {
            Input::Vlp16Data(b) => match DataPacket::parse(b) {
                Ok(p) => {
                    self.back("lidar", out);
                    let (mut closed, pending) = (0, &mut self.pending);
                    // A rotation the pipeline no longer holds is the next
                    // spare: the finished one is taken whole, no copy, no
                    // allocation (the copy was a twentieth of a replay).
                    if self.spare.is_none() {
                        let free = self.recycle.iter().position(|r| Arc::strong_count(r) == 1);
                        self.spare = free
                            .and_then(|k| Arc::try_unwrap(self.recycle.swap_remove(k)).ok())
                            .or_else(|| Some(self.assembler.spare()));
                    }
                    let spare = &mut self.spare;
                    self.assembler.push_mut(
                        &self.decoder,
                        &p,
                        m.log_ns,
                        &mut |r: &mut Rotation| {
                            closed += 1;
                            if r.complete {
                                pending.push(Arc::new(match spare.take() {
                                    Some(s) => std::mem::replace(r, s),
                                    None => r.snapshot(),
                                }));
                            }
                        },
                    );
                    self.summary.rotations += closed;
                    let ready = std::mem::take(&mut self.pending);
                    for r in ready {
                        self.summary.complete_rotations += 1;
                        if let Some(live) = &self.live {
                            live.cloud(&r);
                        }
                        self.rotation(&r, out);
                        if self.recycle.len() >= RECYCLE {
                            self.recycle.remove(0);
                        }
                        self.recycle.push(r);
                    }
                }
                Err(_) => self.summary.malformed += 1,
            },
            Input::Vlp16Position(b) => match vlp16::position::PositionPacket::parse(b) {
                Ok(p) => {
                    if let (vlp16::position::PpsStatus::Locked, Some(Ok(t))) =
                        (p.pps(), p.nmea().map(vlp16::position::parse_nmea))
                        && let Some(s) = t.unix_s()
                    {
                        self.assembler
                            .set_reference_offset_ns((s * 1e9) as i64 - m.log_ns);
                    }
                }
                Err(_) => self.summary.malformed += 1,
            },
            Input::RadarFrame(b) => {
                self.wire.clear();
                self.wire.extend_from_slice(b);
                while let Ok(Some(f)) = self.codec.decode(&mut self.wire) {
                    if f.ty != mpr::FrameType::Sweep {
                        continue;
                    }
                    match mpr::SweepView::parse(&f.payload) {
                        Ok(s) => {
                            let r = &self.cfg.radar;
                            let sc = mpr::ScanConfig {
                                threshold_db: r.threshold_db,
                                min_range_m: r.min_range_m,
                                max_range_m: r.max_range_m,
                            };
                            self.scan.from_sweep(&s, &sc, m.log_ns);
                            self.radar = Some(Arc::new(self.scan.clone()));
                            self.summary.radar_scans += 1;
                            self.back("radar", out);
                        }
                        Err(_) => self.summary.malformed += 1,
                    }
                }
            }
            Input::Thermal(data) => {
                // Decoded here, not when the recording is indexed, so the
                // index holds the mapped bytes, not a copy of every frame.
                let img = match foxglove::messages::RawImage::decode(&data[..]) {
                    Ok(img) if img.encoding == "mono16" => img,
                    _ => {
                        self.summary.malformed += 1;
                        return;
                    }
                };
                let mut f = thermal::ThermalFrame::from_le_u16(
                    img.width,
                    img.height,
                    &img.data,
                    thermal::PixelUnit::CentiKelvin,
                );
                f.host_ns = m.log_ns;
                f.frame_id = self.summary.thermal_frames;
                let f = Arc::new(f);
                if let Some(live) = &self.live {
                    live.thermal(&f);
                }
                self.thermal = Some(f);
                self.summary.thermal_frames += 1;
                self.back("thermal", out);
            }
            Input::Odometry(p, _) => {
                self.odometry.push(m.log_ns, *p);
                self.odometry_ns = m.log_ns;
            }
            Input::Pose(p, _) => {
                if !self.cfg.slam_running() {
                    self.poses.push(m.log_ns, *p);
                    self.latest_pose = Some(*p);
                }
            }
            Input::Readings(readings) => {
                // As the gas task: classified with the robot where the
                // pipeline has it now (the hub's position).
                let stale_ns = self
                    .cfg
                    .monitors
                    .gas
                    .stale_after_ms
                    .saturating_mul(1_000_000) as i64;
                self.gas.expire(m.log_ns, stale_ns);
                let robot = self.latest_pose.map(|p| [p.x, p.y, 0.0]);
                let at_robot = &mut self.gas_at_robot;
                let detections = self.gas.push(
                    &self.cfg.monitors.gas.species,
                    readings,
                    m.log_ns,
                    robot,
                    &mut |species, ppm| {
                        at_robot.insert(species.to_string(), (m.log_ns, ppm as f32));
                    },
                );
                for d in detections {
                    self.detect(d, out);
                }
            }
        }
    }

    /// One complete rotation, as the perception and SLAM tasks take it.
    fn rotation(&mut self, rotation: &Arc<Rotation>, out: &mut dyn FnMut(u64, &Hazard)) {
        let now = self.now_ns;
        let age_ms = |t: i64| (now - t).max(0) as u64 / 1_000_000;
        let cfg = self.perception.config().clone();
        let radar = self
            .radar
            .clone()
            .filter(|r| age_ms(r.host_ns) <= cfg.max_radar_age_ms);
        let frame = self
            .thermal
            .clone()
            .filter(|f| age_ms(f.host_ns) <= cfg.max_thermal_age_ms && f.radiometric);
        let host_ns = rotation.stamp.host_ns;
        let rotation_ns = (60e9 / self.cfg.lidar.rpm.max(1.0)) as i64;
        let mid_ns = host_ns + rotation_ns / 2;
        if self.cfg.slam_running() && self.slam.is_none() {
            let device_s =
                rotation.stamp.device_us_past_hour as f64 * 1e-6 + rotation_ns as f64 * 0.5e-9;
            match crate::tasks::slam::start_pose_for(&self.cfg, device_s) {
                Ok(p) => {
                    self.poses.push(host_ns, p);
                    self.latest_pose = Some(p);
                    self.slam = Some(Slam::new(self.cfg.slam, p));
                }
                Err(e) => tracing::warn!("the SLAM's start pose: {e:#}; SLAM off"),
            }
        }
        // As the perception task: the pose at the rotation's middle, else
        // the newest (the SLAM's step for this rotation comes after).
        let robot = self.poses.at(mid_ns).or(self.latest_pose);
        let fresh_odometry = self.odometry_ns != 0
            && (mid_ns - self.odometry_ns).abs() <= ODOMETRY_FRESH_NS
            && self.odometry.at(mid_ns).is_some();
        let motion_source = if fresh_odometry {
            &self.odometry
        } else {
            &self.poses
        };
        let (radar_input, thermal_input, sweep) = crate::tasks::perception::motion_inputs(
            Some(motion_source),
            host_ns,
            rotation_ns,
            radar.as_deref(),
            frame.as_deref(),
        );
        let input = PerceptionInput {
            rotation,
            sweep: sweep.as_ref(),
            radar: radar_input,
            thermal: thermal_input,
            robot,
        };
        self.perception.step(&input);
        let out_p = self.perception.output();
        let position = robot.map(|p| [p.x, p.y, 0.0]);
        let mut dets = Vec::new();
        if let Some(smoke) = out_p.smoke.filter(|s| s.raised) {
            dets.push(crate::tasks::perception::smoke_detection(
                &smoke, out_p, position,
            ));
        }
        if let Some(f) = out_p
            .flashover
            .as_ref()
            .filter(|f| f.assessment.verdict != Verdict::None)
        {
            dets.push(crate::tasks::perception::flashover_detection(
                f,
                cfg.flashover.flashover_c,
            ));
        }
        let sensor_time = crate::tasks::perception::rotation_time_s(rotation);
        // With the map on, the map raises the remote hotspots (from its
        // hotspot layer) and the rotation's clusters are its features.
        let mut features = Vec::new();
        for h in &out_p.hotspots {
            if let Some(d) = crate::tasks::perception::hotspot_detection(h, sensor_time) {
                if self.map.is_some() {
                    features.push(d);
                } else {
                    dets.push(d);
                }
            }
        }
        let map_part = self.map.is_some().then(|| {
            let mut r = crate::pipeline::map::rotation::MapRotation::default();
            r.fill(&self.perception);
            Box::new(crate::hub::MapPart {
                rotation: r,
                features,
                door: out_p.flashover.as_ref().and_then(|f| f.map_position),
            })
        });
        for d in dets {
            self.detect(d, out);
        }
        // The map task's gas readings at the robot: the fresh ones.
        let now = self.now_ns;
        let gas: Vec<(String, f32)> = self
            .gas_at_robot
            .iter()
            .filter(|(_, (t, _))| now - t <= crate::tasks::map::READING_FRESH_NS)
            .map(|(k, (_, v))| (k.clone(), *v))
            .collect();
        if let Some(slam) = self.slam.as_mut() {
            self.perception.slam_scan(&mut self.slam_points);
            let odom = fresh_odometry.then(|| self.odometry.at(mid_ns)).flatten();
            let o = slam.step(mid_ns as f64 * 1e-9, &self.slam_points, odom.as_ref());
            tracing::debug!(
                t_s = (mid_ns - self.t0_ns) as f64 * 1e-9,
                x = o.pose.x,
                y = o.pose.y,
                yaw = o.pose.yaw,
                matched = o.matched,
                points = self.slam_points.len(),
                "slam"
            );
            self.poses.push(mid_ns, o.pose);
            self.latest_pose = Some(o.pose);
            if let Some(live) = &self.live {
                let st = slam.stats();
                live.pose(mid_ns, o.pose, st.match_ratio, st.loop_closures);
            }
            if let (Some(part), Some(map)) = (map_part, self.map.as_mut()) {
                if let Some(live) = &self.live {
                    live.scans(mid_ns, o.pose, &part.rotation);
                }
                map.insert_at(
                    crate::hub::MapInput {
                        part,
                        host_ns: mid_ns,
                        robot: o.pose,
                        submap: slam
                            .submaps()
                            .last()
                            .map_or((0, Pose::default()), |s| (s.id, s.pose)),
                        poses: slam.submaps().iter().map(|s| (s.id, s.pose)).collect(),
                    },
                    None,
                    gas,
                );
            }
        } else if let (false, Some(part), Some(robot), Some(map)) =
            (self.cfg.slam_running(), map_part, robot, self.map.as_mut())
        {
            // No SLAM: the given pose, one submap in the map frame.
            if let Some(live) = &self.live {
                live.scans(mid_ns, robot, &part.rotation);
            }
            map.insert_at(
                crate::hub::MapInput {
                    part,
                    host_ns: mid_ns,
                    robot,
                    submap: (0, Pose::default()),
                    poses: Vec::new(),
                },
                None,
                gas,
            );
        }
    }

    /// Ends the replay: the end of a recording is not a rotation
    /// boundary, the assembler's partial rotation is dropped (as the LiDAR
    /// task drops it at the end of a pcap).
    pub fn finish(&mut self) {
        self.assembler.flush(&mut |_| {});
    }
}

/// How fast to go.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pace {
    /// As fast as the machine allows.
    Fast,
    /// At this multiple of the recorded pacing.
    Rate(f64),
}

/// Replays `inputs` with `cfg`, writing each hazard event as the feed's
/// line (`{"type":"hazard","seq":N,"hazard":{...}}`) to `out`.
pub fn run(
    inputs: &input::Inputs<'_>,
    cfg: Config,
    pace: Pace,
    out: &mut dyn std::io::Write,
) -> anyhow::Result<ReplaySummary> {
    let s = run_with(
        inputs,
        cfg,
        pace,
        None,
        &mut |seq, h| {
            let line = crate::feed::protocol::ServerMsg::Hazard {
                seq,
                hazard: h.clone(),
            }
            .to_line();
            out.write_all(line.as_bytes())
        },
        &mut |_| true,
    )?;
    out.flush()?;
    Ok(s)
}

/// Replays `inputs` with `cfg`, handing each hazard event to `events`
/// (its first error ends the replay: a full disk, a closed pipe) and the
/// receive time reached, s into the recording, to `progress` now and
/// then (false from it stops the replay there). Serving, the processed
/// data go to `hub` as the daemon's tasks hand theirs to the daemon's
/// ([`live`]).
pub fn run_with(
    inputs: &input::Inputs<'_>,
    cfg: Config,
    pace: Pace,
    hub: Option<Arc<crate::hub::Hub>>,
    events: &mut dyn FnMut(u64, &Hazard) -> std::io::Result<()>,
    progress: &mut dyn FnMut(f64) -> bool,
) -> anyhow::Result<ReplaySummary> {
    let Some(first) = inputs.messages.first() else {
        anyhow::bail!("nothing to replay: no VLP-16, radar or thermal messages");
    };
    let t_start = Instant::now();
    let mut r = Replay::new(cfg, first.log_ns)?;
    r.live = hub.map(live::Live::new);
    let failed: std::cell::RefCell<Option<std::io::Error>> = Default::default();
    let mut write = |seq: u64, h: &Hazard| {
        if failed.borrow().is_some() {
            return;
        }
        if let Err(e) = events(seq, h) {
            *failed.borrow_mut() = Some(e);
        }
    };
    for (k, m) in inputs.messages.iter().enumerate() {
        if let Pace::Rate(rate) = pace
            && rate > 0.0
        {
            let due = Duration::from_nanos((m.log_ns - first.log_ns).max(0) as u64).div_f64(rate);
            if let Some(wait) = due.checked_sub(t_start.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        r.push(m, &mut write);
        if let Some(e) = failed.borrow_mut().take() {
            return Err(e.into());
        }
        if k % 256 == 0 && !progress((m.log_ns - first.log_ns) as f64 * 1e-9) {
            break;
        }
    }
    r.finish();
    let mut s = r.summary.clone();
    progress(s.recorded_s);
    s.wall_s = t_start.elapsed().as_secs_f64();
    s.speedup = if s.wall_s > 0.0 {
        s.recorded_s / s.wall_s
    } else {
        0.0
    };
    Ok(s)
}

#[cfg(test)]
mod tests;
