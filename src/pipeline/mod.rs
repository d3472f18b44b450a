//! The perception pipeline of the paper's section II, as pure stages over
//! preallocated buffers: virtual 2D scan → LiDAR/radar fusion (and the
//! laser-radar ratio) → temperature mapping → hotspot detection, and the
//! flashover indicators; [`perception`] chains them for one rotation.

pub mod contours;
pub mod doors;
pub mod euclidean;
pub mod flashover;
pub mod fusion;
pub mod hotspot;
pub mod lrr;
pub mod map;
pub mod perception;
pub mod polygon;
pub mod predict;
pub mod slam;
pub mod sqme;
pub mod temperature_mapping;
pub mod virtual_scan;
