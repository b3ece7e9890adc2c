//! A bounding volume hierarchy over the scene's triangles and tree crowns, for nearest-hit ray
//! casting. Written by hand: the scene is static, small (thousands of primitives) and needs
//! only "nearest hit along a ray", so a median-split BVH of a hundred lines does the job without
//! pulling in a geometry stack. Built once; queried concurrently (it is immutable).

use crate::frames::Vec3;

/// What a primitive is made of, for returns and classes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Surface {
    /// Index into the scene's planes, or `u32::MAX` for none (vegetation).
    pub plane: u32,
    /// ASPRS class of its points.
    pub class: u8,
    /// Diffuse reflectance 0..1 (for intensity).
    pub reflectance: f64,
}

/// A primitive the rays can hit.
#[derive(Debug, Clone, Copy)]
pub enum Primitive {
    /// A solid triangle (vertex, two edges, unit normal).
    Triangle {
        v0: Vec3,
        e1: Vec3,
        e2: Vec3,
        normal: Vec3,
        surface: Surface,
    },
    /// A tree crown: a sphere of scatterers the beam partly passes through.
    Crown { centre: Vec3, radius: f64 },
}

impl Primitive {
    fn bounds(&self) -> (Vec3, Vec3) {
        match *self {
            Primitive::Triangle { v0, e1, e2, .. } => {
                let (a, b) = (v0 + e1, v0 + e2);
                (v0.inf(&a).inf(&b), v0.sup(&a).sup(&b))
            }
            Primitive::Crown { centre, radius } => {
                let r = Vec3::repeat(radius);
                (centre - r, centre + r)
            }
        }
    }

