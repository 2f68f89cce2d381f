//! The runtime form of an HD map: only what a query needs, plus a uniform-grid spatial index.
//!
//! A [`CompiledMap`] keeps the map extent (elements and lanelet bounds, for off-map checks)
//! and, per element, its class, shape, dash phase, whether its part ends are
//! real, and its parts as `f64` points in the map frame. Points stay `f64` because local map
//! frames can sit kilometres from their origin (Karlsruhe is projected from a fixed UTM origin),
//! where `f32` would lose millimetres; the vehicle-frame output of a query is `f32`.
//!
//! The index is a uniform grid over the map extent ([`DEFAULT_CELL_SIZE_M`] cells, stored as a
//! compressed cell -> part list). A part is listed in every cell that any of its segments may
//! touch (each segment is cut into pieces no longer than a cell and each piece's bounding box is
//! rasterised), so the list is a superset of the true cells and a query never misses a part.

use alloc::borrow::ToOwned;
use alloc::string::String;
use alloc::vec;
use alloc::vec::Vec;

use crate::element::{DashPhase, ElementClass, HdMap, Shape};
use crate::math;
use bevloc_core::ErrorKind;

/// Grid cell size used by [`CompiledMap::from_map`]: the 60 m x 30 m query box then touches at
/// most 5 x 5 cells whatever its yaw, and a cell holds only a few dozen parts in a dense city.
pub const DEFAULT_CELL_SIZE_M: f64 = 16.0;

/// Upper bound on grid cells. A stray far-away node would otherwise blow the grid up; the cell
/// size is doubled until the grid fits (4 Mi cells = 16 MiB of offsets).
pub const MAX_GRID_CELLS: usize = 1 << 22;

/// Why a map could not be compiled.
#[derive(Debug, thiserror::Error)]
pub enum CompileError {
    /// A map without elements has no extent, so every pose would be off the map.
    #[error("map '{map}' has no elements with points; nothing to compile")]
    NoElements { map: String },
    /// A NaN or infinite coordinate in the map.
    #[error("map '{map}': element {element_id} part {part} point {point} is not finite")]
    NonFinitePoint {
        map: String,
        element_id: i64,
        part: usize,
        point: usize,
    },
    /// A NaN or infinite lanelet bound point (`point` counts the left bound, then the right).
    #[error("map '{map}': lanelet {lanelet_id} bound point {point} is not finite")]
    NonFiniteLanelet {
        map: String,
        lanelet_id: i64,
        point: usize,
    },
    /// More elements, parts, points or index entries than a u32 index can address.
    #[error("map '{map}': too many {what} for the compiled form (limit {limit})")]
    TooLarge {
        map: String,
        what: &'static str,
        limit: u64,
    },
}

/// Axis-aligned bounds of all element points and lanelet bounds, in the map frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Extent {
    pub min_x_m: f64,
    pub min_y_m: f64,
    pub max_x_m: f64,
    pub max_y_m: f64,
}

impl Extent {
    /// Euclidean distance from `(x, y)` to the extent; 0 inside it.
    pub fn distance_outside_m(&self, x_m: f64, y_m: f64) -> f64 {
        let dx = (self.min_x_m - x_m).max(x_m - self.max_x_m).max(0.0);
        let dy = (self.min_y_m - y_m).max(y_m - self.max_y_m).max(0.0);
        math::hypot(dx, dy)
    }
}

/// One element as the runtime sees it. Its parts are `first_part..first_part + part_count` of
/// the map's part table (see [`CompiledMap::parts`]).
#[derive(Debug, Clone, PartialEq)]
pub struct CompiledElement {
    /// Id of the source OSM way or relation.
    pub id: i64,
    pub class: ElementClass,
    pub shape: Shape,
    pub dash: DashPhase,
    /// True if each part's first and last point are physical ends (dash ends, stop-line ends).
    pub ends_are_real: bool,
    pub(crate) first_part: u32,
    pub(crate) part_count: u32,
}

/// One run of points of an element: `first_point..first_point + point_count` of the point table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct CompiledPart {
    /// Index of the owning element; parts of one element are contiguous, in element order.
    pub(crate) element: u32,
    pub(crate) first_point: u32,
    pub(crate) point_count: u32,
}

