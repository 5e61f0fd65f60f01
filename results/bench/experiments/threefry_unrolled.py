"""Does the step loop's kernel count limit the paper learner's speed on a CPU? (issue 15)

JAX lowers the Threefry hash with a rolled 5-trip ``while`` on CPU. Every key split and draw of
the step then launches about 80 small kernels, most of them loop-carried copies. This script
compiles the same ``run`` twice in one process, first with JAX's CPU lowering and then with an
unrolled hash written here (the Threefry-2x32 20-round schedule, bit-identical). It prints the
kernels per step (``jaxswarm.bench.hlo``), checks that the two programs give the same bits, and
times them in turn.

    python results/bench/experiments/threefry_unrolled.py 9 3   # map side, UAVs
"""

import statistics
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from jax.extend.random import threefry2x32_p
from jax.interpreters import mlir

from jaxswarm.bench import hlo
from jaxswarm.config import TrainConfig
from jaxswarm.core import train
from jaxswarm.runtime.devices import is_key

ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))


def rotate_left(v, r):
    return (v << np.uint32(r)) | (v >> np.uint32(32 - r))


def threefry_unrolled(k1, k2, x1, x2):
    """Threefry-2x32, 20 rounds: 5 groups of 4 rounds, a key injection after each group."""
    keys = (k1, k2, k1 ^ k2 ^ np.uint32(0x1BD11BDA))
    a, b = x1 + keys[0], x2 + keys[1]
    for group in range(5):
        for r in ROTATIONS[group % 2]:
            a = a + b
            b = rotate_left(b, r) ^ a
        a = a + keys[(group + 1) % 3]
        b = b + keys[(group + 2) % 3] + np.uint32(group + 1)
    return a, b


def main(side: int, uavs: int, repeats: int = 5) -> None:
    # the XLA fit, as its recorded figures were timed (the default before "auto")
    cfg = TrainConfig(
        rows=side, cols=side, num_uavs=uavs, seeds=4, episodes=3, max_steps=100, forward="folded"
    )
    init, run = train.make_stages(cfg, train.square_task(cfg))
    states = jax.jit(jax.vmap(init))(jax.random.split(jax.random.key(0), 4))
    until = jnp.int32(cfg.episodes)

    def compiled():
        blocks = jax.jit(lambda s, u: jax.lax.map(lambda x: run(x, u), s, batch_size=1))
        return blocks.lower(states, until).compile()

    rolled = compiled()
    lowering = mlir.lower_fun(threefry_unrolled, multiple_results=True)
    mlir.register_lowering(threefry2x32_p, lowering, platform="cpu")
    unrolled = compiled()
    outs = [jax.block_until_ready(c(states, until)) for c in (rolled, unrolled)]
    same = all(
        np.array_equal(
            np.asarray(jax.random.key_data(x) if is_key(x) else x),
            np.asarray(jax.random.key_data(y) if is_key(y) else y),
        )
        for x, y in zip(jax.tree.leaves(outs[0]), jax.tree.leaves(outs[1]), strict=True)
    )
    times = {"rolled": [], "unrolled": []}
    for _ in range(repeats):
        for name, c in (("rolled", rolled), ("unrolled", unrolled)):
            t0 = time.perf_counter()
            jax.block_until_ready(c(states, until))
            times[name].append(time.perf_counter() - t0)
    for name, c in (("rolled", rolled), ("unrolled", unrolled)):
        count = hlo.step_loop_kernels(c.as_text())
        print(
            f"{name}: {count['kernels']} kernels per step {count['by_opcode']}, "
            f"times {[round(t, 3) for t in times[name]]}"
        )
    ratio = statistics.median(times["rolled"]) / statistics.median(times["unrolled"])
    print(f"bit-identical: {same}; unrolled is {ratio:.3f}x the rolled (median of {repeats})")


if __name__ == "__main__":
    main(int(sys.argv[1]), int(sys.argv[2]))
