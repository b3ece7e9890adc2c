//! Helpers shared by the integration tests: a synthetic level strip written to disk.

use std::path::{Path, PathBuf};

use rigor::frames::geodetic_to_ecef;
use rigor::observations::{Pulse, binary::BinaryWriter};
use rigor::simulate::flat::FlatLine;
use rigor::trajectory::sbet::{self, SbetRecord};

/// Writes the line's trajectory as an SBET.
pub fn write_sbet(line: &FlatLine, path: &Path) -> Vec<SbetRecord> {
    let epochs = line.trajectory();
    sbet::write(path, epochs.iter().copied()).unwrap();
    epochs
}

/// The reference point at time t by an independent path: geodetic latitude and longitude
/// interpolated linearly between the SBET epochs, then to ECEF.
pub fn reference_ecef(epochs: &[SbetRecord], height: f64, t: f64) -> nalgebra::Vector3<f64> {
    let i = epochs
        .partition_point(|e| e.time <= t)
        .clamp(1, epochs.len() - 1)
        - 1;
    let (a, b) = (&epochs[i], &epochs[i + 1]);
    let u = (t - a.time) / (b.time - a.time);
    geodetic_to_ecef(
        a.latitude + u * (b.latitude - a.latitude),
        a.longitude + u * (b.longitude - a.longitude),
        height,
    )
}

/// A flight line of `seconds` from `t0` (the trajectory spans t0 − 1 to t0 + seconds + 1).
pub fn line(
    lat_deg: f64,
    lon_deg: f64,
    height: f64,
    heading: f64,
    t0: f64,
    seconds: f64,
) -> FlatLine {
    FlatLine {
        lat0: lat_deg.to_radians(),
        lon0: lon_deg.to_radians(),
        height,
        heading,
        t0,
        seconds,
        ..FlatLine::typical(seconds)
    }
}

pub fn write_binary(path: &Path, pulses: &[Pulse]) {
    let mut w = BinaryWriter::create(path).unwrap();
    w.write(pulses).unwrap();
    w.finish().unwrap();
}

/// The `rigor` binary built for these tests.
pub fn rigor_bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_rigor"))
}

/// `rigor args`, run in `dir`.
pub fn rigor_in(dir: &Path, args: &[&str]) -> std::process::Output {
    std::process::Command::new(rigor_bin())
        .current_dir(dir)
        .args(args)
        .output()
        .unwrap()
}

/// `rigor args` in `dir`, which must succeed; its stdout and stderr.
pub fn rigor_ok(dir: &Path, args: &[&str]) -> String {
    let o = rigor_in(dir, args);
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(o.status.success(), "rigor {args:?}:\n{text}");
    text
}

