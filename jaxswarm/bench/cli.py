"""``jaxswarm-bench``: how fast the environment and the paper's learner run on this machine.

One command measures, in one run: random-action env throughput (``bench_env``), the learner's
agent-steps/s vmapped over seeds and looped over seeds in Python, this machine's dense f32 matmul
FLOP/s and streaming bandwidth, a component profile (the fit alone), and the learner's cost as the
map and the number of seeds grow. It prints one JSON object per case and line, and writes
``<out>/<machine>.json`` (+ ``README.md`` table and ``scaling.png`` for the full run). ``<out>`` is
``--out``, else ``results/bench/local`` (git-ignored): a run from the checkout never rewrites the
tracked results; ``--out results/bench`` updates them on purpose.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from jaxswarm.bench.cases import BenchError
from jaxswarm.bench.probes import load_average, machine_info
from jaxswarm.bench.report import write_figures
from jaxswarm.bench.suite import run_bench
from jaxswarm.bench.summary import build_report

ALL_CASES = ("peak", "env", "learner", "coverage", "headline", "loop", "profile", "scaling")
QUICK_CASES = ("peak", "env", "learner", "coverage", "headline")  # --quick and --smoke
DEFAULT_OUT = Path("results/bench/local")  # git-ignored; the tracked results are in results/bench


def _parser() -> argparse.ArgumentParser:
    """The command's flags: one of --full, --quick, --smoke; --out; --cases."""
    parser = argparse.ArgumentParser(
        prog="jaxswarm-bench", description="Measure env and learner throughput on this machine."
    )
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--full", action="store_true", help="every case (the default, ~20 min)")
    group.add_argument("--quick", action="store_true", help="reduced set, under 5 minutes")
    group.add_argument("--smoke", action="store_true", help="tiny 3x3 cases, 1 repeat (tests)")
    parser.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_OUT,
        help=f"output folder (default {DEFAULT_OUT}, git-ignored; results/bench: the tracked one)",
    )
    parser.add_argument(
        "--cases", default=None, help=f"comma-separated subset of {','.join(ALL_CASES)}"
    )
    return parser


def _chosen_cases(flag: str | None, mode: str) -> tuple[str, ...]:
    """The cases ``--cases`` names, else the mode's."""
    if flag is None:
        return ALL_CASES if mode == "full" else QUICK_CASES
    cases = tuple(c.strip() for c in flag.split(",") if c.strip())
    unknown = sorted(set(cases) - set(ALL_CASES))
    if unknown or not cases:
        raise BenchError(
            f"--cases: unknown case(s) {', '.join(unknown) or '(none given)'}; "
            f"choose from {','.join(ALL_CASES)}"
        )
    return cases


def main(argv: list[str] | None = None) -> int:
    """Run the bench with ``argv`` (default: the command line); 0 when done."""
    args = _parser().parse_args(argv)
    mode = "smoke" if args.smoke else "quick" if args.quick else "full"
    cases = _chosen_cases(args.cases, mode)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    machine = machine_info()
    load_before = load_average()
    start = time.perf_counter()
    command = "jaxswarm-bench " + " ".join(argv if argv is not None else sys.argv[1:])
    name = machine["slug"] if mode == "full" else f"{machine['slug']}-{mode}"
    path = out / f"{name}.json"
    records: list[dict] = []

    def report(complete: bool) -> dict:
        return build_report(
            command,
            mode,
            machine,
            load_before,
            load_average(),
            time.perf_counter() - start,
            records,
            complete,
        )

    def emit(record: dict) -> None:
        print(json.dumps(record), flush=True)
        records.append(record)
        path.write_text(json.dumps(report(False), indent=1) + "\n")  # survives an interruption

    run_bench(mode, cases, emit)
    final = report(True)
    path.write_text(json.dumps(final, indent=1) + "\n")
    if mode == "full":
        write_figures(out, final)
    print(json.dumps({"case": "summary", **final["summary"], "file": str(path)}))
    return 0


def _main() -> None:
    """The console script: a bad argument exits 2 with its one-line message."""
    try:
        raise SystemExit(main())
    except BenchError as error:
        print(f"jaxswarm-bench: {error}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    _main()
