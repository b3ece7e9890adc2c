// Normal-equation sums per (plane, strip) group of the block adjustment (ADJUSTMENT.md §4), in
// f32 as changes from a base state evaluated in f64 on the host (ARCHITECTURE.md "GPU
// precision"). One workgroup per slice of ≤ 64 points of one group; partial sums per slice
// are written out and combined on the host in f64 (no float atomics).
//
// Keep in sync with src/adjust/twin.rs: its structs mirror these field by field and its
// `accumulate` is this kernel written in Rust, same operations in the same order. Read the
// module doc there for the precision design.

struct Params {
    n_slices: u32,
    m: u32,
    n_entries: u32,
    width: u32,
    nc: u32,
    ns: u32,
    slots: u32,
    angle_factor: f32,
    scale1: f32,
    d_scale: f32,
    d_offset: f32,
    d_range: f32,
    lever0: array<f32, 3>,
    d_lever: array<f32, 3>,
    s0: array<f32, 9>,
    ds: array<f32, 9>,
    s1: array<f32, 9>,
    ey: array<f32, 3>,
    cal_idx: array<u32, 9>,
    strip_idx: array<u32, 6>,
    pairs: array<u32, 328>,
}

struct PointIn {
    x0: array<f32, 3>,
    h0: f32,
    u0: array<f32, 3>,
    m: array<f32, 9>,
    sa: array<f32, 3>,
    ca: array<f32, 3>,
    r: f32,
    st: f32,
    ct: f32,
    scan: f32,
    sigma: array<f32, 8>,
    s_psi: f32,
    c_psi: f32,
    alpha: f32,
}

struct Dyn {
    v: array<f32, 8>,
    on: u32,
}

struct GpuPlane {
    n: array<f32, 3>,
    dn: array<f32, 3>,
    t1: array<f32, 3>,
    t2: array<f32, 3>,
    d_offset: f32,
}

struct GpuStrip {
    c0: array<f32, 6>,
    c1: array<f32, 6>,
}

struct GpuSlice {
    start: u32,
    count: u32,
    plane: u32,
    interval: u32,
}

const WG: u32 = 64u;
const ROW: u32 = 26u;
const ENTRIES: u32 = 328u;


@group(0) @binding(0) var<storage, read> params: Params;
@group(0) @binding(1) var<storage, read> points: array<PointIn>;
@group(0) @binding(2) var<storage, read> dyns: array<Dyn>;
@group(0) @binding(3) var<storage, read> planes: array<GpuPlane>;
@group(0) @binding(4) var<storage, read> strips: array<GpuStrip>;
@group(0) @binding(5) var<storage, read> slices: array<GpuSlice>;
@group(0) @binding(6) var<storage, read_write> out: array<f32>;

var<workgroup> z: array<f32, 1664>; // WG * ROW

fn v3(a: array<f32, 3>) -> vec3<f32> {
    return vec3<f32>(a[0], a[1], a[2]);
}

// Row-major 3×3 times v, and its transpose times v.
fn mul9(m: array<f32, 9>, v: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(m[0] * v.x + m[1] * v.y + m[2] * v.z, m[3] * v.x + m[4] * v.y + m[5] * v.z, m[6] * v.x + m[7] * v.y + m[8] * v.z);
}

fn mul9_t(m: array<f32, 9>, v: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(m[0] * v.x + m[3] * v.y + m[6] * v.z, m[1] * v.x + m[4] * v.y + m[7] * v.z, m[2] * v.x + m[5] * v.y + m[8] * v.z);
}

