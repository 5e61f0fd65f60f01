"""Typed, frozen configuration of the PQN learner (pure; TOML loading is ``jaxswarm.pqn_config``).

Static fields (sizes, switches) shape the compiled program; the numeric hyperparameters are
copied into ``jaxswarm.agents.pqn.pqn.HParams`` leaves, so a sweep can vmap over them. The defaults
are the preset ``configs/pqn.toml``. Each switch names the results that use its other value.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
from typing import Any, Literal, get_type_hints

from jaxswarm.agents.paper.config import ConfigError, check_type
from jaxswarm.env.tasks import TaskSpec
from jaxswarm.env.views import ViewSpec

_AT_LEAST_ONE = (
    *("rows", "cols", "num_uavs", "max_uavs", "width", "depth", "num_envs", "rollout_length"),
    "epochs",
    *("minibatches", "total_agent_steps", "eval_every", "seeds"),
)
_NON_NEGATIVE = ("seed", "step_cost", "guide_prior")


@dataclass(frozen=True)
class PQNConfig:
    """One PQN run (of ``seeds`` seeds). Units: steps; one agent-step is one UAV's action."""

    # task: one fixed map, or maps sampled on a rows x cols canvas ("sampled": pqn-fields, L2)
    task: Literal["fixed", "sampled"] = "fixed"
    rows: int = 5  # fixed: map rows; sampled: canvas rows
    cols: int = 5
    num_uavs: int = 1  # fixed: UAVs flying, every one from the top-left cell (0, 0)
    max_uavs: int = 3  # width of the UAV-index one-hot; sampled: 1..max_uavs UAVs fly
    # the sampler's shape (smallest map, holes, no-fly blocks) and the step budget are
    # TaskSpec's own: min 2x2 maps, budget ceil(4 * ceil((N - 1) / k)) steps
    # observation ("crop+pooled", "mean+max", "frontier" and a prior: pqn-fields, L2)
    # crop+pooled: ViewSpec's 9x9 crop around the UAV and 5x5 pooled map of the whole canvas
    view: Literal["full", "crop+pooled"] = "full"
    pooled: Literal["mean", "mean+max"] = "mean"  # crop+pooled: "mean+max" adds max(unvisited)
    # "frontier": 4 more inputs, the moves that shorten the path to the nearest unvisited cell
    guide: Literal["none", "frontier"] = "none"
    # > 0 (with guide = "frontier"): Q = MLP + guide_prior x a fixed action prior toward the
    # nearest-frontier heuristic that learning corrects (core.qnets.QMLP, prior_moves
    # "heuristic-alone": the heuristic's own move for a UAV that sees no other, every flagged
    # move in a team)
    guide_prior: float = 0.0
    # network
    width: int = 256
    depth: int = 2
    # run
    num_envs: int = 128
    rollout_length: int = 32  # env steps per env per update
    epochs: int = 2
    minibatches: int = 16
    total_agent_steps: int = 2_000_000
    eval_every: int = 25  # updates between greedy evaluations
    # the network a run keeps (params.msgpack, its summary, its flights): the last one, or the
    # one whose greedy evaluation on the eval tasks scored best (pqn.selection_score; model
    # selection on those tasks, so its numbers there are the selected ones; "best": pqn-fields)
    keep: Literal["last", "best"] = "last"
    seed: int = 0
    seeds: int = 4
    # learner: RAdam, invalid moves masked when acting and in the targets' max, Peng's Q(lambda)
    learning_rate: float = 5e-4
    # linear decay of the learning rate to 0 over the run's gradient steps (pqn-fields)
    lr_decay: bool = False
    max_grad_norm: float = 10.0
    gamma: float = 0.99
    lam: float = 0.65
    epsilon_start: float = 1.0
    epsilon_end: float = 0.05
    epsilon_decay_fraction: float = 0.5  # of the run's env steps
    # "sequential": UAV i also sees the cells UAVs 0..i-1 chose this step, as visited and
    # occupied (pqn.decide_in_turn); "simultaneous": every UAV chooses on the start-of-step
    # state (results/learned_coverage, the sequential-decisions comparison)
    decisions: Literal["simultaneous", "sequential"] = "sequential"
    # "sum": value decomposition (VDN, Sunehag et al. 2018): one TD stream per env, the team's
    # reward (the slots' rewards summed) against the team's value, the sum over active UAVs of
    # each one's Q(own view, own move); every UAV still acts greedily on its own Q. "none": one
    # stream per UAV (results/learned_coverage/sweep, sweeps/pqn_table2.toml)
    mixer: Literal["none", "sum"] = "sum"
    # reward: +new_cell_reward for a new cell, -step_cost otherwise; a new cell entered by
    # several UAVs at once pays one of them
    new_cell_reward: float = 1.0
    step_cost: float = 0.1

    def __post_init__(self) -> None:
        hints = get_type_hints(PQNConfig)
        for f in fields(self):
            check_type(f.name, getattr(self, f.name), hints[f.name])
        for name in _AT_LEAST_ONE:
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be at least 1, got {getattr(self, name)}")
        for name in _NON_NEGATIVE:
            if getattr(self, name) < 0:
                raise ConfigError(f"{name} must be non-negative, got {getattr(self, name)}")
        if self.num_envs > 1024:
            raise ConfigError(f"num_envs must be at most 1024, got {self.num_envs}")
        if self.num_uavs > self.max_uavs:
            raise ConfigError(f"num_uavs ({self.num_uavs}) exceeds max_uavs ({self.max_uavs})")
        smallest = (TaskSpec.min_rows, TaskSpec.min_cols)
        if self.task == "sampled" and (self.rows, self.cols) < smallest:
            raise ConfigError(f"sampled maps are at least {smallest[0]}x{smallest[1]}: rows/cols")
        if self.pooled != "mean" and self.view != "crop+pooled":
            raise ConfigError(
                f"pooled = {self.pooled!r} needs view = 'crop+pooled' (full has no pool)"
            )
        if self.guide_prior > 0 and self.guide != "frontier":
            raise ConfigError(
                f"guide_prior = {self.guide_prior} needs guide = 'frontier' (the flags it adds)"
            )
        for name in ("gamma", "lam", "epsilon_start", "epsilon_end", "epsilon_decay_fraction"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        for name in ("learning_rate", "max_grad_norm", "new_cell_reward"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"{name} must be positive, got {getattr(self, name)}")
        if self.mixer == "sum" and (self.num_envs * self.rollout_length) % self.minibatches:
            raise ConfigError(
                f"minibatches ({self.minibatches}) must divide num_envs * rollout_length "
                f"({self.num_envs * self.rollout_length}): mixer = 'sum' batches env steps"
            )
        if self.batch_size % self.minibatches:
            raise ConfigError(
                f"minibatches ({self.minibatches}) must divide num_envs * rollout_length * UAV "
                f"slots ({self.batch_size})"
            )

    # ------------------------------------------------------------------ derived (static)
    @property
    def slots(self) -> int:
        """UAV slots per env: the fixed map's UAVs, or max_uavs when sampling."""
        return self.num_uavs if self.task == "fixed" else self.max_uavs

    @property
    def batch_size(self) -> int:
        """Transitions per update: envs x rollout steps x UAV slots."""
        return self.num_envs * self.rollout_length * self.slots

    @property
    def mean_uavs(self) -> float:
        """UAVs per task: the fixed map's, or the mean of the sampler's uniform 1..max_uavs."""
        if self.task == "fixed":
            return float(self.num_uavs)
        return (1 + self.max_uavs) / 2

    @property
    def num_updates(self) -> int:
        """Updates to spend ``total_agent_steps`` (counted with the mean number of UAVs)."""
        per_update = self.num_envs * self.rollout_length * self.mean_uavs
        return max(1, round(self.total_agent_steps / per_update))

    @property
    def updates_per_eval(self) -> int:
        return min(self.eval_every, self.num_updates)

    @property
    def num_evals(self) -> int:
        """Greedy evaluations; the run is ``num_evals * updates_per_eval`` updates."""
        return math.ceil(self.num_updates / self.updates_per_eval)

    @property
    def task_spec(self) -> TaskSpec:
        return TaskSpec(
            mode=self.task,
            rows=self.rows,
            cols=self.cols,
            max_uavs=self.slots,
            num_uavs=self.num_uavs if self.task == "fixed" else 1,
        )

    @property
    def view_spec(self) -> ViewSpec:
        return ViewSpec(self.view, max_uavs=self.max_uavs, pooled=self.pooled, guide=self.guide)

    def replace(self, **changes: Any) -> PQNConfig:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)
