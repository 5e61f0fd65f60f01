"""Run folders (host only): the one writer and the one reader of what a training leaves behind.

A run folder (``jaxswarm-train`` or one sweep experiment) holds ``config.toml`` (the resolved
config), ``task.json`` (how the grid was built), ``metrics.csv`` (one row per seed x episode),
``summary.json`` (statistics across seeds), ``paths.npz`` (each seed's best episode and the
coverage curves), ``params.msgpack`` (the trained networks) and, in a sweep, ``experiment.json``.
Every file is written atomically.
"""

from __future__ import annotations

import csv
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from jaxswarm.config import RESOLVED_HEADER, TrainConfig, load_config
from jaxswarm.store.files import atomic_write, atomic_write_bytes, atomic_write_text

EXPERIMENT_FILE = "experiment.json"  # a sweep experiment's identity (its config hash)
RUN_FILES = ("config.toml", "metrics.csv", "summary.json", "paths.npz")


class RunFolderError(ValueError):
    """A folder that is not a (complete) run folder; the message names the folder and file."""


# ------------------------------------------------------------------------------- writing ---


def default_run_folder(cfg: TrainConfig) -> Path:
    """``results/runs/<time>-<map>-<k>uav-<controller>``."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    name = f"{stamp}-{cfg.rows}x{cfg.cols}-{cfg.num_uavs}uav-{cfg.controller}"
    return Path("results") / "runs" / name


def config_to_toml(cfg: Any, first: dict[str, str] | None = None) -> str:
    """A resolved config (any dataclass with ``to_dict``) as flat TOML, ``first`` keys on top
    (e.g. the pqn learner's ``algorithm``); None values are left out (their default)."""
    lines = [f"{RESOLVED_HEADER} (reuse with --config)"]
    for key, value in {**(first or {}), **cfg.to_dict()}.items():
        if value is None:
            continue
        if isinstance(value, bool):
            text = "true" if value else "false"
        elif isinstance(value, str):
            text = json.dumps(value)
        elif isinstance(value, (tuple, list)):
            text = "[" + ", ".join(map(repr, value)) + "]"
        else:
            text = repr(value)
        lines.append(f"{key} = {text}")
    return "\n".join(lines) + "\n"


def write_run(out: Path, cfg: TrainConfig, task: Any, state, summary: dict) -> list[Path]:
    """The run folder: config, per seed x episode metrics, summary, best paths, parameters."""
    out.mkdir(parents=True, exist_ok=True)
    m = {name: np.asarray(value) for name, value in vars(state.metrics).items()}
    written = [
        atomic_write_text(out / "config.toml", config_to_toml(cfg)),
        atomic_write_text(out / "task.json", json.dumps(task.recipe, indent=2) + "\n"),
        atomic_write_text(out / "metrics.csv", metrics_csv(m)),
        write_summary(out, summary),
    ]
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

    written.append(atomic_write(out / "paths.npz", paths))
    # flax only here: reading a run folder (analysis) needs no JAX, writing one serialises nets
    from flax import serialization

    written.append(atomic_write_bytes(out / "params.msgpack", serialization.to_bytes(state.net)))
    return written


def write_summary(out: Path, summary: dict[str, Any]) -> Path:
    return atomic_write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")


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


def best_paths(state) -> tuple[int, np.ndarray]:
    """The best seed's best episode as ``(num_uavs, steps + 1, 2)`` cells (row, col)."""
    score = np.asarray(state.best_score)
    seed = int(np.argmax(score))
    episode = int(np.asarray(state.best_episode)[seed])
    steps = int(np.asarray(state.metrics.steps)[seed, episode])
    path = np.asarray(state.best_path)[seed, : steps + 1]  # (T + 1, k, 2)
    return seed, np.swapaxes(path, 0, 1)


# ------------------------------------------------------------------------------- reading ---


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
    """metrics.csv (see ``metrics_csv``) -> arrays (S, E); per-UAV columns -> (S, E, k)."""
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        records = list(reader)
        names = reader.fieldnames or []
    if not records:
        raise RunFolderError(f"{path}: no rows")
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
    for name in RUN_FILES:
        if not (path / name).is_file():
            raise RunFolderError(f"{path} is not a run folder: {name} is missing")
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
