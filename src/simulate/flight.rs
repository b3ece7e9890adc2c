//! The flight plan and the trajectories: the true one (what the aircraft did, used for ray
//! casting) and the one the user believes (truth minus the injected per-strip offsets and
//! drifts, plus random errors consistent with the smrmsg written beside it).
//!
//! The aircraft flies straight lines in the local east-north-up frame with a smooth lateral
//! and vertical wobble, roll and pitch oscillations and a crab angle; heading, roll and pitch
//! are those of the SBET (relative to the local geodetic frame at the aircraft). SBET velocity
//! and acceleration fields hold east, north, up components (as `FlatLine` writes them) and the
//! angular rates the rates of roll, pitch and heading: the georeferencer uses none of them.

use std::f64::consts::TAU;

use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use serde::Serialize;

use super::config::SimConfig;
use crate::frames::r_lgf_to_ecef;
use crate::frames::{Mat3, Vec3, ecef_to_enu_rotation, ecef_to_geodetic, geodetic_to_ecef};
use crate::trajectory::Trajectory;
use crate::trajectory::sbet::SbetRecord;
use crate::trajectory::smrmsg::SmrmsgRecord;

/// Trajectory margin before the first and after the last pulse (s).
pub const LEAD_S: f64 = 2.0;
/// Rate of the written smrmsg (Hz): accuracy changes slowly.
const SMRMSG_RATE: f64 = 10.0;

/// The project-local east-north-up frame at the block centre.
#[derive(Debug, Clone, Copy)]
pub struct LocalFrame {
    pub lat: f64,
    pub lon: f64,
    pub height: f64,
    pub origin: Vec3,
    /// ECEF → ENU rotation.
    pub r_enu: Mat3,
}

impl LocalFrame {
    pub fn new(lat: f64, lon: f64, height: f64) -> LocalFrame {
        LocalFrame {
            lat,
            lon,
            height,
            origin: geodetic_to_ecef(lat, lon, height),
            r_enu: ecef_to_enu_rotation(lat, lon),
        }
    }

    #[inline]
    pub fn to_ecef(&self, p: &Vec3) -> Vec3 {
        self.origin + self.r_enu.transpose() * p
    }

    #[inline]
    pub fn to_local(&self, x: &Vec3) -> Vec3 {
        self.r_enu * (x - self.origin)
    }

    /// An ECEF vector (not a point) in local axes.
    #[inline]
    pub fn rotate_to_local(&self, v: &Vec3) -> Vec3 {
        self.r_enu * v
    }
}

/// One planned strip.
#[derive(Debug, Clone, Serialize)]
pub struct StripPlan {
    pub name: String,
    /// parallel, cross or second_height.
    pub kind: &'static str,
    /// Local position where scanning starts (m), at flying height.
    pub start: [f64; 3],
    /// Course, clockwise from north (rad).
    pub course: f64,
    pub speed: f64,
    /// GPS time of the first pulse and the scanning duration (s).
    pub t_start: f64,
    pub duration: f64,
    /// Phases of the wobbles and oscillations (rad).
    #[serde(skip)]
    phases: [f64; 7],
}

impl StripPlan {
    /// Time of the trajectory's middle epoch, the reference time of drifts.
    pub fn t_mid(&self) -> f64 {
        self.t_start + self.duration / 2.0
    }
}

