//! PROJ, the field's library for coordinate operations, for the CRSs rigor does not compute
//! itself (MODEL.md §5): national grids, State Plane, UTM on other datums, compound CRSs with a
//! geoid height.
//!
//! rigor links the system libproj (9.x, found by pkg-config) through `proj-sys`'s raw bindings.
//! The high-level `proj` crate carries only 2-D coordinates and offers neither the list of
//! candidate operations (to refuse ballpark ones and name missing grids) nor the projection's
//! derivatives, so this module wraps the few C calls it needs.
//!
//! # Which operation
//!
//! From WGS 84 geographic 3D (EPSG:4979, the points' own frame) to the target CRS, PROJ lists
//! the candidate operations, best first (`proj_create_operations`, missing grids sort an
//! operation down). rigor takes the first for every point, so that a CRS always maps the same
//! way (a strip written with it reads back through the same operation): if that operation is a
//! ballpark one or needs a grid that is not installed, the CRS is refused (exit 2) and the
//! missing grids are named — never a silent metre-level shortcut.
//!
//! # Threads
//!
//! PROJ objects are not thread-safe: each belongs to a context used by one thread at a time.
//! A [`Transform`] keeps a pool of (context, operation) handles; a caller takes one for a point
//! and puts it back, and a new one is cloned (`proj_clone` into a fresh context) when all are
//! busy, so each rayon worker ends up with its own.

use std::cell::RefCell;
use std::ffi::{CStr, CString, c_char, c_int, c_void};
use std::ptr;
use std::sync::Mutex;

use proj_sys as ps;

// From proj_experimental.h, which proj-sys does not bind; libproj 9.x exports them.
unsafe extern "C" {
    fn proj_create_ellipsoidal_2D_cs(
        ctx: *mut ps::PJ_CONTEXT,
        kind: c_int,
        unit_name: *const c_char,
        unit_conv_factor: f64,
    ) -> *mut ps::PJ;
    fn proj_create_cartesian_2D_cs(
        ctx: *mut ps::PJ_CONTEXT,
        kind: c_int,
        unit_name: *const c_char,
        unit_conv_factor: f64,
    ) -> *mut ps::PJ;
    fn proj_create_geographic_crs_from_datum(
        ctx: *mut ps::PJ_CONTEXT,
        crs_name: *const c_char,
        datum_or_datum_ensemble: *mut ps::PJ,
        ellipsoidal_cs: *mut ps::PJ,
    ) -> *mut ps::PJ;
    fn proj_create_projected_crs(
        ctx: *mut ps::PJ_CONTEXT,
        crs_name: *const c_char,
        geodetic_crs: *const ps::PJ,
        conversion: *const ps::PJ,
        coordinate_system: *const ps::PJ,
    ) -> *mut ps::PJ;
}
/// `PJ_ELLPS2D_LONGITUDE_LATITUDE` and `PJ_CART2D_EASTING_NORTHING`: the first of their enums.
const LON_LAT: c_int = 0;
const EASTING_NORTHING: c_int = 0;

/// The horizontal part of a CRS.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Horizontal {
    Projected,
    Geographic,
    Geocentric,
}

/// A unit of length: its name and size in metres.
#[derive(Debug, Clone, PartialEq)]
pub struct Unit {
    pub name: String,
    pub metres: f64,
}

impl Unit {
    pub fn metre() -> Unit {
        Unit {
            name: "metre".into(),
            metres: 1.0,
        }
    }
}

/// What PROJ says about a CRS definition.
#[derive(Debug, Clone, PartialEq)]
pub struct Described {
    pub name: String,
    /// The EPSG code of the CRS itself, or of the one PROJ identifies it with (same
    /// definition); `None` for a compound "EPSG:a+b" or a user-defined CRS.
    pub epsg: Option<u32>,
    /// "EPSG:n" where the definition carries that identifier itself (an EPSG code, a WKT's
    /// top-level AUTHORITY/ID), "EPSG:h+v" for a compound CRS whose parts carry theirs; `None`
    /// otherwise (the code, if any, is PROJ's identification).
    pub code: Option<String>,
    /// For the LAS file: WKT1 (GDAL's dialect, the one LAS readers know best) where the CRS
    /// has one, else WKT2:2019.
    pub wkt: String,
    pub horizontal: Horizontal,
    /// Of the horizontal axes for a projected CRS (metre otherwise).
    pub unit: Unit,
    /// Of the height axis where the CRS has one (a compound CRS's vertical part, a 3-D CRS);
    /// `None` for a 2-D CRS, whose heights pass through as WGS 84 ellipsoidal heights in metres.
    pub vertical: Option<Unit>,
}

