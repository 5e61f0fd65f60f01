"""The training loop: ``make_train(cfg, env_params) -> train(key, hparams) -> (state, metrics)``.

The whole run is one ``lax.while_loop`` over simultaneous steps. Episodes are not a loop of their
own: when an episode ends the loop resets the environment in place and moves to the next, so a
seed whose episodes end early starts its next episode at once instead of idling until the slowest
seed of a vmapped batch finishes the same episode. The host may cut the loop into chunks of a
fixed number of steps (``run(state, until_episode, max_steps)``) for progress and checkpoints;
that never makes a seed wait, so under ``vmap`` only the tail of the run, after the first seeds
have played all their episodes, is spent on finished seeds.

One simultaneous step (``train_step``), for each UAV in turn (the published code's order,
``uav_turn``): build its input from the start-of-step maps, act epsilon-greedily, judge its move
against the start-of-step state, push the transition (its own move only; the other UAVs still at
their old cells) into its own memory, and fit its network. With one global network the UAVs
update it one after another (``lax.scan``); with one network per UAV the turns are independent
and run vmapped (``all_turns``). Then the environment steps and, where the episode ended,
``end_episode`` books it and resets.

Static and traced: ``cfg`` (sizes, switches) is static and hashable; the task (``env_params``)
is a pytree argument of every stage; the numeric hyperparameters (``PaperHParams``) live in the
state, so ``jax.vmap(train)(keys, hparams)`` sweeps them in one compilation. The step budget is
the task's ``max_steps``: read on the host at make time for the static buffer lengths.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial

import jax
import jax.numpy as jnp
import optax
from flax import struct

from jaxswarm.agents.paper import fit_kernel
from jaxswarm.agents.paper import replay as rb
from jaxswarm.agents.paper.config import TrainConfig
from jaxswarm.agents.paper.nets import init_params
from jaxswarm.agents.paper.paper import (
    PaperHParams,
    allowed_actions,
    fit,
    hparams_from_config,
    make_optimizer,
    next_drone_map,
    observe,
    own_drone_map,
    q_values,
    select_action,
    task_step_budget,
    visited_channel,
)
from jaxswarm.env import env

# ``env.step`` and ``env.reset`` ignore their keys (transitions and starts are deterministic).
# They get keys of their own, ``fold_in(key, ENV_STREAM)``, so that no key is used twice. The tag
# is far above any index ``jax.random.split`` gives (with threefry_partitionable, ``split(key,
# n)[i] == fold_in(key, i)``), and the splits of the learner are those of before: results are
# bit-identical to the runs recorded before the keys were separated.
ENV_STREAM = 0x656E76  # "env"
# The published code's new global network each episode (``reset_global_net_each_episode``).
NET_STREAM = 1


@struct.dataclass
class EpisodeMetrics:
    """Per episode (leading axis ``episodes``); vmapped runs add a leading seed axis."""

    solved: jax.Array  # (E,) bool: every visitable cell visited within the budget
    steps: jax.Array  # (E,) int32: simultaneous steps taken (the makespan when solved)
    visited: jax.Array  # (E,) int32: visitable cells visited at the end
    valid_actions: jax.Array  # (E, k) int32: VA, actions that found a new cell
    total_actions: jax.Array  # (E, k) int32: TA
    revisits: jax.Array  # (E, k) int32: revisit counter at the end of the episode
    reward: jax.Array  # (E, k) float32: summed reward per UAV
    epsilon: jax.Array  # (E,) float32: exploration rate during the episode
    loss: jax.Array  # (E,) float32: mean training loss over the episode's updates
    nonfinite: jax.Array  # (E,) bool: a parameter or Q-value became NaN/inf
    curve: jax.Array  # (E, T) int32: visited cells after each step (valid for t < steps)


@struct.dataclass
class TrainState:
    net: dict  # global: one network; per-uav: leaves with a leading (num_uavs,) axis
    opt_state: optax.OptState
    memory: rb.Replay  # leaves with a leading (num_uavs,) axis
    env_state: env.EnvState
    # () float32 leaves: gamma, learning rate, epsilon schedule, rewards. None: the config's
    # values, compiled in as constants; a sweep passes them as leaves. (As leaves under a vmap
    # over seeds they are batched per seed: jaxswarm-bench --quick's 64-seed vmap case ran at
    # 0.84-0.93x the constants' speed in 3 interleaved pairs on a 2-core CPU.)
    hparams: PaperHParams | None
    # (rows, cols) bool: the published code's position map (``positions_channel="trail"``, the
    # OR of the UAVs' own copies, see ``paper.own_drone_map``); None with current positions
    drone_map: jax.Array | None
    episode: jax.Array  # () int32: the episode being played (== episodes when finished)
    epsilon: jax.Array  # () float32
    key: jax.Array
    ep_reward: jax.Array  # (k,) float32, running sums of the current episode
    ep_loss: jax.Array  # () float32
    ep_bad: jax.Array  # () bool
    paths: jax.Array  # (2, T + 1, k, 2) int32: the current and the best episode, step by step
    path_slot: jax.Array  # () int32: which of ``paths`` the current episode writes
    best_episode: jax.Array  # () int32, -1 before the first episode ends
    best_score: jax.Array  # () int32: solved -> 10^6 - steps, else visited cells
    steps_played: jax.Array  # () int32: simultaneous steps played over all episodes
    metrics: EpisodeMetrics

    @property
    def best_path(self) -> jax.Array:
        """``(..., T + 1, k, 2)`` cells of the best episode (rows past its steps are stale)."""
        best = 1 - self.path_slot  # the slot the current episode does not write
        if best.ndim == 0:
            return self.paths[best]
        return jnp.take_along_axis(self.paths, best[:, None, None, None, None], axis=1)[:, 0]


class Decision(struct.PyTreeNode):
    """One UAV's choice against the start-of-step state (``decide``), before it learns."""

    obs: jax.Array  # (obs_dim,) bool: its input
    action: jax.Array  # () int32
    move: env.Move  # the move as env.step judges it
    next_obs: jax.Array  # (obs_dim,) bool: its own "maps after" (the others not moved yet)
    drone_map: jax.Array | None  # (rows, cols) its own copy of the position map (trail only)
    bad: jax.Array  # () bool: a Q-value was NaN/inf


