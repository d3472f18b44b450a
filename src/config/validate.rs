//! Validation of a parsed [`Config`]: every range and cross-field rule,
//! each problem named by its dotted key (the loader adds the line).

use super::{Config, Problem};

impl Config {
    /// Every range and cross-field problem, with key paths.
    pub fn validate(&self) -> Vec<Problem> {
        let mut v = Validator::default();
        v.check(
            !self.robot.name.trim().is_empty(),
            "robot.name",
            "must not be empty",
        );
        let d = &self.daemon;
        v.range("daemon.health_period_ms", d.health_period_ms, 50, 60_000);
        v.range("daemon.stall_timeout_ms", d.stall_timeout_ms, 100, 600_000);
        v.range(
            "daemon.restart_backoff_min_ms",
            d.restart_backoff_min_ms,
            1,
            60_000,
        );
        v.check(
            d.restart_backoff_max_ms >= d.restart_backoff_min_ms,
            "daemon.restart_backoff_max_ms",
            "must be at least daemon.restart_backoff_min_ms",
        );
        v.range(
            "daemon.channel_capacity",
            d.channel_capacity as u64,
            1,
            1 << 20,
        );
        let f = &self.feed;
        v.check(
            f.bind.parse::<std::net::SocketAddr>().is_ok(),
            "feed.bind",
            &format!("`{}` is not an IP:port address", f.bind),
        );
        v.range("feed.max_clients", f.max_clients as u64, 1, 4096);
        v.range(
            "feed.max_line_bytes",
            f.max_line_bytes as u64,
            256,
            16 << 20,
        );
        v.range("feed.idle_timeout_ms", f.idle_timeout_ms, 1000, 86_400_000);
        v.range("feed.client_queue", f.client_queue as u64, 2, 1 << 20);
        v.range("feed.write_timeout_ms", f.write_timeout_ms, 10, 600_000);
        v.range(
            "feed.heartbeat_period_ms",
            f.heartbeat_period_ms,
            50,
            60_000,
        );
        if let Some(t) = &f.auth_token {
            v.check(
                t.len() >= 8,
                "feed.auth_token",
                "must be at least 8 characters",
            );
        }
        v.range(
            "hazard_log.max_file_bytes",
            self.hazard_log.max_file_bytes,
            4096,
            1 << 40,
        );
        v.range(
            "hazard_log.max_files",
            self.hazard_log.max_files as u64,
            1,
            1000,
        );
        v.positive("sim.rate", self.sim.rate);
        v.non_negative("sim.gas_hz", self.sim.gas_hz);
        let t = &self.tracker;
        v.range("tracker.raise_after", t.raise_after as u64, 1, 1000);
        v.range("tracker.clear_after_ms", t.clear_after_ms, 1, 86_400_000);
        v.positive("tracker.association_radius_m", t.association_radius_m);
        v.non_negative("tracker.value_smoothing_s", t.value_smoothing_s);
        v.check(
            (0.0..1.0).contains(&t.deadband_ratio),
            "tracker.deadband_ratio",
            "must be within 0..1",
        );
        for (unit, band) in &t.deadband {
            v.non_negative(&format!("tracker.deadband.{unit}"), *band);
        }
        let m = &self.monitors;
        v.range(
            "monitors.internal.period_ms",
            m.internal.period_ms,
            50,
            3_600_000,
        );
        v.check(
            m.internal.cpu_critical_c >= m.internal.cpu_warning_c,
            "monitors.internal.cpu_critical_c",
            "must be at least monitors.internal.cpu_warning_c",
        );
        v.non_negative("monitors.internal.cpu_margin_c", m.internal.cpu_margin_c);
        v.non_negative(
            "monitors.internal.min_free_disk_mib",
            m.internal.min_free_disk_mib,
        );
        v.non_negative(
            "monitors.internal.min_available_memory_mib",
            m.internal.min_available_memory_mib,
        );
        v.range("monitors.wifi.period_ms", m.wifi.period_ms, 50, 3_600_000);
        v.check(
            !m.wifi.interface.is_empty(),
            "monitors.wifi.interface",
            "must not be empty",
        );
        v.check(
            m.wifi.critical_dbm <= m.wifi.warning_dbm,
            "monitors.wifi.critical_dbm",
            "must be at most monitors.wifi.warning_dbm (lower signal is worse)",
        );
        v.non_negative("monitors.wifi.margin_db", m.wifi.margin_db);
        v.range(
            "monitors.ambient.period_ms",
            m.ambient.period_ms,
            50,
            3_600_000,
        );
        v.check(
            m.ambient.scale != 0.0 && m.ambient.scale.is_finite(),
            "monitors.ambient.scale",
            "must be a non-zero number",
        );
        v.check(
            m.ambient.critical_c >= m.ambient.warning_c,
            "monitors.ambient.critical_c",
            "must be at least monitors.ambient.warning_c",
        );
        v.non_negative("monitors.ambient.margin_c", m.ambient.margin_c);
        v.range(
            "monitors.gas.stale_after_ms",
            m.gas.stale_after_ms,
            1,
            86_400_000,
        );
        let mut seen = std::collections::BTreeSet::new();
        for (i, s) in m.gas.species.iter().enumerate() {
            let k = format!("monitors.gas.species[{i}]");
            v.check(
                !s.name.is_empty(),
                &format!("{k}.name"),
                "must not be empty",
            );
            v.check(
                seen.insert(s.name.clone()),
                &format!("{k}.name"),
                &format!("species `{}` is listed twice", s.name),
            );
            if let (Some(w), Some(c)) = (s.harmful_ppm, s.critical_ppm) {
                v.check(
                    c >= w,
                    &format!("{k}.critical_ppm"),
                    "must be at least harmful_ppm",
                );
            }
            for (name, val) in [
                ("harmful_ppm", s.harmful_ppm),
                ("critical_ppm", s.critical_ppm),
                ("low_visibility_ppm", s.low_visibility_ppm),
            ] {
                if let Some(x) = val {
                    v.positive(&format!("{k}.{name}"), x);
                }
            }
            v.non_negative(&format!("{k}.margin_ppm"), s.margin_ppm);
        }
        sensors(self, &mut v);
        perception(&self.perception, &mut v);
        for (key, message) in self.slam.problems() {
            v.check(false, key, &message);
        }
        for (key, message) in self.map.problems() {
            v.check(false, key, &message);
        }
        for (key, message) in self.predict.problems() {
            v.check(false, &key, &message);
        }
        for (key, message) in self.record.problems() {
            v.check(false, key, &message);
        }
        for (key, message) in self.viz.problems() {
            v.check(false, key, &message);
        }
        cross_keys(self, &mut v);
        v.problems
    }
}

