"""``jaxswarm-sweep``: run a sweep file (resumable) or write Table 3 from a sweep folder."""

from __future__ import annotations

import argparse
import functools
from collections.abc import Sequence
from pathlib import Path

from jaxswarm.analysis.table3 import write_table3
from jaxswarm.cli.common import (
    Parser,
    UserError,
    guarded,
    non_negative_float,
    positive_int,
    seed_block_arg,
)
from jaxswarm.evaluate.learned import write_coverage_table
from jaxswarm.evaluate.walk import random_walk
from jaxswarm.runtime import compile_cache
from jaxswarm.runtime.devices import claim_cpu_cores, cpu_cores
from jaxswarm.runtime.families import family_of
from jaxswarm.runtime.sweep import (
    DEFAULT_CHECKPOINT_S,
    experiment_status,
    load_sweep,
    run_sweep,
    select,
)
from jaxswarm.runtime.training import MAX_DEFAULT_CPU_DEVICES


def sweep_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="jaxswarm-sweep",
        description="Run every experiment of a sweep file (resumable), or write Table 3 from a "
        "sweep folder with --table.",
    )
    p.add_argument("sweep", nargs="?", help="sweep file, e.g. sweeps/paper_table2.toml")
    p.add_argument("--seeds", type=int, help="seeds per experiment (default: the file's, 64)")
    p.add_argument("--episodes", type=int, help="episodes per seed (default: the file's)")
    p.add_argument("--out", help="sweep folder (default results/sweeps/<name>)")
    p.add_argument("--only", help="comma-separated id substrings or globs, e.g. 5x5,*-global")
    p.add_argument("--dry-run", action="store_true", help="list experiments and their status")
    p.add_argument("--keep-params", action="store_true", help="keep params.msgpack per experiment")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--devices",
        type=positive_int,
        help=f"split each experiment's seeds over N devices (default: on a CPU one per core, "
        f"at most {MAX_DEFAULT_CPU_DEVICES}; on a GPU machine all GPUs)",
    )
    p.add_argument(
        "--seed-block",
        type=seed_block_arg,
        help="seeds vmapped together: N, or auto (calibrated on this machine, as jaxswarm-train "
        "does); default 1 on a CPU, so that rows from other machines round alike",
    )
    p.add_argument(
        "--checkpoint-s",
        type=non_negative_float,
        default=DEFAULT_CHECKPOINT_S,
        help="checkpoint the running experiment every S seconds (default 60; 0: every chunk)",
    )
    p.add_argument(
        "--table", metavar="SWEEP_DIR", help="write table3.md/csv/_tests.csv for a sweep folder"
    )
    p.add_argument(
        "--coverage",
        metavar="SWEEP_DIR",
        help="write coverage.md/csv (the pqn learner's greedy table) for a sweep folder; "
        "DIR1,DIR2,...: one row per map and UAV count, from the first folder that has it",
    )
    p.add_argument(
        "--paper-table3",
        metavar="DIR",
        help="with --coverage: the Table 3 folder (table3.csv and sweep/, e.g. "
        "results/paper_table3) for the paper preset's column (default: none)",
    )
    p.add_argument(
        "--table-out",
        metavar="DIR",
        help="with --table or --coverage: write the tables here (default SWEEP_DIR)",
    )
    return p


@guarded
def sweep_main(argv: Sequence[str] | None = None) -> int:
    """jaxswarm-sweep"""
    args = sweep_parser().parse_args(argv)
    compile_cache.enable()  # a resumed sweep loads its compiled programs
    if args.table is not None and args.coverage is not None:
        raise UserError("give one of --table SWEEP_DIR and --coverage SWEEP_DIR")
    if args.paper_table3 is not None and args.coverage is None:
        raise UserError("--paper-table3 DIR goes with --coverage SWEEP_DIR")
    table3 = functools.partial(write_table3, walk=random_walk)
    coverage = functools.partial(write_coverage_table, paper_table3=args.paper_table3)
    for flag, write in (("table", table3), ("coverage", coverage)):
        folder = getattr(args, flag)
        if folder is not None:
            if args.sweep is not None:
                raise UserError(f"--{flag} SWEEP_DIR takes no sweep file")
            if flag == "coverage":
                folder = [f for f in folder.split(",") if f]
            md, table = write(folder, args.table_out)
            print(f"wrote {md} and {table}")
            return 0
    if args.table_out is not None:
        raise UserError("--table-out DIR needs --table SWEEP_DIR or --coverage SWEEP_DIR")
    if args.sweep is None:
        raise UserError("give a sweep file (e.g. sweeps/paper_table2.toml) or --table SWEEP_DIR")
    for flag in ("seeds", "episodes"):
        value = getattr(args, flag)
        if value is not None and value < 1:
            raise UserError(f"--{flag} must be at least 1, got {value}")
    sweep = load_sweep(args.sweep, seeds=args.seeds, episodes=args.episodes)
    most_seeds = max(e.cfg.seeds for e in sweep.experiments)
    claim_cpu_cores(args.devices or min(cpu_cores(), MAX_DEFAULT_CPU_DEVICES, most_seeds))
    out = Path(args.out) if args.out else Path("results") / "sweeps" / sweep.name
    if args.dry_run:
        chosen = select(sweep.experiments, args.only)
        for e in chosen:
            state = experiment_status(out, e)
            length = family_of(e.cfg).length(e.cfg)
            print(f"{state:4}  {e.id}  ({e.cfg.seeds} seeds x {length})")
        todo = sum(experiment_status(out, e) == "todo" for e in chosen)
        print(f"{len(chosen)} experiment(s), {todo} to run, out {out}")
        return 0
    counts = run_sweep(
        sweep,
        out,
        only=args.only,
        progress=not args.quiet,
        keep_params=args.keep_params,
        checkpoint_s=args.checkpoint_s,
        devices=args.devices,
        seed_block=args.seed_block,
    )
    if any(family_of(e.cfg).judged_greedily for e in sweep.experiments):
        write_coverage_table(out)
    md, _ = write_table3(out, walk=random_walk)
    print(
        f"done: {counts['ran']} run ({counts['compilations']} compilation(s)), "
        f"{counts['skipped']} skipped; {out / 'sweep.csv'}, {md}"
    )
    return 0


main = sweep_main


def _main() -> None:  # pragma: no cover - console script shim
    raise SystemExit(sweep_main())


if __name__ == "__main__":
    _main()
