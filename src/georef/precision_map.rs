//! The precision map of `rigor georef --precision-map`: mean THU and TVU per ground cell over
//! the strip, drawn as two raster panels with a colour scale in metres.
//!
//! Cells are kept in a hash map keyed by cell index, so memory follows the covered area, not a
//! guessed bounding box; the cell size comes from the strip's length (about 600 cells along it).

use std::collections::HashMap;
use std::path::Path;

use crate::Result;
use crate::frames::{Mat3, Vec3, ecef_to_enu_rotation, ecef_to_geodetic};
use crate::report::plot::{ColourScale, Panel, Raster, raster_panels};

/// Cells along the strip's longer side, about.
const CELLS_ALONG: f64 = 600.0;

/// Where map coordinates come from: the output CRS's x, y (projected) or a tangent plane.
#[derive(Debug, Clone, Copy)]
pub enum MapPlane {
    /// x, y of the output CRS are already easting and northing.
    Grid,
    /// ECEF output: east and north on the tangent plane at `origin`.
    Tangent { origin: Vec3, to_enu: Mat3 },
}

impl MapPlane {
    /// A tangent plane at an ECEF point.
    pub fn tangent_at(origin: Vec3) -> MapPlane {
        let (lat, lon, _) = ecef_to_geodetic(&origin);
        MapPlane::Tangent {
            origin,
            to_enu: ecef_to_enu_rotation(lat, lon),
        }
    }

    #[inline]
    fn map_xy(&self, xyz: [f64; 3]) -> [f64; 2] {
        match self {
            MapPlane::Grid => [xyz[0], xyz[1]],
            MapPlane::Tangent { origin, to_enu } => {
                let e = to_enu * (Vec3::from(xyz) - origin);
                [e.x, e.y]
            }
        }
    }
}

/// Per-cell sums of THU and TVU.
#[derive(Debug, Clone)]
pub struct PrecisionMap {
    plane: MapPlane,
    cell: f64,
    cells: HashMap<(i64, i64), (f64, f64, u32)>,
}

impl PrecisionMap {
    /// A map for a strip about `length` metres long.
    pub fn new(plane: MapPlane, length: f64) -> PrecisionMap {
        PrecisionMap {
            plane,
            cell: (length / CELLS_ALONG).max(1.0),
            cells: HashMap::new(),
        }
    }

    /// Cell size (m).
    pub fn cell(&self) -> f64 {
        self.cell
    }

    /// Adds one point (output CRS coordinates) with its THU and TVU.
    #[inline]
    pub fn add(&mut self, xyz: [f64; 3], thu: f64, tvu: f64) {
        let [x, y] = self.plane.map_xy(xyz);
        let key = (
            (x / self.cell).floor() as i64,
            (y / self.cell).floor() as i64,
        );
        let e = self.cells.entry(key).or_insert((0.0, 0.0, 0));
        e.0 += thu;
        e.1 += tvu;
        e.2 += 1;
    }

    /// Mean THU and TVU rasters over the covered cells; None when empty.
    pub fn rasters(&self) -> Option<(Raster, Raster)> {
        let (mut c0, mut r0, mut c1, mut r1) = (i64::MAX, i64::MAX, i64::MIN, i64::MIN);
        for &(c, r) in self.cells.keys() {
            (c0, r0, c1, r1) = (c0.min(c), r0.min(r), c1.max(c), r1.max(r));
        }
        if self.cells.is_empty() {
            return None;
        }
        let (w, h) = ((c1 - c0 + 1) as usize, (r1 - r0 + 1) as usize);
        let origin = [c0 as f64 * self.cell, r0 as f64 * self.cell];
        let mut thu = Raster::new(origin, self.cell, w, h);
        let mut tvu = Raster::new(origin, self.cell, w, h);
        for (&(c, r), &(a, b, n)) in &self.cells {
            let (i, j) = ((c - c0) as usize, (r - r0) as usize);
            thu.set(i, j, (a / n as f64) as f32);
            tvu.set(i, j, (b / n as f64) as f32);
        }
        Some((thu, tvu))
    }

    /// Draws THU and TVU side by side into a PNG.
    pub fn draw(&self, path: &Path, title: &str) -> Result<()> {
        let Some((thu, tvu)) = self.rasters() else {
            return Err(crate::Error::Usage(format!(
                "{}: no points to map",
                path.display()
            )));
        };
        let panel = |t: &str, r| Panel {
            title: format!("{t} (95 %), mean per {:.1} m cell", self.cell),
            raster: r,
            scale: ColourScale::Sequential,
            range: None,
        };
        raster_panels(
            path,
            title,
            "m",
            &[panel("total THU", &thu), panel("total TVU", &tvu)],
        )
    }
}
