use std::path::{Path, PathBuf};
use std::time::Instant;

use super::geom::signed_side;
use super::*;
use crate::element::LaneletKind;
use crate::osm::parse_osm;
use crate::stats::map_stats;

fn build(text: &str) -> Result<HdMap, MapError> {
    build_with(text, &LoadOptions::default())
}

fn build_with(text: &str, opts: &LoadOptions) -> Result<HdMap, MapError> {
    build_map(&parse_osm(text, Path::new("t.osm"))?, opts)
}

fn map_path(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("maps").join(rel)
}

const KARLSRUHE: &str = "karlsruhe_fzi/mapping_example.osm";
const TOKYO: &str = "tokyo_tier4/lanelet2_map.osm";

/// An OSM document whose nodes carry local_x/local_y = 1000 m + (x, y), so the test geometry is
/// exact; with every node at x, y >= 0 and one at (0, 0), the default origin puts it at (x, y).
struct Doc {
    body: String,
}

impl Doc {
    fn new() -> Self {
        Doc {
            body: String::new(),
        }
    }

    fn node(mut self, id: i64, x: f64, y: f64, tags: &[(&str, &str)]) -> Self {
        self.body += &format!(
            "<node id='{id}' lat='49.0' lon='8.4'><tag k='local_x' v='{}'/><tag k='local_y' v='{}'/>",
            1000.0 + x,
            1000.0 + y
        );
        for (k, v) in tags {
            self.body += &format!("<tag k='{k}' v='{v}'/>");
        }
        self.body += "</node>\n";
        self
    }

    fn way(mut self, id: i64, nodes: &[i64], tags: &[(&str, &str)]) -> Self {
        self.body += &format!("<way id='{id}'>");
        for n in nodes {
            self.body += &format!("<nd ref='{n}'/>");
        }
        for (k, v) in tags {
            self.body += &format!("<tag k='{k}' v='{v}'/>");
        }
        self.body += "</way>\n";
        self
    }

    fn lanelet(mut self, id: i64, left: i64, right: i64, tags: &[(&str, &str)]) -> Self {
        self.body += &format!(
            "<relation id='{id}'><member type='way' ref='{left}' role='left'/><member type='way' ref='{right}' role='right'/><tag k='type' v='lanelet'/>"
        );
        for (k, v) in tags {
            self.body += &format!("<tag k='{k}' v='{v}'/>");
        }
        self.body += "</relation>\n";
        self
    }

    fn text(&self) -> String {
        format!("<?xml version='1.0'?>\n<osm>\n{}</osm>\n", self.body)
    }
}

fn find(map: &HdMap, id: i64) -> Vec<&MapElement> {
    map.elements.iter().filter(|e| e.id == id).collect()
}

