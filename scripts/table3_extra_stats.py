"""Two statistics quoted in README.md that table3.md does not show, from the committed runs.

1. The share of seeds that solve an episode early (episodes 1-5) and late (26-30), per experiment.
2. The median over seeds of each seed's best makespan per map, and its log-log slope on cells.
3. How the solution count depends on the step budget: solutions per seed counting only those of
   at most a quarter, half and three quarters of the budget. An approximation of a run with a
   shorter budget, which would also train on shorter episodes.

Run from the repository root: python scripts/table3_extra_stats.py [--sweep DIR]
"""

import argparse
import csv
import json
from pathlib import Path

import numpy as np

from jaxswarm.analysis.stats import loglog_slope

MAPS = {"5x5": 25, "6x6": 36, "7x7": 49, "8x8": 64, "9x9": 81}


def episodes(folder: Path) -> list[dict[str, str]]:
    with open(folder / "metrics.csv") as f:
        return list(csv.DictReader(f))


def early_late(folder: Path) -> tuple[float, float]:
    rows = episodes(folder)
    seeds = 1 + max(int(r["seed"]) for r in rows)
    count = 1 + max(int(r["episode"]) for r in rows)
    solved = np.zeros((seeds, count))
    for r in rows:
        solved[int(r["seed"]), int(r["episode"])] = int(r["solved"])
    share = solved.mean(axis=0)
    return 100 * share[:5].mean(), 100 * share[-5:].mean()


def median_best(folder: Path) -> float:
    best: dict[int, int] = {}
    for r in episodes(folder):
        if int(r["solved"]):
            seed = int(r["seed"])
            best[seed] = min(best.get(seed, 1 << 30), int(r["steps"]))
    return float(np.median(list(best.values()))) if best else float("nan")


def within_budget(folder: Path, fractions: tuple[float, ...]) -> tuple[int, list[float]]:
    rows = episodes(folder)
    seeds = 1 + max(int(r["seed"]) for r in rows)
    budget = json.loads((folder / "summary.json").read_text())["step_budget"]
    steps = np.array([int(r["steps"]) if int(r["solved"]) else 1 << 30 for r in rows])
    steps = steps.reshape(seeds, -1)
    return budget, [float((steps <= f * budget).sum(axis=1).mean()) for f in fractions]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sweep", type=Path, default=Path("results/paper_table3/sweep"))
    sweep = parser.parse_args().sweep
    print("share of seeds solving: episodes 1-5 -> last 5")
    for folder in sorted(p for p in sweep.iterdir() if (p / "metrics.csv").exists()):
        early, late = early_late(folder)
        print(f"  {folder.name}: {early:.0f}% -> {late:.0f}%")
    print("median over seeds of each seed's best makespan, and the slope on cells")
    for line in ("1uav-global", "2uav-per-uav", "2uav-global", "3uav-per-uav", "3uav-global"):
        for preset in ("paper", "original-code", "improved"):
            cells, medians = [], []
            for name, count in MAPS.items():
                folder = sweep / f"{preset}-{name}-{line}"
                if (folder / "metrics.csv").exists():
                    cells.append(count)
                    medians.append(median_best(folder))
            if len(cells) >= 2:
                slope = loglog_slope(np.array(cells), np.array(medians))
                print(f"  {preset} {line}: {dict(zip(cells, medians, strict=True))}, {slope:.2f}")
    fractions = (0.25, 0.5, 0.75, 1.0)
    print(f"solutions per seed within {', '.join(map(str, fractions))} of the step budget")
    for folder in sorted(p for p in sweep.iterdir() if (p / "metrics.csv").exists()):
        budget, counts = within_budget(folder, fractions)
        shown = ", ".join(f"{c:.2f}" for c in counts)
        print(f"  {folder.name} (budget {budget} steps): {shown}")


if __name__ == "__main__":
    main()
