//! Per-strip plane extraction (ADJUSTMENT.md §2): cell moments → PCA plane per cell →
//! acceptance against the points' own noise → region growing into patches.
//!
//! Coordinates are local: the output CRS (UTM) minus a block origin, so f64 sums stay exact
//! and the grid of cells is shared by every strip of the block (overlap = shared cells).

use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use rayon::prelude::*;

/// Tuning of the extraction; the defaults suit 1–10 points/m² and σ of a few cm.
#[derive(Debug, Clone)]
pub struct ExtractConfig {
    /// Cell edge (m); the block chooses it from the point density.
    pub cell_m: f64,
    /// Fewer points than this: the cell is not fitted.
    pub min_cell_points: u32,
    /// A cell is planar when its fit RMS ≤ factor · σ along the normal + floor.
    pub rms_factor: f64,
    pub rms_floor_m: f64,
    /// σ used when the LAS carries no sigma extra bytes.
    pub default_sigma_m: f64,
    /// Growing: a neighbour joins when its normal is within this angle of the patch's...
    pub grow_angle_deg: f64,
    /// ...and its centroid within this distance (or 3 σ, the larger) of the patch plane.
    pub grow_offset_m: f64,
    /// Smaller patches are dropped: fewer points in all...
    pub min_patch_points: usize,
    /// ...or fewer in the cells that passed the planarity test (a patch must be more than its
    /// edge points).
    pub min_core_points: usize,
    /// ...or narrower than this (m, √ of the smaller in-plane eigenvalue): points along one
    /// line (a single scan line across a face) hold no plane...
    pub min_spread_m: f64,
    /// ...or whose normal is less certain than this (degrees): a normal is only as good as
    /// σ / (spread · √n), so tiny dense patches tilt by degrees, while a narrow roof face of a
    /// few hundred points is well determined.
    pub max_normal_sigma_deg: f64,
    /// Steeper planes (walls) are not extracted: a horizontal grid cannot hold them.
    pub max_slope_deg: f64,
}

impl Default for ExtractConfig {
    fn default() -> Self {
        ExtractConfig {
            cell_m: 2.5,
            min_cell_points: 8,
            rms_factor: 1.5,
            rms_floor_m: 0.01,
            default_sigma_m: 0.03,
            grow_angle_deg: 5.0,
            grow_offset_m: 0.10,
            min_patch_points: 40,
            min_core_points: 24,
            min_spread_m: 0.5,
            max_normal_sigma_deg: 0.25,
            max_slope_deg: 60.0,
        }
    }
}

/// A point belongs to a patch within this many σ (along the normal) of its plane: wide enough
/// for the noise, narrow enough that a neighbouring face meets it only along a thin band.
pub const RING_SIGMAS: f64 = 2.0;

/// The adjustment's points of a patch lie within this many σ of its plane. Far wider than
/// [`RING_SIGMAS`]: a point kept only while its own noise is small has a truncated error, the
/// residuals then underestimate the noise (σ̂0 ≈ 0.82 with the 2σ band) while each plane still
/// carries the whole sample's error, and the adjustment's σ come out too small (the boresight
/// heading scattered 1.7 × its σ over repeated noise on one scene; with the points chosen
/// independently of their noise, 1.0–1.2 ×). Blunders beyond the band's edge are the
/// adjustment's data snooping's job.
pub const TIE_SIGMAS: f64 = 3.5;

/// Points closer than this (m, in 3D) to a point clearly off the patch's plane (beyond 1.5 ×
/// the band of [`TIE_SIGMAS`]) are left out of the patch's tie points. Where two faces meet (a
/// ridge, a hip line, an embankment's edge) the band takes the points of the neighbouring face
/// that lie within noise of this plane's extension: a thin strip of points all on one side of
/// the plane, a different strip in each flight line (each sees the edge from its own side),
/// which biases the strips' planes against each other. On the small adjustment test block
/// 1.2 % of the tie points came from another true plane without this rule, 0.2 % with it.
pub const EDGE_CLEARANCE_M: f64 = 1.0;

/// The noise a patch's points are taken within [`RING_SIGMAS`] of: the patch's own RMS when
/// the points' σ is larger (σ from the LAS includes the strip's systematic errors, which move a
/// patch but do not scatter its points), at least 1 cm.
fn ring_noise(f: &PlaneFit) -> f64 {
    f.sigma_n.min(f.rms.max(0.5 * f.sigma_n)).max(0.01)
}

/// The noise a patch's normal is judged with ([`ExtractConfig::max_normal_sigma_deg`]): the
/// points' σ along the normal, but no more than twice the patch's own RMS, nor less than it.
/// σ from the LAS includes the trajectory's errors, which are shared by a patch's points
/// (scanned within a fraction of a second) and move it without tilting it: with a trajectory
/// σ of 8 cm (σ along the normal 8.5 cm, RMS 3–4 cm) the σ alone refused most roof faces of
/// 100–300 points, while on blocks whose σ is the points' own noise the test is unchanged.
fn normal_noise(f: &PlaneFit) -> f64 {
    f.sigma_n.min(2.0 * f.rms).max(f.rms)
}

/// Points per cell the automatic cell size aims at: enough for a stable normal, few enough for
/// small roof faces.
pub const POINTS_PER_CELL: f64 = 12.0;

/// A cell size giving about [`POINTS_PER_CELL`] points per cell at the strip's median density
/// (measured on a 10 m grid), clamped to 1–5 m.
pub fn cell_size_for(points: &[[f64; 3]]) -> f64 {
    use std::collections::HashMap;
    let mut counts: HashMap<(i64, i64), u32> = HashMap::new();
    for p in points {
        *counts
            .entry(((p[0] / 10.0).floor() as i64, (p[1] / 10.0).floor() as i64))
            .or_default() += 1;
    }
    let mut v: Vec<u32> = counts.into_values().collect();
    if v.is_empty() {
        return ExtractConfig::default().cell_m;
    }
    v.sort_unstable();
    let density = v[v.len() / 2].max(1) as f64 / 100.0;
    (POINTS_PER_CELL / density).sqrt().clamp(1.0, 5.0)
}

