//! The daemon's configuration: one TOML file, every table with
//! `deny_unknown_fields`, units in key names, defaults for every key.
//!
//! Keys are hot-reloadable unless listed in [`RESTART_ONLY`]; `SIGHUP`
//! re-reads the file (see [`reload`]).

use std::fmt;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

pub use crate::config_reload::{RESTART_ONLY, ReloadOutcome, is_restart_only, reload};
pub use validate::locate_key;

mod load;
mod validate;

pub use load::MAX_CONFIG_BYTES;

/// The whole configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Identity of this robot.
    pub robot: RobotConfig,
    /// Process-level settings.
    pub daemon: DaemonConfig,
    /// The operator station's TCP feed.
    pub feed: FeedConfig,
    /// The durable hazard log.
    pub hazard_log: HazardLogConfig,
    /// Detection → hazard lifecycle parameters.
    pub tracker: TrackerConfig,
    /// Low-level monitors (deliverable section 3.1).
    pub monitors: MonitorsConfig,
    /// The Velodyne VLP-16.
    pub lidar: LidarConfig,
    /// The MPR radar.
    pub radar: RadarConfig,
    /// The in-process simulator behind `source = "sim"`.
    pub sim: SimConfig,
    /// The thermal camera.
    pub thermal: ThermalConfig,
    /// The perception pipeline (paper section II).
    pub perception: PerceptionConfig,
    /// The 2D SLAM on the fused scan (paper section II-A).
    pub slam: crate::pipeline::slam::SlamConfig,
    /// The multi-layer hazard map (deliverable section 3.2).
    pub map: crate::pipeline::map::MapConfig,
    /// The diffusion prediction of the map's layers (deliverable 3.4).
    pub predict: crate::pipeline::predict::config::PredictConfig,
    /// MCAP recordings of raw and processed data.
    pub record: crate::record::RecordConfig,
    /// The Foxglove WebSocket live view.
    pub viz: crate::viz::VizConfig,
}

/// Where thermal frames come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ThermalSource {
    /// A GigE Vision camera (FLIR A655sc).
    Gige,
    /// The wire-level simulator (`[sim]`).
    Sim,
}

/// `[thermal]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ThermalConfig {
    /// Off on machines without the camera.
    pub enabled: bool,
    /// `gige` or `sim`.
    pub source: ThermalSource,
    /// GigE Vision camera address (port 3956).
    pub address: String,
    /// Image size asked for.
    pub width: u32,
    /// See `width`.
    pub height: u32,
    /// No frame for this long: `sensor_lost`.
    pub timeout_ms: u64,
}

impl Default for ThermalConfig {
    fn default() -> Self {
        ThermalConfig {
            enabled: false,
            source: ThermalSource::Gige,
            address: "192.168.2.10:3956".into(),
            width: 640,
            height: 480,
            timeout_ms: 2000,
        }
    }
}

/// `[perception]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PerceptionConfig {
    /// Off: no pipeline (the drivers still run).
    pub enabled: bool,
    /// Take the radar and camera extrinsics and the LiDAR mount from the
    /// `[sim]` scenario (when the sensors are simulated).
    pub extrinsics_from_sim: bool,
    /// LiDAR position on the robot (x forward, y left, z up) and yaw.
    pub lidar_mount: [f64; 4],
    /// Virtual 2D scan.
    pub virtual_scan: crate::pipeline::virtual_scan::VirtualScanConfig,
    /// LiDAR/radar fusion.
    pub fusion: crate::pipeline::fusion::FusionConfig,
    /// Camera intrinsics and LiDAR → camera extrinsics.
    pub camera: crate::pipeline::temperature_mapping::CameraConfig,
    /// Hotspot threshold T_max.
    pub hotspot_threshold_c: f64,
    /// A hotspot this hot (mean, °C) is raised at the critical level.
    pub hotspot_critical_c: f64,
    /// Euclidean clustering.
    pub cluster: crate::pipeline::hotspot::ClusterConfig,
    /// Smoke level (1 − LRR) for a remote low-visibility hazard.
    pub low_visibility_level: f64,
    /// A radar scan older than this is not fused (LiDAR only).
    pub max_radar_age_ms: u64,
    /// A thermal frame older than this pauses temperature mapping.
    pub max_thermal_age_ms: u64,
    /// Door detection in the thermal image.
    pub doors: crate::pipeline::doors::DoorConfig,
    /// Flashover thresholds.
    pub flashover: crate::pipeline::flashover::FlashoverConfig,
}

