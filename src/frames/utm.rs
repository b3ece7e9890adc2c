//! UTM on WGS84: forward and inverse, with meridian convergence and point scale factor.
//!
//! MODEL.md §5 asks for agreement with PROJ to better than 1 mm, and the covariance rotation needs
//! the convergence and scale too. The small Rust UTM crates use the classical Redfearn / Snyder
//! series, truncated in powers of the longitude difference, whose error grows fast off the central
//! meridian, and give at most an approximate convergence and no scale. So this module implements
//! Karney (2011), "Transverse Mercator with an accuracy of a few nanometers" (J. Geodesy 85,
//! 475–485): Krüger's series in the third flattening n, to order n⁶, evaluated with Clenshaw
//! summation on the complex Gauss–Schreiber coordinate ζ' = ξ' + iη'. That is the algorithm of
//! GeographicLib's `TransverseMercator` and of PROJ's default `tmerc`/`utm` (Poder/Engsager),
//! accurate to about 5 nm within 3 900 km of the central meridian, which covers a zone and far
//! beyond. The same complex derivative dζ/dζ' gives the meridian convergence and the scale exactly
//! (no finite differences).
//!
//! Angles are radians throughout. Zones are the standard 6° ones, with no Norway/Svalbard
//! exceptions (MODEL.md §5).
//!
//! # Convergence convention
//!
//! [`GridPoint::convergence`] γ has the sign of PROJ's `Factors.meridian_convergence`
//! (and GeographicLib's γ): it is the angle, clockwise, from true north to grid north (the true
//! azimuth of the grid's northing axis). It is positive east of the central meridian in
//! the northern hemisphere (there, true north points west of grid north) and negative west of it;
//! the signs flip in the southern hemisphere. A small local displacement with east and north
//! components (e, n) on the ellipsoid maps to grid components
//!
//! ```text
//! (E, N) = k · R(γ) · (e, n),   R(γ) = [[cos γ, −sin γ],
//!                                        [sin γ,  cos γ]]
//! ```
//!
//! i.e. true east maps to k·(cos γ, sin γ) and true north to k·(−sin γ, cos γ): both turned
//! counter-clockwise by γ from the grid axes. To rotate a local east-north covariance into grid
//! axes use C_EN = k² R(γ) C_en R(γ)ᵀ; [`GridPoint::enu_to_grid`] returns k·R(γ) with the
//! (ellipsoidal) height axis appended unchanged.

use std::f64::consts::{FRAC_PI_2, PI, TAU};

use super::geodetic::{hypot, radii_of_curvature};
use super::{Mat3, WGS84_A, WGS84_E2, WGS84_F};

/// UTM central scale factor.
const K0: f64 = 0.9996;
/// UTM false easting (m).
const FALSE_EASTING: f64 = 500_000.0;
/// UTM false northing in the southern hemisphere (m).
const FALSE_NORTHING_SOUTH: f64 = 10_000_000.0;

/// Third flattening n = f / (2 − f), the small parameter of Krüger's series.
const N: f64 = WGS84_F / (2.0 - WGS84_F);
const N2: f64 = N * N;
const N3: f64 = N2 * N;
const N4: f64 = N3 * N;
const N5: f64 = N4 * N;
const N6: f64 = N5 * N;

/// Rectifying radius A = a/(1 + n) · (1 + n²/4 + n⁴/64 + n⁶/256) (Karney 2011, eq. 14).
const A_RECT: f64 = WGS84_A / (1.0 + N) * (1.0 + N2 / 4.0 + N4 / 64.0 + N6 / 256.0);

