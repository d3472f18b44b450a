//! Gas monitor: per-species thresholds for harmful gas and for low
//! visibility from gas (deliverable Table 1), fed by `ingest` readings
//! until the gas unit has a driver.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Duration;

use tokio::sync::Mutex;

use crate::channel::Receiver;
use crate::config::GasSpecies;
use crate::feed::protocol::Reading;
use crate::hazard::{Detection, HazardKind, Hysteresis, Level, LevelBands};
use crate::health::State;
use crate::hub::IngestBatch;
use crate::supervisor::TaskCtx;

/// Thresholding state of one (sensor, species) pair.
#[derive(Debug, Default)]
pub struct GasState {
    harmful: LevelBands,
    visibility: Hysteresis,
}

/// Classifies one reading; pure so it can be tested without a daemon.
pub fn classify(
    st: &mut GasState,
    species: &GasSpecies,
    r: &Reading,
    robot: Option<[f64; 3]>,
) -> Vec<Detection> {
    let mut out = Vec::new();
    let (Some(name), Some(ppm)) = (&r.species, r.ppm) else {
        return out;
    };
    let key = format!("{}/{}", r.sensor, name);
    let position = r.position.or(robot);
    let base = |kind, level| {
        let mut d = Detection::new(kind, key.clone(), level)
            .with_value(ppm, "ppm")
            .with_source(r.sensor.clone())
            .with_detail("species", name.clone())
            .at(position);
        d.sensor_time_s = r.sensor_time_s;
        d
    };
    if let Some(warn) = species.harmful_ppm {
        let crit = species.critical_ppm.unwrap_or(f64::INFINITY);
        if let Some(level) = st.harmful.high(ppm, warn, crit, species.margin_ppm) {
            out.push(base(HazardKind::HarmfulGas, level).with_detail("threshold_ppm", warn));
        }
    }
    if let Some(v) = species.low_visibility_ppm
        && st.visibility.high(ppm, v, species.margin_ppm)
    {
        out.push(
            base(HazardKind::GasLowVisibility, Level::Warning).with_detail("threshold_ppm", v),
        );
    }
    out
}

/// The gas monitor's state over all sensors and species, on a clock the
/// caller gives (ns): the daemon's task runs it on the host clock, `hazardd
/// replay` on the recording's, so both classify a batch the same way.
#[derive(Debug, Default)]
pub struct GasMonitor {
    /// Per `sensor/species`: the thresholds' state and when it was last
    /// read.
    states: BTreeMap<String, (GasState, i64)>,
    /// The latest concentration per `sensor/species`, for health.
    pub latest: BTreeMap<String, f64>,
}

impl GasMonitor {
    /// Forgets sensors silent for `stale_ns` (a sensor that comes back
    /// starts its hysteresis afresh).
    pub fn expire(&mut self, now_ns: i64, stale_ns: i64) {
        self.states.retain(|_, (_, t)| now_ns - *t < stale_ns);
        let states = &self.states;
        self.latest.retain(|k, _| states.contains_key(k));
    }

    /// Classifies one batch received at `now_ns` with the robot at
    /// `robot`; `at_robot(species, ppm)` is told each reading taken at the
    /// robot (the map's gas layer). Readings of species not configured
    /// are ignored.
    pub fn push(
        &mut self,
        species: &[GasSpecies],
        readings: &[Reading],
        now_ns: i64,
        robot: Option<[f64; 3]>,
        at_robot: &mut dyn FnMut(&str, f64),
    ) -> Vec<Detection> {
        let mut out = Vec::new();
        for r in readings {
            let Some(sp) = species.iter().find(|s| Some(&s.name) == r.species.as_ref()) else {
                continue;
            };
            let key = format!("{}/{}", r.sensor, sp.name);
            if let Some(ppm) = r.ppm {
                self.latest.insert(key.clone(), ppm);
                // Readings measured elsewhere (`position`) are not the
                // robot's: the map places gas at the robot.
                if r.position.is_none() {
                    at_robot(&sp.name, ppm);
                }
            }
            let (st, seen) = self
                .states
                .entry(key)
                .or_insert_with(|| (GasState::default(), now_ns));
            *seen = now_ns;
            out.extend(classify(st, sp, r, robot));
        }
        out
    }
}

const WAITING: &str = "waiting for readings (feed ingest or the simulated gas sensor)";

/// Health's one line: the latest reading of each sensor and species.
fn summary(latest: &BTreeMap<String, f64>) -> String {
    if latest.is_empty() {
        return WAITING.to_string();
    }
    let mut parts: Vec<String> = latest
        .iter()
        .take(4)
        .map(|(k, ppm)| format!("{k} {ppm:.0} ppm"))
        .collect();
    if latest.len() > 4 {
        parts.push(format!("and {} more", latest.len() - 4));
    }
    parts.join(", ")
}

