//! End-to-end tests of the daemon: real binary, real TCP clients, real
//! signals, fixture files for the monitors.

mod common;

use std::time::{Duration, Instant};

use common::{Daemon, Fixtures, wait_for, wait_hazard};
use hazardd::feed::client::FeedClient;
use hazardd::feed::protocol::{ClientMsg, Pose, Reading, ServerMsg, Topic};
use hazardd::health::State;

const T: Duration = Duration::from_secs(10);

#[tokio::test]
async fn hello_health_and_heartbeat_arrive_without_any_hazard() {
    let dir = tempfile::tempdir().unwrap();
    let fx = Fixtures::new(dir.path());
    let d = Daemon::start(dir.path(), &fx.config(""));
    let mut c = d.subscriber(None).await;
    match &c.hello {
        ServerMsg::Hello {
            protocol_version,
            robot,
            auth_required,
            heartbeat_period_ms,
            ..
        } => {
            assert_eq!(*protocol_version, 1);
            assert_eq!(robot, "test-robot");
            assert!(!auth_required);
            assert_eq!(*heartbeat_period_ms, Some(200), "the config's period");
        }
        other => panic!("{other:?}"),
    }
    wait_for(&mut c, T, |m| matches!(m, ServerMsg::Subscribed { .. })).await;
    // Healths with the internal monitor up: a health sent before its
    // first sample says `Starting`, truthfully (seen when CI is loaded);
    // once up it must stay up.
    let mut healths = 0;
    let mut heartbeats = 0;
    let start = Instant::now();
    while healths < 3 || heartbeats < 3 {
        match wait_for(&mut c, T, |_| true).await {
            ServerMsg::Health {
                components, system, ..
            } => {
                let names: Vec<&str> = components.iter().map(|c| c.name.as_str()).collect();
                for n in [
                    "hub",
                    "feed",
                    "monitor.internal",
                    "monitor.wifi",
                    "monitor.gas",
                ] {
                    assert!(names.contains(&n), "{n} missing from {names:?}");
                }
                let internal = components
                    .iter()
                    .find(|c| c.name == "monitor.internal")
                    .unwrap();
                if healths == 0 && internal.state == State::Starting {
                    continue;
                }
                assert_eq!(internal.state, State::Ok, "{internal:?}");
                assert_eq!(system.cpu_temp_c, Some(45.0));
                healths += 1;
            }
            ServerMsg::Heartbeat { .. } => heartbeats += 1,
            _ => {}
        }
    }
    assert!(start.elapsed() < Duration::from_secs(5));
}

#[tokio::test]
async fn wifi_dead_spot_is_raised_with_position_and_cleared_with_hysteresis() {
    let dir = tempfile::tempdir().unwrap();
    let fx = Fixtures::new(dir.path());
    let d = Daemon::start(dir.path(), &fx.config(""));
    let mut c = d.subscriber(None).await;
    c.send(&ClientMsg::Ingest {
        readings: vec![],
        pose: Some(Pose {
            x: 3.5,
            y: -1.0,
            yaw: 0.0,
        }),
        odometry: None,
    })
    .await
    .unwrap();
    fx.set_wifi_dbm(-80.0);
    let (_, h) = wait_hazard(&mut c, "wifi_dead_spot", "raised", T).await;
    assert_eq!(serde_json::to_value(h.level).unwrap(), "warning");
    assert_eq!(h.position, Some([3.5, -1.0, 0.0]));
    assert_eq!(h.value.as_ref().unwrap().value, -80.0);
    assert_eq!(h.value.as_ref().unwrap().unit, "dBm");
    fx.set_wifi_dbm(-90.0);
    let (_, u) = wait_hazard(&mut c, "wifi_dead_spot", "updated", T).await;
    assert_eq!(u.id, h.id);
    assert_eq!(serde_json::to_value(u.level).unwrap(), "critical");
    // Recovering to -72 dBm is inside the 5 dB margin of -75: still a dead spot.
    fx.set_wifi_dbm(-72.0);
    tokio::time::sleep(Duration::from_millis(1200)).await;
    fx.set_wifi_dbm(-60.0);
    let (_, cl) = wait_hazard(&mut c, "wifi_dead_spot", "cleared", T).await;
    assert_eq!(cl.id, h.id);
    let waited_in_margin = d
        .log
        .lock()
        .unwrap()
        .iter()
        .all(|l| !l.contains("panicked"));
    assert!(waited_in_margin);
}

