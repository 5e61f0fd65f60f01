"""JAX's persistent compilation cache, on by default for the commands that train.

A training compiles its step loop once per device (10-15 s on a 2-core CPU for 9x9 with 3
UAVs); with the cache a repeated command loads the compiled programs instead (about 1 s). The
executables are XLA's own, so a cached run gives the same bits as a compiled one
(``tests/test_cli.py``). The cache lives in ``<cache root>/xla/<machine>``
(``kernels.build.cache_root``: ``$JAXSWARM_CACHE_DIR``, else ``~/.cache/jaxswarm``); the machine
part (CPU model and jax version) keeps a shared home folder from handing one CPU's code to
another. ``$JAX_COMPILATION_CACHE_DIR`` (jax's own variable) wins when it is set;
``JAXSWARM_XLA_CACHE=0`` turns the cache off (the bench does, to time a first compile).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import jax
from jax.experimental.compilation_cache import compilation_cache

from jaxswarm.kernels.build import cache_root
from jaxswarm.runtime.devices import cpu_signature

OFF_ENV = "JAXSWARM_XLA_CACHE"
MAX_BYTES = 2 << 30  # jax evicts the least recently used entries beyond this


def cache_dir() -> Path:
    machine = hashlib.sha256(f"{cpu_signature()} | jax {jax.__version__}".encode()).hexdigest()
    return cache_root() / "xla" / machine[:12]


def enable() -> Path | None:
    """Point jax's compilation cache at ``cache_dir()`` (unless jax has one already or it is
    turned off); returns the folder in use, or None."""
    if os.environ.get(OFF_ENV, "1").strip().lower() in {"0", "off", "false", "no"}:
        return None
    current = jax.config.jax_compilation_cache_dir
    if current:
        return Path(current)
    folder = cache_dir()
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_compilation_cache_max_size", MAX_BYTES)
    # jax decides on its first compilation whether a cache is in use (importing the package
    # may compile a constant); start over so that the folder set here is used
    compilation_cache.reset_cache()
    return folder
