"""The one run path (host only): train every seed of a config on a task, with progress,
checkpoints and resumes. ``jaxswarm-train`` and ``jaxswarm-sweep`` both call ``run_training``.

The seeds of this process are cut into groups (``seed_chunk``), split over the devices of a
mesh and played ``seed_block`` vmapped seeds at a time, in calls of ``chunk_steps`` steps
(``devices.SeedRunner``). After every call the host may checkpoint the loop: every N calls
(``jaxswarm-train --checkpoint-every``) or every S seconds (the sweep). A checkpoint records the
resolved config, the task recipe, the seed range and the seed block; a resume refuses (or, for a
sweep's scratch folder, discards) a checkpoint made with anything else.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import jax
import numpy as np
from jax.experimental import multihost_utils

from jaxswarm.agents.paper.fit_kernel import FALLBACK, resolve_forward
from jaxswarm.agents.paper.train import TrainState
from jaxswarm.config import TrainConfig
from jaxswarm.runtime import calibrate, guards
from jaxswarm.runtime import devices as dist
from jaxswarm.runtime.learners import paper_stages
from jaxswarm.runtime.tasks import RunTask
from jaxswarm.store import checkpoint as ckpt

DEFAULT_CHUNK_STEPS = 200  # steps per compiled call between progress updates and checkpoints
MAX_DEFAULT_CPU_DEVICES = 8  # each device compiles its own executable: bound that cost
# One more CPU device costs one more compilation (run in a thread beside the first) and halves
# the run time: on this project's 2-core machine it paid for runs of >= ~20 s on one device
# (results/bench/README.md). The single-device time is estimated from the work:
BREAK_EVEN_S = 20.0
# cell-agent-steps per second of the paper learner on one CPU device (one agent-step's fit
# costs about proportionally to the map's cells): 9x9 with 3 UAVs ran 1,867 agent-steps/s.
CELL_AGENT_STEPS_PER_S = 81 * 1867


class ResumeError(ValueError):
    """A checkpoint that cannot be resumed with these settings; one line naming the folder."""


@dataclass(frozen=True)
class Checkpointing:
    """Where and when the loop is checkpointed, and whether a run starts from a checkpoint.

    ``resume``: ``"never"`` starts afresh; ``"required"`` (``--resume``) needs a checkpoint of
    this run's settings and refuses any other; ``"if_matching"`` (a sweep's scratch folder)
    resumes a matching checkpoint and deletes the folder's checkpoints otherwise.
    """

    folder: Path
    every_chunks: int | None = None  # save after every N compiled calls
    every_s: float | None = None  # save when S seconds have passed since the last save
    resume: Literal["never", "required", "if_matching"] = "never"
    at_end: bool = True  # also save the finished loop (a --resume of it only rewrites it)
    label: str | None = None  # how a resume names the run in its log line


@dataclass(frozen=True)
class RunResult:
    """What a training returns: all seeds' final state (host arrays) and how it was played."""

    state: TrainState  # leaves with a leading (seeds,) axis
    compile_s: float
    run_s: float  # includes the sessions before a resume
    executed_steps: int  # env-steps executed over all seeds (padding and finished seeds too)
    seed_block: int
    devices: int  # devices this process split its seeds over
    resumed_from_chunk: int | None
    cfg: TrainConfig  # the config as run: forward = "auto" made concrete (write this one)


class RunnerCache:
    """A compiled ``devices.SeedRunner`` per (config without its ``seed``, task, layout): runs
    that differ only in the base seed share one compilation. Keeps the last ``size``."""

    def __init__(self, size: int = 4):
        self.size = size
        self.entries: OrderedDict[tuple, dist.SeedRunner] = OrderedDict()
        self.compilations = 0

    def get(self, key: tuple, build: Callable[[], dist.SeedRunner]) -> dist.SeedRunner:
        if key in self.entries:
            self.entries.move_to_end(key)
            return self.entries[key]
        runner = build()
        self.compilations += 1
        self.entries[key] = runner
        while len(self.entries) > self.size:
            self.entries.popitem(last=False)
        return runner


def estimated_single_device_s(cfg: TrainConfig) -> float:
    """An upper bound of the run's seconds on one CPU device: every episode uses its budget."""
    work = cfg.seeds * cfg.episodes * cfg.step_budget * cfg.num_uavs * cfg.rows * cfg.cols
    return work / CELL_AGENT_STEPS_PER_S


def default_cpu_devices(cfg: TrainConfig, cores: int | None = None) -> int:
    """CPU devices for a run: one per core (at most 8, at most one per seed) when the run is long
    enough to pay for the extra compilations, else 1."""
    cores = dist.cpu_cores() if cores is None else cores
    if estimated_single_device_s(cfg) < BREAK_EVEN_S:
        return 1
    return max(1, min(cores, MAX_DEFAULT_CPU_DEVICES, cfg.seeds))