/// Forward series coefficients α₁…α₆ (Karney 2011, eq. 35): ζ = ζ' + Σ α_j sin 2jζ'.
const ALPHA: [f64; 6] = [
    N / 2.0 - 2.0 * N2 / 3.0 + 5.0 * N3 / 16.0 + 41.0 * N4 / 180.0 - 127.0 * N5 / 288.0
        + 7891.0 * N6 / 37800.0,
    13.0 * N2 / 48.0 - 3.0 * N3 / 5.0 + 557.0 * N4 / 1440.0 + 281.0 * N5 / 630.0
        - 1983433.0 * N6 / 1935360.0,
    61.0 * N3 / 240.0 - 103.0 * N4 / 140.0 + 15061.0 * N5 / 26880.0 + 167603.0 * N6 / 181440.0,
    49561.0 * N4 / 161280.0 - 179.0 * N5 / 168.0 + 6601661.0 * N6 / 7257600.0,
    34729.0 * N5 / 80640.0 - 3418889.0 * N6 / 1995840.0,
    212378941.0 * N6 / 319334400.0,
];

/// Inverse series coefficients β₁…β₆ (Karney 2011, eq. 36), negated: ζ' = ζ + Σ (−β_j) sin 2jζ.
const MINUS_BETA: [f64; 6] = [
    -(N / 2.0 - 2.0 * N2 / 3.0 + 37.0 * N3 / 96.0 - N4 / 360.0 - 81.0 * N5 / 512.0
        + 96199.0 * N6 / 604800.0),
    -(N2 / 48.0 + N3 / 15.0 - 437.0 * N4 / 1440.0 + 46.0 * N5 / 105.0 - 1118711.0 * N6 / 3870720.0),
    -(17.0 * N3 / 480.0 - 37.0 * N4 / 840.0 - 209.0 * N5 / 4480.0 + 5569.0 * N6 / 90720.0),
    -(4397.0 * N4 / 161280.0 - 11.0 * N5 / 504.0 - 830251.0 * N6 / 7257600.0),
    -(4583.0 * N5 / 161280.0 - 108847.0 * N6 / 3991680.0),
    -(20648693.0 * N6 / 638668800.0),
];

/// A UTM zone on WGS84.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UtmZone {
    /// Zone number, 1 to 60.
    pub zone: u8,
    /// Northern hemisphere (false northing 0) or southern (false northing 10 000 km).
    pub north: bool,
}

/// A projected point with the projection's local derivatives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridPoint {
    /// Easting (m).
    pub easting: f64,
    /// Northing (m).
    pub northing: f64,
    /// Meridian convergence γ (rad), clockwise from true north to grid north; see the module doc.
    pub convergence: f64,
    /// Point scale factor k (grid length / ellipsoid length, k0 included).
    pub scale: f64,
}

impl GridPoint {
    /// The Jacobian from local (east, north, up) to grid (easting, northing, ellipsoidal height):
    /// `[[k cos γ, −k sin γ, 0], [k sin γ, k cos γ, 0], [0, 0, 1]]`. Rotate a covariance with
    /// `J · C_enu · Jᵀ`.
    pub fn enu_to_grid(&self) -> Mat3 {
        let (s, c) = self.convergence.sin_cos();
        let k = self.scale;
        Mat3::new(k * c, -k * s, 0.0, k * s, k * c, 0.0, 0.0, 0.0, 1.0)
    }

    /// [`GridPoint::enu_to_grid`] for a point at ellipsoidal height `h` (m) above latitude
    /// `lat` (rad): a local east or north step there spans a smaller angle than on the
    /// ellipsoid, so east scales by N/(N+h) and north by M/(M+h) (N, M the prime-vertical and
    /// meridian radii of curvature) before the projection's k·R(γ). At h = 2.6 km that is
    /// 4e-4; this is the Jacobian the point's covariance needs.
    pub fn enu_to_grid_at_height(&self, lat: f64, h: f64) -> Mat3 {
        let (n, m) = radii_of_curvature(lat);
        let (fe, fn_) = (n / (n + h), m / (m + h));
        let mut j = self.enu_to_grid();
        for r in 0..2 {
            j[(r, 0)] *= fe;
            j[(r, 1)] *= fn_;
        }
        j
    }
}

impl UtmZone {
    /// The zone `zone` (1 to 60) of the given hemisphere.
    pub fn new(zone: u8, north: bool) -> crate::Result<UtmZone> {
        if (1..=60).contains(&zone) {
            Ok(UtmZone { zone, north })
        } else {
            Err(crate::Error::Usage(format!(
                "UTM zone {zone} does not exist: zones are numbered 1 to 60"
            )))
        }
    }

