//! The map task: every placed rotation (from the SLAM task after its step,
//! or from perception without SLAM) into the [`HazardMap`], with the
//! monitors' latest Wi-Fi and gas readings at the robot; every
//! `[map] update_period_ms` a re-stitch at the submaps' current graph
//! poses, the remote-hotspot hazards from the hotspot layer's regions, and
//! a snapshot for the feed's `map` topic (`map_info` at most every
//! `publish_period_ms`, the layers on `get_map`).
//!
//! With the map on, remote hotspots come from here and not from each
//! frame's clusters: one physical object is one hazard with a stable id
//! (the region's, and the tracker's association), and its position is the
//! region's, which converges as observations accumulate and moves with the
//! graph on a loop closure.

use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

use tokio::sync::Mutex;

use crate::channel::Receiver;
use crate::feed::map_codec;
use crate::feed::protocol::{ServerMsg, Topic};
use crate::hazard::{Detection, HazardKind, Level};
use crate::health::State;
use crate::hub::{MapInput, blocking};
use crate::pipeline::map::hotspots::{HotspotRegions, LayerHotspot, objects};
use crate::pipeline::map::info::{MapJson, map_json};
use crate::pipeline::map::stitch::{Stitched, StitchedLayer};
use crate::pipeline::map::{HazardMap, MapConfig};
use crate::pipeline::predict::layers::{PredictedMap, regrid};
use crate::supervisor::TaskCtx;

/// A Wi-Fi or gas reading older than this is not the robot's here.
pub(crate) const READING_FRESH_NS: i64 = 2_000_000_000;
/// Hotspot features this recent give a region their details.
const FEATURE_FRESH_NS: i64 = 2_000_000_000;
/// A hot region's cells reach at least this probability.
const REGION_PROBABILITY: f32 = 0.5;
/// A region within this of the last update's keeps its id, metres.
const REGION_MATCH_M: f64 = 0.5;
/// A feature or a door this close to a region is the same object, metres.
const SAME_OBJECT_M: f64 = crate::pipeline::map::hotspots::OBJECT_RADIUS_M;

/// One stitched map as the feed serves it.
#[derive(Debug)]
pub struct MapSnapshot {
    /// Counts the snapshots (a new map or a new prediction).
    pub version: u64,
    /// The map's re-stitch count when it was taken.
    pub restitches: u64,
    /// UTC, RFC 3339.
    pub time: String,
    /// The grid and the submaps, as `map.json`.
    pub json: MapJson,
    /// The layers, cropped to the observed cells.
    pub stitched: Stitched,
    /// `map_layer` lines per layer, encoded on the first request only.
    chunks: OnceLock<Vec<Vec<Arc<str>>>>,
}

impl MapSnapshot {
    /// A snapshot of `st` (cropped) with the submaps of `map`.
    pub fn new(map: &HazardMap, st: Stitched, version: u64) -> MapSnapshot {
        MapSnapshot {
            version,
            restitches: map.restitches(),
            time: humantime::format_rfc3339_millis(std::time::SystemTime::now()).to_string(),
            json: map_json(map, &st),
            stitched: st,
            chunks: OnceLock::new(),
        }
    }

    /// The `map_info` line.
    pub fn info_line(&self) -> String {
        ServerMsg::MapInfo {
            version: self.version,
            time: self.time.clone(),
            restitches: self.restitches,
            map: self.json.clone(),
        }
        .to_line()
    }

