//! The simulation's configuration (`sim.toml`) and its presets.
//!
//! Every table and key is optional except where noted; defaults are those of the `strip`
//! preset's physics. Unknown keys are an error naming the key, so a typo cannot silently fall
//! back to a default. Angles are in degrees in the file and in this struct (converted where
//! used), lengths in metres, times in seconds.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// A whole simulation: site, scene, flight plan, scanner, injected truth, noise, output.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// Seed of every random choice (scene, offsets, noise): same seed, same files.
    pub seed: u64,
    pub site: Site,
    pub scene: Scene,
    pub flight: Flight,
    pub scanner: Scanner,
    pub errors: Errors,
    pub noise: Noise,
    pub output: Output,
}

/// Where the block lies: the origin of the project-local east-north-up frame.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct Site {
    pub latitude_deg: f64,
    pub longitude_deg: f64,
    /// Ellipsoidal height of the frame origin, the ground's base level (m).
    pub height_m: f64,
    /// Extent of the scene east and north of the origin, centred on it (m).
    pub size_m: [f64; 2],
}

/// What stands on the ground. Counts are approximate targets: objects that would overlap an
/// earlier one are dropped.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scene {
    /// Amplitude (m) and wavelength (m) of the gently rolling ground.
    pub rolling_amplitude_m: f64,
    pub rolling_wavelength_m: f64,
    /// Radius of the exactly flat disc of ground at the origin (m).
    pub flat_radius_m: f64,
    pub buildings: usize,
    pub trees: usize,
    pub ramps: usize,
    pub embankments: usize,
    /// Roof slope range of gable and hip roofs (degrees).
    pub roof_slope_deg: [f64; 2],
    /// Expected vegetation hits per metre of beam path inside a crown.
    pub crown_density_per_m: f64,
}

/// The flight plan: parallel strips, optional cross strips and strips at a second height.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct Flight {
    /// Course of the parallel strips, clockwise from north (degrees).
    pub course_deg: f64,
    pub strips: usize,
    /// Side overlap of neighbouring strips (0..1).
    pub side_overlap: f64,
    /// Flying height above the site's base level (m).
    pub height_agl_m: f64,
    /// Strips perpendicular to the others, over the block centre, at the first height.
    pub cross_strips: usize,
    /// Extra parallel strips at the second height (0 for none).
    pub second_height_strips: usize,
    pub second_height_agl_m: f64,
    /// Length of the scanned part of each strip (m).
    pub length_m: f64,
    pub speed_m_s: f64,
    pub trajectory_rate_hz: f64,
    /// GPS time of the first strip's first pulse (s of week).
    pub start_time_s: f64,
    /// Time between the end of one strip and the start of the next (the turn, s).
    pub turn_s: f64,
    /// Heading minus course (wind), degrees.
    pub crab_deg: f64,
    /// SBET wander angle (degrees).
    pub wander_deg: f64,
    /// Amplitudes (degrees) and period (s) of the smooth roll and pitch oscillation.
    pub roll_amplitude_deg: f64,
    pub pitch_amplitude_deg: f64,
    pub attitude_period_s: f64,
}

/// The scan pattern of the deflection unit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Pattern {
    /// Oscillating mirror, constant angular speed, turning at the ends.
    Triangular,
    /// Oscillating mirror, sinusoidal motion (dense at the swath edges).
    Sinusoidal,
    /// Rotating polygon: every line in the same direction.
    Sawtooth,
}

/// The laser scanner as it really behaves.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scanner {
    pub pulse_rate_hz: f64,
    /// Scan lines per second (one line = one sweep across the swath).
    pub scan_rate_hz: f64,
    /// Full field of view of the beam (degrees).
    pub fov_deg: f64,
    pub pattern: Pattern,
    /// k: beam deflection per unit of recorded angle.
    pub angle_factor: f64,
    /// At most this many returns per pulse (1..=15).
    pub max_returns: u8,
    /// Two returns of one pulse are at least this far apart along the beam (m).
    pub min_return_separation_m: f64,
}

