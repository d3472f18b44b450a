//! Sensor models: what the VLP-16, the MPR and the thermal camera would put
//! on the wire in the scenario (see docs/simulator.md for the models and
//! their parameters).

use bytes::BytesMut;
use mpr::device::{DeviceEncoder, SweepGeometry, synth_amplitudes};
use mpr::msg::Message;
use vlp16::packet::{BLOCKS, CHANNELS, LASERS};
use vlp16::{Model, PacketEncoder, ReturnMode};

use super::scenario::{Mount, Scenario};
use super::scene::Scene;
use crate::pose::{Pose, wrap_angle};

/// The robot's pose at time `t`.
pub fn pose_at(s: &Scenario, t: f64) -> Pose {
    let r = &s.robot;
    if let Some(c) = r.circle_center {
        let rad = r.circle_radius_m.max(1e-6);
        let a = r.speed_mps * t / rad;
        // Counter-clockwise, facing along the tangent.
        return Pose {
            x: c[0] + rad * a.cos(),
            y: c[1] + rad * a.sin(),
            yaw: a + std::f64::consts::FRAC_PI_2,
        };
    }
    let w = &r.waypoints;
    if w.len() < 2 || r.speed_mps <= 0.0 {
        let p = w.first().copied().unwrap_or([0.0, 0.0]);
        return Pose {
            x: p[0],
            y: p[1],
            yaw: 0.0,
        };
    }
    // A lap: drive segment 0, turn on the spot towards segment 1, drive
    // it, …, turn back towards segment 0. A robot cannot change heading
    // in an instant; one that did would mix two headings in one LiDAR
    // rotation and smear every camera frame across the turn.
    let n = w.len();
    let seg = |i: usize| (w[i % n], w[(i + 1) % n]);
    let len = |(a, b): ([f64; 2], [f64; 2])| (b[0] - a[0]).hypot(b[1] - a[1]);
    let heading = |(a, b): ([f64; 2], [f64; 2])| (b[1] - a[1]).atan2(b[0] - a[0]);
    let turn_rate = r.turn_rate_dps.to_radians();
    let turn_s = |i: usize| {
        if turn_rate > 0.0 {
            wrap_angle(heading(seg(i + 1)) - heading(seg(i))).abs() / turn_rate
        } else {
            0.0
        }
    };
    let lap: f64 = (0..n).map(|i| len(seg(i)) / r.speed_mps + turn_s(i)).sum();
    let mut left = t.rem_euclid(lap.max(1e-9));
    for i in 0..n {
        let (a, b) = seg(i);
        let drive = len((a, b)) / r.speed_mps;
        if left <= drive {
            let f = if drive > 0.0 { left / drive } else { 0.0 };
            return Pose::new(
                a[0] + f * (b[0] - a[0]),
                a[1] + f * (b[1] - a[1]),
                heading((a, b)),
            );
        }
        left -= drive;
        let turn = turn_s(i);
        if left <= turn || i == n - 1 {
            let (h0, h1) = (heading(seg(i)), heading(seg(i + 1)));
            let f = if turn > 0.0 {
                (left / turn).min(1.0)
            } else {
                1.0
            };
            return Pose::new(b[0], b[1], wrap_angle(h0 + wrap_angle(h1 - h0) * f));
        }
        left -= turn;
    }
    Pose::new(w[0][0], w[0][1], 0.0)
}

/// Wheel odometry: the true motion between two updates, in the robot's
/// frame, with Gaussian noise on the forward, lateral and heading
/// increments whose standard deviation is `robot.odometry_noise` ×
/// √(distance travelled) (m or rad: a random walk per metre), integrated
/// from the true start pose. Deterministic for a seed.
pub struct Odometry {
    rng: fastrand::Rng,
    noise: f64,
    last: Option<Pose>,
    est: Pose,
}

impl Odometry {
    /// Odometry for scenario `s` with its own RNG stream.
    pub fn new(s: &Scenario, seed: u64) -> Odometry {
        Odometry {
            rng: fastrand::Rng::with_seed(seed ^ 0x0D0_4E7E),
            noise: s.robot.odometry_noise,
            last: None,
            est: pose_at(s, 0.0),
        }
    }

    /// The odometry estimate once the robot has reached `truth`.
    pub fn update(&mut self, truth: &Pose) -> Pose {
        let Some(last) = self.last.replace(*truth) else {
            self.est = *truth;
            return self.est;
        };
        // The true increment in the previous pose's frame.
        let Pose {
            x: fwd,
            y: lat,
            yaw: turn,
        } = truth.relative_to(&last);
        let sigma = self.noise * fwd.hypot(lat).sqrt();
        let (fwd, lat, turn) = if sigma > 0.0 {
            let mut n = || gauss(&mut self.rng) * sigma;
            (fwd + n(), lat + n(), turn + n())
        } else {
            (fwd, lat, turn)
        };
        self.est = self.est.compose(&Pose::new(fwd, lat, turn));
        self.est
    }
}

