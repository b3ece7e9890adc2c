//! GeoTIFF keys → CRS: how LAS files before 1.4's WKT (and many 1.4 files with legacy point
//! formats) carry their CRS, in the "LASF_Projection" records 34735 (GeoKeyDirectoryTag: u16
//! header and entries), 34736 (GeoDoubleParamsTag) and 34737 (GeoAsciiParamsTag).
//!
//! Mapped here (GeoTIFF 1.0 key numbers):
//! - ProjectedCSTypeGeoKey (3072) with an EPSG code → that code;
//! - a user-defined projected CS (3072 = 32767) with an EPSG projection (ProjectionGeoKey 3074,
//!   e.g. 16011 = UTM zone 11N) on an EPSG geographic CS (GeographicTypeGeoKey 2048, or the
//!   geodetic datum 2050) → WGS 84 / UTM directly where that is what it is (16001–16060,
//!   16101–16160 on 4326), else PROJ's combined URN (base CRS, Cartesian CS for
//!   ProjLinearUnitsGeoKey 3076, conversion);
//! - a user-defined projection (3074 = 32767) by ProjCoordTransGeoKey (3075: transverse
//!   Mercator, Lambert conic conformal 1SP/2SP, Albers) and its parameters → a PROJ string on
//!   the geographic CS;
//! - a geographic model (GTModelTypeGeoKey 1024 = 2) → the geographic CS's code; geocentric
//!   (1024 = 3) → EPSG:4978 (or the code in 2048);
//! - VerticalCSTypeGeoKey (4096) with an EPSG vertical CRS → a compound "EPSG:h+v"; the
//!   GeoTIFF 1.0 ellipsoid codes 5001–5099 there mean ellipsoidal heights (no vertical CRS).

use super::Crs;
use crate::frames::utm::UtmZone;

/// GeoTIFF's "user-defined" value.
const USER_DEFINED: u16 = 32767;

/// A key's value.
#[derive(Debug, Clone, PartialEq)]
enum Value {
    Short(u16),
    Doubles(Vec<f64>),
    Ascii(String),
}

/// The parsed key directory.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct GeoKeys {
    keys: Vec<(u16, Value)>,
}

impl GeoKeys {
    /// Parses the three records' payloads (little-endian, as LAS stores them).
    pub fn parse(
        directory: &[u8],
        doubles: Option<&[u8]>,
        ascii: Option<&[u8]>,
    ) -> Result<GeoKeys, String> {
        let shorts: Vec<u16> = directory
            .chunks_exact(2)
            .map(|b| u16::from_le_bytes([b[0], b[1]]))
            .collect();
        if shorts.len() < 4 {
            return Err("GeoKeyDirectoryTag shorter than its 8-byte header".into());
        }
        if shorts[0] != 1 {
            return Err(format!(
                "GeoKeyDirectoryTag version {} (expected 1)",
                shorts[0]
            ));
        }
        let n = usize::from(shorts[3]);
        if shorts.len() < 4 + 4 * n {
            return Err(format!(
                "GeoKeyDirectoryTag announces {n} keys but holds {}",
                (shorts.len() - 4) / 4
            ));
        }
        let doubles: Vec<f64> = doubles
            .unwrap_or_default()
            .chunks_exact(8)
            .map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes")))
            .collect();
        let ascii = ascii.unwrap_or_default();
        let mut keys = Vec::with_capacity(n);
        for e in shorts[4..4 + 4 * n].chunks_exact(4) {
            let (id, location, count, value) = (e[0], e[1], usize::from(e[2]), e[3]);
            let v = match location {
                0 => Value::Short(value),
                34736 => {
                    let at = usize::from(value);
                    let d = doubles.get(at..at + count).ok_or_else(|| {
                        format!(
                            "GeoKey {id}: doubles {at}..{} beyond the 34736 record",
                            at + count
                        )
                    })?;
                    Value::Doubles(d.to_vec())
                }
                34737 => {
                    let at = usize::from(value);
                    let s = ascii.get(at..at + count).ok_or_else(|| {
                        format!(
                            "GeoKey {id}: ASCII {at}..{} beyond the 34737 record",
                            at + count
                        )
                    })?;
                    let s = String::from_utf8_lossy(s);
                    Value::Ascii(s.trim_end_matches(['|', '\0']).to_string())
                }
                34735 => {
                    let at = usize::from(value);
                    let s = shorts
                        .get(at..at + count.max(1))
                        .ok_or_else(|| format!("GeoKey {id}: shorts beyond the directory"))?;
                    Value::Short(s[0])
                }
                other => return Err(format!("GeoKey {id}: unknown tag location {other}")),
            };
            keys.push((id, v));
        }
        Ok(GeoKeys { keys })
    }