@dataclass(frozen=True)
class Layout:
    """Where a run's seeds go: this process's slice of the seeds, their keys (by global seed
    index), the group played at once and the mesh of devices it is split over."""

    part: slice
    keys: jax.Array  # (seeds of this process,) keys
    group: int
    mesh: Any

    @property
    def process(self) -> tuple[int, int]:
        return jax.process_index(), jax.process_count()


def layout_of(seed: int, seeds: int, devices: int | None, seed_chunk: int | None) -> Layout:
    """This process's seeds (``process_seed_slice``) in groups of ``seed_chunk`` over the first
    ``devices`` local devices (None: all, at most one per seed)."""
    part = dist.process_seed_slice(seeds)
    keys = dist.global_keys(seed, seeds)[part]
    local = part.stop - part.start
    group = min(seed_chunk or local, local)
    return Layout(part, keys, group, dist.seed_mesh(devices, seeds=group))


@dataclass(frozen=True)
class Played:
    """What ``run_learner`` returns: all seeds' final state (host arrays, leading seed axis) and
    how the seeds were played."""

    state: Any
    compile_s: float
    run_s: float  # includes the sessions before a resume
    executed: int  # the learner's work units executed over all seeds (padding included)
    seed_block: int
    devices: int
    resumed_from_chunk: int | None


def run_learner(
    stages: Callable[[], dist.Stages],
    layout: Layout,
    meta: dict[str, Any],
    *,
    seeds: int,
    seed_block: int | None = None,
    seed_chunk: int | None = None,
    chunk_steps: int | None = None,
    checkpointing: Checkpointing | None = None,
    on_chunk: Callable[[dist.LoopState], None] | None = None,
    cache: RunnerCache | None = None,
    cache_key: tuple | None = None,
    log: Callable[[str], None] = print,
) -> Played:
    """The one runner: play every seed of ``layout`` with the learner's ``stages()`` (built
    once, or taken from ``cache`` under ``cache_key``), ``seed_block`` vmapped seeds at a time,
    ``chunk_steps`` steps per compiled call, with checkpoints and resumes.

    ``meta`` identifies the run in its checkpoints (``config`` and ``recipe``: a resume refuses
    a checkpoint of other settings). ``on_chunk(loop)`` runs on the host after every call.
    Every process returns all ``seeds`` seeds' final state.
    """

    def build() -> dist.SeedRunner:
        return dist.SeedRunner(stages(), group=layout.group, block=seed_block, mesh=layout.mesh)

    if cache is None or cache_key is None:
        runner = build()
    else:
        runner = cache.get((*cache_key, layout.group, seed_block, layout.mesh.size), build)
    part, process = layout.part, layout.process
    # as a checkpoint gives it back (tuples as lists), so that a comparison means the settings
    meta = json.loads(json.dumps({**meta, "seeds": [part.start, part.stop]}))
    meta["seed_chunk"] = seed_chunk
    meta["seed_block"] = runner.block
    loop, run_before = None, 0.0  # a refused resume fails here, before any compilation
    if checkpointing is not None and checkpointing.resume != "never":
        loop, run_before = _resume(
            checkpointing, meta, runner.init, layout.keys, seed_chunk, process, log
        )
    resumed_from = None if loop is None else loop.chunks
    compile_s = runner.compile()  # 0 for a cached runner
    saver = _Saver(checkpointing, meta, seed_chunk, process, run_before)

    def after_chunk(loop: dist.LoopState) -> None:
        saver.maybe(loop)
        if on_chunk is not None:
            on_chunk(loop)

    loop = dist.run_seeds(
        runner,
        layout.keys,
        chunk_steps=chunk_steps or DEFAULT_CHUNK_STEPS,
        seed_chunk=seed_chunk,
        resume=loop,
        on_chunk=after_chunk,
    )
    if checkpointing is not None and checkpointing.at_end:
        saver.save(loop)
    run_s = saver.run_s()
    executed = loop.executed
    if process[1] > 1:
        executed = int(multihost_utils.process_allgather(np.array(executed)).sum())
    return Played(
        state=dist.gather_seeds(loop.finished, seeds),
        compile_s=compile_s,
        run_s=run_s,
        executed=executed,
        seed_block=runner.block,
        devices=layout.mesh.size,
        resumed_from_chunk=resumed_from,
    )


