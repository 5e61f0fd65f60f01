"""Test settings and the helpers several test files share (import them from ``tests.conftest``).

- ``tree_leaves`` / ``assert_trees_equal``: bit-for-bit comparison of pytrees of arrays, typed
  PRNG keys compared by their key data (``chex.assert_trees_all_equal`` cannot compare keys);
- ``subprocess_env``: the environment of a child Python process running this checkout on CPU.

Quick loop: ``pytest -m "not slow"`` skips the subprocess, end-to-end CLI and long learning tests.
"""

import os
import tempfile
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# --seed-block auto caches its calibrations: never in the user's ~/.cache from a test run
os.environ["JAXSWARM_CACHE_DIR"] = tempfile.mkdtemp(prefix="jaxswarm-test-cache-")

import jax  # noqa: E402
import numpy as np  # noqa: E402
from hypothesis import settings  # noqa: E402

from jaxswarm.runtime.devices import is_key  # noqa: E402

# CI runs on 2 cores: keep property tests small but meaningful; no deadline (jit compiles).
settings.register_profile("ci", max_examples=40, deadline=None)
settings.load_profile("ci")

REPO = Path(__file__).resolve().parents[1]
# Variables a child must not inherit where it sets up its own devices and processes.
_PLATFORM_PREFIXES = ("JAX_", "XLA_", "SLURM_")


def tree_leaves(tree) -> list[np.ndarray]:
    """The leaves of ``tree`` as host arrays; a typed key array becomes its key data."""
    return [np.asarray(jax.random.key_data(x) if is_key(x) else x) for x in jax.tree.leaves(tree)]


def assert_trees_equal(a, b) -> None:
    """Same number of leaves, same dtypes and shapes, bit-identical values."""
    la, lb = tree_leaves(a), tree_leaves(b)
    assert len(la) == len(lb), f"{len(la)} leaves against {len(lb)}"
    for i, (x, y) in enumerate(zip(la, lb, strict=True)):
        assert x.dtype == y.dtype, f"leaf {i}: {x.dtype} against {y.dtype}"
        np.testing.assert_array_equal(x, y, err_msg=f"leaf {i}")


def subprocess_env(*, cache: Path | None = None, clean: bool = False, **extra: str) -> dict:
    """``os.environ`` for a child process: this checkout first on ``PYTHONPATH``, JAX on CPU.

    ``cache``: a persistent compilation cache there, every program stored (a rerun loads
    instead of compiling). ``clean``: drop inherited ``JAX_*``, ``XLA_*`` and ``SLURM_*``
    settings (for children that choose their own devices). ``extra`` is applied last.
    """
    env = dict(os.environ)
    if clean:
        env = {k: v for k, v in env.items() if not k.startswith(_PLATFORM_PREFIXES)}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH")]))
    env["JAX_PLATFORMS"] = "cpu"
    if cache is not None:
        env["JAX_COMPILATION_CACHE_DIR"] = str(cache)
        env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
        env["JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES"] = "0"
    env.update(extra)
    return env


def assert_weights_agree(a, b, *, atol: float, step: float, share: float = 0.01) -> None:
    """Two trainings' weights agree to ``atol``, except where RMSprop amplified a rounding
    difference: it divides each gradient by its own running magnitude, so a near-zero gradient
    whose sign rounding flips moves its weight up to a whole step (``lr / sqrt(1 - rho)``) the
    other way. At most ``share`` of the weights may differ by more than ``atol``, none by more
    than ``step``. (Where the matmuls sum in another order, e.g. on another CPU or under another
    vmap, a handful of weights do this.)"""
    gaps = np.concatenate(
        [
            np.abs(np.asarray(x, np.float64) - np.asarray(y, np.float64)).ravel()
            for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True)
        ]
    )
    far = int(np.sum(gaps > atol))
    assert far <= share * gaps.size and gaps.max() <= step, (
        f"{far} of {gaps.size} weights beyond {atol}; the largest gaps {np.sort(gaps)[-3:]}"
    )
