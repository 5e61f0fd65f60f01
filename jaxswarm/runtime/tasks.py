"""What a run covers (host only): the paper's square maps, or a real field rasterised for drones.

A ``RunTask`` bundles the environment parameters the jitted core trains on with what the host needs
around them: the grid (for flight plans and figures), the drones, how the step budget was chosen
and a ``recipe`` that rebuilds the grid (``task.json`` of a run folder; ``jaxswarm-export``).
"""

from __future__ import annotations

import sys
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from jaxswarm.config import TrainConfig
from jaxswarm.env import env
from jaxswarm.geo import drone, field


@dataclass(frozen=True)
class RunTask:
    """What to cover: the environment parameters plus, for a real field, its grid and drones."""

    env_params: env.EnvParams
    grid: field.Grid  # square_grid for the paper's maps
    drones: tuple[drone.DroneSpec, ...]  # possibly empty
    budget_note: str  # how the step budget was chosen
    description: str
    recipe: dict[str, Any]  # how to rebuild the grid (task.json; jaxswarm-export uses it)


@dataclass(frozen=True)
class FieldOptions:
    """How to rasterise a field file (the ``--field`` flags of ``jaxswarm-train``/``-plan``)."""

    path: str | Path  # GeoJSON, WKT or the original data.json
    drones: str | Path | None = None  # drone specs; None: the field's own, else the packaged
    shape: tuple[int, int] | None = None  # a fixed grid shape instead of a cell size
    cell_size: float | None = None  # metres; None: the drones' camera footprint
    rotated: bool = False  # grid on the minimum rotated rectangle
    overlap: tuple[float, float] = (0.0, 0.0)  # photo overlap (forward, side), [0, 1)
    photo_stop_s: float | None = None  # None: drone.DEFAULT_PHOTO_STOP_S
    num_uavs_given: bool = False  # False: one UAV per drone spec of a multi-drone file


class NothingToCover(ValueError):
    """A task covered at reset (its only visitable cell is the start): nothing to learn."""


def require_cells_to_cover(grid: field.Grid, what: str) -> None:
    """Raise ``NothingToCover`` (one line naming ``what`` and the fix) when the start is the only
    visitable cell of ``grid``: every episode would be over at step 0, so training is moot.
    Planning and flying such a grid are well defined (makespan 0 = the bound 0)."""
    if grid.num_visitable > 1:
        return
    if grid.source == "square":
        fix = "give a map of at least 2 cells, e.g. --map 1x2"
        where = f"{what}: the only cell is the start {grid.start}"
    else:
        size = f"{grid.cell_size_m[0]:.2f} x {grid.cell_size_m[1]:.2f} m"
        dropped = (
            f", {grid.dropped_cells} cells not 4-connected to it were dropped"
            if grid.dropped_cells
            else ""
        )
        where = (
            f"field {Path(what).name}: the only visitable cell of its {grid.rows}x{grid.cols} grid "
            f"of {size} cells is the start {grid.start}{dropped}"
        )
        fix = (
            "join the field's parts to the start's (or use smaller cells, --cell-size)"
            if grid.dropped_cells
            else "use smaller cells (--cell-size) or a larger field"
        )
    raise NothingToCover(f"{where}: nothing to cover, so nothing to train; {fix}")


def square_task(cfg: TrainConfig) -> RunTask:
    """The paper's map of the config: all cells visitable, every UAV starts at (0, 0)."""
    grid = field.square_grid(cfg.rows, cfg.cols)
    require_cells_to_cover(grid, f"{cfg.rows}x{cfg.cols} map")
    params = env.make_params(grid.visitable, grid.start, cfg.num_uavs, cfg.step_budget)
    note = (
        f"--max-steps {cfg.max_steps}"
        if cfg.max_steps is not None
        else f"ceil({cfg.agent_step_budget} agent-steps / {cfg.num_uavs} UAVs) "
        "(the original's 30-minute wall-clock cap; see config.py)"
    )
    text = f"{cfg.rows}x{cfg.cols} map, {cfg.num_uavs} UAV(s), {cfg.controller}"
    recipe = {"kind": "square", "rows": cfg.rows, "cols": cfg.cols}
    return RunTask(params, grid, (), note, text, recipe)


