//! Puts ECEF points into the output CRS (MODEL.md §5) and their covariances into that CRS's
//! axes (§6), and turns points of a CRS back into ECEF (delivered strips, §8).
//!
//! - ECEF: as is; σ along the ECEF axes.
//! - WGS 84 / UTM (rigor's own Karney–Krüger series): σ in grid axes — east-north-up at the
//!   point, then the height factor (east × N/(N+h), north × M/(M+h)), the meridian convergence
//!   and the point scale factor.
//! - WGS 84 geographic 3D (EPSG:4979): longitude, latitude (°), ellipsoidal height (m); σ in
//!   metres along local east, north, up.
//! - Any other CRS through PROJ ([`crate::crs::proj`]): coordinates by PROJ's operation from WGS
//!   84; for a projected CRS, σ in its axes with the projection's partial derivatives at the
//!   point (`proj_factors`: ∂x/∂λ, ∂x/∂φ, ∂y/∂λ, ∂y/∂φ, so non-conformal projections are right
//!   too) over the radii of curvature at the point's height, in the CRS's unit (US survey feet
//!   for most State Plane codes); a geoid (vertical datum) moves heights without changing σ
//!   (only the vertical unit scales σ_z). Geographic PROJ CRSs keep σ in metres east, north,
//!   up; geocentric ones along their axes.
//!
//! THU/TVU use the same axes as σ (local east-north-up, or the grid axes for a projected CRS).

use std::path::Path;
use std::sync::Arc;

use super::cpu::GeorefPoint;
use crate::crs::proj::Transform;
use crate::crs::{Crs, Horizontal, ProjCrs};
use crate::frames::local_utm::{ExactMap, LocalBox, LocalUtm};
use crate::frames::{
    Mat3, Vec3, ecef_to_enu_rotation, ecef_to_geodetic, geodetic_to_ecef, utm::UtmZone,
};
use crate::uncertainty::{PointSigma, point_sigma};
use crate::{Error, Result};

/// A PROJ CRS with its operation from WGS 84.
pub struct ProjFrame {
    crs: Arc<ProjCrs>,
    transform: Transform,
}

impl std::fmt::Debug for ProjFrame {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ProjFrame")
            .field("crs", &self.crs.definition)
            .field("transform", &self.transform)
            .finish()
    }
}

impl PartialEq for ProjFrame {
    fn eq(&self, other: &Self) -> bool {
        self.crs == other.crs
    }
}

impl ProjFrame {
    fn new(crs: Arc<ProjCrs>) -> Result<ProjFrame> {
        let label = format!("CRS \"{}\" ({})", crs.definition, crs.name);
        let usage = |e: String| Error::Usage(format!("{label}: {e}"));
        let transform = Transform::new(&crs.definition).map_err(usage)?;
        let frame = ProjFrame { crs, transform };
        frame.check_derivatives().map_err(usage)?;
        Ok(frame)
    }

    /// PROJ's derivatives against PROJ's own coordinates at the centre of the CRS's area of
    /// use, once: the Jacobian [`ProjFrame::forward`] builds from `proj_factors` (on the CRS's
    /// own ellipsoid) against central differences of the operation itself over 10 m steps
    /// east and north on WGS 84. That catches a derivative in other units or axes than the
    /// coordinates (a south-oriented grid, say), which would put σ in the wrong axes. They
    /// differ by the datum shift's scale and rotation only (a few 1e-6).
    fn check_derivatives(&self) -> std::result::Result<(), String> {
        let (Some(_), Some((lon, lat))) = (&self.transform.projection, self.transform.area_centre)
        else {
            return Ok(());
        };
        let (lat, lon) = (lat.to_radians(), lon.to_radians());
        let (n, m) = crate::frames::radii_of_curvature(lat);
        let step = 10.0;
        let at = |east: f64, north: f64| -> std::result::Result<[f64; 3], String> {
            let lon = lon + east / (n * lat.cos());
            let lat = lat + north / m;
            Ok(self.forward(lat, lon, 0.0, false)?.0)
        };
        let (e, w, no, so) = (
            at(step, 0.0)?,
            at(-step, 0.0)?,
            at(0.0, step)?,
            at(0.0, -step)?,
        );
        let numeric = [
            (e[0] - w[0]) / (2.0 * step),
            (no[0] - so[0]) / (2.0 * step),
            (e[1] - w[1]) / (2.0 * step),
            (no[1] - so[1]) / (2.0 * step),
        ];
        let Some(j) = self.forward(lat, lon, 0.0, true)?.1 else {
            return Err("PROJ gives no derivatives".into());
        };
        let analytic = [j[(0, 0)], j[(0, 1)], j[(1, 0)], j[(1, 1)]];
        let norm = analytic.iter().map(|v| v * v).sum::<f64>().sqrt();
        let diff = analytic
            .iter()
            .zip(numeric)
            .map(|(a, b)| (a - b).powi(2))
            .sum::<f64>()
            .sqrt();
        // NaN fails too.
        if diff.is_nan() || diff > 1e-4 * norm {
            return Err(format!(
                "PROJ's derivatives of the projection ({analytic:?} {unit}/m) do not match its \
                 coordinates ({numeric:?} {unit}/m) at longitude {:.6}°, latitude {:.6}°: rigor \
                 cannot put σ into this CRS's axes",
                lon.to_degrees(),
                lat.to_degrees(),
                unit = self.crs.unit.name
            ));
        }
        Ok(())
    }

