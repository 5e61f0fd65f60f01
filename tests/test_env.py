"""Tests of the coverage environment: hand-built grids, a NumPy reference, jit/vmap properties.

Rewards of hand-built cases are written as arithmetic from the rules, so a reader can check them:
new cell ``358.736076826821 * (1 + max(rows, cols) / U)``, revisit ``-31.1376955791041 - n /
(rows * cols)``, invalid ``-225.171111437135``.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from jaxswarm.env import env
from tests.reference_env import RefEnv

NEW = 358.736076826821
REV = -31.1376955791041
INV = -225.171111437135
L, U, R, D = 0, 1, 2, 3
KEY = jax.random.key(0)

step_jit = jax.jit(env.step)
reset_jit = jax.jit(env.reset)


def own_position_maps(state: env.EnvState, params: env.EnvParams) -> jax.Array:
    """``(num_uavs, rows, cols)`` bool: one-hot map of each UAV's own cell ("which UAV am I")."""
    flat = state.positions[:, 0] * params.cols + state.positions[:, 1]
    one_hot = jax.nn.one_hot(flat, params.rows * params.cols, dtype=jnp.bool_)
    return one_hot.reshape(params.num_uavs, params.rows, params.cols)


class Runner:
    """Drives the jax env through a hand-written action list and records what it returns."""

    def __init__(self, params: env.EnvParams):
        self.params = params
        self.obs, self.state = reset_jit(KEY, params)

    def step(self, *actions: int):
        obs, self.state, rewards, done, info = step_jit(
            KEY, self.state, jnp.asarray(actions, jnp.int32), self.params
        )
        self.obs = obs
        return np.asarray(rewards, np.float64), bool(done), info

    @property
    def positions(self) -> list[tuple[int, int]]:
        return [tuple(int(v) for v in p) for p in np.asarray(self.state.positions)]


def mask_from(rows: list[str]) -> np.ndarray:
    """'.' visitable, '#' not visitable."""
    return np.array([[ch == "." for ch in row] for row in rows], dtype=bool)


# ---------------------------------------------------------------------------------------------
# Hand-built grids with exact expected rewards
# ---------------------------------------------------------------------------------------------


def test_reset_state_and_obs_non_square():
    params = env.make_params(np.ones((2, 5), bool), [(0, 0), (1, 4)], max_steps=10)
    run = Runner(params)
    assert run.obs.shape == (2, 5, 3) and run.obs.dtype == jnp.float32
    expected_visited = np.zeros((2, 5), bool)
    expected_visited[0, 0] = expected_visited[1, 4] = True
    np.testing.assert_array_equal(np.asarray(run.state.visited), expected_visited)
    np.testing.assert_array_equal(run.obs[..., 0], expected_visited.astype(np.float32))
    np.testing.assert_array_equal(run.obs[..., 1], expected_visited.astype(np.float32))
    np.testing.assert_array_equal(run.obs[..., 2], np.ones((2, 5), np.float32))
    assert run.positions == [(0, 0), (1, 4)]
    assert int(run.state.step_count) == 0
    for counter in (run.state.revisits, run.state.valid_actions, run.state.total_actions):
        np.testing.assert_array_equal(np.asarray(counter), [0, 0])


def test_new_cell_reward_square():
    run = Runner(env.square_params(3, 3, 1))
    rewards, done, info = run.step(R)  # (0,0) -> (0,1); 8 cells unvisited before the step
    np.testing.assert_allclose(rewards, [NEW * (1 + 3 / 8)], rtol=1e-6)
    assert run.positions == [(0, 1)] and not done
    assert bool(info["new_cell"][0]) and not bool(info["revisit"][0])
    rewards, _, _ = run.step(D)  # (0,1) -> (1,1); 7 unvisited
    np.testing.assert_allclose(rewards, [NEW * (1 + 3 / 7)], rtol=1e-6)
    assert run.positions == [(1, 1)]


@pytest.mark.parametrize(
    ("rows", "cols", "moves", "cells"),
    [
        # 2x5: max(rows, cols) = 5, 10 cells; start (0, 0) visited.
        (2, 5, [R, R, D, L], [(0, 1), (0, 2), (1, 2), (1, 1)]),
        # 4x3: max(rows, cols) = 4, 12 cells; going down the rows, which are longer than cols.
        (4, 3, [D, D, D, R], [(1, 0), (2, 0), (3, 0), (3, 1)]),
    ],
)
def test_new_cell_reward_non_square(rows, cols, moves, cells):
    run = Runner(env.square_params(rows, cols, 1))
    for i, (move, cell) in enumerate(zip(moves, cells, strict=True)):
        unvisited = rows * cols - 1 - i
        rewards, done, _ = run.step(move)
        np.testing.assert_allclose(rewards, [NEW * (1 + max(rows, cols) / unvisited)], rtol=1e-6)
        assert run.positions == [cell] and not done
    # The cells went where (row, col) says: row 0 is the top, action 3 moves down a row.
    expected = np.zeros((rows, cols), bool)
    for cell in [(0, 0), *cells]:
        expected[cell] = True
    np.testing.assert_array_equal(np.asarray(run.state.visited), expected)


