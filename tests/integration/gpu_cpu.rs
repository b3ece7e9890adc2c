//! The GPU kernel and its f32 CPU twin against the f64 CPU reference: coordinates within 1 mm,
//! σ within 0.1 %, pulses outside the trajectory flagged exactly alike. GPU tests run on any
//! adapter (lavapipe in CI); without one they skip loudly, or fail under RIGOR_REQUIRE_GPU=1.

use std::path::Path;
use std::process::Command;

use rigor::georef::twin::{self, Host};
use rigor::georef::{GeorefPoint, cpu::SigmaModel, georeference_par};
use rigor::gpu::{GpuGeoreferencer, gpu_for_tests};
use rigor::observations::Pulse;
use rigor::sensor::Sensor;
use rigor::simulate::flat::FlatLine;
use rigor::trajectory::{Accuracy, Trajectory, sbet};

use super::common::{rigor_bin, write_binary};

/// Boresight, lever arm and calibration offsets, with parameter σ so the parameter terms are
/// exercised too.
const SENSOR: &str = "[scanner]\nangle_factor = 2.0\nrange_offset_m = 0.02\nscan_angle_offset_deg = 0.003\nscan_angle_scale = 4e-5\n[mounting]\nboresight_deg = [0.05, -0.03, 0.12]\nlever_arm_m = [0.2, -0.1, -0.8]\n[stochastic]\nrange_m = 0.02\nrange_ppm = 10.0\nboresight_deg = [0.001, 0.001, 0.002]\nlever_arm_m = [0.01, 0.01, 0.02]\n";

/// Coordinates: 1 mm (3-D distance); σ: 0.1 % of each axis' σ.
const MAX_DISTANCE_M: f64 = 1e-3;
const MAX_SIGMA_REL: f64 = 1e-3;

struct Case {
    sensor: Sensor,
    trajectory: Trajectory,
    pulses: Vec<Pulse>,
    outside: usize,
}

/// ≥ 1 M pulses at 2000 m over the ellipsoid, beams ±30° (±15° recorded, mirror), heading from
/// 355° through north,
/// a trajectory accuracy table at 1 Hz, a count that is no multiple of the workgroup size, and
/// pulses before, after and between (a NaN-free gap is not possible in a line) the trajectory.
fn case() -> Case {
    let sensor = Sensor::from_toml(SENSOR).unwrap();
    let mut line = FlatLine::typical(2.6);
    line.height = 2000.0;
    line.half_amplitude = 15f64.to_radians();
    line.heading = 37f64.to_radians();
    line.roll = 0.02;
    line.pitch = -0.01;
    let epochs = line.trajectory();
    let n = 1_000_000 + 37;
    let mut pulses = line.pulses(&sensor, &epochs, 0, n);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("l.out");
    sbet::write(&path, epochs.iter().cloned()).unwrap();
    let mut trajectory = Trajectory::load(&path, None, None).unwrap();
    let (t0, t1) = trajectory.span();
    // Attitude that moves (a turn through north stored wrapped to [0, 2π), roll and pitch
    // oscillating), so every small rotation of the kernel matters; the pulses then no longer
    // end on the ellipsoid, which this comparison does not need.
    for i in 0..trajectory.len() {
        let dt = trajectory.time[i] - t0;
        trajectory.roll[i] += 0.05 * (dt * 2.1).sin();
        trajectory.pitch[i] += 0.03 * (dt * 1.3).cos();
        trajectory.heading[i] = (6.2 + 0.08 * dt).rem_euclid(std::f64::consts::TAU);
    }
    let secs = (t1 - t0).ceil() as usize;
    trajectory.accuracy = Some(Accuracy {
        time: (0..=secs).map(|i| t0 + i as f64).collect(),
        position: (0..=secs)
            .map(|i| [0.03 + 0.01 * i as f64, 0.04, 0.06 + 0.005 * i as f64])
            .collect(),
        attitude: (0..=secs)
            .map(|i| [8e-5, 9e-5 + 1e-5 * i as f64, 3e-4])
            .collect(),
    });
    // Outside: exactly one ulp before the start and after the end, and far away.
    let template = pulses[0];
    let outside_times = [t0.next_down(), t1.next_up(), t0 - 10.0, t1 + 1e5];
    for (k, t) in outside_times.iter().enumerate() {
        let at = [0, n as usize, 500_000, 123][k];
        pulses.insert(
            at,
            Pulse {
                time: *t,
                ..template
            },
        );
    }
    // Exactly at the ends: inside.
    pulses.push(Pulse {
        time: t1,
        ..template
    });
    pulses.insert(
        7,
        Pulse {
            time: t0,
            ..template
        },
    );
    Case {
        sensor,
        trajectory,
        pulses,
        outside: outside_times.len(),
    }
}

