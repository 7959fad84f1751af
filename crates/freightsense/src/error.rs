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
        /// The machine-readable reason.
        kind: ErrorKind,
        /// The sentence for people.
        message: String,
    },
}

/// The `kind` of the contract's `{"error": {"kind", "message"}}` objects:
/// docs/CONVENTIONS.md's table of error kinds lists exactly these.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ErrorKind {
    /// A file could not be opened or read (exit 2).
    UnreadableInput,
    /// A file's content breaks its format (exit 2).
    BadInput,
    /// Arguments or inputs that do not fit together (exit 2).
    InvalidInput,
    /// `cloud-obb`: no point is left once the cloud is filtered.
    EmptyCloud,
    /// No box in the scene.
    NoBox,
    /// `hough-angle`: no line along any box side.
    NoLine,
    /// `rig fit --outline`: the surface has no rectangular outline.
    NoOutline,
    /// No support plane (platform, floor) found.
    NoPlane,
    /// `rig fit --tag-id`: the tag is not seen or gives no pose.
    NoTag,
    /// `rig fit --tag-id`: the tag is seen but does not lie on the surface.
    TagNotOnSurface,
    /// `plan-wheels`: the box is on no wheel that can move it.
    NoWheels,
    /// `plan-wheels`: the box or its goal is outside the platform.
    OutsidePlatform,
    /// A colour frame with no depth frame within the sync tolerance.
    Unpaired,
    /// `rig check`: the mounting moved past its tolerance.
    RigMoved,
}

impl ErrorKind {
    /// Every kind, in the contract's order.
    pub const ALL: [ErrorKind; 14] = [
        ErrorKind::UnreadableInput,
        ErrorKind::BadInput,
        ErrorKind::InvalidInput,
        ErrorKind::EmptyCloud,
        ErrorKind::NoBox,
        ErrorKind::NoLine,
        ErrorKind::NoOutline,
        ErrorKind::NoPlane,
        ErrorKind::NoTag,
        ErrorKind::TagNotOnSurface,
        ErrorKind::NoWheels,
        ErrorKind::OutsidePlatform,
        ErrorKind::Unpaired,
        ErrorKind::RigMoved,
    ];

    /// The contract's name (`no_box`), as serialised.
    pub fn name(self) -> &'static str {
        match self {
            ErrorKind::UnreadableInput => "unreadable_input",
            ErrorKind::BadInput => "bad_input",
            ErrorKind::InvalidInput => "invalid_input",
            ErrorKind::EmptyCloud => "empty_cloud",
            ErrorKind::NoBox => "no_box",
            ErrorKind::NoLine => "no_line",
            ErrorKind::NoOutline => "no_outline",
            ErrorKind::NoPlane => "no_plane",
            ErrorKind::NoTag => "no_tag",
            ErrorKind::TagNotOnSurface => "tag_not_on_surface",
            ErrorKind::NoWheels => "no_wheels",
            ErrorKind::OutsidePlatform => "outside_platform",
            ErrorKind::Unpaired => "unpaired",
            ErrorKind::RigMoved => "rig_moved",
        }
    }

    /// True when the input is at fault (exit 2) rather than the scene (exit 1).
    pub fn is_input(self) -> bool {
        matches!(self, ErrorKind::UnreadableInput | ErrorKind::BadInput | ErrorKind::InvalidInput)
    }
}

impl std::fmt::Display for ErrorKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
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
    pub fn not_found(kind: ErrorKind, message: impl Into<String>) -> Self {
        Error::NotFound { kind, message: message.into() }
    }

    /// The machine-readable kind, as the `{"error": {"kind"}}` objects give it.
    pub fn kind(&self) -> ErrorKind {
        match self {
            Error::NotFound { kind, .. } => *kind,
            Error::Io { .. } => ErrorKind::UnreadableInput,
            Error::Format { .. } => ErrorKind::BadInput,
            Error::Invalid(_) => ErrorKind::InvalidInput,
        }
    }

    /// True when the input (files, arguments) is at fault rather than the scene.
    pub fn is_input(&self) -> bool {
        self.kind().is_input()
    }
}