    /// Entry distance along the ray (and exit distance for a crown) when hit beyond `t_min`.
    #[inline]
    fn intersect(&self, o: &Vec3, d: &Vec3, t_min: f64) -> Option<(f64, f64)> {
        match *self {
            Primitive::Triangle { v0, e1, e2, .. } => {
                // Möller–Trumbore.
                let p = d.cross(&e2);
                let det = e1.dot(&p);
                if det.abs() < 1e-14 {
                    return None;
                }
                let inv = 1.0 / det;
                let s = o - v0;
                let u = s.dot(&p) * inv;
                if !(0.0..=1.0).contains(&u) {
                    return None;
                }
                let q = s.cross(&e1);
                let v = d.dot(&q) * inv;
                if v < 0.0 || u + v > 1.0 {
                    return None;
                }
                let t = e2.dot(&q) * inv;
                (t > t_min).then_some((t, t))
            }
            Primitive::Crown { centre, radius } => {
                let oc = o - centre;
                let b = oc.dot(d);
                let c = oc.dot(&oc) - radius * radius;
                let disc = b * b - c;
                if disc <= 0.0 {
                    return None;
                }
                let s = disc.sqrt();
                let (t0, t1) = (-b - s, -b + s);
                (t0 > t_min).then_some((t0, t1))
            }
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Node {
    min: Vec3,
    max: Vec3,
    /// Leaf: first primitive and count; inner: left child index (right = left + 1), count 0.
    first: u32,
    count: u32,
}

/// The hierarchy; primitives are reordered so each leaf holds a contiguous run.
#[derive(Debug, Clone)]
pub struct Bvh {
    nodes: Vec<Node>,
    pub prims: Vec<Primitive>,
}

/// The nearest hit: primitive index, entry and exit distance.
#[derive(Debug, Clone, Copy)]
pub struct Hit {
    pub prim: usize,
    pub t: f64,
    pub t_exit: f64,
}

const LEAF: usize = 4;

impl Bvh {
    pub fn build(mut prims: Vec<Primitive>) -> Bvh {
        let mut nodes = Vec::with_capacity(2 * prims.len() / LEAF + 1);
        let bounds: Vec<(Vec3, Vec3)> = prims.iter().map(Primitive::bounds).collect();
        let mut order: Vec<usize> = (0..prims.len()).collect();
        nodes.push(Node {
            min: Vec3::zeros(),
            max: Vec3::zeros(),
            first: 0,
            count: 0,
        });
        Self::split(&mut nodes, 0, &bounds, &mut order, 0);
        prims = order.iter().map(|&i| prims[i]).collect();
        Bvh { nodes, prims }
    }

    fn split(
        nodes: &mut Vec<Node>,
        at: usize,
        bounds: &[(Vec3, Vec3)],
        order: &mut [usize],
        first: usize,
    ) {
        let (mut lo, mut hi) = (Vec3::repeat(f64::INFINITY), Vec3::repeat(f64::NEG_INFINITY));
        for &i in order.iter() {
            lo = lo.inf(&bounds[i].0);
            hi = hi.sup(&bounds[i].1);
        }
        nodes[at].min = lo;
        nodes[at].max = hi;
        if order.len() <= LEAF {
            nodes[at].first = first as u32;
            nodes[at].count = order.len() as u32;
            return;
        }
        let centre = |i: usize| (bounds[i].0 + bounds[i].1) * 0.5;
        let ext = hi - lo;
        let axis = if ext.x >= ext.y && ext.x >= ext.z {
            0
        } else if ext.y >= ext.z {
            1
        } else {
            2
        };
        let mid = order.len() / 2;
        order.select_nth_unstable_by(mid, |&a, &b| centre(a)[axis].total_cmp(&centre(b)[axis]));
        let left = nodes.len();
        let blank = nodes[at];
        nodes.push(blank);
        nodes.push(blank);
        nodes[at].first = left as u32;
        nodes[at].count = 0;
        let (l, r) = order.split_at_mut(mid);
        Self::split(nodes, left, bounds, l, first);
        Self::split(nodes, left + 1, bounds, r, first + mid);
    }

    /// The nearest primitive the ray `o + t·d` (d a unit vector) enters beyond `t_min`.
    pub fn nearest(&self, o: &Vec3, d: &Vec3, t_min: f64, t_max: f64) -> Option<Hit> {
        if self.prims.is_empty() {
            return None;
        }
        // A zero component becomes tiny, so a ray lying in a box face gives no 0·∞ = NaN.
        let nz = |v: f64| if v == 0.0 { 1e-300 } else { v };
        let inv = Vec3::new(1.0 / nz(d.x), 1.0 / nz(d.y), 1.0 / nz(d.z));
        let mut best: Option<Hit> = None;
        let mut t_best = t_max;
        let mut stack = [0u32; 64];
        let mut sp = 1;
        while sp > 0 {
            sp -= 1;
            let node = &self.nodes[stack[sp] as usize];
            if !slab(&node.min, &node.max, o, &inv, t_best) {
                continue;
            }
            if node.count > 0 {
                let a = node.first as usize;
                for (k, p) in self.prims[a..a + node.count as usize].iter().enumerate() {
                    if let Some((t, t_exit)) = p.intersect(o, d, t_min)
                        && t < t_best
                    {
                        t_best = t;
                        best = Some(Hit {
                            prim: a + k,
                            t,
                            t_exit,
                        });
                    }
                }
            } else if sp + 2 <= stack.len() {
                stack[sp] = node.first;
                stack[sp + 1] = node.first + 1;
                sp += 2;
            }
        }
        best
    }
}

/// Does the ray meet the box before `t_max`?
#[inline]
fn slab(min: &Vec3, max: &Vec3, o: &Vec3, inv: &Vec3, t_max: f64) -> bool {
    let mut t0 = 0.0f64;
    let mut t1 = t_max;
    for k in 0..3 {
        let a = (min[k] - o[k]) * inv[k];
        let b = (max[k] - o[k]) * inv[k];
        let (a, b) = if a < b { (a, b) } else { (b, a) };
        t0 = t0.max(a);
        t1 = t1.min(b);
    }
    t0 <= t1
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tri(v0: Vec3, a: Vec3, b: Vec3) -> Primitive {
        let (e1, e2) = (a - v0, b - v0);
        Primitive::Triangle {
            v0,
            e1,
            e2,
            normal: e1.cross(&e2).normalize(),
            surface: Surface {
                plane: 0,
                class: 6,
                reflectance: 0.5,
            },
        }
    }

    #[test]
    fn nearest_hit_equals_brute_force() {
        // A grid of horizontal triangles at varied heights.
        let mut prims = Vec::new();
        for i in 0..30 {
            for j in 0..30 {
                let z = ((i * 7 + j * 3) % 11) as f64;
                let v0 = Vec3::new(i as f64 * 2.0, j as f64 * 2.0, z);
                prims.push(tri(
                    v0,
                    v0 + Vec3::new(3.0, 0.0, 0.5),
                    v0 + Vec3::new(0.0, 3.0, 0.2),
                ));
            }
        }
        prims.push(Primitive::Crown {
            centre: Vec3::new(20.0, 20.0, 15.0),
            radius: 4.0,
        });
        let bvh = Bvh::build(prims.clone());
        for k in 0..500 {
            let o = Vec3::new((k % 29) as f64 * 2.1, (k / 17) as f64 * 1.9, 100.0);
            let d = Vec3::new(0.1 * ((k % 7) as f64 - 3.0), 0.05, -1.0).normalize();
            let brute = prims
                .iter()
                .filter_map(|p| p.intersect(&o, &d, 0.0).map(|h| h.0))
                .fold(f64::INFINITY, f64::min);
            let got = bvh
                .nearest(&o, &d, 0.0, f64::INFINITY)
                .map_or(f64::INFINITY, |h| h.t);
            assert_eq!(got, brute, "ray {k}");
        }
    }
}
