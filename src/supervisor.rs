//! Task supervision: every driver, stage, monitor and the feed runs under
//! here. A task that returns an error or panics is logged, becomes a
//! `task_failure` hazard and is restarted with exponential backoff; a task
//! that stops reporting progress is `stalled`, which also withholds the
//! systemd watchdog so that a wedged daemon gets restarted. Nothing dies
//! silently.

use std::future::Future;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tokio::sync::watch;
use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;

use crate::config::Config;
use crate::hazard::{Detection, HazardKind, Level};
use crate::health::{Component, ComponentKind, State};
use crate::hub::Hub;

/// What a supervised task gets.
#[derive(Clone)]
pub struct TaskCtx {
    /// The task's name.
    pub name: String,
    /// Cancelled at shutdown.
    pub shutdown: CancellationToken,
    /// The task's health counters; call `beat` or `data` regularly.
    pub health: Arc<Component>,
    /// The hazard hub.
    pub hub: Arc<Hub>,
    /// The running config (swapped on reload).
    pub cfg: watch::Receiver<Arc<Config>>,
}

impl TaskCtx {
    /// The current config.
    pub fn config(&self) -> Arc<Config> {
        self.cfg.borrow().clone()
    }

    /// Waits while `enabled(config)` is false, with the health saying
    /// so; false when shutting down. Every task with an `enabled` key
    /// starts with this.
    pub async fn wait_enabled(&self, enabled: impl Fn(&Config) -> bool) -> bool {
        while !enabled(&self.config()) {
            self.health.set(State::Disabled, "disabled in config");
            if !self.sleep(Duration::from_secs(1)).await {
                return false;
            }
        }
        true
    }

    /// Sleeps `d`, beating at least every second; false when shutting down.
    pub async fn sleep(&self, d: Duration) -> bool {
        let end = tokio::time::Instant::now() + d;
        loop {
            self.health.beat();
            let now = tokio::time::Instant::now();
            if now >= end {
                return true;
            }
            let step = (end - now).min(Duration::from_secs(1));
            tokio::select! {
                _ = self.shutdown.cancelled() => return false,
                _ = tokio::time::sleep(step) => {}
            }
        }
    }
}

/// Spawns and watches tasks.
pub struct Supervisor {
    tracker: TaskTracker,
    shutdown: CancellationToken,
    hub: Arc<Hub>,
    cfg: watch::Receiver<Arc<Config>>,
    tasks: Mutex<Vec<Arc<Component>>>,
}

fn panic_message(e: tokio::task::JoinError) -> String {
    match e.try_into_panic() {
        Ok(p) => {
            if let Some(s) = p.downcast_ref::<&str>() {
                format!("panicked: {s}")
            } else if let Some(s) = p.downcast_ref::<String>() {
                format!("panicked: {s}")
            } else {
                "panicked".into()
            }
        }
        Err(e) => e.to_string(),
    }
}

impl Supervisor {
    /// A supervisor whose tasks stop when `shutdown` is cancelled.
    pub fn new(
        hub: Arc<Hub>,
        cfg: watch::Receiver<Arc<Config>>,
        shutdown: CancellationToken,
    ) -> Supervisor {
        Supervisor {
            tracker: TaskTracker::new(),
            shutdown,
            hub,
            cfg,
            tasks: Mutex::new(Vec::new()),
        }
    }

    /// The tracker, to wait for all tasks at shutdown.
    pub fn tracker(&self) -> &TaskTracker {
        &self.tracker
    }

    /// Runs `make(ctx)` until shutdown, restarting it when it fails.
    /// A task that returns `Ok(())` before shutdown is restarted too: a
    /// supervised task is meant to run for the daemon's lifetime.
    pub fn spawn<F, Fut>(&self, name: &str, kind: ComponentKind, make: F)
    where
        F: Fn(TaskCtx) -> Fut + Send + Sync + 'static,
        Fut: Future<Output = anyhow::Result<()>> + Send + 'static,
    {
        let health = self.hub.health.component(name, kind);
        health.beat();
        self.tasks
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .push(health.clone());
        let ctx = TaskCtx {
            name: name.to_string(),
            shutdown: self.shutdown.clone(),
            health,
            hub: self.hub.clone(),
            cfg: self.cfg.clone(),
        };
        self.tracker.spawn(async move {
            let mut attempt = 0u32;
            loop {
                let started = Instant::now();
                ctx.health.beat();
                let result = tokio::spawn(make(ctx.clone())).await;
                if ctx.shutdown.is_cancelled() {
                    break;
                }
                let why = match result {
                    Ok(Ok(())) => "exited unexpectedly".to_string(),
                    Ok(Err(e)) => format!("{e:#}"),
                    Err(e) => panic_message(e),
                };
                let d = ctx.config().daemon.clone();
                if started.elapsed() > Duration::from_secs(60) {
                    attempt = 0;
                }
                let backoff = Duration::from_millis(
                    d.restart_backoff_min_ms
                        .saturating_mul(1u64 << attempt.min(20))
                        .min(d.restart_backoff_max_ms),
                );
                attempt += 1;
                tracing::error!(task = %ctx.name, error = %why, ?backoff, "task failed; restarting");
                ctx.health.set(State::Failed, why.clone());
                ctx.health.restarted();
                ctx.hub.detect(
                    Detection::new(HazardKind::TaskFailure, ctx.name.clone(), Level::Critical)
                        .with_source(ctx.name.clone())
                        .with_detail("error", why)
                        .with_detail("restart_in_ms", backoff.as_millis() as u64),
                );
                tokio::select! {
                    _ = ctx.shutdown.cancelled() => break,
                    _ = tokio::time::sleep(backoff) => {}
                }
            }
        });
    }

