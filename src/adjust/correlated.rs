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
//! O(row length) per point and O(|Q_b| · p) per bin for p kept columns, not O(points²).
//! Within a bin, a point's row is
//! summed per plane in the row's own m entries and mapped to the reduced unknowns once per
//! (bin, plane). The i = j terms, already in N̄, are taken out exactly.
//!
//! The bins' sums Q_b and the i = j terms add over any partition of the planes ([`Terms`],
//! [`terms`]); only the recursion ([`SharedErrors`]) needs them all, so a block's partitions
//! compute their shares where their points are and send them. Both are sparse: a bin's points
//! touch the calibration, their strip's knots next to them and the knots of the strips that
//! share their planes, so Q_b holds a few dozen of the n reduced unknowns, and the i = j terms
//! the pairs that one plane couples. M itself is not formed: it couples every unknown a
//! process's bins touch with every other (dense over a strip and its neighbours), and the
//! covariance needs only Xᵀ M X for the columns X of N̄⁻¹ it keeps ([`super::covariance`]):
//! with P_b = Xᵀ Q_b, the recursion runs over the P_b (p wide) and the double sum becomes
//! one matrix product ([`SharedErrors::quadratic`]).
//! Written by hand: no crate does a Gauss-Markov sandwich over a Schur-reduced system.

use std::collections::BTreeMap;

use faer::{Mat, MatRef};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::accumulate::Pass;
use super::solve::{Entry, PlaneBlock, Upper, merge_entries};
use super::tieset::PlanePoint;

/// Bins per correlation time.
const BINS_PER_TAU: f64 = 100.0;

/// Time bins whose P_b [`SharedErrors::quadratic`] holds at once (two 6·bins × p matrices).
pub const BINS_AT_ONCE: usize = 512;

/// The symmetric part of a square matrix, ½ (C + Cᵀ): what rounding leaves of a sum that is
/// symmetric by construction.
pub fn symmetric(c: MatRef<'_, f64>) -> Mat<f64> {
    Mat::from_fn(c.nrows(), c.ncols(), |r, k| 0.5 * (c[(r, k)] + c[(k, r)]))
}

/// One time bin's Q_b: per trajectory component k, Σ q_i^k over the bin's points, at the
/// reduced unknowns they touch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Bin {
    /// The reduced unknowns touched, ascending.
    pub columns: Vec<u32>,
    /// Q_b^k at `columns`, 6 × columns.len(), row-major (component k in row k).
    pub values: Vec<f64>,
}

impl Bin {
    /// This bin's and another's sums at the union of their columns (a two-pointer merge).
    fn add(&self, other: &Bin) -> Bin {
        let (a, b) = (&self.columns, &other.columns);
        let (na, nb) = (a.len(), b.len());
        let mut columns = Vec::with_capacity(na.max(nb));
        // Per merged column: its index in self and in other, if any.
        let mut from = Vec::with_capacity(na.max(nb));
        let (mut i, mut j) = (0, 0);
        while i < na || j < nb {
            let take_a = j == nb || (i < na && a[i] <= b[j]);
            let take_b = i == na || (j < nb && b[j] <= a[i]);
            columns.push(if take_a { a[i] } else { b[j] });
            from.push((take_a.then_some(i), take_b.then_some(j)));
            i += usize::from(take_a);
            j += usize::from(take_b);
        }
        let nz = columns.len();
        let mut values = vec![0.0; 6 * nz];
        for k in 0..6 {
            for (x, &(ia, ib)) in from.iter().enumerate() {
                values[k * nz + x] = ia.map_or(0.0, |ia| self.values[k * na + ia])
                    + ib.map_or(0.0, |ib| other.values[k * nb + ib]);
            }
        }
        Bin { columns, values }
    }

    /// Whether its columns and values are what [`Bin`] promises for order `n`.
    fn is_valid(&self, n: usize) -> bool {
        self.values.len() == 6 * self.columns.len()
            && self.columns.windows(2).all(|w| w[0] < w[1])
            && self.columns.last().is_none_or(|&c| (c as usize) < n)
            && self.values.iter().all(|v| v.is_finite())
    }
}

/// One knot interval's share of the interpolation residual's kernel beyond the exponential one
/// (knot residual only): S_a^k = Σ_i φ_a(t_i) q_i^k for φ = [e^(−u), e^(−(h−u)), 1 − α, α],
/// u = (t − t_k)/τ, h = (t_{k+1} − t_k)/τ, α = u/h.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Ends {
    /// ρ = e^(−h), the correlation of the interval's two knots.
    pub rho: f64,
    pub sums: [Bin; 4],
}

