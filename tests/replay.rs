//! `hazardd replay` of the real VLP-16 captures: the LiDAR-only pipeline
//! (no radar, no camera in them: the missing sensors' policies apply) to
//! the end, with the rotation counts of the references.

mod common;
#[path = "support/real_data.rs"]
mod support;

use std::process::Command;

fn replay(file: &std::path::Path, dir: &std::path::Path) -> serde_json::Value {
    let out = dir.join("events.ndjson");
    let o = Command::new(common::bin("hazardd"))
        .arg("replay")
        .arg(file)
        .arg("--fast")
        .arg("--out")
        .arg(&out)
        .env("RUST_LOG", "warn")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn the_mrpt_capture_replays_to_its_four_scans() {
    let Some(path) = support::real_file("vlp16/mrpt_vlp16_gps_2016/sample_velodyne_vlp16_gps.pcap")
    else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let s = replay(&path, dir.path());
    // MRPT's own test: 4 scans, the first one cut short by the capture.
    assert_eq!(s["rotations"], 4, "{s}");
    assert_eq!(s["complete_rotations"], 3, "{s}");
    // 293 data and 57 position packets, none malformed.
    assert_eq!(s["messages"], 350, "{s}");
    assert_eq!(s["malformed"], 0, "{s}");
}

#[test]
fn the_einride_capture_replays_to_the_end() {
    let Some(path) = support::real_file("vlp16/einride_vlp16_2019/recording.derived.pcap") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let s = replay(&path, dir.path());
    // 1000 payloads over 1.326 s: 14 pieces at the azimuth wraps, the
    // first and the last cut by the capture (the last is not a rotation).
    assert_eq!(s["messages"], 1000, "{s}");
    assert_eq!(s["rotations"], 13, "{s}");
    assert_eq!(s["complete_rotations"], 12, "{s}");
    assert!(
        (s["recorded_s"].as_f64().unwrap() - 1.326).abs() < 0.01,
        "{s}"
    );
}

#[test]
fn a_file_that_is_neither_mcap_nor_pcap_is_named_in_the_error() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("notes.txt");
    std::fs::write(&bad, "not a capture").unwrap();
    let o = Command::new(common::bin("hazardd"))
        .args(["replay", "--fast", "--out", "-"])
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("notes.txt"), "{err}");
}

/// Without `--out` the replay serves the feed like the daemon: a client
/// subscribes from the start and sees the replay's events with the
/// daemon's seqs (radar enabled but absent from the capture: `sensor_lost`
/// once its silence outlasts `timeout_ms` of the recording's time), the
/// health report says how far the replay got, and SIGTERM ends it.
#[tokio::test]
async fn a_replay_without_out_serves_the_feed_until_stopped() {
    use hazardd::feed::protocol::{ClientMsg, ServerMsg, Topic};
    use std::io::{BufRead, BufReader};
    use std::time::Duration;
    let Some(path) = support::real_file("vlp16/einride_vlp16_2019/recording.derived.pcap") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("replay.toml");
    std::fs::write(
        &cfg,
        "[radar]\nenabled = true\ntimeout_ms = 500\n[daemon]\nhealth_period_ms = 200\n",
    )
    .unwrap();
    let mut child = Command::new(common::bin("hazardd"))
        .arg("replay")
        .arg(&path)
        .args(["--config".as_ref(), cfg.as_os_str()])
        .args(["--rate", "0.5", "--feed", "127.0.0.1:0"])
        .env("RUST_LOG", "info")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = BufReader::new(child.stderr.take().unwrap());
    let addr = loop {
        let mut l = String::new();
        assert!(
            err.read_line(&mut l).unwrap() > 0,
            "exited before listening"
        );
        if let Some(a) = l.split("feed listening on ").nth(1) {
            break a.trim().to_string();
        }
    };
    std::thread::spawn(move || std::io::copy(&mut err, &mut std::io::sink()));
    let mut c = hazardd::feed::client::FeedClient::connect(&addr, None)
        .await
        .unwrap();
    c.send(&ClientMsg::Subscribe {
        topics: vec![Topic::Hazards, Topic::Health],
        since_seq: Some(0),
    })
    .await
    .unwrap();
    let (mut lost, mut progress) = (None, Vec::new());
    tokio::time::timeout(Duration::from_secs(30), async {
        while lost.is_none() || !progress.iter().any(|m: &String| m.starts_with("finished")) {
            match c.next().await.unwrap().unwrap().1 {
                ServerMsg::Hazard { seq, hazard } => {
                    assert_eq!(hazard.kind.as_str(), "sensor_lost");
                    lost = Some((seq, hazard.sources.clone()));
                }
                ServerMsg::Health { components, .. } => {
                    if let Some(r) = components.iter().find(|x| x.name == "replay") {
                        progress.push(r.message.clone());
                    }
                }
                _ => {}
            }
        }
    })
    .await
    .unwrap_or_else(|_| panic!("no sensor_lost or no end: {lost:?} {progress:?}"));
    assert_eq!(lost, Some((1, vec!["mpr".to_string()])), "the radar, lost");
    assert!(
        progress.iter().any(|m| m.starts_with("replaying:")),
        "{progress:?}"
    );
    // Still serving after the end, until stopped.
    let snapshot = tokio::time::timeout(Duration::from_secs(5), async {
        let mut c2 = hazardd::feed::client::FeedClient::connect(&addr, None)
            .await
            .unwrap();
        c2.send(&ClientMsg::Subscribe {
            topics: vec![Topic::Hazards],
            since_seq: None,
        })
        .await
        .unwrap();
        loop {
            if let ServerMsg::Hazard { hazard, .. } = c2.next().await.unwrap().unwrap().1 {
                return hazard.kind.as_str().to_string();
            }
        }
    })
    .await
    .expect("the active hazard to a late client");
    assert_eq!(snapshot, "sensor_lost");
    let pid = child.id().to_string();
    assert!(
        Command::new("kill")
            .args(["-TERM", &pid])
            .status()
            .unwrap()
            .success()
    );
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{:?}", o.status);
    let s: serde_json::Value = serde_json::from_slice(
        String::from_utf8_lossy(&o.stdout)
            .lines()
            .next()
            .unwrap()
            .as_bytes(),
    )
    .unwrap();
    assert_eq!(s["complete_rotations"], 12, "{s}");
    assert_eq!(s["events"], 1, "{s}");
}
