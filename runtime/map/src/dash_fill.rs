//! The training world's dashes: dashed dividers whose dashes the map does not place get their
//! dashes placed, at the phase the simulator paints them, so that the map handed to the
//! network holds every dash end the cameras see.
//!
//! [`with_unmapped_dashes_mapped`] is a pure function of a loaded map: the `.osm` files stay as
//! published, and a map loaded from them keeps its [`DashPhase::Unmapped`] dividers. The variant
//! it returns is the one the simulator renders and the one it gives the network
//! (`bevloc_sim::sim_world`).
//!
//! Rules, per part of an `Unmapped` divider (one part for every loader-built one):
//! - **Pattern.** Arc length `s` runs from the part's first point; paint lies where
//!   `(s + phase) mod period < dash` ([`DashPattern::painted_spans`]), `phase` from the element
//!   id ([`DashPattern::phase_m`]). This is the rule the renderer applied to `Unmapped` lines
//!   before this variant existed, with the same constants ([`DashPattern::UNMAPPED`]: 3 m dash,
//!   6 m gap) and the same id hash ([`hash64`]), so the rendered paint does not move.
//! - **Dashes cut by the line's end** are kept as far as the line goes, as `build/dash.rs`
//!   does for a way that ends inside a dash: where exactly one other converted part is cut at
//!   the same point (two ways sharing a node, either drawing direction), the two pieces are
//!   joined into one dash ([`crate::build::dash::stitch`], kept by the element holding the
//!   longer piece); an unpaired cut end stays the dash's end (the line stops there, or goes on
//!   as another kind of line). A piece cut at both ends (a way shorter than the dash, wholly
//!   inside it) is not joined and keeps both ends.
//! - **Vertices next to a dash end.** An interior vertex closer to a dash end than the line's
//!   half-width is dropped (the line's width, at least [`MIN_CLEARANCE_M`]): the renderer's
//!   round join at a vertex would paint past the dash's flat end there (Karlsruhe 44030, a
//!   0.25 m line with a vertex 3.4 cm before a dash end: paint 9 cm past it). The chord that
//!   replaces the two short segments stays within that half-width of the line.
//! - Pieces shorter than 1 mm are dropped; an element left without dashes (a short way inside
//!   a gap) is dropped, since nothing of it is painted.
//! - The converted element is [`DashPhase::Mapped`] with `ends_are_real = true`, like a
//!   loader-built mapped divider; everything else about it (id, width) is kept. Solid and
//!   already mapped dividers, and every other element, are returned unchanged and in order.

use std::collections::HashMap;

use nalgebra::Point2;

use crate::build::dash::{DashPart, stitch};
use crate::element::{DashPhase, ElementClass, HdMap, MapElement};

/// Dashes shorter than this are not kept (the loader's rule for mapped dashes).
const MIN_DASH_M: f64 = 1e-3;
/// Half of the renderer's default line width (0.12 m): the least clearance kept between a dash
/// end and the nearest interior vertex.
const MIN_CLEARANCE_M: f64 = 0.06;
/// Cut ends closer than this are the same point (ways sharing a node have equal coordinates).
const SAME_POINT_M: f64 = 1e-3;

/// A regular dash pattern: `dash_m` of paint every `period_m`, at a phase drawn from the id.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DashPattern {
    dash_m: f64,
    period_m: f64,
}

impl DashPattern {
    /// The pattern of dashed lines whose dashes the map does not place: 3 m dash, 6 m gap.
    pub const UNMAPPED: DashPattern = DashPattern {
        dash_m: 3.0,
        period_m: 9.0,
    };

    /// A pattern; `None` unless `0 < dash_m < period_m`, both finite, and the period at least
    /// 1 mm (phases are drawn in whole millimetres).
    pub fn new(dash_m: f64, period_m: f64) -> Option<DashPattern> {
        (dash_m.is_finite() && period_m.is_finite() && dash_m > 0.0 && dash_m < period_m)
            .then_some(DashPattern { dash_m, period_m })
            .filter(|p| p.period_mm() >= 1)
    }