/// Timeouts a sensor can be given: long enough to see one packet, short
/// enough that a lost sensor is noticed the same minute.
const SENSOR_TIMEOUT_MS: (u64, u64) = (10, 600_000);

/// The drivers' settings. A value of the right type can still mean no
/// data at all (a negative range limit, a zero baud rate, `rpm = 0` making
/// every rotation late): each is named here rather than left to show up as
/// a silent or "lost" sensor.
fn sensors(c: &Config, v: &mut Validator) {
    let t = &c.thermal;
    v.check(
        t.source != super::ThermalSource::Gige || t.address.parse::<std::net::SocketAddr>().is_ok(),
        "thermal.address",
        &format!(
            "`{}` is not an IP:port address (GigE Vision control is port 3956)",
            t.address
        ),
    );
    let l = &c.lidar;
    v.check(
        l.data_port != 0,
        "lidar.data_port",
        "must be a port (2368 is the VLP-16's)",
    );
    v.check(
        l.position_port == 0 || l.position_port != l.data_port,
        "lidar.position_port",
        "must differ from lidar.data_port (0: do not listen)",
    );
    v.non_negative("lidar.replay_rate", l.replay_rate);
    v.non_negative("lidar.min_range_m", f64::from(l.min_range_m));
    v.check(
        l.max_range_m.is_finite() && l.max_range_m > l.min_range_m,
        "lidar.max_range_m",
        "must be above lidar.min_range_m",
    );
    v.check(
        (0.0..360.0).contains(&l.cut_angle_deg),
        "lidar.cut_angle_deg",
        &format!("{} is not within 0..360", l.cut_angle_deg),
    );
    // The VLP-16's motor runs at 300–1200 rpm (manual, section 9).
    v.check(
        (300.0..=1200.0).contains(&l.rpm),
        "lidar.rpm",
        &format!("{} is not within the VLP-16's 300..=1200", l.rpm),
    );
    let (lo, hi) = SENSOR_TIMEOUT_MS;
    v.range("lidar.timeout_ms", l.timeout_ms, lo, hi);
    v.range(
        "lidar.record_max_bytes",
        l.record_max_bytes,
        1 << 16,
        1 << 40,
    );
    let r = &c.radar;
    v.range("radar.baud", u64::from(r.baud), 1200, 12_000_000);
    v.range(
        "radar.max_frame_bytes",
        r.max_frame_bytes as u64,
        256,
        1 << 28,
    );
    v.range("radar.timeout_ms", r.timeout_ms, lo, hi);
    v.positive("radar.sweep_rate_hz", r.sweep_rate_hz);
    v.check(
        r.threshold_db.is_finite(),
        "radar.threshold_db",
        "must be a number",
    );
    v.non_negative("radar.min_range_m", f64::from(r.min_range_m));
    v.check(
        r.max_range_m.is_finite() && r.max_range_m > r.min_range_m,
        "radar.max_range_m",
        "must be above radar.min_range_m",
    );
    let t = &c.thermal;
    v.range("thermal.width", u64::from(t.width), 1, 8192);
    v.range("thermal.height", u64::from(t.height), 1, 8192);
    v.range("thermal.timeout_ms", t.timeout_ms, lo, hi);
}

