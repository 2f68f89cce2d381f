//! The model's map input: a [`LocalMap`] written VectorNet-style into a fixed tensor of
//! [`MAX_ELEMENTS`] elements x [`MAX_VECTORS`] vectors x [`ATTRS`] attributes, with masks.
//!
//! # Attributes of one vector
//!
//! A vector joins two adjacent (resampled) points of one element:
//!
//! | index | name | value |
//! |---|---|---|
//! | 0 | x_start | `(x - cx) / hx`: forward, normalized to [-1, 1] by the range half-length (`hx` = 30 m, `cx` = 0 for [`BevRange::PAPER`]) |
//! | 1 | y_start | `(y - cy) / hy`: left, normalized by the range half-width (`hy` = 15 m, `cy` = 0) |
//! | 2 | x_end | as 0, for the end point |
//! | 3 | y_end | as 1, for the end point |
//! | 4 | shape | [`shape_code`]: point 0, polyline 0.5, polygon 1 (shape index / 2) |
//! | 5 | class | [`class_code`]: boundary 0, divider 0.25, stop line 0.5, crossing 0.75, pole 1 (class index / 4) |
//! | 6 | start_is_real | 1 if the start point is a physical end (dash end, stop-line end, pole), else 0 |
//! | 7 | end_is_real | the same for the end point |
//!
//! A zero attribute is a valid code (boundary, point), so padding is told apart only by the
//! masks: `element_mask[e]` is 1 for a written element, `vector_mask[e][v]` is 1 for a written
//! vector; everything unwritten is 0. Vectors of an element are contiguous from index 0.
//!
//! # Resampling
//!
//! Each run is first simplified: a vertex is dropped when the line through it stays within
//! [`BEND_TOLERANCE_M`] of the chord that skips it, so vertices are kept where the line bends
//! and run ends are always kept. Each remaining segment is then cut into equal pieces no longer
//! than [`MAX_VECTOR_LENGTH_M`] (60 m of line fits in 60 vectors). A point (pole) is one vector
//! with start == end. The runs of one element follow each other; a gap between two dashes is
//! simply no vector, so the next vector starts at the next dash's start and the dash ends keep
//! their flags. Only a run's first vector carries its start flag and its last its end flag.
//!
//! # Which elements are kept, and splitting
//!
//! Elements are ordered deterministically and written in that order until the slots run out:
//! 1. tier 1 before tier 2. Tier 1: longitudinal cues, i.e. stop lines, crossings, poles, and
//!    every element with a real run end in range (mapped dash ends). Tier 2: everything else;
//! 2. then by the nearest distance from the vehicle origin to the element's runs, in whole
//!    centimetres ([`DISTANCE_KEY_STEP_M`]);
//! 3. then by element id, then by position in the local map.
//!
//! An element needing more than [`MAX_VECTORS`] vectors continues in the next free slot (same
//! class and shape codes; the vector at the cut keeps its flags), so it occupies several
//! elements of the tensor. When the last slot fills in the middle of an element, the rest of
//! its vectors are dropped and counted. Everything left out is counted in [`EncodeStats`].

use alloc::boxed::Box;
use alloc::vec::Vec;

use crate::math;
use heapless::Vec as HVec;

use crate::element::{ElementClass, Shape};
use crate::query::{BevRange, LocalMap, MAX_QUERY_ELEMENTS};

/// Elements (polylines) in the tensor, as in the paper (defined in `bevloc-core`).
pub const MAX_ELEMENTS: usize = bevloc_core::MAP_ELEMENTS;
/// Vectors per element, as in the paper (defined in `bevloc-core`).
pub const MAX_VECTORS: usize = bevloc_core::MAP_VECTORS;
/// Attributes per vector (see the module docs; defined in `bevloc-core`).
pub const ATTRS: usize = bevloc_core::MAP_ATTRS;

/// Longest vector after resampling, in metres.
pub const MAX_VECTOR_LENGTH_M: f32 = 1.0;
/// A vertex closer than this to the chord that skips it is dropped before resampling.
/// 5 cm is a third of a line's width and far below the BEV cell size.
pub const BEND_TOLERANCE_M: f32 = 0.05;
/// The distance of the sort key is compared in steps of this size (floor of distance / step):
/// elements within a step of each other, typically two ways sharing the node nearest the
/// vehicle, are ordered by id. An exact f32 distance would let a one-ulp change of the points
/// (a re-framed local map, `LocalMap::reframe`) swap such a pair.
pub const DISTANCE_KEY_STEP_M: f32 = 0.01;
/// At most this many vertices are merged into one chord, which bounds the simplification cost.
const MAX_MERGED_VERTICES: usize = 64;

