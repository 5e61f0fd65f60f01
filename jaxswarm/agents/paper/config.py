"""Typed, frozen configuration of the paper's learner, and the check every config shares.

Pure: no file is read here (``jaxswarm.config`` loads TOML on the host). Every switch that
separates the paper as written, the published code, and our improvements is a typed field (see
``configs/*.toml`` and ``docs/original-code.md`` for the defects).
"""

from __future__ import annotations

import dataclasses
import math
import types
from dataclasses import dataclass, fields
from typing import Any, Literal, Union, get_args, get_origin, get_type_hints

# The original code capped an episode at 30 minutes of wall-clock compute. Its fastest solution
# (Table 3, 5x5, 1 UAV: 40 s for at least 24 actions) bounds its step time on the paper's machine
# by 40 / 24 = 1.67 s, so the cap allowed at least 1800 / 1.67 = 1,080 agent-steps per episode.
PAPER_AGENT_STEP_BUDGET = 1080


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
    # built on first use (agents/paper/fit_kernel.py; needs a C++ compiler and
    # memory_size <= batch_size);
    # "auto" (the default) is "kernel" where it can run, else "folded", and says why; a run
    # records the value it used (config.toml), never "auto"
    forward: Literal["auto", "kernel", "folded", "folded-matmul", "plain"] = "auto"

    def __post_init__(self) -> None:
        hints = get_type_hints(TrainConfig)
        for f in fields(self):
            check_type(f.name, getattr(self, f.name), hints[f.name])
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


def check_type(name: str, value: Any, kind: Any) -> None:
    """A ``ConfigError`` naming ``name`` unless ``value`` fits the resolved annotation ``kind``:
    a ``Literal``, a type, or a union of types (``int | None``); an int passes for a float."""
    if get_origin(kind) is Literal:
        if value not in get_args(kind):
            choices = " | ".join(map(str, get_args(kind)))
            raise ConfigError(f"{name} must be one of {choices}, got {value!r}")
        return
    union = get_origin(kind) in (Union, types.UnionType)
    allowed = get_args(kind) if union else (kind,)
    if isinstance(value, bool) and bool not in allowed:
        raise ConfigError(f"{name} must be {_names(allowed)}, got {value!r}")
    if float in allowed and isinstance(value, int) and not isinstance(value, bool):
        return
    if not isinstance(value, allowed):
        raise ConfigError(f"{name} must be {_names(allowed)}, got {value!r}")


def _names(types_: tuple[type, ...]) -> str:
    return " or ".join("none" if t is type(None) else t.__name__ for t in types_)
