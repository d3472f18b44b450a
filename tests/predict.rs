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
