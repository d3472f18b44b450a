//! Velodyne VLP-16 / Puck Hi-Res driver.
//!
//! Pure, allocation-free decoding ([`packet`], [`decode`], [`rotation`],
//! [`position`], [`time`]) with no I/O, and the sources on top
//! ([`pcap`] replay and recording, [`source`] for live UDP). The crate knows
//! nothing of hazardd's pipeline. The wire format is condensed in
//! `../shared/reference/vlp16.md`.

pub mod calib;
pub mod decode;
pub mod packet;
pub mod pcap;
pub mod position;
pub mod rotation;
pub mod source;
pub mod time;

pub use calib::Model;
pub use decode::{Decoder, DecoderConfig, Frame, Interpolation, Point, ReturnType};
pub use packet::{DataPacket, PacketEncoder, PacketError, ReturnMode};
pub use rotation::{Assembler, AssemblerConfig, Cell, CutGranularity, Rotation};
