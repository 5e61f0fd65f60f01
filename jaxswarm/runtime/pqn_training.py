"""The PQN learner's run path (host only): train S seeds, judge them greedily beside the
baselines, write the run folder, fly a field.

``run_pqn`` plays the learner's stages (``learners.pqn_stages``) with the one runner
(``training.run_learner``: devices, seed chunks, processes, checkpoints and resumes), one
evaluation block per compiled call; each seed's metrics travel in its state, so the host reads
the greedy evaluations for the progress bar between calls (``eval_progress``). ``judge_run``
sets the last evaluation of every eval task beside the lower bound, the classic planner and the
random walk on the same task.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import jax
import numpy as np
from flax import serialization

from jaxswarm.core import env, pqn
from jaxswarm.pqn_config import PQNConfig
from jaxswarm.runtime import devices as dist
from jaxswarm.runtime.files import atomic_write_bytes, atomic_write_text
from jaxswarm.runtime.learners import pqn_stages
from jaxswarm.runtime.runs import config_to_toml
from jaxswarm.runtime.training import Checkpointing, layout_of, run_learner

LEARNING_CURVE = "learning_curve.csv"
LEARNER_KEY = "algorithm"  # the first key of a config file: which learner family reads it


@dataclass(frozen=True)
class PQNResult:
    """All seeds' final state and metrics (host arrays with a leading (seeds,) axis)."""

    state: pqn.TrainState
    metrics: pqn.Metrics  # eval leaves (S, num_evals, tasks); train leaves (S, evals, updates)
    names: list[str]  # the eval tasks
    compile_s: float
    run_s: float  # includes the sessions before a resume
    resumed_from_chunk: int | None = None  # the evaluation block a resume started at
    kept: pqn.KeptNet | None = None  # keep = "best": each seed's best-evaluated network
    devices: int = 1  # devices the seeds were split over
    seed_block: int | None = None  # seeds vmapped together on a device

    @property
    def agent_steps(self) -> int:
        return int(np.asarray(self.state.agent_steps).sum())

    @property
    def networks(self) -> dict:
        """The networks the run keeps (leaves with a leading seed axis): the last ones, or with
        ``keep = "best"`` each seed's best-evaluated one."""
        return self.state.params if self.kept is None else self.kept.params

    @property
    def kept_eval(self) -> np.ndarray:
        """(S,) int: per seed, the evaluation whose network the run keeps."""
        if self.kept is None:
            seeds, evals = self.metrics.eval.makespan.shape[:2]
            return np.full(seeds, evals - 1)
        return np.asarray(self.kept.eval)


PARAMS = "params.msgpack"  # the networks a run keeps
LAST_PARAMS = "params-last.msgpack"  # keep = "best": the last networks as well


def run_pqn(
    cfg: PQNConfig,
    on_chunk: Callable[[dist.LoopState], None] | None = None,
    checkpointing: Checkpointing | None = None,
    log: Callable[[str], None] = print,
    *,
    devices: int | None = None,
    seed_chunk: int | None = None,
) -> PQNResult:
    """Train ``cfg.seeds`` seeds (keys ``split(key(cfg.seed), seeds)``) with the one runner
    (``training.run_learner``): one evaluation block per compiled call, the seeds of a device
    as one ``vmap``, over ``devices`` devices in groups of ``seed_chunk``, with checkpoints and
    resumes between calls (``Checkpointing``; a resumed run gives the numbers of an
    uninterrupted one bit for bit). ``on_chunk(loop)`` after every block: ``eval_progress``
    reads the latest greedy evaluation from it. Every process returns all seeds.
    """
    names, _ = pqn.eval_tasks(cfg)
    layout = layout_of(cfg.seed, cfg.seeds, devices, seed_chunk)
    played = run_learner(
        lambda: pqn_stages(cfg),
        layout,
        {"learner": "pqn", "config": cfg.to_dict(), "recipe": {"kind": "pqn", "tasks": names}},
        seeds=cfg.seeds,
        seed_chunk=seed_chunk,
        checkpointing=checkpointing,
        on_chunk=on_chunk,
        log=log,
    )
    jax.effects_barrier()
    seeds = played.state
    runner = seeds.runner
    kept = runner.best if isinstance(runner, pqn.BestRunner) else None
    train = runner.train
    return PQNResult(
        train,
        seeds.metrics,
        names,
        played.compile_s,
        played.run_s,
        resumed_from_chunk=played.resumed_from_chunk,
        kept=kept,
        devices=played.devices,
        seed_block=played.seed_block,
    )


class EvalProgress(NamedTuple):
    """The newest greedy evaluation of a pqn run in progress (``eval_progress``)."""

    blocks: int  # evaluation blocks played, summed over all seeds
    index: int  # the newest evaluation any seed played
    makespan: np.ndarray  # (n, tasks): of the n seeds that played it
    finished: np.ndarray  # (n, tasks) bool
    agent_steps: int  # per seed, at that evaluation


def eval_progress(loop: dist.LoopState) -> EvalProgress | None:
    """Read a pqn run's ``EvalProgress`` from the runner's loop state (None before the first
    evaluation): its seeds carry their metrics, so nothing leaves the jitted code but the
    state."""
    blocks = loop.per_seed(lambda seed: seed.blocks)
    if blocks.size == 0 or blocks.max() < 1:
        return None
    index = int(blocks.max()) - 1
    at = blocks > index
    ev = lambda seed: seed.metrics.eval  # noqa: E731
    makespan = loop.per_seed(lambda seed: ev(seed).makespan[:, index])[at]
    finished = loop.per_seed(lambda seed: ev(seed).finished[:, index])[at]
    steps = loop.per_seed(lambda seed: ev(seed).agent_steps[:, index])[at]
    return EvalProgress(int(blocks.sum()), index, makespan, finished, int(steps.max()))


