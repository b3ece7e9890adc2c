//! Which unknowns the block adjustment solves for (ADJUSTMENT.md §3), their order in the
//! reduced system, their prior σ (the pseudo-observations) and their names and units in
//! adjustment.json (FORMATS.md).
//!
//! The reduced system holds the estimated calibration parameters first, then, per strip that
//! is not held fixed, the estimated strip corrections. Plane unknowns are not part of it: they
//! are eliminated plane by plane (see [`super::solve`]).

use std::collections::BTreeMap;

use super::timeline::{CorrectionModel, Timeline};
use crate::uncertainty::PARAMETERS as CALIBRATION;
use crate::{Error, Result};

/// The per-strip corrections, in the order of the trajectory observations they correct
/// (position north, east, down; roll, pitch, heading).
pub const STRIP: [&str; 6] = [
    "strip_north",
    "strip_east",
    "strip_down",
    "strip_roll",
    "strip_pitch",
    "strip_heading",
];

/// How a parameter is reported: internally everything is SI (radians, metres, 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unit {
    Angle,
    Length,
    Scale,
}

impl Unit {
    /// The suffix of the JSON key: `_deg`, `_m`, or none for scales.
    pub fn suffix(self) -> &'static str {
        match self {
            Unit::Angle => "_deg",
            Unit::Length => "_m",
            Unit::Scale => "",
        }
    }

    /// From the internal SI value to the reported unit.
    pub fn report(self, v: f64) -> f64 {
        match self {
            Unit::Angle => v.to_degrees(),
            _ => v,
        }
    }

    /// From the reported unit (as in `[adjust.prior_sigma]`) to SI.
    pub fn internal(self, v: f64) -> f64 {
        match self {
            Unit::Angle => v.to_radians(),
            _ => v,
        }
    }
}

/// The unit of a calibration or strip parameter, by its project-file name.
pub fn unit_of(name: &str) -> Unit {
    match name {
        "scan_angle_scale" => Unit::Scale,
        "range_offset" | "lever_arm_x" | "lever_arm_y" | "lever_arm_z" | "strip_north"
        | "strip_east" | "strip_down" => Unit::Length,
        _ => Unit::Angle,
    }
}

/// The prior σ when `[adjust.prior_sigma]` gives none (reported units): loose enough that the
/// data, not the prior, decide, tight enough to keep the normal matrix well conditioned.
pub fn default_prior(name: &str) -> f64 {
    match name {
        "scan_angle_scale" => 1e-2,
        "scan_angle_offset" | "strip_roll" | "strip_pitch" | "strip_heading" => 0.1,
        "boresight_x" | "boresight_y" | "boresight_z" => 0.5,
        _ => 1.0, // lengths (m)
    }
}

/// One unknown of the reduced system.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Unknown {
    /// The project-file parameter name.
    pub name: &'static str,
    /// The strip it belongs to (strip corrections only).
    pub strip: Option<usize>,
    /// Index into [`CALIBRATION`] or into [`STRIP`].
    pub index: usize,
    /// The knot of a strip correction ([`Timeline`]; 0 for constant corrections).
    pub knot: usize,
    /// Prior σ (SI): of the correction at its knot.
    pub prior_sigma: f64,
}

impl Unknown {
    pub fn unit(&self) -> Unit {
        unit_of(self.name)
    }

    /// The key in adjustment.json: `boresight_y_deg`, or `down_m` for a strip correction.
    pub fn key(&self) -> String {
        let base = self.name.strip_prefix("strip_").unwrap_or(self.name);
        format!("{base}{}", self.unit().suffix())
    }

    /// A name that says which strip (and knot, when the strip has several): `L02.strip_down`,
    /// `L02.strip_down[3]`.
    pub fn label(&self, strips: &[String]) -> String {
        match self.strip {
            Some(s) if self.knot > 0 => format!("{}.{}[{}]", strips[s], self.name, self.knot),
            Some(s) => format!("{}.{}", strips[s], self.name),
            None => self.name.to_string(),
        }
    }
}

