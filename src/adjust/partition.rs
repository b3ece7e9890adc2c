//! The adjustment's points in partitions of the planes, so that a block's iterations can run
//! where its points are (issue 19: "only parameter states and normal-equation contributions
//! travel").
//!
//! A partition ([`Leaf`]) holds consecutive tie planes with all their points
//! ([`TieSet::partitions`], a function of the tie set alone). Everything of one plane stays in
//! its partition: its group sums (pass A), its elimination from the normal equations
//! ([`super::solve::reduce`]), its back-substitution and residuals (pass B), its observation
//! residuals v for the next linearisation, its screening. The driver
//! ([`super::gauss_helmert::drive`]) talks to the partitions in [`Request`]s and gets one
//! [`Reply`] per partition, merged in a fixed binary tree ([`merge_tree`]) over the partitions
//! in order, so the result is the same on one machine or many, however the partitions are
//! spread. What travels is small: the state (calibration and strip corrections), the update,
//! each partition's share of the reduced system (n(n+1)/2 numbers), sums and counts, a
//! histogram for the median; the points only leave at the end, as the results.
//!
//! A partition's state is a function of the requests that changed it
//! ([`Request::changes_state`]), so a partition lost with its machine is rebuilt elsewhere
//! from its file ([`Leaf::save`]) by replaying them ([`Leaf::replay`]) and gives the same
//! replies.

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::accumulate::Pass;
use super::correlated::{Terms, terms};
use super::gauss_helmert::{
    Accumulator, CpuAccumulator, Histogram, Outcome, PointResult, Screened, Settings, residuals,
    screen_at,
};
use super::model::{PlaneState, corrected_sensor};
use super::solve::{Eliminated, Reduced, back_substitute, reduce};
use super::tieset::{Group, LocalFrame, PlanePoint, TiePlane, TieSet};
use super::unknowns::Unknowns;
use crate::frames::{Mat3, Vec3};
use crate::sensor::Sensor;
use crate::{Error, Result};

/// The state every partition linearises at: the calibration corrections and each strip's
/// corrections at its knots (SI).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Linearisation {
    pub calibration: [f64; 9],
    pub strips: Vec<Vec<[f64; 6]>>,
}

/// What the driver asks of every partition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Request {
    /// Pass A and the elimination of the planes at this state, after screening with `screen`
    /// (σ) when given (the screening of the iteration before, when it could not end the
    /// iterations: one exchange less): [`Reply::Reduced`].
    Contribute {
        at: Linearisation,
        screen: Option<f64>,
    },
    /// The update of the reduced unknowns: back-substitution, pass B, the planes and v moved;
    /// [`Reply::Summary`].
    Update(Vec<f64>),
    /// The |normalised residuals| of the active points in this [`Histogram`] bin:
    /// [`Reply::Values`].
    Select(u32),
    /// Screening with this σ for the next iteration: [`Reply::Changed`].
    Screen(f64),
    /// The shares of the correlated-errors term at the final state: [`Reply::Terms`].
    Terms { at: Linearisation, tau: f64 },
    /// The planes and points: [`Reply::Results`].
    Results,
}

impl Request {
    /// Whether it changes the partition's state (and a rebuilt partition must replay it).
    pub fn changes_state(&self) -> bool {
        matches!(
            self,
            Request::Contribute { .. } | Request::Update(_) | Request::Screen(_)
        )
    }
}

/// Pass B's sums: vᵀPv of the active points and of the control planes' pseudo-observations,
/// the active points, the solved planes, the active points' |normalised residuals|.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub omega: f64,
    pub used: usize,
    pub planes_used: usize,
    pub histogram: Histogram,
}

/// A partition's planes and points after the last iteration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Results {
    pub planes: Vec<PlaneState>,
    pub plane_active: Vec<bool>,
    pub points: Vec<PointResult>,
    /// Points rejected as blunders (planes dropped aside).
    pub rejected: usize,
    /// Control planes used.
    pub controls_used: usize,
}

/// `Reply::$name(self)`: the reply of variant `$variant`, else an internal error naming
/// what came instead.
macro_rules! into_variant {
    ($($name:ident: $variant:ident($t:ty), $what:literal;)*) => {
        impl Reply {
            $(
                pub fn $name(self) -> Result<$t> {
                    match self {
                        Reply::$variant(r) => Ok(r),
                        other => Err(other.wrong($what)),
                    }
                }
            )*
        }
    };
}

into_variant! {
    into_reduced: Reduced(Reduced), "a reduced system";
    into_summary: Summary(Summary), "a summary";
    into_values: Values(Vec<f64>), "values";
    into_changed: Changed(bool), "changed";
    into_terms: Terms(Terms), "terms";
    into_results: Results(Results), "results";
}

