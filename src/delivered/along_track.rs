//! What the recovered along-track angles ψ of a strip say (MODEL.md §8). For a line scanner
//! processed with the calibration given, ψ is zero up to the points' quantisation; a systematic
//! ψ shows that the calibration given is not the one the points were made with, and a pattern
//! that repeats every few scan lines is a polygon scanner's facets. The summary keeps both in
//! view: mean and spread, means per scan-angle band, and per-scan-line means grouped by the
//! line's index modulo 1…8 (the grouping that explains most of the line-to-line variance is the
//! facet count).
//!
//! Scan lines are found in file order from the recorded angle: a line ends where the sweep
//! turns (an oscillating mirror) or jumps back by more than half the swath seen so far (a
//! polygon). Returns of one pulse share their angle and do not split a line.

use serde::Serialize;

/// Largest facet period tried.
const MAX_PERIOD: usize = 8;
/// Width of a scan-angle band (degrees of beam angle θ).
const BAND_DEG: f64 = 5.0;
/// Bands cover θ in ±90°.
const BANDS: usize = 36;
/// Changes of θ below this (rad, 0.001°) do not count as a sweep step.
const STEP_DEADBAND: f64 = 2e-5;

/// Running sums of ψ over a strip, fed in file order.
#[derive(Debug, Clone)]
pub struct AlongTrackStats {
    n: u64,
    sum: f64,
    sum_sq: f64,
    min: f64,
    max: f64,
    bands: [(u64, f64); BANDS],
    // Scan lines.
    last_theta: Option<f64>,
    direction: f64,
    theta_min: f64,
    theta_max: f64,
    line: (u64, f64),
    lines: u64,
    line_sum: f64,
    line_sum_sq: f64,
    /// [period − 1][line index mod period] → (lines, Σ line means).
    groups: Vec<Vec<(u64, f64)>>,
}

impl Default for AlongTrackStats {
    fn default() -> Self {
        AlongTrackStats {
            n: 0,
            sum: 0.0,
            sum_sq: 0.0,
            min: f64::INFINITY,
            max: f64::NEG_INFINITY,
            bands: [(0, 0.0); BANDS],
            last_theta: None,
            direction: 0.0,
            theta_min: f64::INFINITY,
            theta_max: f64::NEG_INFINITY,
            line: (0, 0.0),
            lines: 0,
            line_sum: 0.0,
            line_sum_sq: 0.0,
            groups: (1..=MAX_PERIOD).map(|p| vec![(0, 0.0); p]).collect(),
        }
    }
}

/// The summary written to the JSON report and printed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AlongTrackSummary {
    pub points: u64,
    pub mean_deg: f64,
    pub std_deg: f64,
    pub min_deg: f64,
    pub max_deg: f64,
    /// (centre of the beam-angle band θ in degrees, points, mean ψ in degrees).
    pub by_scan_angle: Vec<(f64, u64, f64)>,
    pub scan_lines: u64,
    /// Spread (standard deviation) of the per-line mean ψ.
    pub line_mean_std_deg: f64,
    /// The facet period (lines) whose groups explain most of the per-line variance, with the
    /// mean ψ of each group; 1 when no grouping explains more than 80 % of it.
    pub period: usize,
    pub period_means_deg: Vec<f64>,
    /// Share of the per-line variance the period's groups explain.
    pub period_explains: f64,
}

impl AlongTrackStats {
    /// Adds one point: its ψ and beam angle θ (radians).
    pub fn add(&mut self, along: f64, theta: f64) {
        let d = along.to_degrees();
        self.n += 1;
        self.sum += d;
        self.sum_sq += d * d;
        self.min = self.min.min(d);
        self.max = self.max.max(d);
        let td = theta.to_degrees();
        let band = (((td + 90.0) / BAND_DEG).floor().max(0.0) as usize).min(BANDS - 1);
        self.bands[band].0 += 1;
        self.bands[band].1 += d;
        if let Some(last) = self.last_theta {
            let step = theta - last;
            // Returns of one pulse, and the quantisation of recovered angles, move θ by far
            // less than a pulse's step: not a turn.
            if step.abs() > STEP_DEADBAND {
                if self.direction != 0.0 && step.signum() != self.direction {
                    self.end_line();
                    // A polygon jumps back (more than half the swath) and sweeps on the same
                    // way; an oscillating mirror turns.
                    let jumped = step.abs() > 0.5 * (self.theta_max - self.theta_min);
                    self.direction = if jumped { 0.0 } else { step.signum() };
                } else {
                    self.direction = step.signum();
                }
            } else {
                self.last_theta = Some(last);
                self.theta_min = self.theta_min.min(theta);
                self.theta_max = self.theta_max.max(theta);
                self.line.0 += 1;
                self.line.1 += d;
                return;
            }
        }
        self.last_theta = Some(theta);
        self.theta_min = self.theta_min.min(theta);
        self.theta_max = self.theta_max.max(theta);
        self.line.0 += 1;
        self.line.1 += d;
    }