/// Shape of the `data` tensor, C order.
pub const DATA_SHAPE: [usize; 3] = [MAX_ELEMENTS, MAX_VECTORS, ATTRS];
/// Shape of the `element_mask` tensor.
pub const ELEMENT_MASK_SHAPE: [usize; 1] = [MAX_ELEMENTS];
/// Shape of the `vector_mask` tensor, C order.
pub const VECTOR_MASK_SHAPE: [usize; 2] = [MAX_ELEMENTS, MAX_VECTORS];

/// Index of each attribute in a vector.
pub mod attr {
    /// Normalized forward coordinate of the start point.
    pub const X_START: usize = 0;
    /// Normalized left coordinate of the start point.
    pub const Y_START: usize = 1;
    /// Normalized forward coordinate of the end point.
    pub const X_END: usize = 2;
    /// Normalized left coordinate of the end point.
    pub const Y_END: usize = 3;
    /// [`shape_code`](super::shape_code).
    pub const SHAPE: usize = 4;
    /// [`class_code`](super::class_code).
    pub const CLASS: usize = 5;
    /// 1 if the start point is a real end.
    pub const START_IS_REAL: usize = 6;
    /// 1 if the end point is a real end.
    pub const END_IS_REAL: usize = 7;
}

/// Class as one scalar in [0, 1]: its index in [`ElementClass::ALL`] divided by 4.
pub fn class_code(class: ElementClass) -> f32 {
    match class {
        ElementClass::Boundary => 0.0,
        ElementClass::Divider => 0.25,
        ElementClass::StopLine => 0.5,
        ElementClass::Crossing => 0.75,
        ElementClass::Pole => 1.0,
    }
}

/// Shape as one scalar in [0, 1]: point 0, polyline 0.5, polygon 1.
pub fn shape_code(shape: Shape) -> f32 {
    match shape {
        Shape::Point => 0.0,
        Shape::Polyline => 0.5,
        Shape::Polygon => 1.0,
    }
}

/// The map tensor and its masks (see the module docs). About 145 KiB: allocate it once.
#[derive(Clone, PartialEq)]
pub struct MapTensor {
    pub data: [[[f32; ATTRS]; MAX_VECTORS]; MAX_ELEMENTS],
    pub element_mask: [f32; MAX_ELEMENTS],
    pub vector_mask: [[f32; MAX_VECTORS]; MAX_ELEMENTS],
}

/// The three tensors of a [`MapTensor`] as flat C-order slices, for writing out.
#[derive(Debug, Clone, Copy)]
pub struct MapTensorFlat<'a> {
    /// [`DATA_SHAPE`] values.
    pub data: &'a [f32],
    /// [`ELEMENT_MASK_SHAPE`] values.
    pub element_mask: &'a [f32],
    /// [`VECTOR_MASK_SHAPE`] values.
    pub vector_mask: &'a [f32],
}

/// The three tensors as mutable views into someone else's buffers: the encoder writes the
/// head's input tensors in place through this, with no copy per step.
#[derive(Debug)]
pub struct MapTensorMut<'a> {
    pub data: &'a mut [[[f32; ATTRS]; MAX_VECTORS]; MAX_ELEMENTS],
    pub element_mask: &'a mut [f32; MAX_ELEMENTS],
    pub vector_mask: &'a mut [[f32; MAX_VECTORS]; MAX_ELEMENTS],
}

impl<'a> MapTensorMut<'a> {
    /// Views flat C-order buffers (an engine's input tensors) as the map tensor; `None` when a
    /// length is not the layout's ([`DATA_SHAPE`], [`ELEMENT_MASK_SHAPE`], [`VECTOR_MASK_SHAPE`]).
    pub fn from_flat(
        data: &'a mut [f32],
        element_mask: &'a mut [f32],
        vector_mask: &'a mut [f32],
    ) -> Option<Self> {
        let (data, []) = data.as_chunks_mut::<ATTRS>() else {
            return None;
        };
        let (data, []) = data.as_chunks_mut::<MAX_VECTORS>() else {
            return None;
        };
        let (vector_mask, []) = vector_mask.as_chunks_mut::<MAX_VECTORS>() else {
            return None;
        };
        Some(Self {
            data: data.try_into().ok()?,
            element_mask: element_mask.try_into().ok()?,
            vector_mask: vector_mask.try_into().ok()?,
        })
    }

