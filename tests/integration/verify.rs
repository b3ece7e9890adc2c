//! `rigor verify` and `rigor report` on a simulated block with known truth.
//!
//! "Before" is the block georeferenced with the nominal sensor (`rigor planes` does it); as
//! "after" the test writes the *true* returns (truth/L*_points.las) in the georeferenced
//! strips' point order: the result of a perfect adjustment. Expected values come from the
//! simulator's truth, never from the code under test: the true planes (planes.json of the
//! scene) give H at each control point, and index-matched true points give each strip's
//! local height error.

use std::collections::HashMap;
use std::path::Path;
use std::process::Command;

use rigor::io::las::{ExtraDim, LasOptions, LasWriter, read_info, read_points};
use rigor::simulate::{SimConfig, Simulation, write_block};

use super::common::{rigor_bin, rigor_ok, simulate_block};

/// A flat true plane: z = (d − nx·x − ny·y) / nz inside its outline (output CRS).
struct Flat {
    id: i64,
    normal: [f64; 3],
    d: f64,
    outline: Vec<[f64; 2]>,
}

impl Flat {
    fn height(&self, x: f64, y: f64) -> f64 {
        (self.d - self.normal[0] * x - self.normal[1] * y) / self.normal[2]
    }
    fn contains(&self, x: f64, y: f64) -> bool {
        let mut inside = false;
        let n = self.outline.len();
        for i in 0..n {
            let (a, b) = (self.outline[i], self.outline[(i + 1) % n]);
            if (a[1] > y) != (b[1] > y) && x < a[0] + (y - a[1]) / (b[1] - a[1]) * (b[0] - a[0]) {
                inside = !inside;
            }
        }
        inside
    }
}

fn flat_planes(path: &Path) -> Vec<Flat> {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    v["planes"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|p| p["slope_deg"].as_f64().unwrap() < 1e-6)
        .map(|p| {
            let c = &p["crs"];
            Flat {
                id: p["id"].as_i64().unwrap(),
                normal: [0, 1, 2].map(|k| c["normal"][k].as_f64().unwrap()),
                d: c["d"].as_f64().unwrap(),
                outline: c["outline"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|q| [q[0].as_f64().unwrap(), q[1].as_f64().unwrap()])
                    .collect(),
            }
        })
        .collect()
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// Writes the true returns of `strip` in the order of the georeferenced `before` file.
fn write_true_in_order(before: &Path, truth: &Path, out: &Path) -> Vec<(f64, f64, f64, i64)> {
    let (gp, _) = read_points(before).unwrap();
    let (tp, te) = read_points(truth).unwrap();
    assert_eq!(gp.len(), tp.len(), "every pulse georeferenced");
    let by_pulse: HashMap<(u64, u8), usize> = tp
        .iter()
        .enumerate()
        .map(|(i, q)| ((q.gps_time.to_bits(), q.return_number), i))
        .collect();
    let info = read_info(truth).unwrap();
    let mut w = LasWriter::create(
        out,
        LasOptions {
            crs_wkt: info.crs_wkt.clone().unwrap(),
            offset: info.offset,
            scale: [0.0001; 3],
            extra_dims: vec![ExtraDim::new("plane_id", "true scene plane")],
            ..Default::default()
        },
    )
    .unwrap();
    let mut order = Vec::with_capacity(gp.len());
    for g in &gp {
        let k = by_pulse[&(g.gps_time.to_bits(), g.return_number)];
        let t = tp[k];
        w.write(&t, &te[k]).unwrap();
        order.push((t.x, t.y, t.z, te[k][0] as i64));
    }
    w.finish().unwrap();
    order
}

/// Screenshots `html` with headless Chromium; `None` (with a loud notice) when it is missing,
/// unless RIGOR_REQUIRE_CHROMIUM=1.
fn screenshot(html: &Path, png: &Path) -> Option<()> {
    let bin = ["chromium", "chromium-browser"].into_iter().find(|b| {
        Command::new(b)
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success())
    });
    let Some(bin) = bin else {
        assert!(
            std::env::var("RIGOR_REQUIRE_CHROMIUM").as_deref() != Ok("1"),
            "RIGOR_REQUIRE_CHROMIUM=1 but no chromium: apt-get install -y chromium"
        );
        eprintln!(
            "\n*** SKIPPED report screenshot: no chromium (apt-get install -y chromium to run it) ***\n"
        );
        return None;
    };
    let o = Command::new("timeout")
        .arg("180")
        .arg(bin)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--hide-scrollbars",
            &format!("--screenshot={}", png.display()),
            "--window-size=1200,3000",
        ])
        .arg(format!("file://{}", html.display()))
        .output()
        .unwrap();
    assert!(
        png.is_file(),
        "chromium wrote no screenshot: {}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    Some(())
}

