//! The pose at a pulse time (MODEL.md §4): position linearly in time (in ECEF, and the geodetic
//! coordinates alongside), angles linearly, never extrapolated.
//!
//! This is a hot path (tens of millions of pulses per second), so the work is moved to a table
//! built once per strip: one entry per interval between epochs holding its start epoch (ECEF,
//! angles, their sines and cosines) and the change to the next epoch. A pose is then a handful
//! of multiply-adds. Pulses arrive nearly time-sorted, so a cursor finds the interval: the
//! current one, then a few forward or one back, then a binary search.
//!
//! Sines and cosines come from angle addition, sin(aᵢ + δ) = sin aᵢ cos δ + cos aᵢ sin δ with
//! δ = u·(aᵢ₊₁ − aᵢ), and Taylor polynomials for sin δ and cos δ − 1 while |δ| ≤ 0.1 rad
//! (always so at 50–1000 Hz), of one to five terms as the interval's largest step needs; this
//! equals `sin_cos` of the interpolated angle to f64 precision (truncation below 3e-17).
//! Angle changes between epochs are taken the short way round, so even a trajectory whose angles
//! are not unwrapped interpolates correctly across 0°/360° (and longitude across ±180°).

use std::array::from_fn;
use std::f64::consts::TAU;
use std::sync::Arc;

use super::Trajectory;
use crate::frames::geodetic_to_ecef;

/// The trajectory's state at one time. Angles are interpolated from the stored (unwrapped)
/// values, so roll, pitch and heading may lie outside their usual ranges by whole turns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// ECEF position of the trajectory reference point (m).
    pub ecef: [f64; 3],
    pub lat: f64,
    pub lon: f64,
    /// Ellipsoidal height (m).
    pub height: f64,
    pub roll: f64,
    pub pitch: f64,
    /// True heading.
    pub heading: f64,
    /// sin of [lat, lon, roll, pitch, heading].
    pub sin: [f64; 5],
    /// cos of [lat, lon, roll, pitch, heading].
    pub cos: [f64; 5],
}

/// How many intervals the cursor steps forward before it searches instead.
const STEPS: usize = 4;

/// One interval [t0, t1) of the table: its start epoch and the change to the next one.
#[derive(Debug, Clone, Copy)]
struct Node {
    t0: f64,
    t1: f64,
    inv_dt: f64,
    ecef: [f64; 3],
    d_ecef: [f64; 3],
    height: f64,
    d_height: f64,
    /// [lat, lon, roll, pitch, heading] at t0, and their change to t1 (the short way round).
    angle: [f64; 5],
    d_angle: [f64; 5],
    sin: [f64; 5],
    cos: [f64; 5],
    order: Order,
}

impl Node {
    /// The pose at `t`, linear between t0 and t1.
    #[inline(always)]
    fn at(&self, t: f64) -> Pose {
        let u = (t - self.t0) * self.inv_dt;
        let delta: [f64; 5] = from_fn(|k| u * self.d_angle[k]);
        let angle: [f64; 5] = from_fn(|k| self.angle[k] + delta[k]);
        let (sin, cos) = match self.order {
            // Latitude and longitude move far less per epoch than the attitude: shorter forms.
            Order::Tiny => self.add_to_start(&delta, |k, d| {
                if k < 2 {
                    sin_cosm1_geodetic(d)
                } else {
                    sin_cosm1_tiny(d)
                }
            }),
            Order::Small => self.add_to_start(&delta, |_, d| sin_cosm1_small(d)),
            Order::Large => {
                let sc = angle.map(f64::sin_cos);
                (from_fn(|k| sc[k].0), from_fn(|k| sc[k].1))
            }
        };
        Pose {
            ecef: [
                self.ecef[0] + u * self.d_ecef[0],
                self.ecef[1] + u * self.d_ecef[1],
                self.ecef[2] + u * self.d_ecef[2],
            ],
            lat: angle[0],
            lon: angle[1],
            height: self.height + u * self.d_height,
            roll: angle[2],
            pitch: angle[3],
            heading: angle[4],
            sin,
            cos,
        }
    }