    /// The zone of an EPSG code 32601–32660 (north) or 32701–32760 (south).
    pub fn from_epsg(code: u32) -> crate::Result<UtmZone> {
        match code {
            32601..=32660 => Ok(UtmZone {
                zone: (code - 32600) as u8,
                north: true,
            }),
            32701..=32760 => Ok(UtmZone {
                zone: (code - 32700) as u8,
                north: false,
            }),
            _ => Err(crate::Error::Usage(format!(
                "EPSG:{code} is not a WGS 84 / UTM zone (EPSG:32601–32660 or 32701–32760)"
            ))),
        }
    }

    /// The standard 6° zone holding (lat, lon), radians; no Norway/Svalbard exceptions.
    /// Longitude wraps (−180° and 180° are zone 1); `north` is `lat >= 0`.
    pub fn containing(lat: f64, lon: f64) -> UtmZone {
        // Work in radians from −180°: lon = −π gives exactly 0, so zone edges don't suffer a
        // degree conversion's rounding. NaN casts to 0 and ends up in zone 1.
        let t = (lon + PI).rem_euclid(TAU);
        let zone = ((t / (TAU / 60.0)).floor() as i64 + 1).clamp(1, 60) as u8;
        UtmZone {
            zone,
            north: lat >= 0.0,
        }
    }

    /// EPSG code: 326zz (north) or 327zz (south).
    pub fn epsg(&self) -> u32 {
        (if self.north { 32600 } else { 32700 }) + u32::from(self.zone)
    }

    /// Central meridian (6·zone − 183)°, in radians.
    pub fn central_meridian(&self) -> f64 {
        f64::from(self.central_meridian_deg()).to_radians()
    }

    /// Central meridian in whole degrees.
    pub fn central_meridian_deg(&self) -> i32 {
        6 * i32::from(self.zone) - 183
    }

    /// Geodetic latitude and longitude (radians) to grid coordinates, convergence and scale.
    /// Any longitude is accepted (it is taken relative to the central meridian, wrapped); the
    /// accuracy claim holds within ±4° of the central meridian.
    pub fn forward(&self, lat: f64, lon: f64) -> GridPoint {
        let (x, y, gamma, k) = tm_forward(lat, wrap_pi(lon - self.central_meridian()));
        GridPoint {
            easting: FALSE_EASTING + K0 * A_RECT * x,
            northing: self.false_northing() + K0 * A_RECT * y,
            convergence: gamma,
            scale: K0 * k,
        }
    }

    /// Grid coordinates (m) to geodetic latitude and longitude (radians, longitude in (−π, π]).
    pub fn inverse(&self, easting: f64, northing: f64) -> (f64, f64) {
        let x = (easting - FALSE_EASTING) / (K0 * A_RECT);
        let y = (northing - self.false_northing()) / (K0 * A_RECT);
        let (lat, lam) = tm_inverse(x, y);
        (lat, wrap_pi(lam + self.central_meridian()))
    }

    /// [`inverse`](Self::inverse) with the point's grid factors: the [`GridPoint`] that
    /// [`forward`](Self::forward) of the result would give, without running it.
    pub fn inverse_with_factors(&self, easting: f64, northing: f64) -> (f64, f64, GridPoint) {
        let x = (easting - FALSE_EASTING) / (K0 * A_RECT);
        let y = (northing - self.false_northing()) / (K0 * A_RECT);
        let (lat, lam, gamma, k) = tm_inverse_with_factors(x, y);
        (
            lat,
            wrap_pi(lam + self.central_meridian()),
            GridPoint {
                easting,
                northing,
                convergence: gamma,
                scale: K0 * k,
            },
        )
    }

    fn false_northing(&self) -> f64 {
        if self.north {
            0.0
        } else {
            FALSE_NORTHING_SOUTH
        }
    }
}

