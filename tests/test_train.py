"""Tests of the training loop: jit(vmap(train)) on tiny maps, determinism, chunking, metric
invariants, the variant switches, and learning probes (rejax-style) on corridors.

Every distinct config costs one XLA compilation of the whole loop, the bulk of this file's time,
so the runs are module fixtures shared by the tests, compiled with cheaper XLA settings.
"""

from __future__ import annotations

import dataclasses
import math
from functools import partial

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm.agents.paper.nets import apply_collapsed
from jaxswarm.agents.paper.paper import observe
from jaxswarm.agents.paper.train import agent_steps, make_stages, make_train, square_params_of
from jaxswarm.config import TrainConfig
from jaxswarm.env import env
from tests.xla_options import FAST_COMPILE

KEYS = jax.random.split(jax.random.key(0), 3)
OTHER_KEYS = jax.random.split(jax.random.key(1), 3)
NO_STEP_LIMIT = 1_000_000

# 3x3, 2 UAVs, one global network; budget 12 steps, lower bound ceil(8 / 2) = 4
GLOBAL = TrainConfig(rows=3, cols=3, num_uavs=2, episodes=4, max_steps=12, seeds=3)
# non-square 2x4, 2 UAVs, one network each; revisit counters kept across episodes (defect 7)
PER_UAV = TrainConfig(
    rows=2,
    cols=4,
    num_uavs=2,
    episodes=4,
    max_steps=12,
    seeds=3,
    controller="per-uav",
    persist_revisit_counter=True,
)


def run_seeds(cfg: TrainConfig, keys=KEYS):
    train = make_train(cfg, square_params_of(cfg))
    return jax.jit(jax.vmap(train), compiler_options=FAST_COMPILE), keys


def host(metrics) -> dict[str, np.ndarray]:
    """Episode metrics as host arrays by name."""
    return {f.name: np.asarray(getattr(metrics, f.name)) for f in dataclasses.fields(metrics)}


@pytest.fixture(scope="module")
def global_run():
    train, keys = run_seeds(GLOBAL)
    state, metrics = train(keys)
    again = train(keys)
    other = train(OTHER_KEYS)
    return {"state": state, "metrics": host(metrics), "again": again, "other": host(other[1])}


@pytest.fixture(scope="module")
def per_uav_run():
    train, keys = run_seeds(PER_UAV)
    state, metrics = train(keys)
    return {"state": state, "metrics": host(metrics)}


# ---------------------------------------------------------------------------------------------
# Runs, determinism, smoke
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("which", ["global_run", "per_uav_run"])
def test_runs_vmapped_with_the_right_shapes(which, request):
    run = request.getfixturevalue(which)
    cfg = GLOBAL if which == "global_run" else PER_UAV
    m, state = run["metrics"], run["state"]
    s, e, k, t = 3, cfg.episodes, cfg.num_uavs, cfg.step_budget
    assert m["steps"].shape == (s, e) and m["solved"].shape == (s, e)
    assert m["valid_actions"].shape == (s, e, k) and m["curve"].shape == (s, e, t)
    np.testing.assert_array_equal(state.episode, [e] * s)  # every seed finished its episodes
    assert state.best_path.shape == (s, t + 1, k, 2)
    kernel = state.net["params"]["hidden"]["kernel"]
    obs_dim = cfg.rows * cfg.cols * cfg.num_channels
    expected = (s, k, obs_dim, cfg.hidden) if cfg.controller == "per-uav" else (s, obs_dim, 167)
    assert kernel.shape == expected
    if cfg.controller == "per-uav":  # one network per UAV, initialised from its own key
        assert not np.allclose(kernel[:, 0], kernel[:, 1])
    assert state.memory.obs.shape == (s, k, cfg.memory_size, obs_dim)
    chex.assert_tree_all_finite(state.net)
    chex.assert_tree_all_finite(state.opt_state)
    chex.assert_tree_all_finite(m["loss"])
    assert not m["nonfinite"].any()
    assert int(agent_steps(run["state"].metrics)) == int(m["total_actions"].sum())
    # every seed played its own run (keys are not shared or overwritten)
    rows = [tuple(m["steps"][i]) + tuple(m["reward"][i].ravel()) for i in range(s)]
    assert len(set(rows)) == s


