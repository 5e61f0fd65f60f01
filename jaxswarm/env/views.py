"""UAV-centred observations (pure jnp, one UAV; vmap over UAVs and envs at the call site).

Each UAV sees the grid shifted so that its own cell sits at the centre of the canvas. Channels:

- 0: unvisited visitable cells (1.0), everything else 0.0;
- 1: cells it may not enter: outside the grid, holes, no-fly (1.0);
- 2: the other active UAVs, as a count per cell.

``"full"``: a ``(2 rows - 1, 2 cols - 1, 3)`` canvas shows the whole field from any cell.
``"crop+pooled"``: a ``(2 r + 1, 2 r + 1, 3)`` crop of radius ``view_radius`` around the UAV, plus
the UAV-centred canvas of the whole field mean-pooled to ``(pooled_size, pooled_size, 3)``, so the
far frontier stays visible at a fixed input size whatever the field's size. With
``pooled = "mean+max"`` the pooled map gains a fourth channel, the block's maximum of channel 0:
1.0 wherever a block holds any unvisited cell, so the last few cells of a large field do not fade
to a mean of a few hundredths.

With ``guide = "frontier"`` the observation also carries four flags, one per move (left, up,
right, down): 1.0 where the move enters a visitable cell whose path distance (through visitable
cells) to the nearest unvisited cell is shorter than the UAV's own (``frontier_guide``). It is a
hand-made input: following its first flag is the nearest-frontier heuristic, so a learner that
uses it must be judged beside that heuristic (``guide_q``) as well as the classic planner.

The observation vector is the flattened view(s), then the guide's four flags if any, then a
one-hot of the UAV's index (``max_uavs`` wide): UAVs that start on one cell see identical views,
and without it a shared greedy policy never separates them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import jax
import jax.numpy as jnp

NUM_CHANNELS = 3
UNVISITED, BLOCKED, OTHERS = 0, 1, 2
# what a channel reads outside the grid
_PAD_VALUES = (0.0, 1.0, 0.0)


@dataclass(frozen=True)
class ViewSpec:
    """Static description of the observation (Python ints: changing one recompiles)."""

    mode: Literal["full", "crop+pooled"] = "full"
    view_radius: int = 4  # crop+pooled: crop of (2 r + 1) x (2 r + 1) cells
    pooled_size: int = 5  # crop+pooled: pooled map of P x P blocks (P odd keeps the UAV central)
    max_uavs: int = 3  # width of the UAV-index one-hot
    pooled: Literal["mean", "mean+max"] = "mean"  # crop+pooled: "mean+max" adds max(unvisited)
    guide: Literal["none", "frontier"] = "none"  # "frontier": 4 flags, moves toward the frontier

    def __post_init__(self) -> None:
        if self.mode not in ("full", "crop+pooled"):
            raise ValueError(f"view mode must be full or crop+pooled, got {self.mode!r}")
        if self.pooled not in ("mean", "mean+max"):
            raise ValueError(f"pooled must be mean or mean+max, got {self.pooled!r}")
        if self.guide not in ("none", "frontier"):
            raise ValueError(f"guide must be none or frontier, got {self.guide!r}")
        if self.view_radius < 1 or self.pooled_size < 1 or self.pooled_size % 2 == 0:
            raise ValueError("view_radius must be >= 1 and pooled_size odd and >= 1")
        if self.max_uavs < 1:
            raise ValueError(f"max_uavs must be at least 1, got {self.max_uavs}")


def field_maps(
    visitable: jax.Array, visited: jax.Array, positions: jax.Array, active: jax.Array, uav
) -> jax.Array:
    """``(rows, cols, 3)`` float32 channels of the grid as seen by ``uav`` (not yet centred).

    ``visitable``/``visited`` (rows, cols) bool; ``positions`` (k, 2) int32; ``active`` (k,) bool.
    """
    visitable, visited, positions, active = map(
        jnp.asarray, (visitable, visited, positions, active)
    )
    rows, cols = visitable.shape
    unvisited = visitable & ~visited
    weight = active.astype(jnp.float32)
    others = jnp.zeros((rows, cols), jnp.float32).at[positions[:, 0], positions[:, 1]].add(weight)
    others = others.at[positions[uav, 0], positions[uav, 1]].add(-weight[uav])
    return jnp.stack([unvisited.astype(jnp.float32), (~visitable).astype(jnp.float32), others], -1)


def centred_window(maps: jax.Array, position: jax.Array, half_rows: int, half_cols: int):
    """``(2 half_rows + 1, 2 half_cols + 1, ch)`` window of ``maps`` centred on ``position``.

    Cells beyond the grid read the channel's outside value (blocked for channel 1).
    """
    channels = [
        jnp.pad(maps[..., c], ((half_rows, half_rows), (half_cols, half_cols)), constant_values=v)
        for c, v in enumerate(_PAD_VALUES)
    ]
    padded = jnp.stack(channels, -1)
    # grid cell (row, col) sits at padded (row + half_rows, col + half_cols): slicing from
    # (row, col) puts it at the centre; the slice never reaches past the padding, so no clamping
    size = (2 * half_rows + 1, 2 * half_cols + 1, maps.shape[-1])
    return jax.lax.dynamic_slice(padded, (position[0], position[1], 0), size)


def pool_blocks(rows: int, cols: int, pooled_size: int) -> tuple[int, int]:
    """Odd block edge (rows, cols) so that ``pooled_size`` blocks cover the full canvas."""

    def odd_ceil(n: int) -> int:
        b = max(1, math.ceil(n / pooled_size))
        return b if b % 2 else b + 1

    return odd_ceil(2 * rows - 1), odd_ceil(2 * cols - 1)


def full_view(maps: jax.Array, position: jax.Array) -> jax.Array:
    """``(2 rows - 1, 2 cols - 1, 3)``: the whole field, centred on ``position``."""
    rows, cols = maps.shape[:2]
    return centred_window(maps, position, rows - 1, cols - 1)


def pooled_view(
    maps: jax.Array, position: jax.Array, pooled_size: int, pooled: str = "mean"
) -> jax.Array:
    """``(P, P, 3)``: the centred canvas of the whole field, mean-pooled in odd blocks;
    ``(P, P, 4)`` with ``pooled = "mean+max"``: channel 3 is the block maximum of channel 0."""
    rows, cols = maps.shape[:2]
    block_r, block_c = pool_blocks(rows, cols, pooled_size)
    # odd * odd blocks: the centre cell is the centre of the central block
    window = centred_window(
        maps, position, (pooled_size * block_r - 1) // 2, (pooled_size * block_c - 1) // 2
    )
    blocks = window.reshape(pooled_size, block_r, pooled_size, block_c, maps.shape[-1])
    mean = blocks.mean(axis=(1, 3))
    if pooled == "mean":
        return mean
    return jnp.concatenate([mean, blocks[..., UNVISITED : UNVISITED + 1].max(axis=(1, 3))], -1)


def frontier_distance(visitable: jax.Array, visited: jax.Array) -> jax.Array:
    """``(rows, cols)`` int32: each visitable cell's path distance to the nearest unvisited
    visitable cell, in moves through visitable cells; ``rows * cols`` (unreachable) on blocked
    cells, on cells cut off from every unvisited one, and everywhere once all are visited.

    A multi-source breadth-first search as repeated relaxation until nothing changes (at most
    ``rows * cols`` rounds; under vmap, as many as the slowest map needs).
    """
    visitable, visited = jnp.asarray(visitable), jnp.asarray(visited)
    rows, cols = visitable.shape
    far = rows * cols
    start = jnp.where(visitable & ~visited, 0, far).astype(jnp.int32)

    def relax(carry):
        dist, _, rounds = carry
        padded = jnp.pad(dist, 1, constant_values=far)
        near = jnp.minimum(
            jnp.minimum(padded[:-2, 1:-1], padded[2:, 1:-1]),
            jnp.minimum(padded[1:-1, :-2], padded[1:-1, 2:]),
        )
        new = jnp.where(visitable, jnp.minimum(dist, jnp.minimum(near + 1, far)), far)
        return new, jnp.any(new != dist), rounds + 1

    def go_on(carry):
        _, changed, rounds = carry
        return changed & (rounds < far)

    dist, _, _ = jax.lax.while_loop(go_on, relax, (start, jnp.array(True), jnp.array(0)))
    return dist


def frontier_guide(visitable: jax.Array, visited: jax.Array, position: jax.Array) -> jax.Array:
    """``(4,)`` float32, moves in ``env.MOVES`` order (left, up, right, down): 1.0 where the move
    enters a visitable cell nearer (``frontier_distance``) to an unvisited cell than
    ``position``; all 0.0 once every reachable cell is visited."""
    visitable = jnp.asarray(visitable)
    rows, cols = visitable.shape
    dist = frontier_distance(visitable, visited)
    # the four neighbours in MOVES order; off the grid reads unreachable
    padded = jnp.pad(dist, 1, constant_values=rows * cols)
    row, col = position[0] + 1, position[1] + 1
    neighbours = jnp.stack(
        [padded[row, col - 1], padded[row - 1, col], padded[row, col + 1], padded[row + 1, col]]
    )
    return (neighbours < padded[row, col]).astype(jnp.float32)


def observe(
    spec: ViewSpec,
    visitable: jax.Array,
    visited: jax.Array,
    positions: jax.Array,
    active: jax.Array,
    uav,
) -> jax.Array:
    """``(obs_size(spec, rows, cols),)`` float32 observation of UAV ``uav`` (unbatched)."""
    maps = field_maps(visitable, visited, positions, active, uav)
    position = jnp.asarray(positions)[uav]
    if spec.mode == "full":
        parts = [full_view(maps, position)]
    else:
        crop = centred_window(maps, position, spec.view_radius, spec.view_radius)
        parts = [crop, pooled_view(maps, position, spec.pooled_size, spec.pooled)]
    if spec.guide == "frontier":
        parts.append(frontier_guide(visitable, visited, position))
    one_hot = jax.nn.one_hot(uav, spec.max_uavs, dtype=jnp.float32)
    return jnp.concatenate([p.reshape(-1) for p in parts] + [one_hot])


def obs_size(spec: ViewSpec, rows: int, cols: int) -> int:
    """Length of ``observe``'s vector on a ``rows x cols`` grid."""
    if spec.mode == "full":
        size = (2 * rows - 1) * (2 * cols - 1) * NUM_CHANNELS
    else:
        pooled_channels = NUM_CHANNELS + (spec.pooled == "mean+max")
        size = (2 * spec.view_radius + 1) ** 2 * NUM_CHANNELS
        size += spec.pooled_size**2 * pooled_channels
    return size + GUIDE_SIZE * (spec.guide == "frontier") + spec.max_uavs


