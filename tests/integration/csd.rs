//! Optech CSD on PDAL's real sample (fixtures/optech/sample.csd): `rigor georef` with no other
//! input against an independent computation of the rigorous geometry in PDAL's (Optech's)
//! conventions, PDAL's published point 0, and bad files (exit 2 naming file and field).
//!
//! The reference here decodes the records itself and never uses rigor's sensor model, frames or
//! reader: the Optech attitude matrix R3(heading)·R1(−pitch)·R2(−roll) maps body axes (right,
//! forward, up) to east-north-up, the beam is (r sin s, 0, −r cos s) in the scanner frame,
//! turned by the boresight matrix (the same form, of misalignment + IMU offset angles), then
//! rotated from local east-north-up at the beam origin into ECEF and added to the origin's ECEF
//! position.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use super::common::{laspy_check, rigor_bin};

const SAMPLE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures/optech/sample.csd");
const SIGMA_DIMS: [&str; 5] = ["sigma_x", "sigma_y", "sigma_z", "total_thu", "total_tvu"];

type V3 = [f64; 3];
type M3 = [[f64; 3]; 3];

const A: f64 = 6_378_137.0;
const F: f64 = 1.0 / 298.257_223_563;
const E2: f64 = F * (2.0 - F);

/// One pulse record, decoded here (packed little-endian, 69 bytes; first return only, as the
/// sample's return count is 1 everywhere).
struct Rec {
    time: f64,
    returns: u8,
    range: f64,
    scan: f64,
    roll: f64,
    pitch: f64,
    heading: f64,
    lat: f64,
    lon: f64,
    h: f64,
}

fn f32_at(b: &[u8], at: usize) -> f64 {
    f32::from_le_bytes(b[at..at + 4].try_into().unwrap()) as f64
}

fn f64_at(b: &[u8], at: usize) -> f64 {
    f64::from_le_bytes(b[at..at + 8].try_into().unwrap())
}

/// The boresight angles (misalignment + IMU offset) and the records of a CSD's bytes.
fn decode(b: &[u8]) -> (V3, Vec<Rec>) {
    let boresight = std::array::from_fn(|i| f64_at(b, 1154 + 8 * i) + f64_at(b, 1178 + 8 * i));
    let records = b[2048..]
        .chunks_exact(69)
        .map(|r| Rec {
            time: f64_at(r, 0),
            returns: r[8],
            range: f32_at(r, 9),
            scan: f32_at(r, 33),
            roll: f32_at(r, 37),
            pitch: f32_at(r, 41),
            heading: f32_at(r, 45),
            lat: f64_at(r, 49),
            // Stored whole turns off (−7.72 rad here).
            lon: {
                let l = f64_at(r, 57);
                l - std::f64::consts::TAU * (l / std::f64::consts::TAU).round()
            },
            h: f32_at(r, 65),
        })
        .collect();
    (boresight, records)
}

fn mul(a: &M3, b: &M3) -> M3 {
    std::array::from_fn(|i| std::array::from_fn(|j| (0..3).map(|k| a[i][k] * b[k][j]).sum()))
}

fn apply(m: &M3, v: V3) -> V3 {
    std::array::from_fn(|i| (0..3).map(|k| m[i][k] * v[k]).sum())
}

/// Elementary rotations about the first, second and third axis, in the sense PDAL's matrix
/// uses (its R3(h)·R1(−p)·R2(−r) product equals `createOptechRotationMatrix` entry by entry).
fn r1(a: f64) -> M3 {
    let (s, c) = a.sin_cos();
    [[1.0, 0.0, 0.0], [0.0, c, s], [0.0, -s, c]]
}

fn r2(a: f64) -> M3 {
    let (s, c) = a.sin_cos();
    [[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]]
}

fn r3(a: f64) -> M3 {
    let (s, c) = a.sin_cos();
    [[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]]
}

/// Optech's attitude matrix: body (right, forward, up) to east-north-up.
fn optech(roll: f64, pitch: f64, heading: f64) -> M3 {
    mul(&mul(&r3(heading), &r1(-pitch)), &r2(-roll))
}

fn geodetic_to_ecef(lat: f64, lon: f64, h: f64) -> V3 {
    let n = A / (1.0 - E2 * lat.sin().powi(2)).sqrt();
    [
        (n + h) * lat.cos() * lon.cos(),
        (n + h) * lat.cos() * lon.sin(),
        (n * (1.0 - E2) + h) * lat.sin(),
    ]
}

