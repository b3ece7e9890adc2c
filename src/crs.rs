//! The output coordinate reference system (MODEL.md §5): ECEF or WGS 84 / UTM, with its name,
//! EPSG code and the OGC WKT that goes into the LAS file.
//!
//! Heights stay ellipsoidal, so a UTM output is the 2D projected CRS EPSG:326zz/327zz plus
//! ellipsoidal height, which is how EPSG defines those codes; no compound CRS is needed. The WKT
//! is WKT1 in EPSG's "OGC WKT" form (with `AUTHORITY["EPSG", …]` nodes), the dialect LAS 1.4
//! readers (PDAL, GDAL, laspy/pyproj, LAStools) all accept, and from which PROJ recovers the code.

use std::fmt;
use std::str::FromStr;

use crate::frames::utm::UtmZone;
use crate::{Error, Result};

/// The accepted spellings, for error messages.
const ACCEPTED: &str = "\"ecef\" or \"EPSG:4978\" (geocentric), \"utm\" (zone chosen from the \
     data), \"utm:<zone><N|S>\" such as \"utm:32N\" or \"utm:56S\", or \"EPSG:326zz\" / \
     \"EPSG:327zz\" such as \"EPSG:32632\" (case-insensitive)";

/// WGS 84 geographic base CRS of the UTM zones, as EPSG writes it.
const GEOGCS_WGS84: &str = "GEOGCS[\"WGS 84\",DATUM[\"WGS_1984\",SPHEROID[\"WGS 84\",6378137,\
     298.257223563,AUTHORITY[\"EPSG\",\"7030\"]],AUTHORITY[\"EPSG\",\"6326\"]],PRIMEM[\"Greenwich\"\
     ,0,AUTHORITY[\"EPSG\",\"8901\"]],UNIT[\"degree\",0.0174532925199433,AUTHORITY[\"EPSG\",\
     \"9122\"]],AUTHORITY[\"EPSG\",\"4326\"]]";

/// EPSG:4978, WGS 84 geocentric.
const WKT_ECEF: &str = "GEOCCS[\"WGS 84\",DATUM[\"WGS_1984\",SPHEROID[\"WGS 84\",6378137,\
     298.257223563,AUTHORITY[\"EPSG\",\"7030\"]],AUTHORITY[\"EPSG\",\"6326\"]],PRIMEM[\"Greenwich\"\
     ,0,AUTHORITY[\"EPSG\",\"8901\"]],UNIT[\"metre\",1,AUTHORITY[\"EPSG\",\"9001\"]],AXIS[\
     \"Geocentric X\",OTHER],AXIS[\"Geocentric Y\",OTHER],AXIS[\"Geocentric Z\",NORTH],AUTHORITY[\
     \"EPSG\",\"4978\"]]";

/// The CRS in which points (and their covariances) are written.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Crs {
    /// WGS 84 geocentric, EPSG:4978.
    Ecef,
    /// WGS 84 / UTM in a given zone, ellipsoidal heights.
    Utm(UtmZone),
    /// WGS 84 / UTM, zone chosen later from the data ([`Crs::resolve`]).
    UtmAuto,
}

impl FromStr for Crs {
    type Err = Error;

    fn from_str(s: &str) -> Result<Crs> {
        let lower = s.trim().to_ascii_lowercase();
        let bad = || Error::Usage(format!("unknown CRS \"{s}\": expected {ACCEPTED}"));
        match lower.as_str() {
            "ecef" | "epsg:4978" => return Ok(Crs::Ecef),
            "utm" => return Ok(Crs::UtmAuto),
            _ => {}
        }
        if let Some(code) = lower.strip_prefix("epsg:") {
            if !code.is_empty() && code.bytes().all(|b| b.is_ascii_digit()) {
                let code: u32 = code.parse().map_err(|_| bad())?;
                return UtmZone::from_epsg(code).map(Crs::Utm).map_err(|_| bad());
            }
            return Err(bad());
        }
        if let Some(spec) = lower.strip_prefix("utm:") {
            let (digits, north) = if let Some(d) = spec.strip_suffix('n') {
                (d, true)
            } else if let Some(d) = spec.strip_suffix('s') {
                (d, false)
            } else {
                return Err(bad());
            };
            if digits.is_empty() || digits.len() > 2 || !digits.bytes().all(|b| b.is_ascii_digit())
            {
                return Err(bad());
            }
            let zone: u8 = digits.parse().map_err(|_| bad())?;
            return UtmZone::new(zone, north).map(Crs::Utm).map_err(|_| {
                Error::Usage(format!(
                    "unknown CRS \"{s}\": UTM zones are 1 to 60; expected {ACCEPTED}"
                ))
            });
        }
        Err(bad())
    }
}

