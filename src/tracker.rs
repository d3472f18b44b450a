//! Hazard tracker: turns per-frame detections into hazard lifecycles.
//!
//! The seeds' detectors publish a "hazard feature" per frame (deliverable
//! section 3.1). An operator needs one entry per physical hazard, not one per
//! frame, so we go beyond the seeds here: detections are associated by kind
//! and key (and by distance when they have a position), a hazard is raised
//! only after `raise_after` consecutive detections (event kinds at once),
//! and cleared after `clear_after_ms` without one. Threshold hysteresis lives
//! in the detectors ([`crate::hazard::Hysteresis`]).
//!
//! Pure and synchronous: time is passed in, so tests control it.

use std::time::{Duration, SystemTime};

use crate::config::TrackerConfig;
use crate::hazard::{Detection, Hazard, HazardState, Level, Measurement, Stamp};

/// The instant the tracker works with: monotonic for ageing, UTC for stamps.
#[derive(Debug, Clone, Copy)]
pub struct Now {
    /// Monotonic time since an arbitrary origin.
    pub mono: Duration,
    /// Wall-clock time, for the stamps shown to the operator.
    pub utc: SystemTime,
}

#[derive(Debug)]
struct Track {
    hazard: Hazard,
    consecutive: u32,
    raised: bool,
    last_detection: Duration,
    last_emit: Duration,
    /// Value and position at the last event, for the deadband.
    emitted: (Option<Measurement>, Option<[f64; 3]>),
}

/// A smoothed value kept to the precision detections carry (3 decimals):
/// the log and the feed show 317.4, not 317.40000000000003.
fn round_like(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0
}

/// Association, raise and clear logic over all active hazards.
#[derive(Debug)]
pub struct Tracker {
    cfg: TrackerConfig,
    tracks: Vec<Track>,
    id_prefix: String,
    next_id: u64,
}

impl Tracker {
    /// A tracker whose hazard ids start with `id_prefix` (unique per daemon
    /// start, so ids never repeat across restarts).
    pub fn new(cfg: TrackerConfig, id_prefix: impl Into<String>) -> Tracker {
        Tracker {
            cfg,
            tracks: Vec::new(),
            id_prefix: id_prefix.into(),
            next_id: 1,
        }
    }

    /// Swaps in new parameters (hot reload); tracks are kept.
    pub fn set_config(&mut self, cfg: TrackerConfig) {
        self.cfg = cfg;
    }

    /// Re-adopts a hazard that was active when the daemon last stopped, so
    /// that a re-detection continues the same id, and a hazard that is gone
    /// is cleared after the usual timeout instead of staying forever.
    pub fn adopt(&mut self, mut hazard: Hazard, now: Now) {
        if hazard.state == HazardState::Cleared {
            return;
        }
        hazard.state = HazardState::Updated;
        self.tracks.push(Track {
            hazard,
            consecutive: self.cfg.raise_after,
            raised: true,
            last_detection: now.mono,
            last_emit: now.mono,
            emitted: (None, None),
        });
        if let Some(t) = self.tracks.last_mut() {
            t.emitted = (t.hazard.value.clone(), t.hazard.position);
        }
    }

    /// Hazards currently raised.
    pub fn active(&self) -> impl Iterator<Item = &Hazard> {
        self.tracks.iter().filter(|t| t.raised).map(|t| &t.hazard)
    }

