//! From file coordinates to the local metric map frame (x east, y north, metres).
//!
//! Two sources of coordinates:
//! - **lat/lon** (e.g. Karlsruhe): every node is projected with UTM (WGS84, the `utm` crate) in
//!   one zone for the whole map, the zone of the origin point, so the frame has no seam; then
//!   the origin's easting/northing is subtracted.
//! - **`local_x`/`local_y`** (Autoware/MGRS maps, e.g. Tokyo): used when *every* node carries both
//!   tags (a map where only some do is projected from lat/lon, so the frame never mixes sources).
//!   x = `local_x` - origin x, y = `local_y` - origin y. These are UTM easting/northing modulo
//!   100 km (one MGRS square); the zone and the 100 km offsets are recovered from the first
//!   node's lat/lon, only to fill [`MapOrigin`] for documentation.
//!
//! Default origin (deterministic, independent of any option): for lat/lon maps the UTM easting
//! and northing of the *first node in file order*, each rounded down to a whole 100 m; for
//! local_x/local_y maps the minimum `local_x` and minimum `local_y` over all nodes, each rounded
//! down to a whole 100 m. [`OriginOverride`] replaces it.

use nalgebra::Point2;

use crate::element::MapOrigin;
use crate::error::MapError;
use crate::osm::OsmFile;

/// Where to put the local frame's (0, 0) instead of the default origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OriginOverride {
    /// A geographic point, projected like the nodes. For lat/lon maps its UTM zone becomes the
    /// map's zone (as with Lanelet2's `UtmProjector(Origin(lat, lon))`).
    LatLon { lat_deg: f64, lon_deg: f64 },
    /// A point in the file's own metric frame: UTM easting/northing (zone of the first node) for
    /// lat/lon maps, `local_x`/`local_y` for local_xy maps. Used as is, without rounding.
    Offset { x_m: f64, y_m: f64 },
}

/// Rounding step of the default origin, in metres.
pub const ORIGIN_STEP_M: f64 = 100.0;

/// Side of an MGRS grid square, the modulus of Autoware's `local_x`/`local_y`.
const MGRS_SQUARE_M: f64 = 100_000.0;

/// Every node of a file in the local frame.
#[derive(Debug, Clone)]
pub struct Projected {
    pub origin: MapOrigin,
    /// Local-frame position of each node, aligned with [`OsmFile::nodes`].
    pub points: Vec<Point2<f64>>,
}

impl Projected {
    /// Local position of node `id`.
    pub fn point(&self, file: &OsmFile, id: i64) -> Option<Point2<f64>> {
        file.node_index(id)
            .and_then(|i| self.points.get(i))
            .copied()
    }
}

