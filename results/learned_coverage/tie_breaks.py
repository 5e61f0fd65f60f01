"""Where a guided pqn network's single-UAV flight leaves the nearest-frontier heuristic.

For each seed's kept network of a run trained with ``guide = "frontier"``, fly the field with 1
UAV greedily (with the loop rescue, as the L2 tables) and replay the flight step by step. At
each step the guide flags the moves that shorten the path to the nearest unvisited cell; the
heuristic takes the first flagged one (left, up, right, down). Counted per seed:

- ``tied``: steps where two or more moves are flagged (the heuristic's tie-break decides);
- ``other flagged``: of those, steps where the network took a flagged move that is not the first;
- ``unflagged``: steps where some move is flagged and the network took one that is not, with the
  median margin of its MLP (the Q-values without the prior) over the best flagged move.

Steps the loop rescue moved the UAV count among the ties (it takes the first flagged move), so
``other flagged`` and ``unflagged`` are the network's own choices.

    python results/learned_coverage/tie_breaks.py RUN FIELD

e.g. python results/learned_coverage/tie_breaks.py \
    results/learned_coverage/dev/l2-sampled16-prior-vdn-decay-best-4seeds \
    tests/data/nl_field_188.wkt
"""

from __future__ import annotations

import argparse
import sys

import jax
import jax.numpy as jnp
import numpy as np

from jaxswarm.cli.common import add_field_flags, field_options
from jaxswarm.cli.pqn import field_task_of
from jaxswarm.core import env, swarm, views
from jaxswarm.core.pqn import observe_team
from jaxswarm.core.qnets import QMLP
from jaxswarm.core.tasks import TaskSpec, task_from_params
from jaxswarm.pqn_config import load_pqn_config
from jaxswarm.runtime.pqn_training import fly, load_pqn_params


def main(run: str, field: str) -> None:
    cfg = load_pqn_config(f"{run}/config.toml")
    if cfg.guide != "frontier":
        raise SystemExit(f"{run}: trained without the frontier guide (guide = {cfg.guide!r})")
    parser = argparse.ArgumentParser()
    add_field_flags(parser)
    params = field_task_of(cfg, field_options(parser.parse_args(["--field", field]), None), 1)
    params = params["params"]
    networks = load_pqn_params(run, cfg)
    flights = fly(cfg, networks, params, rescue=True)
    task = task_from_params(
        params, TaskSpec(rows=params.rows, cols=params.cols, max_uavs=cfg.max_uavs)
    )
    mlp = QMLP(cfg.width, cfg.depth, 0.0, cfg.view_spec)  # the same parameters, no prior
    q_of = jax.jit(mlp.apply)
    observe = jax.jit(lambda state: observe_team(cfg.view_spec, state, task)[0])
    step = jax.jit(lambda state, a: swarm.step(state, a, task, swarm.RewardParams()).state)
    print(f"{run} on {field}, 1 UAV, with the loop rescue")
    print("seed | steps | rescued | tied | other flagged | unflagged | median MLP margin")
    for seed, flight in enumerate(flights):
        one = jax.tree.map(lambda leaf, s=seed: leaf[s], networks)
        path = flight["positions"][:, 0, :]
        state = swarm.reset(task)
        tied = other = 0
        margins = []
        for t in range(flight["steps"]):
            obs = observe(state)
            q, flags = np.asarray(q_of(one, obs)), np.asarray(views.guide_q(cfg.view_spec, obs))
            move = int(np.flatnonzero((path[t + 1] - path[t] == env.MOVES).all(1))[0])
            if flags.sum() > 1:
                tied += 1
                other += bool(flags[move]) and move != int(np.argmax(flags))
            if flags.any() and not flags[move]:
                margins.append(q[move] - q[flags > 0].max())
            actions = jnp.zeros(cfg.max_uavs, jnp.int32).at[0].set(move)
            state = step(state, actions)
        margin = f"{np.median(margins):.2f}" if margins else "-"
        print(
            f"{seed} | {flight['steps']} | {flight['rescued']} | {tied} | {other} | "
            f"{len(margins)} | {margin}"
        )


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2])
