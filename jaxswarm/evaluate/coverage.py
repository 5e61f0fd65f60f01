"""Greedy coverage beside its baselines (host only): the lower bound, the classic planner, the
nearest-frontier heuristic and the random walk on the same task, and the statistics across seeds
of a learned policy's makespan.

A learned result is judged greedily (epsilon 0, no learning). An episode that does not cover
the map within its budget is "not finished": its makespan counts as +inf in medians and rank
tests, so a policy that loops forever can never look better than one that finishes.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import jax
import numpy as np
from scipy import stats

from jaxswarm.agents.pqn import pqn
from jaxswarm.agents.rollout import make_random_walk
from jaxswarm.analysis.stats import holm, mann_whitney
from jaxswarm.classic.bounds import lower_bound
from jaxswarm.classic.planner import plan_classic
from jaxswarm.env import env
from jaxswarm.env.tasks import TaskSpec, task_from_params
from jaxswarm.pqn_config import PQNConfig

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
    walk_makespans: tuple[float, ...] = ()  # those episodes' makespans (inf: not finished)
    # the nearest-frontier heuristic's makespan within the learner's budget (pqn.frontier_episode;
    # inf: not finished, None: not measured)
    frontier: float | None = None


def baselines(visitable: np.ndarray, start: np.ndarray, budget: int, seed: int = 1) -> Baselines:
    """Bound, classic planner and random walk for a task (``start`` (k, 2)); ``budget``: the
    learner's step budget, which the walk gets too for its finishing share."""
    visitable, start = np.asarray(visitable, bool), np.asarray(start)
    bound = lower_bound(visitable, start)
    plan = plan_classic(visitable, start)
    key_short, key_long = jax.random.split(jax.random.key(seed))
    long_budget = WALK_LONG_FACTOR * max(bound, 1)
    finished = float(np.mean(np.asarray(_walk(visitable, start, budget, key_short).solved)))
    walk = jax.device_get(_walk(visitable, start, long_budget, key_long))
    steps = np.where(walk.solved, walk.steps, np.inf)
    median = float(np.median(steps))
    frontier = frontier_makespan(visitable, start, budget)
    return Baselines(
        bound, plan.makespan, plan.method, finished, median, tuple(steps.tolist()), frontier
    )


def _walk(visitable: np.ndarray, start: np.ndarray, budget: int, key: jax.Array):
    """``WALK_EPISODES`` random-walk episodes of ``budget`` steps at most: one compiled program
    per grid shape, UAVs and power-of-two length (``make_random_walk``'s ``length``)."""
    params = env.make_params(visitable, start, max_steps=budget)
    return _walk_run(params, key, _pow2(budget))


def _pow2(steps: int) -> int:
    return 1 << max(int(steps) - 1, 0).bit_length()


@functools.partial(jax.jit, static_argnums=2)
def _walk_run(params: env.EnvParams, key: jax.Array, length: int):
    return make_random_walk(params, WALK_EPISODES, length)(key)


def frontier_makespan(visitable: np.ndarray, start: np.ndarray, budget: int) -> float:
    """The nearest-frontier heuristic's makespan (``pqn.frontier_episode``) within ``budget``
    steps; inf when it does not finish (a budget too short, or cells it cannot reach)."""
    visitable, start = np.asarray(visitable, bool), np.asarray(start)
    params = env.make_params(visitable, start, start.shape[0], max_steps=budget)
    spec = TaskSpec(rows=visitable.shape[0], cols=visitable.shape[1], max_uavs=start.shape[0])
    task = task_from_params(params, spec)
    # the env's max_steps (= budget) ends the episode; the scan's static length is rounded up to
    # a power of two so that tasks with different budgets share a compiled program
    length = _pow2(budget)
    ep = jax.device_get(_frontier_run(task, length))
    return float(ep.steps) if bool(ep.finished) else math.inf


