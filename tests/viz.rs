//! The live view over a real WebSocket: a client negotiates Foxglove's
//! subprotocol with the daemon running the simulated workshop, gets
//! `serverInfo` and the advertised channels, subscribes to the point cloud
//! and the hazards and decodes what comes; a viewer offering only the
//! protocol's old name (`foxglove.websocket.v1`) is served too; a viewer
//! that never reads does not slow the pipeline.
#![cfg(feature = "viz")]

mod common;

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use common::{Daemon, demo_config, workshop};
use foxglove::Decode;
use foxglove::messages::{PointCloud, SceneUpdate};
use futures_util::{SinkExt, StreamExt};
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

/// One simulating daemon at a time (see tests/demo.rs).
static ONE_DAEMON: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

/// The live view's address, from the daemon's log.
fn viz_url(d: &Daemon) -> String {
    let line = d.wait_log("live view", Duration::from_secs(30));
    let at = line.find("ws://").expect("a ws:// url in the log line");
    line[at..]
        .split(|c: char| c.is_whitespace() || c == '"')
        .next()
        .unwrap()
        .to_string()
}

type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

async fn connect(url: &str) -> Ws {
    connect_offering(url, "foxglove.sdk.v1").await
}

/// Connects offering only `protocol`, which the server must pick.
async fn connect_offering(url: &str, protocol: &str) -> Ws {
    let mut req = url.into_client_request().unwrap();
    req.headers_mut()
        .insert("Sec-WebSocket-Protocol", protocol.parse().unwrap());
    let (ws, resp) = tokio_tungstenite::connect_async(req).await.unwrap();
    assert_eq!(
        resp.headers()
            .get("Sec-WebSocket-Protocol")
            .and_then(|v| v.to_str().ok()),
        Some(protocol),
        "the server picks Foxglove's subprotocol"
    );
    ws
}

/// serverInfo, then the advertised channels: topic → (id, schema name,
/// encoding).
async fn handshake<S>(
    ws: &mut tokio_tungstenite::WebSocketStream<S>,
) -> (serde_json::Value, BTreeMap<String, (u64, String, String)>)
where
    S: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin,
{
    let mut info = None;
    let mut channels = BTreeMap::new();
    let deadline = Instant::now() + Duration::from_secs(10);
    while info.is_none() || channels.is_empty() {
        assert!(Instant::now() < deadline, "no serverInfo and advertise");
        let m = tokio::time::timeout(Duration::from_secs(10), ws.next())
            .await
            .unwrap()
            .unwrap()
            .unwrap();
        let Message::Text(t) = m else { continue };
        let v: serde_json::Value = serde_json::from_str(&t).unwrap();
        match v["op"].as_str() {
            Some("serverInfo") => info = Some(v),
            Some("advertise") => {
                for c in v["channels"].as_array().unwrap() {
                    channels.insert(
                        c["topic"].as_str().unwrap().to_string(),
                        (
                            c["id"].as_u64().unwrap(),
                            c["schemaName"].as_str().unwrap().to_string(),
                            c["encoding"].as_str().unwrap().to_string(),
                        ),
                    );
                }
            }
            _ => {}
        }
    }
    (info.unwrap(), channels)
}

/// A binary messageData frame: opcode 1, subscription id, log time,
/// payload.
fn message_data(b: &[u8]) -> Option<(u32, u64, &[u8])> {
    if b.len() < 13 || b[0] != 1 {
        return None;
    }
    let sub = u32::from_le_bytes(b[1..5].try_into().ok()?);
    let t = u64::from_le_bytes(b[5..13].try_into().ok()?);
    Some((sub, t, &b[13..]))
}

/// A `subscribe` operation: (subscription id, channel id) pairs.
fn subscribe(subs: &[(u64, u64)]) -> Message {
    let s: Vec<_> = subs
        .iter()
        .map(|(id, ch)| serde_json::json!({"id": id, "channelId": ch}))
        .collect();
    Message::Text(
        serde_json::json!({"op": "subscribe", "subscriptions": s})
            .to_string()
            .into(),
    )
}

/// The next binary frame within 20 s, as messageData: `None` for a text
/// frame or a timeout (the callers' deadlines catch a silent server).
async fn next_data(ws: &mut Ws) -> Option<(u32, u64, Vec<u8>)> {
    let Ok(Some(Ok(Message::Binary(b)))) =
        tokio::time::timeout(Duration::from_secs(20), ws.next()).await
    else {
        return None;
    };
    let (sub, t, payload) = message_data(&b).expect("messageData");
    Some((sub, t, payload.to_vec()))
}

