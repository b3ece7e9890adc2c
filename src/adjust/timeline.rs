//! Strip corrections in time (FORMATS.md `[adjust] strip_corrections`): where each strip's
//! knots lie, and where a pulse falls between them.
//!
//! - `constant`: one knot per strip, the correction of every pulse.
//! - `linear`: knots at the strip's first and last pulse; the correction is interpolated
//!   between them (an offset plus a drift), each knot with the prior σ.
//! - `gauss-markov`: knots every `knot_spacing_s` over the strip, interpolated linearly.
//!   Consecutive knots are tied by the first-order Gauss-Markov process of the trajectory
//!   error (σ, correlation time τ): x_{k+1} − ρ x_k has variance σ²(1 − ρ²), ρ = e^(−Δt/τ),
//!   and the first knot has the prior σ² (see [`super::unknowns::Unknowns::pseudo_observations`]).
//!
//! The knots model the process only down to their spacing: between two knots the process
//! departs from the straight line by a residual whose variance is [`interpolation_residual`]
//! of σ², which sets the default spacing ([`default_spacing`]). The points keep their whole
//! trajectory σ in the weights and in the sandwich covariance (`adjust::correlated`), as
//! under constant corrections. Scaling them down to the interpolation residual, the exact
//! share the knots leave, was built first and measured worse on simulated blocks: σ optimistic
//! by 1.2–2.2× (pooled RMS z) and the adjusted points further from the truth; with the whole σ
//! the pooled RMS z was 0.65–1.02 (README "Block adjustment"). Point-wise weights cannot carry
//! the correlation, and with the small residual σ thousands of points per plane outweigh the
//! process prior as if their shared error were independent.

use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// The correction model of every strip.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub enum CorrectionModel {
    #[default]
    Constant,
    Linear,
    GaussMarkov,
}

impl CorrectionModel {
    /// From the project file's `strip_corrections`.
    pub fn parse(s: &str) -> Result<CorrectionModel> {
        match s {
            "constant" => Ok(CorrectionModel::Constant),
            "linear" => Ok(CorrectionModel::Linear),
            "gauss-markov" => Ok(CorrectionModel::GaussMarkov),
            other => Err(Error::Usage(format!(
                "[adjust] field 'strip_corrections': \"{other}\": expected \"constant\", \"linear\" or \"gauss-markov\""
            ))),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            CorrectionModel::Constant => "constant",
            CorrectionModel::Linear => "linear",
            CorrectionModel::GaussMarkov => "gauss-markov",
        }
    }
}

/// What the parameters' covariance counts of the trajectory error under gauss-markov
/// corrections (`[adjust] covariance_trajectory_error`): the whole process, as under constant
/// corrections (conservative: the knots estimate most of it), or only the knots'
/// interpolation residual, what the knots leave in the points ([`super::correlated`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ErrorCounted {
    Process,
    KnotResidual,
}

impl ErrorCounted {
    /// From the project file's `covariance_trajectory_error`.
    pub fn parse(s: &str) -> Result<ErrorCounted> {
        match s {
            "process" => Ok(ErrorCounted::Process),
            "knot-residual" => Ok(ErrorCounted::KnotResidual),
            other => Err(Error::Usage(format!(
                "covariance_trajectory_error \"{other}\": expected \"process\" or \"knot-residual\""
            ))),
        }
    }

    /// What a project that says nothing counts: under gauss-markov knots only what they
    /// leave (the estimator's own covariance: on simulated blocks its pooled RMS z is near 1,
    /// the whole process's 0.6–0.8), under the other models the whole process.
    pub fn default_for(model: CorrectionModel) -> ErrorCounted {
        match model {
            CorrectionModel::GaussMarkov => ErrorCounted::KnotResidual,
            _ => ErrorCounted::Process,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            ErrorCounted::Process => "process",
            ErrorCounted::KnotResidual => "knot-residual",
        }
    }