/// The layout of the reduced system.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Unknowns {
    /// Estimated calibration parameters, as indices into [`CALIBRATION`], in column order.
    pub calibration: Vec<usize>,
    /// Estimated strip corrections, as indices into [`STRIP`].
    pub strip_kinds: Vec<usize>,
    /// Per strip, the column of its first strip correction (knot 0; knot k's follow at
    /// k·[`STRIP`]-kinds); `None` for the fixed strip of constant corrections.
    pub strip_base: Vec<Option<usize>>,
    /// Every unknown in column order.
    pub list: Vec<Unknown>,
    /// Where each strip's knots lie.
    pub timeline: Timeline,
    /// The strip whose mean correction is held at zero (time-dependent corrections with a
    /// `fixed_strip`: its drift stays free).
    pub fixed_mean: Option<usize>,
}

/// An unknown's name travels as text and comes back as the parameter list's own `&'static
/// str` (a name that is none of them is refused).
mod parameter_name {
    #[derive(serde::Deserialize)]
    pub struct Text {
        name: String,
        strip: Option<usize>,
        index: usize,
        knot: usize,
        prior_sigma: f64,
    }

    impl<'de> serde::Deserialize<'de> for super::Unknown {
        fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
            use serde::de::Error;
            let t = Text::deserialize(d)?;
            let name = crate::project::PARAMETERS
                .iter()
                .find(|p| **p == t.name)
                .copied()
                .ok_or_else(|| D::Error::custom(format!("unknown parameter \"{}\"", t.name)))?;
            Ok(super::Unknown {
                name,
                strip: t.strip,
                index: t.index,
                knot: t.knot,
                prior_sigma: t.prior_sigma,
            })
        }
    }
}

/// A pseudo-observation of the reduced unknowns: Σ coef·x = 0 with σ.
#[derive(Debug, Clone, PartialEq)]
pub struct Pseudo {
    pub terms: Vec<(usize, f64)>,
    pub sigma: f64,
}

/// How tightly a fixed strip's mean is held (fraction of its prior σ): tight enough to be a
/// datum, loose enough to keep the normal matrix' condition within f64's reach.
pub const FIXED_MEAN_FRACTION: f64 = 1e-4;

/// The most reduced unknowns that [`Unknowns::timed`] lays out (the sparse solve's reach,
/// a bound against a knot spacing of nanoseconds).
pub const MAX_REDUCED: usize = 1_000_000;

/// What the unknowns of a tie set follow from besides the set itself: the project's
/// `[adjust]` table and the trajectory errors' correlation time.
#[derive(Debug, Clone)]
pub struct UnknownsParams<'a> {
    pub estimate: &'a [String],
    pub fixed_strip: Option<&'a str>,
    pub prior_sigma: &'a BTreeMap<String, f64>,
    pub strip_corrections: CorrectionModel,
    /// Gauss-markov knot spacing (s; None: [`super::timeline::default_spacing`]).
    pub knot_spacing_s: Option<f64>,
    /// τ of the trajectory errors (s).
    pub correlation_s: f64,
    /// Strips flown back to back share one error process ([`Timeline::across_strips`]).
    pub across_strips: bool,
    /// Gauss-markov: the covariance counts only the knots' interpolation residual of the
    /// trajectory error ([`Timeline::knot_residual`]).
    pub knot_residual: bool,
}

impl Unknowns {
    /// From the project's `[adjust]` table: `estimate`, `fixed_strip`, `prior_sigma` (reported
    /// units: degrees, metres, plain scale), with constant strip corrections.
    pub fn new(
        estimate: &[String],
        fixed_strip: Option<&str>,
        prior_sigma: &BTreeMap<String, f64>,
        strips: &[String],
    ) -> Result<Unknowns> {
        let timeline = Timeline::constant(strips.len());
        Unknowns::timed(estimate, fixed_strip, prior_sigma, strips, timeline, &[])
    }

