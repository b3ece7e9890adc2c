//! A synthetic strip for the benchmarks and the GPU consistency test: gently sloped ground, a
//! grid of gable roofs and scattered "vegetation", 3 cm noise, σ per point.

use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;

/// `n` points over 800 m × 500 m (1 M points: ~2.5 points/m²) about a local origin, heights
/// around 100 m: every 40 m block holds a 20 m × 12 m gable roof (30°), every 10th point is
/// vegetation (uniform up to 15 m). σ: 3 cm across, 2–4 cm up.
pub fn strip(n: usize, seed: u64) -> (Vec<[f64; 3]>, Vec<[f32; 3]>) {
    let mut rng = SmallRng::seed_from_u64(seed);
    (0..n)
        .map(|k| {
            let x: f64 = rng.random_range(-400.0..400.0);
            let y: f64 = rng.random_range(-250.0..250.0);
            let noise = 0.03 * rng.sample::<f64, _>(StandardNormal);
            let ground = 100.0 + 0.02 * x + 0.01 * y;
            let (u, v) = (x.rem_euclid(40.0) - 20.0, y.rem_euclid(40.0) - 20.0);
            let z = if k % 10 == 0 {
                ground + rng.random_range(0.0..15.0)
            } else if u.abs() < 10.0 && v.abs() < 6.0 {
                ground + 8.0 + (6.0 - v.abs()) * 30f64.to_radians().tan()
            } else {
                ground
            };
            let sz = rng.random_range(0.02f32..0.04);
            ([x, y, z + noise], [0.03, 0.03, sz])
        })
        .unzip()
}