impl Default for PerceptionConfig {
    fn default() -> Self {
        PerceptionConfig {
            enabled: false,
            extrinsics_from_sim: false,
            lidar_mount: [0.1, 0.0, 0.6, 0.0],
            virtual_scan: Default::default(),
            fusion: Default::default(),
            camera: Default::default(),
            hotspot_threshold_c: 60.0,
            hotspot_critical_c: 200.0,
            cluster: crate::pipeline::hotspot::ClusterConfig {
                tolerance_m: 0.35,
                min_points: 2,
                max_points: 10_000,
            },
            low_visibility_level: 0.5,
            max_radar_age_ms: 1000,
            max_thermal_age_ms: 300,
            doors: Default::default(),
            flashover: Default::default(),
        }
    }
}

/// `[sim]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// Scenario file for sensors with `source = "sim"`.
    pub scenario: PathBuf,
    /// Seed (the scenario's when unset).
    pub seed: Option<u64>,
    /// Speed: 1.0 = real time.
    pub rate: f64,
    /// Which robot pose the simulated LiDAR publishes as the daemon's pose.
    pub pose: SimPose,
    /// Gas readings from the scenario's dispersion model at the robot, per
    /// second of simulated time, into the gas monitor (0: none).
    pub gas_hz: f64,
}

/// `[sim] pose`
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SimPose {
    /// The scenario's true pose (a perfect localisation).
    Truth,
    /// Noisy wheel odometry (`robot.odometry_noise`), which drifts.
    Odometry,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            scenario: PathBuf::from("scenarios/foggy-workshop.toml"),
            seed: None,
            rate: 1.0,
            pose: SimPose::Truth,
            gas_hz: 1.0,
        }
    }
}

/// `[radar]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RadarConfig {
    /// Off on machines without the radar.
    pub enabled: bool,
    /// `serial` (the device) or `sim`.
    pub source: RadarSource,
    /// Serial device; a `/dev/serial/by-id/...` path survives re-plugging.
    pub device: PathBuf,
    /// Baud rate.
    pub baud: u32,
    /// Largest frame payload accepted.
    pub max_frame_bytes: usize,
    /// No sweep for this long: `sensor_lost`.
    pub timeout_ms: u64,
    /// Expected sweeps per second (health).
    pub sweep_rate_hz: f64,
    /// A return must be at least this strong.
    pub threshold_db: f32,
    /// Closer bins are ignored.
    pub min_range_m: f32,
    /// Farther bins are ignored.
    pub max_range_m: f32,
}

impl Default for RadarConfig {
    fn default() -> Self {
        RadarConfig {
            enabled: false,
            source: RadarSource::Serial,
            device: PathBuf::from("/dev/serial/by-id/usb-FHR_MPR-if00"),
            baud: 921_600,
            max_frame_bytes: 1 << 20,
            timeout_ms: 1500,
            sweep_rate_hz: 2.5,
            threshold_db: 20.0,
            min_range_m: 0.2,
            max_range_m: 15.0,
        }
    }
}

/// Where LiDAR packets come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LidarSource {
    /// Live UDP from the sensor.
    Udp,
    /// A pcap/pcapng recording replayed in process.
    Pcap,
    /// The wire-level simulator (`[sim]`), in process.
    Sim,
}

/// Where radar frames come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RadarSource {
    /// The serial device.
    Serial,
    /// The wire-level simulator (`[sim]`), in process.
    Sim,
}