/// Most cells of the automatic size that may hold their points on a line (a single scan line:
/// spread across under [`min_cell_spread`]) before the size grows.
pub const MAX_LINEAR_CELLS: f64 = 0.25;

/// The smallest in-plane spread a cell's points need (m): 30 % of a uniform fill's.
pub fn min_cell_spread(cell_m: f64) -> f64 {
    cell_m / 12f64.sqrt() * 0.3
}

/// The automatic cell size: [`cell_size_for`] (≈ [`POINTS_PER_CELL`] points per cell), grown by
/// 25 % steps (up to 5 m) while more than [`MAX_LINEAR_CELLS`] of the cells holding enough points
/// see them on a line. Scan lines are far apart where a zigzag pattern turns at the swath edge
/// (up to twice the mean spacing): a cell narrower than that holds one line, no plane.
pub fn auto_cell_size(points: &[[f64; 3]], cfg: &ExtractConfig) -> f64 {
    let mut cell = cell_size_for(points);
    loop {
        let cells = CellIndex::new(points, Grid::covering(points, cell));
        let m = cell_moments(points, None, &cells, cfg.default_sigma_m as f32);
        let min_n = cfg.min_cell_points;
        let (mut full, mut linear) = (0usize, 0usize);
        for (c, mc) in m.iter().enumerate() {
            if mc.n < min_n {
                continue;
            }
            if let Some(f) = mc.fit(cells.centre(c)) {
                full += 1;
                linear += usize::from(f.spread < min_cell_spread(cell));
            }
        }
        if full == 0 || (linear as f64) <= MAX_LINEAR_CELLS * full as f64 || cell >= 5.0 {
            return cell;
        }
        cell = (cell * 1.25).min(5.0);
    }
}

/// First and second moments of a set of points about a reference point, plus the sum of their
/// squared σ per axis. The sums combine exactly (f64) after [`Moments::about`]; this layout is
/// what a GPU kernel twin would accumulate per cell.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Moments {
    pub n: u32,
    /// Σ (p − r).
    pub s: [f64; 3],
    /// Σ (p − r)(p − r)ᵀ: xx, xy, xz, yy, yz, zz.
    pub ss: [f64; 6],
    /// Σ σx², Σ σy², Σ σz².
    pub sig2: [f64; 3],
}

/// A least-squares plane of a set of points.
#[derive(Debug, Clone, Copy, serde::Serialize, serde::Deserialize)]
pub struct PlaneFit {
    /// Unit normal, pointing up (nz ≥ 0).
    pub normal: [f64; 3],
    pub centroid: [f64; 3],
    /// √(smallest eigenvalue): RMS distance of the points from the plane.
    pub rms: f64,
    /// √(middle eigenvalue): the smaller in-plane spread (a line of points has none).
    pub spread: f64,
    /// Mean σ projected on the normal (m).
    pub sigma_n: f64,
}

impl PlaneFit {
    /// σ of the normal's direction (rad) from `n` points with `noise` (m) along it: noise /
    /// (spread · √n).
    pub fn normal_sigma(&self, n: usize, noise: f64) -> f64 {
        noise / (self.spread.max(1e-3) * (n as f64).sqrt())
    }
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

impl Moments {
    /// Adds a point given relative to the reference.
    #[inline]
    pub fn add(&mut self, q: [f64; 3], sig: [f32; 3]) {
        self.n += 1;
        for k in 0..3 {
            self.s[k] += q[k];
            self.sig2[k] += f64::from(sig[k]) * f64::from(sig[k]);
        }
        self.ss[0] += q[0] * q[0];
        self.ss[1] += q[0] * q[1];
        self.ss[2] += q[0] * q[2];
        self.ss[3] += q[1] * q[1];
        self.ss[4] += q[1] * q[2];
        self.ss[5] += q[2] * q[2];
    }

    /// The same moments about a reference moved by `t` (new reference = old − t).
    pub fn about(&self, t: [f64; 3]) -> Moments {
        let n = f64::from(self.n);
        let s = [
            self.s[0] + n * t[0],
            self.s[1] + n * t[1],
            self.s[2] + n * t[2],
        ];
        let cross = |a: usize, b: usize| self.s[a] * t[b] + t[a] * self.s[b] + n * t[a] * t[b];
        Moments {
            n: self.n,
            s,
            ss: [
                self.ss[0] + cross(0, 0),
                self.ss[1] + cross(0, 1),
                self.ss[2] + cross(0, 2),
                self.ss[3] + cross(1, 1),
                self.ss[4] + cross(1, 2),
                self.ss[5] + cross(2, 2),
            ],
            sig2: self.sig2,
        }
    }

    /// Sum of two moment sets about the same reference.
    pub fn merge(&mut self, o: &Moments) {
        self.n += o.n;
        for k in 0..3 {
            self.s[k] += o.s[k];
            self.sig2[k] += o.sig2[k];
        }
        for k in 0..6 {
            self.ss[k] += o.ss[k];
        }
    }

