//! What the adjustment says about itself (ADJUSTMENT.md §6, FORMATS.md "Adjustment result"):
//! parameters with σ, the pairs that cannot be told apart, which parameters the data did not
//! determine and why, residuals before and after, and the adjusted sensor file.

use serde_json::{Map, Value, json};

use super::gauss_helmert::Solution;
use super::tieset::TieSet;
use super::timeline::CorrectionModel;
use super::unknowns::{Unknowns, unit_of};
use crate::sensor::Sensor;
use crate::uncertainty::PARAMETERS as CALIBRATION;

/// |ρ| above which two unknowns are reported as inseparable.
pub const CORRELATION_LIMIT: f64 = 0.9;
/// Posterior σ / prior σ above which an unknown counts as not determined by the data.
pub const UNDETERMINED_RATIO: f64 = 0.9;
/// Slope below which a plane counts as horizontal (deg), and from which as sloped.
const HORIZONTAL_DEG: f64 = 5.0;

/// Counts of plane kinds relative to the flight direction (ADJUSTMENT.md §2, §6).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct Diversity {
    pub horizontal: usize,
    pub slope_along: usize,
    pub slope_across: usize,
    /// Sloped ≥ 10° control planes, and horizontal ones.
    pub control_sloped: usize,
    pub control_horizontal: usize,
    /// Distinct flying heights (rounded to 50 m) among the strips.
    pub flying_heights: usize,
}

/// Plane kinds of the tie set, each plane judged against the flight direction of the strips
/// that see it (their mean heading at its points).
pub fn diversity(set: &TieSet, solution: &Solution) -> Diversity {
    let mut d = Diversity::default();
    let mut heights: Vec<i64> = Vec::new();
    let mut head = vec![(0.0f64, 0.0f64); set.planes.len()];
    let mut strip_h = vec![(0.0f64, 0usize); set.strip_names.len()];
    for p in &set.points {
        let h = &mut head[p.plane as usize];
        // Headings of opposite directions count alike: double the angle.
        h.0 += (2.0 * p.attitude[2]).cos();
        h.1 += (2.0 * p.attitude[2]).sin();
        let x = nalgebra::Vector3::from(p.position);
        let sh = &mut strip_h[p.strip as usize];
        sh.0 += x.norm();
        sh.1 += 1;
    }
    for (j, tp) in set.planes.iter().enumerate() {
        if !solution.plane_active[j] {
            continue;
        }
        let n = solution.planes[j].normal;
        let slope = n.z.abs().clamp(0.0, 1.0).acos().to_degrees();
        if tp.control.is_some() {
            if slope >= 10.0 {
                d.control_sloped += 1;
            } else if slope < HORIZONTAL_DEG {
                d.control_horizontal += 1;
            }
        }
        if slope < HORIZONTAL_DEG {
            d.horizontal += 1;
            continue;
        }
        let heading = 0.5 * head[j].1.atan2(head[j].0);
        let (e, nn) = (heading.sin(), heading.cos());
        let horiz = (n.x * n.x + n.y * n.y).sqrt();
        let along = ((n.x * e + n.y * nn) / horiz).abs();
        if along >= std::f64::consts::FRAC_1_SQRT_2 {
            d.slope_along += 1;
        } else {
            d.slope_across += 1;
        }
    }
    for (s, c) in &strip_h {
        if *c > 0 {
            let r = (s / *c as f64 / 50.0).round() as i64;
            if !heights.contains(&r) {
                heights.push(r);
            }
        }
    }
    d.flying_heights = heights.len();
    d
}

