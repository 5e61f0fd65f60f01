"""Seeds across devices, processes and sequential chunks (host-side orchestration only).

Seeds are independent, so scaling out needs no communication while training. ``SeedRunner`` is
the one way seeds are played, by ``jaxswarm-train`` (with or without devices, processes, seed
chunks and checkpoints) and by ``jaxswarm-sweep``:

- the seeds of a process are cut into sequential groups (``--seed-chunk``, else one group);
- a group is split over the local devices of a 1-D ``Mesh`` (axis ``"seeds"``) into contiguous
  blocks of one width, and its state is one global ``jax.Array`` per leaf with a
  ``NamedSharding`` over that mesh;
- each device plays its block ``block`` vmapped seeds at a time (``lax.map``, ``map_blocks``;
  a block of one seed is played without vmap where the learner's bits allow it), in calls of a
  fixed number of steps (``train.make_stages``' ``run``).

Per-seed results depend only on the seed, the config and ``block``: not on the number of
devices, processes or seed chunks, nor on checkpoints and resumes. Two measured facts shape the
design (CPU, jax 0.10.2, ``tests/test_distributed.py``):

- XLA's numerics depend on the vmap width (a batched fit is not the unbatched fit bit for bit),
  so every device plays exactly ``block`` seeds per ``lax.map`` step; a device's block is padded
  to a multiple of ``block`` by repeating its last seed (a duplicate does the same work, never
  different work) and the padding is dropped on the way out.
- One SPMD program over a mesh of 2+ devices (``shard_map``, ``jit`` with shardings or ``pmap``)
  is compiled with ``num_partitions > 1``, and XLA then rewrites a few ops differently (a
  division in the softmax/MSE backward pass stays a division instead of a multiplication by the
  reciprocal): per-seed results drift from the one-device run in the last bits (3e-9 in a bias
  after one step), then chaotically. So each device runs the single-device executable on its
  shard (``addressable_shards``), dispatched asynchronously so the devices run at once. The
  price is one compilation per device; on GPU jax's persistent compilation cache
  (``JAX_COMPILATION_CACHE_DIR``) ignores the device id, so devices 2..N load the first one's.

Processes (``jax.distributed``) each take a contiguous block of the seeds (``process_seed_slice``)
with keys from the GLOBAL seed index (``global_keys``), and ``gather_seeds`` collects them.
"""

from __future__ import annotations

import hashlib
import math
import os
import platform as host_platform
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import multihost_utils
from jax.sharding import Mesh, NamedSharding, SingleDeviceSharding
from jax.sharding import PartitionSpec as P

from jaxswarm.store import checkpoint as ckpt
from jaxswarm.store.checkpoint import is_key

SEED_AXIS = "seeds"


class DistributedError(ValueError):
    """Bad device / process settings; one line naming the flag or variable."""


# ------------------------------------------------------------------------ pytree helpers ---


def concat_seeds(trees: list[Any]) -> Any:
    """Concatenate states along the seed axis (NumPy leaves, keys with ``jnp``)."""
    if len(trees) == 1:
        return trees[0]

    def cat(*xs):
        return jnp.concatenate(xs) if is_key(xs[0]) else np.concatenate([np.asarray(x) for x in xs])

    return jax.tree.map(cat, *trees)


# ------------------------------------------------------------------------------- devices ---


CPU_FLAG = "--xla_force_host_platform_device_count"


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``; else what ``platform`` knows)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return host_platform.processor() or host_platform.machine()


