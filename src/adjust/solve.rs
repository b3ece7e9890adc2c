//! The normal equations of one iteration, solved by eliminating the planes (ADJUSTMENT.md §4).
//!
//! Each point touches its plane's 3 unknowns, the calibration and its strip's corrections, so
//! the plane block of N is block-diagonal (3×3 per plane). With x = [planes | o] (o: the
//! calibration and strip unknowns),
//!
//!   N̄ = N_oo − Σ_j N_oj N_jj⁻¹ N_jo,   b̄ = b_o − Σ_j N_oj N_jj⁻¹ b_j,
//!
//! the reduced system N̄ x̂_o = b̄ holds the calibration and, per strip, up to 6 corrections
//! at each of its knots (one knot for constant corrections). N̄ is sparse (a plane couples the
//! calibration and the knots of the strips that see it), and kept so: faer's dense Cholesky
//! factors it up to [`DENSE_UP_TO`] unknowns, [`super::sparse`] beyond; each plane then follows
//! by back-substitution,
//! x̂_j = N_jj⁻¹ (b_j − N_jo x̂_o). C_x̂ₒx̂ₒ = N̄⁻¹ exactly (the Schur complement's inverse is the
//! o-block of N⁻¹). Every reduced unknown has its pseudo-observation (prior 0 correction, prior
//! σ, or the Gauss-Markov process between knots), a control plane adds pseudo-observations of
//! its tie plane's three parameters.

use faer::linalg::solvers::{DenseSolveCore, Solve};
use faer::{Mat, Side};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use super::accumulate::{Sums, packed};
use super::model::PlaneState;
use super::sparse::{SelectedInverse, SparseCholesky};
use super::tieset::TieSet;
use super::unknowns::Unknowns;
use crate::{Error, Result};

/// One plane's eliminated block, kept for back-substitution and redundancy numbers. Its
/// points touch few of the reduced unknowns (the calibration, and each strip's corrections at
/// the knots next to them): N_jo and K_j are kept at those columns only.
#[derive(Debug, Clone, PartialEq)]
pub struct PlaneBlock {
    /// N_jj⁻¹ (including its control's pseudo-observations).
    pub inv: Matrix3<f64>,
    /// The reduced unknowns its points touch, ascending.
    pub columns: Vec<u32>,
    /// N_jo at `columns`, 3 × columns.len(), row-major.
    pub n_jo: Vec<f64>,
    /// K_j = N_jj⁻¹ N_jo at `columns`, 3 × columns.len(), row-major: how the plane's unknowns
    /// follow the reduced ones (a point row in the reduced unknowns is a_o − K_jᵀ a_p).
    pub k: Vec<f64>,
    pub b_j: Vector3<f64>,
}

impl PlaneBlock {
    /// N_jo x (3 entries) for a vector x of all reduced unknowns.
    pub fn n_jo_times(&self, x: &[f64]) -> [f64; 3] {
        let nz = self.columns.len();
        std::array::from_fn(|a| {
            self.columns
                .iter()
                .zip(&self.n_jo[a * nz..(a + 1) * nz])
                .map(|(&c, v)| v * x[c as usize])
                .sum()
        })
    }
}

/// A solved iteration.
#[derive(Debug)]
pub struct Step {
    /// Updates of the reduced unknowns (SI).
    pub dx: Vec<f64>,
    /// Updates of each plane's three unknowns (zero for dropped planes).
    pub planes: Vec<[f64; 3]>,
    /// N̄⁻¹, n × n column-major (the cofactor matrix of the reduced unknowns).
    pub q: Mat<f64>,
    /// Per plane, None when dropped.
    pub blocks: Vec<Option<PlaneBlock>>,
    /// vᵀPv of the pseudo-observations after the update (reduced unknowns and controls).
    pub omega_pseudo: f64,
    /// Count of pseudo-observations.
    pub pseudo_count: usize,
}

/// One entry of the reduced normal matrix's upper triangle (row ≤ column).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Entry {
    pub column: u32,
    pub row: u32,
    pub value: f64,
}

