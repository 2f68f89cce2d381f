//! The simulated world of a map: what the simulator renders and what it hands the network.

use bevloc_map::{DashPattern, HdMap, with_unmapped_dashes_mapped};

/// The map the simulator renders and the map it hands to the network, for a loaded map: the
/// map itself, with each dashed divider whose dashes the map does not place given mapped dash
/// parts at the phase they are painted at (`bevloc_map::dash_fill`; 3 m dash, 6 m gap, phase
/// from the element id). Every dash end the cameras see is then a real part end in the map.
///
/// Build the [`crate::Scene`] / [`crate::Renderer`] and the `CompiledMap` of simulated data from
/// this one value. The `.osm` files stay as published: the real world's runtime (`bevloc run`)
/// takes the loaded map as it is. A map without unmapped dashes comes back unchanged.
pub fn sim_world(map: &HdMap) -> HdMap {
    with_unmapped_dashes_mapped(map, &DashPattern::UNMAPPED)
}