/// A partition's answer; replies of one request merge ([`Reply::merge`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Reply {
    Reduced(Reduced),
    Summary(Summary),
    Values(Vec<f64>),
    Changed(bool),
    Terms(Terms),
    Results(Results),
}

impl Reply {
    /// The replies of two runs of partitions, `self` the earlier ones: sums add, lists follow
    /// each other.
    pub fn merge(self, right: Reply) -> Result<Reply> {
        Ok(match (self, right) {
            (Reply::Reduced(mut a), Reply::Reduced(b)) if a.order() == b.order() => {
                a.add(&b);
                Reply::Reduced(a)
            }
            (Reply::Summary(mut a), Reply::Summary(b)) => {
                a.omega += b.omega;
                a.used += b.used;
                a.planes_used += b.planes_used;
                a.histogram.add(&b.histogram);
                Reply::Summary(a)
            }
            (Reply::Values(mut a), Reply::Values(b)) => {
                a.extend(b);
                Reply::Values(a)
            }
            (Reply::Changed(a), Reply::Changed(b)) => Reply::Changed(a || b),
            (Reply::Terms(mut a), Reply::Terms(b)) if a.order == b.order => {
                a.add(&b);
                Reply::Terms(a)
            }
            (Reply::Results(mut a), Reply::Results(b)) => {
                a.planes.extend(b.planes);
                a.plane_active.extend(b.plane_active);
                a.points.extend(b.points);
                a.rejected += b.rejected;
                a.controls_used += b.controls_used;
                Reply::Results(a)
            }
            (a, b) => {
                return Err(Error::Internal(format!(
                    "replies of different requests or sizes merged: {} and {}",
                    a.kind(),
                    b.kind()
                )));
            }
        })
    }

    fn kind(&self) -> &'static str {
        match self {
            Reply::Reduced(_) => "reduced system",
            Reply::Summary(_) => "summary",
            Reply::Values(_) => "values",
            Reply::Changed(_) => "changed",
            Reply::Terms(_) => "terms",
            Reply::Results(_) => "results",
        }
    }

    fn wrong(self, want: &str) -> Error {
        Error::Internal(format!("a partition answered {} for {want}", self.kind()))
    }

    /// Its compact encoding (what travels between machines).
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        postcard::to_stdvec(self).map_err(|e| Error::Internal(format!("encoding a reply: {e}")))
    }

    pub fn from_bytes(bytes: &[u8]) -> Result<Reply> {
        postcard::from_bytes(bytes).map_err(|e| Error::Internal(format!("decoding a reply: {e}")))
    }
}

impl Request {
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        postcard::to_stdvec(self).map_err(|e| Error::Internal(format!("encoding a request: {e}")))
    }

    pub fn from_bytes(bytes: &[u8]) -> Result<Request> {
        postcard::from_bytes(bytes).map_err(|e| Error::Internal(format!("decoding a request: {e}")))
    }
}

/// The replies of the partitions in order, merged pairwise level by level: (0, 1), (2, 3), …,
/// an odd last one going up as it is. Every machine count merges the same pairs, so sums are
/// rounded the same way.
pub fn merge_tree(replies: Vec<Reply>) -> Result<Reply> {
    let mut tree = TreeMerge::default();
    for r in replies {
        tree.push(r)?;
    }
    tree.finish()
}

/// [`merge_tree`] one reply at a time, in partition order, holding one partial merge per
/// level (log₂ of the partitions) instead of every reply: a full pair is merged as soon as
/// its right half arrives, and what is left at the end is merged from the right, which
/// pairs exactly as the level-by-level tree does (test).
pub struct TreeMerge<T = Reply> {
    /// (level, a merged run of 2^level items), levels strictly decreasing.
    stack: Vec<(u32, T)>,
}

impl<T> Default for TreeMerge<T> {
    fn default() -> Self {
        TreeMerge { stack: Vec::new() }
    }
}

impl<T> TreeMerge<T> {
    /// Adds the next item; `merge(left, right)`.
    pub fn push_with(&mut self, item: T, merge: &mut impl FnMut(T, T) -> Result<T>) -> Result<()> {
        let (mut level, mut right) = (0, item);
        while self.stack.last().is_some_and(|(l, _)| *l == level) {
            let (_, left) = self.stack.pop().expect("checked");
            right = merge(left, right)?;
            level += 1;
        }
        self.stack.push((level, right));
        Ok(())
    }

