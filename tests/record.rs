//! MCAP recordings written by the daemon on the simulated demo, read
//! back with the `mcap` crate: every channel with its schema, the raw
//! bytes decodable by the same drivers, the processed messages decodable
//! as their Foxglove schemas, the counts those of the daemon's own
//! counters; and a full disk stopping the recording, not the daemon.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use common::{Daemon, demo_config, workshop};
use foxglove::Decode;
use foxglove::messages::{Grid, PointCloud, RawImage, SceneUpdate};
use hazardd::record::encode::{CHANNELS, topics};

/// One simulating daemon at a time (see tests/demo.rs).
static ONE_DAEMON: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

fn mcap_files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    v.sort();
    v
}

#[tokio::test]
async fn the_daemon_records_every_channel_and_the_counts_match_its_own() {
    let _one = ONE_DAEMON.lock().await;
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let cfg = demo_config(dir.path(), &workshop(dir.path()))
        + &format!(
            "\n[tracker]\nraise_after = 1\n[slam]\nenabled = false\n[record]\nenabled = true\ndir = \"{}\"\nmin_free_mib = 1\nmap_period_ms = 1000\nmax_file_s = 8\n",
            rec.display()
        );
    let mut d = Daemon::start(dir.path(), &cfg);
    let mut c = d.subscriber(None).await;
    // A placed hazard, the map and some seconds of everything.
    common::wait_raised(&mut c, &["remote_hotspot"], Duration::from_secs(90)).await;
    let mut lidar_items = 0;
    for _ in 0..120 {
        // A quiet client is cut off after the feed's idle timeout.
        c.send(&hazardd::feed::protocol::ClientMsg::Ping { id: None })
            .await
            .unwrap();
        let r = common::component_health(&mut c, "record").await;
        let l = common::component_health(&mut c, "lidar").await;
        lidar_items = l.items;
        assert!(r.message.starts_with("recording into"), "{}", r.message);
        // Tens of seconds of data: the map recorded, and a second file.
        if r.items > 20_000 {
            break;
        }
    }
    d.signal("TERM");
    assert!(d.wait_exit(Duration::from_secs(20)).is_some(), "stopped");
    let closed = d.wait_log("recording closed", Duration::from_secs(1));
    let dropped: u64 = closed
        .split("dropped=")
        .nth(1)
        .and_then(|t| t.split_whitespace().next())
        .and_then(|t| t.parse().ok())
        .expect("dropped=N");
    // counts="/health=12 /lidar/points=50 ..."
    let said: BTreeMap<String, u64> = closed
        .split("counts=")
        .nth(1)
        .unwrap()
        .trim_matches(|c| c == '"' || c == ' ')
        .split_whitespace()
        .filter_map(|kv| {
            let (k, v) = kv.trim_matches('"').split_once('=')?;
            Some((k.to_string(), v.parse().ok()?))
        })
        .collect();

    let files = mcap_files(&rec);
    // max_file_s = 8 over a longer run: the recording went on in a second
    // file.
    assert!(files.len() >= 2, "{files:?}");
    let mut counts: BTreeMap<String, u64> = BTreeMap::new();
    let mut first: BTreeMap<String, Vec<u8>> = BTreeMap::new();
    let mut last_t = 0;
    for f in &files {
        let bytes = std::fs::read(f).unwrap();
        let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
        // Every channel, with its schema, in every file.
        let specs = topics();
        for s in &specs {
            let ch = summary
                .channels
                .values()
                .find(|c| c.topic == s.topic)
                .unwrap_or_else(|| panic!("{} not in {}", s.topic, f.display()));
            let schema = ch.schema.as_ref().expect("a schema");
            assert_eq!(schema.name, s.schema.name);
            assert_eq!(ch.message_encoding, s.message_encoding);
        }
        let names: Vec<&str> = summary
            .attachment_indexes
            .iter()
            .map(|a| a.name.as_str())
            .collect();
        assert_eq!(names, ["config.toml", "calibration.json"]);
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            *counts.entry(m.channel.topic.clone()).or_default() += 1;
            first
                .entry(m.channel.topic.clone())
                .or_insert_with(|| m.data.to_vec());
            last_t = last_t.max(m.log_time);
        }
        // The embedded config is the one that ran.
        let att = mcap::read::attachment(&bytes, &summary.attachment_indexes[0]).unwrap();
        let text = std::str::from_utf8(&att.data).unwrap();
        let ran: hazardd::config::Config = toml::from_str(text).unwrap();
        assert!(ran.record.enabled && ran.record.dir == rec);
    }
    assert_eq!(counts, said, "the files hold what the daemon says it wrote");
    for c in CHANNELS {
        let t = topics()[c as usize].topic;
        // The SLAM is off here (see below): the pose is the simulator's,
        // an input; no odometry, no SLAM pose on the feed.
        if t == "/input/odometry" || t == "/tf" {
            continue;
        }
        assert!(
            counts.get(t).copied().unwrap_or(0) > 0,
            "nothing on {t}: {counts:?}"
        );
    }
    // Every data datagram the LiDAR had counted before the stop is in the
    // files or among the dropped (a debug build's writer on a loaded
    // machine can fall behind), and the raw bytes parse with the driver.
    assert!(
        counts["/vlp16/data"] + dropped >= lidar_items,
        "{counts:?} {dropped} {lidar_items}"
    );
    eprintln!("recorded {counts:?}, {dropped} dropped");
    vlp16::DataPacket::parse(&first["/vlp16/data"]).expect("a VLP-16 data packet");
    vlp16::position::PositionPacket::parse(&first["/vlp16/position"]).expect("a position packet");
    let mut codec = mpr::MprCodec::default();
    let mut b = bytes::BytesMut::from(&first["/radar/frame"][..]);
    use tokio_util::codec::Decoder as _;
    assert!(codec.decode(&mut b).unwrap().is_some(), "an MPR frame");
    let img = RawImage::decode(first["/thermal/image"].as_slice()).unwrap();
    assert_eq!(
        (img.width, img.height, img.encoding.as_str()),
        (320, 240, "mono16")
    );
    let ck: Vec<u16> = img
        .data
        .chunks_exact(2)
        .map(|p| u16::from_le_bytes([p[0], p[1]]))
        .collect();
    let median = {
        let mut s = ck.clone();
        s.sort_unstable();
        s[s.len() / 2]
    };
    assert!(
        (28000..31500).contains(&median),
        "room temperature in cK: {median}"
    );
    let cloud = PointCloud::decode(first["/lidar/points"].as_slice()).unwrap();
    assert_eq!(cloud.point_stride, 14);
    assert!(cloud.data.len() / 14 > 10_000, "a whole rotation");
    // The first point is where the driver puts it (within the VLP-16's
    // 100 m and not at the origin).
    let x = f32::from_le_bytes(cloud.data[0..4].try_into().unwrap());
    let y = f32::from_le_bytes(cloud.data[4..8].try_into().unwrap());
    assert!((0.1..100.0).contains(&x.hypot(y)), "{x} {y}");
    let grid = Grid::decode(first["/map"].as_slice()).unwrap();
    assert!(grid.fields.iter().any(|f| f.name == "occupancy"));
    assert_eq!(grid.data.len() as u32 % grid.cell_stride, 0);
    let scene = SceneUpdate::decode(first["/hazards"].as_slice()).unwrap();
    assert_eq!(scene.entities.len() + scene.deletions.len(), 1);
    assert!(last_t > 0);

    // Replayed twice, the same events byte for byte; and the same hazards
    // as the daemon raised live from the same data.
    let window_s = 10.0;
    let replay = |name: &str| {
        let out = dir.path().join(name);
        let o = std::process::Command::new(common::bin("hazardd"))
            .arg("replay")
            .args(&files)
            .args(["--fast", "--duration-s", &window_s.to_string(), "--out"])
            .arg(&out)
            .env("RUST_LOG", "warn")
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let summary: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        (std::fs::read(&out).unwrap(), summary)
    };
    let (a, summary) = replay("a.ndjson");
    let (b, _) = replay("b.ndjson");
    assert!(!a.is_empty(), "{summary}");
    assert_eq!(a, b, "two --fast replays differ");
    assert!(summary["read_s"].as_f64().unwrap() > 0.0, "{summary}");
    assert!(
        summary["speedup_with_read"].as_f64().unwrap() > 0.0,
        "{summary}"
    );
    assert_eq!(summary["cut_short"], serde_json::json!([]), "{summary}");
    // Cut half-way, as a daemon that lost power leaves its file, the
    // first file replays up to the cut, and the summary names it.
    {
        let whole = std::fs::read(&files[0]).unwrap();
        let cut = dir.path().join("cut.mcap");
        std::fs::write(&cut, &whole[..whole.len() / 2]).unwrap();
        let o = std::process::Command::new(common::bin("hazardd"))
            .arg("replay")
            .arg(&cut)
            .args(["--fast", "--out", "-"])
            .env("RUST_LOG", "warn")
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{stderr}");
        assert!(stderr.contains("the recording ends there"), "{stderr}");
        let last = stderr.lines().last().unwrap_or_default();
        let s: serde_json::Value = serde_json::from_str(last).unwrap();
        assert_eq!(s["cut_short"][0], cut.display().to_string(), "{s}");
        assert!(s["complete_rotations"].as_u64().unwrap() > 10, "{s}");
    }
    // With the SLAM off, the replay places everything with the recorded
    // pose inputs. (With it on, this scene's dense fog makes the live run
    // and the replay differ: a rotation or two processed before the first
    // radar sweep put the fog's LiDAR echoes into the first submap, and
    // the few dozen points a fused scan then keeps match it wrongly; when
    // they came first is down to the tasks' scheduling. Filed on the SLAM.)
    assert_eq!(summary["slam"], false, "{summary}");
    assert!(
        summary["complete_rotations"].as_u64().unwrap() >= 90,
        "{summary}"
    );
    assert!(summary["radar_scans"].as_u64().unwrap() > 0, "{summary}");
    assert!(summary["thermal_frames"].as_u64().unwrap() > 0, "{summary}");
    let raised =
        |lines: &mut dyn Iterator<Item = serde_json::Value>| -> Vec<(String, String, [f64; 2])> {
            lines
                .filter(|v| v["hazard"]["state"] == "raised")
                .filter_map(|v| {
                    let h = &v["hazard"];
                    let p = h["position"].as_array()?;
                    Some((
                        h["kind"].as_str()?.to_string(),
                        h["level"].as_str()?.to_string(),
                        [p[0].as_f64()?, p[1].as_f64()?],
                    ))
                })
                .collect()
        };
    let replayed = raised(
        &mut std::str::from_utf8(&a)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap()),
    );
    // Live: the events recorded in the same window, of the kinds the
    // replay's stages raise (the map's remote hotspots, perception's
    // flashover and smoke, the gas monitor on the recorded readings).
    let t0 = files
        .iter()
        .flat_map(|f| {
            let bytes = std::fs::read(f).unwrap();
            mcap::MessageStream::new(&bytes)
                .unwrap()
                .map(|m| m.unwrap().log_time)
                .min()
        })
        .min()
        .unwrap();
    let mut live_lines = Vec::new();
    for f in &files {
        let bytes = std::fs::read(f).unwrap();
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            if m.channel.topic == "/hazards/events"
                && (m.log_time - t0) as f64 * 1e-9 < window_s - 1.0
            {
                live_lines.push(serde_json::from_slice::<serde_json::Value>(&m.data).unwrap());
            }
        }
    }
    let live = raised(&mut live_lines.into_iter());
    let replayable = [
        "remote_hotspot",
        "flashover_warning",
        "remote_low_visibility",
        "harmful_gas",
        "gas_low_visibility",
    ];
    // The prediction's regions too, but not where: the prediction runs on
    // whichever stitched map is the newest at its one-second tick, and
    // which one that is depends on the tasks' phases, not on the data
    // (with the robot moving, a second's difference is a region half a
    // metre or more further on).
    if live.iter().any(|h| h.0 == "predicted") {
        assert!(
            replayed.iter().any(|h| h.0 == "predicted"),
            "live predicted, the replay did not: {replayed:?}"
        );
    }
    let live: Vec<_> = live
        .into_iter()
        .filter(|h| replayable.contains(&h.0.as_str()))
        .collect();
    assert!(!live.is_empty(), "nothing raised live in the window");
    for (kind, level, p) in &live {
        let near = replayed
            .iter()
            .any(|(k, l, q)| k == kind && l == level && (p[0] - q[0]).hypot(p[1] - q[1]) < 0.5);
        assert!(
            near,
            "live {kind} {level} at {p:?} not replayed: {replayed:?}"
        );
    }
}

#[tokio::test]
async fn a_full_disk_stops_the_recording_raises_disk_full_and_the_daemon_goes_on() {
    let _one = ONE_DAEMON.lock().await;
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    // More free space asked for than any disk has.
    let cfg = demo_config(dir.path(), &workshop(dir.path()))
        + &format!(
            "\n[record]\nenabled = true\ndir = \"{}\"\nmin_free_mib = 1000000000\n",
            rec.display()
        );
    let d = Daemon::start(dir.path(), &cfg);
    let mut c = d.subscriber(None).await;
    let got = common::wait_raised(&mut c, &["disk_full"], Duration::from_secs(30)).await;
    assert_eq!(
        got[0].details.get("path").and_then(|p| p.as_str()),
        Some(rec.to_str().unwrap())
    );
    d.wait_log("recording stopped", Duration::from_secs(5));
    let r = common::component_health(&mut c, "record").await;
    assert_eq!(r.state, hazardd::health::State::Failed, "{}", r.message);
    // The pipeline goes on.
    let before = common::component_health(&mut c, "lidar").await.items;
    tokio::time::sleep(Duration::from_secs(2)).await;
    let after = common::component_health(&mut c, "lidar").await.items;
    assert!(after > before + 500, "{before} → {after}");
}
