//! The typed contents of an HD map, in the local metric map frame.

use alloc::string::String;
use alloc::vec::Vec;

use nalgebra::Point2;
use serde::{Deserialize, Serialize};

/// The semantic class of a map element: the five classes that the model sees.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ElementClass {
    /// Road boundary: road_border, curbstone, guard_rail, fence, wall.
    Boundary,
    /// Lane divider: line_thin or line_thick, solid or dashed.
    Divider,
    /// Stop line.
    StopLine,
    /// Pedestrian crossing: zebra_marking, pedestrian_marking, crosswalk lanelets and polygons.
    Crossing,
    /// Pole-like landmark: traffic_light, traffic_sign.
    Pole,
}

impl ElementClass {
    /// All classes, in code order.
    pub const ALL: [ElementClass; 5] = [
        ElementClass::Boundary,
        ElementClass::Divider,
        ElementClass::StopLine,
        ElementClass::Crossing,
        ElementClass::Pole,
    ];

    /// The key used in JSON reports (`bevloc-host map`).
    pub fn key(self) -> &'static str {
        match self {
            ElementClass::Boundary => "boundary",
            ElementClass::Divider => "divider",
            ElementClass::StopLine => "stop_line",
            ElementClass::Crossing => "crossing",
            ElementClass::Pole => "pole",
        }
    }

    /// True for the classes that fix the position along the road on their own.
    pub fn is_longitudinal_cue(self) -> bool {
        matches!(
            self,
            ElementClass::StopLine | ElementClass::Crossing | ElementClass::Pole
        )
    }
}

/// Geometric shape of an element.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Shape {
    /// One point (pole-like landmark); its single part has one point.
    Point,
    /// An open polyline.
    Polyline,
    /// A closed polygon; the last point is not repeated.
    Polygon,
}

/// The physical kind of a road boundary, for rendering (height, material).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BoundaryKind {
    RoadBorder,
    CurbLow,
    CurbHigh,
    GuardRail,
    Fence,
    Wall,
}

/// Whether a dashed divider's dashes are placed by the map.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DashPhase {
    /// Not a dashed line.
    Solid,
    /// Dash starts and ends are tagged on nodes: each dash is its own part, and its ends are
    /// real paint ends (longitudinal cues).
    Mapped,
    /// Dashed, but the map gives no dash positions: the element has one part (the whole line)
    /// and any rendered dash pattern carries no longitudinal information.
    Unmapped,
}

/// One typed map element, in the map frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapElement {
    /// The id of the OSM way (or relation, for crosswalk lanelets) it came from.
    pub id: i64,
    pub class: ElementClass,
    pub shape: Shape,
    /// Painted or physical runs. A solid line has one part; a mapped dashed line has one part
    /// per dash; a polygon has one closed ring; a pole has one part with one point.
    pub parts: Vec<Vec<Point2<f64>>>,
    /// True if the ends of each part are physical ends (dash ends, stop line ends), rather than
    /// the place where the way happens to be split from the next one.
    pub ends_are_real: bool,
    /// Set for dividers.
    pub dash: DashPhase,
    /// Set for boundaries.
    pub boundary: Option<BoundaryKind>,
    /// Painted width in metres (markings), or the cross-section width of a physical boundary.
    pub width_m: f64,
    /// Height above the road in metres: 0 for paint, curb height, pole height.
    pub height_m: f64,
}

impl MapElement {
    /// Total length of all parts in metres (polygons include the closing edge; points are 0).
    pub fn length_m(&self) -> f64 {
        let mut total = 0.0;
        for part in &self.parts {
            for w in part.windows(2) {
                total += (w[1] - w[0]).norm();
            }
            if self.shape == Shape::Polygon && part.len() > 2 {
                total += (part[0] - part[part.len() - 1]).norm();
            }
        }
        total
    }
}

/// The kind of surface a lanelet covers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LaneletKind {
    /// Drivable road (road, highway, bus_lane, bicycle_lane, ...).
    Road,
    /// A crosswalk lanelet (drawn as zebra stripes over the road).
    Crosswalk,
    /// Walkway, exit or other non-drivable area (drawn as sidewalk).
    Walkway,
}

/// A lanelet: the drivable surface between a left and a right bound, directed along travel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Lanelet {
    pub id: i64,
    pub kind: LaneletKind,
    /// Left bound, in the lanelet's direction of travel.
    pub left: Vec<Point2<f64>>,
    /// Right bound, in the lanelet's direction of travel.
    pub right: Vec<Point2<f64>>,
    /// False when the lanelet may be driven in both directions (`one_way=no`).
    pub one_way: bool,
}

/// Where the local map frame sits on the earth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapOrigin {
    /// UTM zone number (1..=60).
    pub utm_zone: u8,
    pub northern: bool,
    /// UTM easting and northing of the local frame's origin, in metres.
    pub easting_m: f64,
    pub northing_m: f64,
    /// True when the node coordinates came from `local_x`/`local_y` tags (Autoware/MGRS).
    pub from_local_xy: bool,
}

/// A loaded HD map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HdMap {
    /// Source name (the file stem), for reports.
    pub name: String,
    pub origin: MapOrigin,
    /// True if the map drives on the left (Japan, UK, ...).
    pub left_hand_traffic: bool,
    pub elements: Vec<MapElement>,
    pub lanelets: Vec<Lanelet>,
}

impl HdMap {
    /// A map built in code rather than loaded from a file (tests, synthetic scenes): its local
    /// frame is taken as is, right-hand traffic, with a nominal origin at UTM 32N (0, 0) that
    /// only reports read.
    pub fn in_local_frame(name: &str, elements: Vec<MapElement>, lanelets: Vec<Lanelet>) -> HdMap {
        HdMap {
            name: name.into(),
            origin: MapOrigin {
                utm_zone: 32,
                northern: true,
                easting_m: 0.0,
                northing_m: 0.0,
                from_local_xy: false,
            },
            left_hand_traffic: false,
            elements,
            lanelets,
        }
    }
}