    /// sin and cos of (start angle + δ) by angle addition, with `small` giving sin δ and
    /// cos δ − 1 for angle k: sin(a + δ) = sin a + (sin a·(cos δ − 1) + cos a·sin δ), and cos
    /// alike. The correction is small, so the sum rounds about like a single operation.
    #[inline(always)]
    fn add_to_start(
        &self,
        delta: &[f64; 5],
        small: impl Fn(usize, f64) -> (f64, f64),
    ) -> ([f64; 5], [f64; 5]) {
        let mut sin = [0.0; 5];
        let mut cos = [0.0; 5];
        for k in 0..5 {
            let (s, cm1) = small(k, delta[k]);
            sin[k] = self.sin[k] + (self.sin[k] * cm1 + self.cos[k] * s);
            cos[k] = self.cos[k] + (self.cos[k] * cm1 - self.sin[k] * s);
        }
        (sin, cos)
    }
}

/// How an interval computes sines and cosines, by its largest angle step |Δa| (rad).
#[derive(Debug, Clone, Copy, PartialEq)]
enum Order {
    /// |Δa| ≤ 1e-3 for the attitude and ≤ 5e-6 for latitude and longitude (the usual case at
    /// 100 Hz and more): polynomials of one or two terms.
    Tiny,
    /// |Δa| ≤ 0.1: five-term polynomials.
    Small,
    /// Larger steps, or non-finite ones: `sin_cos` of the interpolated angle.
    Large,
}

impl Order {
    fn of(d_angle: &[f64; 5]) -> Order {
        let max = d_angle.iter().fold(0.0f64, |m, d| m.max(d.abs()));
        let geodetic = d_angle[0].abs().max(d_angle[1].abs());
        if d_angle.iter().any(|d| d.is_nan()) {
            Order::Large
        } else if max <= 1e-3 && geodetic <= 5e-6 {
            Order::Tiny
        } else if max <= 0.1 {
            Order::Small
        } else {
            Order::Large
        }
    }
}

/// sin δ and cos δ − 1 for |δ| ≤ 5e-6; the first omitted terms, δ³/3! and δ⁴/4!, stay below
/// 3e-17.
#[inline(always)]
fn sin_cosm1_geodetic(d: f64) -> (f64, f64) {
    (d, -0.5 * (d * d))
}

/// sin δ and cos δ − 1 for |δ| ≤ 1e-3; the first omitted terms, δ⁵/5! and δ⁶/6!, stay below
/// 1e-17.
#[inline(always)]
fn sin_cosm1_tiny(d: f64) -> (f64, f64) {
    let d2 = d * d;
    (d + d * d2 * (-1.0 / 6.0), d2 * (-0.5 + d2 * (1.0 / 24.0)))
}

/// sin δ and cos δ − 1 for |δ| ≤ 0.1; the first omitted terms, δ¹¹/11! and δ¹⁰/10!, stay
/// below 3e-17.
#[inline(always)]
fn sin_cosm1_small(d: f64) -> (f64, f64) {
    let d2 = d * d;
    let s = d + d
        * d2
        * (-1.0 / 6.0 + d2 * (1.0 / 120.0 + d2 * (-1.0 / 5040.0 + d2 * (1.0 / 362_880.0))));
    let cm1 = d2 * (-0.5 + d2 * (1.0 / 24.0 + d2 * (-1.0 / 720.0 + d2 * (1.0 / 40_320.0))));
    (s, cm1)
}

/// `d` moved by whole turns into [−π, π]: the short way round.
fn short_way(d: f64) -> f64 {
    d - TAU * (d / TAU).round()
}

/// The per-strip table, shared by all clones of an interpolator.
#[derive(Debug)]
struct Tables {
    nodes: Vec<Node>,
    /// First and last epoch time; NaN with fewer than 2 epochs, so every pose is `None`.
    start: f64,
    end: f64,
}

