//! MPR radar driver (the SmokeBot paper's Mechanical Pivoting Radar,
//! Fraunhofer FHR): the framed serial protocol of `PROTOCOL.md`.
//!
//! Pure parts with no I/O: [`frame`] (a `tokio_util` codec), [`msg`]
//! (payloads), [`scan`] (sweep → polar scan, the adapter's output) and
//! [`device`] (the device side, for tests and the simulator). On top,
//! [`source`] reads a serial line with tokio-serial.

pub mod device;
pub mod frame;
pub mod msg;
pub mod scan;
pub mod source;

pub use frame::{CodecStats, Frame, FrameType, MprCodec};
pub use msg::{Message, SweepView};
pub use scan::{RadarScan, ScanConfig};
