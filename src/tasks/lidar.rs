//! The LiDAR task: the VLP-16 driver (live UDP or in-process pcap replay),
//! rotation assembly, recording, health and the sensor-lost hazard.
//!
//! The driver crate knows nothing of the pipeline; this task is the glue.
//! No *valid* data packet for `lidar.timeout_ms` is a health state (`lost`)
//! and a `sensor_lost` hazard ([`SilenceWatch`]); the first valid packet
//! after it clears both. Malformed datagrams and position packets never
//! count as the sensor being alive. Board temperatures from validated
//! position packets (newer firmware) feed the high-ambient-temperature
//! thresholds of `[monitors.ambient]` once a second reading confirms them
//! ([`crate::monitors::Plausible`]).

use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use vlp16::pcap::{CaptureReader, CaptureWriter};
use vlp16::position::{PositionPacket, PpsStatus, parse_nmea};
use vlp16::rotation::{Assembler, AssemblerConfig, Rotation};
use vlp16::source::{Received, UdpConfig, UdpSource, now_ns};
use vlp16::{DataPacket, Decoder};

use crate::config::{LidarConfig, LidarSource};
use crate::hazard::{Detection, HazardKind, LevelBands};
use crate::health::State;
use crate::supervisor::TaskCtx;
use crate::tasks::SilenceWatch;

/// Per-packet state shared by the live and replay paths.
struct Driver {
    cfg: LidarConfig,
    decoder: Decoder,
    assembler: Assembler,
    recorder: Option<CaptureWriter>,
    silence: SilenceWatch,
    rotations: u64,
    incomplete: u64,
    reported_loss: u64,
    pps: Option<PpsStatus>,
    nmea_time_s: Option<f64>,
    board: LevelBands,
    board_plausible: crate::monitors::Plausible,
    granted_rcvbuf: Option<usize>,
    expected_packets_hz: f64,
    /// (time, lost packets) at the previous report, for the per-second rate.
    loss_mark: (Instant, u64),
}

impl Driver {
    fn new(cfg: LidarConfig) -> anyhow::Result<Driver> {
        let recorder = match &cfg.record_dir {
            Some(dir) => {
                std::fs::create_dir_all(dir)?;
                let name = format!("vlp16-{}.pcap", now_ns() / 1_000_000_000);
                Some(CaptureWriter::create(
                    &dir.join(name),
                    cfg.record_max_bytes,
                )?)
            }
            None => None,
        };
        Ok(Driver {
            decoder: Decoder::new(cfg.decoder_config()),
            assembler: Assembler::new(AssemblerConfig {
                cut_angle_deg: cfg.cut_angle_deg,
                ..Default::default()
            }),
            cfg,
            recorder,
            silence: SilenceWatch::new("lidar", "vlp16", Instant::now()),
            rotations: 0,
            incomplete: 0,
            reported_loss: 0,
            pps: None,
            nmea_time_s: None,
            board: LevelBands::default(),
            board_plausible: crate::monitors::Plausible::board(),
            granted_rcvbuf: None,
            expected_packets_hz: 754.0,
            loss_mark: (Instant::now(), 0),
        })
    }

    /// Applies hot keys (decoder settings) without losing the stream.
    fn reconfigure(&mut self, cfg: &LidarConfig) {
        if cfg.decoder_config() != self.cfg.decoder_config() {
            self.decoder = Decoder::new(cfg.decoder_config());
        }
        if cfg.cut_angle_deg != self.cfg.cut_angle_deg {
            self.assembler = Assembler::new(AssemblerConfig {
                cut_angle_deg: cfg.cut_angle_deg,
                ..Default::default()
            });
        }
        self.cfg = cfg.clone();
    }

    fn record(&mut self, ctx: &TaskCtx, from: SocketAddr, port: u16, payload: &[u8], host_ns: i64) {
        if let Some(w) = &mut self.recorder {
            let t = Duration::from_nanos(host_ns.max(0) as u64);
            if let Err(e) = w.write(t, from, port, payload) {
                tracing::error!(error = %e, "lidar recording failed; recording stopped");
                ctx.health
                    .set(State::Degraded, format!("recording failed: {e}"));
                self.recorder = None;
            }
        }
    }

