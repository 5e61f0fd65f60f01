"""Hyperparameters as leaves: a vmap over learning rates is the separate runs, in one compile."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm.agents.paper.paper import PaperHParams, hparams_from_config
from jaxswarm.agents.paper.train import make_train, square_params_of
from jaxswarm.config import TrainConfig
from tests.conftest import assert_weights_agree
from tests.xla_options import FAST_COMPILE

CFG = TrainConfig(rows=3, cols=3, num_uavs=2, episodes=3, max_steps=12, seeds=2)
LRS = (1e-3, 3e-3)
KEYS = jax.random.split(jax.random.key(0), CFG.seeds)
DISCRETE = ("solved", "steps", "visited", "valid_actions", "total_actions", "revisits", "curve")
FLOATS = ("reward", "epsilon", "loss")


def stacked(hp: PaperHParams, n: int, **values) -> PaperHParams:
    """``n`` copies of ``hp`` on a leading axis, with the named leaves set to ``values``."""
    many = jax.tree.map(lambda leaf: jnp.broadcast_to(leaf, (n, *leaf.shape)), hp)
    return many.replace(**{k: jnp.asarray(v, jnp.float32) for k, v in values.items()})


@pytest.fixture(scope="module")
def sweep():
    task = square_params_of(CFG)
    train = chex.assert_max_traces(make_train(CFG, task), n=1)
    # (lr, seed): seeds inner, learning rates outer
    run = jax.jit(jax.vmap(jax.vmap(train, (0, None)), (None, 0)), compiler_options=FAST_COMPILE)
    hps = stacked(hparams_from_config(CFG, task), len(LRS), learning_rate=LRS)
    state, metrics = run(KEYS, hps)
    again = run(KEYS, hps.replace(learning_rate=hps.learning_rate[::-1]))  # no new trace
    separate = []
    for lr in LRS:
        cfg = CFG.replace(learning_rate=lr)
        one = jax.jit(
            jax.vmap(make_train(cfg, square_params_of(cfg))), compiler_options=FAST_COMPILE
        )
        separate.append(one(KEYS))
    return state, metrics, again, separate


@pytest.mark.slow
def test_a_vmap_over_learning_rates_equals_the_separate_runs(sweep):
    """Equal up to float32 rounding, which a second vmap axis may change (its matmuls may sum in
    another order): integer metrics exactly, float metrics within rtol 1e-5, network weights
    (about 0.05-0.3 here) within atol 1e-5 but for what RMSprop does to a near-zero gradient
    (``assert_weights_agree``). Measured with jax 0.10.2: on an Intel Xeon the metrics agree to
    the bit and the weights within 8e-6; on an AMD EPYC 2 of 9,018 weights differ by 2.1e-5."""
    state, metrics, _, separate = sweep
    for i, (one_state, one_metrics) in enumerate(separate):
        for name in DISCRETE:
            got = np.asarray(getattr(metrics, name))[i]
            np.testing.assert_array_equal(got, getattr(one_metrics, name), err_msg=name)
        for name in FLOATS:
            got = np.asarray(getattr(metrics, name))[i]
            np.testing.assert_allclose(got, getattr(one_metrics, name), rtol=1e-5, err_msg=name)
        net = jax.tree.map(lambda leaf, i=i: leaf[i], state.net)
        step = LRS[i] / np.sqrt(1 - CFG.rms_decay)  # one RMSprop step at this learning rate
        assert_weights_agree(net, one_state.net, atol=1e-5, step=step)
        np.testing.assert_array_equal(state.hparams.learning_rate[i], np.float32(LRS[i]))


def test_different_learning_rates_learn_differently_in_one_trace(sweep):
    state, metrics, again, _ = sweep
    kernels = np.asarray(state.net["params"]["out"]["kernel"])  # (lr, seed, hidden, 4)
    assert not np.allclose(kernels[0], kernels[1])
    assert not np.array_equal(metrics.loss[0], metrics.loss[1])
    # the reversed sweep (traced once: assert_max_traces) gives the same runs, reversed
    chex.assert_trees_all_equal(again[1].loss[::-1], metrics.loss)
