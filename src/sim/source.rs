//! The simulator as the daemon's tasks take it: the one door from
//! `src/tasks` into `src/sim`. A task with `source = "sim"` gets here what
//! a live source gives it — VLP-16 packets, MPR bytes, radiometric frames,
//! odometry, gas readings — stepped by the task's clock, and nothing of
//! the simulator's models; so the tasks stay the daemon's, and the models
//! can change under them (or be swapped for a recording) without a task
//! knowing. Pacing, decoding and the hub stay in the tasks: past loading
//! the scenario file, this module does no I/O and keeps no time of its
//! own.

use std::path::Path;
use std::sync::Arc;

use bytes::BytesMut;

use super::camera::render_thermal;
use super::extrinsics::perception_config;
use super::gas::GasField;
use super::sensors::{LidarSim, Odometry, PACKET_US, RadarSim, pose_at, position_packet};
use crate::config::PerceptionConfig;
use crate::pose::Pose;

pub use super::scenario::Scenario;

/// The scenario file `path`, loaded (a source borrows it: it lives in the
/// task's frame and goes with it on a restart).
pub fn scenario(path: &Path) -> anyhow::Result<Scenario> {
    Scenario::load(path)
}

/// The robot's true pose at scenario time `t_s` in the scenario at
/// `path`: where the SLAM starts on the simulator.
pub fn start_pose(path: &Path, t_s: f64) -> anyhow::Result<Pose> {
    Ok(pose_at(&scenario(path)?, t_s))
}

/// `base` with the mounts and the camera of the scenario at `path`
/// (`[perception] extrinsics_from_sim`).
pub fn mounts(path: &Path, base: &PerceptionConfig) -> anyhow::Result<PerceptionConfig> {
    Ok(perception_config(&scenario(path)?, base))
}

/// Where the robot is when a position packet goes out (10 Hz): its true
/// pose and the odometry's.
#[derive(Debug, Clone, Copy)]
pub struct PoseTick {
    /// Scenario time, s.
    pub t_s: f64,
    /// The scenario's pose.
    pub truth: Pose,
    /// The drifting odometry's.
    pub odometry: Pose,
}

/// The simulated VLP-16 with the robot's odometry and gas sensor, packet
/// by packet.
pub struct Lidar<'s> {
    scenario: &'s Scenario,
    lidar: LidarSim<'s>,
    odometry: Odometry,
    gas: GasField,
    position: [u8; 512],
    next_position_s: f64,
    next_gas_s: f64,
}

impl<'s> Lidar<'s> {
    /// The sensors of `scenario`, with `seed` (the scenario's own if
    /// `None`); the ground truth of a rotation is not kept past it (a
    /// daemon runs for days).
    pub fn new(scenario: &'s Scenario, seed: Option<u64>) -> Lidar<'s> {
        let seed = seed.unwrap_or(scenario.seed);
        Lidar {
            scenario,
            lidar: LidarSim::new(scenario, seed).keep_truth(1),
            odometry: Odometry::new(scenario, seed),
            gas: GasField::new(scenario),
            position: [0; 512],
            next_position_s: 0.0,
            next_gas_s: 0.0,
        }
    }

    /// The scenario time of the next data packet, s.
    pub fn next_s(&self) -> f64 {
        self.lidar.packets as f64 * PACKET_US * 1e-6
    }

    /// The next data packet, as the sensor puts it on the wire.
    pub fn data(&mut self) -> &[u8; 1206] {
        self.lidar.next_packet().1
    }

    /// If a position packet is due at scenario time `t_s`: the packet and
    /// where the robot is.
    pub fn position(&mut self, t_s: f64) -> Option<(&[u8; 512], PoseTick)> {
        if t_s < self.next_position_s {
            return None;
        }
        self.next_position_s += 0.1;
        position_packet(t_s, &mut self.position);
        let truth = pose_at(self.scenario, t_s);
        let odometry = self.odometry.update(&truth);
        Some((
            &self.position,
            PoseTick {
                t_s,
                truth,
                odometry,
            },
        ))
    }

    /// If a gas reading is due at `tick` at `hz` (0: never): each
    /// species' concentration where the robot truly is, ppm.
    pub fn gas(&mut self, tick: &PoseTick, hz: f64) -> Option<Vec<(String, f64)>> {
        if hz <= 0.0 || tick.t_s < self.next_gas_s || self.gas.species.is_empty() {
            return None;
        }
        self.next_gas_s += 1.0 / hz;
        self.gas.advance_to(tick.t_s);
        let (x, y) = (tick.truth.x, tick.truth.y);
        Some(
            self.gas
                .species
                .iter()
                .map(|sp| (sp.clone(), self.gas.ppm(sp, x, y)))
                .collect(),
        )
    }
}

/// The simulated MPR radar's byte stream, sweep by sweep.
pub struct Radar<'s> {
    radar: RadarSim<'s>,
    sweep_rate_hz: f64,
}

impl<'s> Radar<'s> {
    /// The radar of `scenario`, with `seed` (the scenario's own if `None`).
    pub fn new(scenario: &'s Scenario, seed: Option<u64>) -> Radar<'s> {
        Radar {
            radar: RadarSim::new(scenario, seed.unwrap_or(scenario.seed)),
            sweep_rate_hz: scenario.sensors.radar.sweep_rate_hz,
        }
    }

    /// Sweeps a second.
    pub fn sweep_rate_hz(&self) -> f64 {
        self.sweep_rate_hz
    }

    /// Appends sweep `k`'s frames, as they come down the serial line, to
    /// `out`.
    pub fn sweep(&mut self, k: usize, out: &mut BytesMut) {
        self.radar.sweep(k, out);
    }
}

/// The simulated radiometric camera: frame size and rate, and frames;
/// cheap to clone (its scenario is shared), so a frame can be rendered
/// off the async workers.
#[derive(Clone)]
pub struct Thermal {
    scenario: Arc<Scenario>,
}

impl Thermal {
    /// The camera of the scenario file `path`.
    pub fn load(path: &Path) -> anyhow::Result<Thermal> {
        Ok(Thermal {
            scenario: Arc::new(scenario(path)?),
        })
    }

    /// Frames a second (at least 0.1).
    pub fn rate_hz(&self) -> f64 {
        self.scenario.sensors.thermal.rate_hz.max(0.1)
    }

    /// Width and height, pixels.
    pub fn size(&self) -> (u32, u32) {
        let th = &self.scenario.sensors.thermal;
        (th.width, th.height)
    }

    /// The frame at scenario time `t_s`, centikelvin per pixel, unstamped
    /// (CPU work: a task renders it off its async workers).
    pub fn frame(&self, t_s: f64) -> thermal::ThermalFrame {
        let (w, h) = self.size();
        let r = render_thermal(&self.scenario, t_s);
        thermal::ThermalFrame::from_centikelvin(w, h, &r.centikelvin)
    }
}
