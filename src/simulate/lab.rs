//! Simulated lab calibration data from a true sensor: range shots at targets on a baseline
//! and encoder readings at known beam angles (the inputs of `rigor calibrate`).
//!
//! - Range: targets at `distances_m`, `shots` each; the recorded range is what the true model
//!   inverts to: r_obs = true distance − Δr, plus noise σ_r = a + b·r (the sensor's
//!   `[stochastic]` range values).
//! - Angles: true beam angles θ at `angles_deg`, `shots` each; the encoder reads
//!   Θ_obs = (θ/k − ΔΘ)/(1 + Δs), plus noise σ_Θ (the sensor's recorded-angle σ).
//!
//! Seeded: the same seed gives the same files, byte for byte.

use std::fmt::Write as _;
use std::path::Path;

use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;

use crate::Result;
use crate::io::atomic::write_atomic;
use crate::sensor::Sensor;

/// What the lab measures.
#[derive(Debug, Clone, PartialEq)]
pub struct LabConfig {
    pub seed: u64,
    /// True distances of the baseline targets (m).
    pub distances_m: Vec<f64>,
    /// Shots per target.
    pub range_shots: usize,
    /// True beam angles θ (degrees).
    pub angles_deg: Vec<f64>,
    /// Readings per angle.
    pub angle_shots: usize,
    /// No noise at all (exact data).
    pub noise: bool,
}

impl LabConfig {
    /// A typical lab: 12 targets from 5 to 300 m, 10 shots each; 41 beam angles across
    /// `fov_deg`, 10 readings each.
    pub fn typical(seed: u64, fov_deg: f64) -> LabConfig {
        let half = fov_deg / 2.0;
        LabConfig {
            seed,
            distances_m: vec![
                5.0, 10.0, 20.0, 35.0, 50.0, 75.0, 100.0, 130.0, 160.0, 200.0, 250.0, 300.0,
            ],
            range_shots: 10,
            angles_deg: (0..41).map(|i| -half + half * i as f64 / 20.0).collect(),
            angle_shots: 10,
            noise: true,
        }
    }
}

fn csv_f64(v: f64) -> String {
    // Shortest round-trip representation.
    format!("{v}")
}

/// The range targets CSV text (`target_id,true_distance_m,measured_range_m`).
pub fn range_targets_csv(truth: &Sensor, cfg: &LabConfig) -> String {
    let mut rng = SmallRng::seed_from_u64(cfg.seed ^ 0x1AB_0001);
    let mut s = String::from("target_id,true_distance_m,measured_range_m\n");
    for (i, &d) in cfg.distances_m.iter().enumerate() {
        for _ in 0..cfg.range_shots {
            let sigma = truth.stochastic.sigma_range(d);
            let e: f64 = if cfg.noise {
                sigma * rng.sample::<f64, _>(StandardNormal)
            } else {
                0.0
            };
            let r = d - truth.range_offset + e;
            // Millimetre-and-better resolution, as a lab instrument records it.
            let r = (r * 1e5).round() / 1e5;
            let _ = writeln!(s, "T{:02},{},{}", i + 1, csv_f64(d), csv_f64(r));
        }
    }
    s
}

/// The scanner angles CSV text (`true_angle_deg,measured_angle_deg`).
pub fn scanner_angles_csv(truth: &Sensor, cfg: &LabConfig) -> String {
    let mut rng = SmallRng::seed_from_u64(cfg.seed ^ 0x1AB_0002);
    let k = truth.angle_factor;
    let d0 = truth.scan_angle_offset.to_degrees();
    let sigma = truth.stochastic.scan_angle.to_degrees();
    let mut s = String::from("true_angle_deg,measured_angle_deg\n");
    for &theta in &cfg.angles_deg {
        for _ in 0..cfg.angle_shots {
            let e: f64 = if cfg.noise {
                sigma * rng.sample::<f64, _>(StandardNormal)
            } else {
                0.0
            };
            let m = (theta / k - d0) / (1.0 + truth.scan_angle_scale) + e;
            let m = (m * 1e7).round() / 1e7;
            let _ = writeln!(s, "{},{}", csv_f64(theta), csv_f64(m));
        }
    }
    s
}

/// Writes `dir/lab/range_targets.csv` and `dir/lab/scanner_angles.csv`.
pub fn write_lab(truth: &Sensor, cfg: &LabConfig, dir: &Path) -> Result<()> {
    let lab = dir.join("lab");
    crate::io::journal::create_dir_all(&lab)?;
    write_atomic(
        &lab.join("range_targets.csv"),
        range_targets_csv(truth, cfg).as_bytes(),
    )?;
    write_atomic(
        &lab.join("scanner_angles.csv"),
        scanner_angles_csv(truth, cfg).as_bytes(),
    )
}
