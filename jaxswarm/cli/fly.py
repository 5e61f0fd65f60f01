"""``jaxswarm-fly``: a trained pqn run's networks fly a field greedily, beside the baselines.

The networks are the run's (``params.msgpack``), never trained again: a network trained on
sampled maps can be judged on fields it has never seen. Each seed flies once
with no exploration. The row gives the greedy makespan across seeds beside the lower bound,
the classic planner and the random walk on the same grid and battery budget. The best seed's
flight becomes flight plans.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from jaxswarm.cli.common import (
    Parser,
    UserError,
    add_field_flags,
    exit_with,
    field_options,
    guarded,
    positive_int,
    print_field_flight,
)
from jaxswarm.config import ConfigError
from jaxswarm.pqn_config import load_pqn_config
from jaxswarm.runtime.fields import field_task, fly_field
from jaxswarm.store.files import atomic_write_text
from jaxswarm.store.pqn_runs import LAST_PARAMS, PARAMS, finite_or_none, load_pqn_params


@guarded
def fly_main(argv: Sequence[str] | None = None) -> int:
    """jaxswarm-fly"""
    p = Parser(
        prog="jaxswarm-fly",
        description="Fly a trained pqn run's networks greedily over a field: the makespan and "
        "coverage beside the bound, the classic planner and the random walk, and flight plans "
        "of the best seed.",
    )
    p.add_argument("run_dir", help="a pqn run folder (jaxswarm-train --config pqn)")
    p.add_argument("--uavs", type=positive_int, help="UAVs (default: one per drone spec)")
    p.add_argument(
        "--out", help="output folder (default RUN_DIR/fly-<field name>-<k>uav[-last][-rescue])"
    )
    p.add_argument(
        "--rescue",
        action="store_true",
        help="loop rescue: when a flight provably repeats itself (the UAVs back on the cells of "
        "an earlier step, no new cell since), the nearest-frontier heuristic moves them until "
        "one enters a new cell; then the network flies again",
    )
    p.add_argument(
        "--last",
        action="store_true",
        help='a keep = "best" run: fly its last networks instead of the best-evaluated ones',
    )
    add_field_flags(p)
    args = p.parse_args(argv)
    run_dir = Path(args.run_dir)
    if args.field is None:
        raise UserError("--field is required: the field to fly")
    if not (run_dir / "config.toml").is_file():
        raise UserError(f"{run_dir} is not a run folder (no config.toml)")
    try:
        cfg = load_pqn_config(run_dir / "config.toml")
    except ConfigError as error:
        raise UserError(f"{run_dir}: not a pqn run ({error})") from None
    try:
        networks = load_pqn_params(run_dir, cfg, LAST_PARAMS if args.last else PARAMS)
    except ValueError as error:
        raise UserError(str(error)) from None
    task = field_task(cfg, field_options(args, None), args.uavs)
    # one folder per field, UAV count, network and rescue: no flight overwrites another's
    name = f"fly-{Path(args.field).stem}-{task.num_uavs}uav"
    name += ("-last" if args.last else "") + ("-rescue" if args.rescue else "")
    out = Path(args.out) if args.out else run_dir / name
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise UserError(f"--out {out}: cannot create the folder ({error.strerror})") from None
    flight = fly_field(cfg, networks, task, out, args.rescue)
    print_field_flight(flight)
    record = {"run": str(run_dir), "field": task.recipe(), "seeds": cfg.seeds, **flight.record()}
    text = json.dumps(finite_or_none(record), indent=2, allow_nan=False)
    atomic_write_text(out / "fly.json", text + "\n")
    print(f"flight folder: {out}")
    return 0


def _main_fly() -> None:  # pragma: no cover - console script shim
    exit_with(fly_main())
