//! `hazardd map SCENARIO --out DIR`: the simulated scenario through the
//! whole pipeline (SLAM included) into the hazard map, exported as
//! map_server PGM + YAML, one NPY and one PNG per layer, and `map.json`.

pub mod files;

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;

pub use crate::pipeline::map::info::{LayerEntry, MapJson, SubmapEntry};

use crate::config::Config;
use crate::offline::eval::mapping::EvalMap;
use crate::offline::eval::{EvalOptions, eval_with_map};
use crate::pipeline::map::info::map_json;
use crate::pipeline::map::stitch::Stitched;
use crate::pipeline::predict::layers::{PredictedRegions, predict_map};
use crate::sim::scenario::Scenario;

/// What `hazardd map` prints.
#[derive(Debug, Clone, Serialize)]
pub struct MapOut {
    /// Cells of the stitched map.
    pub cells: usize,
    /// Submaps.
    pub submaps: usize,
    /// The layers' names.
    pub layers: Vec<String>,
    /// Stitches of the global map (each from the submaps).
    pub restitches: u64,
    /// Milliseconds spent in the map (inserting and stitching), not in
    /// the rest of the pipeline.
    pub core_ms: f64,
    /// Of which the last stitch.
    pub stitch_ms: f64,
    /// Bytes the submaps hold.
    pub bytes: usize,
    /// The hot regions of the hotspot layer (probability ≥ 0.5, 8-connected),
    /// those within a metre of each other folded into one object: the
    /// remote-hotspot hazards the daemon would raise.
    pub hotspots: Vec<crate::pipeline::map::hotspots::LayerHotspot>,
    /// The SLAM's trajectory error, when it ran.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ate_rmse_m: Option<f64>,
    /// The layers `[predict]` made of the final map (`LAYER.predicted_T1`,
    /// ...; exported beside the map's own); empty with `[predict]` off.
    pub predicted_layers: Vec<String>,
    /// Milliseconds the prediction took.
    pub predict_ms: f64,
    /// Where a predicted layer crosses its hazard threshold: what would be
    /// the `predicted` hazards.
    pub predicted: Vec<crate::pipeline::predict::layers::PredictedRegion>,
    /// The directory written.
    pub out: PathBuf,
}

/// Writes every export of `st` into `dir`.
pub fn write_all(json: &MapJson, st: &Stitched, dir: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
    let write = |name: &str, bytes: &[u8]| {
        let p = dir.join(name);
        std::fs::write(&p, bytes).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))
    };
    if let Some(occ) = st.layer("occupancy") {
        write("occupancy.pgm", &files::occupancy_pgm(st, occ))?;
        write(
            "occupancy.yaml",
            files::occupancy_yaml(st, "occupancy.pgm").as_bytes(),
        )?;
    }
    for l in &st.layers {
        write(&format!("{}.npy", l.name), &files::npy(st, l))?;
        write(&format!("{}.png", l.name), &files::layer_png(st, l)?)?;
    }
    write("map.json", serde_json::to_string_pretty(json)?.as_bytes())?;
    Ok(())
}

/// Runs `hazardd map`.
/// With `[predict] enabled`, the final map's layers are predicted too and
/// exported beside it.
pub fn run(s: &Scenario, cfg: &Config, o: &EvalOptions, dir: &Path) -> anyhow::Result<MapOut> {
    let mut m = EvalMap::new(s, cfg.map.clone());
    let ev = eval_with_map(s, cfg, o, Some(&mut m))?;
    let t0 = Instant::now();
    m.map.stitched();
    let stitch_s = t0.elapsed().as_secs_f64();
    let mut st = m.map.stitched().cropped();
    let layers = st.layers.iter().map(|l| l.name.clone()).collect();
    let (mut predicted_layers, mut predicted, mut predict_ms) = (Vec::new(), Vec::new(), 0.0);
    if cfg.predict.enabled {
        let p = predict_map(&st, &cfg.predict);
        predicted = PredictedRegions::new(1.0).update(&p, &cfg.predict).to_vec();
        predict_ms = p.core_ms;
        predicted_layers = p.grid.layers.iter().map(|l| l.name.clone()).collect();
        st.layers.extend(p.grid.layers);
    }
    write_all(&map_json(&m.map, &st), &st, dir)?;
    Ok(MapOut {
        cells: st.width * st.height,
        submaps: m.map.submaps().len(),
        layers,
        predicted_layers,
        predict_ms,
        predicted,
        restitches: m.map.restitches(),
        core_ms: (m.insert_s + stitch_s) * 1e3,
        stitch_ms: stitch_s * 1e3,
        bytes: m.map.bytes(),
        // One per object, as the daemon raises them.
        hotspots: crate::pipeline::map::hotspots::objects(
            crate::pipeline::map::hotspots::HotspotRegions::new(0.5, 0.5).update(&st),
            crate::pipeline::map::hotspots::OBJECT_RADIUS_M,
        ),
        ate_rmse_m: ev.slam.as_ref().map(|s| s.ate_rmse_m),
        out: dir.to_path_buf(),
    })
}
