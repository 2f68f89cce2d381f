//! Hand-built maps for unit tests.

use bevloc_map::{
    BoundaryKind, DashPhase, ElementClass, HdMap, Lanelet, LaneletKind, MapElement, Shape,
};
use nalgebra::Point2;

fn p(x: f64, y: f64) -> Point2<f64> {
    Point2::new(x, y)
}

pub(crate) fn element(
    id: i64,
    class: ElementClass,
    parts: Vec<Vec<Point2<f64>>>,
    width_m: f64,
    dash: DashPhase,
) -> MapElement {
    MapElement {
        id,
        class,
        shape: if class == ElementClass::Pole {
            Shape::Point
        } else {
            Shape::Polyline
        },
        parts,
        ends_are_real: matches!(class, ElementClass::StopLine) || dash == DashPhase::Mapped,
        dash,
        boundary: None,
        width_m,
        height_m: 0.0,
    }
}

pub(crate) fn polygon(id: i64, class: ElementClass, ring: Vec<Point2<f64>>) -> MapElement {
    MapElement {
        shape: Shape::Polygon,
        ends_are_real: true,
        ..element(id, class, vec![ring], 0.0, DashPhase::Solid)
    }
}

pub(crate) fn lanelet(
    id: i64,
    kind: LaneletKind,
    left: Vec<Point2<f64>>,
    right: Vec<Point2<f64>>,
) -> Lanelet {
    Lanelet {
        id,
        kind,
        left,
        right,
        one_way: true,
    }
}

pub(crate) fn empty_map() -> HdMap {
    HdMap::in_local_frame("test", Vec::new(), Vec::new())
}

/// A 100 m two-lane road along +x: lanes y in [-3.5, 0] (eastbound) and [0, 3.5]
/// (westbound), a 0.15 m solid divider at y = 0, high curbs at y = +-3.5, a 0.3 m stop line
/// across the eastbound lane at x = 50, a 5 m pole at (20, -5) and a 2 m wall at y = -8 from
/// x = 0 to 20.
pub(crate) fn straight_road() -> HdMap {
    let mut map = empty_map();
    let line = |y: f64| vec![p(0.0, y), p(25.0, y), p(50.0, y), p(75.0, y), p(100.0, y)];
    map.lanelets
        .push(lanelet(1, LaneletKind::Road, line(0.0), line(-3.5)));
    map.lanelets.push(lanelet(
        2,
        LaneletKind::Road,
        line(0.0).into_iter().rev().collect(),
        line(3.5).into_iter().rev().collect(),
    ));
    map.elements.push(element(
        3,
        ElementClass::Divider,
        vec![line(0.0)],
        0.15,
        DashPhase::Solid,
    ));
    for (id, y) in [(4, -3.5), (5, 3.5)] {
        let mut curb = element(
            id,
            ElementClass::Boundary,
            vec![line(y)],
            0.2,
            DashPhase::Solid,
        );
        curb.boundary = Some(BoundaryKind::CurbHigh);
        curb.height_m = 0.15;
        map.elements.push(curb);
    }
    map.elements.push(element(
        6,
        ElementClass::StopLine,
        vec![vec![p(50.0, -3.5), p(50.0, 0.0)]],
        0.3,
        DashPhase::Solid,
    ));
    let mut pole = element(
        7,
        ElementClass::Pole,
        vec![vec![p(20.0, -5.0)]],
        0.0,
        DashPhase::Solid,
    );
    pole.height_m = 5.0;
    map.elements.push(pole);
    let mut wall = element(
        8,
        ElementClass::Boundary,
        vec![vec![p(0.0, -8.0), p(20.0, -8.0)]],
        0.3,
        DashPhase::Solid,
    );
    wall.boundary = Some(BoundaryKind::Wall);
    wall.height_m = 2.0;
    map.elements.push(wall);
    map
}
