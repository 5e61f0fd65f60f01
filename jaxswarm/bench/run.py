"""``jaxswarm-bench``: how fast the environment and the paper's learner run on this machine.

One command measures, in one run: random-action env throughput (``bench_env``), the learner's
agent-steps/s vmapped over seeds and looped over seeds in Python, this machine's dense f32 matmul
FLOP/s and streaming bandwidth, a component profile (the fit alone), and the learner's cost as the
map and the number of seeds grow. It prints one JSON object per case and line, and writes
``<out>/<machine>.json`` (+ ``README.md`` table and ``scaling.png`` for the full run). ``<out>`` is
``--out``, else ``results/bench/local`` (git-ignored): a run from the checkout never rewrites the
tracked results; ``--out results/bench`` updates them on purpose.

Learner work is fixed: every episode is capped at ``max_steps`` simultaneous steps, fewer than the
``ceil((cells - 1) / uavs)`` steps any coverage needs, so no episode ends early and every seed of
a vmapped batch plays the same number of agent-steps; the count is read back from the metrics
(``train.agent_steps``). Each timing: compile (reported apart), one warm-up call, ``repeats``
timed calls, median. Host-only timing code; the measured functions are the package's own.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import jax
import jax.numpy as jnp
import jaxlib
from matplotlib.figure import Figure
from matplotlib.ticker import NullLocator

from jaxswarm.bench import coverage as bench_coverage
from jaxswarm.bench import env as bench_env
from jaxswarm.bench import hlo
from jaxswarm.config import TrainConfig, load_config
from jaxswarm.core import train
from jaxswarm.core.env import NUM_ACTIONS
from jaxswarm.core.fit_kernel import bits_free_of_vmap, kernel_unavailable, resolve_forward
from jaxswarm.core.paper import fit
from jaxswarm.runtime import compile_cache
from jaxswarm.runtime.devices import cpu_model, map_blocks, vector_isa

# Recorded, not re-measured (docs/original-code.md): the published TensorFlow code's
# steady state on a 2-core x86 CPU, 5x5/1 UAV and 9x9/3 UAVs.
ORIGINAL_AGENT_STEPS_PER_S = (0.14, 0.15)
# Targets on the 2-core CPU, 9x9 with 3 UAVs (the issue).
LEARNER_TARGETS = {1: 1500.0, 64: 3000.0}
ENV_TARGET = ("10x10", 3, 64, 1_000_000.0)  # map, uavs, batch, env-steps/s
# Reference figures on this machine class given in the issue (not re-measured here).
ENV_REFERENCES = {"jumanji_cleaner_v0_10x10_3": 40_000.0, "bare_scan_of_step_rules": 1_900_000.0}
# issue 13, P6: the coverage learner at 1 seed on 9x9 with 3 UAVs (agent-steps/s)
COVERAGE_TARGET = 50_000
ALL_CASES = ("peak", "env", "learner", "coverage", "headline", "loop", "profile", "scaling")
# the command the project is known by (issue 15's target: <= 2 minutes on this 2-core CPU)
HEADLINE = ("--map", "9x9", "--uavs", "3", "--seeds", "64")
HEADLINE_WALL_S = 120.0
DEFAULT_OUT = Path("results/bench/local")  # git-ignored; the tracked results are in results/bench
F32 = 4  # bytes


class BenchError(ValueError):
    """A bad bench argument; the message is one line naming it."""


# ----------------------------------------------------------------------------- FLOP accounting


def flops_per_agent_step(rows: int, cols: int, cfg: TrainConfig) -> dict[str, float]:
    """Analytic cost of one agent-step (one action + one fit) of the paper's learner.

    ``D = rows * cols * channels``, ``H = hidden``, ``A = 4``, ``M = memory_size``, ``E = epochs``;
    a multiply-add is 2 FLOPs; RMSprop is counted as 10 FLOPs per parameter and update.

    - ``paper``: the plain network, forward ``F = 2 (D H + H A)`` per sample: 1 forward to act,
      2 M forwards for the targets (obs and next_obs of the whole memory), E epochs of forward +
      backward (backward = 2 forward) over the memory: ``F (1 + 2 M + 3 E M)`` + RMSprop.
    - ``executed``: the collapsed network of ``network.py`` as written (XLA may merge the folds
      that see the same parameters): a fold ``W1 @ W2`` (``D H A`` MACs) for acting, for the
      targets and for each epoch's forward; per sample ``D A`` MACs forward; per epoch backward
      ``G = X^T dZ`` (``M D A``), ``dW1 = G W2^T`` (``D H A``), ``dW2 = W1^T G`` (``D H A``).
    - ``bytes``: parameter + RMSprop-state traffic, ``W1``-sized (``D H`` f32) arrays only: 2 reads
      (folds to act and for targets) + per epoch 6 (fold, ``W1^T G``, RMSprop reads ``W1`` and
      ``nu`` and writes both; ``dW1`` fused into the update), plus reading the bool replay memory
      (``2 M D`` bytes).

    With ``cfg.forward == "kernel"`` (concrete: "auto" counts as the XLA fit as written),
    ``executed`` and ``bytes`` are the fit kernel's own (``kernels/paper_fit.cc``): its first
    epoch runs on the targets' fold and, unless the fit zeroes an input channel
    (``train_third_channel = "zeros"``), on the targets' forward of the inputs; per epoch one
    pass reads and writes ``W1`` and ``nu`` while forming ``dW2``, and a fold follows every
    epoch but the last: 2 + 4 E + (E - 1) ``W1``-sized arrays move. Both are dense counts: the
    kernel also skips the sqrt and divide of the ``W1`` rows whose input no sample sets, which
    depends on the data, so for it they are an upper bound.
    """
    d = rows * cols * cfg.num_channels
    h, a, m, e = cfg.hidden, NUM_ACTIONS, cfg.memory_size, cfg.epochs
    params = d * h + h + h * a + a
    rmsprop = 10.0 * params * e
    forward = 2.0 * (d * h + h * a)
    paper = forward * (1 + 2 * m + 3 * e * m) + rmsprop
    fold = d * h * a + h * a  # MACs: W1 @ W2 and b1 @ W2
    macs = fold + d * a  # act
    macs += fold + 2 * m * d * a  # targets
    if cfg.forward == "kernel":
        shared = 0 if cfg.train_third_channel == "zeros" else 1  # the targets' forward reused
        macs += e * (m * d * a + 2 * d * h * a)  # epochs: G, dW1 and dW2
        macs += (e - shared) * m * d * a + (e - 1) * fold  # the other forwards and folds
        arrays = 2 + 4 * e + (e - 1)
    else:
        macs += e * (fold + m * d * a + m * d * a + 2 * d * h * a)  # epochs: fwd, G, dW1, dW2
        arrays = 2 + 6 * e
    executed = 2.0 * macs + rmsprop
    traffic = arrays * d * h * F32 + 2 * m * d
    return {
        "obs_dim": d,
        "params": params,
        "paper_flops": paper,
        "executed_flops": executed,
        "bytes": float(traffic),
        "working_set_bytes": float(3 * params * F32),  # params, nu, gradient
    }


# ------------------------------------------------------------------------------------- timing


def _median_time(call: Callable[[], object], repeats: int) -> tuple[float, list[float]]:
    """One warm-up call, then the median of ``repeats`` timed calls (seconds)."""
    jax.block_until_ready(call())
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(call())
        times.append(time.perf_counter() - start)
    return statistics.median(times), times


def _interleaved_times(calls: tuple[Callable[[], object], ...], repeats: int) -> list[list[float]]:
    """One warm-up call of each, then ``repeats`` rounds that time every call once, in turn:
    the machine's drift (other load, clock changes) falls on all of them alike."""
    for call in calls:
        jax.block_until_ready(call())
    times: list[list[float]] = [[] for _ in calls]
    for _ in range(repeats):
        for call, out in zip(calls, times, strict=True):
            start = time.perf_counter()
            jax.block_until_ready(call())
            out.append(time.perf_counter() - start)
    return times


