"""Pure-functional multi-UAV coverage environment (jax.numpy only, no host code).

The grid is ``(rows, cols)``; coordinates are ``(row, col)`` with row 0 at the top. ``k`` UAVs
(an array axis) move left/up/right/down all at once from the same start-of-step state, as in
Puente-Castro et al. 2021, section 3.2.4. Rewards follow the published code (Table 1, Eq. 2 as
coded): see ``step``. The API mirrors gymnax: ``reset(key, params)`` and
``step(key, state, actions, params)``, with frozen dataclasses for state and parameters.

``step`` does not auto-reset: the training loop owns episode boundaries (it needs the terminal
state for its metrics). Stepping a finished episode is well defined but meaningless. A task whose
only visitable cells are its start cells is ``covered`` at reset: done at step 0, makespan 0.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxswarm.env.actions import DOWN, LEFT, MOVES, RIGHT, UP  # noqa: F401 (re-exported)

# Reward constants of the published code (Config.py); the paper's Table 1 rounds them.
NEW_CELL_REWARD = 358.736076826821
REVISIT_REWARD = -31.1376955791041
INVALID_REWARD = -225.171111437135

# Action coding of the published code (core.actions: NumPy only, for the host tools).
NUM_ACTIONS = 4


@struct.dataclass
class EnvParams:
    """What defines one coverage task. Shapes are static; numbers are leaves (vmappable)."""

    visitable: jax.Array  # (rows, cols) bool: cells the UAVs may fly over and must cover
    start: jax.Array  # (num_uavs, 2) int32: start cell (row, col) of each UAV
    max_steps: jax.Array  # () int32: step budget (battery), in simultaneous steps
    new_cell_reward: jax.Array = NEW_CELL_REWARD  # base of Eq. 2
    revisit_reward: jax.Array = REVISIT_REWARD
    invalid_reward: jax.Array = INVALID_REWARD

    @property
    def rows(self) -> int:
        return self.visitable.shape[-2]

    @property
    def cols(self) -> int:
        return self.visitable.shape[-1]

    @property
    def num_uavs(self) -> int:
        return self.start.shape[-2]


@struct.dataclass
class EnvState:
    visited: jax.Array  # (rows, cols) bool; start cells count as visited
    positions: jax.Array  # (num_uavs, 2) int32 (row, col)
    step_count: jax.Array  # () int32: simultaneous steps taken this episode
    revisits: jax.Array  # (num_uavs,) int32: revisit counter of each UAV
    valid_actions: jax.Array  # (num_uavs,) int32: actions that discovered a new cell (VA)
    total_actions: jax.Array  # (num_uavs,) int32: actions taken (TA)


def make_params(
    visitable: np.ndarray,
    start: np.ndarray | tuple[int, int],
    num_uavs: int | None = None,
    max_steps: int = 1000,
    **rewards: float,
) -> EnvParams:
    """Validated ``EnvParams`` from host arrays.

    ``start`` is either one ``(row, col)`` shared by all UAVs (then ``num_uavs`` is required) or
    an array ``(num_uavs, 2)``. Raises ``ValueError`` with a one-line message on bad input.
    """
    mask = np.asarray(visitable, dtype=bool)
    if mask.ndim != 2 or mask.shape[0] < 1 or mask.shape[1] < 1:
        raise ValueError(f"visitable mask must be a non-empty 2-D array, got shape {mask.shape}")
    if num_uavs is not None and int(num_uavs) < 1:
        raise ValueError(f"number of UAVs must be at least 1, got {num_uavs}")
    start_raw = np.asarray(start)
    if start_raw.dtype.kind not in "iuf" or not np.all(np.mod(start_raw, 1) == 0):
        raise ValueError(f"start cell must be whole (row, col) numbers, got {start!r}")
    start_arr = start_raw.astype(np.int64)
    if start_arr.shape == (2,):
        if num_uavs is None:
            raise ValueError("num_uavs is required when one start cell is shared by all UAVs")
        start_arr = np.tile(start_arr, (num_uavs, 1))
    if start_arr.ndim != 2 or start_arr.shape[1] != 2:
        raise ValueError(f"start must be (row, col) or (num_uavs, 2), got shape {start_arr.shape}")
    if num_uavs is not None and start_arr.shape[0] != num_uavs:
        raise ValueError(f"{start_arr.shape[0]} start cells given for {num_uavs} UAVs")
    if start_arr.shape[0] < 1:
        raise ValueError("number of UAVs must be at least 1")
    rows, cols = mask.shape
    for row, col in start_arr:
        if not (0 <= row < rows and 0 <= col < cols):
            raise ValueError(f"start cell ({row}, {col}) is outside the {rows}x{cols} grid")
        if not mask[row, col]:
            raise ValueError(f"start cell ({row}, {col}) is not visitable")
    if max_steps != int(max_steps) or int(max_steps) < 1:
        raise ValueError(f"step budget (max_steps) must be a whole number >= 1, got {max_steps}")
    defaults = {
        "new_cell_reward": NEW_CELL_REWARD,
        "revisit_reward": REVISIT_REWARD,
        "invalid_reward": INVALID_REWARD,
    }
    unknown = set(rewards) - set(defaults)
    if unknown:
        raise ValueError(f"unknown reward names: {sorted(unknown)}")
    # every reward a float32 leaf, given or not: one compilation, and a sweep can vmap over them
    values = {
        name: jnp.asarray(value, jnp.float32) for name, value in {**defaults, **rewards}.items()
    }
    return EnvParams(
        visitable=jnp.asarray(mask),
        start=jnp.asarray(start_arr, dtype=jnp.int32),
        max_steps=jnp.asarray(int(max_steps), dtype=jnp.int32),
        **values,
    )


def square_params(rows: int, cols: int, num_uavs: int, max_steps: int = 1000) -> EnvParams:
    """The paper's experiments: an all-visitable ``rows x cols`` map, every UAV starts at (0, 0)."""
    if rows < 1 or cols < 1:
        raise ValueError(f"map must be at least 1x1, got {rows}x{cols}")
    return make_params(np.ones((rows, cols), bool), (0, 0), num_uavs, max_steps)