    pub fn finish_with(self, merge: &mut impl FnMut(T, T) -> Result<T>) -> Result<T> {
        let mut rest = self.stack.into_iter().rev().map(|(_, r)| r);
        let mut acc = rest
            .next()
            .ok_or_else(|| Error::Internal("no partitions to merge".into()))?;
        for left in rest {
            acc = merge(left, acc)?;
        }
        Ok(acc)
    }
}

impl TreeMerge<Reply> {
    pub fn push(&mut self, reply: Reply) -> Result<()> {
        self.push_with(reply, &mut Reply::merge)
    }

    pub fn finish(self) -> Result<Reply> {
        self.finish_with(&mut Reply::merge)
    }
}

/// Where the partitions live: answers a request with the partitions' replies merged by
/// [`merge_tree`].
pub trait Partitions {
    fn request(&mut self, request: &Request) -> Result<Reply>;
}

/// Partitions on other machines: they load their files ([`Leaf::load`]) before the first
/// request.
pub trait Remote: Partitions {
    fn start(&mut self, files: &[PathBuf]) -> Result<()>;
}

/// The partitions of a tie set in this process; pass A on `accumulator` (CPU or GPU), the
/// other passes on the rayon pool.
pub struct LocalPartitions<'a> {
    leaves: Vec<Leaf>,
    accumulator: &'a mut dyn Accumulator,
}

impl<'a> LocalPartitions<'a> {
    pub fn new(
        set: &TieSet,
        sensor: &Sensor,
        unknowns: &Unknowns,
        settings: &Settings,
        accumulator: &'a mut dyn Accumulator,
    ) -> LocalPartitions<'a> {
        let leaves = leaves(set, sensor, unknowns, settings);
        LocalPartitions {
            leaves,
            accumulator,
        }
    }
}

/// The tie set's partitions ([`Settings::partition_points`]), fresh.
pub fn leaves(
    set: &TieSet,
    sensor: &Sensor,
    unknowns: &Unknowns,
    settings: &Settings,
) -> Vec<Leaf> {
    set.partitions(settings.partition_points)
        .into_iter()
        .map(|r| {
            Leaf::new(
                set.planes_part(r),
                sensor.clone(),
                unknowns.clone(),
                *settings,
            )
        })
        .collect()
}

impl Partitions for LocalPartitions<'_> {
    fn request(&mut self, request: &Request) -> Result<Reply> {
        match request {
            // One partition after the other (pass A on the accumulator), each share merged
            // as it comes: memory holds a share per tree level, not one per partition.
            Request::Contribute { .. } => {
                let mut tree = TreeMerge::default();
                for l in &mut self.leaves {
                    tree.push(l.handle(request, &mut *self.accumulator)?)?;
                }
                tree.finish()
            }
            _ => merge_tree(
                self.leaves
                    .par_iter_mut()
                    .map(|l| l.handle(request, &mut CpuAccumulator))
                    .collect::<Result<Vec<_>>>()?,
            ),
        }
    }
}

/// One partition: its planes and points, and where the adjustment stands for them.
pub struct Leaf {
    set: TieSet,
    sensor: Sensor,
    unknowns: Unknowns,
    settings: Settings,
    planes: Vec<PlaneState>,
    /// Observation residuals so far (the next linearisation point is l + v).
    v: Vec<[f32; 8]>,
    screened: Screened,
    results: Vec<PointResult>,
    /// The last [`Request::Contribute`]: its state, its active points, its eliminations.
    at: Option<Linearisation>,
    active: Vec<bool>,
    eliminated: Eliminated,
    /// The last [`Request::Update`]'s pass B (empty before the first).
    outcome: Vec<Outcome>,
    applied: usize,
}

impl Leaf {
    /// A fresh partition of `set` (its planes numbered from 0).
    pub fn new(set: TieSet, sensor: Sensor, unknowns: Unknowns, settings: Settings) -> Leaf {
        let (n_pts, np) = (set.points.len(), set.planes.len());
        Leaf {
            planes: set
                .planes
                .iter()
                .map(|p| PlaneState::new(p.normal, p.centre))
                .collect(),
            v: vec![[0.0; 8]; n_pts],
            screened: Screened {
                rejected: vec![false; n_pts],
                plane_active: vec![true; np],
                control_active: set.planes.iter().map(|p| p.control.is_some()).collect(),
            },
            results: vec![PointResult::default(); n_pts],
            at: None,
            active: Vec::new(),
            eliminated: Eliminated::default(),
            outcome: Vec::new(),
            applied: 0,
            set,
            sensor,
            unknowns,
            settings,
        }
    }

