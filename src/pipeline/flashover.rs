//! The flashover warning (deliverable 3.3): a rectangle (door) in the
//! thermal image, a vertical gradient on it, smoke in front of it (SQME),
//! and a temperature above the flashover threshold (500 °C in the
//! deliverable; its experiment used a 35 °C plate, so it is config). All
//! four give a flashover warning; a hot door with a gradient but no smoke
//! yet gives a partial indication at a lower level.
//!
//! Beyond the deliverable, the smoke indicator is held for
//! `smoke_hold_rotations` after SQME last exceeded its threshold: dense
//! smoke can swallow every LiDAR return behind the rectangle (no SQME at
//! all) or make SQME dip for a rotation, and an operator's warning must not
//! flap at 10 Hz.

use std::sync::Arc;

use super::doors::DoorRect;
use super::sqme::{Box3, SmokeDetector, box_from_rect, points_in_rect, sqme};
use super::temperature_mapping::Projector;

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
    /// Smoke stays indicated this many rotations after the last SQME above
    /// the threshold.
    pub smoke_hold_rotations: usize,
    /// The LiDAR box behind the door is the points projecting inside its
    /// rectangle, grown by this on every side (metres): smoke pouring out
    /// of a door is in front of it, not in its plane.
    pub box_margin_m: f32,
}

impl Default for FlashoverConfig {
    fn default() -> Self {
        FlashoverConfig {
            flashover_c: 500.0,
            partial_c: 100.0,
            sqme_factor: 3.0,
            sqme_floor_m: 0.02,
            baseline_rotations: 10,
            smoke_hold_rotations: 20,
            box_margin_m: 1.0,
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
    let hottest = door.hottest_c();
    if !door.gradient || hottest < cfg.partial_c {
        return Verdict::None;
    }
    if smoke && hottest >= cfg.flashover_c {
        Verdict::Warning
    } else {
        Verdict::Partial
    }
}

/// What the indicators say about the hottest door of one rotation.
#[derive(Debug, Clone)]
pub struct Assessment {
    /// The door (the hottest rectangle in the frame).
    pub door: DoorRect,
    /// The LiDAR box around it (LiDAR frame), if points fell inside.
    pub bbox: Option<Box3>,
    /// SQME against the previous rotation, if both had points in the box.
    pub sqme: Option<f64>,
    /// The (held) smoke indicator.
    pub smoke: bool,
    /// The combined verdict.
    pub verdict: Verdict,
}

/// The flashover indicators across rotations: the previous rotation for
/// SQME, the smoke baseline and the smoke hold. One per camera, fed every
/// rotation that has a recent thermal frame.
#[derive(Debug, Clone)]
pub struct FlashoverMonitor {
    prev: Option<Arc<vlp16::Rotation>>,
    smoke: SmokeDetector,
    /// Rotations since SQME last indicated smoke.
    since_smoke: Option<usize>,
    /// The last rotation's points behind the assessed door's rectangle
    /// (reused: no allocation per rotation).
    door_points: Vec<[f32; 3]>,
}

impl FlashoverMonitor {
    /// A monitor learning its baseline over `cfg.baseline_rotations`.
    pub fn new(cfg: &FlashoverConfig) -> FlashoverMonitor {
        FlashoverMonitor {
            prev: None,
            smoke: SmokeDetector::new(cfg.baseline_rotations),
            since_smoke: None,
            door_points: Vec::new(),
        }
    }

    /// The LiDAR points behind the door the last [`Self::step`] assessed
    /// (empty when it found none).
    pub fn door_points(&self) -> &[[f32; 3]] {
        &self.door_points
    }

    /// Assesses the hottest of `doors` (detected in the frame nearest the
    /// rotation) with the LiDAR `rotation`; `None` without a door.
    pub fn step(
        &mut self,
        doors: &[DoorRect],
        rotation: &Arc<vlp16::Rotation>,
        proj: &Projector,
        cfg: &FlashoverConfig,
    ) -> Option<Assessment> {
        let prev = self.prev.replace(rotation.clone());
        self.door_points.clear();
        let door = doors
            .iter()
            .max_by(|a, b| a.hottest_c().total_cmp(&b.hottest_c()))?;
        points_in_rect(rotation, proj, &door.corners, &mut self.door_points);
        let bbox = box_from_rect(&self.door_points, cfg.box_margin_m);
        let q = match (&prev, &bbox) {
            (Some(p), Some(b)) => sqme(p, rotation, b).map(|q| q.sqme),
            _ => None,
        };
        let now = q
            .and_then(|q| self.smoke.push(q, cfg.sqme_factor, cfg.sqme_floor_m))
            .unwrap_or(false);
        self.since_smoke = if now {
            Some(0)
        } else {
            self.since_smoke.map(|n| n + 1)
        };
        let smoke = self
            .since_smoke
            .is_some_and(|n| n <= cfg.smoke_hold_rotations);
        Some(Assessment {
            verdict: verdict(door, smoke, cfg),
            door: door.clone(),
            bbox,
            sqme: q,
            smoke,
        })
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
