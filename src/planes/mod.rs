//! Planar surfaces for the strip adjustment (ADJUSTMENT.md §1, §2, §6): per-strip extraction
//! ([`extract`]), correspondence across strips into tie planes ([`matching`]), control planes,
//! and the diversity report that says which parameters the planes can determine.

pub mod extract;
pub mod matching;

use std::path::Path;

use crate::io::las::{read_info, read_points};
use crate::{Error, Result};

pub use extract::{ExtractConfig, Patch, PlaneFit, extract};
pub use matching::{
    BlockPlanes, ControlPlane, Diversity, MatchConfig, TiePlane, match_block, read_control_planes,
};

/// One strip's points in the block's local frame (output CRS minus the block origin).
#[derive(Debug, Clone)]
pub struct StripPoints {
    pub name: String,
    pub xyz: Vec<[f64; 3]>,
    /// σ along x, y, z per point, when the LAS carries them.
    pub sigma: Option<Vec<[f32; 3]>>,
}

/// Reads a georeferenced strip (LAS/LAZ), subtracting `origin`; σ from the `sigma_x/y/z` extra
/// bytes when present.
pub fn read_strip(name: &str, path: &Path, origin: [f64; 3]) -> Result<StripPoints> {
    let info = read_info(path)?;
    let (pts, extras) = read_points(path)?;
    let col = |n: &str| info.extra_dims.iter().position(|d| d == n);
    let sigma = match (col("sigma_x"), col("sigma_y"), col("sigma_z")) {
        (Some(a), Some(b), Some(c)) => {
            let mut v = Vec::with_capacity(pts.len());
            for (i, e) in extras.iter().enumerate() {
                let s = [e[a], e[b], e[c]];
                if s.iter().any(|x| !x.is_finite() || *x < 0.0) {
                    return Err(Error::record(
                        path,
                        i as u64 + 1,
                        "sigma_x/y/z",
                        format!("σ must be finite and ≥ 0, found {s:?}"),
                    ));
                }
                v.push(s);
            }
            Some(v)
        }
        _ => None,
    };
    Ok(StripPoints {
        name: name.to_string(),
        xyz: pts
            .iter()
            .map(|p| [p.x - origin[0], p.y - origin[1], p.z - origin[2]])
            .collect(),
        sigma,
    })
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

/// Most cells one strip's grid may hold (a stray point kilometres away would otherwise ask for
/// gigabytes).
pub const MAX_CELLS: usize = 100_000_000;

/// Extracts every strip's patches on one block-wide grid, its cell size chosen from the first
/// strip's density unless `cfg.cell_m` is forced (`auto_cell`).
pub fn extract_block(
    strips: &[StripPoints],
    cfg: &ExtractConfig,
    auto_cell: bool,
) -> Result<(Vec<Vec<Patch>>, ExtractConfig)> {
    let mut cfg = cfg.clone();
    if auto_cell && let Some(s) = strips.first() {
        cfg.cell_m = extract::cell_size_for(&s.xyz);
    }
    for s in strips {
        let g = extract::Grid::covering(&s.xyz, cfg.cell_m);
        if g.ni.saturating_mul(g.nj) > MAX_CELLS {
            return Err(Error::Usage(format!(
                "strip {}: its points span {:.0} m × {:.0} m, {} cells of {:.2} m (at most {MAX_CELLS}): remove stray points or give a larger --cell",
                s.name,
                g.ni as f64 * cfg.cell_m,
                g.nj as f64 * cfg.cell_m,
                g.ni.saturating_mul(g.nj),
                cfg.cell_m
            )));
        }
    }
    let patches = strips
        .iter()
        .map(|s| extract(&s.xyz, s.sigma.as_deref(), &cfg))
        .collect();
    Ok((patches, cfg))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stray_point_far_away_is_an_error_not_an_allocation() {
        let s = StripPoints {
            name: "L07".into(),
            xyz: vec![[0.0; 3], [900_000.0, 900_000.0, 0.0]],
            sigma: None,
        };
        let cfg = ExtractConfig {
            cell_m: 1.0,
            ..Default::default()
        };
        let e = extract_block(&[s], &cfg, false).unwrap_err();
        assert!(e.is_bad_input() && e.to_string().contains("L07"), "{e}");
    }
}
