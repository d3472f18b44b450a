//! The daemon's hazard map over the feed: the `map` topic's `map_info`, the
//! layers on `get_map` (decoded as docs/protocol.md says), its errors and
//! rate limit, `hazardctl map --out DIR`, and remote hotspots raised from
//! the hotspot layer (one per object). A real daemon on the simulated fire
//! demo, real TCP clients.

mod common;

use std::time::Duration;

use common::{Daemon, demo_config, wait_for};
use hazardd::feed::map_codec::MapAssembler;
use hazardd::feed::protocol::{ClientMsg, ServerMsg, Topic};
use hazardd::pipeline::map::info::MapJson;
use hazardd::pipeline::map::stitch::Stitched;

/// The fire demo with smaller frames (a debug build renders slowly).
fn start(dir: &std::path::Path, extra: &str) -> Daemon {
    let scenario = std::fs::read_to_string("config/scenarios/fire-demo.toml")
        .unwrap()
        .replace("width = 640\nheight = 480", "width = 320\nheight = 240");
    let sc = dir.join("fire.toml");
    std::fs::write(&sc, scenario).unwrap();
    Daemon::start(dir, &(demo_config(dir, &sc) + extra))
}

/// Sends `get_map` and reads its answer (within 30 s: a debug daemon on a
/// loaded machine encodes slowly): a map_info, then every asked
/// layer's chunks right after it (a subscribed client may get a live
/// map_info before the answer's; the last one before the chunks is theirs).
async fn get_map(c: &mut hazardd::feed::client::FeedClient, layers: &[&str]) -> (u64, Stitched) {
    c.send(&ClientMsg::GetMap {
        layers: Some(layers.iter().map(|s| s.to_string()).collect()),
    })
    .await
    .unwrap();
    let mut asm: Option<(u64, MapAssembler)> = None;
    loop {
        match wait_for(c, Duration::from_secs(30), |m| {
            matches!(
                m,
                ServerMsg::MapInfo { .. } | ServerMsg::MapLayer { .. } | ServerMsg::Error { .. }
            )
        })
        .await
        {
            ServerMsg::MapInfo { version, map, .. } => {
                asm = Some((version, MapAssembler::new(&map, version)));
            }
            m @ ServerMsg::MapLayer { .. } => {
                let (_, a) = asm.as_mut().expect("map_info first");
                a.add_message(&m).unwrap();
                if layers.iter().all(|l| a.has(l)) {
                    let (v, a) = asm.unwrap();
                    return (v, a.finish());
                }
            }
            m => panic!("get_map answered {m:?}"),
        }
    }
}

/// The largest observed value of `layer` within 0.15 m of `p`.
fn max_near(st: &Stitched, layer: &str, p: [f64; 2]) -> f32 {
    let l = st.layer(layer).unwrap();
    let mut best = f32::NAN;
    for dx in [-0.15, 0.0, 0.15] {
        for dy in [-0.15, 0.0, 0.15] {
            if let Some((c, r)) = st.cell_at([p[0] + dx, p[1] + dy]) {
                best = best.max(l.value[r * st.width + c]);
            }
        }
    }
    best
}

/// The layer as text, top row first: `#` above 0.5, `.` below, ` `
/// unobserved (for failure messages).
fn ascii(st: &Stitched, layer: &str) -> String {
    let l = st.layer(layer).unwrap();
    (0..st.height)
        .rev()
        .map(|r| {
            l.value[r * st.width..(r + 1) * st.width]
                .iter()
                .map(|v| match v {
                    v if v.is_nan() => ' ',
                    v if *v > 0.5 => '#',
                    _ => '.',
                })
                .collect::<String>()
        })
        .collect::<Vec<_>>()
        .join("\n")
}

async fn error_code(c: &mut hazardd::feed::client::FeedClient) -> String {
    match wait_for(c, Duration::from_secs(30), |m| {
        matches!(m, ServerMsg::Error { .. })
    })
    .await
    {
        ServerMsg::Error { code, .. } => code,
        _ => unreachable!(),
    }
}

