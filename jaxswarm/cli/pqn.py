"""``jaxswarm-train --config pqn``: the vectorised Q(lambda) learner on UAV-centred views.

Trains S seeds at once with a progress bar of the greedy makespan, prints the greedy summary
beside the lower bound, the classic planner and the random walk, writes a run folder, and with
``--field`` flies the field with every seed's network and writes the best flight's plans.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any

import jax
import numpy as np
from tqdm import tqdm

from jaxswarm.agents.pqn import pqn
from jaxswarm.cli.common import (
    UserError,
    checkpointing_of,
    config_path,
    export_run,
    field_options,
)
from jaxswarm.config import ConfigError, flatten_sections, read_toml
from jaxswarm.env import env
from jaxswarm.env.tasks import counting_bound
from jaxswarm.evaluate.coverage import baselines, format_table, judge, judge_run
from jaxswarm.geo import drone
from jaxswarm.geo.field import parse_map
from jaxswarm.pqn_config import PQNConfig, pqn_config_from_dict
from jaxswarm.runtime import devices as dist
from jaxswarm.runtime.pqn_training import best_flight, eval_progress, fly, pqn_summary, run_pqn
from jaxswarm.runtime.tasks import FieldOptions, field_grid, require_cells_to_cover
from jaxswarm.runtime.training import ResumeError
from jaxswarm.store.pqn_runs import LEARNER_KEY, finite_or_none, write_pqn_run

# flags of jaxswarm-train that mean nothing to this learner: refused with one line (it counts
# --agent-steps, plays one evaluation block per call and vmaps all of a device's seeds at once)
PAPER_ONLY = ("controller", "episodes", "max_steps", "chunk", "seed_block")


def learner_of(config: str | None) -> str:
    """Which learner family a ``--config`` names: its ``algorithm`` key (default paper)."""
    if config is None:
        return "paper"
    data = read_toml(config_path(config), "config", UserError)
    learner = data.get(LEARNER_KEY, "paper")
    if learner not in ("paper", "pqn"):
        raise UserError(f"--config {config}: algorithm must be paper or pqn, got {learner!r}")
    return learner


def resolve_pqn_config(args: argparse.Namespace) -> PQNConfig:
    """The PQN config file, then ``--map``/``--uavs``/``--seeds``/``--seed``/``--agent-steps``
    and ``--set KEY=VALUE`` overrides."""
    for flag in PAPER_ONLY:
        value = getattr(args, flag, None)
        if value not in (None, False):
            raise UserError(
                f"--{flag.replace('_', '-')} is a paper-learner flag: not for --config pqn"
            )
    data = flatten_sections(read_toml(config_path(args.config), "config", UserError))
    data.pop(LEARNER_KEY, None)
    overrides: dict[str, Any] = dict(args.set or {})  # --set first, then the named flags
    if args.map is not None:
        if args.field is not None:
            raise UserError("--map and --field: give one (a pqn run flies a field after training)")
        overrides["rows"], overrides["cols"] = parse_map(args.map)
        overrides.setdefault("task", "fixed")
    for flag, key in (
        ("uavs", "num_uavs"),
        ("seeds", "seeds"),
        ("seed", "seed"),
        ("agent_steps", "total_agent_steps"),
    ):
        if getattr(args, flag) is not None:
            overrides[key] = getattr(args, flag)
    if overrides.get("num_uavs", 0) > data.get("max_uavs", PQNConfig.max_uavs):
        overrides.setdefault("max_uavs", overrides["num_uavs"])
    try:
        return pqn_config_from_dict({**data, **overrides})
    except ConfigError as error:
        raise UserError(f"--config {args.config}: {error}") from None
    except TypeError as error:  # dataclasses.replace on a bad key type
        raise UserError(f"--config {args.config}: {error}") from None


def pqn_main(args: argparse.Namespace, out: Path) -> int:
    cfg = resolve_pqn_config(args)
    fld = field_options(args, None)
    field_task = None if fld is None else field_task_of(cfg, fld, args.uavs)
    if field_task is not None:  # flying it after training would be moot: say so before
        require_cells_to_cover(field_task["grid"], str(fld.path))
    names, _ = pqn.eval_tasks(cfg)
    what = (
        f"{cfg.rows}x{cfg.cols} map, {cfg.num_uavs} UAV(s)"
        if cfg.task == "fixed"
        else f"maps sampled on a {cfg.rows}x{cfg.cols} canvas, 1-{cfg.max_uavs} UAVs"
    )
    updates = cfg.num_evals * cfg.updates_per_eval  # whole evaluation blocks: what runs
    per_seed = round(updates * cfg.num_envs * cfg.rollout_length * cfg.mean_uavs)
    print(
        f"jaxswarm-train (pqn): {what}; {cfg.seeds} seeds x {updates} updates of "
        f"{cfg.num_envs} envs x {cfg.rollout_length} steps (~{per_seed:,} agent-steps per "
        f"seed); greedy evaluation every {cfg.updates_per_eval} updates on {len(names)} task(s)"
    )
    quiet = args.quiet or jax.process_index() != 0
    local = dist.process_seed_slice(cfg.seeds)
    total = (local.stop - local.start) * cfg.num_evals  # evaluation blocks of this process
    bar = None if quiet else tqdm(total=total, unit="block", desc="training", file=sys.stderr)

    def on_chunk(loop) -> None:
        seen = eval_progress(loop)
        if bar is None or seen is None:
            return
        spans = np.where(seen.finished, seen.makespan, np.inf)[:, 0]  # the first eval task
        median = np.median(spans)
        shown = "unfinished" if math.isinf(median) else f"{median:.0f}"
        bar.set_postfix_str(
            f"eval {seen.index}: {names[0]} greedy makespan {shown} (bound {bounds[0]}), "
            f"finished {np.mean(seen.finished[:, 0]):.0%}, {seen.agent_steps:,} agent-steps/seed"
        )
        bar.update(seen.blocks - bar.n)

    _, tasks = pqn.eval_tasks(cfg)
    bounds = [int(b) for b in np.asarray(_counting_bounds(tasks))]
    checkpointing = checkpointing_of(args, out)
    t0 = time.perf_counter()
    log = print if bar is None else bar.write
    try:
        result = run_pqn(
            cfg,
            on_chunk=on_chunk,
            checkpointing=checkpointing,
            log=log,
            devices=args.devices or 1,
            seed_chunk=args.seed_chunk,
        )
    except ResumeError as error:
        raise UserError(str(error)) from None
    finally:
        if bar is not None:
            bar.close()
    if jax.process_index() != 0:  # process 0 writes the run folder for everyone
        return 0
    rows = judge_run(cfg, result.metrics.eval, result.names, result.kept_eval)
    summary = pqn_summary(cfg, result, rows, time.perf_counter() - t0)
    summary["task"] = what
    title = f"greedy evaluation after training ({cfg.seeds} seeds)"
    if result.kept is not None:
        title = (
            f"greedy evaluation of each seed's best-evaluated network ({cfg.seeds} seeds, "
            f"evaluations {', '.join(str(int(e)) for e in result.kept_eval)} of {cfg.num_evals})"
        )
    print(format_table(rows, title))
    print(
        f"compile {result.compile_s:.1f} s, run {result.run_s:.1f} s, "
        f"{summary['agent_steps_per_s']:,.0f} agent-steps/s (all seeds)"
    )
    recipe: dict[str, Any] = {"kind": "pqn", "tasks": names}
    if field_task is not None:
        summary["field"], recipe = fly_field(cfg, result.networks, field_task, out)
    write_pqn_run(out, cfg, result, finite_or_none(summary), recipe)
    print(f"run folder: {out}")
    return 0


def _counting_bounds(tasks) -> np.ndarray:
    return np.asarray(jax.vmap(counting_bound)(tasks))


def field_task_of(cfg: PQNConfig, fld: FieldOptions, uavs: int | None) -> dict[str, Any]:
    """The field's grid, drones and battery budget (rasterised before any training starts)."""
    grid, drones = field_grid(fld)
    k = uavs or (len(drones) if len(drones) > 1 else cfg.num_uavs)
    if len(drones) not in (1, k):
        raise UserError(f"{len(drones)} drones given for {k} UAVs: give one spec or one per UAV")
    if k > cfg.max_uavs:
        raise UserError(
            f"{k} UAVs: the pqn network was built for at most max_uavs = {cfg.max_uavs}"
        )
    if cfg.view == "full" and (grid.rows > cfg.rows or grid.cols > cfg.cols):
        raise UserError(
            f"the field's {grid.rows}x{grid.cols} grid exceeds the {cfg.rows}x{cfg.cols} training "
            'canvas of view = "full": train with view = "crop+pooled" (e.g. --set '
            "view=crop+pooled) or on a larger canvas"
        )
    stop = drone.DEFAULT_PHOTO_STOP_S if fld.photo_stop_s is None else fld.photo_stop_s
    budget = drone.step_budget(drones, grid.cell_size_m, photo_stop_s=stop)
    params = env.make_params(grid.visitable, grid.start, k, budget.max_steps)
    return {
        "options": fld,
        "grid": grid,
        "drones": drones,
        "params": params,
        "budget": budget,
        "photo_stop_s": stop,
    }


