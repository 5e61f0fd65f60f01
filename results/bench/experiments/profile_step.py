"""Where the paper learner's step spends its time on a CPU: a profile by kernel (issue 15).

Plays 100 steps x 2 episodes of one seed (9x9, 3 UAVs, global, the code's defaults) under
``jax.profiler.trace`` and sums the trace's kernel events by name. The shares survive a loaded
machine better than the absolute times (the profiler itself adds per-event cost).

    python results/bench/experiments/profile_step.py
"""

import collections
import glob
import gzip
import json
import shutil
import tempfile

import jax
import jax.numpy as jnp

from jaxswarm.config import TrainConfig
from jaxswarm.core import train

NOT_KERNELS = ("$", "ThunkExecutor", "PjitFunction", "CommonPjRt", "while.")


def main() -> None:
    cfg = TrainConfig(rows=9, cols=9, num_uavs=3, seeds=1, episodes=2, max_steps=100)
    init, run = train.make_stages(cfg, train.square_task(cfg))
    states = jax.jit(jax.vmap(init))(jax.random.split(jax.random.key(0), 1))
    until = jnp.int32(cfg.episodes)
    blocks = jax.jit(lambda s, u: jax.lax.map(lambda x: run(x, u), s, batch_size=1))
    compiled = blocks.lower(states, until).compile()
    jax.block_until_ready(compiled(states, until))
    folder = tempfile.mkdtemp(prefix="jaxswarm-profile-")
    with jax.profiler.trace(folder):
        jax.block_until_ready(compiled(states, until))
    (path,) = glob.glob(f"{folder}/**/*.trace.json.gz", recursive=True)
    with gzip.open(path) as f:
        events = json.load(f)["traceEvents"]
    shutil.rmtree(folder, ignore_errors=True)
    time_us, calls = collections.Counter(), collections.Counter()
    for e in events:
        if e.get("ph") == "X" and not e["name"].startswith(NOT_KERNELS):
            group = e["name"].split(".")[0].rstrip("0123456789_")
            time_us[group] += e["dur"]
            calls[group] += 1
    agent_steps = cfg.episodes * cfg.max_steps * cfg.num_uavs
    total = sum(time_us.values())
    print(f"{sum(calls.values()) / agent_steps:.0f} kernel events per agent-step")
    for group, us in time_us.most_common(12):
        print(
            f"{group:40s} {100 * us / total:5.1f}% of kernel time, "
            f"{calls[group] / agent_steps:5.1f} per agent-step, {us / calls[group]:7.1f} us each"
        )


if __name__ == "__main__":
    main()
