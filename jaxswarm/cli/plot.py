"""``jaxswarm-plot``: figures of a run folder or a sweep folder."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from jaxswarm.analysis.plots import LEARNING_CURVE, plot_learning_curve, plot_run, plot_sweep
from jaxswarm.cli.common import Parser, UserError, guarded
from jaxswarm.evaluate.learned import baselines_of_run
from jaxswarm.evaluate.walk import random_walk
from jaxswarm.store.runs import finished_experiments


def plot_parser():
    p = Parser(
        prog="jaxswarm-plot",
        description="Write PNG figures for a run folder (jaxswarm-train) or a sweep folder.",
    )
    p.add_argument("folder", help="run folder or sweep folder")
    p.add_argument("--out", help="figure folder (default <folder>/figures)")
    p.add_argument(
        "--sweep-only", action="store_true", help="sweep folder: only the sweep-level figures"
    )
    return p


@guarded
def plot_main(argv: Sequence[str] | None = None) -> int:
    """jaxswarm-plot"""
    args = plot_parser().parse_args(argv)
    folder = Path(args.folder)
    if not folder.is_dir():
        raise UserError(f"{folder} is not a folder")
    if (folder / LEARNING_CURVE).is_file():
        figures = Path(args.out) if args.out else folder / "figures"
        written = [plot_learning_curve(folder, figures / "learning_curve.png", baselines_of_run)]
    elif (folder / "metrics.csv").is_file():
        written = plot_run(folder, args.out)
    elif any((f / LEARNING_CURVE).is_file() for f in finished_experiments(folder)):
        figures = Path(args.out) if args.out else folder / "figures"
        written = [  # a pqn sweep: each experiment's learning curve
            plot_learning_curve(f, figures / f"{f.name}.png", baselines_of_run)
            for f in finished_experiments(folder)
            if (f / LEARNING_CURVE).is_file()
        ]
    elif finished_experiments(folder) or (folder / "plan.json").is_file():
        written = plot_sweep(folder, args.out, walk=random_walk, experiments=not args.sweep_only)
    else:
        raise UserError(f"{folder} is neither a run folder (metrics.csv) nor a sweep folder")
    print(
        f"wrote {len(written)} figure(s) under {Path(args.out) if args.out else folder / 'figures'}"
    )
    return 0


main = plot_main


def _main() -> None:  # pragma: no cover - console script shim
    raise SystemExit(plot_main())


if __name__ == "__main__":
    _main()
