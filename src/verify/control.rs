//! Heights at control points (ADJUSTMENT.md §7): ΔH = H_LP − H_CP, with H_LP interpolated
//! linearly in a TIN (Delaunay triangulation, `spade`) of one strip's last and single returns
//! within [`ControlConfig::radius_m`] of the control point.
//!
//! Only local TINs are built (a few hundred points each), so memory stays bounded for any strip
//! size. A control point gets no ΔH from a strip when no triangle of that strip's points
//! contains it, when that triangle has an edge longer than [`ControlConfig::max_edge_m`] (a
//! data gap), or when its corners differ in height by more than
//! [`ControlConfig::max_height_spread_m`] (vegetation, an edge: not the smooth surface a
//! control point is measured on). A control point that no strip covers is named in a warning
//! and counted as unused.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use spade::{DelaunayTriangulation, HasPosition, Point2, PositionInTriangulation, Triangulation};

use super::Stats;
use crate::io::csv::{CsvLines, parse_f64, split_fields};
use crate::io::las::LasPoint;
use crate::{Error, Result};

/// The columns of a control points file (FORMATS.md "Control").
pub const COLUMNS: [&str; 5] = ["id", "x", "y", "z", "sigma_z"];

/// One surveyed control point, output CRS.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlPoint {
    pub id: String,
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub sigma_z: f64,
}

/// Reads a control points CSV (`id,x,y,z,sigma_z`, any column order).
pub fn read_control_points(path: &Path) -> Result<Vec<ControlPoint>> {
    let (mut lines, cols) = CsvLines::with_header(path, &COLUMNS, &[])?;
    let ix: Vec<usize> = cols.index.iter().map(|i| i.expect("required")).collect();
    let mut out: Vec<ControlPoint> = Vec::new();
    let mut lines_of: HashMap<String, u64> = HashMap::new();
    while let Some((n, line)) = lines.next_line()? {
        let f = split_fields(path, n, line, cols.width)?;
        let id = f[ix[0]].to_string();
        if id.is_empty() {
            return Err(Error::record(path, n, "id", "is empty: name the point"));
        }
        if let Some(first) = lines_of.insert(id.clone(), n) {
            return Err(Error::record(
                path,
                n,
                "id",
                format!("\"{id}\" is used on line {first} already: ids must be unique"),
            ));
        }
        let v: Vec<f64> = (1..5)
            .map(|k| parse_f64(path, n, COLUMNS[k], f[ix[k]]))
            .collect::<Result<_>>()?;
        if v[3] <= 0.0 {
            return Err(Error::record(
                path,
                n,
                "sigma_z",
                format!("{}: must be > 0 (m)", v[3]),
            ));
        }
        out.push(ControlPoint {
            id,
            x: v[0],
            y: v[1],
            z: v[2],
            sigma_z: v[3],
        });
    }
    if out.is_empty() {
        return Err(Error::file(path, "holds no control points"));
    }
    Ok(out)
}

/// How ΔH is interpolated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlConfig {
    /// Laser points within this horizontal distance of a control point form its TIN (m).
    pub radius_m: f64,
    /// The triangle holding the control point has no edge longer than this (m).
    pub max_edge_m: f64,
    /// ... and no two corners further apart in height than this (m).
    pub max_height_spread_m: f64,
}

