//! The CPU twin of `shaders/cell_moments.wgsl`, and the host side both share: packing the
//! points, sorted by cell, into chunks of f32 offsets from a per-cell reference, and combining
//! the per-chunk partial sums in f64.
//!
//! Keep in sync with shaders/cell_moments.wgsl: the structs below mirror the shader's structs
//! field by field (`#[repr(C)]`, all 4-byte fields, so no padding on either side), and
//! [`cell_moments_f32`] is the kernel written in Rust — one work item per cell of the chunk, its
//! points summed in sorted order with the same f32 operations — so a difference is a bug.
//!
//! Precision (ARCHITECTURE.md "GPU precision"): absolute coordinates stay f64 on the host. Each
//! cell's reference is its centre in x, y and the height of its first point (in sort order), so
//! the kernel sees offsets of at most a cell edge across and a few metres up: an f32 offset
//! rounds at ~0.1 µm, and a cell's sums (tens of points) lose ~10⁻⁷ relative. A chunk is a
//! contiguous range of the sorted points; a cell cut by a chunk boundary gets one partial sum per
//! chunk, each about the same reference, added on the host in f64. The host then moves every
//! cell's sums to its centre at height 0 ([`Moments::about`], f64), which is where the f64
//! reference ([`super::extract::cell_moments`]) has them.

#![allow(clippy::needless_range_loop)]

use bytemuck::{Pod, Zeroable};
use rayon::prelude::*;

use super::extract::{CellIndex, Moments};

/// Threads per workgroup. Keep in sync with `@workgroup_size` in shaders/cell_moments.wgsl.
pub const WORKGROUP_SIZE: u32 = 64;

/// Points per chunk by default: 4 Mi points is 96 MiB, under lavapipe's 128 MiB binding limit.
pub const DEFAULT_CHUNK_POINTS: usize = 1 << 22;

/// Per-chunk constants. Keep in sync with `struct Params` in shaders/cell_moments.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, Default)]
pub struct Params {
    /// Cells of this chunk (`offsets` holds one more).
    pub n_cells: u32,
    pub n_points: u32,
    pub _pad: [u32; 2],
}

/// One point: its offset from its cell's reference and its σ per axis. Keep in sync with
/// `struct Point` in shaders/cell_moments.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, Default)]
pub struct GpuPoint {
    pub q: [f32; 3],
    pub sigma: [f32; 3],
}

/// One cell's partial sums over one chunk. Keep in sync with `struct CellSums` in
/// shaders/cell_moments.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, Default, PartialEq)]
pub struct CellSums {
    pub n: u32,
    pub s: [f32; 3],
    /// xx, xy, xz, yy, yz, zz.
    pub ss: [f32; 6],
    pub sig2: [f32; 3],
    pub _pad: [u32; 3],
}

/// A chunk packed for the kernel: the sorted points `points` (positions in
/// [`CellIndex::order`]) of cells `first_cell..first_cell + offsets.len() - 1`.
#[derive(Debug, Clone, Default)]
pub struct Chunk {
    pub first_cell: usize,
    pub params: Params,
    /// Chunk-local start of each cell's points, plus the end.
    pub offsets: Vec<u32>,
    pub points: Vec<GpuPoint>,
}

/// What the host keeps between packing and combining: each cell's reference.
pub struct Host<'a> {
    pub points: &'a [[f64; 3]],
    pub sigma: Option<&'a [[f32; 3]]>,
    pub cells: &'a CellIndex,
    pub default_sigma: f32,
    /// Per cell: centre x, y and the height of its first point.
    pub reference: Vec<[f64; 3]>,
}

