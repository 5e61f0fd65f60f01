"""What every command shares (host only): one-line errors with exit code 2, argument types, the
field flags, presets, flight-plan output. User errors never print a traceback."""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import tomllib
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from jaxswarm.config import PRESETS_DIR
from jaxswarm.evaluate.coverage import format_table
from jaxswarm.runtime.plans import PLANS_DIR, format_plan_stats, write_plans
from jaxswarm.runtime.tasks import FieldOptions
from jaxswarm.runtime.training import Checkpointing

if TYPE_CHECKING:  # the flying path imports the pqn learner: only the commands that fly
    from jaxswarm.runtime.fields import FieldFlight

PAPER_PRESETS = ("paper", "original-code", "improved")  # the paper's learner: TrainConfig
PRESETS = (*PAPER_PRESETS, "pqn", "pqn-fields")  # pqn*: the vectorised Q(lambda) learner


class UserError(ValueError):
    """Bad input from the command line; printed as one line, exit code 2."""


class Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse prints usage too)
        raise UserError(message)


RUN_FOLDER: dict[str, Path] = {}  # a main's output folder once it exists (for crash reports)
CRASH_LOG = "error.log"


def _first_line(error: BaseException) -> str:
    return str(error).strip().splitlines()[0] if str(error).strip() else repr(error)


def _crash_log(prog: str, folder: Path | None) -> Path:
    """Write the current exception's traceback to ``folder/error.log`` (else a temp file)."""
    text = traceback.format_exc()
    if folder is not None:
        try:
            (folder / CRASH_LOG).write_text(text)
            return folder / CRASH_LOG
        except OSError:
            pass
    fd, name = tempfile.mkstemp(prefix=f"jaxswarm-{prog}-", suffix=".log")
    with open(fd, "w") as f:
        f.write(text)
    return Path(name)


def guarded(main: Callable[[Sequence[str] | None], int]) -> Callable[..., int]:
    """User errors (any ValueError or OSError with a message): one line, exit code 2. Anything
    else is a bug: one line naming the run folder and the log holding the traceback, exit 1."""

    def wrapper(argv: Sequence[str] | None = None) -> int:
        prog = main.__name__.removesuffix("_main").replace("_", "-")
        RUN_FOLDER.pop(prog, None)
        try:
            return main(argv)
        except KeyboardInterrupt:
            print(f"jaxswarm-{prog}: interrupted", file=sys.stderr)
            return 130
        except (ValueError, OSError) as error:
            print(f"jaxswarm-{prog}: error: {_first_line(error)}", file=sys.stderr)
            return 2
        except Exception as error:  # noqa: BLE001 - the report of last resort
            folder = RUN_FOLDER.get(prog)
            log = _crash_log(prog, folder)
            where = "" if folder is None else f"; run folder {folder} (checkpoints, if any, stay)"
            print(
                f"jaxswarm-{prog}: internal error: {type(error).__name__}: {_first_line(error)}"
                f"; traceback in {log}{where}; please report it",
                file=sys.stderr,
            )
            return 1

    wrapper.__name__ = main.__name__
    wrapper.__doc__ = main.__doc__
    return wrapper


def exit_with(code: int) -> None:
    if code:
        raise SystemExit(code)