class Turn(struct.PyTreeNode):
    """One UAV's turn (``uav_turn``); ``all_turns`` gives the leaves per UAV ``(k, ...)``."""

    net: dict
    opt_state: optax.OptState
    memory: rb.Replay  # the UAV's own memory (``all_turns``: all of them)
    action: jax.Array  # () int32
    loss: jax.Array  # () float32: the fit's last batch loss
    bad: jax.Array  # () bool: a Q-value or the loss was NaN/inf
    acted: jax.Array  # () bool: False where the map was covered before its turn (stop_at_coverage)
    drone_map: jax.Array | None  # its own copy of the position map after its move (trail only)


def agent_steps(metrics: EpisodeMetrics) -> jax.Array:
    """Agent-steps (one UAV action and its network update) actually played."""
    return jnp.sum(metrics.total_actions)


def init_nets(key: jax.Array, task: env.EnvParams, cfg: TrainConfig) -> tuple[dict, optax.OptState]:
    """Fresh network(s) and RMSprop state: one, or ``num_uavs`` from the split of ``key``."""
    obs_dim = task.rows * task.cols * cfg.num_channels
    optimizer = make_optimizer(cfg)  # the state does not depend on the learning rate
    if cfg.controller == "per-uav":
        keys = jax.random.split(key, task.num_uavs)
        net = jax.vmap(lambda key: init_params(key, obs_dim, cfg.hidden, cfg.head))(keys)
        return net, jax.vmap(optimizer.init)(net)
    net = init_params(key, obs_dim, cfg.hidden, cfg.head)
    return net, optimizer.init(net)


