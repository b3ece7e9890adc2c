//! ECEF → WGS 84 / UTM (easting, northing, ellipsoidal height) for a block of nearby points, by a
//! local cubic polynomial fitted to the exact path and checked against it.
//!
//! # Why
//!
//! The exact path per point, [`ecef_to_geodetic`] (Vermeille) then [`UtmZone::forward`]
//! (Karney–Krüger series: atan2, asinh, sinh, cosh, a complex Clenshaw sum), costs ~430 ns, ~480
//! ns with the covariance Jacobian: slower than PROJ. But a block of points (a few thousand,
//! consecutive in time) lies within a few kilometres, where ECEF → (E, N, h) is so smooth that
//! each Taylor degree is ~L/R (box size over Earth radius, ~1e-3) smaller than the last. A cubic
//! in local coordinates then matches the series to nanometres for ~60 multiply-adds per point
//! (~150 with the Jacobian). One core of a 2.45 GHz EPYC, strip data, all three coordinates:
//!
//! | ns per point            | coordinates | with Jacobian |
//! |-------------------------|-------------|---------------|
//! | exact                   | 430         | 485           |
//! | polynomial alone        | 22          | 55            |
//! | blocks of 4096, fitted  | 31          | 74            |
//! | blocks of 16384, fitted | 26          | 69            |
//!
//! (PROJ through pyproj takes ~210 ns, coordinates only.) A fit costs ~30 µs, so blocks of
//! 16384 points or more (or reusing a fit, see [`LocalUtm::covers`]) keep it near 5 % of the work.
//!
//! # Method
//!
//! [`LocalBox::of`] bounds the block, in one pass, in the east-north-up axes of its first point.
//! [`LocalUtm::fit`] maps that box onto the unit cube [−1, 1]³ (each half-extent raised to at
//! least [`MIN_HALF_EXTENT`]; over [`MAX_HALF_EXTENT`], no fit) and evaluates the exact path at
//! 4 × 4 × 3 Chebyshev–Gauss nodes (east, north, up). On that grid the products T_p T_q T_r of
//! Chebyshev polynomials are discretely orthogonal, so the least-squares fit onto the 19 terms of
//! total degree ≤ 3 and degree ≤ 2 in up (along the box's up axis E and N hardly change) is a
//! discrete cosine transform, no linear solve. The fit is then checked against the exact path at
//! the 8 corners and 4 interior points, none of them nodes: values everywhere, the Jacobian at
//! two corners. A miss beyond [`VALUE_TOLERANCE`] or [`JACOBIAN_TOLERANCE`] refuses the fit, and
//! the caller stays on the exact path, which is here too: [`exact`], [`exact_with_jacobian`].
//! Points outside the fitted box are refused one by one, so any input gets either the polynomial
//! within its checked box or the exact series.
//!
//! The Jacobian ∂(E, N, h)/∂(X, Y, Z) is the polynomial's gradient times the box's linear map,
//! the same matrix as the exact `enu_to_grid_at_height(lat, h) · ecef_to_enu_rotation(lat, lon)`.
//!
//! # Accuracy
//!
//! Worst difference from the exact series (which matches PROJ to nanometres), over boxes centred
//! at −80° … 80° latitude, up to 3.5° from the central meridian, 0–8.5 km height, both
//! hemispheres, 208 points each; cubes, the up half-extent capped at 4.75 km:
//!
//! | half-extent | E, N, h | Jacobian (relative, Frobenius) |
//! |-------------|---------|--------------------------------|
//! | ≤ 1 km      | 9 nm    | 8e-11                          |
//! | 2 km        | 70 nm   | 1.3e-10                        |
//! | 3 km        | 0.34 µm | 4.4e-10                        |
//! | 4 km        | 1.1 µm  | 1.0e-9                         |
//! | 4.95 km     | 2.4 µm  | 1.8e-9                         |
//!
//! It does not depend on latitude. Below ~1 km it is the exact path's own rounding (a northing of
//! 10⁷ m has an ulp of 2 nm); above, the cubic's truncation, growing as L⁴.
//!
//! # Other maps
//!
//! The fit needs only the exact map at its nodes and check points ([`ExactMap`]), so the same
//! code serves any smooth map of a small block: `georef::output` fits projected PROJ CRSs
//! (PROJ called 61 + 12 times per block instead of once per point) and, over a block of a
//! delivered strip's grid coordinates ([`LocalBox::axis_aligned`]), the inverse from a
//! projected CRS back to ECEF. Where the exact map is not smooth inside the box (a bilinear
//! grid shift or geoid across a cell line) the check refuses the fit and the caller stays on
//! the exact map per point.
//!
//! # Use
//!
//! ```
//! use rigor::frames::local_utm::{LocalBox, LocalUtm, exact_with_jacobian};
//! use rigor::frames::{geodetic_to_ecef, utm::UtmZone};
//!
//! let zone = UtmZone::new(32, true).unwrap();
//! let block: Vec<[f64; 3]> = (0..100)
//!     .map(|i| geodetic_to_ecef(0.82 + 1e-6 * i as f64, 0.16, 300.0).into())
//!     .collect();
//! // Once per block (skip the caller's invalid points here).
//! let fit = LocalBox::of(block.iter().copied()).and_then(|b| LocalUtm::fit(&zone, &b));
//! for p in &block {
//!     let (enh, jacobian) = fit
//!         .as_ref()
//!         .and_then(|f| f.project_with_jacobian(p))
//!         .unwrap_or_else(|| exact_with_jacobian(&zone, p));
//!     # let _ = (enh, jacobian);
//! }
//! ```
//!
//! A caller that runs its blocks in order can keep a fit while it still covers the next block,
//! fitting a [`grown`](LocalBox::grown) box (500 m of margin costs nothing in accuracy) when not:
//!
//! ```
//! # use rigor::frames::local_utm::{LocalBox, LocalUtm};
//! # let zone = rigor::frames::utm::UtmZone::new(32, true).unwrap();
//! # let block = LocalBox::of([[4_216_000.0, 680_000.0, 4_722_000.0]]).unwrap();
//! let mut fit: Option<LocalUtm> = None;
//! if !fit.as_ref().is_some_and(|f| f.covers(&block)) {
//!     fit = LocalUtm::fit(&zone, &block.grown(500.0));
//! }
//! ```