    /// The knot residual needs knots that model the process: gauss-markov corrections.
    pub fn check(self, model: CorrectionModel) -> Result<()> {
        if self == ErrorCounted::KnotResidual && model != CorrectionModel::GaussMarkov {
            return Err(Error::Usage(format!(
                "covariance_trajectory_error = \"knot-residual\" is for strip_corrections = \"gauss-markov\", not \"{}\"",
                model.name()
            )));
        }
        Ok(())
    }
}

/// Whether a correction model, a knot spacing (s) and the trajectory error's correlation time
/// τ (s) go together: a spacing is for gauss-markov only and positive, and gauss-markov needs
/// τ > 0. One check for the project file, the command line and the library.
pub fn check_settings(model: CorrectionModel, spacing: Option<f64>, tau: f64) -> Result<()> {
    if let Some(h) = spacing {
        if !(h.is_finite() && h > 0.0) {
            return Err(Error::Usage(format!(
                "knot_spacing_s (--knot-spacing) {h}: expected a spacing in seconds, > 0"
            )));
        }
        if model != CorrectionModel::GaussMarkov {
            return Err(Error::Usage(format!(
                "knot_spacing_s (--knot-spacing) is for strip_corrections = \"gauss-markov\", not \"{}\"",
                model.name()
            )));
        }
    }
    if model == CorrectionModel::GaussMarkov && !(tau.is_finite() && tau > 0.0) {
        return Err(Error::Usage(
            "strip_corrections = \"gauss-markov\" needs the trajectory error's correlation time: set [adjust] trajectory_correlation_s or --trajectory-correlation (s, > 0)".into(),
        ));
    }
    Ok(())
}

/// Residual variance (as a fraction of σ²) below which the default knot spacing keeps the
/// straight line between knots: 0.05, a 2.5 % loss in σ.
pub const RESIDUAL_TARGET: f64 = 0.05;

/// Fewest seconds between default knots: the default never asks for more knots than the tie
/// planes can see (see [`default_spacing`]).
pub const MIN_SPACING_S: f64 = 0.25;

/// The knots of every strip.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Timeline {
    pub model: CorrectionModel,
    /// Per strip, the GPS times of its knots (ascending; one knot: constant).
    pub knots: Vec<Vec<f64>>,
    /// Correlation time of the trajectory error (s; gauss-markov only, else 0).
    pub tau: f64,
    /// One process across the flight (`strips_share_trajectory_error`): each strip's first
    /// gauss-markov knot follows the previous strip's last one in time.
    pub across_strips: bool,
    /// Gauss-markov: the sandwich counts only what the knots leave of the trajectory error,
    /// the interpolation residual within each knot interval ([`super::correlated`]), not the
    /// whole process.
    #[serde(default)]
    pub knot_residual: bool,
}

impl Timeline {
    /// Every strip's corrections at every knot, zero: the first linearisation.
    pub fn zero_corrections(&self) -> Vec<Vec<[f64; 6]>> {
        self.knots.iter().map(|k| vec![[0.0; 6]; k.len()]).collect()
    }

    /// One knot per strip.
    pub fn constant(strips: usize) -> Timeline {
        Timeline {
            model: CorrectionModel::Constant,
            knots: vec![vec![0.0]; strips],
            tau: 0.0,
            across_strips: false,
            knot_residual: false,
        }
    }

