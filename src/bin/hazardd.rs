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
    },
    /// Validate a configuration file: exit 0 when valid, 2 when not.
    CheckConfig {
        /// The file to check.
        path: PathBuf,
    },
    /// Print the complete, documented default configuration.
    DefaultConfig,
}

fn init_logging(format: LogFormat) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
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
        Command::Run { config, feed_addr } => {
            init_logging(cli.log_format);
            let cfg = match Config::load(&config) {
                Ok(c) => c,
                Err(e) => {
                    tracing::error!("{e}");
                    return ExitCode::from(2);
                }
            };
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
