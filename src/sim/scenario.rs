//! Scenario files (config/scenarios/*.toml): the floor plan, the robot's
//! trajectory, heat sources, doors, fog and smoke, gas, Wi-Fi, and the
//! sensors' mounting and intrinsics. Every table has `deny_unknown_fields`.

use std::path::Path;

use serde::{Deserialize, Serialize};

/// A whole scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name, for logs and ground truth.
    pub name: String,
    /// Default seed (`--seed` overrides).
    #[serde(default = "one")]
    pub seed: u64,
    /// Default duration (`--duration-s` overrides).
    #[serde(default = "ten")]
    pub duration_s: f64,
    /// Temperature of surfaces that are not heat sources.
    #[serde(default = "twenty")]
    pub ambient_c: f64,
    /// Ceiling height (the floor is z = 0).
    #[serde(default = "three")]
    pub ceiling_m: f64,
    /// Wall segments.
    #[serde(default)]
    pub walls: Vec<Wall>,
    /// Boxes (furniture, the metal cupboard).
    #[serde(default)]
    pub boxes: Vec<BoxObstacle>,
    /// Doors: rectangles in a wall plane, with a vertical gradient.
    #[serde(default)]
    pub doors: Vec<Door>,
    /// Heated targets and people (vertical cylinders).
    #[serde(default)]
    pub heat_sources: Vec<HeatSource>,
    /// Fog or smoke volumes.
    #[serde(default)]
    pub fog: Vec<Fog>,
    /// Gas sources.
    #[serde(default)]
    pub gas: Vec<GasSource>,
    /// Parameters of the gas advection-diffusion model.
    #[serde(default)]
    pub gas_model: GasModel,
    /// The Wi-Fi access point.
    #[serde(default)]
    pub wifi: Option<Wifi>,
    /// How the robot moves.
    pub robot: Robot,
    /// Sensor mounting and intrinsics.
    #[serde(default)]
    pub sensors: Sensors,
}

fn one() -> u64 {
    1
}
fn ten() -> f64 {
    10.0
}
fn twenty() -> f64 {
    20.0
}
fn three() -> f64 {
    3.0
}

/// A vertical wall from `from` to `to` (metres, map frame).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Wall {
    /// Start.
    pub from: [f64; 2],
    /// End.
    pub to: [f64; 2],
    /// Surface temperature (default: ambient).
    #[serde(default)]
    pub temperature_c: Option<f64>,
}

/// An axis-aligned box standing on the floor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxObstacle {
    /// Name.
    pub name: String,
    /// Centre of the footprint.
    pub center: [f64; 2],
    /// Size x, y, z.
    pub size: [f64; 3],
    /// Surface temperature (default: ambient).
    #[serde(default)]
    pub temperature_c: Option<f64>,
}

/// A door: a vertical rectangle from `from` to `to`, `height_m` tall,
/// whose temperature goes linearly from `bottom_c` to `top_c`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Door {
    /// Name.
    pub name: String,
    /// One edge on the floor.
    pub from: [f64; 2],
    /// The other edge.
    pub to: [f64; 2],
    /// Height.
    pub height_m: f64,
    /// Temperature at the top.
    pub top_c: f64,
    /// Temperature at the bottom.
    pub bottom_c: f64,
    /// Temperature rise per second (a heating door).
    #[serde(default)]
    pub rise_c_per_s: f64,
}

/// A heated target or a person: a vertical cylinder standing on the
/// floor, or a sphere (a warm shape that is not rectangular in the thermal
/// image, like the second contour of the deliverable's Fig. 11).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeatSource {
    /// Name.
    pub name: String,
    /// Position of the axis (cylinder) or of the centre (sphere).
    pub center: [f64; 2],
    /// Radius.
    pub radius_m: f64,
    /// Height of the top: the cylinder stands on the floor; the sphere's
    /// centre is `radius_m` below this.
    pub height_m: f64,
    /// Surface temperature.
    pub temperature_c: f64,
    /// The shape.
    #[serde(default)]
    pub shape: HeatShape,
}

