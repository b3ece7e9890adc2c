//! Plane extraction throughput in points per second on a 1 M-point strip
//! (`planes::synthetic::strip`: gently sloped ground, a grid of gable roofs and scattered
//! "vegetation", 3 cm noise, about 2.5 points/m²), and the per-cell moment accumulation alone:
//! the f64 CPU reference, its f32 twin and the GPU kernel (any adapter, lavapipe included; the
//! GPU line is skipped without one), the cells already sorted.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rigor::gpu::{GpuMoments, gpu_for_tests};
use rigor::planes::extract::{CellIndex, Grid, cell_moments, cell_size_for};
use rigor::planes::moments_twin::cell_moments_twin;
use rigor::planes::{ExtractConfig, extract, synthetic};

fn benches(c: &mut Criterion) {
    let n = 1_000_000;
    let (pts, sig) = synthetic::strip(n, 7);
    let cfg = ExtractConfig {
        cell_m: cell_size_for(&pts),
        ..Default::default()
    };
    let mut g = c.benchmark_group("planes");
    g.throughput(Throughput::Elements(n as u64));
    g.sample_size(10);
    g.bench_function("extract_1M", |b| {
        b.iter(|| std::hint::black_box(extract(&pts, None, &cfg)))
    });
    // The same strip flown at 45°: its grid's bounding box is mostly empty cells, which the
    // dense grid before session 16 allocated and visited (the occupied cells alone since).
    let (s, c) = std::f64::consts::FRAC_PI_4.sin_cos();
    let diagonal: Vec<[f64; 3]> = pts
        .iter()
        .map(|p| [c * p[0] - s * p[1], s * p[0] + c * p[1], p[2]])
        .collect();
    g.bench_function("extract_1M_diagonal", |b| {
        b.iter(|| std::hint::black_box(extract(&diagonal, None, &cfg)))
    });
    let cells = CellIndex::new(&pts, Grid::covering(&pts, cfg.cell_m));
    g.bench_function("moments_f64_cpu_1M", |b| {
        b.iter(|| std::hint::black_box(cell_moments(&pts, Some(&sig), &cells, 0.03)))
    });
    g.bench_function("moments_f32_twin_1M", |b| {
        b.iter(|| std::hint::black_box(cell_moments_twin(&pts, Some(&sig), &cells, 0.03)))
    });
    if let Some(gpu) = gpu_for_tests("planes GPU moments bench") {
        let mut m = GpuMoments::with_default_chunk(gpu).unwrap();
        let name = format!("moments_gpu_1M ({})", m.gpu().info.name);
        g.bench_function(name, |b| {
            b.iter(|| std::hint::black_box(m.cell_moments(&pts, Some(&sig), &cells, 0.03).unwrap()))
        });
    }
    g.finish();
}

criterion_group!(planes_benches, benches);
criterion_main!(planes_benches);
