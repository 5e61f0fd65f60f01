"""The paper's Table 3 beside a sweep folder's results, with the chance baseline (host only)."""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from jaxswarm.analysis.metrics import (
    LOCKSTEP_NOTE,
    UNTRAINED_NOTE,
    greedy_stats,
    makespan_text,
    mean_ci,
)
from jaxswarm.analysis.stats import (
    bootstrap_slope,
    holm,
    loglog_slope,
    mann_whitney,
    spearman_exact,
)
from jaxswarm.classic.bounds import makespan_lower_bound
from jaxswarm.config import TrainConfig
from jaxswarm.geo import drone
from jaxswarm.store.files import atomic_write_text
from jaxswarm.store.runs import RunData, finished_experiments, load_run

PAPER_EPISODES = 30
PRESET_ORDER = ("paper", "original-code", "improved")


class TableError(ValueError):
    """A sweep folder that cannot be tabulated; one line naming it."""


@dataclass(frozen=True)
class PaperRow:
    map: str
    controller: str  # baseline | per-uav | global
    uavs: int
    solutions: int
    episodes: int
    min_time_s: int
    min_time: str

    @property
    def rows_cols(self) -> tuple[int, int]:
        rows, cols = self.map.split("x")
        return int(rows), int(cols)

    @property
    def cells(self) -> int:
        rows, cols = self.rows_cols
        return rows * cols

    @property
    def our_controller(self) -> str:
        return "global" if self.controller == "baseline" else self.controller


def paper_table3() -> list[PaperRow]:
    """The paper's Table 3 (``jaxswarm/data/paper_table3.csv``)."""
    text = resources.files("jaxswarm.data").joinpath("paper_table3.csv").read_text()
    rows = []
    for r in csv.DictReader(io.StringIO(text)):
        h, m, s = (int(v) for v in r["min_solution_time"].split(":"))
        rows.append(
            PaperRow(
                r["map"],
                r["controller"],
                int(r["uavs"]),
                int(r["solutions_found"]),
                int(r["episodes"]),
                3600 * h + 60 * m + s,
                r["min_solution_time"],
            )
        )
    return rows


def seconds_per_step() -> tuple[float, str]:
    """Flight seconds per simultaneous step for the default drones, and how it was derived."""
    drones = drone.default_drones()
    cell = drone.swarm_cell_size_m(drones)
    derivation = drone.step_budget(drones, cell, drone.DEFAULT_PHOTO_STOP_S)
    slowest = max(derivation.per_drone, key=lambda d: d.seconds_per_step)
    note = (
        f"makespan x (cell length {derivation.cell_length_m:.2f} m / "
        f"{slowest.speed_m_s:g} m/s + {derivation.photo_stop_s:g} s photo stop) = makespan x "
        f"{slowest.seconds_per_step:.3f} s (default drones {slowest.name}, cell "
        f"{cell[0]:.2f} x {cell[1]:.2f} m from jaxswarm.geo.drone.swarm_cell_size_m)"
    )
    return slowest.seconds_per_step, note


def _clock(seconds: float | None) -> str:
    if seconds is None or not math.isfinite(seconds):
        return "-"
    seconds = int(round(seconds))
    return f"{seconds // 3600:02d}:{seconds % 3600 // 60:02d}:{seconds % 60:02d}"


