//! One adjustment of a large synthetic block of gauss-markov strip corrections, with the
//! correlated-errors covariance, for measuring what the covariance costs as the unknowns grow
//! (issue 17): wall time of the run, of its covariance, and peak memory.
//!
//! ```sh
//! # strips, strip components (1–6), knots per strip, plane points, tie planes, τ (s)
//! /usr/bin/time -v cargo run --release --example big_adjustment -- 100 6 30 1000000 20000 60
//! ```

use std::time::Instant;

use rigor::adjust::gauss_helmert::{CpuAccumulator, Settings, adjust};
use rigor::adjust::synthetic::GaussMarkovBlock;
use rigor::adjust::unknowns::STRIP;

fn main() -> anyhow::Result<()> {
    let args: Vec<f64> = std::env::args()
        .skip(1)
        .map(|a| a.parse::<f64>())
        .collect::<Result<_, _>>()?;
    let [strips, kinds, knots, points, planes, tau] = args[..] else {
        anyhow::bail!("usage: big_adjustment STRIPS KINDS KNOTS POINTS PLANES TAU_S");
    };
    let (strips, kinds, knots) = (strips as usize, kinds as usize, knots as usize);
    let clock = Instant::now();
    let names: Vec<&str> = ["range_offset", "scan_angle_offset", "boresight_x"]
        .iter()
        .chain(STRIP.iter().take(kinds))
        .copied()
        .collect();
    let GaussMarkovBlock {
        set,
        sensor,
        unknowns,
    } = GaussMarkovBlock::new(
        (points as usize, planes as usize, strips),
        knots,
        &names,
        tau,
        1,
    )?;
    eprintln!(
        "{} unknowns, {} points, {} planes: built in {:.1} s",
        unknowns.len(),
        set.points.len(),
        set.planes.len(),
        clock.elapsed().as_secs_f64()
    );
    let settings = Settings {
        max_iterations: 1,
        trajectory_correlation_s: tau,
        ..Settings::default()
    };
    let clock = Instant::now();
    // The last iteration's end (its solve and σ), before the covariance.
    let iterated = std::cell::Cell::new(0.0);
    let progress = |_: usize, _: f64| iterated.set(clock.elapsed().as_secs_f64());
    let s = adjust(
        &set,
        &sensor,
        &unknowns,
        &settings,
        &mut CpuAccumulator,
        &progress,
    )?;
    let total = clock.elapsed().as_secs_f64();
    let sigma: Vec<f64> = (0..unknowns.len()).map(|i| s.sigma(i)).collect();
    eprintln!(
        "adjustment {total:.1} s: iterations {:.1} s, covariance {:.1} s; σ of unknowns 0, {}, {}: {:.3e} {:.3e} {:.3e}",
        iterated.get(),
        s.seconds_covariance,
        unknowns.len() / 2,
        unknowns.len() - 1,
        sigma[0],
        sigma[unknowns.len() / 2],
        sigma[unknowns.len() - 1]
    );
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    if let Some(line) = status.lines().find(|l| l.starts_with("VmHWM")) {
        eprintln!("peak {line}");
    }
    Ok(())
}
