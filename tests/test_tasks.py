"""Task sampler validity, the fixed Table 2 mode, padding, and the team step with UAV slots."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm.classic.bounds import lower_bounds, reachable_mask
from jaxswarm.env import env, swarm
from jaxswarm.env.swarm import RewardParams
from jaxswarm.env.tasks import (
    TaskSpec,
    counting_bound,
    reachable,
    sample_task,
    table2_tasks,
    task_from_params,
)

KEY = jax.random.key(0)
SAMPLED = TaskSpec(mode="sampled", rows=6, cols=9, max_uavs=3, max_hole_fraction=0.4)


_SAMPLE = jax.jit(jax.vmap(sample_task, in_axes=(0, None)), static_argnums=1)
_ONE = jax.jit(sample_task, static_argnums=1)


def sampled_batch(spec: TaskSpec, n: int = 64, seed: int = 0):
    return _SAMPLE(jax.random.split(jax.random.key(seed), n), spec)


def test_flood_fill_excludes_cells_behind_a_wall_by_hand():
    mask = np.ones((3, 5), bool)
    mask[:, 2] = False  # a wall down column 2
    mask[0, 4] = False
    got = np.asarray(reachable(jnp.asarray(mask), jnp.array([1, 0])))
    expected = np.zeros((3, 5), bool)
    expected[:, :2] = True
    np.testing.assert_array_equal(got, expected)
    got = np.asarray(reachable(jnp.asarray(mask), jnp.array([2, 4])))
    np.testing.assert_array_equal(got, reachable_mask(mask, (2, 4)))


def test_sampled_tasks_are_valid_and_have_static_shapes():
    tasks = sampled_batch(SAMPLED)
    vis, start = np.asarray(tasks.env.visitable), np.asarray(tasks.env.start)
    active = np.asarray(tasks.active)
    assert vis.shape == (64, 6, 9) and start.shape == (64, 3, 2) and active.shape == (64, 3)
    counts = active.sum(axis=1)
    assert set(counts) == {1, 2, 3}  # 1..max_uavs fly, drawn per task
    assert np.all(active[:, 0])  # the first slots fly
    assert np.all(np.diff(active.astype(int), axis=1) <= 0)
    holes_seen = False
    for i in range(64):
        s = tuple(start[i, 0])
        assert vis[i][s]  # the start is visitable
        assert np.all(start[i] == start[i, 0])  # parked slots share the start
        # every visitable cell is 4-connected to the start: unreachable cells were removed
        np.testing.assert_array_equal(vis[i], reachable_mask(vis[i], s))
        k = counts[i]
        bound = lower_bounds(vis[i], s, int(k))["counting"]
        assert int(counting_bound(jax.tree.map(lambda x, i=i: x[i], tasks))) == bound
        assert int(tasks.env.max_steps[i]) == max(1, int(np.ceil(SAMPLED.budget_factor * bound)))
        holes_seen |= vis[i].sum() < vis[i].any(axis=1).sum() * vis[i].any(axis=0).sum()
    assert holes_seen


def test_sampling_is_reproducible_differs_across_keys_and_compiles_once():
    a, b = sampled_batch(SAMPLED, 64, seed=3), sampled_batch(SAMPLED, 64, seed=3)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(x, y)
    c = sampled_batch(SAMPLED, 64, seed=4)
    assert not np.array_equal(a.env.visitable, c.env.visitable)
    # the vmapped batch is the unbatched sampler's, key by key
    single = _ONE(jax.random.split(jax.random.key(3), 64)[5], SAMPLED)
    for x, y in zip(jax.tree.leaves(single), jax.tree.leaves(a), strict=True):
        np.testing.assert_array_equal(x, y[5])

    @jax.jit
    @chex.assert_max_traces(n=1)
    def one(key):
        return sample_task(key, TaskSpec(mode="sampled", rows=3, cols=5))

    for seed in range(3):
        one(jax.random.key(seed))


def test_fixed_mode_is_the_table2_map_through_the_same_code_path():
    spec = TaskSpec(mode="fixed", rows=9, cols=9, max_uavs=3, num_uavs=3)
    task = _ONE(jax.random.key(0), spec)
    other = _ONE(jax.random.key(1), spec)
    np.testing.assert_array_equal(task.env.visitable, np.ones((9, 9), bool))
    np.testing.assert_array_equal(task.env.start, np.zeros((3, 2)))
    assert int(task.num_uavs) == 3 and int(counting_bound(task)) == 27
    assert int(task.env.max_steps) == 4 * 27
    for x, y in zip(jax.tree.leaves(task), jax.tree.leaves(other), strict=True):
        np.testing.assert_array_equal(x, y)
    sampled = jax.eval_shape(lambda k: sample_task(k, TaskSpec(mode="sampled")), KEY)
    assert jax.tree.structure(task) == jax.tree.structure(sampled)


def test_task_from_params_pads_a_non_square_map_into_the_canvas():
    mask = np.ones((3, 4), bool)
    mask[1, 2] = False
    params = env.make_params(mask, (0, 1), 2, max_steps=20)
    task = task_from_params(params, TaskSpec(rows=5, cols=6, max_uavs=3, num_uavs=1))
    vis = np.asarray(task.env.visitable)
    assert vis.shape == (5, 6) and vis.sum() == 11 and np.array_equal(vis[:3, :4], mask)
    np.testing.assert_array_equal(task.active, [True, True, False])
    assert int(task.env.max_steps) == 20 and int(counting_bound(task)) == 5
    with pytest.raises(ValueError, match="does not fit"):
        task_from_params(params, TaskSpec(rows=2, cols=6))
    names = [n for n, _ in table2_tasks(TaskSpec(rows=6, cols=7, max_uavs=2))]
    assert names == ["5x5/1", "5x5/2", "6x6/1", "6x6/2"]


def test_team_step_by_hand_with_a_parked_uav():
    # 2x3 map, hole at (1, 1); slots 0 and 1 fly from (0, 0), slot 2 is parked
    mask = np.ones((2, 3), bool)
    mask[1, 1] = False
    task = task_from_params(
        env.make_params(mask, (0, 0), 2, max_steps=9), TaskSpec(rows=2, cols=3, num_uavs=1)
    )
    rewards = RewardParams(new_cell=1.0, step_cost=0.1)
    state = swarm.reset(task)
    # right -> (0, 1) new; down -> (1, 0) new; the parked slot's "right" is ignored
    out = swarm.step(state, jnp.array([2, 3, 2]), task, rewards)
    np.testing.assert_array_equal(out.state.positions, [[0, 1], [1, 0], [0, 0]])
    np.testing.assert_allclose(out.reward, [1.0, 1.0, 0.0])
    assert out.state.visited.sum() == 3 and not out.done
    # slot 0 down into the hole: invalid; slot 1 up onto a visited cell: revisit
    out = swarm.step(out.state, jnp.array([3, 1, 3]), task, rewards)
    np.testing.assert_array_equal(out.state.positions, [[0, 1], [0, 0], [0, 0]])
    np.testing.assert_allclose(out.reward, [-0.1, -0.1, 0.0])
    np.testing.assert_array_equal(out.invalid, [True, False, False])
    np.testing.assert_array_equal(out.state.total_actions, [2, 2, 0])
    # slot 0 down onto the last cell: covered, done (slot 1 tries the hole once more)
    visited = jnp.asarray(mask).at[1, 2].set(False)
    state = out.state.replace(visited=visited, positions=jnp.array([[0, 2], [1, 0], [0, 0]]))
    out = swarm.step(state, jnp.array([3, 2, 0]), task, rewards.replace(completion_bonus=2.0))
    assert bool(out.covered) and bool(out.done)
    np.testing.assert_allclose(out.reward, [1.0 + 2.0, -0.1 + 2.0, 0.0])


def test_a_new_cell_entered_together_pays_every_uav_or_only_the_first():
    task = task_from_params(env.square_params(2, 3, 3), TaskSpec(rows=2, cols=3, max_uavs=3))
    state = swarm.reset(task)
    actions = jnp.array([2, 2, 3])  # slots 0 and 1 both right onto (0, 1); slot 2 down
    every = swarm.step(state, actions, task, RewardParams(), credit="every")
    once = swarm.step(state, actions, task, RewardParams(), credit="once")
    np.testing.assert_allclose(every.reward, [1.0, 1.0, 1.0])
    np.testing.assert_allclose(once.reward, [1.0, -0.1, 1.0])
    assert leaves_equal(every.state, once.state)


def leaves_equal(a, b) -> bool:
    return all(
        np.array_equal(np.asarray(x), np.asarray(y))
        for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True)
    )
