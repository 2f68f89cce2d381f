//! The town as Lanelet2 OSM XML: nodes with `local_x`/`local_y`, `ele` and a matching lat/lon,
//! ways with `type`/`subtype`, lanelet relations.
//!
//! Every node carries `local_x`/`local_y` (UTM easting/northing modulo 100 km, as Autoware maps
//! do), which `bevloc_map` reads exactly, and the lat/lon of the same UTM point (inverse UTM,
//! WGS84, 10 decimals: about 10 µm), which Lanelet2's `UtmProjector` reads. Ids are one counter
//! over nodes, ways and relations, so no two primitives share an id.

use std::fmt::Write as _;

use nalgebra::Point2;

/// Where a town lies on Earth: a UTM point in a country of its traffic side. The `region` tag of
/// the lanelets names the country; the position agrees with it, so a reader that ignores the
/// tag and looks at the position (the bevloc loader's fallback) gets the same handedness.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Anchor {
    /// ISO 3166 alpha-2, lower case (`de`, `fr`, `jp`, `gb`).
    pub region: &'static str,
    pub left_hand: bool,
    pub zone: u8,
    /// UTM latitude band letter (only its hemisphere matters here: all anchors are north).
    pub band: char,
    pub easting_m: f64,
    pub northing_m: f64,
}

/// The anchors towns are placed at (town frame (0, 0) = this UTM point). Each sits well inside
/// its 100 km MGRS square, so `local_x`/`local_y` do not wrap over a town.
pub const ANCHORS: [Anchor; 4] = [
    Anchor {
        region: "de",
        left_hand: false,
        zone: 32,
        band: 'U',
        easting_m: 456_000.0,
        northing_m: 5_428_000.0,
    },
    Anchor {
        region: "fr",
        left_hand: false,
        zone: 31,
        band: 'U',
        easting_m: 452_000.0,
        northing_m: 5_411_000.0,
    },
    Anchor {
        region: "jp",
        left_hand: true,
        zone: 54,
        band: 'S',
        easting_m: 386_000.0,
        northing_m: 3_945_000.0,
    },
    Anchor {
        region: "gb",
        left_hand: true,
        zone: 30,
        band: 'U',
        easting_m: 650_000.0,
        northing_m: 5_710_000.0,
    },
];

const MGRS_SQUARE_M: f64 = 100_000.0;

/// A node before writing: a position in the town frame, an elevation and extra tags.
#[derive(Debug, Clone)]
pub struct NodeRec {
    pub id: i64,
    pub p: Point2<f64>,
    pub ele_m: f64,
    pub tags: Vec<(&'static str, String)>,
}

#[derive(Debug, Clone)]
pub struct WayRec {
    pub id: i64,
    pub nodes: Vec<i64>,
    pub tags: Vec<(&'static str, String)>,
}

#[derive(Debug, Clone)]
pub struct RelationRec {
    pub id: i64,
    /// (role, way id)
    pub members: Vec<(&'static str, i64)>,
    pub tags: Vec<(&'static str, String)>,
}

/// The document being built.
#[derive(Debug, Clone, Default)]
pub struct OsmDoc {
    pub nodes: Vec<NodeRec>,
    pub ways: Vec<WayRec>,
    pub relations: Vec<RelationRec>,
    next_id: i64,
}

impl OsmDoc {
    pub fn new() -> OsmDoc {
        OsmDoc {
            next_id: 1,
            ..OsmDoc::default()
        }
    }

    fn take_id(&mut self) -> i64 {
        let id = self.next_id;
        self.next_id += 1;
        id
    }

    pub fn node(&mut self, p: Point2<f64>) -> i64 {
        self.node_tagged(p, 0.0, Vec::new())
    }

    pub fn node_tagged(
        &mut self,
        p: Point2<f64>,
        ele_m: f64,
        tags: Vec<(&'static str, String)>,
    ) -> i64 {
        let id = self.take_id();
        self.nodes.push(NodeRec { id, p, ele_m, tags });
        id
    }

    pub fn way(&mut self, nodes: Vec<i64>, tags: Vec<(&'static str, String)>) -> i64 {
        let id = self.take_id();
        self.ways.push(WayRec { id, nodes, tags });
        id
    }

    pub fn relation(
        &mut self,
        members: Vec<(&'static str, i64)>,
        tags: Vec<(&'static str, String)>,
    ) -> i64 {
        let id = self.take_id();
        self.relations.push(RelationRec { id, members, tags });
        id
    }

    /// The XML text. `None` only if a position cannot be turned into lat/lon (a town frame
    /// point hundreds of kilometres from its anchor).
    pub fn to_xml(&self, anchor: &Anchor, seed: u64) -> Option<String> {
        let mut s = String::with_capacity(
            self.nodes.len() * 230 + self.ways.len() * 200 + self.relations.len() * 260 + 256,
        );
        let square_e = (anchor.easting_m / MGRS_SQUARE_M).floor() * MGRS_SQUARE_M;
        let square_n = (anchor.northing_m / MGRS_SQUARE_M).floor() * MGRS_SQUARE_M;
        s.push_str("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
        let _ = writeln!(
            s,
            "<osm version=\"0.6\" generator=\"bevloc-town seed={seed}\" upload=\"false\">"
        );
        for n in &self.nodes {
            let e = anchor.easting_m + n.p.x;
            let north = anchor.northing_m + n.p.y;
            let (lat, lon) = utm::wsg84_utm_to_lat_lon(e, north, anchor.zone, anchor.band).ok()?;
            let _ = writeln!(
                s,
                "  <node id=\"{}\" lat=\"{lat:.10}\" lon=\"{lon:.10}\">",
                n.id
            );
            let _ = writeln!(s, "    <tag k=\"local_x\" v=\"{:.4}\"/>", e - square_e);
            let _ = writeln!(s, "    <tag k=\"local_y\" v=\"{:.4}\"/>", north - square_n);
            let _ = writeln!(s, "    <tag k=\"ele\" v=\"{:.2}\"/>", n.ele_m);
            push_tags(&mut s, &n.tags);
            s.push_str("  </node>\n");
        }
        for w in &self.ways {
            let _ = writeln!(s, "  <way id=\"{}\">", w.id);
            for nd in &w.nodes {
                let _ = writeln!(s, "    <nd ref=\"{nd}\"/>");
            }
            push_tags(&mut s, &w.tags);
            s.push_str("  </way>\n");
        }
        for r in &self.relations {
            let _ = writeln!(s, "  <relation id=\"{}\">", r.id);
            for (role, way) in &r.members {
                let _ = writeln!(
                    s,
                    "    <member type=\"way\" ref=\"{way}\" role=\"{role}\"/>"
                );
            }
            push_tags(&mut s, &r.tags);
            s.push_str("  </relation>\n");
        }
        s.push_str("</osm>\n");
        Some(s)
    }
}

/// Tag values here are generated identifiers and numbers; none needs XML escaping, which a
/// debug assertion keeps true.
fn push_tags(s: &mut String, tags: &[(&'static str, String)]) {
    for (k, v) in tags {
        debug_assert!(!v.contains(['<', '>', '&', '"', '\'']), "{k}={v}");
        let _ = writeln!(s, "    <tag k=\"{k}\" v=\"{v}\"/>");
    }
}

/// Shorthand for a tag list.
pub fn tags(pairs: &[(&'static str, &str)]) -> Vec<(&'static str, String)> {
    pairs.iter().map(|&(k, v)| (k, v.to_string())).collect()
}
