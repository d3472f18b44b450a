//! The daemon's LiDAR task end to end: real UDP on loopback fed by a real
//! capture, the sensor-lost hazard and its recovery, recording, and the
//! in-process pcap source.

mod common;
#[path = "support/output.rs"]
mod output;
#[path = "support/real_data.rs"]
mod support;

use std::time::Duration;

use common::{Daemon, Fixtures, wait_hazard};
use hazardd::health::State;

const MRPT: &str = "vlp16/mrpt_vlp16_gps_2016/sample_velodyne_vlp16_gps.pcap";
const T: Duration = Duration::from_secs(10);

fn free_udp_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

#[tokio::test]
async fn udp_lidar_lost_recovered_and_recorded() {
    let Some(pcap) = support::real_file(MRPT) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let fx = Fixtures::new(dir.path());
    let (dp, pp) = (free_udp_port(), free_udp_port());
    let rec = dir.path().join("rec");
    let extra = format!(
        "[lidar]\nenabled = true\nbind = \"127.0.0.1\"\ndata_port = {dp}\nposition_port = {pp}\ntimeout_ms = 300\nrecord_dir = \"{}\"\n",
        rec.display()
    );
    let d = Daemon::start(dir.path(), &fx.config(&extra));
    let mut c = d.subscriber(None).await;
    // No sensor yet: lost.
    let (_, lost) = wait_hazard(&mut c, "sensor_lost", "raised", T).await;
    assert_eq!(lost.details["key"], "lidar");
    // Health says so too (the next reports, after the state is updated).
    let mut state = State::Starting;
    for _ in 0..10 {
        state = common::component_health(&mut c, "lidar").await.state;
        if state == State::Lost {
            break;
        }
    }
    assert_eq!(state, State::Lost);
    // The sensor "comes up": a real capture over loopback UDP.
    let replay = std::process::Command::new(common::bin("hazardd"))
        .arg("replay-udp")
        .arg(&pcap)
        .args([
            "--to",
            &format!("127.0.0.1:{dp}"),
            "--position-to",
            &format!("127.0.0.1:{pp}"),
        ])
        .spawn()
        .unwrap();
    let (_, back) = wait_hazard(&mut c, "sensor_lost", "cleared", T).await;
    assert_eq!(back.id, lost.id);
    let out = tokio::task::spawn_blocking(move || replay.wait_with_output().unwrap())
        .await
        .unwrap();
    assert!(out.status.success());
    // Health while it was streaming: rate, PPS, rotations.
    let h = loop {
        let h = common::component_health(&mut c, "lidar").await;
        if h.items >= 293 {
            break h;
        }
    };
    assert_eq!(h.items, 293, "every data packet counted");
    assert_eq!(h.parse_errors, 0);
    assert_eq!(h.drops, 0, "no lost packets");
    assert_eq!(h.expected_hz, Some(754.0));
    // Silent again: lost again, with a new hazard.
    let (_, again) = wait_hazard(&mut c, "sensor_lost", "raised", T).await;
    assert_ne!(again.id, lost.id);
    let h = common::component_health(&mut c, "lidar").await;
    assert!(h.message.contains("PPS locked"), "{}", h.message);
    assert!(h.message.contains("4 rotations"), "{}", h.message);
    d.signal("TERM");
    drop(c);
    let mut d = d;
    assert!(d.wait_exit(T).unwrap().success());
    // The recording decodes like the original capture.
    let files: Vec<_> = std::fs::read_dir(&rec)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    let out = std::process::Command::new(common::bin("hazardd"))
        .arg("decode")
        .arg(&files[0])
        .output()
        .unwrap();
    let v = output::json(&out);
    assert_eq!(v["packets"], 293);
    assert_eq!(v["position_packets"], 57);
    assert_eq!(
        v["points_per_rotation"],
        serde_json::json!([14522, 18561, 18554, 18482, 3367])
    );
}

#[tokio::test]
async fn pcap_source_replays_in_process() {
    let Some(pcap) = support::real_file(MRPT) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let fx = Fixtures::new(dir.path());
    let extra = format!(
        "[lidar]\nenabled = true\nsource = \"pcap\"\npcap_path = \"{}\"\nreplay_rate = 4.0\nreplay_loop = true\ntimeout_ms = 500\n",
        pcap.display()
    );
    let d = Daemon::start(dir.path(), &fx.config(&extra));
    let mut c = d.subscriber(None).await;
    let mut last = 0;
    for _ in 0..5 {
        let h = common::component_health(&mut c, "lidar").await;
        assert!(matches!(h.state, State::Ok | State::Starting), "{h:?}");
        last = h.items;
    }
    assert!(last > 293, "looped past one pass: {last}");
    let h = common::component_health(&mut c, "lidar").await;
    assert!(h.message.starts_with("pcap:"), "{}", h.message);
    assert!(
        h.rate_hz > 1000.0,
        "4x pacing of 754 packets/s: {}",
        h.rate_hz
    );
}
