//! Output in any CRS (MODEL.md §5, §6): coordinates and σ against pyproj, `rigor georef` end to
//! end in EPSG:4979, EPSG:2154 and EPSG:28992 against pyproj on the same strip's ECEF output,
//! CRSs read back from delivered LAS files (WKT record, GeoTIFF keys), and bad CRSs → exit 2.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use rigor::crs::Crs;
use rigor::frames::{Mat3, Vec3, ecef_to_geodetic};
use rigor::georef::output::OutputFrame;
use rigor::observations::Pulse;
use rigor::simulate::flat::FlatLine;

use super::common::{line, rigor_bin, write_binary, write_sbet};

fn fixture(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .join(p)
}

/// fixtures/crs_vectors.csv (fixtures/make_crs_vectors.py, pyproj): rigor's coordinates within
/// 1 mm, σ and THU/TVU within 0.1 %, and `to_ecef` back within 0.01 mm, in every CRS there
/// (rigor's own EPSG:4979 and UTM, and PROJ's national grids, State Plane in US feet, UTM on
/// ED50 with a Helmert shift, a non-conformal LAEA and a compound CRS with the EGM96 geoid).
#[test]
fn coordinates_and_sigma_match_pyproj() {
    let text = std::fs::read_to_string(fixture("crs_vectors.csv")).unwrap();
    let mut rows = text.lines();
    let head: Vec<&str> = rows.next().unwrap().split(',').collect();
    let (mut worst_mm, mut worst_sigma, mut worst_back_mm) = (0.0f64, 0.0f64, 0.0f64);
    let mut n = 0;
    for row in rows {
        // The operation's description holds no commas in these rows.
        let f: Vec<&str> = row.split(',').collect();
        assert_eq!(f.len(), head.len(), "{row}");
        let num = |i: usize| f[i].parse::<f64>().unwrap();
        let crs: Crs = f[0].parse().unwrap();
        let frame = OutputFrame::new(crs.clone()).unwrap();
        if let Some((op, _, _)) = frame.operation() {
            // The same datum transformation (names of conversions vary between EPSG releases).
            let first = op.split(" + ").next().unwrap().to_ascii_lowercase();
            assert!(
                f[1].to_ascii_lowercase().contains(&first),
                "{}: rigor uses \"{op}\", pyproj \"{}\"",
                f[0],
                f[1]
            );
        }
        let ecef = [num(2), num(3), num(4)];
        let [xx, xy, xz, yy, yz, zz] = [num(5), num(6), num(7), num(8), num(9), num(10)];
        let cov = Mat3::new(xx, xy, xz, xy, yy, yz, xz, yz, zz);
        let want = [num(11), num(12), num(13)];
        let (got, s) = frame.project_covariance(ecef, &cov);
        // Deviations in metres: degrees on the 6371 km sphere, CRS units by their size.
        let (lat, _, _) = ecef_to_geodetic(&Vec3::from(ecef));
        let (hu, vu) = match &crs {
            Crs::Proj(p) => (p.unit.metres, p.vertical.as_ref().map_or(1.0, |v| v.metres)),
            _ => (1.0, 1.0),
        };
        let d = if crs.is_geographic() {
            let r = 6_371_000.0f64;
            [
                (got[0] - want[0]).to_radians() * r * lat.cos(),
                (got[1] - want[1]).to_radians() * r,
                got[2] - want[2],
            ]
        } else {
            [
                (got[0] - want[0]) * hu,
                (got[1] - want[1]) * hu,
                (got[2] - want[2]) * vu,
            ]
        };
        let mm = d.iter().fold(0.0f64, |m, v| m.max(v.abs())) * 1e3;
        assert!(mm < 1.0, "{}: {got:?} vs pyproj {want:?} ({mm} mm)", f[0]);
        let expected = [num(14), num(15), num(16), num(17), num(18)];
        let mine = [s.sigma[0], s.sigma[1], s.sigma[2], s.total_thu, s.total_tvu];
        for (k, (a, b)) in mine.iter().zip(expected).enumerate() {
            let rel = (a - b).abs() / b;
            worst_sigma = worst_sigma.max(rel);
            assert!(
                rel < 1e-3,
                "{} σ[{k}]: {a} vs pyproj's Jacobian {b} ({rel:e})",
                f[0]
            );
        }
        let back = frame.to_ecef(want).unwrap();
        let back_mm = (Vec3::from(back) - Vec3::from(ecef)).norm() * 1e3;
        assert!(back_mm < 0.01, "{}: to_ecef off by {back_mm} mm", f[0]);
        worst_mm = worst_mm.max(mm);
        worst_back_mm = worst_back_mm.max(back_mm);
        n += 1;
    }
    assert!(n >= 30, "{n} rows");
    println!(
        "{n} points vs pyproj: coordinates within {worst_mm:.2e} mm, σ/THU/TVU within \
         {worst_sigma:.2e} relative, to_ecef within {worst_back_mm:.2e} mm"
    );
}