impl Entry {
    #[inline]
    fn key(&self) -> (u32, u32) {
        (self.column, self.row)
    }
}

/// A partition's share of the reduced system: N̄ and b̄ of its planes' points with those planes
/// eliminated. Shares add: the reduced system of a block is the sum over any partition of its
/// planes ([`super::partition`]). N̄ is kept sparse: a plane couples only the unknowns its
/// points touch, so a block of many strips and knots has few of the n² pairs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Reduced {
    /// N̄'s share: the entries of its upper triangle that its planes touch, column by column
    /// (ascending (column, row), row ≤ column; an entry not listed is zero).
    pub entries: Vec<Entry>,
    /// b̄'s share (n).
    pub rhs: Vec<f64>,
    /// Pseudo-observations in it (three per control plane used).
    pub pseudo_count: usize,
}

impl Reduced {
    pub fn zeros(n: usize) -> Reduced {
        Reduced {
            entries: Vec::new(),
            rhs: vec![0.0; n],
            pseudo_count: 0,
        }
    }

    /// Adds another share (of other planes): entries of both summed, in a fixed order.
    pub fn add(&mut self, other: &Reduced) {
        self.entries = merge_entries(&self.entries, &other.entries);
        for (a, b) in self.rhs.iter_mut().zip(&other.rhs) {
            *a += b;
        }
        self.pseudo_count += other.pseudo_count;
    }

    /// Its order n.
    pub fn order(&self) -> usize {
        self.rhs.len()
    }

    /// N̄'s share as a dense n × n matrix.
    pub fn dense(&self) -> Mat<f64> {
        let n = self.order();
        let mut big = Mat::<f64>::zeros(n, n);
        for e in &self.entries {
            let (r, c) = (e.row as usize, e.column as usize);
            big[(r, c)] = e.value;
            big[(c, r)] = e.value;
        }
        big
    }

    /// Whether its entries are what [`Reduced`] promises (a share that came over the wire).
    fn check(&self) -> Result<()> {
        let n = self.order() as u32;
        let ordered = self.entries.windows(2).all(|w| w[0].key() < w[1].key());
        let inside = self
            .entries
            .iter()
            .all(|e| e.row <= e.column && e.column < n && e.value.is_finite());
        if ordered && inside && self.rhs.iter().all(|v| v.is_finite()) {
            Ok(())
        } else {
            Err(Error::Internal(format!(
                "a reduced system of order {n} with entries out of order, out of range or not finite"
            )))
        }
    }
}

/// Two sorted entry lists as one, equal positions summed (a + b).
pub(super) fn merge_entries(a: &[Entry], b: &[Entry]) -> Vec<Entry> {
    let mut out = Vec::with_capacity(a.len().max(b.len()));
    let (mut i, mut j) = (0, 0);
    while i < a.len() && j < b.len() {
        match a[i].key().cmp(&b[j].key()) {
            std::cmp::Ordering::Less => {
                out.push(a[i]);
                i += 1;
            }
            std::cmp::Ordering::Greater => {
                out.push(b[j]);
                j += 1;
            }
            std::cmp::Ordering::Equal => {
                out.push(Entry {
                    value: a[i].value + b[j].value,
                    ..a[i]
                });
                i += 1;
                j += 1;
            }
        }
    }
    out.extend_from_slice(&a[i..]);
    out.extend_from_slice(&b[j..]);
    out
}

/// Sums into N̄'s upper triangle, keyed by (column, row): each key's additions happen in the
/// order they come, so the sums do not depend on the map.
pub(super) struct Upper {
    n: u64,
    map: rustc_hash::FxHashMap<u64, f64>,
}

impl Upper {
    pub(super) fn new(n: usize) -> Upper {
        Upper {
            n: n as u64,
            map: Default::default(),
        }
    }

    #[inline]
    pub(super) fn at(&mut self, r: usize, c: usize) -> &mut f64 {
        let (r, c) = if r <= c { (r, c) } else { (c, r) };
        self.map.entry(c as u64 * self.n + r as u64).or_insert(0.0)
    }

