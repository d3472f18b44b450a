//! `hazardd eval` on every shipped scenario, over several seeds: fused
//! hotspots precise and complete on floor plans the pipeline was not tuned
//! on, LiDAR-only measurably worse in the fog, and the per-target summary
//! telling a target never in the camera's view from a miss.
//!
//! With the built-in config, every scenario at its full length. A release
//! build (`cargo test --release --test eval_scenarios`, the second half of
//! the README's test command) runs every shipped scenario over three seeds
//! at full resolution; a debug build runs the L-shaped office on one seed
//! with the thermal image at a quarter of its size (same field of view and
//! geometry), which keeps `cargo test` quick.

use std::path::{Path, PathBuf};

use hazardd::config::Config;
use hazardd::offline::eval::{EvalOptions, EvalOut};
use hazardd::sim::scenario::Scenario;

fn scenarios() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir("config/scenarios")
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    v.sort();
    v
}

/// Optimised builds run everything.
fn full() -> bool {
    !cfg!(debug_assertions)
}

fn seeds() -> Vec<u64> {
    if full() { vec![1, 2, 3] } else { vec![1] }
}

fn eval(path: &Path, seed: u64, lidar_only: bool) -> EvalOut {
    let mut s = Scenario::load(path).unwrap();
    let duration_s = s.duration_s;
    if !full() {
        s.sensors.thermal.width /= 4;
        s.sensors.thermal.height /= 4;
    }
    // Perception scored on its own: placed with the simulator's pose (the
    // SLAM is scored in `the_slam_in_the_foggy_workshop`).
    let o = EvalOptions {
        lidar_only,
        explain: true,
        pose_truth: true,
        ..EvalOptions::new(seed, duration_s)
    };
    hazardd::offline::eval::eval(&s, &Config::default(), &o).unwrap()
}

/// The SLAM issue's scene: the foggy workshop, two circles (72 s), with
/// the simulator's noisy odometry; fused against LiDAR-only, and the
/// hotspots scored with the SLAM's pose against the truth's.
#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "release only: cargo test --release --test eval_scenarios"
)]
fn the_slam_in_the_foggy_workshop() {
    let s = Scenario::load(Path::new("config/scenarios/foggy-workshop.toml")).unwrap();
    let run = |lidar_only: bool, pose_truth: bool| {
        let o = EvalOptions {
            lidar_only,
            pose_truth,
            ..EvalOptions::new(1, 72.0)
        };
        hazardd::offline::eval::eval(&s, &Config::default(), &o).unwrap()
    };
    let fused = run(false, false);
    let lidar = run(true, false);
    let truth = run(false, true);
    let (f, l) = (fused.slam.clone().unwrap(), lidar.slam.clone().unwrap());
    eprintln!(
        "workshop, 72 s: ATE fused {:.3} m (max {:.3}), LiDAR-only {:.3} m; hotspots with the SLAM pose P {:.3} R {:.3}, with the truth P {:.3} R {:.3}",
        f.ate_rmse_m,
        f.ate_max_m,
        l.ate_rmse_m,
        fused.hotspots.precision,
        fused.hotspots.recall,
        truth.hotspots.precision,
        truth.hotspots.recall
    );
    assert!(truth.slam.is_none());
    assert!(f.ate_rmse_m < 0.05, "{f:?}");
    assert!(
        l.ate_rmse_m > 5.0 * f.ate_rmse_m,
        "LiDAR-only must be worse in the fog: {l:?}"
    );
    assert!(
        (fused.hotspots.precision - truth.hotspots.precision).abs() <= 0.02,
        "{:?}",
        fused.hotspots
    );
    assert!(
        (fused.hotspots.recall - truth.hotspots.recall).abs() <= 0.02,
        "{:?}",
        fused.hotspots
    );
}