/// What PROJ says about the library itself: version and data search path.
pub fn version() -> String {
    // SAFETY: proj_info returns static strings owned by the library.
    let info = unsafe { ps::proj_info() };
    let text = |p: *const c_char| cstr(p).unwrap_or_default();
    format!(
        "PROJ {} (data: {})",
        text(info.version),
        text(info.searchpath)
    )
}

fn cstr(p: *const c_char) -> Option<String> {
    if p.is_null() {
        None
    } else {
        // SAFETY: PROJ returns NUL-terminated strings that live at least as long as the call.
        Some(unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned())
    }
}

/// A PROJ context: one thread at a time uses it and its objects. PROJ's error messages are
/// collected instead of printed, so that rigor's own message can carry them once.
struct Context {
    raw: *mut ps::PJ_CONTEXT,
    log: Box<RefCell<Vec<String>>>,
}

unsafe extern "C" fn collect_log(app: *mut c_void, _level: c_int, msg: *const c_char) {
    if app.is_null() {
        return;
    }
    // SAFETY: `app` is the context's boxed log, alive as long as the context.
    let log = unsafe { &*(app as *const RefCell<Vec<String>>) };
    if let (Some(m), Ok(mut l)) = (cstr(msg), log.try_borrow_mut()) {
        l.push(m);
    }
}

impl Context {
    fn new() -> Result<Context, String> {
        // SAFETY: plain constructor; checked for null.
        let raw = unsafe { ps::proj_context_create() };
        if raw.is_null() {
            return Err("PROJ could not create a context".into());
        }
        let log = Box::new(RefCell::new(Vec::new()));
        // SAFETY: the log outlives the context (both dropped together, context first).
        unsafe {
            ps::proj_log_func(
                raw,
                &*log as *const RefCell<Vec<String>> as *mut c_void,
                Some(collect_log),
            );
            ps::proj_log_level(raw, ps::PJ_LOG_LEVEL_PJ_LOG_ERROR);
        }
        Ok(Context { raw, log })
    }

    /// PROJ's messages since the last call, or its error text.
    fn messages(&self) -> String {
        let mut log = std::mem::take(&mut *self.log.borrow_mut());
        log.dedup();
        if log.is_empty() {
            // SAFETY: valid context; the string is owned by PROJ.
            let errno = unsafe { ps::proj_context_errno(self.raw) };
            if errno != 0 {
                return cstr(unsafe { ps::proj_context_errno_string(self.raw, errno) })
                    .unwrap_or_else(|| format!("PROJ error {errno}"));
            }
            return "PROJ gives no reason".into();
        }
        log.join("; ")
    }

    fn wrap(&self, p: *mut ps::PJ) -> Result<Obj, String> {
        if p.is_null() {
            Err(self.messages())
        } else {
            Ok(Obj(p))
        }
    }

    fn create(&self, definition: &str) -> Result<Obj, String> {
        let c = CString::new(definition).map_err(|_| "a NUL byte in the definition".to_string())?;
        // SAFETY: valid context and C string.
        self.wrap(unsafe { ps::proj_create(self.raw, c.as_ptr()) })
    }

    fn clone_obj(&self, o: &Obj) -> Result<Obj, String> {
        // SAFETY: `o` is a live object; the clone belongs to this context.
        self.wrap(unsafe { ps::proj_clone(self.raw, o.0) })
    }
}

impl Drop for Context {
    fn drop(&mut self) {
        // SAFETY: every object of this context is dropped before it (field order, locals).
        unsafe { ps::proj_context_destroy(self.raw) };
    }
}

/// A PROJ object; must be dropped before its context.
struct Obj(*mut ps::PJ);

impl Drop for Obj {
    fn drop(&mut self) {
        // SAFETY: owned, non-null.
        unsafe {
            ps::proj_destroy(self.0);
        }
    }
}

impl Obj {
    fn kind(&self) -> ps::PJ_TYPE {
        // SAFETY: live object.
        unsafe { ps::proj_get_type(self.0) }
    }

    fn name(&self) -> String {
        // SAFETY: live object.
        cstr(unsafe { ps::proj_get_name(self.0) }).unwrap_or_else(|| "unnamed".into())
    }

    fn epsg_id(&self) -> Option<u32> {
        // SAFETY: live object; index 0 is the first identifier, if any.
        let auth = cstr(unsafe { ps::proj_get_id_auth_name(self.0, 0) })?;
        let code = cstr(unsafe { ps::proj_get_id_code(self.0, 0) })?;
        if auth.eq_ignore_ascii_case("EPSG") {
            code.parse().ok()
        } else {
            None
        }
    }
}