def empty_metrics(episodes: int, num_uavs: int, budget: int) -> EpisodeMetrics:
    e, k = episodes, num_uavs
    return EpisodeMetrics(
        solved=jnp.zeros((e,), bool),
        steps=jnp.zeros((e,), jnp.int32),
        visited=jnp.zeros((e,), jnp.int32),
        valid_actions=jnp.zeros((e, k), jnp.int32),
        total_actions=jnp.zeros((e, k), jnp.int32),
        revisits=jnp.zeros((e, k), jnp.int32),
        reward=jnp.zeros((e, k), jnp.float32),
        epsilon=jnp.zeros((e,), jnp.float32),
        loss=jnp.zeros((e,), jnp.float32),
        nonfinite=jnp.zeros((e,), bool),
        curve=jnp.zeros((e, budget), jnp.int32),
    )


def init_state(
    key: jax.Array,
    hparams: PaperHParams | None,
    task: env.EnvParams,
    cfg: TrainConfig,
    budget: int,
) -> TrainState:
    """The state before the first step: ``budget`` (static) sizes the paths and curves;
    ``hparams`` None: the config's, as compile-time constants."""
    start = hparams_from_config(cfg, task) if hparams is None else hparams
    k = task.num_uavs
    net_key, loop_key = jax.random.split(key)
    net, opt_state = init_nets(net_key, task, cfg)
    obs_dim = task.rows * task.cols * cfg.num_channels
    memory = jax.tree.map(
        lambda leaf: jnp.broadcast_to(leaf, (k, *leaf.shape)), rb.init(cfg.memory_size, obs_dim)
    )
    _, env_state = env.reset(jax.random.fold_in(key, ENV_STREAM), task)
    return TrainState(
        net=net,
        opt_state=opt_state,
        memory=memory,
        env_state=env_state,
        hparams=hparams,
        drone_map=start_drone_map(task, cfg),
        episode=jnp.zeros((), jnp.int32),
        epsilon=jnp.asarray(start.epsilon_start, jnp.float32),
        key=loop_key,
        ep_reward=jnp.zeros((k,), jnp.float32),
        ep_loss=jnp.zeros((), jnp.float32),
        ep_bad=jnp.zeros((), bool),
        paths=jnp.broadcast_to(task.start, (2, budget + 1, k, 2)),
        path_slot=jnp.zeros((), jnp.int32),
        best_episode=jnp.full((), -1, jnp.int32),
        best_score=jnp.full((), -1, jnp.int32),
        steps_played=jnp.zeros((), jnp.int32),
        metrics=empty_metrics(cfg.episodes, k, budget),
    )


def start_drone_map(task: env.EnvParams, cfg: TrainConfig) -> jax.Array | None:
    """The published code's position map at the start of an episode (None unless trail)."""
    if cfg.positions_channel != "trail":
        return None
    return env.occupancy(task.start, task.visitable)


def decide(
    net: dict,
    uav: jax.Array,
    key: jax.Array,
    frozen: env.EnvState,
    drone_map: jax.Array | None,
    unvisited: jax.Array,
    epsilon: jax.Array,
    task: env.EnvParams,
    cfg: TrainConfig,
    scripted: jax.Array | None = None,
) -> Decision:
    """UAV ``uav`` builds its input from the start-of-step state ``frozen`` (and the frozen
    ``drone_map`` with trail positions), acts epsilon-greedily, and judges its move against that
    same state (``unvisited``: its ``U``). Its "maps after" are its own: the frozen visited map
    plus its own new cell, and its own position map (the others at their old cells).
    ``scripted`` () int32: play this action instead of the policy's (a scripted flight)."""
    position = frozen.positions[uav]
    seen = visited_channel(frozen.visited, frozen.step_count, task, cfg)
    here = env.occupancy(frozen.positions, frozen.visited) if drone_map is None else drone_map
    obs = observe(seen, here, position, task, cfg)
    q = q_values(net, obs.astype(jnp.float32), cfg)
    allowed = allowed_actions(position, task) if cfg.mask_invalid else None
    action = select_action(key, q, epsilon, allowed)
    if scripted is not None:
        action = jnp.asarray(scripted, jnp.int32)
    move = env.judge_move(frozen.visited, position, action, frozen.revisits[uav], unvisited, task)
    seen_after = seen.at[move.position[0], move.position[1]].set(True)
    if drone_map is None:
        own_map = None
        here_after = env.occupancy(frozen.positions.at[uav].set(move.position), frozen.visited)
    else:
        own_map = own_drone_map(drone_map, position, move.position, move.allowed)
        here_after = own_map
    next_obs = observe(seen_after, here_after, move.position, task, cfg)
    return Decision(obs, action, move, next_obs, own_map, ~jnp.all(jnp.isfinite(q)))


