//! The block report: one self-contained HTML page (inline CSS, every PNG embedded as base64,
//! no script, no external resource) gathering the project's inputs, the sensor values with σ,
//! the planes summary, the adjustment's parameters, correlations and determinability, the
//! verification tables and the pictures this project's runs made.
//!
//! It reads what the other verbs wrote (`planes.json`, `adjustment.json`, `verification.json`,
//! `pictures.json`) and tolerates any of them missing with a "not run" note, so it can be
//! written at any point of the chain. Pictures are shown only where a run's JSON lists them
//! and their bytes still match the list ([`super::pictures`]): a PNG left from an earlier run
//! is never shown as this one's.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use base64::Engine as _;
use serde_json::Value;

use crate::Result;
use crate::io::atomic::write_atomic;
use crate::io::las::read_info;
use crate::project::Project;
use crate::report::pictures::{self, Found};
use crate::sensor::Sensor;
use crate::verify::strip_file;

/// Writes `<out_dir>/report.html` from the results in `out_dir` (normally
/// `project.output_dir`) and returns its path.
pub fn write_report(project: &Project, out_dir: &Path) -> Result<PathBuf> {
    let html = render_report(project, out_dir)?;
    crate::io::journal::create_dir_all(out_dir)?;
    let path = out_dir.join("report.html");
    write_atomic(&path, html.as_bytes())?;
    Ok(path)
}

/// Escapes text for HTML.
pub fn esc(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            _ => o.push(c),
        }
    }
    o
}

const CSS: &str = "body{overflow-wrap:break-word;font-family:'DejaVu Sans',Arial,Helvetica,sans-serif;margin:24px auto;max-width:1240px;padding:0 16px;color:#1a1a1a;line-height:1.4}\
h1{font-size:26px;border-bottom:3px solid #2166ac;padding-bottom:6px}h2{font-size:21px;margin-top:36px;border-bottom:1px solid #bbb}\
h3{font-size:17px;margin-top:22px}table{border-collapse:collapse;margin:8px 0 16px 0;font-size:14px}.wide{max-width:100%;overflow-x:auto}\
th,td{border:1px solid #c8c8c8;padding:3px 8px;text-align:right;vertical-align:top}th{background:#eef2f7}\
td.l,th.l{text-align:left}td.l{overflow-wrap:anywhere}.note{color:#555;font-style:italic}.warn{color:#9a3b00}\
figure{margin:18px 0;border:1px solid #ddd;padding:8px;background:#fafafa}figure img{max-width:100%;height:auto;display:block}\
figcaption{font-size:14px;color:#333;margin-top:4px}code{background:#f2f2f2;padding:0 3px}nav a{margin-right:14px}";

fn read_json(path: &Path) -> Option<std::result::Result<Value, String>> {
    if !path.is_file() {
        return None;
    }
    Some(
        crate::io::input::read_text(path, crate::io::input::JSON_CAP)
            .map_err(|e| e.to_string())
            .and_then(|t| serde_json::from_str(&t).map_err(|e| e.to_string())),
    )
}

/// A number for a table: `scale` applied, `digits` after the point; "–" for null.
fn num(v: &Value, scale: f64, digits: usize) -> String {
    match v.as_f64() {
        Some(x) if x.is_finite() => format!("{:.*}", digits, x * scale),
        _ => "–".into(),
    }
}

/// A JSON value as short text (numbers with sensible precision).
fn text(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        Value::Number(n) => {
            let x = n.as_f64().unwrap_or(f64::NAN);
            if n.is_i64() || n.is_u64() {
                n.to_string()
            } else if x != 0.0 && (x.abs() < 1e-3 || x.abs() >= 1e6) {
                format!("{x:.4e}")
            } else {
                format!("{x:.6}")
            }
        }
        Value::Null => "–".into(),
        Value::Array(a) => a.iter().map(text).collect::<Vec<_>>().join(", "),
        Value::Object(o) => o
            .iter()
            .map(|(k, v)| format!("{k}: {}", text(v)))
            .collect::<Vec<_>>()
            .join("; "),
        Value::Bool(b) => b.to_string(),
    }
}

fn table(h: &mut String, head: &[&str], rows: &[Vec<String>], left_cols: usize) {
    h.push_str("<div class=wide><table><tr>");
    for (i, c) in head.iter().enumerate() {
        let _ = write!(
            h,
            "<th{}>{}</th>",
            if i < left_cols { " class=l" } else { "" },
            esc(c)
        );
    }
    h.push_str("</tr>");
    for r in rows {
        h.push_str("<tr>");
        for (i, c) in r.iter().enumerate() {
            let _ = write!(
                h,
                "<td{}>{}</td>",
                if i < left_cols { " class=l" } else { "" },
                esc(c)
            );
        }
        h.push_str("</tr>");
    }
    h.push_str("</table></div>\n");
}