    fn data(&mut self, ctx: &TaskCtx, from: SocketAddr, payload: &[u8], host_ns: i64) {
        self.record(ctx, from, self.cfg.data_port, payload, host_ns);
        ctx.hub
            .tap
            .raw(crate::record::RawTopic::Vlp16Data, host_ns, payload);
        match DataPacket::parse(payload) {
            Ok(p) => {
                self.silence.valid(ctx);
                ctx.health.data(1);
                self.expected_packets_hz = if p.return_mode().is_dual() {
                    1508.0
                } else {
                    754.0
                };
                let (mut rotations, mut incomplete) = (0, 0);
                let perceive = ctx.config().perception.enabled;
                let hub = &ctx.hub;
                self.assembler
                    .push(&self.decoder, &p, host_ns, &mut |r: &Rotation| {
                        rotations += 1;
                        incomplete += u64::from(!r.complete);
                        // Only complete rotations feed the pipeline.
                        let recording = hub.tap.active();
                        if r.complete && (perceive || recording) {
                            let rotation = std::sync::Arc::new(r.snapshot());
                            hub.tap.cloud(&rotation);
                            if perceive {
                                hub.scans.send(crate::hub::LidarScan {
                                    rotation,
                                    host_ns: r.stamp.host_ns,
                                });
                            }
                        }
                    });
                self.rotations += rotations;
                self.incomplete += incomplete;
                let lost = self.assembler.stats().lost_packets;
                if lost > self.reported_loss {
                    ctx.health.dropped(lost - self.reported_loss);
                    self.reported_loss = lost;
                }
            }
            Err(e) => {
                self.silence.invalid();
                ctx.health.parse_error();
                tracing::debug!(error = %e, "malformed lidar packet dropped");
            }
        }
    }

    fn position(&mut self, ctx: &TaskCtx, from: SocketAddr, payload: &[u8], host_ns: i64) {
        self.record(ctx, from, self.cfg.position_port, payload, host_ns);
        ctx.hub
            .tap
            .raw(crate::record::RawTopic::Vlp16Position, host_ns, payload);
        let p = match PositionPacket::parse(payload) {
            Ok(p) => p,
            Err(e) => {
                ctx.health.parse_error();
                tracing::debug!(error = %e, "malformed position packet dropped");
                return;
            }
        };
        self.pps = Some(p.pps());
        match p.nmea().map(parse_nmea) {
            Some(Ok(t)) => {
                self.nmea_time_s = t.unix_s();
                // With PPS locked the device clock follows GPS: resolve its
                // hour against GPS time rather than the host clock, which
                // may be off by minutes (ros-drivers/velodyne #277).
                if let (PpsStatus::Locked, Some(s)) = (p.pps(), t.unix_s()) {
                    self.assembler
                        .set_reference_offset_ns((s * 1e9) as i64 - host_ns);
                }
            }
            Some(Err(_)) => ctx.health.parse_error(),
            None => {}
        }
        let board = p
            .board_temperatures_c()
            .map(|(top, bottom)| (top, bottom, top.max(bottom)));
        if let Some((top, bottom, t)) = board
            && self.board_plausible.accept(host_ns, t)
        {
            let a = ctx.config().monitors.ambient.clone();
            if let Some(level) = self.board.high(t, a.warning_c, a.critical_c, a.margin_c) {
                ctx.hub.detect(
                    Detection::new(HazardKind::HighAmbientTemperature, "lidar_board", level)
                        .with_value(t, "degC")
                        .with_source("vlp16")
                        .with_detail("top_c", top)
                        .with_detail("bottom_c", bottom)
                        .at(ctx.hub.position()),
                );
            }
        }
    }

    /// Raises `sensor_lost` while no valid data packet arrives.
    fn silence(&mut self, ctx: &TaskCtx) -> bool {
        self.silence
            .check(ctx, Duration::from_millis(self.cfg.timeout_ms), |d| d)
    }

