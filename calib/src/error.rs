//! Errors of rig loading and validation. Each names the file, camera and field at fault.
//!
//! Checks on a rig built in code have no file; those errors carry `file: None` and print `rig`
//! in its place. Loaders attach their path with [`CalibError::in_file`].

use bevloc_core::ErrorKind;
use std::fmt;
use std::path::{Path, PathBuf};

use crate::validate::QUATERNION_NORM_TOLERANCE;

/// What went wrong with a rig, and where.
#[derive(Debug, thiserror::Error)]
pub enum CalibError {
    /// The file (or a file it refers to) does not exist.
    #[error("{}: file not found", .path.display())]
    NotFound {
        /// The file at fault.
        path: PathBuf,
    },

    /// The file exists but could not be read.
    #[error("{}: cannot read: {source}", .path.display())]
    Io {
        /// The file at fault.
        path: PathBuf,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },

    /// The file is not valid JSON, or does not have the expected fields.
    #[error("{}:{line}:{column}: {message}", .path.display())]
    Json {
        /// The file at fault.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// The parser's message.
        message: String,
    },

    /// The file is not valid YAML, or does not have the expected fields.
    #[error("{}{}: {message}", .path.display(), Position(*.line, *.column))]
    Yaml {
        /// The file at fault.
        path: PathBuf,
        /// 1-based line, where the parser knows it.
        line: Option<usize>,
        /// 1-based column, where the parser knows it.
        column: Option<usize>,
        /// The parser's message.
        message: String,
    },

    /// The file's content matches none of the supported rig formats.
    #[error("{}: not a rig file: {reason}", .path.display())]
    UnknownFormat {
        /// The file at fault.
        path: PathBuf,
        /// Why.
        reason: String,
    },

    /// The file could not be written.
    #[error("{}: cannot write: {source}", .path.display())]
    Write {
        /// The file at fault.
        path: PathBuf,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },

    /// The rig has no cameras (for nuScenes: no record with a camera intrinsic).
    #[error("{}: rig has no cameras", File(.file))]
    EmptyRig {
        /// The rig file; `None` for a rig built in code.
        file: Option<PathBuf>,
    },

    /// A camera (or a record that should become one) has no name.
    #[error("{}: camera #{index} has no name", File(.file))]
    MissingName {
        /// The rig file; `None` for a rig built in code.
        file: Option<PathBuf>,
        /// Position of the camera (or record) in the file, from 0.
        index: usize,
    },

    /// Two cameras share a name; the model addresses cameras by name.
    #[error("{}: camera `{camera}` appears twice (entries #{first} and #{second})", File(.file))]
    DuplicateCamera {
        /// The rig file; `None` for a rig built in code.
        file: Option<PathBuf>,
        /// The camera, by name.
        camera: String,
        /// Index of the first camera with the name.
        first: usize,
        /// Index of the second.
        second: usize,
    },