use super::utm::UtmZone;
use super::{Mat3, Vec3, ecef_to_enu_rotation, ecef_to_geodetic};

/// Largest accepted half-extent of a box along any local axis (m): the cubic's truncation error
/// grows as L⁴ and reaches ~2.5 µm here.
pub const MAX_HALF_EXTENT: f64 = 5_000.0;
/// Smallest half-extent the fit uses (m): a flat or degenerate block (one point, a line) gets
/// this much room, so the Jacobian is still fitted from well-separated nodes.
pub const MIN_HALF_EXTENT: f64 = 100.0;
/// Largest accepted error of a fitted E, N or h at a check point (m).
pub const VALUE_TOLERANCE: f64 = 5e-6;
/// Largest accepted relative (Frobenius) error of a fitted Jacobian at a check point.
pub const JACOBIAN_TOLERANCE: f64 = 5e-9;
/// How far (in units of the half-extent) past the fitted box a point may lie and still be
/// projected: room for rounding in the box test, far below any loss of accuracy.
const BOX_MARGIN: f64 = 1e-6;

/// Number of polynomial terms: total degree ≤ 3, degree ≤ 2 in the third (up) variable.
const TERMS: usize = 19;
/// Terms of degree ≤ 2, the ones a gradient has; they come first in [`EXPONENTS`].
const GRAD_TERMS: usize = 10;
/// Exponents (a, b, c) of s₀^a s₁^b s₂^c, ordered by total degree.
const EXPONENTS: [[usize; 3]; TERMS] = [
    [0, 0, 0],
    [1, 0, 0],
    [0, 1, 0],
    [0, 0, 1],
    [2, 0, 0],
    [1, 1, 0],
    [1, 0, 1],
    [0, 2, 0],
    [0, 1, 1],
    [0, 0, 2],
    [3, 0, 0],
    [2, 1, 0],
    [2, 0, 1],
    [1, 2, 0],
    [1, 1, 1],
    [1, 0, 2],
    [0, 3, 0],
    [0, 2, 1],
    [0, 1, 2],
];
/// Chebyshev nodes per local axis (east, north, up).
const NODES: [usize; 3] = [4, 4, 3];
/// Monomial coefficients of T₀ … T₃: T_p(x) = Σ_a CHEB[p][a] x^a.
const CHEB: [[f64; 4]; 4] = [
    [1.0, 0.0, 0.0, 0.0],
    [0.0, 1.0, 0.0, 0.0],
    [-1.0, 0.0, 2.0, 0.0],
    [0.0, -3.0, 0.0, 4.0],
];