impl<'a> Host<'a> {
    pub fn new(
        points: &'a [[f64; 3]],
        sigma: Option<&'a [[f32; 3]]>,
        cells: &'a CellIndex,
        default_sigma: f32,
    ) -> Host<'a> {
        let n_cells = cells.len();
        let reference = (0..n_cells)
            .into_par_iter()
            .map(|c| {
                let r = cells.centre(c);
                let z = cells
                    .points(c)
                    .first()
                    .map_or(0.0, |&k| points[k as usize][2]);
                [r[0], r[1], z]
            })
            .collect();
        Host {
            points,
            sigma,
            cells,
            default_sigma,
            reference,
        }
    }

    /// The chunks' ranges of sorted points: at most `chunk_points` each, and at most
    /// `max_cells` cells each (the dispatch limit); empty cells cost nothing but a slot.
    pub fn chunks(&self, chunk_points: usize, max_cells: usize) -> Vec<std::ops::Range<usize>> {
        let total = self.cells.order.len();
        let chunk_points = chunk_points.max(1);
        let start = &self.cells.start;
        let mut v = Vec::new();
        let mut p0 = 0usize;
        while p0 < total {
            let mut p1 = (p0 + chunk_points).min(total);
            // The cells this range touches; shrink it when they are too many.
            let c0 = cell_of(start, p0);
            let c1 = cell_of(start, p1 - 1);
            if c1 - c0 + 1 > max_cells {
                p1 = start[c0 + max_cells] as usize;
                if p1 <= p0 {
                    p1 = p0 + 1;
                }
            }
            v.push(p0..p1);
            p0 = p1;
        }
        v
    }

    /// Packs the sorted points `range` into `out`.
    pub fn pack(&self, range: std::ops::Range<usize>, out: &mut Chunk) {
        let start = &self.cells.start;
        out.points.clear();
        out.offsets.clear();
        if range.is_empty() {
            out.params = Params::default();
            return;
        }
        let c0 = cell_of(start, range.start);
        let c1 = cell_of(start, range.end - 1);
        out.first_cell = c0;
        for c in c0..=c1 {
            out.offsets.push(
                (start[c] as usize).clamp(range.start, range.end) as u32 - range.start as u32,
            );
        }
        out.offsets.push((range.end - range.start) as u32);
        let order = &self.cells.order[range.clone()];
        let mut c = c0;
        for (j, &k) in order.iter().enumerate() {
            while out.offsets[c + 1 - c0] as usize <= j {
                c += 1;
            }
            let p = self.points[k as usize];
            let r = self.reference[c];
            out.points.push(GpuPoint {
                q: [
                    (p[0] - r[0]) as f32,
                    (p[1] - r[1]) as f32,
                    (p[2] - r[2]) as f32,
                ],
                sigma: self
                    .sigma
                    .map_or([self.default_sigma; 3], |s| s[k as usize]),
            });
        }
        out.params = Params {
            n_cells: (c1 - c0 + 1) as u32,
            n_points: out.points.len() as u32,
            _pad: [0; 2],
        };
    }

    /// Adds a chunk's partial sums (about each cell's reference) into `acc`, in f64.
    pub fn combine(&self, chunk: &Chunk, sums: &[CellSums], acc: &mut [Moments]) {
        for (i, s) in sums.iter().enumerate().take(chunk.params.n_cells as usize) {
            acc[chunk.first_cell + i].merge(&Moments {
                n: s.n,
                s: s.s.map(f64::from),
                ss: s.ss.map(f64::from),
                sig2: s.sig2.map(f64::from),
            });
        }
    }

    /// Moves every cell's sums from its reference to its centre at height 0, where
    /// [`super::extract::cell_moments`] has them.
    pub fn to_centres(&self, about_reference: &[Moments]) -> Vec<Moments> {
        about_reference
            .par_iter()
            .zip(&self.reference)
            .map(|(m, r)| m.about([0.0, 0.0, r[2]]))
            .collect()
    }
}

/// The cell holding sorted position `p` (the last cell starting at or before it).
fn cell_of(start: &[u32], p: usize) -> usize {
    start.partition_point(|&s| s as usize <= p) - 1
}

/// The kernel on the CPU: for each cell of the chunk (a work item), the f32 sums of its points
/// in order. Keep in sync with shaders/cell_moments.wgsl.
pub fn cell_moments_f32(
    params: &Params,
    offsets: &[u32],
    points: &[GpuPoint],
    out: &mut [CellSums],
) {
    out[..params.n_cells as usize]
        .par_iter_mut()
        .enumerate()
        .for_each(|(c, o)| {
            let mut r = CellSums::default();
            let (a, b) = (offsets[c], offsets[c + 1]);
            for k in a..b {
                let p = points[k as usize];
                let (x, y, z) = (p.q[0], p.q[1], p.q[2]);
                r.s[0] += x;
                r.s[1] += y;
                r.s[2] += z;
                r.ss[0] += x * x;
                r.ss[1] += x * y;
                r.ss[2] += x * z;
                r.ss[3] += y * y;
                r.ss[4] += y * z;
                r.ss[5] += z * z;
                r.sig2[0] += p.sigma[0] * p.sigma[0];
                r.sig2[1] += p.sigma[1] * p.sigma[1];
                r.sig2[2] += p.sigma[2] * p.sigma[2];
            }
            r.n = b - a;
            *o = r;
        });
}

