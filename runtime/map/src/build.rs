//! From parsed OSM to the typed [`HdMap`]: which ways become which [`MapElement`]s, and the
//! lanelets.
//!
//! Ways by `type` (first match; `area=yes` ways become polygons):
//! - **Boundary**: `road_border`, `curbstone` (`subtype=low` -> [`BoundaryKind::CurbLow`],
//!   `high` or none -> [`BoundaryKind::CurbHigh`]), `guard_rail`, `fence`, `wall`. Width and
//!   height per kind in [`boundary_size`]; a `height` tag overrides the height.
//! - **Divider**: `line_thin` (0.12 m) and `line_thick` (0.25 m); a positive `width` tag
//!   overrides. A subtype containing `dashed` (`dashed`, `dashed_solid`, `solid_dashed`, ...) is
//!   dashed, anything else (or none) solid. Dashed ways with dash tags on their nodes get one part
//!   per dash ([`DashPhase::Mapped`], ends real; rules in `build/dash.rs`), without tags one part
//!   ([`DashPhase::Unmapped`]). A long untagged stretch of a tagged way becomes its own
//!   `Unmapped` element with the same id.
//! - **StopLine**: `stop_line`, 0.3 m (or `width`), ends real.
//! - **Crossing**: see `build/crossing.rs` for which of `crosswalk_polygon`, zebra lanelets and
//!   `pedestrian_marking` areas is kept; `pedestrian_marking` lines (0.12 m) and `zebra_marking`
//!   ways that bound no zebra lanelet (0.5 m) are polylines.
//! - **Pole**: `traffic_light`, `traffic_sign`: a [`Shape::Point`] halfway along the way (the
//!   middle of the light housing or sign plate). `height_m` is the landmark's top above the
//!   road: mounting height + the `height` tag (the housing's own height; default 0.9 m for
//!   lights, 0.6 m for signs). Mounting height is the way's `ele` minus the road's `ele` (median
//!   `ele` of lanelet-bound nodes within 30 m, else of all of them) where both are known (Tokyo),
//!   else 3.0 m for lights and 2.0 m for signs (Karlsruhe). Width is the pole's diameter (0.2 m
//!   lights, 0.1 m signs).
//! - **Ignored**: `virtual`, `light_bulbs`, `keepout`, `zig-zag`, `bike_marking`, `rail`,
//!   `symbol`, `arrow`, `parking_space`, `parking_bay`, `intersection_area`, `building`,
//!   `vegetation`, and any other type; ways with fewer points than their shape needs.
//!
//! Exact duplicates (same class and the same node sequence, either direction; Tokyo has five such
//! pairs of dividers) are loaded once, the first in file order. `ends_are_real` is true for
//! mapped dashes, stop lines, polygons and poles, false for boundaries, solid and unmapped
//! dividers and crossing polylines (their way ends are where the mapper split the line).
//!
//! Lanelets: relations `type=lanelet` with exactly one `left` and one `right` way member;
//! bounds oriented as Lanelet2 does (`build/lanelet.rs`), kind from the subtype and bound
//! types, `one_way` from its tag (default yes for roads, no for pedestrian surfaces).
//!
//! Handedness: [`LoadOptions::left_hand_traffic`], else inferred (`build/handedness.rs`:
//! `region` tags, else the map's country from its position; Japan is left).

mod crossing;
pub(crate) mod dash;
mod geom;
mod handedness;
mod lanelet;

use std::collections::HashSet;
use std::path::Path;

use nalgebra::Point2;

use crate::element::{BoundaryKind, DashPhase, ElementClass, HdMap, Lanelet, MapElement, Shape};
use crate::error::MapError;
use crate::osm::{MemberKind, OsmFile, OsmRelation, OsmWay, Tags, read_osm};
use crate::projection::{OriginOverride, Projected, project};

use self::crossing::Ring;
use self::dash::{DashPart, DashTag, dash_tag, split_dashes, stitch};
use self::geom::{point_at_half_length, polyline_length};

pub use self::dash::MAX_TAIL_M as DASH_MAX_UNTAGGED_TAIL_M;
pub use self::handedness::{LEFT_HAND_BOXES, LEFT_HAND_REGIONS};