fn note(h: &mut String, s: &str) {
    let _ = writeln!(h, "<p class=note>{}</p>", esc(s));
}

fn warnings(h: &mut String, list: &[String]) {
    if list.is_empty() {
        return;
    }
    h.push_str("<ul>");
    for w in list {
        let _ = write!(h, "<li class=warn>{}</li>", esc(w));
    }
    h.push_str("</ul>\n");
}

fn strings(v: &Value) -> Vec<String> {
    v.as_array()
        .map(|a| a.iter().map(text).collect())
        .unwrap_or_default()
}

/// The report's HTML, from the results in `out_dir`.
pub fn render_report(project: &Project, out_dir: &Path) -> Result<String> {
    let mut h = String::with_capacity(1 << 20);
    let title = format!("rigor report: {}", project.path.display());
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=en><head><meta charset=utf-8><meta name=viewport content=\"width=device-width\"><title>{}</title><style>{CSS}</style></head><body>\n<h1>{}</h1>\n",
        esc(&title),
        esc(&title)
    );
    h.push_str("<nav><a href=\"#inputs\">Inputs</a><a href=\"#planes\">Planes</a><a href=\"#adjustment\">Adjustment</a><a href=\"#verification\">Verification</a><a href=\"#pictures\">Pictures</a></nav>\n");
    inputs(&mut h, project, out_dir);
    planes(&mut h, out_dir);
    adjustment(&mut h, out_dir);
    verification(&mut h, out_dir);
    pictures(&mut h, project, out_dir)?;
    h.push_str("<p class=note>Written by rigor ");
    h.push_str(env!("CARGO_PKG_VERSION"));
    h.push_str(". Self-contained: the pictures are embedded.</p></body></html>\n");
    Ok(h)
}

fn inputs(h: &mut String, project: &Project, out_dir: &Path) {
    h.push_str("<h2 id=inputs>Inputs</h2>\n");
    table(
        h,
        &["item", "value"],
        &[
            vec!["project".into(), project.path.display().to_string()],
            vec!["CRS".into(), project.crs.to_string()],
            vec!["sensor file".into(), project.sensor.display().to_string()],
            vec!["output folder".into(), out_dir.display().to_string()],
            vec!["estimated".into(), project.adjust.estimate.join(", ")],
            vec![
                "fixed strip".into(),
                project.adjust.fixed_strip.clone().unwrap_or("–".into()),
            ],
            vec![
                "control points".into(),
                project
                    .adjust
                    .control_points
                    .as_ref()
                    .map_or("–".into(), |p| p.display().to_string()),
            ],
            vec![
                "control planes".into(),
                project
                    .adjust
                    .control_planes
                    .as_ref()
                    .map_or("–".into(), |p| p.display().to_string()),
            ],
        ],
        2,
    );
    h.push_str("<h3>Strips</h3>\n");
    let count = |p: Option<PathBuf>| match p {
        Some(p) => match read_info(&p) {
            Ok(i) => format!("{} ({} points)", p.display(), i.points),
            Err(e) => format!("{}: {e}", p.display()),
        },
        None => "–".into(),
    };
    let rows: Vec<Vec<String>> = project
        .strips
        .iter()
        .map(|s| {
            vec![
                s.name.clone(),
                s.trajectory.display().to_string(),
                s.accuracy
                    .as_ref()
                    .map_or("–".into(), |p| p.display().to_string()),
                match s.delivered() {
                    Some(p) => format!("{} (delivered points)", p.display()),
                    None => s.input().display().to_string(),
                },
                count(strip_file(out_dir, &s.name)),
                count(strip_file(&out_dir.join("adjusted"), &s.name)),
            ]
        })
        .collect();
    table(
        h,
        &[
            "strip",
            "trajectory",
            "accuracy",
            "observations",
            "georeferenced (before)",
            "adjusted (after)",
        ],
        &rows,
        6,
    );
    h.push_str("<h3>Sensor</h3>\n");
    match Sensor::load(&project.sensor) {
        Ok(s) => {
            let st = &s.stochastic;
            let d = f64::to_degrees;
            let rows = vec![
                vec![
                    "angle factor k".into(),
                    format!("{}", s.angle_factor),
                    "–".into(),
                ],
                vec![
                    "range offset Δr (m)".into(),
                    format!("{:.5}", s.range_offset),
                    format!("{:.2e}", st.range_offset),
                ],
                vec![
                    "scan angle offset ΔΘ (°, recorded)".into(),
                    format!("{:.6}", d(s.scan_angle_offset)),
                    format!("{:.2e}", d(st.scan_angle_offset)),
                ],
                vec![
                    "scan angle scale Δs".into(),
                    format!("{:.3e}", s.scan_angle_scale),
                    format!("{:.2e}", st.scan_angle_scale),
                ],
                vec![
                    "boresight E_X, E_Y, E_Z (°)".into(),
                    format!(
                        "{:.5}, {:.5}, {:.5}",
                        d(s.boresight[0]),
                        d(s.boresight[1]),
                        d(s.boresight[2])
                    ),
                    format!(
                        "{:.1e}, {:.1e}, {:.1e}",
                        d(st.boresight[0]),
                        d(st.boresight[1]),
                        d(st.boresight[2])
                    ),
                ],
                vec![
                    "lever arm x, y, z (m)".into(),
                    format!(
                        "{:.4}, {:.4}, {:.4}",
                        s.lever_arm[0], s.lever_arm[1], s.lever_arm[2]
                    ),
                    format!(
                        "{:.1e}, {:.1e}, {:.1e}",
                        st.lever_arm[0], st.lever_arm[1], st.lever_arm[2]
                    ),
                ],
                vec![
                    "σ range (m + ppm)".into(),
                    format!("{} m + {} ppm", st.range, st.range_ppm),
                    "".into(),
                ],
                vec![
                    "σ recorded scan angle (°)".into(),
                    format!("{}", d(st.scan_angle)),
                    "".into(),
                ],
                vec![
                    "σ position N, E, D (m, default)".into(),
                    format!("{}, {}, {}", st.position[0], st.position[1], st.position[2]),
                    "".into(),
                ],
                vec![
                    "σ roll, pitch, heading (°, default)".into(),
                    format!(
                        "{:.4}, {:.4}, {:.4}",
                        d(st.attitude[0]),
                        d(st.attitude[1]),
                        d(st.attitude[2])
                    ),
                    "".into(),
                ],
            ];
            table(h, &["parameter", "value", "σ"], &rows, 1);
        }
        Err(e) => note(h, &format!("sensor file not readable: {e}")),
    }
}