/// Systematic errors injected into the truth: the true value is the nominal one (what the
/// written sensor.toml says) plus the error.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct Errors {
    /// Nominal mounting, as the lab calibration says.
    pub nominal_boresight_deg: [f64; 3],
    pub nominal_lever_arm_m: [f64; 3],
    /// Errors of the nominal values.
    pub boresight_deg: [f64; 3],
    pub lever_arm_m: [f64; 3],
    pub range_offset_m: f64,
    pub scan_angle_offset_deg: f64,
    pub scan_angle_scale: f64,
    /// 1σ of the random per-strip offsets ΔN, ΔE, ΔD (m) and Δroll, Δpitch, Δheading (deg),
    /// drawn once per strip (the first strip's stay zero: it is the adjustment's fixed strip).
    pub strip_position_m: [f64; 3],
    pub strip_attitude_deg: [f64; 3],
    /// 1σ of the per-strip drifts, per second from the strip's middle time.
    pub strip_position_drift_m_s: [f64; 3],
    pub strip_attitude_drift_deg_s: [f64; 3],
}

/// Random errors, and the stochastic model the written files claim.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct Noise {
    /// Off: every observation exact (the σ below are still written as the claimed model).
    pub enabled: bool,
    /// σ_r = range_m + range_ppm·1e-6·r.
    pub range_m: f64,
    pub range_ppm: f64,
    /// σ of the recorded (encoder) angle (degrees).
    pub scan_angle_deg: f64,
    /// Trajectory σ north, east, down (m) and roll, pitch, heading (deg), written to smrmsg.
    pub position_m: [f64; 3],
    pub attitude_deg: [f64; 3],
    /// Correlation time of the trajectory errors (first-order Gauss-Markov, s); 0 is white
    /// noise per epoch.
    pub correlation_time_s: f64,
    /// One trajectory error process across the flight (strips flown back to back, as GNSS
    /// drift is): each strip starts from the error the previous one ended with, decayed over
    /// the turn by e^(−Δt/τ). Off: every strip's error starts afresh.
    pub shared_across_strips: bool,
    /// Seed of the random observation and trajectory noise (and of which tree scatterers a beam
    /// hits); the block's `seed` when absent. Changing it alone repeats the same scene, flight
    /// and injected errors with fresh noise: a Monte Carlo of everything downstream.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
}

impl Noise {
    /// The seed the noise streams start from.
    pub fn seed_or(&self, block_seed: u64) -> u64 {
        self.seed.unwrap_or(block_seed)
    }
}

/// What to write.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct Output {
    /// Output CRS of control and planes: "utm" (zone of the site) or "utm:32N", "EPSG:32632".
    pub crs: String,
    /// Also write each strip's observations as CSV (large: about 60 bytes per return).
    pub csv: bool,
    /// Also write the true points as a binary file (exact f64 ECEF), besides the LAS.
    pub true_points_binary: bool,
    pub control_points: usize,
    /// σ of the control points' heights and of the control planes' distances (m); the values
    /// written carry noise of that σ.
    pub control_sigma_m: f64,
}

impl Default for Site {
    fn default() -> Self {
        Site {
            latitude_deg: 47.37,
            longitude_deg: 8.54,
            height_m: 420.0,
            size_m: [900.0, 900.0],
        }
    }
}

impl Default for Scene {
    fn default() -> Self {
        Scene {
            rolling_amplitude_m: 3.0,
            rolling_wavelength_m: 350.0,
            flat_radius_m: 80.0,
            buildings: 30,
            trees: 150,
            ramps: 2,
            embankments: 2,
            roof_slope_deg: [5.0, 45.0],
            crown_density_per_m: 0.12,
        }
    }
}

impl Default for Flight {
    fn default() -> Self {
        Flight {
            course_deg: 30.0,
            strips: 1,
            side_overlap: 0.3,
            height_agl_m: 600.0,
            cross_strips: 0,
            second_height_strips: 0,
            second_height_agl_m: 1000.0,
            length_m: 600.0,
            speed_m_s: 60.0,
            trajectory_rate_hz: 200.0,
            start_time_s: 300_000.0,
            turn_s: 90.0,
            crab_deg: 3.0,
            wander_deg: 17.0,
            roll_amplitude_deg: 1.5,
            pitch_amplitude_deg: 0.7,
            attitude_period_s: 11.0,
        }
    }
}

impl Default for Scanner {
    fn default() -> Self {
        Scanner {
            pulse_rate_hz: 100_000.0,
            scan_rate_hz: 60.0,
            fov_deg: 40.0,
            pattern: Pattern::Triangular,
            angle_factor: 2.0,
            max_returns: 5,
            min_return_separation_m: 1.5,
        }
    }
}

