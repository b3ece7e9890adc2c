//! Normal-equation sums per (plane, strip) group (ADJUSTMENT.md §4): for each active point,
//! the row a = [plane (3) | estimated calibration | estimated strip corrections] of A, and
//!
//!   N += w a aᵀ,   b −= w a·misclosure,   Ω += w·misclosure²
//!
//! in f64. This is the per-point work the GPU kernel twins; the groups are independent, so
//! rayon sums them in parallel and the result does not depend on the thread count.

use rayon::prelude::*;

use super::model::{PlaneState, Row, evaluate};
use super::tieset::TieSet;
use super::unknowns::Unknowns;
use crate::sensor::SensorModel;

/// One group's sums; `ata` is the upper triangle of N packed row by row.
#[derive(Debug, Clone, PartialEq)]
pub struct Sums {
    pub count: u32,
    pub ata: Vec<f64>,
    pub atb: Vec<f64>,
    pub omega: f64,
}

impl Sums {
    pub fn zeros(m: usize) -> Sums {
        Sums {
            count: 0,
            ata: vec![0.0; m * (m + 1) / 2],
            atb: vec![0.0; m],
            omega: 0.0,
        }
    }

    /// Adds one weighted row.
    #[inline]
    pub fn add(&mut self, a: &[f64], w: f64, misclosure: f64) {
        let m = a.len();
        let mut k = 0;
        for i in 0..m {
            let wa = w * a[i];
            for &aj in &a[i..m] {
                self.ata[k] += wa * aj;
                k += 1;
            }
            self.atb[i] -= wa * misclosure;
        }
        self.omega += w * misclosure * misclosure;
        self.count += 1;
    }

    /// N\[i\]\[j\] for any i, j.
    #[inline]
    pub fn n(&self, m: usize, i: usize, j: usize) -> f64 {
        let (i, j) = if i <= j { (i, j) } else { (j, i) };
        self.ata[packed(m, i, j)]
    }
}

/// Index of (i, j), i ≤ j, in a packed upper triangle of order m.
#[inline]
pub fn packed(m: usize, i: usize, j: usize) -> usize {
    i * (2 * m - i + 1) / 2 + (j - i)
}

/// The row of A for the estimated unknowns, into `out` (length [`Unknowns::row_len`]); the
/// strip corrections' partials are split between the left and right knot of the point's
/// interval by `alpha`, the right knot's weight (0 for constant corrections).
#[inline]
pub fn pack_row(row: &Row, u: &Unknowns, alpha: f64, out: &mut [f64]) {
    out[..3].copy_from_slice(&row.plane);
    let nc = u.calibration.len();
    let ns = u.strip_kinds.len();
    for (k, &c) in u.calibration.iter().enumerate() {
        out[3 + k] = row.calibration[c];
    }
    if u.timeline.slots() == 1 {
        for (k, &s) in u.strip_kinds.iter().enumerate() {
            out[3 + nc + k] = row.d[s];
        }
    } else {
        for (k, &s) in u.strip_kinds.iter().enumerate() {
            out[3 + nc + k] = (1.0 - alpha) * row.d[s];
            out[3 + nc + ns + k] = alpha * row.d[s];
        }
    }
}

/// What every pass over the points needs.
pub struct Pass<'a> {
    pub set: &'a TieSet,
    pub model: &'a SensorModel,
    /// Per strip, its corrections at its knots ([`Unknowns::timeline`]).
    pub strips: &'a [Vec<[f64; 6]>],
    pub planes: &'a [PlaneState],
    pub unknowns: &'a Unknowns,
    /// Observation residuals so far, one per point.
    pub v: &'a [[f32; 8]],
    /// Points that take part (not rejected, plane not dropped).
    pub active: &'a [bool],
}

impl Pass<'_> {
    /// Point `i`'s knot interval and the weight of its right knot ([`super::timeline::locate`]).
    #[inline]
    fn place(&self, i: usize) -> (usize, f64) {
        let p = &self.set.points[i];
        self.unknowns.timeline.locate(p.strip as usize, p.time)
    }

    /// Evaluates point `i` at `place`, its strip correction interpolated there.
    #[inline]
    fn row_at(&self, i: usize, place: (usize, f64)) -> Row {
        let p = &self.set.points[i];
        let strip = super::timeline::blend(&self.strips[p.strip as usize], place);
        evaluate(
            self.model,
            &self.set.frame,
            &strip,
            &self.planes[p.plane as usize],
            p,
            &self.v[i],
        )
    }

    /// Evaluates point `i`.
    #[inline]
    pub fn row(&self, i: usize) -> Row {
        self.row_at(i, self.place(i))
    }

    /// Point `i`'s row of A, into `out`; returns its evaluation and its knot interval.
    #[inline]
    pub fn packed_row(&self, i: usize, out: &mut [f64]) -> (Row, usize) {
        let place = self.place(i);
        let r = self.row_at(i, place);
        pack_row(&r, self.unknowns, place.1, out);
        (r, place.0)
    }

    /// The CPU accumulation: one [`Sums`] per group of the tie set.
    pub fn accumulate(&self) -> Vec<Sums> {
        let m = self.unknowns.row_len();
        self.set
            .groups
            .par_iter()
            .map(|g| {
                let mut sums = Sums::zeros(m);
                let mut a = vec![0.0; m];
                for i in g.start..g.end {
                    if !self.active[i] {
                        continue;
                    }
                    let (r, _) = self.packed_row(i, &mut a);
                    sums.add(&a, r.weight, r.misclosure);
                }
                sums
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packed_sums_are_the_outer_products() {
        let m = 5;
        let mut s = Sums::zeros(m);
        let rows = [
            [1.0, 2.0, -1.0, 0.5, 3.0],
            [0.2, -1.0, 4.0, 1.5, -2.0],
            [2.0, 0.0, 1.0, -0.5, 1.0],
        ];
        let w = [2.0, 0.5, 1.5];
        let g = [0.1, -0.3, 0.2];
        for k in 0..3 {
            s.add(&rows[k], w[k], g[k]);
        }
        for i in 0..m {
            for j in 0..m {
                let want: f64 = (0..3).map(|k| w[k] * rows[k][i] * rows[k][j]).sum();
                assert!((s.ata[packed(m, i.min(j), i.max(j))] - want).abs() < 1e-12);
            }
            let b: f64 = (0..3).map(|k| -w[k] * rows[k][i] * g[k]).sum();
            assert!((s.atb[i] - b).abs() < 1e-12);
        }
        let om: f64 = (0..3).map(|k| w[k] * g[k] * g[k]).sum();
        assert!((s.omega - om).abs() < 1e-12);
        assert_eq!(s.count, 3);
    }
}