    /// The unknowns of `set` with its strips' knots (over each strip's pulses, spaced from τ
    /// and the tie planes' times, process σ from the points' smrmsg σ), and `set`'s groups
    /// split at those knots, as [`super::adjust`] needs them.
    pub fn for_tie_set(set: &mut super::TieSet, p: &UnknownsParams<'_>) -> Result<Unknowns> {
        let mut timeline = Timeline::new(
            p.strip_corrections,
            &set.spans,
            p.knot_spacing_s,
            p.correlation_s,
            &set.plane_times(),
        )?;
        timeline.across_strips = p.across_strips && p.correlation_s > 0.0;
        timeline.knot_residual = p.knot_residual;
        let unknowns = Unknowns::timed(
            p.estimate,
            p.fixed_strip,
            p.prior_sigma,
            &set.strip_names,
            timeline,
            &set.trajectory_sigma(),
        )?;
        // The default solver's choice (a forced dense solve is checked by the adjustment).
        let dense = !super::solve::Solver::Auto.sparse_for(unknowns.len());
        unknowns.check_covariance_size(dense)?;
        set.split_at_knots(&unknowns.timeline);
        Ok(unknowns)
    }

    /// As [`Unknowns::new`], with strip corrections at the knots of `timeline`. For
    /// gauss-markov corrections the process σ of a strip component is its
    /// `[adjust.prior_sigma]` entry when given, else `process[strip][kind]` (SI: the strip's
    /// smrmsg σ) when positive, else the default prior.
    pub fn timed(
        estimate: &[String],
        fixed_strip: Option<&str>,
        prior_sigma: &BTreeMap<String, f64>,
        strips: &[String],
        timeline: Timeline,
        process: &[[f64; 6]],
    ) -> Result<Unknowns> {
        // A typo must not silently drop an unknown (`boresigth_y` adjusting one fewer).
        for name in estimate.iter().chain(prior_sigma.keys()) {
            if !crate::project::PARAMETERS.contains(&name.as_str()) {
                return Err(Error::Usage(format!(
                    "unknown parameter \"{name}\"{}: the parameters are {}",
                    crate::project::did_you_mean(name),
                    crate::project::PARAMETERS.join(", ")
                )));
            }
        }
        for (k, v) in prior_sigma {
            if !(v.is_finite() && *v > 0.0) {
                return Err(Error::Usage(format!(
                    "[adjust.prior_sigma] {k} = {v}: a prior σ must be a positive number (a large σ frees the parameter, a tiny one fixes it)"
                )));
            }
        }
        if timeline.knots.len() != strips.len() {
            return Err(Error::Internal(format!(
                "a timeline of {} strips for {} strips",
                timeline.knots.len(),
                strips.len()
            )));
        }
        if let Some(f) = fixed_strip
            && !strips.iter().any(|s| s == f)
        {
            return Err(Error::Usage(format!(
                "fixed strip \"{f}\" is none of the tie set's strips ({})",
                strips.join(", ")
            )));
        }
        let prior = |name: &str| {
            let u = unit_of(name);
            u.internal(
                prior_sigma
                    .get(name)
                    .copied()
                    .unwrap_or_else(|| default_prior(name)),
            )
        };
        let wanted = |name: &str| estimate.iter().any(|e| e == name);
        let mut list = Vec::new();
        let mut calibration = Vec::new();
        for (i, name) in CALIBRATION.iter().enumerate() {
            if wanted(name) {
                calibration.push(i);
                list.push(Unknown {
                    name,
                    strip: None,
                    index: i,
                    knot: 0,
                    prior_sigma: prior(name),
                });
            }
        }
        let strip_kinds: Vec<usize> = (0..STRIP.len()).filter(|&k| wanted(STRIP[k])).collect();
        let timed = timeline.model != CorrectionModel::Constant;
        let gauss_markov = timeline.model == CorrectionModel::GaussMarkov;
        // Counted before anything is allocated for them.
        let count = calibration.len()
            + strips
                .iter()
                .enumerate()
                .filter(|(_, n)| timed || fixed_strip != Some(n.as_str()))
                .map(|(s, _)| timeline.knots[s].len() * strip_kinds.len())
                .sum::<usize>();
        if count > MAX_REDUCED {
            return Err(Error::Usage(format!(
                "{count} unknowns: more than the {MAX_REDUCED} the solve takes; give a larger [adjust] knot_spacing_s, or estimate fewer strip components"
            )));
        }
        let mut strip_base = Vec::with_capacity(strips.len());
        let mut fixed_mean = None;
        for (s, sname) in strips.iter().enumerate() {
            let fixed = fixed_strip == Some(sname.as_str());
            if strip_kinds.is_empty() || (fixed && !timed) {
                strip_base.push(None);
                continue;
            }
            if fixed {
                fixed_mean = Some(s);
            }
            strip_base.push(Some(list.len()));
            for knot in 0..timeline.knots[s].len() {
                for &k in &strip_kinds {
                    let given = prior_sigma.contains_key(STRIP[k]);
                    let smrmsg = process.get(s).map_or(0.0, |p| p[k]);
                    let sigma = if gauss_markov && !given && smrmsg > 0.0 {
                        smrmsg
                    } else {
                        prior(STRIP[k])
                    };
                    list.push(Unknown {
                        name: STRIP[k],
                        strip: Some(s),
                        index: k,
                        knot,
                        prior_sigma: sigma,
                    });
                }
            }
        }
        if list.is_empty() {
            return Err(Error::Usage(
                "[adjust] estimate is empty: name the parameters to estimate, e.g. estimate = [\"scan_angle_offset\", \"scan_angle_scale\", \"boresight_y\", \"boresight_z\", \"strip_down\"]".into(),
            ));
        }
        Ok(Unknowns {
            calibration,
            strip_kinds,
            strip_base,
            list,
            timeline,
            fixed_mean,
        })
    }

