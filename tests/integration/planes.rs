//! Plane extraction and correspondence scored against the simulator's truth: the true returns
//! carry the scene plane they hit, and planes.json holds each plane's true normal and offset.

use std::collections::HashMap;
use std::path::Path;

use rigor::georef::{GeorefJob, run as georef_run};
use rigor::io::las::read_points;
use rigor::planes::{
    ExtractConfig, MatchConfig, StripInfo, StripPoints, extract_block, match_block, origin_of,
    read_control_planes, read_strip,
};
use rigor::simulate::{SimConfig, Simulation, write_block};

/// A true plane from planes.json, in the output CRS.
struct Truth {
    kind: String,
    slope_deg: f64,
    normal: [f64; 3],
    d: f64,
}

/// What scoring a block found; every angle in degrees, distance in metres.
#[derive(Debug)]
struct Score {
    eligible: usize,
    found: usize,
    mixed: Vec<String>,
    vegetation: usize,
    /// Per matched patch: normal angle to truth and centroid distance from the true plane.
    angle_deg: Vec<f64>,
    offset_m: Vec<f64>,
    unlinked_pairs: Vec<(String, String)>,
}

/// Simulates the block of `cfg` under `p` and georeferences its strips (with σ) to
/// `p/out/<strip>.las`. Development aid: RIGOR_PLANES_CACHE=DIR keeps the simulated and
/// georeferenced block there (one folder per configuration) and reuses it, so tuning the
/// extraction skips the georef; the folder used is returned with the strips' files.
fn simulate_and_georef(
    cfg: SimConfig,
    dir: &Path,
) -> (std::path::PathBuf, Vec<(String, std::path::PathBuf)>) {
    let cache = std::env::var("RIGOR_PLANES_CACHE").ok().map(|c| {
        let key = format!("{:016x}", {
            use std::hash::{Hash, Hasher};
            let mut h = std::collections::hash_map::DefaultHasher::new();
            cfg.to_toml().hash(&mut h);
            h.finish()
        });
        Path::new(&c).join(key)
    });
    let p = cache.clone().unwrap_or(dir.to_path_buf());
    let cached = p.join("done").is_file();
    let sim = Simulation::new(cfg).unwrap();
    let out = p.join("out");
    let mut files = Vec::new();
    if cached {
        for plan in &sim.strips {
            files.push((plan.name.clone(), out.join(format!("{}.las", plan.name))));
        }
    } else {
        let summary = write_block(&sim, &p, &|_, _, _| {}).unwrap();
        std::fs::create_dir_all(&out).unwrap();
        for (i, s) in summary.strips.iter().enumerate() {
            let job = GeorefJob {
                trajectory: Some(s.trajectory.clone()),
                accuracy: Some(s.accuracy.clone()),
                sensor: Some(p.join("sensor.toml")),
                strip_id: (i + 1) as u16,
                ..GeorefJob::new(
                    s.observations.clone(),
                    summary.crs.clone(),
                    out.join(format!("{}.las", s.name)),
                )
            };
            georef_run(&job, &|_, _| {}).unwrap();
            if cache.is_none() {
                // Scoring needs the points and the truth, not the observations: on the dense
                // blocks they are a quarter of the folder's 2 GB.
                std::fs::remove_file(&s.observations).unwrap();
            }
            files.push((s.name.clone(), job.output));
        }
    }
    if cache.is_some() {
        std::fs::write(p.join("done"), "").unwrap();
    }
    (p, files)
}

/// Per strip, every georeferenced point's true plane (−1 for none), class and true position,
/// from the simulator's truth/<strip>_points.las matched by GPS time and return number.
fn truth_labels(p: &Path, files: &[(String, std::path::PathBuf)]) -> Vec<Vec<(i64, u8, [f64; 3])>> {
    files
        .iter()
        .map(|(name, file)| {
            let (tp, te) = read_points(&p.join(format!("truth/{name}_points.las"))).unwrap();
            let by_pulse: HashMap<(u64, u8), (i64, u8, [f64; 3])> = tp
                .iter()
                .zip(&te)
                .map(|(q, e)| {
                    (
                        (q.gps_time.to_bits(), q.return_number),
                        (e[0] as i64, q.classification, [q.x, q.y, q.z]),
                    )
                })
                .collect();
            let (gp, _) = read_points(file).unwrap();
            gp.iter()
                .map(|q| by_pulse[&(q.gps_time.to_bits(), q.return_number)])
                .collect()
        })
        .collect()
}

