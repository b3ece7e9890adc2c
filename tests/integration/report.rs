//! `rigor report` shows only the pictures this project's runs made (issue 16, "The report"):
//! a PNG left from an earlier run, one that changed after its run listed it, or a precision
//! map whose strip was georeferenced again is not embedded, and the report says why.

use std::path::Path;
use std::process::Command;

use rigor::simulate::{SimConfig, Simulation, write_block};

use super::common::rigor_bin;

/// FNV-1a 64 (Fowler, Noll, Vo), written here from its definition, not taken from rigor.
fn fnv(bytes: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// A small valid PNG of one colour (different colours, different bytes).
fn png(path: &Path, rgb: [u8; 3]) -> Vec<u8> {
    let mut out = Vec::new();
    let mut e = png::Encoder::new(&mut out, 4, 4);
    e.set_color(png::ColorType::Rgb);
    e.set_depth(png::BitDepth::Eight);
    let mut w = e.write_header().unwrap();
    w.write_image_data(&rgb.repeat(16)).unwrap();
    w.finish().unwrap();
    std::fs::write(path, &out).unwrap();
    out
}

fn report(dir: &Path) -> String {
    let o = Command::new(rigor_bin())
        .current_dir(dir)
        .args(["report", "--project", "project.toml"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::read_to_string(dir.join("out/report.html")).unwrap()
}

fn embedded(html: &str, bytes: &[u8]) -> bool {
    use base64::Engine as _;
    html.contains(&base64::engine::general_purpose::STANDARD.encode(bytes))
}

#[test]
fn a_stale_after_picture_without_an_adjustment_is_not_embedded() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path();
    std::fs::write(
        p.join("project.toml"),
        "sensor = \"sensor.toml\"\ncrs = \"utm:32N\"\n[[strip]]\nname = \"L01\"\ntrajectory = \"L01.out\"\nobservations = \"L01.obs\"\n[[strip]]\nname = \"L02\"\ntrajectory = \"L02.out\"\nobservations = \"L02.obs\"\n",
    )
    .unwrap();
    let out = p.join("out");
    std::fs::create_dir_all(&out).unwrap();
    // An earlier run's "after" map, and its residual histogram; no adjustment.json now.
    let stale_after = png(&out.join("diff_L01_L02_after.png"), [200, 0, 0]);
    let stale_hist = png(&out.join("residuals_before_after.png"), [0, 200, 0]);
    // This run's verification: a "before" map as listed, one listed but since redrawn, one
    // listed but gone.
    let before = png(&out.join("diff_L01_L02_before.png"), [0, 0, 200]);
    let listed_dh = png(&out.join("verify_dh.png"), [10, 10, 10]);
    let redrawn_dh = png(&out.join("verify_dh.png"), [20, 20, 20]);
    let entry = |file: &str, group: &str, bytes: &[u8]| serde_json::json!({"file": file, "group": group, "bytes": bytes.len(), "fnv1a64": fnv(bytes)});
    let v = serde_json::json!({
        "sets": {"before": {}},
        "pictures": [
            entry("diff_L01_L02_before.png", "before", &before),
            entry("verify_dh.png", "before", &listed_dh),
            entry("verify_residuals.png", "before", &before),
        ],
    });
    std::fs::write(out.join("verification.json"), v.to_string()).unwrap();
    let html = report(p);
    assert!(html.contains("not run: no adjustment.json"), "{html}");
    assert!(embedded(&html, &before), "this run's picture is shown");
    for (name, bytes) in [
        ("stale after", &stale_after),
        ("stale histogram", &stale_hist),
        ("redrawn", &redrawn_dh),
    ] {
        assert!(!embedded(&html, bytes), "{name} embedded");
    }
    assert_eq!(html.matches("src=\"data:image/png;base64,").count(), 1);
    assert!(
        html.contains("verify_dh.png: not the picture verification.json lists"),
        "{html}"
    );
    assert!(
        html.contains("verify_residuals.png: listed in verification.json, but missing"),
        "{html}"
    );
    assert!(
        html.contains("diff_L01_L02_after.png") && html.contains("listed by no run"),
        "the left-out pictures are named"
    );
    // Tables scroll inside the page instead of widening it.
    assert!(html.contains("<div class=wide><table>") && html.contains("overflow-x:auto"));
}

#[test]
fn a_precision_map_shows_until_its_strip_is_georeferenced_again() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path();
    let mut c = SimConfig::preset("strip").unwrap();
    c.site.size_m = [300.0, 300.0];
    c.flight.length_m = 100.0;
    c.scanner.pulse_rate_hz = 5_000.0;
    c.scene.buildings = 4;
    c.scene.trees = 10;
    write_block(&Simulation::new(c).unwrap(), p, &|_, _, _| {}).unwrap();
    let georef = |extra: &[&str]| {
        let o = Command::new(rigor_bin())
            .current_dir(p)
            .args([
                "georef",
                "--trajectory",
                "L01.out",
                "--accuracy",
                "L01.smrmsg",
                "--observations",
                "L01.obs",
                "--sensor",
                "sensor.toml",
                "-o",
                "out/L01.laz",
            ])
            .args(extra)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    std::fs::create_dir_all(p.join("out")).unwrap();
    georef(&["--precision-map", "out/L01_precision.png"]);
    let map = std::fs::read(p.join("out/L01_precision.png")).unwrap();
    let html = report(p);
    assert!(embedded(&html, &map), "the strip's precision map is shown");
    // Georeferenced again without a map: the old map no longer shows this strip.
    std::thread::sleep(std::time::Duration::from_millis(20));
    georef(&[]);
    let html = report(p);
    assert!(!embedded(&html, &map), "a stale precision map is shown");
    assert!(
        html.contains("L01_precision.png") && html.contains("was written again after this map"),
        "the stale map is named"
    );
}