/// The map a [`LocalUtm`] fits and falls back to: ECEF (m) → three coordinates, alone and with
/// their Jacobian ∂/∂(X, Y, Z). UTM's series is one ([`UtmZone`]); a PROJ projection is another
/// (`georef::output`), evaluated only at a block's nodes and check points.
pub trait ExactMap {
    fn value(&self, ecef: &[f64; 3]) -> [f64; 3];
    fn with_jacobian(&self, ecef: &[f64; 3]) -> ([f64; 3], Mat3);

    /// Largest accepted relative (Frobenius) difference between the fit's gradient and
    /// [`ExactMap::with_jacobian`] at a check point: [`JACOBIAN_TOLERANCE`] where that
    /// Jacobian is the map's own derivative.
    fn jacobian_tolerance(&self) -> f64 {
        JACOBIAN_TOLERANCE
    }
}

impl ExactMap for UtmZone {
    fn value(&self, ecef: &[f64; 3]) -> [f64; 3] {
        exact(self, ecef)
    }

    fn with_jacobian(&self, ecef: &[f64; 3]) -> ([f64; 3], Mat3) {
        exact_with_jacobian(self, ecef)
    }
}

/// Exact ECEF (m) → (easting, northing, ellipsoidal height) in `zone`.
pub fn exact(zone: &UtmZone, ecef: &[f64; 3]) -> [f64; 3] {
    let (lat, lon, h) = ecef_to_geodetic(&Vec3::from(*ecef));
    let g = zone.forward(lat, lon);
    [g.easting, g.northing, h]
}

/// [`exact`] with the Jacobian ∂(E, N, h)/∂(X, Y, Z) that the point's covariance needs.
pub fn exact_with_jacobian(zone: &UtmZone, ecef: &[f64; 3]) -> ([f64; 3], Mat3) {
    let (lat, lon, h) = ecef_to_geodetic(&Vec3::from(*ecef));
    let g = zone.forward(lat, lon);
    let j = g.enu_to_grid_at_height(lat, h) * ecef_to_enu_rotation(lat, lon);
    ([g.easting, g.northing, h], j)
}

/// The bounding box of a block of ECEF points in a local frame: the east-north-up axes at its
/// first finite point, so the box hugs a strip however it is oriented.
#[derive(Debug, Clone, Copy)]
pub struct LocalBox {
    origin: Vec3,
    axes: Mat3,
    lo: Vec3,
    hi: Vec3,
}

impl LocalBox {
    /// The box of the finite points among `points`; `None` when there is none. Non-finite points
    /// are skipped: no box holds them, so [`LocalUtm::project`] sends them to the exact path.
    pub fn of(points: impl IntoIterator<Item = [f64; 3]>) -> Option<LocalBox> {
        let finite = |p: &[f64; 3]| p.iter().all(|v| v.is_finite());
        let mut it = points.into_iter();
        let origin = Vec3::from(it.find(finite)?);
        let (lat, lon, _) = ecef_to_geodetic(&origin);
        let axes = ecef_to_enu_rotation(lat, lon);
        let a: [[f64; 3]; 3] = std::array::from_fn(|r| std::array::from_fn(|c| axes[(r, c)]));
        let (mut lo, mut hi) = ([0.0; 3], [0.0; 3]);
        for p in it {
            let d = [p[0] - origin.x, p[1] - origin.y, p[2] - origin.z];
            let l = a.map(|row| row[0] * d[0] + row[1] * d[1] + row[2] * d[2]);
            // A NaN or infinite coordinate makes the sum non-finite: skip the point.
            if (l[0] + l[1] + l[2]).is_finite() {
                for i in 0..3 {
                    lo[i] = if l[i] < lo[i] { l[i] } else { lo[i] };
                    hi[i] = if l[i] > hi[i] { l[i] } else { hi[i] };
                }
            }
        }
        Some(LocalBox {
            origin,
            axes,
            lo: lo.into(),
            hi: hi.into(),
        })
    }

