//! `hazardd`: the daemon and its offline subcommands.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::{Parser, Subcommand, ValueEnum};
use hazardd::config::{self, Config, ConfigError};
use hazardd::daemon::{self, RunOptions};
use tokio_util::sync::CancellationToken;

#[derive(Parser)]
#[command(
    name = "hazardd",
    version,
    about = "Hazard detection daemon for a firefighting robot"
)]
struct Cli {
    /// Log format on stderr (journald captures it under systemd).
    #[arg(long, value_enum, default_value_t = LogFormat::Human, global = true)]
    log_format: LogFormat,
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum LogFormat {
    Human,
    Json,
}

/// `hazardd eval --pose`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum EvalPose {
    /// The SLAM's estimate.
    Slam,
    /// The simulator's truth.
    Truth,
}

#[derive(Subcommand)]
enum Command {
    /// Run the daemon.
    Run {
        /// The configuration file (re-read on SIGHUP).
        #[arg(long, default_value = "/etc/hazardd/hazardd.toml")]
        config: PathBuf,
        /// Override `feed.bind`, e.g. 127.0.0.1:0 for an ephemeral port.
        #[arg(long)]
        feed_addr: Option<String>,
        /// Record into this directory (MCAP, docs/recording.md): sets
        /// `record.enabled` and `record.dir`.
        #[arg(long, value_name = "DIR")]
        record: Option<PathBuf>,
    },
    /// Validate a configuration file: exit 0 when valid, 2 when not.
    CheckConfig {
        /// The file to check.
        path: PathBuf,
    },
    /// Print the complete, documented default configuration.
    DefaultConfig,
    /// Decode a VLP-16 pcap/pcapng: one file per rotation, JSON summary on stdout.
    Decode(DecodeArgs),
    /// Simulate a scenario at wire level: VLP-16 pcap, MPR byte stream,
    /// thermal PGMs, poses and ground truth.
    Sim {
        /// The scenario (config/scenarios/*.toml).
        scenario: PathBuf,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
        /// Seconds to simulate (default: the scenario's).
        #[arg(long)]
        duration_s: Option<f64>,
        /// Seed (default: the scenario's).
        #[arg(long)]
        seed: Option<u64>,
    },
    /// Door rectangles and their vertical temperature gradient in a frame.
    Doors {
        /// 16-bit PGM or PNG in centi-kelvin.
        frame: PathBuf,
        /// Pixels at or above this temperature form objects.
        #[arg(long, default_value_t = 30.0)]
        threshold_c: f32,
        /// Samples along the rectangle's vertical centre line.
        #[arg(long, default_value_t = 8)]
        samples: usize,
    },
    /// Hotspot detection (paper Algorithm 1) on a PCD cloud.
    Hotspots {
        /// PCL PCD file (ascii or binary).
        cloud: PathBuf,
        /// The field holding temperatures.
        #[arg(long, default_value = "temperature")]
        field: String,
        /// T_max, in the unit of the field.
        #[arg(long)]
        threshold: f32,
        /// Euclidean cluster tolerance.
        #[arg(long)]
        tolerance_m: f32,
        /// Smallest cluster kept.
        #[arg(long, default_value_t = 1)]
        min_points: usize,
        /// Largest cluster kept.
        #[arg(long, default_value_t = usize::MAX)]
        max_points: usize,
    },
    /// Run the perception pipeline on a simulated scenario and score it
    /// against the ground truth.
    Eval {
        /// The scenario.
        scenario: PathBuf,
        /// The daemon config whose `[perception]` and `[lidar]` are
        /// evaluated (default: the built-in defaults, `hazardd
        /// default-config`); the extrinsics always come from the scenario.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Hotspots from pure LiDAR scans (the paper's Fig. 9b).
        #[arg(long)]
        lidar_only: bool,
        /// Overrides `[perception.flashover] flashover_c`.
        #[arg(long)]
        flashover_c: Option<f32>,
        /// Overrides `[perception] hotspot_threshold_c`.
        #[arg(long)]
        threshold_c: Option<f64>,
        /// A detection this close (plan view) to a hot object is a true
        /// positive.
        #[arg(long, default_value_t = 0.7)]
        match_radius_m: f64,
        /// List every false hotspot with its position and cause.
        #[arg(long)]
        explain: bool,
        /// Write every rotation's tempered scan here as PCD (x, y, z, m;
        /// `temperature`, °C), for `hazardd hotspots`.
        #[arg(long)]
        export_tempered: Option<PathBuf>,
        /// The pose perception is placed with: `slam` (the SLAM on the
        /// simulated sensors and noisy odometry) or `truth` (the
        /// simulator's, as before the SLAM).
        #[arg(long, value_enum, default_value = "slam")]
        pose: EvalPose,
        /// The SLAM without the simulator's odometry (constant velocity).
        #[arg(long)]
        no_odometry: bool,
        /// Seconds (default: the scenario's).
        #[arg(long)]
        duration_s: Option<f64>,
        /// Seed (default: the scenario's).
        #[arg(long)]
        seed: Option<u64>,
    },
    /// Run a simulated scenario through the whole pipeline (SLAM included)
    /// into the multi-layer hazard map and export it: occupancy.pgm +
    /// occupancy.yaml (ROS map_server), LAYER.npy and LAYER.png per layer,
    /// map.json.
    Map {
        /// The scenario.
        scenario: PathBuf,
        /// The daemon config (`[perception]`, `[slam]`, `[map]`; default:
        /// the built-in defaults).
        #[arg(long)]
        config: Option<PathBuf>,
        /// The directory for the files.
        #[arg(long)]
        out: PathBuf,
        /// The SLAM and the map on the LiDAR-only scan.
        #[arg(long)]
        lidar_only: bool,
        /// The pose the map is built with: `slam` or `truth`.
        #[arg(long, value_enum, default_value = "slam")]
        pose: EvalPose,
        /// Seconds (default: the scenario's).
        #[arg(long)]
        duration_s: Option<f64>,
        /// Seed (default: the scenario's).
        #[arg(long)]
        seed: Option<u64>,
    },
    /// The SLAM over a 2D laser log (CARMEN or g2o): TUM trajectory and
    /// the benchmark metric against a relations file.
    Slam(hazardd::offline::slam::SlamArgs),
    /// Replay a recording (MCAP from `[record]`, or a VLP-16 pcap) through
    /// the daemon's decoders and pipeline on its own clock; the hazard
    /// events to `--out` (NDJSON), a summary as JSON.
    Replay(hazardd::offline::replay::ReplayArgs),
    /// Predict the diffusion of one layer (NPY or PGM) at three horizons
    /// (the deliverable's section 3.4): h1.npy, h2.npy, ... and PNGs, a
    /// JSON summary on stdout.
    Predict(hazardd::offline::predict::PredictArgs),
    /// Grab radiometric frames from a thermal camera as PGM (centi-kelvin).
    ThermalGrab {
        /// `gige:ADDR` (e.g. gige:192.168.2.10) or `v4l2:/dev/videoN`.
        #[arg(long)]
        camera: String,
        /// Frames to receive.
        #[arg(long, default_value_t = 10)]
        frames: u64,
        /// Image width (the A655sc: 640).
        #[arg(long, default_value_t = 640)]
        width: u32,
        /// Image height (the A655sc: 480; 483 adds its metadata rows, cropped).
        #[arg(long, default_value_t = 480)]
        height: u32,
        /// FLIR frame rate: 50, 25, 12.5, 6.25 or 3.12 Hz (IRFrameRate).
        #[arg(long)]
        rate_hz: Option<f64>,
        /// Directory for the PGM files.
        #[arg(long)]
        out: PathBuf,
    },
    /// Print decoded MPR radar frames as JSON lines, then a summary.
    RadarDump(RadarDumpArgs),
    /// Send a capture's VLP-16 packets to a UDP port at recorded pacing.
    ReplayUdp {
        /// The capture.
        file: PathBuf,
        /// Where data packets go; position packets go to the same host, port 8308
        /// (or --position-to).
        #[arg(long)]
        to: std::net::SocketAddr,
        /// Where position packets go.
        #[arg(long)]
        position_to: Option<std::net::SocketAddr>,
        /// Speed factor; 0 sends as fast as possible.
        #[arg(long, default_value_t = 1.0)]
        rate: f64,
    },
}

