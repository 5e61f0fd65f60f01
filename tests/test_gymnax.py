"""The gymnax wrapper against the env it wraps, and rejax's PQN trained on it for a few updates.

gymnax and rejax come with the ``rejax`` extra (README's test command installs it).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("gymnax")
rejax = pytest.importorskip("rejax")

from jaxswarm.env import env  # noqa: E402
from jaxswarm.integrations.gymnax import CoverageEnv, decode_joint, encode_joint  # noqa: E402

HOLED = np.ones((3, 4), bool)
HOLED[1, 2] = False  # non-square, with a hole


def test_joint_actions_round_trip_with_uav_0_least_significant():
    moves = jnp.asarray([env.RIGHT, env.LEFT, env.DOWN])
    assert int(encode_joint(moves)) == 2 + 0 * 4 + 3 * 16
    np.testing.assert_array_equal(decode_joint(50, 3), moves)
    every = jnp.arange(64)
    back = jax.vmap(lambda a: encode_joint(decode_joint(a, 3)))(every)
    np.testing.assert_array_equal(back, every)


@pytest.mark.parametrize("jit", [True, False])
@pytest.mark.parametrize("k", [1, 2])
def test_steps_are_the_env_steps_with_summed_scaled_rewards(jit, k):
    task = env.make_params(HOLED, (0, 0), k, max_steps=30)
    wrapped = CoverageEnv(task, reward_scale=0.5)
    params = wrapped.default_params
    step = jax.jit(wrapped.step_env) if jit else wrapped.step_env
    obs, state = wrapped.reset(jax.random.key(0), params)
    _, ref = env.reset(jax.random.key(0), task)
    assert obs.shape == wrapped.observation_space(params).shape == (12 * (2 + k),)
    assert wrapped.action_space(params).n == 4**k
    rng = np.random.default_rng(k)
    for _ in range(20):
        moves = rng.integers(0, 4, k)
        obs, state, reward, done, _ = step(
            jax.random.key(1), state, encode_joint(jnp.asarray(moves)), params
        )
        _, ref, rewards, ref_done, _ = env.step(None, ref, jnp.asarray(moves, jnp.int32), task)
        np.testing.assert_allclose(reward, 0.5 * float(np.sum(rewards)), rtol=1e-6)
        assert bool(done) == bool(ref_done)
        maps = np.asarray(obs).reshape(3, 4, 2 + k)
        np.testing.assert_array_equal(maps[..., 0], ref.visited)
        np.testing.assert_array_equal(maps[..., 1], HOLED)
        for uav, (row, col) in enumerate(np.asarray(ref.positions)):
            assert maps[row, col, 2 + uav] == 1 and maps[..., 2 + uav].sum() == 1
        if done:
            break


def test_gymnax_step_resets_when_the_map_is_covered():
    wrapped = CoverageEnv(env.square_params(1, 3, 1, max_steps=10))
    params = wrapped.default_params
    obs, state = wrapped.reset(jax.random.key(0), params)
    _, state, _, done, _ = wrapped.step(jax.random.key(1), state, env.RIGHT, params)
    assert not bool(done)
    obs, state, reward, done, _ = wrapped.step(jax.random.key(2), state, env.RIGHT, params)
    assert bool(done) and float(reward) == pytest.approx(1 + 3 / 1)  # U = 1: 358.74 x 4 / 358.74
    assert int(state.step_count) == 0 and obs.reshape(1, 3, 3)[0, :, 0].tolist() == [1, 0, 0]


def test_bad_uav_count_is_a_one_line_error():
    with pytest.raises(ValueError, match="k <= 3"):
        CoverageEnv(env.square_params(3, 3, 4, max_steps=10))


@pytest.mark.parametrize("k", [1, 2])
def test_rejax_pqn_trains_on_it_for_a_few_updates(k):
    """rejax's PQN, unchanged, on the wrapper: 4 updates of 16 envs x 16 steps. It must run,
    stay finite and change its network; learning anything in 4 updates is not asked."""
    wrapped = CoverageEnv(env.make_params(HOLED, (0, 0), k, max_steps=24))
    algo = rejax.PQN.create(
        env=wrapped,
        env_params=wrapped.default_params,
        total_timesteps=4 * 16 * 16,
        num_envs=16,
        num_steps=16,
        num_minibatches=4,
        eval_freq=2 * 16 * 16,
        learning_rate=1e-3,
    )
    start = algo.init_state(jax.random.key(0))
    state, (lengths, returns) = jax.jit(algo.train)(jax.random.key(0))
    assert np.all(np.isfinite(np.asarray(returns))) and lengths.shape[0] == 3  # start + 2 evals
    assert np.all((np.asarray(lengths) >= 1) & (np.asarray(lengths) <= 24))
    before, after = jax.tree.leaves(start.q_ts.params), jax.tree.leaves(state.q_ts.params)
    assert any(not np.allclose(a, b) for a, b in zip(before, after, strict=True))
    assert int(state.global_step) == 4 * 16 * 16


def test_centred_observations_are_the_pqn_learners_view_and_shaped_rewards_its_rewards():
    from jaxswarm.env import views

    task = env.make_params(HOLED, (0, 0), 2, max_steps=30)
    spec = views.ViewSpec(mode="full", max_uavs=3)
    wrapped = CoverageEnv(task, observation="centred", reward="shaped", view=spec)
    params = wrapped.default_params
    obs, state = wrapped.reset(jax.random.key(0), params)
    d = views.obs_size(spec, 3, 4)
    assert obs.shape == wrapped.observation_space(params).shape == (2 * d,)
    active = jnp.ones((2,), bool)
    for uav in range(2):
        own = views.observe(spec, task.visitable, state.visited, state.positions, active, uav)
        np.testing.assert_array_equal(obs[uav * d : (uav + 1) * d], own)
    # UAV 0 right (a new cell), UAV 1 up (off the grid): +1 and -0.1
    _, _, reward, _, _ = wrapped.step_env(None, state, encode_joint(jnp.asarray([2, 1])), params)
    assert float(reward) == pytest.approx(1.0 - 0.1)
    with pytest.raises(ValueError, match="observation must be"):
        CoverageEnv(task, observation="pixels")
