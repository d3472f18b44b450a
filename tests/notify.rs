//! sd_notify without systemd: a Unix datagram socket stands in for the
//! service manager.

mod common;

use std::os::unix::net::UnixDatagram;
use std::time::{Duration, Instant};

use common::{Daemon, Fixtures, wait_hazard};

/// Collects datagrams in a thread: like systemd, the test must keep
/// reading, or the small datagram queue fills and the sender blocks.
struct Manager {
    rx: std::sync::mpsc::Receiver<String>,
}

impl Manager {
    fn bind(path: &std::path::Path) -> Manager {
        let sock = UnixDatagram::bind(path).unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            while let Ok(n) = sock.recv(&mut buf) {
                if tx
                    .send(String::from_utf8_lossy(&buf[..n]).to_string())
                    .is_err()
                {
                    return;
                }
            }
        });
        Manager { rx }
    }

    /// Forgets what arrived so far.
    fn drain(&self) {
        while self.rx.try_recv().is_ok() {}
    }

    /// Messages received until `for_` has passed.
    fn recv_for(&self, for_: Duration) -> Vec<String> {
        let end = Instant::now() + for_;
        let mut out = vec![];
        while let Some(left) = end.checked_duration_since(Instant::now()) {
            if let Ok(m) = self.rx.recv_timeout(left) {
                out.push(m);
            }
        }
        out
    }
}

#[tokio::test]
async fn ready_watchdog_and_watchdog_withheld_while_a_task_stalls() {
    let dir = tempfile::tempdir().unwrap();
    let fx = Fixtures::new(dir.path());
    let sock_path = dir.path().join("notify.sock");
    let sock = Manager::bind(&sock_path);
    let ambient = dir.path().join("ambient");
    std::fs::write(&ambient, "30000\n").unwrap();
    let extra = format!(
        "[monitors.ambient]\nenabled = true\npath = \"{}\"\nperiod_ms = 100\n",
        ambient.display()
    );
    let cfg = fx.config(&extra);
    let t0 = Instant::now();
    let d = Daemon::start_with_env(
        dir.path(),
        &cfg,
        &[
            ("NOTIFY_SOCKET", sock_path.to_str().unwrap()),
            ("WATCHDOG_USEC", "400000"),
        ],
    );
    let mut msgs: Vec<String> = sock
        .rx
        .recv_timeout(Duration::from_secs(5))
        .into_iter()
        .collect();
    eprintln!(
        "first notification {:?} after spawning the daemon",
        t0.elapsed()
    );
    let end = Instant::now() + Duration::from_millis(1500);
    while let Some(left) = end.checked_duration_since(Instant::now()) {
        msgs.extend(sock.rx.recv_timeout(left));
    }
    let ready_at = msgs
        .iter()
        .position(|m| m.contains("READY=1"))
        .expect("READY=1");
    let pings = msgs.iter().filter(|m| m.contains("WATCHDOG=1")).count();
    assert!(pings >= 3, "watchdog pings while healthy: {msgs:?}");
    assert!(
        msgs[..ready_at].iter().all(|m| !m.contains("WATCHDOG=1")),
        "no ping before READY"
    );
    assert!(msgs.iter().any(|m| m.contains("STATUS=")), "{msgs:?}");

    // Point the ambient monitor at a FIFO with no writer: its read never
    // returns, like a wedged hwmon driver.
    let fifo = dir.path().join("wedged");
    assert!(
        std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap()
            .success()
    );
    std::fs::write(
        &d.config_path,
        cfg.replace(ambient.to_str().unwrap(), fifo.to_str().unwrap()),
    )
    .unwrap();
    let mut c = d.subscriber(None).await;
    d.signal("HUP");
    d.wait_log("task stalled", Duration::from_secs(5));
    let (_, h) = wait_hazard(&mut c, "task_failure", "raised", Duration::from_secs(5)).await;
    assert_eq!(h.details["key"], "monitor.ambient");
    assert_eq!(h.details["error"], "stalled");
    sock.drain();
    let msgs = sock.recv_for(Duration::from_millis(1000));
    assert!(
        msgs.iter().all(|m| !m.contains("WATCHDOG=1")),
        "watchdog must be withheld while a task is stalled: {msgs:?}"
    );
    // Unwedge it: the read completes, the task beats again, pings resume.
    std::fs::write(&fifo, "31000\n").unwrap();
    let msgs = sock.recv_for(Duration::from_millis(1500));
    assert!(
        msgs.iter().any(|m| m.contains("WATCHDOG=1")),
        "pings resume: {msgs:?}"
    );
    sock.drain();
    d.signal("HUP");
    let msgs = sock.recv_for(Duration::from_millis(300));
    assert!(
        msgs.iter().any(|m| m.contains("RELOADING=1")),
        "{msgs:?} {:#?}",
        d.log.lock().unwrap()
    );
    sock.drain();
    d.signal("TERM");
    let msgs = sock.recv_for(Duration::from_millis(500));
    assert!(msgs.iter().any(|m| m.contains("STOPPING=1")), "{msgs:?}");
}