#[derive(clap::Args)]
struct RadarDumpArgs {
    /// A serial device (e.g. /dev/serial/by-id/...) or a file of raw bytes.
    path: PathBuf,
    /// Baud rate of a serial device.
    #[arg(long, default_value_t = 921_600)]
    baud: u32,
    /// Stop after this many seconds (devices only).
    #[arg(long)]
    duration_s: Option<f64>,
    /// Stop after this many frames (devices only).
    #[arg(long)]
    frames: Option<u64>,
}

#[derive(clap::Args)]
struct DecodeArgs {
    /// The capture (pcap or pcapng; Ethernet, Linux SLL, raw IP; VLAN; IPv4/IPv6).
    file: PathBuf,
    /// Laser table; overrides the packet's product-id byte.
    #[arg(long, value_enum, default_value_t = ModelArg::Vlp16)]
    model: ModelArg,
    /// Azimuth at which rotations are cut.
    #[arg(long, default_value_t = 0.0)]
    cut_angle_deg: f64,
    /// Cut granularity.
    #[arg(long, value_enum, default_value_t = CutArg::Block)]
    cut_granularity: CutArg,
    /// Coordinate convention.
    #[arg(long, value_enum, default_value_t = FrameArg::Ros)]
    frame: FrameArg,
    /// Do not add the per-laser vertical offsets to z.
    #[arg(long)]
    no_vertical_offset: bool,
    /// Drop returns closer than this.
    #[arg(long, default_value_t = 0.3)]
    min_range_m: f32,
    /// Drop returns farther than this.
    #[arg(long, default_value_t = 130.0)]
    max_range_m: f32,
    /// Azimuth interpolation (rate: production; veloview/nebula: compare modes).
    #[arg(long, value_enum, default_value_t = InterpArg::Rate)]
    interpolation: InterpArg,
    /// Per-rotation file format (with --out and no format: pcd).
    #[arg(long, value_enum, default_value_t = FormatArg::None)]
    format: FormatArg,
    /// Directory for the per-rotation files.
    #[arg(long)]
    out: Option<PathBuf>,
}

