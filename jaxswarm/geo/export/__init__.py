"""Flight plans from grid paths: GeoJSON, QGroundControl .plan, QGC WPL 110, KML (host only).

Input: a geo-referenced ``Grid`` (``field.rasterise``), ``paths`` ``(num_uavs, T + 1, 2)`` int
(row, col) per step, first row the start (finished UAVs may repeat their last cell: consecutive
repeats are dropped) and the drones (flight height, speed). Waypoints are cell centres,
inverse-projected from the grid's UTM CRS to WGS 84.

``export_plans`` writes, per UAV ``k``, ``uav{k}.geojson`` (``geojson``), ``uav{k}.plan``
(``qgc_plan``), ``uav{k}.waypoints`` (``wpl``) and ``uav{k}.kml`` (``kml``); for the swarm,
``swarm.geojson``, ``swarm.png`` when given a renderer (``analysis.render.swarm_png``, paper
Fig. 1c style) and ``README.txt`` describing the files (``plans``). The waypoints and MAVLink
items that the .plan and WPL files share, and the two ways of taking the photos
(``merge_straight``), are in ``mission``; input checks and ``plan_stats`` in ``common``.
"""

from jaxswarm.geo.export.common import ExportError, plan_stats, straight_merge_indices
from jaxswarm.geo.export.mission import UavPlan
from jaxswarm.geo.export.plans import SwarmRenderer, export_plans

__all__ = [
    "ExportError",
    "SwarmRenderer",
    "UavPlan",
    "export_plans",
    "plan_stats",
    "straight_merge_indices",
]
