"""Table 3 with the fit kernel (``forward = "auto"``, the default since 2026-12-22) beside the
committed rows (made with the XLA fit, ``forward = "folded"``): does the new default change any
finding?

Committed: ``results/paper_table3/table3.csv``. Kernel: ``table3.csv`` in this folder, written
by ``jaxswarm-sweep --table results/paper_table3/kernel/sweep --table-out
results/paper_table3/kernel`` from the re-run at the same 32 seed keys (``rerun.sh``). Per row:
solutions per seed with their 95% CIs, whether the kernel's mean falls inside the committed CI,
a two-sided Welch t-test (``compare_issue14.welch_p``: from the means and CIs), the median
solved makespan and the greedy columns. Rows not re-run yet say so.

Run from the repository root: python results/paper_table3/kernel/compare.py
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from compare_issue14 import rows, solutions, welch_p  # noqa: E402

HERE = Path(__file__).resolve().parent


def greedy(r: dict[str, str]) -> str:
    if not r.get("greedy_finished"):
        return ""
    cover = 100 * float(r["greedy_coverage_median"])
    return f"{r['greedy_finished']}/{r['seeds']}, {cover:.0f}%"


def main() -> None:
    committed = rows(HERE.parent / "table3.csv")
    kernel = rows(HERE / "table3.csv") if (HERE / "table3.csv").exists() else {}
    counts = {"rows": 0, "inside": 0, "p05": 0}
    for preset in ("paper", "improved", "original-code"):
        print(f"\n### `{preset}`\n")
        print(
            "| map | ANN | UAVs | committed (folded) | kernel | kernel mean inside the "
            "committed CI | Welch p | median solved makespan, committed / kernel | greedy "
            "finished, coverage: committed / kernel |"
        )
        print("|---|---|---|---|---|---|---|---|---|")
        for key, old in committed.items():
            if key[0] != preset:
                continue
            new = kernel.get(key)
            done = new is not None and new.get("status") == "done"
            inside = p = spans = shown = ""
            if done:
                mean = float(new["solutions_mean"])
                low, high = float(old["solutions_ci_low"]), float(old["solutions_ci_high"])
                inside = "yes" if low <= mean <= high else "**no**"
                p_value = welch_p(old, new)
                p = f"**{p_value:.2g}**" if p_value < 0.05 else f"{p_value:.2g}"
                spans = f"{old['median_makespan']} / {new['median_makespan']}"
                shown = f"{greedy(old)} / {greedy(new)}"
                counts["rows"] += 1
                counts["inside"] += low <= mean <= high
                counts["p05"] += p_value < 0.05
            print(
                f"| {key[1]} | {key[2]} | {key[3]} | {solutions(old)} | "
                f"{solutions(new) if done else 'not re-run yet'} | {inside} | {p} | {spans} | "
                f"{shown} |"
            )
    print(
        f"\n{counts['rows']} rows re-run; the kernel's mean inside the committed CI in "
        f"{counts['inside']}; Welch p < 0.05 in {counts['p05']} (chance alone: about "
        f"{0.05 * counts['rows']:.1f})."
    )


if __name__ == "__main__":
    main()
