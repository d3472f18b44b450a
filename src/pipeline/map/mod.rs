//! The GDIM multi-layer hazard map (deliverable section 3.2, built there
//! on grid_map): multi-modal submaps built along the route, one per SLAM
//! submap and in its frame, linked by the SLAM's transforms and stitched
//! into a global map ([`stitch`]) that moves when the graph does.
//!
//! Layers (units as exported):
//! - `occupancy`: log-odds per cell from the fused obstacle scans, free
//!   space ray-cast from the LiDAR to each return; exported as the
//!   probability of occupancy, 0..1 (the obstacle map the prediction
//!   uses). The issue names the SLAM fused scan; we take the obstacle
//!   scan on purpose: the SLAM scan keeps the edge of a dense fog bank
//!   wherever enough laser returns make it a surface (the fire demo's fog
//!   walled off its side walls: 81 % of wall cells seen instead of 99 %),
//!   where the obstacle scan replaces aerosol echoes by the radar's range.
//! - `temperature`: °C of the tempered obstacle scan S_Temp (the paper's
//!   Fig. 8a), the latest observation per cell.
//! - `smoke`: the laser-radar ratio (0..1, 1 clear) per bin, placed on
//!   every cell along its beam up to the radar's range (the aerosol is
//!   somewhere on the beam), once a scan per cell (the first beam that
//!   crosses it), observation-weighted mean.
//! - `wifi`: dBm at the robot's pose; one layer per configured gas
//!   species (ppm at the robot's pose); observation-weighted means.
//! - `hotspot`: beyond the deliverable, the paper's stated future work
//!   ("integration of the detected hotspot features into a specific map
//!   layer ... in a probabilistic way in order to cope with measurement
//!   uncertainties and corresponding misdetections"): log-odds that rise
//!   on the cells of a detected hotspot's points and fall where the
//!   tempered scan sees a cell below the hotspot threshold; exported as a
//!   probability, 0..1.
//!
//! Pure: no tokio, no I/O. Buffers are reused across scans.

mod covered;
mod finish;
pub mod grid;
pub mod hotspots;
pub mod info;
mod place;
pub mod regions;
pub mod restitch;
pub mod rotation;
pub mod stitch;
pub mod tiles;

use crate::pipeline::slam::ScanPoint;
use crate::pose::Pose;

use self::grid::{Grid, LayerCells};
use self::restitch::Restitcher;
use self::stitch::Stitched;
use self::tiles::TILE_SHIFT;

/// `[map]`
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MapConfig {
    /// Build the map in the daemon (its map task, which then owns the
    /// remote-hotspot hazards); `hazardd map` always builds one.
    pub enabled: bool,
    /// Cell side of every layer, metres.
    pub cell_m: f64,
    /// Log-odds added to a cell a return ends in.
    pub hit_log_odds: f32,
    /// Log-odds added to a cell a beam crosses (negative).
    pub miss_log_odds: f32,
    /// Occupancy log-odds are clamped to ±this per submap, so a cell that
    /// changes (a door opened) can change back.
    pub clamp_log_odds: f32,
    /// Free space is ray-cast at most this far, metres.
    pub max_ray_m: f64,
    /// Log-odds a hotspot point adds to its cell.
    pub hotspot_hit_log_odds: f32,
    /// Log-odds a tempered point below the hotspot threshold adds
    /// (negative).
    pub hotspot_cool_log_odds: f32,
    /// The gas species with a layer each (ppm).
    pub gas_species: Vec<String>,
    /// The daemon re-stitches the map and updates the remote hotspots
    /// from its hotspot layer this often, ms.
    pub update_period_ms: u64,
    /// The feed's `map_info` goes out at most this often, ms (only when
    /// the map changed).
    pub publish_period_ms: u64,
    /// A feed client gets at most one `get_map` answer per this, ms.
    pub request_min_interval_ms: u64,
}

