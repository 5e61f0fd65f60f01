"""Compare the re-run of ``improved-5x5-*`` with the committed Table 3 rows (issue 15).

From the repository root::

    python results/bench/table2_rerun/compare.py > results/bench/table2_rerun/compare.txt

Seed block 1 (the committed rows' width): are the ``metrics.csv`` files byte-identical? Seed
block 16: does the mean fall inside the committed 95% CI, and do two-sample tests on solutions
per seed (Welch, Mann-Whitney) find a difference?
"""

import csv
import filecmp
import json
from pathlib import Path

import numpy as np
from scipy import stats

HERE = Path(__file__).parent
COMMITTED = Path("results/paper_table3/sweep")


def solutions_per_seed(folder: Path) -> np.ndarray:
    with open(folder / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    seeds = sorted({int(r["seed"]) for r in rows})
    return np.array([sum(int(r["solved"]) for r in rows if int(r["seed"]) == s) for s in seeds])


def finished(root: Path) -> list[Path]:
    return [e for e in sorted(root.glob("improved-5x5-*")) if (e / "summary.json").exists()]


for block in (1, 16):
    print(f"## seed block {block}")
    for exp in finished(HERE / f"block{block}"):
        old = COMMITTED / exp.name
        same = filecmp.cmp(exp / "metrics.csv", old / "metrics.csv", shallow=False)
        new_s = json.loads((exp / "summary.json").read_text())
        old_s = json.loads((old / "summary.json").read_text())
        lo, hi = old_s["solutions_per_seed_ci95"]
        m = new_s["solutions_per_seed_mean"]
        wall = json.loads((exp / "experiment.json").read_text()).get("wall_s", 0)
        print(
            f"{exp.name}: metrics.csv identical={same}; solutions/seed {m:.2f} "
            f"(committed {old_s['solutions_per_seed_mean']:.2f} [{lo:.2f}, {hi:.2f}], "
            f"inside={lo <= m <= hi}); best {new_s['best_makespan']} vs {old_s['best_makespan']}; "
            f"median {new_s['median_makespan']} vs {old_s['median_makespan']}; "
            f"seed_block {new_s.get('seed_block')} vs {old_s.get('seed_block')}; wall {wall:.0f} s"
        )

print("## seed block 16 against the committed rows: two-sample tests on solutions per seed")
for exp in finished(HERE / "block16"):
    a, b = solutions_per_seed(exp), solutions_per_seed(COMMITTED / exp.name)
    welch = stats.ttest_ind(a, b, equal_var=False).pvalue
    mwu = stats.mannwhitneyu(a, b).pvalue
    print(
        f"{exp.name}: {a.mean():.2f} vs {b.mean():.2f}; Welch p {welch:.3g}; "
        f"Mann-Whitney p {mwu:.3g}; seeds with the same count {int((a == b).sum())}/{a.size}"
    )