    /// The `map_layer` lines of every layer, in layer order, each layer
    /// cut into chunks of at most [`map_codec::CHUNK_CELLS`] cells (whole
    /// rows). CPU work: call it off the async workers.
    pub fn layer_lines(&self) -> &[Vec<Arc<str>>] {
        self.chunks.get_or_init(|| {
            let st = &self.stitched;
            let rows_per = (map_codec::CHUNK_CELLS / st.width.max(1)).max(1);
            st.layers
                .iter()
                .map(|l| {
                    (0..st.height)
                        .step_by(rows_per)
                        .map(|row0| {
                            let rows = rows_per.min(st.height - row0);
                            let cells = &l.value[row0 * st.width..(row0 + rows) * st.width];
                            ServerMsg::MapLayer {
                                version: self.version,
                                name: l.name.clone(),
                                unit: l.unit.clone(),
                                width: st.width,
                                height: st.height,
                                row0,
                                rows,
                                encoding: map_codec::ENCODING.into(),
                                data: map_codec::encode(cells),
                            }
                            .to_line()
                            .into()
                        })
                        .collect()
                })
                .collect()
        })
    }
}

/// The remote hotspot of region `r`: at the region's centroid, valued by
/// the temperature layer; Algorithm 1's details from the nearest recent
/// frame feature when one is on the object.
fn region_detection(
    r: &LayerHotspot,
    features: &[(i64, Detection)],
    door: Option<[f64; 3]>,
    critical_c: f64,
) -> Detection {
    let at = [r.position[0], r.position[1], 0.0];
    let near = |p: [f64; 3]| (p[0] - at[0]).hypot(p[1] - at[1]);
    let feature = features
        .iter()
        .filter_map(|(_, d)| Some((d, near(d.position?))))
        .filter(|(_, dist)| *dist <= SAME_OBJECT_M)
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(d, _)| d);
    let celsius = r
        .celsius
        .map(f64::from)
        .or_else(|| feature.and_then(|f| f.value.as_ref().map(|v| v.value)));
    let level = if celsius.is_some_and(|c| c >= critical_c) {
        Level::Critical
    } else {
        Level::Warning
    };
    let mut d = match feature {
        Some(f) => f.clone(),
        None => Detection::new(HazardKind::RemoteHotspot, "", level)
            .with_source("vlp16")
            .with_source("thermal")
            .with_detail("frame", "map"),
    };
    d.level = level;
    if let Some(c) = celsius {
        d = d.with_value((c * 10.0).round() / 10.0, "degC");
    }
    let on_door = door.is_some_and(|p| near(p) <= SAME_OBJECT_M)
        || d.details.get("on_door").and_then(|v| v.as_bool()) == Some(true);
    d.with_source("map")
        .with_detail("map_region", r.id)
        .with_detail(
            "probability",
            (f64::from(r.probability) * 100.0).round() / 100.0,
        )
        .with_detail("cells", r.cells as u64)
        .with_detail("on_door", on_door)
        .at(Some(at))
}

/// The task's state between ticks; `hazardd replay` keeps one too, fed
/// on the recording's clock (so nothing here reads the machine's).
pub(crate) struct MapState {
    map: HazardMap,
    regions: HotspotRegions,
    features: Vec<(i64, Detection)>,
    door: Option<(i64, [f64; 3])>,
    gas: Vec<(String, f32)>,
    insert_ms: f64,
    stitch_ms: f64,
    published: Option<(u64, Instant)>,
    /// The prediction the last snapshot carries.
    prediction: Option<Arc<PredictedMap>>,
    /// Snapshots taken (the feed's map version: a new prediction on an
    /// unchanged map is a new version too).
    snapshots: u64,
    /// The stitched map's width and height, cells.
    size: (usize, usize),
    /// Host time the map's clock starts at, ns: cells keep when they were
    /// observed as f32 seconds, which resolve 8 ms a day from here
    /// and 128 s as seconds since 1970.
    start_ns: i64,
}

impl MapState {
    /// An empty map whose clock starts at `start_ns` (host time).
    pub(crate) fn new(cfg: MapConfig, start_ns: i64) -> MapState {
        MapState {
            map: HazardMap::new(cfg),
            regions: HotspotRegions::new(REGION_PROBABILITY, REGION_MATCH_M),
            features: Vec::new(),
            door: None,
            gas: Vec::new(),
            insert_ms: 0.0,
            stitch_ms: 0.0,
            published: None,
            prediction: None,
            snapshots: 0,
            size: (0, 0),
            start_ns,
        }
    }

