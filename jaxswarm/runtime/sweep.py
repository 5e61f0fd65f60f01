"""Resumable seed sweeps (host only): sweep files, experiments, and playing them.

A sweep file (TOML, see ``sweeps/README.md``) names presets and groups of axes; every experiment
(preset x one point of a group's product) runs all its seeds as one vmapped, jitted call and is
written atomically to ``<out>/<experiment-id>/`` (a ``jaxswarm-train`` run folder plus
``experiment.json`` holding the hash of its resolved config). A rerun skips finished experiments
with the same hash and refuses to mix a different config into an existing folder.
"""

from __future__ import annotations

import csv
import fnmatch
import hashlib
import io
import json
import os
import shutil
import sys
import time
import tomllib
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import jax
from tqdm import tqdm

from jaxswarm import __version__
from jaxswarm.config import (
    KEYS,
    PRESETS_DIR,
    ConfigError,
    moved_preset,
    preset_names,
    read_toml,
)
from jaxswarm.geo.field import parse_map
from jaxswarm.pqn_config import KEYS as PQN_KEYS
from jaxswarm.runtime.devices import cpu_signature
from jaxswarm.runtime.families import Config, family_of, load_preset
from jaxswarm.runtime.training import Checkpointing, RunnerCache
from jaxswarm.store.files import atomic_write_text
from jaxswarm.store.pqn_runs import LAST_PARAMS, LEARNER_KEY, PARAMS
from jaxswarm.store.runs import EXPERIMENT_FILE

HASH_OF = "sha256 of the canonical JSON of {config, seeds, version}"


def _shown(path: Path | str) -> str:
    """A path as recorded in results: a shipped preset as ``jaxswarm/presets/<name>.toml``, any
    other file relative to the working folder when inside it (so a committed sweep names no
    machine's absolute path)."""
    path = Path(path).resolve()
    if path.parent == PRESETS_DIR.resolve():
        return f"jaxswarm/presets/{path.name}"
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
    cfg: Config

    @property
    def controller(self) -> str:
        """The paper's global / per-uav; ``shared`` for the pqn learner (one network, own views)."""
        return family_of(self.cfg).controller(self.cfg)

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
            "controller": self.controller,
            "seeds": c.seeds,
            "episodes": getattr(c, "episodes", None),
            "agent_steps": getattr(c, "total_agent_steps", None),
            "hash": self.hash,
        }


@dataclass(frozen=True)
class Sweep:
    name: str
    path: Path
    presets: tuple[str, ...]
    experiments: tuple[Experiment, ...]


def config_hash(cfg: Config) -> str:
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
    """The config file of a sweep file's preset entry (``where``: the sweep file).

    A name is looked up in ``configs/`` beside the sweep file's folder, then in ``./configs``
    (a project's own presets), then among the shipped ones (``jaxswarm/presets/``). A path (it
    ends in ``.toml`` or has a ``/``) is relative to the sweep file's folder or the working
    folder; a ``configs/<name>.toml`` that does not exist is the shipped preset ``name`` (the
    committed sweep records name the presets so)."""
    if name.endswith(".toml") or "/" in name or os.sep in name:
        for base in (where.parent, Path.cwd()):
            path = (base / name).resolve()
            if path.is_file():
                return path
        moved = moved_preset(name)
        if moved is not None:
            return moved.resolve()
        raise SweepError(f"{where}: presets: config file {name!r} does not exist")
    roots = [where.resolve().parent.parent / "configs", Path.cwd() / "configs", PRESETS_DIR]
    for root in roots:
        path = root / f"{name}.toml"
        if path.is_file():
            return path.resolve()
    raise SweepError(
        f"{where}: presets: unknown preset {name!r}; name one of {', '.join(preset_names())} "
        "(or a file in configs/ beside the sweep's folder), or give a path ending in .toml"
    )


def _axis(where: str, key: str, value: Any) -> list[Any]:
    values = value if isinstance(value, list) else [value]
    if not values:
        raise SweepError(f"{where}: axis {key!r} is empty; give at least one value")
    return values