/// Why the block cannot determine `name` (Friess, 2006; ADJUSTMENT.md §6), given what it has.
pub fn reason(name: &str, d: &Diversity, has_control: bool) -> String {
    match name {
        "scan_angle_offset" | "scan_angle_scale" => format!(
            "needs horizontal planes across the swath; the block has {}",
            d.horizontal
        ),
        "boresight_y" | "boresight_z" => format!(
            "needs planes sloped ≥ 5° with normals along the flight direction; the block has {}",
            d.slope_along
        ),
        "lever_arm_x" | "lever_arm_y" => format!(
            "needs two flying heights or planes sloped > 5° with normals across the flight direction; the block has {} height(s) and {} such planes",
            d.flying_heights, d.slope_across
        ),
        "boresight_x" => "not separable from scan_angle_offset: estimate one, fix the other".into(),
        "lever_arm_z" | "range_offset" => {
            "not separable from strip_down (a height shift of every strip): estimate one, fix the other".into()
        }
        "strip_north" | "strip_east" => {
            if has_control {
                format!(
                    "needs sloped control planes (> 10°) with normals perpendicular to each other; the block has {}",
                    d.control_sloped
                )
            } else {
                format!(
                    "relative to the fixed strip it needs sloped planes (> 10°) facing different directions; the block has {} along and {} across",
                    d.slope_along, d.slope_across
                )
            }
        }
        "strip_down" => format!(
            "needs horizontal planes shared with the fixed strip or horizontal control planes in the swath centre; the block has {} horizontal planes, {} horizontal control planes",
            d.horizontal, d.control_horizontal
        ),
        _ => "the attitude corrections need planes of several orientations".into(),
    }
}

/// One reduced unknown's correlation with another (0 where the covariance keeps none: two
/// strips' corrections, per strip, below [`super::covariance::ACROSS_KEPT`]).
pub fn correlation(s: &Solution, a: usize, b: usize) -> f64 {
    s.cofactor.correlation(a, b).unwrap_or(0.0)
}

/// A label for unknown i: `boresight_y_deg`, `L02.down_m`, or `L02.down_m@123.50` for the
/// knot at GPS time 123.50 s of a time-dependent correction.
fn label(u: &Unknowns, set: &TieSet, i: usize) -> String {
    let k = &u.list[i];
    match k.strip {
        Some(s) if u.timeline.model != CorrectionModel::Constant => format!(
            "{}.{}@{:.2}",
            set.strip_names[s],
            k.key(),
            u.timeline.knots[s][k.knot]
        ),
        Some(s) => format!("{}.{}", set.strip_names[s], k.key()),
        None => k.key(),
    }
}

/// What the tie planes give a knot: the points used by the adjustment, and the tie planes
/// they belong to, in the two intervals next to it (the knot's correction enters their
/// conditions). A knot with none is seen by no tie plane: only its prior holds it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct KnotSupport {
    pub points: usize,
    pub tie_planes: usize,
}

/// Per strip and knot, its [`KnotSupport`].
pub fn knot_support(set: &TieSet, u: &Unknowns, s: &Solution) -> Vec<Vec<KnotSupport>> {
    let mut planes: Vec<Vec<std::collections::BTreeSet<u32>>> = u
        .timeline
        .knots
        .iter()
        .map(|k| vec![Default::default(); k.len()])
        .collect();
    let mut points: Vec<Vec<usize>> = u.timeline.knots.iter().map(|k| vec![0; k.len()]).collect();
    for (p, r) in set.points.iter().zip(&s.points) {
        if r.rejected {
            continue;
        }
        let st = p.strip as usize;
        let (k, alpha) = u.timeline.locate(st, p.time);
        let knots = points[st].len();
        let mut touch = |knot: usize| {
            points[st][knot] += 1;
            planes[st][knot].insert(p.plane);
        };
        if alpha < 1.0 {
            touch(k);
        }
        if alpha > 0.0 && k + 1 < knots {
            touch(k + 1);
        }
    }
    points
        .iter()
        .zip(&planes)
        .map(|(p, t)| {
            p.iter()
                .zip(t)
                .map(|(&points, t)| KnotSupport {
                    points,
                    tie_planes: t.len(),
                })
                .collect()
        })
        .collect()
}