    fn short(&self, id: u16) -> Option<u16> {
        self.keys.iter().find_map(|(k, v)| match v {
            Value::Short(s) if *k == id => Some(*s),
            _ => None,
        })
    }

    fn double(&self, id: u16) -> Option<f64> {
        self.keys.iter().find_map(|(k, v)| match v {
            Value::Doubles(d) if *k == id => d.first().copied(),
            _ => None,
        })
    }

    /// A citation (GTCitationGeoKey 1026, PCSCitationGeoKey 3073), for messages.
    pub fn citation(&self) -> Option<&str> {
        [1026u16, 3073, 2049].iter().find_map(|id| {
            self.keys.iter().find_map(|(k, v)| match v {
                Value::Ascii(s) if k == id && !s.is_empty() => Some(s.as_str()),
                _ => None,
            })
        })
    }

    /// The geographic CS as an EPSG code: GeographicTypeGeoKey (2048), or from a user-defined
    /// one's geodetic datum (2050, EPSG 6xxx → geographic CS 4xxx, EPSG's numbering).
    fn geographic(&self) -> Result<Option<u16>, String> {
        match self.short(2048) {
            Some(USER_DEFINED) | None => match self.short(2050) {
                Some(d) if (6001..=6999).contains(&d) => Ok(Some(d - 2000)),
                Some(USER_DEFINED) | None if self.short(2048).is_none() => Ok(None),
                Some(d) => Err(format!(
                    "a user-defined geographic CS (GeographicTypeGeoKey 2048 = 32767) on datum \
                     {d}, which rigor cannot map to an EPSG geographic CS"
                )),
                None => Err(
                    "a user-defined geographic CS (GeographicTypeGeoKey 2048 = 32767) without \
                     an EPSG datum (GeogGeodeticDatumGeoKey 2050)"
                        .into(),
                ),
            },
            Some(code) => Ok(Some(code)),
        }
    }

    /// The CRS these keys describe, `None` when they describe none (no model, no codes).
    pub fn crs(&self) -> Result<Option<Crs>, String> {
        let Some(definition) = self.definition()? else {
            return Ok(None);
        };
        match definition {
            Definition::Native(c) => Ok(Some(c)),
            Definition::Text(d) => d.parse::<Crs>().map(Some).map_err(|e| e.to_string()),
        }
    }

