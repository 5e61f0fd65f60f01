"""The PQN learner: lambda-returns by hand, config errors, determinism, vmaps, a learning probe."""

from __future__ import annotations

import tomllib

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm.agents.pqn import pqn
from jaxswarm.agents.pqn.pqn import HParams, lambda_returns
from jaxswarm.config import ConfigError
from jaxswarm.env import env
from jaxswarm.pqn_config import PQNConfig, load_pqn_config, pqn_config_from_dict
from jaxswarm.store.runs import config_to_toml

# tiny but complete: non-square map, 2 UAVs from one cell, 4 updates, 2 evaluations
TINY = PQNConfig(
    rows=3,
    cols=4,
    num_uavs=2,
    max_uavs=2,
    num_envs=8,
    rollout_length=4,
    epochs=1,
    minibatches=2,
    width=32,
    depth=1,
    total_agent_steps=8 * 4 * 2 * 4,
    eval_every=2,
    decisions="simultaneous",
    mixer="none",
)
# the other side of every switch: sampled maps, crop+pooled views with max pooling, the
# frontier guide and its prior, a decaying learning rate
TINY_SAMPLED = TINY.replace(
    task="sampled",
    rows=4,
    cols=5,
    max_uavs=3,
    view="crop+pooled",
    pooled="mean+max",
    guide="frontier",
    guide_prior=0.5,
    lr_decay=True,
)


def leaves_equal(a, b) -> bool:
    return all(
        np.array_equal(np.asarray(x), np.asarray(y))
        for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True)
    )


# --------------------------------------------------------------------------- lambda returns


