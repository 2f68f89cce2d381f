//! Raw OSM XML: nodes, ways and relations with their tags, as written in a Lanelet2 `.osm`
//! file, before any projection or interpretation.
//!
//! Parsing uses `roxmltree` (a conforming XML parser), so a malformed or truncated file fails
//! with the line and column where the XML breaks. Every element keeps the line it starts on, so
//! later stages can name it in their errors. Elements marked `action="delete"` (left behind by
//! JOSM) are skipped, as Lanelet2's own reader does. Unknown elements (`bounds`, `MetaInfo`, ...)
//! are ignored.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use crate::error::MapError;

/// The `k=v` tags of one element, in file order. Lanelet2 elements carry a handful of tags, so a
/// vector beats a map; the first occurrence of a key wins.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Tags(pub Vec<(String, String)>);

impl Tags {
    /// The value of `key`, if tagged.
    pub fn get(&self, key: &str) -> Option<&str> {
        self.0
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }

    /// True if `key` is tagged with exactly `value`.
    pub fn is(&self, key: &str, value: &str) -> bool {
        self.get(key) == Some(value)
    }
}

/// One `<node>`.
#[derive(Debug, Clone, PartialEq)]
pub struct OsmNode {
    pub id: i64,
    /// WGS84 latitude and longitude, degrees (checked to be within +-90 / +-180).
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub tags: Tags,
    /// Line of the `<node` tag in the file.
    pub line: u32,
}

/// One `<way>`: an ordered list of node ids.
#[derive(Debug, Clone, PartialEq)]
pub struct OsmWay {
    pub id: i64,
    /// Node ids in order; not yet checked to exist (the builder does, naming the way).
    pub nodes: Vec<i64>,
    pub tags: Tags,
    pub line: u32,
}

/// What a relation member points at.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MemberKind {
    Node,
    Way,
    Relation,
}

/// One `<member>` of a relation.
#[derive(Debug, Clone, PartialEq)]
pub struct OsmMember {
    pub kind: MemberKind,
    pub id: i64,
    /// The member's role (`left`, `right`, `refers`, ...); empty if the file gives none.
    pub role: String,
}

/// One `<relation>`.
#[derive(Debug, Clone, PartialEq)]
pub struct OsmRelation {
    pub id: i64,
    pub members: Vec<OsmMember>,
    pub tags: Tags,
    pub line: u32,
}

/// A parsed `.osm` file. Elements are kept in file order (the default origin and the
/// de-duplication of ways depend on it); the indexes map ids to positions.
#[derive(Debug, Clone, Default)]
pub struct OsmFile {
    /// Where the text came from, for error messages.
    pub path: PathBuf,
    pub nodes: Vec<OsmNode>,
    pub ways: Vec<OsmWay>,
    pub relations: Vec<OsmRelation>,
    node_index: HashMap<i64, usize>,
    way_index: HashMap<i64, usize>,
}

impl OsmFile {
    /// Index into [`OsmFile::nodes`] of node `id`.
    pub fn node_index(&self, id: i64) -> Option<usize> {
        self.node_index.get(&id).copied()
    }

    /// The node with `id`.
    pub fn node(&self, id: i64) -> Option<&OsmNode> {
        self.node_index(id).and_then(|i| self.nodes.get(i))
    }

    /// Index into [`OsmFile::ways`] of way `id`.
    pub fn way_index(&self, id: i64) -> Option<usize> {
        self.way_index.get(&id).copied()
    }

    /// The way with `id`.
    pub fn way(&self, id: i64) -> Option<&OsmWay> {
        self.way_index(id).and_then(|i| self.ways.get(i))
    }
}