def test_new_cell_reward_explicit_values():
    # The bonus grows as the field fills: U = 10 - 1 = 9, then 8, on 2x5 (max(rows, cols) = 5).
    run = Runner(env.square_params(2, 5, 1))
    np.testing.assert_allclose(run.step(R)[0], [358.736076826821 * (1 + 5 / 9)], rtol=1e-6)
    np.testing.assert_allclose(run.step(R)[0], [358.736076826821 * (1 + 5 / 8)], rtol=1e-6)
    # 4x3, two UAVs from (0, 0): U = 12 - 1 = 11.
    run = Runner(env.square_params(4, 3, 2))
    np.testing.assert_allclose(run.step(D, R)[0], [358.736076826821 * (1 + 4 / 11)] * 2, rtol=1e-6)


def test_revisit_penalty_grows_with_each_revisit():
    run = Runner(env.square_params(2, 5, 1))
    run.step(R)  # new cell (0, 1)
    expected_counts = [1, 2, 3, 4]
    for n, move in zip(expected_counts, [L, R, L, R], strict=True):
        rewards, done, info = run.step(move)
        # 2x5 has rows * cols = 10 cells; the counter is taken after the increment.
        np.testing.assert_allclose(rewards, [-31.1376955791041 - n / (2 * 5)], rtol=1e-6)
        assert int(run.state.revisits[0]) == n
        assert bool(info["revisit"][0]) and not bool(info["new_cell"][0]) and not done
    assert run.positions == [(0, 1)]
    # A new cell after revisits still pays the full new-cell reward; the counter stays.
    rewards, _, _ = run.step(D)  # (0, 1) -> (1, 1); visited: (0, 0), (0, 1) -> 8 unvisited
    np.testing.assert_allclose(rewards, [NEW * (1 + 5 / 8)], rtol=1e-6)
    assert int(run.state.revisits[0]) == 4


def test_revisit_counters_are_per_uav_on_4x3():
    run = Runner(env.square_params(4, 3, 2))
    run.step(D, R)  # UAV0 -> (1, 0), UAV1 -> (0, 1): both new
    rewards, _, _ = run.step(U, L)  # both back to (0, 0): revisit, counter 1 each
    np.testing.assert_allclose(rewards, [REV - 1 / 12, REV - 1 / 12], rtol=1e-6)
    rewards, _, _ = run.step(D, L)  # UAV0 revisits (1, 0) (count 2), UAV1 off-grid (count stays 1)
    np.testing.assert_allclose(rewards, [REV - 2 / 12, INV], rtol=1e-6)
    np.testing.assert_array_equal(np.asarray(run.state.revisits), [2, 1])


@pytest.mark.parametrize(
    ("start", "move"),
    [
        ((0, 2), U),  # top edge, row -1
        ((1, 2), D),  # bottom edge of 2x5, row 2
        ((1, 0), L),  # left edge, col -1
        ((0, 4), R),  # right edge of 2x5, col 5 (would still be a valid row index)
    ],
)
def test_invalid_off_grid_each_direction_non_square(start, move):
    params = env.make_params(np.ones((2, 5), bool), start, num_uavs=1, max_steps=10)
    run = Runner(params)
    visited_before = np.asarray(run.state.visited)
    rewards, done, info = run.step(move)
    np.testing.assert_allclose(rewards, [-225.171111437135], rtol=1e-6)
    assert run.positions == [start] and not done
    assert bool(info["invalid"][0]) and not bool(info["new_cell"][0])
    np.testing.assert_array_equal(np.asarray(run.state.visited), visited_before)
    assert int(run.state.revisits[0]) == 0
    assert int(run.state.valid_actions[0]) == 0 and int(run.state.total_actions[0]) == 1


def test_invalid_off_grid_on_4x3_corner():
    params = env.make_params(np.ones((4, 3), bool), (3, 2), num_uavs=2, max_steps=10)
    run = Runner(params)
    rewards, _, _ = run.step(D, R)  # (3, 2) is the bottom-right corner of 4x3
    np.testing.assert_allclose(rewards, [INV, INV], rtol=1e-6)
    assert run.positions == [(3, 2), (3, 2)]


def test_invalid_onto_non_visitable_cell():
    mask = mask_from(
        [
            ".#...",
            "..#..",
        ]
    )
    params = env.make_params(mask, [(0, 0), (1, 1)], max_steps=10)
    run = Runner(params)
    rewards, done, info = run.step(R, R)  # both targets are holes: (0, 1) and (1, 2)
    np.testing.assert_allclose(rewards, [INV, INV], rtol=1e-6)
    assert run.positions == [(0, 0), (1, 1)] and not done
    assert not bool(np.asarray(run.state.visited)[0, 1])
    assert not bool(np.asarray(run.state.visited)[1, 2])
    np.testing.assert_array_equal(np.asarray(info["invalid"]), [True, True])
    # A legal move next to a hole works; U counts visitable cells only: 8 visitable, 2 visited.
    rewards, _, _ = run.step(D, L)  # both into (1, 0)
    np.testing.assert_allclose(rewards, [NEW * (1 + 5 / 6)] * 2, rtol=1e-6)
    rewards, _, _ = run.step(U, R)  # back to (0, 0) and (1, 1): revisits on 2x5 (10 cells)
    np.testing.assert_allclose(rewards, [REV - 1 / 10] * 2, rtol=1e-6)
    assert run.positions == [(0, 0), (1, 1)]


