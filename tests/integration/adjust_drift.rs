//! Time-dependent strip corrections (issue 17) against a drift injected into one strip's
//! trajectory: the synthetic tie set of `rigor::adjust::synthetic` (three strips, 33 s each,
//! a boresight and range-offset error, 2 cm range noise), with strip S02's recorded
//! positions moved up by a known d(t). A correction "down" of +d(t) undoes it.

use std::collections::BTreeMap;

use rigor::adjust::synthetic::synthetic;
use rigor::adjust::timeline::{CorrectionModel, Timeline};
use rigor::adjust::unknowns::UnknownsParams;
use rigor::adjust::{CpuAccumulator, Settings, Solution, TieSet, Unknowns, adjust};
use rigor::frames::Vec3;
use rigor::sensor::Sensor;

const ESTIMATE: [&str; 5] = [
    "boresight_x",
    "boresight_y",
    "boresight_z",
    "range_offset",
    "strip_down",
];

fn estimate() -> Vec<String> {
    ESTIMATE.iter().map(|s| s.to_string()).collect()
}

/// The synthetic block with strip S02 (index 1) raised by `drift(t)` metres.
fn drifted(seed: u64, drift: &dyn Fn(f64) -> f64) -> (TieSet, Sensor) {
    let (mut set, sensor) = synthetic(30_000, 90, 3, seed);
    let up = set.frame.to_enu.transpose() * Vec3::new(0.0, 0.0, 1.0);
    for p in set.points.iter_mut().filter(|p| p.strip == 1) {
        p.position = (Vec3::from(p.position) + up * drift(p.time)).into();
    }
    (set, sensor)
}

fn solve(set: &TieSet, sensor: &Sensor, unknowns: &Unknowns, tau: f64) -> Solution {
    let settings = Settings {
        trajectory_correlation_s: tau,
        ..Settings::default()
    };
    let s = adjust(
        set,
        sensor,
        unknowns,
        &settings,
        &mut CpuAccumulator,
        &|_, _| {},
    )
    .unwrap();
    assert!(s.converged, "{:?}", s.history);
    s
}

/// The unknowns of `set` under `model`, S01's mean fixed.
fn unknowns_for(
    set: &mut TieSet,
    model: CorrectionModel,
    spacing: Option<f64>,
    tau: f64,
) -> Unknowns {
    let prior = BTreeMap::new();
    let estimate = estimate();
    Unknowns::for_tie_set(
        set,
        &UnknownsParams {
            estimate: &estimate,
            fixed_strip: Some("S01"),
            prior_sigma: &prior,
            strip_corrections: model,
            knot_spacing_s: spacing,
            correlation_s: tau,
            across_strips: false,
            knot_residual: false,
        },
    )
    .unwrap()
}

/// S02's "down" correction relative to S01's at time `t`, with σ: without control, S01's
/// mean is the datum (its whole correction under the constant model) and a drift common to
/// all strips is seen by no tie plane (the planes are free), so what the planes determine is
/// one strip against another. S01 has no drift of its own, so the truth is d(t).
fn relative(u: &Unknowns, s: &Solution, t: f64) -> (f64, f64) {
    let n = u.len();
    let mut g = vec![0.0; n];
    for (strip, sign) in [(1, 1.0), (0, -1.0)] {
        // A fixed strip under the constant model has no unknowns: its correction is zero.
        let (i, a) = u.timeline.locate(strip, t);
        if let Some(c) = u.strip_column(strip, i, 0) {
            g[c] += sign * (1.0 - a);
        }
        if a > 0.0 {
            g[u.strip_column(strip, i + 1, 0).unwrap()] += sign * a;
        }
    }
    let value: f64 = g.iter().zip(&s.x).map(|(g, x)| g * x).sum();
    let var: f64 = (0..n)
        .flat_map(|a| (0..n).map(move |b| (a, b)))
        .map(|(a, b)| g[a] * g[b] * s.covariance(a, b).expect("a small block keeps it whole"))
        .sum();
    (value, var.max(0.0).sqrt())
}