    /// The box of the finite points among `points` in their own axes (no rotation): for a map
    /// whose input is already a local grid, such as a projected CRS's coordinates going back to
    /// ECEF.
    pub fn axis_aligned(points: impl IntoIterator<Item = [f64; 3]>) -> Option<LocalBox> {
        let finite = |p: &[f64; 3]| p.iter().all(|v| v.is_finite());
        let mut it = points.into_iter().filter(finite);
        let origin = Vec3::from(it.next()?);
        let (mut lo, mut hi) = (Vec3::zeros(), Vec3::zeros());
        for p in it {
            let d = Vec3::from(p) - origin;
            lo = lo.inf(&d);
            hi = hi.sup(&d);
        }
        Some(LocalBox {
            origin,
            axes: Mat3::identity(),
            lo,
            hi,
        })
    }

    /// The box widened by `metres` on every side: a fit to it goes on [covering](LocalUtm::covers)
    /// the next blocks of a strip for a while, and saves their fits.
    pub fn grown(self, metres: f64) -> LocalBox {
        let pad = Vec3::repeat(metres);
        LocalBox {
            lo: self.lo - pad,
            hi: self.hi + pad,
            ..self
        }
    }

    /// The 8 corners, ECEF.
    fn corners(&self) -> impl Iterator<Item = [f64; 3]> + '_ {
        (0..8).map(move |i| {
            let pick = |bit: usize, k: usize| if i & bit == 0 { self.lo[k] } else { self.hi[k] };
            let l = Vec3::new(pick(1, 0), pick(2, 1), pick(4, 2));
            (self.origin + self.axes.transpose() * l).into()
        })
    }
}

/// E, N, h of a block as one cubic polynomial in the block's unit-cube coordinates
/// s = A (x − c), fitted and checked by [`LocalUtm::fit`].
#[derive(Debug, Clone)]
pub struct LocalUtm {
    /// Centre c of the box (ECEF, m).
    centre: [f64; 3],
    /// A, by rows: ECEF offsets to unit-cube coordinates (local axes over half-extents).
    to_unit: [[f64; 3]; 3],
    /// The exact E, N, h at the centre, kept apart so the polynomial holds only small numbers.
    reference: [f64; 3],
    /// Monomial coefficients per term of [`EXPONENTS`], for E, N, h.
    coef: [[f64; 3]; TERMS],
    /// The Jacobian's polynomials: `jacobian[k]` multiplies term k (degree ≤ 2) of
    /// ∂(E, N, h)/∂(X, Y, Z), a column-major 3 × 3 matrix (the gradient in s times A).
    jacobian: [[f64; 9]; GRAD_TERMS],
}