/// `[lidar]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LidarConfig {
    /// Off on machines without the sensor.
    pub enabled: bool,
    /// `udp` (live) or `pcap` (replay `pcap_path`).
    pub source: LidarSource,
    /// Local address for the UDP sockets (0.0.0.0: the sensor broadcasts).
    pub bind: String,
    /// Data packet port.
    pub data_port: u16,
    /// Position packet port (0: do not listen).
    pub position_port: u16,
    /// Requested kernel receive buffer; the granted size is in health.
    pub rcvbuf_bytes: usize,
    /// Multicast group to join, if the sensor is set to one.
    pub multicast_group: Option<String>,
    /// Local interface address for the join (unset: chosen by route).
    pub multicast_interface: Option<String>,
    /// Accept packets only from this sensor address.
    pub source_filter: Option<String>,
    /// Recording to replay when `source = "pcap"`.
    pub pcap_path: Option<PathBuf>,
    /// Replay speed factor (1.0 = recorded pacing).
    pub replay_rate: f64,
    /// Start the recording again at its end.
    pub replay_loop: bool,
    /// `vlp16` or `vlp16-hires`; overrides the packet's product id.
    pub model: vlp16::Model,
    /// `ros` (x forward) or `velodyne` (y forward).
    pub frame: vlp16::Frame,
    /// Add the per-laser vertical offsets to z.
    pub vertical_offset: bool,
    /// Returns closer than this are dropped (the robot itself).
    pub min_range_m: f32,
    /// Returns farther than this are dropped.
    pub max_range_m: f32,
    /// Azimuth where rotations are cut.
    pub cut_angle_deg: f64,
    /// Configured motor speed; sets the expected rotation rate in health.
    pub rpm: f64,
    /// No packet for this long: `sensor_lost`.
    pub timeout_ms: u64,
    /// Record raw packets as pcap here (one file per start, rotated by size).
    pub record_dir: Option<PathBuf>,
    /// Rotate recordings beyond this size.
    pub record_max_bytes: u64,
}

impl LidarConfig {
    /// The decoder for this config. The simulator's beams start at the
    /// optical centre, so its packets decode without the per-laser
    /// vertical offsets whatever `vertical_offset` says.
    pub fn decoder_config(&self) -> vlp16::DecoderConfig {
        vlp16::DecoderConfig {
            model: self.model,
            frame: self.frame,
            vertical_offset: self.vertical_offset && self.source != LidarSource::Sim,
            min_range_m: self.min_range_m,
            max_range_m: self.max_range_m,
            ..Default::default()
        }
    }
}

impl Default for LidarConfig {
    fn default() -> Self {
        LidarConfig {
            enabled: false,
            source: LidarSource::Udp,
            bind: "0.0.0.0".into(),
            data_port: 2368,
            position_port: 8308,
            rcvbuf_bytes: 4 << 20,
            multicast_group: None,
            multicast_interface: None,
            source_filter: None,
            pcap_path: None,
            replay_rate: 1.0,
            replay_loop: true,
            model: vlp16::Model::Vlp16,
            frame: vlp16::Frame::Ros,
            vertical_offset: true,
            min_range_m: 0.3,
            max_range_m: 100.0,
            cut_angle_deg: 0.0,
            rpm: 600.0,
            timeout_ms: 1000,
            record_dir: None,
            record_max_bytes: 256 << 20,
        }
    }
}

/// `[robot]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotConfig {
    /// Shown to the operator in the feed's hello.
    pub name: String,
}

impl Default for RobotConfig {
    fn default() -> Self {
        RobotConfig {
            name: "smokebot".into(),
        }
    }
}

/// `[daemon]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DaemonConfig {
    /// Where the hazard log lives (systemd's StateDirectory).
    pub state_dir: PathBuf,
    /// How often health is published to the feed.
    pub health_period_ms: u64,
    /// A task that has not reported progress for this long is stalled.
    pub stall_timeout_ms: u64,
    /// First restart delay after a task failure (doubles up to the max).
    pub restart_backoff_min_ms: u64,
    /// Ceiling for the restart delay.
    pub restart_backoff_max_ms: u64,
    /// Capacity of the channels between tasks (drop-oldest when full).
    pub channel_capacity: usize,
}