/// Without the height factor N/(N+h), M/(M+h) the UTM grid σ of a point 2.6 km up are 4e-4 too
/// large: pyproj's Jacobian (fixtures/crs_vectors.csv, EPSG:32632 at 2600 m) tells them apart.
#[test]
fn utm_sigma_carries_the_height_factor() {
    let text = std::fs::read_to_string(fixture("crs_vectors.csv")).unwrap();
    let row = text
        .lines()
        .find(|l| l.starts_with("EPSG:32632,"))
        .expect("a UTM row");
    let f: Vec<f64> = row.split(',').skip(2).map(|v| v.parse().unwrap()).collect();
    let ecef = [f[0], f[1], f[2]];
    let cov = Mat3::new(f[3], f[4], f[5], f[4], f[6], f[7], f[5], f[7], f[8]);
    let zone = rigor::frames::utm::UtmZone::new(32, true).unwrap();
    let (_, s) = OutputFrame::Utm(zone).project_covariance(ecef, &cov);
    let (lat, lon, h) = ecef_to_geodetic(&Vec3::from(ecef));
    assert!(h > 2500.0);
    // The same without the factor: k·R(γ) alone.
    let enu = rigor::frames::ecef_to_enu_rotation(lat, lon);
    let j = zone.forward(lat, lon).enu_to_grid() * enu;
    let c = j * cov * j.transpose();
    for k in 0..2 {
        let want = f[12 + k];
        let with = (s.sigma[k] - want).abs() / want;
        let without = (c[(k, k)].sqrt() - want).abs() / want;
        assert!(with < 2e-5, "axis {k}: {with:e}");
        assert!(
            without > 2e-4,
            "axis {k}: without the factor only {without:e} off"
        );
    }
}

struct Strip {
    dir: tempfile::TempDir,
    sbet: PathBuf,
    obs: PathBuf,
    sensor: PathBuf,
}

const SENSOR: &str = "[scanner]\nangle_factor = 2.0\n[mounting]\nboresight_deg = [0.01, 0.02, 0.03]\nlever_arm_m = [0.1, 0.2, -0.5]\n";

fn strip(lat: f64, lon: f64) -> Strip {
    let dir = tempfile::tempdir().unwrap();
    let line = FlatLine {
        wander: -0.4,
        speed: 60.0,
        trajectory_rate: 100.0,
        ..line(lat, lon, 1200.0, 1.1, 1000.0, 2.0)
    };
    let sbet = dir.path().join("l.out");
    write_sbet(&line, &sbet);
    let pulses: Vec<Pulse> = (0..3000)
        .map(|i| Pulse {
            time: 1000.0 + i as f64 * 6.5e-4,
            range: 1200.0 + (i % 50) as f64,
            scan_angle_deg: ((i as f64) * 0.1).sin() * 18.0,
            along_track_deg: 0.0,
            return_number: 1,
            number_of_returns: 1,
            intensity: 7,
        })
        .collect();
    let obs = dir.path().join("l.obs");
    write_binary(&obs, &pulses);
    let sensor = dir.path().join("sensor.toml");
    std::fs::write(&sensor, SENSOR).unwrap();
    Strip {
        dir,
        sbet,
        obs,
        sensor,
    }
}

