//! The CPU twin of `shaders/georeference.wgsl`, and the host side both share: packing a chunk of
//! pulses into f32 buffers relative to an f64 origin, and adding the origin back.
//!
//! Keep in sync with shaders/georeference.wgsl: the structs below mirror the shader's structs
//! field by field (`#[repr(C)]`, all 4-byte fields, so no padding on either side), and
//! [`georeference`] is written in the shader's shape — same loop order, same constants, same
//! f32 operations — so the two can be read side by side and a difference is a bug.
//!
//! Precision (ARCHITECTURE.md "GPU precision"): everything absolute stays f64 on the host. Per
//! chunk the host picks an origin — the trajectory epoch at or before the chunk's first valid
//! pulse: its time, its ECEF position and its five angles — and uploads the epochs covering the
//! chunk relative to it (time, position, angle offsets, all small), plus the sines and cosines of
//! the reference angles and the rotation chain at the reference attitude, computed in f64. The
//! kernel then only sees small numbers:
//!
//! - the rotation into ECEF is C_ref · D₅ ⋯ D₁ with C_ref = R_LGF^ECEF(φ₀, λ₀)·R_IBF^LGF(η₀, χ₀,
//!   α₀) and Dₖ the rotations by the angle offsets about the reference chain's carried axes
//!   (R(e, δ)·A = A·R(Aᵀe, δ)); each Dₖ is near the identity, so the vector is kept as a base
//!   plus a small correction and only the final product with C_ref rounds at full size. A
//!   heading of 6.28 rad never enters f32;
//! - sines and cosines come from a polynomial with Cody–Waite range reduction, not the device's
//!   `sin`/`cos` (Vulkan allows them an absolute error of 2⁻¹¹, 1 m at 2 km);
//! - no division (Vulkan allows 2.5 ulp): 1/Δt is uploaded per epoch;
//! - results are f32 offsets from the origin that the host adds back in f64.
//!
//! Pulses outside the trajectory are decided on the host in f64 with the interpolator's own
//! test, so the flag is exactly the CPU reference's; the kernel only carries it through.

// Written in the shader's shape: index loops as in WGSL, and the shader's literals verbatim.
#![allow(clippy::needless_range_loop, clippy::excessive_precision)]

use std::f64::consts::{FRAC_PI_2, TAU};

use bytemuck::{Pod, Zeroable};
use rayon::prelude::*;

use super::cpu::{GeorefPoint, SigmaModel};
use crate::frames::{Mat3, Vec3, geodetic_to_ecef, rot_x_t, rot_y, rot_y_t, rot_z, rot_z_t};
use crate::observations::Pulse;
use crate::sensor::SensorModel;
use crate::trajectory::Trajectory;
use crate::uncertainty::ParameterCovariance;

/// Threads per workgroup. Keep in sync with `@workgroup_size` in shaders/georeference.wgsl.
pub const WORKGROUP_SIZE: u32 = 64;

/// The longest time span (s) one chunk may cover: pulse times are f32 offsets from the chunk's
/// epoch, and at 8 s their rounding (0.5 µs) moves a point by under 0.05 mm at 70 m/s.
pub const MAX_SPAN_S: f64 = 8.0;

/// `Params::flags`: propagate the covariance.
pub const FLAG_COVARIANCE: u32 = 1;
/// `Params::flags`: parameter covariance as nine variances (`param_cov[0..9]`).
pub const FLAG_PARAMS_DIAGONAL: u32 = 2;
/// `Params::flags`: parameter covariance as a full 9×9 matrix (row-major).
pub const FLAG_PARAMS_FULL: u32 = 4;

