"""The presets ship as package data: they resolve through the installed package, not the checkout.

A wheel carries ``jaxswarm/presets/*.toml``, so ``jaxswarm-train --config pqn`` runs from any
folder of any install; a sweep's preset names and the ``configs/<name>.toml`` paths recorded in
committed results resolve to them.
"""

from __future__ import annotations

import importlib.util
import json
import shutil
import subprocess
import sys
import tomllib
import zipfile
from importlib.resources import files
from pathlib import Path

import pytest
import setuptools

import jaxswarm
from jaxswarm.cli import common
from jaxswarm.config import PRESETS_DIR, ConfigError, moved_preset, preset_names, preset_path
from jaxswarm.runtime import sweep as sw
from jaxswarm.runtime.sweep import load_preset
from tests.conftest import REPO

PACKAGE = Path(jaxswarm.__file__).resolve().parent


def test_the_presets_are_the_cli_presets_inside_the_package():
    assert set(preset_names()) == set(common.PRESETS)
    assert PRESETS_DIR.resolve() == PACKAGE / "presets"
    assert not (REPO / "configs").exists()  # one copy of each preset, the shipped one


@pytest.mark.parametrize("name", common.PRESETS)
def test_every_preset_resolves_through_importlib_resources(name):
    resource = files("jaxswarm") / "presets" / f"{name}.toml"
    assert resource.is_file()
    path = preset_path(name)
    assert path.resolve().is_relative_to(PACKAGE)
    assert path.read_text() == resource.read_text()
    assert common.config_path(name) == path
    load_preset(path)  # a valid config of its learner family


def test_an_unknown_preset_name_is_an_error_naming_the_presets():
    for name in ("nope", "../pyproject", "presets/pqn"):
        with pytest.raises(ConfigError, match="unknown preset.*pqn-fields"):
            preset_path(name)


def test_a_recorded_configs_path_means_the_shipped_preset(tmp_path, monkeypatch):
    """Committed results record ``configs/paper.toml``: it still names the shipped preset."""
    monkeypatch.chdir(tmp_path)
    assert moved_preset("configs/paper.toml") == PRESETS_DIR / "paper.toml"
    assert moved_preset("configs/nope.toml") is None
    assert moved_preset("elsewhere/paper.toml") is None
    where = REPO / "sweeps" / "paper_table2.toml"
    assert sw.resolve_preset("configs/paper.toml", where) == (PRESETS_DIR / "paper.toml").resolve()
    assert sw.resolve_preset("pqn", where) == (PRESETS_DIR / "pqn.toml").resolve()
    (tmp_path / "configs").mkdir()
    own = tmp_path / "configs" / "paper.toml"
    own.write_text("episodes = 2\n")
    assert moved_preset("configs/paper.toml") is None  # a file that exists is that file
    assert sw.resolve_preset("configs/paper.toml", where) == own.resolve()
    with pytest.raises(sw.SweepError, match="does not exist"):
        sw.resolve_preset("configs/nope.toml", where)


def test_a_sweep_records_a_shipped_preset_by_its_package_path(tmp_path, monkeypatch):
    """Not one install's absolute path: the same record from every folder and install."""
    monkeypatch.chdir(tmp_path)
    s = sw.load_sweep(REPO / "sweeps" / "defect_ablation.toml")
    assert {e.preset_file for e in s.experiments} == {"jaxswarm/presets/paper.toml"}


def test_the_committed_records_name_shipped_presets():
    """Every ``preset_file`` a committed experiment.json records loads as a shipped preset."""
    records = [json.loads(p.read_text()) for p in (REPO / "results").rglob("experiment.json")]
    recorded = {r["preset_file"] for r in records if "preset_file" in r}
    assert recorded, "no committed sweep experiments found"
    for name in recorded:
        assert moved_preset(name) is not None or (REPO / name).is_file(), name


def test_package_data_includes_the_presets():
    data = tomllib.loads((REPO / "pyproject.toml").read_text())
    assert "presets/*.toml" in data["tool"]["setuptools"]["package-data"]["jaxswarm"]


def _wheel_backend_here() -> bool:
    """Whether this interpreter's setuptools builds wheels itself (bdist_wheel moved into
    setuptools 70.1; before, the ``wheel`` package provides it)."""
    version = tuple(int(part) for part in setuptools.__version__.split(".")[:2])
    return version >= (70, 1) or importlib.util.find_spec("wheel") is not None


@pytest.mark.slow
def test_a_built_wheel_carries_every_preset(tmp_path):
    """``pip wheel`` of the package (in a copy of the sources, so no build/ or egg-info lands in
    the checkout) lists each preset beside the modules."""
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / name, src / name)
    ignore = shutil.ignore_patterns("__pycache__")
    shutil.copytree(REPO / "jaxswarm", src / "jaxswarm", ignore=ignore)
    # without a wheel backend here, pip builds in an isolated environment from the index
    isolation = ["--no-build-isolation"] if _wheel_backend_here() else []
    cmd = [sys.executable, "-m", "pip", "wheel", "--no-deps", *isolation, "-q", "-w", "dist", "."]
    done = subprocess.run(cmd, cwd=src, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    (wheel,) = (src / "dist").glob("jaxswarm-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    assert {f"jaxswarm/presets/{name}.toml" for name in common.PRESETS} <= names
    assert "jaxswarm/config.py" in names