    fn report(&mut self, ctx: &TaskCtx, source: &str) {
        ctx.health.set_expected_hz(self.expected_packets_hz);
        let pps = match self.pps {
            Some(PpsStatus::Locked) => "PPS locked".to_string(),
            Some(p) => format!("PPS {p:?}").to_lowercase(),
            None => "no position packets".into(),
        };
        let rcvbuf = self
            .granted_rcvbuf
            .map(|b| format!(", rcvbuf {b} B"))
            .unwrap_or_default();
        let lost = self.assembler.stats().lost_packets;
        let dt = self.loss_mark.0.elapsed().as_secs_f64().max(1e-3);
        let lost_per_s = (lost - self.loss_mark.1) as f64 / dt;
        self.loss_mark = (Instant::now(), lost);
        let msg = format!(
            "{source}: {} rotations ({} incomplete), {lost} lost packets ({lost_per_s:.1}/s), {pps}{rcvbuf}",
            self.rotations, self.incomplete,
        );
        if self.silence.is_lost() {
            let timeout = Duration::from_millis(self.cfg.timeout_ms);
            ctx.health.set(
                State::Lost,
                format!("{}; {msg}", self.silence.lost_message(timeout)),
            );
        } else if self.recorder.is_none() && self.cfg.record_dir.is_some() {
            ctx.health
                .set(State::Degraded, format!("recording stopped; {msg}"));
        } else {
            ctx.health.set(State::Ok, msg);
        }
    }
}

/// The supervised LiDAR task.
pub async fn run(ctx: TaskCtx) -> anyhow::Result<()> {
    if !ctx.wait_enabled(|c| c.lidar.enabled).await {
        return Ok(());
    }
    let cfg = ctx.config().lidar.clone();
    ctx.health.set_expected_hz(754.0);
    match cfg.source {
        LidarSource::Udp => run_udp(&ctx, cfg).await,
        LidarSource::Pcap => run_pcap(&ctx, cfg).await,
        LidarSource::Sim => run_sim(&ctx, cfg).await,
    }
}

async fn run_udp(ctx: &TaskCtx, cfg: LidarConfig) -> anyhow::Result<()> {
    let bind: IpAddr = cfg.bind.parse()?;
    let mut src = UdpSource::bind(UdpConfig {
        bind,
        data_port: cfg.data_port,
        position_port: (cfg.position_port != 0).then_some(cfg.position_port),
        rcvbuf_bytes: cfg.rcvbuf_bytes,
        multicast_group: cfg.multicast_group.as_deref().map(str::parse).transpose()?,
        multicast_interface: cfg
            .multicast_interface
            .as_deref()
            .map(str::parse)
            .transpose()?
            .unwrap_or(std::net::Ipv4Addr::UNSPECIFIED),
        source_filter: cfg.source_filter.as_deref().map(str::parse).transpose()?,
    })?;
    if src.granted_rcvbuf < cfg.rcvbuf_bytes {
        tracing::warn!(
            requested = cfg.rcvbuf_bytes,
            granted = src.granted_rcvbuf,
            "kernel granted a smaller SO_RCVBUF (raise net.core.rmem_max)"
        );
    }
    tracing::info!(addr = %src.data_addr()?, granted_rcvbuf = src.granted_rcvbuf, "lidar listening");
    let mut d = Driver::new(cfg)?;
    d.granted_rcvbuf = Some(src.granted_rcvbuf);
    let mut last_report = Instant::now() - Duration::from_secs(1);
    loop {
        if ctx.shutdown.is_cancelled() {
            return Ok(());
        }
        ctx.health.beat();
        let r = tokio::select! {
            r = src.recv(Duration::from_millis(100)) => r?,
            _ = ctx.shutdown.cancelled() => return Ok(()),
        };
        match r {
            Received::Data {
                payload,
                from,
                host_ns,
            } => d.data(ctx, from, payload, host_ns),
            Received::Position {
                payload,
                from,
                host_ns,
            } => d.position(ctx, from, payload, host_ns),
            Received::Timeout => {
                d.silence(ctx);
            }
            Received::Filtered(_) => ctx.health.dropped(1),
        }
        if last_report.elapsed() >= Duration::from_millis(250) {
            d.silence(ctx);
            d.reconfigure(&ctx.config().lidar);
            d.report(ctx, "udp");
            last_report = Instant::now();
        }
    }
}

