//! The scene, in the project-local east-north-up frame (x east, y north, z up, metres, origin
//! on the site at its ellipsoidal base height): an analytic ground (an exactly flat disc at the
//! origin, gently rolling elsewhere), buildings with flat, gable and hip roofs, ramps,
//! embankments (triangles in a [`Bvh`]) and tree crowns (volumes of scatterers that give
//! multiple returns). The scene's planes are kept with their outlines, so tests can score
//! plane extraction against them.

use std::f64::consts::{PI, TAU};

use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use serde::Serialize;

use super::bvh::{Bvh, Primitive, Surface};
use super::config::Scene as SceneConfig;
use crate::frames::Vec3;

/// Walls and slopes reach this far below the local ground, so no gap opens where the rolling
/// ground dips under an object.
const BURY: f64 = 3.0;
/// Width of the transition from the flat disc to the rolling ground (m).
const BLEND: f64 = 60.0;

/// ASPRS classes.
pub const CLASS_GROUND: u8 = 2;
pub const CLASS_VEGETATION: u8 = 5;
pub const CLASS_BUILDING: u8 = 6;
pub const CLASS_ROAD: u8 = 11;
/// "No plane" in a return's plane field.
pub const NO_PLANE: u32 = u32::MAX;

/// A plane of the scene: unit normal n (pointing up or outward) and d with n·p = d, in the
/// local frame, and its outline (a convex polygon in the plane).
#[derive(Debug, Clone, Serialize)]
pub struct ScenePlane {
    pub id: u32,
    /// ground, roof_flat, roof_gable, roof_hip, ramp, embankment_top, embankment_side, wall.
    pub kind: &'static str,
    pub normal: [f64; 3],
    pub d: f64,
    pub outline: Vec<[f64; 3]>,
    /// Angle of the normal from the vertical (degrees).
    pub slope_deg: f64,
}

/// The analytic ground: z = g(x, y).
#[derive(Debug, Clone)]
pub struct Ground {
    amplitude: f64,
    k: [f64; 3],
    phase: [f64; 3],
    flat_radius: f64,
}

impl Ground {
    /// Height of the ground (m, local up).
    #[inline]
    pub fn height(&self, x: f64, y: f64) -> f64 {
        if self.amplitude == 0.0 {
            return 0.0;
        }
        let r = x.hypot(y);
        let w = smoothstep((r - self.flat_radius) / BLEND);
        if w == 0.0 {
            return 0.0;
        }
        let [k1, k2, k3] = self.k;
        let [p1, p2, p3] = self.phase;
        let rolling = 0.7 * (k1 * x + p1).sin() * (k2 * y + p2).cos()
            + 0.3 * (k3 * (0.6 * x - 0.8 * y) + p3).sin();
        self.amplitude * w * rolling
    }

    /// The upward unit normal, by a central difference over ±0.5 m: it only sets the intensity.
    pub fn normal(&self, x: f64, y: f64) -> Vec3 {
        let h = 0.5;
        let gx = (self.height(x + h, y) - self.height(x - h, y)) / (2.0 * h);
        let gy = (self.height(x, y + h) - self.height(x, y - h)) / (2.0 * h);
        Vec3::new(-gx, -gy, 1.0).normalize()
    }

    /// Whether (x, y) lies on the exactly flat disc.
    pub fn is_flat(&self, x: f64, y: f64) -> bool {
        self.amplitude == 0.0 || x.hypot(y) <= self.flat_radius
    }

