//! Daemon wiring: opens the log, binds the feed, spawns every task under
//! the supervisor, talks to systemd and handles signals.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use sd_notify::NotifyState;
use tokio::net::TcpListener;
use tokio::signal::unix::{SignalKind, signal};
use tokio::sync::{Mutex, watch};
use tokio_util::sync::CancellationToken;

use crate::config::{self, Config};
use crate::feed::protocol::{ServerMsg, Topic};
use crate::hazard::utc_string;
use crate::hazlog::{HazardLog, StateLock};
use crate::health::{ComponentKind, Registry, State};
use crate::hub::{Hub, HubCore, HubInput, TICK};
use crate::supervisor::{Supervisor, TaskCtx};
use crate::tracker::Tracker;
use crate::{channel, monitors};

/// How long shutdown may take before tasks are abandoned (systemd's stop
/// timeout is longer; the brief asks for 2 s).
pub const SHUTDOWN_GRACE: Duration = Duration::from_millis(1800);

/// Options from the command line.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// The file SIGHUP re-reads; `None` when running an embedded config.
    pub config_path: Option<PathBuf>,
    /// Overrides `feed.bind`.
    pub feed_addr: Option<String>,
}

/// Bounds glibc's malloc to two arenas; call before the runtime starts.
///
/// glibc gives each thread that allocates an arena of its own (up to
/// eight per core), and tokio's blocking pool starts and ends threads on
/// demand (thermal rendering, log writes), so RSS climbs in steps of
/// several MB that look like a leak on a long-running robot: measured on
/// the demo (debug build, 2 cores) 48 → 88 MB within two minutes, flat at
/// 32–46 MB with two arenas. Two arenas are plenty for a daemon whose hot
/// paths allocate nothing per packet or point.
pub fn bound_malloc_arenas() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets an allocator parameter; it is called before
    // any other thread of ours exists and takes no pointers.
    unsafe {
        libc::mallopt(libc::M_ARENA_MAX, 2);
    }
}

fn notify(states: &[NotifyState]) {
    // Not under systemd (no NOTIFY_SOCKET) is fine.
    let _ = sd_notify::notify(states);
}

