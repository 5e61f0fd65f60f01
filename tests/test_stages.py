"""The training loop's pieces one by one, jitted and not (``chex.all_variants``): a UAV's turn
with a network whose choice is known, every UAV's turn against the unbatched one, the episode's
end on a hand-built state, one training step, and the keys the environment gets."""

from __future__ import annotations

from functools import partial

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm.agents.paper import replay as rb
from jaxswarm.agents.paper.nets import init_params
from jaxswarm.agents.paper.paper import hparams_from_config, make_optimizer
from jaxswarm.agents.paper.train import (
    ENV_STREAM,
    all_turns,
    end_episode,
    init_state,
    make_stages,
    square_params_of,
    train_step,
    uav_turn,
)
from jaxswarm.agents.rollout import make_greedy_episode
from jaxswarm.config import TrainConfig
from jaxswarm.env import env

# 2x3 (non-square), 2 UAVs from (0, 0); small net and memory: every piece compiles in seconds
CFG = TrainConfig(rows=2, cols=3, num_uavs=2, episodes=3, max_steps=7, hidden=8, memory_size=5)
TASK = square_params_of(CFG)
HP = hparams_from_config(CFG, TASK)
BUDGET = 7
# chex.all_variants but ``without_device``, which hands the pieces NumPy arrays (no ``.at``);
# ``with_pmap`` runs where there is more than one device
ALL_VARIANTS = chex.variants(with_jit=True, without_jit=True, with_device=True, with_pmap=True)
JIT_AND_EAGER = chex.variants(with_jit=True, without_jit=True)


def always(action: int, cfg: TrainConfig = CFG) -> dict:
    """A network whose greedy choice is ``action`` whatever it sees (zero output kernel)."""
    net = init_params(jax.random.key(0), cfg.rows * cfg.cols * cfg.num_channels, 8, cfg.head)
    out = {"kernel": jnp.zeros_like(net["params"]["out"]["kernel"]), "bias": jnp.eye(4)[action]}
    return {"params": {**net["params"], "out": out}}


def fresh(cfg: TrainConfig = CFG, key=None):
    key = jax.random.key(0) if key is None else key
    return init_state(key, hparams_from_config(cfg, TASK), TASK, cfg, BUDGET)


class UavTurnTest(chex.TestCase):
    @JIT_AND_EAGER
    def test_a_greedy_move_right_is_judged_stored_and_learned_from(self):
        ts = fresh()
        own = jax.tree.map(lambda leaf: leaf[0], ts.memory)
        net = always(env.RIGHT)
        opt_state = make_optimizer(CFG).init(net)
        turn = self.variant(partial(uav_turn, cfg=CFG))
        unvisited = env.num_unvisited(ts.env_state.visited, TASK)  # 5 of 6 (start visited)
        frozen = ts.env_state
        args = (net, opt_state, own, 0, jax.random.key(1), frozen, None, frozen.visited, unvisited)
        t, covered = turn(*args, 0.0, HP, TASK)
        assert bool(covered[0, 1]) and int(covered.sum()) == 2  # the start and its new cell
        assert int(t.action) == env.RIGHT and not bool(t.bad)
        np.testing.assert_array_equal(t.memory.size, 1)
        np.testing.assert_array_equal(t.memory.action[0], env.RIGHT)
        expected = env.NEW_CELL_REWARD * (1 + 3 / 5)  # new cell, U = 5 at the start of the step
        np.testing.assert_allclose(t.memory.reward[0], expected, rtol=1e-6)
        assert not bool(t.memory.terminal[0])
        # the next input shows the UAV at (0, 1), cell (0, 1) visited; channels last
        maps = np.asarray(t.memory.next_obs[0]).reshape(2, 3, CFG.num_channels)
        assert maps[0, 1, 0] and maps[0, 1, 1] and maps[0, 0, 1]  # the other UAV still at (0, 0)
        assert np.isfinite(float(t.loss)) and float(t.loss) > 0
        changed = jax.tree.map(lambda a, b: bool(jnp.any(a != b)), t.net, net)
        assert all(jax.tree.leaves(changed))
        # the learning rate is a traced leaf: at 0 the fit moves nothing (RMSprop still decays nu)
        still, _ = turn(*args, 0.0, HP.replace(learning_rate=jnp.float32(0.0)), TASK)
        chex.assert_trees_all_equal(still.net, net)
        chex.assert_trees_all_equal(still.memory, t.memory)

    @JIT_AND_EAGER
    def test_a_move_off_the_grid_gets_the_invalid_reward(self):
        ts = fresh()
        own = jax.tree.map(lambda leaf: leaf[1], ts.memory)
        net = always(env.UP)
        turn = self.variant(partial(uav_turn, cfg=CFG))
        unvisited = env.num_unvisited(ts.env_state.visited, TASK)
        hp = HP.replace(invalid_reward=jnp.float32(-7.0))  # rewards are leaves too
        frozen = ts.env_state
        args = (net, make_optimizer(CFG).init(net), own, 1, jax.random.key(2), frozen, None)
        t, _ = turn(*args, frozen.visited, unvisited, 0.0, hp, hp.with_rewards(TASK))
        assert int(t.action) == env.UP
        np.testing.assert_allclose(t.memory.reward[0], -7.0)