def pqn_summary(
    cfg: PQNConfig, result: PQNResult, rows: list[dict[str, Any]], wall_s: float
) -> dict[str, Any]:
    """``summary.json`` of a pqn run: the judged rows, the training's size and its speed, and
    with ``keep = "best"`` which evaluation's network each seed keeps."""
    summary = {
        "learner": "pqn",
        "seeds": cfg.seeds,
        "agent_steps_per_seed": int(np.asarray(result.state.agent_steps)[0]),
        "compile_s": result.compile_s,
        "run_s": result.run_s,
        "wall_s": wall_s,
        "agent_steps_per_s": result.agent_steps / result.run_s,
        "devices": result.devices,
        "seed_block": result.seed_block,
        "rows": rows,
    }
    if result.kept is not None:
        summary["kept"] = {
            "keep": "best",
            "eval": [int(e) for e in result.kept_eval],
            "agent_steps": [
                int(result.metrics.eval.agent_steps[s, e]) for s, e in enumerate(result.kept_eval)
            ],
            "unfinished_tasks": [int(u) for u in np.asarray(result.kept.unfinished)],
            "mean_ratio_to_counting_bound": [float(r) for r in np.asarray(result.kept.ratio)],
        }
    return finite_or_none(summary)


def curve_csv(result: PQNResult) -> str:
    """``learning_curve.csv``: one row per seed x evaluation x eval task."""
    ev = result.metrics.eval
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["seed", "eval", "agent_steps", "task", "makespan", "finished", "coverage"])
    seeds, evals, tasks = ev.makespan.shape
    for s in range(seeds):
        for e in range(evals):
            for j in range(tasks):
                writer.writerow(
                    [
                        s,
                        e,
                        int(ev.agent_steps[s, e]),
                        result.names[j],
                        int(ev.makespan[s, e, j]),
                        int(bool(ev.finished[s, e, j])),
                        f"{float(ev.coverage[s, e, j]):.6g}",
                    ]
                )
    return buffer.getvalue()


def write_pqn_run(
    out: Path, cfg: PQNConfig, result: PQNResult, summary: dict[str, Any], recipe: dict
) -> None:
    """The PQN run folder: config.toml, task.json, learning_curve.csv, summary.json and
    params.msgpack (every seed's kept network, ``result.networks``, stacked on a leading axis;
    with ``keep = "best"`` also the last ones, ``LAST_PARAMS``)."""
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "config.toml", config_to_toml(cfg, {LEARNER_KEY: "pqn"}))
    atomic_write_text(out / "task.json", json.dumps(recipe, indent=2) + "\n")
    atomic_write_text(out / LEARNING_CURVE, curve_csv(result))
    text = json.dumps(finite_or_none(summary), indent=2, allow_nan=False)
    atomic_write_text(out / "summary.json", text + "\n")
    atomic_write_bytes(out / PARAMS, serialization.to_bytes(result.networks))
    if result.kept is not None:  # keep = "best": the last networks too (jaxswarm-fly --last)
        atomic_write_bytes(out / LAST_PARAMS, serialization.to_bytes(result.state.params))


def fly(
    cfg: PQNConfig, params: dict, env_params: env.EnvParams, rescue: bool = False
) -> list[dict[str, Any]]:
    """Every seed's trained network (``params``: leaves with a leading seed axis) flies
    ``env_params`` greedily (a field's grid, a map); returns per seed ``pqn.greedy_plan``'s
    record (positions (steps + 1, k, 2), steps, ...). ``rescue``: with the loop rescue."""
    seeds = jax.tree.leaves(params)[0].shape[0]
    flights = []
    for s in range(seeds):
        one = jax.tree.map(lambda leaf, s=s: leaf[s], params)
        flights.append(pqn.greedy_plan(cfg, one, env_params, rescue))
    return flights


def load_pqn_params(run_dir: Path, cfg: PQNConfig, file: str = PARAMS) -> dict:
    """A pqn run folder's ``params.msgpack`` (or ``file``): every seed's network, stacked on a
    leading axis. Raises ``ValueError`` (one line) when it is missing or not of this config's
    network."""
    path = Path(run_dir) / file
    if not path.is_file():
        if file == LAST_PARAMS:
            raise ValueError(f'{run_dir} has no {file}: only a keep = "best" run keeps both')
        raise ValueError(f"{run_dir} has no {file}: not a finished pqn run folder")
    keys = jax.random.split(jax.random.key(0), cfg.seeds)
    init = jax.vmap(pqn.make_stages(cfg)[0])
    template = jax.eval_shape(init, keys).train.params
    template = jax.tree.map(lambda leaf: np.zeros(leaf.shape, leaf.dtype), template)
    try:
        return serialization.from_bytes(template, path.read_bytes())
    except Exception as error:  # msgpack and flax raise several kinds for a wrong file
        first = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise ValueError(f"{path} does not hold this run's networks ({first})") from None


def best_flight(flights: list[dict[str, Any]]) -> int:
    """The seed whose flight finished soonest, else covered most."""
    return min(
        range(len(flights)),
        key=lambda s: (not flights[s]["finished"], flights[s]["steps"], -flights[s]["coverage"]),
    )


def finite_or_none(value: Any) -> Any:
    """JSON-ready: numpy scalars as Python numbers, inf / NaN as null (an unfinished makespan)."""
    if isinstance(value, dict):
        return {k: finite_or_none(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite_or_none(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value
