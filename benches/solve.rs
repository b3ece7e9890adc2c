//! One iteration of the block adjustment with time-dependent strip corrections (issue 17):
//! 100 strips × 6 components × 30 knots (18 005 unknowns with 5 calibration parameters) on
//! 1 M plane points, sparse (faer's sparse Cholesky and the selected inverse) against the
//! dense path (faer's dense Cholesky and N̄⁻¹), and the same at 20 strips, where the dense path
//! still takes seconds. An iteration: pass A (accumulate), the planes' elimination (reduce),
//! the solve with the σ of every unknown, back-substitution, pass B (residuals).
//!
//!   cargo bench --bench solve
//!   RIGOR_BENCH_DENSE_18K=1 cargo bench --bench solve   # + one dense iteration at 18 005
//!                                                       #   unknowns (≈ 8 GB, minutes)

use std::time::Instant;

use criterion::{Criterion, criterion_group, criterion_main};
use rigor::adjust::covariance::Covariance;
use rigor::adjust::gauss_helmert::residuals;
use rigor::adjust::solve::{Solved, Solver, back_substitute, reduce, solve_reduced};
use rigor::adjust::synthetic::{GaussMarkovBlock, Start};
use rigor::adjust::unknowns::STRIP;

/// The calibration estimated besides the six strip components ([`STRIP`]).
const CALIBRATION: [&str; 5] = [
    "range_offset",
    "scan_angle_offset",
    "boresight_x",
    "boresight_y",
    "boresight_z",
];

/// A synthetic block of `strips` strips with 30 gauss-markov knots each over its 33 s.
type Block = GaussMarkovBlock;

fn block(points: usize, planes: usize, strips: usize) -> Block {
    let names: Vec<&str> = CALIBRATION.iter().chain(STRIP.iter()).copied().collect();
    GaussMarkovBlock::new((points, planes, strips), 30, &names, 60.0, 1).unwrap()
}

/// Seconds per step of one iteration.
#[derive(Debug, Default)]
struct Timings {
    accumulate: f64,
    reduce: f64,
    solve: f64,
    pass_b: f64,
}

/// One iteration at the start values; the σ of every unknown comes out with it (and the
/// solve, for the covariance).
fn iteration(b: &Block, solver: Solver) -> (Solved, Timings) {
    let (set, u) = (&b.set, &b.unknowns);
    let start = Start::of(&b.set, &b.unknowns);
    let model = b.sensor.model();
    let pass = start.pass(&b.set, &model, &b.unknowns);
    let on = vec![true; set.planes.len()];
    let off = vec![false; set.planes.len()];
    let mut timings = Timings::default();
    let mut clock = Instant::now();
    let mut lap = |t: &mut f64| {
        *t = clock.elapsed().as_secs_f64();
        clock = Instant::now();
    };
    let sums = pass.accumulate();
    lap(&mut timings.accumulate);
    let (reduced, eliminated) = reduce(set, u, &sums, &start.planes, &on, &off);
    lap(&mut timings.reduce);
    let solved = solve_reduced(u, &reduced, &vec![0.0; u.len()], solver).unwrap();
    let diagonal = solved.cofactor.diagonal();
    assert_eq!(diagonal.len(), u.len());
    lap(&mut timings.solve);
    let (plane_dx, _) = back_substitute(&eliminated, &solved.dx);
    let outcomes = residuals(
        &pass,
        &solved.dx,
        &plane_dx,
        &eliminated.blocks,
        &start.active,
    );
    lap(&mut timings.pass_b);
    assert_eq!(outcomes.len(), set.points.len());
    (solved, timings)
}

/// Each step alone, once (where the time goes), and the covariance (without correlated
/// errors) that an adjustment computes once, after its last iteration: whole for the dense
/// solve, per strip for the sparse one ([`rigor::adjust::covariance`]).
fn steps(b: &Block, solver: Solver) {
    let (solved, t) = iteration(b, solver);
    eprintln!(
        "{solver:?}, {} unknowns, {} points, {} planes: accumulate {:.3} s, reduce {:.3} s, solve with σ {:.3} s, back-substitution and residuals {:.3} s",
        b.unknowns.len(),
        b.set.points.len(),
        b.set.planes.len(),
        t.accumulate,
        t.reduce,
        t.solve,
        t.pass_b
    );
    let n = b.unknowns.len();
    if b.unknowns
        .check_covariance_size(!solver.sparse_for(n))
        .is_ok()
    {
        let clock = Instant::now();
        let c = Covariance::new(solved.cofactor, &b.unknowns, None).unwrap();
        eprintln!(
            "{solver:?}, {n} unknowns: the covariance kept {} in {:.3} s",
            if c.is_blocks() { "per strip" } else { "whole" },
            clock.elapsed().as_secs_f64()
        );
    }
}

fn benches(c: &mut Criterion) {
    let small = block(200_000, 4000, 20);
    let large = block(1_000_000, 20_000, 100);
    // The two factorisations agree (the unit tests check it on an adjustment; here on the
    // benchmark's system: within 1e-6 relative, the dense path's own rounding at n = 3605).
    let (dense, _) = iteration(&small, Solver::Dense);
    let (sparse, _) = iteration(&small, Solver::Sparse);
    let (q_d, q_s) = (dense.cofactor.diagonal(), sparse.cofactor.diagonal());
    for i in 0..q_d.len() {
        assert!(
            (dense.dx[i] - sparse.dx[i]).abs() <= 1e-6 * q_d[i].sqrt(),
            "dx {i}"
        );
        assert!((q_d[i] - q_s[i]).abs() <= 1e-6 * q_d[i], "q {i}");
    }
    steps(&small, Solver::Dense);
    steps(&small, Solver::Sparse);
    steps(&large, Solver::Sparse);
    let mut g = c.benchmark_group("iteration_gauss_markov");
    g.sample_size(10);
    g.bench_function("20_strips_x6x30_200k_points/dense", |b| {
        b.iter(|| iteration(&small, Solver::Dense))
    });
    g.bench_function("20_strips_x6x30_200k_points/sparse", |b| {
        b.iter(|| iteration(&small, Solver::Sparse))
    });
    g.bench_function("100_strips_x6x30_1M_points/sparse", |b| {
        b.iter(|| iteration(&large, Solver::Sparse))
    });
    g.finish();
    if std::env::var_os("RIGOR_BENCH_DENSE_18K").is_some() {
        steps(&large, Solver::Dense);
    }
}

criterion_group!(solve_benches, benches);
criterion_main!(solve_benches);
