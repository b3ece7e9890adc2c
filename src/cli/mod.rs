//! The command line: one module per verb. `anyhow` lives only at this edge; exit code 2 for
//! bad input (including usage errors), 1 for internal failures.

mod adjust;
mod calibrate;
mod convert;
mod demo;
mod georef;
mod info;
mod planes;
mod plots;
mod precision;
mod progress;
mod report;
mod run_unit;
mod signals;
mod simulate;
mod tpu;
mod verify;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "rigor",
    version,
    about = "Rigorous georeferencing of airborne laser scanning, with per-point uncertainty",
    long_about = "rigor turns raw airborne laser scanning observations (trajectory, scanner records, sensor file) into a geometrically correct LAS/LAZ 1.4 point cloud.\n\nRun `rigor <verb> --help` for each verb's options and an example."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    Demo(demo::Args),
    Simulate(simulate::Args),
    Georef(georef::Args),
    Tpu(tpu::Args),
    Info(info::Args),
    Precision(precision::Args),
    Planes(planes::Args),
    Adjust(adjust::Args),
    Verify(verify::Args),
    Calibrate(calibrate::Args),
    Convert(convert::Args),
    Report(report::Args),
    RunUnit(run_unit::Args),
}

/// laz-rs panics on some corrupt LAZ chunks; the library turns that panic into a bad-input
/// error naming the file (`io::las::guarded_read`), which the command then prints, so the
/// panic's own message and backtrace are replaced by one line.
fn quiet_laz_panics() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| match info.location() {
        Some(at) if crate::io::las::panicked_in_laz(at) => {
            eprintln!("note: laz-rs failed at {at}")
        }
        _ => default(info),
    }));
}

/// Runs the CLI and maps errors to exit codes.
pub fn main() -> ExitCode {
    // Like other Unix tools, end quietly when the reader of stdout goes away (`| head`)
    // instead of panicking on the next write.
    #[cfg(unix)]
    // SAFETY: restoring the default disposition of SIGPIPE before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    signals::install();
    quiet_laz_panics();
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let _ = e.print();
            return ExitCode::from(if e.use_stderr() { 2 } else { 0 });
        }
    };
    // Every file the command writes is journaled: a failure or an interrupt puts the previous
    // files back and removes the new ones (io::journal).
    crate::io::journal::begin();
    let result = match cli.command {
        Command::Demo(a) => demo::run(a),
        Command::Simulate(a) => simulate::run(a),
        Command::Georef(a) => georef::run(a),
        Command::Tpu(a) => tpu::run(a),
        Command::Info(a) => info::run(a),
        Command::Precision(a) => precision::run(a),
        Command::Planes(a) => planes::run(a),
        Command::Adjust(a) => adjust::run(a),
        Command::Verify(a) => verify::run(a),
        Command::Calibrate(a) => calibrate::run(a),
        Command::Convert(a) => convert::run(a),
        Command::Report(a) => report::run(a),
        Command::RunUnit(a) => run_unit::run(a),
    };
    match result {
        Ok(()) => {
            crate::io::journal::commit();
            ExitCode::SUCCESS
        }
        Err(e) => {
            crate::io::journal::rollback();
            eprintln!("error: {}", message(&e));
            ExitCode::from(exit_code(&e))
        }
    }
}

/// The error and its causes, each text once: a rigor error already quotes its OS error (and
/// `{:#}` would repeat it), so a cause whose text is already said is left out.
fn message(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if !out.contains(&text) {
            if !out.is_empty() {
                out.push_str(": ");
            }
            out.push_str(&text);
        }
    }
    out
}

/// 2 when a rigor input error caused the failure, 1 otherwise.
fn exit_code(e: &anyhow::Error) -> u8 {
    match e.chain().find_map(|c| c.downcast_ref::<crate::Error>()) {
        Some(re) if !re.is_bad_input() => 1,
        Some(_) => 2,
        None => 1,
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn each_os_text_is_printed_once() {
        let os = std::io::Error::new(std::io::ErrorKind::NotFound, "No such file (os error 2)");
        let e = anyhow::Error::from(crate::Error::io("/x/s.out", os));
        assert_eq!(format!("{e:#}").matches("os error 2").count(), 2);
        assert_eq!(super::message(&e), "/x/s.out: No such file (os error 2)");
        let e = e.context("reading the trajectory");
        assert_eq!(
            super::message(&e),
            "reading the trajectory: /x/s.out: No such file (os error 2)"
        );
    }
}