_frontier_run = jax.jit(pqn.frontier_episode, static_argnums=1)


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
        "ratio_to_bound": _ratio_to_bound(median, base.bound),
        "classic": base.classic,
        "classic_method": base.classic_method,
        "frontier": base.frontier,
        "walk_finished_share": base.walk_finished,
        "walk_median": base.walk_median,
        # two-sided Mann-Whitney of the seeds' greedy makespans against the walk's episodes, and
        # its direction: P(greedy < walk) + P(tie) / 2
        **_against_walk(spans, base),
    }


def _ratio_to_bound(median: float, bound: int) -> float:
    """``median / bound``; 1 where both are 0 (a task covered at reset flown in 0 steps)."""
    if bound > 0:
        return median / bound
    return 1.0 if median == 0 else math.nan


def _against_walk(spans: np.ndarray, base: Baselines) -> dict:
    if not base.walk_makespans:
        return {"p_vs_walk": None, "p_shorter_than_walk": None}
    test = mann_whitney(spans, np.asarray(base.walk_makespans))
    return {"p_vs_walk": test.p, "p_shorter_than_walk": 1.0 - test.effect}


def format_table(rows: list[dict], title: str) -> str:
    """The summary table of ``jaxswarm-train --config pqn``."""
    head = (
        f"{'task':<14} {'greedy median [95% CI]':>24} {'finished':>9} {'bound':>6} "
        f"{'x bound':>8} {'classic':>8} {'frontier':>9} {'walk':>8} {'walk fin.':>10}"
    )
    lines = [title, "-" * len(head), head]
    for r in rows:
        ci = f"{_steps(r['greedy_median'])} [{_steps(r['greedy_ci_low'])}, "
        ci += f"{_steps(r['greedy_ci_high'])}]"
        lines.append(
            f"{r['task']:<14} {ci:>24} {r['finished_share']:>9.0%} {r['bound']:>6} "
            f"{_ratio(r['ratio_to_bound']):>8} {r['classic']:>8} "
            f"{_steps(r.get('frontier')):>9} {_steps(r['walk_median']):>8} "
            f"{r['walk_finished_share']:>10.0%}"
        )
    lines.append(
        "greedy: epsilon 0, one episode per seed (unfinished = inf); frontier: the nearest-"
        "frontier heuristic (no learning); walk: uniform random moves, "
        f"median makespan with {WALK_LONG_FACTOR} x the bound, finished share within the "
        "learner's budget"
    )
    return "\n".join(lines)


def _versus(row: dict, against: str = "walk") -> str:
    """ "shorter" / "longer" where Holm's p < 0.05, else "no difference", with p."""
    p, shorter = row.get(f"p_vs_{against}_holm"), row.get(f"p_shorter_than_{against}")
    if p is None or shorter is None:
        return "-"
    word = "no difference" if p >= 0.05 else ("shorter" if shorter > 0.5 else "longer")
    return f"{word} ({p:.1e})"


def _seeds_against(row: dict) -> str:
    shorter, longer = row["seeds_shorter_than_frontier"], row["seeds_longer_than_frontier"]
    return "-" if shorter is None else f"{shorter} / {longer}"