/// How to load a map. The default is fully deterministic from the file alone.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LoadOptions {
    /// Where the local frame's origin goes; `None`: the default rule of [`crate::projection`].
    pub origin: Option<OriginOverride>,
    /// Force left-hand (`true`) or right-hand (`false`) traffic; `None`: inferred.
    pub left_hand_traffic: Option<bool>,
}

/// Painted width of a thin line (`line_thin`), metres.
pub const LINE_THIN_WIDTH_M: f64 = 0.12;
/// Painted width of a thick line (`line_thick`), metres.
pub const LINE_THICK_WIDTH_M: f64 = 0.25;
/// Painted width of a stop line, metres.
pub const STOP_LINE_WIDTH_M: f64 = 0.3;
/// Painted width of a `pedestrian_marking` line (the edge line of a signalised crossing).
pub const PEDESTRIAN_LINE_WIDTH_M: f64 = 0.12;
/// Painted width of a `zebra_marking` way drawn as a line (a zebra edge bounding no lanelet).
pub const ZEBRA_LINE_WIDTH_M: f64 = 0.5;
/// Search radius for the road elevation under a pole, metres.
const GROUND_RADIUS_M: f64 = 30.0;

/// Reads and loads the Lanelet2 map at `path`.
pub fn load_map(path: &Path, opts: &LoadOptions) -> Result<HdMap, MapError> {
    let file = read_osm(path)?;
    build_map(&file, opts)
}

