//! Residuals at the tie planes (ADJUSTMENT.md §7): every tie plane of `planes.json` is fitted
//! jointly (principal components) to all its members' sample points taken from one set of
//! strips (before or after the adjustment); each point's residual is its signed offset ds from
//! that plane along the unit normal, and (dx, dy, dz) = ds·n its components in the CRS axes.
//!
//! The points come from the LAS files by the members' `indices` (0-based into that strip's
//! LAS), so the same planes.json serves the strips before and after the adjustment (the
//! adjustment keeps the point order).

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use serde::Deserialize;
use serde_json::{Value, json};

use super::Stats;
use crate::io::las::LasPoint;
use crate::{Error, Result};

/// The part of planes.json this module reads.
#[derive(Debug, Clone, Deserialize)]
pub struct PlanesFile {
    pub tie_planes: Vec<TiePlaneRef>,
    #[serde(default)]
    pub warnings: Vec<String>,
}

/// One tie plane: which points of which strips.
#[derive(Debug, Clone, Deserialize)]
pub struct TiePlaneRef {
    pub id: u64,
    #[serde(default)]
    pub slope_deg: f64,
    pub members: Vec<MemberRef>,
}

/// One strip's sample of a tie plane.
#[derive(Debug, Clone, Deserialize)]
pub struct MemberRef {
    pub strip: String,
    pub indices: Vec<u64>,
}

/// Reads planes.json.
pub fn read_planes(path: &Path) -> Result<PlanesFile> {
    let text = crate::io::input::read_text(path, crate::io::input::JSON_CAP)?;
    serde_json::from_str(&text).map_err(|e| {
        Error::file(
            path,
            format!("not a planes.json of `rigor planes` ({e}): rerun `rigor planes`"),
        )
    })
}

/// The points of every member, gathered strip by strip: `points[plane][member]`.
#[derive(Debug, Clone, Default)]
pub struct Gathered {
    pub points: Vec<Vec<Vec<[f64; 3]>>>,
}

impl Gathered {
    /// Room for every plane and member of `planes`.
    pub fn new(planes: &PlanesFile) -> Gathered {
        Gathered {
            points: planes
                .tie_planes
                .iter()
                .map(|t| vec![Vec::new(); t.members.len()])
                .collect(),
        }
    }

    /// What strip `name` must supply, to be fed its points in file order.
    pub fn wanted(&self, planes: &PlanesFile, name: &str) -> Wanted {
        let mut need = Vec::new();
        for (t, plane) in planes.tie_planes.iter().enumerate() {
            for (m, member) in plane.members.iter().enumerate() {
                if member.strip == name {
                    for (k, &i) in member.indices.iter().enumerate() {
                        need.push((i, t, m, k));
                    }
                }
            }
        }
        need.sort_unstable();
        Wanted {
            need,
            next: 0,
            got: Vec::new(),
        }
    }
}

/// A strip's member points, collected while its LAS streams past ([`Gathered::wanted`]).
pub struct Wanted {
    /// (point index, plane, member, position in the member), by point index.
    need: Vec<(u64, usize, usize, usize)>,
    next: usize,
    got: Vec<[f64; 3]>,
}

impl Wanted {
    /// Point `index` (0-based, file order) of the strip.
    pub fn add(&mut self, index: u64, p: &LasPoint) {
        while self.next < self.need.len() && self.need[self.next].0 == index {
            self.got.push([p.x, p.y, p.z]);
            self.next += 1;
        }
    }

    /// Puts the points in their members; an index beyond the strip's `count` points is bad
    /// input.
    pub fn finish(
        self,
        into: &mut Gathered,
        planes: &PlanesFile,
        planes_path: &Path,
        name: &str,
        las: &Path,
        count: u64,
    ) -> Result<()> {
        if let Some(&(i, t, ..)) = self.need.get(self.next) {
            return Err(Error::file(
                planes_path,
                format!(
                    "tie plane {} refers to point {i} of strip {name}, but {} holds {count} points: planes.json belongs to other strips; rerun `rigor planes`",
                    planes.tie_planes[t].id,
                    las.display(),
                ),
            ));
        }
        for (t, plane) in planes.tie_planes.iter().enumerate() {
            for (m, member) in plane.members.iter().enumerate() {
                if member.strip == name {
                    into.points[t][m] = vec![[f64::NAN; 3]; member.indices.len()];
                }
            }
        }
        for (&(_, t, m, k), p) in self.need.iter().zip(self.got) {
            into.points[t][m][k] = p;
        }
        Ok(())
    }
}

/// Residual statistics of a group of points (one plane, one strip or the block).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Residuals {
    pub dx: Stats,
    pub dy: Stats,
    pub dz: Stats,
    pub ds: Stats,
}

impl Residuals {
    fn push(&mut self, ds: f64, n: &Vector3<f64>) {
        self.dx.push(ds * n.x);
        self.dy.push(ds * n.y);
        self.dz.push(ds * n.z);
        self.ds.push(ds);
    }