#[test]
fn ways_become_typed_elements() {
    let mut d = Doc::new();
    for i in 0..8 {
        d = d
            .node(2 * i, 0.0, 10.0 * i as f64, &[])
            .node(2 * i + 1, 20.0, 10.0 * i as f64, &[]);
    }
    let text = d
        .way(100, &[0, 1], &[("type", "curbstone"), ("subtype", "low")])
        .way(101, &[2, 3], &[("type", "curbstone")])
        .way(102, &[4, 5], &[("type", "guard_rail")])
        .way(
            103,
            &[6, 7],
            &[
                ("type", "line_thick"),
                ("subtype", "solid"),
                ("width", "0.3"),
            ],
        )
        .way(
            104,
            &[8, 9],
            &[("type", "line_thin"), ("subtype", "solid_dashed")],
        )
        .way(105, &[10, 11], &[("type", "stop_line")])
        .way(106, &[12, 13], &[("type", "virtual")])
        .way(107, &[12, 13], &[("type", "zig-zag")])
        .way(108, &[14, 15], &[("type", "light_bulbs")])
        .way(
            109,
            &[14, 15],
            &[("type", "traffic_light"), ("height", "0.5")],
        )
        .way(110, &[0, 1], &[("type", "wall")])
        .text();
    let m = build(&text).unwrap();
    assert_eq!(
        m.elements.len(),
        8,
        "{:#?}",
        m.elements.iter().map(|e| e.id).collect::<Vec<_>>()
    );
    let e = find(&m, 100)[0];
    assert_eq!(
        (e.class, e.boundary, e.height_m, e.ends_are_real),
        (
            ElementClass::Boundary,
            Some(BoundaryKind::CurbLow),
            0.05,
            false
        )
    );
    assert_eq!(
        find(&m, 101)[0].boundary,
        Some(BoundaryKind::CurbHigh),
        "curbstone without subtype is high"
    );
    assert_eq!(find(&m, 102)[0].height_m, 0.75);
    assert_eq!(find(&m, 110)[0].height_m, 2.5);
    let e = find(&m, 103)[0];
    assert_eq!(
        (e.class, e.dash, e.width_m),
        (ElementClass::Divider, DashPhase::Solid, 0.3)
    );
    let e = find(&m, 104)[0];
    assert_eq!(
        (e.dash, e.width_m, e.parts.len(), e.ends_are_real),
        (DashPhase::Unmapped, LINE_THIN_WIDTH_M, 1, false)
    );
    let e = find(&m, 105)[0];
    assert_eq!(
        (e.class, e.width_m, e.ends_are_real),
        (ElementClass::StopLine, 0.3, true)
    );
    assert!((e.length_m() - 20.0).abs() < 1e-9);
    assert!(find(&m, 106).is_empty() && find(&m, 107).is_empty() && find(&m, 108).is_empty());
    let e = find(&m, 109)[0];
    assert_eq!((e.class, e.shape), (ElementClass::Pole, Shape::Point));
    assert_eq!(
        e.parts,
        vec![vec![Point2::new(10.0, 70.0)]],
        "midpoint of the way, in the local frame"
    );
    assert!(
        (e.height_m - 3.5).abs() < 1e-12,
        "3 m mounting + 0.5 m housing"
    );
}

#[test]
fn dashed_divider_with_tags_has_one_part_per_dash() {
    let text = Doc::new()
        .node(1, 0.0, 0.0, &[("type", "start")])
        .node(2, 3.0, 0.0, &[("type", "end")])
        .node(3, 9.0, 0.0, &[("type", "begin")])
        .node(4, 10.5, 0.0, &[])
        .node(5, 12.0, 0.0, &[("type", "end")])
        .node(6, 14.0, 0.0, &[])
        .way(
            10,
            &[1, 2, 3, 4, 5, 6],
            &[("type", "line_thin"), ("subtype", "dashed")],
        )
        .text();
    let m = build(&text).unwrap();
    let e = find(&m, 10)[0];
    assert_eq!(
        (e.dash, e.ends_are_real, e.parts.len()),
        (DashPhase::Mapped, true, 2)
    );
    assert_eq!(
        e.parts[1],
        vec![
            Point2::new(9.0, 0.0),
            Point2::new(10.5, 0.0),
            Point2::new(12.0, 0.0)
        ]
    );
    assert!((e.length_m() - 6.0).abs() < 1e-9);
}

#[test]
fn dash_continuing_into_next_way_is_joined() {
    let text = Doc::new()
        .node(1, 0.0, 0.0, &[("type", "start")])
        .node(2, 3.0, 0.0, &[("type", "end")])
        .node(3, 6.0, 0.0, &[("type", "start")])
        .node(4, 7.0, 0.0, &[])
        .node(5, 9.0, 0.0, &[("type", "end")])
        .node(6, 12.0, 0.0, &[])
        .way(
            10,
            &[1, 2, 3, 4],
            &[("type", "line_thin"), ("subtype", "dashed")],
        )
        .way(
            11,
            &[4, 5, 6],
            &[("type", "line_thin"), ("subtype", "dashed")],
        )
        .text();
    let m = build(&text).unwrap();
    let a = find(&m, 10)[0];
    assert_eq!(a.parts.len(), 1);
    let b = find(&m, 11)[0];
    assert_eq!(
        b.parts,
        vec![vec![
            Point2::new(6.0, 0.0),
            Point2::new(7.0, 0.0),
            Point2::new(9.0, 0.0)
        ]]
    );
}

