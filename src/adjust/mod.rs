//! The laser point block adjustment (ADJUSTMENT.md): planes as tie and control features, an
//! iterated Gauss-Helmert least-squares adjustment of calibration and per-strip corrections,
//! blunder rejection, and the determinability report.
//!
//! - [`tieset`]: planes.json's tie planes with each sampled point's raw observations.
//! - [`unknowns`]: which parameters are estimated, their order, priors and units.
//! - [`model`]: one point's condition and its linearisation.
//! - [`accumulate`]: normal-equation sums per (plane, strip).
//! - [`solve`]: plane elimination (Schur complement) and the faer solve.
//! - [`gauss_helmert`]: iterations, σ̂0, blunders.

pub mod accumulate;
pub mod gauss_helmert;
pub mod model;
pub mod report;
pub mod solve;
pub mod tieset;
pub mod unknowns;

pub use gauss_helmert::{Accumulator, CpuAccumulator, Settings, Solution, adjust};
pub use tieset::TieSet;
pub use unknowns::Unknowns;