fn simulate_georef_and_score(cfg: SimConfig) -> Score {
    let dir = tempfile::tempdir().unwrap();
    let (p, files) = simulate_and_georef(cfg, dir.path());
    let p = p.as_path();
    let origin = origin_of(&files[0].1).unwrap();
    let strips: Vec<StripPoints> = files
        .iter()
        .map(|(n, f)| read_strip(n, f, origin).unwrap())
        .collect();
    assert!(strips.iter().all(|s| s.sigma.is_some()));
    let forced: Option<f64> = std::env::var("RIGOR_PLANES_CELL")
        .ok()
        .map(|c| c.parse().unwrap());
    let cfg0 = ExtractConfig {
        cell_m: forced.unwrap_or(2.5),
        ..Default::default()
    };
    let (patches, used) = extract_block(&strips, &cfg0, forced.is_none()).unwrap();
    println!("cell {:.2} m", used.cell_m);
    let controls = read_control_planes(&p.join("control_planes.csv")).unwrap();
    let infos: Vec<StripInfo> = strips.iter().map(StripInfo::of).collect();
    let block = match_block(&infos, &patches, origin, controls, &MatchConfig::default());
    let truth = read_truth(&p.join("planes.json"));
    let mut score = Score {
        eligible: 0,
        found: 0,
        mixed: Vec::new(),
        vegetation: 0,
        angle_deg: Vec::new(),
        offset_m: Vec::new(),
        unlinked_pairs: Vec::new(),
    };
    // Per strip: the true plane (or -1) and class of every georeferenced point.
    let labels = truth_labels(p, &files);
    let mut seen: Vec<HashMap<i64, usize>> = Vec::new();
    for (s, (name, _)) in files.iter().enumerate() {
        let label = &labels[s];
        let mut count: HashMap<i64, usize> = HashMap::new();
        for l in label {
            *count.entry(l.0).or_default() += 1;
        }
        let eligible: Vec<i64> = count
            .iter()
            .filter(|&(&id, &c)| {
                id >= 0 && c >= 50 && {
                    let k = &truth[id as usize].kind;
                    k == "ground" || k.starts_with("roof")
                }
            })
            .map(|(&id, _)| id)
            .collect();
        let mut found_here = std::collections::HashSet::new();
        for patch in &patches[s] {
            let mut c: HashMap<i64, usize> = HashMap::new();
            let mut veg = 0;
            for &k in &patch.points {
                let (id, class, _) = label[k as usize];
                *c.entry(id).or_default() += 1;
                veg += usize::from((3..=5).contains(&class));
            }
            let n = patch.points.len();
            if veg * 2 > n {
                score.vegetation += 1;
            }
            let mut ids: Vec<(i64, usize)> = c.into_iter().filter(|e| e.0 >= 0).collect();
            ids.sort_by_key(|e| std::cmp::Reverse(e.1));
            // Mixing: the majority plane holds under 80 % of the points on true planes, or points of another
            // true plane truly lie more than 0.1 m (≈ 3 σ of the noise) off the majority's true plane
            // (closer ones, along a ridge or hip line, lie on both planes within the noise).
            if let Some(&(major, mc)) = ids.first() {
                let t = &truth[major as usize];
                let off = patch
                    .points
                    .iter()
                    .filter(|&&k| {
                        let (id, _, w) = label[k as usize];
                        id >= 0
                            && id != major
                            && ((0..3).map(|i| t.normal[i] * w[i]).sum::<f64>() - t.d).abs() > 0.1
                    })
                    .count();
                let labelled: usize = ids.iter().map(|e| e.1).sum();
                // (The first test applies to patches on true planes: a patch of the rolling,
                // unlabelled ground with a few stray points of an embankment's foot is not mixed
                // by it, while the second test still applies.)
                if (labelled >= 20 && labelled * 2 >= n && mc * 5 < labelled * 4) || off * 50 > n {
                    let kinds: Vec<String> = ids
                        .iter()
                        .map(|e| {
                            format!(
                                "{} {:.1}°",
                                truth[e.0 as usize].kind, truth[e.0 as usize].slope_deg
                            )
                        })
                        .collect();
                    score.mixed.push(format!(
                        "{name}: patch of {n} points: {ids:?} ({kinds:?}), {off} off"
                    ));
                }
            }
            let Some(&(id, c)) = ids.first() else {
                continue;
            };
            if c * 2 < n {
                continue;
            }
            found_here.insert(id);
            let t = &truth[id as usize];
            let f = &patch.fit;
            let cos = (0..3).map(|k| f.normal[k] * t.normal[k]).sum::<f64>();
            score.angle_deg.push(cos.abs().min(1.0).acos().to_degrees());
            if cos.abs().min(1.0).acos().to_degrees() > 3.0
                && std::env::var("RIGOR_PLANES_DIAG").is_ok()
            {
                println!(
                    "DIAG {name}: patch of {n} points {ids:?} normal {:?} vs {:?}, rms {}, spread {}",
                    f.normal, t.normal, f.rms, f.spread
                );
            }
            let cw = [0, 1, 2].map(|k| f.centroid[k] + origin[k]);
            score
                .offset_m
                .push(((0..3).map(|k| t.normal[k] * cw[k]).sum::<f64>() - t.d).abs());
        }
        if std::env::var("RIGOR_PLANES_DIAG").is_ok() {
            for id in eligible.iter().filter(|id| !found_here.contains(id)) {
                let mut took: Vec<(usize, usize, usize)> = Vec::new();
                for (pi, patch) in patches[s].iter().enumerate() {
                    let c = patch
                        .points
                        .iter()
                        .filter(|&&k| label[k as usize].0 == *id)
                        .count();
                    if c > 0 {
                        took.push((pi, c, patch.points.len()));
                    }
                }
                let t = &truth[*id as usize];
                let (mut c, mut n) = ([0.0; 3], 0.0);
                for (k, l) in label.iter().enumerate() {
                    if l.0 == *id {
                        for (ci, x) in c.iter_mut().zip(strips[s].xyz[k]) {
                            *ci += x;
                        }
                        n += 1.0;
                    }
                }
                println!(
                    "DIAG {name}: missed plane {id} {} slope {:.1}° with {} points at {:.1?}; patches (idx, its points, size): {took:?}",
                    t.kind,
                    t.slope_deg,
                    count[id],
                    c.map(|v| v / n)
                );
            }
        }
        score.eligible += eligible.len();
        score.found += eligible.iter().filter(|id| found_here.contains(id)).count();
        seen.push(eligible.iter().map(|&id| (id, count[&id])).collect());
    }
    // Strip pairs that both see some eligible plane overlap; each must share a tie plane.
    let linked = block.linked_pairs();
    for a in 0..files.len() {
        for b in a + 1..files.len() {
            let overlap = seen[a].keys().filter(|id| seen[b].contains_key(id)).count();
            if overlap >= 3 && !linked.contains(&(a, b)) {
                score
                    .unlinked_pairs
                    .push((files[a].0.clone(), files[b].0.clone()));
            }
        }
    }
    println!(
        "{} patches, {} tie planes\n{}",
        patches.iter().map(Vec::len).sum::<usize>(),
        block.ties.len(),
        block.report()
    );
    score
}