    fn definition(&self) -> Result<Option<Definition>, String> {
        let model = self.short(1024).or_else(|| {
            if self.short(3072).is_some() || self.short(3074).is_some() {
                Some(1)
            } else if self.short(2048).is_some() {
                Some(2)
            } else {
                None
            }
        });
        let vertical = match self.short(4096) {
            Some(0) | Some(USER_DEFINED) | None => None,
            Some(v) if (5001..=5099).contains(&v) => None,
            Some(v) => Some(v),
        };
        let horizontal = match model {
            None => return Ok(None),
            Some(1) => self.projected()?,
            Some(2) => {
                let g = self.geographic()?.ok_or(
                    "a geographic model (GTModelTypeGeoKey 1024 = 2) without its geographic CS \
                     (2048)",
                )?;
                Definition::Text(format!("EPSG:{g}"))
            }
            Some(3) => match self.short(2048) {
                Some(c) if c != USER_DEFINED => Definition::Text(format!("EPSG:{c}")),
                _ => Definition::Native(Crs::Ecef),
            },
            Some(m) => return Err(format!("GTModelTypeGeoKey (1024) = {m} is not a CRS model")),
        };
        let Some(v) = vertical else {
            return Ok(Some(horizontal));
        };
        // A compound CRS: "EPSG:h+v" needs the horizontal CRS's EPSG code.
        let code = match &horizontal {
            Definition::Text(h) if h.starts_with("EPSG:") => Some(h[5..].to_string()),
            Definition::Text(h) => h
                .parse::<Crs>()
                .map_err(|e| e.to_string())?
                .epsg()
                .map(|c| c.to_string()),
            Definition::Native(c) => c.epsg().map(|c| c.to_string()),
        };
        match code {
            Some(h) => Ok(Some(Definition::Text(format!("EPSG:{h}+{v}")))),
            None => Err(format!(
                "a user-defined projection with a vertical CRS (VerticalCSTypeGeoKey 4096 = \
                 {v}): rigor cannot combine them; give the CRS as WKT"
            )),
        }
    }

    /// The projected CS (model 1).
    fn projected(&self) -> Result<Definition, String> {
        match self.short(3072) {
            Some(c) if c != USER_DEFINED && c != 0 => {
                return Ok(Definition::Text(format!("EPSG:{c}")));
            }
            _ => {}
        }
        let geographic = self.geographic()?.ok_or(
            "a user-defined projected CS (ProjectedCSTypeGeoKey 3072 = 32767) without its \
             geographic CS (2048)",
        )?;
        let projection = self.short(3074).ok_or(
            "a user-defined projected CS (ProjectedCSTypeGeoKey 3072 = 32767) without its \
             projection (ProjectionGeoKey 3074)",
        )?;
        if projection != USER_DEFINED {
            // EPSG's UTM conversions: 16001–16060 north, 16101–16160 south.
            let utm = match projection {
                16001..=16060 => Some((projection - 16000, true)),
                16101..=16160 => Some((projection - 16100, false)),
                _ => None,
            };
            let metres = matches!(self.short(3076), None | Some(9001));
            if let Some((zone, north)) = utm
                && geographic == 4326
                && metres
            {
                let z = UtmZone::new(zone as u8, north).map_err(|e| e.to_string())?;
                return Ok(Definition::Native(Crs::Utm(z)));
            }
            let cs = self.cartesian_cs()?;
            return Ok(Definition::Text(format!(
                "urn:ogc:def:crs,crs:EPSG::{geographic},cs:EPSG::{cs},coordinateOperation:EPSG::{projection}"
            )));
        }
        self.user_projection(geographic).map(Definition::Text)
    }

    /// EPSG's easting/northing Cartesian CS for ProjLinearUnitsGeoKey (3076).
    fn cartesian_cs(&self) -> Result<u16, String> {
        match self.short(3076) {
            None | Some(9001) => Ok(4400),
            Some(9002) => Ok(4495),
            Some(9003) => Ok(4497),
            Some(u) => Err(format!(
                "ProjLinearUnitsGeoKey (3076) = {u}: rigor knows metres (9001), feet (9002) and \
                 US survey feet (9003)"
            )),
        }
    }

