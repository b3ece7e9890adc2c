//! The output coordinate reference system (MODEL.md §5), with its name, EPSG code and the OGC WKT
//! that goes into the LAS file.
//!
//! Three CRSs rigor computes itself, in f64 and without PROJ: ECEF (EPSG:4978), WGS 84
//! geographic 3D (EPSG:4979: longitude, latitude in degrees, ellipsoidal height in metres) and
//! WGS 84 / UTM (EPSG:326zz/327zz, with its own Karney–Krüger series). Heights stay ellipsoidal,
//! so a UTM output is the 2D projected CRS plus ellipsoidal height, which is how EPSG defines
//! those codes; no compound CRS is needed. Their WKT is EPSG's "OGC WKT" (WKT1 with
//! `AUTHORITY["EPSG", …]` nodes), the dialect LAS 1.4 readers (PDAL, GDAL, laspy/pyproj,
//! LAStools) all accept, and from which PROJ recovers the code; WKT1 has no geographic 3D CRS,
//! so EPSG:4979 is written in WKT2:2015, which PROJ (laspy/pyproj, PDAL, GDAL) reads back as 4979.
//!
//! Every other CRS — an EPSG code, `EPSG:<horizontal>+<vertical>`, WKT, PROJJSON or a PROJ
//! string — goes through PROJ ([`Crs::Proj`], module [`proj`]). A PROJ definition that is one of
//! the three above (a WKT of EPSG:32611, say) becomes that variant, so the fast path applies.

pub mod geotiff;
pub mod proj;

use std::fmt;
use std::str::FromStr;
use std::sync::Arc;

pub use proj::{Horizontal, Unit};

use crate::frames::utm::UtmZone;
use crate::{Error, Result};

/// The accepted spellings, for error messages.
const ACCEPTED: &str = "\"ecef\" or \"EPSG:4978\" (geocentric), \"geographic\" or \"EPSG:4979\" \
     (longitude, latitude, ellipsoidal height), \"utm\" (zone chosen from the data), \
     \"utm:<zone><N|S>\" such as \"utm:32N\" or \"utm:56S\", \"EPSG:326zz\" / \"EPSG:327zz\" such \
     as \"EPSG:32632\" (case-insensitive); or, through PROJ, any other EPSG code (\"EPSG:2154\"), \
     a compound \"EPSG:<horizontal>+<vertical>\" (\"EPSG:32632+5773\"), WKT, PROJJSON or a PROJ \
     string (\"+proj=... +type=crs\")";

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

/// EPSG:4979, WGS 84 geographic 3D, in WKT2:2015 (PROJ's export without the usage's area text).
/// The axes are EPSG's (latitude, longitude, height); LAS x is longitude and y latitude, as LAS
/// readers take them for any geographic CRS.
const WKT_GEOGRAPHIC: &str = "GEODCRS[\"WGS 84\",DATUM[\"World Geodetic System 1984\",ELLIPSOID[\
     \"WGS 84\",6378137,298.257223563,LENGTHUNIT[\"metre\",1]]],PRIMEM[\"Greenwich\",0,ANGLEUNIT[\
     \"degree\",0.0174532925199433]],CS[ellipsoidal,3],AXIS[\"geodetic latitude (Lat)\",north,\
     ORDER[1],ANGLEUNIT[\"degree\",0.0174532925199433]],AXIS[\"geodetic longitude (Lon)\",east,\
     ORDER[2],ANGLEUNIT[\"degree\",0.0174532925199433]],AXIS[\"ellipsoidal height (h)\",up,ORDER[\
     3],LENGTHUNIT[\"metre\",1]],ID[\"EPSG\",4979]]";

/// A CRS that PROJ transforms to (MODEL.md §5: national grids, State Plane, UTM on other
/// datums, compound CRSs with a geoid height).
#[derive(Debug, Clone, PartialEq)]
pub struct ProjCrs {
    /// The canonical spelling, which [`FromStr`] reads back: "EPSG:2154" (also for a WKT whose
    /// top-level AUTHORITY/ID says EPSG:2154), "EPSG:2154+5720" (also for a compound WKT whose
    /// parts say so), or the WKT, PROJJSON or PROJ string as given.
    pub definition: String,
    /// PROJ's name, e.g. "RGF93 v1 / Lambert-93".
    pub name: String,
    /// The EPSG code of the CRS (or the one PROJ identifies it with); `None` for a compound
    /// "EPSG:a+b" or a user-defined CRS.
    pub epsg: Option<u32>,
    /// For the LAS file's WKT VLR: WKT1 (GDAL's dialect) where the CRS has one, else WKT2:2019.
    pub wkt: String,
    pub horizontal: Horizontal,
    /// The unit of x and y for a projected CRS (metre otherwise): coordinates and σ are in it.
    pub unit: Unit,
    /// The unit of z where the CRS has its own height (compound CRS, 3D CRS); `None` for a 2D
    /// CRS, whose z is the WGS 84 ellipsoidal height in metres (PROJ passes it through).
    pub vertical: Option<Unit>,
}