impl Default for DaemonConfig {
    fn default() -> Self {
        DaemonConfig {
            state_dir: PathBuf::from("/var/lib/hazardd"),
            health_period_ms: 1000,
            stall_timeout_ms: 5000,
            restart_backoff_min_ms: 200,
            restart_backoff_max_ms: 30_000,
            channel_capacity: 256,
        }
    }
}

/// `[feed]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FeedConfig {
    /// Bind address; loopback by default, the robot config names the
    /// operator network explicitly.
    pub bind: String,
    /// Connections beyond this are refused with an error message.
    pub max_clients: usize,
    /// Longest accepted client line; longer lines get an error and a close.
    pub max_line_bytes: usize,
    /// A client that sends nothing (not even `ping`) for this long is closed.
    pub idle_timeout_ms: u64,
    /// Messages buffered per client before it is a slow consumer.
    pub client_queue: usize,
    /// A write blocked for this long also makes a client a slow consumer.
    pub write_timeout_ms: u64,
    /// Heartbeat period.
    pub heartbeat_period_ms: u64,
    /// When set, clients must send `auth` with this token first.
    pub auth_token: Option<String>,
    /// Kernel send buffer per client socket (0 keeps the kernel default).
    pub send_buffer_bytes: usize,
    /// Failed authentications one peer address may make per minute; past
    /// it, its connections are refused (`auth_rate_limited`) until the
    /// minute is over. 0 = no limit.
    pub max_auth_failures_per_minute: u32,
}

impl Default for FeedConfig {
    fn default() -> Self {
        FeedConfig {
            bind: "127.0.0.1:7700".into(),
            max_clients: 32,
            max_line_bytes: 64 * 1024,
            idle_timeout_ms: 60_000,
            client_queue: 1024,
            write_timeout_ms: 5000,
            heartbeat_period_ms: 1000,
            auth_token: None,
            send_buffer_bytes: 0,
            max_auth_failures_per_minute: 5,
        }
    }
}

/// `[hazard_log]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HazardLogConfig {
    /// Rotate the current file beyond this size.
    pub max_file_bytes: u64,
    /// Rotated files kept (oldest deleted beyond).
    pub max_files: usize,
}

impl Default for HazardLogConfig {
    fn default() -> Self {
        HazardLogConfig {
            max_file_bytes: 16 * 1024 * 1024,
            max_files: 8,
        }
    }
}

/// `[tracker]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackerConfig {
    /// Consecutive detections before a hazard is raised.
    pub raise_after: u32,
    /// A raised hazard with no detection for this long is cleared.
    pub clear_after_ms: u64,
    /// Detections of the same kind within this distance are one hazard.
    pub association_radius_m: f64,
    /// Minimum time between `updated` events of one hazard (level changes
    /// are always sent at once).
    pub update_interval_ms: u64,
    /// Time constant of the hazard's shown value, seconds: an exponential
    /// moving average over its detections, weighted by the time between
    /// them so that a 10 Hz detector and a 1 Hz one are smoothed alike
    /// (0: the latest detection as it is).
    pub value_smoothing_s: f64,
    /// Per unit (`degC`, `smoke_level`, `ppm`, `dBm`, `MiB`, …): the
    /// change of the smoothed value since the last event that makes an
    /// `updated` event; units not listed update on any change.
    pub deadband: std::collections::BTreeMap<String, f64>,
    /// A change smaller than this share of the value (0..1) is within the
    /// deadband too, whatever the unit's band: 5 °C matters at 40 °C, not
    /// at 325 °C (the demo's door swung 322 ↔ 327 °C every 3 s with the
    /// smoke puffs and made an event each time).
    pub deadband_ratio: f64,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        TrackerConfig {
            raise_after: 2,
            clear_after_ms: 5000,
            association_radius_m: 1.0,
            update_interval_ms: 1000,
            value_smoothing_s: 2.0,
            deadband: [
                ("degC", 5.0),
                ("smoke_level", 0.05),
                ("ppm", 5.0),
                ("dBm", 3.0),
                ("MiB", 50.0),
                ("LRR", 0.05),
            ]
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect(),
            deadband_ratio: 0.03,
        }
    }
}

