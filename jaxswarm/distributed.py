"""Seeds across devices, processes and sequential chunks (host-side orchestration only).

Seeds are independent, so scaling out needs no communication while training:

- ``seed_mesh`` + ``make_sharded_runner``: the leading seed axis of the training state is split
  over the local devices with ``shard_map``; each device runs its own ``while_loop`` over its
  seeds (no cross-device reduction per step, no device waits for another inside a chunk).
- ``process_seed_slice``: with ``jax.distributed`` each process takes a contiguous block of the
  seeds. Keys always come from the GLOBAL seed index (``global_keys``), and blocks are padded to
  one size, so per-seed results do not depend on how the seeds were split.
- ``seed_chunks`` / ``run_seeds``: seeds run in sequential groups of vmapped seeds when all of
  them do not fit in memory at once.

Padding repeats the last seed (a duplicate does the same work, never different work) and
``unpad`` drops it. Groups are padded to one shape, so one compilation serves every group.

Reproducibility (measured on CPU, jax 0.10.2): a one-device mesh gives bit-identical results to
``jax.jit(jax.vmap(...))``; vmapped batches of 2 or more seeds give identical per-seed results
whatever the batch size, but a batch of exactly one seed does not (XLA drops the unit batch
axis and fuses differently), hence groups are padded to at least 2. A mesh of 2+ devices
compiles one multi-partition program whose fusions differ from the single-device one: per-seed
results then differ in the last bits (3e-9 in a bias after one step), and training may diverge
from there. Processes with one device each (the usual cluster layout: one process per GPU or
node) run the single-device program and are bit-identical to a one-process run.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

SEED_AXIS = "seeds"
MIN_BATCH = 2  # a vmapped batch of one seed compiles to different numerics (see above)


class DistributedError(ValueError):
    """Bad device / process settings; one line naming the flag or variable."""


# ------------------------------------------------------------------------ pytree helpers ---


def is_key(x: Any) -> bool:
    """True for a typed PRNG key array (``jax.random.key``)."""
    return hasattr(x, "dtype") and jnp.issubdtype(x.dtype, jax.dtypes.prng_key)


def _take(x, index):
    return x[index]


def pad_seeds(tree: Any, multiple: int) -> tuple[Any, int]:
    """Repeat the last seed until the leading axis is a multiple of ``multiple`` (at least
    ``MIN_BATCH``); works for a key array ``(S,)`` or a whole state. Returns ``(padded, S)``."""
    leaves = jax.tree.leaves(tree)
    if not leaves:
        raise DistributedError("pad_seeds: empty pytree")
    n = leaves[0].shape[0]
    if n < 1:
        raise DistributedError("pad_seeds: no seeds to pad")
    target = max(math.ceil(n / multiple) * multiple, MIN_BATCH)
    if target == n:
        return tree, n
    index = np.minimum(np.arange(target), n - 1)
    return jax.tree.map(lambda x: _take(x, index), tree), n


def unpad(tree: Any, n_real: int) -> Any:
    """The first ``n_real`` seeds of every leaf (drops the padding of ``pad_seeds``)."""
    return jax.tree.map(lambda x: x[:n_real], tree)


def to_host(tree: Any) -> Any:
    """Leaves as NumPy arrays (typed keys stay JAX arrays: NumPy has no key dtype)."""
    return jax.tree.map(lambda x: x if is_key(x) else np.asarray(x), tree)


def concat_seeds(trees: list[Any]) -> Any:
    """Concatenate states along the seed axis (NumPy leaves, keys with ``jnp``)."""
    if len(trees) == 1:
        return trees[0]

    def cat(*xs):
        return jnp.concatenate(xs) if is_key(xs[0]) else np.concatenate([np.asarray(x) for x in xs])

    return jax.tree.map(cat, *trees)


def slice_seeds(tree: Any, part: slice) -> Any:
    return jax.tree.map(lambda x: x[part], tree)


# ------------------------------------------------------------------------------- devices ---


def seed_mesh(num_devices: int | None = None) -> Mesh:
    """A 1-D mesh (axis ``"seeds"``) over the first ``num_devices`` local devices (all if None).

    Local devices: under ``jax.distributed`` each process shards its own block of seeds.
    """
    devices = jax.local_devices()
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


def shard_state(state: Any, mesh: Mesh) -> Any:
    """Place every leaf's leading seed axis over the mesh (its length must divide evenly)."""
    n = jax.tree.leaves(state)[0].shape[0]
    if n % mesh.size:
        raise DistributedError(f"{n} seeds do not split over {mesh.size} devices: pad_seeds first")
    return jax.device_put(state, seed_sharding(mesh))