def test_invalid_onto_hole_counts_as_stay_on_4x3():
    mask = mask_from(
        [
            "...",
            "#..",
            "...",
            "...",
        ]
    )
    run = Runner(env.make_params(mask, (0, 0), num_uavs=1, max_steps=10))
    rewards, _, _ = run.step(D)  # (1, 0) is a hole
    np.testing.assert_allclose(rewards, [INV], rtol=1e-6)
    assert run.positions == [(0, 0)]
    rewards, _, _ = run.step(R)  # 11 visitable, 1 visited -> U = 10, max(rows, cols) = 4
    np.testing.assert_allclose(rewards, [358.736076826821 * (1 + 4 / 10)], rtol=1e-6)


def test_two_uavs_entering_same_new_cell_both_rewarded():
    params = env.make_params(np.ones((4, 3), bool), [(0, 0), (0, 2)], max_steps=10)
    run = Runner(params)
    rewards, _, info = run.step(R, L)  # both into (0, 1); 12 - 2 = 10 unvisited
    np.testing.assert_allclose(rewards, [NEW * (1 + 4 / 10)] * 2, rtol=1e-6)
    assert run.positions == [(0, 1), (0, 1)]
    np.testing.assert_array_equal(np.asarray(info["new_cell"]), [True, True])
    np.testing.assert_array_equal(np.asarray(run.state.valid_actions), [1, 1])
    # Two UAVs share a cell: the positions channel marks it once, nothing else.
    expected_pos = np.zeros((4, 3), np.float32)
    expected_pos[0, 1] = 1.0
    np.testing.assert_array_equal(np.asarray(run.obs[..., 1]), expected_pos)
    # Only one cell was added, so the next step sees 9 unvisited.
    rewards, _, _ = run.step(D, D)  # both into (1, 1)
    np.testing.assert_allclose(rewards, [NEW * (1 + 4 / 9)] * 2, rtol=1e-6)


def test_uav_entering_cell_another_just_left_is_a_revisit():
    params = env.make_params(np.ones((4, 3), bool), [(0, 0), (0, 1)], max_steps=10)
    run = Runner(params)
    # UAV0 moves into (0, 1) while UAV1 leaves it for (1, 1): judged on the start-of-step state,
    # (0, 1) is already visited, so UAV0 revisits; UAV1 finds a new cell (U = 12 - 2 = 10).
    rewards, _, info = run.step(R, D)
    np.testing.assert_allclose(rewards, [REV - 1 / 12, NEW * (1 + 4 / 10)], rtol=1e-6)
    assert run.positions == [(0, 1), (1, 1)]
    np.testing.assert_array_equal(np.asarray(info["revisit"]), [True, False])
    np.testing.assert_array_equal(np.asarray(run.state.revisits), [1, 0])


def test_uav_cannot_see_cell_another_enters_same_step():
    # UAV0 enters (0, 1) (new); UAV1 stays blocked. Then check that the frozen state is used:
    # UAV0 and UAV1 both move into cells that only the other one entered this step.
    params = env.make_params(np.ones((2, 5), bool), [(0, 0), (0, 2)], max_steps=10)
    run = Runner(params)
    rewards, _, _ = run.step(R, D)  # UAV0 -> (0, 1), UAV1 -> (1, 2); U = 8
    np.testing.assert_allclose(rewards, [NEW * (1 + 5 / 8)] * 2, rtol=1e-6)
    rewards, _, _ = run.step(D, L)  # UAV0 -> (1, 1) new, UAV1 -> (1, 1) new: U = 6
    np.testing.assert_allclose(rewards, [NEW * (1 + 5 / 6)] * 2, rtol=1e-6)


def test_last_cell_ends_episode_1x3():
    run = Runner(env.square_params(1, 3, 1, max_steps=100))
    rewards, done, info = run.step(R)
    np.testing.assert_allclose(rewards, [NEW * (1 + 3 / 2)], rtol=1e-6)
    assert not done and not bool(info["covered"])
    rewards, done, info = run.step(R)  # the last cell: U = 1
    np.testing.assert_allclose(rewards, [NEW * (1 + 3 / 1)], rtol=1e-6)
    assert done and bool(info["covered"])
    assert float(info["coverage"]) == pytest.approx(1.0)
    assert int(run.state.step_count) == 2


def test_last_cell_ends_episode_with_holes_and_two_uavs():
    mask = mask_from(
        [
            "..#",
            "###",
            "#..",
            "##.",
        ]
    )  # 4x3 with 5 visitable cells
    params = env.make_params(mask, [(0, 0), (2, 1)], max_steps=100)
    run = Runner(params)
    rewards, done, info = run.step(R, R)  # -> (0, 1), (2, 2); U = 3
    np.testing.assert_allclose(rewards, [NEW * (1 + 4 / 3)] * 2, rtol=1e-6)
    assert not done and float(info["coverage"]) == pytest.approx(4 / 5)
    rewards, done, info = run.step(R, D)  # UAV0 into a hole, UAV1 -> (3, 2) the last cell; U = 1
    np.testing.assert_allclose(rewards, [INV, NEW * (1 + 4 / 1)], rtol=1e-6)
    assert done and bool(info["covered"])
    assert float(info["coverage"]) == pytest.approx(1.0)


