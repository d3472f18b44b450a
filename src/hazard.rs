//! The hazard model: what the operator station is told about.
//!
//! The kinds follow the deliverable's Table 1 (low-level hazards), Table 2
//! (high-level hazards) and section 3.1 (internal hazards). We add the
//! internal kinds a daemon needs (sensor lost, task failure, disk full,
//! memory low) because the operator must trust that silence means "no
//! hazard", not "hazardd is broken".

use std::collections::BTreeMap;
use std::time::SystemTime;

use serde::{Deserialize, Serialize};

/// The category of a hazard, as named on the wire (`snake_case`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HazardKind {
    /// Table 1: heat source detected from a distance by temperature mapping.
    RemoteHotspot,
    /// Table 1: on-board temperature sensors above threshold.
    HighAmbientTemperature,
    /// Table 1: smoke/fog detected remotely by the laser-radar ratio.
    RemoteLowVisibility,
    /// Table 1: low visibility inferred from gas-sensor readings near the robot.
    GasLowVisibility,
    /// Table 1: harmful or toxic gas measured by the gas sensor.
    HarmfulGas,
    /// Table 1: Wi-Fi signal below threshold at the robot's position.
    WifiDeadSpot,
    /// Section 3.1 internal hazard: CPU temperature too high.
    CpuOverheat,
    /// Internal: a sensor stopped delivering data.
    SensorLost,
    /// Internal: a daemon task failed, panicked or stalled.
    TaskFailure,
    /// Internal: the state directory is running out of space.
    DiskFull,
    /// Internal: the machine is running out of memory.
    MemoryLow,
    /// Section 3.3: rectangle + gradient + smoke + temperature.
    FlashoverWarning,
    /// Table 2: heat together with flammable gas.
    Explosion,
    /// Table 2: hot fuel gases with little ventilation.
    Backdraft,
    /// Table 2: flammable gases under the ceiling with an ignition source.
    Rollover,
    /// Section 3.4: a hazard predicted by the diffusion model.
    Predicted,
}

impl HazardKind {
    /// Every kind, in wire order; used by docs and tests.
    pub const ALL: [HazardKind; 16] = [
        HazardKind::RemoteHotspot,
        HazardKind::HighAmbientTemperature,
        HazardKind::RemoteLowVisibility,
        HazardKind::GasLowVisibility,
        HazardKind::HarmfulGas,
        HazardKind::WifiDeadSpot,
        HazardKind::CpuOverheat,
        HazardKind::SensorLost,
        HazardKind::TaskFailure,
        HazardKind::DiskFull,
        HazardKind::MemoryLow,
        HazardKind::FlashoverWarning,
        HazardKind::Explosion,
        HazardKind::Backdraft,
        HazardKind::Rollover,
        HazardKind::Predicted,
    ];

    /// The wire name (`remote_hotspot`, ...).
    pub fn as_str(self) -> &'static str {
        match self {
            HazardKind::RemoteHotspot => "remote_hotspot",
            HazardKind::HighAmbientTemperature => "high_ambient_temperature",
            HazardKind::RemoteLowVisibility => "remote_low_visibility",
            HazardKind::GasLowVisibility => "gas_low_visibility",
            HazardKind::HarmfulGas => "harmful_gas",
            HazardKind::WifiDeadSpot => "wifi_dead_spot",
            HazardKind::CpuOverheat => "cpu_overheat",
            HazardKind::SensorLost => "sensor_lost",
            HazardKind::TaskFailure => "task_failure",
            HazardKind::DiskFull => "disk_full",
            HazardKind::MemoryLow => "memory_low",
            HazardKind::FlashoverWarning => "flashover_warning",
            HazardKind::Explosion => "explosion",
            HazardKind::Backdraft => "backdraft",
            HazardKind::Rollover => "rollover",
            HazardKind::Predicted => "predicted",
        }
    }

    /// Event-like kinds are raised on their first detection: a task failure
    /// is one event, there is no "second consecutive" one to wait for.
    pub fn is_event(self) -> bool {
        matches!(self, HazardKind::TaskFailure | HazardKind::SensorLost)
    }
}

/// Severity shown to the operator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Level {
    /// Worth knowing, no action needed.
    Info,
    /// Take care.
    Warning,
    /// Act now.
    Critical,
}

