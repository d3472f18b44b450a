//! Hot reload: which keys changed, which of them need a restart, and the
//! config that is actually swapped in.
//!
//! Restart-only keys are those bound to resources created once at start-up
//! (the listening socket, the state directory and its log). A reload never
//! half-applies: the new file is validated whole first; then the running
//! values of restart-only keys are carried over into it, so what runs is
//! always a consistent, validated config.

use std::collections::BTreeMap;

use crate::config::Config;

/// Key prefixes that only take effect at the next restart.
pub const RESTART_ONLY: &[&str] = &[
    "daemon.state_dir",
    "daemon.channel_capacity",
    "feed.bind",
    "feed.max_clients",
    "hazard_log",
    "lidar.source",
    "lidar.bind",
    "lidar.data_port",
    "lidar.position_port",
    "lidar.rcvbuf_bytes",
    "lidar.multicast_group",
    "lidar.multicast_interface",
    "lidar.source_filter",
    "lidar.pcap_path",
    "lidar.record_dir",
    "radar.source",
    "radar.device",
    "sim",
    "thermal.source",
    "thermal.address",
    "radar.baud",
    "radar.max_frame_bytes",
    "slam.initial_pose",
    "slam.cell_m",
    "slam.bucket_m",
    "record.enabled",
    "record.dir",
    "record.max_file_mib",
    "record.max_file_s",
    "record.queue",
    "record.min_free_mib",
    "viz.enabled",
    "viz.bind",
    "viz.queue",
    "viz.client_backlog",
];

/// Whether a dotted key (or a key below it) is restart-only.
pub fn is_restart_only(key: &str) -> bool {
    RESTART_ONLY.iter().any(|p| {
        key == *p
            || key
                .strip_prefix(p)
                .is_some_and(|rest| rest.starts_with('.') || rest.starts_with('['))
    })
}

/// What a reload did.
#[derive(Debug, Clone, PartialEq)]
pub struct ReloadOutcome {
    /// The config to run with from now on.
    pub effective: Config,
    /// Keys whose new value is now in effect.
    pub applied: Vec<String>,
    /// Keys that changed in the file but keep their running value until a
    /// restart.
    pub needs_restart: Vec<String>,
}

/// Computes the effective config when `new` replaces `running`.
pub fn reload(running: &Config, new: &Config) -> ReloadOutcome {
    let old_flat = flatten(running);
    let new_flat = flatten(new);
    let mut keys: Vec<&String> = old_flat.keys().chain(new_flat.keys()).collect();
    keys.sort();
    keys.dedup();
    let mut applied = Vec::new();
    let mut needs_restart = Vec::new();
    for k in keys {
        if old_flat.get(k) != new_flat.get(k) {
            if is_restart_only(k) {
                needs_restart.push(k.clone());
            } else {
                applied.push(k.clone());
            }
        }
    }
    let effective = carry_over_restart_only(running, new);
    ReloadOutcome {
        effective,
        applied,
        needs_restart,
    }
}

/// `new` with the running values of every [`RESTART_ONLY`] key, done in
/// TOML value space so the list above is the single source of truth.
fn carry_over_restart_only(running: &Config, new: &Config) -> Config {
    let (Ok(old_v), Ok(mut new_v)) = (toml::Value::try_from(running), toml::Value::try_from(new))
    else {
        return new.clone();
    };
    for path in RESTART_ONLY {
        let segs: Vec<&str> = path.split('.').collect();
        let Some((leaf, parents)) = segs.split_last() else {
            continue;
        };
        let old_val = lookup(&old_v, parents).and_then(|t| t.get(*leaf)).cloned();
        let mut cur = Some(&mut new_v);
        for s in parents {
            cur = cur.and_then(|c| c.get_mut(*s));
        }
        if let Some(table) = cur.and_then(|c| c.as_table_mut()) {
            match old_val {
                Some(val) => table.insert((*leaf).to_string(), val),
                // Unset while running (an Option key): stays unset.
                None => table.remove(*leaf),
            };
        }
    }
    new_v.try_into().unwrap_or_else(|_| new.clone())
}

fn lookup<'a>(v: &'a toml::Value, path: &[&str]) -> Option<&'a toml::Value> {
    path.iter().try_fold(v, |cur, s| cur.get(*s))
}

/// Flattens a config into `dotted.key -> rendered value`; arrays of
/// tables get `[i]` indices so a changed species threshold is named.
pub fn flatten(cfg: &Config) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    if let Ok(v) = toml::Value::try_from(cfg) {
        walk("", &v, &mut out);
    }
    out
}

fn walk(prefix: &str, v: &toml::Value, out: &mut BTreeMap<String, String>) {
    match v {
        toml::Value::Table(t) => {
            for (k, v) in t {
                let p = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                walk(&p, v, out);
            }
        }
        toml::Value::Array(a) if a.iter().all(|x| x.is_table()) && !a.is_empty() => {
            for (i, v) in a.iter().enumerate() {
                walk(&format!("{prefix}[{i}]"), v, out);
            }
        }
        other => {
            out.insert(prefix.to_string(), other.to_string());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn restart_only_prefixes_match_whole_segments() {
        assert!(is_restart_only("feed.bind"));
        assert!(is_restart_only("hazard_log.max_files"));
        assert!(!is_restart_only("feed.bind_extra"));
        assert!(!is_restart_only("feed.heartbeat_period_ms"));
    }

    #[test]
    fn reload_applies_hot_keys_and_keeps_restart_only_ones() {
        let running = Config::default();
        let mut new = running.clone();
        new.feed.bind = "0.0.0.0:7800".into();
        new.tracker.raise_after = 5;
        new.monitors.gas.species[0].harmful_ppm = Some(35.0);
        let r = reload(&running, &new);
        assert_eq!(r.effective.feed.bind, running.feed.bind);
        assert_eq!(r.effective.tracker.raise_after, 5);
        assert_eq!(r.needs_restart, vec!["feed.bind".to_string()]);
        assert_eq!(
            r.applied,
            vec![
                "monitors.gas.species[0].harmful_ppm".to_string(),
                "tracker.raise_after".to_string()
            ]
        );
        assert!(r.effective.validate().is_empty());
        let none = reload(&running, &running);
        assert!(none.applied.is_empty() && none.needs_restart.is_empty());
    }
}