/// Runs the daemon until SIGTERM/SIGINT or until `shutdown` is cancelled.
pub async fn run(cfg: Config, opts: RunOptions, shutdown: CancellationToken) -> anyhow::Result<()> {
    // Handlers first: SIGHUP's default action is to terminate, and a reload
    // may arrive while we are still starting.
    let mut hup = signal(SignalKind::hangup())?;
    let mut term = signal(SignalKind::terminate())?;
    let mut int = signal(SignalKind::interrupt())?;
    let mut cfg = cfg;
    if let Some(a) = &opts.feed_addr {
        cfg.feed.bind = a.clone();
    }
    let health = Arc::new(Registry::default());
    // Before the log: a second daemon on this state_dir stops here.
    let state_lock = StateLock::acquire(&cfg.daemon.state_dir).with_context(|| {
        format!(
            "locking the state directory {}",
            cfg.daemon.state_dir.display()
        )
    })?;
    let (log, recovery) = HazardLog::open(&cfg.daemon.state_dir, cfg.hazard_log.clone())
        .with_context(|| {
            format!(
                "opening the hazard log in {}",
                cfg.daemon.state_dir.display()
            )
        })?;
    if recovery.torn_bytes > 0 || recovery.bad_lines > 0 {
        tracing::warn!(
            torn_bytes = recovery.torn_bytes,
            bad_lines = recovery.bad_lines,
            "hazard log repaired at start-up"
        );
    }
    let (hub, receivers) = Hub::new(
        cfg.daemon.state_dir.clone(),
        cfg.hazard_log.max_files,
        log.last_seq(),
        cfg.feed.client_queue,
        cfg.daemon.channel_capacity,
        health.clone(),
    );
    let id_prefix = format!(
        "{:x}",
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default()
            .as_millis()
    );
    let mut core = HubCore::new(Tracker::new(cfg.tracker.clone(), id_prefix), log);
    core.adopt(&hub, recovery.active.into_values().collect());
    tracing::info!(
        seq = hub.seq(),
        active = hub.active_count(),
        "hazard log open"
    );

    let listener = TcpListener::bind(&cfg.feed.bind)
        .await
        .with_context(|| format!("binding the feed to {}", cfg.feed.bind))?;
    let feed_addr = listener.local_addr()?;
    tracing::info!("feed listening on {feed_addr}");
    let listener = Arc::new(listener);

    let (cfg_tx, cfg_rx) = watch::channel(Arc::new(cfg.clone()));
    let sup = Arc::new(Supervisor::new(
        hub.clone(),
        cfg_rx.clone(),
        shutdown.clone(),
    ));

    let hub_state = Arc::new(Mutex::new((core, receivers.input)));
    sup.spawn("hub", ComponentKind::Task, move |ctx| {
        hub_task(ctx, hub_state.clone())
    });
    spawn_feed(&sup, listener);
    sup.spawn("lidar", ComponentKind::Sensor, crate::tasks::lidar::run);
    sup.spawn("radar", ComponentKind::Sensor, crate::tasks::radar::run);
    sup.spawn("thermal", ComponentKind::Sensor, crate::tasks::thermal::run);
    let scans_rx = Arc::new(Mutex::new(receivers.scans));
    sup.spawn("perception", ComponentKind::Task, move |ctx| {
        let rx = scans_rx.clone();
        async move {
            if !ctx.wait_enabled(|c| c.perception.enabled).await {
                return Ok(());
            }
            crate::tasks::perception::run(ctx, rx).await
        }
    });
    let slam_rx = Arc::new(Mutex::new(receivers.slam_scans));
    sup.spawn("slam", ComponentKind::Task, move |ctx| {
        let rx = slam_rx.clone();
        async move {
            if !ctx.wait_enabled(|c| c.slam_running()).await {
                return Ok(());
            }
            crate::tasks::slam::run(ctx, rx).await
        }
    });
    let map_rx = Arc::new(Mutex::new(receivers.map_inputs));
    sup.spawn("map", ComponentKind::Task, move |ctx| {
        crate::tasks::map::run(ctx, map_rx.clone())
    });
    sup.spawn("predict", ComponentKind::Task, crate::tasks::predict::run);
    sup.spawn("record", ComponentKind::Task, crate::tasks::record::run);
    sup.spawn("viz", ComponentKind::Task, crate::tasks::viz::run);
    sup.spawn(
        "monitor.internal",
        ComponentKind::Monitor,
        monitors::internal,
    );
    sup.spawn("monitor.wifi", ComponentKind::Monitor, monitors::wifi);
    sup.spawn("monitor.ambient", ComponentKind::Monitor, monitors::ambient);
    let gas_rx = Arc::new(Mutex::new(receivers.readings));
    sup.spawn("monitor.gas", ComponentKind::Monitor, move |ctx| {
        monitors::gas::run(ctx, gas_rx.clone())
    });
    tokio::spawn(sup.clone().watchdog());

    let config_health = health.component("config", ComponentKind::Task);
    config_health.set(State::Ok, "loaded");
    notify(&[
        NotifyState::Ready,
        NotifyState::Status(&format!("feed on {feed_addr}, seq {}", hub.seq())),
    ]);
    tracing::info!(robot = %cfg.robot.name, "hazardd ready");

    loop {
        tokio::select! {
            _ = shutdown.cancelled() => break,
            _ = term.recv() => { tracing::info!("SIGTERM: stopping"); break }
            _ = int.recv() => { tracing::info!("SIGINT: stopping"); break }
            _ = hup.recv() => reload(&opts, &cfg_tx, &config_health),
        }
    }
    notify(&[NotifyState::Stopping, NotifyState::Status("stopping")]);
    shutdown.cancel();
    let tracker = sup.tracker();
    tracker.close();
    if tokio::time::timeout(SHUTDOWN_GRACE, tracker.wait())
        .await
        .is_err()
    {
        tracing::warn!("some tasks did not stop within {SHUTDOWN_GRACE:?}");
    }
    tracing::info!("hazardd stopped");
    // Held until every task has stopped writing the log.
    drop(state_lock);
    Ok(())
}

/// SIGHUP: re-read the file; keep running on an invalid one.
fn reload(
    opts: &RunOptions,
    cfg_tx: &watch::Sender<Arc<Config>>,
    config_health: &crate::health::Component,
) {
    let Some(path) = &opts.config_path else {
        tracing::warn!("SIGHUP ignored: running an embedded config, no file to re-read");
        return;
    };
    let mono = NotifyState::monotonic_usec_now().ok();
    let mut states = vec![NotifyState::Reloading];
    states.extend(mono);
    notify(&states);
    match Config::load(path).map(|mut c| {
        if let Some(a) = &opts.feed_addr {
            c.feed.bind = a.clone();
        }
        c
    }) {
        Err(e) => {
            let msg = format!("reload failed, keeping the running config: {e}");
            tracing::error!("{msg}");
            config_health.set(
                State::Degraded,
                msg.lines().next().unwrap_or_default().to_string(),
            );
            notify(&[
                NotifyState::Ready,
                NotifyState::Status(&msg.replace('\n', " ")),
            ]);
        }
        Ok(new) => {
            let running = cfg_tx.borrow().clone();
            let out = config::reload(&running, &new);
            cfg_tx.send_replace(Arc::new(out.effective));
            tracing::info!(applied = ?out.applied, "config reloaded");
            if !out.needs_restart.is_empty() {
                tracing::warn!(keys = ?out.needs_restart, "changed keys that need a restart were not applied");
            }
            config_health.set(
                State::Ok,
                format!(
                    "reloaded: {} key(s) applied, {} need a restart",
                    out.applied.len(),
                    out.needs_restart.len()
                ),
            );
            notify(&[NotifyState::Ready, NotifyState::Status("config reloaded")]);
        }
    }
}

