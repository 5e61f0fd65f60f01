"""Seeds over devices and processes: the one-device runner against the plain mapped run, a
2-device mesh (with padding and seed chunks) and two processes on 127.0.0.1 against one device,
bit for bit; the slot layout; process blocks; bad settings.

The device and process runs happen in subprocesses (``XLA_FLAGS`` and ``jax.distributed`` must
be set before JAX starts); the task is tiny so compile + run stays short on 2 cores.
"""

from __future__ import annotations

import socket
import subprocess
import sys
import textwrap

import jax
import numpy as np
import pytest

from jaxswarm.agents.paper.fit_kernel import bits_free_of_vmap
from jaxswarm.agents.paper.train import make_stages
from jaxswarm.config import TrainConfig
from jaxswarm.runtime import devices as dist
from jaxswarm.runtime.tasks import square_task
from jaxswarm.runtime.training import RunnerCache, run_training
from tests.conftest import assert_trees_equal, subprocess_env

COMMON = """
import sys
import jax, numpy as np
from jaxswarm.runtime import devices as dist
from jaxswarm.config import TrainConfig
from jaxswarm.agents.paper.train import square_params_of
from jaxswarm.runtime.learners import paper_stages

CFG = TrainConfig(rows=3, cols=3, num_uavs=1, episodes=2, max_steps=20, seeds=4, epochs=1)
STAGES = paper_stages(CFG, square_params_of(CFG))
KEYS = dist.global_keys(CFG.seed, CFG.seeds)

def leaves(tree):
    return [np.asarray(jax.random.key_data(x) if dist.is_key(x) else x)
            for x in jax.tree.leaves(tree)]

def runner(devices, block=1):
    mesh = dist.seed_mesh(devices)
    return dist.SeedRunner(STAGES, group=4, block=block, mesh=mesh)

def train(runner, num_seeds=CFG.seeds, seed_chunk=None):
    loop = dist.run_seeds(runner, KEYS[:num_seeds], chunk_steps=7, seed_chunk=seed_chunk)
    return loop.finished
"""

DEVICES = """
out = sys.argv[1]
assert len(jax.devices()) == 2
plain = jax.jit(lambda s: jax.lax.map(lambda x: STAGES.run(x, 2, 10**4), s, batch_size=1))(
    jax.jit(jax.vmap(STAGES.init))(KEYS))
one, two, one_b2, two_b2 = runner(1), runner(2), runner(1, 2), runner(2, 2)
runs = {"plain": plain, "one": train(one), "two": train(two), "two3": train(two, 3),
        "two_chunked": train(two, seed_chunk=3), "one_b2": train(one_b2), "two_b2": train(two_b2)}
placed = two.place(KEYS, 4)
assert len(placed.state.steps_played.sharding.device_set) == 2
assert placed.state.steps_played.sharding.spec == jax.sharding.PartitionSpec("seeds")
for name, tree in runs.items():
    np.savez(f"{out}/{name}.npz", *leaves(tree))
from jaxswarm.cli import train as cli  # the same through the console entry point, 1 and 2 devices
base = ["--map", "3x3", "--uavs", "1", "--seeds", "3", "--episodes", "2", "--max-steps", "20"]
assert cli.train_main([*base, "--quiet", "--out", f"{out}/cli1"]) == 0
assert cli.train_main([*base, "--quiet", "--devices", "2", "--out", f"{out}/cli2"]) == 0
"""

INIT_PROCESS = """
import sys
from jaxswarm.runtime import devices as dist
port, pid, out = sys.argv[1], int(sys.argv[2]), sys.argv[3]
assert dist.initialize_from_env_or_flags(f"127.0.0.1:{port}", 2, pid)  # before any JAX call
"""

