//! Writes a simulated block (README "Simulation" lists every file):
//!
//! - per strip: `L01.out` (SBET the user believes), `L01.smrmsg`, `L01.obs` (binary
//!   observations), `L01.csv` (the same as CSV, when asked for);
//! - `sensor.toml` (nominal), `project.toml`, `control_points.csv`, `control_planes.csv`, `control_outlines.csv`,
//!   `planes.json` (every plane of the scene with its outline), `sim.toml` (the configuration);
//! - `truth.json` (every injected value) and `truth/`: `sensor.toml` (true), `L01.out` (true
//!   trajectory), `L01_points.las` (true returns in the output CRS, 0.1 mm scale, with the
//!   plane id) and optionally `L01_points.bin` (exact f64 ECEF);
//! - `lab/range_targets.csv`, `lab/scanner_angles.csv`: lab calibration data of the true
//!   sensor ([`super::lab`]).
//!
//! Pulses are cast and written in chunks, so memory stays bounded; every file appears under
//! its name only when complete.

use std::io::Write;
use std::path::{Path, PathBuf};

use nalgebra::SymmetricEigen;
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use rayon::prelude::*;
use serde_json::json;

use super::scene::{NO_PLANE, ScenePlane};
use super::{Simulation, TruePoint};
use crate::frames::Vec3;
use crate::georef::output::OutputFrame;
use crate::io::atomic::{AtomicFile, write_atomic};
use crate::io::las::{ExtraDim, LasOptions, LasPoint, LasWriter};
use crate::observations::Pulse;
use crate::observations::binary::BinaryWriter;
use crate::trajectory::{sbet, smrmsg};
use crate::{Error, Result};

/// Pulses cast per chunk (a multiple of [`super::BLOCK`]).
pub const CHUNK: u64 = 1 << 18;

/// What was written.
#[derive(Debug, Clone)]
pub struct SimSummary {
    pub dir: PathBuf,
    /// The output CRS of control and planes (the demo georeferences into it).
    pub crs: crate::crs::Crs,
    pub strips: Vec<StripSummary>,
    pub planes: usize,
    pub seconds: f64,
}

#[derive(Debug, Clone)]
pub struct StripSummary {
    pub name: String,
    pub pulses: u64,
    pub returns: u64,
    pub trajectory: PathBuf,
    pub accuracy: PathBuf,
    pub observations: PathBuf,
}

impl SimSummary {
    pub fn pulses(&self) -> u64 {
        self.strips.iter().map(|s| s.pulses).sum()
    }
}

/// Streams observations as CSV (the columns of `observations::csv::write`).
struct CsvObs {
    file: AtomicFile,
}

impl CsvObs {
    fn create(path: &Path) -> Result<CsvObs> {
        let mut file = AtomicFile::create(path)?;
        writeln!(
            file.writer(),
            "time,range,scan_angle,return_number,number_of_returns,intensity"
        )
        .map_err(|e| Error::io(path, e))?;
        Ok(CsvObs { file })
    }

    fn write(&mut self, pulses: &[Pulse]) -> Result<()> {
        let path = self.file.target().to_path_buf();
        let w = self.file.writer();
        for p in pulses {
            writeln!(
                w,
                "{},{},{},{},{},{}",
                p.time,
                p.range,
                p.scan_angle_deg,
                p.return_number,
                p.number_of_returns,
                p.intensity
            )
            .map_err(|e| Error::io(&path, e))?;
        }
        Ok(())
    }
}

/// Magic of the true-points binary: then u64 count, then records of time, x, y, z (f64 ECEF),
/// plane (u32), return number, number of returns, class (u8), one pad byte: 40 bytes, LE.
pub const TRUE_POINTS_MAGIC: &[u8; 8] = b"RIGTRUE1";

/// Bytes of one record of the true-points binary.
const TRUE_POINT_BYTES: usize = 40;

