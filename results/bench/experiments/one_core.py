"""One device's learner held to one core or free to use both, and the matmul peak each way
(issue 15's "executed FLOPs >= 50% of the matmul peak").

``jaxswarm-bench`` times a learner case on one device, while XLA spreads the matmul peak's
work over every core. This runs, in turn, ROUNDS times, each in a fresh child process:

- ``peak``: ``bench.probes.peak_matmul`` (1024 x 1024, the fastest of 30 calls), free and held to
  one CPU (``os.sched_setaffinity`` before JAX starts, so XLA's thread pool has one core);
- ``learner``: the bench's 9x9, 3 UAVs, 64 seeds, global case with the default fit (the
  kernel), in blocks of one seed (the CLI's layout) and in one wide vmap, free and held to one
  CPU, with its executed FLOP/s by the kernel's own count (``bench.flops.flops_per_agent_step``).

    python results/bench/experiments/one_core.py [ROUNDS]    # default 2

Prints one line per child: the figure, and its share of the peak of the same cores.
"""

import json
import os
import subprocess
import sys

CHILD = """
import json, os, sys
cpu = int(sys.argv[2])
if cpu >= 0:
    os.sched_setaffinity(0, {cpu})
from jaxswarm.bench.cases import learner_throughput
from jaxswarm.bench.flops import flops_per_agent_step
from jaxswarm.bench.probes import peak_matmul
from jaxswarm.config import TrainConfig
if sys.argv[1] == "peak":
    print(json.dumps({"flops_per_s": peak_matmul(1024, 30)["flops_per_s"]}))
else:
    block = int(sys.argv[1]) or None
    r = learner_throughput(9, 9, 3, 64, seed_block=block, repeats=5)
    rate = r["agent_steps_per_s"]
    cost = flops_per_agent_step(9, 9, TrainConfig(forward=r["forward"]))
    print(json.dumps({"mode": r["mode"], "forward": r["forward"], "agent_steps_per_s": rate,
                      "best": r["agent_steps_per_s_max"],
                      "executed_flops_per_s": cost["executed_flops"] * rate}))
"""


def child(what: str, cpu: int) -> dict:
    done = subprocess.run(
        [sys.executable, "-c", CHILD, what, str(cpu)], capture_output=True, text=True, check=True
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(rounds: int = 2) -> None:
    cpu = min(os.sched_getaffinity(0))
    cores = len(os.sched_getaffinity(0))
    for round_ in range(1, rounds + 1):
        peaks = {held: child("peak", cpu if held else -1)["flops_per_s"] for held in (True, False)}
        for held, flops in peaks.items():
            where = f"cpu {cpu}" if held else f"{cores} cores"
            print(f"round {round_}  peak     {where:8s}  {flops / 1e9:6.1f} GFLOP/s", flush=True)
        for block in ("1", "0"):
            for held in (True, False):
                r = child(block, cpu if held else -1)
                where = f"cpu {cpu}" if held else f"{cores} cores"
                share = r["executed_flops_per_s"] / peaks[held]
                print(
                    f"round {round_}  {r['mode']:7s}  {where:8s}  {r['forward']}: "
                    f"{r['agent_steps_per_s']:7,.0f} agent-steps/s (best call {r['best']:,.0f}), "
                    f"{r['executed_flops_per_s'] / 1e9:5.1f} GFLOP/s, {100 * share:4.1f}% of "
                    "the peak of the same cores",
                    flush=True,
                )


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:]))
