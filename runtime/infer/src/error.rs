//! What can go wrong with a model bundle, naming the file and the field at fault.

use bevloc_core::ErrorKind;
use std::path::PathBuf;

/// A bundle that cannot be used. Every variant names the file; checks of the manifest name
/// the field (a JSON path such as `files.head.inputs[3].shape`).
#[derive(Debug, thiserror::Error)]
pub enum BundleError {
    /// A file of the bundle cannot be read.
    #[error("{path}: cannot read: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// `manifest.json` is not valid JSON or lacks a field.
    #[error("{path}: not a bevloc model manifest: {reason}")]
    ManifestSyntax { path: PathBuf, reason: String },
    /// A manifest field has a value the runtime cannot use.
    #[error("{path}: field `{field}`: {reason}")]
    ManifestField {
        path: PathBuf,
        field: String,
        reason: String,
    },
    /// A file's size or hash differs from its manifest entry: the file was changed or
    /// truncated after export.
    #[error("{path}: does not match the manifest's `{field}`: expected {expected}, found {actual}")]
    Mismatch {
        path: PathBuf,
        field: String,
        expected: String,
        actual: String,
    },
    /// The graph's own inputs or outputs differ from what the manifest says.
    #[error(
        "{path}: graph {what} differs from the manifest's `{field}`: manifest {expected}, graph {actual}"
    )]
    GraphInterface {
        path: PathBuf,
        what: &'static str,
        field: String,
        expected: String,
        actual: String,
    },
    /// The bundle's golden sample is unreadable or lacks a tensor.
    #[error("{path}: not a usable golden sample: {reason}")]
    Golden { path: PathBuf, reason: String },
    /// tract cannot load, type or optimize the graph.
    #[error("{path}: tract cannot {stage} the graph: {reason}")]
    Tract {
        path: PathBuf,
        stage: &'static str,
        reason: String,
    },
}

/// A failure while running a loaded bundle (not caused by the bundle's files).
#[derive(Debug, thiserror::Error)]
pub enum InferError {
    /// A buffer handed to the engine has the wrong length.
    #[error("{input}: expected {expected} values, got {actual}")]
    InputLength {
        input: &'static str,
        expected: usize,
        actual: usize,
    },
    /// tract failed while running a graph.
    #[error("{graph}: tract run failed: {reason}")]
    Run { graph: &'static str, reason: String },
    /// An input tensor is still shared after a run, so it cannot be refilled in place.
    #[error("{graph}: input `{input}` is still held by tract after the run")]
    InputHeld {
        graph: &'static str,
        input: &'static str,
    },
    /// The head's output is not finite (NaN or infinite): the frame is rejected, not used.
    #[error("head output is not finite: {delta:?}")]
    NonFinite { delta: [f32; 3] },
    /// The head's sigma output is not a usable standard deviation (NaN, infinite or
    /// negative): the frame is rejected like a non-finite delta, since a consumer would
    /// otherwise fuse the pose with a meaningless covariance.
    #[error("head output sigma is not finite and non-negative: {sigma:?}")]
    BadSigma { sigma: [f32; 3] },
}

impl BundleError {
    /// The kind of failure: a bundle that cannot be read, does not match its manifest or that
    /// tract refuses is the caller's input (the wrong folder, a damaged or foreign bundle).
    pub fn kind(&self) -> ErrorKind {
        ErrorKind::Input
    }
}

impl InferError {
    /// The kind of failure: a graph that fails on inputs the runtime built, or outputs that are
    /// not finite, are internal (a defect of the runtime or the network, not of the caller).
    pub fn kind(&self) -> ErrorKind {
        ErrorKind::Internal
    }
}