    pub(super) fn into_entries(self) -> Vec<Entry> {
        let n = self.n;
        let mut out: Vec<(u64, f64)> = self.map.into_iter().collect();
        out.sort_unstable_by_key(|&(k, _)| k);
        out.into_iter()
            .map(|(k, value)| Entry {
                column: (k / n) as u32,
                row: (k % n) as u32,
                value,
            })
            .collect()
    }
}

/// What a partition keeps of its planes' elimination for back-substitution: each plane's block
/// (None: dropped or degenerate) and its control's pseudo-observations (targets and weights).
#[derive(Debug, Clone, Default)]
pub struct Eliminated {
    pub blocks: Vec<Option<PlaneBlock>>,
    pub controls: Vec<Option<([f64; 3], [f64; 3])>>,
}

/// How the merged reduced system is factored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Solver {
    /// Dense up to [`DENSE_UP_TO`] unknowns, sparse beyond.
    #[default]
    Auto,
    /// faer's dense Cholesky and the dense N̄⁻¹ every iteration.
    Dense,
    /// faer's sparse Cholesky ([`super::sparse`]); per iteration only the diagonal of N̄⁻¹,
    /// the whole N̄⁻¹ once, for the covariance.
    Sparse,
}

/// The most unknowns [`Solver::Auto`] solves dense: there the dense factor and inverse take
/// under about 0.1 s on two cores, and a block of constant strip corrections keeps the
/// results of the dense path it always had.
pub const DENSE_UP_TO: usize = 1000;

impl Solver {
    /// Whether `n` unknowns are solved with the sparse factor.
    pub fn sparse_for(self, n: usize) -> bool {
        match self {
            Solver::Auto => n > DENSE_UP_TO,
            Solver::Dense => false,
            Solver::Sparse => true,
        }
    }
}

/// N̄⁻¹ as a solve leaves it.
#[derive(Debug)]
pub enum Cofactor {
    /// The whole inverse.
    Dense(Mat<f64>),
    /// The factor, and the inverse on its pattern.
    Sparse(Box<(SparseCholesky, SelectedInverse)>),
}

impl Cofactor {
    /// diag(N̄⁻¹).
    pub fn diagonal(&self) -> Vec<f64> {
        match self {
            Cofactor::Dense(q) => (0..q.nrows()).map(|i| q[(i, i)]).collect(),
            Cofactor::Sparse(f) => f.1.diagonal(),
        }
    }

    /// The whole N̄⁻¹ (for the sparse factor: n solves).
    pub fn into_dense(self) -> Mat<f64> {
        match self {
            Cofactor::Dense(q) => q,
            Cofactor::Sparse(f) => f.0.inverse(),
        }
    }
}

/// The solve of a (merged) reduced system.
#[derive(Debug)]
pub struct Solved {
    /// Updates of the reduced unknowns (SI).
    pub dx: Vec<f64>,
    /// N̄⁻¹.
    pub cofactor: Cofactor,
    /// vᵀPv of the reduced unknowns' pseudo-observations after the update.
    pub omega_pseudo: f64,
    /// Pseudo-observations: the reduced unknowns' and the controls' of the merged shares.
    pub pseudo_count: usize,
}

/// Builds the reduced system from the group sums, solves it and back-substitutes the planes.
/// `x` holds the current values of the reduced unknowns (their pseudo-observations say 0).
/// The composition of [`reduce`], [`solve_reduced`] and [`back_substitute`] for one partition.
#[allow(clippy::too_many_arguments)]
pub fn solve(
    set: &TieSet,
    unknowns: &Unknowns,
    sums: &[Sums],
    planes: &[PlaneState],
    plane_active: &[bool],
    control_active: &[bool],
    x: &[f64],
    solver: Solver,
) -> Result<Step> {
    let (reduced, eliminated) = reduce(set, unknowns, sums, planes, plane_active, control_active);
    let solved = solve_reduced(unknowns, &reduced, x, solver)?;
    let (plane_dx, omega_controls) = back_substitute(&eliminated, &solved.dx);
    Ok(Step {
        dx: solved.dx,
        planes: plane_dx,
        q: solved.cofactor.into_dense(),
        blocks: eliminated.blocks,
        omega_pseudo: omega_controls + solved.omega_pseudo,
        pseudo_count: solved.pseudo_count,
    })
}