impl fmt::Display for Crs {
    /// The canonical spelling, which [`FromStr`] reads back: "ecef", "utm:32N", "utm".
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Crs::Ecef => write!(f, "ecef"),
            Crs::Utm(z) => write!(f, "utm:{}{}", z.zone, if z.north { 'N' } else { 'S' }),
            Crs::UtmAuto => write!(f, "utm"),
        }
    }
}

impl Crs {
    /// Fixes the zone of [`Crs::UtmAuto`] as the one holding (lat, lon) (radians; MODEL.md §5
    /// uses the trajectory's mean longitude); other CRSs are returned unchanged.
    pub fn resolve(self, lat: f64, lon: f64) -> Crs {
        match self {
            Crs::UtmAuto => Crs::Utm(UtmZone::containing(lat, lon)),
            other => other,
        }
    }

    /// The EPSG code; `None` while the UTM zone is not resolved.
    pub fn epsg(&self) -> Option<u32> {
        match self {
            Crs::Ecef => Some(4978),
            Crs::Utm(z) => Some(z.epsg()),
            Crs::UtmAuto => None,
        }
    }

    /// OGC WKT1 (EPSG's form, with AUTHORITY nodes) for the LAS file's WKT VLR.
    pub fn wkt(&self) -> Result<String> {
        match self {
            Crs::Ecef => Ok(WKT_ECEF.to_string()),
            Crs::Utm(z) => Ok(format!(
                "PROJCS[\"{name}\",{GEOGCS_WGS84},PROJECTION[\"Transverse_Mercator\"],\
                 PARAMETER[\"latitude_of_origin\",0],PARAMETER[\"central_meridian\",{cm}],\
                 PARAMETER[\"scale_factor\",0.9996],PARAMETER[\"false_easting\",500000],\
                 PARAMETER[\"false_northing\",{fnorth}],UNIT[\"metre\",1,AUTHORITY[\"EPSG\",\
                 \"9001\"]],AXIS[\"Easting\",EAST],AXIS[\"Northing\",NORTH],AUTHORITY[\"EPSG\",\
                 \"{code}\"]]",
                name = self.name(),
                cm = z.central_meridian_deg(),
                fnorth = if z.north { 0 } else { 10_000_000 },
                code = z.epsg(),
            )),
            Crs::UtmAuto => Err(Error::Internal(
                "the UTM zone must be resolved (Crs::resolve) before the CRS's WKT is written"
                    .to_string(),
            )),
        }
    }