impl Default for Errors {
    fn default() -> Self {
        Errors {
            nominal_boresight_deg: [0.0; 3],
            nominal_lever_arm_m: [0.12, -0.05, -0.25],
            boresight_deg: [0.01, -0.02, 0.05],
            lever_arm_m: [0.0, 0.0, 0.0],
            range_offset_m: 0.03,
            scan_angle_offset_deg: 0.002,
            scan_angle_scale: 5e-5,
            strip_position_m: [0.03, 0.03, 0.05],
            strip_attitude_deg: [0.002, 0.002, 0.005],
            strip_position_drift_m_s: [0.0; 3],
            strip_attitude_drift_deg_s: [0.0; 3],
        }
    }
}

impl Default for Noise {
    fn default() -> Self {
        Noise {
            enabled: true,
            range_m: 0.02,
            range_ppm: 10.0,
            scan_angle_deg: 0.001,
            position_m: [0.02, 0.02, 0.03],
            attitude_deg: [0.002, 0.002, 0.005],
            correlation_time_s: 1.0,
            shared_across_strips: false,
            seed: None,
        }
    }
}

impl Default for Output {
    fn default() -> Self {
        Output {
            crs: "utm".into(),
            csv: false,
            true_points_binary: false,
            control_points: 20,
            control_sigma_m: 0.01,
        }
    }
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            seed: 1,
            site: Site::default(),
            scene: Scene::default(),
            flight: Flight::default(),
            scanner: Scanner::default(),
            errors: Errors::default(),
            noise: Noise::default(),
            output: Output::default(),
        }
    }
}

/// Upper bounds of the keys that size a simulation (README "Simulation"): each keeps a run
/// within hours and tens of gigabytes, far above every preset and any real block's values.
pub mod limits {
    /// Pulses of one strip, `scanner.pulse_rate_hz` × `flight.length_m` / `flight.speed_m_s`:
    /// a ten-minute line at 1.7 MHz, the most a real strip has; about 40 GB of files.
    pub const PULSES_PER_STRIP: f64 = 1e9;
    /// Pulses of the whole block.
    pub const PULSES_PER_BLOCK: f64 = 1e10;
    /// One strip's duration, `flight.length_m` / `flight.speed_m_s` (s): its trajectory is
    /// held in memory, 3.6 M epochs at the 1000 Hz trajectory rate (measured: 2.5 GB peak,
    /// a 0.5 GB SBET).
    pub const STRIP_DURATION_S: f64 = 3600.0;
    /// `flight.strips` + `flight.cross_strips` + `flight.second_height_strips` (named L01…L99).
    pub const STRIPS: usize = 99;
    /// `scanner.pulse_rate_hz`: above any airborne scanner (2–4 MHz today).
    pub const PULSE_RATE_HZ: f64 = 1e7;
    /// `scene.buildings`: ≈ 6 planes each, held as JSON and written to planes.json, ≈ 60 kB
    /// of memory and 9 kB of file per building (10⁵ took 5.9 GB and wrote 0.9 GB).
    pub const BUILDINGS: usize = 20_000;
    /// `scene.trees` (one crown each in the ray-tracing hierarchy): 10⁶ trees with 10⁴ ramps
    /// and 10⁴ embankments took 1.0 GB and 20 s.
    pub const TREES: usize = 1_000_000;
    /// `scene.ramps` and `scene.embankments`, each.
    pub const RAMPS: usize = 10_000;
    /// `output.control_points`.
    pub const CONTROL_POINTS: usize = 100_000;
    /// `scene.crown_density_per_m`: a beam takes one step per hit inside a crown, so this
    /// bounds the work per pulse (real canopies: 0.05 to 1 per metre).
    pub const CROWN_DENSITY_PER_M: f64 = 10.0;
}

/// The preset names, for `--help` and error messages.
pub const PRESETS: [&str; 4] = ["strip", "demo", "block", "block6"];

