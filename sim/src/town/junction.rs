//! Junctions: the lanelets that carry traffic from each arriving lane to lanes of the other
//! roads (bounds are `virtual` lines, as in Lanelet2 maps: nothing is painted inside a
//! junction), and the corner curbs between neighbouring roads.
//!
//! Which lanes connect (handedness enters only through which side is the near side):
//! - straight on (turn within ±35°): lane `i` to lane `min(i, n_out - 1)`; extra outgoing lanes
//!   are fed from the outermost arriving lane;
//! - the turn across the oncoming traffic: innermost lane to innermost lane;
//! - the near-side turn: outermost lane to outermost lane;
//! - at a mouth with no straight-on road, the middle lanes split between the two turns.
//!
//! Turns beyond 150° (U-turns) are not made. A connection whose bounds would cross or pinch
//! (width under 1 m anywhere) is left out; a lane left without any connection is then given
//! the best-shaped one that exists, so every lane that reaches a junction leaves it.

use nalgebra::{Point2, Vector2};

use super::Counts;
use super::osm_out::{OsmDoc, tags};
use super::path::{direction, wrap};
use super::road::{Corner, LaneEnd, LaneletRec, LaneletRole, Mouth};

const STRAIGHT_RAD: f64 = 35.0 * std::f64::consts::PI / 180.0;
const MAX_TURN_RAD: f64 = 150.0 * std::f64::consts::PI / 180.0;
/// Point spacing of junction bounds, metres.
const STEP_M: f64 = 1.5;

/// A candidate connection: mouth and lane in, mouth and lane out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Link {
    mi: usize,
    li: usize,
    mo: usize,
    lo: usize,
}

/// Writes one junction's lanelets and corner curbs.
pub fn emit_junction(
    doc: &mut OsmDoc,
    mouths: &mut [Mouth],
    left_hand: bool,
    region: &str,
    lanelets: &mut Vec<LaneletRec>,
    counts: &mut Counts,
) -> Result<(), String> {
    mouths.sort_by(|a, b| a.heading_out.total_cmp(&b.heading_out));
    let n = mouths.len();
    let turn_of = |mi: usize, mo: usize| {
        let h_in = mouths[mi].heading_out + std::f64::consts::PI;
        wrap(mouths[mo].heading_out - h_in)
    };
    let mut wanted: Vec<Link> = Vec::new();
    for mi in 0..n {
        let n_in = mouths[mi].incoming.len();
        if n_in == 0 {
            continue;
        }
        let dests: Vec<(usize, f64)> = (0..n)
            .filter(|&mo| mo != mi && !mouths[mo].outgoing.is_empty())
            .map(|mo| (mo, turn_of(mi, mo)))
            .filter(|&(_, d)| d.abs() <= MAX_TURN_RAD)
            .collect();
        let has_straight = dests.iter().any(|&(_, d)| d.abs() <= STRAIGHT_RAD);
        for &(mo, delta) in &dests {
            let n_out = mouths[mo].outgoing.len();
            let near_side = if left_hand { delta > 0.0 } else { delta < 0.0 };
            if delta.abs() <= STRAIGHT_RAD {
                for li in 0..n_in {
                    wanted.push(Link {
                        mi,
                        li,
                        mo,
                        lo: li.min(n_out - 1),
                    });
                }
                for lo in n_in..n_out {
                    wanted.push(Link {
                        mi,
                        li: n_in - 1,
                        mo,
                        lo,
                    });
                }
            } else if near_side {
                wanted.push(Link {
                    mi,
                    li: n_in - 1,
                    mo,
                    lo: n_out - 1,
                });
                if !has_straight {
                    for li in n_in.div_ceil(2)..n_in.saturating_sub(1) {
                        let back = n_in - 1 - li;
                        wanted.push(Link {
                            mi,
                            li,
                            mo,
                            lo: (n_out - 1).saturating_sub(back),
                        });
                    }
                }
            } else {
                wanted.push(Link {
                    mi,
                    li: 0,
                    mo,
                    lo: 0,
                });
                if !has_straight {
                    for li in 1..n_in.div_ceil(2) {
                        wanted.push(Link {
                            mi,
                            li,
                            mo,
                            lo: li.min(n_out - 1),
                        });
                    }
                }
            }
        }
    }
    wanted.sort_by_key(|l| (l.mi, l.li, l.mo, l.lo));
    wanted.dedup();

    let mut made: Vec<(Link, Vec<Point2<f64>>, Vec<Point2<f64>>)> = Vec::new();
    for &link in &wanted {
        if let Some((l, r)) = shape(mouths, link) {
            made.push((link, l, r));
        }
    }
    // Lanes left without a connection get the best-shaped one there is.
    for mi in 0..n {
        for li in 0..mouths[mi].incoming.len() {
            if made.iter().any(|(k, _, _)| k.mi == mi && k.li == li) {
                continue;
            }
            if let Some(extra) = rescue(mouths, &made, |k| k.mi == mi && k.li == li, n) {
                made.push(extra);
            }
        }
    }
    for mo in 0..n {
        for lo in 0..mouths[mo].outgoing.len() {
            if made.iter().any(|(k, _, _)| k.mo == mo && k.lo == lo) {
                continue;
            }
            if let Some(extra) = rescue(mouths, &made, |k| k.mo == mo && k.lo == lo, n) {
                made.push(extra);
            }
        }
    }

    for (link, left, right) in &made {
        let a = mouths[link.mi].incoming[link.li];
        let b = mouths[link.mo].outgoing[link.lo];
        let lw = bound_way(doc, left, a.left.0, b.left.0);
        let rw = bound_way(doc, right, a.right.0, b.right.0);
        let delta = turn_of(link.mi, link.mo);
        let turn = if delta.abs() <= STRAIGHT_RAD {
            "straight"
        } else if delta > 0.0 {
            "left"
        } else {
            "right"
        };
        let id = doc.relation(
            vec![("left", lw), ("right", rw)],
            tags(&[
                ("type", "lanelet"),
                ("subtype", "road"),
                ("location", "urban"),
                ("one_way", "yes"),
                ("turn_direction", turn),
                ("region", region),
            ]),
        );
        let length_m = polyline_length(&midline(left, right));
        counts.lane_m += length_m;
        counts.junction_lanelets += 1;
        lanelets.push(LaneletRec {
            id,
            kind: LaneletRole::Junction,
            start: (a.left.0, a.right.0),
            end: (b.left.0, b.right.0),
            dead_end: false,
            dead_start: false,
            length_m,
        });
    }

    // Corner curbs between neighbouring mouths (counter-clockwise order): from the left
    // corner of one to the right corner of the next, where the gap between them is a corner
    // (not the outside of a reflex angle).
    if n >= 2 {
        for k in 0..n {
            let (m1, m2) = (&mouths[k], &mouths[(k + 1) % n]);
            let gap = wrap(m2.heading_out - m1.heading_out).rem_euclid(std::f64::consts::TAU);
            if n == 2 && gap > std::f64::consts::PI {
                continue;
            }
            if gap > 200f64.to_radians() {
                continue;
            }
            if let (Some(c1), Some(c2)) = (m1.corner_left, m2.corner_right) {
                corner_curb(doc, c1, m1.heading_out, c2, m2.heading_out, counts);
            }
        }
    }
    Ok(())
}