    /// Feeds one detection; returns the hazard event it causes, if any.
    pub fn observe(&mut self, det: Detection, now: Now) -> Option<Hazard> {
        let idx = match self.associate(&det) {
            Some(i) => i,
            None => {
                let id = format!("{}-{}", self.id_prefix, self.next_id);
                self.next_id += 1;
                let stamp = Stamp::at(now.utc, det.sensor_time_s);
                self.tracks.push(Track {
                    hazard: Hazard {
                        id,
                        kind: det.kind,
                        level: det.level,
                        state: HazardState::Raised,
                        first_seen: stamp.clone(),
                        last_seen: stamp,
                        position: det.position,
                        extent_m: det.extent_m,
                        value: det.value.clone(),
                        sources: det.sources.clone(),
                        details: det.details.clone(),
                    },
                    consecutive: 0,
                    raised: false,
                    last_detection: now.mono,
                    last_emit: now.mono,
                    emitted: (None, None),
                });
                self.tracks.len() - 1
            }
        };
        let raise_after = if det.kind.is_event() {
            1
        } else {
            self.cfg.raise_after.max(1)
        };
        let min_interval = Duration::from_millis(self.cfg.update_interval_ms);
        let track = &mut self.tracks[idx];
        let previous_level = track.hazard.level;
        let since = now.mono.saturating_sub(track.last_detection).as_secs_f64();
        track.consecutive = track.consecutive.saturating_add(1);
        track.last_detection = now.mono;
        let h = &mut track.hazard;
        h.level = det.level;
        h.last_seen = Stamp::at(now.utc, det.sensor_time_s);
        if det.position.is_some() {
            h.position = det.position;
        }
        if det.extent_m.is_some() {
            h.extent_m = det.extent_m;
        }
        // The shown value is smoothed (a hotspot's mean swings by tens of
        // degrees from rotation to rotation); a new unit starts over.
        h.value = match (h.value.take(), det.value) {
            (Some(old), Some(new))
                if old.unit == new.unit
                    && track.consecutive > 1
                    && self.cfg.value_smoothing_s > 0.0 =>
            {
                let a = 1.0 - (-since / self.cfg.value_smoothing_s).exp();
                Some(Measurement {
                    value: round_like(old.value + a * (new.value - old.value)),
                    unit: new.unit,
                })
            }
            (_, new) => new,
        };
        for s in det.sources {
            if !h.sources.contains(&s) {
                h.sources.push(s);
            }
        }
        h.details.extend(det.details);

        if !track.raised {
            if track.consecutive >= raise_after {
                track.raised = true;
                track.last_emit = now.mono;
                track.emitted = (h.value.clone(), h.position);
                h.state = HazardState::Raised;
                return Some(h.clone());
            }
            return None;
        }
        // An update is news: a level change at once; a move of more than
        // half the association radius or a value beyond its unit's deadband
        // since the last event, at most every update_interval_ms.
        let moved = match (track.emitted.1, h.position) {
            (Some(a), Some(b)) => distance(a, b) > self.cfg.association_radius_m / 2.0,
            (None, Some(_)) => true,
            _ => false,
        };
        let value_changed = match (&track.emitted.0, &h.value) {
            (Some(a), Some(b)) if a.unit == b.unit => {
                let band = self.cfg.deadband.get(&b.unit).copied().unwrap_or(0.0);
                let relative = self.cfg.deadband_ratio * a.value.abs();
                (b.value - a.value).abs() > band.max(relative)
            }
            (a, b) => a != b,
        };
        let level_changed = previous_level != h.level;
        let due = now.mono.saturating_sub(track.last_emit) >= min_interval;
        if level_changed || ((moved || value_changed) && due) {
            track.last_emit = now.mono;
            track.emitted = (h.value.clone(), h.position);
            h.state = HazardState::Updated;
            return Some(h.clone());
        }
        None
    }

    /// Ages tracks: returns the hazards cleared because no detection came
    /// for `clear_after_ms`. Pending (not yet raised) tracks that go quiet
    /// are dropped without an event: the consecutive run was broken.
    pub fn tick(&mut self, now: Now) -> Vec<Hazard> {
        let clear_after = Duration::from_millis(self.cfg.clear_after_ms);
        let mut cleared = Vec::new();
        self.tracks.retain_mut(|t| {
            let quiet = now.mono.saturating_sub(t.last_detection) >= clear_after;
            if !quiet {
                return true;
            }
            if t.raised {
                let mut h = t.hazard.clone();
                h.state = HazardState::Cleared;
                h.details.insert(
                    "cleared_after_ms".into(),
                    serde_json::Value::from(self.cfg.clear_after_ms),
                );
                cleared.push(h);
            }
            false
        });
        cleared
    }

    /// Clears one hazard at once, e.g. when a monitor knows the condition is
    /// over (a lost sensor came back). Returns the event if it was raised.
    pub fn clear_key(&mut self, kind: crate::hazard::HazardKind, key: &str) -> Option<Hazard> {
        let idx = self
            .tracks
            .iter()
            .position(|t| t.hazard.kind == kind && track_key(&t.hazard) == key)?;
        let t = self.tracks.remove(idx);
        if !t.raised {
            return None;
        }
        let mut h = t.hazard;
        h.state = HazardState::Cleared;
        Some(h)
    }

    fn associate(&self, det: &Detection) -> Option<usize> {
        let mut best: Option<(usize, f64)> = None;
        for (i, t) in self.tracks.iter().enumerate() {
            if t.hazard.kind != det.kind || track_key(&t.hazard) != det.key {
                continue;
            }
            let d = match (t.hazard.position, det.position) {
                (Some(a), Some(b)) => {
                    let d = distance(a, b);
                    if d > self.cfg.association_radius_m {
                        continue;
                    }
                    d
                }
                _ => 0.0,
            };
            if best.is_none_or(|(_, bd)| d < bd) {
                best = Some((i, d));
            }
        }
        best.map(|(i, _)| i)
    }
}

