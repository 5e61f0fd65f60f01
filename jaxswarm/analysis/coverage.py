"""Greedy coverage beside its baselines (host only): the lower bound, the classic planner and the
random walk on the same task, and the statistics across seeds of a learned policy's makespan.

A learned result is judged greedily (epsilon 0, no learning). An episode that does not cover
the map within its budget is "not finished": its makespan counts as +inf in medians and rank
tests, so a policy that loops forever can never look better than one that finishes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import jax
import numpy as np
from scipy import stats

from jaxswarm.analysis.stats import mann_whitney
from jaxswarm.classic.bounds import lower_bound
from jaxswarm.classic.planner import plan_classic
from jaxswarm.core import env, pqn
from jaxswarm.core.rollout import make_random_walk
from jaxswarm.pqn_config import PQNConfig
from jaxswarm.runtime.pqn_training import PQNResult

WALK_EPISODES = 64  # random-walk episodes per task
WALK_LONG_FACTOR = 15  # the walk's makespan is measured with 15 x the bound (it needs ~7-12 x)


@dataclass(frozen=True)
class Baselines:
    """What a task's makespan is judged against."""

    bound: int  # the tightest lower bound (classic.bounds.lower_bound)
    classic: int  # the classic planner's makespan
    classic_method: str
    walk_finished: float  # share of random-walk episodes that finish within the learner's budget
    walk_median: float  # median makespan of the walk given WALK_LONG_FACTOR x the bound (inf: >half
    # unfinished)


def baselines(visitable: np.ndarray, start: np.ndarray, budget: int, seed: int = 1) -> Baselines:
    """Bound, classic planner and random walk for a task (``start`` (k, 2)); ``budget``: the
    learner's step budget, which the walk gets too for its finishing share."""
    visitable, start = np.asarray(visitable, bool), np.asarray(start)
    bound = lower_bound(visitable, start)
    plan = plan_classic(visitable, start)
    key_short, key_long = jax.random.split(jax.random.key(seed))
    short = make_random_walk(env.make_params(visitable, start, max_steps=budget), WALK_EPISODES)
    long_budget = WALK_LONG_FACTOR * max(bound, 1)
    long = make_random_walk(env.make_params(visitable, start, max_steps=long_budget), WALK_EPISODES)
    finished = float(np.mean(np.asarray(jax.jit(short)(key_short).solved)))
    walk = jax.device_get(jax.jit(long)(key_long))
    steps = np.where(walk.solved, walk.steps, np.inf)
    return Baselines(bound, plan.makespan, plan.method, finished, float(np.median(steps)))


def median_ci(values: np.ndarray, confidence: float = 0.95) -> tuple[float, float, float]:
    """The median and a distribution-free confidence interval from binomial order statistics
    (exact coverage >= ``confidence``; +inf values allowed). Too few values: the range."""
    x = np.sort(np.asarray(values, np.float64).ravel())
    n = x.size
    if n == 0:
        return (math.nan, math.nan, math.nan)
    median = float(np.median(x))
    # ranks l and n - l + 1 (1-based) cover the median with probability 1 - 2 P(B <= l - 1),
    # B ~ Binomial(n, 1/2): the largest l that reaches ``confidence`` (at least l = 1)
    rank = 1
    while rank < n // 2 and 1.0 - 2.0 * stats.binom.cdf(rank, n, 0.5) >= confidence:
        rank += 1
    return (median, float(x[rank - 1]), float(x[n - rank]))


def finish_makespans(makespan: np.ndarray, finished: np.ndarray) -> np.ndarray:
    """Makespans with +inf where the episode did not finish."""
    return np.where(np.asarray(finished, bool), np.asarray(makespan, np.float64), np.inf)


def judge(makespan: np.ndarray, finished: np.ndarray, base: Baselines) -> dict:
    """One task's row: the greedy makespan across seeds (median and CI), the finishing share,
    the ratio to the bound, and the baselines."""
    spans = finish_makespans(makespan, finished)
    median, low, high = median_ci(spans)
    return {
        "seeds": int(spans.size),
        "greedy_median": median,
        "greedy_ci_low": low,
        "greedy_ci_high": high,
        "greedy_best": float(spans.min()),
        "finished_share": float(np.mean(np.isfinite(spans))),
        "coverage_mean": None,
        "bound": base.bound,
        "ratio_to_bound": median / base.bound if base.bound > 0 else math.nan,
        "classic": base.classic,
        "classic_method": base.classic_method,
        "walk_finished_share": base.walk_finished,
        "walk_median": base.walk_median,
    }


def versus(a: np.ndarray, b: np.ndarray) -> dict:
    """Mann-Whitney of makespans ``a`` against ``b`` (+inf: not finished); effect = P(a < b)."""
    test = mann_whitney(a, b)
    return {"p": test.p, "p_a_shorter": 1.0 - test.effect}


def format_table(rows: list[dict], title: str) -> str:
    """The summary table of ``jaxswarm-train --config pqn``."""
    head = (
        f"{'task':<14} {'greedy median [95% CI]':>24} {'finished':>9} {'bound':>6} "
        f"{'x bound':>8} {'classic':>8} {'walk':>8} {'walk fin.':>10}"
    )
    lines = [title, "-" * len(head), head]
    for r in rows:
        ci = f"{_steps(r['greedy_median'])} [{_steps(r['greedy_ci_low'])}, "
        ci += f"{_steps(r['greedy_ci_high'])}]"
        lines.append(
            f"{r['task']:<14} {ci:>24} {r['finished_share']:>9.0%} {r['bound']:>6} "
            f"{_ratio(r['ratio_to_bound']):>8} {r['classic']:>8} {_steps(r['walk_median']):>8} "
            f"{r['walk_finished_share']:>10.0%}"
        )
    lines.append(
        "greedy: epsilon 0, one episode per seed (unfinished = inf); walk: uniform random moves, "
        f"median makespan with {WALK_LONG_FACTOR} x the bound, finished share within the "
        "learner's budget"
    )
    return "\n".join(lines)


def _steps(value: float) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return "unfin." if math.isinf(value) else f"{value:.0f}"


def _ratio(value: float) -> str:
    return "-" if not math.isfinite(value) else f"{value:.2f}"


def judge_run(cfg: PQNConfig, result: PQNResult) -> list[dict[str, Any]]:
    """One row per eval task: the last greedy evaluation across seeds beside the baselines."""
    _, tasks = pqn.eval_tasks(cfg)
    ev = result.metrics.eval
    rows = []
    for j, name in enumerate(result.names):
        k = int(np.asarray(tasks.active[j]).sum())
        mask = np.asarray(tasks.env.visitable[j])
        start = np.asarray(tasks.env.start[j, :k])
        budget = int(np.asarray(tasks.env.max_steps[j]))
        base = baselines(mask, start, budget)
        row = {"task": name, "cells": int(mask.sum()), "uavs": k, "budget": budget}
        row.update(judge(ev.makespan[:, -1, j], ev.finished[:, -1, j], base))
        row["coverage_mean"] = float(np.mean(ev.coverage[:, -1, j]))
        rows.append(row)
    return rows
