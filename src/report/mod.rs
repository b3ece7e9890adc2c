//! Reports for the surveyor: the pictures (and, later, the tables) that show what a run did
//! and how good its points are.
//!
//! - [`plot`]: line charts, raster maps with colour bars and histograms, written as PNG with
//!   an embedded font, so they render the same on any machine (no system fonts needed).
//! - [`html`]: the block report, one self-contained HTML page with every table and picture.
//! - [`pictures`]: the lists of pictures each verb made, so the report shows only those.

pub mod html;
pub mod pictures;
pub mod plot;