/// `[monitors]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct MonitorsConfig {
    /// Internal health (section 3.1 "internal hazards").
    pub internal: InternalMonitorConfig,
    /// Wi-Fi dead spots (section 3.1 "communication monitor").
    pub wifi: WifiMonitorConfig,
    /// Ambient temperature (section 3.1 "ambient temperature monitor").
    pub ambient: AmbientMonitorConfig,
    /// Gas thresholds, fed by `ingest` readings.
    pub gas: GasMonitorConfig,
}

/// `[monitors.internal]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InternalMonitorConfig {
    /// Off disables every internal check but task supervision.
    pub enabled: bool,
    /// Sampling period.
    pub period_ms: u64,
    /// Directory holding `thermal_zone*/temp` (millidegrees Celsius).
    pub thermal_dir: PathBuf,
    /// CPU temperature for a warning.
    pub cpu_warning_c: f64,
    /// CPU temperature for a critical hazard.
    pub cpu_critical_c: f64,
    /// Hysteresis margin for the CPU thresholds.
    pub cpu_margin_c: f64,
    /// `/proc/loadavg`.
    pub loadavg_path: PathBuf,
    /// `/proc/meminfo`.
    pub meminfo_path: PathBuf,
    /// Available memory below this is a warning.
    pub min_available_memory_mib: f64,
    /// Free space in the state directory below this is a disk-full hazard.
    pub min_free_disk_mib: f64,
}

impl Default for InternalMonitorConfig {
    fn default() -> Self {
        InternalMonitorConfig {
            enabled: true,
            period_ms: 1000,
            thermal_dir: PathBuf::from("/sys/class/thermal"),
            cpu_warning_c: 85.0,
            cpu_critical_c: 95.0,
            cpu_margin_c: 5.0,
            loadavg_path: PathBuf::from("/proc/loadavg"),
            meminfo_path: PathBuf::from("/proc/meminfo"),
            min_available_memory_mib: 200.0,
            min_free_disk_mib: 100.0,
        }
    }
}

/// `[monitors.wifi]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WifiMonitorConfig {
    /// Off on machines without Wi-Fi.
    pub enabled: bool,
    /// The interface to watch, as named in `/proc/net/wireless`.
    pub interface: String,
    /// `/proc/net/wireless`.
    pub path: PathBuf,
    /// Sampling period.
    pub period_ms: u64,
    /// Signal level at or below which a warning dead spot is raised.
    pub warning_dbm: f64,
    /// Signal level at or below which it is critical.
    pub critical_dbm: f64,
    /// Hysteresis margin (the signal must recover by this much).
    pub margin_db: f64,
}

impl Default for WifiMonitorConfig {
    fn default() -> Self {
        WifiMonitorConfig {
            enabled: true,
            interface: "wlan0".into(),
            path: PathBuf::from("/proc/net/wireless"),
            period_ms: 1000,
            warning_dbm: -75.0,
            critical_dbm: -85.0,
            margin_db: 5.0,
        }
    }
}

/// `[monitors.ambient]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AmbientMonitorConfig {
    /// Off when no on-board temperature sensor is configured.
    pub enabled: bool,
    /// A file holding one integer temperature (hwmon `temp*_input` or a
    /// thermal zone's `temp`).
    pub path: PathBuf,
    /// Multiply the file's number by this to get degrees Celsius
    /// (0.001 for millidegrees).
    pub scale: f64,
    /// Sampling period.
    pub period_ms: u64,
    /// Temperature for a warning.
    pub warning_c: f64,
    /// Temperature for a critical hazard.
    pub critical_c: f64,
    /// Hysteresis margin.
    pub margin_c: f64,
}

impl Default for AmbientMonitorConfig {
    fn default() -> Self {
        AmbientMonitorConfig {
            enabled: false,
            path: PathBuf::from("/sys/class/hwmon/hwmon0/temp1_input"),
            scale: 0.001,
            period_ms: 1000,
            warning_c: 60.0,
            critical_c: 90.0,
            margin_c: 3.0,
        }
    }
}