class AllTurnsTest(chex.TestCase):
    @JIT_AND_EAGER
    def test_per_uav_turns_are_the_unbatched_turns_of_each_uav(self):
        cfg = CFG.replace(controller="per-uav")
        ts = fresh(cfg)
        key = jax.random.key(3)
        got = self.variant(partial(all_turns, cfg=cfg))(ts, key, TASK)
        unvisited = env.num_unvisited(ts.env_state.visited, TASK)
        for uav, uav_key in enumerate(jax.random.split(key, 2)):

            def pick(tree, uav=uav):
                return jax.tree.map(lambda leaf: leaf[uav], tree)

            # one step from the start cannot cover the map: the covered cells change nothing
            one, _ = uav_turn(
                pick(ts.net),
                pick(ts.opt_state),
                pick(ts.memory),
                uav,
                uav_key,
                ts.env_state,
                None,
                ts.env_state.visited,
                unvisited,
                ts.epsilon,
                ts.hparams,
                TASK,
                cfg,
            )
            # the vmapped matmuls may sum in another order: float32 rounding, not a bug
            chex.assert_trees_all_close(pick(got), one, rtol=1e-5, atol=1e-6)

    @JIT_AND_EAGER
    def test_a_global_network_is_updated_by_each_uav_in_turn(self):
        ts = fresh()
        got = self.variant(partial(all_turns, cfg=CFG))(ts, jax.random.key(4), TASK)
        chex.assert_shape((got.action, got.loss, got.bad), (2,))
        np.testing.assert_array_equal(got.memory.size, [1, 1])  # each UAV's own memory
        kernel = got.net["params"]["hidden"]["kernel"]
        chex.assert_shape(kernel, ts.net["params"]["hidden"]["kernel"].shape)


def finished(ts, steps: int, covered: bool):
    """``ts`` with a hand-made last state of an episode: ``steps`` played, all or 4 cells."""
    visited = np.ones((2, 3), bool)
    if not covered:
        visited[1, 1:] = False
    s = ts.env_state.replace(
        visited=jnp.asarray(visited),
        positions=jnp.asarray([[0, 2], [1, 0]], jnp.int32),
        step_count=jnp.asarray(steps, jnp.int32),
        revisits=jnp.asarray([1, 2], jnp.int32),
        valid_actions=jnp.asarray([3, 2], jnp.int32),
        total_actions=jnp.asarray([steps, steps], jnp.int32),
    )
    return ts.replace(
        env_state=s,
        ep_reward=jnp.asarray([10.0, 20.0]),
        ep_loss=jnp.asarray(2.5),
        steps_played=jnp.asarray(steps, jnp.int32),
    )