/// A CRS's own object with bound CRSs (`+towgs84`, WKT1 TOWGS84) unwrapped to their base.
fn unbound(ctx: &Context, o: Obj) -> Result<Obj, String> {
    if o.kind() == ps::PJ_TYPE_PJ_TYPE_BOUND_CRS {
        // SAFETY: live objects of this context.
        ctx.wrap(unsafe { ps::proj_get_source_crs(ctx.raw, o.0) })
    } else {
        Ok(o)
    }
}

/// The horizontal and (for a compound CRS) vertical components.
fn components(ctx: &Context, crs: &Obj) -> Result<(Obj, Option<Obj>), String> {
    if crs.kind() == ps::PJ_TYPE_PJ_TYPE_COMPOUND_CRS {
        // SAFETY: live compound CRS of this context.
        let h = ctx.wrap(unsafe { ps::proj_crs_get_sub_crs(ctx.raw, crs.0, 0) })?;
        let v = ctx.wrap(unsafe { ps::proj_crs_get_sub_crs(ctx.raw, crs.0, 1) })?;
        Ok((unbound(ctx, h)?, Some(unbound(ctx, v)?)))
    } else {
        Ok((unbound(ctx, ctx.clone_obj(crs)?)?, None))
    }
}

/// Axis count and the unit of axis `i` of a CRS.
fn axis_unit(ctx: &Context, crs: &Obj, i: c_int) -> Result<(c_int, Unit), String> {
    // SAFETY: live CRS; out-pointers valid for the call.
    let cs = ctx.wrap(unsafe { ps::proj_crs_get_coordinate_system(ctx.raw, crs.0) })?;
    let count = unsafe { ps::proj_cs_get_axis_count(ctx.raw, cs.0) };
    let (mut factor, mut name) = (0.0, ptr::null());
    let ok = unsafe {
        ps::proj_cs_get_axis_info(
            ctx.raw,
            cs.0,
            i,
            ptr::null_mut(),
            ptr::null_mut(),
            ptr::null_mut(),
            &mut factor,
            &mut name,
            ptr::null_mut(),
            ptr::null_mut(),
        )
    };
    if ok == 0 {
        return Err(format!("no axis {i}: {}", ctx.messages()));
    }
    Ok((
        count,
        Unit {
            name: cstr(name).unwrap_or_else(|| "unknown unit".into()),
            metres: factor,
        },
    ))
}

fn wkt(ctx: &Context, crs: &Obj) -> Result<String, String> {
    let opt = CString::new("MULTILINE=NO").expect("no NUL");
    let options = [opt.as_ptr(), ptr::null()];
    for kind in [ps::PJ_WKT_TYPE_PJ_WKT1_GDAL, ps::PJ_WKT_TYPE_PJ_WKT2_2019] {
        // SAFETY: live CRS; null-terminated option list.
        if let Some(w) = cstr(unsafe { ps::proj_as_wkt(ctx.raw, crs.0, kind, options.as_ptr()) }) {
            ctx.messages(); // WKT1's refusal, if any, is not an error
            return Ok(w);
        }
    }
    Err(format!("PROJ cannot write it as WKT: {}", ctx.messages()))
}

/// The EPSG code PROJ identifies a CRS with, at 70 % confidence or more (same definition,
/// maybe another name).
fn identify(ctx: &Context, crs: &Obj) -> Option<u32> {
    let auth = CString::new("EPSG").expect("no NUL");
    let mut confidence: *mut c_int = ptr::null_mut();
    // SAFETY: live CRS; the list and the confidence array are freed below.
    let list =
        unsafe { ps::proj_identify(ctx.raw, crs.0, auth.as_ptr(), ptr::null(), &mut confidence) };
    if list.is_null() {
        ctx.messages();
        return None;
    }
    let n = unsafe { ps::proj_list_get_count(list) };
    let mut found = None;
    if n > 0
        && !confidence.is_null()
        && unsafe { *confidence } >= 70
        && let Ok(o) = ctx.wrap(unsafe { ps::proj_list_get(ctx.raw, list, 0) })
    {
        found = o.epsg_id();
    }
    unsafe {
        ps::proj_int_list_destroy(confidence);
        ps::proj_list_destroy(list);
    }
    ctx.messages();
    found
}