fn planes(h: &mut String, out_dir: &Path) {
    h.push_str("<h2 id=planes>Planes</h2>\n");
    let path = out_dir.join("planes.json");
    let v = match read_json(&path) {
        None => return note(h, "not run: no planes.json (`rigor planes`)"),
        Some(Err(e)) => return note(h, &format!("{}: {e}", path.display())),
        Some(Ok(v)) => v,
    };
    let ties = v["tie_planes"].as_array().map_or(0, Vec::len);
    let controls = v["controls"].as_array().map_or(0, Vec::len);
    let linked = v["tie_planes"].as_array().map_or(0, |a| {
        a.iter()
            .filter(|t| !strings(&t["control"]).is_empty())
            .count()
    });
    let patches = v["control_patches"].as_array().map_or(0, Vec::len);
    let _ = writeln!(
        h,
        "<p>{ties} tie planes; {controls} control planes read, {linked} tie planes carry a control plane, {patches} control patches (one strip's plane on a control plane, no other strip there); at most {} points per plane and strip.</p>",
        text(&v["cap"])
    );
    if let Some(strips) = v["strips"].as_array() {
        let rows: Vec<Vec<String>> = strips
            .iter()
            .map(|s| {
                let y = &s["yield"];
                vec![
                    text(&s["name"]),
                    text(&s["patches"]),
                    text(&y["tied_patches"]),
                    text(&y["tie_planes"]),
                    windows_without_tie_planes(y),
                    text(&s["flight_direction"]),
                    text(&s["diversity"]),
                ]
            })
            .collect();
        table(
            h,
            &[
                "strip",
                "patches",
                "tied patches",
                "tie planes",
                "time windows without a tie plane",
                "flight direction",
                "diversity",
            ],
            &rows,
            1,
        );
    }
    let w = strings(&v["warnings"]);
    if !w.is_empty() {
        h.push_str("<h3>Warnings</h3>\n");
        warnings(h, &w);
    }
}

