"""``summary.json`` of a paper-learner run (host): statistics across seeds, the classic planner
and the tightest lower bound beside the learner's best, and the final networks flown greedily."""

from __future__ import annotations

import numpy as np

from jaxswarm.analysis.metrics import gap_percent, summarise
from jaxswarm.classic import planner
from jaxswarm.config import TrainConfig
from jaxswarm.evaluate.greedy import greedy_outcomes
from jaxswarm.runtime.tasks import RunTask


def summarise_run(cfg: TrainConfig, task: RunTask, state, compile_s: float, run_s: float, executed):
    """``summary.json``'s content: statistics across seeds plus how the run was made."""

    m = {name: np.asarray(value) for name, value in vars(state.metrics).items()}
    num_starts = len({tuple(cell) for cell in np.asarray(task.env_params.start).tolist()})
    summary = summarise(
        m,
        num_cells=int(np.asarray(task.env_params.visitable).sum()),
        num_uavs=cfg.num_uavs,
        num_starts=num_starts,
        run_s=run_s,
        executed_steps=executed,
    )
    summary.update(
        compile_s=compile_s,
        task=task.description,
        step_budget=cfg.step_budget,
        step_budget_from=task.budget_note,
    )
    summary.update(classic_comparison(task, cfg.num_uavs, summary["best_makespan"]))
    summary["greedy"] = greedy_outcomes(cfg, task, state.net)
    return summary


def classic_comparison(task: RunTask, num_uavs: int, best: int | None) -> dict:
    """The classic planner's makespan and the tightest lower bound, beside the learner's best."""
    plan = planner.plan_classic(
        np.asarray(task.env_params.visitable), np.asarray(task.env_params.start), num_uavs
    )
    return {
        "classic_makespan": plan.makespan,
        "classic_method": plan.method,
        "makespan_lower_bound_tight": plan.lower_bound,
        "classic_gap_percent": plan.gap_percent,
        "best_gap_to_classic_percent": gap_percent(best, plan.makespan),
    }