    /// Resets to all zeros.
    pub fn clear(&mut self) {
        self.data.as_flattened_mut().as_flattened_mut().fill(0.0);
        self.element_mask.fill(0.0);
        self.vector_mask.as_flattened_mut().fill(0.0);
    }
}

impl core::fmt::Debug for MapTensor {
    /// A summary: the full tensor is 36 Ki floats.
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let vectors: Vec<usize> = (0..MAX_ELEMENTS)
            .map(|e| self.vector_count(e))
            .filter(|&n| n > 0)
            .collect();
        f.debug_struct("MapTensor")
            .field("vectors_per_element", &vectors)
            .finish()
    }
}

impl Default for MapTensor {
    fn default() -> Self {
        Self::zeroed()
    }
}

impl MapTensor {
    /// All zeros: no element.
    pub const fn zeroed() -> Self {
        Self {
            data: [[[0.0; ATTRS]; MAX_VECTORS]; MAX_ELEMENTS],
            element_mask: [0.0; MAX_ELEMENTS],
            vector_mask: [[0.0; MAX_VECTORS]; MAX_ELEMENTS],
        }
    }

    /// All zeros, on the heap (the one allocation, made once at start-up).
    pub fn new_boxed() -> Box<Self> {
        Box::new(Self::zeroed())
    }

    /// Resets to all zeros.
    pub fn clear(&mut self) {
        self.view_mut().clear();
    }

    /// The tensor as the encoder's mutable view.
    pub fn view_mut(&mut self) -> MapTensorMut<'_> {
        MapTensorMut {
            data: &mut self.data,
            element_mask: &mut self.element_mask,
            vector_mask: &mut self.vector_mask,
        }
    }

    /// Flat C-order views of the three tensors.
    pub fn as_flat(&self) -> MapTensorFlat<'_> {
        MapTensorFlat {
            data: self.data.as_flattened().as_flattened(),
            element_mask: &self.element_mask,
            vector_mask: self.vector_mask.as_flattened(),
        }
    }

    /// Number of written vectors of tensor element `e` (0 for an unused or invalid index).
    pub fn vector_count(&self, e: usize) -> usize {
        self.vector_mask
            .get(e)
            .map_or(0, |m| m.iter().filter(|&&v| v != 0.0).count())
    }

    /// The written vectors of tensor element `e`.
    pub fn vectors(&self, e: usize) -> &[[f32; ATTRS]] {
        let n = self.vector_count(e);
        self.data.get(e).map_or(&[], |d| &d[..n])
    }
}

/// What [`encode`] wrote and what it left out.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EncodeStats {
    /// Elements in the local map.
    pub elements_in: u32,
    /// Local elements with at least one vector in the tensor.
    pub elements_written: u32,
    /// Local elements left out because no slot was free.
    pub elements_dropped: u32,
    /// Local elements that took more than one slot.
    pub elements_split: u32,
    /// Local elements cut short because the last slot filled up.
    pub elements_partial: u32,
    /// Tensor elements used.
    pub slots_used: u32,
    /// Vectors written, and vectors lost with partial elements.
    pub vectors_written: u32,
    pub vectors_dropped: u32,
    /// Tier-1 (longitudinal cue) elements in the local map, and how many were written.
    pub cue_elements_in: u32,
    pub cue_elements_written: u32,
    /// The range was empty or not finite: nothing was written.
    pub range_invalid: bool,
}

/// Sort key of one local element (see the module docs for the rule).
#[derive(Clone, Copy)]
struct Key {
    tier: u8,
    /// floor(distance / [`DISTANCE_KEY_STEP_M`]), saturating.
    distance_steps: i64,
    id: i64,
    index: u32,
}

/// Writes `local` into `out` (cleared first), normalizing by `range`. Allocates nothing.
pub fn encode(local: &LocalMap, range: &BevRange, out: &mut MapTensor) -> EncodeStats {
    encode_into(local, range, out.view_mut())
}

