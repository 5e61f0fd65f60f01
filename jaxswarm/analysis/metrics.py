"""Statistics across seeds (host side, NumPy/SciPy): confidence intervals, PA, summaries."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy import stats

from jaxswarm.classic.bounds import makespan_lower_bound


def mean_ci(values: np.ndarray, confidence: float = 0.95) -> tuple[float, float, float]:
    """Mean and Student-t confidence interval of independent samples (one per seed).

    With fewer than two samples, or no spread, the interval collapses to the mean.
    """
    x = np.asarray(values, dtype=np.float64).ravel()
    if x.size == 0:
        return (math.nan, math.nan, math.nan)
    mean = float(np.mean(x))
    if x.size < 2 or np.all(x == x[0]):
        return (mean, mean, mean)
    low, high = stats.t.interval(confidence, x.size - 1, loc=mean, scale=stats.sem(x))
    return (mean, float(low), float(high))


def forward_fill_curves(curve: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """``curve (..., E, T)`` visited counts, valid for ``t < steps``: hold the last value after."""
    t = np.arange(curve.shape[-1])
    last = np.take_along_axis(curve, np.maximum(steps - 1, 0)[..., None], axis=-1)
    return np.where(t < steps[..., None], curve, last)


def gap_percent(makespan: float | None, reference: float) -> float | None:
    """``100 (makespan / reference - 1)``; 0 where both are 0 (a task covered at reset), None
    without a makespan or against a reference of 0 steps."""
    if makespan is None:
        return None
    if reference > 0:
        return 100.0 * (makespan / reference - 1.0)
    return 0.0 if makespan == 0 else None


def summarise(
    metrics: dict[str, np.ndarray],
    *,
    num_cells: int,
    num_uavs: int,
    num_starts: int = 1,
    run_s: float | None = None,
    executed_steps: int | None = None,  # env-steps executed over all seeds
) -> dict[str, Any]:
    """The run's headline numbers; ``metrics`` are host arrays with leading (seeds, episodes)."""
    solved = metrics["solved"].astype(bool)  # (S, E)
    steps = metrics["steps"]
    seeds, episodes = solved.shape
    found = solved.sum(axis=1)
    mean, low, high = mean_ci(found)
    solved_steps = steps[solved]
    va = metrics["valid_actions"].sum(axis=(1, 2))
    ta = metrics["total_actions"].sum(axis=(1, 2))
    pa = va / np.maximum(ta, 1)
    best = int(solved_steps.min()) if solved_steps.size else None
    bound = makespan_lower_bound(num_cells, num_uavs, num_starts)
    played = int(metrics["total_actions"].sum())
    summary: dict[str, Any] = {
        "seeds": seeds,
        "episodes": episodes,
        "solutions_per_seed_mean": mean,
        "solutions_per_seed_ci95": [low, high],
        "solutions_per_seed_min": int(found.min()),
        "solutions_per_seed_max": int(found.max()),
        "seeds_with_a_solution": int((found > 0).sum()),
        "best_makespan": best,
        "median_makespan": float(np.median(solved_steps)) if solved_steps.size else None,
        "makespan_lower_bound": bound,
        "best_gap_percent": gap_percent(best, bound),
        "pa_mean": float(np.mean(pa)),
        "pa_ci95": list(mean_ci(pa)[1:]),
        "agent_steps": played,
        "nonfinite_episodes": int(metrics["nonfinite"].sum()),
    }
    if run_s is not None:  # compiled run time, without compilation
        summary["run_s"] = run_s
        summary["agent_steps_per_s"] = played / run_s if run_s > 0 else None
    if executed_steps is not None:  # env-steps the vmapped blocks executed, finished or not
        executed = executed_steps
        summary["executed_env_steps"] = executed
        summary["wasted_share"] = 1.0 - float(steps.sum()) / max(executed, 1)
    return summary


def _percent(value: float | None) -> str:
    return "-" if value is None else f"{value:+.1f}%"


