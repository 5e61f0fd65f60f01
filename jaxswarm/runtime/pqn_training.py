"""The PQN learner's run path (host only): train S seeds, judge them greedily beside the
baselines, write the run folder, fly a field.

``run_pqn`` jits ``vmap`` of ``core.pqn.make_stages(cfg)`` over the seeds and plays one
evaluation block per call (checkpoints and resumes between calls); the greedy evaluations that
the training makes between blocks of updates reach the host live (``on_eval``) for the progress
bar and leave each call as a metrics pytree. ``judge_run`` sets the last evaluation of every
eval task beside the lower bound, the classic planner and the random walk on the same task.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

from jaxswarm.core import env, pqn
from jaxswarm.pqn_config import PQNConfig
from jaxswarm.runtime import checkpoint as ckpt
from jaxswarm.runtime.files import atomic_write_bytes, atomic_write_text
from jaxswarm.runtime.runs import config_to_toml
from jaxswarm.runtime.training import Checkpointing, ResumeError

LEARNING_CURVE = "learning_curve.csv"
LEARNER_KEY = "algorithm"  # the first key of a config file: which learner family reads it


@dataclass(frozen=True)
class PQNResult:
    """All seeds' final state and metrics (host arrays with a leading (seeds,) axis)."""

    state: pqn.TrainState
    metrics: pqn.Metrics  # eval leaves (S, num_evals, tasks); train leaves (S, evals, updates)
    names: list[str]  # the eval tasks
    compile_s: float
    run_s: float  # includes the sessions before a resume
    resumed_from_chunk: int | None = None  # the evaluation block a resume started at
    kept: pqn.KeptNet | None = None  # keep = "best": each seed's best-evaluated network

    @property
    def agent_steps(self) -> int:
        return int(np.asarray(self.state.agent_steps).sum())

    @property
    def networks(self) -> dict:
        """The networks the run keeps (leaves with a leading seed axis): the last ones, or with
        ``keep = "best"`` each seed's best-evaluated one."""
        return self.state.params if self.kept is None else self.kept.params

    @property
    def kept_eval(self) -> np.ndarray:
        """(S,) int: per seed, the evaluation whose network the run keeps."""
        if self.kept is None:
            seeds, evals = self.metrics.eval.makespan.shape[:2]
            return np.full(seeds, evals - 1)
        return np.asarray(self.kept.eval)


class EvalCollector:
    """Gathers the per-seed greedy evaluations that ``jax.debug.callback`` reports one seed at a
    time (in any order) and calls ``on_complete(index, makespans (S, n), finished (S, n),
    agent_steps)`` once every seed has reported evaluation ``index``."""

    def __init__(self, seeds: int, on_complete: Callable[..., None]):
        self.seeds, self.on_complete = seeds, on_complete
        self.parts: dict[int, list[tuple]] = {}
        self.lock = threading.Lock()

    def __call__(self, index, agent_steps, makespan, finished) -> None:
        with self.lock:
            got = self.parts.setdefault(int(index), [])
            got.append((int(agent_steps), np.asarray(makespan), np.asarray(finished)))
            if len(got) < self.seeds:
                return
            del self.parts[int(index)]
        steps = max(g[0] for g in got)
        self.on_complete(
            int(index), np.stack([g[1] for g in got]), np.stack([g[2] for g in got]), steps
        )


CHECKPOINT_FILE = "pqn-checkpoint.msgpack"
PARAMS = "params.msgpack"  # the networks a run keeps
LAST_PARAMS = "params-last.msgpack"  # keep = "best": the last networks as well


def run_pqn(
    cfg: PQNConfig,
    on_eval: Callable[..., None] | None = None,
    checkpointing: Checkpointing | None = None,
    log: Callable[[str], None] = print,
) -> PQNResult:
    """Train ``cfg.seeds`` seeds at once (keys ``split(key(cfg.seed), seeds)``).

    One jitted call per evaluation block (``core.pqn.make_stages``), so a run with checkpoints,
    resumed or not, gives the numbers of one without, bit for bit. (``jit(vmap(make_train))``,
    one call for the whole run, is another XLA program: the same to float32 rounding.) With
    ``checkpointing`` the seeds' state plus the metrics so far are saved to
    ``folder/pqn-checkpoint.msgpack`` every
    ``every_chunks`` blocks or ``every_s`` seconds (and at the end if ``at_end``). ``resume``:
    ``"required"`` continues a checkpoint of this config or raises ``ResumeError``;
    ``"if_matching"`` continues a matching one and starts afresh otherwise; ``"never"``
    starts afresh. ``result.resumed_from_chunk``: the block a resume started at, else None.
    """
    names, _ = pqn.eval_tasks(cfg)
    hook = None if on_eval is None else EvalCollector(cfg.seeds, on_eval)
    keys = jax.random.split(jax.random.key(cfg.seed), cfg.seeds)
    return _run_in_blocks(cfg, hook, keys, names, checkpointing, log)


