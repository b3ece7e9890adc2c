//! Is this a trajectory an aircraft can fly? The checks a surveyor makes before trusting an
//! SBET: heights, attitudes and their rates, speed, heading against the course over ground,
//! and gaps between epochs. Attitudes in degrees where radians belong (or the reverse), a
//! grid or magnetic heading, a corrupt record or an outage show up here as values no aircraft
//! produces, and the file is refused (exit 2) instead of giving points metres off.
//!
//! The limits are the sensor file's `[limits]` ([`crate::limits::Limits`]). Rates and speed
//! are taken over baselines of at least [`RATE_BASELINE_S`] so that the noise of a 200 Hz SBET
//! (or the per-pulse poses of a CSD) does not count as motion.

use std::f64::consts::{PI, TAU};
use std::path::Path;

use super::{TimeWindow, Trajectory};
use crate::frames::Vec3;
use crate::frames::geodetic_to_ecef;
use crate::limits::Limits;
use crate::{Error, Result};

/// Shortest baseline (s) for rates and speed.
pub const RATE_BASELINE_S: f64 = 0.1;

/// The intervals between epochs too long to interpolate across (start, end; s), sorted.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Gaps {
    pub spans: Vec<(f64, f64)>,
    /// The longest interval (s) interpolated across.
    pub max_gap_s: f64,
}

impl Gaps {
    /// The gap holding `t` (strictly inside it), if any.
    #[inline]
    pub fn containing(&self, t: f64) -> Option<(f64, f64)> {
        if self.spans.is_empty() {
            return None;
        }
        let i = self.spans.partition_point(|&(a, _)| a < t);
        let g = *self.spans.get(i.checked_sub(1)?)?;
        (t > g.0 && t < g.1).then_some(g)
    }
}

/// `a` in (−π, π].
fn wrap(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(TAU) - PI;
    if w == -PI { PI } else { w }
}

/// [`Trajectory::load`] and [`check`]: the one way a trajectory file is read for
/// georeferencing, so that no path skips the checks. Returns the trajectory and its gaps.
pub fn load_checked(
    path: &Path,
    accuracy: Option<&Path>,
    window: Option<TimeWindow>,
    limits: &Limits,
) -> Result<(Trajectory, Gaps)> {
    let t = Trajectory::load(path, accuracy, window)?;
    let gaps = check(path, &t, limits, super::is_csv(path))?;
    Ok((t, gaps))
}

/// Checks `t` (read from `path`) against `limits`; returns its gaps. `degrees_in_file` says
/// how the file holds angles, for the message (SBET: radians; CSV: degrees).
pub fn check(path: &Path, t: &Trajectory, limits: &Limits, degrees_in_file: bool) -> Result<Gaps> {
    let n = t.common_len();
    let shown = |rad: f64| {
        if degrees_in_file {
            format!("{:.4}° in the file", rad.to_degrees())
        } else {
            format!("{rad:.6} rad in the file, {:.2}°", rad.to_degrees())
        }
    };
    let unit_hint = if degrees_in_file {
        "a CSV trajectory holds degrees; radians read as degrees, or a corrupt line, look like this"
    } else {
        "an SBET holds radians; degrees read as radians, or a corrupt record, look like this"
    };
    let at = |i: usize, field: &str, message: String| {
        Err(Error::file(
            path,
            format!("epoch at {} s, field '{field}': {message}", t.time[i]),
        ))
    };
    for i in 0..n {
        let h = t.height[i];
        if !(h >= limits.min_height_m && h <= limits.max_height_m) {
            return at(
                i,
                "height",
                format!(
                    "{h} m is outside [{}, {}] m (`[limits] min_height_m`, `max_height_m` of the sensor file): an ellipsoidal height in metres is expected; feet, or a corrupt record?",
                    limits.min_height_m, limits.max_height_m
                ),
            );
        }
        for (field, v, max) in [
            ("roll", t.roll[i], limits.max_roll_deg),
            ("pitch", t.pitch[i], limits.max_pitch_deg),
        ] {
            if wrap(v).to_degrees().abs() > max {
                return at(
                    i,
                    field,
                    format!(
                        "{} is beyond ±{max}° (`[limits] max_{field}_deg`): {unit_hint}",
                        shown(wrap(v))
                    ),
                );
            }
        }
    }
    let mut j = 0;
    for i in 0..n {
        j = j.max(i + 1);
        while j < n && t.time[j] - t.time[i] < RATE_BASELINE_S {
            j += 1;
        }
        if j >= n {
            break;
        }
        let dt = t.time[j] - t.time[i];
        for (field, a, b) in [
            ("roll", t.roll[i], t.roll[j]),
            ("pitch", t.pitch[i], t.pitch[j]),
            ("heading", t.heading[i], t.heading[j]),
        ] {
            let rate = wrap(b - a).to_degrees().abs() / dt;
            if rate > limits.max_angular_rate_deg_s {
                return at(
                    i,
                    field,
                    format!(
                        "changes by {} in {dt:.3} s, {rate:.1}°/s, faster than any aircraft turns (±{}°/s, `[limits] max_angular_rate_deg_s`): {unit_hint}",
                        shown(wrap(b - a)),
                        limits.max_angular_rate_deg_s
                    ),
                );
            }
        }
        let xi = geodetic_to_ecef(t.lat[i], t.lon[i], t.height[i]);
        let xj = geodetic_to_ecef(t.lat[j], t.lon[j], t.height[j]);
        let speed = (xj - xi).norm() / dt;
        if speed > limits.max_speed_m_s {
            return at(
                i,
                "latitude",
                format!(
                    "the position moves {:.1} m in {dt:.3} s to the epoch at {} s, {speed:.0} m/s, faster than {} m/s (`[limits] max_speed_m_s`): latitude and longitude must be radians in an SBET, degrees in a CSV; or a corrupt record",
                    (xj - xi).norm(),
                    t.time[j],
                    limits.max_speed_m_s
                ),
            );
        }
    }
    check_crab(path, t, n, limits, &shown)?;
    Ok(gaps_of(t, limits))
}