    /// The principal-component plane, `reference` being the point the sums are about; `None`
    /// for fewer than 3 points.
    pub fn fit(&self, reference: [f64; 3]) -> Option<PlaneFit> {
        if self.n < 3 {
            return None;
        }
        let n = f64::from(self.n);
        let m = Vector3::new(self.s[0] / n, self.s[1] / n, self.s[2] / n);
        let s = &self.ss;
        let c = Matrix3::new(s[0], s[1], s[2], s[1], s[3], s[4], s[2], s[4], s[5]) / n
            - m * m.transpose();
        let eig = SymmetricEigen::new(c);
        let mut idx = [0usize, 1, 2];
        idx.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
        let mut nv: Vector3<f64> = eig.eigenvectors.column(idx[0]).into_owned();
        if nv.z < 0.0 {
            nv = -nv;
        }
        let nv = nv.normalize();
        let sigma_n = ((self.sig2[0] * nv.x * nv.x
            + self.sig2[1] * nv.y * nv.y
            + self.sig2[2] * nv.z * nv.z)
            / n)
            .sqrt();
        Some(PlaneFit {
            normal: [nv.x, nv.y, nv.z],
            centroid: [reference[0] + m.x, reference[1] + m.y, reference[2] + m.z],
            rms: eig.eigenvalues[idx[0]].max(0.0).sqrt(),
            spread: eig.eigenvalues[idx[1]].max(0.0).sqrt(),
            sigma_n,
        })
    }
}

/// A square grid of cells anchored at the local origin, so cell (i, j) is the same ground in
/// every strip.
#[derive(Debug, Clone, Copy)]
pub struct Grid {
    pub cell: f64,
    /// Cell index of the first column and row.
    pub i0: i64,
    pub j0: i64,
    pub ni: usize,
    pub nj: usize,
}

impl Grid {
    /// The grid covering `points`.
    pub fn covering(points: &[[f64; 3]], cell: f64) -> Grid {
        let (mut lo, mut hi) = ([i64::MAX; 2], [i64::MIN; 2]);
        for p in points {
            for k in 0..2 {
                let c = (p[k] / cell).floor() as i64;
                lo[k] = lo[k].min(c);
                hi[k] = hi[k].max(c);
            }
        }
        if points.is_empty() {
            lo = [0, 0];
            hi = [-1, -1];
        }
        Grid {
            cell,
            i0: lo[0],
            j0: lo[1],
            ni: hi[0].saturating_sub(lo[0]).saturating_add(1).max(0) as usize,
            nj: hi[1].saturating_sub(lo[1]).saturating_add(1).max(0) as usize,
        }
    }

    /// The dense index of the cell holding `p`.
    #[inline]
    pub fn index(&self, p: &[f64; 3]) -> usize {
        let i = ((p[0] / self.cell).floor() as i64 - self.i0) as usize;
        let j = ((p[1] / self.cell).floor() as i64 - self.j0) as usize;
        j * self.ni + i
    }

    /// The block-wide key of a dense index (for overlap between strips).
    pub fn key(&self, idx: usize) -> (i64, i64) {
        (
            self.i0 + (idx % self.ni) as i64,
            self.j0 + (idx / self.ni) as i64,
        )
    }

    /// The centre of a cell at height 0: the reference its moments are about.
    pub fn centre(&self, idx: usize) -> [f64; 3] {
        let (i, j) = self.key(idx);
        [
            (i as f64 + 0.5) * self.cell,
            (j as f64 + 0.5) * self.cell,
            0.0,
        ]
    }
}

/// Most cells a point of a grid's dense counting sort ([`CellIndex::new`]); 4 B each.
pub const DENSE_CELLS_PER_POINT: u64 = 4;

/// The occupied cells of a grid and their points: `order[start[c]..start[c + 1]]` are the
/// indices of cell c's points, c counting only the cells that hold points, in the grid's dense
/// order (row by row). Memory follows the points, not the grid's bounding box: a strip flown
/// diagonally, or a few stray points far out, leave most of the box empty, and a dense index
/// of it (with a plane fit, moments and an owner per cell) asked for gigabytes.
pub struct CellIndex {
    pub grid: Grid,
    /// Dense index (`j · ni + i`, [`Grid::index`]) of each occupied cell, ascending.
    pub keys: Vec<u64>,
    pub start: Vec<u32>,
    pub order: Vec<u32>,
}

impl CellIndex {
    /// The points sorted by cell (within a cell in their own order): by a counting sort over
    /// the dense grid where it has at most [`DENSE_CELLS_PER_POINT`] cells a point (a strip
    /// flown along a grid axis) and its cells can be numbered in 32 bits, else by sorting the
    /// points' cell numbers.
    pub fn new(points: &[[f64; 3]], grid: Grid) -> CellIndex {
        let dense = (grid.ni as u64).saturating_mul(grid.nj as u64);
        if dense <= DENSE_CELLS_PER_POINT * points.len() as u64 + 1024 && dense < u32::MAX as u64 {
            return CellIndex::counted(points, grid, dense as usize);
        }
        CellIndex::sorted(points, grid)
    }

    /// The points' (cell number, index) pairs sorted, runs of one number making a cell.
    fn sorted(points: &[[f64; 3]], grid: Grid) -> CellIndex {
        let mut by_cell: Vec<(u64, u32)> = points
            .par_iter()
            .enumerate()
            .map(|(k, p)| (grid.index(p) as u64, k as u32))
            .collect();
        by_cell.par_sort_unstable();
        let mut keys = Vec::new();
        let mut start = Vec::new();
        for (at, &(key, _)) in by_cell.iter().enumerate() {
            if keys.last() != Some(&key) {
                keys.push(key);
                start.push(at as u32);
            }
        }
        start.push(by_cell.len() as u32);
        let order = by_cell.into_iter().map(|(_, k)| k).collect();
        CellIndex {
            grid,
            keys,
            start,
            order,
        }
    }

    /// The counting sort over all `cells` of the grid, then the empty ones dropped.
    fn counted(points: &[[f64; 3]], grid: Grid, cells: usize) -> CellIndex {
        let idx: Vec<u32> = points.par_iter().map(|p| grid.index(p) as u32).collect();
        let mut count = vec![0u32; cells + 1];
        for &c in &idx {
            count[c as usize + 1] += 1;
        }
        let keys: Vec<u64> = (0..cells)
            .filter(|&c| count[c + 1] > 0)
            .map(|c| c as u64)
            .collect();
        for c in 0..cells {
            count[c + 1] += count[c];
        }
        let mut fill = count.clone();
        let mut order = vec![0u32; points.len()];
        for (k, &c) in idx.iter().enumerate() {
            order[fill[c as usize] as usize] = k as u32;
            fill[c as usize] += 1;
        }
        let mut start: Vec<u32> = keys.iter().map(|&c| count[c as usize]).collect();
        start.push(points.len() as u32);
        CellIndex {
            grid,
            keys,
            start,
            order,
        }
    }

    /// Occupied cells.
    pub fn len(&self) -> usize {
        self.keys.len()
    }

    pub fn is_empty(&self) -> bool {
        self.keys.is_empty()
    }