    /// A camera's centre is below the ground plane (vehicle z < 0): a sign or unit error.
    #[error(
        "{}: camera `{camera}`: mounted {depth} m below the ground (vehicle z < 0: check the sign and the units of the translation)",
        File(.file),
        depth = -.z_m
    )]
    CameraBelowGround {
        /// The rig file; `None` for a rig built in code.
        file: Option<PathBuf>,
        /// The camera, by name.
        camera: String,
        /// Its height, vehicle z (m).
        z_m: f64,
    },

    /// Two cameras' centres coincide: one camera's extrinsics copied onto another.
    #[error(
        "{}: cameras `{first}` and `{second}` are mounted at the same place ({distance_m:.4} m apart): one camera's extrinsics are likely copied onto the other",
        File(.file)
    )]
    CamerasAtSamePlace {
        /// The rig file; `None` for a rig built in code.
        file: Option<PathBuf>,
        /// The cameras, by name, in rig order.
        first: String,
        second: String,
        /// The distance between their centres (m).
        distance_m: f64,
    },

    /// A number is NaN or infinite.
    #[error("{}: camera `{camera}`: field `{field}` is not finite ({value})", File(.file))]
    NonFinite {
        /// The rig file; `None` for a rig built in code.
        file: Option<PathBuf>,
        /// The camera, by name.
        camera: String,
        /// The field, as the file spells it, e.g. `rotation_wxyz[2]`.
        field: String,
        /// The offending value.
        value: f64,
    },

    /// A focal length or image size is zero or negative.
    #[error("{}: camera `{camera}`: field `{field}` must be positive, got {value}", File(.file))]
    NonPositive {
        /// The rig file; `None` for a rig built in code.
        file: Option<PathBuf>,
        /// The camera, by name.
        camera: String,
        /// The field, as the file spells it, e.g. `rotation_wxyz[2]`.
        field: String,
        /// The offending value.
        value: f64,
    },

    /// The principal point lies outside the image `[-0.5, size - 0.5]`.
    #[error(
        "{}: camera `{camera}`: principal point `{field}` = {value} lies outside the image [-0.5, {max}]",
        File(.file)
    )]
    PrincipalPointOutside {
        /// The rig file; `None` for a rig built in code.
        file: Option<PathBuf>,
        /// The camera, by name.
        camera: String,
        /// The field, as the file spells it, e.g. `rotation_wxyz[2]`.
        field: String,
        /// The offending value.
        value: f64,
        /// Largest allowed value, `size - 0.5`.
        max: f64,
    },

    /// A rotation quaternion is too far from unit length to be a typo-free rotation.
    #[error(
        "{}: camera `{camera}`: field `{field}` is not a unit quaternion: |q| = {norm} (allowed: ||q| - 1| <= {tol})",
        File(.file),
        tol = QUATERNION_NORM_TOLERANCE
    )]
    NonUnitQuaternion {
        /// The rig file; `None` for a rig built in code.
        file: Option<PathBuf>,
        /// The camera, by name.
        camera: String,
        /// The field, as the file spells it, e.g. `rotation_wxyz[2]`.
        field: String,
        /// The norm found.
        norm: f64,
    },

    /// A matrix or array has the wrong number of rows, columns or entries.
    #[error("{}: camera `{camera}`: field `{field}` must be {expected}, found {found}", File(.file))]
    BadShape {
        /// The rig file; `None` for a rig built in code.
        file: Option<PathBuf>,
        /// The camera, by name.
        camera: String,
        /// The field, as the file spells it, e.g. `rotation_wxyz[2]`.
        field: String,
        /// What the field must look like.
        expected: String,
        /// What it looks like.
        found: String,
    },

    /// A value is well-formed but outside what the camera model supports (skew, fisheye, ...).
    #[error("{}: camera `{camera}`: field `{field}`: {reason}", File(.file))]
    Unsupported {
        /// The rig file; `None` for a rig built in code.
        file: Option<PathBuf>,
        /// The camera, by name.
        camera: String,
        /// The field, as the file spells it, e.g. `rotation_wxyz[2]`.
        field: String,
        /// Why.
        reason: String,
    },

    /// The caller passed a number of camera names that does not match the file's cameras.
    #[error("{}: {given} camera names given for {expected} cameras", File(.file))]
    NameCount {
        /// The rig file; `None` for a rig built in code.
        file: Option<PathBuf>,
        /// Cameras in the file.
        expected: usize,
        /// Names the caller gave.
        given: usize,
    },

    /// A ROS extrinsics file names a camera whose `camera_info` file does not exist.
    #[error("{}: camera `{camera}`: camera_info file {} not found", .file.display(), .info.display())]
    MissingCameraInfo {
        /// The extrinsics file that names the camera.
        file: PathBuf,
        /// The camera, by name.
        camera: String,
        /// The camera_info path looked for.
        info: PathBuf,
    },

    /// A camera's optical axis is (nearly) vertical or NaN, so it has no ground direction and
    /// no top view: the warp tables cannot place it (Python `RigError`).
    #[error(
        "rig: camera `{camera}` (#{index}): optical axis is vertical or NaN, no ground direction (|axis on ground| = {ground_norm})"
    )]
    VerticalOpticalAxis {
        /// The camera, by name.
        camera: String,
        /// Position of the camera in the rig, from 0.
        index: usize,
        /// Length of the optical axis projected onto the ground (must exceed 1e-6).
        ground_norm: f64,
    },

    /// A warp-table grid is not a positive whole number of cells.
    #[error("warp spec: field `{field}`: {reason}")]
    BadWarpSpec {
        /// The field, as the Python config spells it, e.g. `topview.depth_m`.
        field: &'static str,
        /// Why.
        reason: String,
    },
}