def fly_field(
    cfg: PQNConfig, networks: dict, task: dict[str, Any], out: Path, rescue: bool = False
):
    grid, params = task["grid"], task["params"]
    flights = fly(cfg, networks, params, rescue)
    seed = best_flight(flights)
    spans = np.array([f["steps"] for f in flights])
    done = np.array([f["finished"] for f in flights])
    base = baselines(grid.visitable, np.asarray(params.start), int(params.max_steps))
    row = {"task": "field", **judge(spans, done, base)}
    row["coverage_mean"] = float(np.mean([f["coverage"] for f in flights]))
    row["loop_rescue"] = rescue
    row["rescued_steps"] = [f["rescued"] for f in flights]
    print(
        format_table(
            [row],
            f"the field, flown greedily by each seed's network"
            f"{' with the loop rescue' if rescue else ''} "
            f"(battery budget {int(params.max_steps)} steps)",
        )
    )
    best = flights[seed]
    rescued = f", {best['rescued']} of them by the loop rescue" if rescue else ""
    print(
        f"best flight: seed {seed}, {best['steps']} steps{rescued}, coverage "
        f"{best['coverage']:.1%}"
        f"{'' if best['finished'] else ' (did not finish within the battery budget)'}"
    )
    if rescue:
        print(f"loop rescue steps per seed: {row['rescued_steps']}")
    paths = np.swapaxes(best["positions"], 0, 1)  # (k, steps + 1, 2)
    stats = export_run(out, grid, paths, tuple(task["drones"]), task["photo_stop_s"])
    fld = task["options"]
    recipe = {
        "kind": "field",
        "field": str(Path(fld.path).resolve()),
        "drones": str(Path(fld.drones).resolve()) if fld.drones else None,
        "shape": None,
        "cell_size": fld.cell_size,
        "rotated": bool(fld.rotated),
        "overlap": list(fld.overlap),
        "photo_stop_s": task["photo_stop_s"],
    }
    return {**row, "seed": seed, "flight_plans": stats}, recipe
