//! The pose graph: submap origins and scan poses linked by relative-pose
//! constraints, optimized by sparse nonlinear least squares.
//!
//! Beyond the paper, which runs scan-to-map matching in a Kalman filter
//! alone: the deliverable's hazard map (section 3.2) is "submaps ... linked
//! to each other using transformations that are published by the
//! graph-based SLAM", and a filter alone drifts without bound over a long
//! mission; loop closures through this graph bound it.
//!
//! Each constraint says "node j seen from node i is z" with an information
//! matrix Ω. The error is the g2o SE(2) one, e = t2v(z⁻¹ (xᵢ⁻¹ xⱼ)) with the
//! angle wrapped; Gauss-Newton with Levenberg damping minimises Σ ρ(eᵀΩe),
//! ρ the Huber loss on constraints marked robust (loop closures: a false
//! one is down-weighted, not obeyed). The normal equations are sparse
//! (3×3 blocks where nodes share a constraint) and solved by faer's sparse
//! Cholesky with a fill-reducing ordering, its symbolic factorisation
//! reused over the iterations. faer was picked for its fill-reducing
//! ordering (nalgebra-sparse's `CscCholesky` has none, and loop closures
//! on a chain of thousands of poses fill a factor in natural order), and
//! by `cargo bench --bench graph_solvers` on a 4000-node graph's normal
//! equations (dim 12 000): faer's numeric factorisation and solve
//! 1.5 ms, nalgebra-sparse 0.12's `CscCholesky::refactor` and solve
//! 7.2 ms (its factor holds 305 k non-zeros), so about 4.6× per
//! Levenberg–Marquardt iteration (2026-12-22).

use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{SparseColMat, Triplet};
use faer::{Mat, Side};

use crate::pose::{Pose, wrap_angle};

/// One relative-pose constraint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Edge {
    /// From node.
    pub i: usize,
    /// To node.
    pub j: usize,
    /// Node j in node i's frame.
    pub z: Pose,
    /// Information matrix of (x, y, yaw).
    pub info: [[f64; 3]; 3],
    /// Huber-robust (loop closures).
    pub robust: bool,
}

/// What an optimization did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct OptimizeReport {
    /// Iterations run.
    pub iterations: usize,
    /// Σ ρ(eᵀΩe) before.
    pub initial_cost: f64,
    /// Σ ρ(eᵀΩe) after.
    pub final_cost: f64,
}

/// Nodes (poses in the map frame) and constraints; node 0 is held fixed.
#[derive(Debug, Clone, Default)]
pub struct PoseGraph {
    /// The nodes' poses.
    pub nodes: Vec<Pose>,
    /// The constraints.
    pub edges: Vec<Edge>,
    /// Huber threshold on √(eᵀΩe) of robust edges.
    pub huber: f64,
    triplets: Vec<Triplet<usize, usize, f64>>,
}

/// Adds the variances (the inverse of the diagonal information) of `e`.
fn add_variance(e: &Edge, var: &mut [f64; 3]) {
    for (d, v) in var.iter_mut().enumerate() {
        *v += 1.0 / e.info[d][d].max(1e-12);
    }
}

fn edge_error(xi: &Pose, xj: &Pose, z: &Pose) -> [f64; 3] {
    let rel = xj.relative_to(xi);
    let e = rel.relative_to(z);
    [e.x, e.y, wrap_angle(e.yaw)]
}

fn quad(e: &[f64; 3], o: &[[f64; 3]; 3]) -> f64 {
    let mut s = 0.0;
    for a in 0..3 {
        for b in 0..3 {
            s += e[a] * o[a][b] * e[b];
        }
    }
    s
}

fn huber_weight(chi2: f64, k: f64) -> f64 {
    let r = chi2.sqrt();
    if r <= k { 1.0 } else { k / r }
}

fn huber_cost(chi2: f64, k: f64) -> f64 {
    let r = chi2.sqrt();
    if r <= k { chi2 } else { 2.0 * k * r - k * k }
}

