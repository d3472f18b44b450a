//! `[predict]`: which map layers the daemon predicts, with what
//! diffusion coefficients, at which horizons, and where a prediction
//! becomes a `predicted` hazard.

use super::{EndNode, Scheme};

/// `[predict]`
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PredictConfig {
    /// Run the prediction task (it needs `[map] enabled`).
    pub enabled: bool,
    /// Predict the latest stitched map this often, ms.
    pub period_ms: u64,
    /// A cell whose occupancy probability is above this is an obstacle
    /// (the boundary map), as map_server's occupied_thresh.
    pub occupied_above: f32,
    /// A region past a threshold smaller than this many cells raises no
    /// hazard (a cell or two at a wall's edge is the layer's noise, not a
    /// place to send anyone).
    pub min_region_cells: usize,
    /// The layers predicted, each with its model.
    pub layers: Vec<LayerModel>,
}

/// One layer's model (`[[predict.layers]]`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LayerModel {
    /// The map layer (`temperature`, `smoke`, a gas species).
    pub layer: String,
    /// Diffusion coefficient along x, m²/s.
    pub d_x_m2_s: f64,
    /// Along y, m²/s.
    pub d_y_m2_s: f64,
    /// The horizons t1, t2, ..., s, ascending (the deliverable's Fig. 7).
    pub horizons_s: Vec<f64>,
    /// `ftcs` (the deliverable's, sub-stepped) or `implicit` (ADI).
    pub scheme: Scheme,
    /// The step, s (0: FTCS's stability bound, a tenth of t1 implicit).
    pub dt_s: f64,
    /// `flux` (zero flux, conserving) or `deliverable` end nodes.
    pub end_node: EndNode,
    /// Occupied cells bound the layer (hold nothing); off, it diffuses
    /// over every cell.
    pub walls: bool,
    /// What unobserved cells start at, in the layer's unit.
    pub background: f32,
    /// A predicted value above this raises a `predicted` hazard.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hazard_above: Option<f32>,
    /// A predicted value below this raises one (the smoke layer's LRR).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hazard_below: Option<f32>,
}

impl LayerModel {
    fn new(layer: &str, background: f32) -> LayerModel {
        LayerModel {
            layer: layer.into(),
            d_x_m2_s: 0.05,
            d_y_m2_s: 0.05,
            horizons_s: vec![10.0, 30.0, 60.0],
            scheme: Scheme::Implicit,
            dt_s: 5.0,
            end_node: EndNode::Flux,
            walls: true,
            background,
            hazard_above: None,
            hazard_below: None,
        }
    }

    /// Whether `v` is past the layer's hazard threshold.
    pub fn hazardous(&self, v: f32) -> bool {
        self.hazard_above.is_some_and(|t| v > t) || self.hazard_below.is_some_and(|t| v < t)
    }
}

impl Default for PredictConfig {
    fn default() -> Self {
        PredictConfig {
            enabled: true,
            period_ms: 5000,
            occupied_above: 0.65,
            min_region_cells: 9,
            layers: vec![
                // The temperature layer holds the obstacles' surface
                // temperature (the tempered obstacle scan), which lives
                // on occupied cells: bounded by them it would have
                // nothing to diffuse, so it spreads over every cell (the
                // heat a hot surface gives the air around it).
                LayerModel {
                    walls: false,
                    hazard_above: Some(60.0),
                    ..LayerModel::new("temperature", 20.0)
                },
                LayerModel {
                    hazard_below: Some(0.5),
                    ..LayerModel::new("smoke", 1.0)
                },
                LayerModel {
                    hazard_above: Some(750.0),
                    ..LayerModel::new("acetone", 0.0)
                },
                LayerModel {
                    hazard_above: Some(400.0),
                    ..LayerModel::new("propanol", 0.0)
                },
            ],
        }
    }
}

impl PredictConfig {
    /// What is wrong with it: (key, message) per problem.
    pub fn problems(&self) -> Vec<(String, String)> {
        let mut out = Vec::new();
        if self.period_ms < 100 {
            out.push(("predict.period_ms".into(), "must be at least 100".into()));
        }
        if !(0.0..=1.0).contains(&self.occupied_above) {
            out.push((
                "predict.occupied_above".into(),
                "must be within 0..=1".into(),
            ));
        }
        for (k, l) in self.layers.iter().enumerate() {
            let key = |name: &str| format!("predict.layers[{k}].{name}");
            for (name, d) in [("d_x_m2_s", l.d_x_m2_s), ("d_y_m2_s", l.d_y_m2_s)] {
                if !(d.is_finite() && d >= 0.0) {
                    out.push((key(name), format!("must be non-negative, not {d}")));
                }
            }
            if l.horizons_s.is_empty()
                || l.horizons_s.iter().any(|h| !(h.is_finite() && *h > 0.0))
                || l.horizons_s.windows(2).any(|w| w[1] < w[0])
            {
                out.push((
                    key("horizons_s"),
                    "must be positive and ascending, e.g. [10.0, 30.0, 60.0]".into(),
                ));
            }
            if !(l.dt_s.is_finite() && l.dt_s >= 0.0) {
                out.push((key("dt_s"), "must be non-negative".into()));
            }
            if !l.background.is_finite() {
                out.push((key("background"), "must be a number".into()));
            }
            if self.layers[..k].iter().any(|o| o.layer == l.layer) {
                out.push((key("layer"), format!("{} is predicted twice", l.layer)));
            }
        }
        out
    }
}
