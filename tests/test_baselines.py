"""Tests of the classic coverage planners and lower bounds (jaxswarm.classic.planner, .bounds)."""

from __future__ import annotations

import jax
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from jaxswarm.classic.bounds import lower_bound, lower_bounds, reachable_mask
from jaxswarm.classic.planner import (
    BaselineInputError,
    ClassicPlan,
    actions_from_path,
    paths_to_array,
    plan_classic,
    validate_paths,
)
from jaxswarm.env import env


def l_shape() -> np.ndarray:
    mask = np.zeros((7, 6), bool)
    mask[:, :2] = True  # vertical bar
    mask[5:, :] = True  # foot
    return mask


def u_shape() -> np.ndarray:
    mask = np.ones((6, 7), bool)
    mask[:4, 2:5] = False  # the U's inside, open at the top
    return mask


def holes() -> np.ndarray:
    mask = np.ones((8, 9), bool)
    mask[2:4, 2:4] = False
    mask[5, 5:8] = False
    mask[1, 6] = False
    return mask


def check(plan: ClassicPlan, mask: np.ndarray, start, num_uavs: int | None) -> None:
    """Valid, covering, consistent plan with makespan at least the lower bound."""
    validate_paths(mask, start, plan.paths)
    assert plan.makespan == max(len(p) - 1 for p in plan.paths)
    assert plan.lower_bound == lower_bound(mask, start, num_uavs)
    assert plan.makespan >= plan.lower_bound
    if plan.lower_bound:
        assert plan.gap_percent == pytest.approx(100 * (plan.makespan / plan.lower_bound - 1))
    for path in plan.paths:
        assert path.dtype == np.int64 and path.ndim == 2 and path.shape[1] == 2


@pytest.mark.parametrize("size", [5, 6, 7, 8, 9])
@pytest.mark.parametrize("num_uavs", [1, 2, 3])
def test_square_maps_from_corner(size: int, num_uavs: int) -> None:
    mask = np.ones((size, size), bool)
    plan = plan_classic(mask, (0, 0), num_uavs)
    check(plan, mask, (0, 0), num_uavs)
    assert plan.num_uavs == num_uavs
    assert all(tuple(p[0]) == (0, 0) for p in plan.paths)
    if num_uavs == 1:
        assert plan.makespan == size * size - 1


@pytest.mark.parametrize("shape", [(4, 7), (7, 4), (1, 6), (6, 1), (2, 3), (3, 8), (1, 1)])
def test_single_uav_rectangle_from_each_corner_is_optimal(shape: tuple[int, int]) -> None:
    rows, cols = shape
    mask = np.ones(shape, bool)
    for corner in [(0, 0), (0, cols - 1), (rows - 1, 0), (rows - 1, cols - 1)]:
        plan = plan_classic(mask, corner, 1)
        check(plan, mask, corner, 1)
        assert plan.makespan == rows * cols - 1  # a Hamiltonian path: no move is wasted


@pytest.mark.parametrize(
    ("shape", "start"), [((4, 7), (1, 3)), ((7, 4), (6, 2)), ((1, 6), (0, 2)), ((3, 5), (2, 4))]
)
@pytest.mark.parametrize("num_uavs", [1, 2, 3])
def test_non_square_maps(shape, start, num_uavs: int) -> None:
    mask = np.ones(shape, bool)
    check(plan_classic(mask, start, num_uavs), mask, start, num_uavs)


@pytest.mark.parametrize(
    ("mask_fn", "start"),
    [(l_shape, (0, 0)), (l_shape, (6, 5)), (u_shape, (0, 0)), (u_shape, (0, 6)), (holes, (4, 4))],
)
@pytest.mark.parametrize("num_uavs", [1, 2, 3])
def test_concave_fields_and_holes(mask_fn, start, num_uavs: int) -> None:
    mask = mask_fn()
    plan = plan_classic(mask, start, num_uavs)
    check(plan, mask, start, num_uavs)


def test_unreachable_cells_are_ignored() -> None:
    mask = np.ones((5, 7), bool)
    mask[:, 3] = False  # wall: columns 4..6 cannot be reached from the left
    plan = plan_classic(mask, (2, 0), 2)
    check(plan, mask, (2, 0), 2)
    cells = np.concatenate(plan.paths)
    assert cells[:, 1].max() <= 2
    assert reachable_mask(mask, (2, 0)).sum() == 15
    assert lower_bounds(mask, (2, 0), 2)["counting"] == 7  # ceil((15 - 1) / 2)


