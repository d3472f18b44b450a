//! What each recorded channel holds and how a message is encoded: pure,
//! over plain data, so the writer thread only writes bytes.
//!
//! Foxglove's schemas (protobuf) where one exists, so Foxglove and
//! Lichtblick draw them: `PointCloud`, `RawImage`, `FrameTransform`,
//! `SceneUpdate`, `Grid`. Our own otherwise: the raw channels (schema
//! encoding `hazardd.raw/1`, the schema's data says the layout) and the
//! feed's JSON lines (`jsonschema`).

use std::borrow::Cow;

use bytes::Bytes;
use foxglove::messages::{
    Color, FrameTransform, Grid, PackedElementField, PointCloud, Pose as FgPose, Quaternion,
    RawImage, SceneEntity, SceneEntityDeletion, SceneUpdate, SpherePrimitive, TextPrimitive,
    Timestamp, Vector2, Vector3, packed_element_field::NumericType,
};
use foxglove::{Encode, Schema};

use super::{Item, RawTopic};
use crate::feed::protocol::Topic;
use crate::pose::Pose;

/// The recorded channels, in [`topics`] order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Channel {
    /// `/vlp16/data`: every VLP-16 data datagram.
    Vlp16Data,
    /// `/vlp16/position`: every VLP-16 position datagram.
    Vlp16Position,
    /// `/radar/frame`: every MPR frame.
    RadarFrame,
    /// `/thermal/image`: thermal frames, centi-kelvin.
    Thermal,
    /// `/lidar/points`: each complete rotation's points, LiDAR frame.
    LidarPoints,
    /// `/scan/fused`: the fused obstacle scan, placed in the map.
    ScanFused,
    /// `/scan/tempered`: S_Temp, placed in the map.
    ScanTempered,
    /// `/tf`: map → base_link.
    Tf,
    /// `/hazards`: the active hazards as scene entities.
    Hazards,
    /// `/hazards/events`: the feed's hazard events.
    HazardEvents,
    /// `/health`: the feed's health reports.
    Health,
    /// `/map`: the stitched map, one field per layer.
    Map,
    /// `/input/odometry`: odometry as given to the SLAM.
    Odometry,
    /// `/input/pose`: the robot's pose as given (SLAM off).
    PoseInput,
    /// `/input/readings`: the gas readings as the monitors got them.
    Readings,
}

/// Every channel.
pub const CHANNELS: [Channel; 15] = [
    Channel::Vlp16Data,
    Channel::Vlp16Position,
    Channel::RadarFrame,
    Channel::Thermal,
    Channel::LidarPoints,
    Channel::ScanFused,
    Channel::ScanTempered,
    Channel::Tf,
    Channel::Hazards,
    Channel::HazardEvents,
    Channel::Health,
    Channel::Map,
    Channel::Odometry,
    Channel::PoseInput,
    Channel::Readings,
];

/// A channel's topic, schema and message encoding.
#[derive(Debug, Clone)]
pub struct TopicSpec {
    /// Which.
    pub channel: Channel,
    /// The MCAP topic.
    pub topic: &'static str,
    /// Its schema.
    pub schema: Schema,
    /// `protobuf`, `json` or `hazardd.raw`.
    pub message_encoding: &'static str,
}

/// The schema encoding of the raw channels: the schema's data is a text
/// saying what the bytes are.
pub const RAW_SCHEMA_ENCODING: &str = "hazardd.raw/1";

fn raw(channel: Channel, topic: &'static str, name: &str, text: &'static str) -> TopicSpec {
    TopicSpec {
        channel,
        topic,
        schema: Schema::new(name, RAW_SCHEMA_ENCODING, Cow::Borrowed(text.as_bytes())),
        message_encoding: "hazardd.raw",
    }
}

fn fg<T: Encode>(channel: Channel, topic: &'static str) -> TopicSpec {
    TopicSpec {
        channel,
        topic,
        // Every Foxglove message type has its schema.
        schema: T::get_schema().unwrap_or_else(|| Schema::new("", "", Cow::<[u8]>::Borrowed(&[]))),
        message_encoding: "protobuf",
    }
}