/// A partition's planes eliminated from its group sums: its share of N̄ and b̄, and the blocks
/// for back-substitution. `set` holds the partition's planes and points.
pub fn reduce(
    set: &TieSet,
    unknowns: &Unknowns,
    sums: &[Sums],
    planes: &[PlaneState],
    plane_active: &[bool],
    control_active: &[bool],
) -> (Reduced, Eliminated) {
    let n = unknowns.len();
    let m = unknowns.row_len();
    let mut upper = Upper::new(n);
    let mut rhs = vec![0.0; n];
    let mut pseudo_count = 0;
    // Per plane: N_jj, b_j, and N_jo's columns as the groups give them.
    let np = set.planes.len();
    let mut njj = vec![Matrix3::<f64>::zeros(); np];
    let mut njo: Vec<Vec<(u32, [f64; 3])>> = vec![Vec::new(); np];
    let mut bj = vec![Vector3::<f64>::zeros(); np];
    let mut touched = vec![false; np];
    let mut cols: Vec<(usize, usize)> = Vec::with_capacity(m);
    for (g, s) in set.groups.iter().zip(sums) {
        let j = g.plane as usize;
        if !plane_active[j] || s.count == 0 {
            continue;
        }
        touched[j] = true;
        let (strip, knot) = (g.strip as usize, g.knot as usize);
        cols.clear();
        cols.extend((3..m).filter_map(|r| unknowns.column(strip, knot, r).map(|c| (r, c))));
        for a in 0..3 {
            for b in 0..3 {
                njj[j][(a, b)] += s.ata[packed(m, a.min(b), a.max(b))];
            }
            bj[j][a] += s.atb[a];
        }
        for &(r, c) in &cols {
            let column = std::array::from_fn(|a| s.ata[packed(m, a, r)]);
            njo[j].push((c as u32, column));
        }
        for (i, &(r, cr)) in cols.iter().enumerate() {
            rhs[cr] += s.atb[r];
            for &(t, ct) in &cols[i..] {
                *upper.at(cr, ct) += s.ata[packed(m, r, t)];
            }
        }
    }
    // Control planes: pseudo-observations of the plane's rotation (toward the control normal)
    // and offset (toward the control plane through the centre's normal line).
    let mut controls = vec![None; np];
    for (j, tp) in set.planes.iter().enumerate() {
        let (Some(c), true) = (&tp.control, plane_active[j] && control_active[j]) else {
            continue;
        };
        let ps = &planes[j];
        let target = [
            ps.t1.dot(&c.normal),
            ps.t2.dot(&c.normal),
            c.normal.dot(&(c.point - ps.centre)) - ps.offset,
        ];
        let w = [
            1.0 / (c.sigma_normal * c.sigma_normal),
            1.0 / (c.sigma_normal * c.sigma_normal),
            1.0 / (c.sigma_d * c.sigma_d),
        ];
        for k in 0..3 {
            njj[j][(k, k)] += w[k];
            bj[j][k] += w[k] * target[k];
        }
        controls[j] = Some((target, w));
        pseudo_count += 3;
    }
    let mut blocks: Vec<Option<PlaneBlock>> = vec![None; np];
    for j in 0..np {
        if !plane_active[j] || !touched[j] {
            continue;
        }
        let Some(inv) = njj[j]
            .try_inverse()
            .filter(|i| i.iter().all(|v| v.is_finite()))
        else {
            continue; // a degenerate plane (all points on a line) adds nothing
        };
        // N_jo's columns summed in the groups' order (a stable sort), zero columns dropped.
        let mut parts = std::mem::take(&mut njo[j]);
        parts.sort_by_key(|&(c, _)| c);
        let mut columns: Vec<u32> = Vec::with_capacity(parts.len());
        let mut sums: Vec<[f64; 3]> = Vec::with_capacity(parts.len());
        for (c, v) in parts {
            match columns.last() {
                Some(&last) if last == c => {
                    let s = sums.last_mut().expect("one per column");
                    for a in 0..3 {
                        s[a] += v[a];
                    }
                }
                _ => {
                    columns.push(c);
                    sums.push(v);
                }
            }
        }
        let keep: Vec<usize> = (0..columns.len())
            .filter(|&i| sums[i].iter().any(|&v| v != 0.0))
            .collect();
        let columns: Vec<u32> = keep.iter().map(|&i| columns[i]).collect();
        let nz = columns.len();
        let mut n_jo = vec![0.0; 3 * nz];
        for (x, &i) in keep.iter().enumerate() {
            for a in 0..3 {
                n_jo[a * nz + x] = sums[i][a];
            }
        }
        // N̄ −= N_oj N_jj⁻¹ N_jo, b̄ −= N_oj N_jj⁻¹ b_j, with K = N_jj⁻¹ N_jo (3 × nz).
        let mut k = vec![0.0; 3 * nz];
        for a in 0..3 {
            for x in 0..nz {
                k[a * nz + x] = (0..3).map(|b| inv[(a, b)] * n_jo[b * nz + x]).sum();
            }
        }
        let kb = inv * bj[j];
        for (ir, &r) in columns.iter().enumerate() {
            for (ic, &c) in columns.iter().enumerate().skip(ir) {
                let v: f64 = (0..3).map(|a| n_jo[a * nz + ir] * k[a * nz + ic]).sum();
                *upper.at(r as usize, c as usize) -= v;
            }
            rhs[r as usize] -= (0..3).map(|a| n_jo[a * nz + ir] * kb[a]).sum::<f64>();
        }
        blocks[j] = Some(PlaneBlock {
            inv,
            columns,
            n_jo,
            k,
            b_j: bj[j],
        });
    }
    let reduced = Reduced {
        entries: upper.into_entries(),
        rhs,
        pseudo_count,
    };
    (reduced, Eliminated { blocks, controls })
}

