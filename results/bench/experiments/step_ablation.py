"""The step loop with the fit kernel: the block of one vmapped or not, and what its parts cost
(issue 15).

Compiles the same work (2 episodes of 100 steps of SEEDS seeds, 9x9, 3 UAVs, global, the fit
kernel) as five programs in one process and times them in turn, REPEATS times each:

- ``vmapped``: blocks of one seed vmapped (``lax.map(..., batch_size=1)``), the runner's layout
  before the twentieth session;
- ``unvmapped``: blocks of one seed without vmap (``devices.map_blocks``, the runner's layout
  now), checked bit for bit against ``vmapped``;
- ``no fit``, ``no acting forward``, ``no random draws``: ``unvmapped`` with that part of the
  learner replaced by a stand-in of the same shapes (the fit returns its inputs, the Q-values
  are a slice of the input, the action is the greedy one), so the gap to ``unvmapped`` is what
  the part costs. These change what is computed: they are timings, not results.

    python results/bench/experiments/step_ablation.py [SEEDS REPEATS]   # default 4 5

Prints microseconds per agent-step played (the fastest and the median call).
"""

import statistics
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxswarm.config import TrainConfig
from jaxswarm.core import train
from jaxswarm.runtime.devices import is_key, map_blocks


def leaves(tree) -> list[np.ndarray]:
    return [np.asarray(jax.random.key_data(x) if is_key(x) else x) for x in jax.tree.leaves(tree)]


def main(seeds: int = 4, repeats: int = 5) -> None:
    cfg = TrainConfig(
        rows=9, cols=9, num_uavs=3, seeds=seeds, episodes=2, max_steps=100, forward="kernel"
    )
    init, run = train.make_stages(cfg, train.square_task(cfg))
    states = jax.jit(jax.vmap(init))(jax.random.split(jax.random.key(0), seeds))
    until = jnp.int32(cfg.episodes)

    def compiled(vmap_one: bool):
        # a new function each time: jit caches its trace by the function, and the stand-ins
        # below are only seen by a new trace
        def blocks(s, u):
            return map_blocks(lambda x: run(x, u), s, 1, vmap_one=vmap_one)

        return jax.jit(blocks).lower(states, until).compile()

    programs = {"vmapped": compiled(True), "unvmapped": compiled(False)}

    def no_fit(net, opt_state, memory, key, cfg, hparams):
        return net, opt_state, memory.reward[0]

    def no_forward(net, x, cfg):
        return x[:4] * net["params"]["out"]["bias"]

    def greedy(key, q, epsilon, allowed):
        return jnp.argmax(q).astype(jnp.int32)

    stand_ins = {
        "no fit": ("fit", no_fit),
        "no acting forward": ("q_values", no_forward),
        "no random draws": ("select_action", greedy),
    }
    for name, (attribute, stand_in) in stand_ins.items():
        original = getattr(train, attribute)
        setattr(train, attribute, stand_in)
        try:
            programs[name] = compiled(False)
        finally:
            setattr(train, attribute, original)
    outs = {name: jax.block_until_ready(p(states, until)) for name, p in programs.items()}
    same = all(
        np.array_equal(a, b)
        for a, b in zip(leaves(outs["vmapped"]), leaves(outs["unvmapped"]), strict=True)
    )
    played = {name: int(train.agent_steps(out.metrics)) for name, out in outs.items()}
    times: dict[str, list[float]] = {name: [] for name in programs}
    for _ in range(repeats):
        for name, program in programs.items():
            t0 = time.perf_counter()
            jax.block_until_ready(program(states, until))
            times[name].append((time.perf_counter() - t0) / played[name] * 1e6)
    print(f"{seeds} seeds, {repeats} calls each in turn; vmapped = unvmapped bit for bit: {same}")
    for name, t in times.items():
        print(f"  {name:18s} {min(t):7.1f} us per agent-step (median {statistics.median(t):.1f})")


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:3]))