/// A partition's share of M: per (error process, time bin) its [`Bin`], and Σ_i Σ_k q_i^k
/// q_i^kᵀ, the i = j terms, as the entries of its upper triangle. Under the knot residual
/// ([`super::timeline::Timeline::knot_residual`]) each knot interval is its own process, with
/// its [`Ends`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Terms {
    /// n, the reduced unknowns.
    pub order: usize,
    pub bins: BTreeMap<(u32, i64), Bin>,
    /// Per knot interval (its process), knot residual only.
    #[serde(default)]
    pub intervals: BTreeMap<u32, Ends>,
    /// The i = j terms' upper triangle, ascending (column, row).
    pub diagonal: Vec<Entry>,
}

impl Terms {
    pub fn zeros(n: usize) -> Terms {
        Terms {
            order: n,
            bins: BTreeMap::new(),
            intervals: BTreeMap::new(),
            diagonal: Vec::new(),
        }
    }

    /// Adds another partition's share.
    pub fn add(&mut self, other: &Terms) {
        for (key, q) in &other.bins {
            match self.bins.get_mut(key) {
                Some(mine) => *mine = mine.add(q),
                None => {
                    self.bins.insert(*key, q.clone());
                }
            }
        }
        for (key, e) in &other.intervals {
            match self.intervals.get_mut(key) {
                Some(mine) => {
                    mine.sums = std::array::from_fn(|a| mine.sums[a].add(&e.sums[a]));
                }
                None => {
                    self.intervals.insert(*key, e.clone());
                }
            }
        }
        self.diagonal = merge_entries(&self.diagonal, &other.diagonal);
    }

    /// Whether it is what [`Terms`] promises (a share that came over the wire).
    pub fn check(&self) -> crate::Result<()> {
        let n = self.order;
        let bins = self.bins.values().all(|b| b.is_valid(n))
            && self
                .intervals
                .values()
                .all(|e| e.rho > 0.0 && e.rho <= 1.0 && e.sums.iter().all(|b| b.is_valid(n)));
        let diagonal = self
            .diagonal
            .windows(2)
            .all(|w| (w[0].column, w[0].row) < (w[1].column, w[1].row))
            && self
                .diagonal
                .iter()
                .all(|e| e.row <= e.column && (e.column as usize) < n && e.value.is_finite());
        if bins && diagonal {
            Ok(())
        } else {
            Err(crate::Error::Internal(format!(
                "a correlated-errors share of order {n} with columns out of order, out of range or not finite"
            )))
        }
    }
}

/// M (n × n, row-major) for correlation time `tau` (s), over the points that are active and
/// whose plane has a block. Strips are independent unless the timeline's process runs across
/// them ([`super::timeline::Timeline::across_strips`]: strips flown back to back share one
/// error process): then every pair of points of the block counts, one time-ordered sequence.
/// Dense: for tests and small blocks.
pub fn trajectory_term(pass: &Pass<'_>, blocks: &[Option<PlaneBlock>], tau: f64) -> Vec<f64> {
    SharedErrors::new(&terms(pass, blocks, tau), tau).dense()
}

/// The share of M of the pass's points (a partition of the block's planes, or all of them).
/// Under the knot residual, the trajectory components that strip corrections model (their
/// [`super::Unknowns::strip_kinds`]) count per knot interval, what the knots leave; the
/// others, which no knot absorbs, count as the whole process.
pub fn terms(pass: &Pass<'_>, blocks: &[Option<PlaneBlock>], tau: f64) -> Terms {
    let u = pass.unknowns;
    let sequence = Sequence::new(pass, blocks, tau);
    let residual = knot_residual(u);
    let modeled: [bool; 6] = std::array::from_fn(|k| residual && u.strip_kinds.contains(&k));
    let mut out = Terms::zeros(u.len());
    // Each strip's knot intervals are processes of their own, numbered across the strips;
    // the whole processes follow them.
    let first_interval: Vec<u32> = u
        .timeline
        .knots
        .iter()
        .scan(0u32, |next, k| {
            let first = *next;
            *next += k.len() as u32;
            Some(first)
        })
        .collect();
    let intervals: u32 = u.timeline.knots.iter().map(|k| k.len() as u32).sum();
    // A strip with one knot has no interval: its knot is a constant correction, and the
    // process counts whole there, as under constant corrections.
    let timed = |p: &PlanePoint| u.timeline.knots[p.strip as usize].len() >= 2;
    let offset = if residual { intervals } else { 0 };
    let whole = |p: &PlanePoint| offset + if u.timeline.across_strips { 0 } else { p.strip };
    if modeled.contains(&true) {
        let interval = |p: &PlanePoint| {
            timed(p).then(|| {
                first_interval[p.strip as usize]
                    + u.timeline.locate(p.strip as usize, p.time).0 as u32
            })
        };
        let part = Components {
            counted: modeled,
            residual: true,
        };
        out.add(&sequence.processes(interval, part));
        let part = Components {
            counted: modeled,
            residual: false,
        };
        out.add(&sequence.processes(|p| (!timed(p)).then(|| whole(p)), part));
    }
    if modeled.contains(&false) {
        let part = Components {
            counted: modeled.map(|m| !m),
            residual: false,
        };
        out.add(&sequence.processes(|p| Some(whole(p)), part));
    }
    out
}