def cpu_flags() -> frozenset[str]:
    """The CPU's feature flags (``/proc/cpuinfo``; empty where there is none)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                return frozenset(line.split(":", 1)[1].split())
    except OSError:
        pass
    return frozenset()


def vector_isa() -> str:
    """The widest x86 vector extension the CPU has (``avx512``, ``avx2``, ``avx``, else the
    machine's name): XLA's CPU code and the fit kernel follow it, so their last bits do too.
    One model name can hide either (an "AMD EPYC" in a VM is a Zen 3 with AVX2 or a Zen 4 with
    AVX-512)."""
    flags = cpu_flags()
    for isa, needs in (("avx512", {"avx512f"}), ("avx2", {"avx2", "fma"}), ("avx", {"avx"})):
        if needs <= flags:
            return isa
    return host_platform.machine() or "unknown"


def cpu_signature() -> str:
    """The model name, the vector extension and a hash of every feature flag: what code built
    for this CPU (XLA's, the kernel's, a calibration) is keyed by, so that hosts sharing a
    cache folder under one model name never load each other's."""
    flags = hashlib.sha256(" ".join(sorted(cpu_flags())).encode()).hexdigest()[:8]
    return f"{cpu_model()} | {vector_isa()} | flags {flags}"


def cpu_cores() -> int:
    """Cores this process may run on (its affinity mask, else the machine's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def claim_cpu_cores(count: int) -> int | None:
    """Give JAX ``count`` CPU devices, so that seeds can be split over CPU cores like over GPUs.

    XLA runs one training on a CPU device mostly on one core (its ops are small); with one
    device per core ``SeedRunner`` plays the cores' seeds at once, with unchanged per-seed
    results. Measured on 2 cores (results/bench/README.md): run time 1.9x shorter, but compile
    time 2.1x longer (one executable per device), so it pays for runs longer than a minute.
    Must run before JAX starts its backends: returns the count set, or None when it could not
    (JAX already started, as in a test session) or should not (``XLA_FLAGS`` sets a host device
    count itself). On a GPU machine it only adds CPU devices, which go unused.
    """
    if CPU_FLAG in os.environ.get("XLA_FLAGS", ""):
        return None
    try:
        jax.config.update("jax_num_cpu_devices", max(1, count))
    except RuntimeError:  # backends already initialised: keep what they have
        return None
    return max(1, count)


def seed_mesh(num_devices: int | None = None, seeds: int | None = None) -> Mesh:
    """A 1-D mesh (axis ``"seeds"``) over the first ``num_devices`` local devices (if None: all
    of them, but no more than ``seeds``, so no device holds only padding).

    Local devices: under ``jax.distributed`` each process shards its own block of seeds.
    """
    devices = jax.local_devices()
    if num_devices is None and seeds is not None:
        devices = devices[: max(1, seeds)]
    if num_devices is not None:
        if num_devices < 1 or num_devices > len(devices):
            raise DistributedError(
                f"--devices {num_devices}: this process sees {len(devices)} device(s) "
                f"({devices[0].platform}); give 1..{len(devices)}"
            )
        devices = devices[:num_devices]
    return Mesh(np.array(devices), (SEED_AXIS,))


def seed_sharding(mesh: Mesh) -> NamedSharding:
    return NamedSharding(mesh, P(SEED_AXIS))


def default_seed_block(seeds_per_device: int, platform: str | None = None) -> int:
    """Seeds vmapped together: one at a time on a CPU, all of a device's seeds on an accelerator.

    On a CPU, playing the seeds one after another inside one compiled call is about as fast per
    agent-step as one wide vmap (within about 15%, results/bench), and it spends nothing on
    seeds whose episodes have already finished, which cost a vmapped batch 21-41% in real runs.
    """
    return 1 if (platform or jax.default_backend()) == "cpu" else seeds_per_device


def map_blocks(f: Callable, xs: Any, block: int, *, vmap_one: bool = True) -> Any:
    """``lax.map(f, xs)`` over the leading (seed) axis, ``block`` seeds vmapped per step.

    ``vmap_one=False`` plays a block of one seed without any vmap. It matters for the step loop:
    a vmapped ``while_loop`` has a batched predicate even at width 1, so JAX ends every step
    with a select between the new and the old state, and XLA copies the whole state (networks,
    optimiser, memories) each step to keep the old one alive: at 9x9 and 3 UAVs with the fit
    kernel, the step was 1.1-1.3x slower for it (results/bench/kernel/README.md). The XLA fits round
    differently with and without that batch axis of one, so the layouts they recorded keep it
    (``vmap_one=True``, the default); the kernel's bits are the same either way
    (``fit_kernel.bits_free_of_vmap``, tests/test_fit_kernel.py).
    """
    if block == 1 and not vmap_one:
        return jax.lax.map(f, xs)
    return jax.lax.map(f, xs, batch_size=block)


@dataclass
class Group:
    """A group of seeds on the devices: ``state`` has global leaves sharded over the mesh,
    ``devices x width`` seeds of which ``real`` (positions, in seed order) are not padding."""

    state: Any
    real: np.ndarray

    @property
    def n(self) -> int:
        return len(self.real)

    def host(self) -> Any:
        """The real seeds' state as host arrays (typed keys rebuilt from their data)."""

        def take(x):
            if is_key(x):
                data = np.asarray(jax.random.key_data(x))[self.real]
                return jax.random.wrap_key_data(data, impl=jax.random.key_impl(x))
            return np.asarray(x)[self.real]

        return jax.tree.map(take, self.state)

    def per_seed(self, read: Callable[[Any], Any]) -> np.ndarray:
        """``read(state)`` (a per-seed array) for the real seeds only."""
        return np.asarray(read(self.state))[self.real]


@dataclass(frozen=True)
class Stages:
    """A learner as the runner plays it: the learner protocol.

    ``init(key) -> state`` and ``run(state, until, max_steps) -> state`` are pure per-seed
    stages: ``run`` advances one seed by at most ``max_steps`` of its steps and never past
    ``until`` units (the paper learner: episodes; pqn: evaluation blocks, one per call).
    ``total``: the units a seed plays. ``units(state)`` and ``work(state)`` read, per seed, the
    units done and the work executed so far (env-steps or agent-steps), for progress and for
    the executed count. ``vmap_one=False`` plays a block of one seed unvmapped (``map_blocks``;
    only where the learner's bits do not depend on it); ``whole_vmap`` plays all of a device's
    seeds as one ``vmap`` (a learner whose recorded bits were made that way).
    """

    init: Callable[[jax.Array], Any]
    run: Callable[[Any, Any, Any], Any]
    total: int
    units: Callable[[Any], Any]
    work: Callable[[Any], Any]
    vmap_one: bool = True
    whole_vmap: bool = False


class SeedRunner:
    """Plays groups of at most ``group`` seeds of a learner's ``Stages`` over the devices of
    ``mesh`` (module docstring). Every device holds ``width`` seeds (a multiple of ``block``)
    whatever the group's real size, so one compilation per device serves all groups.
    """

    def __init__(
        self,
        stages: Stages,
        *,
        group: int,
        block: int | None = None,
        mesh: Mesh | None = None,
    ):
        if group < 1:
            raise DistributedError(f"need at least one seed per group, got {group}")
        self.stages = stages
        self.mesh = mesh or seed_mesh(1)
        self.devices = tuple(self.mesh.devices.flat)
        self.group, self.total = group, stages.total
        per_device = math.ceil(group / len(self.devices))
        platform = self.devices[0].platform
        if stages.whole_vmap:
            block = per_device
        self.block = min(block or default_seed_block(per_device, platform), per_device)
        self.width = math.ceil(per_device / self.block) * self.block
        batch, run, vmap_one = self.block, stages.run, stages.vmap_one

        def blocks(state, until, max_steps):
            def one(s):
                return run(s, until, max_steps)

            if stages.whole_vmap:
                return jax.vmap(one)(state)
            return map_blocks(one, state, batch, vmap_one=vmap_one)

        self.init = stages.init  # per seed: checkpoints take their template from it
        self.vmap_one = vmap_one
        self._init_jit, self._run_jit = jax.jit(jax.vmap(stages.init)), jax.jit(blocks)
        self._compiled: dict[Any, tuple[Any, Any]] = {}

    def compile(self) -> float:
        """Compile ``init`` and ``run`` for every device ahead of time (one thread per device);
        returns the seconds it took (0 once compiled)."""
        if self._compiled:
            return 0.0
        t0 = time.perf_counter()
        key_dtype = jax.random.key(0).dtype

        def one(device):
            on = SingleDeviceSharding(device)
            keys = jax.ShapeDtypeStruct((self.width,), key_dtype, sharding=on)
            state = jax.tree.map(
                lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=on),
                jax.eval_shape(self._init_jit, keys),
            )
            init = self._init_jit.lower(keys).compile()
            return init, self._run_jit.lower(state, self.total, 1).compile()

        if len(self.devices) == 1:
            compiled = [one(self.devices[0])]
        else:
            with ThreadPoolExecutor(len(self.devices)) as pool:
                compiled = list(pool.map(one, self.devices))
        self._compiled = dict(zip(self.devices, compiled, strict=True))
        return time.perf_counter() - t0

    def _slots(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Which seed fills each of the ``devices x width`` slots, and the slots of real seeds:
        contiguous blocks of ``ceil(n / devices)`` seeds, each padded with its last seed."""
        if not 1 <= n <= self.group:
            raise DistributedError(f"a group of {n} seeds for a runner of {self.group}")
        per = math.ceil(n / len(self.devices))
        index, real = [], []
        for d in range(len(self.devices)):
            lo = d * per
            count = max(0, min(per, n - lo))
            if count == 0:  # more devices than seeds: this one only repeats the last seed
                index.append(np.full(self.width, n - 1))
                continue
            index.append(lo + np.minimum(np.arange(self.width), count - 1))
            real.append(d * self.width + np.arange(count))
        return np.concatenate(index), np.concatenate(real)

    def place(self, start: Any, n: int) -> Group:
        """A group of ``n`` seeds on the devices: ``start`` is their keys ``(n,)`` (initialised
        on the devices) or their host state (a resume)."""
        if not self._compiled:
            self.compile()
        index, real = self._slots(n)
        fresh = is_key(start)
        pieces = []
        for d, device in enumerate(self.devices):
            rows = index[d * self.width : (d + 1) * self.width]
            piece = jax.device_put(jax.tree.map(lambda x, rows=rows: x[rows], start), device)
            pieces.append(self._compiled[device][0](piece) if fresh else piece)
        return Group(self._assemble(pieces), real)

    def _assemble(self, pieces: list[Any]) -> Any:
        sharding = seed_sharding(self.mesh)

        def glue(*xs):
            shape = (len(xs) * xs[0].shape[0], *xs[0].shape[1:])
            return jax.make_array_from_single_device_arrays(shape, sharding, list(xs))

        return jax.tree.map(glue, *pieces)

    def _pieces(self, state: Any) -> list[Any]:
        """Each device's block of ``state`` (its shard: no copy)."""
        return [jax.tree.map(lambda x, d=d: _shard_on(x, d), state) for d in self.devices]

    def play(self, group: Group, max_steps: int) -> tuple[Group, int]:
        """Up to ``max_steps`` more steps on every device (dispatched to all, then one wait).

        Returns the group and the env-steps executed: a block of ``block`` vmapped seeds runs at
        its slowest seed's pace, so it executes ``block x`` that seed's steps (padding included).
        """
        before = np.asarray(self.stages.work(group.state))
        outs = [
            self._compiled[device][1](piece, self.total, max_steps)
            for device, piece in zip(self.devices, self._pieces(group.state), strict=True)
        ]
        state = self._assemble(outs)
        delta = np.asarray(self.stages.work(state)) - before  # waits for every device
        executed = int(delta.reshape(-1, self.block).max(axis=1).sum()) * self.block
        return Group(state, group.real), executed

    def finished(self, group: Group) -> bool:
        units = np.asarray(self.stages.units(group.state))[group.real]
        return bool((units >= self.total).all())


def _shard_on(x: jax.Array, device: Any) -> jax.Array:
    for shard in x.addressable_shards:
        if shard.device == device:
            return shard.data
    raise DistributedError(f"no shard of the state on {device}")


# ----------------------------------------------------------------------------- processes ---


def initialize_from_env_or_flags(
    coordinator: str | None = None,
    num_processes: int | None = None,
    process_id: int | None = None,
) -> bool:
    """Start ``jax.distributed`` from the flags, else ``JAX_COORDINATOR_ADDRESS`` /
    ``JAX_NUM_PROCESSES`` / ``JAX_PROCESS_ID``, else a cluster jax detects itself (SLURM with
    more than one task, Open MPI, ...). Returns True when more than one process takes part.

    Must run before any other JAX call of the process (jax requires it).
    """
    env = os.environ
    coordinator = coordinator or env.get("JAX_COORDINATOR_ADDRESS")
    if num_processes is None and env.get("JAX_NUM_PROCESSES"):
        num_processes = _env_int("JAX_NUM_PROCESSES")
    if process_id is None and env.get("JAX_PROCESS_ID"):
        process_id = _env_int("JAX_PROCESS_ID")
    explicit = (coordinator, num_processes, process_id)
    if any(v is not None for v in explicit):
        if coordinator is None or num_processes is None or process_id is None:
            raise DistributedError(
                "multi-process run needs all of --coordinator HOST:PORT, --num-processes N and "
                "--process-id I (or JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES, JAX_PROCESS_ID)"
            )
        if num_processes < 1 or not 0 <= process_id < num_processes:
            raise DistributedError(
                f"--process-id {process_id} must be in 0..{num_processes - 1} "
                f"(--num-processes {num_processes})"
            )
        if num_processes == 1:
            return False
        jax.distributed.initialize(
            coordinator_address=coordinator, num_processes=num_processes, process_id=process_id
        )
        return True
    if int(env.get("SLURM_NTASKS", "1")) > 1 or int(env.get("OMPI_COMM_WORLD_SIZE", "1")) > 1:
        jax.distributed.initialize()  # jax reads the cluster's own variables
        return jax.process_count() > 1
    return False


def _env_int(name: str) -> int:
    try:
        return int(os.environ[name])
    except ValueError:
        raise DistributedError(f"{name}={os.environ[name]!r} is not a whole number") from None


def process_seed_slice(
    num_seeds: int, process_id: int | None = None, num_processes: int | None = None
) -> slice:
    """The contiguous block of global seed indices this process runs (sizes differ by <= 1)."""
    p = jax.process_index() if process_id is None else process_id
    n = jax.process_count() if num_processes is None else num_processes
    if num_seeds < n:
        raise DistributedError(f"{num_seeds} seeds for {n} processes: give at least one each")
    base, extra = divmod(num_seeds, n)
    start = p * base + min(p, extra)
    return slice(start, start + base + (p < extra))


def global_keys(seed: int, num_seeds: int) -> jax.Array:
    """``(num_seeds,)`` keys by global seed index: the same split as a one-process run."""
    return jax.random.split(jax.random.key(seed), num_seeds)


def gather_seeds(local: Any, num_seeds: int) -> Any:
    """All processes' seed blocks (``process_seed_slice`` order), on every process, as host
    arrays. Every process must call it (a collective); one process: returns ``local``."""
    if jax.process_count() == 1:
        return local
    n = jax.process_count()
    block = -(-num_seeds // n)
    sizes = [process_seed_slice(num_seeds, p, n) for p in range(n)]
    impls = {}

    def encode(path, x):
        if is_key(x):
            impls[jax.tree_util.keystr(path)] = jax.random.key_impl(x)
            x = jax.random.key_data(x)
        x = np.asarray(x)
        pad = np.minimum(np.arange(block), x.shape[0] - 1)
        return x[pad]

    encoded = jax.tree_util.tree_map_with_path(encode, local)
    gathered = multihost_utils.process_allgather(encoded, tiled=False)  # (n, block, ...)

    def decode(path, x):
        x = np.concatenate([x[p, : s.stop - s.start] for p, s in enumerate(sizes)])
        impl = impls.get(jax.tree_util.keystr(path))
        return jax.random.wrap_key_data(x, impl=impl) if impl is not None else x

    return jax.tree_util.tree_map_with_path(decode, gathered)


# ------------------------------------------------------------------------ the seed loop ---


def seed_chunks(num_seeds: int, chunk: int | None) -> list[slice]:
    """Sequential groups of at most ``chunk`` seeds (one group of all seeds if None)."""
    if num_seeds < 1:
        raise DistributedError(f"need at least one seed, got {num_seeds}")
    if chunk is None or chunk >= num_seeds:
        return [slice(0, num_seeds)]
    if chunk < 1:
        raise DistributedError(f"--seed-chunk must be at least 1, got {chunk}")
    return [slice(s, min(s + chunk, num_seeds)) for s in range(0, num_seeds, chunk)]


@dataclass
class LoopState:
    """Where ``run_seeds`` stands: what a checkpoint stores.

    ``finished`` holds the seeds of the groups done (host arrays), ``current`` the group being
    played (host, unpadded; set on resume, else read through ``current_state()``).
    """

    group: int
    finished: Any = None  # state pytree of seeds [0, start of ``group``), or None
    current: Any = None  # state pytree of the seeds of ``group``, or None
    executed: int = 0  # env-steps executed, padding included (SeedRunner.play)
    chunks: int = 0  # step chunks run so far, all groups
    live: Group | None = None  # the group being played, on the devices

    def current_state(self) -> Any:
        """The current group's state as host arrays (None between groups)."""
        return self.live.host() if self.live is not None else self.current

    def per_seed(self, read: Callable[[Any], Any]) -> np.ndarray:
        """``read(state)`` over the seeds of the finished groups and the live one, in seed
        order: e.g. ``loop.per_seed(stages.units).sum()`` is the units done so far."""
        parts = [] if self.finished is None else [np.asarray(read(self.finished))]
        if self.live is not None:
            parts.append(self.live.per_seed(read))
        return np.concatenate(parts) if parts else np.zeros(0)


def run_seeds(
    runner: SeedRunner,
    keys: jax.Array,
    *,
    chunk_steps: int,
    seed_chunk: int | None = None,
    resume: LoopState | None = None,
    on_chunk: Callable[[LoopState], None] | None = None,
) -> LoopState:
    """Train every seed of ``keys`` to the end: groups of ``seed_chunk`` (default
    ``runner.group``) seeds one after another, each placed over the runner's devices and played
    in calls of ``chunk_steps`` steps.

    ``on_chunk(loop)`` runs on the host after every call (progress, checkpoints: ``loop`` is
    consistent then). ``resume`` continues from a snapshot. Returns the final loop state,
    ``loop.finished`` holding all seeds (host arrays).
    """
    groups = seed_chunks(keys.shape[0], seed_chunk or runner.group)
    runner.compile()
    loop = resume or LoopState(group=0)
    while loop.group < len(groups):
        part = groups[loop.group]
        start = keys[part] if loop.current is None else loop.current
        live = runner.place(start, part.stop - part.start)
        loop.current, loop.live = None, live
        while True:
            live, executed = runner.play(live, chunk_steps)
            loop.executed += executed
            loop.chunks += 1
            loop.live = live
            over = runner.finished(live)
            if over:
                before = [] if loop.finished is None else [loop.finished]
                loop.finished = concat_seeds([*before, live.host()])
                loop.live = None
                loop.group += 1
            if on_chunk is not None:
                on_chunk(loop)
            if over:
                break
    return loop


# ------------------------------------------------------------- the loop in checkpoints ---


def save_loop(
    run_dir: str | Path,
    loop: Any,
    meta: dict,
    *,
    seed_chunk: int | None,
    process: tuple[int, int] = (0, 1),
    keep: int = 2,
) -> Path:
    """Checkpoint a ``distributed.LoopState`` (finished groups and the group being played) with
    ``meta`` (config, recipe, ...) into ``run_dir/checkpoints``; keeps the newest ``keep``."""
    current = loop.current_state()
    state = {"finished": loop.finished, "current": current}
    state = {name: part for name, part in state.items() if part is not None}
    counts = {name: int(jax.tree.leaves(part)[0].shape[0]) for name, part in state.items()}
    loop_meta = {
        "group": loop.group,
        "executed": loop.executed,
        "chunks": loop.chunks,
        "seed_chunk": seed_chunk,
        "n_finished": counts.get("finished", 0),
        "n_current": counts.get("current", 0),
    }
    path = ckpt.save_checkpoint(
        ckpt.checkpoint_path(run_dir, loop.chunks, process), state, {**meta, "loop": loop_meta}
    )
    ckpt.prune_checkpoints(run_dir, keep, process)
    return path


def load_loop(path: str | Path, init: Any, keys: jax.Array, *, seed_chunk: int | None):
    """``(LoopState, meta)`` from a ``save_loop`` checkpoint, for ``run_seeds(resume=...)``.

    ``init`` and ``keys`` (this process's seeds) give the template; ``seed_chunk`` must be the
    one the checkpoint was written with.
    """
    meta = ckpt.read_meta(path)
    info = meta.get("loop")
    if info is None:
        raise ckpt.CheckpointError(f"{path} holds no training loop state")
    if info["seed_chunk"] != seed_chunk:
        raise ckpt.CheckpointError(
            f"{path} was written with --seed-chunk {info['seed_chunk']}: resume with the same"
        )
    if info["n_finished"] + info["n_current"] > keys.shape[0]:
        raise ckpt.CheckpointError(
            f"{path} holds {info['n_finished'] + info['n_current']} seeds, this run {keys.shape[0]}"
        )
    template = {}
    n_done = info["n_finished"]
    if n_done:
        template["finished"] = jax.eval_shape(jax.vmap(init), keys[:n_done])
    if info["n_current"]:
        part = keys[n_done : n_done + info["n_current"]]
        template["current"] = jax.eval_shape(jax.vmap(init), part)
    state, meta = ckpt.load_checkpoint(path, template)
    loop = LoopState(
        group=info["group"],
        finished=state.get("finished"),
        current=state.get("current"),
        executed=info["executed"],
        chunks=info["chunks"],
    )
    return loop, meta
