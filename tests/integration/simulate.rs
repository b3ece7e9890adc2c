//! The simulator against the georeferencer: with exact observations and the true parameters
//! the georeferenced points are the ray-cast hits; with noise, their scatter about the truth
//! is what the propagated covariance says; and the CLI's bad input.

use std::path::Path;
use std::process::Command;

use rigor::frames::{Mat3, Vec3};
use rigor::georef::cpu::SigmaModel;
use rigor::georef::{GeorefPoint, georeference_par};
use rigor::observations::{ObservationReader, Pulse};
use rigor::sensor::Sensor;
use rigor::simulate::output::read_true_points;
use rigor::simulate::scene::NO_PLANE;
use rigor::simulate::{SimConfig, Simulation, TruePoint, write_block};
use rigor::trajectory::Trajectory;

use super::common::rigor_bin;

/// A short strip, small scene, every kind of object.
fn small() -> SimConfig {
    let mut c = SimConfig::preset("strip").unwrap();
    c.site.size_m = [500.0, 500.0];
    c.flight.length_m = 300.0;
    c.scanner.pulse_rate_hz = 20_000.0;
    c.scene.buildings = 20;
    c.scene.trees = 80;
    c.output.true_points_binary = true;
    c
}

fn read_pulses(path: &Path) -> Vec<Pulse> {
    let mut r = ObservationReader::open(path).unwrap();
    let mut out = Vec::new();
    while r.read_chunk(&mut out, 1 << 16).unwrap() > 0 {}
    out
}

/// Simulates `cfg` into a temporary folder; georeferences strip L01 with the given sensor and
/// trajectory files (relative to the folder), with covariance when `sigma`.
fn simulate_and_georef(
    cfg: SimConfig,
    sensor: &str,
    trajectory: &str,
    accuracy: Option<&str>,
    sigma: bool,
) -> (Vec<GeorefPoint>, Vec<TruePoint>, Vec<Pulse>, Simulation) {
    let dir = tempfile::tempdir().unwrap();
    let sim = Simulation::new(cfg).unwrap();
    write_block(&sim, dir.path(), &|_, _, _| {}).unwrap();
    let p = dir.path();
    let sensor = Sensor::load(&p.join(sensor)).unwrap();
    let traj = Trajectory::load(
        &p.join(trajectory),
        accuracy.map(|a| p.join(a)).as_deref(),
        None,
    )
    .unwrap();
    let pulses = read_pulses(&p.join("L01.obs"));
    let truth = read_true_points(&p.join("truth/L01_points.bin")).unwrap();
    assert_eq!(pulses.len(), truth.len());
    let sm = SigmaModel::from_sensor(&sensor);
    let mut out = vec![GeorefPoint::default(); pulses.len()];
    let outside = georeference_par(
        &sensor.model(),
        sigma.then_some(&sm),
        &traj.interpolator(),
        &pulses,
        &mut out,
    );
    assert_eq!(outside, 0);
    (out, truth, pulses, sim)
}

#[test]
fn exact_observations_and_true_parameters_reproduce_the_hits() {
    let mut cfg = small();
    cfg.noise.enabled = false;
    let (pts, truth, pulses, _) = simulate_and_georef(
        cfg.clone(),
        "truth/sensor.toml",
        "truth/L01.out",
        None,
        false,
    );
    assert!(pulses.len() > 100_000);
    let multi = pulses.iter().filter(|p| p.number_of_returns > 1).count();
    assert!(multi > 1000, "vegetation gives multiple returns: {multi}");
    let worst = pts
        .iter()
        .zip(&truth)
        .map(|(g, t)| (Vec3::from(g.ecef) - Vec3::from(t.ecef)).norm())
        .fold(0.0, f64::max);
    eprintln!("exact simulation: worst |georef − hit| = {:.3e} m", worst);
    assert!(worst < 1e-4, "worst difference {worst} m");
    // The files the user gets (nominal sensor, believed trajectory) are off by the injected
    // errors: centimetres to decimetres, so this comparison can fail.
    let (pts, truth, _, _) = simulate_and_georef(cfg, "sensor.toml", "L01.out", None, false);
    let mean = pts
        .iter()
        .zip(&truth)
        .map(|(g, t)| (Vec3::from(g.ecef) - Vec3::from(t.ecef)).norm())
        .sum::<f64>()
        / pts.len() as f64;
    assert!(mean > 0.02, "the injected errors must show: mean {mean} m");
}