/// Which trajectory components one grouping of the points counts, and whether as the knots'
/// interpolation residual (with the [`Ends`]' sums).
#[derive(Clone, Copy)]
struct Components {
    counted: [bool; 6],
    residual: bool,
}

/// Whether the sandwich counts only the knots' interpolation residual (gauss-markov knots and
/// [`super::timeline::Timeline::knot_residual`]).
pub fn knot_residual(u: &super::Unknowns) -> bool {
    u.timeline.knot_residual && u.timeline.model == super::timeline::CorrectionModel::GaussMarkov
}

/// The interpolation residual's kernel beyond the exponential one, φ(s)ᵀ G φ(t) for the
/// [`Ends`]' φ: with r(t) = x(t) − (1 − α) x_k − α x_{k+1},
/// E[r(s) r(t)]/σ² = e^(−|s−t|/τ) − (1−α_t) e^(−u_s) − α_t e^(−(h−u_s)) − (1−α_s) e^(−u_t)
/// − α_s e^(−(h−u_t)) + (1−α_s)(1−α_t) + α_s α_t + ((1−α_s) α_t + α_s (1−α_t)) ρ.
fn residual_gram(rho: f64) -> [[f64; 4]; 4] {
    [
        [0.0, 0.0, -1.0, 0.0],
        [0.0, 0.0, 0.0, -1.0],
        [-1.0, 0.0, 1.0, rho],
        [0.0, -1.0, rho, 1.0],
    ]
}

/// M as an operator, from the merged shares: per process the recursion over its bins in time
/// order, minus the i = j terms.
pub struct SharedErrors<'a> {
    terms: &'a Terms,
    /// Per bin (in the map's order), the correlation with the bin before it in its process
    /// (0 for a process's first bin).
    decay: Vec<f64>,
}

