//! Per-sensor and per-task health, published to the feed every second
//! whether or not data arrives (an operator must be able to tell "quiet"
//! from "dead").
//!
//! Hot paths only touch atomics ([`Component::data`], [`Component::beat`]);
//! the publisher computes rates from counter deltas.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use serde::{Deserialize, Serialize};

/// What kind of thing a component is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ComponentKind {
    /// A driver delivering sensor data.
    Sensor,
    /// A pipeline stage or service task.
    Task,
    /// A low-level monitor.
    Monitor,
}

/// Health state of one component.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum State {
    /// Not started yet.
    Starting,
    /// Working normally.
    Ok,
    /// Working with problems (drops, low rate, fallback mode).
    Degraded,
    /// Expected data is not arriving.
    Lost,
    /// No progress reported within the stall timeout.
    Stalled,
    /// Failed; the supervisor restarts it.
    Failed,
    /// Disabled by configuration.
    Disabled,
}

const NEVER: u64 = u64::MAX;

/// One component's live counters. Shared by the component and the publisher.
#[derive(Debug)]
pub struct Component {
    /// Unique name (`feed`, `monitor.wifi`, `lidar`).
    pub name: String,
    /// Sensor, task or monitor.
    pub kind: ComponentKind,
    origin: Instant,
    items: AtomicU64,
    drops: AtomicU64,
    parse_errors: AtomicU64,
    restarts: AtomicU64,
    last_data_ms: AtomicU64,
    last_beat_ms: AtomicU64,
    expected_hz_milli: AtomicU64,
    status: Mutex<(State, String)>,
}

impl Component {
    fn now_ms(&self) -> u64 {
        self.origin.elapsed().as_millis() as u64
    }

    /// Records `n` data items (packets, frames, samples); also a heartbeat.
    pub fn data(&self, n: u64) {
        let now = self.now_ms();
        self.items.fetch_add(n, Ordering::Relaxed);
        self.last_data_ms.store(now, Ordering::Relaxed);
        self.last_beat_ms.store(now, Ordering::Relaxed);
    }

    /// Records progress without data (a loop iteration, a timeout handled).
    pub fn beat(&self) {
        self.last_beat_ms.store(self.now_ms(), Ordering::Relaxed);
    }

    /// Counts items dropped because a consumer was behind.
    pub fn dropped(&self, n: u64) {
        self.drops.fetch_add(n, Ordering::Relaxed);
    }

    /// Counts malformed inputs.
    pub fn parse_error(&self) {
        self.parse_errors.fetch_add(1, Ordering::Relaxed);
    }

    /// Counts a restart by the supervisor.
    pub fn restarted(&self) {
        self.restarts.fetch_add(1, Ordering::Relaxed);
    }

    /// Sets the expected data rate (0 = none expected).
    pub fn set_expected_hz(&self, hz: f64) {
        self.expected_hz_milli
            .store((hz.max(0.0) * 1000.0) as u64, Ordering::Relaxed);
    }

    /// Sets state and a one-line message.
    pub fn set(&self, state: State, message: impl Into<String>) {
        let mut s = self.status.lock().unwrap_or_else(|p| p.into_inner());
        *s = (state, message.into());
    }

    /// Current state.
    pub fn state(&self) -> State {
        self.status.lock().unwrap_or_else(|p| p.into_inner()).0
    }

    /// Restarts so far.
    pub fn snapshot_restarts(&self) -> u64 {
        self.restarts.load(Ordering::Relaxed)
    }

    /// Milliseconds since the last heartbeat, `None` if it never beat.
    pub fn beat_age_ms(&self) -> Option<u64> {
        let b = self.last_beat_ms.load(Ordering::Relaxed);
        (b != NEVER).then(|| self.now_ms().saturating_sub(b))
    }

    /// Milliseconds since the last data item, `None` if none arrived yet.
    pub fn data_age_ms(&self) -> Option<u64> {
        let b = self.last_data_ms.load(Ordering::Relaxed);
        (b != NEVER).then(|| self.now_ms().saturating_sub(b))
    }
}

/// A snapshot of one component, as sent in `health` messages.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ComponentReport {
    /// Component name.
    pub name: String,
    /// Sensor, task or monitor.
    pub kind: ComponentKind,
    /// Current state.
    pub state: State,
    /// One-line explanation.
    #[serde(default)]
    pub message: String,
    /// Measured rate over the last period.
    pub rate_hz: f64,
    /// Expected rate, when the component has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub expected_hz: Option<f64>,
    /// Total items.
    pub items: u64,
    /// Items dropped because a consumer was behind.
    pub drops: u64,
    /// Malformed inputs.
    pub parse_errors: u64,
    /// Supervisor restarts.
    pub restarts: u64,
    /// Age of the last data item.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last_data_age_ms: Option<u64>,
}

/// All components, plus what the publisher remembers to compute rates.
#[derive(Debug)]
pub struct Registry {
    origin: Instant,
    components: Mutex<Vec<Arc<Component>>>,
    previous: Mutex<BTreeMap<String, (u64, Instant)>>,
}

