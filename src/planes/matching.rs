//! Correspondence across strips (ADJUSTMENT.md §2): patches of different strips that agree in
//! normal, offset and ground cells become one tie plane; control planes from file, attached to
//! tie planes and to the patches no other strip sees (control patches); and the diversity of
//! the planes per block and strip pair against the §6 determinability table.
//!
//! A control patch is one strip's plane on a surveyed plane where no other strip's patch links
//! to it: outside the overlap a strip sees most of its faces alone, and an edge strip may share
//! only flat ground with its neighbour, so that without them a sloped control plane in its
//! single coverage would leave its horizontal position to the prior (TerraMatch likewise ties
//! one strip to a control surface).

use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::Path;

use serde_json::{Value, json};

use super::StripPoints;
use super::along_time::{StripYield, WINDOW_S, yield_along_time};
use super::extract::{Moments, Patch, PlaneFit};
use crate::{Error, Result, crs};

/// How far apart (m) the planes on one control plane without an outline may lie before
/// `rigor planes` warns: farther than a large roof.
const UNOUTLINED_SPREAD_M: f64 = 100.0;

/// Tolerances of the correspondence.
#[derive(Debug, Clone)]
pub struct MatchConfig {
    /// Normals of corresponding patches agree within this angle (deg)...
    pub angle_deg: f64,
    /// ...their planes within this distance along the normal at the overlap (m; strips still
    /// carry their systematic errors, so a few dm) on a horizontal face...
    pub offset_m: f64,
    /// ...and, on a sloped one, what a horizontal displacement of this size between the strips
    /// adds along its normal (m; a face of slope θ moves by shift · sin θ, so the tolerance is
    /// offset · cos θ + shift · sin θ): before the adjustment strips disagree horizontally by
    /// the angular errors times the range, about 0.9 m for 0.05° at 1000 m above ground...
    pub shift_m: f64,
    /// ...and they share at least this many ground cells.
    pub min_shared_cells: usize,
    /// Points kept per tie plane and strip, evenly subsampled.
    pub cap: usize,
    /// Planes flatter than this count as horizontal (deg).
    pub horizontal_deg: f64,
}

impl Default for MatchConfig {
    fn default() -> Self {
        MatchConfig {
            angle_deg: 3.0,
            offset_m: 0.3,
            shift_m: 1.0,
            min_shared_cells: 2,
            cap: 300,
            horizontal_deg: 5.0,
        }
    }
}

/// What matching keeps of a strip once its points are gone.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct StripInfo {
    pub name: String,
    /// Points in the strip's LAS.
    pub points: usize,
    /// Unit horizontal direction of the point cloud's long axis ([`flight_direction`]).
    pub flight_dir: [f64; 2],
    /// Its points' GPS time span (s), when they have times.
    pub span: Option<(f64, f64)>,
}

impl StripInfo {
    pub fn of(strip: &StripPoints) -> StripInfo {
        StripInfo {
            name: strip.name.clone(),
            points: strip.xyz.len(),
            flight_dir: flight_direction(&strip.xyz),
            span: strip.time_span(),
        }
    }
}

/// The plane of the union of patches (disjoint point sets), from their sums.
fn merged_fit<'a>(patches: impl IntoIterator<Item = &'a Patch>) -> Option<PlaneFit> {
    let mut it = patches.into_iter().peekable();
    let r = it.peek()?.fit.centroid;
    let mut m = Moments::default();
    for p in it {
        let c = p.fit.centroid;
        m.merge(&p.moments.about([c[0] - r[0], c[1] - r[1], c[2] - r[2]]));
    }
    m.fit(r)
}

/// One strip's part of a tie plane.
#[derive(Debug, Clone)]
pub struct Member {
    pub strip: usize,
    /// Indices of the patches of that strip that were merged.
    pub patches: Vec<usize>,
    /// The strip's own fit over all its points of this plane (local frame).
    pub fit: PlaneFit,
    pub point_count: usize,
    /// Evenly subsampled point indices into the strip's LAS (0-based), at most `cap`.
    pub sample: Vec<u32>,
}

/// A plane seen by two or more strips.
#[derive(Debug, Clone)]
pub struct TiePlane {
    /// The fit over all the members' points (local frame).
    pub fit: PlaneFit,
    pub members: Vec<Member>,
    /// Control planes that coincide with it (index into the control list).
    pub control: Vec<usize>,
}

/// A surveyed plane: n·p = d in the output CRS, over its outline when the project gives one.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlPlane {
    pub id: String,
    pub normal: [f64; 3],
    pub d: f64,
    pub sigma_d: f64,
    /// The surveyed facet's outline, x and y in the output CRS (vertices in order; empty: the
    /// plane is taken as infinite).
    pub outline: Vec<[f64; 2]>,
}

/// Counts of plane kinds: horizontal, sloped (≥ 5°) with normals along the flight direction,
/// sloped with normals across it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct Diversity {
    pub horizontal: usize,
    pub slope_along: usize,
    pub slope_across: usize,
}

/// Everything `rigor planes` found in a block.
#[derive(Debug, Clone)]
pub struct BlockPlanes {
    pub origin: [f64; 3],
    pub strip_names: Vec<String>,
    /// Flight direction per strip (unit, horizontal), from the point cloud's long axis unless
    /// [`BlockPlanes::set_flight_direction`] gave the trajectory's.
    pub flight_dir: Vec<[f64; 2]>,
    /// Per strip, where its flight direction came from: "points" or "trajectory".
    pub flight_dir_source: Vec<&'static str>,
    pub patches_per_strip: Vec<usize>,
    pub ties: Vec<TiePlane>,
    /// One strip's patches on a control plane that no other strip's patch links to (one
    /// member each; planes.json `control_patches`, ids after the tie planes').
    pub control_patches: Vec<TiePlane>,
    pub controls: Vec<ControlPlane>,
    pub cap: usize,
    pub horizontal_deg: f64,
    /// Per strip, the yield along time ([`BlockPlanes::set_patch_times`]; empty until then).
    pub along_time: Vec<StripYield>,
}