def build_task(
    cfg: TrainConfig,
    fld: FieldOptions | None = None,
    prepared: tuple[field.Grid, tuple[drone.DroneSpec, ...]] | None = None,
) -> tuple[TrainConfig, RunTask]:
    """The square map of the config, or a real field rasterised from the drones' footprint.

    A field sets the config's grid shape, its UAV count (one per drone spec, unless given) and
    its step budget (from battery and speed, unless ``max_steps`` is set): the returned config
    says what was trained. ``prepared``: the field's ``field_grid(fld)``, if already made.
    """
    if fld is None:
        return cfg, square_task(cfg)
    grid, drones = field_grid(fld) if prepared is None else prepared
    require_cells_to_cover(grid, str(fld.path))
    if not fld.num_uavs_given and len(drones) > 1:
        cfg = cfg.replace(num_uavs=len(drones))
    if len(drones) not in (1, cfg.num_uavs):
        raise ValueError(
            f"{len(drones)} drones given for {cfg.num_uavs} UAVs: give one spec or one per UAV"
        )
    photo_stop = drone.DEFAULT_PHOTO_STOP_S if fld.photo_stop_s is None else fld.photo_stop_s
    derivation = drone.step_budget(drones, grid.cell_size_m, photo_stop_s=photo_stop)
    if cfg.max_steps is None:
        cfg = cfg.replace(max_steps=derivation.max_steps)
        note = "battery: " + derivation.explain().replace("\n", "; ")
    else:
        note = f"--max-steps {cfg.max_steps} (battery would allow {derivation.max_steps})"
    cfg = cfg.replace(rows=grid.rows, cols=grid.cols)
    params = env.make_params(grid.visitable, grid.start, cfg.num_uavs, cfg.step_budget)
    text = (
        f"field {Path(fld.path).name}: {grid.rows}x{grid.cols} grid of "
        f"{grid.cell_size_m[0]:.2f} x {grid.cell_size_m[1]:.2f} m cells, "
        f"{grid.num_visitable} visitable, {cfg.num_uavs} UAV(s), {cfg.controller}"
    )
    recipe = {
        "kind": "field",
        "field": str(Path(fld.path).resolve()),
        "drones": str(Path(fld.drones).resolve()) if fld.drones else None,
        "shape": list(fld.shape) if fld.shape else None,
        "cell_size": fld.cell_size,
        "rotated": bool(fld.rotated),
        "overlap": list(fld.overlap),
        "photo_stop_s": photo_stop,
    }
    return cfg, RunTask(params, grid, tuple(drones), note, text, recipe)


def field_options(recipe: dict[str, Any]) -> FieldOptions:
    """The options that rebuild a run's grid from its ``task.json`` recipe."""
    return FieldOptions(
        path=recipe["field"],
        drones=recipe["drones"],
        shape=tuple(recipe["shape"]) if recipe["shape"] else None,
        cell_size=recipe["cell_size"],
        rotated=recipe["rotated"],
        overlap=tuple(recipe.get("overlap", (0.0, 0.0))),
        photo_stop_s=recipe.get("photo_stop_s"),
        num_uavs_given=True,
    )


def field_grid(fld: FieldOptions) -> tuple[field.Grid, tuple[drone.DroneSpec, ...]]:
    """Rasterise a field file for its drones; prints the rasteriser's warnings."""
    spec = field.load_field(fld.path)
    if fld.drones is not None:
        drones = drone.load_drones(fld.drones)
    elif spec.drones:
        drones = drone.drones_from_dicts(spec.drones)
    else:  # no drones named: one spec for every UAV, the packaged swarm's smallest footprint
        fleet = drone.default_drones()
        drones = (fleet[drone.smallest_footprint_index(fleet)],)
    sizing: dict[str, Any]
    if fld.shape:
        sizing = {"shape": tuple(fld.shape)}
    elif fld.cell_size is not None:
        sizing = {"cell_size_m": fld.cell_size}
    else:
        sizing = {"cell_size_m": drone.swarm_cell_size_m(drones, *fld.overlap)}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", field.FieldWarning)
        grid = field.rasterise(spec, rotated=fld.rotated, **sizing)
    for warning in caught:
        print(f"warning: {warning.message}", file=sys.stderr)
    return grid, tuple(drones)
