//! The reduced normal matrix's sparse Cholesky factor, and the entries of its inverse that the
//! adjustment needs (issue 17).
//!
//! With time-dependent strip corrections the reduced system holds strips × components × knots
//! unknowns, but each knot only meets its strip's neighbouring knots (the Gauss-Markov
//! pseudo-observations and the points between two knots), the knots of other strips that see
//! the same tie planes at that time, and the calibration. faer factors it (approximate minimum
//! degree ordering, supernodal LLᵀ). faer has no selected inverse, so the Takahashi recurrence
//! is written here over faer's supernodes: for a supernode of columns J with rows R below it,
//!
//!   Y = L_RJ L_JJ⁻¹,   Z_RJ = −Z_RR Y,   Z_JJ = L_JJ⁻ᵀ L_JJ⁻¹ − Yᵀ Z_RJ,
//!
//! from the last supernode to the first (Z = N̄⁻¹ in the factor's order; Z_RR lies in later
//! supernodes, since the rows below a column are a subset of the rows below its ancestors).
//! It gives N̄⁻¹ on the pattern of L: every diagonal entry (the σ) and every pair of unknowns
//! that share a tie plane or a pseudo-observation, at the cost of the factorisation, without
//! the n² of a dense inverse.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::triangular_solve::{
    solve_lower_triangular_in_place, solve_upper_triangular_in_place,
};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, LltRef, SymbolicCholesky, SymbolicCholeskyRaw, SymmetricOrdering,
    factorize_symbolic_cholesky, supernodal::SupernodalLltRef,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, Mat, Par, Side};

use crate::{Error, Result};

/// A symmetric positive definite matrix's sparse Cholesky factor P A Pᵀ = L Lᵀ.
pub struct SparseCholesky {
    n: usize,
    symbolic: SymbolicCholesky<usize>,
    values: Vec<f64>,
}

impl std::fmt::Debug for SparseCholesky {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SparseCholesky")
            .field("n", &self.n)
            .field("factor_entries", &self.values.len())
            .finish()
    }
}

fn parallel() -> Par {
    Par::rayon(0)
}

impl SparseCholesky {
    /// Factors the matrix whose upper triangle (diagonal included) is given column by column:
    /// column c holds rows `row_idx[col_ptr[c]..col_ptr[c + 1]]`, ascending and ≤ c.
    pub fn factor(
        n: usize,
        col_ptr: &[usize],
        row_idx: &[usize],
        values: &[f64],
    ) -> Result<SparseCholesky> {
        let valid = col_ptr.len() == n + 1
            && col_ptr.first() == Some(&0)
            && col_ptr.windows(2).all(|w| w[0] <= w[1])
            && col_ptr[n] == row_idx.len()
            && row_idx.len() == values.len()
            && (0..n).all(|c| {
                let rows = &row_idx[col_ptr[c]..col_ptr[c + 1]];
                rows.windows(2).all(|w| w[0] < w[1]) && rows.last().is_none_or(|&r| r <= c)
            });
        if !valid {
            return Err(Error::Internal(
                "a malformed upper triangle for the sparse Cholesky factor".into(),
            ));
        }
        let structure = SymbolicSparseColMatRef::new_checked(n, n, col_ptr, None, row_idx);
        let matrix = SparseColMatRef::new(structure, values);
        let symbolic = factorize_symbolic_cholesky(
            structure,
            Side::Upper,
            SymmetricOrdering::Amd,
            CholeskySymbolicParams {
                // The selected inverse walks supernodes.
                supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
                ..Default::default()
            },
        )
        .map_err(|e| Error::Internal(format!("sparse Cholesky analysis: {e:?}")))?;
        let mut factor = vec![0.0; symbolic.len_val()];
        let par = parallel();
        let mut scratch = MemBuffer::try_new(
            symbolic.factorize_numeric_llt_scratch::<f64>(par, Default::default()),
        )
        .map_err(|_| Error::Internal("no memory for the sparse Cholesky factor".into()))?;
        symbolic
            .factorize_numeric_llt(
                &mut factor,
                matrix,
                Side::Upper,
                Default::default(),
                par,
                MemStack::new(&mut scratch),
                Default::default(),
            )
            .map_err(|e| {
                Error::Internal(format!(
                    "the reduced normal matrix ({n} unknowns) is not positive definite ({e:?}): a prior σ is too large for the data"
                ))
            })?;
        Ok(SparseCholesky {
            n,
            symbolic,
            values: factor,
        })
    }