def test_per_uav_starts_in_separate_components() -> None:
    mask = np.ones((4, 7), bool)
    mask[:, 3] = False
    starts = np.array([[0, 0], [3, 6], [1, 1]])
    plan = plan_classic(mask, starts)
    check(plan, mask, starts, 3)
    assert [tuple(p[0]) for p in plan.paths] == [(0, 0), (3, 6), (1, 1)]
    right = plan.paths[1]
    assert right[:, 1].min() >= 4  # the right-hand UAV covers its own side alone


@st.composite
def split_masks(draw):
    """A random mask with holes, a wall column and a right part the start cannot reach."""
    rows = draw(st.integers(1, 8))
    left_cols = draw(st.integers(1, 7))
    right_cols = draw(st.integers(1, 3))
    density = draw(st.floats(0.45, 1.0))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    left = rng.random((rows, left_cols)) < density
    left[rng.integers(rows), rng.integers(left_cols)] = True
    right = rng.random((rows, right_cols)) < density
    right[rng.integers(rows), rng.integers(right_cols)] = True
    mask = np.concatenate([left, np.zeros((rows, 1), bool), right], axis=1)
    cells = np.argwhere(left)
    start = tuple(int(v) for v in cells[draw(st.integers(0, len(cells) - 1))])
    return mask, start


@given(split_masks(), st.integers(1, 4))
def test_random_masks_with_holes(case, num_uavs: int) -> None:
    mask, start = case
    plan = plan_classic(mask, start, num_uavs)
    check(plan, mask, start, num_uavs)
    reach = reachable_mask(mask, start)
    assert (mask & ~reach).any()  # the right part exists and cannot be reached
    cells = np.concatenate(plan.paths)
    assert reach[cells[:, 0], cells[:, 1]].all()
    assert _same_plan(plan, plan_classic(mask, start, num_uavs))


@given(split_masks(), st.integers(2, 4), st.integers(0, 2**31 - 1))
def test_random_per_uav_starts(case, num_uavs: int, seed: int) -> None:
    mask, _ = case
    cells = np.argwhere(mask)
    rng = np.random.default_rng(seed)
    starts = cells[rng.integers(len(cells), size=num_uavs)]
    plan = plan_classic(mask, starts)
    check(plan, mask, starts, num_uavs)


def _same_plan(a: ClassicPlan, b: ClassicPlan) -> bool:
    return (
        a.makespan == b.makespan
        and a.method == b.method
        and len(a.paths) == len(b.paths)
        and all(np.array_equal(p, q) for p, q in zip(a.paths, b.paths, strict=True))
    )


def test_deterministic() -> None:
    for mask, start, k in [
        (holes(), (4, 4), 3),
        (u_shape(), (0, 0), 2),
        (np.ones((9, 9)), (0, 0), 3),
    ]:
        assert _same_plan(plan_classic(mask, start, k), plan_classic(mask, start, k))


# ----------------------------------------------------------------------------- lower bounds


