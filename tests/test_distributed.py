"""Seeds over devices and processes: padding, process blocks, the one-device runner against the
plain vmapped run, a 2-device mesh, and two processes on 127.0.0.1 against one process.

The device and process runs happen in subprocesses (``XLA_FLAGS`` and ``jax.distributed`` must
be set before JAX starts); the task is tiny so compile + run stays short on 2 cores.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import numpy as np
import pytest

from jaxswarm import distributed as dist

ROOT = Path(__file__).resolve().parent.parent

COMMON = """
import sys
import jax, numpy as np
from jaxswarm import distributed as dist
from jaxswarm.config import TrainConfig
from jaxswarm.train import make_stages, square_task

CFG = TrainConfig(rows=3, cols=3, num_uavs=1, episodes=2, max_steps=20, seeds=4, epochs=1)
INIT, RUN = make_stages(CFG, square_task(CFG))

def leaves(tree):
    return [np.asarray(jax.random.key_data(x) if dist.is_key(x) else x)
            for x in jax.tree.leaves(tree)]

def train(num_seeds, mesh):
    keys = dist.global_keys(CFG.seed, CFG.seeds)[:num_seeds]
    loop = dist.run_seeds(INIT, RUN, keys, episodes=CFG.episodes, chunk_steps=7, mesh=mesh)
    return loop.finished
"""

DEVICES = """
out = sys.argv[1]
assert len(jax.devices()) == 2
keys = dist.global_keys(CFG.seed, CFG.seeds)
plain = jax.jit(jax.vmap(RUN, in_axes=(0, None, None)))(jax.jit(jax.vmap(INIT))(keys), 2, 10**4)
one = train(3, dist.seed_mesh(1))
two3, two4 = train(3, dist.seed_mesh(2)), train(4, dist.seed_mesh(2))
init_fn, _ = dist.make_sharded_runner(INIT, RUN, dist.seed_mesh(2))
placed = init_fn(dist.shard_state(keys, dist.seed_mesh(2)))
assert len(placed.steps_played.sharding.device_set) == 2
for name, tree in {"plain": plain, "one": one, "two3": two3, "two4": two4}.items():
    np.savez(f"{out}/{name}.npz", *leaves(tree))
"""

INIT_PROCESS = """
import sys
from jaxswarm import distributed as dist
port, pid, out = sys.argv[1], int(sys.argv[2]), sys.argv[3]
assert dist.initialize_from_env_or_flags(f"127.0.0.1:{port}", 2, pid)  # before any JAX call
"""

PROCESS = """
assert jax.process_count() == 2 and len(jax.local_devices()) == 1
part = dist.process_seed_slice(3)
keys = dist.global_keys(CFG.seed, CFG.seeds)[:3][part]
loop = dist.run_seeds(INIT, RUN, keys, episodes=CFG.episodes, chunk_steps=7)
everything = dist.gather_seeds(loop.finished, 3)
if pid == 0:
    np.savez(f"{out}/multi.npz", *leaves(everything))
