"""PQN for coverage: vectorised Q(lambda) over many envs, no target network, no replay.

After Gallici et al. (ICLR 2025), "Simplifying Deep Temporal Difference Learning", read like
purejaxql's ``pqn_gymnax.py``, with the hyperparameters as a pytree of leaves like rejax:

    train(key, hparams) = scan over evaluations of
        scan over updates of
            1. rollout: ``rollout_length`` steps of ``num_envs`` envs; every active UAV acts
               epsilon-greedily on its own UAV-centred view with ONE shared network; a finished
               env starts its next task at once (auto-reset);
            2. targets: Q(lambda) returns, backwards over the rollout, per UAV stream;
            3. ``epochs`` x ``minibatches`` gradient steps on the rollout's transitions;
        then a greedy evaluation (epsilon 0, no learning) on fixed eval tasks.

With ``decisions = "sequential"`` the UAVs of a step choose in turn, each seeing the cells the
earlier ones chose (``decide_in_turn``); the step still moves them all at once.

Each UAV slot of each env is its own TD stream with its own reward (+new cell / -step cost;
with ``credit = "once"`` a cell entered by several UAVs at once pays only one of them):
a k-UAV env yields k transitions per step. With ``mixer = "sum"`` (VDN) each env is one stream
instead: the slots' rewards summed, against the sum over active slots of Q(own view, own move),
so the TD error of the team's return reaches every UAV's Q; acting is unchanged. Inactive slots
(sampled tasks with fewer UAVs) carry zero weight in the loss and are not counted as
agent-steps. The step budget ends an episode like coverage does (``done``), without a
bootstrap: the view has no clock, so the budget is part of the task as the UAV sees it.

``make_train(cfg)`` returns a pure ``train(key, hparams=None) -> (TrainState, Metrics)``; run
seeds with ``jax.jit(jax.vmap(train))(keys)``, and sweeps by vmapping ``hparams`` leaves too.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable

import chex
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from jaxswarm.agents.common import epsilon_greedy, greedy_actions  # noqa: F401 (re-exported)
from jaxswarm.agents.pqn.config import PQNConfig
from jaxswarm.agents.pqn.qnets import QMLP
from jaxswarm.env import env, swarm, views
from jaxswarm.env.swarm import RewardParams
from jaxswarm.env.tasks import (
    Task,
    TaskSpec,
    counting_bound,
    sample_task,
    table2_tasks,
    task_from_params,
)

EVAL_SEED = 20_250_101  # sampled eval tasks: one fixed set for every seed and run
NUM_SAMPLED_EVAL_TASKS = 16


# --------------------------------------------------------------------------- pytrees


@struct.dataclass
class HParams:
    """Numeric hyperparameters as leaves (vmap a sweep over them)."""

    gamma: jax.Array
    lam: jax.Array
    learning_rate: jax.Array
    max_grad_norm: jax.Array
    epsilon_start: jax.Array
    epsilon_end: jax.Array
    epsilon_decay_fraction: jax.Array  # of the run's env steps
    reward: RewardParams

    @classmethod
    def from_config(cls, cfg: PQNConfig) -> HParams:
        f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
        return cls(
            gamma=f(cfg.gamma),
            lam=f(cfg.lam),
            learning_rate=f(cfg.learning_rate),
            max_grad_norm=f(cfg.max_grad_norm),
            epsilon_start=f(cfg.epsilon_start),
            epsilon_end=f(cfg.epsilon_end),
            epsilon_decay_fraction=f(cfg.epsilon_decay_fraction),
            # no completion bonus; its (zero) leaf stays: it shapes XLA's fusion, and with it
            # the last bits of the pinned runs (tests/test_pqn_golden.py)
            reward=RewardParams(f(cfg.new_cell_reward), f(cfg.step_cost), completion_bonus=f(0.0)),
        )


@struct.dataclass
class TrainState:
    params: dict
    opt_state: optax.OptState
    updates: jax.Array  # () int32: updates done
    env_steps: jax.Array  # () int32: steps of all envs together
    agent_steps: jax.Array  # () int32: actions of active UAVs


@struct.dataclass
class Runner:
    """The carry of the update loop."""

    train: TrainState
    env_state: env.EnvState  # leaves (E, ...)
    task: Task  # leaves (E, ...)
    ep_return: jax.Array  # (E,) float32: running return of the current episodes (UAVs summed)
    key: jax.Array


class KeptNet(struct.PyTreeNode):
    """``keep = "best"``: the network of the best greedy evaluation so far (``selection_score``,
    the later one on a tie) with that evaluation's score and index (its agent-steps are in the
    metrics, ``EvalMetrics.agent_steps[eval]``)."""

    params: dict
    unfinished: jax.Array  # () int32: eval tasks not finished
    ratio: jax.Array  # () float32: mean over eval tasks of makespan / counting bound
    eval: jax.Array  # () int32: the evaluation (-1 before the first)


@struct.dataclass
class BestRunner(Runner):
    """The carry with ``keep = "best"``: the update loop's, plus the network it keeps."""

    best: KeptNet


