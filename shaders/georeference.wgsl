// Georeferencing and covariance propagation per pulse, in f32 relative to a per-chunk f64
// origin kept on the host (MODEL.md §3, §4, §6; ARCHITECTURE.md "GPU precision").
//
// Keep in sync with src/georef/twin.rs: its structs mirror these field by field and its
// `georeference` is this kernel written in Rust, same operations in the same order. Read the
// module doc there for the precision design (reference rotation chain plus small rotations,
// polynomial sin/cos, no division, no f64).

struct Params {
    n_pulses: u32,
    n_nodes: u32,
    n_sigmas: u32,
    flags: u32,
    angle_factor: f32,
    range_offset: f32,
    scan_offset: f32,
    scan_scale: f32,
    lever: array<f32, 3>,
    s_minus_i: array<f32, 9>,
    s: array<f32, 9>,
    ey_boresight: array<f32, 3>,
    c_ref: array<f32, 9>,
    axes: array<f32, 12>,
    ref_sin: array<f32, 5>,
    ref_cos: array<f32, 5>,
    default_sigma: array<f32, 6>,
    sigma_scan: f32,
    sigma_range_m: f32,
    sigma_range_scale: f32,
    param_cov: array<f32, 81>,
}

struct Node {
    t: f32,
    inv_dt: f32,
    px: f32,
    py: f32,
    pz: f32,
    lat: f32,
    lon: f32,
    roll: f32,
    pitch: f32,
    heading: f32,
}

struct SigmaNode {
    t: f32,
    inv_dt: f32,
    s: array<f32, 6>,
}

struct GpuPulse {
    t: f32,
    range: f32,
    scan: f32,
    valid: u32,
}

struct GpuPoint {
    x: f32,
    y: f32,
    z: f32,
    valid: u32,
}

struct GpuCov {
    c: array<f32, 6>,
}

const FLAG_COVARIANCE: u32 = 1u;
const FLAG_PARAMS_DIAGONAL: u32 = 2u;
const FLAG_PARAMS_FULL: u32 = 4u;


@group(0) @binding(0) var<storage, read> params: Params;
@group(0) @binding(1) var<storage, read> nodes: array<Node>;
@group(0) @binding(2) var<storage, read> sigmas: array<SigmaNode>;
@group(0) @binding(3) var<storage, read> pulses: array<GpuPulse>;
@group(0) @binding(4) var<storage, read_write> points: array<GpuPoint>;
@group(0) @binding(5) var<storage, read_write> covs: array<GpuCov>;

fn mul_s_minus_i(v: vec3<f32>) -> vec3<f32> {
    let m = params.s_minus_i;
    return vec3<f32>(m[0] * v.x + m[1] * v.y + m[2] * v.z, m[3] * v.x + m[4] * v.y + m[5] * v.z, m[6] * v.x + m[7] * v.y + m[8] * v.z);
}

fn mul_c_ref(v: vec3<f32>) -> vec3<f32> {
    let m = params.c_ref;
    return vec3<f32>(m[0] * v.x + m[1] * v.y + m[2] * v.z, m[3] * v.x + m[4] * v.y + m[5] * v.z, m[6] * v.x + m[7] * v.y + m[8] * v.z);
}

// Row-major 3×3 (rows r0, r1, r2) times v.
fn mul3(r0: vec3<f32>, r1: vec3<f32>, r2: vec3<f32>, v: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(r0.x * v.x + r0.y * v.y + r0.z * v.z, r1.x * v.x + r1.y * v.y + r1.z * v.z, r2.x * v.x + r2.y * v.y + r2.z * v.z);
}

fn axis(k: u32) -> vec3<f32> {
    return vec3<f32>(params.axes[3u * k], params.axes[3u * k + 1u], params.axes[3u * k + 2u]);
}

// The change of base + corr under a rotation by d about the unit axis a (Rodrigues).
fn rotate_delta(a: vec3<f32>, d: f32, base: vec3<f32>, corr: vec3<f32>) -> vec3<f32> {
    let y = base + corr;
    let sc = sin_cosm1(d);
    let ay = cross3(a, y);
    return ay * sc.x + cross3(a, ay) * (-sc.y);
}

// c += var · a aᵀ (xx, xy, xz, yy, yz, zz).
fn add_outer(c: ptr<function, array<f32, 6>>, a: vec3<f32>, v: f32) {
    (*c)[0] += v * a.x * a.x;
    (*c)[1] += v * a.x * a.y;
    (*c)[2] += v * a.x * a.z;
    (*c)[3] += v * a.y * a.y;
    (*c)[4] += v * a.y * a.z;
    (*c)[5] += v * a.z * a.z;
}