/// Bytes of one true point in truth/<strip>_points.las: point format 6 and the `plane_id`
/// extra dimension (f32).
const TRUE_POINT_LAS_BYTES: usize = 30 + 4;

/// Reads a true-points binary back (tests, tools).
pub fn read_true_points(path: &Path) -> Result<Vec<TruePoint>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    if bytes.len() < 16 || &bytes[..8] != TRUE_POINTS_MAGIC {
        return Err(Error::file(
            path,
            "not a rigor true-points file (bad magic)",
        ));
    }
    let n = u64::from_le_bytes(bytes[8..16].try_into().expect("8 bytes")) as usize;
    if bytes.len() != 16 + TRUE_POINT_BYTES * n {
        return Err(Error::file(
            path,
            format!("size does not match {n} records"),
        ));
    }
    let f = |b: &[u8]| f64::from_le_bytes(b.try_into().expect("8 bytes"));
    Ok(bytes[16..]
        .chunks_exact(TRUE_POINT_BYTES)
        .map(|r| TruePoint {
            time: f(&r[0..8]),
            ecef: [f(&r[8..16]), f(&r[16..24]), f(&r[24..32])],
            plane: u32::from_le_bytes(r[32..36].try_into().expect("4 bytes")),
            return_number: r[36],
            number_of_returns: r[37],
            class: r[38],
            ..Default::default()
        })
        .collect())
}

/// What [`write_block`] writes at the least: an observation record and a true point (LAS, and
/// binary when asked) for every other pulse (a pulse whose beam meets nothing gives no record;
/// in a simulated block nearly all meet the ground).
fn least_bytes(sim: &Simulation) -> u64 {
    let binary = if sim.config.output.true_points_binary {
        TRUE_POINT_BYTES
    } else {
        0
    };
    let per_return = crate::observations::binary::RECORD_SIZE + TRUE_POINT_LAS_BYTES + binary;
    let pulses: u64 = (0..sim.strips.len()).map(|i| sim.pulse_count(i)).sum();
    pulses / 2 * per_return as u64
}

