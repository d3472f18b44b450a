//! Shared harness for end-to-end tests: starts the real `hazardd` binary on
//! 127.0.0.1 port 0 with a config in a temporary directory.

#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use hazardd::feed::client::FeedClient;
use hazardd::feed::protocol::{ClientMsg, ServerMsg, Topic};

/// A running daemon.
pub struct Daemon {
    pub child: Child,
    pub addr: String,
    pub dir: PathBuf,
    pub config_path: PathBuf,
    pub log: Arc<Mutex<Vec<String>>>,
}

/// Paths of the fixture files a test config points the monitors at.
pub struct Fixtures {
    pub dir: PathBuf,
    pub wireless: PathBuf,
    pub thermal_dir: PathBuf,
    pub state_dir: PathBuf,
}

impl Fixtures {
    /// Creates fixture files with healthy values in `dir`.
    pub fn new(dir: &Path) -> Fixtures {
        let thermal_dir = dir.join("thermal");
        std::fs::create_dir_all(thermal_dir.join("thermal_zone0")).unwrap();
        let f = Fixtures {
            dir: dir.to_path_buf(),
            wireless: dir.join("wireless"),
            thermal_dir,
            state_dir: dir.join("state"),
        };
        f.set_wifi_dbm(-50.0);
        f.set_cpu_c(45.0);
        f
    }

    /// Writes `/proc/net/wireless` with this signal level for wlan0.
    pub fn set_wifi_dbm(&self, dbm: f64) {
        let text = format!(
            "Inter-| sta-|   Quality        |   Discarded packets               | Missed | WE\n face | tus | link level noise |  nwid  crypt   frag  retry   misc | beacon | 22\n  wlan0: 0000   40.  {dbm:.0}.  -256        0      0      0      0      0        0\n"
        );
        write_atomic(&self.wireless, &text);
    }

    /// Writes thermal_zone0/temp in millidegrees.
    pub fn set_cpu_c(&self, c: f64) {
        write_atomic(
            &self.thermal_dir.join("thermal_zone0/temp"),
            &format!("{}\n", (c * 1000.0) as i64),
        );
    }

    /// A config for these fixtures, with `extra` TOML appended.
    pub fn config(&self, extra: &str) -> String {
        format!(
            r#"
[robot]
name = "test-robot"
[daemon]
state_dir = "{state}"
health_period_ms = 200
stall_timeout_ms = 1500
[feed]
bind = "127.0.0.1:0"
heartbeat_period_ms = 200
[tracker]
raise_after = 2
clear_after_ms = 800
update_interval_ms = 0
# Every change is an event here (the flood and replay tests count them).
value_smoothing_s = 0
deadband_ratio = 0
[tracker.deadband]
[monitors.internal]
period_ms = 100
thermal_dir = "{thermal}"
[monitors.wifi]
interface = "wlan0"
path = "{wireless}"
period_ms = 100
{extra}
"#,
            state = self.state_dir.display(),
            thermal = self.thermal_dir.display(),
            wireless = self.wireless.display(),
        )
    }
}

/// The foggy workshop at a quarter of the thermal pixels (debug builds
/// render slowly), written into `dir`.
pub fn workshop(dir: &Path) -> PathBuf {
    let scenario = std::fs::read_to_string("config/scenarios/foggy-workshop.toml")
        .unwrap()
        .replace("width = 640\nheight = 480", "width = 320\nheight = 240");
    let p = dir.join("workshop.toml");
    std::fs::write(&p, scenario).unwrap();
    p
}

/// config/demo.toml with its state in `dir` and its scenario at `scenario`.
pub fn demo_config(dir: &std::path::Path, scenario: &std::path::Path) -> String {
    let demo = std::fs::read_to_string("config/demo.toml").unwrap();
    let cfg = demo
        .replace(
            "state_dir = \"/tmp/hazardd-demo\"",
            &format!("state_dir = \"{}\"", dir.join("state").display()),
        )
        .replace(
            "scenario = \"scenarios/fire-demo.toml\"",
            &format!("scenario = \"{}\"", scenario.display()),
        )
        // Tests run side by side: each live view on a port of its own
        // (the daemon logs the one it got).
        .replace("bind = \"127.0.0.1:8765\"", "bind = \"127.0.0.1:0\"");
    assert!(
        cfg.contains(&scenario.display().to_string()),
        "the demo's [sim] scenario line changed"
    );
    cfg
}