    pub fn dash_m(&self) -> f64 {
        self.dash_m
    }

    pub fn period_m(&self) -> f64 {
        self.period_m
    }

    fn period_mm(&self) -> u64 {
        (self.period_m * 1000.0).round() as u64
    }

    /// The phase of element `id`, in `[0, period)`, in whole millimetres: deterministic, and
    /// independent between ids.
    pub fn phase_m(&self, id: i64) -> f64 {
        (hash64(id as u64) % self.period_mm()) as f64 / 1000.0
    }

    /// The painted stretches `[s0, s1]` of a line `length_m` long at `phase_m`, in order, each
    /// clipped to the line, with whether it was clipped at the line's start / end (the dash
    /// begins before the line or goes on past it).
    pub fn painted_spans(&self, phase_m: f64, length_m: f64) -> Vec<Span> {
        let mut out = Vec::new();
        if !(length_m > 0.0) || !phase_m.is_finite() {
            return out;
        }
        let phase = phase_m.rem_euclid(self.period_m);
        // Dash k covers [k * period - phase, k * period - phase + dash).
        let mut start = -phase;
        if start + self.dash_m <= 0.0 {
            start += self.period_m;
        }
        while start < length_m {
            let end = start + self.dash_m;
            out.push(Span {
                s0: start.max(0.0),
                s1: end.min(length_m),
                cut_at_start: start < 0.0,
                cut_at_end: end > length_m,
            });
            start += self.period_m;
        }
        out
    }
}

/// One painted stretch along a line's arc length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Span {
    pub s0: f64,
    pub s1: f64,
    /// The dash begins before the line's first point.
    pub cut_at_start: bool,
    /// The dash goes on past the line's last point.
    pub cut_at_end: bool,
}

/// SplitMix64 finaliser: a well-mixed hash of an id. The dash phase of [`DashPattern::phase_m`];
/// the simulator uses the same function for its other per-element choices.
pub fn hash64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The map with every [`DashPhase::Unmapped`] divider turned into a [`DashPhase::Mapped`] one
/// whose parts are the dashes of `pattern` (module rules). A map without unmapped dividers
/// comes back equal to itself.
pub fn with_unmapped_dashes_mapped(map: &HdMap, pattern: &DashPattern) -> HdMap {
    let unmapped =
        |e: &MapElement| e.class == ElementClass::Divider && e.dash == DashPhase::Unmapped;
    // Dashes per converted element (index into `converted`), with cut ends keyed by point.
    let mut keys = PointKeys::default();
    let mut converted: Vec<Vec<DashPart>> = Vec::new();
    for e in map.elements.iter().filter(|e| unmapped(e)) {
        let phase = pattern.phase_m(e.id);
        let clearance = if e.width_m.is_finite() {
            (e.width_m * 0.5).clamp(MIN_CLEARANCE_M, 0.5)
        } else {
            MIN_CLEARANCE_M
        };
        let mut dashes = Vec::new();
        for part in &e.parts {
            let line = clean_polyline(part);
            let s = arc_lengths(&line);
            let length = s.last().copied().unwrap_or(0.0);
            for span in pattern.painted_spans(phase, length) {
                let points = clear_ends(sub_polyline(&line, &s, span.s0, span.s1), clearance);
                if span.s1 - span.s0 < MIN_DASH_M || points.len() < 2 {
                    continue;
                }
                dashes.push(DashPart {
                    open_start: span.cut_at_start.then(|| keys.key(points[0])),
                    open_end: span.cut_at_end.then(|| keys.key(points[points.len() - 1])),
                    points,
                });
            }
        }
        converted.push(dashes);
    }
    stitch(&mut converted);

    let mut converted = converted.into_iter();
    let mut elements = Vec::with_capacity(map.elements.len());
    for e in &map.elements {
        if !unmapped(e) {
            elements.push(e.clone());
            continue;
        }
        let parts: Vec<Vec<Point2<f64>>> = converted
            .next()
            .unwrap_or_default()
            .into_iter()
            .map(|d| d.points)
            .collect();
        if parts.is_empty() {
            continue;
        }
        elements.push(MapElement {
            parts,
            dash: DashPhase::Mapped,
            ends_are_real: true,
            ..e.clone()
        });
    }
    HdMap {
        elements,
        ..map.clone()
    }
}

