"""Guards before and after a run: memory estimate and check, non-finite report (host only).

``estimate_run_bytes`` takes the training state's bytes from ``jax.eval_shape`` of
``make_stages``' ``init`` (exact, nothing allocated) and adds the working set of one compiled
chunk: the run's input and output states both live (no donation), plus the float32 copies of the
replay memory and the gradients that each fit makes. The total is checked against XLA's
``memory_analysis`` of the compiled chunk within a factor of 2 in ``tests/test_guards.py``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import jax
import numpy as np

from jaxswarm.agents.paper.train import make_stages
from jaxswarm.config import TrainConfig
from jaxswarm.env.env import NUM_ACTIONS
from jaxswarm.runtime.devices import is_key

DEFAULT_FRACTION = 0.7  # of the available memory a run may plan to use
# Parts of the estimate and the ``TrainState`` field each one counts.
_PARTS = {
    "replay": "memory",
    "params": "net",
    "optimizer": "opt_state",
    "metrics": "metrics",
    "paths": "paths",
    "env": "env_state",
}


class GuardError(ValueError):
    """A run that cannot fit or went wrong; one line with what to change."""


def state_bytes(tree: Any) -> int:
    """Bytes of a pytree of arrays or ``jax.eval_shape`` structs (a typed key: its key data)."""
    total = 0
    for leaf in jax.tree.leaves(tree):
        if is_key(leaf):
            leaf = jax.eval_shape(jax.random.key_data, leaf)
        total += math.prod(leaf.shape) * np.dtype(leaf.dtype).itemsize
    return total


def estimate_run_bytes(cfg: TrainConfig, env_params: Any, seeds: int | None = None) -> dict:
    """Bytes of a run of ``seeds`` (default ``cfg.seeds``) vmapped seeds, by part.

    Keys: ``replay``, ``params``, ``optimizer``, ``metrics``, ``paths``, ``env`` (fields of the
    state), ``state`` (the whole state, per run), ``working`` (temporaries of one chunk),
    ``total``, ``per_seed``.
    """
    s = cfg.seeds if seeds is None else seeds
    init, _ = make_stages(cfg, env_params)
    shapes = jax.eval_shape(init, jax.random.key(0))  # one seed's TrainState
    per_seed = state_bytes(shapes)
    parts = {part: s * state_bytes(getattr(shapes, field)) for part, field in _PARTS.items()}
    # one fit: f32 copies of obs/next_obs, Q-values of both, targets; grads and updates
    nets = cfg.num_uavs if cfg.controller == "per-uav" else 1
    weights = sum(math.prod(leaf.shape) for leaf in jax.tree.leaves(shapes.net)) // nets
    memory_size, obs_dim = shapes.memory.obs.shape[-2:]
    fit = 4 * (2 * memory_size * obs_dim + 4 * memory_size * NUM_ACTIONS) + 3 * 4 * weights
    working_per_seed = per_seed + nets * fit  # output state + the fits of one step
    state = s * per_seed
    working = s * working_per_seed
    return {
        **parts,
        "state": state,
        "working": working,
        "total": state + working,
        "per_seed": per_seed + working_per_seed,
    }


def available_bytes(device: Any = None) -> tuple[int | None, str]:
    """Free memory of ``device`` (default the first) and where the number came from."""
    device = device or jax.local_devices()[0]
    stats = None
    if device.platform != "cpu":
        try:
            stats = device.memory_stats()
        except Exception:  # not every backend implements it
            stats = None
    if stats and "bytes_limit" in stats:
        free = int(stats["bytes_limit"]) - int(stats.get("bytes_in_use", 0))
        return free, f"{device.platform} memory_stats"
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024, "/proc/meminfo MemAvailable"
    except OSError:
        pass
    return None, "unknown"


def check_memory(
    cfg: TrainConfig,
    env_params: Any,
    available_bytes: int | None = None,
    *,
    seed_chunk: int | None = None,
    devices: int = 1,
    fraction: float = DEFAULT_FRACTION,
) -> dict:
    """Raise ``GuardError`` when a group of ``seed_chunk`` seeds (all if None), spread over
    ``devices`` devices, would need more than ``fraction`` of the free memory of one device.
    Returns the estimate (with ``available`` and ``source``) when it fits or is unknown."""
    group = min(cfg.seeds, seed_chunk or cfg.seeds)
    per_device = -(-group // devices)
    estimate = estimate_run_bytes(cfg, env_params, seeds=per_device)
    source = "given"
    if available_bytes is None:
        available_bytes, source = _available()
    estimate = {**estimate, "available": available_bytes, "source": source}
    if available_bytes is None:
        return estimate
    budget = fraction * available_bytes
    if estimate["total"] > budget:
        fit = int(budget // estimate["per_seed"]) * devices
        hint = (
            f"use --seed-chunk {fit} (or fewer seeds)"
            if fit >= 1
            else "even one seed does not fit: use a smaller map, memory_size or hidden"
        )
        raise GuardError(
            f"{group} seeds need about {_mib(estimate['total'])} per device but only "
            f"{_mib(available_bytes)} is free ({source}); {hint}"
        )
    return estimate


def _available():
    return available_bytes()


def _mib(n: float) -> str:
    return f"{n / 2**20:.1f} MiB"


def report_nonfinite(metrics: Any) -> list[tuple[int, int]]:
    """``(seed, episode)`` pairs whose episode saw a NaN/inf parameter, Q-value or loss, from
    the ``nonfinite`` metric of ``EpisodeMetrics`` with a leading seed axis ``(S, E)``."""
    flags = np.asarray(metrics.nonfinite if hasattr(metrics, "nonfinite") else metrics)
    if flags.ndim == 1:
        flags = flags[None]
    return [(int(s), int(e)) for s, e in zip(*np.nonzero(flags), strict=True)]
