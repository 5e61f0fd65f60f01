"""Command-line entry points (host only). User errors exit 2 with one line, never a traceback."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from jaxswarm.config import CONFIGS_DIR, TrainConfig, load_config

PRESETS = ("paper", "original-code", "improved")


class UserError(ValueError):
    """Bad input from the command line; printed as one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse prints usage too)
        raise UserError(message)


RUN_FOLDER: dict[str, Path] = {}  # a main's output folder once it exists (for crash reports)
CRASH_LOG = "error.log"


def _first_line(error: BaseException) -> str:
    return str(error).strip().splitlines()[0] if str(error).strip() else repr(error)


def _crash_log(prog: str, folder: Path | None) -> Path:
    """Write the current exception's traceback to ``folder/error.log`` (else a temp file)."""
    import tempfile
    import traceback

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


def _guarded(main: Callable[[Sequence[str] | None], int]) -> Callable[..., int]:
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


def _exit(code: int) -> None:
    if code:
        raise SystemExit(code)


# ----------------------------------------------------------------------------------- train ---


@dataclass(frozen=True)
class Task:
    """What to cover: the environment parameters plus, for a real field, its grid and drones."""

    env_params: Any  # env.EnvParams
    grid: Any  # field.Grid (square_grid for the paper's maps)
    drones: tuple  # drone.DroneSpec, possibly empty
    budget_note: str  # how the step budget was chosen
    description: str
    recipe: dict  # how to rebuild the grid (task.json; jaxswarm-export uses it)


def _number(cast: type, low: float, low_ok: bool, high: float = math.inf, name: str = ""):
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


_positive_int = _number(int, 1, True, name="positive int")
_non_negative_int = _number(int, 0, True, name="non-negative int")
_positive_float = _number(float, 0, False, name="positive number")
_non_negative_float = _number(float, 0, True, name="non-negative number")
_fraction = _number(float, 0, True, 1, name="fraction")


def _add_field_flags(p: argparse.ArgumentParser) -> None:
    """The flags of a real field (train and plan); ``_field_only`` refuses them without one."""
    p.add_argument("--field", help="field boundary: GeoJSON, WKT or the original data.json")
    p.add_argument("--drones", help="drone specs (TOML or data.json); default: the field's own")
    p.add_argument("--cell-size", type=_positive_float, help="cell side in metres (fields)")
    p.add_argument("--rotated", action="store_true", help="grid on the minimum rotated rectangle")
    p.add_argument(
        "--forward-overlap", type=_fraction, help="photo overlap along the cell height, [0, 1)"
    )
    p.add_argument(
        "--side-overlap", type=_fraction, help="photo overlap along the cell width, [0, 1)"
    )
    p.add_argument("--photo-stop", type=_non_negative_float, help="seconds per cell photo stop")