#[tokio::test]
async fn the_map_topic_serves_the_stitched_layers_and_hazardctl_exports_them() {
    let dir = tempfile::tempdir().unwrap();
    let d = start(dir.path(), "");
    let mut c = d.client().await;
    c.send(&ClientMsg::Subscribe {
        topics: vec![Topic::Map],
        since_seq: None,
    })
    .await
    .unwrap();
    // Published on change, at most every publish_period_ms (2 s).
    let ServerMsg::MapInfo { map: info, .. } = wait_for(
        &mut c,
        Duration::from_secs(60),
        |m| matches!(m, ServerMsg::MapInfo { map, .. } if map.width > 20),
    )
    .await
    else {
        unreachable!()
    };
    let names: Vec<&str> = info.layers.iter().map(|l| l.name.as_str()).collect();
    for l in ["occupancy", "temperature", "smoke", "hotspot"] {
        assert!(names.contains(&l), "{names:?}");
    }
    assert_eq!(info.cell_m, 0.1);
    assert!(!info.submaps.is_empty());
    // Let the camera see the door, the bottle and the pile.
    tokio::time::sleep(Duration::from_secs(8)).await;
    let (_, st) = get_map(&mut c, &["occupancy", "temperature"]).await;
    let occ = st.layer("occupancy").unwrap();
    let seen: Vec<f32> = occ.value.iter().copied().filter(|v| !v.is_nan()).collect();
    assert!(
        seen.len() > st.width * st.height / 2,
        "{} of {}",
        seen.len(),
        st.width * st.height
    );
    assert!(seen.iter().any(|&p| p > 0.9) && seen.iter().any(|&p| p < 0.1));
    // The room is 8 m × 6 m: the walls are where the map says.
    let wall = max_near(&st, "occupancy", [0.0, 2.0]);
    let middle = max_near(&st, "occupancy", [3.0, 4.0]);
    assert!(
        wall > 0.5,
        "{wall} {:?} {}×{}\n{}",
        st.origin,
        st.width,
        st.height,
        ascii(&st, "occupancy")
    );
    assert!(middle < 0.2, "{middle}\n{}", ascii(&st, "occupancy"));
    let temp = st.layer("temperature").unwrap();
    let hottest = temp
        .value
        .iter()
        .copied()
        .filter(|v| !v.is_nan())
        .fold(f32::MIN, f32::max);
    assert!(hottest > 100.0, "{hottest}");
    // Answers are limited, bad requests are not.
    c.send(&ClientMsg::GetMap { layers: None }).await.unwrap();
    assert_eq!(error_code(&mut c).await, "rate_limited");
    c.send(&ClientMsg::GetMap {
        layers: Some(vec!["nope".into()]),
    })
    .await
    .unwrap();
    assert_eq!(error_code(&mut c).await, "unknown_layer");

    // hazardctl writes what `hazardd map` writes.
    let out = dir.path().join("export");
    let printed: serde_json::Value =
        serde_json::from_slice(&common::hazardctl_map(&d.addr, &out).await).unwrap();
    let json: MapJson =
        serde_json::from_str(&std::fs::read_to_string(out.join("map.json")).unwrap()).unwrap();
    assert_eq!(printed["width"], json.width);
    // The map's own layers, and the prediction's beside them (made at
    // once on the first map, then every [predict] period_ms).
    let own = |layers: &[hazardd::pipeline::map::info::LayerEntry]| {
        layers
            .iter()
            .filter(|l| !l.name.contains(".predicted_T"))
            .map(|l| l.name.clone())
            .collect::<Vec<_>>()
    };
    assert_eq!(own(&json.layers), own(&info.layers));
    assert!(
        json.layers
            .iter()
            .any(|l| l.name == "temperature.predicted_T1"),
        "{:?}",
        json.layers
    );
    let yaml = std::fs::read_to_string(out.join("occupancy.yaml")).unwrap();
    assert!(yaml.contains("resolution: 0.1"), "{yaml}");
    let origin = format!("origin: [{}, {}, 0.0]", json.origin[0], json.origin[1]);
    assert!(yaml.contains(&origin), "{yaml} vs {origin}");
    let pgm = std::fs::read(out.join("occupancy.pgm")).unwrap();
    let header = format!("P5\n{} {}\n255\n", json.width, json.height);
    assert!(pgm.starts_with(header.as_bytes()));
    assert_eq!(pgm.len(), header.len() + json.width * json.height);
    for l in &json.layers {
        let npy = std::fs::read(out.join(format!("{}.npy", l.name))).unwrap();
        let shape = format!("'shape': ({}, {})", json.height, json.width);
        assert!(
            String::from_utf8_lossy(&npy[..128]).contains(&shape),
            "{}",
            l.name
        );
        assert!(out.join(format!("{}.png", l.name)).exists());
    }
}

#[tokio::test]
async fn remote_hotspots_come_from_the_hotspot_layer_one_per_object() {
    let dir = tempfile::tempdir().unwrap();
    let d = start(dir.path(), "");
    let mut c = d.subscriber(None).await;
    let (_, hot) =
        common::wait_hazard(&mut c, "remote_hotspot", "raised", Duration::from_secs(60)).await;
    assert!(hot.sources.iter().any(|s| s == "map"), "{hot:?}");
    assert!(hot.details["map_region"].is_u64(), "{hot:?}");
    assert!(hot.details["probability"].as_f64() >= Some(0.5), "{hot:?}");
    // Every object seen for a while: exactly one hazard each.
    tokio::time::sleep(Duration::from_secs(15)).await;
    let mut fresh = d.subscriber(None).await;
    let mut hotspots = Vec::new();
    loop {
        match wait_for(&mut fresh, Duration::from_secs(10), |m| {
            matches!(m, ServerMsg::Hazard { .. } | ServerMsg::Subscribed { .. })
        })
        .await
        {
            ServerMsg::Hazard { hazard, .. } if hazard.kind.as_str() == "remote_hotspot" => {
                hotspots.push(hazard.position.unwrap())
            }
            ServerMsg::Subscribed { .. } => break,
            _ => {}
        }
    }
    // The door (7.99, 3.0), the gas bottle (5.0, 2.0), the pile (7.5, 4.3).
    for (name, at) in [
        ("door", [7.99, 3.0]),
        ("bottle", [5.0, 2.0]),
        ("pile", [7.5, 4.3]),
    ] {
        let n = hotspots
            .iter()
            .filter(|p| (p[0] - at[0]).hypot(p[1] - at[1]) < 0.8)
            .count();
        assert_eq!(n, 1, "{name}: {hotspots:?}");
    }
    assert_eq!(hotspots.len(), 3, "{hotspots:?}");
}