fn reference(c: &Case, sigma: &SigmaModel) -> (Vec<GeorefPoint>, u64) {
    let mut out = vec![GeorefPoint::default(); c.pulses.len()];
    let missed = georeference_par(
        &c.sensor.model(),
        Some(sigma),
        &c.trajectory.interpolator(),
        &c.pulses,
        &mut out,
    );
    (out, missed)
}

/// Compares with the reference; prints and returns (max, RMS) distance (m) and max σ ratio
/// error.
fn compare(what: &str, want: &[GeorefPoint], got: &[GeorefPoint]) -> (f64, f64, f64) {
    assert_eq!(want.len(), got.len());
    let (mut max, mut sum2, mut n, mut worst_sigma) = (0.0f64, 0.0, 0usize, 0.0f64);
    for (i, (a, b)) in want.iter().zip(got).enumerate() {
        assert_eq!(a.valid, b.valid, "{what}: validity differs at pulse {i}");
        if !a.valid {
            assert_eq!(
                *b,
                GeorefPoint::default(),
                "{what}: invalid pulse {i} not cleared"
            );
            continue;
        }
        let d2: f64 = (0..3).map(|k| (a.ecef[k] - b.ecef[k]).powi(2)).sum();
        max = max.max(d2.sqrt());
        sum2 += d2;
        n += 1;
        assert!(
            (a.beam_angle - b.beam_angle).abs() < 1e-12,
            "{what}: beam angle at {i}"
        );
        for k in [0, 3, 5] {
            let (sa, sb) = (a.cov[k].sqrt(), b.cov[k].sqrt());
            worst_sigma = worst_sigma.max((sa - sb).abs() / sa);
        }
    }
    let rms = (sum2 / n.max(1) as f64).sqrt();
    println!(
        "{what}: {n} points, max {:.4} mm, RMS {:.4} mm, σ max relative {:.2e}",
        max * 1e3,
        rms * 1e3,
        worst_sigma
    );
    (max, rms, worst_sigma)
}

fn assert_close(what: &str, want: &[GeorefPoint], got: &[GeorefPoint]) {
    let (max, _, sigma) = compare(what, want, got);
    assert!(max <= MAX_DISTANCE_M, "{what}: {:.4} mm > 1 mm", max * 1e3);
    assert!(
        sigma <= MAX_SIGMA_REL,
        "{what}: σ off by {sigma:.2e} > 0.1 %"
    );
}

#[test]
fn twin_matches_the_f64_reference() {
    let c = case();
    let sigma = SigmaModel::from_sensor(&c.sensor);
    let (want, missed) = reference(&c, &sigma);
    assert_eq!(missed as usize, c.outside);
    let host = Host::new(&c.sensor.model(), Some(&sigma), &c.trajectory);
    let mut got = vec![GeorefPoint::default(); c.pulses.len()];
    // Small chunks, so the strip crosses many chunk origins.
    let missed = twin::georeference_par(&host, &c.pulses, &mut got, 10_000);
    assert_eq!(missed as usize, c.outside);
    assert_close("twin (f32 CPU) vs f64 reference", &want, &got);
    // Without covariance: same points.
    let host = Host::new(&c.sensor.model(), None, &c.trajectory);
    let mut plain = vec![GeorefPoint::default(); c.pulses.len()];
    twin::georeference_par(&host, &c.pulses, &mut plain, 1 << 16);
    for (a, b) in got.iter().zip(&plain) {
        assert_eq!(a.valid, b.valid);
        assert!((0..3).all(|k| (a.ecef[k] - b.ecef[k]).abs() < 1e-3));
        assert_eq!(b.cov, [0.0; 6]);
    }
}

