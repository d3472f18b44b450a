//! 2D SLAM on the fused scan (paper section II-A and its reference [18]),
//! with the submap graph the deliverable's hazard map is stitched from
//! (section 3.2).
//!
//! Front end, as in the paper: each scan is registered against the current
//! submap by ICP ([`icp`]), and the result is the measurement of a Kalman
//! filter predicted from odometry or at constant velocity ([`kalman`]).
//! Back end, beyond the paper: the submaps ([`submap`]), every
//! `submap_length_m` of travel, and the scan poses are nodes of a pose
//! graph ([`graph`]); scans are matched against older submaps near the
//! estimate ([`loop_closure`]) and the graph, when it gains a loop, is
//! optimized; the submaps move with it and the filter's estimate is
//! corrected.
//!
//! Two submaps are active at a time, as in Cartographer: a scan is
//! matched against the older (the one with more of the surroundings in it)
//! and inserted into both; when the older reaches `submap_length_m` it is
//! finished and a new one starts, so the matching target never starts
//! empty.
//!
//! [`Slam::step`] is pure and allocates nothing per point once its buffers
//! have grown, except where the graph and the submaps grow.

mod config;
pub mod graph;
pub mod icp;
pub mod kalman;
pub mod loop_closure;
pub mod submap;
pub mod trim;

use nalgebra::Matrix3;

use crate::pose::Pose;

use self::graph::{Edge, PoseGraph};
use self::icp::{PreparedScan, register, remap_degenerate};
use self::kalman::Kalman;
use self::loop_closure::{LoopClosureConfig, Prior, SearchGrid, SearchScratch, consistent};
use self::submap::Submap;
use self::trim::Coverage;

pub use self::config::{LocalSearchConfig, SlamConfig};

/// The fusion case of a scan point ([`crate::pipeline::fusion::Origin`]),
/// as far as the SLAM tells them apart.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PointKind {
    /// A LiDAR point.
    #[default]
    Lidar,
    /// A radar point (Type II in the SLAM scan).
    Radar,
    /// A LiDAR point the radar confirmed.
    Fused,
}

/// One point of the SLAM scan, in the robot's (sensor's) frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ScanPoint {
    /// Metres.
    pub x: f32,
    /// Metres.
    pub y: f32,
    /// Its fusion case.
    pub kind: PointKind,
}

/// Counters and the last match, for health.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct SlamStats {
    /// Scans stepped.
    pub scans: u64,
    /// Scans whose match was taken.
    pub matched: u64,
    /// Matches rejected (too few points associated, or the innovation out
    /// of the gate).
    pub rejected_matches: u64,
    /// ... of which the innovation was out of the filter's gate.
    pub rejected_gate: u64,
    /// ... of which too small a share of the scan associated.
    pub rejected_ratio: u64,
    /// Loop-closure constraints added.
    pub loop_closures: u64,
    /// Loop closures dropped as outliers after an optimization.
    pub loop_closures_dropped: u64,
    /// Loop-closure candidates held for confirmation (and replaced when
    /// the next one disagreed).
    pub loop_candidates_unconfirmed: u64,
    /// Loop-closure matches rejected as ambiguous: another place, nearer
    /// the graph's estimate, fit almost as well.
    pub loop_candidates_ambiguous: u64,
    /// Graph optimizations run.
    pub optimizations: u64,
    /// Submaps now (trimming removes some).
    pub submaps: usize,
    /// Graph nodes now (trimming removes some).
    pub nodes: usize,
    /// Submaps trimmed because newer ones cover them.
    pub submaps_trimmed: u64,
    /// Graph nodes removed with them.
    pub nodes_trimmed: u64,
    /// Share of the last scan associated (the match quality), 0..1.
    pub match_ratio: f64,
    /// RMS residual of the last match, metres.
    pub match_rms_m: f64,
}

/// What one step leaves for the caller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlamOutput {
    /// The robot's pose in the map frame.
    pub pose: Pose,
    /// This step's match was taken.
    pub matched: bool,
    /// The graph was optimized in this step (submap poses changed).
    pub graph_changed: bool,
}