fn read_truth(path: &Path) -> Vec<Truth> {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    v["planes"]
        .as_array()
        .unwrap()
        .iter()
        .enumerate()
        .map(|(i, p)| {
            assert_eq!(p["id"].as_u64(), Some(i as u64));
            let n = &p["crs"]["normal"];
            Truth {
                kind: p["kind"].as_str().unwrap().to_string(),
                slope_deg: p["slope_deg"].as_f64().unwrap_or(f64::NAN),
                normal: [0, 1, 2].map(|k| n[k].as_f64().unwrap()),
                d: p["crs"]["d"].as_f64().unwrap(),
            }
        })
        .collect()
}

fn percentile(v: &[f64], q: f64) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[((s.len() - 1) as f64 * q).round() as usize]
}

#[test]
fn demo_block_planes_are_found_pure_accurate_and_tied() {
    check(simulate_georef_and_score(
        SimConfig::preset("demo").unwrap(),
    ));
}

/// The dense `block` preset (4 strips and a cross strip over 1400 m × 1400 m, ~8 points/m²,
/// ramps and embankments): about 2.5 minutes on a 2-core machine, most of it simulating and
/// georeferencing 18 M points.
#[test]
fn block_preset_planes_are_found_pure_accurate_and_tied() {
    let _one_at_a_time = dense_block_lock();
    check(simulate_georef_and_score(
        SimConfig::preset("block").unwrap(),
    ));
}