/// Solves the merged reduced system with the reduced unknowns' pseudo-observations (their
/// priors: the sensor file, no strip correction, the trajectory error's process; Σ c·x = 0 ±
/// σ, misclosure a·x at the current values `x`), dense or sparse as `solver` says.
pub fn solve_reduced(
    unknowns: &Unknowns,
    reduced: &Reduced,
    x: &[f64],
    solver: Solver,
) -> Result<Solved> {
    let n = unknowns.len();
    if reduced.order() != n || x.len() != n {
        return Err(Error::Internal(format!(
            "a reduced system of order {} for {n} unknowns",
            reduced.order()
        )));
    }
    reduced.check()?;
    let mut rhs = reduced.rhs.clone();
    let mut pseudo_count = reduced.pseudo_count;
    let pseudo = unknowns.pseudo_observations();
    // The pseudo-observations' normal-matrix terms, upper triangle.
    let mut terms: Vec<Entry> = Vec::new();
    for p in &pseudo {
        let w = 1.0 / (p.sigma * p.sigma);
        let ax: f64 = p.terms.iter().map(|&(i, c)| c * x[i]).sum();
        for &(i, ci) in &p.terms {
            rhs[i] -= w * ci * ax;
            // (w cᵢ) c_k for i ≥ k: the lower triangle's entry that the dense path always
            // factored.
            for &(k, ck) in &p.terms {
                if k <= i {
                    terms.push(Entry {
                        column: i as u32,
                        row: k as u32,
                        value: w * ci * ck,
                    });
                }
            }
        }
        pseudo_count += 1;
    }
    let (dx, cofactor) = if solver.sparse_for(n) {
        terms.sort_by_key(Entry::key); // stable: equal keys summed in their order
        let mut summed: Vec<Entry> = Vec::with_capacity(terms.len());
        for t in terms {
            match summed.last_mut() {
                Some(last) if last.key() == t.key() => last.value += t.value,
                _ => summed.push(t),
            }
        }
        let all = merge_entries(&reduced.entries, &summed);
        let mut col_ptr = vec![0usize; n + 1];
        for e in &all {
            col_ptr[e.column as usize + 1] += 1;
        }
        for c in 0..n {
            col_ptr[c + 1] += col_ptr[c];
        }
        let rows: Vec<usize> = all.iter().map(|e| e.row as usize).collect();
        let values: Vec<f64> = all.iter().map(|e| e.value).collect();
        let factor = SparseCholesky::factor(n, &col_ptr, &rows, &values)?;
        let dx = factor.solve(&rhs);
        let selected = factor.selected_inverse()?;
        (dx, Cofactor::Sparse(Box::new((factor, selected))))
    } else {
        let mut big = reduced.dense();
        for t in &terms {
            let (r, c) = (t.row as usize, t.column as usize);
            big[(r, c)] += t.value;
            if r != c {
                big[(c, r)] += t.value;
            }
        }
        let llt = big.llt(Side::Lower).map_err(|e| {
            Error::Internal(format!(
                "the reduced normal matrix ({n} unknowns) is not positive definite ({e:?}): a prior σ is too large for the data"
            ))
        })?;
        let b = Mat::<f64>::from_fn(n, 1, |i, _| rhs[i]);
        let sol = llt.solve(&b);
        let dx: Vec<f64> = (0..n).map(|i| sol[(i, 0)]).collect();
        (dx, Cofactor::Dense(llt.inverse()))
    };
    if dx.iter().any(|v| !v.is_finite()) {
        return Err(Error::Internal(
            "the reduced system gave a non-finite update".into(),
        ));
    }
    let mut omega_pseudo = 0.0;
    for p in &pseudo {
        let v = p
            .terms
            .iter()
            .map(|&(i, c)| c * (x[i] + dx[i]))
            .sum::<f64>()
            / p.sigma;
        omega_pseudo += v * v;
    }
    Ok(Solved {
        dx,
        cofactor,
        omega_pseudo,
        pseudo_count,
    })
}