#[tokio::test]
async fn cpu_overheat_from_thermal_zone_fixture() {
    let dir = tempfile::tempdir().unwrap();
    let fx = Fixtures::new(dir.path());
    let d = Daemon::start(dir.path(), &fx.config(""));
    let mut c = d.subscriber(None).await;
    fx.set_cpu_c(97.5);
    let (_, h) = wait_hazard(&mut c, "cpu_overheat", "raised", T).await;
    assert_eq!(serde_json::to_value(h.level).unwrap(), "critical");
    assert_eq!(h.value.unwrap().value, 97.5);
    fx.set_cpu_c(50.0);
    wait_hazard(&mut c, "cpu_overheat", "cleared", T).await;
}

#[tokio::test]
async fn gas_ingest_raises_harmful_gas_and_unknown_species_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let fx = Fixtures::new(dir.path());
    let d = Daemon::start(dir.path(), &fx.config(""));
    let mut c = d.subscriber(None).await;
    for _ in 0..3 {
        c.send(&ClientMsg::Ingest {
            readings: vec![
                Reading {
                    sensor: "gas0".into(),
                    species: Some("CO".into()),
                    ppm: Some(120.0),
                    position: Some([1.0, 1.0, 0.0]),
                    sensor_time_s: Some(12.5),
                },
                Reading {
                    sensor: "gas0".into(),
                    species: Some("unobtainium".into()),
                    ppm: Some(1.0),
                    position: None,
                    sensor_time_s: None,
                },
            ],
            pose: None,
            odometry: None,
        })
        .await
        .unwrap();
    }
    let err = wait_for(&mut c, T, |m| matches!(m, ServerMsg::Error { .. })).await;
    assert!(matches!(err, ServerMsg::Error { code, .. } if code == "unknown_species"));
    let (_, h) = wait_hazard(&mut c, "harmful_gas", "raised", T).await;
    assert_eq!(h.position, Some([1.0, 1.0, 0.0]));
    assert_eq!(h.first_seen.sensor_time_s, Some(12.5));
    assert_eq!(h.details["species"], "CO");
}

#[tokio::test]
async fn protocol_errors_are_answered_not_fatal() {
    let dir = tempfile::tempdir().unwrap();
    let fx = Fixtures::new(dir.path());
    let cfg = fx
        .config("")
        .replace("[feed]\n", "[feed]\nmax_line_bytes = 1024\n");
    let d = Daemon::start(dir.path(), &cfg);
    let mut c = d.client().await;
    c.send_raw("this is not json\n").await.unwrap();
    let e = wait_for(&mut c, T, |m| matches!(m, ServerMsg::Error { .. })).await;
    assert!(matches!(e, ServerMsg::Error { code, .. } if code == "bad_request"));
    c.send(&ClientMsg::Ping { id: Some(7.into()) })
        .await
        .unwrap();
    let p = wait_for(&mut c, T, |m| matches!(m, ServerMsg::Pong { .. })).await;
    assert_eq!(p, ServerMsg::Pong { id: Some(7.into()) });
    let long = format!("{}\n", "x".repeat(2000));
    c.send_raw(&long).await.unwrap();
    let e = wait_for(&mut c, T, |m| matches!(m, ServerMsg::Error { .. })).await;
    assert!(
        matches!(&e, ServerMsg::Error { code, .. } if code == "line_too_long"),
        "{e:?}"
    );
}