/// The latest `scan age N ms` of the perception's health line.
async fn scan_age_ms(c: &mut hazardd::feed::client::FeedClient) -> u64 {
    c.send(&hazardd::feed::protocol::ClientMsg::Ping { id: None })
        .await
        .unwrap();
    let p = common::component_health(c, "perception").await;
    p.message
        .split("scan age ")
        .nth(1)
        .and_then(|t| t.split_whitespace().next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("no scan age in {:?}", p.message))
}

fn median(mut v: Vec<u64>) -> u64 {
    v.sort_unstable();
    v[v.len() / 2]
}

#[tokio::test]
async fn a_foxglove_client_sees_the_point_cloud_and_the_hazards_and_a_stuck_one_slows_nothing() {
    let _one = ONE_DAEMON.lock().await;
    let dir = tempfile::tempdir().unwrap();
    let cfg = demo_config(dir.path(), &workshop(dir.path()))
        + "\n[tracker]\nraise_after = 1\n[slam]\nenabled = false\n";
    assert!(
        cfg.contains("[viz]\n") && cfg.contains("127.0.0.1:0"),
        "the demo serves the live view"
    );
    let max_points = hazardd::viz::VizConfig::default().max_points;
    let mut d = Daemon::start(dir.path(), &cfg);
    let url = viz_url(&d);
    let mut ws = connect(&url).await;
    let (info, channels) = handshake(&mut ws).await;
    assert!(
        info["name"].as_str().unwrap_or("").starts_with("hazardd"),
        "{info}"
    );
    // A viewer that offers only the protocol's old name (Lichtblick,
    // older Foxglove) is answered under it, with the same channels.
    {
        let mut old = connect_offering(&url, "foxglove.websocket.v1").await;
        let (old_info, old_channels) = handshake(&mut old).await;
        assert_eq!(old_info["name"], info["name"]);
        for topic in ["/lidar/points", "/hazards"] {
            assert_eq!(old_channels.get(topic), channels.get(topic), "{topic}");
        }
        old.close(None).await.unwrap();
    }
    for (topic, schema) in [
        ("/lidar/points", "foxglove.PointCloud"),
        ("/scan/fused", "foxglove.PointCloud"),
        ("/scan/tempered", "foxglove.PointCloud"),
        ("/tf", "foxglove.FrameTransform"),
        ("/hazards", "foxglove.SceneUpdate"),
        ("/map", "foxglove.Grid"),
        ("/thermal/image", "foxglove.RawImage"),
        ("/health", "hazardd.Health"),
    ] {
        let (_, s, _) = channels
            .get(topic)
            .unwrap_or_else(|| panic!("{topic} advertised"));
        assert_eq!(s, schema, "{topic}");
    }
    for raw in ["/vlp16/data", "/vlp16/position", "/radar/frame"] {
        assert!(!channels.contains_key(raw), "{raw} is the recording's only");
    }
    let (points, hazards) = (channels["/lidar/points"].0, channels["/hazards"].0);
    ws.send(subscribe(&[(1, points), (2, hazards)]))
        .await
        .unwrap();

    // Real messages: clouds thinned for the link, a hazard as an entity.
    let (mut clouds, mut entity) = (Vec::new(), None);
    let deadline = Instant::now() + Duration::from_secs(120);
    while clouds.len() < 5 || entity.is_none() {
        assert!(
            Instant::now() < deadline,
            "clouds {} entity {entity:?}",
            clouds.len()
        );
        let Some((sub, t, payload)) = next_data(&mut ws).await else {
            continue;
        };
        match sub {
            1 => {
                let pc = PointCloud::decode(&payload[..]).unwrap();
                assert_eq!(pc.frame_id, "lidar");
                assert_eq!(pc.point_stride, 14);
                let n = pc.data.len() / 14;
                assert!(n > 1000 && n <= max_points, "{n} points");
                assert!(pc.fields.iter().any(|f| f.name == "ring"));
                clouds.push(t);
            }
            2 => {
                let u = SceneUpdate::decode(&payload[..]).unwrap();
                if let Some(e) = u.entities.first() {
                    assert_eq!(e.frame_id, "map");
                    assert!(!e.spheres.is_empty() && !e.texts.is_empty());
                    entity = Some(e.texts[0].text.clone());
                }
            }
            other => panic!("subscription {other}"),
        }
    }
    // points_hz (5) of a 10 Hz LiDAR, on the messages' own clock.
    let span_s = (clouds[clouds.len() - 1] - clouds[0]) as f64 * 1e-9;
    let hz = (clouds.len() - 1) as f64 / span_s;
    assert!((3.0..=6.5).contains(&hz), "{hz:.1} Hz of point clouds");

    // Before: the pipeline's timing with one viewer that reads.
    let mut c = d.subscriber(None).await;
    let mut before = Vec::new();
    for _ in 0..5 {
        before.push(scan_age_ms(&mut c).await);
    }
    // A viewer on a tiny receive buffer subscribes to everything and never
    // reads.
    let sock = tokio::net::TcpSocket::new_v4().unwrap();
    sock.set_recv_buffer_size(4096).unwrap();
    let addr: std::net::SocketAddr = url.trim_start_matches("ws://").parse().unwrap();
    let stream = sock.connect(addr).await.unwrap();
    let mut req = url.as_str().into_client_request().unwrap();
    req.headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
    let (mut stuck, _) = tokio_tungstenite::client_async(req, stream).await.unwrap();
    let (_, all) = handshake(&mut stuck).await;
    let subs: Vec<(u64, u64)> = all
        .values()
        .enumerate()
        .map(|(i, c)| (i as u64 + 10, c.0))
        .collect();
    stuck.send(subscribe(&subs)).await.unwrap();
    let lidar_before = common::component_health(&mut c, "lidar").await.items;
    let t0 = Instant::now();
    // Ten seconds with the stuck viewer; the good one goes on reading.
    let mut during = Vec::new();
    let mut good = 0;
    while t0.elapsed() < Duration::from_secs(10) {
        during.push(scan_age_ms(&mut c).await);
        while let Ok(Some(Ok(m))) = tokio::time::timeout(Duration::from_millis(50), ws.next()).await
        {
            good += usize::from(matches!(m, Message::Binary(_)));
        }
    }
    let lidar_after = common::component_health(&mut c, "lidar").await.items;
    let packets_hz = (lidar_after - lidar_before) as f64 / t0.elapsed().as_secs_f64();
    let (b, a) = (median(before.clone()), median(during.clone()));
    eprintln!(
        "clouds at {hz:.1} Hz; scan age {before:?} before, {during:?} with a stuck viewer; \
         lidar {packets_hz:.0} packets/s; the reading viewer got {good} messages; {entity:?}"
    );
    assert!(
        a <= 2 * b + 100,
        "scan age {b} ms before, {a} ms with a stuck viewer ({before:?} / {during:?})"
    );
    assert!(packets_hz > 600.0, "lidar at {packets_hz:.0} packets/s");
    assert!(good >= 20, "the reading viewer got {good} messages in 10 s");
    let viz = common::component_health(&mut c, "viz").await;
    assert!(viz.message.contains("viewer(s)"), "{}", viz.message);
    drop(stuck);
    d.signal("TERM");
    assert!(d.wait_exit(Duration::from_secs(20)).is_some(), "stopped");
}

