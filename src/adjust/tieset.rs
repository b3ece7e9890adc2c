//! The adjustment's input: the tie planes of planes.json with, for every sampled point, the
//! raw observations it came from (ADJUSTMENT.md §3: x_i(l_i + v_i, p)), in the project-local
//! east-north-up frame at the block centre.
//!
//! planes.json names points by their 0-based index in the strip's LAS, and the LAS holds the
//! strip's pulses that fall inside its trajectory, in file order. So each strip's observation
//! file is streamed once, counting those pulses, and only the sampled ones are kept: memory
//! grows with the number of plane points (capped per plane and strip), not with the strip.
//! Each kept pulse is georeferenced with the sensor file and compared with the coordinates
//! planes.json recorded, so a planes.json made from other data is an error, not a silent
//! misfit.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::crs::Crs;
use crate::delivered::source::{CrsOf, DeliveredReader, Recovery, StripReader};
use crate::frames::{Mat3, Vec3, ecef_to_enu_rotation, geodetic_to_ecef};
use crate::georef::cpu::georeference_pulse;
use crate::georef::output::OutputFrame;
use crate::georef::pipeline::resolve_crs;
use crate::observations::{ObservationReader, Pulse, summarize};
use crate::planes::extract::Moments;
use crate::project::{Project, StripSource};
use crate::sensor::Sensor;
use crate::trajectory::TimeWindow;
use crate::trajectory::plausible;
use crate::uncertainty::SigmaModel;
use crate::{Error, Result};

/// The project-local Cartesian frame: east-north-up at the block centre (ADJUSTMENT.md §3:
/// "never raw ECEF, for conditioning").
#[derive(Debug, Clone)]
pub struct LocalFrame {
    pub origin_ecef: Vec3,
    /// R_ECEF^ENU at the origin.
    pub to_enu: Mat3,
    /// The output CRS (resolved).
    pub crs: Crs,
    /// The output CRS coordinates of the origin.
    pub origin_crs: [f64; 3],
}

impl LocalFrame {
    /// The frame whose origin is the point `origin` of the (map) CRS.
    pub fn new(crs: Crs, origin: [f64; 3]) -> Result<LocalFrame> {
        let (lat, lon) = crs_to_geodetic(&crs, origin)?;
        Ok(LocalFrame {
            origin_ecef: geodetic_to_ecef(lat, lon, origin[2]),
            to_enu: ecef_to_enu_rotation(lat, lon),
            crs,
            origin_crs: origin,
        })
    }

    #[inline]
    pub fn from_ecef(&self, x: &Vec3) -> Vec3 {
        self.to_enu * (x - self.origin_ecef)
    }

    /// A point of the output CRS in the local frame.
    pub fn from_crs(&self, p: [f64; 3]) -> Result<Vec3> {
        let (lat, lon) = crs_to_geodetic(&self.crs, p)?;
        Ok(self.from_ecef(&geodetic_to_ecef(lat, lon, p[2])))
    }

    /// A plane of the output CRS (n·p = d) as (unit normal, point) in the local frame, taken
    /// at the plane's point nearest `near` (CRS): a map projection bends planes slightly, so
    /// the conversion is exact where the plane is used.
    pub fn plane_from_crs(&self, normal: [f64; 3], d: f64, near: [f64; 3]) -> Result<(Vec3, Vec3)> {
        let n = Vec3::from(normal).normalize();
        let c = Vec3::from(near);
        let p0 = c + n * (d - n.dot(&c));
        let helper = if n.z.abs() < 0.9 {
            Vec3::z()
        } else {
            Vec3::x()
        };
        let t1 = n.cross(&helper).normalize();
        let t2 = n.cross(&t1);
        let q0 = self.from_crs(p0.into())?;
        let q1 = self.from_crs((p0 + t1 * 10.0).into())?;
        let q2 = self.from_crs((p0 + t2 * 10.0).into())?;
        // t1 × t2 = n, so the sense of the CRS normal is kept.
        let nl = (q1 - q0).cross(&(q2 - q0)).normalize();
        Ok((nl, q0))
    }
}

fn crs_to_geodetic(crs: &Crs, p: [f64; 3]) -> Result<(f64, f64)> {
    match crs {
        Crs::Utm(z) => Ok(z.inverse(p[0], p[1])),
        other => Err(Error::Usage(format!(
            "the block adjustment works on planes in a map CRS (utm), not {other}"
        ))),
    }
}

