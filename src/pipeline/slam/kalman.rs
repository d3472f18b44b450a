//! The Kalman filter of the paper's SLAM (section II-A): "After data
//! association, we calculate the transformation between the fused scan and
//! the grid map, which represents the measurement inside a Kalman filter.
//! The prediction of the Kalman filter can be based on the odometry and the
//! motion model of the robot or a linear motion model if no odometry is
//! available."
//!
//! State: (x, y, yaw, vx, vy, ω), map frame. Prediction with odometry
//! composes the odometry increment onto the pose (its noise grows with the
//! distance and the angle travelled); without odometry the state moves at
//! constant velocity under white acceleration noise. The measurement is
//! the registered pose with the covariance of the match ([`super::icp`]);
//! an innovation whose Mahalanobis distance exceeds the gate is rejected
//! (counted by the caller), the prediction stands.

use nalgebra::{Matrix3, Matrix3x6, Matrix6, Vector3, Vector6};

use crate::pose::{Pose, wrap_angle};

/// Filter settings (`[slam.kalman]`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct KalmanConfig {
    /// Odometry translation noise per metre travelled (σ, m/m).
    pub odom_trans_per_m: f64,
    /// Odometry translation noise per radian turned (σ, m/rad): wheel
    /// slip in turns, and a sensor off the turning axis.
    pub odom_trans_per_rad: f64,
    /// Odometry noise floor per step (σ, m; the same in radians ×10).
    pub odom_floor_m: f64,
    /// Odometry yaw noise per radian turned (σ, rad/rad).
    pub odom_rot_per_rad: f64,
    /// Odometry yaw noise per metre travelled (σ, rad/m).
    pub odom_rot_per_m: f64,
    /// Without odometry: translational acceleration noise (σ, m/s²).
    pub accel_mps2: f64,
    /// Without odometry: angular acceleration noise (σ, rad/s²).
    pub angular_accel_radps2: f64,
    /// Innovation gate: Mahalanobis distance² beyond which a match is
    /// rejected (χ² with 3 degrees of freedom; 16.3 is the 99.9 % quantile).
    pub gate_chi2: f64,
    /// Without odometry, a scan whose match is rejected lets the velocity
    /// relax towards rest with this time constant (s); 0 keeps it.
    pub unmatched_velocity_decay_s: f64,
}

impl Default for KalmanConfig {
    fn default() -> Self {
        KalmanConfig {
            odom_trans_per_m: 0.2,
            odom_trans_per_rad: 0.1,
            odom_floor_m: 0.01,
            odom_rot_per_rad: 0.2,
            odom_rot_per_m: 0.1,
            accel_mps2: 1.0,
            angular_accel_radps2: 2.0,
            gate_chi2: 16.3,
            unmatched_velocity_decay_s: 0.5,
        }
    }
}

/// The filter.
#[derive(Debug, Clone)]
pub struct Kalman {
    x: Vector6<f64>,
    p: Matrix6<f64>,
}

/// Why a measurement was not taken.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rejected {
    /// Its Mahalanobis distance².
    pub chi2: f64,
}

impl Kalman {
    /// A filter at `pose`, at rest, certain of both.
    pub fn new(pose: Pose) -> Kalman {
        Kalman {
            x: Vector6::new(pose.x, pose.y, pose.yaw, 0.0, 0.0, 0.0),
            p: Matrix6::identity() * 1e-6,
        }
    }

    /// The pose estimate.
    pub fn pose(&self) -> Pose {
        Pose::new(self.x[0], self.x[1], self.x[2])
    }

    /// Velocity (vx, vy in the map frame, m/s; ω, rad/s).
    pub fn velocity(&self) -> [f64; 3] {
        [self.x[3], self.x[4], self.x[5]]
    }

    /// Covariance of the pose (x, y, yaw).
    pub fn pose_covariance(&self) -> Matrix3<f64> {
        self.p.fixed_view::<3, 3>(0, 0).into_owned()
    }

    /// Moves the estimate by a rigid correction (the pose graph's, after a
    /// loop closure): pose ← `correction` ⊕ pose, velocities rotated.
    pub fn correct(&mut self, correction: &Pose) {
        let p = correction.compose(&self.pose());
        let (s, c) = correction.yaw.sin_cos();
        let (vx, vy) = (self.x[3], self.x[4]);
        self.x = Vector6::new(
            p.x,
            p.y,
            wrap_angle(p.yaw),
            c * vx - s * vy,
            s * vx + c * vy,
            self.x[5],
        );
    }