impl Default for ControlConfig {
    fn default() -> Self {
        ControlConfig {
            radius_m: 3.0,
            max_edge_m: 3.0,
            max_height_spread_m: 0.3,
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Vertex {
    position: Point2<f64>,
    z: f64,
}

impl HasPosition for Vertex {
    type Scalar = f64;
    fn position(&self) -> Point2<f64> {
        self.position
    }
}

/// Why a strip gives a control point no ΔH.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Miss {
    /// Fewer than 3 last returns within the radius.
    NoPoints,
    /// Outside the local TIN, or in a triangle with a long edge.
    Gap,
    /// The triangle's corners are not on one smooth surface.
    Rough,
}

/// H_LP at (`x`, `y`) from points (x, y, z) around it: barycentric in the containing triangle.
pub fn tin_height(points: &[[f64; 3]], x: f64, y: f64, cfg: &ControlConfig) -> Result<f64, Miss> {
    if points.len() < 3 {
        return Err(Miss::NoPoints);
    }
    let mut tin: DelaunayTriangulation<Vertex> = DelaunayTriangulation::new();
    for p in points {
        // Coordinates relative to the control point, for conditioning; duplicates merge.
        let v = Vertex {
            position: Point2::new(p[0] - x, p[1] - y),
            z: p[2],
        };
        if tin.insert(v).is_err() {
            return Err(Miss::Gap);
        }
    }
    let q = Point2::new(0.0, 0.0);
    let corners: Vec<Vertex> = match tin.locate(q) {
        PositionInTriangulation::OnFace(f) => {
            tin.face(f).vertices().iter().map(|v| *v.data()).collect()
        }
        PositionInTriangulation::OnEdge(e) => {
            let e = tin.directed_edge(e);
            let face = e.face().as_inner().or_else(|| e.rev().face().as_inner());
            match face {
                Some(f) => f.vertices().iter().map(|v| *v.data()).collect(),
                None => return Err(Miss::Gap),
            }
        }
        PositionInTriangulation::OnVertex(v) => return Ok(tin.vertex(v).data().z),
        _ => return Err(Miss::Gap),
    };
    let [a, b, c] = [corners[0], corners[1], corners[2]];
    let dist = |p: &Vertex, q: &Vertex| {
        ((p.position.x - q.position.x).powi(2) + (p.position.y - q.position.y).powi(2)).sqrt()
    };
    if dist(&a, &b).max(dist(&b, &c)).max(dist(&c, &a)) > cfg.max_edge_m {
        return Err(Miss::Gap);
    }
    let (zmin, zmax) = (a.z.min(b.z).min(c.z), a.z.max(b.z).max(c.z));
    if zmax - zmin > cfg.max_height_spread_m {
        return Err(Miss::Rough);
    }
    // Barycentric weights of q = (0, 0).
    let (ax, ay, bx, by, cx, cy) = (
        a.position.x,
        a.position.y,
        b.position.x,
        b.position.y,
        c.position.x,
        c.position.y,
    );
    let det = (by - cy) * (ax - cx) + (cx - bx) * (ay - cy);
    if det.abs() < 1e-12 {
        return Err(Miss::Gap);
    }
    let wa = ((by - cy) * (-cx) + (cx - bx) * (-cy)) / det;
    let wb = ((cy - ay) * (-cx) + (ax - cx) * (-cy)) / det;
    let wc = 1.0 - wa - wb;
    Ok(wa * a.z + wb * b.z + wc * c.z)
}

/// The last and single returns of a strip within the radius of each control point, collected
/// point by point while the strip streams past: memory is the points near control points only.
pub struct NearbyLastReturns<'c> {
    control: &'c [ControlPoint],
    cell: f64,
    r2: f64,
    grid: HashMap<(i64, i64), Vec<usize>>,
    /// Per control point, the returns within the radius.
    pub points: Vec<Vec<[f64; 3]>>,
}

impl<'c> NearbyLastReturns<'c> {
    pub fn new(control: &'c [ControlPoint], radius: f64) -> Self {
        let cell = radius.max(0.1);
        let mut grid: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
        for (k, c) in control.iter().enumerate() {
            grid.entry(((c.x / cell).floor() as i64, (c.y / cell).floor() as i64))
                .or_default()
                .push(k);
        }
        NearbyLastReturns {
            control,
            cell,
            r2: radius * radius,
            grid,
            points: vec![Vec::new(); control.len()],
        }
    }

    /// Keeps `p` for every control point it is near (last and single returns only).
    pub fn add(&mut self, p: &LasPoint) {
        if p.return_number < p.number_of_returns {
            return;
        }
        let (i, j) = (
            (p.x / self.cell).floor() as i64,
            (p.y / self.cell).floor() as i64,
        );
        for di in -1..=1 {
            for dj in -1..=1 {
                if let Some(ks) = self.grid.get(&(i + di, j + dj)) {
                    for &k in ks {
                        let c = &self.control[k];
                        if (p.x - c.x).powi(2) + (p.y - c.y).powi(2) <= self.r2 {
                            self.points[k].push([p.x, p.y, p.z]);
                        }
                    }
                }
            }
        }
    }
}

/// ΔH of every control point in every strip of one set.
#[derive(Debug, Clone, Default)]
pub struct ControlStats {
    pub file: PathBuf,
    pub config: Option<ControlConfig>,
    pub points: Vec<ControlPoint>,
    /// `dh[strip][k]`: ΔH of control point k in that strip, or why there is none.
    pub dh: BTreeMap<String, Vec<Result<f64, Miss>>>,
}

impl ControlStats {
    /// Statistics of one strip's ΔH.
    pub fn strip(&self, name: &str) -> Stats {
        let mut s = Stats::default();
        for v in self.dh.get(name).into_iter().flatten().flatten() {
            s.push(*v);
        }
        s
    }

    /// Statistics of all (control point, strip) pairs.
    pub fn block(&self) -> Stats {
        let mut s = Stats::default();
        for v in self.dh.values().flatten().flatten() {
            s.push(*v);
        }
        s
    }

    /// Every ΔH (m), for the histogram.
    pub fn all(&self) -> Vec<f64> {
        self.dh.values().flatten().flatten().copied().collect()
    }

    /// Control points that no strip gives a ΔH.
    pub fn unused(&self) -> Vec<&ControlPoint> {
        self.points
            .iter()
            .enumerate()
            .filter(|(k, _)| self.dh.values().all(|v| v[*k].is_err()))
            .map(|(_, c)| c)
            .collect()
    }

