//! `hazardd replay FILE...` without `--out`: the replay's hazard events
//! served on the feed like the daemon's, so the operator's station (or
//! `hazardctl watch`) sees a mission again as it happened, at `--rate`.
//!
//! The feed is the daemon's own server over a hub of its own: hazards
//! with seqs from a hazard log of their own (in a temporary directory, so
//! `subscribe` with `since` works within the replay and a running
//! daemon's log is never touched), the health report with a `replay`
//! component saying how far it got. When the recording ends the hazards
//! active at its end stay on the feed until the replay is stopped
//! (SIGINT, SIGTERM).

use std::sync::Arc;

use anyhow::Context;
use tokio::signal::unix::{SignalKind, signal};
use tokio::sync::watch;
use tokio_util::sync::CancellationToken;

use super::{Pace, ReplaySummary, input::Inputs, run_with};
use crate::config::Config;
use crate::hazlog::HazardLog;
use crate::health::{ComponentKind, Registry, State};
use crate::hub::{Hub, HubCore};
use crate::supervisor::Supervisor;
use crate::tracker::Tracker;

/// A directory that is removed when dropped.
struct TempDir(std::path::PathBuf);

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Replays `inputs` onto a feed listening on `feed` (else `feed.bind`),
/// and with `viz` the live view (on it, else on `viz.bind` when empty),
/// then serves until stopped; `read_s` is how long reading `inputs`
/// took (for the summary). The summary is printed (JSON, standard
/// output) when the recording ends.
pub fn serve(
    inputs: &Inputs<'_>,
    mut cfg: Config,
    pace: Pace,
    feed: Option<&str>,
    viz: Option<&str>,
    read_s: f64,
) -> anyhow::Result<ReplaySummary> {
    if let Some(a) = feed {
        cfg.feed.bind = a.to_string();
    }
    cfg.viz.enabled = viz.is_some();
    if let Some(a) = viz.filter(|a| !a.is_empty()) {
        cfg.viz.bind = a.to_string();
    }
    let stamp = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default()
        .as_nanos();
    let state = TempDir(
        std::env::temp_dir().join(format!("hazardd-replay-{}-{stamp:x}", std::process::id())),
    );
    let (log, _) = HazardLog::open(&state.0, cfg.hazard_log.clone())
        .with_context(|| format!("a hazard log for the replay in {}", state.0.display()))?;
    let health = Arc::new(Registry::default());
    let (hub, _receivers) = Hub::new(
        state.0.clone(),
        cfg.hazard_log.max_files,
        0,
        cfg.feed.client_queue,
        cfg.daemon.channel_capacity,
        health.clone(),
    );
    // The replay's own tracker decides the events; this one only numbers
    // and logs them.
    let mut core = HubCore::new(Tracker::new(cfg.tracker.clone(), String::new()), log);
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let shutdown = CancellationToken::new();
    let (_cfg_tx, cfg_rx) = watch::channel(Arc::new(cfg.clone()));
    let listener = rt
        .block_on(tokio::net::TcpListener::bind(&cfg.feed.bind))
        .with_context(|| format!("binding the feed to {}", cfg.feed.bind))?;
    tracing::info!("replay: feed listening on {}", listener.local_addr()?);
    let listener = Arc::new(listener);
    let sup = Arc::new(
        rt.block_on(async { Supervisor::new(hub.clone(), cfg_rx.clone(), shutdown.clone()) }),
    );
    {
        let _guard = rt.enter();
        crate::daemon::spawn_feed(&sup, listener);
        // Off unless `--viz` (the task waits for `viz.enabled`).
        sup.spawn("viz", ComponentKind::Task, crate::tasks::viz::run);
    }
    let progress = health.component("replay", ComponentKind::Task);
    let total_s = match (inputs.messages.first(), inputs.messages.last()) {
        (Some(a), Some(b)) => (b.log_ns - a.log_ns) as f64 * 1e-9,
        _ => 0.0,
    };
    progress.set(State::Ok, "starting");
    // Stopping works during the replay too (it ends at the next message).
    let stop = CancellationToken::new();
    rt.spawn({
        let stop = stop.clone();
        async move {
            let (Ok(mut term), Ok(mut int)) = (
                signal(SignalKind::terminate()),
                signal(SignalKind::interrupt()),
            ) else {
                return;
            };
            tokio::select! {
                _ = term.recv() => {}
                _ = int.recv() => {}
            }
            stop.cancel();
        }
    });
    let summary = run_with(
        inputs,
        cfg,
        pace,
        Some(hub.clone()),
        &mut |_, h| {
            core.emit(&hub, h);
            Ok(())
        },
        &mut |t| {
            progress.beat();
            progress.set(
                State::Ok,
                format!("replaying: {t:.1} of {total_s:.1} s of the recording"),
            );
            !stop.is_cancelled()
        },
    );
    let summary = match summary {
        Ok(s) => s.with_read(read_s, inputs),
        Err(e) => {
            shutdown.cancel();
            return Err(e);
        }
    };
    progress.set(
        State::Ok,
        format!(
            "finished: {:.1} s replayed, {} event(s); the hazards at its end stay until stopped",
            summary.recorded_s, summary.events
        ),
    );
    println!("{}", serde_json::to_string(&summary).unwrap_or_default());
    if !stop.is_cancelled() {
        tracing::info!(
            events = summary.events,
            "replay finished; serving the feed until stopped"
        );
    }
    rt.block_on(async {
        stop.cancelled().await;
        shutdown.cancel();
        sup.tracker().close();
        let _ = tokio::time::timeout(std::time::Duration::from_secs(5), sup.tracker().wait()).await;
        if let Err(e) = core.log.flush() {
            tracing::warn!(error = %e, "the replay's hazard log");
        }
        anyhow::Ok(())
    })?;
    Ok(summary)
}
