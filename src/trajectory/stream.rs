//! Streaming pieces shared by the readers and writers: fixed-size binary records, the time
//! window filter, and the write-to-temporary-then-rename writer.

use std::fs::File;
use std::io::{self, BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use super::TimeWindow;
use crate::{Error, Result};

/// Records of `N` little-endian f64 read one at a time, so memory stays flat for any file size.
pub(super) struct Records<const N: usize> {
    reader: BufReader<File>,
    path: PathBuf,
    buf: Vec<u8>,
    /// 0-based index of the next record to read.
    next: u64,
    count: u64,
}

impl<const N: usize> Records<N> {
    /// Opens `path` as records of `N` f64 (`kind` names the format in errors). With a window,
    /// starts at the last record before its start, found by binary search on the record times,
    /// so a strip of a long file costs a few seeks rather than a pass over the whole file.
    pub(super) fn open(path: &Path, kind: &str, window: Option<TimeWindow>) -> Result<Self> {
        let size = 8 * N as u64;
        let (mut file, len) = crate::io::input::open_regular(path, &format!("the {kind} file"))?;
        if len % size != 0 {
            return Err(Error::file(
                path,
                format!(
                    "size {len} bytes is not a multiple of the {size}-byte {kind} record \
                     ({N} little-endian f64): {} whole records and {} bytes left over; the file \
                     may be truncated (an interrupted copy or export) or not be a {kind} file",
                    len / size,
                    len % size
                ),
            ));
        }
        let count = len / size;
        let first = match window {
            Some(w) => {
                last_before(&mut file, count, size, w.start).map_err(|e| Error::io(path, e))?
            }
            None => 0,
        };
        file.seek(SeekFrom::Start(first * size))
            .map_err(|e| Error::io(path, e))?;
        Ok(Records {
            reader: BufReader::with_capacity(1 << 16, file),
            path: path.to_path_buf(),
            buf: vec![0; 8 * N],
            next: first,
            count,
        })
    }

    /// The next record and its 1-based number, or `None` at the end.
    pub(super) fn next_record(&mut self) -> Result<Option<(u64, [f64; N])>> {
        if self.next >= self.count {
            return Ok(None);
        }
        self.reader
            .read_exact(&mut self.buf)
            .map_err(|e| Error::io(&self.path, e))?;
        self.next += 1;
        let (chunks, _) = self.buf.as_chunks::<8>();
        let mut values = [0.0; N];
        for (v, c) in values.iter_mut().zip(chunks) {
            *v = f64::from_le_bytes(*c);
        }
        Ok(Some((self.next, values)))
    }
}

/// Index of the last record whose time (its first f64) is before `start`, or 0 when none is.
/// Falls back to 0 (a full pass, which then reports the bad record) on a NaN time.
fn last_before(file: &mut File, count: u64, size: u64, start: f64) -> io::Result<u64> {
    let (mut lo, mut hi) = (0, count);
    let mut bytes = [0u8; 8];
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        file.seek(SeekFrom::Start(mid * size))?;
        file.read_exact(&mut bytes)?;
        let t = f64::from_le_bytes(bytes);
        if t.is_nan() {
            return Ok(0);
        }
        if t < start {
            lo = mid + 1;
        } else {
            hi = mid;
        }
    }
    Ok(lo.saturating_sub(1))
}

/// Keeps, from a time-sorted stream, the items inside a window plus one either side of it.
pub(super) struct WindowFilter<T> {
    window: Option<TimeWindow>,
    before: Option<T>,
}

impl<T> WindowFilter<T> {
    /// Checks the window: start ≤ end, neither NaN.
    pub(super) fn new(window: Option<TimeWindow>) -> Result<Self> {
        if let Some(w) = window
            && (w.start.is_nan() || w.end.is_nan() || w.start > w.end)
        {
            return Err(Error::Usage(format!(
                "time window [{}, {}] s is empty or not a number: give start ≤ end, in the \
                 trajectory's time base",
                w.start, w.end
            )));
        }
        Ok(WindowFilter {
            window,
            before: None,
        })
    }

    /// Offers the item at `time` and hands what is kept to `keep`; false once the first item
    /// after the window's end has been kept, when reading can stop.
    pub(super) fn offer(&mut self, time: f64, item: T, mut keep: impl FnMut(T)) -> bool {
        match self.window {
            None => {
                keep(item);
                true
            }
            Some(w) if time < w.start => {
                self.before = Some(item);
                true
            }
            Some(w) => {
                if let Some(b) = self.before.take() {
                    keep(b);
                }
                keep(item);
                time <= w.end
            }
        }
    }

    /// At the end of the stream: keeps the last item before the window when nothing came after.
    pub(super) fn finish(self, keep: impl FnOnce(T)) {
        if let Some(b) = self.before {
            keep(b);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn window_keeps_one_epoch_either_side() {
        let times = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let run = |w: Option<TimeWindow>| {
            let mut f = WindowFilter::new(w).unwrap();
            let mut kept = Vec::new();
            for &t in &times {
                if !f.offer(t, t, |x| kept.push(x)) {
                    break;
                }
            }
            f.finish(|x| kept.push(x));
            kept
        };
        let w = |start, end| Some(TimeWindow { start, end });
        assert_eq!(run(None), times);
        assert_eq!(run(w(2.5, 3.5)), [2.0, 3.0, 4.0]);
        assert_eq!(run(w(2.0, 3.0)), [1.0, 2.0, 3.0, 4.0]);
        // Between two epochs: the two around it.
        assert_eq!(run(w(2.2, 2.4)), [2.0, 3.0]);
        // Outside: only the nearest epoch.
        assert_eq!(run(w(9.0, 10.0)), [6.0]);
        assert_eq!(run(w(-3.0, -2.0)), [0.0]);
        assert!(WindowFilter::<f64>::new(w(3.0, 2.0)).is_err());
        assert!(WindowFilter::<f64>::new(w(f64::NAN, 2.0)).is_err());
    }
}
