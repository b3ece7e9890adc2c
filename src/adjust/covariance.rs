//! The adjusted unknowns' covariance, kept where it is read (issue 17).
//!
//! What reads it: every σ, the covariance of the calibration with one strip's corrections (a
//! strip's time-mean, a knot interval's 21 × 21 block for the adjusted strips' σ), and the
//! correlations that flag inseparable pairs. Where the solve is dense (up to
//! [`super::solve::DENSE_UP_TO`] unknowns, or [`super::solve::Solver::Dense`]) it is the
//! whole n × n matrix, C = N̄⁻¹ + N̄⁻¹ M N̄⁻¹ (M: [`super::correlated`]; C = N̄⁻¹ without
//! correlated errors). With the sparse factor, n² is what held a project to 6 000 unknowns:
//! the covariance is kept per strip instead, the block of I_s = the calibration and strip s's
//! corrections at all its knots,
//!
//!   C[I_s, I_s] = X_sᵀ (N̄ + M) X_s = X_s[I_s, :] + X_sᵀ (M X_s),   X_s = N̄⁻¹ E_{I_s},
//!
//! |I_s| solves with the factor and Xᵀ M X by the recursion in time
//! ([`super::correlated::SharedErrors::quadratic`]), a few strips side by side: memory
//! Σ_s |I_s|² + 12 n · max_s |I_s| instead of several n × n matrices, and O(n · |I_s|) time
//! per strip instead of O(n³). A pair of two
//! strips' corrections has no entry; its correlation (the inseparability check) comes from
//! N̄⁻¹ on the factor's pattern (the selected inverse, which holds every pair that shares a
//! tie plane or a pseudo-observation): the point-wise model's correlation, which is what
//! inseparability is about. Those pairs are kept where |ρ| ≥ [`ACROSS_KEPT`].

use faer::Mat;
use rayon::prelude::*;

use super::correlated::{SharedErrors, symmetric};
use super::solve::Cofactor;
use super::unknowns::Unknowns;
use crate::{Error, Result};

/// The most entries (f64) an adjustment's covariance may take, 800 MB: a knot spacing too
/// fine for the block is refused before anything is solved. (The dense covariance took five
/// n × n matrices at once and was held to 6 000 unknowns.)
pub const MAX_ENTRIES: usize = 100_000_000;

/// Strips whose blocks are computed side by side (each holds three n × |I_s| matrices while
/// it is computed).
pub const STRIPS_AT_ONCE: usize = 4;

/// Pairs of different strips' corrections whose point-wise correlation is kept (|ρ|), well
/// below the report's limit ([`super::report::CORRELATION_LIMIT`]).
pub const ACROSS_KEPT: f64 = 0.5;

/// The columns of each strip's block: the calibration, then the strip's own (None for a strip
/// without unknowns).
fn strip_columns(u: &Unknowns) -> Vec<Option<Vec<usize>>> {
    let nc = u.calibration.len();
    let ns = u.strip_kinds.len();
    u.strip_base
        .iter()
        .zip(&u.timeline.knots)
        .map(|(base, knots)| base.map(|b| (0..nc).chain(b..b + knots.len() * ns).collect()))
        .collect()
}

/// The entries (f64) the covariance of these unknowns takes: n² dense, else the strips'
/// blocks and three n × |I_s| matrices for each of [`STRIPS_AT_ONCE`] strips.
pub fn entries(u: &Unknowns, dense: bool) -> usize {
    let n = u.len();
    if dense {
        return n.saturating_mul(n);
    }
    let blocks = strip_columns(u);
    let widest = blocks.iter().flatten().map(Vec::len).max().unwrap_or(0);
    let kept: usize = blocks.iter().flatten().map(|c| c.len() * c.len()).sum();
    let nc = u.calibration.len();
    kept.saturating_add(nc * nc).saturating_add(
        (3 * STRIPS_AT_ONCE)
            .saturating_mul(n)
            .saturating_mul(widest.max(nc)),
    )
}

/// A matrix's entries row by row.
fn row_major(c: Mat<f64>) -> Vec<f64> {
    let k = c.ncols();
    (0..c.nrows() * k).map(|i| c[(i / k, i % k)]).collect()
}