    fn insert(&mut self, ctx: &TaskCtx, input: MapInput) {
        let now = vlp16::source::now_ns();
        let fresh = |t: i64| now - t <= READING_FRESH_NS;
        let (wifi, gas) = match ctx.hub.latest_readings.lock() {
            Ok(r) => (
                r.wifi_dbm.filter(|(t, _)| fresh(*t)).map(|(_, v)| v),
                r.gas_ppm
                    .iter()
                    .filter(|(_, (t, _))| fresh(*t))
                    .map(|(k, (_, v))| (k.clone(), *v))
                    .collect(),
            ),
            Err(_) => (None, Vec::new()),
        };
        ctx.hub
            .tap
            .scans(input.host_ns, input.robot, &input.part.rotation);
        self.insert_at(input, wifi, gas);
    }

    /// One placed rotation into the map, with the Wi-Fi and gas readings
    /// at the robot then.
    pub(crate) fn insert_at(
        &mut self,
        input: MapInput,
        wifi: Option<f32>,
        gas: Vec<(String, f32)>,
    ) {
        self.gas = gas;
        let gas: Vec<(&str, f32)> = self.gas.iter().map(|(k, v)| (k.as_str(), *v)).collect();
        let MapInput {
            part,
            host_ns,
            robot,
            submap,
            poses,
        } = input;
        let scan = part
            .rotation
            .scan((host_ns - self.start_ns) as f64 * 1e-9, robot, wifi, &gas);
        let t0 = Instant::now();
        let map = &mut self.map;
        blocking(|| {
            map.sync_poses(poses.iter().map(|(id, p)| (*id, p)));
            map.insert(submap.0, submap.1, &scan);
        });
        self.insert_ms = ema(self.insert_ms, t0.elapsed().as_secs_f64() * 1e3);
        self.features
            .retain(|(t, _)| host_ns - *t <= FEATURE_FRESH_NS);
        self.features
            .extend(part.features.into_iter().map(|d| (host_ns, d)));
        if let Some(d) = part.door {
            self.door = Some((host_ns, d));
        }
    }

    /// Re-stitches, raises the regions' hazards, publishes the snapshot.
    fn update(&mut self, ctx: &TaskCtx) {
        let cfg = ctx.config();
        let prediction = ctx.hub.prediction.borrow().clone();
        let (detections, snapshot) = self.update_at(
            cfg.perception.hotspot_critical_c,
            vlp16::source::now_ns(),
            prediction,
        );
        for d in detections {
            ctx.hub.detect(d);
        }
        if let Some(mut st) = snapshot {
            self.snapshots += 1;
            let version = self.snapshots;
            self.size = (st.width, st.height);
            // The latest prediction, on this grid (made on an earlier one).
            if let Some(p) = &self.prediction {
                for l in &p.grid.layers {
                    st.layers.push(StitchedLayer {
                        name: l.name.clone(),
                        unit: l.unit.clone(),
                        value: regrid(&p.grid, &l.value, &st),
                        count: Vec::new(),
                        last_s: Vec::new(),
                    });
                }
            }
            let snap = Arc::new(MapSnapshot::new(&self.map, st, version));
            let due = self.published.is_none_or(|(v, at)| {
                v != version && at.elapsed() >= Duration::from_millis(cfg.map.publish_period_ms)
            });
            if due {
                ctx.hub.publish(Topic::Map, snap.info_line());
                self.published = Some((version, Instant::now()));
            }
            ctx.hub.map.send_replace(Some(snap));
        }
    }

