//! Georeferencing: raw observations + trajectory + sensor → laser points (MODEL.md §3–5).
//!
//! [`cpu`] is the f64 reference kernel, [`output`] puts ECEF points into the user's CRS, and
//! [`twin`] is the f32 CPU twin of the GPU kernel, and
//! [`pipeline`] streams an observation file through both into a LAS/LAZ file in bounded memory,
//! and [`block`] runs it for every strip of a project.

pub mod arrays;
pub mod block;
pub mod cpu;
pub mod output;
pub mod pipeline;
pub mod precision_map;
pub mod representable;
pub mod twin;

pub use cpu::{GeorefPoint, georeference, georeference_par};
pub use pipeline::{GeorefJob, GeorefReport, run};
