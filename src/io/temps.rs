//! The process's live temporary files: every one is created and renamed into place through
//! here, under one lock, so that an interrupt (`interrupted`) sees a consistent set, removes
//! them all and rolls the run's [`super::journal`] back before the process exits.
//!
//! Names are `.{target name}.{pid}-{n}.tmp` beside the target: hidden, unique per process and
//! call, and recognisable by [`super::stale`] after a SIGKILL.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};

use super::journal::Journal;
use crate::{Error, Result};

/// What the lock guards: the live temporaries, the folders already swept of stale ones, and
/// the run's journal while one is open.
pub(crate) struct State {
    live: Vec<PathBuf>,
    swept: Vec<PathBuf>,
    counter: u64,
    pub(crate) journal: Option<Journal>,
}

static STATE: Mutex<State> = Mutex::new(State {
    live: Vec::new(),
    swept: Vec::new(),
    counter: 0,
    journal: None,
});

/// The state, also after a panic elsewhere (the lists stay valid: each change is one push or
/// one removal).
pub(crate) fn lock() -> MutexGuard<'static, State> {
    STATE.lock().unwrap_or_else(|e| e.into_inner())
}

impl State {
    /// A fresh temporary name beside `target`.
    pub(crate) fn name(&mut self, target: &Path) -> PathBuf {
        let name = target
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        self.counter += 1;
        target.with_file_name(format!(
            ".{name}.{}-{}.tmp",
            std::process::id(),
            self.counter - 1
        ))
    }

    /// Removes stale temporaries of dead rigor processes from `dir`, once per process.
    fn sweep_once(&mut self, dir: &Path) {
        let key = dir.to_path_buf();
        if !self.swept.contains(&key) {
            super::stale::sweep(dir);
            self.swept.push(key);
        }
    }

    fn forget(&mut self, temp: &Path) {
        self.live.retain(|p| p != temp);
    }
}

/// The folder `target` is written into (`.` for a bare name).
fn folder(target: &Path) -> &Path {
    match target.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

/// Creates a new temporary file beside `target` (readable too when `read`), after sweeping
/// the folder of stale temporaries and noting `target` in the run's journal.
pub fn create(target: &Path, read: bool) -> Result<(PathBuf, File)> {
    if target.file_name().is_none() {
        return Err(Error::file(target, "is not a file name to write to"));
    }
    let mut s = lock();
    s.sweep_once(folder(target));
    let temp = s.name(target);
    if s.journal.as_ref().is_some_and(|j| j.wants(target)) {
        let backup = s.name(target);
        if let Some(j) = s.journal.as_mut() {
            j.note_file(target, backup)?;
        }
    }
    let file = std::fs::OpenOptions::new()
        .write(true)
        .read(read)
        .create_new(true)
        .open(&temp)
        .map_err(|e| Error::io(target, e))?;
    s.live.push(temp.clone());
    Ok((temp, file))
}

/// Renames the (closed and synced) temporary file onto `target`; when that fails the
/// temporary file is removed.
pub fn commit(temp: &Path, target: &Path) -> Result<()> {
    let mut s = lock();
    s.forget(temp);
    std::fs::rename(temp, target).map_err(|e| {
        let _ = std::fs::remove_file(temp);
        Error::io(target, e)
    })
}

/// Removes a temporary file that will not be committed.
pub fn discard(temp: &Path) {
    let mut s = lock();
    s.forget(temp);
    let _ = std::fs::remove_file(temp);
}

/// A temporary folder `.{name}.{pid}-{n}.tmp` in `parent` (after sweeping it of stale ones),
/// removed by `interrupted` or [`remove_folder`].
pub fn create_folder(parent: &Path, name: &str) -> Result<PathBuf> {
    let mut s = lock();
    s.sweep_once(parent);
    let dir = s.name(&parent.join(name));
    std::fs::create_dir(&dir).map_err(|e| Error::io(&dir, e))?;
    s.live.push(dir.clone());
    Ok(dir)
}

/// Removes a folder made by [`create_folder`] with everything in it.
pub fn remove_folder(dir: &Path) {
    let mut s = lock();
    s.forget(dir);
    let _ = std::fs::remove_dir_all(dir);
}

/// On SIGINT or SIGTERM: removes every live temporary and rolls the run's journal back. The
/// lock stays held until the process exits, so no other thread renames anything meanwhile.
pub(crate) fn interrupted() -> MutexGuard<'static, State> {
    let mut s = lock();
    for p in std::mem::take(&mut s.live) {
        if p.is_dir() {
            let _ = std::fs::remove_dir_all(&p);
        } else {
            let _ = std::fs::remove_file(&p);
        }
    }
    if let Some(j) = s.journal.take() {
        j.rollback();
    }
    s
}
