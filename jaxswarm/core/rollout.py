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

from jaxswarm.config import TrainConfig
from jaxswarm.core import env
from jaxswarm.core.nets import apply_collapsed
from jaxswarm.core.paper import allowed_actions, observe, select_action, task_step_budget


class Outcome(struct.PyTreeNode):
    """How an episode ended (scalar leaves; batched episodes or seeds add leading axes)."""

    solved: jax.Array  # bool: every visitable cell visited within the budget
    steps: jax.Array  # int32: simultaneous steps played; the makespan where solved
    visited: jax.Array  # int32: visitable cells visited at the end


def play(
    params: env.EnvParams,
    choose: Callable[[env.EnvState, Any], jax.Array],
    xs: Any = None,
    length: int | None = None,
) -> Outcome:
    """One episode from ``env.reset``: ``actions = choose(state, x)`` for each ``x`` of ``xs``
    (or ``length`` times with ``x = None``), the state frozen once the episode is done."""
    _, first = env.reset(jax.random.key(0), params)  # the key is unused: the start is fixed

    def body(carry, x):
        state, done = carry
        _, moved, _, now_done, _ = env.step(x, state, choose(state, x), params)
        state = jax.tree.map(lambda old, new: jnp.where(done, old, new), state, moved)
        return (state, done | now_done), None

    (last, _), _ = jax.lax.scan(body, (first, jnp.zeros((), bool)), xs, length=length)
    return Outcome(
        solved=env.num_unvisited(last.visited, params) == 0,
        steps=last.step_count,
        visited=jnp.sum(last.visited & params.visitable, dtype=jnp.int32),
    )


def make_random_walk(params: env.EnvParams, episodes: int) -> Callable[[jax.Array], Outcome]:
    """``walk(key) -> Outcome`` of ``episodes`` independent random-walk episodes.

    Pure and unbatched in the seed: ``jax.jit(jax.vmap(walk))(keys)`` plays many seeds at once.
    The step budget is ``params.max_steps``, read here on the host as the scan's static length.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be at least 1, got {episodes}")
    budget = int(params.max_steps)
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

    def act(net, state: env.EnvState, uav):
        obs = observe(state.visited, state.positions, uav, env_params, cfg)
        q = apply_collapsed(net, obs.astype(jnp.float32), cfg.head)
        allowed = allowed_actions(state.positions[uav], env_params) if cfg.mask_invalid else None
        # training's own action choice with epsilon 0: the key's draws are never used
        return select_action(jax.random.key(0), q, jnp.zeros(()), allowed)

    net_axis = 0 if cfg.controller == "per-uav" else None
    actions = jax.vmap(act, in_axes=(net_axis, None, 0))

    def play_greedy(net: dict) -> Outcome:
        return play(env_params, lambda state, _: actions(net, state, jnp.arange(k)), length=budget)

    return play_greedy