    pub fn points(&self, cell: usize) -> &[u32] {
        &self.order[self.start[cell] as usize..self.start[cell + 1] as usize]
    }

    /// Column and row of occupied cell `c` in the grid.
    pub fn ij(&self, c: usize) -> (i64, i64) {
        let ni = self.grid.ni as u64;
        ((self.keys[c] % ni) as i64, (self.keys[c] / ni) as i64)
    }

    /// The occupied cell at column `i`, row `j`, if any.
    pub fn at(&self, i: i64, j: i64) -> Option<usize> {
        let (ni, nj) = (self.grid.ni as i64, self.grid.nj as i64);
        if !(0..ni).contains(&i) || !(0..nj).contains(&j) {
            return None;
        }
        self.keys
            .binary_search(&(j as u64 * ni as u64 + i as u64))
            .ok()
    }

    /// The centre of occupied cell `c` at height 0 ([`Grid::centre`]).
    pub fn centre(&self, c: usize) -> [f64; 3] {
        self.grid.centre(self.keys[c] as usize)
    }

    /// The block-wide key of occupied cell `c` ([`Grid::key`]).
    pub fn key(&self, c: usize) -> (i64, i64) {
        self.grid.key(self.keys[c] as usize)
    }
}

/// Moments of every cell about its centre (CPU reference; one work item per cell, so a GPU twin
/// maps one thread block per cell).
pub fn cell_moments(
    points: &[[f64; 3]],
    sigma: Option<&[[f32; 3]]>,
    cells: &CellIndex,
    default_sigma: f32,
) -> Vec<Moments> {
    (0..cells.len())
        .into_par_iter()
        .map(|c| {
            let r = cells.centre(c);
            let mut m = Moments::default();
            for &k in cells.points(c) {
                let p = points[k as usize];
                let sig = sigma.map_or([default_sigma; 3], |s| s[k as usize]);
                m.add([p[0] - r[0], p[1] - r[1], p[2] - r[2]], sig);
            }
            m
        })
        .collect()
}

/// A planar patch of one strip.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Patch {
    pub fit: PlaneFit,
    /// Indices into the strip's points, ascending: within [`RING_SIGMAS`] of the plane, the
    /// set the plane is fitted to.
    pub points: Vec<u32>,
    /// The points offered to the adjustment, ascending: within [`TIE_SIGMAS`] of the plane,
    /// clear of edges (see there).
    pub tie_points: Vec<u32>,
    /// Block-wide keys of the cells the patch grew over, sorted.
    pub cells: Vec<(i64, i64)>,
    /// Convex hull of the points, in the plane (local coordinates).
    pub outline: Vec<[f64; 3]>,
    /// Edge of the grid cells (m), to turn cell keys back into ground positions.
    pub cell_m: f64,
    /// Sums of `points` about `fit.centroid`: patches merged in matching are fitted from these,
    /// without the strip's points.
    pub moments: Moments,
}

fn angle_deg(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    let c = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]).abs().min(1.0);
    c.acos().to_degrees()
}

fn dist(fit: &PlaneFit, p: &[f64; 3]) -> f64 {
    let n = fit.normal;
    let c = fit.centroid;
    n[0] * (p[0] - c[0]) + n[1] * (p[1] - c[1]) + n[2] * (p[2] - c[2])
}

/// Extracts the planar patches of one strip (cell moments on the CPU, f64).
pub fn extract(points: &[[f64; 3]], sigma: Option<&[[f32; 3]]>, cfg: &ExtractConfig) -> Vec<Patch> {
    let cells = CellIndex::new(points, Grid::covering(points, cfg.cell_m));
    let sorted = CellOrdered::new(points, sigma, &cells);
    let moments = cell_moments(
        &sorted.points,
        sorted.sigma.as_deref(),
        &sorted.cells,
        cfg.default_sigma_m as f32,
    );
    sorted.extract(cfg, &moments)
}

/// [`extract`] with the cell moments accumulated on `gpu` when given (f32 on the device, the
/// chunks combined in f64; `shaders/cell_moments.wgsl`), else on the CPU.
pub fn extract_on(
    points: &[[f64; 3]],
    sigma: Option<&[[f32; 3]]>,
    cfg: &ExtractConfig,
    gpu: Option<&mut crate::gpu::GpuMoments>,
) -> crate::Result<Vec<Patch>> {
    let Some(gpu) = gpu else {
        return Ok(extract(points, sigma, cfg));
    };
    let cells = CellIndex::new(points, Grid::covering(points, cfg.cell_m));
    let moments = gpu.cell_moments(points, sigma, &cells, cfg.default_sigma_m as f32)?;
    Ok(extract_from_moments(points, sigma, cfg, &cells, &moments))
}

/// The patches of one strip from its cells and their moments about the cell centres
/// ([`cell_moments`] or a twin of it).
pub fn extract_from_moments(
    points: &[[f64; 3]],
    sigma: Option<&[[f32; 3]]>,
    cfg: &ExtractConfig,
    cells: &CellIndex,
    moments: &[Moments],
) -> Vec<Patch> {
    CellOrdered::new(points, sigma, cells).extract(cfg, moments)
}

/// A strip's points (and σ) copied into cell order. Every step after the cell moments visits
/// points cell by cell; in a strip's own order (or a shuffled one) a cell's points lie
/// scattered through memory, and the cache misses cost more than the copy (1 M-point bench
/// strip, best of 8: 0.294 s in the strip's order, 0.225 s in cell order, copy included).
struct CellOrdered<'a> {
    points: Vec<[f64; 3]>,
    sigma: Option<Vec<[f32; 3]>>,
    /// The same cells over the copies (`order` the identity).
    cells: CellIndex,
    /// The strip's own cell index: copy position → strip index.
    strip: &'a CellIndex,
}