/// The pipeline's settings: bands and windows must not be empty, sizes
/// must be ordered, scales positive. Offsets and angles of the mounts may
/// be anything finite.
fn perception(p: &crate::config::PerceptionConfig, v: &mut Validator) {
    let finite = |v: &mut Validator, key: &str, x: f64| {
        v.check(x.is_finite(), key, "must be a number");
    };
    for (i, x) in p.lidar_mount.iter().enumerate() {
        finite(v, &format!("perception.lidar_mount[{i}]"), *x);
    }
    finite(v, "perception.hotspot_threshold_c", p.hotspot_threshold_c);
    v.check(
        p.hotspot_critical_c.is_finite() && p.hotspot_critical_c >= p.hotspot_threshold_c,
        "perception.hotspot_critical_c",
        "must be at least perception.hotspot_threshold_c",
    );
    v.check(
        p.low_visibility_level > 0.0 && p.low_visibility_level <= 1.0,
        "perception.low_visibility_level",
        &format!(
            "{} is not a smoke level within (0, 1]",
            p.low_visibility_level
        ),
    );
    v.range("perception.max_radar_age_ms", p.max_radar_age_ms, 1, 60_000);
    v.range(
        "perception.max_thermal_age_ms",
        p.max_thermal_age_ms,
        1,
        60_000,
    );
    let s = &p.virtual_scan;
    v.check(
        s.z_max_m.is_finite() && s.z_min_m.is_finite() && s.z_max_m > s.z_min_m,
        "perception.virtual_scan.z_max_m",
        "must be above perception.virtual_scan.z_min_m",
    );
    v.range("perception.virtual_scan.bins", s.bins as u64, 1, 36_000);
    v.non_negative(
        "perception.virtual_scan.min_range_m",
        f64::from(s.min_range_m),
    );
    let f = &p.fusion;
    for (key, x) in [
        ("radar_x_m", f.radar_x_m),
        ("radar_y_m", f.radar_y_m),
        ("radar_yaw_deg", f.radar_yaw_deg),
        ("radar_z_m", f.radar_z_m),
    ] {
        finite(v, &format!("perception.fusion.{key}"), f64::from(x));
    }
    v.non_negative(
        "perception.fusion.type_i_margin_m",
        f64::from(f.type_i_margin_m),
    );
    v.check(
        (0.0..=90.0).contains(&f.radar_vertical_half_width_deg),
        "perception.fusion.radar_vertical_half_width_deg",
        &format!("{} is not within [0, 90]", f.radar_vertical_half_width_deg),
    );
    v.non_negative(
        "perception.fusion.radar_spread_max_m",
        f64::from(f.radar_spread_max_m),
    );
    v.check(
        f.radar_beam_half_width_deg > 0.0 && f.radar_beam_half_width_deg <= 180.0,
        "perception.fusion.radar_beam_half_width_deg",
        &format!("{} is not within (0, 180]", f.radar_beam_half_width_deg),
    );
    let k = &p.camera;
    v.positive("perception.camera.fx", k.fx);
    v.positive("perception.camera.fy", k.fy);
    for (key, x) in [
        ("cx", k.cx),
        ("cy", k.cy),
        ("yaw_deg", k.yaw_deg),
        ("pitch_deg", k.pitch_deg),
    ] {
        finite(v, &format!("perception.camera.{key}"), x);
    }
    for (i, x) in k.position_m.iter().enumerate() {
        finite(v, &format!("perception.camera.position_m[{i}]"), *x);
    }
    v.check(
        k.z_max_m.is_finite() && k.z_min_m.is_finite() && k.z_max_m > k.z_min_m,
        "perception.camera.z_max_m",
        "must be above perception.camera.z_min_m (the segment of Fig. 4)",
    );
    v.non_negative("perception.camera.occlusion_margin_m", k.occlusion_margin_m);
    v.non_negative(
        "perception.camera.point_footprint_deg",
        k.point_footprint_deg,
    );
    let c = &p.cluster;
    v.positive("perception.cluster.tolerance_m", f64::from(c.tolerance_m));
    v.check(
        c.min_points >= 1,
        "perception.cluster.min_points",
        "must be at least 1",
    );
    v.check(
        c.max_points >= c.min_points,
        "perception.cluster.max_points",
        "must be at least perception.cluster.min_points",
    );
    let d = &p.doors;
    finite(v, "perception.doors.threshold_c", f64::from(d.threshold_c));
    v.non_negative("perception.doors.min_area_px", d.min_area_px);
    v.check(
        (0.0..=90.0).contains(&d.angle_tolerance_deg),
        "perception.doors.angle_tolerance_deg",
        &format!("{} is not within 0..=90", d.angle_tolerance_deg),
    );
    v.positive("perception.doors.min_aspect", d.min_aspect);
    v.check(
        d.max_aspect >= d.min_aspect,
        "perception.doors.max_aspect",
        "must be at least perception.doors.min_aspect",
    );
    // A gradient needs two samples at least (deliverable 3.3.2).
    v.non_negative("perception.doors.max_bow_px", d.max_bow_px);
    v.non_negative("perception.doors.max_bow_frac", d.max_bow_frac);
    v.range("perception.doors.samples", d.samples as u64, 2, 4096);
    v.non_negative(
        "perception.doors.noise_tolerance_c",
        f64::from(d.noise_tolerance_c),
    );
    v.non_negative("perception.doors.min_drop_c", f64::from(d.min_drop_c));
    let o = &p.flashover;
    finite(v, "perception.flashover.partial_c", f64::from(o.partial_c));
    v.check(
        o.flashover_c.is_finite() && o.flashover_c >= o.partial_c,
        "perception.flashover.flashover_c",
        "must be at least perception.flashover.partial_c",
    );
    v.positive("perception.flashover.sqme_factor", o.sqme_factor);
    v.non_negative("perception.flashover.sqme_floor_m", o.sqme_floor_m);
    v.non_negative(
        "perception.flashover.box_margin_m",
        f64::from(o.box_margin_m),
    );
    v.range(
        "perception.flashover.baseline_rotations",
        o.baseline_rotations as u64,
        1,
        100_000,
    );
}