/// The strips of a configuration: parallel strips (alternating direction), cross strips over
/// the centre, and strips at the second height, one after another in time.
pub fn plan(cfg: &SimConfig) -> Vec<StripPlan> {
    let f = &cfg.flight;
    let half_fov = (cfg.scanner.fov_deg / 2.0).to_radians();
    let mut rng = SmallRng::seed_from_u64(cfg.seed ^ 0xF11647);
    let mut lines: Vec<(&'static str, f64, f64, f64)> = Vec::new(); // kind, course, offset, height
    let course = f.course_deg.to_radians();
    let spacing = |h: f64| 2.0 * h * half_fov.tan() * (1.0 - f.side_overlap);
    let row = |n: usize, h: f64| -> Vec<f64> {
        (0..n)
            .map(|i| (i as f64 - (n as f64 - 1.0) / 2.0) * spacing(h))
            .collect()
    };
    for (i, off) in row(f.strips, f.height_agl_m).into_iter().enumerate() {
        let c = if i % 2 == 0 {
            course
        } else {
            course + TAU / 2.0
        };
        lines.push(("parallel", c, off, f.height_agl_m));
    }
    for off in row(f.cross_strips, f.height_agl_m) {
        lines.push(("cross", course + TAU / 4.0, off, f.height_agl_m));
    }
    for off in row(f.second_height_strips, f.second_height_agl_m) {
        lines.push(("second_height", course, off, f.second_height_agl_m));
    }
    let duration = f.length_m / f.speed_m_s;
    let mut t = f.start_time_s;
    lines
        .into_iter()
        .enumerate()
        .map(|(i, (kind, c, off, h))| {
            // Offsets are taken across the parallel strips' course, whatever the line's course.
            let (u, v) = (
                Vec3::new(c.sin(), c.cos(), 0.0),
                Vec3::new(course.cos(), -course.sin(), 0.0),
            );
            let start = v * off - u * (f.length_m / 2.0) + Vec3::new(0.0, 0.0, h);
            let plan = StripPlan {
                name: format!("L{:02}", i + 1),
                kind,
                start: start.into(),
                course: c,
                speed: f.speed_m_s,
                t_start: t,
                duration,
                phases: std::array::from_fn(|_| rng.random_range(0.0..TAU)),
            };
            t += duration + 2.0 * LEAD_S + f.turn_s;
            plan
        })
        .collect()
}

/// A value, its rate and its second derivative.
#[derive(Clone, Copy)]
struct Wave(f64, f64, f64);

/// a·sin(2π t / period + phase) and its derivatives.
fn wave(a: f64, period: f64, phase: f64, t: f64) -> Wave {
    let w = TAU / period;
    let (s, c) = (w * t + phase).sin_cos();
    Wave(a * s, a * w * c, -a * w * w * s)
}

fn add(a: Wave, b: Wave) -> Wave {
    Wave(a.0 + b.0, a.1 + b.1, a.2 + b.2)
}

/// The true epochs of a strip at the trajectory rate, from `LEAD_S` before the first pulse to
/// `LEAD_S` after the last.
pub fn true_epochs(cfg: &SimConfig, frame: &LocalFrame, strip: &StripPlan) -> Vec<SbetRecord> {
    let f = &cfg.flight;
    let dt = 1.0 / f.trajectory_rate_hz;
    let n = ((strip.duration + 2.0 * LEAD_S) * f.trajectory_rate_hz).ceil() as usize + 1;
    let p = &strip.phases;
    let (u, v) = (
        Vec3::new(strip.course.sin(), strip.course.cos(), 0.0),
        Vec3::new(strip.course.cos(), -strip.course.sin(), 0.0),
    );
    let start = Vec3::from(strip.start);
    let (ar, ap) = (
        f.roll_amplitude_deg.to_radians(),
        f.pitch_amplitude_deg.to_radians(),
    );
    let period = f.attitude_period_s;
    let wander = f.wander_deg.to_radians();
    (0..n)
        .map(|k| {
            let time = strip.t_start - LEAD_S + k as f64 * dt;
            let tau = time - strip.t_start;
            let lateral = wave(0.8, 23.0, p[0], tau);
            let vertical = wave(0.6, 17.0, p[1], tau);
            let roll = add(
                wave(ar, period, p[2], tau),
                wave(0.25 * ar, period / 2.7, p[3], tau),
            );
            let pitch = add(
                wave(ap, 1.3 * period, p[4], tau),
                Wave(0.5f64.to_radians(), 0.0, 0.0),
            );
            let yaw = wave(0.3f64.to_radians(), 0.8 * period, p[5], tau);
            let pos = start + u * (strip.speed * tau) + v * lateral.0 + Vec3::z() * vertical.0;
            let vel = u * strip.speed + v * lateral.1 + Vec3::z() * vertical.1;
            let acc = v * lateral.2 + Vec3::z() * vertical.2;
            let (lat, lon, h) = ecef_to_geodetic(&frame.to_ecef(&pos));
            let heading = strip.course + f.crab_deg.to_radians() + yaw.0;
            SbetRecord {
                time,
                latitude: lat,
                longitude: lon,
                height: h,
                velocity_x: vel.x,
                velocity_y: vel.y,
                velocity_z: vel.z,
                roll: roll.0,
                pitch: pitch.0,
                platform_heading: heading + wander,
                wander,
                acceleration_x: acc.x,
                acceleration_y: acc.y,
                acceleration_z: acc.z,
                angular_rate_x: roll.1,
                angular_rate_y: pitch.1,
                angular_rate_z: yaw.1,
            }
        })
        .collect()
}

/// A trajectory in memory exactly as the SBET reader makes it from `records` (true heading
/// = platform heading − wander).
pub fn trajectory_of(records: &[SbetRecord]) -> Trajectory {
    Trajectory {
        time: records.iter().map(|r| r.time).collect(),
        lat: records.iter().map(|r| r.latitude).collect(),
        lon: records.iter().map(|r| r.longitude).collect(),
        height: records.iter().map(|r| r.height).collect(),
        roll: records.iter().map(|r| r.roll).collect(),
        pitch: records.iter().map(|r| r.pitch).collect(),
        heading: records.iter().map(|r| r.true_heading()).collect(),
        accuracy: None,
    }
}

/// The per-strip corrections of MODEL.md §3 that the adjustment should find: the true
/// trajectory is the believed one plus these (ΔN, ΔE, ΔD in the local geodetic frame; Δroll,
/// Δpitch, Δheading), each `value + drift·(t − reference_time)`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct StripOffsets {
    pub north_m: f64,
    pub east_m: f64,
    pub down_m: f64,
    pub roll_deg: f64,
    pub pitch_deg: f64,
    pub heading_deg: f64,
    pub north_drift_m_s: f64,
    pub east_drift_m_s: f64,
    pub down_drift_m_s: f64,
    pub roll_drift_deg_s: f64,
    pub pitch_drift_deg_s: f64,
    pub heading_drift_deg_s: f64,
    pub reference_time_s: f64,
}