impl<'a> CellOrdered<'a> {
    fn new(points: &[[f64; 3]], sigma: Option<&[[f32; 3]]>, strip: &'a CellIndex) -> Self {
        let gather = |k: &u32| points[*k as usize];
        CellOrdered {
            points: strip.order.par_iter().map(gather).collect(),
            sigma: sigma.map(|s| strip.order.par_iter().map(|&k| s[k as usize]).collect()),
            cells: CellIndex {
                grid: strip.grid,
                keys: strip.keys.clone(),
                start: strip.start.clone(),
                order: (0..points.len() as u32).collect(),
            },
            strip,
        }
    }

    /// The patches, their indices back in the strip's order (ascending).
    fn extract(&self, cfg: &ExtractConfig, moments: &[Moments]) -> Vec<Patch> {
        let mut patches = patches_in_cell_order(
            &self.points,
            self.sigma.as_deref(),
            cfg,
            &self.cells,
            moments,
        );
        let back = |idx: &mut Vec<u32>| {
            for k in idx.iter_mut() {
                *k = self.strip.order[*k as usize];
            }
            idx.sort_unstable();
        };
        patches.par_iter_mut().for_each(|p| {
            back(&mut p.points);
            back(&mut p.tie_points);
        });
        patches
    }
}

/// [`extract_from_moments`] on points held in cell order (`cells.order` the identity).
fn patches_in_cell_order(
    points: &[[f64; 3]],
    sigma: Option<&[[f32; 3]]>,
    cfg: &ExtractConfig,
    cells: &CellIndex,
    moments: &[Moments],
) -> Vec<Patch> {
    let min_spread = min_cell_spread(cfg.cell_m);
    let max_slope = cfg.max_slope_deg;
    let planar = |f: &PlaneFit| {
        f.rms <= cfg.rms_factor * f.sigma_n + cfg.rms_floor_m
            && f.normal[2].clamp(-1.0, 1.0).acos().to_degrees() <= max_slope
    };
    let fits: Vec<Option<PlaneFit>> = moments
        .par_iter()
        .enumerate()
        .map(|(c, m)| {
            if m.n < cfg.min_cell_points {
                return None;
            }
            let centre = cells.centre(c);
            let f = m.fit(centre)?;
            if !planar(&f) {
                return None;
            }
            if f.spread >= min_spread {
                return Some(f);
            }
            // The points lie on a line (one scan line: where a zigzag pattern turns, lines are
            // up to twice their mean spacing apart). The 3 × 3 cells around give the plane when
            // they are planar together and this cell's points lie on it.
            let (i, j) = cells.ij(c);
            let mut w = Moments::default();
            for dj in -1..=1 {
                for di in -1..=1 {
                    // An empty cell adds nothing.
                    let Some(nb) = cells.at(i + di, j + dj) else {
                        continue;
                    };
                    let r = cells.centre(nb);
                    w.merge(&moments[nb].about([
                        r[0] - centre[0],
                        r[1] - centre[1],
                        r[2] - centre[2],
                    ]));
                }
            }
            let wf = w.fit(centre)?;
            let tol = cfg.grow_offset_m.max(3.0 * wf.sigma_n);
            (planar(&wf)
                && wf.spread >= min_spread
                && angle_deg(&wf.normal, &f.normal) <= cfg.grow_angle_deg
                && dist(&wf, &f.centroid).abs() <= tol)
                .then_some(wf)
        })
        .collect();
    let mut seeds: Vec<usize> = (0..fits.len()).filter(|&c| fits[c].is_some()).collect();
    seeds.sort_by(|&a, &b| fits[a].unwrap().rms.total_cmp(&fits[b].unwrap().rms));
    let mut owner = vec![u32::MAX; fits.len()];
    let mut cores: Vec<(PlaneFit, Vec<usize>, u32)> = Vec::new();
    // The occupied cells of the eight around (usize::MAX fills the rest).
    let neighbours = |c: usize| {
        let (i, j) = cells.ij(c);
        let mut v = [usize::MAX; 8];
        let mut k = 0;
        for dj in -1..=1 {
            for di in -1..=1 {
                if (di, dj) == (0, 0) {
                    continue;
                }
                if let Some(nb) = cells.at(i + di, j + dj) {
                    v[k] = nb;
                    k += 1;
                }
            }
        }
        v
    };
    for &seed in &seeds {
        if owner[seed] != u32::MAX {
            continue;
        }
        let id = cores.len() as u32;
        let reference = fits[seed].unwrap().centroid;
        let rel = |c: usize| {
            let r = cells.centre(c);
            moments[c].about([
                r[0] - reference[0],
                r[1] - reference[1],
                r[2] - reference[2],
            ])
        };
        let mut acc = rel(seed);
        let mut plane = fits[seed].unwrap();
        let mut members = vec![seed];
        owner[seed] = id;
        let mut queue = std::collections::VecDeque::from([seed]);
        let mut since_fit = 0usize;
        while let Some(c) = queue.pop_front() {
            for nb in neighbours(c) {
                if nb == usize::MAX || owner[nb] != u32::MAX {
                    continue;
                }
                let Some(f) = fits[nb] else { continue };
                let tol = cfg.grow_offset_m.max(3.0 * plane.sigma_n);
                if angle_deg(&f.normal, &plane.normal) > cfg.grow_angle_deg
                    || dist(&plane, &f.centroid).abs() > tol
                {
                    continue;
                }
                owner[nb] = id;
                members.push(nb);
                acc.merge(&rel(nb));
                queue.push_back(nb);
                since_fit += 1;
                if since_fit * 4 >= members.len() {
                    plane = acc.fit(reference).unwrap_or(plane);
                    since_fit = 0;
                }
            }
        }
        plane = acc.fit(reference).unwrap_or(plane);
        let core: u32 = members.iter().map(|&c| moments[c].n).sum();
        cores.push((plane, members, core));
    }
    // Points: those of the member cells and of the ring around them that lie on the plane
    // (edge cells mix surfaces and fail the cell test, yet most of their points belong). A
    // point near two patches (a ridge, an eave) goes to the plane it is closest to, in σ.
    // A patch's cells and the unowned cells around them.
    let ring_of = |members: &[usize]| {
        let mut ring: Vec<usize> = members.to_vec();
        for &c in members {
            ring.extend(
                neighbours(c)
                    .into_iter()
                    .filter(|&nb| nb != usize::MAX && owner[nb] == u32::MAX),
            );
        }
        ring.sort_unstable();
        ring.dedup();
        ring
    };
    let bands: Vec<Option<(PlaneFit, f64, Vec<usize>)>> = cores
        .par_iter()
        .map(|(plane, members, core)| {
            ((*core as usize) >= cfg.min_core_points)
                .then(|| (*plane, RING_SIGMAS * ring_noise(plane), ring_of(members)))
        })
        .collect();
    let members_of = closest_in_band(points, cells, &bands);
    // Each patch on its own: independent, so in parallel (order kept).
    let kept: Vec<(Patch, Vec<usize>)> = cores
        .par_iter()
        .zip(members_of)
        .filter_map(|((_, members, _), pts)| {
            if pts.len() < cfg.min_patch_points {
                return None;
            }
            // Refit on all the points, then keep those still on it (the core plane came from
            // whole cells only).
            let f = fit_points(points, sigma, &pts, cfg.default_sigma_m as f32)?;
            let tol = RING_SIGMAS * ring_noise(&f);
            let pts: Vec<u32> = pts
                .into_iter()
                .filter(|&k| dist(&f, &points[k as usize]).abs() <= tol)
                .collect();
            if pts.len() < cfg.min_patch_points {
                return None;
            }
            // One pass for the final plane and the sums matching merges patches with (moved
            // to the final centroid).
            let sums = point_sums(points, sigma, &pts, f.centroid, cfg.default_sigma_m as f32);
            let fit = sums.fit(f.centroid).unwrap_or(f);
            let moments = sums.about(sub(f.centroid, fit.centroid));
            // The whole patch must be as planar as its cells: a patch grown across a shallow
            // bend (a low hip line) is not...
            let normal_sigma = fit.normal_sigma(pts.len(), normal_noise(&fit));
            if fit.rms > cfg.rms_factor * fit.sigma_n + cfg.rms_floor_m
                || fit.spread < cfg.min_spread_m
                || normal_sigma.to_degrees() > cfg.max_normal_sigma_deg
            {
                return None;
            }
            // ...nor bent: its two halves (either side of the centroid, along four
            // directions) have the same normal within their noise. Two roof faces a few
            // degrees apart (a 5° hip roof) stay within the RMS test over a small patch, not
            // within this one.
            if bent(points, sigma, &pts, &fit, cfg) {
                return None;
            }
            let mut keys: Vec<(i64, i64)> = members.iter().map(|&c| cells.key(c)).collect();
            keys.sort_unstable();
            let outline = hull_in_plane(points, &pts, &fit);
            let patch = Patch {
                fit,
                moments,
                points: pts,
                tie_points: Vec::new(),
                cells: keys,
                outline,
                cell_m: cfg.cell_m,
            };
            Some((patch, ring_of(members)))
        })
        .collect();
    let (mut patches, rings): (Vec<Patch>, Vec<Vec<usize>>) = kept.into_iter().unzip();
    // The adjustment's points: the same cells and ring, the wide band, each point to the plane
    // it is closest to in σ.
    let bands: Vec<Option<(PlaneFit, f64, Vec<usize>)>> = patches
        .iter()
        .zip(rings)
        .map(|(p, ring)| Some((p.fit, TIE_SIGMAS * tie_noise(&p.fit), ring)))
        .collect();
    let tie_of = closest_in_band(points, cells, &bands);
    patches.par_iter_mut().zip(tie_of).for_each(|(patch, tie)| {
        let tol = TIE_SIGMAS * tie_noise(&patch.fit);
        patch.tie_points = clear_of_edges(points, cells, tie, &patch.fit, tol, 1.5 * tol);
    });
    patches
}