fn json(channel: Channel, topic: &'static str, name: &str, schema: &'static str) -> TopicSpec {
    TopicSpec {
        channel,
        topic,
        schema: Schema::new(name, "jsonschema", Cow::Borrowed(schema.as_bytes())),
        message_encoding: "json",
    }
}

const POSE_SCHEMA: &str = r#"{"title":"hazardd.PoseInput","description":"A planar pose given to the pipeline (m, rad) and who gave it","type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"yaw":{"type":"number"},"source":{"type":"string"}}}"#;

/// The JSON of a pose input.
pub fn pose_json(p: &Pose, source: &str) -> String {
    serde_json::json!({"x": p.x, "y": p.y, "yaw": p.yaw, "source": source}).to_string()
}

/// The spec of every channel, in [`CHANNELS`] order.
pub fn topics() -> Vec<TopicSpec> {
    CHANNELS
        .iter()
        .map(|&c| match c {
            Channel::Vlp16Data => raw(
                c,
                "/vlp16/data",
                "hazardd.Vlp16Datagram",
                "The UDP payload of one VLP-16 data packet exactly as received \
                 (1206 bytes when well formed); log time = host receive time.",
            ),
            Channel::Vlp16Position => raw(
                c,
                "/vlp16/position",
                "hazardd.Vlp16Datagram",
                "The UDP payload of one VLP-16 position packet exactly as \
                 received (512 bytes when well formed); log time = host receive time.",
            ),
            Channel::RadarFrame => raw(
                c,
                "/radar/frame",
                "hazardd.MprFrame",
                "One MPR frame as on the serial line (sync, header, payload, \
                 CRC-32; docs/radar.md); log time = host receive time.",
            ),
            Channel::Thermal => fg::<RawImage>(c, "/thermal/image"),
            Channel::LidarPoints => fg::<PointCloud>(c, "/lidar/points"),
            Channel::ScanFused => fg::<PointCloud>(c, "/scan/fused"),
            Channel::ScanTempered => fg::<PointCloud>(c, "/scan/tempered"),
            Channel::Tf => fg::<FrameTransform>(c, "/tf"),
            Channel::Hazards => fg::<SceneUpdate>(c, "/hazards"),
            Channel::HazardEvents => json(
                c,
                "/hazards/events",
                "hazardd.HazardEvent",
                r#"{"title":"hazardd.HazardEvent","description":"A hazard event as on the feed (docs/protocol.md)","type":"object","properties":{"type":{"type":"string"},"seq":{"type":"integer"},"hazard":{"type":"object"}}}"#,
            ),
            Channel::Health => json(
                c,
                "/health",
                "hazardd.Health",
                r#"{"title":"hazardd.Health","description":"A health report as on the feed (docs/protocol.md)","type":"object","properties":{"type":{"type":"string"},"components":{"type":"array","items":{"type":"object"}}}}"#,
            ),
            Channel::Map => fg::<Grid>(c, "/map"),
            Channel::Odometry => json(c, "/input/odometry", "hazardd.PoseInput", POSE_SCHEMA),
            Channel::PoseInput => json(c, "/input/pose", "hazardd.PoseInput", POSE_SCHEMA),
            Channel::Readings => json(
                c,
                "/input/readings",
                "hazardd.Readings",
                r#"{"title":"hazardd.Readings","description":"A batch of gas readings as the monitors got it (the feed's ingest readings, docs/protocol.md)","type":"object","properties":{"readings":{"type":"array","items":{"type":"object","properties":{"sensor":{"type":"string"},"species":{"type":"string"},"ppm":{"type":"number"},"position":{"type":"array","items":{"type":"number"}},"sensor_time_s":{"type":"number"}}}}}}"#,
            ),
        })
        .collect()
}

/// The raw channel of a raw topic.
pub fn raw_channel(t: RawTopic) -> Channel {
    match t {
        RawTopic::Vlp16Data => Channel::Vlp16Data,
        RawTopic::Vlp16Position => Channel::Vlp16Position,
        RawTopic::RadarFrame => Channel::RadarFrame,
    }
}

