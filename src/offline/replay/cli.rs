//! `hazardd replay`'s command line: which files, which config, which
//! pace, and where the events go.

use super::{Pace, ReplaySummary, input, run, serve};
use crate::config::Config;

/// `hazardd replay`'s arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct ReplayArgs {
    /// The recording: its MCAP files in order (`[record]`), or a pcap or
    /// pcapng of a VLP-16.
    #[arg(required = true)]
    pub files: Vec<std::path::PathBuf>,
    /// The daemon config to replay with (default: the one embedded in the
    /// MCAP recording, else the built-in defaults).
    #[arg(long)]
    pub config: Option<std::path::PathBuf>,
    /// Pace: this multiple of the recorded pacing.
    #[arg(long, default_value_t = 1.0, conflicts_with = "fast")]
    pub rate: f64,
    /// As fast as the machine allows (the events are the same either way).
    #[arg(long)]
    pub fast: bool,
    /// Write the hazard events here, NDJSON (`-`: standard output), and
    /// exit at the end of the recording. Without it the replay serves the
    /// feed like the daemon, until stopped.
    #[arg(long)]
    pub out: Option<std::path::PathBuf>,
    /// Serving the feed: listen here (default: the config's `feed.bind`).
    #[arg(long, conflicts_with = "out")]
    pub feed: Option<String>,
    /// Serving the feed: also serve the live view (Foxglove WebSocket,
    /// a build with the `viz` feature), on `--viz=ADDR` (bare `--viz`:
    /// the config's `viz.bind`; the `=` keeps a bare `--viz` from taking
    /// the recording's first file for an address). Without it a replay
    /// never opens the live view's port, whatever the recording's config
    /// says (a daemon may hold it).
    #[arg(
        long,
        require_equals = true,
        num_args = 0..=1,
        default_missing_value = "",
        conflicts_with = "out",
        value_name = "ADDR"
    )]
    pub viz: Option<String>,
    /// Only the first this many seconds of the recording.
    #[arg(long)]
    pub duration_s: Option<f64>,
}

/// Runs `hazardd replay`; the summary is printed as JSON.
pub fn cli(a: &ReplayArgs) -> anyhow::Result<ReplaySummary> {
    let preset = match &a.config {
        Some(p) => Some(Config::load(p).map_err(|e| anyhow::anyhow!("{e}"))?),
        None => None,
    };
    let port = preset
        .as_ref()
        .map_or(Config::default().lidar.position_port, |c| {
            c.lidar.position_port
        });
    let t_read = std::time::Instant::now();
    let files = input::open(&a.files)?;
    let mut inputs = input::read(&files, port)?;
    let read_s = t_read.elapsed().as_secs_f64();
    if let (Some(d), Some(first)) = (a.duration_s, inputs.messages.first()) {
        let end = first.log_ns + (d.max(0.0) * 1e9) as i64;
        inputs.messages.retain(|m| m.log_ns < end);
    }
    let cfg = match (preset, &inputs.config_toml) {
        (Some(c), _) => c,
        (None, Some(text)) => Config::from_str_at(text, std::path::Path::new("config.toml"))
            .map_err(|e| anyhow::anyhow!("the recording's embedded config: {e}"))?,
        (None, None) => Config::default(),
    };
    let pace = if a.fast {
        Pace::Fast
    } else {
        Pace::Rate(a.rate)
    };
    let with_read = |s: ReplaySummary| s.with_read(read_s, &inputs);
    let Some(out) = &a.out else {
        return serve::serve(
            &inputs,
            cfg,
            pace,
            a.feed.as_deref(),
            a.viz.as_deref(),
            read_s,
        );
    };
    if out.as_os_str() == "-" {
        let mut w = std::io::BufWriter::new(std::io::stdout().lock());
        run(&inputs, cfg, pace, &mut w).map(with_read)
    } else {
        let f =
            std::fs::File::create(out).map_err(|e| anyhow::anyhow!("{}: {e}", out.display()))?;
        let mut w = std::io::BufWriter::new(f);
        run(&inputs, cfg, pace, &mut w).map(with_read)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        a: ReplayArgs,
    }

    /// A bare `--viz` before the files takes none of them for its
    /// address; `--viz=ADDR` gives one; the live view needs the feed.
    #[test]
    fn a_bare_viz_takes_no_file_for_an_address() {
        let c = Cli::try_parse_from(["replay", "--viz", "a.mcap", "b.mcap"]).expect("parses");
        assert_eq!(c.a.viz.as_deref(), Some(""));
        assert_eq!(c.a.files.len(), 2);
        let c = Cli::try_parse_from(["replay", "a.mcap", "--viz=127.0.0.1:9"]).expect("parses");
        assert_eq!(c.a.viz.as_deref(), Some("127.0.0.1:9"));
        let c = Cli::try_parse_from(["replay", "a.mcap"]).expect("parses");
        assert_eq!(c.a.viz, None);
        assert!(Cli::try_parse_from(["replay", "a.mcap", "--viz", "--out", "e.ndjson"]).is_err());
    }
}
