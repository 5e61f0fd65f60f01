"""PQN runs cut into blocks, checkpointed and resumed: the same numbers as one call, bit for bit."""

from __future__ import annotations

import chex
import jax
import numpy as np
import pytest

from jaxswarm.core import pqn
from jaxswarm.runtime.pqn_training import CHECKPOINT_FILE, run_pqn
from jaxswarm.runtime.training import Checkpointing, ResumeError
from tests.test_pqn import TINY

CFG = TINY.replace(total_agent_steps=8 * 4 * 2 * 6, eval_every=2, seeds=2)  # 3 evaluation blocks


def same(a, b) -> None:
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


@pytest.fixture(scope="module")
def whole():
    return run_pqn(CFG)


def test_blocks_with_checkpoints_give_the_numbers_of_one_call(whole, tmp_path):
    assert CFG.num_evals == 3
    cut = run_pqn(CFG, checkpointing=Checkpointing(tmp_path, every_chunks=1, resume="never"))
    same((cut.state, cut.metrics), (whole.state, whole.metrics))
    assert (tmp_path / CHECKPOINT_FILE).is_file() and cut.resumed_from_chunk is None


def test_blocks_agree_with_one_jitted_call_of_make_train_to_float32_rounding(whole):
    """``jit(vmap(make_train))`` is one XLA program for the whole run, the blocks another: the
    same computation, summed in other orders here and there."""
    keys = jax.random.split(jax.random.key(CFG.seed), CFG.seeds)
    state, metrics = jax.jit(jax.vmap(pqn.make_train(CFG)))(keys)
    chex.assert_trees_all_close(state.params, whole.state.params, rtol=1e-4, atol=1e-6)
    np.testing.assert_array_equal(metrics.eval.agent_steps, whole.metrics.eval.agent_steps)


def test_a_run_stopped_after_two_blocks_resumes_to_the_same_numbers(whole, tmp_path):
    # at_end=False: the last checkpoint is the one after block 2 of 3, as if killed in block 3
    first = Checkpointing(tmp_path, every_chunks=1, resume="never", at_end=False)
    run_pqn(CFG, checkpointing=first)
    seen = []
    again = Checkpointing(tmp_path, every_chunks=1, resume="required")
    resumed = run_pqn(CFG, checkpointing=again, log=seen.append)
    assert resumed.resumed_from_chunk == 2 and "resuming at evaluation 2" in seen[0]
    same((resumed.state, resumed.metrics), (whole.state, whole.metrics))


def test_resume_refuses_another_config_or_no_checkpoint_and_if_matching_starts_afresh(tmp_path):
    with pytest.raises(ResumeError, match="does not exist"):
        run_pqn(CFG, checkpointing=Checkpointing(tmp_path, resume="required"))
    run_pqn(CFG, checkpointing=Checkpointing(tmp_path, every_chunks=1))
    other = CFG.replace(learning_rate=1e-3)
    with pytest.raises(ResumeError, match="another config"):
        run_pqn(other, checkpointing=Checkpointing(tmp_path, resume="required"))
    fresh = run_pqn(other, checkpointing=Checkpointing(tmp_path, resume="if_matching"))
    assert fresh.resumed_from_chunk is None
    (tmp_path / CHECKPOINT_FILE).write_bytes(b"torn")
    with pytest.raises(ResumeError, match="not a readable checkpoint"):
        run_pqn(CFG, checkpointing=Checkpointing(tmp_path, resume="required"))