    /// Distance along the unit vector `d` (pointing down) from `o` to the ground. The ground's
    /// slopes stay far below the beam's, so f(t) = z(t) − g(t) falls monotonically and
    /// regula falsi (Illinois) on the bracket between the ground's highest and lowest
    /// possible heights converges to 1e-9 m in a few steps.
    pub fn intersect(&self, o: &Vec3, d: &Vec3) -> Option<f64> {
        if d.z > -1e-3 {
            return None;
        }
        if self.amplitude == 0.0 {
            return Some(-o.z / d.z);
        }
        let a = self.amplitude * 1.01;
        let f = |t: f64| o.z + t * d.z - self.height(o.x + t * d.x, o.y + t * d.y);
        let (mut t0, mut t1) = ((a - o.z) / d.z, (-a - o.z) / d.z);
        if t1 <= 0.0 {
            return None;
        }
        t0 = t0.max(0.0);
        let (mut f0, mut f1) = (f(t0), f(t1));
        if f0 <= 0.0 {
            return (f0 == 0.0).then_some(t0);
        }
        let mut side = 0;
        for _ in 0..100 {
            let t = (t0 * f1 - t1 * f0) / (f1 - f0);
            let ft = f(t);
            if ft.abs() < 1e-9 || (t1 - t0).abs() < 1e-9 {
                return Some(t);
            }
            if ft > 0.0 {
                t0 = t;
                f0 = ft;
                if side == 1 {
                    f1 *= 0.5;
                }
                side = 1;
            } else {
                t1 = t;
                f1 = ft;
                if side == -1 {
                    f0 *= 0.5;
                }
                side = -1;
            }
        }
        Some((t0 + t1) / 2.0)
    }
}

fn smoothstep(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    u * u * (3.0 - 2.0 * u)
}

/// The whole scene.
#[derive(Debug, Clone)]
pub struct SceneModel {
    pub ground: Ground,
    pub bvh: Bvh,
    pub planes: Vec<ScenePlane>,
    /// Half extents east and north (m).
    pub half_size: [f64; 2],
    pub crown_density: f64,
}

/// Footprints placed so far, as circles (centre, radius), to keep objects apart. Each circle,
/// grown by half the gap, is filed under every grid cell its bounding box touches, so a
/// candidate is checked against its neighbourhood only: placing n objects costs O(n), not
/// O(n²) (10⁶ trees place in seconds).
struct Placer {
    /// Circles (x, y, r) by grid cell (i, j).
    taken: std::collections::HashMap<(i64, i64), Vec<Circle>>,
    half: [f64; 2],
}

/// A footprint: centre x, y and radius (m).
type Circle = (f64, f64, f64);

/// Edge of the placer's grid (m): about a tree's diameter.
const PLACER_CELL: f64 = 16.0;

/// Least distance between two footprints (m).
const PLACER_GAP: f64 = 2.0;

impl Placer {
    fn new(half: [f64; 2]) -> Placer {
        Placer {
            taken: std::collections::HashMap::new(),
            half,
        }
    }

    /// The grid cells under the bounding box of the circle (x, y, r).
    fn cells(x: f64, y: f64, r: f64) -> impl Iterator<Item = (i64, i64)> {
        let c = |v: f64| (v / PLACER_CELL).floor() as i64;
        let (i0, i1, j0, j1) = (c(x - r), c(x + r), c(y - r), c(y + r));
        (i0..=i1).flat_map(move |i| (j0..=j1).map(move |j| (i, j)))
    }

    /// A free spot for a circle of radius `r`, away from the flat disc (kept clear as a clean
    /// ground plane), or `None` after a few tries.
    fn place(&mut self, rng: &mut SmallRng, r: f64, keep_clear: f64) -> Option<(f64, f64)> {
        if r >= self.half[0] || r >= self.half[1] {
            return None;
        }
        let grown = r + PLACER_GAP / 2.0;
        for _ in 0..40 {
            let x = rng.random_range(-self.half[0] + r..self.half[0] - r);
            let y = rng.random_range(-self.half[1] + r..self.half[1] - r);
            if x.hypot(y) < keep_clear + r {
                continue;
            }
            // Two grown circles that overlap share a point, hence a cell.
            let free = Self::cells(x, y, grown).all(|cell| {
                self.taken.get(&cell).is_none_or(|list| {
                    list.iter()
                        .all(|&(a, b, q)| (x - a).hypot(y - b) > q + r + PLACER_GAP)
                })
            });
            if free {
                for cell in Self::cells(x, y, grown) {
                    self.taken.entry(cell).or_default().push((x, y, r));
                }
                return Some((x, y));
            }
        }
        None
    }
}