/// Simulates the block into `dir`; `progress(strip name, pulses done, pulses in strip)`.
/// Refused before writing anything when `dir`'s disk cannot hold even half of it.
pub fn write_block(
    sim: &Simulation,
    dir: &Path,
    progress: &(dyn Fn(&str, u64, u64) + Sync),
) -> Result<SimSummary> {
    let start = std::time::Instant::now();
    crate::io::disk::ensure_room(
        dir,
        least_bytes(sim),
        "the simulated block's observations and true points",
    )?;
    let truth_dir = dir.join("truth");
    crate::io::journal::create_dir_all(&truth_dir)?;
    let frame = OutputFrame::new(sim.crs.clone())?;
    let wkt = sim.crs.wkt()?;
    let centre = frame.project(sim.frame.origin.into());
    let mut strips = Vec::new();
    let mut truth_strips = serde_json::Map::new();
    // Where the trajectory error process stood at the end of the strip before.
    let mut carried = None;
    for (i, plan) in sim.strips.iter().enumerate() {
        let truth = sim.strip_truth(i);
        let name = plan.name.clone();
        sbet::write(
            &truth_dir.join(format!("{name}.out")),
            truth.epochs.iter().cloned(),
        )?;
        let previous = carried.filter(|_| sim.config.noise.shared_across_strips);
        let (believed, acc, last) =
            super::flight::believed(&sim.config, i, &truth.epochs, &truth.offsets, previous);
        carried = Some(last);
        let traj_path = dir.join(format!("{name}.out"));
        let acc_path = dir.join(format!("{name}.smrmsg"));
        sbet::write(&traj_path, believed)?;
        smrmsg::write(&acc_path, acc)?;
        let obs_path = dir.join(format!("{name}.obs"));
        let mut obs = BinaryWriter::create(&obs_path)?;
        let mut csv = if sim.config.output.csv {
            Some(CsvObs::create(&dir.join(format!("{name}.csv")))?)
        } else {
            None
        };
        let mut las = LasWriter::create(
            &truth_dir.join(format!("{name}_points.las")),
            LasOptions {
                crs_wkt: wkt.clone(),
                offset: [centre[0].round(), centre[1].round(), centre[2].round()],
                scale: [0.0001; 3],
                extra_dims: vec![ExtraDim::new("plane_id", "scene plane, -1 for none")],
                system_identifier: "rigor simulate (truth)".into(),
                ..Default::default()
            },
        )?;
        let bin_path = truth_dir.join(format!("{name}_points.bin"));
        let mut bin = if sim.config.output.true_points_binary {
            let mut f = AtomicFile::create(&bin_path)?;
            f.writer()
                .write_all(TRUE_POINTS_MAGIC)
                .and_then(|_| f.writer().write_all(&0u64.to_le_bytes()))
                .map_err(|e| Error::io(&bin_path, e))?;
            Some((f, 0u64))
        } else {
            None
        };
        let n = sim.pulse_count(i);
        let mut returns = 0u64;
        let mut first = 0;
        while first < n {
            crate::cancel::check()?;
            let count = CHUNK.min(n - first);
            let (pulses, points) = sim.cast(i, &truth, first, count);
            obs.write(&pulses)?;
            if let Some(c) = csv.as_mut() {
                c.write(&pulses)?;
            }
            // Projection on all cores; the writer then only encodes.
            let las_points: Vec<(LasPoint, f32)> = points
                .par_iter()
                .map(|p| {
                    let xyz = frame.project(p.ecef);
                    let point = LasPoint {
                        x: xyz[0],
                        y: xyz[1],
                        z: xyz[2],
                        gps_time: p.time,
                        intensity: p.intensity,
                        return_number: p.return_number,
                        number_of_returns: p.number_of_returns,
                        scan_angle_deg: crate::io::las::las_scan_angle_deg(p.beam_angle),
                        point_source_id: (i + 1) as u16,
                        classification: p.class,
                    };
                    let plane = if p.plane == NO_PLANE {
                        -1.0
                    } else {
                        p.plane as f32
                    };
                    (point, plane)
                })
                .collect();
            for (point, plane) in &las_points {
                las.write(point, &[*plane])?;
            }
            if let Some((f, count)) = bin.as_mut() {
                let mut buf = Vec::with_capacity(points.len() * TRUE_POINT_BYTES);
                for p in &points {
                    buf.extend_from_slice(&p.time.to_le_bytes());
                    for c in p.ecef {
                        buf.extend_from_slice(&c.to_le_bytes());
                    }
                    buf.extend_from_slice(&p.plane.to_le_bytes());
                    buf.extend_from_slice(&[p.return_number, p.number_of_returns, p.class, 0]);
                }
                f.writer()
                    .write_all(&buf)
                    .map_err(|e| Error::io(&bin_path, e))?;
                *count += points.len() as u64;
            }
            returns += pulses.len() as u64;
            first += count;
            progress(&name, first, n);
        }
        obs.finish()?;
        if let Some(c) = csv {
            c.file.commit()?;
        }
        las.finish()?;
        if let Some((mut f, count)) = bin {
            use std::io::{Seek, SeekFrom};
            let w = f.writer();
            w.seek(SeekFrom::Start(8))
                .and_then(|_| w.write_all(&count.to_le_bytes()))
                .map_err(|e| Error::io(&bin_path, e))?;
            f.commit()?;
        }
        truth_strips.insert(
            name.clone(),
            json!({
                "kind": plan.kind,
                "course_deg": plan.course.to_degrees(),
                "height_agl_m": plan.start[2],
                "first_pulse_time_s": plan.t_start,
                "duration_s": plan.duration,
                "pulses": n,
                "returns": returns,
                "corrections": truth.offsets,
            }),
        );
        strips.push(StripSummary {
            name,
            pulses: n,
            returns,
            trajectory: traj_path,
            accuracy: acc_path,
            observations: obs_path,
        });
    }
    sim.nominal.save(&dir.join("sensor.toml"))?;
    sim.truth.save(&truth_dir.join("sensor.toml"))?;
    // Lab calibration data of the true sensor (`rigor calibrate range|scanner`).
    let lab = super::lab::LabConfig {
        noise: sim.config.noise.enabled,
        ..super::lab::LabConfig::typical(sim.config.seed, sim.config.scanner.fov_deg)
    };
    super::lab::write_lab(&sim.truth, &lab, dir)?;
    write_atomic(&dir.join("sim.toml"), sim.config.to_toml().as_bytes())?;
    write_truth(sim, dir, truth_strips)?;
    write_planes_and_control(sim, &frame, dir)?;
    write_project(sim, dir, &strips)?;
    Ok(SimSummary {
        dir: dir.to_path_buf(),
        crs: sim.crs.clone(),
        strips,
        planes: sim.scene.planes.len(),
        seconds: start.elapsed().as_secs_f64(),
    })
}

