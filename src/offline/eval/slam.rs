//! The SLAM inside `hazardd eval`: it sees the simulated sensors (the
//! perception step's SLAM scan) and the simulator's noisy odometry, never
//! the true pose; perception is placed with its estimate as in the daemon
//! (the previous scan's pose, extrapolated by the pose history), and the
//! estimate is scored against the truth (absolute trajectory error, the
//! map frames tied at the start pose).

use std::time::Instant;

use crate::pipeline::perception::Perception;
use crate::pipeline::slam::{ScanPoint, Slam, SlamConfig};
use crate::pose::{Pose, PoseHistory};
use crate::sim::scenario::Scenario;
use crate::sim::sensors::{Odometry, pose_at};

/// The SLAM's score.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SlamScore {
    /// Root mean square of the position error over every rotation, m.
    pub ate_rmse_m: f64,
    /// Its largest value, m.
    pub ate_max_m: f64,
    /// Loop closures found.
    pub loop_closures: u64,
    /// Matches rejected.
    pub rejected_matches: u64,
    /// Scans stepped.
    pub scans: u64,
    /// SLAM time per scan, ms.
    pub ms_per_scan: f64,
    /// Whether the SLAM had odometry.
    pub odometry: bool,
    /// Submaps at the end.
    pub submaps: usize,
    /// Graph nodes at the end.
    pub nodes: usize,
    /// Bytes the SLAM holds at the end ([`Slam::bytes`]).
    pub bytes: usize,
}

/// The SLAM of one evaluation run.
pub struct EvalSlam<'a> {
    s: &'a Scenario,
    slam: Slam,
    odometry: Option<Odometry>,
    history: PoseHistory,
    odometry_history: PoseHistory,
    odom_now: Option<Pose>,
    points: Vec<ScanPoint>,
    sq: f64,
    max: f64,
    n: usize,
    secs: f64,
}

fn ns(t: f64) -> i64 {
    (t * 1e9) as i64
}

impl<'a> EvalSlam<'a> {
    /// A SLAM starting at the scenario's start pose, with the simulator's
    /// odometry (seeded as the daemon's) unless `odometry` is false.
    pub fn new(s: &'a Scenario, cfg: SlamConfig, seed: u64, odometry: bool) -> EvalSlam<'a> {
        let start = pose_at(s, 0.0);
        let mut history = PoseHistory::new(10_000_000_000);
        history.push(0, start);
        EvalSlam {
            s,
            slam: Slam::new(cfg, start),
            odometry: odometry.then(|| Odometry::new(s, seed)),
            history,
            odometry_history: PoseHistory::new(10_000_000_000),
            odom_now: None,
            points: Vec::new(),
            sq: 0.0,
            max: 0.0,
            n: 0,
            secs: 0.0,
        }
    }

    /// The SLAM itself (its submaps place the hazard map's).
    pub fn slam(&self) -> &Slam {
        &self.slam
    }

    /// Optimizes the graph with the loop closures still pending (fewer
    /// than `optimize_every` since the last optimization), as the run is
    /// over: the map exported after it must place its submaps with every
    /// closure found. The online ATE is not changed by it.
    pub fn finish(&mut self) {
        self.slam.finish();
    }

    /// The estimated pose at scenario time `t`.
    pub fn pose_at(&self, t: f64) -> Pose {
        self.history.at(ns(t)).unwrap_or_default()
    }

    /// Reads the odometry at `t_mid`, before the rotation there is
    /// processed.
    pub fn advance(&mut self, t_mid: f64) {
        let truth = pose_at(self.s, t_mid);
        if self.n == 0 {
            // The map frame is tied to the scenario's at the first scan.
            self.slam = Slam::new(*self.slam.config(), truth);
            self.history = PoseHistory::new(10_000_000_000);
            self.history.push(ns(t_mid), truth);
        }
        self.odom_now = self.odometry.as_mut().map(|o| o.update(&truth));
        if let Some(o) = self.odom_now {
            self.odometry_history.push(ns(t_mid), o);
        }
    }

    /// Where the robot was at `then` in its frame at `now`: from the
    /// odometry (smooth over a second) when there is some, else from the
    /// estimates.
    pub fn motion(&self, then: f64, now: f64) -> Pose {
        let h = if self.odometry.is_some() {
            &self.odometry_history
        } else {
            &self.history
        };
        h.motion(ns(then), ns(now))
    }

    /// Steps the SLAM with the scan `perception` just made of the rotation
    /// whose middle is at `t_mid` (after [`EvalSlam::advance`]), and scores
    /// its estimate.
    pub fn step(&mut self, perception: &Perception, t_mid: f64) {
        let truth = pose_at(self.s, t_mid);
        let odom = self.odom_now;
        perception.slam_scan(&mut self.points);
        let t0 = Instant::now();
        let out = self.slam.step(t_mid, &self.points, odom.as_ref());
        self.secs += t0.elapsed().as_secs_f64();
        self.history.push(ns(t_mid), out.pose);
        let e = ((out.pose.x - truth.x).powi(2) + (out.pose.y - truth.y).powi(2)).sqrt();
        self.sq += e * e;
        self.max = self.max.max(e);
        self.n += 1;
    }

    /// The score so far.
    pub fn score(&self) -> SlamScore {
        let st = self.slam.stats();
        SlamScore {
            ate_rmse_m: (self.sq / self.n.max(1) as f64).sqrt(),
            ate_max_m: self.max,
            loop_closures: st.loop_closures,
            rejected_matches: st.rejected_matches,
            scans: st.scans,
            ms_per_scan: self.secs * 1e3 / self.n.max(1) as f64,
            odometry: self.odometry.is_some(),
            submaps: st.submaps,
            nodes: st.nodes,
            bytes: self.slam.bytes(),
        }
    }
}
