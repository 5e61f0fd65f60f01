"""Flight plans from grid paths: GeoJSON, QGroundControl .plan, QGC WPL 110, KML, PNG (host only).

Input: a geo-referenced ``Grid`` (``field.rasterise``), ``paths`` ``(num_uavs, T + 1, 2)`` int
(row, col) per step, first row the start (finished UAVs may repeat their last cell: consecutive
repeats are dropped) and the drones (flight height, speed). Waypoints are cell centres,
inverse-projected from the grid's UTM CRS to WGS 84.

Files per UAV ``k`` (in ``out_dir``):

- ``uav{k}.geojson``: RFC 7946 FeatureCollection (lon/lat, no ``crs`` member): the path as a
  LineString, and one Point per cell of the path (``uav, index, row, col``; ``photo`` true where
  this UAV photographs the cell, ``waypoint`` true where the cell is a flight-plan waypoint).
- ``uav{k}.plan``: QGroundControl plan, following the QGC developer guide "Plan File Format"
  (docs.qgroundcontrol.com, v4.4 dev guide: plan ``version`` 1, mission ``version`` 2,
  geoFence ``version`` 2 with polygon fences ``version`` 1, rallyPoints ``version`` 2; SimpleItem
  keys ``type, command, frame, params (7), autoContinue, doJumpId, Altitude, AltitudeMode,
  AMSLAltAboveTerrain``). Items: MAV_CMD_NAV_TAKEOFF (22), MAV_CMD_DO_CHANGE_SPEED (178) to the
  drone's speed, one MAV_CMD_NAV_WAYPOINT (16) per waypoint at the drone's height in
  MAV_FRAME_GLOBAL_RELATIVE_ALT (3), camera items (below), MAV_CMD_NAV_RETURN_TO_LAUNCH (20).
  The geofence is the flyable area (inclusion polygons, clockwise) with its holes and no-fly
  zones as exclusion polygons. A top-level ``"jaxswarm"`` object (ignored by QGC, which only
  checks the keys it needs) records how the plan was made.
- ``uav{k}.waypoints``: the same mission items as QGC WPL 110 text (mavlink.io "Mission
  Plain-Text File Format"): tab-separated ``index, current, frame, command, p1..p4, lat, lon,
  alt, autocontinue``; line 0 is the home position. The format has no comments.
- ``uav{k}.kml``: KML 2.2, a LineString Placemark (``altitudeMode relativeToGround``) and one
  Point Placemark per waypoint.

And for the swarm: ``swarm.geojson`` (the flyable field, every grid cell with ``visitable``,
all paths), ``swarm.png`` (paper Fig. 1c style: visitable cells white, others grey, start black,
one colour per UAV, axes in metres) and ``README.txt`` describing the files.

Photos. The step budget (``drone.step_budget``) assumes a stop over every newly covered cell. A
cell is photographed once, by the first UAV that reaches it (within a step, the lower UAV index;
the environment would reward both). ``merge_straight`` chooses how a plan takes the photos:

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

Statistics (``plan_stats``): path length = sum of the distances between consecutive cell centres
(metres); flight time = length / speed + ``photo_stop_s`` x photos (stop-and-shoot, as budgeted;
``fly_through_time_s`` drops the stops); coverage share = photographed cells / visitable cells.
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
import pyproj
import shapely
import shapely.geometry
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from shapely.geometry.polygon import orient

from jaxswarm.geo.drone import DEFAULT_PHOTO_STOP_S, DroneSpec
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
QGC_ALTITUDE_MODE_RELATIVE = 1  # QGroundControl AltMode: 0 mixed, 1 relative, 2 absolute, ...

KML_NS = "http://www.opengis.net/kml/2.2"
_DIGITS = 8  # decimal degrees: 1e-8 deg is about 1 mm


class ExportError(ValueError):
    """Bad input to the flight-plan export; the message names the input and the fix."""


# --------------------------------------------------------------------------------------------
# Paths


def straight_merge_indices(cells: np.ndarray) -> np.ndarray:
    """(n, 2) deduplicated cells -> (m,) indices kept: the endpoints and every turn.

    A cell is dropped when the moves into it and out of it point the same way (parallel and not
    reversed), so a U-turn or a revisit of the previous cell is kept as a turn.
    """
    cells = np.asarray(cells, dtype=np.int64)
    n = len(cells)
    if n <= 2:
        return np.arange(n)
    d = np.diff(cells, axis=0)  # (n - 1, 2)
    before, after = d[:-1], d[1:]
    cross = before[:, 0] * after[:, 1] - before[:, 1] * after[:, 0]
    dot = np.sum(before * after, axis=1)
    straight = (cross == 0) & (dot > 0)
    keep = np.ones(n, bool)
    keep[1:-1] = ~straight
    return np.flatnonzero(keep)


def _check_paths(grid: Grid, paths: Any) -> np.ndarray:
    arr = np.asarray(paths)
    if arr.ndim != 3 or arr.shape[-1] != 2 or arr.shape[0] < 1 or arr.shape[1] < 1:
        raise ExportError(
            f"paths must have shape (num_uavs, T + 1, 2) as (row, col), got {arr.shape}"
        )
    if not np.issubdtype(arr.dtype, np.integer) and (
        not np.issubdtype(arr.dtype, np.number) or not np.all(np.equal(np.mod(arr, 1), 0))
    ):
        raise ExportError(f"paths must hold integer (row, col) cells, got dtype {arr.dtype}")
    arr = arr.astype(np.int64)
    rows, cols = grid.shape
    inside = (arr[..., 0] >= 0) & (arr[..., 0] < rows) & (arr[..., 1] >= 0) & (arr[..., 1] < cols)
    if not inside.all():
        k, t = np.argwhere(~inside)[0]
        raise ExportError(
            f"paths: UAV {k} step {t} cell {tuple(int(v) for v in arr[k, t])} is outside the "
            f"{rows}x{cols} grid"
        )
    ok = grid.visitable[arr[..., 0], arr[..., 1]]
    if not ok.all():
        k, t = np.argwhere(~ok)[0]
        raise ExportError(
            f"paths: UAV {k} step {t} cell {tuple(int(v) for v in arr[k, t])} is not visitable "
            "(outside the field or in a no-fly zone); export only paths the environment produced"
        )
    return arr


def _check_drones(drones: DroneSpec | Sequence[DroneSpec], num_uavs: int) -> list[DroneSpec]:
    if isinstance(drones, DroneSpec):
        return [drones] * num_uavs
    drones = list(drones)
    if len(drones) != num_uavs or not all(isinstance(d, DroneSpec) for d in drones):
        raise ExportError(
            f"drones must be one DroneSpec or one per UAV ({num_uavs}), got {len(drones)} items"
        )
    return drones


def _check_stop(photo_stop_s: float) -> float:
    if (
        isinstance(photo_stop_s, bool)
        or not isinstance(photo_stop_s, int | float)
        or not math.isfinite(photo_stop_s)
        or photo_stop_s < 0
    ):
        raise ExportError(f"photo_stop_s must be a number of seconds >= 0, got {photo_stop_s!r}")
    return float(photo_stop_s)


def _centres_m(grid: Grid, cells: np.ndarray) -> np.ndarray:
    """(n, 2) cells -> (n, 2) metres; a grid without geo-reference uses its own cell size."""
    if grid.georeferenced:
        return grid.cell_centres_m(cells)
    height, width = grid.cell_size_m
    cells = np.asarray(cells, float).reshape(-1, 2)
    return np.column_stack([(cells[:, 1] + 0.5) * width, -(cells[:, 0] + 0.5) * height])


def _uav_tracks(paths: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per UAV (deduplicated cells (n, 2), photo flags (n,)): first UAV to reach a cell shoots it.

    Steps are taken in time order and, within a step, in UAV order.
    """
    num_uavs, steps, _ = paths.shape
    photographed: set[tuple[int, int]] = set()
    cells: list[list[tuple[int, int]]] = [[] for _ in range(num_uavs)]
    photos: list[list[bool]] = [[] for _ in range(num_uavs)]
    for t in range(steps):
        for k in range(num_uavs):
            cell = (int(paths[k, t, 0]), int(paths[k, t, 1]))
            if cells[k] and cells[k][-1] == cell:
                continue  # stayed (finished, or an invalid move): not a new waypoint
            new = cell not in photographed
            photographed.add(cell)
            cells[k].append(cell)
            photos[k].append(new)
    return [
        (np.asarray(c, np.int64).reshape(-1, 2), np.asarray(p, bool))
        for c, p in zip(cells, photos, strict=True)
    ]