/// Replace a file in one step so the monitor never reads half of it.
pub fn write_atomic(path: &Path, text: &str) {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, text).unwrap();
    std::fs::rename(&tmp, path).unwrap();
}

pub fn bin(name: &str) -> PathBuf {
    match name {
        "hazardd" => PathBuf::from(env!("CARGO_BIN_EXE_hazardd")),
        "hazardctl" => PathBuf::from(env!("CARGO_BIN_EXE_hazardctl")),
        other => panic!("unknown binary {other}"),
    }
}

/// Runs `hazardctl --addr ADDR map --out OUT` (the feed's map exported as
/// `hazardd map` writes it), asserts it succeeded and returns what it
/// printed (its JSON summary).
pub async fn hazardctl_map(addr: &str, out: &Path) -> Vec<u8> {
    let run = tokio::process::Command::new(bin("hazardctl"))
        .args(["--addr", addr, "map", "--out"])
        .arg(out)
        .output()
        .await
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    run.stdout
}

impl Daemon {
    /// Writes `config` to `dir/hazardd.toml` and starts the daemon.
    pub fn start(dir: &Path, config: &str) -> Daemon {
        Self::start_with_env(dir, config, &[])
    }

    /// Like [`Daemon::start`] with extra environment variables.
    pub fn start_with_env(dir: &Path, config: &str, env: &[(&str, &str)]) -> Daemon {
        let config_path = dir.join("hazardd.toml");
        std::fs::write(&config_path, config).unwrap();
        let mut cmd = Command::new(bin("hazardd"));
        cmd.arg("run")
            .arg("--config")
            .arg(&config_path)
            .arg("--feed-addr")
            .arg("127.0.0.1:0")
            .env("RUST_LOG", "info")
            .env("NO_COLOR", "1")
            .env_remove("NOTIFY_SOCKET")
            .env_remove("WATCHDOG_USEC")
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        for (k, v) in env {
            cmd.env(k, v);
        }
        let mut child = cmd.spawn().expect("start hazardd");
        let stderr = child.stderr.take().unwrap();
        let log = Arc::new(Mutex::new(Vec::new()));
        let (tx, rx) = std::sync::mpsc::channel();
        let log2 = log.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if let Some(i) = line.find("feed listening on ") {
                    let addr = line[i + "feed listening on ".len()..].trim().to_string();
                    let _ = tx.send(addr);
                }
                log2.lock().unwrap().push(line);
            }
        });
        let addr = match rx.recv_timeout(Duration::from_secs(10)) {
            Ok(a) => a,
            Err(_) => {
                let _ = child.kill();
                panic!("daemon did not start: {:?}", log.lock().unwrap());
            }
        };
        Daemon {
            child,
            addr,
            dir: dir.to_path_buf(),
            config_path,
            log,
        }
    }

    pub fn signal(&self, sig: &str) {
        let ok = Command::new("kill")
            .arg(format!("-{sig}"))
            .arg(self.child.id().to_string())
            .status()
            .unwrap()
            .success();
        assert!(ok, "kill -{sig} failed");
    }

    /// Waits until a log line contains `needle`.
    pub fn wait_log(&self, needle: &str, timeout: Duration) -> String {
        let end = Instant::now() + timeout;
        loop {
            if let Some(l) = self.log.lock().unwrap().iter().find(|l| l.contains(needle)) {
                return l.clone();
            }
            if Instant::now() > end {
                panic!(
                    "no log line with {needle:?}: {:#?}",
                    self.log.lock().unwrap()
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Waits for the process to exit.
    pub fn wait_exit(&mut self, timeout: Duration) -> Option<std::process::ExitStatus> {
        let end = Instant::now() + timeout;
        loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                return Some(s);
            }
            if Instant::now() > end {
                return None;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    pub async fn client(&self) -> FeedClient {
        FeedClient::connect(&self.addr, None)
            .await
            .expect("connect")
    }

    /// A raw connection with a 4 KB receive buffer: a client that can be
    /// made slow by not reading.
    pub fn slow_socket(&self) -> tokio::net::TcpStream {
        let sock =
            socket2::Socket::new(socket2::Domain::IPV4, socket2::Type::STREAM, None).unwrap();
        sock.set_recv_buffer_size(4096).unwrap();
        let addr: std::net::SocketAddr = self.addr.parse().unwrap();
        sock.connect(&addr.into()).unwrap();
        sock.set_nonblocking(true).unwrap();
        tokio::net::TcpStream::from_std(sock.into()).unwrap()
    }

    /// A client subscribed to hazards (and health), after the ack.
    pub async fn subscriber(&self, since: Option<u64>) -> FeedClient {
        let mut c = self.client().await;
        c.send(&ClientMsg::Subscribe {
            topics: vec![Topic::Hazards, Topic::Health],
            since_seq: since,
        })
        .await
        .unwrap();
        c
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Reads messages until `pred` matches one, or panics after `timeout`.
pub async fn wait_for<F>(c: &mut FeedClient, timeout: Duration, mut pred: F) -> ServerMsg
where
    F: FnMut(&ServerMsg) -> bool,
{
    let r = tokio::time::timeout(timeout, async {
        loop {
            match c.next().await {
                Ok(Some((_, m))) if pred(&m) => return m,
                Ok(Some(_)) => {}
                Ok(None) => panic!("server closed while waiting"),
                Err(e) => panic!("read error while waiting: {e}"),
            }
        }
    })
    .await;
    r.expect("timed out waiting for a message")
}

/// Waits for a hazard event of `kind` in `state`.
pub async fn wait_hazard(
    c: &mut FeedClient,
    kind: &str,
    state: &str,
    timeout: Duration,
) -> (u64, hazardd::hazard::Hazard) {
    match wait_for(c, timeout, |m| {
        matches!(m, ServerMsg::Hazard { hazard, .. }
            if hazard.kind.as_str() == kind
            && serde_json::to_value(hazard.state).unwrap() == state)
    })
    .await
    {
        ServerMsg::Hazard { seq, hazard } => (seq, hazard),
        _ => unreachable!(),
    }
}

/// Waits until every kind in `kinds` has been raised, in any order (the
/// monitors and sensors that raise them run independently).
pub async fn wait_raised(
    c: &mut FeedClient,
    kinds: &[&str],
    timeout: Duration,
) -> Vec<hazardd::hazard::Hazard> {
    let mut found: Vec<Option<hazardd::hazard::Hazard>> = vec![None; kinds.len()];
    let end = tokio::time::Instant::now() + timeout;
    while found.iter().any(Option::is_none) {
        let left = end.saturating_duration_since(tokio::time::Instant::now());
        let m = wait_for(c, left, |m| {
            matches!(m, ServerMsg::Hazard { hazard, .. }
            if hazard.state == hazardd::hazard::HazardState::Raised)
        })
        .await;
        if let ServerMsg::Hazard { hazard, .. } = m
            && let Some(i) = kinds.iter().position(|k| *k == hazard.kind.as_str())
        {
            found[i].get_or_insert(hazard);
        }
    }
    found.into_iter().flatten().collect()
}

/// The entry for component `name` in the next health report that has one
/// (a report sent while the daemon is still starting may not have it yet).
pub async fn component_health(c: &mut FeedClient, name: &str) -> hazardd::health::ComponentReport {
    match wait_for(c, Duration::from_secs(10), |m| {
        matches!(m, ServerMsg::Health { components, .. } if components.iter().any(|x| x.name == name))
    })
    .await
    {
        ServerMsg::Health { components, .. } => components
            .into_iter()
            .find(|x| x.name == name)
            .unwrap_or_else(|| panic!("{name} is not in the health report")),
        _ => unreachable!(),
    }
}
