"""TOML loading of the PQN learner's config (host only); ``PQNConfig`` lives beside its learner
(``jaxswarm.agents.pqn.config``).

``PQNConfig`` (``jaxswarm.agents.pqn.config``, pure) is re-exported here. A run folder's
``config.toml`` written before a switch was removed may still hold it: at the value every kept
result ran with (``REMOVED_KEYS``) it is read as that behaviour, at any other value it is an
error naming the key.
"""

from __future__ import annotations

import dataclasses
from dataclasses import fields
from pathlib import Path
from typing import Any

from jaxswarm.agents.pqn.config import PQNConfig
from jaxswarm.config import PRESETS_DIR, ConfigError, flatten_sections, read_toml
from jaxswarm.env.env import NEW_CELL_REWARD
from jaxswarm.env.tasks import TaskSpec
from jaxswarm.env.views import ViewSpec

__all__ = ["KEYS", "REMOVED_KEYS", "PQNConfig", "load_pqn_config", "pqn_config_from_dict"]

KEYS = frozenset(f.name for f in fields(PQNConfig))

# Switches no kept result set to another value, with the one value the learner still has.
REMOVED_KEYS: dict[str, Any] = {
    "optimizer": "radam",
    "traces": "peng",
    "mask_invalid": True,
    "reward": "shaped",
    "credit": "once",
    "team_share": 0.5,
    "invalid_penalty": 0.0,
    "completion_bonus": 0.0,
    "paper_scale": 1.0 / NEW_CELL_REWARD,
    "uav_weights": [],
    "corner_cuts": 0,
    "start_row": 0,
    "start_col": 0,
    # TaskSpec's and ViewSpec's own values, no longer copied into PQNConfig
    **{
        key: getattr(TaskSpec, key)
        for key in ("min_rows", "min_cols", "max_hole_fraction", "max_blocks", "max_block_size")
    },
    "budget_factor": TaskSpec.budget_factor,
    "view_radius": ViewSpec.view_radius,
    "pooled_size": ViewSpec.pooled_size,
    # the prior's moves are "heuristic-alone"'s; "flagged" is the same learner without a prior
    "guide_prior_moves": "heuristic-alone",
}


def _drop_removed(flat: dict[str, Any]) -> tuple[dict[str, Any], bool]:
    """``flat`` without the removed keys that hold their one remaining value, and whether it
    held ``guide_prior_moves = "flagged"`` (the same learner only without a guide prior)."""
    kept = {}
    flagged = False
    for key, value in flat.items():
        if key not in REMOVED_KEYS:
            kept[key] = value
            continue
        if key == "guide_prior_moves" and value == "flagged":
            flagged = True
            continue
        if (list(value) if isinstance(value, tuple) else value) != REMOVED_KEYS[key]:
            raise ConfigError(
                f"{key} = {value!r}: that switch was removed (the learner has only "
                f"{key} = {REMOVED_KEYS[key]!r}); an older jaxswarm runs this config"
            )
    return kept, flagged


def pqn_config_from_dict(values: dict[str, Any], base: PQNConfig | None = None) -> PQNConfig:
    """A config from key/values (TOML sections are for readability only); unknown keys fail."""
    flat = flatten_sections(values)
    algorithm = flat.pop("algorithm", "pqn")  # which learner family reads the file
    if algorithm != "pqn":
        raise ConfigError(f"algorithm {algorithm!r}: this is not a config of the pqn learner")
    flat, flagged = _drop_removed(flat)
    unknown = sorted(set(flat) - KEYS)
    if unknown:
        raise ConfigError(f"unknown pqn config key(s): {', '.join(unknown)}")
    cfg = dataclasses.replace(base or PQNConfig(), **flat)
    if flagged and cfg.guide_prior > 0:
        raise ConfigError(
            'guide_prior_moves = "flagged" with guide_prior > 0: that switch was removed (the '
            'prior has only the moves of "heuristic-alone"); an older jaxswarm runs this config'
        )
    return cfg


def load_pqn_config(path: str | Path = PRESETS_DIR / "pqn.toml", **overrides: Any) -> PQNConfig:
    """Read a PQN TOML preset (default ``jaxswarm/presets/pqn.toml``), then apply ``overrides``."""
    path = Path(path)
    try:
        return pqn_config_from_dict(
            {**flatten_sections(read_toml(path, "pqn config")), **overrides}
        )
    except ConfigError as error:
        raise ConfigError(f"{path}: {error}") from None
