//! Config: the shipped files parse, the documented default is complete and
//! exact, and a table of invalid cases gives the message each must produce.

mod common;
#[path = "support/output.rs"]
mod output;

use std::path::Path;

use hazardd::config::{Config, ConfigError, DEFAULT_TOML, DEMO_TOML, MAX_CONFIG_BYTES, locate_key};

#[test]
fn documented_default_is_exactly_the_built_in_default() {
    let parsed = Config::from_str_at(DEFAULT_TOML, Path::new("default.toml")).unwrap();
    let mut expected = Config::default();
    // Option keys are documented as comments (TOML has no null).
    expected.feed.auth_token = None;
    assert_eq!(parsed, expected);
    // Every key of the default appears in the document (nothing undocumented).
    let flat = toml::Value::try_from(Config::default()).unwrap();
    fn keys(prefix: &str, v: &toml::Value, out: &mut Vec<String>) {
        if let toml::Value::Table(t) = v {
            for (k, v) in t {
                keys(&format!("{prefix}{k}."), v, out);
                out.push(format!("{prefix}{k}"));
            }
        }
    }
    let mut all = vec![];
    keys("", &flat, &mut all);
    for k in all {
        let leaf = k.rsplit('.').next().unwrap();
        assert!(
            DEFAULT_TOML.contains(leaf),
            "{k} is not documented in config/default.toml"
        );
    }
    assert!(DEFAULT_TOML.contains("auth_token"));
}

