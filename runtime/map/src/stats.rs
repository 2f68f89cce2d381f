//! A summary of a loaded map, for `bevloc-host map` and the README.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::element::{DashPhase, ElementClass, HdMap, LaneletKind, MapOrigin};

/// Counts and sizes of a loaded map. Serialises to the JSON that `bevloc-host map` prints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapStats {
    pub name: String,
    pub origin: MapOrigin,
    pub left_hand_traffic: bool,
    /// Per class, keyed by [`ElementClass::key`] (`boundary`, `divider`, `stop_line`,
    /// `crossing`, `pole`); every class is present, with zeros if the map has none.
    pub classes: BTreeMap<String, ClassStats>,
    /// Bounding box of all element and lanelet points in the local frame; `None` for a map
    /// without points.
    pub extent: Option<MapExtent>,
    pub lanelets: LaneletStats,
    pub dashed_dividers: DashStats,
}

/// One class's share of the map.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct ClassStats {
    pub elements: usize,
    /// Parts over all elements (dashes count one each).
    pub parts: usize,
    /// Total length in metres (painted length for dashes, perimeter for polygons, 0 for poles).
    pub length_m: f64,
}

/// Axis-aligned extent in the local map frame, metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MapExtent {
    pub min_x_m: f64,
    pub min_y_m: f64,
    pub max_x_m: f64,
    pub max_y_m: f64,
    pub width_m: f64,
    pub height_m: f64,
}

/// Lanelet counts by kind.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct LaneletStats {
    pub total: usize,
    pub road: usize,
    pub crosswalk: usize,
    pub walkway: usize,
}

/// Dashed dividers by dash phase.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct DashStats {
    /// Dividers whose dashes the map places (one part per dash).
    pub mapped: usize,
    /// Dashed dividers without dash positions.
    pub unmapped: usize,
    /// False when the map gives no dash phase anywhere (every dashed divider is unmapped).
    pub has_mapped_dash_phase: bool,
    /// Number of mapped dashes, and their lengths in metres.
    pub mapped_dashes: usize,
    pub dash_length_min_m: Option<f64>,
    pub dash_length_median_m: Option<f64>,
    pub dash_length_max_m: Option<f64>,
}