#[test]
fn exact_duplicate_ways_load_once() {
    let text = Doc::new()
        .node(1, 0.0, 0.0, &[])
        .node(2, 5.0, 0.0, &[])
        .way(10, &[1, 2], &[("type", "line_thin"), ("subtype", "solid")])
        .way(11, &[2, 1], &[("type", "line_thin"), ("subtype", "solid")])
        .way(12, &[1, 2], &[("type", "road_border")])
        .text();
    let m = build(&text).unwrap();
    assert_eq!(
        m.elements.iter().map(|e| e.id).collect::<Vec<_>>(),
        vec![10, 12]
    );
}

/// A Tokyo-style crossing: crosswalk_polygon + crosswalk lanelet between zebra edges + stripes.
#[test]
fn crossing_drawn_three_times_is_one_polygon() {
    let mut d = Doc::new()
        .node(1, 0.0, 0.0, &[])
        .node(2, 0.0, 6.0, &[])
        .node(3, 4.0, 6.0, &[])
        .node(4, 4.0, 0.0, &[])
        .node(5, 0.1, 0.0, &[])
        .node(6, 0.1, 6.0, &[])
        .node(7, 3.9, 6.0, &[])
        .node(8, 3.9, 0.0, &[])
        .way(
            20,
            &[1, 2, 3, 4, 1],
            &[("type", "crosswalk_polygon"), ("area", "yes")],
        )
        .way(21, &[5, 6], &[("type", "zebra_marking")])
        .way(22, &[8, 7], &[("type", "zebra_marking")])
        .lanelet(30, 21, 22, &[("subtype", "crosswalk")]);
    for i in 0..4 {
        let x = 0.3 + i as f64;
        let b = 100 + 4 * i;
        d = d
            .node(b, x, 0.2, &[])
            .node(b + 1, x + 0.45, 0.2, &[])
            .node(b + 2, x + 0.45, 5.8, &[])
            .node(b + 3, x, 5.8, &[])
            .way(
                40 + i,
                &[b, b + 1, b + 2, b + 3, b],
                &[("type", "pedestrian_marking"), ("area", "yes")],
            );
    }
    let m = build(&d.text()).unwrap();
    let crossings: Vec<_> = m
        .elements
        .iter()
        .filter(|e| e.class == ElementClass::Crossing)
        .collect();
    assert_eq!(crossings.len(), 1, "{crossings:#?}");
    assert_eq!(
        (
            crossings[0].id,
            crossings[0].shape,
            crossings[0].parts[0].len()
        ),
        (20, Shape::Polygon, 4)
    );
    assert_eq!(m.lanelets[0].kind, LaneletKind::Crosswalk);
    assert!(
        !m.lanelets[0].one_way,
        "crosswalks default to both directions"
    );
}

/// A Karlsruhe-style zebra: a `subtype=road` lanelet between two zebra edges drawn in opposite
/// directions, and a signalised crossing drawn as two pedestrian_marking lines.
#[test]
fn zebra_lanelet_becomes_polygon_and_marking_lines_stay_lines() {
    let text = Doc::new()
        .node(1, 0.0, 0.0, &[])
        .node(2, 0.0, 7.0, &[])
        .node(3, 4.0, 0.0, &[])
        .node(4, 4.0, 7.0, &[])
        .node(5, 50.0, 0.0, &[])
        .node(6, 50.0, 7.0, &[])
        .way(21, &[1, 2], &[("type", "zebra_marking")])
        .way(22, &[4, 3], &[("type", "zebra_marking")])
        .way(23, &[5, 6], &[("type", "pedestrian_marking")])
        .lanelet(30, 21, 22, &[("subtype", "road")])
        .text();
    let m = build(&text).unwrap();
    let ids: Vec<_> = m.elements.iter().map(|e| (e.id, e.shape)).collect();
    assert_eq!(ids, vec![(23, Shape::Polyline), (30, Shape::Polygon)]);
    let poly = find(&m, 30)[0];
    assert!(
        (geom::signed_area(&poly.parts[0]) - 28.0).abs() < 1e-9,
        "oriented bounds give the full 4 m x 7 m area"
    );
    assert_eq!(m.lanelets[0].kind, LaneletKind::Crosswalk);
}

