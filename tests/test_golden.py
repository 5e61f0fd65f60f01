"""Golden runs: a refactor of the learner or the loop must not change a single bit.

The pins are the sha256 of every ``EpisodeMetrics`` leaf (field order, raw bytes) and of the
final networks (``flax.serialization.to_bytes``) of tiny vmapped runs with jax 0.10.2 on x86-64.
They were first recorded from the code before the hyperparameters became leaves (commit 46c0786)
and re-recorded once, on purpose, when the presets' behaviour changed (the as-coded position
and third channels, the early end of a covering step, terminal flags of a step that covers the
map, the paper's printed constants). The refactor of that change was checked against the old
pins first: with the old terminal rule put back, the paper pin was unchanged. XLA's CPU code
generation may differ with another jaxlib or CPU: re-record the pins there from the commit that
recorded them, never from the code under test.
"""

from __future__ import annotations

import hashlib

import jax
import numpy as np
import pytest
from flax import serialization

from jaxswarm.config import CONFIGS_DIR, TrainConfig, load_config
from jaxswarm.core.train import make_train, square_task
from tests.xla_options import FAST_COMPILE

# 4x5, 2 UAVs, 2 seeds of 2 episodes of at most 40 steps
BASE = TrainConfig(rows=4, cols=5, num_uavs=2, episodes=2, seeds=2, max_steps=40)
PINS = {  # (preset, controller): (metrics sha256[:16], networks sha256[:16])
    ("paper", "global"): ("3fae0097af7fb65e", "116b46a84c78a279"),
    ("original-code", "per-uav"): ("e81d55c110008ae6", "aa7c0486f2f7e8c0"),
    ("original-code", "global"): ("b4aaf646e8612274", "8a8cb4fb61bd1f91"),  # a new net each episode
}


def digest(tree) -> str:
    h = hashlib.sha256()
    for leaf in jax.tree.leaves(tree):
        h.update(np.asarray(leaf).tobytes())
    return h.hexdigest()[:16]


@pytest.mark.parametrize("preset, controller", sorted(PINS))
def test_golden_run_is_bit_identical(preset, controller):
    cfg = load_config(CONFIGS_DIR / f"{preset}.toml", BASE.replace(controller=controller))
    train = jax.jit(jax.vmap(make_train(cfg, square_task(cfg))), compiler_options=FAST_COMPILE)
    state, metrics = train(jax.random.split(jax.random.key(0), cfg.seeds))
    nets = hashlib.sha256(serialization.to_bytes(state.net)).hexdigest()[:16]
    assert (digest(metrics), nets) == PINS[preset, controller], (
        f"{preset} {controller}: results changed (jax {jax.__version__}; see the docstring)"
    )