type HubState = Arc<Mutex<(HubCore, channel::Receiver<HubInput>)>>;

async fn hub_task(ctx: TaskCtx, state: HubState) -> anyhow::Result<()> {
    let mut guard = state.lock().await;
    let (core, rx) = &mut *guard;
    let mut tick = tokio::time::interval(TICK);
    let mut reported = rx.dropped();
    let mut log_failing = false;
    ctx.health.set(State::Ok, "");
    loop {
        tokio::select! {
            _ = ctx.shutdown.cancelled() => {
                while let Some(input) = rx.try_recv() {
                    core.handle(&ctx.hub, input);
                }
                if let Err(e) = core.log.flush() {
                    let st = core.log.status();
                    tracing::error!(error = %e, pending = st.pending, "stopping with hazard events not written to the log");
                }
                return Ok(());
            }
            _ = tick.tick() => {
                core.tracker.set_config(ctx.config().tracker.clone());
                let st = core.tick(&ctx.hub);
                log_health(&ctx, &st, &mut log_failing);
                let d = rx.dropped();
                ctx.health.dropped(d - reported);
                reported = d;
                ctx.health.beat();
            }
            input = rx.recv() => {
                let Some(input) = input else { return Ok(()) };
                core.handle(&ctx.hub, input);
                ctx.health.data(1);
            }
        }
    }
}

/// The hub's health says whether every event is durable; the change is
/// logged once each way.
fn log_health(ctx: &TaskCtx, st: &crate::hazlog::LogStatus, failing: &mut bool) {
    let now_failing = st.pending > 0 || st.error.is_some();
    if now_failing {
        let msg = format!(
            "hazard log: {} event(s) not durable yet, {} dropped ({})",
            st.pending,
            st.lost,
            st.error.as_deref().unwrap_or("waiting")
        );
        if !*failing {
            tracing::error!("{msg}; live events go on, the log is retried every {TICK:?}");
        }
        ctx.health.set(State::Degraded, msg);
    } else if *failing {
        tracing::info!(lost = st.lost, "hazard log: every waiting event written");
        ctx.health.set(State::Ok, "");
    }
    *failing = now_failing;
}

/// Spawns the feed's server on `listener` and the health report's task:
/// what an operator station talks to, the daemon's and `hazardd replay`'s.
pub(crate) fn spawn_feed(sup: &Supervisor, listener: Arc<TcpListener>) {
    sup.spawn("feed", ComponentKind::Task, move |ctx| {
        let l = listener.clone();
        async move {
            crate::feed::server::serve(
                l,
                ctx.hub.clone(),
                ctx.cfg.clone(),
                ctx.shutdown.clone(),
                ctx.health.clone(),
            )
            .await
        }
    });
    sup.spawn("health", ComponentKind::Task, health_task);
}

/// Publishes the health report every `daemon.health_period_ms` (and the
/// systemd status line on change).
async fn health_task(ctx: TaskCtx) -> anyhow::Result<()> {
    ctx.health.set(State::Ok, "");
    let mut last_status = String::new();
    loop {
        let period = Duration::from_millis(ctx.config().daemon.health_period_ms);
        let components = ctx.hub.health.snapshot();
        let bad: Vec<&str> = components
            .iter()
            .filter(|c| !matches!(c.state, State::Ok | State::Disabled | State::Starting))
            .map(|c| c.name.as_str())
            .collect();
        let status = if bad.is_empty() { "ok" } else { "degraded" };
        let active = ctx.hub.active_count();
        let summary = if bad.is_empty() {
            format!("ok, {active} active hazard(s), seq {}", ctx.hub.seq())
        } else {
            format!("degraded: {}; {active} active hazard(s)", bad.join(", "))
        };
        // Only on change: the notify socket is a small datagram queue.
        if summary != last_status {
            notify(&[NotifyState::Status(&summary)]);
            last_status = summary;
        }
        let system = ctx
            .hub
            .system
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone();
        let last_detected = ctx
            .hub
            .last_detected
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone();
        let msg = ServerMsg::Health {
            time: utc_string(std::time::SystemTime::now()),
            status: status.into(),
            active_hazards: active,
            components,
            system,
            last_detected,
        };
        ctx.hub.publish(Topic::Health, msg.to_line());
        ctx.health.data(1);
        if !ctx.sleep(period).await {
            return Ok(());
        }
    }
}
