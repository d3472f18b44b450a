//! The relative-pose error metric of Kümmerle et al. 2009, "On measuring
//! the accuracy of SLAM algorithms": each relation (t1, t2, δ) is the
//! verified pose of the robot at t2 in its frame at t1; its error is the
//! difference between δ and the same relative pose read off the estimated
//! trajectory, ε = δ⁻¹ ⊕ (x(t1)⁻¹ ⊕ x(t2)). The statistics are over
//! |ε_trans| (m), ε_trans² (m²), |ε_yaw| (degrees) and ε_yaw² (deg²).
//!
//! A relation's times rarely fall on a scan (the keyframe logs keep one
//! scan in 15): the pose between two scans is interpolated linearly
//! (position and yaw), and relations with both ends within 1 ms of a scan
//! are also scored alone as the "exact" subset. Relations outside the
//! trajectory's span are not used.

use crate::pose::{Pose, wrap_angle};

/// One relation: the pose at `t2` in the frame of the pose at `t1`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Relation {
    /// Seconds.
    pub t1: f64,
    /// Seconds.
    pub t2: f64,
    /// The verified relative pose.
    pub delta: Pose,
}

/// Parses a relations file (`t1 t2 x y z roll pitch yaw` per line),
/// shifting both times by `offset_s`.
pub fn parse_relations(text: &str, offset_s: f64) -> Result<Vec<Relation>, String> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let v: Vec<f64> = line
            .split_ascii_whitespace()
            .map(str::parse)
            .collect::<Result<_, _>>()
            .map_err(|e| format!("line {}: {e}", i + 1))?;
        if v.len() < 8 {
            return Err(format!("line {}: {} fields, expected 8", i + 1, v.len()));
        }
        out.push(Relation {
            t1: v[0] + offset_s,
            t2: v[1] + offset_s,
            delta: Pose::new(v[2], v[3], v[7]),
        });
    }
    Ok(out)
}

/// Mean, standard deviation and maximum.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct Stat {
    /// Mean.
    pub mean: f64,
    /// Population standard deviation.
    pub std: f64,
    /// Maximum.
    pub max: f64,
}

/// Mean and standard deviation.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct MeanStd {
    /// Mean.
    pub mean: f64,
    /// Population standard deviation.
    pub std: f64,
}

fn stat(v: &[f64]) -> Stat {
    if v.is_empty() {
        return Stat::default();
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    Stat {
        mean,
        std: var.sqrt(),
        max: v.iter().copied().fold(0.0, f64::max),
    }
}

/// The error statistics over one set of relations.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct Errors {
    /// Relations scored.
    pub count: usize,
    /// |ε_trans|, metres.
    pub trans_m: Stat,
    /// |ε_yaw|, degrees.
    pub rot_deg: Stat,
    /// ε_trans², m².
    pub trans_sq_m2: MeanStd,
    /// ε_yaw², deg².
    pub rot_sq_deg2: MeanStd,
}

/// The metric over all usable relations and over the exact ones.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct Evaluation {
    /// Relations used (both ends within the trajectory's span).
    pub relations: usize,
    /// Relations with both ends within 1 ms of a scan.
    pub exact_relations: usize,
    /// Over every relation used.
    pub all: Errors,
    /// Over the exact ones.
    pub exact: Errors,
}

/// A trajectory sorted by time.
pub struct Trajectory<'a> {
    poses: &'a [(f64, Pose)],
}

/// Both ends of an exact relation lie this close to a scan, seconds.
pub const EXACT_S: f64 = 1e-3;

