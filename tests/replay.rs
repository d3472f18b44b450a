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
