//! Time-correlated trajectory errors in the parameters' covariance.
//!
//! The point-wise stochastic model (ADJUSTMENT.md §4) gives every point its trajectory σ as if
//! each pulse had its own, independent GNSS/IMU error. A real trajectory's errors (and the
//! simulator's) are a first-order Gauss-Markov process with a correlation time τ of the order
//! of a second: the hundreds of points of one plane in one strip share one error, and the
//! point-wise covariance is then optimistic by an order of magnitude (README "Block
//! adjustment"). The estimator is kept (its weights are the point-wise ones, still unbiased)
//! and its covariance is computed for the correlated errors, the "sandwich"
//!
//!   C = N̄⁻¹ (N̄ + M) N̄⁻¹ = N̄⁻¹ + N̄⁻¹ M N̄⁻¹,
//!   M = Σ_k Σ_{i ≠ j, same strip} q_i^k q_j^kᵀ e^{−|t_i − t_j| / τ},   q_i^k = ā_i w_i D_ik σ_ik,
//!
//! (every pair of the block, not only of one strip, when strips flown back to back share one
//! process: `strips_share_trajectory_error`),
//!
//! for the six trajectory components k (north, east, down, roll, pitch, heading; independent of
//! each other), ā_i being point i's row in the reduced unknowns (its plane's three eliminated:
//! a_o − K_jᵀ a_p with K_j = N_jj⁻¹ N_jo from [`super::solve::PlaneBlock`]), w_i its weight, D_ik
//! its condition's partial by trajectory component k and σ_ik that component's σ (smrmsg).
//!
//! The double sum runs per strip (or over the whole flight) in time order. Points are binned
//! by GPS time (bins of τ/100 from t = 0, inside which the correlation is taken as 1: at most
//! 1 % off), and
//! the exponential kernel makes the sum over bin pairs a recursion, F_b = Q_b + e^{−Δt/τ} F_{b−1},
//! Σ_{b, b'} Q_b Q_b'ᵀ e^{−|t_b − t_b'|/τ} = Σ_b (Q_b F_bᵀ + (F_b − Q_b) Q_bᵀ), so the cost is
//! O(row length) per point and O(n²) per bin, not O(points²). Within a bin, a point's row is
//! summed per plane in the row's own m entries and mapped to the reduced unknowns once per
//! (bin, plane). The i = j terms, already in N̄, are taken out exactly.
//!
//! The bins' sums Q_b and the i = j terms add over any partition of the planes ([`Terms`],
//! [`terms`]); only the recursion ([`combine`]) needs them all, so a block's partitions
//! compute their shares where their points are and send n-vectors per bin.
//! Written by hand: no crate does a Gauss-Markov sandwich over a Schur-reduced system.

use std::collections::BTreeMap;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::accumulate::Pass;
use super::solve::PlaneBlock;

/// Bins per correlation time.
const BINS_PER_TAU: f64 = 100.0;

/// A partition's share of M: per (error process, time bin), the six trajectory components'
/// Q_b = Σ q_i^k over its points in the bin (6 × n), and Σ_i Σ_k q_i^k q_i^kᵀ (n × n,
/// row-major), the i = j terms.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Terms {
    pub bins: BTreeMap<(u32, i64), Vec<f64>>,
    pub diagonal: Vec<f64>,
}

impl Terms {
    pub fn zeros(n: usize) -> Terms {
        Terms {
            bins: BTreeMap::new(),
            diagonal: vec![0.0; n * n],
        }
    }

    /// Adds another partition's share.
    pub fn add(&mut self, other: &Terms) {
        for (key, q) in &other.bins {
            match self.bins.get_mut(key) {
                Some(mine) => mine.iter_mut().zip(q).for_each(|(a, b)| *a += b),
                None => {
                    self.bins.insert(*key, q.clone());
                }
            }
        }
        for (a, b) in self.diagonal.iter_mut().zip(&other.diagonal) {
            *a += b;
        }
    }
}

/// M (n × n, row-major) for correlation time `tau` (s), over the points that are active and
/// whose plane has a block. Strips are independent unless the timeline's process runs across
/// them ([`super::timeline::Timeline::across_strips`]: strips flown back to back share one
/// error process): then every pair of points of the block counts, one time-ordered sequence.
pub fn trajectory_term(pass: &Pass<'_>, blocks: &[Option<PlaneBlock>], tau: f64) -> Vec<f64> {
    combine(&terms(pass, blocks, tau), pass.unknowns.len(), tau)
}

