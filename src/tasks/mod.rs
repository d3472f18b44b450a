//! The daemon's long-running sensor and pipeline tasks, each supervised
//! (`crate::supervisor`): the drivers' glue (lidar, radar, thermal) and the
//! perception, SLAM, map and prediction stages, the recording and the live view. The pure algorithms they run live in
//! `crate::pipeline`; what they share — waiting while disabled, watching a
//! sensor's silence — lives here and in [`TaskCtx`](crate::supervisor::TaskCtx).

pub mod lidar;
pub mod map;
pub mod perception;
pub mod predict;
pub mod radar;
pub mod record;
mod silence;
pub mod slam;
pub mod thermal;
pub mod viz;

pub use silence::{Silence, SilenceWatch};
