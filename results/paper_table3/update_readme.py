"""Refresh README.md's per-map row tables and experiment count from table3.csv.

Run from the repository root after
``jaxswarm-sweep --table results/paper_table3/sweep --table-out results/paper_table3``:
python results/paper_table3/update_readme.py. A block ``<!-- rows 8x8 -->...<!-- /rows -->``
in README.md is replaced by that map's finished rows; ``<!-- count -->N<!-- /count -->`` by the
number of finished experiments.
"""

import csv
import re
from pathlib import Path

FOLDER = Path("results/paper_table3")
PRESETS = {"paper": 0, "original-code": 1, "improved": 2}
CONTROLLERS = {"baseline": 0, "per-uav": 1, "global": 2}
HEADER = (
    "| experiment | paper | ours: solutions/seed [95% CI] (min-max) | seeds >= paper "
    "| random walk | best / median makespan | bound | median PA |\n" + "|---" * 8 + "|"
)


def rows_of(table: list[dict[str, str]], name: str) -> str:
    done = [r for r in table if r["map"] == name and r["status"] == "done"]
    done.sort(key=lambda r: (int(r["uavs"]), CONTROLLERS[r["controller"]], PRESETS[r["preset"]]))
    lines = [f"{name} ({len(done)} of 15):", "", HEADER]
    for r in done:
        what = "1 UAV" if r["controller"] == "baseline" else f"{r['controller']}, {r['uavs']} UAVs"
        ci = f"[{float(r['solutions_ci_low']):.2f}, {float(r['solutions_ci_high']):.2f}]"
        solutions = (
            f"{float(r['solutions_mean']):.2f} {ci} ({r['solutions_min']}-{r['solutions_max']})"
        )
        share = f"{100 * float(r['share_seeds_ge_paper']):.0f}%"
        makespan = f"{float(r['best_makespan']):.0f} / {float(r['median_makespan']):g}"
        lines.append(
            f"| {r['preset']}, {name}, {what} | {r['paper_solutions']}/30 | {solutions} | {share} "
            f"| {float(r['walk_solutions_mean']):.2f} | {makespan} | {r['lower_bound']} "
            f"| {float(r['median_pa']):.3f} |"
        )
    return "\n".join(lines)


def main() -> None:
    with open(FOLDER / "table3.csv") as f:
        table = list(csv.DictReader(f))
    readme = FOLDER / "README.md"
    text = readme.read_text()
    for name in re.findall(r"<!-- rows (\w+) -->", text):
        block = f"<!-- rows {name} -->\n{rows_of(table, name)}\n<!-- /rows -->"
        text = re.sub(
            rf"<!-- rows {name} -->.*?<!-- /rows -->", lambda _, b=block: b, text, flags=re.S
        )
    done = sum(r["status"] == "done" for r in table)
    text = re.sub(r"<!-- count -->\d+<!-- /count -->", f"<!-- count -->{done}<!-- /count -->", text)
    readme.write_text(text)
    print(f"{readme}: {done} experiments done")


if __name__ == "__main__":
    main()
