//! The pictures the CLI draws from results (the drawing itself is `report::plot`).

use std::path::Path;

use crate::report::plot::{Series, line_chart};
use crate::uncertainty::precision::{Plan, Precision};

/// σ east, north and up across the swath of a pre-analysis.
pub fn precision_swath(path: &Path, p: &Precision, plan: &Plan) -> crate::Result<()> {
    let series = |name: &str, f: fn(&crate::uncertainty::precision::SwathSample) -> f64| Series {
        name: name.to_string(),
        points: p.samples.iter().map(|s| (s.beam_angle_deg, f(s))).collect(),
    };
    line_chart(
        path,
        &format!(
            "Predicted 1σ across the swath: {:.0} m AGL, heading {:.1}°",
            plan.agl,
            plan.heading.to_degrees()
        ),
        "beam angle from nadir (°, positive = left of track)",
        "1σ (m)",
        &[
            series("σ east", |s| s.east),
            series("σ north", |s| s.north),
            series("σ up", |s| s.up),
        ],
    )
}