    /// State-changing requests handled so far.
    pub fn applied(&self) -> usize {
        self.applied
    }

    /// Replays requests that changed the state of this partition elsewhere (on the CPU),
    /// discarding the replies: a fresh partition then stands where the lost one stood.
    pub fn replay(&mut self, history: &[Request]) -> Result<()> {
        for r in history {
            if !r.changes_state() {
                return Err(Error::Internal(
                    "a partition's history holds a request that changes nothing".into(),
                ));
            }
            self.handle(r, &mut CpuAccumulator)?;
        }
        Ok(())
    }

    fn pass<'a>(
        &'a self,
        model: &'a crate::sensor::SensorModel,
        at: &'a Linearisation,
    ) -> Pass<'a> {
        Pass {
            set: &self.set,
            model,
            strips: &at.strips,
            planes: &self.planes,
            unknowns: &self.unknowns,
            v: &self.v,
            active: &self.active,
        }
    }

    fn check_state(&self, at: &Linearisation) -> Result<()> {
        let knots = &self.unknowns.timeline.knots;
        if at.strips.len() != knots.len()
            || at.strips.iter().zip(knots).any(|(s, k)| s.len() != k.len())
            || !at
                .calibration
                .iter()
                .chain(at.strips.iter().flatten().flatten())
                .all(|v| v.is_finite())
        {
            return Err(Error::Internal(
                "a state that does not fit the partition's strips and knots".into(),
            ));
        }
        Ok(())
    }

    /// Answers one request (pass A on `accumulator`).
    pub fn handle(
        &mut self,
        request: &Request,
        accumulator: &mut dyn Accumulator,
    ) -> Result<Reply> {
        let reply = match request {
            Request::Contribute { at, screen } => {
                if let Some(scale) = screen {
                    self.screen(*scale)?;
                }
                self.contribute(at, accumulator)?
            }
            Request::Update(dx) => self.update(dx)?,
            Request::Select(bin) => Reply::Values(
                self.outcome
                    .iter()
                    .zip(&self.active)
                    .filter(|(o, a)| **a && Histogram::bin(o.normalised) == *bin)
                    .map(|(o, _)| o.normalised.abs())
                    .collect(),
            ),
            Request::Screen(scale) => Reply::Changed(self.screen(*scale)?),
            Request::Terms { at, tau } => {
                self.check_state(at)?;
                let model = corrected_sensor(&self.sensor, &at.calibration).model();
                let pass = self.pass(&model, at);
                Reply::Terms(terms(&pass, &self.eliminated.blocks, *tau))
            }
            Request::Results => self.results(),
        };
        if request.changes_state() {
            self.applied += 1;
        }
        Ok(reply)
    }

    /// Screens with σ = `scale` for the next iteration; whether anything changed.
    fn screen(&mut self, scale: f64) -> Result<bool> {
        if self.outcome.len() != self.set.points.len() {
            return Err(Error::Internal("screening before an update".into()));
        }
        let next = screen_at(
            &self.set,
            &self.settings,
            &self.outcome,
            &self.planes,
            scale,
        );
        let changed = next != self.screened;
        self.screened = next;
        Ok(changed)
    }

    fn contribute(
        &mut self,
        at: &Linearisation,
        accumulator: &mut dyn Accumulator,
    ) -> Result<Reply> {
        self.check_state(at)?;
        let s = &self.screened;
        self.active = self
            .set
            .points
            .iter()
            .enumerate()
            .map(|(i, p)| !s.rejected[i] && s.plane_active[p.plane as usize])
            .collect();
        let model = corrected_sensor(&self.sensor, &at.calibration).model();
        let sums = accumulator.accumulate(&self.pass(&model, at))?;
        let (reduced, eliminated) = reduce(
            &self.set,
            &self.unknowns,
            &sums,
            &self.planes,
            &self.screened.plane_active,
            &self.screened.control_active,
        );
        self.eliminated = eliminated;
        self.at = Some(at.clone());
        Ok(Reply::Reduced(reduced))
    }

    fn update(&mut self, dx: &[f64]) -> Result<Reply> {
        let Some(at) = self.at.clone() else {
            return Err(Error::Internal("an update before a contribution".into()));
        };
        if dx.len() != self.unknowns.len() || dx.iter().any(|v| !v.is_finite()) {
            return Err(Error::Internal(format!(
                "an update of {} values for {} unknowns",
                dx.len(),
                self.unknowns.len()
            )));
        }
        let (plane_dx, omega_controls) = back_substitute(&self.eliminated, dx);
        let model = corrected_sensor(&self.sensor, &at.calibration).model();
        let outcome = residuals(
            &self.pass(&model, &at),
            dx,
            &plane_dx,
            &self.eliminated.blocks,
            &self.active,
        );
        let mut summary = Summary {
            omega: omega_controls,
            used: 0,
            planes_used: (0..self.set.planes.len())
                .filter(|&j| self.screened.plane_active[j] && self.eliminated.blocks[j].is_some())
                .count(),
            histogram: Histogram::default(),
        };
        for (o, _) in outcome.iter().zip(&self.active).filter(|(_, a)| **a) {
            summary.omega += o.weighted_square;
            summary.used += 1;
            summary.histogram.add_value(o.normalised);
        }
        for ((plane, block), d) in self
            .planes
            .iter_mut()
            .zip(&self.eliminated.blocks)
            .zip(&plane_dx)
        {
            if block.is_some() {
                plane.update(*d);
            }
        }
        let first = self.outcome.is_empty();
        for (i, o) in outcome.iter().enumerate() {
            self.v[i] = o.v;
            if first {
                self.results[i].before = o.misclosure as f32;
            }
            self.results[i].after = o.residual as f32;
            self.results[i].normalised = o.normalised.abs() as f32;
        }
        self.outcome = outcome;
        Ok(Reply::Summary(summary))
    }

    fn results(&self) -> Reply {
        let s = &self.screened;
        let points = self
            .results
            .iter()
            .zip(&self.set.points)
            .zip(&s.rejected)
            .map(|((r, p), &rejected)| PointResult {
                rejected: rejected || !s.plane_active[p.plane as usize],
                ..*r
            })
            .collect();
        Reply::Results(Results {
            planes: self.planes.clone(),
            plane_active: s.plane_active.clone(),
            points,
            rejected: s.rejected.iter().filter(|&&r| r).count(),
            controls_used: (0..self.set.planes.len())
                .filter(|&j| s.control_active[j] && s.plane_active[j])
                .count(),
        })
    }

    /// Writes the fresh partition (its points, planes, the sensor, unknowns and settings) for
    /// a machine that shares the storage.
    pub fn save(&self, path: &Path) -> Result<()> {
        if self.applied > 0 {
            return Err(Error::Internal("only a fresh partition is saved".into()));
        }
        let file = LeafFile {
            format: LEAF_FORMAT.into(),
            crs: self.set.frame.crs.to_string(),
            origin_crs: self.set.frame.origin_crs,
            origin_ecef: self.set.frame.origin_ecef,
            to_enu: self.set.frame.to_enu,
            strip_names: self.set.strip_names.clone(),
            planes: self.set.planes.clone(),
            points: self.set.points.clone(),
            groups: self.set.groups.clone(),
            spans: self.set.spans.clone(),
            sensor: self.sensor.to_toml(),
            unknowns: self.unknowns.clone(),
            settings: self.settings,
        };
        let bytes = postcard::to_stdvec(&file)
            .map_err(|e| Error::Internal(format!("encoding a partition: {e}")))?;
        crate::io::atomic::write_atomic(path, &bytes)
    }

    /// A partition written by [`Leaf::save`].
    pub fn load(path: &Path) -> Result<Leaf> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        let bad = |why: String| Error::file(path, format!("not a rigor partition file: {why}"));
        let f: LeafFile = postcard::from_bytes(&bytes).map_err(|e| bad(e.to_string()))?;
        if f.format != LEAF_FORMAT {
            return Err(bad(format!("format \"{}\"", f.format)));
        }
        let sensor = Sensor::from_toml(&f.sensor).map_err(bad)?;
        let crs = f.crs.parse().map_err(|e: Error| bad(e.to_string()))?;
        let set = TieSet {
            frame: LocalFrame {
                origin_ecef: f.origin_ecef,
                to_enu: f.to_enu,
                crs,
                origin_crs: f.origin_crs,
            },
            strip_names: f.strip_names,
            planes: f.planes,
            points: f.points,
            groups: f.groups,
            spans: f.spans,
        };
        let ok_groups = set.groups.iter().all(|g| {
            g.start < g.end
                && g.end <= set.points.len()
                && (g.plane as usize) < set.planes.len()
                && (g.strip as usize) < set.strip_names.len()
        });
        let ok_points = set.points.iter().all(|p| {
            (p.plane as usize) < set.planes.len() && (p.strip as usize) < set.strip_names.len()
        });
        if !ok_groups || !ok_points || !set.is_split_for(&f.unknowns.timeline) {
            return Err(bad("its points and groups do not fit".into()));
        }
        Ok(Leaf::new(set, sensor, f.unknowns, f.settings))
    }
}