/// The CRS in which points (and their covariances) are written.
#[derive(Debug, Clone, PartialEq)]
pub enum Crs {
    /// WGS 84 geocentric, EPSG:4978.
    Ecef,
    /// WGS 84 / UTM in a given zone, ellipsoidal heights.
    Utm(UtmZone),
    /// WGS 84 / UTM, zone chosen later from the data ([`Crs::resolve`]).
    UtmAuto,
    /// WGS 84 geographic 3D, EPSG:4979: longitude and latitude (degrees), ellipsoidal height
    /// (m); σ in metres along local east, north and up.
    Geographic,
    /// Any other CRS, through PROJ.
    Proj(Arc<ProjCrs>),
}

/// "EPSG:<digits>" or "EPSG:<digits>+<digits>", for the digits.
fn epsg_digits(lower: &str) -> Option<&str> {
    let code = lower.strip_prefix("epsg:")?;
    let digits = |p: &str| !p.is_empty() && p.bytes().all(|b| b.is_ascii_digit());
    let ok = match code.split_once('+') {
        Some((h, v)) => digits(h) && digits(v),
        None => digits(code),
    };
    ok.then_some(code)
}

/// Whether a string is for PROJ: "AUTHORITY:CODE" (EPSG codes checked above), WKT, PROJJSON,
/// a PROJ string or an OGC URN. Anything else is refused without asking PROJ, so that PROJ's
/// lookup of object names ("WGS 84") does not turn a typo into some CRS.
fn for_proj(s: &str) -> bool {
    let t = s.trim_start();
    let upper = t.to_ascii_uppercase();
    const WKT: [&str; 16] = [
        "PROJCS",
        "GEOGCS",
        "GEOCCS",
        "COMPD_CS",
        "PROJCRS",
        "GEOGCRS",
        "GEODCRS",
        "COMPOUNDCRS",
        "BOUNDCRS",
        "PROJECTEDCRS",
        "GEOGRAPHICCRS",
        "GEODETICCRS",
        "BASEGEOGCRS",
        "VERT_CS",
        "VERTCRS",
        "VERTICALCRS",
    ];
    let wkt = WKT.iter().any(|k| {
        upper
            .strip_prefix(k)
            .is_some_and(|r| r.trim_start().starts_with(['[', '(']))
    });
    let auth_code = t.split_once(':').is_some_and(|(auth, code)| {
        !auth.is_empty()
            && auth.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_')
            && !code.is_empty()
            && code
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b"_.+-".contains(&b))
    });
    wkt || auth_code
        || t.starts_with('{')
        || t.starts_with("+proj=")
        || t.starts_with("proj=")
        || upper.starts_with("URN:OGC:DEF:")
}

impl Crs {
    /// Parses through PROJ: a native variant when PROJ identifies EPSG:4978, 4979 or a WGS 84
    /// UTM zone, else [`Crs::Proj`].
    fn from_proj(definition: &str, canonical: String) -> Result<Crs> {
        let d = proj::describe(definition).map_err(|e| {
            Error::Usage(format!(
                "unknown CRS \"{definition}\": PROJ: {e}; expected {ACCEPTED}"
            ))
        })?;
        match d.epsg {
            Some(4978) => return Ok(Crs::Ecef),
            Some(4979) => return Ok(Crs::Geographic),
            Some(c) => {
                if let Ok(z) = UtmZone::from_epsg(c) {
                    return Ok(Crs::Utm(z));
                }
            }
            None => {}
        }
        let canonical = d.code.unwrap_or(canonical);
        // PROJ strings and some WKT have no name: say what it is.
        let name = if d.name == "unknown" || d.name == "unnamed" || d.name.is_empty() {
            let short: String = canonical.chars().take(72).collect();
            format!(
                "user-defined {} CRS ({short}{})",
                match d.horizontal {
                    Horizontal::Projected => "projected",
                    Horizontal::Geographic => "geographic",
                    Horizontal::Geocentric => "geocentric",
                },
                if short.len() < canonical.len() {
                    "…"
                } else {
                    ""
                }
            )
        } else {
            d.name
        };
        Ok(Crs::Proj(Arc::new(ProjCrs {
            definition: canonical,
            name,
            epsg: d.epsg,
            wkt: d.wkt,
            horizontal: d.horizontal,
            unit: d.unit,
            vertical: d.vertical,
        })))
    }
}

