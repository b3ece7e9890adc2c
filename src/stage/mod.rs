//! The stage API: each verb's work as a library function over a [`Project`](crate::project::Project),
//! with plain parameters structs in and plain outcomes out.
//!
//! The command line (`cli/`), the Python package (`python/`) and the distributed engine
//! (`rigor.distributed`) all call these functions; none of them holds orchestration of its
//! own. A stage tells its caller what it does through a [`Reporter`]: the CLI prints lines and
//! draws progress bars, Python logs or stays silent.
//!
//! - [`simulate`]: a survey block with known truth; [`demo`]: the whole job on one.
//! - [`georef`]: every strip of a block georeferenced.
//! - [`planes`]: extract and match the tie planes of a block (`planes.json`).
//! - [`adjust`]: the block adjustment with all its outputs, and the pre-analysis.
//! - [`verify`]: verification before and after; [`report`]: the HTML report.
//! - [`calibrate`]: lab calibration of range and scan angle.
//! - [`units`]: the block as units of work for many processes (`rigor run-unit`, Dask).

pub mod adjust;
pub mod calibrate;
pub mod demo;
pub mod georef;
pub mod planes;
pub mod report;
pub mod simulate;
pub mod units;
pub mod verify;

/// Where a stage reports what it does.
pub trait Reporter: Sync {
    /// One line for the user (the CLI prints it on stdout).
    fn message(&self, text: &str);
    /// A warning (the CLI prints it on stderr).
    fn warning(&self, text: &str) {
        self.message(&format!("warning: {text}"));
    }
    /// Progress of the piece of work `task`: `done` of `total` `unit`s.
    fn progress(&self, _task: &str, _unit: &str, _done: u64, _total: u64) {}
    /// `task` ended (its progress display can go).
    fn finish(&self, _task: &str) {}
}

/// A reporter that keeps everything to itself.
pub struct Silent;

impl Reporter for Silent {
    fn message(&self, _text: &str) {}
}

/// Runs `work` as `task`, handing it a (done, total) callback that reports to `reporter`.
pub fn with_progress<T>(
    reporter: &dyn Reporter,
    task: &str,
    unit: &str,
    work: impl FnOnce(&(dyn Fn(u64, u64) + Sync)) -> T,
) -> T {
    let out = work(&|done, total| reporter.progress(task, unit, done, total));
    reporter.finish(task);
    out
}

/// Runs `work` as one journaled run, as the CLI runs a command: its outputs stay together
/// when it succeeds, and are rolled back (previous files restored, new ones removed) when it
/// fails. The journal is the process's, so runs in one process take turns.
pub fn journaled<T>(work: impl FnOnce() -> crate::Result<T>) -> crate::Result<T> {
    static TURN: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _turn = TURN.lock().unwrap_or_else(|e| e.into_inner());
    crate::io::journal::begin();
    let out = std::panic::catch_unwind(std::panic::AssertUnwindSafe(work));
    match out {
        Ok(Ok(v)) => {
            crate::io::journal::commit();
            Ok(v)
        }
        Ok(Err(e)) => {
            crate::io::journal::rollback();
            Err(e)
        }
        Err(panic) => {
            crate::io::journal::rollback();
            std::panic::resume_unwind(panic)
        }
    }
}
