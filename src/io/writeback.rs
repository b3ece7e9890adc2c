//! A file that starts writing its dirty pages to disk as it grows, so that the `fsync` before
//! the atomic rename ([`super::atomic`]) finds little data left to write.
//!
//! A strip's LAS is tens of MB to GB. Written through the page cache and synced once at the end,
//! the whole file would wait for the disk at the last moment, with the cores idle; Linux's
//! `sync_file_range(SYNC_FILE_RANGE_WRITE)` queues the writeback as the file grows (every
//! 8 MB) without waiting for it. What stays is the device's cache flush: on the
//! development VM (ext4 on virtio, 700 MB/s) the final `fsync` of a 50 MB file takes 45–55 ms
//! even when every page was written beforehand. Elsewhere than Linux this is a plain file.

use std::fs::File;
use std::io::{Seek, SeekFrom, Write};

/// Bytes written between two writeback requests.
const KICK_BYTES: u64 = 8 << 20;

/// A `File` that queues its own writeback.
#[derive(Debug)]
pub struct Writeback {
    file: File,
    since_kick: u64,
}

impl Writeback {
    pub fn new(file: File) -> Writeback {
        Writeback {
            file,
            since_kick: 0,
        }
    }

    pub fn into_inner(self) -> File {
        self.file
    }

    fn count(&mut self, n: usize) {
        self.since_kick += n as u64;
        if self.since_kick >= KICK_BYTES {
            self.since_kick = 0;
            self.kick();
        }
    }

    /// Queues the writeback of every dirty page of the file, without waiting. Best effort: an
    /// error here changes nothing, the final `sync_all` reports real failures.
    #[cfg(target_os = "linux")]
    fn kick(&self) {
        use std::os::fd::AsRawFd;
        // SAFETY: a valid descriptor owned by `self.file`; offset 0 and length 0 mean the whole
        // file, and the call neither reads nor writes memory of ours.
        unsafe {
            libc::sync_file_range(self.file.as_raw_fd(), 0, 0, libc::SYNC_FILE_RANGE_WRITE);
        }
    }

    #[cfg(not(target_os = "linux"))]
    fn kick(&self) {}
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
            w.write_all(&block).unwrap(); // 12 MiB: one kick on the way
        }
        w.seek(SeekFrom::Start(1)).unwrap();
        w.write_all(b"xy").unwrap();
        let f = w.into_inner();
        f.sync_all().unwrap();
        let mut back = Vec::new();
        File::open(&path).unwrap().read_to_end(&mut back).unwrap();
        assert_eq!(back.len(), 4 * block.len());
        assert_eq!(&back[..4], &[0, b'x', b'y', 3]);
        assert_eq!(back[block.len() * 3 + 7], 7);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
