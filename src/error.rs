//! Typed errors for the whole library.
//!
//! Every error that comes from a file names the file and, where it makes sense, the
//! place in it ([`Location`]: a byte offset, a line, a line and column, or a TIFF tag)
//! and what was expected there. The binary prints the error chain on one line and
//! exits with a non-zero code; nothing in the library panics on bad input.

use std::fmt;
use std::path::{Path, PathBuf};

/// Where in a file a problem was found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Location {
    /// Nowhere in particular (the file as a whole, e.g. its name or size).
    Whole,
    /// A 0-based byte offset.
    Byte(u64),
    /// A 1-based line number.
    Line(usize),
    /// A 1-based line number and a column name (CSV logs).
    LineColumn(usize, String),
    /// A TIFF / GeoTIFF tag or key.
    Tag(String),
    /// A key path in a configuration file, e.g. `noise.altimeter_sigma`.
    Key(String),
    /// An item of a JSON array, 0-based, with an optional field name.
    Item(usize, Option<String>),
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Location::Whole => Ok(()),
            Location::Byte(b) => write!(f, " at byte {b}"),
            Location::Line(l) => write!(f, " line {l}"),
            Location::LineColumn(l, c) => write!(f, " line {l}, column `{c}`"),
            Location::Tag(t) => write!(f, " tag {t}"),
            Location::Key(k) => write!(f, " key `{k}`"),
            Location::Item(i, None) => write!(f, " item {i}"),
            Location::Item(i, Some(k)) => write!(f, " item {i}, field `{k}`"),
        }
    }
}

/// What kind of malformation a reader found (lets tests and callers match on it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum FormatKind {
    /// The file ended before the structure it announced.
    Truncated,
    /// The file's size matches no valid layout.
    WrongSize,
    /// A stored checksum disagrees with the computed one.
    Checksum,
    /// A header or sentinel is missing or malformed.
    Header,
    /// A field that must be numeric is not.
    NotNumeric,
    /// A value is out of its valid range, NaN, or inconsistent with another.
    BadValue,
    /// A valid file of a variant this reader does not support.
    Unsupported,
    /// A required field or column is missing.
    Missing,
}

impl fmt::Display for FormatKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = match self {
            FormatKind::Truncated => "truncated",
            FormatKind::WrongSize => "wrong size",
            FormatKind::Checksum => "checksum mismatch",
            FormatKind::Header => "bad header",
            FormatKind::NotNumeric => "not numeric",
            FormatKind::BadValue => "bad value",
            FormatKind::Unsupported => "unsupported",
            FormatKind::Missing => "missing",
        };
        f.write_str(s)
    }
}

/// The library's error type.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The operating system refused to read or write a file.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A file's content is malformed.
    #[error("{}{at}: {kind}: {detail}", path.display())]
    Format {
        path: PathBuf,
        at: Location,
        kind: FormatKind,
        detail: String,
    },
    /// A parameter (from the CLI, a configuration or an API call) is out of its range.
    #[error("invalid {what}: {why}")]
    Invalid { what: String, why: String },
    /// A configuration would need more memory than allowed; raised before allocation.
    #[error("{what} needs {needed} cells, more than the limit of {limit}: {hint}")]
    TooLarge {
        what: String,
        needed: u64,
        limit: u64,
        hint: String,
    },
    /// The GPU backend is unavailable or failed.
    #[error("GPU: {0}")]
    Gpu(#[from] crate::pmf::backend::gpu::error::GpuError),
    /// The visual odometry failed (carried as it is: match on the [`VisionError`]).
    ///
    /// [`VisionError`]: crate::vision::error::VisionError
    #[error("vision: {0}")]
    Vision(#[from] crate::vision::error::VisionError),
    /// A numerical failure the caller must know about (never a silent NaN).
    #[error("numerical failure in {stage}: {why}")]
    Numerical { stage: String, why: String },
}

/// Short alias used throughout the crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// An I/O error on `path`.
    pub fn io(path: impl AsRef<Path>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.as_ref().to_path_buf(),
            source,
        }
    }

    /// A malformed-file error.
    pub fn format(
        path: impl AsRef<Path>,
        at: Location,
        kind: FormatKind,
        detail: impl Into<String>,
    ) -> Self {
        Error::Format {
            path: path.as_ref().to_path_buf(),
            at,
            kind,
            detail: detail.into(),
        }
    }

    /// An out-of-range parameter.
    pub fn invalid(what: impl Into<String>, why: impl Into<String>) -> Self {
        Error::Invalid {
            what: what.into(),
            why: why.into(),
        }
    }

    /// The [`FormatKind`] of a format error, if it is one.
    pub fn format_kind(&self) -> Option<FormatKind> {
        match self {
            Error::Format { kind, .. } => Some(*kind),
            _ => None,
        }
    }
}