/// Collects triangles and planes.
struct Builder {
    prims: Vec<Primitive>,
    planes: Vec<ScenePlane>,
}

impl Builder {
    /// A planar convex polygon (counter-clockwise seen from the side its normal points to) as
    /// a triangle fan, with its plane recorded.
    fn polygon(&mut self, kind: &'static str, pts: &[Vec3], class: u8, reflectance: f64) {
        let normal = (pts[1] - pts[0]).cross(&(pts[2] - pts[0])).normalize();
        let id = self.planes.len() as u32;
        let centroid = pts.iter().fold(Vec3::zeros(), |a, p| a + p) / pts.len() as f64;
        self.planes.push(ScenePlane {
            id,
            kind,
            normal: normal.into(),
            d: normal.dot(&centroid),
            outline: pts.iter().map(|p| (*p).into()).collect(),
            slope_deg: normal.z.abs().min(1.0).acos().to_degrees(),
        });
        let surface = Surface {
            plane: id,
            class,
            reflectance,
        };
        for k in 1..pts.len() - 1 {
            let (e1, e2) = (pts[k] - pts[0], pts[k + 1] - pts[0]);
            self.prims.push(Primitive::Triangle {
                v0: pts[0],
                e1,
                e2,
                normal,
                surface,
            });
        }
    }
}

/// Maps a footprint's local (along, across, up) coordinates to the frame.
struct Frame2 {
    c: Vec3,
    a: Vec3,
    b: Vec3,
}

impl Frame2 {
    fn at(&self, u: f64, v: f64, z: f64) -> Vec3 {
        Vec3::new(
            self.c.x + u * self.a.x + v * self.b.x,
            self.c.y + u * self.a.y + v * self.b.y,
            z,
        )
    }
}

impl SceneModel {
    /// Builds the scene from its configuration, deterministically from `seed`.
    pub fn generate(cfg: &SceneConfig, size: [f64; 2], seed: u64) -> SceneModel {
        let mut rng = SmallRng::seed_from_u64(seed ^ 0x5CE1E);
        let k = TAU / cfg.rolling_wavelength_m;
        let ground = Ground {
            amplitude: cfg.rolling_amplitude_m,
            k: [k, k * 0.83, k * 1.37],
            phase: [
                rng.random_range(0.0..TAU),
                rng.random_range(0.0..TAU),
                rng.random_range(0.0..TAU),
            ],
            flat_radius: cfg.flat_radius_m,
        };
        let half = [size[0] / 2.0, size[1] / 2.0];
        let mut b = Builder {
            prims: Vec::new(),
            planes: Vec::new(),
        };
        // Plane 0: the flat disc of ground (a 24-gon inscribed in it).
        if cfg.flat_radius_m > 0.0 {
            let r = cfg.flat_radius_m * (PI / 24.0).cos();
            b.planes.push(ScenePlane {
                id: 0,
                kind: "ground",
                normal: [0.0, 0.0, 1.0],
                d: 0.0,
                outline: (0..24)
                    .map(|i| {
                        let a = i as f64 * TAU / 24.0;
                        [r * a.cos(), r * a.sin(), 0.0]
                    })
                    .collect(),
                slope_deg: 0.0,
            });
        }
        let mut placer = Placer::new(half);
        let clear = cfg.flat_radius_m + 10.0;
        for i in 0..cfg.buildings {
            let length: f64 = rng.random_range(12.0..36.0);
            let width = rng.random_range(8.0..(length / 1.2).min(20.0));
            let Some((x, y)) = placer.place(&mut rng, 0.5 * length.hypot(width), clear) else {
                continue;
            };
            let o = rng.random_range(0.0..PI);
            let slope = rng
                .random_range(cfg.roof_slope_deg[0]..=cfg.roof_slope_deg[1])
                .to_radians();
            let eave = rng.random_range(4.0..12.0);
            building(&mut b, &ground, x, y, o, length, width, eave, slope, i % 3);
        }
        for _ in 0..cfg.ramps {
            let (l, w): (f64, f64) = (rng.random_range(25.0..50.0), rng.random_range(6.0..12.0));
            let Some((x, y)) = placer.place(&mut rng, 0.5 * l.hypot(w), clear) else {
                continue;
            };
            let o = rng.random_range(0.0..TAU);
            let slope = rng.random_range(5.0f64..12.0).to_radians();
            ramp(&mut b, &ground, x, y, o, l, w, slope);
        }
        for _ in 0..cfg.embankments {
            let l: f64 = rng.random_range(60.0..140.0);
            let (h, top): (f64, f64) = (rng.random_range(2.0..5.0), rng.random_range(6.0..10.0));
            let side = rng.random_range(15.0f64..35.0).to_radians();
            let w = top + 2.0 * (h + BURY) / side.tan();
            let Some((x, y)) = placer.place(&mut rng, 0.5 * l.hypot(w), clear) else {
                continue;
            };
            let o = rng.random_range(0.0..PI);
            embankment(&mut b, &ground, x, y, o, l, top, h, side);
        }
        for _ in 0..cfg.trees {
            let r = rng.random_range(2.0..5.0);
            let Some((x, y)) = placer.place(&mut rng, r, clear) else {
                continue;
            };
            let trunk = rng.random_range(2.0..7.0);
            b.prims.push(Primitive::Crown {
                centre: Vec3::new(x, y, ground.height(x, y) + trunk + r),
                radius: r,
            });
        }
        SceneModel {
            ground,
            bvh: Bvh::build(b.prims),
            planes: b.planes,
            half_size: half,
            crown_density: cfg.crown_density_per_m,
        }
    }
}

