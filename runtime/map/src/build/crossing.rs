//! Which geometry is "the" crossing, so one painted crossing is one element.
//!
//! A crossing can be drawn up to three times: Tokyo has, per crossing, a `crosswalk_polygon`
//! area (Autoware's outline of the painted area), a crosswalk lanelet between two
//! `zebra_marking` edges, and one `pedestrian_marking` area per stripe. Karlsruhe draws a zebra
//! crossing as a lanelet between two `zebra_marking` edges, and a signalised crossing as two
//! `pedestrian_marking` lines (its painted edge lines; the lanelet between them is not paint).
//!
//! Rule, in order; a polygon whose centroid lies inside a polygon already chosen is a duplicate
//! and dropped:
//! 1. every `crosswalk_polygon` area;
//! 2. every lanelet whose two bounds are `zebra_marking` ways: the ring left bound + reversed
//!    right bound (bounds already oriented); its two zebra ways are then not used again;
//! 3. every `pedestrian_marking` area (`area=yes`; a stripe outside any chosen crossing);
//! 4. (not here) `pedestrian_marking` lines and left-over `zebra_marking` ways are polylines.
//!
//! Rings are made counter-clockwise, without a repeated closing point.

use nalgebra::Point2;

use super::geom::{centroid, point_in_polygon, signed_area};

/// A candidate crossing ring and the id it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Ring {
    pub id: i64,
    pub points: Vec<Point2<f64>>,
}

/// The rings of rules 1-3, each list in file order; returns the chosen rings in that order.
pub fn select(
    crosswalk_polygons: Vec<Ring>,
    zebra_lanelets: Vec<Ring>,
    marking_areas: Vec<Ring>,
) -> Vec<Ring> {
    let mut chosen: Vec<Ring> = Vec::new();
    for ring in crosswalk_polygons
        .into_iter()
        .chain(zebra_lanelets)
        .chain(marking_areas)
    {
        let Some(ring) = normalise(ring) else {
            continue;
        };
        let Some(c) = centroid(&ring.points) else {
            continue;
        };
        if chosen.iter().any(|k| point_in_polygon(c, &k.points)) {
            log::debug!(
                "crossing ring {} lies inside an earlier crossing: dropped",
                ring.id
            );
            continue;
        }
        chosen.push(ring);
    }
    chosen
}

/// Drops a repeated closing point and makes the ring counter-clockwise; `None` if fewer than
/// three points remain or the ring has no area.
pub fn normalise(mut ring: Ring) -> Option<Ring> {
    if ring.points.len() > 1 && ring.points.first() == ring.points.last() {
        ring.points.pop();
    }
    if ring.points.len() < 3 {
        return None;
    }
    let a = signed_area(&ring.points);
    if a.abs() < 1e-6 {
        return None;
    }
    if a < 0.0 {
        ring.points.reverse();
    }
    Some(ring)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rect(id: i64, x0: f64, y0: f64, x1: f64, y1: f64, closed: bool) -> Ring {
        let mut points = vec![
            Point2::new(x0, y0),
            Point2::new(x0, y1),
            Point2::new(x1, y1),
            Point2::new(x1, y0),
        ];
        if closed {
            points.push(points[0]);
        }
        Ring { id, points }
    }

    #[test]
    fn one_crossing_drawn_three_times_is_one_element() {
        let outline = rect(1, 0.0, 0.0, 6.0, 4.0, true);
        let lanelet = rect(2, 0.1, 0.0, 6.0, 4.1, false);
        let stripes: Vec<Ring> = (0..4)
            .map(|i| rect(10 + i, 0.5 + i as f64, 0.2, 0.9 + i as f64, 3.8, true))
            .collect();
        let lone_stripe = rect(20, 50.0, 0.0, 50.5, 3.0, true);
        let mut marks = stripes;
        marks.push(lone_stripe);
        let out = select(vec![outline], vec![lanelet], marks);
        assert_eq!(out.iter().map(|r| r.id).collect::<Vec<_>>(), vec![1, 20]);
        assert_eq!(out[0].points.len(), 4, "closing point dropped");
        assert!(signed_area(&out[0].points) > 0.0, "counter-clockwise");
    }

    #[test]
    fn degenerate_rings_are_dropped() {
        let flat = Ring {
            id: 3,
            points: vec![
                Point2::new(0.0, 0.0),
                Point2::new(1.0, 0.0),
                Point2::new(2.0, 0.0),
            ],
        };
        assert!(select(vec![flat], vec![], vec![]).is_empty());
    }
}