def test_same_key_identical_other_key_different(global_run):
    chex.assert_trees_all_equal(global_run["again"][1], global_run["state"].metrics)
    chex.assert_trees_all_equal(global_run["again"][0].net, global_run["state"].net)
    m, other = global_run["metrics"], global_run["other"]
    assert not np.array_equal(m["reward"], other["reward"])
    assert not np.array_equal(m["curve"], other["curve"])


def test_task_and_config_must_agree():
    with pytest.raises(ValueError, match="num_uavs"):
        make_stages(GLOBAL, env.square_params(3, 3, 3, 12))


# ---------------------------------------------------------------------------------------------
# Metric invariants
# ---------------------------------------------------------------------------------------------


def check_invariants(m: dict, cfg: TrainConfig):
    n = cfg.rows * cfg.cols  # all visitable
    k, budget = cfg.num_uavs, cfg.step_budget
    steps, visited, solved = m["steps"], m["visited"], m["solved"]
    assert np.all((steps >= 1) & (steps <= budget))
    assert np.all((visited >= 1) & (visited <= n))
    assert np.all(visited <= 1 + k * steps)  # k UAVs find at most k cells a step
    np.testing.assert_array_equal(solved, visited == n)
    assert np.all(steps[solved] >= math.ceil((n - 1) / k))
    assert np.all(steps[~solved] == budget)  # unsolved episodes use the whole budget
    np.testing.assert_array_equal(m["total_actions"], np.repeat(steps[..., None], k, axis=-1))
    va = m["valid_actions"]
    assert np.all((va >= 0) & (va <= m["total_actions"]))
    assert np.all(va.sum(-1) >= visited - 1)  # each new cell was found by at least one UAV
    assert np.all(va.sum(-1) <= k * steps)
    # coverage curves: visited after each step, non-decreasing, ending at the final count
    curve = m["curve"]
    for s, e in np.ndindex(steps.shape):
        c = curve[s, e, : steps[s, e]]
        assert c[-1] == visited[s, e]
        assert np.all(np.diff(c) >= 0) and np.all(np.diff(c) <= k)
        assert c[0] <= 1 + k
    # epsilon: eps0 * decay^e floored, as float32 multiplications episode after episode
    eps = np.float32(cfg.epsilon_start)
    for e in range(cfg.episodes):
        np.testing.assert_array_equal(m["epsilon"][:, e], eps)
        closed = max(cfg.epsilon_min, cfg.epsilon_start * cfg.epsilon_decay**e)
        np.testing.assert_allclose(m["epsilon"][:, e], closed, rtol=1e-6)
        eps = np.maximum(np.float32(cfg.epsilon_min), eps * np.float32(cfg.epsilon_decay))


@pytest.mark.parametrize("which", ["global_run", "per_uav_run"])
def test_metric_invariants(which, request):
    cfg = GLOBAL if "global" in which else PER_UAV
    check_invariants(request.getfixturevalue(which)["metrics"], cfg)


@pytest.mark.parametrize("which", ["global_run", "per_uav_run"])
def test_best_path_is_a_valid_flight(which, request):
    run = request.getfixturevalue(which)
    cfg = GLOBAL if "global" in which else PER_UAV
    m, state = run["metrics"], run["state"]
    n, k = cfg.rows * cfg.cols, cfg.num_uavs
    score = np.where(m["solved"], 1_000_000 - m["steps"], m["visited"])
    np.testing.assert_array_equal(state.best_episode, np.argmax(score, axis=1))  # first best
    np.testing.assert_array_equal(state.best_score, score.max(axis=1))
    paths = np.asarray(state.best_path)  # (S, T + 1, k, 2)
    for s in range(paths.shape[0]):
        best = int(state.best_episode[s])
        steps = int(m["steps"][s, best])
        path = paths[s, : steps + 1]  # rows past the episode's steps are stale
        np.testing.assert_array_equal(path[0], np.zeros((k, 2)))  # every UAV starts at (0, 0)
        assert np.all((path[..., 0] >= 0) & (path[..., 0] < cfg.rows))
        assert np.all((path[..., 1] >= 0) & (path[..., 1] < cfg.cols))
        moves = np.abs(np.diff(path, axis=0)).sum(-1)  # (steps, k) Manhattan length of a step
        assert np.all(moves <= 1)  # one 4-adjacent move or a stay
        cells = {tuple(cell) for cell in path.reshape(-1, 2)}
        assert len(cells) == m["visited"][s, best]
        if m["solved"][s, best]:
            assert len(cells) == n