/// The association key is kept in the details so that it survives in the
/// log and re-adoption after a restart works.
fn track_key(h: &Hazard) -> &str {
    h.details
        .get("key")
        .and_then(|v| v.as_str())
        .unwrap_or_default()
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Puts the association key into the detection's details (see [`track_key`]).
pub fn keyed(mut det: Detection) -> Detection {
    if !det.key.is_empty() {
        det.details
            .insert("key".into(), serde_json::Value::from(det.key.clone()));
    }
    det
}

/// The highest level among active hazards, for the one-line status.
pub fn worst_level<'a>(hazards: impl Iterator<Item = &'a Hazard>) -> Option<Level> {
    hazards.map(|h| h.level).max()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hazard::HazardKind;

    fn cfg() -> TrackerConfig {
        TrackerConfig {
            raise_after: 3,
            clear_after_ms: 2000,
            association_radius_m: 1.0,
            update_interval_ms: 1000,
            ..TrackerConfig::default()
        }
    }

    fn at(ms: u64) -> Now {
        Now {
            mono: Duration::from_millis(ms),
            utc: SystemTime::UNIX_EPOCH + Duration::from_millis(ms),
        }
    }

    fn hot(x: f64, t: f64) -> Detection {
        keyed(
            Detection::new(HazardKind::RemoteHotspot, "", Level::Warning)
                .at(Some([x, 0.0, 0.0]))
                .with_value(t, "degC"),
        )
    }

    #[test]
    fn raises_after_n_consecutive_and_clears_after_timeout() {
        let mut tr = Tracker::new(cfg(), "t");
        assert!(tr.observe(hot(1.0, 80.0), at(0)).is_none());
        assert!(tr.observe(hot(1.1, 80.0), at(100)).is_none());
        let raised = tr
            .observe(hot(1.2, 80.0), at(200))
            .expect("raised on third");
        assert_eq!(raised.state, HazardState::Raised);
        assert_eq!(raised.first_seen.utc, "1970-01-01T00:00:00.000Z");
        assert!(tr.tick(at(2100)).is_empty(), "1.9 s quiet is not enough");
        let cleared = tr.tick(at(2200));
        assert_eq!(cleared.len(), 1);
        assert_eq!(cleared[0].id, raised.id);
        assert_eq!(cleared[0].state, HazardState::Cleared);
        assert_eq!(tr.active().count(), 0);
    }

    #[test]
    fn broken_run_does_not_raise() {
        let mut tr = Tracker::new(cfg(), "t");
        tr.observe(hot(1.0, 80.0), at(0));
        tr.observe(hot(1.0, 80.0), at(100));
        assert!(
            tr.tick(at(3000)).is_empty(),
            "pending tracks vanish quietly"
        );
        assert!(tr.observe(hot(1.0, 80.0), at(3100)).is_none());
    }

    #[test]
    fn distance_separates_objects_and_keeps_ids_stable() {
        let mut tr = Tracker::new(cfg(), "t");
        let mut ids = std::collections::BTreeSet::new();
        for i in 0..5 {
            for x in [0.0, 5.0] {
                if let Some(h) = tr.observe(hot(x + 0.05 * i as f64, 90.0), at(i * 100)) {
                    ids.insert(h.id);
                }
            }
        }
        assert_eq!(ids.len(), 2, "two objects, two ids: {ids:?}");
        assert_eq!(tr.active().count(), 2);
    }

    #[test]
    fn updates_are_rate_limited_but_level_changes_are_not() {
        let mut tr = Tracker::new(cfg(), "t");
        for i in 0..3 {
            tr.observe(hot(1.0, 80.0), at(i * 10));
        }
        assert!(tr.observe(hot(1.0, 81.0), at(100)).is_none(), "too soon");
        let mut crit = hot(1.0, 200.0);
        crit.level = Level::Critical;
        let u = tr
            .observe(crit, at(150))
            .expect("level change is immediate");
        assert_eq!(u.state, HazardState::Updated);
        assert_eq!(u.level, Level::Critical);
        let mut crit2 = hot(1.0, 210.0);
        crit2.level = Level::Critical;
        assert!(tr.observe(crit2.clone(), at(1200)).is_some(), "due again");
    }

    /// A hotspot's mean swinging by 18 °C from one detection to the next
    /// (the demo's door, 304 ↔ 322 °C): smoothed and within the deadband,
    /// no news; a real change (the door 40 °C hotter) is one.
    #[test]
    fn jitter_within_the_deadband_is_no_update_and_the_value_is_smoothed() {
        let mut tr = Tracker::new(cfg(), "t");
        for i in 0..3 {
            tr.observe(hot(1.0, 330.6), at(i * 10));
        }
        let mut updates = 0;
        let mut shown = 0.0;
        for i in 0..600u64 {
            // A minute at 10 Hz: ±9 °C around 330.6, in a pattern that is
            // not a plain alternation, and centimetres of position noise.
            let t = 330.6 + [9.0, -9.0, -9.0, 9.0, -1.3, 1.3][(i % 6) as usize];
            let jittered = hot(1.0 + 0.02 * (i % 3) as f64, t);
            if tr.observe(jittered, at(100 + i * 100)).is_some() {
                updates += 1;
            }
            shown = tr.active().next().unwrap().value.as_ref().unwrap().value;
        }
        assert!(updates <= 1, "a minute of jitter: {updates} updates");
        assert!((shown - 330.6).abs() < 6.0, "smoothed: {shown}");
        let mut got = None;
        for i in 0..50u64 {
            got = got.or(tr.observe(hot(1.0, 372.0), at(70_000 + i * 100)));
        }
        let u = got.expect("a 40 °C rise is news");
        assert_eq!(u.state, HazardState::Updated);
        assert!(u.value.unwrap().value > 336.0);
        // A unit not in the deadband table updates on any change.
        let mut tr = Tracker::new(cfg(), "t");
        let d = |v: f64| {
            keyed(
                Detection::new(HazardKind::RemoteHotspot, "", Level::Warning).with_value(v, "lux"),
            )
        };
        for i in 0..3 {
            tr.observe(d(1.0), at(i * 10));
        }
        assert!(tr.observe(d(1.1), at(2000)).is_some());
    }

    /// The demo's door: the smoke puffs swing its value 322 ↔ 327 °C
    /// every 3 s, slower than the smoothing; 5 °C of 325 is no news (the
    /// relative deadband), while 6 °C at 40 °C is.
    #[test]
    fn a_small_share_of_a_large_value_is_no_update() {
        let mut tr = Tracker::new(cfg(), "t");
        for i in 0..3 {
            tr.observe(hot(1.0, 322.0), at(i * 10));
        }
        let mut updates = 0;
        for i in 0..600u64 {
            let v = if (i / 30) % 2 == 0 { 322.0 } else { 327.2 };
            updates += usize::from(tr.observe(hot(1.0, v), at(100 + i * 100)).is_some());
        }
        assert_eq!(updates, 0);
        let mut tr = Tracker::new(cfg(), "t");
        for i in 0..3 {
            tr.observe(hot(1.0, 40.0), at(i * 10));
        }
        let mut got = None;
        for i in 0..100u64 {
            got = got.or(tr.observe(hot(1.0, 46.0), at(100 + i * 100)));
        }
        assert!(got.is_some(), "6 °C at 40 °C is news");
    }

    #[test]
    fn event_kinds_raise_at_once() {
        let mut tr = Tracker::new(cfg(), "t");
        let d = keyed(Detection::new(
            HazardKind::TaskFailure,
            "feed",
            Level::Critical,
        ));
        assert!(tr.observe(d, at(0)).is_some());
    }

    #[test]
    fn keys_separate_positionless_hazards() {
        let mut tr = Tracker::new(
            TrackerConfig {
                raise_after: 1,
                ..cfg()
            },
            "t",
        );
        let a = keyed(Detection::new(
            HazardKind::HarmfulGas,
            "gas0/CO",
            Level::Warning,
        ));
        let b = keyed(Detection::new(
            HazardKind::HarmfulGas,
            "gas0/H2S",
            Level::Warning,
        ));
        let ha = tr.observe(a.clone(), at(0)).unwrap();
        let hb = tr.observe(b, at(0)).unwrap();
        assert_ne!(ha.id, hb.id);
        assert!(tr.observe(a, at(10)).is_none(), "same key associates");
        let c = tr.clear_key(HazardKind::HarmfulGas, "gas0/CO").unwrap();
        assert_eq!(c.id, ha.id);
    }

    #[test]
    fn adopted_hazards_continue_or_clear() {
        let mut tr = Tracker::new(cfg(), "new");
        let mut tr_old = Tracker::new(
            TrackerConfig {
                raise_after: 1,
                ..cfg()
            },
            "old",
        );
        let d = keyed(Detection::new(
            HazardKind::CpuOverheat,
            "cpu",
            Level::Warning,
        ));
        let h = tr_old.observe(d.clone(), at(0)).unwrap();
        tr.adopt(h.clone(), at(0));
        assert_eq!(tr.active().next().unwrap().id, h.id);
        assert!(tr.observe(d, at(100)).is_none(), "continues quietly");
        let cleared = tr.tick(at(5000));
        assert_eq!(cleared[0].id, h.id);
    }
}