#[derive(Default)]
struct Validator {
    problems: Vec<Problem>,
}

impl Validator {
    fn check(&mut self, ok: bool, key: &str, message: &str) {
        if !ok {
            self.problems.push(Problem {
                key: key.into(),
                message: message.into(),
                line: None,
            });
        }
    }

    fn range(&mut self, key: &str, value: u64, min: u64, max: u64) {
        self.check(
            (min..=max).contains(&value),
            key,
            &format!("{value} is out of range {min}..={max}"),
        );
    }

    fn positive(&mut self, key: &str, value: f64) {
        self.check(
            value.is_finite() && value > 0.0,
            key,
            &format!("{value} must be a positive number"),
        );
    }

    fn non_negative(&mut self, key: &str, value: f64) {
        self.check(
            value.is_finite() && value >= 0.0,
            key,
            &format!("{value} must be zero or positive"),
        );
    }
}

/// How often the sensor tasks re-detect `sensor_lost` while a sensor is
/// silent (their report cadence), ms.
const SENSOR_REPORT_MS: u64 = 250;
/// Tasks that sleep beat once a second (`TaskCtx::sleep`).
const SLEEP_BEAT_MS: u64 = 1000;

/// Pairs of keys each valid alone that together mean no data, or no
/// hazard: reported on the key an integrator would change.
fn cross_keys(c: &Config, v: &mut Validator) {
    let clear = c.tracker.clear_after_ms;
    let m = &c.monitors;
    for (on, key, period) in [
        (
            m.internal.enabled,
            "monitors.internal.period_ms",
            m.internal.period_ms,
        ),
        (m.wifi.enabled, "monitors.wifi.period_ms", m.wifi.period_ms),
        (
            m.ambient.enabled,
            "monitors.ambient.period_ms",
            m.ambient.period_ms,
        ),
    ] {
        v.check(
            !on || clear > period,
            "tracker.clear_after_ms",
            &format!(
                "{clear} is not longer than {key} ({period}): its hazards would clear between two samples (and with raise_after > 1 never be raised)"
            ),
        );
    }
    let sensors = c.lidar.enabled || c.radar.enabled || c.thermal.enabled;
    v.check(
        !sensors || clear > SENSOR_REPORT_MS,
        "tracker.clear_after_ms",
        &format!(
            "{clear} is not longer than the sensor tasks' {SENSOR_REPORT_MS} ms report cadence: sensor_lost would flap"
        ),
    );
    v.check(
        c.daemon.stall_timeout_ms > SLEEP_BEAT_MS,
        "daemon.stall_timeout_ms",
        &format!(
            "{} is not longer than the {SLEEP_BEAT_MS} ms heartbeat of idle tasks: every idle task would count as stalled and the watchdog would restart the daemon",
            c.daemon.stall_timeout_ms
        ),
    );
    v.check(
        !c.perception.enabled || c.lidar.enabled,
        "perception.enabled",
        "needs lidar.enabled: perception runs on LiDAR rotations",
    );
}

