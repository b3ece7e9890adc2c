//! Matching a delivered strip's GPS times to its trajectory's time base (FORMATS.md "Delivered
//! points").
//!
//! A LAS file stores GPS week seconds or, with global encoding bit 0, adjusted standard GPS time
//! (GPS seconds since 1980-01-06 minus 10⁹). Trajectories come in week seconds (SBET), standard
//! or adjusted standard GPS time (some CSV exports). Two times of the same instant then differ
//! by a known constant plus a whole number of weeks when either side counts week seconds. The
//! week is found from the data: of all times t + c + k·week, the one nearest the trajectory's
//! middle, taken per point, so a strip across the Sunday rollover (LAS week seconds restarting
//! at 0 while the SBET runs past 604 800 s, or the other way round) maps onto one trajectory.
//! `--gps-week` fixes the week instead, for a trajectory longer than half a week.

use std::fmt;

/// Seconds in a GPS week.
pub const WEEK_S: f64 = 604_800.0;
/// Adjusted standard GPS time = standard GPS time − this (LAS 1.4).
pub const ADJUSTED_OFFSET_S: f64 = 1e9;

/// How a file counts GPS time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimeBase {
    /// Seconds since the start of the GPS week (may run past one week within a file).
    WeekSeconds,
    /// Standard GPS time minus 10⁹ s (LAS global encoding bit 0).
    AdjustedStandard,
    /// Seconds since 1980-01-06 00:00 UTC (GPS epoch).
    Standard,
}

impl fmt::Display for TimeBase {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            TimeBase::WeekSeconds => "GPS week seconds",
            TimeBase::AdjustedStandard => "adjusted standard GPS time",
            TimeBase::Standard => "standard GPS time",
        })
    }
}

impl TimeBase {
    /// A LAS file's time base from its global encoding (bit 0 set: adjusted standard).
    pub fn of_las(adjusted_standard: bool) -> TimeBase {
        if adjusted_standard {
            TimeBase::AdjustedStandard
        } else {
            TimeBase::WeekSeconds
        }
    }

    /// A trajectory's time base from its span: week seconds up to two weeks' worth, standard
    /// GPS time beyond 10⁹ s (after September 2011), adjusted standard in between. Standard
    /// times of 2002–2011 would read as adjusted; the overlap check then refuses them.
    pub fn of_trajectory(start: f64, end: f64) -> TimeBase {
        if end <= 2.0 * WEEK_S && start >= -WEEK_S {
            TimeBase::WeekSeconds
        } else if start >= ADJUSTED_OFFSET_S {
            TimeBase::Standard
        } else {
            TimeBase::AdjustedStandard
        }
    }

    /// The constant that turns this base into standard GPS time, when it is one.
    fn to_standard(self) -> Option<f64> {
        match self {
            TimeBase::WeekSeconds => None,
            TimeBase::AdjustedStandard => Some(ADJUSTED_OFFSET_S),
            TimeBase::Standard => Some(0.0),
        }
    }
}

/// Maps a strip's times onto its trajectory's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimeMatch {
    pub strip: TimeBase,
    pub trajectory: TimeBase,
    /// t_trajectory = t_strip + offset (+ k·week when `free_week`).
    offset: f64,
    /// Either side counts week seconds and no week was given: the week is chosen per point.
    free_week: bool,
    /// The trajectory's middle time, which the free week aims at.
    middle: f64,
}

impl TimeMatch {
    /// `gps_week`: the week of whichever side counts week seconds (both, if both do: then it
    /// is ignored, as they share it).
    pub fn new(
        strip: TimeBase,
        trajectory: TimeBase,
        trajectory_span: (f64, f64),
        gps_week: Option<u32>,
    ) -> TimeMatch {
        let middle = 0.5 * (trajectory_span.0 + trajectory_span.1);
        let week = gps_week.map(|w| f64::from(w) * WEEK_S);
        let (offset, free_week) = match (strip.to_standard(), trajectory.to_standard()) {
            (Some(s), Some(t)) => (s - t, false),
            (None, None) => (0.0, true),
            (None, Some(t)) => match week {
                Some(w) => (w - t, false),
                None => (-t, true),
            },
            (Some(s), None) => match week {
                Some(w) => (s - w, false),
                None => (s, true),
            },
        };
        TimeMatch {
            strip,
            trajectory,
            offset,
            free_week,
            middle,
        }
    }

    /// The strip time `t` in the trajectory's base.
    #[inline]
    pub fn to_trajectory(&self, t: f64) -> f64 {
        let u = t + self.offset;
        if self.free_week {
            u + ((self.middle - u) / WEEK_S).round() * WEEK_S
        } else {
            u
        }
    }