@pytest.mark.parametrize("jit", [True, False])
def test_inactive_uavs_sit_the_step_out(jit):
    """``active``: a UAV that does not act stays, earns 0, counts no action and no revisit."""
    params = env.make_params(np.ones((2, 3), bool), [(0, 0), (0, 1), (1, 1)], max_steps=10)
    _, state = env.reset(KEY, params)
    step = step_jit if jit else env.step
    actions = jnp.asarray([R, L, U], jnp.int32)  # UAV1 would revisit (0, 0), UAV2 revisit (0, 1)
    active = jnp.asarray([True, False, True])
    _, moved, rewards, done, info = step(KEY, state, actions, params, active)
    np.testing.assert_allclose(rewards, [REV - 1 / 6, 0.0, REV - 1 / 6], rtol=1e-6)
    assert [tuple(map(int, p)) for p in moved.positions] == [(0, 1), (0, 1), (0, 1)]
    np.testing.assert_array_equal(moved.total_actions, [1, 0, 1])
    np.testing.assert_array_equal(moved.revisits, [1, 0, 1])
    np.testing.assert_array_equal(info["invalid"], [False, False, False])
    assert not bool(done)
    # all active: the same as no mask
    everyone = step(KEY, state, actions, params, jnp.ones(3, bool))
    plain = step(KEY, state, actions, params)
    chex.assert_trees_all_equal(everyone, plain)


def test_done_when_start_cells_cover_everything():
    # A 1x2 map whose two cells hold the two start cells: every step is done (covered).
    params = env.make_params(np.ones((1, 2), bool), [(0, 0), (0, 1)], max_steps=100)
    run = Runner(params)
    rewards, done, info = run.step(R, L)  # they swap: both revisits
    np.testing.assert_allclose(rewards, [REV - 1 / 2, REV - 1 / 2], rtol=1e-6)
    assert done and bool(info["covered"])


def test_budget_ends_episode_at_exactly_max_steps():
    run = Runner(env.square_params(2, 5, 2, max_steps=3))
    for expected_done in (False, False, True):
        _, done, info = run.step(L, U)  # both invalid: nothing is covered
        assert done is expected_done
        assert not bool(info["covered"])
    assert int(run.state.step_count) == 3


def test_budget_of_one_step_on_4x3():
    run = Runner(env.square_params(4, 3, 1, max_steps=1))
    rewards, done, info = run.step(D)
    np.testing.assert_allclose(rewards, [NEW * (1 + 4 / 11)], rtol=1e-6)
    assert done and not bool(info["covered"])


def test_valid_and_total_action_counters():
    params = env.make_params(np.ones((2, 5), bool), [(0, 0), (1, 4)], max_steps=100)
    run = Runner(params)
    moves = [
        (R, L),  # UAV0 new (0, 1), UAV1 new (1, 3)
        (L, D),  # UAV0 revisit (0, 0), UAV1 invalid (row 2 is off the 2x5 grid)
        (U, U),  # UAV0 invalid (row -1), UAV1 new (0, 3)
        (D, L),  # UAV0 new (1, 0), UAV1 new (0, 2)
        (R, D),  # UAV0 new (1, 1), UAV1 new (1, 2)
    ]
    for move in moves:
        run.step(*move)
    np.testing.assert_array_equal(np.asarray(run.state.valid_actions), [3, 4])
    np.testing.assert_array_equal(np.asarray(run.state.total_actions), [5, 5])
    np.testing.assert_array_equal(np.asarray(run.state.revisits), [1, 0])
    assert int(run.state.step_count) == 5


def test_observation_channels_after_steps_4x3():
    mask = mask_from(
        [
            "...",
            ".#.",
            "...",
            "..#",
        ]
    )
    run = Runner(env.make_params(mask, [(0, 0), (3, 0)], max_steps=10))
    run.step(R, R)  # -> (0, 1), (3, 1)
    obs = np.asarray(run.obs)
    visited = np.zeros((4, 3), np.float32)
    for cell in [(0, 0), (0, 1), (3, 0), (3, 1)]:
        visited[cell] = 1.0
    positions = np.zeros((4, 3), np.float32)
    positions[0, 1] = positions[3, 1] = 1.0
    np.testing.assert_array_equal(obs[..., 0], visited)
    np.testing.assert_array_equal(obs[..., 1], positions)
    np.testing.assert_array_equal(obs[..., 2], mask.astype(np.float32))
    own = np.asarray(own_position_maps(run.state, run.params))
    assert own.shape == (2, 4, 3)
    assert own[0, 0, 1] and own[1, 3, 1] and own.sum() == 2
    assert float(env.coverage(run.state, run.params)) == pytest.approx(4 / 10)
    assert int(env.num_visitable(run.params)) == 10


