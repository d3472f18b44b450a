//! The hazard feed's messages (docs/protocol.md): newline-delimited JSON,
//! one object per line, a `type` field, snake_case keys.

use serde::{Deserialize, Serialize};

use crate::hazard::Hazard;
use crate::health::{ComponentReport, SystemReport};

/// Bumped on any incompatible change; sent in `hello`.
pub const PROTOCOL_VERSION: u32 = 1;

/// Subscribable topics.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Topic {
    /// Hazard events (raised, updated, cleared).
    Hazards,
    /// Per-component health, every period.
    Health,
    /// The robot's pose in the map frame, at the scan rate.
    Pose,
    /// The hazard map's metadata (`map_info`), on subscribe and on change;
    /// its layers on request (`get_map`).
    Map,
}

/// An auxiliary reading (a gas unit, an odometry pose) sent by a client.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Reading {
    /// Which sensor produced it (`gas0`).
    pub sensor: String,
    /// Gas species, e.g. `CO`; must match a configured species.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub species: Option<String>,
    /// Concentration.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ppm: Option<f64>,
    /// Where it was measured, if not at the robot's current position.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position: Option<[f64; 3]>,
    /// The sensor's own timestamp.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensor_time_s: Option<f64>,
}

/// The robot's pose in the map frame (the pipeline's one pose type).
pub use crate::pose::Pose;

/// Messages from a client.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum ClientMsg {
    /// Authenticates; required first when a token is configured.
    Auth {
        /// The shared token.
        token: String,
    },
    /// Starts streaming topics; `since_seq` replays the durable log after
    /// that seq first, otherwise the currently active hazards are sent.
    Subscribe {
        /// Topics wanted.
        topics: Vec<Topic>,
        /// Replay hazard events with a seq greater than this.
        #[serde(default)]
        since_seq: Option<u64>,
    },
    /// Liveness check; answered with `pong`.
    Ping {
        /// Echoed back.
        #[serde(default)]
        id: Option<serde_json::Value>,
    },
    /// Auxiliary readings.
    Ingest {
        /// Gas and other readings.
        #[serde(default)]
        readings: Vec<Reading>,
        /// The robot pose; ignored while the SLAM publishes one (it owns
        /// the pose then).
        #[serde(default)]
        pose: Option<Pose>,
        /// Wheel odometry: the robot's pose in the odometry's own frame
        /// (it may drift; only its increments are used), for the SLAM's
        /// prediction.
        #[serde(default)]
        odometry: Option<Pose>,
    },
    /// Asks for the stitched map's layers (all when `layers` is absent),
    /// answered with `map_layer` chunks; at most one request per
    /// `map.request_min_interval_ms`.
    GetMap {
        /// Layer names from `map_info`.
        #[serde(default)]
        layers: Option<Vec<String>>,
    },
}