/// PROJ's reading of a CRS definition (an EPSG code, "EPSG:a+b", WKT, PROJJSON, a PROJ string).
pub fn describe(definition: &str) -> Result<Described, String> {
    let ctx = Context::new()?;
    let crs = ctx.create(definition)?;
    // SAFETY: live object.
    if unsafe { ps::proj_is_crs(crs.0) } == 0 {
        return Err(format!(
            "PROJ reads it as a {}, not a coordinate reference system",
            crs.name()
        ));
    }
    // A CRS PROJ can compute has a PROJ string (EPSG:32600, a zoned grid system, has none).
    // SAFETY: live object; the string is owned by PROJ.
    if cstr(unsafe {
        ps::proj_as_proj_string(
            ctx.raw,
            crs.0,
            ps::PJ_PROJ_STRING_TYPE_PJ_PROJ_5,
            ptr::null(),
        )
    })
    .is_none()
    {
        return Err(format!(
            "PROJ cannot compute \"{}\": {}",
            crs.name(),
            ctx.messages()
        ));
    }
    let (horizontal, vertical_crs) = components(&ctx, &crs)?;
    let kind = match horizontal.kind() {
        ps::PJ_TYPE_PJ_TYPE_PROJECTED_CRS => Horizontal::Projected,
        ps::PJ_TYPE_PJ_TYPE_GEOGRAPHIC_2D_CRS | ps::PJ_TYPE_PJ_TYPE_GEOGRAPHIC_3D_CRS => {
            Horizontal::Geographic
        }
        ps::PJ_TYPE_PJ_TYPE_GEOCENTRIC_CRS => Horizontal::Geocentric,
        _ => {
            return Err(format!(
                "\"{}\" is not a projected, geographic or geocentric CRS (nor a compound one \
                 built on such a CRS)",
                crs.name()
            ));
        }
    };
    let (axes, first) = axis_unit(&ctx, &horizontal, 0)?;
    let unit = if kind == Horizontal::Projected {
        first
    } else {
        Unit::metre()
    };
    let vertical = match (&vertical_crs, kind) {
        (Some(v), _) => Some(axis_unit(&ctx, v, 0)?.1),
        (None, Horizontal::Projected | Horizontal::Geographic) if axes == 3 => {
            Some(axis_unit(&ctx, &horizontal, 2)?.1)
        }
        _ => None,
    };
    if unit.metres <= 0.0 || vertical.as_ref().is_some_and(|v| v.metres <= 0.0) {
        return Err("its axes have no known unit of length".into());
    }
    let own = crs.epsg_id();
    let code = match (own, &vertical_crs) {
        (Some(c), _) => Some(format!("EPSG:{c}")),
        (None, Some(v)) => horizontal
            .epsg_id()
            .zip(v.epsg_id())
            .map(|(h, v)| format!("EPSG:{h}+{v}")),
        (None, None) => None,
    };
    let epsg = own.or_else(|| identify(&ctx, &crs));
    Ok(Described {
        name: crs.name(),
        epsg,
        code,
        wkt: wkt(&ctx, &crs)?,
        horizontal: kind,
        unit,
        vertical,
    })
}

/// A CRS as a PROJ.4 string ("+proj=longlat +datum=WGS84 +no_defs +type=crs").
pub fn proj_string(definition: &str) -> Result<String, String> {
    let ctx = Context::new()?;
    let crs = ctx.create(definition)?;
    // SAFETY: live object; PROJ owns the string until the next call on the context.
    cstr(unsafe {
        ps::proj_as_proj_string(
            ctx.raw,
            crs.0,
            ps::PJ_PROJ_STRING_TYPE_PJ_PROJ_4,
            ptr::null(),
        )
    })
    .ok_or_else(|| ctx.messages())
}

/// The grids an operation uses, with whether each is installed.
fn grids(ctx: &Context, op: &Obj) -> Vec<(String, bool)> {
    // SAFETY: live operation; out-pointers valid for each call.
    let n = unsafe { ps::proj_coordoperation_get_grid_used_count(ctx.raw, op.0) };
    (0..n)
        .filter_map(|i| {
            let mut name = ptr::null();
            let mut available = 0;
            let ok = unsafe {
                ps::proj_coordoperation_get_grid_used(
                    ctx.raw,
                    op.0,
                    i,
                    &mut name,
                    ptr::null_mut(),
                    ptr::null_mut(),
                    ptr::null_mut(),
                    ptr::null_mut(),
                    ptr::null_mut(),
                    &mut available,
                )
            };
            (ok != 0).then(|| (cstr(name).unwrap_or_default(), available != 0))
        })
        .collect()
}

