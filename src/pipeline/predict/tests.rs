use super::*;

const H: f64 = 0.1;
// σ = √(2 d t) is 1 m at the first horizon and 2.4 m at the last: ten
// cells and more, and the grid ±12.8 m holds ±5 σ.
const D: f64 = 0.05;
const N: usize = 256;

fn phys() -> Diffusion {
    Diffusion {
        d_x: D,
        d_y: D,
        cell_m: H,
    }
}

/// Cell (c, r)'s centre relative to the grid's middle, m.
fn centre(c: usize, r: usize) -> (f64, f64) {
    (
        (c as f64 + 0.5 - N as f64 / 2.0) * H,
        (r as f64 + 0.5 - N as f64 / 2.0) * H,
    )
}

/// A Gaussian of unit mass and variance `var` per axis, sampled at the
/// cell centres.
fn gaussian(var: f64) -> Vec<f32> {
    let mut u = vec![0.0; N * N];
    for r in 0..N {
        for c in 0..N {
            let (x, y) = centre(c, r);
            u[r * N + c] = ((-(x * x + y * y) / (2.0 * var)).exp()
                / (2.0 * std::f64::consts::PI * var)) as f32;
        }
    }
    u
}

fn rel_l2(a: &[f32], b: &[f32]) -> f64 {
    let (mut e, mut n) = (0.0f64, 0.0f64);
    for (x, y) in a.iter().zip(b) {
        e += (*x as f64 - *y as f64).powi(2);
        n += (*y as f64).powi(2);
    }
    (e / n).sqrt()
}

const HORIZONS: [f64; 3] = [10.0, 30.0, 60.0];

#[test]
fn a_point_release_follows_the_heat_kernel_with_both_schemes() {
    let dom = Domain::new(N, N, None, EndNode::Flux);
    let mut u0 = vec![0.0; N * N];
    // Unit mass in the two-by-two cells at the middle, so that the release
    // point is the grid's centre.
    for (c, r) in [(127, 127), (128, 127), (127, 128), (128, 128)] {
        u0[r * N + c] = (0.25 / (H * H)) as f32;
    }
    for (scheme, dt) in [(Scheme::Ftcs, 0.0), (Scheme::Implicit, 0.5)] {
        let p = predict(&dom, &phys(), scheme, &u0, 0.0, &HORIZONS, dt);
        for (k, t) in HORIZONS.iter().enumerate() {
            // The heat kernel 1/(4π d t) exp(−r²/(4 d t)): a Gaussian of
            // variance 2 d t per axis.
            let exact = gaussian(2.0 * D * t);
            let e = rel_l2(&p.fields[k], &exact);
            assert!(e < 0.01, "{scheme:?} at {t} s: relative L2 error {e}");
        }
    }
}

#[test]
fn a_gaussian_spreads_as_the_analytic_solution_with_both_schemes() {
    let dom = Domain::new(N, N, None, EndNode::Flux);
    let var0 = 0.05;
    let u0 = gaussian(var0);
    for (scheme, dt) in [(Scheme::Ftcs, 0.0), (Scheme::Implicit, 2.0)] {
        let p = predict(&dom, &phys(), scheme, &u0, 0.0, &HORIZONS, dt);
        for (k, t) in HORIZONS.iter().enumerate() {
            let e = rel_l2(&p.fields[k], &gaussian(var0 + 2.0 * D * t));
            assert!(e < 0.01, "{scheme:?} at {t} s: relative L2 error {e}");
        }
    }
}

/// A room of `N × N` cells with one-cell walls round it at 10 cells in
/// from the edge and across the middle, with a door gap in the middle wall
/// when `door`.
fn rooms(door: bool) -> Vec<bool> {
    let mut o = vec![false; N * N];
    for k in 10..N - 10 {
        for (c, r) in [(k, 10), (k, N - 11), (10, k), (N - 11, k), (N / 2, k)] {
            o[r * N + c] = true;
        }
    }
    if door {
        for r in 125..131 {
            o[r * N + N / 2] = false;
        }
    }
    o
}

fn noise(n: usize, seed: u64) -> Vec<f32> {
    let mut rng = fastrand::Rng::with_seed(seed);
    (0..n).map(|_| rng.f32() * 100.0).collect()
}

#[test]
fn mass_is_conserved_in_a_closed_room_and_through_a_door() {
    for door in [false, true] {
        let occ = rooms(door);
        let dom = Domain::new(N, N, Some(&occ), EndNode::Flux);
        let u0 = noise(N * N, 3);
        let m0 = dom.mass(&u0, H);
        for (scheme, dt) in [(Scheme::Ftcs, 0.0), (Scheme::Implicit, 5.0)] {
            let p = predict(&dom, &phys(), scheme, &u0, 0.0, &HORIZONS, dt);
            for (k, f) in p.fields.iter().enumerate() {
                let m = dom.mass(f, H);
                let rel = ((m - m0) / m0).abs();
                assert!(
                    rel < 1e-6,
                    "door {door} {scheme:?} h{k}: {m0} → {m} ({rel:e})"
                );
            }
        }
    }
}

