//! `hazardd predict` from files: an NPY layer and a PGM obstacle mask in,
//! h1..h3 NPY and PNG out, and the JSON the issue names.

mod common;

use std::process::Command;

/// A float32 NPY of `h × w` cells.
fn npy(w: usize, h: usize, v: &[f32]) -> Vec<u8> {
    let dict = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({h}, {w}), }}");
    let mut header = dict.into_bytes();
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(b' ');
    }
    header.push(b'\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(&header);
    for x in v {
        out.extend_from_slice(&x.to_le_bytes());
    }
    out
}

#[test]
fn predict_writes_three_horizons_and_reports_steps_mass_and_speed() {
    let dir = tempfile::tempdir().unwrap();
    let (w, h) = (60usize, 40usize);
    // A hot patch at the left, NaN (unobserved) on the right third.
    let mut v = vec![20.0f32; w * h];
    for r in 15..25 {
        for c in 5..15 {
            v[r * w + c] = 300.0;
        }
    }
    for r in 0..h {
        for c in 40..w {
            v[r * w + c] = f32::NAN;
        }
    }
    std::fs::write(dir.path().join("t.npy"), npy(w, h, &v)).unwrap();
    // A wall down column 30 with a door in rows 18..22 (the PGM's first
    // row is the top: row 39 here).
    let mut pgm = format!("P5\n{w} {h}\n255\n").into_bytes();
    for r in 0..h {
        for c in 0..w {
            let y = h - 1 - r;
            pgm.push(if c == 30 && !(18..22).contains(&y) {
                255
            } else {
                0
            });
        }
    }
    std::fs::write(dir.path().join("walls.pgm"), pgm).unwrap();
    let out = dir.path().join("out");
    let run = Command::new(common::bin("hazardd"))
        .arg("predict")
        .arg(dir.path().join("t.npy"))
        .arg("--obstacles")
        .arg(dir.path().join("walls.pgm"))
        .args(["--d-x", "0.02", "--d-y", "0.02", "--cell-m", "0.1"])
        .args(["--horizons-s", "10,30,60", "--background", "20", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let j: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
    assert_eq!(j["horizons_s"], serde_json::json!([10.0, 30.0, 60.0]));
    // FTCS at the bound 1 / (2 (0.02/0.01 + 0.02/0.01)) = 0.125 s.
    assert_eq!(j["steps"], serde_json::json!([80, 240, 480]), "{j}");
    assert!((j["dt_s"].as_f64().unwrap() - 0.125).abs() < 1e-9);
    let m0 = j["mass_initial"].as_f64().unwrap();
    let mass = j["mass"].as_array().unwrap();
    assert_eq!(mass.len(), 3);
    for m in mass {
        assert!(((m.as_f64().unwrap() - m0) / m0).abs() < 1e-5, "{j}");
    }
    assert!(j["core_ms"].as_f64().unwrap() > 0.0);
    assert!(j["cell_updates_per_s"].as_f64().unwrap() > 1e6);
    for k in 1..=3 {
        let b = std::fs::read(out.join(format!("h{k}.npy"))).unwrap();
        let (rw, rh, field) = hazardd::offline::predict::read_npy(&b).unwrap();
        assert_eq!((rw, rh), (w, h));
        // The wall holds nothing; heat went through the door only.
        assert!(field[5 * w + 30].is_nan());
        assert!(
            field
                .iter()
                .all(|x| x.is_nan() || (19.99..=300.0).contains(x))
        );
        assert!(out.join(format!("h{k}.png")).exists());
    }
    let (_, _, h3) =
        hazardd::offline::predict::read_npy(&std::fs::read(out.join("h3.npy")).unwrap()).unwrap();
    let left = h3[20 * w + 20];
    let right_near_door = h3[20 * w + 32];
    let right_far_corner = h3[2 * w + 32];
    assert!(left > 25.0, "{left}");
    assert!(
        right_near_door > right_far_corner,
        "{right_near_door} {right_far_corner}"
    );
    // A bad argument is an error that says which.
    let bad = Command::new(common::bin("hazardd"))
        .arg("predict")
        .arg(dir.path().join("t.npy"))
        .args([
            "--d-x",
            "0.02",
            "--d-y",
            "0.02",
            "--cell-m",
            "0.1",
            "--horizons-s",
            "30,10",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--horizons-s"));
}

/// Distance from `p` to the segment `a`–`b`.
fn to_segment(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let l2 = dx * dx + dy * dy;
    let t = if l2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p[0] - a[0] - t * dx).hypot(p[1] - a[1] - t * dy)
}

/// Relative L2 difference of `a` against `b` over the cells `keep`.
fn rel_l2(a: &[f32], b: &[f64], keep: &[bool]) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for i in 0..b.len() {
        if keep[i] {
            num += (f64::from(a[i]) - b[i]).powi(2);
            den += b[i] * b[i];
        }
    }
    (num / den.max(1e-300)).sqrt()
}

/// The simulator's own gas model (finite volumes with draught, loss and a
/// source that keeps emitting) against the deliverable's diffusion model
/// predicted from a snapshot at 60 s: the relative L2 error at 10, 30 and
/// 60 s later, beside "nothing changes" (the snapshot itself). The
/// scenarios as shipped, and the same with the draught and the loss off
/// and the release ended at the snapshot (what the model describes: gas
/// spreading), where diffusion must beat the snapshot at every horizon
/// (and agree with the simulator within 1 % when diffusion is all there
/// is). The walls are rasterised into obstacle
/// cells as the map's occupancy would hold them. The README quotes the
/// figures (`cargo test --test predict -- --nocapture`).
#[test]
fn the_simulators_gas_field_predicted_from_an_early_snapshot() {
    use hazardd::pipeline::predict::{Diffusion, Domain, EndNode, Scheme, predict};
    use hazardd::sim::gas::GasField;
    use hazardd::sim::scenario::Scenario;
    let (t0, horizons) = (60.0, [10.0, 30.0, 60.0]);
    // (scenario, draught and loss as shipped, the release goes on)
    for (name, draught, release) in [
        ("fire-demo", true, true),
        ("fire-demo", true, false),
        ("fire-demo", false, false),
        ("foggy-workshop", true, true),
        ("foggy-workshop", true, false),
        ("foggy-workshop", false, false),
    ] {
        let mut s = Scenario::load(std::path::Path::new(&format!(
            "config/scenarios/{name}.toml"
        )))
        .unwrap();
        if !draught {
            s.gas_model.wind_mps = [0.0, 0.0];
            s.gas_model.decay_per_s = 0.0;
        }
        let mut g = GasField::new(&s);
        g.advance_to(t0);
        if !release {
            g.stop_sources();
        }
        let (w, h, cell) = (g.nx, g.ny, g.cell_m);
        let occupied: Vec<bool> = (0..w * h)
            .map(|i| {
                let p = [
                    g.origin[0] + ((i % w) as f64 + 0.5) * cell,
                    g.origin[1] + ((i / w) as f64 + 0.5) * cell,
                ];
                s.walls
                    .iter()
                    .any(|wl| to_segment(p, wl.from, wl.to) < cell / 2.0)
            })
            .collect();
        let free: Vec<bool> = occupied.iter().map(|o| !o).collect();
        let u0: Vec<f32> = g.c[0].iter().map(|v| *v as f32).collect();
        let dom = Domain::new(w, h, Some(&occupied), EndNode::Flux);
        let phys = Diffusion {
            d_x: s.gas_model.diffusivity_m2_s,
            d_y: s.gas_model.diffusivity_m2_s,
            cell_m: cell,
        };
        let p = predict(&dom, &phys, Scheme::Ftcs, &u0, 0.0, &horizons, 0.0);
        let mut line = format!(
            "{name}, draught and loss {}, release {}: ",
            if draught { "on" } else { "off" },
            if release { "going on" } else { "ended" }
        );
        for (k, hz) in horizons.iter().enumerate() {
            let mut later = g.clone();
            later.advance_to(t0 + hz);
            let model = rel_l2(&p.fields[k], &later.c[0], &free);
            let still = rel_l2(&u0, &later.c[0], &free);
            line += &format!("+{hz} s: model {model:.3}, snapshot {still:.3}; ");
            if !release {
                assert!(model < still, "{line}");
            }
            if !release && !draught {
                // Two discretisations of one equation (finite volumes with
                // closed faces; our cell-centred zero-flux FTCS).
                assert!(model < 0.01, "{line}");
            }
        }
        eprintln!("{line}");
    }
}
