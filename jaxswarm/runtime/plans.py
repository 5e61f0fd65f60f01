"""Flight plans of a run (host only): the paths of a grid's UAVs written as plan files.

``write_plans`` is the one export every command uses (``jaxswarm-train``, ``-plan``,
``-export``, ``-fly``); ``format_plan_stats`` is its per-UAV table, for the commands to print.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from jaxswarm.analysis.render import swarm_png
from jaxswarm.geo.drone import DEFAULT_PHOTO_STOP_S, DroneSpec
from jaxswarm.geo.export import export_plans
from jaxswarm.geo.field import Grid

PLANS_DIR = "plans"  # a run folder's flight plans: out/plans


def write_plans(
    out: Path,
    grid: Grid,
    paths: np.ndarray,
    drones: tuple[DroneSpec, ...],
    photo_stop_s: float | None = None,
) -> dict[str, Any]:
    """Flight plans of ``paths`` ``(num_uavs, T + 1, 2)`` (row, col cells) into ``out/plans``:
    one drone spec for all UAVs or one per UAV; ``photo_stop_s`` seconds per cell (None: the
    default). Returns the plan statistics (``geo.export.plan_stats``) without the file list."""
    k = paths.shape[0]
    per_uav = list(drones) if len(drones) == k else [drones[0]] * k
    stop = DEFAULT_PHOTO_STOP_S if photo_stop_s is None else photo_stop_s
    stats = export_plans(grid, paths, per_uav, out / PLANS_DIR, photo_stop_s=stop, render=swarm_png)
    return {key: value for key, value in stats.items() if key != "files"}


def format_plan_stats(stats: dict[str, Any]) -> str:
    """The per-UAV lines of ``write_plans``'s statistics (metres, seconds, cells) and the
    swarm's coverage and longest flight."""
    lines = ["flight plan: uav  length_m  flight_time_s  cells_photographed"]
    for uav in stats.get("uavs", []):
        lines.append(
            f"             {uav['uav']:>3}  {uav['path_length_m']:>8.1f}  "
            f"{uav['flight_time_s']:>13.1f}  {uav['cells_photographed']:>18}"
        )
    swarm = stats.get("swarm", {})
    if swarm:
        lines.append(
            f"swarm: coverage {100 * swarm.get('coverage_share', float('nan')):.1f}%, "
            f"longest flight {swarm.get('flight_time_s', float('nan')):.1f} s"
        )
    return "\n".join(lines)