/// Finds the 1-based line where a dotted key is set, tracking `[table]`
/// and `[[array]]` headers. Array indices (`species[1]`) count the
/// `[[...]]` headers. Good enough for messages; not a TOML parser.
pub fn locate_key(src: &str, key: &str) -> Option<usize> {
    let (table, leaf) = match key.rsplit_once('.') {
        Some((t, l)) => (t.to_string(), l),
        None => (String::new(), key),
    };
    let mut current = String::new();
    let mut array_counts: std::collections::BTreeMap<String, usize> = Default::default();
    for (i, raw) in src.lines().enumerate() {
        let line = raw.trim();
        if let Some(h) = line.strip_prefix("[[").and_then(|l| l.split("]]").next()) {
            let h = h.trim().to_string();
            let n = array_counts.entry(h.clone()).or_insert(0);
            current = format!("{h}[{n}]");
            *n += 1;
            continue;
        }
        if let Some(h) = line.strip_prefix('[').and_then(|l| l.split(']').next()) {
            current = h.trim().to_string();
            if current == table && leaf.is_empty() {
                return Some(i + 1);
            }
            continue;
        }
        if current == table
            && let Some((k, _)) = line.split_once('=')
            && k.trim() == leaf
        {
            return Some(i + 1);
        }
    }
    None
}
