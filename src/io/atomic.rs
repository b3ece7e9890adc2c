//! Atomic output: write to a temporary file beside the target, rename it into place when
//! complete. A failure or a panic in between leaves no partial file and the target untouched.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use super::temps;
use crate::{Error, Result};

/// A file being written; it appears under its final name only on [`AtomicFile::commit`].
pub struct AtomicFile {
    target: PathBuf,
    temp: PathBuf,
    writer: Option<BufWriter<File>>,
}

impl AtomicFile {
    /// Creates the temporary file beside `target`.
    pub fn create(target: &Path) -> Result<AtomicFile> {
        let (temp, file) = temps::create(target, false)?;
        Ok(AtomicFile {
            target: target.to_path_buf(),
            temp,
            writer: Some(BufWriter::with_capacity(1 << 20, file)),
        })
    }

    /// The final path.
    pub fn target(&self) -> &Path {
        &self.target
    }

    /// The buffered writer of the temporary file.
    pub fn writer(&mut self) -> &mut BufWriter<File> {
        self.writer.as_mut().expect("writer present until commit")
    }

    /// Flushes, syncs and renames into place; on failure the temporary file is removed.
    pub fn commit(mut self) -> Result<()> {
        let writer = self.writer.take().expect("writer present until commit");
        let synced = writer
            .into_inner()
            .map_err(|e| e.into_error())
            .and_then(|file| file.sync_all());
        if let Err(e) = synced {
            temps::discard(&self.temp);
            return Err(Error::io(&self.target, e));
        }
        temps::commit(&self.temp, &self.target)
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.writer().write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.writer().flush()
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.writer.take().is_some() {
            temps::discard(&self.temp);
        }
    }
}

/// A temporary path beside a target for writers that need to own their file (the LAS/LAZ
/// writer seeks back to its header): removed when dropped, unless [`TempPath::commit`] renamed
/// it into place.
pub struct TempPath {
    target: PathBuf,
    temp: Option<PathBuf>,
}

impl TempPath {
    pub fn new(target: &Path) -> Result<TempPath> {
        if target.file_name().is_none() {
            return Err(Error::file(target, "is not a file name to write to"));
        }
        Ok(TempPath {
            target: target.to_path_buf(),
            temp: None,
        })
    }

    /// Creates the temporary file (never an existing one), readable too.
    pub fn create(&mut self) -> Result<File> {
        if self.temp.is_some() {
            return Err(Error::Internal(format!(
                "temporary file of {} created twice",
                self.target.display()
            )));
        }
        let (temp, file) = temps::create(&self.target, true)?;
        self.temp = Some(temp);
        Ok(file)
    }

    pub fn target(&self) -> &Path {
        &self.target
    }

    /// Renames the (closed and synced) temporary file into place.
    pub fn commit(mut self) -> Result<()> {
        match self.temp.take() {
            Some(t) => temps::commit(&t, &self.target),
            None => Err(Error::Internal(format!(
                "{}: committed before it was written",
                self.target.display()
            ))),
        }
    }
}

impl Drop for TempPath {
    fn drop(&mut self) {
        if let Some(t) = self.temp.take() {
            temps::discard(&t);
        }
    }
}

/// Writes `path` atomically through `body`; on any error nothing is left behind.
pub fn write_with(
    path: &Path,
    body: impl FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
) -> Result<()> {
    let mut file = AtomicFile::create(path)?;
    body(file.writer()).map_err(|e| Error::io(path, e))?;
    file.commit()
}

/// Writes `bytes` to `path` atomically.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_with(path, |w| w.write_all(bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commit_renames_and_drop_removes() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("a.txt");
        {
            let mut f = AtomicFile::create(&target).unwrap();
            f.write_all(b"partial").unwrap();
            assert!(!target.exists());
        }
        assert!(!target.exists());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
        write_atomic(&target, b"whole").unwrap();
        assert_eq!(std::fs::read(&target).unwrap(), b"whole");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn failed_write_leaves_neither_target_nor_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.bin");
        std::fs::write(&path, b"old").unwrap();
        let err = write_with(&path, |w| {
            w.write_all(b"new, half")?;
            Err(std::io::Error::other("disk full"))
        })
        .unwrap_err();
        assert!(err.to_string().contains("disk full"));
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn failed_rename_onto_a_folder_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let folder = dir.path().join("planes");
        std::fs::create_dir(&folder).unwrap();
        std::fs::write(folder.join("inside"), b"x").unwrap();
        assert!(write_atomic(&folder, &[7; 100_000]).is_err());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        assert!(folder.join("inside").is_file());
    }
}