#[tokio::test]
async fn without_the_map_get_map_says_so_and_hotspots_come_from_each_frame() {
    let dir = tempfile::tempdir().unwrap();
    let d = start(dir.path(), "\n[map]\nenabled = false\n");
    let mut c = d.subscriber(None).await;
    let (_, hot) =
        common::wait_hazard(&mut c, "remote_hotspot", "raised", Duration::from_secs(60)).await;
    assert!(!hot.sources.iter().any(|s| s == "map"), "{hot:?}");
    c.send(&ClientMsg::GetMap { layers: None }).await.unwrap();
    assert_eq!(error_code(&mut c).await, "no_map");
}

/// The prediction task on the daemon's map: the predicted layers arrive
/// on the map topic beside the map's own, smoother than the layer they
/// were made of, and a hot region that stays past its threshold at a
/// horizon is a `predicted` warning at the object, with the layer and the
/// horizon in its details. The temperature diffuses slowly here (a hot
/// surface's line would otherwise fall under the threshold within the
/// first horizon: the model has no sources).
#[tokio::test]
async fn the_prediction_goes_on_the_map_topic_and_raises_predicted_hazards() {
    let dir = tempfile::tempdir().unwrap();
    let d = start(
        dir.path(),
        "\n[predict]\nperiod_ms = 1000\n\n[[predict.layers]]\nlayer = \"temperature\"\n\
         d_x_m2_s = 0.0005\nd_y_m2_s = 0.0005\nhorizons_s = [2.0, 5.0, 10.0]\n\
         scheme = \"implicit\"\ndt_s = 1.0\nend_node = \"flux\"\nwalls = false\n\
         background = 20.0\nhazard_above = 100.0\n",
    );
    let mut c = d.client().await;
    c.send(&ClientMsg::Subscribe {
        topics: vec![Topic::Map, Topic::Hazards],
        since_seq: None,
    })
    .await
    .unwrap();
    let (_, hazard) =
        common::wait_hazard(&mut c, "predicted", "raised", Duration::from_secs(90)).await;
    assert_eq!(hazard.details["layer"], "temperature", "{hazard:?}");
    assert!(
        hazard.details["horizon"]
            .as_str()
            .is_some_and(|h| h.starts_with('T'))
    );
    assert!(
        hazard.details["predicted_value"].as_f64() > Some(100.0),
        "{hazard:?}"
    );
    let p = hazard.position.expect("a position");
    // At one of the hot objects: the door, the bottle, the pile.
    assert!(
        [[7.99, 3.0], [5.0, 2.0], [7.5, 4.3]]
            .iter()
            .any(|o| (p[0] - o[0]).hypot(p[1] - o[1]) < 1.0),
        "{hazard:?}"
    );
    let ServerMsg::MapInfo { map: info, .. } = wait_for(&mut c, Duration::from_secs(30), |m| {
        matches!(m, ServerMsg::MapInfo { map, .. }
            if map.layers.iter().any(|l| l.name == "temperature.predicted_T3"))
    })
    .await
    else {
        unreachable!()
    };
    let names: Vec<&str> = info.layers.iter().map(|l| l.name.as_str()).collect();
    assert!(names.contains(&"temperature.predicted_T1"), "{names:?}");
    assert!(
        !names.iter().any(|n| n.starts_with("smoke.predicted")),
        "{names:?}"
    );
    let (_, st) = get_map(&mut c, &["temperature", "temperature.predicted_T3"]).await;
    let peak = |name: &str| {
        st.layer(name)
            .unwrap()
            .value
            .iter()
            .copied()
            .filter(|v| !v.is_nan())
            .fold(f32::MIN, f32::max)
    };
    let (now, later) = (peak("temperature"), peak("temperature.predicted_T3"));
    assert!(later > 100.0 && later < now, "{now} → {later}");
    let mut h = d.subscriber(None).await;
    let predict = common::component_health(&mut h, "predict").await;
    assert_eq!(predict.state, hazardd::health::State::Ok, "{predict:?}");
    assert!(predict.message.contains("predicted layer"), "{predict:?}");
}