/// Messages from the server.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ServerMsg {
    /// First message on every connection.
    Hello {
        /// [`PROTOCOL_VERSION`].
        protocol_version: u32,
        /// hazardd's version.
        daemon_version: String,
        /// `robot.name`.
        robot: String,
        /// The newest hazard seq.
        seq: u64,
        /// Whether `auth` must come first.
        auth_required: bool,
        /// How often this connection gets a `heartbeat`: a client that
        /// hears nothing for a few periods knows the feed is stalled, even
        /// while its TCP connection looks open. Absent from servers before
        /// it was added.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        heartbeat_period_ms: Option<u64>,
    },
    /// A hazard event.
    Hazard {
        /// Global, monotonic, continues across restarts.
        seq: u64,
        /// The hazard as of this event.
        hazard: Hazard,
    },
    /// Health, every `daemon.health_period_ms`.
    Health {
        /// UTC, RFC 3339.
        time: String,
        /// `ok` or `degraded`.
        status: String,
        /// Count of active hazards.
        active_hazards: usize,
        /// Per sensor, task and monitor.
        components: Vec<ComponentReport>,
        /// Machine figures.
        system: SystemReport,
        /// When each active hazard was last detected (id → UTC, RFC 3339):
        /// updates are sent only for news, so this is how a client tells a
        /// steady hazard from a stale one.
        #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
        last_detected: std::collections::BTreeMap<String, String>,
    },
    /// The robot's pose (topic `pose`), every scan.
    Pose {
        /// UTC, RFC 3339.
        time: String,
        /// Map frame, metres.
        x: f64,
        /// Map frame, metres.
        y: f64,
        /// Radians, counter-clockwise from the map's x axis.
        yaw: f64,
        /// `slam`, `sim_truth`, `sim_odometry` or `ingest`.
        source: String,
        /// SLAM figures when the source is `slam`: the last match's quality
        /// (share of the scan associated) and the loop closures so far.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        match_ratio: Option<f64>,
        /// See `match_ratio`.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        loop_closures: Option<u64>,
    },
    /// The stitched map's metadata (topic `map`): on subscribe and when the
    /// map changed, at most every `map.publish_period_ms`.
    MapInfo {
        /// Grows with every re-stitch; `map_layer` chunks carry the
        /// version they were cut from.
        version: u64,
        /// UTC, RFC 3339, of the stitch.
        time: String,
        /// Re-stitches since the daemon started.
        restitches: u64,
        /// The grid and its layers, as `map.json` of the exports.
        map: crate::pipeline::map::info::MapJson,
    },
    /// Rows `row0 .. row0 + rows` of one layer (answer to `get_map`).
    MapLayer {
        /// The `map_info` version.
        version: u64,
        /// Layer name.
        name: String,
        /// Its unit.
        unit: String,
        /// Cells per row (the map's width).
        width: usize,
        /// The map's height in cells.
        height: usize,
        /// First row of this chunk (row 0 at the lowest y).
        row0: usize,
        /// Rows in this chunk.
        rows: usize,
        /// Always `f32le+zlib+base64` so far (docs/protocol.md).
        encoding: String,
        /// The cells, row by row.
        data: String,
    },
    /// Sent every `feed.heartbeat_period_ms` to every client.
    Heartbeat {
        /// The newest hazard seq.
        seq: u64,
        /// UTC, RFC 3339.
        time: String,
    },
    /// Acknowledges `subscribe`, after any replay or snapshot.
    Subscribed {
        /// Topics now streaming.
        topics: Vec<Topic>,
        /// The newest seq at this point; live events follow it.
        seq: u64,
        /// Events sent by the replay or snapshot.
        replayed: u64,
    },
    /// Answers `ping`.
    Pong {
        /// The ping's id.
        #[serde(default)]
        id: Option<serde_json::Value>,
    },
    /// Acknowledges `auth`.
    Authenticated,
    /// Acknowledges `ingest`.
    Ingested {
        /// Readings accepted.
        accepted: usize,
    },
    /// Something went wrong; `code` is stable, `message` is for humans.
    Error {
        /// `bad_request`, `auth_required`, `auth_failed`, `slow_consumer`,
        /// `line_too_long`, `too_many_clients`, `idle_timeout`,
        /// `history_truncated`, `unknown_species`, `no_map`,
        /// `unknown_layer`, `rate_limited`.
        code: String,
        /// Human-readable explanation.
        message: String,
    },
    /// The server is shutting down; reconnect later with `since_seq`.
    Goodbye {
        /// Why.
        reason: String,
    },
}

impl ServerMsg {
    /// An `error` message.
    pub fn error(code: &str, message: impl Into<String>) -> ServerMsg {
        ServerMsg::Error {
            code: code.into(),
            message: message.into(),
        }
    }

    /// One line of JSON with its trailing newline.
    pub fn to_line(&self) -> String {
        let mut s = serde_json::to_string(self)
            .unwrap_or_else(|e| format!(r#"{{"type":"error","code":"internal","message":"{e}"}}"#));
        s.push('\n');
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn client_messages_parse_from_documented_examples() {
        let m: ClientMsg = serde_json::from_str(
            r#"{"type":"subscribe","topics":["hazards","health"],"since_seq":41}"#,
        )
        .unwrap();
        assert_eq!(
            m,
            ClientMsg::Subscribe {
                topics: vec![Topic::Hazards, Topic::Health],
                since_seq: Some(41)
            }
        );
        let m: ClientMsg = serde_json::from_str(
            r#"{"type":"ingest","readings":[{"sensor":"gas0","species":"CO","ppm":120.5}]}"#,
        )
        .unwrap();
        assert!(matches!(m, ClientMsg::Ingest { readings, .. } if readings[0].ppm == Some(120.5)));
        assert!(serde_json::from_str::<ClientMsg>(r#"{"type":"subscribe","topic":[]}"#).is_err());
        assert!(serde_json::from_str::<ClientMsg>(r#"{"type":"nope"}"#).is_err());
    }

    #[test]
    fn server_lines_are_single_line_json() {
        let l = ServerMsg::error("bad_request", "a\nb").to_line();
        assert_eq!(l.matches('\n').count(), 1);
        assert!(l.starts_with(r#"{"type":"error","code":"bad_request""#));
        assert_eq!(
            ServerMsg::Authenticated.to_line(),
            "{\"type\":\"authenticated\"}\n"
        );
    }
}
