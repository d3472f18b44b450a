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

/// Noise on both LiDAR ports is not a LiDAR: random short datagrams,
/// truncated packets and well-sized random packets on the data port, and
/// well-sized random packets on the position port, for several timeouts'
/// worth of time. `sensor_lost` stays raised (never cleared), says that
/// only invalid data arrives, and nothing else is raised — in particular no
/// `high_ambient_temperature` from board bytes of a forged position packet.
#[tokio::test]
async fn garbage_on_both_ports_keeps_the_lidar_lost_and_raises_nothing_else() {
    let dir = tempfile::tempdir().unwrap();
    let fx = Fixtures::new(dir.path());
    let (dp, pp) = (free_udp_port(), free_udp_port());
    let extra = format!(
        "[lidar]\nenabled = true\nbind = \"127.0.0.1\"\ndata_port = {dp}\nposition_port = {pp}\ntimeout_ms = 300\n\
         [monitors.ambient]\nwarning_c = 60.0\ncritical_c = 80.0\n"
    );
    let d = Daemon::start(dir.path(), &fx.config(&extra));
    let mut c = d.subscriber(None).await;
    let storm = Duration::from_secs(5);
    let sender = std::thread::spawn(move || {
        let s = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let mut rng = fastrand::Rng::with_seed(7);
        let valid = vlp16::PacketEncoder::new(vlp16::ReturnMode::Strongest, 0x22);
        let end = std::time::Instant::now() + storm;
        let mut sent = 0u64;
        while std::time::Instant::now() < end {
            let mut short = [0u8; 100];
            rng.fill(&mut short);
            let mut sized = [0u8; 1206];
            rng.fill(&mut sized);
            let mut pos = [0u8; 512];
            rng.fill(&mut pos);
            // Board temperature bytes of 206–246 °C, as seen from noise.
            pos[187] = rng.u8(206..=246);
            let truncated = &valid.bytes()[..rng.usize(1..1206)];
            for (bytes, port) in [
                (&short[..], dp),
                (&sized[..], dp),
                (truncated, dp),
                (&pos[..], pp),
            ] {
                s.send_to(bytes, ("127.0.0.1", port)).unwrap();
                sent += 1;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        sent
    });
    // Raised while only noise arrives, and saying so.
    let (_, lost) = wait_hazard(&mut c, "sensor_lost", "raised", T).await;
    assert_eq!(lost.details["key"], "lidar");
    assert_eq!(lost.details["cause"], "only_invalid_data", "{lost:?}");
    let end = tokio::time::Instant::now() + storm;
    while let Ok(m) = tokio::time::timeout_at(end, c.next()).await {
        match m.unwrap().unwrap().1 {
            hazardd::feed::protocol::ServerMsg::Hazard { hazard, .. } => {
                assert_eq!(
                    (hazard.kind.as_str(), hazard.details["key"].as_str()),
                    ("sensor_lost", Some("lidar")),
                    "only the lost LiDAR: {hazard:?}"
                );
                assert_ne!(
                    serde_json::to_value(hazard.state).unwrap(),
                    "cleared",
                    "noise cleared sensor_lost"
                );
            }
            hazardd::feed::protocol::ServerMsg::Health { components, .. } => {
                let l = components.iter().find(|x| x.name == "lidar").unwrap();
                if l.parse_errors > 0 {
                    assert_eq!(l.state, State::Lost, "{}", l.message);
                    assert!(l.message.contains("invalid items"), "{}", l.message);
                }
            }
            _ => {}
        }
    }
    let sent = sender.join().unwrap();
    assert!(sent > 1000, "{sent} datagrams");
    let h = common::component_health(&mut c, "lidar").await;
    assert_eq!(h.items, 0, "no garbage counted as data");
    assert!(h.parse_errors > 500, "{h:?}");
}
