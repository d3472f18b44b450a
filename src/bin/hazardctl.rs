//! `hazardctl`: the operator station's client for the hazard feed.

use std::collections::BTreeMap;
use std::io::Write;
use std::process::ExitCode;
use std::time::{Duration, SystemTime};

#[path = "hazardctl/map.rs"]
mod map;

use clap::{Parser, Subcommand};
use futures_util::FutureExt;
use hazardd::feed::client::FeedClient;
use hazardd::feed::protocol::{ClientMsg, ServerMsg, Topic};
use hazardd::hazard::{Hazard, HazardState};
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
                    write!(out, "{}", screen.hazard_table())?;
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
            u => format!("{:.1} {u}", v.value),
        })
        .unwrap_or_else(|| "-".into())
}

fn position(h: &Hazard) -> String {
    h.position
        .map(|p| format!("({:.1}, {:.1})", p[0], p[1]))
        .unwrap_or_else(|| "-".into())
}

/// How long ago a stamp was, compactly: 42s, 7m, 3h.
fn ago(utc: &str) -> String {
    humantime::parse_rfc3339(utc)
        .ok()
        .and_then(|t| SystemTime::now().duration_since(t).ok())
        .map(|d| match d.as_secs() {
            s if s < 120 => format!("{s}s"),
            s if s < 7200 => format!("{}m", s / 60),
            s => format!("{}h", s / 3600),
        })
        .unwrap_or_else(|| "?".into())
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

/// What the watch screen shows.
#[derive(Default)]
struct Screen {
    active: BTreeMap<String, Hazard>,
    health: Option<(String, Vec<ComponentReport>)>,
    /// When each active hazard was last detected (from health).
    last_detected: BTreeMap<String, String>,
    last_seq: Option<u64>,
    connection: String,
    /// Whether the list is live; when not, when it last was (UTC).
    live: bool,
    last_heard: Option<String>,
}

impl Screen {
    fn apply(&mut self, msg: &ServerMsg) {
        match msg {
            ServerMsg::Hazard { seq, hazard } => {
                self.last_seq = Some(*seq);
                if hazard.state == HazardState::Cleared {
                    self.active.remove(&hazard.id);
                } else {
                    self.active.insert(hazard.id.clone(), hazard.clone());
                }
            }
            ServerMsg::Subscribed { seq, .. } => self.last_seq = Some(*seq),
            ServerMsg::Health {
                status,
                components,
                last_detected,
                ..
            } => {
                self.health = Some((status.clone(), components.clone()));
                self.last_detected = last_detected.clone();
            }
            _ => {}
        }
    }

    /// The active hazards, most severe first.
    fn hazard_table(&self) -> String {
        // AGE: since the hazard was raised. SEEN: since it was last
        // detected (health carries it; a steady hazard sends no events).
        let mut s = format!(
            "{:<26} {:<9} {:<16} {:<18} {:<5} {:<5} {}\n",
            "KIND", "LEVEL", "MAP (x, y) m", "VALUE", "AGE", "SEEN", "ID"
        );
        let mut hs: Vec<&Hazard> = self.active.values().collect();
        hs.sort_by(|a, b| b.level.cmp(&a.level).then(a.kind.cmp(&b.kind)));
        for h in &hs {
            s += &format!(
                "{:<26} {:<9} {:<16} {:<18} {:<5} {:<5} {}\n",
                h.kind.as_str(),
                format!("{:?}", h.level).to_lowercase(),
                position(h),
                value(h),
                ago(&h.first_seen.utc),
                ago(self.last_detected.get(&h.id).unwrap_or(&h.last_seen.utc)),
                h.id
            );
        }
        if hs.is_empty() {
            s += "(no active hazards)\n";
        }
        s
    }

    fn render(&self) -> String {
        let mut s = String::from("\x1b[H\x1b[2J");
        s += &format!(
            "hazardctl watch — {} — seq {}\n\n",
            self.connection,
            self.last_seq
                .map(|s| s.to_string())
                .unwrap_or_else(|| "-".into())
        );
        if !self.live {
            s += &format!(
                "*** NOT LIVE: the list below is as of {} ***\n\n",
                self.last_heard.as_deref().unwrap_or("never")
            );
        }
        s += &self.hazard_table();
        if let Some((status, comps)) = &self.health {
            s += &format!("\nhealth: {status}\n{}", health_table(comps));
        }
        s
    }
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
            write!(std::io::stdout(), "{}", screen.render())?;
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
                    write!(std::io::stdout(), "{}", screen.render())?;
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
