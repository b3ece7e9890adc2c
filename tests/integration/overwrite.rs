//! Inputs are sacred (issue 16's "inputs destroyed" cases): an output that is an input, by
//! any spelling, or of another kind than its name says (a PNG named `.laz`) is refused before
//! any work with exit code 2 naming the option, and every input is left as it was.

use std::process::Command;

use super::common::{rigor_bin, snapshot};

#[test]
fn outputs_that_would_destroy_inputs_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path();
    super::common::tiny_block(p, 1);
    std::fs::create_dir(p.join("sub")).unwrap();
    // A project whose sensor is where adjust writes the adjusted one.
    let project = std::fs::read_to_string(p.join("project.toml")).unwrap();
    std::fs::write(
        p.join("iterate.toml"),
        project.replace(
            "sensor = \"sensor.toml\"",
            "sensor = \"out/sensor.adjusted.toml\"",
        ),
    )
    .unwrap();
    std::fs::create_dir(p.join("out")).unwrap();
    std::fs::copy(p.join("sensor.toml"), p.join("out/sensor.adjusted.toml")).unwrap();
    let before = snapshot(p);
    let georef = [
        "georef",
        "--trajectory",
        "L01.out",
        "--observations",
        "L01.obs",
        "--sensor",
        "sensor.toml",
    ];
    let cases: Vec<(Vec<&str>, &str)> = vec![
        // A precision map (PNG) named like the point cloud.
        (
            [&georef[..], &["-o", "x.laz", "--precision-map", "x.laz"]].concat(),
            "--precision-map",
        ),
        // The point cloud over the observations, spelled another way.
        ([&georef[..], &["-o", "sub/../L01.obs"]].concat(), "-o"),
        (
            vec!["report", "--project", "project.toml", "-o", "project.toml"],
            "-o",
        ),
        (
            vec![
                "report",
                "--project",
                "project.toml",
                "-o",
                "sub/../project.toml",
            ],
            "-o",
        ),
        (
            vec![
                "precision",
                "--sensor",
                "sensor.toml",
                "--plot",
                "sensor.toml",
            ],
            "--plot",
        ),
        (
            vec![
                "calibrate",
                "range",
                "--targets",
                "lab/range_targets.csv",
                "--sensor",
                "sensor.toml",
                "--write",
                "lab/range_targets.csv",
            ],
            "--write",
        ),
        (
            vec!["planes", "--project", "project.toml", "-o", "out/L01.laz"],
            "-o",
        ),
        (
            vec![
                "planes",
                "--project",
                "project.toml",
                "-o",
                "sub/../project.toml",
            ],
            "-o",
        ),
        // The strips tagged with plane_id over the strips themselves.
        (
            vec!["planes", "--project", "project.toml", "--write-las", "out"],
            "--write-las",
        ),
        // The block's own sim.toml as the configuration of a block written over it.
        (
            vec!["simulate", "--config", "sim.toml", "-o", "."],
            "--config",
        ),
        (
            vec!["demo", "--config", "sub/../sim.toml", "-o", "."],
            "--config",
        ),
        (
            vec![
                "adjust",
                "--pre-analysis",
                "--config",
                "sim.toml",
                "-o",
                ".",
            ],
            "--config",
        ),
        // A folder of files over a file.
        (
            vec!["simulate", "--preset", "strip", "-o", "project.toml"],
            "-o",
        ),
        // A folder as the tie planes (it used to leave a temporary file beside it).
        (
            vec!["adjust", "--project", "project.toml", "--planes", "sub"],
            "--planes",
        ),
        (
            vec!["adjust", "--project", "iterate.toml"],
            "sensor.adjusted.toml",
        ),
        (
            vec![
                "verify",
                "--project",
                "project.toml",
                "--control-points",
                "out/verification.json",
            ],
            "--control-points",
        ),
    ];
    for (args, option) in cases {
        let o = Command::new(rigor_bin())
            .current_dir(p)
            .args(&args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.contains(option),
            "{args:?}: the message names {option}: {err}"
        );
        assert_eq!(snapshot(p), before, "{args:?} changed or left files");
    }
    // The sensor file updated in place stays allowed (the README's calibration flow).
    let o = Command::new(rigor_bin())
        .current_dir(p)
        .args([
            "calibrate",
            "range",
            "--targets",
            "lab/range_targets.csv",
            "--sensor",
            "sensor.toml",
            "--write",
            "sensor.toml",
            "--plot",
            "r.png",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// A run that fails after writing part of its outputs removes them: georef's LAZ when the
/// precision map cannot be written, planes' strips when the control planes are bad.
#[test]
fn a_failed_run_leaves_none_of_its_outputs() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path();
    super::common::tiny_block(p, 1);
    std::fs::create_dir(p.join("maps.png")).unwrap();
    std::fs::write(p.join("bad_planes.csv"), "id,nx\nP1,zero\n").unwrap();
    let project = std::fs::read_to_string(p.join("project.toml")).unwrap();
    std::fs::write(
        p.join("bad.toml"),
        project.replace("control_planes.csv", "bad_planes.csv"),
    )
    .unwrap();
    let before = snapshot(p);
    let georef = [
        "georef",
        "--trajectory",
        "L01.out",
        "--observations",
        "L01.obs",
        "--sensor",
        "sensor.toml",
        "-o",
        "L01.laz",
        // A folder: the PNG cannot be renamed over it, after the LAZ is written.
        "--precision-map",
        "maps.png",
    ];
    for args in [&georef[..], &["planes", "--project", "bad.toml"]] {
        let o = Command::new(rigor_bin())
            .current_dir(p)
            .args(args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?}: {err}");
        assert_eq!(snapshot(p), before, "{args:?} left files: {err}");
        assert!(!p.join("out").exists(), "{args:?} left its folder");
    }
}
