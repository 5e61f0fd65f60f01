"""A trained pqn run flies a real field (host only): the field as a task, every seed's greedy
flight judged beside the baselines, and the best flight's plans.

``field_task`` rasterises the field before any training starts, so that a field the network
cannot fly is refused first; ``fly_field`` flies it and writes the flight plans. The commands
(``jaxswarm-train --config pqn --field``, ``jaxswarm-fly``) print what it returns.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from jaxswarm.env import env
from jaxswarm.evaluate.coverage import baselines, judge
from jaxswarm.geo import drone
from jaxswarm.geo.field import Grid
from jaxswarm.pqn_config import PQNConfig
from jaxswarm.runtime.plans import PLANS_DIR, write_plans
from jaxswarm.runtime.pqn_training import best_flight, fly
from jaxswarm.runtime.tasks import FieldOptions, field_grid


@dataclass(frozen=True)
class FieldTask:
    """A field rasterised for a pqn network: its grid, drones, environment and battery
    budget (steps), and the photo stop (seconds per cell) the budget assumed."""

    options: FieldOptions
    grid: Grid
    drones: tuple[drone.DroneSpec, ...]
    params: env.EnvParams
    budget: drone.BudgetDerivation
    photo_stop_s: float

    @property
    def num_uavs(self) -> int:
        return int(self.params.num_uavs)

    def recipe(self) -> dict[str, Any]:
        """How to rebuild the grid (``task.json``'s ``field`` recipe)."""
        fld = self.options
        return {
            "kind": "field",
            "field": str(Path(fld.path).resolve()),
            "drones": str(Path(fld.drones).resolve()) if fld.drones else None,
            "shape": None,
            "cell_size": fld.cell_size,
            "rotated": bool(fld.rotated),
            "overlap": list(fld.overlap),
            "photo_stop_s": self.photo_stop_s,
        }


def field_task(cfg: PQNConfig, fld: FieldOptions, uavs: int | None) -> FieldTask:
    """The field of ``fld`` for ``uavs`` UAVs (None: one per drone spec, else the config's),
    refused with a one-line ``ValueError`` where the network of ``cfg`` cannot fly it."""
    grid, drones = field_grid(fld)
    k = uavs or (len(drones) if len(drones) > 1 else cfg.num_uavs)
    if len(drones) not in (1, k):
        raise ValueError(f"{len(drones)} drones given for {k} UAVs: give one spec or one per UAV")
    if k > cfg.max_uavs:
        raise ValueError(
            f"{k} UAVs: the pqn network was built for at most max_uavs = {cfg.max_uavs}"
        )
    if cfg.view == "full" and (grid.rows > cfg.rows or grid.cols > cfg.cols):
        raise ValueError(
            f"the field's {grid.rows}x{grid.cols} grid exceeds the {cfg.rows}x{cfg.cols} training "
            'canvas of view = "full": train with view = "crop+pooled" (e.g. --set '
            "view=crop+pooled) or on a larger canvas"
        )
    stop = drone.DEFAULT_PHOTO_STOP_S if fld.photo_stop_s is None else fld.photo_stop_s
    budget = drone.step_budget(drones, grid.cell_size_m, photo_stop_s=stop)
    params = env.make_params(grid.visitable, grid.start, k, budget.max_steps)
    return FieldTask(fld, grid, drones, params, budget, stop)


@dataclass(frozen=True)
class FieldFlight:
    """Every seed's greedy flight of a field: ``row`` the judged row (``format_table``), the
    best seed and its flight (``pqn.greedy_plan``'s record), and the statistics of the flight
    plans written into ``plans_dir``."""

    row: dict[str, Any]
    seed: int
    best: dict[str, Any]
    plans: dict[str, Any]
    plans_dir: Path
    budget_steps: int

    @property
    def rescue(self) -> bool:
        return bool(self.row["loop_rescue"])

    @property
    def title(self) -> str:
        rescue = " with the loop rescue" if self.rescue else ""
        return (
            f"the field, flown greedily by each seed's network{rescue} "
            f"(battery budget {self.budget_steps} steps)"
        )

    def record(self) -> dict[str, Any]:
        """The row, the best seed and its plans' statistics (``summary.json``'s ``field``)."""
        return {**self.row, "seed": self.seed, "flight_plans": self.plans}


def fly_field(
    cfg: PQNConfig, networks: dict, task: FieldTask, out: Path, rescue: bool = False
) -> FieldFlight:
    """Every seed's network (leaves with a leading seed axis) flies ``task`` greedily, with
    the loop rescue if ``rescue``; the best flight's plans go into ``out/plans``."""
    params = task.params
    flights = fly(cfg, networks, params, rescue)
    seed = best_flight(flights)
    spans = np.array([f["steps"] for f in flights])
    done = np.array([f["finished"] for f in flights])
    base = baselines(task.grid.visitable, np.asarray(params.start), int(params.max_steps))
    row = {"task": "field", **judge(spans, done, base)}
    row["coverage_mean"] = float(np.mean([f["coverage"] for f in flights]))
    row["loop_rescue"] = rescue
    row["rescued_steps"] = [f["rescued"] for f in flights]
    best = flights[seed]
    paths = np.swapaxes(best["positions"], 0, 1)  # (k, steps + 1, 2)
    stats = write_plans(out, task.grid, paths, tuple(task.drones), task.photo_stop_s)
    return FieldFlight(row, seed, best, stats, out / PLANS_DIR, int(params.max_steps))
