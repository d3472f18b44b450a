//! The hazard log under the daemon: a second daemon on the same state
//! directory is refused, and a full disk loses no event a client received.

mod common;

use std::collections::BTreeSet;
use std::process::Command;
use std::time::Duration;

use common::{Daemon, Fixtures};
use hazardd::feed::protocol::ServerMsg;

const T: Duration = Duration::from_secs(15);

#[tokio::test]
async fn a_second_daemon_on_the_same_state_dir_exits_naming_the_first() {
    let dir = tempfile::tempdir().unwrap();
    let fx = Fixtures::new(dir.path());
    let first = Daemon::start(dir.path(), &fx.config(""));
    let second_dir = dir.path().join("second");
    std::fs::create_dir_all(&second_dir).unwrap();
    let cfg = second_dir.join("hazardd.toml");
    std::fs::write(&cfg, fx.config("")).unwrap();
    let out = tokio::time::timeout(
        T,
        tokio::process::Command::new(common::bin("hazardd"))
            .args(["run", "--feed-addr", "127.0.0.1:0", "--config"])
            .arg(&cfg)
            .env("NO_COLOR", "1")
            .output(),
    )
    .await
    .expect("the second daemon exits at once")
    .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains(&format!("pid {}", first.child.id())),
        "names the holder: {err}"
    );
    assert!(err.contains("another hazardd"), "{err}");
    // The first one is unharmed.
    let mut c = first.subscriber(None).await;
    common::component_health(&mut c, "hub").await;
}

/// Mounts a small tmpfs (root only; skipped elsewhere, required in CI).
struct Tmpfs(std::path::PathBuf);

impl Tmpfs {
    fn mount(at: &std::path::Path, size: &str) -> Option<Tmpfs> {
        std::fs::create_dir_all(at).unwrap();
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(at)
            .status()
            .is_ok_and(|s| s.success());
        if !ok {
            assert!(
                std::env::var_os("CI").is_none(),
                "CI runs as root and must be able to mount a tmpfs"
            );
            eprintln!("SKIPPED: cannot mount a tmpfs here (not root?)");
            return None;
        }
        Some(Tmpfs(at.to_path_buf()))
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.0).status();
    }
}

/// Fills the file system holding `dir` until it is full.
fn fill(dir: &std::path::Path) -> std::path::PathBuf {
    use std::io::Write;
    let path = dir.join("filler");
    let mut f = std::fs::File::create(&path).unwrap();
    let block = vec![0u8; 4096];
    while f.write_all(&block).is_ok() {}
    while f.write_all(&block[..64]).is_ok() {}
    let _ = f.sync_all();
    path
}

/// The next hazard event, its seq noted in `received`.
async fn next_hazard(
    c: &mut hazardd::feed::client::FeedClient,
    received: &mut BTreeSet<u64>,
) -> (String, String, String) {
    let end = tokio::time::Instant::now() + T;
    loop {
        let m = tokio::time::timeout_at(end, c.next())
            .await
            .expect("a hazard event")
            .unwrap()
            .unwrap()
            .1;
        if let ServerMsg::Hazard { seq, hazard } = m {
            received.insert(seq);
            let state = serde_json::to_value(hazard.state).unwrap();
            return (
                hazard.kind.as_str().to_string(),
                hazard.details["key"]
                    .as_str()
                    .unwrap_or_default()
                    .to_string(),
                state.as_str().unwrap_or_default().to_string(),
            );
        }
    }
}

/// Reads events until `kind`/`state` (any key when `key` is empty).
async fn until(
    c: &mut hazardd::feed::client::FeedClient,
    received: &mut BTreeSet<u64>,
    kind: &str,
    key: &str,
    state: &str,
) {
    loop {
        let (k, ky, st) = next_hazard(c, received).await;
        if k == kind && (key.is_empty() || ky == key) && st == state {
            return;
        }
    }
}

#[tokio::test]
async fn a_full_disk_keeps_the_feed_live_and_the_log_gets_every_event_back() {
    let dir = tempfile::tempdir().unwrap();
    let fx = Fixtures::new(dir.path());
    let Some(_fs) = Tmpfs::mount(&fx.state_dir, "2m") else {
        return;
    };
    let d = Daemon::start(dir.path(), &fx.config(""));
    let mut c = d.subscriber(None).await;
    let mut received = BTreeSet::new();
    let filler = fill(&fx.state_dir);
    // A dead spot: its raise is the first write that fails, and the log's
    // own disk_full follows on the feed.
    fx.set_wifi_dbm(-95.0);
    until(&mut c, &mut received, "wifi_dead_spot", "", "raised").await;
    until(&mut c, &mut received, "disk_full", "hazard_log", "raised").await;
    fx.set_wifi_dbm(-50.0);
    until(&mut c, &mut received, "wifi_dead_spot", "", "cleared").await;
    // More events while the disk is full.
    for _ in 0..2 {
        fx.set_wifi_dbm(-95.0);
        until(&mut c, &mut received, "wifi_dead_spot", "", "raised").await;
        fx.set_wifi_dbm(-50.0);
        until(&mut c, &mut received, "wifi_dead_spot", "", "cleared").await;
    }
    let h = common::component_health(&mut c, "hub").await;
    assert!(h.message.contains("not durable"), "{}", h.message);
    // Space returns: the log catches up and disk_full clears.
    std::fs::remove_file(&filler).unwrap();
    until(&mut c, &mut received, "disk_full", "hazard_log", "cleared").await;
    d.signal("TERM");
    drop(c);
    let mut d = d;
    assert!(d.wait_exit(T).unwrap().success());
    let text = std::fs::read_to_string(fx.state_dir.join("hazards.jsonl")).unwrap();
    assert!(text.ends_with('\n'));
    let mut on_disk = Vec::new();
    for line in text.lines() {
        match serde_json::from_str::<ServerMsg>(line) {
            Ok(ServerMsg::Hazard { seq, .. }) => on_disk.push(seq),
            other => panic!("not one record per line: {line:?} ({other:?})"),
        }
    }
    assert!(
        on_disk.windows(2).all(|w| w[1] == w[0] + 1),
        "seqs contiguous and unique: {on_disk:?}"
    );
    let missing: Vec<_> = received.iter().filter(|s| !on_disk.contains(s)).collect();
    assert!(
        missing.is_empty(),
        "received live but not in the log: {missing:?}"
    );
    assert!(received.len() >= 8, "{received:?}");
}
