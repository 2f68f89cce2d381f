use super::*;
use crate::element::Shape;

fn p(x: f64, y: f64) -> Point2<f64> {
    Point2::new(x, y)
}

fn divider(id: i64, points: Vec<Point2<f64>>, dash: DashPhase) -> MapElement {
    MapElement {
        id,
        class: ElementClass::Divider,
        shape: Shape::Polyline,
        parts: vec![points],
        ends_are_real: dash == DashPhase::Mapped,
        dash,
        boundary: None,
        width_m: 0.12,
        height_m: 0.0,
    }
}

fn map(elements: Vec<MapElement>) -> HdMap {
    HdMap::in_local_frame("dash_fill", elements, Vec::new())
}

fn length(points: &[Point2<f64>]) -> f64 {
    points.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
}

/// Distance from `q` to the polyline.
fn off_line(line: &[Point2<f64>], q: &Point2<f64>) -> f64 {
    line.windows(2)
        .map(|w| {
            let ab = w[1] - w[0];
            let t = ((q - w[0]).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
            (w[0] + ab * t - q).norm()
        })
        .fold(f64::INFINITY, f64::min)
}

/// Arc length along `line` of a point on it.
fn arc_of(line: &[Point2<f64>], q: &Point2<f64>) -> f64 {
    let mut acc = 0.0;
    let mut best = (f64::INFINITY, 0.0);
    for w in line.windows(2) {
        let ab = w[1] - w[0];
        let t = ((q - w[0]).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
        let d = (w[0] + ab * t - q).norm();
        if d < best.0 {
            best = (d, acc + t * ab.norm());
        }
        acc += ab.norm();
    }
    best.1
}

#[test]
fn spans_follow_the_pattern_and_its_phase() {
    let pat = DashPattern::UNMAPPED;
    let ends = |phase: f64| -> Vec<(f64, f64, bool, bool)> {
        pat.painted_spans(phase, 20.0)
            .iter()
            .map(|s| (s.s0, s.s1, s.cut_at_start, s.cut_at_end))
            .collect()
    };
    assert_eq!(
        ends(0.0),
        vec![
            (0.0, 3.0, false, false),
            (9.0, 12.0, false, false),
            (18.0, 20.0, false, true)
        ]
    );
    // Phase 4: the first dash would be [-4, -1), wholly before the line.
    assert_eq!(
        ends(4.0),
        vec![(5.0, 8.0, false, false), (14.0, 17.0, false, false)]
    );
    assert_eq!(
        ends(1.0),
        vec![
            (0.0, 2.0, true, false),
            (8.0, 11.0, false, false),
            (17.0, 20.0, false, false)
        ]
    );
    assert!(pat.painted_spans(0.0, 0.0).is_empty());
    assert!(pat.painted_spans(f64::NAN, 5.0).is_empty());
}

#[test]
fn patterns_are_checked() {
    assert!(DashPattern::new(3.0, 9.0).is_some());
    assert!(DashPattern::new(9.0, 9.0).is_none());
    assert!(DashPattern::new(0.0, 9.0).is_none());
    assert!(DashPattern::new(f64::NAN, 9.0).is_none());
    assert!(DashPattern::new(1e-4, 2e-4).is_none(), "period under 1 mm");
}

#[test]
fn phase_is_deterministic_per_id_and_is_the_renderers_old_rule() {
    let pat = DashPattern::UNMAPPED;
    for id in [0i64, 1, 42, 43618, -7, i64::MAX] {
        let ph = pat.phase_m(id);
        assert_eq!(ph, pat.phase_m(id));
        assert!((0.0..9.0).contains(&ph), "{id}: {ph}");
        // What `sim/src/scene/build.rs` computed before the rule moved here.
        let old = (hash64(id as u64) % 9000) as f32 / 1000.0;
        assert!((ph - old as f64).abs() < 1e-6, "{id}: {ph} vs {old}");
    }
    let distinct: std::collections::BTreeSet<u64> = (0..100)
        .map(|id| (pat.phase_m(id) * 1000.0) as u64)
        .collect();
    assert!(distinct.len() > 90, "phases spread over ids");
}

#[test]
fn dashes_lie_on_the_line_with_the_patterns_lengths_and_gaps() {
    // An L-shaped line, 40 m then 30 m: some dash runs over the corner.
    let line = vec![p(0.0, 0.0), p(40.0, 0.0), p(40.0, 30.0)];
    let pat = DashPattern::UNMAPPED;
    let mut any_corner = false;
    for id in 1..40 {
        let m = with_unmapped_dashes_mapped(
            &map(vec![divider(id, line.clone(), DashPhase::Unmapped)]),
            &pat,
        );
        let e = &m.elements[0];
        assert_eq!(
            (e.dash, e.ends_are_real, e.id),
            (DashPhase::Mapped, true, id)
        );
        let phase = pat.phase_m(id);
        let mut previous_end: Option<f64> = None;
        let mut painted = 0.0;
        for part in &e.parts {
            for q in part {
                assert!(off_line(&line, q) < 1e-9, "{id}: {q:?} off the line");
            }
            // Between its points a dash stays within the half-width of the line (a vertex
            // next to its end is cut off, `clear_ends`).
            for w in part.windows(2) {
                let mid = Point2::from((w[0].coords + w[1].coords) * 0.5);
                assert!(off_line(&line, &mid) < 0.06, "{id}: chord {w:?}");
            }
            any_corner |= part.contains(&p(40.0, 0.0));
            let (s0, s1) = (
                arc_of(&line, &part[0]),
                arc_of(&line, &part[part.len() - 1]),
            );
            let dash = s1 - s0;
            assert!(
                dash > 0.0 && (dash - length(part)).abs() < 0.06,
                "{id}: dash follows the line"
            );
            painted += dash;
            // Inside the line, a dash is 3 m; cut ones are shorter and touch a line end.
            let cut = s0 < 1e-9 || s1 > 70.0 - 1e-9;
            if !cut {
                assert!((dash - 3.0).abs() < 1e-9, "{id}: {dash}");
                // It starts where the pattern says.
                let m = (s0 + phase).rem_euclid(9.0);
                assert!(m < 1e-6 || m > 9.0 - 1e-6, "{id}: start {s0} phase {phase}");
            } else {
                assert!(dash <= 3.0 + 1e-9);
            }
            if let Some(prev) = previous_end {
                assert!((s0 - prev - 6.0).abs() < 1e-9, "{id}: gap {}", s0 - prev);
            }
            previous_end = Some(s1);
        }
        // 7 whole periods and a 7 m rest, of which 1 to 3 m are painted.
        assert!(
            (22.0 - 1e-9..=24.0 + 1e-9).contains(&painted),
            "{id}: {painted} m of 70"
        );
    }
    assert!(any_corner, "some dash keeps the corner vertex");
}

#[test]
fn other_elements_are_unchanged_and_conversion_is_idempotent() {
    let mut boundary = divider(3, vec![p(0.0, 5.0), p(50.0, 5.0)], DashPhase::Solid);
    boundary.class = ElementClass::Boundary;
    let elements = vec![
        divider(1, vec![p(0.0, 0.0), p(50.0, 0.0)], DashPhase::Solid),
        divider(2, vec![p(0.0, 2.0), p(3.0, 2.0)], DashPhase::Mapped),
        boundary,
        divider(4, vec![p(0.0, -2.0), p(50.0, -2.0)], DashPhase::Unmapped),
    ];
    let m = map(elements.clone());
    let out = with_unmapped_dashes_mapped(&m, &DashPattern::UNMAPPED);
    assert_eq!(out.elements[..3], elements[..3]);
    assert_eq!(out.elements.len(), 4);
    assert_eq!(out.elements[3].dash, DashPhase::Mapped);
    assert!(out.elements[3].parts.len() >= 5);
    assert_eq!(
        (out.name.as_str(), &out.origin),
        (m.name.as_str(), &m.origin)
    );
    assert_eq!(
        with_unmapped_dashes_mapped(&out, &DashPattern::UNMAPPED),
        out
    );
    // Unmapped lines of other classes do not exist; a hand-built one is left alone.
    let mut odd = divider(5, vec![p(0.0, 0.0), p(50.0, 0.0)], DashPhase::Unmapped);
    odd.class = ElementClass::Crossing;
    let odd_map = map(vec![odd]);
    assert_eq!(
        with_unmapped_dashes_mapped(&odd_map, &DashPattern::UNMAPPED),
        odd_map
    );
}

#[test]
fn a_line_inside_a_gap_is_dropped() {
    let pat = DashPattern::UNMAPPED;
    // Find an id whose dash pattern leaves [0, 1] m unpainted.
    let id = (1..1000)
        .find(|&id| pat.painted_spans(pat.phase_m(id), 1.0).is_empty())
        .unwrap();
    let m = map(vec![divider(
        id,
        vec![p(0.0, 0.0), p(1.0, 0.0)],
        DashPhase::Unmapped,
    )]);
    assert!(with_unmapped_dashes_mapped(&m, &pat).elements.is_empty());
}

#[test]
fn dashes_cut_at_a_shared_node_are_joined() {
    let pat = DashPattern::UNMAPPED;
    // Way A runs (0,0) -> (20,0); way B is drawn backwards, (35,0) -> (20,0). Pick ids whose
    // patterns both run a dash through the shared node (20, 0).
    let cut_end = |id: i64, len: f64| {
        pat.painted_spans(pat.phase_m(id), len)
            .last()
            .is_some_and(|s| s.cut_at_end && s.s1 - s.s0 > 0.1)
    };
    let a = (1..1000).find(|&id| cut_end(id, 20.0)).unwrap();
    let b = (a + 1..2000).find(|&id| cut_end(id, 15.0)).unwrap();
    let way_a = vec![p(0.0, 0.0), p(20.0, 0.0)];
    let way_b = vec![p(35.0, 0.0), p(20.0, 0.0)];
    let alone = |id: i64, line: &Vec<Point2<f64>>| {
        with_unmapped_dashes_mapped(
            &map(vec![divider(id, line.clone(), DashPhase::Unmapped)]),
            &pat,
        )
        .elements[0]
            .parts
            .clone()
    };
    let (parts_a, parts_b) = (alone(a, &way_a), alone(b, &way_b));
    // Alone, each keeps its cut dash, ending at the node.
    assert_eq!(parts_a.last().unwrap().last(), Some(&p(20.0, 0.0)));
    assert_eq!(parts_b.last().unwrap().last(), Some(&p(20.0, 0.0)));
    let piece_a = length(parts_a.last().unwrap());
    let piece_b = length(parts_b.last().unwrap());

    let both = with_unmapped_dashes_mapped(
        &map(vec![
            divider(a, way_a, DashPhase::Unmapped),
            divider(b, way_b, DashPhase::Unmapped),
        ]),
        &pat,
    );
    let total: usize = both.elements.iter().map(|e| e.parts.len()).sum();
    assert_eq!(
        total,
        parts_a.len() + parts_b.len() - 1,
        "two pieces, one dash"
    );
    let owner = if piece_a >= piece_b { 0 } else { 1 };
    let joined = both.elements[owner]
        .parts
        .iter()
        .find(|q| q.contains(&p(20.0, 0.0)))
        .expect("the joined dash runs through the node");
    assert!((length(joined) - (piece_a + piece_b)).abs() < 1e-9);
    assert!(joined.first() != Some(&p(20.0, 0.0)) && joined.last() != Some(&p(20.0, 0.0)));
    let other = &both.elements[1 - owner];
    assert!(
        other.parts.iter().all(|q| !q.contains(&p(20.0, 0.0))),
        "the shorter piece moved to the owner"
    );
}

/// The bundled maps: no unmapped divider is left, the painted length is the pattern's, and
/// the loader-mapped dividers are untouched. `--nocapture` prints the counts.
#[test]
fn bundled_maps_have_no_unmapped_dashes_left() {
    use crate::{LoadOptions, load_map};
    let pat = DashPattern::UNMAPPED;
    for rel in [
        "karlsruhe_fzi/mapping_example.osm",
        "tokyo_tier4/lanelet2_map.osm",
    ] {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("maps")
            .join(rel);
        let raw = load_map(&path, &LoadOptions::default()).unwrap();
        let world = with_unmapped_dashes_mapped(&raw, &pat);
        let is_unmapped = |e: &&MapElement| e.dash == DashPhase::Unmapped;
        assert_eq!(world.elements.iter().filter(is_unmapped).count(), 0);
        // Painted length: what the pattern paints along each raw unmapped line.
        let mut expected = 0.0;
        let mut lines = 0;
        for e in raw.elements.iter().filter(is_unmapped) {
            lines += 1;
            for part in &e.parts {
                let spans = pat.painted_spans(pat.phase_m(e.id), length(&clean_polyline(part)));
                expected += spans.iter().map(|s| s.s1 - s.s0).sum::<f64>();
            }
        }
        let ids: std::collections::BTreeSet<i64> = raw
            .elements
            .iter()
            .filter(is_unmapped)
            .map(|e| e.id)
            .collect();
        let converted: Vec<&MapElement> = world
            .elements
            .iter()
            .filter(|e| ids.contains(&e.id) && e.dash == DashPhase::Mapped)
            .collect();
        // Loader-mapped elements that share an id with an unmapped stretch are among these;
        // count only parts that are not the loader's.
        let loader_parts: usize = raw
            .elements
            .iter()
            .filter(|e| ids.contains(&e.id) && e.dash == DashPhase::Mapped)
            .map(|e| e.parts.len())
            .sum();
        let loader_len: f64 = raw
            .elements
            .iter()
            .filter(|e| ids.contains(&e.id) && e.dash == DashPhase::Mapped)
            .map(|e| e.length_m())
            .sum();
        let got: f64 = converted.iter().map(|e| e.length_m()).sum::<f64>() - loader_len;
        let dashes: usize = converted.iter().map(|e| e.parts.len()).sum::<usize>() - loader_parts;
        // Chords over vertices cut next to dash ends shorten the paint by well under 1 cm.
        assert!(
            (got - expected).abs() < 0.01,
            "{rel}: {got} m painted, pattern says {expected} m"
        );
        assert!(converted.iter().all(|e| e.ends_are_real));
        let untouched = |m: &HdMap| -> Vec<MapElement> {
            m.elements
                .iter()
                .filter(|e| !ids.contains(&e.id))
                .cloned()
                .collect()
        };
        assert_eq!(untouched(&world), untouched(&raw));
        println!(
            "{rel}: {lines} unmapped lines -> {} mapped elements (ids), {dashes} dashes, {got:.3} m painted (pattern {expected:.3} m); {} elements before, {} after",
            converted.len()
                - raw
                    .elements
                    .iter()
                    .filter(|e| ids.contains(&e.id) && e.dash == DashPhase::Mapped)
                    .count(),
            raw.elements.len(),
            world.elements.len()
        );
    }
}