/// For each band (a plane, its half-width and the cells it covers; `None` takes no points),
/// the points of its cells within the band, each point to the band it lies deepest in
/// (smallest |distance| / half-width; ties to the first). Candidates per band in parallel, the
/// choice in one pass.
fn closest_in_band(
    points: &[[f64; 3]],
    cells: &CellIndex,
    bands: &[Option<(PlaneFit, f64, Vec<usize>)>],
) -> Vec<Vec<u32>> {
    let candidates: Vec<Vec<(u32, f64)>> = bands
        .par_iter()
        .map(|band| {
            let Some((plane, tol, ring)) = band else {
                return Vec::new();
            };
            ring.iter()
                .flat_map(|&c| cells.points(c).iter().copied())
                .filter_map(|k| {
                    let r = dist(plane, &points[k as usize]).abs() / tol;
                    (r <= 1.0).then_some((k, r))
                })
                .collect()
        })
        .collect();
    let mut best = vec![(u32::MAX, f64::INFINITY); points.len()];
    for (id, cand) in candidates.iter().enumerate() {
        for &(k, r) in cand {
            if r < best[k as usize].1 {
                best[k as usize] = (id as u32, r);
            }
        }
    }
    let mut of: Vec<Vec<u32>> = vec![Vec::new(); bands.len()];
    for (k, &(id, _)) in best.iter().enumerate() {
        if id != u32::MAX {
            of[id as usize].push(k as u32);
        }
    }
    of
}

/// The points' noise along the normal for the adjustment's band: the patch's RMS undoes the
/// 2σ band's truncation (a Gaussian cut at ±2σ keeps an RMS of 0.88σ, hence 1.25), capped by
/// the points' σ (which also holds the strip's systematic errors), at least 1 cm.
fn tie_noise(f: &PlaneFit) -> f64 {
    f.sigma_n.min(1.25 * f.rms).max(0.01)
}