/// One symmetric block of the covariance: at `columns` (ascending reduced unknowns).
#[derive(Debug, Clone, PartialEq)]
pub struct Block {
    pub columns: Vec<usize>,
    /// columns.len()², row-major.
    pub values: Vec<f64>,
}

impl Block {
    fn get(&self, i: usize, j: usize) -> Option<f64> {
        let a = self.columns.binary_search(&i).ok()?;
        let b = self.columns.binary_search(&j).ok()?;
        Some(self.values[a * self.columns.len() + b])
    }
}

/// The strips' blocks and the point-wise correlations across strips (see the module doc).
#[derive(Debug, Clone, PartialEq)]
pub struct Blocks {
    /// Each reduced unknown's strip (None: calibration).
    owner: Vec<Option<usize>>,
    calibration: Block,
    strips: Vec<Option<Block>>,
    /// (i, j, ρ), i < j, of different strips, |ρ| ≥ [`ACROSS_KEPT`], ascending.
    across: Vec<(usize, usize, f64)>,
}

/// The cofactor matrix of the reduced unknowns (for σ0 = 1), as kept.
#[derive(Debug, Clone, PartialEq)]
pub enum Covariance {
    /// n × n, row-major.
    Dense {
        n: usize,
        values: Vec<f64>,
    },
    Blocks(Box<Blocks>),
}

impl Covariance {
    /// From the last solve's N̄⁻¹ and, with correlated trajectory errors, M.
    pub fn new(
        cofactor: Cofactor,
        u: &Unknowns,
        shared: Option<&SharedErrors<'_>>,
    ) -> Result<Covariance> {
        let n = u.len();
        if shared.is_some_and(|m| m.order() != n) {
            return Err(Error::Internal(format!(
                "a correlated-errors term of order {} for {n} unknowns",
                shared.map_or(0, |m| m.order())
            )));
        }
        match cofactor {
            Cofactor::Dense(q) => {
                let c = match shared {
                    // q + q M q, q symmetric.
                    Some(m) => &q + m.quadratic(q.as_ref()),
                    None => q,
                };
                Ok(Covariance::Dense {
                    n,
                    values: row_major(symmetric(c.as_ref())),
                })
            }
            Cofactor::Sparse(f) => {
                let (factor, selected) = *f;
                let solve_block = |columns: &[usize]| -> Result<Block> {
                    crate::cancel::check()?;
                    let p = columns.len();
                    let mut x = Mat::<f64>::zeros(n, p);
                    for (j, &c) in columns.iter().enumerate() {
                        x[(c, j)] = 1.0;
                    }
                    factor.solve_in_place(&mut x);
                    let mut c = Mat::from_fn(p, p, |a, b| x[(columns[a], b)]);
                    if let Some(m) = shared {
                        c += m.quadratic(x.as_ref());
                    }
                    Ok(Block {
                        columns: columns.to_vec(),
                        values: row_major(symmetric(c.as_ref())),
                    })
                };
                let columns = strip_columns(u);
                let mut strips = Vec::with_capacity(columns.len());
                for wave in columns.chunks(STRIPS_AT_ONCE) {
                    let done = wave
                        .par_iter()
                        .map(|cols| cols.as_deref().map(solve_block).transpose())
                        .collect::<Result<Vec<_>>>()?;
                    strips.extend(done);
                }
                let nc = u.calibration.len();
                let calibration = match strips.iter().flatten().next() {
                    Some(b) => {
                        let p = b.columns.len();
                        Block {
                            columns: (0..nc).collect(),
                            values: (0..nc * nc)
                                .map(|k| b.values[(k / nc) * p + k % nc])
                                .collect(),
                        }
                    }
                    None => solve_block(&(0..nc).collect::<Vec<_>>())?,
                };
                let owner: Vec<Option<usize>> = u.list.iter().map(|k| k.strip).collect();
                let diagonal = selected.diagonal();
                let mut across: Vec<(usize, usize, f64)> = Vec::new();
                selected.off_diagonal(|i, j, q| {
                    if let (Some(a), Some(b)) = (owner[i], owner[j]) {
                        let rho = q / (diagonal[i] * diagonal[j]).sqrt();
                        if a != b && rho.abs() >= ACROSS_KEPT {
                            across.push((i.min(j), i.max(j), rho));
                        }
                    }
                });
                across.sort_by_key(|&(i, j, _)| (i, j));
                Ok(Covariance::Blocks(Box::new(Blocks {
                    owner,
                    calibration,
                    strips,
                    across,
                })))
            }
        }
    }