#[test]
fn reversed_bound_is_oriented_with_the_lanelet() {
    let text = Doc::new()
        .node(1, 0.0, 3.0, &[])
        .node(2, 10.0, 3.0, &[])
        .node(3, 0.0, 0.0, &[])
        .node(4, 10.0, 0.0, &[])
        .way(10, &[1, 2], &[("type", "line_thin"), ("subtype", "solid")])
        .way(11, &[4, 3], &[("type", "curbstone")])
        .lanelet(20, 10, 11, &[("subtype", "road")])
        .text();
    let m = build(&text).unwrap();
    let l = &m.lanelets[0];
    assert_eq!((l.kind, l.one_way), (LaneletKind::Road, true));
    assert_eq!(l.left, vec![Point2::new(0.0, 3.0), Point2::new(10.0, 3.0)]);
    assert_eq!(
        l.right,
        vec![Point2::new(0.0, 0.0), Point2::new(10.0, 0.0)],
        "right bound reversed"
    );
}

#[test]
fn pole_height_from_elevation() {
    let text = Doc::new()
        .node(1, 0.0, 0.0, &[("ele", "3.0")])
        .node(2, 10.0, 0.0, &[("ele", "3.2")])
        .node(3, 0.0, 3.0, &[("ele", "3.1")])
        .node(4, 10.0, 3.0, &[("ele", "3.1")])
        .node(5, 5.0, 4.0, &[("ele", "8.1")])
        .node(6, 6.0, 4.0, &[("ele", "8.1")])
        .way(10, &[3, 4], &[("type", "line_thin"), ("subtype", "solid")])
        .way(11, &[1, 2], &[("type", "road_border")])
        .way(12, &[5, 6], &[("type", "traffic_light"), ("height", "0.9")])
        .lanelet(20, 10, 11, &[])
        .text();
    let m = build(&text).unwrap();
    let pole = find(&m, 12)[0];
    // Road median ele 3.1 (of 3.0, 3.1, 3.1, 3.2): 5.0 m mounting + 0.9 m housing.
    assert!((pole.height_m - 5.9).abs() < 1e-9, "{}", pole.height_m);
}

#[test]
fn handedness_from_option_region_or_position() {
    let base = Doc::new().node(1, 0.0, 0.0, &[]).node(2, 5.0, 0.0, &[]);
    let de = base
        .way(10, &[1, 2], &[("type", "stop_line"), ("region", "de")])
        .text();
    assert!(!build(&de).unwrap().left_hand_traffic);
    let forced = LoadOptions {
        left_hand_traffic: Some(true),
        ..LoadOptions::default()
    };
    assert!(build_with(&de, &forced).unwrap().left_hand_traffic);
    let tokyo = load_map(&map_path(TOKYO), &LoadOptions::default()).unwrap();
    assert!(
        tokyo.left_hand_traffic,
        "no region tag, but the map lies in Japan"
    );
}

#[test]
fn way_with_missing_node_names_way_and_node() {
    let text = "<osm>\n<node id='1' lat='49' lon='8.4'/>\n<way id='77'><nd ref='1'/><nd ref='999'/><tag k='type' v='stop_line'/></way>\n</osm>";
    let err = build(text).unwrap_err();
    match &err {
        MapError::MissingNode {
            way: 77,
            node: 999,
            line: 3,
            ..
        } => {}
        other => panic!("wrong error {other:?}"),
    }
    let msg = err.to_string();
    assert!(
        msg.contains("way 77") && msg.contains("node 999") && msg.starts_with("t.osm:3"),
        "{msg}"
    );
}

