//! Whether a sensor is alive, one rule for every sensor task.
//!
//! Only *valid* data counts: a LiDAR packet whose twelve block flags check
//! out, a radar sweep that passed its CRC and parsed, a complete thermal
//! frame. Bytes that arrive but do not parse are counted, never taken as a
//! sign of life: random datagrams on the LiDAR's port, a radar on the wrong
//! baud rate or another device on the camera's address must not hide a lost
//! sensor from the operator. Silence beyond the timeout raises the sensor's
//! `sensor_lost` (critical, repeated while it lasts, so the tracker keeps
//! it); the first valid data after it clears the hazard at once rather than
//! waiting for the tracker's timeout. When invalid data is all that arrives,
//! the hazard says so (`cause: only_invalid_data`, with the count), which
//! tells the integrator to look at the wiring or the port, not the sensor's
//! power. A task restarted by the supervisor starts a new watch that does
//! not know whether its previous run left the hazard raised: its first
//! valid data clears it all the same (a no-op when none is active).

use std::time::{Duration, Instant};

use crate::hazard::{Detection, HazardKind, Level};
use crate::supervisor::TaskCtx;

/// What a poll found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Silence {
    /// Valid data within the timeout.
    Alive,
    /// No valid data for `quiet`; `invalid` items arrived meanwhile.
    Lost {
        /// Time since the last valid item (or since the watch started).
        quiet: Duration,
        /// Invalid items since the last valid one.
        invalid: u64,
        /// True on the poll that found the sensor lost.
        first: bool,
    },
}

/// The silence of one sensor: a pure state machine over instants, plus the
/// glue that raises and clears its hazard through a task's hub.
#[derive(Debug, Clone)]
pub struct SilenceWatch {
    key: &'static str,
    source: &'static str,
    last_valid: Instant,
    invalid: u64,
    lost: bool,
    /// No valid data yet since the watch started: a previous run of the
    /// task may have left the hazard raised.
    fresh: bool,
}

impl SilenceWatch {
    /// A watch for the sensor `key` (the hazard's key, `lidar`) whose
    /// detections name `source` (`vlp16`); silence counts from `now`.
    pub fn new(key: &'static str, source: &'static str, now: Instant) -> SilenceWatch {
        SilenceWatch {
            key,
            source,
            last_valid: now,
            invalid: 0,
            lost: false,
            fresh: true,
        }
    }

    /// The sensor's hazard key (`lidar`).
    pub fn key(&self) -> &'static str {
        self.key
    }

    /// The source its detections name (`vlp16`).
    pub fn source(&self) -> &'static str {
        self.source
    }

    /// Valid data arrived at `now`; true when the sensor was lost, or this
    /// is the watch's first valid data (the hazard is to be cleared).
    pub fn valid_at(&mut self, now: Instant) -> bool {
        self.last_valid = now;
        self.invalid = 0;
        let fresh = std::mem::replace(&mut self.fresh, false);
        std::mem::replace(&mut self.lost, false) || fresh
    }

    /// Data arrived that did not parse: counted, not a sign of life.
    pub fn invalid(&mut self) {
        self.invalid += 1;
    }

    /// Whether `timeout` has passed at `now` without valid data.
    pub fn poll_at(&mut self, now: Instant, timeout: Duration) -> Silence {
        let quiet = now.saturating_duration_since(self.last_valid);
        if quiet < timeout {
            return Silence::Alive;
        }
        let first = !std::mem::replace(&mut self.lost, true);
        Silence::Lost {
            quiet,
            invalid: self.invalid,
            first,
        }
    }

    /// Whether the sensor is lost (as of the last poll).
    pub fn is_lost(&self) -> bool {
        self.lost
    }

    /// The health message while lost.
    pub fn lost_message(&self, timeout: Duration) -> String {
        let mut m = format!("no valid data for > {} ms", timeout.as_millis());
        if self.invalid > 0 {
            m += &format!(
                "; {} invalid items meanwhile (wrong device, port or settings?)",
                self.invalid
            );
        }
        m
    }

    /// [`SilenceWatch::valid_at`] now, clearing the hazard when it was lost.
    pub fn valid(&mut self, ctx: &TaskCtx) {
        let was_lost = self.lost;
        if self.valid_at(Instant::now()) {
            if was_lost {
                tracing::info!(sensor = self.key, "valid data is back: sensor_lost cleared");
            } else {
                tracing::info!(sensor = self.key, "first valid data");
            }
            ctx.hub.clear(HazardKind::SensorLost, self.key);
        }
    }

    /// [`SilenceWatch::poll_at`] now; while lost, (re-)raises the hazard,
    /// with `extra` details added. Returns whether the sensor is lost.
    pub fn check(
        &mut self,
        ctx: &TaskCtx,
        timeout: Duration,
        extra: impl FnOnce(Detection) -> Detection,
    ) -> bool {
        let Silence::Lost {
            quiet,
            invalid,
            first,
        } = self.poll_at(Instant::now(), timeout)
        else {
            return false;
        };
        if first {
            tracing::warn!(
                sensor = self.key,
                quiet_ms = quiet.as_millis() as u64,
                invalid,
                "no valid data: sensor lost"
            );
        }
        let cause = if invalid > 0 {
            "only_invalid_data"
        } else {
            "silent"
        };
        let d = Detection::new(HazardKind::SensorLost, self.key, Level::Critical)
            .with_source(self.source)
            .with_detail("silent_ms", quiet.as_millis() as u64)
            .with_detail("cause", cause)
            .with_detail("invalid_items", invalid)
            .at(ctx.hub.position());
        ctx.hub.detect(extra(d));
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: Duration = Duration::from_millis(500);

    #[test]
    fn only_valid_data_keeps_a_sensor_alive() {
        let t0 = Instant::now();
        let mut w = SilenceWatch::new("lidar", "vlp16", t0);
        assert_eq!(w.poll_at(t0 + T / 2, T), Silence::Alive);
        assert!(
            w.valid_at(t0),
            "the first valid data clears a restart's leftover"
        );
        assert!(!w.valid_at(t0), "once");
        for _ in 0..1000 {
            w.invalid();
        }
        assert_eq!(
            w.poll_at(t0 + T, T),
            Silence::Lost {
                quiet: T,
                invalid: 1000,
                first: true
            }
        );
        assert!(matches!(
            w.poll_at(t0 + 2 * T, T),
            Silence::Lost { first: false, .. }
        ));
        assert!(w.lost_message(T).contains("1000 invalid items"));
        assert!(w.is_lost());
        assert!(w.valid_at(t0 + 2 * T), "back");
        assert!(!w.valid_at(t0 + 2 * T), "only once");
        assert_eq!(w.poll_at(t0 + 2 * T + T / 2, T), Silence::Alive);
        assert_eq!(
            w.poll_at(t0 + 3 * T, T),
            Silence::Lost {
                quiet: T,
                invalid: 0,
                first: true
            }
        );
    }
}