/// Held by each dense-block test while its block is on disk (1.5 GB: truth and georeferenced
/// points with σ), so that two of them never fill a small CI disk together. A test that failed
/// holding it poisons it; the next one goes on.
fn dense_block_lock() -> std::sync::MutexGuard<'static, ()> {
    static DENSE_BLOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    DENSE_BLOCK.lock().unwrap_or_else(|e| e.into_inner())
}

fn check(s: Score) {
    let found = s.found as f64 / s.eligible as f64;
    let (a95, amax) = (
        percentile(&s.angle_deg, 0.95),
        percentile(&s.angle_deg, 1.0),
    );
    let (o95, omax) = (percentile(&s.offset_m, 0.95), percentile(&s.offset_m, 1.0));
    println!(
        "found {}/{} = {:.1} %; normal angle 95 % {a95:.3}° max {amax:.3}°; offset 95 % {o95:.3} m max {omax:.3} m; mixed {}; vegetation {}",
        s.found,
        s.eligible,
        100.0 * found,
        s.mixed.len(),
        s.vegetation
    );
    assert!(s.eligible > 50, "{s:?}");
    assert!(found >= 0.9, "found only {:.1} %", 100.0 * found);
    assert!(s.mixed.is_empty(), "{:#?}", s.mixed);
    assert_eq!(s.vegetation, 0);
    assert!(
        a95 <= 1.0 && amax <= 3.0,
        "normals: 95 % {a95}°, max {amax}°"
    );
    // Offsets are measured from the true plane, so they include each strip's injected
    // systematic errors (boresight, range offset, trajectory offsets; decimetres), which the
    // adjustment is there to remove; the extraction itself is at the cm level (patch RMS).
    assert!(
        o95 <= 0.3 && omax <= 0.45,
        "offsets: 95 % {o95} m, max {omax} m"
    );
    assert!(s.unlinked_pairs.is_empty(), "{:?}", s.unlinked_pairs);
}

#[test]
fn cli_georeferences_missing_strips_writes_tie_planes_and_rejects_bad_projects() {
    use std::process::Command;
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path();
    let sim = super::common::simulate_block(
        p,
        "[site]\nsize_m = [500.0, 500.0]\n[scene]\nbuildings = 20\ntrees = 40\n[flight]\nstrips = 2\nlength_m = 300.0\n[scanner]\npulse_rate_hz = 20000.0\n",
    );
    let tagged = p.join("tagged");
    let o = Command::new(super::common::rigor_bin())
        .args(["planes", "--project"])
        .arg(sim.join("project.toml"))
        .arg("--write-las")
        .arg(&tagged)
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(sim.join("out/L01.laz").is_file() && sim.join("out/L02.laz").is_file());
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(sim.join("out/planes.json")).unwrap())
            .unwrap();
    let ties = doc["tie_planes"].as_array().unwrap();
    assert!(!ties.is_empty(), "{out}");
    // Control patches: one strip each, on a control plane, ids after the tie planes'.
    let patches = doc["control_patches"].as_array().unwrap();
    assert!(!patches.is_empty(), "{out}");
    for (k, t) in patches.iter().enumerate() {
        assert_eq!(t["members"].as_array().unwrap().len(), 1);
        assert!(!t["control"].as_array().unwrap().is_empty());
        assert_eq!(t["id"].as_u64().unwrap() as usize, ties.len() + k);
    }
    for t in ties.iter().chain(patches) {
        let m = t["members"].as_array().unwrap();
        assert!(m.len() >= 2 || !t["control"].as_array().unwrap().is_empty());
        for x in m {
            let k = x["indices"].as_array().unwrap().len();
            assert!(k <= 300 && k == x["points"].as_array().unwrap().len());
        }
    }
    assert!(out.contains("L01–L02"), "{out}");
    check_flight_directions(&sim, &doc);
    check_plane_ids(&sim, &tagged, &doc);
    check_yield_along_time(&sim, &doc, &out);
    // Bad input: exit 2, naming the file and the key.
    let bad = p.join("bad.toml");
    std::fs::write(
        &bad,
        "sensor = \"s.toml\"\ncrs = \"utm\"\nflavour = 1\n[[strip]]\nname = \"L01\"\ntrajectory = \"t\"\nobservations = \"o\"\n",
    )
    .unwrap();
    let o = Command::new(super::common::rigor_bin())
        .args(["planes", "--project"])
        .arg(&bad)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("bad.toml") && err.contains("flavour"), "{err}");
}