def train_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="jaxswarm-train",
        description="Train the Deep Q-learner on many seeds at once and write a run folder. "
        "With no arguments: the paper's 5x5 map, 2 UAVs, global network, 8 seeds, 30 episodes.",
    )
    p.add_argument(
        "--config", help="TOML config file, or a preset: paper | original-code | improved"
    )
    p.add_argument("--map", help="square-style map RxC, all cells visitable, start (0, 0)")
    _add_field_flags(p)
    p.add_argument("--uavs", type=_positive_int, help="number of UAVs")
    p.add_argument("--controller", choices=["global", "per-uav"])
    p.add_argument("--seeds", type=_positive_int, help="seeds run at once (vmapped)")
    p.add_argument("--seed", type=_non_negative_int, help="base seed")
    p.add_argument("--episodes", type=_positive_int)
    p.add_argument("--max-steps", type=_positive_int, help="step budget per episode")
    p.add_argument(
        "--chunk", type=_positive_int, help="steps per compiled call between progress updates"
    )
    p.add_argument(
        "--seed-block",
        type=_positive_int,
        help="seeds vmapped together (default: 1 on CPU, all on an accelerator)",
    )
    p.add_argument("--out", help="run folder (default results/runs/<time>-<task>)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    scale = p.add_argument_group("scale-out and checkpoints (docs/cluster.md)")
    scale.add_argument(
        "--devices",
        type=_positive_int,
        help="split the seeds over the first N devices (on a CPU: N CPU devices, e.g. one per "
        "core; compile N times, run up to N times faster)",
    )
    scale.add_argument("--seed-chunk", type=_positive_int, help="run seeds in groups of N")
    scale.add_argument("--coordinator", help="jax.distributed coordinator HOST:PORT")
    scale.add_argument("--num-processes", type=_positive_int, help="processes in the job")
    scale.add_argument("--process-id", type=_non_negative_int, help="this process, 0..N-1")
    scale.add_argument(
        "--checkpoint-every", type=_positive_int, help="checkpoint every N step chunks"
    )
    scale.add_argument("--resume", metavar="RUN_DIR", help="continue the run in RUN_DIR")
    return p


DEFAULT_CHUNK_STEPS = 200  # steps per compiled call between progress updates
DEFAULT_RUN = {"rows": 5, "cols": 5, "num_uavs": 2, "seeds": 8, "episodes": 30}


def config_path(text: str) -> Path:
    """A config file path, or a preset name (paper | original-code | improved)."""
    path = Path(text)
    if path.is_file():
        return path
    if text in PRESETS:
        preset = CONFIGS_DIR / f"{text}.toml"
        if preset.is_file():
            return preset
        raise UserError(f"preset {text!r} not found at {preset}: pass the path of its .toml file")
    raise UserError(f"--config {text}: no such file (or use a preset: {', '.join(PRESETS)})")


def resolve_config(args: argparse.Namespace) -> TrainConfig:
    """Defaults of the main job, then the config file, then the command-line flags."""
    cfg = TrainConfig(**DEFAULT_RUN)
    if args.config is not None:
        cfg = load_config(config_path(args.config), base=cfg)
    overrides: dict[str, Any] = {}
    if args.map is not None:
        from jaxswarm.geo.field import parse_map

        overrides["rows"], overrides["cols"] = parse_map(args.map)
    names = {"uavs": "num_uavs", "max_steps": "max_steps", "controller": "controller"}
    for arg, key in {**names, "seeds": "seeds", "seed": "seed", "episodes": "episodes"}.items():
        value = getattr(args, arg)
        if value is not None:
            overrides[key] = value
    return cfg.replace(**overrides)


def build_task(cfg: TrainConfig, args: argparse.Namespace) -> tuple[TrainConfig, Task]:
    """The square map of the config, or a real field rasterised from the drones' footprint."""
    from jaxswarm.core import env
    from jaxswarm.geo.field import square_grid

    if args.field is None:
        _field_only(args)
        grid = square_grid(cfg.rows, cfg.cols)
        params = env.make_params(grid.visitable, grid.start, cfg.num_uavs, cfg.step_budget)
        note = (
            f"--max-steps {cfg.max_steps}"
            if cfg.max_steps is not None
            else f"ceil({cfg.agent_step_budget} agent-steps / {cfg.num_uavs} UAVs) "
            "(the original's 30-minute wall-clock cap; see config.py)"
        )
        text = f"{cfg.rows}x{cfg.cols} map, {cfg.num_uavs} UAV(s), {cfg.controller}"
        recipe = {"kind": "square", "rows": cfg.rows, "cols": cfg.cols}
        return cfg, Task(params, grid, (), note, text, recipe)
    return _field_task(cfg, args)


def _field_only(args: argparse.Namespace) -> None:
    """Refuse flags that only mean something for a field."""
    for flag in ("drones", "cell_size", "rotated", "forward_overlap", "side_overlap", "photo_stop"):
        if getattr(args, flag) not in (None, False):
            raise UserError(f"--{flag.replace('_', '-')} needs --field")


def _field_task(cfg: TrainConfig, args: argparse.Namespace) -> tuple[TrainConfig, Task]:
    from jaxswarm.core import env
    from jaxswarm.geo import drone

    grid, drones = field_grid(
        args.field,
        args.drones,
        args.map and (cfg.rows, cfg.cols),
        args.cell_size,
        args.rotated,
        overlap=(args.forward_overlap or 0.0, args.side_overlap or 0.0),
    )
    if args.uavs is None and len(drones) > 1:
        cfg = cfg.replace(num_uavs=len(drones))
    if len(drones) not in (1, cfg.num_uavs):
        raise UserError(
            f"{len(drones)} drones given for {cfg.num_uavs} UAVs: give one spec or one per UAV"
        )
    photo_stop = drone.DEFAULT_PHOTO_STOP_S if args.photo_stop is None else args.photo_stop
    derivation = drone.step_budget(drones, grid.cell_size_m, photo_stop_s=photo_stop)
    if cfg.max_steps is None:
        cfg = cfg.replace(max_steps=derivation.max_steps)
        note = "battery: " + derivation.explain().replace("\n", "; ")
    else:
        note = f"--max-steps {cfg.max_steps} (battery would allow {derivation.max_steps})"
    cfg = cfg.replace(rows=grid.rows, cols=grid.cols)
    params = env.make_params(grid.visitable, grid.start, cfg.num_uavs, cfg.step_budget)
    text = (
        f"field {Path(args.field).name}: {grid.rows}x{grid.cols} grid of "
        f"{grid.cell_size_m[0]:.2f} x {grid.cell_size_m[1]:.2f} m cells, "
        f"{grid.num_visitable} visitable, {cfg.num_uavs} UAV(s), {cfg.controller}"
    )
    recipe = {
        "kind": "field",
        "field": str(Path(args.field).resolve()),
        "drones": str(Path(args.drones).resolve()) if args.drones else None,
        "shape": [cfg.rows, cfg.cols] if args.map else None,
        "cell_size": args.cell_size,
        "rotated": bool(args.rotated),
        "overlap": [args.forward_overlap or 0.0, args.side_overlap or 0.0],
        "photo_stop_s": photo_stop,
    }
    return cfg, Task(params, grid, tuple(drones), note, text, recipe)


def field_grid(field_path, drones_path, shape, cell_size, rotated, overlap=(0.0, 0.0)):
    """Rasterise a field file for its drones; prints the rasteriser's warnings."""
    from jaxswarm.geo import drone, field

    spec = field.load_field(field_path)
    if drones_path is not None:
        drones = drone.load_drones(drones_path)
    elif spec.drones:
        drones = drone.drones_from_dicts(spec.drones)
    else:  # no drones named: one spec for every UAV, the packaged swarm's smallest footprint
        fleet = drone.default_drones()
        drones = (fleet[drone.smallest_footprint_index(fleet)],)
    sizing: dict[str, Any]
    if shape:
        sizing = {"shape": tuple(shape)}
    elif cell_size is not None:
        sizing = {"cell_size_m": cell_size}
    else:
        sizing = {"cell_size_m": drone.swarm_cell_size_m(drones, *overlap)}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", field.FieldWarning)
        grid = field.rasterise(spec, rotated=rotated, **sizing)
    for warning in caught:
        print(f"warning: {warning.message}", file=sys.stderr)
    return grid, drones


def run_training(
    cfg: TrainConfig,
    task: Task,
    *,
    chunk: int | None = None,
    progress: bool = True,
    seed_block: int | None = None,
    devices: int | None = None,
    seed_chunk: int | None = None,
    checkpoint_every: int | None = None,
    resume: bool = False,
    out: Path | None = None,
):
    """Train every seed of ``cfg`` with ``distributed.SeedRunner``: this process's seeds, in
    groups of ``seed_chunk``, over the first ``devices`` local devices, ``seed_block`` vmapped
    seeds at a time, ``chunk`` steps per call; checkpoints every ``checkpoint_every`` calls into
    ``out`` (and ``resume`` from there). Every process returns all seeds' final state.

    Returns ``(state, compile seconds, run seconds, env-steps executed, seed block, devices)``
    (devices: how many this process split its seeds over).
    """
    import jax

    from jaxswarm.core.train import make_stages
    from jaxswarm.runtime import checkpoint as ckpt
    from jaxswarm.runtime import devices as dist
    from jaxswarm.runtime import guards

    process = (jax.process_index(), jax.process_count())
    part = dist.process_seed_slice(cfg.seeds)
    keys = dist.global_keys(cfg.seed, cfg.seeds)[part]
    local = part.stop - part.start
    group = min(seed_chunk or local, local)  # seeds played at once
    mesh = dist.seed_mesh(devices, seeds=group)
    guards.check_memory(
        cfg.replace(seeds=local), task.env_params, seed_chunk=seed_chunk, devices=mesh.size
    )
    init, run = make_stages(cfg, task.env_params)
    runner = dist.SeedRunner(
        init, run, group=group, episodes=cfg.episodes, block=seed_block, mesh=mesh
    )
    meta = {
        "config": cfg.to_dict(),
        "recipe": task.recipe,
        "seeds": [part.start, part.stop],
        "seed_block": runner.block,
    }
    loop, run_before = None, 0.0  # a resumed run's time includes the sessions before
    if resume:
        loop, run_before = _resume_loop(out, meta, init, keys, seed_chunk, process)
    compile_s = runner.compile()
    bar = None
    if progress and process[0] == 0:
        from tqdm import tqdm

        bar = tqdm(total=local * cfg.episodes, unit="episode", desc="training", file=sys.stderr)
        if loop is not None:
            bar.update(loop.episodes_done())

    def save(loop) -> None:
        run_s = run_before + time.perf_counter() - t0
        ckpt.save_loop(out, loop, {**meta, "run_s": run_s}, seed_chunk=seed_chunk, process=process)

    warned: set[int] = set()

    def warn_nonfinite(loop) -> None:  # at once, not only in the summary at the end
        if loop.live is None:
            return
        bad = np.asarray(loop.live.state.metrics.nonfinite)[loop.live.real]
        offset = part.start + (0 if loop.finished is None else len(loop.finished.episode))
        for index, episode in zip(*np.nonzero(bad), strict=True):
            if (seed := offset + int(index)) not in warned:
                warned.add(seed)
                line = f"warning: seed {seed} became non-finite (NaN/inf) in episode {episode}"
                (print if bar is None else bar.write)(line, file=sys.stderr)

    def on_chunk(loop) -> None:
        if checkpoint_every is not None and loop.chunks % checkpoint_every == 0:
            save(loop)
        warn_nonfinite(loop)
        if bar is not None:
            bar.set_postfix_str(f"solutions/seed {loop.solved().mean():.1f}")
            bar.update(loop.episodes_done() - bar.n)

    t0 = time.perf_counter()
    loop = dist.run_seeds(
        runner, keys, chunk_steps=chunk or DEFAULT_CHUNK_STEPS, resume=loop, on_chunk=on_chunk
    )
    if checkpoint_every is not None:  # the finished state: a --resume of it only rewrites it
        save(loop)
    run_s = run_before + time.perf_counter() - t0
    if bar is not None:
        bar.close()
    state = dist.gather_seeds(loop.finished, cfg.seeds)
    executed = loop.executed
    if process[1] > 1:
        from jax.experimental import multihost_utils

        executed = int(multihost_utils.process_allgather(np.array(executed)).sum())
    return state, compile_s, run_s, executed, runner.block, mesh.size


def _resume_loop(out: Path, meta: dict, init, keys, seed_chunk, process):
    """The loop state of the newest checkpoint in ``out`` and the run seconds spent before it;
    refuses a checkpoint made with other settings."""
    from jaxswarm.runtime import checkpoint as ckpt

    latest = ckpt.latest_checkpoint(out, process)
    if latest is None:
        raise UserError(f"--resume {out}: no checkpoint of process {process[0]} there")
    saved = ckpt.read_meta(latest)
    if saved["config"] != meta["config"] or saved["recipe"] != meta["recipe"]:
        changed = sorted(k for k, v in meta["config"].items() if saved["config"].get(k) != v)
        raise UserError(
            f"--resume {out}: the checkpoint was made with other settings "
            f"({', '.join(changed) or 'task'}): pass the original flags"
        )
    if saved.get("seed_block", meta["seed_block"]) != meta["seed_block"]:
        raise UserError(
            f"--resume {out}: the checkpoint was made with --seed-block {saved['seed_block']} "
            "(it changes the rounding): pass it again"
        )
    loop, _ = ckpt.load_loop(latest, init, keys, seed_chunk=seed_chunk)
    print(f"resuming from {latest} (chunk {loop.chunks})")
    return loop, float(saved.get("run_s", 0.0))


def summarise_run(cfg: TrainConfig, task: Task, state, compile_s: float, run_s: float, executed):
    """``summary.json``'s content: statistics across seeds plus how the run was made."""
    from jaxswarm.analysis.metrics import summarise

    m = {name: np.asarray(value) for name, value in vars(state.metrics).items()}
    num_starts = len({tuple(cell) for cell in np.asarray(task.env_params.start).tolist()})
    summary = summarise(
        m,
        num_cells=int(np.asarray(task.env_params.visitable).sum()),
        num_uavs=cfg.num_uavs,
        num_starts=num_starts,
        run_s=run_s,
        executed_steps=executed,
    )
    summary.update(
        compile_s=compile_s,
        task=task.description,
        step_budget=cfg.step_budget,
        step_budget_from=task.budget_note,
    )
    summary.update(classic_comparison(task, cfg.num_uavs, summary["best_makespan"]))
    return summary


def classic_comparison(task: Task, num_uavs: int, best: int | None) -> dict:
    """The classic planner's makespan and the tightest lower bound, beside the learner's best."""
    from jaxswarm.classic import planner as baselines

    plan = baselines.plan_classic(
        np.asarray(task.env_params.visitable), np.asarray(task.env_params.start), num_uavs
    )
    return {
        "classic_makespan": plan.makespan,
        "classic_method": plan.method,
        "makespan_lower_bound_tight": plan.lower_bound,
        "classic_gap_percent": plan.gap_percent,
        "best_gap_to_classic_percent": (100.0 * (best / plan.makespan - 1.0)) if best else None,
    }


def _default_out(cfg: TrainConfig, task: Task) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    name = f"{stamp}-{cfg.rows}x{cfg.cols}-{cfg.num_uavs}uav-{cfg.controller}"
    return Path("results") / "runs" / name


def config_to_toml(cfg: TrainConfig) -> str:
    lines = ["# jaxswarm resolved config (reuse with --config)"]
    for key, value in cfg.to_dict().items():
        if value is None:
            continue
        if isinstance(value, bool):
            text = "true" if value else "false"
        elif isinstance(value, str):
            text = json.dumps(value)
        else:
            text = repr(value)
        lines.append(f"{key} = {text}")
    return "\n".join(lines) + "\n"


def write_run(out: Path, cfg: TrainConfig, task: Task, state, summary: dict) -> list[Path]:
    """The run folder: config, per seed x episode metrics, summary, best paths, parameters."""
    from flax import serialization

    out.mkdir(parents=True, exist_ok=True)
    m = {name: np.asarray(value) for name, value in vars(state.metrics).items()}
    written = []

    def save(name: str, write: Callable[[Path], None]) -> None:
        path = out / name
        tmp = path.with_name(path.name + ".tmp")
        write(tmp)
        tmp.replace(path)  # atomic: a killed run never leaves a half-written file
        written.append(path)

    save("config.toml", lambda p: p.write_text(config_to_toml(cfg)))
    save("task.json", lambda p: p.write_text(json.dumps(task.recipe, indent=2) + "\n"))
    save("metrics.csv", lambda p: p.write_text(metrics_csv(m)))
    save("summary.json", lambda p: p.write_text(json.dumps(summary, indent=2) + "\n"))
    best_steps = np.asarray(state.metrics.steps)[
        np.arange(cfg.seeds), np.maximum(np.asarray(state.best_episode), 0)
    ]

    def paths(p: Path) -> None:
        with open(p, "wb") as f:
            np.savez_compressed(
                f,
                best_path=np.asarray(state.best_path),  # (S, T + 1, k, 2) row, col
                best_episode=np.asarray(state.best_episode),  # (S,)
                best_steps=best_steps,  # (S,) valid rows of best_path: best_steps + 1
                best_score=np.asarray(state.best_score),  # (S,) solved: 10^6 - steps, else cells
                curve=np.asarray(state.metrics.curve),  # (S, E, T) visited cells per step
                visitable=np.asarray(task.grid.visitable),
                start=np.asarray(task.env_params.start),
            )

    save("paths.npz", paths)
    save("params.msgpack", lambda p: p.write_bytes(serialization.to_bytes(state.net)))
    return written


def metrics_csv(m: dict[str, np.ndarray]) -> str:
    seeds, episodes = m["solved"].shape
    k = m["valid_actions"].shape[-1]
    head = ["seed", "episode", "solved", "steps", "visited", "epsilon", "loss", "nonfinite"]
    head += ["va", "ta", "pa", "reward"]
    head += [f"{name}_{i}" for name in ("va", "ta", "reward") for i in range(k)]
    rows = [",".join(head)]
    for s in range(seeds):
        for e in range(episodes):
            va, ta = m["valid_actions"][s, e], m["total_actions"][s, e]
            cells = [s, e, int(m["solved"][s, e]), m["steps"][s, e], m["visited"][s, e]]
            cells += [f"{m['epsilon'][s, e]:.6g}", f"{m['loss'][s, e]:.6g}"]
            cells += [int(m["nonfinite"][s, e]), va.sum(), ta.sum()]
            cells += [f"{va.sum() / max(ta.sum(), 1):.6g}", f"{m['reward'][s, e].sum():.6g}"]
            cells += [*va, *ta, *(f"{r:.6g}" for r in m["reward"][s, e])]
            rows.append(",".join(str(c) for c in cells))
    return "\n".join(rows) + "\n"


@_guarded
def train_main(argv: Sequence[str] | None = None) -> int:
    """jaxswarm-train"""
    args = train_parser().parse_args(argv)
    from jaxswarm.runtime import devices as distributed
    from jaxswarm.runtime import guards

    if args.resume is not None:
        if args.out is not None and Path(args.out) != Path(args.resume):
            raise UserError("--resume RUN_DIR writes into RUN_DIR: drop --out")
        args.out = args.resume
    cfg = resolve_config(args)  # plain Python: JAX has not started yet
    # before anything touches JAX: on a CPU, --devices N makes N CPU devices; then jax.distributed
    if args.devices is not None:
        distributed.claim_cpu_cores(args.devices)
    distributed.initialize_from_env_or_flags(args.coordinator, args.num_processes, args.process_id)
    cfg, task = build_task(cfg, args)
    from jaxswarm.analysis.metrics import format_summary

    print(f"jaxswarm-train: {task.description}; {cfg.seeds} seeds x {cfg.episodes} episodes")
    print(f"step budget: {cfg.step_budget} steps per episode, from {task.budget_note}")
    out = Path(args.out) if args.out else _default_out(cfg, task)
    if args.resume is not None and not out.is_dir():
        raise UserError(f"--resume {out}: no such run folder")
    try:  # a bad output folder must fail now, not after the training
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise UserError(f"--out {out}: cannot create the run folder ({error.strerror})") from None
    RUN_FOLDER["train"] = out
    state, compile_s, run_s, executed, block, devices = run_training(
        cfg,
        task,
        chunk=args.chunk,
        progress=not args.quiet,
        seed_block=args.seed_block,
        devices=args.devices,
        seed_chunk=args.seed_chunk,
        checkpoint_every=args.checkpoint_every,
        resume=args.resume is not None,
        out=out,
    )
    import jax

    if jax.process_index() != 0:  # process 0 writes the run folder for everyone
        return 0
    summary = summarise_run(cfg, task, state, compile_s, run_s, executed)
    summary.update(seed_block=block, devices=devices)
    bad = guards.report_nonfinite(state.metrics)
    summary["nonfinite_episodes"] = [list(pair) for pair in bad]
    if bad:
        seeds = sorted({seed for seed, _ in bad})
        print(f"warning: NaN/inf in {len(bad)} episode(s) of seed(s) {seeds}", file=sys.stderr)
    write_run(out, cfg, task, state, summary)
    print(format_summary(summary, f"{task.description}: {cfg.seeds} seeds"))
    if task.grid.georeferenced:
        seed, paths = best_paths(state)
        stats = export_run(out, task.grid, paths, task.drones, task.recipe.get("photo_stop_s"))
        summary["flight_plans"] = {"seed": seed, **stats}
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"run folder: {out}")
    return 0


