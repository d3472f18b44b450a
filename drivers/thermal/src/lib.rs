//! Radiometric thermal cameras for hazardd.
//!
//! - [`gvcp`], [`gvsp`], [`genicam`]: pure GigE Vision / GenICam codecs;
//! - [`client`]: the GigE Vision client over tokio UDP (FLIR A655sc);
//! - [`frame`]: [`ThermalFrame`], kelvin per pixel, PGM / PNG in centi-kelvin;
//! - `v4l2` (feature `v4l2`): V4L2 Y16 cameras (Lepton, Boson).
//!
//! The condensed protocol facts are in `../shared/reference/thermal.md`.

pub mod client;
pub mod frame;
pub mod genicam;
pub mod gvcp;
pub mod gvsp;
#[cfg(feature = "v4l2")]
pub mod v4l2;
pub mod y16;

pub use frame::{PixelUnit, ThermalFrame};