    pub fn to_json(&self) -> Value {
        json!({
            "points": self.ds.count,
            "dx": self.dx.to_json_min_max_rms(),
            "dy": self.dy.to_json_min_max_rms(),
            "dz": self.dz.to_json_min_max_rms(),
            "ds": self.ds.to_json_min_max_rms(),
        })
    }
}

/// One tie plane's joint fit and residuals.
#[derive(Debug, Clone)]
pub struct PlaneResult {
    pub id: u64,
    /// Left out of the strip and block statistics (see [`not_planar`]).
    pub excluded: bool,
    pub slope_deg: f64,
    pub normal: [f64; 3],
    pub residuals: Residuals,
    /// Per member strip: its mean ds (how far that strip lies off the joint plane) and count.
    pub members: Vec<(String, f64, usize)>,
}

/// Tie-plane residuals of one set of strips.
#[derive(Debug, Clone, Default)]
pub struct PlaneStats {
    pub planes: Vec<PlaneResult>,
    pub strips: BTreeMap<String, Residuals>,
    pub block: Residuals,
    /// Every ds (m), for the histogram.
    pub all_ds: Vec<f64>,
    /// Planes left out (fewer than 3 points in all).
    pub skipped: usize,
    /// Planes kept out of the statistics: id → the worst member's RMS about its own plane (m).
    pub excluded: BTreeMap<u64, f64>,
}

/// A plane by principal components: (centroid, unit normal with n_z ≥ 0).
pub fn fit_plane(points: &[[f64; 3]]) -> Option<([f64; 3], Vector3<f64>)> {
    if points.len() < 3 {
        return None;
    }
    let n = points.len() as f64;
    let mut c = Vector3::zeros();
    for p in points {
        c += Vector3::from(*p);
    }
    c /= n;
    let mut s = Matrix3::zeros();
    for p in points {
        let d = Vector3::from(*p) - c;
        s += d * d.transpose();
    }
    let eig = SymmetricEigen::new(s);
    let k = eig.eigenvalues.imin();
    let mut normal: Vector3<f64> = eig.eigenvectors.column(k).into_owned();
    if normal.z < 0.0 {
        normal = -normal;
    }
    Some((c.into(), normal))
}

/// The RMS of `points` about their own principal-component plane (NaN below 3 points).
pub fn own_rms(points: &[[f64; 3]]) -> f64 {
    let Some((c, n)) = fit_plane(points) else {
        return f64::NAN;
    };
    let c = Vector3::from(c);
    let ss: f64 = points
        .iter()
        .map(|p| n.dot(&(Vector3::from(*p) - c)).powi(2))
        .sum();
    (ss / points.len() as f64).sqrt()
}

/// Tie planes one of whose members is not planar by itself: its points lie more than
/// `max_member_rms` (RMS, m) off their own plane (curved ground, a wrong patch). Their
/// residuals say nothing about the strips' agreement, so [`residuals`] leaves them out.
pub fn not_planar(
    planes: &PlanesFile,
    gathered: &Gathered,
    max_member_rms: f64,
) -> BTreeMap<u64, f64> {
    let mut out = BTreeMap::new();
    for (t, plane) in planes.tie_planes.iter().enumerate() {
        let worst = gathered.points[t]
            .iter()
            .map(|p| own_rms(p))
            .filter(|r| r.is_finite())
            .fold(0.0, f64::max);
        if worst > max_member_rms {
            out.insert(plane.id, worst);
        }
    }
    out
}

/// Fits every tie plane to the gathered points and collects the residual statistics; planes
/// in `exclude` are fitted and listed but kept out of the strip and block statistics.
pub fn residuals(
    planes: &PlanesFile,
    gathered: &Gathered,
    exclude: &BTreeMap<u64, f64>,
) -> PlaneStats {
    let mut out = PlaneStats {
        excluded: exclude.clone(),
        ..Default::default()
    };
    for (t, plane) in planes.tie_planes.iter().enumerate() {
        let all: Vec<[f64; 3]> = gathered.points[t].iter().flatten().copied().collect();
        let Some((c, n)) = fit_plane(&all) else {
            out.skipped += 1;
            continue;
        };
        let excluded = exclude.contains_key(&plane.id);
        let c = Vector3::from(c);
        let mut res = Residuals::default();
        let mut members = Vec::new();
        for (m, member) in plane.members.iter().enumerate() {
            let pts = &gathered.points[t][m];
            let mut sum = 0.0;
            for p in pts {
                let ds = n.dot(&(Vector3::from(*p) - c));
                res.push(ds, &n);
                sum += ds;
                if !excluded {
                    out.strips
                        .entry(member.strip.clone())
                        .or_default()
                        .push(ds, &n);
                    out.block.push(ds, &n);
                    out.all_ds.push(ds);
                }
            }
            members.push((
                member.strip.clone(),
                sum / pts.len().max(1) as f64,
                pts.len(),
            ));
        }
        out.planes.push(PlaneResult {
            excluded,
            id: plane.id,
            slope_deg: n.z.clamp(-1.0, 1.0).acos().to_degrees(),
            normal: n.into(),
            residuals: res,
            members,
        });
    }
    out
}