/// One sampled plane point: its plane and strip, and the observations it came from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlanePoint {
    pub plane: u32,
    pub strip: u32,
    /// Its index in the strip's LAS.
    pub index: u32,
    /// GPS time of its pulse (s): points close in time share the trajectory's errors.
    pub time: f64,
    /// Trajectory reference point, ECEF (m), as interpolated from the believed trajectory.
    pub position: [f64; 3],
    /// sin φ, cos φ, sin λ, cos λ of the trajectory point (for R_LGF^ECEF).
    pub lat_lon_trig: [f64; 4],
    /// Roll, pitch, heading (rad).
    pub attitude: [f64; 3],
    pub range: f64,
    /// Recorded scan angle (rad).
    pub scan: f64,
    /// Along-track angle ψ (rad, MODEL.md §3): 0 for a line scanner's raw records, recovered
    /// (quantisation-small) for delivered points.
    pub along: f64,
    /// 1σ of the eight observations (MODEL.md §6 order: N, E, D, roll, pitch, heading,
    /// scan angle, range).
    pub sigma: [f32; 8],
}

/// A tie plane as the adjustment starts from it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TiePlane {
    /// planes.json's id.
    pub id: u32,
    /// Unit normal and centroid of the initial fit in the local frame.
    pub normal: Vec3,
    pub centre: Vec3,
    /// The control plane it coincides with (local frame), if any.
    pub control: Option<Control>,
    /// A control patch (planes.json `control_patches`): one strip's plane on a control plane,
    /// no tie between strips; left out of the tie-plane residual statistics.
    #[serde(default)]
    pub control_patch: bool,
}

/// A control plane in the local frame: the pseudo-observations of a tie plane's parameters.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Control {
    pub id: String,
    pub normal: Vec3,
    pub point: Vec3,
    pub sigma_d: f64,
    /// σ of each normal component (rad): σ_d over 10 m, a surveyed facet's size.
    pub sigma_normal: f64,
}

/// Points of one (plane, strip, knot interval): `points[start..end]`. With constant strip
/// corrections every group's `knot` is 0: one group per (plane, strip).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Group {
    pub plane: u32,
    pub strip: u32,
    /// The first knot of the strip's knot interval the points fall in.
    pub knot: u32,
    pub start: usize,
    pub end: usize,
}

/// Everything the adjustment reads.
#[derive(Debug, Clone)]
pub struct TieSet {
    pub frame: LocalFrame,
    pub strip_names: Vec<String>,
    pub planes: Vec<TiePlane>,
    /// Sorted by (plane, strip, knot interval).
    pub points: Vec<PlanePoint>,
    pub groups: Vec<Group>,
    /// Per strip, the GPS times of its first and last pulse (raw observations) or plane point
    /// (delivered strips); None: no plane points.
    pub spans: Vec<Option<(f64, f64)>>,
}

#[derive(Deserialize)]
struct PlanesDoc {
    origin: [f64; 3],
    tie_planes: Vec<TieDoc>,
    /// Absent from planes.json written before control patches: none.
    #[serde(default)]
    control_patches: Vec<TieDoc>,
    #[serde(default)]
    controls: Vec<ControlDoc>,
}

#[derive(Deserialize)]
struct TieDoc {
    id: u32,
    plane: PlaneDoc,
    #[serde(default)]
    control: Vec<String>,
    members: Vec<MemberDoc>,
}

#[derive(Deserialize)]
struct PlaneDoc {
    centroid: [f64; 3],
}

#[derive(Deserialize)]
struct MemberDoc {
    strip: String,
    indices: Vec<u32>,
    points: Vec<[f64; 3]>,
}

#[derive(Deserialize)]
struct ControlDoc {
    id: String,
    normal: [f64; 3],
    d: f64,
    sigma_d: f64,
}

/// How far a recomputed point may lie from planes.json's copy (LAS quantisation is 1 mm).
const MATCH_TOLERANCE_M: f64 = 0.01;

/// One sampled point a strip must supply.
struct Need {
    index: u32,
    plane: u32,
    crs: [f64; 3],
}

