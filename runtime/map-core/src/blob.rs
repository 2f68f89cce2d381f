//! The compiled map as a file: what `bevloc-host map --compile` writes and the ECU loads at
//! start instead of parsing Lanelet2 XML (no XML parser, no projection, no compile on the car).
//!
//! Layout, little-endian (docs/formats/compiled-map.md):
//!
//! ```text
//! magic  b"BEVLOCMP"        8 bytes
//! format u32                [`BLOB_FORMAT_VERSION`]
//! length u64                payload bytes
//! sha256 [u8; 32]           of the payload
//! payload:
//!   name      u32 length + UTF-8
//!   extent    4 x f64       min x, min y, max x, max y (m)
//!   elements  u32 count, each: i64 id, u8 class, u8 shape, u8 dash, u8 ends_are_real,
//!             u32 first_part, u32 part_count
//!   parts     u32 count, each: u32 element, u32 first_point, u32 point_count
//!   points    u32 count, each: 2 x f64 (m)
//!   grid      3 x f64 origin x, origin y, cell size; u32 cols, u32 rows;
//!             u32 count + u32 cell starts; u32 count + u32 cell parts
//! ```
//!
//! [`CompiledMap::from_bytes`] checks the header, the checksum and every index before it
//! hands out a map, so a query on a loaded map cannot index out of bounds.

use alloc::borrow::ToOwned;
use alloc::format;
use alloc::string::String;
use alloc::vec::Vec;
#[cfg(feature = "std")]
use std::path::Path;

use bevloc_core::ErrorKind;
use sha2::{Digest, Sha256};

use crate::compiled::{CompiledElement, CompiledMap, CompiledPart, Extent, Grid, MAX_GRID_CELLS};
use crate::element::{DashPhase, ElementClass, Shape};

/// The first eight bytes of a compiled map file.
pub const BLOB_MAGIC: [u8; 8] = *b"BEVLOCMP";
/// The layout this runtime writes and reads; any change to it bumps the number.
pub const BLOB_FORMAT_VERSION: u32 = 1;
/// The file name ending the tools write and the ECU recognises.
pub const BLOB_EXTENSION: &str = "bevmap";

const HEADER_LEN: usize = 8 + 4 + 8 + 32;

/// Why a compiled map file cannot be used. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum BlobError {
    #[cfg(feature = "std")]
    #[error("{path}: cannot read: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: not a bevloc compiled map (it does not start with BEVLOCMP)")]
    NotABlob { path: String },
    #[error(
        "{path}: compiled map format {found}, this runtime reads format {BLOB_FORMAT_VERSION}: \
         compile it again with `bevloc-host map --map MAP.osm --compile {path}`"
    )]
    Version { path: String, found: u32 },
    #[error("{path}: truncated: {what} needs {need} bytes, {left} are left")]
    Truncated {
        path: String,
        what: &'static str,
        need: u64,
        left: u64,
    },
    #[error("{path}: the payload's SHA-256 is not the header's: the file is corrupt")]
    Checksum { path: String },
    #[error("{path}: field `{field}`: {reason}")]
    Field {
        path: String,
        field: String,
        reason: String,
    },
}

impl BlobError {
    /// The kind of failure: a file that cannot be read or is not a valid compiled map is the
    /// caller's input.
    pub fn kind(&self) -> ErrorKind {
        match self {
            #[cfg(feature = "std")]
            BlobError::Io { .. } => ErrorKind::Input,
            BlobError::NotABlob { .. }
            | BlobError::Version { .. }
            | BlobError::Truncated { .. }
            | BlobError::Checksum { .. }
            | BlobError::Field { .. } => ErrorKind::Input,
        }
    }
}

fn class_code(c: ElementClass) -> u8 {
    match c {
        ElementClass::Boundary => 0,
        ElementClass::Divider => 1,
        ElementClass::StopLine => 2,
        ElementClass::Crossing => 3,
        ElementClass::Pole => 4,
    }
}

fn class_of(code: u8) -> Option<ElementClass> {
    Some(match code {
        0 => ElementClass::Boundary,
        1 => ElementClass::Divider,
        2 => ElementClass::StopLine,
        3 => ElementClass::Crossing,
        4 => ElementClass::Pole,
        _ => return None,
    })
}

fn shape_code(s: Shape) -> u8 {
    match s {
        Shape::Point => 0,
        Shape::Polyline => 1,
        Shape::Polygon => 2,
    }
}

fn shape_of(code: u8) -> Option<Shape> {
    Some(match code {
        0 => Shape::Point,
        1 => Shape::Polyline,
        2 => Shape::Polygon,
        _ => return None,
    })
}