/// Walls of a footprint (four corners counter-clockwise, at the eave) from below the ground.
fn walls(b: &mut Builder, corners: &[Vec3; 4], bottom: f64) {
    for k in 0..4 {
        let (p, q) = (corners[k], corners[(k + 1) % 4]);
        let (pb, qb) = (Vec3::new(p.x, p.y, bottom), Vec3::new(q.x, q.y, bottom));
        b.polygon("wall", &[pb, qb, q, p], CLASS_BUILDING, 0.4);
    }
}

/// A building: `kind` 0 flat, 1 gable (ridge along the length), 2 hip.
#[allow(clippy::too_many_arguments)]
fn building(
    b: &mut Builder,
    ground: &Ground,
    x: f64,
    y: f64,
    o: f64,
    length: f64,
    width: f64,
    eave: f64,
    slope: f64,
    kind: usize,
) {
    let f = Frame2 {
        c: Vec3::new(x, y, 0.0),
        a: Vec3::new(o.cos(), o.sin(), 0.0),
        b: Vec3::new(-o.sin(), o.cos(), 0.0),
    };
    let (hl, hw) = (length / 2.0, width / 2.0);
    let lowest = [(-hl, -hw), (hl, -hw), (hl, hw), (-hl, hw)]
        .iter()
        .map(|&(u, v)| {
            let p = f.at(u, v, 0.0);
            ground.height(p.x, p.y)
        })
        .fold(f64::INFINITY, f64::min);
    let base = ground.height(x, y);
    let ze = base + eave;
    let c = [
        f.at(-hl, -hw, ze),
        f.at(hl, -hw, ze),
        f.at(hl, hw, ze),
        f.at(-hl, hw, ze),
    ];
    let bottom = lowest - BURY;
    let zr = ze + hw * slope.tan();
    match kind {
        0 => {
            walls(b, &c, bottom);
            b.polygon("roof_flat", &c, CLASS_BUILDING, 0.3);
        }
        1 => {
            // Side walls to the eave, gable ends up to the ridge.
            for (p, q) in [(c[0], c[1]), (c[2], c[3])] {
                let (pb, qb) = (Vec3::new(p.x, p.y, bottom), Vec3::new(q.x, q.y, bottom));
                b.polygon("wall", &[pb, qb, q, p], CLASS_BUILDING, 0.4);
            }
            let r0 = f.at(-hl, 0.0, zr);
            let r1 = f.at(hl, 0.0, zr);
            for (p, q, r) in [(c[1], c[2], r1), (c[3], c[0], r0)] {
                let (pb, qb) = (Vec3::new(p.x, p.y, bottom), Vec3::new(q.x, q.y, bottom));
                b.polygon("wall", &[pb, qb, q, r, p], CLASS_BUILDING, 0.4);
            }
            b.polygon("roof_gable", &[c[0], c[1], r1, r0], CLASS_BUILDING, 0.3);
            b.polygon("roof_gable", &[c[2], c[3], r0, r1], CLASS_BUILDING, 0.3);
        }
        _ => {
            walls(b, &c, bottom);
            let inset = hw.min(hl);
            let r0 = f.at(-hl + inset, 0.0, zr);
            let r1 = f.at(hl - inset, 0.0, zr);
            b.polygon("roof_hip", &[c[0], c[1], r1, r0], CLASS_BUILDING, 0.3);
            b.polygon("roof_hip", &[c[2], c[3], r0, r1], CLASS_BUILDING, 0.3);
            b.polygon("roof_hip", &[c[1], c[2], r1], CLASS_BUILDING, 0.3);
            b.polygon("roof_hip", &[c[3], c[0], r0], CLASS_BUILDING, 0.3);
        }
    }
}