fn write_truth(
    sim: &Simulation,
    dir: &Path,
    strips: serde_json::Map<String, serde_json::Value>,
) -> Result<()> {
    let (n, t, e) = (&sim.nominal, &sim.truth, &sim.config.errors);
    let deg3 = |r: [f64; 3]| r.map(f64::to_degrees);
    let doc = json!({
        "about": "what really was: the true sensor and trajectories; corrections are true minus believed (add them to sensor.toml / the SBETs to get the truth)",
        "seed": sim.config.seed,
        "local_frame": {
            "axes": "east, north, up (m)",
            "origin_latitude_deg": sim.frame.lat.to_degrees(),
            "origin_longitude_deg": sim.frame.lon.to_degrees(),
            "origin_height_m": sim.frame.height,
        },
        "crs": sim.crs.to_string(),
        "sensor_nominal": {
            "boresight_deg": deg3(n.boresight), "lever_arm_m": n.lever_arm,
            "range_offset_m": n.range_offset,
            "scan_angle_offset_deg": n.scan_angle_offset.to_degrees(),
            "scan_angle_scale": n.scan_angle_scale, "angle_factor": n.angle_factor,
        },
        "sensor_true": {
            "boresight_deg": deg3(t.boresight), "lever_arm_m": t.lever_arm,
            "range_offset_m": t.range_offset,
            "scan_angle_offset_deg": t.scan_angle_offset.to_degrees(),
            "scan_angle_scale": t.scan_angle_scale, "angle_factor": t.angle_factor,
        },
        "corrections": {
            "boresight_x_deg": e.boresight_deg[0], "boresight_y_deg": e.boresight_deg[1],
            "boresight_z_deg": e.boresight_deg[2],
            "lever_arm_x_m": e.lever_arm_m[0], "lever_arm_y_m": e.lever_arm_m[1],
            "lever_arm_z_m": e.lever_arm_m[2],
            "range_offset_m": e.range_offset_m,
            "scan_angle_offset_deg": e.scan_angle_offset_deg,
            "scan_angle_scale": e.scan_angle_scale,
        },
        "noise": sim.config.noise,
        "scanner": sim.config.scanner,
        "strips": strips,
    });
    write_atomic(
        &dir.join("truth.json"),
        serde_json::to_string_pretty(&doc).expect("json").as_bytes(),
    )
}