    /// A⁻¹ B in place, B n × k column-major.
    pub fn solve_in_place(&self, rhs: &mut Mat<f64>) {
        let par = parallel();
        let llt = LltRef::new(&self.symbolic, &self.values);
        let mut scratch = MemBuffer::new(
            self.symbolic
                .solve_in_place_scratch::<f64>(rhs.ncols(), par),
        );
        llt.solve_in_place_with_conj(Conj::No, rhs.as_mut(), par, MemStack::new(&mut scratch));
    }

    /// A⁻¹ b.
    pub fn solve(&self, rhs: &[f64]) -> Vec<f64> {
        let mut b = Mat::from_fn(self.n, 1, |i, _| rhs[i]);
        self.solve_in_place(&mut b);
        (0..self.n).map(|i| b[(i, 0)]).collect()
    }

    /// The whole A⁻¹, dense (n solves, in blocks of columns).
    pub fn inverse(&self) -> Mat<f64> {
        let n = self.n;
        let mut out = Mat::<f64>::zeros(n, n);
        let width = 256;
        for start in (0..n).step_by(width) {
            let k = width.min(n - start);
            let mut b = Mat::from_fn(n, k, |i, j| if i == start + j { 1.0 } else { 0.0 });
            self.solve_in_place(&mut b);
            out.subcols_mut(start, k).copy_from(&b);
        }
        out
    }

    /// A⁻¹ on the pattern of L (see the module doc).
    pub fn selected_inverse(&self) -> Result<SelectedInverse> {
        let SymbolicCholeskyRaw::Supernodal(sym) = self.symbolic.raw() else {
            return Err(Error::Internal(
                "the sparse Cholesky factor is not supernodal".into(),
            ));
        };
        let n = self.n;
        let llt = SupernodalLltRef::new(sym, &self.values);
        let count = sym.n_supernodes();
        let mut node_of = vec![0u32; n];
        let mut nodes: Vec<Node> = Vec::with_capacity(count);
        for s in 0..count {
            let sn = llt.supernode(s);
            let l = sn.val();
            let k = l.ncols();
            node_of[sn.start()..sn.start() + k].fill(s as u32);
            nodes.push(Node {
                start: sn.start(),
                width: k,
                below: sn.pattern().to_vec(),
                z: Mat::zeros(0, 0),
            });
        }
        for s in (0..count).rev() {
            let sn = llt.supernode(s);
            let l = sn.val();
            let k = l.ncols();
            let p = nodes[s].below.len();
            let ljj = l.subrows(0, k);
            // L_JJ⁻¹.
            let mut linv = Mat::<f64>::identity(k, k);
            solve_lower_triangular_in_place(ljj, linv.as_mut(), Par::Seq);
            let mut z = Mat::<f64>::zeros(k + p, k);
            let mut zjj = linv.transpose() * &linv;
            if p > 0 {
                // Yᵀ = L_JJ⁻ᵀ L_RJᵀ (k × p).
                let mut yt = l.subrows(k, p).transpose().to_owned();
                solve_upper_triangular_in_place(ljj.transpose(), yt.as_mut(), Par::Seq);
                let zrr = gather(&nodes, &node_of, &nodes[s].below)?;
                let zrj = -(&zrr * yt.transpose());
                zjj -= &yt * &zrj;
                z.subrows_mut(k, p).copy_from(&zrj);
            }
            // Symmetric up to rounding: keep the lower triangle's mirror exact.
            for c in 0..k {
                for r in c + 1..k {
                    let v = 0.5 * (zjj[(r, c)] + zjj[(c, r)]);
                    zjj[(r, c)] = v;
                    zjj[(c, r)] = v;
                }
            }
            z.subrows_mut(0, k).copy_from(&zjj);
            nodes[s].z = z;
        }
        // Each unknown's place in the factor's order.
        let position = match self.symbolic.perm() {
            Some(p) => p.arrays().1.to_vec(),
            None => (0..n).collect(),
        };
        Ok(SelectedInverse {
            position,
            node_of,
            nodes,
        })
    }
}

