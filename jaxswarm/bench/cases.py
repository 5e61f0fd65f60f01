"""The measured cases of ``jaxswarm-bench``: the paper's learner's throughput, the fit alone, and
the headline command in a fresh process.

Learner work is fixed: every episode is capped at ``max_steps`` simultaneous steps, fewer than the
``ceil((cells - 1) / uavs)`` steps any coverage needs, so no episode ends early and every seed of
a vmapped batch plays the same number of agent-steps; the count is read back from the metrics
(``train.agent_steps``). Each timing: compile (reported apart), one warm-up call, ``repeats``
timed calls, median. Host-only timing code; the measured functions are the package's own.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import jax
import jax.numpy as jnp

from jaxswarm.agents.paper import train
from jaxswarm.agents.paper.fit_kernel import bits_free_of_vmap, resolve_forward
from jaxswarm.agents.paper.paper import fit
from jaxswarm.bench import hlo
from jaxswarm.bench.timing import interleaved_times, median_time
from jaxswarm.config import TrainConfig, load_config
from jaxswarm.runtime import compile_cache
from jaxswarm.runtime.devices import map_blocks


class BenchError(ValueError):
    """A bad bench argument; the message is one line naming it."""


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


@dataclass(frozen=True)
class _Timing:
    """One learner layout's timing: ``times`` (seconds) of the timed calls, ``final`` the state
    (a list of states, looped) after one more call, ``width`` the seeds one kernel launch
    serves, ``kernels`` those one iteration of the step loop launches (``hlo``), ``ref_times``
    the plain-forward reference's, timed in turn (None: no reference)."""

    compile_s: float
    run_s: float
    times: list[float]
    final: object
    played: int
    width: int
    kernels: int
    ref_times: list[float] | None = None


def _time_looped(init, run, keys, until, repeats: int) -> _Timing:
    """``jit(run)`` of one seed called once per key in a Python loop (dispatch is asynchronous;
    blocks at the end)."""
    start = time.perf_counter()
    init_c = jax.jit(init).lower(keys[0]).compile()
    states = [jax.block_until_ready(init_c(key)) for key in keys]
    run_c = jax.jit(run).lower(states[0], until).compile()
    compile_s = time.perf_counter() - start

    def call():
        return [run_c(state, until) for state in states]

    run_s, times = median_time(call, repeats)
    final = call()
    played = sum(int(train.agent_steps(s.metrics)) for s in final)
    kernels = hlo.step_loop_kernels(run_c.as_text())["kernels"]
    return _Timing(compile_s, run_s, times, final, played, 1, kernels)


def _time_vmapped(
    cfg: TrainConfig, init, keys, until, repeats: int, seed_block: int | None, reference: bool
) -> _Timing:
    """``jit(vmap(run))`` over ``keys``, or blocks of ``seed_block`` of them in one call; with
    ``reference``, timed in turn with the same work and ``forward = "plain"``."""
    start = time.perf_counter()
    init_c = jax.jit(jax.vmap(init)).lower(keys).compile()
    states = jax.block_until_ready(init_c(keys))
    run_c = _compiled_run(cfg, states, until, seed_block)
    compile_s = time.perf_counter() - start
    width = seed_block or keys.shape[0]  # seeds that share one launch of each kernel
    ref_times = None
    if reference:
        ref_c = _compiled_run(cfg.replace(forward="plain"), states, until, seed_block)
        times, ref_times = interleaved_times(
            (lambda: run_c(states, until), lambda: ref_c(states, until)), repeats
        )
        run_s = statistics.median(times)
    else:
        run_s, times = median_time(lambda: run_c(states, until), repeats)
    final = run_c(states, until)
    played = int(train.agent_steps(final.metrics))
    kernels = hlo.step_loop_kernels(run_c.as_text())["kernels"]
    return _Timing(compile_s, run_s, times, final, played, width, kernels, ref_times)


def _learner_record(
    cfg: TrainConfig, mode: str, timing: _Timing, repeats: int
) -> dict[str, object]:
    """The ``learner`` case's JSON record of ``cfg`` timed in layout ``mode``."""
    played, times = timing.played, timing.times
    record = {
        "case": "learner",
        "map": f"{cfg.rows}x{cfg.cols}",
        "uavs": cfg.num_uavs,
        "seeds": cfg.seeds,
        "controller": cfg.controller,
        "mode": mode,
        "forward": cfg.forward,
        "max_steps": cfg.max_steps,
        "episodes": cfg.episodes,
        "agent_steps": played,
        "agent_steps_per_s": played / timing.run_s,
        "compile_s": timing.compile_s,
        "run_s": timing.run_s,
        "times_s": times,
        "repeats": repeats,
        "agent_steps_per_s_min": played / max(times),
        "agent_steps_per_s_max": played / min(times),
        # kernels one iteration of the step loop launches (optimised HLO, bench.hlo), and per
        # agent-step: that over the UAVs and the seeds vmapped into each launch
        "kernels_per_step": timing.kernels,
        "kernels_per_agent_step": timing.kernels / (cfg.num_uavs * timing.width),
    }
    if timing.ref_times is not None:
        ref_rate = played / statistics.median(timing.ref_times)
        record.update(
            reference="plain forward, same layout, interleaved",
            reference_times_s=timing.ref_times,
            reference_agent_steps_per_s=ref_rate,
            ratio_to_reference=record["agent_steps_per_s"] / ref_rate,
        )
    return record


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
    the case (``interleaved_times``); the record gains the reference's rate and the ratio.

    ``looped=False``: ``jit(vmap(run))`` over ``seeds``; ``looped=True``: ``jit(run)`` of one seed
    called ``seeds`` times in a Python loop (dispatch is asynchronous; blocks at the end);
    ``seed_block=B``: one compiled call playing blocks of ``B`` vmapped seeds one after another
    (``devices.map_blocks``, as the runner plays them: the CLI's default layout on a CPU has
    ``B = 1``, unvmapped with the fit kernel).
    ``forward``: how the network is evaluated and fitted (``TrainConfig.forward``; the default
    "auto" is ``"kernel"``, the fit as one C++ kernel, where it can run, else ``"folded"``).
    Returns the record, or ``(record, cfg, final state)`` with ``return_state``.
    """
    work = fixed_work(rows, cols, uavs, seeds, min_agent_steps)
    cfg = _learner_cfg(rows, cols, uavs, seeds, controller, work, forward)
    init, run = train.make_stages(cfg, train.square_params_of(cfg))
    keys = jax.random.split(jax.random.key(cfg.seed), seeds)
    until = jnp.asarray(cfg.episodes, jnp.int32)
    if looped:
        timing = _time_looped(init, run, keys, until, repeats)
    else:
        timing = _time_vmapped(cfg, init, keys, until, repeats, seed_block, reference)
    expected = seeds * cfg.episodes * cfg.max_steps * uavs
    if timing.played != expected:  # an episode ended early: not the work we meant to time
        raise RuntimeError(f"played {timing.played} agent-steps, expected {expected}")
    mode = "loop" if looped else f"block{seed_block}" if seed_block else "vmap"
    record = _learner_record(cfg, mode, timing, repeats)
    return (record, cfg, timing.final) if return_state else record


def _compiled_run(cfg: TrainConfig, states, until, seed_block: int | None):
    """``run`` of ``cfg`` compiled for ``states`` in the vmapped or seed-block layout."""
    _, run = train.make_stages(cfg, train.square_params_of(cfg))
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
    run_s, _ = median_time(lambda: run(state.net, state.opt_state, memory, keys), repeats)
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
