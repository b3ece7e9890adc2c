//! f32 arithmetic the CPU twins share with their WGSL kernels (shaders/common/trig.wgsl,
//! prepended to shaders/georeference.wgsl and shaders/accumulate.wgsl): the polynomial sine
//! and cosine (the device's `sin` is only
//! 2⁻¹¹ accurate), sin δ with cos δ − 1 without cancellation, and 3-vector and row-major 3×3
//! helpers. Each is the shader function of the same name, written in Rust with the same
//! operations in the same order, so the twins reproduce the kernels' rounding.

// The shaders' literals verbatim.
#![allow(clippy::excessive_precision)]

/// π/2 split for Cody–Waite reduction: the high part has 8 significant bits, so q·PIO2_HI is
/// exact for |q| < 2¹⁶.
const PIO2_HI: f32 = 1.570_312_5;
const PIO2_LO: f32 = 4.838_267_9e-4;
const TWO_OVER_PI: f32 = std::f32::consts::FRAC_2_PI;

/// (sin x, cos x) in f32: reduction to |r| ≤ π/4, Taylor polynomials to r⁹ and r¹⁰ (truncation
/// below 2e-9, under f32's rounding), then the quadrant. Same as `sincos` in the shader.
#[inline(always)]
pub(crate) fn sincos(x: f32) -> (f32, f32) {
    let q = (x * TWO_OVER_PI).round_ties_even();
    let r = (x - q * PIO2_HI) - q * PIO2_LO;
    let r2 = r * r;
    let s = r + r
        * r2
        * (-1.666_666_7e-1 + r2 * (8.333_333_3e-3 + r2 * (-1.984_127e-4 + r2 * 2.755_731_9e-6)));
    let c = 1.0
        + r2 * (-0.5
            + r2 * (4.166_666_8e-2
                + r2 * (-1.388_888_9e-3 + r2 * (2.480_158_7e-5 + r2 * -2.755_731_9e-7))));
    match (q as i32) & 3 {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

/// (sin δ, cos δ − 1) without cancellation: cos δ − 1 = −2 sin²(δ/2).
#[inline(always)]
pub(crate) fn sin_cosm1(d: f32) -> (f32, f32) {
    let (sh, ch) = sincos(0.5 * d);
    (2.0 * sh * ch, -2.0 * sh * sh)
}

pub(crate) type V3 = [f32; 3];

#[inline(always)]
pub(crate) fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
#[inline(always)]
pub(crate) fn scale(a: V3, k: f32) -> V3 {
    [a[0] * k, a[1] * k, a[2] * k]
}
#[inline(always)]
pub(crate) fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
/// Row-major 3×3 times a vector.
#[inline(always)]
pub(crate) fn mul(m: &[f32], v: V3) -> V3 {
    [
        m[0] * v[0] + m[1] * v[1] + m[2] * v[2],
        m[3] * v[0] + m[4] * v[1] + m[5] * v[2],
        m[6] * v[0] + m[7] * v[1] + m[8] * v[2],
    ]
}
#[inline(always)]
pub(crate) fn dot(a: V3, b: V3) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
/// Transposed row-major 3×3 times a vector.
#[inline(always)]
pub(crate) fn mul_t(m: &[f32], v: V3) -> V3 {
    [
        m[0] * v[0] + m[3] * v[1] + m[6] * v[2],
        m[1] * v[0] + m[4] * v[1] + m[7] * v[2],
        m[2] * v[0] + m[5] * v[1] + m[8] * v[2],
    ]
}
