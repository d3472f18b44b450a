//! `hazardctl`: the operator station's client for the hazard feed.

use std::io::Write;
use std::process::ExitCode;
use std::time::{Duration, SystemTime};

#[path = "hazardctl/map.rs"]
mod map;
#[path = "hazardctl/watch.rs"]
mod watch;

use watch::Screen;

use clap::{Parser, Subcommand};
use futures_util::FutureExt;
use hazardd::feed::client::FeedClient;
use hazardd::feed::protocol::{ClientMsg, ServerMsg, Topic};
use hazardd::hazard::Hazard;
use hazardd::health::ComponentReport;

#[derive(Parser)]
#[command(
    name = "hazardctl",
    version,
    about = "Operator client for the hazardd feed"
)]
struct Cli {
    /// The feed's address.
    #[arg(long, default_value = "127.0.0.1:7700", global = true)]
    addr: String,
    /// Token, when the feed requires one.
    #[arg(long, env = "HAZARDCTL_TOKEN", global = true)]
    token: Option<String>,
    /// Print the raw JSON messages, one per line (for scripts).
    #[arg(long, global = true)]
    json: bool,
    /// Give up after this many seconds without the answer: the whole of
    /// `active`, `health` and `history`; each connection's `hello` for
    /// `watch`. A stalled daemon or a half-open connection must not hang
    /// a script or the operator's screen.
    #[arg(long, global = true, default_value_t = 10.0)]
    timeout_s: f64,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Live table of active hazards and health; reconnects by itself.
    Watch {
        /// Exit after this many seconds (for scripts and tests).
        #[arg(long)]
        duration_s: Option<f64>,
    },
    /// Print hazard events from the durable log, then exit.
    History {
        /// Only events with a seq greater than this.
        #[arg(long, default_value_t = 0)]
        since: u64,
    },
    /// Print the active hazards (the watch table, once), then exit.
    Active,
    /// Print the current health report, then exit.
    Health,
    /// Write the daemon's stitched hazard map into DIR, as `hazardd map`
    /// does (occupancy.pgm + .yaml, LAYER.npy and LAYER.png, map.json),
    /// and print a JSON summary.
    Map {
        /// The directory to write (created if needed).
        #[arg(long)]
        out: std::path::PathBuf,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let rt = match tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("hazardctl: {e}");
            return ExitCode::FAILURE;
        }
    };
    let limit = Duration::try_from_secs_f64(cli.timeout_s).unwrap_or(Duration::from_secs(10));
    let (addr, token, json) = (cli.addr.as_str(), cli.token.as_deref(), cli.json);
    let r = rt.block_on(async {
        let once = match cli.command {
            Command::Watch { duration_s } => {
                return watch(addr, token, json, duration_s, limit).await;
            }
            Command::History { since } => history(addr, token, json, since).boxed_local(),
            Command::Active => active(addr, token, json).boxed_local(),
            Command::Health => health(addr, token, json).boxed_local(),
            Command::Map { ref out } => map::run(addr, token, out).boxed_local(),
        };
        tokio::time::timeout(limit, once)
            .await
            .unwrap_or_else(|_| anyhow::bail!("no answer from {addr} within {limit:?}"))
    });
    match r {
        Ok(()) => ExitCode::SUCCESS,
        // `hazardctl history | head`: the reader has what it wanted.
        Err(e) if hazardd::offline::is_broken_pipe(&e) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("hazardctl: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Connects (authenticating when given a token) and subscribes.
async fn subscribe(
    addr: &str,
    token: Option<&str>,
    topics: &[Topic],
    since_seq: Option<u64>,
) -> anyhow::Result<FeedClient> {
    let mut c = FeedClient::connect(addr, token).await?;
    c.send(&ClientMsg::Subscribe {
        topics: topics.to_vec(),
        since_seq,
    })
    .await?;
    Ok(c)
}

async fn history(addr: &str, token: Option<&str>, json: bool, since: u64) -> anyhow::Result<()> {
    let mut c = subscribe(addr, token, &[Topic::Hazards], Some(since)).await?;
    let mut out = std::io::stdout().lock();
    while let Some((raw, msg)) = c.next().await? {
        match msg {
            ServerMsg::Hazard { seq, hazard } => {
                if json {
                    writeln!(out, "{raw}")?;
                } else {
                    writeln!(
                        out,
                        "{seq:>6}  {:<8} {:<24} {:<8} {:<20} {}",
                        format!("{:?}", hazard.state).to_lowercase(),
                        hazard.kind.as_str(),
                        format!("{:?}", hazard.level).to_lowercase(),
                        value(&hazard),
                        hazard.last_seen.utc
                    )?;
                }
            }
            ServerMsg::Subscribed { .. } => return Ok(()),
            ServerMsg::Error { code, message } => eprintln!("hazardctl: {code}: {message}"),
            _ => {}
        }
    }
    anyhow::bail!("server closed the connection before the history ended")
}

/// A subscription without `since_seq` replays exactly the active hazards,
/// then says `subscribed`: that is the list, as the watch screen would
/// show it on connecting.
async fn active(addr: &str, token: Option<&str>, json: bool) -> anyhow::Result<()> {
    let mut c = subscribe(addr, token, &[Topic::Hazards], None).await?;
    let mut screen = Screen::default();
    let mut out = std::io::stdout().lock();
    while let Some((raw, msg)) = c.next().await? {
        match &msg {
            ServerMsg::Hazard { .. } if json => writeln!(out, "{raw}")?,
            ServerMsg::Subscribed { .. } => {
                if !json {
                    write!(out, "{}", screen.table())?;
                }
                return Ok(());
            }
            ServerMsg::Error { code, message } => anyhow::bail!("server error {code}: {message}"),
            _ => {}
        }
        screen.apply(&msg);
    }
    anyhow::bail!("server closed the connection before the list ended")
}

async fn health(addr: &str, token: Option<&str>, json: bool) -> anyhow::Result<()> {
    let mut c = subscribe(addr, token, &[Topic::Health], None).await?;
    while let Some((raw, msg)) = c.next().await? {
        if let ServerMsg::Health {
            status,
            components,
            active_hazards,
            system,
            ..
        } = msg
        {
            if json {
                writeln!(std::io::stdout(), "{raw}")?;
            } else {
                writeln!(
                    std::io::stdout(),
                    "status: {status}, {active_hazards} active hazard(s)"
                )?;
                writeln!(std::io::stdout(), "system: {system}")?;
                write!(std::io::stdout(), "{}", health_table(&components))?;
            }
            return Ok(());
        }
    }
    anyhow::bail!("server closed the connection before sending health")
}

fn value(h: &Hazard) -> String {
    h.value
        .as_ref()
        .map(|v| match v.unit.as_str() {
            "degC" => format!("{:.1} °C", v.value),
            "smoke_level" => format!("smoke {:.2}", v.value),
            "LRR" => format!("LRR {:.2}", v.value),
            u => format!("{:.1} {u}", v.value),
        })
        .unwrap_or_else(|| "-".into())
}

fn position(h: &Hazard) -> String {
    h.position
        .map(|p| format!("({:.1}, {:.1})", p[0], p[1]))
        .unwrap_or_else(|| "-".into())
}

fn health_table(components: &[ComponentReport]) -> String {
    let mut s = String::new();
    for c in components {
        let rate = match c.expected_hz {
            Some(e) => format!("{:.1}/{:.1} Hz", c.rate_hz, e),
            None => format!("{:.1} Hz", c.rate_hz),
        };
        s += &format!(
            "  {:<18} {:<9} {:<14} drops {:<5} errors {:<5} {}\n",
            c.name,
            format!("{:?}", c.state).to_lowercase(),
            rate,
            c.drops,
            c.parse_errors,
            c.message
        );
    }
    s
}

/// The screen for this terminal: its size (80×24 when not a terminal),
/// colour only on a terminal and never with NO_COLOR set (no-color.org).
fn draw(screen: &Screen) -> String {
    use std::io::IsTerminal;
    let (w, h) = watch::terminal_size().unwrap_or(watch::DEFAULT_SIZE);
    let colour = std::io::stdout().is_terminal() && std::env::var_os("NO_COLOR").is_none();
    screen.frame(w, h, colour)
}

async fn watch(
    addr: &str,
    token: Option<&str>,
    json: bool,
    duration_s: Option<f64>,
    hello_limit: Duration,
) -> anyhow::Result<()> {
    let deadline = duration_s.map(|d| tokio::time::Instant::now() + Duration::from_secs_f64(d));
    let mut screen = Screen::default();
    let mut backoff = Duration::from_millis(200);
    loop {
        let session = watch_session(addr, token, json, hello_limit, &mut screen);
        let r = match deadline {
            Some(d) => match tokio::time::timeout_at(d, session).await {
                Ok(r) => r,
                Err(_) => return Ok(()),
            },
            None => session.await,
        };
        let why = match r {
            Ok(()) => "connection closed".to_string(),
            Err(e) => format!("{e:#}"),
        };
        screen.connection = format!("disconnected ({why}); reconnecting");
        screen.live = false;
        if json {
            eprintln!("hazardctl: {why}; reconnecting");
        } else {
            write!(std::io::stdout(), "{}", draw(&screen))?;
            let _ = std::io::stdout().flush();
        }
        let sleep = tokio::time::sleep(backoff);
        match deadline {
            Some(d) if tokio::time::Instant::now() + backoff >= d => return Ok(()),
            _ => sleep.await,
        }
        backoff = (backoff * 2).min(Duration::from_secs(5));
    }
}

/// How long `watch` waits when the daemon did not say how often it beats.
const DEFAULT_HEARTBEAT: Duration = Duration::from_secs(1);

/// Heartbeat periods of silence after which the feed counts as stalled.
const SILENT_PERIODS: u32 = 3;

async fn watch_session(
    addr: &str,
    token: Option<&str>,
    json: bool,
    hello_limit: Duration,
    screen: &mut Screen,
) -> anyhow::Result<()> {
    // After a reconnect, resume from the last seq seen: nothing is lost.
    let topics = [Topic::Hazards, Topic::Health];
    let mut c = tokio::time::timeout(
        hello_limit,
        subscribe(addr, token, &topics, screen.last_seq),
    )
    .await
    .map_err(|_| anyhow::anyhow!("no hello from {addr} within {hello_limit:?}"))??;
    // A stopped daemon or a cut link can leave the connection open and
    // quiet: the heartbeat is what proves the list is live.
    let period = match &c.hello {
        ServerMsg::Hello {
            heartbeat_period_ms: Some(ms),
            ..
        } => Duration::from_millis(*ms),
        _ => DEFAULT_HEARTBEAT,
    };
    let silent_limit = (period * SILENT_PERIODS).max(Duration::from_secs(1));
    let mut heard = tokio::time::Instant::now();
    screen.connection = format!("connected to {addr}");
    screen.live = true;
    let mut ping = tokio::time::interval(Duration::from_secs(10));
    let mut redraw = tokio::time::interval(Duration::from_millis(250));
    let mut dirty = true;
    loop {
        tokio::select! {
            _ = ping.tick() => c.send(&ClientMsg::Ping { id: None }).await?,
            _ = redraw.tick() => {
                let silent = heard.elapsed();
                if silent > silent_limit {
                    anyhow::bail!(
                        "feed silent for {:.1} s (heartbeats every {:.1} s)",
                        silent.as_secs_f64(),
                        period.as_secs_f64()
                    );
                }
                if dirty && !json {
                    write!(std::io::stdout(), "{}", draw(screen))?;
                    std::io::stdout().flush()?;
                    dirty = false;
                }
            }
            m = c.next() => {
                let Some((raw, msg)) = m? else { return Ok(()) };
                heard = tokio::time::Instant::now();
                screen.last_heard = Some(hazardd::hazard::utc_string(SystemTime::now()));
                if json {
                    writeln!(std::io::stdout(), "{raw}")?;
                }
                if let ServerMsg::Error { code, message } = &msg {
                    screen.connection = format!("server error {code}: {message}");
                }
                if let ServerMsg::Goodbye { reason } = &msg {
                    anyhow::bail!("server said goodbye: {reason}");
                }
                screen.apply(&msg);
                dirty = true;
            }
        }
    }
}