PROCESS = """
assert jax.process_count() == 2 and len(jax.local_devices()) == 1
part = dist.process_seed_slice(3)
keys = KEYS[:3][part]
loop = dist.run_seeds(runner(1), keys, chunk_steps=7)
everything = dist.gather_seeds(loop.finished, 3)
if pid == 0:
    np.savez(f"{out}/multi.npz", *leaves(everything))
print("process", pid, part, flush=True)
jax.distributed.shutdown()
"""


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
        env=subprocess_env(clean=True, XLA_FLAGS=flags),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    port = str(_free_port())
    procs = [
        subprocess.Popen(
            [sys.executable, str(out / "process.py"), port, str(i), str(out)],
            env=subprocess_env(clean=True),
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
    names = ("plain", "one", "two", "two3", "two_chunked", "one_b2", "two_b2", "multi")
    found = {name: np.load(out / f"{name}.npz") for name in names}
    for run in ("cli1", "cli2"):
        found[run] = {f: (out / run / f).read_bytes() for f in ("metrics.csv", "params.msgpack")}
    return found


def _arrays(npz, n=None):
    return [npz[f"arr_{i}"][:n] for i in range(len(npz.files))]


def _assert_same(a, b, n=None):
    a, b = _arrays(a, n), _arrays(b)
    assert len(a) == len(b) and len(a[0]) == len(b[0])
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


@pytest.mark.slow
def test_one_device_runner_is_bit_identical_to_the_plain_mapped_run(runs):
    _assert_same(runs["plain"], runs["one"])


@pytest.mark.slow
def test_two_devices_are_bit_identical_to_one_device(runs):
    """Each device runs the single-device executable on its shard: the same bits per seed."""
    _assert_same(runs["one"], runs["two"])
    _assert_same(runs["one_b2"], runs["two_b2"])


@pytest.mark.slow
def test_train_with_devices_2_writes_the_same_run_as_one_device(runs):
    assert runs["cli1"] == runs["cli2"]


@pytest.mark.slow
def test_padding_and_seed_chunks_over_two_devices_change_no_seed(runs):
    """3 seeds (one padded slot), and groups of 3 + 1 seeds (a device holding only padding)."""
    _assert_same(runs["one"], runs["two3"], 3)
    _assert_same(runs["one"], runs["two_chunked"])


@pytest.mark.slow
def test_two_processes_match_one_process_bit_for_bit(runs):
    """One device per process: each runs the single-device program, identical to one process."""
    _assert_same(runs["one"], runs["multi"], 3)


def test_slots_split_contiguously_and_pad_with_each_devices_last_seed():
    runner = object.__new__(dist.SeedRunner)
    runner.devices, runner.group, runner.block = ("d0", "d1"), 5, 2
    runner.width = 4  # ceil(5 / 2) = 3 per device, rounded up to a multiple of the block
    index, real = runner._slots(5)
    assert index.tolist() == [0, 1, 2, 2, 3, 4, 4, 4]
    assert real.tolist() == [0, 1, 2, 4, 5]
    index, real = runner._slots(1)  # the second device holds only padding
    assert index.tolist() == [0, 0, 0, 0, 0, 0, 0, 0] and real.tolist() == [0]
    with pytest.raises(ValueError, match="a group of 6 seeds"):
        runner._slots(6)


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


@pytest.mark.parametrize("forward", ["folded", "kernel"])
def test_a_block_of_one_is_played_unvmapped_only_where_the_bits_allow_it(forward):
    """XLA's fit rounds differently without the vmap of a block of one, so its runs keep that
    vmap (the committed rows were made with it); the kernel's bits are the same either way, and
    its runs drop it. Either way a run gives the bits of the plain vmapped block of one."""
    cfg = TrainConfig(
        rows=3, cols=3, num_uavs=2, episodes=2, max_steps=12, seeds=2, forward=forward
    )
    task = square_task(cfg)
    cache = RunnerCache()
    result = run_training(cfg, task, devices=1, seed_block=1, cache=cache, log=lambda line: None)
    (runner,) = cache.entries.values()
    assert runner.vmap_one is (forward == "folded")
    init, run = make_stages(cfg, task.env_params)
    states = jax.jit(jax.vmap(init))(dist.global_keys(cfg.seed, cfg.seeds))
    vmapped = jax.jit(lambda s: jax.lax.map(lambda x: run(x, cfg.episodes), s, batch_size=1))
    assert_trees_equal(result.state.net, vmapped(states).net)
    assert_trees_equal(result.state.metrics, vmapped(states).metrics)


def test_only_the_kernel_has_bits_free_of_the_vmap():
    for forward in ("folded", "folded-matmul", "plain"):
        assert not bits_free_of_vmap(TrainConfig(forward=forward))
    assert bits_free_of_vmap(TrainConfig(forward="kernel"))
