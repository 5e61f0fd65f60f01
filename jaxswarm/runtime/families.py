"""The learner families a sweep or a command looks up (host only): one record per learner.

A family names its config class and how to load one, how a sweep resolves its axes into it,
how one experiment trains and writes its run folder, and how its progress, cost and summary
read. ``runtime.sweep`` and ``jaxswarm-train`` look the family up here (``family_of``,
``FAMILIES``) instead of branching on the learner, so one code path runs either.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from jaxswarm.config import ConfigError, TrainConfig, config_from_dict, load_config, read_toml
from jaxswarm.evaluate.coverage import judge_run
from jaxswarm.pqn_config import REMOVED_KEYS, PQNConfig, pqn_config_from_dict
from jaxswarm.runtime.pqn_training import pqn_summary, run_pqn
from jaxswarm.runtime.summary import summarise_run
from jaxswarm.runtime.tasks import square_task
from jaxswarm.runtime.training import Checkpointing, RunnerCache, run_training
from jaxswarm.store.pqn_runs import LEARNER_KEY, write_pqn_run
from jaxswarm.store.runs import write_run

Config = TrainConfig | PQNConfig
SeedBlock = int | Literal["auto"] | None


@dataclass(frozen=True)
class Trained:
    """One experiment trained: its ``summary.json``, the runner's result (``compile_s``,
    ``run_s``, ...) and ``write(folder)``, which writes its run folder."""

    summary: dict[str, Any]
    result: Any
    write: Callable[[Path], None]


# train(cfg, checkpointing, show(units done), log, cache, devices, seed_block) -> Trained
Train = Callable[
    [Any, Checkpointing, Callable[[int], None], Callable[[str], None], RunnerCache, Any, Any],
    Trained,
]


@dataclass(frozen=True)
class Family:
    """A learner family as the sweep and the commands see it (module docstring)."""

    name: str  # the ``algorithm`` key of its config files
    config: type
    load: Callable[[Path], Any]  # a preset file -> its config
    resolve: Callable[[Any, dict[str, Any]], Any]  # a preset with a sweep point's values
    controller: Callable[[Any], str]  # an experiment's controller column
    length: Callable[[Any], str]  # how long one seed trains, in the family's words
    unit: str  # what a sweep's progress counts
    total: Callable[[Any], int]  # units of one experiment
    work: Callable[[Any], float]  # relative cost bound of one experiment (the ETA)
    train: Train
    headline: Callable[[Any, dict[str, Any]], str]  # the sweep log's result of an experiment
    sweep_row: Callable[[dict[str, Any]], dict[str, Any]]  # summary.json -> a sweep.csv row
    # a stored config.toml's keys as today's config would hold them (keys removed since)
    current_keys: Callable[[dict[str, Any]], dict[str, Any]]
    judged_greedily: bool  # its summary holds greedy rows: a sweep writes coverage.md/csv


# ---------------------------------------------------------------------- the paper's learner ---


def _train_paper(
    cfg: TrainConfig,
    checkpointing: Checkpointing,
    show: Callable[[int], None],
    log: Callable[[str], None],
    cache: RunnerCache,
    devices: int | None,
    seed_block: SeedBlock,
) -> Trained:
    task = square_task(cfg)
    result = run_training(
        cfg,
        task,
        devices=devices,
        seed_block=seed_block,
        checkpointing=checkpointing,
        on_chunk=lambda loop: show(int(loop.per_seed(lambda seed: seed.episode).sum())),
        cache=cache,
        log=log,
    )
    state, ran = result.state, result.cfg  # config.toml records the forward that ran
    summary = summarise_run(ran, task, state, result.compile_s, result.run_s, result.executed_steps)
    summary.update(seed_block=result.seed_block, devices=result.devices)
    return Trained(summary, result, lambda folder: write_run(folder, ran, task, state, summary))


def _paper_length(c: TrainConfig) -> str:
    return f"{c.episodes} episodes"


def _paper_headline(c: TrainConfig, summary: dict[str, Any]) -> str:
    best = summary["best_makespan"]
    return (
        f"{_paper_length(c)}, solutions/seed {summary['solutions_per_seed_mean']:.2f}, "
        f"best makespan {'-' if best is None else best}"
    )


PAPER = Family(
    name="paper",
    config=TrainConfig,
    load=load_config,
    resolve=lambda base, values: config_from_dict(values, base),
    controller=lambda cfg: cfg.controller,
    length=_paper_length,
    unit="seed-episodes",
    total=lambda c: c.seeds * c.episodes,
    work=lambda c: float(c.seeds * c.episodes * c.step_budget * c.num_uavs * c.rows * c.cols),
    train=_train_paper,
    headline=_paper_headline,
    sweep_row=lambda summary: summary,
    current_keys=lambda stored: stored,
    judged_greedily=False,
)


# ------------------------------------------------------------------- the pqn learner ---


def _load_pqn(file: Path) -> PQNConfig:
    data = read_toml(file, "config")
    return pqn_config_from_dict({k: v for k, v in data.items() if k != LEARNER_KEY})


def _resolve_pqn(base: PQNConfig, values: dict[str, Any]) -> PQNConfig:
    values = {"task": "fixed", **values} if "rows" in values else values
    episodes = values.pop("episodes", None)
    if episodes is not None:
        raise ConfigError("episodes: the pqn learner counts total_agent_steps")
    return pqn_config_from_dict(values, base)


def _train_pqn(
    cfg: PQNConfig,
    checkpointing: Checkpointing,
    show: Callable[[int], None],
    log: Callable[[str], None],
    cache: RunnerCache,
    devices: int | None,
    seed_block: SeedBlock,
) -> Trained:
    """All the seeds at once (one vmap, the runner's default layout), one jitted call per
    evaluation block, judged greedily beside the baselines."""
    del devices, seed_block  # a pqn run's bits follow its seeds per device: keep the default
    cache.compilations += 1  # one jitted call per pqn experiment
    t0 = time.perf_counter()

    def on_chunk(loop) -> None:
        show(int(loop.per_seed(lambda seed: seed.blocks).min()))

    result = run_pqn(cfg, on_chunk=on_chunk, checkpointing=checkpointing, log=log)
    rows = judge_run(cfg, result.metrics.eval, result.names, result.kept_eval)
    summary = pqn_summary(cfg, result, rows, time.perf_counter() - t0)
    recipe = {"kind": "pqn", "tasks": result.names}
    return Trained(
        summary, result, lambda folder: write_pqn_run(folder, cfg, result, summary, recipe)
    )


def _pqn_length(c: PQNConfig) -> str:
    return f"{c.total_agent_steps:,} agent-steps"


def _pqn_headline(c: PQNConfig, summary: dict[str, Any]) -> str:
    row = summary["rows"][0]
    median = "unfinished" if row["greedy_median"] is None else f"{row['greedy_median']:.0f}"
    return (
        f"{_pqn_length(c)}, greedy median makespan {median} (bound "
        f"{row['bound']}), {row['finished_share']:.0%} finished"
    )


def _pqn_sweep_row(summary: dict[str, Any]) -> dict[str, Any]:
    if summary.get("rows"):
        return {**summary, **summary["rows"][0]}  # a fixed map: its one eval task
    return summary


def _pqn_current_keys(stored: dict[str, Any]) -> dict[str, Any]:
    """A removed switch at the value the learner kept counts as absent."""
    stored = dict(stored)
    for key, value in REMOVED_KEYS.items():
        if key in stored and stored[key] == value:
            del stored[key]
    if stored.get("guide_prior_moves") == "flagged" and not stored.get("guide_prior"):
        del stored["guide_prior_moves"]  # no prior: the moves it would raise do not matter
    return stored


PQN = Family(
    name="pqn",
    config=PQNConfig,
    load=_load_pqn,
    resolve=_resolve_pqn,
    controller=lambda cfg: "shared",  # one network, each UAV its own view
    length=_pqn_length,
    unit="evaluations",
    total=lambda c: c.num_evals,
    work=lambda c: float(c.seeds * c.total_agent_steps * c.rows * c.cols),
    train=_train_pqn,
    headline=_pqn_headline,
    sweep_row=_pqn_sweep_row,
    current_keys=_pqn_current_keys,
    judged_greedily=True,
)

FAMILIES: dict[str, Family] = {family.name: family for family in (PAPER, PQN)}


def family_of(cfg: Config) -> Family:
    """The family whose config class ``cfg`` is."""
    for family in FAMILIES.values():
        if isinstance(cfg, family.config):
            return family
    raise TypeError(f"{type(cfg).__name__} is the config of no learner family")


def load_preset(file: Path) -> Config:
    """A preset file of either learner family (its ``algorithm`` key: paper, the default, or
    pqn; an unknown one is the paper's loader's error)."""
    name = read_toml(file, "config").get(LEARNER_KEY)
    return FAMILIES.get(name, PAPER).load(file)