    /// A user-defined projection (3074 = 32767) as a PROJ string on the geographic CS.
    fn user_projection(&self, geographic: u16) -> Result<String, String> {
        let (units, metres) = match self.short(3076) {
            None | Some(9001) => ("m", 1.0),
            Some(9002) => ("ft", 0.3048),
            Some(9003) => ("us-ft", 1200.0 / 3937.0),
            Some(u) => {
                return Err(format!(
                    "ProjLinearUnitsGeoKey (3076) = {u}: rigor knows metres (9001), feet (9002) \
                     and US survey feet (9003)"
                ));
            }
        };
        let degrees = match self.short(2054) {
            None | Some(9102) => 1.0,
            Some(9101) => 180.0 / std::f64::consts::PI,
            Some(9105) => 0.9,
            Some(u) => {
                return Err(format!(
                    "GeogAngularUnitsGeoKey (2054) = {u} is not supported"
                ));
            }
        };
        let angle = |k: u16| self.double(k).map(|v| v * degrees);
        let length = |k: u16| self.double(k).map(|v| v * metres);
        let need = |v: Option<f64>, what: &str| {
            v.ok_or_else(|| format!("the user-defined projection lacks its {what}"))
        };
        let transform = self.short(3075).ok_or(
            "a user-defined projection (ProjectionGeoKey 3074 = 32767) without \
             ProjCoordTransGeoKey (3075)",
        )?;
        let origin = |lat: u16, lon: u16, fe: u16, fn_: u16| -> Result<String, String> {
            Ok(format!(
                "+lat_0={} +lon_0={} +x_0={} +y_0={}",
                angle(lat).unwrap_or(0.0),
                need(angle(lon), "origin longitude")?,
                length(fe).unwrap_or(0.0),
                length(fn_).unwrap_or(0.0)
            ))
        };
        // Two standard parallels and the false origin (its own keys when given, else the
        // natural origin's): Lambert conic conformal 2SP and Albers.
        let two_parallels = |proj: &str| -> std::result::Result<String, String> {
            Ok(format!(
                "+proj={proj} +lat_1={} +lat_2={} {}",
                need(angle(3078), "first standard parallel")?,
                need(angle(3079), "second standard parallel")?,
                if self.double(3085).is_some() || self.double(3084).is_some() {
                    origin(3085, 3084, 3086, 3087)?
                } else {
                    origin(3081, 3080, 3082, 3083)?
                }
            ))
        };
        let projection = match transform {
            // CT_TransverseMercator
            1 => format!(
                "+proj=tmerc {} +k_0={}",
                origin(3081, 3080, 3082, 3083)?,
                self.double(3092).unwrap_or(1.0)
            ),
            // CT_LambertConfConic_2SP: false origin
            8 => two_parallels("lcc")?,
            // CT_LambertConfConic_1SP (GeoTIFF's CT_LambertConfConic_Helmert)
            9 => {
                let lat0 = need(angle(3081), "origin latitude")?;
                format!(
                    "+proj=lcc +lat_1={lat0} {} +k_0={}",
                    origin(3081, 3080, 3082, 3083)?,
                    self.double(3092).unwrap_or(1.0)
                )
            }
            // CT_AlbersEqualArea
            11 => two_parallels("aea")?,
            t => {
                return Err(format!(
                    "ProjCoordTransGeoKey (3075) = {t}: rigor maps transverse Mercator (1), \
                     Lambert conic conformal (8, 9) and Albers (11); give the CRS as WKT"
                ));
            }
        };
        let base = super::proj::proj_string(&format!("EPSG:{geographic}"))?;
        let datum: Vec<&str> = base
            .split_whitespace()
            .filter(|t| {
                !t.starts_with("+proj=")
                    && !t.starts_with("+no_defs")
                    && !t.starts_with("+type=")
                    && !t.starts_with("+units=")
            })
            .collect();
        Ok(format!(
            "{projection} {} +units={units} +no_defs +type=crs",
            datum.join(" ")
        ))
    }
}

enum Definition {
    Native(Crs),
    Text(String),
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A key directory with short values only.
    fn dir(keys: &[(u16, u16)]) -> Vec<u8> {
        let mut s = vec![1u16, 1, 0, keys.len() as u16];
        for &(k, v) in keys {
            s.extend([k, 0, 1, v]);
        }
        s.iter().flat_map(|v| v.to_le_bytes()).collect()
    }

    fn crs(keys: &[(u16, u16)]) -> Result<Option<Crs>, String> {
        GeoKeys::parse(&dir(keys), None, None)?.crs()
    }

    fn utm(zone: u8, north: bool) -> Crs {
        Crs::Utm(UtmZone::new(zone, north).unwrap())
    }

