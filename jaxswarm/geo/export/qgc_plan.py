"""``uav{k}.plan``: a QGroundControl plan file.

Follows the QGC developer guide "Plan File Format" (docs.qgroundcontrol.com, v4.4 dev guide:
plan ``version`` 1, mission ``version`` 2, geoFence ``version`` 2 with polygon fences ``version``
1, rallyPoints ``version`` 2; SimpleItem keys ``type, command, frame, params (7), autoContinue,
doJumpId, Altitude, AltitudeMode, AMSLAltAboveTerrain``). Items: MAV_CMD_NAV_TAKEOFF (22),
MAV_CMD_DO_CHANGE_SPEED (178) to the drone's speed, one MAV_CMD_NAV_WAYPOINT (16) per waypoint at
the drone's height in MAV_FRAME_GLOBAL_RELATIVE_ALT (3), camera items (``mission``),
MAV_CMD_NAV_RETURN_TO_LAUNCH (20). The geofence is the flyable area (inclusion polygons,
clockwise) with its holes and no-fly zones as exclusion polygons. A top-level ``"jaxswarm"``
object (ignored by QGC, which only checks the keys it needs) records how the plan was made.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import shapely

from jaxswarm.geo.export.common import field_lonlat, polygons, round_deg
from jaxswarm.geo.export.mission import (
    MAV_AUTOPILOT_PX4,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_TYPE_QUADROTOR,
    UavPlan,
)
from jaxswarm.geo.field import Grid

QGC_ALTITUDE_MODE_RELATIVE = 1  # QGroundControl AltMode: 0 mixed, 1 relative, 2 absolute, ...


def _geofence(grid: Grid) -> dict[str, Any]:
    fences = []
    for poly in polygons(field_lonlat(grid)):
        rings = [(True, poly.exterior)] + [(False, ring) for ring in poly.interiors]
        for inclusion, ring in rings:
            # QGC wants clockwise points, [lat, lon], not closed.
            coords = np.asarray(ring.coords)[:-1]
            if shapely.LinearRing(coords).is_ccw:
                coords = coords[::-1]
            fences.append(
                {
                    "inclusion": inclusion,
                    "polygon": [[round_deg(lat), round_deg(lon)] for lon, lat in coords],
                    "version": 1,
                }
            )
    return {"circles": [], "polygons": fences, "version": 2}


def qgc_plan(plan: UavPlan, grid: Grid, photo_stop_s: float) -> dict[str, Any]:
    """The ``.plan`` JSON object of one UAV (``photo_stop_s``: seconds held per photo)."""
    items = []
    for n, item in enumerate(plan.mission_items(photo_stop_s), start=1):
        simple = {
            "autoContinue": True,
            "command": item["command"],
            "doJumpId": n,
            "frame": item["frame"],
            "params": item["params"],
            "type": "SimpleItem",
        }
        if item["frame"] == MAV_FRAME_GLOBAL_RELATIVE_ALT:
            simple.update(
                AMSLAltAboveTerrain=None,
                Altitude=item["params"][6],
                AltitudeMode=QGC_ALTITUDE_MODE_RELATIVE,
            )
        items.append(dict(sorted(simple.items())))
    lon0, lat0 = plan.lonlat[0]
    speed = float(plan.drone.speed_m_s)
    return {
        "fileType": "Plan",
        "geoFence": _geofence(grid),
        "groundStation": "jaxswarm",
        "jaxswarm": {
            "uav": plan.k,
            "drone": plan.drone.to_dict(),
            "merge_straight": plan.merge,
            "photo_stop_s": photo_stop_s,
            "note": plan.note,
        },
        "mission": {
            "cruiseSpeed": speed,
            "firmwareType": MAV_AUTOPILOT_PX4,
            "globalPlanAltitudeMode": QGC_ALTITUDE_MODE_RELATIVE,
            "hoverSpeed": speed,
            "items": items,
            # Home at the start cell; its AMSL altitude is unknown (all items are relative).
            "plannedHomePosition": [round_deg(lat0), round_deg(lon0), 0.0],
            "vehicleType": MAV_TYPE_QUADROTOR,
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }
