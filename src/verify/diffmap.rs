//! Strip-to-strip height differences (ADJUSTMENT.md §7): every strip's last and single returns
//! on one grid shared by the block; per cell a least-squares plane z = a + b·dx + c·dy about the
//! cell centre gives a robust height where the surface is smooth. A cell counts only with at
//! least [`DiffConfig::min_points`] returns, a plane-fit RMS of at most
//! [`DiffConfig::max_rms_m`] (vegetation, roof edges and walls fail it) and a slope of at most
//! [`DiffConfig::max_slope_deg`]. Where two strips both have such a cell, the difference
//! h_B − h_A is the raster value.
//!
//! Each strip keeps its heights only on its own window of the block grid ([`Grid::window`]:
//! the cells its header's extent covers), so a set of strips holds about the block's area
//! times its overlap, not the block's area per strip.

use std::path::Path;

use nalgebra::{Matrix3, Vector3};
use serde_json::{Value, json};

use super::Stats;
use crate::Result;
use crate::io::las::LasPoint;
use crate::report::plot::{ColourScale, Panel, Raster, raster_panels};

/// How cells are judged.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiffConfig {
    /// Cell edge (m).
    pub cell_m: f64,
    pub min_points: u32,
    pub max_rms_m: f64,
    pub max_slope_deg: f64,
    /// A strip pair with fewer common cells does not overlap (no raster).
    pub min_common_cells: usize,
}

impl Default for DiffConfig {
    fn default() -> Self {
        DiffConfig {
            cell_m: 2.0,
            min_points: 5,
            max_rms_m: 0.12,
            max_slope_deg: 50.0,
            min_common_cells: 50,
        }
    }
}

impl DiffConfig {
    /// A cell edge for a point density (points per m²): about 12 last returns per cell,
    /// rounded to 0.5 m, from 1 to 5 m.
    pub fn cell_for_density(density: f64) -> f64 {
        if !(density.is_finite() && density > 0.0) {
            return 2.0;
        }
        ((12.0 / density).sqrt() * 2.0).round().clamp(2.0, 10.0) / 2.0
    }
}

/// The block's grid: origin (south-west corner) and size; or a strip's window of it.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Grid {
    pub origin: [f64; 2],
    pub cell: f64,
    pub width: usize,
    pub height: usize,
}

impl Grid {
    /// The grid covering `min..max` (x, y) with cells of `cell` on multiples of the cell.
    pub fn covering(min: [f64; 2], max: [f64; 2], cell: f64) -> Grid {
        let ox = (min[0] / cell).floor() * cell;
        let oy = (min[1] / cell).floor() * cell;
        Grid {
            origin: [ox, oy],
            cell,
            width: ((max[0] - ox) / cell).floor() as usize + 1,
            height: ((max[1] - oy) / cell).floor() as usize + 1,
        }
    }

    /// The window of this grid holding `min..max` (x, y), clamped to the grid: the same
    /// cells, at their place in the grid ([`Grid::offset_in`]).
    pub fn window(&self, min: [f64; 2], max: [f64; 2]) -> Grid {
        let cell_of = |v: f64, o: f64, n: usize| {
            let c = ((v - o) / self.cell).floor();
            if c.is_nan() {
                0
            } else {
                c.clamp(0.0, n.saturating_sub(1) as f64) as usize
            }
        };
        let (c0, c1) = (
            cell_of(min[0], self.origin[0], self.width),
            cell_of(max[0], self.origin[0], self.width),
        );
        let (r0, r1) = (
            cell_of(min[1], self.origin[1], self.height),
            cell_of(max[1], self.origin[1], self.height),
        );
        let (c1, r1) = (c1.max(c0), r1.max(r0));
        Grid {
            origin: [
                self.origin[0] + c0 as f64 * self.cell,
                self.origin[1] + r0 as f64 * self.cell,
            ],
            cell: self.cell,
            width: c1 - c0 + 1,
            height: r1 - r0 + 1,
        }
    }

