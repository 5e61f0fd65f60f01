"""The coverage learner's speed at two network widths, and rejax's PQN beside it (issue 13, P6).

P6 asks, at 1 seed on 9x9 with 3 UAVs, for >= 50,000 agent-steps/s with a network that meets
L1, >= 50% of the matmul peak measured in the same run, and >= 1.5x rejax's PQN on the same
single-UAV task. This times the pqn preset (the sum mixer) at ``width`` 256 (the preset) and
128, in turn, ``ROUNDS`` times, with ``jaxswarm.bench.coverage`` (the bench's own case), the
matmul peak before and after, and then pqn against rejax at width 128 on 9x9 with 1 UAV.

    python results/bench/experiments/coverage_width.py [ROUNDS]   # default 2
"""

import json
import sys

from jaxswarm.bench import coverage as bench
from jaxswarm.bench.probes import peak_matmul

REPEATS = 3  # timed evaluation blocks per measurement (8 updates each)


def measure(width: int, uavs: int, peak: float) -> dict:
    cfg = bench.bench_config(9, 9, uavs, 1, REPEATS + 1, width=width)
    r = bench.pqn_throughput(cfg, REPEATS)
    r["executed_util"] = r["executed_flops_per_agent_step"] * r["agent_steps_per_s"] / peak
    return r


def main() -> None:
    rounds = int(sys.argv[1]) if len(sys.argv) > 1 else 2
    peaks = [peak_matmul(1024, 5)["flops_per_s"]]
    rows = []
    for _ in range(rounds):
        for width in (256, 128):
            r = measure(width, 3, peaks[0])
            rows.append(r)
            print(
                f"9x9/3, 1 seed, 2x{width}: {r['agent_steps_per_s']:,.0f} agent-steps/s "
                f"(blocks {', '.join(f'{x:,.0f}' for x in r['rates'])}), "
                f"{100 * r['executed_util']:.1f}% of the matmul peak, "
                f"{r['executed_flops_per_agent_step'] / 1e6:.2f} MFLOP per agent-step",
                flush=True,
            )
    peaks.append(peak_matmul(1024, 5)["flops_per_s"])
    print(f"matmul peak before / after: {peaks[0] / 1e9:.1f} / {peaks[1] / 1e9:.1f} GFLOP/s")
    cfg = bench.bench_config(9, 9, 1, 1, REPEATS + 1, width=128)
    ours = bench.pqn_throughput(cfg, REPEATS)
    theirs = bench.rejax_throughput(cfg)
    if theirs is not None:
        print(
            f"9x9/1, 2x128: pqn {ours['agent_steps_per_s']:,.0f}, rejax "
            f"{theirs['agent_steps_per_s']:,.0f} agent-steps/s: "
            f"{ours['agent_steps_per_s'] / theirs['agent_steps_per_s']:.2f}x"
        )
    keep = ("network", "agent_steps_per_s", "rates", "executed_util", "compile_s")
    print(json.dumps([{k: r[k] for k in keep} for r in rows]))


if __name__ == "__main__":
    main()
