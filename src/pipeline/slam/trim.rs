//! Trimming submaps that newer ones cover, so that a long mission's graph
//! and map grow with the area explored, not with the time spent.
//!
//! Beyond the paper (which keeps no graph) and the deliverable: a robot
//! that patrols the same rooms starts a submap every `submap_length_m`
//! of travel, and over an hour the submaps, the graph's nodes and the
//! optimization's cost grow without bound (the simulated workshop,
//! circled for 10 min: 48 submaps, 2047 nodes, 26 MB, the SLAM's time per
//! scan 4× that of the first 2.5 min). As Cartographer's overlapping-
//! submaps trimmer does, an old finished submap whose surface lies, to at
//! least `covered_ratio`, in coarse cells that newer finished submaps
//! also hold is removed with the scan nodes that were only in trimmed
//! submaps; the newest keep what the environment looks like now (a fire
//! scene changes), and the chain of scan nodes is bridged
//! ([`super::graph::PoseGraph::remove_nodes`]).

use rustc_hash::FxHashSet;

use super::submap::Submap;

/// `[slam.trim]`
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrimConfig {
    /// Trim at all.
    pub enabled: bool,
    /// The coarse cell in which coverage is counted, metres.
    pub cell_m: f64,
    /// The share of a submap's coarse cells newer submaps must hold, 0..1.
    pub covered_ratio: f64,
    /// The newest finished submaps are never trimmed.
    pub keep_newest: usize,
    /// Trim only while the graph holds more nodes than this: trimming
    /// drops loop closures (it costs accuracy: the Intel keyframe log,
    /// trimmed from the start, 0.058 m instead of 0.018 m; MIT Killian with
    /// 3000, 0.036 m instead of 0.033 m), so it bounds a
    /// long mission and leaves a short one alone.
    pub min_nodes: usize,
}

impl Default for TrimConfig {
    fn default() -> Self {
        TrimConfig {
            enabled: true,
            cell_m: 0.5,
            covered_ratio: 0.9,
            keep_newest: 2,
            min_nodes: 5000,
        }
    }
}

/// Reusable sets of coarse cells.
#[derive(Debug, Default)]
pub struct Coverage {
    /// Per submap: the coarse cells its surface lies in (map frame).
    cells: Vec<FxHashSet<(i32, i32)>>,
}

impl Coverage {
    /// Marks in `out` (one entry per submap) the finished submaps that
    /// newer finished submaps cover, counting only newer submaps that a
    /// loop closure ties to them (`linked(older, newer)`): an overlap seen
    /// through the current, perhaps drifted, poses alone may be the very
    /// loop not closed yet, and trimming it would lose the closure.
    /// Unfinished ones, empty ones and the newest `keep_newest` finished
    /// ones are kept; a trimmed submap does not cover older ones (what
    /// covers it covers them).
    pub fn covered(
        &mut self,
        submaps: &[Submap],
        cfg: &TrimConfig,
        linked: impl Fn(usize, usize) -> bool,
        out: &mut Vec<bool>,
    ) {
        out.clear();
        out.resize(submaps.len(), false);
        let cell = cfg.cell_m.max(1e-3);
        self.cells.resize_with(submaps.len(), FxHashSet::default);
        for (set, sm) in self.cells.iter_mut().zip(submaps) {
            set.clear();
            if !sm.finished {
                continue;
            }
            let (s, c) = sm.pose.yaw.sin_cos();
            for p in sm.built_index().points() {
                let (x, y) = (p.x as f64, p.y as f64);
                let gx = sm.pose.x + c * x - s * y;
                let gy = sm.pose.y + s * x + c * y;
                set.insert(((gx / cell).floor() as i32, (gy / cell).floor() as i32));
            }
        }
        let mut finished_seen = 0;
        for k in (0..submaps.len()).rev() {
            if self.cells[k].is_empty() {
                continue;
            }
            finished_seen += 1;
            if finished_seen <= cfg.keep_newest {
                continue;
            }
            let newer: Vec<usize> = (k + 1..submaps.len())
                .filter(|&n| !out[n] && !self.cells[n].is_empty() && linked(k, n))
                .collect();
            let held = self.cells[k]
                .iter()
                .filter(|c| newer.iter().any(|&n| self.cells[n].contains(c)))
                .count();
            out[k] = held as f64 >= cfg.covered_ratio * self.cells[k].len() as f64;
        }
    }
}