    /// Column and row of this window's first cell in `grid`.
    pub fn offset_in(&self, grid: &Grid) -> (usize, usize) {
        let at = |o: f64, g: f64| ((o - g) / grid.cell).round().max(0.0) as usize;
        (
            at(self.origin[0], grid.origin[0]),
            at(self.origin[1], grid.origin[1]),
        )
    }

    /// Cells.
    pub fn cells(&self) -> usize {
        self.width * self.height
    }

    fn index(&self, x: f64, y: f64) -> Option<usize> {
        let c = (x - self.origin[0]) / self.cell;
        let r = (y - self.origin[1]) / self.cell;
        if c < 0.0 || r < 0.0 {
            return None;
        }
        let (c, r) = (c as usize, r as usize);
        (c < self.width && r < self.height).then(|| r * self.width + c)
    }

    fn centre(&self, i: usize) -> [f64; 2] {
        let (c, r) = (i % self.width, i / self.width);
        [
            self.origin[0] + (c as f64 + 0.5) * self.cell,
            self.origin[1] + (r as f64 + 0.5) * self.cell,
        ]
    }
}

/// Per cell moments of (1, dx, dy) and z about the cell centre, z relative to `z0`.
#[derive(Clone, Copy, Default)]
struct Moments {
    n: u32,
    s: [f64; 9], // Σdx Σdy Σz Σdx² Σdxdy Σdy² Σdx·z Σdy·z Σz²
}

/// Bytes per grid cell of one strip's [`HeightSums`] (one strip at a time is summed).
pub const SUMS_BYTES_PER_CELL: usize = std::mem::size_of::<Moments>();

/// One strip's smooth-surface heights on the grid (NaN: no smooth surface there), summed point
/// by point while the strip streams past: memory is the grid's.
pub struct HeightSums<'g> {
    grid: &'g Grid,
    /// Heights are summed relative to the first point's, for the f64 sums' precision.
    z0: Option<f64>,
    m: Vec<Moments>,
}

impl<'g> HeightSums<'g> {
    pub fn new(grid: &'g Grid) -> Self {
        HeightSums {
            grid,
            z0: None,
            m: vec![Moments::default(); grid.width * grid.height],
        }
    }

    /// Adds a point (last and single returns only).
    pub fn add(&mut self, p: &LasPoint) {
        let z0 = *self.z0.get_or_insert(p.z);
        if p.return_number < p.number_of_returns {
            return;
        }
        let Some(i) = self.grid.index(p.x, p.y) else {
            return;
        };
        let c = self.grid.centre(i);
        let (dx, dy, z) = (p.x - c[0], p.y - c[1], p.z - z0);
        let e = &mut self.m[i];
        e.n += 1;
        let s = &mut e.s;
        s[0] += dx;
        s[1] += dy;
        s[2] += z;
        s[3] += dx * dx;
        s[4] += dx * dy;
        s[5] += dy * dy;
        s[6] += dx * z;
        s[7] += dy * z;
        s[8] += z * z;
    }

    /// Each cell's height: a plane fitted to its points, NaN where it is too rough or steep.
    pub fn heights(&self, cfg: &DiffConfig) -> Vec<f32> {
        let z0 = self.z0.unwrap_or(0.0);
        let max_grad = cfg.max_slope_deg.to_radians().tan();
        self.m
            .iter()
            .map(|e| {
                if e.n < cfg.min_points.max(4) {
                    return f32::NAN;
                }
                let s = &e.s;
                let n = e.n as f64;
                let a = Matrix3::new(n, s[0], s[1], s[0], s[3], s[4], s[1], s[4], s[5]);
                let b = Vector3::new(s[2], s[6], s[7]);
                let Some(beta) = a.cholesky().map(|c| c.solve(&b)) else {
                    return f32::NAN;
                };
                let ss = (s[8] - beta.dot(&b)).max(0.0);
                let rms = (ss / (n - 3.0)).sqrt();
                let grad = (beta[1] * beta[1] + beta[2] * beta[2]).sqrt();
                if rms > cfg.max_rms_m || grad > max_grad {
                    return f32::NAN;
                }
                (beta[0] + z0) as f32
            })
            .collect()
    }
}