impl Default for MapConfig {
    fn default() -> Self {
        MapConfig {
            enabled: true,
            cell_m: 0.1,
            hit_log_odds: 0.9,
            miss_log_odds: -0.4,
            clamp_log_odds: 5.0,
            max_ray_m: 20.0,
            hotspot_hit_log_odds: 0.85,
            hotspot_cool_log_odds: -0.4,
            gas_species: vec!["acetone".into(), "propanol".into()],
            update_period_ms: 500,
            publish_period_ms: 2000,
            request_min_interval_ms: 1000,
        }
    }
}

impl MapConfig {
    /// The values a map cannot be built with, as (key, what is wrong).
    pub fn problems(&self) -> Vec<(&'static str, String)> {
        let mut out = Vec::new();
        if !(self.cell_m.is_finite() && self.cell_m >= 0.01) {
            out.push((
                "map.cell_m",
                format!("must be at least 0.01, not {}", self.cell_m),
            ));
        }
        for (key, v, min) in [
            ("map.update_period_ms", self.update_period_ms, 50),
            ("map.publish_period_ms", self.publish_period_ms, 100),
        ] {
            if v < min {
                out.push((key, format!("must be at least {min} ms, not {v}")));
            }
        }
        let positive = |v: f64| v.is_finite() && v > 0.0;
        for (key, v) in [
            ("map.hit_log_odds", self.hit_log_odds as f64),
            ("map.hotspot_hit_log_odds", self.hotspot_hit_log_odds as f64),
            ("map.clamp_log_odds", self.clamp_log_odds as f64),
            ("map.max_ray_m", self.max_ray_m),
        ] {
            if !positive(v) {
                out.push((key, format!("must be positive, not {v}")));
            }
        }
        for (key, v) in [
            ("map.miss_log_odds", self.miss_log_odds as f64),
            (
                "map.hotspot_cool_log_odds",
                self.hotspot_cool_log_odds as f64,
            ),
        ] {
            if !positive(-v) {
                out.push((key, format!("must be negative, not {v}")));
            }
        }
        out
    }
}

/// How a layer's submaps fuse into the global map.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fuse {
    /// Sum of log-odds, exported as a probability.
    LogOdds,
    /// The most recent observation.
    Latest,
    /// The observation-weighted mean.
    Mean,
}

/// A layer's name, unit and fusion.
#[derive(Debug, Clone, PartialEq)]
pub struct LayerInfo {
    /// `occupancy`, `temperature`, `smoke`, `wifi`, a gas species, or
    /// `hotspot`.
    pub name: String,
    /// Its exported unit.
    pub unit: String,
    /// How submaps fuse.
    pub fuse: Fuse,
    /// Readings at points (the robot's pose: Wi-Fi, gas): each observed
    /// submap cell is placed on the one global cell its centre falls in,
    /// where the layers observed along rays are sampled (every global
    /// cell reads the submap cell under its centre). A rotated submap's
    /// sampling would read a lone reading into no global cell or into
    /// two; placed, every reading counts once, and a stitch reads a
    /// hundred-odd cells a submap instead of every cell around the
    /// robot's path.
    pub points: bool,
}

/// The fixed layers' places; gas layers follow `WIFI`, then `hotspot`.
pub const OCCUPANCY: usize = 0;
/// See [`OCCUPANCY`].
pub const TEMPERATURE: usize = 1;
/// See [`OCCUPANCY`].
pub const SMOKE: usize = 2;
/// See [`OCCUPANCY`].
pub const WIFI: usize = 3;

/// One smoke beam: its bearing (LiDAR frame, radians), the radar's range
/// and the bin's laser-radar ratio.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SmokeBeam {
    /// Radians, LiDAR frame.
    pub bearing: f32,
    /// Metres.
    pub range_m: f32,
    /// 0..1.
    pub lrr: f32,
}