/// [`encode`] into borrowed buffers (the head's input tensors, through
/// [`MapTensorMut::from_flat`]). Allocates nothing.
pub fn encode_into(local: &LocalMap, range: &BevRange, mut out: MapTensorMut<'_>) -> EncodeStats {
    out.clear();
    let mut stats = EncodeStats {
        elements_in: local.len() as u32,
        ..EncodeStats::default()
    };
    if !range.is_valid() {
        stats.range_invalid = true;
        stats.elements_dropped = stats.elements_in;
        return stats;
    }
    let c = range.center_m();
    let h = range.half_size_m();
    let norm = Normalizer {
        cx: c[0] as f32,
        cy: c[1] as f32,
        hx: h[0] as f32,
        hy: h[1] as f32,
    };

    let mut keys: HVec<Key, MAX_QUERY_ELEMENTS> = HVec::new();
    for (index, e) in local.elements().iter().enumerate() {
        let runs = local.runs(e);
        let has_real_end = runs.iter().any(|r| r.start_is_real || r.end_is_real);
        let cue = e.class.is_longitudinal_cue() || has_real_end;
        stats.cue_elements_in += u32::from(cue);
        let distance_m = runs
            .iter()
            .map(|r| distance_to_origin(local.points(r)))
            .fold(f32::INFINITY, f32::min);
        // A LocalMap never holds more than MAX_QUERY_ELEMENTS elements.
        let _ = keys.push(Key {
            tier: if cue { 0 } else { 1 },
            distance_steps: math::floorf(distance_m / DISTANCE_KEY_STEP_M) as i64,
            id: e.id,
            index: index as u32,
        });
    }
    keys.sort_unstable_by(|a, b| {
        a.tier
            .cmp(&b.tier)
            .then(a.distance_steps.cmp(&b.distance_steps))
            .then(a.id.cmp(&b.id))
            .then(a.index.cmp(&b.index))
    });

    let mut w = TensorWriter {
        out,
        norm,
        next_slot: 0,
        slot: 0,
        vector: 0,
        class: 0.0,
        shape: 0.0,
        tally: Tally::default(),
    };
    for key in &keys {
        let Some(e) = local.elements().get(key.index as usize) else {
            continue;
        };
        if !w.begin(class_code(e.class), shape_code(e.shape)) {
            stats.elements_dropped += 1;
            continue;
        }
        for run in local.runs(e) {
            run_vectors(
                local.points(run),
                e.shape,
                run.start_is_real,
                run.end_is_real,
                &mut w,
            );
        }
        let t = w.finish();
        if t.written == 0 {
            continue;
        }
        stats.elements_written += 1;
        stats.cue_elements_written += u32::from(key.tier == 0);
        stats.elements_split += u32::from(t.slots > 1);
        stats.elements_partial += u32::from(t.dropped > 0);
        stats.vectors_written += t.written;
        stats.vectors_dropped += t.dropped;
    }
    stats.slots_used = w.next_slot as u32;
    stats
}

/// Maps vehicle-frame metres to normalized coordinates.
#[derive(Clone, Copy)]
struct Normalizer {
    cx: f32,
    cy: f32,
    hx: f32,
    hy: f32,
}

/// Counts for the element being written.
#[derive(Clone, Copy, Default)]
struct Tally {
    written: u32,
    dropped: u32,
    slots: u32,
}

/// Writes the vectors of one element after another, moving to a new slot when one is full.
struct TensorWriter<'a> {
    out: MapTensorMut<'a>,
    norm: Normalizer,
    next_slot: usize,
    slot: usize,
    vector: usize,
    class: f32,
    shape: f32,
    tally: Tally,
}

impl TensorWriter<'_> {
    /// Reserves a slot for a new element; false if none is left.
    fn begin(&mut self, class: f32, shape: f32) -> bool {
        if self.next_slot >= MAX_ELEMENTS {
            return false;
        }
        self.slot = self.next_slot;
        self.next_slot += 1;
        self.vector = 0;
        self.class = class;
        self.shape = shape;
        self.tally = Tally {
            written: 0,
            dropped: 0,
            slots: 1,
        };
        true
    }

    fn write(&mut self, s: [f32; 2], e: [f32; 2], start_is_real: bool, end_is_real: bool) {
        if self.vector == MAX_VECTORS {
            if self.next_slot >= MAX_ELEMENTS {
                self.tally.dropped += 1;
                return;
            }
            self.slot = self.next_slot;
            self.next_slot += 1;
            self.vector = 0;
            self.tally.slots += 1;
        }
        let n = self.norm;
        let flag = |b: bool| if b { 1.0 } else { 0.0 };
        self.out.data[self.slot][self.vector] = [
            (s[0] - n.cx) / n.hx,
            (s[1] - n.cy) / n.hy,
            (e[0] - n.cx) / n.hx,
            (e[1] - n.cy) / n.hy,
            self.shape,
            self.class,
            flag(start_is_real),
            flag(end_is_real),
        ];
        self.out.vector_mask[self.slot][self.vector] = 1.0;
        self.out.element_mask[self.slot] = 1.0;
        self.vector += 1;
        self.tally.written += 1;
    }

    /// Ends the element; an element that wrote nothing gives its slot back.
    fn finish(&mut self) -> Tally {
        if self.tally.written == 0 {
            self.next_slot = self.slot;
        }
        self.tally
    }
}

