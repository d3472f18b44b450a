//! What the pipeline must know of a simulated robot: the sensors' mounts
//! relative to the LiDAR's and the decoder geometry of the simulated
//! packets. `[perception] extrinsics_from_sim` and `hazardd eval` both take
//! them from here, so the daemon and the evaluation agree.

use vlp16::DecoderConfig;

use super::scenario::Scenario;
use crate::config::PerceptionConfig;

/// `base` with the scenario's extrinsics: the radar and camera mounts
/// relative to the LiDAR's, the robot's height band in the LiDAR frame
/// (0.1–1.8 m above the floor), the LiDAR mount on the robot and the
/// camera intrinsics of a pinhole with the scenario's field of view.
/// Everything else (thresholds, clustering, margins) stays `base`'s.
pub fn perception_config(s: &Scenario, base: &PerceptionConfig) -> PerceptionConfig {
    let (l, r, t) = (
        &s.sensors.lidar.mount,
        &s.sensors.radar.mount,
        &s.sensors.thermal,
    );
    let mut p = base.clone();
    p.virtual_scan.z_min_m = 0.1 - l.z as f32;
    p.virtual_scan.z_max_m = 1.8 - l.z as f32;
    p.fusion.radar_x_m = (r.x - l.x) as f32;
    p.fusion.radar_y_m = (r.y - l.y) as f32;
    p.fusion.radar_yaw_deg = (r.yaw_deg - l.yaw_deg) as f32;
    p.fusion.radar_z_m = (r.z - l.z) as f32;
    let f = (t.width as f64 / 2.0) / (t.hfov_deg.to_radians() / 2.0).tan();
    let c = &mut p.camera;
    c.fx = f;
    c.fy = f;
    c.cx = t.width as f64 / 2.0;
    c.cy = t.height as f64 / 2.0;
    c.position_m = [t.mount.x - l.x, t.mount.y - l.y, t.mount.z - l.z];
    c.yaw_deg = t.mount.yaw_deg - l.yaw_deg;
    c.pitch_deg = t.mount.pitch_deg;
    c.z_min_m = p.virtual_scan.z_min_m as f64;
    c.z_max_m = p.virtual_scan.z_max_m as f64;
    p.lidar_mount = [l.x, l.y, l.z, l.yaw_deg];
    p
}

/// The simulator's sensor geometry: no vertical offset (its beams start at
/// the optical centre).
pub fn sim_decoder() -> DecoderConfig {
    DecoderConfig {
        vertical_offset: false,
        ..Default::default()
    }
}