def _length_m(centres: np.ndarray) -> float:
    if len(centres) < 2:
        return 0.0
    return float(np.sum(np.linalg.norm(np.diff(centres, axis=0), axis=1)))


def plan_stats(
    grid: Grid,
    paths: np.ndarray,
    drones: DroneSpec | Sequence[DroneSpec],
    *,
    merge_straight: bool = True,
    photo_stop_s: float = DEFAULT_PHOTO_STOP_S,
) -> dict[str, Any]:
    """Per-UAV and swarm statistics of ``paths`` ``(num_uavs, T + 1, 2)``; JSON-serialisable.

    Per UAV: ``moves`` (cell changes), ``path_length_m``, ``cells_photographed`` (cells this UAV
    reached first), ``coverage_share`` (of the visitable cells), ``flight_time_s`` (length /
    speed + ``photo_stop_s`` x photos), ``fly_through_time_s`` (without the stops),
    ``waypoints`` (mission waypoints after merging, if ``merge_straight``). Swarm: the sums,
    ``cells_photographed`` (distinct cells), ``coverage_share`` and ``flight_time_s`` (the
    slowest UAV: they fly at once). Works on grids without geo-reference too (then metres are
    the grid's nominal cell size).
    """
    arr = _check_paths(grid, paths)
    specs = _check_drones(drones, arr.shape[0])
    stop = _check_stop(photo_stop_s)
    visitable = grid.num_visitable
    uavs = []
    for k, ((cells, photo), drone) in enumerate(zip(_uav_tracks(arr), specs, strict=True)):
        length = _length_m(_centres_m(grid, cells))
        shots = int(photo.sum())
        waypoints = len(straight_merge_indices(cells)) if merge_straight else len(cells)
        uavs.append(
            {
                "uav": k,
                "drone": drone.name,
                "height_m": float(drone.height_m),
                "speed_m_s": float(drone.speed_m_s),
                "moves": len(cells) - 1,
                "waypoints": waypoints,
                "path_length_m": length,
                "cells_photographed": shots,
                "coverage_share": shots / visitable,
                "flight_time_s": length / drone.speed_m_s + stop * shots,
                "fly_through_time_s": length / drone.speed_m_s,
            }
        )
    covered = {(int(r), int(c)) for r, c in arr.reshape(-1, 2)}
    swarm = {
        "num_uavs": len(uavs),
        "path_length_m": sum(u["path_length_m"] for u in uavs),
        "cells_photographed": len(covered),
        "visitable_cells": visitable,
        "coverage_share": len(covered) / visitable,
        "flight_time_s": max(u["flight_time_s"] for u in uavs),
        "total_flight_time_s": sum(u["flight_time_s"] for u in uavs),
        "waypoints": sum(u["waypoints"] for u in uavs),
    }
    return {
        "cell_size_m": [float(v) for v in grid.cell_size_m],
        "photo_stop_s": stop,
        "merge_straight": bool(merge_straight),
        "uavs": uavs,
        "swarm": swarm,
    }