impl TieSet {
    /// Reads planes.json and gathers every sampled point's observations from the project's
    /// files.
    pub fn load(project: &Project, planes_json: &Path, progress: &dyn Fn(&str)) -> Result<TieSet> {
        let text = crate::io::input::read_text(planes_json, crate::io::input::JSON_CAP)?;
        let doc: PlanesDoc = serde_json::from_str(&text).map_err(|e| {
            Error::file(
                planes_json,
                format!("not a planes.json of `rigor planes`: {e}"),
            )
        })?;
        let sensor = Sensor::load(&project.sensor)?;
        let strip_names: Vec<String> = project.strips.iter().map(|s| s.name.clone()).collect();
        let mut needs: Vec<Vec<Need>> = (0..strip_names.len()).map(|_| Vec::new()).collect();
        let all_planes = || doc.tie_planes.iter().chain(&doc.control_patches);
        let n_planes = doc.tie_planes.len() + doc.control_patches.len();
        for (k, t) in all_planes().enumerate() {
            for m in &t.members {
                let Some(s) = strip_names.iter().position(|n| *n == m.strip) else {
                    return Err(Error::file(
                        planes_json,
                        format!(
                            "tie plane {} names strip \"{}\", which {} does not have: run `rigor planes` for this project",
                            t.id,
                            m.strip,
                            project.path.display()
                        ),
                    ));
                };
                if m.indices.len() != m.points.len() {
                    return Err(Error::file(
                        planes_json,
                        format!(
                            "tie plane {} strip {}: {} indices but {} points",
                            t.id,
                            m.strip,
                            m.indices.len(),
                            m.points.len()
                        ),
                    ));
                }
                for (&index, &crs) in m.indices.iter().zip(&m.points) {
                    needs[s].push(Need {
                        index,
                        plane: k as u32,
                        crs,
                    });
                }
            }
        }
        let mut crs = None;
        let mut points = Vec::new();
        let mut spans = vec![None; strip_names.len()];
        for (s, strip) in project.strips.iter().enumerate() {
            if needs[s].is_empty() {
                continue;
            }
            progress(&strip.name);
            let (c, span) = gather_strip(
                project,
                s,
                &sensor,
                &mut needs[s],
                planes_json,
                crs.as_ref(),
                &mut points,
            )?;
            crs.get_or_insert(c);
            spans[s] = span;
        }
        let crs = crs.ok_or_else(|| {
            Error::file(planes_json, "no tie planes: the block has nothing to adjust (see `rigor planes`' diversity report)")
        })?;
        let frame = LocalFrame::new(crs, doc.origin)?;
        points.sort_by_key(|p: &PlanePoint| (p.plane, p.strip, p.index));
        let groups = groups_of(&points);
        for (s, span) in spans_of(&points, strip_names.len()).into_iter().enumerate() {
            // A strip's knots cover its plane points at least.
            spans[s] = match (spans[s], span) {
                (Some((a, b)), Some((c, d))) => Some((a.min(c), b.max(d))),
                (a, b) => a.or(b),
            };
        }
        let initial = initial_fits(&sensor, &frame, &points, n_planes);
        let mut planes = Vec::with_capacity(n_planes);
        for (k, t) in all_planes().enumerate() {
            let (normal, centre) = initial[k];
            let control = match t.control.first() {
                None => None,
                Some(id) => {
                    let c = doc.controls.iter().find(|c| &c.id == id).ok_or_else(|| {
                        Error::file(planes_json, format!("tie plane {} names control plane \"{id}\", which is not in its controls list", t.id))
                    })?;
                    let (mut n, point) = frame.plane_from_crs(c.normal, c.d, t.plane.centroid)?;
                    if n.dot(&normal) < 0.0 {
                        n = -n;
                    }
                    Some(Control {
                        id: c.id.clone(),
                        normal: n,
                        point,
                        sigma_d: c.sigma_d,
                        sigma_normal: c.sigma_d / 10.0,
                    })
                }
            };
            let control_patch = k >= doc.tie_planes.len();
            if control_patch && (control.is_none() || t.members.len() != 1) {
                return Err(Error::file(
                    planes_json,
                    format!(
                        "control patch {}: {} members and {} control planes, expected one of each: not a planes.json of `rigor planes`",
                        t.id,
                        t.members.len(),
                        t.control.len()
                    ),
                ));
            }
            planes.push(TiePlane {
                id: t.id,
                normal,
                centre,
                control,
                control_patch,
            });
        }
        Ok(TieSet {
            frame,
            strip_names,
            planes,
            points,
            groups,
            spans,
        })
    }