fn dash_code(d: DashPhase) -> u8 {
    match d {
        DashPhase::Solid => 0,
        DashPhase::Mapped => 1,
        DashPhase::Unmapped => 2,
    }
}

fn dash_of(code: u8) -> Option<DashPhase> {
    Some(match code {
        0 => DashPhase::Solid,
        1 => DashPhase::Mapped,
        2 => DashPhase::Unmapped,
        _ => return None,
    })
}

/// Appends little-endian values to the payload.
struct Writer(Vec<u8>);

impl Writer {
    fn u8(&mut self, v: u8) {
        self.0.push(v);
    }
    fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn i64(&mut self, v: i64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    /// A count; the compiled map's tables are all below `u32::MAX` (checked when compiled).
    fn count(&mut self, n: usize) {
        self.u32(n as u32);
    }
}

/// Reads little-endian values off the payload, naming what ran short.
struct Reader<'a> {
    bytes: &'a [u8],
    path: &'a str,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize, what: &'static str) -> Result<&'a [u8], BlobError> {
        if self.bytes.len() < n {
            return Err(BlobError::Truncated {
                path: self.path.into(),
                what,
                need: n as u64,
                left: self.bytes.len() as u64,
            });
        }
        let (head, rest) = self.bytes.split_at(n);
        self.bytes = rest;
        Ok(head)
    }
    fn array<const N: usize>(&mut self, what: &'static str) -> Result<[u8; N], BlobError> {
        let mut a = [0; N];
        a.copy_from_slice(self.take(N, what)?);
        Ok(a)
    }
    fn u8(&mut self, what: &'static str) -> Result<u8, BlobError> {
        Ok(self.take(1, what)?[0])
    }
    fn u32(&mut self, what: &'static str) -> Result<u32, BlobError> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }
    fn i64(&mut self, what: &'static str) -> Result<i64, BlobError> {
        Ok(i64::from_le_bytes(self.array(what)?))
    }
    fn f64(&mut self, what: &'static str) -> Result<f64, BlobError> {
        Ok(f64::from_le_bytes(self.array(what)?))
    }
    /// A count of records of `record_len` bytes, checked against what is left so that a
    /// corrupt count cannot make the reader reserve gigabytes.
    fn count(&mut self, what: &'static str, record_len: usize) -> Result<usize, BlobError> {
        let n = self.u32(what)? as usize;
        let need = n.saturating_mul(record_len);
        if need > self.bytes.len() {
            return Err(BlobError::Truncated {
                path: self.path.into(),
                what,
                need: need as u64,
                left: self.bytes.len() as u64,
            });
        }
        Ok(n)
    }
}

impl CompiledMap {
    /// The map as a compiled map file (header, checksum and payload).
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut w = Writer(Vec::new());
        w.count(self.name.len());
        w.0.extend_from_slice(self.name.as_bytes());
        let e = &self.extent;
        for v in [e.min_x_m, e.min_y_m, e.max_x_m, e.max_y_m] {
            w.f64(v);
        }
        w.count(self.elements.len());
        for el in &self.elements {
            w.i64(el.id);
            w.u8(class_code(el.class));
            w.u8(shape_code(el.shape));
            w.u8(dash_code(el.dash));
            w.u8(u8::from(el.ends_are_real));
            w.u32(el.first_part);
            w.u32(el.part_count);
        }
        w.count(self.parts.len());
        for p in &self.parts {
            w.u32(p.element);
            w.u32(p.first_point);
            w.u32(p.point_count);
        }
        w.count(self.points.len());
        for [x, y] in &self.points {
            w.f64(*x);
            w.f64(*y);
        }
        let g = &self.grid;
        w.f64(g.origin_x_m);
        w.f64(g.origin_y_m);
        w.f64(g.cell_size_m);
        w.u32(g.cols);
        w.u32(g.rows);
        for table in [&g.cell_start, &g.cell_parts] {
            w.count(table.len());
            for v in table {
                w.u32(*v);
            }
        }
        let payload = w.0;
        let mut out = Vec::with_capacity(HEADER_LEN + payload.len());
        out.extend_from_slice(&BLOB_MAGIC);
        out.extend_from_slice(&BLOB_FORMAT_VERSION.to_le_bytes());
        out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
        out.extend_from_slice(&Sha256::digest(&payload));
        out.extend_from_slice(&payload);
        out
    }

    /// Writes [`CompiledMap::to_bytes`] to `path`.
    #[cfg(feature = "std")]
    pub fn save(&self, path: &Path) -> std::io::Result<()> {
        std::fs::write(path, self.to_bytes())
    }

    /// Reads a compiled map file.
    #[cfg(feature = "std")]
    pub fn load(path: &Path) -> Result<CompiledMap, BlobError> {
        let name = alloc::string::ToString::to_string(&path.display());
        let bytes = std::fs::read(path).map_err(|source| BlobError::Io {
            path: name.clone(),
            source,
        })?;
        CompiledMap::from_bytes(&bytes, &name)
    }

    /// Parses and checks a compiled map file's bytes; `path` names where they came from (the
    /// file, on a host) in errors.
    pub fn from_bytes(bytes: &[u8], path: &str) -> Result<CompiledMap, BlobError> {
        let mut r = Reader { bytes, path };
        let magic: [u8; 8] = r
            .array("the magic")
            .map_err(|_| BlobError::NotABlob { path: path.into() })?;
        if magic != BLOB_MAGIC {
            return Err(BlobError::NotABlob { path: path.into() });
        }
        let version = r.u32("the format version")?;
        if version != BLOB_FORMAT_VERSION {
            return Err(BlobError::Version {
                path: path.into(),
                found: version,
            });
        }
        let len = u64::from_le_bytes(r.array("the payload length")?);
        let sum: [u8; 32] = r.array("the checksum")?;
        let payload_len = usize::try_from(len).unwrap_or(usize::MAX);
        let payload = r.take(payload_len, "the payload")?;
        if !r.bytes.is_empty() {
            return Err(field(
                path,
                "length",
                format!("{} bytes after the payload", r.bytes.len()),
            ));
        }
        if Sha256::digest(payload).as_slice() != sum {
            return Err(BlobError::Checksum { path: path.into() });
        }
        let map = parse_payload(&mut Reader {
            bytes: payload,
            path,
        })?;
        check(&map, path)?;
        Ok(map)
    }
}