impl PoseGraph {
    /// Bytes held by its nodes, edges and solver scratch.
    pub fn bytes(&self) -> usize {
        use std::mem::size_of;
        self.nodes.capacity() * size_of::<Pose>()
            + self.edges.capacity() * size_of::<Edge>()
            + self.triplets.capacity() * size_of::<Triplet<usize, usize, f64>>()
    }

    /// An empty graph with Huber threshold `huber` on robust edges.
    pub fn new(huber: f64) -> PoseGraph {
        PoseGraph {
            huber,
            ..PoseGraph::default()
        }
    }

    /// Adds a node, returns its index.
    pub fn add_node(&mut self, p: Pose) -> usize {
        self.nodes.push(p);
        self.nodes.len() - 1
    }

    /// Adds a constraint.
    pub fn add_edge(&mut self, e: Edge) {
        self.edges.push(e);
    }

    /// Σ ρ(eᵀΩe) over the edges at the current poses.
    pub fn cost(&self) -> f64 {
        self.cost_of(&self.nodes)
    }

    fn cost_of(&self, nodes: &[Pose]) -> f64 {
        self.edges
            .iter()
            .map(|e| {
                let chi2 = quad(&edge_error(&nodes[e.i], &nodes[e.j], &e.z), &e.info);
                if e.robust {
                    huber_cost(chi2, self.huber)
                } else {
                    chi2
                }
            })
            .sum()
    }

    /// Removes the robust edges whose √(eᵀΩe) exceeds `k`; how many.
    pub fn drop_outliers(&mut self, k: f64) -> usize {
        let before = self.edges.len();
        let nodes = &self.nodes;
        self.edges.retain(|e| {
            !e.robust || quad(&edge_error(&nodes[e.i], &nodes[e.j], &e.z), &e.info).sqrt() <= k
        });
        before - self.edges.len()
    }

    /// Removes the nodes marked in `remove` and every constraint on them,
    /// and returns each old node's new index (`None`: removed). A chain
    /// (`is_chain`: the sequence of scan nodes) that ran through removed
    /// nodes is bridged by one constraint from the kept node before them
    /// to the kept node after: the chain's measurements composed, their
    /// covariances summed (the diagonal, as the chain's are diagonal), so
    /// what is left stays connected and keeps the odometry's stiffness.
    pub fn remove_nodes(
        &mut self,
        remove: &[bool],
        is_chain: impl Fn(&Edge) -> bool,
    ) -> Vec<Option<usize>> {
        let n = self.nodes.len();
        let gone = |k: usize| remove.get(k).copied().unwrap_or(false);
        let mut next: Vec<Option<Edge>> = vec![None; n];
        for e in self.edges.iter().filter(|e| is_chain(e)) {
            if e.i < n {
                next[e.i] = Some(*e);
            }
        }
        let mut bridges = Vec::new();
        for start in (0..n).filter(|&k| !gone(k)) {
            let Some(first) = next[start] else { continue };
            if !gone(first.j) {
                continue;
            }
            let (mut z, mut var, mut at) = (first.z, [0.0; 3], first.j);
            add_variance(&first, &mut var);
            while gone(at) {
                let Some(e) = next[at] else { break };
                z = z.compose(&e.z);
                add_variance(&e, &mut var);
                at = e.j;
            }
            if !gone(at) {
                let mut info = [[0.0; 3]; 3];
                for d in 0..3 {
                    info[d][d] = 1.0 / var[d];
                }
                bridges.push(Edge {
                    i: start,
                    j: at,
                    z,
                    info,
                    robust: false,
                });
            }
        }
        let mut map = vec![None; n];
        let mut kept = 0;
        for (k, m) in map.iter_mut().enumerate() {
            if !gone(k) {
                *m = Some(kept);
                kept += 1;
            }
        }
        let mut k = 0;
        self.nodes.retain(|_| {
            k += 1;
            !gone(k - 1)
        });
        self.edges.retain(|e| !gone(e.i) && !gone(e.j));
        self.edges.extend(bridges);
        for e in &mut self.edges {
            // Both ends are kept: the retain above and the bridges' ends.
            e.i = map[e.i].unwrap_or(e.i);
            e.j = map[e.j].unwrap_or(e.j);
        }
        map
    }