/// Transverse Mercator on the unit rectifying sphere (k0 = 1, lengths in units of A):
/// (lat, λ − λ0) → (x = η, y = ξ, γ, k). After GeographicLib's `TransverseMercator::Forward`:
/// symmetry folds the point into the first quadrant, and λ beyond 90° goes to the "back side".
fn tm_forward(lat: f64, lam: f64) -> (f64, f64, f64, f64) {
    let e = WGS84_E2.sqrt();
    let mut latsign = if lat.is_sign_negative() { -1.0 } else { 1.0 };
    let lonsign = if lam.is_sign_negative() { -1.0 } else { 1.0 };
    let lat = lat.abs();
    let mut lam = lam.abs();
    let backside = lam > FRAC_PI_2;
    if backside {
        if lat == 0.0 {
            latsign = -1.0;
        }
        lam = PI - lam;
    }
    // Conformal latitude (τ' = tan φ'), then Gauss–Schreiber coordinates ξ', η' and their
    // convergence γ0 and scale k0 relative to the ellipsoid.
    let (xip, etap, gamma0, kp) = if lat < FRAC_PI_2 {
        let (slam, clam) = lam.sin_cos();
        let c = clam.max(0.0); // cos(π/2) may come out negative
        let tau = lat.tan();
        let taup = taupf(tau, e);
        let sphi = lat.sin();
        (
            taup.atan2(c),
            (slam / hypot(taup, c)).asinh(),
            (slam * taup).atan2(clam * hypot(taup, 1.0)),
            (1.0 - WGS84_E2 * sphi * sphi).sqrt() * hypot(tau, 1.0) / hypot(taup, clam),
        )
    } else {
        (FRAC_PI_2, 0.0, lam, pole_scale(e))
    };
    let (sum, dzeta) = krueger(&ALPHA, xip, etap);
    let xi = xip + sum.re;
    let eta = etap + sum.im;
    // dζ/dζ' rotates and scales the Gauss–Schreiber grid into the Gauss–Krüger one.
    let mut gamma = gamma0 - dzeta.im.atan2(dzeta.re);
    let k = kp * (A_RECT / WGS84_A) * hypot(dzeta.re, dzeta.im);
    let y = if backside { PI - xi } else { xi };
    if backside {
        gamma = PI - gamma;
    }
    (eta * lonsign, y * latsign, gamma * latsign * lonsign, k)
}

/// Inverse of [`tm_forward`]'s coordinates: (x = η, y = ξ) → (lat, λ − λ0).
fn tm_inverse(x: f64, y: f64) -> (f64, f64) {
    let (lat, lam, _, _) = tm_inverse_with_factors(x, y);
    (lat, lam)
}

/// [`tm_inverse`] with the convergence γ and the scale k (k0 = 1) at the point, as
/// [`tm_forward`] gives them there: after GeographicLib's `TransverseMercator::Reverse`, where
/// dζ'/dζ from Krüger's series rotates and scales the Gauss–Krüger grid back into the
/// Gauss–Schreiber one, whose own convergence and scale follow from (ξ', η').
fn tm_inverse_with_factors(x: f64, y: f64) -> (f64, f64, f64, f64) {
    let e = WGS84_E2.sqrt();
    let xisign = if y.is_sign_negative() { -1.0 } else { 1.0 };
    let etasign = if x.is_sign_negative() { -1.0 } else { 1.0 };
    let mut xi = y.abs();
    let eta = x.abs();
    let backside = xi > FRAC_PI_2;
    if backside {
        xi = PI - xi;
    }
    let (sum, dzeta) = krueger(&MINUS_BETA, xi, eta);
    let xip = xi + sum.re;
    let etap = eta + sum.im;
    let mut gamma = dzeta.im.atan2(dzeta.re);
    let mut k = (A_RECT / WGS84_A) / hypot(dzeta.re, dzeta.im);
    // Gauss–Schreiber (ξ', η') → conformal latitude and longitude (Krüger p. 17, eq. 25).
    let s = etap.sinh();
    let c = xip.cos().max(0.0);
    let r = hypot(s, c);
    let (lat, mut lam) = if r != 0.0 {
        let sxip = xip.sin();
        let tau = tauf(sxip / r, e);
        gamma += (sxip * etap.tanh()).atan2(c);
        k *= ((1.0 - WGS84_E2) + WGS84_E2 / (1.0 + tau * tau)).sqrt() * hypot(1.0, tau) * r;
        (tau.atan(), s.atan2(c))
    } else {
        k *= pole_scale(e);
        (FRAC_PI_2, 0.0)
    };
    if backside {
        lam = PI - lam;
        gamma = PI - gamma;
    }
    (lat * xisign, lam * etasign, gamma * xisign * etasign, k)
}

