"""jaxswarm-plot: every figure is written, non-empty and of the declared size."""

from __future__ import annotations

import shutil
import struct
from pathlib import Path

import numpy as np
import pytest
from test_sweep import fake_experiment, fake_run

from jaxswarm.analysis import plots
from jaxswarm.cli import plot as plot_cli
from jaxswarm.config import TrainConfig
from jaxswarm.evaluate.learned import baselines_of_run
from jaxswarm.evaluate.walk import random_walk
from tests.conftest import REPO as ROOT


def png_size(path: Path) -> tuple[int, int]:
    """(width, height) in pixels from the PNG header."""
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    return struct.unpack(">II", head[16:24])


def expected(kind: str) -> tuple[int, int]:
    width, height = plots.SIZES[kind]
    return round(width * plots.DPI), round(height * plots.DPI)


def test_run_figures(tmp_path):
    cfg = TrainConfig(rows=3, cols=4, num_uavs=2, seeds=3, episodes=4, max_steps=20)
    run_dir = fake_run(tmp_path / "run", cfg, solve=0.5)
    assert plot_cli.main([str(run_dir)]) == 0
    for kind in plots.RUN_FIGURES:
        path = run_dir / "figures" / f"{kind}.png"
        assert path.stat().st_size > 5_000, kind
        assert png_size(path) == expected(kind), kind


@pytest.mark.slow
def test_sweep_figures_and_partial_sweep(tmp_path):
    out = tmp_path / "sweep"
    base = TrainConfig(seeds=3, episodes=3, max_steps=60)
    for i, (rows, k, ctrl) in enumerate([(2, 1, "global"), (3, 1, "global"), (3, 2, "per-uav")]):
        fake_experiment(out, "paper", base.replace(rows=rows, cols=rows, num_uavs=k,
                                                   controller=ctrl), seed=i)  # fmt: skip
    figures = tmp_path / "figs"
    assert plot_cli.main([str(out), "--out", str(figures), "--sweep-only"]) == 0
    for kind, name in (("time_vs_cells", "time_vs_cells"), ("solutions", "solutions")):
        path = figures / f"{name}.png"
        assert path.stat().st_size > 5_000 and png_size(path) == expected(kind)
    assert not [p for p in figures.iterdir() if p.is_dir()]  # --sweep-only: no run figures
    written = plots.plot_sweep(out, figures, walk=random_walk, experiments=True)
    assert len(written) == 2 + 3 * len(plots.RUN_FIGURES)
    assert (figures / "paper-3x3-2uav-per-uav" / "heatmap.png").stat().st_size > 5_000


def test_visit_counts_count_arrivals_not_blocked_moves():
    # one UAV: start (0, 0), right, blocked (stays), down, up -> (0, 1) twice
    path = np.array([[[0, 0]], [[0, 1]], [[0, 1]], [[1, 1]], [[0, 1]]])
    counts = plots.visit_counts(path, 2, 3)
    np.testing.assert_array_equal(counts[0], [[1, 2, 0], [0, 1, 0]])


def test_plot_cli_rejects_a_folder_that_is_not_a_run(tmp_path, capsys):
    assert plot_cli.main([str(tmp_path)]) == 2
    assert "neither a run folder" in capsys.readouterr().err
    assert plot_cli.main([str(tmp_path / "missing")]) == 2
    assert "is not a folder" in capsys.readouterr().err


def test_learning_curve_keeps_the_random_walk_off_the_axis(tmp_path, monkeypatch):
    """The committed 5x5 / 1 UAV pqn run: walk 202 steps, budget 96, bound = classic = frontier
    = 24. The y axis ends near the budget, the walk is an annotation, the coinciding lines are
    named with their values."""
    run = tmp_path / "run"
    shutil.copytree(ROOT / "results/learned_coverage/sweep/pqn-5x5-1uav-shared", run)
    saved = []
    monkeypatch.setattr(plots, "_save", lambda fig, path: saved.append(fig) or path)
    plots.plot_learning_curve(run, tmp_path / "curve.png", baselines_of_run)
    (ax,) = [a for a in saved[0].axes if a.get_visible()]
    low, high = ax.get_ylim()
    assert low == 0 and 96 <= high < 110  # the budget on the axis, the walk's 202 above it
    texts = [t.get_text() for t in ax.texts]
    assert texts == ["random walk (median): 202 steps"]
    labels = ax.get_legend_handles_labels()[1]
    for label in ("lower bound (24)", "classic planner (24)", "nearest frontier (24)", "budget"):
        assert label in labels, labels
    assert not any(label.startswith("random walk") for label in labels)