    /// WGS 84 latitude, longitude (rad) and ellipsoidal height of a point of the CRS: PROJ's
    /// inverse, then Newton steps on PROJ's forward until that reproduces the point to 1e-7 of
    /// the CRS's unit (1e-11° for geographic CRSs, about a micrometre). The forward is what wrote the point (rigor's, or PDAL's through PROJ);
    /// PROJ's inverse alone can miss it by a millimetre: a 2D CRS with a datum shift takes the
    /// given height (WGS 84's, passed through) as its own ellipsoid's, and some inverses are
    /// series (LAEA's authalic latitude).
    fn inverse(&self, xyz: [f64; 3]) -> std::result::Result<(f64, f64, f64), String> {
        let [lon, lat, h] = self.transform.inverse(xyz)?;
        let (mut lat, mut lon, mut h) = (lat.to_radians(), lon.to_radians(), h);
        if self.crs.horizontal == Horizontal::Geocentric {
            return Ok((lat, lon, h));
        }
        let geographic = self.crs.horizontal == Horizontal::Geographic;
        let tolerance = if geographic {
            Vec3::new(1e-11, 1e-11, 1e-7)
        } else {
            Vec3::new(1e-7, 1e-7, 1e-7)
        };
        for _ in 0..5 {
            let (f, j) = self.forward(lat, lon, h, true)?;
            let r = Vec3::new(xyz[0] - f[0], xyz[1] - f[1], xyz[2] - f[2]);
            if r.abs().iter().zip(tolerance.iter()).all(|(a, t)| a <= t) {
                break;
            }
            let (n, m) = crate::frames::radii_of_curvature(lat);
            if geographic {
                let vertical = self.crs.vertical.as_ref().map_or(1.0, |v| v.metres);
                lon += r.x.to_radians();
                lat += r.y.to_radians();
                h += r.z * vertical;
                continue;
            }
            let d = j
                .and_then(|j| j.try_inverse())
                .ok_or("the projection's Jacobian is singular there")?
                * r;
            lon += d.x / ((n + h) * lat.cos());
            lat += d.y / (m + h);
            h += d.z;
        }
        Ok((lat, lon, h))
    }

    /// The CRS's coordinates of a WGS 84 point, and with `jacobian` the map from local east,
    /// north, up (m) at the point to the CRS's axes.
    fn forward(
        &self,
        lat: f64,
        lon: f64,
        h: f64,
        jacobian: bool,
    ) -> std::result::Result<([f64; 3], Option<Mat3>), String> {
        let p = &self.crs;
        let want = jacobian && self.transform.projection.is_some();
        let (xyz, d) = self.transform.forward(
            [lon.to_degrees(), lat.to_degrees(), h],
            want.then_some((lon, lat)),
        )?;
        if !jacobian {
            return Ok((xyz, None));
        }
        let vertical = p.vertical.as_ref().map_or(1.0, |v| 1.0 / v.metres);
        let j = match (p.horizontal, d, &self.transform.projection) {
            (Horizontal::Projected, Some([xl, xp, yl, yp]), Some(s)) => {
                // East and north steps at height h on the CRS's own ellipsoid.
                let sl = lat.sin();
                let w2 = 1.0 - s.e2 * sl * sl;
                let n = s.a / w2.sqrt();
                let m = s.a * (1.0 - s.e2) / (w2 * w2.sqrt());
                let (de, dn) = (1.0 / ((n + h) * lat.cos()), 1.0 / (m + h));
                let u = 1.0 / p.unit.metres;
                Mat3::new(
                    xl * de * u,
                    xp * dn * u,
                    0.0,
                    yl * de * u,
                    yp * dn * u,
                    0.0,
                    0.0,
                    0.0,
                    vertical,
                )
            }
            _ => Mat3::from_diagonal(&Vec3::new(1.0, 1.0, vertical)),
        };
        Ok((xyz, Some(j)))
    }
}

/// A point of a CRS placed in ECEF by [`OutputFrame::locate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Located {
    /// The point, ECEF (m).
    pub ecef: [f64; 3],
    /// ECEF → this CRS's axes at the point, when the inverse gave it.
    to_axes: Option<Mat3>,
}

