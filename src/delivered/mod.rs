//! Delivered strips (FORMATS.md "Delivered points"): finished LAS/LAZ points with GPS time,
//! turned back into the observations they were computed from (MODEL.md §8), so that their
//! covariance, the block adjustment and adjusted points follow exactly as for raw records.
//!
//! [`recover`](mod@recover) is the inverse model, [`timebase`] matches the strip's GPS times to the
//! trajectory's, [`source`] recovers a strip's points with the checks they share and streams
//! them as raw observations, [`along_track`] summarises the recovered ψ, [`extra_bytes`] lays
//! out a rewrite's extra bytes, and [`tpu`] streams a strip through all of them into a LAS/LAZ
//! file with σ (`rigor tpu`), or adjusted (`rigor adjust` on a block of delivered strips).

pub mod along_track;
pub mod extra_bytes;
pub mod recover;
pub mod source;
pub mod timebase;
pub mod tpu;

pub use recover::recover;
pub use source::{DeliveredReader, Recovery, StripReader};
pub use timebase::{TimeBase, TimeMatch};
pub use tpu::{TpuJob, TpuReport};
