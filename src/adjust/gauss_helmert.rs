//! The iterated Gauss-Helmert adjustment (ADJUSTMENT.md §4–5).
//!
//! One iteration: evaluate and accumulate every active point at the current state (pass A:
//! the GPU-able part), reduce and solve ([`super::solve`]), then evaluate every point again at
//! the same state (pass B) to get its condition residual e = a·x̂ + w, its new observation
//! residuals v = −C_ll Dᵀ w_i e (so the next linearisation point is l + v and the misclosure
//! g(l + v, x) − D v stays consistent), and its normalised residual for data snooping. Then
//! the state moves by x̂.
//!
//! Blunders (§5): after each solve, a point whose normalised residual
//! |e|·√w / √r (r: its redundancy number, 1 − w a_jᵀ N_jj⁻¹ a_j) exceeds `snooping`·σ is left
//! out of the next iteration, σ being max(1, the robust σ̂0 = 1.4826·median|normalised|) so
//! that an optimistic stochastic model does not reject half the block. Every point is tested
//! in every iteration, so a point rejected while the systematic errors were still large
//! comes back. A plane whose points' robust spread of normalised residuals
//! (1.4826·median) exceeds `plane_rms`·σ (a curved or mixed patch, vegetation, a wrong match)
//! is dropped the same way; the median is blind to a few blunders, which snooping removes.
//! Converged: the largest update of a reduced unknown is below `tolerance` times its σ and
//! the active sets did not change.
//!
//! The points live in partitions of the planes ([`super::partition`]): everything a plane
//! needs (its elimination, back-substitution, residuals, screening) stays in its partition,
//! and [`drive`] sees only what partitions send: their shares of the reduced system, sums of
//! vᵀPv and counts, and a histogram for the robust σ̂0's median. The same loop runs a block
//! in one process ([`adjust`]) or across machines (`rigor.distributed`).

use rayon::prelude::*;

use super::accumulate::{Pass, Sums};
use super::correlated::SharedErrors;
use super::covariance::Covariance;
use super::model::PlaneState;
use super::partition::{Linearisation, LocalPartitions, Partitions, Request};
use super::solve::{Cofactor, PlaneBlock, Solver, solve_reduced};
use super::tieset::TieSet;
use super::unknowns::Unknowns;
use crate::sensor::Sensor;
use crate::{Error, Result};

/// Iteration control.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Settings {
    pub max_iterations: usize,
    /// Largest update / its σ at convergence.
    pub tolerance: f64,
    /// Normalised-residual threshold for a point (data snooping).
    pub snooping: f64,
    /// Robust spread (1.4826·median |normalised residual|) above which a plane is dropped.
    pub plane_rms: f64,
    /// Fewest active points a plane keeps to stay in the adjustment.
    pub min_plane_points: usize,
    /// Correlation time of the trajectory's errors (s; first-order Gauss-Markov): above 0 the
    /// parameters' covariance accounts for the errors the points of a strip share
    /// ([`super::correlated`]); 0 takes them as independent per point (ADJUSTMENT.md §4).
    pub trajectory_correlation_s: f64,
    /// Plane points per partition ([`TieSet::partitions`]): the unit of work a machine keeps
    /// across iterations. The result depends on it only through the order of its sums
    /// (rounding), never on how many machines share the partitions.
    pub partition_points: usize,
    /// How the reduced system is factored ([`Solver::Auto`]: sparse beyond
    /// [`super::solve::DENSE_UP_TO`] unknowns).
    #[serde(default)]
    pub solver: Solver,
}

/// The default [`Settings::partition_points`].
pub const PARTITION_POINTS: usize = 65_536;

impl Default for Settings {
    fn default() -> Self {
        Settings {
            max_iterations: 12,
            tolerance: 0.01,
            snooping: 3.5,
            plane_rms: 2.5,
            min_plane_points: 5,
            trajectory_correlation_s: 0.0,
            partition_points: PARTITION_POINTS,
            solver: Solver::Auto,
        }
    }
}

