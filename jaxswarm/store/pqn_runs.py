"""A pqn run folder (host): ``config.toml``, ``task.json``, ``learning_curve.csv``,
``summary.json`` and the networks it keeps; written atomically, read back for flying."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

import jax
import numpy as np
from flax import serialization

from jaxswarm.agents.pqn import pqn
from jaxswarm.pqn_config import PQNConfig
from jaxswarm.store.files import atomic_write_bytes, atomic_write_text
from jaxswarm.store.runs import config_to_toml

LEARNING_CURVE = "learning_curve.csv"
LEARNER_KEY = "algorithm"  # the first key of a config file: which learner family reads it
PARAMS = "params.msgpack"  # the networks a run keeps
LAST_PARAMS = "params-last.msgpack"  # keep = "best": the last networks as well


def curve_csv(result: Any) -> str:
    """``learning_curve.csv``: one row per seed x evaluation x eval task."""
    ev = result.metrics.eval
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["seed", "eval", "agent_steps", "task", "makespan", "finished", "coverage"])
    seeds, evals, tasks = ev.makespan.shape
    for s in range(seeds):
        for e in range(evals):
            for j in range(tasks):
                writer.writerow(
                    [
                        s,
                        e,
                        int(ev.agent_steps[s, e]),
                        result.names[j],
                        int(ev.makespan[s, e, j]),
                        int(bool(ev.finished[s, e, j])),
                        f"{float(ev.coverage[s, e, j]):.6g}",
                    ]
                )
    return buffer.getvalue()


def write_pqn_run(
    out: Path, cfg: PQNConfig, result: Any, summary: dict[str, Any], recipe: dict
) -> None:
    """The PQN run folder: config.toml, task.json, learning_curve.csv, summary.json and
    params.msgpack (every seed's kept network, ``result.networks``, stacked on a leading axis;
    with ``keep = "best"`` also the last ones, ``LAST_PARAMS``)."""
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "config.toml", config_to_toml(cfg, {LEARNER_KEY: "pqn"}))
    atomic_write_text(out / "task.json", json.dumps(recipe, indent=2) + "\n")
    atomic_write_text(out / LEARNING_CURVE, curve_csv(result))
    text = json.dumps(finite_or_none(summary), indent=2, allow_nan=False)
    atomic_write_text(out / "summary.json", text + "\n")
    atomic_write_bytes(out / PARAMS, serialization.to_bytes(result.networks))
    if result.kept is not None:  # keep = "best": the last networks too (jaxswarm-fly --last)
        atomic_write_bytes(out / LAST_PARAMS, serialization.to_bytes(result.state.params))


def load_pqn_params(run_dir: Path, cfg: PQNConfig, file: str = PARAMS) -> dict:
    """A pqn run folder's ``params.msgpack`` (or ``file``): every seed's network, stacked on a
    leading axis. Raises ``ValueError`` (one line) when it is missing or not of this config's
    network."""
    path = Path(run_dir) / file
    if not path.is_file():
        if file == LAST_PARAMS:
            raise ValueError(f'{run_dir} has no {file}: only a keep = "best" run keeps both')
        raise ValueError(f"{run_dir} has no {file}: not a finished pqn run folder")
    keys = jax.random.split(jax.random.key(0), cfg.seeds)
    init = jax.vmap(pqn.make_stages(cfg)[0])
    template = jax.eval_shape(init, keys).train.params
    template = jax.tree.map(lambda leaf: np.zeros(leaf.shape, leaf.dtype), template)
    try:
        return serialization.from_bytes(template, path.read_bytes())
    except Exception as error:  # msgpack and flax raise several kinds for a wrong file
        first = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise ValueError(f"{path} does not hold this run's networks ({first})") from None


def finite_or_none(value: Any) -> Any:
    """JSON-ready: numpy scalars as Python numbers, inf / NaN as null (an unfinished makespan)."""
    if isinstance(value, dict):
        return {k: finite_or_none(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite_or_none(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value
