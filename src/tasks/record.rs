//! The record task: a running MCAP recording (`[record]`, `hazardd run
//! --record DIR`). The sensor tasks queue their raw data through the
//! hub's [`crate::record::Tap`]; this task adds the feed's lines (hazard
//! events, health, pose) and the map at `[record] map_period_ms`, and one
//! writer thread ([`crate::record::writer`]) encodes and writes, so the
//! disk never blocks the pipeline.
//!
//! The disk filling (less than `min_free_mib` free, or a write failing
//! with ENOSPC) raises `disk_full` and ends the recording; the daemon goes
//! on. A recording that stopped stays stopped until the next start.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::sync::mpsc::Receiver;
use std::time::{Duration, Instant};

use crate::config::Config;
use crate::hazard::{Detection, HazardKind, Level};
use crate::health::State;
use crate::record::writer::{Embedded, Limits, Recording, WriteError};
use crate::record::{Item, Stats, encode};
use crate::supervisor::TaskCtx;

/// What a recording embeds: the effective config and the calibration.
fn embedded(cfg: &Config) -> Embedded {
    let p = &cfg.perception;
    let calibration = serde_json::json!({
        "lidar_mount": p.lidar_mount,
        "extrinsics_from_sim": p.extrinsics_from_sim,
        "camera": p.camera,
        "lidar_decoder": {
            "model": cfg.lidar.model,
            "frame": cfg.lidar.frame,
            "vertical_offset": cfg.lidar.vertical_offset,
            "min_range_m": cfg.lidar.min_range_m,
            "max_range_m": cfg.lidar.max_range_m,
            "cut_angle_deg": cfg.lidar.cut_angle_deg,
        },
        // The sensors' poses when they are simulated.
        "sim_scenario": cfg.sim.scenario.display().to_string(),
    });
    Embedded {
        config_toml: toml::to_string(cfg).unwrap_or_default(),
        calibration_json: serde_json::to_string_pretty(&calibration).unwrap_or_default(),
        facts: [
            ("hazardd_version", env!("CARGO_PKG_VERSION").to_string()),
            ("robot", cfg.robot.name.clone()),
            (
                "started",
                humantime::format_rfc3339_millis(std::time::SystemTime::now()).to_string(),
            ),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect(),
    }
}

/// The writer thread: encodes and writes until the queue closes or a
/// write fails; gives the recording back with the failure.
fn write_all(
    mut rec: Recording,
    rx: Receiver<Item>,
    stats: Arc<Stats>,
) -> (Recording, Option<WriteError>) {
    let mut buf = Vec::new();
    for item in rx.iter() {
        let mut failed = None;
        encode::encode(&item, &mut buf, &mut |channel, t, data| {
            if failed.is_some() {
                return;
            }
            match rec.write(channel, t, data) {
                Ok(()) => {
                    stats.written.fetch_add(1, Ordering::Relaxed);
                    stats.bytes.fetch_add(data.len() as u64, Ordering::Relaxed);
                }
                Err(e) => failed = Some(e),
            }
        });
        stats.files.store(rec.files.len() as u64, Ordering::Relaxed);
        if let Some(e) = failed {
            // What was written stays readable up to the failure.
            let _ = rec.finish();
            return (rec, Some(e));
        }
    }
    let r = rec.finish().err();
    (rec, r)
}

/// Why the recording ended.
enum End {
    Shutdown,
    DiskFull(String),
    Failed(String),
}

/// The supervised record task.
pub async fn run(ctx: TaskCtx) -> anyhow::Result<()> {
    if !ctx.wait_enabled(|c| c.record.enabled).await {
        return Ok(());
    }
    let cfg = ctx.config();
    let rc = cfg.record.clone();
    let stem = format!(
        "{}",
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default()
            .as_secs()
    );
    let rec = Recording::new(
        &rc.dir,
        &stem,
        Limits {
            max_bytes: rc.max_file_mib.saturating_mul(1 << 20),
            max_ns: rc.max_file_s.saturating_mul(1_000_000_000),
        },
        embedded(&cfg),
    )
    .map_err(|e| anyhow::anyhow!("record.dir {}: {e}", rc.dir.display()))?;
    let stats = ctx.hub.tap.record.stats.clone();
    let (tx, rx) = std::sync::mpsc::sync_channel(rc.queue.max(1));
    let writer = {
        let stats = stats.clone();
        std::thread::Builder::new()
            .name("hazardd-record".into())
            .spawn(move || write_all(rec, rx, stats))?
    };
    ctx.hub.tap.start(tx, rc.thermal_every);
    tracing::info!(dir = %rc.dir.display(), "recording");
    let mut lines = ctx.hub.subscribe();
    let mut tick = tokio::time::interval(Duration::from_secs(1));
    let mut map_mark: (Option<u64>, Instant) = (None, Instant::now());
    let mut reported = (0u64, 0u64);
    let end = loop {
        tokio::select! {
            _ = ctx.shutdown.cancelled() => break End::Shutdown,
            l = lines.recv() => if !ctx.hub.tap.record.feed_line(l) {
                break End::Shutdown;
            },
            _ = tick.tick() => {
                ctx.health.beat();
                let now_cfg = ctx.config();
                let r = &now_cfg.record;
                ctx.hub.tap.set_thermal_every(r.thermal_every);
                if map_mark.1.elapsed() >= Duration::from_millis(r.map_period_ms) {
                    let snap = ctx.hub.map.borrow().clone();
                    if let Some(s) = snap.filter(|s| Some(s.version) != map_mark.0) {
                        map_mark = (Some(s.version), Instant::now());
                        ctx.hub.tap.send(Item::Map {
                            log_ns: vlp16::source::now_ns().max(0) as u64,
                            snapshot: s,
                        });
                    }
                }
                if let Some(mib) = crate::monitors::free_disk_mib(&rc.dir)
                    && mib < rc.min_free_mib as f64
                {
                    break End::DiskFull(format!(
                        "{:.0} MiB free on {}, under record.min_free_mib = {}",
                        mib,
                        rc.dir.display(),
                        rc.min_free_mib
                    ));
                }
                if writer.is_finished() {
                    break End::Failed("the writer stopped".into());
                }
                let (w, d) = stats.report(&ctx.health, &mut reported);
                ctx.health.set(
                    if d > 0 { State::Degraded } else { State::Ok },
                    format!(
                        "recording into {}: {w} messages, {:.1} MiB, {} file(s), {d} dropped (a slow disk)",
                        rc.dir.display(),
                        stats.bytes.load(Ordering::Relaxed) as f64 / (1024.0 * 1024.0),
                        stats.files.load(Ordering::Relaxed),
                    ),
                );
            }
        }
    };
    ctx.hub.tap.stop();
    // The queue is closed: the writer drains it and closes its file.
    let (rec, failure) = tokio::task::spawn_blocking(move || writer.join())
        .await?
        .map_err(|_| anyhow::anyhow!("the recording's writer thread panicked"))?;
    let counts: Vec<String> = rec.counts.iter().map(|(t, n)| format!("{t}={n}")).collect();
    tracing::info!(
        files = rec.files.len(),
        messages = stats.written.load(Ordering::Relaxed),
        dropped = stats.dropped.load(Ordering::Relaxed),
        counts = %counts.join(" "),
        "recording closed"
    );
    let end = match (end, failure) {
        (_, Some(e)) if e.is_disk_full() => End::DiskFull(e.to_string()),
        (_, Some(e)) => End::Failed(e.to_string()),
        (end, None) => end,
    };
    let (why, disk_full) = match end {
        End::Shutdown => return Ok(()),
        End::DiskFull(why) => (why, true),
        End::Failed(why) => (why, false),
    };
    tracing::error!(reason = %why, "recording stopped; the daemon goes on");
    ctx.health
        .set(State::Failed, format!("recording stopped: {why}"));
    // Stopped until the next start: the hazard stays while it lasts.
    loop {
        if disk_full {
            ctx.hub.detect(
                Detection::new(HazardKind::DiskFull, "recording", Level::Warning)
                    .with_source("record")
                    .with_detail("path", rc.dir.display().to_string())
                    .with_detail("reason", why.clone()),
            );
        }
        ctx.health.beat();
        if !ctx.sleep(Duration::from_secs(1)).await {
            return Ok(());
        }
    }
}