impl FromStr for Crs {
    type Err = Error;

    fn from_str(s: &str) -> Result<Crs> {
        let trimmed = s.trim();
        let lower = trimmed.to_ascii_lowercase();
        let bad = || Error::Usage(format!("unknown CRS \"{s}\": expected {ACCEPTED}"));
        match lower.as_str() {
            "ecef" | "epsg:4978" => return Ok(Crs::Ecef),
            "geographic" | "epsg:4979" => return Ok(Crs::Geographic),
            "utm" => return Ok(Crs::UtmAuto),
            _ => {}
        }
        if lower.starts_with("epsg:") {
            let code = epsg_digits(&lower).ok_or_else(bad)?;
            if let Ok(code) = code.parse::<u32>()
                && let Ok(zone) = UtmZone::from_epsg(code)
            {
                return Ok(Crs::Utm(zone));
            }
            return Crs::from_proj(trimmed, format!("EPSG:{code}"));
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
        if for_proj(trimmed) {
            let canonical = match trimmed.split_once(':') {
                Some((auth, code)) if !trimmed.contains(['[', '(', '{', ' ']) => {
                    format!("{}:{code}", auth.to_ascii_uppercase())
                }
                _ => trimmed.to_string(),
            };
            return Crs::from_proj(trimmed, canonical);
        }
        Err(bad())
    }
}

impl fmt::Display for Crs {
    /// The canonical spelling, which [`FromStr`] reads back: "ecef", "geographic", "utm:32N",
    /// "utm", or a PROJ CRS's definition ("EPSG:2154", a WKT).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Crs::Ecef => write!(f, "ecef"),
            Crs::Utm(z) => write!(f, "utm:{}{}", z.zone, if z.north { 'N' } else { 'S' }),
            Crs::UtmAuto => write!(f, "utm"),
            Crs::Geographic => write!(f, "geographic"),
            Crs::Proj(p) => write!(f, "{}", p.definition),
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

    /// The EPSG code; `None` while the UTM zone is not resolved, and for PROJ CRSs without one
    /// (compound "EPSG:a+b", user-defined).
    pub fn epsg(&self) -> Option<u32> {
        match self {
            Crs::Ecef => Some(4978),
            Crs::Utm(z) => Some(z.epsg()),
            Crs::UtmAuto => None,
            Crs::Geographic => Some(4979),
            Crs::Proj(p) => p.epsg,
        }
    }

