"""Per-seed greedy flights of several pqn runs' kept networks on one field, pooled: the makespan
of every seed (inf where it does not finish) and the median over all of them, without and with
the loop rescue. ``jaxswarm-fly`` reports one run's median; this pools runs of the same config
made with other ``--seed`` keys.

    python results/learned_coverage/pooled_flights.py FIELD UAVS RUN [RUN ...]

e.g. the L2 table of README.md (8 seeds):
    python results/learned_coverage/pooled_flights.py tests/data/nl_field_188.wkt 1 \
        results/learned_coverage/dev/l2-sampled16-prior-vdn-decay-best-4seeds \
        results/learned_coverage/dev/l2-sampled16-prior-vdn-decay-best-4seeds-seed1

``--prior-moves flagged|heuristic|heuristic-alone`` (a diagnostic, not a result): fly the
networks with that ``guide_prior_moves`` instead of the one they were trained with.
"""

from __future__ import annotations

import argparse

import numpy as np

from jaxswarm.analysis.coverage import median_ci
from jaxswarm.cli.common import add_field_flags, field_options
from jaxswarm.cli.pqn import field_task_of
from jaxswarm.pqn_config import load_pqn_config
from jaxswarm.runtime.pqn_training import fly, load_pqn_params


def main(field: str, uavs: int, runs: list[str], prior_moves: str | None = None) -> None:
    parser = argparse.ArgumentParser()
    add_field_flags(parser)
    options = field_options(parser.parse_args(["--field", field]), None)
    for rescue in (False, True):
        steps = []
        for run in runs:
            cfg = load_pqn_config(f"{run}/config.toml")
            networks = load_pqn_params(run, cfg)
            if prior_moves:
                cfg = cfg.replace(guide_prior_moves=prior_moves)
            task = field_task_of(cfg, options, uavs)
            for flight in fly(cfg, networks, task["params"], rescue):
                steps.append(flight["steps"] if flight["finished"] else np.inf)
        spans = np.asarray(steps, np.float64)
        median, low, high = median_ci(spans)
        print(
            f"{field}, {uavs} UAV(s), rescue {rescue}: per seed {spans.tolist()}; median "
            f"{median} [{low}, {high}]; finished {int(np.isfinite(spans).sum())}/{len(spans)}"
        )


if __name__ == "__main__":
    args = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    args.add_argument("field")
    args.add_argument("uavs", type=int)
    args.add_argument("runs", nargs="+")
    args.add_argument("--prior-moves", choices=("flagged", "heuristic", "heuristic-alone"))
    args = args.parse_args()
    main(args.field, args.uavs, args.runs, args.prior_moves)
