//! Hostile configuration and values (issue 16, "Unbounded" and "Messages that mislead"): every
//! size-driving key and option has an upper bound, named in the error with the file, the key,
//! the value and the bound (exit 2, nothing written); an unrepresentable point is blamed on
//! the input value that produced it; the missing-GPU notice comes once per process.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use rigor::io::las::{LasOptions, LasPoint, LasWriter};
use rigor::observations::Pulse;
use rigor::simulate::{SimConfig, Simulation};

use super::common::{line, rigor_bin, write_binary, write_sbet};

fn run(dir: &Path, args: &[&str]) -> Output {
    Command::new(rigor_bin())
        .current_dir(dir)
        .args(args)
        .output()
        .unwrap()
}

/// Exit 2, no panic, every word in stderr, none of `absent`.
fn assert_refused(o: &Output, words: &[&str], absent: &[&str]) -> String {
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    println!("{}", err.trim_end());
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    for w in words {
        assert!(err.contains(w), "stderr lacks {w:?}: {err}");
    }
    for w in absent {
        assert!(!err.contains(w), "stderr has {w:?}: {err}");
    }
    err
}

/// The names in `dir`, sorted.
fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn sim_toml_size_keys_are_bounded_and_named() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path();
    // (sim.toml text, words the message must hold: the key, the value, the bound)
    let cases: [(&str, &[&str]); 7] = [
        (
            "[scanner]\npulse_rate_hz = 1e12\n",
            &["scanner.pulse_rate_hz", "1000000000000", "10000000"],
        ),
        (
            "[scene]\ntrees = 10000000\n",
            &["scene.trees", "10000000", "1000000"],
        ),
        (
            "[scene]\nbuildings = 100000000\n",
            &["scene.buildings", "100000000", "at most 20000"],
        ),
        (
            "[output]\ncontrol_points = 10000000\n",
            &["output.control_points", "10000000", "100000"],
        ),
        // 100 km at 60 m/s is 1667 s: 8.3e9 pulses at 5 MHz.
        (
            "[scanner]\npulse_rate_hz = 5e6\n[flight]\nlength_m = 100000\n",
            &["scanner.pulse_rate_hz", "pulses per strip", "1e9"],
        ),
        (
            "[flight]\nspeed_m_s = 1e-6\n",
            &["flight.speed_m_s", "3600"],
        ),
        (
            "[flight]\nstrips = 1000\n",
            &["flight.strips", "1000", "99"],
        ),
    ];
    for (text, words) in cases {
        std::fs::write(p.join("sim.toml"), text).unwrap();
        let start = std::time::Instant::now();
        let o = run(p, &["simulate", "--config", "sim.toml", "-o", "block"]);
        let mut all = vec!["sim.toml"];
        all.extend_from_slice(words);
        assert_refused(&o, &all, &[]);
        assert!(
            start.elapsed().as_secs() < 30,
            "{text}: refused only after work"
        );
        assert!(!p.join("block").exists(), "{text}: output folder created");
    }
    // The bounds do not refuse the presets.
    for preset in rigor::simulate::config::PRESETS {
        SimConfig::preset(preset).unwrap().validate().unwrap();
    }
}

#[test]
fn a_million_trees_are_placed_in_seconds() {
    // The bound is usable: placement is not quadratic in the count.
    let mut c = SimConfig::preset("strip").unwrap();
    c.site.size_m = [20_000.0, 20_000.0];
    c.scene.trees = 1_000_000;
    c.scene.buildings = 100;
    let start = std::time::Instant::now();
    let sim = Simulation::new(c).unwrap();
    let secs = start.elapsed().as_secs_f64();
    println!("scene with 10⁶ trees: {secs:.1} s");
    assert!(secs < 60.0, "{secs} s");
    let _ = sim;
}

#[test]
fn precision_samples_are_bounded() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path();
    std::fs::write(p.join("sensor.toml"), "[scanner]\nangle_factor = 2.0\n").unwrap();
    let start = std::time::Instant::now();
    let o = run(
        p,
        &[
            "precision",
            "--sensor",
            "sensor.toml",
            "--agl",
            "1000",
            "--half-fov",
            "20",
            "--samples",
            "100000000",
            "--plot",
            "s.png",
        ],
    );
    assert_refused(&o, &["--samples", "100000000", "100001"], &[]);
    assert!(start.elapsed().as_secs() < 10);
    assert!(!p.join("s.png").exists());
}

