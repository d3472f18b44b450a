//! `[viz]`: the Foxglove WebSocket live view.

use serde::{Deserialize, Serialize};

/// `[viz]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VizConfig {
    /// Serve the live view (needs a build with the `viz` feature; without
    /// it the daemon says so and goes on).
    pub enabled: bool,
    /// `host:port` the WebSocket server listens on. Foxglove's usual port;
    /// loopback by default, as the protocol has no authentication.
    pub bind: String,
    /// (hot) Point clouds at most this often (a VLP-16 gives 10 a second).
    pub points_hz: f64,
    /// (hot) A point cloud is thinned (every k-th point) to at most this
    /// many points.
    pub max_points: usize,
    /// (hot) Thermal images at most this often.
    pub thermal_period_ms: u64,
    /// (hot) The map's layers at most this often, and only when they
    /// changed (and to a viewer that subscribes).
    pub map_period_ms: u64,
    /// Messages waiting for the live view's thread; a full queue drops the
    /// newest (counted in the `viz` health line), never the pipeline.
    pub queue: usize,
    /// Messages a viewer may have unsent before its oldest are dropped: a
    /// slow viewer loses frames, the pipeline and the other viewers do not
    /// notice.
    pub client_backlog: usize,
}

impl Default for VizConfig {
    fn default() -> Self {
        VizConfig {
            enabled: false,
            bind: "127.0.0.1:8765".into(),
            points_hz: 5.0,
            max_points: 10_000,
            thermal_period_ms: 500,
            map_period_ms: 2000,
            queue: 512,
            client_backlog: 64,
        }
    }
}

impl VizConfig {
    /// Each key that is out of range, with why.
    pub fn problems(&self) -> Vec<(&'static str, String)> {
        let mut p = Vec::new();
        if self.bind.parse::<std::net::SocketAddr>().is_err() {
            p.push((
                "viz.bind",
                format!("{:?} is not host:port (e.g. 127.0.0.1:8765)", self.bind),
            ));
        }
        if !(self.points_hz > 0.0 && self.points_hz <= 100.0) {
            p.push(("viz.points_hz", "must be in (0, 100]".into()));
        }
        if self.max_points == 0 {
            p.push(("viz.max_points", "must be at least 1".into()));
        }
        if self.map_period_ms < 100 {
            p.push(("viz.map_period_ms", "must be at least 100".into()));
        }
        if self.queue == 0 {
            p.push(("viz.queue", "must be at least 1".into()));
        }
        if self.client_backlog == 0 {
            p.push(("viz.client_backlog", "must be at least 1".into()));
        }
        p
    }
}
