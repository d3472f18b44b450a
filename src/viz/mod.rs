//! The live view: the processed channels of a recording (the point cloud,
//! the fused and tempered scans, the pose, the hazards, health, the map,
//! the thermal image) served to Foxglove or Lichtblick over Foxglove's
//! WebSocket protocol (`[viz]`, cargo feature `viz`; `src/tasks/viz.rs`).
//!
//! The messages are the recording's own ([`crate::record::encode`]), so a
//! live view and a recording look the same in a viewer. What this module
//! adds is pure: the config and the decimation for the link.

pub mod config;
pub mod decimate;
pub mod legacy;

pub use config::VizConfig;