/// A complex number, just enough for Clenshaw summation on ζ = ξ + iη.
#[derive(Clone, Copy)]
struct Cx {
    re: f64,
    im: f64,
}

impl Cx {
    fn mul(self, o: Cx) -> Cx {
        Cx {
            re: self.re * o.re - self.im * o.im,
            im: self.re * o.im + self.im * o.re,
        }
    }
    fn sub(self, o: Cx) -> Cx {
        Cx {
            re: self.re - o.re,
            im: self.im - o.im,
        }
    }
    fn add_re(self, r: f64) -> Cx {
        Cx {
            re: self.re + r,
            im: self.im,
        }
    }
}

/// Krüger's sum S = Σ c_j sin 2jζ and the derivative 1 + dS/dζ = 1 + Σ 2j c_j cos 2jζ, for
/// ζ = ξ + iη, by Clenshaw recurrence: b_j = c_j + 2 cos 2ζ · b_{j+1} − b_{j+2},
/// S = sin 2ζ · b_1, dS/dζ = cos 2ζ · d_1 − d_2 (d with coefficients 2j c_j).
fn krueger(c: &[f64; 6], xi: f64, eta: f64) -> (Cx, Cx) {
    let (s0, c0) = (2.0 * xi).sin_cos();
    let (sh0, ch0) = ((2.0 * eta).sinh(), (2.0 * eta).cosh());
    let two_cos = Cx {
        re: 2.0 * c0 * ch0,
        im: -2.0 * s0 * sh0,
    };
    let zero = Cx { re: 0.0, im: 0.0 };
    let (mut b1, mut b2, mut d1, mut d2) = (zero, zero, zero, zero);
    for j in (1..=c.len()).rev() {
        let cj = c[j - 1];
        let b = two_cos.mul(b1).sub(b2).add_re(cj);
        let d = two_cos.mul(d1).sub(d2).add_re(2.0 * j as f64 * cj);
        (b2, b1, d2, d1) = (b1, b, d1, d);
    }
    let sin2 = Cx {
        re: s0 * ch0,
        im: c0 * sh0,
    };
    let cos2 = Cx {
        re: c0 * ch0,
        im: -s0 * sh0,
    };
    (sin2.mul(b1), cos2.mul(d1).sub(d2).add_re(1.0))
}

/// e · atanh(e · x).
fn eatanhe(x: f64, e: f64) -> f64 {
    e * (e * x).atanh()
}

/// tan of the conformal latitude from τ = tan φ (Karney 2011, eqs. 7–9).
fn taupf(tau: f64, e: f64) -> f64 {
    let tau1 = hypot(tau, 1.0);
    let sig = eatanhe(tau / tau1, e).sinh();
    hypot(sig, 1.0) * tau - sig * tau1
}

/// τ = tan φ from τ' = tan of the conformal latitude, by Newton's method (Karney 2011,
/// eqs. 19–21); converges in 2–3 iterations.
fn tauf(taup: f64, e: f64) -> f64 {
    let e2m = 1.0 - e * e;
    let tol = f64::EPSILON.sqrt() / 10.0;
    let taumax = 2.0 / f64::EPSILON.sqrt();
    let mut tau = if taup.abs() > 70.0 {
        taup * eatanhe(1.0, e).exp()
    } else {
        taup / e2m
    };
    // Huge (or NaN) τ: the first guess is already as good as doubles get.
    if tau.is_nan() || tau.abs() >= taumax {
        return tau;
    }
    let stol = tol * taup.abs().max(1.0);
    for _ in 0..5 {
        let taupa = taupf(tau, e);
        let dtau =
            (taup - taupa) * (1.0 + e2m * tau * tau) / (e2m * hypot(tau, 1.0) * hypot(taupa, 1.0));
        tau += dtau;
        if dtau.is_nan() || dtau.abs() < stol {
            break;
        }
    }
    tau
}

