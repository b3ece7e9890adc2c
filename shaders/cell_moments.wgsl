// Per-cell moments for plane extraction (ADJUSTMENT.md §2): for every cell of a chunk of points
// sorted by cell, the count, Σq, Σqqᵀ and Σσ² of its points, in f32, q being each point's
// offset from its cell's reference (centre x, y; height of its first point), kept on the host
// in f64. One invocation per cell, its points summed in order; no atomics, no f64.
//
// Keep in sync with src/planes/moments_twin.rs: its structs mirror these field by field and its
// `cell_moments_f32` is this kernel written in Rust, same operations in the same order. The host
// adds the partial sums of a cell cut by a chunk boundary in f64.

struct Params {
    n_cells: u32,
    n_points: u32,
    pad0: u32,
    pad1: u32,
}

struct Point {
    qx: f32,
    qy: f32,
    qz: f32,
    sx: f32,
    sy: f32,
    sz: f32,
}

struct CellSums {
    n: u32,
    s0: f32,
    s1: f32,
    s2: f32,
    xx: f32,
    xy: f32,
    xz: f32,
    yy: f32,
    yz: f32,
    zz: f32,
    g0: f32,
    g1: f32,
    g2: f32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

@group(0) @binding(0) var<storage, read> params: Params;
@group(0) @binding(1) var<storage, read> offsets: array<u32>;
@group(0) @binding(2) var<storage, read> points: array<Point>;
@group(0) @binding(3) var<storage, read_write> sums: array<CellSums>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    // A 2-D dispatch when the cells exceed one dimension's workgroup limit.
    let c = gid.x + gid.y * nwg.x * 64u;
    if (c >= params.n_cells) {
        return;
    }
    var r: CellSums;
    r.s0 = 0.0;
    r.s1 = 0.0;
    r.s2 = 0.0;
    r.xx = 0.0;
    r.xy = 0.0;
    r.xz = 0.0;
    r.yy = 0.0;
    r.yz = 0.0;
    r.zz = 0.0;
    r.g0 = 0.0;
    r.g1 = 0.0;
    r.g2 = 0.0;
    r.pad0 = 0u;
    r.pad1 = 0u;
    r.pad2 = 0u;
    let a = offsets[c];
    let b = offsets[c + 1u];
    for (var k = a; k < b; k = k + 1u) {
        let p = points[k];
        let x = p.qx;
        let y = p.qy;
        let z = p.qz;
        r.s0 = r.s0 + x;
        r.s1 = r.s1 + y;
        r.s2 = r.s2 + z;
        r.xx = r.xx + x * x;
        r.xy = r.xy + x * y;
        r.xz = r.xz + x * z;
        r.yy = r.yy + y * y;
        r.yz = r.yz + y * z;
        r.zz = r.zz + z * z;
        r.g0 = r.g0 + p.sx * p.sx;
        r.g1 = r.g1 + p.sy * p.sy;
        r.g2 = r.g2 + p.sz * p.sz;
    }
    r.n = b - a;
    sums[c] = r;
}