/// Per-chunk constants. Keep in sync with `struct Params` in shaders/georeference.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct Params {
    pub n_pulses: u32,
    pub n_nodes: u32,
    pub n_sigmas: u32,
    pub flags: u32,
    /// k, Δr (m), ΔΘ (rad), Δs.
    pub angle_factor: f32,
    pub range_offset: f32,
    pub scan_offset: f32,
    pub scan_scale: f32,
    /// X_ref^SBF (m).
    pub lever: [f32; 3],
    /// R_SBF^IBF − I, row-major: small, so S·x = x + (S − I)·x keeps x's precision.
    pub s_minus_i: [f32; 9],
    /// R_SBF^IBF, row-major (for the Jacobian).
    pub s: [f32; 9],
    /// R_Z^T(E_Z)·e_y: the E_Y axis in the IMU frame.
    pub ey_boresight: [f32; 3],
    /// C_ref = R_LGF^ECEF(φ₀, λ₀)·R_IBF^LGF(η₀, χ₀, α₀), row-major.
    pub c_ref: [f32; 9],
    /// Axes of D₂ (pitch), D₃ (heading), D₄ (latitude), D₅ (longitude), three each.
    pub axes: [f32; 12],
    /// sin and cos of the reference [lat, lon, roll, pitch, heading].
    pub ref_sin: [f32; 5],
    pub ref_cos: [f32; 5],
    /// Trajectory σ when there is no accuracy table: N, E, D (m), roll, pitch, heading (rad).
    pub default_sigma: [f32; 6],
    /// σ of the recorded scan angle (rad); σ_r = range_m + range_scale·r_obs.
    pub sigma_scan: f32,
    pub sigma_range_m: f32,
    pub sigma_range_scale: f32,
    /// Parameter covariance: variances in [0..9] or the full 9×9 matrix, per `flags`.
    pub param_cov: [f32; 81],
}

/// A trajectory epoch relative to the chunk origin. Keep in sync with `struct Node` in
/// shaders/georeference.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, Default)]
pub struct Node {
    /// Time since the origin epoch (s) and 1/(t_next − t) (1/s; 0 for the last).
    pub t: f32,
    pub inv_dt: f32,
    /// ECEF position minus the origin (m).
    pub px: f32,
    pub py: f32,
    pub pz: f32,
    /// Angle offsets from the reference angles (rad), unwrapped the short way.
    pub lat: f32,
    pub lon: f32,
    pub roll: f32,
    pub pitch: f32,
    pub heading: f32,
}

/// A trajectory accuracy epoch relative to the chunk origin. Keep in sync with
/// `struct SigmaNode` in shaders/georeference.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, Default)]
pub struct SigmaNode {
    pub t: f32,
    pub inv_dt: f32,
    /// 1σ N, E, D (m), roll, pitch, heading (rad).
    pub s: [f32; 6],
}

/// One pulse. Keep in sync with `struct GpuPulse` in shaders/georeference.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, Default)]
pub struct GpuPulse {
    /// Time since the origin epoch (s), r_obs (m), Θ_obs (rad).
    pub t: f32,
    pub range: f32,
    pub scan: f32,
    /// 1 inside the trajectory's span, 0 outside (decided in f64 on the host).
    pub valid: u32,
}

/// One point: ECEF offset from the chunk origin (m). Keep in sync with `struct GpuPoint` in
/// shaders/georeference.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, Default)]
pub struct GpuPoint {
    pub x: f32,
    pub y: f32,
    pub z: f32,
    pub valid: u32,
}

/// ECEF covariance (m²): xx, xy, xz, yy, yz, zz. Keep in sync with `struct GpuCov` in
/// shaders/georeference.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, Default)]
pub struct GpuCov {
    pub c: [f32; 6],
}

// ---- the kernel, in the shader's shape ----------------------------------------------------

use crate::gpu::twin_math::{V3, add, cross, mul, scale, sin_cosm1, sincos};

#[inline(always)]
fn column(m: &[f32; 9], j: usize) -> V3 {
    [m[j], m[3 + j], m[6 + j]]
}

/// The change of `base + corr` under a rotation by δ about the unit axis `a` (Rodrigues):
/// sin δ (a × y) + (1 − cos δ) a × (a × y). Small when δ is.
#[inline(always)]
fn rotate_delta(a: V3, d: f32, base: V3, corr: V3) -> V3 {
    let y = add(base, corr);
    let (s, cm1) = sin_cosm1(d);
    let ay = cross(a, y);
    add(scale(ay, s), scale(cross(a, ay), -cm1))
}

