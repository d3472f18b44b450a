//! `[slam]` and `[slam.local_search]`: the SLAM's tuning, with the range
//! every key must lie in.

use super::icp::IcpConfig;
use super::kalman::KalmanConfig;
use super::loop_closure::LoopClosureConfig;
use super::trim::TrimConfig;

/// `[slam.local_search]`: a branch-and-bound correlative search in a
/// small window around the prediction, whose best pose starts ICP.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LocalSearchConfig {
    /// Half the linear window, metres (0 and `window_deg` 0: off).
    pub window_m: f64,
    /// Half the angular window, degrees.
    pub window_deg: f64,
    /// Grid resolution, metres.
    pub resolution_m: f64,
    /// Branch-and-bound levels (2^levels cells should cover the window).
    pub levels: usize,
    /// Lowest mean score (0..1) for the search's pose to replace the
    /// prediction.
    pub min_score: f64,
    /// Points of the scan used (evenly decimated).
    pub max_points: usize,
    /// The angular step moves a point this far away by one cell, metres.
    pub step_range_m: f64,
    /// The search grid is rebuilt after this many insertions into its
    /// submap.
    pub rebuild_every: usize,
    /// Prior on the offset from the prediction: a candidate's score is
    /// multiplied by exp(−((Δt·`translation_cost_per_m`)² + (Δθ·
    /// `rotation_cost_per_rad`)²)), so a direction the scan leaves free
    /// keeps the prediction ([`loop_closure::Prior`]).
    pub translation_cost_per_m: f64,
    /// See `translation_cost_per_m`, per radian.
    pub rotation_cost_per_rad: f64,
}

impl Default for LocalSearchConfig {
    fn default() -> Self {
        LocalSearchConfig {
            window_m: 0.3,
            window_deg: 20.0,
            resolution_m: 0.05,
            levels: 4,
            min_score: 0.3,
            max_points: 150,
            step_range_m: 8.0,
            rebuild_every: 3,
            translation_cost_per_m: 1.0,
            rotation_cost_per_rad: 0.0,
        }
    }
}

/// `[slam]`
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SlamConfig {
    /// Run the SLAM (off: hazards are placed with the simulator's truth,
    /// and without a simulator have no map position).
    pub enabled: bool,
    /// The robot's pose when the SLAM starts, [x m, y m, yaw degrees]:
    /// the map frame's placement (the simulator uses the scenario's start
    /// pose instead).
    pub initial_pose: [f64; 3],
    /// Submap cell side, metres.
    pub cell_m: f64,
    /// Side of the buckets the matcher searches, metres (at least
    /// `icp.max_distance_m`).
    pub bucket_m: f64,
    /// Travel per submap, metres.
    pub submap_length_m: f64,
    /// Points nearer than this are dropped (the robot itself), metres.
    pub min_range_m: f64,
    /// Points farther than this are dropped, metres.
    pub max_range_m: f64,
    /// Fewer points than this: the scan is not matched, the prediction
    /// stands.
    pub min_points: usize,
    /// A match associating a smaller share of the scan is rejected.
    pub min_match_ratio: f64,
    /// A new graph node (and submap insertion) after this much travel,
    /// metres; a robot at rest adds nothing and does not drift.
    pub node_min_travel_m: f64,
    /// ... or this much turning, degrees.
    pub node_min_turn_deg: f64,
    /// Scan neighbours each side used for a point's normal.
    pub normal_half_window: usize,
    /// Stiffness of a scan-in-submap constraint: 1/σ² with σ in metres.
    pub constraint_trans_info: f64,
    /// ... and in radians.
    pub constraint_rot_info: f64,
    /// Stiffness of the constraint between consecutive nodes (their
    /// relative pose as estimated): 1/σ² with σ in metres.
    pub sequence_trans_info: f64,
    /// ... and in radians.
    pub sequence_rot_info: f64,
    /// After this many scans in a row whose match was rejected, scans are
    /// inserted at the predicted pose (the map must grow somewhere).
    pub max_unmatched_scans: usize,
    /// The correlative search before ICP.
    pub local_search: LocalSearchConfig,
    /// Registration.
    pub icp: IcpConfig,
    /// The filter.
    pub kalman: KalmanConfig,
    /// Loop closure and the graph.
    pub loop_closure: LoopClosureConfig,
    /// Trimming submaps newer ones cover (bounds a long mission's graph).
    pub trim: TrimConfig,
}

impl Default for SlamConfig {
    fn default() -> Self {
        SlamConfig {
            enabled: true,
            initial_pose: [0.0; 3],
            cell_m: 0.05,
            bucket_m: 0.5,
            submap_length_m: 10.0,
            min_range_m: 0.1,
            max_range_m: 30.0,
            min_points: 20,
            min_match_ratio: 0.3,
            node_min_travel_m: 0.1,
            node_min_turn_deg: 3.0,
            normal_half_window: 2,
            // σ 2 cm and 0.5° (1/σ², as config/default.toml prints them).
            constraint_trans_info: 2500.0,
            constraint_rot_info: 13131.225400046977,
            // σ 5 cm and 1°.
            sequence_trans_info: 399.99999999999994,
            sequence_rot_info: 3282.806350011744,
            max_unmatched_scans: 5,
            local_search: LocalSearchConfig::default(),
            icp: IcpConfig::default(),
            kalman: KalmanConfig::default(),
            loop_closure: LoopClosureConfig::default(),
            trim: TrimConfig::default(),
        }
    }
}