def _map_values(where: str, value: Any) -> dict[str, Any]:
    try:
        rows, cols = parse_map(value)
    except ValueError as error:
        raise SweepError(f"{where}: map: {error}") from None
    if rows * cols == 1:
        raise SweepError(f"{where}: map {value}: the only cell is the start: nothing to cover")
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
    name, count, presets, groups = _sweep_top(path, data, seeds)
    fixed = _sweep_overrides(path, data)
    fixed_last = {} if episodes is None else {"episodes": episodes}
    preset_cfgs = _sweep_presets(path, presets)

    experiments: list[Experiment] = []
    seen: dict[Config, str] = {}
    ids: set[str] = set()
    for index, group in enumerate(groups):
        label = group.get("label")
        where = f"{path}: group {index + 1}" + (f" ({label})" if label else "")
        _check_group(where, group, fixed)
        for values, parts in _points(where, group):
            for preset, (file, base) in preset_cfgs.items():
                try:
                    cfg = _resolve(base, {**fixed, **values, **fixed_last}).replace(seeds=count)
                except ConfigError as error:
                    raise SweepError(f"{where}: {error}") from None
                controller = family_of(cfg).controller(cfg)
                eid = _experiment_id(preset, cfg, controller, parts)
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
                    Experiment(eid, preset, _shown(file), label or controller, index, cfg)
                )
    return Sweep(name, path, tuple(preset_cfgs), tuple(experiments))


def _sweep_top(
    path: Path, data: dict[str, Any], seeds: int | None
) -> tuple[str, int, list[str], list[dict[str, Any]]]:
    """(name, seeds, presets, groups) of a sweep file, checked; ``seeds`` overrides the file's."""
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
    return name, count, presets, groups


def _sweep_overrides(path: Path, data: dict[str, Any]) -> dict[str, Any]:
    """The file's ``[overrides]`` as config values (a ``map`` becomes rows and cols)."""
    overrides = data.get("overrides", {})
    if not isinstance(overrides, dict):
        raise SweepError(f"{path}: overrides must be a table of config keys")
    bad = sorted(set(overrides) - KEYS - PQN_KEYS - _AXIS_EXTRA)
    if bad or set(overrides) & {"seeds"}:
        extra = "; seeds is a top-level key" if "seeds" in overrides else ""
        names = ", ".join(bad or ["seeds"])
        raise SweepError(f"{path}: overrides: unknown config key(s) {names}{extra}")
    fixed = dict(overrides)
    if "map" in fixed:
        fixed.update(_map_values(f"{path}: overrides", fixed.pop("map")))
    return fixed


def _sweep_presets(path: Path, presets: list[str]) -> OrderedDict[str, tuple[Path, Config]]:
    """Short preset name -> (its file, its config), in the file's order."""
    preset_cfgs: OrderedDict[str, tuple[Path, Config]] = OrderedDict()
    for preset in presets:
        file = resolve_preset(preset, path)
        short = Path(preset).stem if file.name != f"{preset}.toml" else preset
        if short in preset_cfgs:
            raise SweepError(f"{path}: presets: {short!r} is named twice")
        try:
            preset_cfgs[short] = (file, load_preset(file))
        except ConfigError as error:
            raise SweepError(f"{path}: preset {preset!r}: {error}") from None
    return preset_cfgs


def _check_group(where: str, group: dict[str, Any], fixed: dict[str, Any]) -> None:
    label = group.get("label")
    if label is not None and (not isinstance(label, str) or not label.strip()):
        raise SweepError(f"{where}: label must be a non-empty string, got {label!r}")
    bad = sorted(set(group) - KEYS - PQN_KEYS - _AXIS_EXTRA - {"label"})
    if bad:
        raise SweepError(f"{where}: unknown key(s) {', '.join(bad)}")
    misplaced = sorted(set(group) & _NOT_AXES)
    if misplaced:
        raise SweepError(
            f"{where}: {', '.join(misplaced)} cannot be an axis (use map; seeds is top-level)"
        )
    if "map" not in group and not {"rows", "cols"} & set(fixed):
        raise SweepError(f'{where}: needs a map axis, e.g. map = ["5x5"]')


def _experiment_id(preset: str, cfg: Config, controller: str, parts: list[str]) -> str:
    """``preset-RxC-Kuav-controller[-axis parts]``, safe as a folder name."""
    eid = "-".join([preset, f"{cfg.rows}x{cfg.cols}", f"{cfg.num_uavs}uav", controller] + parts)
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in eid)


def _resolve(base: Config, values: dict[str, Any]) -> Config:
    """A preset with an experiment's values; a key of the other learner family is an error."""
    return family_of(base).resolve(base, values)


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
    if stored != experiment.hash and not _same_but_newer_keys(folder, experiment):
        raise SweepError(
            f"{folder} holds results of a different config (hash {stored[:12]} != "
            f"{experiment.hash[:12]}); pass a new --out or delete that folder"
        )
    return "done"


