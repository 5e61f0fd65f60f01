"""Resumable seed sweeps (``jaxswarm-sweep``) and the paper's Table 3 side by side (host only).

A sweep file (TOML, see ``sweeps/README.md``) names presets and groups of axes; every experiment
(preset x one point of a group's product) runs all its seeds as one vmapped, jitted call and is
written atomically to ``<out>/<experiment-id>/`` (a ``jaxswarm-train`` run folder plus
``experiment.json`` holding the hash of its resolved config). A rerun skips finished experiments
with the same hash and refuses to mix a different config into an existing folder.
"""

from __future__ import annotations

import argparse
import csv
import fnmatch
import functools
import hashlib
import io
import json
import math
import os
import shutil
import sys
import time
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from jaxswarm import __version__
from jaxswarm.cli.common import (
    DEFAULT_CHUNK_STEPS,
    UserError,
    _guarded,
    _non_negative_float,
    _Parser,
    _positive_int,
    build_task,
    summarise_run,
    train_parser,
    write_run,
)
from jaxswarm.config import (
    CONFIGS_DIR,
    KEYS,
    ConfigError,
    TrainConfig,
    config_from_dict,
    load_config,
    read_toml,
)

HASH_OF = "sha256 of the canonical JSON of {config, seeds, version}"
EXPERIMENT_FILE = "experiment.json"
PAPER_EPISODES = 30
PRESET_ORDER = ("paper", "original-code", "improved")


def _shown(path: Path | str) -> str:
    """A path as recorded in results: relative to the working folder when inside it (so a
    committed sweep names ``configs/paper.toml``, not one machine's absolute path)."""
    path = Path(path).resolve()
    try:
        return str(path.relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


class SweepError(ValueError):
    """A bad sweep file or sweep folder; the message is one line naming the file and key."""


# ------------------------------------------------------------------------------ sweep file ---


@dataclass(frozen=True)
class Experiment:
    """One preset x one point of a group: ``cfg`` is fully resolved (seeds included)."""

    id: str  # folder name under the sweep's output folder
    preset: str
    preset_file: str
    label: str
    group: int  # index of its [[group]] in the sweep file
    cfg: TrainConfig

    @property
    def map(self) -> str:
        return f"{self.cfg.rows}x{self.cfg.cols}"

    @property
    def hash(self) -> str:
        return config_hash(self.cfg)

    def meta(self) -> dict[str, Any]:
        """What ``experiment.json`` and ``sweep.csv`` say about it (without results)."""
        c = self.cfg
        return {
            "id": self.id,
            "preset": self.preset,
            "preset_file": self.preset_file,
            "label": self.label,
            "map": self.map,
            "rows": c.rows,
            "cols": c.cols,
            "num_uavs": c.num_uavs,
            "controller": c.controller,
            "seeds": c.seeds,
            "episodes": c.episodes,
            "hash": self.hash,
        }


@dataclass(frozen=True)
class Sweep:
    name: str
    path: Path
    presets: tuple[str, ...]
    experiments: tuple[Experiment, ...]


def config_hash(cfg: TrainConfig) -> str:
    """sha256 of the canonical JSON of the resolved config, its seeds and the jaxswarm version."""
    payload = {
        "config": cfg.to_dict(),
        "seeds": {"base": cfg.seed, "count": cfg.seeds, "keys": "split(key(base), count)"},
        "version": __version__,
    }
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


_TOP_KEYS = {"name", "description", "seeds", "presets", "group", "overrides"}
_AXIS_EXTRA = {"map"}
_NOT_AXES = {"rows", "cols", "seeds"}  # use map; seeds is one number for the whole sweep


def resolve_preset(name: str, where: Path) -> Path:
    """A preset name (``configs/<name>.toml``) or a path to a config file."""
    if name.endswith(".toml") or "/" in name or os.sep in name:
        for base in (where.parent, Path.cwd()):
            path = (base / name).resolve()
            if path.is_file():
                return path
        raise SweepError(f"{where}: presets: config file {name!r} does not exist")
    roots = [where.resolve().parent.parent / "configs", Path.cwd() / "configs"]
    roots.append(CONFIGS_DIR)  # the source checkout
    for root in roots:
        path = root / f"{name}.toml"
        if path.is_file():
            return path.resolve()
    raise SweepError(
        f"{where}: presets: unknown preset {name!r} (no configs/{name}.toml); "
        "name a file in configs/ or give a path ending in .toml"
    )


def _axis(where: str, key: str, value: Any) -> list[Any]:
    values = value if isinstance(value, list) else [value]
    if not values:
        raise SweepError(f"{where}: axis {key!r} is empty; give at least one value")
    return values


def _map_values(where: str, value: Any) -> dict[str, Any]:
    from jaxswarm.geo.field import parse_map

    try:
        rows, cols = parse_map(value)
    except ValueError as error:
        raise SweepError(f"{where}: map: {error}") from None
    return {"rows": rows, "cols": cols}


def _points(where: str, group: dict[str, Any]) -> list[tuple[dict[str, Any], list[str]]]:
    """The product of a group's axes: (config values, id parts) per point, first axis slowest."""
    points: list[tuple[dict[str, Any], list[str]]] = [({}, [])]
    for key, raw in group.items():
        if key == "label":
            continue
        values = _axis(where, key, raw)
        new = []
        for values_so_far, parts in points:
            for value in values:
                if key == "map":
                    extra, part = _map_values(where, value), None
                else:
                    extra = {key: value}
                    part = None if key in ("num_uavs", "controller") else f"{key}{value}"
                new.append(({**values_so_far, **extra}, parts + ([part] if part else [])))
        points = new
    return points


def load_sweep(path: str | Path, *, seeds: int | None = None, episodes: int | None = None) -> Sweep:
    """Parse and validate a sweep file; ``seeds`` / ``episodes`` override it (the CLI flags)."""
    path = Path(path)
    data = read_toml(path, "sweep", SweepError)
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise SweepError(
            f"{path}: unknown key(s) {', '.join(unknown)}; expected {', '.join(sorted(_TOP_KEYS))}"
        )
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not name.strip():
        raise SweepError(f"{path}: name must be a non-empty string, got {name!r}")
    count = data.get("seeds", 64) if seeds is None else seeds
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise SweepError(f"{path}: seeds must be a whole number >= 1, got {count!r}")
    presets = data.get("presets")
    if not isinstance(presets, list) or not presets or not all(isinstance(p, str) for p in presets):
        raise SweepError(f"{path}: presets must be a non-empty list of names, got {presets!r}")
    groups = data.get("group")
    if not isinstance(groups, list) or not groups or not all(isinstance(g, dict) for g in groups):
        raise SweepError(f"{path}: needs at least one [[group]] table of axes")
    overrides = data.get("overrides", {})
    if not isinstance(overrides, dict):
        raise SweepError(f"{path}: overrides must be a table of config keys")
    bad = sorted(set(overrides) - KEYS - _AXIS_EXTRA)
    if bad or set(overrides) & {"seeds"}:
        extra = "; seeds is a top-level key" if "seeds" in overrides else ""
        names = ", ".join(bad or ["seeds"])
        raise SweepError(f"{path}: overrides: unknown config key(s) {names}{extra}")
    fixed = dict(overrides)
    if "map" in fixed:
        fixed.update(_map_values(f"{path}: overrides", fixed.pop("map")))
    fixed_last = {} if episodes is None else {"episodes": episodes}

    preset_cfgs: OrderedDict[str, tuple[Path, TrainConfig]] = OrderedDict()
    for preset in presets:
        file = resolve_preset(preset, path)
        short = Path(preset).stem if file.name != f"{preset}.toml" else preset
        if short in preset_cfgs:
            raise SweepError(f"{path}: presets: {short!r} is named twice")
        try:
            preset_cfgs[short] = (file, load_config(file))
        except ConfigError as error:
            raise SweepError(f"{path}: preset {preset!r}: {error}") from None

    experiments: list[Experiment] = []
    seen: dict[TrainConfig, str] = {}
    ids: set[str] = set()
    for index, group in enumerate(groups):
        label = group.get("label")
        where = f"{path}: group {index + 1}" + (f" ({label})" if label else "")
        if label is not None and (not isinstance(label, str) or not label.strip()):
            raise SweepError(f"{where}: label must be a non-empty string, got {label!r}")
        bad = sorted(set(group) - KEYS - _AXIS_EXTRA - {"label"})
        if bad:
            raise SweepError(f"{where}: unknown key(s) {', '.join(bad)}")
        misplaced = sorted(set(group) & _NOT_AXES)
        if misplaced:
            raise SweepError(
                f"{where}: {', '.join(misplaced)} cannot be an axis (use map; seeds is top-level)"
            )
        if "map" not in group and not {"rows", "cols"} & set(fixed):
            raise SweepError(f'{where}: needs a map axis, e.g. map = ["5x5"]')
        for values, parts in _points(where, group):
            for preset, (file, base) in preset_cfgs.items():
                try:
                    cfg = config_from_dict({**fixed, **values, **fixed_last}, base)
                    cfg = cfg.replace(seeds=count)
                except ConfigError as error:
                    raise SweepError(f"{where}: {error}") from None
                eid = "-".join(
                    [preset, f"{cfg.rows}x{cfg.cols}", f"{cfg.num_uavs}uav", cfg.controller] + parts
                )
                eid = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in eid)
                if cfg in seen:
                    raise SweepError(
                        f"{where}: duplicate experiment {eid}: same resolved config as "
                        f"{seen[cfg]}; remove one"
                    )
                if eid in ids:
                    raise SweepError(f"{where}: two experiments share the id {eid}; add an axis")
                seen[cfg] = eid
                ids.add(eid)
                experiments.append(
                    Experiment(eid, preset, _shown(file), label or cfg.controller, index, cfg)
                )
    return Sweep(name, path, tuple(preset_cfgs), tuple(experiments))


