//! Lanelet rules: bound orientation and the kind of surface.

use nalgebra::Point2;

use crate::element::LaneletKind;

use super::geom::signed_side;

/// Orients the two bounds so both run in the lanelet's direction with `left` on the left.
///
/// Lanelet2 lets a bound's way run against the lanelet; its loader fixes this with
/// `geometry::align`, and this is the same rule: reverse `left` if the middle of `right` is not
/// on its right, then reverse `right` if the middle of `left` is not on its left. The direction
/// of travel is therefore the one in which the left bound is on the left.
pub fn align_bounds(left: &mut [Point2<f64>], right: &mut [Point2<f64>]) {
    if left.len() < 2 || right.len() < 2 {
        return;
    }
    if signed_side(left, middle(right)) >= 0.0 {
        left.reverse();
    }
    if signed_side(right, middle(left)) <= 0.0 {
        right.reverse();
    }
}

/// Lanelet2's "middle point" of a bound: the middle vertex, or the mean of the two ends.
fn middle(ls: &[Point2<f64>]) -> Point2<f64> {
    if ls.len() > 2 {
        ls[ls.len() / 2]
    } else {
        let a = ls[0];
        let b = ls[ls.len() - 1];
        Point2::from((a.coords + b.coords) * 0.5)
    }
}

/// Way types that are physical borders (not paint, not virtual).
pub fn is_physical_border(way_type: Option<&str>) -> bool {
    matches!(
        way_type,
        Some("curbstone" | "road_border" | "wall" | "fence" | "guard_rail")
    )
}

/// The kind of a lanelet from its `subtype` and the types of its bound ways.
///
/// - Both bounds `zebra_marking`: [`LaneletKind::Crosswalk`] whatever the subtype (Karlsruhe maps
///   its four zebra crossings as `subtype=road` lanelets between the zebra's edges).
/// - `crosswalk` with a physical border (curbstone, wall, fence, ...) as a bound: a sidewalk
///   mis-tagged as crosswalk (Karlsruhe: five, between a high curb and a wall), so
///   [`LaneletKind::Walkway`]; otherwise [`LaneletKind::Crosswalk`].
/// - `walkway`, `exit`, `stairs`, `pedestrian`: [`LaneletKind::Walkway`].
/// - Anything else (`road`, `highway`, `bus_lane`, `bicycle_lane`, `parking`, `play_street`,
///   `emergency_lane`, `rail` (trams in the street), none): [`LaneletKind::Road`], Lanelet2's
///   default subtype being `road`.
pub fn lanelet_kind(
    subtype: Option<&str>,
    left_type: Option<&str>,
    right_type: Option<&str>,
) -> LaneletKind {
    if left_type == Some("zebra_marking") && right_type == Some("zebra_marking") {
        return LaneletKind::Crosswalk;
    }
    match subtype {
        Some("crosswalk") if is_physical_border(left_type) || is_physical_border(right_type) => {
            LaneletKind::Walkway
        }
        Some("crosswalk") => LaneletKind::Crosswalk,
        Some("walkway" | "exit" | "stairs" | "pedestrian") => LaneletKind::Walkway,
        _ => LaneletKind::Road,
    }
}

/// `one_way` from its tag value; absent, roads are one-way and pedestrian surfaces are not.
/// `None` for a value that is neither yes/true nor no/false.
pub fn one_way(tag: Option<&str>, kind: LaneletKind) -> Option<bool> {
    match tag {
        None => Some(kind == LaneletKind::Road),
        Some("yes" | "true") => Some(true),
        Some("no" | "false") => Some(false),
        Some(_) => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(pts: &[(f64, f64)]) -> Vec<Point2<f64>> {
        pts.iter().map(|&(x, y)| Point2::new(x, y)).collect()
    }

    #[test]
    fn aligns_reversed_bounds() {
        let good_left = line(&[(0.0, 3.0), (5.0, 3.0), (10.0, 3.0)]);
        let good_right = line(&[(0.0, 0.0), (5.0, 0.0), (10.0, 0.0)]);
        for (flip_l, flip_r) in [(false, false), (true, false), (false, true), (true, true)] {
            let mut l = good_left.clone();
            let mut r = good_right.clone();
            if flip_l {
                l.reverse();
            }
            if flip_r {
                r.reverse();
            }
            align_bounds(&mut l, &mut r);
            // Direction of travel is +x for the unflipped pair, -x when the left bound was
            // reversed (then it is the right of the other direction... and the pair follows).
            let dl = l[l.len() - 1] - l[0];
            let dr = r[r.len() - 1] - r[0];
            assert!(dl.dot(&dr) > 0.0, "{flip_l} {flip_r}: bounds run apart");
            assert!(
                signed_side(&r, l[1]) > 0.0,
                "{flip_l} {flip_r}: left is not left"
            );
            assert!(
                signed_side(&l, r[1]) < 0.0,
                "{flip_l} {flip_r}: right is not right"
            );
        }
    }

    #[test]
    fn kinds_and_one_way() {
        assert_eq!(
            lanelet_kind(Some("road"), Some("zebra_marking"), Some("zebra_marking")),
            LaneletKind::Crosswalk
        );
        assert_eq!(
            lanelet_kind(Some("crosswalk"), Some("curbstone"), Some("wall")),
            LaneletKind::Walkway
        );
        assert_eq!(
            lanelet_kind(
                Some("crosswalk"),
                Some("pedestrian_marking"),
                Some("pedestrian_marking")
            ),
            LaneletKind::Crosswalk
        );
        assert_eq!(
            lanelet_kind(Some("walkway"), None, None),
            LaneletKind::Walkway
        );
        assert_eq!(
            lanelet_kind(Some("bicycle_lane"), None, None),
            LaneletKind::Road
        );
        assert_eq!(lanelet_kind(None, None, None), LaneletKind::Road);
        assert_eq!(one_way(None, LaneletKind::Road), Some(true));
        assert_eq!(one_way(None, LaneletKind::Crosswalk), Some(false));
        assert_eq!(one_way(Some("false"), LaneletKind::Road), Some(false));
        assert_eq!(one_way(Some("maybe"), LaneletKind::Road), None);
    }
}