    /// Whether the week is inferred from the data (not given and not implied).
    pub fn week_inferred(&self) -> bool {
        self.free_week
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 2026-12-18 12:00 GPS: week 2450, Friday.
    const WEEK: u32 = 2450;
    const SECONDS_OF_WEEK: f64 = 5.0 * 86_400.0 + 12.0 * 3600.0;

    fn standard() -> f64 {
        f64::from(WEEK) * WEEK_S + SECONDS_OF_WEEK
    }

    #[test]
    fn bases_are_read_from_the_spans() {
        assert_eq!(
            TimeBase::of_trajectory(SECONDS_OF_WEEK, SECONDS_OF_WEEK + 3600.0),
            TimeBase::WeekSeconds
        );
        // An SBET that runs past the Sunday rollover keeps counting.
        assert_eq!(
            TimeBase::of_trajectory(600_000.0, 612_000.0),
            TimeBase::WeekSeconds
        );
        let s = standard();
        assert_eq!(TimeBase::of_trajectory(s, s + 10.0), TimeBase::Standard);
        let a = s - ADJUSTED_OFFSET_S;
        assert_eq!(
            TimeBase::of_trajectory(a, a + 10.0),
            TimeBase::AdjustedStandard
        );
        assert_eq!(TimeBase::of_las(true), TimeBase::AdjustedStandard);
        assert_eq!(TimeBase::of_las(false), TimeBase::WeekSeconds);
    }

    #[test]
    fn adjusted_standard_strip_finds_the_week_of_a_week_seconds_trajectory() {
        let span = (SECONDS_OF_WEEK - 600.0, SECONDS_OF_WEEK + 600.0);
        let m = TimeMatch::new(
            TimeBase::AdjustedStandard,
            TimeBase::WeekSeconds,
            span,
            None,
        );
        assert!(m.week_inferred());
        let t_las = standard() - ADJUSTED_OFFSET_S + 12.25;
        assert!((m.to_trajectory(t_las) - (SECONDS_OF_WEEK + 12.25)).abs() < 1e-6);
        // The same with the week given.
        let g = TimeMatch::new(
            TimeBase::AdjustedStandard,
            TimeBase::WeekSeconds,
            span,
            Some(WEEK),
        );
        assert!((g.to_trajectory(t_las) - (SECONDS_OF_WEEK + 12.25)).abs() < 1e-6);
    }

    #[test]
    fn the_sunday_rollover_maps_onto_one_trajectory() {
        // SBET from Saturday 23:50 to Sunday 00:10, counting on past 604 800 s.
        let span = (WEEK_S - 600.0, WEEK_S + 600.0);
        // LAS in adjusted standard time: continuous across the rollover.
        let m = TimeMatch::new(
            TimeBase::AdjustedStandard,
            TimeBase::WeekSeconds,
            span,
            None,
        );
        let start_of_next = f64::from(WEEK + 1) * WEEK_S - ADJUSTED_OFFSET_S;
        for d in [-300.0, -0.5, 0.0, 0.5, 300.0] {
            let got = m.to_trajectory(start_of_next + d);
            assert!((got - (WEEK_S + d)).abs() < 1e-6, "{d}: {got}");
        }
        // LAS in week seconds restarting at 0 on Sunday.
        let w = TimeMatch::new(TimeBase::WeekSeconds, TimeBase::WeekSeconds, span, None);
        assert!((w.to_trajectory(WEEK_S - 300.0) - (WEEK_S - 300.0)).abs() < 1e-9);
        assert!((w.to_trajectory(300.0) - (WEEK_S + 300.0)).abs() < 1e-9);
        // A trajectory restarting at 0 and a LAS that counts on.
        let span0 = (-600.0, 600.0);
        let z = TimeMatch::new(TimeBase::WeekSeconds, TimeBase::WeekSeconds, span0, None);
        assert!((z.to_trajectory(WEEK_S + 300.0) - 300.0).abs() < 1e-9);
    }

    #[test]
    fn week_seconds_strip_against_a_standard_time_trajectory() {
        let s = standard();
        let span = (s - 600.0, s + 600.0);
        let m = TimeMatch::new(TimeBase::WeekSeconds, TimeBase::Standard, span, None);
        assert!((m.to_trajectory(SECONDS_OF_WEEK + 1.5) - (s + 1.5)).abs() < 1e-6);
        let g = TimeMatch::new(TimeBase::WeekSeconds, TimeBase::Standard, span, Some(WEEK));
        assert!((g.to_trajectory(SECONDS_OF_WEEK + 1.5) - (s + 1.5)).abs() < 1e-6);
        // A wrong week given is taken as given: the overlap check catches it.
        let bad = TimeMatch::new(
            TimeBase::WeekSeconds,
            TimeBase::Standard,
            span,
            Some(WEEK - 1),
        );
        assert!((bad.to_trajectory(SECONDS_OF_WEEK) - (s - WEEK_S)).abs() < 1e-6);
        // Same bases: identity.
        let id = TimeMatch::new(
            TimeBase::AdjustedStandard,
            TimeBase::AdjustedStandard,
            span,
            None,
        );
        assert_eq!(id.to_trajectory(12345.5), 12345.5);
    }
}
