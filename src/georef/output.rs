//! Puts ECEF points into the output CRS (MODEL.md §5): ECEF as is, or UTM on WGS84 with
//! ellipsoidal heights; and their covariances into that CRS's axes (§6): ECEF axes for ECEF,
//! grid axes (east-north-up at the point, then the meridian convergence and point scale factor)
//! for UTM. THU/TVU use local east-north-up, or the grid axes for a projected CRS.

use super::cpu::GeorefPoint;
use crate::crs::Crs;
use crate::frames::{Vec3, ecef_to_enu_rotation, ecef_to_geodetic, utm::UtmZone};
use crate::uncertainty::{PointSigma, point_sigma};
use crate::{Error, Result};

/// A resolved output CRS, ready to project points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OutputFrame {
    Ecef,
    Utm(UtmZone),
}

impl OutputFrame {
    /// `crs` must be resolved (no automatic zone left).
    pub fn new(crs: Crs) -> Result<OutputFrame> {
        match crs {
            Crs::Ecef => Ok(OutputFrame::Ecef),
            Crs::Utm(z) => Ok(OutputFrame::Utm(z)),
            Crs::UtmAuto => Err(Error::Internal(
                "the UTM zone must be resolved before projecting".into(),
            )),
        }
    }

    pub fn crs(&self) -> Crs {
        match *self {
            OutputFrame::Ecef => Crs::Ecef,
            OutputFrame::Utm(z) => Crs::Utm(z),
        }
    }

    /// The point's coordinates in the output CRS (m).
    #[inline]
    pub fn project(&self, ecef: [f64; 3]) -> [f64; 3] {
        match self {
            OutputFrame::Ecef => ecef,
            OutputFrame::Utm(zone) => {
                let (lat, lon, h) = ecef_to_geodetic(&Vec3::from(ecef));
                let g = zone.forward(lat, lon);
                [g.easting, g.northing, h]
            }
        }
    }

    /// The inverse of [`project`](Self::project): a point given in this CRS back in ECEF (m).
    #[inline]
    pub fn to_ecef(&self, xyz: [f64; 3]) -> Result<[f64; 3]> {
        Ok(match self {
            OutputFrame::Ecef => xyz,
            OutputFrame::Utm(zone) => {
                let (lat, lon) = zone.inverse(xyz[0], xyz[1]);
                crate::frames::geodetic_to_ecef(lat, lon, xyz[2]).into()
            }
        })
    }

    /// Coordinates and, from the point's ECEF covariance, σ in the output axes with THU/TVU.
    #[inline]
    pub fn project_with_sigma(&self, g: &GeorefPoint) -> ([f64; 3], PointSigma) {
        let (lat, lon, h) = ecef_to_geodetic(&Vec3::from(g.ecef));
        let enu = ecef_to_enu_rotation(lat, lon);
        let cov = g.covariance();
        match self {
            OutputFrame::Ecef => (g.ecef, point_sigma(&cov, None, Some(&enu))),
            OutputFrame::Utm(zone) => {
                let gp = zone.forward(lat, lon);
                let to_grid = gp.enu_to_grid() * enu;
                (
                    [gp.easting, gp.northing, h],
                    point_sigma(&cov, Some(&to_grid), None),
                )
            }
        }
    }
}