/// A projected CRS (UTM, or PROJ's) as the exact map of a local fit: the coordinates and the
/// Jacobian of [`OutputFrame::projected`] (NaN where PROJ fails, which no fit accepts).
struct ForwardMap<'a>(&'a OutputFrame);

impl ExactMap for ForwardMap<'_> {
    fn value(&self, ecef: &[f64; 3]) -> [f64; 3] {
        self.0.project(*ecef)
    }

    fn with_jacobian(&self, ecef: &[f64; 3]) -> ([f64; 3], Mat3) {
        self.0
            .projected(*ecef)
            .unwrap_or(([f64::NAN; 3], Mat3::from_element(f64::NAN)))
    }

    fn jacobian_tolerance(&self) -> f64 {
        self.0.fit_jacobian_tolerance()
    }
}

/// A projected CRS's inverse (CRS coordinates → ECEF, and its Jacobian) as the exact map of a
/// local fit; NaN where the frame cannot place a point.
struct InverseMap<'a>(&'a OutputFrame);

impl ExactMap for InverseMap<'_> {
    fn value(&self, xyz: &[f64; 3]) -> [f64; 3] {
        self.0.locate(*xyz).map_or([f64::NAN; 3], |at| at.ecef)
    }

    fn with_jacobian(&self, xyz: &[f64; 3]) -> ([f64; 3], Mat3) {
        let nan = ([f64::NAN; 3], Mat3::from_element(f64::NAN));
        let Ok(at) = self.0.locate(*xyz) else {
            return nan;
        };
        match at
            .to_axes
            .or_else(|| self.0.projected(at.ecef).map(|(_, q)| q))
        {
            Some(q) => q.try_inverse().map_or(nan, |inv| (at.ecef, inv)),
            None => nan,
        }
    }

    fn jacobian_tolerance(&self) -> f64 {
        self.0.fit_jacobian_tolerance()
    }
}

/// [`OutputFrame::locate`] for the points of one block, through its inverse fit where there is
/// one (points outside the fitted box, and other CRSs, take the frame's own path).
#[derive(Debug)]
pub struct BlockLocation<'a> {
    frame: &'a OutputFrame,
    fit: Option<LocalUtm>,
}

impl BlockLocation<'_> {
    /// Whether the block has a local fit.
    pub fn is_fitted(&self) -> bool {
        self.fit.is_some()
    }

    #[inline]
    pub fn locate(&self, xyz: [f64; 3]) -> Result<Located> {
        if let Some((ecef, d)) = self
            .fit
            .as_ref()
            .and_then(|f| f.project_with_jacobian(&xyz))
            && let Some(to_axes) = d.try_inverse()
        {
            return Ok(Located {
                ecef,
                to_axes: Some(to_axes),
            });
        }
        self.frame.locate(xyz)
    }
}

/// [`OutputFrame::project`] and [`OutputFrame::project_covariance`] for the points of one
/// block, through its local fit where there is one (each point outside the fitted box, and
/// every point of other CRSs, takes the frame's own path).
#[derive(Debug)]
pub struct BlockProjection<'a> {
    frame: &'a OutputFrame,
    fit: Option<LocalUtm>,
}

impl BlockProjection<'_> {
    /// Whether the block has a local fit (UTM and projected PROJ CRSs).
    pub fn is_fitted(&self) -> bool {
        self.fit.is_some()
    }

    #[inline]
    pub fn project(&self, ecef: [f64; 3]) -> [f64; 3] {
        match self.fit.as_ref().and_then(|f| f.project(&ecef)) {
            Some(xyz) => xyz,
            None => self.frame.project(ecef),
        }
    }

    #[inline]
    pub fn project_covariance(&self, ecef: [f64; 3], cov: &Mat3) -> ([f64; 3], PointSigma) {
        match self
            .fit
            .as_ref()
            .and_then(|f| f.project_with_jacobian(&ecef))
        {
            // The series' path rotates with the same Jacobian (`enu_to_grid_at_height · enu`)
            // and takes THU/TVU in the grid axes too.
            Some((xyz, to_grid)) => (xyz, point_sigma(cov, Some(&to_grid), None)),
            None => self.frame.project_covariance(ecef, cov),
        }
    }
}

/// A resolved output CRS, ready to project points.
#[derive(Debug, Clone, PartialEq)]
pub enum OutputFrame {
    Ecef,
    Utm(UtmZone),
    /// WGS 84 geographic 3D (EPSG:4979).
    Geographic,
    /// Any other CRS, through PROJ.
    Proj(Arc<ProjFrame>),
}

