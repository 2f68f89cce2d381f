//! A [`LocalMap`] as three flat integer / float arrays: the layout in which a training shard
//! stores each sample's margin map and `model/bevloc_model/map_encode.py` reads it.
//!
//! - `elements`: `[E][6]` i64 = (id, class index in [`ElementClass::ALL`] order, shape index
//!   (0 point, 1 polyline, 2 polygon), dash index (0 solid, 1 mapped, 2 unmapped), first_run,
//!   run_count), `first_run` indexing `runs` (0-based);
//! - `runs`: `[R][4]` i64 = (first_point, point_count, start_is_real 0/1, end_is_real 0/1),
//!   `first_point` indexing `points`;
//! - `points`: `[P][2]` f32 = vehicle-frame x forward, y left, metres.

use alloc::boxed::Box;
use alloc::vec::Vec;

use super::{LocalMap, QueryError, RunSpec};
use crate::element::{DashPhase, ElementClass, Shape};
use bevloc_core::ErrorKind;

/// Shape codes of the ragged layout.
const SHAPES: [Shape; 3] = [Shape::Point, Shape::Polyline, Shape::Polygon];
/// Dash codes of the ragged layout.
const DASHES: [DashPhase; 3] = [DashPhase::Solid, DashPhase::Mapped, DashPhase::Unmapped];

/// A local map in the ragged layout (see the module docs).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RaggedLocalMap {
    pub elements: Vec<[i64; 6]>,
    pub runs: Vec<[i64; 4]>,
    pub points: Vec<[f32; 2]>,
}

/// Why ragged arrays do not form a local map. `array` is `elements`, `runs` or `points`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RaggedError {
    /// A code or flag outside its set, or a negative count.
    #[error("ragged local map: {array}[{row}].{field} = {value} is not a valid value")]
    BadValue {
        array: &'static str,
        row: usize,
        field: &'static str,
        value: i64,
    },
    /// An index range past the end of the array it indexes.
    #[error(
        "ragged local map: {array}[{row}] names {target}[{first}..{first}+{count}], \
         but {target} has {len} rows"
    )]
    OutOfBounds {
        array: &'static str,
        row: usize,
        target: &'static str,
        first: i64,
        count: i64,
        len: usize,
    },
    /// A point with a NaN or infinite coordinate.
    #[error("ragged local map: points[{row}] is not finite: {x}, {y}")]
    NonFinitePoint { row: usize, x: f32, y: f32 },
    /// An element's run without points.
    #[error("ragged local map: runs[{row}] has no point")]
    EmptyRun { row: usize },
    /// More than a [`LocalMap`] holds.
    #[error(transparent)]
    Full(#[from] QueryError),
}

fn checked_range(
    array: &'static str,
    row: usize,
    target: &'static str,
    first: i64,
    count: i64,
    len: usize,
) -> Result<core::ops::Range<usize>, RaggedError> {
    let oob = RaggedError::OutOfBounds {
        array,
        row,
        target,
        first,
        count,
        len,
    };
    let (Ok(f), Ok(c)) = (usize::try_from(first), usize::try_from(count)) else {
        return Err(oob);
    };
    match f.checked_add(c) {
        Some(end) if end <= len => Ok(f..end),
        _ => Err(oob),
    }
}

fn code<T: Copy>(
    table: &[T],
    array: &'static str,
    row: usize,
    field: &'static str,
    value: i64,
) -> Result<T, RaggedError> {
    usize::try_from(value)
        .ok()
        .and_then(|i| table.get(i).copied())
        .ok_or(RaggedError::BadValue {
            array,
            row,
            field,
            value,
        })
}

impl LocalMap {
    /// The map in the ragged layout; `first_run` / `first_point` are the pool positions, so
    /// [`LocalMap::from_ragged`] gives back an equal map.
    pub fn to_ragged(&self) -> RaggedLocalMap {
        let class_index = |c: ElementClass| ElementClass::ALL.iter().position(|&k| k == c);
        let shape_index = |s: Shape| SHAPES.iter().position(|&k| k == s);
        let dash_index = |d: DashPhase| DASHES.iter().position(|&k| k == d);
        RaggedLocalMap {
            elements: self
                .elements
                .iter()
                .map(|e| {
                    [
                        e.id,
                        class_index(e.class).unwrap_or(0) as i64,
                        shape_index(e.shape).unwrap_or(0) as i64,
                        dash_index(e.dash).unwrap_or(0) as i64,
                        i64::from(e.first_run),
                        i64::from(e.run_count),
                    ]
                })
                .collect(),
            runs: self
                .runs
                .iter()
                .map(|r| {
                    [
                        i64::from(r.first_point),
                        i64::from(r.point_count),
                        i64::from(r.start_is_real),
                        i64::from(r.end_is_real),
                    ]
                })
                .collect(),
            points: self.points.to_vec(),
        }
    }

    /// A local map from the ragged layout, every code, flag and index checked (a bad array is
    /// a [`RaggedError`] naming array, row and field, never a panic). Elements and runs are
    /// copied in element order, so any layout whose index ranges are in bounds is accepted.
    pub fn from_ragged(r: &RaggedLocalMap) -> Result<Box<LocalMap>, RaggedError> {
        for (row, p) in r.points.iter().enumerate() {
            if !(p[0].is_finite() && p[1].is_finite()) {
                return Err(RaggedError::NonFinitePoint {
                    row,
                    x: p[0],
                    y: p[1],
                });
            }
        }
        let mut out = LocalMap::new_boxed();
        let mut specs: Vec<RunSpec<'_>> = Vec::new();
        for (row, e) in r.elements.iter().enumerate() {
            let [id, class, shape, dash, first_run, run_count] = *e;
            let class = code(&ElementClass::ALL, "elements", row, "class", class)?;
            let shape = code(&SHAPES, "elements", row, "shape", shape)?;
            let dash = code(&DASHES, "elements", row, "dash", dash)?;
            let run_rows =
                checked_range("elements", row, "runs", first_run, run_count, r.runs.len())?;
            specs.clear();
            for run_row in run_rows {
                let [first_point, point_count, start, end] = r.runs[run_row];
                let flag = |field, v| code(&[false, true], "runs", run_row, field, v);
                let (start_is_real, end_is_real) =
                    (flag("start_is_real", start)?, flag("end_is_real", end)?);
                let pts = checked_range(
                    "runs",
                    run_row,
                    "points",
                    first_point,
                    point_count,
                    r.points.len(),
                )?;
                if pts.is_empty() {
                    return Err(RaggedError::EmptyRun { row: run_row });
                }
                specs.push(RunSpec {
                    points: &r.points[pts],
                    start_is_real,
                    end_is_real,
                });
            }
            out.push_element(id, class, shape, dash, &specs)?;
        }
        Ok(out)
    }
}

impl RaggedError {
    /// The kind of failure: ragged arrays that do not form a local map are the caller's input.
    pub fn kind(&self) -> ErrorKind {
        ErrorKind::Input
    }
}
