"""The random-walk chance baseline against hand-computed laws, and its invariants."""

from __future__ import annotations

import math

import jax
import numpy as np
import pytest

from jaxswarm.agents.rollout import make_random_walk
from jaxswarm.classic.bounds import makespan_lower_bound
from jaxswarm.env import env


@pytest.mark.parametrize("num_uavs", [1, 2])
def test_two_cell_map_is_solved_with_the_geometric_law(num_uavs):
    # 1x2 map from (0, 0): only "right" reaches the other cell, so each step ends the episode
    # with probability q = 1 - (3/4)^k, and P(steps = s | solved within b) follows from q.
    budget, episodes = 3, 20_000
    params = env.make_params(np.ones((1, 2), bool), (0, 0), num_uavs, max_steps=budget)
    m = jax.jit(make_random_walk(params, episodes))(jax.random.key(0))
    solved, steps = np.asarray(m.solved), np.asarray(m.steps)
    q = 1 - 0.75**num_uavs
    p_solved = 1 - (1 - q) ** budget
    assert abs(solved.mean() - p_solved) < 5 * math.sqrt(p_solved * (1 - p_solved) / episodes)
    for s in range(1, budget + 1):
        p = (1 - q) ** (s - 1) * q
        share = np.mean(solved & (steps == s))
        assert abs(share - p) < 5 * math.sqrt(p * (1 - p) / episodes)
    assert np.all(steps[~solved] == budget)
    assert np.all(np.asarray(m.visited) == np.where(solved, 2, 1))


@pytest.mark.slow
def test_non_square_map_with_a_hole_keeps_the_invariants():
    mask = np.ones((2, 3), bool)
    mask[1, 1] = False  # 5 visitable cells
    for k in (1, 3):
        budget = 40
        params = env.make_params(mask, (0, 0), k, max_steps=budget)
        m = jax.jit(jax.vmap(make_random_walk(params, 50)))(jax.random.split(jax.random.key(1), 4))
        solved, steps, visited = map(np.asarray, (m.solved, m.steps, m.visited))
        assert solved.shape == (4, 50) and 0 < solved.mean() < 1
        assert np.all(visited[solved] == 5) and np.all(visited[~solved] < 5)
        assert np.all(steps[solved] >= makespan_lower_bound(5, k))
        assert np.all(steps[~solved] == budget)


@pytest.mark.slow
def test_same_key_same_walk_other_key_other_walk_with_and_without_jit():
    params = env.square_params(3, 4, num_uavs=2, max_steps=30)
    walk = make_random_walk(params, 6)
    jitted = jax.jit(walk)
    a, b = jitted(jax.random.key(3)), jitted(jax.random.key(3))
    other = jitted(jax.random.key(4))
    for leaf_a, leaf_b in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(leaf_a, leaf_b)
    assert not np.array_equal(a.steps, other.steps) or not np.array_equal(a.visited, other.visited)
    with jax.disable_jit():
        eager = walk(jax.random.key(3))
    for leaf_a, leaf_e in zip(jax.tree.leaves(a), jax.tree.leaves(eager), strict=True):
        np.testing.assert_array_equal(leaf_a, leaf_e)


def test_no_episodes_is_an_error():
    with pytest.raises(ValueError, match="episodes must be at least 1"):
        make_random_walk(env.square_params(2, 2, 1), 0)


def test_a_longer_scan_gives_the_same_walk_as_the_budget():
    """``length`` > the budget: ``max_steps`` still ends every episode and the step keys are a
    prefix of the longer split, so the judged baselines share programs across budgets."""
    params = env.make_params(np.ones((3, 4), bool), np.zeros((2, 2), np.int32), max_steps=13)
    exact = jax.jit(make_random_walk(params, 20))(jax.random.key(5))
    longer = jax.jit(make_random_walk(params, 20, length=16))(jax.random.key(5))
    for a, b in zip(jax.tree.leaves(exact), jax.tree.leaves(longer), strict=True):
        np.testing.assert_array_equal(a, b)
    assert int(np.max(exact.steps)) <= 13 and not np.all(exact.solved)  # the budget binds