/// A ramp rising along its length from the ground at one end.
#[allow(clippy::too_many_arguments)]
fn ramp(b: &mut Builder, ground: &Ground, x: f64, y: f64, o: f64, l: f64, w: f64, slope: f64) {
    let f = Frame2 {
        c: Vec3::new(x, y, 0.0),
        a: Vec3::new(o.cos(), o.sin(), 0.0),
        b: Vec3::new(-o.sin(), o.cos(), 0.0),
    };
    let (hl, hw) = (l / 2.0, w / 2.0);
    let low_end = f.at(-hl, 0.0, 0.0);
    let z0 = ground.height(low_end.x, low_end.y) - 0.3;
    let z1 = z0 + l * slope.tan();
    let bottom = z0 - 2.0 * ground.amplitude - BURY;
    let top = [
        f.at(-hl, -hw, z0),
        f.at(hl, -hw, z1),
        f.at(hl, hw, z1),
        f.at(-hl, hw, z0),
    ];
    b.polygon("ramp", &top, CLASS_ROAD, 0.25);
    let down = |p: Vec3| Vec3::new(p.x, p.y, bottom);
    b.polygon(
        "wall",
        &[down(top[0]), down(top[1]), top[1], top[0]],
        CLASS_ROAD,
        0.3,
    );
    b.polygon(
        "wall",
        &[down(top[2]), down(top[3]), top[3], top[2]],
        CLASS_ROAD,
        0.3,
    );
    b.polygon(
        "wall",
        &[down(top[1]), down(top[2]), top[2], top[1]],
        CLASS_ROAD,
        0.3,
    );
}

