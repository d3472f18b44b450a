//! `hazardd hotspots CLOUD.pcd`: Algorithm 1 over a PCD file's points.

use std::path::Path;
use std::time::Instant;

use serde::Serialize;

use crate::pcd::PointCloud;
use crate::pipeline::hotspot::{ClusterConfig, Clusterer, Hotspot, detect};

/// What the command prints.
#[derive(Debug, Serialize)]
pub struct HotspotsOut {
    /// The hotspots.
    pub hotspots: Vec<Hotspot>,
    /// Detection time, excluding file reading.
    pub core_ms: f64,
}

/// Reads the cloud and runs the detector; the threshold is in the unit of
/// `field`.
pub fn run(
    path: &Path,
    field: &str,
    threshold: f32,
    cfg: &ClusterConfig,
) -> anyhow::Result<HotspotsOut> {
    let bytes = std::fs::read(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let cloud =
        PointCloud::parse(&bytes).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let col = |n: &str| {
        cloud.field(n).ok_or_else(|| {
            anyhow::anyhow!(
                "{}: no field `{n}` (fields: {:?})",
                path.display(),
                cloud.fields
            )
        })
    };
    let (x, y, z, t) = (col("x")?, col("y")?, col("z")?, col(field)?);
    let tempered: Vec<[f32; 4]> = (0..cloud.len())
        .filter(|&i| x[i].is_finite() && y[i].is_finite() && z[i].is_finite() && t[i].is_finite())
        .map(|i| [x[i] as f32, y[i] as f32, z[i] as f32, t[i] as f32])
        .collect();
    let start = Instant::now();
    let (mut hot, mut idx) = (Vec::new(), Vec::new());
    let hotspots = detect(
        &mut Clusterer::default(),
        &tempered,
        threshold,
        cfg,
        &mut hot,
        &mut idx,
    );
    let core_ms = (start.elapsed().as_secs_f64() * 1e6).round() / 1e3;
    Ok(HotspotsOut { hotspots, core_ms })
}
