//! The f32 CPU twin of `shaders/accumulate.wgsl` (normal-equation sums per (plane, strip)
//! group, ADJUSTMENT.md §4), and the host side both share: packing the tie set into f32
//! buffers once, packing the state of each iteration, and combining the per-slice partial
//! sums into [`Sums`] in f64.
//!
//! Keep in sync with shaders/accumulate.wgsl: the structs below mirror the shader's structs
//! field by field (`#[repr(C)]`, all 4-byte fields), and [`accumulate`] is the kernel written
//! in Rust, same operations in the same order, so the two can be read side by side.
//!
//! Precision (ARCHITECTURE.md "GPU precision"). A misclosure is a few centimetres, a laser
//! vector a kilometre: f32 (ulp 61 µm at 1 km) cannot form g = n·(x − c) − δ from absolute
//! vectors. So the host evaluates every point once, in f64, at the state of the first pass
//! (the *base*: its sensor model, zero strip corrections and residuals, its planes) and
//! uploads what stays fixed:
//!
//! - x₀ = x_base − c, the base point relative to its plane's centroid (metres, f32 keeps µm),
//!   h₀ = n₀·x₀ − δ₀, the base distance from the base plane (f64 → f32: sub-µm), and the base
//!   laser vector u₀ (rounded per component, for the partials);
//! - M = R_ECEF^ENU R_LGF^ECEF at the trajectory point, the sines and cosines of the recorded
//!   attitude and of the base beam angle, the base range, the recorded scan angle, the σ.
//!
//! Each pass the kernel then computes only *changes* from the base, all small and so accurate
//! in f32: the beam through sin/cos of the change of beam angle, the boresight through
//! S′ − S (formed in f64 on the host), and each attitude rotation R(a + δ) = R(a)·R(δ) applied
//! as base + correction with (R(δ) − I) from sin δ and cos δ − 1 (polynomials, not the device's
//! 2⁻¹¹-accurate sin). The distance is h₀ + Δn·x₀ + (Mᵀn)·(Δu + shift) − Δδ, every term small.
//! The linearisation (A row, D row, weight) needs only relative accuracy and is formed from the
//! current values directly.
//!
//! Reduction: one workgroup of 64 threads per *slice* (≤ 64 consecutive points of one group).
//! Each thread writes its point's row z = √w·[a, misclosure, 1] to workgroup memory; after one
//! barrier, thread t sums the products z_i z_j of entries t, t + 64, t + 128 over the slice's
//! points (≤ 64 f32 terms in order), and writes them out. The host adds the slices of a group
//! in f64. No float atomics, and the result does not depend on thread scheduling.

// Written in the shader's shape: index loops as in WGSL, and the shader's literals verbatim.
#![allow(clippy::needless_range_loop, clippy::excessive_precision)]

use bytemuck::{Pod, Zeroable};
use rayon::prelude::*;

use super::accumulate::{Pass, Sums};
use super::tieset::{Group, TieSet};
use crate::Result;
use crate::frames::{Mat3, Vec3, lgf_to_ecef_from_trig};
use crate::sensor::SensorModel;
use crate::uncertainty::jacobian::body_to_ned;

/// Threads per workgroup and points per slice. Keep in sync with shaders/accumulate.wgsl.
pub const WORKGROUP_SIZE: u32 = 64;
/// Floats per point row in workgroup memory: at most 24 row entries (3 plane, 9 calibration,
/// 6 strip components at two knots), √w·misclosure, active.
pub const ROW: usize = 26;
/// Output floats per slice (≥ the most entries, 300 + 24 + 2).
pub const ENTRIES: usize = 328;

/// Per-pass constants. Keep in sync with `struct Params` in shaders/accumulate.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct Params {
    pub n_slices: u32,
    /// Row length m = 3 + nc + slots · ns.
    pub m: u32,
    pub n_entries: u32,
    /// Workgroups per row of the dispatch grid (slice = x + y·width).
    pub width: u32,
    pub nc: u32,
    pub ns: u32,
    /// Knots per row: 1 (constant corrections) or 2 (the point's interval, split by α).
    pub slots: u32,
    /// k, 1 + Δs (current), Δs − Δs₀, ΔΘ − ΔΘ₀ (rad), Δr − Δr₀ (m).
    pub angle_factor: f32,
    pub scale1: f32,
    pub d_scale: f32,
    pub d_offset: f32,
    pub d_range: f32,
    /// Base lever arm X_ref^SBF and its change (m).
    pub lever0: [f32; 3],
    pub d_lever: [f32; 3],
    /// Base R_SBF^IBF, its change (formed in f64), and the current one, row-major.
    pub s0: [f32; 9],
    pub ds: [f32; 9],
    pub s1: [f32; 9],
    /// Current R_Z^T(E_Z)·e_y.
    pub ey: [f32; 3],
    /// Which of the nine calibration partials and six strip partials the row holds.
    pub cal_idx: [u32; 9],
    pub strip_idx: [u32; 6],
    /// Entry e is Σ z_i z_j with (i, j) = (`pairs[e] & 255`, `pairs[e] >> 8`).
    pub pairs: [u32; ENTRIES],
}

