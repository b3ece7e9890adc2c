//! The `rigor` binary end to end: happy paths to LAS and LAZ, and bad input that must give
//! exit code 2, a message naming file, record and field, and no output file.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use rigor::observations::Pulse;

use rigor::simulate::flat::FlatLine;

use super::common::{laspy_check, line, rigor_bin, write_binary, write_sbet};

const SENSOR: &str = "[scanner]\nangle_factor = 2.0\n[mounting]\nboresight_deg = [0.01, 0.02, 0.03]\nlever_arm_m = [0.1, 0.2, -0.5]\n";

struct Strip {
    dir: tempfile::TempDir,
    sbet: PathBuf,
    obs: PathBuf,
    csv: PathBuf,
    sensor: PathBuf,
    pulses: usize,
}

fn strip() -> Strip {
    let dir = tempfile::tempdir().unwrap();
    let line = FlatLine {
        wander: -0.4,
        speed: 60.0,
        trajectory_rate: 100.0,
        ..line(45.0, 9.0, 1200.0, 1.1, 1000.0, 2.0)
    };
    let sbet = dir.path().join("l.out");
    write_sbet(&line, &sbet);
    let pulses: Vec<Pulse> = (0..5000)
        .map(|i| Pulse {
            time: 1000.0 + i as f64 * 3.9e-4,
            range: 1200.0 + (i % 50) as f64,
            scan_angle_deg: ((i as f64) * 0.1).sin() * 10.0,
            along_track_deg: 0.0,
            return_number: 1,
            number_of_returns: 1,
            intensity: 7,
        })
        .collect();
    let obs = dir.path().join("l.obs");
    write_binary(&obs, &pulses);
    let csv = dir.path().join("l.csv");
    rigor::observations::csv::write(&csv, &pulses).unwrap();
    let sensor = dir.path().join("sensor.toml");
    std::fs::write(&sensor, SENSOR).unwrap();
    Strip {
        sbet,
        obs,
        csv,
        sensor,
        pulses: pulses.len(),
        dir,
    }
}

fn georef(traj: &Path, obs: &Path, sensor: &Path, out: &Path, crs: &str) -> Output {
    Command::new(rigor_bin())
        .args(["georef", "--trajectory"])
        .arg(traj)
        .arg("--observations")
        .arg(obs)
        .arg("--sensor")
        .arg(sensor)
        .args(["--crs", crs, "-o"])
        .arg(out)
        .output()
        .unwrap()
}

/// Exit code 2, every `words` in stderr, and nothing left in the output's folder but inputs.
fn assert_bad_input(out: &Output, target: &Path, words: &[&str]) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {err}");
    for w in words {
        assert!(err.contains(w), "stderr lacks {w:?}: {err}");
    }
    assert!(!target.exists(), "a partial output was left behind");
    let leftovers: Vec<_> = std::fs::read_dir(target.parent().unwrap())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
}

#[test]
fn georef_writes_las_and_laz_that_info_reads() {
    let s = strip();
    let dims = ["sigma_x", "sigma_y", "sigma_z", "total_thu", "total_tvu"];
    for (name, crs, epsg) in [
        ("a.las", "utm", 32632),
        ("a.laz", "ecef", 4978),
        ("b.las", "EPSG:32632", 32632),
    ] {
        let out = s.dir.path().join(name);
        let o = georef(&s.sbet, &s.obs, &s.sensor, &out, crs);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let info = rigor::io::las::read_info(&out).unwrap();
        assert_eq!(info.points, s.pulses as u64);
        assert_eq!(info.point_format, 6);
        assert_eq!(info.version, (1, 4));
        assert!(info.crs_wkt.unwrap().contains(&epsg.to_string()));
        assert_eq!(info.extra_dims, dims);
        laspy_check(&out, s.pulses, epsg, &dims);
        let o = Command::new(rigor_bin())
            .arg("info")
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success());
        assert!(String::from_utf8_lossy(&o.stdout).contains(&s.pulses.to_string()));
    }
    // CSV observations give the same points as the binary form.
    let a = s.dir.path().join("csv.las");
    assert!(
        georef(&s.sbet, &s.csv, &s.sensor, &a, "utm")
            .status
            .success()
    );
    let (pa, _) = rigor::io::las::read_points(&a).unwrap();
    let (pb, _) = rigor::io::las::read_points(&s.dir.path().join("a.las")).unwrap();
    assert_eq!(pa.len(), pb.len());
    assert!(
        pa.iter()
            .zip(&pb)
            .all(|(a, b)| a.x == b.x && a.y == b.y && a.z == b.z)
    );
}

