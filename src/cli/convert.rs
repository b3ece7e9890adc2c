//! `rigor convert`: CSV observations to rigor's binary form (see [`crate::observations::convert`]).

use std::path::PathBuf;

use anyhow::Result;

use crate::io::paths::{check_distinct, check_extension};
use crate::observations::convert::to_binary;

/// Convert CSV observations to rigor's binary form, which every verb reads faster.
#[derive(clap::Args)]
#[command(
    after_help = "Example:\n  rigor convert --observations L01.csv -o L01.obs\n\nThe binary form holds the same records exactly (README \"Formats\"); georef, planes and adjust then read it without parsing text."
)]
pub struct Args {
    /// CSV observations (`time,range,scan_angle[,return_number,number_of_returns,intensity]`).
    #[arg(long, value_name = "FILE")]
    observations: PathBuf,
    /// The binary observation file to write (`.obs`).
    #[arg(short, long, value_name = "FILE")]
    output: PathBuf,
}

pub fn run(a: Args) -> Result<()> {
    check_extension("-o", &a.output, "rigor binary observations", &["obs"])?;
    check_distinct(&[("--observations", &a.observations)], &[("-o", &a.output)])?;
    let start = std::time::Instant::now();
    let count = super::progress::with_bar("convert", "records", |progress| {
        to_binary(&a.observations, &a.output, &|done| progress(done, done))
    })?;
    let secs = start.elapsed().as_secs_f64();
    println!(
        "{}: {count} records ({:.2} s, {:.2} M records/s)",
        a.output.display(),
        secs,
        count as f64 / secs.max(1e-9) / 1e6
    );
    Ok(())
}