/// The share of M of the pass's points (a partition of the block's planes, or all of them).
pub fn terms(pass: &Pass<'_>, blocks: &[Option<PlaneBlock>], tau: f64) -> Terms {
    let u = pass.unknowns;
    let set = pass.set;
    let take = |i: usize| {
        let p = &set.points[i];
        pass.active[i] && blocks[p.plane as usize].is_some()
    };
    let process = |i: usize| {
        if u.timeline.across_strips {
            0
        } else {
            set.points[i].strip
        }
    };
    let mut idx: Vec<usize> = (0..set.points.len()).filter(|&i| take(i)).collect();
    idx.sort_by(|&a, &b| {
        let time = |i: usize| set.points[i].time;
        process(a)
            .cmp(&process(b))
            .then(time(a).total_cmp(&time(b)))
    });
    // Each process's points, in time order.
    let mut runs: Vec<&[usize]> = Vec::new();
    let mut rest = &idx[..];
    while let Some(&first) = rest.first() {
        let len = rest
            .iter()
            .take_while(|&&i| process(i) == process(first))
            .count();
        let (run, tail) = rest.split_at(len);
        runs.push(run);
        rest = tail;
    }
    let sequence = Sequence::new(pass, blocks, tau);
    runs.par_iter()
        .map(|run| sequence.terms(process(run[0]), run))
        .reduce(
            || Terms::zeros(u.len()),
            |mut a, b| {
                a.add(&b);
                a
            },
        )
}

/// M from the merged shares: per process, the recursion over its bins in time order, minus
/// the i = j terms.
pub fn combine(terms: &Terms, n: usize, tau: f64) -> Vec<f64> {
    let h = tau / BINS_PER_TAU;
    let mut total = vec![0.0; n * n];
    let mut f = vec![vec![0.0; n]; 6];
    let mut previous: Option<(u32, i64)> = None;
    for (&(process, b), q) in &terms.bins {
        let decay = match previous {
            Some((p, before)) if p == process => (-((b - before) as f64) * h / tau).exp(),
            _ => 0.0,
        };
        previous = Some((process, b));
        for (k, fk) in f.iter_mut().enumerate() {
            let q = &q[k * n..(k + 1) * n];
            for (fv, qv) in fk.iter_mut().zip(q) {
                *fv = qv + decay * *fv;
            }
            for r in 0..n {
                if q[r] == 0.0 && fk[r] == 0.0 {
                    continue;
                }
                let row = &mut total[r * n..(r + 1) * n];
                for c in 0..n {
                    row[c] += q[r] * fk[c] + (fk[r] - q[r]) * q[c];
                }
            }
        }
    }
    for (t, d) in total.iter_mut().zip(&terms.diagonal) {
        *t -= d;
    }
    // Symmetric by construction up to rounding.
    for r in 0..n {
        for c in r + 1..n {
            let v = 0.5 * (total[r * n + c] + total[c * n + r]);
            total[r * n + c] = v;
            total[c * n + r] = v;
        }
    }
    total
}

/// The points of one error process (a strip, or the whole flight): their share of M.
struct Sequence<'a, 'p> {
    pass: &'a Pass<'p>,
    blocks: &'a [Option<PlaneBlock>],
    tau: f64,
    n: usize,
    m: usize,
}

/// A group of rows: (strip, plane, knot interval).
type Key = (usize, usize, usize);

impl<'a, 'p> Sequence<'a, 'p> {
    fn new(pass: &'a Pass<'p>, blocks: &'a [Option<PlaneBlock>], tau: f64) -> Self {
        Sequence {
            pass,
            blocks,
            tau,
            n: pass.unknowns.len(),
            m: pass.unknowns.row_len(),
        }
    }

    /// ā = T_j a: a point row (or a sum of rows, m entries) of plane j of strip `strip` in
    /// knot interval `knot` in the reduced unknowns.
    fn reduce(&self, (strip, j, knot): Key, a: &[f64], out: &mut [f64]) {
        let block = self.blocks[j].as_ref().expect("only planes with a block");
        for (r, &ar) in a.iter().enumerate().take(self.m).skip(3) {
            if let Some(c) = self.pass.unknowns.column(strip, knot, r) {
                out[c] += ar;
            }
        }
        let nz = block.columns.len();
        for (e, &ae) in a[..3].iter().enumerate() {
            if ae != 0.0 {
                for (&c, &ke) in block.columns.iter().zip(&block.k[e * nz..(e + 1) * nz]) {
                    out[c as usize] -= ke * ae;
                }
            }
        }
    }