class _Saver:
    """``run_learner``'s checkpoints: every N calls or S seconds, each with the run seconds
    so far (those before a resume included)."""

    def __init__(self, checkpointing, meta, seed_chunk, process, run_before: float):
        self.checkpointing, self.meta = checkpointing, meta
        self.seed_chunk, self.process, self.run_before = seed_chunk, process, run_before
        self.t0 = self.last = time.perf_counter()

    def run_s(self) -> float:
        return self.run_before + time.perf_counter() - self.t0

    def save(self, loop: dist.LoopState) -> None:
        meta = {**self.meta, "run_s": self.run_s()}
        folder = self.checkpointing.folder
        dist.save_loop(folder, loop, meta, seed_chunk=self.seed_chunk, process=self.process)
        self.last = time.perf_counter()

    def maybe(self, loop: dist.LoopState) -> None:
        """Save if one is due (never between groups for a seconds-only schedule)."""
        if self.checkpointing is None:
            return
        every, seconds = self.checkpointing.every_chunks, self.checkpointing.every_s
        due = every is not None and loop.chunks % every == 0
        due |= seconds is not None and time.perf_counter() - self.last >= seconds
        if due and (loop.live is not None or every is not None):
            self.save(loop)


def run_training(
    cfg: TrainConfig,
    task: RunTask,
    *,
    devices: int | None = None,
    seed_block: int | Literal["auto"] | None = None,
    seed_chunk: int | None = None,
    chunk_steps: int | None = None,
    checkpointing: Checkpointing | None = None,
    on_chunk: Callable[[dist.LoopState], None] | None = None,
    cache: RunnerCache | None = None,
    log: Callable[[str], None] = print,
) -> RunResult:
    """Train every seed of the paper's learner ``cfg`` on ``task`` with ``run_learner``: this
    process's seeds, in groups of ``seed_chunk``, over the first ``devices`` local devices (None:
    all, at most one per seed), ``seed_block`` vmapped seeds at a time, ``chunk_steps`` steps
    per compiled call. ``seed_block``: None is the platform's default
    (``devices.default_seed_block``); ``"auto"`` calibrates it (``resolve_seed_block``).

    Returns all seeds' final state, and the config as run (``forward = "auto"`` resolved for
    the devices' platform, with a line to ``log`` saying what it chose).
    """
    layout = layout_of(cfg.seed, cfg.seeds, devices, seed_chunk)
    cfg, note = agree_forward(cfg, next(iter(layout.mesh.devices.flat)).platform)
    if note is not None:
        log(note)
    local = layout.part.stop - layout.part.start
    guards.check_memory(
        cfg.replace(seeds=local), task.env_params, seed_chunk=seed_chunk, devices=layout.mesh.size
    )
    if seed_block == "auto":
        per_device = math.ceil(layout.group / layout.mesh.size)
        seed_block = resolve_seed_block(cfg, task, layout.mesh, per_device, checkpointing, log)
    played = run_learner(
        lambda: paper_stages(cfg, task.env_params),
        layout,
        {"config": cfg.to_dict(), "recipe": task.recipe},
        seeds=cfg.seeds,
        seed_block=seed_block,
        seed_chunk=seed_chunk,
        chunk_steps=chunk_steps,
        checkpointing=checkpointing,
        on_chunk=on_chunk,
        cache=cache,
        cache_key=(cfg.replace(seed=0), json.dumps(task.recipe, sort_keys=True)),
        log=log,
    )
    return RunResult(
        state=played.state,
        compile_s=played.compile_s,
        run_s=played.run_s,
        executed_steps=played.executed,
        seed_block=played.seed_block,
        devices=played.devices,
        resumed_from_chunk=played.resumed_from_chunk,
        cfg=cfg,
    )


def agree_forward(cfg: TrainConfig, platform: str) -> tuple[TrainConfig, str | None]:
    """``resolve_forward`` for this run's platform, the same in every process: where one
    process of several cannot run the fit kernel (no compiler on its node), all of them use
    the XLA fit, so every seed is computed (and recorded, by process 0) one way. An explicit
    ``"kernel"`` off a CPU is a one-line error (the kernel is registered for CPUs only)."""
    if cfg.forward == "kernel" and platform != "cpu":
        raise ValueError(
            f"forward = 'kernel' runs on CPUs, and this run is on a {platform}: "
            "use forward = 'auto' (the default) or 'folded'"
        )
    resolved, note = resolve_forward(cfg, platform)
    if cfg.forward != "auto" or jax.process_count() == 1:
        return resolved, note
    kernel = np.asarray(multihost_utils.process_allgather(np.int32(resolved.forward == "kernel")))
    if kernel.all():
        return resolved, note
    without = ", ".join(str(i) for i in np.flatnonzero(kernel == 0))
    return cfg.replace(forward=FALLBACK), (
        f"forward: {FALLBACK} (auto: process(es) {without} cannot run the fit kernel, so every "
        "process uses the XLA fit)"
    )