/// The time series of a strip's corrections (FORMATS.md `knots`) and its time-mean
/// correction per component, with σ, from the knots' covariance.
fn strip_series(
    u: &Unknowns,
    s: &Solution,
    strip: usize,
    support: &[KnotSupport],
) -> Map<String, Value> {
    let w = u.timeline.mean_weights(strip);
    let mut out = Map::new();
    let mut series = Map::new();
    series.insert("time".into(), json!(u.timeline.knots[strip]));
    let seen: Vec<bool> = support.iter().map(|k| k.points > 0).collect();
    series.insert("seen_by_tie_planes".into(), json!(seen));
    series.insert(
        "tie_planes".into(),
        json!(support.iter().map(|k| k.tie_planes).collect::<Vec<_>>()),
    );
    series.insert(
        "points".into(),
        json!(support.iter().map(|k| k.points).collect::<Vec<_>>()),
    );
    for kind in 0..u.strip_kinds.len() {
        let cols: Vec<usize> = (0..w.len())
            .filter_map(|knot| u.strip_column(strip, knot, kind))
            .collect();
        if cols.is_empty() {
            continue;
        }
        let unit = u.list[cols[0]].unit();
        let key = u.list[cols[0]].key();
        let prior = u.list[cols[0]].prior_sigma;
        let value: f64 = cols.iter().zip(&w).map(|(&c, w)| w * s.x[c]).sum();
        let var: f64 = cols
            .iter()
            .zip(&w)
            .flat_map(|(&a, wa)| {
                cols.iter()
                    .zip(&w)
                    .map(move |(&b, wb)| wa * wb * s.covariance(a, b).unwrap_or(f64::NAN))
            })
            .sum();
        out.insert(
            key.clone(),
            json!({
                "value": unit.report(value),
                "sigma": unit.report(var.max(0.0).sqrt()),
                "prior_sigma": unit.report(prior),
                "mean_of_knots": true,
            }),
        );
        series.insert(
            key,
            json!({
                "value": cols.iter().map(|&c| unit.report(s.x[c])).collect::<Vec<_>>(),
                "sigma": cols.iter().map(|&c| unit.report(s.sigma(c))).collect::<Vec<_>>(),
                "posterior_to_prior": cols.iter().map(|&c| s.sigma(c) / prior).collect::<Vec<_>>(),
            }),
        );
    }
    out.insert("knots".into(), Value::Object(series));
    out
}

/// Residual statistics of a set of distances (m).
fn stats(values: impl Iterator<Item = f64>) -> Value {
    let (mut n, mut s, mut s2, mut mx) = (0usize, 0.0, 0.0, 0.0f64);
    for v in values {
        n += 1;
        s += v;
        s2 += v * v;
        mx = mx.max(v.abs());
    }
    if n == 0 {
        return json!({"points": 0});
    }
    json!({"points": n, "mean_ds_m": s / n as f64, "rms_ds_m": (s2 / n as f64).sqrt(), "max_abs_ds_m": mx})
}

/// Pairs of reduced unknowns with |ρ| above the limit, largest first. The knots of one
/// strip correction are left out: a process's neighbouring knots are meant to correlate.
pub fn correlated_pairs(u: &Unknowns, s: &Solution) -> Vec<(usize, usize, f64)> {
    let mut out: Vec<(usize, usize, f64)> = s
        .cofactor
        .correlated(CORRELATION_LIMIT)
        .into_iter()
        .filter(|&(a, b, _)| {
            let (ka, kb) = (&u.list[a], &u.list[b]);
            !(ka.strip.is_some() && ka.strip == kb.strip && ka.index == kb.index)
        })
        .collect();
    out.sort_by(|x, y| y.2.abs().total_cmp(&x.2.abs()));
    out
}