def test_revisits_without_persistence_restart_each_episode(global_run):
    m = global_run["metrics"]
    # the counter only counts this episode's revisits: at most the actions that found nothing
    assert np.all(m["revisits"] <= m["total_actions"] - m["valid_actions"])
    assert np.any(np.diff(m["revisits"], axis=1) < 0)  # so it can go down between episodes


def test_persist_revisit_counter_never_decreases(per_uav_run):
    m = per_uav_run["metrics"]
    grow = np.diff(m["revisits"], axis=1)  # (S, E - 1, k)
    assert np.all(grow >= 0)
    # each episode adds at most its own non-new actions
    assert np.all(grow <= (m["total_actions"] - m["valid_actions"])[:, 1:])
    assert m["revisits"][:, -1].sum() > m["revisits"][:, 0].sum()  # it did keep counting


# ---------------------------------------------------------------------------------------------
# Chunked runs
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def stages():
    init, run = make_stages(GLOBAL, square_params_of(GLOBAL))
    vinit = jax.jit(jax.vmap(init), compiler_options=FAST_COMPILE)
    counted = chex.assert_max_traces(run, n=1)  # one compilation for every chunk length
    vrun = jax.jit(jax.vmap(counted, in_axes=(0, None, None)), compiler_options=FAST_COMPILE)
    return vinit, vrun


@pytest.mark.slow
def test_chunks_do_not_change_results(stages, global_run):
    vinit, vrun = stages
    start = vinit(KEYS)
    straight = vrun(start, 4, NO_STEP_LIMIT)
    chunked = vrun(vrun(start, 2, NO_STEP_LIMIT), 4, NO_STEP_LIMIT)  # a second until value
    chex.assert_trees_all_equal(chunked, straight)
    half = vrun(start, 2, NO_STEP_LIMIT)
    np.testing.assert_array_equal(half.episode, [2, 2, 2])
    np.testing.assert_array_equal(half.metrics.steps[:, 2:], 0)  # later episodes not played
    np.testing.assert_array_equal(half.metrics.steps[:, :2], straight.metrics.steps[:, :2])
    # chunks of a few steps each (the host's progress/checkpoint path)
    state, calls = start, 0
    while not np.all(np.asarray(state.episode) == 4):
        state = vrun(state, 4, 5)
        calls += 1
        assert calls < 100
    assert calls > 2
    chex.assert_trees_all_equal(state, straight)
    # run past the end does nothing
    chex.assert_trees_all_equal(vrun(straight, 9, NO_STEP_LIMIT), straight)
    # make_train computes the same run
    m, ref = host(straight.metrics), global_run["metrics"]
    for name in ("solved", "steps", "visited", "valid_actions", "total_actions", "curve"):
        np.testing.assert_array_equal(m[name], ref[name], err_msg=name)
    for name in ("reward", "loss", "epsilon"):
        np.testing.assert_allclose(m[name], ref[name], rtol=1e-5, err_msg=name)


def test_steps_limit_stops_mid_episode(stages):
    vinit, vrun = stages
    state = vrun(vinit(KEYS), 4, 3)
    np.testing.assert_array_equal(state.steps_played, [3, 3, 3])
    np.testing.assert_array_equal(state.env_state.step_count, [3, 3, 3])  # 3 < any makespan
    np.testing.assert_array_equal(state.episode, [0, 0, 0])