GUIDE_SIZE = 4  # one flag per move


def first_flag(flags: jax.Array) -> jax.Array:
    """``(..., 4)``: the first set flag of ``flags`` (``(..., 4)``, 0.0 / 1.0) in ``env.MOVES``
    order, one-hot; all 0.0 where none is set. The nearest-frontier heuristic's own move."""
    return flags * (jnp.cumsum(flags, axis=-1) == 1)


def sees_others(spec: ViewSpec, obs: jax.Array) -> jax.Array:
    """``(...,)`` bool: whether the UAV of observations ``obs`` ``(..., D)`` sees another active
    UAV anywhere on the field, read from the others channel of the part of the view that covers
    the whole canvas (the full view, or the pooled map: ``pool_blocks`` covers it whatever the
    UAV's cell). A UAV of a one-UAV task never does; one of a larger team always does."""
    if spec.mode == "full":
        channels, start = NUM_CHANNELS, 0
        end = obs.shape[-1] - spec.max_uavs - GUIDE_SIZE * (spec.guide == "frontier")
    else:
        channels = NUM_CHANNELS + (spec.pooled == "mean+max")
        start = (2 * spec.view_radius + 1) ** 2 * NUM_CHANNELS
        end = start + spec.pooled_size**2 * channels
    cells = obs[..., start:end].reshape(*obs.shape[:-1], -1, channels)
    return jnp.any(cells[..., OTHERS] > 0, axis=-1)


def guide_q(spec: ViewSpec, obs: jax.Array) -> jax.Array:
    """``(..., 4)``: the guide's flags read back from observations ``(..., D)``, as Q-values: the
    greedy policy on them is the nearest-frontier heuristic (its first flagged move; a UAV with
    none flagged takes the first allowed move). ``spec.guide`` must be ``"frontier"``."""
    if spec.guide != "frontier":
        raise ValueError("guide_q needs guide = frontier")
    end = obs.shape[-1] - spec.max_uavs
    return obs[..., end - GUIDE_SIZE : end]