def _run_in_blocks(cfg, hook, keys, names, checkpointing: Checkpointing | None, log) -> PQNResult:
    init, run = pqn.make_stages(cfg, on_eval=hook)
    init_all = jax.jit(jax.vmap(init))
    run_all = jax.jit(jax.vmap(run, in_axes=(0, None)))
    t0 = time.perf_counter()
    runner = init_all(keys)
    one = jnp.zeros((1,), jnp.int32)
    compiled = run_all.lower(runner, one).compile()
    compile_s = time.perf_counter() - t0
    # the metrics of every block, filled in as the blocks are played (seed axis first)
    shapes = jax.eval_shape(run_all, runner, jnp.arange(cfg.num_evals, dtype=jnp.int32))[1]
    metrics = jax.tree.map(lambda leaf: np.zeros(leaf.shape, leaf.dtype), shapes)
    meta = {"learner": "pqn", "config": cfg.to_dict(), "seeds": cfg.seeds}
    start, run_before, resumed = 0, 0.0, None
    if checkpointing is None:
        checkpointing = Checkpointing(Path("."), resume="never", at_end=False)  # never saves
    path = checkpointing.folder / CHECKPOINT_FILE
    template = {"runner": jax.device_get(runner), "metrics": metrics}
    if checkpointing.resume != "never" and path.is_file():
        try:
            saved, saved_meta = ckpt.load_checkpoint(path, template)
            matches = {k: saved_meta.get(k) for k in meta} == json.loads(json.dumps(meta))
        except ckpt.CheckpointError as error:
            if checkpointing.resume == "required":
                raise ResumeError(str(error)) from None
            saved, matches = None, False
        if matches:
            runner, metrics = saved["runner"], saved["metrics"]
            start, run_before = int(saved_meta["next_block"]), float(saved_meta["run_s"])
            resumed = start
            log(f"{checkpointing.label or path.parent}: resuming at evaluation {start}")
        elif checkpointing.resume == "required":
            raise ResumeError(f"{path} was made with another config: start a new run")
    elif checkpointing.resume == "required":
        raise ResumeError(f"{path} does not exist: nothing to resume")
    last_save, since_save = time.monotonic(), 0
    t0 = time.perf_counter()
    for block in range(start, cfg.num_evals):
        runner, part = compiled(runner, jnp.asarray([block], jnp.int32))
        part = jax.device_get(part)
        metrics = jax.tree.map(lambda full, new, b=block: _put(full, new, b), metrics, part)
        since_save += 1
        last = block == cfg.num_evals - 1
        due = checkpointing.every_chunks is not None and since_save >= checkpointing.every_chunks
        due |= (
            checkpointing.every_s is not None
            and time.monotonic() - last_save >= checkpointing.every_s
        )
        if (due and not last) or (last and checkpointing.at_end):
            run_s = run_before + time.perf_counter() - t0
            state = {"runner": jax.device_get(runner), "metrics": metrics}
            ckpt.save_checkpoint(path, state, {**meta, "next_block": block + 1, "run_s": run_s})
            last_save, since_save = time.monotonic(), 0
    jax.block_until_ready(runner)
    run_s = run_before + time.perf_counter() - t0
    jax.effects_barrier()
    kept = jax.device_get(runner.best) if isinstance(runner, pqn.BestRunner) else None
    result = PQNResult(jax.device_get(runner.train), metrics, names, compile_s, run_s, kept=kept)
    return dataclasses.replace(result, resumed_from_chunk=resumed)


def _put(full: np.ndarray, new: np.ndarray, block: int) -> np.ndarray:
    """Write one block's metrics ``new`` (S, 1, ...) into ``full`` (S, blocks, ...)."""
    full = np.array(full, copy=True) if not full.flags.writeable else full
    full[:, block] = np.asarray(new)[:, 0]
    return full


def pqn_summary(
    cfg: PQNConfig, result: PQNResult, rows: list[dict[str, Any]], wall_s: float
) -> dict[str, Any]:
    """``summary.json`` of a pqn run: the judged rows, the training's size and its speed, and
    with ``keep = "best"`` which evaluation's network each seed keeps."""
    summary = {
        "learner": "pqn",
        "seeds": cfg.seeds,
        "agent_steps_per_seed": int(np.asarray(result.state.agent_steps)[0]),
        "compile_s": result.compile_s,
        "run_s": result.run_s,
        "wall_s": wall_s,
        "agent_steps_per_s": result.agent_steps / result.run_s,
        "rows": rows,
    }
    if result.kept is not None:
        summary["kept"] = {
            "keep": "best",
            "eval": [int(e) for e in result.kept_eval],
            "agent_steps": [
                int(result.metrics.eval.agent_steps[s, e]) for s, e in enumerate(result.kept_eval)
            ],
            "unfinished_tasks": [int(u) for u in np.asarray(result.kept.unfinished)],
            "mean_ratio_to_counting_bound": [float(r) for r in np.asarray(result.kept.ratio)],
        }
    return finite_or_none(summary)


def curve_csv(result: PQNResult) -> str:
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
    out: Path, cfg: PQNConfig, result: PQNResult, summary: dict[str, Any], recipe: dict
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


def fly(
    cfg: PQNConfig, params: dict, env_params: env.EnvParams, rescue: bool = False
) -> list[dict[str, Any]]:
    """Every seed's trained network (``params``: leaves with a leading seed axis) flies
    ``env_params`` greedily (a field's grid, a map); returns per seed ``pqn.greedy_plan``'s
    record (positions (steps + 1, k, 2), steps, ...). ``rescue``: with the loop rescue."""
    seeds = jax.tree.leaves(params)[0].shape[0]
    flights = []
    for s in range(seeds):
        one = jax.tree.map(lambda leaf, s=s: leaf[s], params)
        flights.append(pqn.greedy_plan(cfg, one, env_params, rescue))
    return flights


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


def best_flight(flights: list[dict[str, Any]]) -> int:
    """The seed whose flight finished soonest, else covered most."""
    return min(
        range(len(flights)),
        key=lambda s: (not flights[s]["finished"], flights[s]["steps"], -flights[s]["coverage"]),
    )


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