/// Shape of a heat source.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HeatShape {
    /// A vertical cylinder from the floor to `height_m`.
    #[default]
    Cylinder,
    /// A sphere whose top is at `height_m`.
    Sphere,
}

impl HeatSource {
    /// The centre of the source's volume, which is where a hotspot detector
    /// should put it.
    pub fn centroid(&self) -> [f64; 3] {
        let z = match self.shape {
            HeatShape::Cylinder => self.height_m / 2.0,
            HeatShape::Sphere => self.height_m - self.radius_m,
        };
        [self.center[0], self.center[1], z]
    }
}

/// An axis-aligned fog/smoke volume.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fog {
    /// Centre at t = 0.
    pub center: [f64; 3],
    /// Size x, y, z.
    pub size: [f64; 3],
    /// Optical extinction for the LiDAR, 1/m (dense fog: 0.5–2).
    pub density: f64,
    /// Drift (or rise) velocity, m/s.
    #[serde(default)]
    pub velocity: [f64; 3],
    /// Time the volume appears.
    #[serde(default)]
    pub start_s: f64,
    /// Puffs: the volume starts over from `center` every `period_s` (smoke
    /// that keeps rising from a source), if set.
    #[serde(default)]
    pub period_s: Option<f64>,
}

/// A gas source for the advection-diffusion model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GasSource {
    /// Species (must be configured in `[monitors.gas]` to raise hazards).
    pub species: String,
    /// Where.
    pub position: [f64; 2],
    /// Emission, ppm·m²/s (2D model).
    pub rate: f64,
    /// Time the source starts emitting.
    #[serde(default)]
    pub start_s: f64,
}

/// `[gas_model]`: a 2D advection-diffusion model over the floor plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GasModel {
    /// Grid cell size.
    pub cell_m: f64,
    /// (Turbulent) diffusivity, m²/s; indoor air mixes at 0.01–0.1.
    pub diffusivity_m2_s: f64,
    /// A uniform air flow (draught), m/s.
    pub wind_mps: [f64; 2],
    /// First-order loss (ventilation), 1/s.
    pub decay_per_s: f64,
}

impl Default for GasModel {
    fn default() -> Self {
        GasModel {
            cell_m: 0.25,
            diffusivity_m2_s: 0.05,
            wind_mps: [0.0, 0.0],
            decay_per_s: 0.0,
        }
    }
}

/// Wi-Fi access point with a log-distance path-loss model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Wifi {
    /// Position.
    pub position: [f64; 2],
    /// Level at 1 m.
    pub level_at_1m_dbm: f64,
    /// Path-loss exponent (2 free space, 3 indoors).
    pub exponent: f64,
    /// Loss per wall crossed.
    pub wall_loss_db: f64,
}

/// The robot's motion: waypoints at a constant speed, or circles.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Robot {
    /// Waypoints (x, y); the robot drives through them and loops back.
    #[serde(default)]
    pub waypoints: Vec<[f64; 2]>,
    /// Circle centre (instead of waypoints).
    #[serde(default)]
    pub circle_center: Option<[f64; 2]>,
    /// Circle radius.
    #[serde(default)]
    pub circle_radius_m: f64,
    /// Speed.
    pub speed_mps: f64,
    /// At a waypoint the robot stops and turns on the spot at this rate
    /// towards the next one, degrees per second (0: at once).
    #[serde(default = "default_turn_rate_dps")]
    pub turn_rate_dps: f64,
    /// Odometry noise (standard deviation per metre travelled).
    #[serde(default)]
    pub odometry_noise: f64,
}

fn default_turn_rate_dps() -> f64 {
    45.0
}

/// A sensor's pose on the robot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Mount {
    /// Forward of the robot centre.
    #[serde(default)]
    pub x: f64,
    /// Left.
    #[serde(default)]
    pub y: f64,
    /// Height above the floor.
    pub z: f64,
    /// Yaw relative to the robot, degrees.
    #[serde(default)]
    pub yaw_deg: f64,
    /// Pitch (positive down), degrees.
    #[serde(default)]
    pub pitch_deg: f64,
}

