"""PQN runs through the one runner: cut into blocks, checkpointed, resumed, split over devices and
seed chunks; the same numbers as one uninterrupted run, bit for bit."""

from __future__ import annotations

import chex
import jax
import numpy as np
import pytest

from jaxswarm.agents.pqn import pqn
from jaxswarm.runtime.pqn_training import eval_progress, run_pqn
from jaxswarm.runtime.training import Checkpointing, ResumeError
from jaxswarm.store import checkpoint as ckpt
from tests.test_pqn import TINY

CFG = TINY.replace(total_agent_steps=8 * 4 * 2 * 6, eval_every=2, seeds=2)  # 3 evaluation blocks


def same(a, b) -> None:
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


@pytest.fixture(scope="module")
def whole():
    return run_pqn(CFG)


def test_blocks_with_checkpoints_give_the_numbers_of_one_run(whole, tmp_path):
    assert CFG.num_evals == 3
    cut = run_pqn(CFG, checkpointing=Checkpointing(tmp_path, every_chunks=1, resume="never"))
    same((cut.state, cut.metrics), (whole.state, whole.metrics))
    assert ckpt.latest_checkpoint(tmp_path) is not None and cut.resumed_from_chunk is None


def test_blocks_agree_with_one_jitted_call_of_make_train_to_float32_rounding(whole):
    """``jit(vmap(make_train))`` is one XLA program for the whole run, the blocks another: the
    same computation, summed in other orders here and there."""
    keys = jax.random.split(jax.random.key(CFG.seed), CFG.seeds)
    state, metrics = jax.jit(jax.vmap(pqn.make_train(CFG)))(keys)
    chex.assert_trees_all_close(state.params, whole.state.params, rtol=1e-4, atol=1e-6)
    np.testing.assert_array_equal(metrics.eval.agent_steps, whole.metrics.eval.agent_steps)


def _killed_after(folder, chunks: int) -> None:
    """Leave only the checkpoints of the first ``chunks`` calls: as if killed in the next."""
    for path in ckpt.list_checkpoints(folder):
        if int(path.stem.split("-")[1]) > chunks:
            path.unlink()


def test_a_run_stopped_after_two_blocks_resumes_to_the_same_numbers(whole, tmp_path):
    run_pqn(CFG, checkpointing=Checkpointing(tmp_path, every_chunks=1, resume="never"))
    _killed_after(tmp_path, 2)
    seen = []
    again = Checkpointing(tmp_path, every_chunks=1, resume="required")
    resumed = run_pqn(CFG, checkpointing=again, log=seen.append)
    assert resumed.resumed_from_chunk == 2 and "(chunk 2)" in seen[0]
    same((resumed.state, resumed.metrics), (whole.state, whole.metrics))


def test_seed_chunks_resume_inside_a_later_group_and_report_every_evaluation(tmp_path):
    """One seed per group (each its own vmap of one): killed in the second group's last block,
    the resumed run gives the uninterrupted chunked run's numbers bit for bit; the progress
    reader sees every evaluation of both groups."""
    seen = []

    def on_chunk(loop):
        got = eval_progress(loop)
        seen.append((got.blocks, got.index, len(got.makespan)))

    straight = run_pqn(CFG, seed_chunk=1, on_chunk=on_chunk)
    assert seen == [(1, 0, 1), (2, 1, 1), (3, 2, 1), (4, 2, 1), (5, 2, 1), (6, 2, 2)]
    assert straight.metrics.eval.makespan.shape[:2] == (CFG.seeds, CFG.num_evals)
    run_pqn(CFG, seed_chunk=1, checkpointing=Checkpointing(tmp_path, every_chunks=1))
    _killed_after(tmp_path, 5)
    again = Checkpointing(tmp_path, every_chunks=1, resume="required")
    resumed = run_pqn(CFG, seed_chunk=1, checkpointing=again, log=lambda line: None)
    assert resumed.resumed_from_chunk == 5
    same((resumed.state, resumed.metrics), (straight.state, straight.metrics))
    with pytest.raises(ResumeError, match="--seed-chunk 1"):
        run_pqn(CFG, checkpointing=Checkpointing(tmp_path, resume="required"))


def test_resume_refuses_another_config_or_no_checkpoint_and_if_matching_starts_afresh(tmp_path):
    with pytest.raises(ResumeError, match="no checkpoint"):
        run_pqn(CFG, checkpointing=Checkpointing(tmp_path, resume="required"))
    run_pqn(CFG, checkpointing=Checkpointing(tmp_path, every_chunks=1))
    other = CFG.replace(learning_rate=1e-3)
    with pytest.raises(ResumeError, match="other settings .*learning_rate"):
        run_pqn(other, checkpointing=Checkpointing(tmp_path, resume="required"))
    fresh = run_pqn(other, checkpointing=Checkpointing(tmp_path, resume="if_matching"))
    assert fresh.resumed_from_chunk is None
    ckpt.latest_checkpoint(tmp_path).write_bytes(b"torn")
    with pytest.raises(ResumeError, match="not a readable checkpoint"):
        run_pqn(CFG, checkpointing=Checkpointing(tmp_path, resume="required"))