/// Builds the typed map from a parsed file (see the module rules).
pub fn build_map(file: &OsmFile, opts: &LoadOptions) -> Result<HdMap, MapError> {
    let proj = project(file, opts.origin.as_ref())?;
    let geoms = resolve_ways(file, &proj)?;
    let built = build_lanelets(file, &geoms)?;
    let ground = Ground::new(file, &geoms, &built)?;

    let mut consumed_zebra: HashSet<usize> = HashSet::new();
    let mut zebra_rings = Vec::new();
    for b in &built {
        if b.zebra {
            consumed_zebra.insert(b.left_way);
            consumed_zebra.insert(b.right_way);
            let mut ring = b.lanelet.left.clone();
            ring.extend(b.lanelet.right.iter().rev().copied());
            zebra_rings.push(Ring {
                id: b.lanelet.id,
                points: ring,
            });
        }
    }

    let mut out: Vec<Slot> = Vec::new();
    let mut mapped: Vec<Vec<DashPart>> = Vec::new();
    let mut crosswalk_polygons = Vec::new();
    let mut marking_areas = Vec::new();
    let mut seen: HashSet<(WayKind, Vec<i64>)> = HashSet::new();
    for (wi, g) in geoms.iter().enumerate() {
        let way = g.way;
        let kind = way_kind(&way.tags);
        if kind == WayKind::Ignored || g.points.is_empty() {
            continue;
        }
        let mut key_nodes = g.ids.clone();
        let mut rev = key_nodes.clone();
        rev.reverse();
        if rev < key_nodes {
            key_nodes = rev;
        }
        if !seen.insert((kind, key_nodes)) {
            log::debug!("way {} duplicates an earlier way: skipped", way.id);
            continue;
        }
        let area = way.tags.is("area", "yes");
        let width = |default: f64| {
            Ok::<f64, MapError>(positive_tag(file, way, "width")?.unwrap_or(default))
        };
        match kind {
            WayKind::Ignored => {}
            WayKind::Boundary(b) => {
                let (w, h) = boundary_size(b);
                let h = positive_tag(file, way, "height")?.unwrap_or(h);
                push_line(
                    &mut out,
                    way.id,
                    ElementClass::Boundary,
                    &g.points,
                    area,
                    false,
                    DashPhase::Solid,
                    Some(b),
                    w,
                    h,
                );
            }
            WayKind::Divider { thick, dashed } => {
                let w = width(if thick {
                    LINE_THICK_WIDTH_M
                } else {
                    LINE_THIN_WIDTH_M
                })?;
                if !dashed {
                    push_line(
                        &mut out,
                        way.id,
                        ElementClass::Divider,
                        &g.points,
                        area,
                        false,
                        DashPhase::Solid,
                        None,
                        w,
                        0.0,
                    );
                    continue;
                }
                let tags: Vec<Option<DashTag>> = g
                    .ids
                    .iter()
                    .map(|&id| file.node(id).and_then(|n| dash_tag(&n.tags)))
                    .collect();
                match split_dashes(&g.ids, &g.points, &tags) {
                    None => push_line(
                        &mut out,
                        way.id,
                        ElementClass::Divider,
                        &g.points,
                        false,
                        false,
                        DashPhase::Unmapped,
                        None,
                        w,
                        0.0,
                    ),
                    Some(split) => {
                        out.push(Slot::Mapped {
                            slot: mapped.len(),
                            template: template(
                                way.id,
                                ElementClass::Divider,
                                Shape::Polyline,
                                true,
                                DashPhase::Mapped,
                                None,
                                w,
                                0.0,
                            ),
                        });
                        mapped.push(split.dashes);
                        for stretch in split.unmapped {
                            push_line(
                                &mut out,
                                way.id,
                                ElementClass::Divider,
                                &stretch,
                                false,
                                false,
                                DashPhase::Unmapped,
                                None,
                                w,
                                0.0,
                            );
                        }
                    }
                }
            }
            WayKind::StopLine => {
                let w = width(STOP_LINE_WIDTH_M)?;
                push_line(
                    &mut out,
                    way.id,
                    ElementClass::StopLine,
                    &g.points,
                    area,
                    true,
                    DashPhase::Solid,
                    None,
                    w,
                    0.0,
                );
            }
            WayKind::CrosswalkPolygon => crosswalk_polygons.push(Ring {
                id: way.id,
                points: g.points.clone(),
            }),
            WayKind::PedestrianMarking if area => marking_areas.push(Ring {
                id: way.id,
                points: g.points.clone(),
            }),
            WayKind::PedestrianMarking => {
                let w = width(PEDESTRIAN_LINE_WIDTH_M)?;
                push_line(
                    &mut out,
                    way.id,
                    ElementClass::Crossing,
                    &g.points,
                    false,
                    false,
                    DashPhase::Solid,
                    None,
                    w,
                    0.0,
                );
            }
            WayKind::ZebraMarking if consumed_zebra.contains(&wi) => {}
            WayKind::ZebraMarking => {
                let w = width(ZEBRA_LINE_WIDTH_M)?;
                push_line(
                    &mut out,
                    way.id,
                    ElementClass::Crossing,
                    &g.points,
                    area,
                    false,
                    DashPhase::Solid,
                    None,
                    w,
                    0.0,
                );
            }
            WayKind::Pole(light) => {
                let Some(at) = point_at_half_length(&g.points) else {
                    continue;
                };
                let (mount, housing, diameter) = if light {
                    (3.0, 0.9, 0.2)
                } else {
                    (2.0, 0.6, 0.1)
                };
                let housing = positive_tag(file, way, "height")?.unwrap_or(housing);
                let mount = match (way_ele(file, way)?, ground.near(at)) {
                    (Some(top), Some(road)) => (top - road).clamp(0.0, 20.0),
                    _ => mount,
                };
                let mut el = template(
                    way.id,
                    ElementClass::Pole,
                    Shape::Point,
                    true,
                    DashPhase::Solid,
                    None,
                    diameter,
                    mount + housing,
                );
                el.parts = vec![vec![at]];
                out.push(Slot::Done(el));
            }
        }
    }

    stitch(&mut mapped);
    let mut elements: Vec<MapElement> = Vec::with_capacity(out.len());
    for slot in out {
        match slot {
            Slot::Done(el) => elements.push(el),
            Slot::Mapped { slot, mut template } => {
                let parts: Vec<Vec<Point2<f64>>> = mapped
                    .get_mut(slot)
                    .map(std::mem::take)
                    .unwrap_or_default()
                    .into_iter()
                    .map(|d| d.points)
                    .collect();
                if !parts.is_empty() {
                    template.parts = parts;
                    elements.push(template);
                }
            }
        }
    }
    for ring in crossing::select(crosswalk_polygons, zebra_rings, marking_areas) {
        let mut el = template(
            ring.id,
            ElementClass::Crossing,
            Shape::Polygon,
            true,
            DashPhase::Solid,
            None,
            0.0,
            0.0,
        );
        el.parts = vec![ring.points];
        elements.push(el);
    }
    if elements.is_empty() {
        return Err(MapError::Empty {
            path: file.path.clone(),
            nodes: file.nodes.len(),
            ways: file.ways.len(),
            relations: file.relations.len(),
        });
    }

    let name = file
        .path
        .file_stem()
        .map_or_else(|| "map".to_string(), |s| s.to_string_lossy().into_owned());
    Ok(HdMap {
        name,
        origin: proj.origin,
        left_hand_traffic: opts
            .left_hand_traffic
            .unwrap_or_else(|| handedness::infer_left_hand(file)),
        elements,
        lanelets: built.into_iter().map(|b| b.lanelet).collect(),
    })
}