def number(cast: type, low: float, low_ok: bool, high: float = math.inf, name: str = ""):
    """An argparse type: ``cast(text)``, at least (or above) ``low`` and below ``high``."""
    kind = "a whole number" if cast is int else "a number"
    bounds = f"in {'[' if low_ok else '('}{low:g}, {high:g})" if high < math.inf else None
    need = bounds or (f"at least {low:g}" if low_ok else f"greater than {low:g}")

    def parse(text: str):
        try:
            value = cast(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {kind}, got {text!r}") from None
        inside = (value >= low if low_ok else value > low) and value < high
        if not inside or (cast is float and not math.isfinite(value)):
            raise argparse.ArgumentTypeError(f"must be {need}, got {value}")
        return value

    parse.__name__ = name or f"{cast.__name__} {need}"  # argparse names the type in errors
    return parse


positive_int = number(int, 1, True, name="positive int")
non_negative_int = number(int, 0, True, name="non-negative int")
positive_float = number(float, 0, False, name="positive number")
non_negative_float = number(float, 0, True, name="non-negative number")
fraction = number(float, 0, True, 1, name="fraction")


def seed_block_arg(text: str) -> int | str:
    """An argparse type for ``--seed-block``: ``auto`` (calibrate) or a positive int."""
    return "auto" if text == "auto" else positive_int(text)


seed_block_arg.__name__ = "seed block (auto or a positive int)"


def key_value(text: str) -> tuple[str, Any]:
    """An argparse type for ``--set KEY=VALUE``: the value as TOML would read it (a number,
    true/false, else the text)."""
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key.strip().replace("-", "_"), value


def add_field_flags(p: argparse.ArgumentParser) -> None:
    """The flags of a real field (train and plan); ``field_options`` refuses them without one."""
    p.add_argument("--field", help="field boundary: GeoJSON, WKT or the original data.json")
    p.add_argument("--drones", help="drone specs (TOML or data.json); default: the field's own")
    p.add_argument("--cell-size", type=positive_float, help="cell side in metres (fields)")
    p.add_argument("--rotated", action="store_true", help="grid on the minimum rotated rectangle")
    p.add_argument(
        "--forward-overlap", type=fraction, help="photo overlap along the cell height, [0, 1)"
    )
    p.add_argument(
        "--side-overlap", type=fraction, help="photo overlap along the cell width, [0, 1)"
    )
    p.add_argument("--photo-stop", type=non_negative_float, help="seconds per cell photo stop")


def field_options(args: argparse.Namespace, shape: tuple[int, int] | None) -> FieldOptions | None:
    """The ``--field`` flags as ``FieldOptions`` (None without ``--field``, which then refuses
    the flags that only mean something for a field)."""
    if args.field is None:
        for flag in ("drones", "cell_size", "rotated", "forward_overlap", "side_overlap"):
            if getattr(args, flag) not in (None, False):
                raise UserError(f"--{flag.replace('_', '-')} needs --field")
        if getattr(args, "photo_stop", None) is not None:
            raise UserError("--photo-stop needs --field")
        return None
    return FieldOptions(
        path=args.field,
        drones=args.drones,
        shape=shape,
        cell_size=args.cell_size,
        rotated=args.rotated,
        overlap=(args.forward_overlap or 0.0, args.side_overlap or 0.0),
        photo_stop_s=args.photo_stop,
        num_uavs_given=getattr(args, "uavs", None) is not None,
    )


def config_path(text: str) -> Path:
    """A config file path, or a preset name (one of ``PRESETS``, shipped in
    ``jaxswarm/presets/``)."""
    path = Path(text)
    if path.is_file():
        return path
    if text in PRESETS:
        preset = PRESETS_DIR / f"{text}.toml"
        if preset.is_file():
            return preset
        raise UserError(f"preset {text!r} not found at {preset}: pass the path of its .toml file")
    raise UserError(f"--config {text}: no such file (or use a preset: {', '.join(PRESETS)})")


def export_run(out: Path, grid, paths: np.ndarray, drones: tuple, photo_stop_s=None) -> dict:
    """``runtime.plans.write_plans`` into ``out/plans``, printing the per-UAV statistics."""
    stats = write_plans(out, grid, paths, drones, photo_stop_s)
    print_plans(stats, out / PLANS_DIR)
    return stats


def print_plans(stats: dict, folder: Path) -> None:
    print(format_plan_stats(stats))
    print(f"flight plans: {folder}")


def print_field_flight(flight: FieldFlight) -> None:
    """``runtime.fields.fly_field``'s row, best flight and flight plans."""
    row, best = flight.row, flight.best
    print(format_table([row], flight.title))
    rescued = f", {best['rescued']} of them by the loop rescue" if flight.rescue else ""
    print(
        f"best flight: seed {flight.seed}, {best['steps']} steps{rescued}, coverage "
        f"{best['coverage']:.1%}"
        f"{'' if best['finished'] else ' (did not finish within the battery budget)'}"
    )
    if flight.rescue:
        print(f"loop rescue steps per seed: {row['rescued_steps']}")
    print_plans(flight.plans, flight.plans_dir)


def checkpointing_of(args: argparse.Namespace, out: Path) -> Checkpointing | None:
    """``--checkpoint-every N`` / ``--resume RUN_DIR`` as the run path's ``Checkpointing`` (in
    the run folder ``out``); None when neither is given."""
    if args.checkpoint_every is None and args.resume is None:
        return None
    return Checkpointing(
        out,
        every_chunks=args.checkpoint_every,
        resume="required" if args.resume is not None else "never",
        at_end=args.checkpoint_every is not None,
    )