/// Projects every node of `file` into the local frame.
pub fn project(file: &OsmFile, origin: Option<&OriginOverride>) -> Result<Projected, MapError> {
    let Some(first) = file.nodes.first() else {
        return Err(MapError::Empty {
            path: file.path.clone(),
            nodes: 0,
            ways: file.ways.len(),
            relations: file.relations.len(),
        });
    };
    let local = local_xy(file)?;
    if let Some(local) = local {
        // The square's UTM offsets, from the first node: its projected UTM minus its local_xy.
        let zone = zone_of(file, first.lat_deg, first.lon_deg)?;
        let northern = first.lat_deg >= 0.0;
        let (e, n) = utm_in_zone(first.lat_deg, first.lon_deg, zone, northern);
        let (lx0, ly0) = local.first().copied().unwrap_or((0.0, 0.0));
        let square_e = ((e - lx0) / MGRS_SQUARE_M).round() * MGRS_SQUARE_M;
        let square_n = ((n - ly0) / MGRS_SQUARE_M).round() * MGRS_SQUARE_M;
        let (ox, oy) = match origin {
            None => {
                let min_x = local.iter().map(|p| p.0).fold(f64::INFINITY, f64::min);
                let min_y = local.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
                (round_down(min_x), round_down(min_y))
            }
            Some(OriginOverride::Offset { x_m, y_m }) => (
                finite(file, *x_m, "origin x")?,
                finite(file, *y_m, "origin y")?,
            ),
            Some(OriginOverride::LatLon { lat_deg, lon_deg }) => {
                check_lat_lon(file, *lat_deg, *lon_deg)?;
                let (e, n) = utm_in_zone(*lat_deg, *lon_deg, zone, northern);
                (e - square_e, n - square_n)
            }
        };
        let points = local
            .iter()
            .map(|&(x, y)| Point2::new(x - ox, y - oy))
            .collect();
        let origin = MapOrigin {
            utm_zone: zone,
            northern,
            easting_m: square_e + ox,
            northing_m: square_n + oy,
            from_local_xy: true,
        };
        return Ok(Projected { origin, points });
    }

    let (zone, northern, e0, n0) = match origin {
        None => {
            let zone = zone_of(file, first.lat_deg, first.lon_deg)?;
            let northern = first.lat_deg >= 0.0;
            let (e, n) = utm_in_zone(first.lat_deg, first.lon_deg, zone, northern);
            (zone, northern, round_down(e), round_down(n))
        }
        Some(OriginOverride::LatLon { lat_deg, lon_deg }) => {
            check_lat_lon(file, *lat_deg, *lon_deg)?;
            let zone = zone_of(file, *lat_deg, *lon_deg)?;
            let northern = *lat_deg >= 0.0;
            let (e, n) = utm_in_zone(*lat_deg, *lon_deg, zone, northern);
            (zone, northern, e, n)
        }
        Some(OriginOverride::Offset { x_m, y_m }) => {
            let zone = zone_of(file, first.lat_deg, first.lon_deg)?;
            (
                zone,
                first.lat_deg >= 0.0,
                finite(file, *x_m, "origin x")?,
                finite(file, *y_m, "origin y")?,
            )
        }
    };
    let points = file
        .nodes
        .iter()
        .map(|node| {
            let (e, n) = utm_in_zone(node.lat_deg, node.lon_deg, zone, northern);
            Point2::new(e - e0, n - n0)
        })
        .collect();
    let origin = MapOrigin {
        utm_zone: zone,
        northern,
        easting_m: e0,
        northing_m: n0,
        from_local_xy: false,
    };
    Ok(Projected { origin, points })
}

/// UTM easting and northing of a point in a forced zone and hemisphere, so a map that straddles
/// a zone border or the equator stays one continuous frame.
pub fn utm_in_zone(lat_deg: f64, lon_deg: f64, zone: u8, northern: bool) -> (f64, f64) {
    let (mut northing, easting, _convergence) = utm::to_utm_wgs84(lat_deg, lon_deg, zone);
    // The crate adds the 10 000 km false northing by the point's own hemisphere.
    let point_south = lat_deg <= 0.0;
    if northern && point_south {
        northing -= 10_000_000.0;
    } else if !northern && !point_south {
        northing += 10_000_000.0;
    }
    (easting, northing)
}

/// `local_x`/`local_y` of every node, in node order, if every node has both; `None` otherwise.
fn local_xy(file: &OsmFile) -> Result<Option<Vec<(f64, f64)>>, MapError> {
    let mut out = Vec::with_capacity(file.nodes.len());
    for node in &file.nodes {
        let (Some(x), Some(y)) = (node.tags.get("local_x"), node.tags.get("local_y")) else {
            if !out.is_empty() {
                log::warn!(
                    "{}: node {} (line {}) lacks local_x/local_y while earlier nodes have them; projecting lat/lon",
                    file.path.display(),
                    node.id,
                    node.line
                );
            }
            return Ok(None);
        };
        let parse = |key: &str, v: &str| {
            v.trim()
                .parse::<f64>()
                .ok()
                .filter(|f| f.is_finite())
                .ok_or_else(|| MapError::BadTag {
                    path: file.path.clone(),
                    line: node.line,
                    element: "node",
                    id: node.id,
                    key: key.to_string(),
                    value: v.to_string(),
                    problem: "is not a finite number".into(),
                })
        };
        out.push((parse("local_x", x)?, parse("local_y", y)?));
    }
    Ok(Some(out))
}