/// Columns: east, north, up at (lat, lon), in ECEF axes.
fn enu_to_ecef(lat: f64, lon: f64) -> M3 {
    let (sp, cp) = lat.sin_cos();
    let (sl, cl) = lon.sin_cos();
    [
        [-sl, -sp * cl, cp * cl],
        [cl, -sp * sl, cp * sl],
        [0.0, cp, sp],
    ]
}

/// The beam vector in local east-north-up at the beam origin.
fn beam_enu(boresight: &V3, r: &Rec) -> V3 {
    let socs = [r.range * r.scan.sin(), 0.0, -r.range * r.scan.cos()];
    let aligned = apply(&optech(boresight[0], boresight[1], boresight[2]), socs);
    apply(&optech(r.roll, r.pitch, r.heading), aligned)
}

/// The rigorous laser point in ECEF.
fn rigorous(boresight: &V3, r: &Rec) -> V3 {
    let origin = geodetic_to_ecef(r.lat, r.lon, r.h);
    let d = apply(&enu_to_ecef(r.lat, r.lon), beam_enu(boresight, r));
    std::array::from_fn(|i| origin[i] + d[i])
}

fn dist(a: V3, b: V3) -> f64 {
    (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt()
}

fn reference() -> Vec<(f64, V3)> {
    let (boresight, records) = decode(&std::fs::read(SAMPLE).unwrap());
    assert_eq!(records.len(), 1000);
    assert!(records.iter().all(|r| r.returns == 1));
    records
        .iter()
        .map(|r| (r.time, rigorous(&boresight, r)))
        .collect()
}

fn georef(obs: &Path, out: &Path, crs: &str, more: &[&str]) -> Output {
    Command::new(rigor_bin())
        .arg("georef")
        .arg("--observations")
        .arg(obs)
        .args(["--crs", crs, "-o"])
        .arg(out)
        .args(more)
        .output()
        .unwrap()
}

/// The library path without LAS quantisation: reader, trajectory and sensor from the CSD, the
/// f64 kernel.
#[test]
fn unquantised_points_equal_the_independent_computation() {
    use rigor::observations::csd;
    let path = Path::new(SAMPLE);
    let header = csd::CsdReader::open(path).unwrap().header().clone();
    let sensor = csd::sensor(&header, None).unwrap();
    let trajectory = csd::trajectory(path).unwrap();
    let mut pulses = Vec::new();
    let mut reader = rigor::observations::ObservationReader::open(path).unwrap();
    while reader.read_chunk(&mut pulses, 4096).unwrap() > 0 {}
    let mut out = vec![rigor::georef::GeorefPoint::default(); pulses.len()];
    rigor::georef::georeference(
        &sensor.model(),
        None,
        &mut trajectory.interpolator(),
        &pulses,
        &mut out,
    );
    let reference = reference();
    assert_eq!(out.len(), reference.len());
    let max = out
        .iter()
        .zip(&reference)
        .map(|(g, (_, x))| {
            assert!(g.valid);
            dist(g.ecef, *x)
        })
        .fold(0.0, f64::max);
    eprintln!("CSD sample: max |rigor − independent| before quantisation {max:.3e} m");
    // Both evaluate the same geometry in f64 from the same f32/f64 inputs: rounding only.
    assert!(max < 1e-6, "{max} m");
}

/// `rigor georef` on the sample alone, ECEF and UTM: every point within 1 mm of the
/// independent computation, plus half the LAS quantum (1 mm: up to 0.5 mm per axis, √3·0.5 mm
/// in all). In fact each axis is within 0.5 mm + 1 µm: the quantisation is all there is.
#[test]
fn georef_of_the_sample_alone_matches_the_independent_computation() {
    let dir = tempfile::tempdir().unwrap();
    let reference = reference();
    let tolerance = 1e-3 + 0.5e-3 * 3f64.sqrt();
    let per_axis = |a: V3, b: V3| (0..3).all(|i| (a[i] - b[i]).abs() <= 0.5e-3 + 1e-6);

    let out = dir.path().join("ecef.las");
    let o = georef(Path::new(SAMPLE), &out, "ecef", &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (points, extras) = rigor::io::las::read_points(&out).unwrap();
    assert_eq!(points.len(), 1000);
    let mut max = 0.0f64;
    for (p, (t, x)) in points.iter().zip(&reference) {
        assert_eq!(p.gps_time, *t);
        assert_eq!((p.return_number, p.number_of_returns), (1, 1));
        assert!(per_axis([p.x, p.y, p.z], *x), "{p:?} vs {x:?}");
        max = max.max(dist([p.x, p.y, p.z], *x));
    }
    eprintln!("CSD sample, ECEF LAS: max deviation {max:.3e} m");
    assert!(max <= tolerance, "{max} m");
    // The default σ give per-point uncertainties of some centimetres.
    assert!(
        extras.iter().all(|e| e[3] > 0.01 && e[3] < 1.0),
        "{extras:?}"
    );
    laspy_check(&out, 1000, 4978, &SIGMA_DIMS);

    // UTM zone 17N from the data (longitude −82.55°). The reference goes to UTM through the
    // crate's projection, which its own tests check against PROJ (fixtures/utm_vectors.csv).
    let out = dir.path().join("utm.las");
    let o = georef(Path::new(SAMPLE), &out, "utm", &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let info = rigor::io::las::read_info(&out).unwrap();
    assert!(info.crs_wkt.unwrap().contains("32617"));
    let zone = rigor::frames::utm::UtmZone::new(17, true).unwrap();
    let (points, _) = rigor::io::las::read_points(&out).unwrap();
    let mut max = 0.0f64;
    for (p, (_, x)) in points.iter().zip(&reference) {
        let (lat, lon, h) = rigor::frames::ecef_to_geodetic(&rigor::frames::Vec3::from(*x));
        let g = zone.forward(lat, lon);
        let x = [g.easting, g.northing, h];
        assert!(per_axis([p.x, p.y, p.z], x), "{p:?} vs {x:?}");
        max = max.max(dist([p.x, p.y, p.z], x));
    }
    eprintln!("CSD sample, UTM LAS: max deviation {max:.3e} m");
    assert!(max <= tolerance, "{max} m");
    laspy_check(&out, 1000, 32617, &SIGMA_DIMS);
}

/// PDAL adds the beam vector to the origin's latitude, longitude and height with the radii of
/// curvature at the ellipsoid surface below the origin (not at its height) and ignores the
/// Earth's curvature along the beam (the height part is about d²/2R for a horizontal offset d).
/// Its published point 0 (OptechReaderTest) is reproduced here to 1e-9°, and differs from the
/// rigorous point by 14.3 mm.
#[test]
fn pdal_point_0_differs_from_the_rigorous_point_by_its_approximation() {
    let (boresight, records) = decode(&std::fs::read(SAMPLE).unwrap());
    let r = &records[0];
    let pdal = (
        -82.554_028_877_408_56_f64,
        36.534_611_447_321_91_f64,
        344.80889224602356,
    );

    // PDAL's approximation, recomputed.
    let v = beam_enu(&boresight, r);
    let w = (1.0 - E2 * r.lat.sin().powi(2)).sqrt();
    let (n, m) = (A / w, A * (1.0 - E2) / (w * w * w));
    let lon = r.lon + v[0] / (n * r.lat.cos());
    let lat = r.lat + v[1] / m;
    assert!((lon.to_degrees() - pdal.0).abs() < 1e-9);
    assert!((lat.to_degrees() - pdal.1).abs() < 1e-9);
    assert!((r.h + v[2] - pdal.2).abs() < 1e-6);

    let published = geodetic_to_ecef(pdal.1.to_radians(), pdal.0.to_radians(), pdal.2);
    let exact = rigorous(&boresight, r);
    let d = dist(exact, published);
    eprintln!("PDAL point 0 − rigorous: {:.2} mm", d * 1e3);
    assert!(d > 0.005 && d < 0.025, "{d} m");

    // And rigor's own point 0 is the rigorous one, not PDAL's.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("p.las");
    let o = georef(Path::new(SAMPLE), &out, "ecef", &["--no-uncertainty"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (points, _) = rigor::io::las::read_points(&out).unwrap();
    let p0 = [points[0].x, points[0].y, points[0].z];
    assert!(dist(p0, exact) < 0.0015, "{p0:?}");
    assert!(dist(p0, published) > 0.01, "{p0:?}");
}

/// PDAL writes s = −14.555° for point 0, LAS 1.4's sense (positive toward the right wing).
#[test]
fn point_0_scan_angle_is_pdals() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("s.las");
    let o = georef(Path::new(SAMPLE), &out, "ecef", &["--no-uncertainty"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (points, _) = rigor::io::las::read_points(&out).unwrap();
    let a = points[0].scan_angle_deg as f64;
    // LAS stores 0.006° steps.
    assert!((a - -14.555161).abs() <= 0.003 + 1e-6, "{a}");
}

/// Exit 2, every word in stderr, no output left behind.
fn assert_bad(o: &Output, out: &Path, words: &[&str]) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "stderr: {err}");
    for w in words {
        assert!(err.contains(w), "stderr lacks {w:?}: {err}");
    }
    assert!(!out.exists(), "an output was left behind");
}

fn patched(dir: &Path, name: &str, f: impl FnOnce(&mut Vec<u8>)) -> PathBuf {
    let mut b = std::fs::read(SAMPLE).unwrap();
    f(&mut b);
    let p = dir.join(name);
    std::fs::write(&p, b).unwrap();
    p
}

#[test]
fn bad_csd_files_exit_2_naming_file_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let out = d.join("o.las");
    type Patch = Box<dyn FnOnce(&mut Vec<u8>)>;
    let cases: [(&str, Patch, &[&str]); 5] = [
        (
            "truncated.csd",
            Box::new(|b| b.truncate(b.len() - 30)),
            &["truncated.csd", "record_count", "truncated"],
        ),
        (
            "short.csd",
            Box::new(|b| b.truncate(1000)),
            &["short.csd", "header", "truncated"],
        ),
        (
            "header_size.csd",
            Box::new(|b| b[104..106].copy_from_slice(&2100u16.to_le_bytes())),
            &["header_size.csd", "'header_size' (2100 bytes)", "71048"],
        ),
        (
            "count.csd",
            Box::new(|b| b[124..128].copy_from_slice(&999u32.to_le_bytes())),
            &["count.csd", "'record_count'", "999 records"],
        ),
        (
            "latitude.csd",
            Box::new(|b| {
                let at = 2048 + 69 * 6 + 49;
                b[at..at + 8].copy_from_slice(&f64::NAN.to_le_bytes());
            }),
            &["latitude.csd", "record 7", "field 'latitude'"],
        ),
    ];
    for (name, f, words) in cases {
        let p = patched(d, name, f);
        assert_bad(&georef(&p, &out, "ecef", &[]), &out, words);
    }
    // A `*.csd` is read as a CSD whatever its first bytes, so a damaged signature is named.
    let p = patched(d, "signature.csd", |b| b[0..4].copy_from_slice(b"CSX\0"));
    assert_bad(
        &georef(&p, &out, "ecef", &[]),
        &out,
        &["signature.csd", "signature \"CSD\" missing"],
    );
    let o = Command::new(rigor_bin())
        .arg("info")
        .arg(&p)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("signature"));
}

#[test]
fn csd_refuses_other_trajectory_and_calibration_inputs() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let out = d.join("o.las");
    let sensor = d.join("sensor.toml");
    let sample = Path::new(SAMPLE);
    std::fs::write(&sensor, "[scanner]\nangle_factor = 2.0\n").unwrap();
    let s = sensor.to_str().unwrap();
    assert_bad(
        &georef(sample, &out, "ecef", &["--sensor", s]),
        &out,
        &["sensor.toml", "[scanner]", "only [stochastic]"],
    );
    assert_bad(
        &georef(sample, &out, "ecef", &["--trajectory", s]),
        &out,
        &["Optech CSD", "drop --trajectory"],
    );
    // Without a CSD, --trajectory and --sensor stay required.
    let csv = d.join("obs.csv");
    std::fs::write(&csv, "time,range,scan_angle\n1.0,100.0,0.0\n").unwrap();
    assert_bad(
        &georef(&csv, &out, "ecef", &["--sensor", s]),
        &out,
        &["--trajectory is required", "obs.csv"],
    );
    // σ from the sensor file's [stochastic]: a larger range σ, larger point σ.
    std::fs::write(&sensor, "[stochastic]\nrange_m = 0.5\n").unwrap();
    let o = georef(sample, &out, "ecef", &["--sensor", s]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (_, extras) = rigor::io::las::read_points(&out).unwrap();
    assert!(extras.iter().all(|e| e[3] > 0.1), "{:?}", extras[0]);
}

#[test]
fn info_prints_the_csd_header() {
    let o = Command::new(rigor_bin())
        .arg("info")
        .arg(SAMPLE)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = String::from_utf8_lossy(&o.stdout);
    for w in [
        "Optech CSD 5.201",
        "Optech Incorporated",
        "DASHMap",
        "GPS week 1660",
        "575644.744846 s to 575644.758832 s",
        "1000 pulses, 1000 returns",
        "boresight",
        "1.733",
        "temperature 13 °C, pressure 1026.75 mbar",
    ] {
        assert!(s.contains(w), "{w:?} missing from:\n{s}");
    }
}

/// A CSD of 150 000 records (a third with a second return), made from the sample's header and
/// a straight 60 m/s flight with jittery roll: `rigor georef` reads its poses chunk by chunk
/// (the strip's trajectory is only a 200 Hz overview) and every first return still lies
/// within the LAS quantum of the independent computation from its own record, across the
/// chunk boundaries (a second return's record split by one among them).
#[test]
fn a_long_csd_streams_its_poses_chunk_by_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let n = 150_000usize;
    let bytes = synthetic_csd(n, 0);
    let path = dir.path().join("long.csd");
    std::fs::write(&path, &bytes).unwrap();
    let (boresight, records) = decode(&bytes);
    assert_eq!(records.len(), n);

    let out = dir.path().join("long.las");
    let o = georef(&path, &out, "ecef", &["--no-uncertainty"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (points, _) = rigor::io::las::read_points(&out).unwrap();
    assert_eq!(points.len(), n + n.div_ceil(3));
    let firsts: Vec<_> = points.iter().filter(|p| p.return_number == 1).collect();
    assert_eq!(firsts.len(), n);
    let mut max = 0.0f64;
    for (p, r) in firsts.iter().zip(&records) {
        let x = rigorous(&boresight, r);
        assert_eq!(p.gps_time, r.time);
        for k in 0..3 {
            let d = ([p.x, p.y, p.z][k] - x[k]).abs();
            assert!(d <= 0.5e-3 + 1e-6, "{p:?} vs {x:?}");
            max = max.max(d);
        }
    }
    eprintln!("long CSD, ECEF LAS: max deviation per axis {max:.3e} m");
}

/// `n` records of a straight 60 m/s flight with jittery roll, after the sample's header; the
/// first `repeated` of them at the first record's time, each with its own range.
fn synthetic_csd(n: usize, repeated: usize) -> Vec<u8> {
    let sample = std::fs::read(SAMPLE).unwrap();
    let mut bytes = sample[..2048].to_vec();
    bytes[124..128].copy_from_slice(&(n as u32).to_le_bytes());
    let (t0, lat0, lon0, heading) = (575_644.0, 0.637_67, -1.440_8, -0.739f64);
    let dt = 1.4e-5;
    for i in 0..n {
        let t = i.saturating_sub(repeated) as f64 * dt;
        let along = 60.0 * t;
        let lat = lat0 + along * heading.cos() / 6_371_000.0;
        let lon = lon0 + along * heading.sin() / (6_371_000.0 * lat0.cos());
        let scan = 0.35 * (std::f64::consts::TAU * 30.0 * t).sin();
        // Repeated times with ranges of their own (identical records are refused as copies).
        let range = 830.0 / scan.cos() + if i < repeated { i as f64 * 1e-3 } else { 0.0 };
        let returns = if i % 3 == 0 { 2u8 } else { 1 };
        bytes.extend_from_slice(&(t0 + t).to_le_bytes());
        bytes.push(returns);
        for slot in [range, range + 4.0, 0.0, 0.0] {
            bytes.extend_from_slice(&(slot as f32).to_le_bytes());
        }
        for _ in 0..4 {
            bytes.extend_from_slice(&100u16.to_le_bytes());
        }
        // Plus a jitter of ±0.2 mrad from record to record (16 cm at this range), which only
        // each record's own pose gives: interpolating a 200 Hz trajectory would miss it.
        let jitter = 2e-4 * (((i * 7919) % 13) as f64 - 6.0) / 6.0;
        let roll = 0.01 * (std::f64::consts::TAU * t / 3.0).sin() + jitter;
        for v in [scan, roll, 0.016, heading] {
            bytes.extend_from_slice(&(v as f32).to_le_bytes());
        }
        bytes.extend_from_slice(&lat.to_le_bytes());
        bytes.extend_from_slice(&lon.to_le_bytes());
        bytes.extend_from_slice(&1140.0f32.to_le_bytes());
    }
    bytes
}

/// A CSD whose first chunk of returns shares one time cannot be placed chunk by chunk (one
/// epoch): exit 2 naming the file, nothing written.
#[test]
fn a_csd_whose_first_chunk_has_one_time_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("stuck.csd");
    std::fs::write(&path, synthetic_csd(20_000, 9_000)).unwrap();
    let out = dir.path().join("stuck.las");
    let o = georef(&path, &out, "ecef", &[]);
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("stuck.csd") && err.contains("share one time"),
        "{err}"
    );
    assert!(!out.exists());
}