impl LocalUtm {
    /// Fits the block's polynomial in `zone`, or `None` when the box is larger than
    /// [`MAX_HALF_EXTENT`] or the fit misses the exact path at a check point. Costs 61 exact
    /// evaluations (~30 µs in all).
    pub fn fit(zone: &impl ExactMap, block: &LocalBox) -> Option<LocalUtm> {
        let half = (block.hi - block.lo) / 2.0;
        if !half.iter().all(|h| *h <= MAX_HALF_EXTENT) {
            return None;
        }
        let half = half.map(|h| h.max(MIN_HALF_EXTENT));
        let centre = block.origin + block.axes.transpose() * ((block.lo + block.hi) / 2.0);
        // Unit cube → ECEF.
        let from_unit = block.axes.transpose() * Mat3::from_diagonal(&half);
        let at = |s: [f64; 3]| -> [f64; 3] { (centre + from_unit * Vec3::from(s)).into() };
        let reference = zone.value(&centre.into());

        // Chebyshev coefficients c_pqr (p + q + r ≤ 3) by the discrete cosine transform.
        // t[axis][k][p] = T_p at node k of that axis.
        let t: [[[f64; 4]; 4]; 3] = std::array::from_fn(|axis| {
            std::array::from_fn(|k| {
                let x = (std::f64::consts::PI * (k as f64 + 0.5) / NODES[axis] as f64).cos();
                CHEB.map(|c| c.iter().rev().fold(0.0, |acc, c| acc * x + c))
            })
        });
        let mut c = [[[[0.0; 3]; 3]; 4]; 4];
        for t0 in &t[0][..NODES[0]] {
            for t1 in &t[1][..NODES[1]] {
                for t2 in &t[2][..NODES[2]] {
                    // T₁(x) = x: the node itself.
                    let f = zone.value(&at([t0[1], t1[1], t2[1]]));
                    let f = [0, 1, 2].map(|o| f[o] - reference[o]);
                    for p in 0..4 {
                        for q in 0..4 - p {
                            for r in 0..(3 - p - q).min(2) + 1 {
                                let w = t0[p] * t1[q] * t2[r];
                                for o in 0..3 {
                                    c[p][q][r][o] += w * f[o];
                                }
                            }
                        }
                    }
                }
            }
        }
        // Normalise (1/n for degree 0, 2/n otherwise) and expand into monomials.
        let norm = |axis: usize, p: usize| (if p == 0 { 1.0 } else { 2.0 }) / NODES[axis] as f64;
        let mut coef = [[0.0; 3]; TERMS];
        for (k, &[a, b, cc]) in EXPONENTS.iter().enumerate() {
            for p in (a..4).step_by(2) {
                for q in (b..4 - p).step_by(2) {
                    for r in (cc..(3 - p - q).min(2) + 1).step_by(2) {
                        let w = norm(0, p) * norm(1, q) * norm(2, r);
                        let t = CHEB[p][a] * CHEB[q][b] * CHEB[r][cc] * w;
                        for o in 0..3 {
                            coef[k][o] += t * c[p][q][r][o];
                        }
                    }
                }
            }
        }
        // ∂out_o/∂x_c = Σ_i ∂out_o/∂s_i · A[i][c], term by term.
        let to_unit = Mat3::from_diagonal(&half.map(|h| 1.0 / h)) * block.axes;
        let mut jacobian = [[0.0; 9]; GRAD_TERMS];
        for (k, e) in EXPONENTS.iter().enumerate() {
            for i in (0..3).filter(|&i| e[i] > 0) {
                let mut d = *e;
                d[i] -= 1;
                let j = EXPONENTS.iter().position(|x| *x == d).expect("closed set");
                for (c, o) in (0..3).flat_map(|c| (0..3).map(move |o| (c, o))) {
                    jacobian[j][3 * c + o] += e[i] as f64 * coef[k][o] * to_unit[(i, c)];
                }
            }
        }
        let fitted = LocalUtm {
            centre: centre.into(),
            to_unit: std::array::from_fn(|r| std::array::from_fn(|c| to_unit[(r, c)])),
            reference,
            coef,
            jacobian,
        };
        fitted.agrees_with_exact(zone, &at).then_some(fitted)
    }

    /// Whether all of `block` lies in the fitted box, so that this fit serves it too (every
    /// [`project`](Self::project) of its points succeeds).
    pub fn covers(&self, block: &LocalBox) -> bool {
        block.corners().all(|c| self.unit(&c).is_some())
    }

    /// Checks the fit at points that are not nodes: the 8 corners (two with the Jacobian) and
    /// 4 interior points.
    fn agrees_with_exact(&self, zone: &impl ExactMap, at: &impl Fn([f64; 3]) -> [f64; 3]) -> bool {
        const INTERIOR: [[f64; 3]; 4] = [
            [0.55, -0.21, 0.43],
            [-0.77, 0.38, -0.66],
            [0.12, 0.91, -0.27],
            [-0.36, -0.62, 0.84],
        ];
        let corners =
            (0..8).map(|i| [i & 1, i & 2, i & 4].map(|b| if b == 0 { -1.0 } else { 1.0 }));
        // `<=`, so that a NaN fails.
        let close =
            |v: [f64; 3], w: [f64; 3]| (0..3).all(|o| (v[o] - w[o]).abs() <= VALUE_TOLERANCE);
        for (n, s) in corners.chain(INTERIOR).enumerate() {
            let x = at(s);
            let Some((v, j)) = self.project_with_jacobian(&x) else {
                return false;
            };
            let ok = if n == 0 || n == 7 {
                let (want, want_j) = zone.with_jacobian(&x);
                close(v, want) && (j - want_j).norm() <= zone.jacobian_tolerance() * want_j.norm()
            } else {
                close(v, zone.value(&x))
            };
            if !ok {
                return false;
            }
        }
        true
    }

