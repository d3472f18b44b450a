//! The sparse solve of the pose graph's normal equations, faer against
//! nalgebra-sparse, on the structure `PoseGraph::optimize` factors: a
//! 4000-node lawnmower graph (odometry chain plus a loop edge every 4
//! nodes to the lane before), H = Σ Jᵀ Ω J with J = [-I, I] per edge, a
//! stiff prior on node 0 and Levenberg–Marquardt damping. The symbolic
//! analysis is done once (the graph's structure changes only when it
//! grows); each iteration refactors numerically and solves, as the
//! optimizer does. faer was picked on this benchmark (see
//! src/pipeline/slam/graph.rs).

use criterion::{Criterion, criterion_group, criterion_main};
use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{SparseColMat, Triplet};
use faer::{Mat, Side};
use nalgebra_sparse::factorization::CscCholesky;
use nalgebra_sparse::{CooMatrix, CscMatrix};
use std::hint::black_box;

/// One system in both solvers' forms.
struct System {
    dim: usize,
    /// The lower triangle, for faer.
    lower: Vec<Triplet<usize, usize, f64>>,
    /// The full matrix, for nalgebra-sparse.
    full: CscMatrix<f64>,
    /// The right-hand side.
    b: Vec<f64>,
}

fn system(n: usize) -> System {
    let lane = 100;
    let mut edges = Vec::new();
    for k in 1..n {
        edges.push((k - 1, k));
        if k >= lane && k % 4 == 0 {
            edges.push(((k / lane) * lane - 1 - (k % lane), k));
        }
    }
    let info = [2500.0, 2500.0, 13000.0];
    let dim = 3 * n;
    let mut lower = Vec::new();
    let mut full = CooMatrix::new(dim, dim);
    let mut add = |r: usize, c: usize, v: f64| {
        if r >= c {
            lower.push(Triplet::new(r, c, v));
        }
        full.push(r, c, v);
    };
    for &(i, j) in &edges {
        for (d, &w) in info.iter().enumerate() {
            add(3 * i + d, 3 * i + d, w);
            add(3 * j + d, 3 * j + d, w);
            add(3 * i + d, 3 * j + d, -w);
            add(3 * j + d, 3 * i + d, -w);
        }
    }
    for k in 0..dim {
        add(k, k, if k < 3 { 1e12 } else { 1e-3 });
    }
    let b: Vec<f64> = (0..dim).map(|k| ((k * 7919) % 101) as f64 - 50.0).collect();
    System {
        dim,
        lower,
        full: CscMatrix::from(&full),
        b,
    }
}

fn bench(c: &mut Criterion) {
    let System {
        dim,
        lower,
        full: csc,
        b,
    } = system(4000);
    let h = SparseColMat::<usize, f64>::try_new_from_triplets(dim, dim, &lower).unwrap();
    let sym = SymbolicLlt::try_new(h.symbolic(), Side::Lower).unwrap();
    let mut chol = CscCholesky::factor(&csc).unwrap();
    let rhs = nalgebra::DMatrix::from_column_slice(dim, 1, &b);
    // Both solve the same system: a benchmark of a wrong answer is none.
    let llt = Llt::try_new_with_symbolic(sym.clone(), h.as_ref(), Side::Lower).unwrap();
    let mut x = Mat::<f64>::from_fn(dim, 1, |r, _| b[r]);
    llt.solve_in_place(x.as_mut());
    let y = chol.solve(&rhs);
    let scale = (0..dim).map(|k| y[(k, 0)].abs()).fold(1.0, f64::max);
    let diff = (0..dim)
        .map(|k| (x[(k, 0)] - y[(k, 0)]).abs())
        .fold(0.0, f64::max);
    assert!(diff <= 1e-6 * scale, "the solvers disagree by {diff}");
    eprintln!(
        "dim {dim}: nnz(L) nalgebra-sparse {} (no fill-reducing ordering)",
        chol.l().nnz()
    );
    let mut g = c.benchmark_group("graph_solvers");
    g.sample_size(20);
    g.bench_function("faer_numeric_and_solve_4000_nodes", |bch| {
        bch.iter(|| {
            let llt = Llt::try_new_with_symbolic(sym.clone(), black_box(h.as_ref()), Side::Lower)
                .unwrap();
            let mut x = Mat::<f64>::from_fn(dim, 1, |r, _| b[r]);
            llt.solve_in_place(x.as_mut());
            x
        })
    });
    g.bench_function("nalgebra_sparse_refactor_and_solve_4000_nodes", |bch| {
        bch.iter(|| {
            chol.refactor(black_box(csc.values())).unwrap();
            chol.solve(&rhs)
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