#[test]
fn shipped_configs_parse_and_validate() {
    for (name, src) in [
        ("config/demo.toml", DEMO_TOML.to_string()),
        (
            "config/hazardd.toml",
            std::fs::read_to_string("config/hazardd.toml").unwrap(),
        ),
    ] {
        let c =
            Config::from_str_at(&src, Path::new(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(c.validate().is_empty());
    }
    let robot = Config::load(Path::new("config/hazardd.toml")).unwrap();
    assert_ne!(
        robot.feed.bind, "127.0.0.1:7700",
        "the robot config names the operator network"
    );
    assert!(
        robot.feed.auth_token.is_some(),
        "the robot config requires a token"
    );
}

/// (config text, expected fragments of the error, expected line)
const INVALID: &[(&str, &[&str], Option<usize>)] = &[
    (
        "[feed]\nmax_clients = 0\n",
        &["feed.max_clients", "0 is out of range 1..=4096"],
        Some(2),
    ),
    (
        "[feed]\nbind = \"localhost\"\n",
        &["feed.bind", "not an IP:port"],
        Some(2),
    ),
    (
        "[feed]\nmax_clints = 3\n",
        &[
            "line 2: feed.max_clints",
            "unknown field `max_clints`",
            "max_clients",
        ],
        Some(2),
    ),
    (
        "[daemon]\nstall_timeout_ms = \"soon\"\n",
        &[
            "line 2: daemon.stall_timeout_ms",
            "invalid type: string \"soon\"",
            "expected u64",
        ],
        Some(2),
    ),
    ("[robot\nname = 1\n", &["TOML parse error at line 1"], None),
    (
        "[monitors.internal]\ncpu_warning_c = 90.0\ncpu_critical_c = 80.0\n",
        &[
            "monitors.internal.cpu_critical_c",
            "must be at least monitors.internal.cpu_warning_c",
        ],
        Some(3),
    ),
    (
        "[monitors.wifi]\nwarning_dbm = -90.0\ncritical_dbm = -80.0\n",
        &["monitors.wifi.critical_dbm", "lower signal is worse"],
        Some(3),
    ),
    (
        "[[monitors.gas.species]]\nname = \"CO\"\n[[monitors.gas.species]]\nname = \"CO\"\nharmful_ppm = -1.0\n",
        &[
            "monitors.gas.species[1].name",
            "listed twice",
            "monitors.gas.species[1].harmful_ppm",
            "positive",
        ],
        Some(4),
    ),
    (
        "[feed]\nauth_token = \"short\"\n",
        &["feed.auth_token", "at least 8 characters"],
        Some(2),
    ),
    (
        "[daemon]\nrestart_backoff_min_ms = 500\nrestart_backoff_max_ms = 100\n",
        &["daemon.restart_backoff_max_ms"],
        Some(3),
    ),
    (
        "[unknown_table]\nx = 1\n",
        &["line 1: unknown_table", "unknown field `unknown_table`"],
        Some(1),
    ),
    // Keys that are each valid but together mean no data or no hazard.
    (
        "[tracker]\nclear_after_ms = 500\n[monitors.wifi]\nperiod_ms = 1000\n",
        &[
            "tracker.clear_after_ms",
            "not longer than monitors.wifi.period_ms (1000)",
        ],
        Some(2),
    ),
    (
        "[thermal]\naddress = \"127.0.0.1\"\n",
        &["thermal.address", "`127.0.0.1` is not an IP:port address"],
        Some(2),
    ),
    (
        "[daemon]\nstall_timeout_ms = 800\n",
        &["daemon.stall_timeout_ms", "heartbeat of idle tasks"],
        Some(2),
    ),
    (
        "[perception]\nenabled = true\n",
        &["perception.enabled", "needs lidar.enabled"],
        Some(2),
    ),
    (
        "[lidar]\nenabled = true\n[tracker]\nclear_after_ms = 200\n[monitors.internal]\nperiod_ms = 100\n[monitors.wifi]\nperiod_ms = 100\n",
        &["tracker.clear_after_ms", "sensor_lost would flap"],
        Some(4),
    ),
    // Sensor and pipeline values of the right type that would mean no
    // data at all, or an empty band.
    (
        "[lidar]\nmin_range_m = 0.3\nmax_range_m = -100.0\n",
        &["lidar.max_range_m", "must be above lidar.min_range_m"],
        Some(3),
    ),
    (
        "[lidar]\nrpm = 0.0\n",
        &["lidar.rpm", "0 is not within the VLP-16's 300..=1200"],
        Some(2),
    ),
    (
        "[radar]\nbaud = 0\n",
        &["radar.baud", "0 is out of range 1200..=12000000"],
        Some(2),
    ),
    (
        "[thermal]\nwidth = 0\n",
        &["thermal.width", "0 is out of range 1..=8192"],
        Some(2),
    ),
    (
        "[perception.virtual_scan]\nz_min_m = 0.5\nz_max_m = 0.5\nbins = 0\n",
        &[
            "perception.virtual_scan.z_max_m",
            "must be above perception.virtual_scan.z_min_m",
            "perception.virtual_scan.bins",
            "0 is out of range 1..=36000",
        ],
        Some(3),
    ),
    (
        "[perception.cluster]\ntolerance_m = 0.0\nmin_points = 5\nmax_points = 2\n",
        &[
            "perception.cluster.tolerance_m",
            "must be a positive number",
            "perception.cluster.max_points",
            "must be at least perception.cluster.min_points",
        ],
        Some(2),
    ),
    (
        "[perception.camera]\nfx = -772.55\n",
        &["perception.camera.fx", "must be a positive number"],
        Some(2),
    ),
    (
        "[perception.flashover]\nflashover_c = 80.0\npartial_c = 100.0\n",
        &[
            "perception.flashover.flashover_c",
            "must be at least perception.flashover.partial_c",
        ],
        Some(2),
    ),
    (
        "[perception]\nlow_visibility_level = 0.0\n",
        &["perception.low_visibility_level", "within (0, 1]"],
        Some(2),
    ),
    (
        "[perception.doors]\nsamples = 1\n",
        &["perception.doors.samples", "1 is out of range 2..=4096"],
        Some(2),
    ),
];

#[test]
fn invalid_configs_name_the_key_and_the_line() {
    for (src, fragments, line) in INVALID {
        let err = Config::from_str_at(src, Path::new("case.toml")).expect_err(src);
        let text = err.to_string();
        for f in *fragments {
            assert!(text.contains(f), "case {src:?}: {f:?} not in:\n{text}");
        }
        if let ConfigError::Invalid { problems, .. } = &err {
            assert_eq!(problems[0].line, *line, "case {src:?}: {text}");
        } else {
            assert!(
                line.is_none(),
                "case {src:?} should be a validation error: {text}"
            );
        }
    }
}

#[test]
fn valid_partial_configs_fill_in_defaults() {
    let c = Config::from_str_at("[tracker]\nraise_after = 4\n", Path::new("x")).unwrap();
    assert_eq!(c.tracker.raise_after, 4);
    assert_eq!(
        c.tracker.clear_after_ms,
        Config::default().tracker.clear_after_ms
    );
}

#[test]
fn a_file_with_no_settings_is_an_error_not_every_default() {
    for src in ["", "  \n\t\n", "# only a comment\n\n# another\n"] {
        let e = Config::from_str_at(src, Path::new("x.toml")).unwrap_err();
        assert!(matches!(e, ConfigError::Empty { .. }), "{src:?}: {e}");
        assert!(e.to_string().contains("holds no settings"), "{e}");
    }
}

#[test]
fn every_problem_is_reported_in_line_order() {
    let src = "[feed]\nmax_clints = 3\n[tracker]\nraise_after = 0\n[lidar]\nrmp = 600.0\n[bogus]\nx = 1\n";
    let Err(ConfigError::Invalid { problems, .. }) = Config::from_str_at(src, Path::new("x"))
    else {
        panic!("invalid")
    };
    let got: Vec<(Option<usize>, &str)> =
        problems.iter().map(|p| (p.line, p.key.as_str())).collect();
    assert_eq!(
        got,
        vec![
            (Some(2), "feed.max_clints"),
            (Some(4), "tracker.raise_after"),
            (Some(6), "lidar.rmp"),
            (Some(7), "bogus"),
        ]
    );
}

#[test]
fn files_over_the_size_limit_are_refused_before_parsing() {
    let big = "# padding\n".repeat(MAX_CONFIG_BYTES as usize / 10 + 1);
    let e = Config::from_str_at(&big, Path::new("big.toml")).unwrap_err();
    assert!(matches!(e, ConfigError::TooLarge { .. }), "{e}");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("big.toml");
    // 10 MB of garbage: refused from its size, without reading it.
    let f = std::fs::File::create(&path).unwrap();
    f.set_len(10 << 20).unwrap();
    let e = Config::load(&path).unwrap_err();
    assert!(e.to_string().contains("over the 1048576 byte limit"), "{e}");
}

#[test]
fn relative_paths_are_from_the_config_files_directory() {
    let dir = tempfile::tempdir().unwrap();
    let etc = dir.path().join("etc");
    std::fs::create_dir_all(&etc).unwrap();
    let cfg = etc.join("hazardd.toml");
    std::fs::write(
        &cfg,
        "[lidar]\nenabled = true\nsource = \"sim\"\n[sim]\nscenario = \"scen.toml\"\n",
    )
    .unwrap();
    // The scenario is missing: named with its key and line, resolved.
    let e = Config::load(&cfg).unwrap_err().to_string();
    assert!(e.contains("line 5: sim.scenario"), "{e}");
    assert!(
        e.contains(&etc.join("scen.toml").display().to_string()),
        "{e}"
    );
    // Beside the config it is found, whatever the working directory.
    std::fs::copy(
        "config/scenarios/foggy-workshop.toml",
        etc.join("scen.toml"),
    )
    .unwrap();
    let c = Config::load(&cfg).unwrap();
    assert_eq!(c.sim.scenario, etc.join("scen.toml"));
    assert!(c.daemon.state_dir.is_absolute());
    // The shipped demo, copied elsewhere with its scenarios, still works.
    let copy = dir.path().join("copy");
    std::fs::create_dir_all(copy.join("scenarios")).unwrap();
    std::fs::copy("config/demo.toml", copy.join("demo.toml")).unwrap();
    std::fs::copy(
        "config/scenarios/fire-demo.toml",
        copy.join("scenarios/fire-demo.toml"),
    )
    .unwrap();
    Config::load(&copy.join("demo.toml")).unwrap();
    // A pcap source needs its file.
    std::fs::write(&cfg, "[lidar]\nenabled = true\nsource = \"pcap\"\n").unwrap();
    let e = Config::load(&cfg).unwrap_err().to_string();
    assert!(e.contains("lidar.pcap_path: must be set"), "{e}");
}

#[test]
fn locate_key_follows_tables_and_arrays() {
    let src = "[a]\nx = 1\n[b.c]\n y = 2\n[[s]]\nn = 1\n[[s]]\nn = 2\n";
    assert_eq!(locate_key(src, "a.x"), Some(2));
    assert_eq!(locate_key(src, "b.c.y"), Some(4));
    assert_eq!(locate_key(src, "s[1].n"), Some(8));
    assert_eq!(locate_key(src, "a.z"), None);
}

#[test]
fn check_config_and_default_config_commands() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        "[feed]\nmax_clients = 0\n[tracker]\nraise_after = 0\n",
    )
    .unwrap();
    let out = std::process::Command::new(common::bin("hazardd"))
        .arg("check-config")
        .arg(&bad)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("2 problem(s)"), "{text}");
    assert!(text.contains("line 2: feed.max_clients"), "{text}");
    assert!(text.contains("line 4: tracker.raise_after"), "{text}");
    let out = std::process::Command::new(common::bin("hazardd"))
        .args(["check-config", "config/hazardd.toml"])
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    let out = std::process::Command::new(common::bin("hazardd"))
        .arg("default-config")
        .output()
        .unwrap();
    let printed = output::stdout(&out);
    assert_eq!(printed, DEFAULT_TOML);
    let missing = std::process::Command::new(common::bin("hazardd"))
        .args(["check-config", "/nonexistent/hazardd.toml"])
        .output()
        .unwrap();
    assert_eq!(missing.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&missing.stdout).contains("cannot read"));
}