    /// The knots of `model` over each strip's `spans` ([`super::TieSet::spans`]: its pulses,
    /// or a delivered strip's plane points; None: a strip without plane points, which keeps
    /// one knot). `spacing` is the gauss-markov knot
    /// spacing (s; None: [`default_spacing`] from τ and `plane_times`, each strip's tie-plane
    /// times).
    pub fn new(
        model: CorrectionModel,
        spans: &[Option<(f64, f64)>],
        spacing: Option<f64>,
        tau: f64,
        plane_times: &[Vec<f64>],
    ) -> Result<Timeline> {
        check_settings(model, spacing, tau)?;
        if model == CorrectionModel::Constant {
            return Ok(Timeline::constant(spans.len()));
        }
        let knots = spans
            .iter()
            .enumerate()
            .map(|(s, span)| {
                let Some((t0, t1)) = *span else {
                    return Ok(vec![0.0]);
                };
                let len = t1 - t0;
                if model == CorrectionModel::Linear || len <= 0.0 {
                    return Ok(if len > 0.0 { vec![t0, t1] } else { vec![t0] });
                }
                let h = spacing.unwrap_or_else(|| {
                    default_spacing(tau, plane_times.get(s).map_or(&[][..], |v| &v[..]))
                });
                let intervals = (len / h).ceil().max(1.0);
                if intervals > 1e5 {
                    return Err(Error::Usage(format!(
                        "[adjust] knot_spacing_s = {h}: {intervals} knots for a {len:.0} s strip; give a spacing of at least {:.3} s",
                        len / 1e5
                    )));
                }
                let k = intervals as usize;
                let step = len / k as f64;
                Ok((0..=k).map(|i| t0 + step * i as f64).collect())
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Timeline {
            model,
            knots,
            tau,
            across_strips: false,
            knot_residual: false,
        })
    }

    /// Corrections per point row besides the calibration: one knot (constant) or two.
    pub fn slots(&self) -> usize {
        if self.model == CorrectionModel::Constant {
            1
        } else {
            2
        }
    }

    /// The knot interval of time `t` in strip `strip` and the weight of its right knot:
    /// c(t) = (1 − α) c_k + α c_{k+1}. Times outside the knots take the nearest end knot.
    #[inline]
    pub fn locate(&self, strip: usize, t: f64) -> (usize, f64) {
        locate(&self.knots[strip], t)
    }

    /// The correction at `t` from a strip's knot values.
    #[inline]
    pub fn interpolate(&self, strip: usize, values: &[[f64; 6]], t: f64) -> [f64; 6] {
        blend(values, self.locate(strip, t))
    }

    /// Weights of a strip's knots in its time-mean correction (the trapezoid rule over the
    /// interpolated correction; they sum to 1).
    pub fn mean_weights(&self, strip: usize) -> Vec<f64> {
        let k = &self.knots[strip];
        if k.len() < 2 {
            return vec![1.0];
        }
        let total = k[k.len() - 1] - k[0];
        let mut w = vec![0.0; k.len()];
        for i in 0..k.len() - 1 {
            let h = (k[i + 1] - k[i]) / (2.0 * total);
            w[i] += h;
            w[i + 1] += h;
        }
        w
    }

    /// The strip flown just before `strip` and the gap to it (s): the strip whose last knot
    /// is the latest at or before `strip`'s first; None for the first strip, a strip without
    /// plane points, or when the process does not run across strips.
    pub fn previous(&self, strip: usize) -> Option<(usize, f64)> {
        if !self.across_strips || self.model != CorrectionModel::GaussMarkov {
            return None;
        }
        let first = *self.knots[strip].first()?;
        self.knots
            .iter()
            .enumerate()
            .filter(|&(s, k)| s != strip && k.len() > 1)
            .filter_map(|(s, k)| k.last().map(|&t| (s, first - t)))
            .filter(|&(_, gap)| gap >= 0.0)
            .min_by(|a, b| a.1.total_cmp(&b.1))
    }

    /// ρ = e^(−Δt/τ) between knots `i` and `i + 1` of a strip.
    pub fn rho(&self, strip: usize, i: usize) -> f64 {
        let k = &self.knots[strip];
        (-(k[i + 1] - k[i]) / self.tau).exp()
    }
}

/// The interval of time `t` among ascending `knots` and the weight of its right knot:
/// c(t) = (1 − α) c_k + α c_{k+1}; outside the knots, the nearest end knot.
#[inline]
pub fn locate(knots: &[f64], t: f64) -> (usize, f64) {
    if knots.len() < 2 {
        return (0, 0.0);
    }
    let last = knots.len() - 2;
    let i = knots
        .partition_point(|&x| x <= t)
        .saturating_sub(1)
        .min(last);
    let alpha = ((t - knots[i]) / (knots[i + 1] - knots[i])).clamp(0.0, 1.0);
    (i, alpha)
}

/// Knot values `values` blended at a place from [`locate`]: (1 − α) c_k + α c_{k+1}.
#[inline]
pub fn blend(values: &[[f64; 6]], (i, a): (usize, f64)) -> [f64; 6] {
    if a == 0.0 {
        return values[i];
    }
    std::array::from_fn(|k| (1.0 - a) * values[i][k] + a * values[i + 1][k])
}

/// E[(x(t) − x̃(t))²] / σ² averaged over a knot interval, for a first-order Gauss-Markov
/// process x of correlation time τ and its linear interpolation x̃ between knots `x = Δt/τ`
/// apart. At α = (t − t_k)/Δt, with ρ₁ = e^(−αx), ρ₂ = e^(−(1−α)x), ρ = e^(−x):
/// 1 + (1−α)² + α² − 2(1−α)ρ₁ − 2αρ₂ + 2α(1−α)ρ, averaged by Simpson's rule. For small x it
/// is ≈ x/3 (a Brownian bridge); for large x it tends to 1 + 2/3 − … (the knots do not see
/// the process at all), so it is capped at 1.
pub fn interpolation_residual(x: f64) -> f64 {
    let f = |a: f64| {
        let (r1, r2, r) = ((-a * x).exp(), (-(1.0 - a) * x).exp(), (-x).exp());
        1.0 + (1.0 - a).powi(2) + a * a - 2.0 * (1.0 - a) * r1 - 2.0 * a * r2
            + 2.0 * a * (1.0 - a) * r
    };
    let n = 64;
    let h = 1.0 / n as f64;
    let mut s = f(0.0) + f(1.0);
    for i in 1..n {
        s += f(i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
    }
    (s * h / 3.0).clamp(0.0, 1.0)
}

/// The default gauss-markov knot spacing: the widest spacing whose interpolation residual is
/// [`RESIDUAL_TARGET`] of σ² (about 0.15 τ), but no closer than the strip's median time
/// between consecutive tie planes (`plane_times`: the times the strip sees its tie planes,
/// one per plane): a knot between two planes is seen by neither, and only the prior ties it.
/// Never below [`MIN_SPACING_S`].
pub fn default_spacing(tau: f64, plane_times: &[f64]) -> f64 {
    // Bisection on the monotone residual.
    let (mut lo, mut hi) = (1e-6, 10.0);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if interpolation_residual(mid) > RESIDUAL_TARGET {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    let by_process = lo * tau;
    let mut t: Vec<f64> = plane_times
        .iter()
        .copied()
        .filter(|t| t.is_finite())
        .collect();
    t.sort_by(f64::total_cmp);
    let mut gaps: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    let by_planes = if gaps.is_empty() {
        0.0
    } else {
        let mid = gaps.len() / 2;
        *gaps.select_nth_unstable_by(mid, f64::total_cmp).1
    };
    by_process.max(by_planes).max(MIN_SPACING_S)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The residual against a Monte Carlo of the process itself: knots x = 0.3 τ apart,
    /// 20 000 realisations (σ of the estimate about 1 % of its value).
    #[test]
    fn interpolation_residual_matches_a_simulated_process() {
        use rand::{Rng, SeedableRng, rngs::SmallRng};
        use rand_distr::StandardNormal;
        let x = 0.3;
        let steps = 30;
        let rho = (-x / steps as f64).exp();
        let inn = (1.0 - rho * rho).sqrt();
        let mut rng = SmallRng::seed_from_u64(3);
        let (mut sum, mut count) = (0.0, 0usize);
        for _ in 0..20_000 {
            let mut path = vec![rng.sample::<f64, _>(StandardNormal)];
            for _ in 0..steps {
                let w: f64 = rng.sample(StandardNormal);
                path.push(rho * path[path.len() - 1] + inn * w);
            }
            let (a, b) = (path[0], path[steps]);
            for (i, v) in path.iter().enumerate().take(steps).skip(1) {
                let al = i as f64 / steps as f64;
                let e = v - ((1.0 - al) * a + al * b);
                sum += e * e;
                count += 1;
            }
        }
        // The simulation averages over interior samples only: the trapezoid of the end
        // zeros is in the formula's mean, so compare the interior mean.
        let mc = sum / count as f64;
        let want = interpolation_residual(x) * steps as f64 / (steps - 1) as f64;
        assert!((mc - want).abs() < 0.03 * want, "{mc} vs {want}");
        // Small spacing: a Brownian bridge, x/3.
        let r = interpolation_residual(0.01);
        assert!((r - 0.01 / 3.0).abs() < 1e-4, "{r}");
    }

    #[test]
    fn knots_span_each_strip_and_locate_interpolates() {
        let t = Timeline::new(
            CorrectionModel::GaussMarkov,
            &[Some((100.0, 110.0)), None],
            Some(3.0),
            20.0,
            &[],
        )
        .unwrap();
        assert_eq!(t.knots[0].len(), 5); // 4 intervals of 2.5 s
        assert_eq!(t.knots[0][4], 110.0);
        assert_eq!(t.knots[1], vec![0.0]);
        assert_eq!(t.locate(0, 101.25), (0, 0.5));
        assert_eq!(t.locate(0, 110.0), (3, 1.0));
        assert_eq!(t.locate(0, 90.0), (0, 0.0));
        assert_eq!(t.locate(1, 5.0), (0, 0.0));
        let v: Vec<[f64; 6]> = (0..5).map(|i| [i as f64; 6]).collect();
        assert!((t.interpolate(0, &v, 106.0)[2] - 2.4).abs() < 1e-12);
        let w = t.mean_weights(0);
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-15);
        assert_eq!(w[0], 0.125);
        let l =
            Timeline::new(CorrectionModel::Linear, &[Some((5.0, 9.0))], None, 0.0, &[]).unwrap();
        assert_eq!(l.knots[0], vec![5.0, 9.0]);
    }

    #[test]
    fn default_spacing_follows_tau_and_the_planes() {
        let h = default_spacing(20.0, &[]);
        assert!((interpolation_residual(h / 20.0) - RESIDUAL_TARGET).abs() < 1e-6);
        assert!(h > 2.5 && h < 3.5, "{h}");
        // Planes 5 s apart: no denser than that.
        let times: Vec<f64> = (0..10).map(|i| i as f64 * 5.0).collect();
        assert_eq!(default_spacing(20.0, &times), 5.0);
        assert_eq!(default_spacing(0.1, &[]), MIN_SPACING_S);
    }

    #[test]
    fn bad_settings_are_usage_errors() {
        let spans = [Some((0.0, 10.0))];
        let e = Timeline::new(CorrectionModel::GaussMarkov, &spans, None, 0.0, &[]).unwrap_err();
        assert!(e.to_string().contains("trajectory_correlation_s"), "{e}");
        let e =
            Timeline::new(CorrectionModel::GaussMarkov, &spans, Some(-1.0), 5.0, &[]).unwrap_err();
        assert!(e.to_string().contains("knot_spacing_s"), "{e}");
        let e =
            Timeline::new(CorrectionModel::GaussMarkov, &spans, Some(1e-9), 5.0, &[]).unwrap_err();
        assert!(e.is_bad_input(), "{e}");
        assert!(CorrectionModel::parse("spline").is_err());
    }
}
