//! Door detection on frames it was not tuned on: rendered doors rotated
//! −10…10°, blurred (σ 0–2 px), noisy (0–0.5 K), 60–400 px high, in frames
//! from 320×240 to 2560×1920, hot at the top, at the bottom or uniform,
//! beside round and star-shaped warm blobs and small warm rectangles below
//! the minimum area. Every door is found with its corners within 3 px of
//! the truth and the right gradient verdict, no distractor is reported,
//! and the result does not depend on where contour tracing starts.

use hazardd::pipeline::contours::BorderFollower;
use hazardd::pipeline::doors::{DoorConfig, DoorRect, detect, rectangles};
use hazardd::sim::door_scene::DoorScene;
use proptest::prelude::*;

/// The threshold on a 21 °C wall.
fn cfg() -> DoorConfig {
    DoorConfig {
        threshold_c: 31.85,
        ..DoorConfig::default()
    }
}

/// Hot at the top (a gradient), at the bottom, or uniform (none).
const PROFILES: [(f32, f32, bool); 3] = [
    (112.0, 52.0, true),
    (52.0, 112.0, false),
    (80.0, 80.0, false),
];

/// The cluttered scene (a wobbly blob, a star, a disc and a small lamp
/// around the door) with a door of `height` px (aspect 1.92, the issue's
/// 130 × 250) in a `w × h` frame.
fn scene(
    w: u32,
    h: u32,
    height: f64,
    angle: f64,
    blur: f64,
    noise: f64,
    profile: usize,
) -> DoorScene {
    let (top_c, bottom_c, _) = PROFILES[profile];
    DoorScene {
        size: [height / 1.92, height],
        angle_deg: angle,
        top_c,
        bottom_c,
        blur_px: blur,
        noise_k: noise,
        ..DoorScene::cluttered(w, h)
    }
}

/// The largest distance from a detected corner to the true one.
fn corner_error(r: &DoorRect, truth: &[[f64; 2]; 4]) -> f64 {
    r.corners
        .iter()
        .zip(truth)
        .map(|(c, t)| (c[0] - t[0]).hypot(c[1] - t[1]))
        .fold(0.0, f64::max)
}

/// Ok when exactly the door is found, within 3 px, with its verdict.
fn check(s: &DoorScene, gradient: bool) -> Result<(), String> {
    let found = detect(&s.render(), &cfg());
    let truth = s.corners();
    let what = || format!("{found:?}, truth {truth:?}");
    match &found[..] {
        [r] if corner_error(r, &truth) <= 3.0 && r.gradient == gradient => Ok(()),
        [r] if r.gradient != gradient => Err(format!("wrong verdict: {}", what())),
        [r] => Err(format!(
            "corners {:.1} px off: {}",
            corner_error(r, &truth),
            what()
        )),
        [] => Err("door not found".into()),
        _ => Err(format!(
            "{} rectangles (a distractor): {}",
            found.len(),
            what()
        )),
    }
}

#[test]
fn every_rotation_from_minus_10_to_10_degrees_in_half_degree_steps() {
    let (mut failures, mut errors) = (Vec::new(), Vec::new());
    for step in -20..=20 {
        let angle = step as f64 * 0.5;
        for (p, &(_, _, gradient)) in PROFILES.iter().enumerate() {
            let s = scene(640, 480, 250.0, angle, 1.0, 0.35, p);
            if let Err(e) = check(&s, gradient) {
                failures.push(format!("{angle}° profile {p}: {e}"));
            }
            if let [r] = &detect(&s.render(), &cfg())[..] {
                errors.push(corner_error(r, &s.corners()));
            }
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
    errors.sort_by(f64::total_cmp);
    let median = errors[errors.len() / 2];
    let worst = errors[errors.len() - 1];
    eprintln!("worst corner per frame: median {median:.2} px, max {worst:.2} px");
    // The OpenCV figures on such frames: 0.9–1.9 px.
    assert!(worst <= 1.9, "max {worst:.2} px");
}

#[test]
fn every_resolution_from_320x240_to_2560x1920() {
    for (w, h) in [(320, 240), (640, 480), (1280, 960), (2560, 1920)] {
        // The same scene, scaled: the door is 52 % of the frame's height,
        // and the optics blur scales with the resolution.
        let blur = 1.0 * h as f64 / 480.0;
        for (p, &(_, _, gradient)) in PROFILES.iter().enumerate() {
            let s = scene(w, h, 0.52 * h as f64, 0.0, blur.min(2.0), 0.35, p);
            check(&s, gradient).unwrap_or_else(|e| panic!("{w}×{h} profile {p}: {e}"));
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn rendered_doors_are_found_with_their_corners_and_verdict(
        frame in 0usize..4,
        height_f in 0.0f64..1.0,
        step in -20i32..=20,
        blur in 0.0f64..=2.0,
        noise in 0.0f64..=0.5,
        profile in 0usize..3,
        dx in -0.08f64..0.08,
        seed in 0u64..1000,
    ) {
        let (w, h) = [(320u32, 240u32), (640, 480), (1280, 960), (2560, 1920)][frame];
        // 60–400 px high, and it must fit the frame with its distractors.
        let max_h = (0.8 * h as f64).min(400.0);
        let height = 60.0 + height_f * (max_h - 60.0);
        let mut s = scene(w, h, height, step as f64 * 0.5, blur, noise, profile);
        s.center[0] += dx * w as f64;
        s.seed = seed;
        let gradient = PROFILES[profile].2;
        prop_assert!(check(&s, gradient).is_ok(), "{:?}", check(&s, gradient));
    }
}

#[test]
fn the_result_does_not_depend_on_where_tracing_starts() {
    let cfg = cfg();
    for angle in [0.0, 2.0, -7.5] {
        let f = scene(640, 480, 250.0, angle, 1.0, 0.35, 0).render();
        let t = cfg.threshold_c + 273.15;
        let mask: Vec<u8> = f
            .kelvin
            .iter()
            .map(|&k| if k >= t { 255 } else { 0 })
            .collect();
        let mut contours = Vec::new();
        BorderFollower::default().outer_borders(&mask, 640, 480, (0, 0), &mut contours);
        let reference = rectangles(&f, &cfg, &contours);
        assert_eq!(reference.len(), 1, "{angle}°: {reference:?}");
        let door = contours
            .iter()
            .position(|c| c.len() > 500)
            .expect("the door's contour");
        let n = contours[door].len();
        for start in (0..n).step_by(7) {
            let mut c = contours.clone();
            c[door].rotate_left(start);
            assert_eq!(
                rectangles(&f, &cfg, &c),
                reference,
                "{angle}°, start {start}"
            );
        }
    }
}