/// Fraction of pixels that are not (near) white, and the number of distinct colours.
fn ink(png: &Path) -> (f64, usize) {
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(png).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    let ch = info.color_type.samples();
    let px = &buf[..info.buffer_size()];
    let mut inked = 0usize;
    let mut colours = std::collections::HashSet::new();
    let n = px.len() / ch;
    for p in px.chunks_exact(ch) {
        if p[..3].iter().any(|&c| c < 235) {
            inked += 1;
        }
        if colours.len() < 100_000 {
            colours.insert([p[0] >> 3, p[1] >> 3, p[2] >> 3]);
        }
    }
    (inked as f64 / n as f64, colours.len())
}

#[test]
fn verify_and_report_on_a_simulated_block_match_the_truth() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path();
    let mut cfg = SimConfig::preset("demo").unwrap();
    cfg.flight.length_m = 450.0;
    let sim = Simulation::new(cfg).unwrap();
    let summary = write_block(&sim, p, &|_, _, _| {}).unwrap();
    let run = |args: &[&str]| {
        let o = Command::new(rigor_bin())
            .current_dir(p)
            .args(args)
            .output()
            .unwrap();
        let (out, err) = (
            String::from_utf8_lossy(&o.stdout).into_owned(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        );
        assert!(o.status.success(), "{args:?}:\n{out}\n{err}");
        out + &err
    };
    // Before: verify with only the nominal strips works (no adjusted/ yet).
    run(&["planes", "--project", "project.toml"]);
    let early = run(&["verify", "--project", "project.toml"]);
    assert!(
        early.contains("== before ==") && !early.contains("== after =="),
        "{early}"
    );
    // After: the true returns in the georeferenced order.
    let out = p.join("out");
    std::fs::create_dir_all(out.join("adjusted")).unwrap();
    let mut truth_pts = HashMap::new();
    for s in &summary.strips {
        let t = write_true_in_order(
            &out.join(format!("{}.laz", s.name)),
            &p.join(format!("truth/{}_points.las", s.name)),
            &out.join(format!("adjusted/{}.las", s.name)),
        );
        truth_pts.insert(s.name.clone(), t);
    }
    // A control point far outside the data.
    let mut cps = std::fs::read_to_string(p.join("control_points.csv")).unwrap();
    let first: Vec<f64> = cps
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .skip(1)
        .map(|v| v.parse().unwrap())
        .collect();
    cps.push_str(&format!(
        "FAR,{},{},{},0.01\n",
        first[0] + 5000.0,
        first[1],
        first[2]
    ));
    std::fs::write(p.join("cps.csv"), &cps).unwrap();
    let text = run(&[
        "verify",
        "--project",
        "project.toml",
        "--control-points",
        "cps.csv",
    ]);
    println!("{text}");
    assert!(
        text.contains("control point FAR") && text.contains("not used"),
        "{text}"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("verification.json")).unwrap())
            .unwrap();

    // ΔH after (true returns): equal to H_true_plane − H_CP.
    let flats = flat_planes(&p.join("planes.json"));
    let cp_list = v["sets"]["after"]["control"]["points"].as_array().unwrap();
    let mut plane_of = HashMap::new();
    let (mut d_after, mut e_after) = (Vec::new(), Vec::new());
    for c in cp_list {
        let (id, x, y, z) = (
            c["id"].as_str().unwrap().to_string(),
            c["x"].as_f64().unwrap(),
            c["y"].as_f64().unwrap(),
            c["z"].as_f64().unwrap(),
        );
        let Some(f) = flats.iter().filter(|f| f.contains(x, y)).min_by(|a, b| {
            (a.height(x, y) - z)
                .abs()
                .total_cmp(&(b.height(x, y) - z).abs())
        }) else {
            assert_eq!(id, "FAR");
            continue;
        };
        plane_of.insert(id.clone(), (f.id, f.height(x, y) - z));
        for (_, dh) in c["dh_m"].as_object().unwrap() {
            if let Some(dh) = dh.as_f64() {
                let expected = f.height(x, y) - z;
                assert!(
                    (dh - expected).abs() < 2e-3,
                    "{id}: ΔH {dh} vs truth {expected}"
                );
                d_after.push(dh);
                e_after.push(expected);
            }
        }
    }
    assert!(
        d_after.len() >= 8,
        "only {} (control point, strip) pairs",
        d_after.len()
    );
    let block = &v["sets"]["after"]["control"]["block"];
    assert!((block["mean"].as_f64().unwrap() - mean(&e_after)).abs() < 1e-3);
    assert!((block["rms"].as_f64().unwrap() - rms(&e_after)).abs() < 1e-3);
    let emin = e_after.iter().copied().fold(f64::INFINITY, f64::min);
    let emax = e_after.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    assert!((block["min"].as_f64().unwrap() - emin).abs() < 2e-3);
    assert!((block["max"].as_f64().unwrap() - emax).abs() < 2e-3);

    // ΔH before (nominal sensor): the true ΔH plus the strip's local height error, which the
    // index-matched true points on the control point's plane within 1.5 m give.
    let mut delta = Vec::new();
    let (mut d_before, mut e_before) = (Vec::new(), Vec::new());
    for c in v["sets"]["before"]["control"]["points"].as_array().unwrap() {
        let id = c["id"].as_str().unwrap();
        let Some(&(plane, truth_dh)) = plane_of.get(id) else {
            continue;
        };
        let (x, y) = (c["x"].as_f64().unwrap(), c["y"].as_f64().unwrap());
        for (strip, dh) in c["dh_m"].as_object().unwrap() {
            let Some(dh) = dh.as_f64() else { continue };
            let (gp, _) = read_points(&out.join(format!("{strip}.laz"))).unwrap();
            let errs: Vec<f64> = gp
                .iter()
                .zip(&truth_pts[strip])
                .filter(|(_, t)| t.3 == plane && (t.0 - x).hypot(t.1 - y) < 1.5)
                .map(|(g, t)| g.z - t.2)
                .collect();
            if errs.len() < 5 {
                continue;
            }
            let expected = truth_dh + mean(&errs);
            delta.push(dh - expected);
            d_before.push(dh);
            e_before.push(expected);
        }
    }
    let n = delta.len() as f64;
    println!(
        "ΔH before: {} pairs, verify mean {:.4} RMS {:.4}, truth mean {:.4} RMS {:.4}, difference mean {:.4} RMS {:.4}",
        delta.len(),
        mean(&d_before),
        rms(&d_before),
        mean(&e_before),
        rms(&e_before),
        mean(&delta),
        rms(&delta)
    );
    assert!(n >= 8.0);
    // The TIN interpolates three noisy returns (σ_z ≈ 3 cm at 600 m): about 2 cm of noise.
    assert!(rms(&delta) < 0.03, "RMS of ΔH − truth {}", rms(&delta));
    assert!(
        mean(&delta).abs() < 3.0 * 0.03 / n.sqrt(),
        "bias {}",
        mean(&delta)
    );

    // Tie planes: the true returns lie on their planes; the nominal strips do not.
    let ds = |set: &str| {
        v["sets"][set]["tie_planes"]["block"]["ds"]["rms"]
            .as_f64()
            .unwrap()
    };
    println!(
        "tie planes RMS ds before {:.4}, after {:.4}",
        ds("before"),
        ds("after")
    );
    assert!(ds("after") < 0.01, "after {}", ds("after"));
    assert!(ds("before") > 2.0 * ds("after"));

    // Strip differences: about zero after, larger before.
    let diffs = |set: &str| {
        v["sets"][set]["strip_differences"]
            .as_array()
            .unwrap()
            .clone()
    };
    assert!(!diffs("after").is_empty());
    assert_eq!(diffs("after").len(), diffs("before").len());
    for (b, a) in diffs("before").iter().zip(&diffs("after")) {
        let (rb, ra) = (b["rms_m"].as_f64().unwrap(), a["rms_m"].as_f64().unwrap());
        println!("{} − {}: RMS before {rb:.4}, after {ra:.4}", a["b"], a["a"]);
        assert!(a["median_m"].as_f64().unwrap().abs() < 3e-3, "{a}");
        assert!(ra < 0.02 && ra < rb, "{a} vs {b}");
        for set in ["before", "after"] {
            let f = out.join(format!(
                "diff_{}_{}_{set}.png",
                a["a"].as_str().unwrap(),
                a["b"].as_str().unwrap()
            ));
            assert!(f.is_file(), "{}", f.display());
        }
    }
    assert!(out.join("verify_residuals.png").is_file() && out.join("verify_dh.png").is_file());

    // The report: self-contained, every picture embedded, renders in Chromium.
    run(&["report", "--project", "project.toml"]);
    let html_path = out.join("report.html");
    let html = std::fs::read_to_string(&html_path).unwrap();
    let pngs = std::fs::read_dir(&out)
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .path()
                .extension()
                .is_some_and(|x| x == "png")
        })
        .count();
    assert!(pngs >= 8);
    assert_eq!(html.matches("src=\"data:image/png;base64,").count(), pngs);
    assert!(!html.contains("http://") && !html.contains("https://") && !html.contains("<script"));
    assert!(html.contains("not run: no adjustment.json"));
    assert!(html.contains("Tie-plane residuals") && html.contains("FAR"));
    let shot = out.join("report.png");
    if screenshot(&html_path, &shot).is_some() {
        let (inked, colours) = ink(&shot);
        println!(
            "screenshot: {:.1} % inked, {colours} colours",
            inked * 100.0
        );
        assert!(
            inked > 0.05 && colours > 50,
            "blank screenshot? {inked} {colours}"
        );
        if let Ok(keep) = std::env::var("RIGOR_KEEP_SCREENSHOT") {
            std::fs::copy(&shot, keep).unwrap();
        }
    }
}