    #[test]
    fn epsg_and_user_defined_utm() {
        assert_eq!(
            crs(&[(1024, 1), (3072, 32632)]).unwrap(),
            Some(utm(32, true))
        );
        // Leeward's strip: a user-defined PCS with EPSG's UTM 11N projection on WGS 84.
        let leeward = [(1024, 1), (2048, 4326), (3072, USER_DEFINED), (3074, 16011)];
        assert_eq!(crs(&leeward).unwrap(), Some(utm(11, true)));
        let south = [(1024, 1), (2048, 4326), (3072, USER_DEFINED), (3074, 16156)];
        assert_eq!(crs(&south).unwrap(), Some(utm(56, false)));
        // The datum instead of the geographic CS (6326 → 4326), and no model key.
        let by_datum = [
            (2048, USER_DEFINED),
            (2050, 6326),
            (3072, USER_DEFINED),
            (3074, 16032),
        ];
        assert_eq!(crs(&by_datum).unwrap(), Some(utm(32, true)));
        // UTM 11N on NAD83 is EPSG:26911 (PROJ identifies it).
        let nad83 = [(1024, 1), (2048, 4269), (3072, USER_DEFINED), (3074, 16011)];
        assert_eq!(crs(&nad83).unwrap().unwrap().epsg(), Some(26911));
    }

    #[test]
    fn vertical_geographic_and_geocentric_models() {
        let c = crs(&[(1024, 1), (3072, 2154), (4096, 5720)])
            .unwrap()
            .unwrap();
        assert_eq!(c.to_string(), "EPSG:2154+5720");
        // GeoTIFF 1.0's ellipsoid "vertical" codes are ellipsoidal heights.
        assert_eq!(
            crs(&[(1024, 1), (3072, 32632), (4096, 5030)]).unwrap(),
            Some(utm(32, true))
        );
        assert_eq!(
            crs(&[(1024, 2), (2048, 4326)]).unwrap().unwrap().epsg(),
            Some(4326)
        );
        assert_eq!(crs(&[(1024, 3)]).unwrap(), Some(Crs::Ecef));
        assert_eq!(crs(&[(1025, 1)]).unwrap(), None);
    }

    #[test]
    fn doubles_and_ascii_are_read_by_offset() {
        let s = [
            1u16, 1, 0, 3, 1026, 34737, 6, 0, 3080, 34736, 1, 1, 1024, 0, 1, 1,
        ];
        let d: Vec<u8> = s.iter().flat_map(|v| v.to_le_bytes()).collect();
        let doubles: Vec<u8> = [7.0f64, -117.0]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        let k = GeoKeys::parse(&d, Some(&doubles), Some(b"hello|")).unwrap();
        assert_eq!(k.double(3080), Some(-117.0));
        assert_eq!(k.citation(), Some("hello"));
    }

    #[test]
    fn bad_keys_are_errors_naming_them() {
        assert!(GeoKeys::parse(&[1, 0, 1], None, None).is_err());
        let mut short = dir(&[(1024, 1)]);
        short.truncate(12);
        assert!(
            GeoKeys::parse(&short, None, None)
                .unwrap_err()
                .contains("announces 1")
        );
        let e = GeoKeys::parse(
            &[1u16, 1, 0, 1, 3080, 34736, 1, 5]
                .iter()
                .flat_map(|v| v.to_le_bytes())
                .collect::<Vec<u8>>(),
            None,
            None,
        )
        .unwrap_err();
        assert!(e.contains("3080") && e.contains("34736"), "{e}");
        let e = crs(&[(1024, 1), (2048, 4326), (3072, USER_DEFINED)]).unwrap_err();
        assert!(e.contains("ProjectionGeoKey 3074"), "{e}");
        let e = crs(&[
            (1024, 1),
            (2048, 4326),
            (3072, USER_DEFINED),
            (3074, USER_DEFINED),
            (3075, 20),
        ])
        .unwrap_err();
        assert!(e.contains("ProjCoordTransGeoKey (3075) = 20"), "{e}");
        let e = crs(&[(1024, 1), (3072, 32632), (3076, 9036)]);
        assert!(e.is_ok(), "an EPSG code carries its own unit: {e:?}");
    }
}