/// adjustment.json.
pub fn to_json(set: &TieSet, u: &Unknowns, s: &Solution, extra: Map<String, Value>) -> Value {
    let d = diversity(set, s);
    let has_control = set.control_count() > 0;
    let mut params = Map::new();
    let mut strips: Map<String, Value> = Map::new();
    let mut determinability = Vec::new();
    let pairs = correlated_pairs(u, s);
    let timed = u.timeline.model != CorrectionModel::Constant;
    // What each knot sees: only time-dependent corrections have knots to speak of.
    let support = if timed {
        knot_support(set, u, s)
    } else {
        Vec::new()
    };
    if timed {
        for (st, name) in set.strip_names.iter().enumerate() {
            if u.strip_base[st].is_some() {
                strips.insert(
                    name.clone(),
                    Value::Object(strip_series(u, s, st, &support[st])),
                );
            }
        }
    }
    for (i, k) in u.list.iter().enumerate() {
        let unit = k.unit();
        let sigma = s.sigma(i);
        let ratio = sigma / k.prior_sigma;
        let entry = json!({
            "value": unit.report(s.x[i]),
            "sigma": unit.report(sigma),
            "prior_sigma": unit.report(k.prior_sigma),
        });
        match k.strip {
            None => {
                params.insert(k.key(), entry);
            }
            Some(_) if timed => {}
            Some(st) => {
                strips
                    .entry(set.strip_names[st].clone())
                    .or_insert_with(|| json!({}))
                    .as_object_mut()
                    .expect("object")
                    .insert(k.key(), entry);
            }
        }
        let partner = pairs
            .iter()
            .find(|p| p.0 == i || p.1 == i)
            .map(|p| if p.0 == i { p.1 } else { p.0 });
        let determined = ratio <= UNDETERMINED_RATIO && partner.is_none();
        let why = match partner {
            Some(o) => format!(
                "inseparable from {} (ρ = {:.3}): estimate one, fix the other",
                label(u, set, o),
                correlation(s, i, o)
            ),
            None if !determined
                && k.strip
                    .is_some_and(|st| support.get(st).is_some_and(|k2| k2[k.knot].points == 0)) =>
            {
                format!(
                    "no tie plane within reach in time: σ falls back to {:.0} % of the prior",
                    100.0 * ratio
                )
            }
            None if !determined => format!(
                "not determined by the data (posterior σ ≈ prior σ): {}",
                reason(k.name, &d, has_control)
            ),
            None => "determined".to_string(),
        };
        determinability.push(json!({
            "parameter": label(u, set, i),
            "posterior_to_prior": ratio,
            "determined": determined,
            "reason": why,
        }));
    }
    let correlations: Vec<Value> = pairs
        .iter()
        .map(|&(a, b, r)| json!({"a": label(u, set, a), "b": label(u, set, b), "rho": r}))
        .collect();
    // Tie-plane residuals: the control patches (one strip each) tie no strips together.
    let active =
        |i: usize| !s.points[i].rejected && !set.planes[set.points[i].plane as usize].control_patch;
    let per_strip: Map<String, Value> = set
        .strip_names
        .iter()
        .enumerate()
        .map(|(k, name)| {
            let idx = || {
                (0..set.points.len())
                    .filter(move |&i| set.points[i].strip as usize == k && active(i))
            };
            (
                name.clone(),
                json!({
                    "before": stats(idx().map(|i| f64::from(s.points[i].before))),
                    "after": stats(idx().map(|i| f64::from(s.points[i].after))),
                }),
            )
        })
        .collect();
    let all = || (0..set.points.len()).filter(|&i| active(i));
    let mut doc = json!({
        "converged": s.converged,
        "iterations": s.iterations,
        "sigma0": s.sigma0,
        "redundancy": s.redundancy,
        "trajectory_correlation_s": s.trajectory_correlation_s,
        "strip_corrections": u.timeline.model.name(),
        "fixed_strip_mean": u.fixed_mean.map(|st| set.strip_names[st].clone()),
        "covariance_scale": s.covariance_scale,
        "covariance_kept": if s.cofactor.is_blocks() { "per strip" } else { "whole" },
        "covariance_trajectory_error": (s.trajectory_correlation_s > 0.0).then(|| {
            if super::correlated::knot_residual(u) { "knot-residual" } else { "process" }
        }),
        "points_used": s.points_used,
        "points_rejected": s.points_rejected,
        "planes_used": s.planes_used,
        "planes_rejected": s.planes_rejected,
        "control_planes": set.control_count(),
        "control_patches": set.control_patch_count(),
        "control_planes_used": s.controls_used,
        "control_planes_rejected": s.controls_rejected,
        "parameters": params,
        "strips": strips,
        "correlations": correlations,
        "determinability": determinability,
        "diversity": d,
        "verification": {
            "before": stats(all().map(|i| f64::from(s.points[i].before))),
            "after": stats(all().map(|i| f64::from(s.points[i].after))),
            "strips": per_strip,
        },
        "sigma0_history": s.history,
        "seconds_per_iteration": s.seconds_per_iteration,
        "seconds_covariance": s.seconds_covariance,
    });
    let obj = doc.as_object_mut().expect("object");
    for (k, v) in extra {
        obj.insert(k, v);
    }
    doc
}