fn stamp(ns: u64) -> Option<Timestamp> {
    Timestamp::new_checked((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

fn planar(p: &Pose, z: f64) -> FgPose {
    let h = p.yaw / 2.0;
    FgPose {
        position: Some(Vector3 { x: p.x, y: p.y, z }),
        orientation: Some(Quaternion {
            x: 0.0,
            y: 0.0,
            z: h.sin(),
            w: h.cos(),
        }),
    }
}

fn f32_fields(names: &[&str]) -> Vec<PackedElementField> {
    names
        .iter()
        .enumerate()
        .map(|(i, n)| PackedElementField {
            name: (*n).into(),
            offset: 4 * i as u32,
            r#type: NumericType::Float32 as i32,
        })
        .collect()
}

fn cloud(
    log_ns: u64,
    frame: &str,
    pose: Option<FgPose>,
    names: &[&str],
    data: Vec<u8>,
) -> PointCloud {
    PointCloud {
        timestamp: stamp(log_ns),
        frame_id: frame.into(),
        pose,
        point_stride: 4 * names.len() as u32,
        fields: f32_fields(names),
        data: Bytes::from(data),
    }
}

fn push_f32(out: &mut Vec<u8>, vs: &[f32]) {
    for v in vs {
        out.extend_from_slice(&v.to_le_bytes());
    }
}

/// A level's colour: red, orange, yellow.
fn level_colour(level: &str) -> Color {
    let (r, g, b) = match level {
        "critical" => (0.9, 0.1, 0.1),
        "warning" => (1.0, 0.55, 0.0),
        _ => (0.95, 0.85, 0.2),
    };
    Color { r, g, b, a: 0.8 }
}

/// The scene update for one feed hazard event: the hazard as a sphere and
/// a label at its position (an entity per hazard id), or its deletion
/// when cleared. `None` for a hazard with no position.
pub fn scene_update(log_ns: u64, line: &str) -> Option<SceneUpdate> {
    let v: serde_json::Value = serde_json::from_str(line).ok()?;
    let h = v.get("hazard")?;
    let id = h.get("id")?.as_str()?.to_string();
    if h.get("state").and_then(|s| s.as_str()) == Some("cleared") {
        return Some(SceneUpdate {
            deletions: vec![SceneEntityDeletion {
                timestamp: stamp(log_ns),
                r#type: 0,
                id,
            }],
            entities: Vec::new(),
        });
    }
    let p = h.get("position")?.as_array()?;
    let at = |i: usize| p.get(i).and_then(|x| x.as_f64()).unwrap_or(0.0);
    let size = h
        .get("extent_m")
        .and_then(|e| e.as_array())
        .and_then(|e| e.iter().filter_map(|x| x.as_f64()).reduce(f64::max))
        .map_or(0.5, |e| (2.0 * e).clamp(0.3, 5.0));
    let level = h.get("level").and_then(|l| l.as_str()).unwrap_or("info");
    let kind = h.get("kind").and_then(|k| k.as_str()).unwrap_or("hazard");
    let value = h
        .get("value")
        .and_then(|m| Some(format!(" {} {}", m.get("value")?, m.get("unit")?.as_str()?)))
        .unwrap_or_default();
    let pose = planar(
        &Pose {
            x: at(0),
            y: at(1),
            yaw: 0.0,
        },
        at(2),
    );
    let mut label = pose;
    if let Some(pos) = label.position.as_mut() {
        pos.z += size;
    }
    Some(SceneUpdate {
        deletions: Vec::new(),
        entities: vec![SceneEntity {
            timestamp: stamp(log_ns),
            frame_id: "map".into(),
            id,
            spheres: vec![SpherePrimitive {
                pose: Some(pose),
                size: Some(Vector3 {
                    x: size,
                    y: size,
                    z: size,
                }),
                color: Some(level_colour(level)),
            }],
            texts: vec![TextPrimitive {
                pose: Some(label),
                billboard: true,
                font_size: 14.0,
                scale_invariant: true,
                color: Some(Color {
                    r: 1.0,
                    g: 1.0,
                    b: 1.0,
                    a: 1.0,
                }),
                text: format!("{level} {kind}{value}"),
            }],
            ..Default::default()
        }],
    })
}

/// base_link → lidar: where the LiDAR sits on the robot (planar).
pub fn mount_transform(log_ns: u64, mount: &Pose) -> FrameTransform {
    let fp = planar(mount, 0.0);
    FrameTransform {
        timestamp: stamp(log_ns),
        parent_frame_id: "base_link".into(),
        child_frame_id: "lidar".into(),
        translation: fp.position,
        rotation: fp.orientation,
    }
}

/// map → base_link from a feed pose line.
pub fn frame_transform(log_ns: u64, line: &str) -> Option<FrameTransform> {
    let v: serde_json::Value = serde_json::from_str(line).ok()?;
    let p = Pose {
        x: v.get("x")?.as_f64()?,
        y: v.get("y")?.as_f64()?,
        yaw: v.get("yaw")?.as_f64()?,
    };
    let fp = planar(&p, 0.0);
    Some(FrameTransform {
        timestamp: stamp(log_ns),
        parent_frame_id: "map".into(),
        child_frame_id: "base_link".into(),
        translation: fp.position,
        rotation: fp.orientation,
    })
}

/// A thermal frame as `mono16` centi-kelvin (the FLIR radiometric unit;
/// raw counts for a camera that is not radiometric).
pub fn raw_image(f: &thermal::ThermalFrame) -> RawImage {
    let mut data = Vec::with_capacity(f.kelvin.len() * 2);
    for &k in &f.kelvin {
        let v = if f.radiometric { k * 100.0 } else { k };
        data.extend_from_slice(&(v.round().clamp(0.0, 65535.0) as u16).to_le_bytes());
    }
    RawImage {
        timestamp: stamp(f.host_ns.max(0) as u64),
        frame_id: "thermal".into(),
        width: f.width,
        height: f.height,
        encoding: "mono16".into(),
        step: 2 * f.width,
        data: Bytes::from(data),
    }
}

/// A rotation's valid points, LiDAR frame: x, y, z as f32, intensity and
/// ring as u8 (14 bytes a point: the clouds are most of a recording).
pub fn lidar_points(r: &vlp16::Rotation) -> PointCloud {
    lidar_points_every(r, 1)
}

/// [`lidar_points`] with every `step`-th point only (the live view's
/// thinning).
pub fn lidar_points_every(r: &vlp16::Rotation, step: usize) -> PointCloud {
    const STRIDE: usize = 14;
    let step = step.max(1);
    let mut data = Vec::with_capacity(r.points().div_ceil(step) * STRIDE);
    for c in r.iter_firing_order().step_by(step) {
        push_f32(&mut data, &[c.x, c.y, c.z]);
        data.extend_from_slice(&[c.intensity, c.ring]);
    }
    let mut fields = f32_fields(&["x", "y", "z"]);
    for (name, offset) in [("intensity", 12), ("ring", 13)] {
        fields.push(PackedElementField {
            name: name.into(),
            offset,
            r#type: NumericType::Uint8 as i32,
        });
    }
    PointCloud {
        timestamp: stamp(r.stamp.host_ns.max(0) as u64),
        frame_id: "lidar".into(),
        pose: None,
        point_stride: STRIDE as u32,
        fields,
        data: Bytes::from(data),
    }
}

/// The fused obstacle scan (robot frame; `source` 0 LiDAR, 1 radar) and
/// S_Temp (LiDAR frame; `temperature` °C), both placed at the robot's
/// pose in the map frame.
pub fn scans(
    log_ns: u64,
    robot: &Pose,
    r: &crate::pipeline::map::rotation::MapRotation,
) -> (PointCloud, PointCloud) {
    let mut fused = Vec::with_capacity(r.points.len() * 16);
    for p in &r.points {
        let src = match p.kind {
            crate::pipeline::slam::PointKind::Lidar => 0.0,
            _ => 1.0,
        };
        push_f32(&mut fused, &[p.x, p.y, 0.0, src]);
    }
    let mut tempered = Vec::with_capacity(r.tempered.len() * 16);
    for t in &r.tempered {
        push_f32(&mut tempered, &[t[0], t[1], t[2], t[3] - 273.15]);
    }
    let lidar = robot.compose(&r.lidar_mount);
    (
        cloud(
            log_ns,
            "map",
            Some(planar(robot, 0.0)),
            &["x", "y", "z", "source"],
            fused,
        ),
        cloud(
            log_ns,
            "map",
            Some(planar(&lidar, 0.0)),
            &["x", "y", "z", "temperature"],
            tempered,
        ),
    )
}

/// The stitched map as one grid, one f32 field per layer (NaN where
/// unobserved), row 0 at the lowest y as in the NPY exports.
pub fn grid(log_ns: u64, st: &crate::pipeline::map::stitch::Stitched) -> Grid {
    let n = st.width * st.height;
    let k = st.layers.len();
    let mut data = vec![0u8; n * k * 4];
    for (j, l) in st.layers.iter().enumerate() {
        for (i, v) in l.value.iter().enumerate().take(n) {
            let o = (i * k + j) * 4;
            data[o..o + 4].copy_from_slice(&v.to_le_bytes());
        }
    }
    let names: Vec<&str> = st.layers.iter().map(|l| l.name.as_str()).collect();
    Grid {
        timestamp: stamp(log_ns),
        frame_id: "map".into(),
        pose: Some(planar(
            &Pose {
                x: st.origin[0],
                y: st.origin[1],
                yaw: 0.0,
            },
            0.0,
        )),
        column_count: st.width as u32,
        cell_size: Some(Vector2 {
            x: st.cell_m,
            y: st.cell_m,
        }),
        row_stride: (st.width * k * 4) as u32,
        cell_stride: (k * 4) as u32,
        fields: f32_fields(&names),
        data: Bytes::from(data),
    }
}

/// Encodes `m` into `buf` (cleared first); false if it could not be.
pub fn protobuf<T: Encode>(m: &T, buf: &mut Vec<u8>) -> bool {
    buf.clear();
    m.encode(buf).is_ok()
}

/// Encodes `item` into one or more messages, handing each to `out` as
/// (channel, log time, bytes); `buf` is reused.
pub fn encode(item: &Item, buf: &mut Vec<u8>, out: &mut dyn FnMut(Channel, u64, &[u8])) {
    match item {
        Item::Raw {
            topic,
            log_ns,
            data,
        } => out(raw_channel(*topic), *log_ns, data),
        Item::Thermal(f) => {
            if protobuf(&raw_image(f), buf) {
                out(Channel::Thermal, f.host_ns.max(0) as u64, buf);
            }
        }
        Item::Cloud(r) => {
            if protobuf(&lidar_points(r), buf) {
                out(Channel::LidarPoints, r.stamp.host_ns.max(0) as u64, buf);
            }
        }
        Item::Scans {
            log_ns,
            robot,
            rotation,
        } => {
            let (fused, tempered) = scans(*log_ns, robot, rotation);
            // base_link → lidar, so a viewer places `/lidar/points` (in
            // the LiDAR's frame) under the robot's pose.
            if protobuf(&mount_transform(*log_ns, &rotation.lidar_mount), buf) {
                out(Channel::Tf, *log_ns, buf);
            }
            if protobuf(&fused, buf) {
                out(Channel::ScanFused, *log_ns, buf);
            }
            if !rotation.tempered.is_empty() && protobuf(&tempered, buf) {
                out(Channel::ScanTempered, *log_ns, buf);
            }
        }
        Item::Line {
            topic,
            log_ns,
            line,
        } => {
            let text = line.trim_end();
            match topic {
                Topic::Hazards => {
                    out(Channel::HazardEvents, *log_ns, text.as_bytes());
                    if let Some(u) = scene_update(*log_ns, text)
                        && protobuf(&u, buf)
                    {
                        out(Channel::Hazards, *log_ns, buf);
                    }
                }
                Topic::Health => out(Channel::Health, *log_ns, text.as_bytes()),
                Topic::Pose => {
                    if let Some(t) = frame_transform(*log_ns, text)
                        && protobuf(&t, buf)
                    {
                        out(Channel::Tf, *log_ns, buf);
                    }
                }
                Topic::Map => {}
            }
        }
        Item::PoseInput {
            odometry,
            log_ns,
            pose,
            source,
        } => {
            let ch = if *odometry {
                Channel::Odometry
            } else {
                Channel::PoseInput
            };
            out(ch, *log_ns, pose_json(pose, source).as_bytes());
        }
        Item::Readings { log_ns, json } => out(Channel::Readings, *log_ns, json.as_bytes()),
        Item::Map { log_ns, snapshot } => {
            if protobuf(&grid(*log_ns, &snapshot.stitched), buf) {
                out(Channel::Map, *log_ns, buf);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use foxglove::Decode;

    /// Viewers build their message tree from the schema: Lichtblick
    /// rejects a channel whose array has no `items` ("Failed to parse
    /// channel schema").
    #[test]
    fn every_json_schema_is_complete_enough_for_a_viewer() {
        fn walk(v: &serde_json::Value, at: &str) {
            if v.get("type").and_then(|t| t.as_str()) == Some("array") {
                assert!(v.get("items").is_some(), "{at}: an array without items");
            }
            if let Some(props) = v.get("properties").and_then(|p| p.as_object()) {
                for (k, p) in props {
                    assert!(p.get("type").is_some(), "{at}.{k}: no type");
                    walk(p, &format!("{at}.{k}"));
                }
            }
            if let Some(items) = v.get("items") {
                walk(items, &format!("{at}[]"));
            }
        }
        let json: Vec<_> = topics()
            .into_iter()
            .filter(|t| t.schema.encoding == "jsonschema")
            .collect();
        assert!(json.len() >= 3);
        for t in json {
            let v: serde_json::Value = serde_json::from_slice(&t.schema.data).unwrap();
            walk(&v, t.topic);
        }
    }

    #[test]
    fn every_channel_has_a_schema_and_a_unique_topic() {
        let t = topics();
        assert_eq!(t.len(), CHANNELS.len());
        for (spec, c) in t.iter().zip(CHANNELS) {
            assert_eq!(spec.channel, c);
            assert!(!spec.schema.name.is_empty() && !spec.schema.data.is_empty());
        }
        let mut names: Vec<_> = t.iter().map(|s| s.topic).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), t.len());
    }

    #[test]
    fn a_hazard_event_becomes_an_entity_and_its_clearing_a_deletion() {
        let raised = r#"{"type":"hazard","seq":3,"hazard":{"id":"a-1","kind":"remote_hotspot","level":"critical","state":"raised","position":[2.0,-1.0,0.5],"value":{"value":412.0,"unit":"degC"}}}"#;
        let u = scene_update(5, raised).expect("has a position");
        let e = &u.entities[0];
        assert_eq!(e.id, "a-1");
        let c = e.spheres[0].pose.as_ref().and_then(|p| p.position.as_ref());
        assert_eq!(c.map(|p| (p.x, p.y)), Some((2.0, -1.0)));
        assert!(e.texts[0].text.contains("remote_hotspot"));
        let cleared = raised.replace("\"raised\"", "\"cleared\"");
        let d = scene_update(6, &cleared).expect("a deletion");
        assert_eq!(d.deletions[0].id, "a-1");
        assert!(d.entities.is_empty());
        let nowhere = r#"{"type":"hazard","seq":4,"hazard":{"id":"b","kind":"cpu_overheat","level":"warning","state":"raised"}}"#;
        assert!(scene_update(7, nowhere).is_none());
        // It survives its own encoding.
        let mut buf = Vec::new();
        assert!(protobuf(&u, &mut buf));
        let back = SceneUpdate::decode(buf.as_slice()).expect("decodes");
        assert_eq!(back.entities[0].id, "a-1");
    }

    #[test]
    fn a_thermal_frame_is_centikelvin_mono16() {
        let mut f = thermal::ThermalFrame::from_centikelvin(2, 1, &[29315, 37315]);
        f.host_ns = 1_500_000_000;
        let img = raw_image(&f);
        assert_eq!((img.width, img.height, img.step), (2, 1, 4));
        assert_eq!(&img.data[..], &[0x83, 0x72, 0xc3, 0x91]);
        assert_eq!(
            img.timestamp.map(|t| (t.sec(), t.nsec())),
            Some((1, 500_000_000))
        );
    }

    #[test]
    fn a_pose_line_is_a_transform_from_map_to_base_link() {
        let t = frame_transform(
            0,
            r#"{"type":"pose","x":1.5,"y":-2.0,"yaw":1.5707963,"source":"slam"}"#,
        )
        .expect("a pose");
        assert_eq!(
            (t.parent_frame_id.as_str(), t.child_frame_id.as_str()),
            ("map", "base_link")
        );
        let q = t.rotation.expect("rotation");
        assert!((q.z - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-6);
        assert!(frame_transform(0, "{}").is_none());
    }
}