def learn(
    net: dict,
    opt_state: optax.OptState,
    memory: rb.Replay,
    key: jax.Array,
    decision: Decision,
    terminal: jax.Array,
    hparams: PaperHParams,
    cfg: TrainConfig,
) -> tuple[dict, optax.OptState, rb.Replay, jax.Array]:
    """Push the UAV's transition into its own ``memory`` and fit ``net`` on that memory."""
    d = decision
    memory = rb.push(memory, d.obs, d.action, d.move.reward, d.next_obs, terminal)
    net, opt_state, loss = fit(net, opt_state, memory, key, cfg, hparams)
    return net, opt_state, memory, loss


def uav_turn(
    net: dict,
    opt_state: optax.OptState,
    memory: rb.Replay,
    uav: jax.Array,
    key: jax.Array,
    frozen: env.EnvState,
    drone_map: jax.Array | None,
    covered: jax.Array,
    unvisited: jax.Array,
    epsilon: jax.Array,
    hparams: PaperHParams,
    task: env.EnvParams,
    cfg: TrainConfig,
    scripted: jax.Array | None = None,
) -> tuple[Turn, jax.Array]:
    """UAV ``uav``'s whole turn, one after another (the global network): decide, then learn.

    ``covered`` (rows, cols) are the cells visited so far in this step: the frozen map plus the
    moves of the UAVs before it. Its transition is terminal when its move leaves no visitable
    cell uncovered (``train_step`` marks the others of a final step afterwards); with
    ``stop_at_coverage`` a UAV whose turn comes after the map was covered does not act, store
    or learn. Returns the turn and ``covered`` with its own move added.
    """
    act_key, fit_key = jax.random.split(key)
    d = decide(net, uav, act_key, frozen, drone_map, unvisited, epsilon, task, cfg, scripted)
    acted = ~(cfg.stop_at_coverage & (env.num_unvisited(covered, task) == 0))
    covered = covered.at[d.move.position[0], d.move.position[1]].set(True)
    terminal = env.num_unvisited(covered, task) == 0
    new = learn(net, opt_state, memory, fit_key, d, terminal, hparams, cfg)
    if cfg.stop_at_coverage:
        new = keep_where(acted, new, (net, opt_state, memory, jnp.zeros(())))
    net, opt_state, memory, loss = new
    bad = (d.bad | ~jnp.isfinite(loss)) & acted
    turn = Turn(net, opt_state, memory, d.action, loss, bad, acted, d.drone_map)
    return turn, covered


