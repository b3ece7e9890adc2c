//! Delivered strips: `rigor tpu` on a LAS that rigor itself wrote from raw observations gives
//! back the forward σ, in week seconds and in adjusted standard GPS time, across the Sunday
//! rollover, from LAS 1.2 and LAZ inputs, keeping every field and VLR; and bad input is
//! refused with exit code 2, leaving nothing behind.

use std::path::{Path, PathBuf};

use rigor::delivered::timebase::{ADJUSTED_OFFSET_S, WEEK_S};
use rigor::io::las::{read_info, read_points};
use rigor::simulate::{SimConfig, Simulation, write_block};

use super::common::{las_points, rewrite, rigor_in};

/// The GPS week the simulated strips are put in when a test needs absolute times.
const WEEK: f64 = 2291.0;

/// A short strip (≈ 5 s, 100 k pulses) over a small scene, starting `start` s into the week.
fn strip_config(start: f64) -> SimConfig {
    let mut c = SimConfig::preset("strip").unwrap();
    c.site.size_m = [500.0, 500.0];
    c.flight.length_m = 300.0;
    c.flight.start_time_s = start;
    c.scanner.pulse_rate_hz = 20_000.0;
    c.scene.buildings = 20;
    c.scene.trees = 80;
    c
}

/// Simulates a strip and georeferences it with σ into `fwd.las`; returns the folder.
fn delivered_strip(start: f64) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let sim = Simulation::new(strip_config(start)).unwrap();
    write_block(&sim, dir.path(), &|_, _, _| {}).unwrap();
    let p = dir.path();
    let out = rigor_in(
        p,
        &[
            "georef",
            "--trajectory",
            "L01.out",
            "--accuracy",
            "L01.smrmsg",
            "--observations",
            "L01.obs",
            "--sensor",
            "sensor.toml",
            "--crs",
            "utm",
            "-o",
            "fwd.las",
        ],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    dir
}

fn tpu(dir: &Path, points: &str, sensor: &str, out: &str, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "tpu",
        "--points",
        points,
        "--trajectory",
        "L01.out",
        "--accuracy",
        "L01.smrmsg",
        "--sensor",
        sensor,
        "-o",
        out,
    ];
    args.extend_from_slice(extra);
    rigor_in(dir, &args)
}

/// σ of rigor's output against the forward σ: the largest relative difference of the five
/// dimensions, after checking coordinates, times and returns are the input's.
fn sigma_difference(forward: &Path, tpu: &Path) -> f64 {
    let (a, ea) = read_points(forward).unwrap();
    let (b, eb) = read_points(tpu).unwrap();
    let dims = read_info(tpu).unwrap().extra_dims;
    assert_eq!(
        dims,
        ["sigma_x", "sigma_y", "sigma_z", "total_thu", "total_tvu"],
        "rigor's fields replace the input's of the same name"
    );
    assert_eq!(a.len(), b.len());
    let mut worst = 0.0f64;
    for ((p, q), (s, t)) in a.iter().zip(&b).zip(ea.iter().zip(&eb)) {
        assert_eq!((p.x, p.y, p.z), (q.x, q.y, q.z));
        assert_eq!(
            (p.return_number, p.number_of_returns, p.intensity),
            (q.return_number, q.number_of_returns, q.intensity)
        );
        for k in 0..5 {
            assert!(t[k].is_finite() && t[k] > 0.0, "{t:?}");
            worst = worst.max(((t[k] - s[k]) / s[k]).abs() as f64);
        }
    }
    worst
}

fn report(dir: &Path, name: &str) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join(name)).unwrap()).unwrap()
}

