//! Dashes of dashed dividers whose dash starts and ends are tagged on nodes.
//!
//! Tagging seen in the bundled maps: a node tagged `type=start` (Karlsruhe) or `type=begin`
//! (Tokyo) is where a dash's paint starts, `type=end` where it ends. The nodes are shared with
//! other ways (a solid line, a curb, a virtual line), whose own geometry ignores the tags.
//!
//! Rules, per way:
//! - **Reading direction.** Tags are read along the way, a dash running from a start to the next
//!   end. A way whose first tag is an end *and* whose last tag is a start is read backwards:
//!   its tags were set against its drawing direction (Karlsruhe way 43542 runs opposite its
//!   neighbour 43540 and mirrors its pattern exactly when read backwards; read forwards it would
//!   begin with a 1.2 m dash inside the pedestrian crossing line).
//! - **Way ends inside a dash.** If the first tag is an end, the dash began before the way's
//!   first node; if the last tag is a start, it goes on past the last node. Such a partial dash
//!   is kept when that untagged stretch is at most [`MAX_TAIL_M`] long.
//! - **Untagged stretches.** Between the first and the last tag, untagged nodes are inside a dash
//!   or a gap as the tags say. Before the first / after the last tag, an untagged stretch longer
//!   than [`MAX_TAIL_M`] is not a gap but paint the mapper did not tag (Karlsruhe way 43618
//!   has 156 m of untagged line, then tagged 3 m dashes): it is returned as an unmapped stretch.
//! - **Dashes across ways.** A partial dash whose open end is a node where exactly one other
//!   mapped divider has a partial dash is joined with it into one dash ([`stitch`]), owned by
//!   the way holding the longer piece. A partial dash with no partner keeps the way's end as its
//!   end (the line really starts or stops there, or continues as a solid line).
//! - Malformed sequences: a second start before an end closes the running dash at that node; an
//!   end without a start is ignored. Dashes shorter than 1 mm are dropped.

use std::collections::{BTreeMap, HashSet};

use nalgebra::Point2;

use crate::osm::Tags;

use super::geom::polyline_length;

/// Longest untagged stretch at a way's start or end that still belongs to the tagged dash
/// pattern (as a partial dash or a gap). Longer than every dash (6 m) and gap (9 m) in the
/// bundled maps, shorter than the untagged stretches Karlsruhe leaves (11 m and more).
pub const MAX_TAIL_M: f64 = 10.0;

/// A dash boundary tagged on a node.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DashTag {
    Start,
    End,
}

/// The dash tag of a node, if any (`type=start`, `type=begin` or `type=end`).
pub fn dash_tag(tags: &Tags) -> Option<DashTag> {
    match tags.get("type") {
        Some("start" | "begin") => Some(DashTag::Start),
        Some("end") => Some(DashTag::End),
        _ => None,
    }
}

/// One dash, in the way's direction.
#[derive(Debug, Clone, PartialEq)]
pub struct DashPart {
    pub points: Vec<Point2<f64>>,
    /// The way's first node, when the dash runs through it untagged (began in another way).
    pub open_start: Option<i64>,
    /// The way's last node, when the dash runs through it untagged.
    pub open_end: Option<i64>,
}

/// A tagged dashed way, split.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DashSplit {
    /// The dashes, in the way's direction and order.
    pub dashes: Vec<DashPart>,
    /// Stretches of paint whose dashes the map does not give.
    pub unmapped: Vec<Vec<Point2<f64>>>,
}