fn dot3(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn angle_deg(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    dot3(a, b).abs().min(1.0).acos().to_degrees()
}

/// Distance between two near-parallel planes along their mean normal, at the horizontal point
/// `o` (both planes are non-vertical: the extraction keeps slopes ≤ 60°).
fn offset_at(a: &PlaneFit, b: &PlaneFit, o: [f64; 2]) -> f64 {
    let z = |f: &PlaneFit| {
        let n = f.normal;
        let d = dot3(&n, &f.centroid);
        (d - n[0] * o[0] - n[1] * o[1]) / n[2]
    };
    (z(a) - z(b)).abs() * 0.5 * (a.normal[2] + b.normal[2])
}

/// How far apart along the normal two strips' patches of one face may be: the vertical
/// tolerance projected on the normal plus the horizontal one ([`MatchConfig::shift_m`]).
fn offset_tolerance(a: &PlaneFit, b: &PlaneFit, cfg: &MatchConfig) -> f64 {
    tolerance_at(0.5 * (a.normal[2] + b.normal[2]), cfg)
}

/// The offset tolerance on a face whose normal has vertical component `cos` (cos θ, θ the
/// slope): offset · cos θ + shift · sin θ.
fn tolerance_at(cos: f64, cfg: &MatchConfig) -> f64 {
    let cos = cos.abs().min(1.0);
    cfg.offset_m * cos + cfg.shift_m * (1.0 - cos * cos).sqrt()
}

/// A strip's flight direction from its trajectory: the positions over `span` (s; the whole
/// trajectory when `None`) projected into the output CRS (`crs`, UTM; an automatic zone is
/// resolved as georeferencing does), and the axial mean of their track directions weighted by
/// the distance flown (angles doubled, so a line flown either way, or out and back, has one
/// axis). `None` under 10 m flown, with fewer than 2 positions, for ECEF, or when no direction
/// dominates (a circle): the caller then falls back to [`flight_direction`].
pub fn trajectory_direction(
    trajectory: &crate::trajectory::Trajectory,
    crs: crate::crs::Crs,
    span: Option<(f64, f64)>,
) -> Option<[f64; 2]> {
    let crs::Crs::Utm(zone) = crate::georef::pipeline::resolve_crs(crs, trajectory, span) else {
        return None;
    };
    let (a, b) = span.unwrap_or_else(|| trajectory.span());
    let inside: Vec<usize> = (0..trajectory.len())
        .filter(|&i| (a..=b).contains(&trajectory.time[i]))
        .collect();
    let step = (inside.len() / 5000).max(1);
    let xy: Vec<[f64; 2]> = inside
        .iter()
        .step_by(step)
        .map(|&i| {
            let g = zone.forward(trajectory.lat[i], trajectory.lon[i]);
            [g.easting, g.northing]
        })
        .collect();
    let (mut c2, mut s2, mut flown) = (0.0, 0.0, 0.0);
    for w in xy.windows(2) {
        let (dx, dy) = (w[1][0] - w[0][0], w[1][1] - w[0][1]);
        let l = dx.hypot(dy);
        if l > 0.0 {
            // l·cos 2θ, l·sin 2θ.
            c2 += (dx * dx - dy * dy) / l;
            s2 += 2.0 * dx * dy / l;
            flown += l;
        }
    }
    if flown < 10.0 || c2.hypot(s2) < 0.5 * flown {
        return None;
    }
    let t = 0.5 * s2.atan2(c2);
    Some([t.cos(), t.sin()])
}

/// The long horizontal axis of a strip's points (its flight direction).
pub fn flight_direction(xyz: &[[f64; 3]]) -> [f64; 2] {
    let step = (xyz.len() / 20_000).max(1);
    let (mut n, mut sx, mut sy, mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for p in xyz.iter().step_by(step) {
        n += 1.0;
        sx += p[0];
        sy += p[1];
        sxx += p[0] * p[0];
        sxy += p[0] * p[1];
        syy += p[1] * p[1];
    }
    if n < 2.0 {
        return [0.0, 1.0];
    }
    let (mx, my) = (sx / n, sy / n);
    let (cxx, cxy, cyy) = (sxx / n - mx * mx, sxy / n - mx * my, syy / n - my * my);
    let a = 0.5 * (2.0 * cxy).atan2(cxx - cyy);
    [a.cos(), a.sin()]
}

/// Kind of a plane relative to a flight direction: 0 horizontal, 1 slope along, 2 across.
fn kind(n: &[f64; 3], dir: [f64; 2], horizontal_deg: f64) -> usize {
    let slope = n[2].clamp(-1.0, 1.0).acos().to_degrees();
    if slope < horizontal_deg {
        return 0;
    }
    let h = (n[0] * n[0] + n[1] * n[1]).sqrt();
    let along = ((n[0] * dir[0] + n[1] * dir[1]) / h).abs();
    if along >= std::f64::consts::FRAC_1_SQRT_2 {
        1
    } else {
        2
    }
}

struct UnionFind(Vec<usize>);

impl UnionFind {
    fn find(&mut self, mut a: usize) -> usize {
        while self.0[a] != a {
            self.0[a] = self.0[self.0[a]];
            a = self.0[a];
        }
        a
    }
    fn union(&mut self, a: usize, b: usize) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra != rb {
            self.0[ra.max(rb)] = ra.min(rb);
        }
    }
}

/// Evenly spaced entries, at most `cap` of them.
pub fn subsample(idx: &[u32], cap: usize) -> Vec<u32> {
    if idx.len() <= cap {
        return idx.to_vec();
    }
    (0..cap).map(|i| idx[i * idx.len() / cap]).collect()
}

/// Links the patches of all strips into tie planes and attaches control planes (given in the
/// output CRS; `origin` is the block origin subtracted from it).
pub fn match_block(
    strips: &[StripInfo],
    patches: &[Vec<Patch>],
    origin: [f64; 3],
    controls: Vec<ControlPlane>,
    cfg: &MatchConfig,
) -> BlockPlanes {
    let mut all: Vec<(usize, usize)> = Vec::new();
    for (s, ps) in patches.iter().enumerate() {
        all.extend((0..ps.len()).map(|k| (s, k)));
    }
    let patch = |g: usize| &patches[all[g].0][all[g].1];
    let mut by_cell: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
    for g in 0..all.len() {
        for c in &patch(g).cells {
            by_cell.entry(*c).or_default().push(g);
        }
    }
    // Shared cells per candidate pair of patches from different strips.
    let mut shared: HashMap<(usize, usize), Vec<(i64, i64)>> = HashMap::new();
    for (c, list) in &by_cell {
        for (x, &a) in list.iter().enumerate() {
            for &b in &list[x + 1..] {
                if all[a].0 != all[b].0 {
                    shared.entry((a.min(b), a.max(b))).or_default().push(*c);
                }
            }
        }
    }
    let cell = strips_cell(patches);
    let mut uf = UnionFind((0..all.len()).collect());
    let mut pairs: Vec<_> = shared.into_iter().collect();
    pairs.sort_unstable_by_key(|p| p.0);
    for ((a, b), cells) in pairs {
        if cells.len() < cfg.min_shared_cells {
            continue;
        }
        let (fa, fb) = (&patch(a).fit, &patch(b).fit);
        if angle_deg(&fa.normal, &fb.normal) > cfg.angle_deg {
            continue;
        }
        let k = cells.len() as f64;
        let o = [
            cells.iter().map(|c| (c.0 as f64 + 0.5) * cell).sum::<f64>() / k,
            cells.iter().map(|c| (c.1 as f64 + 0.5) * cell).sum::<f64>() / k,
        ];
        if offset_at(fa, fb, o) <= offset_tolerance(fa, fb, cfg) {
            uf.union(a, b);
        }
    }
    let mut groups: HashMap<usize, Vec<usize>> = HashMap::new();
    for g in 0..all.len() {
        let r = uf.find(g);
        groups.entry(r).or_default().push(g);
    }
    let mut roots: Vec<usize> = groups.keys().copied().collect();
    roots.sort_unstable();
    let member = |s: usize, ks: Vec<usize>| {
        let member_patches = || ks.iter().map(|&k| &patches[s][k]);
        let fit = merged_fit(member_patches())?;
        // The adjustment's points: the patches' wide band (see `TIE_SIGMAS`); patches of one
        // strip share no points.
        let mut tie: Vec<u32> = member_patches()
            .flat_map(|p| p.tie_points.iter().copied())
            .collect();
        if tie.is_empty() {
            return None;
        }
        tie.sort_unstable();
        let sample = subsample(&tie, cfg.cap);
        Some(Member {
            strip: s,
            point_count: member_patches().map(|p| p.points.len()).sum(),
            patches: ks,
            fit,
            sample,
        })
    };
    let mut ties = Vec::new();
    // Patches no other strip's links to, per strip, as candidates for control patches.
    let mut alone: Vec<(usize, usize)> = Vec::new();
    for r in roots {
        let g = &groups[&r];
        let mut per_strip: Vec<(usize, Vec<usize>)> = Vec::new();
        for &x in g {
            let (s, k) = all[x];
            match per_strip.iter_mut().find(|e| e.0 == s) {
                Some(e) => e.1.push(k),
                None => per_strip.push((s, vec![k])),
            }
        }
        if per_strip.len() < 2 {
            alone.extend(
                per_strip
                    .iter()
                    .flat_map(|(s, ks)| ks.iter().map(|&k| (*s, k))),
            );
            continue;
        }
        per_strip.sort_unstable_by_key(|e| e.0);
        let members: Vec<Member> = per_strip
            .into_iter()
            .filter_map(|(s, ks)| member(s, ks))
            .collect();
        if members.len() < 2 {
            continue;
        }
        let Some(fit) = merged_fit(
            members
                .iter()
                .flat_map(|m| m.patches.iter().map(|&k| &patches[m.strip][k])),
        ) else {
            continue;
        };
        ties.push(TiePlane {
            fit,
            members,
            control: Vec::new(),
        });
    }
    attach_controls(&mut ties, &controls, origin, cfg);
    // Control patches: a strip's lone patches on one control plane are one plane (a control
    // plane is one surface; its patches in one strip are pieces of it).
    let mut by_control: BTreeMap<(usize, usize), Vec<usize>> = BTreeMap::new();
    for (s, k) in alone {
        let fit = &patches[s][k].fit;
        if let Some(c) = (0..controls.len()).find(|&c| on_control(&controls[c], fit, origin, cfg)) {
            by_control.entry((s, c)).or_default().push(k);
        }
    }
    let mut control_patches: Vec<TiePlane> = by_control
        .into_iter()
        .filter_map(|((s, _), ks)| {
            let m = member(s, ks)?;
            Some(TiePlane {
                fit: m.fit,
                members: vec![m],
                control: Vec::new(),
            })
        })
        .collect();
    attach_controls(&mut control_patches, &controls, origin, cfg);
    // The pieces' merged plane can lose the control its pieces lay on (a normal tilted past
    // the angle): such a plane ties nothing and would make planes.json unreadable.
    control_patches.retain(|t| !t.control.is_empty());
    BlockPlanes {
        origin,
        strip_names: strips.iter().map(|s| s.name.clone()).collect(),
        flight_dir: strips.iter().map(|s| s.flight_dir).collect(),
        flight_dir_source: vec!["points"; strips.len()],
        patches_per_strip: patches.iter().map(Vec::len).collect(),
        ties,
        control_patches,
        controls,
        cap: cfg.cap,
        horizontal_deg: cfg.horizontal_deg,
        along_time: Vec::new(),
    }
}

/// Whether plane `fit` (local frame) lies on control plane `c` (output CRS; `origin` the block
/// origin): the same normal within [`MatchConfig::angle_deg`] and the same offset at the
/// plane's centroid within what the strip's errors before the adjustment allow along the
/// control's normal, as between strips ([`tolerance_at`]: a sloped face moves along its
/// normal by the strip's horizontal error times the sine of its slope).
/// With an outline, the plane's centroid must also lie within it or within
/// [`MatchConfig::shift_m`] of it (the strips' horizontal error before the adjustment): an
/// infinite plane matches any face of the same height and slope anywhere in the block (a
/// flat roof matches the ground where the terrain rises to it), and under gauss-markov
/// corrections the knots near such a patch follow it, so that the adjustment's own check
/// (the control against its adjusted plane) no longer sees it.
fn on_control(c: &ControlPlane, fit: &PlaneFit, origin: [f64; 3], cfg: &MatchConfig) -> bool {
    let d_local = c.d - dot3(&c.normal, &origin);
    let off = (dot3(&c.normal, &fit.centroid) - d_local).abs();
    let at = [fit.centroid[0] + origin[0], fit.centroid[1] + origin[1]];
    angle_deg(&c.normal, &fit.normal) <= cfg.angle_deg
        && off <= tolerance_at(c.normal[2], cfg)
        && (c.outline.is_empty() || near_outline(&c.outline, at, cfg.shift_m))
}

/// Whether `p` lies inside the polygon `outline` (even-odd rule) or within `margin` of its
/// boundary.
fn near_outline(outline: &[[f64; 2]], p: [f64; 2], margin: f64) -> bool {
    let mut inside = false;
    let mut nearest = f64::INFINITY;
    for (i, a) in outline.iter().enumerate() {
        let b = outline[(i + 1) % outline.len()];
        if (a[1] > p[1]) != (b[1] > p[1])
            && p[0] < a[0] + (p[1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1])
        {
            inside = !inside;
        }
        let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
        let len2 = ex * ex + ey * ey;
        let t = if len2 > 0.0 {
            (((p[0] - a[0]) * ex + (p[1] - a[1]) * ey) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let (dx, dy) = (p[0] - a[0] - t * ex, p[1] - a[1] - t * ey);
        nearest = nearest.min((dx * dx + dy * dy).sqrt());
    }
    inside || nearest <= margin
}

/// Attaches to each plane the control planes it lies on ([`on_control`]).
fn attach_controls(
    planes: &mut [TiePlane],
    controls: &[ControlPlane],
    origin: [f64; 3],
    cfg: &MatchConfig,
) {
    for t in planes.iter_mut() {
        t.control = (0..controls.len())
            .filter(|&c| on_control(&controls[c], &t.fit, origin, cfg))
            .collect();
    }
}

/// The cell size the patches were grown on (the block shares one grid).
fn strips_cell(patches: &[Vec<Patch>]) -> f64 {
    patches.iter().flatten().next().map_or(1.0, |p| p.cell_m)
}

impl BlockPlanes {
    /// The yield along time from each strip's patch times (`times[s][k]`: the mean GPS time
    /// of patch k of strip s, as [`StripPoints::patch_times`] gives it), its patches' point
    /// counts and the strips' spans.
    pub fn set_patch_times(
        &mut self,
        times: &[Vec<f64>],
        points: &[Vec<usize>],
        spans: &[Option<(f64, f64)>],
    ) {
        self.along_time = yield_along_time(times, points, spans, &self.ties, WINDOW_S);
    }

    /// Replaces strip `s`'s flight direction (from the point cloud's long axis) by one from its
    /// trajectory ([`trajectory_direction`]).
    pub fn set_flight_direction(&mut self, s: usize, dir: [f64; 2]) {
        self.flight_dir[s] = dir;
        self.flight_dir_source[s] = "trajectory";
    }

    /// The tie planes, then the control patches: planes.json's ids are indices into it.
    pub fn planes(&self) -> impl Iterator<Item = &TiePlane> {
        self.ties.iter().chain(&self.control_patches)
    }

    /// Per point of strip `s` (`n_points` of them), the id of the plane it belongs to in
    /// planes.json (its index in [`BlockPlanes::planes`]), or −1: every point of the strip's
    /// patches that were merged into a tie plane or control patch, not only the sample.
    pub fn plane_ids(&self, s: usize, patches: &[Patch], n_points: usize) -> Vec<i32> {
        let mut id = vec![-1i32; n_points];
        for (t, tie) in self.planes().enumerate() {
            for m in tie.members.iter().filter(|m| m.strip == s) {
                for &k in &m.patches {
                    for &p in &patches[k].points {
                        id[p as usize] = t as i32;
                    }
                }
            }
        }
        id
    }

    /// Diversity of the tie planes that strip `a` (and `b`, when given) are members of, with
    /// slopes classed against strip `a`'s flight direction.
    pub fn diversity(&self, a: usize, b: Option<usize>) -> Diversity {
        let mut d = Diversity::default();
        for t in &self.ties {
            let has = |s: usize| t.members.iter().any(|m| m.strip == s);
            if !has(a) || b.is_some_and(|b| !has(b)) {
                continue;
            }
            match kind(&t.fit.normal, self.flight_dir[a], self.horizontal_deg) {
                0 => d.horizontal += 1,
                1 => d.slope_along += 1,
                _ => d.slope_across += 1,
            }
        }
        d
    }

    /// Pairs of strips (i < j) that share at least one tie plane.
    pub fn linked_pairs(&self) -> Vec<(usize, usize)> {
        let n = self.strip_names.len();
        let mut v = Vec::new();
        for a in 0..n {
            for b in a + 1..n {
                if self.ties.iter().any(|t| {
                    t.members.iter().any(|m| m.strip == a) && t.members.iter().any(|m| m.strip == b)
                }) {
                    v.push((a, b));
                }
            }
        }
        v
    }

    /// Warnings naming the parameters the planes cannot determine (ADJUSTMENT.md §6).
    pub fn warnings(&self) -> Vec<String> {
        let mut w = Vec::new();
        for (s, name) in self.strip_names.iter().enumerate() {
            let d = self.diversity(s, None);
            if d.horizontal == 0 {
                w.push(format!("{name}: no horizontal tie planes: scan_angle_offset, scan_angle_scale and strip_down are not determined by it"));
            }
            if d.slope_along == 0 {
                w.push(format!("{name}: no sloped tie planes (≥ {}°) with normals along the flight direction: boresight_y, boresight_z are not determined by it", self.horizontal_deg));
            }
            if d.slope_across == 0 {
                w.push(format!("{name}: no sloped tie planes with normals across the flight direction: lever_arm_x, lever_arm_y need them (or two flying heights)"));
            }
        }
        let n = self.strip_names.len();
        let linked = self.linked_pairs();
        for a in 0..n {
            if !linked.iter().any(|&(x, y)| x == a || y == a) && n > 1 {
                w.push(format!("{}: shares no tie plane with any other strip: its strip corrections cannot be estimated", self.strip_names[a]));
            }
        }
        // Control: block position needs sloped (> 10°) control planes with perpendicular
        // horizontal normals, and a horizontal one.
        let used: Vec<&ControlPlane> = self
            .planes()
            .flat_map(|t| t.control.iter().map(|&c| &self.controls[c]))
            .collect();
        let slope = |c: &ControlPlane| c.normal[2].clamp(-1.0, 1.0).acos().to_degrees();
        if !used.iter().any(|c| slope(c) < self.horizontal_deg) {
            w.push("no horizontal control plane on a tie plane or control patch: block position down (strip_down of the fixed strip) is not determined".into());
        }
        let sloped: Vec<[f64; 2]> = used
            .iter()
            .filter(|c| slope(c) > 10.0)
            .map(|c| {
                let h = c.normal[0].hypot(c.normal[1]);
                [c.normal[0] / h, c.normal[1] / h]
            })
            .collect();
        let perpendicular = sloped.iter().enumerate().any(|(i, a)| {
            sloped[i + 1..]
                .iter()
                .any(|b| (a[0] * b[0] + a[1] * b[1]).abs() < 0.5)
        });
        if !perpendicular {
            w.push("no two sloped (> 10°) control planes with near-perpendicular normals on tie planes or control patches: block position north/east is not determined".into());
        }
        // An infinite control plane on planes far apart is likely on faces of other objects
        // at its height and slope (terrain rising to a roof's height): say which.
        let mut on: BTreeMap<usize, Vec<[f64; 3]>> = BTreeMap::new();
        for t in self.planes() {
            for &c in &t.control {
                if self.controls[c].outline.is_empty() {
                    on.entry(c).or_default().push(t.fit.centroid);
                }
            }
        }
        for (c, at) in on {
            let spread = at
                .iter()
                .enumerate()
                .flat_map(|(i, a)| {
                    at[i + 1..]
                        .iter()
                        .map(move |b| (a[0] - b[0]).hypot(a[1] - b[1]))
                })
                .fold(0.0f64, f64::max);
            if spread > UNOUTLINED_SPREAD_M {
                w.push(format!("control plane {}: no outline, and the planes on it lie {spread:.0} m apart: it may be matching other faces of its height and slope; give its outline ([adjust] control_outlines)", self.controls[c].id));
            }
        }
        w.push("never separable (estimate one, fix the other): boresight_x vs scan_angle_offset; lever_arm_z vs strip_down; range_offset vs strip_down".into());
        w
    }

    /// The diversity report, as printed by `rigor planes`.
    pub fn report(&self) -> String {
        let mut s = String::new();
        s.push_str(&format!(
            "{} tie planes ({} with control), {} control patches (one strip's plane on a control plane); patches per strip: {}\n",
            self.ties.len(),
            self.ties.iter().filter(|t| !t.control.is_empty()).count(),
            self.control_patches.len(),
            self.strip_names
                .iter()
                .zip(&self.patches_per_strip)
                .map(|(n, c)| format!("{n} {c}"))
                .collect::<Vec<_>>()
                .join(", ")
        ));
        s.push_str("strip / pair      horizontal  slope along  slope across\n");
        let n = self.strip_names.len();
        for a in 0..n {
            let d = self.diversity(a, None);
            s.push_str(&format!(
                "{:<16}  {:>10}  {:>11}  {:>12}\n",
                self.strip_names[a], d.horizontal, d.slope_along, d.slope_across
            ));
        }
        for a in 0..n {
            for b in a + 1..n {
                let d = self.diversity(a, Some(b));
                s.push_str(&format!(
                    "{:<16}  {:>10}  {:>11}  {:>12}\n",
                    format!("{}–{}", self.strip_names[a], self.strip_names[b]),
                    d.horizontal,
                    d.slope_along,
                    d.slope_across
                ));
            }
        }
        s.push_str("(slopes classed against the first strip's flight direction)\n");
        if !self.along_time.is_empty() {
            s.push_str("yield along time (tied patches / patches, tie planes, windows of GPS time without a tie plane)\n");
        }
        for (name, y) in self.strip_names.iter().zip(&self.along_time) {
            let empty: Vec<String> = y
                .empty_windows()
                .take(6)
                .map(|w| format!("{:.0}–{:.0}", w.start, w.end))
                .collect();
            let gaps = y.empty_windows().count();
            s.push_str(&format!(
                "{name:<16}  {} / {} patches ({:.0} %), {} tie plane{}; {}\n",
                y.tied_patches,
                y.patches,
                100.0 * y.tied_patches as f64 / y.patches.max(1) as f64,
                y.tie_planes,
                if y.tie_planes == 1 { "" } else { "s" },
                match gaps {
                    0 if y.windows.is_empty() => "no GPS times".to_string(),
                    0 => format!("every {:.0} s window has one", y.window_s),
                    _ => format!(
                        "{gaps} of {} windows of {:.0} s without: {}{} s",
                        y.windows.len(),
                        y.window_s,
                        empty.join(", "),
                        if gaps > empty.len() { ", …" } else { "" }
                    ),
                }
            ));
        }
        for w in self.warnings() {
            s.push_str(&format!("warning: {w}\n"));
        }
        s
    }

    /// Per strip, the sampled point indices of its members (sorted, unique): the points whose
    /// coordinates [`BlockPlanes::to_json`] writes.
    pub fn sample_indices(&self, s: usize) -> Vec<u32> {
        let mut v: Vec<u32> = self
            .planes()
            .flat_map(|t| t.members.iter().filter(|m| m.strip == s))
            .flat_map(|m| m.sample.iter().copied())
            .collect();
        v.sort_unstable();
        v.dedup();
        v
    }

    /// planes.json (README "Planes"): planes in the output CRS, members with subsampled point
    /// indices into each strip's LAS and their CRS coordinates, `xyz(strip, index)` giving a
    /// sampled point's local coordinates ([`BlockPlanes::sample_indices`]).
    pub fn to_json(&self, xyz: &dyn Fn(usize, u32) -> [f64; 3], crs: &str) -> Value {
        let o = self.origin;
        let world = |p: &[f64; 3]| [p[0] + o[0], p[1] + o[1], p[2] + o[2]];
        let plane = |f: &PlaneFit| {
            let c = world(&f.centroid);
            json!({"normal": f.normal, "d": dot3(&f.normal, &c), "centroid": c, "rms": f.rms, "sigma_n": f.sigma_n})
        };
        let entry = |i: usize, t: &TiePlane| {
            let members: Vec<Value> = t
                .members
                .iter()
                .map(|m| {
                    json!({
                        "strip": self.strip_names[m.strip],
                        "plane": plane(&m.fit),
                        "point_count": m.point_count,
                        "indices": m.sample,
                        "points": m.sample.iter().map(|&k| world(&xyz(m.strip, k))).collect::<Vec<_>>(),
                    })
                })
                .collect();
            json!({
                "id": i,
                "plane": plane(&t.fit),
                "slope_deg": t.fit.normal[2].clamp(-1.0, 1.0).acos().to_degrees(),
                "control": t.control.iter().map(|&c| self.controls[c].id.clone()).collect::<Vec<_>>(),
                "members": members,
            })
        };
        let ties: Vec<Value> = self
            .ties
            .iter()
            .enumerate()
            .map(|(i, t)| entry(i, t))
            .collect();
        let control_patches: Vec<Value> = self
            .control_patches
            .iter()
            .enumerate()
            .map(|(i, t)| entry(self.ties.len() + i, t))
            .collect();
        let strips_v: Vec<Value> = (0..self.strip_names.len())
            .map(|s| {
                json!({"name": self.strip_names[s], "flight_direction": self.flight_dir[s],
                       "flight_direction_from": self.flight_dir_source[s],
                       "patches": self.patches_per_strip[s], "diversity": self.diversity(s, None),
                       "control_patches": self.control_patches.iter().filter(|t| t.members[0].strip == s).count(),
                       "yield": self.along_time.get(s)})
            })
            .collect();
        json!({
            "about": "tie planes of rigor planes: n·p = d in the output CRS; per member (strip) its own plane fit, point count, and an even subsample (at most cap) of its points as 0-based indices into that strip's LAS and as CRS coordinates; control patches: one strip's plane on a control plane that no other strip's patch links to, in the same form with one member",
            "crs": crs,
            "origin": o,
            "cap": self.cap,
            "strips": strips_v,
            "tie_planes": ties,
            "control_patches": control_patches,
            "controls": self.controls.iter().map(|c| json!({"id": c.id, "normal": c.normal, "d": c.d, "sigma_d": c.sigma_d})).collect::<Vec<_>>(),
            "warnings": self.warnings(),
        })
    }
}

/// The records of a small CSV whose header is `want`: per non-empty line its record number
/// (the file's line) and its `want.len()` trimmed fields.
fn csv_records<'a>(path: &Path, text: &'a str, want: &[&str]) -> Result<Vec<(u64, Vec<&'a str>)>> {
    let mut lines = text.lines().enumerate();
    match lines.next() {
        Some((_, h)) if h.split(',').map(str::trim).eq(want.iter().copied()) => {}
        _ => {
            return Err(Error::file(
                path,
                format!("the header must be \"{}\"", want.join(",")),
            ));
        }
    }
    let mut out = Vec::new();
    for (i, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let rec = i as u64 + 1;
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        if f.len() != want.len() {
            return Err(Error::record(
                path,
                rec,
                want[0],
                format!("expected {} fields, found {}", want.len(), f.len()),
            ));
        }
        out.push((rec, f));
    }
    Ok(out)
}

/// Field `field` of record `rec`, a finite number.
fn finite(path: &Path, rec: u64, field: &str, text: &str) -> Result<f64> {
    text.parse::<f64>()
        .ok()
        .filter(|x| x.is_finite())
        .ok_or_else(|| Error::record(path, rec, field, format!("not a finite number: \"{text}\"")))
}

/// Reads a control planes CSV (FORMATS.md "Control": `id,nx,ny,nz,d,sigma_d`).
pub fn read_control_planes(path: &Path) -> Result<Vec<ControlPlane>> {
    let text = crate::io::input::read_text(path, crate::io::input::TEXT_CAP)?;
    let want = ["id", "nx", "ny", "nz", "d", "sigma_d"];
    let mut out = Vec::new();
    let mut ids: HashSet<&str> = HashSet::new();
    for (rec, f) in csv_records(path, &text, &want)? {
        let mut v = [0.0; 5];
        for k in 0..5 {
            v[k] = finite(path, rec, want[k + 1], f[k + 1])?;
        }
        let norm = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        if (norm - 1.0).abs() > 1e-3 {
            return Err(Error::record(
                path,
                rec,
                "nx",
                format!("the normal must be a unit vector, its length is {norm}"),
            ));
        }
        if v[4] <= 0.0 {
            return Err(Error::record(path, rec, "sigma_d", "must be > 0"));
        }
        if !ids.insert(f[0]) {
            return Err(Error::record(
                path,
                rec,
                "id",
                format!("\"{}\" is given twice", f[0]),
            ));
        }
        out.push(ControlPlane {
            id: f[0].to_string(),
            normal: [v[0] / norm, v[1] / norm, v[2] / norm],
            d: v[3],
            sigma_d: v[4],
            outline: Vec::new(),
        });
    }
    Ok(out)
}

/// Reads a control plane outline CSV (`id,x,y`: each control plane's outline as its vertices
/// in order, x and y in the output CRS, one record per vertex, at least three per plane) into
/// `controls`. A control plane the file does not name stays infinite.
pub fn read_control_outlines(path: &Path, controls: &mut [ControlPlane]) -> Result<()> {
    let text = crate::io::input::read_text(path, crate::io::input::TEXT_CAP)?;
    let want = ["id", "x", "y"];
    let index: HashMap<String, usize> = (controls.iter().enumerate())
        .map(|(c, control)| (control.id.clone(), c))
        .collect();
    // Per control plane, the record of its first vertex (for the messages below).
    let mut first: BTreeMap<usize, u64> = BTreeMap::new();
    for (rec, f) in csv_records(path, &text, &want)? {
        let Some(&c) = index.get(f[0]) else {
            return Err(Error::record(
                path,
                rec,
                "id",
                format!("\"{}\" is no control plane of the project", f[0]),
            ));
        };
        let xy = [finite(path, rec, "x", f[1])?, finite(path, rec, "y", f[2])?];
        first.entry(c).or_insert(rec);
        controls[c].outline.push(xy);
    }
    for (&c, &rec) in &first {
        let o = &controls[c].outline;
        let area2: f64 = (0..o.len())
            .map(|i| {
                // About the first vertex: map coordinates are large.
                let (a, b) = (o[i], o[(i + 1) % o.len()]);
                let (a, b) = (
                    [a[0] - o[0][0], a[1] - o[0][1]],
                    [b[0] - o[0][0], b[1] - o[0][1]],
                );
                a[0] * b[1] - b[0] * a[1]
            })
            .sum();
        if o.len() < 3 || area2.abs() < 1e-6 {
            return Err(Error::record(
                path,
                rec,
                "id",
                format!(
                    "the outline of \"{}\" has {} vertices and no area: give at least three, in order around it",
                    controls[c].id,
                    o.len()
                ),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A patch of points on the plane z = z0 + gx·x + gy·y over the 2.5 m cells `cells`, four
    /// points per cell (indices from `first`).
    fn patch(first: u32, cells: &[(i64, i64)], z0: f64, gx: f64, gy: f64) -> Patch {
        let cell_m = 2.5;
        let mut xyz = Vec::new();
        for &(i, j) in cells {
            for (a, b) in [(0.2, 0.3), (0.8, 0.2), (0.3, 0.7), (0.7, 0.9)] {
                let (x, y) = ((i as f64 + a) * cell_m, (j as f64 + b) * cell_m);
                xyz.push([x, y, z0 + gx * x + gy * y]);
            }
        }
        let mut m = Moments::default();
        for q in &xyz {
            m.add(*q, [0.03; 3]);
        }
        let fit = m.fit([0.0; 3]).expect("a plane");
        let mut moments = Moments::default();
        for q in &xyz {
            let c = fit.centroid;
            moments.add([q[0] - c[0], q[1] - c[1], q[2] - c[2]], [0.03; 3]);
        }
        let points: Vec<u32> = (first..first + xyz.len() as u32).collect();
        Patch {
            fit,
            tie_points: points.clone(),
            points,
            cells: cells.to_vec(),
            outline: Vec::new(),
            cell_m,
            moments,
        }
    }

    fn strip(name: &str) -> StripInfo {
        StripInfo {
            name: name.into(),
            points: 1000,
            flight_dir: [0.0, 1.0],
            span: None,
        }
    }

    #[test]
    fn lone_patches_on_a_control_plane_become_control_patches() {
        let cells = |i0: i64| -> Vec<(i64, i64)> {
            (0..4)
                .flat_map(|i| (0..4).map(move |j| (i0 + i, j)))
                .collect()
        };
        // A roof face (slope 0.5, facing −x) seen by both strips; a second face seen by B
        // alone, on control plane C2; a third by A alone, on no control plane; a fourth by
        // B alone in two patches, both on control plane C3.
        let face = |i0: i64, first: u32, z0: f64| patch(first, &cells(i0), z0, 0.5, 0.0);
        let a = vec![face(0, 0, 100.0), face(40, 100, 120.0)];
        let b = vec![
            face(0, 0, 100.05),
            face(20, 100, 110.0),
            patch(200, &cells(60), 130.0, 0.0, 0.3),
            patch(300, &cells(64), 130.0, 0.0, 0.3),
        ];
        // n·p = d of z = z0 + gx·x + gy·y, in the CRS (origin added back).
        let origin = [1000.0, 2000.0, 0.0];
        let control = |id: &str, z0: f64, gx: f64, gy: f64| {
            let l = (1.0 + gx * gx + gy * gy).sqrt();
            let n = [-gx / l, -gy / l, 1.0 / l];
            let d = z0 / l + n[0] * origin[0] + n[1] * origin[1];
            ControlPlane {
                id: id.into(),
                normal: n,
                d,
                sigma_d: 0.01,
                outline: Vec::new(),
            }
        };
        let controls = vec![
            control("C1", 100.0, 0.5, 0.0),
            control("C2", 110.1, 0.5, 0.0),
            control("C3", 129.9, 0.0, 0.3),
            control("far", 150.0, 0.0, 0.3),
        ];
        let block = match_block(
            &[strip("A"), strip("B")],
            &[a, b.clone()],
            origin,
            controls,
            &MatchConfig::default(),
        );
        assert_eq!(block.ties.len(), 1);
        assert_eq!(block.ties[0].control, vec![0]);
        assert_eq!(block.ties[0].members.len(), 2);
        let cp = &block.control_patches;
        assert_eq!(cp.len(), 2, "{cp:?}");
        assert_eq!(
            (
                cp[0].members[0].strip,
                &cp[0].members[0].patches,
                &cp[0].control
            ),
            (1, &vec![1], &vec![1])
        );
        assert_eq!(
            (
                cp[1].members[0].strip,
                &cp[1].members[0].patches,
                &cp[1].control
            ),
            (1, &vec![2, 3], &vec![2])
        );
        assert_eq!(cp[1].members[0].point_count, 128);
        let doc = block.to_json(&|_, k| [k as f64, 0.0, 0.0], "utm:32N");
        let ids: Vec<u64> = doc["control_patches"]
            .as_array()
            .unwrap()
            .iter()
            .map(|t| t["id"].as_u64().unwrap())
            .collect();
        assert_eq!(ids, [1, 2]);
        assert_eq!(doc["control_patches"][1]["control"][0], "C3");
        assert_eq!(doc["strips"][1]["control_patches"], 2);
        assert_eq!(doc["strips"][0]["control_patches"], 0);
        let ids_b = block.plane_ids(1, &b, 400);
        assert_eq!((ids_b[0], ids_b[100], ids_b[200], ids_b[300]), (0, 1, 2, 2));
        assert!(
            block.report().contains("2 control patches"),
            "{}",
            block.report()
        );
    }

    #[test]
    fn subsample_is_even_and_capped() {
        let idx: Vec<u32> = (0..1000).collect();
        let s = subsample(&idx, 300);
        assert_eq!(s.len(), 300);
        assert_eq!(s[0], 0);
        assert!(s.windows(2).all(|w| (3..=4).contains(&(w[1] - w[0]))));
        assert_eq!(subsample(&idx[..10], 300).len(), 10);
    }

    #[test]
    fn control_csv_errors_name_record_and_field() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("cp.csv");
        std::fs::write(
            &p,
            "id,nx,ny,nz,d,sigma_d\nP1,0,0,1,420.5,0.02\nP2,0,0,1,x,0.02\n",
        )
        .unwrap();
        let e = read_control_planes(&p).unwrap_err();
        assert!(e.is_bad_input());
        let m = e.to_string();
        assert!(m.contains("line 3") && m.contains("'d'"), "{m}");
        std::fs::write(&p, "id,nx,ny,nz,d,sigma_d\nP1,0,0,1,420.5,0.02\n").unwrap();
        assert_eq!(read_control_planes(&p).unwrap()[0].d, 420.5);
        // An id given twice: which one would an outline be of?
        std::fs::write(
            &p,
            "id,nx,ny,nz,d,sigma_d\nP1,0,0,1,420.5,0.02\nP1,0,0,1,421.5,0.02\n",
        )
        .unwrap();
        let m = read_control_planes(&p).unwrap_err().to_string();
        assert!(m.contains("line 3") && m.contains("twice"), "{m}");
    }

    /// An outlined control plane takes only the patches over its outline (or within the
    /// strips' horizontal error of it): the same flat roof height 100 m away, seen by
    /// another strip alone, is no longer matched, as it is to the infinite plane.
    #[test]
    fn an_outline_keeps_a_control_plane_to_its_facet() {
        let cells = |i0: i64| -> Vec<(i64, i64)> {
            (0..4)
                .flat_map(|i| (0..4).map(move |j| (i0 + i, j)))
                .collect()
        };
        let a = vec![patch(0, &cells(0), 100.0, 0.0, 0.0)];
        let b = vec![patch(0, &cells(40), 100.02, 0.0, 0.0)];
        let origin = [1000.0, 2000.0, 0.0];
        let roof = |outline: Vec<[f64; 2]>| ControlPlane {
            id: "roof".into(),
            normal: [0.0, 0.0, 1.0],
            d: 100.0,
            sigma_d: 0.01,
            outline,
        };
        let run = |c: ControlPlane| {
            let block = match_block(
                &[strip("A"), strip("B")],
                &[a.clone(), b.clone()],
                origin,
                vec![c],
                &MatchConfig::default(),
            );
            let mut on: Vec<usize> = block
                .control_patches
                .iter()
                .map(|t| t.members[0].strip)
                .collect();
            on.sort();
            on
        };
        assert_eq!(run(roof(Vec::new())), [0, 1]);
        // Patches 100 m apart on one infinite plane may be one large roof; 200 m apart, the
        // warning names the plane (with its outline, none).
        let warned = |far: i64, outline: Vec<[f64; 2]>| {
            let block = match_block(
                &[strip("A"), strip("B")],
                &[a.clone(), vec![patch(0, &cells(far), 100.02, 0.0, 0.0)]],
                origin,
                vec![roof(outline)],
                &MatchConfig::default(),
            );
            block
                .warnings()
                .iter()
                .any(|w| w.contains("control plane roof: no outline"))
        };
        assert!(!warned(40, Vec::new()));
        assert!(warned(80, Vec::new()));
        let around = vec![
            [990.0, 1990.0],
            [1210.0, 1990.0],
            [1210.0, 2020.0],
            [990.0, 2020.0],
        ];
        assert!(!warned(80, around));
        // A's patch covers x 1000–1010, y 2000–2010 (centroid 1005, 2005).
        let square = vec![
            [999.0, 1999.0],
            [1011.0, 1999.0],
            [1011.0, 2011.0],
            [999.0, 2011.0],
        ];
        assert_eq!(run(roof(square)), [0]);
        // Within the 1 m allowance of the outline's edge, not beyond it.
        let left = |x: f64| {
            vec![
                [x, 1990.0],
                [x + 20.0, 1990.0],
                [x + 20.0, 2020.0],
                [x, 2020.0],
            ]
        };
        assert_eq!(run(roof(left(1005.5))), [0]);
        assert_eq!(run(roof(left(1006.5))), Vec::<usize>::new());
    }

    /// Inside an L-shaped (concave) outline, in its notch, and near its edges.
    #[test]
    fn near_outline_follows_a_concave_polygon() {
        let l = [
            [0.0, 0.0],
            [10.0, 0.0],
            [10.0, 4.0],
            [4.0, 4.0],
            [4.0, 10.0],
            [0.0, 10.0],
        ];
        assert!(near_outline(&l, [2.0, 8.0], 0.0));
        assert!(near_outline(&l, [8.0, 2.0], 0.0));
        assert!(!near_outline(&l, [8.0, 8.0], 1.0));
        assert!(near_outline(&l, [8.0, 4.8], 1.0));
        assert!(!near_outline(&l, [8.0, 5.2], 1.0));
        assert!(near_outline(&l, [-0.9, 5.0], 1.0));
        assert!(!near_outline(&l, [-1.1, 5.0], 1.0));
    }

    #[test]
    fn outline_csv_errors_name_record_and_field() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("outlines.csv");
        let controls = || {
            vec![ControlPlane {
                id: "P1".into(),
                normal: [0.0, 0.0, 1.0],
                d: 420.5,
                sigma_d: 0.02,
                outline: Vec::new(),
            }]
        };
        let fails = |text: &str, want: &[&str]| {
            std::fs::write(&p, text).unwrap();
            let e = read_control_outlines(&p, &mut controls()).unwrap_err();
            assert!(e.is_bad_input());
            let m = e.to_string();
            assert!(want.iter().all(|w| m.contains(w)), "{m}");
        };
        fails("id,x,y\nP1,0,0\nP2,1,0\n", &["line 3", "'id'", "P2"]);
        fails("id,x,y\nP1,0,0\nP1,nan,0\n", &["line 3", "'x'"]);
        fails("id,x,y\nP1,0,0\nP1,1,0\n", &["line 2", "P1", "2 vertices"]);
        fails("id,x,y\nP1,0,0\nP1,1,1\nP1,2,2\n", &["line 2", "no area"]);
        fails("id,x\nP1,0\n", &["header"]);
        std::fs::write(
            &p,
            "id,x,y\nP1,500000,5e6\nP1,500010,5e6\nP1,500010,5000010\n",
        )
        .unwrap();
        let mut c = controls();
        read_control_outlines(&p, &mut c).unwrap();
        assert_eq!(c[0].outline.len(), 3);
        assert_eq!(c[0].outline[2], [500010.0, 5000010.0]);
    }
}