#[test]
fn map_without_usable_elements_is_an_error() {
    let text = "<osm><node id='1' lat='49' lon='8.4'/><node id='2' lat='49.001' lon='8.4'/>\
                <way id='3'><nd ref='1'/><nd ref='2'/><tag k='type' v='virtual'/></way></osm>";
    let err = build(text).unwrap_err();
    assert!(
        matches!(
            err,
            MapError::Empty {
                nodes: 2,
                ways: 1,
                relations: 0,
                ..
            }
        ),
        "{err:?}"
    );
    assert!(err.to_string().contains("t.osm"), "{err}");
    assert!(matches!(
        build("<osm/>"),
        Err(MapError::Empty { nodes: 0, .. })
    ));
}

#[test]
fn lanelet_errors_name_relation_and_way() {
    let base = Doc::new()
        .node(1, 0.0, 0.0, &[])
        .node(2, 5.0, 0.0, &[])
        .way(10, &[1, 2], &[("type", "stop_line")]);
    let missing = base.body.clone()
        + "<relation id='50'><member type='way' ref='10' role='left'/><member type='way' ref='404' role='right'/><tag k='type' v='lanelet'/></relation>";
    let err = build(&format!("<osm>{missing}</osm>")).unwrap_err();
    assert!(
        matches!(&err, MapError::MissingWay { relation: 50, way: 404, role, .. } if role == "right"),
        "{err:?}"
    );
    let no_right = base.body.clone()
        + "<relation id='51'><member type='way' ref='10' role='left'/><tag k='type' v='lanelet'/></relation>";
    let err = build(&format!("<osm>{no_right}</osm>")).unwrap_err();
    assert!(
        matches!(&err, MapError::BadLanelet { relation: 51, .. }),
        "{err:?}"
    );
    assert!(
        err.to_string().contains("lanelet 51") && err.to_string().contains("'right'"),
        "{err}"
    );
    let bad_one_way = base.lanelet(52, 10, 10, &[("one_way", "sometimes")]).text();
    assert!(matches!(
        build(&bad_one_way),
        Err(MapError::BadTag { id: 52, .. })
    ));
}

#[test]
fn bad_width_tag_names_way() {
    let text = Doc::new()
        .node(1, 0.0, 0.0, &[])
        .node(2, 5.0, 0.0, &[])
        .way(
            10,
            &[1, 2],
            &[
                ("type", "line_thick"),
                ("subtype", "solid"),
                ("width", "wide"),
            ],
        )
        .text();
    let err = build(&text).unwrap_err();
    assert!(
        matches!(&err, MapError::BadTag { element: "way", id: 10, key, .. } if key == "width"),
        "{err:?}"
    );
    // width=0.000 (Tokyo's "unknown") falls back to the default.
    let zero = text.replace("'wide'", "'0.000'");
    assert_eq!(
        build(&zero).unwrap().elements[0].width_m,
        LINE_THICK_WIDTH_M
    );
}

#[test]
fn load_map_reports_io_and_xml_errors_with_path() {
    let err = load_map(Path::new("/no/such/map.osm"), &LoadOptions::default()).unwrap_err();
    assert!(
        matches!(err, MapError::Io { .. }) && err.to_string().contains("/no/such/map.osm"),
        "{err}"
    );
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("cut.osm");
    let full = std::fs::read_to_string(map_path(TOKYO)).unwrap();
    let cut_at = (full.len() / 2..full.len())
        .find(|&i| full.is_char_boundary(i))
        .unwrap_or(0);
    std::fs::write(&path, &full[..cut_at]).unwrap();
    let err = load_map(&path, &LoadOptions::default()).unwrap_err();
    let expected_line = full[..cut_at].lines().count() as u32;
    match &err {
        MapError::Xml { line, .. } => assert!(
            *line + 1 >= expected_line && *line <= expected_line + 1,
            "{line} vs {expected_line}"
        ),
        other => panic!("wrong error {other:?}"),
    }
    assert!(err.to_string().contains("cut.osm:"), "{err}");
}

// ---- The bundled maps -------------------------------------------------------------------------

