//! A file that syncs itself to disk as it grows, so that the `fsync` before the atomic rename
//! ([`super::atomic`]) finds little left to do.
//!
//! A strip's LAS is tens of MB to GB. Written through the page cache and synced once at the
//! end, the whole file (and the device's cache behind it) would wait for the disk at the last
//! moment, with the cores idle. So every 8 MB, when no sync is in flight, a helper thread
//! calls `fdatasync` on a duplicate of the descriptor while the writer goes on. Only a
//! descriptor sync helps: `sync_file_range(SYNC_FILE_RANGE_WRITE)` (the first version) queues
//! the pages but not the device's cache flush, and on the development VM (ext4 on virtio) the
//! final `fsync` of a 50 MB LAS still took ~60 ms after it, ~9 ms after rolling `fdatasync`s.
//!
//! A duplicate descriptor shares the open file's error state, so an error a helper's sync
//! reports would not be reported again by the final one: the helper keeps it, and
//! [`Writeback::finish`] returns it.

use std::fs::File;
use std::io::{Seek, SeekFrom, Write};
use std::thread::JoinHandle;

/// Bytes written between two sync requests.
const KICK_BYTES: u64 = 8 << 20;

/// A `File` that syncs its data in the background as it grows.
#[derive(Debug)]
pub struct Writeback {
    file: File,
    since_kick: u64,
    /// The sync in flight, if any.
    syncing: Option<JoinHandle<std::io::Result<()>>>,
    /// The first error a background sync met.
    failed: Option<std::io::Error>,
}

impl Writeback {
    pub fn new(file: File) -> Writeback {
        Writeback {
            file,
            since_kick: 0,
            syncing: None,
            failed: None,
        }
    }

    /// Waits for the sync in flight and returns the file, or the first error a background
    /// sync met (the data may not be on disk: the caller must not commit it).
    pub fn finish(mut self) -> std::io::Result<File> {
        self.reap();
        match self.failed.take() {
            Some(e) => Err(e),
            None => Ok(self.file),
        }
    }

    fn count(&mut self, n: usize) {
        self.since_kick += n as u64;
        if self.since_kick >= KICK_BYTES {
            self.since_kick = 0;
            self.kick();
        }
    }

    /// Starts a background `fdatasync` unless one is still running (the next kick after it
    /// ends covers what was written meanwhile).
    fn kick(&mut self) {
        if self.syncing.as_ref().is_some_and(|h| !h.is_finished()) {
            return;
        }
        self.reap();
        let Ok(clone) = self.file.try_clone() else {
            return; // no descriptor to spare: the final sync does it all
        };
        self.syncing = std::thread::Builder::new()
            .name("rigor-sync".into())
            .spawn(move || clone.sync_data())
            .ok();
    }

    /// Joins the sync in flight and keeps its error.
    fn reap(&mut self) {
        let Some(h) = self.syncing.take() else { return };
        let result = h
            .join()
            .unwrap_or_else(|_| Err(std::io::Error::other("the background sync panicked")));
        if let (Err(e), None) = (result, &self.failed) {
            self.failed = Some(e);
        }
    }
}

impl Write for Writeback {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.file.write(buf)?;
        self.count(n);
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.file.flush()
    }
}

impl Seek for Writeback {
    fn seek(&mut self, to: SeekFrom) -> std::io::Result<u64> {
        self.file.seek(to)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Read;

    #[test]
    fn writes_and_seeks_like_the_file() {
        let dir = std::env::temp_dir().join(format!("rigor-writeback-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("f.bin");
        let mut w = Writeback::new(File::create(&path).unwrap());
        let block: Vec<u8> = (0..=255u8).cycle().take(3 << 20).collect();
        for _ in 0..4 {
            w.write_all(&block).unwrap(); // 12 MiB: one background sync on the way
        }
        w.seek(SeekFrom::Start(1)).unwrap();
        w.write_all(b"xy").unwrap();
        let f = w.finish().unwrap();
        f.sync_all().unwrap();
        let mut back = Vec::new();
        File::open(&path).unwrap().read_to_end(&mut back).unwrap();
        assert_eq!(back.len(), 4 * block.len());
        assert_eq!(&back[..4], &[0, b'x', b'y', 3]);
        assert_eq!(back[block.len() * 3 + 7], 7);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A background sync's error reaches `finish` (the final sync would not see it again): a
    /// pipe takes writes but refuses `fdatasync` (EINVAL).
    #[cfg(target_os = "linux")]
    #[test]
    fn a_failed_background_sync_fails_finish() {
        use std::os::fd::FromRawFd;
        let mut fds = [0; 2];
        // SAFETY: `fds` has room for the two descriptors `pipe` writes.
        assert_eq!(unsafe { libc::pipe(fds.as_mut_ptr()) }, 0);
        // SAFETY: both descriptors were just opened and are owned by these files alone.
        let (mut read, write) = unsafe { (File::from_raw_fd(fds[0]), File::from_raw_fd(fds[1])) };
        let drain = std::thread::spawn(move || {
            let mut sink = Vec::new();
            read.read_to_end(&mut sink).map(|_| sink.len())
        });
        let mut w = Writeback::new(write);
        let block = vec![7u8; 1 << 20];
        for _ in 0..9 {
            w.write_all(&block).unwrap(); // past 8 MiB: one background sync
        }
        let e = w.finish().expect_err("the pipe's fdatasync fails");
        assert_eq!(e.raw_os_error(), Some(libc::EINVAL));
        assert_eq!(drain.join().unwrap().unwrap(), 9 << 20);
    }
}