/// The SLAM on every shipped floor plan (seed 1), fog included: it stays
/// on the map, and the hotspots placed with its pose stay precise and
/// complete.
#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "release only: cargo test --release --test eval_scenarios"
)]
fn the_slam_holds_on_every_scenario() {
    for path in scenarios() {
        let mut s = Scenario::load(&path).unwrap();
        s.sensors.thermal.width /= 2;
        s.sensors.thermal.height /= 2;
        let o = EvalOptions::new(1, s.duration_s);
        let e = hazardd::offline::eval::eval(&s, &Config::default(), &o).unwrap();
        let slam = e.slam.clone().expect("the SLAM ran");
        let h = &e.hotspots;
        eprintln!(
            "{}: ATE {:.3} m (max {:.3}), {} loop closures; hotspots with the SLAM pose P {:.3} R {:.2}",
            e.scenario, slam.ate_rmse_m, slam.ate_max_m, slam.loop_closures, h.precision, h.recall
        );
        assert!(slam.ate_rmse_m < 0.3, "{}: {slam:?}", e.scenario);
        assert!(
            h.precision >= 0.95 && h.recall >= 0.95,
            "{}: {h:?}",
            e.scenario
        );
    }
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "release only: cargo test --release --test eval_scenarios"
)]
fn fused_precision_and_recall_on_every_scenario_and_seed() {
    let mut paths = scenarios();
    assert!(paths.len() >= 7, "the shipped scenarios: {paths:?}");
    if !full() {
        paths.retain(|p| p.ends_with("l-office.toml"));
        eprintln!("debug build: l-office only (cargo test --release runs all)");
    }
    let mut worst = (1.0f64, 1.0f64);
    for path in &paths {
        for seed in seeds() {
            let e = eval(path, seed, false);
            let h = &e.hotspots;
            eprintln!(
                "{} seed {seed}: precision {:.3} recall {:.2} ({} detections, {} false {:?})",
                e.scenario,
                h.precision,
                h.recall,
                h.detections,
                h.false_positives,
                h.false_by_cause
            );
            assert!(h.detections > 0, "{}: no hotspot at all", e.scenario);
            assert!(
                h.precision >= 0.95 && h.recall >= 0.95,
                "{} seed {seed}: {h:?}\n{:#?}",
                e.scenario,
                e.false_hotspots
            );
            worst = (worst.0.min(h.precision), worst.1.min(h.recall));
        }
    }
    eprintln!(
        "worst precision {:.3}, worst recall {:.2}",
        worst.0, worst.1
    );
}

/// The paper's Fig. 9b on floor plans of our own: without the radar, fog
/// echoes in front of hot targets become hotspots.
#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "release only: cargo test --release --test eval_scenarios"
)]
fn lidar_only_is_worse_in_the_fog() {
    let names: &[&str] = if full() {
        &["l-office", "corridor-doorways", "kitchen-corners"]
    } else {
        &["l-office"]
    };
    for name in names {
        let path = PathBuf::from(format!("config/scenarios/{name}.toml"));
        let fused = eval(&path, 3, false);
        let lidar = eval(&path, 3, true);
        eprintln!(
            "{name}: fused {:.3} vs LiDAR-only {:.3}",
            fused.hotspots.precision, lidar.hotspots.precision
        );
        assert!(
            lidar.hotspots.precision + 0.2 < fused.hotspots.precision,
            "{name}: fused {:?} vs LiDAR-only {:?}",
            fused.hotspots,
            lidar.hotspots
        );
        assert!(
            lidar
                .hotspots
                .false_by_cause
                .keys()
                .any(|c| { serde_json::to_value(c).unwrap() == serde_json::json!("aerosol") }),
            "the LiDAR-only false hotspots are fog echoes: {:?}",
            lidar.hotspots.false_by_cause
        );
    }
}

/// A target the camera never faces is reported as never in view and does
/// not count as a miss; one it faces is found.
#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "release only: cargo test --release --test eval_scenarios"
)]
fn a_target_never_in_view_is_not_a_miss() {
    let path = PathBuf::from("config/scenarios/kitchen-corners.toml");
    let e = eval(&path, 1, false);
    let t = |name: &str| {
        e.hotspots
            .targets
            .iter()
            .find(|t| t.name == name)
            .unwrap_or_else(|| panic!("{name} in {:?}", e.hotspots.targets))
            .clone()
    };
    // The counter hides the stove from the circle.
    let stove = t("stove");
    assert!(!stove.ever_in_view && !stove.found, "{stove:?}");
    let fryer = t("fryer");
    assert!(fryer.ever_in_view && fryer.found, "{fryer:?}");
    assert_eq!(e.hotspots.recall, 1.0, "{:?}", e.hotspots.targets);
}
