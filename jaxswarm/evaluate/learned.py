"""The learned-coverage table of a pqn sweep folder (host only): one row per Table 2 map and UAV
count, the greedy makespan beside the bound, the classic planner, the walk and the paper preset.

The paper preset's column comes from the committed Table 3 (``results/paper_table3/table3.csv``),
for its global network. Its greedy figure is each seed's final network flown once with no
exploration: the median makespan (unfinished seeds count as longest) and the seeds that finish.
Beside it is the median makespan of its *solved training* episodes, with exploration. A Table 3
made before the runs recorded greedy outcomes has only that second figure, and the column says
so. L1b's test against the paper preset takes the per-seed greedy makespans of both its networks
(global and per-uav) from the Table 3 sweep folder (``results/paper_table3/sweep``).
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from jaxswarm.agents.pqn import pqn
from jaxswarm.analysis.metrics import makespan_text
from jaxswarm.classic.bounds import lower_bound
from jaxswarm.evaluate.coverage import (
    TABLE_COLUMNS,
    coverage_markdown,
    coverage_rows,
    finish_makespans,
    frontier_makespan,
)
from jaxswarm.pqn_config import load_pqn_config
from jaxswarm.store.files import atomic_write_text
from jaxswarm.store.runs import EXPERIMENT_FILE, finished_experiments

# inside a Table 3 folder (``--paper-table3``, e.g. results/paper_table3): the table and its sweep
PAPER_TABLE3 = "table3.csv"
PAPER_SWEEP = "sweep"


def paper_preset_column(table3: Path) -> dict[tuple[str, int], str]:
    """(map, uavs) -> the paper preset's greedy makespan and finishing seeds, and its median
    solved training makespan (global network)."""
    if not table3.is_file():
        return {}
    column = {}
    with open(table3, newline="") as f:
        for r in csv.DictReader(f):
            if r["preset"] != "paper" or r["controller"] not in ("baseline", "global"):
                continue
            parts = []
            if r.get("greedy_finished"):
                shown = makespan_text(float(r["greedy_makespan_median"]))
                parts.append(f"greedy {shown} ({r['greedy_finished']}/{r['seeds']} finish)")
            if r.get("median_makespan"):
                parts.append(f"{float(r['median_makespan']):.0f} (training, solved only)")
            if parts:
                column[(r["map"], int(r["uavs"]))] = "; ".join(parts)
    return column


def paper_preset_spans(sweep: Path) -> dict[tuple[str, int], dict[str, np.ndarray]]:
    """(map, uavs) -> {controller: per-seed greedy makespans, +inf where the seed's final network
    did not finish} of the paper preset's Table 3 experiments that recorded greedy outcomes."""
    spans: dict[tuple[str, int], dict[str, np.ndarray]] = {}
    for folder in finished_experiments(sweep) if sweep.is_dir() else []:
        meta = json.loads((folder / EXPERIMENT_FILE).read_text())
        if meta.get("preset") != "paper":
            continue
        greedy = json.loads((folder / "summary.json").read_text()).get("greedy")
        if greedy:
            key = (meta["map"], int(meta["num_uavs"]))
            spans.setdefault(key, {})[meta["controller"]] = finish_makespans(
                greedy["makespan"], greedy["finished"]
            )
    return spans


def final_spans(folder: Path, task: str) -> np.ndarray | None:
    """Per-seed greedy makespans (+inf: not finished) at a pqn run's last evaluation of ``task``,
    from its ``learning_curve.csv`` (None without one)."""
    path = folder / "learning_curve.csv"
    if not path.is_file():
        return None
    with open(path, newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["task"] == task]
    if not rows:
        return None
    last = max(int(r["eval"]) for r in rows)
    rows = sorted((r for r in rows if int(r["eval"]) == last), key=lambda r: int(r["seed"]))
    return finish_makespans(
        [float(r["makespan"]) for r in rows], [r["finished"] == "1" for r in rows]
    )


