//! Lab calibration against simulated lab data with known truth: the injected range offset and
//! scan-angle offset and scale of the simulator's configuration (never the code under test)
//! are the expected values, and the σ must be honest over many seeds.

use std::process::Command;

use rigor::calibrate::{range, scanner};
use rigor::sensor::Sensor;
use rigor::simulate::lab::{LabConfig, range_targets_csv, scanner_angles_csv};
use rigor::simulate::{SimConfig, Simulation};

use super::common::rigor_bin;

/// The demo preset's true sensor and the injected values (from the configuration itself).
fn truth() -> (Sensor, f64, f64, f64, f64) {
    let cfg = SimConfig::preset("demo").unwrap();
    let e = cfg.errors.clone();
    let sim = Simulation::new(cfg.clone()).unwrap();
    (
        sim.truth,
        e.range_offset_m,
        e.scan_angle_offset_deg,
        e.scan_angle_scale,
        cfg.scanner.fov_deg,
    )
}

fn calibrate_seed(
    truth: &Sensor,
    fov: f64,
    seed: u64,
) -> (range::RangeCalibration, scanner::ScannerCalibration) {
    let d = tempfile::tempdir().unwrap();
    let lab = LabConfig::typical(seed, fov);
    let rp = d.path().join("range_targets.csv");
    let ap = d.path().join("scanner_angles.csv");
    std::fs::write(&rp, range_targets_csv(truth, &lab)).unwrap();
    std::fs::write(&ap, scanner_angles_csv(truth, &lab)).unwrap();
    let r = range::calibrate(&rp, &range::read_targets(&rp).unwrap(), false).unwrap();
    let s =
        scanner::calibrate(&ap, &scanner::read_angles(&ap).unwrap(), truth.angle_factor).unwrap();
    (r, s)
}

#[test]
fn lab_calibration_recovers_the_injected_values_within_3_sigma() {
    let (truth, dr, d0, ds, fov) = truth();
    let (r, s) = calibrate_seed(&truth, fov, 1);
    let e = r.range_offset();
    assert!(
        (e.value - dr).abs() < 3.0 * e.sigma,
        "Δr {} ± {} vs {dr}",
        e.value,
        e.sigma
    );
    // The noise is 2 cm + 10 ppm over 120 shots: σ(Δr) ≈ 2 mm.
    assert!(e.sigma > 0.5e-3 && e.sigma < 4e-3, "σ(Δr) {}", e.sigma);
    let (o, k) = (s.offset(), s.scale());
    assert!(
        (o.value - d0).abs() < 3.0 * o.sigma,
        "ΔΘ {} ± {} vs {d0}",
        o.value,
        o.sigma
    );
    assert!(
        (k.value - ds).abs() < 3.0 * k.sigma,
        "Δs {} ± {} vs {ds}",
        k.value,
        k.sigma
    );
    // Significant: the calibration sees the injected values.
    assert!(o.value / o.sigma > 5.0 && k.value / k.sigma > 3.0);
    // The claimed σ of the recorded angle (0.001°) comes back as σ̂0.
    assert!(
        (s.fit.sigma0 / 0.001 - 1.0).abs() < 0.15,
        "σ̂0 {}",
        s.fit.sigma0
    );
    // A range scale, estimated for diagnosis, is zero within its σ (the model has none).
    let rp = tempfile::tempdir().unwrap();
    let p = rp.path().join("t.csv");
    std::fs::write(&p, range_targets_csv(&truth, &LabConfig::typical(1, fov))).unwrap();
    let rs = range::calibrate(&p, &range::read_targets(&p).unwrap(), true).unwrap();
    let m = &rs.fit.parameters[1];
    assert!(
        m.value.abs() < 3.0 * m.sigma,
        "scale {} ± {}",
        m.value,
        m.sigma
    );
}

#[test]
fn lab_calibration_sigmas_are_honest_over_seeds() {
    let (truth, dr, d0, ds, fov) = truth();
    let n = 60;
    let mut z2 = [0.0; 3];
    for seed in 0..n {
        let (r, s) = calibrate_seed(&truth, fov, 1000 + seed);
        let z = [
            (r.range_offset().value - dr) / r.range_offset().sigma,
            (s.offset().value - d0) / s.offset().sigma,
            (s.scale().value - ds) / s.scale().sigma,
        ];
        for k in 0..3 {
            z2[k] += z[k] * z[k] / n as f64;
        }
    }
    // mean z² is χ²₆₀/60: 99 % of draws lie in [0.60, 1.47].
    for (k, name) in ["Δr", "ΔΘ", "Δs"].iter().enumerate() {
        assert!(
            (0.55..1.55).contains(&z2[k]),
            "{name}: mean (error/σ)² = {} over {n} seeds",
            z2[k]
        );
    }
}