impl SlamConfig {
    /// The values a SLAM cannot run with, as (key, what is wrong).
    pub fn problems(&self) -> Vec<(&'static str, String)> {
        let mut out = Vec::new();
        let pos = [
            ("slam.cell_m", self.cell_m),
            ("slam.bucket_m", self.bucket_m),
            ("slam.submap_length_m", self.submap_length_m),
            ("slam.max_range_m", self.max_range_m),
            ("slam.icp.max_distance_m", self.icp.max_distance_m),
            ("slam.icp.min_distance_m", self.icp.min_distance_m),
            ("slam.icp.huber_m", self.icp.huber_m),
            ("slam.icp.lever_m", self.icp.lever_m),
            ("slam.constraint_trans_info", self.constraint_trans_info),
            ("slam.constraint_rot_info", self.constraint_rot_info),
            ("slam.sequence_trans_info", self.sequence_trans_info),
            ("slam.sequence_rot_info", self.sequence_rot_info),
            ("slam.kalman.gate_chi2", self.kalman.gate_chi2),
            (
                "slam.loop_closure.resolution_m",
                self.loop_closure.resolution_m,
            ),
            (
                "slam.loop_closure.huber_sigma",
                self.loop_closure.huber_sigma,
            ),
            ("slam.trim.cell_m", self.trim.cell_m),
        ];
        for (k, v) in pos {
            if !(v.is_finite() && v > 0.0) {
                out.push((k, format!("must be a positive number, not {v}")));
            }
        }
        let non_neg = [
            ("slam.min_range_m", self.min_range_m),
            ("slam.node_min_travel_m", self.node_min_travel_m),
            ("slam.node_min_turn_deg", self.node_min_turn_deg),
            (
                "slam.loop_closure.search_radius_m",
                self.loop_closure.search_radius_m,
            ),
            ("slam.loop_closure.window_m", self.loop_closure.window_m),
            ("slam.loop_closure.window_deg", self.loop_closure.window_deg),
            ("slam.loop_closure.confirm_m", self.loop_closure.confirm_m),
            (
                "slam.loop_closure.confirm_deg",
                self.loop_closure.confirm_deg,
            ),
            ("slam.kalman.odom_trans_per_m", self.kalman.odom_trans_per_m),
            ("slam.kalman.odom_rot_per_rad", self.kalman.odom_rot_per_rad),
            ("slam.kalman.odom_rot_per_m", self.kalman.odom_rot_per_m),
            (
                "slam.kalman.odom_trans_per_rad",
                self.kalman.odom_trans_per_rad,
            ),
            ("slam.kalman.odom_floor_m", self.kalman.odom_floor_m),
            ("slam.kalman.accel_mps2", self.kalman.accel_mps2),
            (
                "slam.kalman.angular_accel_radps2",
                self.kalman.angular_accel_radps2,
            ),
            (
                "slam.kalman.unmatched_velocity_decay_s",
                self.kalman.unmatched_velocity_decay_s,
            ),
            ("slam.icp.weight_lidar", self.icp.weight_lidar),
            ("slam.icp.weight_radar", self.icp.weight_radar),
            (
                "slam.local_search.translation_cost_per_m",
                self.local_search.translation_cost_per_m,
            ),
            (
                "slam.local_search.rotation_cost_per_rad",
                self.local_search.rotation_cost_per_rad,
            ),
        ];
        for (k, v) in non_neg {
            if !(v.is_finite() && v >= 0.0) {
                out.push((k, format!("must be a number at least 0, not {v}")));
            }
        }
        if self.bucket_m < self.icp.max_distance_m {
            out.push((
                "slam.bucket_m",
                format!(
                    "must be at least slam.icp.max_distance_m ({})",
                    self.icp.max_distance_m
                ),
            ));
        }
        if self.max_range_m <= self.min_range_m {
            out.push(("slam.max_range_m", "must be above slam.min_range_m".into()));
        }
        if !(0.0..=1.0).contains(&self.min_match_ratio) {
            out.push(("slam.min_match_ratio", "must be within 0..=1".into()));
        }
        if !(0.0..1.0).contains(&self.icp.degenerate_ratio) {
            out.push(("slam.icp.degenerate_ratio", "must be within 0..1".into()));
        }
        if !(0.0..=1.0).contains(&self.loop_closure.min_score) {
            out.push(("slam.loop_closure.min_score", "must be within 0..=1".into()));
        }
        if !(self.loop_closure.ambiguity_m >= 0.0 && self.loop_closure.ambiguity_m.is_finite()) {
            out.push((
                "slam.loop_closure.ambiguity_m",
                "must be zero (off) or positive".into(),
            ));
        }
        if !(0.0..=1.0).contains(&self.loop_closure.ambiguity_ratio) {
            out.push((
                "slam.loop_closure.ambiguity_ratio",
                "must be within 0..=1".into(),
            ));
        }
        if !(0.0..=1.0).contains(&self.loop_closure.min_icp_ratio) {
            out.push((
                "slam.loop_closure.min_icp_ratio",
                "must be within 0..=1".into(),
            ));
        }
        if self.loop_closure.levels > 12 {
            out.push(("slam.loop_closure.levels", "must be at most 12".into()));
        }
        if self.icp.iterations == 0 || self.icp.iterations > 1000 {
            out.push(("slam.icp.iterations", "must be within 1..=1000".into()));
        }
        if !(self.trim.covered_ratio > 0.0 && self.trim.covered_ratio <= 1.0) {
            out.push(("slam.trim.covered_ratio", "must be within (0, 1]".into()));
        }
        if self.cell_m < 0.005 {
            out.push(("slam.cell_m", "must be at least 0.005".into()));
        }
        out
    }

    /// [`SlamConfig::problems`] as one error.
    pub fn validate(&self) -> Result<(), String> {
        let p = self.problems();
        if p.is_empty() {
            return Ok(());
        }
        Err(p
            .iter()
            .map(|(k, m)| format!("{k} {m}"))
            .collect::<Vec<_>>()
            .join("; "))
    }
}