/// `[monitors.gas]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GasMonitorConfig {
    /// Readings older than this no longer count (the sensor went quiet).
    pub stale_after_ms: u64,
    /// Per-species thresholds.
    pub species: Vec<GasSpecies>,
}

impl Default for GasMonitorConfig {
    fn default() -> Self {
        GasMonitorConfig {
            stale_after_ms: 10_000,
            species: vec![
                GasSpecies {
                    name: "CO".into(),
                    harmful_ppm: Some(50.0),
                    critical_ppm: Some(400.0),
                    low_visibility_ppm: Some(200.0),
                    margin_ppm: 5.0,
                },
                GasSpecies {
                    name: "acetone".into(),
                    harmful_ppm: Some(750.0),
                    critical_ppm: Some(2500.0),
                    low_visibility_ppm: None,
                    margin_ppm: 25.0,
                },
                GasSpecies {
                    name: "propanol".into(),
                    harmful_ppm: Some(400.0),
                    critical_ppm: Some(2000.0),
                    low_visibility_ppm: None,
                    margin_ppm: 20.0,
                },
            ],
        }
    }
}

/// `[[monitors.gas.species]]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GasSpecies {
    /// Species name as sent in `ingest` readings (case-sensitive).
    pub name: String,
    /// Harmful-gas warning threshold.
    #[serde(default)]
    pub harmful_ppm: Option<f64>,
    /// Harmful-gas critical threshold.
    #[serde(default)]
    pub critical_ppm: Option<f64>,
    /// Concentration that indicates smoke, i.e. low visibility nearby.
    #[serde(default)]
    pub low_visibility_ppm: Option<f64>,
    /// Hysteresis margin.
    #[serde(default)]
    pub margin_ppm: f64,
}

/// One validation or parse problem, with the key path and (when found)
/// the line in the file.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    /// Dotted key path, e.g. `feed.max_clients`.
    pub key: String,
    /// What is wrong.
    pub message: String,
    /// 1-based line number in the source, when the key appears in it.
    pub line: Option<usize>,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(l) => write!(f, "line {l}: {}: {}", self.key, self.message),
            None => write!(f, "{}: {}", self.key, self.message),
        }
    }
}

/// Why a configuration could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read {path}: {error}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error (in the message, not a source: printed once).
        error: std::io::Error,
    },
    /// TOML syntax or type error; toml's message has line, column and a
    /// caret under the offending snippet.
    #[error("{path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The rendered parse error.
        message: String,
    },
    /// Over [`MAX_CONFIG_BYTES`]: refused before parsing.
    #[error("{path}: {bytes} bytes is over the {max} byte limit for a config file", max = MAX_CONFIG_BYTES)]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// Its size.
        bytes: u64,
    },
    /// Empty, or only white space and comments: almost certainly a file
    /// truncated or not written yet, not a wish for every default.
    #[error(
        "{path}: holds no settings (empty or only comments); `hazardd default-config` prints a complete file"
    )]
    Empty {
        /// The file.
        path: PathBuf,
    },
    /// The file parsed but values are out of range or inconsistent.
    #[error("{path}: {} problem(s):\n{}", problems.len(), render(problems))]
    Invalid {
        /// The file.
        path: PathBuf,
        /// Every problem found.
        problems: Vec<Problem>,
    },
}

fn render(problems: &[Problem]) -> String {
    problems
        .iter()
        .map(|p| format!("  - {p}"))
        .collect::<Vec<_>>()
        .join("\n")
}

impl Config {
    /// Whether the SLAM runs (and owns the pose): it needs perception's
    /// fused scans.
    pub fn slam_running(&self) -> bool {
        self.slam.enabled && self.perception.enabled
    }
}

/// The documented default configuration, printed by `hazardd default-config`.
pub const DEFAULT_TOML: &str = include_str!("../config/default.toml");
/// The embedded demo configuration (no hardware needed).
pub const DEMO_TOML: &str = include_str!("../config/demo.toml");
