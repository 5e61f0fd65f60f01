"""Seed-block calibration (host only): how many seeds a CPU device vmaps together.

A device plays its seeds in blocks of ``block`` vmapped seeds, one block after another inside
one compiled call (``devices.SeedRunner``). Which width is fastest depends on the machine (how
much of a block's working set its caches hold) and on the work per seed (map, UAVs, controller,
network), and on this project's noisy 2-core machine no fixed width won every measurement
(results/bench). So ``--seed-block auto`` measures instead of guessing:

- the candidates are 1, 4 and 16, up to the seeds per device (one compilation each: at 9x9 with
  3 UAVs and five widths, 1-16, the calibration took 313 s on the 2-core machine under load 7,
  most of it compiling, and the five rates were within 14% of each other);
- each is compiled as the run will use it (the same ``SeedRunner``, every device busy) and
  plays ``steps`` steps of the same seeds, ``repeats`` times, interleaved, so that the
  machine's drift hits every candidate alike; the widest candidate's seeds serve all of them;
- the fastest median useful throughput (agent-steps of real seeds per second) wins, but only
  by a margin (``MARGIN``): a width within it of the default's is noise, and the default is kept
  (on the quiet 2-core AMD EPYC at 9x9 with 3 UAVs and 64 seeds, widths 1 and 4 measured 5,579
  and 5,631 agent-steps/s, and the headline run at width 4 was then 3% slower than at 1).

The choice is cached on disk per machine (backend, device kind, CPU model, cores, jax version)
and shape (every config field that shapes the compiled program, the devices and the seeds per
device), in ``$JAXSWARM_CACHE_DIR`` (default ``$XDG_CACHE_HOME/jaxswarm`` or
``~/.cache/jaxswarm``), ``seed_blocks.json``. Delete the file to measure again.

The width changes floating-point rounding (not the statistics), so a resumed run keeps the
width its checkpoint was made with, and a sweep keeps the platform default unless asked.
"""

from __future__ import annotations

import hashlib
import json
import statistics
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import jax
import numpy as np

from jaxswarm.agents.paper.fit_kernel import bits_free_of_vmap
from jaxswarm.config import TrainConfig
from jaxswarm.env.env import EnvParams
from jaxswarm.kernels.build import CACHE_ENV as CACHE_ENV  # the variable naming the folder
from jaxswarm.kernels.build import cache_root
from jaxswarm.runtime import devices as dist
from jaxswarm.runtime.learners import paper_stages
from jaxswarm.store.files import atomic_write_text

CACHE_NAME = "seed_blocks.json"
MAX_BLOCK = 16
STEPS = 24  # simultaneous steps per timed call
REPEATS = 3
# another width must beat the default's rate by this factor to be chosen (see the docstring)
MARGIN = 1.10
# Below this many seconds of estimated single-device work, ``auto`` keeps the default: the
# calibration's compilations (one per candidate) would cost more than any width can save.
CALIBRATE_AT_S = 120.0
# Fields of TrainConfig that do not shape the compiled program (numbers are traced leaves or
# only change how long the loop runs).
_NOT_SHAPE = frozenset({"seed", "seeds", "episodes", "max_steps", "agent_step_budget"})


def cache_file() -> Path:
    return cache_root() / CACHE_NAME


def machine_key(device: Any) -> str:
    """One string naming the machine a measurement holds for."""
    return (
        f"{device.platform} | {device.device_kind} | {dist.cpu_signature()} | "
        f"{dist.cpu_cores()} cores | jax {jax.__version__}"
    )


def shape_of(cfg: TrainConfig, params: EnvParams, devices: int, per_device: int) -> dict:
    """What a measurement depends on besides the machine (see the module docstring)."""
    static = {
        k: v
        for k, v in cfg.to_dict().items()
        if k not in _NOT_SHAPE and not isinstance(v, float) and v is not None
    }
    grid = list(np.asarray(params.visitable).shape)
    # width 1 unvmapped (devices.map_blocks) is another program than width 1 vmapped: a field
    # of its own, so that a cached choice for one is never taken for the other
    one = "unvmapped" if bits_free_of_vmap(cfg) else "vmapped"
    return {
        **static,
        "grid": grid,
        "devices": devices,
        "seeds_per_device": per_device,
        "block_of_one": one,
    }


