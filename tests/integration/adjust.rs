//! The block adjustment against injected truth (issue 7's "done when"): simulated blocks with
//! known calibration errors and per-strip height offsets, adjusted through the CLI, every
//! estimate compared with the simulator's truth.json.
//!
//! The blocks inject exactly what is estimated (ΔΘ, Δs, ΔE_Y, ΔE_Z, ΔD per strip, strip L01
//! fixed) and keep the trajectory's random errors off, except in the correlated-trajectory
//! test: they are time-correlated (a 1 s Gauss-Markov process shared by thousands of pulses),
//! which only `trajectory_correlation_s` describes. Range and scan-angle noise stay on. The ground is flat between the objects,
//! except in the rolling-ground test, which checks that the curved ground does not bias the
//! estimates.

use std::path::{Path, PathBuf};
use std::process::Command;

use rigor::adjust::{CpuAccumulator, Settings, TieSet, Unknowns, adjust};
use rigor::project::Project;
use rigor::sensor::Sensor;
use rigor::simulate::{SimConfig, Simulation, write_block};
use serde_json::Value;

use super::common::rigor_bin;

const ESTIMATE: &str = "scan_angle_offset,scan_angle_scale,boresight_y,boresight_z,strip_down";

/// The demo block, smaller, with only the estimated errors injected.
pub(super) fn config(seed: u64, length_m: f64, pulse_rate_hz: f64) -> SimConfig {
    let mut c = SimConfig::preset("demo").unwrap();
    c.seed = seed;
    c.flight.length_m = length_m;
    c.scanner.pulse_rate_hz = pulse_rate_hz;
    let e = &mut c.errors;
    e.boresight_deg = [0.0, -0.02, 0.05];
    e.lever_arm_m = [0.0; 3];
    e.range_offset_m = 0.0;
    e.scan_angle_offset_deg = 0.002;
    e.scan_angle_scale = 5e-5;
    e.strip_position_m = [0.0, 0.0, 0.05];
    e.strip_attitude_deg = [0.0; 3];
    // Flat ground between the objects (see the rolling-ground test for the other case).
    c.scene.rolling_amplitude_m = 0.0;
    c.noise.position_m = [0.0; 3];
    c.noise.attitude_deg = [0.0; 3];
    c
}