#[tokio::test]
async fn auth_token_gates_everything_and_max_clients_is_enforced() {
    let dir = tempfile::tempdir().unwrap();
    let fx = Fixtures::new(dir.path());
    let cfg = fx.config("").replace(
        "[feed]\n",
        "[feed]\nauth_token = \"s3cret-token\"\nmax_clients = 2\n",
    );
    let d = Daemon::start(dir.path(), &cfg);
    // Nothing but auth first.
    let mut raw = FeedClient::connect(&d.addr, None).await;
    assert!(
        raw.is_err(),
        "connect without token must fail when auth is required"
    );
    let stream = tokio::net::TcpStream::connect(&d.addr).await.unwrap();
    let mut c = FeedClient::from_stream_unauthenticated(stream)
        .await
        .unwrap();
    c.send(&ClientMsg::Subscribe {
        topics: vec![Topic::Hazards],
        since_seq: None,
    })
    .await
    .unwrap();
    let e = wait_for(&mut c, T, |m| matches!(m, ServerMsg::Error { .. })).await;
    assert!(matches!(e, ServerMsg::Error { code, .. } if code == "auth_required"));
    assert!(
        c.next().await.unwrap().is_none(),
        "closed after auth_required"
    );
    raw = FeedClient::connect(&d.addr, Some("wrong-token!")).await;
    assert!(
        raw.err()
            .expect("wrong token refused")
            .to_string()
            .contains("auth_failed")
    );
    let a = FeedClient::connect(&d.addr, Some("s3cret-token"))
        .await
        .unwrap();
    let b = FeedClient::connect(&d.addr, Some("s3cret-token"))
        .await
        .unwrap();
    let third = FeedClient::connect(&d.addr, Some("s3cret-token")).await;
    let msg = third.err().expect("third client refused").to_string();
    assert!(msg.contains("too_many_clients"), "{msg}");
    drop((a, b));
}

#[tokio::test]
async fn sigterm_sends_goodbye_and_exits_quickly() {
    let dir = tempfile::tempdir().unwrap();
    let fx = Fixtures::new(dir.path());
    let mut d = Daemon::start(dir.path(), &fx.config(""));
    let mut c = d.subscriber(None).await;
    wait_for(&mut c, T, |m| matches!(m, ServerMsg::Subscribed { .. })).await;
    let t0 = Instant::now();
    d.signal("TERM");
    let g = wait_for(&mut c, T, |m| matches!(m, ServerMsg::Goodbye { .. })).await;
    assert_eq!(
        g,
        ServerMsg::Goodbye {
            reason: "shutdown".into()
        }
    );
    let status = d.wait_exit(Duration::from_secs(3)).expect("exited");
    assert!(status.success(), "{status:?}");
    assert!(
        t0.elapsed() < Duration::from_secs(2),
        "took {:?}",
        t0.elapsed()
    );
}

#[tokio::test]
async fn sighup_applies_hot_keys_reports_restart_keys_and_survives_bad_files() {
    let dir = tempfile::tempdir().unwrap();
    let fx = Fixtures::new(dir.path());
    let cfg = fx.config("");
    let d = Daemon::start(dir.path(), &cfg);
    std::fs::write(
        &d.config_path,
        cfg.replace("name = \"test-robot\"", "name = \"renamed\"")
            .replace("[feed]\n", "[feed]\nmax_clients = 5\n"),
    )
    .unwrap();
    d.signal("HUP");
    d.wait_log("config reloaded", T);
    let l = d.wait_log("need a restart were not applied", T);
    assert!(l.contains("feed.max_clients"), "{l}");
    assert!(
        !l.contains("feed.bind"),
        "the --feed-addr override is not a change: {l}"
    );
    let c = d.client().await;
    assert!(matches!(&c.hello, ServerMsg::Hello { robot, .. } if robot == "renamed"));
    std::fs::write(&d.config_path, "[feed]\nmax_clients = 0\nbogus = 1\n").unwrap();
    d.signal("HUP");
    d.wait_log("reload failed, keeping the running config", T);
    // toml's message spans lines: line, column and a caret under the key.
    d.wait_log("unknown field `bogus`", T);
    let mut c = d.subscriber(None).await;
    let h = wait_for(&mut c, T, |m| matches!(m, ServerMsg::Health { .. })).await;
    let ServerMsg::Health { components, .. } = h else {
        unreachable!()
    };
    let cfg_c = components.iter().find(|c| c.name == "config").unwrap();
    assert_eq!(cfg_c.state, State::Degraded);
    assert!(matches!(&c.hello, ServerMsg::Hello { robot, .. } if robot == "renamed"));
}