/// Reads and parses the `.osm` file at `path`.
pub fn read_osm(path: &Path) -> Result<OsmFile, MapError> {
    let text = std::fs::read_to_string(path).map_err(|source| MapError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_osm(&text, path)
}

/// Parses OSM XML text; `path` only names the source in errors.
pub fn parse_osm(text: &str, path: &Path) -> Result<OsmFile, MapError> {
    let lines = LineIndex::new(text);
    let doc = roxmltree::Document::parse(text).map_err(|e| {
        let (line, column) = match e {
            // roxmltree has no position for these (it says 1:1): they happen at the end of the
            // text, which is where a truncated file fails.
            roxmltree::Error::UnexpectedEndOfStream | roxmltree::Error::UnclosedRootNode => {
                lines.pos(text.len())
            }
            _ => (e.pos().row, e.pos().col),
        };
        MapError::Xml {
            path: path.to_path_buf(),
            line,
            column,
            message: e.to_string(),
        }
    })?;
    let root = doc.root_element();
    if !root.has_tag_name("osm") {
        let (line, column) = lines.pos(root.range().start);
        return Err(MapError::NotOsm {
            path: path.to_path_buf(),
            line,
            column,
            found: root.tag_name().name().to_string(),
        });
    }

    let mut file = OsmFile {
        path: path.to_path_buf(),
        ..OsmFile::default()
    };
    let mut relation_lines: HashMap<i64, u32> = HashMap::new();
    let ctx = Ctx {
        path,
        lines: &lines,
    };
    for el in root.children().filter(|n| n.is_element()) {
        if el.attribute("action") == Some("delete") {
            continue;
        }
        match el.tag_name().name() {
            "node" => {
                let id = ctx.id(el, "node")?;
                let lat_deg = ctx.coordinate(el, "node", id, "lat", 90.0)?;
                let lon_deg = ctx.coordinate(el, "node", id, "lon", 180.0)?;
                let line = lines.pos(el.range().start).0;
                if let Some(&first) = file.node_index.get(&id) {
                    let first_line = file.nodes.get(first).map_or(0, |n| n.line);
                    return Err(ctx.duplicate("node", id, line, first_line));
                }
                file.node_index.insert(id, file.nodes.len());
                file.nodes.push(OsmNode {
                    id,
                    lat_deg,
                    lon_deg,
                    tags: ctx.tags(el, "node", id)?,
                    line,
                });
            }
            "way" => {
                let id = ctx.id(el, "way")?;
                let line = lines.pos(el.range().start).0;
                if let Some(&first) = file.way_index.get(&id) {
                    let first_line = file.ways.get(first).map_or(0, |w| w.line);
                    return Err(ctx.duplicate("way", id, line, first_line));
                }
                let mut nodes = Vec::new();
                for nd in el.children().filter(|n| n.has_tag_name("nd")) {
                    nodes.push(ctx.int_attr(nd, "nd", &id.to_string(), "ref")?);
                }
                file.way_index.insert(id, file.ways.len());
                file.ways.push(OsmWay {
                    id,
                    nodes,
                    tags: ctx.tags(el, "way", id)?,
                    line,
                });
            }
            "relation" => {
                let id = ctx.id(el, "relation")?;
                let line = lines.pos(el.range().start).0;
                if let Some(&first_line) = relation_lines.get(&id) {
                    return Err(ctx.duplicate("relation", id, line, first_line));
                }
                relation_lines.insert(id, line);
                let mut members = Vec::new();
                for m in el.children().filter(|n| n.has_tag_name("member")) {
                    members.push(ctx.member(m, id)?);
                }
                file.relations.push(OsmRelation {
                    id,
                    members,
                    tags: ctx.tags(el, "relation", id)?,
                    line,
                });
            }
            _ => {}
        }
    }
    Ok(file)
}

/// Byte offset -> (line, column), by binary search over line starts. roxmltree's own
/// `text_pos_at` rescans the text from the start, which is quadratic over thousands of elements.
struct LineIndex {
    starts: Vec<usize>,
}

impl LineIndex {
    fn new(text: &str) -> Self {
        let mut starts = vec![0];
        starts.extend(
            text.bytes()
                .enumerate()
                .filter(|&(_, b)| b == b'\n')
                .map(|(i, _)| i + 1),
        );
        LineIndex { starts }
    }

    /// 1-based line and column (in bytes) of byte offset `pos`.
    fn pos(&self, pos: usize) -> (u32, u32) {
        let line = self.starts.partition_point(|&s| s <= pos).max(1);
        let start = self.starts.get(line - 1).copied().unwrap_or(0);
        (
            u32::try_from(line).unwrap_or(u32::MAX),
            u32::try_from(pos - start + 1).unwrap_or(u32::MAX),
        )
    }
}

/// Parsing context: the source name and line index, for errors.
struct Ctx<'a> {
    path: &'a Path,
    lines: &'a LineIndex,
}