    /// Unit-cube coordinates of `ecef`, or `None` outside the fitted box (or non-finite).
    #[inline]
    fn unit(&self, ecef: &[f64; 3]) -> Option<[f64; 3]> {
        let d = [0, 1, 2].map(|i| ecef[i] - self.centre[i]);
        let a = &self.to_unit;
        let s = a.map(|row| row[0] * d[0] + row[1] * d[1] + row[2] * d[2]);
        s.iter().all(|v| v.abs() <= 1.0 + BOX_MARGIN).then_some(s)
    }

    /// The terms s₀^a s₁^b s₂^c in the order of [`EXPONENTS`].
    #[inline]
    fn monomials(s: [f64; 3]) -> [f64; TERMS] {
        let [x, y, z] = s;
        let (xx, yy, zz) = (x * x, y * y, z * z);
        [
            1.0,
            x,
            y,
            z,
            xx,
            x * y,
            x * z,
            yy,
            y * z,
            zz,
            xx * x,
            xx * y,
            xx * z,
            x * yy,
            x * y * z,
            x * zz,
            yy * y,
            yy * z,
            y * zz,
        ]
    }

    /// E, N, h of `ecef` from the polynomial; `None` outside the fitted box (use [`exact`]).
    #[inline]
    pub fn project(&self, ecef: &[f64; 3]) -> Option<[f64; 3]> {
        let m = Self::monomials(self.unit(ecef)?);
        Some(self.values(&m))
    }

    /// [`project`](Self::project) with the Jacobian ∂(E, N, h)/∂(X, Y, Z); `None` outside the
    /// fitted box (use [`exact_with_jacobian`]).
    #[inline]
    pub fn project_with_jacobian(&self, ecef: &[f64; 3]) -> Option<([f64; 3], Mat3)> {
        let m = Self::monomials(self.unit(ecef)?);
        let mut j = [0.0; 9];
        for (c, m) in self.jacobian.iter().zip(m).rev() {
            for (j, c) in j.iter_mut().zip(c) {
                *j += c * m;
            }
        }
        let j = Mat3::from_column_slice(&j);
        Some((self.values(&m), j))
    }