/// Cross-section width and height of a physical boundary, metres.
pub fn boundary_size(kind: BoundaryKind) -> (f64, f64) {
    match kind {
        BoundaryKind::RoadBorder => (0.1, 0.0),
        BoundaryKind::CurbLow => (0.15, 0.05),
        BoundaryKind::CurbHigh => (0.15, 0.15),
        BoundaryKind::GuardRail => (0.3, 0.75),
        BoundaryKind::Fence => (0.05, 1.5),
        BoundaryKind::Wall => (0.25, 2.5),
    }
}

/// What a way becomes, by its tags.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum WayKind {
    Boundary(BoundaryKind),
    Divider {
        thick: bool,
        dashed: bool,
    },
    StopLine,
    ZebraMarking,
    PedestrianMarking,
    CrosswalkPolygon,
    /// `true` for a traffic light, `false` for a sign.
    Pole(bool),
    Ignored,
}

fn way_kind(tags: &Tags) -> WayKind {
    let subtype = tags.get("subtype");
    match tags.get("type") {
        Some("road_border") => WayKind::Boundary(BoundaryKind::RoadBorder),
        Some("curbstone") if subtype == Some("low") => WayKind::Boundary(BoundaryKind::CurbLow),
        Some("curbstone") => WayKind::Boundary(BoundaryKind::CurbHigh),
        Some("guard_rail") => WayKind::Boundary(BoundaryKind::GuardRail),
        Some("fence") => WayKind::Boundary(BoundaryKind::Fence),
        Some("wall") => WayKind::Boundary(BoundaryKind::Wall),
        Some(t @ ("line_thin" | "line_thick")) => WayKind::Divider {
            thick: t == "line_thick",
            dashed: subtype.is_some_and(|s| s.contains("dashed")),
        },
        Some("stop_line") => WayKind::StopLine,
        Some("zebra_marking") => WayKind::ZebraMarking,
        Some("pedestrian_marking") => WayKind::PedestrianMarking,
        Some("crosswalk_polygon") => WayKind::CrosswalkPolygon,
        Some("traffic_light") => WayKind::Pole(true),
        Some("traffic_sign") => WayKind::Pole(false),
        _ => WayKind::Ignored,
    }
}

/// An element in the making: done, or a mapped divider waiting for its stitched dashes.
enum Slot {
    Done(MapElement),
    Mapped { slot: usize, template: MapElement },
}

#[allow(clippy::too_many_arguments)]
fn template(
    id: i64,
    class: ElementClass,
    shape: Shape,
    ends_are_real: bool,
    dash: DashPhase,
    boundary: Option<BoundaryKind>,
    width_m: f64,
    height_m: f64,
) -> MapElement {
    MapElement {
        id,
        class,
        shape,
        parts: Vec::new(),
        ends_are_real,
        dash,
        boundary,
        width_m,
        height_m,
    }
}