/// Where the accumulation (pass A) runs.
pub trait Accumulator {
    fn accumulate(&mut self, pass: &Pass<'_>) -> Result<Vec<Sums>>;
}

/// The rayon CPU path.
pub struct CpuAccumulator;

impl Accumulator for CpuAccumulator {
    fn accumulate(&mut self, pass: &Pass<'_>) -> Result<Vec<Sums>> {
        Ok(pass.accumulate())
    }
}

/// One point's outcome.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PointResult {
    /// Its distance from its plane before the adjustment (initial plane fit, sensor file) (m).
    pub before: f32,
    /// Its distance from its adjusted plane, observations uncorrected (m).
    pub after: f32,
    /// |normalised residual| of the last iteration.
    pub normalised: f32,
    pub rejected: bool,
}

/// The adjustment's result.
#[derive(Debug, Clone)]
pub struct Solution {
    pub converged: bool,
    pub iterations: usize,
    pub sigma0: f64,
    pub redundancy: f64,
    /// Block-wide corrections (SI, [`crate::uncertainty::PARAMETERS`] order); zero where not
    /// estimated.
    pub calibration: [f64; 9],
    /// Per strip (ΔN, ΔE, ΔD m, Δroll, Δpitch, Δheading rad): its time-mean correction
    /// ([`super::timeline::Timeline::mean_weights`]; the correction itself when constant).
    pub strips: Vec<[f64; 6]>,
    /// Per strip, its corrections at its knots ([`Unknowns::timeline`]).
    pub knots: Vec<Vec<[f64; 6]>>,
    /// Values of the reduced unknowns, in [`Unknowns::list`] order.
    pub x: Vec<f64>,
    /// Their covariance for σ0 = 1 (what a pre-analysis predicts): N̄⁻¹, or with correlated
    /// trajectory errors N̄⁻¹ + N̄⁻¹ M N̄⁻¹ ([`super::correlated`]); whole, or per strip for
    /// the sparse solve ([`Covariance`]). The covariance is it times `covariance_scale`.
    pub cofactor: Covariance,
    pub planes: Vec<PlaneState>,
    pub plane_active: Vec<bool>,
    pub points: Vec<PointResult>,
    pub points_used: usize,
    pub points_rejected: usize,
    pub planes_used: usize,
    pub planes_rejected: usize,
    /// Control planes used, and those left out as disagreeing with the block.
    pub controls_used: usize,
    pub controls_rejected: usize,
    /// σ̂0 after each iteration.
    pub history: Vec<f64>,
    /// The trajectory errors' correlation time the covariance assumes (s; 0: point-wise).
    pub trajectory_correlation_s: f64,
    /// What the cofactor matrix was scaled by: σ̂0², or max(σ̂0, 1)² with correlated errors.
    pub covariance_scale: f64,
    /// Seconds per iteration (mean).
    pub seconds_per_iteration: f64,
    /// Seconds for the covariance after the last iteration (the correlated-errors shares
    /// included).
    pub seconds_covariance: f64,
}

impl Solution {
    /// 1σ of reduced unknown i.
    pub fn sigma(&self, i: usize) -> f64 {
        (self.covariance_scale * self.cofactor.variance(i))
            .max(0.0)
            .sqrt()
    }

    /// The covariance of reduced unknowns i and j, where it is kept ([`Covariance::get`]).
    pub fn covariance(&self, i: usize, j: usize) -> Option<f64> {
        self.cofactor.get(i, j).map(|c| self.covariance_scale * c)
    }
}

/// Runs the adjustment from the sensor file's values and zero strip corrections, the tie set
/// cut into [`Settings::partition_points`] partitions in this process.
pub fn adjust(
    set: &TieSet,
    sensor: &Sensor,
    unknowns: &Unknowns,
    settings: &Settings,
    accumulator: &mut dyn Accumulator,
    progress: &dyn Fn(usize, f64),
) -> Result<Solution> {
    check_tie_set(set, unknowns)?;
    let mut parts = LocalPartitions::new(set, sensor, unknowns, settings, accumulator);
    drive(&Block::of(set), unknowns, settings, &mut parts, progress)
}

