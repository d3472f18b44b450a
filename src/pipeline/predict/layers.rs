//! The prediction of a stitched map: each configured layer diffused to
//! its horizons on the map's grid, the occupancy layer as the boundary
//! map, as layers `LAYER.predicted_T1`, `LAYER.predicted_T2`, ... beside
//! the map's own; and the regions where a predicted value crosses its
//! layer's hazard threshold, one per connected region with an id that
//! persists from one prediction to the next.

use std::time::Instant;

use crate::pipeline::map::regions::{Labeler, match_ids};
use crate::pipeline::map::stitch::{Stitched, StitchedLayer};

use super::config::{LayerModel, PredictConfig};
use super::{Diffusion, Domain, predict};

/// The name of `layer`'s prediction at horizon `k` (1-based).
pub fn predicted_name(layer: &str, k: usize) -> String {
    format!("{layer}.predicted_T{k}")
}

/// Whether a layer name is a prediction's (not the map's own).
pub fn is_predicted(name: &str) -> bool {
    name.contains(".predicted_T")
}

/// The predicted layers of a map, on its grid.
#[derive(Debug, Clone, Default)]
pub struct PredictedMap {
    /// The map's cell side, lower-left corner and size, as [`Stitched`].
    pub grid: Stitched,
    /// Which horizon (s) and which model each of `grid.layers` is.
    pub horizons: Vec<(usize, f64)>,
    /// Milliseconds spent predicting.
    pub core_ms: f64,
    /// Explicit steps cut to the stability bound (layer names).
    pub substepped: Vec<String>,
}

/// Predicts every layer of `cfg` that `st` has (`st`'s own layers only;
/// those it lacks are skipped).
pub fn predict_map(st: &Stitched, cfg: &PredictConfig) -> PredictedMap {
    let t0 = Instant::now();
    let mut out = PredictedMap {
        grid: Stitched {
            cell_m: st.cell_m,
            origin: st.origin,
            width: st.width,
            height: st.height,
            observations: false,
            layers: Vec::new(),
        },
        ..PredictedMap::default()
    };
    let occupied: Option<Vec<bool>> = st.layer("occupancy").map(|o| {
        o.value
            .iter()
            .map(|p| !p.is_nan() && *p > cfg.occupied_above)
            .collect()
    });
    // One domain per boundary choice, built on first use.
    let mut domains: Vec<((bool, super::EndNode), Domain)> = Vec::new();
    for (m, model) in cfg.layers.iter().enumerate() {
        let Some(layer) = st.layer(&model.layer).filter(|l| !is_predicted(&l.name)) else {
            continue;
        };
        let key = (model.walls, model.end_node);
        let k = match domains.iter().position(|(k, _)| *k == key) {
            Some(k) => k,
            None => {
                let mask = if model.walls {
                    occupied.as_deref()
                } else {
                    None
                };
                domains.push((key, Domain::new(st.width, st.height, mask, model.end_node)));
                domains.len() - 1
            }
        };
        let dom = &domains[k].1;
        let phys = Diffusion {
            d_x: model.d_x_m2_s,
            d_y: model.d_y_m2_s,
            cell_m: st.cell_m,
        };
        let p = predict(
            dom,
            &phys,
            model.scheme,
            &layer.value,
            model.background,
            &model.horizons_s,
            model.dt_s,
        );
        if p.substepped && model.dt_s > 0.0 {
            out.substepped.push(model.layer.clone());
        }
        for (k, field) in p.fields.into_iter().enumerate() {
            out.grid.layers.push(StitchedLayer {
                name: predicted_name(&model.layer, k + 1),
                unit: layer.unit.clone(),
                value: field,
                count: Vec::new(),
                last_s: Vec::new(),
            });
            out.horizons.push((m, model.horizons_s[k]));
        }
    }
    out.core_ms = t0.elapsed().as_secs_f64() * 1e3;
    out
}

