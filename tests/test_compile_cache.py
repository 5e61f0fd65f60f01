"""``runtime.compile_cache``: the commands that train use jax's persistent compilation cache.

Checked in child processes (jax decides on a cache once per process): where the folder goes,
that jax's own variable and ``JAXSWARM_XLA_CACHE=0`` win, and that a run loaded from the cache
writes the same files, bit for bit, as the run that compiled.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from jaxswarm.runtime import compile_cache, devices
from tests.conftest import subprocess_env

PROBE = (
    "from jaxswarm.runtime import compile_cache; import jax; "
    "print(compile_cache.enable()); print(jax.config.jax_compilation_cache_dir)"
)


def _probe(tmp_path, **env) -> list[str]:
    base = subprocess_env(clean=True, JAXSWARM_CACHE_DIR=str(tmp_path / "root"), **env)
    out = subprocess.run(
        [sys.executable, "-c", PROBE], env=base, capture_output=True, text=True, check=True
    )
    return out.stdout.split()


def test_the_cache_goes_under_the_project_cache_folder(tmp_path):
    folder, config = _probe(tmp_path)
    assert folder == config and folder.startswith(str(tmp_path / "root" / "xla") + "/")


@pytest.mark.parametrize(
    "flags, isa",
    [
        ({"fma", "avx", "avx2", "avx512f"}, "avx512"),
        ({"fma", "avx", "avx2"}, "avx2"),
        ({"avx"}, "avx"),
    ],
)
def test_the_cache_is_per_vector_extension_not_per_model_name(monkeypatch, flags, isa):
    """A Zen 3 and a Zen 4 both say "AMD EPYC" in a VM; XLA's code for one may not run on the
    other, so they keep apart folders."""
    monkeypatch.setattr(devices, "cpu_model", lambda: "AMD EPYC")
    monkeypatch.setattr(devices, "cpu_flags", lambda: frozenset(flags))
    assert devices.vector_isa() == isa and isa in devices.cpu_signature()
    folder = compile_cache.cache_dir()
    monkeypatch.setattr(devices, "cpu_flags", lambda: frozenset(flags | {"sha_ni"}))
    assert compile_cache.cache_dir() != folder


def test_jax_own_variable_and_the_off_switch_win(tmp_path):
    assert _probe(tmp_path, JAX_COMPILATION_CACHE_DIR=str(tmp_path / "mine")) == [
        str(tmp_path / "mine"),
        str(tmp_path / "mine"),
    ]
    assert _probe(tmp_path, JAXSWARM_XLA_CACHE="0") == ["None", "None"]


@pytest.mark.slow
def test_a_run_loaded_from_the_cache_writes_the_same_files(tmp_path):
    env = subprocess_env(
        clean=True,
        JAXSWARM_CACHE_DIR=str(tmp_path / "root"),
        JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
    )
    argv = ["--map", "3x4", "--uavs", "2", "--seeds", "2", "--episodes", "2", "--quiet"]
    code = (
        "from jaxswarm.cli.train import train_main; import sys; sys.exit(train_main(sys.argv[1:]))"
    )
    runs = []
    for name in ("compiled", "loaded"):
        out = tmp_path / name
        done = subprocess.run(
            [sys.executable, "-c", code, *argv, "--out", str(out)],
            env=env,
            capture_output=True,
            text=True,
            check=False,
            timeout=300,
        )
        assert done.returncode == 0, done.stderr
        runs.append(out)
        stored = sorted((tmp_path / "root" / "xla").glob("*/*-cache"))
        if name == "compiled":
            entries = stored
            assert entries, "the first run stored no compiled program"
        else:  # nothing new compiled: every program came from the cache
            assert stored == entries
    for file in ("metrics.csv", "params.msgpack", "paths.npz"):
        assert (runs[0] / file).read_bytes() == (runs[1] / file).read_bytes(), file
