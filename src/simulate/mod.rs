//! Simulation of survey data with known truth.
//!
//! [`flat`] flies a straight level line over the WGS84 ellipsoid itself (a flat ellipsoidal
//! surface): every range is an exact ray–ellipsoid intersection, so the truth is known in
//! closed form. It streams pulses, so strips of any length can be generated.
//!
//! The block simulator ([`Simulation`]) builds a scene ([`scene`]: ground, buildings, ramps,
//! embankments, trees) in a project-local east-north-up frame at the block centre, plans strips
//! ([`flight`]), and casts every pulse of the *true* sensor model along the *true* trajectory:
//! pose (interpolated exactly as the georeferencer does) → beam origin and direction in ECEF →
//! local frame → BVH ray cast ([`bvh`]) → ranges and recorded angles, with noise. What the user
//! gets is what they would believe: the nominal sensor file and the trajectory minus the
//! injected offsets; `truth.json` and `truth/` say what really was ([`output`]).

pub mod bvh;
pub mod config;
pub mod flat;
pub mod flight;
pub mod lab;
pub mod output;
pub mod scene;

use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use rayon::prelude::*;

pub use config::{Pattern, SimConfig};
pub use flight::{LocalFrame, StripOffsets, StripPlan};
pub use output::{SimSummary, write_block};
pub use scene::SceneModel;

use crate::crs::Crs;
use crate::frames::Vec3;
use crate::observations::Pulse;
use crate::sensor::{Sensor, Stochastic, body_to_ecef};
use crate::trajectory::Trajectory;
use crate::{Error, Result};

/// Pulses per random-number stream: each block of this many pulses has its own seeded
/// generator, so the output does not depend on the number of threads or on chunk sizes that
/// are multiples of it.
pub const BLOCK: u64 = 4096;

/// One true return: where the beam really hit, and what.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TruePoint {
    pub time: f64,
    /// ECEF (m).
    pub ecef: [f64; 3],
    pub return_number: u8,
    pub number_of_returns: u8,
    /// ASPRS class (2 ground, 5 vegetation, 6 building, 11 road/ramp).
    pub class: u8,
    /// Index into the scene's planes, `u32::MAX` when on none.
    pub plane: u32,
    pub intensity: u16,
    /// True beam angle θ (rad).
    pub beam_angle: f64,
}

/// A configured block, ready to cast pulses.
#[derive(Debug, Clone)]
pub struct Simulation {
    pub config: SimConfig,
    pub frame: LocalFrame,
    pub scene: SceneModel,
    pub strips: Vec<StripPlan>,
    /// What the user believes (written as sensor.toml).
    pub nominal: Sensor,
    /// What really was.
    pub truth: Sensor,
    /// The resolved output CRS (UTM).
    pub crs: Crs,
}

/// One strip's true trajectory and offsets.
#[derive(Debug, Clone)]
pub struct StripTruth {
    pub epochs: Vec<crate::trajectory::sbet::SbetRecord>,
    pub trajectory: Trajectory,
    pub offsets: StripOffsets,
}

impl Simulation {
    /// Validates the configuration and builds scene, plan and sensors.
    pub fn new(config: SimConfig) -> Result<Simulation> {
        config
            .validate()
            .map_err(|m| Error::Usage(format!("simulation configuration: {m}")))?;
        let s = &config.site;
        let frame = LocalFrame::new(
            s.latitude_deg.to_radians(),
            s.longitude_deg.to_radians(),
            s.height_m,
        );
        let scene = SceneModel::generate(&config.scene, s.size_m, config.seed);
        let strips = flight::plan(&config);
        let n = &config.noise;
        let e = &config.errors;
        let nominal = Sensor {
            angle_factor: config.scanner.angle_factor,
            range_offset: 0.0,
            scan_angle_offset: 0.0,
            scan_angle_scale: 0.0,
            boresight: e.nominal_boresight_deg.map(f64::to_radians),
            lever_arm: e.nominal_lever_arm_m,
            stochastic: Stochastic {
                range: n.range_m,
                range_ppm: n.range_ppm,
                scan_angle: n.scan_angle_deg.to_radians(),
                along_track: 0.0,
                position: n.position_m,
                attitude: n.attitude_deg.map(f64::to_radians),
                boresight: [0.0; 3],
                lever_arm: [0.0; 3],
                range_offset: 0.0,
                scan_angle_offset: 0.0,
                scan_angle_scale: 0.0,
            },
            limits: Default::default(),
        };
        let truth = Sensor {
            range_offset: e.range_offset_m,
            scan_angle_offset: e.scan_angle_offset_deg.to_radians(),
            scan_angle_scale: e.scan_angle_scale,
            boresight: std::array::from_fn(|k| {
                (e.nominal_boresight_deg[k] + e.boresight_deg[k]).to_radians()
            }),
            lever_arm: std::array::from_fn(|k| e.nominal_lever_arm_m[k] + e.lever_arm_m[k]),
            ..nominal.clone()
        };
        let crs = config
            .output
            .crs
            .parse::<Crs>()?
            .resolve(frame.lat, frame.lon);
        Ok(Simulation {
            config,
            frame,
            scene,
            strips,
            nominal,
            truth,
            crs,
        })
    }

