"""Typed, frozen training configuration; TOML loading with validation (host only).

Every switch that separates the paper as written, the published code, and our improvements is a
typed field here (see ``configs/*.toml`` and ``docs/original-code.md`` for the defects).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Literal, get_args, get_origin

# The original code capped an episode at 30 minutes of wall-clock compute. Its fastest solution
# (Table 3, 5x5, 1 UAV: 40 s for at least 24 actions) bounds its step time on the paper's machine
# by 40 / 24 = 1.67 s, so the cap allowed at least 1800 / 1.67 = 1,080 agent-steps per episode.
PAPER_AGENT_STEP_BUDGET = 1080

# The presets (paper, original-code, improved) beside the package, in the source checkout.
CONFIGS_DIR = Path(__file__).resolve().parent.parent / "configs"


class ConfigError(ValueError):
    """A bad configuration value or file; the message is one line naming the key."""


@dataclass(frozen=True)
class TrainConfig:
    """Everything that defines one training run (of S seeds). Units: steps, episodes."""

    # task
    rows: int = 9
    cols: int = 9
    num_uavs: int = 3
    max_steps: int | None = None  # per episode, simultaneous steps; None -> agent_step_budget
    agent_step_budget: int = PAPER_AGENT_STEP_BUDGET  # used when max_steps is None
    # run
    controller: Literal["global", "per-uav"] = "global"
    episodes: int = 30
    seeds: int = 16
    seed: int = 0
    # learner: the published code's values (configs/paper.toml sets the paper's printed ones)
    hidden: int = 167
    learning_rate: float = 1e-3
    rms_decay: float = 0.9
    rms_eps: float = 1e-7
    gamma: float = 0.902865796260127
    epsilon_start: float = 0.468937067929711
    epsilon_decay: float = 0.929049010143763
    epsilon_min: float = 0.05
    memory_size: int = 60
    batch_size: int = 63
    epochs: int = 2
    # rewards (Table 1): None -> the task's (env.EnvParams: the published code's constants)
    new_cell_reward: float | None = None
    revisit_reward: float | None = None
    invalid_reward: float | None = None
    # variants: paper as written / as coded / improved
    target: Literal["max", "argmax"] = "max"
    terminal_targets: bool = True
    train_third_channel: Literal["mask", "zeros"] = "mask"
    positions_channel: Literal["current", "trail"] = "current"
    holes_as_visited: bool = False  # the code's visited channel marks holes from step 2 on
    stop_at_coverage: bool = False  # the step ends when the map is covered: later UAVs sit out
    reset_global_net_each_episode: bool = False
    persist_revisit_counter: bool = False
    head: Literal["softmax", "linear"] = "softmax"
    ego_channel: bool = False
    mask_invalid: bool = False
    # how the network is evaluated (not a variant of the learner: the same function):
    # "folded" folds the linear hidden layer into one affine map (fewer FLOPs);
    # "plain" applies both layers as flax does, the straightforward reference the bench times;
    # "folded-matmul" folds too, but its backward forms dW1 = G W2^T by a matmul, not by the
    # four multiply-adds that "folded" fuses into RMSprop (faster on some CPUs: results/bench);
    # "kernel" runs the whole fit (targets and both epochs) as one C++ kernel through jax.ffi,
    # built on first use (core/fit_kernel.py; needs a C++ compiler, memory_size <= batch_size);
    # "auto" (the default) is "kernel" where it can run, else "folded", and says why; a run
    # records the value it used (config.toml), never "auto"
    forward: Literal["auto", "kernel", "folded", "folded-matmul", "plain"] = "auto"

    def __post_init__(self) -> None:
        for f in fields(self):
            _check_type(f.name, getattr(self, f.name), f.type)
        positive = ("rows", "cols", "num_uavs", "episodes", "seeds", "hidden", "memory_size")
        for name in (*positive, "batch_size", "epochs", "agent_step_budget"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be at least 1, got {getattr(self, name)}")
        if self.max_steps is not None and self.max_steps < 1:
            raise ConfigError(f"max_steps (step budget) must be at least 1, got {self.max_steps}")
        if self.seed < 0:
            raise ConfigError(f"seed must be non-negative, got {self.seed}")
        for name in ("gamma", "epsilon_start", "epsilon_decay", "epsilon_min", "rms_decay"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if self.learning_rate <= 0 or self.rms_eps <= 0:
            raise ConfigError("learning_rate and rms_eps must be positive")
        if self.forward == "kernel" and self.memory_size > self.batch_size:
            raise ConfigError(
                f"forward = 'kernel' fits the whole memory in one batch: it needs memory_size "
                f"({self.memory_size}) <= batch_size ({self.batch_size}); use forward = 'folded'"
            )

    @property
    def num_channels(self) -> int:
        """Input maps: visited, positions, visitable (+ own position with ``ego_channel``)."""
        return 4 if self.ego_channel else 3

    @property
    def step_budget(self) -> int:
        """Simultaneous steps per episode."""
        if self.max_steps is not None:
            return self.max_steps
        return math.ceil(self.agent_step_budget / self.num_uavs)

    def replace(self, **changes: Any) -> TrainConfig:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _check_type(name: str, value: Any, annotation: Any) -> None:
    """Check a value against the (string) annotation of its field."""
    kind = eval(annotation, {"Literal": Literal}) if isinstance(annotation, str) else annotation
    if get_origin(kind) is Literal:
        if value not in get_args(kind):
            choices = " | ".join(map(str, get_args(kind)))
            raise ConfigError(f"{name} must be one of {choices}, got {value!r}")
        return
    allowed = get_args(kind) or (kind,)
    allowed = tuple(type(None) if a is None else a for a in allowed)
    if isinstance(value, bool) and bool not in allowed:
        raise ConfigError(f"{name} must be {_names(allowed)}, got {value!r}")
    if float in allowed and isinstance(value, int) and not isinstance(value, bool):
        return
    if not isinstance(value, allowed):
        raise ConfigError(f"{name} must be {_names(allowed)}, got {value!r}")


def _names(types: tuple[type, ...]) -> str:
    return " or ".join("none" if t is type(None) else t.__name__ for t in types)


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
# ran the old behaviour. ``forward`` became "auto" (the fit kernel) on 2026-12-22.
RUN_FILE_DEFAULTS: dict[str, Any] = {"forward": "folded"}


def load_config(path: str | Path, base: TrainConfig | None = None) -> TrainConfig:
    """Read a TOML config file (see ``configs/``). A run folder's ``config.toml``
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