/// One point's fixed data. Keep in sync with `struct PointIn` in shaders/accumulate.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, Default)]
pub struct PointIn {
    /// Base point relative to its plane's centroid, local ENU (m).
    pub x0: [f32; 3],
    /// Base distance n₀·x₀ − δ₀ (m).
    pub h0: f32,
    /// Base laser vector u₀ = R_IBF^LGF R_SBF^IBF (X_P^SBF − X_ref^SBF), NED (m), rounded from
    /// f64 per component: the partials m·(axis × u) of a near-horizontal plane are small
    /// differences, and u from the f32 chain would carry its 1 km magnitude's rounding.
    pub u0: [f32; 3],
    /// M = R_ECEF^ENU R_LGF^ECEF (NED → local ENU), row-major.
    pub m: [f32; 9],
    /// sin and cos of the recorded roll, pitch, heading.
    pub sa: [f32; 3],
    pub ca: [f32; 3],
    /// Base range r_obs + Δr₀ (m), sin and cos of the base beam angle, recorded scan (rad).
    pub r: f32,
    pub st: f32,
    pub ct: f32,
    pub scan: f32,
    /// 1σ of the eight observations.
    pub sigma: [f32; 8],
    /// sin and cos of the along-track angle ψ (MODEL.md §3; 0 and 1 for a line scanner's
    /// records, recovered for delivered points): a constant of the point.
    pub s_psi: f32,
    pub c_psi: f32,
    /// The weight α of the right knot of the point's interval (its time is fixed): its strip
    /// correction is c₀ + α (c₁ − c₀); 0 for constant corrections.
    pub alpha: f32,
}

/// One point's per-pass data. Keep in sync with `struct Dyn` in shaders/accumulate.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, Default)]
pub struct Dyn {
    pub v: [f32; 8],
    /// 1 when the point takes part.
    pub on: u32,
}

/// A plane's current state. Keep in sync with `struct GpuPlane` in shaders/accumulate.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, Default)]
pub struct GpuPlane {
    pub n: [f32; 3],
    /// n − n₀ and δ − δ₀ (formed in f64).
    pub dn: [f32; 3],
    pub t1: [f32; 3],
    pub t2: [f32; 3],
    pub d_offset: f32,
}

/// A strip's corrections at the two knots of one of its knot intervals (the same twice for
/// constant corrections). Keep in sync with `struct GpuStrip` in shaders/accumulate.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, Default)]
pub struct GpuStrip {
    pub c0: [f32; 6],
    pub c1: [f32; 6],
}

/// ≤ 64 consecutive points of one group. Keep in sync with `struct GpuSlice` in
/// shaders/accumulate.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, Default)]
pub struct GpuSlice {
    pub start: u32,
    pub count: u32,
    pub plane: u32,
    /// Its strip's knot interval: the index into the strips buffer ([`Packed::strips`]).
    pub interval: u32,
}

// ---- the kernel, in the shader's shape ----------------------------------------------------

use crate::gpu::twin_math::{add, cross, dot, mul, mul_t, scale, sin_cosm1};