/// One supernode of the factor with its block of the inverse.
#[derive(Debug, Clone)]
struct Node {
    start: usize,
    width: usize,
    /// Rows below the diagonal block, ascending.
    below: Vec<usize>,
    /// Z on the node's rows (its columns, then `below`) × its columns.
    z: Mat<f64>,
}

impl Node {
    /// Z(row, column) for a row of this node's rows and one of its columns.
    fn at(&self, row: usize, column: usize) -> Option<f64> {
        let c = column.checked_sub(self.start).filter(|&c| c < self.width)?;
        let r = if row >= self.start && row < self.start + self.width {
            row - self.start
        } else {
            self.width + self.below.binary_search(&row).ok()?
        };
        Some(self.z[(r, c)])
    }
}

/// Z_RR from the later supernodes' blocks.
fn gather(nodes: &[Node], node_of: &[u32], rows: &[usize]) -> Result<Mat<f64>> {
    let p = rows.len();
    let mut out = Mat::<f64>::zeros(p, p);
    for (b, &c) in rows.iter().enumerate() {
        let t = &nodes[node_of[c] as usize];
        let col = c - t.start;
        // The rows of `rows` at or below c, walked along t's rows (both ascending).
        let mut cursor = 0;
        for (a, &r) in rows.iter().enumerate().skip(b) {
            let v = if r < t.start + t.width {
                t.z[(r - t.start, col)]
            } else {
                while cursor < t.below.len() && t.below[cursor] < r {
                    cursor += 1;
                }
                if t.below.get(cursor) != Some(&r) {
                    return Err(Error::Internal(format!(
                        "selected inverse: row {r} is not below column {c} in the factor"
                    )));
                }
                t.z[(t.width + cursor, col)]
            };
            out[(a, b)] = v;
            out[(b, a)] = v;
        }
    }
    Ok(out)
}

/// A⁻¹ on the pattern of the factor, addressed in the matrix's own order.
#[derive(Debug, Clone)]
pub struct SelectedInverse {
    /// Each unknown's position in the factor's order.
    position: Vec<usize>,
    node_of: Vec<u32>,
    nodes: Vec<Node>,
}

impl SelectedInverse {
    /// (A⁻¹)_ij, or None where L has no entry for the pair.
    pub fn get(&self, i: usize, j: usize) -> Option<f64> {
        let (pi, pj) = (*self.position.get(i)?, *self.position.get(j)?);
        let (row, column) = (pi.max(pj), pi.min(pj));
        self.nodes[self.node_of[column] as usize].at(row, column)
    }

    /// Calls `f(i, j, (A⁻¹)_ij)` for every pair of the pattern once, i ≠ j, in the matrix's
    /// own order.
    pub fn off_diagonal(&self, mut f: impl FnMut(usize, usize, f64)) {
        let mut unknown = vec![0; self.position.len()];
        for (i, &p) in self.position.iter().enumerate() {
            unknown[p] = i;
        }
        for node in &self.nodes {
            for c in 0..node.width {
                let rows = (c + 1..node.width).map(|r| (r, node.start + r));
                let below = node
                    .below
                    .iter()
                    .enumerate()
                    .map(|(x, &r)| (node.width + x, r));
                for (slot, row) in rows.chain(below) {
                    f(unknown[node.start + c], unknown[row], node.z[(slot, c)]);
                }
            }
        }
    }