/// Uniform grid over the extent, as compressed rows: cell `c` lists
/// `cell_parts[cell_start[c]..cell_start[c + 1]]`, sorted ascending.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Grid {
    pub(crate) origin_x_m: f64,
    pub(crate) origin_y_m: f64,
    pub(crate) cell_size_m: f64,
    pub(crate) cols: u32,
    pub(crate) rows: u32,
    pub(crate) cell_start: Vec<u32>,
    pub(crate) cell_parts: Vec<u32>,
}

impl Grid {
    /// Column (or row) of a coordinate, clamped into the grid; `None` when it is before the
    /// first or after the last cell (the caller clamps ranges, so it only needs both ends).
    fn cell_coord(origin: f64, cell: f64, count: u32, v: f64) -> i64 {
        let c = math::floor((v - origin) / cell);
        // Saturating float -> int cast; clamp to a range wider than the grid keeps the sign.
        c.clamp(-1.0, f64::from(count)) as i64
    }

    /// The inclusive cell ranges covering a box, or `None` if the box misses the grid.
    pub(crate) fn cell_range(
        &self,
        min_x: f64,
        min_y: f64,
        max_x: f64,
        max_y: f64,
    ) -> Option<(u32, u32, u32, u32)> {
        let cx0 = Self::cell_coord(self.origin_x_m, self.cell_size_m, self.cols, min_x);
        let cx1 = Self::cell_coord(self.origin_x_m, self.cell_size_m, self.cols, max_x);
        let cy0 = Self::cell_coord(self.origin_y_m, self.cell_size_m, self.rows, min_y);
        let cy1 = Self::cell_coord(self.origin_y_m, self.cell_size_m, self.rows, max_y);
        let cols = i64::from(self.cols);
        let rows = i64::from(self.rows);
        if cx1 < 0 || cy1 < 0 || cx0 >= cols || cy0 >= rows {
            return None;
        }
        let clamp = |v: i64, n: i64| v.clamp(0, n - 1) as u32;
        Some((
            clamp(cx0, cols),
            clamp(cy0, rows),
            clamp(cx1, cols),
            clamp(cy1, rows),
        ))
    }

    /// The parts listed in cell `(cx, cy)`; empty for a cell outside the grid.
    pub(crate) fn cell(&self, cx: u32, cy: u32) -> &[u32] {
        let c = cy as usize * self.cols as usize + cx as usize;
        let (Some(&s), Some(&e)) = (self.cell_start.get(c), self.cell_start.get(c + 1)) else {
            return &[];
        };
        self.cell_parts.get(s as usize..e as usize).unwrap_or(&[])
    }
}

/// The runtime map: elements, their points and the grid index. Build it with
/// [`CompiledMap::from_map`], query it with [`CompiledMap::query`](crate::query).
#[derive(Debug, Clone, PartialEq)]
pub struct CompiledMap {
    pub(crate) name: String,
    pub(crate) extent: Extent,
    pub(crate) elements: Vec<CompiledElement>,
    pub(crate) parts: Vec<CompiledPart>,
    pub(crate) points: Vec<[f64; 2]>,
    pub(crate) grid: Grid,
}

fn to_u32(map: &str, what: &'static str, n: usize) -> Result<u32, CompileError> {
    u32::try_from(n).map_err(|_| CompileError::TooLarge {
        map: map.to_owned(),
        what,
        limit: u64::from(u32::MAX),
    })
}

impl CompiledMap {
    /// Compiles `map` with [`DEFAULT_CELL_SIZE_M`] cells. Parts without points are skipped;
    /// elements left without parts are skipped too.
    pub fn from_map(map: &HdMap) -> Result<Self, CompileError> {
        Self::from_map_with_cell_size(map, DEFAULT_CELL_SIZE_M)
    }