/// The operations PROJ proposes from `src` to `dst`, best first.
fn operations(ctx: &Context, src: &Obj, dst: &Obj) -> Result<Vec<Obj>, String> {
    // SAFETY: live objects of this context; the factory context and the list are freed here.
    unsafe {
        let factory = ps::proj_create_operation_factory_context(ctx.raw, ptr::null());
        if factory.is_null() {
            return Err(ctx.messages());
        }
        ps::proj_operation_factory_context_set_grid_availability_use(
            ctx.raw,
            factory,
            ps::PROJ_GRID_AVAILABILITY_USE_PROJ_GRID_AVAILABILITY_USED_FOR_SORTING,
        );
        ps::proj_operation_factory_context_set_spatial_criterion(
            ctx.raw,
            factory,
            ps::PROJ_SPATIAL_CRITERION_PROJ_SPATIAL_CRITERION_PARTIAL_INTERSECTION,
        );
        let list = ps::proj_create_operations(ctx.raw, src.0, dst.0, factory);
        ps::proj_operation_factory_context_destroy(factory);
        if list.is_null() {
            return Err(ctx.messages());
        }
        let n = ps::proj_list_get_count(list);
        let ops = (0..n)
            .filter_map(|i| ctx.wrap(ps::proj_list_get(ctx.raw, list, i)).ok())
            .collect();
        ps::proj_list_destroy(list);
        Ok(ops)
    }
}

/// The derivatives' setup for a projected CRS: the operation from geographic longitude,
/// latitude in radians on the CRS's own datum to easting, northing in metres, on which
/// `proj_factors` differentiates the projection alone.
fn factors_operation(ctx: &Context, projected: &Obj) -> Result<(Obj, f64, f64, f64), String> {
    let metre = CString::new("metre").expect("no NUL");
    let radian = CString::new("Radian").expect("no NUL");
    let name = CString::new("rigor").expect("no NUL");
    // SAFETY: live objects of this context; every created object is wrapped (and freed).
    unsafe {
        let geodetic = ctx.wrap(ps::proj_get_source_crs(ctx.raw, projected.0))?;
        let datum = ctx
            .wrap(ps::proj_crs_get_datum(ctx.raw, geodetic.0))
            .or_else(|_| ctx.wrap(ps::proj_crs_get_datum_ensemble(ctx.raw, geodetic.0)))?;
        let ellipsoidal = ctx.wrap(proj_create_ellipsoidal_2D_cs(
            ctx.raw,
            LON_LAT,
            radian.as_ptr(),
            1.0,
        ))?;
        let geographic = ctx.wrap(proj_create_geographic_crs_from_datum(
            ctx.raw,
            name.as_ptr(),
            datum.0,
            ellipsoidal.0,
        ))?;
        let conversion = ctx.wrap(ps::proj_crs_get_coordoperation(ctx.raw, projected.0))?;
        let cartesian = ctx.wrap(proj_create_cartesian_2D_cs(
            ctx.raw,
            EASTING_NORTHING,
            metre.as_ptr(),
            1.0,
        ))?;
        let normalized = ctx.wrap(proj_create_projected_crs(
            ctx.raw,
            name.as_ptr(),
            geodetic.0,
            conversion.0,
            cartesian.0,
        ))?;
        let op = operations(ctx, &geographic, &normalized)?
            .into_iter()
            .next()
            .ok_or_else(|| {
                "PROJ finds no conversion for the projection's derivatives".to_string()
            })?;
        let ellipsoid = ctx.wrap(ps::proj_get_ellipsoid(ctx.raw, geodetic.0))?;
        let (mut a, mut b, mut computed, mut inv_f) = (0.0, 0.0, 0, 0.0);
        if ps::proj_ellipsoid_get_parameters(
            ctx.raw,
            ellipsoid.0,
            &mut a,
            &mut b,
            &mut computed,
            &mut inv_f,
        ) == 0
        {
            return Err(ctx.messages());
        }
        let pm = ctx.wrap(ps::proj_get_prime_meridian(ctx.raw, geodetic.0))?;
        let (mut pm_lon, mut pm_unit) = (0.0, 0.0);
        ps::proj_prime_meridian_get_parameters(
            ctx.raw,
            pm.0,
            &mut pm_lon,
            &mut pm_unit,
            ptr::null_mut(),
        );
        let e2 = 1.0 - (b / a) * (b / a);
        Ok((op, a, e2, pm_lon * pm_unit))
    }
}

/// One thread's handles: an operation (and the derivatives' one) in its own context.
struct Handles {
    op: Obj,
    factors: Option<Obj>,
    /// The objects' context, declared last so that it is dropped after them.
    ctx: Context,
}

// SAFETY: a context and its objects may move between threads; the pool hands each set of
// handles to one thread at a time.
unsafe impl Send for Handles {}

