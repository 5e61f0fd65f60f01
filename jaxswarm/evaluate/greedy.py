"""The paper learner's final networks flown greedily (jitted): no exploration, no learning."""

from __future__ import annotations

from typing import Any

import jax
import numpy as np

from jaxswarm.agents.rollout import make_greedy_episode
from jaxswarm.config import TrainConfig


def greedy_outcomes(cfg: TrainConfig, task: Any, net: dict) -> dict[str, Any]:
    """Every seed's final network flown once with no exploration and no learning.

    ``net`` is ``TrainState.net`` with a leading seed axis. The environment and a greedy policy
    are deterministic, so one episode per network is all there is (``core.rollout``). Returns
    per-seed lists ``finished``, ``makespan`` (steps played) and ``coverage`` (share of the
    visitable cells), and ``lockstep``/``untrained``: whether the greedy UAVs of this config
    get one input for all (one global network, no own-position channel, a shared start) or
    fly a network re-created after the last episode (the published code's global network).
    """
    params = task.env_params
    play = jax.jit(jax.vmap(make_greedy_episode(cfg, params)))
    outcome = jax.tree.map(np.asarray, play(net))
    cells = int(np.asarray(params.visitable).sum())
    shared_start = len({tuple(c) for c in np.asarray(params.start).tolist()}) == 1
    one_input = cfg.controller == "global" and not cfg.ego_channel and cfg.num_uavs > 1
    return {
        "finished": outcome.solved.astype(bool).tolist(),
        "makespan": outcome.steps.astype(int).tolist(),
        "coverage": (outcome.visited / cells).round(6).tolist(),
        "lockstep": bool(one_input and shared_start),
        "untrained": bool(cfg.controller == "global" and cfg.reset_global_net_each_episode),
    }