def best_paths(state) -> tuple[int, np.ndarray]:
    """The best seed's best episode as ``(num_uavs, steps + 1, 2)`` cells (row, col)."""
    score = np.asarray(state.best_score)
    seed = int(np.argmax(score))
    episode = int(np.asarray(state.best_episode)[seed])
    steps = int(np.asarray(state.metrics.steps)[seed, episode])
    path = np.asarray(state.best_path)[seed, : steps + 1]  # (T + 1, k, 2)
    return seed, np.swapaxes(path, 0, 1)


def export_run(out: Path, grid, paths: np.ndarray, drones: tuple, photo_stop_s=None) -> dict:
    """Flight plans of ``paths`` into ``out/plans``; prints the per-UAV statistics."""
    from jaxswarm.geo.drone import DEFAULT_PHOTO_STOP_S
    from jaxswarm.geo.export import export_plans

    k = paths.shape[0]
    per_uav = list(drones) if len(drones) == k else [drones[0]] * k
    stop = DEFAULT_PHOTO_STOP_S if photo_stop_s is None else photo_stop_s
    stats = export_plans(grid, paths, per_uav, out / "plans", photo_stop_s=stop)
    print(format_plan_stats(stats))
    print(f"flight plans: {out / 'plans'}")
    return {key: value for key, value in stats.items() if key != "files"}


