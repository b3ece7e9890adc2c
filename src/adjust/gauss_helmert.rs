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

use faer::Mat;
use rayon::prelude::*;

use super::accumulate::{Pass, Sums};
use super::model::{PlaneState, corrected_sensor};
use super::solve::{Step, solve};
use super::tieset::TieSet;
use super::unknowns::Unknowns;
use crate::sensor::Sensor;
use crate::{Error, Result};

/// Iteration control.
#[derive(Debug, Clone, Copy, PartialEq)]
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
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            max_iterations: 12,
            tolerance: 0.01,
            snooping: 3.5,
            plane_rms: 2.5,
            min_plane_points: 5,
            trajectory_correlation_s: 0.0,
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
#[derive(Debug, Clone, Copy, Default, PartialEq)]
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
    /// Their covariance, row-major n × n: σ̂0²·N̄⁻¹; with correlated trajectory errors
    /// max(σ̂0, 1)²·(N̄⁻¹ + N̄⁻¹ M N̄⁻¹) ([`super::correlated`]).
    pub covariance: Vec<f64>,
    /// The covariance for σ0 = 1 (what a pre-analysis predicts): N̄⁻¹, or N̄⁻¹ + N̄⁻¹ M N̄⁻¹.
    pub cofactor: Vec<f64>,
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
}

impl Solution {
    /// 1σ of reduced unknown i.
    pub fn sigma(&self, i: usize) -> f64 {
        let n = self.x.len();
        self.covariance[i * n + i].max(0.0).sqrt()
    }
}

/// Runs the adjustment from the sensor file's values and zero strip corrections.
///
/// Each iteration is the sequence of named steps below: accumulate (pass A, `accumulator`),
/// [`solve`] (reduce the plane blocks and solve), [`residuals`] (pass B), [`sigma0`],
/// [`State::apply`] (move the state by the update) and [`screen`] (data snooping, planes and
/// controls for the next iteration); then [`final_covariance`].
pub fn adjust(
    set: &TieSet,
    sensor: &Sensor,
    unknowns: &Unknowns,
    settings: &Settings,
    accumulator: &mut dyn Accumulator,
    progress: &dyn Fn(usize, f64),
) -> Result<Solution> {
    let n_pts = set.points.len();
    let np = set.planes.len();
    let n = unknowns.len();
    if n_pts == 0 {
        return Err(Error::Usage("no plane points to adjust".into()));
    }
    if !set.is_split_for(&unknowns.timeline) {
        return Err(Error::Internal(
            "the tie set's groups are not split at the strips' knots (TieSet::split_at_knots)"
                .into(),
        ));
    }
    let mut state = State {
        planes: set
            .planes
            .iter()
            .map(|p| PlaneState::new(p.normal, p.centre))
            .collect(),
        x: vec![0.0; n],
        calibration: [0.0; 9],
        strips: unknowns
            .timeline
            .knots
            .iter()
            .map(|k| vec![[0.0; 6]; k.len()])
            .collect(),
        v: vec![[0.0f32; 8]; n_pts],
    };
    let mut screened = Screened {
        rejected: vec![false; n_pts],
        plane_active: vec![true; np],
        control_active: set.planes.iter().map(|p| p.control.is_some()).collect(),
    };
    let mut results = vec![PointResult::default(); n_pts];
    let mut history = Vec::new();
    let mut converged = false;
    // The last solve, its σ̂0 and redundancy, and the points it used.
    let mut last: Option<(Step, f64, f64, Vec<bool>)> = None;
    let start = std::time::Instant::now();
    let mut iterations = 0;
    while iterations < settings.max_iterations {
        iterations += 1;
        let model = corrected_sensor(sensor, &state.calibration).model();
        let active: Vec<bool> = (0..n_pts)
            .map(|i| !screened.rejected[i] && screened.plane_active[set.points[i].plane as usize])
            .collect();
        let pass = state.pass(set, &model, unknowns, &active);
        let sums = accumulator.accumulate(&pass)?;
        let step = solve(
            set,
            unknowns,
            &sums,
            &state.planes,
            &screened.plane_active,
            &screened.control_active,
            &state.x,
        )?;
        let first = iterations == 1;
        let outcome = residuals(&pass, &step, &active);
        let (sigma0, redundancy) = sigma0(&step, &outcome, &active, &screened.plane_active, n);
        history.push(sigma0);
        state.apply(unknowns, &step, &outcome);
        for (i, o) in outcome.iter().enumerate() {
            if first {
                results[i].before = o.misclosure as f32;
            }
            results[i].after = o.residual as f32;
            results[i].normalised = o.normalised.abs() as f32;
        }
        let next = screen(set, settings, &outcome, &active, &state.planes);
        let changed = next.rejected != screened.rejected
            || next.plane_active != screened.plane_active
            || next.control_active != screened.control_active;
        let max_ratio = unknowns
            .list
            .iter()
            .enumerate()
            .map(|(i, _)| step.dx[i].abs() / (step.q[(i, i)].max(1e-300).sqrt() * sigma0.max(1e-9)))
            .fold(0.0f64, f64::max);
        progress(iterations, sigma0);
        last = Some((step, sigma0, redundancy, active));
        screened = next;
        if max_ratio < settings.tolerance && !changed && !first {
            converged = true;
            break;
        }
    }
    let (step, sigma0, redundancy, used) = last.expect("at least one iteration");
    let (q, scale) = final_covariance(
        set, sensor, unknowns, settings, &state, &step, &used, sigma0,
    );
    let cofactor: Vec<f64> = (0..n * n).map(|k| q[(k / n, k % n)]).collect();
    let covariance: Vec<f64> = cofactor.iter().map(|q| scale * q).collect();
    let Screened {
        rejected,
        plane_active,
        control_active,
    } = screened;
    for (i, r) in results.iter_mut().enumerate() {
        r.rejected = rejected[i] || !plane_active[set.points[i].plane as usize];
    }
    let points_rejected = rejected.iter().filter(|&&r| r).count();
    let controls_used = (0..np)
        .filter(|&j| control_active[j] && plane_active[j])
        .count();
    let controls_rejected = set.control_count() - controls_used;
    let planes_rejected = plane_active.iter().filter(|&&a| !a).count();
    let State {
        planes,
        x,
        calibration,
        strips: knots,
        ..
    } = state;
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
        covariance,
        cofactor,
        points_used: results.iter().filter(|r| !r.rejected).count(),
        points_rejected,
        planes_used: np - planes_rejected,
        planes_rejected,
        controls_used,
        controls_rejected,
        planes,
        plane_active,
        points: results,
        history,
        seconds_per_iteration: start.elapsed().as_secs_f64() / iterations as f64,
        trajectory_correlation_s: settings.trajectory_correlation_s,
        covariance_scale: scale,
    })
}