impl<'a> SharedErrors<'a> {
    pub fn new(terms: &'a Terms, tau: f64) -> SharedErrors<'a> {
        let h = tau / BINS_PER_TAU;
        let mut previous: Option<(u32, i64)> = None;
        let decay = terms
            .bins
            .keys()
            .map(|&(process, b)| {
                let d = match previous {
                    Some((p, before)) if p == process => (-((b - before) as f64) * h / tau).exp(),
                    _ => 0.0,
                };
                previous = Some((process, b));
                d
            })
            .collect();
        SharedErrors { terms, decay }
    }

    /// n.
    pub fn order(&self) -> usize {
        self.terms.order
    }

    /// Xᵀ M X for X n × p (the columns of N̄⁻¹ a covariance block keeps), symmetric. With
    /// P_b^k = Xᵀ Q_b^k and F_b^k = Σ_{b' ≤ b} ρ(b, b') P_b'^k (the recursion forward in time),
    /// the double sum over bins is Σ_b P_b F_bᵀ + its transpose − Σ_b P_b P_bᵀ, the symmetric
    /// part of Σ_b P_b (2F_b − P_b)ᵀ; minus Xᵀ D X, D the i = j terms. The bins stream through
    /// in chunks of [`BINS_AT_ONCE`] (one matrix product each), so memory does not grow with
    /// the flight's length.
    pub fn quadratic(&self, x: MatRef<'_, f64>) -> Mat<f64> {
        let (n, p) = (self.order(), x.ncols());
        assert_eq!(x.nrows(), n, "X has a row per reduced unknown");
        // X row-major: a column of Q_b picks a row of X.
        let mut xr = vec![0.0; n * p];
        for j in 0..p {
            for (i, v) in x.col(j).iter().enumerate() {
                xr[i * p + j] = *v;
            }
        }
        let bins: Vec<&Bin> = self.terms.bins.values().collect();
        let mut out = Mat::<f64>::zeros(p, p);
        // F of the bin before the chunk (6 × p).
        let mut f = vec![0.0; 6 * p];
        for (chunk, decay) in bins
            .chunks(BINS_AT_ONCE)
            .zip(self.decay.chunks(BINS_AT_ONCE))
        {
            // P: row 6b + k is P_b^kᵀ.
            let mut pm = vec![0.0; 6 * chunk.len() * p];
            pm.par_chunks_mut(6 * p.max(1))
                .zip(chunk)
                .for_each(|(rows, bin)| {
                    let nz = bin.columns.len();
                    for k in 0..6 {
                        let row = &mut rows[k * p..(k + 1) * p];
                        for (&c, &q) in bin.columns.iter().zip(&bin.values[k * nz..(k + 1) * nz]) {
                            let xc = &xr[c as usize * p..(c as usize + 1) * p];
                            for (r, v) in row.iter_mut().zip(xc) {
                                *r += q * v;
                            }
                        }
                    }
                });
            // H = 2F − P, F by the recursion.
            let mut h = vec![0.0; pm.len()];
            for (b, &d) in decay.iter().enumerate() {
                let rows = 6 * b * p..6 * (b + 1) * p;
                for ((fv, pv), hv) in f.iter_mut().zip(&pm[rows.clone()]).zip(&mut h[rows]) {
                    *fv = pv + d * *fv;
                    *hv = 2.0 * *fv - pv;
                }
            }
            let rows = 6 * chunk.len();
            let pm = MatRef::from_row_major_slice(&pm, rows, p);
            let h = MatRef::from_row_major_slice(&h, rows, p);
            out += pm.transpose() * h;
        }
        // The knot intervals' Σ_k Σ_{a,b} G_ab (Xᵀ S_a^k)(Xᵀ S_b^k)ᵀ: rows 24e + 6a + k of P
        // are (Xᵀ S_a^k)ᵀ of interval e, and of H Σ_b G_ab's.
        let intervals: Vec<&Ends> = self.terms.intervals.values().collect();
        for chunk in intervals.chunks(BINS_AT_ONCE) {
            let mut pm = vec![0.0; 24 * chunk.len() * p];
            let mut h = vec![0.0; pm.len()];
            pm.par_chunks_mut(24 * p.max(1))
                .zip(h.par_chunks_mut(24 * p.max(1)))
                .zip(chunk)
                .for_each(|((rows, hrows), ends)| {
                    for (a, bin) in ends.sums.iter().enumerate() {
                        let nz = bin.columns.len();
                        for k in 0..6 {
                            let row = &mut rows[(6 * a + k) * p..(6 * a + k + 1) * p];
                            for (&c, &q) in
                                bin.columns.iter().zip(&bin.values[k * nz..(k + 1) * nz])
                            {
                                let xc = &xr[c as usize * p..(c as usize + 1) * p];
                                for (r, v) in row.iter_mut().zip(xc) {
                                    *r += q * v;
                                }
                            }
                        }
                    }
                    let g = residual_gram(ends.rho);
                    for (a, ga) in g.iter().enumerate() {
                        for (b, &gab) in ga.iter().enumerate() {
                            if gab == 0.0 {
                                continue;
                            }
                            for k in 0..6 {
                                let (ra, rb) = ((6 * a + k) * p, (6 * b + k) * p);
                                for x in 0..p {
                                    hrows[ra + x] += gab * rows[rb + x];
                                }
                            }
                        }
                    }
                });
            let rows = 24 * chunk.len();
            let pm = MatRef::from_row_major_slice(&pm, rows, p);
            let h = MatRef::from_row_major_slice(&h, rows, p);
            out += pm.transpose() * h;
        }
        // − Xᵀ (D X), D X from D's upper triangle, in bands of X's columns side by side.
        let width = p.div_ceil(rayon::current_num_threads()).clamp(1, 64);
        let bands: Vec<(usize, Vec<f64>)> = (0..p)
            .step_by(width)
            .collect::<Vec<_>>()
            .into_par_iter()
            .map(|j0| {
                let w = width.min(p - j0);
                let mut dx = vec![0.0; n * w];
                for e in &self.terms.diagonal {
                    let (r, c) = (e.row as usize, e.column as usize);
                    let (xc, xr_) = (
                        &xr[c * p + j0..c * p + j0 + w],
                        &xr[r * p + j0..r * p + j0 + w],
                    );
                    for (d, x) in dx[r * w..(r + 1) * w].iter_mut().zip(xc) {
                        *d += e.value * x;
                    }
                    if r != c {
                        for (d, x) in dx[c * w..(c + 1) * w].iter_mut().zip(xr_) {
                            *d += e.value * x;
                        }
                    }
                }
                (j0, dx)
            })
            .collect();
        let xr = MatRef::from_row_major_slice(&xr, n, p);
        for (j0, dx) in &bands {
            let w = dx.len() / n.max(1);
            let dx = MatRef::from_row_major_slice(dx, n, w);
            let mut part = out.subcols_mut(*j0, w);
            part -= xr.transpose() * dx;
        }
        symmetric(out.as_ref())
    }

    /// M, n × n row-major (symmetric).
    pub fn dense(&self) -> Vec<f64> {
        let n = self.order();
        let m = self.quadratic(Mat::<f64>::identity(n, n).as_ref());
        (0..n * n).map(|k| m[(k / n, k % n)]).collect()
    }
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

/// T_j of one group of rows: how a point row (m entries) maps to the reduced unknowns,
/// ā = T_j a = a_o − K_jᵀ a_p, at the columns it touches.
struct Reducer {
    /// The reduced unknowns touched, ascending.
    columns: Vec<u32>,
    /// T_j at `columns`: columns.len() × m, row-major.
    t: Vec<f64>,
}

impl Reducer {
    /// T_j a (columns.len() values).
    fn times<'s>(&'s self, a: &'s [f64]) -> impl Iterator<Item = f64> + 's {
        let m = a.len();
        self.t
            .chunks_exact(m)
            .map(move |row| row.iter().zip(a).map(|(t, a)| t * a).sum())
    }
}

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

    /// The share of M of the active points with a plane block, grouped into error processes
    /// by `process` (each one's points in time order; None: not in this grouping), counting
    /// the `part` components.
    fn processes(
        &self,
        process: impl Fn(&PlanePoint) -> Option<u32> + Sync,
        part: Components,
    ) -> Terms {
        let (pass, set) = (self.pass, self.pass.set);
        // Each point's process once (it may locate the point's knot interval), then the
        // points sorted by process and time.
        let mut keyed: Vec<(u32, usize)> = (0..set.points.len())
            .filter(|&i| pass.active[i] && self.blocks[set.points[i].plane as usize].is_some())
            .filter_map(|i| Some((process(&set.points[i])?, i)))
            .collect();
        keyed.sort_by(|&(pa, a), &(pb, b)| {
            pa.cmp(&pb)
                .then(set.points[a].time.total_cmp(&set.points[b].time))
        });
        let idx: Vec<usize> = keyed.iter().map(|&(_, i)| i).collect();
        let mut runs: Vec<(u32, &[usize])> = Vec::new();
        let (mut rest, mut keys) = (&idx[..], &keyed[..]);
        while let Some(&(first, _)) = keys.first() {
            let len = keys.iter().take_while(|&&(k, _)| k == first).count();
            let (run, tail) = rest.split_at(len);
            runs.push((first, run));
            (rest, keys) = (tail, &keys[len..]);
        }
        runs.par_iter()
            .map(|&(process, run)| self.terms(process, run, part))
            .reduce(
                || Terms::zeros(self.n),
                |mut a, b| {
                    a.add(&b);
                    a
                },
            )
    }

    /// T_j of plane j of strip `strip` in knot interval `knot`.
    fn reducer(&self, (strip, j, knot): Key) -> Reducer {
        let block = self.blocks[j].as_ref().expect("only planes with a block");
        let m = self.m;
        let own: Vec<(usize, u32)> = (3..m)
            .filter_map(|r| Some((r, self.pass.unknowns.column(strip, knot, r)? as u32)))
            .collect();
        let mut columns: Vec<u32> = own.iter().map(|&(_, c)| c).collect();
        columns.extend_from_slice(&block.columns);
        columns.sort_unstable();
        columns.dedup();
        let place = |c: u32| columns.binary_search(&c).expect("a column of the union");
        let mut t = vec![0.0; columns.len() * m];
        for &(r, c) in &own {
            t[place(c) * m + r] += 1.0;
        }
        let nz = block.columns.len();
        for e in 0..3 {
            for (&c, &ke) in block.columns.iter().zip(&block.k[e * nz..(e + 1) * nz]) {
                t[place(c) * m + e] -= ke;
            }
        }
        Reducer { columns, t }
    }

    /// The groups' sums (6 rows of m from `offset` in each group's values) mapped to the
    /// reduced unknowns through their [`Reducer`]s and summed: one [`Bin`]. `scratch` (6 × n)
    /// comes back zeroed, `touched` empty.
    fn gather<'g>(
        &self,
        groups: impl Iterator<Item = (&'g Key, &'g Vec<f64>)>,
        offset: usize,
        reducers: &BTreeMap<Key, Reducer>,
        scratch: &mut [f64],
        touched: &mut Vec<u32>,
    ) -> Bin {
        let (n, m) = (self.n, self.m);
        for (j, sums) in groups {
            let t = &reducers[j];
            touched.extend_from_slice(&t.columns);
            for k in 0..6 {
                let row = &sums[offset + k * m..offset + (k + 1) * m];
                for (&c, v) in t.columns.iter().zip(t.times(row)) {
                    scratch[k * n + c as usize] += v;
                }
            }
        }
        touched.sort_unstable();
        touched.dedup();
        let nz = touched.len();
        let mut values = vec![0.0; 6 * nz];
        for k in 0..6 {
            for (x, &c) in touched.iter().enumerate() {
                let slot = &mut scratch[k * n + c as usize];
                values[k * nz + x] = *slot;
                *slot = 0.0;
            }
        }
        Bin {
            columns: std::mem::take(touched),
            values,
        }
    }

