//! `hazardd slam LOG`: the daemon's SLAM ([`crate::pipeline::slam`]) over
//! a 2D laser log of the SLAM benchmark, its trajectory in TUM format and,
//! with the benchmark's relations, the metric of Kümmerle et al. 2009.

pub mod logs;
pub mod metric;

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};

use crate::pipeline::slam::{PointKind, ScanPoint, Slam, SlamConfig};
use crate::pose::Pose;

use self::logs::LogScan;
use self::metric::{Evaluation, Trajectory, evaluate, parse_relations};

/// The log's format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LogFormat {
    /// CARMEN (FLASER lines).
    Carmen,
    /// g2o with ROBOTLASER1 scans.
    G2o,
}

/// `hazardd slam` arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct SlamArgs {
    /// The log: CARMEN (.clf, .log, optionally .gz) or g2o (.g2o,
    /// optionally inside a .zip).
    pub log: PathBuf,
    /// The log's format (default: from the file name).
    #[arg(long, value_enum)]
    pub format: Option<LogFormat>,
    /// Relations file (t1 t2 x y z roll pitch yaw) to score against.
    #[arg(long)]
    pub relations: Option<PathBuf>,
    /// The relations' time minus the log's (for logs whose time base
    /// differs; FR079: 1211.364): a relation at t is scored at t − S.
    #[arg(long, default_value_t = 0.0)]
    pub time_offset_s: f64,
    /// Ignore the log's odometry (the filter predicts at constant velocity).
    #[arg(long)]
    pub no_odometry: bool,
    /// Scan matching alone: no loop closure (`[slam.loop_closure] enabled
    /// = false`).
    #[arg(long)]
    pub scan_matching_only: bool,
    /// A daemon config whose `[slam]` is used (default: the built-in one).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Write the optimized trajectory here (TUM: timestamp x y z qx qy qz
    /// qw, one line per scan).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// The JSON printed.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SlamReport {
    /// Scans in the log.
    pub scans: usize,
    /// Loop-closure constraints found.
    pub loop_closures: u64,
    /// Matches rejected.
    pub rejected_matches: u64,
    /// Submaps built.
    pub submaps: usize,
    /// The SLAM's counters.
    pub stats: crate::pipeline::slam::SlamStats,
    /// Wall time per scan of the SLAM alone (parsing excluded), ms.
    pub ms_per_scan: f64,
    /// Scans per second (the same).
    pub scans_per_s: f64,
    /// Whether the log's odometry was used.
    pub odometry: bool,
    /// Loop closure on.
    pub loop_closure: bool,
    /// The metric, with `--relations`.
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub metric: Option<Evaluation>,
}

/// Reads a file, unpacking `.gz` and the first `.g2o`/`.clf`/`.log` in a
/// `.zip`.
pub fn read_log(path: &Path) -> anyhow::Result<String> {
    let name = path.to_string_lossy().to_ascii_lowercase();
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let mut text = String::new();
    if name.ends_with(".gz") {
        flate2::read::GzDecoder::new(&bytes[..])
            .read_to_string(&mut text)
            .with_context(|| format!("{}: not a gzip text file", path.display()))?;
    } else if name.ends_with(".zip") {
        let mut zip = zip::ZipArchive::new(std::io::Cursor::new(&bytes))
            .with_context(|| format!("{}: not a zip file", path.display()))?;
        let pick = (0..zip.len()).find(|&i| {
            zip.by_index(i).is_ok_and(|f| {
                let n = f.name().to_ascii_lowercase();
                !n.starts_with("__macosx")
                    && (n.ends_with(".g2o") || n.ends_with(".clf") || n.ends_with(".log"))
            })
        });
        let Some(i) = pick else {
            bail!("{}: no .g2o, .clf or .log inside", path.display());
        };
        zip.by_index(i)?
            .read_to_string(&mut text)
            .with_context(|| format!("{}: the log inside is not text", path.display()))?;
    } else {
        text = String::from_utf8(bytes)
            .with_context(|| format!("{}: not a text file", path.display()))?;
    }
    Ok(text)
}

