"""A thin team step over ``env.judge_move`` for ``tasks.Task``: only active UAVs act, move and
count, and the reward is the learner's (shaped, or the paper's rescaled). Pure jnp, unbatched.

Moves are judged exactly as ``env.step`` judges them (all UAVs at once against the start-of-step
state); only the reward differs. Rewards are individual: each UAV is paid for the new cell it
entered itself. ``credit = "every"`` pays every UAV that enters a new cell (as ``env.step``
does, so two UAVs flying together are both paid); ``"once"`` pays a new cell once, to the
lowest-indexed UAV entering it, and charges the others the step cost: only then does flying
apart pay more than flying together. ``"team"`` (shaped rewards only) pays every active UAV
the same: ``new_cell x (cells the team covered this step) / (active UAVs) - step_cost``. Over an
episode its new-cell part sums to a constant (every cell is found once), so what a UAV's
return measures is the team's makespan, whichever UAV finds the cells. ``"mixed"`` (shaped
only) is ``(1 - team_share) x "once" + team_share x "team"``: a UAV keeps part of the credit
for the cells it finds itself and shares the rest, and every step still costs; 0 and 1 give
``"once"`` and ``"team"`` exactly.
"""

from __future__ import annotations

from typing import Literal

import jax
import jax.numpy as jnp
from flax import struct

from jaxswarm.core import env
from jaxswarm.core.tasks import Task

RewardMode = Literal["shaped", "paper"]
Credit = Literal["every", "once", "team", "mixed"]


@struct.dataclass
class RewardParams:
    """Reward constants (leaves, so a sweep can vmap over them)."""

    new_cell: jax.Array = 1.0  # shaped: a move onto a cell nobody had visited
    step_cost: jax.Array = 0.1  # shaped: paid by every other move (revisit or invalid)
    invalid_penalty: jax.Array = 0.0  # shaped: paid on top of step_cost by an invalid move
    completion_bonus: jax.Array = 0.0  # both modes: paid to every active UAV when covered
    team_share: jax.Array = 0.5  # credit "mixed": the weight of the team reward, in [0, 1]
    # paper: env's Table 1 rewards times this; 1 / NEW_CELL_REWARD makes a new cell worth ~1
    paper_scale: jax.Array = 1.0 / env.NEW_CELL_REWARD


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


def map_extent(visitable: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Rows and columns of the smallest rectangle holding every visitable cell: the map's own
    size, whatever canvas it is padded to (the field's bounding rectangle, for a field)."""
    rows, cols = jnp.any(visitable, axis=1), jnp.any(visitable, axis=0)

    def span(used: jax.Array) -> jax.Array:
        index = jnp.arange(used.shape[0])
        first = jnp.min(jnp.where(used, index, used.shape[0]))
        last = jnp.max(jnp.where(used, index, -1))
        return jnp.maximum(last - first + 1, 1)

    return span(rows), span(cols)


def paper_rewards(move: env.Move, unvisited: jax.Array, params: env.EnvParams) -> jax.Array:
    """``env.judge_move``'s Table 1 rewards ``(k,)``, with Eq. 2's ``max(rows, cols)`` and the
    revisit term's ``rows * cols`` taken from the map's extent (``map_extent``) rather than the
    canvas: on a map that fills its canvas they are the same numbers."""
    rows, cols = map_extent(params.visitable)
    new_reward = params.new_cell_reward * (
        1.0 + jnp.maximum(rows, cols) / jnp.maximum(unvisited, 1)
    )
    revisit_reward = params.revisit_reward - move.revisits / (rows * cols)
    revisit = move.allowed & ~move.new_cell
    reward = jnp.where(revisit, revisit_reward, params.invalid_reward)
    return jnp.where(move.new_cell, new_reward, reward).astype(jnp.float32)


def step(
    state: env.EnvState,
    actions: jax.Array,
    task: Task,
    rewards: RewardParams,
    mode: RewardMode = "shaped",
    credit: Credit = "every",
) -> StepOut:
    """Move the active UAVs at once; ``actions`` (k,) int32 (inactive slots' actions ignored)."""
    params, active = task.env, task.active
    unvisited = env.num_unvisited(state.visited, params)
    move = jax.vmap(env.judge_move, in_axes=(None, 0, 0, 0, None, None))(
        state.visited, state.positions, actions, state.revisits, unvisited, params
    )
    positions = jnp.where(active[:, None], move.position, state.positions)
    new_cell = move.new_cell & active
    invalid = ~move.allowed & active
    visited = state.visited.at[positions[:, 0], positions[:, 1]].set(True)
    state = env.EnvState(
        visited=visited,
        positions=positions,
        step_count=state.step_count + 1,
        revisits=jnp.where(active, move.revisits, state.revisits),
        valid_actions=state.valid_actions + new_cell.astype(jnp.int32),
        total_actions=state.total_actions + active.astype(jnp.int32),
    )
    covered = env.num_unvisited(visited, params) == 0
    done = covered | (state.step_count >= params.max_steps)
    paid = new_cell
    if credit in ("once", "mixed"):
        k = positions.shape[0]
        same = jnp.all(positions[:, None] == positions[None, :], axis=-1)  # (k, k)
        earlier = jnp.arange(k)[None, :] < jnp.arange(k)[:, None]  # j < i
        paid = new_cell & ~jnp.any(same & earlier & new_cell[None, :], axis=1)
    if mode == "shaped":
        own = jnp.where(paid, rewards.new_cell, -rewards.step_cost)
        if credit in ("team", "mixed"):
            found = (unvisited - env.num_unvisited(visited, params)).astype(jnp.float32)
            share = rewards.new_cell * found / jnp.maximum(jnp.sum(active), 1)
            team = jnp.broadcast_to(share - rewards.step_cost, paid.shape)
            mix = (1.0 - rewards.team_share) * own + rewards.team_share * team
            own = team if credit == "team" else mix
        reward = own - jnp.where(invalid, rewards.invalid_penalty, 0.0)
    else:
        table1 = paper_rewards(move, unvisited, params)
        reward = jnp.where(paid | ~new_cell, table1, env.REVISIT_REWARD) * rewards.paper_scale
    reward += jnp.where(covered, rewards.completion_bonus, 0.0)
    reward = jnp.where(active, reward, 0.0).astype(jnp.float32)
    return StepOut(state, reward, done, covered, new_cell, invalid)