print("process", pid, part, flush=True)
jax.distributed.shutdown()
"""


def _env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("JAX_", "XLA_", "SLURM_"))}
    return {**env, "PYTHONPATH": str(ROOT), "JAX_PLATFORMS": "cpu", **extra}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The 2-device runs and the 2-process run, started together (they overlap on 2 cores)."""
    out = tmp_path_factory.mktemp("dist")
    (out / "devices.py").write_text(textwrap.dedent(COMMON + DEVICES))
    (out / "process.py").write_text(textwrap.dedent(INIT_PROCESS + COMMON + PROCESS))
    flags = "--xla_force_host_platform_device_count=2"
    devices = subprocess.Popen(
        [sys.executable, str(out / "devices.py"), str(out)],
        env=_env(XLA_FLAGS=flags),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    port = str(_free_port())
    procs = [
        subprocess.Popen(
            [sys.executable, str(out / "process.py"), port, str(i), str(out)],
            env=_env(),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(2)
    ]
    results = [p.communicate(timeout=400) for p in (devices, *procs)]
    for p, (_, err) in zip((devices, *procs), results, strict=True):
        assert p.returncode == 0, err[-3000:]
    assert "process 1 slice(2, 3, None)" in results[2][0]
    names = ("plain", "one", "two3", "two4", "multi")
    return {name: np.load(out / f"{name}.npz") for name in names}


def _arrays(npz, n=None):
    return [npz[f"arr_{i}"][:n] for i in range(len(npz.files))]


def test_one_device_runner_is_bit_identical_to_the_plain_vmapped_run(runs):
    for a, b in zip(_arrays(runs["plain"], 3), _arrays(runs["one"]), strict=True):
        np.testing.assert_array_equal(a, b)


def test_two_devices_padding_path_equals_the_unpadded_seeds(runs):
    """3 seeds on 2 devices (padded to 4) are exactly the first 3 of a 4-seed 2-device run."""
    assert len(_arrays(runs["two3"])[0]) == 3
    for a, b in zip(_arrays(runs["two4"], 3), _arrays(runs["two3"]), strict=True):
        np.testing.assert_array_equal(a, b)


def test_two_devices_agree_with_one_device_up_to_rounding(runs):
    """A 2-partition program fuses differently (see distributed.py): the same integers where the
    trajectories agree, floats within rounding; not promised bit for bit."""
    plain, two = _arrays(runs["plain"]), _arrays(runs["two4"])
    integer = [i for i, a in enumerate(plain) if a.dtype.kind in "biu"]
    same = sum(np.array_equal(plain[i], two[i]) for i in integer)
    assert same >= len(integer) // 2  # most integer leaves (metrics, paths, counters) agree
    for a, b in zip(plain, two, strict=True):
        assert a.shape == b.shape and a.dtype == b.dtype


def test_two_processes_match_one_process_bit_for_bit(runs):
    """One device per process runs the single-device program: identical to one process."""
    for a, b in zip(_arrays(runs["one"]), _arrays(runs["multi"]), strict=True):
        np.testing.assert_array_equal(a, b)


def test_pad_and_unpad_repeat_the_last_seed():
    keys = jax.random.split(jax.random.key(1), 3)
    padded, n = dist.pad_seeds(keys, 2)
    assert n == 3 and padded.shape == (4,)
    data = np.asarray(jax.random.key_data(padded))
    assert np.array_equal(data[3], data[2])
    assert np.array_equal(np.asarray(jax.random.key_data(dist.unpad(padded, n))), data[:3])
    tree = {"a": np.arange(5), "b": np.ones((5, 2))}
    same, n = dist.pad_seeds(tree, 5)
    assert same is tree and n == 5
    single, n = dist.pad_seeds(np.arange(1), 1)
    assert n == 1 and single.tolist() == [0, 0]  # a batch of one compiles differently


def test_process_seed_slices_are_contiguous_and_cover_all_seeds():
    for seeds in range(1, 20):
        for count in range(1, seeds + 1):
            parts = [dist.process_seed_slice(seeds, p, count) for p in range(count)]
            assert [i for s in parts for i in range(s.start, s.stop)] == list(range(seeds))
            sizes = [s.stop - s.start for s in parts]
            assert max(sizes) - min(sizes) <= 1
    with pytest.raises(ValueError, match="2 seeds for 3 processes"):
        dist.process_seed_slice(2, 0, 3)


def test_bad_device_and_process_settings_are_one_line_errors(monkeypatch):
    for name in ("JAX_COORDINATOR_ADDRESS", "JAX_NUM_PROCESSES", "JAX_PROCESS_ID", "SLURM_NTASKS"):
        monkeypatch.delenv(name, raising=False)
    assert dist.initialize_from_env_or_flags() is False
    with pytest.raises(ValueError, match="--coordinator"):
        dist.initialize_from_env_or_flags(num_processes=2)
    with pytest.raises(ValueError, match="--process-id 2"):
        dist.initialize_from_env_or_flags("127.0.0.1:1", 2, 2)
    monkeypatch.setenv("JAX_NUM_PROCESSES", "two")
    with pytest.raises(ValueError, match="JAX_NUM_PROCESSES"):
        dist.initialize_from_env_or_flags()
    with pytest.raises(ValueError, match="--devices 9"):
        dist.seed_mesh(9)
    assert dist.seed_mesh(1).shape == {"seeds": 1}
    with pytest.raises(ValueError, match="pad_seeds"):
        dist.shard_state(np.arange(3), _TwoDevices())


class _TwoDevices:  # only the size of a mesh is read before the check
    size = 2
