//! Flashover indicators (deliverable 3.3.1–3.3.2): door rectangles and the
//! vertical gradient, on simulated frames and on the real FLIR frames.

#[path = "support/output.rs"]
mod output;
#[path = "support/real_data.rs"]
mod support;

use std::path::Path;

use hazardd::pipeline::doors::{DoorConfig, detect};
use hazardd::sim::scenario::Scenario;

#[test]
fn the_simulated_hot_door_is_a_rectangle_with_a_gradient_where_the_ground_truth_says() {
    let s = Scenario::load(Path::new("config/scenarios/pre-flashover.toml")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    hazardd::sim::run(&s, 4, 0.4, dir.path()).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_hazardd"))
        .arg("doors")
        .arg(dir.path().join("thermal/frame_00000.pgm"))
        .output()
        .unwrap();
    let v = output::json(&out);
    let rects = v["rectangles"].as_array().unwrap();
    assert_eq!(rects.len(), 1, "the door, not the round radiator: {v}");
    assert_eq!(rects[0]["gradient"], true);
    assert_eq!(rects[0]["profile_c"].as_array().unwrap().len(), 8);
    assert!(v["core_ms"].as_f64().is_some());
    let g: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("ground_truth.json")).unwrap())
            .unwrap();
    let truth = &g["thermal_frames"][0]["doors"][0]["corners"];
    for i in 0..4 {
        for k in 0..2 {
            let (a, b) = (
                rects[0]["corners"][i][k].as_f64().unwrap(),
                truth[i][k].as_f64().unwrap(),
            );
            assert!((a - b).abs() <= 3.0, "corner {i}: {a} vs {b}");
        }
    }
}

/// The four synthetic frames of the acceptance, rendered by the simulator
/// from the pre-flashover room: a door with a gradient beside a warm round
/// pile, the same door hot at the bottom, and no door at all.
#[test]
fn simulated_frames_get_the_right_verdicts() {
    use hazardd::pipeline::flashover::{FlashoverConfig, Verdict, verdict};
    use hazardd::sim::camera::render_thermal;
    let base = Scenario::load(Path::new("config/scenarios/pre-flashover.toml")).unwrap();
    let cfg = DoorConfig::default();
    let fcfg = FlashoverConfig {
        flashover_c: 300.0,
        ..Default::default()
    };
    let frame = |s: &Scenario| {
        let r = render_thermal(s, 0.0);
        let th = &s.sensors.thermal;
        let f = thermal::ThermalFrame::from_centikelvin(th.width, th.height, &r.centikelvin);
        (f, r.doors)
    };
    // Warm pixels (≥ 50 °C) outside every door rectangle: the pile is
    // there to be rejected, not missing.
    let warm_outside = |f: &thermal::ThermalFrame, doors: &[(String, [[f64; 2]; 4])]| {
        (0..f.height)
            .flat_map(|y| (0..f.width).map(move |x| (x, y)))
            .filter(|&(x, y)| {
                let inside = doors.iter().any(|(_, c)| {
                    (c[0][0] - 3.0..=c[1][0] + 3.0).contains(&(x as f64))
                        && (c[0][1] - 3.0..=c[3][1] + 3.0).contains(&(y as f64))
                });
                !inside && f.celsius(x, y).is_some_and(|c| c >= 50.0)
            })
            .count()
    };

    let (f, truth) = frame(&base);
    assert!(warm_outside(&f, &truth) > 2000, "the warm pile is in view");
    let r = detect(&f, &cfg);
    assert_eq!(r.len(), 1, "only the door is a rectangle: {r:?}");
    for (a, b) in r[0].corners.iter().zip(&truth[0].1) {
        assert!((a[0] - b[0]).abs() <= 3.0 && (a[1] - b[1]).abs() <= 3.0);
    }
    assert!(r[0].gradient, "{:?}", r[0].profile_c);
    assert_eq!(verdict(&r[0], true, &fcfg), Verdict::Warning);
    assert_eq!(verdict(&r[0], false, &fcfg), Verdict::Partial);

    let mut hot_bottom = base.clone();
    let d = &mut hot_bottom.doors[0];
    (d.top_c, d.bottom_c) = (d.bottom_c, d.top_c);
    let (f, _) = frame(&hot_bottom);
    let r = detect(&f, &cfg);
    assert_eq!(r.len(), 1, "still a rectangle: {r:?}");
    assert!(!r[0].gradient, "hot at the bottom: {:?}", r[0].profile_c);
    assert_eq!(verdict(&r[0], true, &fcfg), Verdict::None);

    let mut no_door = base.clone();
    no_door.doors.clear();
    let (f, _) = frame(&no_door);
    assert!(warm_outside(&f, &[]) > 2000);
    assert!(detect(&f, &cfg).is_empty(), "no door, no rectangle");
}

#[test]
fn the_real_frames_raise_no_flashover_indication() {
    for name in ["ax8_ambient_cc0", "flirone_mug_cc0", "sc660_heron_gpl"] {
        let Some(p) = support::real_file(&format!("thermal/{name}_centikelvin.pgm")) else {
            continue;
        };
        let f = thermal::ThermalFrame::read(&p).unwrap();
        for r in detect(&f, &DoorConfig::default()) {
            let hottest = r.hottest_c();
            assert!(
                !(r.gradient && hottest >= 100.0),
                "{name}: a hot door with a gradient? {r:?}"
            );
        }
    }
}

#[test]
fn sqme_rises_with_smoke_and_the_pre_flashover_room_warns_within_two_seconds() {
    let mut s = Scenario::load(Path::new("config/scenarios/pre-flashover.toml")).unwrap();
    s.sensors.thermal.width = 320;
    s.sensors.thermal.height = 240;
    let flashover = |flashover_c: f32| {
        let mut cfg = hazardd::config::Config::default();
        cfg.perception.flashover.flashover_c = flashover_c;
        let o = hazardd::offline::eval::EvalOptions::new(4, 6.0);
        let out = hazardd::offline::eval::eval(&s, &cfg, &o).unwrap();
        out.flashover.expect("a scenario with a door")
    };
    let f = flashover(300.0);
    let onset = f.smoke_onset_s.unwrap();
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let before = median(
        f.sqme
            .iter()
            .filter(|(t, _)| *t < onset)
            .map(|x| x.1)
            .collect(),
    );
    let after = median(
        f.sqme
            .iter()
            .filter(|(t, _)| *t > onset + 0.3)
            .map(|x| x.1)
            .collect(),
    );
    eprintln!("SQME static {before:.3} m, with smoke {after:.3} m; {f:?}");
    assert!(before < 0.03, "static scene: {before}");
    assert!(after > 3.0 * before, "smoke: {after} vs {before}");
    let delay = f.warning_delay_s.expect("a flashover warning");
    assert!(
        (0.0..=2.0).contains(&delay),
        "within 2 s of the smoke's onset: {delay}"
    );
    assert!(
        f.first_partial_s.unwrap() < onset,
        "hot door with a gradient before the smoke: partial"
    );
    // At the deliverable's 500 °C the 340 °C door gives partial indications only.
    let g = flashover(hazardd::pipeline::flashover::FlashoverConfig::default().flashover_c);
    assert!(g.first_warning_s.is_none() && g.first_partial_s.is_some());
}
