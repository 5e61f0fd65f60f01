"""The chance baseline of Table 3: every UAV moves uniformly at random and nothing learns.

The paper counts the training episodes that cover the map within the step budget. A learner
whose count is no better than this walk's, on the same map, UAVs and budget, shows nothing that
the budget alone did not give it. The walk plays ``env.step``, the environment the trainer plays.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from jaxswarm.agents.paper.config import TrainConfig
from jaxswarm.agents.paper.paper import (
    allowed_actions,
    next_drone_map,
    observe,
    own_drone_map,
    q_values,
    select_action,
    task_step_budget,
    visited_channel,
)
from jaxswarm.env import env


class Outcome(struct.PyTreeNode):
    """How an episode ended (scalar leaves; batched episodes or seeds add leading axes)."""

    solved: jax.Array  # bool: every visitable cell visited within the budget
    steps: jax.Array  # int32: simultaneous steps played; the makespan where solved
    visited: jax.Array  # int32: visitable cells visited at the end


def play(
    params: env.EnvParams,
    choose: Callable[..., Any],
    xs: Any = None,
    length: int | None = None,
    memo: Any = None,
) -> Outcome:
    """One episode from ``env.reset``: ``actions = choose(state, x)`` for each ``x`` of ``xs``
    (or ``length`` times with ``x = None``), the state frozen once the episode is done.

    With ``memo`` (a pytree the policy keeps across steps, such as the published code's position
    map), ``choose(state, x, memo)`` returns ``(actions, next memo)`` instead.
    """
    _, first = env.reset(jax.random.key(0), params)  # the key is unused: the start is fixed

    def body(carry, x):
        state, done, memo_now = carry
        if memo is None:
            actions, memo_next = choose(state, x), None
        else:
            actions, memo_next = choose(state, x, memo_now)
        _, moved, _, now_done, _ = env.step(x, state, actions, params)
        state, memo_next = jax.tree.map(
            lambda old, new: jnp.where(done, old, new), (state, memo_now), (moved, memo_next)
        )
        return (state, done | now_done, memo_next), None

    carry = (first, env.covered(first, params), memo)  # covered at reset: 0 steps
    (last, _, _), _ = jax.lax.scan(body, carry, xs, length=length)
    return Outcome(
        solved=env.num_unvisited(last.visited, params) == 0,
        steps=last.step_count,
        visited=jnp.sum(last.visited & params.visitable, dtype=jnp.int32),
    )


def make_random_walk(
    params: env.EnvParams, episodes: int, length: int | None = None
) -> Callable[[jax.Array], Outcome]:
    """``walk(key) -> Outcome`` of ``episodes`` independent random-walk episodes.

    Pure and unbatched in the seed: ``jax.jit(jax.vmap(walk))(keys)`` plays many seeds at once.
    The step budget is ``params.max_steps``, read here on the host as the scan's static length;
    or ``length`` steps (at least the budget: ``max_steps`` ends the episode, and the step keys
    are a prefix of a longer split, so the outcome is the same), with ``params`` traced, so that
    tasks of one shape and different budgets share a compiled program.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be at least 1, got {episodes}")
    budget = int(params.max_steps) if length is None else length
    k = params.num_uavs

    def random_moves(state: env.EnvState, step_key: jax.Array) -> jax.Array:
        del state
        return jax.random.randint(step_key, (k,), 0, env.NUM_ACTIONS)

    def episode(key: jax.Array) -> Outcome:
        return play(params, random_moves, jax.random.split(key, budget))

    def walk(key: jax.Array) -> Outcome:
        return jax.vmap(episode)(jax.random.split(key, episodes))

    return walk


def make_greedy_episode(cfg: TrainConfig, env_params: env.EnvParams) -> Callable[[dict], Outcome]:
    """``play(net) -> Outcome`` of one greedy episode (scalar leaves; vmap over seeds).

    ``net`` is ``TrainState.net``: one network, or with ``controller = "per-uav"`` leaves with a
    leading ``(num_uavs,)`` axis. The step budget is the task's ``max_steps``, as in training
    (read on the host; a ``cfg.max_steps`` that disagrees is a ``ValueError``).
    """
    budget = task_step_budget(cfg, env_params)
    k = env_params.num_uavs
    trail = cfg.positions_channel == "trail"

    def act(net, state: env.EnvState, drone_map, uav):
        position = state.positions[uav]
        seen = visited_channel(state.visited, state.step_count, env_params, cfg)
        here = drone_map if trail else env.occupancy(state.positions, state.visited)
        obs = observe(seen, here, position, env_params, cfg)
        q = q_values(net, obs.astype(jnp.float32), cfg)
        allowed = allowed_actions(position, env_params) if cfg.mask_invalid else None
        # training's own action choice with epsilon 0: the key's draws are never used
        action = select_action(jax.random.key(0), q, jnp.zeros(()), allowed)
        if not trail:
            return action, None
        move = env.judge_move(state.visited, position, action, state.revisits[uav], 0, env_params)
        return action, own_drone_map(drone_map, position, move.position, move.allowed)

    net_axis = 0 if cfg.controller == "per-uav" else None
    actions = jax.vmap(act, in_axes=(net_axis, None, None, 0))

    def play_greedy(net: dict) -> Outcome:
        def choose(state, _):
            return actions(net, state, None, jnp.arange(k))[0]

        if not trail:
            return play(env_params, choose, length=budget)

        def choose_trail(state, _, drone_map):
            chosen, copies = actions(net, state, drone_map, jnp.arange(k))
            return chosen, next_drone_map(copies)

        start = env.occupancy(env_params.start, env_params.visitable)
        return play(env_params, choose_trail, length=budget, memo=start)

    return play_greedy
