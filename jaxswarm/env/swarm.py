"""A thin team step over ``env.judge_move`` for ``tasks.Task``: only active UAVs act, move and
count, and the reward is the learner's shaped one. Pure jnp, unbatched.

Moves are judged exactly as ``env.step`` judges them (all UAVs at once against the start-of-step
state); only the reward differs: ``+new_cell`` for a move onto a cell nobody had visited,
``-step_cost`` for every other move. Rewards are individual: each UAV is paid for the new cell it
entered itself. ``credit = "every"`` pays every UAV that enters a new cell (as ``env.step``
does, so two UAVs flying together are both paid); ``"once"`` (the pqn learner's) pays a new
cell once, to the lowest-indexed UAV entering it, and charges the others the step cost: only
then does flying apart pay more than flying together.
"""

from __future__ import annotations

from typing import Literal

import jax
import jax.numpy as jnp
from flax import struct

from jaxswarm.env import env
from jaxswarm.env.tasks import Task

Credit = Literal["every", "once"]


@struct.dataclass
class RewardParams:
    """Reward constants (leaves, so a sweep can vmap over them)."""

    new_cell: jax.Array = 1.0  # a move onto a cell nobody had visited
    step_cost: jax.Array = 0.1  # paid by every other move (revisit or invalid)
    completion_bonus: jax.Array = 0.0  # paid to every active UAV when the map is covered


class StepOut(struct.PyTreeNode):
    state: env.EnvState
    reward: jax.Array  # (k,) float32; 0 for inactive UAVs
    done: jax.Array  # () bool: covered or the step budget spent
    covered: jax.Array  # () bool: every visitable cell visited
    new_cell: jax.Array  # (k,) bool
    invalid: jax.Array  # (k,) bool: active UAV tried to leave the grid / enter a hole


def reset(task: Task) -> env.EnvState:
    """Every slot on its start cell (inactive ones parked there), start cells visited."""
    return env.reset(jax.random.key(0), task.env)[1]  # the key is unused by env.reset


def allowed_moves(visitable: jax.Array, position: jax.Array) -> jax.Array:
    """``(4,)`` bool: moves from ``position`` (2,) that stay on the grid and on visitable cells."""
    rows, cols = visitable.shape
    target = position + jnp.asarray(env.MOVES)  # (4, 2)
    inside = (target[:, 0] >= 0) & (target[:, 0] < rows) & (target[:, 1] >= 0)
    inside &= target[:, 1] < cols
    row = jnp.clip(target[:, 0], 0, rows - 1)
    col = jnp.clip(target[:, 1], 0, cols - 1)
    return inside & visitable[row, col]


def step(
    state: env.EnvState,
    actions: jax.Array,
    task: Task,
    rewards: RewardParams,
    credit: Credit = "every",
) -> StepOut:
    """Move the active UAVs at once; ``actions`` (k,) int32 (inactive slots' actions ignored).

    The transition is ``env.step``'s (one step for every learner); only the reward differs:
    the shaped one of ``rewards`` and ``credit`` in place of the paper's Table 1."""
    _, state, _, done, info = env.step(None, state, actions, task.env, active=task.active)
    positions, new_cell, covered = state.positions, info["new_cell"], info["covered"]
    paid = new_cell
    if credit == "once":
        k = positions.shape[0]
        same = jnp.all(positions[:, None] == positions[None, :], axis=-1)  # (k, k)
        earlier = jnp.arange(k)[None, :] < jnp.arange(k)[:, None]  # j < i
        paid = new_cell & ~jnp.any(same & earlier & new_cell[None, :], axis=1)
    reward = jnp.where(paid, rewards.new_cell, -rewards.step_cost)
    reward += jnp.where(covered, rewards.completion_bonus, 0.0)
    reward = jnp.where(task.active, reward, 0.0).astype(jnp.float32)
    return StepOut(state, reward, done, covered, new_cell, info["invalid"])