def select(experiments: Sequence[Experiment], only: str | None) -> list[Experiment]:
    """``--only``: comma-separated patterns; a glob (``*?[``) matches the whole id, else a
    substring does."""
    if not only:
        return list(experiments)
    patterns = [p.strip() for p in only.split(",") if p.strip()]

    def hit(eid: str) -> bool:
        return any(
            fnmatch.fnmatchcase(eid, p) if any(c in p for c in "*?[") else p in eid
            for p in patterns
        )

    chosen = [e for e in experiments if hit(e.id)]
    if not chosen:
        raise SweepError(f"--only {only!r} matches no experiment id (see --dry-run)")
    return chosen


# ---------------------------------------------------------------------------- running ---


def experiment_status(out: Path, experiment: Experiment) -> str:
    """``"done"`` (same hash), ``"todo"`` (no folder); a different hash is a ``SweepError``."""
    folder = out / experiment.id
    if not folder.exists():
        return "todo"
    try:
        stored = json.loads((folder / EXPERIMENT_FILE).read_text())["hash"]
    except (OSError, ValueError, KeyError):
        raise SweepError(
            f"{folder} exists but is not a finished sweep experiment; "
            "pass a new --out or delete that folder"
        ) from None
    if stored != experiment.hash:
        raise SweepError(
            f"{folder} holds results of a different config (hash {stored[:12]} != "
            f"{experiment.hash[:12]}); pass a new --out or delete that folder"
        )
    return "done"


def _remove_stale_temps(out: Path) -> None:
    """Temp folders ``.tmp-<id>.<pid>`` of killed runs are never results: remove them."""
    for tmp in out.glob(".tmp-*"):
        pid = tmp.name.rsplit(".", 1)[-1]
        alive = False
        if pid.isdigit() and int(pid) != os.getpid():
            try:
                os.kill(int(pid), 0)
                alive = True
            except ProcessLookupError:
                alive = False
            except PermissionError:
                alive = True
        if not alive:
            shutil.rmtree(tmp, ignore_errors=True)


class CompileCache:
    """A compiled ``distributed.SeedRunner`` per config without its ``seed``: experiments that
    differ only in the base seed share one compilation. Keeps the last ``size``."""

    def __init__(self, size: int = 4, devices: int | None = None):
        self.size, self.devices = size, devices
        self.entries: OrderedDict[TrainConfig, Any] = OrderedDict()
        self.compilations = 0

    def get(self, cfg: TrainConfig, task: Any) -> tuple[Any, bool]:
        """``(compiled runner, whether it was cached)``."""
        from jaxswarm.core.train import make_stages
        from jaxswarm.runtime.devices import SeedRunner, seed_mesh

        key = cfg.replace(seed=0)
        if key in self.entries:
            self.entries.move_to_end(key)
            return self.entries[key], True
        init, run = make_stages(cfg, task.env_params)
        mesh = seed_mesh(self.devices, seeds=cfg.seeds)  # default: all (a CPU: one per core)
        runner = SeedRunner(init, run, group=cfg.seeds, episodes=cfg.episodes, mesh=mesh)
        runner.compile()
        self.compilations += 1
        self.entries[key] = runner
        while len(self.entries) > self.size:
            self.entries.popitem(last=False)
        return runner, False


PARTIAL_PREFIX = ".partial-"  # an experiment's checkpoints while it runs (never a result)
DEFAULT_CHECKPOINT_S = 60.0
MAX_DEFAULT_CPU_DEVICES = 8  # each device compiles its own executable: bound that cost