impl Mount {
    /// The mount's pose on the robot (its plane part).
    pub fn pose(&self) -> crate::pose::Pose {
        crate::pose::Pose::new(self.x, self.y, self.yaw_deg.to_radians())
    }
}

/// All sensors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Sensors {
    /// VLP-16.
    pub lidar: LidarSim,
    /// MPR.
    pub radar: RadarSim,
    /// Thermal camera.
    pub thermal: ThermalSim,
}

/// VLP-16 model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LidarSim {
    /// Mount.
    pub mount: Mount,
    /// Motor speed.
    pub rpm: f64,
    /// Range noise (standard deviation).
    pub range_noise_m: f64,
    /// Type I: chance per metre inside fog, per unit density, of an early
    /// echo from the aerosol.
    pub type_i_per_m: f64,
    /// Type II: no echo when the two-way transmittance drops below this.
    pub type_ii_transmittance: f64,
}

impl Default for LidarSim {
    fn default() -> Self {
        LidarSim {
            mount: Mount {
                x: 0.1,
                y: 0.0,
                z: 0.6,
                yaw_deg: 0.0,
                pitch_deg: 0.0,
            },
            rpm: 600.0,
            range_noise_m: 0.01,
            type_i_per_m: 0.35,
            type_ii_transmittance: 0.05,
        }
    }
}

/// MPR model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RadarSim {
    /// Mount.
    pub mount: Mount,
    /// Sweeps per second.
    pub sweep_rate_hz: f64,
    /// Range noise (standard deviation).
    pub range_noise_m: f64,
    /// Full width of a beam: each beam reports the nearest echo within it.
    #[serde(default = "two")]
    pub beam_width_deg: f64,
}

fn two() -> f64 {
    2.0
}

impl Default for RadarSim {
    fn default() -> Self {
        RadarSim {
            mount: Mount {
                x: 0.2,
                y: 0.0,
                z: 0.45,
                yaw_deg: 0.0,
                pitch_deg: 0.0,
            },
            sweep_rate_hz: 2.5,
            range_noise_m: 0.05,
            beam_width_deg: 2.0,
        }
    }
}

/// Thermal camera model (FLIR A655sc: 640×480, 45°×34°).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ThermalSim {
    /// Mount.
    pub mount: Mount,
    /// Pixels.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Horizontal field of view.
    pub hfov_deg: f64,
    /// Frames per second.
    pub rate_hz: f64,
    /// Thermal attenuation by smoke relative to the optical density.
    pub smoke_attenuation: f64,
}

impl Default for ThermalSim {
    fn default() -> Self {
        ThermalSim {
            mount: Mount {
                x: 0.15,
                y: 0.0,
                z: 0.8,
                yaw_deg: 0.0,
                pitch_deg: 5.0,
            },
            width: 640,
            height: 480,
            hfov_deg: 45.0,
            rate_hz: 5.0,
            smoke_attenuation: 0.05,
        }
    }
}

impl Scenario {
    /// Reads a scenario file.
    pub fn load(path: &Path) -> anyhow::Result<Scenario> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        let s: Scenario =
            toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        anyhow::ensure!(
            !s.robot.waypoints.is_empty() || s.robot.circle_center.is_some(),
            "{}: robot needs waypoints or circle_center",
            path.display()
        );
        anyhow::ensure!(
            s.gas_model.cell_m > 0.01 && s.gas_model.diffusivity_m2_s >= 0.0,
            "{}: gas_model.cell_m must be > 0.01 and diffusivity_m2_s >= 0",
            path.display()
        );
        anyhow::ensure!(
            s.robot.speed_mps >= 0.0,
            "{}: robot.speed_mps must be >= 0",
            path.display()
        );
        Ok(s)
    }
}
