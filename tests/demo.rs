//! The shipped demo configuration runs the daemon with simulated sensors.

mod common;

use std::time::Duration;

use common::{Daemon, wait_for};
use hazardd::feed::protocol::ServerMsg;
use hazardd::health::State;

#[tokio::test]
async fn the_demo_config_streams_simulated_lidar_and_radar() {
    let dir = tempfile::tempdir().unwrap();
    let demo = std::fs::read_to_string("config/demo.toml").unwrap();
    let cfg = demo
        .replace(
            "state_dir = \"/tmp/hazardd-demo\"",
            &format!("state_dir = \"{}\"", dir.path().join("state").display()),
        )
        .replace(
            "scenario = \"config/scenarios/foggy-workshop.toml\"",
            &format!(
                "scenario = \"{}/config/scenarios/foggy-workshop.toml\"",
                env!("CARGO_MANIFEST_DIR")
            ),
        );
    let d = Daemon::start(dir.path(), &cfg);
    let mut c = d.subscriber(None).await;
    let mut seen = (false, false);
    for _ in 0..40 {
        let ServerMsg::Health { components, .. } = wait_for(&mut c, Duration::from_secs(5), |m| {
            matches!(m, ServerMsg::Health { .. })
        })
        .await
        else {
            unreachable!()
        };
        let get = |n: &str| components.iter().find(|c| c.name == n).unwrap().clone();
        let (l, r) = (get("lidar"), get("radar"));
        if l.state == State::Ok && l.items > 700 && l.message.starts_with("sim:") {
            assert!(l.message.contains("PPS locked"), "{}", l.message);
            seen.0 = true;
        }
        if r.state == State::Ok && r.items >= 2 {
            assert!(r.message.contains("last scan 180 beams"), "{}", r.message);
            seen.1 = true;
        }
        if seen == (true, true) {
            break;
        }
    }
    assert_eq!(
        seen,
        (true, true),
        "lidar and radar streaming from the simulator"
    );
}
