"""``jaxswarm-train``: train on many seeds at once and write a run folder."""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax
import numpy as np
from tqdm import tqdm

from jaxswarm.analysis.metrics import format_summary
from jaxswarm.cli.common import (
    RUN_FOLDER,
    Parser,
    UserError,
    add_field_flags,
    checkpointing_of,
    config_path,
    exit_with,
    export_run,
    field_options,
    guarded,
    key_value,
    non_negative_int,
    positive_int,
    seed_block_arg,
)
from jaxswarm.cli.pqn import learner_of, pqn_main
from jaxswarm.config import TrainConfig, config_from_dict, load_config
from jaxswarm.geo.field import parse_map, square_grid
from jaxswarm.runtime import compile_cache, guards
from jaxswarm.runtime import devices as dist
from jaxswarm.runtime.summary import summarise_run
from jaxswarm.runtime.tasks import build_task, field_grid, require_cells_to_cover
from jaxswarm.runtime.training import (
    ResumeError,
    cpu_layout_note,
    default_cpu_devices,
    run_training,
)
from jaxswarm.store.runs import (
    best_paths,
    default_run_folder,
    write_run,
    write_summary,
)

DEFAULT_RUN = {"rows": 5, "cols": 5, "num_uavs": 2, "seeds": 8, "episodes": 30}


