//! rigor: rigorous georeferencing of airborne laser scanning observations, with per-point
//! uncertainty.
//!
//! The mathematics is fixed in `shared/spec/MODEL.md`; each module implements one concept of it.

pub mod adjust;
pub mod calibrate;
pub mod cancel;
pub mod cli;
pub mod crs;
pub mod delivered;
pub mod error;
pub mod frames;
pub mod georef;
pub mod gpu;
pub mod io;
pub mod limits;
pub mod observations;
pub mod planes;
pub mod project;
pub mod report;
pub mod sensor;
pub mod simulate;
pub mod stage;
pub mod trajectory;
pub mod uncertainty;
pub mod verify;

pub use error::{Error, Result};