/// Splits a way into dashes; `None` if none of its nodes carries a dash tag.
/// The three slices are parallel (one entry per node of the way).
pub fn split_dashes(
    ids: &[i64],
    points: &[Point2<f64>],
    tags: &[Option<DashTag>],
) -> Option<DashSplit> {
    let tagged: Vec<usize> = (0..tags.len().min(points.len()).min(ids.len()))
        .filter(|&i| tags[i].is_some())
        .collect();
    let (&first, &last) = (tagged.first()?, tagged.last()?);
    let backwards = tags[first] == Some(DashTag::End) && tags[last] == Some(DashTag::Start);
    if !backwards {
        return Some(split_forward(ids, points, tags));
    }
    let rids: Vec<i64> = ids.iter().rev().copied().collect();
    let rpts: Vec<Point2<f64>> = points.iter().rev().copied().collect();
    let rtags: Vec<Option<DashTag>> = tags.iter().rev().copied().collect();
    let mut split = split_forward(&rids, &rpts, &rtags);
    // Back to the way's direction.
    split.dashes.reverse();
    for d in &mut split.dashes {
        d.points.reverse();
        std::mem::swap(&mut d.open_start, &mut d.open_end);
    }
    split.unmapped.reverse();
    for u in &mut split.unmapped {
        u.reverse();
    }
    Some(split)
}

fn split_forward(ids: &[i64], points: &[Point2<f64>], tags: &[Option<DashTag>]) -> DashSplit {
    let n = points.len().min(ids.len()).min(tags.len());
    let mut s = Vec::with_capacity(n);
    let mut acc = 0.0;
    for i in 0..n {
        if i > 0 {
            acc += (points[i] - points[i - 1]).norm();
        }
        s.push(acc);
    }
    let mut out = DashSplit::default();
    let tagged: Vec<usize> = (0..n).filter(|&i| tags[i].is_some()).collect();
    let (Some(&first), Some(&last)) = (tagged.first(), tagged.last()) else {
        return out;
    };
    let total = s.last().copied().unwrap_or(0.0);

    // (start index, start is open)
    let mut current: Option<(usize, bool)> = None;
    let head = s[first];
    match tags[first] {
        Some(DashTag::End) if head <= MAX_TAIL_M => current = Some((0, true)),
        _ if head > MAX_TAIL_M => out.unmapped.push(points[..=first].to_vec()),
        _ => {}
    }
    let push = |out: &mut DashSplit, from: usize, open_start: bool, to: usize, open_end: bool| {
        let pts = points[from..=to].to_vec();
        if pts.len() >= 2 && polyline_length(&pts) >= 1e-3 {
            out.dashes.push(DashPart {
                points: pts,
                open_start: open_start.then(|| ids[from]),
                open_end: open_end.then(|| ids[to]),
            });
        }
    };
    for &i in &tagged {
        match tags[i] {
            Some(DashTag::Start) => {
                if let Some((from, open)) = current {
                    log::debug!(
                        "dash start at node {} inside a dash: closing the running dash there",
                        ids[i]
                    );
                    push(&mut out, from, open, i, false);
                }
                current = Some((i, false));
            }
            Some(DashTag::End) => {
                if let Some((from, open)) = current.take() {
                    push(&mut out, from, open, i, false);
                }
            }
            None => {}
        }
    }
    let tail = total - s[last];
    match current {
        Some((from, open)) if tail <= MAX_TAIL_M => push(&mut out, from, open, n - 1, true),
        _ if tail > MAX_TAIL_M => out.unmapped.push(points[last..n].to_vec()),
        _ => {}
    }
    out.unmapped
        .retain(|u| u.len() >= 2 && polyline_length(u) >= 1e-3);
    out
}