/// The difference raster of one strip pair.
#[derive(Debug, Clone)]
pub struct PairDiff {
    pub a: String,
    pub b: String,
    /// h_b − h_a (m), cropped to the common cells.
    pub raster: Raster,
    pub stats: Stats,
    pub median: f64,
    pub p05: f64,
    pub p95: f64,
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let x = q * (sorted.len() - 1) as f64;
    let (i, f) = (x.floor() as usize, x.fract());
    if i + 1 < sorted.len() {
        sorted[i] * (1.0 - f) + sorted[i + 1] * f
    } else {
        sorted[i]
    }
}

/// One strip's heights on its window of the block grid.
#[derive(Debug, Clone, Copy)]
pub struct Heights<'a> {
    pub name: &'a str,
    pub window: &'a Grid,
    pub values: &'a [f32],
}

/// The difference of two strips' heights, `None` when they share too few cells. The raster is
/// cropped to the common cells, in the block `grid`'s places.
pub fn pair_diff(
    a: Heights<'_>,
    b: Heights<'_>,
    grid: &Grid,
    cfg: &DiffConfig,
) -> Option<PairDiff> {
    let (ac, ar) = a.window.offset_in(grid);
    let (bc, br) = b.window.offset_in(grid);
    // The windows' overlap, in block cells.
    let (lo_c, lo_r) = (ac.max(bc), ar.max(br));
    let hi_c = (ac + a.window.width).min(bc + b.window.width);
    let hi_r = (ar + a.window.height).min(br + b.window.height);
    let at = |h: &Heights<'_>, (oc, or): (usize, usize), c: usize, r: usize| {
        h.values[(r - or) * h.window.width + (c - oc)]
    };
    let (mut c0, mut r0, mut c1, mut r1) = (usize::MAX, usize::MAX, 0, 0);
    let mut cells = Vec::new();
    for r in lo_r..hi_r {
        for c in lo_c..hi_c {
            let (ha, hb) = (at(&a, (ac, ar), c, r), at(&b, (bc, br), c, r));
            if ha.is_finite() && hb.is_finite() {
                c0 = c0.min(c);
                r0 = r0.min(r);
                c1 = c1.max(c);
                r1 = r1.max(r);
                cells.push((c, r, (hb - ha) as f64));
            }
        }
    }
    if cells.len() < cfg.min_common_cells {
        return None;
    }
    let (w, h) = (c1 - c0 + 1, r1 - r0 + 1);
    let mut raster = Raster::new(
        [
            grid.origin[0] + c0 as f64 * grid.cell,
            grid.origin[1] + r0 as f64 * grid.cell,
        ],
        grid.cell,
        w,
        h,
    );
    let mut stats = Stats::default();
    let mut d = Vec::with_capacity(cells.len());
    for &(c, r, v) in &cells {
        raster.set(c - c0, r - r0, v as f32);
        stats.push(v);
        d.push(v);
    }
    d.sort_by(f64::total_cmp);
    Some(PairDiff {
        a: a.name.to_string(),
        b: b.name.to_string(),
        raster,
        stats,
        median: quantile(&d, 0.5),
        p05: quantile(&d, 0.05),
        p95: quantile(&d, 0.95),
    })
}

impl PairDiff {
    /// A colour range symmetric about 0 that shows most of the differences: the larger of
    /// |p05| and |p95|, at least 2 cm, rounded up to the centimetre.
    pub fn symmetric_range(&self) -> f64 {
        let m = self.p05.abs().max(self.p95.abs()).max(0.02);
        (m * 100.0).ceil() / 100.0
    }

    /// Draws the raster on a blue-white-red scale of ±`range` metres.
    pub fn plot(&self, path: &Path, label: &str, range: f64) -> Result<()> {
        let title = format!(
            "Height difference {} − {} ({label}): mean {:+.3} m, RMS {:.3} m, {} cells of {} m",
            self.b,
            self.a,
            self.stats.mean(),
            self.stats.rms(),
            self.stats.count,
            self.raster.cell
        );
        raster_panels(
            path,
            &title,
            "m",
            &[Panel::new(
                format!("{} − {}, smooth surfaces only (grey: none)", self.b, self.a),
                &self.raster,
                ColourScale::Diverging,
            )
            .with_range(-range, range)],
        )
    }

