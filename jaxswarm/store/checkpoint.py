"""Checkpoints of the whole training state, written atomically (host only).

One file per checkpoint: flax msgpack of ``{"format", "meta", "state"}`` where ``state`` is the
``flax.serialization.to_state_dict`` of any pytree (a ``TrainState``, or ``run_seeds``' groups)
and ``meta`` a JSON string (resolved config, task recipe, loop counters). Written to a temp file
in the same folder, flushed and fsynced, then ``os.replace``d over the target (and the folder
fsynced): a reader sees the old checkpoint or the new one, never a torn file.

Why flax msgpack and not orbax-checkpoint: the state of a run is megabytes (networks of
obs_dim x 167, replay memories of 60 transitions, metrics), one host writes it, and a single
file renamed into place is the whole atomicity story. Orbax is built for sharded multi-host
arrays of gigabytes (per-array files, async commit, its own directory protocol), which adds a
heavy dependency and moving parts for no gain here. Typed PRNG keys have no msgpack form: they
are stored as ``jax.random.key_data`` plus their implementation name and rebuilt with
``jax.random.wrap_key_data``. Restoring needs a template of the same structure (``init``'s
output, or ``jax.eval_shape`` of it: only its structure is used).
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

from jaxswarm.store.files import atomic_write_bytes


def is_key(x: Any) -> bool:
    """True for a typed PRNG key array (``jax.random.key``)."""
    return hasattr(x, "dtype") and jnp.issubdtype(x.dtype, jax.dtypes.prng_key)


FORMAT = 3  # 2: TrainState carries its hyperparameters (PaperHParams); 3: and the drone map
_KEY = "__prng_key__"
CHECKPOINT_DIR = "checkpoints"
_NAME = re.compile(r"^ckpt-(\d{8})(?:-p(\d+)of(\d+))?\.msgpack$")


class CheckpointError(ValueError):
    """An unreadable or mismatching checkpoint; one line naming the file."""


def _encode(tree: Any) -> Any:
    """A state dict with NumPy leaves; typed keys become ``{_KEY: impl, "data": uint32}``."""
    if isinstance(tree, dict):
        return {k: _encode(v) for k, v in tree.items()}
    if is_key(tree):
        return {_KEY: str(jax.random.key_impl(tree)), "data": np.asarray(jax.random.key_data(tree))}
    if tree is None:
        return None
    return np.asarray(tree)


def _decode(tree: Any) -> Any:
    if isinstance(tree, dict):
        if _KEY in tree:
            return jax.random.wrap_key_data(np.asarray(tree["data"]), impl=tree[_KEY])
        return {k: _decode(v) for k, v in tree.items()}
    return tree


def to_bytes(state: Any, meta: dict) -> bytes:
    payload = {
        "format": FORMAT,
        "meta": json.dumps(meta, sort_keys=True),
        "state": _encode(serialization.to_state_dict(state)),
    }
    return serialization.msgpack_serialize(payload)


def from_bytes(data: bytes, template_state: Any, name: str = "checkpoint") -> tuple[Any, dict]:
    try:
        payload = serialization.msgpack_restore(data)
    except Exception as error:  # msgpack raises several types for a torn file
        raise CheckpointError(f"{name} is not a readable checkpoint ({error})") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{name} is not a jaxswarm checkpoint of format {FORMAT}")
    meta = json.loads(payload["meta"])
    if template_state is None:
        return None, meta
    restored = _decode(payload["state"])
    try:
        state = serialization.from_state_dict(template_state, restored)
    except (ValueError, KeyError, TypeError) as error:
        message = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise CheckpointError(f"{name} does not match this run's state: {message}") from None
    _check_shapes(template_state, state, name)
    return state, meta


def _check_shapes(template: Any, state: Any, name: str) -> None:
    t_leaves, s_leaves = jax.tree.leaves(template), jax.tree.leaves(state)
    if len(t_leaves) != len(s_leaves):
        raise CheckpointError(f"{name} has {len(s_leaves)} arrays, this run {len(t_leaves)}")
    for (path, t), s in zip(jax.tree_util.tree_leaves_with_path(template), s_leaves, strict=True):
        if tuple(t.shape) != tuple(s.shape):
            where = jax.tree_util.keystr(path)
            raise CheckpointError(
                f"{name}: {where} has shape {tuple(s.shape)}, this run {tuple(t.shape)}"
            )


def save_checkpoint(path: str | Path, state: Any, meta: dict) -> Path:
    """Write ``state`` (any pytree) and ``meta`` (JSON-able) to ``path`` atomically and durably."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write_bytes(path, to_bytes(state, meta), durable=True)


def load_checkpoint(path: str | Path, template_state: Any) -> tuple[Any, dict]:
    """``(state, meta)`` from ``path``; ``state`` has ``template_state``'s structure (pass None
    to read ``meta`` only)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise CheckpointError(f"checkpoint {path} does not exist") from None
    return from_bytes(data, template_state, str(path))


def read_meta(path: str | Path) -> dict:
    return load_checkpoint(path, None)[1]


def checkpoint_path(run_dir: str | Path, counter: int, process: tuple[int, int] = (0, 1)) -> Path:
    """``run_dir/checkpoints/ckpt-<counter>.msgpack`` (``-p<i>of<n>`` with several processes)."""
    pid, count = process
    suffix = f"-p{pid}of{count}" if count > 1 else ""
    return Path(run_dir) / CHECKPOINT_DIR / f"ckpt-{counter:08d}{suffix}.msgpack"


def list_checkpoints(run_dir: str | Path, process: tuple[int, int] = (0, 1)) -> list[Path]:
    """This process's checkpoints in ``run_dir``, oldest first (temp files are never listed)."""
    folder = Path(run_dir) / CHECKPOINT_DIR
    if not folder.is_dir():
        return []
    found = []
    for entry in folder.iterdir():
        match = _NAME.match(entry.name)
        if match is None:
            continue
        pid, count = (int(match[2]), int(match[3])) if match[2] else (0, 1)
        if (pid, count) == tuple(process):
            found.append((int(match[1]), entry))
    return [entry for _, entry in sorted(found)]


def latest_checkpoint(run_dir: str | Path, process: tuple[int, int] = (0, 1)) -> Path | None:
    """The newest complete checkpoint of this process in ``run_dir``, or None."""
    found = list_checkpoints(run_dir, process)
    return found[-1] if found else None


def prune_checkpoints(run_dir: str | Path, keep: int = 2, process: tuple[int, int] = (0, 1)):
    """Delete all but the newest ``keep`` checkpoints of this process."""
    for old in list_checkpoints(run_dir, process)[:-keep] if keep > 0 else []:
        old.unlink(missing_ok=True)
