//! `map.json`, and the map topic's `map_info`: what a program needs to read
//! the layers (cell size, origin, size, layer names and units) and where
//! the submaps are. Plain data.

use serde::{Deserialize, Serialize};

use super::HazardMap;
use super::stitch::Stitched;

/// A layer's entry in `map.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LayerEntry {
    /// Its name (the files' stem).
    pub name: String,
    /// Its unit.
    pub unit: String,
}

/// A submap's pose in `map.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SubmapEntry {
    /// The SLAM submap's id.
    pub id: u64,
    /// Map frame, metres.
    pub x: f64,
    /// See `x`.
    pub y: f64,
    /// Radians.
    pub yaw: f64,
    /// The SLAM trimmed it; its pose is the last it had.
    pub frozen: bool,
}

/// `map.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapJson {
    /// Cell side, metres.
    pub cell_m: f64,
    /// The grid's lower-left corner, map frame, metres.
    pub origin: [f64; 2],
    /// Cells along x.
    pub width: usize,
    /// Cells along y.
    pub height: usize,
    /// The layers.
    pub layers: Vec<LayerEntry>,
    /// The submaps and their poses.
    pub submaps: Vec<SubmapEntry>,
}

/// The `map.json` of a map.
pub fn map_json(map: &HazardMap, st: &Stitched) -> MapJson {
    MapJson {
        cell_m: st.cell_m,
        origin: st.origin,
        width: st.width,
        height: st.height,
        layers: st
            .layers
            .iter()
            .map(|l| LayerEntry {
                name: l.name.clone(),
                unit: l.unit.clone(),
            })
            .collect(),
        submaps: map
            .submaps()
            .iter()
            .map(|s| SubmapEntry {
                id: s.id,
                x: s.pose.x,
                y: s.pose.y,
                yaw: s.pose.yaw,
                frozen: s.frozen,
            })
            .collect(),
    }
}