/// c += var · a aᵀ (upper triangle xx, xy, xz, yy, yz, zz).
#[inline(always)]
fn add_outer(c: &mut [f32; 6], a: V3, var: f32) {
    c[0] += var * a[0] * a[0];
    c[1] += var * a[0] * a[1];
    c[2] += var * a[0] * a[2];
    c[3] += var * a[1] * a[1];
    c[4] += var * a[1] * a[2];
    c[5] += var * a[2] * a[2];
}

/// Index j of the node interval holding t (nodes[j].t ≤ t, clamped to [0, n − 2]).
#[inline(always)]
fn find_node(nodes: &[Node], n: u32, t: f32) -> u32 {
    let (mut lo, mut hi) = (0u32, n - 1);
    while hi - lo > 1 {
        let mid = (lo + hi) / 2;
        if nodes[mid as usize].t <= t {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}

/// Trajectory σ at t: linear between accuracy epochs, the nearest epoch's beyond its ends.
#[inline(always)]
fn trajectory_sigma(p: &Params, sigmas: &[SigmaNode], t: f32) -> [f32; 6] {
    let n = p.n_sigmas;
    if n == 0 {
        return p.default_sigma;
    }
    if n == 1 || t <= sigmas[0].t {
        return sigmas[0].s;
    }
    if t >= sigmas[(n - 1) as usize].t {
        return sigmas[(n - 1) as usize].s;
    }
    let (mut lo, mut hi) = (0u32, n - 1);
    while hi - lo > 1 {
        let mid = (lo + hi) / 2;
        if sigmas[mid as usize].t <= t {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let (a, b) = (&sigmas[lo as usize], &sigmas[lo as usize + 1]);
    let u = (t - a.t) * a.inv_dt;
    let mut s = [0.0f32; 6];
    for k in 0..6 {
        s[k] = a.s[k] + u * (b.s[k] - a.s[k]);
    }
    s
}

/// One invocation of the kernel: pulse `i`. Same as `main` in the shader.
#[inline(always)]
fn georeference_one(
    p: &Params,
    nodes: &[Node],
    sigmas: &[SigmaNode],
    pulses: &[GpuPulse],
    points: &mut [GpuPoint],
    covs: &mut [GpuCov],
    i: u32,
) {
    if i >= p.n_pulses {
        return;
    }
    let pulse = pulses[i as usize];
    if pulse.valid == 0 {
        points[i as usize] = GpuPoint::default();
        if (p.flags & FLAG_COVARIANCE) != 0 {
            covs[i as usize] = GpuCov::default();
        }
        return;
    }
    // Trajectory interpolation (MODEL.md §4), relative to the chunk origin.
    let j = find_node(nodes, p.n_nodes, pulse.t);
    let (a, b) = (&nodes[j as usize], &nodes[j as usize + 1]);
    let u = (pulse.t - a.t) * a.inv_dt;
    let pos = [
        a.px + u * (b.px - a.px),
        a.py + u * (b.py - a.py),
        a.pz + u * (b.pz - a.pz),
    ];
    let d_lat = a.lat + u * (b.lat - a.lat);
    let d_lon = a.lon + u * (b.lon - a.lon);
    let d_roll = a.roll + u * (b.roll - a.roll);
    let d_pitch = a.pitch + u * (b.pitch - a.pitch);
    let d_head = a.heading + u * (b.heading - a.heading);

    // The sensor model (MODEL.md §3): θ = k·((1 + Δs)·Θ + ΔΘ), r = r_obs + Δr.
    let theta = p.angle_factor * (pulse.scan + (p.scan_scale * pulse.scan + p.scan_offset));
    let r = pulse.range + p.range_offset;
    let (st, ct) = sincos(theta);
    let x = [-p.lever[0], -(r * st) - p.lever[1], r * ct - p.lever[2]];

    // S·x, then D₁ (roll) … D₅ (longitude), as base + small correction.
    let base = x;
    let mut corr = mul(&p.s_minus_i, x);
    corr = add(corr, rotate_delta([1.0, 0.0, 0.0], d_roll, base, corr));
    corr = add(
        corr,
        rotate_delta([p.axes[0], p.axes[1], p.axes[2]], d_pitch, base, corr),
    );
    corr = add(
        corr,
        rotate_delta([p.axes[3], p.axes[4], p.axes[5]], d_head, base, corr),
    );
    corr = add(
        corr,
        rotate_delta([p.axes[6], p.axes[7], p.axes[8]], -d_lat, base, corr),
    );
    corr = add(
        corr,
        rotate_delta([p.axes[9], p.axes[10], p.axes[11]], d_lon, base, corr),
    );
    let off = add(mul(&p.c_ref, base), add(mul(&p.c_ref, corr), pos));
    points[i as usize] = GpuPoint {
        x: off[0],
        y: off[1],
        z: off[2],
        valid: 1,
    };
    if (p.flags & FLAG_COVARIANCE) == 0 {
        return;
    }

    // Covariance propagation (MODEL.md §6), the Jacobian of uncertainty/jacobian.rs.
    let d = [d_lat, d_lon, d_roll, d_pitch, d_head];
    let mut sn = [0.0f32; 5];
    let mut cs = [0.0f32; 5];
    for k in 0..5 {
        let (s, cm1) = sin_cosm1(d[k]);
        sn[k] = p.ref_sin[k] + (p.ref_sin[k] * cm1 + p.ref_cos[k] * s);
        cs[k] = p.ref_cos[k] + (p.ref_cos[k] * cm1 - p.ref_sin[k] * s);
    }
    let (sr, sp, sh) = (sn[2], sn[3], sn[4]);
    let (cr, cp, ch) = (cs[2], cs[3], cs[4]);
    let bm = [
        cp * ch,
        sr * sp * ch - cr * sh,
        cr * sp * ch + sr * sh,
        cp * sh,
        sr * sp * sh + cr * ch,
        cr * sp * sh - sr * ch,
        -sp,
        sr * cp,
        cr * cp,
    ];
    let mut bs = [0.0f32; 9];
    for row in 0..3 {
        for col in 0..3 {
            bs[row * 3 + col] = bm[row * 3] * p.s[col]
                + bm[row * 3 + 1] * p.s[3 + col]
                + bm[row * 3 + 2] * p.s[6 + col];
        }
    }
    let uvec = mul(&bs, x);
    let d_theta = mul(&bs, [0.0, -(r * ct), -(r * st)]);
    let d_range = mul(&bs, [0.0, -st, ct]);
    let ez = [0.0f32, 0.0, 1.0];
    let sig = trajectory_sigma(p, sigmas, pulse.t);
    let sigma_r = p.sigma_range_m + p.sigma_range_scale * pulse.range;
    let mut c = [0.0f32; 6];
    c[0] = sig[0] * sig[0];
    c[3] = sig[1] * sig[1];
    c[5] = sig[2] * sig[2];
    add_outer(&mut c, cross(column(&bm, 0), uvec), sig[3] * sig[3]);
    add_outer(&mut c, cross([-sh, ch, 0.0], uvec), sig[4] * sig[4]);
    add_outer(&mut c, cross(ez, uvec), sig[5] * sig[5]);
    add_outer(
        &mut c,
        scale(d_theta, p.angle_factor * (1.0 + p.scan_scale)),
        p.sigma_scan * p.sigma_scan,
    );
    add_outer(&mut c, d_range, sigma_r * sigma_r);
    if (p.flags & (FLAG_PARAMS_DIAGONAL | FLAG_PARAMS_FULL)) != 0 {
        let jp = [
            d_range,
            scale(d_theta, p.angle_factor),
            scale(d_theta, p.angle_factor * pulse.scan),
            cross(column(&bs, 0), uvec),
            cross(mul(&bm, p.ey_boresight), uvec),
            cross(column(&bm, 2), uvec),
            scale(column(&bs, 0), -1.0),
            scale(column(&bs, 1), -1.0),
            scale(column(&bs, 2), -1.0),
        ];
        if (p.flags & FLAG_PARAMS_FULL) != 0 {
            for a in 0..9 {
                let mut w = [0.0f32; 3];
                for bj in 0..9 {
                    w = add(w, scale(jp[bj], p.param_cov[a * 9 + bj]));
                }
                c[0] += jp[a][0] * w[0];
                c[1] += jp[a][0] * w[1];
                c[2] += jp[a][0] * w[2];
                c[3] += jp[a][1] * w[1];
                c[4] += jp[a][1] * w[2];
                c[5] += jp[a][2] * w[2];
            }
        } else {
            for a in 0..9 {
                add_outer(&mut c, jp[a], p.param_cov[a]);
            }
        }
    }
    // Into ECEF: C = R_L C_NED R_Lᵀ with R_L = R_LGF^ECEF at the pulse's latitude, longitude.
    let (s_lat, c_lat, s_lon, c_lon) = (sn[0], cs[0], sn[1], cs[1]);
    let rl = [
        -s_lat * c_lon,
        -s_lon,
        -c_lat * c_lon,
        -s_lat * s_lon,
        c_lon,
        -c_lat * s_lon,
        c_lat,
        0.0,
        -s_lat,
    ];
    let full = [c[0], c[1], c[2], c[1], c[3], c[4], c[2], c[4], c[5]];
    // T = R_L · C, then E = T · R_Lᵀ (upper triangle).
    let mut t = [0.0f32; 9];
    for row in 0..3 {
        for col in 0..3 {
            t[row * 3 + col] = rl[row * 3] * full[col]
                + rl[row * 3 + 1] * full[3 + col]
                + rl[row * 3 + 2] * full[6 + col];
        }
    }
    let e = |row: usize, col: usize| {
        t[row * 3] * rl[col * 3]
            + t[row * 3 + 1] * rl[col * 3 + 1]
            + t[row * 3 + 2] * rl[col * 3 + 2]
    };
    covs[i as usize] = GpuCov {
        c: [e(0, 0), e(0, 1), e(0, 2), e(1, 1), e(1, 2), e(2, 2)],
    };
}

/// The kernel on the CPU, one invocation after another in global-id order: the twin of `main`
/// in shaders/georeference.wgsl over a whole dispatch. `covs` may be empty without
/// `FLAG_COVARIANCE`.
pub fn georeference(
    params: &Params,
    nodes: &[Node],
    sigmas: &[SigmaNode],
    pulses: &[GpuPulse],
    points: &mut [GpuPoint],
    covs: &mut [GpuCov],
) {
    let groups = params.n_pulses.div_ceil(WORKGROUP_SIZE);
    for g in 0..groups {
        for l in 0..WORKGROUP_SIZE {
            georeference_one(
                params,
                nodes,
                sigmas,
                pulses,
                points,
                covs,
                g * WORKGROUP_SIZE + l,
            );
        }
    }
}

// ---- the host side shared by the twin and the GPU driver ----------------------------------

/// One chunk packed for the kernel, with the f64 origin its outputs are relative to.
#[derive(Debug, Clone, Default)]
pub struct Packed {
    pub params: Option<Params>,
    pub nodes: Vec<Node>,
    pub sigmas: Vec<SigmaNode>,
    pub pulses: Vec<GpuPulse>,
    pub origin: [f64; 3],
    /// Any pulse inside the trajectory (else there is nothing to dispatch).
    pub any_valid: bool,
}

/// The per-strip f64 tables the chunks are cut from, built once like the interpolator's.
#[derive(Debug, Clone)]
pub struct Host {
    model: SensorModel,
    sigma: Option<SigmaModel>,
    time: Vec<f64>,
    ecef: Vec<[f64; 3]>,
    angle: Vec<[f64; 5]>,
    /// Span tested exactly as the interpolator does; NaN with under two epochs.
    start: f64,
    end: f64,
    acc_time: Vec<f64>,
    acc_value: Vec<[f64; 6]>,
    /// The constant part of [`Params`].
    base: Params,
}

impl Host {
    pub fn new(model: &SensorModel, sigma: Option<&SigmaModel>, t: &Trajectory) -> Host {
        let n = t.common_len();
        let (time, ecef, angle) = if n >= 2 {
            (
                t.time[..n].to_vec(),
                (0..n)
                    .map(|i| geodetic_to_ecef(t.lat[i], t.lon[i], t.height[i]).into())
                    .collect(),
                (0..n)
                    .map(|i| [t.lat[i], t.lon[i], t.roll[i], t.pitch[i], t.heading[i]])
                    .collect(),
            )
        } else {
            (Vec::new(), Vec::new(), Vec::new())
        };
        let (start, end) = if n >= 2 {
            (t.time[0], t.time[n - 1])
        } else {
            (f64::NAN, f64::NAN)
        };
        let (acc_time, acc_value) = match &t.accuracy {
            Some(acc) => {
                let m = acc
                    .time
                    .len()
                    .min(acc.position.len())
                    .min(acc.attitude.len());
                (
                    acc.time[..m].to_vec(),
                    (0..m)
                        .map(|i| {
                            let ([a, b, c], [d, e, f]) = (acc.position[i], acc.attitude[i]);
                            [a, b, c, d, e, f]
                        })
                        .collect(),
                )
            }
            None => (Vec::new(), Vec::new()),
        };
        Host {
            model: *model,
            sigma: sigma.cloned(),
            time,
            ecef,
            angle,
            start,
            end,
            acc_time,
            acc_value,
            base: base_params(model, sigma),
        }
    }

    /// Whether the kernel propagates covariances.
    pub fn with_covariance(&self) -> bool {
        self.sigma.is_some()
    }

    /// The interpolator's test: inside [start, end] (false for NaN).
    #[inline]
    fn inside(&self, t: f64) -> bool {
        t >= self.start && t <= self.end
    }

    /// Splits `pulses` into consecutive ranges of at most `max_len` pulses whose valid pulses
    /// span at most [`MAX_SPAN_S`].
    pub fn segments(&self, pulses: &[Pulse], max_len: usize) -> Vec<std::ops::Range<usize>> {
        let max_len = max_len.max(1);
        let mut out = Vec::new();
        let (mut first, mut lo, mut hi) = (0usize, f64::INFINITY, f64::NEG_INFINITY);
        for (i, p) in pulses.iter().enumerate() {
            let inside = self.inside(p.time);
            let (nlo, nhi) = if inside {
                (lo.min(p.time), hi.max(p.time))
            } else {
                (lo, hi)
            };
            if i - first == max_len || (inside && nhi - nlo > MAX_SPAN_S) {
                out.push(first..i);
                first = i;
                (lo, hi) = if inside {
                    (p.time, p.time)
                } else {
                    (f64::INFINITY, f64::NEG_INFINITY)
                };
            } else {
                (lo, hi) = (nlo, nhi);
            }
        }
        if first < pulses.len() {
            out.push(first..pulses.len());
        }
        out
    }

    /// Packs one segment (from [`Host::segments`]) for the kernel, reusing `out`'s buffers.
    pub fn pack(&self, pulses: &[Pulse], out: &mut Packed) {
        out.nodes.clear();
        out.sigmas.clear();
        out.pulses.clear();
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for p in pulses {
            if self.inside(p.time) {
                lo = lo.min(p.time);
                hi = hi.max(p.time);
            }
        }
        out.any_valid = lo <= hi;
        if !out.any_valid {
            out.params = None;
            out.pulses
                .extend(pulses.iter().map(|_| GpuPulse::default()));
            return;
        }
        let n = self.time.len();
        let i0 = self
            .time
            .partition_point(|&x| x <= lo)
            .saturating_sub(1)
            .min(n - 2);
        let i1 = self.time.partition_point(|&x| x < hi).clamp(i0 + 1, n - 1);
        let t0 = self.time[i0];
        let origin = self.ecef[i0];
        let reference = self.angle[i0];
        let mut rel = [0.0f64; 5];
        for i in i0..=i1 {
            if i > i0 {
                for (k, r) in rel.iter_mut().enumerate() {
                    *r += short_way(self.angle[i][k] - self.angle[i - 1][k]);
                }
            }
            let inv_dt = if i < i1 {
                1.0 / (self.time[i + 1] - self.time[i])
            } else {
                0.0
            };
            out.nodes.push(Node {
                t: (self.time[i] - t0) as f32,
                inv_dt: inv_dt as f32,
                px: (self.ecef[i][0] - origin[0]) as f32,
                py: (self.ecef[i][1] - origin[1]) as f32,
                pz: (self.ecef[i][2] - origin[2]) as f32,
                lat: rel[0] as f32,
                lon: rel[1] as f32,
                roll: rel[2] as f32,
                pitch: rel[3] as f32,
                heading: rel[4] as f32,
            });
        }
        if self.sigma.is_some() && !self.acc_time.is_empty() {
            let m = self.acc_time.len();
            let k0 = self
                .acc_time
                .partition_point(|&x| x <= lo)
                .saturating_sub(1);
            let k1 = self.acc_time.partition_point(|&x| x < hi).clamp(k0, m - 1);
            for k in k0..=k1 {
                let inv_dt = if k < k1 {
                    1.0 / (self.acc_time[k + 1] - self.acc_time[k])
                } else {
                    0.0
                };
                out.sigmas.push(SigmaNode {
                    t: (self.acc_time[k] - t0) as f32,
                    inv_dt: inv_dt as f32,
                    s: self.acc_value[k].map(|v| v as f32),
                });
            }
        }
        out.pulses.par_extend(pulses.par_iter().map(|p| GpuPulse {
            t: (p.time - t0) as f32,
            range: p.range as f32,
            scan: p.scan_angle_deg.to_radians() as f32,
            valid: u32::from(self.inside(p.time)),
        }));
        let mut params = self.base;
        params.n_pulses = pulses.len() as u32;
        params.n_nodes = out.nodes.len() as u32;
        params.n_sigmas = out.sigmas.len() as u32;
        reference_frame(&reference, &mut params);
        out.params = Some(params);
        out.origin = origin;
    }

    /// Adds the origin back in f64 and fills `out` (one per pulse); returns the count outside
    /// the trajectory. `covs` is ignored without covariance.
    pub fn unpack(
        &self,
        packed: &Packed,
        pulses: &[Pulse],
        points: &[GpuPoint],
        covs: &[GpuCov],
        out: &mut [GeorefPoint],
    ) -> u64 {
        let o = packed.origin;
        // On all cores: with a fast device this loop, not the device, sets the pace.
        pulses
            .par_iter()
            .zip(out.par_iter_mut())
            .enumerate()
            .map(|(i, (p, g))| {
                let point = points.get(i).copied().unwrap_or_default();
                if !packed.any_valid || point.valid == 0 {
                    *g = GeorefPoint::default();
                    return 1;
                }
                let cov = if self.sigma.is_some() {
                    covs.get(i).map_or([0.0; 6], |c| c.c.map(f64::from))
                } else {
                    [0.0; 6]
                };
                *g = GeorefPoint {
                    ecef: [
                        o[0] + f64::from(point.x),
                        o[1] + f64::from(point.y),
                        o[2] + f64::from(point.z),
                    ],
                    beam_angle: self.model.beam_angle(p.scan_angle_deg.to_radians()),
                    cov,
                    valid: true,
                };
                0
            })
            .sum()
    }
}

/// `d` moved by whole turns into [−π, π]: the short way round, as the interpolator does.
fn short_way(d: f64) -> f64 {
    d - TAU * (d / TAU).round()
}

fn row_major(m: &Mat3) -> [f32; 9] {
    [
        m.m11, m.m12, m.m13, m.m21, m.m22, m.m23, m.m31, m.m32, m.m33,
    ]
    .map(|v| v as f32)
}

fn vec32(v: Vec3) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

/// The chunk-independent parameters: sensor model and stochastic model.
fn base_params(model: &SensorModel, sigma: Option<&SigmaModel>) -> Params {
    let mut p = Params::zeroed();
    p.angle_factor = model.angle_factor as f32;
    p.range_offset = model.range_offset as f32;
    p.scan_offset = model.scan_angle_offset as f32;
    p.scan_scale = model.scan_angle_scale as f32;
    p.lever = vec32(model.lever_arm);
    p.s_minus_i = row_major(&(model.r_sbf_to_ibf - Mat3::identity()));
    p.s = row_major(&model.r_sbf_to_ibf);
    p.ey_boresight = vec32(model.boresight_y_axis);
    if let Some(s) = sigma {
        p.flags |= FLAG_COVARIANCE;
        p.default_sigma = s.default_trajectory.map(|v| v as f32);
        p.sigma_scan = s.scan_angle as f32;
        p.sigma_range_m = s.range_m as f32;
        p.sigma_range_scale = (s.range_ppm * 1e-6) as f32;
        match &s.params {
            ParameterCovariance::None => {}
            ParameterCovariance::Sigmas(sig) => {
                p.flags |= FLAG_PARAMS_DIAGONAL;
                for (k, v) in sig.iter().enumerate() {
                    p.param_cov[k] = (v * v) as f32;
                }
            }
            // The pipeline computes strips with a strip covariance on the CPU.
            ParameterCovariance::WithStrip(_) | ParameterCovariance::WithKnots(_) => {}
            ParameterCovariance::Full(c) => {
                p.flags |= FLAG_PARAMS_FULL;
                for a in 0..9 {
                    for b in 0..9 {
                        p.param_cov[a * 9 + b] = c[(a, b)] as f32;
                    }
                }
            }
        }
    }
    p
}

/// The reference attitude's rotation chain C_ref, the carried axes of D₂ … D₅, and the
/// reference sines and cosines, all in f64 (see the module doc).
fn reference_frame(a: &[f64; 5], p: &mut Params) {
    let [lat, lon, roll, pitch, heading] = *a;
    let c1 = rot_x_t(roll);
    let c2 = rot_y_t(pitch) * c1;
    let c3 = rot_z_t(heading) * c2;
    let c4 = rot_y(lat + FRAC_PI_2) * c3;
    let c5 = rot_z(-lon) * c4;
    let (ey, ez) = (Vec3::new(0.0, 1.0, 0.0), Vec3::new(0.0, 0.0, 1.0));
    let axes = [
        c1.transpose() * ey,
        c2.transpose() * ez,
        c3.transpose() * ey,
        c4.transpose() * ez,
    ];
    for (k, ax) in axes.iter().enumerate() {
        p.axes[3 * k..3 * k + 3].copy_from_slice(&vec32(*ax));
    }
    p.c_ref = row_major(&c5);
    p.ref_sin = a.map(|v| v.sin() as f32);
    p.ref_cos = a.map(|v| v.cos() as f32);
}

/// Pulses per chunk on the twin's rayon path: small enough to spread a strip over the cores.
pub const TWIN_CHUNK: usize = 1 << 16;

/// The twin over a whole strip on all cores: chunks packed and unpacked exactly as the GPU
/// driver does, so it gives the GPU's answer without a device (to f32 rounding). Returns the
/// count outside the trajectory.
pub fn georeference_par(
    host: &Host,
    pulses: &[Pulse],
    out: &mut [GeorefPoint],
    chunk: usize,
) -> u64 {
    assert_eq!(pulses.len(), out.len(), "one output per pulse");
    let segments = host.segments(pulses, chunk);
    let mut outs: Vec<&mut [GeorefPoint]> = Vec::with_capacity(segments.len());
    let mut rest = out;
    for s in &segments {
        let (a, b) = rest.split_at_mut(s.len());
        outs.push(a);
        rest = b;
    }
    segments
        .into_par_iter()
        .zip(outs)
        .map(|(s, o)| {
            let mut packed = Packed::default();
            let chunk = &pulses[s];
            host.pack(chunk, &mut packed);
            let mut points = vec![GpuPoint::default(); chunk.len()];
            let mut covs = vec![
                GpuCov::default();
                if host.with_covariance() {
                    chunk.len()
                } else {
                    0
                }
            ];
            if let Some(params) = &packed.params {
                georeference(
                    params,
                    &packed.nodes,
                    &packed.sigmas,
                    &packed.pulses,
                    &mut points,
                    &mut covs,
                );
            }
            host.unpack(&packed, chunk, &points, &covs, o)
        })
        .sum()
}