#[derive(Clone, Copy, ValueEnum)]
enum ModelArg {
    Vlp16,
    Vlp16Hires,
}

#[derive(Clone, Copy, ValueEnum)]
enum FrameArg {
    Velodyne,
    Ros,
}

#[derive(Clone, Copy, ValueEnum)]
enum CutArg {
    Block,
    Sequence,
    Point,
}

#[derive(Clone, Copy, ValueEnum)]
enum InterpArg {
    Rate,
    PerBlock,
    Veloview,
    Nebula,
}

#[derive(Clone, Copy, ValueEnum, PartialEq)]
enum FormatArg {
    Csv,
    Pcd,
    None,
}

fn decode_options(a: &DecodeArgs) -> hazardd::offline::decode::Options {
    use hazardd::offline::decode::{Format, Options};
    use vlp16::{AssemblerConfig, CutGranularity, DecoderConfig, Frame, Interpolation, Model};
    Options {
        decoder: DecoderConfig {
            model: match a.model {
                ModelArg::Vlp16 => Model::Vlp16,
                ModelArg::Vlp16Hires => Model::Vlp16Hires,
            },
            frame: match a.frame {
                FrameArg::Velodyne => Frame::Velodyne,
                FrameArg::Ros => Frame::Ros,
            },
            vertical_offset: !a.no_vertical_offset,
            min_range_m: a.min_range_m,
            max_range_m: a.max_range_m,
            interpolation: match a.interpolation {
                InterpArg::Rate => Interpolation::Rate,
                InterpArg::PerBlock => Interpolation::PerBlock,
                InterpArg::Veloview => Interpolation::VeloView,
                InterpArg::Nebula => Interpolation::Nebula,
            },
        },
        assembler: AssemblerConfig {
            cut_angle_deg: a.cut_angle_deg,
            granularity: match a.cut_granularity {
                CutArg::Block => CutGranularity::Block,
                CutArg::Sequence => CutGranularity::Sequence,
                CutArg::Point => CutGranularity::Point,
            },
            ..Default::default()
        },
        // `--out DIR` alone writes PCD: an output folder that stays empty
        // without a word helps nobody.
        format: match (a.format, &a.out) {
            (FormatArg::Csv, _) => Format::Csv,
            (FormatArg::Pcd, _) | (FormatArg::None, Some(_)) => Format::Pcd,
            (FormatArg::None, None) => Format::None,
        },
        out: a.out.clone(),
    }
}

