//! Offline subcommands over recordings (pcap, PCD, PGM files).

pub mod decode;
pub mod doors;
pub mod eval;
pub mod hotspots;
pub mod radar_dump;
pub mod thermal_grab;
