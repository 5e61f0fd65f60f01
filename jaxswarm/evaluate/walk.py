"""The paper learner's chance baseline (jitted): uniform random moves on an experiment's square
map with its UAVs, step budget, seeds and episodes, nothing learning (Table 3's walk column)."""

from __future__ import annotations

import functools

import jax
import numpy as np

from jaxswarm.agents.rollout import make_random_walk
from jaxswarm.config import TrainConfig
from jaxswarm.env.env import square_params


@functools.lru_cache(maxsize=64)
def _walk_found(rows: int, cols: int, k: int, budget: int, seeds: int, episodes: int, seed: int):
    walk = jax.jit(jax.vmap(make_random_walk(square_params(rows, cols, k, budget), episodes)))
    m = jax.device_get(walk(jax.random.split(jax.random.key(seed), seeds)))
    solved = m.steps[m.solved]
    return m.solved.sum(axis=1), solved


def random_walk(cfg: TrainConfig) -> tuple[np.ndarray, np.ndarray]:
    """The chance baseline of an experiment (``jaxswarm.agents.rollout``): uniform random moves on
    its square map, UAVs, step budget, seeds and episodes, nothing learning.

    Returns ``(solutions per seed (seeds,), makespans of every solved episode)``. Deterministic
    (the seeds' keys are the run's) and cached per shape, so a table computes each once.
    """
    return _walk_found(
        cfg.rows, cfg.cols, cfg.num_uavs, cfg.step_budget, cfg.seeds, cfg.episodes, cfg.seed
    )