#[test]
fn info_describes_trajectory_and_observations() {
    let s = strip();
    let o = Command::new(rigor_bin())
        .arg("info")
        .arg(&s.sbet)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success() && text.contains("401 epochs") && text.contains("100.0 Hz"),
        "{text}"
    );
    let o = Command::new(rigor_bin())
        .arg("info")
        .arg(&s.obs)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("5000 records"), "{text}");
}

#[test]
fn truncated_sbet_is_bad_input() {
    let s = strip();
    let bytes = std::fs::read(&s.sbet).unwrap();
    std::fs::write(&s.sbet, &bytes[..bytes.len() - 40]).unwrap();
    let out = s.dir.path().join("x.las");
    let o = georef(&s.sbet, &s.obs, &s.sensor, &out, "utm");
    assert_bad_input(&o, &out, &["l.out", "136"]);
}

#[test]
fn csv_non_number_is_bad_input_naming_line_and_field() {
    let s = strip();
    let text = std::fs::read_to_string(&s.csv).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let fields: Vec<String> = lines[4000].split(',').map(String::from).collect();
    lines[4000] = format!("{},oops,{}", fields[0], fields[2..].join(","));
    std::fs::write(&s.csv, lines.join("\n")).unwrap();
    let out = s.dir.path().join("x.laz");
    let o = georef(&s.sbet, &s.csv, &s.sensor, &out, "utm");
    assert_bad_input(&o, &out, &["l.csv", "line 4001", "'range'", "'oops'"]);
}

#[test]
fn pulses_outside_the_trajectory_are_bad_input() {
    let s = strip();
    let far: Vec<Pulse> = (0..10)
        .map(|i| Pulse {
            time: 5000.0 + i as f64,
            range: 1000.0,
            scan_angle_deg: 0.0,
            along_track_deg: 0.0,
            return_number: 1,
            number_of_returns: 1,
            intensity: 0,
        })
        .collect();
    write_binary(&s.obs, &far);
    let out = s.dir.path().join("x.las");
    let o = georef(&s.sbet, &s.obs, &s.sensor, &out, "utm");
    assert_bad_input(
        &o,
        &out,
        &["l.obs", "record 1", "'time'", "outside the trajectory"],
    );
}