impl Tables {
    fn new(t: &Trajectory) -> Tables {
        // Columns of a hand-built trajectory may differ in length: use what they share.
        let n = t.common_len();
        if n < 2 {
            return Tables {
                nodes: Vec::new(),
                start: f64::NAN,
                end: f64::NAN,
            };
        }
        let epoch = |i: usize| {
            let angle = [t.lat[i], t.lon[i], t.roll[i], t.pitch[i], t.heading[i]];
            let x = geodetic_to_ecef(t.lat[i], t.lon[i], t.height[i]);
            let sc = angle.map(f64::sin_cos);
            (angle, [x.x, x.y, x.z], sc.map(|v| v.0), sc.map(|v| v.1))
        };
        let mut nodes = Vec::with_capacity(n - 1);
        let mut this = epoch(0);
        for i in 0..n - 1 {
            let next = epoch(i + 1);
            let (angle, ecef, sin, cos) = this;
            let d_angle = from_fn(|k| short_way(next.0[k] - angle[k]));
            nodes.push(Node {
                t0: t.time[i],
                t1: t.time[i + 1],
                inv_dt: 1.0 / (t.time[i + 1] - t.time[i]),
                ecef,
                d_ecef: from_fn(|k| next.1[k] - ecef[k]),
                height: t.height[i],
                d_height: t.height[i + 1] - t.height[i],
                angle,
                d_angle,
                sin,
                cos,
                order: Order::of(&d_angle),
            });
            this = next;
        }
        Tables {
            nodes,
            start: t.time[0],
            end: t.time[n - 1],
        }
    }
}

/// Index j of the interval that holds `t` among `count` intervals with increasing starts
/// `start_of(j)`: start_of(j) ≤ t < start_of(j + 1), clamped to [0, count − 1]. Tries `hint`,
/// a few intervals forward and one back before a binary search.
#[inline]
fn seek(count: usize, start_of: impl Fn(usize) -> f64, hint: usize, t: f64) -> usize {
    let Some(last) = count.checked_sub(1) else {
        return 0;
    };
    let hint = hint.min(last);
    if start_of(hint) <= t {
        for j in hint..=(hint + STEPS).min(last) {
            if j == last || t < start_of(j + 1) {
                return j;
            }
        }
    } else if hint > 0 && start_of(hint - 1) <= t {
        return hint - 1;
    }
    let (mut lo, mut hi) = (0, count);
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        if start_of(mid) <= t {
            lo = mid + 1;
        } else {
            hi = mid;
        }
    }
    lo.saturating_sub(1)
}

/// Interpolates poses and accuracies of one trajectory at pulse times. Cheap to clone (the
/// tables are shared); each clone keeps its own cursor, so give each worker its own clone.
#[derive(Debug, Clone)]
pub struct Interpolator<'a> {
    trajectory: &'a Trajectory,
    tables: Arc<Tables>,
    cursor: usize,
    sigma_cursor: usize,
}

impl<'a> Interpolator<'a> {
    /// Builds the tables, O(epochs): about 250 bytes per epoch, so load long trajectories with
    /// a [`TimeWindow`](super::TimeWindow) per strip.
    pub fn new(trajectory: &'a Trajectory) -> Self {
        Interpolator {
            trajectory,
            tables: Arc::new(Tables::new(trajectory)),
            cursor: 0,
            sigma_cursor: 0,
        }
    }