impl Handles {
    fn clone_into_new_context(&self) -> Result<Handles, String> {
        let ctx = Context::new()?;
        Ok(Handles {
            op: ctx.clone_obj(&self.op)?,
            factors: match &self.factors {
                Some(f) => Some(ctx.clone_obj(f)?),
                None => None,
            },
            ctx,
        })
    }
}

/// The ellipsoid and prime meridian of a projected CRS's own datum, and how to scale
/// `proj_factors`'s derivatives to metres per radian.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProjectionSetup {
    /// Semi-major axis (m) and first eccentricity squared.
    pub a: f64,
    pub e2: f64,
    /// Prime meridian's longitude (rad east of Greenwich).
    pub prime_meridian: f64,
    /// `proj_factors` differentiates a single-step projection on the unit ellipsoid (multiply
    /// by a) and a pipeline in its output unit (metres, multiply by 1).
    pub derivative_scale: f64,
}

/// The chosen operation from WGS 84 geographic 3D to a CRS, for any number of threads.
pub struct Transform {
    /// PROJ's name of the operation, e.g. "Inverse of RGF93 v1 to WGS 84 (1) + Lambert-93".
    pub operation: String,
    /// Its accuracy (m), when EPSG gives one.
    pub accuracy_m: Option<f64>,
    /// Grids that more accurate operations (by EPSG's accuracy) need and that are not
    /// installed: with them, PROJ would likely choose another operation.
    pub missing_grids: Vec<String>,
    /// Present for a projected (or compound projected) CRS.
    pub projection: Option<ProjectionSetup>,
    /// The centre of the CRS's area of use (longitude, latitude in degrees), when it has one.
    pub area_centre: Option<(f64, f64)>,
    master: Mutex<Handles>,
    pool: Mutex<Vec<Handles>>,
}

impl std::fmt::Debug for Transform {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Transform")
            .field("operation", &self.operation)
            .field("accuracy_m", &self.accuracy_m)
            .field("projection", &self.projection)
            .finish()
    }
}

impl Transform {
    /// The operation from WGS 84 geographic 3D (longitude, latitude in degrees, ellipsoidal
    /// height in metres) to `definition`'s CRS, with easting/longitude first whatever the
    /// CRS's axis order (`proj_normalize_for_visualization`).
    pub fn new(definition: &str) -> Result<Transform, String> {
        let ctx = Context::new()?;
        let dst = ctx.create(definition)?;
        let src = ctx.create("EPSG:4979")?;
        let ops = operations(&ctx, &src, &dst)?;
        let Some(best) = ops.first() else {
            return Err(format!(
                "PROJ knows no transformation from WGS 84 to it: {}",
                ctx.messages()
            ));
        };
        let mut missing: Vec<String> = Vec::new();
        for op in &ops {
            for (g, available) in grids(&ctx, op) {
                if !available && !missing.contains(&g) {
                    missing.push(g);
                }
            }
        }
        // SAFETY: live operation of this context.
        let instantiable = unsafe { ps::proj_coordoperation_is_instantiable(ctx.raw, best.0) };
        let ballpark =
            unsafe { ps::proj_coordoperation_has_ballpark_transformation(ctx.raw, best.0) };
        let name = best.name();
        if instantiable == 0 || ballpark != 0 {
            let why = if missing.is_empty() {
                "PROJ has only a ballpark transformation from WGS 84 to it (datums or heights \
                 assumed equal, errors of metres), which rigor refuses"
                    .to_string()
            } else {
                format!(
                    "the transformation from WGS 84 needs the grid{} {}, not installed in PROJ's \
                     search path ({}); install {} (projsync --file NAME, or your \
                     distribution's PROJ data package) — rigor refuses PROJ's ballpark \
                     fallback",
                    if missing.len() == 1 { "" } else { "s" },
                    missing.join(", "),
                    version(),
                    if missing.len() == 1 { "it" } else { "them" },
                )
            };
            return Err(format!("{why} (best operation: \"{name}\")"));
        }
        // SAFETY: live operation.
        let accuracy = unsafe { ps::proj_coordoperation_get_accuracy(ctx.raw, best.0) };
        let op = ctx.wrap(unsafe { ps::proj_normalize_for_visualization(ctx.raw, best.0) })?;
        let (horizontal, _) = components(&ctx, &dst)?;
        let (factors, projection) = if horizontal.kind() == ps::PJ_TYPE_PJ_TYPE_PROJECTED_CRS {
            let (f, a, e2, prime_meridian) = factors_operation(&ctx, &horizontal)?;
            // SAFETY: live operation; PROJ owns the string.
            let text = cstr(unsafe {
                ps::proj_as_proj_string(
                    ctx.raw,
                    f.0,
                    ps::PJ_PROJ_STRING_TYPE_PJ_PROJ_5,
                    ptr::null(),
                )
            })
            .unwrap_or_default();
            let derivative_scale = if text.contains("+proj=pipeline") {
                1.0
            } else {
                a
            };
            (
                Some(f),
                Some(ProjectionSetup {
                    a,
                    e2,
                    prime_meridian,
                    derivative_scale,
                }),
            )
        } else {
            (None, None)
        };
        let (mut w, mut south, mut e, mut north) = (0.0, 0.0, 0.0, 0.0);
        // SAFETY: live CRS; out-pointers valid for the call.
        let has_area = unsafe {
            ps::proj_get_area_of_use(
                ctx.raw,
                dst.0,
                &mut w,
                &mut south,
                &mut e,
                &mut north,
                ptr::null_mut(),
            )
        } != 0
            && w > -1000.0;
        ctx.messages();
        let area_centre = has_area.then(|| {
            // An area across the antimeridian has west > east.
            let lon = if w <= e {
                0.5 * (w + e)
            } else {
                0.5 * (w + e + 360.0)
            };
            (
                if lon > 180.0 { lon - 360.0 } else { lon },
                0.5 * (south + north),
            )
        });
        let mut better_missing: Vec<String> = Vec::new();
        for op in &ops[1..] {
            // SAFETY: live operation of this context.
            let a = unsafe { ps::proj_coordoperation_get_accuracy(ctx.raw, op.0) };
            if a >= 0.0 && (accuracy < 0.0 || a < accuracy) {
                for (g, available) in grids(&ctx, op) {
                    if !available && !better_missing.contains(&g) {
                        better_missing.push(g);
                    }
                }
            }
        }
        drop(ops);
        drop(horizontal);
        drop(dst);
        drop(src);
        Ok(Transform {
            operation: name,
            accuracy_m: (accuracy >= 0.0).then_some(accuracy),
            missing_grids: better_missing,
            projection,
            area_centre,
            master: Mutex::new(Handles { op, factors, ctx }),
            pool: Mutex::new(Vec::new()),
        })
    }