def format_plan_stats(stats: dict) -> str:
    lines = ["flight plan: uav  length_m  flight_time_s  cells_photographed"]
    for uav in stats.get("uavs", []):
        lines.append(
            f"             {uav['uav']:>3}  {uav['path_length_m']:>8.1f}  "
            f"{uav['flight_time_s']:>13.1f}  {uav['cells_photographed']:>18}"
        )
    swarm = stats.get("swarm", {})
    if swarm:
        lines.append(
            f"swarm: coverage {100 * swarm.get('coverage_share', float('nan')):.1f}%, "
            f"longest flight {swarm.get('flight_time_s', float('nan')):.1f} s"
        )
    return "\n".join(lines)


def _main_train() -> None:  # pragma: no cover - console script shim
    _exit(train_main())


# ---------------------------------------------------------------------------------- export ---


def _load_run_task(run_dir: Path):
    """The grid and drones of a run folder, rebuilt from its task.json."""
    from jaxswarm.geo import drone

    recipe_file = run_dir / "task.json"
    if not recipe_file.is_file():
        raise UserError(f"{run_dir} is not a jaxswarm run folder (no task.json)")
    recipe = json.loads(recipe_file.read_text())
    if recipe.get("kind") != "field":
        raise UserError(
            f"{run_dir} was trained on a square map without geo-reference: "
            "flight plans need a run with --field"
        )
    grid, drones = field_grid(
        recipe["field"],
        recipe["drones"],
        recipe["shape"],
        recipe["cell_size"],
        recipe["rotated"],
        overlap=tuple(recipe.get("overlap", (0.0, 0.0))),
    )
    saved = np.load(run_dir / "paths.npz")
    if not np.array_equal(saved["visitable"], grid.visitable):
        raise UserError(
            f"the field {recipe['field']} no longer rasterises to the grid this run was trained on"
        )
    photo_stop = recipe.get("photo_stop_s", drone.DEFAULT_PHOTO_STOP_S)
    return grid, tuple(drones) or drone.default_drones(), saved, photo_stop