    /// The column of strip `strip`'s correction `kind` (a position in
    /// [`Unknowns::strip_kinds`]) at knot `knot`.
    #[inline]
    pub fn strip_column(&self, strip: usize, knot: usize, kind: usize) -> Option<usize> {
        self.strip_base[strip].map(|b| b + knot * self.strip_kinds.len() + kind)
    }

    /// The pseudo-observations of the reduced unknowns (ADJUSTMENT.md §4 priors): each
    /// calibration parameter and constant or linear strip correction is 0 ± its prior σ; a
    /// gauss-markov strip's first knot is 0 ± σ and each later one follows the process,
    /// x_{k+1} − ρ x_k = 0 ± σ√(1 − ρ²) (across the turn from the previous strip's last knot
    /// when the process runs across strips); a fixed strip's time-mean is 0 ±
    /// [`FIXED_MEAN_FRACTION`]·σ.
    pub fn pseudo_observations(&self) -> Vec<Pseudo> {
        let mut out = Vec::with_capacity(self.len() + 6);
        let gm = self.timeline.model == CorrectionModel::GaussMarkov;
        let ns = self.strip_kinds.len();
        for (i, u) in self.list.iter().enumerate() {
            // The knot before this one: in this strip, or the previous strip's last.
            let before = match u.strip {
                Some(s) if gm && u.knot > 0 => Some((i - ns, self.timeline.rho(s, u.knot - 1))),
                Some(s) if gm => self.timeline.previous(s).and_then(|(p, gap)| {
                    let last = self.timeline.knots[p].len() - 1;
                    let kind = self.strip_kinds.iter().position(|&k| k == u.index)?;
                    let c = self.strip_column(p, last, kind)?;
                    Some((c, (-gap / self.timeline.tau).exp()))
                }),
                _ => None,
            };
            match before {
                Some((b, rho)) => {
                    out.push(Pseudo {
                        terms: vec![(i, 1.0), (b, -rho)],
                        sigma: u.prior_sigma * (1.0 - rho * rho).max(0.0).sqrt(),
                    });
                }
                _ => out.push(Pseudo {
                    terms: vec![(i, 1.0)],
                    sigma: u.prior_sigma,
                }),
            }
        }
        if let Some(s) = self.fixed_mean {
            let w = self.timeline.mean_weights(s);
            for kind in 0..ns {
                let terms: Vec<(usize, f64)> = w
                    .iter()
                    .enumerate()
                    .filter_map(|(k, &wk)| Some((self.strip_column(s, k, kind)?, wk)))
                    .collect();
                let sigma = self.list[terms[0].0].prior_sigma * FIXED_MEAN_FRACTION;
                out.push(Pseudo { terms, sigma });
            }
        }
        out
    }

    /// Columns of the reduced system.
    pub fn len(&self) -> usize {
        self.list.len()
    }

    pub fn is_empty(&self) -> bool {
        self.list.is_empty()
    }