def peak_matmul(n: int = 1024, repeats: int = 20) -> dict:
    """Dense f32 ``n x n`` matmul FLOP/s, jitted: the fastest of ``repeats`` calls (the peak is
    what the machine can do; a median of 5 swung 2.2x between two quiet runs on this host), and
    the median beside it."""
    key_a, key_b = jax.random.split(jax.random.key(0))
    a = jax.random.normal(key_a, (n, n), jnp.float32)
    b = jax.random.normal(key_b, (n, n), jnp.float32)
    dot = jax.jit(jnp.dot)
    median_s, times = _median_time(lambda: dot(a, b), repeats)
    best_s = min(times)
    return {
        "case": "peak_matmul",
        "n": n,
        "flops_per_s": 2.0 * n**3 / best_s,
        "median_flops_per_s": 2.0 * n**3 / median_s,
        "run_s": best_s,
        "repeats": repeats,
        "cores": _cpu_cores(),
    }


def _cpu_cores() -> int | None:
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
    if _cpu_cores() is None or not hasattr(os, "sched_setaffinity"):
        return None
    cpu = min(os.sched_getaffinity(0))
    code = (
        f"import json, os; os.sched_setaffinity(0, {{{cpu}}}); "
        "from jaxswarm.bench.run import peak_matmul; "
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
    run_s, _ = _median_time(lambda: run(x), repeats)
    return {
        "case": "bandwidth",
        "array_bytes": n * F32,
        "bytes_per_s": 2.0 * n * F32 * inner / run_s,
        "run_s": run_s,
    }


@dataclass(frozen=True)
class Work:
    """A fixed amount of learner work: ``episodes`` episodes of ``max_steps`` steps per seed."""

    max_steps: int
    episodes: int


def fixed_work(rows: int, cols: int, uavs: int, seeds: int, min_agent_steps: int) -> Work:
    """Episodes short enough that none can end by coverage, about ``min_agent_steps`` in all."""
    bound = math.ceil((rows * cols - 1) / uavs) - 1  # fewer steps than any coverage needs
    if bound < 1:
        raise BenchError(
            f"map {rows}x{cols} with {uavs} UAVs is covered in one step: use a larger map"
        )
    per_call_cap = max(2, 4000 // (seeds * uavs))  # keep big batches to a few seconds
    steps = max(1, min(20, bound, per_call_cap))
    episodes = max(1, math.ceil(min_agent_steps / (seeds * steps * uavs)))
    return Work(steps, episodes)


def _learner_cfg(
    rows: int, cols: int, uavs: int, seeds: int, controller: str, work: Work, forward: str
):
    """The case's config, ``forward = "auto"`` made concrete (the record names what ran)."""
    cfg = TrainConfig(
        forward=forward,
        rows=rows,
        cols=cols,
        num_uavs=uavs,
        max_steps=work.max_steps,
        episodes=work.episodes,
        seeds=seeds,
        controller=controller,
    )
    return resolve_forward(cfg)[0]


def learner_throughput(
    rows: int,
    cols: int,
    uavs: int,
    seeds: int,
    controller: str = "global",
    looped: bool = False,
    repeats: int = 3,
    min_agent_steps: int = 600,
    return_state: bool = False,
    seed_block: int | None = None,
    reference: bool = False,
    forward: str = "auto",
):
    """Agent-steps/s of ``init`` + ``run`` with the paper's hyperparameters (``TrainConfig``).

    ``reference=True`` (vmapped or seed-block layouts): the same work with
    ``forward = "plain"`` (flax's two layers, no fold) in the same layout, timed in turn with
    the case (``_interleaved_times``); the record gains the reference's rate and the ratio.

    ``looped=False``: ``jit(vmap(run))`` over ``seeds``; ``looped=True``: ``jit(run)`` of one seed
    called ``seeds`` times in a Python loop (dispatch is asynchronous; blocks at the end);
    ``seed_block=B``: one compiled call playing blocks of ``B`` vmapped seeds one after another
    (``devices.map_blocks``, as the runner plays them: the CLI's default layout on a CPU has
    ``B = 1``, unvmapped with the fit kernel).
    ``forward``: how the network is evaluated and fitted (``TrainConfig.forward``; the default
    "auto" is ``"kernel"``, the fit as one C++ kernel, where it can run, else ``"folded"``).
    """
    work = fixed_work(rows, cols, uavs, seeds, min_agent_steps)
    cfg = _learner_cfg(rows, cols, uavs, seeds, controller, work, forward)
    init, run = train.make_stages(cfg, train.square_task(cfg))
    keys = jax.random.split(jax.random.key(cfg.seed), seeds)
    until = jnp.asarray(cfg.episodes, jnp.int32)
    start = time.perf_counter()
    if looped:
        init_c = jax.jit(init).lower(keys[0]).compile()
        states = [jax.block_until_ready(init_c(key)) for key in keys]
        run_c = jax.jit(run).lower(states[0], until).compile()
        compile_s = time.perf_counter() - start
        width = 1

        def call():
            return [run_c(state, until) for state in states]

        run_s, times = _median_time(call, repeats)
        final = call()
        played = sum(int(train.agent_steps(s.metrics)) for s in final)
    else:
        init_c = jax.jit(jax.vmap(init)).lower(keys).compile()
        states = jax.block_until_ready(init_c(keys))
        run_c = _compiled_run(cfg, states, until, seed_block)
        compile_s = time.perf_counter() - start
        width = seed_block or seeds  # seeds that share one launch of each kernel
        if reference:
            ref_c = _compiled_run(cfg.replace(forward="plain"), states, until, seed_block)
            times, ref_times = _interleaved_times(
                (lambda: run_c(states, until), lambda: ref_c(states, until)), repeats
            )
            run_s = statistics.median(times)
        else:
            run_s, times = _median_time(lambda: run_c(states, until), repeats)
        final = run_c(states, until)
        played = int(train.agent_steps(final.metrics))
    kernels = hlo.step_loop_kernels(run_c.as_text())["kernels"]
    expected = seeds * cfg.episodes * cfg.max_steps * uavs
    if played != expected:  # an episode ended early: the work was not what we meant to time
        raise RuntimeError(f"played {played} agent-steps, expected {expected}")
    record = {
        "case": "learner",
        "map": f"{rows}x{cols}",
        "uavs": uavs,
        "seeds": seeds,
        "controller": controller,
        "mode": "loop" if looped else f"block{seed_block}" if seed_block else "vmap",
        "forward": cfg.forward,
        "max_steps": cfg.max_steps,
        "episodes": cfg.episodes,
        "agent_steps": played,
        "agent_steps_per_s": played / run_s,
        "compile_s": compile_s,
        "run_s": run_s,
        "times_s": times,
        "repeats": repeats,
        "agent_steps_per_s_min": played / max(times),
        "agent_steps_per_s_max": played / min(times),
        # kernels one iteration of the step loop launches (optimised HLO, bench.hlo), and per
        # agent-step: that over the UAVs and the seeds vmapped into each launch
        "kernels_per_step": kernels,
        "kernels_per_agent_step": kernels / (uavs * width),
    }
    if reference and not looped:
        ref_rate = played / statistics.median(ref_times)
        record.update(
            reference="plain forward, same layout, interleaved",
            reference_times_s=ref_times,
            reference_agent_steps_per_s=ref_rate,
            ratio_to_reference=record["agent_steps_per_s"] / ref_rate,
        )
    return (record, cfg, final) if return_state else record


def _compiled_run(cfg: TrainConfig, states, until, seed_block: int | None):
    """``run`` of ``cfg`` compiled for ``states`` in the vmapped or seed-block layout."""
    _, run = train.make_stages(cfg, train.square_task(cfg))
    if seed_block:
        vmap_one = not bits_free_of_vmap(cfg)

        def blocks(states, until):
            return map_blocks(lambda s: run(s, until), states, seed_block, vmap_one=vmap_one)

        return jax.jit(blocks).lower(states, until).compile()
    return jax.jit(jax.vmap(run, in_axes=(0, None))).lower(states, until).compile()


def fit_profile(cfg: TrainConfig, state, inner: int = 20, repeats: int = 3) -> dict:
    """The fit alone (global controller), vmapped over the seeds of ``state``: fits/s and XLA's
    own count of FLOPs and bytes of one vmapped fit; ``inner`` chained fits per jitted call."""
    seeds = state.episode.shape[0]
    memory = jax.tree.map(lambda leaf: leaf[:, 0], state.memory)  # UAV 0's memory per seed
    keys = jax.random.split(jax.random.key(1), seeds)

    def one(net, opt_state, mem, key):
        return fit(net, opt_state, mem, key, cfg)[:2]

    batched = jax.vmap(one)

    def chained(net, opt_state, mem, key):
        def body(i, carry):
            return batched(*carry, mem, jax.vmap(jax.random.fold_in, (0, None))(key, i))

        return jax.lax.fori_loop(0, inner, body, (net, opt_state))

    run = jax.jit(chained).lower(state.net, state.opt_state, memory, keys).compile()
    run_s, _ = _median_time(lambda: run(state.net, state.opt_state, memory, keys), repeats)
    single = jax.jit(batched).lower(state.net, state.opt_state, memory, keys).compile()
    cost = single.cost_analysis()
    cost = cost[0] if isinstance(cost, list | tuple) else (cost or {})
    return {
        "case": "profile_fit",
        "map": f"{cfg.rows}x{cfg.cols}",
        "uavs": cfg.num_uavs,
        "seeds": seeds,
        "controller": cfg.controller,
        "fits_per_s": seeds * inner / run_s,
        "xla_flops_per_fit": float(cost.get("flops", float("nan"))) / seeds,
        "xla_bytes_per_fit": float(cost.get("bytes accessed", float("nan"))) / seeds,
        "run_s": run_s,
    }


# ------------------------------------------------------------------------------- the machine


def _memory_gib() -> float:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return round(int(line.split()[1]) / 2**20, 1)
    except OSError:
        pass
    return float("nan")


def _slug(text: str, words: int = 3) -> str:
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


# -------------------------------------------------------------------------------- the suites


@dataclass(frozen=True)
class Plan:
    """What a mode measures."""

    env: tuple[tuple[int, int, int, int], ...]  # rows, cols, uavs, batch
    env_steps: int
    learner: tuple[tuple[int, int, int, int, str], ...]  # rows, cols, uavs, seeds, controller
    loop: tuple[tuple[int, int, int, int, str], ...]
    profile: tuple[tuple[int, int, int, int], ...]  # rows, cols, uavs, seeds
    scaling_maps: tuple[tuple[int, int], ...]  # (size, uavs) at scaling_seeds
    scaling_seeds: tuple[int, ...]  # on scaling_task
    scaling_task: tuple[int, int, int]
    repeats: int
    min_agent_steps: int
    bandwidth_bytes: tuple[int, ...]
    matmul_n: int
    # the coverage learner (pqn preset): (rows, cols, uavs, seeds); the single-UAV map of the
    # comparison with rejax's PQN; preset changes (smoke: a small network and few envs)
    coverage: tuple[tuple[int, int, int, int], ...] = ()
    coverage_vs_rejax: tuple[int, int] | None = None
    coverage_changes: tuple[tuple[str, object], ...] = ()
    # other MLP widths, each measured like the preset's (the coverage cases and rejax): P6 asks
    # for its speed "with a network of your choice that meets L1"
    coverage_widths: tuple[int, ...] = ()
    # time every learner case in turn with the plain-forward reference of the same work
    reference: bool = False
    headline: tuple[str, ...] = HEADLINE  # the jaxswarm-train flags of the "headline" case
    # the learner cases of 9x9 with 3 UAVs are also timed with these other forward values (those
    # that differ from the default's concrete value and can run here)
    other_forwards: tuple[str, ...] = ()


def plan_for(mode: str) -> Plan:
    if mode == "smoke":
        return Plan(
            env=((3, 3, 1, 2),),
            env_steps=50,
            learner=((3, 3, 1, 2, "global"),),
            loop=(),
            profile=(),
            scaling_maps=(),
            scaling_seeds=(),
            scaling_task=(3, 3, 1),
            repeats=1,
            min_agent_steps=4,
            bandwidth_bytes=(1 << 16,),
            matmul_n=128,
            coverage=((4, 4, 2, 1),),
            coverage_vs_rejax=(4, 4),
            coverage_widths=(16,),
            reference=True,
            other_forwards=("folded", "kernel"),
            headline=("--map", "3x3", "--uavs", "1", "--seeds", "2", "--episodes", "2"),
            coverage_changes=(("num_envs", 16), ("width", 32), ("minibatches", 4)),
        )
    if mode == "quick":
        return Plan(
            env=((10, 10, 3, 64),),
            env_steps=1000,
            learner=((9, 9, 3, 1, "global"), (9, 9, 3, 64, "global")),
            loop=(),
            profile=(),
            scaling_maps=(),
            scaling_seeds=(),
            scaling_task=(9, 9, 3),
            repeats=3,
            min_agent_steps=600,
            bandwidth_bytes=(1 << 20, 256 << 20),
            matmul_n=1024,
            coverage=((9, 9, 3, 1),),
            coverage_vs_rejax=(9, 9),
            coverage_widths=(128,),
            reference=True,
            other_forwards=("folded", "kernel"),
        )
    learner = tuple(
        (size, size, uavs, seeds, controller)
        for size, uavs in ((5, 1), (9, 3))
        for controller in ("global", "per-uav")
        for seeds in (1, 16, 64, 256)
    )
    return Plan(
        env=tuple((s, s, 3, b) for s in (10, 9) for b in (1, 64, 1024)),
        env_steps=1000,
        learner=learner,
        loop=tuple((s, s, u, 16, c) for s, u in ((5, 1), (9, 3)) for c in ("global", "per-uav")),
        profile=((9, 9, 3, 1), (9, 9, 3, 64)),
        scaling_maps=tuple((s, u) for u in (1, 3) for s in (5, 7, 9, 11, 13, 15)),
        scaling_seeds=(1, 4, 16, 64, 256),
        scaling_task=(9, 9, 3),
        repeats=3,
        min_agent_steps=600,
        bandwidth_bytes=(1 << 20, 32 << 20, 256 << 20),
        matmul_n=1024,
        coverage=((9, 9, 3, 1), (9, 9, 3, 16)),
        coverage_vs_rejax=(9, 9),
        coverage_widths=(128,),
        other_forwards=("folded", "kernel"),
    )


def headline_run(flags: tuple[str, ...]) -> dict:
    """``jaxswarm-train FLAGS`` as a user runs it: a fresh process with the CLI's own layout
    (devices, seed blocks), timed from start to exit, compile included (a first compile: the
    persistent compilation cache is off for it)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        entry = "from jaxswarm.cli.train import _main_train; _main_train()"  # the console script
        command = [sys.executable, "-c", entry, *flags, "--quiet", "--out", str(out)]
        start = time.perf_counter()
        # a first compile, as on a new machine: without jax's persistent compilation cache
        env = {**os.environ, compile_cache.OFF_ENV: "0"}
        done = subprocess.run(command, capture_output=True, text=True, check=False, env=env)
        wall = time.perf_counter() - start
        if done.returncode != 0:
            tail = (done.stderr.strip().splitlines() or ["no output"])[-1]
            raise BenchError(f"headline run failed ({done.returncode}): {tail}")
        summary = json.loads((out / "summary.json").read_text())
        ran = load_config(out / "config.toml")
    return {
        "case": "headline",
        "map": f"{ran.rows}x{ran.cols}",
        "forward": ran.forward,
        "command": "jaxswarm-train " + " ".join(flags),
        "wall_s": wall,
        "compile_s": summary.get("compile_s"),
        "run_s": summary.get("run_s"),
        "agent_steps": summary.get("agent_steps"),
        "agent_steps_per_s_wall": summary["agent_steps"] / wall,
        "agent_steps_per_s": summary.get("agent_steps_per_s"),
        "devices": summary.get("devices"),
        "seed_block": summary.get("seed_block"),
    }


def _cost_of(record: dict) -> dict[str, float]:
    """``flops_per_agent_step`` of a record's map and the ``forward`` that ran (a record made
    before the key existed ran the XLA fit)."""
    rows, cols = map(int, record["map"].split("x"))
    return flops_per_agent_step(rows, cols, TrainConfig(forward=record.get("forward", "folded")))


def _annotate(record: dict, peak: dict, bandwidth: dict, peak_core: dict | None = None) -> dict:
    """Add FLOP/s and bandwidth utilisation to a learner record: against the matmul peak of
    every core (``executed_util``, ``paper_util``) and of one (``executed_util_core``: one
    device's learner runs on one core), and against the bandwidths. The FLOPs are those of the
    ``forward`` that ran (``flops_per_agent_step``)."""
    cost = _cost_of(record)
    rate = record["agent_steps_per_s"]
    out = dict(record)
    out["executed_flops_per_agent_step"] = cost["executed_flops"]
    out["executed_flops_per_s"] = cost["executed_flops"] * rate
    out["paper_flops_per_s"] = cost["paper_flops"] * rate
    out["bytes_per_s"] = cost["bytes"] * rate
    if peak:
        out["executed_util"] = out["executed_flops_per_s"] / peak["flops_per_s"]
        out["paper_util"] = out["paper_flops_per_s"] / peak["flops_per_s"]
    if peak_core:
        out["executed_util_core"] = out["executed_flops_per_s"] / peak_core["flops_per_s"]
    if bandwidth:
        out["bandwidth_util"] = {
            _size_name(b["array_bytes"]): out["bytes_per_s"] / b["bytes_per_s"]
            for b in bandwidth.values()
        }
    return out


def _annotate_headline(record: dict, peak: dict) -> dict:
    """The headline run's executed FLOP/s over its run time, against the matmul peak of every
    core (the run has a device per core)."""
    cost = _cost_of(record)
    out = dict(record)
    out["executed_flops_per_agent_step"] = cost["executed_flops"]
    if record.get("agent_steps_per_s"):
        out["executed_flops_per_s"] = cost["executed_flops"] * record["agent_steps_per_s"]
        if peak:
            out["executed_util"] = out["executed_flops_per_s"] / peak["flops_per_s"]
    return out


def _size_name(num_bytes: int) -> str:
    return f"{num_bytes >> 20}MiB" if num_bytes >= 1 << 20 else f"{num_bytes >> 10}KiB"


def run_bench(mode: str, cases: Iterable[str], emit: Callable[[dict], None]) -> list[dict]:
    """Measure every case of ``mode`` in ``cases``; ``emit`` gets each record as it is made."""
    plan = plan_for(mode)
    cases = set(cases)
    records: list[dict] = []
    peak: dict = {}
    bandwidth: dict = {}

    def add(record: dict) -> dict:
        record["load1"] = os.getloadavg()[0]  # the 1-minute load when the case finished
        records.append(record)
        emit(record)
        return record

    peak_core: dict | None = None
    if cases & {"peak", "learner", "coverage", "headline"}:
        peak = add(peak_matmul(plan.matmul_n, max(4 * plan.repeats, 12)))
        if (peak.get("cores") or 1) > 1:
            peak_core = peak_matmul_one_core(plan.matmul_n, max(4 * plan.repeats, 12))
            if peak_core is not None:
                add(peak_core)
        for num_bytes in plan.bandwidth_bytes:
            bandwidth[num_bytes] = add(stream_bandwidth(num_bytes, max(plan.repeats, 3)))
    if "env" in cases:
        for rows, cols, uavs, batch in plan.env:
            rec = bench_env.env_throughput(rows, cols, uavs, batch, plan.env_steps, plan.repeats)
            add({**rec, "controller": "random"})

    def learner(
        rows,
        cols,
        uavs,
        seeds,
        controller,
        looped=False,
        tag=None,
        state=False,
        block=None,
        forward="auto",
    ):
        result = learner_throughput(
            rows,
            cols,
            uavs,
            seeds,
            controller,
            looped,
            plan.repeats,
            plan.min_agent_steps,
            state,
            seed_block=block,
            reference=plan.reference and not looped,
            forward=forward,
        )
        record, extra = (result[0], result[1:]) if state else (result, ())
        record = _annotate(record, peak, bandwidth, peak_core)
        if tag:
            record["suite"] = tag
        add(record)
        return (record, *extra) if state else record

    if "coverage" in cases:
        changes = dict(plan.coverage_changes)

        def coverage(record: dict) -> dict:
            rate = record["agent_steps_per_s"]
            record["executed_flops_per_s"] = record["executed_flops_per_agent_step"] * rate
            if peak:
                record["executed_util"] = record["executed_flops_per_s"] / peak["flops_per_s"]
            return add(record)

        # the preset's network, then each other width; "variant" names the network of those
        # ("2x128"; None for the preset's), and the targets' keys take it as a suffix
        variants = [(False, changes)]
        variants += [(True, {**changes, "width": width}) for width in plan.coverage_widths]

        def measured(cfg, other: bool, **tags) -> dict:
            record = bench_coverage.pqn_throughput(cfg, plan.repeats)
            return coverage({**record, "variant": record["network"] if other else None, **tags})

        for other, changed in variants:
            for rows, cols, uavs, seeds in plan.coverage:
                cfg = bench_coverage.bench_config(
                    rows, cols, uavs, seeds, plan.repeats + 1, **changed
                )
                measured(cfg, other)
        for other, changed in variants if plan.coverage_vs_rejax is not None else ():
            rows, cols = plan.coverage_vs_rejax
            cfg = bench_coverage.bench_config(rows, cols, 1, 1, plan.repeats + 1, **changed)
            ours = measured(cfg, other, suite="rejax")
            variant = ours["variant"]
            theirs = bench_coverage.rejax_throughput(cfg)
            if theirs is not None:
                theirs = coverage({**theirs, "variant": variant, "suite": "rejax"})
                add(
                    {
                        "case": "coverage_vs_rejax",
                        "map": ours["map"],
                        "uavs": 1,
                        "network": ours["network"],
                        "variant": variant,
                        "num_envs": ours["num_envs"],
                        "pqn_agent_steps_per_s": ours["agent_steps_per_s"],
                        "rejax_agent_steps_per_s": theirs["agent_steps_per_s"],
                        "speedup": ours["agent_steps_per_s"] / theirs["agent_steps_per_s"],
                        "pqn_greedy_makespan": ours["greedy_makespan"],
                        "rejax_greedy_makespan": theirs["greedy_makespan"],
                        "agent_steps_per_seed": ours["agent_steps_per_seed"],
                    }
                )

    if "headline" in cases:
        add(_annotate_headline(headline_run(plan.headline), peak))

    done: dict[tuple, dict] = {}
    states: dict[tuple, tuple] = {}  # (cfg, final state) of the profiled cases
    profiled = {(*case, "global") for case in plan.profile} if "profile" in cases else set()
    if "learner" in cases:
        # the other forward values beside the default's (not itself; the kernel where it runs)
        default_forward = resolve_forward(TrainConfig())[0].forward
        other_forwards = [
            f
            for f in plan.other_forwards
            if f != default_forward and (f != "kernel" or kernel_unavailable() is None)
        ]
        for key in plan.learner:
            if key in profiled:
                done[key], *states[key] = learner(*key, state=True)
            else:
                done[key] = learner(*key)
            if key[3] in (16, 64):  # the CLI's CPU layout: seeds one at a time in one call
                learner(*key, tag="block", block=1)
            # the same work with the other forward values (the XLA fit beside the default
            # kernel), on the paper's largest map and on the smoke plan's one case
            if key[:3] == (9, 9, 3) or mode == "smoke":
                for forward in other_forwards:
                    learner(*key, tag="forward", forward=forward)
                    if key[3] in (16, 64):
                        learner(*key, tag="forward", block=1, forward=forward)
    if "loop" in cases:
        for rows, cols, uavs, seeds, controller in plan.loop:
            looped = learner(rows, cols, uavs, seeds, controller, looped=True)
            vmapped = done.get((rows, cols, uavs, seeds, controller))
            if vmapped is None:
                vmapped = learner(rows, cols, uavs, seeds, controller)
            add(
                {
                    "case": "vectorisation",
                    "map": looped["map"],
                    "uavs": uavs,
                    "seeds": seeds,
                    "controller": controller,
                    "vmap_agent_steps_per_s": vmapped["agent_steps_per_s"],
                    "loop_agent_steps_per_s": looped["agent_steps_per_s"],
                    "speedup": vmapped["agent_steps_per_s"] / looped["agent_steps_per_s"],
                }
            )
    if "profile" in cases:
        for key in sorted(profiled):
            if key not in states:
                done[key], *states[key] = learner(*key, tag="profile", state=True)
            cfg, final = states[key]
            prof = fit_profile(cfg, final, repeats=plan.repeats)
            prof["fit_share_of_step"] = done[key]["agent_steps_per_s"] / prof["fits_per_s"]
            add(prof)
    if "scaling" in cases:
        rows_s, cols_s, uavs_s = plan.scaling_task
        for size, uavs in plan.scaling_maps:
            key = (size, size, uavs, 16, "global")
            if key not in done:
                done[key] = learner(*key, tag="scaling")
        for seeds in plan.scaling_seeds:
            key = (rows_s, cols_s, uavs_s, seeds, "global")
            if key not in done:
                done[key] = learner(*key, tag="scaling")
    return records


# ----------------------------------------------------------------------------- report writing


def summarise(records: list[dict]) -> dict:
    """Targets, ratios to the original code, the bound: derived from the records."""
    learners = [
        r
        for r in records
        if r["case"] == "learner" and r["mode"] == "vmap" and r.get("suite") != "forward"
    ]
    out: dict = {"original_agent_steps_per_s": list(ORIGINAL_AGENT_STEPS_PER_S)}
    targets = {}
    for seeds, target in LEARNER_TARGETS.items():
        hits = [
            r
            for r in learners
            if r["map"] == "9x9"
            and r["uavs"] == 3
            and r["seeds"] == seeds
            and r["controller"] == "global"
        ]
        if hits:
            value = max(r["agent_steps_per_s"] for r in hits)
            targets[f"learner_9x9_3uav_{seeds}seeds"] = {
                "measured": value,
                "target": target,
                "met": value >= target,
            }
    # issue 15's share of the matmul peak, on the cores the work runs on: one device's learner
    # on one core (the CLI's layout, blocks of one; the 64-seed rows), the headline on all
    shares = [
        r
        for r in records
        if r["case"] == "learner"
        and (r["map"], r["uavs"], r["seeds"], r["controller"]) == ("9x9", 3, 64, "global")
        and r.get("suite") in (None, "block")
        and "executed_util_core" in r
    ]
    if shares:
        value = max(r["executed_util_core"] for r in shares)
        targets["learner_9x9_3uav_64seeds_peak_share_one_core"] = {
            "measured": value,
            "target": 0.5,
            "met": value >= 0.5,
        }
    for r in records:
        if r["case"] == "headline" and "executed_util" in r:
            targets["headline_peak_share_all_cores"] = {
                "measured": r["executed_util"],
                "target": 0.5,
                "met": r["executed_util"] >= 0.5,
            }
        if r["case"] == "headline" and r["command"] == "jaxswarm-train " + " ".join(HEADLINE):
            targets["headline_wall_s"] = {
                "measured": r["wall_s"],
                "target": HEADLINE_WALL_S,
                "met": r["wall_s"] <= HEADLINE_WALL_S,
            }
    env_map, env_uavs, env_batch, env_target = ENV_TARGET
    for r in records:
        if r["case"] == "env" and (r["map"], r["uavs"], r["batch"]) == (
            env_map,
            env_uavs,
            env_batch,
        ):
            targets[f"env_{env_map}_{env_uavs}uav_batch{env_batch}"] = {
                "measured": r["env_steps_per_s"],
                "target": env_target,
                "met": r["env_steps_per_s"] >= env_target,
            }
    for r in records:
        headline = (
            r["case"] == "coverage_learner"
            and r["learner"] == "pqn"
            and r.get("suite") is None
            and (r["map"], r["uavs"], r["seeds"]) == ("9x9", 3, 1)
        )
        # the preset's network: no suffix; another width: "_2x128" and so on
        suffix = f"_{r['variant']}" if r.get("variant") else ""
        if headline:
            targets[f"coverage_9x9_3uav_1seed{suffix}"] = {
                "measured": r["agent_steps_per_s"],
                "target": COVERAGE_TARGET,
                "met": r["agent_steps_per_s"] >= COVERAGE_TARGET,
            }
            if "executed_util" in r:
                targets[f"coverage_9x9_3uav_1seed_peak_share{suffix}"] = {
                    "measured": r["executed_util"],
                    "target": 0.5,
                    "met": r["executed_util"] >= 0.5,
                }
        if r["case"] == "coverage_vs_rejax":
            targets[f"coverage_vs_rejax_{r['map']}{suffix}"] = {
                "measured": r["speedup"],
                "target": 1.5,
                "met": r["speedup"] >= 1.5,
            }
    out["targets"] = targets
    if learners:
        best = max(learners, key=lambda r: r["agent_steps_per_s"])
        lo, hi = ORIGINAL_AGENT_STEPS_PER_S
        out["best_learner"] = {
            "case": f"{best['map']}/{best['uavs']} UAVs, {best['seeds']} seeds, "
            f"{best['controller']}",
            "agent_steps_per_s": best["agent_steps_per_s"],
            "ratio_to_original": [best["agent_steps_per_s"] / hi, best["agent_steps_per_s"] / lo],
        }
    return out


def _fmt(x: float) -> str:
    if x != x:  # nan
        return "-"
    if x >= 1e6:
        return f"{x / 1e6:.2f} M"
    if x >= 1e4:
        return f"{x / 1e3:.0f} k"
    if x >= 100:
        return f"{x:,.0f}"
    return f"{x:.3g}"


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f}%"


def _kernels(value: float | None) -> str:
    return "-" if value is None else f"{value:,.0f}" if value >= 10 else f"{value:.1f}"


def write_readme(path: Path, report: dict) -> None:
    """The human-readable table; a ``<!-- notes -->`` ... ``<!-- /notes -->`` block is kept."""
    notes = ""
    if path.exists():
        match = re.search(r"<!-- notes -->.*?<!-- /notes -->", path.read_text(), re.S)
        notes = match.group(0) if match else ""
    m, recs = report["machine"], report["records"]
    lines = [
        "# Benchmarks",
        "",
        "Generated by `jaxswarm-bench` (`jaxswarm/bench/run.py`); raw numbers in "
        f"`{m['slug']}.json`. Medians of {recs[-1].get('repeats', 3)}+ timed calls after a warm-up;"
        " compile time is reported apart from run time.",
        "",
        f"- command: `{report['command']}` ({report['wall_s'] / 60:.1f} min)",
        f"- machine: {m['cpu']}, nproc {m['nproc']}, {m['memory_gib']} GiB, device {m['device']}",
        f"- versions: jax {m['jax']}, jaxlib {m['jaxlib']}, Python {m['python']}",
        f"- load before: `{report['load_before']}`",
        f"- load after: `{report['load_after']}`",
        "",
    ]
    if notes:
        lines += [notes, ""]
    peak = [r for r in recs if r["case"] == "peak_matmul"]
    bws = [r for r in recs if r["case"] == "bandwidth"]
    if peak or bws:
        lines += ["## This machine", "", "| measure | value |", "|---|---|"]
        for r in peak:
            median = r.get("median_flops_per_s")  # absent: a record made before, a median
            how = "median" if median is None else f"fastest of {r['repeats']} calls"
            shown = "" if median is None else f" (median {median / 1e9:.1f})"
            cores = r.get("cores")  # absent: a record made before (every core)
            on = "" if cores is None else f"{cores} core{'s' if cores > 1 else ''}, "
            lines.append(
                f"| f32 matmul {r['n']}x{r['n']} (jit, {on}{how}) | "
                f"{r['flops_per_s'] / 1e9:.1f} GFLOP/s{shown} |"
            )
        for r in bws:
            size = _size_name(r["array_bytes"])
            lines.append(f"| a*x+b over {size} (read+write) | {r['bytes_per_s'] / 1e9:.1f} GB/s |")
        lines.append("")
    heads = [r for r in recs if r["case"] == "headline"]
    for r in heads:
        lines += [
            "## The headline command, as a user runs it",
            "",
            f"`{r['command']}` in a fresh process: {r['wall_s']:.0f} s of wall time, compile "
            f"included ({r['compile_s']:.0f} s compile, {r['run_s']:.0f} s run), on "
            f"{r['devices']} device(s) with seed block {r['seed_block']}: "
            f"{_fmt(r['agent_steps_per_s_wall'])} agent-steps/s over the wall time."
            + (
                f" Over its run time it executed {r['executed_flops_per_s'] / 1e9:.1f} GFLOP/s "
                f"(the count of forward = {r['forward']}), {_pct(r['executed_util'])} of the "
                "matmul peak of every core."
                if "executed_util" in r
                else ""
            ),
            "",
        ]
    covs = [r for r in recs if r["case"] == "coverage_learner"]
    if covs:
        lines += [
            "## The coverage learner (pqn preset; `jaxswarm/bench/coverage.py`)",
            "",
            "One evaluation block (8 updates and a greedy evaluation) per call, median over the "
            "timed blocks. rejax: its PQN 0.1.3 on the same single-UAV task through the gymnax "
            "wrapper, with the pqn preset's view, rewards, network and sizes, its widths and its "
            "Q(lambda) recursion fixed (see the module docstring), Adam instead of RAdam.",
            "",
            "| learner | map | UAVs | seeds | network | envs | agent-steps/s | FLOP/s used "
            "of peak | greedy makespan at the end | compile (s) |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in covs:
            span = r["greedy_makespan"]
            shown = "not finished" if span is None else f"{span:.0f}"
            lines.append(
                f"| {r['learner']} | {r['map']} | {r['uavs']} | {r['seeds']} | {r['network']} | "
                f"{r['num_envs']} | {_fmt(r['agent_steps_per_s'])} | "
                f"{_pct(r.get('executed_util'))} | {shown} | {r['compile_s']:.1f} |"
            )
        for r in recs:
            if r["case"] == "coverage_vs_rejax":
                lines += ["", f"pqn / rejax in this run, {r['network']}: {r['speedup']:.2f}x."]
        lines.append("")
    envs = [r for r in recs if r["case"] == "env"]
    if envs:
        lines += [
            "## Environment alone, random actions (`bench_env.env_throughput`)",
            "",
            "| map | UAVs | batch | env-steps/s | agent-steps/s | compile s | run s |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in envs:
            lines.append(
                f"| {r['map']} | {r['uavs']} | {r['batch']} | {_fmt(r['env_steps_per_s'])} | "
                f"{_fmt(r['agent_steps_per_s'])} | {r['compile_s']:.1f} | {r['run_s']:.3f} |"
            )
        lines += [
            "",
            "Reference figures for this machine class from the issue (not re-measured): Jumanji "
            "Cleaner-v0 10x10 ~40,000 env-steps/s; a bare scan of the step rules ~1.9 M; "
            "target >= 1 M at batch 64 on 10x10/3.",
            "",
        ]
    learners = [r for r in recs if r["case"] == "learner"]
    if learners:
        lines += [
            "## The paper's learner (TrainConfig defaults)",
            "",
            "agent-steps/s = agent-steps played (from the metrics) / median run time; "
            "FLOP/s and utilisation use the counts below; `vmap` = `jit(vmap(run))` over seeds, "
            "`loop` = `jit(run)` called once per seed from Python; `blockB` = blocks of B "
            "vmapped seeds played one after another in one call (`devices.map_blocks`; a block "
            "of one runs unvmapped with the kernel, vmapped with the XLA fits, as `jaxswarm-train` "
            "plays it); best call = agent-steps / the "
            "fastest timed call (closest to an unloaded machine); vs plain reference = this "
            "case's median rate over that of the same work with `forward = \"plain\"` (flax's "
            "two layers, no fold) in the same layout, the two timed in turn (`--quick`); "
            "kernels / agent-step = kernels one step of the step loop launches in the optimised "
            "HLO (`jaxswarm/bench/hlo.py`) over the UAVs and the seeds one launch serves; "
            "forward = the `TrainConfig.forward` that ran (the default, `auto`, is `kernel` "
            "where it can run: the fit as one C++ kernel, `jaxswarm/kernels/paper_fit.cc`; "
            "else `folded`, the fit as XLA kernels; rows of the `forward` suite are the other "
            "value, timed beside the default); exec util = executed FLOP/s (the count of the "
            "`forward` that ran) over the matmul peak of every core, one core = over that of "
            "one core: a case runs on one device, and one device's blocks run on one core "
            "(a wide vmap also splits some larger ops over the others).",
            "",
            "| map | UAVs | ctrl | seeds | mode | forward | steps x eps | "
            "agent-steps/s (min-max) | best call | vs plain reference | compile s | run s | "
            "exec GFLOP/s | exec util | one core | paper util | GB/s | kernels / agent-step |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in learners:
            spread = ""
            if "agent_steps_per_s_min" in r:
                spread = f" ({_fmt(r['agent_steps_per_s_min'])}-{_fmt(r['agent_steps_per_s_max'])})"
            ratio = r.get("ratio_to_reference")
            versus = "-" if ratio is None else f"{ratio:.2f}x"
            lines.append(
                f"| {r['map']} | {r['uavs']} | {r['controller']} | {r['seeds']} | {r['mode']} | "
                f"{r.get('forward', 'folded')} | {r['max_steps']} x {r['episodes']} | "
                f"{_fmt(r['agent_steps_per_s'])}{spread} | "
                f"{_fmt(r['agent_steps'] / min(r['times_s']))} | {versus} | "
                f"{r['compile_s']:.1f} | {r['run_s']:.2f} | "
                f"{r['executed_flops_per_s'] / 1e9:.2f} | {_pct(r.get('executed_util'))} | "
                f"{_pct(r.get('executed_util_core'))} | "
                f"{_pct(r.get('paper_util'))} | {r['bytes_per_s'] / 1e9:.2f} | "
                f"{_kernels(r.get('kernels_per_agent_step'))} |"
            )
        lines.append("")
    vec = [r for r in recs if r["case"] == "vectorisation"]
    if vec:
        lines += [
            "## Vectorisation: vmapped seeds vs a Python loop over seeds (same run)",
            "",
            "| map | UAVs | ctrl | seeds | vmap agent-steps/s | loop agent-steps/s | speed-up |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in vec:
            lines.append(
                f"| {r['map']} | {r['uavs']} | {r['controller']} | {r['seeds']} | "
                f"{_fmt(r['vmap_agent_steps_per_s'])} | {_fmt(r['loop_agent_steps_per_s'])} | "
                f"{r['speedup']:.2f}x |"
            )
        lines.append("")
    prof = [r for r in recs if r["case"] == "profile_fit"]
    if prof:
        lines += [
            "## Where the time goes: the fit alone (global, vmapped over seeds, 20 chained fits)",
            "",
            "| map | UAVs | seeds | fits/s | learner agent-steps/s / fits/s | XLA FLOPs/fit | "
            "XLA bytes/fit |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in prof:
            # the fit kernel's arithmetic is invisible to XLA's cost analysis (it counts zero or
            # less for a custom call): no figure rather than a wrong one
            flops = r["xla_flops_per_fit"]
            flops_cell = f"{flops / 1e6:.2f} M" if flops > 0 else "- (inside the fit kernel)"
            lines.append(
                f"| {r['map']} | {r['uavs']} | {r['seeds']} | {_fmt(r['fits_per_s'])} | "
                f"{_pct(r['fit_share_of_step'])} | {flops_cell} | "
                f"{r['xla_bytes_per_fit'] / 1e6:.2f} M |"
            )
        lines.append("")
    cost = {s: flops_per_agent_step(s, s, TrainConfig()) for s in (5, 9, 15)}
    kernel = {s: flops_per_agent_step(s, s, TrainConfig(forward="kernel")) for s in (5, 9, 15)}
    lines += [
        "## FLOPs and bytes per agent-step (analytic, `flops_per_agent_step`)",
        "",
        "| map | obs_dim | params | paper-algorithm FLOPs | executed FLOPs (XLA fit) | bytes | "
        "executed FLOPs (kernel) | bytes (kernel) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for size, c in cost.items():
        k = kernel[size]
        lines.append(
            f"| {size}x{size} | {c['obs_dim']} | {c['params']:,} | {c['paper_flops'] / 1e6:.2f} M |"
            f" {c['executed_flops'] / 1e6:.2f} M | {c['bytes'] / 1e6:.2f} M |"
            f" {k['executed_flops'] / 1e6:.2f} M | {k['bytes'] / 1e6:.2f} M |"
        )
    lines += [
        "",
        "paper-algorithm: the plain network, 1 forward to act, 2 x 60 forwards for targets, "
        "2 epochs of forward + backward (= 3 forwards) over the 60 samples, RMSprop 10 FLOPs per "
        "parameter per epoch. executed: the collapsed/folded map of `network.py` as written. "
        "kernel: the fit kernel's own, which runs its first epoch on the targets' fold and "
        "forward (an upper bound: it also skips the rows of W1 whose input no sample sets). "
        "Paper-algorithm utilisation can exceed 100%: the algebra removes work.",
        "",
    ]
    summary = report["summary"]
    if summary.get("targets"):
        lines += ["## Targets", "", "| what | measured | target | met |", "|---|---|---|---|"]
        for name, t in summary["targets"].items():
            met = "yes" if t["met"] else "no"
            lines.append(f"| {name} | {_fmt(t['measured'])} | {_fmt(t['target'])} | {met} |")
        lines.append("")
    if "best_learner" in summary:
        b = summary["best_learner"]
        lo, hi = b["ratio_to_original"]
        lines += [
            f"Best learner case: {b['case']}: {_fmt(b['agent_steps_per_s'])} agent-steps/s, "
            f"{lo:,.0f}-{hi:,.0f} x the original code's 0.14-0.15 agent-steps/s (a figure "
            "recorded in `docs/original-code.md` on this kind of machine, not "
            "re-measured).",
            "",
        ]
    if (path.parent / "scaling.png").exists():
        lines += ["![scaling](scaling.png)", ""]
    path.write_text("\n".join(lines))


def plot_scaling(path: Path, records: list[dict]) -> bool:
    """Log-log: agent-steps/s against map cells (16 seeds) and against seeds (9x9/3 UAVs)."""
    learners = [
        r
        for r in records
        if r["case"] == "learner"
        and r["mode"] == "vmap"
        and r["controller"] == "global"
        and r.get("suite") != "forward"
    ]
    by_map = [
        r for r in learners if r["seeds"] == 16 and r["map"].split("x")[0] == r["map"].split("x")[1]
    ]
    by_seed = [r for r in learners if r["map"] == "9x9" and r["uavs"] == 3]
    if len(by_map) < 2 and len(by_seed) < 2:
        return False
    fig = Figure(figsize=(10, 4.2), layout="constrained")
    left, right = fig.subplots(1, 2)
    for uavs, marker in ((1, "o"), (3, "s")):
        pts = sorted(
            (int(r["map"].split("x")[0]) ** 2, r["agent_steps_per_s"])
            for r in by_map
            if r["uavs"] == uavs
        )
        if pts:
            left.loglog(*zip(*pts, strict=True), marker=marker, label=f"{uavs} UAV(s)")
    sizes = sorted({int(r["map"].split("x")[0]) for r in by_map})
    left.set_xticks([n * n for n in sizes], [f"{n}x{n}" for n in sizes])
    left.set_xlabel("map (cells on a log axis)")
    left.set_ylabel("agent-steps/s (16 seeds, vmapped)")
    left.set_title("cost vs map size")
    pts = sorted((r["seeds"], r["agent_steps_per_s"]) for r in by_seed)
    if pts:
        seeds, rates = zip(*pts, strict=True)
        right.loglog(seeds, rates, marker="s", label="vmapped seeds")
        right.loglog(seeds, [rates[0]] * len(seeds), ":", color="grey", label="no gain (flat)")
        right.set_xticks(seeds, [str(s) for s in seeds])
    for seeds_target, target in LEARNER_TARGETS.items():
        right.plot([seeds_target], [target], "r*", markersize=12)
    right.plot([], [], "r*", label="targets")
    right.set_xlabel("seeds")
    right.set_ylabel("agent-steps/s (all seeds together)")
    right.set_title("9x9, 3 UAVs, global: cost vs seeds")
    ticks = [t * 10**e for e in range(1, 7) for t in (1, 2, 5)]
    for ax in (left, right):
        ax.xaxis.set_minor_locator(NullLocator())
        low, high = ax.get_ylim()
        shown = [t for t in ticks if low <= t <= high]
        ax.set_yticks(shown, [f"{t:,}" for t in shown])
        ax.yaxis.set_minor_locator(NullLocator())
        ax.grid(True, alpha=0.3)
        ax.legend()
    fig.suptitle(f"jaxswarm learner throughput ({jax.devices()[0].platform})")
    fig.savefig(path, dpi=110)
    return True


# ----------------------------------------------------------------------------------- the CLI


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="jaxswarm-bench", description="Measure env and learner throughput on this machine."
    )
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--full", action="store_true", help="every case (the default, ~20 min)")
    group.add_argument("--quick", action="store_true", help="reduced set, under 5 minutes")
    group.add_argument("--smoke", action="store_true", help="tiny 3x3 cases, 1 repeat (tests)")
    parser.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_OUT,
        help=f"output folder (default {DEFAULT_OUT}, git-ignored; results/bench: the tracked one)",
    )
    parser.add_argument(
        "--cases", default=None, help=f"comma-separated subset of {','.join(ALL_CASES)}"
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    mode = "smoke" if args.smoke else "quick" if args.quick else "full"
    if args.cases is None:
        cases = ALL_CASES if mode == "full" else ("peak", "env", "learner", "coverage", "headline")
    else:
        cases = tuple(c.strip() for c in args.cases.split(",") if c.strip())
        unknown = sorted(set(cases) - set(ALL_CASES))
        if unknown or not cases:
            raise BenchError(
                f"--cases: unknown case(s) {', '.join(unknown) or '(none given)'}; "
                f"choose from {','.join(ALL_CASES)}"
            )
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    machine = machine_info()
    load_before = load_average()
    start = time.perf_counter()
    command = "jaxswarm-bench " + " ".join(argv if argv is not None else sys.argv[1:])
    name = machine["slug"] if mode == "full" else f"{machine['slug']}-{mode}"
    path = out / f"{name}.json"
    records: list[dict] = []

    def report(complete: bool) -> dict:
        return build_report(
            command,
            mode,
            machine,
            load_before,
            load_average(),
            time.perf_counter() - start,
            records,
            complete,
        )

    def emit(record: dict) -> None:
        print(json.dumps(record), flush=True)
        records.append(record)
        path.write_text(json.dumps(report(False), indent=1) + "\n")  # survives an interruption

    run_bench(mode, cases, emit)
    final = report(True)
    path.write_text(json.dumps(final, indent=1) + "\n")
    if mode == "full":
        write_figures(out, final)
    print(json.dumps({"case": "summary", **final["summary"], "file": str(path)}))
    return 0


def build_report(
    command: str,
    mode: str,
    machine: dict,
    load_before: str,
    load_after: str,
    wall_s: float,
    records: list[dict],
    complete: bool = True,
) -> dict:
    """The JSON document: machine, load, analytic costs, summary and every record."""
    return {
        "command": command,
        "mode": mode,
        "complete": complete,
        "machine": machine,
        "load_before": load_before,
        "load_after": load_after,
        "wall_s": wall_s,
        "flops_per_agent_step": {
            f"{s}x{s}": flops_per_agent_step(s, s, TrainConfig()) for s in (5, 9, 15)
        },
        "summary": summarise(records),
        "records": list(records),
    }


def write_figures(out: Path, report: dict) -> None:
    """``scaling.png`` and ``README.md`` in ``out`` from a report."""
    plot_scaling(out / "scaling.png", report["records"])
    write_readme(out / "README.md", report)


def _main() -> None:
    try:
        raise SystemExit(main())
    except BenchError as error:
        print(f"jaxswarm-bench: {error}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    _main()