    /// Warnings naming the unused control points and why.
    pub fn warnings(&self, label: &str) -> Vec<String> {
        let cfg = self.config.unwrap_or_default();
        self.points
            .iter()
            .enumerate()
            .filter(|(k, _)| self.dh.values().all(|v| v[*k].is_err()))
            .map(|(k, c)| {
                let why: Vec<Miss> = self.dh.values().map(|v| v[k].unwrap_err()).collect();
                let reason = if why.iter().all(|m| *m == Miss::NoPoints) {
                    format!(
                        "no last returns within {} m in any strip (outside the data?)",
                        cfg.radius_m
                    )
                } else if why.contains(&Miss::Rough) {
                    format!(
                        "the surface around it is not smooth (heights differ by > {} m in its triangle: vegetation, an edge?)",
                        cfg.max_height_spread_m
                    )
                } else {
                    format!(
                        "no triangle of laser points around it (edges ≤ {} m): at the edge of the data or in a gap",
                        cfg.max_edge_m
                    )
                };
                format!(
                    "{label}: control point {} ({:.2}, {:.2}) of {} not used: {reason}",
                    c.id,
                    c.x,
                    c.y,
                    self.file.display()
                )
            })
            .collect()
    }

    pub fn to_json(&self) -> serde_json::Value {
        use serde_json::json;
        let strips: serde_json::Map<String, serde_json::Value> = self
            .dh
            .keys()
            .map(|k| (k.clone(), self.strip(k).to_json()))
            .collect();
        let points: Vec<serde_json::Value> = self
            .points
            .iter()
            .enumerate()
            .map(|(k, c)| {
                let per: serde_json::Map<String, serde_json::Value> = self
                    .dh
                    .iter()
                    .map(|(s, v)| {
                        (
                            s.clone(),
                            match v[k] {
                                Ok(d) => json!(d),
                                Err(_) => serde_json::Value::Null,
                            },
                        )
                    })
                    .collect();
                json!({"id": c.id, "x": c.x, "y": c.y, "z": c.z, "sigma_z": c.sigma_z, "dh_m": per})
            })
            .collect();
        let cfg = self.config.unwrap_or_default();
        json!({
            "file": self.file.display().to_string(),
            "radius_m": cfg.radius_m,
            "max_edge_m": cfg.max_edge_m,
            "max_height_spread_m": cfg.max_height_spread_m,
            "block": self.block().to_json(),
            "strips": strips,
            "points": points,
            "unused": self.unused().iter().map(|c| c.id.clone()).collect::<Vec<_>>(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_control_files_name_line_and_field() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("cp.csv");
        let h = "id,x,y,z,sigma_z\n";
        for (body, want) in [
            ("C1,1,2,3,0.01\nC1,4,5,6,0.01\n", "line 3, field 'id'"),
            ("C1,1,2,nan,0.01\n", "line 2, field 'z'"),
            ("C1,1,2,3,0\n", "line 2, field 'sigma_z'"),
            ("", "no control points"),
        ] {
            std::fs::write(&p, format!("{h}{body}")).unwrap();
            let e = read_control_points(&p).unwrap_err();
            assert!(e.is_bad_input() && e.to_string().contains(want), "{e}");
        }
        std::fs::write(&p, "sigma_z,z,y,x,id\n0.01,3,2,1,C1\n").unwrap();
        let c = read_control_points(&p).unwrap();
        assert_eq!((c[0].x, c[0].y, c[0].z), (1.0, 2.0, 3.0));
    }

    #[test]
    fn tin_reproduces_a_plane_and_refuses_outside() {
        // Points on z = 10 + 0.1x − 0.2y on a jittered grid: the TIN is exact for a plane.
        let pts: Vec<[f64; 3]> = (0..49)
            .map(|i| {
                let (x, y) = (
                    (i % 7) as f64 - 3.0,
                    (i / 7) as f64 - 3.0 + 0.1 * (i % 3) as f64,
                );
                [x, y, 10.0 + 0.1 * x - 0.2 * y]
            })
            .collect();
        let cfg = ControlConfig::default();
        let h = tin_height(&pts, 0.3, -0.45, &cfg).unwrap();
        assert!((h - (10.0 + 0.03 + 0.09)).abs() < 1e-9, "{h}");
        assert_eq!(tin_height(&pts, 5.0, 0.0, &cfg), Err(Miss::Gap));
        assert_eq!(tin_height(&pts[..2], 0.0, 0.0, &cfg), Err(Miss::NoPoints));
        let mut rough = pts.clone();
        for p in rough.iter_mut() {
            p[2] += if (p[0] + p[1]) as i64 % 2 == 0 {
                1.0
            } else {
                0.0
            };
        }
        assert_eq!(tin_height(&rough, 0.3, -0.45, &cfg), Err(Miss::Rough));
    }
}