/// planes.json's yield along time for one strip: how many of its windows no tie plane reaches,
/// and the first few of them ("–" when planes.json has no yield).
fn windows_without_tie_planes(y: &Value) -> String {
    let Some(windows) = y["windows"].as_array() else {
        return "–".into();
    };
    let empty: Vec<String> = windows
        .iter()
        .filter(|w| w["tie_planes"].as_u64() == Some(0))
        .map(|w| {
            format!(
                "{:.0}–{:.0}",
                w["start"].as_f64().unwrap_or(f64::NAN),
                w["end"].as_f64().unwrap_or(f64::NAN)
            )
        })
        .collect();
    let shown = empty.iter().take(4).cloned().collect::<Vec<_>>().join(", ");
    format!(
        "{} of {} ({} s){}{}",
        empty.len(),
        windows.len(),
        y["window_s"]
            .as_f64()
            .map_or("–".into(), |w| format!("{w:.0}")),
        if empty.is_empty() { "" } else { ": " },
        if empty.len() > 4 {
            format!("{shown}, …")
        } else {
            shown
        }
    )
}

fn adjustment(h: &mut String, out_dir: &Path) {
    h.push_str("<h2 id=adjustment>Adjustment</h2>\n");
    let path = out_dir.join("adjustment.json");
    let v = match read_json(&path) {
        None => return note(h, "not run: no adjustment.json (`rigor adjust`)"),
        Some(Err(e)) => return note(h, &format!("{}: {e}", path.display())),
        Some(Ok(v)) => v,
    };
    let keys = [
        "converged",
        "iterations",
        "sigma0",
        "trajectory_correlation_s",
        "covariance_scale",
        "points_used",
        "points_rejected",
        "planes_used",
        "planes_rejected",
    ];
    let rows: Vec<Vec<String>> = keys
        .iter()
        .filter(|k| !v[**k].is_null())
        .map(|k| vec![k.to_string(), text(&v[*k])])
        .collect();
    table(h, &["", "value"], &rows, 1);
    if let Some(p) = v["parameters"].as_object() {
        h.push_str("<h3>Parameters (corrections to the sensor file, with σ)</h3>\n");
        let rows: Vec<Vec<String>> = p
            .iter()
            .map(|(k, e)| {
                let (val, sig) = (e["value"].as_f64(), e["sigma"].as_f64());
                vec![
                    k.clone(),
                    text(&e["value"]),
                    text(&e["sigma"]),
                    match (val, sig) {
                        (Some(a), Some(s)) if s > 0.0 => format!("{:.1}", a / s),
                        _ => "–".into(),
                    },
                ]
            })
            .collect();
        table(h, &["parameter", "value", "σ", "value/σ"], &rows, 1);
    }
    if let Some(s) = v["strips"].as_object() {
        h.push_str("<h3>Strip corrections</h3>\n");
        let mut rows = Vec::new();
        for (strip, params) in s {
            if let Some(ps) = params.as_object() {
                for (k, e) in ps.iter().filter(|(k, _)| *k != "knots") {
                    rows.push(vec![
                        strip.clone(),
                        k.clone(),
                        text(&e["value"]),
                        text(&e["sigma"]),
                    ]);
                }
            }
        }
        table(h, &["strip", "parameter", "value", "σ"], &rows, 2);
        let series: Vec<(&String, &Value)> =
            s.iter().filter(|(_, p)| p["knots"].is_object()).collect();
        if !series.is_empty() {
            h.push_str(&format!(
                "<h3>Strip corrections in time ({})</h3>\n<p>Each strip's corrections at its knots, interpolated linearly between them, with ±1σ bands; hollow knots see no tie plane within their interval (their σ fall back towards the prior).</p>\n",
                esc(&text(&v["strip_corrections"]))
            ));
        }
        for (strip, p) in series {
            let k = &p["knots"];
            let times = floats(&k["time"]);
            let seen: Vec<bool> = k["seen_by_tie_planes"]
                .as_array()
                .map(|a| a.iter().map(|b| b.as_bool().unwrap_or(true)).collect())
                .unwrap_or_default();
            h.push_str("<div class=series>");
            for (key, e) in k.as_object().into_iter().flatten() {
                // The components are objects; `time`, `seen_by_tie_planes`, `tie_planes` and
                // `points` are per-knot arrays.
                if !e.is_object() {
                    continue;
                }
                let (values, sigmas) = (floats(&e["value"]), floats(&e["sigma"]));
                h.push_str(&series_svg(
                    &format!("{strip} {key}"),
                    &times,
                    &values,
                    &sigmas,
                    &seen,
                ));
            }
            h.push_str("</div>\n");
        }
    }
    if let Some(c) = v["correlations"].as_array() {
        h.push_str("<h3>Correlations above 0.9</h3>\n");
        if c.is_empty() {
            note(h, "none");
        } else {
            let rows: Vec<Vec<String>> = c
                .iter()
                .map(|e| vec![text(&e["a"]), text(&e["b"]), num(&e["rho"], 1.0, 3)])
                .collect();
            table(h, &["a", "b", "ρ"], &rows, 2);
        }
    }
    if let Some(d) = v["determinability"].as_array() {
        h.push_str("<h3>Determinability</h3>\n");
        let rows: Vec<Vec<String>> = d
            .iter()
            .map(|e| {
                vec![
                    text(&e["parameter"]),
                    text(&e["reason"]),
                    num(&e["posterior_to_prior"], 1.0, 3),
                ]
            })
            .collect();
        table(h, &["parameter", "reason", "σ posterior / prior"], &rows, 2);
    }
}