/// A 2-second level line at 1200 m (or `height`), its pulses with `range` at record 3.
fn strip(dir: &Path, height: f64, range_at_3: f64) -> (PathBuf, PathBuf, PathBuf) {
    let l = rigor::simulate::flat::FlatLine {
        speed: 60.0,
        trajectory_rate: 100.0,
        ..line(45.0, 9.0, height, 1.1, 1000.0, 2.0)
    };
    let sbet = dir.join("l.out");
    write_sbet(&l, &sbet);
    let pulses: Vec<Pulse> = (0..2000)
        .map(|i| Pulse {
            time: 1000.0 + i as f64 * 9e-4,
            range: if i == 2 { range_at_3 } else { 1200.0 },
            scan_angle_deg: ((i as f64) * 0.1).sin() * 10.0,
            along_track_deg: 0.0,
            return_number: 1,
            number_of_returns: 1,
            intensity: 7,
        })
        .collect();
    let obs = dir.join("l.obs");
    write_binary(&obs, &pulses);
    let sensor = dir.join("sensor.toml");
    std::fs::write(&sensor, "[scanner]\nangle_factor = 2.0\n").unwrap();
    (sbet, obs, sensor)
}

fn georef(dir: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "georef",
        "--trajectory",
        "l.out",
        "--observations",
        "l.obs",
        "--sensor",
        "sensor.toml",
        "-o",
        "x.laz",
    ];
    args.extend_from_slice(extra);
    run(dir, &args)
}

#[test]
fn out_of_range_points_blame_the_input_not_the_output_scale() {
    // A range of 10¹² m at record 3.
    let d = tempfile::tempdir().unwrap();
    strip(d.path(), 1200.0, 1e12);
    let before = names(d.path());
    let o = georef(d.path(), &[]);
    assert_refused(&o, &["l.obs", "record 3", "range"], &["coarser", "x.laz"]);
    assert_eq!(names(d.path()), before, "a file was left behind");

    // A trajectory height of 10¹² m.
    let d = tempfile::tempdir().unwrap();
    strip(d.path(), 1e12, 1200.0);
    let before = names(d.path());
    let o = georef(d.path(), &[]);
    assert_refused(&o, &["l.out"], &["coarser", "x.laz"]);
    assert_eq!(names(d.path()), before, "a file was left behind");

    // Plausible inputs, a scale too fine for the strip (±215 m around the offset): then the
    // scale is at fault, and the message says so.
    let d = tempfile::tempdir().unwrap();
    strip(d.path(), 1200.0, 1200.0);
    let before = names(d.path());
    let o = georef(d.path(), &["--scale", "1e-7"]);
    assert_refused(&o, &["x.laz", "record", "coarser --scale"], &[]);
    assert_eq!(names(d.path()), before, "a file was left behind");
}

#[test]
fn a_verify_grid_beyond_memory_is_refused_naming_the_strip() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path();
    std::fs::write(
        p.join("project.toml"),
        "sensor = \"s.toml\"\ncrs = \"utm:32N\"\n[[strip]]\nname = \"L01\"\ntrajectory = \"L01.out\"\nobservations = \"L01.obs\"\n",
    )
    .unwrap();
    std::fs::create_dir_all(p.join("out")).unwrap();
    let wkt = "utm:32N".parse::<rigor::crs::Crs>().unwrap().wkt().unwrap();
    let mut w = LasWriter::create(
        &p.join("out/L01.las"),
        LasOptions {
            crs_wkt: wkt,
            offset: [500000.0, 5000000.0, 0.0],
            scale: [0.001; 3],
            ..Default::default()
        },
    )
    .unwrap();
    // Two points 2000 km apart: a stray point that asks for 10¹¹ cells.
    for (x, y) in [(0.0, 0.0), (2.0e6, 2.0e6)] {
        let pt = LasPoint {
            x: 500000.0 - 1.0e6 + x,
            y: 5000000.0 - 1.0e6 + y,
            z: 100.0,
            gps_time: 1.0,
            intensity: 0,
            return_number: 1,
            number_of_returns: 1,
            scan_angle_deg: 0.0,
            point_source_id: 1,
            classification: 2,
        };
        w.write(&pt, &[]).unwrap();
    }
    w.finish().unwrap();
    let start = std::time::Instant::now();
    let o = run(p, &["verify", "--project", "project.toml"]);
    assert_refused(&o, &["out/L01.las", "--cell", "GB"], &[]);
    assert!(start.elapsed().as_secs() < 10);
    assert_eq!(names(&p.join("out")), ["L01.las"], "verify wrote files");
}

#[test]
fn the_missing_gpu_notice_comes_once_per_process() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path();
    super::common::tiny_block(p, 2);
    // planes georeferences both strips and computes the cell moments: three device choices.
    let o = run(
        p,
        &["planes", "--project", "project.toml", "--device", "auto"],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!err.contains("panicked"), "{err}");
    let n = err.matches("no hardware GPU adapter").count();
    assert!(n <= 1, "the notice came {n} times:\n{err}");
}