#[test]
fn nothing_leaks_through_a_one_cell_wall() {
    let mut occ = vec![false; N * N];
    for r in 0..N {
        occ[r * N + N / 2] = true;
    }
    for rule in [EndNode::Flux, EndNode::Deliverable] {
        let dom = Domain::new(N, N, Some(&occ), rule);
        let mut u0 = vec![0.0; N * N];
        // Hot right against the wall, on the left.
        for r in 0..N {
            u0[r * N + N / 2 - 1] = 1000.0;
        }
        for (scheme, dt) in [(Scheme::Ftcs, 0.0), (Scheme::Implicit, 3.0)] {
            let p = predict(&dom, &phys(), scheme, &u0, 0.0, &HORIZONS, dt);
            for f in &p.fields {
                for r in 0..N {
                    assert!(f[r * N + N / 2].is_nan(), "the wall holds no quantity");
                    for c in N / 2 + 1..N {
                        assert_eq!(
                            f[r * N + c],
                            0.0,
                            "{rule:?} {scheme:?} leaked to ({c}, {r})"
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn ftcs_and_the_implicit_scheme_agree_at_small_steps() {
    let occ = rooms(true);
    let dom = Domain::new(N, N, Some(&occ), EndNode::Flux);
    let mut u0 = vec![20.0; N * N];
    for r in 80..100 {
        for c in 60..80 {
            u0[r * N + c] = 300.0;
        }
    }
    let a = predict(&dom, &phys(), Scheme::Ftcs, &u0, 0.0, &HORIZONS, 0.0);
    let b = predict(&dom, &phys(), Scheme::Implicit, &u0, 0.0, &HORIZONS, 0.1);
    for k in 0..3 {
        let free = |f: &[f32]| -> Vec<f32> { f.iter().copied().filter(|v| !v.is_nan()).collect() };
        let e = rel_l2(&free(&b.fields[k]), &free(&a.fields[k]));
        assert!(e < 0.01, "h{k}: {e}");
    }
}

#[test]
fn a_too_large_explicit_step_is_sub_stepped_and_would_blow_up_unguarded() {
    let dom = Domain::new(N, N, None, EndNode::Flux);
    let phys = phys();
    let bound = phys.stable_dt();
    assert!((bound - 0.05).abs() < 1e-12, "{bound}");
    let u0 = noise(N * N, 5);
    let p = predict(&dom, &phys, Scheme::Ftcs, &u0, 0.0, &[10.0], 2.0);
    assert!(p.substepped && (p.dt_s - bound).abs() < 1e-12, "{p:?}");
    assert_eq!(p.steps, vec![200]);
    assert!(
        p.fields[0]
            .iter()
            .all(|v| v.is_finite() && (0.0..=100.0).contains(v))
    );
    // 40 steps at twice the bound, without the guard.
    let (mut u, mut s) = (u0.clone(), vec![0.0; N * N]);
    for _ in 0..40 {
        ftcs::step(&dom, &phys, 2.0 * bound, &u, &mut s);
        std::mem::swap(&mut u, &mut s);
    }
    let blown = u
        .iter()
        .filter(|v| !v.is_finite() || v.abs() >= 1e6)
        .count();
    assert!(blown > 0, "no blow-up");
}

#[test]
fn the_deliverables_end_node_rule_conserves_mass_with_half_weights() {
    // A closed rectangular room: the end nodes along its walls count half
    // per axis (the vertex-centred reading of u'' ≈ 2 (u(x+Δx) − u(x))/Δx²).
    let mut occ = vec![false; N * N];
    for k in 0..N {
        for (c, r) in [(k, 0), (k, N - 1), (0, k), (N - 1, k)] {
            occ[r * N + c] = true;
        }
    }
    let dom = Domain::new(N, N, Some(&occ), EndNode::Deliverable);
    let weighted = |u: &[f32]| -> f64 {
        let mut m = 0.0;
        for r in 1..N - 1 {
            for c in 1..N - 1 {
                let wx = if c == 1 || c == N - 2 { 0.5 } else { 1.0 };
                let wy = if r == 1 || r == N - 2 { 0.5 } else { 1.0 };
                m += wx * wy * u[r * N + c] as f64;
            }
        }
        m
    };
    let u0 = noise(N * N, 9);
    let p = predict(&dom, &phys(), Scheme::Ftcs, &u0, 0.0, &[30.0], 0.0);
    let (m0, m1) = (weighted(&u0), weighted(&p.fields[0]));
    assert!(((m1 - m0) / m0).abs() < 1e-6, "{m0} → {m1}");
    // The plain sum is not what it conserves.
    let (s0, s1) = (dom.mass(&u0, H), dom.mass(&p.fields[0], H));
    assert!(((s1 - s0) / s0).abs() > 1e-5, "{s0} → {s1}");
}

#[test]
fn unobserved_cells_take_the_background_and_obstacles_come_out_nan() {
    let occ = rooms(true);
    let dom = Domain::new(N, N, Some(&occ), EndNode::Flux);
    let mut u0 = vec![f32::NAN; N * N];
    for r in 40..60 {
        for c in 40..60 {
            u0[r * N + c] = 20.0;
        }
    }
    for scheme in [Scheme::Ftcs, Scheme::Implicit] {
        let p = predict(&dom, &phys(), scheme, &u0, 20.0, &HORIZONS, 0.0);
        for f in &p.fields {
            for (i, v) in f.iter().enumerate() {
                if occ[i] {
                    assert!(v.is_nan());
                } else {
                    assert!((v - 20.0).abs() < 1e-3, "{scheme:?} cell {i}: {v}");
                }
            }
        }
    }
}
