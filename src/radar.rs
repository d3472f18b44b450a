//! The radar task: the MPR driver on its serial line, sweeps → polar scans,
//! health, and the sensor-lost hazard. Device STATUS temperatures feed the
//! high-ambient-temperature thresholds; device error flags degrade health.

use std::time::{Duration, Instant};

use mpr::FrameType;
use mpr::msg::{Message, SweepView};
use mpr::scan::{RadarScan, ScanConfig};
use mpr::source::{Event, SerialConfig, SerialSource};

use crate::config::RadarSource;
use crate::hazard::{Detection, HazardKind, Level, LevelBands};
use crate::health::State;
use crate::supervisor::TaskCtx;

/// The supervised radar task.
pub async fn run(ctx: TaskCtx) -> anyhow::Result<()> {
    loop {
        let cfg = ctx.config().radar.clone();
        if cfg.enabled {
            break;
        }
        ctx.health.set(State::Disabled, "disabled in config");
        if !ctx.sleep(Duration::from_secs(1)).await {
            return Ok(());
        }
    }
    let cfg = ctx.config().radar.clone();
    let mut src = match cfg.source {
        RadarSource::Serial => Source::Serial(Box::new(SerialSource::new(SerialConfig {
            path: cfg.device.clone(),
            baud: cfg.baud,
            max_payload: cfg.max_frame_bytes,
            reopen_min: Duration::from_millis(100),
            reopen_max: Duration::from_secs(5),
        }))),
        RadarSource::Sim => Source::Sim(Box::new(SimSource::new(&ctx)?)),
    };
    let mut scan = RadarScan::default();
    let mut last_sweep = Instant::now();
    let mut lost = false;
    let mut link = String::from("opening");
    let mut device_problem: Option<String> = None;
    let mut board = LevelBands::default();
    let mut reported_errors = 0;
    let mut malformed = 0u64;
    loop {
        ctx.health.beat();
        let cfg = ctx.config().radar.clone();
        ctx.health.set_expected_hz(cfg.sweep_rate_hz);
        let event = tokio::select! {
            e = src.next(Duration::from_millis(200)) => e,
            _ = ctx.shutdown.cancelled() => return Ok(()),
        };
        match event {
            Event::Connected => {
                tracing::info!(device = %cfg.device.display(), "radar connected");
                link = "connected".into();
            }
            Event::Disconnected(why) => {
                if link != why {
                    tracing::warn!(reason = %why, "radar disconnected; reopening with backoff");
                }
                link = why;
            }
            Event::Timeout => {}
            Event::Frame(f) => match f.ty {
                FrameType::Sweep => match SweepView::parse(&f.payload) {
                    Ok(s) => {
                        let sc = ScanConfig {
                            threshold_db: cfg.threshold_db,
                            min_range_m: cfg.min_range_m,
                            max_range_m: cfg.max_range_m,
                        };
                        scan.from_sweep(&s, &sc, vlp16::source::now_ns());
                        ctx.hub
                            .radar_scan
                            .send_replace(Some(std::sync::Arc::new(scan.clone())));
                        ctx.health.data(1);
                        last_sweep = Instant::now();
                        if lost {
                            lost = false;
                            tracing::info!("radar sweeps are back");
                            ctx.hub.clear(HazardKind::SensorLost, "radar");
                        }
                    }
                    Err(e) => {
                        malformed += 1;
                        ctx.health.parse_error();
                        tracing::debug!(error = %e, "malformed sweep dropped");
                    }
                },
                _ => match Message::parse(&f) {
                    Ok(Some(Message::Status {
                        rf_temp_c,
                        board_temp_c,
                        error_flags,
                        motor_state,
                        ..
                    })) => {
                        device_problem = (error_flags != 0 || motor_state == 3).then(|| {
                            format!(
                                "device error flags {error_flags:#x}, motor state {motor_state}"
                            )
                        });
                        let a = ctx.config().monitors.ambient.clone();
                        let t = rf_temp_c.max(board_temp_c) as f64;
                        if let Some(level) = board.high(t, a.warning_c, a.critical_c, a.margin_c) {
                            ctx.hub.detect(
                                Detection::new(
                                    HazardKind::HighAmbientTemperature,
                                    "radar_board",
                                    level,
                                )
                                .with_value(t, "degC")
                                .with_source("mpr")
                                .at(ctx.hub.position()),
                            );
                        }
                    }
                    Ok(Some(Message::Error { code, message })) => {
                        tracing::warn!(code, %message, "radar reports an error");
                        device_problem = Some(format!("device error {code}: {message}"));
                    }
                    Ok(_) => {}
                    Err(e) => {
                        malformed += 1;
                        ctx.health.parse_error();
                        tracing::debug!(error = %e, "malformed radar message dropped");
                    }
                },
            },
        }
        let stats = src.stats();
        let errors = stats.errors() + stats.seq_gaps;
        if errors > reported_errors {
            ctx.health.dropped(errors - reported_errors);
            reported_errors = errors;
        }
        let quiet = last_sweep.elapsed();
        if quiet >= Duration::from_millis(cfg.timeout_ms) {
            if !lost {
                tracing::warn!(
                    quiet_ms = quiet.as_millis() as u64,
                    "radar silent: sensor lost"
                );
                lost = true;
            }
            ctx.hub.detect(
                Detection::new(HazardKind::SensorLost, "radar", Level::Critical)
                    .with_source("mpr")
                    .with_detail("silent_ms", quiet.as_millis() as u64)
                    .with_detail("link", link.clone())
                    .at(ctx.hub.position()),
            );
        }
        let summary = format!(
            "{link}; {} frames, {} crc errors, {} oversize, {} garbage bytes, {} lost frames, {malformed} malformed; last scan {} beams",
            stats.frames,
            stats.crc_errors,
            stats.oversize,
            stats.garbage_bytes,
            stats.seq_gaps,
            scan.len()
        );
        if lost {
            ctx.health.set(
                State::Lost,
                format!("no sweep for > {} ms; {summary}", cfg.timeout_ms),
            );
        } else if let Some(p) = &device_problem {
            ctx.health.set(State::Degraded, format!("{p}; {summary}"));
        } else {
            ctx.health.set(State::Ok, summary);
        }
    }
}