    /// Splits the groups at the knots of `timeline`: the points of each (plane, strip) sorted
    /// by knot interval, then by LAS index. A no-op for constant corrections.
    pub fn split_at_knots(&mut self, timeline: &super::timeline::Timeline) {
        let knot = |p: &PlanePoint| timeline.locate(p.strip as usize, p.time).0 as u32;
        self.points
            .sort_by_key(|p| (p.plane, p.strip, knot(p), p.index));
        self.groups = groups_at(&self.points, knot);
    }

    /// Per strip, when it sees each of its tie planes (the mean time of the plane's points
    /// in the strip), in time order.
    pub fn plane_times(&self) -> Vec<Vec<f64>> {
        let mut out = vec![Vec::new(); self.strip_names.len()];
        for g in groups_of(&self.points) {
            let pts = &self.points[g.start..g.end];
            let t = pts.iter().map(|p| p.time).sum::<f64>() / pts.len() as f64;
            out[g.strip as usize].push(t);
        }
        for t in &mut out {
            t.sort_by(f64::total_cmp);
        }
        out
    }

    /// Per strip, the RMS of its points' trajectory σ (N, E, D m; roll, pitch, heading rad):
    /// the smrmsg's σ where the strip sees its planes; zero for a strip without points.
    pub fn trajectory_sigma(&self) -> Vec<[f64; 6]> {
        let mut sum = vec![[0.0f64; 6]; self.strip_names.len()];
        let mut count = vec![0usize; self.strip_names.len()];
        for p in &self.points {
            let s = p.strip as usize;
            count[s] += 1;
            for (acc, &sigma) in sum[s].iter_mut().zip(&p.sigma[..6]) {
                *acc += f64::from(sigma).powi(2);
            }
        }
        sum.iter()
            .zip(&count)
            .map(|(v, &c)| v.map(|x| if c == 0 { 0.0 } else { (x / c as f64).sqrt() }))
            .collect()
    }

    /// Whether every group's points lie in its knot interval of `timeline`.
    pub fn is_split_for(&self, timeline: &super::timeline::Timeline) -> bool {
        self.groups.iter().all(|g| {
            self.points[g.start..g.end].iter().all(|p| {
                p.plane == g.plane
                    && p.strip == g.strip
                    && timeline.locate(p.strip as usize, p.time).0 as u32 == g.knot
            })
        })
    }

    /// Fits every plane anew to its points under the sensor file's values (the adjustment's
    /// starting planes), e.g. after the observations were changed.
    pub fn refit_planes(&mut self, sensor: &Sensor) {
        let fits = initial_fits(sensor, &self.frame, &self.points, self.planes.len());
        for (p, (n, c)) in self.planes.iter_mut().zip(fits) {
            p.normal = n;
            p.centre = c;
        }
    }

    /// Tie planes with a control plane.
    pub fn control_count(&self) -> usize {
        self.planes.iter().filter(|p| p.control.is_some()).count()
    }

    /// Planes that are control patches (one strip's plane on a control plane).
    pub fn control_patch_count(&self) -> usize {
        self.planes.iter().filter(|p| p.control_patch).count()
    }

    /// The planes `planes` (a range of plane indices) with their points and groups, planes
    /// numbered from 0 (a partition of the adjustment, [`super::partition`]).
    pub fn planes_part(&self, planes: std::ops::Range<usize>) -> TieSet {
        let (lo, hi) = (planes.start as u32, planes.end as u32);
        let first = self.points.partition_point(|p| p.plane < lo);
        let end = self.points.partition_point(|p| p.plane < hi);
        let points = self.points[first..end]
            .iter()
            .map(|p| PlanePoint {
                plane: p.plane - lo,
                ..*p
            })
            .collect();
        let groups = self
            .groups
            .iter()
            .filter(|g| (lo..hi).contains(&g.plane))
            .map(|g| Group {
                plane: g.plane - lo,
                start: g.start - first,
                end: g.end - first,
                ..*g
            })
            .collect();
        TieSet {
            frame: self.frame.clone(),
            strip_names: self.strip_names.clone(),
            planes: self.planes[planes].to_vec(),
            points,
            groups,
            spans: self.spans.clone(),
        }
    }