/// Where a hazard is in its lifecycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HazardState {
    /// First report of this hazard.
    Raised,
    /// Still present; level, value or position changed.
    Updated,
    /// No longer detected.
    Cleared,
}

/// A point in time, both as the sensor saw it and as wall-clock UTC.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stamp {
    /// Sensor time in seconds, when the source has its own clock.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensor_time_s: Option<f64>,
    /// RFC 3339 UTC time at which the host observed it.
    pub utc: String,
}

impl Stamp {
    /// A stamp for `t` with an optional sensor time.
    pub fn at(t: SystemTime, sensor_time_s: Option<f64>) -> Stamp {
        Stamp {
            sensor_time_s,
            utc: utc_string(t),
        }
    }
}

/// RFC 3339 with milliseconds, e.g. `2026-12-13T21:05:00.123Z`.
pub fn utc_string(t: SystemTime) -> String {
    humantime::format_rfc3339_millis(t).to_string()
}

/// A measured value and its unit, e.g. `{ "value": 87.5, "unit": "degC" }`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Measurement {
    /// The number.
    pub value: f64,
    /// The unit (`degC`, `dBm`, `ppm`, `MiB`, `ratio`, ...).
    pub unit: String,
}

/// One hazard as sent to the operator station and stored in the log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Hazard {
    /// Stable for the hazard's whole lifecycle, unique across restarts.
    pub id: String,
    /// What it is.
    pub kind: HazardKind,
    /// How bad it is.
    pub level: Level,
    /// Raised, updated or cleared.
    pub state: HazardState,
    /// First detection.
    pub first_seen: Stamp,
    /// Latest detection.
    pub last_seen: Stamp,
    /// Position in the map frame (metres), when known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position: Option<[f64; 3]>,
    /// Extent (metres) around `position`, when known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub extent_m: Option<[f64; 3]>,
    /// The measured value behind the hazard.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub value: Option<Measurement>,
    /// Which sensors or components contributed.
    #[serde(default)]
    pub sources: Vec<String>,
    /// Free-form details for the operator (kind-specific).
    #[serde(default)]
    pub details: BTreeMap<String, serde_json::Value>,
}

/// A single-frame observation from a detector, before tracking.
///
/// Detectors emit one per sample while the condition holds (after their
/// own hysteresis); the [`crate::tracker::Tracker`] turns the stream into
/// lifecycles.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    /// What was detected.
    pub kind: HazardKind,
    /// Identifies the physical thing when there is no position
    /// (`cpu`, `wlan0`, `gas0/CO`, a task name); empty for spatial hazards.
    pub key: String,
    /// Severity of this observation.
    pub level: Level,
    /// Map-frame position, when known.
    pub position: Option<[f64; 3]>,
    /// Extent around the position.
    pub extent_m: Option<[f64; 3]>,
    /// The measured value.
    pub value: Option<Measurement>,
    /// Contributing sensors.
    pub sources: Vec<String>,
    /// Kind-specific details.
    pub details: BTreeMap<String, serde_json::Value>,
    /// Sensor time of the observation, when the sensor has a clock.
    pub sensor_time_s: Option<f64>,
}

impl Detection {
    /// A detection with just kind, key and level; fill the rest by field.
    pub fn new(kind: HazardKind, key: impl Into<String>, level: Level) -> Detection {
        Detection {
            kind,
            key: key.into(),
            level,
            position: None,
            extent_m: None,
            value: None,
            sources: Vec::new(),
            details: BTreeMap::new(),
            sensor_time_s: None,
        }
    }

    /// Builder: attach a measured value.
    pub fn with_value(mut self, value: f64, unit: &str) -> Detection {
        self.value = Some(Measurement {
            value,
            unit: unit.to_string(),
        });
        self
    }

    /// Builder: attach a source name.
    pub fn with_source(mut self, source: impl Into<String>) -> Detection {
        self.sources.push(source.into());
        self
    }

    /// Builder: attach a detail.
    pub fn with_detail(mut self, key: &str, value: impl Into<serde_json::Value>) -> Detection {
        self.details.insert(key.to_string(), value.into());
        self
    }

    /// Builder: attach the sensor's own time of the observation.
    pub fn with_sensor_time(mut self, t_s: f64) -> Detection {
        self.sensor_time_s = Some(t_s);
        self
    }

