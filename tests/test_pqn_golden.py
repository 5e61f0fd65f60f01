"""Golden PQN runs: a refactor of the pqn learner or its config must not change a single bit.

Tiny runs of the two presets (``jaxswarm/presets/pqn.toml`` and ``pqn-fields.toml``), shrunk by
overrides that keep every switch the preset sets (map sampling, views, guide prior, decisions,
mixer, keep), 2 seeds vmapped. The pins are the sha256 of every metrics leaf (field order, raw
bytes) and of the final runner's networks (``flax.serialization.to_bytes`` of the last params,
and of the kept ones with ``keep = "best"``). Pinned with jax 0.10.2 on x86-64, on an AMD EPYC
with AVX-512 (``runtime.devices.vector_isa() == "avx512"``); XLA's CPU code follows the vector
extension, so another one has no pin and skips.
"""

from __future__ import annotations

import hashlib

import jax
import numpy as np
import pytest
from flax import serialization

from jaxswarm.agents.pqn import pqn
from jaxswarm.config import preset_path
from jaxswarm.pqn_config import load_pqn_config
from jaxswarm.runtime.devices import vector_isa
from tests.xla_options import FAST_COMPILE

SMALL = dict(
    num_envs=8, rollout_length=4, epochs=1, minibatches=2, width=32, depth=1, eval_every=2, seeds=2
)
SHRINK = {  # preset: overrides (2 UAV slots x 8 envs x 4 steps = 64 agent-steps an update)
    "pqn": dict(SMALL, rows=3, cols=4, num_uavs=2, max_uavs=2, total_agent_steps=4 * 64),
    "pqn-fields": dict(SMALL, rows=6, cols=7, total_agent_steps=4 * 64),
}
PINS = {  # vector extension: preset: (metrics, networks) sha256[:16]
    "avx512": {
        "pqn": ("bb0bc76b90fc3ea1", "c8d21d390f3c9471"),
        "pqn-fields": ("f48d3fe3e695d247", "9b4e6c146176b4bb"),
    },
}


def digest(tree) -> str:
    h = hashlib.sha256()
    for leaf in jax.tree.leaves(tree):
        h.update(np.asarray(leaf).tobytes())
    return h.hexdigest()[:16]


def golden_run(preset: str) -> tuple[str, str]:
    cfg = load_pqn_config(preset_path(preset), **SHRINK[preset])
    init, run = pqn.make_stages(cfg)

    def train(key):
        return run(init(key), jax.numpy.arange(cfg.num_evals, dtype=jax.numpy.int32))

    runner, metrics = jax.jit(jax.vmap(train), compiler_options=FAST_COMPILE)(
        jax.random.split(jax.random.key(0), cfg.seeds)
    )
    nets = [runner.train.params] + ([runner.best.params] if cfg.keep == "best" else [])
    return digest(metrics), hashlib.sha256(serialization.to_bytes(nets)).hexdigest()[:16]


@pytest.mark.parametrize("preset", sorted(SHRINK))
def test_pqn_preset_run_is_bit_identical(preset):
    pins = PINS.get(vector_isa())
    if pins is None:
        pytest.skip(f"no pqn pin for the vector extension {vector_isa()!r} (see the docstring)")
    got = golden_run(preset)
    assert got == pins[preset], f"{preset}: the run changed (jax {jax.__version__}): {got}"