    /// C_ij, where it is kept: always when dense; for blocks, of two calibration unknowns or
    /// of one strip's correction with the calibration or its own strip's.
    pub fn get(&self, i: usize, j: usize) -> Option<f64> {
        match self {
            Covariance::Dense { n, values } => (i < *n && j < *n).then(|| values[i * n + j]),
            Covariance::Blocks(b) => match (*b.owner.get(i)?, *b.owner.get(j)?) {
                (None, None) => b.calibration.get(i, j),
                (Some(s), None) | (None, Some(s)) => b.strips[s].as_ref()?.get(i, j),
                (Some(s), Some(t)) if s == t => b.strips[s].as_ref()?.get(i, j),
                _ => None,
            },
        }
    }

    /// C_ii.
    pub fn variance(&self, i: usize) -> f64 {
        self.get(i, i).unwrap_or(f64::NAN)
    }

    /// The correlation of unknowns i and j: from C where it is kept, else (two strips'
    /// corrections in blocks) the point-wise one, where |ρ| ≥ [`ACROSS_KEPT`]; None otherwise.
    pub fn correlation(&self, i: usize, j: usize) -> Option<f64> {
        match self.get(i, j) {
            Some(c) => {
                let den = (self.variance(i) * self.variance(j)).sqrt();
                Some(if den > 0.0 { c / den } else { 0.0 })
            }
            None => match self {
                Covariance::Blocks(b) => {
                    let key = (i.min(j), i.max(j));
                    b.across
                        .binary_search_by_key(&key, |&(a, c, _)| (a, c))
                        .ok()
                        .map(|k| b.across[k].2)
                }
                Covariance::Dense { .. } => None,
            },
        }
    }

    /// Every pair (a, b, ρ), a < b, with |ρ| > `limit`, ascending (a, b).
    pub fn correlated(&self, limit: f64) -> Vec<(usize, usize, f64)> {
        let mut pairs: Vec<(usize, usize)> = Vec::new();
        let mut out = Vec::new();
        match self {
            Covariance::Dense { n, .. } => {
                for a in 0..*n {
                    for b in a + 1..*n {
                        let r = self.correlation(a, b).unwrap_or(0.0);
                        if r.abs() > limit {
                            out.push((a, b, r));
                        }
                    }
                }
                return out;
            }
            Covariance::Blocks(b) => {
                let cal = &b.calibration.columns;
                for (x, &i) in cal.iter().enumerate() {
                    pairs.extend(cal[x + 1..].iter().map(|&j| (i, j)));
                }
                for block in b.strips.iter().flatten() {
                    let own = &block.columns[cal.len()..];
                    for (x, &j) in own.iter().enumerate() {
                        pairs.extend(cal.iter().map(|&i| (i, j)));
                        pairs.extend(own[x + 1..].iter().map(|&k| (j, k)));
                    }
                }
                pairs.extend(
                    b.across
                        .iter()
                        .filter(|p| p.2.abs() > limit)
                        .map(|&(i, j, _)| (i, j)),
                );
            }
        }
        pairs.sort_unstable();
        for (a, b) in pairs {
            let r = self.correlation(a, b).unwrap_or(0.0);
            if r.abs() > limit {
                out.push((a, b, r));
            }
        }
        out
    }