    /// The share of M's terms of the points `idx` (time-sorted) of error process `process`.
    fn terms(&self, process: u32, idx: &[usize]) -> Terms {
        let (n, m) = (self.n, self.m);
        let set = self.pass.set;
        let h = self.tau / BINS_PER_TAU;
        let mut out = Terms::zeros(n);
        // Per (strip, plane, knot interval): Σ c_i a_i a_iᵀ (m × m), the i = j terms;
        // c_i = Σ_k (w D_k σ_k)².
        let mut diagonal: BTreeMap<Key, Vec<f64>> = BTreeMap::new();
        // The open bin: per (strip, plane, knot interval), Σ w D_k σ_k a (6 × m).
        let mut bin: BTreeMap<Key, Vec<f64>> = BTreeMap::new();
        let mut open: Option<i64> = None;
        let mut a = vec![0.0; m];
        let flush = |bin: &mut BTreeMap<Key, Vec<f64>>, this: i64, out: &mut Terms| {
            let mut q = vec![0.0; 6 * n];
            for (&j, sums) in bin.iter() {
                for k in 0..6 {
                    self.reduce(j, &sums[k * m..(k + 1) * m], &mut q[k * n..(k + 1) * n]);
                }
            }
            out.bins.insert((process, this), q);
            bin.clear();
        };
        for &i in idx {
            let p = &set.points[i];
            let b = (p.time / h).floor() as i64;
            if let Some(prev) = open
                && prev != b
            {
                flush(&mut bin, prev, &mut out);
            }
            open = Some(b);
            let (row, knot) = self.pass.packed_row(i, &mut a);
            let j = (p.strip as usize, p.plane as usize, knot);
            let sums = bin.entry(j).or_insert_with(|| vec![0.0; 6 * m]);
            let mut c = 0.0;
            for k in 0..6 {
                let s = row.weight * row.d[k] * f64::from(p.sigma[k]);
                c += s * s;
                for (x, &ar) in sums[k * m..(k + 1) * m].iter_mut().zip(&a) {
                    *x += s * ar;
                }
            }
            let d = diagonal.entry(j).or_insert_with(|| vec![0.0; m * m]);
            for r in 0..m {
                let car = c * a[r];
                for t in 0..m {
                    d[r * m + t] += car * a[t];
                }
            }
        }
        if let Some(b) = open {
            flush(&mut bin, b, &mut out);
        }
        // T_j D_j T_jᵀ per plane.
        for (j, d) in &diagonal {
            // Y = T_j D_j (n × m), column by column.
            let mut y = vec![0.0; n * m];
            let mut col = vec![0.0; m];
            let mut reduced = vec![0.0; n];
            for t in 0..m {
                for r in 0..m {
                    col[r] = d[r * m + t];
                }
                reduced.iter_mut().for_each(|v| *v = 0.0);
                self.reduce(*j, &col, &mut reduced);
                for c in 0..n {
                    y[c * m + t] = reduced[c];
                }
            }
            // Z = Y T_jᵀ: column c' of Z is T_j applied to row c' of Y.
            for c2 in 0..n {
                reduced.iter_mut().for_each(|v| *v = 0.0);
                self.reduce(*j, &y[c2 * m..(c2 + 1) * m], &mut reduced);
                for (c, r) in reduced.iter().enumerate() {
                    out.diagonal[c * n + c2] += r;
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::adjust::model::PlaneState;
    use crate::adjust::solve::solve;
    use crate::adjust::synthetic::synthetic;
    use crate::adjust::unknowns::Unknowns;

    /// The binned recursion against the plain double sum over every pair of points of a strip.
    #[test]
    fn binned_recursion_matches_the_double_sum() {
        recursion_against_double_sum(false);
    }

    /// The same with one process across the strips: pairs of different strips count too.
    #[test]
    fn one_process_across_strips_matches_the_double_sum() {
        recursion_against_double_sum(true);
    }

    fn recursion_against_double_sum(across: bool) {
        let (set, sensor) = synthetic(3000, 30, 3, 11);
        let estimate: Vec<String> = [
            "scan_angle_offset",
            "boresight_y",
            "strip_down",
            "strip_roll",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let mut u = Unknowns::new(
            &estimate,
            Some("S01"),
            &Default::default(),
            &set.strip_names,
        )
        .unwrap();
        u.timeline.across_strips = across;
        let model = sensor.model();
        let planes: Vec<PlaneState> = set
            .planes
            .iter()
            .map(|p| PlaneState::new(p.normal, p.centre))
            .collect();
        let strips = vec![vec![[0.0; 6]]; set.strip_names.len()];
        let v = vec![[0.0f32; 8]; set.points.len()];
        let active = vec![true; set.points.len()];
        let pass = Pass {
            set: &set,
            model: &model,
            strips: &strips,
            planes: &planes,
            unknowns: &u,
            v: &v,
            active: &active,
        };
        let sums = pass.accumulate();
        let on = vec![true; set.planes.len()];
        let off = vec![false; set.planes.len()];
        let step = solve(
            &set,
            &u,
            &sums,
            &planes,
            &on,
            &off,
            &vec![0.0; u.len()],
            Default::default(),
        )
        .unwrap();
        let tau = 1.5;
        let got = trajectory_term(&pass, &step.blocks, tau);
        // Brute force: every point's q^k in the reduced unknowns, every pair of one strip.
        let (n, m) = (u.len(), u.row_len());
        let mut q: Vec<(usize, f64, [Vec<f64>; 6])> = Vec::new();
        let mut a = vec![0.0; m];
        for (i, p) in set.points.iter().enumerate() {
            let Some(b) = &step.blocks[p.plane as usize] else {
                continue;
            };
            let (row, _) = pass.packed_row(i, &mut a);
            let knot = u.timeline.locate(p.strip as usize, p.time).0;
            // ā = a_o − (N_jj⁻¹ N_jo)ᵀ a_p.
            let mut abar = vec![0.0; n];
            for (r, &ar) in a.iter().enumerate().skip(3) {
                if let Some(c) = u.column(p.strip as usize, knot, r) {
                    abar[c] += ar;
                }
            }
            let ap = b.inv * nalgebra::Vector3::new(a[0], a[1], a[2]);
            let nz = b.columns.len();
            for (x, &c) in b.columns.iter().enumerate() {
                abar[c as usize] -= (0..3).map(|e| ap[e] * b.n_jo[e * nz + x]).sum::<f64>();
            }
            let qk = std::array::from_fn(|k| {
                let s = row.weight * row.d[k] * f64::from(p.sigma[k]);
                abar.iter().map(|x| s * x).collect()
            });
            q.push((p.strip as usize, p.time, qk));
        }
        let mut want = vec![0.0; n * n];
        for (x, (sx, tx, qx)) in q.iter().enumerate() {
            for (sy, ty, qy) in &q[x + 1..] {
                if sx != sy && !across {
                    continue;
                }
                let rho = (-(tx - ty).abs() / tau).exp();
                for k in 0..6 {
                    for r in 0..n {
                        for c in 0..n {
                            want[r * n + c] += rho * (qx[k][r] * qy[k][c] + qy[k][r] * qx[k][c]);
                        }
                    }
                }
            }
        }
        let scale = want.iter().fold(0.0f64, |a, b| a.max(b.abs()));
        assert!(scale > 0.0);
        if across {
            // The pairs across strips change M beyond the tolerance below.
            let mut apart_u = u.clone();
            apart_u.timeline.across_strips = false;
            let pass = Pass {
                unknowns: &apart_u,
                ..pass
            };
            let apart = trajectory_term(&pass, &step.blocks, tau);
            let moved = apart
                .iter()
                .zip(&got)
                .fold(0.0f64, |a, (x, y)| a.max((x - y).abs()));
            assert!(
                moved > 0.1 * scale,
                "cross-strip pairs moved M by {moved:e} of {scale:e}"
            );
        }
        for (g, w) in got.iter().zip(&want) {
            assert!(
                (g - w).abs() <= 0.02 * scale,
                "{g:e} vs {w:e} (largest {scale:e})"
            );
        }
        // And it matters here: for some unknown the shared errors' variance (N̄⁻¹ M N̄⁻¹)_ii
        // exceeds the point-wise one (N̄⁻¹)_ii, so the comparison above is not of negligibles.
        let grows = (0..n).any(|i| {
            let qmq: f64 = (0..n)
                .flat_map(|r| (0..n).map(move |c| (r, c)))
                .map(|(r, c)| step.q[(i, r)] * want[r * n + c] * step.q[(c, i)])
                .sum();
            qmq > step.q[(i, i)]
        });
        assert!(grows, "the shared errors should matter in this block");
    }
}