class EndEpisodeTest(chex.TestCase):
    @ALL_VARIANTS
    def test_bookkeeping_of_a_solved_episode(self):
        ts = finished(fresh(), steps=5, covered=True)
        end = self.variant(partial(end_episode, cfg=CFG))
        new = end(ts, jnp.asarray(True), jnp.asarray(True), jax.random.key(5), TASK)
        m = new.metrics
        assert bool(m.solved[0]) and int(m.steps[0]) == 5 and int(m.visited[0]) == 6
        np.testing.assert_array_equal(m.valid_actions[0], [3, 2])
        np.testing.assert_array_equal(m.total_actions[0], [5, 5])
        np.testing.assert_array_equal(m.revisits[0], [1, 2])
        np.testing.assert_array_equal(m.reward[0], [10.0, 20.0])
        np.testing.assert_allclose(m.loss[0], 2.5 / 5)
        np.testing.assert_array_equal(m.epsilon[0], np.float32(CFG.epsilon_start))
        np.testing.assert_array_equal(m.steps[1:], 0)  # later episodes untouched
        assert int(new.episode) == 1
        decayed = np.maximum(
            np.float32(CFG.epsilon_min), np.float32(CFG.epsilon_start) * np.float32(0.5)
        )
        again = end(
            ts.replace(hparams=ts.hparams.replace(epsilon_decay=jnp.float32(0.5))),
            jnp.asarray(True),
            jnp.asarray(True),
            jax.random.key(5),
            TASK,
        )
        np.testing.assert_array_equal(again.epsilon, decayed)  # the decay is the state's leaf
        # a fresh episode; the best path is the buffer just written
        _, start = env.reset(None, TASK)
        chex.assert_trees_all_equal(new.env_state, start)
        np.testing.assert_array_equal(new.ep_reward, [0.0, 0.0])
        assert float(new.ep_loss) == 0.0 and int(new.path_slot) == 1
        assert int(new.best_episode) == 0 and int(new.best_score) == 1_000_000 - 5
        chex.assert_trees_all_equal(new.net, ts.net)  # the paper keeps its network

    @ALL_VARIANTS
    def test_not_done_is_a_no_op(self):
        ts = finished(fresh(), steps=3, covered=False)
        end = self.variant(partial(end_episode, cfg=CFG))
        same = end(ts, jnp.asarray(False), jnp.asarray(False), jax.random.key(6), TASK)
        chex.assert_trees_all_equal(same, ts)

    @JIT_AND_EAGER
    def test_an_unsolved_worse_episode_keeps_the_best_and_the_published_code_resets(self):
        cfg = CFG.replace(reset_global_net_each_episode=True, persist_revisit_counter=True)
        ts = finished(fresh(cfg), steps=7, covered=False)
        ts = ts.replace(best_score=jnp.asarray(5), best_episode=jnp.asarray(0))
        ts = ts.replace(episode=jnp.asarray(1))
        end = self.variant(partial(end_episode, cfg=cfg))
        new = end(ts, jnp.asarray(True), jnp.asarray(False), jax.random.key(7), TASK)
        m = new.metrics
        assert not bool(m.solved[1]) and int(m.visited[1]) == 4 and int(m.steps[1]) == 7
        assert int(new.best_episode) == 0 and int(new.best_score) == 5  # 4 cells < 5
        assert int(new.path_slot) == 0  # the current buffer is written over next
        np.testing.assert_array_equal(new.env_state.revisits, [1, 2])  # defect 7
        old, now = ts.net["params"]["out"]["kernel"], new.net["params"]["out"]["kernel"]
        assert not np.allclose(now, old)  # defect 6: a new network