/// Pushes a one-part polyline (or, for `area`, polygon) element, if the way has enough points.
#[allow(clippy::too_many_arguments)]
fn push_line(
    out: &mut Vec<Slot>,
    id: i64,
    class: ElementClass,
    points: &[Point2<f64>],
    area: bool,
    ends_are_real: bool,
    dash: DashPhase,
    boundary: Option<BoundaryKind>,
    width_m: f64,
    height_m: f64,
) {
    let (shape, part) = if area {
        match crossing::normalise(Ring {
            id,
            points: points.to_vec(),
        }) {
            Some(r) => (Shape::Polygon, r.points),
            None => {
                log::debug!("way {id}: area without a usable ring, skipped");
                return;
            }
        }
    } else {
        if points.len() < 2 || polyline_length(points) <= 0.0 {
            log::debug!("way {id}: fewer than two distinct points, skipped");
            return;
        }
        (Shape::Polyline, points.to_vec())
    };
    let ends_are_real = ends_are_real || shape == Shape::Polygon;
    let mut el = template(
        id,
        class,
        shape,
        ends_are_real,
        dash,
        boundary,
        width_m,
        height_m,
    );
    el.parts = vec![part];
    out.push(Slot::Done(el));
}

/// A way's node ids and local points, consecutive repeats of a position removed.
struct WayGeom<'a> {
    way: &'a OsmWay,
    ids: Vec<i64>,
    points: Vec<Point2<f64>>,
}

fn resolve_ways<'a>(file: &'a OsmFile, proj: &Projected) -> Result<Vec<WayGeom<'a>>, MapError> {
    let mut out = Vec::with_capacity(file.ways.len());
    for way in &file.ways {
        let mut ids: Vec<i64> = Vec::with_capacity(way.nodes.len());
        let mut points: Vec<Point2<f64>> = Vec::with_capacity(way.nodes.len());
        for &id in &way.nodes {
            let p = proj.point(file, id).ok_or_else(|| MapError::MissingNode {
                path: file.path.clone(),
                line: way.line,
                way: way.id,
                node: id,
            })?;
            if points.last() == Some(&p) {
                // Keep the id that carries a dash tag, if either does.
                if let (Some(last), Some(n)) = (ids.last_mut(), file.node(id))
                    && dash_tag(&n.tags).is_some()
                {
                    *last = id;
                }
                continue;
            }
            ids.push(id);
            points.push(p);
        }
        out.push(WayGeom { way, ids, points });
    }
    Ok(out)
}

/// A lanelet with the ways it came from.
struct BuiltLanelet {
    lanelet: Lanelet,
    left_way: usize,
    right_way: usize,
    /// Both bounds are `zebra_marking`.
    zebra: bool,
}

fn build_lanelets(file: &OsmFile, geoms: &[WayGeom]) -> Result<Vec<BuiltLanelet>, MapError> {
    let mut out = Vec::new();
    for rel in file
        .relations
        .iter()
        .filter(|r| r.tags.is("type", "lanelet"))
    {
        let (li, left) = bound(file, geoms, rel, "left")?;
        let (ri, right) = bound(file, geoms, rel, "right")?;
        let (mut left, mut right) = (left.to_vec(), right.to_vec());
        lanelet::align_bounds(&mut left, &mut right);
        let type_of = |i: usize| geoms.get(i).and_then(|g| g.way.tags.get("type"));
        let kind = lanelet::lanelet_kind(rel.tags.get("subtype"), type_of(li), type_of(ri));
        let one_way =
            lanelet::one_way(rel.tags.get("one_way"), kind).ok_or_else(|| MapError::BadTag {
                path: file.path.clone(),
                line: rel.line,
                element: "relation",
                id: rel.id,
                key: "one_way".into(),
                value: rel.tags.get("one_way").unwrap_or("").into(),
                problem: "is neither yes/true nor no/false".into(),
            })?;
        let zebra = type_of(li) == Some("zebra_marking") && type_of(ri) == Some("zebra_marking");
        out.push(BuiltLanelet {
            lanelet: Lanelet {
                id: rel.id,
                kind,
                left,
                right,
                one_way,
            },
            left_way: li,
            right_way: ri,
            zebra,
        });
    }
    Ok(out)
}