/// Each strip's flight direction comes from its trajectory and is the planned course (truth.json,
/// clockwise from true north) in grid axes: minus the meridian convergence, within 0.3° (the
/// simulated flight wobbles; the axis, not the sense, counts).
fn check_flight_directions(sim: &Path, doc: &serde_json::Value) {
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(sim.join("truth.json")).unwrap()).unwrap();
    let rigor::crs::Crs::Utm(zone) = truth_crs(sim) else {
        panic!("the simulation writes UTM");
    };
    let f = &truth["local_frame"];
    let lat = f["origin_latitude_deg"].as_f64().unwrap().to_radians();
    let lon = f["origin_longitude_deg"].as_f64().unwrap().to_radians();
    let gamma = zone.forward(lat, lon).convergence;
    for s in doc["strips"].as_array().unwrap() {
        let name = s["name"].as_str().unwrap();
        assert_eq!(s["flight_direction_from"], "trajectory", "{name}");
        let d = [0, 1].map(|k| s["flight_direction"][k].as_f64().unwrap());
        let course = truth["strips"][name]["course_deg"]
            .as_f64()
            .unwrap()
            .to_radians()
            - gamma;
        let cos = (d[0] * course.sin() + d[1] * course.cos()).abs().min(1.0);
        let err = cos.acos().to_degrees();
        assert!(
            err <= 0.3,
            "{name}: flight direction {d:?} is {err:.3}° off the course"
        );
    }
}

/// planes.json's yield along time, against the tie planes and the strips' GPS times read with
/// the `las` crate: per strip, its tie planes and their sampled points are the tie planes with a
/// member from it; the windows are contiguous, cover the strip's GPS time span and hold every
/// tie plane once; each member's sampled points' mean time lies in (or within 1 s of) a window
/// that counts a tie plane. The diversity report prints a line per strip.
fn check_yield_along_time(sim: &Path, doc: &serde_json::Value, report: &str) {
    assert!(report.contains("yield along time"), "{report}");
    for s in doc["strips"].as_array().unwrap() {
        let name = s["name"].as_str().unwrap();
        let y = &s["yield"];
        let times: Vec<f64> = super::common::las_points(&sim.join(format!("out/{name}.laz")))
            .iter()
            .map(|p| p.gps_time.unwrap())
            .collect();
        let (t0, t1) = times
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), &t| (a.min(t), b.max(t)));
        let members: Vec<&serde_json::Value> = doc["tie_planes"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|t| t["members"].as_array().unwrap())
            .filter(|m| m["strip"] == name)
            .collect();
        let count = |v: &serde_json::Value| v.as_u64().unwrap() as usize;
        assert_eq!(count(&y["tie_planes"]), members.len(), "{name}");
        let sampled: usize = members
            .iter()
            .map(|m| m["indices"].as_array().unwrap().len())
            .sum();
        assert_eq!(count(&y["tie_points"]), sampled, "{name}");
        assert_eq!(count(&y["patches"]), count(&s["patches"]), "{name}");
        assert!(count(&y["tied_patches"]) <= count(&y["patches"]));
        let windows = y["windows"].as_array().unwrap();
        let w = y["window_s"].as_f64().unwrap();
        let at = |k: usize, key: &str| windows[k][key].as_f64().unwrap();
        assert!(at(0, "start") <= t0 && t0 < at(0, "end"), "{name}: {t0}");
        let last = windows.len() - 1;
        assert!(
            at(last, "start") <= t1 && t1 < at(last, "end"),
            "{name}: {t1}"
        );
        for k in 0..windows.len() {
            assert!((at(k, "end") - at(k, "start") - w).abs() < 1e-6);
            if k > 0 {
                assert_eq!(at(k, "start"), at(k - 1, "end"));
            }
        }
        let per_window: usize = windows.iter().map(|x| count(&x["tie_planes"])).sum();
        assert_eq!(per_window, members.len(), "{name}");
        for m in &members {
            let idx = m["indices"].as_array().unwrap();
            let mean = idx
                .iter()
                .map(|i| times[i.as_u64().unwrap() as usize])
                .sum::<f64>()
                / idx.len() as f64;
            let near = windows.iter().any(|x| {
                count(&x["tie_planes"]) > 0
                    && x["start"].as_f64().unwrap() - 1.0 <= mean
                    && mean < x["end"].as_f64().unwrap() + 1.0
            });
            assert!(
                near,
                "{name}: a member at {mean} s in no window with a tie plane"
            );
        }
    }
}