    /// Whether it is kept per strip ([`Covariance::Blocks`]).
    pub fn is_blocks(&self) -> bool {
        matches!(self, Covariance::Blocks(_))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::adjust::gauss_helmert::{CpuAccumulator, Settings, adjust};
    use crate::adjust::solve::{Solver, reduce, solve_reduced};
    use crate::adjust::synthetic::{GaussMarkovBlock, Start};
    use crate::adjust::tieset::TieSet;
    use crate::adjust::unknowns::STRIP;
    use crate::sensor::Sensor;

    /// 50 strips × 6 components × 22 knots and 3 calibration parameters: 6 603 unknowns, past
    /// the 6 000 that the dense covariance took.
    fn past_the_dense_limit() -> (TieSet, Sensor, Unknowns) {
        let names: Vec<&str> = ["range_offset", "scan_angle_offset", "boresight_y"]
            .iter()
            .chain(STRIP.iter())
            .copied()
            .collect();
        let b = GaussMarkovBlock::new((40_000, 800, 50), 22, &names, 20.0, 5).unwrap();
        (b.set, b.sensor, b.unknowns)
    }

    /// Each strip's block from the solves against N̄⁻¹ from the selected inverse (Takahashi's
    /// recurrence over the factor: another algorithm) at every pair of the block on the
    /// factor's pattern, within 1e-9 of the σ product; two strips' pairs have no entry; each
    /// block is positive definite.
    #[test]
    fn strip_blocks_agree_with_the_selected_inverse() {
        let (set, sensor, u) = past_the_dense_limit();
        let n = u.len();
        assert_eq!(n, 6603);
        let model = sensor.model();
        let start = Start::of(&set, &u);
        let planes = &start.planes;
        let pass = start.pass(&set, &model, &u);
        let sums = pass.accumulate();
        let on = vec![true; set.planes.len()];
        let off = vec![false; set.planes.len()];
        let (reduced, _) = reduce(&set, &u, &sums, planes, &on, &off);
        let solved = solve_reduced(&u, &reduced, &vec![0.0; n], Solver::Auto).unwrap();
        let Cofactor::Sparse(f) = &solved.cofactor else {
            panic!("6 603 unknowns are solved sparse");
        };
        let selected = f.1.clone();
        let c = Covariance::new(solved.cofactor, &u, None).unwrap();
        assert!(c.is_blocks());
        let (mut compared, mut absent) = (0, 0);
        for block in strip_columns(&u).iter().flatten() {
            for &i in block {
                for &j in block {
                    let got = c.get(i, j).expect("a strip's block");
                    assert_eq!(got, c.get(j, i).unwrap());
                    let scale = (c.variance(i) * c.variance(j)).sqrt();
                    match selected.get(i, j) {
                        Some(want) => {
                            assert!(
                                (got - want).abs() <= 1e-9 * scale,
                                "({i}, {j}) {got} vs {want}"
                            );
                            compared += 1;
                        }
                        None => absent += 1,
                    }
                }
            }
            let p = block.len();
            let m = nalgebra::DMatrix::from_fn(p, p, |a, b| c.get(block[a], block[b]).unwrap());
            assert!(
                m.cholesky().is_some(),
                "a block that is not positive definite"
            );
        }
        // The pattern holds every diagonal entry and N̄'s own pairs, a fifth of the blocks'
        // entries here (measured: 215 170 of 911 250).
        assert!(
            compared * 5 > compared + absent,
            "{compared} compared, {absent} off the pattern"
        );
        let (a, b) = (
            u.strip_column(1, 0, 0).unwrap(),
            u.strip_column(2, 0, 0).unwrap(),
        );
        assert!(c.get(a, b).is_none());
    }

    /// The adjustment past the old limit, with the correlated-errors covariance: every σ
    /// finite and positive and most of them other than the point-wise ones (M matters here),
    /// the report's fields from the blocks.
    #[test]
    fn a_block_past_the_dense_limit_is_adjusted_with_its_covariance() {
        let (set, sensor, u) = past_the_dense_limit();
        let run = |tau| {
            let s = Settings {
                max_iterations: 1,
                trajectory_correlation_s: tau,
                ..Settings::default()
            };
            adjust(&set, &sensor, &u, &s, &mut CpuAccumulator, &|_, _| {}).unwrap()
        };
        let (pointwise, shared) = (run(0.0), run(20.0));
        assert!(shared.cofactor.is_blocks());
        let mut moved = 0;
        for i in 0..u.len() {
            let (a, b) = (pointwise.cofactor.variance(i), shared.cofactor.variance(i));
            assert!(a > 0.0 && b > 0.0 && b.is_finite(), "{i}: {a} {b}");
            moved += usize::from((b / a - 1.0).abs() > 0.01);
        }
        assert!(2 * moved > u.len(), "{moved} of {} σ moved by M", u.len());
        let json = crate::adjust::report::to_json(&set, &u, &shared, Default::default());
        assert_eq!(json["covariance_kept"], "per strip");
        let mean = &json["strips"]["S02"]["down_m"];
        assert!(mean["sigma"].as_f64().is_some_and(|s| s > 0.0), "{mean}");
    }
}
