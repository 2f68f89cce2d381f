//! Errors of map loading. Each names the file, and the line, element, way or node at fault.
//!
//! Lines and columns are 1-based and count from the start of the `.osm` file, as an editor
//! shows them.

use bevloc_core::ErrorKind;
use std::path::PathBuf;

/// What went wrong while loading a map, and where.
#[derive(Debug, thiserror::Error)]
pub enum MapError {
    /// The file could not be opened or read.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },

    /// The file is not well-formed XML (malformed or truncated).
    #[error("{path}:{line}:{column}: malformed XML: {message}")]
    Xml {
        path: PathBuf,
        line: u32,
        column: u32,
        message: String,
    },

    /// The XML root element is not `<osm>`.
    #[error("{path}:{line}:{column}: root element is <{found}>, expected <osm>")]
    NotOsm {
        path: PathBuf,
        line: u32,
        column: u32,
        found: String,
    },

    /// An element lacks a required attribute or carries one that does not parse.
    /// `id` is the element's id where it has a readable one (empty otherwise).
    #[error("{path}:{line}:{column}: <{element}> {id}: attribute '{attribute}' {problem}")]
    BadAttribute {
        path: PathBuf,
        line: u32,
        column: u32,
        element: &'static str,
        id: String,
        attribute: &'static str,
        problem: String,
    },

    /// Two elements of the same kind share an id.
    #[error("{path}:{line}: duplicate {element} id {id} (first defined on line {first_line})")]
    DuplicateId {
        path: PathBuf,
        line: u32,
        element: &'static str,
        id: i64,
        first_line: u32,
    },

    /// A tag value that the loader interprets does not parse (e.g. `width=abc`).
    #[error("{path}:{line}: {element} {id}: tag {key}='{value}' {problem}")]
    BadTag {
        path: PathBuf,
        line: u32,
        element: &'static str,
        id: i64,
        key: String,
        value: String,
        problem: String,
    },

    /// A way references a node that the file does not define. This is an error (not a skipped
    /// way) because a map cut out of a larger one without its nodes would otherwise load with
    /// silently missing geometry.
    #[error("{path}:{line}: way {way} references node {node}, which the file does not define")]
    MissingNode {
        path: PathBuf,
        line: u32,
        way: i64,
        node: i64,
    },

    /// A lanelet references a way that the file does not define.
    #[error(
        "{path}:{line}: lanelet {relation} references way {way} ({role}), which the file does not define"
    )]
    MissingWay {
        path: PathBuf,
        line: u32,
        relation: i64,
        way: i64,
        role: String,
    },

    /// A lanelet relation that cannot be built (missing bound, bound too short).
    #[error("{path}:{line}: lanelet {relation}: {problem}")]
    BadLanelet {
        path: PathBuf,
        line: u32,
        relation: i64,
        problem: String,
    },

    /// A coordinate could not be projected (or the origin override is out of range).
    #[error("{path}: {what}: {problem}")]
    Projection {
        path: PathBuf,
        what: String,
        problem: String,
    },

    /// The file parsed, but none of its ways became a map element.
    #[error(
        "{path}: no usable map elements ({nodes} nodes, {ways} ways, {relations} relations read)"
    )]
    Empty {
        path: PathBuf,
        nodes: usize,
        ways: usize,
        relations: usize,
    },
}

impl MapError {
    /// The kind of failure: a map file that cannot be read, parsed or projected is always the
    /// caller's input.
    pub fn kind(&self) -> ErrorKind {
        ErrorKind::Input
    }
}
