//! Planar surfaces for the strip adjustment (ADJUSTMENT.md §1, §2, §6): per-strip extraction
//! ([`extract`](mod@extract)), correspondence across strips into tie planes ([`matching`]), control planes,
//! and the diversity report that says which parameters the planes can determine.

pub mod along_time;
pub mod extract;
pub mod matching;
pub mod moments_twin;
pub mod synthetic;

use std::path::Path;

use crate::io::las::{
    ExtraDim, ExtraType, LasOptions, LasSummary, LasWriter, for_each_point, read_info,
};
use crate::{Error, Result};

pub use extract::{ExtractConfig, Patch, PlaneFit, extract};
pub use matching::{
    BlockPlanes, ControlPlane, Diversity, MatchConfig, StripInfo, TiePlane, match_block,
    read_control_outlines, read_control_planes,
};

/// One strip's points in the block's local frame (output CRS minus the block origin).
#[derive(Debug, Clone)]
pub struct StripPoints {
    pub name: String,
    pub xyz: Vec<[f64; 3]>,
    /// σ along x, y, z per point, when the LAS carries them.
    pub sigma: Option<Vec<[f32; 3]>>,
    /// GPS time per point (s; empty when not read).
    pub time: Vec<f64>,
    /// Each point's record in the strip's file, ascending, when some records were left out
    /// (noise, [`crate::io::las::NOISE_CLASSES`]); None: point k is record k. Patches come back
    /// in records.
    pub records: Option<Vec<u32>>,
}

impl StripPoints {
    /// The mean GPS time of each patch's points (NaN without times).
    pub fn patch_times(&self, patches: &[Patch]) -> Vec<f64> {
        patches
            .iter()
            .map(|p| {
                let sum: Option<f64> = p
                    .points
                    .iter()
                    .map(|&r| self.position(r).and_then(|i| self.time.get(i)))
                    .sum();
                match sum {
                    Some(s) if !p.points.is_empty() => s / p.points.len() as f64,
                    _ => f64::NAN,
                }
            })
            .collect()
    }

    /// The point that is record `record` of the file.
    fn position(&self, record: u32) -> Option<usize> {
        match &self.records {
            None => Some(record as usize),
            Some(r) => r.binary_search(&record).ok(),
        }
    }

    /// The span of its points' GPS times (`None` without points or times).
    pub fn time_span(&self) -> Option<(f64, f64)> {
        self.time.iter().fold(None, |s, &t| {
            Some(s.map_or((t, t), |(a, b): (f64, f64)| (a.min(t), b.max(t))))
        })
    }
}

/// Reads a georeferenced strip (LAS/LAZ), subtracting `origin`; σ from the `sigma_x/y/z` extra
/// bytes when present, and each point's GPS time. Noise points ([`crate::io::las::LasPoint::is_noise`]: one in a cell spoils the
/// cell's plane fit) are left out.
pub fn read_strip(name: &str, path: &Path, origin: [f64; 3]) -> Result<StripPoints> {
    let info = read_info(path)?;
    let col = |n: &str| info.extra_dims.iter().position(|d| d == n);
    let sigma_cols = match (col("sigma_x"), col("sigma_y"), col("sigma_z")) {
        (Some(a), Some(b), Some(c)) => Some([a, b, c]),
        _ => None,
    };
    let n = usize::try_from(info.points).unwrap_or(0);
    let mut xyz = Vec::with_capacity(n);
    let mut time = Vec::with_capacity(n);
    let mut sigma = sigma_cols.map(|_| Vec::with_capacity(n));
    let mut records = Vec::with_capacity(n);
    for_each_point(path, |record, p, e| {
        if p.is_noise() {
            return Ok(());
        }
        // `record` counts from 1, for messages.
        records.push((record - 1) as u32);
        xyz.push([p.x - origin[0], p.y - origin[1], p.z - origin[2]]);
        time.push(p.gps_time);
        if let (Some([a, b, c]), Some(v)) = (sigma_cols, sigma.as_mut()) {
            let s = [e[a], e[b], e[c]];
            if s.iter().any(|x| !x.is_finite() || *x < 0.0) {
                return Err(Error::record(
                    path,
                    record,
                    "sigma_x/y/z",
                    format!("σ must be finite and ≥ 0, found {s:?}"),
                ));
            }
            v.push(s);
        }
        Ok(())
    })?;
    let all = records.len() as u64 == info.points;
    Ok(StripPoints {
        name: name.to_string(),
        xyz,
        sigma,
        time,
        records: (!all).then_some(records),
    })
}