fn georef(s: &Strip, out: &Path, extra: &[&str]) -> Output {
    Command::new(rigor_bin())
        .args(["georef", "--trajectory"])
        .arg(&s.sbet)
        .arg("--observations")
        .arg(&s.obs)
        .arg("--sensor")
        .arg(&s.sensor)
        .args(extra)
        .arg("-o")
        .arg(out)
        .output()
        .unwrap()
}

/// python3 with laspy, lazrs, pyproj: or a loud skip, unless RIGOR_REQUIRE_LASPY=1.
fn have_python() -> bool {
    let ok = Command::new("python3")
        .args(["-c", "import laspy, lazrs, pyproj, numpy"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        assert!(
            !std::env::var("RIGOR_REQUIRE_LASPY").is_ok_and(|v| v == "1"),
            "RIGOR_REQUIRE_LASPY=1 but python3 with laspy, lazrs, pyproj, numpy is missing"
        );
        eprintln!(
            "\n*** SKIPPED pyproj check: python3 with laspy, lazrs, pyproj, numpy is missing ***\n"
        );
    }
    ok
}

/// `rigor georef --crs …` on a strip in France (EPSG:4979, EPSG:2154, EPSG:32631+5773 with the
/// EGM96 geoid) and one in the Netherlands (EPSG:28992): pyproj on the ECEF output of the same
/// strip agrees within 1 mm, and the WKT reads back as the CRS's code.
#[test]
fn georef_in_any_crs_matches_pyproj_on_the_ecef_output() {
    for (lat, lon, runs) in [
        (
            48.85,
            2.35,
            vec![
                ("EPSG:4979", 4979, vec![]),
                ("EPSG:2154", 2154, vec!["--scale", "0.0001"]),
                ("EPSG:32631+5773", 0, vec!["--scale", "0.0001"]),
            ],
        ),
        (
            52.1,
            5.3,
            vec![("EPSG:28992", 28992, vec!["--scale", "0.0001"])],
        ),
    ] {
        let s = strip(lat, lon);
        let ecef = s.dir.path().join("ecef.las");
        let o = georef(&s, &ecef, &["--crs", "ecef", "--scale", "0.0001"]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        for (crs, epsg, extra) in runs {
            let out = s
                .dir
                .path()
                .join(format!("{}.laz", crs.replace([':', '+'], "_")));
            let mut args = vec!["--crs", crs];
            args.extend(extra);
            let o = georef(&s, &out, &args);
            let stdout = String::from_utf8_lossy(&o.stdout);
            assert!(
                o.status.success(),
                "{crs}: {}",
                String::from_utf8_lossy(&o.stderr)
            );
            if crs != "EPSG:4979" {
                assert!(
                    stdout.contains("PROJ: "),
                    "{crs}: the operation is named: {stdout}"
                );
            }
            let info = rigor::io::las::read_info(&out).unwrap();
            assert_eq!(info.crs, Some(crs.parse().unwrap()), "{crs}");
            if crs == "EPSG:4979" {
                assert_eq!(info.scale, [1e-9, 1e-9, 1e-4]);
            }
            let o = Command::new(rigor_bin())
                .arg("info")
                .arg(&out)
                .output()
                .unwrap();
            let text = String::from_utf8_lossy(&o.stdout);
            let name = info.crs.as_ref().unwrap().name();
            assert!(text.contains(&format!("CRS: {name}")), "{text}");
            if epsg != 0 {
                assert!(text.contains(&format!("(EPSG:{epsg})")), "{text}");
            } else {
                assert!(text.contains(&format!("({crs})")), "{text}");
            }
            if !have_python() {
                continue;
            }
            let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/crs_check.py");
            let o = Command::new("python3")
                .arg(script)
                .arg(&ecef)
                .arg(&out)
                .arg(crs)
                .arg(epsg.to_string())
                .arg("0.001")
                .output()
                .unwrap();
            let text = String::from_utf8_lossy(&o.stdout);
            println!("{}", text.trim());
            assert!(
                o.status.success(),
                "crs_check.py {crs}:\n{text}{}",
                String::from_utf8_lossy(&o.stderr)
            );
        }
    }
}

/// The CRS of delivered LAS files: GeoTIFF keys (EPSG codes, leeward's user-defined UTM 11N,
/// a user-defined projection in US feet, a vertical code) and a WKT record
/// (fixtures/make_geotiff_las.py); `rigor info` names it.
#[test]
fn delivered_las_crs_from_geotiff_keys_and_wkt() {
    let read = |name: &str| rigor::io::las::read_crs(&fixture(&format!("las_crs/{name}.las")));
    assert_eq!(
        read("user_defined_utm11n").unwrap(),
        Some(Crs::Utm(
            rigor::frames::utm::UtmZone::new(11, true).unwrap()
        ))
    );
    assert_eq!(
        read("epsg_2154").unwrap(),
        Some("EPSG:2154".parse().unwrap())
    );
    assert_eq!(read("wkt_28992").unwrap().unwrap().epsg(), Some(28992));
    assert_eq!(read("geographic_4326").unwrap().unwrap().epsg(), Some(4326));
    let c = read("user_defined_nad83_utm11n_navd88").unwrap().unwrap();
    assert_eq!(c.to_string(), "EPSG:26911+5703");
    assert_eq!(c.name(), "NAD83 / UTM zone 11N + NAVD88 height");
    // A user-defined transverse Mercator in US survey feet: EPSG:26911's numbers in feet.
    let c = read("user_defined_tm_usft").unwrap().unwrap();
    let Crs::Proj(p) = &c else { panic!("{c:?}") };
    assert!((p.unit.metres - 1200.0 / 3937.0).abs() < 1e-15);
    let (points, _) =
        rigor::io::las::read_points(&fixture("las_crs/user_defined_tm_usft.las")).unwrap();
    let ft = OutputFrame::new(c).unwrap();
    let utm = OutputFrame::new("EPSG:26911".parse().unwrap()).unwrap();
    for p in &points {
        let a = ft.to_ecef([p.x, p.y, p.z]).unwrap();
        let metres = 1200.0 / 3937.0;
        let b = utm.to_ecef([p.x * metres, p.y * metres, p.z]).unwrap();
        assert!((Vec3::from(a) - Vec3::from(b)).norm() < 1e-3, "{a:?} {b:?}");
    }
    // The file's own frame.
    let f = OutputFrame::from_las(&fixture("las_crs/user_defined_utm11n.las")).unwrap();
    assert_eq!(
        f,
        OutputFrame::Utm(rigor::frames::utm::UtmZone::new(11, true).unwrap())
    );
    // Unreadable keys: an error naming the key, exit 2 through a verb; `info` says why.
    let e = read("user_defined_without_projection").unwrap_err();
    assert!(
        e.is_bad_input() && e.to_string().contains("ProjectionGeoKey 3074"),
        "{e}"
    );
    for (name, want) in [
        (
            "user_defined_utm11n",
            "CRS: WGS 84 / UTM zone 11N (EPSG:32611)",
        ),
        ("epsg_2154", "CRS: RGF93 v1 / Lambert-93 (EPSG:2154)"),
        ("wkt_28992", "CRS: Amersfoort / RD New (EPSG:28992)"),
        (
            "user_defined_nad83_utm11n_navd88",
            "CRS: NAD83 / UTM zone 11N + NAVD88 height (EPSG:26911+5703)",
        ),
        (
            "user_defined_without_projection",
            "CRS: unreadable: its GeoTIFF keys",
        ),
    ] {
        let o = Command::new(rigor_bin())
            .arg("info")
            .arg(fixture(&format!("las_crs/{name}.las")))
            .output()
            .unwrap();
        assert!(o.status.success());
        let text = String::from_utf8_lossy(&o.stdout);
        assert!(text.contains(want), "{name}: {text}");
    }
}

/// Unknown or unusable CRSs, and bad scales, are usage errors (exit 2) naming the CRS, with
/// PROJ's reason once; nothing is written.
#[test]
fn bad_crs_and_scale_exit_2() {
    let s = strip(48.85, 2.35);
    let out = s.dir.path().join("x.las");
    for (args, words) in [
        (
            vec!["--crs", "EPSG:99999"],
            vec!["EPSG:99999", "PROJ", "EPSG:4979"],
        ),
        (
            vec!["--crs", "wgs84"],
            vec!["\"wgs84\"", "EPSG:2154", "geographic"],
        ),
        (vec!["--crs", "PROJCS[\"broken\""], vec!["PROJCS", "PROJ"]),
        // NGF-IGN69 heights need IGN's grid, which Debian's proj-data lacks.
        (
            vec!["--crs", "EPSG:5698"],
            vec!["EPSG:5698", "fr_ign_RAF18", "not installed"],
        ),
        (vec!["--crs", "EPSG:2154", "--scale=-1"], vec!["--scale -1"]),
        (
            vec!["--crs", "EPSG:2154", "--scale", "1,2"],
            vec!["--scale 1,2"],
        ),
    ] {
        let o = georef(&s, &out, &args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        for w in words {
            assert!(err.contains(w), "{args:?}: stderr lacks {w:?}: {err}");
        }
        assert!(!out.exists());
    }
    // PROJ's own message appears once.
    let o = georef(&s, &out, &["--crs", "EPSG:99999"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.matches("crs not found").count(), 1, "{err}");
}

/// Project files take the new forms; the verbs that grid the ground (planes, verify) refuse
/// geographic and non-metric CRSs with a clear message (exit 2), as they refuse ECEF.
#[test]
fn project_files_take_any_crs_and_gridding_verbs_refuse_geographic() {
    let dir = tempfile::tempdir().unwrap();
    let project = |crs: &str| {
        let p = dir.path().join("project.toml");
        std::fs::write(
            &p,
            format!(
                "sensor = \"s.toml\"\ncrs = \"{crs}\"\n[[strip]]\nname = \"L01\"\ntrajectory = \"t.out\"\nobservations = \"o.obs\"\n"
            ),
        )
        .unwrap();
        p
    };
    let p = project("EPSG:2154");
    let loaded = rigor::project::Project::load(&p).unwrap();
    assert_eq!(loaded.crs.epsg(), Some(2154));
    match rigor::project::Project::load(&project("EPSG:99999")) {
        Err(e) => assert!(
            e.is_bad_input() && e.to_string().contains("field 'crs'"),
            "{e}"
        ),
        Ok(_) => panic!("EPSG:99999 accepted"),
    }
    for (crs, word) in [
        ("geographic", "geographic"),
        ("EPSG:4326", "geographic"),
        ("EPSG:2263", "US survey foot"),
        ("ecef", "ecef"),
    ] {
        let p = project(crs);
        for verb in ["planes", "verify"] {
            let o = Command::new(rigor_bin())
                .args([verb, "--project"])
                .arg(&p)
                .output()
                .unwrap();
            let err = String::from_utf8_lossy(&o.stderr);
            assert_eq!(o.status.code(), Some(2), "{verb} {crs}: {err}");
            assert!(
                err.contains("projected CRS in metres") && err.contains(word),
                "{verb} {crs}: {err}"
            );
        }
    }
}