#[test]
fn some_pulses_outside_are_counted_and_skipped() {
    let s = strip();
    let mut pulses: Vec<Pulse> = (0..100)
        .map(|i| Pulse {
            time: 998.5 + i as f64 * 0.01,
            range: 1000.0,
            scan_angle_deg: 1.0,
            along_track_deg: 0.0,
            return_number: 1,
            number_of_returns: 1,
            intensity: 0,
        })
        .collect();
    pulses.push(Pulse {
        time: 1004.0,
        ..pulses[0]
    });
    write_binary(&s.obs, &pulses);
    let out = s.dir.path().join("x.las");
    let o = georef(&s.sbet, &s.obs, &s.sensor, &out, "utm");
    assert!(o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    // 998.50 … 998.99 are before the first epoch at 999.0; 1004.0 is after the last at 1003.0.
    assert!(
        err.contains("51 of 101 pulses") && err.contains("record 1 "),
        "{err}"
    );
    assert_eq!(rigor::io::las::read_info(&out).unwrap().points, 50);
}

#[test]
fn unknown_sensor_key_is_bad_input() {
    let s = strip();
    std::fs::write(
        &s.sensor,
        format!("{SENSOR}[stochastic]\nrange_mm = 0.02\n"),
    )
    .unwrap();
    let out = s.dir.path().join("x.las");
    let o = georef(&s.sbet, &s.obs, &s.sensor, &out, "utm");
    assert_bad_input(&o, &out, &["sensor.toml", "range_mm"]);
}

#[test]
fn missing_file_and_bad_crs_are_bad_input() {
    let s = strip();
    let out = s.dir.path().join("x.las");
    let o = georef(
        &s.dir.path().join("nope.out"),
        &s.obs,
        &s.sensor,
        &out,
        "utm",
    );
    assert_bad_input(&o, &out, &["nope.out"]);
    let o = georef(&s.sbet, &s.obs, &s.sensor, &out, "utm:99X");
    assert_bad_input(&o, &out, &["utm:99X"]);
    let o = georef(
        &s.sbet,
        &s.obs,
        &s.sensor,
        &s.dir.path().join("x.txt"),
        "utm",
    );
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn precision_prints_one_json_object_and_draws_its_plot() {
    let s = strip();
    let plot = s.dir.path().join("sigma.png");
    let o = Command::new(rigor_bin())
        .args(["precision", "--sensor"])
        .arg(&s.sensor)
        .args([
            "--agl",
            "2000",
            "--half-fov",
            "30",
            "--heading",
            "33",
            "--json",
            "--plot",
        ])
        .arg(&plot)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value =
        serde_json::from_slice(&o.stdout).expect("stdout is one JSON object");
    for axis in ["east", "north", "up"] {
        let (min, mean, max) = (
            v[axis]["min"].as_f64().unwrap(),
            v[axis]["mean"].as_f64().unwrap(),
            v[axis]["max"].as_f64().unwrap(),
        );
        assert!(
            0.0 < min && min <= mean && mean <= max,
            "{axis}: {min} {mean} {max}"
        );
    }
    // Sensor defaults (FORMATS.md): σ_D 0.08 m, σ_r 0.05 m → σ up at nadir √(0.08² + 0.05²).
    assert!(
        (v["up"]["min"].as_f64().unwrap() - (0.08f64.powi(2) + 0.05f64.powi(2)).sqrt()).abs()
            < 1e-6
    );
    assert!(std::fs::read(&plot).unwrap().starts_with(b"\x89PNG"));
    let o = Command::new(rigor_bin())
        .args(["precision", "--sensor"])
        .arg(&s.sensor)
        .args(["--agl", "-3", "--half-fov", "30"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn georef_precision_map_is_a_png() {
    let s = strip();
    let map = s.dir.path().join("map.png");
    let out = s.dir.path().join("m.las");
    let o = Command::new(rigor_bin())
        .args(["georef", "--trajectory"])
        .arg(&s.sbet)
        .arg("--observations")
        .arg(&s.obs)
        .arg("--sensor")
        .arg(&s.sensor)
        .arg("--precision-map")
        .arg(&map)
        .arg("-o")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(std::fs::read(&map).unwrap().starts_with(b"\x89PNG"));
}

/// `rigor convert` writes the CSV's records exactly in the binary form, refuses an empty CSV
/// and a wrong output name, and leaves nothing behind when it refuses.
#[test]
fn convert_writes_the_same_records_in_binary_and_refuses_bad_input() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path();
    let pulses: Vec<Pulse> = (0..70_001)
        .map(|i| Pulse {
            time: 5000.0 + i as f64 * 1e-5 + 1e-9 / 3.0,
            range: 800.0 + (i as f64 * 0.37).sin() * 50.0,
            scan_angle_deg: (i as f64 * 0.011).sin() * 20.0,
            along_track_deg: 0.0,
            return_number: 1,
            number_of_returns: 1,
            intensity: (i % 4000) as u16,
        })
        .collect();
    rigor::observations::csv::write(&p.join("a.csv"), &pulses).unwrap();
    let run = |args: &[&str]| {
        Command::new(rigor_bin())
            .current_dir(p)
            .args(args)
            .output()
            .unwrap()
    };
    let o = run(&["convert", "--observations", "a.csv", "-o", "a.obs"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut back = Vec::new();
    let mut r = rigor::observations::ObservationReader::open(&p.join("a.obs")).unwrap();
    assert_eq!(r.count_hint(), Some(70_001));
    while r.read_chunk(&mut back, 1 << 14).unwrap() > 0 {}
    assert_eq!(back, pulses);
    let before: Vec<_> = std::fs::read_dir(p)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    rigor::observations::csv::write(&p.join("empty.csv"), &[]).unwrap();
    for (args, words) in [
        (
            vec!["convert", "--observations", "empty.csv", "-o", "e.obs"],
            vec!["empty.csv", "no observations"],
        ),
        (
            vec!["convert", "--observations", "a.csv", "-o", "a.laz"],
            vec!["-o", ".obs"],
        ),
        (
            vec!["convert", "--observations", "a.csv", "-o", "./a.csv"],
            vec!["-o"],
        ),
    ] {
        let o = run(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(words.iter().all(|w| err.contains(w)), "{args:?}: {err}");
    }
    let mut after: Vec<_> = std::fs::read_dir(p)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    after.retain(|f| !f.ends_with("empty.csv"));
    let mut before = before;
    before.sort();
    after.sort();
    assert_eq!(after, before);
}

/// `rigor georef --project`: every strip of a simulated block, two at a time, gives the same
/// points and σ as one `rigor georef` per strip; `--las` writes LAS; a bad -o, a strip option
/// beside --project and a broken strip are refused with exit 2 and leave the folder as it was.
#[test]
fn georef_project_equals_one_georef_per_strip_and_refuses_bad_blocks() {
    let dir = tempfile::tempdir().unwrap();
    let sim = super::common::simulate_block(
        dir.path(),
        "[site]\nsize_m = [500.0, 500.0]\n[scene]\nbuildings = 10\ntrees = 20\n[flight]\nstrips = 2\ncross_strips = 1\nlength_m = 300.0\n[scanner]\npulse_rate_hz = 20000.0\n",
    );
    let run = |args: &[&str]| {
        Command::new(rigor_bin())
            .args(args)
            .current_dir(&sim)
            .output()
            .unwrap()
    };
    let project = rigor::project::Project::load(&sim.join("project.toml")).unwrap();
    let names: Vec<String> = project.strips.iter().map(|s| s.name.clone()).collect();
    assert!(names.len() >= 3, "{names:?}");

    let o = run(&[
        "georef",
        "--project",
        "project.toml",
        "--jobs",
        "2",
        "-o",
        "block",
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("2 at a time"), "{stdout}");
    for (i, s) in project.strips.iter().enumerate() {
        let single = sim.join(format!("single_{}.laz", s.name));
        let id = (i + 1).to_string();
        let o = Command::new(rigor_bin())
            .arg("georef")
            .arg("--trajectory")
            .arg(&s.trajectory)
            .arg("--accuracy")
            .arg(s.accuracy.as_ref().unwrap())
            .arg("--observations")
            .arg(s.observations().unwrap())
            .arg("--sensor")
            .arg(&project.sensor)
            .args(["--crs", &project.crs.to_string(), "--strip-id", &id, "-o"])
            .arg(&single)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let block = sim.join("block").join(format!("{}.laz", s.name));
        let (a, ea) = rigor::io::las::read_points(&block).unwrap();
        let (b, eb) = rigor::io::las::read_points(&single).unwrap();
        assert!(a.len() > 1000, "{}: {} points", s.name, a.len());
        assert_eq!(a, b, "{}", s.name);
        assert_eq!(ea, eb, "{}", s.name);
        assert!(a.iter().all(|q| q.point_source_id == i as u16 + 1));
        assert_eq!(ea[0].len(), 5, "σ extra bytes");
    }
    let o = run(&["georef", "--project", "project.toml", "--las", "-o", "las"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for n in &names {
        assert!(sim.join("las").join(format!("{n}.las")).is_file(), "{n}");
    }

    // Refused, with the folder unchanged.
    let before = super::common::snapshot(&sim);
    for (args, words) in [
        (
            vec!["georef", "--project", "project.toml", "-o", "x.laz"],
            vec!["-o x.laz", "folder"],
        ),
        (
            vec![
                "georef",
                "--project",
                "project.toml",
                "--observations",
                "L01.obs",
            ],
            vec!["--observations", "--project"],
        ),
        (
            vec!["georef", "--project", "project.toml", "--jobs", "0"],
            vec!["--jobs 0"],
        ),
    ] {
        let o = run(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        for w in words {
            assert!(err.contains(w), "{args:?}: {w:?} in {err}");
        }
        assert!(
            super::common::snapshot(&sim) == before,
            "{args:?} changed the folder"
        );
    }
    // The last strip's trajectory cut short: every pulse of it lies outside, and no strip of
    // the block is written (the first two, done before, are removed again).
    let last = project.strips.last().unwrap();
    let sbet = std::fs::read(&last.trajectory).unwrap();
    std::fs::write(&last.trajectory, &sbet[..136 * 50]).unwrap();
    let before = super::common::snapshot(&sim);
    let o = run(&["georef", "--project", "project.toml", "-o", "broken"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains(last.trajectory.file_name().unwrap().to_str().unwrap()),
        "{err}"
    );
    assert!(!sim.join("broken").exists(), "{err}");
    assert!(super::common::snapshot(&sim) == before);
}