async fn run_pcap(ctx: &TaskCtx, cfg: LidarConfig) -> anyhow::Result<()> {
    let path: PathBuf = cfg.pcap_path.clone().unwrap_or_default();
    let mut d = Driver::new(cfg.clone())?;
    let mut buf = Vec::new();
    let mut last_report = Instant::now();
    loop {
        let mut reader = CaptureReader::open(&path)?;
        let start = tokio::time::Instant::now();
        let mut first: Option<Duration> = None;
        while let Some(dg) = reader.next_datagram(&mut buf) {
            let dg = dg?;
            let rate = ctx.config().lidar.replay_rate;
            if rate > 0.0 {
                let t0 = *first.get_or_insert(dg.time);
                let due = start + dg.time.saturating_sub(t0).div_f64(rate);
                tokio::select! {
                    _ = tokio::time::sleep_until(due) => {}
                    _ = ctx.shutdown.cancelled() => return Ok(()),
                }
            } else if ctx.shutdown.is_cancelled() {
                return Ok(());
            }
            ctx.health.beat();
            let host_ns = now_ns();
            if dg.dst_port == d.cfg.position_port
                || buf.len() == vlp16::position::POSITION_PACKET_LEN
            {
                d.position(ctx, dg.src, &buf, host_ns);
            } else {
                d.data(ctx, dg.src, &buf, host_ns);
            }
            if last_report.elapsed() >= Duration::from_millis(250) {
                d.reconfigure(&ctx.config().lidar);
                d.report(ctx, "pcap");
                last_report = Instant::now();
                if rate <= 0.0 {
                    tokio::task::yield_now().await;
                }
            }
        }
        // The end of a recording is not a rotation boundary.
        d.assembler.flush(&mut |_| {});
        d.report(ctx, "pcap");
        if !ctx.config().lidar.replay_loop {
            ctx.health.set(State::Ok, "pcap: replay finished");
            while ctx.sleep(Duration::from_secs(1)).await {}
            return Ok(());
        }
    }
}

/// The in-process simulator: real VLP-16 packets from the scenario, paced
/// at `sim.rate` × real time, through the same decoding path. The robot
/// pose of the scenario becomes the daemon's pose (until SLAM provides one).
async fn run_sim(ctx: &TaskCtx, cfg: LidarConfig) -> anyhow::Result<()> {
    let sim_cfg = ctx.config().sim.clone();
    let scenario = crate::sim::source::scenario(&sim_cfg.scenario)?;
    let mut sim = crate::sim::source::Lidar::new(&scenario, sim_cfg.seed);
    let mut d = Driver::new(cfg)?;
    let from: SocketAddr = "192.168.1.201:2368".parse()?;
    let start = tokio::time::Instant::now();
    let mut last_report = Instant::now();
    loop {
        let t = sim.next_s();
        let due = start + Duration::from_secs_f64(t / sim_cfg.rate);
        tokio::select! {
            _ = tokio::time::sleep_until(due) => {}
            _ = ctx.shutdown.cancelled() => return Ok(()),
        }
        ctx.health.beat();
        let host_ns = now_ns();
        d.data(ctx, from, sim.data(), host_ns);
        if let Some((pos, tick)) = sim.position(t) {
            d.position(ctx, from, pos, host_ns);
            let (truth, odom) = (tick.truth, tick.odometry);
            // With the SLAM on, the simulator gives it odometry (when
            // `[sim] pose = "odometry"`) and nothing else: the SLAM owns
            // the pose. Off, the simulator's pose is the daemon's.
            match (ctx.config().slam_running(), sim_cfg.pose) {
                (true, crate::config::SimPose::Odometry) => {
                    ctx.hub.push_odometry(odom, host_ns, "sim")
                }
                (true, crate::config::SimPose::Truth) => {}
                (false, crate::config::SimPose::Truth) => {
                    ctx.hub.set_pose_from(truth, host_ns, "sim_truth")
                }
                (false, crate::config::SimPose::Odometry) => {
                    ctx.hub.set_pose_from(odom, host_ns, "sim_odometry")
                }
            }
            if let Some(gas) = sim.gas(&tick, sim_cfg.gas_hz) {
                // The simulated sensors' one clock: the LiDAR's device
                // time (scenario time past the hour), resolved to the
                // Unix epoch as rotations are.
                let sensor_s =
                    vlp16::time::resolve(((t * 1e6) as u64 % 3_600_000_000) as u32, host_ns) as f64
                        * 1e-9;
                let readings = gas
                    .into_iter()
                    .map(|(sp, ppm)| crate::feed::protocol::Reading {
                        sensor: "sim-gas".into(),
                        species: Some(sp),
                        ppm: Some(ppm),
                        position: None,
                        sensor_time_s: Some(sensor_s),
                    })
                    .collect();
                ctx.hub.push_readings(readings);
            }
        }
        if last_report.elapsed() >= Duration::from_millis(250) {
            d.reconfigure(&ctx.config().lidar);
            d.report(ctx, "sim");
            last_report = Instant::now();
        }
    }
}