/// The numbers of a JSON array (non-numbers as NaN).
fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .map(|a| a.iter().map(|x| x.as_f64().unwrap_or(f64::NAN)).collect())
        .unwrap_or_default()
}

/// A small inline SVG of one correction against time: the ±1σ band, the interpolated line,
/// and the knots (hollow where no tie plane sees them).
pub fn series_svg(
    title: &str,
    times: &[f64],
    values: &[f64],
    sigmas: &[f64],
    seen: &[bool],
) -> String {
    let (w, ht, pad) = (360.0, 150.0, 34.0);
    let n = times.len().min(values.len()).min(sigmas.len());
    let finite = |x: &f64| x.is_finite();
    if n == 0 || !times[..n].iter().all(finite) || !values[..n].iter().all(finite) {
        return format!("<p>{}: no knots to draw</p>", esc(title));
    }
    // A σ that is not a number draws no band.
    let sigmas: Vec<f64> = sigmas[..n].iter().map(|s| s.max(0.0)).collect();
    let t0 = times[0];
    let span = (times[n - 1] - t0).max(1e-9);
    let lo = (0..n)
        .map(|i| values[i] - sigmas[i])
        .fold(f64::INFINITY, f64::min);
    let hi = (0..n)
        .map(|i| values[i] + sigmas[i])
        .fold(f64::NEG_INFINITY, f64::max);
    let (lo, hi) = if hi - lo > 1e-12 {
        (lo, hi)
    } else {
        (lo - 1.0, hi + 1.0)
    };
    let x = |t: f64| pad + (t - t0) / span * (w - 1.5 * pad);
    let y = |v: f64| ht - pad + (lo - v) / (hi - lo) * (ht - 1.6 * pad);
    let mut band: Vec<String> = (0..n)
        .map(|i| format!("{:.1},{:.1}", x(times[i]), y(values[i] + sigmas[i])))
        .collect();
    band.extend(
        (0..n)
            .rev()
            .map(|i| format!("{:.1},{:.1}", x(times[i]), y(values[i] - sigmas[i]))),
    );
    let line: Vec<String> = (0..n)
        .map(|i| format!("{:.1},{:.1}", x(times[i]), y(values[i])))
        .collect();
    let mut svg = format!(
        "<svg class=series width={w} height={ht} viewBox=\"0 0 {w} {ht}\" role=img aria-label=\"{t}\"><title>{t}</title>\
<text x={pad} y=14 font-size=12>{t}</text>\
<polygon points=\"{}\" fill=\"#9ecae1\" fill-opacity=0.6 />\
<polyline points=\"{}\" fill=none stroke=\"#08519c\" stroke-width=1.5 />",
        band.join(" "),
        line.join(" "),
        t = esc(title),
    );
    if lo < 0.0 && hi > 0.0 {
        svg.push_str(&format!(
            "<line x1={pad} x2={:.1} y1={:.1} y2={:.1} stroke=\"#888\" stroke-dasharray=3 />",
            w - 0.5 * pad,
            y(0.0),
            y(0.0)
        ));
    }
    for i in 0..n {
        let fill = if seen.get(i).copied().unwrap_or(true) {
            "#08519c"
        } else {
            "white"
        };
        svg.push_str(&format!(
            "<circle cx={:.1} cy={:.1} r=2.5 fill=\"{fill}\" stroke=\"#08519c\" />",
            x(times[i]),
            y(values[i])
        ));
    }
    svg.push_str(&format!(
        "<text x={pad} y={:.1} font-size=10>{:+.4}</text><text x={pad} y={:.1} font-size=10>{:+.4}</text>\
<text x={pad} y={:.1} font-size=10>t − {t0:.2} s: 0</text><text x={:.1} y={:.1} font-size=10 text-anchor=end>{span:.1} s</text></svg>",
        y(hi) - 2.0,
        hi,
        y(lo) + 10.0,
        lo,
        ht - 4.0,
        w - 0.5 * pad,
        ht - 4.0,
    ));
    svg
}

fn stats_cells(v: &Value) -> Vec<String> {
    ["min", "max", "rms"]
        .iter()
        .map(|k| num(&v[*k], 1e3, 1))
        .collect()
}