/// The bounds of a connection, or `None` if they would cross or pinch.
fn shape(mouths: &[Mouth], k: Link) -> Option<(Vec<Point2<f64>>, Vec<Point2<f64>>)> {
    let a: LaneEnd = mouths[k.mi].incoming[k.li];
    let b: LaneEnd = mouths[k.mo].outgoing[k.lo];
    let h_in = mouths[k.mi].heading_out + std::f64::consts::PI;
    let h_out = mouths[k.mo].heading_out;
    let mid_a = Point2::from((a.left.1.coords + a.right.1.coords) * 0.5);
    let mid_b = Point2::from((b.left.1.coords + b.right.1.coords) * 0.5);
    let chord = (mid_b - mid_a).norm();
    if chord < 0.5 {
        return None;
    }
    let scale = chord;
    let steps = ((chord * 1.3 / STEP_M).ceil() as usize).max(3);
    let left = hermite(
        a.left.1,
        direction(h_in) * scale,
        b.left.1,
        direction(h_out) * scale,
        steps,
    );
    let right = hermite(
        a.right.1,
        direction(h_in) * scale,
        b.right.1,
        direction(h_out) * scale,
        steps,
    );
    for i in 0..=steps {
        let tangent = if i < steps {
            (left[i + 1] - left[i]) + (right[i + 1] - right[i])
        } else {
            (left[i] - left[i - 1]) + (right[i] - right[i - 1])
        };
        let across = left[i] - right[i];
        let width = across.norm();
        let side = tangent.x * across.y - tangent.y * across.x;
        if width < 1.0 || side <= 0.0 {
            return None;
        }
    }
    if self_crossing(&left) || self_crossing(&right) {
        return None;
    }
    Some((left, right))
}