/// A scenario with the command line's seed and duration (or its own).
fn scenario_args(
    path: &std::path::Path,
    seed: Option<u64>,
    duration_s: Option<f64>,
) -> anyhow::Result<(hazardd::sim::scenario::Scenario, u64, f64)> {
    let s = hazardd::sim::scenario::Scenario::load(path)?;
    let seed = seed.unwrap_or(s.seed);
    let d = duration_s.unwrap_or(s.duration_s);
    anyhow::ensure!(d > 0.0 && d.is_finite(), "--duration-s must be positive");
    Ok((s, seed, d))
}

/// A runtime for the offline subcommands (the daemon builds its own).
fn runtime(threads: usize) -> std::io::Result<tokio::runtime::Runtime> {
    if threads <= 1 {
        tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
    } else {
        tokio::runtime::Builder::new_multi_thread()
            .worker_threads(threads)
            .enable_all()
            .build()
    }
}

/// Prints a JSON value on stdout, or the error on stderr with exit 1.
fn print_json<T: serde::Serialize>(r: anyhow::Result<T>) -> ExitCode {
    use std::io::Write;
    let r = r.and_then(|v| Ok(serde_json::to_string_pretty(&v)?));
    let r = r.and_then(|s| Ok(writeln!(std::io::stdout().lock(), "{s}")?));
    exit(r)
}