/// A scene plane in the output CRS: fitted by least squares to its outline and interior
/// points projected (the projection bends a plane by far under a millimetre over a roof).
fn plane_in_crs(
    sim: &Simulation,
    frame: &OutputFrame,
    p: &ScenePlane,
) -> ([f64; 3], f64, Vec<[f64; 3]>) {
    let to_crs = |v: Vec3| frame.project(sim.frame.to_ecef(&v).into());
    let outline: Vec<Vec3> = p.outline.iter().map(|v| Vec3::from(*v)).collect();
    let c = outline.iter().fold(Vec3::zeros(), |a, v| a + v) / outline.len() as f64;
    let mut samples = vec![Vec3::from(to_crs(c))];
    for v in &outline {
        for w in [1.0, 0.5] {
            samples.push(Vec3::from(to_crs(c + (v - c) * w)));
        }
    }
    let m = samples.iter().fold(Vec3::zeros(), |a, v| a + v) / samples.len() as f64;
    let mut s = nalgebra::Matrix3::zeros();
    for v in &samples {
        let d = v - m;
        s += d * d.transpose();
    }
    let eig = SymmetricEigen::new(s);
    let k = eig.eigenvalues.imin();
    let mut n: Vec3 = eig.eigenvectors.column(k).into_owned();
    let local = Vec3::from(p.normal);
    // Same sense as in the local frame (compare through a nearby point).
    let probe = Vec3::from(to_crs(c + local)) - Vec3::from(to_crs(c));
    if n.dot(&probe) < 0.0 {
        n = -n;
    }
    (
        n.into(),
        n.dot(&m),
        outline.iter().map(|v| to_crs(*v)).collect(),
    )
}

fn write_planes_and_control(sim: &Simulation, frame: &OutputFrame, dir: &Path) -> Result<()> {
    let planes = &sim.scene.planes;
    let mut list = Vec::with_capacity(planes.len());
    let mut in_crs = Vec::with_capacity(planes.len());
    for p in planes {
        let (n, d, outline) = plane_in_crs(sim, frame, p);
        list.push(json!({
            "id": p.id, "kind": p.kind, "slope_deg": p.slope_deg,
            "local": {"normal": p.normal, "d": p.d, "outline": p.outline},
            "crs": {"normal": n, "d": d, "outline": outline},
        }));
        in_crs.push((n, d, outline));
    }
    let doc = json!({
        "about": "the true planes of the scene: n·p = d, unit normals pointing up or outward; `local` in the local east-north-up frame of truth.json, `crs` in the output CRS",
        "crs": sim.crs.to_string(),
        "planes": list,
    });
    write_atomic(
        &dir.join("planes.json"),
        serde_json::to_string_pretty(&doc).expect("json").as_bytes(),
    )?;
    let out = &sim.config.output;
    let sigma = out.control_sigma_m;
    let mut rng = SmallRng::seed_from_u64(sim.config.seed ^ 0xC0_47_01);
    let noise = |rng: &mut SmallRng| sigma * rng.sample::<f64, _>(StandardNormal);
    // Control planes: flat roofs, embankment tops, roof faces sloped by at least 10° and ramps,
    // a few of each: small surveyed facets. Not the ground: it spans the whole site, and a
    // plane in map coordinates cannot follow a surface that wide (the Earth's curvature
    // alone bends it by 1.6 cm at 450 m), so a control plane for it would be wrong by more
    // than its σ away from its centre.
    let mut cp = String::from("id,nx,ny,nz,d,sigma_d\n");
    let mut outlines = String::from("id,x,y\n");
    let mut taken = [0usize; 4];
    for (p, (n, d, outline)) in planes.iter().zip(&in_crs) {
        let class = match p.kind {
            "roof_flat" | "embankment_top" => 1,
            "roof_gable" | "roof_hip" if p.slope_deg >= 10.0 => 2,
            "ramp" => 3,
            _ => continue,
        };
        if taken[class] >= 4 {
            continue;
        }
        taken[class] += 1;
        cp.push_str(&format!(
            "P{},{},{},{},{},{}\n",
            p.id,
            n[0],
            n[1],
            n[2],
            d + noise(&mut rng),
            sigma
        ));
        for v in outline {
            outlines.push_str(&format!("P{},{},{}\n", p.id, v[0], v[1]));
        }
    }
    write_atomic(&dir.join("control_planes.csv"), cp.as_bytes())?;
    write_atomic(&dir.join("control_outlines.csv"), outlines.as_bytes())?;
    // Control points on horizontal surfaces, away from their edges.
    let flat: Vec<&ScenePlane> = planes.iter().filter(|p| p.slope_deg < 1e-6).collect();
    let mut pts = String::from("id,x,y,z,sigma_z\n");
    if !flat.is_empty() {
        for k in 0..out.control_points {
            let p = flat[rng.random_range(0..flat.len())];
            let o: Vec<Vec3> = p.outline.iter().map(|v| Vec3::from(*v)).collect();
            let c = o.iter().fold(Vec3::zeros(), |a, v| a + v) / o.len() as f64;
            let v = o[rng.random_range(0..o.len())];
            let q = c + (v - c) * rng.random_range(0.0..0.6);
            let xyz = frame.project(sim.frame.to_ecef(&q).into());
            pts.push_str(&format!(
                "C{:02},{},{},{},{}\n",
                k + 1,
                xyz[0],
                xyz[1],
                xyz[2] + noise(&mut rng),
                sigma
            ));
        }
    }
    write_atomic(&dir.join("control_points.csv"), pts.as_bytes())
}

