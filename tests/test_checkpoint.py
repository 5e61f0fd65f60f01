"""Checkpoints: exact round trip, split runs equal straight runs bit for bit, a run killed with
SIGKILL resumes to the uninterrupted result, and no torn file ever replaces a good one."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm.agents.paper.train import make_stages, square_params_of
from jaxswarm.config import TrainConfig
from jaxswarm.runtime import devices as dist
from jaxswarm.store import checkpoint as ckpt
from tests.conftest import assert_trees_equal, subprocess_env


def test_round_trip_keeps_keys_dtypes_and_meta(tmp_path):
    state = {
        "key": jax.random.split(jax.random.key(3), 2),
        "flags": np.array([[True, False]]),
        "count": jnp.int32(7),
        "opt": (jnp.ones((2, 3), jnp.float32), ()),
    }
    meta = {"config": {"episodes": 3, "controller": "per-uav"}, "recipe": {"kind": "square"}}
    path = ckpt.save_checkpoint(tmp_path / "a.msgpack", state, meta)
    restored, meta_back = ckpt.load_checkpoint(path, state)
    assert meta_back == meta
    assert dist.is_key(restored["key"])
    assert_trees_equal(state, restored)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.msgpack"]  # no temp left over


def test_wrong_template_and_torn_file_are_one_line_errors(tmp_path):
    path = ckpt.save_checkpoint(tmp_path / "a.msgpack", {"w": np.zeros((2, 3))}, {})
    with pytest.raises(ckpt.CheckpointError, match="shape"):
        ckpt.load_checkpoint(path, {"w": np.zeros((2, 4))})
    torn = tmp_path / "torn.msgpack"
    torn.write_bytes(path.read_bytes()[:-7])
    with pytest.raises(ckpt.CheckpointError, match="torn.msgpack") as caught:
        ckpt.load_checkpoint(torn, {"w": np.zeros((2, 3))})
    assert "\n" not in str(caught.value)


def test_failed_write_never_replaces_a_good_checkpoint(tmp_path, monkeypatch):
    run_dir = tmp_path / "run"
    good = ckpt.save_checkpoint(ckpt.checkpoint_path(run_dir, 3), {"w": np.ones(4)}, {"n": 3})
    # a crash mid-write: leaves a partial temp file beside the checkpoints
    (good.parent / ".ckpt-00000009.msgpack.x.tmp").write_bytes(b"\x85partial")
    (good.parent / "ckpt-00000009.msgpack.tmp").write_bytes(b"\x85partial")

    def boom(fd):
        raise OSError("disk full")

    monkeypatch.setattr(os, "fsync", boom)
    with pytest.raises(OSError, match="disk full"):
        ckpt.save_checkpoint(good, {"w": np.zeros(4)}, {"n": 4})
    monkeypatch.undo()
    assert ckpt.latest_checkpoint(run_dir) == good
    state, meta = ckpt.load_checkpoint(good, {"w": np.zeros(4)})
    assert meta == {"n": 3} and np.array_equal(state["w"], np.ones(4))
    assert len(list(good.parent.glob(".ckpt-00000003*"))) == 0  # its own temp was removed


def test_latest_and_prune_per_process(tmp_path):
    for n in (1, 5, 12):
        ckpt.save_checkpoint(ckpt.checkpoint_path(tmp_path, n), {"n": np.int32(n)}, {})
        ckpt.save_checkpoint(ckpt.checkpoint_path(tmp_path, n + 1, (1, 2)), {"n": np.int32(n)}, {})
    assert ckpt.latest_checkpoint(tmp_path).name == "ckpt-00000012.msgpack"
    assert ckpt.latest_checkpoint(tmp_path, (1, 2)).name == "ckpt-00000013-p1of2.msgpack"
    assert ckpt.latest_checkpoint(tmp_path / "none") is None
    ckpt.prune_checkpoints(tmp_path, keep=2)
    assert [p.name for p in ckpt.list_checkpoints(tmp_path)] == [
        "ckpt-00000005.msgpack",
        "ckpt-00000012.msgpack",
    ]
    assert len(ckpt.list_checkpoints(tmp_path, (1, 2))) == 3


@pytest.mark.slow
@pytest.mark.parametrize(("controller", "uavs"), [("global", 1), ("per-uav", 2)])
def test_five_save_load_five_equals_ten_straight(controller, uavs, tmp_path):
    cfg = TrainConfig(rows=3, cols=3, num_uavs=uavs, episodes=10, max_steps=20, seeds=2, epochs=1)
    cfg = cfg.replace(controller=controller)
    init, run = make_stages(cfg, square_params_of(cfg))
    start = jax.jit(jax.vmap(init))(dist.global_keys(0, 2))
    vrun = jax.jit(jax.vmap(run, in_axes=(0, None, None)))
    straight = vrun(start, 10, 10_000)
    half = vrun(start, 5, 10_000)
    assert np.all(np.asarray(half.episode) == 5)
    path = ckpt.save_checkpoint(tmp_path / "half.msgpack", half, {"config": cfg.to_dict()})
    template = jax.eval_shape(jax.vmap(init), dist.global_keys(0, 2))
    loaded, meta = ckpt.load_checkpoint(path, template)
    assert meta["config"]["controller"] == controller
    assert_trees_equal(half, loaded)
    resumed = vrun(loaded, 10, 10_000)
    assert_trees_equal(straight, resumed)
    assert np.all(np.asarray(resumed.episode) == 10)


SCRIPT = """
import sys, time
import jax, numpy as np
from jaxswarm.store import checkpoint as ckpt
from jaxswarm.runtime import devices as dist
from jaxswarm.config import TrainConfig
from jaxswarm.agents.paper.train import make_stages, square_params_of
from jaxswarm.runtime.learners import paper_stages