impl StripOffsets {
    /// Draws a strip's offsets (zero for the first, fixed strip).
    pub fn draw(cfg: &SimConfig, strip_index: usize, t_ref: f64) -> StripOffsets {
        if strip_index == 0 {
            return StripOffsets {
                reference_time_s: t_ref,
                ..Default::default()
            };
        }
        let e = &cfg.errors;
        let mut rng = SmallRng::seed_from_u64(cfg.seed ^ (0x0FF5E7 + strip_index as u64 * 7919));
        let mut g = |s: f64| s * rng.sample::<f64, _>(StandardNormal);
        StripOffsets {
            north_m: g(e.strip_position_m[0]),
            east_m: g(e.strip_position_m[1]),
            down_m: g(e.strip_position_m[2]),
            roll_deg: g(e.strip_attitude_deg[0]),
            pitch_deg: g(e.strip_attitude_deg[1]),
            heading_deg: g(e.strip_attitude_deg[2]),
            north_drift_m_s: g(e.strip_position_drift_m_s[0]),
            east_drift_m_s: g(e.strip_position_drift_m_s[1]),
            down_drift_m_s: g(e.strip_position_drift_m_s[2]),
            roll_drift_deg_s: g(e.strip_attitude_drift_deg_s[0]),
            pitch_drift_deg_s: g(e.strip_attitude_drift_deg_s[1]),
            heading_drift_deg_s: g(e.strip_attitude_drift_deg_s[2]),
            reference_time_s: t_ref,
        }
    }

    /// (ΔN, ΔE, ΔD) in metres and (Δroll, Δpitch, Δheading) in radians at time `t`.
    pub fn at(&self, t: f64) -> ([f64; 3], [f64; 3]) {
        let dt = t - self.reference_time_s;
        (
            [
                self.north_m + self.north_drift_m_s * dt,
                self.east_m + self.east_drift_m_s * dt,
                self.down_m + self.down_drift_m_s * dt,
            ],
            [
                (self.roll_deg + self.roll_drift_deg_s * dt).to_radians(),
                (self.pitch_deg + self.pitch_drift_deg_s * dt).to_radians(),
                (self.heading_deg + self.heading_drift_deg_s * dt).to_radians(),
            ],
        )
    }
}

/// The trajectory error process at one epoch (N, E, D m; roll, pitch, heading rad): where a
/// strip ended, for the next one when the process runs across strips.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ErrorState {
    pub time: f64,
    pub error: [f64; 6],
}

