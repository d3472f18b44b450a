//! Loading a config file so that it cannot silently mean nothing.
//!
//! In order: the size is bounded before anything is read or parsed (a 10 MB
//! garbage file once took 450 MB to reject); a file with no settings at all
//! (empty, white space, only comments) is an error, not "every default";
//! every unknown key and every value of the wrong type is reported, not
//! just the first one serde stops at, then every validation problem, all in
//! line order; relative paths are resolved against the file's directory
//! (not the working directory, which differs between a shell, systemd and
//! a test), and the files the config needs now — the simulator's scenario,
//! a pcap to replay — must exist.

use std::path::{Path, PathBuf};

use super::validate::locate_key;
use super::{Config, ConfigError, LidarSource, Problem, RadarSource, ThermalSource};

/// The largest config file accepted; the documented default config is
/// about 15 kB.
pub const MAX_CONFIG_BYTES: u64 = 1 << 20;

/// Unknown keys reported at most (each costs a re-parse).
const MAX_KEY_PROBLEMS: usize = 64;

impl Config {
    /// Parses and validates `src`; `path` is only used in messages.
    /// Relative paths stay as written (see [`Config::load`]).
    pub fn from_str_at(src: &str, path: &Path) -> Result<Config, ConfigError> {
        let path = path.to_path_buf();
        if src.len() as u64 > MAX_CONFIG_BYTES {
            return Err(ConfigError::TooLarge {
                path,
                bytes: src.len() as u64,
            });
        }
        let table: toml::Table = src
            .parse()
            .map_err(|e: toml::de::Error| ConfigError::Parse {
                path: path.clone(),
                message: e.to_string(),
            })?;
        if table.is_empty() {
            return Err(ConfigError::Empty { path });
        }
        let (cfg, mut problems) = deserialize_reporting_every_key(src, table);
        if let Some(cfg) = &cfg {
            problems.extend(cfg.validate().into_iter().map(|mut p| {
                p.line = locate(src, &p.key);
                p
            }));
        }
        match cfg {
            Some(cfg) if problems.is_empty() => Ok(cfg),
            _ => {
                problems.sort_by_key(|p| p.line.unwrap_or(usize::MAX));
                Err(ConfigError::Invalid { path, problems })
            }
        }
    }

    /// Reads, parses and validates the file at `path`, resolves relative
    /// paths against its directory and checks that the files it needs
    /// exist.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let io = |error| ConfigError::Io {
            path: path.to_path_buf(),
            error,
        };
        let bytes = std::fs::metadata(path).map_err(io)?.len();
        if bytes > MAX_CONFIG_BYTES {
            return Err(ConfigError::TooLarge {
                path: path.to_path_buf(),
                bytes,
            });
        }
        let src = std::fs::read_to_string(path).map_err(io)?;
        let mut cfg = Config::from_str_at(&src, path)?;
        let dir = path.parent().unwrap_or(Path::new(""));
        let dir = std::path::absolute(if dir.as_os_str().is_empty() {
            Path::new(".")
        } else {
            dir
        })
        .map_err(io)?;
        cfg.resolve_paths(&dir);
        let problems: Vec<Problem> = cfg
            .missing_files()
            .into_iter()
            .map(|mut p| {
                p.line = locate(&src, &p.key);
                p
            })
            .collect();
        if problems.is_empty() {
            Ok(cfg)
        } else {
            Err(ConfigError::Invalid {
                path: path.to_path_buf(),
                problems,
            })
        }
    }

    /// Makes every relative path key absolute, against `dir`.
    pub fn resolve_paths(&mut self, dir: &Path) {
        let fix = |p: &mut PathBuf| {
            if p.is_relative() && !p.as_os_str().is_empty() {
                *p = dir.join(&*p);
            }
        };
        fix(&mut self.daemon.state_dir);
        fix(&mut self.sim.scenario);
        fix(&mut self.radar.device);
        if let Some(p) = &mut self.lidar.pcap_path {
            fix(p);
        }
        if let Some(p) = &mut self.lidar.record_dir {
            fix(p);
        }
        let m = &mut self.monitors;
        fix(&mut m.internal.thermal_dir);
        fix(&mut m.internal.loadavg_path);
        fix(&mut m.internal.meminfo_path);
        fix(&mut m.wifi.path);
        fix(&mut m.ambient.path);
    }

    /// Files an enabled source needs, that are not there.
    fn missing_files(&self) -> Vec<Problem> {
        let mut v = Vec::new();
        let sim = (self.lidar.enabled && self.lidar.source == LidarSource::Sim)
            || (self.radar.enabled && self.radar.source == RadarSource::Sim)
            || (self.thermal.enabled && self.thermal.source == ThermalSource::Sim);
        if sim && !self.sim.scenario.is_file() {
            v.push(problem(
                "sim.scenario",
                format!(
                    "{} is not a file (a sensor's source is \"sim\"; relative paths are from the config file's directory)",
                    self.sim.scenario.display()
                ),
            ));
        }
        if self.lidar.enabled && self.lidar.source == LidarSource::Pcap {
            match &self.lidar.pcap_path {
                None => v.push(problem(
                    "lidar.pcap_path",
                    "must be set when lidar.source is \"pcap\"".into(),
                )),
                Some(p) if !p.is_file() => v.push(problem(
                    "lidar.pcap_path",
                    format!("{} is not a file", p.display()),
                )),
                Some(_) => {}
            }
        }
        v
    }
}

