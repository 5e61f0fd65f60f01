"""TOML loading of the paper learner's config, with validation (host only).

``TrainConfig`` itself lives beside its learner (``jaxswarm.agents.paper.config``, pure); it is
re-exported here.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import fields
from importlib.resources import files
from pathlib import Path
from typing import Any

from jaxswarm.agents.paper.config import (
    PAPER_AGENT_STEP_BUDGET,
    ConfigError,
    TrainConfig,
    check_type,
)

__all__ = [
    "PAPER_AGENT_STEP_BUDGET",
    "PRESETS_DIR",
    "ConfigError",
    "TrainConfig",
    "check_type",
    "config_from_dict",
    "flatten_sections",
    "load_config",
    "moved_preset",
    "preset_names",
    "preset_path",
    "read_toml",
]

# The presets ship as package data, so an installed wheel has them wherever it runs from; the
# package is never imported from a zip, so the resource is a real folder.
PRESETS_DIR = Path(str(files("jaxswarm") / "presets"))


def preset_names() -> tuple[str, ...]:
    """The names of the shipped presets (``jaxswarm/presets/<name>.toml``), sorted."""
    return tuple(sorted(p.stem for p in PRESETS_DIR.glob("*.toml")))


def preset_path(name: str) -> Path:
    """The file of the shipped preset ``name``; an unknown name is a ``ConfigError``."""
    names = preset_names()
    if name not in names:  # also keeps a name like "../x" from leaving the folder
        raise ConfigError(f"unknown preset {name!r}: the presets are {', '.join(names)}")
    return PRESETS_DIR / f"{name}.toml"


def moved_preset(path: str | Path) -> Path | None:
    """The shipped preset a ``configs/<name>.toml`` path names where no such file exists (the
    committed sweep records name the presets so); None for any other path."""
    path = Path(path)
    if path.is_file() or path.parent.name != "configs" or path.suffix != ".toml":
        return None
    return PRESETS_DIR / path.name if path.stem in preset_names() else None


KEYS = frozenset(f.name for f in fields(TrainConfig))


def flatten_sections(values: dict[str, Any]) -> dict[str, Any]:
    """TOML sections are only for readability: one flat dict, ``-`` in keys read as ``_``."""
    flat: dict[str, Any] = {}
    for key, value in values.items():
        flat.update(value if isinstance(value, dict) else {key: value})
    return {key.replace("-", "_"): value for key, value in flat.items()}


def config_from_dict(values: dict[str, Any], base: TrainConfig | None = None) -> TrainConfig:
    """A config from (possibly nested-by-section) key/values; unknown keys are an error."""
    flat = flatten_sections(values)
    algorithm = flat.pop("algorithm", "paper")  # which learner family reads the file
    if algorithm != "paper":
        raise ConfigError(f"algorithm {algorithm!r}: this is not a config of the paper's learner")
    unknown = sorted(set(flat) - KEYS)
    if unknown:
        raise ConfigError(f"unknown config key(s): {', '.join(unknown)}")
    return dataclasses.replace(base or TrainConfig(), **flat)


def read_toml(path: Path, what: str, error: type[ValueError] = ConfigError) -> dict[str, Any]:
    """A TOML file's content; a missing or malformed file raises ``error`` with one line."""
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise error(f"{what} file {path} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{what} file {path} is not valid TOML: {exc}") from None


RESOLVED_HEADER = "# jaxswarm resolved config"  # the first line of a run folder's config.toml
# Keys whose default changed, with the value a run folder's config.toml meant by leaving them
# out: it was written before the key existed (config.toml lists every key that existed), so it
# ran the old behaviour: a config.toml without ``forward`` ran the XLA fit ("folded").
RUN_FILE_DEFAULTS: dict[str, Any] = {"forward": "folded"}


def load_config(path: str | Path, base: TrainConfig | None = None) -> TrainConfig:
    """Read a TOML config file (see ``jaxswarm/presets/``). A run folder's ``config.toml``
    (``RESOLVED_HEADER``) that lacks a key of ``RUN_FILE_DEFAULTS`` gets the value it ran with,
    so ``--config`` of an old run replays it."""
    path = Path(path)
    values = read_toml(path, "config")
    if path.read_text().startswith(RESOLVED_HEADER):
        values = {**RUN_FILE_DEFAULTS, **values}
    try:
        return config_from_dict(values, base)
    except ConfigError as error:
        raise ConfigError(f"{path}: {error}") from None