    /// Builder: attach a position.
    pub fn at(mut self, position: Option<[f64; 3]>) -> Detection {
        self.position = position;
        self
    }
}

/// Threshold with hysteresis: on at `raise`, off only below `raise - margin`
/// (or above `raise + margin` for "low is bad" quantities such as Wi-Fi
/// signal). Prevents a value hovering at the threshold from flapping.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hysteresis {
    active: bool,
}

impl Hysteresis {
    /// Starts inactive.
    pub const fn new() -> Hysteresis {
        Hysteresis { active: false }
    }

    /// For quantities where high is bad. Returns whether the condition holds.
    pub fn high(&mut self, value: f64, raise: f64, margin: f64) -> bool {
        self.active = if self.active {
            value > raise - margin
        } else {
            value >= raise
        };
        self.active
    }

    /// For quantities where low is bad. Returns whether the condition holds.
    pub fn low(&mut self, value: f64, raise: f64, margin: f64) -> bool {
        self.active = if self.active {
            value < raise + margin
        } else {
            value <= raise
        };
        self.active
    }

    /// Forces the state off (e.g. when the sensor went away).
    pub fn reset(&mut self) {
        self.active = false;
    }
}

impl Default for Hysteresis {
    fn default() -> Self {
        Hysteresis::new()
    }
}

/// Two-level classification for "high is bad" values with hysteresis on
/// both levels: returns the level, or `None` when below the warning band.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LevelBands {
    warning: Hysteresis,
    critical: Hysteresis,
}

impl LevelBands {
    /// Classifies `value` against `warning` and `critical` thresholds.
    pub fn high(&mut self, value: f64, warning: f64, critical: f64, margin: f64) -> Option<Level> {
        let w = self.warning.high(value, warning, margin);
        let c = self.critical.high(value, critical, margin);
        if c {
            Some(Level::Critical)
        } else if w {
            Some(Level::Warning)
        } else {
            None
        }
    }

    /// Classifies `value` where low is bad (`warning` > `critical`).
    pub fn low(&mut self, value: f64, warning: f64, critical: f64, margin: f64) -> Option<Level> {
        let w = self.warning.low(value, warning, margin);
        let c = self.critical.low(value, critical, margin);
        if c {
            Some(Level::Critical)
        } else if w {
            Some(Level::Warning)
        } else {
            None
        }
    }

    /// Forces both bands off.
    pub fn reset(&mut self) {
        self.warning.reset();
        self.critical.reset();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hysteresis_high_does_not_flap() {
        let mut h = Hysteresis::new();
        assert!(!h.high(79.9, 80.0, 5.0));
        assert!(h.high(80.0, 80.0, 5.0));
        assert!(h.high(76.0, 80.0, 5.0), "inside the margin stays on");
        assert!(!h.high(75.0, 80.0, 5.0), "below raise - margin clears");
        assert!(!h.high(79.0, 80.0, 5.0), "needs the raise level again");
    }

    #[test]
    fn hysteresis_low_mirrors() {
        let mut h = Hysteresis::new();
        assert!(!h.low(-79.0, -80.0, 5.0));
        assert!(h.low(-80.0, -80.0, 5.0));
        assert!(h.low(-76.0, -80.0, 5.0));
        assert!(!h.low(-75.0, -80.0, 5.0));
    }

    #[test]
    fn bands_escalate_and_fall_back() {
        let mut b = LevelBands::default();
        assert_eq!(b.high(50.0, 80.0, 95.0, 5.0), None);
        assert_eq!(b.high(85.0, 80.0, 95.0, 5.0), Some(Level::Warning));
        assert_eq!(b.high(96.0, 80.0, 95.0, 5.0), Some(Level::Critical));
        assert_eq!(b.high(91.0, 80.0, 95.0, 5.0), Some(Level::Critical));
        assert_eq!(b.high(89.0, 80.0, 95.0, 5.0), Some(Level::Warning));
        assert_eq!(b.high(74.0, 80.0, 95.0, 5.0), None);
    }

    #[test]
    fn kinds_serialize_as_their_wire_names() {
        for k in HazardKind::ALL {
            let s = serde_json::to_string(&k).unwrap();
            assert_eq!(s, format!("\"{}\"", k.as_str()));
        }
    }
}