/// Small integer keys for cut-end points, equal for points within [`SAME_POINT_M`] (on a grid
/// of that size; two ways' copies of one node are bit-identical, so the grid edge is moot).
#[derive(Default)]
struct PointKeys {
    ids: HashMap<(i64, i64), i64>,
}

impl PointKeys {
    fn key(&mut self, p: Point2<f64>) -> i64 {
        let cell = (
            (p.x / SAME_POINT_M).round() as i64,
            (p.y / SAME_POINT_M).round() as i64,
        );
        let next = self.ids.len() as i64;
        *self.ids.entry(cell).or_insert(next)
    }
}

/// Finite points with consecutive duplicates (closer than 0.1 mm) removed: the cleaning the
/// renderer applies to every polyline, so that arc lengths here agree with the paint.
pub fn clean_polyline(points: &[Point2<f64>]) -> Vec<Point2<f64>> {
    let mut out: Vec<Point2<f64>> = Vec::with_capacity(points.len());
    for p in points {
        if !(p.x.is_finite() && p.y.is_finite()) {
            continue;
        }
        if out.last().is_some_and(|q| (p - q).norm() < 1e-4) {
            continue;
        }
        out.push(*p);
    }
    out
}

/// Cumulative arc length at each point.
fn arc_lengths(points: &[Point2<f64>]) -> Vec<f64> {
    let mut acc = 0.0;
    let mut s = Vec::with_capacity(points.len());
    for (i, p) in points.iter().enumerate() {
        if i > 0 {
            acc += (p - points[i - 1]).norm();
        }
        s.push(acc);
    }
    s
}

/// The stretch of a polyline between arc lengths `s0 <= s1`: its end points and the vertices
/// strictly between them.
fn sub_polyline(points: &[Point2<f64>], s: &[f64], s0: f64, s1: f64) -> Vec<Point2<f64>> {
    let at = |t: f64| -> Point2<f64> {
        // The line's own end points exactly, so that cut ends of ways sharing a node compare
        // equal.
        if t <= 0.0 {
            return points[0];
        }
        if t >= s[s.len() - 1] {
            return points[points.len() - 1];
        }
        let i = s.partition_point(|&v| v <= t).clamp(1, points.len() - 1);
        let (a, b) = (points[i - 1], points[i]);
        let l = s[i] - s[i - 1];
        if l > 0.0 {
            a + (b - a) * ((t - s[i - 1]) / l).clamp(0.0, 1.0)
        } else {
            a
        }
    };
    if points.len() < 2 {
        return Vec::new();
    }
    let mut out = vec![at(s0)];
    for (p, &sv) in points.iter().zip(s) {
        if sv > s0 + 1e-9 && sv < s1 - 1e-9 {
            out.push(*p);
        }
    }
    out.push(at(s1));
    out
}

/// The polyline without the interior vertices closer than `clearance` to either end.
fn clear_ends(points: Vec<Point2<f64>>, clearance: f64) -> Vec<Point2<f64>> {
    let n = points.len();
    if n <= 2 {
        return points;
    }
    let (first, last) = (points[0], points[n - 1]);
    let mut out = Vec::with_capacity(n);
    out.push(first);
    out.extend(
        points[1..n - 1]
            .iter()
            .filter(|p| (*p - first).norm() >= clearance && (*p - last).norm() >= clearance),
    );
    out.push(last);
    out
}

#[cfg(test)]
mod tests;