    /// The trajectory this interpolates.
    pub fn trajectory(&self) -> &'a Trajectory {
        self.trajectory
    }

    /// The pose at `t`, or `None` outside [first, last epoch time] (never extrapolated) and
    /// for NaN.
    #[inline(always)]
    pub fn pose(&mut self, t: f64) -> Option<Pose> {
        if let Some(node) = self.tables.nodes.get(self.cursor)
            && t >= node.t0
            && t < node.t1
        {
            return Some(node.at(t));
        }
        self.pose_elsewhere(t)
    }

    /// [`pose`](Self::pose) when `t` is not in the cursor's interval: moves the cursor.
    #[inline(never)]
    fn pose_elsewhere(&mut self, t: f64) -> Option<Pose> {
        let tables = &*self.tables;
        if !(t >= tables.start && t <= tables.end) {
            return None;
        }
        let nodes = &tables.nodes;
        self.cursor = seek(nodes.len(), |j| nodes[j].t0, self.cursor, t);
        nodes.get(self.cursor).map(|node| node.at(t))
    }

    /// 1σ [north, east, down (m), roll, pitch, heading (rad)] at `t`: linear between accuracy
    /// epochs, the nearest epoch's beyond its ends; `None` when the trajectory has no accuracy
    /// (then the sensor file's defaults apply) and for NaN.
    pub fn sigma(&mut self, t: f64) -> Option<[f64; 6]> {
        let acc = self.trajectory.accuracy.as_ref()?;
        let n = acc
            .time
            .len()
            .min(acc.position.len())
            .min(acc.attitude.len());
        if n == 0 || t.is_nan() {
            return None;
        }
        let value = |i: usize| {
            let ([n, e, d], [r, p, h]) = (acc.position[i], acc.attitude[i]);
            [n, e, d, r, p, h]
        };
        if n == 1 || t <= acc.time[0] {
            return Some(value(0));
        }
        if t >= acc.time[n - 1] {
            return Some(value(n - 1));
        }
        let i = seek(n - 1, |j| acc.time[j], self.sigma_cursor, t);
        self.sigma_cursor = i;
        let u = (t - acc.time[i]) / (acc.time[i + 1] - acc.time[i]);
        let (a, b) = (value(i), value(i + 1));
        Some(from_fn(|k| a[k] + u * (b[k] - a[k])))
    }
}

#[cfg(test)]
mod tests {
    use super::super::{Accuracy, csv};
    use super::*;
    use std::time::Instant;

    /// A flight at `hz` and 70 m/s near 45°N 9°E, climbing 3 m/s, in a 3°/s turn through
    /// north (heading 340° → 20° and on), banked; angles unwrapped.
    fn flight(hz: f64, seconds: f64) -> Trajectory {
        let n = (seconds * hz) as usize + 1;
        let (speed, rate) = (70.0, 3f64.to_radians());
        let mut t = Trajectory::default();
        let (mut lat, mut lon) = (45f64.to_radians(), 9f64.to_radians());
        for i in 0..n {
            let time = 400_000.0 + i as f64 / hz;
            let heading = 340f64.to_radians() + rate * (i as f64 / hz);
            t.time.push(time);
            t.lat.push(lat);
            t.lon.push(lon);
            t.height.push(1200.0 + 3.0 * i as f64 / hz);
            t.roll.push(0.3 + 0.01 * (i as f64 / hz).sin());
            t.pitch.push(0.02 - 0.005 * (i as f64 / hz).cos());
            t.heading.push(heading);
            let (n_radius, m_radius) = crate::frames::radii_of_curvature(lat);
            lat += speed * heading.cos() / hz / m_radius;
            lon += speed * heading.sin() / hz / (n_radius * lat.cos());
        }
        t
    }

    /// Linear interpolation done the plain way: the reference the fast path must match.
    fn direct(t: &Trajectory, time: f64) -> ([f64; 5], [f64; 5], [f64; 5], [f64; 3], f64) {
        let i = t
            .time
            .partition_point(|&x| x <= time)
            .saturating_sub(1)
            .min(t.len() - 2);
        let u = (time - t.time[i]) / (t.time[i + 1] - t.time[i]);
        let lerp = |c: &[f64]| c[i] + u * (c[i + 1] - c[i]);
        let angle = [
            lerp(&t.lat),
            lerp(&t.lon),
            lerp(&t.roll),
            lerp(&t.pitch),
            lerp(&t.heading),
        ];
        let a = geodetic_to_ecef(t.lat[i], t.lon[i], t.height[i]);
        let b = geodetic_to_ecef(t.lat[i + 1], t.lon[i + 1], t.height[i + 1]);
        let ecef = from_fn(|k| a[k] + u * (b[k] - a[k]));
        (
            angle,
            angle.map(f64::sin),
            angle.map(f64::cos),
            ecef,
            lerp(&t.height),
        )
    }