/// Where frames come from: the serial line, or the simulator's bytes run
/// through the same codec.
enum Source {
    Serial(Box<SerialSource>),
    Sim(Box<SimSource>),
}

impl Source {
    async fn next(&mut self, timeout: Duration) -> Event {
        match self {
            Source::Serial(s) => s.next(timeout).await,
            Source::Sim(s) => s.next(timeout).await,
        }
    }

    fn stats(&self) -> mpr::CodecStats {
        match self {
            Source::Serial(s) => s.stats(),
            Source::Sim(s) => s.codec.stats,
        }
    }
}

/// The simulator's MPR byte stream, paced at `sim.rate` × real time.
struct SimSource {
    scenario: &'static crate::sim::scenario::Scenario,
    sim: crate::sim::sensors::RadarSim<'static>,
    codec: mpr::MprCodec,
    buf: bytes::BytesMut,
    next_sweep: usize,
    start: tokio::time::Instant,
    rate: f64,
    connected: bool,
}

impl SimSource {
    fn new(ctx: &TaskCtx) -> anyhow::Result<SimSource> {
        let c = ctx.config().sim.clone();
        // The scenario lives for the process (one per radar task start).
        let scenario: &'static crate::sim::scenario::Scenario =
            Box::leak(Box::new(crate::sim::scenario::Scenario::load(&c.scenario)?));
        let seed = c.seed.unwrap_or(scenario.seed);
        Ok(SimSource {
            scenario,
            sim: crate::sim::sensors::RadarSim::new(scenario, seed),
            codec: mpr::MprCodec::default(),
            buf: bytes::BytesMut::new(),
            next_sweep: 0,
            start: tokio::time::Instant::now(),
            rate: c.rate,
            connected: false,
        })
    }

    async fn next(&mut self, timeout: Duration) -> Event {
        use tokio_util::codec::Decoder;
        if !self.connected {
            self.connected = true;
            return Event::Connected;
        }
        loop {
            if let Ok(Some(f)) = self.codec.decode(&mut self.buf) {
                return Event::Frame(f);
            }
            // Sweep k covers [k, k + 1) periods and is sent when complete.
            let t = (self.next_sweep + 1) as f64 / self.scenario.sensors.radar.sweep_rate_hz;
            let due = self.start + Duration::from_secs_f64(t / self.rate);
            if due > tokio::time::Instant::now() + timeout {
                tokio::time::sleep(timeout).await;
                return Event::Timeout;
            }
            tokio::time::sleep_until(due).await;
            self.sim.sweep(self.next_sweep, &mut self.buf);
            self.next_sweep += 1;
        }
    }
}