    /// Levenberg-Marquardt over at most `iterations` steps. Node 0 stays.
    pub fn optimize(&mut self, iterations: usize) -> OptimizeReport {
        let n = self.nodes.len();
        let initial = self.cost();
        let mut report = OptimizeReport {
            iterations: 0,
            initial_cost: initial,
            final_cost: initial,
        };
        if n < 2 || self.edges.is_empty() {
            return report;
        }
        let dim = 3 * n;
        let mut lambda = 1e-6;
        let mut cost = initial;
        let mut symbolic: Option<SymbolicLlt<usize>> = None;
        let mut b = vec![0.0; dim];
        let mut candidate = self.nodes.clone();
        for _ in 0..iterations {
            report.iterations += 1;
            self.linearise(&mut b);
            // Damping and the gauge (node 0 fixed by a stiff prior).
            let mut diag = vec![0.0; dim];
            for t in &self.triplets {
                if t.row == t.col {
                    diag[t.row] += t.val;
                }
            }
            for (k, d) in diag.iter().enumerate() {
                let extra = if k < 3 {
                    1e12
                } else {
                    lambda * d.max(1e-9) + 1e-9
                };
                self.triplets.push(Triplet::new(k, k, extra));
            }
            let Ok(h) = SparseColMat::<usize, f64>::try_new_from_triplets(dim, dim, &self.triplets)
            else {
                break;
            };
            let sym = match &symbolic {
                Some(s) => s.clone(),
                None => match SymbolicLlt::try_new(h.symbolic(), Side::Lower) {
                    Ok(s) => {
                        symbolic = Some(s.clone());
                        s
                    }
                    Err(_) => break,
                },
            };
            let Ok(llt) = Llt::try_new_with_symbolic(sym, h.as_ref(), Side::Lower) else {
                lambda *= 10.0;
                continue;
            };
            let mut rhs = Mat::<f64>::from_fn(dim, 1, |r, _| -b[r]);
            llt.solve_in_place(rhs.as_mut());
            for (k, node) in self.nodes.iter().enumerate() {
                candidate[k] = Pose::new(
                    node.x + rhs[(3 * k, 0)],
                    node.y + rhs[(3 * k + 1, 0)],
                    wrap_angle(node.yaw + rhs[(3 * k + 2, 0)]),
                );
            }
            let new_cost = self.cost_of(&candidate);
            if new_cost <= cost {
                std::mem::swap(&mut self.nodes, &mut candidate);
                let gain = (cost - new_cost) / cost.max(1e-300);
                cost = new_cost;
                lambda = (lambda / 10.0).max(1e-9);
                if gain < 1e-6 {
                    break;
                }
            } else {
                lambda *= 10.0;
                if lambda > 1e6 {
                    break;
                }
            }
        }
        report.final_cost = cost;
        report
    }