fn write_project(sim: &Simulation, dir: &Path, strips: &[StripSummary]) -> Result<()> {
    let mut t = format!(
        "# Written by `rigor simulate`: the block as the user sees it (FORMATS.md \"Project file\").\n\
         sensor = \"sensor.toml\"\ncrs = {}\n",
        // A TOML basic string (JSON's escapes are TOML's): a WKT CRS holds quotes.
        serde_json::Value::String(sim.crs.to_string())
    );
    for s in strips {
        t.push_str(&format!(
            "\n[[strip]]\nname = \"{n}\"\ntrajectory = \"{n}.out\"\naccuracy = \"{n}.smrmsg\"\nobservations = \"{n}.obs\"\n",
            n = s.name
        ));
    }
    let mut estimate = vec![
        "scan_angle_offset",
        "scan_angle_scale",
        "boresight_y",
        "boresight_z",
    ];
    if strips.len() > 1 {
        // Heights per strip are what a block without sloped control planes determines
        // (ADJUSTMENT.md §8); north/east would be reported as inseparable.
        estimate.push("strip_down");
    }
    // The trajectory errors' correlation time, as the user would state it with the smrmsg.
    // White noise per epoch is interpolated between epochs: about half an epoch apart.
    let n = &sim.config.noise;
    let shared = n.enabled && n.position_m.iter().chain(&n.attitude_deg).any(|&s| s > 0.0);
    let tau = match (shared, n.correlation_time_s > 0.0) {
        (false, _) => None,
        (true, true) => Some(n.correlation_time_s),
        (true, false) => Some(0.5 / sim.config.flight.trajectory_rate_hz),
    };
    let tau_line = tau.map_or(String::new(), |t| {
        let across = if n.shared_across_strips && n.correlation_time_s > 0.0 {
            "strips_share_trajectory_error = true\n"
        } else {
            ""
        };
        format!("trajectory_correlation_s = {t}\n{across}")
    });
    t.push_str(&format!(
        "\n[adjust]\nestimate = [{}]\nfixed_strip = \"{}\"\ncontrol_planes = \"control_planes.csv\"\ncontrol_outlines = \"control_outlines.csv\"\ncontrol_points = \"control_points.csv\"\n{tau_line}\n[output]\ndir = \"out\"\n",
        estimate
            .iter()
            .map(|e| format!("\"{e}\""))
            .collect::<Vec<_>>()
            .join(", "),
        strips[0].name
    ));
    write_atomic(&dir.join("project.toml"), t.as_bytes())
}