#[test]
fn georeference_gpu_matches_cpu() {
    let Some(gpu) = gpu_for_tests("georeference_gpu_matches_cpu") else {
        return;
    };
    println!("adapter: {} ({:?})", gpu.info.name, gpu.info.backend);
    let c = case();
    let sigma = SigmaModel::from_sensor(&c.sensor);
    let (want, _) = reference(&c, &sigma);
    let host = Host::new(&c.sensor.model(), Some(&sigma), &c.trajectory);
    // 16 Ki pulses per chunk: the strip crosses 62 chunks and both slots many times.
    let mut g = GpuGeoreferencer::new(gpu, 1 << 14).unwrap();
    let mut got = vec![GeorefPoint::default(); c.pulses.len()];
    let missed = g.run(&host, &c.pulses, &mut got).unwrap();
    assert!(g.stats.chunks > 60, "{} chunks", g.stats.chunks);
    assert_eq!(missed as usize, c.outside);
    assert_close("GPU vs f64 reference", &want, &got);
    // The twin gives the GPU's answer to f32 rounding.
    let mut twin_out = vec![GeorefPoint::default(); c.pulses.len()];
    twin::georeference_par(&host, &c.pulses, &mut twin_out, g.chunk());
    let (max, _, _) = compare("GPU vs twin", &twin_out, &got);
    assert!(max < 0.5e-3, "GPU and twin differ by {:.4} mm", max * 1e3);

    // Without covariance.
    let plain_host = Host::new(&c.sensor.model(), None, &c.trajectory);
    let mut plain = vec![GeorefPoint::default(); c.pulses.len()];
    g.run(&plain_host, &c.pulses, &mut plain).unwrap();
    let mut want_plain = vec![GeorefPoint::default(); c.pulses.len()];
    georeference_par(
        &c.sensor.model(),
        None,
        &c.trajectory.interpolator(),
        &c.pulses,
        &mut want_plain,
    );
    let (max, _, _) = compare("GPU vs f64 reference, no covariance", &want_plain, &plain);
    assert!(max <= MAX_DISTANCE_M);

    // Empty input, one pulse, a count not a multiple of 64, all outside.
    let mut none: Vec<GeorefPoint> = Vec::new();
    assert_eq!(g.run(&host, &[], &mut none).unwrap(), 0);
    for n in [1usize, 63, 65, 1000] {
        let p = &c.pulses[10..10 + n];
        let mut out = vec![GeorefPoint::default(); n];
        g.run(&host, p, &mut out).unwrap();
        assert_close(&format!("GPU, {n} pulses"), &want[10..10 + n], &out);
    }
    let far: Vec<Pulse> = c.pulses[..100]
        .iter()
        .map(|p| Pulse {
            time: p.time + 1e6,
            ..*p
        })
        .collect();
    let mut out = vec![GeorefPoint::default(); far.len()];
    assert_eq!(g.run(&host, &far, &mut out).unwrap(), 100);
    assert!(out.iter().all(|p| !p.valid));
}

/// The same LAS from `--device gpu` as from `--device cpu`: every coordinate within one LAS
/// unit (1 mm; both round to the 1 mm grid), σ extra bytes within 0.1 %.
#[test]
fn georef_device_gpu_writes_the_same_las_as_cpu() {
    if gpu_for_tests("georef_device_gpu_writes_the_same_las_as_cpu").is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let sensor = Sensor::from_toml(SENSOR).unwrap();
    let mut line = FlatLine::typical(0.8);
    line.height = 2000.0;
    line.half_amplitude = 15f64.to_radians();
    let epochs = line.trajectory();
    let pulses = line.pulses(&sensor, &epochs, 0, line.pulse_count());
    let sbet_path = dir.path().join("l.out");
    sbet::write(&sbet_path, epochs.iter().cloned()).unwrap();
    let obs = dir.path().join("l.obs");
    write_binary(&obs, &pulses);
    let sensor_path = dir.path().join("sensor.toml");
    std::fs::write(&sensor_path, SENSOR).unwrap();
    let run = |device: &str, out: &Path| {
        let o = Command::new(rigor_bin())
            .args(["georef", "--trajectory"])
            .arg(&sbet_path)
            .arg("--observations")
            .arg(&obs)
            .arg("--sensor")
            .arg(&sensor_path)
            .args(["--crs", "utm", "--device", device, "-o"])
            .arg(out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    let (a, b) = (dir.path().join("cpu.las"), dir.path().join("gpu.las"));
    run("cpu", &a);
    run("gpu", &b);
    let (pa, ea) = rigor::io::las::read_points(&a).unwrap();
    let (pb, eb) = rigor::io::las::read_points(&b).unwrap();
    assert_eq!(pa.len(), pulses.len());
    assert_eq!(pa.len(), pb.len());
    let mut worst = 0.0f64;
    for (p, q) in pa.iter().zip(&pb) {
        assert_eq!(p.gps_time, q.gps_time);
        for d in [p.x - q.x, p.y - q.y, p.z - q.z] {
            worst = worst.max(d.abs());
        }
    }
    println!(
        "LAS gpu vs cpu: worst coordinate difference {:.1} mm",
        worst * 1e3
    );
    assert!(worst <= 1.0005e-3, "{worst} m");
    for (x, y) in ea.iter().zip(&eb) {
        for (s, t) in x.iter().zip(y) {
            assert!(((s - t) / s).abs() <= 1e-3, "{s} vs {t}");
        }
    }
}

#[test]
fn device_gpu_without_an_adapter_is_a_usage_error() {
    // An empty Vulkan driver list hides every adapter (Linux; no other backend there).
    let o = Command::new(rigor_bin())
        .env("VK_ICD_FILENAMES", "/nonexistent/rigor-no-icd.json")
        .env("VK_DRIVER_FILES", "/nonexistent/rigor-no-icd.json")
        .args(["georef", "--trajectory", "x.out", "--observations", "x.obs"])
        .args(["--sensor", "s.toml", "--device", "gpu", "-o", "x.las"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no GPU adapter"));
}