#[test]
fn tpu_gives_the_forward_sigma_in_week_seconds_and_adjusted_standard_time() {
    let dir = delivered_strip(300_000.0);
    let p = dir.path();
    // Week seconds (rigor's own LAS): the same time base as the SBET.
    let out = tpu(
        p,
        "fwd.las",
        "sensor.toml",
        "tpu.las",
        &["--report", "week.json"],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let worst = sigma_difference(&p.join("fwd.las"), &p.join("tpu.las"));
    assert!(worst < 1e-5, "σ differ by {worst:.2e} relative");
    // Every record's own 30 bytes (format 6) are the input's, byte for byte.
    let raw = |f: &str| {
        let data = las::Reader::from_path(p.join(f))
            .unwrap()
            .read_all()
            .unwrap();
        let len = data.record_len();
        (data.raw_bytes().to_vec(), len)
    };
    let ((a, la), (b, lb)) = (raw("fwd.las"), raw("tpu.las"));
    assert_eq!((la, lb), (50, 50));
    for (x, y) in a.chunks_exact(la).zip(b.chunks_exact(lb)) {
        assert_eq!(x[..30], y[..30]);
    }
    let r = report(p, "week.json");
    assert!(r["max_round_trip_m"].as_f64().unwrap() < 1e-6, "{r}");
    // A line scanner processed with the calibration given: ψ is the quantisation's.
    let psi = &r["along_track"];
    assert!(psi["mean_deg"].as_f64().unwrap().abs() < 1e-5, "{psi}");
    // √3/2 mm of quantisation at ≥ 585 m range: 8.5e-5°.
    assert!(psi["max_deg"].as_f64().unwrap().abs() < 1e-4, "{psi}");
    assert!(psi["scan_lines"].as_u64().unwrap() > 100, "{psi}");
    assert_eq!(r["outside_trajectory"], 0);

    // Adjusted standard GPS time (global encoding bit 0), week not given: found from the data.
    rewrite(
        &p.join("fwd.las"),
        &p.join("adjusted.las"),
        |b| b.gps_time_type = las::GpsTimeType::Standard,
        |pt| pt.gps_time = pt.gps_time.map(|t| WEEK * WEEK_S + t - ADJUSTED_OFFSET_S),
    );
    let out = tpu(
        p,
        "adjusted.las",
        "sensor.toml",
        "adj.las",
        &["--report", "adj.json"],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let worst = sigma_difference(&p.join("fwd.las"), &p.join("adj.las"));
    assert!(worst < 1e-5, "σ differ by {worst:.2e} relative");
    let r = report(p, "adj.json");
    assert_eq!(r["strip_time_base"], "adjusted standard GPS time");
    assert_eq!(r["trajectory_time_base"], "GPS week seconds");
    assert_eq!(r["week_inferred"], true);
    // The week given explicitly gives the same; a wrong week finds no overlap.
    let out = tpu(
        p,
        "adjusted.las",
        "sensor.toml",
        "adj2.las",
        &["--gps-week", "2291"],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = tpu(
        p,
        "adjusted.las",
        "sensor.toml",
        "bad.las",
        &["--gps-week", "2290"],
    );
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("adjusted.las") && err.contains("L01.out"),
        "{err}"
    );
    assert!(err.contains("--gps-week 2290"), "{err}");
    assert!(!p.join("bad.las").exists());
}

#[test]
fn a_strip_across_the_sunday_rollover_maps_onto_its_trajectory() {
    // The strip starts 2 s before the week ends; the SBET counts on past 604 800 s.
    let dir = delivered_strip(WEEK_S - 2.0);
    let p = dir.path();
    // LAS in week seconds restarting at 0 on Sunday.
    let mut wrapped = 0;
    rewrite(
        &p.join("fwd.las"),
        &p.join("wrapped.las"),
        |_| {},
        |pt| {
            if let Some(t) = pt.gps_time.filter(|&t| t >= WEEK_S) {
                pt.gps_time = Some(t - WEEK_S);
                wrapped += 1;
            }
        },
    );
    assert!(wrapped > 10_000, "{wrapped} points after the rollover");
    let out = tpu(p, "wrapped.las", "sensor.toml", "w.las", &[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(sigma_difference(&p.join("fwd.las"), &p.join("w.las")) < 1e-5);
    // LAS in adjusted standard time, continuous across the rollover.
    rewrite(
        &p.join("fwd.las"),
        &p.join("adjusted.las"),
        |b| b.gps_time_type = las::GpsTimeType::Standard,
        |pt| pt.gps_time = pt.gps_time.map(|t| WEEK * WEEK_S + t - ADJUSTED_OFFSET_S),
    );
    let out = tpu(p, "adjusted.las", "sensor.toml", "a.laz", &[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(sigma_difference(&p.join("fwd.las"), &p.join("a.laz")) < 1e-5);
}

#[test]
fn las_1_2_input_keeps_its_fields_and_vlrs_in_a_newer_point_format() {
    let dir = delivered_strip(300_000.0);
    let p = dir.path();
    let custom = las::Vlr {
        user_id: "acme".into(),
        record_id: 42,
        description: "kept as it is".into(),
        data: b"payload".to_vec(),
    };
    let vlr = custom.clone();
    let mut k = 0u32;
    // LAS 1.2, point format 1, no extra bytes (a typical delivery), with classes and user data.
    rewrite(
        &p.join("fwd.las"),
        &p.join("old.las"),
        move |b| {
            b.version = las::Version::new(1, 2);
            b.point_format = las::point::Format::new(1).unwrap();
            b.vlrs
                .retain(|v| !(v.user_id == "LASF_Spec" && v.record_id == 4));
            b.vlrs.push(vlr);
        },
        |pt| {
            pt.extra_bytes.clear();
            pt.classification = las::point::Classification::new((2 + k % 4) as u8).unwrap();
            pt.user_data = (k % 251) as u8;
            pt.scan_angle = pt.scan_angle.round();
            k += 1;
        },
    );
    let out = tpu(p, "old.las", "sensor.toml", "new.laz", &[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let info = read_info(&p.join("new.laz")).unwrap();
    assert_eq!(info.version, (1, 4));
    assert_eq!(info.point_format, 6);
    let a = las_points(&p.join("old.las"));
    let reader = las::Reader::from_path(p.join("new.laz")).unwrap();
    assert!(reader.header().vlrs().contains(&custom));
    let b = las_points(&p.join("new.laz"));
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!((x.x, x.y, x.z, x.gps_time), (y.x, y.y, y.z, y.gps_time));
        assert_eq!(
            (x.classification, x.user_data),
            (y.classification, y.user_data)
        );
        assert_eq!(
            (x.return_number, x.number_of_returns),
            (y.return_number, y.number_of_returns)
        );
        assert_eq!(
            (x.intensity, x.point_source_id),
            (y.intensity, y.point_source_id)
        );
        // Format 1's scan angle rank (whole degrees) in format 6's 0.006° units (the `las`
        // crate truncates to a whole unit).
        assert!(
            (x.scan_angle - y.scan_angle).abs() <= 0.006,
            "{} {}",
            x.scan_angle,
            y.scan_angle
        );
        assert_eq!(y.extra_bytes.len(), 20);
    }
    assert!(sigma_difference(&p.join("fwd.las"), &p.join("new.laz")) < 1e-5);
}

/// A sensor file with one key changed.
fn sensor_with(dir: &Path, name: &str, from: &str, to: &str) -> PathBuf {
    let text = std::fs::read_to_string(dir.join("sensor.toml")).unwrap();
    assert!(text.contains(from), "{text}");
    let path = dir.join(name);
    std::fs::write(&path, text.replacen(from, to, 1)).unwrap();
    path
}

#[test]
fn a_calibration_other_than_the_points_shows_or_is_refused() {
    let dir = delivered_strip(300_000.0);
    let p = dir.path();
    let text = std::fs::read_to_string(p.join("sensor.toml")).unwrap();
    let line = text
        .lines()
        .find(|l| l.starts_with("boresight_deg"))
        .unwrap()
        .to_string();
    // A boresight 0.01° off in E_Y: accepted, the systematic ψ reported (≈ −0.01°·cos θ).
    sensor_with(p, "small.toml", &line, "boresight_deg = [0.0, 0.01, 0.0]");
    let out = tpu(p, "fwd.las", "small.toml", "s.las", &["--report", "s.json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let psi = report(p, "s.json")["along_track"].clone();
    let mean = psi["mean_deg"].as_f64().unwrap();
    assert!((mean + 0.0097).abs() < 0.0004, "{psi}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("systematic along-track"));
    // 0.2° off: beyond what a line scanner can do; exit 2 naming the strip.
    sensor_with(p, "big.toml", &line, "boresight_deg = [0.0, 0.2, 0.0]");
    let out = tpu(p, "fwd.las", "big.toml", "b.las", &[]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("fwd.las") && err.contains("along track"),
        "{err}"
    );
    assert!(!p.join("b.las").exists());
    // ... unless the limit is raised.
    let out = tpu(
        p,
        "fwd.las",
        "big.toml",
        "b.las",
        &["--max-along-track", "0.5"],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // A range offset longer than the ranges: recovered range ≤ 0.
    let line = text
        .lines()
        .find(|l| l.starts_with("range_offset_m"))
        .unwrap()
        .to_string();
    sensor_with(p, "range.toml", &line, "range_offset_m = 5000.0");
    let out = tpu(p, "fwd.las", "range.toml", "r.las", &[]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("record 1") && err.contains("range"), "{err}");
    assert!(!p.join("r.las").exists());
}

#[test]
fn no_gps_time_or_no_overlap_is_bad_input() {
    let dir = delivered_strip(300_000.0);
    let p = dir.path();
    // A day later: no point within the trajectory.
    rewrite(
        &p.join("fwd.las"),
        &p.join("late.las"),
        |_| {},
        |pt| pt.gps_time = pt.gps_time.map(|t| t + 86_400.0),
    );
    let out = tpu(p, "late.las", "sensor.toml", "late_tpu.las", &[]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("late.las") && err.contains("L01.out") && err.contains("386"),
        "both spans named: {err}"
    );
    assert!(!p.join("late_tpu.las").exists());
    // The output may not be an input, by any spelling.
    let before = std::fs::read(p.join("fwd.las")).unwrap();
    std::fs::create_dir(p.join("sub")).unwrap();
    let out = tpu(p, "fwd.las", "sensor.toml", "sub/../fwd.las", &[]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--points"));
    assert_eq!(std::fs::read(p.join("fwd.las")).unwrap(), before);
    // Point format 0 has no GPS time.
    rewrite(
        &p.join("fwd.las"),
        &p.join("notime.las"),
        |b| {
            b.version = las::Version::new(1, 2);
            b.point_format = las::point::Format::new(0).unwrap();
            b.vlrs
                .retain(|v| !(v.user_id == "LASF_Spec" && v.record_id == 4));
        },
        |pt| {
            pt.gps_time = None;
            pt.extra_bytes.clear();
        },
    );
    let out = tpu(p, "notime.las", "sensor.toml", "n.las", &[]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("notime.las") && err.contains("GPS time"),
        "{err}"
    );
    let left: Vec<_> = std::fs::read_dir(p)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".tmp") || n == "n.las")
        .collect();
    assert!(left.is_empty(), "left behind: {left:?}");
}