    /// Cuts the planes into consecutive ranges of about `points` plane points each (at least
    /// one plane per range): a function of the tie set alone, so that every machine count
    /// sums the same partitions in the same order.
    pub fn partitions(&self, points: usize) -> Vec<std::ops::Range<usize>> {
        let points = points.max(1);
        let mut ranges = Vec::new();
        let (mut start, mut count) = (0, 0);
        let mut i = 0;
        for j in 0..self.planes.len() {
            while i < self.points.len() && self.points[i].plane as usize == j {
                count += 1;
                i += 1;
            }
            if count >= points {
                ranges.push(start..j + 1);
                start = j + 1;
                count = 0;
            }
        }
        if start < self.planes.len() || ranges.is_empty() {
            ranges.push(start..self.planes.len());
        }
        ranges
    }
}

/// Principal-component fits (unit normal, centroid) of each plane's points computed with the
/// sensor file's values, in the local frame.
fn initial_fits(
    sensor: &Sensor,
    frame: &LocalFrame,
    points: &[PlanePoint],
    planes: usize,
) -> Vec<(Vec3, Vec3)> {
    let model = sensor.model();
    let mut moments = vec![(Moments::default(), Vec3::zeros()); planes];
    for p in points {
        let x = frame.from_ecef(&nominal_point(&model, p));
        let (m, r) = &mut moments[p.plane as usize];
        if m.n == 0 {
            *r = x;
        }
        m.add((x - *r).into(), [0.0; 3]);
    }
    moments
        .iter()
        .map(|(m, r)| match m.fit((*r).into()) {
            Some(f) => (Vec3::from(f.normal), Vec3::from(f.centroid)),
            None => (Vec3::z(), *r),
        })
        .collect()
}

/// Consecutive runs of equal (plane, strip) in sorted points.
pub fn groups_of(points: &[PlanePoint]) -> Vec<Group> {
    groups_at(points, |_| 0)
}

/// Consecutive runs of equal (plane, strip, `knot(point)`) in sorted points.
fn groups_at(points: &[PlanePoint], knot: impl Fn(&PlanePoint) -> u32) -> Vec<Group> {
    let mut groups: Vec<Group> = Vec::new();
    for (i, p) in points.iter().enumerate() {
        let k = knot(p);
        match groups.last_mut() {
            Some(g) if g.plane == p.plane && g.strip == p.strip && g.knot == k => g.end = i + 1,
            _ => groups.push(Group {
                plane: p.plane,
                strip: p.strip,
                knot: k,
                start: i,
                end: i + 1,
            }),
        }
    }
    groups
}

/// Per strip, the first and last time of its points.
pub fn spans_of(points: &[PlanePoint], strips: usize) -> Vec<Option<(f64, f64)>> {
    let mut spans: Vec<Option<(f64, f64)>> = vec![None; strips];
    for p in points {
        let s = &mut spans[p.strip as usize];
        *s = Some(s.map_or((p.time, p.time), |(a, b)| (a.min(p.time), b.max(p.time))));
    }
    spans
}

/// The point with the sensor file's values and no corrections, ECEF.
pub fn nominal_point(model: &crate::sensor::SensorModel, p: &PlanePoint) -> Vec3 {
    let [sl, cl, so, co] = p.lat_lon_trig;
    let r_l = crate::frames::lgf_to_ecef_from_trig(sl, cl, so, co);
    let (sa, ca) = (p.attitude.map(f64::sin), p.attitude.map(f64::cos));
    let u = crate::uncertainty::jacobian::body_to_ned(sa, ca)
        * model.body_vector_along(p.range, p.scan, p.along);
    Vec3::from(p.position) + r_l * u
}

