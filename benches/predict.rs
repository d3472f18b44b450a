//! The diffusion prediction (`hazardd::pipeline::predict`), issue #17's
//! figures: FTCS cell updates per second on one core at 256², 1024² and
//! 4096² cells with obstacles (a building's walls with doors, 10 % of the
//! cells), and the implicit scheme over a 60 s horizon on 1000 × 1000
//! cells at 5 cm with d = 0.05 m²/s (six steps of 10 s; the bench prints
//! their difference to 120 steps of 0.5 s).

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use hazardd::pipeline::predict::{Diffusion, Domain, EndNode, Scheme, ftcs, predict};

/// Rooms of 40 cells with one-cell walls and a four-cell door in each.
fn building(n: usize) -> Vec<bool> {
    let mut o = vec![false; n * n];
    for r in 0..n {
        for c in 0..n {
            let wall = (r % 40 == 0 && (c % 40) / 4 != 5) || (c % 40 == 0 && (r % 40) / 4 != 5);
            o[r * n + c] = wall;
        }
    }
    o
}

fn field(n: usize) -> Vec<f32> {
    (0..n * n)
        .map(|i| 20.0 + ((i * 2654435761) % 1000) as f32 * 0.3)
        .collect()
}

fn bench(c: &mut Criterion) {
    let phys = Diffusion {
        d_x: 0.05,
        d_y: 0.05,
        cell_m: 0.05,
    };
    let mut g = c.benchmark_group("predict");
    for n in [256usize, 1024, 4096] {
        let occ = building(n);
        let dom = Domain::new(n, n, Some(&occ), EndNode::Flux);
        let u = field(n);
        let mut out = vec![0.0f32; n * n];
        let dt = phys.stable_dt();
        g.throughput(Throughput::Elements((n * n) as u64));
        if n == 4096 {
            g.sample_size(10);
        }
        // As the prediction runs it: prepared once per step size.
        let step = ftcs::FluxStep::new(&dom, &phys, dt);
        let u: Vec<f32> = u
            .iter()
            .zip(&dom.free)
            .map(|(v, f)| if *f { *v } else { 0.0 })
            .collect();
        g.bench_function(format!("ftcs_step_{n}"), |b| {
            b.iter(|| step.step(&dom, black_box(&u), &mut out))
        });
    }
    let n = 1000;
    let occ = building(n);
    let dom = Domain::new(n, n, Some(&occ), EndNode::Flux);
    let u = field(n);
    g.throughput(Throughput::Elements((n * n) as u64));
    g.sample_size(10);
    // Six steps of 10 s; against 120 steps of 0.5 s on the same field:
    let fine = predict(&dom, &phys, Scheme::Implicit, &u, 20.0, &[60.0], 0.5);
    let coarse = predict(&dom, &phys, Scheme::Implicit, &u, 20.0, &[60.0], 10.0);
    let (mut e, mut nrm) = (0.0f64, 0.0f64);
    for (a, b) in coarse.fields[0].iter().zip(&fine.fields[0]) {
        if !b.is_nan() {
            e += (*a as f64 - *b as f64).powi(2);
            nrm += (*b as f64 - 20.0).powi(2);
        }
    }
    eprintln!(
        "implicit, 60 s in {} steps of 10 s: relative L2 difference to 120 steps of 0.5 s (of the deviation from 20) {:.4}",
        coarse.steps[0],
        (e / nrm).sqrt()
    );
    g.bench_function("implicit_60s_1000x1000_5cm", |b| {
        b.iter(|| {
            predict(
                &dom,
                &phys,
                Scheme::Implicit,
                black_box(&u),
                20.0,
                &[60.0],
                10.0,
            )
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