class TrainStepTest(chex.TestCase):
    @JIT_AND_EAGER
    def test_one_step_moves_the_uavs_and_books_it(self):
        ts = fresh()
        new = self.variant(partial(train_step, cfg=CFG))(ts, TASK)
        assert int(new.steps_played) == 1 and int(new.env_state.step_count) == 1
        np.testing.assert_array_equal(new.env_state.total_actions, [1, 1])
        np.testing.assert_array_equal(new.paths[0, 1], new.env_state.positions)
        visited = int(jnp.sum(new.env_state.visited))
        assert int(new.metrics.curve[0, 0]) == visited
        np.testing.assert_array_equal(new.memory.size, [1, 1])
        assert not np.array_equal(jax.random.key_data(new.key), jax.random.key_data(ts.key))


def test_env_keys_are_a_stream_of_their_own():
    key = jax.random.key(11)
    tagged = np.asarray(jax.random.key_data(jax.random.fold_in(key, ENV_STREAM)))
    for n in (2, 3, 64):
        for split in np.asarray(jax.random.key_data(jax.random.split(key, n))):
            assert not np.array_equal(split, tagged)


def test_the_task_is_the_one_source_of_the_step_budget():
    with pytest.raises(ValueError, match="max_steps = 12 but the config says 7"):
        make_stages(CFG, env.square_params(2, 3, 2, 12))
    with pytest.raises(ValueError, match="max_steps = 12 but the config says 7"):
        make_greedy_episode(CFG, env.square_params(2, 3, 2, 12))
    # without max_steps in the config the task's budget sizes the buffers
    init, _ = make_stages(CFG.replace(max_steps=None), env.square_params(2, 3, 2, 12))
    state = jax.eval_shape(init, jax.random.key(0))
    assert state.metrics.curve.shape == (CFG.episodes, 12)
    assert state.paths.shape == (2, 13, 2, 2)


def test_init_stores_the_given_hparams_and_defaults_to_the_config():
    init, _ = make_stages(CFG, TASK)
    default = init(jax.random.key(0))
    assert default.hparams is None  # the config's values, compiled in as constants
    assert float(default.epsilon) == float(HP.epsilon_start)
    hp = HP.replace(epsilon_start=jnp.float32(0.25))
    ts = init(jax.random.key(0), hp)
    assert float(ts.epsilon) == 0.25 and float(ts.hparams.epsilon_start) == 0.25
    assert isinstance(ts.memory, rb.Replay)


@pytest.mark.parametrize("controller", ["per-uav", "global"])
@pytest.mark.parametrize("stop", [False, True])
def test_uavs_that_cover_the_map_together_both_store_terminal_transitions(controller, stop):
    """1x3, three UAVs at the middle: UAV 0 takes the left cell, UAV 1 the right one, in the
    same step. Both transitions are terminal (each UAV's own map alone is not covered). With
    ``stop_at_coverage`` UAV 2, whose turn comes after the map was covered, does not act."""
    cfg = TrainConfig(
        rows=1, cols=3, num_uavs=3, episodes=2, max_steps=5, hidden=8, memory_size=4
    ).replace(controller=controller, stop_at_coverage=stop)
    task = env.make_params(np.ones((1, 3), bool), (0, 1), 3, 5)
    init, _ = make_stages(cfg, task)
    ts = init(jax.random.key(0))
    step = jax.jit(partial(train_step, task=task, cfg=cfg))
    after = step(ts, scripted=jnp.asarray([env.LEFT, env.RIGHT, env.UP], jnp.int32))
    np.testing.assert_array_equal(after.memory.size, [1, 1, 0 if stop else 1])
    np.testing.assert_array_equal(after.memory.terminal[:2, 0], [True, True])
    if not stop:
        assert bool(after.memory.terminal[2, 0])  # it acted in the step that covered the map
    m = jax.tree.map(np.asarray, after.metrics)
    assert m.solved[0] and m.steps[0] == 1  # the episode ended after one step
    np.testing.assert_array_equal(m.total_actions[0], [1, 1, 0 if stop else 1])
    assert int(after.episode) == 1