impl Default for Registry {
    fn default() -> Self {
        Registry {
            origin: Instant::now(),
            components: Mutex::new(Vec::new()),
            previous: Mutex::new(BTreeMap::new()),
        }
    }
}

impl Registry {
    /// Registers (or returns the existing) component with this name.
    pub fn component(&self, name: &str, kind: ComponentKind) -> Arc<Component> {
        let mut list = self.components.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(c) = list.iter().find(|c| c.name == name) {
            return c.clone();
        }
        let c = Arc::new(Component {
            name: name.to_string(),
            kind,
            origin: self.origin,
            items: AtomicU64::new(0),
            drops: AtomicU64::new(0),
            parse_errors: AtomicU64::new(0),
            restarts: AtomicU64::new(0),
            last_data_ms: AtomicU64::new(NEVER),
            last_beat_ms: AtomicU64::new(NEVER),
            expected_hz_milli: AtomicU64::new(0),
            status: Mutex::new((State::Starting, String::new())),
        });
        list.push(c.clone());
        c
    }

    /// All registered components.
    pub fn components(&self) -> Vec<Arc<Component>> {
        self.components
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    /// Takes a snapshot; rates are over the time since the previous call.
    pub fn snapshot(&self) -> Vec<ComponentReport> {
        let now = Instant::now();
        let mut prev = self.previous.lock().unwrap_or_else(|p| p.into_inner());
        self.components()
            .iter()
            .map(|c| {
                let items = c.items.load(Ordering::Relaxed);
                let (p_items, p_t) = prev
                    .insert(c.name.clone(), (items, now))
                    .unwrap_or((items, now));
                let dt = now.duration_since(p_t).as_secs_f64();
                let rate_hz = if dt > 0.0 {
                    (items.saturating_sub(p_items)) as f64 / dt
                } else {
                    0.0
                };
                let (state, message) = c.status.lock().unwrap_or_else(|p| p.into_inner()).clone();
                let e = c.expected_hz_milli.load(Ordering::Relaxed);
                ComponentReport {
                    name: c.name.clone(),
                    kind: c.kind,
                    state,
                    message,
                    rate_hz: (rate_hz * 100.0).round() / 100.0,
                    expected_hz: (e > 0).then(|| e as f64 / 1000.0),
                    items,
                    drops: c.drops.load(Ordering::Relaxed),
                    parse_errors: c.parse_errors.load(Ordering::Relaxed),
                    restarts: c.restarts.load(Ordering::Relaxed),
                    last_data_age_ms: c.data_age_ms(),
                }
            })
            .collect()
    }
}

/// System figures sampled by the internal monitor, carried in `health`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SystemReport {
    /// Hottest thermal zone.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cpu_temp_c: Option<f64>,
    /// 1-minute load average.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub load1: Option<f64>,
    /// Available memory.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mem_available_mib: Option<f64>,
    /// Free space in the state directory.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub disk_free_mib: Option<f64>,
}

impl std::fmt::Display for SystemReport {
    /// One line for people: `CPU 52.0 °C, load 0.42, memory 1234 MiB
    /// free, disk 5678 MiB free`, with what is unknown left out.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mut parts = Vec::new();
        if let Some(t) = self.cpu_temp_c {
            parts.push(format!("CPU {t:.1} °C"));
        }
        if let Some(l) = self.load1 {
            parts.push(format!("load {l:.2}"));
        }
        if let Some(m) = self.mem_available_mib {
            parts.push(format!("memory {m:.0} MiB free"));
        }
        if let Some(d) = self.disk_free_mib {
            parts.push(format!("disk {d:.0} MiB free"));
        }
        if parts.is_empty() {
            return write!(f, "no readings");
        }
        write!(f, "{}", parts.join(", "))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_system_line_is_for_people() {
        let s = SystemReport {
            cpu_temp_c: Some(52.04),
            load1: Some(0.4216),
            mem_available_mib: None,
            disk_free_mib: Some(5678.4),
        };
        assert_eq!(s.to_string(), "CPU 52.0 °C, load 0.42, disk 5678 MiB free");
        assert_eq!(SystemReport::default().to_string(), "no readings");
    }

    #[test]
    fn snapshot_reports_counters_and_ages() {
        let r = Registry::default();
        let c = r.component("lidar", ComponentKind::Sensor);
        assert!(Arc::ptr_eq(
            &c,
            &r.component("lidar", ComponentKind::Sensor)
        ));
        assert_eq!(r.snapshot()[0].last_data_age_ms, None);
        c.data(5);
        c.dropped(2);
        c.parse_error();
        c.set_expected_hz(10.0);
        c.set(State::Degraded, "drops");
        let s = &r.snapshot()[0];
        assert_eq!((s.items, s.drops, s.parse_errors), (5, 2, 1));
        assert_eq!(s.expected_hz, Some(10.0));
        assert_eq!(s.state, State::Degraded);
        assert!(s.last_data_age_ms.is_some());
    }
}