def test_lower_bounds_by_hand() -> None:
    full3 = np.ones((3, 3), bool)
    # 9 cells, 1 UAV from a corner: 8 new cells; farthest cell (2, 2) is 4 away; colours 5/4.
    assert lower_bounds(full3, (0, 0), 1) == {
        "counting": 8,
        "dead_end": 8,
        "distance": 4,
        "reach": 8,
        "parity": 8,
        "colour_reach": 8,
    }
    # From (0, 1), the minority colour (4 cells): the 5 cells of the other colour need landings
    # at odd steps 1, 3, ..., 9, so 9 moves.
    assert lower_bounds(full3, (0, 1), 1) == {
        "counting": 8,
        "dead_end": 8,
        "distance": 3,
        "reach": 8,
        "parity": 9,
        "colour_reach": 9,
    }
    assert lower_bound(full3, (0, 1), 1) == 9
    # 2 UAVs from the centre: 8 new cells / 2 = 4; corners 2 away; other colour has 4 cells
    # (landed on at odd steps), own colour 4 corners (even steps): 2 * floor(T / 2) >= 4.
    assert lower_bounds(full3, (1, 1), 2) == {
        "counting": 4,
        "dead_end": 4,
        "distance": 2,
        "reach": 4,
        "parity": 4,
        "colour_reach": 4,
    }

    plus = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], bool)
    # Four dead ends around the start: one UAV leaves three of them by a wasted move.
    assert lower_bounds(plus, (1, 1), 1) == {
        "counting": 4,
        "dead_end": 7,
        "distance": 1,
        "reach": 4,
        "parity": 7,
        "colour_reach": 7,
    }
    assert lower_bounds(plus, (1, 1), 2) == {
        "counting": 2,
        "dead_end": 3,
        "distance": 1,
        "reach": 2,
        "parity": 3,
        "colour_reach": 3,
    }

    corridor = np.ones((1, 6), bool)
    # From (0, 2) with 2 UAVs: ceil(5 / 2) = 3; (0, 5) is 3 away; both ends may be last cells.
    assert lower_bounds(corridor, (0, 2), 2) == {
        "counting": 3,
        "dead_end": 3,
        "distance": 3,
        "reach": 3,
        "parity": 3,
        "colour_reach": 3,
    }
    # Two distinct starts at the ends of a 1x5 corridor: 3 new cells, the middle 2 away.
    starts = np.array([[0, 0], [0, 4]])
    assert lower_bounds(np.ones((1, 5), bool), starts) == {
        "counting": 2,
        "dead_end": 2,
        "distance": 2,
        "reach": 2,
        "parity": 2,
        "colour_reach": 2,
    }
    # 3 UAVs from a corner of 5x5: the cells within 1, 2, 3 steps are 3, 6, 10, so the visited
    # count is at most 3, 6, 9, then + 3 a step: 24 cells after 8 steps, 25 after 9. Counting
    # (ceil(24 / 3)) and distance (8, the far corner) both give 8.
    full5 = np.ones((5, 5), bool)
    assert lower_bounds(full5, (0, 0), 3) == {
        "counting": 8,
        "dead_end": 8,
        "distance": 8,
        "reach": 9,
        "parity": 8,
        "colour_reach": 9,
    }
    assert lower_bound(full5, (0, 0), 3) == 9 == plan_classic(full5, (0, 0), 3).makespan
    # 3 UAVs from a corner of 6x6: 18 cells of each colour. Every UAV lands on the odd colour at
    # odd steps, but at step 1 only 2 of those cells are within reach, so one landing is lost:
    # 3 x 6 - 1 = 17 < 18 new odd cells by step 12, and 13 steps are needed. Counting,
    # reach and parity alone allow 12; the classic planner flies 13.
    full6 = np.ones((6, 6), bool)
    got = lower_bounds(full6, (0, 0), 3)
    assert (got["counting"], got["reach"], got["parity"], got["colour_reach"]) == (12, 12, 12, 13)
    assert lower_bound(full6, (0, 0), 3) == 13 == plan_classic(full6, (0, 0), 3).makespan
    # Only the start is reachable: nothing to do.
    lonely = np.array([[1, 0, 1]], bool)
    assert lower_bound(lonely, (0, 0), 3) == 0


def test_plans_meet_hand_bounds_on_small_cases() -> None:
    plus = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], bool)
    assert plan_classic(plus, (1, 1), 1).makespan == 7
    assert plan_classic(plus, (1, 1), 2).makespan == 3
    assert plan_classic(np.ones((3, 3)), (0, 1), 1).makespan == 9
    assert plan_classic(np.ones((1, 6)), (0, 2), 2).makespan == 3
    lonely = plan_classic(np.array([[1, 0, 1]]), (0, 0), 2)
    assert lonely.makespan == 0 and lonely.gap_percent == 0.0
    assert paths_to_array(lonely).shape == (2, 1, 2)


# ----------------------------------------------------------------------------- path helpers


def test_actions_from_path_codes_and_errors() -> None:
    path = np.array([[1, 1], [1, 0], [0, 0], [0, 1], [1, 1]])
    np.testing.assert_array_equal(actions_from_path(path), [env.LEFT, env.UP, env.RIGHT, env.DOWN])
    assert actions_from_path(np.array([[2, 3]])).shape == (0,)
    for bad in ([[0, 0], [1, 1]], [[0, 0], [0, 0]], [[0, 0], [0, 2]]):
        with pytest.raises(ValueError, match="not a 4-adjacent move"):
            actions_from_path(np.array(bad))


def test_paths_to_array_pads_with_last_cell() -> None:
    mask = np.ones((4, 7), bool)
    plan = plan_classic(mask, (1, 3), 3)
    arr = paths_to_array(plan)
    assert arr.shape == (3, plan.makespan + 1, 2)
    for u, path in enumerate(plan.paths):
        np.testing.assert_array_equal(arr[u, : len(path)], path)
        assert (arr[u, len(path) :] == path[-1]).all()