impl super::Slam {
    /// Removes the finished submaps newer ones cover ([`Coverage::covered`]), the
    /// nodes that were only in them, and everything that pointed at them.
    pub(super) fn trim(&mut self) {
        let cfg = self.cfg.trim;
        if !cfg.enabled || self.graph.nodes.len() <= cfg.min_nodes {
            return;
        }
        let n = self.graph.nodes.len();
        let mut origin_of = vec![None; n];
        for (k, &node) in self.submap_node.iter().enumerate() {
            origin_of[node] = Some(k);
        }
        // Submaps a loop closure ties: one's origin to a node in the other.
        let mut inserted_into: Vec<Vec<usize>> = vec![Vec::new(); n];
        for e in self.graph.edges.iter().filter(|e| !e.robust) {
            if let Some(k) = origin_of[e.i] {
                inserted_into[e.j].push(k);
            }
        }
        let mut linked = rustc_hash::FxHashSet::default();
        for e in self.graph.edges.iter().filter(|e| e.robust) {
            if let Some(a) = origin_of[e.i] {
                for &b in &inserted_into[e.j] {
                    linked.insert((a.min(b), a.max(b)));
                }
            }
        }
        self.coverage.covered(
            &self.submaps,
            &cfg,
            |a, b| linked.contains(&(a.min(b), a.max(b))),
            &mut self.trim_marks,
        );
        if !self.trim_marks.iter().any(|&t| t) {
            return;
        }
        // A scan node goes when every submap it was inserted into goes.
        let (mut member, mut kept) = (vec![false; n], vec![false; n]);
        for e in self.graph.edges.iter().filter(|e| !e.robust) {
            if let Some(k) = origin_of[e.i] {
                member[e.j] = true;
                kept[e.j] |= !self.trim_marks[k];
            }
        }
        let remove: Vec<bool> = (0..n)
            .map(|k| match origin_of[k] {
                Some(s) => self.trim_marks[s],
                None => member[k] && !kept[k] && Some(k) != self.last_node,
            })
            .collect();
        for r in &mut self.scans {
            if let Some(node) = r.node.filter(|&node| remove[node]) {
                r.rel = self.graph.nodes[node].compose(&r.rel);
                r.node = None;
            }
        }
        let map = self
            .graph
            .remove_nodes(&remove, |e| !e.robust && origin_of[e.i].is_none());
        let renumber = |node: usize| map[node];
        for r in &mut self.scans {
            r.node = r.node.and_then(renumber);
        }
        self.last_node = self.last_node.and_then(renumber);
        // The submaps and what is kept per submap, in step.
        let mut sub_map = vec![None; self.submaps.len()];
        let mut next = 0;
        for (k, m) in sub_map.iter_mut().enumerate() {
            if !self.trim_marks[k] {
                *m = Some(next);
                next += 1;
            }
        }
        let marks = &self.trim_marks;
        retain_unmarked(&mut self.submaps, marks);
        retain_unmarked(&mut self.submap_node, marks);
        retain_unmarked(&mut self.last_loop, marks);
        retain_unmarked(&mut self.candidate, marks);
        for node in &mut self.submap_node {
            // Origins of kept submaps are kept.
            *node = map[*node].unwrap_or(*node);
        }
        for l in &mut self.last_loop {
            *l = l.and_then(renumber);
        }
        for c in &mut self.candidate {
            *c = c.and_then(|(node, z)| renumber(node).map(|m| (m, z)));
        }
        self.active = self.active.iter().filter_map(|&a| sub_map[a]).collect();
        self.grids.retain_mut(|(k, _)| match sub_map[*k] {
            Some(m) => {
                *k = m;
                true
            }
            None => false,
        });
        self.local_grid = self
            .local_grid
            .take()
            .and_then(|(k, g)| sub_map[k].map(|m| (m, g)));
        let trimmed = self.trim_marks.iter().filter(|&&t| t).count();
        self.stats.submaps_trimmed += trimmed as u64;
        self.stats.nodes_trimmed += (n - self.graph.nodes.len()) as u64;
        self.stats.nodes = self.graph.nodes.len();
        self.stats.submaps = self.submaps.len();
        // The set of submaps changed: a map stitched from them re-stitches.
        self.graph_version += 1;
    }
}