# --------------------------------------------------------------------------------------------
# Geometry helpers


def _round(v: float) -> float:
    return round(float(v), _DIGITS)


def _field_lonlat(grid: Grid) -> Any:
    """The grid's flyable area (field - holes - no-fly) in lon/lat, or None if unknown."""
    if grid.field_m is None or grid.field_m.is_empty:
        return None
    tr = pyproj.Transformer.from_crs(str(grid.crs), "EPSG:4326", always_xy=True)

    def inv(xy: np.ndarray) -> np.ndarray:
        return np.column_stack(tr.transform(xy[:, 0], xy[:, 1]))

    return shapely.transform(grid.field_m, inv)


def _polygons(geom: Any) -> list[Any]:
    if geom is None:
        return []
    if geom.geom_type == "Polygon":
        return [geom]
    return [g for g in getattr(geom, "geoms", []) if g.geom_type == "Polygon"]


def _rfc7946(geom: Any) -> dict[str, Any]:
    """GeoJSON geometry dict with RFC 7946 winding (exterior counter-clockwise) and rounding."""
    if geom.geom_type == "Polygon":
        geom = orient(geom, sign=1.0)
    elif geom.geom_type == "MultiPolygon":
        geom = shapely.MultiPolygon([orient(g, sign=1.0) for g in geom.geoms])
    mapping = shapely.geometry.mapping(geom)
    return json.loads(json.dumps(mapping), parse_float=lambda s: _round(float(s)))