/// `layer` (on `from`'s grid) on `to`'s grid: the same cells where the
/// grids overlap, NaN elsewhere (the map grows and its corner moves
/// between predictions; a prediction is shown where it was made). Grids of
/// different cell sides give all NaN.
pub fn regrid(from: &Stitched, layer: &[f32], to: &Stitched) -> Vec<f32> {
    let mut out = vec![f32::NAN; to.width * to.height];
    if (from.cell_m - to.cell_m).abs() > 1e-9 || to.cell_m <= 0.0 {
        return out;
    }
    let dc = ((from.origin[0] - to.origin[0]) / to.cell_m).round() as i64;
    let dr = ((from.origin[1] - to.origin[1]) / to.cell_m).round() as i64;
    for r in 0..from.height {
        let rt = r as i64 + dr;
        if rt < 0 || rt as usize >= to.height {
            continue;
        }
        for c in 0..from.width {
            let ct = c as i64 + dc;
            if ct < 0 || ct as usize >= to.width {
                continue;
            }
            if let Some(v) = layer.get(r * from.width + c) {
                out[rt as usize * to.width + ct as usize] = *v;
            }
        }
    }
    out
}

/// One region where a prediction crosses its layer's threshold.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PredictedRegion {
    /// Stable across predictions while the region moves less than the
    /// match radius (per layer).
    pub id: u64,
    /// The map layer.
    pub layer: String,
    /// Its unit.
    pub unit: String,
    /// The earliest horizon it is past the threshold at, 1-based (T1,
    /// T2, ...).
    pub horizon: usize,
    /// The horizon, s.
    pub horizon_s: f64,
    /// The most hazardous predicted value in the region (the highest, or
    /// the lowest for a `hazard_below` layer).
    pub value: f32,
    /// The cells' centroid, map frame, metres.
    pub position: [f64; 2],
    /// Cells in the region.
    pub cells: usize,
    /// The same place past the threshold at later horizons.
    pub later: Vec<LaterHorizon>,
}

/// A region's value at a later horizon.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LaterHorizon {
    /// Which horizon, 1-based.
    pub horizon: usize,
    /// The horizon, s.
    pub horizon_s: f64,
    /// The most hazardous value there.
    pub value: f32,
}

/// The threshold regions of successive predictions, with their ids.
#[derive(Debug, Clone, Default)]
pub struct PredictedRegions {
    /// A region within this of an earlier one (same layer and horizon)
    /// keeps its id, metres.
    pub match_radius_m: f64,
    next_id: u64,
    regions: Vec<PredictedRegion>,
    labeler: Labeler,
}

impl PredictedRegions {
    /// No regions yet.
    pub fn new(match_radius_m: f64) -> PredictedRegions {
        PredictedRegions {
            match_radius_m,
            next_id: 1,
            ..PredictedRegions::default()
        }
    }

    /// The regions of the last update.
    pub fn regions(&self) -> &[PredictedRegion] {
        &self.regions
    }

    /// The regions of `p` (made with `cfg`), per layer largest first: a
    /// region is found at the earliest horizon it crosses the threshold,
    /// and the same place at a later horizon (within the match radius) is
    /// the same region, listed in its `later` (one place, one hazard, not
    /// one per horizon).
    pub fn update(&mut self, p: &PredictedMap, cfg: &PredictConfig) -> &[PredictedRegion] {
        let g = &p.grid;
        let mut all: Vec<PredictedRegion> = Vec::new();
        // Regions of the current layer: (index in `all` where it starts).
        let mut layer_start = 0;
        let mut current: Option<usize> = None;
        for (l, &(m, horizon_s)) in g.layers.iter().zip(&p.horizons) {
            let Some(model) = cfg.layers.get(m) else {
                continue;
            };
            if model.hazard_above.is_none() && model.hazard_below.is_none() {
                continue;
            }
            if current != Some(m) {
                self.assign_ids(&mut all[layer_start..]);
                layer_start = all.len();
                current = Some(m);
            }
            let horizon = model
                .horizons_s
                .iter()
                .position(|h| *h == horizon_s)
                .map_or(1, |k| k + 1);
            let mut found = Vec::new();
            self.labeler.each_region(
                g.width,
                g.height,
                |i| model.hazardous(l.value[i]),
                |cells| found.push(region(g, l, cells, model, (horizon, horizon_s))),
            );
            found.sort_by_key(|r| std::cmp::Reverse(r.cells));
            for f in found
                .into_iter()
                .filter(|f| f.cells >= cfg.min_region_cells)
            {
                let near = all[layer_start..].iter_mut().find(|r| {
                    r.horizon < horizon
                        && (r.position[0] - f.position[0]).hypot(r.position[1] - f.position[1])
                            <= self.match_radius_m
                });
                match near {
                    Some(r) => r.later.push(LaterHorizon {
                        horizon,
                        horizon_s,
                        value: f.value,
                    }),
                    None => all.push(f),
                }
            }
        }
        self.assign_ids(&mut all[layer_start..]);
        self.regions = all;
        &self.regions
    }