def all_turns(
    ts: TrainState,
    key: jax.Array,
    task: env.EnvParams,
    cfg: TrainConfig,
    hp: PaperHParams | None = None,
    scripted: jax.Array | None = None,
) -> Turn:
    """Every UAV's turn from the same start-of-step state; ``key`` splits into one per UAV.
    ``hp``: the hyperparameters (default: ``hparams_of(ts, cfg, task)``); ``scripted`` (k,)
    int32: the actions to play instead of the policy's (see ``train_step``).

    With one network per UAV the turns are independent: every UAV decides (vmapped), the moves
    are added up in UAV order for the terminal flags (as ``uav_turn`` does one by one), and every
    UAV learns (vmapped). With one global network the UAVs take their turns one after another
    (``lax.scan``), each acting with the network the previous one has just fitted.
    """
    hp = hparams_of(ts, cfg, task) if hp is None else hp
    frozen = ts.env_state
    unvisited = env.num_unvisited(frozen.visited, task)
    k = task.num_uavs
    keys = jax.random.split(key, k)
    uavs = jnp.arange(k)
    if cfg.controller == "per-uav":
        act_keys, fit_keys = jnp.moveaxis(jax.vmap(jax.random.split)(keys), 1, 0)
        script_axis = None if scripted is None else 0
        axes = (0, 0, 0, None, None, None, None, None, None, script_axis)
        d = jax.vmap(decide, in_axes=axes)(
            ts.net, uavs, act_keys, frozen, ts.drone_map, unvisited, ts.epsilon, task, cfg, scripted
        )
        # covered[i]: the frozen map plus the moves of UAVs 0..i
        moved = jax.vmap(env.occupancy, in_axes=(0, None))(d.move.position[:, None], frozen.visited)
        covered = frozen.visited | (jnp.cumsum(moved, axis=0) > 0)
        left = jax.vmap(env.num_unvisited, in_axes=(0, None))(covered, task)
        terminal = left == 0
        acted = jnp.ones((k,), bool)
        if cfg.stop_at_coverage:
            acted = jnp.concatenate([jnp.ones((1,), bool), left[:-1] > 0])
        learn_all = jax.vmap(learn, in_axes=(0, 0, 0, 0, 0, 0, None, None))
        new = learn_all(ts.net, ts.opt_state, ts.memory, fit_keys, d, terminal, hp, cfg)
        if cfg.stop_at_coverage:
            new = keep_where(acted, new, (ts.net, ts.opt_state, ts.memory, jnp.zeros((k,))))
        net, opt_state, memory, loss = new
        bad = (d.bad | ~jnp.isfinite(loss)) & acted
        return Turn(net, opt_state, memory, d.action, loss, bad, acted, d.drone_map)

    def one(carry, inputs):
        net, opt_state, memory, covered = carry
        uav, key, script = inputs
        own = jax.tree.map(lambda leaf: leaf[uav], memory)
        t, covered = uav_turn(
            net,
            opt_state,
            own,
            uav,
            key,
            frozen,
            ts.drone_map,
            covered,
            unvisited,
            ts.epsilon,
            hp,
            task,
            cfg,
            script,
        )
        memory = jax.tree.map(lambda all_, one_: all_.at[uav].set(one_), memory, t.memory)
        per_uav = (t.action, t.loss, t.bad, t.acted, t.drone_map)
        return (t.net, t.opt_state, memory, covered), per_uav

    carry = (ts.net, ts.opt_state, ts.memory, frozen.visited)
    (net, opt_state, memory, _), per_uav = jax.lax.scan(one, carry, (uavs, keys, scripted))
    return Turn(net, opt_state, memory, *per_uav)


def keep_where(acted: jax.Array, new, old):
    """``new`` where the UAV ``acted`` (``()`` or ``(k,)``, leading the leaves), else ``old``:
    with ``stop_at_coverage`` a UAV that sat the step out keeps its network, memory, loss."""

    def pick(a, b):
        return jnp.where(acted.reshape(acted.shape + (1,) * (a.ndim - acted.ndim)), a, b)

    return jax.tree.map(pick, new, old)


def mark_final(memory: rb.Replay, acted: jax.Array, final: jax.Array) -> rb.Replay:
    """Where the step ended the episode (``final``), every UAV that ``acted`` gets its newest
    transition marked terminal: its next state lies past the episode's end."""
    newest = (memory.ptr - 1) % memory.capacity  # (k,)
    rows = jnp.arange(memory.capacity) == newest[:, None]  # (k, capacity)
    return memory.replace(terminal=memory.terminal | (rows & (acted & final)[:, None]))