/// Heading against the course over ground, over baselines of [`Limits::COURSE_BASELINE_S`].
fn check_crab(
    path: &Path,
    t: &Trajectory,
    n: usize,
    limits: &Limits,
    shown: &dyn Fn(f64) -> String,
) -> Result<()> {
    let mut j = 0;
    for i in 0..n {
        j = j.max(i + 1);
        while j < n && t.time[j] - t.time[i] < Limits::COURSE_BASELINE_S {
            j += 1;
        }
        if j >= n {
            break;
        }
        let dt = t.time[j] - t.time[i];
        let (lat, lon) = (t.lat[i], t.lon[i]);
        let d: Vec3 = geodetic_to_ecef(t.lat[j], t.lon[j], t.height[j])
            - geodetic_to_ecef(lat, lon, t.height[i]);
        let (sl, cl, so, co) = (lat.sin(), lat.cos(), lon.sin(), lon.cos());
        let north = -sl * co * d.x - sl * so * d.y + cl * d.z;
        let east = -so * d.x + co * d.y;
        let ground_speed = north.hypot(east) / dt;
        if ground_speed < Limits::CRAB_MIN_SPEED_M_S {
            continue;
        }
        let course = east.atan2(north);
        let heading = t.heading[i] + 0.5 * wrap(t.heading[j] - t.heading[i]);
        let crab = wrap(heading - course).to_degrees();
        if crab.abs() > limits.max_crab_angle_deg {
            return Err(Error::file(
                path,
                format!(
                    "epoch at {} s, field 'heading': the true heading {} is {crab:.1}° from the course over ground {:.2}° at {ground_speed:.0} m/s; no aircraft crabs beyond ±{}° (`[limits] max_crab_angle_deg`): a heading in the wrong unit, a grid or magnetic heading, or a wrong wander angle?",
                    t.time[i],
                    shown(wrap(heading)),
                    course.to_degrees().rem_euclid(360.0),
                    limits.max_crab_angle_deg
                ),
            ));
        }
    }
    Ok(())
}

