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

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import numpy as np

from jaxswarm.agents.pqn import pqn
from jaxswarm.env import env
from jaxswarm.pqn_config import PQNConfig
from jaxswarm.runtime import devices as dist
from jaxswarm.runtime.learners import pqn_stages
from jaxswarm.runtime.training import Checkpointing, layout_of, run_learner
from jaxswarm.store.pqn_runs import finite_or_none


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


def best_flight(flights: list[dict[str, Any]]) -> int:
    """The seed whose flight finished soonest, else covered most."""
    return min(
        range(len(flights)),
        key=lambda s: (not flights[s]["finished"], flights[s]["steps"], -flights[s]["coverage"]),
    )