def end_episode(
    ts: TrainState,
    done: jax.Array,
    solved: jax.Array,
    key: jax.Array,
    task: env.EnvParams,
    cfg: TrainConfig,
    hp: PaperHParams | None = None,
) -> TrainState:
    """Book-keeping where an episode ended (``done``), a no-op elsewhere.

    Written with selects on O(1)-sized pieces rather than ``lax.cond``: under ``vmap`` a cond
    turns into a select over the whole training state (networks, optimiser, memories) at every
    step. The best path is kept by swapping two path buffers, never by a copy. ``key`` gives the
    published code's new global network (``fold_in(key, NET_STREAM)``) and the reset's key.
    """
    e, s = ts.episode, ts.env_state
    steps = s.step_count
    visited = jnp.sum(s.visited & task.visitable, dtype=jnp.int32)
    params_ok = jnp.all(jnp.array([jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(ts.net)]))
    m = ts.metrics

    def put(column, value):
        return column.at[e].set(jnp.where(done, value, column[e]))

    metrics = m.replace(
        solved=put(m.solved, solved),
        steps=put(m.steps, steps),
        visited=put(m.visited, visited),
        valid_actions=put(m.valid_actions, s.valid_actions),
        total_actions=put(m.total_actions, s.total_actions),
        revisits=put(m.revisits, s.revisits),
        reward=put(m.reward, ts.ep_reward),
        epsilon=put(m.epsilon, ts.epsilon),
        loss=put(m.loss, ts.ep_loss / jnp.maximum(steps, 1)),
        nonfinite=put(m.nonfinite, ts.ep_bad | ~params_ok),
    )
    score = jnp.where(solved, 1_000_000 - steps, visited)
    better = done & (score > ts.best_score)
    _, fresh = env.reset(jax.random.fold_in(key, ENV_STREAM), task)
    if cfg.persist_revisit_counter:
        fresh = fresh.replace(revisits=s.revisits)

    def if_done(new, old):
        return jax.tree.map(lambda a, b: jnp.where(done, a, b), new, old)

    net, opt_state = ts.net, ts.opt_state
    if cfg.reset_global_net_each_episode and cfg.controller != "per-uav":
        new = init_nets(jax.random.fold_in(key, NET_STREAM), task, cfg)
        net, opt_state = if_done(new, (net, opt_state))
    hp = hparams_of(ts, cfg, task) if hp is None else hp
    return ts.replace(
        net=net,
        opt_state=opt_state,
        env_state=if_done(fresh, s),
        drone_map=if_done(start_drone_map(task, cfg), ts.drone_map),
        episode=e + done.astype(jnp.int32),
        epsilon=if_done(jnp.maximum(hp.epsilon_min, ts.epsilon * hp.epsilon_decay), ts.epsilon),
        ep_reward=if_done(jnp.zeros_like(ts.ep_reward), ts.ep_reward),
        ep_loss=if_done(jnp.zeros_like(ts.ep_loss), ts.ep_loss),
        ep_bad=ts.ep_bad & ~done,
        # a better episode keeps its buffer; the next episode writes over the old best
        path_slot=jnp.where(better, 1 - ts.path_slot, ts.path_slot),
        best_episode=jnp.where(better, e, ts.best_episode),
        best_score=jnp.where(better, score, ts.best_score),
        metrics=metrics,
    )


def hparams_of(ts: TrainState, cfg: TrainConfig, task: env.EnvParams) -> PaperHParams:
    """The state's hyperparameters, or (``ts.hparams`` None) the config's and the task's as
    constants of the compiled program."""
    return hparams_from_config(cfg, task) if ts.hparams is None else ts.hparams


