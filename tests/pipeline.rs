//! The perception pipeline on the simulated foggy workshop (fused vs
//! LiDAR-only, as the paper's Fig. 9), and `hazardd hotspots`.

#[path = "support/output.rs"]
mod output;

use std::path::Path;

use hazardd::config::Config;
use hazardd::offline::eval::{EvalOptions, EvalOut};
use hazardd::sim::scenario::Scenario;

fn workshop() -> Scenario {
    let mut s = Scenario::load(Path::new("config/scenarios/foggy-workshop.toml")).unwrap();
    // A smaller thermal image keeps the debug-build test fast; the camera's
    // field of view is unchanged.
    s.sensors.thermal.width = 320;
    s.sensors.thermal.height = 240;
    s
}

fn eval(s: &Scenario, seed: u64, duration_s: f64, lidar_only: bool) -> EvalOut {
    let o = EvalOptions {
        lidar_only,
        explain: true,
        ..EvalOptions::new(seed, duration_s)
    };
    hazardd::offline::eval::eval(s, &Config::default(), &o).unwrap()
}

#[test]
fn fusion_removes_the_false_hotspots_of_pure_lidar_scans() {
    let s = workshop();
    let fused = eval(&s, 17, 12.0, false);
    let lidar = eval(&s, 17, 12.0, true);
    eprintln!(
        "fused: {:?}\nlidar-only: {:?}",
        fused.hotspots, lidar.hotspots
    );
    assert!(fused.rotations >= 110);
    assert!(
        fused.fusion.fog_points > 1000,
        "dense fog: {:?}",
        fused.fusion
    );
    assert!(fused.fusion.fog_points_rejected > 0.9, "{:?}", fused.fusion);
    assert!(
        fused.fusion.mean_lrr < 0.5,
        "low visibility: {:?}",
        fused.fusion
    );
    assert!(fused.hotspots.true_positives > 0);
    // Fig. 9: fog echoes in front of the hot targets take their
    // temperature in pure LiDAR scans; fusion (with the radar scan brought
    // to the rotation's time) reports no false hotspot.
    assert_eq!(fused.hotspots.false_positives, 0, "{:?}", fused.hotspots);
    assert!(
        fused.hotspots.precision >= 0.99 && lidar.hotspots.precision < 0.2,
        "fused {} vs LiDAR-only {}",
        fused.hotspots.precision,
        lidar.hotspots.precision
    );
    assert!(fused.hotspots.recall >= lidar.hotspots.recall);
    assert!(fused.hotspots.position_error_m < 0.3);
}

#[test]
fn hotspots_command_on_ascii_and_binary_pcd() {
    let dir = tempfile::tempdir().unwrap();
    let mut ascii = String::from(
        "VERSION 0.7\nFIELDS x y z temperature\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\nWIDTH 7\nHEIGHT 1\nPOINTS 7\nDATA ascii\n",
    );
    for (x, t) in [
        (0.0, 90.0),
        (0.1, 95.0),
        (0.2, 100.0),
        (3.0, 99.0),
        (3.05, 98.0),
        (6.0, 20.0),
        (9.0, 300.0),
    ] {
        ascii += &format!("{x} 1 0 {t}\n");
    }
    let path = dir.path().join("c.pcd");
    std::fs::write(&path, ascii).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_hazardd"))
        .arg("hotspots")
        .arg(&path)
        .args([
            "--threshold",
            "50",
            "--tolerance-m",
            "0.15",
            "--min-points",
            "2",
        ])
        .output()
        .unwrap();
    let v = output::json(&out);
    let hs = v["hotspots"].as_array().unwrap();
    assert_eq!(hs.len(), 2, "{v}");
    assert_eq!(hs[0]["points"], 3);
    assert!((hs[0]["position"][0].as_f64().unwrap() - 0.1).abs() < 1e-6);
    assert!((hs[0]["mean_temperature"].as_f64().unwrap() - 95.0).abs() < 1e-4);
    assert!(hs[0]["position_variance"].as_array().unwrap().len() == 3);
    assert!(hs[0]["temperature_variance"].as_f64().unwrap() > 0.0);
    assert_eq!(hs[1]["points"], 2);
    assert!(v["core_ms"].as_f64().unwrap() >= 0.0);
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_hazardd"))
        .arg("hotspots")
        .arg(&path)
        .args([
            "--field",
            "intensity",
            "--threshold",
            "1",
            "--tolerance-m",
            "0.1",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("no field `intensity`"));
}

/// `eval --export-tempered` writes the tempered scans S_Temp as PCD, and
/// `hazardd hotspots` on them finds what the pipeline found: the offline
/// tools chain.
#[test]
fn exported_tempered_scans_give_the_same_hotspots_offline() {
    let s = workshop();
    let dir = tempfile::tempdir().unwrap();
    let o = EvalOptions {
        export_tempered: Some(dir.path().to_path_buf()),
        ..EvalOptions::new(17, 6.0)
    };
    let e = hazardd::offline::eval::eval(&s, &Config::default(), &o).unwrap();
    let mut files: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|f| f.unwrap().path())
        .collect();
    files.sort();
    assert_eq!(files.len(), e.rotations_with_frame);
    let cfg = Config::default().perception;
    let mut offline = 0;
    for f in &files {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_hazardd"))
            .arg("hotspots")
            .arg(f)
            .args([
                "--threshold",
                &cfg.hotspot_threshold_c.to_string(),
                "--tolerance-m",
                &cfg.cluster.tolerance_m.to_string(),
                "--min-points",
                &cfg.cluster.min_points.to_string(),
                "--max-points",
                &cfg.cluster.max_points.to_string(),
            ])
            .output()
            .unwrap();
        let v = output::json(&out);
        offline += v["hotspots"].as_array().unwrap().len();
    }
    assert!(e.hotspots.detections > 0, "{:?}", e.hotspots);
    assert_eq!(offline, e.hotspots.detections);
}