#[test]
fn calibrate_cli_writes_a_sensor_and_refuses_bad_files() {
    let (truth, dr, d0, ds, fov) = truth();
    let d = tempfile::tempdir().unwrap();
    let p = d.path();
    let lab = LabConfig::typical(7, fov);
    std::fs::write(p.join("range.csv"), range_targets_csv(&truth, &lab)).unwrap();
    std::fs::write(p.join("angles.csv"), scanner_angles_csv(&truth, &lab)).unwrap();
    // A nominal sensor (zero calibration) to start from.
    let nominal = Sensor {
        range_offset: 0.0,
        scan_angle_offset: 0.0,
        scan_angle_scale: 0.0,
        ..truth.clone()
    };
    nominal.save(&p.join("sensor.toml")).unwrap();
    let run = |args: &[&str]| {
        Command::new(rigor_bin())
            .current_dir(p)
            .args(args)
            .output()
            .unwrap()
    };
    let o = run(&[
        "calibrate",
        "range",
        "--targets",
        "range.csv",
        "--sensor",
        "sensor.toml",
        "--write",
        "s1.toml",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = run(&[
        "calibrate",
        "scanner",
        "--angles",
        "angles.csv",
        "--sensor",
        "s1.toml",
        "--write",
        "s2.toml",
        "--plot",
        "angles.png",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = Sensor::load(&p.join("s2.toml")).unwrap();
    let st = &s.stochastic;
    assert!((s.range_offset - dr).abs() < 3.0 * st.range_offset && st.range_offset > 0.0);
    let (o_deg, so_deg) = (
        s.scan_angle_offset.to_degrees(),
        st.scan_angle_offset.to_degrees(),
    );
    assert!((o_deg - d0).abs() < 3.0 * so_deg && so_deg > 0.0);
    assert!((s.scan_angle_scale - ds).abs() < 3.0 * st.scan_angle_scale);
    // Everything else is the starting sensor's.
    assert_eq!(s.boresight, nominal.boresight);
    assert_eq!(s.lever_arm, nominal.lever_arm);
    for png in ["range_residuals.png", "angles.png"] {
        let len = std::fs::metadata(p.join(png)).unwrap().len();
        assert!(len > 10_000, "{png}: {len} bytes");
    }
    // Bad input: exit 2, the message names the file, the line and the field; no panic.
    std::fs::write(
        p.join("one.csv"),
        "target_id,true_distance_m,measured_range_m\nT1,50.0,49.97\n",
    )
    .unwrap();
    std::fs::write(
        p.join("nan.csv"),
        "target_id,true_distance_m,measured_range_m\nT1,50.0,49.97\nT2,60.0,nan\n",
    )
    .unwrap();
    std::fs::write(
        p.join("dup.csv"),
        "true_angle_deg,measured_angle_deg\n10,5.001\n-10,-4.999\n12,5.001\n",
    )
    .unwrap();
    for (args, want) in [
        (
            vec!["calibrate", "range", "--targets", "one.csv"],
            vec!["one.csv", "1 observation"],
        ),
        (
            vec!["calibrate", "range", "--targets", "nan.csv"],
            vec!["nan.csv", "line 3", "measured_range_m"],
        ),
        (
            vec![
                "calibrate",
                "scanner",
                "--angles",
                "dup.csv",
                "--angle-factor",
                "2",
            ],
            vec!["dup.csv", "line 4", "measured_angle_deg", "line 2"],
        ),
        (
            vec!["calibrate", "scanner", "--angles", "angles.csv"],
            vec!["--angle-factor"],
        ),
        (
            vec![
                "calibrate",
                "range",
                "--targets",
                "range.csv",
                "--scale",
                "--sensor",
                "sensor.toml",
                "--write",
                "x.toml",
            ],
            vec!["no range scale"],
        ),
    ] {
        let o = run(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        for w in want {
            assert!(err.contains(w), "{args:?}: '{w}' not in {err}");
        }
        assert!(!err.contains("panicked"), "{err}");
    }
    assert!(!p.join("x.toml").exists());
}
