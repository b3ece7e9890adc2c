//! `rigor report` shows only the pictures this project's runs made (issue 16, "The report"):
//! a PNG left from an earlier run, one that changed after its run listed it, or a precision
//! map whose strip was georeferenced again is not embedded, and the report says why.

use std::path::Path;
use std::process::Command;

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

/// The page's layout width in headless Chromium at a 1200 px window (`None` without
/// Chromium): the report's HTML with a probe script that writes it into the title.
fn page_width(html: &str, dir: &Path) -> Option<u32> {
    let bin = ["chromium", "chromium-browser"].into_iter().find(|b| {
        Command::new(b)
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success())
    })?;
    let probe = html.replace(
        "</body>",
        "<script>document.title='W='+document.documentElement.scrollWidth</script></body>",
    );
    let page = dir.join("probe.html");
    std::fs::write(&page, probe).unwrap();
    let o = Command::new("timeout")
        .arg("120")
        .arg(bin)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--window-size=1200,3000",
            "--dump-dom",
        ])
        .arg(format!("file://{}", page.display()))
        .output()
        .unwrap();
    let dom = String::from_utf8_lossy(&o.stdout);
    let w = dom.split("<title>W=").nth(1)?.split('<').next()?;
    Some(w.parse().unwrap())
}

fn embedded(html: &str, bytes: &[u8]) -> bool {
    use base64::Engine as _;
    html.contains(&base64::engine::general_purpose::STANDARD.encode(bytes))
}

#[test]
fn a_stale_after_picture_without_an_adjustment_is_not_embedded() {
    let d = tempfile::tempdir().unwrap();
    // A deep folder with long names: the Strips table and the title must still fit 1200 px.
    let p = &d
        .path()
        .join("survey_block_2026_north_of_the_lake_all_strips_as_delivered_by_the_contractor")
        .join("second_attempt_after_the_boresight_calibration_flight_of_march");
    std::fs::create_dir_all(p).unwrap();
    let long = "trajectories_processed_with_precise_ephemerides_and_the_local_base_station";
    std::fs::write(
        p.join("project.toml"),
        format!("sensor = \"sensor.toml\"\ncrs = \"utm:32N\"\n[[strip]]\nname = \"L01\"\ntrajectory = \"{long}/L01.out\"\naccuracy = \"{long}/L01.smrmsg\"\nobservations = \"{long}/L01.obs\"\n[[strip]]\nname = \"L02\"\ntrajectory = \"L02.out\"\nobservations = \"L02.obs\"\n"),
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
    // planes.json's yield along time: one of L01's three windows has no tie plane.
    let window = |start: f64, tie_planes: u32| serde_json::json!({"start": start, "end": start + 10.0, "patches": 2, "tied_patches": tie_planes, "tie_planes": tie_planes, "tie_points": 20 * tie_planes});
    let planes = serde_json::json!({
        "cap": 300, "tie_planes": [], "controls": [], "warnings": [],
        "strips": [{"name": "L01", "patches": 6, "flight_direction": [0.0, 1.0], "diversity": {},
                    "yield": {"window_s": 10.0, "patches": 6, "tied_patches": 2, "tie_planes": 2, "tie_points": 40,
                              "windows": [window(100.0, 1), window(110.0, 0), window(120.0, 1)]}}],
    });
    std::fs::write(out.join("planes.json"), planes.to_string()).unwrap();
    let html = report(p);
    assert!(html.contains("time windows without a tie plane"), "{html}");
    assert!(html.contains("1 of 3 (10 s): 110–120"), "{html}");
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
    // Tables scroll inside the page instead of widening it; long paths wrap.
    assert!(html.contains("<div class=wide><table>") && html.contains("overflow-x:auto"));
    let abs = p.canonicalize().unwrap();
    let o = Command::new(rigor_bin())
        .args(["report", "--project"])
        .arg(abs.join("project.toml"))
        .output()
        .unwrap();
    assert!(o.status.success());
    let html = std::fs::read_to_string(p.join("out/report.html")).unwrap();
    match page_width(&html, p) {
        Some(w) => assert!(w <= 1200, "the page is {w} px wide"),
        None => eprintln!("\n*** SKIPPED report width check: no chromium ***\n"),
    }
}

#[test]
fn a_precision_map_shows_until_its_strip_is_georeferenced_again() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path();
    super::common::tiny_block(p, 1);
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