    /// Compiles `map` with grid cells of `cell_size_m` (grown if the grid would exceed
    /// [`MAX_GRID_CELLS`]; a non-positive or non-finite size falls back to the default).
    pub fn from_map_with_cell_size(map: &HdMap, cell_size_m: f64) -> Result<Self, CompileError> {
        let name = map.name.as_str();
        let mut elements = Vec::with_capacity(map.elements.len());
        let mut parts: Vec<CompiledPart> = Vec::new();
        let mut points: Vec<[f64; 2]> = Vec::new();
        let mut extent = Extent {
            min_x_m: f64::INFINITY,
            min_y_m: f64::INFINITY,
            max_x_m: f64::NEG_INFINITY,
            max_y_m: f64::NEG_INFINITY,
        };
        for el in &map.elements {
            let first_part = parts.len();
            let element_index = to_u32(name, "elements", elements.len())?;
            for (pi, part) in el.parts.iter().enumerate() {
                if part.is_empty() {
                    continue;
                }
                let first_point = to_u32(name, "points", points.len())?;
                for (qi, p) in part.iter().enumerate() {
                    if !(p.x.is_finite() && p.y.is_finite()) {
                        return Err(CompileError::NonFinitePoint {
                            map: name.to_owned(),
                            element_id: el.id,
                            part: pi,
                            point: qi,
                        });
                    }
                    extent.min_x_m = extent.min_x_m.min(p.x);
                    extent.min_y_m = extent.min_y_m.min(p.y);
                    extent.max_x_m = extent.max_x_m.max(p.x);
                    extent.max_y_m = extent.max_y_m.max(p.y);
                    points.push([p.x, p.y]);
                }
                parts.push(CompiledPart {
                    element: element_index,
                    first_point,
                    point_count: to_u32(name, "points in one part", part.len())?,
                });
            }
            if parts.len() == first_part {
                continue;
            }
            elements.push(CompiledElement {
                id: el.id,
                class: el.class,
                shape: el.shape,
                dash: el.dash,
                ends_are_real: el.ends_are_real,
                first_part: to_u32(name, "parts", first_part)?,
                part_count: to_u32(name, "parts", parts.len() - first_part)?,
            });
        }
        to_u32(name, "points", points.len())?;
        to_u32(name, "parts", parts.len())?;
        if elements.is_empty() {
            return Err(CompileError::NoElements {
                map: name.to_owned(),
            });
        }
        // Lanelets count as mapped area: a lane bounded only by virtual lines is on the map
        // (an empty, `unconstrained` result there), not off it.
        for l in &map.lanelets {
            for (pi, p) in l.left.iter().chain(&l.right).enumerate() {
                if !(p.x.is_finite() && p.y.is_finite()) {
                    return Err(CompileError::NonFiniteLanelet {
                        map: name.to_owned(),
                        lanelet_id: l.id,
                        point: pi,
                    });
                }
                extent.min_x_m = extent.min_x_m.min(p.x);
                extent.min_y_m = extent.min_y_m.min(p.y);
                extent.max_x_m = extent.max_x_m.max(p.x);
                extent.max_y_m = extent.max_y_m.max(p.y);
            }
        }
        let grid = build_grid(name, &extent, &elements, &parts, &points, cell_size_m)?;
        Ok(Self {
            name: name.to_owned(),
            extent,
            elements,
            parts,
            points,
            grid,
        })
    }

    /// The source map's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Bounds of all element points and lanelet bounds; queries farther than
    /// [`OFF_MAP_MARGIN_M`](crate::query::OFF_MAP_MARGIN_M) outside it fail.
    pub fn extent(&self) -> Extent {
        self.extent
    }

    /// The elements, in source-map order.
    pub fn elements(&self) -> &[CompiledElement] {
        &self.elements
    }

    /// The parts of `element` as map-frame points (empty if `element` is from another map).
    pub fn parts<'a>(&'a self, element: &CompiledElement) -> impl Iterator<Item = &'a [[f64; 2]]> {
        let start = element.first_part as usize;
        let end = start.saturating_add(element.part_count as usize);
        self.parts
            .get(start..end)
            .unwrap_or(&[])
            .iter()
            .map(|p| self.part_points(p))
    }

    /// Grid cell size actually used (may exceed the requested size, see [`MAX_GRID_CELLS`]).
    pub fn cell_size_m(&self) -> f64 {
        self.grid.cell_size_m
    }

    /// Total number of parts (runs) over all elements.
    pub fn part_count(&self) -> usize {
        self.parts.len()
    }

    pub(crate) fn part_points(&self, part: &CompiledPart) -> &[[f64; 2]] {
        let start = part.first_point as usize;
        let end = start.saturating_add(part.point_count as usize);
        self.points.get(start..end).unwrap_or(&[])
    }
}

