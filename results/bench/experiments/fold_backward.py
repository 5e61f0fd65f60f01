"""The fold's two backward passes, timed in turn in one process (issue 15).

``forward = "folded"`` forms the rank-4 gradient ``dW1 = G W2^T`` as four broadcast multiply-adds
that XLA fuses into RMSprop; ``"folded-matmul"`` lets autodiff form it with a matmul and leaves
RMSprop a plain elementwise pass. Same function, other rounding (tests/test_learner.py).

    python results/bench/experiments/fold_backward.py SEEDS BLOCK   # e.g. 1 1, 8 8, 32 1
"""

import statistics
import sys
import time

import jax
import jax.numpy as jnp

from jaxswarm.config import TrainConfig
from jaxswarm.core import train


def main(seeds: int, block: int, repeats: int = 5) -> None:
    base = TrainConfig(rows=9, cols=9, num_uavs=3, seeds=seeds, episodes=2, max_steps=100)
    until = jnp.int32(base.episodes)
    programs = {}
    for variant in ("folded", "folded-matmul"):
        cfg = base.replace(forward=variant)
        init, run = train.make_stages(cfg, train.square_task(cfg))
        states = jax.jit(jax.vmap(init))(jax.random.split(jax.random.key(0), seeds))
        blocks = jax.jit(
            lambda s, u, run=run: jax.lax.map(lambda x: run(x, u), s, batch_size=block)
        )
        compiled = blocks.lower(states, until).compile()
        jax.block_until_ready(compiled(states, until))
        programs[variant] = compiled, states
    times = {variant: [] for variant in programs}
    for _ in range(repeats):
        for variant, (compiled, states) in programs.items():
            t0 = time.perf_counter()
            jax.block_until_ready(compiled(states, until))
            times[variant].append(time.perf_counter() - t0)
    work = seeds * base.episodes * base.max_steps * base.num_uavs
    rates = {v: work / statistics.median(t) for v, t in times.items()}
    print(
        f"9x9/3 global, {seeds} seeds, block {block}: "
        + ", ".join(f"{v} {r:,.0f} agent-steps/s" for v, r in rates.items())
        + f"; folded-matmul / folded = {rates['folded-matmul'] / rates['folded']:.3f}"
    )


if __name__ == "__main__":
    main(int(sys.argv[1]), int(sys.argv[2]))