    /// Re-stitches (when the graph or the prediction changed) and gives
    /// the remote hotspots of the hotspot layer's regions at `now_ns`,
    /// with the cropped map when it changed.
    pub(crate) fn update_at(
        &mut self,
        critical_c: f64,
        now_ns: i64,
        prediction: Option<Arc<PredictedMap>>,
    ) -> (Vec<Detection>, Option<Stitched>) {
        if self.map.submaps().is_empty() {
            return (Vec::new(), None);
        }
        let t0 = Instant::now();
        let before = self.map.restitches();
        let predicted = !same_arc(&prediction, &self.prediction);
        self.prediction = prediction;
        let (map, regions) = (&mut self.map, &mut self.regions);
        let snapshot = blocking(|| {
            let changed = {
                map.stitched();
                map.restitches() != before || predicted
            };
            let st = map.stitched();
            regions.update(st);
            changed.then(|| st.cropped_values())
        });
        if snapshot.is_some() {
            self.stitch_ms = ema(self.stitch_ms, t0.elapsed().as_secs_f64() * 1e3);
        }
        let door = self
            .door
            .filter(|(t, _)| now_ns - *t <= FEATURE_FRESH_NS)
            .map(|(_, d)| d);
        let detections = objects(self.regions.regions(), SAME_OBJECT_M)
            .iter()
            .map(|r| region_detection(r, &self.features, door, critical_c))
            .collect();
        (detections, snapshot)
    }

    /// A snapshot of `st` (a cropped map of this state's) with this
    /// state's submaps.
    pub(crate) fn snapshot(&self, st: Stitched, version: u64) -> MapSnapshot {
        MapSnapshot::new(&self.map, st, version)
    }

    fn health(&self) -> String {
        let (w, h) = self.size;
        format!(
            "{} submaps, {w}×{h} cells, {:.1} MB; insert {:.2} ms, stitch {:.1} ms; {} hotspot region(s); version {}",
            self.map.submaps().len(),
            self.map.bytes() as f64 / 1e6,
            self.insert_ms,
            self.stitch_ms,
            self.regions.regions().len(),
            self.map.restitches(),
        )
    }
}

fn same_arc<T>(a: &Option<Arc<T>>, b: &Option<Arc<T>>) -> bool {
    match (a, b) {
        (Some(a), Some(b)) => Arc::ptr_eq(a, b),
        (None, None) => true,
        _ => false,
    }
}

fn ema(old: f64, new: f64) -> f64 {
    if old == 0.0 {
        new
    } else {
        0.9 * old + 0.1 * new
    }
}

/// The supervised map task.
pub async fn run(ctx: TaskCtx, rx: Arc<Mutex<Receiver<MapInput>>>) -> anyhow::Result<()> {
    let mut rx = rx.lock().await;
    let mut tick = tokio::time::interval(Duration::from_secs(1));
    let mut reported_drops = rx.dropped();
    // Switched off and on by the config: each time on, an empty map.
    while ctx.wait_enabled(|c| c.map.enabled).await {
        let loaded = ctx.config().map.clone();
        let mut state = MapState::new(loaded.clone(), vlp16::source::now_ns());
        let mut update = tokio::time::interval(Duration::from_millis(loaded.update_period_ms));
        update.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        ctx.health.set(State::Ok, "waiting for the first rotation");
        loop {
            tokio::select! {
                _ = ctx.shutdown.cancelled() => return Ok(()),
                _ = tick.tick() => {
                    ctx.health.beat();
                    let d = rx.dropped();
                    ctx.health.dropped(d - reported_drops);
                    reported_drops = d;
                    if ctx.config().map != loaded {
                        tracing::warn!("[map] changed: the map starts again, empty");
                        ctx.hub.map.send_replace(None);
                        break;
                    }
                }
                _ = update.tick() => {
                    state.update(&ctx);
                    if !state.map.submaps().is_empty() {
                        ctx.health.set(State::Ok, state.health());
                    }
                }
                input = rx.recv() => {
                    let Some(input) = input else { return Ok(()) };
                    state.insert(&ctx, input);
                    ctx.health.data(1);
                }
            }
        }
    }
    Ok(())
}
