"""Smoke tests of scripts/: each runs on the committed results (or a copy of two experiments of
them) or with --help, and its output says what the results READMEs quote."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SWEEP = ROOT / "results" / "paper_table3" / "sweep"


def run(script: str, *args: str) -> str:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "JAX_PLATFORMS": "cpu"}
    done = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / script), *args],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_table3_findings_recomputes_the_walk_verdicts_of_the_committed_table():
    out = run("table3_findings.py")
    assert "== B1 random walk ==" in out
    assert "paper: fewer 25, more 0, level 0, pending 0" in out  # table3.md: every row below
    assert "PENDING" not in out  # all 75 experiments are committed


def test_table3_extra_stats_on_two_experiments(tmp_path):
    for name in ("paper-5x5-1uav-global", "paper-6x6-1uav-global"):
        shutil.copytree(SWEEP / name, tmp_path / name)
    out = run("table3_extra_stats.py", "--sweep", str(tmp_path))
    assert "  paper-5x5-1uav-global: 100% -> 98%" in out
    assert "paper 1uav-global: {25: 39.5, 36: 97.5}, 2.48" in out  # the best-makespan slope
    assert "paper-8x8" not in out  # only the folder it was given


def test_defect_table_rows():
    out = run("defect_table.py")
    lines = [line for line in out.splitlines() if line.startswith("| ")]
    assert lines[0].startswith("| 6x6, 2 UAVs | network |")
    assert "| paper as written (no defect) | per-uav | 24.66 [23.66, 25.65] (20-29) |" in out
    assert len(lines) >= 10  # the header, the two references and the nine one-defect rows


@pytest.mark.parametrize(
    "script, words",
    [("lr_sweep.py", ("--mode", "vmap", "per-value"))],
)
def test_training_scripts_parse_their_arguments(script, words):
    out = run(script, "--help")
    assert out.startswith("usage:")
    assert all(word in out for word in words)


def test_coverage_spread_counts_the_seeds_over_the_bound():
    out = run("coverage_spread.py")
    assert "9x9/1 median 87.0 table 87.0 count bound 80" in out  # the median is the table's
    assert out.splitlines()[-1] == "seed runs 240 over 1.125x 18 over 1.25x 2"
