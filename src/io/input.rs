//! Opening inputs so that reading them is bounded whatever they are: every reader checks the
//! counts it finds against the file's size, so a directory, a pipe or a device (which have no
//! size) is refused as a binary input, and text is read with a hard cap.

use std::fs::File;
use std::io::Read;
use std::path::Path;

use crate::{Error, Result};

/// Cap on a configuration text (sensor, project, simulation TOML): far above any real one.
pub const TEXT_CAP: u64 = 16 << 20;

/// Cap on a JSON file rigor wrote itself (planes.json, adjustment.json): room for millions of
/// planes.
pub const JSON_CAP: u64 = 512 << 20;

/// Opens `path` as a regular file and returns it with its size. A directory, a pipe or a
/// device is refused: `what` names the input expected, e.g. "an SBET trajectory".
pub fn open_regular(path: &Path, what: &str) -> Result<(File, u64)> {
    // Looked at before opening: opening a FIFO waits for a writer, perhaps forever.
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    if meta.is_dir() {
        return Err(Error::file(path, format!("is a directory, not {what}")));
    }
    if !meta.is_file() {
        return Err(Error::file(
            path,
            format!(
                "is not a regular file (a pipe or a device): {what} is checked against its size \
                 before it is read; copy it to a file first"
            ),
        ));
    }
    let file = File::open(path).map_err(|e| Error::io(path, e))?;
    // The size of what was opened (the name may have been replaced in between).
    let meta = file.metadata().map_err(|e| Error::io(path, e))?;
    if !meta.is_file() {
        return Err(Error::file(
            path,
            format!("is not a regular file: give {what}"),
        ));
    }
    Ok((file, meta.len()))
}

/// Reads a whole text file of at most `cap` bytes as UTF-8 (a leading byte-order mark
/// dropped). A pipe is read as a stream up to the cap; a directory is refused.
pub fn read_text(path: &Path, cap: u64) -> Result<String> {
    let file = File::open(path).map_err(|e| Error::io(path, e))?;
    let meta = file.metadata().map_err(|e| Error::io(path, e))?;
    if meta.is_dir() {
        return Err(Error::file(path, "is a directory, not a text file"));
    }
    let mut bytes = Vec::new();
    file.take(cap + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| Error::io(path, e))?;
    if bytes.len() as u64 > cap {
        return Err(Error::file(
            path,
            format!(
                "is larger than {} MiB: not the text file expected here",
                cap >> 20
            ),
        ));
    }
    let text = utf8(path, &bytes, 1)?;
    Ok(text.strip_prefix('\u{feff}').unwrap_or(text).to_string())
}

/// `bytes` as UTF-8, or an error naming the line (numbered from `first_line`) that is not.
pub fn utf8<'a>(path: &Path, bytes: &'a [u8], first_line: u64) -> Result<&'a str> {
    std::str::from_utf8(bytes).map_err(|e| {
        let good = &bytes[..e.valid_up_to()];
        let line = first_line + good.iter().filter(|&&b| b == b'\n').count() as u64;
        Error::record(
            path,
            line,
            "line",
            "is not UTF-8 text: save the file in that encoding (or plain ASCII)",
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn directories_and_devices_are_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let msg = open_regular(dir.path(), "an SBET trajectory")
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("is a directory") && msg.contains("SBET"),
            "{msg}"
        );
        let msg = open_regular(Path::new("/dev/zero"), "observations")
            .unwrap_err()
            .to_string();
        assert!(msg.contains("/dev/zero: is not a regular file"), "{msg}");
        let msg = read_text(dir.path(), TEXT_CAP).unwrap_err().to_string();
        assert!(msg.contains("is a directory"), "{msg}");
    }

    #[test]
    fn text_is_capped_checked_and_loses_its_bom() {
        let msg = read_text(Path::new("/dev/zero"), 1 << 20)
            .unwrap_err()
            .to_string();
        assert!(msg.contains("larger than 1 MiB"), "{msg}");
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.toml");
        std::fs::write(&p, "\u{feff}a = 1\n").unwrap();
        assert_eq!(read_text(&p, TEXT_CAP).unwrap(), "a = 1\n");
        std::fs::write(&p, b"a = 1\nb = 2\nc = \"\xff\"\n").unwrap();
        match read_text(&p, TEXT_CAP).unwrap_err() {
            Error::Record {
                record, message, ..
            } => {
                assert_eq!(record, 3);
                assert_eq!(message.matches("UTF-8").count(), 1, "{message}");
            }
            e => panic!("{e}"),
        }
    }
}