// One point's row z = √w·[a (m), misclosure, 1] at z[base ..]; see point_row in the twin.
fn point_row(pin: PointIn, din: Dyn, pl: GpuPlane, sc: GpuStrip, base: u32) {
    var p = pin;
    var v = din.v;
    let k = params.angle_factor;
    // The strip correction at the point's time.
    var correction: array<f32, 6>;
    for (var i = 0u; i < 6u; i++) {
        correction[i] = sc.c0[i] + p.alpha * (sc.c1[i] - sc.c0[i]);
    }
    let shift = vec3<f32>(correction[0] + v[0], correction[1] + v[1], correction[2] + v[2]);
    let d_r = params.d_range + v[7];
    let d_theta = k * (params.d_scale * p.scan + (params.scale1 * v[6] + params.d_offset));
    let bt = sin_cosm1(d_theta);
    let sn = bt.x;
    let cm = bt.y;
    let dst = p.st * cm + p.ct * sn;
    let dct = p.ct * cm - p.st * sn;
    let st1 = p.st + dst;
    let ct1 = p.ct + dct;
    let r1 = p.r + d_r;
    let l0 = params.lever0;
    let dl = params.d_lever;
    // X_P^SBF = r·(sin ψ, −sin θ cos ψ, cos θ cos ψ), ψ fixed per point.
    let sq = p.s_psi;
    let cq = p.c_psi;
    let xb = vec3<f32>(p.r * sq - l0[0], -(p.r * p.st) * cq - l0[1], (p.r * p.ct) * cq - l0[2]);
    let dx = vec3<f32>(d_r * sq - dl[0], -(d_r * st1 + p.r * dst) * cq - dl[1], (d_r * ct1 + p.r * dct) * cq - dl[2]);
    var y = mul9(params.s0, xb);
    var dy = mul9(params.s1, dx) + mul9(params.ds, xb);
    // Roll.
    let rr = sin_cosm1(correction[3] + v[3]);
    let s_r = rr.x;
    let c_r = rr.y;
    var w = y + dy;
    var e = dy + vec3<f32>(0.0, c_r * w.y - s_r * w.z, s_r * w.y + c_r * w.z);
    y = vec3<f32>(y.x, p.ca[0] * y.y - p.sa[0] * y.z, p.sa[0] * y.y + p.ca[0] * y.z);
    dy = vec3<f32>(e.x, p.ca[0] * e.y - p.sa[0] * e.z, p.sa[0] * e.y + p.ca[0] * e.z);
    // Pitch.
    let rp = sin_cosm1(correction[4] + v[4]);
    let s_p = rp.x;
    let c_p = rp.y;
    w = y + dy;
    e = dy + vec3<f32>(c_p * w.x + s_p * w.z, 0.0, -s_p * w.x + c_p * w.z);
    y = vec3<f32>(p.ca[1] * y.x + p.sa[1] * y.z, y.y, -p.sa[1] * y.x + p.ca[1] * y.z);
    dy = vec3<f32>(p.ca[1] * e.x + p.sa[1] * e.z, e.y, -p.sa[1] * e.x + p.ca[1] * e.z);
    // Heading.
    let rh = sin_cosm1(correction[5] + v[5]);
    let s_h = rh.x;
    let c_h = rh.y;
    w = y + dy;
    e = dy + vec3<f32>(c_h * w.x - s_h * w.y, s_h * w.x + c_h * w.y, 0.0);
    // (The base vector itself is not needed after the last rotation: u₀ comes from the host.)
    dy = vec3<f32>(p.ca[2] * e.x - p.sa[2] * e.y, p.sa[2] * e.x + p.ca[2] * e.y, e.z);
    // The distance, every term small.
    let mv = mul9_t(p.m, v3(pl.n));
    let du = dy + shift;
    let distance = p.h0 + dot(v3(pl.dn), v3(p.x0)) + (dot(mv, du) - pl.d_offset);
    let rel = v3(p.x0) + mul9(p.m, du);
    // The current attitude and B = R_IBF^LGF.
    let sr = p.sa[0] + (p.sa[0] * c_r + p.ca[0] * s_r);
    let cr = p.ca[0] + (p.ca[0] * c_r - p.sa[0] * s_r);
    let sp = p.sa[1] + (p.sa[1] * c_p + p.ca[1] * s_p);
    let cp = p.ca[1] + (p.ca[1] * c_p - p.sa[1] * s_p);
    let sh = p.sa[2] + (p.sa[2] * c_h + p.ca[2] * s_h);
    let ch = p.ca[2] + (p.ca[2] * c_h - p.sa[2] * s_h);
    var b = array<f32, 9>(cp * ch, sr * sp * ch - cr * sh, cr * sp * ch + sr * sh, cp * sh, sr * sp * sh + cr * ch, cr * sp * sh - sr * ch, -sp, sr * cp, cr * cp);
    var s1 = params.s1;
    var bs: array<f32, 9>;
    for (var i = 0u; i < 3u; i++) {
        for (var j = 0u; j < 3u; j++) {
            bs[3u * i + j] = b[3u * i] * s1[j] + b[3u * i + 1u] * s1[3u + j] + b[3u * i + 2u] * s1[6u + j];
        }
    }
    let u = v3(p.u0) + dy;
    let d_th = mul9(bs, vec3<f32>(0.0, -(r1 * ct1) * cq, -(r1 * st1) * cq));
    let d_rg = mul9(bs, vec3<f32>(sq, -st1 * cq, ct1 * cq));
    let b_col0 = vec3<f32>(b[0], b[3], b[6]);
    let b_col2 = vec3<f32>(b[2], b[5], b[8]);
    let bs_col0 = vec3<f32>(bs[0], bs[3], bs[6]);
    let bs_col1 = vec3<f32>(bs[1], bs[4], bs[7]);
    let bs_col2 = vec3<f32>(bs[2], bs[5], bs[8]);
    let ez = vec3<f32>(0.0, 0.0, 1.0);
    var obs = array<vec3<f32>, 8>(
        vec3<f32>(1.0, 0.0, 0.0),
        vec3<f32>(0.0, 1.0, 0.0),
        ez,
        cross3(b_col0, u),
        cross3(vec3<f32>(-sh, ch, 0.0), u),
        cross3(ez, u),
        d_th * (k * params.scale1),
        d_rg,
    );
    var dd: array<f32, 8>;
    var q = 0.0;
    var dv = 0.0;
    for (var i = 0u; i < 8u; i++) {
        dd[i] = dot(mv, obs[i]);
        let s = p.sigma[i];
        q += dd[i] * dd[i] * (s * s);
        dv += dd[i] * v[i];
    }
    let ey = mul9(b, v3(params.ey));
    var jp = array<vec3<f32>, 9>(
        d_rg,
        d_th * k,
        d_th * (k * (p.scan + v[6])),
        cross3(bs_col0, u),
        cross3(ey, u),
        cross3(b_col2, u),
        bs_col0 * -1.0,
        bs_col1 * -1.0,
        bs_col2 * -1.0,
    );
    let sw = 1.0 / sqrt(max(q, 1e-18));
    let misclosure = distance - dv;
    z[base] = sw * dot(v3(pl.t1), rel);
    z[base + 1u] = sw * dot(v3(pl.t2), rel);
    z[base + 2u] = -sw;
    let nc = params.nc;
    for (var c = 0u; c < nc; c++) {
        z[base + 3u + c] = sw * dot(mv, jp[params.cal_idx[c]]);
    }
    let ns = params.ns;
    if params.slots == 1u {
        for (var s = 0u; s < ns; s++) {
            z[base + 3u + nc + s] = sw * dd[params.strip_idx[s]];
        }
    } else {
        for (var s = 0u; s < ns; s++) {
            let ds = dd[params.strip_idx[s]];
            z[base + 3u + nc + s] = sw * ((1.0 - p.alpha) * ds);
            z[base + 3u + nc + ns + s] = sw * (p.alpha * ds);
        }
    }
    let m = params.m;
    z[base + m] = sw * misclosure;
    z[base + m + 1u] = 1.0;
}

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let si = wid.x + wid.y * params.width;
    if si >= params.n_slices {
        return;
    }
    let sl = slices[si];
    let m = params.m;
    let base = lid * ROW;
    let i = sl.start + lid;
    if lid < sl.count && dyns[i].on != 0u {
        point_row(points[i], dyns[i], planes[sl.plane], strips[sl.interval], base);
    } else {
        for (var k = 0u; k < m + 2u; k++) {
            z[base + k] = 0.0;
        }
    }
    workgroupBarrier();
    for (var e = lid; e < params.n_entries; e += WG) {
        let pair = params.pairs[e];
        let a = pair & 255u;
        let c = pair >> 8u;
        var acc = 0.0;
        for (var pt = 0u; pt < sl.count; pt++) {
            acc += z[pt * ROW + a] * z[pt * ROW + c];
        }
        out[si * params.n_entries + e] = acc;
    }
}