/// Emits the vectors of one run, holding one back so that the last one gets the end flag.
struct RunEmitter<'w, 'a> {
    w: &'w mut TensorWriter<'a>,
    pending: Option<([f32; 2], [f32; 2])>,
    first: bool,
    start_is_real: bool,
}

impl RunEmitter<'_, '_> {
    fn push(&mut self, s: [f32; 2], e: [f32; 2]) {
        if let Some((ps, pe)) = self.pending.replace((s, e)) {
            self.w
                .write(ps, pe, self.first && self.start_is_real, false);
            self.first = false;
        }
    }

    fn finish(mut self, end_is_real: bool) {
        if let Some((s, e)) = self.pending.take() {
            self.w
                .write(s, e, self.first && self.start_is_real, end_is_real);
        }
    }
}

/// Resamples one run (see the module docs) and writes its vectors.
fn run_vectors(
    pts: &[[f32; 2]],
    shape: Shape,
    start_is_real: bool,
    end_is_real: bool,
    w: &mut TensorWriter<'_>,
) {
    let Some(&first) = pts.first() else { return };
    if shape == Shape::Point || pts.len() == 1 {
        w.write(first, first, start_is_real, end_is_real);
        return;
    }
    let mut em = RunEmitter {
        w,
        pending: None,
        first: true,
        start_is_real,
    };
    let mut anchor = 0;
    while anchor + 1 < pts.len() {
        let next = next_kept(pts, anchor);
        let (a, b) = (pts[anchor], pts[next]);
        let len = math::hypotf(b[0] - a[0], b[1] - a[1]);
        if len.is_finite() && len > 1e-6 {
            // The small slack keeps an exact 1 m segment from becoming two vectors by rounding.
            let pieces = (math::ceilf(len / MAX_VECTOR_LENGTH_M - 1e-4).max(1.0) as usize)
                .min(MAX_ELEMENTS * MAX_VECTORS);
            let at = |t: f32| [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t];
            let mut s = a;
            for k in 1..=pieces {
                let e = if k == pieces {
                    b
                } else {
                    at(k as f32 / pieces as f32)
                };
                em.push(s, e);
                s = e;
            }
        }
        anchor = next;
    }
    em.finish(end_is_real);
}

/// The next vertex to keep after `anchor`: extends the chord while every skipped vertex stays
/// within [`BEND_TOLERANCE_M`] of it.
fn next_kept(pts: &[[f32; 2]], anchor: usize) -> usize {
    let a = pts[anchor];
    let mut j = anchor + 1;
    while j + 1 < pts.len() && j - anchor < MAX_MERGED_VERTICES {
        let b = pts[j + 1];
        if pts[anchor + 1..=j]
            .iter()
            .all(|&p| distance_to_segment(p, a, b) <= BEND_TOLERANCE_M)
        {
            j += 1;
        } else {
            break;
        }
    }
    j
}

fn distance_to_segment(p: [f32; 2], a: [f32; 2], b: [f32; 2]) -> f32 {
    let d = [b[0] - a[0], b[1] - a[1]];
    let len2 = d[0] * d[0] + d[1] * d[1];
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    math::hypotf(p[0] - a[0] - d[0] * t, p[1] - a[1] - d[1] * t)
}

/// Nearest distance from the vehicle origin to a run (its points and segments).
fn distance_to_origin(pts: &[[f32; 2]]) -> f32 {
    match pts {
        [] => f32::INFINITY,
        [p] => math::hypotf(p[0], p[1]),
        _ => pts
            .windows(2)
            .map(|w| distance_to_segment([0.0, 0.0], w[0], w[1]))
            .fold(f32::INFINITY, f32::min),
    }
}

#[cfg(test)]
mod tests;
