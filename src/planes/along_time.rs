//! The plane yield along each strip's time (issue 17 item 5): time-dependent strip corrections
//! are only as good as the tie planes near each knot in time, so planes.json and the diversity
//! report say, per strip and per window of GPS time, how many planar patches the extraction
//! found, how many of them became members of tie planes, and how many tie planes (and sampled
//! points) the adjustment gets there. A window without a tie plane is where a knot falls back
//! to its prior.

use serde::{Deserialize, Serialize};

use super::matching::TiePlane;

/// The default window (s): a few knots at the default spacing for τ of a minute.
pub const WINDOW_S: f64 = 10.0;

/// The most windows per strip: a strip whose times span longer gets wider windows.
pub const MAX_WINDOWS: usize = 1000;

/// One window of GPS time of one strip.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Window {
    /// GPS time (s), start inclusive, end exclusive.
    pub start: f64,
    pub end: f64,
    /// Patches whose points' mean time falls in the window.
    pub patches: usize,
    /// Of those, the ones in a tie plane.
    pub tied_patches: usize,
    /// Tie planes whose member of this strip has its mean time in the window.
    pub tie_planes: usize,
    /// Their sampled points (what the adjustment reads).
    pub tie_points: usize,
}

/// One strip's yield.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StripYield {
    /// Window width (s): [`WINDOW_S`], or wider for a strip longer than [`MAX_WINDOWS`] of them.
    pub window_s: f64,
    pub patches: usize,
    pub tied_patches: usize,
    pub tie_planes: usize,
    pub tie_points: usize,
    /// From the strip's first point's window to its last's; empty without times.
    pub windows: Vec<Window>,
}

impl StripYield {
    /// Windows the tie planes do not reach.
    pub fn empty_windows(&self) -> impl Iterator<Item = &Window> {
        self.windows.iter().filter(|w| w.tie_planes == 0)
    }
}

