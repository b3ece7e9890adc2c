//! Plausibility limits: the values a surveyor would call impossible for an airborne laser
//! scanner, so that a file in the wrong unit (degrees where radians belong, millimetres where
//! metres belong) or a corrupt record is refused (exit 2) instead of giving points metres off.
//!
//! Every limit has a default fit for crewed and uncrewed airborne surveys and can be changed in
//! the sensor file's `[limits]` table for the rare legitimate case (a helicopter banking 70°, a
//! 12 km range). The table is optional; a sensor file written by rigor keeps it.

use serde::{Deserialize, Serialize};

/// The `[limits]` table of the sensor file. Angles in degrees, as everywhere in the file.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct Limits {
    /// Largest length of the lever arm (m): the trajectory reference point sits within a few
    /// metres of the scanner on any aircraft; 120 is a lever arm in millimetres.
    pub max_lever_arm_m: f64,
    /// Largest measured range (m): beyond any airborne scanner's reach.
    pub max_range_m: f64,
    /// Largest beam angle from the scanner's nadir, |k (Θ + ΔΘ)(1 + Δs)| (°).
    pub max_beam_angle_deg: f64,
    /// A strip of at least [`Limits::SWATH_MIN_RETURNS`] returns must reach this beam angle
    /// (°) somewhere: a swath narrower than that is scan angles in radians. 0 turns the check
    /// off (a profiler).
    pub min_swath_half_angle_deg: f64,
    /// Largest |roll| (°) of the trajectory.
    pub max_roll_deg: f64,
    /// Largest |pitch| (°) of the trajectory.
    pub max_pitch_deg: f64,
    /// Largest roll, pitch or heading rate between epochs (°/s).
    pub max_angular_rate_deg_s: f64,
    /// Largest speed between epochs (m/s).
    pub max_speed_m_s: f64,
    /// Largest angle (°) between the true heading and the course over ground while the
    /// aircraft moves faster than [`Limits::CRAB_MIN_SPEED_M_S`]: a crab angle beyond it is a
    /// heading in the wrong unit or convention (grid or magnetic heading, degrees read as
    /// radians).
    pub max_crab_angle_deg: f64,
    /// Ellipsoidal heights (m) of the trajectory must lie in [min_height_m, max_height_m].
    pub min_height_m: f64,
    pub max_height_m: f64,
    /// Longest interval between trajectory epochs (s) across which a pulse may be
    /// interpolated; `None`: [`Limits::GAP_EPOCHS`] times the median epoch interval.
    pub max_trajectory_gap_s: Option<f64>,
    /// Drop (count and report) the pulses inside a trajectory gap instead of refusing the
    /// strip. Never interpolated either way.
    pub skip_trajectory_gaps: bool,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_lever_arm_m: 5.0,
            max_range_m: 10_000.0,
            max_beam_angle_deg: 90.0,
            min_swath_half_angle_deg: 1.0,
            max_roll_deg: 60.0,
            max_pitch_deg: 45.0,
            max_angular_rate_deg_s: 100.0,
            max_speed_m_s: 350.0,
            max_crab_angle_deg: 25.0,
            min_height_m: -1_000.0,
            max_height_m: 20_000.0,
            max_trajectory_gap_s: None,
            skip_trajectory_gaps: false,
        }
    }
}

impl Limits {
    /// The swath check needs this many returns (a short test file may all lie near nadir).
    pub const SWATH_MIN_RETURNS: u64 = 10_000;
    /// The crab-angle check applies above this speed (m/s), over baselines of at least
    /// [`Limits::COURSE_BASELINE_S`], so hovering, taxiing and GNSS noise do not count.
    pub const CRAB_MIN_SPEED_M_S: f64 = 20.0;
    pub const COURSE_BASELINE_S: f64 = 1.0;
    /// Default gap: this many median epoch intervals.
    pub const GAP_EPOCHS: f64 = 5.0;