    /// Fills the lower triangle of JᵀWJ into `triplets` and JᵀWe into `b`.
    // Index loops: the 3×3 block products read as their formulas.
    #[allow(clippy::needless_range_loop)]
    fn linearise(&mut self, b: &mut [f64]) {
        self.triplets.clear();
        b.iter_mut().for_each(|v| *v = 0.0);
        for e in &self.edges {
            let (xi, xj) = (&self.nodes[e.i], &self.nodes[e.j]);
            let err = edge_error(xi, xj, &e.z);
            let w = if e.robust {
                huber_weight(quad(&err, &e.info), self.huber)
            } else {
                1.0
            };
            // g2o's SE(2) Jacobians.
            let (si, ci) = xi.yaw.sin_cos();
            let (sz, cz) = e.z.yaw.sin_cos();
            let (dx, dy) = (xj.x - xi.x, xj.y - xi.y);
            // R_z^T R_i^T and R_z^T dR_i^T/dθ (t_j - t_i).
            let rzt = [[cz, sz], [-sz, cz]];
            let rit = [[ci, si], [-si, ci]];
            let mut rzt_rit = [[0.0; 2]; 2];
            for (r, row) in rzt_rit.iter_mut().enumerate() {
                for (c, v) in row.iter_mut().enumerate() {
                    *v = rzt[r][0] * rit[0][c] + rzt[r][1] * rit[1][c];
                }
            }
            let d_rit_t = [-si * dx + ci * dy, -ci * dx - si * dy];
            let dr = [
                rzt[0][0] * d_rit_t[0] + rzt[0][1] * d_rit_t[1],
                rzt[1][0] * d_rit_t[0] + rzt[1][1] * d_rit_t[1],
            ];
            let a = [
                [-rzt_rit[0][0], -rzt_rit[0][1], dr[0]],
                [-rzt_rit[1][0], -rzt_rit[1][1], dr[1]],
                [0.0, 0.0, -1.0],
            ];
            let bj = [
                [rzt_rit[0][0], rzt_rit[0][1], 0.0],
                [rzt_rit[1][0], rzt_rit[1][1], 0.0],
                [0.0, 0.0, 1.0],
            ];
            let blocks = [(e.i, a), (e.j, bj)];
            // JᵀΩ for each side.
            let mut jto = [[[0.0; 3]; 3]; 2];
            for (s, (_, j)) in blocks.iter().enumerate() {
                for r in 0..3 {
                    for c in 0..3 {
                        jto[s][r][c] = (0..3).map(|k| j[k][r] * e.info[k][c]).sum::<f64>() * w;
                    }
                }
            }
            for (s, (node, _)) in blocks.iter().enumerate() {
                for r in 0..3 {
                    b[3 * node + r] += (0..3).map(|k| jto[s][r][k] * err[k]).sum::<f64>();
                }
            }
            for (s1, (n1, _)) in blocks.iter().enumerate() {
                for (n2, j2) in blocks.iter() {
                    for r in 0..3 {
                        for c in 0..3 {
                            let (row, col) = (3 * n1 + r, 3 * n2 + c);
                            if row < col {
                                continue;
                            }
                            let v: f64 = (0..3).map(|k| jto[s1][r][k] * j2[k][c]).sum();
                            self.triplets.push(Triplet::new(row, col, v));
                        }
                    }
                }
            }
        }
    }
}

