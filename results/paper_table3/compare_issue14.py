"""Old and new Table 3 rows side by side, with the paper's: what issue 14's changes did.

Old: ``table3_before_issue14.csv`` (the presets before issue 14: the visited map as the as-coded
position channel, targets from zeroed inputs, no early end of a covering step, terminal flags
judged on each UAV's own map, the code's constants in `paper`). New: ``table3.csv`` (the sweep
re-run at the same 32 seed keys). Prints a markdown table per preset; rows not yet re-run say so.
The ``differs`` column is a two-sided Welch t-test of solutions per seed, old against new,
from the two rows' means and CIs (each CI a t-interval over 32 seeds), so it needs no sweep
folder.

Run from the repository root: python results/paper_table3/compare_issue14.py
"""

import csv
import math
from pathlib import Path

from scipy import stats

HERE = Path("results/paper_table3")


def rows(path: Path) -> dict[tuple[str, str, str, str], dict[str, str]]:
    with open(path, newline="") as f:
        return {(r["preset"], r["map"], r["controller"], r["uavs"]): r for r in csv.DictReader(f)}


def solutions(r: dict[str, str] | None) -> str:
    if r is None or r.get("status") != "done":
        return "not re-run yet"
    low, high = float(r["solutions_ci_low"]), float(r["solutions_ci_high"])
    return f"{float(r['solutions_mean']):.2f} [{low:.2f}, {high:.2f}]"


def welch_p(a: dict[str, str], b: dict[str, str]) -> float:
    """Two-sided Welch p from two rows' means and 95% t-CIs of ``seeds`` values each."""
    n_a, n_b = int(a["seeds"]), int(b["seeds"])

    def se(r: dict[str, str], n: int) -> float:
        half = (float(r["solutions_ci_high"]) - float(r["solutions_ci_low"])) / 2
        return half / stats.t.ppf(0.975, n - 1)

    se_a, se_b = se(a, n_a), se(b, n_b)
    diff = float(a["solutions_mean"]) - float(b["solutions_mean"])
    if se_a == se_b == 0:
        return 1.0 if diff == 0 else 0.0
    df = (se_a**2 + se_b**2) ** 2 / (se_a**4 / (n_a - 1) + se_b**4 / (n_b - 1))
    return float(2 * stats.t.sf(abs(diff) / math.hypot(se_a, se_b), df))


def main() -> None:
    old, new = rows(HERE / "table3_before_issue14.csv"), rows(HERE / "table3.csv")
    for preset in ("original-code", "paper", "improved"):
        print(f"\n### `{preset}`\n")
        print(
            "| map | ANN | UAVs | paper | before issue 14 | now | differs (Welch p) "
            "| greedy now: finished, coverage, makespan |"
        )
        print("|---|---|---|---|---|---|---|---|")
        for key, before in old.items():
            if key[0] != preset:
                continue
            after = new.get(key)
            done = after is not None and after.get("status") == "done"
            p = f"{welch_p(before, after):.2g}" if done and before.get("status") == "done" else ""
            greedy = ""
            if done and after.get("greedy_finished"):
                span = float(after["greedy_makespan_median"])
                shown = f"{span:.0f}" if math.isfinite(span) else "not finished"
                cover = 100 * float(after["greedy_coverage_median"])
                greedy = f"{after['greedy_finished']}/{after['seeds']}, {cover:.0f}%, {shown}"
            paper = f"{before['paper_solutions']}/{before['paper_episodes']}"
            print(
                f"| {key[1]} | {key[2]} | {key[3]} | {paper} | {solutions(before)} | "
                f"{solutions(after)} | {p} | {greedy} |"
            )


if __name__ == "__main__":
    main()
