//! Free disk space, checked before a run that knows how much it will write, so that a full disk
//! is said at the start, naming the folder and both amounts, and not minutes later as an
//! `ENOSPC` on whichever file was open (the run's temporaries are removed either way).
//!
//! `statvfs(3)` through `libc` (already a dependency for the signal handling): `fs2` and
//! `sysinfo` offer the same call behind a much larger API.

use std::path::Path;

use crate::{Error, Result};

/// Bytes available to this (unprivileged) user on the file system holding `dir`, or None where
/// the system cannot say (then nothing is checked).
pub fn available_bytes(dir: &Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt;
    let path = std::ffi::CString::new(dir.as_os_str().as_bytes()).ok()?;
    let mut s: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: `path` is NUL-terminated and `s` a valid statvfs to fill.
    if unsafe { libc::statvfs(path.as_ptr(), &mut s) } != 0 {
        return None;
    }
    Some((s.f_bavail as u64).saturating_mul(s.f_frsize as u64))
}

/// Refuses a run that will write at least `needed` bytes into `dir` (a lower bound: what the
/// run cannot do without) when fewer are available there; `what` says what they are for. A
/// folder still to be made is judged by its nearest existing parent.
pub fn ensure_room(dir: &Path, needed: u64, what: &str) -> Result<()> {
    let existing = dir.ancestors().find(|d| d.is_dir()).unwrap_or(dir);
    match available_bytes(existing) {
        Some(free) => check_room(dir, needed, free, what),
        None => Ok(()),
    }
}

fn check_room(dir: &Path, needed: u64, free: u64, what: &str) -> Result<()> {
    if needed <= free {
        return Ok(());
    }
    Err(Error::file(
        dir,
        format!(
            "{what} need at least {} but the disk holding this folder has {} free: free some space, or write elsewhere",
            size(needed),
            size(free)
        ),
    ))
}

/// A byte count for people: MB below a GB, else GB.
fn size(bytes: u64) -> String {
    if bytes < 1_000_000_000 {
        format!("{:.1} MB", bytes as f64 / 1e6)
    } else {
        format!("{:.2} GB", bytes as f64 / 1e9)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_folder_has_free_space_and_one_still_to_be_made_its_parents() {
        let dir = tempfile::tempdir().unwrap();
        assert!(available_bytes(dir.path()).is_some_and(|b| b > 0));
        assert_eq!(available_bytes(&dir.path().join("missing")), None);
        assert!(ensure_room(dir.path(), 1, "one byte").is_ok());
        // A folder still to be made: its parent's disk.
        let e = ensure_room(&dir.path().join("a/b"), u64::MAX, "everything").unwrap_err();
        assert!(e.to_string().contains("a/b"), "{e}");
    }

    #[test]
    fn too_little_room_is_bad_input_naming_the_folder_and_both_amounts() {
        let dir = Path::new("/data/out");
        assert!(check_room(dir, 10, 10, "ten bytes").is_ok());
        let e = check_room(
            dir,
            2_500_000_000,
            734_000_000,
            "the simulated block's files",
        )
        .unwrap_err();
        assert!(e.is_bad_input());
        let text = e.to_string();
        assert!(text.contains("/data/out"), "{text}");
        assert!(text.contains("2.50 GB"), "{text}");
        assert!(text.contains("734.0 MB free"), "{text}");
        assert!(text.contains("the simulated block's files need"), "{text}");
        // The machine's own disk cannot hold u64::MAX bytes.
        let here = tempfile::tempdir().unwrap();
        assert!(ensure_room(here.path(), u64::MAX, "everything").is_err());
    }
}