/// What one rotation brings to the map.
#[derive(Debug, Clone, Copy)]
pub struct MapScan<'a> {
    /// Seconds on the caller's clock.
    pub t_s: f64,
    /// The robot in the map frame (the SLAM's estimate).
    pub robot: Pose,
    /// The LiDAR on the robot.
    pub lidar_mount: Pose,
    /// The fused obstacle scan, robot frame
    /// ([`crate::pipeline::perception::Perception::obstacle_scan`]).
    pub slam_points: &'a [ScanPoint],
    /// S_Temp (x, y, z, K), LiDAR frame; empty without a frame.
    pub tempered: &'a [[f32; 4]],
    /// Indices into `tempered` of the detected hotspots' points, ascending
    /// ([`crate::pipeline::hotspot::Hotspot::members`], merged).
    pub hotspot_points: &'a [usize],
    /// The hotspot threshold, K.
    pub hotspot_threshold_k: f32,
    /// The smoke beams (empty without radar).
    pub smoke: &'a [SmokeBeam],
    /// Wi-Fi level at the robot, dBm.
    pub wifi_dbm: Option<f32>,
    /// Gas readings at the robot: (species, ppm).
    pub gas_ppm: &'a [(&'a str, f32)],
}

/// The layers of one SLAM submap, in its frame.
#[derive(Debug, Clone)]
pub struct MapSubmap {
    /// The SLAM submap's id ([`crate::pipeline::slam::submap::Submap::id`]).
    pub id: u64,
    /// Its pose, as the graph last had it.
    pub pose: Pose,
    /// Its cells.
    pub grid: Grid,
    /// The SLAM trimmed it: its pose no longer changes.
    pub frozen: bool,
}

/// The hazard map.
#[derive(Debug)]
pub struct HazardMap {
    cfg: MapConfig,
    layers: Vec<LayerInfo>,
    submaps: Vec<MapSubmap>,
    stitched: Stitched,
    stale: bool,
    restitches: u64,
    /// Which submaps changed since the last stitch.
    restitcher: Restitcher,
    /// Scans inserted, never 0 (the smoke marks' scan, [`Grid::smoke_scan`]).
    scans: u32,
}

impl HazardMap {
    /// An empty map.
    pub fn new(cfg: MapConfig) -> HazardMap {
        let mut layers = vec![
            info("occupancy", "probability", Fuse::LogOdds, false),
            info("temperature", "°C", Fuse::Latest, false),
            info("smoke", "LRR", Fuse::Mean, false),
            info("wifi", "dBm", Fuse::Mean, true),
        ];
        for g in &cfg.gas_species {
            layers.push(info(g, "ppm", Fuse::Mean, true));
        }
        layers.push(info("hotspot", "probability", Fuse::LogOdds, false));
        HazardMap {
            cfg,
            layers,
            submaps: Vec::new(),
            stitched: Stitched::default(),
            stale: true,
            restitches: 0,
            restitcher: Restitcher::default(),
            scans: 0,
        }
    }

    /// The layers, in order.
    pub fn layers(&self) -> &[LayerInfo] {
        &self.layers
    }

    /// The submaps.
    pub fn submaps(&self) -> &[MapSubmap] {
        &self.submaps
    }

    /// Stitches done so far.
    pub fn restitches(&self) -> u64 {
        self.restitches
    }

    /// Of the stitches done, (whole, of those in the frame kept from the
    /// one before, partial): partial ones re-stitched only the cells of
    /// the submaps that changed, whole ones in a kept frame reset only
    /// the cells covered before or now ([`restitch`]).
    pub fn restitch_kinds(&self) -> (u64, u64, u64) {
        (
            self.restitcher.whole,
            self.restitcher.kept,
            self.restitcher.partial,
        )
    }

    /// Cells held over all submaps.
    pub fn cells(&self) -> usize {
        self.submaps
            .iter()
            .map(|s| s.grid.size()[0] * s.grid.size()[1])
            .sum()
    }

    /// Bytes held by the submaps.
    pub fn bytes(&self) -> usize {
        self.submaps.iter().map(|s| s.grid.bytes()).sum()
    }

