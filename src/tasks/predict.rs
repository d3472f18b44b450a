//! The prediction task: every `[predict] period_ms`, the latest stitched
//! map's layers diffused to their horizons
//! ([`crate::pipeline::predict::layers`]); the result goes to the hub,
//! where the map task adds it to the snapshots the feed serves and
//! `hazardctl map` exports (`LAYER.predicted_T1`, ...), and each region
//! where a prediction crosses its layer's threshold is a `predicted`
//! warning, repeated every second so that the tracker keeps it between
//! predictions.

use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::hazard::{Detection, HazardKind, Level};
use crate::health::State;
use crate::hub::blocking;
use crate::pipeline::predict::layers::{PredictedRegion, PredictedRegions, predict_map};
use crate::supervisor::TaskCtx;

/// A region within this of the last prediction's keeps its id, metres.
const REGION_MATCH_M: f64 = 1.0;

/// The `predicted` hazard of one region: at the earliest horizon it is
/// past its threshold, the later ones in `later`.
pub fn region_detection(r: &PredictedRegion) -> Detection {
    let value = (f64::from(r.value) * 100.0).round() / 100.0;
    let later: Vec<serde_json::Value> = r
        .later
        .iter()
        .map(|h| {
            serde_json::json!({
                "horizon": format!("T{}", h.horizon),
                "horizon_s": h.horizon_s,
                "predicted_value": (f64::from(h.value) * 100.0).round() / 100.0,
            })
        })
        .collect();
    Detection::new(HazardKind::Predicted, r.layer.clone(), Level::Warning)
        .with_source("map")
        .with_source("predict")
        .with_value(value, &r.unit)
        .with_detail("layer", r.layer.clone())
        .with_detail("horizon", format!("T{}", r.horizon))
        .with_detail("horizon_s", r.horizon_s)
        .with_detail("predicted_value", value)
        .with_detail("cells", r.cells as u64)
        .with_detail("region", r.id)
        .with_detail("later", later)
        .with_detail("frame", "map")
        .at(Some([r.position[0], r.position[1], 0.0]))
}

/// The supervised prediction task.
pub async fn run(ctx: TaskCtx) -> anyhow::Result<()> {
    let on = |c: &crate::config::Config| c.predict.enabled && c.map.enabled;
    let mut regions = PredictedRegions::new(REGION_MATCH_M);
    // The map version and the table the current prediction was made of.
    let mut made_of: Option<(u64, crate::pipeline::predict::config::PredictConfig)> = None;
    let mut last_run: Option<Instant> = None;
    loop {
        if !on(&ctx.config()) && made_of.take().is_some() {
            // Switched off: no stale prediction stays on the map.
            ctx.hub.prediction.send_replace(None);
            regions = PredictedRegions::new(REGION_MATCH_M);
        }
        if !ctx.wait_enabled(on).await {
            return Ok(());
        }
        let cfg = ctx.config();
        ctx.health.beat();
        let due =
            last_run.is_none_or(|t| t.elapsed() >= Duration::from_millis(cfg.predict.period_ms));
        let snap = ctx.hub.map.borrow().clone();
        match snap {
            None => ctx.health.set(State::Ok, "waiting for the first map"),
            Some(snap)
                if due
                    && made_of
                        .as_ref()
                        .is_none_or(|(v, c)| *v != snap.restitches || *c != cfg.predict) =>
            {
                last_run = Some(Instant::now());
                made_of = Some((snap.restitches, cfg.predict.clone()));
                let pcfg = &cfg.predict;
                // The snapshot also carries the previous prediction's
                // layers; predict_map reads the map's own by name.
                let (p, found) = blocking(|| {
                    let p = predict_map(&snap.stitched, pcfg);
                    let found = regions.update(&p, pcfg).len();
                    (p, found)
                });
                let mut msg = format!(
                    "{} predicted layer(s) on {}×{} cells in {:.0} ms; {found} region(s) past a threshold; map version {}",
                    p.grid.layers.len(),
                    snap.stitched.width,
                    snap.stitched.height,
                    p.core_ms,
                    snap.restitches
                );
                if !p.substepped.is_empty() {
                    msg.push_str(&format!(
                        "; dt_s above the stability bound, sub-stepped: {}",
                        p.substepped.join(", ")
                    ));
                }
                ctx.hub.prediction.send_replace(Some(Arc::new(p)));
                ctx.health.data(1);
                ctx.health.set(State::Ok, msg);
            }
            Some(_) => {}
        }
        for r in regions.regions() {
            ctx.hub.detect(region_detection(r));
        }
        if !ctx.sleep(Duration::from_secs(1)).await {
            return Ok(());
        }
    }
}
