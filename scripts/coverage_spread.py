"""Per-seed spread of the pqn preset's Table 2 rows (results/learned_coverage/preset): each seed's
last greedy makespan (learning_curve.csv) against the counting bound ceil((N - 1) / k).

Run from the repository root: python scripts/coverage_spread.py
"""

import csv
import json
import math
import statistics
from pathlib import Path

L = Path("results/learned_coverage")
dirs = [
    L / "sweep_vdn" / f"pqn-{m}-{k}uav-shared"
    for m in ("5x5", "6x6", "7x7", "8x8", "9x9")
    for k in (2, 3)
]
dirs += [L / "sweep" / f"pqn-{m}-1uav-shared" for m in ("5x5", "6x6", "7x7", "8x8", "9x9")]
n = over1 = over2 = 0
for d in dirs:
    row = json.loads((d / "summary.json").read_text())["rows"][0]
    last = {}
    for r in csv.DictReader((d / "learning_curve.csv").read_text().splitlines()):
        last[int(r["seed"])] = float(r["makespan"])  # rows are in eval order: the last eval wins
    ms = [last[s] for s in sorted(last)]
    count = math.ceil((row["cells"] - 1) / row["uavs"])
    n += len(ms)
    a = sum(m > 1.125 * count for m in ms)
    b = sum(m > 1.25 * count for m in ms)
    over1 += a
    over2 += b
    print(
        row["task"],
        "median",
        statistics.median(ms),
        "table",
        row["greedy_median"],
        "count bound",
        count,
        ">1.125x",
        a,
        ">1.25x",
        b,
    )
print("seed runs", n, "over 1.125x", over1, "over 1.25x", over2)