impl OutputFrame {
    /// `crs` must be resolved (no automatic zone left). A PROJ CRS gets its operation from WGS
    /// 84 here: a missing grid or a ballpark-only transformation is a usage error (exit 2).
    pub fn new(crs: Crs) -> Result<OutputFrame> {
        match crs {
            Crs::Ecef => Ok(OutputFrame::Ecef),
            Crs::Utm(z) => Ok(OutputFrame::Utm(z)),
            Crs::Geographic => Ok(OutputFrame::Geographic),
            Crs::Proj(p) => Ok(OutputFrame::Proj(Arc::new(ProjFrame::new(p)?))),
            Crs::UtmAuto => Err(Error::Internal(
                "the UTM zone must be resolved before projecting".into(),
            )),
        }
    }

    /// The frame of a delivered LAS/LAZ file's CRS (its WKT record or GeoTIFF keys,
    /// [`crate::io::las::read_crs`]); an error when the file carries none.
    pub fn from_las(path: &Path) -> Result<OutputFrame> {
        match crate::io::las::read_crs(path)? {
            Some(crs) => OutputFrame::new(crs).map_err(|e| match e {
                Error::Usage(m) => Error::file(path, m),
                other => other,
            }),
            None => Err(Error::file(
                path,
                "the file carries no CRS (no WKT record, no GeoTIFF keys): rigor cannot place \
                 its points",
            )),
        }
    }

    pub fn crs(&self) -> Crs {
        match self {
            OutputFrame::Ecef => Crs::Ecef,
            OutputFrame::Utm(z) => Crs::Utm(*z),
            OutputFrame::Geographic => Crs::Geographic,
            OutputFrame::Proj(p) => Crs::Proj(p.crs.clone()),
        }
    }

    /// Whether x and y are map coordinates (projected), longitude and latitude (geographic) or
    /// geocentric.
    pub fn horizontal(&self) -> Horizontal {
        match self {
            OutputFrame::Ecef => Horizontal::Geocentric,
            OutputFrame::Utm(_) => Horizontal::Projected,
            OutputFrame::Geographic => Horizontal::Geographic,
            OutputFrame::Proj(p) => p.crs.horizontal,
        }
    }

    /// PROJ's operation from WGS 84, its accuracy (m) where EPSG gives one, and the missing
    /// grids of more accurate operations; `None` for rigor's own CRSs.
    pub fn operation(&self) -> Option<(&str, Option<f64>, &[String])> {
        match self {
            OutputFrame::Proj(p) => Some((
                p.transform.operation.as_str(),
                p.transform.accuracy_m,
                p.transform.missing_grids.as_slice(),
            )),
            _ => None,
        }
    }

    /// The default LAS scale per axis, in the CRS's units: 1 mm (or 0.001 of the CRS's unit),
    /// and for geographic output 1e-9° (≈ 0.1 mm) in longitude and latitude, 0.1 mm in height.
    pub fn default_scale(&self) -> [f64; 3] {
        match self.horizontal() {
            Horizontal::Geographic => [1e-9, 1e-9, 1e-4],
            _ => [1e-3; 3],
        }
    }

    /// The point's coordinates in the output CRS (m; degrees for geographic output; the
    /// CRS's units for a PROJ CRS). NaN where PROJ cannot transform the point (the LAS writer
    /// then reports it).
    #[inline]
    pub fn project(&self, ecef: [f64; 3]) -> [f64; 3] {
        match self {
            OutputFrame::Ecef => ecef,
            OutputFrame::Utm(zone) => {
                let (lat, lon, h) = ecef_to_geodetic(&Vec3::from(ecef));
                let g = zone.forward(lat, lon);
                [g.easting, g.northing, h]
            }
            OutputFrame::Geographic => {
                let (lat, lon, h) = ecef_to_geodetic(&Vec3::from(ecef));
                [lon.to_degrees(), lat.to_degrees(), h]
            }
            OutputFrame::Proj(p) => {
                let (lat, lon, h) = ecef_to_geodetic(&Vec3::from(ecef));
                p.forward(lat, lon, h, false)
                    .map_or([f64::NAN; 3], |(xyz, _)| xyz)
            }
        }
    }

