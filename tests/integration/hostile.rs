//! The hostile-input suite (issue 16's "silent wrong results"): inputs a mistaken or hostile
//! user gives, each of which once gave points metres off with exit code 0. Each case must now
//! exit with code 2, name the input file and the field (and the record or epoch), and leave
//! no file behind.

use std::path::Path;
use std::process::Command;

use rigor::observations::Pulse;
use rigor::simulate::{SimConfig, Simulation, write_block};
use rigor::trajectory::sbet;

use super::common::{rigor_bin, snapshot, write_binary};

/// A short simulated strip (about 17 000 returns) with its lab files.
fn block(dir: &Path, preset: &str) {
    let mut c = SimConfig::preset(preset).unwrap();
    c.site.size_m = [300.0, 300.0];
    c.flight.length_m = 100.0;
    c.scanner.pulse_rate_hz = 10_000.0;
    c.scene.buildings = 4;
    c.scene.trees = 10;
    write_block(&Simulation::new(c).unwrap(), dir, &|_, _, _| {}).unwrap();
}

fn read_pulses(path: &Path) -> Vec<Pulse> {
    let mut r = rigor::observations::ObservationReader::open(path).unwrap();
    let mut v = Vec::new();
    while r.read_chunk(&mut v, 1 << 16).unwrap() > 0 {}
    v
}

fn write_csv(path: &Path, pulses: &[Pulse]) {
    rigor::observations::csv::write(path, pulses).unwrap();
}

struct Case {
    name: &'static str,
    args: Vec<String>,
    /// Every one of these must appear in the message (the input file, the field, ...).
    expect: Vec<String>,
}