/// The gas task; the receiver is shared so a restarted task picks it up.
pub async fn run(ctx: TaskCtx, rx: Arc<Mutex<Receiver<IngestBatch>>>) -> anyhow::Result<()> {
    let mut rx = rx.lock().await;
    let mut monitor = GasMonitor::default();
    let mut tick = tokio::time::interval(Duration::from_secs(1));
    let mut reported = rx.dropped();
    ctx.health.set(State::Ok, WAITING);
    loop {
        tokio::select! {
            _ = ctx.shutdown.cancelled() => return Ok(()),
            _ = tick.tick() => {
                ctx.health.beat();
                let stale_ms = ctx.config().monitors.gas.stale_after_ms;
                monitor.expire(vlp16::source::now_ns(), stale_ms.saturating_mul(1_000_000) as i64);
                ctx.health.set(State::Ok, summary(&monitor.latest));
                let d = rx.dropped();
                ctx.health.dropped(d.saturating_sub(reported));
                reported = d;
            }
            batch = rx.recv() => {
                let Some(batch) = batch else { return Ok(()) };
                let cfg = ctx.config();
                let now = batch.received_ns;
                let detections = monitor.push(
                    &cfg.monitors.gas.species,
                    &batch.readings,
                    now,
                    ctx.hub.position(),
                    &mut |species, ppm| {
                        if let Ok(mut l) = ctx.hub.latest_readings.lock() {
                            l.gas_ppm.insert(species.to_string(), (now, ppm as f32));
                        }
                    },
                );
                for d in detections {
                    ctx.hub.detect(d);
                }
                ctx.health.data(batch.readings.len() as u64);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn co() -> GasSpecies {
        GasSpecies {
            name: "CO".into(),
            harmful_ppm: Some(50.0),
            critical_ppm: Some(400.0),
            low_visibility_ppm: Some(200.0),
            margin_ppm: 5.0,
        }
    }

    #[test]
    fn health_says_the_latest_readings() {
        let mut latest = BTreeMap::new();
        assert!(summary(&latest).starts_with("waiting"));
        latest.insert("sim-gas/CO".to_string(), 63.4);
        assert_eq!(summary(&latest), "sim-gas/CO 63 ppm");
        for i in 0..5 {
            latest.insert(format!("g{i}/CO"), 1.0);
        }
        assert!(
            summary(&latest).ends_with("and 2 more"),
            "{}",
            summary(&latest)
        );
    }

    fn reading(ppm: f64) -> Reading {
        Reading {
            sensor: "gas0".into(),
            species: Some("CO".into()),
            ppm: Some(ppm),
            position: None,
            sensor_time_s: None,
        }
    }

    #[test]
    fn the_monitor_classifies_batches_tells_the_map_and_forgets_silent_sensors() {
        let mut m = GasMonitor::default();
        let mut elsewhere = reading(70.0);
        elsewhere.sensor = "far".into();
        elsewhere.position = Some([9.0, 9.0, 0.0]);
        let mut at_robot = Vec::new();
        let d = m.push(
            &[co()],
            &[reading(60.0), elsewhere],
            1_000,
            Some([1.0, 2.0, 0.0]),
            &mut |s, ppm| at_robot.push((s.to_string(), ppm)),
        );
        assert_eq!(d.len(), 2);
        assert_eq!(d[0].position, Some([1.0, 2.0, 0.0]));
        assert_eq!(
            d[1].position,
            Some([9.0, 9.0, 0.0]),
            "where it was measured"
        );
        assert_eq!(at_robot, [("CO".to_string(), 60.0)], "only the robot's own");
        assert_eq!(m.latest.len(), 2);
        // A species nobody configured is ignored.
        let mut h2 = reading(1e6);
        h2.species = Some("H2".into());
        assert!(
            m.push(&[co()], &[h2], 2_000, None, &mut |_, _| {})
                .is_empty()
        );
        m.expire(1_000 + 10, 100);
        assert_eq!(m.latest.len(), 2);
        m.expire(1_000 + 100, 100);
        assert!(m.latest.is_empty(), "silent for the stale time");
    }

    #[test]
    fn thresholds_levels_and_visibility() {
        let mut st = GasState::default();
        assert!(classify(&mut st, &co(), &reading(10.0), None).is_empty());
        let d = classify(&mut st, &co(), &reading(60.0), Some([1.0, 2.0, 0.0]));
        assert_eq!(d.len(), 1);
        assert_eq!(
            (d[0].kind, d[0].level),
            (HazardKind::HarmfulGas, Level::Warning)
        );
        assert_eq!(d[0].key, "gas0/CO");
        assert_eq!(d[0].position, Some([1.0, 2.0, 0.0]));
        let d = classify(&mut st, &co(), &reading(450.0), None);
        let kinds: Vec<_> = d.iter().map(|d| (d.kind, d.level)).collect();
        assert_eq!(
            kinds,
            vec![
                (HazardKind::HarmfulGas, Level::Critical),
                (HazardKind::GasLowVisibility, Level::Warning)
            ]
        );
        assert_eq!(
            classify(&mut st, &co(), &reading(47.0), None).len(),
            1,
            "hysteresis"
        );
        assert!(classify(&mut st, &co(), &reading(44.0), None).is_empty());
    }
}