    /// Where entry `r` (≥ 3: past the plane's three) of a point row of strip `strip` in the
    /// knot interval starting at `knot` goes in the reduced system; `None` for the
    /// corrections of the fixed strip, and for the right knot of a strip's last knot.
    #[inline]
    pub fn column(&self, strip: usize, knot: usize, r: usize) -> Option<usize> {
        let nc = self.calibration.len();
        if r < 3 + nc {
            return Some(r - 3);
        }
        let ns = self.strip_kinds.len();
        let (slot, kind) = ((r - 3 - nc) / ns, (r - 3 - nc) % ns);
        if knot + slot >= self.timeline.knots[strip].len() {
            return None;
        }
        self.strip_column(strip, knot + slot, kind)
    }

    /// Whether an adjustment can hold these unknowns' covariance
    /// ([`super::covariance::MAX_ENTRIES`]): whole (`dense`, the dense solve), or per strip.
    pub fn check_covariance_size(&self, dense: bool) -> Result<()> {
        use super::covariance::{MAX_ENTRIES, entries};
        let wanted = entries(self, dense);
        if wanted <= MAX_ENTRIES {
            return Ok(());
        }
        let count = self.len();
        let knots: usize = self.timeline.knots.iter().map(Vec::len).sum();
        let most = self.timeline.knots.iter().map(Vec::len).max().unwrap_or(0);
        let kept = if dense {
            "whole (the dense solve)".to_string()
        } else {
            format!("per strip (a strip of {most} knots)")
        };
        Err(Error::Usage(format!(
            "{count} unknowns ({} calibration, {} strip components at {knots} knots in {} strips): their covariance, kept {kept}, would take {wanted} values (≈ {:.0} MB), more than {MAX_ENTRIES} (≈ {:.0} MB); give a larger [adjust] knot_spacing_s, or estimate fewer strip components",
            self.calibration.len(),
            self.strip_kinds.len(),
            self.timeline.knots.len(),
            wanted as f64 * 8e-6,
            MAX_ENTRIES as f64 * 8e-6,
        )))
    }