/// Sensor origin and yaw in the map frame.
pub fn sensor_pose(p: &Pose, m: &Mount) -> ([f64; 3], f64) {
    let o = p.compose(&m.pose());
    ([o.x, o.y, m.z], o.yaw)
}

/// Ground truth of one LiDAR rotation (cut at 0°, block granularity, as
/// the driver cuts).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct RotationTruth {
    /// Index of the first data packet.
    pub first_packet: usize,
    /// Time of the first packet, s.
    pub t_s: f64,
    /// Returns in the rotation.
    pub returns: u64,
    /// Type I returns: echoes from the aerosol, [packet, block, channel].
    pub fog_returns: Vec<[u32; 3]>,
    /// Type II: rays that would have hit something but got no echo.
    pub type_ii: u64,
    /// Rays that crossed fog before their target.
    pub rays_in_fog: u64,
    /// Expected Type I count from the model (sum of probabilities).
    pub expected_type_i: f64,
}

/// Simulated VLP-16 stream.
pub struct LidarSim<'a> {
    s: &'a Scenario,
    scene: Scene<'a>,
    rng: fastrand::Rng,
    enc: PacketEncoder,
    elev: [(f64, f64); LASERS],
    /// Packets emitted so far.
    pub packets: usize,
    /// Ground truth, one entry per rotation (the newest `truth_window`).
    pub rotations: Vec<RotationTruth>,
    /// How many rotations of ground truth to keep: unbounded for `eval`
    /// and `hazardd sim`, which score or write all of it; the daemon's sim
    /// source never reads it and keeps one (the rotation being filled).
    truth_window: usize,
    last_block_az: Option<u16>,
    fog: Vec<(f64, f64, f64)>,
    /// The scene's objects the current packet's rays may hit.
    kept: Vec<super::scene::Surface>,
}

/// Packet period, µs.
pub const PACKET_US: f64 = vlp16::decode::PACKET_US_SINGLE;

