//! The flashover warning (deliverable 3.3): a rectangle (door) in the
//! thermal image, a vertical gradient on it, smoke in front of it (SQME),
//! and a temperature above the flashover threshold (500 °C in the
//! deliverable; its experiment used a 35 °C plate, so it is config). All
//! four give a flashover warning; a hot door with a gradient but no smoke
//! yet gives a partial indication at a lower level.

use super::doors::DoorRect;

/// Thresholds.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FlashoverConfig {
    /// The hottest sample of the door's profile must reach this.
    pub flashover_c: f32,
    /// A partial indication needs at least this (gradient, no smoke).
    pub partial_c: f32,
    /// Smoke: SQME above this factor × the static baseline …
    pub sqme_factor: f64,
    /// … plus this floor, metres.
    pub sqme_floor_m: f64,
    /// Rotations learnt as the static baseline.
    pub baseline_rotations: usize,
}

impl Default for FlashoverConfig {
    fn default() -> Self {
        FlashoverConfig {
            flashover_c: 500.0,
            partial_c: 100.0,
            sqme_factor: 3.0,
            sqme_floor_m: 0.02,
            baseline_rotations: 10,
        }
    }
}

/// What the indicators say about one door.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// Nothing of note.
    None,
    /// Hot door with a gradient, no smoke (yet), or not hot enough.
    Partial,
    /// All indicators fired.
    Warning,
}

/// Combines the indicators.
pub fn verdict(door: &DoorRect, smoke: bool, cfg: &FlashoverConfig) -> Verdict {
    let hottest = door.profile_c.iter().copied().fold(f32::MIN, f32::max);
    if !door.gradient || hottest < cfg.partial_c {
        return Verdict::None;
    }
    if smoke && hottest >= cfg.flashover_c {
        Verdict::Warning
    } else {
        Verdict::Partial
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn door(gradient: bool, top: f32) -> DoorRect {
        DoorRect {
            corners: [[0.0; 2]; 4],
            profile_c: vec![top, top - 50.0],
            gradient,
        }
    }

    #[test]
    fn indicator_combinations() {
        let c = FlashoverConfig::default();
        assert_eq!(verdict(&door(true, 550.0), true, &c), Verdict::Warning);
        assert_eq!(verdict(&door(true, 550.0), false, &c), Verdict::Partial);
        assert_eq!(verdict(&door(true, 200.0), true, &c), Verdict::Partial);
        assert_eq!(verdict(&door(false, 550.0), true, &c), Verdict::None);
        assert_eq!(verdict(&door(true, 35.0), true, &c), Verdict::None);
    }
}