fn zone_of(file: &OsmFile, lat_deg: f64, lon_deg: f64) -> Result<u8, MapError> {
    if !(-80.0..=84.0).contains(&lat_deg) {
        return Err(MapError::Projection {
            path: file.path.clone(),
            what: format!("lat {lat_deg}, lon {lon_deg}"),
            problem: "outside the UTM latitude band (80 S to 84 N)".into(),
        });
    }
    // lon = 180 would be "zone 61": it is the east edge of zone 60.
    Ok(utm::lat_lon_to_zone_number(lat_deg, lon_deg).clamp(1, 60))
}

fn check_lat_lon(file: &OsmFile, lat_deg: f64, lon_deg: f64) -> Result<(), MapError> {
    if lat_deg.is_finite() && lon_deg.is_finite() && lat_deg.abs() <= 90.0 && lon_deg.abs() <= 180.0
    {
        Ok(())
    } else {
        Err(MapError::Projection {
            path: file.path.clone(),
            what: format!("origin override lat {lat_deg}, lon {lon_deg}"),
            problem: "is not a valid latitude/longitude".into(),
        })
    }
}

fn finite(file: &OsmFile, v: f64, what: &str) -> Result<f64, MapError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(MapError::Projection {
            path: file.path.clone(),
            what: what.into(),
            problem: format!("{v} is not finite"),
        })
    }
}