def _steps(value: float) -> str:
    """A step count as printed: a median of an even count of seeds can end in .5, kept as such."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if math.isinf(value):
        return "unfin."
    return f"{value:.0f}" if float(value).is_integer() else f"{value:.1f}"


def _ratio(value: float) -> str:
    return "-" if not math.isfinite(value) else f"{value:.2f}"


def judge_run(
    cfg: PQNConfig, ev: pqn.EvalMetrics, names: list[str], at: np.ndarray | None = None
) -> list[dict[str, Any]]:
    """One row per eval task: a greedy evaluation (``ev`` leaves (S, evals, tasks)) across seeds
    beside the baselines on the same task; per seed the evaluation ``at`` ((S,) indices, the
    kept networks', ``PQNResult.kept_eval``), by default the last."""
    _, tasks = pqn.eval_tasks(cfg)
    seeds, evals = np.asarray(ev.makespan).shape[:2]
    at = np.full(seeds, evals - 1) if at is None else np.asarray(at)
    ev = jax.tree.map(lambda leaf: np.asarray(leaf)[np.arange(seeds), at][:, None], ev)
    rows = []
    for j, name in enumerate(names):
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


# ------------------------------------------------------------------- a pqn sweep's table ---

TABLE_COLUMNS = (
    "map",
    "uavs",
    "seeds",
    "agent_steps",
    "greedy_median",
    "greedy_ci_low",
    "greedy_ci_high",
    "finished_share",
    "counting_bound",
    "bound",
    "ratio_to_counting_bound",
    "classic",
    "frontier",
    "walk_median",
    "walk_finished_share",
    "p_vs_walk_holm",
    "seeds_shorter_than_frontier",
    "seeds_longer_than_frontier",
    "l1_met",
    "paper_preset",
    "p_vs_paper_holm",
    "source",
)


def _against_paper(spans: np.ndarray | None, paper: dict[str, np.ndarray] | None) -> dict:
    """L1b's test against the paper preset: two-sided Mann-Whitney of the seeds' greedy
    makespans against each of the paper preset's networks (its controllers); the largest p and
    the weakest direction, so that "shorter" means shorter than every one of them."""
    if spans is None or not paper:
        return {"p_vs_paper": None, "p_shorter_than_paper": None}
    tests = [mann_whitney(spans, other) for other in paper.values()]
    return {
        "p_vs_paper": max(t.p for t in tests),
        "p_shorter_than_paper": min(1.0 - t.effect for t in tests),
    }


def _stored_frontier(row: dict) -> float | None:
    """A summary row's heuristic makespan: null in its JSON means it did not finish (inf)."""
    if "frontier" not in row:
        return None
    return math.inf if row["frontier"] is None else float(row["frontier"])


def _against_frontier(spans: np.ndarray | None, frontier: float | None) -> dict:
    """Seeds whose greedy makespan is shorter / longer than the (deterministic) heuristic's."""
    if spans is None or frontier is None:
        return {"seeds_shorter_than_frontier": None, "seeds_longer_than_frontier": None}
    spans = np.asarray(spans, np.float64)
    return {
        "seeds_shorter_than_frontier": int(np.sum(spans < frontier)),
        "seeds_longer_than_frontier": int(np.sum(spans > frontier)),
    }


def _holm_column(rows: list[dict], key: str) -> None:
    """``key + "_holm"``: Holm over the rows that have ``key`` (None elsewhere)."""
    tested = [i for i, row in enumerate(rows) if row[key] is not None]
    adjusted = holm([rows[i][key] for i in tested])
    for i, p in zip(tested, adjusted, strict=True):
        rows[i][f"{key}_holm"] = p
    for row in rows:
        row.setdefault(f"{key}_holm", None)


def coverage_rows(
    experiments: list[dict[str, Any]],
    paper: dict | None = None,
    paper_spans: dict[tuple[str, int], dict[str, np.ndarray]] | None = None,
) -> list[dict]:
    """One row per (map, UAVs) from pqn experiment summaries (``experiment.json`` meta plus
    ``summary.json``), with Holm over the rows' tests against the walk and the L1 target:
    median greedy makespan <= 1.25 x ceil((N - 1) / k) with >= 95% of episodes finished.
    ``paper``: (map, uavs) -> the paper preset's figure to show beside it (a text).
    ``paper_spans``: (map, uavs) -> {controller: the paper preset's per-seed greedy makespans}
    for L1b's test, against each experiment's per-seed makespans (``e["spans"]``)."""
    rows = []
    for e in experiments:
        r = e["summary"]["rows"][0]
        counting = math.ceil((r["cells"] - 1) / r["uavs"])
        median = math.inf if r["greedy_median"] is None else r["greedy_median"]
        rows.append(
            {
                "map": e["meta"]["map"],
                "uavs": r["uavs"],
                "seeds": r["seeds"],
                "agent_steps": e["summary"]["agent_steps_per_seed"],
                "greedy_median": median,
                "greedy_ci_low": math.inf if r["greedy_ci_low"] is None else r["greedy_ci_low"],
                "greedy_ci_high": math.inf if r["greedy_ci_high"] is None else r["greedy_ci_high"],
                "finished_share": r["finished_share"],
                "counting_bound": counting,
                "bound": r["bound"],
                "ratio_to_counting_bound": median / counting,
                "classic": r["classic"],
                # stored JSON writes an unfinished heuristic (inf) as null; a missing key is
                # "not measured"
                "frontier": _stored_frontier(r),
                "walk_median": math.inf if r["walk_median"] is None else r["walk_median"],
                "walk_finished_share": r["walk_finished_share"],
                "p_vs_walk": r.get("p_vs_walk"),
                "p_shorter_than_walk": r.get("p_shorter_than_walk"),
                **_against_frontier(e.get("spans"), _stored_frontier(r)),
                "l1_met": bool(median <= 1.25 * counting and r["finished_share"] >= 0.95),
                "paper_preset": (paper or {}).get((e["meta"]["map"], r["uavs"]), "not measured"),
                **_against_paper(
                    e.get("spans"), (paper_spans or {}).get((e["meta"]["map"], r["uavs"]))
                ),
                "source": e.get("source", ""),  # the sweep folder the row comes from
            }
        )
    _holm_column(rows, "p_vs_walk")
    _holm_column(rows, "p_vs_paper")
    return sorted(rows, key=lambda row: (*map(int, row["map"].split("x")), row["uavs"]))


def coverage_markdown(rows: list[dict], title: str) -> str:
    """The table of ``results/learned_coverage``."""
    lines = [
        f"# {title}",
        "",
        "| map | UAVs | seeds | agent-steps/seed | greedy median [95% CI] | finished | "
        "ceil((N-1)/k) | x | tight bound | classic | frontier | seeds shorter / longer than "
        "frontier | walk median | walk finished | vs walk (Holm p) | L1 | paper preset | "
        "vs paper preset (Holm p) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ci = f"{_steps(r['greedy_median'])} [{_steps(r['greedy_ci_low'])}, "
        ci += f"{_steps(r['greedy_ci_high'])}]"
        p = _versus(r)
        lines.append(
            f"| {r['map']} | {r['uavs']} | {r['seeds']} | {r['agent_steps']:,} | {ci} | "
            f"{r['finished_share']:.0%} | {r['counting_bound']} | "
            f"{_ratio(r['ratio_to_counting_bound'])} | {r['bound']} | {r['classic']} | "
            f"{_steps(r['frontier'])} | {_seeds_against(r)} | {_steps(r['walk_median'])} | "
            f"{r['walk_finished_share']:.0%} | {p} | "
            f"{'met' if r['l1_met'] else 'not met'} | {r['paper_preset']} | "
            f"{_versus(r, 'paper')} |"
        )
    met = sum(r["l1_met"] for r in rows)
    lines += [
        "",
        f"L1 (median greedy makespan <= 1.25 x ceil((N-1)/k), >= 95% finished): met on {met} of "
        f"{len(rows)} rows. Greedy: epsilon 0, one episode per seed; an unfinished episode counts "
        "as an infinite makespan. Frontier: the nearest-frontier heuristic (each UAV in turn "
        "takes the first move that shortens its path to the nearest unvisited cell; no "
        "learning), and how many seeds' greedy makespans are shorter and longer than its "
        "(unfinished counts as longer). Walk: uniform random moves, 64 episodes, median "
        "makespan with "
        f"{WALK_LONG_FACTOR} x the bound, finished share within the learner's budget; p: two-sided "
        "Mann-Whitney of the seeds' greedy makespans against the walk's, Holm over the rows. "
        "Vs paper preset (L1b): the same test against the paper preset's greedy makespans (each "
        "of its 32 seeds' final network flown once, Table 3), for each of its networks (global "
        "and per-uav); the larger p and the weaker direction are shown, Holm over the rows.",
    ]
    return "\n".join(lines) + "\n"
