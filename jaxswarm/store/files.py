"""Atomic file writes (host only): a killed run never leaves a half-written file.

Every file a run leaves (run folders, sweep tables, checkpoints) is written to a temporary
sibling and renamed over its name, so a reader sees the old file or the new one, never a part.
``durable=True`` (checkpoints) also flushes the file and its folder to disk before returning.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path


def atomic_write(path: Path, write: Callable[[Path], None], *, durable: bool = False) -> Path:
    """``write(tmp)`` to a temporary sibling of ``path``, then rename it over ``path``."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")  # one writer per process
    try:
        write(tmp)
        if durable:
            _fsync(tmp, strict=True)  # a full disk must fail the write, not the next read
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    if durable:
        _fsync(path.parent)
    return path


def atomic_write_text(path: Path, text: str, *, durable: bool = False) -> Path:
    return atomic_write(path, lambda tmp: tmp.write_text(text), durable=durable)


def atomic_write_bytes(path: Path, data: bytes, *, durable: bool = False) -> Path:
    return atomic_write(path, lambda tmp: tmp.write_bytes(data), durable=durable)


def _fsync(path: Path, strict: bool = False) -> None:
    """Flush a file (``strict``: errors raise) or a folder (best effort: some platforms cannot
    open or sync folders) to disk."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        if strict:
            raise
        return
    try:
        os.fsync(fd)
    except OSError:
        if strict:
            raise
    finally:
        os.close(fd)