fn round_down(v: f64) -> f64 {
    (v / ORIGIN_STEP_M).floor() * ORIGIN_STEP_M
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;
    use crate::osm::{parse_osm, read_osm};

    fn maps_dir() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("maps")
    }

    // Reference values from an independent Krüger-series (Karney 2011, 6th order) transverse
    // Mercator on WGS84, written separately from the `utm` crate (which uses the Snyder series).
    // The same implementation reproduces Tokyo's local_x/local_y from its lat/lon to 0.1 mm.
    const ORIGIN_E: f64 = 456_114.595_9; // lat 49.0, lon 8.4, zone 32
    const ORIGIN_N: f64 = 5_427_629.203_9;
    const NODE_38992_E: f64 = 457_893.098_2; // lat 49.00345654351, lon 8.42427590707
    const NODE_38992_N: f64 = 5_427_999.699_3;

    #[test]
    fn utm_matches_independent_reference() {
        let (e, n) = utm_in_zone(49.0, 8.4, 32, true);
        assert!(
            (e - ORIGIN_E).abs() < 0.005 && (n - ORIGIN_N).abs() < 0.005,
            "{e} {n}"
        );
        let (e, n) = utm_in_zone(49.00345654351, 8.42427590707, 32, true);
        assert!(
            (e - NODE_38992_E).abs() < 0.005 && (n - NODE_38992_N).abs() < 0.005,
            "{e} {n}"
        );
    }

    #[test]
    fn karlsruhe_with_lanelet2_origin() {
        let file = read_osm(&maps_dir().join("karlsruhe_fzi/mapping_example.osm")).unwrap();
        let o = OriginOverride::LatLon {
            lat_deg: 49.0,
            lon_deg: 8.4,
        };
        let p = project(&file, Some(&o)).unwrap();
        assert_eq!(
            (p.origin.utm_zone, p.origin.northern, p.origin.from_local_xy),
            (32, true, false)
        );
        assert!((p.origin.easting_m - ORIGIN_E).abs() < 0.005);
        let q = p.point(&file, 38992).unwrap();
        assert!((q.x - (NODE_38992_E - ORIGIN_E)).abs() < 0.005, "{q}");
        assert!((q.y - (NODE_38992_N - ORIGIN_N)).abs() < 0.005, "{q}");
        // Hand check: the node lies 1.78 km east, 0.37 km north of (49.0, 8.4).
        assert!(
            (q.x - 1778.50).abs() < 0.01 && (q.y - 370.50).abs() < 0.01,
            "{q}"
        );
    }

    #[test]
    fn karlsruhe_default_origin_is_first_node_rounded() {
        let file = read_osm(&maps_dir().join("karlsruhe_fzi/mapping_example.osm")).unwrap();
        let p = project(&file, None).unwrap();
        assert_eq!(
            (p.origin.easting_m, p.origin.northing_m),
            (457_800.0, 5_427_900.0)
        );
        let q = p.point(&file, 38992).unwrap();
        assert!(
            (q.x - (NODE_38992_E - 457_800.0)).abs() < 0.005
                && (q.y - (NODE_38992_N - 5_427_900.0)).abs() < 0.005
        );
        let o = OriginOverride::Offset {
            x_m: 457_000.0,
            y_m: 5_427_000.0,
        };
        let q2 = project(&file, Some(&o))
            .unwrap()
            .point(&file, 38992)
            .unwrap();
        assert!((q2 - q - nalgebra::Vector2::new(800.0, 900.0)).norm() < 1e-6);
    }

    #[test]
    fn tokyo_keeps_local_xy_exactly() {
        let file = read_osm(&maps_dir().join("tokyo_tier4/lanelet2_map.osm")).unwrap();
        let p = project(&file, None).unwrap();
        assert!(p.origin.from_local_xy);
        assert_eq!((p.origin.utm_zone, p.origin.northern), (54, true));
        // Min corner of local_x/local_y rounded down; MGRS square 54SUE is E 300 km, N 3900 km.
        let (ox, oy) = (
            p.origin.easting_m - 300_000.0,
            p.origin.northing_m - 3_900_000.0,
        );
        assert_eq!((ox % 100.0, oy % 100.0), (0.0, 0.0));
        for (node, q) in file.nodes.iter().zip(&p.points) {
            let lx: f64 = node.tags.get("local_x").unwrap().parse().unwrap();
            let ly: f64 = node.tags.get("local_y").unwrap().parse().unwrap();
            assert_eq!((q.x, q.y), (lx - ox, ly - oy), "node {}", node.id);
            assert!(q.x >= 0.0 && q.y >= 0.0 && q.x < 400.0 && q.y < 300.0);
        }
        // First node: local_x 86695.696, local_y 44928.7702 (line 4 of the file).
        assert_eq!(
            p.point(&file, 15167).unwrap(),
            Point2::new(86695.696 - ox, 44928.7702 - oy)
        );
        // An explicit offset is subtracted as is.
        let o = OriginOverride::Offset {
            x_m: 86_000.0,
            y_m: 44_000.0,
        };
        let q = project(&file, Some(&o))
            .unwrap()
            .point(&file, 15167)
            .unwrap();
        assert_eq!(q, Point2::new(86695.696 - 86_000.0, 44928.7702 - 44_000.0));
    }

    #[test]
    fn partial_local_xy_falls_back_to_lat_lon() {
        let text = "<osm><node id='1' lat='35.6' lon='139.7'><tag k='local_x' v='1'/><tag k='local_y' v='2'/></node>\
                    <node id='2' lat='35.6001' lon='139.7'/></osm>";
        let file = parse_osm(text, Path::new("t.osm")).unwrap();
        let p = project(&file, None).unwrap();
        assert!(!p.origin.from_local_xy);
        assert_eq!(p.origin.utm_zone, 54);
        assert!(
            (p.points[1].y - p.points[0].y - 11.09).abs() < 0.05,
            "{:?}",
            p.points
        );
    }

    #[test]
    fn bad_local_xy_and_origin_are_errors() {
        let text = "<osm>\n<node id='7' lat='35.6' lon='139.7'><tag k='local_x' v='abc'/><tag k='local_y' v='2'/></node></osm>";
        let file = parse_osm(text, Path::new("t.osm")).unwrap();
        match project(&file, None).unwrap_err() {
            MapError::BadTag {
                id: 7,
                line: 2,
                key,
                ..
            } => assert_eq!(key, "local_x"),
            other => panic!("wrong error {other:?}"),
        }
        let text = "<osm><node id='1' lat='49' lon='8.4'/></osm>";
        let file = parse_osm(text, Path::new("t.osm")).unwrap();
        let o = OriginOverride::LatLon {
            lat_deg: 95.0,
            lon_deg: 8.4,
        };
        assert!(matches!(
            project(&file, Some(&o)),
            Err(MapError::Projection { .. })
        ));
    }
}
