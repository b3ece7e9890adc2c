//! A straight, level flight line over the ellipsoid surface (h = 0), scanned by an oscillating
//! mirror with a triangular pattern.

use crate::frames::{Vec3, WGS84_A, WGS84_F, geodetic_to_ecef, radii_of_curvature};
use crate::observations::Pulse;
use crate::sensor::{Sensor, body_to_ecef};
use crate::trajectory::sbet::SbetRecord;

/// The flight line and scanner settings.
#[derive(Debug, Clone)]
pub struct FlatLine {
    /// Start (radians) and flying height above the ellipsoid (m).
    pub lat0: f64,
    pub lon0: f64,
    pub height: f64,
    /// True heading and SBET wander angle (rad); constant roll and pitch (rad).
    pub heading: f64,
    pub wander: f64,
    pub roll: f64,
    pub pitch: f64,
    /// Ground speed (m/s), trajectory rate (Hz), GPS start time (s), duration (s).
    pub speed: f64,
    pub trajectory_rate: f64,
    pub t0: f64,
    pub seconds: f64,
    /// Pulse rate (Hz), scan rate (lines/s, one line = one sweep), recorded half-amplitude (rad).
    pub pulse_rate: f64,
    pub scan_rate: f64,
    pub half_amplitude: f64,
}

impl FlatLine {
    /// A typical line: 1500 m above the ellipsoid at 45°N 9°E, 70 m/s, 200 Hz trajectory,
    /// 400 kHz pulses, 50 Hz scan, ±10° recorded (±20° beam with a mirror).
    pub fn typical(seconds: f64) -> FlatLine {
        FlatLine {
            lat0: 45f64.to_radians(),
            lon0: 9f64.to_radians(),
            height: 1500.0,
            heading: 37f64.to_radians(),
            wander: 12f64.to_radians(),
            roll: 0.0,
            pitch: 0.0,
            speed: 70.0,
            trajectory_rate: 200.0,
            t0: 300_000.0,
            seconds,
            pulse_rate: 400_000.0,
            scan_rate: 50.0,
            half_amplitude: 10f64.to_radians(),
        }
    }

    /// Number of pulses.
    pub fn pulse_count(&self) -> u64 {
        (self.seconds * self.pulse_rate).floor() as u64
    }

    /// Trajectory epochs: a constant-heading line stepped on the ellipsoid, plus 1 s margin at
    /// each end so every pulse lies inside the span.
    pub fn trajectory(&self) -> Vec<SbetRecord> {
        let dt = 1.0 / self.trajectory_rate;
        let n = ((self.seconds + 2.0) * self.trajectory_rate).ceil() as usize + 1;
        let (mut lat, mut lon) = (self.lat0, self.lon0);
        // Walk back one second for the leading margin.
        let back = |lat: f64| radii_of_curvature(lat);
        let (rn, rm) = back(lat);
        lat -= self.speed * self.heading.cos() / (rm + self.height);
        lon -= self.speed * self.heading.sin() / ((rn + self.height) * lat.cos());
        let mut out = Vec::with_capacity(n);
        for i in 0..n {
            out.push(SbetRecord {
                time: self.t0 - 1.0 + i as f64 * dt,
                latitude: lat,
                longitude: lon,
                height: self.height,
                velocity_x: self.speed * self.heading.sin(),
                velocity_y: self.speed * self.heading.cos(),
                velocity_z: 0.0,
                roll: self.roll,
                pitch: self.pitch,
                platform_heading: self.heading + self.wander,
                wander: self.wander,
                acceleration_x: 0.0,
                acceleration_y: 0.0,
                acceleration_z: 0.0,
                angular_rate_x: 0.0,
                angular_rate_y: 0.0,
                angular_rate_z: 0.0,
            });
            let (rn, rm) = radii_of_curvature(lat);
            lat += self.speed * dt * self.heading.cos() / (rm + self.height);
            lon += self.speed * dt * self.heading.sin() / ((rn + self.height) * lat.cos());
        }
        out
    }

    /// The recorded scan angle at time `t` after the start (triangular sweep, rad).
    pub fn recorded_angle(&self, t: f64) -> f64 {
        let phase = (t * self.scan_rate * 0.5).fract(); // one period = two sweeps
        let tri = if phase < 0.5 {
            4.0 * phase - 1.0
        } else {
            3.0 - 4.0 * phase
        };
        tri * self.half_amplitude
    }

    /// Pulses `first..first + count`, with exact ranges to the ellipsoid for `sensor` and the
    /// trajectory `epochs` (as [`FlatLine::trajectory`] made them; interpolated linearly in
    /// ECEF like the georeferencer).
    pub fn pulses(
        &self,
        sensor: &Sensor,
        epochs: &[SbetRecord],
        first: u64,
        count: u64,
    ) -> Vec<Pulse> {
        let model = sensor.model();
        let dt = 1.0 / self.trajectory_rate;
        let t_first = epochs[0].time;
        (first..first + count)
            .map(|i| {
                let t_rel = i as f64 / self.pulse_rate;
                let t = self.t0 + t_rel;
                let recorded = self.recorded_angle(t_rel);
                let j = (((t - t_first) / dt).floor() as usize).min(epochs.len() - 2);
                let (a, b) = (&epochs[j], &epochs[j + 1]);
                let u = (t - a.time) / (b.time - a.time);
                let xa = geodetic_to_ecef(a.latitude, a.longitude, a.height);
                let xb = geodetic_to_ecef(b.latitude, b.longitude, b.height);
                let x_ref = xa + u * (xb - xa);
                let lat = a.latitude + u * (b.latitude - a.latitude);
                let lon = a.longitude + u * (b.longitude - a.longitude);
                let ang = [lat, lon, self.roll, self.pitch, self.heading];
                let (sin, cos) = (ang.map(f64::sin), ang.map(f64::cos));
                // Origin and direction of the beam for a unit range.
                let origin = x_ref
                    + body_to_ecef(
                        model.body_vector(-sensor.range_offset, recorded),
                        &sin,
                        &cos,
                    );
                let tip = x_ref
                    + body_to_ecef(
                        model.body_vector(1.0 - sensor.range_offset, recorded),
                        &sin,
                        &cos,
                    );
                let range = ray_to_ellipsoid(origin, tip - origin);
                Pulse {
                    time: t,
                    range: range - sensor.range_offset,
                    scan_angle_deg: recorded.to_degrees(),
                    along_track_deg: 0.0,
                    return_number: 1,
                    number_of_returns: 1,
                    intensity: (200.0 * (1.0 - recorded.abs())) as u16,
                }
            })
            .collect()
    }
}

/// Distance along the unit vector `d` from `o` to the nearest WGS84 ellipsoid intersection.
pub fn ray_to_ellipsoid(o: Vec3, d: Vec3) -> f64 {
    let b = WGS84_A * (1.0 - WGS84_F);
    let w = Vec3::new(1.0 / WGS84_A, 1.0 / WGS84_A, 1.0 / b);
    let (os, ds) = (o.component_mul(&w), d.component_mul(&w));
    let (qa, qb, qc) = (ds.dot(&ds), 2.0 * os.dot(&ds), os.dot(&os) - 1.0);
    (-qb - (qb * qb - 4.0 * qa * qc).sqrt()) / (2.0 * qa)
}