def shape_key(shape: dict) -> str:
    return hashlib.sha256(json.dumps(shape, sort_keys=True).encode()).hexdigest()[:16]


def candidates(per_device: int) -> list[int]:
    """Powers of four up to ``min(MAX_BLOCK, per_device)``."""
    out, block = [], 1
    while block <= min(MAX_BLOCK, per_device):
        out.append(block)
        block *= 4
    return out


def measure(
    cfg: TrainConfig,
    params: EnvParams,
    mesh: Any,
    blocks: list[int],
    *,
    steps: int = STEPS,
    repeats: int = REPEATS,
) -> dict[int, float]:
    """Median agent-steps/s of real seeds for each width in ``blocks`` (module docstring)."""
    stages = paper_stages(cfg, params)
    width = max(blocks)
    group = width * mesh.size
    keys = dist.global_keys(cfg.seed, group)
    played: dict[int, tuple[dist.SeedRunner, dist.Group]] = {}
    for block in blocks:
        runner = dist.SeedRunner(stages, group=group, block=block, mesh=mesh)
        seeds, _ = runner.play(runner.place(keys, group), steps)  # warm: first-call costs
        played[block] = runner, seeds
    rates: dict[int, list[float]] = {block: [] for block in blocks}
    for _ in range(repeats):
        for block in blocks:
            runner, seeds = played[block]
            before = np.asarray(seeds.state.steps_played)[seeds.real]
            t0 = time.perf_counter()
            seeds, _ = runner.play(seeds, steps)
            elapsed = time.perf_counter() - t0
            done = np.asarray(seeds.state.steps_played)[seeds.real] - before
            rates[block].append(float(done.sum()) * cfg.num_uavs / elapsed)
            played[block] = runner, seeds
    return {block: statistics.median(r) for block, r in rates.items()}


def _read(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _write(path: Path, data: dict) -> None:
    """Atomically; a cache that cannot be written only costs the next run a calibration."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, json.dumps(data, indent=1, sort_keys=True) + "\n")
    except OSError:
        pass


def choose_seed_block(
    cfg: TrainConfig,
    params: EnvParams,
    mesh: Any,
    per_device: int,
    *,
    log: Callable[[str], None] = print,
    measure_fn: Callable[..., dict[int, float]] | None = None,
) -> int:
    """The calibrated width for this run (cached; see the module docstring), with one line
    saying what was chosen and why. ``measure_fn`` replaces ``measure`` (tests)."""
    blocks = candidates(per_device)
    if len(blocks) == 1:
        return 1
    device = next(iter(mesh.devices.flat))
    path = cache_file()
    machine = machine_key(device)
    shape = shape_of(cfg, params, mesh.size, per_device)
    key = shape_key(shape)
    data = _read(path)
    entry = data.get(machine, {}).get(key)
    if isinstance(entry, dict) and entry.get("block") in blocks:
        log(f"seed block: {entry['block']} (calibrated {entry['measured']}, cached in {path})")
        return int(entry["block"])
    log(f"seed block: calibrating widths {', '.join(map(str, blocks))} on {mesh.size} device(s)")
    rates = (measure_fn or measure)(cfg, params, mesh, blocks)
    default = blocks[0]  # 1: the CPU default (accelerators never calibrate)
    best = max(blocks, key=lambda b: rates[b])
    kept = best != default and rates[best] < MARGIN * rates[default]
    best = default if kept else best
    shown = ", ".join(f"{b}: {rates[b]:,.0f}" for b in blocks)
    why = f"; none beats {default} by {MARGIN - 1:.0%}" if kept else ""
    log(f"seed block: {best} (agent-steps/s by width: {shown}{why}; cached in {path})")
    entry = {
        "block": best,
        "rates": {str(b): rates[b] for b in blocks},
        "shape": shape,
        "measured": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
    }
    data = _read(path)  # another process may have written meanwhile
    data.setdefault(machine, {})[key] = entry
    _write(path, data)
    return best