    fn assert_matches_direct(t: &Trajectory, ip: &mut Interpolator, time: f64) {
        let p = ip.pose(time).unwrap_or_else(|| panic!("no pose at {time}"));
        let (angle, sin, cos, ecef, height) = direct(t, time);
        let got = [p.lat, p.lon, p.roll, p.pitch, p.heading];
        for k in 0..5 {
            assert!((got[k] - angle[k]).abs() <= 1e-15, "angle {k} at {time}");
            assert!((p.sin[k] - sin[k]).abs() <= 1e-15, "sin {k} at {time}");
            assert!((p.cos[k] - cos[k]).abs() <= 1e-15, "cos {k} at {time}");
        }
        for (got, want) in p.ecef.iter().zip(ecef) {
            assert!((got - want).abs() < 1e-8, "ecef at {time}");
        }
        assert!((p.height - height).abs() < 1e-9);
    }

    #[test]
    fn poses_equal_direct_interpolation_at_epochs_between_and_at_the_ends() {
        let t = flight(200.0, 20.0);
        // The turn passes through north: the unwrapped heading crosses 2π.
        assert!(t.heading[0] < TAU && *t.heading.last().unwrap() > TAU);
        let mut ip = t.interpolator();
        let (t0, t1) = t.span();
        for &time in &t.time {
            assert_matches_direct(&t, &mut ip, time);
        }
        let mut x = 0.123_456_789_f64;
        for _ in 0..20_000 {
            x = (x * 3.9 * (1.0 - x)).clamp(1e-9, 1.0 - 1e-9); // logistic map: scattered, revisits
            assert_matches_direct(&t, &mut ip, t0 + x * (t1 - t0));
        }
        assert_matches_direct(&t, &mut ip, t0);
        assert_matches_direct(&t, &mut ip, t1);
        let exact = ip.pose(t.time[7]).unwrap();
        assert_eq!((exact.lat, exact.heading), (t.lat[7], t.heading[7]));
        assert_eq!(exact.sin[4], t.heading[7].sin());
        for outside in [t0.next_down(), t1.next_up(), t0 - 1.0, t1 + 1e6, f64::NAN] {
            assert!(ip.pose(outside).is_none(), "{outside}");
        }
        // 20 Hz (angle steps over 1e-3 rad: five-term polynomials) agrees too.
        let t = flight(20.0, 20.0);
        let mut ip = t.interpolator();
        for i in 0..4000 {
            assert_matches_direct(&t, &mut ip, t.time[0] + 0.004_999 * i as f64);
        }
        // Large angle steps (1 Hz, fast rotation) take the sin_cos path and agree too.
        let mut coarse = flight(1.0, 20.0);
        coarse
            .roll
            .iter_mut()
            .enumerate()
            .for_each(|(i, r)| *r += 0.4 * i as f64);
        let mut ip = coarse.interpolator();
        for i in 0..200 {
            assert_matches_direct(&coarse, &mut ip, coarse.time[0] + 0.0937 * i as f64);
        }
    }

    #[test]
    fn polynomials_are_exact_to_f64_within_their_ranges() {
        type SinCosm1 = fn(f64) -> (f64, f64);
        let cases: [(SinCosm1, f64); 3] = [
            (sin_cosm1_geodetic, 5e-6),
            (sin_cosm1_tiny, 1e-3),
            (sin_cosm1_small, 0.1),
        ];
        for (f, max) in cases {
            for i in -1000..=1000 {
                let d = max * i as f64 / 1000.0;
                let (s, cm1) = f(d);
                // cos δ − 1 = −2 sin²(δ/2), without cancellation.
                let exact_cm1 = -2.0 * (d / 2.0).sin().powi(2);
                assert!((s - d.sin()).abs() < 1e-16, "sin {d}");
                assert!((cm1 - exact_cm1).abs() < 1e-16, "cos {d}");
            }
        }
    }