def reset(key: chex.PRNGKey, params: EnvParams) -> tuple[jax.Array, EnvState]:
    """Start an episode: every UAV at its start cell, start cells visited. ``key`` is unused."""
    del key  # the start is fixed by the task
    k = params.num_uavs
    visited = jnp.zeros_like(params.visitable).at[params.start[:, 0], params.start[:, 1]].set(True)
    state = EnvState(
        visited=visited,
        positions=params.start,
        step_count=jnp.zeros((), jnp.int32),
        revisits=jnp.zeros((k,), jnp.int32),
        valid_actions=jnp.zeros((k,), jnp.int32),
        total_actions=jnp.zeros((k,), jnp.int32),
    )
    return get_obs(state, params), state


def step(
    key: chex.PRNGKey,
    state: EnvState,
    actions: jax.Array,
    params: EnvParams,
    active: jax.Array | None = None,
) -> tuple[jax.Array, EnvState, jax.Array, jax.Array, dict[str, jax.Array]]:
    """Move every UAV at once; ``actions`` (num_uavs,) int: 0 left, 1 up, 2 right, 3 down.

    Per UAV, judged against the start-of-step state:
    - off-grid or non-visitable target: ``invalid_reward``, the UAV stays;
    - visited target: its revisit counter grows by one, reward ``revisit_reward - counter / (rows
      * cols)`` (the counter after this revisit, as the published code);
    - new target: ``new_cell_reward * (1 + max(rows, cols) / U)``, ``U`` = visitable cells
      unvisited at the start of the step. Two UAVs entering the same new cell both get it.

    ``active`` (num_uavs,) bool, default all: a UAV that is not active sits the step out. It
    stays, gets reward 0 and no action is counted for it (the published code ends a step as soon
    as the map is covered, so the later UAVs of that step do not act).

    Returns ``(obs, state, rewards (num_uavs,), done, info)``; ``done`` when every visitable cell
    is visited or the step budget is spent. ``key`` is unused (transitions are deterministic).
    """
    del key
    chex.assert_shape(actions, (params.num_uavs,))
    unvisited = num_unvisited(state.visited, params)
    move = jax.vmap(judge_move, in_axes=(None, 0, 0, 0, None, None))(
        state.visited, state.positions, actions, state.revisits, unvisited, params
    )
    if active is not None:
        chex.assert_shape(active, (params.num_uavs,))
        sit = ~active
        move = Move(
            position=jnp.where(sit[:, None], state.positions, move.position),
            allowed=move.allowed & active,
            new_cell=move.new_cell & active,
            reward=jnp.where(active, move.reward, 0.0),
            revisits=jnp.where(active, move.revisits, state.revisits),
        )
    allowed, new_cell, rewards, revisits = move.allowed, move.new_cell, move.reward, move.revisits
    revisit = allowed & ~new_cell
    positions = move.position
    visited = state.visited.at[positions[:, 0], positions[:, 1]].set(True)
    acted = jnp.ones_like(new_cell) if active is None else active
    state = EnvState(
        visited=visited,
        positions=positions,
        step_count=state.step_count + 1,
        revisits=revisits,
        valid_actions=state.valid_actions + new_cell.astype(jnp.int32),
        total_actions=state.total_actions + acted.astype(jnp.int32),
    )
    is_covered = covered(state, params)
    done = is_covered | (state.step_count >= params.max_steps)
    info = {
        "new_cell": new_cell,
        "revisit": revisit,
        "invalid": ~allowed & acted,
        "covered": is_covered,
        "coverage": coverage(state, params),
    }
    return get_obs(state, params), state, rewards, done, info