# ---------------------------------------------------------------------------------------------
# The published code's global-network reset (defect 6)
# ---------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_reset_global_net_each_episode_changes_results(global_run):
    train, keys = run_seeds(GLOBAL.replace(reset_global_net_each_episode=True))
    state, metrics = train(keys)
    m, ref = host(metrics), global_run["metrics"]
    check_invariants(m, GLOBAL)
    # the first episode is played by the same initial network
    for name in ("steps", "visited", "valid_actions"):
        np.testing.assert_array_equal(m[name][:, 0], ref[name][:, 0], err_msg=name)
    assert not np.array_equal(m["reward"][:, 1:], ref["reward"][:, 1:])
    assert not jnp.allclose(
        state.net["params"]["out"]["kernel"], global_run["state"].net["params"]["out"]["kernel"]
    )


# ---------------------------------------------------------------------------------------------
# Learning probes
# ---------------------------------------------------------------------------------------------

# A real Q-function with full exploration at first: the improved settings, tiny corridors
PROBE = TrainConfig(
    rows=1,
    cols=4,
    num_uavs=1,
    episodes=30,
    max_steps=10,
    seeds=4,
    head="linear",
    target="max",
    terminal_targets=True,
    mask_invalid=False,
    epsilon_start=1.0,
    epsilon_decay=0.85,
    epsilon_min=0.01,  # reached in episode 29: 0.85^29 < 0.01
)


@partial(jax.jit, static_argnames=("cfg", "steps"))
def greedy_rollout(net, task: env.EnvParams, cfg: TrainConfig, steps: int):
    """Act greedily with a trained network from the start: ``(actions (steps,), covered ())``."""

    def one(state, _):
        obs = observe(state.visited, env.positions_map(state, task), state.positions[0], task, cfg)
        action = jnp.argmax(apply_collapsed(net, obs.astype(jnp.float32), cfg.head))
        _, state, _, _, info = env.step(None, state, action[None], task)
        return state, (action, info["covered"])

    _, start = env.reset(None, task)
    _, (actions, covered) = jax.lax.scan(one, start, None, length=steps)
    return actions, jnp.any(covered)


PROBES = {"1x3": PROBE.replace(cols=3, max_steps=8), "1x4": PROBE}


@pytest.fixture(scope="module", params=sorted(PROBES))
def corridor_probe(request):
    cfg = PROBES[request.param]
    train, _ = run_seeds(cfg)
    keys = jax.random.split(jax.random.key(42), cfg.seeds)
    state, metrics = train(keys)
    return cfg, state, host(metrics)


@pytest.mark.slow
def test_corridor_greedy_first_move_is_right(corridor_probe):
    cfg, state, _ = corridor_probe
    task = square_params_of(cfg)
    _, start = env.reset(None, task)
    here = env.positions_map(start, task)
    obs = observe(start.visited, here, start.positions[0], task, cfg).astype(jnp.float32)
    for seed in range(cfg.seeds):
        net = jax.tree.map(lambda leaf, s=seed: leaf[s], state.net)
        q = np.asarray(apply_collapsed(net, obs, cfg.head))
        assert int(np.argmax(q)) == env.RIGHT, (seed, q)
        # left, up and down hit the border: their values sit below the move that finds a cell
        assert q[env.RIGHT] > q[[env.LEFT, env.UP, env.DOWN]].max() + 25.0, (seed, q)


@pytest.mark.slow
def test_corridor_greedy_policy_covers_the_map(corridor_probe):
    cfg, state, metrics = corridor_probe
    task = square_params_of(cfg)
    for seed in range(cfg.seeds):
        net = jax.tree.map(lambda leaf, s=seed: leaf[s], state.net)
        actions, covered = greedy_rollout(net, task, cfg, 6)
        assert bool(covered), (seed, actions)
        moves = cfg.cols - 1
        np.testing.assert_array_equal(actions[:moves], [env.RIGHT] * moves)  # the optimal path
    check_invariants(metrics, cfg)
    assert np.all(metrics["epsilon"][:, -1] == np.float32(0.01))  # the floor
    # and training itself ended with short, solved episodes
    assert metrics["solved"][:, -5:].all()
    assert np.all(metrics["steps"][:, -5:] <= cfg.cols)
    assert metrics["steps"][:, :3].mean() > metrics["steps"][:, -3:].mean()
