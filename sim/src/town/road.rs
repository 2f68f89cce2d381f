//! One road into OSM: its lines (lane edges, dividers, centre or median, curbs), cut into
//! sections where their paint changes, one lanelet per lane and section, and its cues: stop
//! lines, zebra and plain crossings at the mouths and mid-block, traffic lights and signs.
//!
//! Along a road (station `u`, `u0..u1` between the junction mouths): at each junction end an
//! apron (the crossing, if any, then the stop line; no lane paint), then optionally an approach
//! with solid dividers, then the normal sections (possibly a worn stretch without any paint and a
//! mid-block zebra). Consecutive sections share the nodes where they meet, so a lane's
//! lanelets follow each other in Lanelet2's routing graph.

use nalgebra::Point2;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::design::{Edge, Median, Paint, RoadDesign};
use super::layout::{End, RoadPlan};
use super::osm_out::{OsmDoc, tags};
use super::{Counts, CueMapping};

/// Dashes are kept this far from a section's ends, so no dash spans two ways.
const DASH_MARGIN_M: f64 = 0.25;
/// Dash pieces shorter than this after that cut are not painted.
const MIN_DASH_M: f64 = 0.3;

/// A lanelet as written, for the generator's own checks: ids and the nodes its bounds start
/// and end at, in its direction of travel.
#[derive(Debug, Clone)]
pub struct LaneletRec {
    pub id: i64,
    pub kind: LaneletRole,
    /// (left, right) first nodes and last nodes in the direction of travel.
    pub start: (i64, i64),
    pub end: (i64, i64),
    /// No successor is expected (the lane runs off the map) / no predecessor.
    pub dead_end: bool,
    pub dead_start: bool,
    pub length_m: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LaneletRole {
    Road,
    Junction,
    Crosswalk,
}

/// A lane's end at a junction mouth: its left and right bound nodes (as the driver sees them).
#[derive(Debug, Clone, Copy)]
pub struct LaneEnd {
    pub left: (i64, Point2<f64>),
    pub right: (i64, Point2<f64>),
}

/// The outer physical edge of a road at a mouth, for the junction's corner curbs.
#[derive(Debug, Clone, Copy)]
pub struct Corner {
    pub node: i64,
    pub p: Point2<f64>,
    /// `curbstone` (with subtype) or `road_border`.
    pub kind: (&'static str, Option<&'static str>),
}

/// A road's end at a junction.
#[derive(Debug, Clone)]
pub struct Mouth {
    pub junction: usize,
    /// Heading pointing away from the junction along the road.
    pub heading_out: f64,
    /// Lanes arriving at the junction / leaving it, innermost (next to the centre) first.
    pub incoming: Vec<LaneEnd>,
    pub outgoing: Vec<LaneEnd>,
    /// The outer physical edge on the left / right, looking away from the junction.
    pub corner_left: Option<Corner>,
    pub corner_right: Option<Corner>,
    pub lane_w: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Kind {
    Normal,
    Worn,
    Approach,
    Crossing,
    Apron,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    Centre,
    MedianEdge,
    Divider,
    Edge,
}

struct LineDef {
    t: f64,
    role: Role,
    /// Dash phase along the line (metres into the pattern at `u0`).
    phase: f64,
}

/// A mouth's crossing and stop line, drawn for one road end.
struct MouthCues {
    crossing: Option<(f64, bool)>, // (width, zebra)
    stop: bool,
    light: bool,
    median_light: bool,
    sign: bool,
    /// Distance from the mouth to the stop line (the apron's length).
    apron_m: f64,
}

impl MouthCues {
    fn sample(rng: &mut ChaCha8Rng) -> MouthCues {
        let crossing = rng
            .random_bool(0.45)
            .then(|| (rng.random_range(3.0..=5.0), rng.random_bool(0.6)));
        let stop = rng.random_bool(0.75);
        let apron_m = match crossing {
            Some((w, _)) => 0.5 + w + rng.random_range(1.0..=2.5),
            None => rng.random_range(1.0..=3.0),
        };
        MouthCues {
            crossing,
            stop,
            light: stop && rng.random_bool(0.55),
            median_light: rng.random_bool(0.4),
            sign: rng.random_bool(0.5),
            apron_m,
        }
    }
}

/// Writes one road; returns its mouths (one or two).
#[allow(clippy::too_many_arguments)]
pub fn emit_road(
    rng: &mut ChaCha8Rng,
    doc: &mut OsmDoc,
    road: &RoadPlan,
    left_hand: bool,
    cues: CueMapping,
    region: &str,
    lanelets: &mut Vec<LaneletRec>,
    counts: &mut Counts,
) -> Vec<Mouth> {
    use PoleKind::{Light, Sign, WalkLight};
    let d: &RoadDesign = &road.design;
    let path = &road.path;
    let (u0, u1) = (road.u0, road.u1);
    let dead_b = matches!(road.b, End::Dead(_));
    let period = d.dash_m + d.gap_m;

    // Lines across the road.
    let sigma = if left_hand { 1.0 } else { -1.0 };
    let half_m = d.median_w / 2.0;
    let mut lines: Vec<LineDef> = Vec::new();
    let mut fwd = Vec::new();
    let mut bwd = Vec::new();
    let push_line = |lines: &mut Vec<LineDef>, t: f64, role: Role, rng: &mut ChaCha8Rng| {
        lines.push(LineDef {
            t,
            role,
            phase: rng.random_range(0.0..period),
        });
        lines.len() - 1
    };
    for k in 0..=d.lanes_fwd {
        let role = match k {
            0 if d.median == Median::None => Role::Centre,
            0 => Role::MedianEdge,
            k if k == d.lanes_fwd => Role::Edge,
            _ => Role::Divider,
        };
        fwd.push(push_line(
            &mut lines,
            sigma * (half_m + k as f64 * d.lane_w),
            role,
            rng,
        ));
    }
    for k in 0..=d.lanes_bwd {
        if k == 0 && d.median == Median::None {
            bwd.push(fwd[0]);
            continue;
        }
        let role = match k {
            0 => Role::MedianEdge,
            k if k == d.lanes_bwd => Role::Edge,
            _ => Role::Divider,
        };
        bwd.push(push_line(
            &mut lines,
            -sigma * (half_m + k as f64 * d.lane_w),
            role,
            rng,
        ));
    }
    let t_fwd_edge = lines[fwd[d.lanes_fwd]].t;
    let t_bwd_edge = lines[bwd[d.lanes_bwd]].t;
    let shoulder = d.edge.shoulder_m();
    let t_fwd_phys = t_fwd_edge + t_fwd_edge.signum() * shoulder;
    let t_bwd_phys = t_bwd_edge + t_bwd_edge.signum() * shoulder;

    // Sections along the road.
    let cues_a = MouthCues::sample(rng);
    let cues_b = (!dead_b).then(|| MouthCues::sample(rng));
    let mut spans: Vec<(f64, f64, Kind)> = vec![(u0, u0 + cues_a.apron_m, Kind::Apron)];
    if let Some(c) = &cues_b {
        spans.push((u1 - c.apron_m, u1, Kind::Apron));
    }
    if let Some(p) = d.approach_m {
        spans.push((u0 + cues_a.apron_m, u0 + cues_a.apron_m + p, Kind::Approach));
        if let Some(c) = &cues_b {
            spans.push((u1 - c.apron_m - p, u1 - c.apron_m, Kind::Approach));
        }
    }
    let len = u1 - u0;
    let mut midblock: Option<(f64, f64)> = None;
    if let Some(f) = d.midblock_zebra {
        let w = rng.random_range(3.0..=5.0);
        let a = u0 + f * len;
        let clear = spans
            .iter()
            .all(|&(s0, s1, _)| a + w + 5.0 < s0 || a - 5.0 > s1);
        if clear && a + w < u1 {
            spans.push((a, a + w, Kind::Crossing));
            midblock = Some((a, a + w));
        }
    }
    if let Some((f, w)) = d.worn {
        spans.push((u0 + f * len, (u0 + f * len + w).min(u1), Kind::Worn));
    }
    let sections = sections(u0, u1, &spans);

    // Nodes where sections meet, per line.
    let mut bnodes: Vec<Vec<i64>> = Vec::with_capacity(lines.len());
    for line in &lines {
        let mut v = Vec::with_capacity(sections.len() + 1);
        v.push(doc.node(path.point(sections[0].0, line.t)));
        for s in &sections {
            v.push(doc.node(path.point(s.1, line.t)));
        }
        bnodes.push(v);
    }

    // Ways per line and section.
    let mut ways: Vec<Vec<i64>> = vec![Vec::with_capacity(sections.len()); lines.len()];
    for (li, line) in lines.iter().enumerate() {
        for (si, &(a, b, kind)) in sections.iter().enumerate() {
            let paint = paint_of(d, line.role, kind);
            let (first, last) = (bnodes[li][si], bnodes[li][si + 1]);
            let id = emit_line(
                doc, path, d, line, paint, a, b, u0, first, last, left_hand, counts,
            );
            ways[li].push(id);
        }
    }

    // Lanelets.
    let region_tags = |subtype: &str| {
        tags(&[
            ("type", "lanelet"),
            ("subtype", subtype),
            ("location", "urban"),
            ("one_way", "yes"),
            ("region", region),
        ])
    };
    let n_sec = sections.len();
    for (lanes, idx, forward) in [(d.lanes_fwd, &fwd, true), (d.lanes_bwd, &bwd, false)] {
        for i in 0..lanes {
            let (la, lb) = (idx[i], idx[i + 1]);
            // Left bound: the line on the driver's left.
            let (left, right) = if (lines[la].t > lines[lb].t) == forward {
                (la, lb)
            } else {
                (lb, la)
            };
            let t_mid = 0.5 * (lines[la].t + lines[lb].t);
            for (si, &(a, b, _)) in sections.iter().enumerate() {
                let id = doc.relation(
                    vec![("left", ways[left][si]), ("right", ways[right][si])],
                    region_tags("road"),
                );
                let (s_node, e_node) = if forward { (si, si + 1) } else { (si + 1, si) };
                let length_m = path.line_length(t_mid, a, b);
                counts.lane_m += length_m;
                counts.road_lanelets += 1;
                lanelets.push(LaneletRec {
                    id,
                    kind: LaneletRole::Road,
                    start: (bnodes[left][s_node], bnodes[right][s_node]),
                    end: (bnodes[left][e_node], bnodes[right][e_node]),
                    dead_end: forward && dead_b && si + 1 == n_sec,
                    dead_start: !forward && dead_b && si + 1 == n_sec,
                    length_m,
                });
            }
        }
    }

    // Curbs or road borders outside a shoulder: one way per side over the whole road, or
    // (Autoware's maps) one per section, cut where the lanelets beside it are.
    let mut phys_ends: [Option<(i64, i64, (&'static str, Option<&'static str>))>; 2] = [None, None];
    let phys_kind = match d.edge {
        Edge::Curb { high } | Edge::LineThenCurb { high, .. } => {
            ("curbstone", Some(if high { "high" } else { "low" }))
        }
        Edge::Border | Edge::LineThenBorder { .. } => ("road_border", None),
    };
    match d.edge {
        Edge::LineThenCurb { .. } | Edge::LineThenBorder { .. } => {
            let cuts: Vec<f64> = match cues {
                CueMapping::Towns => Vec::new(),
                CueMapping::Autoware => {
                    sections[..sections.len() - 1].iter().map(|s| s.1).collect()
                }
            };
            for (side, t) in [t_fwd_phys, t_bwd_phys].into_iter().enumerate() {
                let stations = with_cuts(path.shape_stations(t, u0, u1), &cuts);
                let nodes: Vec<i64> = stations
                    .iter()
                    .map(|&u| doc.node(path.point(u, t)))
                    .collect();
                let (first, last) = (nodes[0], nodes[nodes.len() - 1]);
                let mut tg = vec![("type", phys_kind.0.to_string())];
                if let Some(s) = phys_kind.1 {
                    tg.push(("subtype", s.to_string()));
                }
                // A way per stretch between cuts; consecutive ways share the node at the cut.
                let mut from = 0;
                for k in 1..stations.len() {
                    let at_cut = cuts.iter().any(|&c| (stations[k] - c).abs() < CUT_MATCH_M);
                    if at_cut || k + 1 == stations.len() {
                        doc.way(nodes[from..=k].to_vec(), tg.clone());
                        counts.boundaries += 1;
                        from = k;
                    }
                }
                phys_ends[side] = Some((first, last, phys_kind));
            }
        }
        Edge::Curb { .. } | Edge::Border => {
            for (side, li) in [fwd[d.lanes_fwd], bwd[d.lanes_bwd]].into_iter().enumerate() {
                phys_ends[side] = Some((bnodes[li][0], bnodes[li][n_sec], phys_kind));
            }
        }
    }

    // Cues at the mouths.
    let across = |doc: &mut OsmDoc, u: f64, t0: f64, t1: f64, tg| {
        let a = doc.node(path.point(u, t0));
        let b = doc.node(path.point(u, t1));
        doc.way(vec![a, b], tg)
    };
    let (t_lo, t_hi) = (t_fwd_phys.min(t_bwd_phys), t_fwd_phys.max(t_bwd_phys));
    let mut crossing = |doc: &mut OsmDoc, counts: &mut Counts, ua: f64, ub: f64, zebra: bool| {
        let kind = if zebra {
            "zebra_marking"
        } else {
            "pedestrian_marking"
        };
        // Walking towards +t the way at the smaller station is on the left.
        let l = across(doc, ua, t_lo, t_hi, tags(&[("type", kind)]));
        let r = across(doc, ub, t_lo, t_hi, tags(&[("type", kind)]));
        let id = doc.relation(
            vec![("left", l), ("right", r)],
            tags(&[
                ("type", "lanelet"),
                ("subtype", "crosswalk"),
                ("one_way", "no"),
                ("participant:pedestrian", "yes"),
                ("region", region),
            ]),
        );
        lanelets.push(LaneletRec {
            id,
            kind: LaneletRole::Crosswalk,
            start: (0, 0),
            end: (0, 0),
            dead_end: true,
            dead_start: true,
            length_m: t_hi - t_lo,
        });
        if zebra {
            counts.zebra_crossings += 1;
        } else {
            counts.plain_crossings += 1;
        }
    };
    if let Some((a, b)) = midblock {
        crossing(doc, counts, a, b, true);
    }
    let mut mouth_cues = vec![(true, &cues_a)];
    if let Some(c) = &cues_b {
        mouth_cues.push((false, c));
    }
    for (at_a, c) in mouth_cues {
        // Incoming lanes at A are the backward ones; at B the forward ones.
        let (in_lines, t_in_edge, t_in_phys, t_out_phys) = if at_a {
            (&bwd, t_bwd_edge, t_bwd_phys, t_fwd_phys)
        } else {
            (&fwd, t_fwd_edge, t_fwd_phys, t_bwd_phys)
        };
        let t_in_inner = lines[in_lines[0]].t;
        let toward = |from_mouth: f64| {
            if at_a {
                u0 + from_mouth
            } else {
                u1 - from_mouth
            }
        };
        if let Some((w, zebra)) = c.crossing {
            let (p, q) = (toward(0.5), toward(0.5 + w));
            crossing(doc, counts, p.min(q), p.max(q), zebra);
        }
        let u_stop = toward(c.apron_m);
        if c.stop {
            let stop_line = tags(&[("type", "stop_line")]);
            match cues {
                CueMapping::Towns => {
                    across(doc, u_stop, t_in_inner, t_in_edge, stop_line);
                    counts.stop_lines += 1;
                }
                // One per incoming lane, between that lane's bounds: the paint is one bar
                // across the lanes, the map's elements end at every lane line.
                CueMapping::Autoware => {
                    for pair in in_lines.windows(2) {
                        across(
                            doc,
                            u_stop,
                            lines[pair[0]].t,
                            lines[pair[1]].t,
                            stop_line.clone(),
                        );
                        counts.stop_lines += 1;
                    }
                }
            }
        }
        let out = t_in_edge.signum();
        let u_pole = toward(c.apron_m - 0.5);
        if c.light {
            pole(doc, path, u_pole, t_in_phys + out * 1.0, out, Light, rng);
            counts.traffic_lights += 1;
            if c.median_light && d.median_w >= 1.5 {
                pole(
                    doc,
                    path,
                    u_pole,
                    out * 0.0 + t_in_inner - out * 0.75,
                    out,
                    Light,
                    rng,
                );
                counts.traffic_lights += 1;
            }
            if cues == CueMapping::Autoware {
                // The light that faces the traffic coming across the junction, on the
                // mouth's outgoing side.
                let away = t_out_phys.signum();
                pole(doc, path, u_pole, t_out_phys + away * 1.0, away, Light, rng);
                counts.traffic_lights += 1;
                // A signalled crossing's pedestrian lights, on the walk at both its ends.
                if let Some((w, _)) = c.crossing {
                    let u_walk = toward(0.5 + 0.5 * w);
                    for (t, side) in [(t_lo, -1.0), (t_hi, 1.0)] {
                        pole(doc, path, u_walk, t + side * 1.0, side, WalkLight, rng);
                        counts.traffic_lights += 1;
                    }
                }
            }
        } else if c.stop && c.sign {
            pole(doc, path, u_pole, t_in_phys + out * 1.0, out, Sign, rng);
            counts.traffic_signs += 1;
        }
    }
    for &(f, fwd_side) in &d.signs {
        let t = if fwd_side { t_fwd_phys } else { t_bwd_phys };
        let u = u0 + f * len;
        // Not on a crossing.
        if midblock.is_some_and(|(a, b)| u > a - 2.0 && u < b + 2.0) {
            continue;
        }
        pole(doc, path, u, t + t.signum() * 1.0, t.signum(), Sign, rng);
        counts.traffic_signs += 1;
    }

    // Mouths.
    let lane_end = |idx: &Vec<usize>, i: usize, forward: bool, b: usize| {
        let (la, lb) = (idx[i], idx[i + 1]);
        let (left, right) = if (lines[la].t > lines[lb].t) == forward {
            (la, lb)
        } else {
            (lb, la)
        };
        let u = if b == 0 { u0 } else { u1 };
        LaneEnd {
            left: (bnodes[left][b], path.point(u, lines[left].t)),
            right: (bnodes[right][b], path.point(u, lines[right].t)),
        }
    };
    let corner = |side: usize, at_a: bool| {
        phys_ends[side].map(|(first, last, kind)| {
            let t = if side == 0 { t_fwd_phys } else { t_bwd_phys };
            let (node, u) = if at_a { (first, u0) } else { (last, u1) };
            Corner {
                node,
                p: path.point(u, t),
                kind,
            }
        })
    };
    let mut mouths = Vec::new();
    {
        // At A, looking away from the junction = forward: left is +t.
        let (h_a, _) = (path.pose(u0).1, ());
        let (left_side, right_side) = if t_fwd_phys > t_bwd_phys {
            (0, 1)
        } else {
            (1, 0)
        };
        mouths.push(Mouth {
            junction: road.a,
            heading_out: h_a,
            incoming: (0..d.lanes_bwd)
                .map(|i| lane_end(&bwd, i, false, 0))
                .collect(),
            outgoing: (0..d.lanes_fwd)
                .map(|i| lane_end(&fwd, i, true, 0))
                .collect(),
            corner_left: corner(left_side, true),
            corner_right: corner(right_side, true),
            lane_w: d.lane_w,
        });
    }
    if let End::Junction(jb) = road.b {
        let h_b = path.pose(u1).1 + std::f64::consts::PI;
        // Looking back along the road, +t is on the right.
        let (left_side, right_side) = if t_fwd_phys > t_bwd_phys {
            (1, 0)
        } else {
            (0, 1)
        };
        mouths.push(Mouth {
            junction: jb,
            heading_out: h_b,
            incoming: (0..d.lanes_fwd)
                .map(|i| lane_end(&fwd, i, true, n_sec))
                .collect(),
            outgoing: (0..d.lanes_bwd)
                .map(|i| lane_end(&bwd, i, false, n_sec))
                .collect(),
            corner_left: corner(left_side, false),
            corner_right: corner(right_side, false),
            lane_w: d.lane_w,
        });
    }
    counts.roads += 1;
    if d.plain {
        counts.plain_roads += 1;
    }
    if d.worn.is_some() {
        counts.worn_stretches += 1;
    }
    if let Some(r) = path.min_radius() {
        counts.radii_m.push(r);
    }
    mouths
}

/// Stations closer than this to a cut are the cut (a shape station there is not doubled).
const CUT_MATCH_M: f64 = 0.05;

/// A line's shape stations with the cuts added where they fall strictly inside, in order.
fn with_cuts(mut stations: Vec<f64>, cuts: &[f64]) -> Vec<f64> {
    let (a, b) = (stations[0], stations[stations.len() - 1]);
    for &c in cuts {
        if c > a + CUT_MATCH_M
            && c < b - CUT_MATCH_M
            && stations.iter().all(|&u| (u - c).abs() >= CUT_MATCH_M)
        {
            stations.push(c);
        }
    }
    stations.sort_by(f64::total_cmp);
    stations
}

/// The sections of `u0..u1`: every span's kind where it lies (higher kinds win), merged, with
/// pieces shorter than 3 m given to the section before them (aprons and crossings are kept
/// exactly).
fn sections(u0: f64, u1: f64, spans: &[(f64, f64, Kind)]) -> Vec<(f64, f64, Kind)> {
    let mut cuts = vec![u0, u1];
    for &(a, b, _) in spans {
        for x in [a, b] {
            if x > u0 && x < u1 {
                cuts.push(x);
            }
        }
    }
    cuts.sort_by(f64::total_cmp);
    cuts.dedup_by(|x, y| (*x - *y).abs() < 1e-6);
    let mut out: Vec<(f64, f64, Kind)> = Vec::new();
    for w in cuts.windows(2) {
        let mid = 0.5 * (w[0] + w[1]);
        let kind = spans
            .iter()
            .filter(|&&(a, b, _)| mid > a && mid < b)
            .map(|s| s.2)
            .max()
            .unwrap_or(Kind::Normal);
        match out.last_mut() {
            Some(last) if last.2 == kind => last.1 = w[1],
            _ => out.push((w[0], w[1], kind)),
        }
    }
    // Absorb slivers of soft kinds into a neighbour.
    let soft = |k: Kind| matches!(k, Kind::Normal | Kind::Worn | Kind::Approach);
    let mut merged: Vec<(f64, f64, Kind)> = Vec::new();
    for s in out {
        if s.1 - s.0 < 3.0 && soft(s.2) {
            if let Some(last) = merged.last_mut()
                && soft(last.2)
            {
                last.1 = s.1;
                continue;
            }
        }
        if let Some(last) = merged.last_mut()
            && last.1 - last.0 < 3.0
            && soft(last.2)
            && soft(s.2)
        {
            last.1 = s.1;
            last.2 = s.2;
            continue;
        }
        merged.push(s);
    }
    merged
}

/// What a line looks like in a section of the given kind.
fn paint_of(d: &RoadDesign, role: Role, kind: Kind) -> Stroke {
    let quiet = matches!(kind, Kind::Worn | Kind::Apron | Kind::Crossing);
    match role {
        Role::Edge => match d.edge {
            Edge::Curb { high } => Stroke::Curb(high),
            Edge::Border => Stroke::Border,
            _ if quiet => Stroke::Paint(Paint::None),
            _ => Stroke::Paint(Paint::Solid),
        },
        Role::MedianEdge => match d.median {
            Median::Raised => Stroke::Curb(true),
            _ if quiet => Stroke::Paint(Paint::None),
            _ => Stroke::Paint(Paint::Solid),
        },
        Role::Centre => Stroke::Paint(match kind {
            _ if quiet => Paint::None,
            Kind::Approach if d.centre == Paint::Dashed => Paint::Solid,
            _ => d.centre,
        }),
        Role::Divider => Stroke::Paint(match kind {
            _ if quiet => Paint::None,
            Kind::Approach if d.divider != Paint::None => Paint::Solid,
            _ => d.divider,
        }),
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Stroke {
    Paint(Paint),
    Curb(bool),
    Border,
}

/// Writes one line of one section; returns the way id.
#[allow(clippy::too_many_arguments)]
fn emit_line(
    doc: &mut OsmDoc,
    path: &super::path::Path,
    d: &RoadDesign,
    line: &LineDef,
    stroke: Stroke,
    a: f64,
    b: f64,
    u0: f64,
    first: i64,
    last: i64,
    left_hand: bool,
    counts: &mut Counts,
) -> i64 {
    let t = line.t;
    let shape = path.shape_stations(t, a, b);
    let mut stations: Vec<(f64, Option<&'static str>)> = shape.iter().map(|&u| (u, None)).collect();
    let mut stroke = stroke;
    if stroke == Stroke::Paint(Paint::Dashed) {
        let period = d.dash_m + d.gap_m;
        let la = path.line_length(t, u0, a);
        let lb = path.line_length(t, u0, b);
        let mut dashes = Vec::new();
        let k0 = ((la - line.phase) / period).floor() as i64 - 1;
        let mut k = k0;
        loop {
            let s = line.phase + k as f64 * period;
            if s > lb {
                break;
            }
            let (ds, de) = (
                s.max(la + DASH_MARGIN_M),
                (s + d.dash_m).min(lb - DASH_MARGIN_M),
            );
            if de - ds >= MIN_DASH_M {
                dashes.push((ds, de));
            }
            k += 1;
        }
        if dashes.is_empty() {
            stroke = Stroke::Paint(Paint::None);
        } else {
            for &(ds, de) in &dashes {
                stations.push((path.station_after(t, u0, ds), Some("start")));
                stations.push((path.station_after(t, u0, de), Some("end")));
            }
            counts.dashes += dashes.len();
            counts.mapped_dashed_ways += 1;
            stations.sort_by(|x, y| x.0.total_cmp(&y.0));
            // Shape stations right on a dash end add nothing.
            let tagged: Vec<f64> = stations
                .iter()
                .filter(|s| s.1.is_some())
                .map(|s| s.0)
                .collect();
            stations.retain(|s| {
                s.1.is_some()
                    || (s.0 - a).abs() < 1e-9
                    || (s.0 - b).abs() < 1e-9
                    || tagged.iter().all(|&x| (x - s.0).abs() > 0.05)
            });
        }
    }
    let mut nodes = Vec::with_capacity(stations.len());
    for (i, &(u, tag)) in stations.iter().enumerate() {
        if i == 0 {
            nodes.push(first);
        } else if i + 1 == stations.len() {
            nodes.push(last);
        } else {
            let p = path.point(u, t);
            nodes.push(match tag {
                Some(v) => doc.node_tagged(p, 0.0, tags(&[("type", v)])),
                None => doc.node(p),
            });
        }
    }
    let tg = match stroke {
        Stroke::Curb(high) => {
            counts.boundaries += 1;
            tags(&[
                ("type", "curbstone"),
                ("subtype", if high { "high" } else { "low" }),
            ])
        }
        Stroke::Border => {
            counts.boundaries += 1;
            tags(&[("type", "road_border")])
        }
        Stroke::Paint(Paint::None) => {
            counts.virtual_lines += 1;
            tags(&[("type", "virtual")])
        }
        Stroke::Paint(p) => {
            let subtype = match p {
                Paint::Dashed => "dashed",
                Paint::Double => "solid_solid",
                _ => "solid",
            };
            let mut tg = tags(&[("type", "line_thin"), ("subtype", subtype)]);
            match p {
                Paint::Double => {
                    tg.push(("width", "0.3".into()));
                    counts.double_lines += 1;
                }
                Paint::Solid => counts.solid_lines += 1,
                _ => {}
            }
            let yellow = line.role == Role::Centre && d.centre_yellow;
            tg.push(("color", if yellow { "yellow" } else { "white" }.into()));
            if yellow {
                counts.yellow_lines += 1;
            }
            let _ = left_hand;
            tg
        }
    };
    doc.way(nodes, tg)
}

/// What stands on a roadside pole.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum PoleKind {
    /// A vehicle light (red, yellow, green).
    Light,
    /// A pedestrian light (red, green) at a crossing, mounted lower.
    WalkLight,
    Sign,
}

/// A traffic light or sign at the roadside: a short way across the road at station `u`, offset
/// `t`, whose nodes carry the mounting height as `ele` (the road is at `ele` 0).
fn pole(
    doc: &mut OsmDoc,
    path: &super::path::Path,
    u: f64,
    t: f64,
    out: f64,
    kind: PoleKind,
    rng: &mut ChaCha8Rng,
) {
    let mount = match kind {
        PoleKind::Light => rng.random_range(2.5..=5.5),
        PoleKind::WalkLight => rng.random_range(2.0..=2.8),
        PoleKind::Sign => rng.random_range(1.8..=3.0),
    };
    let a = doc.node_tagged(path.point(u, t), mount, Vec::new());
    let b = doc.node_tagged(path.point(u, t + out * 0.4), mount, Vec::new());
    let tg = match kind {
        PoleKind::Light => tags(&[("type", "traffic_light"), ("subtype", "red_yellow_green")]),
        PoleKind::WalkLight => tags(&[("type", "traffic_light"), ("subtype", "red_green")]),
        PoleKind::Sign => tags(&[("type", "traffic_sign"), ("subtype", "de205")]),
    };
    doc.way(vec![a, b], tg);
}