/// The exit of a command: an error is printed once, unless it is only
/// that the reader of our output went away.
fn exit<T>(r: anyhow::Result<T>) -> ExitCode {
    match r {
        Ok(_) => ExitCode::SUCCESS,
        Err(e) if hazardd::offline::is_broken_pipe(&e) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("hazardd: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn init_logging(format: LogFormat) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    // Colour only on a terminal, and never with NO_COLOR set (no-color.org):
    // journald and log files must not get escape codes.
    use std::io::IsTerminal;
    let colour = std::io::stderr().is_terminal() && std::env::var_os("NO_COLOR").is_none();
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(colour)
        .with_writer(std::io::stderr);
    match format {
        LogFormat::Human => builder.init(),
        LogFormat::Json => builder.json().flatten_event(true).init(),
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::DefaultConfig => {
            print!("{}", config::DEFAULT_TOML);
            ExitCode::SUCCESS
        }
        Command::Decode(a) => {
            if a.format != FormatArg::None && a.out.is_none() {
                eprintln!(
                    "hazardd: --format {} needs --out DIR",
                    if a.format == FormatArg::Pcd {
                        "pcd"
                    } else {
                        "csv"
                    }
                );
                return ExitCode::from(2);
            }
            print_json(hazardd::offline::decode::decode(
                &a.file,
                &decode_options(&a),
            ))
        }
        Command::ThermalGrab {
            camera,
            frames,
            width,
            height,
            rate_hz,
            out,
        } => {
            let rt = match runtime(2) {
                Ok(rt) => rt,
                Err(e) => {
                    eprintln!("hazardd: {e}");
                    return ExitCode::FAILURE;
                }
            };
            let r = if let Some(addr) = camera.strip_prefix("gige:") {
                let addr = if addr.contains(':') {
                    addr.to_string()
                } else {
                    format!("{addr}:3956")
                };
                match addr.parse() {
                    Ok(a) => rt.block_on(hazardd::offline::thermal_grab::grab_gige(
                        a, frames, width, height, rate_hz, &out,
                    )),
                    Err(e) => Err(anyhow::anyhow!("--camera {camera}: {e}")),
                }
            } else if let Some(dev) = camera.strip_prefix("v4l2:") {
                let _ = rate_hz; // V4L2 cameras run at their own rate
                #[cfg(feature = "v4l2")]
                let r = hazardd::offline::thermal_grab::grab_v4l2(
                    std::path::Path::new(dev),
                    frames,
                    width,
                    height,
                    &out,
                );
                #[cfg(not(feature = "v4l2"))]
                let r = Err(anyhow::anyhow!(
                    "{dev}: this hazardd was built without the v4l2 feature (cargo build --features v4l2)"
                ));
                r
            } else {
                Err(anyhow::anyhow!(
                    "--camera must be gige:ADDR or v4l2:/dev/videoN, not `{camera}`"
                ))
            };
            print_json(r)
        }
        Command::Sim {
            scenario,
            out,
            duration_s,
            seed,
        } => print_json((|| {
            let (s, seed, d) = scenario_args(&scenario, seed, duration_s)?;
            // On a terminal, a bar per stage on stderr (stdout is the
            // JSON); indicatif hides them when stderr is not one.
            let bars = indicatif::MultiProgress::new();
            let style = indicatif::ProgressStyle::with_template(
                "{prefix:>8} [{bar:40}] {percent:>3}% {pos}/{len} ({eta} left)",
            )?
            .progress_chars("=> ");
            let bar = |name: &str| {
                bars.add(indicatif::ProgressBar::new(0))
                    .with_style(style.clone())
                    .with_prefix(name.to_string())
            };
            let (lidar, thermal) = (bar("lidar"), bar("thermal"));
            let r = hazardd::sim::run_with_progress(&s, seed, d, &out, &|stage, done, all| {
                let b = if stage == "lidar" { &lidar } else { &thermal };
                b.set_length(all as u64);
                b.set_position(done as u64);
            });
            lidar.finish_and_clear();
            thermal.finish_and_clear();
            r
        })()),
        Command::Hotspots {
            cloud,
            field,
            threshold,
            tolerance_m,
            min_points,
            max_points,
        } => {
            let cfg = hazardd::pipeline::hotspot::ClusterConfig {
                tolerance_m,
                min_points,
                max_points,
            };
            print_json(hazardd::offline::hotspots::run(
                &cloud, &field, threshold, &cfg,
            ))
        }
        Command::Doors {
            frame,
            threshold_c,
            samples,
        } => {
            let cfg = hazardd::pipeline::doors::DoorConfig {
                threshold_c,
                samples,
                ..Default::default()
            };
            print_json(hazardd::offline::doors::run(&frame, &cfg))
        }
        Command::Eval {
            scenario,
            config,
            lidar_only,
            flashover_c,
            threshold_c,
            match_radius_m,
            explain,
            export_tempered,
            pose,
            no_odometry,
            duration_s,
            seed,
        } => {
            let mut cfg = match config.as_deref().map(Config::load) {
                None => Config::default(),
                Some(Ok(c)) => c,
                Some(Err(e)) => {
                    print_config_error(&e);
                    return ExitCode::from(2);
                }
            };
            if let Some(c) = flashover_c {
                cfg.perception.flashover.flashover_c = c;
            }
            if let Some(c) = threshold_c {
                cfg.perception.hotspot_threshold_c = c;
            }
            print_json((|| {
                let (s, seed, duration_s) = scenario_args(&scenario, seed, duration_s)?;
                let o = hazardd::offline::eval::EvalOptions {
                    seed,
                    duration_s,
                    lidar_only,
                    match_radius_m,
                    explain,
                    export_tempered,
                    pose_truth: pose == EvalPose::Truth,
                    odometry: !no_odometry,
                };
                hazardd::offline::eval::eval(&s, &cfg, &o)
            })())
        }
        Command::Map {
            scenario,
            config,
            out,
            lidar_only,
            pose,
            duration_s,
            seed,
        } => {
            let cfg = match config.as_deref().map(Config::load) {
                None => Config::default(),
                Some(Ok(c)) => c,
                Some(Err(e)) => {
                    print_config_error(&e);
                    return ExitCode::from(2);
                }
            };
            print_json((|| {
                let (s, seed, duration_s) = scenario_args(&scenario, seed, duration_s)?;
                let o = hazardd::offline::eval::EvalOptions {
                    lidar_only,
                    pose_truth: pose == EvalPose::Truth,
                    ..hazardd::offline::eval::EvalOptions::new(seed, duration_s)
                };
                hazardd::offline::map::run(&s, &cfg, &o, &out)
            })())
        }
        Command::Predict(a) => print_json(hazardd::offline::predict::run(&a)),
        Command::Replay(a) => {
            init_logging(cli.log_format);
            if a.out.as_deref() == Some(std::path::Path::new("-")) {
                // The events have standard output: the summary goes to
                // standard error.
                let r = hazardd::offline::replay::cli(&a);
                match r {
                    Ok(s) => {
                        eprintln!("{}", serde_json::to_string(&s).unwrap_or_default());
                        ExitCode::SUCCESS
                    }
                    Err(e) => {
                        eprintln!("error: {e:#}");
                        ExitCode::FAILURE
                    }
                }
            } else if a.out.is_none() {
                // Serving the feed: the summary was printed when the
                // recording ended.
                match hazardd::offline::replay::cli(&a) {
                    Ok(_) => ExitCode::SUCCESS,
                    Err(e) => {
                        eprintln!("error: {e:#}");
                        ExitCode::FAILURE
                    }
                }
            } else {
                print_json(hazardd::offline::replay::cli(&a))
            }
        }
        Command::Slam(a) => {
            let cfg = match a.config.as_deref().map(Config::load) {
                None => Config::default(),
                Some(Ok(c)) => c,
                Some(Err(e)) => {
                    print_config_error(&e);
                    return ExitCode::from(2);
                }
            };
            print_json(hazardd::offline::slam::run(&a, cfg.slam))
        }
        Command::RadarDump(a) => {
            let mut out = std::io::stdout().lock();
            // A path that does not exist is a typo or an unplugged radar:
            // said at once, rather than waiting for a device to appear (a
            // device that goes away later is waited for, as in the daemon).
            let r = match std::fs::metadata(&a.path) {
                Err(e) => Err(anyhow::anyhow!("{}: {e}", a.path.display())),
                Ok(m) if m.is_file() => hazardd::offline::radar_dump::dump_file(&a.path, &mut out),
                Ok(_) => match runtime(1) {
                    Ok(rt) => rt.block_on(hazardd::offline::radar_dump::dump_device(
                        &a.path,
                        a.baud,
                        a.duration_s.map(Duration::from_secs_f64),
                        a.frames,
                        &mut out,
                    )),
                    Err(e) => Err(e.into()),
                },
            };
            exit(r)
        }
        Command::ReplayUdp {
            file,
            to,
            position_to,
            rate,
        } => {
            let position_to = position_to.unwrap_or_else(|| {
                std::net::SocketAddr::new(to.ip(), vlp16::position::POSITION_PORT)
            });
            let rt = match runtime(1) {
                Ok(rt) => rt,
                Err(e) => {
                    eprintln!("hazardd: {e}");
                    return ExitCode::FAILURE;
                }
            };
            print_json(
                rt.block_on(vlp16::source::replay(&file, to, position_to, rate))
                    .map_err(anyhow::Error::from),
            )
        }
        Command::CheckConfig { path } => match Config::load(&path) {
            Ok(_) => {
                println!("{}: ok", path.display());
                ExitCode::SUCCESS
            }
            Err(e) => {
                print_config_error(&e);
                ExitCode::from(2)
            }
        },
        Command::Run {
            config,
            feed_addr,
            record,
        } => {
            hazardd::daemon::bound_malloc_arenas();
            init_logging(cli.log_format);
            let mut cfg = match Config::load(&config) {
                Ok(c) => c,
                Err(e) => {
                    tracing::error!("{e}");
                    return ExitCode::from(2);
                }
            };
            if let Some(dir) = record {
                cfg.record.enabled = true;
                cfg.record.dir = dir;
            }
            let rt = match tokio::runtime::Builder::new_multi_thread()
                .enable_all()
                .thread_name("hazardd")
                .build()
            {
                Ok(rt) => rt,
                Err(e) => {
                    tracing::error!("cannot start the runtime: {e}");
                    return ExitCode::FAILURE;
                }
            };
            let opts = RunOptions {
                config_path: Some(config),
                feed_addr,
            };
            let result = rt.block_on(daemon::run(cfg, opts, CancellationToken::new()));
            // A blocking read stuck in a wedged sysfs file must not hold
            // the process past systemd's stop timeout.
            rt.shutdown_timeout(Duration::from_millis(200));
            match result {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    tracing::error!("{e:#}");
                    ExitCode::FAILURE
                }
            }
        }
    }
}

fn print_config_error(e: &ConfigError) {
    match e {
        ConfigError::Invalid { path, problems } => {
            println!("{}: {} problem(s)", path.display(), problems.len());
            for p in problems {
                println!("  {p}");
            }
        }
        other => println!("{other}"),
    }
}