/// Keeps the entries of `v` whose mark is false.
fn retain_unmarked<T>(v: &mut Vec<T>, marks: &[bool]) {
    let mut k = 0;
    v.retain(|_| {
        k += 1;
        !marks.get(k - 1).copied().unwrap_or(false)
    });
}

#[cfg(test)]
mod tests {
    use super::super::{PointKind, ScanPoint};
    use super::*;
    use crate::pose::Pose;

    /// A finished submap at `pose` holding a wall from `a` to `b` (map
    /// frame).
    fn wall(pose: Pose, a: [f64; 2], b: [f64; 2]) -> Submap {
        let mut m = Submap::new(pose, 0.05, 0.3);
        let pts: Vec<ScanPoint> = (0..=100)
            .map(|k| {
                let t = k as f64 / 100.0;
                let q = pose.inverse_apply([a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t]);
                ScanPoint {
                    x: q[0] as f32,
                    y: q[1] as f32,
                    kind: PointKind::Lidar,
                }
            })
            .collect();
        m.insert(&pose, &pts);
        m.index();
        m.finished = true;
        m
    }

    #[test]
    fn an_old_submap_newer_ones_cover_is_trimmed() {
        let cfg = TrimConfig {
            keep_newest: 1,
            min_nodes: 0,
            ..TrimConfig::default()
        };
        let subs = vec![
            // The first pass along a wall, and a wall only it saw.
            wall(Pose::default(), [0.0, 0.2], [5.0, 0.2]),
            wall(Pose::new(0.0, 4.0, 0.0), [0.0, 4.2], [5.0, 4.2]),
            // The second pass along the first wall, from elsewhere, and
            // the newest (kept whatever it covers).
            wall(Pose::new(3.0, 1.0, 1.0), [0.0, 0.22], [5.0, 0.22]),
            wall(Pose::new(1.0, 1.0, 2.0), [0.0, 0.2], [5.0, 0.2]),
        ];
        let mut out = Vec::new();
        let mut cov = Coverage::default();
        cov.covered(&subs, &cfg, |_, _| true, &mut out);
        assert_eq!(out, vec![true, false, true, false]);
        // An active (unfinished) submap is never trimmed nor covers.
        let mut subs = subs;
        subs[3].finished = false;
        cov.covered(&subs, &cfg, |_, _| true, &mut out);
        assert_eq!(out, vec![true, false, false, false]);
        // Not tied by a loop closure: not covered.
        cov.covered(&subs, &cfg, |_, n| n != 2, &mut out);
        assert_eq!(out, vec![false, false, false, false]);
        // Half covered is not enough.
        let subs = vec![
            wall(Pose::default(), [0.0, 0.2], [5.0, 0.2]),
            wall(Pose::default(), [2.5, 0.2], [7.5, 0.2]),
            wall(Pose::default(), [2.5, 0.2], [7.5, 0.2]),
        ];
        cov.covered(&subs, &cfg, |_, _| true, &mut out);
        assert_eq!(out, vec![false, true, false]);
    }
}