/// The sensor file with the estimated corrections added and, for estimated parameters, the
/// posterior σ as their stochastic values.
pub fn adjusted_sensor(base: &Sensor, u: &Unknowns, s: &Solution) -> Sensor {
    let mut out = super::model::corrected_sensor(base, &s.calibration);
    for (i, k) in u.list.iter().enumerate() {
        if k.strip.is_some() {
            continue;
        }
        let sigma = s.sigma(i);
        let st = &mut out.stochastic;
        match k.index {
            0 => st.range_offset = sigma,
            1 => st.scan_angle_offset = sigma,
            2 => st.scan_angle_scale = sigma,
            3..=5 => st.boresight[k.index - 3] = sigma,
            _ => st.lever_arm[k.index - 6] = sigma,
        }
    }
    out
}

/// The 15 × 15 covariance of (calibration, strip corrections at knot `knot`) for strip
/// `strip`: the adjustment's for estimated unknowns, the sensor file's σ for the calibration
/// it held fixed, zero for strip corrections not estimated.
pub fn strip_covariance_at(
    base: &Sensor,
    u: &Unknowns,
    s: &Solution,
    strip: usize,
    knot: usize,
) -> crate::Result<nalgebra::SMatrix<f64, 15, 15>> {
    let mut c = nalgebra::SMatrix::<f64, 15, 15>::zeros();
    fill_covariance(base, u, s, strip, &[knot], |a, b, v| c[(a, b)] = v)?;
    Ok(c)
}

/// Per knot interval of strip `strip`, the 21 × 21 covariance of (calibration, the
/// corrections at the interval's left knot, at its right knot), filled as
/// [`strip_covariance_at`]; None for a strip of one knot.
pub fn strip_knot_covariance(
    base: &Sensor,
    u: &Unknowns,
    s: &Solution,
    strip: usize,
) -> crate::Result<Option<crate::uncertainty::propagate::KnotCovariance>> {
    let knots = &u.timeline.knots[strip];
    if knots.len() < 2 {
        return Ok(None);
    }
    let intervals = (0..knots.len() - 1)
        .map(|k| {
            let mut c = nalgebra::SMatrix::<f64, 21, 21>::zeros();
            fill_covariance(base, u, s, strip, &[k, k + 1], |a, b, v| c[(a, b)] = v)?;
            Ok(c)
        })
        .collect::<crate::Result<_>>()?;
    crate::uncertainty::propagate::KnotCovariance::new(knots.clone(), intervals).map(Some)
}

/// Calls `set(a, b, value)` for the covariance of the calibration (indices 0–8) and strip
/// `strip`'s corrections at `knots` (the i-th knot's six at 9 + 6i …): the adjustment's for
/// estimated unknowns, the sensor file's σ² on the diagonal for calibration it held fixed.
/// An entry the covariance does not keep (or not finite) is an internal error, never a σ.
fn fill_covariance(
    base: &Sensor,
    u: &Unknowns,
    s: &Solution,
    strip: usize,
    knots: &[usize],
    mut set: impl FnMut(usize, usize, f64),
) -> crate::Result<()> {
    let st = &base.stochastic;
    let prior = [
        st.range_offset,
        st.scan_angle_offset,
        st.scan_angle_scale,
        st.boresight[0],
        st.boresight[1],
        st.boresight[2],
        st.lever_arm[0],
        st.lever_arm[1],
        st.lever_arm[2],
    ];
    let mut slot: Vec<(usize, usize)> = Vec::new(); // (reduced index, block index)
    for (i, k) in u.list.iter().enumerate() {
        match k.strip {
            None => slot.push((i, k.index)),
            Some(t) if t == strip => {
                for (n, &knot) in knots.iter().enumerate() {
                    if k.knot == knot {
                        slot.push((i, 9 + 6 * n + k.index));
                    }
                }
            }
            _ => {}
        }
    }
    for (p, sigma) in prior.iter().enumerate() {
        if !u.calibration.contains(&p) {
            set(p, p, sigma * sigma);
        }
    }
    for &(a, ia) in &slot {
        for &(b, ib) in &slot {
            // The calibration and one strip's corrections: kept in either form.
            let c = s.covariance(a, b).filter(|c| c.is_finite()).ok_or_else(|| {
                crate::Error::Internal(format!(
                    "the covariance of unknowns {a} and {b} (strip {strip}) is not kept or not finite"
                ))
            })?;
            set(ia, ib, c);
        }
    }
    Ok(())
}

