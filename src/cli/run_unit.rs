//! `rigor run-unit`: one unit of work of a block (stage::units), for job arrays (SLURM) and
//! workers without Dask; or the block's plan of units.

use std::path::PathBuf;

use anyhow::Result;

use crate::project::Project;
use crate::stage::units::{Unit, plan, run_unit};

/// Run one unit of work of a block, or print the block's plan of units.
#[derive(clap::Args)]
#[command(
    after_help = "Examples:\n  rigor run-unit --plan block/project.toml > plan.json\n  echo '{\"unit\": \"georef\", \"project\": \"block/project.toml\", \"strip\": 0}' > u.json && rigor run-unit u.json\n\nThe plan is a list of waves: the units of a wave are independent (a job array), each wave needs the waves before it (a job dependency). Each unit prints what it did as one JSON line; run in order, the plan writes what `rigor planes`, `adjust`, `verify` and `report` write."
)]
pub struct Args {
    /// The unit as a JSON file (one of the plan's entries).
    #[arg(value_name = "UNIT.json", required_unless_present = "plan")]
    unit: Option<PathBuf>,
    /// Print the plan of this project's block as JSON instead.
    #[arg(long, value_name = "PROJECT", conflicts_with = "unit")]
    plan: Option<PathBuf>,
}

pub fn run(a: Args) -> Result<()> {
    if let Some(p) = &a.plan {
        let project = Project::load(p)?;
        let waves = plan(&project);
        println!("{}", serde_json::to_string_pretty(&waves)?);
        return Ok(());
    }
    let path = a.unit.expect("clap requires UNIT.json or --plan");
    let text = crate::io::input::read_text(&path, crate::io::input::JSON_CAP)?;
    let unit = Unit::from_json(&text, &path)?;
    let done = run_unit(&unit, &Lines)?;
    println!("{done}");
    Ok(())
}

/// A unit's messages on stderr: stdout carries its one JSON line.
struct Lines;

impl crate::stage::Reporter for Lines {
    fn message(&self, text: &str) {
        eprintln!("{text}");
    }
}