/// The connection (among all the junction allows) that serves `needs` with the widest
/// narrowest point, if any.
fn rescue(
    mouths: &[Mouth],
    made: &[(Link, Vec<Point2<f64>>, Vec<Point2<f64>>)],
    needs: impl Fn(&Link) -> bool,
    n: usize,
) -> Option<(Link, Vec<Point2<f64>>, Vec<Point2<f64>>)> {
    let mut best: Option<(f64, (Link, Vec<Point2<f64>>, Vec<Point2<f64>>))> = None;
    for mi in 0..n {
        for mo in 0..n {
            if mi == mo {
                continue;
            }
            let h_in = mouths[mi].heading_out + std::f64::consts::PI;
            if wrap(mouths[mo].heading_out - h_in).abs() > MAX_TURN_RAD {
                continue;
            }
            for li in 0..mouths[mi].incoming.len() {
                for lo in 0..mouths[mo].outgoing.len() {
                    let link = Link { mi, li, mo, lo };
                    if !needs(&link) || made.iter().any(|(k, _, _)| *k == link) {
                        continue;
                    }
                    if let Some((l, r)) = shape(mouths, link) {
                        let narrow = l
                            .iter()
                            .zip(&r)
                            .map(|(p, q)| (p - q).norm())
                            .fold(f64::INFINITY, f64::min);
                        if best.as_ref().is_none_or(|(w, _)| narrow > *w) {
                            best = Some((narrow, (link, l, r)));
                        }
                    }
                }
            }
        }
    }
    best.map(|(_, x)| x)
}

/// A cubic Hermite curve from `p0` (tangent `t0`) to `p1` (tangent `t1`), `steps + 1` points.
fn hermite(
    p0: Point2<f64>,
    t0: Vector2<f64>,
    p1: Point2<f64>,
    t1: Vector2<f64>,
    steps: usize,
) -> Vec<Point2<f64>> {
    (0..=steps)
        .map(|i| {
            let s = i as f64 / steps as f64;
            let (s2, s3) = (s * s, s * s * s);
            let h00 = 2.0 * s3 - 3.0 * s2 + 1.0;
            let h10 = s3 - 2.0 * s2 + s;
            let h01 = -2.0 * s3 + 3.0 * s2;
            let h11 = s3 - s2;
            Point2::from(p0.coords * h00 + t0 * h10 + p1.coords * h01 + t1 * h11)
        })
        .collect()
}

/// A virtual way along `pts`, its ends on the given nodes.
fn bound_way(doc: &mut OsmDoc, pts: &[Point2<f64>], first: i64, last: i64) -> i64 {
    let mut nodes = Vec::with_capacity(pts.len());
    nodes.push(first);
    for p in &pts[1..pts.len() - 1] {
        nodes.push(doc.node(*p));
    }
    nodes.push(last);
    doc.way(nodes, tags(&[("type", "virtual")]))
}

/// The curb around a junction corner, from `c1` (leaving along `-h1`, into the junction) to
/// `c2` (leaving along `h2`).
fn corner_curb(doc: &mut OsmDoc, c1: Corner, h1: f64, c2: Corner, h2: f64, counts: &mut Counts) {
    let chord = (c2.p - c1.p).norm();
    if chord < 0.5 {
        return;
    }
    let steps = ((chord * 1.3 / STEP_M).ceil() as usize).max(2);
    let pts = hermite(
        c1.p,
        direction(h1 + std::f64::consts::PI) * chord * 0.8,
        c2.p,
        direction(h2) * chord * 0.8,
        steps,
    );
    if self_crossing(&pts) {
        return;
    }
    let mut nodes = vec![c1.node];
    for p in &pts[1..pts.len() - 1] {
        nodes.push(doc.node(*p));
    }
    nodes.push(c2.node);
    // The road with the softer edge decides (a road border where either has one).
    let (ty, sub) = if c1.kind.0 == "road_border" || c2.kind.0 == "road_border" {
        ("road_border", None)
    } else {
        ("curbstone", c1.kind.1.or(c2.kind.1))
    };
    let mut tg = tags(&[("type", ty)]);
    if let Some(s) = sub {
        tg.push(("subtype", s.to_string()));
    }
    doc.way(nodes, tg);
    counts.boundaries += 1;
}

fn midline(l: &[Point2<f64>], r: &[Point2<f64>]) -> Vec<Point2<f64>> {
    l.iter()
        .zip(r)
        .map(|(a, b)| Point2::from((a.coords + b.coords) * 0.5))
        .collect()
}

fn polyline_length(p: &[Point2<f64>]) -> f64 {
    p.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
}

/// True if two non-adjacent segments of the polyline intersect.
fn self_crossing(p: &[Point2<f64>]) -> bool {
    let n = p.len();
    for i in 0..n.saturating_sub(1) {
        for j in i + 2..n.saturating_sub(1) {
            if segments_cross(p[i], p[i + 1], p[j], p[j + 1]) {
                return true;
            }
        }
    }
    false
}

fn segments_cross(a: Point2<f64>, b: Point2<f64>, c: Point2<f64>, d: Point2<f64>) -> bool {
    let cross = |o: Point2<f64>, p: Point2<f64>, q: Point2<f64>| {
        (p.x - o.x) * (q.y - o.y) - (p.y - o.y) * (q.x - o.x)
    };
    let (d1, d2) = (cross(c, d, a), cross(c, d, b));
    let (d3, d4) = (cross(a, b, c), cross(a, b, d));
    d1 * d2 < 0.0 && d3 * d4 < 0.0
}
