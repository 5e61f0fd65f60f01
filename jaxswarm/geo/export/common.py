"""What every plan format shares: input checks, per-UAV tracks, statistics, lon/lat geometry.

Photos. The step budget (``drone.step_budget``) assumes a stop over every newly covered cell. A
cell is photographed once, by the first UAV that reaches it (within a step, the lower UAV index;
the environment would reward both).

Statistics (``plan_stats``): path length = sum of the distances between consecutive cell centres
(metres); flight time = length / speed + ``photo_stop_s`` x photos (stop-and-shoot, as budgeted;
``fly_through_time_s`` drops the stops); coverage share = photographed cells / visitable cells.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyproj
import shapely
import shapely.geometry
from shapely.geometry.polygon import orient

from jaxswarm.geo.drone import DEFAULT_PHOTO_STOP_S, DroneSpec
from jaxswarm.geo.field import Grid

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


def check_paths(grid: Grid, paths: Any) -> np.ndarray:
    """``paths`` as (num_uavs, T + 1, 2) int64 cells, each inside the grid and visitable."""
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


def check_drones(drones: DroneSpec | Sequence[DroneSpec], num_uavs: int) -> list[DroneSpec]:
    """One ``DroneSpec`` per UAV: ``drones`` repeated, or checked to be one per UAV."""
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


def uav_tracks(paths: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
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
    arr = check_paths(grid, paths)
    specs = check_drones(drones, arr.shape[0])
    stop = _check_stop(photo_stop_s)
    visitable = grid.num_visitable
    uavs = []
    for k, ((cells, photo), drone) in enumerate(zip(uav_tracks(arr), specs, strict=True)):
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
# Geometry and number formatting


def round_deg(v: float) -> float:
    """A coordinate in decimal degrees rounded to ``_DIGITS`` places (about 1 mm)."""
    return round(float(v), _DIGITS)


def fmt_number(v: float) -> str:
    """A number as text: an integer without ``.0``, otherwise its shortest ``repr``."""
    return repr(float(v)) if v != int(v) else str(int(v))


def field_lonlat(grid: Grid) -> Any:
    """The grid's flyable area (field - holes - no-fly) in lon/lat, or None if unknown."""
    if grid.field_m is None or grid.field_m.is_empty:
        return None
    tr = pyproj.Transformer.from_crs(str(grid.crs), "EPSG:4326", always_xy=True)

    def inv(xy: np.ndarray) -> np.ndarray:
        return np.column_stack(tr.transform(xy[:, 0], xy[:, 1]))

    return shapely.transform(grid.field_m, inv)


def polygons(geom: Any) -> list[Any]:
    """The polygons of a (multi)polygon or geometry collection; [] for None."""
    if geom is None:
        return []
    if geom.geom_type == "Polygon":
        return [geom]
    return [g for g in getattr(geom, "geoms", []) if g.geom_type == "Polygon"]


def rfc7946(geom: Any) -> dict[str, Any]:
    """GeoJSON geometry dict with RFC 7946 winding (exterior counter-clockwise) and rounding."""
    if geom.geom_type == "Polygon":
        geom = orient(geom, sign=1.0)
    elif geom.geom_type == "MultiPolygon":
        geom = shapely.MultiPolygon([orient(g, sign=1.0) for g in geom.geoms])
    mapping = shapely.geometry.mapping(geom)
    return json.loads(json.dumps(mapping), parse_float=lambda s: round_deg(float(s)))


def write_json(path: Path, obj: Any) -> None:
    """``obj`` as indented JSON (no NaN) with a final newline."""
    path.write_text(json.dumps(obj, indent=2, allow_nan=False) + "\n", encoding="utf-8")