fn field(path: &str, field: &str, reason: String) -> BlobError {
    BlobError::Field {
        path: path.into(),
        field: field.to_owned(),
        reason,
    }
}

fn parse_payload(r: &mut Reader<'_>) -> Result<CompiledMap, BlobError> {
    let path = r.path;
    let n = r.count("name", 1)?;
    let name = core::str::from_utf8(r.take(n, "name")?)
        .map_err(|e| field(path, "name", format!("not UTF-8: {e}")))?
        .to_owned();
    let extent = Extent {
        min_x_m: r.f64("extent")?,
        min_y_m: r.f64("extent")?,
        max_x_m: r.f64("extent")?,
        max_y_m: r.f64("extent")?,
    };
    let n = r.count("elements", 20)?;
    let mut elements = Vec::with_capacity(n);
    for i in 0..n {
        let id = r.i64("elements")?;
        let (c, s, d, ends) = (
            r.u8("elements")?,
            r.u8("elements")?,
            r.u8("elements")?,
            r.u8("elements")?,
        );
        let bad = |what: &str, v: u8| {
            field(
                path,
                &format!("elements[{i}].{what}"),
                format!("{v} is not a valid code"),
            )
        };
        elements.push(CompiledElement {
            id,
            class: class_of(c).ok_or_else(|| bad("class", c))?,
            shape: shape_of(s).ok_or_else(|| bad("shape", s))?,
            dash: dash_of(d).ok_or_else(|| bad("dash", d))?,
            ends_are_real: match ends {
                0 => false,
                1 => true,
                v => return Err(bad("ends_are_real", v)),
            },
            first_part: r.u32("elements")?,
            part_count: r.u32("elements")?,
        });
    }
    let n = r.count("parts", 12)?;
    let mut parts = Vec::with_capacity(n);
    for _ in 0..n {
        parts.push(CompiledPart {
            element: r.u32("parts")?,
            first_point: r.u32("parts")?,
            point_count: r.u32("parts")?,
        });
    }
    let n = r.count("points", 16)?;
    let mut points = Vec::with_capacity(n);
    for _ in 0..n {
        points.push([r.f64("points")?, r.f64("points")?]);
    }
    let (origin_x_m, origin_y_m, cell_size_m) = (r.f64("grid")?, r.f64("grid")?, r.f64("grid")?);
    let (cols, rows) = (r.u32("grid")?, r.u32("grid")?);
    let mut tables = [Vec::new(), Vec::new()];
    for (table, what) in tables
        .iter_mut()
        .zip(["grid.cell_start", "grid.cell_parts"])
    {
        let n = r.count(what, 4)?;
        table.reserve_exact(n);
        for _ in 0..n {
            table.push(r.u32(what)?);
        }
    }
    if !r.bytes.is_empty() {
        return Err(field(
            path,
            "payload",
            format!("{} bytes after the grid", r.bytes.len()),
        ));
    }
    let [cell_start, cell_parts] = tables;
    Ok(CompiledMap {
        name,
        extent,
        elements,
        parts,
        points,
        grid: Grid {
            origin_x_m,
            origin_y_m,
            cell_size_m,
            cols,
            rows,
            cell_start,
            cell_parts,
        },
    })
}