def run_experiment(
    cfg: TrainConfig,
    task: Any,
    cache: CompileCache,
    *,
    chunk_steps: int | None = None,
    on_chunk: Callable[[int], None] | None = None,
    partial: Path | None = None,
    partial_meta: dict | None = None,
    checkpoint_s: float = DEFAULT_CHECKPOINT_S,
    log: Callable[[str], None] = print,
) -> tuple[Any, float, float, int, int, int | None, int]:
    """All seeds of one experiment in one compiled runner (as ``cli.run_training``, with the
    compile cache), in calls of ``chunk_steps`` steps: ``(state, compile_s, run_s, executed
    env-steps, seed block, chunk resumed from or None, devices)``; ``on_chunk(episodes finished
    over all seeds)`` reports progress.

    With ``partial`` (a folder), the loop is checkpointed there whenever ``checkpoint_s``
    seconds have passed since the last save, and a checkpoint found there with the same
    ``partial_meta["hash"]`` and seed block is resumed (``run_s`` then adds the time before).
    """
    from jaxswarm.runtime import checkpoint as ckpt
    from jaxswarm.runtime import devices as dist

    keys = dist.global_keys(cfg.seed, cfg.seeds)
    t0 = time.perf_counter()
    runner, _ = cache.get(cfg, task)
    compile_s = time.perf_counter() - t0
    meta = {**(partial_meta or {}), "seed_block": runner.block}
    resume, run_before, resumed_from = None, 0.0, None
    latest = None if partial is None else ckpt.latest_checkpoint(partial)
    if latest is not None:
        saved = ckpt.read_meta(latest)
        if all(saved.get(k) == v for k, v in meta.items()):
            resume, _ = ckpt.load_loop(latest, runner.init, keys, seed_chunk=None)
            run_before, resumed_from = saved.get("run_s", 0.0), resume.chunks
            log(f"resuming {partial.name[len(PARTIAL_PREFIX) :]} from chunk {resume.chunks}")
        else:  # another config or layout: a stale partial run, never mixed in
            shutil.rmtree(partial, ignore_errors=True)
    t0 = last_save = time.perf_counter()

    def report(loop) -> None:
        nonlocal last_save
        now = time.perf_counter()
        if partial is not None and now - last_save >= checkpoint_s and loop.live is not None:
            run_s = run_before + now - t0
            ckpt.save_loop(partial, loop, {**meta, "run_s": run_s}, seed_chunk=None)
            last_save = time.perf_counter()
        if on_chunk is not None:
            on_chunk(loop.episodes_done())

    loop = dist.run_seeds(
        runner, keys, chunk_steps=chunk_steps or DEFAULT_CHUNK_STEPS, resume=resume, on_chunk=report
    )
    run_s = run_before + time.perf_counter() - t0
    devices = runner.mesh.size
    return loop.finished, compile_s, run_s, loop.executed, runner.block, resumed_from, devices


def work_bound(cfg: TrainConfig) -> float:
    """Relative cost bound of an experiment, for the ETA: seeds x episodes x budgeted agent-steps
    x cells (an update's cost grows with the input size)."""
    return float(cfg.seeds * cfg.episodes * cfg.step_budget * cfg.num_uavs * cfg.rows * cfg.cols)


