//! The run's journal, so that a command's outputs are committed together or not at all: every
//! file it writes is noted when its temporary file is created, the previous file kept aside
//! under a temporary name (a hard link: the file stays in place meanwhile), and every folder it
//! creates is noted too. A run that fails or is interrupted rolls back (previous files renamed
//! back, new files and new, empty folders removed); a run that succeeds drops the backups.

use std::path::{Path, PathBuf};

use super::temps::lock;
use crate::{Error, Result};

/// The outputs of the run so far.
#[derive(Default)]
pub(crate) struct Journal {
    files: Vec<Noted>,
    dirs: Vec<PathBuf>,
    /// Only outputs under this folder (unit tests, which share the process).
    root: Option<PathBuf>,
}

struct Noted {
    target: PathBuf,
    /// The previous file, kept aside; `None` when the run creates the target.
    backup: Option<PathBuf>,
}

impl Journal {
    /// Whether `target` is an output still to note.
    pub(crate) fn wants(&self, target: &Path) -> bool {
        self.root.as_ref().is_none_or(|r| target.starts_with(r))
            && !self.files.iter().any(|f| f.target == target)
    }

    /// Notes `target` before its first write in this run, keeping a previous file as `backup`.
    pub(crate) fn note_file(&mut self, target: &Path, backup: PathBuf) -> Result<()> {
        let backup = match std::fs::symlink_metadata(target) {
            Ok(m) if !m.is_dir() => {
                std::fs::hard_link(target, &backup)
                    .or_else(|_| std::fs::copy(target, &backup).map(|_| ()))
                    .map_err(|e| Error::io(target, e))?;
                Some(backup)
            }
            _ => None,
        };
        self.files.push(Noted {
            target: target.to_path_buf(),
            backup,
        });
        Ok(())
    }

    /// Back to the state before the run: the last write undone first.
    pub(crate) fn rollback(self) {
        for f in self.files.into_iter().rev() {
            match f.backup {
                Some(b) => {
                    let _ = std::fs::rename(&b, &f.target);
                    // Not replaced yet, the target is the backup's own file, and a rename
                    // between two links of one file does nothing: the backup must go.
                    let _ = std::fs::remove_file(&b);
                }
                None => {
                    let _ = std::fs::remove_file(&f.target);
                }
            }
        }
        for d in self.dirs.into_iter().rev() {
            // Only when empty: whatever else is in it is not this run's.
            let _ = std::fs::remove_dir(&d);
        }
    }

    fn commit(self) {
        for b in self.files.into_iter().filter_map(|f| f.backup) {
            let _ = std::fs::remove_file(b);
        }
    }
}

/// Opens the journal of this run (the CLI does, around each command).
pub fn begin() {
    lock().journal = Some(Journal::default());
}

/// The run succeeded: its outputs stay, the previous files go. Under the lock: an interrupt
/// meanwhile waits for the last backup to go (it found the journal gone and left the
/// remaining backups behind before).
pub fn commit() {
    let mut s = lock();
    if let Some(j) = s.journal.take() {
        j.commit();
    }
}

/// The run failed: back to the previous state.
pub fn rollback() {
    let mut s = lock();
    if let Some(j) = s.journal.take() {
        j.rollback();
    }
}

/// `std::fs::create_dir_all`, noting in the journal the folders it created.
pub fn create_dir_all(dir: &Path) -> Result<()> {
    let mut s = lock();
    let mut missing = Vec::new();
    let mut p = Some(dir);
    while let Some(d) = p {
        if d.as_os_str().is_empty() || d.exists() {
            break;
        }
        missing.push(d.to_path_buf());
        p = d.parent();
    }
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    if let Some(j) = s.journal.as_mut() {
        let root = j.root.clone();
        j.dirs.extend(
            missing
                .into_iter()
                .rev()
                .filter(|d| root.as_ref().is_none_or(|r| d.starts_with(r))),
        );
    }
    Ok(())
}

/// A journal of the outputs under `root` only.
#[cfg(test)]
pub(crate) fn begin_under(root: &Path) {
    lock().journal = Some(Journal {
        root: Some(root.to_path_buf()),
        ..Journal::default()
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::atomic::write_atomic;

    /// One test for the process-wide journal (tests run in parallel threads).
    #[test]
    fn rollback_restores_previous_files_and_removes_new_ones() {
        let dir = tempfile::tempdir().unwrap();
        let old = dir.path().join("a.txt");
        std::fs::write(&old, b"previous").unwrap();
        let sub = dir.path().join("new/deeper");
        let untouched = dir.path().join("u.txt");
        std::fs::write(&untouched, b"kept").unwrap();
        begin_under(dir.path());
        // Noted (its backup made) but never replaced: the run stops first.
        let pending = crate::io::atomic::AtomicFile::create(&untouched).unwrap();
        drop(pending);
        write_atomic(&old, b"first").unwrap();
        write_atomic(&old, b"second").unwrap();
        create_dir_all(&sub).unwrap();
        write_atomic(&sub.join("b.txt"), b"new").unwrap();
        assert_eq!(std::fs::read(&old).unwrap(), b"second");
        rollback();
        assert_eq!(std::fs::read(&old).unwrap(), b"previous");
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        let mut names = names;
        names.sort();
        assert_eq!(names, ["a.txt", "u.txt"].map(std::ffi::OsString::from));
        assert_eq!(std::fs::read(&untouched).unwrap(), b"kept");

        begin_under(dir.path());
        write_atomic(&old, b"third").unwrap();
        write_atomic(&dir.path().join("c.txt"), b"new").unwrap();
        commit();
        assert_eq!(std::fs::read(&old).unwrap(), b"third");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 3);
    }
}