    /// The projection of one block of nearby points (`points`: their ECEF positions, invalid
    /// ones left out): for UTM and projected PROJ CRSs a local polynomial fitted to the block
    /// and checked against the exact path (the series, or PROJ itself at the nodes;
    /// [`crate::frames::local_utm`], within 5 µm of the CRS's unit), 6–15× cheaper per point;
    /// the frame itself otherwise (geographic, geocentric), or where no fit is accepted (a grid
    /// shift or geoid whose interpolation kinks inside the block, say).
    pub fn for_block(&self, points: impl IntoIterator<Item = [f64; 3]>) -> BlockProjection<'_> {
        let fit = match self.horizontal() {
            Horizontal::Projected => {
                LocalBox::of(points).and_then(|b| LocalUtm::fit(&ForwardMap(self), &b))
            }
            _ => None,
        };
        BlockProjection { frame: self, fit }
    }

    /// [`OutputFrame::locate`] for one block of nearby points of this CRS (a delivered strip's
    /// chunk, in record order): for UTM and projected PROJ CRSs a local fit of the inverse,
    /// CRS coordinates → ECEF, checked against [`OutputFrame::locate`] like the forward fit; its
    /// gradient inverted gives the covariance's rotation.
    pub fn for_block_inverse(
        &self,
        points: impl IntoIterator<Item = [f64; 3]>,
    ) -> BlockLocation<'_> {
        let fit = match self.horizontal() {
            Horizontal::Projected => {
                LocalBox::axis_aligned(points).and_then(|b| LocalUtm::fit(&InverseMap(self), &b))
            }
            _ => None,
        };
        BlockLocation { frame: self, fit }
    }

    /// A projected CRS's coordinates of an ECEF point and the Jacobian ∂(x, y, z)/∂(X, Y, Z)
    /// its covariance rotates with (UTM: `enu_to_grid_at_height · enu`; PROJ: its derivatives
    /// over the radii at the point's height, times enu); `None` for other CRSs and where PROJ
    /// fails.
    fn projected(&self, ecef: [f64; 3]) -> Option<([f64; 3], Mat3)> {
        let (lat, lon, h) = ecef_to_geodetic(&Vec3::from(ecef));
        let enu = ecef_to_enu_rotation(lat, lon);
        match self {
            OutputFrame::Utm(zone) => {
                let gp = zone.forward(lat, lon);
                let to_grid = gp.enu_to_grid_at_height(lat, h) * enu;
                Some(([gp.easting, gp.northing, h], to_grid))
            }
            OutputFrame::Proj(p) if p.crs.horizontal == Horizontal::Projected => {
                match p.forward(lat, lon, h, true) {
                    Ok((xyz, Some(j))) => Some((xyz, j * enu)),
                    _ => None,
                }
            }
            _ => None,
        }
    }

    /// How far a local fit's gradient may differ from [`OutputFrame::projected`]'s Jacobian:
    /// UTM's is the series' own derivative; PROJ's derivatives are the projection's alone, on
    /// the CRS's ellipsoid, so a datum shift's scale and rotation (a few 1e-6, see
    /// [`ProjFrame::check_derivatives`]) are in the coordinates, and so in the fit's gradient,
    /// but not in them. The fit's σ then differ from the per-point path's by that much, 50 nm
    /// on a σ of 5 cm.
    fn fit_jacobian_tolerance(&self) -> f64 {
        match self {
            OutputFrame::Utm(_) => crate::frames::local_utm::JACOBIAN_TOLERANCE,
            _ => 2e-5,
        }
    }

    /// A point stored in this CRS (as a delivered LAS holds it) placed in ECEF, with the
    /// rotation its covariance needs into this CRS's axes where the inverse finds it on the way
    /// (UTM: the inverse series gives the convergence and scale, so no forward projection).
    /// [`OutputFrame::sigma_at`] then equals [`OutputFrame::project_covariance`] at the point.
    pub fn locate(&self, xyz: [f64; 3]) -> Result<Located> {
        if let OutputFrame::Utm(zone) = self
            && xyz.iter().all(|v| v.is_finite())
        {
            let (lat, lon, grid) = zone.inverse_with_factors(xyz[0], xyz[1]);
            let h = xyz[2];
            return Ok(Located {
                ecef: geodetic_to_ecef(lat, lon, h).into(),
                to_axes: Some(grid.enu_to_grid_at_height(lat, h) * ecef_to_enu_rotation(lat, lon)),
            });
        }
        Ok(Located {
            ecef: self.to_ecef(xyz)?,
            to_axes: None,
        })
    }

    /// σ and THU/TVU in this CRS's axes of an ECEF covariance (m²) at a located point.
    #[inline]
    pub fn sigma_at(&self, at: &Located, cov: &Mat3) -> PointSigma {
        match &at.to_axes {
            Some(q) => point_sigma(cov, Some(q), None),
            None => self.project_covariance(at.ecef, cov).1,
        }
    }

    /// Coordinates and, from the point's ECEF covariance, σ in the output axes with THU/TVU.
    #[inline]
    pub fn project_with_sigma(&self, g: &GeorefPoint) -> ([f64; 3], PointSigma) {
        self.project_covariance(g.ecef, &g.covariance())
    }

    /// [`OutputFrame::project_with_sigma`] for a point and an ECEF covariance (m²) given
    /// apart. NaN where PROJ cannot transform the point.
    pub fn project_covariance(&self, ecef: [f64; 3], cov: &Mat3) -> ([f64; 3], PointSigma) {
        let nan = || {
            (
                [f64::NAN; 3],
                PointSigma {
                    sigma: [f64::NAN; 3],
                    total_thu: f64::NAN,
                    total_tvu: f64::NAN,
                },
            )
        };
        // Projected: σ and THU/TVU in the grid axes.
        if self.horizontal() == Horizontal::Projected {
            return match self.projected(ecef) {
                Some((xyz, axes)) => (xyz, point_sigma(cov, Some(&axes), None)),
                None => nan(),
            };
        }
        let (lat, lon, h) = ecef_to_geodetic(&Vec3::from(ecef));
        let enu = ecef_to_enu_rotation(lat, lon);
        match self {
            OutputFrame::Ecef => (ecef, point_sigma(cov, None, Some(&enu))),
            OutputFrame::Geographic => (
                [lon.to_degrees(), lat.to_degrees(), h],
                point_sigma(cov, Some(&enu), None),
            ),
            // Geographic (σ along east, north, up) or geocentric (along its axes, THU/TVU
            // level at the point).
            OutputFrame::Proj(p) => match p.forward(lat, lon, h, true) {
                Ok((xyz, Some(j))) => {
                    let geocentric = p.crs.horizontal == Horizontal::Geocentric;
                    let axes = if geocentric { j } else { j * enu };
                    (
                        xyz,
                        point_sigma(cov, Some(&axes), geocentric.then_some(&enu)),
                    )
                }
                _ => nan(),
            },
            // Projected: answered above.
            OutputFrame::Utm(_) => nan(),
        }
    }

    /// The inverse of [`OutputFrame::project`]: a point of the CRS (as a LAS file stores it)
    /// back to ECEF (m). Heights are those the CRS carries (ellipsoidal; a compound CRS's
    /// vertical datum is undone by PROJ with its geoid).
    pub fn to_ecef(&self, xyz: [f64; 3]) -> Result<[f64; 3]> {
        if !xyz.iter().all(|v| v.is_finite()) {
            return Err(Error::Usage(format!("point {xyz:?} is not finite")));
        }
        let from_geodetic =
            |lat: f64, lon: f64, h: f64| -> [f64; 3] { geodetic_to_ecef(lat, lon, h).into() };
        match self {
            OutputFrame::Ecef => Ok(xyz),
            OutputFrame::Utm(zone) => {
                let (lat, lon) = zone.inverse(xyz[0], xyz[1]);
                Ok(from_geodetic(lat, lon, xyz[2]))
            }
            OutputFrame::Geographic => {
                if xyz[1].abs() > 90.0 {
                    return Err(Error::Usage(format!(
                        "latitude {}° is beyond ±90° (EPSG:4979 points are longitude, latitude, \
                         height)",
                        xyz[1]
                    )));
                }
                Ok(from_geodetic(
                    xyz[1].to_radians(),
                    xyz[0].to_radians(),
                    xyz[2],
                ))
            }
            OutputFrame::Proj(p) => {
                let (lat, lon, h) = p
                    .inverse(xyz)
                    .map_err(|e| Error::Usage(format!("CRS \"{}\": {e}", p.crs.definition)))?;
                Ok(from_geodetic(lat, lon, h))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::crs::proj::Transform;

    fn proj(s: &str) -> OutputFrame {
        OutputFrame::new(s.parse().unwrap()).unwrap()
    }

    #[test]
    fn round_trips_through_every_kind() {
        let x: [f64; 3] =
            geodetic_to_ecef(48.85f64.to_radians(), 2.35f64.to_radians(), 321.0).into();
        for f in [
            OutputFrame::Ecef,
            OutputFrame::Geographic,
            OutputFrame::Utm(UtmZone::new(31, true).unwrap()),
            proj("EPSG:2154"),
            proj("EPSG:32631+5773"),
            proj("EPSG:4326"),
        ] {
            let back = f.to_ecef(f.project(x)).unwrap();
            let err = (Vec3::from(back) - Vec3::from(x)).norm();
            assert!(err < 1e-6, "{f:?}: {err} m");
        }
    }

    /// The block path that georef takes for UTM against PROJ itself, over a whole zone and
    /// ±80° latitude: PROJ's inverse of EPSG:4978 gives each ECEF point's geodetic position,
    /// PROJ's UTM its grid coordinates; rigor's fitted polynomial must be within 5 µm (the fit's
    /// own check; the issue asks for 0.05 mm).
    #[test]
    fn utm_blocks_match_proj_over_the_whole_zone() {
        let geocentric = Transform::new("EPSG:4978").unwrap();
        let mut worst = 0.0f64;
        for (zone, code) in [(32u8, true), (19, false)] {
            let utm = UtmZone::new(zone, code).unwrap();
            let proj = Transform::new(&format!("EPSG:{}", utm.epsg())).unwrap();
            let lon0 = f64::from(utm.central_meridian_deg());
            for lat in (-80..=80).step_by(10).map(f64::from) {
                for dlon in [-3.5, -2.0, -0.5, 0.0, 1.0, 2.5, 3.5] {
                    // A 2 km × 2 km block from 0 to 3 km up, 64 points.
                    let (n, m) = crate::frames::radii_of_curvature(lat.to_radians());
                    let block: Vec<[f64; 3]> = (0..64)
                        .map(|i| {
                            let (u, v, w) = ((i % 4) as f64, ((i / 4) % 4) as f64, (i / 16) as f64);
                            let lat = lat.to_radians() + (v - 1.5) * 666.0 / m;
                            let lon =
                                (lon0 + dlon).to_radians() + (u - 1.5) * 666.0 / (n * lat.cos());
                            geodetic_to_ecef(lat, lon, 1000.0 * w).into()
                        })
                        .collect();
                    let frame = OutputFrame::Utm(utm);
                    let projection = frame.for_block(block.iter().copied());
                    assert!(projection.is_fitted(), "{lat}° {dlon}°");
                    for x in &block {
                        let geo = geocentric.inverse(*x).unwrap();
                        let (want, _) = proj.forward(geo, None).unwrap();
                        let got = projection.project(*x);
                        let (with_sigma, _) = projection.project_covariance(*x, &Mat3::identity());
                        for k in 0..3 {
                            let d = (got[k] - want[k])
                                .abs()
                                .max((with_sigma[k] - want[k]).abs());
                            worst = worst.max(d);
                            assert!(d < 5e-6, "{lat}° {dlon}° axis {k}: {d} m");
                        }
                    }
                }
            }
        }
        println!("worst difference from PROJ: {:.2} µm", worst * 1e6);
    }

    /// Projected PROJ CRSs take the same local fit with PROJ as its exact map: Lambert-93,
    /// RD New, State Plane New York in US feet and UTM + the EGM96 geoid, each on a 2 km ×
    /// 2 km × 1 km block inside its area. Coordinates within 5 µm (or 5e-6 ft) and
    /// σ within 2e-5 relative of PROJ per point (its derivatives leave out the datum shift's
    /// scale, which the fit's gradient carries).
    #[test]
    fn proj_blocks_match_proj_per_point() {
        for (crs, lat, lon) in [
            ("EPSG:2154", 46.5f64, 2.5f64),
            ("EPSG:28992", 52.1, 5.3),
            ("EPSG:2263", 40.75, -73.9),
            ("EPSG:32632+5773", 47.4, 8.5),
        ] {
            let frame = proj(crs);
            let (n, m) = crate::frames::radii_of_curvature(f64::to_radians(lat));
            let block: Vec<[f64; 3]> = (0..64)
                .map(|i| {
                    let (u, v, w) = ((i % 4) as f64, ((i / 4) % 4) as f64, (i / 16) as f64);
                    let la = lat.to_radians() + (v - 1.5) * 666.0 / m;
                    let lo = lon.to_radians() + (u - 1.5) * 666.0 / (n * la.cos());
                    geodetic_to_ecef(la, lo, 300.0 * w).into()
                })
                .collect();
            let projection = frame.for_block(block.iter().copied());
            let cov = Mat3::new(4e-4, 1e-5, -2e-5, 1e-5, 9e-4, 3e-5, -2e-5, 3e-5, 2.5e-3);
            let mut fitted = 0;
            for x in &block {
                let (want, ws) = frame.project_covariance(*x, &cov);
                let (got, gs) = projection.project_covariance(*x, &cov);
                for k in 0..3 {
                    assert!(
                        (got[k] - want[k]).abs() < 5e-6,
                        "{crs} axis {k}: {got:?} {want:?}"
                    );
                    let r = (gs.sigma[k] - ws.sigma[k]).abs() / ws.sigma[k];
                    assert!(r < 2e-5, "{crs} σ {k}: {r}");
                }
                assert!((gs.total_thu - ws.total_thu).abs() < 2e-5 * ws.total_thu);
                fitted += usize::from(projection.is_fitted());
            }
            println!("{crs}: fitted {}", fitted > 0);
            // Lambert-93 (RGF93 = WGS 84 to a metre, a null shift) is a smooth map: its block
            // must fit. The others take Helmert shifts here, but a grid installed elsewhere
            // (NTv2, a geoid) may kink inside the block, and then the per-point path serves.
            if crs == "EPSG:2154" {
                assert!(projection.is_fitted(), "{crs}");
            }
        }
    }

    /// The inverse fit (CRS coordinates → ECEF, as `tpu` places delivered points) against
    /// the frame's own `locate`: UTM at ±60° and across a zone's edge, Lambert-93 and State
    /// Plane New York in US feet; ECEF within 5 µm, σ within 2e-5 relative.
    #[test]
    fn inverse_blocks_match_locate() {
        let cov = Mat3::new(4e-4, 1e-5, -2e-5, 1e-5, 9e-4, 3e-5, -2e-5, 3e-5, 2.5e-3);
        for (frame, lat, lon) in [
            (
                OutputFrame::Utm(UtmZone::new(32, true).unwrap()),
                60.0f64,
                11.9f64,
            ),
            (
                OutputFrame::Utm(UtmZone::new(19, false).unwrap()),
                -60.0,
                -69.0,
            ),
            (proj("EPSG:2154"), 46.5, 2.5),
            (proj("EPSG:2263"), 40.75, -73.9),
        ] {
            let (n, m) = crate::frames::radii_of_curvature(lat.to_radians());
            let block: Vec<[f64; 3]> = (0..64)
                .map(|i| {
                    let (u, v, w) = ((i % 4) as f64, ((i / 4) % 4) as f64, (i / 16) as f64);
                    let la = lat.to_radians() + (v - 1.5) * 666.0 / m;
                    let lo = lon.to_radians() + (u - 1.5) * 666.0 / (n * la.cos());
                    frame.project(geodetic_to_ecef(la, lo, 300.0 * w).into())
                })
                .collect();
            let located = frame.for_block_inverse(block.iter().copied());
            // State Plane takes a Helmert shift here; with a grid installed elsewhere its block
            // may stay on the per-point path, which the checks below hold to as well.
            if !matches!(&frame, OutputFrame::Proj(p) if p.crs.definition == "EPSG:2263") {
                assert!(located.is_fitted(), "{frame:?}");
            }
            for xyz in &block {
                let want = frame.locate(*xyz).unwrap();
                let got = located.locate(*xyz).unwrap();
                let d = (Vec3::from(got.ecef) - Vec3::from(want.ecef)).norm();
                assert!(d < 5e-6, "{frame:?}: {d} m");
                let (a, b) = (frame.sigma_at(&got, &cov), frame.sigma_at(&want, &cov));
                for k in 0..3 {
                    let r = (a.sigma[k] - b.sigma[k]).abs() / b.sigma[k];
                    assert!(r < 2e-5, "{frame:?} σ {k}: {r}");
                }
            }
            // A point far outside the block takes the frame's path, exactly.
            let far = [block[0][0] + 2e4, block[0][1], block[0][2]];
            assert_eq!(located.locate(far).unwrap(), frame.locate(far).unwrap());
        }
    }

    #[test]
    fn the_height_factor_shrinks_grid_sigma_at_altitude() {
        // A point 3 km up: an isotropic 1 m ENU covariance maps to k·N/(N+h) in easting.
        let (lat, lon, h) = (47f64.to_radians(), 9.5f64.to_radians(), 3000.0);
        let x: [f64; 3] = geodetic_to_ecef(lat, lon, h).into();
        let zone = UtmZone::new(32, true).unwrap();
        let (_, s) = OutputFrame::Utm(zone).project_covariance(x, &Mat3::identity());
        let g = zone.forward(lat, lon);
        let (n, m) = crate::frames::radii_of_curvature(lat);
        let (c, sn) = (g.convergence.cos(), g.convergence.sin());
        let e = g.scale * ((c * n / (n + h)).powi(2) + (sn * m / (m + h)).powi(2)).sqrt();
        assert!((s.sigma[0] - e).abs() < 1e-12, "{} vs {e}", s.sigma[0]);
        // Without the factor σ_E would be k: off by h/N ≈ 4.7e-4.
        assert!((s.sigma[0] - g.scale).abs() > 4e-4 * g.scale);
    }

    #[test]
    fn points_proj_cannot_transform_are_nan_or_errors() {
        // LAEA's inverse exists only within twice the Earth's radius of its centre.
        let f = proj("EPSG:3035");
        match f.to_ecef([4.3e7, 3.2e7, 0.0]) {
            Err(Error::Usage(m)) => assert!(m.contains("EPSG:3035") && m.contains("PROJ"), "{m}"),
            other => panic!("{other:?}"),
        }
        // Its forward fails only at the antipode of its centre (52° N 10° E).
        let x: [f64; 3] =
            geodetic_to_ecef((-52f64).to_radians(), (-170f64).to_radians(), 0.0).into();
        let p = f.project(x);
        let (q, s) = f.project_covariance(x, &Mat3::identity());
        assert!(
            p.iter().chain(&q).chain(&s.sigma).all(|v| v.is_nan()),
            "{p:?} {q:?} {s:?}"
        );
    }

    #[test]
    fn a_missing_grid_is_a_usage_error_naming_it() {
        match OutputFrame::new("EPSG:5698".parse().unwrap()) {
            Err(Error::Usage(m)) => {
                assert!(m.contains("EPSG:5698") && m.contains("fr_ign_RAF18"), "{m}")
            }
            other => panic!("{other:?}"),
        }
    }
}