/// One point's row z = √w·[a (m), misclosure, 1] into `z` (length ≥ m + 2): the condition of
/// [`super::model::evaluate`], as changes from the base. Same as `point_row` in the shader.
#[inline(always)]
pub fn point_row(
    params: &Params,
    p: &PointIn,
    d: &Dyn,
    pl: &GpuPlane,
    sc: &GpuStrip,
    z: &mut [f32],
) {
    let v = d.v;
    let k = params.angle_factor;
    // The strip correction at the point's time.
    let mut correction = [0.0f32; 6];
    for i in 0..6 {
        correction[i] = sc.c0[i] + p.alpha * (sc.c1[i] - sc.c0[i]);
    }
    // Changes of the observations from the base.
    let shift = [
        correction[0] + v[0],
        correction[1] + v[1],
        correction[2] + v[2],
    ];
    let d_r = params.d_range + v[7];
    let d_theta = k * (params.d_scale * p.scan + (params.scale1 * v[6] + params.d_offset));
    // The beam: sin θ′ − sin θ, cos θ′ − cos θ.
    let (sn, cm) = sin_cosm1(d_theta);
    let dst = p.st * cm + p.ct * sn;
    let dct = p.ct * cm - p.st * sn;
    let st1 = p.st + dst;
    let ct1 = p.ct + dct;
    let r1 = p.r + d_r;
    // x = X_P^SBF − X_ref^SBF at the base, and its change; X_P^SBF = r·(sin ψ, −sin θ cos ψ,
    // cos θ cos ψ), with ψ fixed.
    let l0 = params.lever0;
    let dl = params.d_lever;
    let (sq, cq) = (p.s_psi, p.c_psi);
    let xb = [
        p.r * sq - l0[0],
        -(p.r * p.st) * cq - l0[1],
        (p.r * p.ct) * cq - l0[2],
    ];
    let dx = [
        d_r * sq - dl[0],
        -(d_r * st1 + p.r * dst) * cq - dl[1],
        (d_r * ct1 + p.r * dct) * cq - dl[2],
    ];
    // y = S x, dy = S′ dx + (S′ − S) x.
    let mut y = mul(&params.s0, xb);
    let mut dy = add(mul(&params.s1, dx), mul(&params.ds, xb));
    // Roll: R_X^T(η + δ) = R_X^T(η) R_X^T(δ); base + correction.
    let (s_r, c_r) = sin_cosm1(correction[3] + v[3]);
    let w = add(y, dy);
    let e = add(dy, [0.0, c_r * w[1] - s_r * w[2], s_r * w[1] + c_r * w[2]]);
    y = [
        y[0],
        p.ca[0] * y[1] - p.sa[0] * y[2],
        p.sa[0] * y[1] + p.ca[0] * y[2],
    ];
    dy = [
        e[0],
        p.ca[0] * e[1] - p.sa[0] * e[2],
        p.sa[0] * e[1] + p.ca[0] * e[2],
    ];
    // Pitch: R_Y^T.
    let (s_p, c_p) = sin_cosm1(correction[4] + v[4]);
    let w = add(y, dy);
    let e = add(dy, [c_p * w[0] + s_p * w[2], 0.0, -s_p * w[0] + c_p * w[2]]);
    y = [
        p.ca[1] * y[0] + p.sa[1] * y[2],
        y[1],
        -p.sa[1] * y[0] + p.ca[1] * y[2],
    ];
    dy = [
        p.ca[1] * e[0] + p.sa[1] * e[2],
        e[1],
        -p.sa[1] * e[0] + p.ca[1] * e[2],
    ];
    // Heading: R_Z^T.
    let (s_h, c_h) = sin_cosm1(correction[5] + v[5]);
    let w = add(y, dy);
    let e = add(dy, [c_h * w[0] - s_h * w[1], s_h * w[0] + c_h * w[1], 0.0]);
    // (The base vector itself is not needed after the last rotation: u₀ comes from the host.)
    dy = [
        p.ca[2] * e[0] - p.sa[2] * e[1],
        p.sa[2] * e[0] + p.ca[2] * e[1],
        e[2],
    ];
    // The distance, every term small.
    let mv = mul_t(&p.m, pl.n);
    let du = add(dy, shift);
    let distance = p.h0 + dot(pl.dn, p.x0) + (dot(mv, du) - pl.d_offset);
    let rel = add(p.x0, mul(&p.m, du));
    // The current attitude's sines and cosines, and B = R_IBF^LGF.
    let sr = p.sa[0] + (p.sa[0] * c_r + p.ca[0] * s_r);
    let cr = p.ca[0] + (p.ca[0] * c_r - p.sa[0] * s_r);
    let sp = p.sa[1] + (p.sa[1] * c_p + p.ca[1] * s_p);
    let cp = p.ca[1] + (p.ca[1] * c_p - p.sa[1] * s_p);
    let sh = p.sa[2] + (p.sa[2] * c_h + p.ca[2] * s_h);
    let ch = p.ca[2] + (p.ca[2] * c_h - p.sa[2] * s_h);
    let b = [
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
    // B·S′ (row-major).
    let s1 = params.s1;
    let mut bs = [0.0f32; 9];
    for i in 0..3 {
        for j in 0..3 {
            bs[3 * i + j] = b[3 * i] * s1[j] + b[3 * i + 1] * s1[3 + j] + b[3 * i + 2] * s1[6 + j];
        }
    }
    // The Jacobian of src/uncertainty/jacobian.rs at the current values.
    let u = add(p.u0, dy);
    let d_th = mul(&bs, [0.0, -(r1 * ct1) * cq, -(r1 * st1) * cq]);
    let d_rg = mul(&bs, [sq, -st1 * cq, ct1 * cq]);
    let b_col0 = [b[0], b[3], b[6]];
    let b_col2 = [b[2], b[5], b[8]];
    let bs_col0 = [bs[0], bs[3], bs[6]];
    let bs_col1 = [bs[1], bs[4], bs[7]];
    let bs_col2 = [bs[2], bs[5], bs[8]];
    let ez = [0.0, 0.0, 1.0];
    let obs = [
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        ez,
        cross(b_col0, u),
        cross([-sh, ch, 0.0], u),
        cross(ez, u),
        scale(d_th, k * params.scale1),
        d_rg,
    ];
    let mut dd = [0.0f32; 8];
    let mut q = 0.0f32;
    let mut dv = 0.0f32;
    for i in 0..8 {
        dd[i] = dot(mv, obs[i]);
        let s = p.sigma[i];
        q += dd[i] * dd[i] * (s * s);
        dv += dd[i] * v[i];
    }
    let ey = mul(&b, params.ey);
    let jp = [
        d_rg,
        scale(d_th, k),
        scale(d_th, k * (p.scan + v[6])),
        cross(bs_col0, u),
        cross(ey, u),
        cross(b_col2, u),
        scale(bs_col0, -1.0),
        scale(bs_col1, -1.0),
        scale(bs_col2, -1.0),
    ];
    let sw = 1.0 / q.max(1e-18).sqrt();
    let misclosure = distance - dv;
    z[0] = sw * dot(pl.t1, rel);
    z[1] = sw * dot(pl.t2, rel);
    z[2] = -sw;
    let nc = params.nc as usize;
    for c in 0..nc {
        z[3 + c] = sw * dot(mv, jp[params.cal_idx[c] as usize]);
    }
    let ns = params.ns as usize;
    if params.slots == 1 {
        for s in 0..ns {
            z[3 + nc + s] = sw * dd[params.strip_idx[s] as usize];
        }
    } else {
        for s in 0..ns {
            let ds = dd[params.strip_idx[s] as usize];
            z[3 + nc + s] = sw * ((1.0 - p.alpha) * ds);
            z[3 + nc + ns + s] = sw * (p.alpha * ds);
        }
    }
    let m = params.m as usize;
    z[m] = sw * misclosure;
    z[m + 1] = 1.0;
}

/// The kernel: per slice, its `n_entries` partial sums (slice k's at k · n_entries: a
/// short row sends back only what it fills).
pub fn accumulate(
    params: &Params,
    points: &[PointIn],
    dyns: &[Dyn],
    planes: &[GpuPlane],
    strips: &[GpuStrip],
    slices: &[GpuSlice],
) -> Vec<f32> {
    let n = params.n_entries as usize;
    let mut out = vec![0.0f32; slices.len() * n];
    out.par_chunks_mut(n)
        .zip(slices.par_iter())
        .for_each(|(o, sl)| {
            let wg = WORKGROUP_SIZE as usize;
            let mut z = [0.0f32; 64 * ROW];
            let m = params.m as usize;
            for lid in 0..wg {
                let row = &mut z[lid * ROW..lid * ROW + ROW];
                let i = sl.start as usize + lid;
                if lid < sl.count as usize && dyns[i].on != 0 {
                    point_row(
                        params,
                        &points[i],
                        &dyns[i],
                        &planes[sl.plane as usize],
                        &strips[sl.interval as usize],
                        row,
                    );
                } else {
                    for k in 0..m + 2 {
                        row[k] = 0.0;
                    }
                }
            }
            // workgroupBarrier()
            for e in 0..params.n_entries as usize {
                let pair = params.pairs[e];
                let i = (pair & 255) as usize;
                let j = (pair >> 8) as usize;
                let mut acc = 0.0f32;
                for pt in 0..sl.count as usize {
                    acc += z[pt * ROW + i] * z[pt * ROW + j];
                }
                o[e] = acc;
            }
        });
    out
}

// ---- host side ----------------------------------------------------------------------------

/// The tie set packed for the kernel, fixed across iterations: the base state it was packed
/// at, the points, and the slices.
#[derive(Debug, Clone)]
pub struct Packed {
    base: SensorModel,
    /// Per plane: centroid, base normal, base offset (f64).
    base_planes: Vec<(Vec3, Vec3, f64)>,
    n_points: usize,
    /// The groups (start, end) and the strips' knot times packed for: the slices and each
    /// point's α follow from them.
    groups: Vec<(usize, usize)>,
    knots: Vec<Vec<f64>>,
    pub points: Vec<PointIn>,
    pub slices: Vec<GpuSlice>,
    /// The group (index into `TieSet::groups`) of each slice.
    pub slice_group: Vec<u32>,
}

/// Knot intervals of a strip with these knots: one for a single knot.
fn intervals<T>(knots: &[T]) -> usize {
    knots.len().saturating_sub(1).max(1)
}

/// Entries of the strips buffer ([`Packed::strips`]): every strip's knot intervals.
pub fn interval_count(strips: &[Vec<[f64; 6]>]) -> usize {
    strips.iter().map(|k| intervals(k)).sum()
}

/// Per strip, the index of its first knot interval in the strips buffer.
fn first_intervals(strips: &[Vec<[f64; 6]>]) -> Vec<u32> {
    let mut next = 0u32;
    strips
        .iter()
        .map(|k| {
            let first = next;
            next += intervals(k) as u32;
            first
        })
        .collect()
}

fn f32s<const N: usize>(v: impl IntoIterator<Item = f64>) -> [f32; N] {
    let mut o = [0.0f32; N];
    for (k, x) in v.into_iter().enumerate() {
        o[k] = x as f32;
    }
    o
}

fn mat(m: &Mat3) -> [f32; 9] {
    f32s((0..9).map(|k| m[(k / 3, k % 3)]))
}

impl Packed {
    /// Packs `pass`'s tie set at `pass`'s state (the base).
    pub fn new(pass: &Pass<'_>) -> Packed {
        let set: &TieSet = pass.set;
        let timeline = &pass.unknowns.timeline;
        let base = *pass.model;
        let frame = &set.frame;
        let points = set
            .points
            .par_iter()
            .map(|p| {
                let pl = &pass.planes[p.plane as usize];
                let (sa, ca) = (p.attitude.map(f64::sin), p.attitude.map(f64::cos));
                let u0 = body_to_ned(sa, ca) * base.body_vector_along(p.range, p.scan, p.along);
                let [sl, cl, so, co] = p.lat_lon_trig;
                let m3 = frame.to_enu * lgf_to_ecef_from_trig(sl, cl, so, co);
                let x0 = frame.to_enu * (Vec3::from(p.position) - frame.origin_ecef) + m3 * u0
                    - pl.centre;
                let (st, ct) = base.beam_angle(p.scan).sin_cos();
                PointIn {
                    x0: f32s(x0.iter().copied()),
                    h0: (pl.normal.dot(&x0) - pl.offset) as f32,
                    u0: f32s(u0.iter().copied()),
                    m: mat(&m3),
                    sa: f32s(sa),
                    ca: f32s(ca),
                    r: base.range(p.range) as f32,
                    st: st as f32,
                    ct: ct as f32,
                    scan: p.scan as f32,
                    sigma: p.sigma,
                    s_psi: p.along.sin() as f32,
                    c_psi: p.along.cos() as f32,
                    alpha: timeline.locate(p.strip as usize, p.time).1 as f32,
                }
            })
            .collect();
        let wg = WORKGROUP_SIZE as usize;
        let first = first_intervals(pass.strips);
        let mut slices = Vec::new();
        let mut slice_group = Vec::new();
        for (gi, g) in set.groups.iter().enumerate() {
            let mut s = g.start;
            while s < g.end {
                let e = (s + wg).min(g.end);
                slices.push(GpuSlice {
                    start: s as u32,
                    count: (e - s) as u32,
                    plane: g.plane,
                    interval: first[g.strip as usize] + g.knot,
                });
                slice_group.push(gi as u32);
                s = e;
            }
        }
        Packed {
            base,
            base_planes: pass
                .planes
                .iter()
                .map(|p| (p.centre, p.normal, p.offset))
                .collect(),
            n_points: set.points.len(),
            groups: set.groups.iter().map(|g| (g.start, g.end)).collect(),
            knots: timeline.knots.clone(),
            points,
            slices,
            slice_group,
        }
    }

    /// Whether this packing serves `pass` (same points, groups, knots and plane centroids).
    pub fn matches(&self, pass: &Pass<'_>) -> bool {
        self.n_points == pass.set.points.len()
            && self.knots == pass.unknowns.timeline.knots
            && self.groups.len() == pass.set.groups.len()
            && self
                .groups
                .iter()
                .zip(&pass.set.groups)
                .all(|(a, g)| *a == (g.start, g.end))
            && self.base_planes.len() == pass.planes.len()
            && self
                .base_planes
                .iter()
                .zip(pass.planes)
                .all(|(b, p)| b.0 == p.centre)
    }

    /// The pass's constants; `n_slices` and `width` are left for the caller.
    pub fn params(&self, pass: &Pass<'_>) -> Params {
        let (b, c) = (&self.base, pass.model);
        let u = pass.unknowns;
        let m = u.row_len();
        let mut pairs = [0u32; ENTRIES];
        let mut e = 0;
        let mut push = |i: usize, j: usize| {
            pairs[e] = (i | (j << 8)) as u32;
            e += 1;
        };
        for i in 0..m {
            for j in i..m {
                push(i, j);
            }
        }
        for i in 0..m {
            push(i, m);
        }
        push(m, m);
        push(m + 1, m + 1);
        let n_entries = (m * (m + 1) / 2 + m + 2) as u32;
        let mut cal_idx = [0u32; 9];
        for (k, &i) in u.calibration.iter().enumerate() {
            cal_idx[k] = i as u32;
        }
        let mut strip_idx = [0u32; 6];
        for (k, &i) in u.strip_kinds.iter().enumerate() {
            strip_idx[k] = i as u32;
        }
        Params {
            n_slices: 0,
            m: m as u32,
            n_entries,
            width: 0,
            nc: u.calibration.len() as u32,
            ns: u.strip_kinds.len() as u32,
            slots: u.timeline.slots() as u32,
            angle_factor: c.angle_factor as f32,
            scale1: (1.0 + c.scan_angle_scale) as f32,
            d_scale: (c.scan_angle_scale - b.scan_angle_scale) as f32,
            d_offset: (c.scan_angle_offset - b.scan_angle_offset) as f32,
            d_range: (c.range_offset - b.range_offset) as f32,
            lever0: f32s(b.lever_arm.iter().copied()),
            d_lever: f32s((c.lever_arm - b.lever_arm).iter().copied()),
            s0: mat(&b.r_sbf_to_ibf),
            ds: mat(&(c.r_sbf_to_ibf - b.r_sbf_to_ibf)),
            s1: mat(&c.r_sbf_to_ibf),
            ey: f32s(c.boresight_y_axis.iter().copied()),
            cal_idx,
            strip_idx,
            pairs,
        }
    }

    /// The planes' current state relative to the base.
    pub fn planes(&self, pass: &Pass<'_>) -> Vec<GpuPlane> {
        pass.planes
            .iter()
            .zip(&self.base_planes)
            .map(|(p, b)| GpuPlane {
                n: f32s(p.normal.iter().copied()),
                dn: f32s((p.normal - b.1).iter().copied()),
                t1: f32s(p.t1.iter().copied()),
                t2: f32s(p.t2.iter().copied()),
                d_offset: (p.offset - b.2) as f32,
            })
            .collect()
    }

    /// The strips' corrections at the two knots of each knot interval, strip by strip
    /// (a strip of one knot has one interval, its knot twice).
    pub fn strips(pass: &Pass<'_>) -> Vec<GpuStrip> {
        pass.strips
            .iter()
            .flat_map(|knots| {
                (0..intervals(knots)).map(|k| GpuStrip {
                    c0: f32s(knots[k].iter().copied()),
                    c1: f32s(knots[(k + 1).min(knots.len() - 1)].iter().copied()),
                })
            })
            .collect()
    }

    /// Residuals and active flags of points `range`, into `out`.
    pub fn dyns_into(pass: &Pass<'_>, range: std::ops::Range<usize>, out: &mut [Dyn]) {
        out.par_iter_mut()
            .zip(&pass.v[range.clone()])
            .zip(&pass.active[range])
            .for_each(|((o, v), &a)| {
                *o = Dyn {
                    v: *v,
                    on: u32::from(a),
                }
            });
    }

    /// Adds the slices' partial sums (slice `first + k`'s at k · n_entries of `out`, rows of
    /// length `m`) into per-group [`Sums`].
    pub fn combine_into(&self, m: usize, first: usize, out: &[f32], sums: &mut [Sums]) {
        let nt = m * (m + 1) / 2;
        // (A readback padded to 8 bytes ends in a part of a slice: chunks_exact leaves it.)
        for (k, o) in out.chunks_exact(nt + m + 2).enumerate() {
            let s = &mut sums[self.slice_group[first + k] as usize];
            for e in 0..nt {
                s.ata[e] += f64::from(o[e]);
            }
            for i in 0..m {
                s.atb[i] -= f64::from(o[nt + i]);
            }
            s.omega += f64::from(o[nt + m]);
            s.count += o[nt + m + 1].round() as u32;
        }
    }
}

/// The f32 twin as an [`super::Accumulator`]: packs on the first pass, then each pass runs
/// [`accumulate`] on the CPU (rayon over slices).
#[derive(Debug, Default)]
pub struct TwinAccumulator {
    packed: Option<Packed>,
}

impl TwinAccumulator {
    pub fn new() -> TwinAccumulator {
        TwinAccumulator::default()
    }
}

impl super::Accumulator for TwinAccumulator {
    fn accumulate(&mut self, pass: &Pass<'_>) -> Result<Vec<Sums>> {
        if !self.packed.as_ref().is_some_and(|p| p.matches(pass)) {
            self.packed = Some(Packed::new(pass));
        }
        let packed = self.packed.as_ref().expect("packed above");
        let mut params = packed.params(pass);
        params.n_slices = packed.slices.len() as u32;
        let planes = packed.planes(pass);
        let strips = Packed::strips(pass);
        let mut dyns = vec![Dyn::default(); pass.set.points.len()];
        Packed::dyns_into(pass, 0..dyns.len(), &mut dyns);
        let out = accumulate(
            &params,
            &packed.points,
            &dyns,
            &planes,
            &strips,
            &packed.slices,
        );
        let m = pass.unknowns.row_len();
        let mut sums = vec![Sums::zeros(m); pass.set.groups.len()];
        packed.combine_into(m, 0, &out, &mut sums);
        Ok(sums)
    }
}

/// How far one set of group sums is from a reference, each entry relative to the information
/// the block holds in its columns: N_ij by √(S_i S_j), b_i by √(S_i Ω_i), Ω by Ω, where S_i is
/// the total of N_ii over the groups that column i is shared by (its plane's groups for the
/// three plane columns, all groups for a calibration column, its strip's groups for a strip
/// column) and Ω_i the total Ω over the same groups; the maximum over all groups. Counts must
/// agree exactly (`count_mismatches`).
///
/// Why not each group's own diagonal: a near-horizontal plane seen by a level aircraft holds
/// almost nothing on the pitch boresight (its partial is range × pitch ≈ 0.1 m/rad where a
/// slope gives 300 m/rad), and f32 forms that near-zero partial to an absolute 1e-6 m/rad, a
/// 5e-5 relative error of an entry that is 1e-7 of the column's information. What the solution
/// sees is the error against the column's total; the test of the full adjustment (parameters
/// within 1 % of σ) checks the rest.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SumsDifference {
    pub ata: f64,
    pub atb: f64,
    pub omega: f64,
    pub count_mismatches: usize,
    /// Where the worst N entry is: (group, i, j), for diagnosis.
    pub ata_at: (usize, usize, usize),
}