def resolve_seed_block(
    cfg: TrainConfig,
    task: RunTask,
    mesh: Any,
    per_device: int,
    checkpointing: Checkpointing | None,
    log: Callable[[str], None],
) -> int | None:
    """``--seed-block auto``: the width of the checkpoint being resumed (the width changes the
    rounding); else on a CPU, for a run long enough to pay for it, the calibrated width
    (``runtime.calibrate``); else the platform's default (None). A run of several processes
    keeps the default: each would time its own devices and might choose another width."""
    if checkpointing is not None and checkpointing.resume != "never":
        folder = checkpointing.folder
        process = (jax.process_index(), jax.process_count())
        latest = ckpt.latest_checkpoint(folder, process) if folder.is_dir() else None
        saved = None if latest is None else ckpt.read_meta(latest).get("seed_block")
        if isinstance(saved, int):
            return saved
    platform = next(iter(mesh.devices.flat)).platform
    short = estimated_single_device_s(cfg) < calibrate.CALIBRATE_AT_S
    if platform != "cpu" or short or jax.process_count() > 1:
        return None
    return calibrate.choose_seed_block(cfg, task.env_params, mesh, per_device, log=log)


def _resume(
    checkpointing: Checkpointing,
    meta: dict[str, Any],
    init: Callable,
    keys: jax.Array,
    seed_chunk: int | None,
    process: tuple[int, int],
    log: Callable[[str], None],
) -> tuple[dist.LoopState | None, float]:
    """The loop state of the newest checkpoint and the run seconds spent before it."""
    folder = checkpointing.folder
    required = checkpointing.resume == "required"
    latest = ckpt.latest_checkpoint(folder, process) if folder.is_dir() else None
    if latest is None:
        if required:
            raise ResumeError(f"--resume {folder}: no checkpoint of process {process[0]} there")
        return None, 0.0
    try:
        saved = ckpt.read_meta(latest)
    except ckpt.CheckpointError as error:
        if required:
            raise ResumeError(f"--resume {folder}: {error}") from None
        shutil.rmtree(folder, ignore_errors=True)  # a scratch folder: never mixed in
        return None, 0.0
    problem = _mismatch(saved, meta)
    if problem is not None:
        if required:
            raise ResumeError(f"--resume {folder}: {problem}")
        shutil.rmtree(folder, ignore_errors=True)  # a scratch folder: never mixed in
        return None, 0.0
    try:
        loop, _ = dist.load_loop(latest, init, keys, seed_chunk=seed_chunk)
    except ckpt.CheckpointError as error:
        if required:
            raise ResumeError(f"--resume {folder}: {error}") from None
        shutil.rmtree(folder, ignore_errors=True)
        return None, 0.0
    if checkpointing.label is None:
        log(f"resuming from {latest} (chunk {loop.chunks})")
    else:
        log(f"resuming {checkpointing.label} from chunk {loop.chunks}")
    return loop, float(saved.get("run_s", 0.0))


def _mismatch(saved: dict[str, Any], meta: dict[str, Any]) -> str | None:
    """Why a checkpoint's settings differ from this run's, or None."""
    if saved.get("config") != meta["config"] or saved.get("recipe") != meta["recipe"]:
        old = saved.get("config") or {}
        changed = sorted(k for k, v in meta["config"].items() if old.get(k) != v)
        shown = [f"{k} = {old.get(k)!r} there, {meta['config'][k]!r} now" for k in changed[:3]]
        shown += ["..."] if len(changed) > 3 else []
        return (
            "the checkpoint was made with other settings "
            f"({'; '.join(shown) or 'task'}): pass the original flags"
        )
    if saved.get("seeds", meta["seeds"]) != meta["seeds"]:
        return f"the checkpoint holds seeds {saved['seeds']}, this run {meta['seeds']}"
    if saved.get("seed_chunk", meta["seed_chunk"]) != meta["seed_chunk"]:
        return f"the checkpoint was made with --seed-chunk {saved['seed_chunk']}: pass it again"
    if saved.get("seed_block", meta["seed_block"]) != meta["seed_block"]:
        return (
            f"the checkpoint was made with --seed-block {saved['seed_block']} "
            "(it changes the rounding): pass it again"
        )
    return None


def cpu_layout_note(devices: int, cfg: TrainConfig, chosen: bool) -> str:
    """One line saying how the seeds are laid out and why."""
    estimate = estimated_single_device_s(cfg)
    if not chosen:
        return f"layout: {devices} device(s) (--devices)"
    if devices == 1:
        return (
            f"layout: 1 CPU device (about {math.ceil(estimate)} s of work at most: below the "
            f"{BREAK_EVEN_S:.0f} s that pays for another compilation; --devices N to override)"
        )
    return (
        f"layout: {devices} CPU devices, one per core (up to about {math.ceil(estimate)} s of "
        "work on one; --devices 1 to opt out)"
    )