    /// Pulses in strip `i`.
    pub fn pulse_count(&self, i: usize) -> u64 {
        (self.strips[i].duration * self.config.scanner.pulse_rate_hz).floor() as u64
    }

    /// Strip `i`'s true trajectory and its offsets.
    pub fn strip_truth(&self, i: usize) -> StripTruth {
        let strip = &self.strips[i];
        let epochs = flight::true_epochs(&self.config, &self.frame, strip);
        StripTruth {
            trajectory: flight::trajectory_of(&epochs),
            epochs,
            offsets: StripOffsets::draw(&self.config, i, strip.t_mid()),
        }
    }

    /// The encoder reading (recorded angle, rad) at `tau` seconds into the strip.
    pub fn recorded_angle(&self, tau: f64) -> f64 {
        let sc = &self.config.scanner;
        let amp = (sc.fov_deg / 2.0).to_radians() / sc.angle_factor;
        let f = sc.scan_rate_hz;
        match sc.pattern {
            Pattern::Triangular => {
                let phase = (tau * f * 0.5).fract();
                amp * if phase < 0.5 {
                    4.0 * phase - 1.0
                } else {
                    3.0 - 4.0 * phase
                }
            }
            Pattern::Sinusoidal => amp * (std::f64::consts::PI * f * tau).sin(),
            Pattern::Sawtooth => amp * (2.0 * (tau * f).fract() - 1.0),
        }
    }

    /// Casts pulses `first..first + count` of strip `i` on all cores: the observations (one
    /// record per return, time-sorted) and the true returns, index for index. Pulses whose beam
    /// meets nothing give no record.
    pub fn cast(
        &self,
        i: usize,
        truth: &StripTruth,
        first: u64,
        count: u64,
    ) -> (Vec<Pulse>, Vec<TruePoint>) {
        let end = first + count;
        let blocks: Vec<u64> = (first / BLOCK..end.div_ceil(BLOCK)).collect();
        let parts: Vec<(Vec<Pulse>, Vec<TruePoint>)> = blocks
            .par_iter()
            .map(|&b| {
                let (a, z) = ((b * BLOCK).max(first), ((b + 1) * BLOCK).min(end));
                self.cast_block(i, truth, b, a, z)
            })
            .collect();
        let n: usize = parts.iter().map(|p| p.0.len()).sum();
        let (mut pulses, mut points) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for (p, t) in parts {
            pulses.extend(p);
            points.extend(t);
        }
        (pulses, points)
    }

