//! File formats the pipeline writes and reads back: LAS/LAZ point clouds, plus the shared
//! atomic-write and CSV helpers of every reader and writer.

pub mod atomic;
pub mod csv;
pub mod disk;
pub mod input;
pub mod journal;
pub mod las;
pub mod las_bounds;
pub mod laz_chunks;
pub mod laz_records;
pub mod paths;
pub mod stale;
pub mod temps;
pub mod writeback;