impl PlaneStats {
    pub fn to_json(&self) -> Value {
        json!({
            "block": self.block.to_json(),
            "strips": self.strips.iter().map(|(k, v)| (k.clone(), v.to_json())).collect::<serde_json::Map<_, _>>(),
            "planes": self.planes.iter().map(|p| {
                let mut v = p.residuals.to_json();
                v["id"] = json!(p.id);
                v["slope_deg"] = json!(p.slope_deg);
                v["excluded"] = json!(p.excluded);
                v["normal"] = json!(p.normal);
                v["members"] = json!(p.members.iter().map(|(s, m, n)| json!({"strip": s, "mean_ds_m": m, "points": n})).collect::<Vec<_>>());
                v
            }).collect::<Vec<_>>(),
            "planes_skipped": self.skipped,
            "planes_excluded": self.excluded.iter().map(|(id, rms)| json!({"id": id, "member_rms_m": rms})).collect::<Vec<_>>(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    impl Gathered {
        /// Strip `name`'s member points out of all its points, as verification streams them.
        fn take(
            &mut self,
            planes: &PlanesFile,
            planes_path: &Path,
            name: &str,
            las: &Path,
            points: &[LasPoint],
        ) -> Result<()> {
            let mut wanted = self.wanted(planes, name);
            for (i, p) in points.iter().enumerate() {
                wanted.add(i as u64, p);
            }
            wanted.finish(self, planes, planes_path, name, las, points.len() as u64)
        }
    }

    /// Streaming in file order fills each member in its own index order (shared and unsorted
    /// indices included); an index past the strip's end is bad input naming plane and strip.
    #[test]
    fn wanted_points_land_in_member_order_and_missing_ones_are_bad_input() {
        let member = |strip: &str, indices: Vec<u64>| MemberRef {
            strip: strip.into(),
            indices,
        };
        let planes = PlanesFile {
            tie_planes: vec![
                TiePlaneRef {
                    id: 3,
                    slope_deg: 0.0,
                    members: vec![member("A", vec![5, 1, 9]), member("B", vec![0])],
                },
                TiePlaneRef {
                    id: 4,
                    slope_deg: 0.0,
                    members: vec![member("A", vec![9, 2])],
                },
            ],
            warnings: vec![],
        };
        let points: Vec<LasPoint> = (0..10)
            .map(|i| LasPoint {
                x: i as f64,
                ..Default::default()
            })
            .collect();
        let mut g = Gathered::new(&planes);
        g.take(
            &planes,
            Path::new("planes.json"),
            "A",
            Path::new("A.las"),
            &points,
        )
        .unwrap();
        let xs = |v: &Vec<[f64; 3]>| v.iter().map(|p| p[0]).collect::<Vec<_>>();
        assert_eq!(xs(&g.points[0][0]), [5.0, 1.0, 9.0]);
        assert_eq!(xs(&g.points[1][0]), [9.0, 2.0]);
        assert!(g.points[0][1].is_empty());
        let e = g
            .take(
                &planes,
                Path::new("planes.json"),
                "A",
                Path::new("A.las"),
                &points[..6],
            )
            .unwrap_err();
        assert!(e.is_bad_input(), "{e}");
        let text = e.to_string();
        assert!(
            text.contains("tie plane 3") && text.contains("point 9") && text.contains("6 points"),
            "{text}"
        );
    }

    #[test]
    fn two_strips_offset_vertically_split_the_offset() {
        // Strip A on z = 0, strip B on z = 0.1 (a regular grid each): the joint plane is
        // z = 0.05 and every |ds| = 0.05.
        let grid = |z: f64| -> Vec<[f64; 3]> {
            (0..100)
                .map(|i| [(i % 10) as f64, (i / 10) as f64, z])
                .collect()
        };
        let planes = PlanesFile {
            tie_planes: vec![TiePlaneRef {
                id: 7,
                slope_deg: 0.0,
                members: vec![
                    MemberRef {
                        strip: "A".into(),
                        indices: (0..100).collect(),
                    },
                    MemberRef {
                        strip: "B".into(),
                        indices: (0..100).collect(),
                    },
                ],
            }],
            warnings: vec![],
        };
        let g = Gathered {
            points: vec![vec![grid(0.0), grid(0.1)]],
        };
        assert!(not_planar(&planes, &g, 0.01).is_empty());
        let r = residuals(&planes, &g, &BTreeMap::new());
        assert!((r.block.ds.rms() - 0.05).abs() < 1e-12);
        assert!((r.block.dz.rms() - 0.05).abs() < 1e-12);
        assert!(r.block.dx.rms() < 1e-12);
        assert!((r.strips["A"].ds.mean() + 0.05).abs() < 1e-12);
        assert!((r.planes[0].members[1].1 - 0.05).abs() < 1e-12);
    }
}