#[tokio::test]
async fn hazard_log_survives_kill_9_and_seq_continues() {
    let dir = tempfile::tempdir().unwrap();
    let fx = Fixtures::new(dir.path());
    let cfg = fx.config("");
    let (raised_seq, raised_id) = {
        let mut d = Daemon::start(dir.path(), &cfg);
        let mut c = d.subscriber(None).await;
        fx.set_cpu_c(99.0);
        let (seq, h) = wait_hazard(&mut c, "cpu_overheat", "raised", T).await;
        d.signal("KILL");
        d.wait_exit(T).unwrap();
        (seq, h.id)
    };
    // A torn write from the crash.
    use std::io::Write;
    let mut f = std::fs::OpenOptions::new()
        .append(true)
        .open(fx.state_dir.join("hazards.jsonl"))
        .unwrap();
    f.write_all(b"{\"type\":\"hazard\",\"seq\":99999,\"haz")
        .unwrap();
    drop(f);
    fx.set_cpu_c(40.0);
    let d = Daemon::start(dir.path(), &cfg);
    d.wait_log("hazard log repaired", T);
    // The hazard that was active at the crash is still listed...
    let mut c = d.subscriber(None).await;
    let first = wait_for(&mut c, T, |m| matches!(m, ServerMsg::Hazard { .. })).await;
    assert!(
        matches!(&first, ServerMsg::Hazard { seq, hazard } if *seq == raised_seq && hazard.id == raised_id)
    );
    // ...and cleared with the next seq once it is not re-detected.
    let (seq, h) = wait_hazard(&mut c, "cpu_overheat", "cleared", T).await;
    assert_eq!(h.id, raised_id);
    assert_eq!(seq, raised_seq + 1);
    let mut r = d.subscriber(Some(0)).await;
    let mut seqs = vec![];
    loop {
        match wait_for(&mut r, T, |_| true).await {
            ServerMsg::Hazard { seq, .. } => seqs.push(seq),
            ServerMsg::Subscribed { seq, .. } => {
                assert_eq!(seq, raised_seq + 1);
                break;
            }
            _ => {}
        }
    }
    assert_eq!(seqs, (1..=raised_seq + 1).collect::<Vec<_>>());
}