/// `hazardd replay --viz`: a recording of the demo, replayed at its own
/// pace, is shown by the live view as the daemon shows it: the clouds with
/// the recording's receive times (not the replaying machine's) at the
/// configured rate, the robot's transforms, and the stitched map.
#[tokio::test]
async fn a_replay_serves_the_live_view_on_the_recordings_clock() {
    use std::io::{BufRead, BufReader};
    let _one = ONE_DAEMON.lock().await;
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let cfg = demo_config(dir.path(), &workshop(dir.path()))
        + &format!(
            "\n[record]\nenabled = true\ndir = \"{}\"\nmin_free_mib = 1\n",
            rec.display()
        );
    let mut d = Daemon::start(dir.path(), &cfg);
    let mut c = d.subscriber(None).await;
    let recorded_from = std::time::SystemTime::now();
    // Some seconds of every sensor.
    loop {
        c.send(&hazardd::feed::protocol::ClientMsg::Ping { id: None })
            .await
            .unwrap();
        let r = common::component_health(&mut c, "record").await;
        if r.items > 3_000 {
            break;
        }
        assert!(
            recorded_from.elapsed().unwrap() < Duration::from_secs(90),
            "{}",
            r.message
        );
    }
    d.signal("TERM");
    assert!(d.wait_exit(Duration::from_secs(20)).is_some(), "stopped");
    let recorded_to = std::time::SystemTime::now();
    let ns = |t: std::time::SystemTime| {
        t.duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos() as u64
    };
    let mut files: Vec<_> = std::fs::read_dir(&rec)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    files.sort();
    assert!(!files.is_empty(), "a recording in {}", rec.display());

    let mut child = std::process::Command::new(common::bin("hazardd"))
        .arg("replay")
        .args(&files)
        .args(["--rate", "1", "--feed", "127.0.0.1:0", "--viz=127.0.0.1:0"])
        .env("RUST_LOG", "info")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = BufReader::new(child.stderr.take().unwrap());
    let mut feed = None;
    let url = loop {
        let mut l = String::new();
        assert!(
            err.read_line(&mut l).unwrap() > 0,
            "exited before the live view"
        );
        if let Some(a) = l.split("feed listening on ").nth(1) {
            feed = Some(a.trim().to_string());
        }
        if let Some(at) = l.find("ws://") {
            break l[at..]
                .split(|c: char| c.is_whitespace() || c == '"')
                .next()
                .unwrap()
                .to_string();
        }
    };
    std::thread::spawn(move || std::io::copy(&mut err, &mut std::io::sink()));
    let mut ws = connect(&url).await;
    let (_, channels) = handshake(&mut ws).await;
    let (points, tf, map) = (
        channels["/lidar/points"].0,
        channels["/tf"].0,
        channels["/map"].0,
    );
    ws.send(subscribe(&[(1, points), (2, tf), (3, map)]))
        .await
        .unwrap();
    let (mut clouds, mut transforms, mut grid) = (Vec::new(), 0, None);
    let deadline = Instant::now() + Duration::from_secs(60);
    while clouds.len() < 10 || transforms == 0 || grid.is_none() {
        assert!(
            Instant::now() < deadline,
            "clouds {} transforms {transforms} map {grid:?}",
            clouds.len()
        );
        let Some((sub, t, payload)) = next_data(&mut ws).await else {
            continue;
        };
        match sub {
            1 => {
                let pc = PointCloud::decode(&payload[..]).unwrap();
                assert!(pc.data.len() / 14 > 1000, "a real cloud");
                clouds.push(t);
            }
            2 => transforms += 1,
            3 => {
                let g = foxglove::messages::Grid::decode(&payload[..]).unwrap();
                assert!(g.column_count > 10 && !g.data.is_empty(), "{g:?}");
                grid = Some((g.column_count, g.fields.len()));
            }
            other => panic!("subscription {other}"),
        }
    }
    // The recording's receive times, at points_hz of the recording.
    for &t in &clouds {
        assert!(
            t >= ns(recorded_from) && t <= ns(recorded_to),
            "a cloud at {t}: not within the recording ({} to {})",
            ns(recorded_from),
            ns(recorded_to)
        );
    }
    let span_s = (clouds[clouds.len() - 1] - clouds[0]) as f64 * 1e-9;
    let hz = (clouds.len() - 1) as f64 / span_s;
    assert!((3.0..=6.5).contains(&hz), "{hz:.1} Hz of point clouds");
    eprintln!("replay live view: {hz:.1} Hz of clouds, {transforms} transforms, map {grid:?}");
    // The feed of a served replay carries the pose and the map too.
    use hazardd::feed::protocol::{ClientMsg, ServerMsg, Topic};
    let feed_addr = feed.expect("the feed's address");
    let mut f = hazardd::feed::client::FeedClient::connect(&feed_addr, None)
        .await
        .unwrap();
    f.send(&ClientMsg::Subscribe {
        topics: vec![Topic::Pose, Topic::Map],
        since_seq: None,
    })
    .await
    .unwrap();
    let (mut pose, mut info) = (None, None);
    tokio::time::timeout(Duration::from_secs(30), async {
        while pose.is_none() || info.is_none() {
            match f.next().await.unwrap().unwrap().1 {
                ServerMsg::Pose { source, .. } => pose = Some(source),
                ServerMsg::MapInfo { map, .. } => info = Some(map.layers.len()),
                _ => {}
            }
        }
    })
    .await
    .unwrap_or_else(|_| panic!("pose {pose:?} map {info:?} on the replay's feed"));
    assert_eq!(pose.as_deref(), Some("slam"));
    assert!(info.is_some_and(|n| n >= 5), "{info:?} layers");
    // And `hazardctl map` exports the replay's map.
    let export = dir.path().join("export");
    common::hazardctl_map(&feed_addr, &export).await;
    for f in [
        "map.json",
        "occupancy.pgm",
        "occupancy.yaml",
        "temperature.npy",
    ] {
        assert!(export.join(f).is_file(), "{f} exported from the replay");
    }
    let pid = child.id().to_string();
    assert!(
        std::process::Command::new("kill")
            .args(["-TERM", &pid])
            .status()
            .unwrap()
            .success()
    );
    assert!(child.wait().unwrap().success());
}
