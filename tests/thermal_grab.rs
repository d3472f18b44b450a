//! `hazardd thermal-grab` against Aravis's fake GigE Vision camera.

#[path = "support/output.rs"]
mod output;
#[path = "support/real_data.rs"]
mod support;

use std::process::{Command, Stdio};
use std::time::Duration;

#[test]
fn thermal_grab_saves_pgm_frames_and_prints_the_summary() {
    if !support::tool("arv-fake-gv-camera-0.8") {
        return;
    }
    let mut fake = Command::new("arv-fake-gv-camera-0.8")
        .args(["-i", "127.0.0.1"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_hazardd"))
        .args([
            "thermal-grab",
            "--camera",
            "gige:127.0.0.1",
            "--frames",
            "5",
            "--out",
        ])
        .arg(dir.path())
        .output()
        .unwrap();
    let _ = fake.kill();
    let _ = fake.wait();
    let v = output::json(&out);
    for k in [
        "frames",
        "incomplete_frames",
        "resends",
        "min_c",
        "max_c",
        "mean_c",
    ] {
        assert!(v.get(k).is_some(), "missing {k}: {v}");
    }
    assert_eq!(v["frames"], 5);
    let saved = v["files"].as_array().unwrap();
    assert_eq!(
        saved.len() as u64,
        5 - v["incomplete_frames"].as_u64().unwrap()
    );
    // The summary's statistics are those of the last saved frame.
    let f = thermal::ThermalFrame::read(std::path::Path::new(
        saved.last().unwrap().as_str().unwrap(),
    ))
    .unwrap();
    assert_eq!((f.width, f.height), (640, 480));
    let (lo, hi, mean) = f.stats_c().unwrap();
    for (k, x) in [("min_c", lo), ("max_c", hi), ("mean_c", mean)] {
        assert!(
            (v[k].as_f64().unwrap() - x as f64).abs() < 0.01,
            "{k}: {} vs {x}",
            v[k]
        );
    }
    // Bad camera spec: a clear error.
    let out = Command::new(env!("CARGO_BIN_EXE_hazardd"))
        .args(["thermal-grab", "--camera", "usb:whatever", "--out"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("gige:ADDR"));
}
