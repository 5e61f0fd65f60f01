"""The swarm picture of a flight-plan folder, ``swarm.png`` (matplotlib Agg, host only).

Paper Fig. 1c style: visitable cells white, others grey, start black, one colour per UAV, axes
in metres. ``export_plans(..., render=swarm_png)`` calls it; geo/ imports no plotting library.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from jaxswarm.geo.export import UavPlan
from jaxswarm.geo.export.common import polygons
from jaxswarm.geo.field import Grid


def swarm_png(path: Path, grid: Grid, plans: list[UavPlan], stats: dict[str, Any]) -> None:
    """Draw ``grid`` and every plan's path into the PNG ``path``; ``stats``: ``plan_stats(...)``."""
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
        for poly in polygons(grid.field_m):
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