impl<'a> LidarSim<'a> {
    /// A stream for scenario `s` with its own RNG stream.
    pub fn new(s: &'a Scenario, seed: u64) -> LidarSim<'a> {
        let el = Model::Vlp16.elevations_deg();
        LidarSim {
            s,
            scene: Scene::new(s),
            rng: fastrand::Rng::with_seed(seed ^ 0x11DA_5EED),
            enc: PacketEncoder::new(ReturnMode::Strongest, 0x22),
            elev: std::array::from_fn(|i| (el[i].to_radians().cos(), el[i].to_radians().sin())),
            packets: 0,
            rotations: Vec::new(),
            truth_window: usize::MAX,
            last_block_az: None,
            fog: Vec::new(),
            kept: Vec::new(),
        }
    }

    /// Keeps only the newest `n` rotations of ground truth (at least the
    /// one being filled): a stream that runs for days must not grow.
    pub fn keep_truth(mut self, n: usize) -> Self {
        self.truth_window = n.max(1);
        self
    }

    /// Builds packet number `self.packets` (at t = n × 1327.104 µs).
    pub fn next_packet(&mut self) -> (f64, &[u8; 1206]) {
        let scenario: &'a Scenario = self.s;
        let l = &scenario.sensors.lidar;
        let k = self.packets;
        let t0 = k as f64 * PACKET_US * 1e-6;
        let deg_per_us = l.rpm * 6.0 * 1e-6;
        let pose = pose_at(self.s, t0);
        let (origin, yaw) = sensor_pose(&pose, &l.mount);
        self.enc.clear_channels();
        self.enc
            .set_timestamp(((t0 * 1e6) as u64 % 3_600_000_000) as u32);
        // Every ray's bearing first, to cull the scene once per packet (the
        // packet spans about 5° of azimuth).
        let mut az_raw = [0u16; BLOCKS];
        let mut bearing = [[0.0f64; CHANNELS]; BLOCKS];
        for b in 0..BLOCKS {
            let tb = t0 * 1e6 + b as f64 * vlp16::decode::BLOCK_US as f64;
            let az_b = (tb * deg_per_us * 100.0).rem_euclid(36000.0);
            az_raw[b] = (az_b.round() as u32 % 36000) as u16;
            for (c, out) in bearing[b].iter_mut().enumerate() {
                let tau = vlp16::decode::FIRING_US as f64 * (c % LASERS) as f64
                    + vlp16::decode::SEQUENCE_US as f64 * (c / LASERS) as f64;
                // Clockwise from the sensor's forward axis (VLP-16 azimuth),
                // so counter-clockwise yaw in the map is yaw − azimuth.
                let az = (az_raw[b] as f64 + tau * deg_per_us * 100.0) * 0.01;
                *out = yaw - az.to_radians();
            }
        }
        let (first, last) = (bearing[0][0], bearing[BLOCKS - 1][CHANNELS - 1]);
        let span = wrap_angle(last - first);
        let mut kept = std::mem::take(&mut self.kept);
        // The robot moves under a millimetre during a packet: 1° of margin.
        self.scene.cull(
            origin,
            first + span / 2.0,
            span.abs() / 2.0,
            0.0175,
            &mut kept,
        );
        for b in 0..BLOCKS {
            if self.last_block_az.is_none_or(|prev| az_raw[b] < prev) {
                if self.rotations.len() >= self.truth_window {
                    let excess = self.rotations.len() + 1 - self.truth_window;
                    self.rotations.drain(..excess);
                }
                self.rotations.push(RotationTruth {
                    first_packet: k,
                    t_s: t0,
                    ..Default::default()
                });
            }
            self.last_block_az = Some(az_raw[b]);
            self.enc.set_azimuth(b, az_raw[b]);
            for (c, a) in bearing[b].iter().enumerate() {
                let (sa, ca) = a.sin_cos();
                let (ce, se) = self.elev[c % LASERS];
                let d = [ce * ca, ce * sa, se];
                let hit = self
                    .scene
                    .cast_among(origin, d, 130.0, kept.iter().copied());
                let (dist, refl) = self.ray(hit, origin, d, t0, [k as u32, b as u32, c as u32]);
                if let Some(r) = dist
                    && r < 130.0
                {
                    self.enc.set_channel(b, c, (r / 0.002 + 0.5) as u16, refl);
                }
            }
        }
        self.kept = kept;
        self.packets += 1;
        (t0, self.enc.bytes())
    }

    /// Fog effects and noise on one ray's hit; `at` is [packet, block,
    /// channel] for the ground truth.
    fn ray(
        &mut self,
        hit: Option<super::scene::Hit>,
        o: [f64; 3],
        d: [f64; 3],
        t: f64,
        at: [u32; 3],
    ) -> (Option<f64>, u8) {
        let scenario: &'a Scenario = self.s;
        let l = &scenario.sensors.lidar;
        let Some(hit) = hit else {
            return (None, 0);
        };
        self.scene.fog_segments(o, d, hit.t, t, &mut self.fog);
        let Some(rot) = self.rotations.last_mut() else {
            return (None, 0);
        };
        if !self.fog.is_empty() {
            rot.rays_in_fog += 1;
            // Type I: the first aerosol echo along the in-fog segments,
            // exponentially distributed with rate type_i_per_m × density.
            let mut p_none = 1.0;
            let mut echo = None;
            let mut optical = 0.0;
            self.fog.sort_by(|a, b| a.0.total_cmp(&b.0));
            for &(a, e, dens) in &self.fog {
                let lambda = l.type_i_per_m * dens;
                // P(no echo in this segment); the echo distance
                // x = −ln u / λ falls inside it exactly when u > p_seg.
                let p_seg = (-lambda * (e - a)).exp();
                p_none *= p_seg;
                optical += dens * (e - a);
                if echo.is_none() {
                    let u = self.rng.f64().max(1e-12);
                    if u > p_seg {
                        echo = Some(a + -u.ln() / lambda.max(1e-12));
                    }
                }
            }
            rot.expected_type_i += 1.0 - p_none;
            if let Some(r) = echo {
                rot.returns += 1;
                rot.fog_returns.push(at);
                return (Some(r), 2);
            }
            // Type II: too little light comes back (two-way transmittance).
            // exp(−2·optical) < T, without the exp.
            if optical > -0.5 * l.type_ii_transmittance.ln() {
                rot.type_ii += 1;
                return (None, 0);
            }
        }
        rot.returns += 1;
        let noise = gauss(&mut self.rng) * l.range_noise_m;
        let refl = match hit.surface {
            super::scene::Surface::Box(_) => 90, // the metal cupboard
            super::scene::Surface::Heat(_) => 60,
            _ => 30,
        };
        (Some((hit.t + noise).max(0.0)), refl)
    }
}

/// A standard normal sample (Box–Muller).
pub fn gauss(rng: &mut fastrand::Rng) -> f64 {
    let u1 = rng.f64().max(1e-12);
    let u2 = rng.f64();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// A VLP-16 position packet with a valid GPRMC sentence and PPS locked.
pub fn position_packet(t_s: f64, out: &mut [u8; 512]) {
    out.fill(0);
    let us = (t_s * 1e6) as u64 % 3_600_000_000;
    out[198..202].copy_from_slice(&(us as u32).to_le_bytes());
    out[202] = 2;
    let secs = 8.0 * 3600.0 + t_s;
    let (h, m, s) = (
        (secs / 3600.0) as u32 % 24,
        (secs / 60.0) as u32 % 60,
        secs % 60.0,
    );
    let body = format!("GPRMC,{h:02}{m:02}{s:05.2},A,5130.000,N,00728.000,E,0.0,0.0,131226,,,A");
    let sum = body.bytes().fold(0u8, |a, b| a ^ b);
    let line = format!("${body}*{sum:02X}\r\n");
    let n = line.len().min(300);
    out[206..206 + n].copy_from_slice(&line.as_bytes()[..n]);
}

/// Simulated MPR sweeps (unaffected by fog).
pub struct RadarSim<'a> {
    s: &'a Scenario,
    scene: Scene<'a>,
    rng: fastrand::Rng,
    dev: DeviceEncoder,
    geom: SweepGeometry,
    amps: Vec<u8>,
    targets: Vec<Option<f32>>,
}

impl<'a> RadarSim<'a> {
    /// A radar for scenario `s`.
    pub fn new(s: &'a Scenario, seed: u64) -> RadarSim<'a> {
        RadarSim {
            s,
            scene: Scene::new(s),
            rng: fastrand::Rng::with_seed(seed ^ 0x0ADA_5EED),
            dev: DeviceEncoder::new(),
            geom: SweepGeometry::default(),
            amps: Vec::new(),
            targets: Vec::new(),
        }
    }

    /// Appends sweep `k` (and a STATUS frame) to `out`.
    pub fn sweep(&mut self, k: usize, out: &mut BytesMut) {
        let scenario: &'a Scenario = self.s;
        let r = &scenario.sensors.radar;
        let t = k as f64 / r.sweep_rate_hz;
        // The sweep takes a whole period; cast from the pose half way
        // through it (the device sends the sweep once it is complete).
        let pose = pose_at(self.s, t + 0.5 / r.sweep_rate_hz);
        let (o, yaw) = sensor_pose(&pose, &r.mount);
        let g = self.geom;
        self.targets.clear();
        // A beam is as wide as `beam_width_deg` and reports its nearest
        // echo: a narrow object anywhere in the beam shows at its range
        // (the radar's coarse angular resolution), sampled by sub-rays.
        const SUB_RAYS: usize = 7;
        let half = r.beam_width_deg.to_radians() / 2.0;
        for a in 0..g.n_angles {
            let ang = g.angle0_rad as f64 + g.dangle_rad as f64 * a as f64;
            let hit = (0..SUB_RAYS)
                .filter_map(|i| {
                    let f = i as f64 / (SUB_RAYS - 1) as f64 * 2.0 - 1.0;
                    let w = yaw + ang + f * half;
                    self.scene.cast(o, [w.cos(), w.sin(), 0.0], 15.0)
                })
                .min_by(|a, b| a.t.total_cmp(&b.t));
            self.targets.push(
                hit.map(|h| (h.t + gauss(&mut self.rng) * r.range_noise_m).clamp(0.2, 15.0) as f32),
            );
        }
        synth_amplitudes(&g, &self.targets, 55.0, 6.0, &mut self.amps);
        let t_us = (t * 1e6) as u64;
        let period = (1e6 / r.sweep_rate_hz) as u64;
        self.dev.sweep(&g, t_us, t_us + period - 1, &self.amps, out);
        self.dev.message(
            &Message::Status {
                rf_temp_c: 35.0,
                board_temp_c: 33.0,
                motor_state: 2,
                sweep_rate_hz: r.sweep_rate_hz as f32,
                error_flags: 0,
            },
            out,
        );
    }
}

/// Wi-Fi level at a position: log-distance path loss plus a loss per wall
/// crossed between the access point and the robot.
pub fn wifi_dbm(s: &Scenario, x: f64, y: f64) -> Option<f64> {
    let w = s.wifi.as_ref()?;
    let d = ((x - w.position[0]).powi(2) + (y - w.position[1]).powi(2))
        .sqrt()
        .max(1.0);
    let walls = s
        .walls
        .iter()
        .filter(|wall| segments_cross(w.position, [x, y], wall.from, wall.to))
        .count();
    Some(w.level_at_1m_dbm - 10.0 * w.exponent * d.log10() - w.wall_loss_db * walls as f64)
}

/// Whether segments a–b and c–d cross (touching does not count).
pub(crate) fn segments_cross(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> bool {
    let cross = |o: [f64; 2], p: [f64; 2], q: [f64; 2]| {
        (p[0] - o[0]) * (q[1] - o[1]) - (p[1] - o[1]) * (q[0] - o[0])
    };
    let (d1, d2) = (cross(c, d, a), cross(c, d, b));
    let (d3, d4) = (cross(a, b, c), cross(a, b, d));
    d1 * d2 < 0.0 && d3 * d4 < 0.0
}