fn problem(key: &str, message: String) -> Problem {
    Problem {
        key: key.into(),
        message,
        line: None,
    }
}

/// The line of `key`: a `key = ...` line, or the `[key]` header of a table.
fn locate(src: &str, key: &str) -> Option<usize> {
    locate_key(src, key).or_else(|| {
        src.lines()
            .position(|l| {
                let l = l.trim();
                l.strip_prefix('[')
                    .map(|h| {
                        h.trim_start_matches('[')
                            .split(']')
                            .next()
                            .unwrap_or("")
                            .trim()
                            == key
                    })
                    .unwrap_or(false)
            })
            .map(|i| i + 1)
    })
}

/// Deserializes, reporting every unknown key rather than the first: each
/// unknown key found is noted, removed from the table, and the rest parsed
/// again. The first error's line comes from the original text; later ones'
/// are looked up by key path. Any other error (a wrong type) is noted and
/// ends the search.
fn deserialize_reporting_every_key(
    src: &str,
    mut table: toml::Table,
) -> (Option<Config>, Vec<Problem>) {
    let mut problems = Vec::new();
    let mut text = src.to_string();
    for round in 0..MAX_KEY_PROBLEMS {
        let e = match toml::from_str::<Config>(&text) {
            Ok(cfg) => return (Some(cfg), problems),
            Err(e) => e,
        };
        let Some(span) = e.span() else {
            problems.push(problem("", e.message().to_string()));
            return (None, problems);
        };
        let key = path_at(&text, span.start);
        let line = match round {
            0 => Some(src[..span.start.min(src.len())].matches('\n').count() + 1),
            _ => locate(src, &key),
        };
        problems.push(Problem {
            key: key.clone(),
            message: e.message().trim().to_string(),
            line,
        });
        if !e.message().starts_with("unknown field") || !remove(&mut table, &key) {
            return (None, problems);
        }
        text = match toml::to_string(&table) {
            Ok(t) => t,
            Err(_) => return (None, problems),
        };
    }
    (None, problems)
}

/// The dotted key path at byte `at` of `text`: the header of an unknown
/// table, or the key of the `key = value` line under its table header.
fn path_at(text: &str, at: usize) -> String {
    let at = at.min(text.len());
    let start = text[..at].rfind('\n').map_or(0, |i| i + 1);
    let line = text[start..].lines().next().unwrap_or("").trim();
    let header = |l: &str| {
        l.strip_prefix('[').map(|h| {
            h.trim_start_matches('[')
                .split(']')
                .next()
                .unwrap_or("")
                .trim()
                .to_string()
        })
    };
    if let Some(h) = header(line) {
        return h;
    }
    let key = line
        .split_once('=')
        .map_or(line, |(k, _)| k)
        .trim()
        .trim_matches('"');
    let table = text[..start]
        .lines()
        .rev()
        .find_map(|l| header(l.trim()))
        .unwrap_or_default();
    match table.is_empty() {
        true => key.to_string(),
        false => format!("{table}.{key}"),
    }
}

/// Removes the dotted `path` from `table`; false when it is not there.
fn remove(table: &mut toml::Table, path: &str) -> bool {
    let mut parts: Vec<&str> = path.split('.').map(str::trim).collect();
    let Some(leaf) = parts.pop() else {
        return false;
    };
    let mut t = table;
    for p in parts {
        match t.get_mut(p) {
            Some(toml::Value::Table(next)) => t = next,
            _ => return false,
        }
    }
    t.remove(leaf).is_some()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_key_path_at_an_offset() {
        let t = "a = 1\n[feed]\nx = 2\n[monitors.wifi]\n\"y\" = 3\n[bogus]\n";
        assert_eq!(path_at(t, 0), "a");
        assert_eq!(path_at(t, t.find("x =").unwrap()), "feed.x");
        assert_eq!(path_at(t, t.find("\"y\"").unwrap() + 1), "monitors.wifi.y");
        assert_eq!(path_at(t, t.find("bogus").unwrap()), "bogus");
    }
}