    /// diag(A⁻¹).
    pub fn diagonal(&self) -> Vec<f64> {
        (0..self.position.len())
            .map(|i| self.get(i, i).expect("the diagonal is in the pattern"))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::linalg::solvers::DenseSolveCore;
    use rand::{Rng, SeedableRng};

    /// A random sparse SPD matrix with the adjustment's shape: chains of blocks (knots) tied
    /// to their neighbours and to other chains, and a few dense rows (the calibration).
    fn matrix(chains: usize, knots: usize, seed: u64) -> Mat<f64> {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let (b, dense) = (3, 4);
        let n = dense + chains * knots * b;
        let mut a = Mat::<f64>::zeros(n, n);
        let col = |ch: usize, k: usize, i: usize| dense + (ch * knots + k) * b + i;
        let add_clique = |a: &mut Mat<f64>, idx: &[usize], rng: &mut rand::rngs::StdRng| {
            let v: Vec<f64> = idx.iter().map(|_| rng.random_range(-1.0..1.0)).collect();
            for (x, &i) in idx.iter().enumerate() {
                for (y, &j) in idx.iter().enumerate() {
                    a[(i, j)] += v[x] * v[y];
                }
            }
        };
        for ch in 0..chains {
            for k in 0..knots {
                for _ in 0..4 {
                    let mut idx: Vec<usize> = (0..dense).collect();
                    idx.extend((0..b).map(|i| col(ch, k, i)));
                    if k + 1 < knots {
                        idx.extend((0..b).map(|i| col(ch, k + 1, i)));
                    }
                    if ch + 1 < chains {
                        let other = knots - 1 - k;
                        idx.extend((0..b).map(|i| col(ch + 1, other, i)));
                    }
                    add_clique(&mut a, &idx, &mut rng);
                }
            }
        }
        for i in 0..n {
            a[(i, i)] += 0.1;
        }
        a
    }

    fn upper_of(a: &Mat<f64>) -> (Vec<usize>, Vec<usize>, Vec<f64>) {
        let n = a.nrows();
        let (mut ptr, mut rows, mut vals) = (vec![0], Vec::new(), Vec::new());
        for c in 0..n {
            for r in 0..=c {
                if a[(r, c)] != 0.0 {
                    rows.push(r);
                    vals.push(a[(r, c)]);
                }
            }
            ptr.push(rows.len());
        }
        (ptr, rows, vals)
    }

    /// Solve, whole inverse and selected inverse against faer's dense Cholesky: within
    /// 1e-10 of the largest entry of A⁻¹; the selected inverse holds every pair that A
    /// couples, and the diagonal.
    #[test]
    fn sparse_factor_and_selected_inverse_match_the_dense_inverse() {
        for (chains, knots, seed) in [(1, 1, 1), (3, 5, 2), (8, 12, 3)] {
            let a = matrix(chains, knots, seed);
            let n = a.nrows();
            let dense = a.llt(Side::Lower).unwrap().inverse();
            let big = (0..n * n).fold(0.0f64, |m, k| m.max(dense[(k / n, k % n)].abs()));
            let (ptr, rows, vals) = upper_of(&a);
            let f = SparseCholesky::factor(n, &ptr, &rows, &vals).unwrap();
            let b: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin()).collect();
            let x = f.solve(&b);
            for i in 0..n {
                let want: f64 = (0..n).map(|j| dense[(i, j)] * b[j]).sum();
                assert!(
                    (x[i] - want).abs() <= 1e-10 * big * n as f64,
                    "{} vs {want}",
                    x[i]
                );
            }
            let inv = f.inverse();
            let sel = f.selected_inverse().unwrap();
            let diag = sel.diagonal();
            let mut pairs = 0;
            for i in 0..n {
                assert!((diag[i] - dense[(i, i)]).abs() <= 1e-10 * big);
                for j in 0..n {
                    assert!((inv[(i, j)] - dense[(i, j)]).abs() <= 1e-10 * big);
                    match sel.get(i, j) {
                        Some(v) => {
                            assert!((v - dense[(i, j)]).abs() <= 1e-10 * big, "({i}, {j})");
                            assert_eq!(Some(v), sel.get(j, i));
                            pairs += 1;
                        }
                        None => assert!(a[(i, j)] == 0.0, "({i}, {j}) coupled but not selected"),
                    }
                }
            }
            assert!(pairs >= n);
        }
    }

    #[test]
    fn an_indefinite_matrix_is_an_error() {
        let a = Mat::from_fn(2, 2, |r, c| if r == c { 1.0 } else { 2.0 });
        let (ptr, rows, vals) = upper_of(&a);
        let e = SparseCholesky::factor(2, &ptr, &rows, &vals).unwrap_err();
        assert!(e.to_string().contains("not positive definite"), "{e}");
        assert!(SparseCholesky::factor(2, &[0, 1], &[0], &[1.0]).is_err());
    }
}