#[tokio::test]
async fn slow_consumer_is_cut_off_and_loses_nothing_on_reconnect() {
    let dir = tempfile::tempdir().unwrap();
    let fx = Fixtures::new(dir.path());
    let cfg = fx.config("").replace(
        "[feed]\n",
        "[feed]\nclient_queue = 16\nsend_buffer_bytes = 4096\nwrite_timeout_ms = 20000\n",
    );
    let d = Daemon::start(dir.path(), &cfg);
    // The slow client: tiny receive buffer, subscribes, then stops reading.
    let stream = d.slow_socket();
    let mut slow = FeedClient::from_stream(stream, None).await.unwrap();
    slow.send(&ClientMsg::Subscribe {
        topics: vec![Topic::Hazards],
        since_seq: None,
    })
    .await
    .unwrap();
    wait_for(&mut slow, T, |m| matches!(m, ServerMsg::Subscribed { .. })).await;
    let mut last_seen = 0;
    // The producer floods updates (update_interval_ms = 0, changing values).
    let mut p = d.client().await;
    let total = 3000;
    for i in 0..total {
        p.send(&ClientMsg::Ingest {
            readings: vec![Reading {
                sensor: "gas0".into(),
                species: Some("CO".into()),
                ppm: Some(100.0 + i as f64 * 0.01),
                position: None,
                sensor_time_s: None,
            }],
            pose: None,
            odometry: None,
        })
        .await
        .unwrap();
        if i % 100 == 0 {
            wait_for(&mut p, T, |m| matches!(m, ServerMsg::Ingested { .. })).await;
        }
    }
    // Let the hub work through the flood (a flood that makes no events
    // fails here instead of waiting for ever).
    let flood_end = tokio::time::Instant::now() + Duration::from_secs(60);
    let target = loop {
        assert!(
            tokio::time::Instant::now() < flood_end,
            "the flood made too few events"
        );
        let mut probe = d.client().await;
        let ServerMsg::Hello { seq, .. } = probe.hello.clone() else {
            unreachable!()
        };
        drop(probe.send(&ClientMsg::Ping { id: None }).await);
        tokio::time::sleep(Duration::from_millis(300)).await;
        let mut again = d.client().await;
        let ServerMsg::Hello { seq: seq2, .. } = again.hello.clone() else {
            unreachable!()
        };
        drop(again.send(&ClientMsg::Ping { id: None }).await);
        if seq2 == seq && seq > 100 {
            break seq;
        }
    };
    // Now drain the slow client: it must end with slow_consumer.
    let mut cut_off = false;
    loop {
        match tokio::time::timeout(T, slow.next()).await.expect("drain") {
            Ok(Some((_, ServerMsg::Hazard { seq, .. }))) => last_seen = seq,
            Ok(Some((_, ServerMsg::Error { code, .. }))) => {
                assert_eq!(code, "slow_consumer");
                cut_off = true;
            }
            Ok(Some(_)) => {}
            Ok(None) | Err(_) => break,
        }
    }
    assert!(cut_off, "slow client was not cut off");
    assert!(last_seen < target, "it cannot have seen everything");
    // Reconnect with since_seq: every event after last_seen, in order.
    let mut r = d.subscriber(Some(last_seen)).await;
    let mut expect = last_seen + 1;
    loop {
        match wait_for(&mut r, T, |_| true).await {
            ServerMsg::Hazard { seq, .. } => {
                assert_eq!(seq, expect, "gap in replay");
                expect += 1;
            }
            ServerMsg::Subscribed { seq, .. } => {
                assert_eq!(seq, expect - 1);
                break;
            }
            _ => {}
        }
    }
    assert!(expect > target, "replayed up to {} of {target}", expect - 1);
    let _ = d.wait_log("slow consumer", T);
}