fn verification(h: &mut String, out_dir: &Path) {
    h.push_str("<h2 id=verification>Verification</h2>\n");
    let path = out_dir.join("verification.json");
    let v = match read_json(&path) {
        None => return note(h, "not run: no verification.json (`rigor verify`)"),
        Some(Err(e)) => return note(h, &format!("{}: {e}", path.display())),
        Some(Ok(v)) => v,
    };
    let Some(sets) = v["sets"].as_object() else {
        return note(h, "verification.json holds no sets");
    };
    if sets.contains_key("after") && !out_dir.join("adjustment.json").is_file() {
        let _ = writeln!(
            h,
            "<p class=warn>The \"after\" set compares strips of {}, but this folder holds no adjustment.json: they come from an earlier adjustment or another tool.</p>",
            esc(&out_dir.join("adjusted").display().to_string())
        );
    }
    // Before, then after, then anything else.
    let mut labels: Vec<&String> = sets.keys().collect();
    labels.sort_by_key(|l| match l.as_str() {
        "before" => 0,
        "after" => 1,
        _ => 2,
    });
    for label in labels {
        let s = &sets[label];
        let _ = writeln!(h, "<h3>{} the adjustment</h3>", esc(label));
        let tp = &s["tie_planes"];
        if tp.is_object() {
            let _ = writeln!(
                h,
                "<p>Tie-plane residuals, mm (min / max / RMS), {} planes:</p>",
                tp["planes"].as_array().map_or(0, Vec::len)
            );
            let mut rows = Vec::new();
            let mut row = |name: &str, r: &Value| {
                let mut cells = vec![name.to_string(), text(&r["points"])];
                for c in ["dx", "dy", "dz", "ds"] {
                    cells.extend(stats_cells(&r[c]));
                }
                rows.push(cells);
            };
            if let Some(st) = tp["strips"].as_object() {
                for (n, r) in st {
                    row(n, r);
                }
            }
            row("block", &tp["block"]);
            table(
                h,
                &[
                    "strip", "points", "dx min", "dx max", "dx RMS", "dy min", "dy max", "dy RMS",
                    "dz min", "dz max", "dz RMS", "ds min", "ds max", "ds RMS",
                ],
                &rows,
                1,
            );
        } else {
            note(h, "tie planes: none (no planes.json)");
        }
        let c = &s["control"];
        if c.is_object() {
            let _ = writeln!(
                h,
                "<p>ΔH = H<sub>laser</sub> − H<sub>control</sub> at the control points of {}, mm (TIN of last returns within {} m):</p>",
                esc(&text(&c["file"])),
                num(&c["radius_m"], 1.0, 1)
            );
            let mut rows = Vec::new();
            let mut row = |name: &str, r: &Value| {
                rows.push(vec![
                    name.to_string(),
                    text(&r["count"]),
                    num(&r["min"], 1e3, 1),
                    num(&r["max"], 1e3, 1),
                    num(&r["mean"], 1e3, 1),
                    num(&r["rms"], 1e3, 1),
                ]);
            };
            if let Some(st) = c["strips"].as_object() {
                for (n, r) in st {
                    row(n, r);
                }
            }
            row("block", &c["block"]);
            table(h, &["strip", "used", "min", "max", "mean", "RMS"], &rows, 1);
            let unused = strings(&c["unused"]);
            if !unused.is_empty() {
                let _ = writeln!(
                    h,
                    "<p class=warn>Not used (no surface around them): {}</p>",
                    esc(&unused.join(", "))
                );
            }
        } else {
            note(h, "control points: none given");
        }
        if let Some(d) = s["strip_differences"].as_array()
            && !d.is_empty()
        {
            h.push_str(
                "<p>Strip differences h<sub>b</sub> − h<sub>a</sub> on smooth surfaces, mm:</p>\n",
            );
            let rows: Vec<Vec<String>> = d
                .iter()
                .map(|e| {
                    vec![
                        format!("{} − {}", text(&e["b"]), text(&e["a"])),
                        text(&e["cells"]),
                        num(&e["mean_m"], 1e3, 1),
                        num(&e["median_m"], 1e3, 1),
                        num(&e["rms_m"], 1e3, 1),
                        num(&e["p05_m"], 1e3, 1),
                        num(&e["p95_m"], 1e3, 1),
                    ]
                })
                .collect();
            table(
                h,
                &["pair", "cells", "mean", "median", "RMS", "5 %", "95 %"],
                &rows,
                1,
            );
        }
    }
    let w = strings(&v["warnings"]);
    if !w.is_empty() {
        h.push_str("<h3>Warnings</h3>\n");
        warnings(h, &w);
    }
}