/// The trajectory the user believes, and its accuracy file: truth minus the strip offsets,
/// plus first-order Gauss-Markov errors with the smrmsg's σ (white per epoch when the
/// correlation time is 0). With noise off only the offsets are applied. `previous`: where the
/// process stood at the end of the strip flown before (`noise.shared_across_strips`): this
/// strip's first error follows from it over the gap; `None` starts the process afresh.
/// Returns the error at this strip's last epoch as well.
pub fn believed(
    cfg: &SimConfig,
    strip_index: usize,
    truth: &[SbetRecord],
    offsets: &StripOffsets,
    previous: Option<ErrorState>,
) -> (Vec<SbetRecord>, Vec<SmrmsgRecord>, ErrorState) {
    let n = &cfg.noise;
    let sigma = [
        n.position_m[0],
        n.position_m[1],
        n.position_m[2],
        n.attitude_deg[0].to_radians(),
        n.attitude_deg[1].to_radians(),
        n.attitude_deg[2].to_radians(),
    ];
    let dt = 1.0 / cfg.flight.trajectory_rate_hz;
    let rho = if n.correlation_time_s > 0.0 {
        (-dt / n.correlation_time_s).exp()
    } else {
        0.0
    };
    let innovation = (1.0 - rho * rho).sqrt();
    let mut rng = SmallRng::seed_from_u64(
        cfg.noise.seed_or(cfg.seed) ^ (0x7EA1 + strip_index as u64 * 104_729),
    );
    let mut e = [0.0f64; 6];
    let mut first = true;
    // The first epoch's (ρ, innovation): afresh, or on from the previous strip's last error.
    let start = match previous {
        Some(p) if n.correlation_time_s > 0.0 && !truth.is_empty() => {
            e = p.error;
            let r = (-(truth[0].time - p.time).max(0.0) / n.correlation_time_s).exp();
            (r, (1.0 - r * r).sqrt())
        }
        _ => (0.0, 1.0),
    };
    let out = truth
        .iter()
        .map(|r| {
            if n.enabled {
                let (rho, innovation) = if first { start } else { (rho, innovation) };
                for k in 0..6 {
                    let w: f64 = rng.sample(StandardNormal);
                    e[k] = rho * e[k] + innovation * sigma[k] * w;
                }
                first = false;
            }
            let (dp, da) = offsets.at(r.time);
            let ned = Vec3::new(dp[0] - e[0], dp[1] - e[1], dp[2] - e[2]);
            let x = geodetic_to_ecef(r.latitude, r.longitude, r.height)
                - r_lgf_to_ecef(r.latitude, r.longitude) * ned;
            let (lat, lon, h) = ecef_to_geodetic(&x);
            SbetRecord {
                latitude: lat,
                longitude: lon,
                height: h,
                roll: r.roll - da[0] + e[3],
                pitch: r.pitch - da[1] + e[4],
                platform_heading: r.platform_heading - da[2] + e[5],
                ..*r
            }
        })
        .collect();
    let (t0, t1) = (truth[0].time, truth[truth.len() - 1].time);
    let m = ((t1 - t0) * SMRMSG_RATE).ceil() as usize;
    let arcmin = |rad: f64| rad.to_degrees() * 60.0;
    let acc = (0..=m)
        .map(|i| SmrmsgRecord {
            time: (t0 + i as f64 / SMRMSG_RATE).min(t1),
            north: sigma[0],
            east: sigma[1],
            down: sigma[2],
            velocity_north: 0.005,
            velocity_east: 0.005,
            velocity_down: 0.008,
            roll: arcmin(sigma[3]),
            pitch: arcmin(sigma[4]),
            heading: arcmin(sigma[5]),
        })
        .collect();
    let last = ErrorState { time: t1, error: e };
    (out, acc, last)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simulate::{SimConfig, Simulation};

    /// With the process across strips, the second strip starts where the first ended (τ of
    /// 10⁸ s: the turn decays it by a millionth, the innovation is 1e-3 σ); afresh, it starts
    /// independently.
    #[test]
    fn a_shared_process_carries_the_error_over_the_turn() {
        let mut cfg = SimConfig::preset("demo").unwrap();
        cfg.flight.length_m = 200.0;
        cfg.noise.correlation_time_s = 1e8;
        let sim = Simulation::new(cfg.clone()).unwrap();
        let (a, b) = (sim.strip_truth(0), sim.strip_truth(1));
        let (_, _, end) = believed(&cfg, 0, &a.epochs, &a.offsets, None);
        assert_eq!(end.time, a.epochs.last().unwrap().time);
        let first_error = |previous| {
            let (t, _, _) = believed(&cfg, 1, &b.epochs, &b.offsets, previous);
            (t[0].roll - b.epochs[0].roll, t[0].pitch - b.epochs[0].pitch)
        };
        let offsets = b.offsets.at(b.epochs[0].time).1;
        let shared = first_error(Some(end));
        let sigma = cfg.noise.attitude_deg[0].to_radians();
        let gap = b.epochs[0].time - end.time;
        let spread = sigma * (1.0 - (-2.0 * gap / 1e8f64).exp()).sqrt();
        assert!(gap > 10.0, "strips are flown one after another: gap {gap}");
        assert!(
            (shared.0 + offsets[0] - end.error[3]).abs() < 5.0 * spread + 1e-12,
            "roll error {} vs {} at the end of the strip before",
            shared.0 + offsets[0],
            end.error[3]
        );
        let fresh = first_error(None);
        assert!(
            (fresh.0 + offsets[0] - end.error[3]).abs() > 5.0 * spread,
            "a fresh start is independent of the strip before"
        );
    }
}
