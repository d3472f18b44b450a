//! The shipped demo configuration runs the daemon with simulated sensors.

mod common;

use std::time::Duration;

use common::{Daemon, demo_config, wait_for};
use hazardd::feed::protocol::ServerMsg;
use hazardd::health::State;

/// Each test runs a daemon simulating every sensor in real time; in a debug
/// build on two cores, five at once starve each other of the CPU their
/// deadlines assume. One at a time.
static ONE_DAEMON: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

#[tokio::test]
async fn the_demo_config_streams_simulated_lidar_and_radar() {
    let _one = ONE_DAEMON.lock().await;
    let dir = tempfile::tempdir().unwrap();
    let scenario =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/scenarios/fire-demo.toml");
    let cfg = demo_config(dir.path(), &scenario);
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

#[tokio::test]
async fn simulated_fire_scene_raises_hotspots_and_low_visibility_in_the_map_frame() {
    let _one = ONE_DAEMON.lock().await;
    let dir = tempfile::tempdir().unwrap();
    // The workshop with a smaller thermal image (debug builds render slowly).
    let scenario = std::fs::read_to_string("config/scenarios/foggy-workshop.toml")
        .unwrap()
        .replace("width = 640\nheight = 480", "width = 320\nheight = 240");
    let sc_path = dir.path().join("workshop.toml");
    std::fs::write(&sc_path, scenario).unwrap();
    let cfg = demo_config(dir.path(), &sc_path) + "\n[tracker]\nraise_after = 1\n";
    let d = Daemon::start(dir.path(), &cfg);
    let mut c = d.subscriber(None).await;
    let got = common::wait_raised(
        &mut c,
        &["remote_low_visibility", "remote_hotspot"],
        Duration::from_secs(60),
    )
    .await;
    let (smoke, hot) = (&got[0], &got[1]);
    assert!(smoke.value.as_ref().unwrap().value >= 0.5, "{smoke:?}");
    assert!(smoke.sources.contains(&"mpr".to_string()));
    let p = hot.position.expect("hotspots are placed in the map frame");
    // Inside the 12 m × 9 m workshop, and hot.
    assert!(
        (0.0..=12.5).contains(&p[0]) && (0.0..=9.5).contains(&p[1]),
        "{p:?}"
    );
    assert!(hot.value.as_ref().unwrap().value > 60.0, "{hot:?}");
    // Algorithm 1's features: frame, stamp, spread and size.
    assert_eq!(hot.details["frame"], "map", "{hot:?}");
    assert_eq!(
        hot.details["lidar_position"].as_array().map(Vec::len),
        Some(3)
    );
    assert!(hot.details["points"].as_u64() > Some(0));
    assert!(hot.details["temperature_variance"].is_number());
    let t = hot
        .first_seen
        .sensor_time_s
        .expect("the rotation's sensor time");
    assert!(t > 1.6e9, "device time resolved to the epoch: {t}");
    // The integrator's log says what the operator saw, at info.
    let line = d.wait_log("hazard raised", Duration::from_secs(5));
    assert!(line.contains("INFO") && line.contains("id="), "{line}");
    let id = &hot.id;
    d.wait_log(&format!("id={id}"), Duration::from_secs(5));
}

/// `hazardd run --config config/demo.toml` shows every kind of remote
/// hazard the pipeline detects, and gas from the monitors.
#[tokio::test]
async fn the_demo_scene_raises_hotspots_low_visibility_flashover_and_gas() {
    let _one = ONE_DAEMON.lock().await;
    let dir = tempfile::tempdir().unwrap();
    // Smaller frames (debug builds), and the gas a little sooner.
    let scenario = std::fs::read_to_string("config/scenarios/fire-demo.toml")
        .unwrap()
        .replace("width = 640\nheight = 480", "width = 320\nheight = 240")
        .replace("rate = 60.0, start_s = 2.0", "rate = 400.0, start_s = 0.0");
    let sc_path = dir.path().join("fire.toml");
    std::fs::write(&sc_path, scenario).unwrap();
    let cfg = demo_config(dir.path(), &sc_path);
    let d = Daemon::start(dir.path(), &cfg);
    let mut c = d.subscriber(None).await;
    let got = common::wait_raised(
        &mut c,
        &[
            "remote_hotspot",
            "remote_low_visibility",
            "flashover_warning",
            "harmful_gas",
        ],
        Duration::from_secs(60),
    )
    .await;
    assert!(got[1].value.as_ref().unwrap().value >= 0.5, "{:?}", got[1]);
    assert_eq!(got[2].details["gradient"], true, "{:?}", got[2]);
    // The warning itself, once the smoke rises in front of the door; it
    // stays at the door (x 7.99), not on the smoke in front of it.
    let warning = common::wait_for(&mut c, Duration::from_secs(30), |m| {
        matches!(m, ServerMsg::Hazard { hazard, .. } if hazard.kind.as_str() == "flashover_warning"
            && serde_json::to_value(hazard.level).unwrap() == "critical")
    })
    .await;
    let ServerMsg::Hazard { hazard: w, .. } = warning else {
        unreachable!()
    };
    let p = w.position.expect("the door's position");
    assert!(
        (p[0] - 7.99).abs() < 0.2 && (p[1] - 3.0).abs() < 0.5,
        "{p:?}"
    );
}

#[tokio::test]
async fn the_simulated_pre_flashover_room_raises_a_flashover_warning() {
    let _one = ONE_DAEMON.lock().await;
    let dir = tempfile::tempdir().unwrap();
    // Smaller frames (debug builds); the smoke keeps rising from 4 s on
    // (puffs every 4 s), so that however late a loaded machine delivers
    // the warning, the smoke is still there while the test watches it hold.
    let scenario = std::fs::read_to_string("config/scenarios/pre-flashover.toml")
        .unwrap()
        .replace("width = 640\nheight = 480", "width = 320\nheight = 240")
        .replace("start_s = 4.0 }", "start_s = 4.0, period_s = 4.0 }");
    assert!(scenario.contains("period_s"));
    let sc_path = dir.path().join("room.toml");
    std::fs::write(&sc_path, scenario).unwrap();
    let cfg = format!(
        r#"
[daemon]
state_dir = "{state}"
health_period_ms = 200
[monitors.wifi]
enabled = false
[tracker]
raise_after = 1
[lidar]
enabled = true
source = "sim"
[thermal]
enabled = true
source = "sim"
[sim]
scenario = "{scenario}"
[perception]
enabled = true
extrinsics_from_sim = true
[perception.flashover]
flashover_c = 300.0
"#,
        state = dir.path().join("state").display(),
        scenario = sc_path.display()
    );
    let d = Daemon::start(dir.path(), &cfg);
    let mut c = d.subscriber(None).await;
    // Before the smoke (from t = 4 s): a partial indication at info level.
    let (_, partial) = common::wait_hazard(
        &mut c,
        "flashover_warning",
        "raised",
        Duration::from_secs(20),
    )
    .await;
    assert_eq!(
        serde_json::to_value(partial.level).unwrap(),
        "info",
        "{partial:?}"
    );
    assert_eq!(partial.details["gradient"], true);
    // With the smoke: the warning, critical, with every indicator.
    let (_, warn) = common::wait_for(&mut c, Duration::from_secs(30), |m| {
        matches!(m, ServerMsg::Hazard { hazard, .. } if hazard.kind.as_str() == "flashover_warning"
            && serde_json::to_value(hazard.level).unwrap() == "critical")
    })
    .await
    .into_hazard();
    assert_eq!(warn.details["smoke"], true);
    assert_eq!(warn.details["rectangle"], true);
    let p = warn.position.expect("at the door, in the map frame");
    assert!(
        (p[0] - 8.0).abs() < 1.5 && (p[1] - 3.0).abs() < 1.5,
        "{p:?}"
    );
    // While the smoke rises past the door the warning holds: no flapping
    // back to a partial indication, no clear; the history stays quiet
    // (updates only beyond the deadband), and the warning is still active.
    let end = tokio::time::Instant::now() + Duration::from_secs(4);
    while let Ok(Ok(Some((_, m)))) = tokio::time::timeout_at(end, c.next()).await {
        if let ServerMsg::Hazard { hazard, .. } = m
            && hazard.kind.as_str() == "flashover_warning"
        {
            assert_eq!(
                serde_json::to_value(hazard.level).unwrap(),
                "critical",
                "{hazard:?}"
            );
            assert_ne!(
                serde_json::to_value(hazard.state).unwrap(),
                "cleared",
                "{hazard:?}"
            );
        }
    }
    let mut again = d.subscriber(None).await;
    let (_, still) = common::wait_for(&mut again, Duration::from_secs(5), |m| {
        matches!(m, ServerMsg::Hazard { hazard, .. } if hazard.kind.as_str() == "flashover_warning")
    })
    .await
    .into_hazard();
    assert_eq!(serde_json::to_value(still.level).unwrap(), "critical");
}

/// The simulated LiDAR task also reads the scenario's gas model at the
/// robot and feeds the gas monitor: a CO source beside a parked robot
/// raises harmful_gas within seconds, at the robot's position.
#[tokio::test]
async fn simulated_gas_reaches_the_gas_monitor() {
    let _one = ONE_DAEMON.lock().await;
    let dir = tempfile::tempdir().unwrap();
    let sc_path = dir.path().join("garage.toml");
    std::fs::write(
        &sc_path,
        r#"
name = "garage"
walls = [ { from = [0, 0], to = [6, 0] }, { from = [6, 0], to = [6, 4] },
          { from = [6, 4], to = [0, 4] }, { from = [0, 4], to = [0, 0] } ]
gas = [ { species = "CO", position = [2.3, 2.0], rate = 200.0 } ]
[robot]
waypoints = [[2.0, 2.0]]
speed_mps = 0
"#,
    )
    .unwrap();
    let cfg = format!(
        r#"
[daemon]
state_dir = "{state}"
[monitors.wifi]
enabled = false
[lidar]
enabled = true
source = "sim"
[sim]
scenario = "{scenario}"
gas_hz = 2.0
"#,
        state = dir.path().join("state").display(),
        scenario = sc_path.display()
    );
    let d = Daemon::start(dir.path(), &cfg);
    let mut c = d.subscriber(None).await;
    let got = common::wait_raised(&mut c, &["harmful_gas"], Duration::from_secs(30)).await;
    let h = &got[0];
    assert!(h.value.as_ref().unwrap().value >= 50.0, "{h:?}");
    let p = h.position.expect("at the robot");
    assert!(
        (p[0] - 2.0).abs() < 0.2 && (p[1] - 2.0).abs() < 0.2,
        "{p:?}"
    );
    assert!(format!("{h:?}").contains("sim-gas"), "{h:?}");
    // One clock: the simulated gas sensor's time is the LiDAR's, Unix
    // seconds, not scenario seconds.
    let t = h.first_seen.sensor_time_s.expect("the gas reading's time");
    assert!(t > 1.6e9, "Unix seconds, as the LiDAR's: {t}");
}

trait IntoHazard {
    fn into_hazard(self) -> (u64, hazardd::hazard::Hazard);
}

impl IntoHazard for ServerMsg {
    fn into_hazard(self) -> (u64, hazardd::hazard::Hazard) {
        match self {
            ServerMsg::Hazard { seq, hazard } => (seq, hazard),
            other => panic!("{other:?}"),
        }
    }
}

/// With the SLAM on (the default) the pose on the feed's `pose` topic is
/// the SLAM's, on the simulated sensors and the simulator's noisy
/// odometry, and it follows the simulated robot round its circle.
#[tokio::test]
async fn the_slam_pose_on_the_feed_follows_the_simulated_robot() {
    use hazardd::feed::protocol::{ClientMsg, Topic};
    let _one = ONE_DAEMON.lock().await;
    let dir = tempfile::tempdir().unwrap();
    let scenario = std::fs::read_to_string("config/scenarios/foggy-workshop.toml")
        .unwrap()
        .replace("width = 640\nheight = 480", "width = 320\nheight = 240");
    let sc_path = dir.path().join("workshop.toml");
    std::fs::write(&sc_path, &scenario).unwrap();
    // The demo gives the SLAM the simulated wheel odometry.
    let cfg = demo_config(dir.path(), &sc_path);
    assert!(cfg.contains("pose = \"odometry\""), "the demo's [sim] pose");
    let d = Daemon::start(dir.path(), &cfg);
    let mut c = d.client().await;
    c.send(&ClientMsg::Subscribe {
        topics: vec![Topic::Pose],
        since_seq: None,
    })
    .await
    .unwrap();
    let s = hazardd::sim::scenario::Scenario::load(&sc_path).unwrap();
    // The true path, densely (the pose message carries no simulator time).
    let path: Vec<hazardd::pose::Pose> = (0..3000)
        .map(|k| hazardd::sim::sensors::pose_at(&s, k as f64 * 0.01))
        .collect();
    let (mut n, mut worst, mut first, mut travelled) = (0, 0.0f64, None, 0.0f64);
    let deadline = std::time::Instant::now() + Duration::from_secs(25);
    while std::time::Instant::now() < deadline && n < 80 {
        let ServerMsg::Pose {
            x,
            y,
            source,
            match_ratio,
            ..
        } = wait_for(&mut c, Duration::from_secs(5), |m| {
            matches!(m, ServerMsg::Pose { .. })
        })
        .await
        else {
            unreachable!()
        };
        assert_eq!(source, "slam");
        assert!(match_ratio.is_some());
        let off = path
            .iter()
            .map(|p| (p.x - x).hypot(p.y - y))
            .fold(f64::INFINITY, f64::min);
        worst = worst.max(off);
        let start = *first.get_or_insert((x, y));
        travelled = travelled.max((x - start.0).hypot(y - start.1));
        n += 1;
    }
    assert!(n >= 20, "{n} poses");
    assert!(
        travelled > 1.0,
        "the pose moves with the robot: {travelled} m"
    );
    assert!(
        worst < 0.3,
        "the pose stays on the robot's path: {worst} m off"
    );
}

/// The operator's history stays quiet: after the demo's hazards are up
/// (20 s), half a minute brings fewer than 50 `updated` events (a budget
/// of 100 a minute for its seven hazards; the release build measured 17 a
/// minute, most of them the gas rising) and no hazard raised or cleared
/// again (nothing flaps). Before the relative deadband, the folding of an
/// object's patches and the predicted regions' minimum size the same run
/// made about 105 updates a minute and raised and cleared predicted ones.
#[tokio::test]
async fn the_demo_history_stays_within_its_event_budget() {
    let _one = ONE_DAEMON.lock().await;
    let dir = tempfile::tempdir().unwrap();
    let scenario = std::fs::read_to_string("config/scenarios/fire-demo.toml")
        .unwrap()
        .replace("width = 640\nheight = 480", "width = 320\nheight = 240");
    let sc_path = dir.path().join("fire.toml");
    std::fs::write(&sc_path, scenario).unwrap();
    let d = Daemon::start(dir.path(), &demo_config(dir.path(), &sc_path));
    let mut c = d.subscriber(None).await;
    let start = tokio::time::Instant::now();
    let (warm, window) = (Duration::from_secs(20), Duration::from_secs(30));
    let mut counts = std::collections::BTreeMap::<(String, String), usize>::new();
    let mut raised_before = 0;
    loop {
        let now = tokio::time::Instant::now();
        if now >= start + warm + window {
            break;
        }
        let left = start + warm + window - now;
        let Ok(Some((_, msg))) = tokio::time::timeout(left, c.next())
            .await
            .map(|r| r.unwrap())
        else {
            break;
        };
        if let ServerMsg::Hazard { hazard, .. } = msg {
            let state = serde_json::to_value(hazard.state).unwrap();
            let state = state.as_str().unwrap().to_string();
            if tokio::time::Instant::now() < start + warm {
                raised_before += usize::from(state == "raised");
                continue;
            }
            *counts
                .entry((hazard.kind.as_str().to_string(), state))
                .or_default() += 1;
        }
    }
    let count = |state: &str| {
        counts
            .iter()
            .filter(|((_, s), _)| s == state)
            .map(|(_, n)| n)
            .sum::<usize>()
    };
    eprintln!("raised in the warm-up: {raised_before}; then {counts:?}");
    assert!(
        raised_before >= 4,
        "the demo's hazards are up: {raised_before}"
    );
    assert!(count("updated") < 50, "{counts:?}");
    assert!(
        count("raised") + count("cleared") <= 1,
        "flapping: {counts:?}"
    );
}
