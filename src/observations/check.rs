//! The checks every observation record passes as it is read: finite fields, a positive range,
//! time order, and, once the sensor is known, its limits (MODEL.md's ranges and beam angles
//! that an airborne scanner can produce; see [`crate::limits`]).

use std::path::Path;

use super::Pulse;
use crate::sensor::Sensor;
use crate::{Error, Result};

/// What the sensor allows: the range and the beam angle |k (Θ + ΔΘ)(1 + Δs)|.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorBounds {
    pub max_range_m: f64,
    pub max_beam_angle_deg: f64,
    /// k, ΔΘ (recorded degrees), Δs: the beam angle of a recorded angle.
    pub angle_factor: f64,
    pub scan_angle_offset_deg: f64,
    pub scan_angle_scale: f64,
}

impl SensorBounds {
    pub fn of(sensor: &Sensor) -> SensorBounds {
        SensorBounds {
            max_range_m: sensor.limits.max_range_m,
            max_beam_angle_deg: sensor.limits.max_beam_angle_deg,
            angle_factor: sensor.angle_factor,
            scan_angle_offset_deg: sensor.scan_angle_offset.to_degrees(),
            scan_angle_scale: sensor.scan_angle_scale,
        }
    }

    /// The beam angle (°) of a recorded scan angle (°).
    pub fn beam_angle_deg(&self, recorded_deg: f64) -> f64 {
        self.angle_factor
            * (recorded_deg + self.scan_angle_offset_deg)
            * (1.0 + self.scan_angle_scale)
    }
}

/// Checks records in file order; keeps the previous record for the order check.
#[derive(Debug, Clone, Default)]
pub struct PulseCheck {
    bounds: Option<SensorBounds>,
    previous: Option<Pulse>,
}

impl PulseCheck {
    /// The checks that need the sensor too.
    pub fn with_sensor(sensor: &Sensor) -> PulseCheck {
        PulseCheck {
            bounds: Some(SensorBounds::of(sensor)),
            previous: None,
        }
    }

    /// Checks one record (`record`: 1-based record or line number, as the reader counts).
    pub fn pulse(&mut self, path: &Path, record: u64, p: &Pulse) -> Result<()> {
        let bad = |field: &str, message: String| Err(Error::record(path, record, field, message));
        if !p.time.is_finite() {
            return bad("time", format!("{} is not a finite number", p.time));
        }
        if !(p.range.is_finite() && p.range > 0.0) {
            return bad(
                "range",
                format!(
                    "{} m is not a measured range: expected a finite number > 0 (m); a record without an echo does not belong in the file",
                    p.range
                ),
            );
        }
        if !(p.scan_angle_deg.is_finite() && p.scan_angle_deg.abs() <= 360.0) {
            return bad(
                "scan_angle",
                format!(
                    "{} is not a scan angle: expected degrees within ±360",
                    p.scan_angle_deg
                ),
            );
        }
        if let Some(b) = &self.bounds {
            if p.range > b.max_range_m {
                return bad(
                    "range",
                    format!(
                        "{} m is beyond the sensor's reach ({} m, `[limits] max_range_m` of the sensor file): a range in millimetres or a corrupt record?",
                        p.range, b.max_range_m
                    ),
                );
            }
            let beam = b.beam_angle_deg(p.scan_angle_deg);
            if beam.abs() > b.max_beam_angle_deg {
                return bad(
                    "scan_angle",
                    format!(
                        "recorded {}° makes a beam angle of {beam:.2}° (k = {}), beyond ±{}° (`[limits] max_beam_angle_deg`): check the angle's unit and the sensor's angle_factor",
                        p.scan_angle_deg, b.angle_factor, b.max_beam_angle_deg
                    ),
                );
            }
        }
        if let Some(prev) = &self.previous {
            if p.time < prev.time {
                return bad(
                    "time",
                    format!(
                        "{} s is before the previous record's {} s: observations must be in time order; sort the file by time",
                        p.time, prev.time
                    ),
                );
            }
            if p.time == prev.time
                && p.range == prev.range
                && p.scan_angle_deg == prev.scan_angle_deg
                && p.return_number == prev.return_number
            {
                return bad(
                    "time",
                    format!(
                        "repeats the previous record ({} s, {} m, {}°): a duplicated record; remove the copy",
                        p.time, p.range, p.scan_angle_deg
                    ),
                );
            }
        }
        self.previous = Some(*p);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pulse(time: f64, range: f64, angle: f64) -> Pulse {
        Pulse {
            time,
            range,
            scan_angle_deg: angle,
            return_number: 1,
            number_of_returns: 1,
            ..Default::default()
        }
    }

    #[test]
    fn order_range_and_sensor_limits_are_checked_with_the_record_named() {
        let path = Path::new("L01.obs");
        let mut c = PulseCheck::default();
        c.pulse(path, 2, &pulse(10.0, 500.0, 5.0)).unwrap();
        // A second return of the same pulse: same time, another range.
        c.pulse(path, 3, &pulse(10.0, 501.0, 5.0)).unwrap();
        let e = c.pulse(path, 4, &pulse(10.0, 501.0, 5.0)).unwrap_err();
        assert!(e.to_string().contains("record 4") && e.to_string().contains("duplicated"));
        let e = c.pulse(path, 5, &pulse(9.0, 501.0, 5.0)).unwrap_err();
        assert!(e.to_string().contains("time order"), "{e}");
        let e = c.pulse(path, 6, &pulse(11.0, 0.0, 5.0)).unwrap_err();
        assert!(e.to_string().contains("'range'"), "{e}");

        let sensor = Sensor::from_toml("[scanner]\nangle_factor = 2.0\n").unwrap();
        let mut c = PulseCheck::with_sensor(&sensor);
        c.pulse(path, 2, &pulse(10.0, 9_999.0, 44.9)).unwrap();
        let e = c.pulse(path, 3, &pulse(11.0, 10_001.0, 5.0)).unwrap_err();
        assert!(e.to_string().contains("max_range_m"), "{e}");
        // 46° recorded × k = 2 is 92° from nadir.
        let e = c.pulse(path, 4, &pulse(12.0, 500.0, 46.0)).unwrap_err();
        assert!(e.to_string().contains("max_beam_angle_deg"), "{e}");
    }
}
