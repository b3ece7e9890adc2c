//! The laser point block adjustment (ADJUSTMENT.md): planes as tie and control features, an
//! iterated Gauss-Helmert least-squares adjustment of calibration and per-strip corrections,
//! blunder rejection, and the determinability report.
//!
//! - [`tieset`]: planes.json's tie planes with each sampled point's raw observations.
//! - [`unknowns`]: which parameters are estimated, their order, priors and units.
//! - [`model`]: one point's condition and its linearisation.
//! - [`accumulate`]: normal-equation sums per (plane, strip).
//! - [`solve`]: plane elimination (Schur complement) and the faer solve; [`sparse`]: the
//!   sparse Cholesky factor and selected inverse for many strips and knots.
//! - [`gauss_helmert`]: iterations, σ̂0, blunders; [`partition`]: the points in partitions
//!   of the planes that the iterations talk to (one process or many machines).
//! - [`correlated`]: the covariance under time-correlated trajectory errors; [`covariance`]:
//!   the covariance as kept (whole, or per strip for the sparse solve).
//! - [`twin`], [`gpu`]: the accumulation as a GPU kernel (`shaders/accumulate.wgsl`) and its
//!   f32 CPU twin; [`synthetic`]: large synthetic tie sets for benchmarks.

pub mod accumulate;
pub mod correlated;
pub mod covariance;
pub mod gauss_helmert;
pub mod gpu;
pub mod model;
pub mod partition;
pub mod report;
pub mod solve;
pub mod sparse;
pub mod synthetic;
pub mod tieset;
pub mod timeline;
pub mod twin;
pub mod unknowns;

pub use gauss_helmert::{Accumulator, CpuAccumulator, Settings, Solution, adjust};
pub use gpu::GpuAccumulator;
pub use tieset::TieSet;
pub use twin::TwinAccumulator;
pub use unknowns::Unknowns;