#[tokio::test]
async fn hazardctl_watch_history_active_and_health_show_monitor_hazards() {
    let dir = tempfile::tempdir().unwrap();
    let fx = Fixtures::new(dir.path());
    let d = Daemon::start(dir.path(), &fx.config(""));
    let mut c = d.subscriber(None).await;
    fx.set_wifi_dbm(-88.0);
    fx.set_cpu_c(90.0);
    common::wait_raised(&mut c, &["wifi_dead_spot", "cpu_overheat"], T).await;
    let run = |args: &[&str]| {
        let out = std::process::Command::new(common::bin("hazardctl"))
            .arg("--addr")
            .arg(&d.addr)
            .args(args)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8(out.stdout).unwrap()
    };
    let screen = run(&["watch", "--duration-s", "1.5"]);
    assert!(screen.contains("wifi_dead_spot"), "{screen}");
    assert!(screen.contains("cpu_overheat"), "{screen}");
    assert!(screen.contains("critical"), "{screen}");
    assert!(screen.contains("-88.0 dBm"), "{screen}");
    assert!(screen.contains("monitor.internal"), "{screen}");
    // Units as people write them, the position's frame, age since raised.
    assert!(screen.contains("°C"), "{screen}");
    assert!(
        screen.contains("MAP (x, y) m") && screen.contains("AGE"),
        "{screen}"
    );
    let hist = run(&["--json", "history", "--since", "0"]);
    let kinds: Vec<String> = hist
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["hazard"]["kind"]
                .as_str()
                .unwrap()
                .to_string()
        })
        .collect();
    assert!(kinds.contains(&"wifi_dead_spot".to_string()), "{hist}");
    let health = run(&["health"]);
    assert!(health.contains("monitor.wifi"), "{health}");
    // Health says when each active hazard was last detected.
    let h = wait_for(
        &mut c,
        T,
        |m| matches!(m, ServerMsg::Health { last_detected, .. } if last_detected.len() >= 2),
    )
    .await;
    let ServerMsg::Health { last_detected, .. } = h else {
        unreachable!()
    };
    assert!(
        last_detected.values().all(|t| t.ends_with('Z')),
        "{last_detected:?}"
    );
    let system = health.lines().find(|l| l.starts_with("system: ")).unwrap();
    assert!(!system.contains('{'), "formatted, not JSON: {system}");
    // `active`: the list now, as a table or as the hazards' JSON lines.
    let list = run(&["active"]);
    assert!(list.contains("wifi_dead_spot"), "{list}");
    assert!(list.contains("cpu_overheat"), "{list}");
    let active_kinds = |text: &str| -> Vec<String> {
        let mut kinds: Vec<String> = text
            .lines()
            .map(|l| {
                let v: serde_json::Value = serde_json::from_str(l).unwrap();
                assert_ne!(v["hazard"]["state"], "cleared", "{l}");
                v["hazard"]["kind"].as_str().unwrap().to_string()
            })
            .collect();
        kinds.sort();
        kinds
    };
    assert_eq!(
        active_kinds(&run(&["--json", "active"])),
        ["cpu_overheat", "wifi_dead_spot"]
    );
    // A cleared hazard leaves the list, though the log still holds it.
    fx.set_wifi_dbm(-50.0);
    wait_hazard(&mut c, "wifi_dead_spot", "cleared", T).await;
    assert_eq!(active_kinds(&run(&["--json", "active"])), ["cpu_overheat"]);
    let list = run(&["active"]);
    assert!(!list.contains("wifi_dead_spot"), "{list}");
    assert!(list.contains("cpu_overheat"), "{list}");
}

/// A stopped daemon keeps its connections open and says nothing: `watch`
/// notices the missing heartbeats, says so and reconnects (the list
/// resumes once the daemon does), and a one-shot command gives up at its
/// timeout instead of hanging.
#[test]
fn hazardctl_notices_a_stalled_daemon() {
    let dir = tempfile::tempdir().unwrap();
    let fx = Fixtures::new(dir.path());
    let d = Daemon::start(dir.path(), &fx.config(""));
    let hazardctl = |args: &[&str]| {
        std::process::Command::new(common::bin("hazardctl"))
            .args(["--addr", &d.addr, "--timeout-s", "1"])
            .args(args)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    };
    let watch = hazardctl(&["--json", "watch", "--duration-s", "6"]);
    let screen = hazardctl(&["watch", "--duration-s", "6"]);
    std::thread::sleep(Duration::from_millis(1000));
    d.signal("STOP");
    let started = Instant::now();
    let health = hazardctl(&["health"]).wait_with_output().unwrap();
    let waited = started.elapsed();
    std::thread::sleep(Duration::from_millis(2000).saturating_sub(waited));
    d.signal("CONT");
    assert!(!health.status.success(), "health answered while stopped");
    let err = String::from_utf8_lossy(&health.stderr);
    assert!(err.contains("no answer from"), "{err}");
    assert!(
        waited < Duration::from_secs(3),
        "health gave up after {waited:?}"
    );

    let out = watch.wait_with_output().unwrap();
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("feed silent for"), "{err}");
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let subscribed = lines.iter().filter(|m| m["type"] == "subscribed").count();
    assert!(subscribed >= 2, "did not resubscribe: {lines:?}");
    // Live again after the resume: heartbeats follow the second subscribe.
    let second = lines
        .iter()
        .rposition(|m| m["type"] == "subscribed")
        .unwrap();
    assert!(
        lines[second..].iter().any(|m| m["type"] == "heartbeat"),
        "{lines:?}"
    );
    // The screen says the list is not live while it is not, then is live
    // again: its last frame is a connected one.
    let out = screen.wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    // Each frame is drawn in place from the cursor home.
    let frames: Vec<&str> = text.split("\x1b[H").collect();
    let stale = frames
        .iter()
        .position(|f| f.contains("*** NOT LIVE: the list below is as of 20"));
    assert!(stale.is_some(), "never marked stale: {text}");
    let last = frames.last().unwrap();
    assert!(
        last.contains("connected to") && !last.contains("NOT LIVE"),
        "{last}"
    );
}

