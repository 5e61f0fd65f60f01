"""Train, then fly each trained network once greedily (no exploration, no learning).

For each preset and line: train 30 episodes x SEEDS seeds as the sweep does, then play one
exploration-free episode per seed with the final network (``jaxswarm.core.rollout``), and one more
for comparison with the network as initialised (untrained, same seeds). The environment and a
greedy policy are deterministic, so one episode per network is all there is. Beside it, the
random walk of the same budget (``jaxswarm.core.rollout``) and the training count.

Run from the repository root, one process per preset (each keeps about one core busy):
python scripts/greedy_eval.py paper & python scripts/greedy_eval.py original-code
(writes results/greedy_eval/greedy_<preset>.csv)
"""

import argparse
import csv
import time
from pathlib import Path

import jax
import numpy as np

from jaxswarm.analysis.table3 import random_walk
from jaxswarm.config import load_config
from jaxswarm.core.rollout import make_greedy_episode
from jaxswarm.core.train import make_stages, make_train, square_task

FOLDER = Path("results/greedy_eval")
SEEDS = 16
LINES = ((5, 1, "global"), (5, 2, "global"), (5, 2, "per-uav"), (6, 2, "global"))
LINES += ((6, 2, "per-uav"),)


def main(presets: list[str]) -> None:
    rows = []
    for preset in presets:
        # the committed CSVs were made with the XLA fit (the default before "auto")
        base = load_config(Path("configs") / f"{preset}.toml").replace(forward="folded")
        for n, k, controller in LINES:
            cfg = base.replace(rows=n, cols=n, num_uavs=k, controller=controller, seeds=SEEDS)
            task = square_task(cfg)
            keys = jax.random.split(jax.random.key(cfg.seed), SEEDS)
            start = time.perf_counter()
            state, metrics = jax.jit(jax.vmap(make_train(cfg, task)))(keys)
            play = jax.jit(jax.vmap(make_greedy_episode(cfg, task)))
            trained = jax.device_get(play(state.net))
            init, _ = make_stages(cfg, task)
            untrained = jax.device_get(play(jax.vmap(init)(keys).net))
            seconds = time.perf_counter() - start
            walk_found, _ = random_walk(cfg)
            cells = n * n
            row = {
                "preset": preset,
                "map": f"{n}x{n}",
                "uavs": k,
                "controller": controller,
                "seeds": SEEDS,
                "step_budget": cfg.step_budget,
                "training_solutions_mean": float(np.asarray(metrics.solved).sum(1).mean()),
                "walk_solutions_mean": float(walk_found.mean()),
                "greedy_solved_share": float(trained.solved.mean()),
                "greedy_median_coverage": float(np.median(trained.visited / cells)),
                "greedy_min_coverage": float(trained.visited.min() / cells),
                "greedy_max_coverage": float(trained.visited.max() / cells),
                "untrained_solved_share": float(untrained.solved.mean()),
                "untrained_median_coverage": float(np.median(untrained.visited / cells)),
                "seconds": round(seconds, 1),
            }
            rows.append(row)
            print(
                f"{preset} {n}x{n} {controller} {k} UAV(s): training "
                f"{row['training_solutions_mean']:.2f}/30, "
                f"walk {row['walk_solutions_mean']:.2f}/30; "
                f"greedy after training solves "
                f"{100 * row['greedy_solved_share']:.0f}% of seeds, median coverage "
                f"{100 * row['greedy_median_coverage']:.0f}% (untrained: "
                f"{100 * row['untrained_solved_share']:.0f}%, "
                f"{100 * row['untrained_median_coverage']:.0f}%) [{seconds:.0f} s]",
                flush=True,
            )
    FOLDER.mkdir(parents=True, exist_ok=True)
    name = FOLDER / f"greedy_{'_'.join(presets)}.csv"
    with open(name, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    print(f"wrote {name}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("presets", nargs="*", default=["paper"], help="presets (default paper)")
    main(parser.parse_args().presets)
