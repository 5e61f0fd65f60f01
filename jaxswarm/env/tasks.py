"""Coverage tasks on a padded canvas: a pure sampler and the fixed Table 2 maps (jnp only).

A ``Task`` is an ``env.EnvParams`` on a static ``(rows, cols)`` canvas with ``max_uavs`` UAV slots,
plus an ``active`` mask: how many UAVs fly is a traced value, so tasks of 1..max_uavs UAVs share
one compilation. Inactive UAVs are parked on the start cell and never act, move or count
(``swarm.step`` enforces it). Cells outside the sampled size, holes, no-fly blocks and cells not
4-connected to the start are all non-visitable: they never count for coverage or the bound.

Both modes run the same code path: ``"fixed"`` replaces the random draws by the map's constants.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxswarm.env import env


@dataclass(frozen=True)
class TaskSpec:
    """Static description of the task distribution (Python numbers: changing one recompiles)."""

    mode: Literal["fixed", "sampled"] = "fixed"
    rows: int = 9  # canvas rows; "fixed": the map's rows
    cols: int = 9  # canvas cols; "fixed": the map's cols
    max_uavs: int = 3  # UAV slots
    num_uavs: int = 1  # "fixed": UAVs flying (<= max_uavs)
    start: tuple[int, int] = (0, 0)  # "fixed": start cell of every UAV
    min_rows: int = 2  # "sampled": smallest map
    min_cols: int = 2
    max_hole_fraction: float = 0.15  # "sampled": holes drawn per cell with p ~ U(0, this)
    max_blocks: int = 2  # "sampled": no-fly rectangles, each present with probability 1/2
    max_block_size: int = 3  # "sampled": edge of a no-fly rectangle, 1..this
    budget_factor: float = 4.0  # step budget = ceil(budget_factor * ceil((N - 1) / k))

    def __post_init__(self) -> None:
        if self.mode not in ("fixed", "sampled"):
            raise ValueError(f"task mode must be fixed or sampled, got {self.mode!r}")
        if min(self.rows, self.cols, self.max_uavs, self.num_uavs) < 1:
            raise ValueError("rows, cols, max_uavs and num_uavs must be at least 1")
        if self.num_uavs > self.max_uavs:
            raise ValueError(f"num_uavs {self.num_uavs} exceeds max_uavs {self.max_uavs}")
        if not (0 <= self.start[0] < self.rows and 0 <= self.start[1] < self.cols):
            raise ValueError(f"start {self.start} is outside the {self.rows}x{self.cols} map")
        fits = 1 <= self.min_rows <= self.rows and 1 <= self.min_cols <= self.cols
        if self.mode == "sampled" and not fits:
            raise ValueError("min_rows/min_cols must be in 1..rows/cols")
        if not 0.0 <= self.max_hole_fraction < 1.0 or self.budget_factor < 1.0:
            raise ValueError("max_hole_fraction must be in [0, 1) and budget_factor >= 1")


@struct.dataclass
class Task:
    """One task; batched tasks add leading axes to every leaf."""

    env: env.EnvParams  # visitable (rows, cols) bool, start (max_uavs, 2), max_steps ()
    active: jax.Array  # (max_uavs,) bool: UAV slots that fly

    @property
    def num_uavs(self) -> jax.Array:
        return jnp.sum(self.active, axis=-1, dtype=jnp.int32)


def _grow(mask: jax.Array) -> jax.Array:
    """One 4-neighbour dilation of a (rows, cols) bool mask."""
    down = jnp.pad(mask[:-1], ((1, 0), (0, 0)))
    up = jnp.pad(mask[1:], ((0, 1), (0, 0)))
    right = jnp.pad(mask[:, :-1], ((0, 0), (1, 0)))
    left = jnp.pad(mask[:, 1:], ((0, 0), (0, 1)))
    return mask | down | up | right | left


def reachable(visitable: jax.Array, start: jax.Array) -> jax.Array:
    """``(rows, cols)`` bool: visitable cells 4-connected to ``start`` (2,) (flood fill)."""
    seed = jnp.zeros_like(visitable).at[start[0], start[1]].set(True) & visitable

    def cond(carry):
        return carry[1]

    def body(carry):
        mask, _ = carry
        grown = _grow(mask) & visitable
        return grown, jnp.any(grown != mask)

    mask, _ = jax.lax.while_loop(cond, body, (seed, jnp.ones((), bool)))
    return mask


_reachable = jax.jit(reachable)


def counting_bound(task: Task) -> jax.Array:
    """``ceil((N - 1) / k)``: each step adds at most ``k`` cells to the one start cell (int32)."""
    cells = jnp.sum(task.env.visitable, axis=(-2, -1), dtype=jnp.int32)
    k = jnp.maximum(task.num_uavs, 1)
    return (jnp.maximum(cells - 1, 0) + k - 1) // k


def _make_task(spec: TaskSpec, visitable, start, num_uavs) -> Task:
    """Flood-fill from ``start`` (2,), park every slot on it, and set the step budget."""
    visitable = reachable(visitable, start)
    active = jnp.arange(spec.max_uavs) < num_uavs
    starts = jnp.broadcast_to(start, (spec.max_uavs, 2)).astype(jnp.int32)
    params = env.EnvParams(
        visitable=visitable,
        start=starts,
        max_steps=jnp.zeros((), jnp.int32),
        # float32 leaves, as env.make_params makes them: one pytree structure for all tasks
        new_cell_reward=jnp.asarray(env.NEW_CELL_REWARD, jnp.float32),
        revisit_reward=jnp.asarray(env.REVISIT_REWARD, jnp.float32),
        invalid_reward=jnp.asarray(env.INVALID_REWARD, jnp.float32),
    )
    task = Task(env=params, active=active)
    budget = jnp.ceil(spec.budget_factor * counting_bound(task)).astype(jnp.int32)
    return task.replace(env=params.replace(max_steps=jnp.maximum(budget, 1)))


def sample_task(key: jax.Array, spec: TaskSpec) -> Task:
    """A task on the ``spec.rows x spec.cols`` canvas (pure; vmap over keys)."""
    rows, cols = spec.rows, spec.cols
    r = jnp.arange(rows)[:, None]
    c = jnp.arange(cols)[None, :]
    if spec.mode == "fixed":
        inside = jnp.ones((rows, cols), bool)
        start = jnp.asarray(spec.start, jnp.int32)
        return _make_task(spec, inside, start, spec.num_uavs)

    k_rows, k_cols, k_frac, k_holes, k_blocks, k_start, k_uavs = jax.random.split(key, 7)
    size_r = jax.random.randint(k_rows, (), spec.min_rows, rows + 1)
    size_c = jax.random.randint(k_cols, (), spec.min_cols, cols + 1)
    inside = (r < size_r) & (c < size_c)
    fraction = jax.random.uniform(k_frac, (), maxval=spec.max_hole_fraction)
    holes = jax.random.bernoulli(k_holes, fraction, (rows, cols))
    blocked = holes
    for k_block in jax.random.split(k_blocks, spec.max_blocks):
        k_on, k_size, k_corner = jax.random.split(k_block, 3)
        edge = jax.random.randint(k_size, (2,), 1, spec.max_block_size + 1)
        corner = jax.random.randint(k_corner, (2,), 0, jnp.stack([size_r, size_c]))
        block = (r >= corner[0]) & (r < corner[0] + edge[0])
        block &= (c >= corner[1]) & (c < corner[1] + edge[1])
        blocked |= block & jax.random.bernoulli(k_on, 0.5)
    # the start is drawn among the cells inside the map and forced visitable, so it always is
    flat = jax.random.categorical(k_start, jnp.where(inside, 0.0, -jnp.inf).reshape(-1))
    start = jnp.stack([flat // cols, flat % cols]).astype(jnp.int32)
    visitable = inside & ~blocked
    visitable = visitable.at[start[0], start[1]].set(True)
    num_uavs = jax.random.randint(k_uavs, (), 1, spec.max_uavs + 1)
    return _make_task(spec, visitable, start, num_uavs)


def task_from_params(params: env.EnvParams, spec: TaskSpec) -> Task:
    """Host-side: an ``EnvParams`` (any map that fits the canvas, one shared start or several)
    padded into ``spec``'s canvas, keeping its ``max_steps``. Raises ``ValueError`` on misfit."""
    rows, cols = params.rows, params.cols
    k = params.num_uavs
    if rows > spec.rows or cols > spec.cols:
        raise ValueError(f"a {rows}x{cols} map does not fit the {spec.rows}x{spec.cols} canvas")
    if k > spec.max_uavs:
        raise ValueError(f"{k} UAVs exceed the {spec.max_uavs} UAV slots of the network")
    visitable = np.zeros((spec.rows, spec.cols), bool)
    visitable[:rows, :cols] = np.asarray(params.visitable)
    start = np.asarray(params.start, np.int32)
    starts = np.concatenate([start, np.repeat(start[:1], spec.max_uavs - k, axis=0)])
    # cells unreachable from every start never count; the flood fill runs on the host here
    reach = np.zeros_like(visitable)
    for s in start:
        reach |= np.asarray(_reachable(jnp.asarray(visitable), jnp.asarray(s)))
    return Task(
        env=params.replace(
            visitable=jnp.asarray(reach),
            start=jnp.asarray(starts),
            max_steps=jnp.asarray(params.max_steps, jnp.int32),
            new_cell_reward=jnp.asarray(params.new_cell_reward, jnp.float32),
            revisit_reward=jnp.asarray(params.revisit_reward, jnp.float32),
            invalid_reward=jnp.asarray(params.invalid_reward, jnp.float32),
        ),
        active=jnp.arange(spec.max_uavs) < k,
    )


def table2_tasks(spec: TaskSpec) -> list[tuple[str, Task]]:
    """The Table 2 rows (n x n, n = 5..9, 1..3 UAVs from (0, 0)) that fit ``spec``'s canvas and
    UAV slots, with the step budget of ``spec.budget_factor``."""
    out = []
    for n in range(5, 10):
        for k in range(1, 4):
            if n > spec.rows or n > spec.cols or k > spec.max_uavs:
                continue
            budget = int(np.ceil(spec.budget_factor * -(-(n * n - 1) // k)))
            params = env.square_params(n, n, k, max_steps=budget)
            out.append((f"{n}x{n}/{k}", task_from_params(params, spec)))
    return out