    /// A human-readable name: "WGS 84 (geocentric)", "WGS 84 / UTM zone 32N" (EPSG's name).
    pub fn name(&self) -> String {
        match self {
            Crs::Ecef => "WGS 84 (geocentric)".to_string(),
            Crs::Utm(z) => format!(
                "WGS 84 / UTM zone {}{}",
                z.zone,
                if z.north { 'N' } else { 'S' }
            ),
            Crs::UtmAuto => "WGS 84 / UTM (zone from the data)".to_string(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn utm(zone: u8, north: bool) -> Crs {
        Crs::Utm(UtmZone::new(zone, north).unwrap())
    }

    #[test]
    fn parses_accepted_forms() {
        for (s, crs) in [
            ("ecef", Crs::Ecef),
            ("ECEF", Crs::Ecef),
            ("EPSG:4978", Crs::Ecef),
            ("epsg:4978", Crs::Ecef),
            ("utm", Crs::UtmAuto),
            ("UTM", Crs::UtmAuto),
            ("utm:32N", utm(32, true)),
            ("utm:32n", utm(32, true)),
            ("UTM:56S", utm(56, false)),
            ("utm:1n", utm(1, true)),
            ("utm:01N", utm(1, true)),
            ("utm:60s", utm(60, false)),
            ("EPSG:32632", utm(32, true)),
            ("EPSG:32756", utm(56, false)),
            ("epsg:32601", utm(1, true)),
            ("EPSG:32760", utm(60, false)),
            (" utm:32N ", utm(32, true)),
        ] {
            assert_eq!(s.parse::<Crs>().unwrap(), crs, "{s}");
        }
    }

    #[test]
    fn rejects_other_strings() {
        for s in [
            "",
            "wgs84",
            "EPSG:4326",
            "EPSG:32600",
            "EPSG:32661",
            "EPSG:32700",
            "EPSG:32761",
            "EPSG:",
            "EPSG:+32632",
            "EPSG:99999999999999",
            "epsg:32632x",
            "utm:",
            "utm:N",
            "utm:0N",
            "utm:61N",
            "utm:32",
            "utm:32X",
            "utm:+3N",
            "utm:100N",
            "utm:32NN",
            "utm 32N",
            "utm:32 N",
            "utm:é",
            "ecef2",
            "utm32n",
        ] {
            match s.parse::<Crs>() {
                Err(Error::Usage(msg)) => {
                    assert!(
                        msg.contains("utm:32N") && msg.contains("EPSG:4978"),
                        "{msg}"
                    )
                }
                other => panic!("{s:?} parsed as {other:?}"),
            }
        }
    }

    #[test]
    fn display_round_trips() {
        for crs in [
            Crs::Ecef,
            Crs::UtmAuto,
            utm(32, true),
            utm(56, false),
            utm(1, true),
        ] {
            assert_eq!(crs.to_string().parse::<Crs>().unwrap(), crs);
        }
        assert_eq!(utm(32, true).to_string(), "utm:32N");
        assert_eq!(utm(56, false).to_string(), "utm:56S");
    }

    #[test]
    fn resolve_codes_and_names() {
        let (lat, lon) = (48f64.to_radians(), 9f64.to_radians());
        assert_eq!(Crs::UtmAuto.resolve(lat, lon), utm(32, true));
        assert_eq!(Crs::UtmAuto.resolve(-lat, lon), utm(32, false));
        assert_eq!(Crs::Ecef.resolve(lat, lon), Crs::Ecef);
        assert_eq!(utm(33, true).resolve(lat, lon), utm(33, true));
        assert_eq!(Crs::Ecef.epsg(), Some(4978));
        assert_eq!(utm(32, true).epsg(), Some(32632));
        assert_eq!(utm(56, false).epsg(), Some(32756));
        assert_eq!(Crs::UtmAuto.epsg(), None);
        assert_eq!(utm(32, true).name(), "WGS 84 / UTM zone 32N");
        assert_eq!(Crs::Ecef.name(), "WGS 84 (geocentric)");
    }

    #[test]
    fn wkt_carries_the_parameters_and_code() {
        let w = utm(56, false).wkt().unwrap();
        assert!(w.starts_with("PROJCS[\"WGS 84 / UTM zone 56S\",GEOGCS[\"WGS 84\""));
        assert!(w.contains("PARAMETER[\"central_meridian\",153]"));
        assert!(w.contains("PARAMETER[\"false_northing\",10000000]"));
        assert!(w.ends_with("AUTHORITY[\"EPSG\",\"32756\"]]"));
        let w = utm(1, true).wkt().unwrap();
        assert!(w.contains("PARAMETER[\"central_meridian\",-177]"));
        assert!(w.contains("PARAMETER[\"false_northing\",0]"));
        let e = Crs::Ecef.wkt().unwrap();
        assert!(e.starts_with("GEOCCS[") && e.ends_with("AUTHORITY[\"EPSG\",\"4978\"]]"));
        for w in [e, w] {
            // Line continuations in the literals must not leak indentation.
            assert!(
                !w.contains("  ") && !w.contains('\n') && !w.contains(", "),
                "{w}"
            );
            let depth = w.chars().try_fold(0i32, |d, c| {
                let d = d + i32::from(c == '[') - i32::from(c == ']');
                (d >= 0).then_some(d)
            });
            assert_eq!(depth, Some(0), "unbalanced brackets in {w}");
        }
        assert!(matches!(Crs::UtmAuto.wkt(), Err(Error::Internal(_))));
    }
}