/// The way index and points of a lanelet's `role` bound.
fn bound<'g>(
    file: &OsmFile,
    geoms: &'g [WayGeom],
    rel: &OsmRelation,
    role: &str,
) -> Result<(usize, &'g [Point2<f64>]), MapError> {
    let bad = |problem: String| MapError::BadLanelet {
        path: file.path.clone(),
        line: rel.line,
        relation: rel.id,
        problem,
    };
    let members: Vec<_> = rel.members.iter().filter(|m| m.role == role).collect();
    let [m] = members.as_slice() else {
        return Err(bad(format!(
            "has {} '{role}' members, expected exactly one",
            members.len()
        )));
    };
    if m.kind != MemberKind::Way {
        return Err(bad(format!("'{role}' member {} is not a way", m.id)));
    }
    let index = file.way_index(m.id).ok_or_else(|| MapError::MissingWay {
        path: file.path.clone(),
        line: rel.line,
        relation: rel.id,
        way: m.id,
        role: role.to_string(),
    })?;
    let points = geoms.get(index).map_or(&[][..], |g| g.points.as_slice());
    if points.len() < 2 {
        return Err(bad(format!(
            "'{role}' bound way {} has fewer than two distinct points",
            m.id
        )));
    }
    Ok((index, points))
}

/// Road elevation samples (lanelet-bound nodes with `ele`), for pole mounting heights.
struct Ground {
    samples: Vec<(Point2<f64>, f64)>,
}

impl Ground {
    fn new(
        file: &OsmFile,
        geoms: &[WayGeom],
        lanelets: &[BuiltLanelet],
    ) -> Result<Ground, MapError> {
        let mut ways: Vec<usize> = lanelets
            .iter()
            .flat_map(|b| [b.left_way, b.right_way])
            .collect();
        ways.sort_unstable();
        ways.dedup();
        let mut seen = HashSet::new();
        let mut samples = Vec::new();
        for g in ways.iter().filter_map(|&i| geoms.get(i)) {
            for (&id, &p) in g.ids.iter().zip(&g.points) {
                if !seen.insert(id) {
                    continue;
                }
                if let Some(node) = file.node(id)
                    && let Some(ele) =
                        number_tag(file, "node", node.id, node.line, &node.tags, "ele")?
                {
                    samples.push((p, ele));
                }
            }
        }
        Ok(Ground { samples })
    }

    /// Median road elevation within [`GROUND_RADIUS_M`] of `p`, else over the whole map; `None`
    /// with fewer than three samples.
    fn near(&self, p: Point2<f64>) -> Option<f64> {
        let local: Vec<f64> = self
            .samples
            .iter()
            .filter(|(q, _)| (q - p).norm() <= GROUND_RADIUS_M)
            .map(|&(_, e)| e)
            .collect();
        median(local).or_else(|| median(self.samples.iter().map(|&(_, e)| e).collect()))
    }
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.len() < 3 {
        return None;
    }
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied()
}

/// Mean `ele` of a way's nodes, if every node has one.
fn way_ele(file: &OsmFile, way: &OsmWay) -> Result<Option<f64>, MapError> {
    let mut sum = 0.0;
    for &id in &way.nodes {
        let Some(node) = file.node(id) else {
            return Ok(None);
        };
        match number_tag(file, "node", node.id, node.line, &node.tags, "ele")? {
            Some(e) => sum += e,
            None => return Ok(None),
        }
    }
    Ok((!way.nodes.is_empty()).then(|| sum / way.nodes.len() as f64))
}

/// A numeric tag: `None` if absent, an error if it does not parse as a finite number.
fn number_tag(
    file: &OsmFile,
    element: &'static str,
    id: i64,
    line: u32,
    tags: &Tags,
    key: &str,
) -> Result<Option<f64>, MapError> {
    let Some(raw) = tags.get(key) else {
        return Ok(None);
    };
    match raw.trim().parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(Some(v)),
        _ => Err(MapError::BadTag {
            path: file.path.clone(),
            line,
            element,
            id,
            key: key.into(),
            value: raw.into(),
            problem: "is not a finite number".into(),
        }),
    }
}

/// A way's size tag (`width`, `height`): `None` if absent or not positive (Tokyo writes
/// `width=0.000` for "unknown"), an error if it does not parse.
fn positive_tag(file: &OsmFile, way: &OsmWay, key: &str) -> Result<Option<f64>, MapError> {
    Ok(number_tag(file, "way", way.id, way.line, &way.tags, key)?.filter(|&v| v > 0.0))
}

#[cfg(test)]
mod tests;
