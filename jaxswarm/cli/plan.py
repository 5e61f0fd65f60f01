"""``jaxswarm-plan``: the classic planner and the makespan lower bound, no training."""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path

from jaxswarm.classic import planner
from jaxswarm.cli.common import (
    Parser,
    UserError,
    add_field_flags,
    exit_with,
    export_run,
    field_options,
    guarded,
    positive_int,
)
from jaxswarm.geo.field import parse_map, square_grid
from jaxswarm.runtime.tasks import field_grid


@guarded
def plan_main(argv: Sequence[str] | None = None) -> int:
    """jaxswarm-plan"""
    p = Parser(
        prog="jaxswarm-plan",
        description="Coverage plans without training: the classic planner (boustrophedon / "
        "spanning-tree coverage walks split across the UAVs) and the makespan lower bound.",
    )
    p.add_argument("--method", choices=["classic"], default="classic")
    p.add_argument("--map", help="all-visitable map RxC, start (0, 0)")
    add_field_flags(p)
    p.add_argument("--uavs", type=positive_int, help="number of UAVs")
    p.add_argument("--out", help="folder for paths.json and, for fields, the flight plans")
    args = p.parse_args(argv)
    if (args.map is None) == (args.field is None):
        raise UserError("give exactly one of --map RxC or --field FILE")
    drones: tuple = ()
    fld = field_options(args, None)
    if fld is None:
        grid = square_grid(*parse_map(args.map))
        k = args.uavs or 1
    else:
        grid, drones = field_grid(fld)
        k = args.uavs or len(drones)
    t0 = time.perf_counter()
    plan = planner.plan_classic(grid.visitable, grid.start, k)
    plan_s = time.perf_counter() - t0
    print(
        f"classic plan ({plan.method}): {grid.rows}x{grid.cols} grid, {grid.num_visitable} "
        f"visitable cells, {k} UAV(s): makespan {plan.makespan} steps, lower bound "
        f"{plan.lower_bound}, gap {plan.gap_percent:.1f}% ({1000 * plan_s:.0f} ms)"
    )
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        record = {
            "method": plan.method,
            "makespan": plan.makespan,
            "lower_bound": plan.lower_bound,
            "gap_percent": plan.gap_percent,
            "paths": [path.tolist() for path in plan.paths],  # (row, col) per step
        }
        (out / "paths.json").write_text(json.dumps(record) + "\n")
        if grid.georeferenced:
            export_run(out, grid, planner.paths_to_array(plan), drones, args.photo_stop)
        print(f"plan folder: {out}")
    return 0


def _main_plan() -> None:  # pragma: no cover - console script shim
    exit_with(plan_main())