/// Where the adjustment stands: the unknowns, the planes, and each point's observation
/// residuals (the next linearisation point is l + v).
#[derive(Debug, Clone)]
pub struct State {
    pub planes: Vec<PlaneState>,
    /// The reduced unknowns, in [`Unknowns::list`] order.
    pub x: Vec<f64>,
    pub calibration: [f64; 9],
    /// Per strip, its corrections at its knots.
    pub strips: Vec<Vec<[f64; 6]>>,
    pub v: Vec<[f32; 8]>,
}

impl State {
    /// The pass over the tie set at this state, with the sensor `model` this state's
    /// calibration gives and the points `active`.
    pub fn pass<'a>(
        &'a self,
        set: &'a TieSet,
        model: &'a crate::sensor::SensorModel,
        unknowns: &'a Unknowns,
        active: &'a [bool],
    ) -> Pass<'a> {
        Pass {
            set,
            model,
            strips: &self.strips,
            planes: &self.planes,
            unknowns,
            v: &self.v,
            active,
        }
    }

    /// Moves the state by the solve's update and takes pass B's observation residuals.
    pub fn apply(&mut self, unknowns: &Unknowns, step: &Step, outcome: &[Outcome]) {
        for (i, u) in unknowns.list.iter().enumerate() {
            self.x[i] += step.dx[i];
            match u.strip {
                None => self.calibration[u.index] += step.dx[i],
                Some(s) => self.strips[s][u.knot][u.index] += step.dx[i],
            }
        }
        for ((plane, block), d) in self.planes.iter_mut().zip(&step.blocks).zip(&step.planes) {
            if block.is_some() {
                plane.update(*d);
            }
        }
        for (v, o) in self.v.iter_mut().zip(outcome) {
            *v = o.v;
        }
    }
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