    /// Checks every task's progress; returns true when all are alive.
    /// Stalled tasks are marked and reported as hazards.
    pub fn check(&self) -> bool {
        let stall = Duration::from_millis(self.cfg.borrow().daemon.stall_timeout_ms);
        let tasks = self.tasks.lock().unwrap_or_else(|p| p.into_inner()).clone();
        let mut alive = true;
        for t in tasks {
            let state = t.state();
            if state == State::Disabled {
                continue;
            }
            let age = t.beat_age_ms().map(Duration::from_millis);
            let stalled = age.is_some_and(|a| a > stall);
            if stalled {
                alive = false;
                if state != State::Stalled {
                    tracing::error!(task = %t.name, ?age, "task stalled");
                    t.set(
                        State::Stalled,
                        format!("no progress for {} ms", stall.as_millis()),
                    );
                }
                self.hub.detect(
                    Detection::new(HazardKind::TaskFailure, t.name.clone(), Level::Critical)
                        .with_source(t.name.clone())
                        .with_detail("error", "stalled")
                        .with_detail("no_progress_ms", age.unwrap_or_default().as_millis() as u64),
                );
            } else if state == State::Stalled {
                tracing::info!(task = %t.name, "task progressing again");
                t.set(State::Ok, "progressing again");
            } else if state == State::Failed {
                alive = false;
            }
        }
        alive
    }

    /// Sends `WATCHDOG=1` every half watchdog period while every task is
    /// alive; checks run every 250 ms either way so stalls are reported.
    pub async fn watchdog(self: Arc<Self>) {
        let interval = sd_notify::watchdog_enabled().map(|d| d / 2);
        let mut tick = tokio::time::interval(Duration::from_millis(250));
        let mut last_ping = Instant::now() - Duration::from_secs(3600);
        loop {
            tokio::select! {
                _ = self.shutdown.cancelled() => return,
                _ = tick.tick() => {}
            }
            let alive = self.check();
            if let Some(iv) = interval
                && alive
                && last_ping.elapsed() >= iv
            {
                let _ = sd_notify::notify(&[sd_notify::NotifyState::Watchdog]);
                last_ping = Instant::now();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::health::Registry;
    use crate::hub::HubInput;
    use std::sync::atomic::{AtomicU32, Ordering};

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_panicking_task_becomes_a_hazard_and_is_restarted() {
        let dir = tempfile::tempdir().unwrap();
        let (hub, mut rx) = Hub::new(
            dir.path().into(),
            2,
            0,
            8,
            64,
            Arc::new(Registry::default()),
        );
        let mut cfg = Config::default();
        cfg.daemon.restart_backoff_min_ms = 10;
        let (_tx, cfg_rx) = watch::channel(Arc::new(cfg));
        let token = CancellationToken::new();
        let sup = Supervisor::new(hub.clone(), cfg_rx, token.clone());
        let runs = Arc::new(AtomicU32::new(0));
        let r = runs.clone();
        sup.spawn("flaky", ComponentKind::Task, move |ctx| {
            let n = r.fetch_add(1, Ordering::SeqCst);
            async move {
                if n == 0 {
                    panic!("boom");
                }
                if n == 1 {
                    anyhow::bail!("broken pipe");
                }
                ctx.shutdown.cancelled().await;
                Ok(())
            }
        });
        let mut errors = vec![];
        while errors.len() < 2 {
            let input = tokio::time::timeout(Duration::from_secs(5), rx.input.recv())
                .await
                .unwrap()
                .unwrap();
            if let HubInput::Detect(d) = input {
                assert_eq!(d.kind, HazardKind::TaskFailure);
                assert_eq!(d.key, "flaky");
                errors.push(d.details["error"].as_str().unwrap().to_string());
            }
        }
        assert_eq!(
            errors,
            vec!["panicked: boom".to_string(), "broken pipe".to_string()]
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
        assert_eq!(runs.load(Ordering::SeqCst), 3, "restarted twice, then ran");
        let c = hub.health.component("flaky", ComponentKind::Task);
        assert_eq!(c.snapshot_restarts(), 2);
        token.cancel();
        sup.tracker().close();
        tokio::time::timeout(Duration::from_secs(2), sup.tracker().wait())
            .await
            .unwrap();
    }
}
