//! The crate's error type: every failure names the file (and line) it came from.

use std::path::PathBuf;

use cmflow_vod::VodError;

/// A failure to read or write detections/tracks, or inconsistent inputs.
#[derive(Debug, thiserror::Error)]
pub enum TrackerError {
    /// An error from the VoD readers/writers (already names its file).
    #[error(transparent)]
    Vod(#[from] VodError),
    /// A file could not be read or listed.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A malformed line in a detection or track file.
    #[error("{path}:{line}: {message}")]
    Line {
        path: PathBuf,
        line: usize,
        message: String,
    },
    /// Inputs that do not fit together (for example, fewer poses than frames).
    #[error("{0}")]
    Input(String),
    /// Tracker settings that make no sense (names the `TrackerConfig` table).
    #[error("invalid tracker configuration: {0}")]
    Config(String),
}

impl TrackerError {
    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        Self::Io {
            path: path.to_owned(),
            source,
        }
    }

    pub(crate) fn line(path: &std::path::Path, line: usize, message: impl Into<String>) -> Self {
        Self::Line {
            path: path.to_owned(),
            line,
            message: message.into(),
        }
    }
}

/// Result type of this crate.
pub type Result<T> = std::result::Result<T, TrackerError>;