fn load_timed(rel: &str) -> (HdMap, f64) {
    let t = Instant::now();
    let m = load_map(&map_path(rel), &LoadOptions::default()).unwrap();
    (m, t.elapsed().as_secs_f64())
}

/// Prints the stats JSON (`cargo test -p bevloc-map bundled_map_stats -- --nocapture`) and checks
/// the counts against the way counts of `maps/README.md` and the loading rules.
#[test]
fn bundled_map_stats() {
    let (k, _) = load_timed(KARLSRUHE);
    let (t, _) = load_timed(TOKYO);
    let ks = map_stats(&k);
    let ts = map_stats(&t);
    println!("karlsruhe: {}", serde_json::to_string(&ks).unwrap());
    println!("tokyo: {}", serde_json::to_string(&ts).unwrap());

    let count = |s: &crate::stats::MapStats, c: &str| s.classes[c].elements;
    // Karlsruhe: road_border 238 + curbstone 325 + guard_rail 4 + fence 11 + wall 36.
    assert_eq!(count(&ks, "boundary"), 614);
    // line_thin 102 + line_thick 85, plus one untagged stretch of a tagged way (43618).
    assert_eq!(count(&ks, "divider"), 188);
    assert_eq!(count(&ks, "stop_line"), 28);
    // 61 pedestrian_marking lines + 4 zebra crossings (8 zebra_marking ways, 4 lanelets).
    assert_eq!(count(&ks, "crossing"), 65);
    assert_eq!(count(&ks, "pole"), 10 + 11);
    assert_eq!(
        (
            ks.lanelets.total,
            ks.lanelets.road,
            ks.lanelets.crosswalk,
            ks.lanelets.walkway
        ),
        (371, 357, 7, 7)
    );
    assert_eq!(
        (ks.dashed_dividers.mapped, ks.dashed_dividers.unmapped),
        (9, 113)
    );
    assert!(!k.left_hand_traffic);
    let e = ks.extent.unwrap();
    assert!(
        (3350.0..3500.0).contains(&e.width_m) && (1000.0..1080.0).contains(&e.height_m),
        "{e:?}"
    );

    // Tokyo: curbstone 16 + guard_rail 21 + road_border 12.
    assert_eq!(count(&ts, "boundary"), 49);
    // line_thin 37 less 5 exact duplicates, plus two untagged stretches (570, 571).
    assert_eq!(count(&ts, "divider"), 34);
    assert_eq!(count(&ts, "stop_line"), 19);
    // One crosswalk_polygon per crossing; lanelets and 32 stripes are duplicates.
    assert_eq!(count(&ts, "crossing"), 4);
    assert_eq!(count(&ts, "pole"), 11 + 1);
    assert_eq!(
        (ts.lanelets.total, ts.lanelets.road, ts.lanelets.crosswalk),
        (62, 58, 4)
    );
    assert_eq!(
        (ts.dashed_dividers.mapped, ts.dashed_dividers.unmapped),
        (13, 2)
    );
    assert!(t.left_hand_traffic);
    let e = ts.extent.unwrap();
    assert!(
        (e.width_m - 263.0).abs() < 2.0 && (e.height_m - 139.0).abs() < 2.0,
        "{e:?}"
    );
}

#[test]
fn mapped_dashes_have_plausible_lengths() {
    for (rel, typical) in [(KARLSRUHE, 1.0..4.0), (TOKYO, 0.7..6.8)] {
        let m = load_map(&map_path(rel), &LoadOptions::default()).unwrap();
        let lengths: Vec<f64> = m
            .elements
            .iter()
            .filter(|e| e.dash == DashPhase::Mapped)
            .flat_map(|e| e.parts.iter().map(|p| polyline_length(p)))
            .collect();
        assert!(lengths.len() > 50, "{rel}: {} dashes", lengths.len());
        assert!(
            lengths.iter().all(|l| (0.5..10.0).contains(l)),
            "{rel}: {lengths:?}"
        );
        let typical_share =
            lengths.iter().filter(|l| typical.contains(*l)).count() as f64 / lengths.len() as f64;
        assert!(typical_share > 0.9, "{rel}: {typical_share}");
    }
    // Tokyo's regular lane lines are 6 m dashes; its intersection guide lines 1 m dots.
    let t = load_map(&map_path(TOKYO), &LoadOptions::default()).unwrap();
    let six = t
        .elements
        .iter()
        .filter(|e| e.dash == DashPhase::Mapped)
        .flat_map(|e| &e.parts)
        .filter(|p| (polyline_length(p) - 6.0).abs() < 0.3)
        .count();
    assert!(six >= 10, "{six}");
}