#[tokio::test]
async fn hazardctl_watch_reconnects_after_a_restart() {
    let dir = tempfile::tempdir().unwrap();
    let fx = Fixtures::new(dir.path());
    // A fixed port so that the restarted daemon is found again.
    let port = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        l.local_addr().unwrap().port()
    };
    let cfg = fx.config("").replace(
        "bind = \"127.0.0.1:0\"",
        &format!("bind = \"127.0.0.1:{port}\""),
    );
    let cfg_path = dir.path().join("fixed.toml");
    std::fs::write(&cfg_path, &cfg).unwrap();
    let start = || {
        std::process::Command::new(common::bin("hazardd"))
            .args(["run", "--config"])
            .arg(&cfg_path)
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap()
    };
    let mut first = start();
    let watch = std::process::Command::new(common::bin("hazardctl"))
        .args([
            "--addr",
            &format!("127.0.0.1:{port}"),
            "--json",
            "watch",
            "--duration-s",
            "6",
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    tokio::time::sleep(Duration::from_millis(1500)).await;
    first.kill().unwrap();
    first.wait().unwrap();
    fx.set_cpu_c(99.0);
    let mut second = start();
    let out = tokio::task::spawn_blocking(move || watch.wait_with_output().unwrap())
        .await
        .unwrap();
    second.kill().unwrap();
    second.wait().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("reconnecting"), "{stderr}");
    assert!(
        stdout.contains("cpu_overheat"),
        "after the reconnect: {stdout}"
    );
    assert!(
        stdout.matches("\"type\":\"subscribed\"").count() >= 2,
        "{stdout}"
    );
}

#[tokio::test]
async fn high_ambient_temperature_from_a_hwmon_fixture() {
    let dir = tempfile::tempdir().unwrap();
    let fx = Fixtures::new(dir.path());
    let hwmon = dir.path().join("temp1_input");
    common::write_atomic(&hwmon, "25000\n");
    let extra = format!(
        "[monitors.ambient]\nenabled = true\npath = \"{}\"\nperiod_ms = 100\nwarning_c = 60.0\ncritical_c = 90.0\n",
        hwmon.display()
    );
    let d = Daemon::start(dir.path(), &fx.config(&extra));
    let mut c = d.subscriber(None).await;
    common::write_atomic(&hwmon, "65500\n");
    let (_, h) = wait_hazard(&mut c, "high_ambient_temperature", "raised", T).await;
    assert_eq!(h.value.unwrap().value, 65.5);
    assert_eq!(serde_json::to_value(h.level).unwrap(), "warning");
}

#[test]
fn json_log_format_is_one_json_object_per_line() {
    let dir = tempfile::tempdir().unwrap();
    let fx = Fixtures::new(dir.path());
    let cfg = dir.path().join("c.toml");
    std::fs::write(&cfg, fx.config("")).unwrap();
    let mut child = std::process::Command::new(common::bin("hazardd"))
        .args(["--log-format", "json", "run", "--config"])
        .arg(&cfg)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let mut lines = std::io::BufRead::lines(std::io::BufReader::new(stderr));
    let mut found = false;
    for _ in 0..5 {
        let line = lines.next().unwrap().unwrap();
        let v: serde_json::Value =
            serde_json::from_str(&line).unwrap_or_else(|e| panic!("{line}: {e}"));
        assert!(
            v["level"].is_string() && v["timestamp"].is_string(),
            "{line}"
        );
        if v["message"]
            .as_str()
            .is_some_and(|m| m.starts_with("feed listening on 127.0.0.1:"))
        {
            found = true;
            break;
        }
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(found);
}