/// `--write-las`: every strip again with `plane_id` (i32): the same points, and per tie plane
/// exactly the member's point count carrying its id, −1 elsewhere; laspy reads it as int32.
fn check_plane_ids(sim: &Path, tagged: &Path, doc: &serde_json::Value) {
    use rigor::io::las::read_info;
    let first = read_info(&sim.join("out/L01.laz")).unwrap();
    for s in doc["strips"].as_array().unwrap() {
        let name = s["name"].as_str().unwrap();
        let (src, _) = read_points(&sim.join(format!("out/{name}.laz"))).unwrap();
        let path = tagged.join(format!("{name}.laz"));
        let info = read_info(&path).unwrap();
        let col = info
            .extra_dims
            .iter()
            .position(|d| d == "plane_id")
            .unwrap();
        assert!(
            info.extra_dims.iter().any(|d| d == "sigma_x"),
            "{:?}",
            info.extra_dims
        );
        assert_eq!(
            (info.crs_wkt.clone(), info.scale),
            (first.crs_wkt.clone(), first.scale)
        );
        let (pts, extras) = read_points(&path).unwrap();
        assert_eq!(pts, src, "{name}: the points must be unchanged");
        let mut count: HashMap<i64, usize> = HashMap::new();
        for e in &extras {
            *count.entry(e[col] as i64).or_default() += 1;
        }
        let mut want: HashMap<i64, usize> = HashMap::new();
        let planes = doc["tie_planes"].as_array().unwrap().iter();
        for t in planes.chain(doc["control_patches"].as_array().unwrap()) {
            for m in t["members"].as_array().unwrap() {
                if m["strip"] == name {
                    want.insert(
                        t["id"].as_i64().unwrap(),
                        m["point_count"].as_u64().unwrap() as usize,
                    );
                }
            }
        }
        let tied: usize = want.values().sum();
        assert!(tied > 0, "{name}: no tie plane");
        want.insert(-1, pts.len() - tied);
        assert_eq!(count, want, "{name}: points per plane_id");
        let crs: rigor::crs::Crs = truth_crs(sim);
        super::common::laspy_check(
            &path,
            pts.len(),
            crs.epsg().unwrap(),
            &["sigma_x", "plane_id:int32"],
        );
    }
}

/// The resolved output CRS of a simulation (truth.json).
fn truth_crs(sim: &Path) -> rigor::crs::Crs {
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(sim.join("truth.json")).unwrap()).unwrap();
    truth["crs"].as_str().unwrap().parse().unwrap()
}

/// The `block` preset on a 1000 m site with 800 m strips: its 80 buildings and 400 trees on half
/// the area, many narrow hip-roof faces (83 % found while patches narrower than 1.2 m were
/// dropped whatever their number of points).
#[test]
fn smaller_dense_block_planes_are_found_pure_accurate_and_tied() {
    let mut c = SimConfig::preset("block").unwrap();
    c.site.size_m = [1000.0, 1000.0];
    c.flight.length_m = 800.0;
    let _one_at_a_time = dense_block_lock();
    check(simulate_georef_and_score(c));
}

