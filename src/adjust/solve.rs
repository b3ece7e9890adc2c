//! The normal equations of one iteration, solved by eliminating the planes (ADJUSTMENT.md §4).
//!
//! Each point touches its plane's 3 unknowns, the calibration and its strip's corrections, so
//! the plane block of N is block-diagonal (3×3 per plane). With x = [planes | o] (o: the
//! calibration and strip unknowns),
//!
//!   N̄ = N_oo − Σ_j N_oj N_jj⁻¹ N_jo,   b̄ = b_o − Σ_j N_oj N_jj⁻¹ b_j,
//!
//! the reduced system N̄ x̂_o = b̄ holds the calibration and, per strip, up to 6 corrections
//! at each of its knots (one knot for constant corrections); faer's dense Cholesky factors it
//! (at most [`super::unknowns::MAX_UNKNOWNS`] unknowns: a sparse factorisation for blocks of
//! many strips and knots is not built); each plane then follows by back-substitution,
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
use super::tieset::TieSet;
use super::unknowns::Unknowns;
use crate::{Error, Result};

/// One plane's eliminated block, kept for back-substitution and redundancy numbers.
#[derive(Debug, Clone, PartialEq)]
pub struct PlaneBlock {
    /// N_jj⁻¹ (including its control's pseudo-observations).
    pub inv: Matrix3<f64>,
    /// N_jo, 3 × n, row-major.
    pub n_jo: Vec<f64>,
    /// K_j = N_jj⁻¹ N_jo, 3 × n, row-major: how the plane's unknowns follow the reduced ones
    /// (a point row in the reduced unknowns is a_o − K_jᵀ a_p).
    pub k: Vec<f64>,
    pub b_j: Vector3<f64>,
}

/// A solved iteration.
#[derive(Debug, Clone)]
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

/// A partition's share of the reduced system: N̄ and b̄ of its planes' points with those planes
/// eliminated. Shares add: the reduced system of a block is the sum over any partition of its
/// planes ([`super::partition`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Reduced {
    /// N̄'s share, its upper triangle packed row by row (n(n+1)/2).
    pub normal: Vec<f64>,
    /// b̄'s share (n).
    pub rhs: Vec<f64>,
    /// Pseudo-observations in it (three per control plane used).
    pub pseudo_count: usize,
}

impl Reduced {
    pub fn zeros(n: usize) -> Reduced {
        Reduced {
            normal: vec![0.0; n * (n + 1) / 2],
            rhs: vec![0.0; n],
            pseudo_count: 0,
        }
    }

    /// Adds another share (of other planes).
    pub fn add(&mut self, other: &Reduced) {
        for (a, b) in self.normal.iter_mut().zip(&other.normal) {
            *a += b;
        }
        for (a, b) in self.rhs.iter_mut().zip(&other.rhs) {
            *a += b;
        }
        self.pseudo_count += other.pseudo_count;
    }

    /// Its order n.
    pub fn order(&self) -> usize {
        self.rhs.len()
    }

    #[inline]
    fn at(&mut self, r: usize, c: usize) -> &mut f64 {
        let n = self.rhs.len();
        let (r, c) = if r <= c { (r, c) } else { (c, r) };
        &mut self.normal[packed(n, r, c)]
    }
}

/// What a partition keeps of its planes' elimination for back-substitution: each plane's block
/// (None: dropped or degenerate) and its control's pseudo-observations (targets and weights).
#[derive(Debug, Clone, Default)]
pub struct Eliminated {
    pub blocks: Vec<Option<PlaneBlock>>,
    pub controls: Vec<Option<([f64; 3], [f64; 3])>>,
}

/// The solve of a (merged) reduced system.
#[derive(Debug, Clone)]
pub struct Solved {
    /// Updates of the reduced unknowns (SI).
    pub dx: Vec<f64>,
    /// N̄⁻¹.
    pub q: Mat<f64>,
    /// vᵀPv of the reduced unknowns' pseudo-observations after the update.
    pub omega_pseudo: f64,
    /// Pseudo-observations: the reduced unknowns' and the controls' of the merged shares.
    pub pseudo_count: usize,
}

