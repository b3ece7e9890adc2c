//! Projects from delivered strips (FORMATS.md "Project file", `points = `; MODEL.md §8): a
//! simulated block, georeferenced with the nominal sensor by `rigor planes`, is given again as
//! delivered LAS/LAZ strips with the same trajectories and sensor file. Planes, adjust, verify
//! and report run on it as on the raw block: the estimates recover the injected truth within
//! 3σ and agree with the raw block's to a small fraction of σ, and the adjusted strips keep
//! every delivered field and VLR while their points match the raw block's adjusted points. A
//! mixed block (one raw strip, the rest delivered) runs too, and bad projects are refused with
//! exit code 2.

use std::path::Path;

use std::time::Instant;

use rigor::crs::Crs;
use rigor::frames::utm::UtmZone;
use rigor::io::las::{LasOptions, LasPoint, LasWriter, read_info, read_points};
use rigor::simulate::{Simulation, write_block};
use serde_json::Value;

use super::adjust::{compare, config};
use super::common::{las_points, rewrite, rigor_in, rigor_ok};

const ESTIMATE: &str = "scan_angle_offset,scan_angle_scale,boresight_y,boresight_z,strip_down";

/// `rigor adjust` of `project` (results in `out`); its adjustment.json.
fn adjust(dir: &Path, project: &str, out: &str, strips: bool) -> Value {
    let mut args = vec!["adjust", "--estimate", ESTIMATE, "--project", project];
    if !strips {
        args.push("--no-strips");
    }
    rigor_ok(dir, &args);
    let text = std::fs::read_to_string(dir.join(out).join("adjustment.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

/// The simulator's project.toml with results in `out` and each strip whose `points(name)`
/// says so given as delivered points instead of its observations.
fn derived_project(dir: &Path, file: &str, out: &str, points: impl Fn(&str) -> Option<String>) {
    let raw = std::fs::read_to_string(dir.join("project.toml")).unwrap();
    let mut text = String::new();
    for line in raw.lines() {
        let line = match line.strip_prefix("observations = \"") {
            Some(rest) => {
                let name = rest.trim_end_matches(".obs\"");
                match points(name) {
                    Some(p) => format!("points = \"{p}\""),
                    None => line.to_string(),
                }
            }
            None if line == "dir = \"out\"" => format!("dir = \"{out}\""),
            None => line.to_string(),
        };
        text.push_str(&line);
        text.push('\n');
    }
    assert!(text.contains("points = ") && text.contains(out), "{text}");
    std::fs::write(dir.join(file), text).unwrap();
}

/// Every estimate against the truth (|z| < 3); the rows.
fn within_3_sigma(dir: &Path, label: &str, doc: &Value) -> Vec<(String, f64, f64, f64)> {
    assert_eq!(doc["converged"], true, "{label}: {doc}");
    let rows = compare(dir, doc);
    assert_eq!(rows.len(), 4 + 3, "{label}: {rows:?}");
    for (name, est, sigma, truth) in &rows {
        let z = (est - truth) / sigma;
        eprintln!(
            "{label:<9} {name:<22} estimate {est:+.7} truth {truth:+.7} σ {sigma:.7} z {z:+.2}"
        );
        assert!(
            z.abs() < 3.0,
            "{label} {name}: {est} vs truth {truth}, σ {sigma}"
        );
    }
    rows
}

/// The largest |estimate − raw estimate| / σ_raw and |σ / σ_raw − 1| over the unknowns.
fn against_raw(raw: &[(String, f64, f64, f64)], other: &[(String, f64, f64, f64)]) -> (f64, f64) {
    let (mut dz, mut ds) = (0.0f64, 0.0f64);
    for ((n, e, s, _), (m, f, t, _)) in raw.iter().zip(other) {
        assert_eq!(n, m);
        dz = dz.max((f - e).abs() / s);
        ds = ds.max((t / s - 1.0).abs());
    }
    (dz, ds)
}

/// `from` again as `to` (LAS) with classification, user data and a VLR of its own.
fn with_fields_of_its_own(from: &Path, to: &Path) {
    let mut i = 0usize;
    rewrite(
        from,
        to,
        |b| {
            b.point_format.is_compressed = false;
            b.vlrs.push(las::Vlr {
                user_id: "delivery".into(),
                record_id: 4711,
                description: "the contractor's own record".into(),
                data: b"kept as it is".to_vec(),
            });
        },
        |p| {
            p.classification = las::point::Classification::new([1, 2, 6][i % 3]).unwrap();
            p.user_data = (i % 251) as u8;
            i += 1;
        },
    );
}

#[test]
fn a_block_of_delivered_strips_adjusts_as_its_raw_block_does() {
    let start = Instant::now();
    let d = tempfile::tempdir().unwrap();
    let p = d.path();
    let sim = Simulation::new(config(2, 700.0, 50_000.0)).unwrap();
    write_block(&sim, p, &|_, _, _| {}).unwrap();
    // The raw block: `rigor planes` georeferences every strip with the nominal sensor into
    // out/<strip>.laz, the delivered strips of the blocks below.
    rigor_ok(p, &["planes", "--project", "project.toml"]);
    let raw_doc = adjust(p, "project.toml", "out", true);
    let raw_s = start.elapsed().as_secs_f64();
    let raw = within_3_sigma(p, "raw", &raw_doc);

    // ψ of a strip delivered with the calibration given: its coordinates' quantisation only.
    rigor_ok(
        p,
        &[
            "tpu",
            "--points",
            "out/L03.laz",
            "--trajectory",
            "L03.out",
            "--accuracy",
            "L03.smrmsg",
            "--sensor",
            "sensor.toml",
            "--report",
            "psi.json",
            "-o",
            "psi.laz",
        ],
    );
    let psi: Value =
        serde_json::from_str(&std::fs::read_to_string(p.join("psi.json")).unwrap()).unwrap();
    let along = &psi["along_track"];
    let psi_max = along["min_deg"]
        .as_f64()
        .unwrap()
        .abs()
        .max(along["max_deg"].as_f64().unwrap().abs())
        .to_radians();
    let r_max = psi["range_m"][1].as_f64().unwrap();
    eprintln!(
        "ψ of delivered L03: mean {:+.2e}°, std {:.2e}°, max |ψ| {psi_max:.2e} rad; max |ψ|·r {:.2} mm",
        along["mean_deg"].as_f64().unwrap(),
        along["std_deg"].as_f64().unwrap(),
        1e3 * psi_max * r_max
    );
    assert!(psi_max * r_max < 1e-3, "ψ·r {} m", psi_max * r_max);

    // The delivered block: the same strips as delivered points, L02 with fields of its own.
    std::fs::create_dir_all(p.join("del")).unwrap();
    with_fields_of_its_own(&p.join("out/L02.laz"), &p.join("del/L02.las"));
    derived_project(p, "delivered.toml", "out_delivered", |n| {
        Some(if n == "L02" {
            "del/L02.las".into()
        } else {
            format!("out/{n}.laz")
        })
    });
    let t = Instant::now();
    rigor_ok(p, &["planes", "--project", "delivered.toml"]);
    let del_doc = adjust(p, "delivered.toml", "out_delivered", true);
    let del_s = t.elapsed().as_secs_f64();
    let del = within_3_sigma(p, "delivered", &del_doc);
    let (dz, ds) = against_raw(&raw, &del);
    eprintln!(
        "delivered vs raw: estimates differ by ≤ {dz:.4} σ, σ by ≤ {:.3} % (raw block {raw_s:.1} s, delivered {del_s:.1} s)",
        100.0 * ds
    );
    assert!(dz < 0.05 && ds < 0.01, "{dz} σ, {ds}");
    assert_eq!(
        raw_doc["points_used"], del_doc["points_used"],
        "the same tie points"
    );

    // The adjusted delivered strip: every record and field of the delivery, x, y, z adjusted
    // (the raw block's adjusted points within 1 mm), σ, plane_id and residual added.
    let adjusted = p.join("out_delivered/adjusted/L02.laz");
    let info = read_info(&adjusted).unwrap();
    assert_eq!(
        info.extra_dims,
        [
            "sigma_x",
            "sigma_y",
            "sigma_z",
            "total_thu",
            "total_tvu",
            "plane_id",
            "residual"
        ]
    );
    let output = las::Reader::from_path(&adjusted).unwrap();
    assert!(
        output
            .header()
            .all_vlrs()
            .any(|v| v.user_id == "delivery" && v.record_id == 4711 && v.data == b"kept as it is"),
        "the delivery's own VLR"
    );
    let a = las_points(&p.join("del/L02.las"));
    let b = las_points(&adjusted);
    assert_eq!(a.len(), b.len());
    for (k, (x, y)) in a.iter().zip(&b).enumerate() {
        assert!(
            x.classification == y.classification
                && x.user_data == y.user_data
                && x.gps_time == y.gps_time
                && x.intensity == y.intensity
                && x.return_number == y.return_number
                && x.number_of_returns == y.number_of_returns
                && x.point_source_id == y.point_source_id
                && x.scan_angle == y.scan_angle,
            "record {}: {x:?} → {y:?}",
            k + 1
        );
    }
    let (ours, ours_e) = read_points(&adjusted).unwrap();
    let (theirs, theirs_e) = read_points(&p.join("out/adjusted/L02.laz")).unwrap();
    assert_eq!(ours.len(), theirs.len());
    let (mut worst, mut sum_sq, mut moved, mut worst_sigma) = (0.0f64, 0.0, 0.0f64, 0.0f64);
    for (k, (o, t)) in ours.iter().zip(&theirs).enumerate() {
        assert_eq!(o.gps_time, t.gps_time, "record {}", k + 1);
        let d = [o.x - t.x, o.y - t.y, o.z - t.z];
        worst = d.iter().fold(worst, |w, v| w.max(v.abs()));
        sum_sq += d.iter().map(|v| v * v).sum::<f64>();
        let q = &a[k];
        moved = moved.max((o.z - q.z).abs());
        for i in 0..5 {
            worst_sigma = worst_sigma.max((ours_e[k][i] / theirs_e[k][i] - 1.0).abs() as f64);
        }
        assert_eq!(ours_e[k][5], theirs_e[k][5], "plane_id of record {}", k + 1);
    }
    let rms = (sum_sq / ours.len() as f64).sqrt();
    eprintln!(
        "adjusted L02: {} points, delivered vs raw block ≤ {:.4} mm per axis (RMS {:.3} mm), σ within {:.3} %; the adjustment moved heights by up to {:.1} mm",
        ours.len(),
        1e3 * worst,
        1e3 * rms,
        100.0 * worst_sigma,
        1e3 * moved
    );
    assert!(worst <= 1.0005e-3 && rms < 1e-3, "{worst} m, RMS {rms} m");
    assert!(worst_sigma < 0.01, "σ {worst_sigma}");
    assert!(moved > 0.01, "the adjustment moved the points");

    // verify and report work on it unchanged.
    let text = rigor_ok(p, &["verify", "--project", "delivered.toml"]);
    assert!(
        text.contains("== before ==") && text.contains("== after =="),
        "{text}"
    );
    let v: Value = serde_json::from_str(
        &std::fs::read_to_string(p.join("out_delivered/verification.json")).unwrap(),
    )
    .unwrap();
    assert!(v.is_object(), "{v}");
    rigor_ok(p, &["report", "--project", "delivered.toml"]);
    let html = std::fs::read_to_string(p.join("out_delivered/report.html")).unwrap();
    assert!(
        html.contains("del/L02.las (delivered points)"),
        "report lists the delivery"
    );

    // A mixed block: L01 raw, the others delivered.
    derived_project(p, "mixed.toml", "out_mixed", |n| {
        (n != "L01").then(|| format!("out/{n}.laz"))
    });
    rigor_ok(p, &["planes", "--project", "mixed.toml"]);
    let mixed = within_3_sigma(p, "mixed", &adjust(p, "mixed.toml", "out_mixed", false));
    let (dz, ds) = against_raw(&raw, &mixed);
    eprintln!(
        "mixed vs raw: estimates differ by ≤ {dz:.4} σ, σ by ≤ {:.3} %",
        100.0 * ds
    );
    assert!(dz < 0.05 && ds < 0.01, "{dz} σ, {ds}");

    // A delivered strip outside (part of) its trajectory is refused, nothing left behind.
    let sbet = std::fs::read(p.join("L03.out")).unwrap();
    let half = sbet.len() / 136 / 2 * 136;
    std::fs::write(p.join("cut.out"), &sbet[..half]).unwrap();
    let cut = std::fs::read_to_string(p.join("delivered.toml"))
        .unwrap()
        .replace("trajectory = \"L03.out\"", "trajectory = \"cut.out\"")
        .replace("out_delivered", "out_cut");
    std::fs::write(p.join("cut.toml"), cut).unwrap();
    let o = rigor_in(p, &["planes", "--project", "cut.toml"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("L03.laz") && err.contains("record") && err.contains("outside the trajectory"),
        "{err}"
    );
    assert!(!p.join("out_cut/L03.laz").exists() && !p.join("out_cut/planes.json").exists());
    eprintln!("test took {:.1} s", start.elapsed().as_secs_f64());
}

/// A few points in `crs` as a delivered LAS.
fn tiny_las(path: &Path, crs: Crs) {
    let mut w = LasWriter::create(
        path,
        LasOptions {
            crs_wkt: crs.wkt().unwrap(),
            offset: [500_000.0, 5_000_000.0, 0.0],
            scale: [0.001; 3],
            ..Default::default()
        },
    )
    .unwrap();
    for k in 0..3 {
        let point = LasPoint {
            x: 500_000.0 + f64::from(k),
            y: 5_000_000.0,
            z: 400.0,
            gps_time: 1000.0 + f64::from(k),
            return_number: 1,
            number_of_returns: 1,
            ..Default::default()
        };
        w.write(&point, &[]).unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn both_observations_and_points_or_another_crs_is_bad_input() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path();
    let head = "sensor = \"sensor.toml\"\ncrs = \"utm:32N\"\n";
    let strip = "[[strip]]\nname = \"L01\"\ntrajectory = \"L01.out\"\n";
    let refused = |project: &str, wants: &[&str]| {
        std::fs::write(p.join("project.toml"), project).unwrap();
        for verb in ["planes", "adjust"] {
            let o = rigor_in(p, &[verb, "--project", "project.toml"]);
            let err = String::from_utf8_lossy(&o.stderr);
            assert_eq!(o.status.code(), Some(2), "{verb}: {err}");
            for w in wants {
                assert!(err.contains(w), "{verb}: {w:?} not in {err}");
            }
            assert!(!p.join("out").exists(), "{verb} wrote something");
        }
    };
    refused(
        &format!("{head}{strip}observations = \"L01.obs\"\npoints = \"L01.laz\"\n"),
        &["L01", "'observations'", "'points'"],
    );
    tiny_las(
        &p.join("L33.las"),
        Crs::Utm(UtmZone::new(33, true).unwrap()),
    );
    refused(
        &format!("{head}{strip}points = \"L33.las\"\n"),
        &["L01", "L33.las", "UTM zone 33N", "UTM zone 32N"],
    );
    tiny_las(&p.join("ecef.las"), Crs::Ecef);
    refused(
        &format!("sensor = \"sensor.toml\"\ncrs = \"utm\"\n{strip}points = \"ecef.las\"\n"),
        &["L01", "geocentric", "UTM"],
    );
}
