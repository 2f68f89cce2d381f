//! Which side of the road traffic keeps to, when the caller does not say.
//!
//! 1. The most common `region` tag over all ways and relations (ties: alphabetical), looked up
//!    in [`LEFT_HAND_REGIONS`] (ISO 3166 alpha-2, lower case; Karlsruhe says `de`).
//! 2. Without `region` tags, the first node's position: inside one of the boxes of
//!    [`LEFT_HAND_BOXES`] (Japan, Great Britain and Ireland, Australia, New Zealand) means left.
//!    Tokyo has no `region` tag and lies in Japan.
//! 3. Otherwise right-hand traffic.

use std::collections::BTreeMap;

use crate::osm::OsmFile;

/// Regions (ISO 3166 alpha-2) that drive on the left.
pub const LEFT_HAND_REGIONS: &[&str] = &[
    "jp", "gb", "uk", "ie", "au", "nz", "in", "za", "sg", "my", "th", "hk", "mo", "id", "ke", "pk",
    "bd", "lk", "np", "cy", "mt", "jm", "tt", "bs", "bb", "mu", "tz", "ug", "zm", "zw", "bw", "na",
    "mz", "bn",
];

/// Latitude/longitude boxes `(lat_min, lat_max, lon_min, lon_max)` of left-hand countries,
/// used only when no `region` tag says.
pub const LEFT_HAND_BOXES: &[(f64, f64, f64, f64)] = &[
    (24.0, 46.0, 122.0, 146.0),   // Japan
    (49.8, 61.0, -11.0, 2.0),     // Great Britain and Ireland
    (-44.0, -10.0, 112.0, 154.0), // Australia
    (-48.0, -34.0, 166.0, 179.0), // New Zealand
];

/// True if the map's traffic keeps left, by the rules of the module.
pub fn infer_left_hand(file: &OsmFile) -> bool {
    let mut counts: BTreeMap<String, usize> = BTreeMap::new();
    let tags = file
        .ways
        .iter()
        .map(|w| &w.tags)
        .chain(file.relations.iter().map(|r| &r.tags));
    for t in tags {
        if let Some(r) = t.get("region") {
            *counts.entry(r.trim().to_ascii_lowercase()).or_default() += 1;
        }
    }
    // max_by_key keeps the last maximum; iterate reversed so ties go to the first key.
    if let Some((region, _)) = counts.iter().rev().max_by_key(|&(_, n)| *n) {
        return LEFT_HAND_REGIONS.contains(&region.as_str());
    }
    file.nodes.first().is_some_and(|n| {
        LEFT_HAND_BOXES.iter().any(|&(la0, la1, lo0, lo1)| {
            (la0..=la1).contains(&n.lat_deg) && (lo0..=lo1).contains(&n.lon_deg)
        })
    })
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;
    use crate::osm::parse_osm;

    fn file(text: &str) -> OsmFile {
        parse_osm(text, Path::new("t.osm")).unwrap()
    }

    #[test]
    fn region_tag_wins_then_position() {
        assert!(!infer_left_hand(&file(
            "<osm><node id='1' lat='35.6' lon='139.7'/><way id='2'><tag k='region' v='de'/></way></osm>"
        )));
        assert!(infer_left_hand(&file(
            "<osm><node id='1' lat='49' lon='8'/><way id='2'><tag k='region' v='JP'/></way></osm>"
        )));
        assert!(infer_left_hand(&file(
            "<osm><node id='1' lat='35.6' lon='139.7'/></osm>"
        )));
        assert!(!infer_left_hand(&file(
            "<osm><node id='1' lat='49' lon='8.4'/></osm>"
        )));
        assert!(infer_left_hand(&file(
            "<osm><node id='1' lat='51.5' lon='-0.1'/></osm>"
        )));
    }
}