impl<'a> Trajectory<'a> {
    /// `poses` must be sorted by time.
    pub fn new(poses: &'a [(f64, Pose)]) -> Trajectory<'a> {
        Trajectory { poses }
    }

    /// The pose at `t` (interpolated) and whether a scan lies within
    /// [`EXACT_S`] of it; `None` outside the span.
    pub fn at(&self, t: f64) -> Option<(Pose, bool)> {
        let p = self.poses;
        let (first, last) = (p.first()?, p.last()?);
        if t < first.0 - EXACT_S || t > last.0 + EXACT_S {
            return None;
        }
        let k = p.partition_point(|(ts, _)| *ts < t);
        let near = |i: usize| p.get(i).filter(|(ts, _)| (ts - t).abs() <= EXACT_S);
        if let Some((_, pose)) = near(k).or_else(|| k.checked_sub(1).and_then(near)) {
            return Some((*pose, true));
        }
        let (t0, a) = p[k.checked_sub(1)?];
        let (t1, b) = *p.get(k)?;
        let f = if t1 > t0 { (t - t0) / (t1 - t0) } else { 0.0 };
        Some((
            Pose::new(
                a.x + (b.x - a.x) * f,
                a.y + (b.y - a.y) * f,
                wrap_angle(a.yaw + wrap_angle(b.yaw - a.yaw) * f),
            ),
            false,
        ))
    }
}

fn errors(e: &[(f64, f64)]) -> Errors {
    let t: Vec<f64> = e.iter().map(|x| x.0).collect();
    let r: Vec<f64> = e.iter().map(|x| x.1).collect();
    let t2: Vec<f64> = t.iter().map(|v| v * v).collect();
    let r2: Vec<f64> = r.iter().map(|v| v * v).collect();
    let (s2, q2) = (stat(&t2), stat(&r2));
    Errors {
        count: e.len(),
        trans_m: stat(&t),
        rot_deg: stat(&r),
        trans_sq_m2: MeanStd {
            mean: s2.mean,
            std: s2.std,
        },
        rot_sq_deg2: MeanStd {
            mean: q2.mean,
            std: q2.std,
        },
    }
}

/// Scores `traj` against `relations`.
pub fn evaluate(traj: &Trajectory<'_>, relations: &[Relation]) -> Evaluation {
    let mut all = Vec::new();
    let mut exact = Vec::new();
    for r in relations {
        let (Some((a, ea)), Some((b, eb))) = (traj.at(r.t1), traj.at(r.t2)) else {
            continue;
        };
        let est = b.relative_to(&a);
        let eps = est.relative_to(&r.delta);
        let e = (
            (eps.x * eps.x + eps.y * eps.y).sqrt(),
            wrap_angle(eps.yaw).abs().to_degrees(),
        );
        all.push(e);
        if ea && eb {
            exact.push(e);
        }
    }
    Evaluation {
        relations: all.len(),
        exact_relations: exact.len(),
        all: errors(&all),
        exact: errors(&exact),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_perfect_trajectory_scores_zero_and_a_bent_one_does_not() {
        let truth: Vec<(f64, Pose)> = (0..10)
            .map(|k| (k as f64, Pose::new(k as f64 * 0.5, 0.0, k as f64 * 0.1)))
            .collect();
        let rels: Vec<Relation> = (0..9)
            .map(|k| Relation {
                t1: k as f64,
                t2: k as f64 + 1.0,
                delta: truth[k + 1].1.relative_to(&truth[k].1),
            })
            .collect();
        let e = evaluate(&Trajectory::new(&truth), &rels);
        assert_eq!(e.relations, 9);
        assert_eq!(e.exact_relations, 9);
        assert!(e.all.trans_m.max < 1e-12 && e.all.rot_deg.max < 1e-9);
        let mut bent = truth.clone();
        bent[5].1.yaw += 0.01;
        let e = evaluate(&Trajectory::new(&bent), &rels);
        assert!((e.all.rot_deg.max - 0.01f64.to_degrees()).abs() < 1e-9);
        assert!(e.all.trans_m.max > 0.0);
    }

    #[test]
    fn between_scans_the_pose_is_interpolated() {
        let t = [
            (0.0, Pose::new(0.0, 0.0, 0.0)),
            (2.0, Pose::new(2.0, 0.0, 0.2)),
        ];
        let tr = Trajectory::new(&t);
        let (p, exact) = tr.at(1.0).expect("inside");
        assert!(!exact);
        assert!((p.x - 1.0).abs() < 1e-12 && (p.yaw - 0.1).abs() < 1e-12);
        assert!(tr.at(2.0005).expect("at the end").1);
        assert!(tr.at(2.1).is_none());
    }

    #[test]
    fn relations_parse_with_an_offset() {
        let r = parse_relations("1.5 2.5 0.1 0.2 0 0 0 0.3\n", 10.0).expect("parses");
        assert_eq!(r[0].t1, 11.5);
        assert_eq!(r[0].delta, Pose::new(0.1, 0.2, 0.3));
        assert!(parse_relations("1 2 3\n", 0.0).is_err());
    }
}
