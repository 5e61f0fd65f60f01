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
    field_options,
    print_field_flight,
)
from jaxswarm.config import ConfigError, flatten_sections, read_toml
from jaxswarm.env.tasks import counting_bound
from jaxswarm.evaluate.coverage import format_table, judge_run
from jaxswarm.geo.field import parse_map
from jaxswarm.pqn_config import PQNConfig, pqn_config_from_dict
from jaxswarm.runtime import devices as dist
from jaxswarm.runtime.families import FAMILIES
from jaxswarm.runtime.fields import field_task, fly_field
from jaxswarm.runtime.pqn_training import eval_progress, pqn_summary, run_pqn
from jaxswarm.runtime.tasks import require_cells_to_cover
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
    if learner not in FAMILIES:
        names = " or ".join(FAMILIES)
        raise UserError(f"--config {config}: algorithm must be {names}, got {learner!r}")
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
    task = None if fld is None else field_task(cfg, fld, args.uavs)
    if task is not None:  # flying it after training would be moot: say so before
        require_cells_to_cover(task.grid, str(fld.path))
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
    _print_judged(cfg, result, rows, summary)
    recipe: dict[str, Any] = {"kind": "pqn", "tasks": names}
    if task is not None:
        flight = fly_field(cfg, result.networks, task, out)
        print_field_flight(flight)
        summary["field"], recipe = flight.record(), task.recipe()
    write_pqn_run(out, cfg, result, finite_or_none(summary), recipe)
    print(f"run folder: {out}")
    return 0


def _print_judged(cfg: PQNConfig, result, rows: list[dict], summary: dict[str, Any]) -> None:
    """The greedy table of the run (each seed's kept network with keep = "best") and speed."""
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


def _counting_bounds(tasks) -> np.ndarray:
    return np.asarray(jax.vmap(counting_bound)(tasks))