    /// Writes the raster as a float32 GeoTIFF (`tiff` crate; GeoTIFF 1.0 keys: projected model,
    /// pixel is area, EPSG `epsg` when known; NaN = no data, GDAL_NODATA "nan"), atomically.
    pub fn write_geotiff(&self, path: &Path, epsg: Option<u32>) -> Result<()> {
        write_geotiff(path, &self.raster, epsg)
    }

    pub fn to_json(&self) -> Value {
        json!({
            "a": self.a, "b": self.b, "what": "h_b − h_a (m) per cell",
            "cells": self.stats.count, "cell_m": self.raster.cell,
            "mean_m": self.stats.mean(), "rms_m": self.stats.rms(), "std_m": self.stats.std(),
            "min_m": self.stats.min, "max_m": self.stats.max,
            "median_m": self.median, "p05_m": self.p05, "p95_m": self.p95,
        })
    }
}

/// Writes `raster` (row 0 south) as a north-up float32 GeoTIFF.
pub fn write_geotiff(path: &Path, raster: &Raster, epsg: Option<u32>) -> Result<()> {
    use tiff::encoder::{TiffEncoder, colortype::Gray32Float};
    use tiff::tags::Tag;
    let (w, h) = (raster.width, raster.height);
    if w == 0 || h == 0 || raster.values.len() != w * h {
        return Err(crate::Error::Internal(format!(
            "GeoTIFF of {w} × {h} cells with {} values",
            raster.values.len()
        )));
    }
    // North-up: the file's first row is the raster's last (northern-most).
    let mut data = Vec::with_capacity(w * h);
    for r in (0..h).rev() {
        data.extend_from_slice(&raster.values[r * w..(r + 1) * w]);
    }
    let north = raster.origin[1] + h as f64 * raster.cell;
    // GeoKeyDirectory: version 1.1.0, then (key, location, count, value) per key.
    let mut keys: Vec<u16> = vec![1, 1, 0, 0, 1024, 0, 1, 1, 1025, 0, 1, 1];
    if let Some(code) = epsg.and_then(|e| u16::try_from(e).ok()) {
        keys.extend([3072, 0, 1, code]);
    }
    keys[3] = ((keys.len() - 4) / 4) as u16;
    let tiff_err =
        |e: tiff::TiffError| crate::Error::io(path, std::io::Error::other(e.to_string()));
    let mut file = crate::io::atomic::AtomicFile::create(path)?;
    {
        let mut enc = TiffEncoder::new(file.writer()).map_err(tiff_err)?;
        let mut img = enc
            .new_image::<Gray32Float>(w as u32, h as u32)
            .map_err(tiff_err)?;
        let d = img.encoder();
        d.write_tag(
            Tag::ModelPixelScaleTag,
            &[raster.cell, raster.cell, 0.0][..],
        )
        .map_err(tiff_err)?;
        d.write_tag(
            Tag::ModelTiepointTag,
            &[0.0, 0.0, 0.0, raster.origin[0], north, 0.0][..],
        )
        .map_err(tiff_err)?;
        d.write_tag(Tag::GeoKeyDirectoryTag, &keys[..])
            .map_err(tiff_err)?;
        d.write_tag(Tag::GdalNodata, "nan").map_err(tiff_err)?;
        img.write_data(&data).map_err(tiff_err)?;
    }
    file.commit()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A strip's heights from all its points at once.
    fn strip_heights(points: &[LasPoint], grid: &Grid, cfg: &DiffConfig) -> Vec<f32> {
        let mut sums = HeightSums::new(grid);
        for p in points {
            sums.add(p);
        }
        sums.heights(cfg)
    }

    fn pt(x: f64, y: f64, z: f64) -> LasPoint {
        LasPoint {
            x,
            y,
            z,
            return_number: 1,
            number_of_returns: 1,
            ..Default::default()
        }
    }

    #[test]
    fn a_sloped_plane_shifted_by_5cm_gives_5cm_and_rough_cells_drop() {
        let grid = Grid::covering([0.0, 0.0], [39.9, 39.9], 2.0);
        let cfg = DiffConfig::default();
        let surface = |x: f64, y: f64| 100.0 + 0.2 * x - 0.1 * y;
        let mut a = Vec::new();
        let mut b = Vec::new();
        for i in 0..160 {
            for j in 0..160 {
                let (x, y) = (i as f64 * 0.25 + 0.1, j as f64 * 0.25 + 0.05);
                // Rough (vegetation-like) in the western quarter for strip a.
                let rough = if x < 10.0 && (i + j) % 2 == 0 {
                    1.0
                } else {
                    0.0
                };
                a.push(pt(x, y, surface(x, y) + rough));
                b.push(pt(x + 0.05, y, surface(x + 0.05, y) + 0.05));
            }
        }
        let ha = strip_heights(&a, &grid, &cfg);
        let hb = strip_heights(&b, &grid, &cfg);
        let on = |name, window, values| Heights {
            name,
            window,
            values,
        };
        let d = pair_diff(on("a", &grid, &ha), on("b", &grid, &hb), &grid, &cfg).unwrap();
        assert_eq!(d.stats.count, 15 * 20);
        // Each strip on a window of its own (b's cut to its eastern part, a's to all but
        // the last column): the same differences where the windows overlap, in the same places.
        let wa = grid.window([0.0, 0.0], [37.9, 39.9]);
        let wb = grid.window([20.3, 0.0], [39.9, 39.9]);
        assert_eq!((wa.width, wa.height, wb.width, wb.height), (19, 20, 10, 20));
        assert_eq!(wb.offset_in(&grid), (10, 0));
        let part = pair_diff(
            on("a", &wa, &strip_heights(&a, &wa, &cfg)),
            on("b", &wb, &strip_heights(&b, &wb, &cfg)),
            &grid,
            &cfg,
        )
        .unwrap();
        assert_eq!(part.stats.count, 9 * 20);
        for r in 0..part.raster.height {
            for c in 0..part.raster.width {
                let (gc, gr) = (c + 10, r);
                let whole = d.raster.get(gc - 5, gr).unwrap();
                assert_eq!(
                    part.raster.get(c, r).unwrap().to_bits(),
                    whole.to_bits(),
                    "{c} {r}"
                );
            }
        }
        assert!((d.stats.mean() - 0.05).abs() < 1e-4, "{}", d.stats.mean());
        assert!(d.stats.std() < 1e-4);
        // The GeoTIFF reads back north-up with its georeferencing.
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("d.tif");
        d.write_geotiff(&f, Some(32632)).unwrap();
        let mut dec = tiff::decoder::Decoder::new(std::fs::File::open(&f).unwrap()).unwrap();
        assert_eq!(
            dec.dimensions().unwrap(),
            (d.raster.width as u32, d.raster.height as u32)
        );
        let tie = dec
            .get_tag_f64_vec(tiff::tags::Tag::ModelTiepointTag)
            .unwrap();
        let top = d.raster.origin[1] + d.raster.height as f64 * d.raster.cell;
        assert_eq!(tie[3..5], [d.raster.origin[0], top]);
        let keys = dec
            .get_tag_u16_vec(tiff::tags::Tag::GeoKeyDirectoryTag)
            .unwrap();
        assert_eq!(keys[keys.len() - 1], 32632);
        let tiff::decoder::DecodingResult::F32(v) = dec.read_image().unwrap() else {
            panic!("not f32")
        };
        let (w, h) = (d.raster.width, d.raster.height);
        // First file row = northern-most raster row.
        assert_eq!(v[0].to_bits(), d.raster.values[(h - 1) * w].to_bits());
        assert_eq!(v[w * h - 1].to_bits(), d.raster.values[w - 1].to_bits());
    }
}
