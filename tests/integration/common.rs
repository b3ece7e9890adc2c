//! Helpers shared by the integration tests: a synthetic level strip written to disk.

use std::path::{Path, PathBuf};

use rigor::frames::geodetic_to_ecef;
use rigor::observations::{Pulse, binary::BinaryWriter};
use rigor::trajectory::sbet::{self, SbetRecord};

/// A level, constant-attitude flight line sampled at `rate` Hz for `seconds`, starting at
/// (lat0, lon0) and flying along `heading` at `speed` m/s at height `h` (small-distance
/// geodesic steps, good enough for a test trajectory).
pub struct Line {
    pub lat0: f64,
    pub lon0: f64,
    pub h: f64,
    pub heading: f64,
    pub wander: f64,
    pub roll: f64,
    pub pitch: f64,
    pub speed: f64,
    pub rate: f64,
    pub t0: f64,
    pub seconds: f64,
}

impl Line {
    pub fn epochs(&self) -> Vec<(f64, f64, f64)> {
        let n = (self.seconds * self.rate).round() as usize + 1;
        let (mut lat, mut lon) = (self.lat0, self.lon0);
        let dt = 1.0 / self.rate;
        let mut out = Vec::with_capacity(n);
        for i in 0..n {
            out.push((self.t0 + i as f64 * dt, lat, lon));
            let (rn, rm) = rigor::frames::radii_of_curvature(lat);
            lat += self.speed * dt * self.heading.cos() / (rm + self.h);
            lon += self.speed * dt * self.heading.sin() / ((rn + self.h) * lat.cos());
        }
        out
    }

    pub fn write_sbet(&self, path: &Path) {
        let recs = self.epochs().into_iter().map(|(t, lat, lon)| SbetRecord {
            time: t,
            latitude: lat,
            longitude: lon,
            height: self.h,
            velocity_x: self.speed * self.heading.sin(),
            velocity_y: self.speed * self.heading.cos(),
            velocity_z: 0.0,
            roll: self.roll,
            pitch: self.pitch,
            platform_heading: self.heading + self.wander,
            wander: self.wander,
            acceleration_x: 0.0,
            acceleration_y: 0.0,
            acceleration_z: 0.0,
            angular_rate_x: 0.0,
            angular_rate_y: 0.0,
            angular_rate_z: 0.0,
        });
        sbet::write(path, recs).unwrap();
    }

    /// The reference point at time t: geodetic lat/lon interpolated linearly, then to ECEF.
    pub fn reference_ecef(&self, epochs: &[(f64, f64, f64)], t: f64) -> nalgebra::Vector3<f64> {
        let i = (((t - self.t0) * self.rate).floor() as usize).min(epochs.len() - 2);
        let (ta, la, oa) = epochs[i];
        let (tb, lb, ob) = epochs[i + 1];
        let u = (t - ta) / (tb - ta);
        geodetic_to_ecef(la + u * (lb - la), oa + u * (ob - oa), self.h)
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