/// Pass B: every point evaluated again at the pass's state with the solve's update.
pub fn residuals(pass: &Pass<'_>, step: &Step, active: &[bool]) -> Vec<Outcome> {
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
            let dp = step.planes[j];
            let mut ax = a[0] * dp[0] + a[1] * dp[1] + a[2] * dp[2];
            for k in 0..nc {
                ax += a[3 + k] * step.dx[k];
            }
            for (r, &ar) in a.iter().enumerate().skip(3 + nc) {
                if let Some(c) = unknowns.column(p.strip as usize, knot, r) {
                    ax += ar * step.dx[c];
                }
            }
            let e = ax + r.misclosure;
            let redundancy = match &step.blocks[j] {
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

/// σ̂0 and the redundancy from pass B over the points the solve used (`n` reduced unknowns).
pub fn sigma0(
    step: &Step,
    outcome: &[Outcome],
    active: &[bool],
    plane_active: &[bool],
    n: usize,
) -> (f64, f64) {
    let mut omega = step.omega_pseudo;
    let mut used = 0usize;
    for (i, o) in outcome.iter().enumerate() {
        if active[i] {
            omega += o.weighted_square; // vᵀ C_ll⁻¹ v = w e² for a scalar condition
            used += 1;
        }
    }
    let planes_used = (0..plane_active.len())
        .filter(|&j| plane_active[j] && step.blocks[j].is_some())
        .count();
    let redundancy = (used + step.pseudo_count) as f64 - (3 * planes_used + n) as f64;
    let sigma0 = if redundancy > 0.0 {
        (omega / redundancy).sqrt()
    } else {
        1.0
    };
    (sigma0, redundancy)
}

/// What the next iteration uses: points not rejected as blunders, planes and control planes
/// kept.
#[derive(Debug, Clone, PartialEq)]
pub struct Screened {
    pub rejected: Vec<bool>,
    pub plane_active: Vec<bool>,
    pub control_active: Vec<bool>,
}

/// Data snooping (ADJUSTMENT.md §5) on pass B's residuals, for the next iteration: points
/// beyond `snooping`·σ, planes whose robust spread exceeds `plane_rms`·σ or that keep fewer
/// than `min_plane_points`, control planes that disagree with their adjusted tie plane (σ:
/// max(1, the robust σ̂0 of the `active` points)); `planes` are the adjusted ones.
pub fn screen(
    set: &TieSet,
    settings: &Settings,
    outcome: &[Outcome],
    active: &[bool],
    planes: &[PlaneState],
) -> Screened {
    let n_pts = set.points.len();
    let np = set.planes.len();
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
    let scale = robust.max(1.0);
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

/// The reduced unknowns' cofactor matrix after the last solve and the factor that makes it
/// their covariance: σ̂0²·N̄⁻¹, or with correlated trajectory errors max(σ̂0, 1)²·(N̄⁻¹ +
/// N̄⁻¹ M N̄⁻¹), M from the rows at the final state over the points the last solve `used`.
#[allow(clippy::too_many_arguments)]
pub fn final_covariance(
    set: &TieSet,
    sensor: &Sensor,
    unknowns: &Unknowns,
    settings: &Settings,
    state: &State,
    step: &Step,
    used: &[bool],
    sigma0: f64,
) -> (Mat<f64>, f64) {
    let n = unknowns.len();
    let mut q = step.q.clone();
    let mut scale = sigma0 * sigma0;
    if settings.trajectory_correlation_s > 0.0 {
        let model = corrected_sensor(sensor, &state.calibration).model();
        let pass = state.pass(set, &model, unknowns, used);
        let m = super::correlated::trajectory_term(
            &pass,
            &step.blocks,
            settings.trajectory_correlation_s,
        );
        let m = Mat::<f64>::from_fn(n, n, |r, c| m[r * n + c]);
        q = &q + &q * &m * &q;
        // Shared errors are partly taken up by the planes, so the residuals understate the
        // noise and σ̂0 < 1 says nothing about the model: it only scales up.
        scale = scale.max(1.0);
    }
    (q, scale)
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

    /// σ̂0 = √((vᵀPv of the pseudo-observations + Σ w e² of the active points) / r), r = active
    /// points + pseudo-observations − 3 per solved plane − reduced unknowns.
    #[test]
    fn sigma0_counts_only_the_active_points_and_the_solved_planes() {
        let step = Step {
            dx: vec![0.0; 2],
            planes: vec![[0.0; 3]; 2],
            q: Mat::zeros(2, 2),
            blocks: vec![None, None],
            omega_pseudo: 3.0,
            pseudo_count: 4,
        };
        let out: Vec<Outcome> = (0..10).map(|i| outcome(0.0, i as f64)).collect();
        let active: Vec<bool> = (0..10).map(|i| i % 2 == 0).collect();
        let (s0, r) = sigma0(&step, &out, &active, &[true, true], 2);
        // Active: 0, 2, 4, 6, 8 (Σ = 20); r = 5 + 4 − 0 − 2 = 7.
        assert_eq!(r, 7.0);
        assert!((s0 - (23.0f64 / 7.0).sqrt()).abs() < 1e-15, "{s0}");
        // No redundancy: σ̂0 is taken as 1.
        let (s0, r) = sigma0(&step, &out, &[false; 10], &[true, true], 6);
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