/// Where a scan sits in the graph: relative to the node before it, or,
/// once that node was trimmed, where the graph last had it (map frame).
#[derive(Debug, Clone, Copy)]
struct ScanRecord {
    t_s: f64,
    node: Option<usize>,
    rel: Pose,
}

/// The SLAM.
#[derive(Debug)]
pub struct Slam {
    cfg: SlamConfig,
    kf: Kalman,
    submaps: Vec<Submap>,
    /// Graph node of each submap.
    submap_node: Vec<usize>,
    /// The node of each submap's latest loop closure.
    last_loop: Vec<Option<usize>>,
    /// Each submap's unconfirmed loop-closure candidate: (node, the node's
    /// pose in the submap's frame as matched).
    candidate: Vec<Option<(usize, Pose)>>,
    /// Loop-closure candidates of a search: (distance, submap).
    near: Vec<(f64, usize)>,
    /// Indices of the active submaps, oldest first.
    active: Vec<usize>,
    graph: PoseGraph,
    /// Node of each scan node: (graph node, the submaps it was inserted into).
    last_node: Option<usize>,
    last_node_pose: Pose,
    scans: Vec<ScanRecord>,
    last_t: Option<f64>,
    last_odom: Option<Pose>,
    /// This step's prediction came from odometry.
    odometry_predicted: bool,
    filtered: Vec<ScanPoint>,
    prepared: PreparedScan,
    decimated: Vec<[f64; 2]>,
    grids: Vec<(usize, SearchGrid)>,
    scratch: SearchScratch,
    loops_pending: usize,
    scans_since_search: usize,
    unmatched: usize,
    local_grid: Option<(usize, SearchGrid)>,
    stats: SlamStats,
    graph_version: u64,
    next_submap_id: u64,
    coverage: Coverage,
    trim_marks: Vec<bool>,
}

impl Slam {
    /// A SLAM whose map frame is the robot's first pose, `start`.
    pub fn new(cfg: SlamConfig, start: Pose) -> Slam {
        Slam {
            cfg,
            kf: Kalman::new(start),
            submaps: Vec::new(),
            submap_node: Vec::new(),
            last_loop: Vec::new(),
            candidate: Vec::new(),
            near: Vec::new(),
            active: Vec::new(),
            graph: PoseGraph::new(cfg.loop_closure.huber_sigma),
            last_node: None,
            last_node_pose: start,
            scans: Vec::new(),
            last_t: None,
            last_odom: None,
            odometry_predicted: false,
            filtered: Vec::new(),
            prepared: PreparedScan::default(),
            decimated: Vec::new(),
            grids: Vec::new(),
            scratch: SearchScratch::default(),
            loops_pending: 0,
            scans_since_search: 0,
            unmatched: 0,
            local_grid: None,
            stats: SlamStats::default(),
            graph_version: 0,
            next_submap_id: 0,
            coverage: Coverage::default(),
            trim_marks: Vec::new(),
        }
    }

    /// The settings.
    pub fn config(&self) -> &SlamConfig {
        &self.cfg
    }

    /// Replaces the settings that can change while running (the matcher,
    /// the filter, loop closure); the grid geometry stays.
    pub fn set_config(&mut self, cfg: SlamConfig) {
        let (cell, bucket) = (self.cfg.cell_m, self.cfg.bucket_m);
        self.cfg = SlamConfig {
            cell_m: cell,
            bucket_m: bucket,
            ..cfg
        };
        self.graph.huber = self.cfg.loop_closure.huber_sigma;
    }

    /// Counters.
    pub fn stats(&self) -> SlamStats {
        self.stats
    }

    /// The submaps, their poses current with the graph.
    pub fn submaps(&self) -> &[Submap] {
        &self.submaps
    }

    /// Bumped whenever an optimization moved the submaps.
    pub fn graph_version(&self) -> u64 {
        self.graph_version
    }