run_dir, slow = sys.argv[1], float(sys.argv[2])
cfg = TrainConfig(rows=3, cols=3, num_uavs=1, episodes=12, max_steps=20, seeds=3, epochs=1)
init, run = make_stages(cfg, square_params_of(cfg))
keys = dist.global_keys(cfg.seed, cfg.seeds)
latest = ckpt.latest_checkpoint(run_dir)
resume = None
if latest is not None:
    resume, meta = dist.load_loop(latest, init, keys, seed_chunk=2)
    assert meta["config"] == cfg.to_dict()
    print("resumed", latest.name, flush=True)

def on_chunk(loop):
    dist.save_loop(run_dir, loop, {"config": cfg.to_dict()}, seed_chunk=2)
    time.sleep(slow)

runner = dist.SeedRunner(paper_stages(cfg, square_params_of(cfg)), group=2)
loop = dist.run_seeds(runner, keys, chunk_steps=6, resume=resume, on_chunk=on_chunk)
leaves = [np.asarray(jax.random.key_data(x) if dist.is_key(x) else x)
          for x in jax.tree.leaves(loop.finished)]
np.savez(f"{run_dir}/final.npz", *leaves, executed=loop.executed, chunks=loop.chunks)
print("done", loop.chunks, flush=True)
"""


PQN_SCRIPT = """
import sys, time
from pathlib import Path
import jax, numpy as np
from jaxswarm.store import checkpoint as ckpt
from jaxswarm.runtime import devices as dist
from jaxswarm.runtime.pqn_training import run_pqn
from jaxswarm.runtime.training import Checkpointing
from tests.test_pqn import TINY

run_dir, slow = Path(sys.argv[1]), float(sys.argv[2])
cfg = TINY.replace(total_agent_steps=8 * 4 * 2 * 6, eval_every=1, seeds=3)  # 6 blocks a seed
latest = ckpt.latest_checkpoint(run_dir)
if latest is not None:
    print("resumed", latest.name, flush=True)
every = Checkpointing(run_dir, every_chunks=1, resume="if_matching")
result = run_pqn(cfg, on_chunk=lambda loop: time.sleep(slow), checkpointing=every,
                 log=lambda line: None, seed_chunk=2)
leaves = [np.asarray(jax.random.key_data(x) if dist.is_key(x) else x)
          for x in jax.tree.leaves((result.state, result.metrics))]
np.savez(f"{run_dir}/final.npz", *leaves)
print("done", flush=True)
"""


def _start(script: Path, run_dir: Path, slow: float, cache: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, str(script), str(run_dir), str(slow)],
        env=subprocess_env(cache=cache),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


@pytest.mark.slow
@pytest.mark.parametrize("learner", ["paper", "pqn"])
def test_sigkilled_run_resumes_to_the_uninterrupted_result(tmp_path, learner):
    """Either learner, through the one runner (seed chunks, checkpoints after every call)."""
    script = tmp_path / "train_chunks.py"
    script.write_text(textwrap.dedent(SCRIPT if learner == "paper" else PQN_SCRIPT))
    cache = tmp_path / "jax-cache"
    straight_dir, killed_dir = tmp_path / "straight", tmp_path / "killed"
    straight = _start(script, straight_dir, 0.0, cache)
    out, err = straight.communicate(timeout=300)
    assert straight.returncode == 0, err
    # the same run, slowed to give the kill a window (a pqn run is a dozen calls, the paper's
    # many more), killed at a random moment
    victim = _start(script, killed_dir, 0.05 if learner == "paper" else 0.4, cache)
    deadline = time.monotonic() + 240
    while ckpt.latest_checkpoint(killed_dir) is None and victim.poll() is None:
        assert time.monotonic() < deadline, "no checkpoint appeared"
        time.sleep(0.02)
    time.sleep(random.uniform(0.0, 1.5))
    victim.send_signal(signal.SIGKILL)
    victim.communicate(timeout=60)
    assert victim.returncode == -signal.SIGKILL, "the run finished before it could be killed"
    assert not (killed_dir / "final.npz").exists()
    survivor = ckpt.latest_checkpoint(killed_dir)
    assert survivor is not None
    resumed = _start(script, killed_dir, 0.0, cache)
    out, err = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, err
    assert f"resumed {survivor.name}" in out
    a, b = np.load(straight_dir / "final.npz"), np.load(killed_dir / "final.npz")
    assert sorted(a.files) == sorted(b.files)
    for name in a.files:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