#[test]
fn lanelet_bounds_are_oriented_consistently() {
    for rel in [KARLSRUHE, TOKYO] {
        let file = crate::osm::read_osm(&map_path(rel)).unwrap();
        let m = build_map(&file, &LoadOptions::default()).unwrap();
        let proj = crate::projection::project(&file, None).unwrap();
        let mut reversed = 0;
        for l in &m.lanelets {
            let mid = |v: &[Point2<f64>]| point_at_half_length(v).unwrap();
            assert!(
                signed_side(&l.right, mid(&l.left)) > 0.0,
                "{rel} lanelet {}: left bound not left",
                l.id
            );
            assert!(
                signed_side(&l.left, mid(&l.right)) < 0.0,
                "{rel} lanelet {}: right bound not right",
                l.id
            );
            let dl = l.left[l.left.len() - 1] - l.left[0];
            let dr = l.right[l.right.len() - 1] - l.right[0];
            assert!(
                dl.dot(&dr) > 0.0,
                "{rel} lanelet {}: bounds run apart",
                l.id
            );
            let rel_obj = file.relations.iter().find(|r| r.id == l.id).unwrap();
            let left_way = rel_obj
                .members
                .iter()
                .find(|m| m.role == "left")
                .unwrap()
                .id;
            let first = proj
                .point(&file, file.way(left_way).unwrap().nodes[0])
                .unwrap();
            if l.left[0] != first {
                reversed += 1;
            }
        }
        if rel == KARLSRUHE {
            assert!(
                reversed >= 4,
                "the zebra lanelets have reversed bounds; saw {reversed}"
            );
        }
    }
}

#[test]
fn loading_is_deterministic_and_fast() {
    let (k1, tk) = load_timed(KARLSRUHE);
    let (t1, tt) = load_timed(TOKYO);
    println!(
        "load time: karlsruhe {:.1} ms, tokyo {:.1} ms",
        tk * 1e3,
        tt * 1e3
    );
    assert!(tk + tt < 1.0, "{tk} + {tt} s");
    assert_eq!(
        k1,
        load_map(&map_path(KARLSRUHE), &LoadOptions::default()).unwrap()
    );
    assert_eq!(
        t1,
        load_map(&map_path(TOKYO), &LoadOptions::default()).unwrap()
    );
}

#[test]
fn karlsruhe_with_lanelet2_origin_override() {
    let opts = LoadOptions {
        origin: Some(OriginOverride::LatLon {
            lat_deg: 49.0,
            lon_deg: 8.4,
        }),
        ..LoadOptions::default()
    };
    let m = load_map(&map_path(KARLSRUHE), &opts).unwrap();
    assert!(
        (m.origin.easting_m - 456_114.596).abs() < 0.01
            && (m.origin.northing_m - 5_427_629.204).abs() < 0.01
    );
    // Every element moves by exactly the change of origin.
    let d = load_map(&map_path(KARLSRUHE), &LoadOptions::default()).unwrap();
    let shift = nalgebra::Vector2::new(
        d.origin.easting_m - m.origin.easting_m,
        d.origin.northing_m - m.origin.northing_m,
    );
    for (a, b) in m.elements.iter().zip(&d.elements) {
        assert_eq!(a.id, b.id);
        let (pa, pb) = (a.parts[0][0], b.parts[0][0]);
        assert!((pa - pb - shift).norm() < 1e-6);
    }
}