def test_validate_paths_reports_first_problem() -> None:
    mask = np.ones((2, 3), bool)
    mask[1, 2] = False
    good = [np.array([[0, 0], [0, 1], [0, 2]]), np.array([[0, 0], [1, 0], [1, 1]])]
    validate_paths(mask, (0, 0), good)
    with pytest.raises(ValueError, match="not 4-adjacent"):
        validate_paths(mask, (0, 0), [np.array([[0, 0], [1, 1], [1, 0], [0, 1], [0, 2]])])
    with pytest.raises(ValueError, match=r"\(1, 2\) is not visitable"):
        validate_paths(mask, (0, 0), [np.array([[0, 0], [0, 1], [0, 2], [1, 2]])])
    with pytest.raises(ValueError, match="off the grid"):
        validate_paths(mask, (0, 0), [np.array([[0, 0], [-1, 0]])])
    with pytest.raises(ValueError, match=r"reachable cell \(1, 1\) is not covered"):
        validate_paths(
            mask, (0, 0), [np.array([[0, 0], [0, 1], [0, 2]]), np.array([[0, 0], [1, 0]])]
        )
    with pytest.raises(ValueError, match="not at its start"):
        validate_paths(mask, (0, 0), [np.array([[1, 0], [0, 0]])])


@pytest.mark.parametrize(
    ("visitable", "start", "num_uavs", "match"),
    [
        (np.zeros((0, 4), bool), (0, 0), 1, "non-empty"),
        (np.zeros(5, bool), (0, 0), 1, "non-empty"),
        (np.zeros((3, 3), bool), (0, 0), 1, "no visitable cell"),
        (np.ones((3, 4), bool), (3, 0), 1, "outside the 3x4 grid"),
        (np.ones((3, 4), bool), (0, -1), 1, "outside"),
        (np.eye(3, dtype=bool), (0, 1), 1, "not visitable"),
        (np.ones((3, 3), bool), (0, 0), 0, "num_uavs must be an integer >= 1"),
        (np.ones((3, 3), bool), (0, 0), None, "num_uavs is required"),
        (np.ones((3, 3), bool), [[0, 0], [1, 1]], 3, "2 start cells given for num_uavs=3"),
        (np.ones((3, 3), bool), [[0, 0, 0]], None, "start must be"),
        (np.ones((3, 3), bool), (0.5, 0), 1, "integer"),
    ],
)
def test_bad_input(visitable, start, num_uavs, match: str) -> None:
    for fn in (plan_classic, lower_bounds, lower_bound):
        with pytest.raises(BaselineInputError, match=match) as err:
            fn(visitable, start, num_uavs)
        assert isinstance(err.value, ValueError)
        assert "\n" not in str(err.value)


# ----------------------------------------------------------------------------- env round trip


def replay(mask: np.ndarray, start, num_uavs: int, plan: ClassicPlan) -> tuple[int, bool]:
    """Fly the plan in the real environment; finished UAVs take a valid move onto a visited cell.

    Returns the first step at which ``done`` is True and whether every padding move was onto a
    visited cell (so the planned UAVs alone produced the coverage).
    """
    params = env.make_params(mask, start, num_uavs, max_steps=10 * (plan.makespan + 1))
    step = jax.jit(env.step)
    key = jax.random.key(0)
    _, state = env.reset(key, params)
    actions = [actions_from_path(p) for p in plan.paths]
    rows, cols = mask.shape
    padded_ok = True
    for t in range(plan.makespan):
        positions = np.asarray(state.positions)
        visited = np.asarray(state.visited)
        chosen = []
        for u in range(num_uavs):
            if t < len(actions[u]):
                chosen.append(int(actions[u][t]))
                continue
            valid = []
            for action, (dr, dc) in enumerate(env.MOVES):
                row, col = positions[u] + (dr, dc)
                if 0 <= row < rows and 0 <= col < cols and mask[row, col]:
                    valid.append((not visited[row, col], action))
            ok, action = min(valid)  # prefer a visited target
            padded_ok &= not ok
            chosen.append(action)
        _, state, _, done, info = step(key, state, np.asarray(chosen, np.int32), params)
        for u in range(num_uavs):
            if t < len(actions[u]):
                np.testing.assert_array_equal(np.asarray(state.positions[u]), plan.paths[u][t + 1])
        assert not bool(info["invalid"].any())
        if bool(done):
            return t + 1, padded_ok
    return -1, padded_ok


@pytest.mark.parametrize(
    ("mask_fn", "start", "num_uavs"),
    [
        (lambda: np.ones((5, 5), bool), (0, 0), 2),
        (lambda: np.ones((4, 7), bool), (1, 3), 3),
        (l_shape, (6, 5), 2),
        (u_shape, (0, 0), 1),
    ],
)
def test_actions_replay_in_env(mask_fn, start, num_uavs: int) -> None:
    mask = mask_fn()
    assert (reachable_mask(mask, start) == mask).all()  # the env covers every visitable cell
    plan = plan_classic(mask, start, num_uavs)
    done_at, padded_ok = replay(mask, start, num_uavs, plan)
    assert done_at != -1
    if padded_ok:
        assert done_at == plan.makespan
    else:
        assert done_at <= plan.makespan
