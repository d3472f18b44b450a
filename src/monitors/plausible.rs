//! Plausibility of an on-board temperature before it can raise a hazard.
//!
//! Beyond the deliverable (section 3.1 thresholds a sensor's reading as
//! it comes): a device's board temperature rides in packets any host on
//! the network can forge, or a corrupted frame can carry, and one wrong
//! byte would raise a critical `high_ambient_temperature`. A reading is
//! therefore believed only within the physical range and when the reading
//! before it agrees within the rate a board can heat or cool; a lone
//! outlier is dropped, and a real change (which persists) is believed from
//! its second reading on.

/// The gate for one temperature stream.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plausible {
    /// Lowest physical reading, °C.
    pub min_c: f64,
    /// Highest physical reading, °C.
    pub max_c: f64,
    /// Fastest physical change, °C per second.
    pub max_rate_c_per_s: f64,
    /// Change allowed between readings whatever the interval (the
    /// sensor's resolution and noise), °C.
    pub slack_c: f64,
    last: Option<(i64, f64)>,
}

impl Plausible {
    /// For electronics boards (VLP-16 top/bottom, the MPR's RF and board
    /// sensors): −40…125 °C (the industrial component range), at most
    /// 1 °C/s (a board in a housing has seconds-to-minutes of thermal lag
    /// even when the room burns), 2 °C of slack.
    pub fn board() -> Plausible {
        Plausible {
            min_c: -40.0,
            max_c: 125.0,
            max_rate_c_per_s: 1.0,
            slack_c: 2.0,
            last: None,
        }
    }

    /// Whether the reading `c` taken at `t_ns` (any monotonic-enough ns
    /// clock) is believed; every in-range reading becomes the reference
    /// for the next.
    pub fn accept(&mut self, t_ns: i64, c: f64) -> bool {
        if !c.is_finite() || c < self.min_c || c > self.max_c {
            return false;
        }
        let agrees = self.last.is_some_and(|(t0, c0)| {
            let dt_s = (t_ns.saturating_sub(t0)).max(0) as f64 * 1e-9;
            (c - c0).abs() <= self.slack_c + self.max_rate_c_per_s * dt_s
        });
        self.last = Some((t_ns, c));
        agrees
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: i64 = 1_000_000_000;

    #[test]
    fn a_reading_is_believed_when_the_one_before_agrees() {
        let mut p = Plausible::board();
        assert!(!p.accept(0, 41.0), "the first reading waits for a second");
        assert!(p.accept(S / 10, 41.0));
        assert!(!p.accept(2 * S / 10, 120.0), "a jump of 79 °C in 0.1 s");
        assert!(!p.accept(3 * S / 10, 41.0), "nor back, compared with it");
        assert!(p.accept(4 * S / 10, 41.5));
        // A real, slow rise is followed.
        let mut t = 4 * S / 10;
        let mut c = 41.5;
        for _ in 0..80 {
            t += S;
            c += 0.9;
            assert!(p.accept(t, c), "{c} °C");
        }
    }

    #[test]
    fn readings_out_of_the_physical_range_are_never_believed() {
        let mut p = Plausible::board();
        for _ in 0..3 {
            assert!(!p.accept(0, 206.0));
            assert!(!p.accept(0, f64::NAN));
            assert!(!p.accept(0, -60.0));
        }
    }
}