impl Ctx<'_> {
    fn bad_attr(
        &self,
        el: roxmltree::Node,
        element: &'static str,
        id: &str,
        attribute: &'static str,
        problem: String,
    ) -> MapError {
        let at = el
            .attribute_node(attribute)
            .map_or(el.range().start, |a| a.range().start);
        let (line, column) = self.lines.pos(at);
        MapError::BadAttribute {
            path: self.path.to_path_buf(),
            line,
            column,
            element,
            id: id.to_string(),
            attribute,
            problem,
        }
    }

    fn duplicate(&self, element: &'static str, id: i64, line: u32, first_line: u32) -> MapError {
        MapError::DuplicateId {
            path: self.path.to_path_buf(),
            line,
            element,
            id,
            first_line,
        }
    }

    fn int_attr(
        &self,
        el: roxmltree::Node,
        element: &'static str,
        id: &str,
        attribute: &'static str,
    ) -> Result<i64, MapError> {
        let raw = el
            .attribute(attribute)
            .ok_or_else(|| self.bad_attr(el, element, id, attribute, "is missing".into()))?;
        raw.trim().parse::<i64>().map_err(|_| {
            self.bad_attr(
                el,
                element,
                id,
                attribute,
                format!("'{raw}' is not an integer id"),
            )
        })
    }

    fn id(&self, el: roxmltree::Node, element: &'static str) -> Result<i64, MapError> {
        self.int_attr(el, element, "", "id")
    }

    fn coordinate(
        &self,
        el: roxmltree::Node,
        element: &'static str,
        id: i64,
        attribute: &'static str,
        limit: f64,
    ) -> Result<f64, MapError> {
        let id = id.to_string();
        let raw = el
            .attribute(attribute)
            .ok_or_else(|| self.bad_attr(el, element, &id, attribute, "is missing".into()))?;
        match raw.trim().parse::<f64>() {
            Ok(v) if v.is_finite() && v.abs() <= limit => Ok(v),
            Ok(_) => Err(self.bad_attr(
                el,
                element,
                &id,
                attribute,
                format!("'{raw}' is out of range"),
            )),
            Err(_) => Err(self.bad_attr(
                el,
                element,
                &id,
                attribute,
                format!("'{raw}' is not a number"),
            )),
        }
    }

    fn tags(&self, el: roxmltree::Node, element: &'static str, id: i64) -> Result<Tags, MapError> {
        let mut tags = Vec::new();
        let owner = id.to_string();
        for tag in el.children().filter(|n| n.has_tag_name("tag")) {
            let k = tag.attribute("k").ok_or_else(|| {
                self.bad_attr(tag, element, &owner, "k", "is missing on a <tag>".into())
            })?;
            let v = tag.attribute("v").ok_or_else(|| {
                self.bad_attr(
                    tag,
                    element,
                    &owner,
                    "v",
                    format!("is missing on <tag k='{k}'>"),
                )
            })?;
            if !tags.iter().any(|(key, _): &(String, String)| key == k) {
                tags.push((k.to_string(), v.to_string()));
            }
        }
        Ok(Tags(tags))
    }

    fn member(&self, m: roxmltree::Node, relation: i64) -> Result<OsmMember, MapError> {
        let owner = relation.to_string();
        let kind = match m.attribute("type") {
            Some("node") => MemberKind::Node,
            Some("way") => MemberKind::Way,
            Some("relation") => MemberKind::Relation,
            Some(other) => {
                return Err(self.bad_attr(
                    m,
                    "member",
                    &owner,
                    "type",
                    format!("'{other}' is not node/way/relation"),
                ));
            }
            None => return Err(self.bad_attr(m, "member", &owner, "type", "is missing".into())),
        };
        let id = self.int_attr(m, "member", &owner, "ref")?;
        Ok(OsmMember {
            kind,
            id,
            role: m.attribute("role").unwrap_or("").to_string(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<OsmFile, MapError> {
        parse_osm(text, Path::new("test.osm"))
    }

    const SMALL: &str = "<?xml version='1.0'?>\n<osm version='0.6'>\n  <node id='1' lat='49.0' lon='8.4'>\n    <tag k='type' v='start'/>\n  </node>\n  <node id='-2' lat='49.001' lon='8.401'/>\n  <way id='10'>\n    <nd ref='1'/>\n    <nd ref='-2'/>\n    <tag k='type' v='line_thin'/>\n    <tag k='subtype' v='dashed'/>\n  </way>\n  <way id='11' action='delete'/>\n  <relation id='20'>\n    <member type='way' ref='10' role='left'/>\n    <tag k='type' v='lanelet'/>\n  </relation>\n</osm>\n";

    #[test]
    fn parses_nodes_ways_relations_with_lines() {
        let f = parse(SMALL).unwrap();
        assert_eq!(f.nodes.len(), 2);
        assert_eq!(f.nodes[0].id, 1);
        assert_eq!(f.nodes[0].lat_deg, 49.0);
        assert_eq!(f.nodes[0].tags.get("type"), Some("start"));
        assert_eq!(f.nodes[0].line, 3);
        assert_eq!(f.nodes[1].id, -2);
        assert_eq!(f.ways.len(), 1, "deleted way is skipped");
        assert_eq!(f.ways[0].nodes, vec![1, -2]);
        assert_eq!(f.ways[0].line, 7);
        assert!(f.ways[0].tags.is("subtype", "dashed"));
        assert_eq!(
            f.relations[0].members[0],
            OsmMember {
                kind: MemberKind::Way,
                id: 10,
                role: "left".into()
            }
        );
        assert_eq!(f.node(-2).map(|n| n.line), Some(6));
        assert!(f.way(11).is_none());
    }

    #[test]
    fn truncated_file_names_line_and_column() {
        let cut = &SMALL[..SMALL.find("<nd ref='-2'").unwrap() + 5];
        let err = parse(cut).unwrap_err();
        match &err {
            MapError::Xml { line, column, .. } => {
                assert_eq!(*line, 9);
                assert!(*column > 1);
            }
            other => panic!("wrong error {other:?}"),
        }
        assert!(err.to_string().starts_with("test.osm:9:"), "{err}");
    }

    #[test]
    fn file_cut_between_elements_names_last_line() {
        let cut = &SMALL[..SMALL.find("  <relation").unwrap()];
        match parse(cut).unwrap_err() {
            MapError::Xml { line, .. } => assert_eq!(line, 14, "end of the cut text"),
            other => panic!("wrong error {other:?}"),
        }
    }

    #[test]
    fn malformed_tag_names_line() {
        let bad = SMALL.replace(
            "<tag k='subtype' v='dashed'/>",
            "<tag k='subtype' v='dashed'>",
        );
        match parse(&bad).unwrap_err() {
            MapError::Xml { line, .. } => assert!(line >= 11, "line {line}"),
            other => panic!("wrong error {other:?}"),
        }
    }

    #[test]
    fn node_without_lat_names_node_and_line() {
        let bad = SMALL.replace(
            "<node id='-2' lat='49.001' lon='8.401'/>",
            "<node id='-2' lon='8.401'/>",
        );
        let err = parse(&bad).unwrap_err();
        match &err {
            MapError::BadAttribute {
                line,
                element,
                id,
                attribute,
                ..
            } => {
                assert_eq!(
                    (*line, *element, id.as_str(), *attribute),
                    (6, "node", "-2", "lat")
                );
            }
            other => panic!("wrong error {other:?}"),
        }
        assert!(err.to_string().contains("node> -2"), "{err}");
    }

    #[test]
    fn bad_numbers_and_ids_are_errors() {
        let bad = SMALL.replace("lat='49.001'", "lat='north'");
        assert!(matches!(
            parse(&bad),
            Err(MapError::BadAttribute {
                attribute: "lat",
                ..
            })
        ));
        let bad = SMALL.replace("lat='49.001'", "lat='91'");
        assert!(matches!(
            parse(&bad),
            Err(MapError::BadAttribute {
                attribute: "lat",
                ..
            })
        ));
        let bad = SMALL.replace("<nd ref='-2'/>", "<nd ref='x'/>");
        match parse(&bad).unwrap_err() {
            MapError::BadAttribute {
                element: "nd",
                id,
                line: 9,
                ..
            } => assert_eq!(id, "10"),
            other => panic!("wrong error {other:?}"),
        }
        let bad = SMALL.replace("<way id='10'>", "<way>");
        assert!(matches!(
            parse(&bad),
            Err(MapError::BadAttribute {
                element: "way",
                attribute: "id",
                line: 7,
                ..
            })
        ));
        let bad = SMALL.replace("type='way' ref='10'", "type='area' ref='10'");
        assert!(matches!(
            parse(&bad),
            Err(MapError::BadAttribute {
                element: "member",
                attribute: "type",
                ..
            })
        ));
    }

    #[test]
    fn duplicate_ids_and_wrong_root_are_errors() {
        let dup = SMALL.replace("<node id='-2'", "<node id='1'");
        match parse(&dup).unwrap_err() {
            MapError::DuplicateId {
                element: "node",
                id: 1,
                line: 6,
                first_line: 3,
                ..
            } => {}
            other => panic!("wrong error {other:?}"),
        }
        assert!(matches!(
            parse("<gpx/>"),
            Err(MapError::NotOsm { line: 1, .. })
        ));
    }

    #[test]
    fn missing_file_is_io_error_naming_path() {
        let err = read_osm(Path::new("/nonexistent/dir/map.osm")).unwrap_err();
        assert!(matches!(err, MapError::Io { .. }));
        assert!(
            err.to_string().contains("/nonexistent/dir/map.osm"),
            "{err}"
        );
    }
}