/// The local coordinates (minus `origin`) of the points `wanted` (0-based, ascending) of a
/// LAS/LAZ file, streamed: nothing else is kept.
pub fn read_points_at(path: &Path, origin: [f64; 3], wanted: &[u32]) -> Result<Vec<[f64; 3]>> {
    let mut out = Vec::with_capacity(wanted.len());
    for_each_point(path, |record, p, _| {
        if wanted.get(out.len()) == Some(&((record - 1) as u32)) {
            out.push([p.x - origin[0], p.y - origin[1], p.z - origin[2]]);
        }
        Ok(())
    })?;
    if out.len() < wanted.len() {
        return Err(Error::file(
            path,
            format!(
                "has no point {} (0-based) any more: it changed while `rigor planes` ran; run it again",
                wanted[out.len()]
            ),
        ));
    }
    Ok(out)
}

/// Name of the extra dimension [`write_with_plane_ids`] adds.
pub const PLANE_ID_DIM: &str = "plane_id";

/// Writes the LAS/LAZ `src` again as `dst` (atomically; LAZ by a `.laz` name) with one more
/// extra dimension, `plane_id` (i32): per point, the id of its tie plane in planes.json, −1 for
/// none. Points, header scale/offset, CRS and the other extra dimensions are kept (those as
/// float32; a `plane_id` already there is replaced).
pub fn write_with_plane_ids(src: &Path, dst: &Path, ids: &[i32]) -> Result<LasSummary> {
    let info = read_info(src)?;
    if ids.len() as u64 != info.points {
        return Err(Error::Internal(format!(
            "{}: {} plane ids for {} points",
            src.display(),
            ids.len(),
            info.points
        )));
    }
    let keep: Vec<usize> = (0..info.extra_dims.len())
        .filter(|&i| info.extra_dims[i] != PLANE_ID_DIM)
        .collect();
    let mut dims: Vec<ExtraDim> = keep
        .iter()
        .map(|&i| ExtraDim::new(info.extra_dims[i].clone(), ""))
        .collect();
    dims.push(ExtraDim::new(PLANE_ID_DIM, "planes.json tie id; -1 none"));
    let mut types = vec![ExtraType::F32; dims.len()];
    *types.last_mut().expect("plane_id") = ExtraType::I32;
    let options = LasOptions {
        crs_wkt: info.crs_wkt.clone().unwrap_or_default(),
        offset: info.offset,
        scale: info.scale,
        extra_dims: dims,
        system_identifier: info.system_identifier.clone(),
        ..Default::default()
    };
    let mut w = LasWriter::create_typed(dst, options, &types)?;
    let mut row = Vec::with_capacity(keep.len() + 1);
    for_each_point(src, |record, p, e| {
        row.clear();
        row.extend(keep.iter().map(|&i| e[i]));
        let id = ids.get((record - 1) as usize).ok_or_else(|| {
            Error::file(
                src,
                format!("more points than the {} its header counts", ids.len()),
            )
        })?;
        row.push(*id as f32);
        w.write(p, &row)
    })?;
    w.finish()
}

/// The block origin: the centre of a LAS file's bounding box, rounded to the metre.
pub fn origin_of(path: &Path) -> Result<[f64; 3]> {
    let i = read_info(path)?;
    Ok([
        (0.5 * (i.min[0] + i.max[0])).round(),
        (0.5 * (i.min[1] + i.max[1])).round(),
        (0.5 * (i.min[2] + i.max[2])).round(),
    ])
}

/// Most cells of a dense raster over one strip's window (`verify`'s strip differences).
pub const MAX_CELLS: usize = 100_000_000;

/// Most cells one strip's extraction grid may span. Its memory follows the occupied cells (see
/// [`extract::CellIndex`]), so this only keeps the cells' dense numbering far inside 64 bits: a
/// strip 1000 km square at 1 m cells has points that are not its own.
pub const MAX_GRID_CELLS: u64 = 1_000_000_000_000;