    /// Prediction over `dt_s` with the odometry increment `odom` (the
    /// robot's motion in its own frame since the last step).
    pub fn predict_odometry(&mut self, dt_s: f64, odom: &Pose, cfg: &KalmanConfig) {
        let yaw = self.x[2];
        let (s, c) = yaw.sin_cos();
        let new = self.pose().compose(odom);
        let mut f = Matrix6::<f64>::identity();
        f[(0, 2)] = -s * odom.x - c * odom.y;
        f[(1, 2)] = c * odom.x - s * odom.y;
        for i in 3..6 {
            f[(i, i)] = 0.0;
        }
        let trans = (odom.x * odom.x + odom.y * odom.y).sqrt();
        let st = cfg.odom_trans_per_m * trans
            + cfg.odom_trans_per_rad * odom.yaw.abs()
            + cfg.odom_floor_m;
        let sr = cfg.odom_rot_per_rad * odom.yaw.abs()
            + cfg.odom_rot_per_m * trans
            + 10.0 * cfg.odom_floor_m.to_radians();
        // Odometry noise in the robot frame, rotated into the map frame.
        let rot = Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0);
        let q_robot = Matrix3::from_diagonal(&Vector3::new(st * st, st * st, sr * sr));
        let q_pose = rot * q_robot * rot.transpose();
        let mut q = Matrix6::<f64>::zeros();
        q.fixed_view_mut::<3, 3>(0, 0).copy_from(&q_pose);
        let dt = dt_s.max(1e-3);
        // Velocities are re-derived from the increment; their variance is
        // the increment's over dt².
        q.fixed_view_mut::<3, 3>(3, 3)
            .copy_from(&(q_pose / (dt * dt)));
        self.p = f * self.p * f.transpose() + q;
        self.x = Vector6::new(
            new.x,
            new.y,
            wrap_angle(new.yaw),
            (new.x - self.x[0]) / dt,
            (new.y - self.x[1]) / dt,
            odom.yaw / dt,
        );
    }

    /// Prediction over `dt_s` with the constant-velocity model.
    pub fn predict_constant_velocity(&mut self, dt_s: f64, cfg: &KalmanConfig) {
        let dt = dt_s.max(0.0);
        let mut f = Matrix6::<f64>::identity();
        for i in 0..3 {
            f[(i, i + 3)] = dt;
        }
        let mut q = Matrix6::<f64>::zeros();
        let (a, b, cc) = (dt.powi(3) / 3.0, dt.powi(2) / 2.0, dt);
        for (i, qa) in [cfg.accel_mps2, cfg.accel_mps2, cfg.angular_accel_radps2]
            .into_iter()
            .enumerate()
        {
            let q2 = qa * qa;
            q[(i, i)] = a * q2;
            q[(i, i + 3)] = b * q2;
            q[(i + 3, i)] = b * q2;
            q[(i + 3, i + 3)] = cc * q2;
        }
        self.x = f * self.x;
        self.x[2] = wrap_angle(self.x[2]);
        self.p = f * self.p * f.transpose() + q;
    }

    /// Lets the velocity relax towards rest by `factor` (in [0, 1]), its
    /// covariance with it (x ← D x, P ← D P D, D = diag(1, 1, 1, f, f, f)).
    ///
    /// Beyond the paper, whose linear model keeps the velocity until a
    /// match corrects it: with no odometry and every match rejected (a
    /// standing robot in dense fog, whose fused scan keeps a few dozen
    /// points), the last speed an early match gave would carry the pose
    /// away without bound, and every hazard with it. Relaxing by
    /// e^(−dt/τ) per rejected scan (a mean-reverting velocity, Singer's
    /// manoeuvre model) bounds that drift to about speed × τ.
    pub fn decay_velocity(&mut self, factor: f64) {
        let f = if factor.is_finite() {
            factor.clamp(0.0, 1.0)
        } else {
            1.0
        };
        let d = |i: usize| if i >= 3 { f } else { 1.0 };
        for i in 3..6 {
            self.x[i] *= f;
        }
        for i in 0..6 {
            for j in 0..6 {
                self.p[(i, j)] *= d(i) * d(j);
            }
        }
    }

    /// The Mahalanobis distance² of a measurement, without taking it.
    pub fn innovation_chi2(&self, z: &Pose, r: &Matrix3<f64>) -> f64 {
        let (y, s) = self.innovation(z, r);
        s.try_inverse()
            .map_or(f64::INFINITY, |si| (y.transpose() * si * y)[(0, 0)])
    }

    fn innovation(&self, z: &Pose, r: &Matrix3<f64>) -> (Vector3<f64>, Matrix3<f64>) {
        let y = Vector3::new(
            z.x - self.x[0],
            z.y - self.x[1],
            wrap_angle(z.yaw - self.x[2]),
        );
        let s = self.p.fixed_view::<3, 3>(0, 0).into_owned() + r;
        (y, s)
    }

    /// Takes the registered pose `z` with covariance `r`, unless its
    /// innovation fails the gate.
    pub fn update(
        &mut self,
        z: &Pose,
        r: &Matrix3<f64>,
        cfg: &KalmanConfig,
    ) -> Result<f64, Rejected> {
        let (y, s) = self.innovation(z, r);
        let Some(si) = s.try_inverse() else {
            return Err(Rejected {
                chi2: f64::INFINITY,
            });
        };
        let chi2 = (y.transpose() * si * y)[(0, 0)];
        // NaN fails the gate too.
        if chi2.is_nan() || chi2 > cfg.gate_chi2 {
            return Err(Rejected { chi2 });
        }
        let h = Matrix3x6::<f64>::identity();
        let k = self.p * h.transpose() * si;
        self.x += k * y;
        self.x[2] = wrap_angle(self.x[2]);
        let i_kh = Matrix6::<f64>::identity() - k * h;
        // Joseph form: stays symmetric and positive.
        self.p = i_kh * self.p * i_kh.transpose() + k * r * k.transpose();
        Ok(chi2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_decayed_velocity_bounds_the_drift_of_unconfirmed_predictions() {
        let cfg = KalmanConfig::default();
        let mut kf = Kalman::new(Pose::default());
        kf.x[3] = 0.3;
        let tau = 0.5;
        for _ in 0..100 {
            kf.predict_constant_velocity(0.1, &cfg);
            kf.decay_velocity((-0.1f64 / tau).exp());
        }
        // 10 s at 0.3 m/s would be 3 m; relaxing, the steps sum to
        // v dt / (1 − e^(−dt/τ)) ≈ v (τ + dt/2) = 0.165 m.
        let x = kf.pose().x;
        let bound = 0.3 * 0.1 / (1.0 - (-0.1f64 / tau).exp());
        assert!(x > 0.1 && x <= bound + 1e-9, "{x} > {bound}");
        assert!(kf.velocity()[0].abs() < 1e-9);
        let p = kf.pose_covariance();
        assert!(p[(0, 0)].is_finite() && p[(0, 0)] > 0.0);
        // Not finite: nothing changes.
        kf.x[3] = 1.0;
        kf.decay_velocity(f64::NAN);
        assert_eq!(kf.velocity()[0], 1.0);
    }

    #[test]
    fn without_odometry_the_prediction_keeps_the_velocity() {
        let cfg = KalmanConfig::default();
        let mut kf = Kalman::new(Pose::default());
        let r = Matrix3::from_diagonal(&Vector3::new(1e-4, 1e-4, 1e-5));
        // Measurements of a robot moving at 0.5 m/s along x, turning 0.1 rad/s.
        for k in 1..=20 {
            let t = k as f64 * 0.1;
            kf.predict_constant_velocity(0.1, &cfg);
            kf.update(&Pose::new(0.5 * t, 0.0, 0.1 * t), &r, &cfg)
                .expect("consistent measurements pass the gate");
        }
        let v = kf.velocity();
        assert!((v[0] - 0.5).abs() < 0.05, "{v:?}");
        assert!((v[2] - 0.1).abs() < 0.02, "{v:?}");
        // One second of prediction alone continues the motion.
        for _ in 0..10 {
            kf.predict_constant_velocity(0.1, &cfg);
        }
        let p = kf.pose();
        assert!((p.x - 1.5).abs() < 0.06, "{p:?}");
        assert!((p.yaw - 0.3).abs() < 0.03, "{p:?}");
        // And its uncertainty has grown.
        assert!(kf.pose_covariance()[(0, 0)] > 1e-4);
    }

    #[test]
    fn odometry_prediction_composes_in_the_robot_frame() {
        let cfg = KalmanConfig::default();
        let mut kf = Kalman::new(Pose::new(1.0, 1.0, std::f64::consts::FRAC_PI_2));
        kf.predict_odometry(0.5, &Pose::new(1.0, 0.0, 0.0), &cfg);
        let p = kf.pose();
        assert!(
            (p.x - 1.0).abs() < 1e-9 && (p.y - 2.0).abs() < 1e-9,
            "{p:?}"
        );
        assert!((kf.velocity()[1] - 2.0).abs() < 1e-9);
    }

    #[test]
    fn an_outlying_measurement_is_rejected() {
        let cfg = KalmanConfig::default();
        let mut kf = Kalman::new(Pose::default());
        kf.predict_odometry(0.1, &Pose::new(0.1, 0.0, 0.0), &cfg);
        let r = Matrix3::from_diagonal(&Vector3::new(1e-4, 1e-4, 1e-5));
        let before = kf.pose();
        let err = kf.update(&Pose::new(2.0, 0.0, 0.0), &r, &cfg);
        assert!(err.is_err());
        assert_eq!(kf.pose(), before);
        assert!(kf.update(&Pose::new(0.11, 0.0, 0.0), &r, &cfg).is_ok());
    }
}