    /// OGC WKT for the LAS file's WKT VLR: WKT1 (EPSG's form, with AUTHORITY nodes) for ECEF
    /// and UTM, WKT2:2015 for EPSG:4979, PROJ's WKT1 (else WKT2:2019) for the others.
    pub fn wkt(&self) -> Result<String> {
        match self {
            Crs::Ecef => Ok(WKT_ECEF.to_string()),
            Crs::Geographic => Ok(WKT_GEOGRAPHIC.to_string()),
            Crs::Proj(p) => Ok(p.wkt.clone()),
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

    /// A human-readable name: "WGS 84 (geocentric)", "WGS 84 / UTM zone 32N" (EPSG's name),
    /// PROJ's name for the others.
    pub fn name(&self) -> String {
        match self {
            Crs::Ecef => "WGS 84 (geocentric)".to_string(),
            Crs::Utm(z) => format!(
                "WGS 84 / UTM zone {}{}",
                z.zone,
                if z.north { 'N' } else { 'S' }
            ),
            Crs::UtmAuto => "WGS 84 / UTM (zone from the data)".to_string(),
            Crs::Geographic => "WGS 84 (geographic 3D)".to_string(),
            Crs::Proj(p) => p.name.clone(),
        }
    }

    /// Geographic output (longitude, latitude in degrees): EPSG:4979 or a geographic PROJ CRS.
    pub fn is_geographic(&self) -> bool {
        match self {
            Crs::Geographic => true,
            Crs::Proj(p) => p.horizontal == Horizontal::Geographic,
            _ => false,
        }
    }

    /// A projected CRS whose x and y are metres (UTM, or a PROJ CRS in metres): what the verbs
    /// that grid the ground need.
    pub fn is_metric_projected(&self) -> bool {
        match self {
            Crs::Utm(_) | Crs::UtmAuto => true,
            Crs::Proj(p) => p.horizontal == Horizontal::Projected && p.unit.metres == 1.0,
            Crs::Ecef | Crs::Geographic => false,
        }
    }

    /// Usage error unless [`Crs::is_metric_projected`]; `what` says who needs it.
    pub fn require_metric_projected(&self, what: &str) -> Result<()> {
        if self.is_metric_projected() {
            return Ok(());
        }
        let why = match self {
            Crs::Ecef => "not ecef".to_string(),
            c if c.is_geographic() => format!("not geographic {} (degrees)", c.name()),
            Crs::Proj(p) if p.horizontal == Horizontal::Projected => {
                format!("not {} (in {})", p.name, p.unit.name)
            }
            other => format!("not {}", other.name()),
        };
        Err(Error::Usage(format!(
            "{what} needs a projected CRS in metres (utm, EPSG:2154, ...), {why}"
        )))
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
            ("geographic", Crs::Geographic),
            ("EPSG:4979", Crs::Geographic),
            ("epsg:4979", Crs::Geographic),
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
            "WGS 84",
            "EPSG:32600",
            "EPSG:32700",
            "EPSG:99999",
            "EPSG:2154+",
            "EPSG:2154+5720+5720",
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
            Crs::Geographic,
            "EPSG:2154".parse().unwrap(),
            "epsg:32632+5773".parse().unwrap(),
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

    #[test]
    fn proj_crs_carry_name_code_units_and_wkt() {
        let c: Crs = "EPSG:2154".parse().unwrap();
        assert_eq!(c.to_string(), "EPSG:2154");
        assert_eq!(c.epsg(), Some(2154));
        assert_eq!(c.name(), "RGF93 v1 / Lambert-93");
        assert!(c.is_metric_projected() && !c.is_geographic());
        assert!(c.wkt().unwrap().contains("AUTHORITY[\"EPSG\",\"2154\"]"));
        let ft: Crs = "EPSG:2263".parse().unwrap();
        assert!(!ft.is_metric_projected());
        let e = ft.require_metric_projected("plane extraction").unwrap_err();
        assert!(e.to_string().contains("US survey foot"), "{e}");
        let g: Crs = "EPSG:4326".parse().unwrap();
        assert!(g.is_geographic());
        assert!(matches!(
            Crs::Geographic.require_metric_projected("verify"),
            Err(Error::Usage(m)) if m.contains("geographic")
        ));
        // A compound CRS has no single code; it keeps its spelling.
        let c: Crs = "EPSG:32632+5773".parse().unwrap();
        assert_eq!(c.epsg(), None);
        assert_eq!(c.to_string(), "EPSG:32632+5773");
        assert_eq!(c.name(), "WGS 84 / UTM zone 32N + EGM96 height");
    }

    #[test]
    fn proj_definitions_of_native_crss_take_the_fast_path() {
        assert_eq!(
            utm(11, true).wkt().unwrap().parse::<Crs>().unwrap(),
            utm(11, true)
        );
        assert_eq!(Crs::Ecef.wkt().unwrap().parse::<Crs>().unwrap(), Crs::Ecef);
        assert_eq!(
            Crs::Geographic.wkt().unwrap().parse::<Crs>().unwrap(),
            Crs::Geographic
        );
        assert_eq!(
            "+proj=utm +zone=33 +south +datum=WGS84 +units=m +type=crs"
                .parse::<Crs>()
                .unwrap(),
            utm(33, false)
        );
    }

    #[test]
    fn proj_errors_name_the_crs_and_proj_s_reason_once() {
        match "EPSG:99999".parse::<Crs>() {
            Err(Error::Usage(m)) => {
                assert!(m.contains("\"EPSG:99999\"") && m.contains("PROJ:"), "{m}");
                assert_eq!(m.matches("crs not found").count(), 1, "{m}");
            }
            other => panic!("{other:?}"),
        }
    }
}