fn strings(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

fn case(name: &'static str, args: &[&str], expect: &[&str]) -> Case {
    Case {
        name,
        args: strings(args),
        expect: strings(expect),
    }
}

/// Runs every case in `dir`: exit code 2, each expected text in stderr, and the folder's files
/// and their bytes unchanged (nothing written, nothing left behind, no input touched).
fn run_cases(dir: &Path, cases: &[Case]) {
    let mut failures = Vec::new();
    for c in cases {
        let before = snapshot(dir);
        let o = Command::new(rigor_bin())
            .current_dir(dir)
            .args(&c.args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        let after = snapshot(dir);
        let missing: Vec<_> = c.expect.iter().filter(|e| !err.contains(*e)).collect();
        if o.status.code() != Some(2) || !missing.is_empty() || after != before {
            let new: Vec<_> = after
                .iter()
                .filter(|f| !before.contains(f))
                .map(|(name, _)| name)
                .collect();
            failures.push(format!(
                "{}: exit {:?}, missing {missing:?}, new files {new:?}\n  {}",
                c.name,
                o.status.code(),
                err.trim()
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn mistaken_georef_inputs_are_refused_naming_file_and_field() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path();
    block(p, "strip");
    let epochs = sbet::read_records(&p.join("L01.out")).unwrap();
    let pulses = read_pulses(&p.join("L01.obs"));
    assert!(pulses.len() > 12_000, "{}", pulses.len());
    let (t0, t1) = (pulses[0].time, pulses[pulses.len() - 1].time);

    // A 0.5 s hole in the SBET in the middle of the strip (100 epochs at 200 Hz).
    let mid = 0.5 * (t0 + t1);
    let holed: Vec<_> = epochs
        .iter()
        .filter(|e| !(e.time > mid && e.time < mid + 0.5))
        .copied()
        .collect();
    sbet::write(&p.join("gap.out"), holed).unwrap();
    // Attitudes in degrees where the SBET holds radians.
    let degrees: Vec<_> = epochs
        .iter()
        .map(|e| sbet::SbetRecord {
            roll: e.roll.to_degrees(),
            pitch: e.pitch.to_degrees(),
            platform_heading: e.platform_heading.to_degrees(),
            ..*e
        })
        .collect();
    sbet::write(&p.join("degrees.out"), degrees).unwrap();
    // A corrupt height.
    let mut high = epochs.clone();
    let k = high.len() / 2;
    high[k].height = 1e12;
    sbet::write(&p.join("high.out"), high).unwrap();
    // A CSV trajectory (degrees) holding radians for its attitudes.
    let t = rigor::trajectory::Trajectory::load(&p.join("L01.out"), None, None).unwrap();
    let mut rad = t.clone();
    for v in [&mut rad.roll, &mut rad.pitch, &mut rad.heading] {
        // Written in degrees by the writer: pre-divide so the file holds the radian values.
        v.iter_mut().for_each(|a| *a = a.to_radians());
    }
    rigor::trajectory::csv::write(&p.join("radians.csv"), &rad).unwrap();

    // Observations: reversed, duplicated, a zero range, radians, 1e12 m, a header only.
    let sub = &pulses[..12_000];
    let mut reversed = sub.to_vec();
    reversed.reverse();
    write_csv(&p.join("reversed.csv"), &reversed);
    let mut dup = sub.to_vec();
    dup.insert(101, dup[100]);
    write_csv(&p.join("dup.csv"), &dup);
    let mut zero = sub.to_vec();
    zero[500].range = 0.0;
    write_csv(&p.join("zero.csv"), &zero);
    let radians: Vec<_> = sub
        .iter()
        .map(|q| Pulse {
            scan_angle_deg: q.scan_angle_deg.to_radians(),
            ..*q
        })
        .collect();
    write_csv(&p.join("radians_obs.csv"), &radians);
    let mut far = sub.to_vec();
    far[700].range = 1e12;
    write_csv(&p.join("far.csv"), &far);
    write_csv(&p.join("header.csv"), &[]);
    // A binary file whose header claims the trajectory's span but whose records are a day later.
    let late: Vec<_> = sub
        .iter()
        .map(|q| Pulse {
            time: q.time + 86_400.0,
            ..*q
        })
        .collect();
    write_binary(&p.join("late.obs"), &late);
    let mut bytes = std::fs::read(p.join("late.obs")).unwrap();
    let header_lie = |b: &mut Vec<u8>, at: usize, v: f64| {
        b[at..at + 8].copy_from_slice(&v.to_le_bytes());
    };
    header_lie(&mut bytes, 32, t0);
    header_lie(&mut bytes, 40, t1);
    std::fs::write(p.join("late.obs"), bytes).unwrap();
    // A lever arm in millimetres.
    let sensor = std::fs::read_to_string(p.join("sensor.toml")).unwrap();
    let mm = sensor.replace(
        "lever_arm_m = [0.12, -0.05, -0.25]",
        "lever_arm_m = [120.0, -50.0, -250.0]",
    );
    assert_ne!(
        mm, sensor,
        "the simulated sensor's lever arm changed: update the test"
    );
    std::fs::write(p.join("mm.toml"), mm).unwrap();

    let georef = |traj: &str, obs: &str, sensor: &str| -> Vec<String> {
        [
            "georef",
            "--trajectory",
            traj,
            "--observations",
            obs,
            "--sensor",
            sensor,
            "--crs",
            "utm",
            "-o",
            "out.laz",
        ]
        .map(String::from)
        .to_vec()
    };
    let g = |name, traj, obs, sensor, expect: &[&str]| Case {
        name,
        args: georef(traj, obs, sensor),
        expect: strings(expect),
    };
    let cases = vec![
        g(
            "SBET hole",
            "gap.out",
            "L01.obs",
            "sensor.toml",
            &["L01.obs", "gap.out", "gap", "'time'", "record"],
        ),
        g(
            "SBET in degrees",
            "degrees.out",
            "L01.obs",
            "sensor.toml",
            &["degrees.out", "field '", "rad in the file", "radians"],
        ),
        g(
            "height 1e12",
            "high.out",
            "L01.obs",
            "sensor.toml",
            &["high.out", "'height'"],
        ),
        g(
            "CSV trajectory in radians",
            "radians.csv",
            "L01.obs",
            "sensor.toml",
            &["radians.csv", "'heading'", "course"],
        ),
        g(
            "reversed pulses",
            "L01.out",
            "reversed.csv",
            "sensor.toml",
            &["reversed.csv", "line 3", "'time'", "time order"],
        ),
        g(
            "duplicated pulse",
            "L01.out",
            "dup.csv",
            "sensor.toml",
            &["dup.csv", "line 103", "duplicated"],
        ),
        g(
            "range 0",
            "L01.out",
            "zero.csv",
            "sensor.toml",
            &["zero.csv", "line 502", "'range'"],
        ),
        g(
            "scan angles in radians",
            "L01.out",
            "radians_obs.csv",
            "sensor.toml",
            &["radians_obs.csv", "'scan_angle'", "radians"],
        ),
        g(
            "range 1e12",
            "L01.out",
            "far.csv",
            "sensor.toml",
            &["far.csv", "line 702", "'range'", "max_range_m"],
        ),
        g(
            "header-only CSV",
            "L01.out",
            "header.csv",
            "sensor.toml",
            &["header.csv", "no observations"],
        ),
        g(
            "binary header lies",
            "L01.out",
            "late.obs",
            "sensor.toml",
            &["late.obs", "outside the trajectory"],
        ),
        g(
            "lever arm in mm",
            "L01.out",
            "L01.obs",
            "mm.toml",
            &["mm.toml", "lever_arm_m", "millimetres"],
        ),
    ];
    run_cases(p, &cases);

    // The overrides work: skip the gap's pulses (counted), or allow the interpolation.
    std::fs::write(
        p.join("skip.toml"),
        format!("{sensor}\n[limits]\nskip_trajectory_gaps = true\n"),
    )
    .unwrap();
    let o = Command::new(rigor_bin())
        .current_dir(p)
        .args(georef("gap.out", "L01.obs", "skip.toml"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    let dropped: u64 = err
        .split("warning: ")
        .find_map(|w| w.split(" of ").next()?.trim().parse().ok())
        .unwrap_or_else(|| panic!("no count of dropped pulses in: {err}"));
    // Every return strictly between the two epochs around the hole, counted here from the
    // epochs written.
    let before_hole = epochs.iter().rev().find(|e| e.time <= mid).unwrap().time;
    let after_hole = epochs.iter().find(|e| e.time >= mid + 0.5).unwrap().time;
    let inside = pulses
        .iter()
        .filter(|q| q.time > before_hole && q.time < after_hole)
        .count() as u64;
    assert!(
        inside > 4_000,
        "{inside}: the hole holds too few pulses to test"
    );
    assert_eq!(dropped, inside, "{err}");
}

#[test]
fn mistaken_lab_files_and_parameter_names_are_refused() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path();
    block(p, "strip");
    let range = std::fs::read_to_string(p.join("lab/range_targets.csv")).unwrap();
    // Measured ranges in millimetres.
    let mut lines = range.lines();
    let header = lines.next().unwrap();
    let mm: Vec<String> = lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let m: f64 = f[2].parse().unwrap();
            format!("{},{},{}", f[0], f[1], m * 1000.0)
        })
        .collect();
    std::fs::write(p.join("mm.csv"), format!("{header}\n{}\n", mm.join("\n"))).unwrap();
    let huge = range.replacen(
        &range.lines().nth(3).unwrap().to_string(),
        &{
            let l = range.lines().nth(3).unwrap();
            let f: Vec<&str> = l.split(',').collect();
            format!("{},{},1e300", f[0], f[1])
        },
        1,
    );
    std::fs::write(p.join("huge.csv"), huge).unwrap();
    let angles = std::fs::read_to_string(p.join("lab/scanner_angles.csv")).unwrap();
    let mut lines = angles.lines();
    let header = lines.next().unwrap();
    let rad: Vec<String> = lines
        .map(|l| {
            let f: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            format!("{},{}", f[0], f[1].to_radians())
        })
        .collect();
    std::fs::write(p.join("rad.csv"), format!("{header}\n{}\n", rad.join("\n"))).unwrap();
    let project = std::fs::read_to_string(p.join("project.toml")).unwrap();
    std::fs::write(
        p.join("typo.toml"),
        project.replace("\"boresight_y\"", "\"boresigth_y\""),
    )
    .unwrap();
    let calibrate = |what: &str, flag: &str, file: &str| -> Vec<String> {
        [
            "calibrate",
            what,
            flag,
            file,
            "--sensor",
            "sensor.toml",
            "--write",
            "cal.toml",
            "--plot",
            "cal.png",
        ]
        .map(String::from)
        .to_vec()
    };
    let cases = vec![
        Case {
            name: "lab ranges in mm",
            args: calibrate("range", "--targets", "mm.csv"),
            expect: strings(&["mm.csv", "line 2", "'measured_range_m'", "millimetres"]),
        },
        Case {
            name: "lab range 1e300",
            args: calibrate("range", "--targets", "huge.csv"),
            expect: strings(&["huge.csv", "line 4", "'measured_range_m'"]),
        },
        Case {
            name: "lab angles in radians",
            args: calibrate("scanner", "--angles", "rad.csv"),
            expect: strings(&["rad.csv", "'measured_angle_deg'", "radians"]),
        },
        case(
            "--estimate typo",
            &[
                "adjust",
                "--project",
                "project.toml",
                "--estimate",
                "scan_angle_offset,boresigth_y",
            ],
            &["--estimate", "boresigth_y", "did you mean \"boresight_y\""],
        ),
        case(
            "project estimate typo",
            &["adjust", "--project", "typo.toml"],
            &["typo.toml", "boresigth_y", "did you mean \"boresight_y\""],
        ),
    ];
    run_cases(p, &cases);
}

#[test]
fn strips_of_another_crs_or_another_strip_in_the_project_folder_are_refused() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path();
    block(p, "demo");
    let project = rigor::project::Project::load(&p.join("project.toml")).unwrap();
    assert!(project.strips.len() >= 2);
    let out = project.output_dir.clone();
    std::fs::create_dir_all(&out).unwrap();
    let georef = |strip: usize, crs: &str, to: &Path| {
        let s = &project.strips[strip];
        let rigor::project::StripSource::Observations(obs) = &s.source else {
            panic!("a simulated strip has observations");
        };
        let o = Command::new(rigor_bin())
            .args(["georef", "--trajectory"])
            .arg(&s.trajectory)
            .arg("--observations")
            .arg(obs)
            .arg("--sensor")
            .arg(&project.sensor)
            .args(["--crs", crs, "--no-uncertainty", "-o"])
            .arg(to)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    let (a, b) = (&project.strips[0].name, &project.strips[1].name);
    // Strip 0 in ECEF in a UTM project's folder.
    georef(0, "ecef", &out.join(format!("{a}.laz")));
    run_cases(
        p,
        &[case(
            "ECEF strip",
            &["planes", "--project", "project.toml"],
            &[&format!("{a}.laz"), "geocentric"],
        )],
    );
    // A project set to utm:33N over strips georeferenced in zone 32N.
    std::fs::remove_file(out.join(format!("{a}.laz"))).unwrap();
    georef(0, "utm:32N", &out.join(format!("{a}.laz")));
    let text = std::fs::read_to_string(p.join("project.toml")).unwrap();
    let zone33 = text.replace("crs = \"utm:32N\"", "crs = \"utm:33N\"");
    assert_ne!(
        zone33, text,
        "the simulated project's crs changed: update the test"
    );
    std::fs::write(p.join("zone33.toml"), zone33).unwrap();
    run_cases(
        p,
        &[case(
            "zone 33N project over 32N strips",
            &["planes", "--project", "zone33.toml"],
            &["zone33.toml", "UTM zone 32N", "UTM zone 33N"],
        )],
    );
    // Strip 1's points under strip 0's name.
    std::fs::remove_file(out.join(format!("{a}.laz"))).unwrap();
    georef(1, "utm", &out.join(format!("{a}.laz")));
    georef(1, "utm", &out.join(format!("{b}.laz")));
    run_cases(
        p,
        &[case(
            "another strip's points",
            &["planes", "--project", "project.toml"],
            &[&format!("{a}.laz"), "another strip's point cloud"],
        )],
    );
}