/// Standard deviation of normalised residuals along the local east, north, up axes, on the
/// flat ground plane (up only) and along the normals of sloped roofs.
#[test]
fn noise_scatter_matches_the_propagated_covariance() {
    let mut cfg = small();
    // No systematic errors: what remains is noise, which the covariance must describe.
    cfg.errors.boresight_deg = [0.0; 3];
    cfg.errors.range_offset_m = 0.0;
    cfg.errors.scan_angle_offset_deg = 0.0;
    cfg.errors.scan_angle_scale = 0.0;
    cfg.errors.strip_position_m = [0.0; 3];
    cfg.errors.strip_attitude_deg = [0.0; 3];
    // Short-correlated trajectory errors at 1 kHz over a 40 s strip: about 4000 independent
    // trajectory errors, and linear interpolation between strongly correlated epochs keeps
    // their variance (within 1 %). The ground is flat everywhere (one plane), so its height
    // residuals sample the whole strip too.
    cfg.flight.trajectory_rate_hz = 1000.0;
    cfg.noise.correlation_time_s = 0.01;
    cfg.flight.length_m = 2400.0;
    cfg.site.size_m = [600.0, 2600.0];
    cfg.flight.course_deg = 0.0;
    cfg.scene.rolling_amplitude_m = 0.0;
    cfg.scene.buildings = 300;
    cfg.scanner.pulse_rate_hz = 10_000.0;
    let (pts, truth, _, sim) =
        simulate_and_georef(cfg, "sensor.toml", "L01.out", Some("L01.smrmsg"), true);
    let r = sim.frame.r_enu;
    let mut sum = [0.0f64; 3];
    let (mut flat, mut flat_n) = (0.0, 0usize);
    let (mut slope, mut slope_n) = (0.0, 0usize);
    for (g, t) in pts.iter().zip(&truth) {
        let d = r * (Vec3::from(g.ecef) - Vec3::from(t.ecef));
        let c: Mat3 = r * g.covariance() * r.transpose();
        for k in 0..3 {
            sum[k] += d[k] * d[k] / c[(k, k)];
        }
        if t.plane == NO_PLANE {
            continue;
        }
        let plane = &sim.scene.planes[t.plane as usize];
        let n = Vec3::from(plane.normal);
        let local = sim.frame.to_local(&Vec3::from(g.ecef));
        let res = n.dot(&local) - plane.d;
        let var = (n.transpose() * c * n)[0];
        if plane.kind == "ground" {
            flat += res * res / var;
            flat_n += 1;
        } else if plane.kind.starts_with("roof_") && plane.slope_deg > 10.0 {
            slope += res * res / var;
            slope_n += 1;
        }
    }
    let n = pts.len() as f64;
    let ratio = sum.map(|s| (s / n).sqrt());
    let flat_ratio = (flat / flat_n as f64).sqrt();
    let slope_ratio = (slope / slope_n as f64).sqrt();
    eprintln!(
        "scatter / propagated σ: east {:.4}, north {:.4}, up {:.4}; flat ground (n={flat_n}) {:.4}; roofs > 10° (n={slope_n}) {:.4}",
        ratio[0], ratio[1], ratio[2], flat_ratio, slope_ratio
    );
    for (axis, q) in ["east", "north", "up"].iter().zip(ratio) {
        assert!((q - 1.0).abs() < 0.05, "{axis}: scatter/σ = {q}");
    }
    assert!(flat_n > 5000 && slope_n > 2000, "{flat_n} {slope_n}");
    assert!((flat_ratio - 1.0).abs() < 0.05, "flat ground: {flat_ratio}");
    assert!(
        (slope_ratio - 1.0).abs() < 0.05,
        "sloped roofs: {slope_ratio}"
    );
}

#[test]
fn same_seed_same_files_and_every_output_is_there() {
    let mut cfg = small();
    cfg.flight.length_m = 60.0;
    cfg.flight.strips = 2;
    cfg.flight.cross_strips = 1;
    cfg.output.csv = true;
    let run = || {
        let dir = tempfile::tempdir().unwrap();
        let sim = Simulation::new(cfg.clone()).unwrap();
        write_block(&sim, dir.path(), &|_, _, _| {}).unwrap();
        dir
    };
    let (a, b) = (run(), run());
    for f in [
        "L01.out",
        "L02.smrmsg",
        "L03.obs",
        "L03.csv",
        "sensor.toml",
        "project.toml",
        "truth.json",
        "planes.json",
        "control_points.csv",
        "control_planes.csv",
        "control_outlines.csv",
        "sim.toml",
        "truth/sensor.toml",
        "truth/L02.out",
        "truth/L03_points.las",
        "truth/L01_points.bin",
    ] {
        let (x, y) = (a.path().join(f), b.path().join(f));
        assert_eq!(
            std::fs::read(&x).unwrap(),
            std::fs::read(&y).unwrap(),
            "{f}"
        );
    }
    // The CSV and binary observations hold the same records.
    let (bin, csv) = (
        read_pulses(&a.path().join("L02.obs")),
        read_pulses(&a.path().join("L02.csv")),
    );
    assert_eq!(bin, csv);
    // sim.toml reads back to the same configuration.
    assert_eq!(SimConfig::load(&a.path().join("sim.toml")).unwrap(), cfg);
}

#[test]
fn bad_sim_toml_is_bad_input_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("sim.toml");
    let simulate = |text: &str| {
        std::fs::write(&cfg, text).unwrap();
        let o = Command::new(rigor_bin())
            .args(["simulate", "--config"])
            .arg(&cfg)
            .arg("-o")
            .arg(dir.path().join("out"))
            .output()
            .unwrap();
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    let (code, err) = simulate("[scanner]\npulse_rate_hz = -5\n");
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("scanner.pulse_rate_hz"), "{err}");
    let (code, err) = simulate("[flight]\nstrip = 3\n");
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("strip"), "{err}");
    let o = Command::new(rigor_bin())
        .args(["simulate", "--preset", "huge", "-o"])
        .arg(dir.path().join("out"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("block6"));
}

#[test]
fn demo_simulates_and_georeferences_every_strip() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = small();
    cfg.flight.length_m = 60.0;
    cfg.flight.strips = 2;
    let toml = dir.path().join("sim.toml");
    std::fs::write(&toml, cfg.to_toml()).unwrap();
    let out = dir.path().join("demo");
    let o = Command::new(rigor_bin())
        .args(["demo", "--config"])
        .arg(&toml)
        .arg("-o")
        .arg(&out)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    for f in [
        "out/L01.laz",
        "out/L02.laz",
        "truth/L02_points.las",
        "project.toml",
    ] {
        assert!(out.join(f).is_file(), "{f} missing; stdout: {text}");
    }
    assert!(text.contains("Where to look"), "{text}");
    let info = rigor::io::las::read_info(&out.join("out/L02.laz")).unwrap();
    assert_eq!(info.point_format, 6);
}