/// A straight embankment: flat top, two side slopes reaching below the ground, vertical ends.
#[allow(clippy::too_many_arguments)]
fn embankment(
    b: &mut Builder,
    ground: &Ground,
    x: f64,
    y: f64,
    o: f64,
    l: f64,
    top: f64,
    h: f64,
    side: f64,
) {
    let f = Frame2 {
        c: Vec3::new(x, y, 0.0),
        a: Vec3::new(o.cos(), o.sin(), 0.0),
        b: Vec3::new(-o.sin(), o.cos(), 0.0),
    };
    let hl = l / 2.0;
    let zt = ground.height(x, y) + h;
    let zb = zt - h - 2.0 * ground.amplitude - BURY;
    let ht = top / 2.0;
    let hb = ht + (zt - zb) / side.tan();
    let t = [
        f.at(-hl, -ht, zt),
        f.at(hl, -ht, zt),
        f.at(hl, ht, zt),
        f.at(-hl, ht, zt),
    ];
    let s = [
        f.at(-hl, -hb, zb),
        f.at(hl, -hb, zb),
        f.at(hl, hb, zb),
        f.at(-hl, hb, zb),
    ];
    b.polygon("embankment_top", &t, CLASS_GROUND, 0.3);
    b.polygon(
        "embankment_side",
        &[s[0], s[1], t[1], t[0]],
        CLASS_GROUND,
        0.3,
    );
    b.polygon(
        "embankment_side",
        &[s[2], s[3], t[3], t[2]],
        CLASS_GROUND,
        0.3,
    );
    b.polygon("wall", &[s[1], s[2], t[2], t[1]], CLASS_GROUND, 0.3);
    b.polygon("wall", &[s[3], s[0], t[0], t[3]], CLASS_GROUND, 0.3);
}

/// One return of a pulse as the simulator cast it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CastReturn {
    /// Distance from the beam origin (m).
    pub t: f64,
    pub class: u8,
    pub plane: u32,
    /// Intensity scale: reflectance × |cos incidence| (0..1).
    pub strength: f64,
}