    /// Unknowns per point row besides its plane's three: calibration, then its strip's at
    /// the left (and, time-dependent, the right) knot of its interval.
    pub fn row_len(&self) -> usize {
        3 + self.calibration.len() + self.strip_kinds.len() * self.timeline.slots()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    /// 100 strips × 6 components × 30 knots: too many for the whole covariance (the dense
    /// solve), taken per strip; one strip of 3 000 knots is refused either way, with what to
    /// change; nanosecond knots are refused before anything is laid out.
    #[test]
    fn too_many_unknowns_for_the_covariance_are_refused() {
        let strips: Vec<String> = (0..100).map(|i| format!("L{i:03}")).collect();
        let timeline = |strips: usize, knots: usize| Timeline {
            model: CorrectionModel::GaussMarkov,
            knots: vec![(0..knots).map(|k| k as f64).collect(); strips],
            tau: 20.0,
            across_strips: false,
            knot_residual: false,
        };
        let kinds = names(&STRIP);
        let u = Unknowns::timed(
            &kinds,
            None,
            &BTreeMap::new(),
            &strips,
            timeline(100, 30),
            &[],
        )
        .unwrap();
        assert_eq!(u.len(), 18000);
        let msg = u.check_covariance_size(true).unwrap_err().to_string();
        assert!(
            msg.contains("18000 unknowns")
                && msg.contains("knot_spacing_s")
                && msg.contains("whole"),
            "{msg}"
        );
        u.check_covariance_size(false).unwrap();
        // Its blocks: 100 × 180², and three 18 000 × 180 matrices for four strips at a time.
        assert_eq!(
            crate::adjust::covariance::entries(&u, false),
            100 * 180 * 180 + 12 * 18000 * 180
        );
        let long = Unknowns::timed(
            &kinds,
            None,
            &BTreeMap::new(),
            &strips[..1],
            timeline(1, 3000),
            &[],
        )
        .unwrap();
        let msg = long.check_covariance_size(false).unwrap_err().to_string();
        assert!(
            msg.contains("18000 unknowns") && msg.contains("a strip of 3000 knots"),
            "{msg}"
        );
        let two = names(&["strip_down", "strip_heading"]);
        let msg = Unknowns::timed(
            &two,
            None,
            &BTreeMap::new(),
            &strips,
            timeline(100, 20_000),
            &[],
        )
        .unwrap_err()
        .to_string();
        assert!(msg.contains("4000000 unknowns"), "{msg}");
    }

    /// Back to back, a strip's first gauss-markov knot follows the previous strip's last one
    /// over the turn; otherwise it takes the process prior alone.
    #[test]
    fn one_process_links_consecutive_strips() {
        let strips = names(&["L02", "L01"]);
        let kinds = names(&["strip_down", "strip_heading"]);
        let unknowns = |across| {
            let timeline = Timeline {
                model: CorrectionModel::GaussMarkov,
                knots: vec![vec![40.0, 45.0], vec![0.0, 5.0, 10.0]],
                tau: 20.0,
                across_strips: across,
                knot_residual: false,
            };
            Unknowns::timed(
                &kinds,
                None,
                &BTreeMap::new(),
                &strips,
                timeline,
                &[[0.05; 6]; 2],
            )
            .unwrap()
        };
        let u = unknowns(true);
        assert_eq!(u.timeline.previous(0), Some((1, 30.0)));
        assert_eq!(u.timeline.previous(1), None);
        let pseudo = u.pseudo_observations();
        // L02's first heading knot (column 1) after L01's last (column 4 + 2·2 + 1).
        let p = &pseudo[1];
        let rho = (-30.0f64 / 20.0).exp();
        assert_eq!(
            p.terms,
            vec![(1, 1.0), (u.strip_column(1, 2, 1).unwrap(), -rho)]
        );
        assert_eq!(p.terms[1].0, 9);
        assert!((p.sigma - 0.05 * (1.0 - rho * rho).sqrt()).abs() < 1e-15);
        // L01's first knot: the prior alone.
        let first = u.strip_column(1, 0, 0).unwrap();
        assert_eq!(pseudo[first].terms, vec![(first, 1.0)]);
        assert_eq!(
            unknowns(false).pseudo_observations()[1].terms,
            vec![(1, 1.0)]
        );
    }

    /// A fixed strip that names no strip of the set must not leave every strip free.
    #[test]
    fn a_fixed_strip_that_is_not_there_is_an_error() {
        let e = Unknowns::new(
            &names(&["strip_down"]),
            Some("L1"),
            &BTreeMap::new(),
            &names(&["L01", "L02"]),
        )
        .unwrap_err();
        assert!(
            e.to_string().contains("\"L1\" is none of") && e.to_string().contains("L01, L02"),
            "{e}"
        );
    }

    #[test]
    fn layout_calibration_then_free_strips() {
        let mut prior = BTreeMap::new();
        prior.insert("boresight_y".to_string(), 0.01);
        let u = Unknowns::new(
            &names(&["strip_down", "boresight_y", "scan_angle_offset"]),
            Some("L01"),
            &prior,
            &names(&["L01", "L02", "L03"]),
        )
        .unwrap();
        assert_eq!(u.calibration, vec![1, 4]); // scan_angle_offset, boresight_y
        assert_eq!(u.strip_base, vec![None, Some(2), Some(3)]);
        assert_eq!(u.len(), 4);
        assert_eq!(u.row_len(), 6);
        assert!((u.list[1].prior_sigma - 0.01f64.to_radians()).abs() < 1e-15);
        assert_eq!(u.list[2].key(), "down_m");
        assert_eq!(u.list[1].key(), "boresight_y_deg");
        assert_eq!(
            u.list[3].label(&names(&["L01", "L02", "L03"])),
            "L03.strip_down"
        );
    }

    #[test]
    fn empty_estimate_and_bad_prior_are_errors() {
        let s = names(&["L01"]);
        assert!(Unknowns::new(&[], None, &BTreeMap::new(), &s).is_err());
        let mut prior = BTreeMap::new();
        prior.insert("boresight_y".to_string(), -1.0);
        let e = Unknowns::new(&names(&["boresight_y"]), None, &prior, &s).unwrap_err();
        assert!(
            e.is_bad_input() && e.to_string().contains("boresight_y"),
            "{e}"
        );
    }
}