/// Scale of the Gauss–Schreiber projection at the pole, √(1 − e²) · exp(e atanh e).
fn pole_scale(e: f64) -> f64 {
    (1.0 - e * e).sqrt() * eatanhe(1.0, e).exp()
}

/// x wrapped into (−π, π].
fn wrap_pi(x: f64) -> f64 {
    let y = x.rem_euclid(TAU);
    if y > PI { y - TAU } else { y }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frames::radii_of_curvature;

    const VECTORS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures/utm_vectors.csv");

    struct Row {
        zone: UtmZone,
        lat: f64,
        lon: f64,
        easting: f64,
        northing: f64,
        convergence: f64,
        scale: f64,
    }

    fn vectors() -> Vec<Row> {
        let text = std::fs::read_to_string(VECTORS).expect("fixtures/utm_vectors.csv");
        let mut lines = text.lines();
        assert_eq!(
            lines.next(),
            Some("zone,hemisphere,lat_deg,lon_deg,easting,northing,convergence_deg,scale")
        );
        let rows: Vec<Row> = lines
            .filter(|l| !l.trim().is_empty())
            .map(|l| {
                let f: Vec<&str> = l.split(',').collect();
                assert_eq!(f.len(), 8, "{l}");
                let num = |i: usize| f[i].parse::<f64>().expect(l);
                Row {
                    zone: UtmZone::new(f[0].parse().expect(l), f[1] == "N").expect(l),
                    lat: num(2).to_radians(),
                    lon: num(3).to_radians(),
                    easting: num(4),
                    northing: num(5),
                    convergence: num(6).to_radians(),
                    scale: num(7),
                }
            })
            .collect();
        assert!(rows.len() > 100);
        rows
    }

    #[test]
    fn forward_matches_proj() {
        let (mut de, mut dg, mut dk) = (0.0f64, 0.0f64, 0.0f64);
        for r in vectors() {
            let g = r.zone.forward(r.lat, r.lon);
            let d = (g.easting - r.easting).hypot(g.northing - r.northing);
            de = de.max(d);
            dg = dg.max((g.convergence - r.convergence).abs());
            dk = dk.max((g.scale - r.scale).abs());
            assert!(d < 1e-3, "{:?} {} {}: {d} m", r.zone, r.lat, r.lon);
            assert!((g.convergence - r.convergence).abs() < 1e-7);
            assert!((g.scale - r.scale).abs() < 1e-9);
        }
        println!(
            "forward vs PROJ: max position {:.3e} mm, convergence {dg:.3e} rad, scale {dk:.3e}",
            de * 1e3
        );
    }

    #[test]
    fn inverse_matches_proj() {
        let (mut dpos, mut dang) = (0.0f64, 0.0f64);
        for r in vectors() {
            let (lat, lon) = r.zone.inverse(r.easting, r.northing);
            let g = r.zone.forward(lat, lon);
            let d = (g.easting - r.easting).hypot(g.northing - r.northing);
            let a = (lat - r.lat)
                .abs()
                .max(wrap_pi(lon - r.lon).abs())
                .to_degrees();
            dpos = dpos.max(d);
            dang = dang.max(a);
            assert!(
                d < 1e-3 && a < 1e-9,
                "{:?} {} {}: {d} m, {a}°",
                r.zone,
                r.lat,
                r.lon
            );
        }
        println!(
            "inverse vs PROJ: max {:.3e} mm through forward, {dang:.3e} deg",
            dpos * 1e3
        );
    }

    #[test]
    fn round_trip() {
        let mut worst = 0.0f64;
        for zone in [1u8, 2, 31, 32, 59, 60] {
            for north in [true, false] {
                let z = UtmZone::new(zone, north).unwrap();
                let lon0 = z.central_meridian();
                for i in 0..=40 {
                    let lat = (-80.0 + 164.0 * f64::from(i) / 40.0f64).to_radians();
                    for j in -8..=8 {
                        let lon = wrap_pi(lon0 + (0.5 * f64::from(j)).to_radians());
                        let g = z.forward(lat, lon);
                        let (lat2, lon2) = z.inverse(g.easting, g.northing);
                        let err = (lat2 - lat).abs().max(wrap_pi(lon2 - lon).abs());
                        worst = worst.max(err);
                        let g2 = z.forward(lat2, lon2);
                        let d = (g2.easting - g.easting).hypot(g2.northing - g.northing);
                        assert!(err < 1e-14 && d < 1e-8, "{zone} {north} {i} {j}");
                    }
                }
            }
        }
        println!("round trip: max {worst:.3e} rad");
    }

    #[test]
    fn convergence_and_scale_match_finite_differences() {
        // Central differences of ±1 m east and north on the ellipsoid, per the module doc's
        // (E, N) = k · R(γ) · (e, n).
        for (zone, north, lat_deg, dlon_deg) in [
            (32, true, 45.0, 3.0),
            (32, true, 60.0, -2.5),
            (32, true, 83.9, 3.9),
            (32, true, 0.5, -4.0),
            (56, false, -33.9, 1.2),
            (56, false, -79.9, -3.7),
            (1, false, -10.0, -3.0),
        ] {
            let z = UtmZone::new(zone, north).unwrap();
            let lat = f64::to_radians(lat_deg);
            let lon = z.central_meridian() + f64::to_radians(dlon_deg);
            let (n_pv, m) = radii_of_curvature(lat);
            let dlon = 1.0 / (n_pv * lat.cos());
            let dlat = 1.0 / m;
            let diff = |a: GridPoint, b: GridPoint| {
                (
                    (a.easting - b.easting) / 2.0,
                    (a.northing - b.northing) / 2.0,
                )
            };
            let (ee, ne) = diff(z.forward(lat, lon + dlon), z.forward(lat, lon - dlon));
            let (en, nn) = diff(z.forward(lat + dlat, lon), z.forward(lat - dlat, lon));
            let g = z.forward(lat, lon);
            // East → k (cos γ, sin γ); north → k (−sin γ, cos γ).
            let gamma_e = ne.atan2(ee);
            let gamma_n = (-en).atan2(nn);
            assert!((gamma_e - g.convergence).abs() < 1e-7, "{gamma_e} {g:?}");
            assert!((gamma_n - g.convergence).abs() < 1e-7, "{gamma_n} {g:?}");
            assert!((ee.hypot(ne) - g.scale).abs() < 1e-7, "{g:?}");
            assert!((en.hypot(nn) - g.scale).abs() < 1e-7, "{g:?}");
            let j = g.enu_to_grid();
            for (col, (de, dn)) in [(0, (ee, ne)), (1, (en, nn))] {
                assert!((j[(0, col)] - de).abs() < 1e-7 && (j[(1, col)] - dn).abs() < 1e-7);
            }
            assert_eq!(j[(2, 2)], 1.0);
        }
    }

    #[test]
    fn convergence_sign() {
        let z = UtmZone::new(32, true).unwrap();
        let east = z.forward(45f64.to_radians(), 12f64.to_radians());
        let west = z.forward(45f64.to_radians(), 6f64.to_radians());
        assert!(east.convergence > 0.0 && west.convergence < 0.0);
        let s = UtmZone::new(32, false).unwrap();
        assert!(
            s.forward(-45f64.to_radians(), 12f64.to_radians())
                .convergence
                < 0.0
        );
        let cm = z.forward(45f64.to_radians(), 9f64.to_radians());
        assert_eq!(cm.convergence, 0.0);
        assert!((cm.scale - K0).abs() < 1e-15 && (cm.easting - FALSE_EASTING).abs() < 1e-9);
    }

    #[test]
    fn origin_and_poles() {
        let z = UtmZone::new(31, true).unwrap();
        let g = z.forward(0.0, 3f64.to_radians());
        assert!((g.easting - 500_000.0).abs() < 1e-9 && g.northing.abs() < 1e-9);
        let p = z.forward(FRAC_PI_2, 0.5);
        assert!(p.easting.is_finite() && p.northing.is_finite());
        // The quarter meridian times k0.
        assert!((p.northing - K0 * 10_001_965.729_313).abs() < 1e-3, "{p:?}");
        let (lat, _) = z.inverse(p.easting, p.northing);
        assert!((lat - FRAC_PI_2).abs() < 1e-12);
        let s = UtmZone::new(31, false).unwrap();
        let (lat, lon) = s.inverse(500_000.0, 10_000_000.0);
        assert!(lat.abs() < 1e-15 && (lon - 3f64.to_radians()).abs() < 1e-15);
    }

    #[test]
    fn containing_zones() {
        let d = f64::to_radians;
        let c = |lat: f64, lon: f64| UtmZone::containing(d(lat), d(lon));
        assert_eq!(
            c(48.0, 9.0),
            UtmZone {
                zone: 32,
                north: true
            }
        );
        assert_eq!(
            c(-33.9, 151.2),
            UtmZone {
                zone: 56,
                north: false
            }
        );
        assert_eq!(c(0.0, -180.0).zone, 1);
        assert_eq!(c(0.0, 180.0).zone, 1);
        assert_eq!(c(0.0, 179.99).zone, 60);
        assert_eq!(c(0.0, -179.99).zone, 1);
        assert_eq!(c(0.0, 0.0).zone, 31);
        assert_eq!(c(0.0, -0.01).zone, 30);
        assert_eq!(c(0.0, 369.0).zone, 32);
        assert_eq!(c(0.0, -351.0).zone, 32);
        assert_eq!(c(60.0, 5.0).zone, 31, "no Norway exception");
        assert_eq!(c(78.0, 15.0).zone, 33, "no Svalbard exception");
        assert!(c(0.0, 3.0).north && c(-0.0, 3.0).north && !c(-1e-9, 3.0).north);
        let nan = UtmZone::containing(f64::NAN, f64::NAN);
        assert!((1..=60).contains(&nan.zone));
    }

    #[test]
    fn zone_numbers_and_codes() {
        assert!(UtmZone::new(0, true).is_err());
        assert!(UtmZone::new(61, false).is_err());
        let z = UtmZone::new(32, true).unwrap();
        assert_eq!(z.epsg(), 32632);
        assert_eq!(UtmZone::new(56, false).unwrap().epsg(), 32756);
        assert_eq!(z.central_meridian_deg(), 9);
        assert_eq!(UtmZone::new(1, true).unwrap().central_meridian_deg(), -177);
        assert!((z.central_meridian() - 9f64.to_radians()).abs() < 1e-16);
        for code in [32601, 32660, 32701, 32760, 32632] {
            assert_eq!(UtmZone::from_epsg(code).unwrap().epsg(), code);
        }
        for code in [32600, 32661, 32700, 32761, 4326] {
            assert!(UtmZone::from_epsg(code).is_err());
        }
    }

    /// The inverse's convergence and scale are the forward's at the point it returns, over
    /// the zone (±4° about the central meridian), ±80° latitude, both hemispheres.
    #[test]
    fn inverse_factors_equal_the_forward_ones() {
        let mut worst = (0.0f64, 0.0f64);
        for zone in [
            UtmZone::new(32, true).unwrap(),
            UtmZone::new(56, false).unwrap(),
        ] {
            for i in 0..=40 {
                for j in 0..=16 {
                    let lat = (-80.0 + 4.0 * i as f64).to_radians();
                    let lon = zone.central_meridian() + (-4.0 + 0.5 * j as f64).to_radians();
                    let g = zone.forward(lat, lon);
                    let (la, lo, f) = zone.inverse_with_factors(g.easting, g.northing);
                    assert!((la - lat).abs() < 1e-12 && (wrap_pi(lo - lon)).abs() < 1e-12);
                    worst.0 = worst.0.max((f.convergence - g.convergence).abs());
                    worst.1 = worst.1.max((f.scale / g.scale - 1.0).abs());
                    assert_eq!((f.easting, f.northing), (g.easting, g.northing));
                }
            }
        }
        assert!(worst.0 < 1e-12 && worst.1 < 1e-12, "{worst:?}");
    }
}
