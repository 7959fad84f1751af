//! Typed errors of the library.
//!
//! Every error says which file (where there is one) and what is wrong with it,
//! and whether it is the input's fault (exit 2 at the CLI) or the processing
//! found nothing usable (exit 1).

use std::path::{Path, PathBuf};

/// What went wrong, in terms a user can act on.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS reason.
        #[source]
        source: std::io::Error,
    },
    /// A file was read but its content is not what the format requires.
    #[error("{path}: {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// Inputs that are each valid but do not fit together (a rig of another
    /// size than the image, say), or an argument out of its range.
    #[error("{0}")]
    Invalid(String),
    /// The processing ran but found nothing to report (no box, no plane).
    #[error("{message}")]
    NotFound {
        /// A short machine-readable reason (`no_box`, `no_plane`, `empty_cloud`).
        kind: &'static str,
        /// The sentence for people.
        message: String,
    },
}

/// The library's result type.
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// An I/O error on `path`.
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        Error::Io { path: path.to_path_buf(), source }
    }

    /// A format error in `path`.
    pub fn format(path: &Path, message: impl Into<String>) -> Self {
        Error::Format { path: path.to_path_buf(), message: message.into() }
    }

    /// A processing result of "nothing found".
    pub fn not_found(kind: &'static str, message: impl Into<String>) -> Self {
        Error::NotFound { kind, message: message.into() }
    }

    /// True when the input (files, arguments) is at fault rather than the scene.
    pub fn is_input(&self) -> bool {
        !matches!(self, Error::NotFound { .. })
    }
}