/// Summarises `map`.
pub fn map_stats(map: &HdMap) -> MapStats {
    let mut classes: BTreeMap<String, ClassStats> = ElementClass::ALL
        .iter()
        .map(|c| (c.key().to_string(), ClassStats::default()))
        .collect();
    let mut dash = DashStats::default();
    let mut dash_lengths = Vec::new();
    for el in &map.elements {
        if let Some(c) = classes.get_mut(el.class.key()) {
            c.elements += 1;
            c.parts += el.parts.len();
            c.length_m += el.length_m();
        }
        if el.class == ElementClass::Divider {
            match el.dash {
                DashPhase::Mapped => {
                    dash.mapped += 1;
                    for part in &el.parts {
                        dash_lengths
                            .push(part.windows(2).map(|w| (w[1] - w[0]).norm()).sum::<f64>());
                    }
                }
                DashPhase::Unmapped => dash.unmapped += 1,
                DashPhase::Solid => {}
            }
        }
    }
    dash_lengths.sort_by(f64::total_cmp);
    dash.has_mapped_dash_phase = dash.mapped > 0;
    dash.mapped_dashes = dash_lengths.len();
    dash.dash_length_min_m = dash_lengths.first().copied();
    dash.dash_length_median_m = dash_lengths.get(dash_lengths.len() / 2).copied();
    dash.dash_length_max_m = dash_lengths.last().copied();

    let mut lanelets = LaneletStats {
        total: map.lanelets.len(),
        ..LaneletStats::default()
    };
    for l in &map.lanelets {
        match l.kind {
            LaneletKind::Road => lanelets.road += 1,
            LaneletKind::Crosswalk => lanelets.crosswalk += 1,
            LaneletKind::Walkway => lanelets.walkway += 1,
        }
    }

    let points = map
        .elements
        .iter()
        .flat_map(|e| e.parts.iter().flatten())
        .chain(
            map.lanelets
                .iter()
                .flat_map(|l| l.left.iter().chain(&l.right)),
        );
    let mut extent: Option<MapExtent> = None;
    for p in points {
        let e = extent.get_or_insert(MapExtent {
            min_x_m: p.x,
            min_y_m: p.y,
            max_x_m: p.x,
            max_y_m: p.y,
            width_m: 0.0,
            height_m: 0.0,
        });
        e.min_x_m = e.min_x_m.min(p.x);
        e.min_y_m = e.min_y_m.min(p.y);
        e.max_x_m = e.max_x_m.max(p.x);
        e.max_y_m = e.max_y_m.max(p.y);
    }
    if let Some(e) = extent.as_mut() {
        e.width_m = e.max_x_m - e.min_x_m;
        e.height_m = e.max_y_m - e.min_y_m;
    }

    MapStats {
        name: map.name.clone(),
        origin: map.origin.clone(),
        left_hand_traffic: map.left_hand_traffic,
        classes,
        extent,
        lanelets,
        dashed_dividers: dash,
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::Point2;

    use super::*;
    use crate::element::{MapElement, Shape};

    fn origin() -> MapOrigin {
        MapOrigin {
            utm_zone: 32,
            northern: true,
            easting_m: 0.0,
            northing_m: 0.0,
            from_local_xy: false,
        }
    }

    #[test]
    fn counts_lengths_and_extent() {
        let line = |id, dash, parts: Vec<Vec<(f64, f64)>>| MapElement {
            id,
            class: ElementClass::Divider,
            shape: Shape::Polyline,
            parts: parts
                .into_iter()
                .map(|p| p.into_iter().map(|(x, y)| Point2::new(x, y)).collect())
                .collect(),
            ends_are_real: dash == DashPhase::Mapped,
            dash,
            boundary: None,
            width_m: 0.12,
            height_m: 0.0,
        };
        let map = HdMap {
            name: "t".into(),
            origin: origin(),
            left_hand_traffic: false,
            elements: vec![
                line(
                    1,
                    DashPhase::Mapped,
                    vec![vec![(0.0, 0.0), (3.0, 0.0)], vec![(6.0, 0.0), (10.0, 0.0)]],
                ),
                line(2, DashPhase::Unmapped, vec![vec![(0.0, -5.0), (0.0, 5.0)]]),
            ],
            lanelets: vec![],
        };
        let s = map_stats(&map);
        assert_eq!(s.classes.len(), 5);
        assert_eq!(
            s.classes["divider"],
            ClassStats {
                elements: 2,
                parts: 3,
                length_m: 17.0
            }
        );
        assert_eq!(s.classes["pole"].elements, 0);
        assert_eq!(
            (
                s.dashed_dividers.mapped,
                s.dashed_dividers.unmapped,
                s.dashed_dividers.mapped_dashes
            ),
            (1, 1, 2)
        );
        assert_eq!(s.dashed_dividers.dash_length_min_m, Some(3.0));
        assert_eq!(s.dashed_dividers.dash_length_max_m, Some(4.0));
        let e = s.extent.unwrap();
        assert_eq!(
            (e.min_x_m, e.min_y_m, e.width_m, e.height_m),
            (0.0, -5.0, 10.0, 10.0)
        );
        let json = serde_json::to_string(&s).unwrap();
        assert!(json.contains("\"stop_line\":{\"elements\":0"), "{json}");
        assert!(json.contains("\"has_mapped_dash_phase\":true"), "{json}");
    }

    #[test]
    fn map_without_dash_phase_says_so() {
        let map = HdMap {
            name: "e".into(),
            origin: origin(),
            left_hand_traffic: true,
            elements: vec![],
            lanelets: vec![],
        };
        let s = map_stats(&map);
        assert!(!s.dashed_dividers.has_mapped_dash_phase);
        assert_eq!(s.extent, None);
        assert_eq!(s.dashed_dividers.dash_length_median_m, None);
    }
}
