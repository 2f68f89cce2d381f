//! Errors of dataset writing. Each names the file, folder, sample or field at fault.

use std::path::PathBuf;

/// What went wrong while writing a dataset, and where.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// The output folder cannot be created or is not a folder.
    #[error("cannot create output folder {path}: {source}")]
    CreateDir {
        path: PathBuf,
        source: std::io::Error,
    },
    /// A file in the output folder cannot be written or renamed into place.
    #[error("cannot write {path}: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    /// A file cannot be read (a shard being verified, an input file being hashed).
    #[error("cannot read {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    /// safetensors refused to serialise a shard.
    #[error("shard {path}: safetensors: {message}")]
    Safetensors { path: PathBuf, message: String },
    /// A dataset option is out of range.
    #[error("dataset option {field} = {value} is out of range ({expected})")]
    BadOption {
        field: &'static str,
        value: String,
        expected: &'static str,
    },
    /// A sample came out with a tensor of the wrong size (a bug in its producer).
    #[error("sample {index}: tensor {tensor} has {got} values, expected {want}")]
    SampleShape {
        index: u64,
        tensor: &'static str,
        got: usize,
        want: usize,
    },
    /// A sample's producer failed for another reason.
    #[error("sample {index}: {message}")]
    Sample { index: u64, message: String },
    /// The preprocessing spec does not fit a camera of the rig.
    #[error("camera {camera}: {source}")]
    Preprocess {
        camera: String,
        source: bevloc_preprocess::PreprocessError,
    },
    /// No poses can be drawn (no road lanelet in the split, bad trajectory settings).
    #[error(transparent)]
    Trajectory(#[from] crate::trajectory::TrajectoryError),
    /// The map cannot be compiled for queries.
    #[error(transparent)]
    Compile(#[from] bevloc_map::CompileError),
    /// The map query at a sample's initial pose failed (a pose off the map, not finite).
    #[error("sample {index}: {source}")]
    Query {
        index: u64,
        source: bevloc_map::QueryError,
    },
    /// Rendering a camera failed (the error names the camera).
    #[error("sample {index}: render failed: {source}")]
    Render {
        index: u64,
        source: crate::render::RenderError,
    },
    /// Resizing a native render failed.
    #[error("sample {index}, camera {camera}: resize failed: {source}")]
    Resize {
        index: u64,
        camera: String,
        source: bevloc_preprocess::PreprocessError,
    },
    /// A place of a multi-place dataset cannot be built (a town seed without a valid map, a
    /// map without lanes).
    #[error("place {place}: {message}")]
    Place { place: String, message: String },
}

impl DatasetError {
    /// The kind of failure: options, a rig the preprocessing does not fit, a map or a place
    /// that gives no samples are input; files that cannot be written or read are the system's;
    /// a sample of the wrong shape is a defect of its producer (internal). Wrapped errors say
    /// their own kind.
    pub fn kind(&self) -> bevloc_core::ErrorKind {
        match self {
            DatasetError::CreateDir { .. }
            | DatasetError::Write { .. }
            | DatasetError::Read { .. } => bevloc_core::ErrorKind::System,
            DatasetError::Safetensors { .. }
            | DatasetError::SampleShape { .. }
            | DatasetError::Sample { .. } => bevloc_core::ErrorKind::Internal,
            DatasetError::BadOption { .. } | DatasetError::Place { .. } => {
                bevloc_core::ErrorKind::Input
            }
            DatasetError::Preprocess { source, .. } | DatasetError::Resize { source, .. } => {
                source.kind()
            }
            DatasetError::Trajectory(e) => e.kind(),
            DatasetError::Compile(e) => e.kind(),
            DatasetError::Query { source, .. } => source.kind(),
            DatasetError::Render { source, .. } => source.kind(),
        }
    }
}