/// Before any work: points to adjust, grouped as the unknowns need.
pub fn check_tie_set(set: &TieSet, unknowns: &Unknowns) -> Result<()> {
    if set.points.is_empty() {
        return Err(Error::Usage("no plane points to adjust".into()));
    }
    if !set.is_split_for(&unknowns.timeline) {
        return Err(Error::Internal(
            "the tie set's groups are not split at the strips' knots (TieSet::split_at_knots)"
                .into(),
        ));
    }
    Ok(())
}

/// What the driver knows of the tie set: its counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Block {
    pub points: usize,
    pub planes: usize,
    pub controls: usize,
}

impl Block {
    pub fn of(set: &TieSet) -> Block {
        Block {
            points: set.points.len(),
            planes: set.planes.len(),
            controls: set.control_count(),
        }
    }
}

/// The iterations over partitions that hold the points (see the module doc): each iteration
/// asks the partitions for their shares of the reduced system at the current state (pass A
/// and the plane elimination), solves it ([`solve_reduced`]), sends the update (pass B:
/// back-substitution, residuals, σ̂0's sums), finds the robust σ̂0 ([`Histogram`]) and has
/// the partitions screen their points and planes (with the next contribution, unless this
/// iteration may be the last: three exchanges per iteration, four in the last); then the
/// covariance ([`super::correlated`] from the partitions' [`super::correlated::Terms`] with
/// correlated trajectory errors) and the partitions' planes and points.
pub fn drive(
    block: &Block,
    unknowns: &Unknowns,
    settings: &Settings,
    parts: &mut dyn Partitions,
    progress: &dyn Fn(usize, f64),
) -> Result<Solution> {
    unknowns.check_covariance_size(!settings.solver.sparse_for(unknowns.len()))?;
    let n = unknowns.len();
    let mut lin = Linearisation {
        calibration: [0.0; 9],
        strips: unknowns.timeline.zero_corrections(),
    };
    let mut x = vec![0.0; n];
    let mut history = Vec::new();
    let mut converged = false;
    // The last solve's cofactor matrix, σ̂0 and redundancy.
    let mut last: Option<(Cofactor, f64, f64)> = None;
    let start = std::time::Instant::now();
    let mut iterations = 0;
    // The screening σ of the iteration before, when it could not end the iterations: it
    // travels with the next contribution (one exchange less).
    let mut deferred = None;
    while iterations < settings.max_iterations {
        crate::cancel::check()?;
        iterations += 1;
        let reduced = parts
            .request(&Request::Contribute {
                at: lin.clone(),
                screen: deferred.take(),
            })?
            .into_reduced()?;
        let solved = solve_reduced(unknowns, &reduced, &x, settings.solver)?;
        let summary = parts
            .request(&Request::Update(solved.dx.clone()))?
            .into_summary()?;
        let (sigma0, redundancy) = sigma0(
            summary.omega + solved.omega_pseudo,
            summary.used,
            solved.pseudo_count,
            summary.planes_used,
            n,
        );
        history.push(sigma0);
        for (i, u) in unknowns.list.iter().enumerate() {
            x[i] += solved.dx[i];
            match u.strip {
                None => lin.calibration[u.index] += solved.dx[i],
                Some(s) => lin.strips[s][u.knot][u.index] += solved.dx[i],
            }
        }
        let robust = match summary.histogram.kth(summary.histogram.count() / 2) {
            None => 1.0,
            Some(bin) => {
                let values = parts.request(&Request::Select(bin))?.into_values()?;
                1.4826 * summary.histogram.pick(bin, values)?
            }
        };
        let diagonal = solved.cofactor.diagonal();
        let max_ratio = (0..n)
            .map(|i| solved.dx[i].abs() / (diagonal[i].max(1e-300).sqrt() * sigma0.max(1e-9)))
            .fold(0.0f64, f64::max);
        progress(iterations, sigma0);
        last = Some((solved.cofactor, sigma0, redundancy));
        // Converged when the update is small and the screening changes nothing: only then
        // (or after the last iteration) is its answer needed now.
        let may_end = max_ratio < settings.tolerance && iterations > 1;
        if may_end || iterations == settings.max_iterations {
            let changed = parts
                .request(&Request::Screen(robust.max(1.0)))?
                .into_changed()?;
            if may_end && !changed {
                converged = true;
                break;
            }
        } else {
            deferred = Some(robust.max(1.0));
        }
    }
    let (cofactor, sigma0, redundancy) = last.expect("at least one iteration");
    let seconds_per_iteration = start.elapsed().as_secs_f64() / iterations as f64;
    let covariance_clock = std::time::Instant::now();
    let mut scale = sigma0 * sigma0;
    let terms = if settings.trajectory_correlation_s > 0.0 {
        let tau = settings.trajectory_correlation_s;
        let terms = parts
            .request(&Request::Terms {
                at: lin.clone(),
                tau,
            })?
            .into_terms()?;
        terms.check()?;
        // Shared errors are partly taken up by the planes, so the residuals understate the
        // noise and σ̂0 < 1 says nothing about the model: it only scales up.
        scale = scale.max(1.0);
        Some((terms, tau))
    } else {
        None
    };
    let shared = terms.as_ref().map(|(t, tau)| SharedErrors::new(t, *tau));
    let cofactor = Covariance::new(cofactor, unknowns, shared.as_ref())?;
    let seconds_covariance = covariance_clock.elapsed().as_secs_f64();
    let r = parts.request(&Request::Results)?.into_results()?;
    if r.points.len() != block.points || r.planes.len() != block.planes {
        return Err(Error::Internal(format!(
            "the partitions returned {} points and {} planes of {} and {}",
            r.points.len(),
            r.planes.len(),
            block.points,
            block.planes
        )));
    }
    let points_rejected = r.rejected;
    let controls_used = r.controls_used;
    let planes_rejected = r.plane_active.iter().filter(|&&a| !a).count();
    let Linearisation {
        calibration,
        strips: knots,
    } = lin;
    let strips = knots
        .iter()
        .enumerate()
        .map(|(s, k)| {
            let w = unknowns.timeline.mean_weights(s);
            std::array::from_fn(|c| k.iter().zip(&w).map(|(v, w)| w * v[c]).sum())
        })
        .collect();
    Ok(Solution {
        converged,
        iterations,
        sigma0,
        redundancy,
        calibration,
        strips,
        knots,
        x,
        cofactor,
        points_used: r.points.iter().filter(|p| !p.rejected).count(),
        points_rejected,
        planes_used: block.planes - planes_rejected,
        planes_rejected,
        controls_used,
        controls_rejected: block.controls - controls_used,
        planes: r.planes,
        plane_active: r.plane_active,
        points: r.points,
        history,
        seconds_per_iteration,
        seconds_covariance,
        trajectory_correlation_s: settings.trajectory_correlation_s,
        covariance_scale: scale,
    })
}

