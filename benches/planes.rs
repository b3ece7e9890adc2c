//! Plane extraction throughput in points per second on a 1 M-point strip: gently sloped
//! ground, a grid of gable roofs and scattered "vegetation", 3 cm noise, about 2.5 points/m².

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use rigor::planes::{ExtractConfig, extract, extract::cell_size_for};

/// 1 M points over 800 m × 500 m: every 40 m block holds a 20 m × 12 m gable roof (30°), every
/// 10th point is vegetation (uniform up to 15 m).
fn strip(n: usize) -> Vec<[f64; 3]> {
    let mut rng = SmallRng::seed_from_u64(7);
    (0..n)
        .map(|k| {
            let x: f64 = rng.random_range(-400.0..400.0);
            let y: f64 = rng.random_range(-250.0..250.0);
            let noise = 0.03 * rng.sample::<f64, _>(StandardNormal);
            let ground = 0.02 * x + 0.01 * y;
            let (u, v) = (x.rem_euclid(40.0) - 20.0, y.rem_euclid(40.0) - 20.0);
            let z = if k % 10 == 0 {
                ground + rng.random_range(0.0..15.0)
            } else if u.abs() < 10.0 && v.abs() < 6.0 {
                ground + 8.0 + (6.0 - v.abs()) * 30f64.to_radians().tan()
            } else {
                ground
            };
            [x, y, z + noise]
        })
        .collect()
}

fn benches(c: &mut Criterion) {
    let n = 1_000_000;
    let pts = strip(n);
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
    g.finish();
}

criterion_group!(planes_benches, benches);
criterion_main!(planes_benches);