/// Builds the cell -> part lists.
fn build_grid(
    name: &str,
    extent: &Extent,
    elements: &[CompiledElement],
    parts: &[CompiledPart],
    points: &[[f64; 2]],
    cell_size_m: f64,
) -> Result<Grid, CompileError> {
    let mut cell = if cell_size_m.is_finite() && cell_size_m > 0.0 {
        cell_size_m
    } else {
        DEFAULT_CELL_SIZE_M
    };
    let dims = |cell: f64| {
        let cols = math::floor((extent.max_x_m - extent.min_x_m) / cell) + 1.0;
        let rows = math::floor((extent.max_y_m - extent.min_y_m) / cell) + 1.0;
        (cols, rows)
    };
    let (mut cols, mut rows) = dims(cell);
    while cols * rows > MAX_GRID_CELLS as f64 {
        cell *= 2.0;
        (cols, rows) = dims(cell);
    }
    let (cols, rows) = (cols as u32, rows as u32);
    let mut grid = Grid {
        origin_x_m: extent.min_x_m,
        origin_y_m: extent.min_y_m,
        cell_size_m: cell,
        cols,
        rows,
        cell_start: Vec::new(),
        cell_parts: Vec::new(),
    };

    let mut pairs: Vec<(u32, u32)> = Vec::new();
    let add_box = |part: u32, a: [f64; 2], b: [f64; 2], pairs: &mut Vec<(u32, u32)>| {
        let Some((x0, y0, x1, y1)) = grid.cell_range(
            a[0].min(b[0]),
            a[1].min(b[1]),
            a[0].max(b[0]),
            a[1].max(b[1]),
        ) else {
            return;
        };
        for cy in y0..=y1 {
            for cx in x0..=x1 {
                pairs.push((cy * cols + cx, part));
            }
        }
    };
    for (pi, part) in parts.iter().enumerate() {
        let pi = pi as u32;
        let start = part.first_point as usize;
        let pts = &points[start..start + part.point_count as usize];
        let closed = elements
            .get(part.element as usize)
            .is_some_and(|e| e.shape == Shape::Polygon && pts.len() > 2);
        if pts.len() == 1 {
            add_box(pi, pts[0], pts[0], &mut pairs);
        }
        let closing = closed.then(|| (pts[pts.len() - 1], pts[0]));
        for (a, b) in pts.windows(2).map(|w| (w[0], w[1])).chain(closing) {
            // Cut long segments so that each piece's bounding box stays near the segment.
            let len = math::hypot(b[0] - a[0], b[1] - a[1]);
            let pieces = math::ceil(len / cell).max(1.0) as usize;
            for k in 0..pieces {
                let t0 = k as f64 / pieces as f64;
                let t1 = (k + 1) as f64 / pieces as f64;
                let lerp = |t: f64| [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t];
                add_box(pi, lerp(t0), lerp(t1), &mut pairs);
            }
        }
    }
    pairs.sort_unstable();
    pairs.dedup();
    to_u32(name, "grid entries", pairs.len())?;
    let cells = cols as usize * rows as usize;
    let mut cell_start = vec![0u32; cells + 1];
    for &(c, _) in &pairs {
        cell_start[c as usize + 1] += 1;
    }
    for i in 0..cells {
        cell_start[i + 1] += cell_start[i];
    }
    grid.cell_start = cell_start;
    grid.cell_parts = pairs.into_iter().map(|(_, p)| p).collect();
    Ok(grid)
}

/// Hand-built maps for the unit tests of the runtime side.
#[cfg(test)]
pub(crate) mod test_support {
    use crate::element::{DashPhase, ElementClass, HdMap, MapElement, Shape};
    use nalgebra::Point2;
    use std::prelude::rust_2024::*;

    pub(crate) fn element(
        id: i64,
        class: ElementClass,
        shape: Shape,
        parts: &[&[[f64; 2]]],
    ) -> MapElement {
        MapElement {
            id,
            class,
            shape,
            parts: parts
                .iter()
                .map(|p| p.iter().map(|q| Point2::new(q[0], q[1])).collect())
                .collect(),
            ends_are_real: false,
            dash: DashPhase::Solid,
            boundary: None,
            width_m: 0.15,
            height_m: 0.0,
        }
    }

    pub(crate) fn map(elements: Vec<MapElement>) -> HdMap {
        HdMap::in_local_frame("test", elements, Vec::new())
    }
}

#[cfg(test)]
mod tests {
    use super::test_support::{element, map};
    use super::*;
    use nalgebra::Point2;
    use std::prelude::rust_2024::*;
    use std::vec;

    fn sample() -> HdMap {
        map(vec![
            element(
                1,
                ElementClass::Boundary,
                Shape::Polyline,
                &[&[[0.0, 0.0], [100.0, 0.0]]],
            ),
            element(
                2,
                ElementClass::Divider,
                Shape::Polyline,
                &[&[[0.0, 3.0], [3.0, 3.0]], &[[9.0, 3.0], [12.0, 3.0]]],
            ),
            element(
                3,
                ElementClass::Crossing,
                Shape::Polygon,
                &[&[[40.0, -5.0], [44.0, -5.0], [44.0, 5.0], [40.0, 5.0]]],
            ),
            element(4, ElementClass::Pole, Shape::Point, &[&[[50.0, 8.0]]]),
            element(5, ElementClass::StopLine, Shape::Polyline, &[&[]]),
        ])
    }