/// One point after a solve (pass B).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outcome {
    /// Its misclosure w at the state of the pass (m).
    pub misclosure: f64,
    /// Its condition residual e = a·x̂ + w (m).
    pub residual: f64,
    /// e·√w / √r, r its redundancy number (data snooping).
    pub normalised: f64,
    /// Its new observation residuals v = −C_ll Dᵀ w e (zero for an inactive point).
    pub v: [f32; 8],
    /// w e², its share of vᵀ C_ll⁻¹ v.
    pub weighted_square: f64,
}

/// Pass B: every point evaluated again at the pass's state with the solve's update `dx` of
/// the reduced unknowns and `planes` of the planes (`blocks`: the planes' eliminations).
pub fn residuals(
    pass: &Pass<'_>,
    dx: &[f64],
    planes: &[[f64; 3]],
    blocks: &[Option<PlaneBlock>],
    active: &[bool],
) -> Vec<Outcome> {
    let (set, unknowns) = (pass.set, pass.unknowns);
    let m = unknowns.row_len();
    let nc = unknowns.calibration.len();
    (0..set.points.len())
        .into_par_iter()
        .map(|i| {
            let p = &set.points[i];
            let mut a = vec![0.0; m];
            let (r, knot) = pass.packed_row(i, &mut a);
            let j = p.plane as usize;
            let dp = planes[j];
            let mut ax = a[0] * dp[0] + a[1] * dp[1] + a[2] * dp[2];
            for k in 0..nc {
                ax += a[3 + k] * dx[k];
            }
            for (r, &ar) in a.iter().enumerate().skip(3 + nc) {
                if let Some(c) = unknowns.column(p.strip as usize, knot, r) {
                    ax += ar * dx[c];
                }
            }
            let e = ax + r.misclosure;
            let redundancy = match &blocks[j] {
                Some(b) => {
                    let ap = nalgebra::Vector3::new(a[0], a[1], a[2]);
                    (1.0 - r.weight * (ap.transpose() * b.inv * ap)[0]).clamp(0.05, 1.0)
                }
                None => 1.0,
            };
            let norm = e * r.weight.sqrt() / redundancy.sqrt();
            let lambda = r.weight * e;
            let mut vn = [0.0f32; 8];
            if active[i] {
                for (k, v) in vn.iter_mut().enumerate() {
                    let s = f64::from(p.sigma[k]);
                    *v = (-s * s * r.d[k] * lambda) as f32;
                }
            }
            Outcome {
                misclosure: r.misclosure,
                residual: e,
                normalised: norm,
                v: vn,
                weighted_square: r.weight * e * e,
            }
        })
        .collect()
}

