//! hazardd: hazard detection for a firefighting robot.
//!
//! A re-implementation of the SmokeBot hazard toolkit (deliverable D4.2 and
//! the SSRR 2017 paper in `../shared/seeds/`). This library holds the pure
//! parts (config, hazard model, tracker, protocol) and the daemon wiring;
//! the binaries `hazardd` and `hazardctl` only parse command lines.

pub mod channel;
pub mod config;
mod config_reload;
pub mod daemon;
pub mod feed;
pub mod hazard;
pub mod hazlog;
pub mod health;
pub mod hub;
pub mod lidar;
pub mod monitors;
pub mod offline;
pub mod pcd;
pub mod perception;
pub mod pipeline;
pub mod pose;
pub mod radar;
pub mod sim;
pub mod supervisor;
pub mod thermal_task;
pub mod tracker;