/// Every cell's moments about its reference ([`Host::reference`]) through the twin, chunk by
/// chunk, combined in f64.
pub fn cell_moments_twin_about_reference(host: &Host, chunk_points: usize) -> Vec<Moments> {
    let mut acc = vec![Moments::default(); host.reference.len()];
    let mut chunk = Chunk::default();
    let mut sums = Vec::new();
    for range in host.chunks(chunk_points, usize::MAX) {
        host.pack(range, &mut chunk);
        sums.clear();
        sums.resize(chunk.params.n_cells as usize, CellSums::default());
        cell_moments_f32(&chunk.params, &chunk.offsets, &chunk.points, &mut sums);
        host.combine(&chunk, &sums, &mut acc);
    }
    acc
}

/// Every cell's moments about its centre, through the f32 twin: the drop-in for
/// [`super::extract::cell_moments`].
pub fn cell_moments_twin(
    points: &[[f64; 3]],
    sigma: Option<&[[f32; 3]]>,
    cells: &CellIndex,
    default_sigma: f32,
) -> Vec<Moments> {
    let host = Host::new(points, sigma, cells, default_sigma);
    host.to_centres(&cell_moments_twin_about_reference(
        &host,
        DEFAULT_CHUNK_POINTS,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planes::extract::{Grid, cell_moments};

    fn cloud() -> Vec<[f64; 3]> {
        (0..5000)
            .map(|k| {
                let (x, y) = ((k * 37 % 101) as f64 * 0.31, (k * 53 % 97) as f64 * 0.29);
                [
                    x - 15.0,
                    y - 14.0,
                    120.0 + 0.1 * x - 0.05 * y + 0.01 * ((k % 7) as f64),
                ]
            })
            .collect()
    }

    #[test]
    fn chunks_cut_cells_and_the_partial_sums_add_up_in_f64() {
        let pts = cloud();
        let cells = CellIndex::new(&pts, Grid::covering(&pts, 2.0));
        let want = cell_moments(&pts, None, &cells, 0.03);
        let host = Host::new(&pts, None, &cells, 0.03);
        // 333 points per chunk cuts many cells in two; 7 cells per chunk forces short chunks.
        for (cp, mc) in [(333, usize::MAX), (100_000, 7), (1, usize::MAX)] {
            let ranges = host.chunks(cp, mc);
            assert_eq!(ranges.first().unwrap().start, 0);
            assert_eq!(ranges.last().unwrap().end, pts.len());
            let mut acc = vec![Moments::default(); host.reference.len()];
            let mut chunk = Chunk::default();
            for r in ranges {
                host.pack(r, &mut chunk);
                assert!(chunk.params.n_cells as usize <= mc);
                let mut sums = vec![CellSums::default(); chunk.params.n_cells as usize];
                cell_moments_f32(&chunk.params, &chunk.offsets, &chunk.points, &mut sums);
                host.combine(&chunk, &sums, &mut acc);
            }
            let got = host.to_centres(&acc);
            for (g, w) in got.iter().zip(&want) {
                assert_eq!(g.n, w.n);
                // Each product sum against its Cauchy-Schwarz scale √(Σaa·Σbb): f32 rounding
                // of the offsets about the reference stays below 1e-6 of it.
                const PAIRS: [(usize, usize); 6] = [(0, 0), (0, 3), (0, 5), (3, 3), (3, 5), (5, 5)];
                for (k, (a, b)) in PAIRS.iter().enumerate() {
                    let scale = (w.ss[*a].abs() * w.ss[*b].abs()).sqrt();
                    assert!(
                        (g.ss[k] - w.ss[k]).abs() <= 1e-6 * scale + 1e-6,
                        "{g:?} {w:?}"
                    );
                }
            }
        }
    }
}