/// An information matrix from a covariance, its eigenvalues floored so
/// that no constraint is stiffer than `max_info` in any direction.
pub fn information(cov: &[[f64; 3]; 3], max_info: [f64; 3]) -> [[f64; 3]; 3] {
    let mut c = *cov;
    for (k, row) in c.iter_mut().enumerate() {
        row[k] = row[k].max(1.0 / max_info[k]);
    }
    super::icp::invert3(&c).unwrap_or([
        [max_info[0], 0.0, 0.0],
        [0.0, max_info[1], 0.0],
        [0.0, 0.0, max_info[2]],
    ])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn info(t: f64, r: f64) -> [[f64; 3]; 3] {
        [[t, 0.0, 0.0], [0.0, t, 0.0], [0.0, 0.0, r]]
    }

    #[test]
    fn a_square_loop_closes() {
        // Four sides of 2 m, turning 90° left at each corner, with odometry
        // that under-turns by 3° per corner; the loop edge says node 4 is node 0.
        let mut g = PoseGraph::new(1.0);
        let truth: Vec<Pose> = (0..=4)
            .map(|k| {
                let k = k as f64;
                let yaw = k * std::f64::consts::FRAC_PI_2;
                let corners = [(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0), (0.0, 0.0)];
                let (x, y) = corners[k as usize];
                Pose::new(x, y, yaw)
            })
            .collect();
        let mut p = Pose::default();
        g.add_node(p);
        for k in 1..=4 {
            let z = truth[k].relative_to(&truth[k - 1]);
            let noisy = Pose::new(z.x, z.y, z.yaw - 3f64.to_radians());
            p = p.compose(&noisy);
            let j = g.add_node(p);
            g.add_edge(Edge {
                i: k - 1,
                j,
                z: noisy,
                info: info(100.0, 100.0),
                robust: false,
            });
        }
        let drift_before = (g.nodes[4].x.powi(2) + g.nodes[4].y.powi(2)).sqrt();
        assert!(drift_before > 0.2);
        g.add_edge(Edge {
            i: 0,
            j: 4,
            z: Pose::new(0.0, 0.0, std::f64::consts::TAU),
            info: info(1000.0, 1000.0),
            robust: true,
        });
        let r = g.optimize(20);
        // The odometry's 12° is spread over the loop; what stays is its minimum.
        assert!(r.final_cost < r.initial_cost * 0.1, "{r:?}");
        let end = g.nodes[4];
        assert!((end.x.powi(2) + end.y.powi(2)).sqrt() < 0.05, "{end:?}");
        assert!(g.nodes[0].x.abs() < 1e-9 && g.nodes[0].yaw.abs() < 1e-9);
    }

    #[test]
    fn a_consistent_graph_does_not_move() {
        let mut g = PoseGraph::new(1.0);
        g.add_node(Pose::default());
        g.add_node(Pose::new(1.0, 0.5, 0.3));
        g.add_edge(Edge {
            i: 0,
            j: 1,
            z: Pose::new(1.0, 0.5, 0.3),
            info: info(1.0, 1.0),
            robust: false,
        });
        g.optimize(5);
        let p = g.nodes[1];
        assert!((p.x - 1.0).abs() < 1e-9 && (p.y - 0.5).abs() < 1e-9 && (p.yaw - 0.3).abs() < 1e-9);
    }

    /// Removing the middle of a chain bridges it with the composed
    /// measurement and the summed variances; constraints on removed nodes
    /// go, the others are renumbered.
    #[test]
    fn removing_nodes_bridges_the_chain() {
        let mut g = PoseGraph::new(1.0);
        let step = Pose::new(1.0, 0.0, 0.1);
        let mut p = Pose::default();
        for _ in 0..5 {
            g.add_node(p);
            p = p.compose(&step);
        }
        let side = g.add_node(Pose::new(2.0, 3.0, 0.0));
        for k in 1..5 {
            g.add_edge(Edge {
                i: k - 1,
                j: k,
                z: step,
                info: info(100.0, 400.0),
                robust: false,
            });
        }
        for k in [2, 4] {
            g.add_edge(Edge {
                i: side,
                j: k,
                z: g.nodes[k].relative_to(&g.nodes[side]),
                info: info(50.0, 50.0),
                robust: true,
            });
        }
        let four = g.nodes[4];
        let mut remove = vec![false; 6];
        remove[1] = true;
        remove[2] = true;
        let map = g.remove_nodes(&remove, |e| !e.robust);
        assert_eq!(map, vec![Some(0), None, None, Some(1), Some(2), Some(3)]);
        assert_eq!(g.nodes.len(), 4);
        assert_eq!(g.nodes[2], four);
        let bridge = g
            .edges
            .iter()
            .find(|e| e.i == 0 && e.j == 1)
            .expect("bridged");
        let three = step.compose(&step).compose(&step);
        assert!((bridge.z.x - three.x).abs() < 1e-12 && (bridge.z.yaw - three.yaw).abs() < 1e-12);
        assert!((bridge.info[0][0] - 100.0 / 3.0).abs() < 1e-9);
        assert!((bridge.info[2][2] - 400.0 / 3.0).abs() < 1e-9);
        assert_eq!(g.edges.len(), 3, "{:?}", g.edges);
        assert!(g.edges.iter().any(|e| e.i == 3 && e.j == 2 && e.robust));
        assert!(g.edges.iter().any(|e| e.i == 1 && e.j == 2 && !e.robust));
        // Consistent constraints: nothing to correct.
        assert!(g.cost() < 1e-12, "{}", g.cost());
    }
}
