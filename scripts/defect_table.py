"""The defect ablation table of README.md: each row's solutions per seed, and a two-sided
Mann-Whitney U test against the paper preset with the same network (same 32 seed keys).

Run from the repository root: python scripts/defect_table.py
"""

import csv
import json
from pathlib import Path

import numpy as np
from scipy.stats import mannwhitneyu

TABLE3 = Path("results/paper_table3/sweep")
ABLATION = Path("results/defect_ablation")
REFERENCE = {"per-uav": "paper-6x6-2uav-per-uav", "global": "paper-6x6-2uav-global"}
CONSTANTS = (
    "paper-6x6-2uav-per-uav-gamma0.902865796260127-epsilon_start0.468937067929711-"
    "epsilon_decay0.929049010143763-new_cell_reward358.736076826821-"
    "revisit_reward-31.1376955791041-invalid_reward-225.171111437135"
)
ROWS = [
    ("paper as written (no defect)", TABLE3, REFERENCE["per-uav"]),
    ("the published code (original-code)", TABLE3, "original-code-6x6-2uav-per-uav"),
    ("argmax target (defect 1)", ABLATION, "paper-6x6-2uav-per-uav-targetargmax"),
    ("never terminal (2)", ABLATION, "paper-6x6-2uav-per-uav-terminal_targetsFalse"),
    ("zeroed training channel (3)", ABLATION, "paper-6x6-2uav-per-uav-train_third_channelzeros"),
    ("position trail (4)", ABLATION, "paper-6x6-2uav-per-uav-positions_channeltrail"),
    ("revisit counter never reset (7)", ABLATION,
     "paper-6x6-2uav-per-uav-persist_revisit_counterTrue"),
    ("the code's constants", ABLATION, CONSTANTS),
    ("covering step ends early", ABLATION, "paper-6x6-2uav-per-uav-stop_at_coverageTrue"),
    ("paper as written, global", TABLE3, REFERENCE["global"]),
    ("the published code, global", TABLE3, "original-code-6x6-2uav-global"),
    ("global net re-created every episode (6)", ABLATION,
     "paper-6x6-2uav-global-reset_global_net_each_episodeTrue"),
    ("position trail (4), global", ABLATION, "paper-6x6-2uav-global-positions_channeltrail"),
]  # fmt: skip


def solutions_per_seed(folder: Path) -> np.ndarray:
    solved: dict[int, int] = {}
    with open(folder / "metrics.csv") as f:
        for row in csv.DictReader(f):
            seed = int(row["seed"])
            solved[seed] = solved.get(seed, 0) + int(row["solved"])
    return np.array([solved[seed] for seed in sorted(solved)])


def main() -> None:
    print(
        "| 6x6, 2 UAVs | network | solutions/seed [95% CI] (min-max) "
        "| vs paper as written: MWU p | best / median makespan | greedy: seeds finished, "
        "median coverage |"
    )
    print("|---|---|---|---|---|---|")
    for name, root, experiment in ROWS:
        network = "global" if "-global" in experiment else "per-uav"
        folder = root / experiment
        if not (folder / "summary.json").exists():
            print(f"| {name} | {network} | not run | | | |")
            continue
        s = json.loads((folder / "summary.json").read_text())
        reference = TABLE3 / REFERENCE[network]
        p = "-"
        if folder != reference:
            x, y = solutions_per_seed(folder), solutions_per_seed(reference)
            p = f"{mannwhitneyu(x, y, alternative='two-sided').pvalue:.2g}"
        low, high = s["solutions_per_seed_ci95"]
        spread = f"({s['solutions_per_seed_min']}-{s['solutions_per_seed_max']})"
        solutions = f"{s['solutions_per_seed_mean']:.2f} [{low:.2f}, {high:.2f}] {spread}"
        makespan = f"{s['best_makespan']} / {s['median_makespan']:g}"
        g = s.get("greedy")
        greedy = "-"
        if g is not None:
            share = f"{sum(g['finished'])}/{len(g['finished'])}"
            greedy = f"{share}, {100 * np.median(g['coverage']):.0f}%"
            greedy += " (lockstep)" if g["lockstep"] else ""
            greedy += " (untrained)" if g["untrained"] else ""
        print(f"| {name} | {network} | {solutions} | {p} | {makespan} | {greedy} |")


if __name__ == "__main__":
    main()
