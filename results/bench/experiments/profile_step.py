"""Where the paper learner's step spends its time on a CPU: a profile by kernel (issue 15).

Plays 100 steps x 2 episodes of SEEDS seeds (9x9, 3 UAVs, global, the code's defaults) in
blocks of BLOCK seeds (``devices.map_blocks``, as the runner plays them: a block of one is
unvmapped with the fit kernel), played one after another in one call, under ``jax.profiler.trace``,
and sums the trace's kernel events by name. It also times the same call without the profiler
(median of 5), so the profiler's own cost per event shows as the gap between the two. The shares
survive a loaded machine better than the absolute times.

    python results/bench/experiments/profile_step.py [SEEDS BLOCK [names] [forward=F]]
                                                     # default 1 1, forward=folded

With ``names``, it also lists the 12 costliest kernels one by one with their output shape and
the operations fused into them, read from the optimised HLO, so a group can be traced back to
the learner's code.
"""

import collections
import glob
import gzip
import json
import re
import shutil
import statistics
import sys
import tempfile
import time

import jax
import jax.numpy as jnp

from jaxswarm.config import TrainConfig
from jaxswarm.core import train
from jaxswarm.core.fit_kernel import bits_free_of_vmap
from jaxswarm.runtime.devices import map_blocks

NOT_KERNELS = ("$", "ThunkExecutor", "PjitFunction", "CommonPjRt", "while.")


def compiled_blocks(seeds: int, block: int, forward: str):
    """The profiled work: 2 episodes of 100 steps of ``seeds`` seeds (9x9, 3 UAVs, global, the
    code's defaults) in blocks of ``block`` as the runner plays them, compiled and run once.
    Returns ``(cfg, compiled, call)``; ``call()`` plays it again and blocks until it is done."""
    cfg = TrainConfig(
        rows=9, cols=9, num_uavs=3, seeds=seeds, episodes=2, max_steps=100, forward=forward
    )
    init, run = train.make_stages(cfg, train.square_task(cfg))
    states = jax.jit(jax.vmap(init))(jax.random.split(jax.random.key(0), seeds))
    until = jnp.int32(cfg.episodes)
    vmap_one = not bits_free_of_vmap(cfg)  # as the runner plays a block (devices.map_blocks)
    blocks = jax.jit(lambda s, u: map_blocks(lambda x: run(x, u), s, block, vmap_one=vmap_one))
    compiled = blocks.lower(states, until).compile()

    def call():
        return jax.block_until_ready(compiled(states, until))

    call()
    return cfg, compiled, call


def main() -> None:
    seeds, block = (int(a) for a in sys.argv[1:3]) if len(sys.argv) > 2 else (1, 1)
    forward = next((a.split("=", 1)[1] for a in sys.argv[3:] if a.startswith("forward=")), "folded")
    cfg, compiled, call = compiled_blocks(seeds, block, forward)
    walls = []
    for _ in range(5):
        start = time.perf_counter()
        call()
        walls.append(time.perf_counter() - start)
    wall = statistics.median(walls)
    folder = tempfile.mkdtemp(prefix="jaxswarm-profile-")
    with jax.profiler.trace(folder):
        call()
    (path,) = glob.glob(f"{folder}/**/*.trace.json.gz", recursive=True)
    with gzip.open(path) as f:
        events = json.load(f)["traceEvents"]
    shutil.rmtree(folder, ignore_errors=True)
    time_us, calls = collections.Counter(), collections.Counter()
    named_us, named_calls = collections.Counter(), collections.Counter()
    for e in events:
        if e.get("ph") == "X" and not e["name"].startswith(NOT_KERNELS):
            group = e["name"].split(".")[0].rstrip("0123456789_")
            time_us[group] += e["dur"]
            calls[group] += 1
            named_us[e["name"]] += e["dur"]
            named_calls[e["name"]] += 1
    agent_steps = seeds * cfg.episodes * cfg.max_steps * cfg.num_uavs
    total = sum(time_us.values())
    print(f"{seeds} seeds in blocks of {block}: {agent_steps / wall:,.0f} agent-steps/s untraced")
    print(
        f"{sum(calls.values()) / agent_steps:.0f} kernel events per agent-step, "
        f"{total / agent_steps:.0f} us of kernel time per agent-step traced, "
        f"{1e6 * wall / agent_steps:.0f} us of wall time untraced"
    )
    for group, us in time_us.most_common(12):
        print(
            f"{group:40s} {100 * us / total:5.1f}% of kernel time, "
            f"{calls[group] / agent_steps:5.1f} per agent-step, {us / calls[group]:7.1f} us each"
        )
    if "names" in sys.argv[3:]:
        print_named(compiled.as_text(), named_us, named_calls, total, agent_steps)


def print_named(hlo: str, named_us, named_calls, total: float, agent_steps: int) -> None:
    """The costliest kernels by instance: share, launches per agent-step, shape, fused ops."""
    bodies = {}  # computation name -> its text
    for block in hlo.split("\n\n"):
        header = re.match(r"^(?:ENTRY )?%?([\w.\-]+) ", block.strip())
        if header:
            bodies[header.group(1)] = block
    for name, us in named_us.most_common(12):
        line = re.search(rf"%{re.escape(name)} = (\S+) (\w[\w-]*)\((.*)", hlo)
        shape, opcode, ops = "?", "?", ""
        if line:
            shape, opcode = line.group(1), line.group(2)
            called = re.search(r"calls=%?([\w.\-]+)", line.group(3))
            if called and called.group(1) in bodies:
                found = re.findall(r"= \S+ ([a-z][\w-]*)\(", bodies[called.group(1)])
                ops = ", ".join(f"{op} x{n}" for op, n in collections.Counter(found).most_common(6))
        print(
            f"  {name:36s} {100 * us / total:5.1f}%, {named_calls[name] / agent_steps:5.2f} per "
            f"agent-step, {opcode} -> {shape[:60]}  [{ops}]"
        )


if __name__ == "__main__":
    main()