def format_summary(summary: dict[str, Any], title: str) -> str:
    """A small plain-text table for the terminal."""

    def fmt(value: Any) -> str:
        if value is None:
            return "-"
        if isinstance(value, float):
            return f"{value:,.3g}" if abs(value) < 1000 else f"{value:,.0f}"
        return f"{value:,}" if isinstance(value, int) else str(value)

    s = summary
    ci = s["solutions_per_seed_ci95"]
    rows = [
        ("solutions per seed", f"{s['solutions_per_seed_mean']:.2f} of {s['episodes']}"),
        ("  95% CI (t, across seeds)", f"[{ci[0]:.2f}, {ci[1]:.2f}]"),
        ("  min - max", f"{s['solutions_per_seed_min']} - {s['solutions_per_seed_max']}"),
        ("seeds with a solution", f"{s['seeds_with_a_solution']} of {s['seeds']}"),
        ("best makespan (steps)", fmt(s["best_makespan"])),
        ("median makespan (solved)", fmt(s["median_makespan"])),
        ("lower bound ceil((N-1)/k)", fmt(s["makespan_lower_bound"])),
    ]
    if "classic_makespan" in s:
        rows += [
            ("tightest lower bound", fmt(s["makespan_lower_bound_tight"])),
            ("classic planner makespan", fmt(s["classic_makespan"])),
            ("best RL vs classic", _percent(s["best_gap_to_classic_percent"])),
        ]
    if "greedy" in s:
        g = greedy_stats(s["greedy"])
        rows += [
            ("greedy (no exploration): finish", f"{g['finished']} of {g['seeds']} seeds"),
            ("  median coverage", f"{100 * g['coverage_median']:.0f}%"),
            ("  median makespan", makespan_text(g["makespan_median"])),
        ]
        if g["note"]:
            rows.append(("  note", g["note"]))
    rows += [
        ("PA = VA / TA (mean)", f"{s['pa_mean']:.3f}"),
        ("agent-steps played", fmt(s["agent_steps"])),
    ]
    if "run_s" in s:
        rows += [
            ("compile time (s)", f"{s.get('compile_s', float('nan')):.1f}"),
            ("run time (s)", f"{s['run_s']:.1f}"),
            ("agent-steps/s (run)", fmt(s["agent_steps_per_s"])),
        ]
    if "wasted_share" in s:
        rows.append(("compute on finished seeds", f"{100 * s['wasted_share']:.1f}%"))
    if s["nonfinite_episodes"]:
        rows.append(("NON-FINITE episodes", str(s["nonfinite_episodes"])))
    width = max(len(name) for name, _ in rows)
    lines = [title, "-" * len(title)]
    lines += [f"{name:<{width}}  {value}" for name, value in rows]
    return "\n".join(lines)


LOCKSTEP_NOTE = (
    "one global network and no own-position channel: UAVs that start together get one input, "
    "so greedy they move in lockstep forever"
)
UNTRAINED_NOTE = "the published code's global network is re-created after the last episode"


def greedy_stats(greedy: dict[str, Any]) -> dict[str, Any]:
    """Across seeds, from ``summary["greedy"]`` (``runtime.training.greedy_outcomes``): seeds
    that finish, the median coverage, and the median makespan with unfinished seeds as +inf
    (so the median is +inf when half of them do not finish), and the row's caveat."""
    finished = np.asarray(greedy["finished"], bool)
    spans = np.where(finished, np.asarray(greedy["makespan"], np.float64), np.inf)
    notes = [LOCKSTEP_NOTE] if greedy.get("lockstep") else []
    notes += [UNTRAINED_NOTE] if greedy.get("untrained") else []
    return {
        "seeds": int(finished.size),
        "finished": int(finished.sum()),
        "coverage_median": float(np.median(greedy["coverage"])),
        "makespan_median": float(np.median(spans)),
        "note": "; ".join(notes),
    }


def makespan_text(value: float) -> str:
    """A greedy makespan for a table: the number, or "not finished" for +inf."""
    return "not finished" if not np.isfinite(value) else f"{value:g}"