class Transition(struct.PyTreeNode):
    """One env step of all envs; a rollout stacks them on a leading (T,) axis."""

    obs: jax.Array  # (E, K, D) float32
    action: jax.Array  # (E, K) int32
    reward: jax.Array  # (E, K) float32
    done: jax.Array  # (E,) bool: the episode ended with this step (next obs is a reset)
    active: jax.Array  # (E, K) bool
    q: jax.Array  # (E, K, 4) float32: Q(s_t) under the acting parameters
    allowed: jax.Array  # (E, K, 4) bool: moves allowed in s_t


class UpdateMetrics(struct.PyTreeNode):
    """Per update (scalars)."""

    agent_steps: jax.Array  # int32, cumulative
    epsilon: jax.Array
    loss: jax.Array  # mean over the update's minibatches
    q_mean: jax.Array  # mean Q(s, a) of the actions taken
    episodes: jax.Array  # int32: episodes finished in this rollout
    solved: jax.Array  # int32: of those, covered within the budget
    return_sum: jax.Array  # summed return (UAVs summed) of those episodes
    steps_sum: jax.Array  # int32: summed length of those episodes


class GreedyEpisode(struct.PyTreeNode):
    """An epsilon-0 episode; batched episodes add leading axes."""

    positions: jax.Array  # (T + 1, K, 2) int32: cells per step (frozen after the end)
    finished: jax.Array  # () bool: covered within the budget
    steps: jax.Array  # () int32: steps played: the makespan when finished, else the budget
    coverage: jax.Array  # () float32: share of visitable cells visited
    rescued: jax.Array  # () int32: steps the loop rescue moved the team (0 without it)


class EvalMetrics(struct.PyTreeNode):
    agent_steps: jax.Array  # () int32 at the evaluation
    makespan: jax.Array  # (n,) int32: steps (the budget where not finished)
    finished: jax.Array  # (n,) bool
    coverage: jax.Array  # (n,) float32


class Metrics(struct.PyTreeNode):
    train: UpdateMetrics  # leaves (num_evals, updates_per_eval)
    eval: EvalMetrics  # leaves (num_evals, ...)


# --------------------------------------------------------------------------- pure pieces


def lambda_returns(
    rewards: jax.Array, dones: jax.Array, next_q_max: jax.Array, gamma, lam
) -> jax.Array:
    """Q(lambda) targets of one stream, ``(T,)`` each, computed backwards.

    ``next_q_max[t] = max_a Q(s_{t+1}, a)``; ``dones[t]``: step t ended the episode.
        G_t = r_t + gamma (1 - d_t) [(1 - lambda_t) max Q(s_{t+1}) + lambda_t G_{t+1}],
    with G_T := max Q(s_T), so G_{T-1} = r_{T-1} + gamma (1 - d_{T-1}) max Q(s_T). (purejaxql's
    scan bootstraps the second-to-last target from Q(s_T) instead of Q(s_{T-1}), its issue #12.)
    ``lam`` is a scalar (Peng's Q(lambda): the returns follow the behaviour's moves,
    exploratory ones too) or ``(T,)`` per step.
    """
    chex.assert_rank([rewards, dones, next_q_max], 1)
    chex.assert_equal_shape([rewards, dones, next_q_max])
    lams = jnp.broadcast_to(jnp.asarray(lam, rewards.dtype), rewards.shape)

    def backwards(g_next, x):
        r, d, q_next, lam_t = x
        g = r + gamma * (1.0 - d) * ((1.0 - lam_t) * q_next + lam_t * g_next)
        return g, g

    xs = (rewards, dones.astype(rewards.dtype), next_q_max, lams)
    _, returns = jax.lax.scan(backwards, next_q_max[-1], xs, reverse=True)
    return returns


def team_returns(
    rewards: jax.Array, dones: jax.Array, next_q_max: jax.Array, active: jax.Array, gamma, lam
) -> jax.Array:
    """``mixer = "sum"`` (VDN): the Q(lambda) targets ``(T,)`` of one env's team, from the
    slots' rewards ``(T, K)`` summed and the team's next value, the sum over active slots of
    ``next_q_max`` ``(T, K)``. ``active`` ``(T, K)`` is step t's; the next state belongs to the
    same task unless ``dones[t]``, and then nothing is bootstrapped. ``lam``: a scalar or
    ``(T,)``, as in ``lambda_returns``."""
    chex.assert_rank([rewards, next_q_max, active], 2)
    chex.assert_equal_shape([rewards, next_q_max, active])
    team_next = jnp.sum(jnp.where(active, next_q_max, 0.0), axis=-1)
    return lambda_returns(rewards.sum(-1), dones, team_next, gamma, lam)