    /// Updates the submaps' poses from the SLAM's (id, pose); a submap the
    /// SLAM no longer has (trimmed) keeps its last pose.
    pub fn sync_poses<'a>(&mut self, slam: impl IntoIterator<Item = (u64, &'a Pose)>) {
        let mut seen = vec![false; self.submaps.len()];
        for (id, pose) in slam {
            if let Some(k) = self.submaps.iter().position(|s| s.id == id) {
                seen[k] = true;
                if self.submaps[k].pose != *pose {
                    self.submaps[k].pose = *pose;
                    self.stale = true;
                    self.restitcher.touch(k);
                }
            }
        }
        for (sm, seen) in self.submaps.iter_mut().zip(seen) {
            sm.frozen |= !seen;
        }
    }

    /// Adds one rotation to the submap `id` (the SLAM's newest, at
    /// `pose`). A non-finite pose adds nothing, and a point further than
    /// twice `max_ray_m` from the robot is skipped: one bad value must not
    /// grow a grid to the size of the world.
    pub fn insert(&mut self, id: u64, pose: Pose, scan: &MapScan) {
        let finite = |p: &Pose| p.x.is_finite() && p.y.is_finite() && p.yaw.is_finite();
        if !(finite(&pose) && finite(&scan.robot) && finite(&scan.lidar_mount)) {
            return;
        }
        let k = match self.submaps.iter().position(|s| s.id == id) {
            Some(k) => k,
            None => {
                self.submaps.push(MapSubmap {
                    id,
                    pose,
                    grid: Grid::new(self.cfg.cell_m, self.layers.len()),
                    frozen: false,
                });
                self.submaps.len() - 1
            }
        };
        self.stale = true;
        self.restitcher.touch(k);
        self.scans = self.scans.checked_add(1).unwrap_or(1);
        let scan_id = self.scans;
        let cfg = &self.cfg;
        let clamp = cfg.clamp_log_odds;
        let hot_layer = self.layers.len() - 1;
        let sm = &mut self.submaps[k];
        let robot = scan.robot.relative_to(&sm.pose);
        let lidar = robot.compose(&scan.lidar_mount);
        let t = scan.t_s as f32;
        let g = &mut sm.grid;
        // Occupancy: free along each beam, a hit at its end. (Counting a
        // cell once per scan, as Cartographer's inserter does, was tried:
        // the dense-fog workshop then kept 1.9 % of its free cells
        // occupied instead of 1.3 %, the fog's echoes cleared by fewer
        // misses, for no gain in speed.)
        let from = [lidar.x, lidar.y];
        // Squared: an f32's square is exact in f64, and libm's hypot was
        // a percent of a replay.
        let reach2 = (2.0 * cfg.max_ray_m).powi(2);
        let near = |x: f32, y: f32| {
            let (x, y) = (x as f64, y as f64);
            x.is_finite() && y.is_finite() && x * x + y * y <= reach2
        };
        let (miss, hit) = (cfg.miss_log_odds, cfg.hit_log_odds);
        for p in scan.slam_points.iter().filter(|p| near(p.x, p.y)) {
            let end = robot.apply([p.x as f64, p.y as f64]);
            let (dx, dy) = (end[0] - from[0], end[1] - from[1]);
            // Not hypot: no overflow to guard against here (`near`), and
            // libm's hypot was a tenth of inserting.
            let len = (dx * dx + dy * dy).sqrt();
            let end_free = if len > cfg.max_ray_m {
                [
                    from[0] + dx / len * cfg.max_ray_m,
                    from[1] + dy / len * cfg.max_ray_m,
                ]
            } else {
                end
            };
            let end_cell = g.cell_of(end);
            walk_ray(g, OCCUPANCY, from, end_free, Some(end_cell), |l, _, i| {
                if let Some(c) = l.cells.get_mut(i) {
                    c.value = (c.value + miss).clamp(-clamp, clamp);
                }
                l.observe(i, t);
            });
            if len <= cfg.max_ray_m {
                g.include(end_cell, end_cell);
                add_log_odds(g, OCCUPANCY, end_cell, hit, clamp, t);
            }
        }
        // Temperature and the hotspot layer from S_Temp.
        let mut hot = scan.hotspot_points.iter().copied().peekable();
        for (i, q) in scan.tempered.iter().enumerate() {
            if !(near(q[0], q[1]) && q[3].is_finite()) {
                continue;
            }
            let c = g.cell_of(lidar.apply([q[0] as f64, q[1] as f64]));
            g.include(c, c);
            let Some(idx) = g.index(c) else { continue };
            let l = &mut g.layers[TEMPERATURE];
            l.widen(c, c);
            if let Some(c) = l.cells.get_mut(idx) {
                c.value = q[3] - 273.15;
            }
            l.observe(idx, t);
            // Members are ascending (hotspot::Hotspot::members).
            while hot.peek().is_some_and(|&h| h < i) {
                hot.next();
            }
            let is_hot = hot.peek() == Some(&i);
            let delta = if is_hot {
                cfg.hotspot_hit_log_odds
            } else if q[3] < scan.hotspot_threshold_k {
                cfg.hotspot_cool_log_odds
            } else {
                // Hot but not a hotspot (too small a cluster): no evidence.
                continue;
            };
            add_log_odds(g, hot_layer, c, delta, cfg.clamp_log_odds, t);
        }
        // Smoke along each beam.
        for b in scan.smoke {
            if !(b.lrr.is_finite()
                && b.bearing.is_finite()
                && b.range_m.is_finite()
                && b.range_m > 0.0)
            {
                continue;
            }
            let r = (b.range_m as f64).min(cfg.max_ray_m);
            let (s, c) = (b.bearing as f64).sin_cos();
            let end = lidar.apply([c * r, s * r]);
            // Once a scan per cell, the first beam that crosses it: near
            // the robot a dozen neighbouring beams cross one cell, the
            // same smoke seen once (beyond the deliverable; occupancy
            // keeps every beam, see above).
            walk_ray(g, SMOKE, from, end, None, |l, marks, i| {
                if let Some(m) = marks.get_mut(i)
                    && *m != scan_id
                {
                    *m = scan_id;
                    let n = l.observe(i, t);
                    if let Some(c) = l.cells.get_mut(i) {
                        c.value += (b.lrr - c.value) / n as f32;
                    }
                }
            });
        }
        // Readings at the robot.
        let at = g.cell_of([robot.x, robot.y]);
        g.include(at, at);
        if let Some(v) = scan.wifi_dbm {
            add_mean(g, WIFI, at, v, t);
        }
        for (species, v) in scan.gas_ppm {
            if let Some(k) = self.layers.iter().position(|l| l.name == *species) {
                add_mean(g, k, at, *v, t);
            }
        }
    }

    /// Whether the stitched map also keeps each cell's observations and
    /// last time ([`Stitched::observations`]); off in a new map: the
    /// daemon's tasks and the exports read values only, and a whole
    /// re-stitch then writes a third of the bytes. A change re-stitches
    /// the whole map at the next [`HazardMap::stitched`].
    pub fn keep_observations(&mut self, on: bool) {
        if self.stitched.observations != on {
            self.stitched.observations = on;
            self.restitcher.invalidate();
            self.stale = true;
        }
    }

    /// The global map, re-stitched from the submaps if anything changed
    /// since the last call: between loop closures only the cells of the
    /// submaps that changed ([`restitch`]), bit for bit as a whole
    /// re-stitch of the same frame. The frame keeps a margin
    /// ([`restitch::FRAME_MARGIN_M`]) around the submaps so it changes
    /// seldom; [`Stitched::cropped`] trims it.
    pub fn stitched(&mut self) -> &Stitched {
        if self.stale {
            self.restitcher.stitch(
                &self.submaps,
                &self.layers,
                self.cfg.cell_m,
                &mut self.stitched,
            );
            self.restitches += 1;
            self.stale = false;
        }
        &self.stitched
    }
}