    /// The share of M's terms of the points `idx` (time-sorted) of error process `process`,
    /// the `part` components.
    fn terms(&self, process: u32, idx: &[usize], part: Components) -> Terms {
        let (n, m) = (self.n, self.m);
        let set = self.pass.set;
        let h = self.tau / BINS_PER_TAU;
        let mut out = Terms::zeros(n);
        let mut reducers: BTreeMap<Key, Reducer> = BTreeMap::new();
        // Per (strip, plane, knot interval): Σ c_i a_i a_iᵀ (m × m), the i = j terms;
        // c_i = Σ_k (w D_k σ_k)².
        let mut diagonal: BTreeMap<Key, Vec<f64>> = BTreeMap::new();
        // The open bin: per (strip, plane, knot interval), Σ w D_k σ_k a (6 × m).
        let mut bin: BTreeMap<Key, Vec<f64>> = BTreeMap::new();
        let mut open: Option<i64> = None;
        let mut a = vec![0.0; m];
        // A bin's Q_b, summed over its groups at all n (6 × n), with the columns touched.
        let mut scratch = vec![0.0; 6 * n];
        let mut touched: Vec<u32> = Vec::new();
        // The knot interval's φ-weighted sums (knot residual): per group 4 × 6 × m.
        let residual = part.residual;
        let mut ends: BTreeMap<Key, Vec<f64>> = BTreeMap::new();
        let mut interval = (0.0, 0.0);
        for &i in idx {
            let p = &set.points[i];
            let b = (p.time / h).floor() as i64;
            if let Some(prev) = open
                && prev != b
            {
                let q = self.gather(bin.iter(), 0, &reducers, &mut scratch, &mut touched);
                out.bins.insert((process, prev), q);
                bin.clear();
            }
            open = Some(b);
            let (row, knot) = self.pass.packed_row(i, &mut a);
            let j = (p.strip as usize, p.plane as usize, knot);
            reducers.entry(j).or_insert_with(|| self.reducer(j));
            let sums = bin.entry(j).or_insert_with(|| vec![0.0; 6 * m]);
            let phi = if residual {
                let k = &self.pass.unknowns.timeline.knots[p.strip as usize];
                interval = (k[knot], *k.get(knot + 1).unwrap_or(&k[knot]));
                let hh = (interval.1 - interval.0) / self.tau;
                let u = ((p.time - interval.0) / self.tau).clamp(0.0, hh);
                let alpha = if hh > 0.0 { u / hh } else { 0.0 };
                Some([(-u).exp(), (-(hh - u)).exp(), 1.0 - alpha, alpha])
            } else {
                None
            };
            let mut c = 0.0;
            for k in (0..6).filter(|&k| part.counted[k]) {
                let s = row.weight * row.d[k] * f64::from(p.sigma[k]);
                c += s * s;
                for (x, &ar) in sums[k * m..(k + 1) * m].iter_mut().zip(&a) {
                    *x += s * ar;
                }
                if let Some(phi) = phi {
                    let e = ends.entry(j).or_insert_with(|| vec![0.0; 24 * m]);
                    for (f, fa) in phi.iter().enumerate() {
                        let at = (6 * f + k) * m;
                        for (x, &ar) in e[at..at + m].iter_mut().zip(&a) {
                            *x += fa * s * ar;
                        }
                    }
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
            let q = self.gather(bin.iter(), 0, &reducers, &mut scratch, &mut touched);
            out.bins.insert((process, b), q);
        }
        if residual && !ends.is_empty() {
            let sums = std::array::from_fn(|f| {
                let at = 6 * f * m;
                self.gather(ends.iter(), at, &reducers, &mut scratch, &mut touched)
            });
            let rho = (-(interval.1 - interval.0) / self.tau).exp();
            out.intervals.insert(process, Ends { rho, sums });
        }
        // T_j D_j T_jᵀ per group, at its columns.
        let mut upper = Upper::new(n);
        for (j, d) in &diagonal {
            let t = &reducers[j];
            let nz = t.columns.len();
            // Y = T_j D_j (nz × m).
            let mut y = vec![0.0; nz * m];
            for x in 0..nz {
                let trow = &t.t[x * m..(x + 1) * m];
                for (r, &tr) in trow.iter().enumerate() {
                    if tr == 0.0 {
                        continue;
                    }
                    for (yv, dv) in y[x * m..(x + 1) * m].iter_mut().zip(&d[r * m..(r + 1) * m]) {
                        *yv += tr * dv;
                    }
                }
            }
            // Z = Y T_jᵀ, its upper triangle.
            for x in 0..nz {
                for x2 in x..nz {
                    let v: f64 = y[x * m..(x + 1) * m]
                        .iter()
                        .zip(&t.t[x2 * m..(x2 + 1) * m])
                        .map(|(a, b)| a * b)
                        .sum();
                    *upper.at(t.columns[x] as usize, t.columns[x2] as usize) += v;
                }
            }
        }
        out.diagonal = upper.into_entries();
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::adjust::solve::solve;
    use crate::adjust::synthetic::{Start, synthetic};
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
        let start = Start::of(&set, &u);
        let pass = start.pass(&set, &model, &u);
        let step = first_step(&pass, &start);
        let tau = 1.5;
        let got = trajectory_term(&pass, &step.blocks, tau);
        // Brute force: every point's q^k in the reduced unknowns, every pair of one strip.
        let n = u.len();
        let q = point_rows(&pass, &step.blocks);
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

    /// The knot residual's M against the plain double sum: for the components the strip
    /// corrections model (down, roll), over every pair of points of one knot interval, each
    /// pair's residual covariance c_sᵀ K c_t from the process's kernel K at (t, t_k, t_{k+1})
    /// with c = (1, −(1 − α), −α), and each point's own term (E[r(t)²]/σ² − 1) q qᵀ; for the
    /// others (no knot absorbs them), over every pair of one strip with the whole process's
    /// e^(−|s−t|/τ). Knots 0.8 τ apart, so the residual is far from zero; with the whole
    /// process for all six, M differs beyond the tolerance.
    #[test]
    fn knot_residual_matches_the_double_sum() {
        use crate::adjust::synthetic::GaussMarkovBlock;
        let estimate = [
            "scan_angle_offset",
            "boresight_y",
            "strip_down",
            "strip_roll",
        ];
        let tau = 6.0;
        let b = GaussMarkovBlock::new((3000, 30, 3), 8, &estimate, tau, 11).unwrap();
        let (set, mut u) = (b.set, b.unknowns);
        let model = b.sensor.model();
        let whole_u = u.clone();
        u.timeline.knot_residual = true;
        let start = Start::of(&set, &u);
        let pass = start.pass(&set, &model, &u);
        let step = first_step(&pass, &start);
        let got = trajectory_term(&pass, &step.blocks, tau);
        let n = u.len();
        let q = point_rows(&pass, &step.blocks);
        let place = |strip: usize, t: f64| {
            let k = &u.timeline.knots[strip];
            let (i, alpha) = u.timeline.locate(strip, t);
            (i, [t, k[i], k[i + 1]], alpha)
        };
        let kernel = |x: f64, y: f64| (-(x - y).abs() / tau).exp();
        let residual = |(ts, als): ([f64; 3], f64), (tt, alt): ([f64; 3], f64)| {
            let cs = [1.0, -(1.0 - als), -als];
            let ct = [1.0, -(1.0 - alt), -alt];
            let mut v = 0.0;
            for a in 0..3 {
                for b in 0..3 {
                    v += cs[a] * ct[b] * kernel(ts[a], tt[b]);
                }
            }
            v
        };
        // down and roll: the estimated strip_down and strip_roll.
        let modeled = [false, false, true, true, false, false];
        let mut want = vec![0.0; n * n];
        let mut add = |w: [f64; 6], qx: &[Vec<f64>; 6], qy: &[Vec<f64>; 6]| {
            for k in 0..6 {
                for r in 0..n {
                    for c in 0..n {
                        want[r * n + c] += w[k] * qx[k][r] * qy[k][c];
                    }
                }
            }
        };
        for (x, (sx, tx, qx)) in q.iter().enumerate() {
            let (ix, px, ax) = place(*sx, *tx);
            let own = residual((px, ax), (px, ax)) - 1.0;
            add(modeled.map(|m| if m { own } else { 0.0 }), qx, qx);
            for (sy, ty, qy) in &q[x + 1..] {
                if sx != sy {
                    continue;
                }
                let (iy, py, ay) = place(*sy, *ty);
                let inside = if ix == iy {
                    residual((px, ax), (py, ay))
                } else {
                    0.0
                };
                let w = modeled.map(|m| if m { inside } else { kernel(*tx, *ty) });
                add(w, qx, qy);
                add(w, qy, qx);
            }
        }
        let scale = want.iter().fold(0.0f64, |a, b| a.max(b.abs()));
        assert!(scale > 0.0);
        for (g, w) in got.iter().zip(&want) {
            assert!(
                (g - w).abs() <= 0.02 * scale,
                "{g:e} vs {w:e} (largest {scale:e})"
            );
        }
        let pass_whole = Pass {
            unknowns: &whole_u,
            ..pass
        };
        let whole = trajectory_term(&pass_whole, &step.blocks, tau);
        let moved = whole
            .iter()
            .zip(&got)
            .fold(0.0f64, |a, (x, y)| a.max((x - y).abs()));
        assert!(
            moved > 0.1 * scale,
            "the whole process's M moved by {moved:e} of {scale:e}"
        );
    }

    /// A gauss-markov strip with one knot has no interval for a residual: under the knot
    /// residual its M is the whole process's, as under constant corrections (it was the
    /// residual about the knot's time, e^(−|s−t|/τ) − 1: far too small).
    #[test]
    fn one_knot_strips_count_the_whole_process() {
        use crate::adjust::synthetic::GaussMarkovBlock;
        let estimate = ["scan_angle_offset", "strip_down", "strip_roll"];
        let tau = 6.0;
        let b = GaussMarkovBlock::new((2000, 20, 3), 1, &estimate, tau, 5).unwrap();
        let (set, whole_u) = (b.set, b.unknowns);
        assert!(whole_u.timeline.knots.iter().all(|k| k.len() == 1));
        let mut u = whole_u.clone();
        u.timeline.knot_residual = true;
        let model = b.sensor.model();
        let start = Start::of(&set, &u);
        let pass = start.pass(&set, &model, &u);
        let step = first_step(&pass, &start);
        let got = trajectory_term(&pass, &step.blocks, tau);
        let pass_whole = Pass {
            unknowns: &whole_u,
            ..pass
        };
        let want = trajectory_term(&pass_whole, &step.blocks, tau);
        let scale = want.iter().fold(0.0f64, |a, b| a.max(b.abs()));
        assert!(scale > 0.0);
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() <= 1e-12 * scale, "{g:e} vs {w:e}");
        }
    }

    /// The first linearisation's step of `pass` (every plane on, no control): its plane
    /// blocks are what the shares of M reduce with.
    fn first_step(pass: &Pass<'_>, start: &Start) -> crate::adjust::solve::Step {
        let (set, u) = (pass.set, pass.unknowns);
        let on = vec![true; set.planes.len()];
        let off = vec![false; set.planes.len()];
        solve(
            set,
            u,
            &pass.accumulate(),
            &start.planes,
            &on,
            &off,
            &vec![0.0; u.len()],
            Default::default(),
        )
        .unwrap()
    }

    /// Every point's strip, time and q^k = w D_k σ_k ā in the reduced unknowns (ā = a_o −
    /// (N_jj⁻¹ N_jo)ᵀ a_p), computed here from the plane blocks, not by the binned sums.
    fn point_rows(
        pass: &Pass<'_>,
        blocks: &[Option<PlaneBlock>],
    ) -> Vec<(usize, f64, [Vec<f64>; 6])> {
        let (set, u) = (pass.set, pass.unknowns);
        let (n, m) = (u.len(), u.row_len());
        let mut q = Vec::new();
        let mut a = vec![0.0; m];
        for (i, p) in set.points.iter().enumerate() {
            let Some(b) = &blocks[p.plane as usize] else {
                continue;
            };
            let (row, _) = pass.packed_row(i, &mut a);
            let knot = u.timeline.locate(p.strip as usize, p.time).0;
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
        q
    }
}