    /// Checks the limits themselves: positive, finite, ordered.
    pub fn validate(&self) -> std::result::Result<(), String> {
        let positive = [
            ("limits.max_lever_arm_m", self.max_lever_arm_m),
            ("limits.max_range_m", self.max_range_m),
            ("limits.max_beam_angle_deg", self.max_beam_angle_deg),
            ("limits.max_roll_deg", self.max_roll_deg),
            ("limits.max_pitch_deg", self.max_pitch_deg),
            ("limits.max_angular_rate_deg_s", self.max_angular_rate_deg_s),
            ("limits.max_speed_m_s", self.max_speed_m_s),
            ("limits.max_crab_angle_deg", self.max_crab_angle_deg),
        ];
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("`{key}` must be a positive number, found {v}"));
            }
        }
        if !(self.min_swath_half_angle_deg.is_finite() && self.min_swath_half_angle_deg >= 0.0) {
            return Err(format!(
                "`limits.min_swath_half_angle_deg` must be ≥ 0 (0 turns the check off), found {}",
                self.min_swath_half_angle_deg
            ));
        }
        if !(self.min_height_m.is_finite()
            && self.max_height_m.is_finite()
            && self.min_height_m < self.max_height_m)
        {
            return Err(format!(
                "`limits.min_height_m` ({}) must be below `limits.max_height_m` ({}), both finite",
                self.min_height_m, self.max_height_m
            ));
        }
        if let Some(g) = self.max_trajectory_gap_s
            && !(g.is_finite() && g > 0.0)
        {
            return Err(format!(
                "`limits.max_trajectory_gap_s` must be a positive number of seconds, found {g}"
            ));
        }
        Ok(())
    }

    /// Whether every limit has its default (then a written sensor file leaves `[limits]` out).
    pub fn is_default(&self) -> bool {
        *self == Limits::default()
    }
}

/// The valid name nearest to `name` (edit distance at most a third of its length, at least 2),
/// for "did you mean" in messages about typos.
pub fn nearest<'a>(name: &str, valid: impl IntoIterator<Item = &'a str>) -> Option<&'a str> {
    let name = name.to_ascii_lowercase();
    let budget = (name.chars().count() / 3).max(2);
    valid
        .into_iter()
        .map(|v| (edit_distance(&name, &v.to_ascii_lowercase()), v))
        .filter(|(d, _)| *d <= budget)
        .min_by_key(|(d, _)| *d)
        .map(|(_, v)| v)
}

/// Levenshtein distance with adjacent transpositions counted once (optimal string alignment).
fn edit_distance(a: &str, b: &str) -> usize {
    let a: Vec<char> = a.chars().collect();
    let b: Vec<char> = b.chars().collect();
    let mut d = vec![vec![0usize; b.len() + 1]; a.len() + 1];
    for (i, row) in d.iter_mut().enumerate() {
        row[0] = i;
    }
    for (j, cell) in d[0].iter_mut().enumerate() {
        *cell = j;
    }
    for i in 1..=a.len() {
        for j in 1..=b.len() {
            let cost = usize::from(a[i - 1] != b[j - 1]);
            let mut v = (d[i - 1][j] + 1)
                .min(d[i][j - 1] + 1)
                .min(d[i - 1][j - 1] + cost);
            if i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1] {
                v = v.min(d[i - 2][j - 2] + 1);
            }
            d[i][j] = v;
        }
    }
    d[a.len()][b.len()]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn typos_find_their_parameter_and_nonsense_finds_none() {
        let valid = [
            "scan_angle_offset",
            "boresight_x",
            "boresight_y",
            "strip_down",
        ];
        assert_eq!(nearest("boresigth_y", valid), Some("boresight_y"));
        assert_eq!(nearest("Boresight_Y", valid), Some("boresight_y"));
        assert_eq!(nearest("strp_down", valid), Some("strip_down"));
        assert_eq!(nearest("temperature", valid), None);
        assert_eq!(edit_distance("abc", "acb"), 1);
        assert_eq!(edit_distance("", "abc"), 3);
    }

    #[test]
    fn defaults_are_valid_and_bad_limits_are_named() {
        assert!(Limits::default().validate().is_ok());
        let bad = Limits {
            max_range_m: -1.0,
            ..Limits::default()
        };
        assert!(bad.validate().unwrap_err().contains("max_range_m"));
        let bad = Limits {
            min_height_m: 100.0,
            max_height_m: 0.0,
            ..Limits::default()
        };
        assert!(bad.validate().unwrap_err().contains("min_height_m"));
    }
}