def run_sweep(
    sweep: Sweep,
    out: Path,
    *,
    only: str | None = None,
    progress: bool = True,
    keep_params: bool = False,
    checkpoint_s: float = DEFAULT_CHECKPOINT_S,
    devices: int | None = None,
    log: Callable[[str], None] = print,
) -> dict[str, int]:
    """Run the selected experiments not yet in ``out``; returns counts of ran / skipped.

    The experiment being played is checkpointed every ``checkpoint_s`` seconds into
    ``out/.partial-<id>``, so a killed sweep resumes it instead of starting it over."""
    chosen = select(sweep.experiments, only)
    status = {e.id: experiment_status(out, e) for e in chosen}  # refuses before any work
    out.mkdir(parents=True, exist_ok=True)
    _remove_stale_temps(out)
    write_plan(sweep, out)
    todo = [e for e in chosen if status[e.id] == "todo"]
    skipped = len(chosen) - len(todo)
    log(
        f"jaxswarm-sweep {sweep.name}: {len(chosen)} experiment(s) selected, {skipped} already "
        f"done, {len(todo)} to run -> {out}"
    )
    bar = None
    if progress and todo:
        from tqdm import tqdm

        bar = tqdm(
            total=sum(work_bound(e.cfg) for e in todo),
            file=sys.stderr,
            bar_format="sweep {percentage:3.0f}%|{bar}| {desc} [{elapsed}<{remaining}]",
        )
    cache = CompileCache(devices=devices)
    tasks: dict[TrainConfig, Any] = {}
    noargs = train_parser().parse_args([])  # a square map: no field flags
    for number, experiment in enumerate(todo, 1):
        cfg = experiment.cfg
        t0 = time.perf_counter()
        key = cfg.replace(seed=0)
        if key not in tasks:
            tasks[key] = build_task(cfg, noargs)[1]
        task = tasks[key]

        doing = f"{number - 1}/{len(todo)} done; {experiment.id}: seed-episodes"

        def on_chunk(done: int, doing: str = doing, total: int = cfg.seeds * cfg.episodes):
            if bar is not None:
                bar.set_description_str(f"{doing} {done}/{total}")

        on_chunk(0)
        partial = out / f"{PARTIAL_PREFIX}{experiment.id}"
        state, compile_s, run_s, executed, block, resumed, devices = run_experiment(
            cfg,
            task,
            cache,
            on_chunk=on_chunk,
            partial=partial,
            partial_meta={"hash": experiment.hash},
            checkpoint_s=checkpoint_s,
            log=log if bar is None else (lambda line: bar.write(line, file=sys.stdout)),
        )
        summary = summarise_run(cfg, task, state, compile_s, run_s, executed)
        summary.update(seed_block=block, devices=devices)
        wall_s = time.perf_counter() - t0
        tmp = out / f".tmp-{experiment.id}.{os.getpid()}"
        shutil.rmtree(tmp, ignore_errors=True)
        write_run(tmp, cfg, task, state, summary)
        if not keep_params:
            (tmp / "params.msgpack").unlink(missing_ok=True)
        meta = {
            **experiment.meta(),
            "hash_of": HASH_OF,
            "jaxswarm_version": __version__,
            "sweep": sweep.name,
            "wall_s": wall_s,
            "compile_s": compile_s,
            "run_s": run_s,
            "resumed_from_chunk": resumed,
            "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
        (tmp / EXPERIMENT_FILE).write_text(json.dumps(meta, indent=2) + "\n")
        os.replace(tmp, out / experiment.id)  # atomic: the folder is whole or absent
        shutil.rmtree(partial, ignore_errors=True)  # after the result is in place, never before
        best = summary["best_makespan"]
        line = (
            f"[{number}/{len(todo)}] {experiment.id}: {cfg.seeds} seeds x {cfg.episodes} "
            f"episodes, solutions/seed {summary['solutions_per_seed_mean']:.2f}, best makespan "
            f"{'-' if best is None else best}, {wall_s:.1f} s (compile {compile_s:.1f} s)"
        )
        if bar is not None:
            bar.update(work_bound(cfg))
            bar.set_description_str(f"{number}/{len(todo)} done")
            bar.write(line, file=sys.stdout)
        else:
            log(line)
    if bar is not None:
        bar.close()
    write_sweep_table(sweep, out)
    return {"ran": len(todo), "skipped": skipped, "compilations": cache.compilations}


def write_plan(sweep: Sweep, out: Path) -> None:
    """``plan.json``: every experiment of the sweep file, so partial sweeps know what is missing."""
    plan = {
        "name": sweep.name,
        "sweep_file": str(sweep.path),
        "presets": list(sweep.presets),
        "experiments": [e.meta() for e in sweep.experiments],
    }
    _atomic_write(out / "plan.json", json.dumps(plan, indent=2) + "\n")


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    tmp.write_text(text)
    tmp.replace(path)


def _flat(summary: dict[str, Any]) -> dict[str, Any]:
    row: dict[str, Any] = {}
    for key, value in summary.items():
        if isinstance(value, list) and len(value) == 2:
            row[f"{key}_low"], row[f"{key}_high"] = value
        elif not isinstance(value, dict | list):
            row[key] = value
    return row


def write_sweep_table(sweep: Sweep, out: Path) -> list[dict[str, Any]]:
    """``sweep.csv`` + ``sweep.json``: one row per experiment of the sweep (``status`` done or
    not run): preset, map, controller, uavs and the summary fields."""
    rows = []
    for e in sweep.experiments:
        row: dict[str, Any] = {**e.meta(), "status": "not run"}
        folder = out / e.id
        try:
            meta = json.loads((folder / EXPERIMENT_FILE).read_text())
            if meta.get("hash") == e.hash:
                summary = json.loads((folder / "summary.json").read_text())
                row.update(status="done", wall_s=meta.get("wall_s"), **_flat(summary))
        except (OSError, ValueError):
            pass
        rows.append(row)
    _atomic_write(out / "sweep.json", json.dumps({"name": sweep.name, "rows": rows}, indent=2))
    columns: list[str] = []
    for row in rows:
        columns += [key for key in row if key not in columns]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    writer.writerows({k: ("" if v is None else v) for k, v in row.items()} for row in rows)
    _atomic_write(out / "sweep.csv", buffer.getvalue())
    return rows


# -------------------------------------------------------------------------- run folders ---


@dataclass(frozen=True)
class RunData:
    """A run folder read back: ``metrics`` arrays are ``(S, E)`` or ``(S, E, k)``."""

    path: Path
    cfg: TrainConfig
    summary: dict[str, Any]
    metrics: dict[str, np.ndarray]
    paths: dict[str, np.ndarray]  # paths.npz (loaded lazily by ``load_paths``)
    experiment: dict[str, Any] | None

    @property
    def title(self) -> str:
        c = self.cfg
        head = f"{self.experiment['preset']}: " if self.experiment else ""
        return f"{head}{c.rows}x{c.cols}, {c.num_uavs} UAV(s), {c.controller}"

    @property
    def found(self) -> np.ndarray:
        """(S,) solutions found per seed."""
        return self.metrics["solved"].sum(axis=1)

    @property
    def best_makespan(self) -> np.ndarray:
        """(S,) fewest steps of a solved episode per seed, NaN where a seed solved none."""
        steps = np.where(self.metrics["solved"], self.metrics["steps"], np.inf)
        best = steps.min(axis=1)
        return np.where(np.isfinite(best), best, np.nan)

    @property
    def solved_makespans(self) -> list[np.ndarray]:
        """Per seed, the steps of its solved episodes."""
        return [s[ok] for s, ok in zip(self.metrics["steps"], self.metrics["solved"], strict=True)]

    @property
    def pa(self) -> np.ndarray:
        """(S,) PA = VA / TA per seed over the whole run."""
        return self.metrics["va"].sum(axis=1) / np.maximum(self.metrics["ta"].sum(axis=1), 1)


def read_metrics_csv(path: Path) -> dict[str, np.ndarray]:
    """metrics.csv (see ``cli.metrics_csv``) -> arrays (S, E); per-UAV columns -> (S, E, k)."""
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        records = list(reader)
        names = reader.fieldnames or []
    if not records:
        raise SweepError(f"{path}: no rows")
    seed = np.array([int(r["seed"]) for r in records])
    episode = np.array([int(r["episode"]) for r in records])
    shape = (seed.max() + 1, episode.max() + 1)
    out: dict[str, np.ndarray] = {}
    per_uav: dict[str, list[str]] = {}
    for name in names:
        base, _, index = name.rpartition("_")
        if index.isdigit() and base in ("va", "ta", "reward"):
            per_uav.setdefault(base, []).append(name)
            continue
        column = np.array([float(r[name]) for r in records])
        array = np.zeros(shape)
        array[seed, episode] = column
        out[name] = array
    for key in ("solved", "nonfinite"):
        out[key] = out[key].astype(bool)
    for key in ("seed", "episode", "steps", "visited", "va", "ta"):
        out[key] = out[key].astype(np.int64)
    for base, columns in per_uav.items():
        array = np.zeros((*shape, len(columns)))
        for i, name in enumerate(sorted(columns, key=lambda n: int(n.rpartition("_")[2]))):
            array[seed, episode, i] = [float(r[name]) for r in records]
        out[f"{base}_uav"] = array
    return out


def load_run(path: str | Path) -> RunData:
    """Read a run folder (``jaxswarm-train`` or one sweep experiment)."""
    path = Path(path)
    for name in ("config.toml", "metrics.csv", "summary.json", "paths.npz"):
        if not (path / name).is_file():
            raise SweepError(f"{path} is not a run folder: {name} is missing")
    experiment = None
    if (path / EXPERIMENT_FILE).is_file():
        experiment = json.loads((path / EXPERIMENT_FILE).read_text())
    with np.load(path / "paths.npz") as npz:
        paths = {key: npz[key] for key in npz.files}
    return RunData(
        path=path,
        cfg=load_config(path / "config.toml"),
        summary=json.loads((path / "summary.json").read_text()),
        metrics=read_metrics_csv(path / "metrics.csv"),
        paths=paths,
        experiment=experiment,
    )


def finished_experiments(out: Path) -> list[Path]:
    """Experiment folders of a sweep folder, in id order."""
    return sorted(p.parent for p in Path(out).glob(f"*/{EXPERIMENT_FILE}"))


# ---------------------------------------------------------------------------- statistics ---


@dataclass(frozen=True)
class MannWhitney:
    u: float  # U statistic of the first sample
    p: float  # two-sided
    n_a: int
    n_b: int

    @property
    def effect(self) -> float:
        """P(a > b) + P(a = b) / 2: the common-language effect size, U / (n_a n_b)."""
        return self.u / (self.n_a * self.n_b) if self.n_a and self.n_b else math.nan


def mann_whitney(a: np.ndarray, b: np.ndarray) -> MannWhitney:
    """Two-sided Mann-Whitney U test (scipy); +inf ranks last (an unsolved seed). Identical
    samples (all ties) give p = 1; an empty sample gives NaN."""
    from scipy import stats

    a = np.asarray(a, np.float64).ravel()
    b = np.asarray(b, np.float64).ravel()
    if a.size == 0 or b.size == 0:
        return MannWhitney(math.nan, math.nan, a.size, b.size)
    both = np.concatenate([a, b])
    if np.all(both == both[0]):
        return MannWhitney(a.size * b.size / 2.0, 1.0, a.size, b.size)
    # ranks are what the test uses: replace inf by a finite value above every sample
    finite = both[np.isfinite(both)]
    top = (finite.max() + 1.0) if finite.size else 1.0
    a, b = np.where(np.isinf(a), top, a), np.where(np.isinf(b), top, b)
    result = stats.mannwhitneyu(a, b, alternative="two-sided")
    return MannWhitney(float(result.statistic), float(result.pvalue), a.size, b.size)


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm-Bonferroni adjusted p-values (NaN stays NaN)."""
    p = np.asarray(pvalues, np.float64)
    ok = np.flatnonzero(np.isfinite(p))
    adjusted = np.full(p.shape, np.nan)
    order = ok[np.argsort(p[ok])]
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (len(order) - rank) * p[i]))
        adjusted[i] = running
    return adjusted.tolist()


def loglog_slope(x: np.ndarray, y: np.ndarray) -> float:
    """Least-squares slope of log(y) on log(x) (the exponent of a power law y ~ x^a)."""
    lx, ly = np.log(np.asarray(x, np.float64)), np.log(np.asarray(y, np.float64))
    if lx.size < 2 or np.ptp(lx) == 0:
        return math.nan
    dx = lx - lx.mean()
    return float(np.dot(dx, ly - ly.mean()) / np.dot(dx, dx))


def spearman_exact(x: Sequence[float], y: Sequence[float]) -> tuple[float, float]:
    """Spearman's rho of ``x`` and ``y`` with its exact two-sided permutation p-value.

    Across a handful of maps the usual t approximation is meaningless (it gives p = 0 for a
    perfect rank order of 4 points); the exact p over all n! pairings cannot go below 2 / n!.
    Exact up to 8 points; beyond, 40,320 random pairings with a fixed seed (deterministic).
    """
    from scipy import stats

    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    if x.size < 3:
        return math.nan, math.nan
    result = stats.permutation_test(
        (y,),
        lambda b: stats.spearmanr(x, b).statistic,
        permutation_type="pairings",
        n_resamples=math.factorial(min(x.size, 8)),
        rng=0,
    )
    return float(result.statistic), float(result.pvalue)


def bootstrap_slope(
    cells: Sequence[float],
    per_seed: Sequence[Sequence[np.ndarray]],
    *,
    n_boot: int = 1000,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float, float]:
    """Slope of log(median time to solution) on log(cells), with a percentile bootstrap CI.

    ``per_seed[i]`` holds, for map ``i``, one array per seed of its solved episodes' makespans;
    a resample draws seeds with replacement within each map. Maps without a solution are left
    out of a fit; fewer than two maps give NaN.
    """
    cells = np.asarray(cells, np.float64)

    def fit(groups: list[np.ndarray]) -> float:
        keep = [(c, np.median(g)) for c, g in zip(cells, groups, strict=True) if g.size]
        if len(keep) < 2:
            return math.nan
        x, y = zip(*keep, strict=True)
        return loglog_slope(np.array(x), np.array(y))

    point = fit(
        [np.concatenate([np.asarray(s) for s in seeds] or [np.zeros(0)]) for seeds in per_seed]
    )
    rng = np.random.default_rng(seed)
    slopes = []
    for _ in range(n_boot):
        groups = []
        for seeds in per_seed:
            pick = rng.integers(0, len(seeds), len(seeds)) if len(seeds) else []
            groups.append(np.concatenate([np.asarray(seeds[i]) for i in pick] or [np.zeros(0)]))
        slopes.append(fit(groups))
    slopes = np.asarray(slopes)
    slopes = slopes[np.isfinite(slopes)]
    if not slopes.size:
        return (point, math.nan, math.nan)
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(slopes, [alpha, 1.0 - alpha])
    return (point, float(low), float(high))


# ---------------------------------------------------------------------------- Table 3 ---


@dataclass(frozen=True)
class PaperRow:
    map: str
    controller: str  # baseline | per-uav | global
    uavs: int
    solutions: int
    episodes: int
    min_time_s: int
    min_time: str

    @property
    def rows_cols(self) -> tuple[int, int]:
        rows, cols = self.map.split("x")
        return int(rows), int(cols)

    @property
    def cells(self) -> int:
        rows, cols = self.rows_cols
        return rows * cols

    @property
    def our_controller(self) -> str:
        return "global" if self.controller == "baseline" else self.controller


def paper_table3() -> list[PaperRow]:
    """The paper's Table 3 (``jaxswarm/data/paper_table3.csv``)."""
    text = resources.files("jaxswarm.data").joinpath("paper_table3.csv").read_text()
    rows = []
    for r in csv.DictReader(io.StringIO(text)):
        h, m, s = (int(v) for v in r["min_solution_time"].split(":"))
        rows.append(
            PaperRow(
                r["map"],
                r["controller"],
                int(r["uavs"]),
                int(r["solutions_found"]),
                int(r["episodes"]),
                3600 * h + 60 * m + s,
                r["min_solution_time"],
            )
        )
    return rows


def seconds_per_step() -> tuple[float, str]:
    """Flight seconds per simultaneous step for the default drones, and how it was derived."""
    from jaxswarm.geo import drone

    drones = drone.default_drones()
    cell = drone.swarm_cell_size_m(drones)
    derivation = drone.step_budget(drones, cell, drone.DEFAULT_PHOTO_STOP_S)
    slowest = max(derivation.per_drone, key=lambda d: d.seconds_per_step)
    note = (
        f"makespan x (cell length {derivation.cell_length_m:.2f} m / "
        f"{slowest.speed_m_s:g} m/s + {derivation.photo_stop_s:g} s photo stop) = makespan x "
        f"{slowest.seconds_per_step:.3f} s (default drones {slowest.name}, cell "
        f"{cell[0]:.2f} x {cell[1]:.2f} m from jaxswarm.geo.drone.swarm_cell_size_m)"
    )
    return slowest.seconds_per_step, note


def _clock(seconds: float | None) -> str:
    if seconds is None or not math.isfinite(seconds):
        return "-"
    seconds = int(round(seconds))
    return f"{seconds // 3600:02d}:{seconds % 3600 // 60:02d}:{seconds % 60:02d}"


def _num(value: Any, digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if isinstance(value, float) and value.is_integer() and digits == 0:
        return str(int(value))
    return f"{value:.{digits}f}" if isinstance(value, float) else str(value)


def _table_runs(out: Path) -> tuple[list[str], dict[tuple[str, int, int, int, str], RunData]]:
    """Presets (plan order) and the finished experiments keyed by (preset, rows, cols, k, ctrl)."""
    presets: list[str] = []
    plan = out / "plan.json"
    if plan.is_file():
        presets = list(json.loads(plan.read_text()).get("presets", []))
    runs: dict[tuple[str, int, int, int, str], RunData] = {}
    for folder in finished_experiments(out):
        run = load_run(folder)
        preset = run.experiment.get("preset", "?")
        c = run.cfg
        key = (preset, c.rows, c.cols, c.num_uavs, c.controller)
        runs.setdefault(key, run)  # first in id order when an extra axis makes several
        if preset not in presets:
            presets.append(preset)
    known = [p for p in PRESET_ORDER if p in presets]
    return known + [p for p in presets if p not in known], runs


@functools.lru_cache(maxsize=64)
def _walk_found(rows: int, cols: int, k: int, budget: int, seeds: int, episodes: int, seed: int):
    import jax

    from jaxswarm.core.env import square_params
    from jaxswarm.core.rollout import make_random_walk

    walk = jax.jit(jax.vmap(make_random_walk(square_params(rows, cols, k, budget), episodes)))
    m = jax.device_get(walk(jax.random.split(jax.random.key(seed), seeds)))
    solved = m.steps[m.solved]
    return m.solved.sum(axis=1), solved


def random_walk(cfg: TrainConfig) -> tuple[np.ndarray, np.ndarray]:
    """The chance baseline of an experiment (``jaxswarm.core.rollout``): uniform random moves on
    its square map, UAVs, step budget, seeds and episodes, nothing learning.

    Returns ``(solutions per seed (seeds,), makespans of every solved episode)``. Deterministic
    (the seeds' keys are the run's) and cached per shape, so a table computes each once.
    """
    return _walk_found(
        cfg.rows, cfg.cols, cfg.num_uavs, cfg.step_budget, cfg.seeds, cfg.episodes, cfg.seed
    )


def table3_rows(out: Path) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """One dict per (preset, paper row): the paper's numbers beside ours, and the context."""
    from jaxswarm.analysis.metrics import makespan_lower_bound, mean_ci

    out = Path(out)
    if not out.is_dir():
        raise SweepError(f"sweep folder {out} does not exist")
    presets, runs = _table_runs(out)
    per_step, note = seconds_per_step()
    rows = []
    for preset in presets:
        for p in paper_table3():
            rows_, cols_ = p.rows_cols
            run = runs.get((preset, rows_, cols_, p.uavs, p.our_controller))
            row: dict[str, Any] = {
                "preset": preset,
                "map": p.map,
                "controller": p.controller,
                "uavs": p.uavs,
                "cells": p.cells,
                "lower_bound": makespan_lower_bound(p.cells, p.uavs),
                "paper_solutions": p.solutions,
                "paper_episodes": p.episodes,
                "paper_min_time": p.min_time,
                "paper_min_time_s": p.min_time_s,
                "status": "not run" if run is None else "done",
            }
            if run is not None:
                found = run.found
                mean, low, high = mean_ci(found)
                solved = np.concatenate(run.solved_makespans)
                best = float(solved.min()) if solved.size else None
                median = float(np.median(solved)) if solved.size else None
                row.update(
                    experiment=run.path.name,
                    seeds=int(found.size),
                    episodes=run.cfg.episodes,
                    solutions_mean=mean,
                    solutions_ci_low=low,
                    solutions_ci_high=high,
                    solutions_min=int(found.min()),
                    solutions_max=int(found.max()),
                    share_seeds_ge_paper=float(np.mean(found >= p.solutions)),
                    best_makespan=best,
                    median_makespan=median,
                    best_flight_s=None if best is None else best * per_step,
                    median_flight_s=None if median is None else median * per_step,
                    median_pa=float(np.median(run.pa)),
                )
                walk_found, walk_solved = random_walk(run.cfg)
                walk_mean, walk_low, walk_high = mean_ci(walk_found)
                vs_walk = mann_whitney(found, walk_found)
                row.update(
                    walk_solutions_mean=walk_mean,
                    walk_solutions_ci_low=walk_low,
                    walk_solutions_ci_high=walk_high,
                    walk_best_makespan=float(walk_solved.min()) if walk_solved.size else None,
                    walk_median_makespan=(
                        float(np.median(walk_solved)) if walk_solved.size else None
                    ),
                    vs_walk_p=vs_walk.p,
                    vs_walk_effect=vs_walk.effect,
                )
            rows.append(row)
    for preset in presets:  # Holm over the finished experiments of a preset
        block = [r for r in rows if r["preset"] == preset and r["status"] == "done"]
        for r, adjusted in zip(block, holm([r["vs_walk_p"] for r in block]), strict=True):
            r["vs_walk_p_holm"] = adjusted
    return rows, {"presets": presets, "runs": runs, "seconds_per_step": per_step, "note": note}


def _tests_global_vs_per_uav(presets, runs) -> list[dict[str, Any]]:
    tests = []
    for preset in presets:
        block = []
        for p in paper_table3():
            if p.controller != "global":
                continue
            rows_, cols_ = p.rows_cols
            g = runs.get((preset, rows_, cols_, p.uavs, "global"))
            u = runs.get((preset, rows_, cols_, p.uavs, "per-uav"))
            row: dict[str, Any] = {"preset": preset, "map": p.map, "uavs": p.uavs}
            if g is None or u is None:
                row["status"] = "not run"
            else:
                found = mann_whitney(g.found, u.found)
                best_g = np.nan_to_num(g.best_makespan, nan=np.inf)
                best_u = np.nan_to_num(u.best_makespan, nan=np.inf)
                best = mann_whitney(best_g, best_u)
                row.update(
                    status="done",
                    seeds_global=found.n_a,
                    seeds_per_uav=found.n_b,
                    solutions_median_global=float(np.median(g.found)),
                    solutions_median_per_uav=float(np.median(u.found)),
                    solutions_u=found.u,
                    solutions_p=found.p,
                    solutions_effect=found.effect,
                    best_median_global=float(np.median(best_g)),
                    best_median_per_uav=float(np.median(best_u)),
                    best_u=best.u,
                    best_p=best.p,
                    best_effect=best.effect,
                )
            block.append(row)
        for metric in ("solutions", "best"):
            ps = [r.get(f"{metric}_p", math.nan) for r in block]
            for r, adj in zip(block, holm(ps), strict=True):
                if r["status"] == "done":
                    r[f"{metric}_p_holm"] = adj
        tests += block
    return tests


LINES = (("baseline", "global", 1), ("per-uav", "per-uav", 2), ("per-uav", "per-uav", 3))
LINES += (("global", "global", 2), ("global", "global", 3))


def _growth(presets, runs) -> list[dict[str, Any]]:
    paper = paper_table3()
    growth = []
    for preset in presets:
        for name, controller, k in LINES:
            maps = [p for p in paper if p.controller == name and p.uavs == k]
            cells, per_seed, medians = [], [], []
            for p in maps:
                run = runs.get((preset, *p.rows_cols, k, controller))
                if run is None:
                    continue
                solved = run.solved_makespans
                cells.append(p.cells)
                per_seed.append(solved)
                all_ = np.concatenate(solved)
                medians.append(float(np.median(all_)) if all_.size else math.nan)
            row: dict[str, Any] = {"preset": preset, "line": f"{name} {k} UAV(s)"}
            row["maps"] = sum(np.isfinite(medians))
            paper_slope = loglog_slope([p.cells for p in maps], [p.min_time_s for p in maps])
            row["paper_time_slope"] = paper_slope
            bound = [makespan_bound(c, k) for c in cells]
            row["lower_bound_slope"] = loglog_slope(cells, bound) if len(cells) >= 2 else math.nan
            if row["maps"] >= 2:
                slope, low, high = bootstrap_slope(cells, per_seed)
                ok = np.isfinite(medians)
                rho, rho_p = spearman_exact(np.array(cells)[ok], np.array(medians)[ok])
                # each seed's best makespan, the analogue of the paper's minimum time; seeds
                # without a solution drop out
                best = [[s.min(keepdims=True) if s.size else s for s in ss] for ss in per_seed]
                best_slope, best_low, best_high = bootstrap_slope(cells, best)
                row.update(
                    slope=slope,
                    slope_low=low,
                    slope_high=high,
                    spearman_rho=rho,
                    spearman_p=rho_p,
                    best_slope=best_slope,
                    best_slope_low=best_low,
                    best_slope_high=best_high,
                )
            growth.append(row)
    return growth


def makespan_bound(cells: int, k: int) -> int:
    from jaxswarm.analysis.metrics import makespan_lower_bound

    return makespan_lower_bound(cells, k)


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    columns: list[str] = []
    for row in rows:
        columns += [key for key in row if key not in columns]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow(
            {
                k: ("" if v is None or (isinstance(v, float) and math.isnan(v)) else v)
                for k, v in row.items()
            }
        )
    _atomic_write(path, buffer.getvalue())


def write_table3(out: str | Path, dest: str | Path | None = None) -> tuple[Path, Path]:
    """``table3.md``, ``table3.csv`` and ``table3_tests.csv`` of the sweep folder ``out``.

    They are written to ``dest`` (created if missing), by default ``out`` itself.
    """
    out = Path(out)
    rows, ctx = table3_rows(out)
    tests = _tests_global_vs_per_uav(ctx["presets"], ctx["runs"])
    growth = _growth(ctx["presets"], ctx["runs"])
    md = _table3_markdown(rows, tests, growth, ctx)
    dest = out if dest is None else Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    _atomic_write(dest / "table3.md", md)
    _write_csv(dest / "table3.csv", rows)
    _write_csv(dest / "table3_tests.csv", tests + growth)
    return dest / "table3.md", dest / "table3.csv"


def _table3_markdown(rows, tests, growth, ctx) -> str:
    lines = [
        "# Table 3 side by side",
        "",
        "Paper: one run of 30 episodes per row; its time is wall-clock compute time of the "
        "published code (not flight time). Ours: every seed is an independent run; "
        "solutions per seed are mean [95% t-CI across seeds] (min-max); makespan is simultaneous "
        "steps of a solved episode (best and median over all solved episodes of all seeds); "
        "'seeds >= paper' is the share of seeds whose solution count matches or beats the "
        "paper's count; PA = valid / total actions per seed, median across seeds; bound = "
        "ceil((cells - 1) / UAVs). Random walk: the chance baseline (jaxswarm.core.rollout), "
        "every UAV moving uniformly at random with nothing learning, on the same map, budget, "
        "seeds and episodes: its solutions per seed, mean [95% t-CI]; 'vs walk' is the "
        "two-sided Mann-Whitney U test of the learner's solutions per seed against the walk's, "
        "P(L>W) = U / n^2 the chance that a learner seed solves more (0.5: no difference), "
        "Holm-adjusted over the finished experiments of a preset.",
        "",
        f"Flight time of a makespan for the default drones: {ctx['note']}.",
        "",
    ]
    if not ctx["presets"]:
        lines += ["No finished experiments in this folder.", ""]
    head = (
        "| map | ANN | UAVs | paper solutions | paper min time | solutions/seed [95% CI] "
        "(min-max) | seeds >= paper | random walk [95% CI] | vs walk: P(L>W), p (Holm) | "
        "best / median makespan | flight time best / median | median PA | bound |"
    )
    for preset in ctx["presets"]:
        block = [r for r in rows if r["preset"] == preset]
        done = [r for r in block if r["status"] == "done"]
        sizes = sorted({(r["seeds"], r["episodes"]) for r in done})
        size = ", ".join(f"{s} seeds x {e} episodes" for s, e in sizes) or "nothing run"
        lines += [f"## Preset `{preset}` ({size})", "", head, "|" + "---|" * 13]
        for r in block:
            paper = f"{r['paper_solutions']} / {r['paper_episodes']}"
            start = f"| {r['map']} | {r['controller']} | {r['uavs']} | {paper} | "
            start += f"{r['paper_min_time']} | "
            if r["status"] != "done":
                lines.append(start + "not run |" + " |" * 6 + f" {r['lower_bound']} |")
                continue
            sol = (
                f"{r['solutions_mean']:.2f} / {r['episodes']} [{r['solutions_ci_low']:.2f}, "
                f"{r['solutions_ci_high']:.2f}] ({r['solutions_min']}-{r['solutions_max']})"
            )
            span = f"{_num(r['best_makespan'], 0)} / {_num(r['median_makespan'], 1)}"
            flight = f"{_clock(r['best_flight_s'])} / {_clock(r['median_flight_s'])}"
            share = f"{100 * r['share_seeds_ge_paper']:.0f}%"
            walk = (
                f"{r['walk_solutions_mean']:.2f} [{r['walk_solutions_ci_low']:.2f}, "
                f"{r['walk_solutions_ci_high']:.2f}]"
            )
            vs = f"{_num(r['vs_walk_effect'])}, {_p(r['vs_walk_p_holm'])}"
            lines.append(
                start + f"{sol} | {share} | {walk} | {vs} | {span} | {flight} | "
                f"{r['median_pa']:.3f} | {r['lower_bound']} |"
            )
        if done:
            sig = [r for r in done if r["vs_walk_p_holm"] < 0.05]
            more = sum(r["vs_walk_effect"] > 0.5 for r in sig)
            lines += [
                "",
                f"Against the random walk (Holm, 5%): the learner solves more episodes in {more}, "
                f"fewer in {len(sig) - more}, and no significantly different number in "
                f"{len(done) - len(sig)} of {len(done)} experiments.",
            ]
        if any(r["status"] == "done" and r["episodes"] != PAPER_EPISODES for r in block):
            lines += ["", f"Note: episodes differ from the paper's {PAPER_EPISODES}."]
        lines.append("")

    lines += [
        "## Is a global network better than one per UAV?",
        "",
        "Two-sided Mann-Whitney U test across seeds (scipy.stats.mannwhitneyu), per map and UAV "
        "count: solutions found per seed, and best makespan per seed (a seed without a solution "
        "ranks last). U is the global sample's statistic; P(G>P) = U / (n_G n_P), the chance "
        "that a global seed scores higher (fewer steps is better for makespan, so there "
        "P(G>P) < 0.5 favours global). Holm-adjusted p over the 10 pairs of a preset.",
        "",
        "| preset | map | UAVs | solutions median G / P | U | p | p (Holm) | P(G>P) | "
        "best makespan median G / P | U | p | p (Holm) | P(G>P) |",
        "|" + "---|" * 13,
    ]
    for t in tests:
        start = f"| {t['preset']} | {t['map']} | {t['uavs']} | "
        if t["status"] != "done":
            lines.append(start + "not run |" + " |" * 9)
            continue
        lines.append(
            start + f"{_num(t['solutions_median_global'], 1)} / "
            f"{_num(t['solutions_median_per_uav'], 1)} | {t['solutions_u']:.1f} | "
            f"{_p(t['solutions_p'])} | {_p(t['solutions_p_holm'])} | "
            f"{_num(t['solutions_effect'])} | {_span(t['best_median_global'])} / "
            f"{_span(t['best_median_per_uav'])} | {t['best_u']:.1f} | {_p(t['best_p'])} | "
            f"{_p(t['best_p_holm'])} | {_num(t['best_effect'])} |"
        )
    lines += ["", _verdict(tests), ""]
    lines += [
        "## How does the time to solution grow with the number of cells?",
        "",
        "Slope a of log(median makespan over solved episodes) on log(cells) across maps "
        "(time ~ cells^a), with a 95% percentile bootstrap CI (1000 resamples of seeds within "
        "each map), and Spearman's rank correlation of cells and median makespan (exact "
        "permutation p over the maps: with 4 maps it cannot go below 0.083, with 5 below "
        "0.017). a > 1: grows "
        "faster than the number of cells (the paper's claim, from its compute times: "
        "'paper slope'); the lower bound's own slope is shown for reference. The median over "
        "all solved episodes is censored by the step budget (a solved episode fits in it), "
        "which flattens the slope where solutions get rare; the best-per-seed slope fits the "
        "median over seeds of each seed's best makespan (the analogue of the paper's minimum "
        "time; seeds without a solution drop out), bootstrapped the same way.",
        "",
        "| preset | line | maps | slope a [95% CI] | Spearman rho (p) | best-per-seed slope "
        "[95% CI] | paper slope | bound slope |",
        "|" + "---|" * 8,
    ]
    for g in growth:
        if "slope" in g:
            slope = f"{_num(g['slope'])} [{_num(g['slope_low'])}, {_num(g['slope_high'])}]"
            rho = f"{_num(g['spearman_rho'])} ({_p(g['spearman_p'])})"
            best = (
                f"{_num(g['best_slope'])} [{_num(g['best_slope_low'])}, "
                f"{_num(g['best_slope_high'])}]"
            )
        else:
            slope, rho, best = "not enough maps solved", "-", "-"
        lines.append(
            f"| {g['preset']} | {g['line']} | {g['maps']} | {slope} | {rho} | {best} | "
            f"{_num(g['paper_time_slope'])} | {_num(g['lower_bound_slope'])} |"
        )
    return "\n".join(lines) + "\n"


def _p(value: float | None) -> str:
    if value is None or not math.isfinite(value):
        return "-"
    return f"{value:.2g}" if value >= 1e-3 else f"{value:.1e}"


def _span(value: float) -> str:
    return "unsolved" if not math.isfinite(value) else _num(value, 1)


def _verdict(tests: list[dict[str, Any]]) -> str:
    done = [t for t in tests if t["status"] == "done"]
    if not done:
        return "No map/UAV pair has both controllers run yet."
    parts = []
    for metric, better_high, name in (
        ("solutions", True, "solutions per seed"),
        ("best", False, "best makespan"),
    ):
        sig = [t for t in done if t.get(f"{metric}_p_holm", 1.0) < 0.05]
        wins = sum((t[f"{metric}_effect"] > 0.5) == better_high for t in sig)
        parts.append(
            f"{name}: global better in {wins}, per-UAV better in {len(sig) - wins}, no "
            f"significant difference in {len(done) - len(sig)} of {len(done)} pairs"
        )
    return "At 5% (Holm): " + "; ".join(parts) + "."


# ---------------------------------------------------------------------------------- CLI ---


def sweep_parser() -> argparse.ArgumentParser:
    p = _Parser(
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
        type=_positive_int,
        help=f"split each experiment's seeds over N devices (default: on a CPU one per core, "
        f"at most {MAX_DEFAULT_CPU_DEVICES}; on a GPU machine all GPUs)",
    )
    p.add_argument(
        "--checkpoint-s",
        type=_non_negative_float,
        default=DEFAULT_CHECKPOINT_S,
        help="checkpoint the running experiment every S seconds (default 60; 0: every chunk)",
    )
    p.add_argument(
        "--table", metavar="SWEEP_DIR", help="write table3.md/csv/_tests.csv for a sweep folder"
    )
    p.add_argument(
        "--table-out", metavar="DIR", help="with --table: write the tables here (default SWEEP_DIR)"
    )
    return p


@_guarded
def sweep_main(argv: Sequence[str] | None = None) -> int:
    """jaxswarm-sweep"""
    args = sweep_parser().parse_args(argv)
    if args.table is not None:
        if args.sweep is not None:
            raise UserError("--table SWEEP_DIR takes no sweep file")
        md, table = write_table3(args.table, args.table_out)
        print(f"wrote {md} and {table}")
        return 0
    if args.table_out is not None:
        raise UserError("--table-out DIR needs --table SWEEP_DIR")
    if args.sweep is None:
        raise UserError("give a sweep file (e.g. sweeps/paper_table2.toml) or --table SWEEP_DIR")
    for flag in ("seeds", "episodes"):
        value = getattr(args, flag)
        if value is not None and value < 1:
            raise UserError(f"--{flag} must be at least 1, got {value}")
    sweep = load_sweep(args.sweep, seeds=args.seeds, episodes=args.episodes)
    from jaxswarm.runtime.devices import claim_cpu_cores, cpu_cores

    most_seeds = max(e.cfg.seeds for e in sweep.experiments)
    claim_cpu_cores(args.devices or min(cpu_cores(), MAX_DEFAULT_CPU_DEVICES, most_seeds))
    out = Path(args.out) if args.out else Path("results") / "sweeps" / sweep.name
    if args.dry_run:
        chosen = select(sweep.experiments, args.only)
        for e in chosen:
            state = experiment_status(out, e)
            print(f"{state:4}  {e.id}  ({e.cfg.seeds} seeds x {e.cfg.episodes} episodes)")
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
    )
    md, _ = write_table3(out)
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
