//! `hazardd doors FRAME.pgm|png`: door rectangles and their vertical
//! temperature gradient in a radiometric frame (centi-kelvin).

use std::path::Path;
use std::time::Instant;

use serde::Serialize;

use crate::pipeline::doors::{DoorConfig, DoorRect, detect};

/// What the command prints.
#[derive(Debug, Serialize)]
pub struct DoorsOut {
    /// Rectangles found.
    pub rectangles: Vec<DoorRect>,
    /// Detection time, excluding file reading.
    pub core_ms: f64,
}

/// Reads the frame and detects.
pub fn run(path: &Path, cfg: &DoorConfig) -> anyhow::Result<DoorsOut> {
    let frame = thermal::ThermalFrame::read(path)?;
    let start = Instant::now();
    let rectangles = detect(&frame, cfg);
    let core_ms = (start.elapsed().as_secs_f64() * 1e6).round() / 1e3;
    Ok(DoorsOut {
        rectangles,
        core_ms,
    })
}
