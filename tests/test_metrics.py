"""Tests of the across-seed statistics, with hand-computed values (no SciPy in the expectations).

Student-t quantiles used: t(0.975, 1) = 12.706204736174694, t(0.975, 3) = 3.182446305284263,
t(0.95, 3) = 2.3533634348018233.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from jaxswarm.analysis.metrics import (
    format_summary,
    forward_fill_curves,
    mean_ci,
    summarise,
)
from jaxswarm.classic.bounds import makespan_lower_bound

T975_1 = 12.706204736174694
T975_3 = 3.182446305284263
T95_3 = 2.3533634348018233


def test_mean_ci_four_samples():
    mean, low, high = mean_ci(np.array([1, 2, 3, 4]))
    sem = 0.6454972243679028  # sqrt(5 / 3) / 2: sample std (ddof 1) over sqrt(n)
    assert mean == 2.5
    assert low == pytest.approx(2.5 - T975_3 * sem, rel=1e-12)
    assert high == pytest.approx(2.5 + T975_3 * sem, rel=1e-12)
    assert high - mean == pytest.approx(2.054260256760879, rel=1e-12)


def test_mean_ci_other_confidence_and_order_and_shape():
    mean, low, high = mean_ci(np.array([[4.0, 1.0], [3.0, 2.0]]), confidence=0.90)
    assert mean == 2.5
    assert high - mean == pytest.approx(T95_3 * 0.6454972243679028, rel=1e-12)
    assert mean - low == pytest.approx(high - mean, rel=1e-12)


def test_mean_ci_two_samples():
    mean, low, high = mean_ci([0.0, 2.0])  # sem = sqrt(2) / sqrt(2) = 1
    assert mean == 1.0
    assert (low, high) == pytest.approx((1.0 - T975_1, 1.0 + T975_1), rel=1e-12)


@pytest.mark.parametrize("values", [[7.0], [3, 3, 3, 3], np.full(16, 0.25)])
def test_mean_ci_collapses(values):
    mean, low, high = mean_ci(values)
    assert mean == low == high == pytest.approx(float(np.mean(values)))


def test_mean_ci_empty_is_nan():
    assert all(math.isnan(v) for v in mean_ci(np.array([])))


@pytest.mark.parametrize(
    "cells, uavs, starts, expected",
    [
        (25, 1, 1, 24),
        (81, 3, 1, 27),  # ceil(80 / 3)
        (80, 3, 1, 27),  # ceil(79 / 3)
        (79, 3, 1, 26),
        (9, 2, 1, 4),
        (1, 1, 1, 0),
        (10, 3, 3, 3),  # three start cells: ceil(7 / 3)
        (2, 5, 3, 0),  # more starts than cells: never negative
    ],
)
def test_makespan_lower_bound(cells, uavs, starts, expected):
    assert makespan_lower_bound(cells, uavs, starts) == expected


def test_forward_fill_curves():
    curve = np.array([[1, 3, 0, 0], [2, 2, 4, 4], [5, 9, 9, 7]])
    steps = np.array([2, 4, 1])
    np.testing.assert_array_equal(
        forward_fill_curves(curve, steps), [[1, 3, 3, 3], [2, 2, 4, 4], [5, 5, 5, 5]]
    )
    # a leading seed axis
    stacked = np.stack([curve, curve[::-1]])
    filled = forward_fill_curves(stacked, np.stack([steps, steps[::-1]]))
    np.testing.assert_array_equal(filled[0], forward_fill_curves(curve, steps))
    np.testing.assert_array_equal(filled[1], forward_fill_curves(curve[::-1], steps[::-1]))


def hand_metrics() -> dict[str, np.ndarray]:
    """2 seeds x 3 episodes x 2 UAVs on a 3x3 map (9 cells): every number below is by hand."""
    steps = np.array([[5, 9, 4], [9, 9, 9]])
    valid = np.array([[[3, 2], [2, 1], [2, 2]], [[1, 1], [2, 0], [1, 1]]])  # sums 12 and 6
    return {
        "solved": np.array([[True, False, True], [False, False, False]]),
        "steps": steps,
        "valid_actions": valid,
        "total_actions": np.repeat(steps[..., None], 2, axis=-1),  # TA 36 and 54
        "nonfinite": np.array([[False, False, False], [False, True, False]]),
    }


def test_summarise_by_hand():
    s = summarise(hand_metrics(), num_cells=9, num_uavs=2, run_s=3.0, executed_steps=54)
    assert s["seeds"] == 2 and s["episodes"] == 3
    assert s["solutions_per_seed_mean"] == 1.0  # found 2 and 0
    assert s["solutions_per_seed_ci95"] == pytest.approx([1.0 - T975_1, 1.0 + T975_1])
    assert (s["solutions_per_seed_min"], s["solutions_per_seed_max"]) == (0, 2)
    assert s["seeds_with_a_solution"] == 1
    assert s["best_makespan"] == 4 and s["median_makespan"] == 4.5
    assert s["makespan_lower_bound"] == 4  # ceil(8 / 2)
    assert s["best_gap_percent"] == 0.0
    assert s["pa_mean"] == pytest.approx((12 / 36 + 6 / 54) / 2)  # PA 1/3 and 1/9
    half = T975_1 * (1 / 3 - 1 / 9) / 2  # two samples: sem = |a - b| / 2
    assert s["pa_ci95"] == pytest.approx([2 / 9 - half, 2 / 9 + half])
    assert s["agent_steps"] == 90
    assert s["nonfinite_episodes"] == 1
    assert s["run_s"] == 3.0 and s["agent_steps_per_s"] == pytest.approx(30.0)
    # 27 loop iterations of one vmapped block of both seeds: 54 env-steps, 45 of them played
    assert s["executed_env_steps"] == 54
    assert s["wasted_share"] == pytest.approx(1.0 - 45 / 54)
    text = format_summary(s, "hand")
    assert text.splitlines()[0] == "hand"
    assert "NON-FINITE episodes" in text and "1.00 of 3" in text


def test_summarise_without_solutions():
    metrics = hand_metrics()
    metrics["solved"] = np.zeros_like(metrics["solved"])
    metrics["nonfinite"] = np.zeros_like(metrics["nonfinite"])
    s = summarise(metrics, num_cells=9, num_uavs=2)
    assert s["solutions_per_seed_mean"] == 0.0
    assert s["solutions_per_seed_ci95"] == [0.0, 0.0]
    assert s["best_makespan"] is None and s["median_makespan"] is None
    assert s["best_gap_percent"] is None
    assert "run_s" not in s and "wasted_share" not in s
    assert "NON-FINITE" not in format_summary(s, "none")


def test_summarise_gap_percent():
    metrics = hand_metrics()
    metrics["steps"] = metrics["steps"] + 1  # best solved makespan 5 against the bound 4
    s = summarise(metrics, num_cells=9, num_uavs=2)
    assert s["best_makespan"] == 5
    assert s["best_gap_percent"] == pytest.approx(25.0)