    fn end_line(&mut self) {
        if self.line.0 == 0 {
            return;
        }
        let mean = self.line.1 / self.line.0 as f64;
        let index = self.lines;
        self.lines += 1;
        self.line_sum += mean;
        self.line_sum_sq += mean * mean;
        for (p, g) in self.groups.iter_mut().enumerate() {
            let slot = &mut g[(index % (p as u64 + 1)) as usize];
            slot.0 += 1;
            slot.1 += mean;
        }
        self.line = (0, 0.0);
    }

    /// The summary; the open scan line is closed first.
    pub fn summary(mut self) -> AlongTrackSummary {
        self.end_line();
        let n = self.n.max(1) as f64;
        let mean = self.sum / n;
        let var = (self.sum_sq / n - mean * mean).max(0.0);
        let lines = self.lines.max(1) as f64;
        let line_mean = self.line_sum / lines;
        let line_var = (self.line_sum_sq / lines - line_mean * line_mean).max(0.0);
        // Between-group variance of each grouping: Σ n_j (m_j − m)² / N.
        let explained = |g: &[(u64, f64)]| {
            g.iter()
                .filter(|s| s.0 > 0)
                .map(|&(k, s)| {
                    let m = s / k as f64;
                    k as f64 * (m - line_mean).powi(2)
                })
                .sum::<f64>()
                / lines
        };
        let mut best = (1usize, 0.0f64);
        if line_var > 0.0 {
            for (p, g) in self.groups.iter().enumerate().skip(1) {
                let share = explained(g) / line_var;
                // A longer period must explain clearly more: its groups are fewer lines each.
                if share > 0.8 && share > best.1 + 0.05 {
                    best = (p + 1, share);
                }
            }
        }
        let group = &self.groups[best.0 - 1];
        AlongTrackSummary {
            points: self.n,
            mean_deg: mean,
            std_deg: var.sqrt(),
            min_deg: if self.n > 0 { self.min } else { 0.0 },
            max_deg: if self.n > 0 { self.max } else { 0.0 },
            by_scan_angle: self
                .bands
                .iter()
                .enumerate()
                .filter(|(_, b)| b.0 > 0)
                .map(|(i, b)| (-90.0 + (i as f64 + 0.5) * BAND_DEG, b.0, b.1 / b.0 as f64))
                .collect(),
            scan_lines: self.lines,
            line_mean_std_deg: line_var.sqrt(),
            period: best.0,
            period_means_deg: group
                .iter()
                .map(|&(k, s)| if k > 0 { s / k as f64 } else { 0.0 })
                .collect(),
            period_explains: if best.0 == 1 { 0.0 } else { best.1 },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A four-facet polygon: θ ramps −20° → +20° per line, and each facet adds its own ψ.
    #[test]
    fn finds_a_four_facet_pattern() {
        let facets = [-0.006, 0.004, -0.001, 0.0039];
        let mut s = AlongTrackStats::default();
        for line in 0..400 {
            for i in 0..100 {
                let theta = (-20.0 + 40.0 * i as f64 / 99.0f64).to_radians();
                let psi = facets[line % 4] + 1e-4 * ((line * 7 + i) % 5) as f64 / 5.0;
                s.add(psi.to_radians(), theta);
            }
        }
        let r = s.summary();
        assert_eq!(r.scan_lines, 400);
        assert_eq!(r.period, 4, "{r:?}");
        for (got, want) in r.period_means_deg.iter().zip(facets) {
            assert!((got - want).abs() < 1e-4, "{got} vs {want}");
        }
        assert!(r.period_explains > 0.99);
        assert!((r.min_deg + 0.006).abs() < 1e-9);
    }

    /// An oscillating mirror with a constant ψ and returns sharing their pulse's angle: lines
    /// at each turn, no pattern, mean = the constant.
    #[test]
    fn oscillating_lines_and_a_constant_offset() {
        let mut s = AlongTrackStats::default();
        for line in 0..50 {
            for i in 0..80 {
                let u = -15.0 + 30.0 * i as f64 / 79.0;
                let theta = if line % 2 == 0 { u } else { -u }.to_radians();
                for _ in 0..2 {
                    s.add(0.002f64.to_radians(), theta);
                }
            }
        }
        let r = s.summary();
        assert_eq!(r.scan_lines, 50);
        assert_eq!(r.period, 1);
        assert!((r.mean_deg - 0.002).abs() < 1e-12 && r.std_deg < 1e-9);
        assert!(r.by_scan_angle.iter().all(|b| (b.2 - 0.002).abs() < 1e-12));
    }
}