/// Every index in range and every number finite: what a query relies on.
fn check(m: &CompiledMap, path: &str) -> Result<(), BlobError> {
    let e = &m.extent;
    if ![e.min_x_m, e.min_y_m, e.max_x_m, e.max_y_m]
        .iter()
        .all(|v| v.is_finite())
        || e.min_x_m > e.max_x_m
        || e.min_y_m > e.max_y_m
    {
        return Err(field(
            path,
            "extent",
            format!("{e:?} is not a finite, ordered box"),
        ));
    }
    if m.elements.is_empty() {
        return Err(field(path, "elements", "no elements".into()));
    }
    let mut next_part = 0u64;
    for (i, el) in m.elements.iter().enumerate() {
        let (first, count) = (u64::from(el.first_part), u64::from(el.part_count));
        // Parts of one element are contiguous and in element order (the compiler's layout).
        if first != next_part || count == 0 || first + count > m.parts.len() as u64 {
            return Err(field(
                path,
                &format!("elements[{i}]"),
                format!(
                    "parts {first}..{} do not follow on from {next_part} within {} parts",
                    first + count,
                    m.parts.len()
                ),
            ));
        }
        next_part = first + count;
    }
    if next_part != m.parts.len() as u64 {
        return Err(field(
            path,
            "parts",
            format!("{} parts, the elements own {next_part}", m.parts.len()),
        ));
    }
    for (i, p) in m.parts.iter().enumerate() {
        let el = m.elements.get(p.element as usize);
        let owns = el
            .is_some_and(|el| (el.first_part..el.first_part + el.part_count).contains(&(i as u32)));
        let end = u64::from(p.first_point) + u64::from(p.point_count);
        if !owns || p.point_count == 0 || end > m.points.len() as u64 {
            return Err(field(
                path,
                &format!("parts[{i}]"),
                format!(
                    "element {} points {}..{end} is not an owning element and a range within {} points",
                    p.element,
                    p.first_point,
                    m.points.len()
                ),
            ));
        }
    }
    if let Some(i) = m
        .points
        .iter()
        .position(|[x, y]| !(x.is_finite() && y.is_finite()))
    {
        return Err(field(path, &format!("points[{i}]"), "not finite".into()));
    }
    let g = &m.grid;
    if !(g.origin_x_m.is_finite() && g.origin_y_m.is_finite()) {
        return Err(field(path, "grid.origin", "not finite".into()));
    }
    if !(g.cell_size_m.is_finite() && g.cell_size_m > 0.0) {
        return Err(field(
            path,
            "grid.cell_size",
            format!("{} is not a positive size", g.cell_size_m),
        ));
    }
    let cells = u64::from(g.cols) * u64::from(g.rows);
    if g.cols == 0 || g.rows == 0 || cells > MAX_GRID_CELLS as u64 {
        return Err(field(
            path,
            "grid",
            format!("{} x {} cells (limit {MAX_GRID_CELLS})", g.cols, g.rows),
        ));
    }
    let starts = &g.cell_start;
    if starts.len() as u64 != cells + 1
        || starts.first() != Some(&0)
        || starts.windows(2).any(|w| w[0] > w[1])
        || starts.last().map(|&v| v as usize) != Some(g.cell_parts.len())
    {
        return Err(field(
            path,
            "grid.cell_start",
            format!(
                "is not {} rising offsets from 0 to {}",
                cells + 1,
                g.cell_parts.len()
            ),
        ));
    }
    if let Some(i) = g
        .cell_parts
        .iter()
        .position(|&p| p as usize >= m.parts.len())
    {
        return Err(field(
            path,
            &format!("grid.cell_parts[{i}]"),
            format!("part {} of {}", g.cell_parts[i], m.parts.len()),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::compiled::test_support::{element, map};
    use crate::{BevRange, LocalMap};
    use alloc::string::ToString;
    use nalgebra::{Isometry2, Vector2};
    use std::format;
    use std::prelude::rust_2024::*;

    /// A street grid with every class and shape, so every table of the file has rows. (The
    /// bundled Tokyo map round-trips in bevloc-map's tests/bundled_maps.rs.)
    fn fixture() -> CompiledMap {
        let mut elements = Vec::new();
        for k in 0..6 {
            let y = f64::from(k) * 12.0;
            elements.push(element(
                10 + i64::from(k),
                ElementClass::Boundary,
                Shape::Polyline,
                &[&[[0.0, y], [60.0, y + 1.0], [120.0, y]]],
            ));
            let mut divider = element(
                20 + i64::from(k),
                ElementClass::Divider,
                Shape::Polyline,
                &[
                    &[[0.0, y + 6.0], [3.0, y + 6.0]],
                    &[[9.0, y + 6.0], [12.0, y + 6.0]],
                ],
            );
            divider.dash = DashPhase::Mapped;
            divider.ends_are_real = true;
            elements.push(divider);
            elements.push(element(
                30 + i64::from(k),
                ElementClass::StopLine,
                Shape::Polyline,
                &[&[[40.0, y + 1.0], [40.0, y + 5.0]]],
            ));
            elements.push(element(
                40 + i64::from(k),
                ElementClass::Crossing,
                Shape::Polygon,
                &[&[[50.0, y], [54.0, y], [54.0, y + 6.0], [50.0, y + 6.0]]],
            ));
            elements.push(element(
                50 + i64::from(k),
                ElementClass::Pole,
                Shape::Point,
                &[&[[70.0, y + 7.0]]],
            ));
        }
        CompiledMap::from_map(&map(elements)).unwrap()
    }

    const P: &str = "t.bevmap";

    /// Rewrites the checksum after a payload edit, so the structural checks are reached.
    fn reseal(b: &mut [u8]) {
        let sum = Sha256::digest(&b[HEADER_LEN..]);
        b[20..52].copy_from_slice(&sum);
    }

    #[test]
    fn a_compiled_map_round_trips_and_queries_the_same() {
        let m = fixture();
        let bytes = m.to_bytes();
        let back = CompiledMap::from_bytes(&bytes, P).unwrap();
        assert_eq!(back, m);
        let e = m.extent();
        let pose = Isometry2::new(
            Vector2::new((e.min_x_m + e.max_x_m) / 2.0, (e.min_y_m + e.max_y_m) / 2.0),
            0.3,
        );
        let range = BevRange::PAPER;
        let (mut a, mut b) = (LocalMap::new_boxed(), LocalMap::new_boxed());
        let sa = m.query(&pose, &range, &mut a).unwrap();
        let sb = back.query(&pose, &range, &mut b).unwrap();
        assert_eq!(sa, sb);
        assert!(a.len() > 0);
        assert_eq!(format!("{a:?}"), format!("{b:?}"));
    }

    #[test]
    fn damaged_files_are_refused_naming_what_is_wrong() {
        let good = fixture().to_bytes();
        let err = |b: &[u8]| CompiledMap::from_bytes(b, P).unwrap_err();
        assert!(matches!(err(b"<?xml version"), BlobError::NotABlob { .. }));
        let mut b = good.clone();
        b[8] = 9;
        let e = err(&b);
        assert!(matches!(e, BlobError::Version { found: 9, .. }), "{e}");
        assert!(e.to_string().contains("bevloc-host map"), "{e}");
        let e = err(&good[..good.len() - 5]);
        assert!(matches!(e, BlobError::Truncated { .. }), "{e}");
        let mut b = good.clone();
        let last = b.len() - 1;
        b[last] ^= 1;
        assert!(matches!(err(&b), BlobError::Checksum { .. }));
        // A bad element class with a valid checksum: the structural check names the field.
        let mut b = good.clone();
        let name_len = u32::from_le_bytes(b[HEADER_LEN..HEADER_LEN + 4].try_into().unwrap());
        let first_class = HEADER_LEN + 4 + name_len as usize + 32 + 4 + 8;
        b[first_class] = 77;
        reseal(&mut b);
        let e = err(&b);
        assert!(e.to_string().contains("elements[0].class"), "{e}");
        assert_eq!(e.kind(), ErrorKind::Input);
    }

    #[test]
    fn indices_out_of_range_are_refused() {
        let mut m = fixture();
        let n = m.parts.len() as u32;
        m.grid.cell_parts[0] = n;
        let e = CompiledMap::from_bytes(&m.to_bytes(), P).unwrap_err();
        assert!(e.to_string().contains("grid.cell_parts[0]"), "{e}");
        let mut m = fixture();
        m.parts[0].point_count = u32::MAX;
        let e = CompiledMap::from_bytes(&m.to_bytes(), P).unwrap_err();
        assert!(e.to_string().contains("parts[0]"), "{e}");
    }
}