/// σ̂0 and the redundancy: `omega` = vᵀPv of the `used` points (w e² each for a scalar
/// condition) and of the `pseudo` pseudo-observations, `planes` solved planes, `n` reduced
/// unknowns. No redundancy: σ̂0 is taken as 1.
pub fn sigma0(omega: f64, used: usize, pseudo: usize, planes: usize, n: usize) -> (f64, f64) {
    let redundancy = (used + pseudo) as f64 - (3 * planes + n) as f64;
    let sigma0 = if redundancy > 0.0 {
        (omega / redundancy).sqrt()
    } else {
        1.0
    };
    (sigma0, redundancy)
}

/// The k-th smallest (0-based) of non-negative values spread over partitions, exactly, in at
/// most two exchanges: each partition counts its values per bin (the top 24 bits of the f64,
/// 2⁻¹² relative width, so a bin holds few values), and only the bin that holds the k-th
/// sends its values. Counts add, so the result is that of one sorted list of all values.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Histogram {
    pub bins: std::collections::BTreeMap<u32, u64>,
}

impl Histogram {
    /// The bin of a value ≥ 0 (monotone in the value).
    #[inline]
    pub fn bin(v: f64) -> u32 {
        (v.abs().to_bits() >> 40) as u32
    }

    pub fn add_value(&mut self, v: f64) {
        *self.bins.entry(Histogram::bin(v)).or_insert(0) += 1;
    }

    pub fn add(&mut self, other: &Histogram) {
        for (b, c) in &other.bins {
            *self.bins.entry(*b).or_insert(0) += c;
        }
    }

    pub fn count(&self) -> u64 {
        self.bins.values().sum()
    }

    /// The bin that holds the k-th value, whose values [`Histogram::pick`] needs; None when
    /// there are fewer than k + 1 values.
    pub fn kth(&self, k: u64) -> Option<u32> {
        let mut below = 0;
        for (&b, &c) in &self.bins {
            if k < below + c {
                return Some(b);
            }
            below += c;
        }
        None
    }

    /// The k-th value (k = count / 2, as [`Histogram::kth`] was asked) from the values of
    /// `bin`.
    pub fn pick(&self, bin: u32, mut values: Vec<f64>) -> Result<f64> {
        let k = self.count() / 2;
        let below: u64 = self.bins.range(..bin).map(|(_, c)| c).sum();
        let want = self.bins.get(&bin).copied().unwrap_or(0);
        if values.len() as u64 != want || k < below || k - below >= want {
            return Err(Error::Internal(format!(
                "the partitions sent {} values of a bin that counts {want}",
                values.len()
            )));
        }
        let i = (k - below) as usize;
        values.select_nth_unstable_by(i, f64::total_cmp);
        Ok(values[i])
    }
}

/// What the next iteration uses: points not rejected as blunders, planes and control planes
/// kept.
#[derive(Debug, Clone, PartialEq)]
pub struct Screened {
    pub rejected: Vec<bool>,
    pub plane_active: Vec<bool>,
    pub control_active: Vec<bool>,
}