def _yaw_deg(grid: Grid) -> float:
    """Heading (degrees clockwise from north) of the grid's "up" axis (row - 1)."""
    return round((-grid.angle_deg) % 360.0, 6)


def _write_json(path: Path, obj: Any) -> None:
    path.write_text(json.dumps(obj, indent=2, allow_nan=False) + "\n", encoding="utf-8")


# --------------------------------------------------------------------------------------------
# One UAV's plan


class _UavPlan:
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
        params[4], params[5] = _round(params[4]), _round(params[5])
    return {"command": command, "frame": frame, "params": params}


def _geojson_uav(plan: _UavPlan, stats: dict[str, Any]) -> dict[str, Any]:
    features = []
    if len(plan.cells) >= 2:  # RFC 7946: a LineString has two or more positions
        features.append(
            {
                "type": "Feature",
                "geometry": {
                    "type": "LineString",
                    "coordinates": [[_round(lon), _round(lat)] for lon, lat in plan.lonlat],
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
                "geometry": {"type": "Point", "coordinates": [_round(lon), _round(lat)]},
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


def _geofence(grid: Grid) -> dict[str, Any]:
    polygons = []
    for poly in _polygons(_field_lonlat(grid)):
        rings = [(True, poly.exterior)] + [(False, ring) for ring in poly.interiors]
        for inclusion, ring in rings:
            # QGC wants clockwise points, [lat, lon], not closed.
            coords = np.asarray(ring.coords)[:-1]
            if shapely.LinearRing(coords).is_ccw:
                coords = coords[::-1]
            polygons.append(
                {
                    "inclusion": inclusion,
                    "polygon": [[_round(lat), _round(lon)] for lon, lat in coords],
                    "version": 1,
                }
            )
    return {"circles": [], "polygons": polygons, "version": 2}


def _qgc_plan(plan: _UavPlan, grid: Grid, photo_stop_s: float) -> dict[str, Any]:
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
            "plannedHomePosition": [_round(lat0), _round(lon0), 0.0],
            "vehicleType": MAV_TYPE_QUADROTOR,
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }


def _fmt(v: float) -> str:
    return repr(float(v)) if v != int(v) else str(int(v))


def _wpl(plan: _UavPlan, photo_stop_s: float) -> str:
    lon0, lat0 = plan.lonlat[0]
    home = [0, 1, MAV_FRAME_GLOBAL, MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, _round(lat0), _round(lon0)]
    lines = ["QGC WPL 110", "\t".join(_fmt(v) for v in [*home, 0, 1])]
    for n, item in enumerate(plan.mission_items(photo_stop_s), start=1):
        row = [n, 0, item["frame"], item["command"], *item["params"], 1]
        lines.append("\t".join(_fmt(v) for v in row))
    return "\n".join(lines) + "\n"


def _kml(plan: _UavPlan) -> bytes:
    ET.register_namespace("", KML_NS)

    def sub(parent: ET.Element, tag: str, text: str | None = None) -> ET.Element:
        el = ET.SubElement(parent, f"{{{KML_NS}}}{tag}")
        if text is not None:
            el.text = text
        return el

    alt = float(plan.drone.height_m)
    root = ET.Element(f"{{{KML_NS}}}kml")
    doc = sub(root, "Document")
    sub(doc, "name", f"jaxswarm UAV {plan.k}")
    sub(doc, "description", plan.note)
    style = sub(doc, "Style")
    style.set("id", "path")
    line_style = sub(style, "LineStyle")
    sub(line_style, "color", "ff0000ff")
    sub(line_style, "width", "3")
    coords = [f"{_round(lon)},{_round(lat)},{_fmt(alt)}" for lon, lat in plan.lonlat[plan.keep]]
    mark = sub(doc, "Placemark")
    sub(mark, "name", f"UAV {plan.k} path")
    sub(mark, "description", plan.note)
    sub(mark, "styleUrl", "#path")
    line = sub(mark, "LineString")
    sub(line, "altitudeMode", "relativeToGround")
    sub(line, "coordinates", " ".join(coords))
    for j, i in enumerate(plan.keep):
        point_mark = sub(doc, "Placemark")
        row, col = (int(v) for v in plan.cells[i])
        sub(point_mark, "name", f"WP {j + 1}")
        sub(point_mark, "description", f"cell (row {row}, col {col}); photo: {bool(plan.photo[i])}")
        point = sub(point_mark, "Point")
        sub(point, "altitudeMode", "relativeToGround")
        sub(point, "coordinates", coords[j])
    ET.indent(root)
    return ET.tostring(root, encoding="utf-8", xml_declaration=True)


# --------------------------------------------------------------------------------------------
# Swarm files


def _swarm_geojson(grid: Grid, plans: list[_UavPlan]) -> dict[str, Any]:
    features = []
    field = _field_lonlat(grid)
    if field is not None:
        features.append(
            {
                "type": "Feature",
                "geometry": _rfc7946(field),
                "properties": {"kind": "field", "source": grid.source},
            }
        )
    start = grid.start
    for n, poly in enumerate(grid.cell_polygons_lonlat()):
        row, col = divmod(n, grid.cols)
        features.append(
            {
                "type": "Feature",
                "geometry": _rfc7946(poly),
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
        coords = [[_round(lon), _round(lat)] for lon, lat in plan.lonlat]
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


def _swarm_png(path: Path, grid: Grid, plans: list[_UavPlan], stats: dict[str, Any]) -> None:

    corners = grid.cell_corners_m()  # (rows * cols, 4, 2)
    e0 = math.floor(corners[..., 0].min() / 10.0) * 10.0
    n0 = math.floor(corners[..., 1].min() / 10.0) * 10.0
    offset = np.array([e0, n0])
    span = corners.reshape(-1, 2).max(axis=0) - corners.reshape(-1, 2).min(axis=0)
    aspect = float(span[1] / max(span[0], 1e-9))
    width_in = 9.0
    height_in = float(np.clip(width_in * aspect * 0.85 + 1.2, 4.0, 12.0))
    fig = Figure(figsize=(width_in, height_in), dpi=120)
    ax = fig.subplots()

    flat = grid.visitable.reshape(-1)
    colours = np.where(flat[:, None], [[1.0, 1.0, 1.0]], [[0.72, 0.72, 0.72]])
    start_index = grid.start[0] * grid.cols + grid.start[1]
    colours[start_index] = [0.0, 0.0, 0.0]
    many = grid.rows * grid.cols > 2500
    cells = PolyCollection(
        corners - offset,
        facecolors=colours,
        edgecolors="none" if many else (0.55, 0.55, 0.55),
        linewidths=0.0 if many else 0.4,
        zorder=1,
    )
    ax.add_collection(cells)
    if grid.field_m is not None:
        for poly in _polygons(grid.field_m):
            for ring in [poly.exterior, *poly.interiors]:
                xy = np.asarray(ring.coords) - offset
                ax.plot(xy[:, 0], xy[:, 1], color="black", ls="--", lw=1.2, zorder=2)

    cmap = matplotlib.colormaps["tab10"]
    cell_min = min(grid.cell_size_m)
    handles = [
        Patch(facecolor="white", edgecolor="0.4", label="visitable"),
        Patch(facecolor="0.72", edgecolor="0.4", label="not visitable"),
        Patch(facecolor="black", label="start"),
        Line2D([], [], color="black", ls="--", lw=1.2, label="field boundary"),
    ]
    num = len(plans)
    for plan, uav in zip(plans, stats["uavs"], strict=True):
        colour = cmap(plan.k % 10)
        # Shift each UAV's line a little so overlapping paths stay visible.
        shift = (plan.k - (num - 1) / 2.0) * 0.12 * cell_min if num > 1 else 0.0
        xy = plan.centres_m - offset + shift
        ax.plot(xy[:, 0], xy[:, 1], "-", color=colour, lw=2.0, alpha=0.9, zorder=3)
        shots = plan.photo
        ax.plot(xy[shots, 0], xy[shots, 1], "o", color=colour, ms=3.0, zorder=4)
        ax.plot(xy[-1, 0], xy[-1, 1], "s", color=colour, ms=8, mec="black", zorder=5)
        label = (
            f"UAV {plan.k}: {uav['path_length_m']:.0f} m, {uav['cells_photographed']} cells, "
            f"{uav['flight_time_s'] / 60.0:.1f} min"
        )
        handles.append(Line2D([], [], color=colour, lw=2.0, marker="o", ms=3, label=label))
    handles.append(
        Line2D([], [], ls="none", marker="s", color="0.5", mec="black", ms=8, label="end")
    )
    swarm = stats["swarm"]
    ax.set_title(
        f"{num} UAV{'s' if num != 1 else ''}: coverage {100 * swarm['coverage_share']:.1f}% of "
        f"{swarm['visitable_cells']} cells ({grid.cell_size_m[0]:.2f} x "
        f"{grid.cell_size_m[1]:.2f} m), {grid.rows}x{grid.cols} grid"
    )
    ax.set_xlabel(f"easting (m) - {e0:.0f} m  [{grid.crs}]")
    ax.set_ylabel(f"northing (m) - {n0:.0f} m")
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.margins(0.02)
    ax.legend(
        handles=handles,
        loc="upper left",
        bbox_to_anchor=(1.01, 1.0),
        fontsize=8,
        frameon=False,
    )
    fig.savefig(path, bbox_inches="tight")


def _readme(stats: dict[str, Any], files: list[str], merge: bool, stop: float) -> str:
    how = (
        "merge_straight=True: straight runs of cells are merged into one flight leg (turns and "
        "endpoints kept). The UAV flies through the cells and the camera is triggered by "
        "distance at every cell centre (MAV_CMD_DO_SET_CAM_TRIGG_DIST, with one immediate "
        "photo at each waypoint). The per-cell photo positions are the GeoJSON points with "
        "photo=true."
        if merge
        else "merge_straight=False: one waypoint per cell; the UAV holds "
        f"{stop:g} s and takes a photo (MAV_CMD_IMAGE_START_CAPTURE) at every cell it is the "
        "first to reach."
    )
    swarm = stats["swarm"]
    return "\n".join(
        [
            "jaxswarm flight plans",
            "",
            "uavK.geojson    path (LineString) and one Point per cell (photo, waypoint flags)",
            "uavK.plan       QGroundControl plan (File > Open in Plan view); altitudes relative",
            "                to home, home = the start cell; the geofence is the flyable field",
            "uavK.waypoints  the same mission as QGC WPL 110 text (QGC, Mission Planner)",
            "uavK.kml        path and waypoints for Google Earth (relative to ground)",
            "swarm.geojson   field, every grid cell (visitable flag) and all paths",
            "swarm.png       the same as a picture (metres)",
            "",
            how,
            "",
            f"coverage {100 * swarm['coverage_share']:.1f}% of {swarm['visitable_cells']} cells; "
            f"swarm flight time {swarm['flight_time_s']:.0f} s (slowest UAV, {stop:g} s per photo "
            "stop); total path length "
            f"{swarm['path_length_m']:.0f} m.",
            "",
            "files: " + ", ".join(Path(f).name for f in files),
            "",
        ]
    )


def export_plans(
    grid: Grid,
    paths: np.ndarray,
    drones: DroneSpec | Sequence[DroneSpec],
    out_dir: str | Path,
    *,
    merge_straight: bool = True,
    photo_stop_s: float = DEFAULT_PHOTO_STOP_S,
) -> dict[str, Any]:
    """Write every flight-plan file for ``paths`` ``(num_uavs, T + 1, 2)`` into ``out_dir``.

    ``drones``: one ``DroneSpec`` for all UAVs or one per UAV (flight height, speed). Returns
    ``plan_stats(...)`` plus ``"files"`` (the written paths, as strings). Raises
    ``ExportError`` on bad input, including a grid without geo-reference (``square_grid``).
    """
    if not isinstance(grid, Grid):
        raise ExportError(f"grid must be a field.Grid, got {type(grid).__name__}")
    if not grid.georeferenced:
        raise ExportError(
            "grid has no geo-reference (square_grid): flight plans need a field; rasterise one "
            "with field.rasterise, or use plan_stats for the numbers only"
        )
    if not isinstance(merge_straight, bool):
        raise ExportError(f"merge_straight must be True or False, got {merge_straight!r}")
    stats = plan_stats(
        grid, paths, drones, merge_straight=merge_straight, photo_stop_s=photo_stop_s
    )
    arr = _check_paths(grid, paths)
    specs = _check_drones(drones, arr.shape[0])
    stop = stats["photo_stop_s"]
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ExportError(f"cannot create output folder {out}: {err.strerror or err}") from None
    plans = [
        _UavPlan(grid, k, cells, photo, drone, merge_straight)
        for k, ((cells, photo), drone) in enumerate(zip(_uav_tracks(arr), specs, strict=True))
    ]
    files: list[Path] = []
    for plan, uav in zip(plans, stats["uavs"], strict=True):
        base = out / f"uav{plan.k}"
        _write_json(base.with_suffix(".geojson"), _geojson_uav(plan, uav))
        _write_json(base.with_suffix(".plan"), _qgc_plan(plan, grid, stop))
        base.with_suffix(".waypoints").write_text(_wpl(plan, stop), encoding="utf-8")
        base.with_suffix(".kml").write_bytes(_kml(plan))
        files += [base.with_suffix(s) for s in (".geojson", ".plan", ".waypoints", ".kml")]
    _write_json(out / "swarm.geojson", _swarm_geojson(grid, plans))
    _swarm_png(out / "swarm.png", grid, plans, stats)
    files += [out / "swarm.geojson", out / "swarm.png", out / "README.txt"]
    names = [str(f) for f in files]
    (out / "README.txt").write_text(_readme(stats, names, merge_straight, stop), encoding="utf-8")
    return {**stats, "files": names}
