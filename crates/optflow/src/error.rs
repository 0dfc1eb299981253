//! The one error type of this crate. Every file error names the file.

use std::path::PathBuf;

/// A failure to estimate, read, write or compare optical flow.
#[derive(Debug, thiserror::Error)]
pub enum FlowError {
    /// A file could not be read or decoded as an image.
    #[error("{path}: cannot read image: {source}")]
    Image {
        path: PathBuf,
        #[source]
        source: image::ImageError,
    },
    /// A file was read but its content is not what the format requires.
    #[error("{path}: {message}")]
    Format { path: PathBuf, message: String },
    /// A `.flo` file (or another file handled by `cmflow-vod`) failed.
    #[error(transparent)]
    Vod(#[from] cmflow_vod::VodError),
    /// Two inputs that must agree in size do not.
    #[error("size mismatch: {what} is {got_w}×{got_h}, expected {want_w}×{want_h}")]
    SizeMismatch {
        what: &'static str,
        got_w: usize,
        got_h: usize,
        want_w: usize,
        want_h: usize,
    },
    /// An argument is outside what the algorithm accepts.
    #[error("invalid input: {0}")]
    InvalidInput(String),
}

impl FlowError {
    pub(crate) fn format(path: &std::path::Path, message: impl Into<String>) -> Self {
        Self::Format {
            path: path.to_owned(),
            message: message.into(),
        }
    }
}

/// Result type of this crate.
pub type Result<T> = std::result::Result<T, FlowError>;