/// What a picture shows, from its name.
fn caption(name: &str) -> String {
    if let Some(s) = name.strip_suffix("_precision.png") {
        format!("Strip {s}: mean predicted THU and TVU (95 %) per ground cell")
    } else if let Some(rest) = name
        .strip_prefix("diff_")
        .and_then(|r| r.strip_suffix(".png"))
    {
        let parts: Vec<&str> = rest.rsplitn(2, '_').collect();
        match parts.as_slice() {
            [set, pair] => match pair.split_once('_') {
                Some((a, b)) => format!(
                    "Height differences {b} − {a} ({set} the adjustment), smooth surfaces only"
                ),
                None => name.to_string(),
            },
            _ => name.to_string(),
        }
    } else if name == "verify_residuals.png" {
        "Tie-plane residuals ds, before and after".into()
    } else if name == "verify_dh.png" {
        "ΔH at control points, before and after".into()
    } else {
        name.to_string()
    }
}

/// The picture groups, in the report's order: before → after.
const GROUPS: [(&str, &str); 4] = [
    (
        "precision",
        "Predicted precision of the georeferenced strips",
    ),
    ("before", "Before the adjustment"),
    ("after", "After the adjustment"),
    ("before_after", "Before and after the adjustment"),
];

fn same_file(a: &Path, b: &Path) -> bool {
    match (std::fs::canonicalize(a), std::fs::canonicalize(b)) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    }
}