def test_judge_move_one_uav_each_action_on_4x3():
    # The learner judges a single UAV with env.judge_move; it must follow the same rules.
    params = env.make_params(mask_from(["...", "...", "...", "..#"]), (3, 1), 1, max_steps=10)
    visited = np.zeros((4, 3), bool)
    visited[3, 0] = visited[3, 1] = True
    judge = jax.jit(env.judge_move)
    position, revisits, unvisited = jnp.asarray([3, 1], jnp.int32), jnp.int32(2), jnp.int32(5)
    cases = {
        L: ((3, 0), True, False, REV - 3 / 12, 3),  # visited: counter 2 -> 3, 4x3 has 12 cells
        U: ((2, 1), True, True, NEW * (1 + 4 / 5), 2),  # new, with the given U = 5
        R: ((3, 1), False, False, INV, 2),  # (3, 2) is a hole
        D: ((3, 1), False, False, INV, 2),  # row 4 is off the grid
    }
    for action, (cell, allowed, new_cell, reward, count) in cases.items():
        move = judge(jnp.asarray(visited), position, jnp.int32(action), revisits, unvisited, params)
        assert tuple(np.asarray(move.position).tolist()) == cell, action
        assert bool(move.allowed) is allowed and bool(move.new_cell) is new_cell, action
        np.testing.assert_allclose(float(move.reward), reward, rtol=1e-6)
        assert int(move.revisits) == count, action


def test_custom_rewards_are_used():
    params = env.make_params(
        np.ones((2, 5), bool),
        (0, 0),
        num_uavs=1,
        max_steps=10,
        new_cell_reward=2.0,
        revisit_reward=-1.0,
        invalid_reward=-3.0,
    )
    run = Runner(params)
    np.testing.assert_allclose(run.step(R)[0], [2.0 * (1 + 5 / 9)], rtol=1e-6)
    np.testing.assert_allclose(run.step(L)[0], [-1.0 - 1 / 10], rtol=1e-6)
    np.testing.assert_allclose(run.step(U)[0], [-3.0], rtol=1e-6)


# ---------------------------------------------------------------------------------------------
# Step-by-step comparison with the NumPy reference
# ---------------------------------------------------------------------------------------------

HORIZON = 24


@jax.jit
def rollout(params: env.EnvParams, actions: jax.Array):
    """Scan ``actions`` (T, num_uavs); returns the reset (obs, state) and per-step outputs."""
    obs0, state0 = env.reset(KEY, params)

    def body(state, action):
        obs, state, rewards, done, info = env.step(KEY, state, action, params)
        return state, (obs, state, rewards, done, info["covered"])

    _, traj = jax.lax.scan(body, state0, actions)
    return obs0, state0, traj


@st.composite
def scenarios(draw, rows: int, cols: int, num_uavs: int):
    """A mask with holes (starts forced visitable), shared or distinct starts, random actions."""
    flat = draw(st.lists(st.booleans(), min_size=rows * cols, max_size=rows * cols))
    mask = np.array(flat, dtype=bool).reshape(rows, cols)
    cell = st.tuples(st.integers(0, rows - 1), st.integers(0, cols - 1))
    if draw(st.booleans()):
        starts = [draw(cell)] * num_uavs
    else:
        starts = [draw(cell) for _ in range(num_uavs)]
    for row, col in starts:
        mask[row, col] = True
    max_steps = draw(st.integers(1, HORIZON + 4))
    actions = draw(
        st.lists(
            st.lists(st.integers(0, 3), min_size=num_uavs, max_size=num_uavs),
            min_size=HORIZON,
            max_size=HORIZON,
        )
    )
    return mask, starts, max_steps, np.array(actions, dtype=np.int32)


def compare_with_reference(mask, starts, max_steps, actions) -> int:
    """Run both envs on ``actions`` up to the first done; returns the number of steps compared."""
    params = env.make_params(mask, np.array(starts), max_steps=max_steps)
    ref = RefEnv(mask, starts, max_steps)
    obs0, state0, (obs, states, rewards, dones, covered) = rollout(params, jnp.asarray(actions))
    np.testing.assert_array_equal(np.asarray(obs0), ref.obs())
    np.testing.assert_array_equal(np.asarray(state0.visited), ref.visited)
    np.testing.assert_array_equal(np.asarray(state0.positions), np.array(ref.positions))
    obs, rewards, dones, covered = map(np.asarray, (obs, rewards, dones, covered))
    states = jax.tree.map(np.asarray, states)
    for t, action in enumerate(actions):
        ref_obs, ref_rewards, ref_done = ref.step(list(action))
        msg = f"step {t}, actions {action.tolist()}"
        np.testing.assert_array_equal(states.positions[t], np.array(ref.positions), err_msg=msg)
        np.testing.assert_array_equal(states.visited[t], ref.visited, err_msg=msg)
        np.testing.assert_allclose(rewards[t], ref_rewards, rtol=1e-6, err_msg=msg)
        assert bool(dones[t]) == ref_done, msg
        assert bool(covered[t]) == ref.covered(), msg
        np.testing.assert_array_equal(states.revisits[t], ref.revisits, err_msg=msg)
        np.testing.assert_array_equal(states.valid_actions[t], ref.valid_actions, err_msg=msg)
        np.testing.assert_array_equal(states.total_actions[t], ref.total_actions, err_msg=msg)
        assert int(states.step_count[t]) == ref.step_count, msg
        np.testing.assert_array_equal(obs[t], ref_obs, err_msg=msg)
        if ref_done:
            return t + 1
    return len(actions)