/// A partition file's format name and version.
const LEAF_FORMAT: &str = "rigor partition 1";

#[derive(Serialize, Deserialize)]
struct LeafFile {
    format: String,
    crs: String,
    origin_crs: [f64; 3],
    origin_ecef: Vec3,
    to_enu: Mat3,
    strip_names: Vec<String>,
    planes: Vec<TiePlane>,
    points: Vec<PlanePoint>,
    groups: Vec<Group>,
    spans: Vec<Option<(f64, f64)>>,
    sensor: String,
    unknowns: Unknowns,
    settings: Settings,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::adjust::gauss_helmert::adjust;
    use crate::adjust::synthetic::synthetic;
    use proptest::prelude::*;

    fn unknowns(set: &TieSet) -> Unknowns {
        let estimate: Vec<String> = ["range_offset", "boresight_y", "strip_down", "strip_roll"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        Unknowns::new(
            &estimate,
            Some("S01"),
            &Default::default(),
            &set.strip_names,
        )
        .unwrap()
    }

    fn settings(partition_points: usize, tau: f64) -> Settings {
        Settings {
            partition_points,
            trajectory_correlation_s: tau,
            ..Settings::default()
        }
    }

    /// The same block in 1 partition and in many (about 150 points each, the planes cut
    /// anywhere): the same estimates within 1e-9 σ, the same σ̂0 and covariance within 1e-9
    /// relative, the same points rejected. Only the order of the sums differs.
    #[test]
    fn a_block_in_partitions_adjusts_as_in_one() {
        let (set, sensor) = synthetic(6000, 40, 3, 5);
        let u = unknowns(&set);
        for tau in [0.0, 1.5] {
            let whole = adjust(
                &set,
                &sensor,
                &u,
                &settings(1 << 30, tau),
                &mut CpuAccumulator,
                &|_, _| {},
            )
            .unwrap();
            let many = settings(150, tau);
            assert!(set.partitions(150).len() > 20);
            let cut = adjust(&set, &sensor, &u, &many, &mut CpuAccumulator, &|_, _| {}).unwrap();
            assert_eq!(whole.iterations, cut.iterations);
            for i in 0..u.len() {
                let s = whole.sigma(i);
                assert!(s > 0.0);
                assert!(
                    (whole.x[i] - cut.x[i]).abs() <= 1e-9 * s,
                    "{i}: {} vs {}",
                    whole.x[i],
                    cut.x[i]
                );
                assert!((s - cut.sigma(i)).abs() <= 1e-9 * s);
            }
            assert!((whole.sigma0 - cut.sigma0).abs() <= 1e-9 * whole.sigma0);
            assert_eq!(whole.redundancy, cut.redundancy);
            assert_eq!(whole.points.len(), cut.points.len());
            for (a, b) in whole.points.iter().zip(&cut.points) {
                assert_eq!(a.rejected, b.rejected);
                assert!((a.after - b.after).abs() <= 1e-6);
            }
            assert_eq!(whole.plane_active, cut.plane_active);
        }
    }

    /// Partitions computed in any order and on any thread, then merged by the tree in their
    /// order, give the same bits as the local path: how partitions are spread over machines
    /// cannot change the result.
    #[test]
    fn the_tree_makes_the_result_independent_of_where_partitions_run() {
        let (set, sensor) = synthetic(3000, 25, 3, 9);
        let u = unknowns(&set);
        let s = settings(200, 0.0);
        let at = Linearisation {
            calibration: [0.0; 9],
            strips: vec![vec![[0.0; 6]]; set.strip_names.len()],
        };
        let request = Request::Contribute { at, screen: None };
        let mut cpu = CpuAccumulator;
        let mut local = LocalPartitions::new(&set, &sensor, &u, &s, &mut cpu);
        let want = local.request(&request).unwrap();
        let mut leaves = super::leaves(&set, &sensor, &u, &s);
        // Backwards, each on a thread of its own.
        let mut replies: Vec<(usize, Reply)> = std::thread::scope(|scope| {
            let handles: Vec<_> = leaves
                .iter_mut()
                .enumerate()
                .rev()
                .map(|(k, l)| {
                    let r = &request;
                    scope.spawn(move || (k, l.handle(r, &mut CpuAccumulator).unwrap()))
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap()).collect()
        });
        replies.sort_by_key(|(k, _)| *k);
        let got = merge_tree(replies.into_iter().map(|(_, r)| r).collect()).unwrap();
        assert_eq!(got, want);
    }

    /// A partition saved, loaded and brought forward by replaying the requests that changed
    /// the original answers the next requests with the original's bits.
    #[test]
    fn a_rebuilt_partition_answers_as_the_lost_one() {
        let (set, sensor) = synthetic(2000, 12, 3, 3);
        let u = unknowns(&set);
        let s = settings(400, 0.8);
        let mut leaves = super::leaves(&set, &sensor, &u, &s);
        let dir = std::env::temp_dir().join(format!("rigor-leaf-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("leaf.bin");
        leaves[1].save(&file).unwrap();
        let n = u.len();
        let mut at = Linearisation {
            calibration: [0.0; 9],
            strips: vec![vec![[0.0; 6]]; set.strip_names.len()],
        };
        let mut history = Vec::new();
        for it in 0..2 {
            // The second contribution screens first, as the driver's deferred screening does.
            let c = Request::Contribute {
                at: at.clone(),
                screen: (it > 0).then_some(1.5),
            };
            leaves[1].handle(&c, &mut CpuAccumulator).unwrap();
            let dx: Vec<f64> = (0..n)
                .map(|i| 1e-4 * (i as f64 + 1.0) / (it as f64 + 1.0))
                .collect();
            let up = Request::Update(dx);
            leaves[1].handle(&up, &mut CpuAccumulator).unwrap();
            let sc = Request::Screen(1.0 + it as f64);
            leaves[1].handle(&sc, &mut CpuAccumulator).unwrap();
            history.extend([c, up, sc]);
            at.calibration[2] += 1e-4;
        }
        let mut rebuilt = Leaf::load(&file).unwrap();
        rebuilt.replay(&history).unwrap();
        assert_eq!(rebuilt.applied(), leaves[1].applied());
        let next = [
            Request::Contribute {
                at: at.clone(),
                screen: Some(1.2),
            },
            Request::Update(vec![2e-5; n]),
            Request::Select(Histogram::bin(0.5)),
            Request::Screen(1.0),
            Request::Terms { at, tau: 0.8 },
            Request::Results,
        ];
        for r in &next {
            let a = leaves[1].handle(r, &mut CpuAccumulator).unwrap();
            let b = rebuilt.handle(r, &mut CpuAccumulator).unwrap();
            assert_eq!(a, b, "{r:?}");
        }
        // A request that changes nothing in a history is refused; so is a damaged file.
        assert!(
            Leaf::load(&file)
                .unwrap()
                .replay(&[Request::Results])
                .is_err()
        );
        std::fs::write(&file, b"not a partition").unwrap();
        assert!(Leaf::load(&file).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// Shares of the block cut at random planes, merged in random groupings.
    fn shares(cuts: &[usize], tau: f64) -> (Vec<Reply>, Vec<Reply>, Reply, Reply) {
        let (set, sensor) = synthetic(1500, 16, 3, 21);
        let u = unknowns(&set);
        let s = settings(1 << 30, tau);
        let at = Linearisation {
            calibration: [0.0; 9],
            strips: vec![vec![[0.0; 6]]; set.strip_names.len()],
        };
        let contribute = Request::Contribute {
            at: at.clone(),
            screen: None,
        };
        let terms = Request::Terms { at, tau };
        let mut bounds: Vec<usize> = cuts.iter().map(|c| c % set.planes.len()).collect();
        bounds.extend([0, set.planes.len()]);
        bounds.sort();
        bounds.dedup();
        let mut reduced = Vec::new();
        let mut term = Vec::new();
        for w in bounds.windows(2) {
            let mut leaf = Leaf::new(set.planes_part(w[0]..w[1]), sensor.clone(), u.clone(), s);
            reduced.push(leaf.handle(&contribute, &mut CpuAccumulator).unwrap());
            term.push(leaf.handle(&terms, &mut CpuAccumulator).unwrap());
        }
        let mut whole = Leaf::new(set.planes_part(0..set.planes.len()), sensor, u, s);
        let r = whole.handle(&contribute, &mut CpuAccumulator).unwrap();
        let t = whole.handle(&terms, &mut CpuAccumulator).unwrap();
        (reduced, term, r, t)
    }

    fn close(a: &[f64], b: &[f64]) -> bool {
        let scale = a.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-300);
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 1e-11 * scale)
    }

    /// The bins and the i = j terms at all n unknowns (a merge may keep a column whose sum is
    /// zero where the unsplit share has none).
    fn flat(t: &Terms) -> Vec<f64> {
        let n = t.order;
        let mut out = Vec::new();
        for b in t.bins.values() {
            let mut dense = vec![0.0; 6 * n];
            let nz = b.columns.len();
            for k in 0..6 {
                for (x, &c) in b.columns.iter().enumerate() {
                    dense[k * n + c as usize] = b.values[k * nz + x];
                }
            }
            out.extend(dense);
        }
        let mut diagonal = vec![0.0; n * n];
        for e in &t.diagonal {
            diagonal[e.row as usize * n + e.column as usize] = e.value;
        }
        out.extend(diagonal);
        out
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]

        /// Merging is associative and independent of the split: any cut of the planes, merged
        /// left to right, right to left or by the tree, gives the unsplit share within rounding
        /// (1e-11 of the largest entry), with the same counts and the same time bins.
        #[test]
        fn merging_shares_is_associative_and_independent_of_the_split(
            cuts in proptest::collection::vec(0usize..64, 1..6),
        ) {
            let (reduced, terms, whole_r, whole_t) = shares(&cuts, 1.2);
            let left = reduced.iter().cloned().reduce(|a, b| a.merge(b).unwrap()).unwrap();
            let right = reduced.iter().cloned().rev().reduce(|b, a| a.merge(b).unwrap()).unwrap();
            let tree = merge_tree(reduced.clone()).unwrap();
            let whole = whole_r.into_reduced().unwrap();
            for got in [left, right, tree] {
                let got = got.into_reduced().unwrap();
                prop_assert_eq!(got.pseudo_count, whole.pseudo_count);
                prop_assert_eq!(
                    whole.entries.iter().map(|e| (e.column, e.row)).collect::<Vec<_>>(),
                    got.entries.iter().map(|e| (e.column, e.row)).collect::<Vec<_>>()
                );
                let values = |r: &Reduced| r.entries.iter().map(|e| e.value).collect::<Vec<_>>();
                prop_assert!(close(&values(&whole), &values(&got)));
                prop_assert!(close(&whole.rhs, &got.rhs));
            }
            let tree = merge_tree(terms.clone()).unwrap().into_terms().unwrap();
            let right = terms.into_iter().rev().reduce(|b, a| a.merge(b).unwrap()).unwrap().into_terms().unwrap();
            let whole = whole_t.into_terms().unwrap();
            for got in [tree, right] {
                prop_assert_eq!(got.bins.keys().collect::<Vec<_>>(), whole.bins.keys().collect::<Vec<_>>());
                prop_assert!(close(&flat(&whole), &flat(&got)));
            }
        }
    }

    /// The streaming merge pairs as the level-by-level tree that `rigor.distributed` builds
    /// from Dask tasks ((0, 1), (2, 3), …, an odd last one carried up), for 1 to 70
    /// partitions: the bracketing of the partitions' replies (values as text) is the same.
    #[test]
    fn the_streaming_merge_is_the_level_by_level_tree() {
        // The reference: `rigor.distributed`'s loop.
        fn levels(mut items: Vec<String>) -> String {
            while items.len() > 1 {
                let mut next = Vec::new();
                let mut i = 0;
                while i + 1 < items.len() {
                    next.push(format!("({},{})", items[i], items[i + 1]));
                    i += 2;
                }
                if items.len() % 2 == 1 {
                    next.push(items.pop().expect("odd"));
                }
                items = next;
            }
            items.pop().unwrap_or_default()
        }
        fn streaming(items: Vec<String>) -> String {
            let mut merge = |a: String, b: String| Ok(format!("({a},{b})"));
            let mut tree = TreeMerge::default();
            for it in items {
                tree.push_with(it, &mut merge).unwrap();
            }
            tree.finish_with(&mut merge).unwrap()
        }
        for k in 1..=70 {
            let items: Vec<String> = (0..k).map(|i| i.to_string()).collect();
            assert_eq!(streaming(items.clone()), levels(items), "{k} partitions");
        }
        // And TreeMerge is that streaming merge: values arrive in order.
        let mut tree = TreeMerge::default();
        for i in 0..9 {
            tree.push(Reply::Values(vec![i as f64])).unwrap();
        }
        let all = tree.finish().unwrap().into_values().unwrap();
        assert_eq!(all, (0..9).map(f64::from).collect::<Vec<_>>());
    }

    /// Replies of different requests do not merge.
    #[test]
    fn replies_of_different_requests_are_refused() {
        assert!(Reply::Changed(true).merge(Reply::Values(vec![])).is_err());
        assert!(merge_tree(vec![]).is_err());
        assert_eq!(
            merge_tree(vec![
                Reply::Changed(false),
                Reply::Changed(true),
                Reply::Changed(false)
            ])
            .unwrap(),
            Reply::Changed(true)
        );
    }
}