class LambdaReturns(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_by_hand_with_an_episode_boundary_and_the_last_step(self):
        rewards = jnp.array([1.0, 2.0, 3.0, 4.0])
        dones = jnp.array([False, True, False, False])  # step 1 ends an episode
        next_q = jnp.array([10.0, 20.0, 30.0, 40.0])  # max Q(s_{t+1}); s_4 = the last next-obs
        got = self.variant(lambda_returns)(rewards, dones, next_q, 0.5, 0.5)
        g3 = 4 + 0.5 * 40  # last step: bootstrap from max Q(s_T) only
        g2 = 3 + 0.5 * (0.5 * 30 + 0.5 * g3)  # second-to-last: Q(s_3), not Q(s_4)
        g1 = 2.0  # the episode ended: no bootstrap across the boundary
        g0 = 1 + 0.5 * (0.5 * 10 + 0.5 * g1)
        np.testing.assert_allclose(got, [g0, g1, g2, g3])
        assert (g0, g1, g2, g3) == (4.0, 2.0, 16.5, 24.0)

    @chex.variants(with_jit=True, without_jit=True)
    def test_lambda_zero_is_one_step_and_lambda_one_is_the_bootstrapped_return(self):
        rewards = jnp.array([1.0, -1.0, 0.5])
        dones = jnp.zeros(3, bool)
        next_q = jnp.array([2.0, 3.0, 5.0])
        fn = self.variant(lambda_returns)
        np.testing.assert_allclose(fn(rewards, dones, next_q, 0.9, 0.0), rewards + 0.9 * next_q)
        mc = [1 - 0.9 + 0.81 * 0.5 + 0.729 * 5, -1 + 0.9 * 0.5 + 0.81 * 5, 0.5 + 0.9 * 5]
        np.testing.assert_allclose(fn(rewards, dones, next_q, 0.9, 1.0), mc, rtol=1e-6)

    @chex.variants(with_jit=True, without_jit=True)
    def test_team_returns_by_hand_sum_the_slots_and_skip_inactive_ones(self):
        # two slots; slot 1 flies in the first episode (steps 0-1) only
        rewards = jnp.array([[1.0, 0.5], [2.0, -0.1], [3.0, 0.0], [4.0, 0.0]])
        active = jnp.array([[True, True], [True, True], [True, False], [True, False]])
        dones = jnp.array([False, True, False, False])
        next_q = jnp.array([[10.0, 1.0], [20.0, 2.0], [30.0, 99.0], [40.0, 99.0]])
        got = self.variant(pqn.team_returns)(rewards, dones, next_q, active, 0.5, 0.5)
        g3 = 4 + 0.5 * 40  # slot 1 inactive: its 99 is not the team's value
        g2 = 3 + 0.5 * (0.5 * 30 + 0.5 * g3)
        g1 = 2 - 0.1  # the episode ended: the team's summed reward, no bootstrap
        g0 = 1.5 + 0.5 * (0.5 * (10 + 1) + 0.5 * g1)
        np.testing.assert_allclose(got, [g0, g1, g2, g3], rtol=1e-6)

    @chex.variants(with_jit=True, without_jit=True)
    def test_per_step_lambdas_by_hand_cut_the_trace(self):
        # lambda_1 = 0, so G_1 bootstraps from max Q(s_2) alone
        rewards = jnp.array([1.0, 2.0, 3.0, 4.0])
        dones = jnp.zeros(4, bool)
        next_q = jnp.array([10.0, 20.0, 30.0, 40.0])
        lams = jnp.array([0.5, 0.0, 0.5, 0.5])
        got = self.variant(lambda_returns)(rewards, dones, next_q, 0.5, lams)
        g3 = 4 + 0.5 * 40
        g2 = 3 + 0.5 * (0.5 * 30 + 0.5 * g3)
        g1 = 2 + 0.5 * 20  # the cut: nothing of G_2
        g0 = 1 + 0.5 * (0.5 * 10 + 0.5 * g1)
        np.testing.assert_allclose(got, [g0, g1, g2, g3])
        assert (g0, g1, g2, g3) == (6.5, 12.0, 16.5, 24.0)
        same = self.variant(lambda_returns)(rewards, dones, next_q, 0.5, jnp.full(4, 0.5))
        np.testing.assert_array_equal(same, lambda_returns(rewards, dones, next_q, 0.5, 0.5))


def test_masked_max_and_greedy_ties_are_deterministic():
    q = jnp.array([[1.0, 3.0, 3.0, 9.0], [0.0, 0.0, 0.0, 0.0]])
    allowed = jnp.array([[True, True, True, False], [False, False, False, False]])
    np.testing.assert_array_equal(pqn.masked_max(q, allowed), [3.0, 0.0])
    np.testing.assert_array_equal(pqn.greedy_actions(q[:1], allowed[:1]), [1])  # first of ties
    some = jnp.broadcast_to(allowed[0], (500, 4))
    picks = pqn.epsilon_greedy(jax.random.key(0), jnp.zeros((500, 4)), 1.0, some)
    assert set(np.asarray(picks).tolist()) == {0, 1, 2}  # random moves stay allowed


# --------------------------------------------------------------------------- config


@pytest.mark.parametrize(
    "change,key",
    [
        ({"num_envs": 0}, "num_envs"),
        ({"num_envs": 2048}, "num_envs"),
        ({"gamma": 1.5}, "gamma"),
        ({"lam": -0.1}, "lam"),
        ({"learning_rate": 0.0}, "learning_rate"),
        ({"view": "crop"}, "view"),
        ({"width": 2.5}, "width"),
        ({"lr_decay": 1}, "lr_decay"),
        ({"decisions": "in turn"}, "decisions"),
        ({"keep": "first"}, "keep"),
        ({"num_uavs": 4}, "num_uavs"),
        ({"minibatches": 3}, "minibatches"),
        ({"task": "sampled", "rows": 1}, "rows/cols"),
        ({"pooled": "max"}, "pooled"),
        ({"pooled": "mean+max"}, "pooled"),  # the full view has no pooled map
        ({"guide": "nearest"}, "guide"),
        ({"guide_prior": 1.0}, "guide_prior"),  # no guide to read the prior from
        ({"guide": "frontier", "guide_prior": -1.0}, "guide_prior"),
        ({"step_cost": -1.0}, "step_cost"),
        ({"mixer": "vdn"}, "mixer"),
        ({"num_uavs": 3, "minibatches": 3, "mixer": "sum"}, "minibatches"),  # 4096 env steps
    ],
)
def test_bad_values_give_one_line_errors(change, key):
    with pytest.raises(ConfigError) as info:
        PQNConfig(**change)
    message = str(info.value)
    assert key in message and "\n" not in message


@pytest.mark.parametrize(
    "values",
    [
        {"credit": "once", "reward": "shaped", "team_share": 0.5, "mask_invalid": True},
        {"optimizer": "radam", "traces": "peng", "uav_weights": [], "corner_cuts": 0},
        {"start_row": 0, "start_col": 0, "min_rows": 2, "budget_factor": 4.0, "pooled_size": 5},
        {"invalid_penalty": 0.0, "completion_bonus": 0.0, "paper_scale": 1 / env.NEW_CELL_REWARD},
        {"guide_prior_moves": "flagged"},  # without a prior: no move is raised
        {"guide_prior_moves": "heuristic-alone", "guide": "frontier", "guide_prior": 1.0},
    ],
)
def test_removed_switches_at_the_kept_value_read_as_that_learner(values):
    assert pqn_config_from_dict(values) == pqn_config_from_dict(
        {k: v for k, v in values.items() if k in ("guide", "guide_prior")}
    )


@pytest.mark.parametrize(
    "values, key",
    [
        ({"credit": "team"}, "credit"),
        ({"reward": "paper"}, "reward"),
        ({"traces": "watkins"}, "traces"),
        ({"uav_weights": [2, 1, 1]}, "uav_weights"),
        ({"mask_invalid": False}, "mask_invalid"),
        ({"start_row": 2}, "start_row"),
        ({"pooled_size": 7}, "pooled_size"),
        ({"guide_prior_moves": "heuristic"}, "guide_prior_moves"),
        ({"guide_prior_moves": "flagged", "guide": "frontier", "guide_prior": 1.0}, "flagged"),
    ],
)
def test_removed_switches_at_another_value_are_an_error_naming_them(values, key):
    with pytest.raises(ConfigError, match=f"{key}.*removed") as info:
        pqn_config_from_dict(values)
    assert "\n" not in str(info.value)


def test_every_kept_run_folders_config_loads():
    """Every kept pqn run folder's config.toml under results/ (written with switches removed
    since) loads, and reads back as itself through config_to_toml. The development runs of
    results/learned_coverage/dev are not kept results (some used the removed switches)."""
    from tests.conftest import REPO

    results = REPO / "results"
    runs = sorted(
        p for p in results.rglob("config.toml") if "dev" not in p.relative_to(results).parts
    )
    pqn_runs = [p for p in runs if 'algorithm = "pqn"' in p.read_text()]
    assert len(pqn_runs) >= 21  # results/learned_coverage/sweep and sweep_vdn
    for path in pqn_runs:
        cfg = load_pqn_config(path)
        assert pqn_config_from_dict(tomllib.loads(config_to_toml(cfg, {}))) == cfg, path


def test_preset_loads_and_unknown_keys_are_refused(tmp_path):
    cfg = load_pqn_config()
    assert cfg == PQNConfig()  # the defaults are the preset
    assert cfg.decisions == "sequential" and cfg.mixer == "sum" and cfg.num_envs == 128
    assert cfg.replace(num_uavs=3).slots == 3
    with pytest.raises(ConfigError, match="unknown pqn config key"):
        pqn_config_from_dict({"learner": {"gama": 0.9}})
    bad = tmp_path / "bad.toml"
    bad.write_text("[run]\nnum_envs = 0\n")
    with pytest.raises(ConfigError, match="bad.toml: num_envs"):
        load_pqn_config(bad)


# The resolved config.toml of the L2 run that results/learned_coverage reports (4 seeds, the
# network alone and with the loop rescue on the two test fields); the preset must stay it.
MEASURED_L2_CONFIG = """
algorithm = "pqn"
task = "sampled"
rows = 16
cols = 16
num_uavs = 1
start_row = 0
start_col = 0
max_uavs = 3
min_rows = 2
min_cols = 2
max_hole_fraction = 0.15
max_blocks = 2
max_block_size = 3
uav_weights = []
corner_cuts = 0
budget_factor = 4.0
view = "crop+pooled"
view_radius = 4
pooled_size = 5
pooled = "mean+max"
guide = "frontier"
guide_prior = 1.0
guide_prior_moves = "heuristic-alone"
width = 256
depth = 2
num_envs = 128
rollout_length = 32
epochs = 2
minibatches = 16
total_agent_steps = 6000000
eval_every = 25
keep = "best"
seed = 0
seeds = 4
optimizer = "radam"
learning_rate = 0.0005
lr_decay = true
max_grad_norm = 10.0
gamma = 0.99
lam = 0.65
epsilon_start = 1.0
epsilon_end = 0.05
epsilon_decay_fraction = 0.5
mask_invalid = true
decisions = "sequential"
mixer = "sum"
reward = "shaped"
credit = "once"
team_share = 0.5
new_cell_reward = 1.0
step_cost = 0.1
invalid_penalty = 0.0
completion_bonus = 0.0
paper_scale = 0.0027875646320421454
"""


def test_the_fields_preset_is_the_measured_l2_configuration(tmp_path):
    from jaxswarm.cli.common import config_path

    cfg = load_pqn_config(config_path("pqn-fields"))
    run = tmp_path / "config.toml"
    run.write_text(MEASURED_L2_CONFIG)
    assert cfg == load_pqn_config(run)
    assert cfg.task == "sampled" and cfg.keep == "best"


def test_the_fields_preset_in_full():
    # jaxswarm/presets/pqn-fields.toml: the L2 configuration of results/learned_coverage/README.md
    from jaxswarm.cli.common import config_path

    cfg = load_pqn_config(config_path("pqn-fields"))
    assert cfg == PQNConfig(
        task="sampled",
        rows=16,
        cols=16,
        view="crop+pooled",
        pooled="mean+max",
        guide="frontier",
        guide_prior=1.0,
        total_agent_steps=6_000_000,
        keep="best",
        lr_decay=True,
    )


# --------------------------------------------------------------------------- training


@pytest.fixture(scope="module")
def tiny_runs():
    """One compilation, four runs: seed 0 twice, seed 1, and seed 0 with another learning rate.
    Called twice; ``assert_max_traces`` proves the second call (and the sweep) never retraces."""
    train = jax.jit(jax.vmap(chex.assert_max_traces(pqn.make_train(TINY), n=1)))
    base = HParams.from_config(TINY)
    hparams = jax.tree.map(lambda x: jnp.stack([x] * 4), base)
    hparams = hparams.replace(learning_rate=jnp.array([5e-4, 5e-4, 5e-4, 1e-2]))
    keys = jax.random.split(jax.random.key(0), 2)[jnp.array([0, 0, 1, 0])]
    return train(keys, hparams), train(keys, hparams)


def lane(tree, i):
    return jax.tree.map(lambda x: x[i], tree)


def test_training_is_finite_with_the_documented_shapes(tiny_runs):
    (state, metrics), _ = tiny_runs
    chex.assert_tree_all_finite(state.params)
    assert TINY.num_updates == 4 and TINY.num_evals == 2
    assert metrics.train.loss.shape == (4, 2, 2)  # (runs, evals, updates per eval)
    assert metrics.eval.makespan.shape == (4, 2, 1)  # (runs, evals, eval tasks)
    np.testing.assert_array_equal(state.agent_steps, [8 * 4 * 2 * 4] * 4)
    np.testing.assert_array_equal(metrics.eval.agent_steps[0], [128, 256])
    assert np.all(np.asarray(metrics.train.episodes) >= 0)
    assert np.all(np.asarray(metrics.eval.coverage) > 0)
    summary = pqn.summarize(TINY, metrics)
    assert summary["names"].tolist() == ["3x4/2"] and summary["bound"].tolist() == [6]
    assert summary["makespan"].shape == (4, 1) and summary["agent_steps"].tolist() == [256] * 4


def test_same_seed_identical_other_seed_or_hparams_differ(tiny_runs):
    first, again = tiny_runs
    assert leaves_equal(first, again)  # the same call twice
    assert leaves_equal(lane(first, 0), lane(first, 1))  # the same seed in two vmap lanes
    params = first[0].params
    assert not leaves_equal(lane(params, 0), lane(params, 2))  # another seed
    assert not leaves_equal(lane(params, 0), lane(params, 3))  # another learning rate (a leaf)


def test_sampled_tasks_crop_pooled_views_and_a_guide_prior_train():
    state, metrics = jax.jit(pqn.make_train(TINY_SAMPLED))(jax.random.key(0))
    chex.assert_tree_all_finite(state.params)
    names, tasks = pqn.eval_tasks(TINY_SAMPLED)
    assert len(names) == pqn.NUM_SAMPLED_EVAL_TASKS  # no Table 2 map fits a 4x5 canvas
    assert metrics.eval.makespan.shape == (TINY_SAMPLED.num_evals, len(names))
    # only active UAVs count: fewer agent-steps than envs x steps x slots
    assert 0 < int(state.agent_steps) < TINY_SAMPLED.num_evals * 2 * 8 * 4 * 3
    # crop+pooled views have one size on any grid: fly a map larger than the training canvas
    plan = pqn.greedy_plan(TINY_SAMPLED, state.params, env.square_params(6, 8, 3, max_steps=40))
    assert plan["positions"].shape == (plan["steps"] + 1, 3, 2) and plan["bound"] == 16
    assert 0 < plan["coverage"] <= 1


def test_greedy_plan_flies_a_map_and_returns_the_positions(tiny_runs):
    (state, _), _ = tiny_runs
    params = lane(state.params, 0)
    mask = np.ones((3, 4), bool)
    mask[1, 2] = False
    plan = pqn.greedy_plan(TINY, params, env.make_params(mask, (2, 0), 2, max_steps=30))
    positions = plan["positions"]
    assert positions.shape == (plan["steps"] + 1, 2, 2) and plan["bound"] == 5
    np.testing.assert_array_equal(positions[0], [[2, 0], [2, 0]])
    moves = np.abs(np.diff(positions, axis=0)).sum(axis=-1)
    assert np.all(moves <= 1)  # one cell per step at most (a masked policy never stays...
    assert np.all(mask[positions[..., 0], positions[..., 1]])  # ...and never enters the hole)
    visited = np.zeros_like(mask)
    visited[positions[..., 0], positions[..., 1]] = True
    assert plan["finished"] == bool(visited[mask].all())
    assert plan["steps"] == 30 or plan["finished"]


@pytest.mark.slow
def test_learning_probe_reaches_the_optimal_makespan():
    # 3x4 map, 1 UAV from (0, 0): the optimum is the bound ceil((N - 1) / k) = 11 (a snake)
    cfg = PQNConfig(
        rows=3,
        cols=4,
        num_uavs=1,
        num_envs=64,
        rollout_length=16,
        epochs=2,
        minibatches=16,
        width=128,
        total_agent_steps=64 * 16 * 100,
        eval_every=20,
        epsilon_decay_fraction=0.3,
    )
    _, metrics = jax.jit(pqn.make_train(cfg))(jax.random.key(0))
    makespan = np.asarray(metrics.eval.makespan[:, 0])
    assert bool(metrics.eval.finished[-1, 0])
    assert makespan[-1] == 11, makespan


def test_greedy_episode_by_hand_a_looping_policy_is_not_finished():
    from jaxswarm.env.tasks import TaskSpec, task_from_params
    from jaxswarm.env.views import ViewSpec

    spec, view = TaskSpec(rows=1, cols=3, max_uavs=1), ViewSpec(max_uavs=1)
    prefer = jnp.array([[3.0, 0.0, 2.0, 1.0]])  # left, else right (up/down are masked on 1x3)
    looping = task_from_params(env.make_params(np.ones((1, 3)), (0, 1), 1, max_steps=7), spec)
    ep = pqn.greedy_episode(lambda obs: prefer, view, True, looping, 9)
    assert not bool(ep.finished) and int(ep.steps) == 7  # the budget, not a makespan
    np.testing.assert_array_equal(ep.positions[:4, 0, 1], [1, 0, 1, 0])  # left, right, left
    np.testing.assert_allclose(ep.coverage, 2 / 3)
    direct = task_from_params(env.make_params(np.ones((1, 3)), (0, 0), 1, max_steps=7), spec)
    rightwards = jnp.array([[1.0, 0.0, 3.0, 2.0]])  # right, else down (masked), else left
    ep = pqn.greedy_episode(lambda obs: rightwards, view, True, direct, 9)
    assert bool(ep.finished) and int(ep.steps) == 2
    np.testing.assert_array_equal(ep.positions[:, 0, 1], [0, 1, 2] + [2] * 7)  # frozen after


def test_loop_rescue_by_hand_takes_over_only_a_repeating_flight():
    from jaxswarm.env.tasks import TaskSpec, task_from_params
    from jaxswarm.env.views import ViewSpec

    spec, view = TaskSpec(rows=1, cols=3, max_uavs=1), ViewSpec(max_uavs=1)
    prefer = jnp.array([[3.0, 0.0, 2.0, 1.0]])  # left, else right: 1, 0, 1, 0, ... forever
    looping = task_from_params(env.make_params(np.ones((1, 3)), (0, 1), 1, max_steps=7), spec)
    for run in (pqn.greedy_episode, jax.jit(pqn.greedy_episode, static_argnums=(0, 1, 2, 4, 5, 6))):
        ep = run(lambda obs: prefer, view, True, looping, 9, False, True)
        # (0, 0) is new at step 1; at step 3 the UAV is back on (0, 0) with nothing new since:
        # the flight repeats, so the heuristic heads for (0, 2), the nearest unvisited cell
        np.testing.assert_array_equal(ep.positions[:6, 0, 1], [1, 0, 1, 0, 1, 2])
        assert bool(ep.finished) and int(ep.steps) == 5 and int(ep.rescued) == 2
    direct = task_from_params(env.make_params(np.ones((1, 3)), (0, 0), 1, max_steps=7), spec)
    rightwards = jnp.array([[1.0, 0.0, 3.0, 2.0]])
    plain = pqn.greedy_episode(lambda obs: rightwards, view, True, direct, 9)
    rescued = pqn.greedy_episode(lambda obs: rightwards, view, True, direct, 9, False, True)
    chex.assert_trees_all_equal(plain, rescued)  # a flight that finishes is unchanged
    assert int(rescued.rescued) == 0


def test_loop_rescue_in_turn_with_two_uavs_finishes_what_loops():
    from jaxswarm.env.tasks import TaskSpec, task_from_params
    from jaxswarm.env.views import ViewSpec

    spec, view = TaskSpec(rows=2, cols=4, max_uavs=2), ViewSpec(max_uavs=2)
    task = task_from_params(env.make_params(np.ones((2, 4)), (0, 0), 2, max_steps=20), spec)
    # both UAVs: down, else up; never left or right, so columns 1-3 stay unvisited
    updown = jnp.tile(jnp.array([[0.0, 2.0, 0.0, 3.0]]), (2, 1))
    stuck = pqn.greedy_episode(lambda obs: updown, view, True, task, 20, True)
    assert not bool(stuck.finished) and int(stuck.rescued) == 0
    ep = pqn.greedy_episode(lambda obs: updown, view, True, task, 20, True, True)
    assert bool(ep.finished) and 0 < int(ep.rescued) < int(ep.steps) <= 20
    assert float(ep.coverage) == 1.0


# --------------------------------------------------------------------------- deciding in turn


def _unvisited_side(obs: jax.Array) -> jax.Array:
    """A hand policy on a 1 x 3 map (full view 1 x 5): Q of left/right = is that cell unvisited
    (read from the view's unvisited channel), up/down low (masked anyway)."""
    unvisited = obs[:15].reshape(1, 5, 3)[0, :, 0]
    return jnp.array([unvisited[1], -1.0, unvisited[3], -1.0])


def _corridor(uavs: int, max_steps: int = 6):
    from jaxswarm.env.tasks import TaskSpec, task_from_params

    spec = TaskSpec(rows=1, cols=3, max_uavs=uavs)
    return task_from_params(env.make_params(np.ones((1, 3)), (0, 1), uavs, max_steps), spec)


def test_deciding_in_turn_by_hand_the_second_uav_sees_the_first_ones_cell():
    from jaxswarm.env import swarm, views

    view, task = views.ViewSpec(max_uavs=2), _corridor(2)
    state = swarm.reset(task)
    allowed = pqn.allowed_team(state, task, True)
    one = jax.vmap(_unvisited_side)
    # at once: both see two unvisited sides, both take the first of the tie (left)
    at_once = pqn.greedy_actions(one(pqn.observe_team(view, state, task)), allowed)
    np.testing.assert_array_equal(at_once, [env.LEFT, env.LEFT])
    pick = lambda key, q, ok: pqn.greedy_actions(q, ok)  # noqa: E731
    obs, q, actions = jax.jit(pqn.decide_in_turn, static_argnums=(0, 1, 5))(
        one, view, state, task, allowed, pick, jax.random.key(0)
    )
    np.testing.assert_array_equal(actions, [env.LEFT, env.RIGHT])
    np.testing.assert_array_equal(q[:, [0, 2]], [[1.0, 1.0], [0.0, 1.0]])
    # slot 1's view: cell (0, 0) visited and UAV 0 on it (exactly where the step puts it)
    visited = np.array([[True, True, False]])
    expect = views.observe(
        view, task.env.visitable, visited, jnp.array([[0, 0], [0, 1]]), task.active, 1
    )
    np.testing.assert_array_equal(obs[1], expect)
    np.testing.assert_array_equal(obs[0], pqn.observe_team(view, state, task)[0])
    out = swarm.step(state, actions, task, swarm.RewardParams())
    assert bool(out.covered)  # one step, where the simultaneous choice needs two more


@pytest.mark.parametrize("sequential, steps", [(False, 3), (True, 1)])
def test_greedy_episode_in_turn_covers_the_corridor_in_one_step(sequential, steps):
    from jaxswarm.env import views

    ep = pqn.greedy_episode(
        jax.vmap(_unvisited_side), views.ViewSpec(max_uavs=2), True, _corridor(2), 6, sequential
    )
    # at once: both go left, then both right (the tie), then right again: 3 steps
    assert bool(ep.finished) and int(ep.steps) == steps, ep.positions[:4]


def test_the_cells_chosen_in_turn_are_where_the_step_moves_the_uavs():
    from jaxswarm.env import swarm, views
    from jaxswarm.env.tasks import TaskSpec, sample_task

    spec = TaskSpec(mode="sampled", rows=5, cols=6, max_uavs=3)
    view = views.ViewSpec(max_uavs=3)
    checked = 0
    for seed in range(8):
        k_task, k_act = jax.random.split(jax.random.key(seed))
        task = sample_task(k_task, spec)
        state = swarm.reset(task)
        allowed = pqn.allowed_team(state, task, False)  # invalid moves too: they stay put
        wanted = [int(a) for a in jax.random.randint(k_act, (3,), 0, 4)]
        picks = iter(wanted)
        obs, _, actions = pqn.decide_in_turn(
            lambda o: o[:4],
            view,
            state,
            task,
            allowed,
            lambda *_, p=picks: next(p),
            jax.random.key(0),
        )
        np.testing.assert_array_equal(actions, wanted)
        moved = np.asarray(swarm.step(state, actions, task, swarm.RewardParams()).state.positions)
        # the last slot's view (9 x 11, centred on its own start-of-step cell) shows every
        # earlier active slot on the cell the step moves it to
        others = np.asarray(obs[2, : 9 * 11 * 3]).reshape(9, 11, 3)[..., 2]
        here = np.asarray(state.positions[2])
        expect = np.zeros_like(others)
        for j in (0, 1):
            if bool(task.active[j]):
                expect[4 + moved[j][0] - here[0], 5 + moved[j][1] - here[1]] += 1
                checked += int(bool(task.active[2]))
        if bool(task.active[2]):
            np.testing.assert_array_equal(others, expect)
    assert checked >= 2  # some sampled tasks fly 3 UAVs


def test_training_in_turn_is_deterministic_and_differs_from_at_once(tiny_runs):
    cfg = TINY.replace(decisions="sequential")
    train = jax.jit(pqn.make_train(cfg))
    state, metrics = train(jax.random.key(0))
    again, _ = train(jax.random.key(0))
    chex.assert_tree_all_finite(state.params)
    assert leaves_equal(state.params, again.params)
    (at_once, _), _ = tiny_runs
    assert not leaves_equal(state.params, lane(at_once.params, 0))
    assert int(state.agent_steps) == 8 * 4 * 2 * 4
    plan = pqn.greedy_plan(cfg, state.params, env.square_params(3, 4, 2, max_steps=30))
    assert plan["positions"].shape == (plan["steps"] + 1, 2, 2)


@pytest.mark.parametrize("uavs,sequential", [(1, False), (3, False), (3, True)])
def test_following_the_frontier_guide_covers_a_map_with_holes(uavs, sequential):
    """The guide's greedy policy (the nearest-frontier heuristic, ``views.guide_q``) never loops:
    every move it flags shortens the path to an unvisited cell, so each UAV keeps reaching new
    cells until none is left. An unguided policy that prefers "left" loops at once."""
    from jaxswarm.env import views
    from jaxswarm.env.tasks import TaskSpec, task_from_params

    mask = np.ones((6, 7), bool)
    mask[1:4, 2] = mask[4, 4:6] = False  # a wall and a block
    params = env.make_params(mask, (5, 0), uavs, max_steps=120)
    task = task_from_params(params, TaskSpec(rows=6, cols=7, max_uavs=uavs))
    spec = views.ViewSpec(max_uavs=uavs, guide="frontier")
    ep = jax.jit(
        lambda t: pqn.greedy_episode(
            lambda obs: views.guide_q(spec, obs), spec, True, t, 120, sequential
        )
    )(task)
    assert bool(ep.finished) and float(ep.coverage) == 1.0
    bound = -(-(int(mask.sum()) - 1) // uavs)
    assert bound <= int(ep.steps) < 120
    left = jnp.array([1.0, 0.0, 0.0, 0.0])
    loop = pqn.greedy_episode(
        lambda obs: jnp.broadcast_to(left, obs.shape[:-1] + (4,)), spec, True, task, 120
    )
    assert not bool(loop.finished)


def test_a_strong_guide_prior_makes_the_untrained_network_a_nearest_frontier_policy():
    """Q = MLP + prior x flags: with a prior far above the untrained MLP's spread, every greedy
    move is one the guide flags (the MLP only breaks ties among them), so the flight cannot loop;
    without the prior, the untrained network's moves ignore the flags."""
    from jaxswarm.env import views
    from jaxswarm.env.tasks import TaskSpec, task_from_params

    mask = np.ones((5, 6), bool)
    mask[1:4, 2] = False
    task = task_from_params(
        env.make_params(mask, (4, 0), 2, max_steps=60), TaskSpec(rows=5, cols=6, max_uavs=2)
    )
    # random states: visited maps of every density, the two UAVs anywhere visitable
    keys = jax.random.split(jax.random.key(5), 64)
    cells = np.argwhere(mask)
    rng = np.random.default_rng(0)
    states = []
    for i, key in enumerate(keys):
        visited = np.asarray(jax.random.uniform(key, (5, 6)) < i / 64) & mask
        positions = cells[rng.choice(len(cells), 2)]
        visited[positions[:, 0], positions[:, 1]] = True
        states.append((visited, positions))
    for prior, follows in ((1e3, True), (0.0, False)):
        cfg = PQNConfig(
            rows=5, cols=6, num_uavs=2, max_uavs=2, guide="frontier", guide_prior=prior,
            decisions="sequential", width=16, depth=1,
        )  # fmt: skip
        spec, network = cfg.view_spec, pqn.network_of(cfg)
        params = network.init(jax.random.key(1), jnp.zeros((1, views.obs_size(spec, 5, 6))))
        agree = []
        for visited, positions in states:
            obs = views.observe(spec, mask, visited, positions, np.ones(2, bool), 0)
            flags = np.asarray(views.guide_q(spec, obs))
            if flags.any():
                agree.append(flags[int(jnp.argmax(network.apply(params, obs)))] == 1)
        assert len(agree) > 40 and all(agree) == follows
        ep = pqn.greedy_episode(
            lambda o, p=params, n=network: n.apply(p, o), spec, True, task, 60, True
        )
        if follows:
            assert bool(ep.finished) and int(ep.steps) < 60


@pytest.mark.parametrize("uavs", [1, 2])
def test_a_strong_heuristic_prior_makes_the_untrained_network_the_heuristic(uavs):
    """``QMLP.prior_moves = "heuristic"``: the prior raises only the first flagged move, so with a
    prior far above the untrained MLP's spread the network's greedy flight is the
    nearest-frontier heuristic's (``pqn.frontier_episode``) step for step, tie-breaks included;
    with "flagged" the MLP breaks the ties, and the same network flies another path;
    "heuristic-alone" (the config's network, ``pqn.network_of``) flies the heuristic's path with
    1 UAV and the flagged prior's with 2."""
    from jaxswarm.agents.pqn.qnets import QMLP
    from jaxswarm.env import views
    from jaxswarm.env.tasks import TaskSpec, task_from_params

    mask = np.ones((6, 7), bool)  # non-square, a hole and a notch
    mask[1:4, 3] = False
    mask[5, 5:] = False
    task = task_from_params(
        env.make_params(mask, (5, 0), uavs, max_steps=80), TaskSpec(rows=6, cols=7, max_uavs=2)
    )
    heuristic = pqn.frontier_episode(task, 80)
    assert bool(heuristic.finished)
    paths = {}
    cfg = PQNConfig(
        rows=6, cols=7, num_uavs=uavs, max_uavs=2, guide="frontier", guide_prior=1e3,
        decisions="sequential", width=16, depth=1,
    )  # fmt: skip
    spec = cfg.view_spec
    assert pqn.network_of(cfg) == QMLP(16, 1, 1e3, spec, "heuristic-alone")
    for moves in ("heuristic", "flagged", "heuristic-alone"):
        network = QMLP(16, 1, 1e3, spec, moves)
        params = network.init(jax.random.key(1), jnp.zeros((1, views.obs_size(spec, 6, 7))))
        ep = jax.jit(
            lambda t, p=params, n=network, spec=spec: pqn.greedy_episode(
                lambda o: n.apply(p, o), spec, True, t, 80, True
            )
        )(task)
        assert bool(ep.finished)
        paths[moves] = np.asarray(ep.positions)[: int(ep.steps) + 1]
    # on the last step a UAV whose cells the others have just taken has no flagged move: the
    # heuristic takes its first allowed move, the network its MLP's (neither changes the flight's
    # makespan or coverage), so with 2 UAVs the flights agree up to that move
    expected = np.asarray(heuristic.positions)[: int(heuristic.steps) + 1]
    assert paths["heuristic"].shape == expected.shape
    if uavs == 1:
        np.testing.assert_array_equal(paths["heuristic"], expected)
    else:
        np.testing.assert_array_equal(paths["heuristic"][:-1], expected[:-1])
    assert paths["flagged"].shape != paths["heuristic"].shape or not np.array_equal(
        paths["flagged"], paths["heuristic"]
    )
    np.testing.assert_array_equal(
        paths["heuristic-alone"], paths["heuristic" if uavs == 1 else "flagged"]
    )


def test_team_value_mixer_trains_and_with_one_uav_is_the_per_uav_learner():
    # one UAV: one stream per env is one stream per slot, so the same numbers to rounding
    one = TINY.replace(num_uavs=1, max_uavs=1)
    state, _ = jax.jit(pqn.make_train(one))(jax.random.key(0))
    summed, _ = jax.jit(pqn.make_train(one.replace(mixer="sum")))(jax.random.key(0))
    chex.assert_trees_all_close(state.params, summed.params, rtol=1e-4, atol=1e-5)
    # sampled tasks (inactive slots), in turn: finite, deterministic, and not the per-UAV learner
    cfg = TINY_SAMPLED.replace(decisions="sequential", mixer="sum")
    train = jax.jit(pqn.make_train(cfg))
    state, metrics = train(jax.random.key(0))
    again, _ = train(jax.random.key(0))
    per_uav, _ = jax.jit(pqn.make_train(cfg.replace(mixer="none")))(jax.random.key(0))
    chex.assert_tree_all_finite(state.params)
    assert leaves_equal(state.params, again.params)
    assert not leaves_equal(state.params, per_uav.params)
    assert np.all(np.isfinite(np.asarray(metrics.train.loss)))


# --------------------------------------------------------------------------- keep = "best"


def test_selection_score_and_keep_better_by_hand():
    # two tasks: 6 steps against a bound of 6 (ratio 1), and one not finished, whose 20 steps
    # (its budget) against a bound of 5 count 4
    unfinished, ratio = pqn.selection_score(
        jnp.array([6, 20]), jnp.array([True, False]), jnp.array([6, 5])
    )
    assert int(unfinished) == 1 and float(ratio) == 2.5
    # a bound of 0 (a one-cell map) counts as 1
    assert float(pqn.selection_score(jnp.array([3]), jnp.array([True]), jnp.array([0]))[1]) == 3

    def net(value, unfinished, ratio, index):
        return pqn.KeptNet(
            {"w": jnp.full((2,), value)},
            jnp.int32(unfinished),
            jnp.float32(ratio),
            jnp.int32(index),
        )

    best = net(1.0, 1, 1.5, 0)
    assert int(pqn.keep_better(best, net(2.0, 0, 9.0, 1)).eval) == 1  # fewer unfinished wins
    assert int(pqn.keep_better(best, net(2.0, 2, 1.0, 1)).eval) == 0  # more unfinished loses
    assert int(pqn.keep_better(best, net(2.0, 1, 1.6, 1)).eval) == 0  # a larger ratio loses
    tie = pqn.keep_better(best, net(2.0, 1, 1.5, 1))  # a tie: the later network
    assert int(tie.eval) == 1
    np.testing.assert_array_equal(tie.params["w"], [2.0, 2.0])


@pytest.mark.parametrize("jit", [True, False])
def test_keep_best_keeps_the_best_evaluated_network_and_learns_the_same(jit):
    # sampled tasks (several eval tasks), 4 evaluations, played one block per call as the
    # runner does; the kept network is the recorded one of the best-scoring evaluation
    cfg = TINY_SAMPLED.replace(total_agent_steps=TINY_SAMPLED.total_agent_steps * 2, eval_every=1)
    assert cfg.num_evals >= 4
    init, run = pqn.make_stages(cfg.replace(keep="best"))
    wrap = jax.jit if jit else (lambda f: f)
    init, run = wrap(init), wrap(run)
    runner = init(jax.random.key(3))
    assert isinstance(runner, pqn.BestRunner) and int(runner.best.eval) == -1
    _, tasks = pqn.eval_tasks(cfg)
    bounds = jax.vmap(pqn.counting_bound)(tasks)
    params, scores = [], []
    for block in range(cfg.num_evals):
        runner, metrics = run(runner, jnp.array([block], jnp.int32))
        params.append(runner.train.params)
        ev = jax.tree.map(lambda x: x[0], metrics.eval)
        unfinished, ratio = pqn.selection_score(ev.makespan, ev.finished, bounds)
        scores.append((int(unfinished), float(ratio), -block))
    expected = scores.index(min(scores))
    assert int(runner.best.eval) == expected
    assert (int(runner.best.unfinished), float(runner.best.ratio)) == scores[expected][:2]
    assert leaves_equal(runner.best.params, params[expected])
    if not jit:  # the replay below runs jitted only: played eagerly it doubles a 4-minute test
        return
    # keeping changes nothing in the learning: keep = "last" ends with the same state, bit for bit
    last_init, last_run = pqn.make_stages(cfg)
    last = wrap(last_init)(jax.random.key(3))
    assert not isinstance(last, pqn.BestRunner)
    for block in range(cfg.num_evals):
        last, _ = wrap(last_run)(last, jnp.array([block], jnp.int32))
    assert leaves_equal(last.train, runner.train)