/// Streams one strip's observations and keeps the sampled pulses; returns the strip's CRS
/// and, for raw observations, the span of its pulses (a delivered strip's is its plane
/// points', found by the caller).
fn gather_strip(
    project: &Project,
    s: usize,
    sensor: &Sensor,
    needs: &mut [Need],
    planes_json: &Path,
    crs_so_far: Option<&Crs>,
    out: &mut Vec<PlanePoint>,
) -> Result<(Crs, Option<(f64, f64)>)> {
    let strip = &project.strips[s];
    needs.sort_by_key(|n| n.index);
    // A delivered strip: its observations recovered from its points (MODEL.md §8) with the
    // whole trajectory (its span matches the time bases); its CRS is its own.
    let mut span = None;
    let (trajectory, recovery) = match &strip.source {
        StripSource::Observations(observations) => {
            if crate::observations::csd::is_csd(observations)? {
                // Its pulses would be read with the strip's trajectory and the project's
                // sensor, not the CSD's own poses and boresight.
                return Err(Error::file(
                    observations,
                    "an Optech CSD cannot be a project strip yet (georeference it with `rigor georef`)",
                ));
            }
            let summary = summarize(observations)?;
            span = summary.span;
            let window = summary.span.map(|(a, b)| TimeWindow { start: a, end: b });
            let (t, _) = plausible::load_checked(
                &strip.trajectory,
                strip.accuracy.as_deref(),
                window,
                &sensor.limits,
            )?;
            let crs = resolve_crs(project.crs.clone(), &t, summary.span);
            (t, Err(crs))
        }
        StripSource::Delivered { points, gps_week } => {
            let (t, _) = plausible::load_checked(
                &strip.trajectory,
                strip.accuracy.as_deref(),
                None,
                &sensor.limits,
            )?;
            let r = Recovery::open(
                points,
                sensor,
                &t,
                *gps_week,
                CrsOf::Block {
                    strip: &strip.name,
                    project: &project.crs,
                    project_file: &project.path,
                },
                None,
            )?;
            (t, Ok(r))
        }
    };
    let crs = match &recovery {
        Ok(r) => r.crs.clone(),
        Err(c) => c.clone(),
    };
    if let Some(c) = crs_so_far
        && *c != crs
    {
        return Err(Error::file(
            &project.path,
            format!(
                "strip {} resolves to {crs} but earlier strips to {c}: give the zone explicitly (crs = \"utm:32N\")",
                strip.name
            ),
        ));
    }
    let frame = OutputFrame::new(crs.clone())?;
    let model = sensor.model();
    let sm = SigmaModel::from_sensor(sensor);
    let mut interp = trajectory.interpolator();
    let mut reader = match &recovery {
        Ok(r) => StripReader::Delivered(DeliveredReader::open(
            r,
            trajectory.interpolator(),
            &strip.trajectory,
        )?),
        Err(_) => StripReader::Raw(Box::new(ObservationReader::open(strip.input())?)),
    };
    let mut chunk: Vec<Pulse> = Vec::new();
    let (mut valid, mut record, mut next) = (0u64, 0u64, 0usize);
    while next < needs.len() {
        crate::cancel::check()?;
        chunk.clear();
        if reader.read_chunk(&mut chunk, 1 << 16)? == 0 {
            break;
        }
        for pulse in &chunk {
            record += 1;
            let Some(pose) = interp.pose(pulse.time) else {
                continue;
            };
            while next < needs.len() && u64::from(needs[next].index) == valid {
                let need = &needs[next];
                let xyz = frame.project(georeference_pulse(&model, &pose, pulse).ecef);
                let off = (Vec3::from(xyz) - Vec3::from(need.crs)).norm();
                if off > MATCH_TOLERANCE_M {
                    return Err(Error::file(
                        planes_json,
                        format!(
                            "strip {} point {} (tie plane {}): planes.json has {:?} but {} record {record} georeferenced with {} gives {:?} ({off:.3} m away): planes.json was made from other data or another sensor file; run `rigor planes` again",
                            strip.name,
                            need.index,
                            need.plane,
                            need.crs,
                            strip.input().display(),
                            project.sensor.display(),
                            xyz
                        ),
                    ));
                }
                let ts = interp.sigma(pulse.time).unwrap_or(sm.default_trajectory);
                let range_sigma = sm.range_m + sm.range_ppm * 1e-6 * pulse.range;
                out.push(PlanePoint {
                    plane: need.plane,
                    strip: s as u32,
                    index: need.index,
                    time: pulse.time,
                    position: pose.ecef,
                    lat_lon_trig: [pose.sin[0], pose.cos[0], pose.sin[1], pose.cos[1]],
                    attitude: [pose.roll, pose.pitch, pose.heading],
                    range: pulse.range,
                    scan: pulse.scan_angle_deg.to_radians(),
                    along: pulse.along_track_deg.to_radians(),
                    sigma: [
                        ts[0] as f32,
                        ts[1] as f32,
                        ts[2] as f32,
                        ts[3] as f32,
                        ts[4] as f32,
                        ts[5] as f32,
                        sm.scan_angle as f32,
                        range_sigma as f32,
                    ],
                });
                next += 1;
            }
            valid += 1;
        }
    }
    if next < needs.len() {
        return Err(Error::file(
            planes_json,
            format!(
                "strip {} point {} (tie plane {}): the strip has only {valid} points inside its trajectory: planes.json was made from other data; run `rigor planes` again",
                strip.name, needs[next].index, needs[next].plane
            ),
        ));
    }
    Ok((crs, span))
}