/// The robust σ̂0 of the `active` points' normalised residuals, 1.4826·median (the upper
/// median), at least 1: the σ of [`screen_at`].
pub fn robust_scale(outcome: &[Outcome], active: &[bool]) -> f64 {
    let mut norms: Vec<f64> = outcome
        .iter()
        .enumerate()
        .filter(|(i, _)| active[*i])
        .map(|(_, o)| o.normalised.abs())
        .collect();
    let robust = if norms.is_empty() {
        1.0
    } else {
        let mid = norms.len() / 2;
        norms.select_nth_unstable_by(mid, f64::total_cmp);
        1.4826 * norms[mid]
    };
    robust.max(1.0)
}

/// Data snooping (ADJUSTMENT.md §5) on pass B's residuals, for the next iteration, σ being
/// [`robust_scale`] of the `active` points; `planes` are the adjusted ones.
pub fn screen(
    set: &TieSet,
    settings: &Settings,
    outcome: &[Outcome],
    active: &[bool],
    planes: &[PlaneState],
) -> Screened {
    screen_at(
        set,
        settings,
        outcome,
        planes,
        robust_scale(outcome, active),
    )
}

/// Data snooping with σ = `scale`: points beyond `snooping`·σ, planes whose robust spread
/// exceeds `plane_rms`·σ or that keep fewer than `min_plane_points`, control planes that
/// disagree with their adjusted tie plane. Everything here is of one plane at a time, so a
/// partition screens its own planes.
pub fn screen_at(
    set: &TieSet,
    settings: &Settings,
    outcome: &[Outcome],
    planes: &[PlaneState],
    scale: f64,
) -> Screened {
    let n_pts = set.points.len();
    let np = set.planes.len();
    let rejected: Vec<bool> = outcome
        .iter()
        .map(|o| o.normalised.abs() > settings.snooping * scale)
        .collect();
    // Planes: robust spread of all their points' normalised residuals (blunders do not
    // move a median; a curved or mixed patch does), and enough points left.
    let mut plane_active = vec![false; np];
    let mut start = 0;
    while start < n_pts {
        let j = set.points[start].plane as usize;
        let mut end = start;
        while end < n_pts && set.points[end].plane as usize == j {
            end += 1;
        }
        let mut a: Vec<f64> = outcome[start..end]
            .iter()
            .map(|o| o.normalised.abs())
            .collect();
        let kept = (start..end).filter(|&i| !rejected[i]).count();
        let mid = a.len() / 2;
        a.select_nth_unstable_by(mid, f64::total_cmp);
        let spread = 1.4826 * a[mid];
        plane_active[j] = kept >= settings.min_plane_points && spread <= settings.plane_rms * scale;
        start = end;
    }
    // Control planes: a control whose plane disagrees with the adjusted tie plane by more
    // than `snooping` of its σ (a wrong match, a moved roof) is left out the same way.
    let control_active: Vec<bool> = (0..np)
        .map(|j| {
            set.planes[j].control.as_ref().is_some_and(|c| {
                let p = &planes[j];
                let off = (c.normal.dot(&(c.point - p.centre)) - p.offset) / c.sigma_d;
                let tilt = p.normal.cross(&c.normal).norm() / c.sigma_normal;
                off.abs().max(tilt) <= settings.snooping * scale
            })
        })
        .collect();
    Screened {
        rejected,
        plane_active,
        control_active,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::adjust::synthetic::synthetic;

    fn outcome(normalised: f64, weighted_square: f64) -> Outcome {
        Outcome {
            misclosure: 0.0,
            residual: 0.0,
            normalised,
            v: [0.0; 8],
            weighted_square,
        }
    }

    /// The exact median from two partitions' histograms and one bin's values.
    #[test]
    fn the_histogram_median_is_the_sorted_lists() {
        // Values in few bins, some equal, a zero: the k-th of the merged histograms (two
        // partitions) against sorting everything.
        let mut state = 7u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for len in [1usize, 2, 3, 10, 101, 1000] {
            let values: Vec<f64> = (0..len)
                .map(|i| match i % 7 {
                    0 => 0.0,
                    1 => 0.5,
                    _ => 0.5 + 1e-5 * next(),
                })
                .collect();
            let (a, b) = values.split_at(len / 3);
            let mut h = Histogram::default();
            let mut h2 = Histogram::default();
            a.iter().for_each(|&v| h.add_value(v));
            b.iter().for_each(|&v| h2.add_value(v));
            h.add(&h2);
            let k = h.count() / 2;
            let bin = h.kth(k).unwrap();
            let inside: Vec<f64> = values
                .iter()
                .copied()
                .filter(|&v| Histogram::bin(v) == bin)
                .collect();
            let got = h.pick(bin, inside).unwrap();
            let mut sorted = values.clone();
            sorted.sort_by(f64::total_cmp);
            assert_eq!(got, sorted[len / 2], "{len} values");
        }
        assert_eq!(Histogram::default().kth(0), None);
    }

    /// σ̂0 = √((vᵀPv of the pseudo-observations + Σ w e² of the active points) / r), r = active
    /// points + pseudo-observations − 3 per solved plane − reduced unknowns.
    #[test]
    fn sigma0_counts_the_points_pseudo_observations_planes_and_unknowns() {
        // 5 points (Σ w e² = 20), 4 pseudo-observations (3.0), no plane, 2 unknowns:
        // r = 5 + 4 − 0 − 2 = 7.
        let (s0, r) = sigma0(23.0, 5, 4, 0, 2);
        assert_eq!(r, 7.0);
        assert!((s0 - (23.0f64 / 7.0).sqrt()).abs() < 1e-15, "{s0}");
        // Two planes take 6: r = 1.
        let (s0, r) = sigma0(23.0, 5, 4, 2, 2);
        assert_eq!(r, 1.0);
        assert!((s0 - 23.0f64.sqrt()).abs() < 1e-15, "{s0}");
        // No redundancy: σ̂0 is taken as 1.
        let (s0, r) = sigma0(3.0, 0, 4, 0, 6);
        assert_eq!((s0, r), (1.0, -2.0));
    }

    /// One wild point is rejected and its plane stays (the median ignores it); a plane whose
    /// points all sit at 3.5 σ (the snooping limit, not beyond it) is dropped by its spread
    /// (1.4826 · 3.5 > `plane_rms`) while none of its points is rejected.
    #[test]
    fn screen_rejects_a_blunder_and_drops_a_bad_plane() {
        let (set, _) = synthetic(4000, 20, 3, 7);
        let settings = Settings::default();
        let planes: Vec<PlaneState> = set
            .planes
            .iter()
            .map(|p| PlaneState::new(p.normal, p.centre))
            .collect();
        let n = set.points.len();
        let active = vec![true; n];
        let mut out: Vec<Outcome> = (0..n)
            .map(|i| outcome(if i % 3 == 0 { 0.8 } else { -0.6 }, 1.0))
            .collect();
        out[17].normalised = -100.0;
        let s = screen(&set, &settings, &out, &active, &planes);
        assert!(s.rejected[17]);
        assert_eq!(s.rejected.iter().filter(|&&r| r).count(), 1);
        let p17 = set.points[17].plane as usize;
        assert!(s.plane_active[p17], "one blunder does not drop its plane");
        assert!(s.plane_active.iter().all(|&a| a));
        // Every point of the first plane at 3.5 (below snooping, above plane_rms).
        let first = set.points[0].plane as usize;
        for (i, p) in set.points.iter().enumerate() {
            if p.plane as usize == first {
                out[i].normalised = 3.5;
            }
        }
        let s = screen(&set, &settings, &out, &active, &planes);
        assert!(!s.plane_active[first], "{:?}", settings);
        let wild = usize::from(set.points[17].plane as usize != first);
        assert_eq!(s.rejected.iter().filter(|&&r| r).count(), wild);
        assert_eq!(s.plane_active.iter().filter(|&&a| !a).count(), 1);
        assert!(
            s.control_active.iter().all(|&c| !c),
            "no controls in the set"
        );
    }
}