def make_sharded_runner(
    init: Callable, run: Callable, mesh: Mesh
) -> tuple[Callable[[jax.Array], Any], Callable[[Any, Any, Any], Any]]:
    """Jitted ``init_fn(keys (S,)) -> state`` and ``run_fn(state, until_episode, max_steps)``
    over the seed axis of ``mesh`` (``S`` a multiple of ``mesh.size``: see ``pad_seeds``).

    ``shard_map`` rather than ``jit`` with shardings: under GSPMD the batched ``while_loop``'s
    stop test (``any`` over seeds) becomes a cross-device all-reduce at every step; here each
    device loops over its own seeds until they finish the chunk.
    """
    spec = P(SEED_AXIS)
    init_fn = jax.jit(jax.shard_map(jax.vmap(init), mesh=mesh, in_specs=spec, out_specs=spec))
    run_fn = jax.jit(
        jax.shard_map(
            jax.vmap(run, in_axes=(0, None, None)),
            mesh=mesh,
            in_specs=(spec, P(), P()),
            out_specs=spec,
        )
    )
    return init_fn, run_fn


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
    from jax.experimental import multihost_utils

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
    executed: int = 0  # env-steps executed, padding included: seeds x their device's slowest
    chunks: int = 0  # step chunks run so far, all groups
    live: Any = None  # the group's padded, sharded device state while it plays
    n_live: int = 0  # real seeds in ``live``

    def current_state(self) -> Any:
        """The current group's state as host arrays (None between groups)."""
        if self.live is not None:
            return to_host(unpad(self.live, self.n_live))
        return self.current


def run_seeds(
    init: Callable,
    run: Callable,
    keys: jax.Array,
    *,
    episodes: int,
    chunk_steps: int,
    mesh: Mesh | None = None,
    seed_chunk: int | None = None,
    resume: LoopState | None = None,
    on_chunk: Callable[[LoopState], None] | None = None,
) -> LoopState:
    """Train every seed of ``keys`` to the end: groups of ``seed_chunk`` seeds one after another,
    each padded and sharded over ``mesh``, played in calls of ``chunk_steps`` steps.

    ``on_chunk(loop)`` runs on the host after every call (progress, checkpoints: ``loop`` is
    consistent then; ``loop.live`` is the group's device state). ``resume`` continues from a
    snapshot. Returns the final loop state, ``loop.finished`` holding all seeds (host arrays).
    """
    mesh = mesh or seed_mesh(1)
    groups = seed_chunks(keys.shape[0], seed_chunk)
    width = max(groups[0].stop - groups[0].start, mesh.size)  # one shape for every group
    init_fn, run_fn = make_sharded_runner(init, run, mesh)
    loop = resume or LoopState(group=0)
    while loop.group < len(groups):
        part = groups[loop.group]
        n = part.stop - part.start
        start = keys[part] if loop.current is None else loop.current
        padded, _ = pad_seeds(pad_seeds(start, mesh.size)[0], width)
        state = shard_state(padded, mesh)
        state = init_fn(state) if loop.current is None else state
        loop.current, loop.live, loop.n_live = None, state, n
        while True:
            before = np.asarray(state.steps_played)
            state = run_fn(state, episodes, chunk_steps)
            delta = np.asarray(state.steps_played) - before  # waits for the chunk
            block = delta.shape[0] // mesh.size  # a device's seeds run at its slowest's pace
            loop.executed += sum(
                int(delta[a : a + block].max()) * block for a in range(0, delta.shape[0], block)
            )
            loop.chunks += 1
            loop.live = state
            over = bool((np.asarray(state.episode)[:n] >= episodes).all())
            if over:
                done = to_host(unpad(state, n))
                before_group = [] if loop.finished is None else [loop.finished]
                loop.finished = concat_seeds([*before_group, done])
                loop.live, loop.n_live = None, 0
                loop.group += 1
            if on_chunk is not None:
                on_chunk(loop)
            if over:
                break
    return loop