/// The pictures this project's runs listed (verification.json, adjustment.json, the
/// precision maps' pictures.json) whose bytes still match, grouped before → after; a listed
/// picture that is missing or has changed is named instead, and PNGs no run listed are left
/// out with a note.
fn pictures(h: &mut String, project: &Project, out_dir: &Path) -> Result<()> {
    h.push_str("<h2 id=pictures>Pictures</h2>\n");
    let mut shown: Vec<(usize, String, Vec<u8>)> = Vec::new();
    let mut problems: Vec<String> = Vec::new();
    let mut listed = std::collections::HashSet::new();
    let group = |e: &Value| {
        let g = e["group"].as_str().unwrap_or("");
        GROUPS.iter().position(|(k, _)| *k == g).unwrap_or(3)
    };
    for json in ["verification.json", "adjustment.json"] {
        let Some(Ok(v)) = read_json(&out_dir.join(json)) else {
            continue;
        };
        for e in v["pictures"].as_array().into_iter().flatten() {
            let (name, found) = pictures::find(out_dir, e);
            listed.insert(name.clone());
            match found {
                Found::Current(b) => shown.push((group(e), name, b)),
                Found::Missing => problems.push(format!("{name}: listed in {json}, but missing")),
                Found::Changed => problems.push(format!(
                    "{name}: not the picture {json} lists (drawn again or replaced since): not shown"
                )),
            }
        }
    }
    let manifest = out_dir.join(pictures::MANIFEST);
    match pictures::read_manifest(&manifest) {
        Ok(Some(m)) => {
            for e in m["pictures"].as_array().into_iter().flatten() {
                let (name, found) = pictures::find(out_dir, e);
                listed.insert(name.clone());
                let from = out_dir.join(e["from"].as_str().unwrap_or_default());
                let ours = project
                    .strips
                    .iter()
                    .filter_map(|s| strip_file(out_dir, &s.name))
                    .any(|p| same_file(&p, &from));
                match found {
                    _ if !ours => problems.push(format!(
                        "{name}: drawn from {}, none of this project's georeferenced strips: not shown",
                        from.display()
                    )),
                    Found::Current(_) if !pictures::source_unchanged(e, &from) => {
                        problems.push(format!(
                            "{name}: {} was written again after this map was drawn from it: not shown (draw it again: rigor georef --precision-map)",
                            from.display()
                        ))
                    }
                    Found::Current(b) => shown.push((group(e), name, b)),
                    Found::Missing => problems.push(format!(
                        "{name}: listed in {}, but missing",
                        manifest.display()
                    )),
                    Found::Changed => problems.push(format!(
                        "{name}: not the picture {} lists (drawn again or replaced since): not shown",
                        manifest.display()
                    )),
                }
            }
        }
        Ok(None) => {}
        Err(e) => problems.push(e.to_string()),
    }
    shown.sort_by(|a, b| (a.0, &a.1).cmp(&(b.0, &b.1)));
    if shown.is_empty() {
        note(h, "no pictures listed by this project's runs");
    }
    let mut current = None;
    for (g, name, bytes) in &shown {
        if current != Some(*g) {
            let _ = writeln!(h, "<h3>{}</h3>", esc(GROUPS[*g].1));
            current = Some(*g);
        }
        let _ = writeln!(
            h,
            "<figure><img alt=\"{}\" src=\"data:image/png;base64,{}\"><figcaption>{} <code>{}</code></figcaption></figure>",
            esc(name),
            base64::engine::general_purpose::STANDARD.encode(bytes),
            esc(&caption(name)),
            esc(name)
        );
    }
    if !problems.is_empty() {
        h.push_str("<h3>Listed but not shown</h3>\n");
        warnings(h, &problems);
    }
    let mut unlisted: Vec<String> = Vec::new();
    for dir in [out_dir.to_path_buf(), out_dir.join("adjusted")] {
        let Ok(rd) = std::fs::read_dir(&dir) else {
            continue;
        };
        for e in rd.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            let top = dir == out_dir;
            if name.ends_with(".png") && !name.starts_with('.') && !(top && listed.contains(&name))
            {
                unlisted.push(if top {
                    name
                } else {
                    format!("adjusted/{name}")
                });
            }
        }
    }
    if !unlisted.is_empty() {
        unlisted.sort();
        let more = unlisted.len().saturating_sub(20);
        unlisted.truncate(20);
        note(
            h,
            &format!(
                "Left out, listed by no run of this project (earlier runs, other tools): {}{}",
                unlisted.join(", "),
                if more > 0 {
                    format!(" and {more} more")
                } else {
                    String::new()
                }
            ),
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Three knots, the middle one unseen: a band of 6 vertices, a 3-point line, one hollow
    /// knot, the axis at zero, and the extremes value ± σ as labels.
    #[test]
    fn series_svg_draws_band_line_and_unseen_knots() {
        let svg = series_svg(
            "L02 down_m",
            &[100.0, 105.0, 110.0],
            &[0.01, -0.02, 0.03],
            &[0.005, 0.02, 0.005],
            &[true, false, true],
        );
        let polygon = svg.split("<polygon points=\"").nth(1).unwrap();
        let band = polygon.split('"').next().unwrap();
        assert_eq!(band.split(' ').count(), 6, "{svg}");
        assert_eq!(svg.matches("<circle").count(), 3);
        assert_eq!(svg.matches("fill=\"white\"").count(), 1);
        assert!(svg.contains("stroke-dasharray"), "zero line");
        assert!(svg.contains("+0.0350") && svg.contains("-0.0400"), "{svg}");
        assert!(svg.contains("10.0 s"));
        assert!(series_svg("x", &[], &[], &[], &[]).contains("no knots"));
        let no_sigma = series_svg("x", &[0.0, 1.0], &[0.1, 0.2], &[f64::NAN, 0.01], &[]);
        assert!(!no_sigma.contains("NaN"), "{no_sigma}");
    }

    /// A gauss-markov adjustment.json: the strips table without the knots, one plot per strip
    /// component (none for the per-knot arrays), and the unseen knot hollow.
    #[test]
    fn time_dependent_corrections_are_plotted_per_strip() {
        let d = tempfile::tempdir().unwrap();
        let doc = serde_json::json!({
            "strip_corrections": "gauss-markov",
            "strips": {"L02": {
                "down_m": {"value": 0.01, "sigma": 0.002, "prior_sigma": 0.05, "mean_of_knots": true},
                "knots": {
                    "time": [10.0, 13.0, 16.0],
                    "seen_by_tie_planes": [true, false, true],
                    "tie_planes": [3, 0, 2],
                    "points": [400, 0, 250],
                    "down_m": {"value": [0.01, 0.02, 0.0], "sigma": [0.002, 0.04, 0.003], "posterior_to_prior": [0.04, 0.8, 0.06]}
                }
            }}
        });
        std::fs::write(d.path().join("adjustment.json"), doc.to_string()).unwrap();
        let mut h = String::new();
        adjustment(&mut h, d.path());
        assert!(
            h.contains("Strip corrections in time (gauss-markov)"),
            "{h}"
        );
        assert_eq!(h.matches("<svg class=series").count(), 1, "{h}");
        assert!(
            h.contains("L02 down_m") && !h.contains("no knots to draw"),
            "{h}"
        );
        assert_eq!(h.matches("fill=\"white\"").count(), 1);
        assert!(
            !h.contains(">knots<"),
            "the strips table leaves the knots out: {h}"
        );
    }

    #[test]
    fn escapes_and_captions() {
        assert_eq!(esc("<a & \"b\">"), "&lt;a &amp; &quot;b&quot;&gt;");
        assert!(caption("diff_L01_L02_after.png").contains("L02 − L01 (after"));
        assert!(caption("L03_precision.png").contains("Strip L03"));
    }
}