    #[test]
    fn compiles_extent_and_skips_empty() {
        let c = CompiledMap::from_map(&sample()).unwrap();
        // Element 5 has only an empty part and is dropped.
        assert_eq!(c.elements().len(), 4);
        assert_eq!(c.part_count(), 5);
        let e = c.extent();
        assert_eq!(
            (e.min_x_m, e.min_y_m, e.max_x_m, e.max_y_m),
            (0.0, -5.0, 100.0, 8.0)
        );
        assert_eq!(e.distance_outside_m(50.0, 0.0), 0.0);
        assert!((e.distance_outside_m(103.0, 12.0) - 5.0).abs() < 1e-12);
        let parts: Vec<_> = c.parts(&c.elements()[1]).collect();
        assert_eq!(
            parts,
            vec![
                &[[0.0, 3.0], [3.0, 3.0]][..],
                &[[9.0, 3.0], [12.0, 3.0]][..]
            ]
        );
    }

    #[test]
    fn grid_lists_every_touched_cell() {
        let c = CompiledMap::from_map(&sample()).unwrap();
        let g = &c.grid;
        assert_eq!((g.cols, g.rows), (7, 1));
        // The 100 m boundary (part 0) is in all 7 columns; the pole (part 4) only in column 3.
        for cx in 0..7 {
            assert!(g.cell(cx, 0).contains(&0), "column {cx}");
            assert_eq!(g.cell(cx, 0).contains(&4), cx == 3, "column {cx}");
        }
        assert!(g.cell(9, 9).is_empty());
    }

    #[test]
    fn lanelets_widen_the_extent() {
        use crate::element::{Lanelet, LaneletKind};
        let mut m = sample();
        let lanelet = |id, y: f64| Lanelet {
            id,
            kind: LaneletKind::Road,
            left: vec![Point2::new(-200.0, y + 3.0), Point2::new(0.0, y + 3.0)],
            right: vec![Point2::new(-200.0, y), Point2::new(0.0, y)],
            one_way: true,
        };
        m.lanelets.push(lanelet(77, -1.0));
        let e = CompiledMap::from_map(&m).unwrap().extent();
        assert_eq!((e.min_x_m, e.max_x_m), (-200.0, 100.0));
        let mut bad = lanelet(78, 0.0);
        bad.right[1].x = f64::INFINITY;
        m.lanelets.push(bad);
        let err = CompiledMap::from_map(&m).unwrap_err();
        assert!(matches!(
            err,
            CompileError::NonFiniteLanelet {
                lanelet_id: 78,
                point: 3,
                ..
            }
        ));
        assert!(err.to_string().contains("lanelet 78"), "{err}");
    }

    #[test]
    fn huge_extent_grows_cells() {
        let m = map(vec![
            element(1, ElementClass::Pole, Shape::Point, &[&[[0.0, 0.0]]]),
            element(2, ElementClass::Pole, Shape::Point, &[&[[1.0e6, 1.0e6]]]),
        ]);
        let c = CompiledMap::from_map(&m).unwrap();
        assert!(c.cell_size_m() > DEFAULT_CELL_SIZE_M);
        assert!((c.grid.cols as usize * c.grid.rows as usize) <= MAX_GRID_CELLS);
    }

    #[test]
    fn rejects_non_finite_and_empty() {
        let mut m = sample();
        m.elements[2].parts[0][1].y = f64::NAN;
        let err = CompiledMap::from_map(&m).unwrap_err();
        assert!(matches!(
            err,
            CompileError::NonFinitePoint {
                element_id: 3,
                part: 0,
                point: 1,
                ..
            }
        ));
        assert!(err.to_string().contains("element 3"), "{err}");
        let err = CompiledMap::from_map(&map(vec![])).unwrap_err();
        assert!(matches!(err, CompileError::NoElements { .. }));
        assert!(err.to_string().contains("'test'"), "{err}");
    }
}

impl CompileError {
    /// The kind of failure: a map that cannot be compiled (no elements, a non-finite point,
    /// too large) is the caller's input.
    pub fn kind(&self) -> ErrorKind {
        ErrorKind::Input
    }
}