# Each (shape, UAV count) compiles the rollout once (~1 s on CI): a few chosen combinations
# cover square and non-square maps, a single row, and 1 to 4 UAVs (two in the quick loop).
SLOW = pytest.mark.slow


@pytest.mark.parametrize(
    ("rows", "cols", "num_uavs"),
    [
        pytest.param(5, 5, 1, marks=SLOW),
        (5, 5, 3),
        (2, 5, 2),
        pytest.param(4, 3, 4, marks=SLOW),
        pytest.param(1, 6, 2, marks=SLOW),
    ],
)
@given(data=st.data())
def test_matches_numpy_reference(rows, cols, num_uavs, data):
    mask, starts, max_steps, actions = data.draw(scenarios(rows, cols, num_uavs))
    steps = compare_with_reference(mask, starts, max_steps, actions)
    assert 1 <= steps <= min(max_steps, HORIZON)


@pytest.mark.slow
def test_matches_numpy_reference_long_random_episodes():
    # Long seeded rollouts on bigger maps reach full coverage and the budget, which short
    # hypothesis examples rarely do.
    rng = np.random.default_rng(7)
    outcomes = set()
    for rows, cols, num_uavs in [(6, 4, 3), (3, 7, 1)]:
        for _ in range(4):
            mask = rng.random((rows, cols)) < 0.8
            starts = [(int(rng.integers(rows)), int(rng.integers(cols))) for _ in range(num_uavs)]
            for row, col in starts:
                mask[row, col] = True
            max_steps = int(rng.integers(40, 120))
            actions = rng.integers(0, 4, size=(128, num_uavs)).astype(np.int32)
            steps = compare_with_reference(mask, starts, max_steps, actions)
            outcomes.add("budget" if steps == max_steps else "covered")
    assert outcomes == {"budget", "covered"}


# ---------------------------------------------------------------------------------------------
# Compilation, jit/no-jit variants, vmap, finiteness, determinism
# ---------------------------------------------------------------------------------------------


def test_step_compiles_once_across_many_calls():
    params = env.make_params(mask_from(["....#", ".#...", "....."]), [(0, 0), (2, 4)], max_steps=50)

    @jax.jit
    @chex.assert_max_traces(n=1)
    def traced_step(state, actions, params):
        return env.step(KEY, state, actions, params)

    _, state = env.reset(KEY, params)
    rng = np.random.default_rng(0)
    seen_positions = set()
    for _ in range(30):
        actions = jnp.asarray(rng.integers(0, 4, size=2), jnp.int32)
        _, state, rewards, _, _ = traced_step(state, actions, params)
        seen_positions.add(tuple(np.asarray(state.positions).ravel().tolist()))
    # A fresh reset state and another task of the same shapes reuse the same compilation.
    other = env.make_params(np.ones((3, 5), bool), [(1, 1), (1, 2)], max_steps=10)
    _, fresh = env.reset(KEY, other)
    traced_step(fresh, jnp.asarray([0, 1], jnp.int32), other)
    assert len(seen_positions) > 1  # the states really differed
    assert int(state.step_count) == 30


def test_different_shapes_trigger_a_new_trace():
    # Guard that assert_max_traces really counts: a second shape must exceed n=1.
    @jax.jit
    @chex.assert_max_traces(n=1)
    def traced_reset(params):
        return env.reset(KEY, params)

    traced_reset(env.square_params(2, 5, 1))
    with pytest.raises(AssertionError):
        traced_reset(env.square_params(4, 3, 1))