/// Intervals longer than the limit (or [`Limits::GAP_EPOCHS`] median intervals).
pub fn gaps_of(t: &Trajectory, limits: &Limits) -> Gaps {
    let n = t.common_len();
    let mut dts: Vec<f64> = t.time[..n].windows(2).map(|w| w[1] - w[0]).collect();
    let max_gap_s = match limits.max_trajectory_gap_s {
        Some(g) => g,
        None if dts.is_empty() => f64::INFINITY,
        None => {
            let mid = dts.len() / 2;
            let (_, median, _) = dts.select_nth_unstable_by(mid, f64::total_cmp);
            Limits::GAP_EPOCHS * *median
        }
    };
    dts.clear();
    let spans = t.time[..n]
        .windows(2)
        .filter(|w| w[1] - w[0] > max_gap_s)
        .map(|w| (w[0], w[1]))
        .collect();
    Gaps { spans, max_gap_s }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A straight flight north-east at 60 m/s, 50 Hz, heading = course.
    fn flight(seconds: f64) -> Trajectory {
        let n = (seconds * 50.0) as usize;
        let heading = 45f64.to_radians();
        let mut t = Trajectory::default();
        let r = 6.38e6;
        for i in 0..n {
            let s = i as f64 / 50.0;
            let d = 60.0 * s;
            let lat = 0.9 + d * heading.cos() / r;
            t.time.push(1000.0 + s);
            t.lat.push(lat);
            t.lon.push(0.2 + d * heading.sin() / (r * lat.cos()));
            t.height.push(1000.0);
            t.roll.push(0.01 * (s * 0.5).sin());
            t.pitch.push(0.03);
            t.heading.push(heading);
        }
        t
    }

    fn message(t: &Trajectory) -> String {
        check(Path::new("L01.out"), t, &Limits::default(), false)
            .map(|_| "accepted".to_string())
            .unwrap_or_else(|e| e.to_string())
    }

    #[test]
    fn a_flyable_trajectory_passes_and_each_impossible_one_names_its_field() {
        let good = flight(20.0);
        let gaps = check(Path::new("L01.out"), &good, &Limits::default(), false).unwrap();
        assert!(gaps.spans.is_empty());
        assert!((gaps.max_gap_s - 0.1).abs() < 1e-9);

        // Attitudes in degrees where radians belong: pitch 1.72 "rad".
        let mut t = good.clone();
        t.pitch.iter_mut().for_each(|p| *p = p.to_degrees());
        assert!(message(&t).contains("'pitch'"), "{}", message(&t));
        // A roll whose magnitude is possible (±0.5 "rad", 29°) but whose rate is not.
        let mut t = good.clone();
        t.roll = (0..t.len())
            .map(|i| 0.5 * (i as f64 / 50.0 * 5.0).sin())
            .collect();
        let m = message(&t);
        assert!(m.contains("'roll'") && m.contains("°/s"), "{m}");
        // A heading 90° off the course.
        let mut t = good.clone();
        t.heading.iter_mut().for_each(|h| *h += 90f64.to_radians());
        assert!(message(&t).contains("crabs"), "{}", message(&t));
        // Heights in feet beyond the limit, or a corrupt record.
        let mut t = good.clone();
        t.height[300] = 1e12;
        assert!(message(&t).contains("'height'"), "{}", message(&t));
        // A position jump.
        let mut t = good.clone();
        t.lat[400] += 1e-3;
        assert!(message(&t).contains("m/s"), "{}", message(&t));
    }

    #[test]
    fn gaps_longer_than_five_epochs_are_found_and_located() {
        let mut t = flight(20.0);
        // Cut 5 s out of the middle (epochs 500..750).
        for col in [
            &mut t.time,
            &mut t.lat,
            &mut t.lon,
            &mut t.height,
            &mut t.roll,
            &mut t.pitch,
            &mut t.heading,
        ] {
            col.drain(500..750);
        }
        let g = check(Path::new("L01.out"), &t, &Limits::default(), false).unwrap();
        assert_eq!(g.spans.len(), 1);
        let (a, b) = g.spans[0];
        assert!(
            (a - 1009.98).abs() < 1e-9 && (b - 1015.0).abs() < 1e-9,
            "{a} {b}"
        );
        assert_eq!(g.containing(1012.0), Some((a, b)));
        assert_eq!(g.containing(1009.0), None);
        assert_eq!(g.containing(1015.5), None);
        let wide = Limits {
            max_trajectory_gap_s: Some(6.0),
            ..Limits::default()
        };
        assert!(
            check(Path::new("x"), &t, &wide, false)
                .unwrap()
                .spans
                .is_empty()
        );
    }
}