#[test]
fn verify_bad_input_is_exit_2_with_a_clear_message() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path();
    std::fs::write(
        p.join("project.toml"),
        "sensor = \"s.toml\"\ncrs = \"utm:32N\"\n[[strip]]\nname = \"L01\"\ntrajectory = \"L01.out\"\nobservations = \"L01.obs\"\n",
    )
    .unwrap();
    let verify = |extra: &[&str]| {
        let o = Command::new(rigor_bin())
            .current_dir(p)
            .args(["verify", "--project", "project.toml"])
            .args(extra)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        assert!(!err.contains("panicked"), "{err}");
        (o.status.code(), err)
    };
    // No georeferenced strip yet.
    let (code, err) = verify(&[]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("L01.laz") && err.contains("rigor planes"),
        "{err}"
    );
    // A strip of 100 points on a 1 m grid.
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
    for i in 0..100 {
        let pt = rigor::io::las::LasPoint {
            x: 500000.0 + (i % 10) as f64,
            y: 5000000.0 + (i / 10) as f64,
            z: 100.0,
            return_number: 1,
            number_of_returns: 1,
            ..Default::default()
        };
        w.write(&pt, &[]).unwrap();
    }
    w.finish().unwrap();
    std::fs::write(
        p.join("cp.csv"),
        "id,x,y,z,sigma_z\nC1,500004.5,5000004.5,nan,0.01\n",
    )
    .unwrap();
    let (code, err) = verify(&["--control-points", "cp.csv"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("cp.csv, line 2, field 'z'"), "{err}");
    // planes.json of another block: an index beyond the strip.
    std::fs::write(
        p.join("out/planes.json"),
        r#"{"tie_planes": [{"id": 4, "members": [{"strip": "L01", "indices": [5, 500]}]}]}"#,
    )
    .unwrap();
    let (code, err) = verify(&[]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("planes.json") && err.contains("tie plane 4") && err.contains("point 500"),
        "{err}"
    );
    // A good control point inside and one outside: ΔH 0.05 m, a warning for the other, exit 0.
    std::fs::write(p.join("out/planes.json"), r#"{"tie_planes": []}"#).unwrap();
    std::fs::write(
        p.join("cp.csv"),
        "id,x,y,z,sigma_z\nIN,500004.5,5000004.3,99.95,0.01\nOUT,500050,5000004,100,0.01\n",
    )
    .unwrap();
    let o = Command::new(rigor_bin())
        .current_dir(p)
        .args([
            "verify",
            "--project",
            "project.toml",
            "--control-points",
            "cp.csv",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let dh = v["sets"]["before"]["control"]["points"][0]["dh_m"]["L01"]
        .as_f64()
        .unwrap();
    assert!((dh - 0.05).abs() < 1e-6, "{dh}");
    assert_eq!(v["sets"]["before"]["control"]["unused"][0], "OUT");
    assert!(v["warnings"].to_string().contains("control point OUT"));
}

/// A small two-strip block (the `block` fuzz target's scene, 100 m strips at 8 kHz).
const SMALL_BLOCK: &str = "seed = 3\n[site]\nsize_m = [160.0, 160.0]\n\
    [scene]\nbuildings = 6\ntrees = 0\nramps = 0\nembankments = 0\nflat_radius_m = 40.0\n\
    [flight]\nstrips = 2\ncross_strips = 0\nsecond_height_strips = 0\nside_overlap = 0.6\n\
    length_m = 100.0\nheight_agl_m = 150.0\nspeed_m_s = 30.0\ntrajectory_rate_hz = 50.0\n\
    [scanner]\npulse_rate_hz = 8000.0\nfov_deg = 20.0\nmax_returns = 1\n";

/// The block's verification.json after `rigor planes` and `rigor verify`; `spoil` may rewrite
/// the georeferenced strips in between (planes.json is then extracted again from them).
fn verified(dir: &Path, spoil: Option<&dyn Fn(&Path)>) -> serde_json::Value {
    let dir = &simulate_block(dir, SMALL_BLOCK);
    rigor_ok(dir, &["planes", "--project", "project.toml"]);
    if let Some(spoil) = spoil {
        for strip in ["L01", "L02"] {
            spoil(&dir.join(format!("out/{strip}.laz")));
        }
        std::fs::remove_file(dir.join("out/planes.json")).unwrap();
        rigor_ok(dir, &["planes", "--project", "project.toml"]);
    }
    rigor_ok(dir, &["verify", "--project", "project.toml"]);
    let text = std::fs::read_to_string(dir.join("out/verification.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

/// Every seventh return made a low point (ASPRS class 7) 3 m under the ground, as a delivered
/// strip's noise is: ΔH at the control points and the strip differences stay the clean
/// block's (within 5 mm: the same ground, 6/7 of its points; measured 0.3 mm in ΔH's mean,
/// 0.2 mm in the differences'), because verify (and planes) leave the noise classes out. With
/// the noise counted (before session 16) 4 of the 13 control points were dropped and the strip
/// difference map came out empty.
#[test]
fn low_noise_points_count_neither_in_dh_nor_in_strip_differences() {
    let clean_dir = tempfile::tempdir().unwrap();
    let clean = verified(clean_dir.path(), None);
    let noisy_dir = tempfile::tempdir().unwrap();
    let spoil = |path: &Path| {
        let tmp = path.with_extension("noisy.laz");
        let mut k = 0;
        super::common::rewrite(
            path,
            &tmp,
            |_| {},
            |p| {
                k += 1;
                if k % 7 == 0 {
                    p.classification = las::point::Classification::LowPoint;
                    p.z -= 3.0;
                }
            },
        );
        std::fs::rename(&tmp, path).unwrap();
    };
    let noisy = verified(noisy_dir.path(), Some(&spoil));
    let (clean, noisy) = (&clean["sets"]["before"], &noisy["sets"]["before"]);
    for (what, b) in [("clean", clean), ("with noise", noisy)] {
        eprintln!(
            "{what}: ΔH {} strip differences {}",
            b["control"]["block"], b["strip_differences"][0]
        );
    }
    let dh = |b: &serde_json::Value, k: &str| b["control"]["block"][k].as_f64().unwrap();
    assert!(dh(clean, "count") >= 10.0, "{}", clean["control"]);
    assert_eq!(dh(clean, "count"), dh(noisy, "count"));
    for stat in ["mean", "rms"] {
        let (a, b) = (dh(clean, stat), dh(noisy, stat));
        assert!(
            (a - b).abs() < 0.005,
            "ΔH {stat}: clean {a} m, with noise {b} m"
        );
    }
    let diff = |b: &serde_json::Value, k: &str| b["strip_differences"][0][k].as_f64().unwrap();
    for stat in ["mean_m", "rms_m"] {
        let (a, b) = (diff(clean, stat), diff(noisy, stat));
        assert!(
            (a - b).abs() < 0.005,
            "strip difference {stat}: clean {a} m, with noise {b} m"
        );
    }
}