/// Extracts every strip's patches on one block-wide grid, its cell size chosen from the first
/// strip's density unless `cfg.cell_m` is forced (`auto_cell`). With all strips in memory: for
/// tests and small blocks; `rigor planes` goes strip by strip ([`extract_strip_on`]).
pub fn extract_block(
    strips: &[StripPoints],
    cfg: &ExtractConfig,
    auto_cell: bool,
) -> Result<(Vec<Vec<Patch>>, ExtractConfig)> {
    let mut cfg = cfg.clone();
    if auto_cell && let Some(s) = strips.first() {
        cfg.cell_m = extract::auto_cell_size(&s.xyz, &cfg);
    }
    let patches = strips
        .iter()
        .map(|s| extract_strip_on(s, &cfg, None))
        .collect::<Result<_>>()?;
    Ok((patches, cfg))
}

/// One strip's patches on the block grid of `cfg` (cell moments on `gpu` when given).
pub fn extract_strip_on(
    strip: &StripPoints,
    cfg: &ExtractConfig,
    gpu: Option<&mut crate::gpu::GpuMoments>,
) -> Result<Vec<Patch>> {
    check_grid(strip, cfg)?;
    let mut patches = extract::extract_on(&strip.xyz, strip.sigma.as_deref(), cfg, gpu)?;
    if let Some(records) = &strip.records {
        for p in &mut patches {
            for k in p.points.iter_mut().chain(p.tie_points.iter_mut()) {
                *k = records[*k as usize];
            }
        }
    }
    Ok(patches)
}