impl SumsDifference {
    pub fn max(&self) -> f64 {
        self.ata.max(self.atb).max(self.omega)
    }
}

/// Compares `other` with `reference`: the same `groups`, rows of 3 plane, `nc` calibration and
/// then strip columns.
pub fn sums_difference(
    groups: &[Group],
    nc: usize,
    reference: &[Sums],
    other: &[Sums],
) -> SumsDifference {
    use super::accumulate::packed;
    use std::collections::HashMap;
    assert_eq!(reference.len(), other.len(), "different group counts");
    assert_eq!(reference.len(), groups.len(), "sums and groups differ");
    let Some(m) = reference.first().map(|r| r.atb.len()) else {
        return SumsDifference::default();
    };
    // Column totals (diagonal, Ω) per plane, per strip and over the block.
    let mut per_plane: HashMap<u32, (Vec<f64>, f64)> = HashMap::new();
    let mut per_strip: HashMap<u32, (Vec<f64>, f64)> = HashMap::new();
    let mut block = (vec![0.0; m], 0.0);
    for (g, r) in groups.iter().zip(reference) {
        for t in [
            per_plane.entry(g.plane).or_insert((vec![0.0; m], 0.0)),
            per_strip.entry(g.strip).or_insert((vec![0.0; m], 0.0)),
            &mut block,
        ] {
            for i in 0..m {
                t.0[i] += r.ata[packed(m, i, i)];
            }
            t.1 += r.omega;
        }
    }
    let mut d = SumsDifference::default();
    for (gi, ((g, r), o)) in groups.iter().zip(reference).zip(other).enumerate() {
        if r.count != o.count {
            d.count_mismatches += 1;
        }
        if r.count == 0 {
            continue;
        }
        let total = |i: usize| {
            let t = if i < 3 {
                &per_plane[&g.plane]
            } else if i < 3 + nc {
                &block
            } else {
                &per_strip[&g.strip]
            };
            (t.0[i].max(1e-300), t.1.max(1e-300))
        };
        for i in 0..m {
            let (si, oi) = total(i);
            for j in i..m {
                let k = packed(m, i, j);
                let e = (o.ata[k] - r.ata[k]).abs() / (si * total(j).0).sqrt();
                if e > d.ata {
                    d.ata = e;
                    d.ata_at = (gi, i, j);
                }
            }
            d.atb = d.atb.max((o.atb[i] - r.atb[i]).abs() / (si * oi).sqrt());
        }
        d.omega = d.omega.max((o.omega - r.omega).abs() / r.omega.max(1e-300));
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::adjust::gauss_helmert::Accumulator;
    use crate::adjust::model::{PlaneState, corrected_sensor};
    use crate::adjust::synthetic::synthetic;
    use crate::adjust::unknowns::{STRIP, Unknowns};
    use crate::uncertainty::PARAMETERS;
    use rand::{Rng, SeedableRng};

    /// Relative 1e-5 (see [`sums_difference`]) between the f32 twin and the f64 reference, at
    /// the base state and at a state moved by calibration and strip corrections, plane
    /// updates, residuals and inactive points, with the longest row (3 + 9 + 6).
    #[test]
    fn twin_sums_match_the_f64_reference_to_1e_5() {
        let (mut set, sensor) = synthetic(20_000 + 37, 40, 3, 7);
        // Every other point with an along-track angle ψ (recovered from a delivered point: a
        // few µrad; here up to 0.05° so that its terms show).
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        for p in set.points.iter_mut().step_by(2) {
            p.along = rng.random_range(-9e-4..9e-4);
        }
        let names: Vec<String> = PARAMETERS
            .iter()
            .chain(STRIP.iter())
            .map(|s| s.to_string())
            .collect();
        let u = Unknowns::new(&names, Some("S01"), &Default::default(), &set.strip_names).unwrap();
        assert_eq!(u.row_len(), 18);
        let mut planes: Vec<PlaneState> = set
            .planes
            .iter()
            .map(|p| PlaneState::new(p.normal, p.centre))
            .collect();
        let n = set.points.len();
        let mut v = vec![[0.0f32; 8]; n];
        let mut active = vec![true; n];
        let mut strips = vec![vec![[0.0; 6]]; set.strip_names.len()];
        let mut cal = [0.0; 9];
        let mut twin = TwinAccumulator::new();
        for state in 0..2 {
            if state == 1 {
                let mut rng = rand::rngs::StdRng::seed_from_u64(3);
                cal = [0.02, 2e-5, 3e-5, 1e-4, -2e-4, 3e-4, 0.01, -0.02, 0.03];
                for (s, c) in strips.iter_mut().enumerate() {
                    let k = s as f64 + 1.0;
                    *c = vec![[0.05 * k, -0.03 * k, 0.08, 1e-4 * k, -2e-4, 5e-4 * k]];
                }
                for p in planes.iter_mut() {
                    p.update([2e-3, -1e-3, 0.07]);
                }
                for (i, p) in set.points.iter().enumerate() {
                    for k in 0..8 {
                        v[i][k] = p.sigma[k] * rng.random_range(-2.0f32..2.0);
                    }
                    active[i] = rng.random_range(0.0..1.0) > 0.05;
                }
            }
            let model = corrected_sensor(&sensor, &cal).model();
            let pass = Pass {
                set: &set,
                model: &model,
                strips: &strips,
                planes: &planes,
                unknowns: &u,
                v: &v,
                active: &active,
            };
            let reference = pass.accumulate();
            let got = twin.accumulate(&pass).unwrap();
            let d = sums_difference(&set.groups, u.calibration.len(), &reference, &got);
            eprintln!("state {state}: {d:?}");
            assert_eq!(d.count_mismatches, 0);
            assert!(d.max() < 1e-5, "state {state}: {d:?}");
        }
    }

    /// The twin's structs are the shader's, byte for byte in size (a field added on one side
    /// only would shift every point after the first on the GPU).
    #[test]
    fn structs_have_the_shaders_sizes() {
        let kernel = crate::gpu::KERNELS
            .iter()
            .find(|k| k.name == "accumulate")
            .unwrap();
        let module = naga::front::wgsl::parse_str(kernel.source).unwrap();
        let size = |name: &str| {
            module
                .types
                .iter()
                .find_map(|(_, t)| match (&t.name, &t.inner) {
                    (Some(n), naga::TypeInner::Struct { span, .. }) if n == name => {
                        Some(*span as usize)
                    }
                    _ => None,
                })
                .unwrap_or_else(|| panic!("no struct {name} in accumulate.wgsl"))
        };
        assert_eq!(size("Params"), std::mem::size_of::<Params>());
        assert_eq!(size("PointIn"), std::mem::size_of::<PointIn>());
        assert_eq!(size("Dyn"), std::mem::size_of::<Dyn>());
        assert_eq!(size("GpuPlane"), std::mem::size_of::<GpuPlane>());
        assert_eq!(size("GpuStrip"), std::mem::size_of::<GpuStrip>());
        assert_eq!(size("GpuSlice"), std::mem::size_of::<GpuSlice>());
    }

    /// A broken twin is caught: a misclosure off by 0.1 mm fails the comparison.
    #[test]
    fn sums_difference_sees_a_0_1_mm_misclosure_error() {
        let m = 4;
        let mut a = Sums::zeros(m);
        let mut b = Sums::zeros(m);
        for k in 0..100 {
            let row = [1.0, (k as f64).sin(), -1.0, 3.0 * (k as f64).cos()];
            let g = 0.01 * (k as f64 * 0.7).sin();
            a.add(&row, 400.0, g);
            b.add(&row, 400.0, g + 1e-4);
        }
        let g = [Group {
            plane: 0,
            strip: 0,
            knot: 0,
            start: 0,
            end: 100,
        }];
        assert!(sums_difference(&g, 1, &[a.clone()], &[a.clone()]).max() == 0.0);
        assert!(sums_difference(&g, 1, &[a], &[b]).max() > 1e-5);
    }
}
