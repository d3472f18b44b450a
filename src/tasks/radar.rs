//! The radar task: the MPR driver on its serial line, sweeps → polar scans,
//! health, and the sensor-lost hazard. Only a sweep that passed the CRC and
//! parsed counts as the radar being alive ([`SilenceWatch`]). Device STATUS
//! temperatures, once plausible ([`Plausible`]), feed the
//! high-ambient-temperature thresholds; device error flags degrade health.

use std::time::{Duration, Instant};

use mpr::FrameType;
use mpr::msg::{Message, SweepView};
use mpr::scan::{RadarScan, ScanConfig};
use mpr::source::{Event, SerialConfig, SerialSource};

use crate::config::RadarSource;
use crate::hazard::{Detection, HazardKind, LevelBands};
use crate::health::State;
use crate::monitors::Plausible;
use crate::sim::source::Scenario;
use crate::supervisor::TaskCtx;
use crate::tasks::SilenceWatch;

/// The supervised radar task.
pub async fn run(ctx: TaskCtx) -> anyhow::Result<()> {
    if !ctx.wait_enabled(|c| c.radar.enabled).await {
        return Ok(());
    }
    let cfg = ctx.config().radar.clone();
    // The simulated radar borrows its scenario: it lives in this task's
    // frame, dropped with it on a restart (no leak per restart).
    let scenario = match cfg.source {
        RadarSource::Sim => Some(crate::sim::source::scenario(&ctx.config().sim.scenario)?),
        RadarSource::Serial => None,
    };
    let mut src = match &scenario {
        Some(scenario) => Source::Sim(Box::new(SimSource::new(&ctx, scenario))),
        None => Source::Serial(Box::new(SerialSource::new(SerialConfig {
            path: cfg.device.clone(),
            baud: cfg.baud,
            max_payload: cfg.max_frame_bytes,
            reopen_min: Duration::from_millis(100),
            reopen_max: Duration::from_secs(5),
        }))),
    };
    let what = match &scenario {
        Some(_) => format!("simulated radar ({})", ctx.config().sim.scenario.display()),
        None => format!("radar on {}", cfg.device.display()),
    };
    let mut scan = RadarScan::default();
    let mut wire = bytes::BytesMut::new();
    let mut silence = SilenceWatch::new("radar", "mpr", Instant::now());
    let mut plausible = Plausible::board();
    let mut link = String::from("opening");
    let mut device_problem: Option<String> = None;
    let mut board = LevelBands::default();
    let mut reported_errors = 0;
    let mut malformed = 0u64;
    let mut reported_invalid = 0u64;
    loop {
        ctx.health.beat();
        let cfg = ctx.config().radar.clone();
        ctx.health.set_expected_hz(cfg.sweep_rate_hz);
        let event = tokio::select! {
            e = src.next(Duration::from_millis(200)) => e,
            _ = ctx.shutdown.cancelled() => return Ok(()),
        };
        if let Event::Frame(f) = &event {
            record_frame(&ctx, f, &mut wire);
        }
        match event {
            Event::Connected => {
                tracing::info!("{what} connected");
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
                        silence.valid(&ctx);
                    }
                    Err(e) => {
                        silence.invalid();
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
                        let believed = plausible.accept(vlp16::source::now_ns(), t);
                        if let Some(level) = believed
                            .then(|| board.high(t, a.warning_c, a.critical_c, a.margin_c))
                            .flatten()
                        {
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
        // Frames the codec threw away (CRC, oversize, garbage) are
        // invalid data too.
        for _ in reported_invalid..stats.crc_errors + stats.oversize {
            silence.invalid();
        }
        reported_invalid = stats.crc_errors + stats.oversize;
        let timeout = Duration::from_millis(cfg.timeout_ms);
        let lost = silence.check(&ctx, timeout, |d| d.with_detail("link", link.clone()));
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
                format!("{}; {summary}", silence.lost_message(timeout)),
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
enum Source<'s> {
    Serial(Box<SerialSource>),
    Sim(Box<SimSource<'s>>),
}

impl Source<'_> {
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
struct SimSource<'s> {
    sim: crate::sim::source::Radar<'s>,
    codec: mpr::MprCodec,
    buf: bytes::BytesMut,
    next_sweep: usize,
    start: tokio::time::Instant,
    rate: f64,
    connected: bool,
}

impl<'s> SimSource<'s> {
    fn new(ctx: &TaskCtx, scenario: &'s Scenario) -> SimSource<'s> {
        let c = ctx.config().sim.clone();
        SimSource {
            sim: crate::sim::source::Radar::new(scenario, c.seed),
            codec: mpr::MprCodec::default(),
            buf: bytes::BytesMut::new(),
            next_sweep: 0,
            start: tokio::time::Instant::now(),
            rate: c.rate,
            connected: false,
        }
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
            let t = (self.next_sweep + 1) as f64 / self.sim.sweep_rate_hz();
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

/// Hands a frame to a running recording as it was on the line: the codec
/// only passes frames whose CRC held, so encoding one again gives back its
/// bytes.
fn record_frame(ctx: &TaskCtx, f: &mpr::Frame, wire: &mut bytes::BytesMut) {
    if !ctx.hub.tap.record.active() {
        return;
    }
    wire.clear();
    mpr::frame::encode_frame(f.ty, f.seq, &f.payload, wire);
    ctx.hub.tap.raw(
        crate::record::RawTopic::RadarFrame,
        vlp16::source::now_ns(),
        wire,
    );
}