/// Joins partial dashes that continue across a shared node: see the module rules.
/// `ways[w]` holds the dashes of one mapped divider; joined dashes lose their open ends.
pub fn stitch(ways: &mut [Vec<DashPart>]) {
    // node -> (way, part, open end is the part's last point)
    let mut ends: BTreeMap<i64, Vec<(usize, usize, bool)>> = BTreeMap::new();
    for (w, parts) in ways.iter().enumerate() {
        for (p, part) in parts.iter().enumerate() {
            match (part.open_start, part.open_end) {
                (Some(n), None) => ends.entry(n).or_default().push((w, p, false)),
                (None, Some(n)) => ends.entry(n).or_default().push((w, p, true)),
                _ => {}
            }
        }
    }
    let mut removed: HashSet<(usize, usize)> = HashSet::new();
    for list in ends.values() {
        let [a, b] = list.as_slice() else { continue };
        if a.0 == b.0 {
            continue;
        }
        let (Some(pa), Some(pb)) = (
            ways.get(a.0).and_then(|w| w.get(a.1)),
            ways.get(b.0).and_then(|w| w.get(b.1)),
        ) else {
            continue;
        };
        // ap ends at the shared node, bp starts there.
        let mut ap = pa.points.clone();
        if !a.2 {
            ap.reverse();
        }
        let mut bp = pb.points.clone();
        if b.2 {
            bp.reverse();
        }
        let a_longer = polyline_length(&pa.points) >= polyline_length(&pb.points);
        let mut joined = ap;
        let skip = usize::from(joined.last() == bp.first());
        joined.extend(bp.iter().skip(skip).copied());
        let (owner, other, flipped) = if a_longer { (a, b, !a.2) } else { (b, a, b.2) };
        if flipped {
            joined.reverse();
        }
        if let Some(part) = ways.get_mut(owner.0).and_then(|w| w.get_mut(owner.1)) {
            *part = DashPart {
                points: joined,
                open_start: None,
                open_end: None,
            };
            removed.insert((other.0, other.1));
        }
    }
    for (w, parts) in ways.iter_mut().enumerate() {
        let mut p = 0;
        parts.retain(|_| {
            let keep = !removed.contains(&(w, p));
            p += 1;
            keep
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: Option<DashTag> = Some(DashTag::Start);
    const E: Option<DashTag> = Some(DashTag::End);
    const N: Option<DashTag> = None;

    /// A straight way along x with nodes at the given x positions, ids 100, 101, ...
    fn way(xs: &[f64]) -> (Vec<i64>, Vec<Point2<f64>>) {
        let ids = (0..xs.len() as i64).map(|i| 100 + i).collect();
        (ids, xs.iter().map(|&x| Point2::new(x, 0.0)).collect())
    }

    fn spans(split: &DashSplit) -> Vec<(f64, f64)> {
        split
            .dashes
            .iter()
            .map(|d| (d.points[0].x, d.points[d.points.len() - 1].x))
            .collect()
    }

    #[test]
    fn untagged_way_has_no_split() {
        let (ids, pts) = way(&[0.0, 5.0]);
        assert_eq!(split_dashes(&ids, &pts, &[N, N]), None);
    }

    #[test]
    fn start_end_pairs_with_midpoints() {
        let (ids, pts) = way(&[0.0, 3.0, 6.0, 9.0, 12.0, 15.0]);
        let s = split_dashes(&ids, &pts, &[S, N, E, S, E, N]).unwrap();
        assert_eq!(spans(&s), vec![(0.0, 6.0), (9.0, 12.0)]);
        assert_eq!(s.dashes[0].points.len(), 3);
        assert!(
            s.dashes
                .iter()
                .all(|d| d.open_start.is_none() && d.open_end.is_none())
        );
        assert!(s.unmapped.is_empty());
    }

    #[test]
    fn way_starting_and_ending_inside_dashes() {
        let (ids, pts) = way(&[0.0, 2.0, 5.0, 8.0, 9.0]);
        let s = split_dashes(&ids, &pts, &[N, E, S, E, S]).unwrap();
        // first tag E, last tag S -> read backwards: dashes S(9)->E(8), S(5)->E(2); 0..2 is a gap.
        assert_eq!(spans(&s), vec![(2.0, 5.0), (8.0, 9.0)]);
        let (ids, pts) = way(&[0.0, 2.0, 5.0, 8.0, 9.0]);
        let s = split_dashes(&ids, &pts, &[N, E, S, E, N]).unwrap();
        assert_eq!(spans(&s), vec![(0.0, 2.0), (5.0, 8.0)]);
        assert_eq!(s.dashes[0].open_start, Some(100));
        let s = split_dashes(&ids, &pts, &[N, S, E, S, N]).unwrap();
        assert_eq!(spans(&s), vec![(2.0, 5.0), (8.0, 9.0)]);
        assert_eq!(s.dashes[1].open_end, Some(104));
    }

    #[test]
    fn backwards_tagging_is_read_backwards() {
        let (ids, pts) = way(&[0.0, 1.0, 4.0, 7.0, 10.0, 13.0]);
        let s = split_dashes(&ids, &pts, &[N, E, S, E, S, S]).unwrap();
        // Reversed: S(13), S(10) closes nothing open... 13 is start, 10 start (closes 13->10),
        // 7 end (10->7), 4 start, 1 end (4->1), 0 gap.
        assert_eq!(spans(&s), vec![(1.0, 4.0), (7.0, 10.0), (10.0, 13.0)]);
        assert_eq!(
            s.dashes[0].points,
            vec![Point2::new(1.0, 0.0), Point2::new(4.0, 0.0)]
        );
    }

    #[test]
    fn long_untagged_stretches_are_unmapped() {
        let (ids, pts) = way(&[0.0, 100.0, 103.0, 106.0, 109.0, 150.0]);
        let s = split_dashes(&ids, &pts, &[N, S, E, S, E, N]).unwrap();
        assert_eq!(spans(&s), vec![(100.0, 103.0), (106.0, 109.0)]);
        assert_eq!(s.unmapped.len(), 2);
        assert_eq!((s.unmapped[0][0].x, s.unmapped[0][1].x), (0.0, 100.0));
        assert_eq!((s.unmapped[1][0].x, s.unmapped[1][1].x), (109.0, 150.0));
        // A start at the very end: zero-length dash dropped, the rest an untagged stretch.
        let (ids, pts) = way(&[0.0, 11.4]);
        let s = split_dashes(&ids, &pts, &[N, S]).unwrap();
        assert!(s.dashes.is_empty());
        assert_eq!(s.unmapped.len(), 1);
    }

    #[test]
    fn stray_tags_do_not_panic() {
        let (ids, pts) = way(&[0.0, 3.0, 6.0]);
        let s = split_dashes(&ids, &pts, &[E, E, E]).unwrap();
        assert!(s.dashes.is_empty());
        let s = split_dashes(&ids, &pts[..2], &[S, S, S]).unwrap();
        assert_eq!(spans(&s), vec![(0.0, 3.0)]);
    }

    #[test]
    fn stitches_across_shared_node() {
        // Way A: dash starts at x=8, runs to its last node (id 7, x=10).
        // Way B: drawn backwards from x=12 to x=10 (same node 7), dash ends at x=11.
        let a = DashPart {
            points: vec![Point2::new(8.0, 0.0), Point2::new(10.0, 0.0)],
            open_start: None,
            open_end: Some(7),
        };
        let b_done = DashPart {
            points: vec![Point2::new(14.0, 0.0), Point2::new(13.0, 0.0)],
            open_start: None,
            open_end: None,
        };
        let b = DashPart {
            points: vec![Point2::new(11.0, 0.0), Point2::new(10.0, 0.0)],
            open_start: None,
            open_end: Some(7),
        };
        let mut ways = vec![vec![a], vec![b_done, b]];
        stitch(&mut ways);
        assert_eq!(ways[0].len(), 1);
        assert_eq!(
            ways[0][0].points,
            vec![
                Point2::new(8.0, 0.0),
                Point2::new(10.0, 0.0),
                Point2::new(11.0, 0.0)
            ]
        );
        assert_eq!((ways[0][0].open_start, ways[0][0].open_end), (None, None));
        assert_eq!(
            ways[1].len(),
            1,
            "the shorter piece moved to the longer one's way"
        );
        // Three partials at one node (a fork): nothing is joined.
        let p = |x: f64| DashPart {
            points: vec![Point2::new(x, 0.0), Point2::new(0.0, 0.0)],
            open_start: None,
            open_end: Some(1),
        };
        let mut ways = vec![vec![p(1.0)], vec![p(2.0)], vec![p(3.0)]];
        stitch(&mut ways);
        assert!(
            ways.iter()
                .all(|w| w.len() == 1 && w[0].open_end == Some(1))
        );
    }
}