impl SceneModel {
    /// Casts the ray `o + t·d` (local frame, d unit, downward) and pushes its returns, first to
    /// last, into `out` (cleared first): scatterers in crowns give partial returns (a Poisson
    /// process of `crown_density` hits per metre), a solid surface ends the ray. At most
    /// `max_returns`, two returns at least `min_sep` apart; the solid one is always kept last.
    pub fn cast(
        &self,
        o: &Vec3,
        d: &Vec3,
        max_returns: usize,
        min_sep: f64,
        rng: &mut SmallRng,
        out: &mut Vec<CastReturn>,
    ) {
        out.clear();
        let t_ground = self.ground.intersect(o, d).unwrap_or(f64::INFINITY);
        let mut t_min = 1e-6;
        loop {
            let hit = self.bvh.nearest(o, d, t_min, t_ground);
            let solid = match hit {
                None => {
                    if t_ground.is_finite() {
                        let p = o + d * t_ground;
                        let n = self.ground.normal(p.x, p.y);
                        let plane = if self.ground.is_flat(p.x, p.y) && !self.planes.is_empty() {
                            0
                        } else {
                            NO_PLANE
                        };
                        Some(CastReturn {
                            t: t_ground,
                            class: CLASS_GROUND,
                            plane,
                            strength: 0.35 * n.dot(d).abs(),
                        })
                    } else {
                        None
                    }
                }
                Some(h) => match self.bvh.prims[h.prim] {
                    Primitive::Triangle {
                        normal, surface, ..
                    } => Some(CastReturn {
                        t: h.t,
                        class: surface.class,
                        plane: surface.plane,
                        strength: surface.reflectance * normal.dot(d).abs(),
                    }),
                    Primitive::Crown { .. } => {
                        if self.crown_density > 0.0 {
                            let mut t = h.t;
                            loop {
                                let u: f64 = rng.random::<f64>().max(1e-300);
                                t += -u.ln() / self.crown_density;
                                if t >= h.t_exit || out.len() + 1 >= max_returns {
                                    break;
                                }
                                if out.last().is_none_or(|r| t - r.t >= min_sep) {
                                    out.push(CastReturn {
                                        t,
                                        class: CLASS_VEGETATION,
                                        plane: NO_PLANE,
                                        strength: 0.25 * rng.random_range(0.3..1.0),
                                    });
                                }
                            }
                        }
                        t_min = h.t_exit + 1e-6;
                        continue;
                    }
                },
            };
            if let Some(s) = solid {
                while out.last().is_some_and(|r| s.t - r.t < min_sep) {
                    out.pop();
                }
                out.push(s);
            }
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The all-pairs placement the grid replaced, draw for draw.
    fn place_all_pairs(
        rng: &mut SmallRng,
        taken: &[Circle],
        half: [f64; 2],
        r: f64,
        keep_clear: f64,
    ) -> Option<(f64, f64)> {
        if r >= half[0] || r >= half[1] {
            return None;
        }
        for _ in 0..40 {
            let x = rng.random_range(-half[0] + r..half[0] - r);
            let y = rng.random_range(-half[1] + r..half[1] - r);
            if x.hypot(y) < keep_clear + r {
                continue;
            }
            if taken
                .iter()
                .all(|&(a, b, q)| (x - a).hypot(y - b) > q + r + 2.0)
            {
                return Some((x, y));
            }
        }
        None
    }

    #[test]
    fn the_placer_grid_decides_as_the_all_pairs_check() {
        let half = [400.0, 300.0];
        let mut rng = SmallRng::seed_from_u64(7);
        let mut placer = Placer::new(half);
        let mut taken: Vec<Circle> = Vec::new();
        let (mut placed, mut refused) = (0, 0);
        for k in 0..4000 {
            let r = if k % 10 == 0 {
                rng.random_range(8.0..75.0)
            } else {
                rng.random_range(2.0..5.0)
            };
            let mut twin = rng.clone();
            let got = placer.place(&mut rng, r, 30.0);
            assert_eq!(
                got,
                place_all_pairs(&mut twin, &taken, half, r, 30.0),
                "{k}"
            );
            match got {
                Some((x, y)) => {
                    taken.push((x, y, r));
                    placed += 1;
                }
                None => refused += 1,
            }
        }
        // Both outcomes were exercised: the site filled up.
        assert!(placed > 500 && refused > 500, "{placed} {refused}");
    }

    #[test]
    fn ground_intersection_lies_on_the_ground() {
        let cfg = SceneConfig::default();
        let s = SceneModel::generate(&cfg, [900.0, 900.0], 3);
        let o = Vec3::new(-300.0, 250.0, 700.0);
        for k in 0..50 {
            let a = (k as f64 - 25.0) * 0.02;
            let d = Vec3::new(a.sin(), 0.1 * a, -a.cos()).normalize();
            let t = s.ground.intersect(&o, &d).unwrap();
            let p = o + d * t;
            assert!((p.z - s.ground.height(p.x, p.y)).abs() < 1e-8, "{k}");
        }
    }

    #[test]
    fn roofs_have_the_requested_slopes_and_planes_their_points() {
        let cfg = SceneConfig::default();
        let s = SceneModel::generate(&cfg, [900.0, 900.0], 5);
        let roofs: Vec<_> = s
            .planes
            .iter()
            .filter(|p| p.kind == "roof_gable" || p.kind == "roof_hip")
            .collect();
        assert!(roofs.len() > 10);
        for p in &roofs {
            assert!(
                p.slope_deg > 4.999 && p.slope_deg < 45.001,
                "{}",
                p.slope_deg
            );
            let n = Vec3::from(p.normal);
            assert!(n.z > 0.0, "roof normals point up");
            for v in &p.outline {
                assert!((n.dot(&Vec3::from(*v)) - p.d).abs() < 1e-9);
            }
        }
        // A vertical ray onto a roof centroid returns that roof's plane.
        let mut rng = SmallRng::seed_from_u64(1);
        let mut out = Vec::new();
        let p = roofs[0];
        let c = p
            .outline
            .iter()
            .fold(Vec3::zeros(), |a, v| a + Vec3::from(*v))
            / p.outline.len() as f64;
        s.cast(
            &(c + Vec3::new(0.0, 0.0, 500.0)),
            &Vec3::new(0.0, 0.0, -1.0),
            5,
            1.5,
            &mut rng,
            &mut out,
        );
        assert_eq!(out.last().unwrap().plane, p.id);
        assert!((out.last().unwrap().t - 500.0).abs() < 1e-9);
    }
}
