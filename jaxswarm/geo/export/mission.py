"""One UAV's mission: its waypoints and the MAVLink items that the .plan and WPL files share.

``merge_straight`` chooses how a plan takes the photos:

- ``True`` (default): consecutive waypoints on a straight line are merged (endpoints and turns
  are kept), so a straight run of cells is one flight leg: fewer mission items (autopilots cap
  them, and a multirotor brakes at every waypoint) and a smooth flight. The UAV flies *through*
  the cells: at every waypoint a MAV_CMD_DO_SET_CAM_TRIGG_DIST (206) sets the trigger distance
  to the next leg's cell spacing with "trigger once now" (param 3 = 1), so a photo is taken at
  every cell centre of the leg; after the last waypoint the distance is set to 0 (off). The
  per-cell photo positions remain in the GeoJSON (``photo: true``). Revisited cells on a leg are
  photographed again (harmless).
- ``False``: one waypoint per cell; at each cell this UAV photographs it holds ``photo_stop_s``
  (param 1) and takes one picture (MAV_CMD_IMAGE_START_CAPTURE, 2000) -- the stop-and-shoot
  flight that the step budget models.

Waypoint yaw (param 4) is fixed so that the camera's image width lies along the grid's columns,
which is the orientation the cell size assumes (north for an axis-aligned grid).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from jaxswarm.geo.drone import DroneSpec
from jaxswarm.geo.export.common import round_deg, straight_merge_indices
from jaxswarm.geo.field import Grid

# MAVLink enum values used below (common.xml).
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_CMD_DO_SET_CAM_TRIGG_DIST = 206
MAV_CMD_IMAGE_START_CAPTURE = 2000
MAV_FRAME_GLOBAL = 0
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_AUTOPILOT_PX4 = 12
MAV_TYPE_QUADROTOR = 2


def _yaw_deg(grid: Grid) -> float:
    """Heading (degrees clockwise from north) of the grid's "up" axis (row - 1)."""
    return round((-grid.angle_deg) % 360.0, 6)


class UavPlan:
    """What the writers need for one UAV (host data, computed once)."""

    def __init__(
        self,
        grid: Grid,
        k: int,
        cells: np.ndarray,
        photo: np.ndarray,
        drone: DroneSpec,
        merge: bool,
    ):
        self.k = k
        self.drone = drone
        self.cells = cells  # (n, 2)
        self.photo = photo  # (n,) bool
        self.merge = merge
        self.centres_m = grid.cell_centres_m(cells)  # (n, 2)
        self.lonlat = grid.cell_centres_lonlat(cells)  # (n, 2)
        self.keep = straight_merge_indices(cells) if merge else np.arange(len(cells))  # (m,)
        self.yaw = _yaw_deg(grid)

    @property
    def note(self) -> str:
        if self.merge:
            return (
                f"merge_straight: {len(self.cells)} cells -> {len(self.keep)} waypoints (straight "
                "runs merged; turns and endpoints kept). The UAV flies through the cells; the "
                "camera is triggered by distance at every cell centre (MAV_CMD_DO_SET_CAM_TRIGG_"
                "DIST). Photo positions: the GeoJSON points with photo=true."
            )
        return (
            f"one waypoint per cell ({len(self.cells)}); the UAV stops at each cell it is first "
            "to reach and takes one photo (MAV_CMD_IMAGE_START_CAPTURE)."
        )

    def mission_items(self, photo_stop_s: float) -> list[dict[str, Any]]:
        """Mission items as (command, frame, params[7]) dicts; lat/lon in params 5 and 6."""
        alt = float(self.drone.height_m)
        lon0, lat0 = self.lonlat[0]
        items = [
            _item(MAV_CMD_NAV_TAKEOFF, MAV_FRAME_GLOBAL_RELATIVE_ALT,
                  [0, 0, 0, self.yaw, lat0, lon0, alt]),
            _item(MAV_CMD_DO_CHANGE_SPEED, MAV_FRAME_MISSION,
                  [1, float(self.drone.speed_m_s), -1, 0, 0, 0, 0]),
        ]  # fmt: skip
        for j, i in enumerate(self.keep):
            lon, lat = self.lonlat[i]
            shoot = bool(self.photo[i])
            hold = 0.0 if self.merge or not shoot else photo_stop_s
            items.append(
                _item(MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL_RELATIVE_ALT,
                      [hold, 0, 0, self.yaw, lat, lon, alt])
            )  # fmt: skip
            if self.merge:
                last = j == len(self.keep) - 1
                spacing = (
                    0.0
                    if last
                    else float(np.linalg.norm(self.centres_m[i + 1] - self.centres_m[i]))
                )
                items.append(
                    _item(MAV_CMD_DO_SET_CAM_TRIGG_DIST, MAV_FRAME_MISSION,
                          [round(spacing, 3), 0, 1, 0, 0, 0, 0])
                )  # fmt: skip
            elif shoot:
                items.append(
                    _item(MAV_CMD_IMAGE_START_CAPTURE, MAV_FRAME_MISSION, [0, 0, 1, 0, 0, 0, 0])
                )
        items.append(_item(MAV_CMD_NAV_RETURN_TO_LAUNCH, MAV_FRAME_MISSION, [0] * 7))
        return items


def _item(command: int, frame: int, params: list[float]) -> dict[str, Any]:
    params = [float(p) for p in params]
    if frame == MAV_FRAME_GLOBAL_RELATIVE_ALT:
        params[4], params[5] = round_deg(params[4]), round_deg(params[5])
    return {"command": command, "frame": frame, "params": params}