/// z = (relative estimate − drift)/σ at time `t`, and σ, printed for the record.
fn knot_z(u: &Unknowns, s: &Solution, t: f64, drift: &dyn Fn(f64) -> f64) -> (f64, f64) {
    let (est, sigma) = relative(u, s, t);
    let z = (est - drift(t)) / sigma;
    eprintln!(
        "t {t:6.2}: {est:+.4} m, truth {:+.4}, σ {sigma:.4}, z {z:+.2}",
        drift(t)
    );
    (z, sigma)
}

/// A gauss-markov strip with a single knot is the constant model: same normal equations,
/// same prior, same estimates and σ (to 1e-9 σ). S01 is not fixed here, since the constant
/// model removes a fixed strip's unknowns while a time-dependent one holds its mean.
#[test]
fn one_knot_gauss_markov_equals_constant() {
    let (mut set, sensor) = drifted(5, &|t| 0.002 * t);
    let names = set.strip_names.clone();
    let prior: BTreeMap<String, f64> = [("strip_down".to_string(), 0.2)].into();
    let estimate = estimate();
    let constant = Unknowns::new(&estimate, None, &prior, &names).unwrap();
    let a = solve(&set, &sensor, &constant, 0.0);
    let mid: Vec<Vec<f64>> = set
        .spans
        .iter()
        .map(|s| vec![s.map_or(0.0, |(t0, t1)| 0.5 * (t0 + t1))])
        .collect();
    let timeline = Timeline {
        model: CorrectionModel::GaussMarkov,
        knots: mid,
        tau: 20.0,
        across_strips: false,
        knot_residual: false,
    };
    let gm = Unknowns::timed(
        &estimate,
        None,
        &prior,
        &names,
        timeline,
        &set.trajectory_sigma(),
    )
    .unwrap();
    set.split_at_knots(&gm.timeline);
    assert_eq!(gm.len(), constant.len());
    let b = solve(&set, &sensor, &gm, 0.0);
    for i in 0..a.x.len() {
        let (sa, sb) = (a.sigma(i), b.sigma(i));
        let z = (a.x[i] - b.x[i]) / sa;
        assert!(
            z.abs() < 1e-9,
            "unknown {i}: {} vs {} (σ {sa})",
            a.x[i],
            b.x[i]
        );
        assert!((sa - sb).abs() < 1e-9 * sa, "σ of {i}: {sa} vs {sb}");
    }
    assert_eq!(a.iterations, b.iterations);
}

/// A linear drift of 6 cm over S02's 33 s: the linear model recovers S02 against S01 within
/// 3σ at both ends (σ below 2 mm: thousands of points with 2 cm range noise); the constant
/// model's single value sits at the mean and misses both ends by about 3 cm.
#[test]
fn linear_corrections_recover_a_linear_drift() {
    let drift = |t: f64| 0.06 * (t / 33.0) - 0.03;
    let (mut set, sensor) = drifted(6, &drift);
    let u = unknowns_for(&mut set, CorrectionModel::Linear, None, 0.0);
    let s = solve(&set, &sensor, &u, 0.0);
    let knots = u.timeline.knots[1].clone();
    assert_eq!(knots.len(), 2);
    for &t in &knots {
        let (z, sigma) = knot_z(&u, &s, t, &drift);
        assert!(z.abs() < 3.0 && sigma < 0.002, "t {t}: z {z}, σ {sigma}");
    }
    // The plane yield along time: with one interval per strip, both knots of S02 see (nearly)
    // all of its used points and tie planes.
    let support = rigor::adjust::report::knot_support(&set, &u, &s);
    let used: Vec<&rigor::adjust::tieset::PlanePoint> = set
        .points
        .iter()
        .zip(&s.points)
        .filter(|(p, r)| p.strip == 1 && !r.rejected)
        .map(|(p, _)| p)
        .collect();
    let planes: std::collections::BTreeSet<u32> = used.iter().map(|p| p.plane).collect();
    for k in &support[1] {
        assert!(
            k.points + 2 >= used.len() && k.points <= used.len(),
            "{k:?} of {}",
            used.len()
        );
        assert!(
            k.tie_planes + 1 >= planes.len() && k.tie_planes <= planes.len(),
            "{k:?}"
        );
    }
    assert!(planes.len() > 10);
    let summary = rigor::adjust::report::summary(&set, &u, &s);
    let line = format!(
        "  {:<12} {} {}",
        "S02", support[1][0].tie_planes, support[1][1].tie_planes
    );
    assert!(
        summary.contains("tie planes per knot") && summary.contains(&line),
        "{summary}"
    );
    assert!(!summary.contains("see no tie plane"), "{summary}");
    // S01's mean is the datum: its time-mean correction is zero.
    assert!(s.strips[0][2].abs() < 1e-5, "{:?}", s.strips[0]);
    let mut set_c = drifted(6, &drift).0;
    let uc = unknowns_for(&mut set_c, CorrectionModel::Constant, None, 0.0);
    let sc = solve(&set_c, &sensor, &uc, 0.0);
    let c = sc.strips[1][2];
    eprintln!("constant: {c:+.4}");
    assert!(c.abs() < 0.01 && (c - drift(knots[0])).abs() > 0.02);
}