/// A strip whose points span more than [`MAX_GRID_CELLS`] cells is refused.
fn check_grid(s: &StripPoints, cfg: &ExtractConfig) -> Result<()> {
    let g = extract::Grid::covering(&s.xyz, cfg.cell_m);
    if (g.ni as u64).saturating_mul(g.nj as u64) > MAX_GRID_CELLS {
        return Err(Error::Usage(format!(
            "strip {}: its points span {:.0} m × {:.0} m, {} cells of {:.2} m (at most {MAX_GRID_CELLS}): remove stray points or give a larger --cell",
            s.name,
            g.ni as f64 * cfg.cell_m,
            g.nj as f64 * cfg.cell_m,
            g.ni.saturating_mul(g.nj),
            cfg.cell_m
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `points` as a LAS at 1 mm resolution about (500 000, 5 000 000, 0), no extra bytes.
    fn write_mm_las(path: &Path, points: impl IntoIterator<Item = crate::io::las::LasPoint>) {
        let options = LasOptions {
            offset: [500_000.0, 5_000_000.0, 0.0],
            scale: [0.001; 3],
            ..Default::default()
        };
        let mut w = LasWriter::create(path, options).unwrap();
        for p in points {
            w.write(&p, &[]).unwrap();
        }
        w.finish().unwrap();
    }

    /// A stray point 900 km away spans 8 · 10¹¹ cells of 1 m, which a dense grid would have
    /// allocated (the cap was 10⁸): now two occupied cells. Beyond the cells' numbering it is
    /// bad input naming the strip.
    #[test]
    fn a_stray_point_far_away_costs_one_cell_and_beyond_the_numbering_is_refused() {
        let strip = |far: f64| StripPoints {
            name: "L07".into(),
            xyz: vec![[0.0; 3], [far, far, 0.0]],
            sigma: None,
            time: Vec::new(),
            records: None,
        };
        let cfg = ExtractConfig {
            cell_m: 1.0,
            ..Default::default()
        };
        let grid = extract::Grid::covering(&strip(900_000.0).xyz, 1.0);
        assert!((grid.ni * grid.nj) as f64 > 8e11);
        let cells = extract::CellIndex::new(&strip(900_000.0).xyz, grid);
        assert_eq!(cells.len(), 2);
        let (patches, _) = extract_block(&[strip(900_000.0)], &cfg, false).unwrap();
        assert!(patches[0].is_empty());
        let e = extract_block(&[strip(2e6)], &cfg, false).unwrap_err();
        assert!(e.is_bad_input() && e.to_string().contains("L07"), "{e}");
    }

    /// A 20 m roof with a low or high noise point (classes 7, 18) among every five records,
    /// 0.3–3 m off it: without the noise the roof is one patch of nearly all its points, whose
    /// indices are the file's records (none of them noise); with it every cell's fit fails.
    #[test]
    fn noise_classes_are_left_out_and_patches_come_back_in_records() {
        use crate::io::las::LasPoint;
        use rand::{Rng, SeedableRng};
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("roof.las");
        let mut points = Vec::new();
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let (mut roof, mut classes) = (0usize, Vec::new());
        for k in 0..2000u32 {
            let (x, y) = (rng.random_range(0.0..20.0), rng.random_range(0.0..20.0));
            let noise = k % 5 == 2;
            let off: f64 = if noise {
                rng.random_range(0.3..3.0) * if k % 2 == 0 { -1.0 } else { 1.0 }
            } else {
                0.01 * rng.random_range(-1.0..1.0)
            };
            let class = if !noise {
                6
            } else if off < 0.0 {
                7
            } else {
                18
            };
            roof += usize::from(!noise);
            classes.push(class);
            points.push(LasPoint {
                x: 500_000.0 + x,
                y: 5_000_000.0 + y,
                z: 100.0 + 0.1 * x + off,
                gps_time: 1000.0 + f64::from(k) * 1e-3,
                classification: class,
                ..Default::default()
            });
        }
        write_mm_las(&path, points);
        let origin = [500_010.0, 5_000_010.0, 100.0];
        let strip = read_strip("L01", &path, origin).unwrap();
        assert_eq!(strip.xyz.len(), roof);
        let cfg = ExtractConfig {
            cell_m: 2.0,
            ..Default::default()
        };
        let patches = extract_strip_on(&strip, &cfg, None).unwrap();
        let on_patches: usize = patches.iter().map(|p| p.points.len()).sum();
        assert!(
            on_patches as f64 >= 0.9 * roof as f64,
            "{on_patches} of {roof}"
        );
        for p in &patches {
            assert!(
                p.points
                    .iter()
                    .chain(&p.tie_points)
                    .all(|&r| classes[r as usize] == 6)
            );
        }
        // Their mean times are the records' (record k at 1000 + k ms).
        let times = strip.patch_times(&patches);
        let want = patches[0]
            .points
            .iter()
            .map(|&r| 1000.0 + f64::from(r) * 1e-3)
            .sum::<f64>()
            / patches[0].points.len() as f64;
        assert!((times[0] - want).abs() < 1e-9, "{} vs {want}", times[0]);
        // The same points with the noise kept: no patch holds most of the roof.
        let all = StripPoints {
            records: None,
            xyz: read_points_at(&path, origin, &(0..2000).collect::<Vec<u32>>()).unwrap(),
            ..strip
        };
        let with_noise: usize = extract_strip_on(&all, &cfg, None)
            .unwrap()
            .iter()
            .map(|p| p.points.len())
            .sum();
        assert!(
            (with_noise as f64) < 0.5 * roof as f64,
            "{with_noise} of {roof}"
        );
    }

    /// Only the wanted points come back, in order, less the origin; an index past the end is
    /// bad input naming it.
    #[test]
    fn read_points_at_picks_the_wanted_points() {
        use crate::io::las::LasPoint;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.las");
        write_mm_las(
            &path,
            (0..200_000u32).map(|i| LasPoint {
                x: 500_000.0 + f64::from(i) * 0.01,
                y: 5_000_000.0 + 1.0,
                z: 400.0 + f64::from(i % 7),
                ..Default::default()
            }),
        );
        let origin = [500_000.0, 5_000_000.0, 400.0];
        // Either side of the 65 536-point read chunk.
        let got = read_points_at(&path, origin, &[3, 65_535, 65_536, 199_999]).unwrap();
        let want = [
            [0.03, 1.0, 3.0],
            [655.35, 1.0, 1.0],
            [655.36, 1.0, 2.0],
            [1999.99, 1.0, 2.0],
        ];
        for (g, w) in got.iter().zip(&want) {
            for k in 0..3 {
                assert!((g[k] - w[k]).abs() < 1e-6, "{got:?} vs {want:?}");
            }
        }
        assert_eq!(got.len(), 4);
        let e = read_points_at(&path, origin, &[5, 200_000]).unwrap_err();
        assert!(e.is_bad_input() && e.to_string().contains("200000"), "{e}");
    }
}