/// The sparse block (five strips at 1000 m above ground, 20 kHz: about 1 point/m²),
/// seeds 2 and 3: of the true roof and ramp faces that at least two strips see with at least
/// 100 returns each, ≥ 90 % become tie planes (a tie plane finds the face most of its members'
/// sampled points lie on, with members from ≥ 2 strips), and every member has ≥ 90 % of its
/// sampled points on one true face. Before matching allowed for the strips' horizontal
/// disagreement on sloped faces and judged normals by σ that holds shared trajectory errors,
/// 18 of 23 (78 %) were found here.
#[test]
fn sparse_block_faces_become_pure_tie_planes() {
    let faces = ["roof_flat", "roof_gable", "roof_hip", "ramp"];
    let (mut eligible, mut found, mut members, mut impure) = (0, 0, 0, Vec::new());
    for seed in [2, 3] {
        let cfg = SimConfig::from_toml(&format!(
            "seed = {seed}\n[scene]\nbuildings = 60\ntrees = 150\nramps = 4\nembankments = 2\n[flight]\nstrips = 5\ncross_strips = 0\nsecond_height_strips = 0\nlength_m = 900.0\nheight_agl_m = 1000.0\n[scanner]\npulse_rate_hz = 20000.0\n"
        ))
        .unwrap();
        let dir = tempfile::tempdir().unwrap();
        let (p, files) = simulate_and_georef(cfg, dir.path());
        let truth = read_truth(&p.join("planes.json"));
        let labels = truth_labels(&p, &files);
        let origin = origin_of(&files[0].1).unwrap();
        let strips: Vec<StripPoints> = files
            .iter()
            .map(|(n, f)| read_strip(n, f, origin).unwrap())
            .collect();
        let (patches, _) = extract_block(&strips, &ExtractConfig::default(), true).unwrap();
        let infos: Vec<StripInfo> = strips.iter().map(StripInfo::of).collect();
        let block = match_block(
            &infos,
            &patches,
            origin,
            Vec::new(),
            &MatchConfig::default(),
        );
        // Returns per face and strip.
        let mut seen: HashMap<i64, Vec<usize>> = HashMap::new();
        for (s, label) in labels.iter().enumerate() {
            for l in label.iter().filter(|l| l.0 >= 0) {
                seen.entry(l.0).or_insert_with(|| vec![0; files.len()])[s] += 1;
            }
        }
        let wanted: Vec<i64> = seen
            .iter()
            .filter(|(id, by)| {
                faces.contains(&truth[**id as usize].kind.as_str())
                    && by.iter().filter(|&&n| n >= 100).count() >= 2
            })
            .map(|(id, _)| *id)
            .collect();
        let mut tied = std::collections::HashSet::new();
        for t in &block.ties {
            let mut votes: HashMap<i64, usize> = HashMap::new();
            let mut strips_of = std::collections::HashSet::new();
            for m in &t.members {
                strips_of.insert(m.strip);
                let mut own: HashMap<i64, usize> = HashMap::new();
                for &k in &m.sample {
                    let id = labels[m.strip][k as usize].0;
                    *own.entry(id).or_default() += 1;
                    *votes.entry(id).or_default() += 1;
                }
                let top = own.values().copied().max().unwrap_or(0);
                members += 1;
                if (top as f64) < 0.9 * m.sample.len() as f64 {
                    impure.push(format!("seed {seed} {}: {own:?}", files[m.strip].0));
                }
            }
            let face = votes.into_iter().max_by_key(|e| (e.1, e.0)).unwrap().0;
            if strips_of.len() >= 2 {
                tied.insert(face);
            }
        }
        eligible += wanted.len();
        found += wanted.iter().filter(|id| tied.contains(id)).count();
    }
    println!(
        "sparse blocks: {found} of {eligible} faces tied, {members} members, impure {impure:?}"
    );
    assert!(eligible >= 20, "{eligible} eligible faces");
    assert!(
        found as f64 >= 0.9 * eligible as f64,
        "{found} of {eligible}"
    );
    assert!(impure.is_empty(), "{impure:?}");
}
