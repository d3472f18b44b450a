//! Offline subcommands over recordings (pcap, PCD, PGM files).

pub mod decode;
pub mod doors;
pub mod eval;
pub mod hotspots;
pub mod map;
pub mod predict;
pub mod radar_dump;
pub mod replay;
pub mod slam;
pub mod thermal_grab;

/// Whether `e` is a write to an output whose reader has gone (`| head`):
/// the reader took what it wanted, so the command ends quietly, with
/// success, instead of printing "Broken pipe" and failing a pipeline.
pub fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}