def eval_task(folder: Path, name: str) -> tuple[np.ndarray, np.ndarray, int]:
    """The eval task ``name`` of the pqn run in ``folder``: ``(visitable, start, budget)``."""
    cfg = load_pqn_config(folder / "config.toml")
    names, tasks = pqn.eval_tasks(cfg)
    j = names.index(name)
    k = int(np.asarray(tasks.active[j]).sum())
    return (
        np.asarray(tasks.env.visitable[j]),
        np.asarray(tasks.env.start[j, :k]),
        int(np.asarray(tasks.env.max_steps[j])),
    )


def baselines_of_run(folder: Path, row: dict[str, Any]) -> None:
    """Bring a pqn run's summary ``row`` up to today's baselines, from its eval task: the
    nearest-frontier heuristic where the row predates it, and the tightest lower bound of
    today's ``classic.bounds`` (a run stores the one of its day; the reach bounds came after the
    first runs; the bound is a pure function of the task)."""
    visitable, start, budget = eval_task(folder, row["task"])
    if "frontier" not in row:
        row["frontier"] = frontier_makespan(visitable, start, budget)
    row["bound"] = lower_bound(visitable, start)


def pqn_experiments(sweep_dir: Path) -> list[dict[str, Any]]:
    """The finished pqn experiments of a sweep folder: their ``experiment.json``, summary and
    per-seed final greedy makespans (``spans``)."""
    found = []
    for folder in finished_experiments(sweep_dir):
        summary = json.loads((folder / "summary.json").read_text())
        if summary.get("learner") != "pqn":
            continue
        meta = json.loads((folder / EXPERIMENT_FILE).read_text())
        spans = final_spans(folder, summary["rows"][0]["task"])
        row = summary["rows"][0]
        baselines_of_run(folder, row)
        found.append({"meta": meta, "summary": summary, "folder": folder, "spans": spans})
    return found


def write_coverage_table(
    sweep_dirs: str | Path | Sequence[str | Path],
    dest: str | Path | None = None,
    *,
    paper_table3: str | Path | None = None,
) -> tuple[Path, Path]:
    """``coverage.md`` and ``coverage.csv`` of one or more pqn sweep folders into ``dest``
    (default: the first folder). With several, each (map, UAVs) row comes from the first folder
    that has it (its ``source`` column names it), and Holm runs over the rows shown.
    ``paper_table3``: a Table 3 folder (``table3.csv`` and ``sweep/``) for the paper preset's
    column; None leaves it empty."""
    several = not isinstance(sweep_dirs, str | Path)
    folders = [Path(d) for d in sweep_dirs] if several else [Path(sweep_dirs)]
    if not folders:
        raise ValueError("no sweep folder given: name at least one")
    for folder in folders:
        if not folder.is_dir():
            raise ValueError(f"sweep folder {folder} does not exist")
    dest = Path(dest) if dest is not None else folders[0]
    dest.mkdir(parents=True, exist_ok=True)
    experiments, seen = [], set()
    for folder in folders:
        for experiment in pqn_experiments(folder):
            key = (experiment["meta"]["map"], experiment["summary"]["rows"][0]["uavs"])
            if key not in seen:
                seen.add(key)
                experiments.append({**experiment, "source": folder.name})
    paper_column, paper_spans = {}, {}
    if paper_table3 is not None:
        if not (Path(paper_table3) / PAPER_TABLE3).is_file():
            raise ValueError(
                f"--paper-table3 {paper_table3}: no {PAPER_TABLE3} there; name a Table 3 folder "
                "such as results/paper_table3"
            )
        paper_column = paper_preset_column(Path(paper_table3) / PAPER_TABLE3)
        paper_spans = paper_preset_spans(Path(paper_table3) / PAPER_SWEEP)
    rows = coverage_rows(experiments, paper_column, paper_spans)
    names = ", ".join(folder.name for folder in folders)
    md = atomic_write_text(
        dest / "coverage.md", coverage_markdown(rows, f"Learned coverage, greedy ({names})")
    )
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=TABLE_COLUMNS, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _cell(row[k]) for k in TABLE_COLUMNS})
    table = atomic_write_text(dest / "coverage.csv", buffer.getvalue())
    return md, table


def _cell(value: Any) -> Any:
    if isinstance(value, float) and math.isinf(value):
        return "inf"
    return "" if value is None else value
