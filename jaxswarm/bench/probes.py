"""This machine: its dense f32 matmul peak (all cores and one), streaming bandwidth, CPU model,
memory, device, versions and load (``jaxswarm-bench``'s ``peak`` case and the report's header)."""

from __future__ import annotations

import json
import os
import platform
import re
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import jaxlib

from jaxswarm.bench.flops import F32
from jaxswarm.bench.timing import median_time
from jaxswarm.runtime.devices import cpu_model, vector_isa


def peak_matmul(n: int = 1024, repeats: int = 20) -> dict:
    """Dense f32 ``n x n`` matmul FLOP/s, jitted: the fastest of ``repeats`` calls (the peak is
    what the machine can do; a median of 5 swung 2.2x between two quiet runs on this host), and
    the median beside it."""
    key_a, key_b = jax.random.split(jax.random.key(0))
    a = jax.random.normal(key_a, (n, n), jnp.float32)
    b = jax.random.normal(key_b, (n, n), jnp.float32)
    dot = jax.jit(jnp.dot)
    median_s, times = median_time(lambda: dot(a, b), repeats)
    best_s = min(times)
    return {
        "case": "peak_matmul",
        "n": n,
        "flops_per_s": 2.0 * n**3 / best_s,
        "median_flops_per_s": 2.0 * n**3 / median_s,
        "run_s": best_s,
        "repeats": repeats,
        "cores": cpu_cores(),
    }


def cpu_cores() -> int | None:
    """The CPUs this process may run on, where JAX computes on the CPU (else None: the peak is
    an accelerator's)."""
    if jax.default_backend() != "cpu" or not hasattr(os, "sched_getaffinity"):
        return None
    return len(os.sched_getaffinity(0))


def peak_matmul_one_core(n: int = 1024, repeats: int = 20) -> dict | None:
    """``peak_matmul`` in a child process held to one CPU (its affinity set before JAX starts,
    so XLA's thread pool has one core): the ceiling of work that runs on one core, as one
    device's learner does. ``peak_matmul`` in this process uses every core it may run on (XLA
    splits a large matmul over its thread pool). None off the CPU, where the affinity cannot be
    set (not Linux), or where the child fails."""
    if cpu_cores() is None or not hasattr(os, "sched_setaffinity"):
        return None
    cpu = min(os.sched_getaffinity(0))
    code = (
        f"import json, os; os.sched_setaffinity(0, {{{cpu}}}); "
        "from jaxswarm.bench.probes import peak_matmul; "
        f"print(json.dumps(peak_matmul({int(n)}, {int(repeats)})))"
    )
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=False, env=env
    )
    if done.returncode != 0 or not done.stdout.strip():
        return None
    return {**json.loads(done.stdout.strip().splitlines()[-1]), "cores": 1, "cpu": cpu}


def stream_bandwidth(num_bytes: int, repeats: int = 5) -> dict:
    """Bandwidth of a jitted ``a * x + b`` over an f32 array of ``num_bytes`` (read + write).

    The update is looped ``inner`` (>= 4) times inside one jitted call on the same buffers, so
    neither dispatch nor the first-touch page faults of a fresh output array count.
    """
    n = max(1024, num_bytes // F32)
    inner = max(4, min(2000, (1 << 30) // (n * F32)))

    def body(_, x):
        return 1.0000001 * x + 1e-7

    run = jax.jit(lambda x: jax.lax.fori_loop(0, inner, body, x))
    x = jnp.ones((n,), jnp.float32)
    run_s, _ = median_time(lambda: run(x), repeats)
    return {
        "case": "bandwidth",
        "array_bytes": n * F32,
        "bytes_per_s": 2.0 * n * F32 * inner / run_s,
        "run_s": run_s,
    }


def size_name(num_bytes: int) -> str:
    """A byte count as a short name: "256MiB", "64KiB"."""
    return f"{num_bytes >> 20}MiB" if num_bytes >= 1 << 20 else f"{num_bytes >> 10}KiB"


def _memory_gib() -> float:
    """Total memory in GiB from /proc/meminfo (nan where it cannot be read)."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return round(int(line.split()[1]) / 2**20, 1)
    except OSError:
        pass
    return float("nan")


def _slug(text: str, words: int = 3) -> str:
    """The first ``words`` words of a CPU model, lower case, without marks and clock speed."""
    text = re.sub(r"\((r|tm)\)|\bprocessor\b|\bcpu\b|@.*$|\d+(\.\d+)?\s*ghz", " ", text.lower())
    return "-".join(re.findall(r"[a-z0-9]+", text)[:words]) or "unknown"


def machine_info() -> dict:
    """CPU model, cores, memory, device and versions; ``slug`` names the JSON file."""
    device = jax.devices()[0]
    cores = os.cpu_count() or 1
    cpu = cpu_model()
    if device.platform == "gpu":
        kind = re.sub(r"^nvidia\s+", "", device.device_kind.lower())
        slug = "gpu-" + _slug(kind, 1)
    else:
        slug = f"{device.platform}-{cores}core-{_slug(cpu)}"
    return {
        "slug": slug,
        "cpu": cpu,
        "vector_isa": vector_isa(),
        "nproc": cores,
        "memory_gib": _memory_gib(),
        "device": f"{device.platform}: {device.device_kind}",
        "jax": jax.__version__,
        "jaxlib": jaxlib.__version__,
        "python": platform.python_version(),
    }


def load_average() -> str:
    """``uptime``'s line (the load of the shared machine), or /proc/loadavg."""
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return Path("/proc/loadavg").read_text().strip()
