//! The crate-wide error type.
//!
//! Every error a user can cause names the file, the record (or line) and the field, and says
//! what to do. [`Error::is_bad_input`] separates those (exit code 2) from internal failures
//! (exit code 1).

use std::path::{Path, PathBuf};

/// What went wrong, and where.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A file could not be opened, read or written.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// One record (line or binary record, 1-based) of an input file holds a bad field. Text
    /// files (CSV) count lines, binary files records.
    #[error("{}, {} {record}, field '{field}': {message}", path.display(), record_unit(path))]
    Record {
        path: PathBuf,
        record: u64,
        field: String,
        message: String,
    },
    /// A file as a whole is malformed (wrong size, bad header, missing column, unknown key).
    #[error("{}: {message}", path.display())]
    File { path: PathBuf, message: String },
    /// A command-line or configuration value is invalid.
    #[error("{0}")]
    Usage(String),
    /// A bug or an environment failure, not the user's input.
    #[error("internal error: {0}")]
    Internal(String),
    /// The caller asked the call to stop ([`crate::cancel`]: Python's Ctrl-C).
    #[error("interrupted")]
    Interrupted,
}

/// "line" for a text file (CSV, TOML), whose readers count lines, "record" for a binary one.
fn record_unit(path: &Path) -> &'static str {
    match path.extension().map(|e| e.to_ascii_lowercase()) {
        Some(e) if e == "csv" || e == "txt" || e == "toml" => "line",
        _ => "record",
    }
}

/// The crate-wide result.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// An I/O error on `path`.
    pub fn io(path: impl AsRef<Path>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.as_ref().to_path_buf(),
            source,
        }
    }

    /// A bad field in one record of `path` (`record` is 1-based).
    pub fn record(
        path: impl AsRef<Path>,
        record: u64,
        field: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        Error::Record {
            path: path.as_ref().to_path_buf(),
            record,
            field: field.into(),
            message: message.into(),
        }
    }

    /// A malformed file as a whole.
    pub fn file(path: impl AsRef<Path>, message: impl Into<String>) -> Self {
        Error::File {
            path: path.as_ref().to_path_buf(),
            message: message.into(),
        }
    }

    /// True when the user's input caused the error (exit code 2), false for internal failures.
    pub fn is_bad_input(&self) -> bool {
        match self {
            Error::Io { source, .. } => !matches!(
                source.kind(),
                std::io::ErrorKind::OutOfMemory | std::io::ErrorKind::Interrupted
            ),
            Error::Record { .. } | Error::File { .. } | Error::Usage(_) => true,
            Error::Internal(_) | Error::Interrupted => false,
        }
    }
}
