"""The learned-coverage table of a pqn sweep folder (host only): one row per Table 2 map and UAV
count, the greedy makespan beside the bound, the classic planner, the walk and the paper preset.

The paper preset's column comes from the committed Table 3 (``results/paper_table3/table3.csv``),
for its global network. Its greedy figure is each seed's final network flown once with no
exploration: the median makespan (unfinished seeds count as longest) and the seeds that finish.
Beside it is the median makespan of its *solved training* episodes, with exploration. A Table 3
made before the runs recorded greedy outcomes has only that second figure, and the column says
so.
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any

from jaxswarm.analysis.coverage import TABLE_COLUMNS, coverage_markdown, coverage_rows
from jaxswarm.analysis.metrics import makespan_text
from jaxswarm.runtime.files import atomic_write_text
from jaxswarm.runtime.runs import EXPERIMENT_FILE, finished_experiments

PAPER_TABLE3 = Path("results") / "paper_table3" / "table3.csv"


def paper_preset_column(table3: Path = PAPER_TABLE3) -> dict[tuple[str, int], str]:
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


def pqn_experiments(sweep_dir: Path) -> list[dict[str, Any]]:
    """The finished pqn experiments of a sweep folder: their ``experiment.json`` and summary."""
    found = []
    for folder in finished_experiments(sweep_dir):
        summary = json.loads((folder / "summary.json").read_text())
        if summary.get("learner") != "pqn":
            continue
        meta = json.loads((folder / EXPERIMENT_FILE).read_text())
        found.append({"meta": meta, "summary": summary, "folder": folder})
    return found


def write_coverage_table(
    sweep_dir: str | Path, dest: str | Path | None = None, table3: Path = PAPER_TABLE3
) -> tuple[Path, Path]:
    """``coverage.md`` and ``coverage.csv`` of a pqn sweep folder into ``dest`` (default: it)."""
    sweep_dir = Path(sweep_dir)
    if not sweep_dir.is_dir():
        raise ValueError(f"sweep folder {sweep_dir} does not exist")
    dest = Path(dest) if dest is not None else sweep_dir
    dest.mkdir(parents=True, exist_ok=True)
    rows = coverage_rows(pqn_experiments(sweep_dir), paper_preset_column(table3))
    md = atomic_write_text(
        dest / "coverage.md",
        coverage_markdown(rows, f"Learned coverage, greedy ({sweep_dir.name})"),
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