class Move(struct.PyTreeNode):
    """Outcome of one UAV's action against the start-of-step state."""

    position: jax.Array  # (2,) int32: cell after the move (unchanged when not allowed)
    allowed: jax.Array  # () bool: target on the grid and visitable
    new_cell: jax.Array  # () bool: target not visited at the start of the step
    reward: jax.Array  # () float32
    revisits: jax.Array  # () int32: this UAV's revisit counter after the move


def num_unvisited(visited: jax.Array, params: EnvParams) -> jax.Array:
    """``U``: visitable cells not yet visited (int32 scalar)."""
    return jnp.sum(params.visitable & ~visited, dtype=jnp.int32)


def covered(state: EnvState, params: EnvParams) -> jax.Array:
    """() bool: every visitable cell visited; true at reset when only the start cells are
    visitable (the episode is done at step 0: rollouts start from ``covered(reset state)``)."""
    return num_unvisited(state.visited, params) == 0


def judge_move(
    visited: jax.Array,
    position: jax.Array,
    action: jax.Array,
    revisits: jax.Array,
    unvisited: jax.Array,
    params: EnvParams,
) -> Move:
    """One UAV's move and reward (unbatched; see ``step`` for the rules).

    ``visited`` (rows, cols) and ``unvisited`` (``U``) are those of the start of the step, so the
    learner can judge each UAV's move on its own, exactly as ``step`` does for all of them.
    """
    rows, cols = params.rows, params.cols
    known = (action >= 0) & (action < NUM_ACTIONS)  # any other code is an invalid move
    target = position + jnp.asarray(MOVES)[jnp.clip(action, 0, NUM_ACTIONS - 1)]  # (2,)
    in_grid = (target[0] >= 0) & (target[0] < rows) & (target[1] >= 0) & (target[1] < cols)
    in_grid &= known
    row_c, col_c = jnp.clip(target[0], 0, rows - 1), jnp.clip(target[1], 0, cols - 1)
    allowed = in_grid & params.visitable[row_c, col_c]
    new_cell = allowed & ~visited[row_c, col_c]
    revisit = allowed & ~new_cell
    revisits = revisits + revisit.astype(jnp.int32)
    new_reward = params.new_cell_reward * (1.0 + max(rows, cols) / jnp.maximum(unvisited, 1))
    revisit_reward = params.revisit_reward - revisits / (rows * cols)
    reward = jnp.where(
        new_cell, new_reward, jnp.where(revisit, revisit_reward, params.invalid_reward)
    )
    return Move(
        position=jnp.where(allowed, target, position),
        allowed=allowed,
        new_cell=new_cell,
        reward=reward.astype(jnp.float32),
        revisits=revisits,
    )


def occupancy(positions: jax.Array, like: jax.Array) -> jax.Array:
    """``like``-shaped (rows, cols) bool: cells holding at least one of ``positions`` (n, 2)."""
    return jnp.zeros_like(like, dtype=jnp.bool_).at[positions[:, 0], positions[:, 1]].set(True)


def positions_map(state: EnvState, params: EnvParams) -> jax.Array:
    """``(rows, cols)`` bool: cells holding at least one UAV now."""
    return occupancy(state.positions, params.visitable)


def get_obs(state: EnvState, params: EnvParams) -> jax.Array:
    """The paper's stacked maps, ``(rows, cols, 3)`` float32: visited, UAV positions, visitable."""
    maps = (state.visited, positions_map(state, params), params.visitable)
    return jnp.stack(maps, axis=-1).astype(jnp.float32)


def coverage(state: EnvState, params: EnvParams) -> jax.Array:
    """Fraction of visitable cells visited, in [0, 1]."""
    total = jnp.sum(params.visitable)
    return jnp.sum(state.visited & params.visitable) / jnp.maximum(total, 1)


def num_visitable(params: EnvParams) -> jax.Array:
    return jnp.sum(params.visitable)
