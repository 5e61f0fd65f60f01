"""``uav{k}.geojson`` and ``swarm.geojson``: RFC 7946 FeatureCollections (lon/lat, no ``crs``).

Per UAV: the path as a LineString, and one Point per cell of the path (``uav, index, row, col``;
``photo`` true where this UAV photographs the cell, ``waypoint`` true where the cell is a
flight-plan waypoint). Swarm: the flyable field, every grid cell with ``visitable`` and
``start``, and all paths.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from jaxswarm.geo.export.common import field_lonlat, rfc7946, round_deg
from jaxswarm.geo.export.mission import UavPlan
from jaxswarm.geo.field import Grid


def uav_geojson(plan: UavPlan, stats: dict[str, Any]) -> dict[str, Any]:
    """One UAV's FeatureCollection; ``stats`` is its entry of ``plan_stats(...)["uavs"]``."""
    features = []
    if len(plan.cells) >= 2:  # RFC 7946: a LineString has two or more positions
        features.append(
            {
                "type": "Feature",
                "geometry": {
                    "type": "LineString",
                    "coordinates": [[round_deg(lon), round_deg(lat)] for lon, lat in plan.lonlat],
                },
                "properties": {
                    "uav": plan.k,
                    "kind": "path",
                    "drone": plan.drone.name,
                    "height_m": float(plan.drone.height_m),
                    "merge_straight": plan.merge,
                    "note": plan.note,
                    **{k: v for k, v in stats.items() if k not in ("uav", "drone", "height_m")},
                },
            }
        )
    waypoints = np.zeros(len(plan.cells), bool)
    waypoints[plan.keep] = True
    for i, ((row, col), (lon, lat)) in enumerate(zip(plan.cells, plan.lonlat, strict=True)):
        features.append(
            {
                "type": "Feature",
                "geometry": {"type": "Point", "coordinates": [round_deg(lon), round_deg(lat)]},
                "properties": {
                    "uav": plan.k,
                    "index": i,
                    "row": int(row),
                    "col": int(col),
                    "photo": bool(plan.photo[i]),
                    "waypoint": bool(waypoints[i]),
                },
            }
        )
    return {"type": "FeatureCollection", "features": features}


def swarm_geojson(grid: Grid, plans: list[UavPlan]) -> dict[str, Any]:
    """The field, every cell of ``grid`` and the path of every plan, as one FeatureCollection."""
    features = []
    field = field_lonlat(grid)
    if field is not None:
        features.append(
            {
                "type": "Feature",
                "geometry": rfc7946(field),
                "properties": {"kind": "field", "source": grid.source},
            }
        )
    start = grid.start
    for n, poly in enumerate(grid.cell_polygons_lonlat()):
        row, col = divmod(n, grid.cols)
        features.append(
            {
                "type": "Feature",
                "geometry": rfc7946(poly),
                "properties": {
                    "kind": "cell",
                    "row": row,
                    "col": col,
                    "visitable": bool(grid.visitable[row, col]),
                    "start": (row, col) == start,
                },
            }
        )
    for plan in plans:
        coords = [[round_deg(lon), round_deg(lat)] for lon, lat in plan.lonlat]
        geometry = (
            {"type": "LineString", "coordinates": coords}
            if len(coords) >= 2
            else {"type": "Point", "coordinates": coords[0]}
        )
        features.append(
            {
                "type": "Feature",
                "geometry": geometry,
                "properties": {"kind": "path", "uav": plan.k, "drone": plan.drone.name},
            }
        )
    return {"type": "FeatureCollection", "features": features}
