"""The plan folder: every format's file per UAV, the swarm files and a README.txt naming them."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from jaxswarm.geo.drone import DEFAULT_PHOTO_STOP_S, DroneSpec
from jaxswarm.geo.export.common import (
    ExportError,
    check_drones,
    check_paths,
    plan_stats,
    uav_tracks,
    write_json,
)
from jaxswarm.geo.export.geojson import swarm_geojson, uav_geojson
from jaxswarm.geo.export.kml import kml_bytes
from jaxswarm.geo.export.mission import UavPlan
from jaxswarm.geo.export.qgc_plan import qgc_plan
from jaxswarm.geo.export.wpl import wpl_text
from jaxswarm.geo.field import Grid

# Draws the swarm picture into the given path: (path, grid, plans, plan_stats(...)) -> None.
# The plotting library stays out of geo/: the caller passes one (analysis.render.swarm_png).
SwarmRenderer = Callable[[Path, Grid, list[UavPlan], dict[str, Any]], None]


def _readme(
    stats: dict[str, Any], files: list[str], merge: bool, stop: float, picture: bool
) -> str:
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
    picture_line = ["swarm.png       the same as a picture (metres)"] if picture else []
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
            *picture_line,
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
    render: SwarmRenderer | None = None,
) -> dict[str, Any]:
    """Write every flight-plan file for ``paths`` ``(num_uavs, T + 1, 2)`` into ``out_dir``.

    ``drones``: one ``DroneSpec`` for all UAVs or one per UAV (flight height, speed).
    ``render``: draws ``swarm.png`` (``analysis.render.swarm_png``); without it the folder has
    no picture. Returns ``plan_stats(...)`` plus ``"files"`` (the written paths, as strings).
    Raises ``ExportError`` on bad input, including a grid without geo-reference
    (``square_grid``).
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
    arr = check_paths(grid, paths)
    specs = check_drones(drones, arr.shape[0])
    stop = stats["photo_stop_s"]
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ExportError(f"cannot create output folder {out}: {err.strerror or err}") from None
    plans = [
        UavPlan(grid, k, cells, photo, drone, merge_straight)
        for k, ((cells, photo), drone) in enumerate(zip(uav_tracks(arr), specs, strict=True))
    ]
    files: list[Path] = []
    for plan, uav in zip(plans, stats["uavs"], strict=True):
        base = out / f"uav{plan.k}"
        write_json(base.with_suffix(".geojson"), uav_geojson(plan, uav))
        write_json(base.with_suffix(".plan"), qgc_plan(plan, grid, stop))
        base.with_suffix(".waypoints").write_text(wpl_text(plan, stop), encoding="utf-8")
        base.with_suffix(".kml").write_bytes(kml_bytes(plan))
        files += [base.with_suffix(s) for s in (".geojson", ".plan", ".waypoints", ".kml")]
    write_json(out / "swarm.geojson", swarm_geojson(grid, plans))
    files.append(out / "swarm.geojson")
    if render is not None:
        render(out / "swarm.png", grid, plans, stats)
        files.append(out / "swarm.png")
    files.append(out / "README.txt")
    names = [str(f) for f in files]
    readme = _readme(stats, names, merge_straight, stop, picture=render is not None)
    (out / "README.txt").write_text(readme, encoding="utf-8")
    return {**stats, "files": names}