fn find_node(n: u32, t: f32) -> u32 {
    var lo = 0u;
    var hi = n - 1u;
    while hi - lo > 1u {
        let mid = (lo + hi) / 2u;
        if nodes[mid].t <= t {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    return lo;
}

fn trajectory_sigma(t: f32) -> array<f32, 6> {
    let n = params.n_sigmas;
    if n == 0u {
        return params.default_sigma;
    }
    if n == 1u || t <= sigmas[0].t {
        return sigmas[0].s;
    }
    if t >= sigmas[n - 1u].t {
        return sigmas[n - 1u].s;
    }
    var lo = 0u;
    var hi = n - 1u;
    while hi - lo > 1u {
        let mid = (lo + hi) / 2u;
        if sigmas[mid].t <= t {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let u = (t - sigmas[lo].t) * sigmas[lo].inv_dt;
    var s: array<f32, 6>;
    for (var k = 0u; k < 6u; k++) {
        s[k] = sigmas[lo].s[k] + u * (sigmas[lo + 1u].s[k] - sigmas[lo].s[k]);
    }
    return s;
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i >= params.n_pulses {
        return;
    }
    let pulse = pulses[i];
    if pulse.valid == 0u {
        points[i] = GpuPoint(0.0, 0.0, 0.0, 0u);
        if (params.flags & FLAG_COVARIANCE) != 0u {
            covs[i] = GpuCov(array<f32, 6>(0.0, 0.0, 0.0, 0.0, 0.0, 0.0));
        }
        return;
    }
    // Trajectory interpolation, relative to the chunk origin.
    let j = find_node(params.n_nodes, pulse.t);
    let a = nodes[j];
    let b = nodes[j + 1u];
    let u = (pulse.t - a.t) * a.inv_dt;
    let pos = vec3<f32>(a.px + u * (b.px - a.px), a.py + u * (b.py - a.py), a.pz + u * (b.pz - a.pz));
    let d_lat = a.lat + u * (b.lat - a.lat);
    let d_lon = a.lon + u * (b.lon - a.lon);
    let d_roll = a.roll + u * (b.roll - a.roll);
    let d_pitch = a.pitch + u * (b.pitch - a.pitch);
    let d_head = a.heading + u * (b.heading - a.heading);

    // The sensor model.
    let theta = params.angle_factor * (pulse.scan + (params.scan_scale * pulse.scan + params.scan_offset));
    let r = pulse.range + params.range_offset;
    let sct = sincos(theta);
    let st = sct.x;
    let ct = sct.y;
    let x = vec3<f32>(-params.lever[0], -(r * st) - params.lever[1], r * ct - params.lever[2]);

    // S·x, then D₁ (roll) … D₅ (longitude), as base + small correction.
    let base = x;
    var corr = mul_s_minus_i(x);
    corr = corr + rotate_delta(vec3<f32>(1.0, 0.0, 0.0), d_roll, base, corr);
    corr = corr + rotate_delta(axis(0u), d_pitch, base, corr);
    corr = corr + rotate_delta(axis(1u), d_head, base, corr);
    corr = corr + rotate_delta(axis(2u), -d_lat, base, corr);
    corr = corr + rotate_delta(axis(3u), d_lon, base, corr);
    let off = mul_c_ref(base) + (mul_c_ref(corr) + pos);
    points[i] = GpuPoint(off.x, off.y, off.z, 1u);
    if (params.flags & FLAG_COVARIANCE) == 0u {
        return;
    }

    // Covariance propagation: the closed-form Jacobian of src/uncertainty/jacobian.rs.
    var d = array<f32, 5>(d_lat, d_lon, d_roll, d_pitch, d_head);
    var sn: array<f32, 5>;
    var cs: array<f32, 5>;
    for (var k = 0u; k < 5u; k++) {
        let sc = sin_cosm1(d[k]);
        sn[k] = params.ref_sin[k] + (params.ref_sin[k] * sc.y + params.ref_cos[k] * sc.x);
        cs[k] = params.ref_cos[k] + (params.ref_cos[k] * sc.y - params.ref_sin[k] * sc.x);
    }
    let sr = sn[2];
    let sp = sn[3];
    let sh = sn[4];
    let cr = cs[2];
    let cp = cs[3];
    let ch = cs[4];
    let b0 = vec3<f32>(cp * ch, sr * sp * ch - cr * sh, cr * sp * ch + sr * sh);
    let b1 = vec3<f32>(cp * sh, sr * sp * sh + cr * ch, cr * sp * sh - sr * ch);
    let b2 = vec3<f32>(-sp, sr * cp, cr * cp);
    let s = params.s;
    // Rows of B·S.
    let bs0 = vec3<f32>(b0.x * s[0] + b0.y * s[3] + b0.z * s[6], b0.x * s[1] + b0.y * s[4] + b0.z * s[7], b0.x * s[2] + b0.y * s[5] + b0.z * s[8]);
    let bs1 = vec3<f32>(b1.x * s[0] + b1.y * s[3] + b1.z * s[6], b1.x * s[1] + b1.y * s[4] + b1.z * s[7], b1.x * s[2] + b1.y * s[5] + b1.z * s[8]);
    let bs2 = vec3<f32>(b2.x * s[0] + b2.y * s[3] + b2.z * s[6], b2.x * s[1] + b2.y * s[4] + b2.z * s[7], b2.x * s[2] + b2.y * s[5] + b2.z * s[8]);
    let uvec = mul3(bs0, bs1, bs2, x);
    let d_theta = mul3(bs0, bs1, bs2, vec3<f32>(0.0, -(r * ct), -(r * st)));
    let d_range = mul3(bs0, bs1, bs2, vec3<f32>(0.0, -st, ct));
    let ez = vec3<f32>(0.0, 0.0, 1.0);
    let sig = trajectory_sigma(pulse.t);
    let sigma_r = params.sigma_range_m + params.sigma_range_scale * pulse.range;
    var c = array<f32, 6>(sig[0] * sig[0], 0.0, 0.0, sig[1] * sig[1], 0.0, sig[2] * sig[2]);
    add_outer(&c, cross3(vec3<f32>(b0.x, b1.x, b2.x), uvec), sig[3] * sig[3]);
    add_outer(&c, cross3(vec3<f32>(-sh, ch, 0.0), uvec), sig[4] * sig[4]);
    add_outer(&c, cross3(ez, uvec), sig[5] * sig[5]);
    add_outer(&c, d_theta * (params.angle_factor * (1.0 + params.scan_scale)), params.sigma_scan * params.sigma_scan);
    add_outer(&c, d_range, sigma_r * sigma_r);
    if (params.flags & (FLAG_PARAMS_DIAGONAL | FLAG_PARAMS_FULL)) != 0u {
        let ey = vec3<f32>(params.ey_boresight[0], params.ey_boresight[1], params.ey_boresight[2]);
        var jp = array<vec3<f32>, 9>(
            d_range,
            d_theta * params.angle_factor,
            d_theta * (params.angle_factor * pulse.scan),
            cross3(vec3<f32>(bs0.x, bs1.x, bs2.x), uvec),
            cross3(mul3(b0, b1, b2, ey), uvec),
            cross3(vec3<f32>(b0.z, b1.z, b2.z), uvec),
            vec3<f32>(bs0.x, bs1.x, bs2.x) * -1.0,
            vec3<f32>(bs0.y, bs1.y, bs2.y) * -1.0,
            vec3<f32>(bs0.z, bs1.z, bs2.z) * -1.0,
        );
        if (params.flags & FLAG_PARAMS_FULL) != 0u {
            for (var pa = 0u; pa < 9u; pa++) {
                var w = vec3<f32>(0.0, 0.0, 0.0);
                for (var pb = 0u; pb < 9u; pb++) {
                    w = w + jp[pb] * params.param_cov[pa * 9u + pb];
                }
                c[0] += jp[pa].x * w.x;
                c[1] += jp[pa].x * w.y;
                c[2] += jp[pa].x * w.z;
                c[3] += jp[pa].y * w.y;
                c[4] += jp[pa].y * w.z;
                c[5] += jp[pa].z * w.z;
            }
        } else {
            for (var pa = 0u; pa < 9u; pa++) {
                add_outer(&c, jp[pa], params.param_cov[pa]);
            }
        }
    }
    // Into ECEF: C = R_L C_NED R_Lᵀ.
    let s_lat = sn[0];
    let c_lat = cs[0];
    let s_lon = sn[1];
    let c_lon = cs[1];
    let rl0 = vec3<f32>(-s_lat * c_lon, -s_lon, -c_lat * c_lon);
    let rl1 = vec3<f32>(-s_lat * s_lon, c_lon, -c_lat * s_lon);
    let rl2 = vec3<f32>(c_lat, 0.0, -s_lat);
    let f0 = vec3<f32>(c[0], c[1], c[2]);
    let f1 = vec3<f32>(c[1], c[3], c[4]);
    let f2 = vec3<f32>(c[2], c[4], c[5]);
    // T = R_L · C (rows t0, t1, t2), then E = T · R_Lᵀ.
    let t0 = vec3<f32>(rl0.x * f0.x + rl0.y * f1.x + rl0.z * f2.x, rl0.x * f0.y + rl0.y * f1.y + rl0.z * f2.y, rl0.x * f0.z + rl0.y * f1.z + rl0.z * f2.z);
    let t1 = vec3<f32>(rl1.x * f0.x + rl1.y * f1.x + rl1.z * f2.x, rl1.x * f0.y + rl1.y * f1.y + rl1.z * f2.y, rl1.x * f0.z + rl1.y * f1.z + rl1.z * f2.z);
    let t2 = vec3<f32>(rl2.x * f0.x + rl2.y * f1.x + rl2.z * f2.x, rl2.x * f0.y + rl2.y * f1.y + rl2.z * f2.y, rl2.x * f0.z + rl2.y * f1.z + rl2.z * f2.z);
    covs[i] = GpuCov(array<f32, 6>(
        t0.x * rl0.x + t0.y * rl0.y + t0.z * rl0.z,
        t0.x * rl1.x + t0.y * rl1.y + t0.z * rl1.z,
        t0.x * rl2.x + t0.y * rl2.y + t0.z * rl2.z,
        t1.x * rl1.x + t1.y * rl1.y + t1.z * rl1.z,
        t1.x * rl2.x + t1.y * rl2.y + t1.z * rl2.z,
        t2.x * rl2.x + t2.y * rl2.y + t2.z * rl2.z,
    ));
}