def selection_score(
    makespan: jax.Array, finished: jax.Array, bounds: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """``keep = "best"``'s score of one greedy evaluation (leaves (n,) over the eval tasks): the
    tasks not finished, then the mean of makespan / counting bound (an unfinished task counts
    its budget). Lower is better, compared in that order."""
    ratio = makespan.astype(jnp.float32) / jnp.maximum(bounds, 1).astype(jnp.float32)
    return jnp.sum(~finished).astype(jnp.int32), jnp.mean(ratio)


def keep_better(best: KeptNet, candidate: KeptNet) -> KeptNet:
    """The candidate where it scores no worse than ``best`` (fewer unfinished tasks, or as many
    and a mean ratio no larger), else ``best``."""
    better = (candidate.unfinished < best.unfinished) | (
        (candidate.unfinished == best.unfinished) & (candidate.ratio <= best.ratio)
    )
    return tree_where(better, candidate, best)


def masked_max(q: jax.Array, allowed: jax.Array) -> jax.Array:
    """``max_a Q`` over allowed moves (..., 4) -> (...); 0 where no move is allowed."""
    best = jnp.max(jnp.where(allowed, q, -jnp.inf), axis=-1)
    return jnp.where(jnp.any(allowed, axis=-1), best, 0.0)


def tree_where(cond: jax.Array, a, b):
    """``where(cond, a, b)`` leaf by leaf, ``cond`` (E,) broadcast over trailing axes."""

    def pick(x, y):
        return jnp.where(cond.reshape(cond.shape + (1,) * (x.ndim - cond.ndim)), x, y)

    return jax.tree.map(pick, a, b)


def observe_team(spec: views.ViewSpec, state: env.EnvState, task: Task) -> jax.Array:
    """``(K, D)`` float32: every slot's UAV-centred observation (one env)."""
    uavs = jnp.arange(task.active.shape[-1])
    return jax.vmap(views.observe, in_axes=(None, None, None, None, None, 0))(
        spec, task.env.visitable, state.visited, state.positions, task.active, uavs
    )


def allowed_team(state: env.EnvState, task: Task, mask_invalid: bool) -> jax.Array:
    """``(K, 4)`` bool: allowed moves per slot (all four when moves are not masked)."""
    if not mask_invalid:
        return jnp.ones(state.positions.shape[:-1] + (env.NUM_ACTIONS,), bool)
    return jax.vmap(swarm.allowed_moves, in_axes=(None, 0))(task.env.visitable, state.positions)


Pick = Callable[[jax.Array, jax.Array, jax.Array], jax.Array]  # (key, q (4,), allowed (4,))


def decide_in_turn(
    q_fn: Callable[[jax.Array], jax.Array],
    spec: views.ViewSpec,
    state: env.EnvState,
    task: Task,
    allowed: jax.Array,
    pick: Pick,
    key: jax.Array,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """``decisions = "sequential"``: the slots choose one after another within a step (one env).

    Slot ``i`` sees the cells that slots ``0..i-1`` have just chosen to enter as visited, and
    those UAVs on them: exactly where ``swarm.step`` will move them (``env.judge_move`` against
    the start-of-step state, as the step judges every move). So a UAV never heads for a cell an
    earlier one has claimed, and the one shared network turns the team's choice into k choices
    of one UAV each. ``q_fn`` maps ``(n, D)`` to ``(n, 4)``; ``pick(key, q, allowed)`` chooses
    slot ``i``'s action (greedy or epsilon-greedy). Returns the observations ``(K, D)``, the
    Q-values ``(K, 4)`` and the actions ``(K,)``; the step itself still moves all UAVs at once.
    """
    params, active = task.env, task.active
    visited, positions = state.visited, state.positions
    unvisited = env.num_unvisited(state.visited, params)
    observations, qs, actions = [], [], []
    for slot, slot_key in enumerate(jax.random.split(key, active.shape[-1])):
        obs = views.observe(spec, params.visitable, visited, positions, active, slot)
        q = q_fn(obs[None])[0]
        action = pick(slot_key, q, allowed[slot])
        move = env.judge_move(
            state.visited, state.positions[slot], action, state.revisits[slot], unvisited, params
        )
        cell = jnp.where(active[slot], move.position, positions[slot])
        positions = positions.at[slot].set(cell)
        visited = visited.at[cell[0], cell[1]].set(True)  # an inactive slot's start: visited
        observations.append(obs)
        qs.append(q)
        actions.append(action)
    return jnp.stack(observations), jnp.stack(qs), jnp.stack(actions)


def _greedy_pick(key: jax.Array, q: jax.Array, allowed: jax.Array) -> jax.Array:
    del key
    return greedy_actions(q, allowed)


def greedy_episode(
    q_fn: Callable[[jax.Array], jax.Array],
    spec: views.ViewSpec,
    mask_invalid: bool,
    task: Task,
    length: int,
    sequential: bool = False,
    rescue: bool = False,
    done_at_reset: bool = False,
) -> GreedyEpisode:
    """One epsilon-0 episode of ``q_fn`` ((K, D) -> (K, 4)) on ``task``, ``length`` steps at most
    (static; the task's ``max_steps`` ends it earlier). A looping policy is "not finished".
    ``sequential``: the slots decide in turn (``decide_in_turn``). ``done_at_reset``: a task
    covered at reset (only start cells to visit) is done at step 0, as ``env.covered`` says; the
    flights and baselines set it, the evaluations inside training do not (a task there always
    has cells to cover, and the flag would change the compiled training's float bits, which
    tests/test_pqn_golden.py pins).

    ``rescue``: a loop rescue, part of the policy when asked for (``jaxswarm-fly --rescue``).
    The greedy choice is a function of the visited cells and the UAVs' cells alone, so when the
    UAVs stand where they stood at an earlier step with no new cell entered since, the flight
    repeats itself forever. From that step on, the nearest-frontier heuristic
    (``frontier_episode``) moves the team until it enters a new cell; then the network flies
    again. A flight that finishes without it is unchanged step for step; ``rescued`` counts
    the steps the heuristic moved the team."""
    first = swarm.reset(task)
    no_key = jax.random.key(0)  # greedy picks draw nothing
    guide = views.ViewSpec(max_uavs=task.active.shape[-1], guide="frontier")

    def network_actions(state, allowed):
        if sequential:
            return decide_in_turn(q_fn, spec, state, task, allowed, _greedy_pick, no_key)[2]
        return greedy_actions(q_fn(observe_team(spec, state, task)), allowed)

    def frontier_actions(state):
        allowed = allowed_team(state, task, True)
        q_fn = functools.partial(views.guide_q, guide)
        return decide_in_turn(q_fn, guide, state, task, allowed, _greedy_pick, no_key)[2]

    def body(carry, t):
        state, done, watch = carry
        actions = network_actions(state, allowed_team(state, task, mask_invalid))
        if rescue:  # watch: positions per step, the step of the last new cell, rescuing, steps
            history, since, rescuing, rescued = watch
            steps = jnp.arange(length + 1)
            same = jnp.all(history == state.positions, axis=(1, 2))
            rescuing = rescuing | jnp.any((steps >= since) & (steps < t) & same)
            actions = jax.lax.cond(rescuing, frontier_actions, lambda _: actions, state)
        out = swarm.step(state, actions, task, RewardParams())
        if rescue:
            new_cell = env.num_unvisited(out.state.visited, task.env) < env.num_unvisited(
                state.visited, task.env
            )
            rescued = rescued + (rescuing & ~done).astype(jnp.int32)
            since = jnp.where(new_cell, t + 1, since)
            rescuing = rescuing & ~new_cell
        state = tree_where(done, state, out.state)
        if rescue:
            watch = (history.at[t + 1].set(state.positions), since, rescuing, rescued)
        return (state, done | out.done, watch), state.positions

    watch = ()
    if rescue:
        history = jnp.full((length + 1,) + first.positions.shape, -1, first.positions.dtype)
        zero = jnp.zeros((), jnp.int32)
        watch = (history.at[0].set(first.positions), zero, jnp.zeros((), bool), zero)
    done = env.covered(first, task.env) if done_at_reset else jnp.zeros((), bool)
    carry = (first, done, watch)
    (last, _, watch), path = jax.lax.scan(body, carry, jnp.arange(length))
    return GreedyEpisode(
        positions=jnp.concatenate([first.positions[None], path]),
        finished=env.num_unvisited(last.visited, task.env) == 0,
        steps=last.step_count,
        coverage=env.coverage(last, task.env),
        rescued=watch[3] if rescue else jnp.zeros((), jnp.int32),
    )


def network_of(cfg: PQNConfig) -> QMLP:
    """The run's Q-network (its parameters do not depend on ``guide_prior``)."""
    return QMLP(cfg.width, cfg.depth, cfg.guide_prior, cfg.view_spec, "heuristic-alone")


def frontier_episode(task: Task, length: int) -> GreedyEpisode:
    """The nearest-frontier heuristic on ``task`` (a baseline, no learning): each UAV in turn
    (``decide_in_turn``) takes the first move, in ``env.MOVES`` order, that shortens its path to
    the nearest unvisited cell (``views.frontier_guide``), seeing the cells earlier UAVs just
    chose as visited. It cannot loop: every such move brings an unvisited cell nearer."""
    spec = views.ViewSpec(max_uavs=task.active.shape[-1], guide="frontier")
    return greedy_episode(
        lambda obs: views.guide_q(spec, obs), spec, True, task, length, True, done_at_reset=True
    )


# --------------------------------------------------------------------------- eval tasks

_sample_batch = jax.jit(jax.vmap(sample_task, in_axes=(0, None)), static_argnums=1)


def eval_tasks(cfg: PQNConfig) -> tuple[list[str], Task]:
    """Host-side: names and stacked tasks for the greedy evaluations during training.

    Fixed: the training map. Sampled: the Table 2 rows that fit the canvas plus
    ``NUM_SAMPLED_EVAL_TASKS`` tasks from a fixed key (the same for every seed).
    """
    spec = cfg.task_spec
    if spec.mode == "fixed":
        task = jax.jit(sample_task, static_argnums=1)(jax.random.key(0), spec)  # key unused
        name = f"{spec.rows}x{spec.cols}/{spec.num_uavs}"
        return [name], jax.tree.map(lambda x: x[None], task)
    named = table2_tasks(spec)
    keys = jax.random.split(jax.random.key(EVAL_SEED), NUM_SAMPLED_EVAL_TASKS)
    sampled = _sample_batch(keys, spec)
    names = [n for n, _ in named] + [f"sampled{i}" for i in range(NUM_SAMPLED_EVAL_TASKS)]
    tasks = jax.tree.map(lambda *xs: jnp.stack(xs), *[t for _, t in named]) if named else None
    if tasks is None:
        return names, sampled
    return names, jax.tree.map(lambda a, b: jnp.concatenate([a, b]), tasks, sampled)


# --------------------------------------------------------------------------- the learner


@dataclasses.dataclass(frozen=True)
class Setup:
    """What a run's stages share, fixed by its config before tracing (constants of the jitted
    program): the network, the views, the eval tasks and the sizes."""

    cfg: PQNConfig
    network: QMLP
    task_spec: TaskSpec
    view_spec: views.ViewSpec
    obs_size: int
    total_env_steps: int  # steps of all envs over the whole run (the epsilon schedule's)
    eval_set: Task  # leaves (n, ...)
    eval_length: int  # steps of the longest eval episode
    eval_bounds: jax.Array | None  # (n,) int32 counting bounds, with keep = "best"

    @classmethod
    def of(cls, cfg: PQNConfig) -> Setup:
        task_spec, view_spec = cfg.task_spec, cfg.view_spec
        _, eval_set = eval_tasks(cfg)
        keep_best = cfg.keep == "best"
        return cls(
            cfg=cfg,
            network=network_of(cfg),
            task_spec=task_spec,
            view_spec=view_spec,
            obs_size=views.obs_size(view_spec, task_spec.rows, task_spec.cols),
            total_env_steps=(
                cfg.num_evals * cfg.updates_per_eval * cfg.num_envs * cfg.rollout_length
            ),
            eval_set=eval_set,
            eval_length=int(np.max(np.asarray(eval_set.env.max_steps))),
            eval_bounds=jax.vmap(counting_bound)(eval_set) if keep_best else None,
        )

    @property
    def sequential(self) -> bool:
        return self.cfg.decisions == "sequential"

    @property
    def team_value(self) -> bool:
        return self.cfg.mixer == "sum"


def optimizer(cfg: PQNConfig, hp: HParams) -> optax.GradientTransformation:
    """RAdam after clipping the global norm; with ``lr_decay`` the rate falls linearly to 0
    over the run's gradient steps."""
    lr = hp.learning_rate
    if cfg.lr_decay:
        grad_steps = cfg.num_evals * cfg.updates_per_eval * cfg.epochs * cfg.minibatches
        lr = optax.linear_schedule(hp.learning_rate, 0.0, grad_steps)
    return optax.chain(optax.clip_by_global_norm(hp.max_grad_norm), optax.radam(lr))


def init_runner(setup: Setup, key: jax.Array, hp: HParams) -> Runner:
    """A fresh network and optimizer, ``num_envs`` sampled tasks at their start."""
    cfg, num_envs = setup.cfg, setup.cfg.num_envs
    k_net, k_tasks, k_run = jax.random.split(key, 3)
    params = setup.network.init(k_net, jnp.zeros((setup.obs_size,), jnp.float32))
    tasks = _sample_envs(jax.random.split(k_tasks, num_envs), setup.task_spec)
    zero = jnp.zeros((), jnp.int32)
    carry = dict(
        train=TrainState(
            params=params,
            opt_state=optimizer(cfg, hp).init(params),
            updates=zero,
            env_steps=zero,
            agent_steps=zero,
        ),
        env_state=jax.vmap(swarm.reset)(tasks),
        task=tasks,
        ep_return=jnp.zeros((num_envs,), jnp.float32),
        key=k_run,
    )
    if cfg.keep != "best":
        return Runner(**carry)
    # scores worse than any evaluation's, so the first one is kept
    none_yet = KeptNet(
        params, jnp.int32(len(setup.eval_bounds) + 1), jnp.float32(jnp.inf), zero - 1
    )
    return BestRunner(**carry, best=none_yet)


_sample_envs = jax.vmap(sample_task, in_axes=(0, None))
_allowed_envs = jax.vmap(lambda s, t: allowed_team(s, t, True))
_step_envs = jax.vmap(swarm.step, in_axes=(0, 0, 0, None, None))


def epsilon_at(setup: Setup, hp: HParams, env_steps: jax.Array) -> jax.Array:
    """The exploration rate after ``env_steps``: linear from start to end over the decay."""
    decay_steps = jnp.maximum(hp.epsilon_decay_fraction * setup.total_env_steps, 1.0)
    frac = jnp.minimum(env_steps / decay_steps, 1.0)
    return hp.epsilon_start + frac * (hp.epsilon_end - hp.epsilon_start)


def in_turn_envs(setup: Setup, params, states, tasks, allowed, pick: Pick, keys):
    """``decide_in_turn`` in every env (leaves (E, ...)): observations, Q-values, actions."""

    def one(state, task, allowed, key):
        q_fn = lambda obs: setup.network.apply(params, obs)  # noqa: E731
        return decide_in_turn(q_fn, setup.view_spec, state, task, allowed, pick, key)

    return jax.vmap(one)(states, tasks, allowed, keys)


def act(setup: Setup, params, env_state, task, epsilon, step_key):
    """Every env's epsilon-greedy step choice: observations (E, K, D), Q (E, K, 4), actions
    (E, K) and the allowed moves (E, K, 4)."""
    allowed = _allowed_envs(env_state, task)  # (E, K, 4)
    if setup.sequential:

        def explore(key, q, allowed):
            return epsilon_greedy(key, q, epsilon, allowed)

        keys = jax.random.split(step_key, setup.cfg.num_envs)
        obs, q, actions = in_turn_envs(setup, params, env_state, task, allowed, explore, keys)
        return obs, q, actions, allowed
    obs = jax.vmap(lambda s, t: observe_team(setup.view_spec, s, t))(env_state, task)
    q = setup.network.apply(params, obs)  # (E, K, 4)
    return obs, q, epsilon_greedy(step_key, q, epsilon, allowed), allowed


def env_step(setup: Setup, hp: HParams, params, epsilon, next_tasks: Task, carry, step_key):
    """One step of every env (a ``lax.scan`` body): the transition and the episode counts
    (finished, solved, their return and length sums); a finished env starts its next task."""
    env_state, task, ep_return = carry
    obs, q, actions, allowed = act(setup, params, env_state, task, epsilon, step_key)
    out = _step_envs(env_state, actions, task, hp.reward, "once")
    ep_return = ep_return + out.reward.sum(-1)
    stats = (
        out.done.sum(dtype=jnp.int32),
        (out.done & out.covered).sum(dtype=jnp.int32),
        jnp.where(out.done, ep_return, 0.0).sum(),
        jnp.where(out.done, out.state.step_count, 0).sum(dtype=jnp.int32),
    )
    transition = Transition(obs, actions, out.reward, out.done, task.active, q, allowed)
    # auto-reset: a finished env starts its next task
    task = tree_where(out.done, next_tasks, task)
    env_state = tree_where(out.done, jax.vmap(swarm.reset)(task), out.state)
    ep_return = jnp.where(out.done, 0.0, ep_return)
    return (env_state, task, ep_return), (transition, stats)


def rollout(setup: Setup, hp: HParams, runner: Runner, key: jax.Array):
    """1. ``rollout_length`` steps of every env: the runner after them, the transitions
    (leaves (T, E, ...)), Q and allowed moves of the last state, the episode counts and the
    epsilon the rollout acted with."""
    num_envs = setup.cfg.num_envs
    k_next, k_steps = jax.random.split(key)
    # the tasks a finished env moves on to, drawn once per rollout
    next_tasks = _sample_envs(jax.random.split(k_next, num_envs), setup.task_spec)
    params = runner.train.params
    epsilon = epsilon_at(setup, hp, runner.train.env_steps)
    body = functools.partial(env_step, setup, hp, params, epsilon, next_tasks)
    carry = (runner.env_state, runner.task, runner.ep_return)
    steps = jax.random.split(k_steps, setup.cfg.rollout_length)
    (env_state, task, ep_return), (traj, stats) = jax.lax.scan(body, carry, steps)
    last_allowed = _allowed_envs(env_state, task)
    if setup.sequential:  # Q(s_T) of each slot after the earlier slots' greedy choices
        keys = jax.random.split(k_next, num_envs)  # unused by the greedy pick
        _, last_q, _ = in_turn_envs(
            setup, params, env_state, task, last_allowed, _greedy_pick, keys
        )
    else:
        obs = jax.vmap(lambda s, t: observe_team(setup.view_spec, s, t))(env_state, task)
        last_q = setup.network.apply(params, obs)
    runner = runner.replace(env_state=env_state, task=task, ep_return=ep_return)
    return runner, traj, (last_q, last_allowed), stats, epsilon


def targets(setup: Setup, hp: HParams, traj: Transition, last_q, last_allowed) -> jax.Array:
    """2. Q(lambda) targets per UAV stream (T, E, K), or per env (T, E) with mixer "sum"."""
    q_next = jnp.concatenate([traj.q[1:], last_q[None]])  # (T, E, K, 4)
    allowed_next = jnp.concatenate([traj.allowed[1:], last_allowed[None]])
    next_max = masked_max(q_next, allowed_next)  # (T, E, K)
    lam = jnp.broadcast_to(hp.lam, traj.reward.shape)  # Peng's: every step's the same
    if setup.team_value:  # (T, E): the team's reward against the team's value
        per_env = jax.vmap(team_returns, in_axes=(1, 1, 1, 1, None, 1), out_axes=1)
        lam = lam.min(-1)
        return per_env(traj.reward, traj.done, next_max, traj.active, hp.gamma, lam)
    dones = jnp.broadcast_to(traj.done[..., None], traj.reward.shape)
    per_stream = jax.vmap(lambda_returns, in_axes=(1, 1, 1, None, 1), out_axes=1)
    per_stream = jax.vmap(per_stream, in_axes=(2, 2, 2, None, 2), out_axes=2)
    return per_stream(traj.reward, dones, next_max, hp.gamma, lam)


def stream_loss(network: QMLP, params, batch):
    """Half the weighted squared TD error of a minibatch of transitions, and the mean Q(s, a)."""
    obs, action, target, weight = batch
    q = network.apply(params, obs)
    q_taken = jnp.take_along_axis(q, action[:, None], axis=-1)[:, 0]
    err = q_taken - jax.lax.stop_gradient(target)
    loss = 0.5 * jnp.sum(weight * err**2) / jnp.maximum(jnp.sum(weight), 1.0)
    return loss, jnp.sum(weight * q_taken) / jnp.maximum(jnp.sum(weight), 1.0)


def team_loss(network: QMLP, params, batch):
    """``stream_loss`` of the team (mixer "sum"): rows are env steps, Q the active slots' sum."""
    obs, action, target, active = batch  # (B, K, D), (B, K), (B,), (B, K)
    q = network.apply(params, obs)  # (B, K, 4)
    q_taken = jnp.take_along_axis(q, action[..., None], axis=-1)[..., 0]
    q_team = jnp.sum(active * q_taken, axis=-1)
    weight = jnp.max(active, axis=-1)  # env steps with an active UAV (all of them)
    err = q_team - jax.lax.stop_gradient(target)
    loss = 0.5 * jnp.sum(weight * err**2) / jnp.maximum(jnp.sum(weight), 1.0)
    return loss, jnp.sum(active * q_taken) / jnp.maximum(jnp.sum(active), 1.0)


def learn(setup: Setup, tx, train_state: TrainState, traj: Transition, returns, key):
    """3. ``epochs`` x ``minibatches`` gradient steps on the rollout; the mean loss and Q."""
    cfg = setup.cfg
    # a row per transition, or (mixer "sum") per env step with its K slots together
    rows = (-1, traj.action.shape[-1]) if setup.team_value else (-1,)
    flat = (
        traj.obs.reshape(*rows, setup.obs_size),
        traj.action.reshape(rows),
        returns.reshape(-1),
        traj.active.reshape(rows).astype(jnp.float32),
    )
    objective = functools.partial(team_loss if setup.team_value else stream_loss, setup.network)
    grad_fn = jax.value_and_grad(objective, has_aux=True)

    def minibatch(ts: TrainState, batch):
        (loss, q_mean), grads = grad_fn(ts.params, batch)
        updates, opt_state = tx.update(grads, ts.opt_state, ts.params)
        params = optax.apply_updates(ts.params, updates)
        return ts.replace(params=params, opt_state=opt_state), (loss, q_mean)

    def epoch(ts: TrainState, epoch_key):
        order = jax.random.permutation(epoch_key, flat[1].shape[0])
        shuffled = jax.tree.map(lambda x: x[order].reshape(cfg.minibatches, -1, *x.shape[1:]), flat)
        return jax.lax.scan(minibatch, ts, shuffled)

    keys = jax.random.split(key, cfg.epochs)
    train_state, (loss, q_mean) = jax.lax.scan(epoch, train_state, keys)
    return train_state, loss.mean(), q_mean.mean()


def update(setup: Setup, hp: HParams, tx, runner: Runner, _) -> tuple[Runner, UpdateMetrics]:
    """One update (a ``lax.scan`` body): rollout, targets, learning."""
    cfg = setup.cfg
    k_rollout, k_learn, k_carry = jax.random.split(runner.key, 3)
    runner, traj, (last_q, last_allowed), stats, epsilon = rollout(setup, hp, runner, k_rollout)
    returns = targets(setup, hp, traj, last_q, last_allowed)
    ts, loss, q_mean = learn(setup, tx, runner.train, traj, returns, k_learn)
    ts = ts.replace(
        updates=ts.updates + 1,
        env_steps=ts.env_steps + cfg.num_envs * cfg.rollout_length,
        agent_steps=ts.agent_steps + traj.active.sum(dtype=jnp.int32),
    )
    episodes, solved, return_sum, steps_sum = (s.sum() for s in stats)
    metrics = UpdateMetrics(
        agent_steps=ts.agent_steps,
        epsilon=epsilon,
        loss=loss,
        q_mean=q_mean,
        episodes=episodes,
        solved=solved,
        return_sum=return_sum,
        steps_sum=steps_sum,
    )
    return runner.replace(train=ts, key=k_carry), metrics


def evaluate(setup: Setup, params) -> tuple[jax.Array, jax.Array, jax.Array]:
    """4. Greedy episodes of ``params`` on the eval tasks: makespan, finished, coverage (n,)."""

    def q_fn(obs):
        return setup.network.apply(params, obs)

    play = jax.vmap(
        lambda t: greedy_episode(
            q_fn, setup.view_spec, True, t, setup.eval_length, setup.sequential
        )
    )
    ep = play(setup.eval_set)
    return ep.steps, ep.finished, ep.coverage


def block(setup: Setup, hp: HParams, tx, on_eval, runner: Runner, index):
    """One evaluation block (a ``lax.scan`` body): ``updates_per_eval`` updates, then a greedy
    evaluation (and with keep = "best" the better of the kept and the new network)."""
    body = functools.partial(update, setup, hp, tx)
    runner, train_metrics = jax.lax.scan(body, runner, None, setup.cfg.updates_per_eval)
    makespan, finished, cov = evaluate(setup, runner.train.params)
    ev = EvalMetrics(runner.train.agent_steps, makespan, finished, cov)
    if setup.cfg.keep == "best":
        unfinished, ratio = selection_score(makespan, finished, setup.eval_bounds)
        candidate = KeptNet(runner.train.params, unfinished, ratio, index)
        runner = runner.replace(best=keep_better(runner.best, candidate))
    if on_eval is not None:
        jax.debug.callback(on_eval, index, ev.agent_steps, makespan, finished)
    return runner, (train_metrics, ev)


def make_stages(
    cfg: PQNConfig, on_eval: Callable[..., None] | None = None
) -> tuple[Callable[..., Runner], Callable[..., tuple[Runner, Metrics]]]:
    """``init(key, hparams=None) -> Runner`` and ``run(runner, indices, hparams=None) -> (runner,
    metrics)``: ``run`` plays the evaluation blocks ``indices`` (int32 ``(n,)``: updates, then a
    greedy evaluation, per block) and returns their metrics stacked on a leading ``(n,)`` axis.
    Both are pure; the host may cut a run into calls of a few blocks (checkpoints, resumes) and
    gets the numbers of one call over all blocks (``make_train``). ``on_eval``: see
    ``make_train``."""
    setup = Setup.of(cfg)

    def init(key: jax.Array, hparams: HParams | None = None) -> Runner:
        return init_runner(setup, key, HParams.from_config(cfg) if hparams is None else hparams)

    def run(
        runner: Runner, indices: jax.Array, hparams: HParams | None = None
    ) -> tuple[Runner, Metrics]:
        hp = HParams.from_config(cfg) if hparams is None else hparams
        body = functools.partial(block, setup, hp, optimizer(cfg, hp), on_eval)
        runner, (train_metrics, eval_metrics) = jax.lax.scan(body, runner, indices)
        return runner, Metrics(train=train_metrics, eval=eval_metrics)

    return init, run


def make_train(
    cfg: PQNConfig, on_eval: Callable[..., None] | None = None
) -> Callable[..., tuple[TrainState, Metrics]]:
    """``train(key, hparams=None) -> (TrainState, Metrics)``, pure; jit and vmap it.

    ``on_eval(index, agent_steps, makespan (n,), finished (n,))``, if given, receives every greedy
    evaluation on the host as it happens (``jax.debug.callback``: optional live progress only;
    under ``vmap`` once per seed, in any order). The metrics pytree holds them all either way.
    The whole run is ``make_stages``' ``run`` over every evaluation block at once. With
    ``keep = "best"`` the kept network rides in ``make_stages``' carry (``BestRunner.best``);
    ``train`` returns the last ``TrainState`` either way.
    """
    init, run = make_stages(cfg, on_eval)

    def train(key: jax.Array, hparams: HParams | None = None) -> tuple[TrainState, Metrics]:
        runner, metrics = run(init(key, hparams), jnp.arange(cfg.num_evals), hparams)
        return runner.train, metrics

    return train


# --------------------------------------------------------------------------- host helpers


def greedy_plan(
    cfg: PQNConfig, params: dict, env_params: env.EnvParams, rescue: bool = False
) -> dict[str, np.ndarray]:
    """Host-side: the greedy flight of trained ``params`` on any ``EnvParams`` (a Table 2 map, a
    field's grid) within its ``max_steps``. Returns numpy ``positions`` (steps + 1, k, 2) (row,
    col), ``steps``, ``finished``, ``coverage``, ``bound`` (``ceil((N - 1) / k)``) and
    ``rescued`` (the steps of ``greedy_episode``'s loop rescue, with ``rescue``).

    ``view = "full"`` needs the map to fit the training canvas; ``"crop+pooled"`` flies any size.
    """
    spec = cfg.task_spec
    if cfg.view == "crop+pooled":
        spec = TaskSpec(rows=env_params.rows, cols=env_params.cols, max_uavs=cfg.max_uavs)
    else:
        spec = TaskSpec(rows=spec.rows, cols=spec.cols, max_uavs=cfg.max_uavs)
    task = task_from_params(env_params, spec)
    network = network_of(cfg)
    length = int(env_params.max_steps)

    @jax.jit
    def run(params, task):
        def q_fn(obs):
            return network.apply(params, obs)

        sequential = cfg.decisions == "sequential"
        return greedy_episode(
            q_fn, cfg.view_spec, True, task, length, sequential, rescue, done_at_reset=True
        )

    ep = run(params, task)
    k, steps = env_params.num_uavs, int(ep.steps)
    return {
        "positions": np.asarray(ep.positions)[: steps + 1, :k],
        "steps": steps,
        "finished": bool(ep.finished),
        "coverage": float(ep.coverage),
        "bound": int(counting_bound(task)),
        "rescued": int(ep.rescued),
    }


def summarize(cfg: PQNConfig, metrics: Metrics) -> dict[str, np.ndarray]:
    """Host-side: the last greedy evaluation per seed (leading seed axis where vmapped)."""
    ev = jax.tree.map(np.asarray, metrics.eval)
    names, tasks = eval_tasks(cfg)
    return {
        "names": np.array(names),
        "bound": np.asarray(jax.vmap(counting_bound)(tasks)),
        "makespan": ev.makespan[..., -1, :],
        "finished": ev.finished[..., -1, :],
        "coverage": ev.coverage[..., -1, :],
        "agent_steps": ev.agent_steps[..., -1],
    }
