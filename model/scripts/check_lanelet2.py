#!/usr/bin/env python3
"""Check Lanelet2 maps with Lanelet2 itself (the `lanelet2` package from PyPI).

For each .osm file: load it with ``lanelet2.io.loadRobust`` through a ``UtmProjector`` whose
origin is the file's first node (lat/lon), require zero load errors, build the routing graph for
vehicles and require ``RoutingGraph.checkValidity()`` to report nothing. Prints one summary line
per file and exits 1 if any file has a problem (2 for a file that cannot be read at all).

Traffic rules: Lanelet2 ships rules for ``Locations.Germany`` only. Left-hand towns are checked
with them too: the rules decide which lanelets a vehicle may use and where lane changes are
allowed (line types), not the side of the road, so the graph's validity does not depend on it.

    python3 model/scripts/check_lanelet2.py town_*.osm runtime/map/maps/karlsruhe_fzi/*.osm
"""

from __future__ import annotations

import argparse
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Report:
    """What Lanelet2 made of one file."""

    path: Path
    lanelets: int
    routable: int
    load_errors: list[str]
    graph_errors: list[str]

    @property
    def ok(self) -> bool:
        return not self.load_errors and not self.graph_errors and self.lanelets > 0

    def line(self) -> str:
        status = "ok" if self.ok else "FAIL"
        text = (
            f"{status} {self.path}: {self.lanelets} lanelets, {self.routable} in the vehicle "
            f"routing graph, {len(self.load_errors)} load errors, "
            f"{len(self.graph_errors)} routing-graph issues"
        )
        if self.lanelets == 0:
            text += " (no lanelet)"
        for e in (self.load_errors + self.graph_errors)[:5]:
            text += f"\n    {e}"
        return text


def first_node_lat_lon(path: Path) -> tuple[float, float]:
    """Latitude and longitude of the first <node> in the file (the projection origin)."""
    for _, el in ET.iterparse(path, events=("start",)):
        if el.tag == "node":
            lat, lon = el.get("lat"), el.get("lon")
            if lat is None or lon is None:
                raise ValueError(f"{path}: the first node has no lat/lon")
            return float(lat), float(lon)
    raise ValueError(f"{path}: no <node> in the file")


def check_map(path: Path) -> Report:
    """Loads `path` with Lanelet2 and checks its vehicle routing graph."""
    import lanelet2
    from lanelet2.projection import UtmProjector
    from lanelet2.routing import RoutingGraph
    from lanelet2.traffic_rules import Locations, Participants

    lat, lon = first_node_lat_lon(path)
    projector = UtmProjector(lanelet2.io.Origin(lat, lon))
    lanelet_map, errors = lanelet2.io.loadRobust(str(path), projector)
    if errors:
        # A map loaded with errors holds placeholder primitives (a lanelet whose bound is
        # missing); building a routing graph on it crashes Lanelet2 1.2.3, so stop here.
        return Report(
            path=path,
            lanelets=len(lanelet_map.laneletLayer),
            routable=0,
            load_errors=[str(e) for e in errors],
            graph_errors=["routing graph not built: the map did not load cleanly"],
        )
    rules = lanelet2.traffic_rules.create(Locations.Germany, Participants.Vehicle)
    graph = RoutingGraph(lanelet_map, rules)
    issues = [str(i) for i in graph.checkValidity()]
    routable = sum(1 for ll in lanelet_map.laneletLayer if rules.canPass(ll))
    return Report(
        path=path,
        lanelets=len(lanelet_map.laneletLayer),
        routable=routable,
        load_errors=[],
        graph_errors=issues,
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("maps", nargs="+", type=Path, help="Lanelet2 .osm files")
    args = parser.parse_args(argv)
    failed = 0
    for path in args.maps:
        try:
            report = check_map(path)
        except (OSError, ValueError, ET.ParseError) as e:
            print(f"FAIL {path}: cannot read: {e}")
            return 2
        print(report.line())
        failed += 0 if report.ok else 1
    print(f"{len(args.maps) - failed} of {len(args.maps)} maps pass")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