    /// Runs `f` with a thread's own handles (cloned when all are busy).
    fn with<R>(&self, f: impl FnOnce(&Handles) -> R) -> Result<R, String> {
        let taken = self.pool.lock().map_err(|_| "PROJ pool poisoned")?.pop();
        let h = match taken {
            Some(h) => h,
            None => self
                .master
                .lock()
                .map_err(|_| "PROJ master poisoned")?
                .clone_into_new_context()?,
        };
        let r = f(&h);
        if let Ok(mut pool) = self.pool.lock() {
            pool.push(h);
        }
        Ok(r)
    }

    /// WGS 84 (longitude °, latitude °, ellipsoidal height m) to the CRS's coordinates, and
    /// with `derivatives` the projection's partial derivatives at (longitude, latitude) in
    /// radians: ∂x/∂λ, ∂x/∂φ, ∂y/∂λ, ∂y/∂φ in metres per radian on the CRS's own ellipsoid
    /// (`None` for a CRS that is not projected).
    pub fn forward(
        &self,
        lon_lat_h: [f64; 3],
        derivatives: Option<(f64, f64)>,
    ) -> Result<([f64; 3], Option<[f64; 4]>), String> {
        self.with(|h| {
            let xyz = trans(h, ps::PJ_DIRECTION_PJ_FWD, lon_lat_h)?;
            let d = match (derivatives, &h.factors, &self.projection) {
                (Some((lon, lat)), Some(f), Some(p)) => {
                    let lp = ps::PJ_COORD {
                        v: [lon - p.prime_meridian, lat, 0.0, 0.0],
                    };
                    // SAFETY: live operation owned by this thread for the call.
                    unsafe { ps::proj_errno_reset(f.0) };
                    let r = unsafe { ps::proj_factors(f.0, lp) };
                    if unsafe { ps::proj_errno(f.0) } != 0 {
                        h.ctx.log.take();
                        return Err(format!(
                            "PROJ has no derivatives at longitude {:.6}°, latitude {:.6}°",
                            lon.to_degrees(),
                            lat.to_degrees()
                        ));
                    }
                    let s = p.derivative_scale;
                    Some([r.dx_dlam * s, r.dx_dphi * s, r.dy_dlam * s, r.dy_dphi * s])
                }
                _ => None,
            };
            Ok((xyz, d))
        })?
    }