# Config keys added after sweep experiments were committed, with the behaviour a config without
# the key had. A run whose config.toml lacks one of them is this config's run only if the key
# has that value now: comparing with today's default instead would accept old runs as new ones
# as soon as a default changes.
ADDED_KEYS: dict[str, Any] = {
    "forward": "folded",  # TrainConfig: the XLA fit
    "holes_as_visited": False,  # TrainConfig: holes start unvisited
    "stop_at_coverage": False,  # TrainConfig: a covering step plays every UAV
    "decisions": "simultaneous",  # PQNConfig: the UAVs decide at once
    "pooled": "mean",  # PQNConfig: the pooled map without max(unvisited)
    "guide": "none",  # PQNConfig: no frontier guide
    "guide_prior": 0.0,  # PQNConfig: no action prior
    "mixer": "none",  # PQNConfig: one TD stream per UAV
    "keep": "last",  # PQNConfig: the last networks
}


def _same_but_newer_keys(folder: Path, experiment: Experiment) -> bool:
    """True when the folder's run differs from ``experiment`` only by config keys added to the
    package since, at the value that meant the old behaviour: every key its ``config.toml``
    holds (or ``experiment.json``'s ``requested`` value of it, such as forward "auto" where
    config.toml says what ran) has the same value now, every key it lacks is None now
    (``config_to_toml`` leaves out None values) or is in ``ADDED_KEYS`` at its value there, and
    it was made by the same jaxswarm version. A key removed since (``pqn_config.REMOVED_KEYS``)
    counts as absent where it holds the one value the learner kept. Such a run is what this
    config would compute, so a new or removed config field does not invalidate the finished
    experiments of a sweep."""
    try:
        meta = json.loads((folder / EXPERIMENT_FILE).read_text())
        stored = tomllib.loads((folder / "config.toml").read_text())
    except (OSError, ValueError):
        return False
    if meta.get("jaxswarm_version") != __version__:
        return False
    stored.pop(LEARNER_KEY, None)
    stored.update(meta.get("requested", {}))  # what was asked where the run resolved it
    stored = family_of(experiment.cfg).current_keys(stored)  # keys removed since
    now = experiment.cfg.to_dict()
    if set(stored) - set(now):
        return False  # a key that no longer exists
    for key, value in now.items():
        if key in stored:
            if stored[key] != (list(value) if isinstance(value, tuple) else value):
                return False
        elif value is not None and (key not in ADDED_KEYS or value != ADDED_KEYS[key]):
            return False
    return True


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


PARTIAL_PREFIX = ".partial-"  # an experiment's checkpoints while it runs (never a result)
DEFAULT_CHECKPOINT_S = 60.0


def work_bound(cfg: Config) -> float:
    """Relative cost bound of an experiment, for the ETA: seeds x episodes x budgeted agent-steps
    x cells (an update's cost grows with the input size); pqn: seeds x agent-steps x cells."""
    return family_of(cfg).work(cfg)


def run_sweep(
    sweep: Sweep,
    out: Path,
    *,
    only: str | None = None,
    progress: bool = True,
    keep_params: bool = False,
    checkpoint_s: float = DEFAULT_CHECKPOINT_S,
    devices: int | None = None,
    seed_block: int | Literal["auto"] | None = None,
    log: Callable[[str], None] = print,
) -> dict[str, int]:
    """Run the selected experiments not yet in ``out``; returns counts of ran / skipped.

    ``seed_block`` as in ``run_training``: None (the platform's default, 1 on a CPU) keeps the
    rounding of rows run on other machines comparable; ``"auto"`` calibrates it here.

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
    bar = _sweep_bar(todo) if progress and todo else None
    cache = RunnerCache()
    say = log if bar is None else (lambda line: bar.write(line, file=sys.stdout))
    for number, experiment in enumerate(todo, 1):
        c = experiment.cfg
        family = family_of(c)
        unit, total = family.unit, family.total(c)
        doing = f"{number - 1}/{len(todo)} done; {experiment.id}: {unit}"

        def show(done: int, doing: str = doing, total: int = total) -> None:
            if bar is not None:
                bar.set_description_str(f"{doing} {done}/{total}")

        show(0)
        summary, meta = run_experiment(
            experiment,
            sweep.name,
            out,
            cache,
            devices,
            checkpoint_s,
            keep_params,
            show,
            say,
            seed_block=seed_block,
        )
        line = (
            f"[{number}/{len(todo)}] {experiment.id}: {c.seeds} seeds x "
            f"{family.headline(c, summary)}, "
            f"{meta['wall_s']:.1f} s (compile {meta['compile_s']:.1f} s)"
        )
        if bar is not None:
            bar.update(work_bound(experiment.cfg))
            bar.set_description_str(f"{number}/{len(todo)} done")
        say(line)
    if bar is not None:
        bar.close()
    write_sweep_table(sweep, out)
    return {"ran": len(todo), "skipped": skipped, "compilations": cache.compilations}


def _sweep_bar(todo: list[Experiment]) -> tqdm:
    """A progress bar on stderr over the work bounds of the experiments ``todo``."""
    return tqdm(
        total=sum(work_bound(e.cfg) for e in todo),
        file=sys.stderr,
        bar_format="sweep {percentage:3.0f}%|{bar}| {desc} [{elapsed}<{remaining}]",
    )


def run_experiment(
    experiment: Experiment,
    sweep_name: str,
    out: Path,
    cache: RunnerCache,
    devices: int | None,
    checkpoint_s: float,
    keep_params: bool,
    show: Callable[[int], None],
    log: Callable[[str], None],
    seed_block: int | Literal["auto"] | None = None,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Train one experiment (resuming its scratch checkpoints in ``out/.partial-<id>``) and move
    its run folder into ``out/<id>`` atomically. Returns its summary and ``experiment.json``."""
    t0 = time.perf_counter()
    partial = out / f"{PARTIAL_PREFIX}{experiment.id}"
    checkpointing = Checkpointing(
        partial, every_s=checkpoint_s, resume="if_matching", at_end=False, label=experiment.id
    )
    cfg = experiment.cfg
    trained = family_of(cfg).train(cfg, checkpointing, show, log, cache, devices, seed_block)
    tmp = out / f".tmp-{experiment.id}.{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    trained.write(tmp)
    meta = _commit(tmp, out, experiment, sweep_name, keep_params, t0, trained.result)
    shutil.rmtree(partial, ignore_errors=True)  # after the result is in place, never before
    return trained.summary, meta


