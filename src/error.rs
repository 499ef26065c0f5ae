//! The one error type of the library: every failure names the file (or the input) and the problem.
//!
//! Readers never panic on user data; they return one of these variants so the CLI can print a
//! message such as `scan.ply: truncated binary PLY: vertex 1021 of 5000 ends at byte 16336`.

use std::path::{Path, PathBuf};

/// Everything that can go wrong inside Pomona.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The operating system refused to read or write a file.
    #[error("{}: {cause}", path.display())]
    Io {
        /// The file concerned.
        path: PathBuf,
        /// What the OS said (already part of the message, so not chained again as a source).
        cause: std::io::Error,
    },
    /// The file's header or body does not follow its format.
    #[error("{}: malformed {format} file: {detail}", path.display())]
    Malformed {
        /// The file concerned.
        path: PathBuf,
        /// The format it was read as ("PLY", "PCD", "XYZ", …).
        format: &'static str,
        /// What exactly is wrong, with a line or byte position where known.
        detail: String,
    },
    /// The file ends before the data its header promises.
    #[error("{}: truncated {format} file: {detail}", path.display())]
    Truncated {
        /// The file concerned.
        path: PathBuf,
        /// The format it was read as.
        format: &'static str,
        /// How much was expected and how much was there.
        detail: String,
    },
    /// A point has a NaN or infinite coordinate where finite ones are required.
    #[error("{}: point {index} has a non-finite coordinate {value:?}", path.display())]
    NonFinite {
        /// The file concerned.
        path: PathBuf,
        /// Row of the offending point in the file.
        index: usize,
        /// Its coordinates.
        value: [f64; 3],
    },
    /// The input holds no points (after reading or after a filter that removed all of them).
    #[error("{}: the cloud is empty{}", path.display(), if detail.is_empty() { String::new() } else { format!(" ({detail})") })]
    Empty {
        /// The file or stage concerned.
        path: PathBuf,
        /// Why it is empty, if known.
        detail: String,
    },
    /// The file is valid but uses something Pomona does not handle, or lacks a required field.
    #[error("{}: unsupported {format} input: {detail}", path.display())]
    Unsupported {
        /// The file concerned.
        path: PathBuf,
        /// The format it was read as.
        format: &'static str,
        /// What is unsupported or missing.
        detail: String,
    },
    /// The format of a file could not be determined from its extension or its first bytes.
    #[error("{}: unknown file format ({detail})", path.display())]
    UnknownFormat {
        /// The file concerned.
        path: PathBuf,
        /// What was tried.
        detail: String,
    },
    /// A parameter given to an algorithm is out of its domain (a negative radius, k = 0, …).
    #[error("invalid parameter: {0}")]
    InvalidParameter(String),
    /// Data handed to an algorithm is unusable (mismatched lengths, missing normals, …).
    #[error("invalid input: {0}")]
    InvalidInput(String),
    /// Registered poses fail a consistency check (e.g. turntable frames whose pairwise poses
    /// are not equal steps about one axis): a result built on them would be unreliable.
    #[error("inconsistent poses: {0}")]
    InconsistentPoses(String),
}

impl Error {
    /// Wraps an I/O error with the path it concerns.
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        Error::Io {
            path: path.to_path_buf(),
            cause: source,
        }
    }
}

/// Result alias used across the library.
pub type Result<T> = std::result::Result<T, Error>;

/// The format tag and version of a versioned JSON file (a model, a verifier, a calibration),
/// read before its body so that a wrong or old file gets an error naming what is wrong with
/// it instead of a field-level parse error.
#[derive(Debug, serde::Deserialize)]
pub(crate) struct FileHeader {
    /// The file's format tag, if it has one.
    pub format: Option<String>,
    /// The file's version, if it has one (any JSON value, so a wrong type is reported too).
    pub version: Option<serde_json::Value>,
}

impl FileHeader {
    /// [`Error::Unsupported`] unless the tag is `format` and the version `version`. `kind`
    /// names the file kind in the error, `not_ours` is appended to a wrong tag's message and
    /// `remedy` to a wrong version's (how to get a file this build reads).
    pub(crate) fn check(
        self,
        path: &Path,
        kind: &'static str,
        format: &str,
        version: u32,
        not_ours: &str,
        remedy: &str,
    ) -> Result<()> {
        if self.format.as_deref() != Some(format) {
            return Err(Error::Unsupported {
                path: path.to_path_buf(),
                format: kind,
                detail: format!(
                    "format tag is {:?}, expected \"{format}\"{not_ours}",
                    self.format.unwrap_or_default()
                ),
            });
        }
        match self.version.as_ref().and_then(serde_json::Value::as_u64) {
            Some(v) if v == u64::from(version) => Ok(()),
            v => Err(Error::Unsupported {
                path: path.to_path_buf(),
                format: kind,
                detail: format!(
                    "{kind} version {}, but this build of pomona reads version {version}; \
                     {remedy}",
                    v.map_or_else(|| "missing".to_string(), |v| v.to_string())
                ),
            }),
        }
    }
}