/// Each plane's update from the reduced unknowns' update `dx`, x̂_j = N_jj⁻¹ (b_j − N_jo x̂_o),
/// and vᵀPv of the controls' pseudo-observations after it.
pub fn back_substitute(eliminated: &Eliminated, dx: &[f64]) -> (Vec<[f64; 3]>, f64) {
    let mut omega = 0.0;
    let mut plane_dx = vec![[0.0; 3]; eliminated.blocks.len()];
    for (j, b) in eliminated.blocks.iter().enumerate() {
        let Some(b) = b else { continue };
        let mut r = b.b_j;
        let nx = b.n_jo_times(dx);
        for a in 0..3 {
            r[a] -= nx[a];
        }
        let d = b.inv * r;
        plane_dx[j] = [d[0], d[1], d[2]];
        if let Some((target, w)) = eliminated.controls[j] {
            for k in 0..3 {
                let res = d[k] - target[k];
                omega += w[k] * res * res;
            }
        }
    }
    (plane_dx, omega)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::adjust::gauss_helmert::{CpuAccumulator, Settings, adjust};
    use crate::adjust::synthetic::synthetic;
    use crate::adjust::timeline::CorrectionModel;
    use crate::adjust::unknowns::UnknownsParams;

    /// A gauss-markov block (4 strips, knots 2 s apart over 33 s: 193 unknowns)
    /// adjusted with the dense and the sparse factorisation: the same estimates within 1e-9
    /// σ, the same σ̂0 history within 1e-12, every covariance entry the sparse path keeps (the
    /// calibration's and each strip's block, [`crate::adjust::covariance`]) within 1e-9 of the
    /// σ product and none of two strips', the same points rejected; with and without the
    /// correlated-errors covariance.
    #[test]
    fn the_sparse_solve_adjusts_as_the_dense_one() {
        let (mut set, sensor) = synthetic(8000, 60, 4, 3);
        let estimate: Vec<String> = [
            "range_offset",
            "boresight_y",
            "boresight_z",
            "scan_angle_offset",
            "strip_north",
            "strip_down",
            "strip_roll",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let u = Unknowns::for_tie_set(
            &mut set,
            &UnknownsParams {
                estimate: &estimate,
                fixed_strip: Some("S01"),
                prior_sigma: &Default::default(),
                strip_corrections: CorrectionModel::GaussMarkov,
                knot_spacing_s: Some(2.0),
                correlation_s: 20.0,
                across_strips: false,
                knot_residual: false,
            },
        )
        .unwrap();
        let n = u.len();
        assert!(n > 150, "{n} unknowns");
        for tau in [0.0, 20.0] {
            let run = |solver| {
                let s = Settings {
                    solver,
                    trajectory_correlation_s: tau,
                    ..Settings::default()
                };
                adjust(&set, &sensor, &u, &s, &mut CpuAccumulator, &|_, _| {}).unwrap()
            };
            let (dense, sparse) = (run(Solver::Dense), run(Solver::Sparse));
            assert_eq!(dense.iterations, sparse.iterations);
            assert_eq!(dense.history.len(), sparse.history.len());
            for (a, b) in dense.history.iter().zip(&sparse.history) {
                assert!((a - b).abs() <= 1e-12 * a, "σ̂0 {a} vs {b}");
            }
            for i in 0..n {
                let s = dense.sigma(i);
                assert!(s > 0.0);
                assert!((dense.x[i] - sparse.x[i]).abs() <= 1e-9 * s, "{i}");
                assert!((s - sparse.sigma(i)).abs() <= 1e-9 * s, "σ {i}");
                for j in 0..n {
                    // The sparse solve keeps the covariance per strip: every pair of the
                    // calibration and one strip's corrections, none of two strips'.
                    let (ki, kj) = (&u.list[i], &u.list[j]);
                    let kept = ki.strip.is_none() || kj.strip.is_none() || ki.strip == kj.strip;
                    let a = dense.covariance(i, j).unwrap();
                    match sparse.covariance(i, j) {
                        Some(b) => assert!(
                            kept && (a - b).abs() <= 1e-9 * s * dense.sigma(j),
                            "({i}, {j}) {a} vs {b}"
                        ),
                        None => assert!(!kept, "({i}, {j}) not kept"),
                    }
                    // Across strips, the point-wise correlation where it is large.
                    if !kept && let Some(r) = sparse.cofactor.correlation(i, j) {
                        assert!(r.abs() >= crate::adjust::covariance::ACROSS_KEPT);
                    }
                }
            }
            for (a, b) in dense.points.iter().zip(&sparse.points) {
                assert_eq!(a.rejected, b.rejected);
            }
            assert_eq!(dense.plane_active, sparse.plane_active);
        }
    }

    /// Shares merge entry by entry: a merged pair holds the union of both patterns, the
    /// common entries summed, in (column, row) order.
    #[test]
    fn shares_merge_their_patterns() {
        let e = |column, row, value| Entry { column, row, value };
        let mut a = Reduced {
            entries: vec![e(0, 0, 1.0), e(2, 1, 2.0), e(3, 3, 4.0)],
            rhs: vec![1.0; 4],
            pseudo_count: 1,
        };
        let b = Reduced {
            entries: vec![e(1, 0, 8.0), e(2, 1, 16.0), e(3, 0, 32.0)],
            rhs: vec![2.0; 4],
            pseudo_count: 2,
        };
        a.add(&b);
        assert_eq!(
            a.entries,
            vec![
                e(0, 0, 1.0),
                e(1, 0, 8.0),
                e(2, 1, 18.0),
                e(3, 0, 32.0),
                e(3, 3, 4.0)
            ]
        );
        assert_eq!(a.rhs, vec![3.0; 4]);
        assert_eq!(a.pseudo_count, 3);
        let dense = a.dense();
        assert_eq!(
            (dense[(1, 2)], dense[(2, 1)], dense[(0, 3)]),
            (18.0, 18.0, 32.0)
        );
        // Out of order, or below the diagonal: refused before any factorisation.
        a.entries.swap(0, 1);
        assert!(a.check().is_err());
        a.entries.swap(0, 1);
        a.entries[1] = e(0, 1, 8.0);
        assert!(a.check().is_err());
    }
}