@_guarded
def export_main(argv: Sequence[str] | None = None) -> int:
    """jaxswarm-export"""
    p = _Parser(
        prog="jaxswarm-export",
        description="Write flight plans (GeoJSON, QGroundControl .plan, WPL 110, KML) for the "
        "best episode of a training run on a field.",
    )
    p.add_argument("run_dir", help="run folder written by jaxswarm-train --field")
    p.add_argument("--seed", type=_non_negative_int, help="seed index (default: the best)")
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
        (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return 0


# ------------------------------------------------------------------------------------ plan ---


@_guarded
def plan_main(argv: Sequence[str] | None = None) -> int:
    """jaxswarm-plan"""
    from jaxswarm.classic import planner as baselines
    from jaxswarm.geo.field import parse_map, square_grid

    p = _Parser(
        prog="jaxswarm-plan",
        description="Coverage plans without training: the classic planner (boustrophedon / "
        "spanning-tree coverage walks split across the UAVs) and the makespan lower bound.",
    )
    p.add_argument("--method", choices=["classic"], default="classic")
    p.add_argument("--map", help="all-visitable map RxC, start (0, 0)")
    _add_field_flags(p)
    p.add_argument("--uavs", type=_positive_int, help="number of UAVs")
    p.add_argument("--out", help="folder for paths.json and, for fields, the flight plans")
    args = p.parse_args(argv)
    if (args.map is None) == (args.field is None):
        raise UserError("give exactly one of --map RxC or --field FILE")
    drones: tuple = ()
    if args.field is None:
        _field_only(args)
        grid = square_grid(*parse_map(args.map))
        k = args.uavs or 1
    else:
        shape = parse_map(args.map) if args.map else None
        overlap = (args.forward_overlap or 0.0, args.side_overlap or 0.0)
        grid, drones = field_grid(
            args.field, args.drones, shape, args.cell_size, args.rotated, overlap=overlap
        )
        k = args.uavs or len(drones)
    t0 = time.perf_counter()
    plan = baselines.plan_classic(grid.visitable, grid.start, k)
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
            export_run(out, grid, baselines.paths_to_array(plan), drones, args.photo_stop)
        print(f"plan folder: {out}")
    return 0


def _main_export() -> None:  # pragma: no cover - console script shim
    _exit(export_main())


def _main_plan() -> None:  # pragma: no cover - console script shim
    _exit(plan_main())
