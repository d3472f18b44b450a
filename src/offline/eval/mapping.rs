//! The hazard map inside `hazardd eval` and `hazardd map`: each rotation's
//! SLAM scan, tempered scan, hotspots, smoke beams and the simulated gas
//! and Wi-Fi readings go into the SLAM's newest submap, placed with the
//! SLAM's estimate (the readings are taken where the robot truly is, as a
//! sensor on it would, and placed where the SLAM believes it is).

use crate::pipeline::map::{HazardMap, MapConfig, rotation::MapRotation};
use crate::pipeline::perception::Perception;
use crate::pipeline::slam::Slam;
use crate::pose::Pose;
use crate::sim::gas::GasField;
use crate::sim::scenario::Scenario;
use crate::sim::sensors::wifi_dbm;

/// The map of one run and its reusable buffers.
pub struct EvalMap {
    /// The map.
    pub map: HazardMap,
    gas: GasField,
    species: Vec<String>,
    rotation: MapRotation,
    readings: Vec<f32>,
    /// Wall-clock seconds spent inserting.
    pub insert_s: f64,
    /// Each submap's pose when mapping moved on to the next one, and the
    /// time of its first rotation: where a map that never re-stitches
    /// would keep it (the loop-closure test compares the two).
    pub built: std::collections::BTreeMap<u64, (Pose, f64)>,
}

impl EvalMap {
    /// An empty map for scenario `s`.
    pub fn new(s: &Scenario, cfg: MapConfig) -> EvalMap {
        EvalMap {
            species: cfg.gas_species.clone(),
            map: HazardMap::new(cfg),
            gas: GasField::new(s),
            rotation: MapRotation::default(),
            readings: Vec::new(),
            insert_s: 0.0,
            built: Default::default(),
        }
    }

    /// Moves the submaps to the SLAM's current graph poses (every
    /// rotation, and at the end after [`super::slam::EvalSlam::finish`]).
    pub fn sync_poses(&mut self, slam: &Slam) {
        sync_poses(&mut self.map, slam);
    }

    /// Adds the rotation perception just made at `t_mid`: `robot` is the
    /// pose it was placed with, `truth` where the robot is; `slam` the
    /// SLAM after this rotation's step (`None` with `--pose truth`: one
    /// submap in the map frame).
    pub fn add(
        &mut self,
        s: &Scenario,
        perception: &Perception,
        slam: Option<&Slam>,
        robot: Pose,
        truth: Pose,
        t_mid: f64,
    ) {
        self.rotation.fill(perception);
        self.gas.advance_to(t_mid);
        self.readings.clear();
        for sp in &self.species {
            self.readings
                .push(self.gas.ppm(sp, truth.x, truth.y) as f32);
        }
        let gas: Vec<(&str, f32)> = self
            .species
            .iter()
            .map(String::as_str)
            .zip(self.readings.iter().copied())
            .collect();
        let wifi = wifi_dbm(s, truth.x, truth.y).map(|v| v as f32);
        let scan = self.rotation.scan(t_mid, robot, wifi, &gas);
        let t0 = std::time::Instant::now();
        match slam.and_then(|sl| sl.submaps().last().map(|sm| (sl, sm))) {
            Some((sl, newest)) => {
                sync_poses(&mut self.map, sl);
                self.map.insert(newest.id, newest.pose, &scan);
                // The newest's entry follows it until the next one starts.
                let first = self.built.get(&newest.id).map_or(t_mid, |b| b.1);
                self.built.insert(newest.id, (newest.pose, first));
            }
            None => self.map.insert(0, Pose::default(), &scan),
        }
        self.insert_s += t0.elapsed().as_secs_f64();
    }
}

/// Places `map`'s submaps at the SLAM's graph poses (a field borrow, so
/// that `EvalMap::add` can call it while its scan borrows other fields).
fn sync_poses(map: &mut HazardMap, slam: &Slam) {
    map.sync_poses(slam.submaps().iter().map(|sm| (sm.id, &sm.pose)));
}