    #[test]
    fn heading_from_359_9_to_0_1_degrees_passes_through_north() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("wrap.csv");
        std::fs::write(
            &path,
            "time,latitude,longitude,height,roll,pitch,heading\n\
             0,45,179.9999,1000,0,0,359.9\n\
             1,45,-179.9999,1000,0,0,0.1\n",
        )
        .unwrap();
        let unwrapped = csv::read(&path, None).unwrap();
        // Also as stored raw, not unwrapped: the interpolator goes the short way by itself.
        let mut raw = unwrapped.clone();
        raw.heading = vec![359.9f64.to_radians(), 0.1f64.to_radians()];
        for t in [&unwrapped, &raw] {
            let mut ip = t.interpolator();
            let p = ip.pose(0.5).unwrap();
            assert!(p.sin[4].abs() < 1e-15 && (p.cos[4] - 1.0).abs() < 1e-15);
            // Longitude crosses the antimeridian the short way too.
            assert!((p.sin[1]).abs() < 1e-15 && (p.cos[1] + 1.0).abs() < 1e-15);
            let q = ip.pose(0.25).unwrap();
            let h = q.heading.to_degrees().rem_euclid(360.0);
            assert!((h - 359.95).abs() < 1e-9, "{h}");
            assert!((q.sin[4] - (-0.05f64).to_radians().sin()).abs() < 1e-15);
        }
    }

    #[test]
    fn ecef_interpolation_stays_within_a_tenth_of_a_millimetre_of_the_geodetic_path() {
        let t = flight(200.0, 10.0);
        let mut ip = t.interpolator();
        let (t0, t1) = t.span();
        let mut worst: f64 = 0.0;
        for i in 0..=100_000 {
            let p = ip.pose(t0 + (t1 - t0) * i as f64 / 100_000.0).unwrap();
            let x = geodetic_to_ecef(p.lat, p.lon, p.height);
            worst = worst.max(
                (0..3)
                    .map(|k| (x[k] - p.ecef[k]).powi(2))
                    .sum::<f64>()
                    .sqrt(),
            );
        }
        assert!(worst < 1e-4, "{worst} m");
    }

    #[test]
    fn the_cursor_gives_the_same_pose_in_any_query_order() {
        let t = flight(200.0, 30.0);
        let (t0, t1) = t.span();
        let times: Vec<f64> = (0..5000)
            .map(|i| t0 + (t1 - t0) * i as f64 / 4999.0)
            .collect();
        let mut sorted = t.interpolator();
        let expected: Vec<Pose> = times.iter().map(|&x| sorted.pose(x).unwrap()).collect();
        // Backward steps, small jumps, big jumps, and fresh clones sharing the table.
        let mut ip = sorted.clone();
        let mut order: Vec<usize> = (0..5000).rev().collect();
        order.extend((0..5000).map(|i| (i * 7919) % 5000));
        order.extend((0..4999).flat_map(|i| [i + 1, i]));
        for i in order {
            assert_eq!(ip.pose(times[i]).unwrap(), expected[i]);
        }
    }

    #[test]
    fn degenerate_trajectories_give_no_pose_and_do_not_panic() {
        let mut t = Trajectory::default();
        assert!(t.interpolator().pose(0.0).is_none());
        t.time = vec![1.0];
        t.lat = vec![0.1];
        t.lon = vec![0.1];
        t.height = vec![0.0];
        t.roll = vec![0.0];
        t.pitch = vec![0.0];
        t.heading = vec![0.0];
        assert!(t.interpolator().pose(1.0).is_none());
        t.time.push(2.0); // other columns shorter: ignored
        assert!(t.interpolator().pose(1.5).is_none());
        assert!(t.interpolator().sigma(1.5).is_none());
        t.accuracy = Some(Accuracy::default());
        assert!(t.interpolator().sigma(1.5).is_none());
    }

    #[test]
    fn sigma_is_linear_between_accuracy_epochs_and_nearest_beyond() {
        let mut t = flight(10.0, 10.0);
        t.accuracy = Some(Accuracy {
            time: vec![400_002.0, 400_004.0, 400_008.0],
            position: vec![[0.1, 0.2, 0.3], [0.3, 0.2, 0.1], [0.3, 0.2, 0.5]],
            attitude: vec![[1e-4, 2e-4, 3e-4], [1e-4, 2e-4, 5e-4], [1e-4, 2e-4, 5e-4]],
        });
        let mut ip = t.interpolator();
        let close = |a: [f64; 6], b: [f64; 6]| (0..6).all(|k| (a[k] - b[k]).abs() < 1e-15);
        assert!(close(
            ip.sigma(400_000.0).unwrap(),
            [0.1, 0.2, 0.3, 1e-4, 2e-4, 3e-4]
        ));
        assert!(close(
            ip.sigma(400_003.0).unwrap(),
            [0.2, 0.2, 0.2, 1e-4, 2e-4, 4e-4]
        ));
        assert!(close(
            ip.sigma(400_007.0).unwrap(),
            [0.3, 0.2, 0.4, 1e-4, 2e-4, 5e-4]
        ));
        assert!(close(
            ip.sigma(400_002.5).unwrap(),
            [0.15, 0.2, 0.25, 1e-4, 2e-4, 3.5e-4]
        ));
        assert!(close(
            ip.sigma(1e9).unwrap(),
            [0.3, 0.2, 0.5, 1e-4, 2e-4, 5e-4]
        ));
        assert!(ip.sigma(f64::NAN).is_none());
        t.accuracy = None;
        assert!(t.interpolator().sigma(400_003.0).is_none());
    }

    proptest::proptest! {
        /// Hand-built trajectories (any values, columns of any lengths, unsorted times) never
        /// make the interpolator panic, and a pose is never given outside the time span.
        #[test]
        fn any_trajectory_and_query_never_panic(
            columns in proptest::collection::vec(
                proptest::collection::vec(proptest::num::f64::ANY, 0..6), 7),
            sigma_times in proptest::collection::vec(proptest::num::f64::ANY, 0..4),
            queries in proptest::collection::vec(proptest::num::f64::ANY, 0..12),
        ) {
            let c = |k: usize| columns[k].clone();
            let t = Trajectory {
                time: c(0), lat: c(1), lon: c(2), height: c(3), roll: c(4), pitch: c(5),
                heading: c(6),
                accuracy: Some(Accuracy {
                    position: sigma_times.iter().map(|&x| [x; 3]).collect(),
                    attitude: vec![[1e-4; 3]; sigma_times.len().saturating_sub(1)],
                    time: sigma_times,
                }),
            };
            // The epochs the interpolator uses: as many as every column has.
            let n = columns.iter().map(Vec::len).min().unwrap_or(0);
            let used = &t.time[..n];
            let mut ip = t.interpolator();
            for q in queries.iter().chain(&t.time) {
                if ip.clone().pose(*q).and(ip.pose(*q)).is_some() {
                    proptest::prop_assert!(used.iter().any(|&x| x <= *q));
                    proptest::prop_assert!(used.iter().any(|&x| x >= *q));
                }
                let _ = ip.sigma(*q);
            }
        }
    }

    /// `cargo test --release -- --ignored --nocapture pose_throughput`
    #[test]
    #[ignore = "timing; run in release with --nocapture"]
    fn pose_throughput() {
        // 200 Hz epochs, 400 kHz pulses: 10 M pulses span 25 s.
        let t = flight(200.0, 26.0);
        let t0 = t.time[0] + 0.25;
        let n = 10_000_000;
        let mut ip = t.interpolator();
        let mut best = f64::INFINITY;
        let mut checksum = 0.0;
        for _ in 0..5 {
            let start = Instant::now();
            let mut sum = 0.0;
            for i in 0..n {
                let p = ip.pose(t0 + i as f64 * 2.5e-6).unwrap();
                // Every field feeds the sum, so none can be skipped; the sum is a tree, so it
                // adds little to the loop's critical path.
                let [s0, s1, s2, s3, s4] = p.sin;
                let [c0, c1, c2, c3, c4] = p.cos;
                let [x, y, z] = p.ecef;
                sum += (((x + y) + (z + p.height)) + ((p.lat + p.lon) + (p.roll + p.pitch)))
                    + (((s0 + s1) + (s2 + s3)) + ((c0 + c1) + (c2 + c3)))
                    + ((s4 + c4) + p.heading);
            }
            best = best.min(start.elapsed().as_secs_f64());
            checksum = std::hint::black_box(sum);
        }
        println!(
            "pose: {:.1} M poses/s single-threaded ({n} time-sorted queries, best of 5; \
             checksum {checksum:.6e})",
            n as f64 / best / 1e6
        );
    }
}
