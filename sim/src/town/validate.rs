//! The generator's check of its own output: the text goes through `bevloc_map`'s loader
//! unchanged, and the loaded map must hold what was written.

use std::collections::{HashMap, HashSet};
use std::path::Path;

use bevloc_map::{DashPhase, ElementClass, HdMap, LaneletKind, LoadOptions};

use super::road::{LaneletRec, LaneletRole};

/// Loads `text` as the loader would load the file `name`, and checks it. `Err` says what failed.
pub fn check(
    text: &str,
    name: &str,
    left_hand: bool,
    written: &[LaneletRec],
) -> Result<HdMap, String> {
    let file = bevloc_map::osm::parse_osm(text, Path::new(name))
        .map_err(|e| format!("the loader rejects the text: {e}"))?;
    let map = bevloc_map::build_map(&file, &LoadOptions::default())
        .map_err(|e| format!("the loader rejects the map: {e}"))?;
    if map.left_hand_traffic != left_hand {
        return Err(format!(
            "the loader reads left_hand_traffic={} where the town drives on the {}",
            map.left_hand_traffic,
            if left_hand { "left" } else { "right" }
        ));
    }
    if map.lanelets.len() != written.len() {
        return Err(format!(
            "{} lanelets written, {} loaded",
            written.len(),
            map.lanelets.len()
        ));
    }
    for l in &map.lanelets {
        let len = |b: &[nalgebra::Point2<f64>]| -> f64 {
            b.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
        };
        if len(&l.left) < 0.3 || len(&l.right) < 0.3 {
            return Err(format!("lanelet {} has a bound shorter than 0.3 m", l.id));
        }
        let gap =
            |i: usize| (l.left[i.min(l.left.len() - 1)] - l.right[i.min(l.right.len() - 1)]).norm();
        if gap(0) < 0.5 || gap(usize::MAX) < 0.5 {
            return Err(format!("lanelet {} pinches to under 0.5 m at an end", l.id));
        }
    }
    let kinds: HashMap<i64, LaneletKind> = map.lanelets.iter().map(|l| (l.id, l.kind)).collect();
    for rec in written {
        let want = match rec.kind {
            LaneletRole::Crosswalk => LaneletKind::Crosswalk,
            _ => LaneletKind::Road,
        };
        if kinds.get(&rec.id) != Some(&want) {
            return Err(format!(
                "lanelet {} loads as {:?}, written as {:?}",
                rec.id,
                kinds.get(&rec.id),
                want
            ));
        }
    }
    // Every dashed divider has its dashes in the map.
    if let Some(e) = map
        .elements
        .iter()
        .find(|e| e.class == ElementClass::Divider && e.dash == DashPhase::Unmapped)
    {
        return Err(format!("divider way {} loads without mapped dashes", e.id));
    }
    // Routing: lanelets follow each other where their bounds share end nodes (Lanelet2's
    // rule); every lane that is not cut by the map's edge goes on and comes from somewhere.
    let starts: HashSet<(i64, i64)> = written
        .iter()
        .filter(|r| r.kind != LaneletRole::Crosswalk)
        .map(|r| r.start)
        .collect();
    let ends: HashSet<(i64, i64)> = written
        .iter()
        .filter(|r| r.kind != LaneletRole::Crosswalk)
        .map(|r| r.end)
        .collect();
    for r in written.iter().filter(|r| r.kind != LaneletRole::Crosswalk) {
        if !r.dead_end && !starts.contains(&r.end) {
            return Err(format!("lanelet {} has no successor", r.id));
        }
        if !r.dead_start && !ends.contains(&r.start) {
            return Err(format!("lanelet {} has no predecessor", r.id));
        }
    }
    Ok(map)
}