    /// Ids for one layer's new regions, from the last update's regions of
    /// that layer.
    fn assign_ids(&mut self, found: &mut [PredictedRegion]) {
        let Some(layer) = found.first().map(|r| r.layer.clone()) else {
            return;
        };
        let earlier: Vec<(u64, [f64; 2])> = self
            .regions
            .iter()
            .filter(|r| r.layer == layer)
            .map(|r| (r.id, r.position))
            .collect();
        let at: Vec<[f64; 2]> = found.iter().map(|r| r.position).collect();
        let ids = match_ids(&earlier, &at, self.match_radius_m, &mut self.next_id);
        for (r, id) in found.iter_mut().zip(ids) {
            r.id = id;
        }
    }
}

fn region(
    g: &Stitched,
    l: &StitchedLayer,
    cells: &[usize],
    model: &LayerModel,
    (horizon, horizon_s): (usize, f64),
) -> PredictedRegion {
    let value = &l.value;
    let (mut sx, mut sy) = (0.0f64, 0.0f64);
    let below = model.hazard_above.is_none();
    let mut worst = if below {
        f32::INFINITY
    } else {
        f32::NEG_INFINITY
    };
    for &i in cells {
        let (c, r) = (i % g.width, i / g.width);
        sx += g.origin[0] + (c as f64 + 0.5) * g.cell_m;
        sy += g.origin[1] + (r as f64 + 0.5) * g.cell_m;
        worst = if below {
            worst.min(value[i])
        } else {
            worst.max(value[i])
        };
    }
    let n = cells.len().max(1) as f64;
    PredictedRegion {
        id: 0,
        layer: model.layer.clone(),
        unit: l.unit.clone(),
        horizon,
        horizon_s,
        value: worst,
        position: [sx / n, sy / n],
        cells: cells.len(),
        later: Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::predict::config::LayerModel;

    fn layer(name: &str, value: Vec<f32>) -> StitchedLayer {
        StitchedLayer {
            name: name.into(),
            unit: "ppm".into(),
            value,
            count: Vec::new(),
            last_s: Vec::new(),
        }
    }

    /// A 40 × 20 map of 0.1 m cells: a wall down column 20 with no gap,
    /// 1000 ppm of acetone in the 2 × 2 cells at (10..12, 9..11), the
    /// rest of the left room observed clean, the right room unobserved.
    fn two_rooms() -> Stitched {
        let (w, h) = (40, 20);
        let mut occ = vec![0.0f32; w * h];
        let mut gas = vec![f32::NAN; w * h];
        for r in 0..h {
            occ[r * w + 20] = 1.0;
            for c in 0..20 {
                gas[r * w + c] = 0.0;
            }
        }
        for r in 9..11 {
            for c in 10..12 {
                gas[r * w + c] = 1000.0;
            }
        }
        Stitched {
            cell_m: 0.1,
            origin: [-1.0, 2.0],
            width: w,
            height: h,
            observations: false,
            layers: vec![layer("occupancy", occ), layer("acetone", gas)],
        }
    }

    fn config(above: f32) -> PredictConfig {
        PredictConfig {
            layers: vec![LayerModel {
                d_x_m2_s: 0.001,
                d_y_m2_s: 0.001,
                horizons_s: vec![1.0, 5.0],
                hazard_above: Some(above),
                ..PredictConfig::default().layers[2].clone()
            }],
            min_region_cells: 1,
            ..PredictConfig::default()
        }
    }

    #[test]
    fn each_horizon_is_a_named_layer_and_the_wall_holds() {
        let st = two_rooms();
        let p = predict_map(&st, &config(100.0));
        let names: Vec<&str> = p.grid.layers.iter().map(|l| l.name.as_str()).collect();
        assert_eq!(names, ["acetone.predicted_T1", "acetone.predicted_T2"]);
        assert_eq!(p.horizons, vec![(0, 1.0), (0, 5.0)]);
        let t2 = &p.grid.layers[1].value;
        // Mass stays in the left room (zero flux through the wall, none
        // across it), the wall holds nothing, the peak spreads.
        let w = st.width;
        let left: f64 = (0..st.height)
            .flat_map(|r| (0..20).map(move |c| r * w + c))
            .map(|i| f64::from(t2[i]))
            .sum();
        assert!((left - 4000.0).abs() < 0.01, "{left}");
        assert!((0..st.height).all(|r| t2[r * w + 20].is_nan()));
        assert!((0..st.height).all(|r| (21..w).all(|c| t2[r * w + c] == 0.0)));
        assert!(t2[9 * w + 10] < 1000.0 && t2[9 * w + 10] > 100.0);
    }

    #[test]
    fn a_region_per_threshold_crossing_with_a_stable_id() {
        let st = two_rooms();
        let cfg = config(100.0);
        let mut regions = PredictedRegions::new(1.0);
        let first = regions.update(&predict_map(&st, &cfg), &cfg).to_vec();
        // One place: one region, found at T1, still past at T2.
        assert_eq!(first.len(), 1, "{first:?}");
        let r1 = &first[0];
        assert_eq!(r1.horizon, 1);
        assert_eq!(r1.later.len(), 1, "{r1:?}");
        assert_eq!((r1.later[0].horizon, r1.later[0].horizon_s), (2, 5.0));
        assert!(r1.later[0].value < r1.value);
        assert_eq!((r1.layer.as_str(), r1.horizon_s), ("acetone", 1.0));
        assert!(r1.value > 100.0 && r1.value < 1000.0, "{r1:?}");
        // The release's centre, map frame: origin + 11 cells.
        assert!((r1.position[0] - 0.1).abs() < 1e-6 && (r1.position[1] - 3.0).abs() < 1e-6);
        // The same again: the same ids; a threshold nothing reaches: none.
        let again = regions.update(&predict_map(&st, &cfg), &cfg).to_vec();
        assert_eq!(
            first.iter().map(|r| r.id).collect::<Vec<_>>(),
            again.iter().map(|r| r.id).collect::<Vec<_>>()
        );
        let none = config(2000.0);
        assert!(regions.update(&predict_map(&st, &none), &none).is_empty());
        // Too small a region raises nothing.
        let big = PredictConfig {
            min_region_cells: st.width * st.height + 1,
            ..cfg.clone()
        };
        assert!(regions.update(&predict_map(&st, &big), &big).is_empty());
        // A layer the map lacks is skipped, not an error.
        let mut st2 = st.clone();
        st2.layers.truncate(1);
        assert!(predict_map(&st2, &cfg).grid.layers.is_empty());
    }

    #[test]
    fn below_thresholds_find_the_low_cells() {
        let mut st = two_rooms();
        st.layers[1].name = "smoke".into();
        for v in &mut st.layers[1].value {
            *v = if v.is_nan() {
                f32::NAN
            } else {
                1.0 - *v / 1000.0
            };
        }
        let mut cfg = config(0.0);
        cfg.layers[0].layer = "smoke".into();
        cfg.layers[0].hazard_above = None;
        cfg.layers[0].hazard_below = Some(0.9);
        cfg.layers[0].background = 1.0;
        let p = predict_map(&st, &cfg);
        let found = PredictedRegions::new(1.0).update(&p, &cfg).to_vec();
        assert!(!found.is_empty());
        assert!(found.iter().all(|r| r.value < 0.9), "{found:?}");
    }

    #[test]
    fn regrid_moves_cells_by_the_corner_offset() {
        let from = Stitched {
            cell_m: 0.1,
            origin: [0.0, 0.0],
            width: 2,
            height: 2,
            observations: false,
            layers: Vec::new(),
        };
        let to = Stitched {
            origin: [-0.1, 0.0],
            width: 3,
            height: 1,
            observations: false,
            ..from.clone()
        };
        let out = regrid(&from, &[1.0, 2.0, 3.0, 4.0], &to);
        assert!(out[0].is_nan());
        assert_eq!(&out[1..], &[1.0, 2.0]);
        let coarse = Stitched {
            cell_m: 0.2,
            ..to.clone()
        };
        assert!(regrid(&from, &[1.0; 4], &coarse).iter().all(|v| v.is_nan()));
    }

    #[test]
    fn the_shipped_table_is_valid_and_broken_values_name_their_key() {
        assert!(PredictConfig::default().problems().is_empty());
        let mut cfg = PredictConfig::default();
        cfg.layers[1].horizons_s = vec![30.0, 10.0];
        cfg.layers[2].d_x_m2_s = -1.0;
        cfg.layers[3].layer = "acetone".into();
        let keys: Vec<String> = cfg.problems().into_iter().map(|(k, _)| k).collect();
        assert_eq!(
            keys,
            [
                "predict.layers[1].horizons_s",
                "predict.layers[2].d_x_m2_s",
                "predict.layers[3].layer"
            ]
        );
    }
}
