// Shared by the kernels that need them (WGSL has no include): the host prepends this file to
// each kernel's source (`gpu::KERNELS`). CPU twin: `src/gpu/twin_math.rs`.

const PIO2_HI: f32 = 1.5703125;
const PIO2_LO: f32 = 4.8382679e-4;
const TWO_OVER_PI: f32 = 0.63661977; // 2/π, f32::consts::FRAC_2_PI

// (sin x, cos x): Cody–Waite reduction to |r| ≤ π/4, Taylor to r⁹ / r¹⁰, then the quadrant.
fn sincos(x: f32) -> vec2<f32> {
    let q = round(x * TWO_OVER_PI);
    let r = (x - q * PIO2_HI) - q * PIO2_LO;
    let r2 = r * r;
    let s = r + r * r2 * (-1.6666667e-1 + r2 * (8.3333333e-3 + r2 * (-1.984127e-4 + r2 * 2.7557319e-6)));
    let c = 1.0 + r2 * (-0.5 + r2 * (4.1666668e-2 + r2 * (-1.3888889e-3 + r2 * (2.4801587e-5 + r2 * -2.7557319e-7))));
    let quadrant = i32(q) & 3;
    if quadrant == 0 {
        return vec2<f32>(s, c);
    } else if quadrant == 1 {
        return vec2<f32>(c, -s);
    } else if quadrant == 2 {
        return vec2<f32>(-s, -c);
    }
    return vec2<f32>(-c, s);
}

// (sin δ, cos δ − 1) without cancellation.
fn sin_cosm1(d: f32) -> vec2<f32> {
    let h = sincos(0.5 * d);
    return vec2<f32>(2.0 * h.x * h.y, -2.0 * h.x * h.x);
}

fn cross3(a: vec3<f32>, b: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
}