    /// The CRS's coordinates back to WGS 84 (longitude °, latitude °, ellipsoidal height m).
    pub fn inverse(&self, xyz: [f64; 3]) -> Result<[f64; 3], String> {
        self.with(|h| trans(h, ps::PJ_DIRECTION_PJ_INV, xyz))?
    }
}

/// One point through a thread's operation. A failure drains the context's log (so that it does
/// not grow with failing points) into the message.
fn trans(h: &Handles, direction: ps::PJ_DIRECTION, v: [f64; 3]) -> Result<[f64; 3], String> {
    let op = &h.op;
    // t = HUGE_VAL: no epoch (time-dependent operations use their reference epoch).
    let c = ps::PJ_COORD {
        v: [v[0], v[1], v[2], f64::INFINITY],
    };
    // SAFETY: live operation owned by this thread for the call; PJ_COORD is plain data.
    let out = unsafe {
        ps::proj_errno_reset(op.0);
        ps::proj_trans(op.0, direction, c).v
    };
    let errno = unsafe { ps::proj_errno(op.0) };
    if errno != 0 || !out[..3].iter().all(|x| x.is_finite()) {
        let log = h.ctx.log.take();
        let why = match log.last() {
            Some(m) => m.clone(),
            None => cstr(unsafe { ps::proj_errno_string(errno) })
                .unwrap_or_else(|| "outside the operation's domain".into()),
        };
        return Err(format!(
            "PROJ cannot transform ({}, {}, {}): {why}",
            v[0], v[1], v[2]
        ));
    }
    Ok([out[0], out[1], out[2]])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn describes_national_grids_and_compounds() {
        let d = describe("EPSG:2154").unwrap();
        assert_eq!(d.epsg, Some(2154));
        assert_eq!(d.horizontal, Horizontal::Projected);
        assert_eq!(d.unit.metres, 1.0);
        assert!(d.vertical.is_none());
        assert!(
            d.wkt.starts_with("PROJCS[\"RGF93 v1 / Lambert-93\""),
            "{}",
            d.wkt
        );
        let d = describe("EPSG:2263").unwrap();
        assert!(
            (d.unit.metres - 1200.0 / 3937.0).abs() < 1e-15,
            "{:?}",
            d.unit
        );
        let d = describe("EPSG:32632+5773").unwrap();
        assert_eq!(d.epsg, None);
        assert_eq!(d.vertical, Some(Unit::metre()));
        assert!(d.wkt.starts_with("COMPD_CS["), "{}", d.wkt);
        let d = describe("EPSG:4979").unwrap();
        assert_eq!(d.horizontal, Horizontal::Geographic);
        assert!(d.wkt.starts_with("GEOGCRS["), "{}", d.wkt);
        let d = describe("+proj=utm +zone=11 +datum=WGS84 +units=m +no_defs +type=crs").unwrap();
        assert_eq!(d.epsg, Some(32611));
    }

    #[test]
    fn errors_carry_proj_s_message() {
        let e = describe("EPSG:99999").unwrap_err();
        assert!(e.contains("not found"), "{e}");
        let e = describe("EPSG:5773").unwrap_err(); // a vertical CRS alone
        assert!(e.contains("not a projected"), "{e}");
    }

    #[test]
    fn missing_grids_are_named_and_ballpark_refused() {
        // NGF-IGN69 heights need IGN's RAF grid, which proj-data does not ship.
        let e = Transform::new("EPSG:5698").unwrap_err();
        assert!(e.contains("grid") && e.contains("fr_ign"), "{e}");
        // New York's 2 m HARN grids are missing: the 4 m null transformation, with a note.
        let t = Transform::new("EPSG:2263").unwrap();
        assert!(
            t.operation.contains("NAD83 to WGS 84 (1)"),
            "{}",
            t.operation
        );
        assert_eq!(t.accuracy_m, Some(4.0));
        assert!(
            t.missing_grids.iter().any(|g| g == "us_noaa_nyhpgn.tif"),
            "{:?}",
            t.missing_grids
        );
        assert!(
            Transform::new("EPSG:2154")
                .unwrap()
                .missing_grids
                .is_empty()
        );
        // EGM96 ships with proj-data: the geoid applies.
        let t = Transform::new("EPSG:32632+5773").unwrap();
        assert!(t.operation.contains("EGM96"), "{}", t.operation);
        let (xyz, _) = t.forward([9.0, 45.0, 100.0], None).unwrap();
        assert!((xyz[2] - 100.0).abs() > 10.0, "geoid applied: {xyz:?}");
    }
}
