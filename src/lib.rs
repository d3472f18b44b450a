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
pub mod fuzzing;
pub mod hazard;
pub mod hazlog;
pub mod health;
pub mod hub;
pub mod monitors;
pub mod offline;
pub mod pcd;
pub mod pipeline;
pub mod pose;
pub mod record;
pub mod sim;
pub mod supervisor;
pub mod tasks;
pub mod tracker;
pub mod viz;
