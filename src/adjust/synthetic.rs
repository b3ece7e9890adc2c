//! A synthetic tie set of any size, for benchmarks and tests of the accumulation: `strips`
//! parallel lines at 1000 m flown in alternating directions (so headings near 0 and near π),
//! ~`planes` tie planes on a grid of ground cells (tilted up to 30°, at varying heights), and
//! `points` plane points spread over the planes and the strips that see them. Each point is a
//! pulse georeferenced exactly onto its plane with a "true" sensor (a boresight and a range
//! offset the nominal one lacks) plus 2 cm range noise, so the nominal sensor has systematic
//! and random misclosures, as a real block does.

use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

use super::tieset::{LocalFrame, PlanePoint, TiePlane, TieSet, groups_of};
use crate::crs::Crs;
use crate::frames::utm::UtmZone;
use crate::frames::{
    Vec3, ecef_to_enu_rotation, ecef_to_geodetic, geodetic_to_ecef, lgf_to_ecef_from_trig,
};
use crate::sensor::Sensor;
use crate::uncertainty::jacobian::body_to_ned;

/// The nominal sensor the synthetic block is adjusted with.
pub const NOMINAL: &str = "[scanner]\nangle_factor = 1.0\n[mounting]\nboresight_deg = [0.0, 0.0, 0.0]\nlever_arm_m = [0.1, -0.05, -0.3]\n[stochastic]\nrange_m = 0.02\nscan_angle_deg = 0.003\n";

/// Gauss-markov strip corrections of a [`synthetic`] block, for benchmarks and tests at
/// scale: `knots` knots (at least two) spread evenly over each strip's span, the process σ of a
/// survey-grade trajectory (5 cm, 8 cm down; 0.006°, 0.011° heading), correlation time `tau`,
/// the strip S01's mean fixed; the set split at the knots.
pub struct GaussMarkovBlock {
    pub set: TieSet,
    pub sensor: Sensor,
    pub unknowns: super::Unknowns,
}

impl GaussMarkovBlock {
    /// `estimate`: the parameter names (calibration and strip components).
    pub fn new(
        (points, planes, strips): (usize, usize, usize),
        knots: usize,
        estimate: &[&str],
        tau: f64,
        seed: u64,
    ) -> crate::Result<GaussMarkovBlock> {
        use super::timeline::{CorrectionModel, Timeline};
        let (mut set, sensor) = synthetic(points, planes, strips, seed);
        let names: Vec<String> = estimate.iter().map(|s| s.to_string()).collect();
        let knots = set
            .spans
            .iter()
            .map(|span| {
                let (t0, t1) = span.unwrap_or((0.0, 1.0));
                if knots == 1 {
                    return vec![0.5 * (t0 + t1)];
                }
                let last = knots.max(2) - 1;
                (0..=last)
                    .map(|k| t0 + (t1 - t0) * k as f64 / last as f64)
                    .collect()
            })
            .collect();
        let timeline = Timeline {
            model: CorrectionModel::GaussMarkov,
            knots,
            tau,
            across_strips: false,
            knot_residual: false,
        };
        let process = vec![[0.05, 0.05, 0.08, 1e-4, 1e-4, 2e-4]; strips];
        let unknowns = super::Unknowns::timed(
            &names,
            Some("S01"),
            &Default::default(),
            &set.strip_names,
            timeline,
            &process,
        )?;
        set.split_at_knots(&unknowns.timeline);
        Ok(GaussMarkovBlock {
            set,
            sensor,
            unknowns,
        })
    }
}

/// The state a first iteration starts from, for tests and benchmarks of one pass: every plane
/// at its points' fit, every correction at zero, no residuals yet, every point taking part.
pub struct Start {
    pub planes: Vec<super::model::PlaneState>,
    pub strips: Vec<Vec<[f64; 6]>>,
    pub v: Vec<[f32; 8]>,
    pub active: Vec<bool>,
}

impl Start {
    pub fn of(set: &TieSet, unknowns: &super::Unknowns) -> Start {
        let n = set.points.len();
        Start {
            planes: set
                .planes
                .iter()
                .map(|p| super::model::PlaneState::new(p.normal, p.centre))
                .collect(),
            strips: unknowns.timeline.zero_corrections(),
            v: vec![[0.0f32; 8]; n],
            active: vec![true; n],
        }
    }

    /// A pass over `set` from this state.
    pub fn pass<'a>(
        &'a self,
        set: &'a TieSet,
        model: &'a crate::sensor::SensorModel,
        unknowns: &'a super::Unknowns,
    ) -> super::accumulate::Pass<'a> {
        super::accumulate::Pass {
            set,
            model,
            strips: &self.strips,
            planes: &self.planes,
            unknowns,
            v: &self.v,
            active: &self.active,
        }
    }
}