/// The points of `pts` (all within `band` of the plane `fit`) with no point farther than `off`
/// from the plane within [`EDGE_CLEARANCE_M`] of them (see there). The points off the plane are found once per cell
/// around the patch and held per cell of the patch's bounding box, so a point far from any
/// costs a look at its neighbouring cells' (empty) lists.
fn clear_of_edges(
    points: &[[f64; 3]],
    cells: &CellIndex,
    pts: Vec<u32>,
    fit: &PlaneFit,
    band: f64,
    off: f64,
) -> Vec<u32> {
    let grid = cells.grid;
    let reach = (EDGE_CLEARANCE_M / grid.cell).ceil() as i64;
    let r2 = EDGE_CLEARANCE_M * EDGE_CLEARANCE_M;
    let ij = |p: &[f64; 3]| {
        let c = grid.index(p);
        ((c % grid.ni) as i64, (c / grid.ni) as i64)
    };
    let own: Vec<(i64, i64)> = pts.iter().map(|&k| ij(&points[k as usize])).collect();
    let Some(i0) = own.iter().map(|c| c.0).min() else {
        return pts;
    };
    let (i0, j0) = (
        (i0 - reach).max(0),
        (own.iter().map(|c| c.1).min().unwrap() - reach).max(0),
    );
    let i1 = (own.iter().map(|c| c.0).max().unwrap() + reach).min(grid.ni as i64 - 1);
    let j1 = (own.iter().map(|c| c.1).max().unwrap() + reach).min(grid.nj as i64 - 1);
    let w = (i1 - i0 + 1) as usize;
    let local = |i: i64, j: i64| (j - j0) as usize * w + (i - i0) as usize;
    let n_local = w * (j1 - j0 + 1) as usize;
    // The cells within reach of any of `cells`.
    let within_reach = |cells: &mut dyn Iterator<Item = (i64, i64)>| {
        let mut marked = vec![false; n_local];
        for (i, j) in cells {
            for b in (j - reach).max(j0)..=(j + reach).min(j1) {
                for a in (i - reach).max(i0)..=(i + reach).min(i1) {
                    marked[local(a, b)] = true;
                }
            }
        }
        marked
    };
    // The cells within reach of the patch's points, then the off-plane points of each.
    let mut own_cells = own.clone();
    own_cells.sort_unstable();
    own_cells.dedup();
    let near = within_reach(&mut own_cells.into_iter());
    let mut start = vec![0u32; near.len() + 1];
    let mut foreign: Vec<u32> = Vec::new();
    for (l, &is_near) in near.iter().enumerate() {
        if is_near {
            let (a, b) = (i0 + (l % w) as i64, j0 + (l / w) as i64);
            let Some(c) = cells.at(a, b) else {
                start[l + 1] = foreign.len() as u32;
                continue;
            };
            foreign.extend(cells.points(c).iter().filter(|&&q| {
                // Farther than the clearance from the band cannot be near a point of it.
                let d = dist(fit, &points[q as usize]).abs();
                d > off && d < band + EDGE_CLEARANCE_M
            }));
        }
        start[l + 1] = foreign.len() as u32;
    }
    if foreign.is_empty() {
        return pts;
    }
    // The cells with a foreign point within reach: only their points need the distances.
    let exposed = within_reach(
        &mut (0..n_local)
            .filter(|&l| start[l + 1] > start[l])
            .map(|l| (i0 + (l % w) as i64, j0 + (l / w) as i64)),
    );
    pts.into_iter()
        .zip(own)
        .filter(|&(k, (i, j))| {
            if !exposed[local(i, j)] {
                return true;
            }
            let p = points[k as usize];
            for b in (j - reach).max(j0)..=(j + reach).min(j1) {
                for a in (i - reach).max(i0)..=(i + reach).min(i1) {
                    let l = local(a, b);
                    for &q in &foreign[start[l] as usize..start[l + 1] as usize] {
                        let x = &points[q as usize];
                        if (x[0] - p[0]).powi(2) + (x[1] - p[1]).powi(2) + (x[2] - p[2]).powi(2)
                            < r2
                        {
                            return false;
                        }
                    }
                }
            }
            true
        })
        .map(|(k, _)| k)
        .collect()
}

/// Smallest angle (deg) by which the two halves of a patch may be told apart...
pub const BENT_MIN_DEG: f64 = 1.5;
/// ...and how many of their combined normal σ the difference must exceed.
pub const BENT_SIGMAS: f64 = 3.0;

/// Whether the halves of a patch either side of its centroid, along one of four in-plane
/// directions 45° apart (a hip line runs diagonally across a face), have
/// normals further apart than max([`BENT_MIN_DEG`], [`BENT_SIGMAS`] · their σ); a half's normal
/// σ is its RMS / (spread · √n) (rad).
fn bent(
    points: &[[f64; 3]],
    sigma: Option<&[[f32; 3]]>,
    idx: &[u32],
    fit: &PlaneFit,
    cfg: &ExtractConfig,
) -> bool {
    let (u, v) = plane_axes(&fit.normal);
    let c = fit.centroid;
    let h = std::f64::consts::FRAC_1_SQRT_2;
    let diag = |s: f64| [0, 1, 2].map(|i| h * (u[i] + s * v[i]));
    let axes = [u, v, diag(1.0), diag(-1.0)];
    // One pass: the two halves along every axis, summed about the centroid.
    let ds = cfg.default_sigma_m as f32;
    let mut halves = [[Moments::default(); 2]; 4];
    for &k in idx {
        let p = points[k as usize];
        let q = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
        let sig = sigma.map_or([ds; 3], |s| s[k as usize]);
        for (axis, half) in axes.iter().zip(halves.iter_mut()) {
            let t = q[0] * axis[0] + q[1] * axis[1] + q[2] * axis[2];
            half[usize::from(t >= 0.0)].add(q, sig);
        }
    }
    halves.iter().any(|[a, b]| {
        if a.n < 10 || b.n < 10 {
            return false;
        }
        let (Some(fa), Some(fb)) = (a.fit(c), b.fit(c)) else {
            return false;
        };
        let sig = |f: &PlaneFit, n: u32| f.normal_sigma(n as usize, f.rms.max(0.005));
        let s = sig(&fa, a.n).hypot(sig(&fb, b.n)).to_degrees();
        angle_deg(&fa.normal, &fb.normal) > BENT_MIN_DEG.max(BENT_SIGMAS * s)
    })
}