fn info(name: &str, unit: &str, fuse: Fuse, points: bool) -> LayerInfo {
    LayerInfo {
        name: name.into(),
        unit: unit.into(),
        fuse,
        points,
    }
}

fn add_log_odds(g: &mut Grid, layer: usize, c: [i32; 2], delta: f32, clamp: f32, t: f32) {
    let Some(i) = g.index(c) else { return };
    let l = &mut g.layers[layer];
    l.widen(c, c);
    if let Some(cell) = l.cells.get_mut(i) {
        cell.value = (cell.value + delta).clamp(-clamp, clamp);
    }
    l.observe(i, t);
}

fn add_mean(g: &mut Grid, layer: usize, c: [i32; 2], v: f32, t: f32) {
    let Some(i) = g.index(c) else { return };
    let l = &mut g.layers[layer];
    l.widen(c, c);
    let n = l.observe_listed(i, c, t);
    if let Some(cell) = l.cells.get_mut(i) {
        cell.value += (v - cell.value) / n as f32;
    }
}

/// Grows `g` to hold the segment `a`–`b` (submap frame) and calls `f`
/// with layer `layer`'s cells, the grid's smoke marks
/// ([`Grid::smoke_scan`]) and the storage index of each cell the segment
/// crosses but `skip`, in order, `a`'s and `b`'s included (Amanatides & Woo's
/// voxel traversal). The index is stepped along with the cell (±1 or ±
/// the row), so a ray costs no index arithmetic nor buffer per cell (the
/// rays were a fifth of a replay's time).
fn walk_ray(
    g: &mut Grid,
    layer: usize,
    a: [f64; 2],
    b: [f64; 2],
    skip: Option<[i32; 2]>,
    mut f: impl FnMut(&mut LayerCells, &mut [u32], usize),
) {
    let cell = g.cell_m();
    let c = g.cell_of(a);
    let end = g.cell_of(b);
    // Every cell of the walk lies in the box of its two ends: an axis
    // that reached its end's is never stepped again below.
    g.include(
        [c[0].min(end[0]), c[1].min(end[1])],
        [c[0].max(end[0]), c[1].max(end[1])],
    );
    let width = g.size()[0] as isize;
    let Some(mut i) = g.index(c) else { return };
    // A cell the caller updates otherwise (a beam's hit); none for
    // `usize::MAX`.
    let skip = skip.and_then(|c| g.index(c)).unwrap_or(usize::MAX);
    let Grid {
        layers, smoke_scan, ..
    } = g;
    let Some(l) = layers.get_mut(layer) else {
        return;
    };
    l.widen_bounds(
        [c[0].min(end[0]), c[1].min(end[1])],
        [c[0].max(end[0]), c[1].max(end[1])],
    );
    let d = [b[0] - a[0], b[1] - a[1]];
    let step = [d[0].signum() as i32, d[1].signum() as i32];
    let step_index = [step[0] as isize, step[1] as isize * width];
    let next = |k: usize| {
        if d[k] == 0.0 {
            return f64::INFINITY;
        }
        let edge = (c[k] + i32::from(step[k] > 0)) as f64 * cell;
        (edge - a[k]) / d[k]
    };
    let t_max = [next(0), next(1)];
    let t_delta = [0, 1].map(|k| {
        if d[k] == 0.0 {
            f64::INFINITY
        } else {
            cell / d[k].abs()
        }
    });
    // The steps left along x and y; once one is 0 only the other axis
    // steps, so the walk ends on `b`'s cell. Selects, not branches: which
    // axis steps next along a slanted ray is a coin toss the branch
    // predictor loses half the time.
    let (mut nx, mut ny) = (
        (end[0] - c[0]).unsigned_abs(),
        (end[1] - c[1]).unsigned_abs(),
    );
    let (mut tx, mut ty) = (t_max[0], t_max[1]);
    // Every tile walked is marked (`skip`'s too: a superset is safe), so
    // stitching can pass over the tiles no ray crossed; once each time the
    // walk enters it (marking every cell was half of inserting a scan).
    let mut at = c;
    let tile = |at: [i32; 2]| [at[0] >> TILE_SHIFT, at[1] >> TILE_SHIFT];
    let mut last = tile(at);
    l.tiles.mark(at);
    if i != skip {
        f(l, smoke_scan, i);
    }
    for _ in 0..nx + ny {
        let x = ny == 0 || (nx != 0 && tx <= ty);
        i = i.wrapping_add_signed(if x { step_index[0] } else { step_index[1] });
        at[0] += if x { step[0] } else { 0 };
        at[1] += if x { 0 } else { step[1] };
        tx += if x { t_delta[0] } else { 0.0 };
        ty += if x { 0.0 } else { t_delta[1] };
        nx -= u32::from(x);
        ny -= u32::from(!x);
        if tile(at) != last {
            last = tile(at);
            l.tiles.mark(at);
        }
        if i != skip {
            f(l, smoke_scan, i);
        }
    }
}

#[cfg(test)]
mod tests;
