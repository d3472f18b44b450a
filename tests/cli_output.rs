//! What the command line does with its output: a reader that goes away
//! (`| head`) ends a command quietly with success; logs carry no colour
//! codes unless stderr is a terminal; `decode --out` alone writes PCD.

#[path = "support/output.rs"]
mod output;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

/// Runs `cmd`, reads one line of its stdout, then closes the pipe.
fn head_1(cmd: &mut Command) -> (std::process::ExitStatus, String) {
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    assert!(!line.is_empty(), "no output at all");
    let out = child.wait_with_output().unwrap();
    (
        out.status,
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn radar_dump_into_a_closed_pipe_ends_quietly_with_success() {
    let dir = tempfile::tempdir().unwrap();
    let s = hazardd::sim::scenario::Scenario::load(std::path::Path::new(
        "config/scenarios/foggy-workshop.toml",
    ))
    .unwrap();
    // 4 s of sweeps: far more JSON lines than a pipe holds.
    hazardd::sim::run(&s, 1, 4.0, dir.path()).unwrap();
    let (status, stderr) = head_1(
        Command::new(env!("CARGO_BIN_EXE_hazardd"))
            .arg("radar-dump")
            .arg(dir.path().join("radar.bin")),
    );
    assert!(status.success(), "{status}: {stderr}");
    assert!(!stderr.contains("Broken pipe"), "{stderr}");
}

#[test]
fn logs_have_no_colour_codes_on_a_pipe() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("bad.toml");
    std::fs::write(&cfg, "[feed]\nmax_clients = 0\n").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_hazardd"))
        .args(["run", "--config"])
        .arg(&cfg)
        .env_remove("NO_COLOR")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("feed.max_clients"), "{err}");
    assert!(!err.contains('\u{1b}'), "escape codes on a pipe: {err:?}");
}

#[test]
fn decode_with_out_and_no_format_writes_pcd() {
    let dir = tempfile::tempdir().unwrap();
    let s = hazardd::sim::scenario::Scenario::load(std::path::Path::new(
        "config/scenarios/foggy-workshop.toml",
    ))
    .unwrap();
    hazardd::sim::run(&s, 1, 0.3, &dir.path().join("sim")).unwrap();
    let out_dir = dir.path().join("out");
    let out = Command::new(env!("CARGO_BIN_EXE_hazardd"))
        .arg("decode")
        .arg(dir.path().join("sim/lidar.pcap"))
        .arg("--out")
        .arg(&out_dir)
        .output()
        .unwrap();
    let v = output::json(&out);
    let files = v["files"].as_array().unwrap();
    assert!(!files.is_empty(), "{v}");
    assert!(
        files.iter().all(|f| f.as_str().unwrap().ends_with(".pcd")),
        "{v}"
    );
    assert_eq!(std::fs::read_dir(&out_dir).unwrap().count(), files.len());
}

/// A wrong address names the address, the form HOST:PORT, and asks
/// whether hazardd is running.
#[test]
fn a_wrong_feed_address_says_what_is_wrong() {
    // A port nothing listens on: bind one, then free it.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let addr = format!("127.0.0.1:{port}");
    for (arg, want) in [
        (addr.as_str(), vec![addr.as_str(), "is hazardd running"]),
        ("localhost", vec!["\"localhost\"", "HOST:PORT"]),
        ("127.0.0.1:http", vec!["HOST:PORT"]),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_hazardctl"))
            .args(["--addr", arg, "active"])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{arg}: {err}");
        for w in want {
            assert!(err.contains(w), "{arg}: {err:?} lacks {w:?}");
        }
    }
}

/// `hazardd sim` shows a bar per stage on a terminal and nothing on a
/// pipe (its stdout is the JSON summary either way).
#[test]
fn sim_shows_progress_on_a_terminal_only() {
    let dir = tempfile::tempdir().unwrap();
    let sim = |out: &str| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_hazardd"));
        c.args([
            "sim",
            "config/scenarios/foggy-workshop.toml",
            "--duration-s",
            "1.0",
            "--out",
        ])
        .arg(dir.path().join(out));
        c
    };
    let piped = sim("piped").output().unwrap();
    assert!(piped.status.success());
    let err = String::from_utf8_lossy(&piped.stderr);
    assert!(!err.contains("lidar") && !err.contains('%'), "{err:?}");
    let summary: serde_json::Value = serde_json::from_slice(&piped.stdout).unwrap();
    assert!(summary["lidar_packets"].as_u64() > Some(0), "{summary}");
    // util-linux `script` gives the command a pseudo-terminal.
    let cmd = format!("{:?}", sim("tty")).replace('"', "");
    let tty = Command::new("script")
        .args(["-qec", &cmd, "/dev/null"])
        .output();
    let Ok(tty) = tty else {
        eprintln!("SKIPPED: no `script` (util-linux) for a pseudo-terminal");
        return;
    };
    assert!(tty.status.success(), "{tty:?}");
    let shown = String::from_utf8_lossy(&tty.stdout);
    assert!(shown.contains("lidar") && shown.contains('%'), "{shown:?}");
}

#[test]
fn sim_progress_reaches_every_packet_and_frame() {
    use std::sync::Mutex;
    let dir = tempfile::tempdir().unwrap();
    let s = hazardd::sim::scenario::Scenario::load(std::path::Path::new(
        "config/scenarios/foggy-workshop.toml",
    ))
    .unwrap();
    let last = Mutex::new(std::collections::BTreeMap::new());
    let r = hazardd::sim::run_with_progress(&s, 1, 0.5, dir.path(), &|stage, done, all| {
        assert!(done <= all);
        last.lock().unwrap().insert(stage.to_string(), (done, all));
    })
    .unwrap();
    let last = last.into_inner().unwrap();
    assert_eq!(last["lidar"], (r.lidar_packets, r.lidar_packets));
    assert_eq!(last["thermal"], (r.thermal_frames, r.thermal_frames));
}