    fn cast_block(
        &self,
        i: usize,
        truth: &StripTruth,
        block: u64,
        a: u64,
        z: u64,
    ) -> (Vec<Pulse>, Vec<TruePoint>) {
        let cfg = &self.config;
        let sc = &cfg.scanner;
        let noise = &cfg.noise;
        let strip = &self.strips[i];
        let model = self.truth.model();
        let mut interp = truth.trajectory.interpolator();
        let seed = noise.seed_or(cfg.seed)
            ^ ((i as u64 + 1) << 40)
            ^ block.wrapping_mul(0x9E37_79B9_7F4A_7C15);
        let mut rng = SmallRng::seed_from_u64(seed);
        let sigma_angle = noise.scan_angle_deg.to_radians();
        let origin_body = -(model.r_sbf_to_ibf * model.lever_arm);
        let mut returns = Vec::with_capacity(sc.max_returns as usize);
        let cap = ((z - a) as usize) * 11 / 10;
        let (mut pulses, mut points) = (Vec::with_capacity(cap), Vec::with_capacity(cap));
        for k in a..z {
            let tau = k as f64 / sc.pulse_rate_hz;
            let t = strip.t_start + tau;
            let Some(pose) = interp.pose(t) else {
                continue;
            };
            let enc = self.recorded_angle(tau);
            let theta = model.beam_angle(enc);
            let (s, c) = theta.sin_cos();
            let dir_e = body_to_ecef(
                model.r_sbf_to_ibf * Vec3::new(0.0, -s, c),
                &pose.sin,
                &pose.cos,
            );
            let org_e = Vec3::from(pose.ecef) + body_to_ecef(origin_body, &pose.sin, &pose.cos);
            let o = self.frame.to_local(&org_e);
            let d = self.frame.rotate_to_local(&dir_e);
            self.scene.cast(
                &o,
                &d,
                sc.max_returns as usize,
                sc.min_return_separation_m,
                &mut rng,
                &mut returns,
            );
            if returns.is_empty() {
                continue;
            }
            let recorded = if noise.enabled {
                enc + sigma_angle * rng.sample::<f64, _>(StandardNormal)
            } else {
                enc
            };
            let nr = returns.len() as u8;
            for (j, ret) in returns.iter().enumerate() {
                let mut range = ret.t - model.range_offset;
                if noise.enabled {
                    let sr = noise.range_m + noise.range_ppm * 1e-6 * range;
                    range += sr * rng.sample::<f64, _>(StandardNormal);
                }
                let intensity =
                    (60_000.0 * ret.strength * (500.0 / ret.t).powi(2)).clamp(1.0, 65535.0) as u16;
                pulses.push(Pulse {
                    time: t,
                    range: range.max(0.0),
                    scan_angle_deg: recorded.to_degrees(),
                    along_track_deg: 0.0,
                    return_number: j as u8 + 1,
                    number_of_returns: nr,
                    intensity,
                });
                points.push(TruePoint {
                    time: t,
                    ecef: (org_e + dir_e * ret.t).into(),
                    return_number: j as u8 + 1,
                    number_of_returns: nr,
                    class: ret.class,
                    plane: ret.plane,
                    intensity,
                    beam_angle: theta,
                });
            }
        }
        (pulses, points)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scan_patterns_sweep_the_whole_field_of_view() {
        for pattern in [Pattern::Triangular, Pattern::Sinusoidal, Pattern::Sawtooth] {
            let mut cfg = SimConfig::default();
            cfg.scanner.pattern = pattern;
            cfg.scene.buildings = 0;
            cfg.scene.trees = 0;
            let sim = Simulation::new(cfg).unwrap();
            let amp = 10f64.to_radians(); // fov 40°, k = 2
            let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
            for k in 0..100_000 {
                let a = sim.recorded_angle(k as f64 * 1e-5);
                assert!(a.abs() <= amp * (1.0 + 1e-12), "{pattern:?}");
                lo = lo.min(a);
                hi = hi.max(a);
            }
            assert!(
                lo < -0.99 * amp && hi > 0.99 * amp,
                "{pattern:?}: {lo} {hi}"
            );
        }
    }

    /// A noise seed of its own repeats the block (scene, flight, injected offsets) with other
    /// noise; absent, it is the block's seed.
    #[test]
    fn noise_seed_changes_only_the_noise() {
        let mut cfg = SimConfig::default();
        cfg.scene.trees = 0;
        cfg.flight.length_m = 60.0;
        let cast = |noise_seed: Option<u64>| {
            let mut c = cfg.clone();
            c.noise.seed = noise_seed;
            let sim = Simulation::new(c).unwrap();
            let truth = sim.strip_truth(0);
            let (pulses, points) = sim.cast(0, &truth, 0, 20_000);
            (pulses, points, truth.offsets)
        };
        let (p1, t1, o1) = cast(None);
        let (p2, _, o2) = cast(Some(cfg.seed));
        let (p3, t3, o3) = cast(Some(cfg.seed + 1));
        assert_eq!(p1, p2);
        assert_eq!((t1.len(), o1), (t3.len(), o3));
        assert_eq!(o1, o2);
        for ((a, b), (ta, tb)) in p1.iter().zip(&p3).zip(t1.iter().zip(&t3)) {
            assert_eq!(
                (a.time, ta.ecef),
                (b.time, tb.ecef),
                "same pulses, same true points"
            );
        }
        let moved = p1
            .iter()
            .zip(&p3)
            .filter(|(a, b)| a.range != b.range)
            .count();
        assert_eq!(moved, p1.len(), "every range draws new noise");
    }

    #[test]
    fn returns_are_ordered_separated_and_end_on_a_surface() {
        let mut cfg = SimConfig::default();
        cfg.scene.trees = 600;
        cfg.scene.crown_density_per_m = 0.5;
        cfg.noise.enabled = false;
        cfg.flight.length_m = 60.0;
        let sim = Simulation::new(cfg).unwrap();
        let truth = sim.strip_truth(0);
        let (pulses, points) = sim.cast(0, &truth, 0, 200_000);
        let sep = sim.config.scanner.min_return_separation_m;
        let mut multi = 0;
        let mut i = 0;
        while i < pulses.len() {
            let n = pulses[i].number_of_returns as usize;
            assert!((1..=5).contains(&n));
            for j in 0..n {
                assert_eq!(pulses[i + j].return_number as usize, j + 1);
                assert_eq!(pulses[i + j].time, pulses[i].time);
                if j > 0 {
                    assert!(pulses[i + j].range - pulses[i + j - 1].range >= sep - 1e-9);
                    assert_eq!(points[i + j - 1].class, scene::CLASS_VEGETATION);
                }
            }
            assert_ne!(
                points[i + n - 1].class,
                scene::CLASS_VEGETATION,
                "last is solid"
            );
            multi += usize::from(n > 1);
            i += n;
        }
        assert!(multi > 1000, "{multi}");
    }
}