/// The plane of the listed points, summed about their first point.
pub fn fit_points(
    points: &[[f64; 3]],
    sigma: Option<&[[f32; 3]]>,
    idx: &[u32],
    default_sigma: f32,
) -> Option<PlaneFit> {
    let r = points[*idx.first()? as usize];
    point_sums(points, sigma, idx, r, default_sigma).fit(r)
}

/// The moments of the listed points about `reference`.
pub fn point_sums(
    points: &[[f64; 3]],
    sigma: Option<&[[f32; 3]]>,
    idx: &[u32],
    reference: [f64; 3],
    default_sigma: f32,
) -> Moments {
    let r = reference;
    let mut m = Moments::default();
    for &k in idx {
        let p = points[k as usize];
        m.add(
            [p[0] - r[0], p[1] - r[1], p[2] - r[2]],
            sigma.map_or([default_sigma; 3], |s| s[k as usize]),
        );
    }
    m
}

/// In-plane axes u, v orthogonal to n.
pub fn plane_axes(n: &[f64; 3]) -> ([f64; 3], [f64; 3]) {
    let n = Vector3::from(*n);
    let a = if n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let u = n.cross(&a).normalize();
    let v = n.cross(&u);
    (u.into(), v.into())
}

/// Convex hull (monotone chain) of the points projected into the plane, back in 3D on it.
fn hull_in_plane(points: &[[f64; 3]], idx: &[u32], fit: &PlaneFit) -> Vec<[f64; 3]> {
    let (u, v) = plane_axes(&fit.normal);
    let c = fit.centroid;
    let dot = |a: &[f64; 3], b: &[f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let mut uv: Vec<[f64; 2]> = idx
        .iter()
        .map(|&k| {
            let p = points[k as usize];
            let q = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
            [dot(&q, &u), dot(&q, &v)]
        })
        .collect();
    uv.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    uv.dedup();
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut h: Vec<[f64; 2]> = Vec::with_capacity(2 * uv.len());
    for pass in 0..2 {
        let base = h.len();
        let iter: Box<dyn Iterator<Item = &[f64; 2]>> = if pass == 0 {
            Box::new(uv.iter())
        } else {
            Box::new(uv.iter().rev())
        };
        for &p in iter {
            while h.len() >= base + 2 && cross(h[h.len() - 2], h[h.len() - 1], p) <= 0.0 {
                h.pop();
            }
            h.push(p);
        }
        h.pop();
    }
    h.iter()
        .map(|q| {
            [
                c[0] + q[0] * u[0] + q[1] * v[0],
                c[1] + q[0] * u[1] + q[1] * v[1],
                c[2] + q[0] * u[2] + q[1] * v[2],
            ]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The counting sort and the sort of cell numbers index the same cells and points, in the
    /// same order, and each cell holds exactly the points inside it.
    #[test]
    fn both_cell_sorts_agree_and_hold_each_point_in_its_cell() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        // A band 45° across its box: two thirds of the box's cells are empty.
        let pts: Vec<[f64; 3]> = (0..20_000)
            .map(|_| {
                let (u, v): (f64, f64) =
                    (rng.random_range(0.0..300.0), rng.random_range(-20.0..20.0));
                [u + v, u - v, 0.0]
            })
            .collect();
        let grid = Grid::covering(&pts, 1.7);
        let dense = grid.ni * grid.nj;
        let (a, b) = (
            CellIndex::counted(&pts, grid, dense),
            CellIndex::sorted(&pts, grid),
        );
        assert_eq!(a.keys, b.keys);
        assert_eq!(a.start, b.start);
        assert_eq!(a.order, b.order);
        assert!(a.len() < dense / 2, "{} of {dense}", a.len());
        let mut seen = 0;
        for c in 0..a.len() {
            let (i, j) = a.ij(c);
            assert_eq!(a.at(i, j), Some(c));
            let points = a.points(c);
            assert!(!points.is_empty());
            // In the points' own order within a cell.
            assert!(points.windows(2).all(|w| w[0] < w[1]));
            for &k in points {
                assert_eq!(grid.index(&pts[k as usize]) as u64, a.keys[c]);
            }
            seen += points.len();
        }
        assert_eq!(seen, pts.len());
        // Outside the grid, and an empty cell inside it: none.
        assert_eq!(a.at(-1, 0), None);
        assert_eq!(a.at(grid.ni as i64, 0), None);
        let empty = (0..grid.ni as i64)
            .find(|&i| a.at(i, 0).is_none())
            .expect("an empty cell on the first row");
        assert_eq!(a.at(empty, 0), None);
    }

    #[test]
    fn shifted_moments_fit_the_same_plane() {
        let pts: Vec<[f64; 3]> = (0..50)
            .map(|k| {
                let (x, y) = ((k % 7) as f64 * 0.3, (k / 7) as f64 * 0.4);
                [x, y, 0.2 * x - 0.1 * y + 3.0]
            })
            .collect();
        let mut a = Moments::default();
        for p in &pts {
            a.add(*p, [0.02; 3]);
        }
        let b = a.about([-1.0, 2.0, -3.0]);
        let fa = a.fit([0.0; 3]).unwrap();
        let fb = b.fit([1.0, -2.0, 3.0]).unwrap();
        assert!(angle_deg(&fa.normal, &fb.normal) < 1e-6);
        assert!(fa.rms < 1e-6 && (fa.sigma_n - 0.02).abs() < 1e-9);
        for k in 0..3 {
            assert!((fa.centroid[k] - fb.centroid[k]).abs() < 1e-9);
        }
        let want = Vector3::new(-0.2, 0.1, 1.0).normalize();
        assert!(angle_deg(&fa.normal, &want.into()) < 1e-6);
    }

    #[test]
    fn hull_of_a_square_has_its_corners() {
        let pts: Vec<[f64; 3]> = (0..121)
            .map(|k| [(k % 11) as f64, (k / 11) as f64, 1.0])
            .collect();
        let idx: Vec<u32> = (0..121).collect();
        let f = fit_points(&pts, None, &idx, 0.03).unwrap();
        let h = hull_in_plane(&pts, &idx, &f);
        assert_eq!(h.len(), 4, "{h:?}");
    }
}
