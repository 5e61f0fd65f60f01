"""Exploration-free evaluation: a trained network flies one episode greedily and learns nothing.

Training counts (Table 3) mix the network's choices with epsilon-greedy exploration. Here every
UAV takes ``argmax Q`` of its own input, as in training (same inputs, same network layout, the
same moves judged against the start-of-step state by ``env.step``). The environment and the
greedy policy are deterministic, so one episode per trained network says all there is to say.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

from jaxswarm import env
from jaxswarm.config import TrainConfig
from jaxswarm.learner import allowed_actions, observe, select_action
from jaxswarm.network import apply_collapsed
from jaxswarm.random_walk import Outcome, play


def make_greedy_episode(cfg: TrainConfig, env_params: env.EnvParams) -> Callable[[dict], Outcome]:
    """``play(net) -> Outcome`` of one greedy episode (scalar leaves; vmap over seeds).

    ``net`` is ``TrainState.net``: one network, or with ``controller = "per-uav"`` leaves with a
    leading ``(num_uavs,)`` axis. The step budget is ``cfg.step_budget``, as in training.
    """
    k = env_params.num_uavs
    if k != cfg.num_uavs:
        raise ValueError(f"task has {k} UAVs but the config says num_uavs = {cfg.num_uavs}")
    budget = cfg.step_budget
    params = env_params.replace(max_steps=jnp.asarray(budget, jnp.int32))

    def act(net, state: env.EnvState, uav):
        obs = observe(state.visited, state.positions, uav, params, cfg)
        q = apply_collapsed(net, obs.astype(jnp.float32), cfg.head)
        allowed = allowed_actions(state.positions[uav], params) if cfg.mask_invalid else None
        # training's own action choice with epsilon 0: the key's draws are never used
        return select_action(jax.random.key(0), q, jnp.zeros(()), allowed)

    net_axis = 0 if cfg.controller == "per-uav" else None
    actions = jax.vmap(act, in_axes=(net_axis, None, 0))

    def play_greedy(net: dict) -> Outcome:
        return play(params, lambda state, _: actions(net, state, jnp.arange(k)), length=budget)

    return play_greedy