def _num(value: Any, digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if isinstance(value, float) and value.is_integer() and digits == 0:
        return str(int(value))
    return f"{value:.{digits}f}" if isinstance(value, float) else str(value)


def _table_runs(out: Path) -> tuple[list[str], dict[tuple[str, int, int, int, str], RunData]]:
    """Presets (plan order) and the finished experiments keyed by (preset, rows, cols, k, ctrl)."""
    presets: list[str] = []
    plan = out / "plan.json"
    if plan.is_file():
        content = json.loads(plan.read_text())
        shared = {
            e["preset"] for e in content.get("experiments", []) if e["controller"] == "shared"
        }
        presets = [p for p in content.get("presets", []) if p not in shared]  # pqn: coverage.md
    runs: dict[tuple[str, int, int, int, str], RunData] = {}
    for folder in finished_experiments(out):
        if not (folder / "metrics.csv").is_file():  # another learner's experiment (pqn)
            continue
        run = load_run(folder)
        preset = run.experiment.get("preset", "?")
        c = run.cfg
        key = (preset, c.rows, c.cols, c.num_uavs, c.controller)
        runs.setdefault(key, run)  # first in id order when an extra axis makes several
        if preset not in presets:
            presets.append(preset)
    known = [p for p in PRESET_ORDER if p in presets]
    return known + [p for p in presets if p not in known], runs


# the chance baseline of an experiment: ``(solutions per seed (seeds,), makespans of every solved
# episode)`` for its config; ``evaluate.walk.random_walk`` computes it (jitted), the callers pass it
Walk = Callable[[TrainConfig], tuple[np.ndarray, np.ndarray]]


def table3_rows(out: Path, walk: Walk) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """One dict per (preset, paper row): the paper's numbers beside ours (and ``walk``'s chance
    baseline), and the context."""
    out = Path(out)
    if not out.is_dir():
        raise TableError(f"sweep folder {out} does not exist")
    presets, runs = _table_runs(out)
    per_step, note = seconds_per_step()
    rows = []
    for preset in presets:
        for p in paper_table3():
            rows_, cols_ = p.rows_cols
            run = runs.get((preset, rows_, cols_, p.uavs, p.our_controller))
            row: dict[str, Any] = {
                "preset": preset,
                "map": p.map,
                "controller": p.controller,
                "uavs": p.uavs,
                "cells": p.cells,
                "lower_bound": makespan_lower_bound(p.cells, p.uavs),
                "paper_solutions": p.solutions,
                "paper_episodes": p.episodes,
                "paper_min_time": p.min_time,
                "paper_min_time_s": p.min_time_s,
                "status": "not run" if run is None else "done",
            }
            if run is not None:
                found = run.found
                mean, low, high = mean_ci(found)
                solved = np.concatenate(run.solved_makespans)
                best = float(solved.min()) if solved.size else None
                median = float(np.median(solved)) if solved.size else None
                row.update(
                    experiment=run.path.name,
                    seeds=int(found.size),
                    episodes=run.cfg.episodes,
                    solutions_mean=mean,
                    solutions_ci_low=low,
                    solutions_ci_high=high,
                    solutions_min=int(found.min()),
                    solutions_max=int(found.max()),
                    share_seeds_ge_paper=float(np.mean(found >= p.solutions)),
                    best_makespan=best,
                    median_makespan=median,
                    best_flight_s=None if best is None else best * per_step,
                    median_flight_s=None if median is None else median * per_step,
                    median_pa=float(np.median(run.pa)),
                )
                if "greedy" in run.summary:  # runs from before the greedy column lack it
                    g = greedy_stats(run.summary["greedy"])
                    row.update(
                        greedy_finished=g["finished"],
                        greedy_coverage_median=g["coverage_median"],
                        greedy_makespan_median=g["makespan_median"],
                        greedy_note=g["note"],
                    )
                walk_found, walk_solved = walk(run.cfg)
                walk_mean, walk_low, walk_high = mean_ci(walk_found)
                vs_walk = mann_whitney(found, walk_found)
                row.update(
                    walk_solutions_mean=walk_mean,
                    walk_solutions_ci_low=walk_low,
                    walk_solutions_ci_high=walk_high,
                    walk_best_makespan=float(walk_solved.min()) if walk_solved.size else None,
                    walk_median_makespan=(
                        float(np.median(walk_solved)) if walk_solved.size else None
                    ),
                    vs_walk_p=vs_walk.p,
                    vs_walk_effect=vs_walk.effect,
                )
            rows.append(row)
    for preset in presets:  # Holm over the finished experiments of a preset
        block = [r for r in rows if r["preset"] == preset and r["status"] == "done"]
        for r, adjusted in zip(block, holm([r["vs_walk_p"] for r in block]), strict=True):
            r["vs_walk_p_holm"] = adjusted
    return rows, {"presets": presets, "runs": runs, "seconds_per_step": per_step, "note": note}


def _tests_global_vs_per_uav(presets, runs) -> list[dict[str, Any]]:
    tests = []
    for preset in presets:
        block = []
        for p in paper_table3():
            if p.controller != "global":
                continue
            rows_, cols_ = p.rows_cols
            g = runs.get((preset, rows_, cols_, p.uavs, "global"))
            u = runs.get((preset, rows_, cols_, p.uavs, "per-uav"))
            row: dict[str, Any] = {"preset": preset, "map": p.map, "uavs": p.uavs}
            if g is None or u is None:
                row["status"] = "not run"
            else:
                found = mann_whitney(g.found, u.found)
                best_g = np.nan_to_num(g.best_makespan, nan=np.inf)
                best_u = np.nan_to_num(u.best_makespan, nan=np.inf)
                best = mann_whitney(best_g, best_u)
                row.update(
                    status="done",
                    seeds_global=found.n_a,
                    seeds_per_uav=found.n_b,
                    solutions_median_global=float(np.median(g.found)),
                    solutions_median_per_uav=float(np.median(u.found)),
                    solutions_u=found.u,
                    solutions_p=found.p,
                    solutions_effect=found.effect,
                    best_median_global=float(np.median(best_g)),
                    best_median_per_uav=float(np.median(best_u)),
                    best_u=best.u,
                    best_p=best.p,
                    best_effect=best.effect,
                )
            block.append(row)
        for metric in ("solutions", "best"):
            ps = [r.get(f"{metric}_p", math.nan) for r in block]
            for r, adj in zip(block, holm(ps), strict=True):
                if r["status"] == "done":
                    r[f"{metric}_p_holm"] = adj
        tests += block
    return tests


LINES = (("baseline", "global", 1), ("per-uav", "per-uav", 2), ("per-uav", "per-uav", 3))
LINES += (("global", "global", 2), ("global", "global", 3))


def _growth(presets, runs) -> list[dict[str, Any]]:
    paper = paper_table3()
    growth = []
    for preset in presets:
        for name, controller, k in LINES:
            maps = [p for p in paper if p.controller == name and p.uavs == k]
            cells, per_seed, medians = [], [], []
            for p in maps:
                run = runs.get((preset, *p.rows_cols, k, controller))
                if run is None:
                    continue
                solved = run.solved_makespans
                cells.append(p.cells)
                per_seed.append(solved)
                all_ = np.concatenate(solved)
                medians.append(float(np.median(all_)) if all_.size else math.nan)
            row: dict[str, Any] = {"preset": preset, "line": f"{name} {k} UAV(s)"}
            row["maps"] = sum(np.isfinite(medians))
            paper_slope = loglog_slope([p.cells for p in maps], [p.min_time_s for p in maps])
            row["paper_time_slope"] = paper_slope
            bound = [makespan_lower_bound(c, k) for c in cells]
            row["lower_bound_slope"] = loglog_slope(cells, bound) if len(cells) >= 2 else math.nan
            if row["maps"] >= 2:
                slope, low, high = bootstrap_slope(cells, per_seed)
                ok = np.isfinite(medians)
                rho, rho_p = spearman_exact(np.array(cells)[ok], np.array(medians)[ok])
                # each seed's best makespan, the analogue of the paper's minimum time; seeds
                # without a solution drop out
                best = [[s.min(keepdims=True) if s.size else s for s in ss] for ss in per_seed]
                best_slope, best_low, best_high = bootstrap_slope(cells, best)
                row.update(
                    slope=slope,
                    slope_low=low,
                    slope_high=high,
                    spearman_rho=rho,
                    spearman_p=rho_p,
                    best_slope=best_slope,
                    best_slope_low=best_low,
                    best_slope_high=best_high,
                )
            growth.append(row)
    return growth


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    columns: list[str] = []
    for row in rows:
        columns += [key for key in row if key not in columns]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow(
            {
                k: ("" if v is None or (isinstance(v, float) and math.isnan(v)) else v)
                for k, v in row.items()
            }
        )
    atomic_write_text(path, buffer.getvalue())


def write_table3(
    out: str | Path, dest: str | Path | None = None, *, walk: Walk
) -> tuple[Path, Path]:
    """``table3.md``, ``table3.csv`` and ``table3_tests.csv`` of the sweep folder ``out``, with
    ``walk``'s chance baseline (``evaluate.walk.random_walk``).

    They are written to ``dest`` (created if missing), by default ``out`` itself.
    """
    out = Path(out)
    rows, ctx = table3_rows(out, walk)
    tests = _tests_global_vs_per_uav(ctx["presets"], ctx["runs"])
    growth = _growth(ctx["presets"], ctx["runs"])
    md = _table3_markdown(rows, tests, growth, ctx)
    dest = out if dest is None else Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    atomic_write_text(dest / "table3.md", md)
    _write_csv(dest / "table3.csv", rows)
    _write_csv(dest / "table3_tests.csv", tests + growth)
    return dest / "table3.md", dest / "table3.csv"


_TABLE3_HEAD = (
    "| map | ANN | UAVs | paper solutions | paper min time | solutions/seed [95% CI] "
    "(min-max) | seeds >= paper | random walk [95% CI] | vs walk: P(L>W), p (Holm) | "
    "best / median makespan | flight time best / median | median PA | greedy: seeds "
    "finished, median coverage, median makespan | bound |"
)


def _table3_markdown(rows, tests, growth, ctx) -> str:
    lines = _intro_lines(ctx)
    if not ctx["presets"]:
        lines += ["No finished experiments in this folder.", ""]
    for preset in ctx["presets"]:
        lines += _preset_lines(preset, [r for r in rows if r["preset"] == preset])
    lines += _tests_lines(tests)
    lines += ["", _verdict(tests), ""]
    lines += _growth_lines(growth)
    return "\n".join(lines) + "\n"


def _intro_lines(ctx: dict[str, Any]) -> list[str]:
    return [
        "# Table 3 side by side",
        "",
        "Paper: one run of 30 episodes per row; its time is wall-clock compute time of the "
        "published code (not flight time). Ours: every seed is an independent run; "
        "solutions per seed are mean [95% t-CI across seeds] (min-max); makespan is simultaneous "
        "steps of a solved episode (best and median over all solved episodes of all seeds); "
        "'seeds >= paper' is the share of seeds whose solution count matches or beats the "
        "paper's count; PA = valid / total actions per seed, median across seeds; bound = "
        "ceil((cells - 1) / UAVs). Random walk: the chance baseline (jaxswarm.agents.rollout), "
        "every UAV moving uniformly at random with nothing learning, on the same map, budget, "
        "seeds and episodes: its solutions per seed, mean [95% t-CI]; 'vs walk' is the "
        "two-sided Mann-Whitney U test of the learner's solutions per seed against the walk's, "
        "P(L>W) = U / n^2 the chance that a learner seed solves more (0.5: no difference), "
        "Holm-adjusted over the finished experiments of a preset.",
        "",
        f"Flight time of a makespan for the default drones: {ctx['note']}.",
        "",
    ]


def _preset_lines(preset: str, block: list[dict[str, Any]]) -> list[str]:
    """One preset's section: the table of its experiments (``block``) and the notes under it."""
    done = [r for r in block if r["status"] == "done"]
    sizes = sorted({(r["seeds"], r["episodes"]) for r in done})
    size = ", ".join(f"{s} seeds x {e} episodes" for s, e in sizes) or "nothing run"
    lines = [f"## Preset `{preset}` ({size})", "", _TABLE3_HEAD, "|" + "---|" * 14]
    lines += [_experiment_row(r) for r in block]
    if done:
        sig = [r for r in done if r["vs_walk_p_holm"] < 0.05]
        more = sum(r["vs_walk_effect"] > 0.5 for r in sig)
        lines += [
            "",
            f"Against the random walk (Holm, 5%): the learner solves more episodes in {more}, "
            f"fewer in {len(sig) - more}, and no significantly different number in "
            f"{len(done) - len(sig)} of {len(done)} experiments.",
        ]
    lines += _greedy_notes(done)
    if any(r["status"] == "done" and r["episodes"] != PAPER_EPISODES for r in block):
        lines += ["", f"Note: episodes differ from the paper's {PAPER_EPISODES}."]
    lines.append("")
    return lines


def _experiment_row(r: dict[str, Any]) -> str:
    paper = f"{r['paper_solutions']} / {r['paper_episodes']}"
    start = f"| {r['map']} | {r['controller']} | {r['uavs']} | {paper} | "
    start += f"{r['paper_min_time']} | "
    if r["status"] != "done":
        return start + "not run |" + " |" * 7 + f" {r['lower_bound']} |"
    sol = (
        f"{r['solutions_mean']:.2f} / {r['episodes']} [{r['solutions_ci_low']:.2f}, "
        f"{r['solutions_ci_high']:.2f}] ({r['solutions_min']}-{r['solutions_max']})"
    )
    span = f"{_num(r['best_makespan'], 0)} / {_num(r['median_makespan'], 1)}"
    flight = f"{_clock(r['best_flight_s'])} / {_clock(r['median_flight_s'])}"
    share = f"{100 * r['share_seeds_ge_paper']:.0f}%"
    walk = (
        f"{r['walk_solutions_mean']:.2f} [{r['walk_solutions_ci_low']:.2f}, "
        f"{r['walk_solutions_ci_high']:.2f}]"
    )
    vs = f"{_num(r['vs_walk_effect'])}, {_p(r['vs_walk_p_holm'])}"
    return (
        start + f"{sol} | {share} | {walk} | {vs} | {span} | {flight} | "
        f"{r['median_pa']:.3f} | {_greedy_cell(r)} | {r['lower_bound']} |"
    )


def _greedy_notes(done: list[dict[str, Any]]) -> list[str]:
    """What the greedy column means, and the (L) and (U) marks that its cells use."""
    marks = {m for r in done for n, m in GREEDY_MARKS.items() if n in r.get("greedy_note", "")}
    lines = [
        "",
        "Greedy: each seed's final network flies one episode with no exploration and no "
        "learning (deterministic, so one episode per seed); its makespan median counts an "
        "unfinished seed as longer than any finished one.",
    ]
    if "(L)" in marks:
        lines.append(
            f"(L): {LOCKSTEP_NOTE}; the `improved` preset is the same learner with "
            "an own-position channel."
        )
    if "(U)" in marks:
        lines.append(f"(U): {UNTRAINED_NOTE}, so the network flown is untrained.")
    return lines


def _tests_lines(tests: list[dict[str, Any]]) -> list[str]:
    """The global-versus-per-UAV section: its explanation and one row per map/UAV pair."""
    lines = [
        "## Is a global network better than one per UAV?",
        "",
        "Two-sided Mann-Whitney U test across seeds (scipy.stats.mannwhitneyu), per map and UAV "
        "count: solutions found per seed, and best makespan per seed (a seed without a solution "
        "ranks last). U is the global sample's statistic; P(G>P) = U / (n_G n_P), the chance "
        "that a global seed scores higher (fewer steps is better for makespan, so there "
        "P(G>P) < 0.5 favours global). Holm-adjusted p over the 10 pairs of a preset.",
        "",
        "| preset | map | UAVs | solutions median G / P | U | p | p (Holm) | P(G>P) | "
        "best makespan median G / P | U | p | p (Holm) | P(G>P) |",
        "|" + "---|" * 13,
    ]
    for t in tests:
        start = f"| {t['preset']} | {t['map']} | {t['uavs']} | "
        if t["status"] != "done":
            lines.append(start + "not run |" + " |" * 9)
            continue
        lines.append(
            start + f"{_num(t['solutions_median_global'], 1)} / "
            f"{_num(t['solutions_median_per_uav'], 1)} | {t['solutions_u']:.1f} | "
            f"{_p(t['solutions_p'])} | {_p(t['solutions_p_holm'])} | "
            f"{_num(t['solutions_effect'])} | {_span(t['best_median_global'])} / "
            f"{_span(t['best_median_per_uav'])} | {t['best_u']:.1f} | {_p(t['best_p'])} | "
            f"{_p(t['best_p_holm'])} | {_num(t['best_effect'])} |"
        )
    return lines


def _growth_lines(growth: list[dict[str, Any]]) -> list[str]:
    """The growth section: the slope of makespan on cells per preset and line."""
    lines = [
        "## How does the time to solution grow with the number of cells?",
        "",
        "Slope a of log(median makespan over solved episodes) on log(cells) across maps "
        "(time ~ cells^a), with a 95% percentile bootstrap CI (1000 resamples of seeds within "
        "each map), and Spearman's rank correlation of cells and median makespan (exact "
        "permutation p over the maps: with 4 maps it cannot go below 0.083, with 5 below "
        "0.017). a > 1: grows "
        "faster than the number of cells (the paper's claim, from its compute times: "
        "'paper slope'); the lower bound's own slope is shown for reference. The median over "
        "all solved episodes is censored by the step budget (a solved episode fits in it), "
        "which flattens the slope where solutions get rare; the best-per-seed slope fits the "
        "median over seeds of each seed's best makespan (the analogue of the paper's minimum "
        "time; seeds without a solution drop out), bootstrapped the same way.",
        "",
        "| preset | line | maps | slope a [95% CI] | Spearman rho (p) | best-per-seed slope "
        "[95% CI] | paper slope | bound slope |",
        "|" + "---|" * 8,
    ]
    for g in growth:
        if "slope" in g:
            slope = f"{_num(g['slope'])} [{_num(g['slope_low'])}, {_num(g['slope_high'])}]"
            rho = f"{_num(g['spearman_rho'])} ({_p(g['spearman_p'])})"
            best = (
                f"{_num(g['best_slope'])} [{_num(g['best_slope_low'])}, "
                f"{_num(g['best_slope_high'])}]"
            )
        else:
            slope, rho, best = "not enough maps solved", "-", "-"
        lines.append(
            f"| {g['preset']} | {g['line']} | {g['maps']} | {slope} | {rho} | {best} | "
            f"{_num(g['paper_time_slope'])} | {_num(g['lower_bound_slope'])} |"
        )
    return lines


GREEDY_MARKS = {LOCKSTEP_NOTE: "(L)", UNTRAINED_NOTE: "(U)"}


def _greedy_cell(row: dict[str, Any]) -> str:
    """``finished/seeds, coverage%, makespan`` with (L) lockstep and (U) untrained marks."""
    if "greedy_finished" not in row:
        return "not recorded"
    span = row["greedy_makespan_median"]
    text = f"{row['greedy_finished']}/{row['seeds']}, {100 * row['greedy_coverage_median']:.0f}%, "
    text += makespan_text(span)
    marks = [mark for note, mark in GREEDY_MARKS.items() if note in row["greedy_note"]]
    return " ".join([text, *marks])


def _p(value: float | None) -> str:
    if value is None or not math.isfinite(value):
        return "-"
    return f"{value:.2g}" if value >= 1e-3 else f"{value:.1e}"


def _span(value: float) -> str:
    return "unsolved" if not math.isfinite(value) else _num(value, 1)


def _verdict(tests: list[dict[str, Any]]) -> str:
    done = [t for t in tests if t["status"] == "done"]
    if not done:
        return "No map/UAV pair has both controllers run yet."
    parts = []
    for metric, better_high, name in (
        ("solutions", True, "solutions per seed"),
        ("best", False, "best makespan"),
    ):
        sig = [t for t in done if t.get(f"{metric}_p_holm", 1.0) < 0.05]
        wins = sum((t[f"{metric}_effect"] > 0.5) == better_high for t in sig)
        parts.append(
            f"{name}: global better in {wins}, per-UAV better in {len(sig) - wins}, no "
            f"significant difference in {len(done) - len(sig)} of {len(done)} pairs"
        )
    return "At 5% (Holm): " + "; ".join(parts) + "."
