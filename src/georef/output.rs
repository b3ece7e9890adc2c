//! Puts ECEF points into the output CRS (MODEL.md §5): ECEF as is, or UTM on WGS84 with
//! ellipsoidal heights.

use crate::crs::Crs;
use crate::frames::{Vec3, ecef_to_geodetic, utm::UtmZone};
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
}