impl CalibError {
    /// Attaches `path` to a validation error that has no file yet; other errors are unchanged.
    /// Loaders call it so that checks written against in-memory rigs still name the file.
    pub fn in_file(mut self, path: &Path) -> Self {
        use CalibError::*;
        match &mut self {
            EmptyRig { file }
            | MissingName { file, .. }
            | DuplicateCamera { file, .. }
            | CameraBelowGround { file, .. }
            | CamerasAtSamePlace { file, .. }
            | NonFinite { file, .. }
            | NonPositive { file, .. }
            | PrincipalPointOutside { file, .. }
            | NonUnitQuaternion { file, .. }
            | BadShape { file, .. }
            | Unsupported { file, .. }
            | NameCount { file, .. } => {
                if file.is_none() {
                    *file = Some(path.to_path_buf());
                }
            }
            NotFound { .. }
            | Io { .. }
            | Json { .. }
            | Yaml { .. }
            | UnknownFormat { .. }
            | Write { .. }
            | MissingCameraInfo { .. }
            | VerticalOpticalAxis { .. }
            | BadWarpSpec { .. } => {}
        }
        self
    }

    /// Maps an I/O error on `path` to [`CalibError::NotFound`] or [`CalibError::Io`].
    pub(crate) fn read(path: &Path, source: std::io::Error) -> Self {
        if source.kind() == std::io::ErrorKind::NotFound {
            CalibError::NotFound {
                path: path.to_path_buf(),
            }
        } else {
            CalibError::Io {
                path: path.to_path_buf(),
                source,
            }
        }
    }

    /// Wraps a serde_json error with its line and column.
    pub(crate) fn json(path: &Path, e: &serde_json::Error) -> Self {
        let message = strip_position(e.to_string(), Some(e.line()), Some(e.column()));
        CalibError::Json {
            path: path.to_path_buf(),
            line: e.line(),
            column: e.column(),
            message,
        }
    }

    /// Wraps a serde_yaml_ng error with its line and column where the parser knows them.
    pub(crate) fn yaml(path: &Path, e: &serde_yaml_ng::Error) -> Self {
        let loc = e.location();
        let (line, column) = (
            loc.as_ref().map(|l| l.line()),
            loc.as_ref().map(|l| l.column()),
        );
        let message = strip_position(e.to_string(), line, column);
        CalibError::Yaml {
            path: path.to_path_buf(),
            line,
            column,
            message,
        }
    }
}

/// Drops the " at line L column C" that serde appends, since the error prints `file:L:C:` itself.
fn strip_position(message: String, line: Option<usize>, column: Option<usize>) -> String {
    let (Some(l), Some(c)) = (line, column) else {
        return message;
    };
    let suffix = format!(" at line {l} column {c}");
    match message.strip_suffix(&suffix) {
        Some(head) => head.to_string(),
        None => message,
    }
}

/// Shows an optional file as its path, or `rig` for a rig built in code.
struct File<'a>(&'a Option<PathBuf>);

impl fmt::Display for File<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0 {
            Some(p) => write!(f, "{}", p.display()),
            None => f.write_str("rig"),
        }
    }
}

/// Shows `:line:column` when known, nothing otherwise.
struct Position(Option<usize>, Option<usize>);

impl fmt::Display for Position {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (self.0, self.1) {
            (Some(l), Some(c)) => write!(f, ":{l}:{c}"),
            (Some(l), None) => write!(f, ":{l}"),
            _ => Ok(()),
        }
    }
}

impl CalibError {
    /// The kind of failure: a rig file that cannot be read or is wrong is the caller's input;
    /// a rig that cannot be written is the system's.
    pub fn kind(&self) -> ErrorKind {
        match self {
            CalibError::Write { .. } => ErrorKind::System,
            CalibError::NotFound { .. }
            | CalibError::Io { .. }
            | CalibError::Json { .. }
            | CalibError::Yaml { .. }
            | CalibError::UnknownFormat { .. }
            | CalibError::EmptyRig { .. }
            | CalibError::MissingName { .. }
            | CalibError::DuplicateCamera { .. }
            | CalibError::CameraBelowGround { .. }
            | CalibError::CamerasAtSamePlace { .. }
            | CalibError::NonFinite { .. }
            | CalibError::NonPositive { .. }
            | CalibError::PrincipalPointOutside { .. }
            | CalibError::NonUnitQuaternion { .. }
            | CalibError::BadShape { .. }
            | CalibError::Unsupported { .. }
            | CalibError::NameCount { .. }
            | CalibError::MissingCameraInfo { .. }
            | CalibError::VerticalOpticalAxis { .. }
            | CalibError::BadWarpSpec { .. } => ErrorKind::Input,
        }
    }
}
