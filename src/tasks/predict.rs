//! The prediction task: every `[predict] period_ms`, the latest stitched
//! map's layers diffused to their horizons
//! ([`crate::pipeline::predict::layers`]); the result goes to the hub,
//! where the map task adds it to the snapshots the feed serves and
//! `hazardctl map` exports (`LAYER.predicted_T1`, ...), and each region
//! where a prediction crosses its layer's threshold is a `predicted`
//! warning, repeated every second so that the tracker keeps it between
//! predictions.

use std::sync::Arc;
use std::time::Duration;

use crate::hazard::{Detection, HazardKind, Level};
use crate::health::State;
use crate::hub::blocking;
use crate::pipeline::map::stitch::Stitched;
use crate::pipeline::predict::config::PredictConfig;
use crate::pipeline::predict::layers::{
    PredictedMap, PredictedRegion, PredictedRegions, predict_map,
};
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

/// The prediction's state between runs; `hazardd replay` keeps one too,
/// stepped on the recording's clock (so nothing here reads the
/// machine's).
pub(crate) struct PredictState {
    regions: PredictedRegions,
    /// The map version and the table the current prediction was made of.
    made_of: Option<(u64, PredictConfig)>,
    last_run_ns: Option<i64>,
}

impl PredictState {
    /// No prediction yet.
    pub(crate) fn new() -> PredictState {
        PredictState {
            regions: PredictedRegions::new(REGION_MATCH_M),
            made_of: None,
            last_run_ns: None,
        }
    }

    /// Predicts `map` (the map's version `version`) at `now_ns` if
    /// `period_ms` has passed since the last prediction and the map or
    /// the table changed since; the regions follow the new prediction.
    pub(crate) fn step_at(
        &mut self,
        now_ns: i64,
        version: u64,
        map: &Stitched,
        cfg: &PredictConfig,
    ) -> Option<PredictedMap> {
        let period_ns = i64::try_from(cfg.period_ms)
            .unwrap_or(i64::MAX / 1_000_000)
            .saturating_mul(1_000_000);
        let due = self
            .last_run_ns
            .is_none_or(|t| now_ns.saturating_sub(t) >= period_ns);
        let changed = self
            .made_of
            .as_ref()
            .is_none_or(|(v, c)| *v != version || c != cfg);
        if !(due && changed) {
            return None;
        }
        self.last_run_ns = Some(now_ns);
        self.made_of = Some((version, cfg.clone()));
        // The map may also carry the previous prediction's layers;
        // predict_map reads the map's own by name.
        let p = predict_map(map, cfg);
        self.regions.update(&p, cfg);
        Some(p)
    }

    /// The regions past a threshold, one `predicted` warning each.
    pub(crate) fn detections(&self) -> impl Iterator<Item = Detection> + '_ {
        self.regions.regions().iter().map(region_detection)
    }
}

/// The supervised prediction task.
pub async fn run(ctx: TaskCtx) -> anyhow::Result<()> {
    let on = |c: &crate::config::Config| c.predict.enabled && c.map.enabled;
    let mut state = PredictState::new();
    loop {
        if !on(&ctx.config()) && state.made_of.is_some() {
            // Switched off: no stale prediction stays on the map.
            ctx.hub.prediction.send_replace(None);
            state = PredictState::new();
        }
        if !ctx.wait_enabled(on).await {
            return Ok(());
        }
        let cfg = ctx.config();
        ctx.health.beat();
        let snap = ctx.hub.map.borrow().clone();
        match snap {
            None => ctx.health.set(State::Ok, "waiting for the first map"),
            Some(snap) => {
                let now = vlp16::source::now_ns();
                let made = blocking(|| {
                    state
                        .step_at(now, snap.restitches, &snap.stitched, &cfg.predict)
                        .map(|p| (p, state.regions.regions().len()))
                });
                if let Some((p, found)) = made {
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
            }
        }
        for d in state.detections() {
            ctx.hub.detect(d);
        }
        if !ctx.sleep(Duration::from_secs(1)).await {
            return Ok(());
        }
    }
}
