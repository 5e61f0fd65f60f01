"""Figures of a run or sweep folder (``jaxswarm-plot``; matplotlib Agg, host only).

Per run (``jaxswarm-train`` folder or one sweep experiment), after the paper's figures: the grid
map (Fig. 1c), coverage vs. agent actions (Fig. 5), a visit heatmap of the best episode (Fig. 7),
steps to solution over episodes (Fig. 8) and PA per UAV over episodes (Fig. 10). Per sweep: time
vs. number of cells (Fig. 9) and solutions per seed vs. the paper's counts.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.patches import Patch
from matplotlib.ticker import MaxNLocator

from jaxswarm.analysis.metrics import forward_fill_curves, mean_ci
from jaxswarm.analysis.table3 import Walk, paper_table3, seconds_per_step
from jaxswarm.classic.bounds import makespan_lower_bound
from jaxswarm.store.files import atomic_write
from jaxswarm.store.runs import RunData, finished_experiments, load_run

DPI = 110
SIZES = {  # inches (width, height); the PNG is SIZE x DPI pixels
    "grid": (6.0, 5.4),
    "coverage": (8.0, 5.0),
    "heatmap": (11.0, 4.6),
    "steps": (8.0, 6.0),
    "pa": (8.0, 5.0),
    "time_vs_cells": (15.0, 8.5),
    "solutions": (15.0, 6.0),
    "learning_curve": (12.0, 7.0),
}
STYLE = {
    "font.size": 11,
    "axes.titlesize": 12,
    "axes.labelsize": 11,
    "legend.fontsize": 9,
    "xtick.labelsize": 10,
    "ytick.labelsize": 10,
}
RUN_FIGURES = ("grid", "coverage", "heatmap", "steps", "pa")


def _figure(kind: str, **kwargs) -> Figure:
    """A figure outside pyplot: no GUI backend, nothing global to close."""
    return Figure(figsize=SIZES[kind], dpi=DPI, layout="constrained", **kwargs)


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=DPI, format="png"))


def _seeds_note(run: RunData) -> str:
    m = run.metrics["solved"]
    return f"{m.shape[0]} seeds x {m.shape[1]} episodes"


def _band(ax, x, values, color, label, axis=0):
    """Median line and interquartile band of ``values`` along ``axis`` (the seeds)."""
    low, median, high = np.nanpercentile(values, [25, 50, 75], axis=axis)
    ax.plot(x, median, color=color, lw=2, label=f"{label}: median")
    ax.fill_between(x, low, high, color=color, alpha=0.25, lw=0, label=f"{label}: IQR")


# ---------------------------------------------------------------------------- run figures ---


def plot_grid(run: RunData, path: Path) -> Path:
    """Fig. 1c: visitable cells white, non-visitable grey, start black."""

    visitable = np.asarray(run.paths["visitable"], bool)
    start = np.asarray(run.paths["start"]).reshape(-1, 2)
    rows, cols = visitable.shape
    codes = np.where(visitable, 0, 1)
    codes[start[:, 0], start[:, 1]] = 2
    with matplotlib.rc_context(STYLE):
        fig = _figure("grid")
        ax = fig.add_subplot()
        cmap = ListedColormap(["white", "0.6", "black"])
        ax.pcolormesh(
            np.arange(cols + 1) - 0.5,
            np.arange(rows + 1) - 0.5,
            codes,
            cmap=cmap,
            vmin=0,
            vmax=2,
            edgecolors="0.3" if rows * cols <= 900 else "none",
            linewidth=0.6,
        )
        ax.set_xlim(-0.5, cols - 0.5)
        ax.set_ylim(rows - 0.5, -0.5)  # row 0 at the top
        ax.set_aspect("equal")
        _cell_ticks(ax, rows, cols)
        ax.set_xlabel("col (cell index)")
        ax.set_ylabel("row (cell index)")
        cells = ", ".join(f"({r}, {c})" for r, c in sorted({tuple(s) for s in start.tolist()}))
        ax.set_title(f"Grid map {rows}x{cols}: {int(visitable.sum())} visitable cells")
        ax.legend(
            handles=[
                Patch(facecolor="white", edgecolor="0.3", label="visitable"),
                Patch(facecolor="0.6", edgecolor="0.3", label="non-visitable"),
                Patch(facecolor="black", label=f"start {cells}"),
            ],
            loc="upper center",
            bbox_to_anchor=(0.5, -0.12),
            ncol=3,
            frameon=False,
        )
        return _save(fig, path)


def _cell_ticks(ax, rows: int, cols: int) -> None:
    for axis, n in ((ax.xaxis, cols), (ax.yaxis, rows)):
        step = max(1, math.ceil(n / 12))
        axis.set_ticks(range(0, n, step))


def _coverage_curves(run: RunData, episode_of_seed: np.ndarray) -> tuple[np.ndarray, int]:
    """(S', T + 1) coverage share after each step for one episode per seed (-1: skipped), and
    the last step any of them played."""
    curve = np.asarray(run.paths["curve"])  # (S, E, T)
    steps = run.metrics["steps"]  # (S, E)
    visitable = np.asarray(run.paths["visitable"], bool)
    start = np.asarray(run.paths["start"]).reshape(-1, 2)
    starts = len({tuple(s) for s in start.tolist()})
    filled = forward_fill_curves(curve, steps)
    seeds = np.flatnonzero(episode_of_seed >= 0)
    chosen = filled[seeds, episode_of_seed[seeds]]  # (S', T)
    chosen = np.concatenate([np.full((seeds.size, 1), starts), chosen], axis=1)
    last = int(steps[seeds, episode_of_seed[seeds]].max()) if seeds.size else 0
    return chosen / visitable.sum(), last


def plot_coverage(run: RunData, path: Path) -> Path:
    """Fig. 5: coverage share vs. agent actions in the episode, median and IQR across seeds."""
    k = run.cfg.num_uavs
    seeds, episodes = run.metrics["solved"].shape
    best = np.asarray(run.paths["best_episode"]).astype(int)
    last = np.full(seeds, episodes - 1)
    with matplotlib.rc_context(STYLE):
        fig = _figure("coverage")
        ax = fig.add_subplot()
        horizon = 1
        for episode_of_seed, color, name in (
            (last, "tab:blue", f"last episode ({episodes})"),
            (best, "tab:orange", "best episode of each seed"),
        ):
            share, played = _coverage_curves(run, episode_of_seed)
            if not share.size:
                continue
            horizon = max(horizon, played)
            x = np.arange(share.shape[1]) * k
            _band(ax, x, 100 * share, color, name)
        n = int(np.asarray(run.paths["visitable"]).sum())
        t = np.arange(horizon + 1)
        starts = len({tuple(s) for s in np.asarray(run.paths["start"]).reshape(-1, 2).tolist()})
        ideal = np.minimum(1.0, (starts + k * t) / n)
        ax.plot(t * k, 100 * ideal, "k:", lw=1.5, label="bound: every action finds a new cell")
        ax.set_xlim(0, horizon * k * 1.02)
        ax.set_ylim(0, 102)
        ax.set_xlabel(f"agent actions in the episode ({k} per step)")
        ax.set_ylabel("coverage (% of visitable cells)")
        ax.set_title(f"Coverage vs. actions: {run.title} ({_seeds_note(run)})")
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right")
        return _save(fig, path)


def best_seed(run: RunData) -> int:
    """The seed whose best episode is best: solved in the fewest steps, else most cells."""
    if "best_score" in run.paths:
        return int(np.argmax(run.paths["best_score"]))
    best_ep = np.maximum(np.asarray(run.paths["best_episode"]).astype(int), 0)
    seeds = np.arange(best_ep.size)
    solved = run.metrics["solved"][seeds, best_ep]
    steps = run.metrics["steps"][seeds, best_ep]
    visited = run.metrics["visited"][seeds, best_ep]
    score = np.where(solved, 1_000_000 - steps, visited)
    return int(np.argmax(score))


def visit_counts(path: np.ndarray, rows: int, cols: int) -> np.ndarray:
    """(k, rows, cols) arrivals per cell along ``path (T + 1, k, 2)``: the start counts once and
    a blocked move (the UAV stays) is not a new visit."""
    k = path.shape[1]
    counts = np.zeros((k, rows, cols), np.int64)
    for uav in range(k):
        cells = path[:, uav]
        moved = np.ones(len(cells), bool)
        moved[1:] = np.any(cells[1:] != cells[:-1], axis=1)
        np.add.at(counts[uav], (cells[moved, 0], cells[moved, 1]), 1)
    return counts


def plot_heatmap(run: RunData, path: Path) -> Path:
    """Fig. 7: visits per cell in the best episode (all UAVs, and per UAV)."""
    seed = best_seed(run)
    episode = int(run.paths["best_episode"][seed])
    steps = int(run.paths["best_steps"][seed])
    trail = np.asarray(run.paths["best_path"][seed, : steps + 1])
    visitable = np.asarray(run.paths["visitable"], bool)
    rows, cols = visitable.shape
    counts = visit_counts(trail, rows, cols)
    k = counts.shape[0]
    panels = [("all UAVs", counts.sum(axis=0))]
    if k > 1:
        panels += [(f"UAV {u}", counts[u]) for u in range(k)]
    solved = bool(run.metrics["solved"][seed, max(episode, 0)])
    outcome = f"solved in {steps} steps" if solved else f"unsolved after {steps} steps"
    with matplotlib.rc_context(STYLE):
        fig = _figure("heatmap")
        axes = fig.subplots(1, len(panels), squeeze=False)[0]
        top = max(1, int(counts.sum(axis=0).max()))
        image = None
        for ax, (name, grid) in zip(axes, panels, strict=True):
            shown = np.ma.masked_where(~visitable, grid)
            image = ax.imshow(shown, cmap="viridis", vmin=0, vmax=top, interpolation="nearest")
            ax.imshow(
                np.ma.masked_where(visitable, np.ones_like(grid)),
                cmap="Greys",
                vmin=0,
                vmax=2.5,
                interpolation="nearest",
            )
            if rows * cols <= 150:
                for r in range(rows):
                    for c in range(cols):
                        if visitable[r, c]:
                            value = int(grid[r, c])
                            color = "white" if value < 0.6 * top else "black"
                            size = 10 if rows * cols <= 49 and len(panels) <= 2 else 8
                            ax.text(c, r, str(value), ha="center", va="center", color=color,
                                    fontsize=size)  # fmt: skip
            _cell_ticks(ax, rows, cols)
            ax.set_title(name)
            ax.set_xlabel("col")
        axes[0].set_ylabel("row")
        bar = fig.colorbar(image, ax=list(axes), label="visits (arrivals) per cell", shrink=0.9)
        bar.locator = MaxNLocator(integer=True)
        bar.update_ticks()
        fig.suptitle(
            f"Visits in the best episode: {run.title}, seed {seed}, episode {episode + 1}, "
            f"{outcome}"
        )
        return _save(fig, path)


def plot_steps(run: RunData, path: Path) -> Path:
    """Fig. 8: steps per episode (the makespan when solved), median and IQR across seeds;
    unsolved episodes sit at the step budget, marked with a red x."""
    steps = run.metrics["steps"].astype(float)
    solved = run.metrics["solved"]
    seeds, episodes = steps.shape
    x = np.arange(1, episodes + 1)
    budget = run.cfg.step_budget
    cells = int(np.asarray(run.paths["visitable"]).sum())
    bound = makespan_lower_bound(cells, run.cfg.num_uavs)
    per_step, _ = seconds_per_step()
    with matplotlib.rc_context(STYLE):
        fig = _figure("steps")
        top, bottom = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [3, 1]})
        jitter = (np.random.default_rng(0).random(steps.shape) - 0.5) * 0.3
        xs = x[None, :] + jitter
        top.scatter(xs[solved], steps[solved], s=10, color="tab:blue", alpha=0.35, lw=0,
                    label="one seed, solved")  # fmt: skip
        if (~solved).any():
            top.scatter(xs[~solved], steps[~solved], s=22, color="tab:red", marker="x",
                        alpha=0.6, label="one seed, unsolved (at the budget)")  # fmt: skip
        _band(top, x, steps, "black", "all seeds")
        top.axhline(budget, color="tab:red", ls="--", lw=1, label=f"step budget {budget}")
        top.axhline(bound, color="tab:green", ls=":", lw=1.5, label=f"lower bound {bound}")
        top.set_yscale("log")
        top.set_ylim(max(0.5, bound / 1.5), budget * 6)  # room for the legend above the budget
        top.set_ylabel("steps in the episode")
        top.grid(alpha=0.3, which="both")
        minutes = top.secondary_yaxis(
            "right", functions=(lambda s: s * per_step / 60, lambda m: m * 60 / per_step)
        )
        minutes.set_ylabel(f"flight time (min, {per_step:.2f} s/step)")
        top.legend(loc="upper right", ncol=2)
        top.set_title(f"Steps to solution per episode: {run.title} ({_seeds_note(run)})")
        bottom.bar(x, 100 * solved.mean(axis=0), color="tab:blue", alpha=0.7)
        bottom.set_ylim(0, 100)
        bottom.set_ylabel("seeds solved (%)")
        bottom.set_xlabel("episode")
        bottom.grid(alpha=0.3)
        return _save(fig, path)


def plot_pa(run: RunData, path: Path) -> Path:
    """Fig. 10: PA = valid / total actions per UAV over episodes, median and IQR across seeds."""
    va = run.metrics["va_uav"]  # (S, E, k)
    ta = run.metrics["ta_uav"]
    seeds, episodes, k = va.shape
    x = np.arange(1, episodes + 1)
    colors = matplotlib.colormaps["tab10"].colors
    with matplotlib.rc_context(STYLE):
        fig = _figure("pa")
        ax = fig.add_subplot()
        for uav in range(k):
            share = 100 * va[..., uav] / np.maximum(ta[..., uav], 1)
            _band(ax, x, share, colors[uav % 10], f"UAV {uav}")
        overall = 100 * run.metrics["va"] / np.maximum(run.metrics["ta"], 1)
        ax.plot(x, np.median(overall, axis=0), "k--", lw=1.5, label="all UAVs: median")
        ax.set_xlabel("episode")
        ax.set_ylabel("PA: actions finding a new cell (%)")
        ax.set_ylim(0, 100)
        ax.set_xlim(1, max(episodes, 2))
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", ncol=2)
        ax.set_title(f"Valid actions per UAV: {run.title} ({_seeds_note(run)})")
        return _save(fig, path)


PLOTTERS = {
    "grid": plot_grid,
    "coverage": plot_coverage,
    "heatmap": plot_heatmap,
    "steps": plot_steps,
    "pa": plot_pa,
}


def plot_run(run_dir: str | Path, out: str | Path | None = None) -> list[Path]:
    """The per-run figures of a run folder into ``out`` (default ``<run>/figures``)."""
    run = load_run(run_dir)
    out = Path(out) if out is not None else Path(run_dir) / "figures"
    return [PLOTTERS[name](run, out / f"{name}.png") for name in RUN_FIGURES]


# ------------------------------------------------------------------ a learned-coverage run ---

LEARNING_CURVE = "learning_curve.csv"


def read_learning_curve(run_dir: Path) -> dict[str, dict[str, np.ndarray]]:
    """``learning_curve.csv`` of a pqn run folder -> per task: ``agent_steps`` (E,) and
    ``makespan`` (S, E) with +inf where the greedy episode did not finish."""
    by: dict[str, dict[tuple[int, int], tuple[int, float]]] = {}
    with open(run_dir / LEARNING_CURVE, newline="") as f:
        for r in csv.DictReader(f):
            span = float(r["makespan"]) if r["finished"] == "1" else math.inf
            by.setdefault(r["task"], {})[(int(r["seed"]), int(r["eval"]))] = (
                int(r["agent_steps"]),
                span,
            )
    curves = {}
    for task, cells in by.items():
        seeds = 1 + max(s for s, _ in cells)
        evals = 1 + max(e for _, e in cells)
        spans = np.full((seeds, evals), math.inf)
        steps = np.zeros(evals)
        for (s, e), (n, span) in cells.items():
            spans[s, e], steps[e] = span, max(steps[e], n)
        curves[task] = {"agent_steps": steps, "makespan": spans}
    return curves


def plot_learning_curve(
    run_dir: str | Path, path: Path, baselines: Callable[[Path, dict], None] | None = None
) -> Path:
    """Greedy makespan (median over seeds, interquartile band; unfinished episodes at the budget)
    against agent-steps per seed, per eval task, with the lower bound, the classic planner and the
    nearest-frontier heuristic as lines (their values in the legend: they often coincide). The
    y axis spans the greedy curve and those lines; a random walk above it is an arrow at the top
    edge with its makespan, not a line that would squash the rest into the bottom.
    ``baselines(run_dir, row)`` (``evaluate.learned.baselines_of_run``) brings a summary row of
    an older run up to today's baselines; None plots the rows as written."""
    run_dir = Path(run_dir)
    curves = read_learning_curve(run_dir)
    rows = {r["task"]: r for r in json.loads((run_dir / "summary.json").read_text())["rows"]}
    names = list(curves)[:12]
    cols = min(3, len(names))
    grid_rows = math.ceil(len(names) / cols)
    with matplotlib.rc_context(STYLE):
        fig = _figure("learning_curve")
        axes = np.atleast_1d(fig.subplots(grid_rows, cols, squeeze=False)).ravel()
        for ax, name in zip(axes, names, strict=False):
            c, r = curves[name], rows.get(name, {})
            if r and baselines is not None:
                baselines(run_dir, r)
            budget = r.get("budget") or np.nanmax(
                np.where(np.isfinite(c["makespan"]), c["makespan"], 0)
            )
            shown = np.minimum(c["makespan"], budget)  # unfinished at the budget
            q1, med, q3 = np.percentile(shown, [25, 50, 75], axis=0)
            x = c["agent_steps"]
            ax.fill_between(x, q1, q3, color="tab:blue", alpha=0.25, linewidth=0)
            ax.plot(x, med, color="tab:blue", marker=".", label="greedy (median, IQR)")
            top = float(np.max(q3))
            lines = (  # drawn widest first, so that coinciding lines all stay visible
                ("bound", dict(color="black", linestyle="-", linewidth=3.0, alpha=0.35)),
                ("classic", dict(color="tab:green", linestyle="--", linewidth=1.6)),
                ("frontier", dict(color="tab:purple", linestyle=(0, (1, 2)), linewidth=1.6)),
            )
            names_of = {"bound": "lower bound", "classic": "classic planner"}
            names_of["frontier"] = "nearest frontier"
            for key, style in lines:
                if r.get(key) is not None and math.isfinite(r[key]):
                    ax.axhline(r[key], label=f"{names_of[key]} ({r[key]:g})", **style)
                    top = max(top, float(r[key]))
            if top >= budget:  # unfinished episodes are drawn at the budget: show where it is
                ax.axhline(budget, color="tab:red", linewidth=0.8, alpha=0.5, label="budget")
            ax.set_ylim(0, top * 1.08)
            walk = r.get("walk_median")
            if walk is not None and math.isfinite(walk) and walk <= top * 1.08:
                ax.axhline(walk, color="grey", linestyle="-.", label=f"random walk ({walk:g})")
            elif walk is not None:
                text = "did not finish" if not math.isfinite(walk) else f"{walk:g} steps"
                ax.annotate(
                    f"random walk (median): {text}",
                    xy=(0.99, 1.0),
                    xytext=(0.99, 0.86),
                    xycoords="axes fraction",
                    ha="right",
                    va="center",
                    color="dimgrey",
                    fontsize=9,
                    arrowprops=dict(arrowstyle="->", color="dimgrey"),
                )
            finished = np.mean(np.isfinite(c["makespan"][:, -1]))
            ax.set_title(f"{name}: {finished:.0%} of seeds finish at the end", fontsize=10)
            ax.set_xlabel("agent-steps per seed")
            ax.set_ylabel("makespan (steps)")
            ax.legend(loc="center right", fontsize=8)
        for ax in axes[len(names) :]:
            ax.set_visible(False)
        fig.suptitle(f"Greedy makespan while training ({_seeds_of(curves)} seeds)")
        return _save(fig, path)


def _seeds_of(curves: dict[str, dict[str, np.ndarray]]) -> int:
    return next(iter(curves.values()))["makespan"].shape[0] if curves else 0


# -------------------------------------------------------------------------- sweep figures ---


def _sweep_lines(runs: list[RunData]) -> dict[str, dict[tuple[str, int], list[RunData]]]:
    """preset -> (controller, uavs) -> runs sorted by cells."""
    by: dict[str, dict[tuple[str, int], list[RunData]]] = {}
    for run in runs:
        preset = run.experiment.get("preset", "?") if run.experiment else "run"
        key = (run.cfg.controller, run.cfg.num_uavs)
        by.setdefault(preset, {}).setdefault(key, []).append(run)
    for lines in by.values():
        for key in lines:
            lines[key].sort(key=lambda r: r.cfg.rows * r.cfg.cols)
    return by


def _line_name(controller: str, k: int) -> str:
    return "baseline (1 UAV)" if k == 1 else f"{controller}, {k} UAVs"


def _line_style(controller: str, k: int) -> dict:
    colors = {("global", 1): "black", ("global", 2): "tab:blue", ("global", 3): "tab:cyan"}
    colors |= {("per-uav", 2): "tab:red", ("per-uav", 3): "tab:orange"}
    marker = "o" if controller == "global" else "s"
    return {"color": colors.get((controller, k), "tab:gray"), "marker": marker}


def _presets_order(by: dict) -> list[str]:
    known = [p for p in ("paper", "original-code", "improved") if p in by]
    return known + sorted(p for p in by if p not in known)


def plot_time_vs_cells(runs: list[RunData], path: Path) -> Path:
    """Fig. 9: median best makespan per map for each controller/UAV count; below, the growth
    relative to the smallest map beside the number of cells normalised the same way."""
    by = _sweep_lines(runs)
    presets = _presets_order(by)
    with matplotlib.rc_context(STYLE):
        fig = _figure("time_vs_cells")
        axes = fig.subplots(2, max(1, len(presets)), squeeze=False)
        for j, preset in enumerate(presets):
            top, bottom = axes[0, j], axes[1, j]
            all_cells: set[int] = set()
            for (controller, k), line in sorted(
                by[preset].items(), key=lambda i: (i[0][1], i[0][0])
            ):
                cells = np.array([r.cfg.rows * r.cfg.cols for r in line])
                medians = np.array(
                    [np.nanmedian(r.best_makespan) if np.isfinite(r.best_makespan).any()
                     else np.nan for r in line]
                )  # fmt: skip
                style = _line_style(controller, k)
                name = _line_name(controller, k)
                top.plot(cells, medians, label=name, lw=1.8, **style)
                ok = np.isfinite(medians)
                if ok.any():
                    first = medians[ok][0]
                    bottom.plot(cells[ok], medians[ok] / first, label=name, lw=1.8, **style)
                all_cells |= set(cells.tolist())
            if all_cells:
                c = np.array(sorted(all_cells))
                bottom.plot(c, c / c[0], "k--", lw=2, label="cells (normalised)")
                top.set_xticks(c)
                bottom.set_xticks(c)
            top.set_title(f"preset {preset}")
            top.set_ylabel("median best makespan (steps)")
            bottom.set_ylabel("growth vs. smallest map (x)")
            bottom.set_xlabel("cells in the map")
            for ax in (top, bottom):
                ax.grid(alpha=0.3)
            top.legend(loc="upper left")
            bottom.legend(loc="upper left")
        fig.suptitle("Time to solution vs. number of cells (median over seeds of each seed's best)")
        return _save(fig, path)


def plot_solutions(runs: list[RunData], path: Path, walk: Walk) -> Path:
    """Solutions per seed (mean, 95% CI) per map for each line, with the paper's counts and
    ``walk``'s chance baseline."""
    by = _sweep_lines(runs)
    presets = _presets_order(by)
    paper = paper_table3()
    with matplotlib.rc_context(STYLE):
        fig = _figure("solutions")
        axes = fig.subplots(1, max(1, len(presets)), squeeze=False)[0]
        for ax, preset in zip(axes, presets, strict=False):
            for (controller, k), line in sorted(
                by[preset].items(), key=lambda i: (i[0][1], i[0][0])
            ):
                cells = np.array([r.cfg.rows * r.cfg.cols for r in line])
                stats = np.array([mean_ci(r.found) for r in line]) / np.array(
                    [[r.cfg.episodes] for r in line]
                )
                stats = 100 * np.clip(stats, 0, 1)
                style = _line_style(controller, k)
                ax.errorbar(
                    cells, stats[:, 0], yerr=[stats[:, 0] - stats[:, 1], stats[:, 2] - stats[:, 0]],
                    capsize=3, lw=1.8, label=f"{_line_name(controller, k)} (ours)", **style,
                )  # fmt: skip
                name = "baseline" if k == 1 else controller
                ref = [
                    (p.cells, 100 * p.solutions / p.episodes)
                    for p in paper
                    if p.controller == name and p.uavs == k
                ]
                if ref:
                    rx, ry = zip(*ref, strict=True)
                    ax.plot(rx, ry, ls=":", mfc="none", color=style["color"],
                            marker=style["marker"], ms=8)  # fmt: skip
            _plot_random_walk(ax, [r for line in by[preset].values() for r in line], walk)
            ax.plot([], [], "k:", marker="o", mfc="none", label="paper (one run; hollow)")
            episodes = sorted({r.cfg.episodes for line in by[preset].values() for r in line})
            ax.set_title(f"preset {preset} ({', '.join(map(str, episodes))} episodes)")
            ax.set_xlabel("cells in the map")
            ax.set_ylabel("episodes solved per seed (%)")
            ax.set_ylim(-2, 102)
            ax.grid(alpha=0.3)
        seen: dict[str, object] = {}  # one legend for all panels, below them, off the data
        for ax in axes:
            for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
                seen.setdefault(label, handle)
        fig.legend(list(seen.values()), list(seen), loc="outside lower center", ncol=5)
        fig.suptitle(
            "Share of episodes solved per seed (mean, 95% t-CI across seeds) vs. the paper's run "
            "and a random walk"
        )
        return _save(fig, path)


def _plot_random_walk(ax, runs: list[RunData], walk: Walk) -> None:
    """The chance baseline (``walk``: ``evaluate.walk.random_walk``) per UAV count, as dashed grey
    lines."""
    shapes = {}
    for r in runs:
        shapes.setdefault(r.cfg.num_uavs, {}).setdefault(r.cfg.rows * r.cfg.cols, r.cfg)
    greys = {1: "0.15", 2: "0.45", 3: "0.7"}
    for k, by_cells in sorted(shapes.items()):
        cells = np.array(sorted(by_cells))
        share = [100 * walk(by_cells[c])[0].mean() / by_cells[c].episodes for c in cells]
        ax.plot(cells, share, ls="--", lw=1.3, color=greys.get(k, "0.5"),
                label=f"random walk, {k} UAV{'s' if k > 1 else ''}")  # fmt: skip


def plot_sweep(
    sweep_dir: str | Path, out: str | Path | None = None, *, walk: Walk, experiments: bool = True
) -> list[Path]:
    """Sweep-level figures (with ``walk``'s chance baseline) and (``experiments``) the run figures
    of every finished experiment."""
    sweep_dir = Path(sweep_dir)
    out = Path(out) if out is not None else sweep_dir / "figures"
    folders = finished_experiments(sweep_dir)
    if not folders:
        raise ValueError(f"{sweep_dir}: no finished experiments to plot")
    runs = [load_run(f) for f in folders]
    written = [
        plot_time_vs_cells(runs, out / "time_vs_cells.png"),
        plot_solutions(runs, out / "solutions.png", walk),
    ]
    if experiments:
        for run in runs:
            for name in RUN_FIGURES:
                written.append(PLOTTERS[name](run, out / run.path.name / f"{name}.png"))
    return written
