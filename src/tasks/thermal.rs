//! The thermal camera task: frames from a GigE Vision camera or from the
//! simulator into the hub's latest-frame slot, with health and the
//! sensor-lost hazard. Only a complete frame counts as the camera being
//! alive ([`SilenceWatch`]); the first one after a silence clears the
//! hazard.

use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::config::ThermalSource;
use crate::health::State;
use crate::supervisor::TaskCtx;
use crate::tasks::SilenceWatch;

/// The supervised thermal task.
pub async fn run(ctx: TaskCtx) -> anyhow::Result<()> {
    if !ctx.wait_enabled(|c| c.thermal.enabled).await {
        return Ok(());
    }
    let cfg = ctx.config().thermal.clone();
    match cfg.source {
        ThermalSource::Sim => run_sim(&ctx).await,
        ThermalSource::Gige => run_gige(&ctx).await,
    }
}

async fn run_sim(ctx: &TaskCtx) -> anyhow::Result<()> {
    let sim = ctx.config().sim.clone();
    let camera = crate::sim::source::Thermal::load(&sim.scenario)?;
    let rate = camera.rate_hz();
    let start = tokio::time::Instant::now();
    let mut k = 0u64;
    loop {
        let t = k as f64 / rate;
        tokio::select! {
            _ = tokio::time::sleep_until(start + Duration::from_secs_f64(t / sim.rate)) => {}
            _ = ctx.shutdown.cancelled() => return Ok(()),
        }
        ctx.health.beat();
        // Rendering is CPU work: keep it off the async workers.
        let c = camera.clone();
        let mut f = tokio::task::spawn_blocking(move || c.frame(t)).await?;
        // Stamped when published, as a camera's frame is when received:
        // the pipeline's age limit (max_thermal_age_ms) then also covers a
        // render that ran late on a loaded machine.
        f.host_ns = vlp16::source::now_ns();
        f.frame_id = k;
        f.camera_id = "sim".into();
        let f = Arc::new(f);
        ctx.hub.tap.thermal(&f);
        ctx.hub.thermal_frame.send_replace(Some(f));
        ctx.health.set_expected_hz(rate);
        ctx.health.data(1);
        let (w, h) = camera.size();
        ctx.health.set(State::Ok, format!("sim: {w}×{h} frames"));
        k += 1;
    }
}

async fn run_gige(ctx: &TaskCtx) -> anyhow::Result<()> {
    let cfg = ctx.config().thermal.clone();
    let addr = cfg.address.parse()?;
    let cam = thermal::client::Camera::open(addr).await?;
    cam.set_int("Width", cfg.width as i64).await?;
    cam.set_int("Height", cfg.height as i64).await?;
    cam.set_enum("PixelFormat", "Mono16").await?;
    let unit = if cam.genapi.has("IRFormat") {
        cam.set_enum("IRFormat", "TemperatureLinear10mK").await?;
        thermal::PixelUnit::CentiKelvin
    } else {
        thermal::PixelUnit::CentiKelvin
    };
    let mut stream = cam
        .open_stream(1400, 8 << 20, (cfg.width * 483 * 2) as usize)
        .await?;
    cam.execute("AcquisitionStart").await?;
    let mut silence = SilenceWatch::new("thermal", "thermal", Instant::now());
    loop {
        ctx.health.beat();
        let next = tokio::select! {
            r = stream.next_frame(Duration::from_millis(250)) => r?,
            _ = ctx.shutdown.cancelled() => break,
        };
        match next {
            Some(f) if f.complete => {
                // FLIR A6xx append 3 rows of telemetry below the image.
                let h = if f.leader.height == 483 {
                    480
                } else {
                    f.leader.height
                };
                let Some(pixels) = (f.leader.width as usize)
                    .checked_mul(h as usize * 2)
                    .and_then(|n| f.data.get(..n))
                else {
                    silence.invalid();
                    ctx.health.parse_error();
                    continue;
                };
                let mut frame = thermal::ThermalFrame::from_le_u16(f.leader.width, h, pixels, unit);
                frame.host_ns = vlp16::source::now_ns();
                frame.frame_id = f.block_id;
                frame.camera_id = cam.info.serial.clone();
                let frame = Arc::new(frame);
                ctx.hub.tap.thermal(&frame);
                ctx.hub.thermal_frame.send_replace(Some(frame));
                ctx.health.data(1);
                silence.valid(ctx);
                let s = stream.stats();
                ctx.health.set(
                    State::Ok,
                    format!(
                        "{}: {} frames, {} incomplete",
                        cam.info.model, s.frames, s.incomplete_frames
                    ),
                );
            }
            Some(_) => {
                silence.invalid();
                ctx.health.dropped(1);
            }
            None => {}
        }
        let timeout = Duration::from_millis(ctx.config().thermal.timeout_ms);
        if silence.check(ctx, timeout, |d| d) {
            ctx.health.set(State::Lost, silence.lost_message(timeout));
        }
        if cam.control_lost() {
            anyhow::bail!("lost the camera's control channel");
        }
    }
    let _ = cam.execute("AcquisitionStop").await;
    cam.close().await?;
    Ok(())
}
