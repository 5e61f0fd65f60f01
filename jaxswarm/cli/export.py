"""``jaxswarm-export``: flight plans of a training run on a field."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from jaxswarm.cli.common import Parser, UserError, exit_with, export_run, guarded, non_negative_int
from jaxswarm.geo import drone
from jaxswarm.runtime.tasks import field_grid, field_options
from jaxswarm.store.runs import write_summary


def _load_run_task(run_dir: Path):
    """The grid and drones of a run folder, rebuilt from its task.json."""
    recipe_file = run_dir / "task.json"
    if not recipe_file.is_file():
        raise UserError(f"{run_dir} is not a jaxswarm run folder (no task.json)")
    recipe = json.loads(recipe_file.read_text())
    if recipe.get("kind") != "field":
        raise UserError(
            f"{run_dir} was trained on a square map without geo-reference: "
            "flight plans need a run with --field"
        )
    grid, drones = field_grid(field_options(recipe))
    saved = np.load(run_dir / "paths.npz")
    if not np.array_equal(saved["visitable"], grid.visitable):
        raise UserError(
            f"the field {recipe['field']} no longer rasterises to the grid this run was trained on"
        )
    photo_stop = recipe.get("photo_stop_s", drone.DEFAULT_PHOTO_STOP_S)
    return grid, tuple(drones) or drone.default_drones(), saved, photo_stop


@guarded
def export_main(argv: Sequence[str] | None = None) -> int:
    """jaxswarm-export"""
    p = Parser(
        prog="jaxswarm-export",
        description="Write flight plans (GeoJSON, QGroundControl .plan, WPL 110, KML) for the "
        "best episode of a training run on a field.",
    )
    p.add_argument("run_dir", help="run folder written by jaxswarm-train --field")
    p.add_argument("--seed", type=non_negative_int, help="seed index (default: the best)")
    p.add_argument("--out", help="output folder (default RUN_DIR/plans)")
    args = p.parse_args(argv)
    run_dir = Path(args.run_dir)
    grid, drones, saved, photo_stop = _load_run_task(run_dir)
    summary = json.loads((run_dir / "summary.json").read_text())
    best_steps = saved["best_steps"]
    seeds = best_steps.shape[0]
    if args.seed is not None and args.seed >= seeds:
        raise UserError(f"--seed {args.seed}: the run has seeds 0..{seeds - 1}")
    seed = int(np.argmax(saved["best_score"])) if args.seed is None else args.seed
    path = saved["best_path"][seed, : int(best_steps[seed]) + 1]
    out = Path(args.out) if args.out else run_dir
    stats = export_run(out, grid, np.swapaxes(path, 0, 1), drones, photo_stop)
    summary["flight_plans"] = {"seed": seed, **stats}
    if out == run_dir:
        write_summary(run_dir, summary)
    return 0


def _main_export() -> None:  # pragma: no cover - console script shim
    exit_with(export_main())
