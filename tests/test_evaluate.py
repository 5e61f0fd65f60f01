"""Greedy evaluation against hand-built networks whose choice is known, and on trained ones."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm.agents.paper.nets import init_params
from jaxswarm.agents.paper.train import make_train, square_params_of
from jaxswarm.agents.rollout import make_greedy_episode
from jaxswarm.analysis.metrics import LOCKSTEP_NOTE, greedy_stats
from jaxswarm.config import TrainConfig
from jaxswarm.env import env
from jaxswarm.evaluate.greedy import greedy_outcomes
from jaxswarm.runtime.tasks import build_task


def always(action: int, cfg: TrainConfig) -> dict:
    """A network whose greedy choice is ``action`` whatever it sees (zero output kernel)."""
    net = init_params(jax.random.key(0), cfg.rows * cfg.cols * cfg.num_channels, 8, cfg.head)
    out = net["params"]["out"]
    bias = jnp.zeros(4).at[action].set(5.0)
    out = {"kernel": jnp.zeros_like(out["kernel"]), "bias": bias}
    return {"params": {**net["params"], "out": out}}


def stack(*nets: dict) -> dict:
    return jax.tree.map(lambda *leaves: jnp.stack(leaves), *nets)


def test_a_network_that_always_goes_right_sweeps_a_row_and_one_that_goes_up_never_moves():
    cfg = TrainConfig(rows=1, cols=4, num_uavs=1, max_steps=10, hidden=8)
    play = jax.jit(make_greedy_episode(cfg, square_params_of(cfg)))
    right = play(always(env.RIGHT, cfg))
    assert bool(right.solved) and int(right.steps) == 3 and int(right.visited) == 4
    up = play(always(env.UP, cfg))
    assert not bool(up.solved) and int(up.steps) == 10 and int(up.visited) == 1


def test_per_uav_networks_each_fly_their_own_choice_and_a_global_one_is_shared():
    # 2x2 from (0, 0): UAV 0 always right, UAV 1 always down -> 3 cells, (1, 1) never
    cfg = TrainConfig(rows=2, cols=2, num_uavs=2, max_steps=6, hidden=8, controller="per-uav")
    play = jax.jit(make_greedy_episode(cfg, square_params_of(cfg)))
    m = play(stack(always(env.RIGHT, cfg), always(env.DOWN, cfg)))
    assert not bool(m.solved) and int(m.visited) == 3 and int(m.steps) == 6
    shared = cfg.replace(controller="global")
    g = jax.jit(make_greedy_episode(shared, square_params_of(shared)))(always(env.RIGHT, shared))
    assert int(g.visited) == 2  # both UAVs take the same move


@pytest.mark.slow
def test_trained_networks_evaluate_deterministically_with_and_without_jit():
    cfg = TrainConfig(rows=3, cols=4, num_uavs=2, episodes=2, seeds=2, max_steps=12)
    task = square_params_of(cfg)
    state, _ = jax.jit(jax.vmap(make_train(cfg, task)))(jax.random.split(jax.random.key(0), 2))
    play = make_greedy_episode(cfg, task)
    a = jax.jit(jax.vmap(play))(state.net)
    b = jax.jit(jax.vmap(play))(state.net)
    with jax.disable_jit():
        eager = jax.vmap(play)(state.net)
    for x, y, z in zip(jax.tree.leaves(a), jax.tree.leaves(b), jax.tree.leaves(eager), strict=True):
        np.testing.assert_array_equal(x, y)
        np.testing.assert_array_equal(x, z)
    assert a.visited.shape == (2,) and np.all((a.visited >= 1) & (a.visited <= 12))
    assert np.all(np.where(a.solved, a.visited == 12, a.steps == 12))


def test_a_task_with_other_uavs_is_an_error():
    cfg = TrainConfig(rows=2, cols=2, num_uavs=2)
    with pytest.raises(ValueError, match="num_uavs"):
        make_greedy_episode(cfg, env.square_params(2, 2, 3))


def test_greedy_outcomes_per_seed_and_the_lockstep_and_untrained_flags():
    cfg = TrainConfig(rows=1, cols=4, num_uavs=1, max_steps=10, hidden=8, seeds=2)
    _, task = build_task(cfg)
    nets = stack(always(env.RIGHT, cfg), always(env.UP, cfg))  # seed 0 sweeps, seed 1 never moves
    got = greedy_outcomes(cfg, task, nets)
    assert got["finished"] == [True, False] and got["makespan"] == [3, 10]
    assert got["coverage"] == [1.0, 0.25]
    assert not got["lockstep"] and not got["untrained"]
    stats = greedy_stats(got)
    assert (stats["finished"], stats["seeds"], stats["coverage_median"]) == (1, 2, 0.625)
    assert stats["makespan_median"] == np.inf and stats["note"] == ""  # half did not finish
    two = cfg.replace(num_uavs=2, reset_global_net_each_episode=True)
    flags = greedy_outcomes(two, build_task(two)[1], nets)
    assert flags["lockstep"] and flags["untrained"]
    assert flags["finished"] == [True, False]  # both UAVs sweep together: no faster
    assert LOCKSTEP_NOTE in greedy_stats(flags)["note"]
    ego = two.replace(ego_channel=True, reset_global_net_each_episode=False)
    wide = stack(always(env.RIGHT, ego), always(env.UP, ego))
    flags = greedy_outcomes(ego, build_task(ego)[1], wide)
    assert not flags["lockstep"] and not flags["untrained"]
