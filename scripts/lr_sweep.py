"""A learning-rate sweep, 8 learning rates x 8 seeds of the paper preset: compiles and seconds.

``--mode vmap`` (hyperparameters as leaves): one ``make_train``, ``jax.vmap`` over the seeds and
over ``PaperHParams`` with 8 learning rates: one compilation of the training loop.
``--mode per-value`` (the only way before, commit 46c0786): one ``make_train`` per learning rate
(``cfg.replace(learning_rate=lr)``), vmapped over the seeds: one compilation per value. It runs
on either layout (``jaxswarm.agents.paper.train`` or the old ``jaxswarm.train``), so the before
numbers come from the old code itself: ``cd <checkout of 46c0786> && PYTHONPATH=. python
<this file> --mode per-value``.

Compilations are counted with ``jax.monitoring``: every XLA backend compile of the process
(the training loop and the few tiny helper programs, e.g. the key split) and its seconds, plus
jaxpr tracing and lowering seconds. Prints one JSON line.
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

try:
    from jaxswarm.agents.paper.train import make_train, square_params_of
    from jaxswarm.config import TrainConfig, load_config, preset_path
except ImportError:  # the layout before the reorganisation (commit 46c0786)
    from jaxswarm.train import make_train, square_params_of

    from jaxswarm.config import TrainConfig, load_config

    def preset_path(name: str) -> Path:
        return Path("configs") / f"{name}.toml"  # where the presets were then


LEARNING_RATES = np.logspace(-4, -1, 8).astype(np.float32).tolist()
SEEDS = 8
# forward: the XLA fit, as the committed sweep.jsonl was made (the default before "auto")
BASE = TrainConfig(
    rows=5, cols=5, num_uavs=2, episodes=3, seeds=SEEDS, max_steps=100, forward="folded"
)

EVENTS = {
    "/jax/core/compile/backend_compile_duration": "backend_compile",
    "/jax/core/compile/jaxpr_trace_duration": "trace",
    "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower",
}
counts: collections.Counter = collections.Counter()
seconds: collections.Counter = collections.Counter()
big: list[float] = []  # backend compiles over 1 s: the training loop's


def listen(event: str, duration: float, **_) -> None:
    if event in EVENTS:
        counts[EVENTS[event]] += 1
        seconds[EVENTS[event]] += duration
        if event.endswith("backend_compile_duration") and duration > 1.0:
            big.append(duration)


def sweep_vmap(cfg: TrainConfig, keys: jax.Array):
    from jaxswarm.agents.paper.paper import hparams_from_config

    task = square_params_of(cfg)
    hp = hparams_from_config(cfg, task)
    lrs = jnp.asarray(LEARNING_RATES, jnp.float32)
    hps = jax.tree.map(lambda leaf: jnp.broadcast_to(leaf, (len(lrs),)), hp)
    hps = hps.replace(learning_rate=lrs)
    train = jax.vmap(jax.vmap(make_train(cfg, task), (0, None)), (None, 0))  # (lr, seed)
    _, metrics = jax.jit(train)(keys, hps)
    return np.asarray(metrics.solved), np.asarray(metrics.visited)


def sweep_per_value(cfg: TrainConfig, keys: jax.Array):
    solved, visited = [], []
    for lr in LEARNING_RATES:
        one = cfg.replace(learning_rate=float(lr))
        _, metrics = jax.jit(jax.vmap(make_train(one, square_params_of(one))))(keys)
        solved.append(np.asarray(metrics.solved))
        visited.append(np.asarray(metrics.visited))
    return np.stack(solved), np.stack(visited)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mode", choices=["vmap", "per-value"], required=True)
    args = parser.parse_args()
    cfg = load_config(preset_path("paper"), BASE)
    keys = jax.random.split(jax.random.key(0), SEEDS)
    jax.block_until_ready(keys)
    jax.monitoring.register_event_duration_secs_listener(listen)
    t0 = time.perf_counter()
    sweep = sweep_vmap if args.mode == "vmap" else sweep_per_value
    solved, visited = sweep(cfg, keys)  # (lr, seed, episode)
    wall = time.perf_counter() - t0
    row = {
        "mode": args.mode,
        "learning_rates": LEARNING_RATES,
        "seeds": SEEDS,
        "config": "paper, 5x5, 2 UAVs, 3 episodes, max_steps 100",
        "compiles_total": counts["backend_compile"],
        "compiles_over_1s": len(big),
        "compile_s": round(seconds["backend_compile"], 2),
        "trace_and_lower_s": round(seconds["trace"] + seconds["lower"], 2),
        "wall_s": round(wall, 2),
        "solved_per_lr": solved.sum(axis=(1, 2)).tolist(),
        "mean_visited_per_lr": visited.mean(axis=(1, 2)).round(3).tolist(),
        "jax": jax.__version__,
    }
    print(json.dumps(row))
    return 0


if __name__ == "__main__":
    sys.exit(main())