impl SimConfig {
    /// A named preset: `strip` (one short strip), `demo` (3 strips and a cross strip, sized for
    /// `rigor demo`), `block` (4 strips, a cross strip, dense), `block6` (4 strips, a cross
    /// strip and a strip at a second height: six in all).
    pub fn preset(name: &str) -> Result<SimConfig> {
        let mut c = SimConfig::default();
        match name {
            "strip" => {}
            "demo" => {
                c.flight.strips = 3;
                c.flight.cross_strips = 1;
                c.flight.length_m = 700.0;
                c.scanner.pulse_rate_hz = 50_000.0;
                c.scene.buildings = 40;
                c.scene.trees = 200;
            }
            "block" | "block6" => {
                c.site.size_m = [1400.0, 1400.0];
                c.flight.strips = 4;
                c.flight.cross_strips = 1;
                c.flight.length_m = 1100.0;
                c.scanner.pulse_rate_hz = 200_000.0;
                c.scene.buildings = 80;
                c.scene.trees = 400;
                c.scene.ramps = 4;
                c.scene.embankments = 3;
                if name == "block6" {
                    // A strip at a second height, so the lever arm becomes determinable.
                    c.flight.second_height_strips = 1;
                    c.errors.lever_arm_m = [0.02, -0.015, 0.0];
                }
            }
            _ => {
                return Err(Error::Usage(format!(
                    "unknown preset \"{name}\": expected one of {}",
                    PRESETS.join(", ")
                )));
            }
        }
        Ok(c)
    }

    /// Reads and validates a sim.toml.
    pub fn load(path: &Path) -> Result<SimConfig> {
        let text = crate::io::input::read_text(path, crate::io::input::TEXT_CAP)?;
        SimConfig::from_toml(&text).map_err(|m| Error::file(path, m))
    }

    /// Parses sim.toml text; the error names the bad key.
    pub fn from_toml(text: &str) -> std::result::Result<SimConfig, String> {
        let c: SimConfig = toml::from_str(text).map_err(|e| e.to_string())?;
        c.validate()?;
        Ok(c)
    }

