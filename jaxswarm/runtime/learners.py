"""The learner protocol's two implementations: each learner's per-seed stages as the one runner
(``devices.SeedRunner``, ``training.run_learner``) plays them.

A learner gives ``devices.Stages``: ``init(key)``, ``run(state, until, max_steps)``, the units a
seed plays and how to read its progress. The runner owns everything else (devices, seed blocks
and chunks, checkpoints and resumes, processes, progress), once for both learners.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from jaxswarm.agents.paper.fit_kernel import bits_free_of_vmap
from jaxswarm.agents.paper.train import make_stages
from jaxswarm.agents.pqn import pqn
from jaxswarm.config import TrainConfig
from jaxswarm.env.env import EnvParams
from jaxswarm.pqn_config import PQNConfig
from jaxswarm.runtime.devices import Stages


def paper_stages(cfg: TrainConfig, env_params: EnvParams) -> Stages:
    """The paper's learner: units are episodes, ``run`` plays up to ``max_steps`` steps."""
    init, run = make_stages(cfg, env_params)
    return Stages(
        init=init,
        run=run,
        total=cfg.episodes,
        units=lambda state: state.episode,
        work=lambda state: state.steps_played,
        vmap_one=not bits_free_of_vmap(cfg),
    )


@struct.dataclass
class PQNSeed:
    """One pqn seed as the runner carries it: the learner's runner state and the metrics of
    the evaluation blocks played so far (a seed's whole record, so it checkpoints with it)."""

    runner: Any  # pqn.Runner, or pqn.BestRunner with keep = "best"
    metrics: pqn.Metrics  # leaves (num_evals, ...): block b's metrics at index b
    blocks: jax.Array  # () int32: evaluation blocks played


def pqn_stages(cfg: PQNConfig) -> Stages:
    """The pqn learner: units are evaluation blocks (updates, then a greedy evaluation), one
    block per call. A device's seeds are one ``vmap``, as its committed results were made."""
    init, run = pqn.make_stages(cfg)
    first = jnp.zeros((1,), jnp.int32)
    shapes = jax.eval_shape(lambda key: run(init(key), first)[1], jax.random.key(0))

    def init_seed(key: jax.Array) -> PQNSeed:
        metrics = jax.tree.map(
            lambda leaf: jnp.zeros((cfg.num_evals, *leaf.shape[1:]), leaf.dtype), shapes
        )
        return PQNSeed(init(key), metrics, jnp.zeros((), jnp.int32))

    def run_seed(seed: PQNSeed, until: Any, max_steps: Any) -> PQNSeed:
        del until, max_steps  # one block per call: the host never calls past the last one
        runner, part = run(seed.runner, seed.blocks[None])
        metrics = jax.tree.map(
            lambda full, new: jax.lax.dynamic_update_index_in_dim(full, new[0], seed.blocks, 0),
            seed.metrics,
            part,
        )
        return PQNSeed(runner, metrics, seed.blocks + 1)

    return Stages(
        init=init_seed,
        run=run_seed,
        total=cfg.num_evals,
        units=lambda seed: seed.blocks,
        work=lambda seed: seed.runner.train.agent_steps,
        whole_vmap=True,
    )
