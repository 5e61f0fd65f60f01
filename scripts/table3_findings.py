"""The numbers of results/paper_table3/README.md that table3.md does not show, recomputed.

Read-only: reads table3.csv and table3_tests.csv (a table folder), the sweep folder's
metrics.csv / summary.json (only of experiments the table marks done, so that the numbers agree
with the table), and the paper's reference table. Nothing heavy: pandas-free, numpy + scipy.

Run from the repository root: python scripts/table3_findings.py [--table FOLDER] [--sweep DIR]
(default: results/paper_table3; any folder written by ``jaxswarm-sweep --table``).

A number that needs an experiment the table does not mark done prints as PENDING(...).
Sections are numbered like the section's bullets (B1 ... B10).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path

import numpy as np
from scipy import stats

from jaxswarm.analysis.stats import holm

MAPS = {"5x5": 25, "6x6": 36, "7x7": 49, "8x8": 64, "9x9": 81}
PRESETS = ("paper", "original-code", "improved")
ROWS = [("baseline", 1), ("per-uav", 2), ("per-uav", 3), ("global", 2), ("global", 3)]


def slope(x, y):
    """Least-squares slope of log y on log x (same as jaxswarm.analysis.stats.loglog_slope)."""
    lx, ly = np.log(np.asarray(x, float)), np.log(np.asarray(y, float))
    dx = lx - lx.mean()
    return float(np.dot(dx, ly - ly.mean()) / np.dot(dx, dx))


def g(x, digits=2):
    return f"{x:.{digits}g}"


def f2(x):
    return f"{x:.2f}"


class Data:
    def __init__(self, table: Path, sweep: Path, paper: Path):
        with open(table / "table3.csv") as f:
            self.rows = {
                (r["preset"], r["map"], r["controller"], int(r["uavs"])): r
                for r in csv.DictReader(f)
            }
        with open(table / "table3_tests.csv") as f:
            self.tests = list(csv.DictReader(f))
        with open(paper) as f:
            self.paper = {(r["map"], r["controller"], int(r["uavs"])): r for r in csv.DictReader(f)}
        self.sweep = sweep

    def row(self, preset, name, controller, uavs):
        return self.rows[(preset, name, controller, uavs)]

    def done(self, preset, name, controller, uavs):
        return self.row(preset, name, controller, uavs)["status"] == "done"

    def done_rows(self, preset):
        """(map, controller, uavs, table row) of every finished experiment of ``preset``."""
        for name in MAPS:
            for c, u in ROWS:
                r = self.row(preset, name, c, u)
                if r["status"] == "done":
                    yield name, c, u, r

    def val(self, preset, name, controller, uavs, column, fmt=f2):
        r = self.row(preset, name, controller, uavs)
        if r["status"] != "done":
            return f"PENDING({preset} {name} {controller} {uavs} {column})"
        return fmt(float(r[column]))

    def folder(self, preset, name, controller, uavs):
        return self.sweep / f"{preset}-{name}-{uavs}uav-{controller if uavs > 1 else 'global'}"

    def matrix(self, preset, name, controller, uavs):
        """solved and steps as seed x episode arrays (None if not done in the table)."""
        if not self.done(preset, name, controller, uavs):
            return None
        with open(self.folder(preset, name, controller, uavs) / "metrics.csv") as f:
            rs = list(csv.DictReader(f))
        seeds = 1 + max(int(r["seed"]) for r in rs)
        eps = 1 + max(int(r["episode"]) for r in rs)
        solved = np.zeros((seeds, eps), int)
        steps = np.zeros((seeds, eps), int)
        epsilon = np.zeros((seeds, eps))
        for r in rs:
            s, e = int(r["seed"]), int(r["episode"])
            solved[s, e], steps[s, e], epsilon[s, e] = (
                int(r["solved"]),
                int(r["steps"]),
                float(r["epsilon"]),
            )
        return solved, steps, epsilon

    def summary(self, preset, name, controller, uavs):
        return json.loads(
            (self.folder(preset, name, controller, uavs) / "summary.json").read_text()
        )

    def per_seed(self, preset, name, controller, uavs):
        m = self.matrix(preset, name, controller, uavs)
        return None if m is None else m[0].sum(axis=1)


def label(controller, uavs):
    return "1 UAV" if controller == "baseline" else f"{controller} {uavs}"


def b1_walk(d: Data):
    print("\n== B1 random walk ==")
    for name in MAPS:
        w = sorted({float(d.row("paper", name, c, u)["walk_solutions_mean"]) for c, u in ROWS})
        print(f"walk solutions/seed {name}: {f2(w[0])}-{f2(w[-1])}")
    for preset in PRESETS:
        fewer, more, level, pend, maxp, exc = 0, 0, 0, 0, 0.0, []
        for name in MAPS:
            for c, u in ROWS:
                r = d.row(preset, name, c, u)
                if r["status"] != "done":
                    pend += 1
                    continue
                p, eff = float(r["vs_walk_p_holm"]), float(r["vs_walk_effect"])
                if p < 0.05:
                    maxp = max(maxp, p)
                    if eff < 0.5:
                        fewer += 1
                    else:
                        more += 1
                else:
                    level += 1
                    exc.append(
                        f"{name} {label(c, u)}: {float(r['solutions_mean']):.2f} vs walk "
                        f"{float(r['walk_solutions_mean']):.2f}, Holm p = {g(p)}"
                    )
        print(
            f"{preset}: fewer {fewer}, more {more}, level {level}, pending {pend}; "
            f"largest Holm p among the significant = {g(maxp)}; exceptions: {exc}"
        )
    print(
        "paper preset, 1 UAV, solutions/seed by map:",
        ", ".join(d.val("paper", n, "baseline", 1, "solutions_mean") for n in MAPS),
    )
    below = [
        (n, c, u)
        for n in MAPS
        for c, u in ROWS
        if int(d.paper[(n, c, u)]["solutions_found"])
        >= float(d.row("paper", n, c, u)["walk_solutions_mean"])
    ]
    print(f"paper's own runs at or above the walk in: {below or 'no row'}")
    for n in ("5x5", "8x8"):
        print(
            f"paper's count {n} 1 UAV: {d.paper[(n, 'baseline', 1)]['solutions_found']}/30, "
            f"walk {d.val('paper', n, 'baseline', 1, 'walk_solutions_mean')}"
        )
    r = d.row("paper", "5x5", "baseline", 1)
    print(
        f"paper preset best makespan 5x5 1 UAV: {r['best_makespan']} "
        f"vs walk {r['walk_best_makespan']}"
    )
    print(
        "paper preset global 2 UAVs best makespan vs walk: "
        + "; ".join(
            f"{n} {d.row('paper', n, 'global', 2)['best_makespan']} vs "
            f"{d.row('paper', n, 'global', 2)['walk_best_makespan']}"
            for n in MAPS
        )
    )
    for n in ("5x5", "8x8"):
        r = d.row("paper", n, "baseline", 1)
        print(
            f"paper preset median makespan {n} 1 UAV: {r['median_makespan']} vs walk "
            f"{r['walk_median_makespan']}"
        )
    # how many finished rows have a shorter best / median makespan than the walk
    for preset in PRESETS:
        best = med = n_done = 0
        for _, _, _, r in d.done_rows(preset):
            n_done += 1
            best += float(r["best_makespan"]) < float(r["walk_best_makespan"])
            med += float(r["median_makespan"]) < float(r["walk_median_makespan"])
        worse = [
            f"{n} {label(c, u)}"
            for n in MAPS
            for c, u in ROWS
            if d.done(preset, n, c, u)
            and float(d.row(preset, n, c, u)["best_makespan"])
            >= float(d.row(preset, n, c, u)["walk_best_makespan"])
        ]
        print(f"{preset}: best makespan not shorter than the walk's in: {worse}")
        print(
            f"{preset}: best makespan shorter than the walk's in {best} of {n_done}; "
            f"median shorter in {med} of {n_done}"
        )


def b2_collapse(d: Data):
    print("\n== B2 as-coded collapse: paper / original-code / paper preset ==")
    closer_oc = 0
    cells = []
    for name in ("6x6", "7x7", "8x8", "9x9"):
        line = []
        for c, u in (("per-uav", 2), ("global", 2), ("per-uav", 3), ("global", 3)):
            pc = int(d.paper[(name, c, u)]["solutions_found"])
            oc = float(d.row("original-code", name, c, u)["solutions_mean"])
            pw = float(d.row("paper", name, c, u)["solutions_mean"])
            line.append(f"{pc} / {oc:.2f} / {pw:.2f}")
            if abs(oc - pc) < abs(pw - pc):
                closer_oc += 1
            else:
                cells.append(f"{name} {c} {u}: paper {pc}, oc {oc:.2f}, pw {pw:.2f}")
        print(f"| {name} | " + " | ".join(line) + " |")
    print(f"original-code closer in {closer_oc} of 16; exceptions: {cells}")
    closer_pw, lst = 0, []
    for c, u in (("per-uav", 2), ("global", 2), ("per-uav", 3), ("global", 3)):
        pc = int(d.paper[("5x5", c, u)]["solutions_found"])
        oc = float(d.row("original-code", "5x5", c, u)["solutions_mean"])
        pw = float(d.row("paper", "5x5", c, u)["solutions_mean"])
        closer_pw += abs(pw - pc) < abs(oc - pc)
        lst.append(f"{c} {u}: paper {pc}, pw {pw:.2f}, oc {oc:.2f}")
    print(f"5x5: paper preset closer in {closer_pw} of 4: {lst}")
    ps = []
    for name in MAPS:
        pw = d.val("paper", name, "baseline", 1, "solutions_mean")
        oc = d.val("original-code", name, "baseline", 1, "solutions_mean")
        print(
            f"1 UAV {name}: paper preset {pw}, original-code {oc}, paper "
            f"{d.paper[(name, 'baseline', 1)]['solutions_found']}"
        )
        a = d.per_seed("paper", name, "baseline", 1)
        b = d.per_seed("original-code", name, "baseline", 1)
        ps.append(stats.mannwhitneyu(a, b, alternative="two-sided").pvalue)
        print(f"    MWU paper preset vs original-code, 1 UAV {name}: p = {g(ps[-1])}")
    print("    Holm over the 5 maps:", [g(x) for x in holm(ps)])


def b3_budget(d: Data):
    print("\n== B3 paper far below both presets; budget fractions ==")
    for name in MAPS:
        for c, u in ROWS:
            pc = int(d.paper[(name, c, u)]["solutions_found"])
            lows = [
                float(d.row(p, name, c, u)["solutions_ci_low"]) for p in ("paper", "original-code")
            ]
            means = [
                float(d.row(p, name, c, u)["solutions_mean"]) for p in ("paper", "original-code")
            ]
            if pc < min(lows):
                print(
                    f"paper {pc} below both CIs: {name} {label(c, u)}: means {means}, "
                    f"ratio {min(means) / pc:.2f}x"
                )
    for p in PRESETS:
        r = d.row(p, "8x8", "baseline", 1)
        print(
            f"8x8 1 UAV {p}: {float(r['solutions_mean']):.2f}, seeds >= paper "
            f"{100 * float(r['share_seeds_ge_paper']):.0f}%"
        )
    for name in ("8x8",):
        for c, u in ROWS:
            m = d.matrix("paper", name, c, u)
            budget = d.summary("paper", name, c, u)["step_budget"]
            steps = np.where(m[0] == 1, m[1], 1 << 30)
            counts = [(steps <= f * budget).sum(axis=1).mean() for f in (0.25, 0.5, 0.75, 1.0)]
            pc = int(d.paper[(name, c, u)]["solutions_found"])
            print(
                f"paper preset {name} {label(c, u)} (budget {budget}): within 1/4, 1/2, 3/4, 1 of "
                f"budget: {', '.join(f2(x) for x in counts)}; paper {pc}; ratio (larger/smaller) "
                f"half budget {max(counts[1], pc) / min(counts[1], pc):.2f}, full "
                f"{max(counts[3], pc) / min(counts[3], pc):.2f}"
            )


def b4_global(d: Data):
    print("\n== B4 global vs per-uav (table3_tests.csv) ==")
    pairs = [t for t in d.tests if t["map"]]
    totals = {"sol": [0, 0, 0], "best": [0, 0, 0]}
    n_done = 0
    for preset in PRESETS:
        mine = [t for t in pairs if t["preset"] == preset]
        done = [t for t in mine if t["status"] == "done"]
        n_done += len(done)
        print(f"-- {preset}: {len(done)} of {len(mine)} pairs done")
        # worst case for a preset with pending pairs: the pending ones get p = 1 (Holm over 10)
        worst = {}
        for kind in ("solutions", "best"):
            ps = [float(t[f"{kind}_p"]) for t in done] + [1.0] * (len(mine) - len(done))
            worst[kind] = holm(ps)[: len(done)]
        for i, t in enumerate(done):
            out = []
            for kind, key in (("solutions", "sol"), ("best", "best")):
                p = float(t[f"{kind}_p_holm"])
                eff = float(t[f"{kind}_effect"])
                mg, mp = t[f"{kind}_median_global"], t[f"{kind}_median_per_uav"]
                # for solutions, global better if eff > 0.5; for best makespan if eff < 0.5
                gbetter = eff > 0.5 if kind == "solutions" else eff < 0.5
                verdict = "level" if p >= 0.05 else ("global" if gbetter else "per-uav")
                totals[key][["global", "per-uav", "level"].index(verdict)] += 1
                w = worst[kind][i]
                robust = (
                    "" if (p < 0.05) == (w < 0.05) else f" [Holm over 10 with pending p=1: {g(w)}]"
                )
                out.append(f"{kind} {mg}/{mp} Holm p {g(p)} -> {verdict}{robust}")
            print(f"   {t['map']} {t['uavs']}: " + "; ".join(out))
    print(
        f"totals over {n_done} done pairs: solutions global/per-uav/level = {totals['sol']}, "
        f"best makespan = {totals['best']}"
    )


def median_best(m):
    solved, steps = m[0], m[1]
    best = [steps[s][solved[s] == 1].min() for s in range(solved.shape[0]) if solved[s].any()]
    return float(np.median(best)), len(best)


def b5_slopes(d: Data):
    print("\n== B5 time vs cells (table3_tests.csv slope lines) ==")
    for t in d.tests:
        if t["line"]:
            print(
                f"{t['preset']} {t['line']} maps {t['maps']}: median slope {float(t['slope']):.2f} "
                f"[{float(t['slope_low']):.2f}, {float(t['slope_high']):.2f}], best slope "
                f"{float(t['best_slope']):.2f} [{float(t['best_slope_low']):.2f}, "
                f"{float(t['best_slope_high']):.2f}], rho {float(t['spearman_rho']):.2f} "
                f"p {float(t['spearman_p']):.3f}, paper {float(t['paper_time_slope']):.2f}, "
                f"bound {float(t['lower_bound_slope']):.2f}"
            )
    for preset in PRESETS:
        for c, u in ROWS:
            cells, meds, info = [], [], []
            for name, n in MAPS.items():
                m = d.matrix(preset, name, c, u)
                if m is None:
                    info.append(f"{name}: PENDING")
                    continue
                med, k = median_best(m)
                cells.append(n)
                meds.append(med)
                info.append(f"{name}: {med:g} ({k} seeds)")
            s = slope(cells, meds) if len(cells) >= 2 else math.nan
            print(f"median best per seed {preset} {label(c, u)}: {', '.join(info)}; slope {s:.2f}")


def b6_exploration(d: Data):
    print("\n== B6 exploration ==")
    m = d.matrix("paper", "5x5", "baseline", 1)
    print(f"paper preset epsilon: episode 1 {m[2][0, 0]:.4f}, episode 30 {m[2][0, -1]:.4f}")
    m = d.matrix("original-code", "5x5", "baseline", 1)
    print(f"original-code epsilon: episode 1 {m[2][0, 0]:.4f}, episode 30 {m[2][0, -1]:.4f}")

    def early_late(p, n, c, u):
        m = d.matrix(p, n, c, u)
        if m is None:
            return f"PENDING({p} {n} {c} {u})"
        share = m[0].mean(axis=0)
        return f"{100 * share[:5].mean():.0f}% -> {100 * share[-5:].mean():.0f}%"

    for n in MAPS:
        print(f"paper global 2 {n}: {early_late('paper', n, 'global', 2)}")
    print(f"paper 1 UAV 7x7: {early_late('paper', '7x7', 'baseline', 1)}")
    for n in ("6x6", "8x8"):
        print(f"paper per-uav 2 {n}: {early_late('paper', n, 'per-uav', 2)}")
    print(f"original-code per-uav 2 6x6: {early_late('original-code', '6x6', 'per-uav', 2)}")
    # all done experiments: does the share fall, and does the median solved steps rise?
    fall = rise = n_done = rise_possible = 0
    paper_rise = [0, 0]
    no_rise = []
    lst = []
    for p in PRESETS:
        for n in MAPS:
            for c, u in ROWS:
                m = d.matrix(p, n, c, u)
                if m is None:
                    continue
                n_done += 1
                solved, steps = m[0], m[1]
                if solved[:, -5:].mean() < solved[:, :5].mean():
                    fall += 1
                else:
                    print(
                        f"    share does not fall: {p} {n} {label(c, u)}: "
                        f"{100 * solved[:, :5].mean():.0f}% -> {100 * solved[:, -5:].mean():.0f}%"
                    )
                early = steps[:, :5][solved[:, :5] == 1]
                late = steps[:, -5:][solved[:, -5:] == 1]
                if early.size and late.size:
                    rise_possible += 1
                    rise += np.median(late) > np.median(early)
                    if np.median(late) <= np.median(early):
                        no_rise.append(n)
                    if p == "paper":
                        paper_rise[0] += np.median(late) > np.median(early)
                        paper_rise[1] += 1
                    lst.append(
                        f"{p} {n} {label(c, u)}: {np.median(early):g} -> {np.median(late):g}"
                    )
    print(f"solved share falls from episodes 1-5 to 26-30 in {fall} of {n_done} done experiments")
    print(
        f"median steps of solved episodes (1-5 -> 26-30) rises in {rise} of {rise_possible}"
        f" (paper preset: {paper_rise[0]} of {paper_rise[1]}); of the {len(no_rise)} others, "
        f"{sum(n in ('8x8', '9x9') for n in no_rise)} on 8x8-9x9"
    )
    for x in lst:
        print("   ", x)
    for p in ("paper", "original-code"):
        for c, u in ROWS[:4]:
            r = d.row(p, "5x5", c, u)
            print(
                f"5x5 {p} {label(c, u)}: median makespan {r['median_makespan']} / bound "
                f"{r['lower_bound']} = {float(r['median_makespan']) / float(r['lower_bound']):.1f}x"
            )


def b7_defects(d: Data):
    print("\n== B7 defects on 5x5 (original-code vs paper preset) ==")
    for c, u in (("baseline", 1), ("per-uav", 2), ("global", 2), ("per-uav", 3), ("global", 3)):
        a, b = d.row("original-code", "5x5", c, u), d.row("paper", "5x5", c, u)
        ma, mb = float(a["solutions_mean"]), float(b["solutions_mean"])
        pa, pb = d.per_seed("original-code", "5x5", c, u), d.per_seed("paper", "5x5", c, u)
        p = stats.mannwhitneyu(pa, pb, alternative="two-sided").pvalue
        print(
            f"{label(c, u)}: oc {ma:.2f} [{float(a['solutions_ci_low']):.2f}, "
            f"{float(a['solutions_ci_high']):.2f}] vs paper {mb:.2f} "
            f"[{float(b['solutions_ci_low']):.2f}, "
            f"{float(b['solutions_ci_high']):.2f}]: cost {100 * (1 - ma / mb):.1f}%, MWU p {g(p)}; "
            f"best {a['best_makespan']} vs {b['best_makespan']} "
            f"({float(a['best_makespan']) / float(b['best_makespan']):.2f}x)"
        )


def b8_improved(d: Data):
    print("\n== B8 improved vs paper preset (two-sided MWU of solutions per seed, uncorrected) ==")
    one = []
    for name in MAPS:
        for c, u in ROWS:
            a, b = d.row("improved", name, c, u), d.row("paper", name, c, u)
            if a["status"] != "done":
                print(
                    f"{name} {label(c, u)}: PENDING(improved {name} {c} {u}); paper "
                    f"{float(b['solutions_mean']):.2f}"
                )
                continue
            pa, pb = d.per_seed("improved", name, c, u), d.per_seed("paper", name, c, u)
            res = stats.mannwhitneyu(pa, pb, alternative="two-sided")
            overlap = not (
                float(a["solutions_ci_low"]) > float(b["solutions_ci_high"])
                or float(b["solutions_ci_low"]) > float(a["solutions_ci_high"])
            )
            if c == "baseline":
                one.append(res.pvalue)
            print(
                f"{name} {label(c, u)}: improved {float(a['solutions_mean']):.2f} "
                f"[{float(a['solutions_ci_low']):.2f}, "
                f"{float(a['solutions_ci_high']):.2f}] vs paper "
                f"{float(b['solutions_mean']):.2f} [{float(b['solutions_ci_low']):.2f}, "
                f"{float(b['solutions_ci_high']):.2f}], CIs overlap: {overlap}, "
                f"MWU p {g(res.pvalue)}, "
                f"P(I>P) {res.statistic / (len(pa) * len(pb)):.2f}; best {a['best_makespan']} vs "
                f"{b['best_makespan']}, median {a['median_makespan']} vs {b['median_makespan']}"
            )
    print("1 UAV: Holm over the 5 maps:", [g(x) for x in holm(one)])
    for preset in ("improved",):
        lev = [
            (n, c, u)
            for n in MAPS
            for c, u in ROWS
            if d.done(preset, n, c, u) and float(d.row(preset, n, c, u)["vs_walk_p_holm"]) >= 0.05
        ]
        print(f"improved rows level with the walk: {lev or 'none'}")


def b9_greedy(d: Data):
    print("\n== B9 greedy evaluation ==")
    n_done = 0
    for preset in PRESETS:
        covs = {"per-uav": [], "global": [], "baseline": []}
        for name, c, u, r in d.done_rows(preset):
            n_done += 1
            covs[c].append((float(r["greedy_coverage_median"]), name, u))
            if int(r["greedy_finished"]) > 0:
                gr = d.summary(preset, name, c, u)["greedy"]
                spans = [s for s, ok in zip(gr["makespan"], gr["finished"], strict=True) if ok]
                print(
                    f"{preset} {name} {label(c, u)}: {r['greedy_finished']}/32 finished, "
                    f"makespans "
                    f"{sorted(spans)} (bound {r['lower_bound']}); median coverage "
                    f"{100 * float(r['greedy_coverage_median']):.0f}%; "
                    f"note: {r['greedy_note'] or '-'}"
                )
            span = float(r["greedy_makespan_median"])
            if math.isfinite(span):
                print(f"   finite greedy median makespan {span} in {preset} {name} {label(c, u)}")
        for c, v in covs.items():
            if v:
                lo, hi = min(v), max(v)
                print(
                    f"{preset} {c}: greedy median coverage {100 * lo[0]:.0f}% ({lo[1]} {lo[2]}) - "
                    f"{100 * hi[0]:.0f}% ({hi[1]} {hi[2]}), {len(v)} rows"
                )
    print(f"{n_done} done rows in all")
    print("greedy median coverage, improved against paper, per row:")
    for name in MAPS:
        for c, u in ROWS:
            a, b = d.row("improved", name, c, u), d.row("paper", name, c, u)
            ca = (
                f"{100 * float(a['greedy_coverage_median']):.0f}%"
                if a["status"] == "done"
                else f"PENDING(improved {name} {c} {u} greedy)"
            )
            print(
                f"   {name} {label(c, u)}: {ca} vs {100 * float(b['greedy_coverage_median']):.0f}%"
            )


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--table", default=Path("results/paper_table3"), type=Path)
    ap.add_argument("--sweep", default="results/paper_table3/sweep", type=Path)
    ap.add_argument("--paper", default=Path("jaxswarm/data/paper_table3.csv"), type=Path)
    args = ap.parse_args()
    d = Data(args.table, args.sweep, args.paper)
    for step in (
        b1_walk,
        b2_collapse,
        b3_budget,
        b4_global,
        b5_slopes,
        b6_exploration,
        b7_defects,
        b8_improved,
        b9_greedy,
    ):
        step(d)


if __name__ == "__main__":
    main()
