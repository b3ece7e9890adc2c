//! One accumulation pass of the block adjustment (pass A: every point's condition, A row and
//! weight, summed per (plane, strip)) on ~1 M plane points / ~1000 planes / 6 strips, by the
//! f64 CPU reference, the f32 CPU twin and the GPU kernel side by side, in points per second;
//! and one full iteration (accumulate, solve, residual pass) on the CPU, without and with the
//! covariance for time-correlated trajectory errors.
//!
//!   cargo bench --bench adjust -- --warm-up-time 1 --measurement-time 3

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rigor::adjust::synthetic::{Start, synthetic};
use rigor::adjust::unknowns::Unknowns;
use rigor::adjust::{
    Accumulator, CpuAccumulator, GpuAccumulator, Settings, TwinAccumulator, adjust,
};
use rigor::gpu::gpu_for_tests;

const ESTIMATE: [&str; 8] = [
    "range_offset",
    "scan_angle_offset",
    "boresight_x",
    "boresight_y",
    "boresight_z",
    "strip_north",
    "strip_east",
    "strip_down",
];

fn benches(c: &mut Criterion) {
    let (set, sensor) = synthetic(1_000_000, 1000, 6, 1);
    let names: Vec<String> = ESTIMATE.iter().map(|s| s.to_string()).collect();
    let u = Unknowns::new(&names, Some("S01"), &Default::default(), &set.strip_names).unwrap();
    let n = set.points.len();
    let model = sensor.model();
    let start = Start::of(&set, &u);
    let pass = start.pass(&set, &model, &u);
    eprintln!(
        "synthetic block: {n} points, {} planes, {} groups, {} strips, row length {}",
        set.planes.len(),
        set.groups.len(),
        set.strip_names.len(),
        u.row_len()
    );
    let mut g = c.benchmark_group("accumulate_1M");
    g.throughput(Throughput::Elements(n as u64));
    g.sample_size(10);
    g.bench_function("cpu_f64", |b| {
        b.iter(|| CpuAccumulator.accumulate(&pass).unwrap())
    });
    let mut twin = TwinAccumulator::new();
    twin.accumulate(&pass).unwrap();
    g.bench_function("twin_f32", |b| b.iter(|| twin.accumulate(&pass).unwrap()));
    if let Some(gpu) = gpu_for_tests("bench accumulate_1M/gpu") {
        let name = format!("gpu ({})", gpu.info.name);
        let mut acc = GpuAccumulator::new(gpu).unwrap();
        acc.accumulate(&pass).unwrap(); // the one-time upload
        g.bench_function(&name, |b| b.iter(|| acc.accumulate(&pass).unwrap()));
    }
    g.finish();
    let mut g = c.benchmark_group("iteration_1M");
    g.sample_size(10);
    let settings = Settings {
        max_iterations: 1,
        ..Settings::default()
    };
    g.bench_function("cpu_one_iteration", |b| {
        b.iter(|| {
            adjust(
                &set,
                &sensor,
                &u,
                &settings,
                &mut CpuAccumulator,
                &|_, _| {},
            )
            .unwrap()
        })
    });
    // The same iteration with the covariance for time-correlated trajectory errors (one more
    // pass over the points, at the end of the adjustment only).
    let correlated = Settings {
        trajectory_correlation_s: 1.0,
        ..settings
    };
    g.bench_function("cpu_one_iteration_correlated_trajectory", |b| {
        b.iter(|| {
            adjust(
                &set,
                &sensor,
                &u,
                &correlated,
                &mut CpuAccumulator,
                &|_, _| {},
            )
            .unwrap()
        })
    });
    g.finish();
}

criterion_group!(adjust_benches, benches);
criterion_main!(adjust_benches);