def train_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="jaxswarm-train",
        description="Train the Deep Q-learner on many seeds at once and write a run folder. "
        "With no arguments: the paper's 5x5 map, 2 UAVs, global network, 8 seeds, 30 episodes.",
    )
    p.add_argument(
        "--config",
        help="TOML config file, or a preset: paper | original-code | improved (the paper's "
        "learner) | pqn (vectorised Q(lambda) on UAV-centred views) | pqn-fields (pqn: one "
        "network trained on sampled maps, to fly any field with jaxswarm-fly --rescue)",
    )
    p.add_argument("--map", help="square-style map RxC, all cells visitable, start (0, 0)")
    add_field_flags(p)
    p.add_argument("--uavs", type=positive_int, help="number of UAVs")
    p.add_argument("--controller", choices=["global", "per-uav"])
    p.add_argument("--seeds", type=positive_int, help="seeds run at once (vmapped)")
    p.add_argument("--seed", type=non_negative_int, help="base seed")
    p.add_argument("--episodes", type=positive_int)
    p.add_argument("--max-steps", type=positive_int, help="step budget per episode")
    p.add_argument(
        "--chunk", type=positive_int, help="steps per compiled call between progress updates"
    )
    p.add_argument(
        "--seed-block",
        type=seed_block_arg,
        help="seeds vmapped together: N, or auto (the default): on a CPU, for a run of more than "
        "about 2 minutes, the fastest width measured on this machine (cached in "
        "~/.cache/jaxswarm); else 1 on a CPU, all on an accelerator",
    )
    p.add_argument(
        "--set",
        type=key_value,
        action="append",
        metavar="KEY=VALUE",
        help="override one config key (repeatable), e.g. --set gamma=0.95",
    )
    p.add_argument(
        "--agent-steps", type=positive_int, help="pqn: agent-steps per seed (total_agent_steps)"
    )
    p.add_argument("--out", help="run folder (default results/runs/<time>-<task>)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    scale = p.add_argument_group("scale-out and checkpoints (docs/cluster.md)")
    scale.add_argument(
        "--devices",
        type=positive_int,
        help="split the seeds over the first N devices (on a CPU: N CPU devices; default: one "
        "per core when the run is long enough to pay for N compilations, else 1)",
    )
    scale.add_argument("--seed-chunk", type=positive_int, help="run seeds in groups of N")
    scale.add_argument("--coordinator", help="jax.distributed coordinator HOST:PORT")
    scale.add_argument("--num-processes", type=positive_int, help="processes in the job")
    scale.add_argument("--process-id", type=non_negative_int, help="this process, 0..N-1")
    scale.add_argument(
        "--checkpoint-every",
        type=positive_int,
        help="checkpoint every N step chunks (--config pqn: every N evaluation blocks)",
    )
    scale.add_argument("--resume", metavar="RUN_DIR", help="continue the run in RUN_DIR")
    return p


def resolve_config(args: argparse.Namespace) -> TrainConfig:
    """Defaults of the main job, then the config file, then the command-line flags."""
    cfg = TrainConfig(**DEFAULT_RUN)
    if args.config is not None:
        cfg = load_config(config_path(args.config), base=cfg)
    if args.set:
        cfg = config_from_dict(dict(args.set), base=cfg)
    overrides: dict[str, Any] = {}
    if args.map is not None:
        overrides["rows"], overrides["cols"] = parse_map(args.map)
    names = {"uavs": "num_uavs", "max_steps": "max_steps", "controller": "controller"}
    for arg, key in {**names, "seeds": "seeds", "seed": "seed", "episodes": "episodes"}.items():
        value = getattr(args, arg)
        if value is not None:
            overrides[key] = value
    return cfg.replace(**overrides)


@guarded
def train_main(argv: Sequence[str] | None = None) -> int:
    """jaxswarm-train"""
    args = train_parser().parse_args(argv)
    args.set = dict(args.set or [])
    compile_cache.enable()  # a repeated command loads its compiled programs (about 1 s)
    if args.resume is not None:
        if args.out is not None and Path(args.out) != Path(args.resume):
            raise UserError("--resume RUN_DIR writes into RUN_DIR: drop --out")
        if not Path(args.resume).is_dir():
            raise UserError(f"--resume {args.resume}: no such run folder")
        args.out = args.resume
    if args.map is not None and args.field is None:  # a field's check follows its rasterising
        require_cells_to_cover(square_grid(*parse_map(args.map)), f"--map {args.map}")
    return TRAIN[learner_of(args.config)](args)


def _train_paper(args: argparse.Namespace) -> int:
    """The paper's learner: layout, task, training, then the run folder and its plans."""
    if args.agent_steps is not None:
        raise UserError("--agent-steps is a pqn flag: the paper's learner counts --episodes")
    cfg = resolve_config(args)  # plain Python: JAX has not started its backends yet
    fld = field_options(args, (cfg.rows, cfg.cols) if args.map else None)
    # a field is rasterised first (host only), so that its size enters the layout's estimate
    prepared = None if fld is None else field_grid(fld)
    estimate_cfg = cfg
    if prepared is not None:
        estimate_cfg = cfg.replace(rows=prepared[0].rows, cols=prepared[0].cols)
    single_process = args.num_processes is None and not os.environ.get("JAX_NUM_PROCESSES")
    devices = _claim_devices(args, estimate_cfg, single_process)
    dist.initialize_from_env_or_flags(args.coordinator, args.num_processes, args.process_id)
    cfg, task = build_task(cfg, fld, prepared)
    print(f"jaxswarm-train: {task.description}; {cfg.seeds} seeds x {cfg.episodes} episodes")
    print(f"step budget: {cfg.step_budget} steps per episode, from {task.budget_note}")
    run_devices = args.devices
    if jax.default_backend() == "cpu" and single_process:
        # the layout chosen above, also where this process's JAX already had more CPU devices
        # (a library caller, a test session): claim_cpu_cores only works before JAX starts
        run_devices = min(len(jax.local_devices()), cfg.seeds, devices or cfg.seeds)
        print(cpu_layout_note(run_devices, cfg, chosen=args.devices is None))
    out = _run_folder(Path(args.out) if args.out else default_run_folder(cfg))
    result = _run_paper(args, cfg, task, run_devices, out)
    if jax.process_index() != 0:  # process 0 writes the run folder for everyone
        return 0
    _write_paper_run(out, task, result)
    print(f"run folder: {out}")
    return 0


def _claim_devices(args: argparse.Namespace, cfg: TrainConfig, single_process: bool) -> int | None:
    """Before anything starts JAX's backends: on a CPU, one device per core for a long run (on
    an accelerator the extra CPU devices go unused). Returns the devices claimed, if any."""
    devices = args.devices
    if devices is None and single_process:
        devices = default_cpu_devices(cfg)
    if devices is not None:
        dist.claim_cpu_cores(devices)
    return devices


def _run_folder(out: Path) -> Path:
    """Create the run folder now: a bad output folder must fail before the training."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise UserError(f"--out {out}: cannot create the run folder ({error.strerror})") from None
    RUN_FOLDER["train"] = out
    return out


def _run_paper(args: argparse.Namespace, cfg: TrainConfig, task, devices: int | None, out: Path):
    """``run_training`` with the command's progress bar (process 0 only) and checkpoints."""
    checkpointing = checkpointing_of(args, out)
    bar = None
    if not args.quiet and jax.process_index() == 0:
        local = dist.process_seed_slice(cfg.seeds)
        total = (local.stop - local.start) * cfg.episodes
        bar = tqdm(total=total, unit="episode", desc="training", file=sys.stderr)
    try:
        return run_training(
            cfg,
            task,
            devices=devices,
            seed_block=args.seed_block or "auto",
            seed_chunk=args.seed_chunk,
            chunk_steps=args.chunk,
            checkpointing=checkpointing,
            on_chunk=_progress(bar, cfg),
            log=print if bar is None else bar.write,
        )
    except ResumeError as error:
        raise UserError(str(error)) from None
    finally:
        if bar is not None:
            bar.close()


def _write_paper_run(out: Path, task, result) -> None:
    """The run folder, the summary printed, and a field's flight plans of the best seed."""
    state, cfg = result.state, result.cfg  # the config as run: forward made concrete
    summary = summarise_run(cfg, task, state, result.compile_s, result.run_s, result.executed_steps)
    summary.update(seed_block=result.seed_block, devices=result.devices)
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
        write_summary(out, summary)


def _train_pqn(args: argparse.Namespace) -> int:
    # before anything starts JAX's backends, as for the paper's learner: N CPU devices on
    # request (a pqn run keeps one by default: a device's seeds are one vmap, whose width sets
    # the rounding), then the processes of a multi-process run
    if args.devices is not None:
        dist.claim_cpu_cores(args.devices)
    dist.initialize_from_env_or_flags(args.coordinator, args.num_processes, args.process_id)
    cfg_name = Path(args.config).stem if Path(args.config).suffix else args.config
    stamp = time.strftime("%Y%m%d-%H%M%S")
    where = args.map or ("field" if args.field else "tasks")
    out = Path(args.out) if args.out else Path("results") / "runs" / f"{stamp}-{cfg_name}-{where}"
    return pqn_main(args, _run_folder(out))


# a learner family's name (``runtime.families.FAMILIES``) -> how this command trains it
TRAIN: dict[str, Callable[[argparse.Namespace], int]] = {
    "paper": _train_paper,
    "pqn": _train_pqn,
}


def _progress(bar: tqdm | None, cfg: TrainConfig):
    """``on_chunk``: the bar's episodes and solutions, and a warning the moment a seed's numbers
    turn NaN/inf (not only in the summary at the end)."""
    part = dist.process_seed_slice(cfg.seeds)
    warned: set[int] = set()

    def on_chunk(loop: dist.LoopState) -> None:
        if loop.live is not None:
            bad = np.asarray(loop.live.state.metrics.nonfinite)[loop.live.real]
            offset = part.start + (0 if loop.finished is None else len(loop.finished.episode))
            for index, episode in zip(*np.nonzero(bad), strict=True):
                if (seed := offset + int(index)) not in warned:
                    warned.add(seed)
                    line = f"warning: seed {seed} became non-finite (NaN/inf) in episode {episode}"
                    (print if bar is None else bar.write)(line, file=sys.stderr)
        if bar is not None:
            solved = loop.per_seed(lambda state: state.metrics.solved.sum(axis=1))
            bar.set_postfix_str(f"solutions/seed {solved.mean():.1f}")
            bar.update(int(loop.per_seed(lambda state: state.episode).sum()) - bar.n)

    return on_chunk


def _main_train() -> None:  # pragma: no cover - console script shim
    exit_with(train_main())