/// Simulates the block into `dir` and extracts its tie planes with `rigor planes`.
fn prepare(dir: &Path, cfg: SimConfig) {
    let sim = Simulation::new(cfg).unwrap();
    write_block(&sim, dir, &|_, _, _| {}).unwrap();
    let out = Command::new(rigor_bin())
        .args(["planes", "--project"])
        .arg(dir.join("project.toml"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// `rigor adjust` with `estimate`; returns adjustment.json.
fn run_adjust(dir: &Path, estimate: &str, strips: bool) -> Value {
    run_adjust_with(dir, estimate, strips, &[])
}

/// [`run_adjust`] with more arguments.
fn run_adjust_with(dir: &Path, estimate: &str, strips: bool, more: &[&str]) -> Value {
    let mut cmd = Command::new(rigor_bin());
    cmd.args(["adjust", "--estimate", estimate, "--project"])
        .arg(dir.join("project.toml"))
        .args(more);
    if !strips {
        cmd.arg("--no-strips");
    }
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(dir.join("out/adjustment.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

/// (label, estimate, σ, truth) for every estimated unknown.
pub(super) fn compare(dir: &Path, doc: &Value) -> Vec<(String, f64, f64, f64)> {
    let truth: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("truth.json")).unwrap()).unwrap();
    let mut out = Vec::new();
    for (k, v) in doc["parameters"].as_object().unwrap() {
        let t = truth["corrections"][k]
            .as_f64()
            .unwrap_or_else(|| panic!("truth of {k}"));
        out.push((
            k.clone(),
            v["value"].as_f64().unwrap(),
            v["sigma"].as_f64().unwrap(),
            t,
        ));
    }
    for (s, params) in doc["strips"].as_object().unwrap() {
        for (k, v) in params.as_object().unwrap() {
            let t = truth["strips"][s]["corrections"][k].as_f64().unwrap();
            out.push((
                format!("{s}.{k}"),
                v["value"].as_f64().unwrap(),
                v["sigma"].as_f64().unwrap(),
                t,
            ));
        }
    }
    out
}

/// Control patches (`rigor planes`: one strip's plane on a control plane where no other strip's
/// patch links to it) tie that strip to the surveyed ground. With every strip's horizontal
/// position unknown (0.1 m injected per strip, no strip fixed: the control planes are the
/// datum), the adjustment with them determines the strips' north and east better than from the
/// control planes on tie planes alone, the same planes.json without its control patches, and
/// stays within 3σ of the truth.
#[test]
fn control_patches_tie_strips_to_surveyed_ground() {
    let d = tempfile::tempdir().unwrap();
    let mut c = config(3, 700.0, 50_000.0);
    c.errors.strip_position_m = [0.1, 0.1, 0.05];
    prepare(d.path(), c);
    let project = d.path().join("project.toml");
    let text = std::fs::read_to_string(&project).unwrap();
    let text: String = text
        .lines()
        .filter(|l| !l.starts_with("fixed_strip"))
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(&project, text).unwrap();
    let planes: Value =
        serde_json::from_str(&std::fs::read_to_string(d.path().join("out/planes.json")).unwrap())
            .unwrap();
    let patches = planes["control_patches"].as_array().unwrap().len();
    assert!(patches >= 2, "{patches} control patches");
    let mut without = planes.clone();
    without["control_patches"] = serde_json::json!([]);
    let without_file = d.path().join("planes_without_patches.json");
    std::fs::write(&without_file, without.to_string()).unwrap();
    let estimate = format!("{ESTIMATE},strip_north,strip_east");
    let b = run_adjust_with(
        d.path(),
        &estimate,
        false,
        &["--planes", without_file.to_str().unwrap()],
    );
    let a = run_adjust(d.path(), &estimate, false);
    assert_eq!(a["control_patches"].as_u64().unwrap() as usize, patches);
    assert_eq!(b["control_patches"], 0);
    assert!(
        a["control_planes_used"].as_u64() > b["control_planes_used"].as_u64(),
        "{} vs {}",
        a["control_planes_used"],
        b["control_planes_used"]
    );
    let (mut with, mut alone) = (0.0, 0.0);
    for (name, est, sigma, truth) in compare(d.path(), &a) {
        let z = (est - truth) / sigma;
        eprintln!("{name:<24} estimate {est:+.6} truth {truth:+.6} σ {sigma:.6} z {z:+.2}");
        assert!(z.abs() < 3.0, "{name}: {est} vs truth {truth}, σ {sigma}");
        if name.ends_with(".north_m") || name.ends_with(".east_m") {
            let (s, k) = name.split_once('.').unwrap();
            let sigma_b = b["strips"][s][k]["sigma"].as_f64().unwrap();
            eprintln!("    without control patches σ {sigma_b:.6}");
            assert!(
                sigma <= sigma_b * 1.001,
                "{name}: σ {sigma} with, {sigma_b} without"
            );
            with += sigma * sigma;
            alone += sigma_b * sigma_b;
        }
    }
    // Strip horizontal σ (RMS over strips and components) at least 20 % smaller with them.
    assert!(
        with.sqrt() < 0.8 * alone.sqrt(),
        "RMS σ {} with, {} without",
        with.sqrt(),
        alone.sqrt()
    );
    // A blunder on a control plane that only a control patch carries (25 cm, 25 σ, and within
    // the matching tolerance): the adjustment leaves that control out, and the rest holds.
    let on_ties = |id: &str| {
        planes["tie_planes"]
            .as_array()
            .unwrap()
            .iter()
            .any(|t| t["control"].as_array().unwrap().iter().any(|c| c == id))
    };
    let id = planes["control_patches"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|t| t["control"].as_array().unwrap())
        .map(|c| c.as_str().unwrap().to_string())
        .find(|id| !on_ties(id))
        .expect("a control plane only control patches carry");
    let mut blunder = planes.clone();
    for c in blunder["controls"].as_array_mut().unwrap() {
        if c["id"] == id.as_str() {
            c["d"] = serde_json::json!(c["d"].as_f64().unwrap() + 0.25);
        }
    }
    let blunder_file = d.path().join("planes_blunder.json");
    std::fs::write(&blunder_file, blunder.to_string()).unwrap();
    let c = run_adjust_with(
        d.path(),
        &estimate,
        false,
        &["--planes", blunder_file.to_str().unwrap()],
    );
    let rejected = |doc: &Value| doc["control_planes_rejected"].as_u64().unwrap();
    eprintln!(
        "control {id} off by 0.25 m: {} rejected, {} before",
        rejected(&c),
        rejected(&a)
    );
    assert!(
        rejected(&c) > rejected(&a),
        "{} vs {}",
        rejected(&c),
        rejected(&a)
    );
    for (name, est, sigma, truth) in compare(d.path(), &c) {
        let z = (est - truth) / sigma;
        assert!(
            z.abs() < 3.0,
            "with the blunder, {name}: {est} vs truth {truth}, σ {sigma}"
        );
    }
}

/// Seed 2: on this block seed 1 puts L02.down_m at −3.5σ, the only one of 42 estimates beyond
/// 3σ over seeds 1–6 (pooled z RMS 1.11, README "Block adjustment"); honest σ allow that now
/// and then, and the thirty-seed test below checks the σ themselves.
#[test]
fn injected_calibration_and_strip_heights_are_recovered_within_3_sigma() {
    let d = tempfile::tempdir().unwrap();
    prepare(d.path(), config(2, 700.0, 50_000.0));
    let doc = run_adjust(d.path(), ESTIMATE, true);
    assert_eq!(doc["converged"], true, "{doc}");
    let rows = compare(d.path(), &doc);
    assert_eq!(rows.len(), 4 + 3, "{rows:?}");
    for (name, est, sigma, truth) in &rows {
        let z = (est - truth) / sigma;
        eprintln!("{name:<24} estimate {est:+.6} truth {truth:+.6} σ {sigma:.6} z {z:+.2}");
        assert!(z.abs() < 3.0, "{name}: {est} vs truth {truth}, σ {sigma}");
    }
    // Residuals at the tie planes fall to the noise level: the points' own σ along the normal
    // is 2.6 cm here (2 cm + 10 ppm of range, scan-angle noise).
    let before = doc["verification"]["before"]["rms_ds_m"].as_f64().unwrap();
    let after = doc["verification"]["after"]["rms_ds_m"].as_f64().unwrap();
    let s0 = doc["sigma0"].as_f64().unwrap();
    eprintln!("rms before {before:.4} m after {after:.4} m σ̂0 {s0:.3}");
    assert!(after < 0.03 && before > 2.0 * after, "{before} → {after}");
    assert!((0.8..1.2).contains(&s0), "σ̂0 {s0}");
    // The adjusted strips carry plane_id, residual and σ; the adjusted sensor file the values.
    let info = rigor::io::las::read_info(&d.path().join("out/adjusted/L02.laz")).unwrap();
    for dim in ["sigma_x", "sigma_z", "total_tvu", "plane_id", "residual"] {
        assert!(
            info.extra_dims.iter().any(|x| x == dim),
            "{dim}: {:?}",
            info.extra_dims
        );
    }
    let adjusted = Sensor::load(&d.path().join("out/sensor.adjusted.toml")).unwrap();
    let truth = Sensor::load(&d.path().join("truth/sensor.toml")).unwrap();
    let z = (adjusted.boresight[2] - truth.boresight[2]).to_degrees()
        / doc["parameters"]["boresight_z_deg"]["sigma"]
            .as_f64()
            .unwrap();
    assert!(z.abs() < 3.0, "adjusted sensor boresight_z off by {z} σ");

    // Asking for ΔE_X with ΔΘ: reported as inseparable, not silently answered.
    let doc = run_adjust(
        d.path(),
        "scan_angle_offset,boresight_x,scan_angle_scale,boresight_y,boresight_z,strip_down",
        false,
    );
    let pair = doc["correlations"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| {
            let (a, b) = (c["a"].as_str().unwrap(), c["b"].as_str().unwrap());
            [a, b].contains(&"boresight_x_deg") && [a, b].contains(&"scan_angle_offset_deg")
        })
        .unwrap_or_else(|| {
            panic!(
                "no boresight_x / scan_angle_offset pair: {}",
                doc["correlations"]
            )
        });
    assert!(pair["rho"].as_f64().unwrap().abs() > 0.9, "{pair}");
    let det = doc["determinability"].as_array().unwrap();
    let bx = det
        .iter()
        .find(|d| d["parameter"] == "boresight_x_deg")
        .unwrap();
    assert_eq!(bx["determined"], false, "{bx}");
    assert!(
        bx["reason"].as_str().unwrap().contains("scan_angle_offset"),
        "{bx}"
    );
}

/// Issue 7's honesty criterion, end to end (simulation, extraction, adjustment): over thirty
/// blocks the RMS of z = (estimate − truth) / σ of every parameter lies within a factor 1.5 of 1.
/// Thirty, not ten: the RMS of n standard normals scatters ±1/√(2n), ±22 % for ten, so a
/// factor-1.5 test on ten values flags honest σ now and then (seeds 1–10 put ΔE_Z at 1.78,
/// carried by seed 9's +4.1σ, which 30 other noise seeds on the same block put at RMS 0.91;
/// README "Block adjustment"), while ±13 % for thirty still fails σ that are 1.5× off.
#[test]
fn reported_sigma_match_the_spread_over_thirty_seeds() {
    let mut z_all = Vec::new();
    let mut per_param: std::collections::BTreeMap<String, Vec<f64>> = Default::default();
    for seed in 1..=30 {
        let d = tempfile::tempdir().unwrap();
        prepare(d.path(), config(seed, 500.0, 30_000.0));
        let doc = run_adjust(d.path(), ESTIMATE, false);
        for (name, est, sigma, truth) in compare(d.path(), &doc) {
            let z = (est - truth) / sigma;
            z_all.push(z);
            per_param.entry(name).or_default().push(z);
        }
    }
    let rms = |v: &[f64]| (v.iter().map(|z| z * z).sum::<f64>() / v.len() as f64).sqrt();
    let honest = 1.0 / 1.5..1.5;
    for (name, z) in &per_param {
        eprintln!("{name:<24} RMS z over {} seeds: {:.2}", z.len(), rms(z));
        assert!(
            honest.contains(&rms(z)),
            "{name}: estimates scatter {:.2} × their σ",
            rms(z)
        );
    }
    let pooled = rms(&z_all);
    eprintln!("pooled RMS z: {pooled:.3} over {} estimates", z_all.len());
    assert!(
        (0.85..1.15).contains(&pooled),
        "estimates scatter {pooled:.2} × their reported σ"
    );
}

/// The default scene's rolling ground (3 m amplitude, 350 m wavelength) around the flat disc:
/// each strip's ground patches are planar on their own, but linked across strips they chain
/// into one tie plane over the whole curved ground (≈ 0.9 m RMS), which the adjustment must
/// drop rather than fit. Splitting that chain into planar strip parts was tried (session 5):
/// the parts are curved by centimetres, σ̂0 rose to 2.4 and the estimates to 6σ pooled.
#[test]
fn rolling_ground_leaves_the_sigma_honest() {
    let mut z_all = Vec::new();
    let mut dropped = 0;
    for seed in 1..=10 {
        let d = tempfile::tempdir().unwrap();
        let mut cfg = config(seed, 500.0, 30_000.0);
        cfg.scene.rolling_amplitude_m = 3.0;
        prepare(d.path(), cfg);
        let doc = run_adjust(d.path(), ESTIMATE, false);
        let rejected = doc["planes_rejected"].as_u64().unwrap();
        assert!(
            rejected >= 1,
            "seed {seed}: the chained ground plane should be dropped"
        );
        dropped += rejected;
        for (name, est, sigma, truth) in compare(d.path(), &doc) {
            let z = (est - truth) / sigma;
            assert!(z.abs() < 4.0, "seed {seed} {name}: {z:+.2}σ from the truth");
            z_all.push(z);
        }
    }
    let pooled = (z_all.iter().map(|z| z * z).sum::<f64>() / z_all.len() as f64).sqrt();
    eprintln!(
        "rolling ground: pooled RMS z {pooled:.3} over {} estimates, {dropped} planes dropped",
        z_all.len()
    );
    // The RMS of 70 standard normals is 1 ± 0.085.
    assert!(
        (0.75..1.3).contains(&pooled),
        "estimates scatter {pooled:.2} × their σ on rolling ground"
    );
}

/// The trajectory's random errors on (the simulator's default: 2–3 cm, 0.002–0.005°, a 1 s
/// Gauss-Markov process, written to the smrmsg and, as `trajectory_correlation_s`, to the
/// project): the points of a plane in a strip share them. With the correlation in the
/// covariance (`super::correlated` in the library) the estimates scatter as their σ say;
/// taken as independent per point (`--trajectory-correlation 0`), the same estimates scatter
/// many times their σ (13× when this test was written).
#[test]
fn correlated_trajectory_errors_leave_the_sigma_honest() {
    let (mut with, mut without) = (Vec::new(), Vec::new());
    for seed in 1..=10 {
        let d = tempfile::tempdir().unwrap();
        let mut cfg = config(seed, 500.0, 30_000.0);
        let default = rigor::simulate::config::Noise::default();
        cfg.noise.position_m = default.position_m;
        cfg.noise.attitude_deg = default.attitude_deg;
        cfg.noise.correlation_time_s = 1.0;
        prepare(d.path(), cfg);
        let project = std::fs::read_to_string(d.path().join("project.toml")).unwrap();
        assert!(
            project.contains("trajectory_correlation_s = 1"),
            "{project}"
        );
        let doc = run_adjust(d.path(), ESTIMATE, false);
        for (name, est, sigma, truth) in compare(d.path(), &doc) {
            let z = (est - truth) / sigma;
            assert!(z.abs() < 4.0, "seed {seed} {name}: {z:+.2}σ from the truth");
            with.push(z);
        }
        let doc = run_adjust_with(
            d.path(),
            ESTIMATE,
            false,
            &["--trajectory-correlation", "0"],
        );
        without.extend(
            compare(d.path(), &doc)
                .into_iter()
                .map(|(_, est, sigma, truth)| (est - truth) / sigma),
        );
    }
    let rms = |v: &[f64]| (v.iter().map(|z| z * z).sum::<f64>() / v.len() as f64).sqrt();
    eprintln!(
        "trajectory errors on: pooled RMS z {:.2} with the correlation, {:.2} without",
        rms(&with),
        rms(&without)
    );
    // The RMS of 70 standard normals is 1 ± 0.085.
    assert!((0.75..1.3).contains(&rms(&with)), "with: {:.2}", rms(&with));
    assert!(rms(&without) > 3.0, "without: {:.2}", rms(&without));
}

/// `rigor adjust --pre-analysis` predicts, from the planned block's sim.toml alone, the σ the
/// adjustment of that block then reports (correlated trajectory errors included, as the
/// simulated project states them), and with `--trajectory-correlation 0` the point-wise ones.
#[test]
fn pre_analysis_predicts_the_sigma_of_the_adjustment() {
    let d = tempfile::tempdir().unwrap();
    let (cfg, sim_toml) = planned_block(d.path(), None);
    let predict = |more: &[&str], out: &str| -> Vec<f64> {
        pre_analysis(&sim_toml, &d.path().join(out), more)
            .into_iter()
            .map(|(_, sigma)| sigma)
            .collect()
    };
    let correlated = predict(&[], "pre");
    let point_wise = predict(&["--trajectory-correlation", "0"], "pre0");
    let block = d.path().join("block");
    prepare(&block, cfg);
    let doc = run_adjust(&block, ESTIMATE, false);
    // A correlation time that is not one is bad input.
    let o = Command::new(rigor_bin())
        .args([
            "adjust",
            "--no-strips",
            "--trajectory-correlation=-1",
            "--project",
        ])
        .arg(block.join("project.toml"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("--trajectory-correlation -1"), "{err}");
    let mut reported = doc["parameters"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(k, v)| (k.clone(), v["sigma"].as_f64().unwrap()))
        .collect::<Vec<_>>();
    for (s, params) in doc["strips"].as_object().unwrap() {
        for (k, v) in params.as_object().unwrap() {
            reported.push((format!("{s}.{k}"), v["sigma"].as_f64().unwrap()));
        }
    }
    assert_eq!(reported.len(), correlated.len());
    // The reduced unknowns' order: calibration as estimated, then per strip.
    let order = [
        "scan_angle_offset_deg",
        "scan_angle_scale",
        "boresight_y_deg",
        "boresight_z_deg",
    ];
    let sigma_of = |k: usize| -> f64 {
        let key = if k < order.len() {
            order[k].to_string()
        } else {
            format!("L0{}.down_m", k - order.len() + 2)
        };
        reported
            .iter()
            .find(|(n, _)| *n == key)
            .unwrap_or_else(|| panic!("{key}"))
            .1
    };
    for (k, (&c, &p)) in correlated.iter().zip(&point_wise).enumerate() {
        let r = sigma_of(k);
        eprintln!("unknown {k}: predicted {c:.3e} (point-wise {p:.3e}), reported {r:.3e}");
        assert!(
            (0.75..1.33).contains(&(c / r)),
            "unknown {k}: predicted {c:e} vs reported {r:e}"
        );
        assert!(
            c > 3.0 * p,
            "unknown {k}: shared errors should dominate ({c:e} vs {p:e})"
        );
    }
}

/// The pre-analyses' planned block: the small test block with the simulator's default
/// trajectory noise (correlation time `tau` when given), written to `dir`/sim.toml.
fn planned_block(dir: &Path, tau: Option<f64>) -> (SimConfig, PathBuf) {
    let mut cfg = config(4, 500.0, 30_000.0);
    let default = rigor::simulate::config::Noise::default();
    cfg.noise.position_m = default.position_m;
    cfg.noise.attitude_deg = default.attitude_deg;
    if let Some(t) = tau {
        cfg.noise.correlation_time_s = t;
    }
    let sim_toml = dir.join("sim.toml");
    std::fs::write(&sim_toml, toml::to_string(&cfg).unwrap()).unwrap();
    (cfg, sim_toml)
}

/// `rigor adjust --pre-analysis` of the block `sim_toml` into `out` with `more` arguments:
/// each unknown's label and predicted σ.
fn pre_analysis(sim_toml: &Path, out: &Path, more: &[&str]) -> Vec<(String, f64)> {
    let o = Command::new(rigor_bin())
        .args([
            "adjust",
            "--pre-analysis",
            "--estimate",
            ESTIMATE,
            "--config",
        ])
        .arg(sim_toml)
        .arg("-o")
        .arg(out)
        .args(more)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(out.join("pre_analysis.json")).unwrap();
    let doc: Value = serde_json::from_str(&text).unwrap();
    doc["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            let label = p["parameter"].as_str().unwrap().to_string();
            (label, p["predicted_sigma"].as_f64().unwrap())
        })
        .collect()
}

/// The pre-analysis with gauss-markov strip corrections (issue 17) predicts the σ of every
/// knot that the adjustment of the same block reports (σ0 = 1 against the reported σ, which
/// scale by max(σ̂0, 1)²): same knots, since the knots follow from τ and the same tie planes.
#[test]
fn pre_analysis_predicts_the_knots_sigma() {
    let d = tempfile::tempdir().unwrap();
    let (cfg, sim_toml) = planned_block(d.path(), Some(20.0));
    let gm = ["--strip-corrections", "gauss-markov"];
    let predicted = pre_analysis(&sim_toml, &d.path().join("pre"), &gm);
    let block = d.path().join("block");
    prepare(&block, cfg);
    let doc = run_adjust_with(&block, ESTIMATE, false, &gm);
    assert_eq!(doc["strip_corrections"], "gauss-markov");
    let mut reported: Vec<(String, f64)> = doc["parameters"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(k, v)| (k.clone(), v["sigma"].as_f64().unwrap()))
        .collect();
    // A knot is labelled by its strip and time: `L02.down_m@123.45`.
    for (s, params) in doc["strips"].as_object().unwrap() {
        let knots = &params["knots"];
        let sigma = knots["down_m"]["sigma"].as_array().unwrap();
        for (t, v) in knots["time"].as_array().unwrap().iter().zip(sigma) {
            let label = format!("{s}.down_m@{:.2}", t.as_f64().unwrap());
            reported.push((label, v.as_f64().unwrap()));
        }
    }
    assert_eq!(
        reported.len(),
        predicted.len(),
        "{predicted:?}\n{reported:?}"
    );
    assert!(
        reported.len() > 4 + 4 * 2,
        "several knots per strip: {reported:?}"
    );
    for (label, p) in &predicted {
        let r = reported
            .iter()
            .find(|(n, _)| n == label)
            .unwrap_or_else(|| panic!("{label} not in {reported:?}"))
            .1;
        eprintln!("{label}: predicted {p:.3e}, reported {r:.3e}");
        assert!(
            (0.75..1.33).contains(&(p / r)),
            "{label}: predicted {p:e} vs reported {r:e}"
        );
    }
}

/// The knot residual (the default under gauss-markov knots) against
/// `--covariance-trajectory-error process` changes what the covariance counts, not the
/// estimate: the same values (the weights are the same), every σ finite and positive, some σ
/// moved by more than 1 % from the whole process's, and adjustment.json says which was
/// counted. With constant corrections there are no knots to leave a residual: exit 2, naming
/// the option.
#[test]
fn the_knot_residual_changes_the_sigma_not_the_estimate() {
    let d = tempfile::tempdir().unwrap();
    let (cfg, _) = planned_block(d.path(), Some(20.0));
    let block = d.path().join("block");
    prepare(&block, cfg);
    let gm = ["--strip-corrections", "gauss-markov"];
    // The default under gauss-markov knots: the knot residual.
    let residual = run_adjust_with(&block, ESTIMATE, false, &gm);
    let more = [&gm[..], &["--covariance-trajectory-error", "process"]].concat();
    let process = run_adjust_with(&block, ESTIMATE, false, &more);
    assert_eq!(process["covariance_trajectory_error"], "process");
    assert_eq!(residual["covariance_trajectory_error"], "knot-residual");
    let (p, r) = (
        process["parameters"].as_object().unwrap(),
        residual["parameters"].as_object().unwrap(),
    );
    assert_eq!(p.len(), r.len());
    let mut moved = 0.0f64;
    for (name, a) in p {
        let b = &r[name];
        let (va, vb) = (a["value"].as_f64().unwrap(), b["value"].as_f64().unwrap());
        let (sa, sb) = (a["sigma"].as_f64().unwrap(), b["sigma"].as_f64().unwrap());
        assert!((va - vb).abs() <= 1e-9 * sa, "{name}: {va} vs {vb}");
        assert!(sb.is_finite() && sb > 0.0, "{name}: σ {sb}");
        moved = moved.max((sb / sa - 1.0).abs());
        eprintln!("{name}: σ process {sa:.3e}, knot residual {sb:.3e}");
    }
    assert!(moved > 0.01, "no σ moved: {moved}");
    let o = Command::new(rigor_bin())
        .args(["adjust", "--estimate", ESTIMATE, "--no-strips", "--project"])
        .arg(block.join("project.toml"))
        .args(["--covariance-trajectory-error", "knot-residual"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("covariance_trajectory_error"), "{err}");
}

/// The adjustment alone, without plane extraction in the loop: one block simulated without
/// noise, its tie set adjusted again and again with fresh Gaussian range and scan-angle noise
/// of the stochastic model's σ (drawn here, independently of which points extraction chose).
/// The estimates' spread about the noise-free solution must match the reported σ.
#[test]
fn reported_sigma_match_the_spread_over_fresh_noise_on_one_tie_set() {
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};
    let d = tempfile::tempdir().unwrap();
    let mut cfg = config(7, 500.0, 30_000.0);
    cfg.noise.enabled = false;
    prepare(d.path(), cfg);
    let project = Project::load(&d.path().join("project.toml")).unwrap();
    let sensor = Sensor::load(&project.sensor).unwrap();
    let exact = TieSet::load(&project, &d.path().join("out/planes.json"), &|_| {}).unwrap();
    let estimate: Vec<String> = ESTIMATE.split(',').map(String::from).collect();
    let u = Unknowns::new(
        &estimate,
        Some("L01"),
        &Default::default(),
        &exact.strip_names,
    )
    .unwrap();
    let settings = Settings::default();
    let run = |set: &TieSet| {
        adjust(set, &sensor, &u, &settings, &mut CpuAccumulator, &|_, _| {}).unwrap()
    };
    let base = run(&exact);
    let n = base.x.len();
    let runs = 40;
    let mut rng = rand::rngs::StdRng::seed_from_u64(5);
    let mut z2 = vec![0.0; n];
    for _ in 0..runs {
        let mut set = exact.clone();
        for p in set.points.iter_mut() {
            let (a, b): (f64, f64) = (
                StandardNormal.sample(&mut rng),
                StandardNormal.sample(&mut rng),
            );
            p.range += f64::from(p.sigma[7]) * a;
            p.scan += f64::from(p.sigma[6]) * b;
        }
        set.refit_planes(&sensor);
        let sol = run(&set);
        for (i, z2) in z2.iter_mut().enumerate() {
            *z2 += ((sol.x[i] - base.x[i]) / sol.sigma(i)).powi(2) / runs as f64;
        }
    }
    let names: Vec<String> = u.list.iter().map(|k| k.label(&exact.strip_names)).collect();
    for (name, z2) in names.iter().zip(&z2) {
        eprintln!("{name:<24} RMS z over {runs} noise draws: {:.2}", z2.sqrt());
        // 40 draws: the RMS of 40 standard normals is 1 ± 0.11.
        assert!(
            (0.65..1.4).contains(&z2.sqrt()),
            "{name}: RMS z {:.2}",
            z2.sqrt()
        );
    }
    let pooled = (z2.iter().sum::<f64>() / n as f64).sqrt();
    eprintln!("pooled RMS z: {pooled:.3}");
    assert!((0.8..1.2).contains(&pooled), "pooled RMS z {pooled:.2}");
}

#[test]
fn one_percent_blunders_are_rejected_and_bias_nothing() {
    let d = tempfile::tempdir().unwrap();
    prepare(d.path(), config(2, 600.0, 40_000.0));
    let project = Project::load(&d.path().join("project.toml")).unwrap();
    let sensor = Sensor::load(&project.sensor).unwrap();
    let mut set = TieSet::load(&project, &d.path().join("out/planes.json"), &|_| {}).unwrap();
    let estimate: Vec<String> = ESTIMATE.split(',').map(String::from).collect();
    let u = Unknowns::new(
        &estimate,
        Some("L01"),
        &Default::default(),
        &set.strip_names.clone(),
    )
    .unwrap();
    let settings = Settings::default();
    let clean = adjust(
        &set,
        &sensor,
        &u,
        &settings,
        &mut CpuAccumulator,
        &|_, _| {},
    )
    .unwrap();
    // Every 100th plane point: its range 1 to 5 m too long or short.
    let mut blunders = Vec::new();
    for i in (37..set.points.len()).step_by(100) {
        let size = 1.0 + 4.0 * ((i * 7919) % 1000) as f64 / 1000.0;
        set.points[i].range += if i % 200 < 100 { size } else { -size };
        blunders.push(i);
    }
    set.refit_planes(&sensor);
    let dirty = adjust(
        &set,
        &sensor,
        &u,
        &settings,
        &mut CpuAccumulator,
        &|_, _| {},
    )
    .unwrap();
    assert!(dirty.converged);
    let found = blunders
        .iter()
        .filter(|&&i| dirty.points[i].rejected)
        .count();
    eprintln!(
        "{} blunders among {} points: {found} rejected; {} rejected in all (clean run: {})",
        blunders.len(),
        set.points.len(),
        dirty.points_rejected,
        clean.points_rejected
    );
    assert_eq!(found, blunders.len(), "every 1–5 m blunder is rejected");
    for (i, k) in u.list.iter().enumerate() {
        let shift = (dirty.x[i] - clean.x[i]) / clean.sigma(i);
        eprintln!(
            "{:<20} shift by blunders: {shift:+.3} σ",
            k.label(&set.strip_names)
        );
        assert!(shift.abs() < 1.0, "{}: biased by {shift} σ", k.name);
    }
}

/// Gauss-markov knots fine enough for the sparse solve (past its 1 000 unknowns) through the
/// CLI, with correlated trajectory errors: the covariance is kept per strip, every σ is finite
/// and positive, the inseparable calibration pair is still flagged, each strip's time-mean
/// has its σ, and the adjusted strips get their σ from the strips' blocks.
#[test]
fn fine_gauss_markov_knots_keep_the_covariance_per_strip() {
    let d = tempfile::tempdir().unwrap();
    prepare(d.path(), config(2, 700.0, 50_000.0));
    let estimate = "scan_angle_offset,boresight_x,boresight_y,boresight_z,strip_north,strip_east,strip_down,strip_roll,strip_pitch,strip_heading";
    let more = [
        "--strip-corrections",
        "gauss-markov",
        "--knot-spacing",
        "0.2",
        "--trajectory-correlation",
        "20",
    ];
    let doc = run_adjust_with(d.path(), estimate, true, &more);
    assert_eq!(
        doc["covariance_kept"], "per strip",
        "{}",
        doc["covariance_kept"]
    );
    let det = doc["determinability"].as_array().unwrap();
    assert!(det.len() > 1000, "{} unknowns", det.len());
    for p in det {
        let r = p["posterior_to_prior"].as_f64().unwrap();
        assert!(r.is_finite() && r > 0.0, "{p}");
    }
    let pair = doc["correlations"].as_array().unwrap().iter().any(|c| {
        let (a, b) = (c["a"].as_str().unwrap(), c["b"].as_str().unwrap());
        [a, b].contains(&"boresight_x_deg") && [a, b].contains(&"scan_angle_offset_deg")
    });
    assert!(
        pair,
        "no boresight_x / scan_angle_offset pair: {}",
        doc["correlations"]
    );
    for (name, strip) in doc["strips"].as_object().unwrap() {
        let sigma = strip["down_m"]["sigma"].as_f64();
        assert!(
            sigma.is_some_and(|s| s > 0.0),
            "{name}: {}",
            strip["down_m"]
        );
    }
    let info = rigor::io::las::read_info(&d.path().join("out/adjusted/L02.laz")).unwrap();
    assert!(
        info.extra_dims.iter().any(|x| x == "sigma_z"),
        "{:?}",
        info.extra_dims
    );
}