def _commit(
    tmp: Path,
    out: Path,
    experiment: Experiment,
    sweep_name: str,
    keep_params: bool,
    t0: float,
    result: Any,
) -> dict[str, Any]:
    """Write ``experiment.json`` into the finished run folder ``tmp`` and move it to
    ``out/<id>`` (atomic: the folder is whole or absent). Returns the meta."""
    if not keep_params:
        for name in (PARAMS, LAST_PARAMS):  # the paper learner's runs write only the first
            (tmp / name).unlink(missing_ok=True)
    ran = getattr(result, "cfg", None)  # the config as run (forward "auto" made concrete)
    ran = {} if ran is None else ran.to_dict()
    meta = {
        **experiment.meta(),
        # the keys config.toml records otherwise than the hashed config asked (forward: "auto")
        "requested": {k: v for k, v in experiment.cfg.to_dict().items() if ran.get(k, v) != v},
        "hash_of": HASH_OF,
        "jaxswarm_version": __version__,
        # a row's last bits follow the CPU's vector extension (docs/cluster.md): say which
        "machine": f"{cpu_signature()} | jax {jax.__version__}",
        "sweep": sweep_name,
        "wall_s": time.perf_counter() - t0,
        "compile_s": result.compile_s,
        "run_s": result.run_s,
        "resumed_from_chunk": getattr(result, "resumed_from_chunk", None),
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    atomic_write_text(tmp / EXPERIMENT_FILE, json.dumps(meta, indent=2) + "\n")
    os.replace(tmp, out / experiment.id)
    return meta


def write_plan(sweep: Sweep, out: Path) -> None:
    """``plan.json``: every experiment of the sweep file, so partial sweeps know what is missing."""
    plan = {
        "name": sweep.name,
        "sweep_file": str(sweep.path),
        "presets": list(sweep.presets),
        "experiments": [e.meta() for e in sweep.experiments],
    }
    atomic_write_text(out / "plan.json", json.dumps(plan, indent=2) + "\n")


def _flat(summary: dict[str, Any]) -> dict[str, Any]:
    """A summary's scalars, and a pair ``[low, high]`` as ``KEY_low`` and ``KEY_high``."""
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
                row.update(
                    {
                        "status": "done",
                        **_flat(family_of(e.cfg).sweep_row(summary)),
                        "wall_s": meta.get("wall_s"),
                    }
                )
        except (OSError, ValueError):
            pass
        rows.append(row)
    atomic_write_text(out / "sweep.json", json.dumps({"name": sweep.name, "rows": rows}, indent=2))
    columns: list[str] = []
    for row in rows:
        columns += [key for key in row if key not in columns]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    writer.writerows({k: ("" if v is None else v) for k, v in row.items()} for row in rows)
    atomic_write_text(out / "sweep.csv", buffer.getvalue())
    return rows