fn guess_format(path: &Path) -> LogFormat {
    let n = path.to_string_lossy().to_ascii_lowercase();
    if n.ends_with(".g2o") || n.ends_with(".g2o.zip") || n.ends_with(".g2o.gz") {
        LogFormat::G2o
    } else {
        LogFormat::Carmen
    }
}

/// A log scan's valid readings as SLAM points (robot frame).
pub fn scan_points(s: &LogScan, out: &mut Vec<ScanPoint>) {
    out.clear();
    for (k, &r) in s.ranges.iter().enumerate() {
        if !(r.is_finite() && r > 0.0 && r < s.max_range) {
            continue;
        }
        let a = s.angle_min + k as f64 * s.angle_step;
        out.push(ScanPoint {
            x: (r as f64 * a.cos()) as f32,
            y: (r as f64 * a.sin()) as f32,
            kind: PointKind::Lidar,
        });
    }
}

/// Runs the SLAM over `scans`; returns the optimized trajectory and the
/// SLAM (for its counters) and the seconds it took.
pub fn run_scans(scans: &[LogScan], cfg: SlamConfig) -> (Vec<(f64, Pose)>, Slam, f64) {
    let mut slam = Slam::new(cfg, Pose::default());
    let mut pts = Vec::new();
    let start = Instant::now();
    for s in scans {
        scan_points(s, &mut pts);
        slam.step(s.t_s, &pts, s.odometry.as_ref());
    }
    slam.finish();
    let secs = start.elapsed().as_secs_f64();
    let traj: Vec<(f64, Pose)> = slam.trajectory().collect();
    (traj, slam, secs)
}

/// Writes a trajectory in TUM format.
pub fn write_tum(path: &Path, traj: &[(f64, Pose)]) -> anyhow::Result<()> {
    let mut f = std::io::BufWriter::new(
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?,
    );
    for (t, p) in traj {
        let (qz, qw) = ((p.yaw / 2.0).sin(), (p.yaw / 2.0).cos());
        writeln!(f, "{t:.6} {:.6} {:.6} 0 0 0 {qz:.9} {qw:.9}", p.x, p.y)?;
    }
    f.flush()?;
    Ok(())
}

/// The whole command.
pub fn run(args: &SlamArgs, mut cfg: SlamConfig) -> anyhow::Result<SlamReport> {
    if args.scan_matching_only {
        cfg.loop_closure.enabled = false;
    }
    cfg.validate().map_err(anyhow::Error::msg)?;
    let text = read_log(&args.log)?;
    let odometry = !args.no_odometry;
    let scans = match args.format.unwrap_or_else(|| guess_format(&args.log)) {
        LogFormat::Carmen => logs::parse_carmen(&text, odometry),
        LogFormat::G2o => logs::parse_g2o(&text, odometry),
    }
    .with_context(|| format!("{}", args.log.display()))?;
    if scans.is_empty() {
        bail!(
            "{}: no laser scans (FLASER or ROBOTLASER1 lines)",
            args.log.display()
        );
    }
    let (mut traj, slam, secs) = run_scans(&scans, cfg);
    traj.sort_by(|a, b| a.0.total_cmp(&b.0));
    if let Some(out) = &args.out {
        write_tum(out, &traj)?;
    }
    let metric = match &args.relations {
        None => None,
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            let rel = parse_relations(&text, -args.time_offset_s)
                .map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
            Some(evaluate(&Trajectory::new(&traj), &rel))
        }
    };
    let st = slam.stats();
    Ok(SlamReport {
        scans: scans.len(),
        loop_closures: st.loop_closures,
        rejected_matches: st.rejected_matches,
        submaps: st.submaps,
        stats: st,
        ms_per_scan: secs * 1e3 / scans.len() as f64,
        scans_per_s: scans.len() as f64 / secs.max(1e-9),
        odometry,
        loop_closure: cfg.loop_closure.enabled,
        metric,
    })
}
