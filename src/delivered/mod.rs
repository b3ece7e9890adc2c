//! Delivered strips (FORMATS.md "Delivered points"): finished LAS/LAZ points with GPS time,
//! turned back into the observations they were computed from (MODEL.md §8), so that their
//! covariance, the block adjustment and adjusted points follow exactly as for raw records.
//!
//! [`recover`] is the inverse model, [`timebase`] matches the strip's GPS times to the
//! trajectory's, [`along_track`] summarises the recovered ψ, [`extra_bytes`] lays out a
//! rewrite's extra bytes, and [`tpu`] streams a strip through all of them into a LAS/LAZ file
//! with σ.

pub mod along_track;
pub mod extra_bytes;
pub mod recover;
pub mod timebase;
pub mod tpu;

pub use recover::recover;
pub use timebase::{TimeBase, TimeMatch};
pub use tpu::{TpuJob, TpuReport};