class VariantTest(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_reset_and_step_agree_with_reference(self):
        mask = mask_from(["..#..", ".....", "#...."])  # 3x5
        starts = [(0, 0), (2, 4), (0, 0)]
        params = env.make_params(mask, np.array(starts), max_steps=12)
        ref = RefEnv(mask, starts, 12)
        reset = self.variant(env.reset)
        step = self.variant(env.step)
        obs, state = reset(KEY, params)
        np.testing.assert_array_equal(np.asarray(obs), ref.obs())
        rng = np.random.default_rng(3)
        for _ in range(8):
            actions = rng.integers(0, 4, size=3).astype(np.int32)
            obs, state, rewards, done, _ = step(KEY, state, jnp.asarray(actions), params)
            ref_obs, ref_rewards, ref_done = ref.step(list(actions))
            np.testing.assert_array_equal(np.asarray(obs), ref_obs)
            np.testing.assert_array_equal(np.asarray(state.positions), np.array(ref.positions))
            np.testing.assert_allclose(np.asarray(rewards), ref_rewards, rtol=1e-6)
            self.assertEqual(bool(done), ref_done)
            if ref_done:
                break

    @chex.variants(with_jit=True, without_jit=True)
    def test_helpers_agree(self):
        params = env.make_params(np.ones((4, 3), bool), [(3, 2), (0, 1)], max_steps=5)
        _, state = env.reset(KEY, params)
        pos = self.variant(env.positions_map)(state, params)
        expected = np.zeros((4, 3), bool)
        expected[3, 2] = expected[0, 1] = True
        np.testing.assert_array_equal(np.asarray(pos), expected)
        cov = self.variant(env.coverage)(state, params)
        self.assertAlmostEqual(float(cov), 2 / 12, places=6)


def random_rollout(key: jax.Array, params: env.EnvParams, num_steps: int = 24):
    """Random actions for ``num_steps`` steps (no reset); returns final state, actions, rewards."""
    _, state = env.reset(key, params)

    def body(state, step_key):
        # Top 2 bits of a uint32: uniform over the 4 actions, one threefry call (cheap to compile).
        bits = jax.random.bits(step_key, (params.num_uavs,), jnp.uint32)
        actions = (bits >> 30).astype(jnp.int32)
        obs, state, rewards, done, info = env.step(step_key, state, actions, params)
        return state, (actions, obs, rewards, done, info["coverage"])

    return jax.lax.scan(body, state, jax.random.split(key, num_steps))


def batched_params(batch: int, rows: int, cols: int, num_uavs: int, seed: int) -> env.EnvParams:
    """``batch`` tasks of one shape with random holes and random distinct starts, stacked."""
    rng = np.random.default_rng(seed)
    mask = rng.random((batch, rows, cols)) < 0.85
    starts = np.stack(
        [rng.integers(0, rows, (batch, num_uavs)), rng.integers(0, cols, (batch, num_uavs))], -1
    )
    for b in range(batch):
        mask[b, starts[b, :, 0], starts[b, :, 1]] = True
    return env.EnvParams(
        visitable=jnp.asarray(mask),
        start=jnp.asarray(starts, jnp.int32),
        max_steps=jnp.full((batch,), 16, jnp.int32),
        new_cell_reward=jnp.full((batch,), env.NEW_CELL_REWARD, jnp.float32),
        revisit_reward=jnp.full((batch,), env.REVISIT_REWARD, jnp.float32),
        invalid_reward=jnp.full((batch,), env.INVALID_REWARD, jnp.float32),
    )


@pytest.mark.slow
def test_vmap_over_1024_states_matches_unbatched():
    # 5x5 with 3 UAVs and HORIZON steps: the unbatched rollout reuses the reference test's
    # compilation. Every task has its own holes and starts, every episode its own actions.
    batch, rows, cols, num_uavs = 1024, 5, 5, 3
    params = batched_params(batch, rows, cols, num_uavs, seed=1)
    rng = np.random.default_rng(42)
    actions = rng.integers(0, env.NUM_ACTIONS, (batch, HORIZON, num_uavs)).astype(np.int32)
    obs0, state0, traj = jax.jit(jax.vmap(rollout))(params, jnp.asarray(actions))
    obs, states, rewards, dones, covered = traj
    assert rewards.shape == (batch, HORIZON, num_uavs)
    assert obs.shape == (batch, HORIZON, rows, cols, 3)
    for b in [0, 1, 17, 511, 1023]:
        one = jax.tree.map(lambda x, b=b: x[b], params)
        single = rollout(one, jnp.asarray(actions[b]))
        batched = jax.tree.map(lambda x, b=b: x[b], (obs0, state0, traj))
        for leaf_b, leaf_1 in zip(jax.tree.leaves(batched), jax.tree.leaves(single), strict=True):
            np.testing.assert_allclose(np.asarray(leaf_b), np.asarray(leaf_1), rtol=1e-6)
        # ... and the unbatched run matches the NumPy reference.
        starts = np.asarray(one.start).tolist()
        compare_with_reference(np.asarray(one.visitable), starts, 16, actions[b])
    # The batch really holds different episodes, and budgets of 16 < HORIZON all ran out.
    finals = np.asarray(states.positions[:, -1]).reshape(batch, -1)
    assert len({tuple(p) for p in finals}) > 10
    assert bool(np.all(np.asarray(dones)[:, 15]))


def test_smoke_rollout_is_finite():
    params = env.square_params(9, 9, 3, max_steps=200)
    final, (_, obs, rewards, dones, coverage) = jax.jit(random_rollout, static_argnums=2)(
        jax.random.key(5), params, 200
    )
    chex.assert_tree_all_finite((obs, rewards, coverage, final))
    chex.assert_shape(rewards, (200, 3))
    assert float(coverage[-1]) > float(coverage[0]) > 0.0
    assert bool(dones[-1])  # the budget of 200 steps is spent at the last step


def test_same_actions_give_identical_states():
    # 2x5 with two UAVs and HORIZON steps reuses a compilation of the reference test.
    params = env.make_params(mask_from(["...#.", "#...."]), [(0, 0), (1, 4)], max_steps=60)
    actions = jnp.asarray(np.random.default_rng(11).integers(0, 4, (HORIZON, 2)), jnp.int32)
    _, _, first = rollout(params, actions)
    _, _, second = rollout(params, actions)
    for a, b in zip(jax.tree.leaves(first), jax.tree.leaves(second), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # The key is documented as unused: another key gives the same transitions.
    _, state_a = env.reset(jax.random.key(1), params)
    _, state_b = env.reset(jax.random.key(2), params)
    out_a = step_jit(jax.random.key(3), state_a, actions[0], params)
    out_b = step_jit(jax.random.key(4), state_b, actions[0], params)
    for a, b in zip(jax.tree.leaves(out_a), jax.tree.leaves(out_b), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


# ---------------------------------------------------------------------------------------------
# Bad input
# ---------------------------------------------------------------------------------------------


def one_line_error(fn, match: str) -> str:
    with pytest.raises(ValueError, match=match) as info:
        fn()
    message = str(info.value)
    assert "\n" not in message
    return message


def test_zero_uavs_rejected():
    one_line_error(lambda: env.square_params(3, 3, 0), r"(?i)UAV")
    one_line_error(lambda: env.make_params(np.ones((3, 3)), np.zeros((0, 2), int)), r"(?i)UAV")


def test_start_off_grid_rejected():
    msg = one_line_error(lambda: env.make_params(np.ones((2, 5)), (2, 0), 1), r"outside")
    assert "(2, 0)" in msg and "2x5" in msg
    msg = one_line_error(lambda: env.make_params(np.ones((4, 3)), [(0, 0), (0, 3)]), r"outside")
    assert "(0, 3)" in msg and "4x3" in msg
    one_line_error(lambda: env.make_params(np.ones((4, 3)), (-1, 0), 1), r"outside")


def test_start_on_non_visitable_cell_rejected():
    mask = mask_from(["..#", "...", "...", "..."])
    msg = one_line_error(lambda: env.make_params(mask, [(0, 0), (0, 2)]), r"not visitable")
    assert "(0, 2)" in msg


def test_zero_step_budget_rejected():
    one_line_error(lambda: env.square_params(3, 3, 1, max_steps=0), r"max_steps")
    one_line_error(lambda: env.make_params(np.ones((2, 5)), (0, 0), 1, max_steps=-4), r"max_steps")


def test_empty_map_rejected():
    msg = one_line_error(lambda: env.square_params(0, 5, 1), r"0x5")
    assert "map" in msg
    one_line_error(lambda: env.make_params(np.ones((0, 5), bool), (0, 0), 1), r"\(0, 5\)")


def test_other_bad_start_shapes_rejected():
    one_line_error(lambda: env.make_params(np.ones((3, 3)), (0, 0)), r"num_uavs")
    one_line_error(lambda: env.make_params(np.ones((3, 3)), [(0, 0)], num_uavs=2), r"UAVs")
    one_line_error(lambda: env.make_params(np.ones((3, 3)), [[0, 0, 0]]), r"start")
    one_line_error(lambda: env.make_params(np.ones(3), (0, 0), 1), r"2-D")


# ---------------------------------------------------------------------------------------------
# Known defects of env.py (reported to its owner). strict=True: once env.py is fixed these
# XPASS and fail, so the marker must then be removed.
# ---------------------------------------------------------------------------------------------


def test_default_and_explicit_rewards_share_one_compilation():
    @jax.jit
    @chex.assert_max_traces(n=1)
    def traced_reset(params):
        return env.reset(KEY, params)

    traced_reset(env.square_params(2, 5, 1))
    explicit = env.make_params(
        np.ones((2, 5), bool), (0, 0), 1, max_steps=1000, new_cell_reward=env.NEW_CELL_REWARD
    )
    traced_reset(explicit)  # same shapes, same kind of task: must not retrace


def test_fractional_start_rejected():
    one_line_error(lambda: env.make_params(np.ones((2, 5)), (0.5, 1), 1), r"start")


def test_negative_uav_count_message_names_uavs():
    one_line_error(lambda: env.square_params(2, 5, -1), r"(?i)UAV")


# ---------------------------------------------------------------------------------------------
# The throughput bench (jaxswarm/bench_env.py): tiny sizes, no timing assertions.
# ---------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_bench_rollout_auto_resets_and_reports():
    from jaxswarm.bench import env as bench_env

    # 4x3 with 3 UAVs and a budget of 3 steps: at most 1 + 3 * 3 = 10 of 12 cells can be covered,
    # so every episode ends on the budget. 13 steps hold exactly 4 episodes only if the bench
    # resets finished ones (without a reset, done would hold from step 3 on: 11).
    row = bench_env.env_throughput(4, 3, 3, batch=4, num_steps=13, repeats=1, max_steps=3)
    assert row["episodes_per_env"] == 4.0
    assert row["case"] == "env" and row["map"] == "4x3" and row["uavs"] == 3
    assert row["batch"] == 4 and row["compile_s"] > 0 and row["run_s"] > 0
    assert row["env_steps_per_s"] == pytest.approx(4 * 13 / row["run_s"])
    assert row["agent_steps_per_s"] == pytest.approx(3 * row["env_steps_per_s"])
    with pytest.raises(ValueError, match="batch"):
        bench_env.env_throughput(2, 3, 2, batch=0)


def test_unknown_action_codes_are_invalid_moves():
    params = env.square_params(3, 3, 2, 10)
    _, state = env.reset(jax.random.key(0), params)
    _, state, rewards, _, info = env.step(jax.random.key(0), state, jnp.array([7, -1]), params)
    np.testing.assert_array_equal(np.asarray(info["invalid"]), [True, True])
    np.testing.assert_allclose(np.asarray(rewards), [env.INVALID_REWARD] * 2, rtol=1e-6)
    np.testing.assert_array_equal(np.asarray(state.positions), [[0, 0], [0, 0]])