/// A one-screen summary for the terminal.
pub fn summary(set: &TieSet, u: &Unknowns, s: &Solution) -> String {
    let mut t = format!(
        "{} after {} iterations: σ̂0 = {:.3}, redundancy {:.0}; {} points used, {} rejected; {} planes used, {} dropped; {} control planes used, {} left out; {:.2} s per iteration, covariance {:.2} s\n",
        if s.converged {
            "converged"
        } else {
            "NOT converged"
        },
        s.iterations,
        s.sigma0,
        s.redundancy,
        s.points_used,
        s.points_rejected,
        s.planes_used,
        s.planes_rejected,
        s.controls_used,
        s.controls_rejected,
        s.seconds_per_iteration,
        s.seconds_covariance
    );
    t.push_str(&if s.trajectory_correlation_s > 0.0 {
        format!(
            "σ include trajectory errors shared in time (Gauss-Markov, τ = {} s), scaled by {:.3}\n",
            s.trajectory_correlation_s, s.covariance_scale
        )
    } else {
        format!(
            "σ from the point-wise model (trajectory errors independent per point), scaled by σ̂0² = {:.3}\n",
            s.covariance_scale
        )
    });
    t.push_str(&format!(
        "{:<28} {:>14} {:>12} {:>10}\n",
        "parameter", "value", "σ", "σ/prior"
    ));
    for (i, k) in u.list.iter().enumerate() {
        let unit = k.unit();
        t.push_str(&format!(
            "{:<28} {:>14.6} {:>12.6} {:>10.3}\n",
            label(u, set, i),
            unit.report(s.x[i]),
            unit.report(s.sigma(i)),
            s.sigma(i) / k.prior_sigma
        ));
    }
    if u.timeline.model != CorrectionModel::Constant {
        t.push_str(&knot_yield(set, u, s));
    }
    for (a, b, r) in correlated_pairs(u, s) {
        t.push_str(&format!(
            "warning: {} and {} are inseparable (ρ = {r:.3}): estimate one, fix the other\n",
            label(u, set, a),
            label(u, set, b)
        ));
    }
    let rms = |f: &dyn Fn(usize) -> f32| {
        let v: Vec<f64> = (0..set.points.len())
            .filter(|&i| !s.points[i].rejected)
            .map(|i| f64::from(f(i)))
            .collect();
        (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt()
    };
    t.push_str(&format!(
        "tie-plane residual RMS: before {:.4} m, after {:.4} m\n",
        rms(&|i| s.points[i].before),
        rms(&|i| s.points[i].after)
    ));
    t
}

/// Per strip, what its knots see ([`knot_support`]): the plane yield along time, with a
/// warning for knots no tie plane reaches (only their prior holds them).
fn knot_yield(set: &TieSet, u: &Unknowns, s: &Solution) -> String {
    let mut t = String::from("tie planes per knot (the two intervals next to it):\n");
    for (name, k) in set.strip_names.iter().zip(knot_support(set, u, s)) {
        let planes: Vec<String> = k.iter().map(|k| k.tie_planes.to_string()).collect();
        t.push_str(&format!("  {name:<12} {}\n", planes.join(" ")));
        let unseen = k.iter().filter(|k| k.points == 0).count();
        if unseen > 0 {
            t.push_str(&format!(
                "warning: {name}: {unseen} of {} knots see no tie plane: only their prior holds them\n",
                k.len()
            ));
        }
    }
    t
}

/// The names a sensor parameter has in adjustment.json, for every calibration parameter.
pub fn calibration_keys() -> Vec<String> {
    CALIBRATION
        .iter()
        .map(|n| format!("{n}{}", unit_of(n).suffix()))
        .collect()
}