/// The block and the nominal sensor. Deterministic in `seed`.
pub fn synthetic(points: usize, planes: usize, strips: usize, seed: u64) -> (TieSet, Sensor) {
    let nominal = Sensor::from_toml(NOMINAL).expect("valid nominal sensor");
    let mut truth = nominal.clone();
    truth.boresight = [
        0.01f64.to_radians(),
        -0.008f64.to_radians(),
        0.015f64.to_radians(),
    ];
    truth.range_offset = 0.03;
    let model = truth.model();
    let (lat0, lon0) = (48.0f64.to_radians(), 9.0f64.to_radians());
    let zone = UtmZone::containing(lat0, lon0);
    let g = zone.forward(lat0, lon0);
    let frame = LocalFrame {
        origin_ecef: geodetic_to_ecef(lat0, lon0, 0.0),
        to_enu: ecef_to_enu_rotation(lat0, lon0),
        crs: Crs::Utm(zone),
        origin_crs: [g.easting, g.northing, 0.0],
    };
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let spacing = 400.0;
    let height = 1000.0;
    let strips = strips.max(1);
    let width = spacing * (strips - 1) as f64;
    // Plane cells: a grid over the block, cells 50 m apart, `planes` of them.
    let cols = ((planes as f64 * (width + 400.0) / 2000.0).sqrt().ceil() as usize).max(1);
    let rows = planes.div_ceil(cols).max(1);
    let (dx, dy) = ((width + 400.0) / cols as f64, 2000.0 / rows as f64);
    let mut tie = Vec::with_capacity(planes);
    for k in 0..planes {
        let (c, r) = (k % cols, k / cols);
        let centre = Vec3::new(
            -200.0 + (c as f64 + 0.5) * dx,
            (r as f64 + 0.5) * dy,
            rng.random_range(0.0..20.0),
        );
        let tilt = rng.random_range(0.0..30f64.to_radians());
        let az = rng.random_range(0.0..std::f64::consts::TAU);
        let normal = Vec3::new(tilt.sin() * az.cos(), tilt.sin() * az.sin(), tilt.cos());
        tie.push(TiePlane {
            id: k as u32,
            normal,
            centre,
            control: None,
            control_patch: false,
        });
    }
    let strip_east: Vec<f64> = (0..strips).map(|s| s as f64 * spacing).collect();
    let sees = |s: usize, p: &TiePlane| (p.centre.x - strip_east[s]).abs() < 520.0;
    let noise = Normal::new(0.0, 0.02).expect("σ > 0");
    let sigma = [0.03f32, 0.03, 0.05, 5e-5, 5e-5, 1e-4, 5.2e-5, 0.02];
    let per_plane = points.div_ceil(planes.max(1));
    let mut out = Vec::with_capacity(points);
    for (j, p) in tie.iter().enumerate() {
        let seen: Vec<usize> = (0..strips).filter(|&s| sees(s, p)).collect();
        if seen.is_empty() {
            continue;
        }
        for k in 0..per_plane {
            if out.len() >= points {
                break;
            }
            let s = seen[k % seen.len()];
            let target = p.centre
                + Vec3::new(
                    rng.random_range(-4.0..4.0),
                    rng.random_range(-4.0..4.0),
                    0.0,
                );
            let heading: f64 = if s.is_multiple_of(2) {
                0.0
            } else {
                std::f64::consts::PI
            };
            let heading =
                (heading + rng.random_range(-0.02..0.02)).rem_euclid(std::f64::consts::TAU);
            let att = [
                rng.random_range(-0.002..0.002),
                rng.random_range(-0.002..0.002),
                heading,
            ];
            let pos_enu = Vec3::new(strip_east[s], target.y, height);
            let pos = frame.origin_ecef + frame.to_enu.transpose() * pos_enu;
            let (lat, lon, _) = ecef_to_geodetic(&pos);
            let r_l = lgf_to_ecef_from_trig(lat.sin(), lat.cos(), lon.sin(), lon.cos());
            let m3 = frame.to_enu * r_l;
            // Cross-track angle to the target (body y ≈ (−sin α, cos α) in NED).
            let across = (target.x - pos_enu.x) * heading.cos();
            let theta = (-across / (height - target.z)).atan();
            let scan = (theta / model.angle_factor - model.scan_angle_offset)
                / (1.0 + model.scan_angle_scale);
            let b = body_to_ned(att.map(f64::sin), att.map(f64::cos)) * model.r_sbf_to_ibf;
            let (st, ct) = model.beam_angle(scan).sin_cos();
            let dir = m3 * (b * Vec3::new(0.0, -st, ct));
            let lever = m3 * (b * -model.lever_arm);
            // n·(pos + lever + r·dir − c) = 0.
            let rel = pos_enu + lever - p.centre;
            let r = -p.normal.dot(&rel) / p.normal.dot(&dir);
            let range = r - model.range_offset + noise.sample(&mut rng);
            out.push(PlanePoint {
                plane: j as u32,
                strip: s as u32,
                index: out.len() as u32,
                // Flown north at 60 m/s.
                time: pos_enu.y / 60.0,
                position: pos.into(),
                lat_lon_trig: [lat.sin(), lat.cos(), lon.sin(), lon.cos()],
                attitude: att,
                range,
                scan,
                along: 0.0,
                sigma,
            });
        }
    }
    out.sort_by_key(|p| (p.plane, p.strip, p.index));
    let groups = groups_of(&out);
    let spans = super::tieset::spans_of(&out, strips);
    (
        TieSet {
            frame,
            strip_names: (0..strips).map(|s| format!("S{:02}", s + 1)).collect(),
            planes: tie,
            points: out,
            groups,
            spans,
        },
        nominal,
    )
}