/// Builds the reduced system from the group sums, solves it and back-substitutes the planes.
/// `x` holds the current values of the reduced unknowns (their pseudo-observations say 0).
/// The composition of [`reduce`], [`solve_reduced`] and [`back_substitute`] for one partition.
pub fn solve(
    set: &TieSet,
    unknowns: &Unknowns,
    sums: &[Sums],
    planes: &[PlaneState],
    plane_active: &[bool],
    control_active: &[bool],
    x: &[f64],
) -> Result<Step> {
    let (reduced, eliminated) = reduce(set, unknowns, sums, planes, plane_active, control_active);
    let solved = solve_reduced(unknowns, &reduced, x)?;
    let (plane_dx, omega_controls) = back_substitute(&eliminated, &solved.dx);
    Ok(Step {
        dx: solved.dx,
        planes: plane_dx,
        q: solved.q,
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
    let col = |s: usize, k: usize, r: usize| unknowns.column(s, k, r);
    let mut big = Reduced::zeros(n);
    // Per plane: N_jj, N_jo, b_j.
    let np = set.planes.len();
    let mut njj = vec![Matrix3::<f64>::zeros(); np];
    let mut njo = vec![Vec::<f64>::new(); np];
    let mut bj = vec![Vector3::<f64>::zeros(); np];
    for (g, s) in set.groups.iter().zip(sums) {
        let j = g.plane as usize;
        if !plane_active[j] || s.count == 0 {
            continue;
        }
        let (strip, knot) = (g.strip as usize, g.knot as usize);
        if njo[j].is_empty() {
            njo[j] = vec![0.0; 3 * n];
        }
        for a in 0..3 {
            for b in 0..3 {
                njj[j][(a, b)] += s.ata[packed(m, a.min(b), a.max(b))];
            }
            bj[j][a] += s.atb[a];
            for r in 3..m {
                if let Some(c) = col(strip, knot, r) {
                    njo[j][a * n + c] += s.ata[packed(m, a, r)];
                }
            }
        }
        for r in 3..m {
            let Some(cr) = col(strip, knot, r) else {
                continue;
            };
            big.rhs[cr] += s.atb[r];
            for t in r..m {
                let Some(ct) = col(strip, knot, t) else {
                    continue;
                };
                *big.at(cr, ct) += s.ata[packed(m, r, t)];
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
        big.pseudo_count += 3;
    }
    let mut blocks: Vec<Option<PlaneBlock>> = vec![None; np];
    for j in 0..np {
        if !plane_active[j] || njo[j].is_empty() {
            continue;
        }
        let Some(inv) = njj[j]
            .try_inverse()
            .filter(|i| i.iter().all(|v| v.is_finite()))
        else {
            continue; // a degenerate plane (all points on a line) adds nothing
        };
        // N̄ −= N_oj N_jj⁻¹ N_jo, b̄ −= N_oj N_jj⁻¹ b_j, with K = N_jj⁻¹ N_jo (3 × n).
        let nz: Vec<usize> = (0..n)
            .filter(|&c| (0..3).any(|a| njo[j][a * n + c] != 0.0))
            .collect();
        let mut k = vec![0.0; 3 * n];
        for a in 0..3 {
            for &c in &nz {
                k[a * n + c] = (0..3).map(|b| inv[(a, b)] * njo[j][b * n + c]).sum();
            }
        }
        let kb = inv * bj[j];
        for (ir, &r) in nz.iter().enumerate() {
            for &c in &nz[ir..] {
                let v: f64 = (0..3).map(|a| njo[j][a * n + r] * k[a * n + c]).sum();
                *big.at(r, c) -= v;
            }
            big.rhs[r] -= (0..3).map(|a| njo[j][a * n + r] * kb[a]).sum::<f64>();
        }
        blocks[j] = Some(PlaneBlock {
            inv,
            n_jo: std::mem::take(&mut njo[j]),
            k,
            b_j: bj[j],
        });
    }
    (big, Eliminated { blocks, controls })
}

/// Solves the merged reduced system with the reduced unknowns' pseudo-observations (their
/// priors: the sensor file, no strip correction, the trajectory error's process; Σ c·x = 0 ±
/// σ, misclosure a·x at the current values `x`).
pub fn solve_reduced(unknowns: &Unknowns, reduced: &Reduced, x: &[f64]) -> Result<Solved> {
    let n = unknowns.len();
    if reduced.order() != n || x.len() != n {
        return Err(Error::Internal(format!(
            "a reduced system of order {} for {n} unknowns",
            reduced.order()
        )));
    }
    let mut big = Mat::<f64>::from_fn(n, n, |r, c| {
        let (r, c) = if r <= c { (r, c) } else { (c, r) };
        reduced.normal[packed(n, r, c)]
    });
    let mut rhs = reduced.rhs.clone();
    let mut pseudo_count = reduced.pseudo_count;
    let pseudo = unknowns.pseudo_observations();
    for p in &pseudo {
        let w = 1.0 / (p.sigma * p.sigma);
        let ax: f64 = p.terms.iter().map(|&(i, c)| c * x[i]).sum();
        for &(i, ci) in &p.terms {
            rhs[i] -= w * ci * ax;
            for &(k, ck) in &p.terms {
                big[(i, k)] += w * ci * ck;
            }
        }
        pseudo_count += 1;
    }
    let llt = big.llt(Side::Lower).map_err(|e| {
        Error::Internal(format!(
            "the reduced normal matrix ({n} unknowns) is not positive definite ({e:?}): a prior σ is too large for the data"
        ))
    })?;
    let b = Mat::<f64>::from_fn(n, 1, |i, _| rhs[i]);
    let sol = llt.solve(&b);
    let dx: Vec<f64> = (0..n).map(|i| sol[(i, 0)]).collect();
    if dx.iter().any(|v| !v.is_finite()) {
        return Err(Error::Internal(
            "the reduced system gave a non-finite update".into(),
        ));
    }
    let q = llt.inverse();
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
        q,
        omega_pseudo,
        pseudo_count,
    })
}

/// Each plane's update from the reduced unknowns' update `dx`, x̂_j = N_jj⁻¹ (b_j − N_jo x̂_o),
/// and vᵀPv of the controls' pseudo-observations after it.
pub fn back_substitute(eliminated: &Eliminated, dx: &[f64]) -> (Vec<[f64; 3]>, f64) {
    let n = dx.len();
    let mut omega = 0.0;
    let mut plane_dx = vec![[0.0; 3]; eliminated.blocks.len()];
    for (j, b) in eliminated.blocks.iter().enumerate() {
        let Some(b) = b else { continue };
        let mut r = b.b_j;
        for a in 0..3 {
            r[a] -= (0..n).map(|c| b.n_jo[a * n + c] * dx[c]).sum::<f64>();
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