def train_step(
    ts: TrainState, task: env.EnvParams, cfg: TrainConfig, scripted: jax.Array | None = None
) -> TrainState:
    """One simultaneous step: every UAV's turn, the environment's step, the episode's end.

    ``scripted`` (k,) int32: the UAVs play these actions instead of the policy's and learn from
    them as usual (a scripted or recorded flight: what the learner stores for given moves; the
    keys are drawn as in any step).
    """
    hp = hparams_of(ts, cfg, task)
    task = hp.with_rewards(task)
    key, turn_key, reset_key = jax.random.split(ts.key, 3)
    turn = all_turns(ts, turn_key, task, cfg, hp, scripted)
    t = ts.env_state.step_count
    env_key = jax.random.fold_in(turn_key, ENV_STREAM)
    active = turn.acted if cfg.stop_at_coverage else None
    _, env_state, rewards, done, info = env.step(env_key, ts.env_state, turn.action, task, active)
    visited = jnp.sum(env_state.visited & task.visitable, dtype=jnp.int32)
    # the mean loss of the UAVs that acted (at least the first)
    loss = jnp.sum(turn.loss) / jnp.sum(turn.acted) if cfg.stop_at_coverage else jnp.mean(turn.loss)
    drone_map = ts.drone_map
    if drone_map is not None:
        drone_map = next_drone_map(turn.drone_map, turn.acted)
    ts = ts.replace(
        net=turn.net,
        opt_state=turn.opt_state,
        memory=mark_final(turn.memory, turn.acted, info["covered"]),
        env_state=env_state,
        drone_map=drone_map,
        key=key,
        ep_reward=ts.ep_reward + rewards,
        ep_loss=ts.ep_loss + loss,
        ep_bad=ts.ep_bad | jnp.any(turn.bad),
        paths=ts.paths.at[ts.path_slot, t + 1].set(env_state.positions),
        steps_played=ts.steps_played + 1,
        metrics=ts.metrics.replace(curve=ts.metrics.curve.at[ts.episode, t].set(visited)),
    )
    return end_episode(ts, done, info["covered"], reset_key, task, cfg, hp)


def run_until(
    ts: TrainState,
    until_episode: jax.Array | int,
    max_steps: jax.Array | int | None,
    task: env.EnvParams,
    cfg: TrainConfig,
) -> TrainState:
    """Play until episode ``until_episode`` starts, or ``max_steps`` more steps (if given)."""
    until = jnp.minimum(jnp.asarray(until_episode, jnp.int32), cfg.episodes)
    step = partial(train_step, task=task, cfg=cfg)
    if max_steps is None:
        return jax.lax.while_loop(lambda x: x.episode < until, step, ts)
    stop = ts.steps_played + jnp.asarray(max_steps, jnp.int32)
    return jax.lax.while_loop(lambda x: (x.episode < until) & (x.steps_played < stop), step, ts)


def make_stages(
    cfg: TrainConfig, env_params: env.EnvParams
) -> tuple[Callable[..., TrainState], Callable[..., TrainState]]:
    """``init(key, hparams=None) -> state`` and ``run(state, until_episode, max_steps=None) ->
    state``; both pure and jittable (the limits are traced ints: chunks of any length share one
    compilation). ``hparams`` default (None) to ``hparams_from_config(cfg, env_params)`` compiled
    in as constants; given, they are leaves of the state that ``run`` reads (a sweep). The step
    budget is ``env_params.max_steps`` (see ``task_step_budget``). ``forward = "auto"`` is made
    concrete here, on the host (``fit_kernel.resolve_forward``)."""
    cfg = fit_kernel.concrete(cfg)
    budget = task_step_budget(cfg, env_params)

    def init(key: jax.Array, hparams: PaperHParams | None = None) -> TrainState:
        return init_state(key, hparams, env_params, cfg, budget)

    def run(ts: TrainState, until_episode, max_steps=None) -> TrainState:
        return run_until(ts, until_episode, max_steps, env_params, cfg)

    return init, run


def make_train(
    cfg: TrainConfig, env_params: env.EnvParams
) -> Callable[..., tuple[TrainState, EpisodeMetrics]]:
    """``train(key, hparams=None) -> (final state, per-episode metrics)``: the whole run, pure
    and jittable.

    Run S seeds at once with ``jax.jit(jax.vmap(train))(jax.random.split(key, S))``; a sweep
    vmaps over ``(keys, hparams)`` too (``hparams`` leaves with the same leading axis).
    """
    init, run = make_stages(cfg, env_params)

    def train(
        key: jax.Array, hparams: PaperHParams | None = None
    ) -> tuple[TrainState, EpisodeMetrics]:
        state = run(init(key, hparams), cfg.episodes)
        return state, state.metrics

    return train


def square_params_of(cfg: TrainConfig) -> env.EnvParams:
    """The paper's all-visitable ``rows x cols`` map with every UAV starting at (0, 0)."""
    return env.square_params(cfg.rows, cfg.cols, cfg.num_uavs, cfg.step_budget)
