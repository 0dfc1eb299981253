//! Errors of the simulator: bad configuration or a failed write, each saying what and where.

/// Why a simulation could not run or finish.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("{origin}: {message}")]
    Config { origin: String, message: String },
    #[error("invalid simulator config:\n  - {}", .0.join("\n  - "))]
    InvalidConfig(Vec<String>),
    #[error(transparent)]
    Vod(#[from] cmflow_vod::VodError),
    #[error(transparent)]
    Viz(#[from] cmflow_viz::VizError),
    #[error("{path}: {message}")]
    GtFormat { path: std::path::PathBuf, message: String },
    #[error("simulation geometry: {0}")]
    Geometry(String),
}

impl From<cmflow_geometry::TransformError> for SimError {
    fn from(e: cmflow_geometry::TransformError) -> Self {
        SimError::Geometry(e.to_string())
    }
}