/// Per strip `s`: `patch_times[s][k]` the mean GPS time of patch k's points and
/// `patch_points[s][k]` their count, `spans[s]` the strip's GPS time span; `ties` the block's
/// tie planes (their members name their patches).
pub fn yield_along_time(
    patch_times: &[Vec<f64>],
    patch_points: &[Vec<usize>],
    spans: &[Option<(f64, f64)>],
    ties: &[TiePlane],
    window_s: f64,
) -> Vec<StripYield> {
    let strips = patch_times.len();
    let mut tied: Vec<Vec<bool>> = patch_times.iter().map(|t| vec![false; t.len()]).collect();
    // Per strip: (member time, sampled points) of each tie plane it is in.
    let mut members: Vec<Vec<(f64, usize)>> = vec![Vec::new(); strips];
    for t in ties {
        for m in &t.members {
            let (Some(times), Some(counts)) = (patch_times.get(m.strip), patch_points.get(m.strip))
            else {
                continue;
            };
            let (mut sum, mut n) = (0.0, 0usize);
            for &k in &m.patches {
                if let (Some(&time), Some(&c)) = (times.get(k), counts.get(k)) {
                    tied[m.strip][k] = true;
                    sum += time * c as f64;
                    n += c;
                }
            }
            if n > 0 {
                members[m.strip].push((sum / n as f64, m.sample.len()));
            }
        }
    }
    (0..strips)
        .map(|s| {
            let times = &patch_times[s];
            let mut y = StripYield {
                window_s,
                patches: times.len(),
                tied_patches: tied[s].iter().filter(|&&t| t).count(),
                tie_planes: members[s].len(),
                tie_points: members[s].iter().map(|m| m.1).sum(),
                windows: Vec::new(),
            };
            let Some((a, b)) = spans.get(s).copied().flatten() else {
                return y;
            };
            if !(a.is_finite() && b.is_finite() && b >= a && window_s > 0.0) {
                return y;
            }
            let w = window_s.max((b - a) / MAX_WINDOWS as f64 * 1.001);
            y.window_s = w;
            let first = (a / w).floor();
            let count = ((b / w).floor() - first) as usize + 1;
            let at = |t: f64| {
                let k = (t / w).floor() - first;
                (k >= 0.0 && (k as usize) < count).then_some(k as usize)
            };
            y.windows = (0..count)
                .map(|k| Window {
                    start: (first + k as f64) * w,
                    end: (first + k as f64 + 1.0) * w,
                    patches: 0,
                    tied_patches: 0,
                    tie_planes: 0,
                    tie_points: 0,
                })
                .collect();
            for (k, &t) in times.iter().enumerate() {
                if let Some(i) = at(t) {
                    y.windows[i].patches += 1;
                    y.windows[i].tied_patches += usize::from(tied[s][k]);
                }
            }
            for &(t, points) in &members[s] {
                if let Some(i) = at(t) {
                    y.windows[i].tie_planes += 1;
                    y.windows[i].tie_points += points;
                }
            }
            y
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planes::extract::PlaneFit;
    use crate::planes::matching::Member;

    fn fit() -> PlaneFit {
        PlaneFit {
            normal: [0.0, 0.0, 1.0],
            centroid: [0.0; 3],
            rms: 0.01,
            spread: 1.0,
            sigma_n: 0.0,
        }
    }

    fn member(strip: usize, patches: Vec<usize>, sample: usize) -> Member {
        Member {
            strip,
            patches,
            fit: fit(),
            point_count: 0,
            sample: (0..sample as u32).collect(),
        }
    }

    /// Two strips: strip 0 over 100–135 s with patches at 101, 104, 118 and 131 s, strip 1
    /// over 200–212 s. Tie plane A joins strip 0's patches at 101 s (300 points) and 118 s
    /// (100 points) with strip 1's at 205 s; tie plane B strip 0's at 131 s with strip 1's at
    /// 211 s. The windows' counts below are worked out by hand.
    #[test]
    fn windows_count_patches_and_tie_planes_by_time() {
        let times = vec![vec![101.0, 104.0, 118.0, 131.0], vec![205.0, 211.0]];
        let points = vec![vec![300, 50, 100, 80], vec![120, 90]];
        let spans = vec![Some((100.0, 135.0)), Some((200.0, 212.0))];
        let ties = vec![
            TiePlane {
                fit: fit(),
                members: vec![member(0, vec![0, 2], 40), member(1, vec![0], 30)],
                control: Vec::new(),
            },
            TiePlane {
                fit: fit(),
                members: vec![member(0, vec![3], 20), member(1, vec![1], 10)],
                control: Vec::new(),
            },
        ];
        let y = yield_along_time(&times, &points, &spans, &ties, 10.0);
        assert_eq!(y.len(), 2);
        let s0 = &y[0];
        assert_eq!(
            (s0.patches, s0.tied_patches, s0.tie_planes, s0.tie_points),
            (4, 3, 2, 60)
        );
        let starts: Vec<f64> = s0.windows.iter().map(|w| w.start).collect();
        assert_eq!(starts, vec![100.0, 110.0, 120.0, 130.0]);
        let rows: Vec<(usize, usize, usize, usize)> = s0
            .windows
            .iter()
            .map(|w| (w.patches, w.tied_patches, w.tie_planes, w.tie_points))
            .collect();
        // Tie plane A's member: (101·300 + 118·100) / 400 = 105.25 s.
        assert_eq!(
            rows,
            vec![(2, 1, 1, 40), (1, 1, 0, 0), (0, 0, 0, 0), (1, 1, 1, 20)]
        );
        assert_eq!(s0.empty_windows().count(), 2);
        let s1 = &y[1];
        assert_eq!(s1.windows.len(), 2);
        assert_eq!(s1.windows[0].tie_planes, 1);
        assert_eq!(s1.windows[1].tie_planes, 1);
        // A strip with absurd times gets at most MAX_WINDOWS windows.
        let wide = yield_along_time(&[vec![0.0]], &[vec![10]], &[Some((0.0, 1e9))], &[], 10.0);
        assert!(wide[0].windows.len() <= MAX_WINDOWS);
        assert!(wide[0].window_s > 1e6);
        // Without times: the totals only.
        let none = yield_along_time(&times, &points, &[None, None], &ties, 10.0);
        assert!(none[0].windows.is_empty());
        assert_eq!(none[0].tie_planes, 2);
    }
}