/// Runs tests/laspy_check.py on `path` (count, EPSG, float32 dimensions by name). Without
/// python3 + laspy + lazrs it prints a loud notice and returns false, unless
/// `RIGOR_REQUIRE_LASPY=1` (CI), where it fails.
pub fn laspy_check(path: &Path, count: usize, epsg: u32, dims: &[&str]) -> bool {
    let probe = std::process::Command::new("python3")
        .args(["-c", "import laspy, lazrs, pyproj"])
        .output();
    if !probe.as_ref().is_ok_and(|o| o.status.success()) {
        let why = match &probe {
            Ok(o) => String::from_utf8_lossy(&o.stderr).into_owned(),
            Err(e) => e.to_string(),
        };
        let required = std::env::var("RIGOR_REQUIRE_LASPY").is_ok_and(|v| v == "1");
        assert!(
            !required,
            "RIGOR_REQUIRE_LASPY=1 but python3 with laspy, lazrs and pyproj is missing: {why}"
        );
        eprintln!(
            "\n*** SKIPPED laspy check: python3 with laspy, lazrs and pyproj is missing ({}). `pip install numpy laspy lazrs pyproj` to run it. ***\n",
            why.trim()
        );
        return false;
    }
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/laspy_check.py");
    let out = std::process::Command::new("python3")
        .arg(script)
        .arg(path)
        .arg(count.to_string())
        .arg(epsg.to_string())
        .args(dims)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "laspy_check.py failed on {}:\n{}{}",
        path.display(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    true
}

/// A trajectory constant in time over [0, 1] s: lat, lon (°), h (m), roll, pitch, heading (°).
pub fn constant_trajectory(p: [f64; 6]) -> rigor::trajectory::Trajectory {
    let r = |v: f64| vec![v.to_radians(); 2];
    rigor::trajectory::Trajectory {
        time: vec![0.0, 1.0],
        lat: r(p[0]),
        lon: r(p[1]),
        height: vec![p[2]; 2],
        roll: r(p[3]),
        pitch: r(p[4]),
        heading: r(p[5]),
        accuracy: None,
    }
}

/// One pulse at t = 0.5 s through the f64 kernel with covariance, the sensor's default σ.
pub fn single_pulse(
    sensor: &rigor::sensor::Sensor,
    trajectory: &rigor::trajectory::Trajectory,
    range: f64,
    scan_angle_deg: f64,
) -> rigor::georef::GeorefPoint {
    let pose = trajectory.interpolator().pose(0.5).unwrap();
    let sigma = rigor::georef::cpu::SigmaModel::from_sensor(sensor);
    let pulse = Pulse {
        time: 0.5,
        range,
        scan_angle_deg,
        along_track_deg: 0.0,
        ..Pulse::default()
    };
    rigor::georef::cpu::georeference_pulse_with_covariance(
        &sensor.model(),
        &sigma,
        &pose,
        &sigma.default_trajectory,
        &pulse,
    )
}

/// Rewrites a LAS file through the `las` crate: `edit` may change the header builder and each
/// point.
pub fn rewrite(
    from: &Path,
    to: &Path,
    edit_header: impl FnOnce(&mut las::Builder),
    mut edit_point: impl FnMut(&mut las::Point),
) {
    let mut reader = las::Reader::from_path(from).unwrap();
    let mut b = las::Builder::from(reader.header().clone());
    edit_header(&mut b);
    let header = b.into_header().unwrap();
    let mut writer = las::Writer::from_path(to, header).unwrap();
    for p in reader.read_all().unwrap().points() {
        let mut p = p.unwrap();
        edit_point(&mut p);
        writer.write_point(p).unwrap();
    }
    writer.close().unwrap();
}

/// Every point of a LAS/LAZ file, decoded by the `las` crate.
pub fn las_points(path: &Path) -> Vec<las::Point> {
    las::Reader::from_path(path)
        .unwrap()
        .read_all()
        .unwrap()
        .points()
        .map(Result::unwrap)
        .collect()
}

/// Every file under `dir` with its bytes, sorted by path.
pub fn snapshot(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let path = e.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                out.push((
                    path.strip_prefix(dir).unwrap().display().to_string(),
                    std::fs::read(&path).unwrap(),
                ));
            }
        }
    }
    out.sort();
    out
}

/// Runs `rigor simulate` with the sim.toml text `config` (written beside the block) into
/// `dir/sim`; returns that folder.
pub fn simulate_block(dir: &Path, config: &str) -> PathBuf {
    let cfg = dir.join("sim.toml");
    std::fs::write(&cfg, config).unwrap();
    let sim = dir.join("sim");
    let o = std::process::Command::new(rigor_bin())
        .args(["simulate", "--config"])
        .arg(&cfg)
        .arg("-o")
        .arg(&sim)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    sim
}

/// The `strip` preset cut down to a few thousand pulses per line (a 300 m site, 100 m of
/// flight at 5 kHz, 4 buildings, 10 trees), `strips` lines, simulated into `dir`.
pub fn tiny_block(dir: &Path, strips: usize) {
    use rigor::simulate::{SimConfig, Simulation, write_block};
    let mut c = SimConfig::preset("strip").unwrap();
    c.site.size_m = [300.0, 300.0];
    c.flight.strips = strips;
    c.flight.length_m = 100.0;
    c.scanner.pulse_rate_hz = 5_000.0;
    c.scene.buildings = 4;
    c.scene.trees = 10;
    write_block(&Simulation::new(c).unwrap(), dir, &|_, _, _| {}).unwrap();
}
