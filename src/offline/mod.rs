//! Offline subcommands over recordings (pcap, PCD, PGM files).

pub mod decode;