    /// Σ coef_k m_k, smallest terms first, plus the reference values last.
    #[inline]
    fn values(&self, m: &[f64; TERMS]) -> [f64; 3] {
        let mut v = [0.0; 3];
        for (c, m) in self.coef.iter().zip(m).rev() {
            for (v, c) in v.iter_mut().zip(c) {
                *v += c * m;
            }
        }
        [0, 1, 2].map(|o| v[o] + self.reference[o])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frames::{geodetic_to_ecef, rot_x, rot_z};

    /// xorshift64*: deterministic uniform numbers in [−1, 1).
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            let u = self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11;
            u as f64 / (1u64 << 52) as f64 - 1.0
        }
    }

    /// `n` random points, plus the 8 corners, of the box with half-extents `half` (east, north,
    /// up) centred at (lat, lon, h); degrees and metres.
    fn block(lat: f64, lon: f64, h: f64, half: [f64; 3], n: usize, rng: &mut Rng) -> Vec<[f64; 3]> {
        let (lat, lon) = (lat.to_radians(), lon.to_radians());
        let c = geodetic_to_ecef(lat, lon, h);
        let back = ecef_to_enu_rotation(lat, lon).transpose();
        let corners =
            (0..8).map(|i| [i & 1, i & 2, i & 4].map(|b| if b == 0 { -1.0 } else { 1.0 }));
        let random: Vec<[f64; 3]> = (0..n)
            .map(|_| [rng.next(), rng.next(), rng.next()])
            .collect();
        corners
            .chain(random)
            .map(|s| (c + back * Vec3::new(s[0] * half[0], s[1] * half[1], s[2] * half[2])).into())
            .collect()
    }

    /// Worst value error (m) and relative Jacobian error of the block's fit over its points;
    /// `None` when the fit is refused.
    fn worst(zone: &UtmZone, points: &[[f64; 3]]) -> Option<(f64, f64)> {
        let fit = LocalUtm::fit(zone, &LocalBox::of(points.iter().copied())?)?;
        let (mut dv, mut dj) = (0.0_f64, 0.0_f64);
        for p in points {
            let (v, j) = fit
                .project_with_jacobian(p)
                .expect("a block's point is in its box");
            let (want, want_j) = exact_with_jacobian(zone, p);
            assert_eq!(fit.project(p), Some(v));
            for o in 0..3 {
                dv = dv.max((v[o] - want[o]).abs());
            }
            dj = dj.max((j - want_j).norm() / want_j.norm());
        }
        Some((dv, dj))
    }

    #[test]
    fn whole_zone_both_hemispheres_typical_and_largest_boxes() {
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
        // (half-extents, centre height): typical 2 km × 2 km × 600 m blocks at heights from
        // −500 m to 9 km, and nearly the largest box accepted (its box in the axes of a corner
        // is a little wider), spanning −500 m … 9 km.
        let typical = [1000.0, 1000.0, 300.0];
        let largest = [0.99 * MAX_HALF_EXTENT, 0.99 * MAX_HALF_EXTENT, 4750.0];
        let heights = [-200.0, 1500.0, 4000.0, 8700.0];
        for (north, zone_no) in [(true, 33), (false, 19)] {
            let zone = UtmZone::new(zone_no, north).unwrap();
            let cm = zone.central_meridian_deg() as f64;
            let mut max = [(0.0_f64, 0.0_f64); 2];
            for i in 0..=32 {
                let lat = -80.0 + 5.0 * i as f64;
                for k in 0..=14 {
                    let lon = cm - 3.5 + 0.5 * k as f64;
                    let h = heights[(i + k) % heights.len()];
                    for (m, (half, h)) in [(typical, h), (largest, 4250.0)].into_iter().enumerate()
                    {
                        let points = block(lat, lon, h, half, 40, &mut rng);
                        let (dv, dj) = worst(&zone, &points)
                            .unwrap_or_else(|| panic!("no fit at {lat}°, {lon}°, box {half:?}"));
                        assert!(dv <= 1e-5, "{dv} m at {lat}°, {lon}°, box {half:?}");
                        assert!(dj <= 1e-8, "Jacobian {dj} at {lat}°, {lon}°, box {half:?}");
                        max[m] = (max[m].0.max(dv), max[m].1.max(dj));
                    }
                }
            }
            println!(
                "zone {zone_no} north {north}: typical {:?}, largest {:?}",
                max[0], max[1]
            );
        }
    }

    #[test]
    fn refuses_what_it_cannot_fit_and_survives_degenerate_blocks() {
        let zone = UtmZone::new(32, true).unwrap();
        let mut rng = Rng(7);
        // Wider than the limit: no fit.
        let big = block(
            50.0,
            9.0,
            500.0,
            [MAX_HALF_EXTENT * 1.01, 100.0, 100.0],
            10,
            &mut rng,
        );
        assert!(LocalUtm::fit(&zone, &LocalBox::of(big.iter().copied()).unwrap()).is_none());
        // Near the projection's singularity (equator, 90° from the central meridian) the cubic
        // cannot follow: no fit, or an accurate one.
        let wild = block(0.0, 9.0 + 89.9, 0.0, [1000.0; 3], 20, &mut rng);
        if let Some((dv, dj)) = worst(&zone, &wild) {
            assert!(dv <= 1e-5 && dj <= 1e-8, "{dv} m, {dj}");
        }
        // NaN and infinite points are skipped by the box and refused by `project`.
        let mut points = block(50.0, 9.0, 500.0, [800.0, 600.0, 50.0], 10, &mut rng);
        points.push([f64::NAN, 1.0, 2.0]);
        points.insert(0, [f64::INFINITY, 0.0, 0.0]);
        let fit = LocalUtm::fit(&zone, &LocalBox::of(points.iter().copied()).unwrap()).unwrap();
        assert!(fit.project(&[f64::NAN, 1.0, 2.0]).is_none());
        assert!(
            fit.project_with_jacobian(&[f64::INFINITY, 0.0, 0.0])
                .is_none()
        );
        assert!(LocalBox::of([[f64::NAN; 3]]).is_none());
        assert!(LocalBox::of([]).is_none());
        // One point, repeated; points on a line: fitted in the minimal box, exact at them.
        let p = block(-33.0, 9.5, 120.0, [0.0; 3], 0, &mut rng)[0];
        let line: Vec<[f64; 3]> = (0..50)
            .map(|i| {
                [
                    p[0] + 3.0 * i as f64,
                    p[1] - 2.0 * i as f64,
                    p[2] + i as f64,
                ]
            })
            .collect();
        for points in [vec![p; 100], line] {
            let (dv, dj) = worst(&zone, &points).expect("a degenerate block still fits");
            assert!(dv <= 1e-5 && dj <= 1e-8, "{dv} m, {dj}");
        }
        // A block at the Earth's centre, where the height is undefined: no fit.
        assert!(LocalUtm::fit(&zone, &LocalBox::of([[0.0; 3]]).unwrap()).is_none());
    }

    #[test]
    fn anywhere_on_earth_a_fit_is_accurate_or_refused() {
        // Random boxes and orientations in random zones, far outside them too (up to 180° from
        // the central meridian, where the projection itself breaks down near the equator).
        let mut rng = Rng(99);
        let mut refused = 0;
        for _ in 0..2000 {
            let zone = UtmZone::new(1 + (30.0 * (rng.next() + 1.0)) as u8 % 60, rng.next() > 0.0);
            let zone = zone.unwrap();
            let lat = 90.0 * rng.next();
            let lon = zone.central_meridian_deg() as f64 + 180.0 * rng.next().powi(3);
            let size = 6000.0 * (rng.next() + 1.0) / 2.0;
            let half = [0, 1, 2].map(|_| size * rng.next().abs());
            let mut points = block(lat, lon, 5000.0 + 6000.0 * rng.next(), half, 30, &mut rng);
            let turn = rot_z(3.0 * rng.next()) * rot_x(0.3 * rng.next());
            let centre = Vec3::from(points[0]);
            for p in &mut points {
                *p = (centre + turn * (Vec3::from(*p) - centre)).into();
            }
            match worst(&zone, &points) {
                Some((dv, dj)) => {
                    assert!(
                        dv <= 1e-5 && dj <= 1e-8,
                        "{dv} m, {dj} at {lat}°, {lon}°, {half:?}"
                    )
                }
                None => refused += 1,
            }
        }
        println!("refused {refused} of 2000");
        assert!(refused < 1000);
    }

    #[test]
    fn a_point_outside_the_box_is_refused() {
        let zone = UtmZone::new(32, true).unwrap();
        let points = block(47.0, 8.0, 900.0, [1000.0, 1000.0, 300.0], 50, &mut Rng(3));
        let b = LocalBox::of(points.iter().copied()).unwrap();
        let fit = LocalUtm::fit(&zone, &b).unwrap();
        let far = block(47.0, 8.0, 900.0 + 301.0, [0.0; 3], 0, &mut Rng(3))[0];
        assert!(fit.project(&far).is_none());
        assert!(fit.project_with_jacobian(&far).is_none());
        let east = block(47.0, 8.02, 900.0, [0.0; 3], 0, &mut Rng(3))[0];
        assert!(fit.project(&east).is_none());
        // A fit covers its own box and a part of it, not one that reaches further.
        assert!(fit.covers(&b));
        assert!(fit.covers(&LocalBox::of(points[10..20].iter().copied()).unwrap()));
        assert!(!fit.covers(&b.grown(1.0)));
        let wider = LocalBox::of(points.iter().copied().chain([east])).unwrap();
        assert!(!fit.covers(&wider));
        let fit = LocalUtm::fit(&zone, &wider.grown(500.0)).unwrap();
        assert!(fit.covers(&wider) && fit.project(&east).is_some());
    }
}