/// A wavy drift (±5 cm, 25 s period) followed by gauss-markov knots (τ 20 s, the smrmsg's
/// 5 cm as process σ): S02 against S01 follows it within 3.5σ at every knot and within 5 mm
/// RMS over the strip (the σ, 7 cm, are conservative: the sandwich counts the smrmsg's
/// 3–5 cm shared error that the synthetic set does not inject), a third of the constant and
/// linear models' misfit or less; half the knot spacing changes the curve by less than 5 mm.
#[test]
fn gauss_markov_corrections_follow_a_wavy_drift() {
    let drift = |t: f64| 0.05 * (std::f64::consts::TAU * t / 25.0).sin();
    let tau = 20.0;
    let fit = |model: CorrectionModel, spacing: Option<f64>| {
        let (mut set, sensor) = drifted(8, &drift);
        let u = unknowns_for(&mut set, model, spacing, tau);
        let s = solve(&set, &sensor, &u, tau);
        let (t0, t1) = set.spans[1].unwrap();
        let n = 200;
        let rms = ((0..=n)
            .map(|i| {
                let t = t0 + (t1 - t0) * i as f64 / n as f64;
                (relative(&u, &s, t).0 - drift(t)).powi(2)
            })
            .sum::<f64>()
            / (n + 1) as f64)
            .sqrt();
        (u, s, rms)
    };
    let (u, s, rms_gm) = fit(CorrectionModel::GaussMarkov, None);
    let knots = u.timeline.knots[1].clone();
    eprintln!(
        "{} knots, spacing {:.2} s",
        knots.len(),
        knots[1] - knots[0]
    );
    assert!(knots.len() >= 5, "{knots:?}");
    let mut worst = 0.0f64;
    for &t in &knots {
        worst = worst.max(knot_z(&u, &s, t, &drift).0.abs());
    }
    assert!(worst < 3.5, "worst knot at {worst:.2}σ");
    let (_, _, rms_c) = fit(CorrectionModel::Constant, None);
    let (_, _, rms_l) = fit(CorrectionModel::Linear, None);
    eprintln!("misfit rms: gauss-markov {rms_gm:.4} m, linear {rms_l:.4} m, constant {rms_c:.4} m");
    assert!(rms_gm < 0.005, "misfit {rms_gm}");
    assert!(
        rms_c > 3.0 * rms_gm && rms_l > 3.0 * rms_gm,
        "{rms_gm} {rms_l} {rms_c}"
    );
    // Half the spacing: the same curve, within its σ and within 5 mm.
    let h = knots[1] - knots[0];
    let (ud, sd, rms_d) = fit(CorrectionModel::GaussMarkov, Some(0.5 * h));
    eprintln!("spacing {:.2} s: misfit rms {rms_d:.4} m", 0.5 * h);
    assert!(rms_d < 0.005, "misfit {rms_d} at half the spacing");
    for &t in &knots {
        let (dense, _) = relative(&ud, &sd, t);
        let (est, sigma) = relative(&u, &s, t);
        let d = (dense - est).abs();
        assert!(
            d < sigma && d < 0.005,
            "t {t}: {dense} vs {est} (σ {sigma})"
        );
    }
}