    /// The configuration as sim.toml text (written beside the outputs, so a run can be
    /// repeated).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a configuration always serialises")
    }

    /// Checks ranges; the message names the key.
    pub fn validate(&self) -> std::result::Result<(), String> {
        fn pos(key: &str, v: f64) -> std::result::Result<(), String> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("`{key}` must be a positive number, found {v}"))
            }
        }
        fn nonneg(key: &str, v: f64) -> std::result::Result<(), String> {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(format!("`{key}` must be a finite number ≥ 0, found {v}"))
            }
        }
        fn at_most(key: &str, v: f64, max: f64, unit: &str) -> std::result::Result<(), String> {
            if v <= max {
                Ok(())
            } else {
                Err(format!(
                    "`{key}` = {v} is above its bound: at most {max}{unit} (README \"Simulation\", limits)"
                ))
            }
        }
        fn finite(key: &str, v: &[f64]) -> std::result::Result<(), String> {
            if v.iter().all(|x| x.is_finite()) {
                Ok(())
            } else {
                Err(format!("`{key}` must hold finite numbers"))
            }
        }
        let (s, sc, f, k, e, n) = (
            &self.site,
            &self.scene,
            &self.flight,
            &self.scanner,
            &self.errors,
            &self.noise,
        );
        if !(s.latitude_deg.is_finite() && s.latitude_deg.abs() <= 80.0) {
            return Err(format!(
                "`site.latitude_deg` must lie within ±80° (UTM), found {}",
                s.latitude_deg
            ));
        }
        if !(s.longitude_deg.is_finite() && s.longitude_deg.abs() <= 180.0) {
            return Err(format!(
                "`site.longitude_deg` must lie within ±180°, found {}",
                s.longitude_deg
            ));
        }
        finite("site.height_m", &[s.height_m])?;
        for v in s.size_m {
            pos("site.size_m", v)?;
        }
        if s.size_m.iter().any(|&v| v > 20_000.0) {
            return Err("`site.size_m` must be at most 20000 m each way (a local frame)".into());
        }
        nonneg("scene.rolling_amplitude_m", sc.rolling_amplitude_m)?;
        pos("scene.rolling_wavelength_m", sc.rolling_wavelength_m)?;
        if sc.rolling_amplitude_m * std::f64::consts::TAU / sc.rolling_wavelength_m > 0.2 {
            return Err("`scene.rolling_amplitude_m` is too large for `scene.rolling_wavelength_m`: the ground must stay gently rolling (slopes under about 10°)".into());
        }
        nonneg("scene.flat_radius_m", sc.flat_radius_m)?;
        nonneg("scene.crown_density_per_m", sc.crown_density_per_m)?;
        at_most(
            "scene.crown_density_per_m",
            sc.crown_density_per_m,
            limits::CROWN_DENSITY_PER_M,
            " hits per metre",
        )?;
        for (key, v, max) in [
            ("scene.buildings", sc.buildings, limits::BUILDINGS),
            ("scene.trees", sc.trees, limits::TREES),
            ("scene.ramps", sc.ramps, limits::RAMPS),
            ("scene.embankments", sc.embankments, limits::RAMPS),
            (
                "output.control_points",
                self.output.control_points,
                limits::CONTROL_POINTS,
            ),
        ] {
            at_most(key, v as f64, max as f64, "")?;
        }
        let [a, b] = sc.roof_slope_deg;
        if !(a.is_finite() && b.is_finite() && 0.0 < a && a <= b && b < 60.0) {
            return Err(format!(
                "`scene.roof_slope_deg` must be [min, max] with 0 < min ≤ max < 60, found [{a}, {b}]"
            ));
        }
        finite("flight.course_deg", &[f.course_deg])?;
        if f.strips == 0 {
            return Err("`flight.strips` must be at least 1".into());
        }
        if !(0.0..0.95).contains(&f.side_overlap) {
            return Err(format!(
                "`flight.side_overlap` must lie in [0, 0.95), found {}",
                f.side_overlap
            ));
        }
        pos("flight.height_agl_m", f.height_agl_m)?;
        pos("flight.second_height_agl_m", f.second_height_agl_m)?;
        pos("flight.length_m", f.length_m)?;
        if f.length_m > 100_000.0 {
            return Err(format!(
                "`flight.length_m` must be at most 100000 m (one strip's trajectory is held in memory), found {}",
                f.length_m
            ));
        }
        pos("flight.speed_m_s", f.speed_m_s)?;
        let strips = f
            .strips
            .saturating_add(f.cross_strips)
            .saturating_add(f.second_height_strips);
        if strips > limits::STRIPS {
            return Err(format!(
                "`flight.strips` + `flight.cross_strips` + `flight.second_height_strips` = {strips}: at most {} strips",
                limits::STRIPS
            ));
        }
        let duration = f.length_m / f.speed_m_s;
        if duration > limits::STRIP_DURATION_S {
            return Err(format!(
                "`flight.length_m` / `flight.speed_m_s` = {} m / {} m/s = {duration:.0} s per strip: at most {} s (the trajectory is held in memory)",
                f.length_m,
                f.speed_m_s,
                limits::STRIP_DURATION_S
            ));
        }
        if !(50.0..=1000.0).contains(&f.trajectory_rate_hz) {
            return Err(format!(
                "`flight.trajectory_rate_hz` must lie in [50, 1000] (MODEL.md §4), found {}",
                f.trajectory_rate_hz
            ));
        }
        nonneg("flight.start_time_s", f.start_time_s)?;
        nonneg("flight.turn_s", f.turn_s)?;
        finite(
            "flight.crab_deg / wander_deg / *_amplitude_deg",
            &[
                f.crab_deg,
                f.wander_deg,
                f.roll_amplitude_deg,
                f.pitch_amplitude_deg,
            ],
        )?;
        if f.roll_amplitude_deg.abs() > 10.0 || f.pitch_amplitude_deg.abs() > 10.0 {
            return Err("`flight.roll_amplitude_deg` and `flight.pitch_amplitude_deg` must be at most 10° (survey flight)".into());
        }
        pos("flight.attitude_period_s", f.attitude_period_s)?;
        pos("scanner.pulse_rate_hz", k.pulse_rate_hz)?;
        at_most(
            "scanner.pulse_rate_hz",
            k.pulse_rate_hz,
            limits::PULSE_RATE_HZ,
            " Hz",
        )?;
        let per_strip = k.pulse_rate_hz * duration;
        if per_strip > limits::PULSES_PER_STRIP {
            return Err(format!(
                "`scanner.pulse_rate_hz` × strip duration (`flight.length_m` / `flight.speed_m_s` = {duration:.1} s) = {} × {duration:.1} = {per_strip:.3e} pulses per strip: at most {:.0e} (lower the pulse rate or shorten the strips)",
                k.pulse_rate_hz,
                limits::PULSES_PER_STRIP
            ));
        }
        if per_strip * strips as f64 > limits::PULSES_PER_BLOCK {
            return Err(format!(
                "{strips} strips × {per_strip:.3e} pulses (`scanner.pulse_rate_hz` × `flight.length_m` / `flight.speed_m_s`) = {:.3e} pulses in the block: at most {:.0e}",
                per_strip * strips as f64,
                limits::PULSES_PER_BLOCK
            ));
        }
        pos("scanner.scan_rate_hz", k.scan_rate_hz)?;
        if !(k.fov_deg > 0.0 && k.fov_deg <= 90.0) {
            return Err(format!(
                "`scanner.fov_deg` must lie in (0, 90], found {}",
                k.fov_deg
            ));
        }
        pos("scanner.angle_factor", k.angle_factor)?;
        if !(1..=15).contains(&k.max_returns) {
            return Err(format!(
                "`scanner.max_returns` must lie in 1..=15, found {}",
                k.max_returns
            ));
        }
        nonneg("scanner.min_return_separation_m", k.min_return_separation_m)?;
        for (key, v) in [
            ("errors.nominal_boresight_deg", &e.nominal_boresight_deg[..]),
            ("errors.nominal_lever_arm_m", &e.nominal_lever_arm_m[..]),
            ("errors.boresight_deg", &e.boresight_deg[..]),
            ("errors.lever_arm_m", &e.lever_arm_m[..]),
            ("errors.range_offset_m", &[e.range_offset_m][..]),
            (
                "errors.scan_angle_offset_deg",
                &[e.scan_angle_offset_deg][..],
            ),
            ("errors.scan_angle_scale", &[e.scan_angle_scale][..]),
        ] {
            finite(key, v)?;
        }
        for (key, v) in [
            ("errors.strip_position_m", e.strip_position_m),
            ("errors.strip_attitude_deg", e.strip_attitude_deg),
            (
                "errors.strip_position_drift_m_s",
                e.strip_position_drift_m_s,
            ),
            (
                "errors.strip_attitude_drift_deg_s",
                e.strip_attitude_drift_deg_s,
            ),
            ("noise.position_m", n.position_m),
            ("noise.attitude_deg", n.attitude_deg),
        ] {
            for x in v {
                nonneg(key, x)?;
            }
        }
        nonneg("noise.range_m", n.range_m)?;
        nonneg("noise.range_ppm", n.range_ppm)?;
        nonneg("noise.scan_angle_deg", n.scan_angle_deg)?;
        nonneg("noise.correlation_time_s", n.correlation_time_s)?;
        nonneg("output.control_sigma_m", self.output.control_sigma_m)?;
        let crs: crate::crs::Crs = self
            .output
            .crs
            .parse()
            .map_err(|e| format!("`output.crs`: {e}"))?;
        if !crs.is_metric_projected() {
            return Err(format!(
                "`output.crs` must be a projected CRS in metres (utm, EPSG:2154, ...; control \
                 and planes are written in it), not {}",
                crs.name()
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_validate_and_round_trip() {
        for p in PRESETS {
            let c = SimConfig::preset(p).unwrap();
            c.validate().unwrap();
            assert_eq!(SimConfig::from_toml(&c.to_toml()).unwrap(), c, "{p}");
        }
        assert!(SimConfig::preset("nope").is_err());
    }

    #[test]
    fn documented_example_is_the_block6_preset() {
        let text = include_str!("../../fixtures/sim.toml");
        assert_eq!(
            SimConfig::from_toml(text).unwrap(),
            SimConfig::preset("block6").unwrap()
        );
    }

    #[test]
    fn bad_keys_and_values_are_named() {
        let err = SimConfig::from_toml("[scanner]\npulse_rate = 5\n").unwrap_err();
        assert!(err.contains("pulse_rate"), "{err}");
        let err = SimConfig::from_toml("[flight]\nside_overlap = 1.5\n").unwrap_err();
        assert!(err.contains("flight.side_overlap"), "{err}");
        let err = SimConfig::from_toml("[scanner]\npattern = \"zigzag\"\n").unwrap_err();
        assert!(err.contains("zigzag") || err.contains("pattern"), "{err}");
        let err = SimConfig::from_toml("[output]\ncrs = \"ecef\"\n").unwrap_err();
        assert!(err.contains("output.crs"), "{err}");
    }
}