    /// Bytes held by the submaps, the graph, the trajectory and the
    /// search grids: what grows over a mission.
    pub fn bytes(&self) -> usize {
        use std::mem::size_of;
        self.submaps.iter().map(Submap::bytes).sum::<usize>()
            + self.graph.bytes()
            + self.scans.capacity() * size_of::<ScanRecord>()
            + self.grids.iter().map(|(_, g)| g.bytes()).sum::<usize>()
            + self.local_grid.as_ref().map_or(0, |(_, g)| g.bytes())
    }

    /// The current estimate.
    pub fn pose(&self) -> Pose {
        self.kf.pose()
    }

    /// The pose of every scan stepped so far, with its time, as the graph
    /// has it now.
    pub fn trajectory(&self) -> impl Iterator<Item = (f64, Pose)> + '_ {
        self.scans.iter().map(|s| match s.node {
            Some(n) => (s.t_s, self.graph.nodes[n].compose(&s.rel)),
            None => (s.t_s, s.rel),
        })
    }

    /// Optimizes the graph with everything it has (at the end of a log).
    pub fn finish(&mut self) {
        if self.cfg.loop_closure.enabled && self.stats.loop_closures > 0 {
            self.optimize();
        }
    }

    /// One scan at time `t_s` (seconds, any monotonic base), its points in
    /// the robot's frame in beam order, and the odometry pose at that time
    /// (any fixed frame) if there is odometry.
    pub fn step(&mut self, t_s: f64, scan: &[ScanPoint], odometry: Option<&Pose>) -> SlamOutput {
        self.stats.scans += 1;
        let (rmin, rmax) = (self.cfg.min_range_m as f32, self.cfg.max_range_m as f32);
        self.filtered.clear();
        self.filtered.extend(scan.iter().copied().filter(|p| {
            let r2 = p.x * p.x + p.y * p.y;
            r2.is_finite() && r2 >= rmin * rmin && r2 <= rmax * rmax
        }));
        // Prediction.
        self.odometry_predicted = false;
        let dt = self.last_t.map(|t0| (t_s - t0).max(0.0));
        if let Some(dt) = dt {
            match (odometry, self.last_odom) {
                (Some(now), Some(then)) => {
                    let delta = now.relative_to(&then);
                    self.kf.predict_odometry(dt, &delta, &self.cfg.kalman);
                    self.odometry_predicted = true;
                }
                _ => self.kf.predict_constant_velocity(dt, &self.cfg.kalman),
            }
        }
        self.last_t = Some(t_s);
        if let Some(o) = odometry {
            self.last_odom = Some(*o);
        }
        // Measurement.
        let mut matched = false;
        if self.submaps.is_empty() {
            matched = true;
        } else if self.filtered.len() >= self.cfg.min_points {
            self.prepared
                .prepare(&self.filtered, self.cfg.normal_half_window);
            matched = self.measure();
        } else {
            self.stats.rejected_matches += 1;
        }
        if matched {
            self.stats.matched += 1;
        }
        if matched {
            self.unmatched = 0;
        } else {
            self.unmatched += 1;
            // Nothing confirmed the constant-velocity prediction: the
            // velocity relaxes towards rest ([`Kalman::decay_velocity`]).
            let tau = self.cfg.kalman.unmatched_velocity_decay_s;
            if let (false, Some(dt), true) = (self.odometry_predicted, dt, tau > 0.0) {
                self.kf.decay_velocity((-dt / tau).exp());
            }
        }
        let pose = self.kf.pose();
        // A rejected scan is not inserted (it would smear the submap),
        // unless the robot has gone on unmatched for so long that the map
        // must grow from the prediction.
        let insert = matched || self.unmatched > self.cfg.max_unmatched_scans;
        let added = self.maybe_add_node(t_s, pose, insert);
        let mut graph_changed = false;
        if self.cfg.loop_closure.enabled && added {
            self.scans_since_search += 1;
            if self.scans_since_search >= self.cfg.loop_closure.every_n_scans.max(1) {
                self.scans_since_search = 0;
                self.search_loops();
            }
            if self.loops_pending >= self.cfg.loop_closure.optimize_every.max(1) {
                self.optimize();
                graph_changed = true;
            }
        }
        SlamOutput {
            pose: self.kf.pose(),
            matched,
            graph_changed,
        }
    }

    /// Registers the prepared scan against the matching target and feeds
    /// the filter; true if the match was taken.
    fn measure(&mut self) -> bool {
        let target = self.active[0];
        let mut initial = self.kf.pose();
        let ls = self.cfg.local_search;
        if ls.window_m > 0.0 || ls.window_deg > 0.0 {
            // A correlative search around the prediction first (as
            // Cartographer's real-time matcher): ICP alone falls into the
            // nearest minimum when the prediction is off by more than its
            // association radius (a fast turn without odometry).
            let sm = &self.submaps[target];
            // Rebuilt when the target changes and every few insertions: the
            // newest scans add little to what a search needs.
            if self.local_grid.as_ref().is_none_or(|(k, g)| {
                *k != target || sm.version >= g.version + ls.rebuild_every.max(1) as u64
            }) {
                self.local_grid = Some((target, SearchGrid::build(sm, ls.resolution_m, ls.levels)));
            }
            decimate(&self.filtered, ls.max_points, &mut self.decimated);
            let window = LoopClosureConfig {
                window_m: ls.window_m,
                window_deg: ls.window_deg,
                min_score: ls.min_score,
                step_range_m: ls.step_range_m,
                // The prior already prefers the prediction among near-ties.
                ambiguity_m: 0.0,
                ..self.cfg.loop_closure
            };
            if let Some((_, g)) = &self.local_grid {
                let local = initial.relative_to(&sm.pose);
                if let Some((found, _)) = g.search(
                    &self.decimated,
                    &local,
                    &window,
                    Prior {
                        per_m: ls.translation_cost_per_m,
                        per_rad: ls.rotation_cost_per_rad,
                    },
                    &mut self.scratch,
                ) {
                    initial = sm.pose.compose(&found);
                }
            }
        }
        let Some(m) = register(
            &self.prepared,
            &self.submaps[target],
            &initial,
            &self.cfg.icp,
        ) else {
            self.stats.match_ratio = 0.0;
            self.stats.rejected_matches += 1;
            self.stats.rejected_ratio += 1;
            return false;
        };
        self.stats.match_ratio = m.ratio;
        self.stats.match_rms_m = m.rms_m;
        if m.ratio < self.cfg.min_match_ratio {
            self.stats.rejected_matches += 1;
            self.stats.rejected_ratio += 1;
            return false;
        }
        // Only odometry knows the motion along a direction the scan leaves
        // free; a constant-velocity guess does not (FR079 without odometry
        // drifts 4.6 m with the remapping, 0.04 m without).
        let z = if self.odometry_predicted {
            remap_degenerate(&m, &self.kf.pose(), &self.cfg.icp)
        } else {
            m.pose
        };
        let r = Matrix3::from_fn(|i, j| m.covariance[i][j]);
        match self.kf.update(&z, &r, &self.cfg.kalman) {
            Ok(_) => true,
            Err(_) => {
                self.stats.rejected_matches += 1;
                self.stats.rejected_gate += 1;
                false
            }
        }
    }

    /// Adds a graph node for this scan and inserts it, unless the robot
    /// has not moved enough since the last node; true if it did.
    fn maybe_add_node(&mut self, t_s: f64, pose: Pose, insert: bool) -> bool {
        let rel = pose.relative_to(&self.last_node_pose);
        let travel = (rel.x * rel.x + rel.y * rel.y).sqrt();
        let first = self.last_node.is_none();
        let too_little = travel < self.cfg.node_min_travel_m
            && rel.yaw.abs() < self.cfg.node_min_turn_deg.to_radians();
        let skip = !insert || too_little || self.filtered.len() < self.cfg.min_points;
        if !first && skip {
            // Recorded relative to the last node: it moves with the graph.
            if let Some(n) = self.last_node {
                self.scans.push(ScanRecord {
                    t_s,
                    node: Some(n),
                    rel: pose.relative_to(&self.graph.nodes[n]),
                });
            }
            return false;
        }
        // Submap bookkeeping before inserting.
        if self.submaps.is_empty() {
            self.start_submap(pose);
        }
        for &a in &self.active {
            self.submaps[a].travelled_m += travel;
        }
        if let Some(&newest) = self.active.last()
            && self.submaps[newest].travelled_m >= self.cfg.submap_length_m / 2.0
            && self.active.len() < 2
        {
            self.start_submap(pose);
        }
        let node = self.graph.add_node(pose);
        self.stats.nodes = self.graph.nodes.len();
        if let Some(prev) = self.last_node {
            let z = pose.relative_to(&self.graph.nodes[prev]);
            self.graph.add_edge(Edge {
                i: prev,
                j: node,
                z,
                info: diag_info(self.cfg.sequence_trans_info, self.cfg.sequence_rot_info),
                robust: false,
            });
        }
        let mut finished = false;
        for &a in &self.active {
            let sm = &mut self.submaps[a];
            sm.insert(&pose, &self.filtered);
            sm.index();
            self.graph.add_edge(Edge {
                i: self.submap_node[a],
                j: node,
                z: pose.relative_to(&sm.pose),
                info: diag_info(self.cfg.constraint_trans_info, self.cfg.constraint_rot_info),
                robust: false,
            });
        }
        if let Some(&oldest) = self.active.first()
            && self.submaps[oldest].travelled_m >= self.cfg.submap_length_m
        {
            self.submaps[oldest].finished = true;
            finished = true;
            self.active.remove(0);
            if self.active.is_empty() {
                self.start_submap(pose);
            }
        }
        self.last_node = Some(node);
        self.last_node_pose = pose;
        self.scans.push(ScanRecord {
            t_s,
            node: Some(node),
            rel: Pose::default(),
        });
        if finished {
            self.trim();
        }
        true
    }

    fn start_submap(&mut self, pose: Pose) {
        let node = self.graph.add_node(pose);
        let mut sm = Submap::new(pose, self.cfg.cell_m, self.cfg.bucket_m);
        sm.id = self.next_submap_id;
        self.next_submap_id += 1;
        self.submaps.push(sm);
        self.submap_node.push(node);
        self.last_loop.push(None);
        self.candidate.push(None);
        self.active.push(self.submaps.len() - 1);
        self.stats.submaps = self.submaps.len();
    }

    fn search_loops(&mut self) {
        let Some(node) = self.last_node else { return };
        let pose = self.graph.nodes[node];
        let lc = self.cfg.loop_closure;
        decimate(&self.filtered, lc.max_points, &mut self.decimated);
        if self.prepared.len() != self.filtered.len() {
            self.prepared
                .prepare(&self.filtered, self.cfg.normal_half_window);
        }
        // The nearest finished submaps first, a few per search.
        self.near.clear();
        for (k, sm) in self.submaps.iter().enumerate() {
            if !sm.finished
                || sm.is_empty()
                || self.last_loop[k].is_some_and(|n| node < n + lc.cooldown_nodes)
            {
                continue;
            }
            let d = ((sm.pose.x - pose.x).powi(2) + (sm.pose.y - pose.y).powi(2)).sqrt();
            if d <= lc.search_radius_m {
                self.near.push((d, k));
            }
        }
        self.near.sort_by(|a, b| a.0.total_cmp(&b.0));
        self.near.truncate(lc.max_submaps_per_search.max(1));
        for i in 0..self.near.len() {
            let k = self.near[i].1;
            let sm = &self.submaps[k];
            let grid_at = match self
                .grids
                .iter()
                .position(|(i, g)| *i == k && g.version == sm.version)
            {
                Some(g) => g,
                None => {
                    let g = SearchGrid::build(sm, lc.resolution_m, lc.levels);
                    // A small cache: revisits search the same few submaps.
                    if self.grids.len() >= lc.grid_cache.max(1) {
                        self.grids.remove(0);
                    }
                    self.grids.push((k, g));
                    self.grids.len() - 1
                }
            };
            let initial = pose.relative_to(&sm.pose);
            let ambiguous = self.scratch.ambiguous;
            let Some((found, _score)) = self.grids[grid_at].1.search(
                &self.decimated,
                &initial,
                &lc,
                Prior::NONE,
                &mut self.scratch,
            ) else {
                self.stats.loop_candidates_ambiguous += self.scratch.ambiguous - ambiguous;
                continue;
            };
            let guess = sm.pose.compose(&found);
            let Some(m) = register(&self.prepared, sm, &guess, &self.cfg.icp) else {
                continue;
            };
            if m.ratio < lc.min_icp_ratio {
                continue;
            }
            let z = m.pose.relative_to(&sm.pose);
            if lc.confirm_m > 0.0 {
                let origin = self.graph.nodes[self.submap_node[k]];
                let estimated = |n: usize| self.graph.nodes[n].relative_to(&origin);
                let confirmed = self.candidate[k].filter(|(n0, z0)| {
                    node <= n0 + lc.confirm_within_nodes
                        && consistent(
                            (z0, &estimated(*n0)),
                            (&z, &estimated(node)),
                            lc.confirm_m,
                            lc.confirm_deg.to_radians(),
                        )
                });
                let Some((n0, z0)) = confirmed else {
                    self.candidate[k] = Some((node, z));
                    self.stats.loop_candidates_unconfirmed += 1;
                    continue;
                };
                self.candidate[k] = None;
                self.add_loop_closure(k, n0, z0);
            }
            self.add_loop_closure(k, node, z);
            self.last_loop[k] = Some(node);
        }
    }

    /// A robust constraint: graph node `node` lies at `z` in submap `k`.
    fn add_loop_closure(&mut self, k: usize, node: usize, z: Pose) {
        self.graph.add_edge(Edge {
            i: self.submap_node[k],
            j: node,
            z,
            info: diag_info(self.cfg.constraint_trans_info, self.cfg.constraint_rot_info),
            robust: true,
        });
        self.stats.loop_closures += 1;
        self.loops_pending += 1;
    }

    fn optimize(&mut self) {
        self.loops_pending = 0;
        let Some(node) = self.last_node else { return };
        let before = self.graph.nodes[node];
        self.graph.optimize(20);
        // A loop closure the rest of the graph disagrees with is dropped
        // and the graph solved again without it.
        let dropped = self
            .graph
            .drop_outliers(self.cfg.loop_closure.outlier_sigma);
        if dropped > 0 {
            self.stats.loop_closures_dropped += dropped as u64;
            self.graph.optimize(20);
        }
        self.stats.optimizations += 1;
        self.graph_version += 1;
        for (k, sm) in self.submaps.iter_mut().enumerate() {
            sm.pose = self.graph.nodes[self.submap_node[k]];
        }
        let after = self.graph.nodes[node];
        // The correction C with after = C ⊕ before, applied to the filter.
        let correction = after.compose(&Pose::default().relative_to(&before));
        self.kf.correct(&correction);
        self.last_node_pose = after;
    }
}

/// About `max_points` of `scan`, evenly spaced, as the searches take them.
fn decimate(scan: &[ScanPoint], max_points: usize, out: &mut Vec<[f64; 2]>) {
    let stride = (scan.len() / max_points.max(1)).max(1);
    out.clear();
    out.extend(
        scan.iter()
            .step_by(stride)
            .map(|p| [p.x as f64, p.y as f64]),
    );
}

fn diag_info(t: f64, r: f64) -> [[f64; 3]; 3] {
    [[t, 0.0, 0.0], [0.0, t, 0.0], [0.0, 0.0, r]]
}

#[cfg(test)]
pub(crate) mod fixtures;

#[cfg(test)]
mod tests;
