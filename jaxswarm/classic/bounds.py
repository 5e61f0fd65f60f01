"""Makespan lower bounds of the coverage task, and the grid graph they share with the planners.

Host-only NumPy/Python. The task is the environment's (``jaxswarm.env.env``): a ``(rows, cols)``
bool mask of visitable cells, ``k`` UAVs starting at one shared ``(row, col)`` cell or at
``(k, 2)`` per-UAV cells, moving one cell per step, all at once. Cells no start can reach
(4-connected) are ignored. A bound is in simultaneous steps (moves of the longest path).

- ``makespan_lower_bound(N, k, s)``: the counting bound from cell counts alone, ``ceil((N - s) /
  k)`` (each step adds at most ``k`` new cells);
- ``lower_bounds``: counting, dead ends, BFS distance, reach (counting and distance together),
  grid colouring (parity) and reach per colour on a mask; ``lower_bound`` is their maximum.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from jaxswarm.env.actions import MOVES


class BaselineInputError(ValueError):
    """Bad input to a classic planner (one line naming the input and what to fix)."""


def makespan_lower_bound(num_cells: int, num_uavs: int, num_starts: int = 1) -> int:
    """k UAVs add at most k new cells per step: makespan >= ceil((N - starts) / k)."""
    return math.ceil(max(num_cells - num_starts, 0) / num_uavs)


# --------------------------------------------------------------------------- input and grid


@dataclass(frozen=True)
class Grid:
    """Reachable cells as a graph on flat indices ``row * cols + col``."""

    rows: int
    cols: int
    reachable: np.ndarray  # (rows, cols) bool
    nbrs: tuple[tuple[tuple[int, int], ...], ...]  # per flat cell: ((action, flat neighbour), ...)

    def rc(self, flat: int) -> tuple[int, int]:
        return divmod(flat, self.cols)


def check_inputs(
    visitable: np.ndarray, start: np.ndarray | tuple[int, int], num_uavs: int | None
) -> tuple[np.ndarray, np.ndarray]:
    """``(mask (rows, cols) bool, starts (k, 2) int64)`` or ``BaselineInputError``."""
    mask = np.asarray(visitable)
    if mask.ndim != 2 or mask.shape[0] < 1 or mask.shape[1] < 1:
        raise BaselineInputError(
            f"visitable must be a non-empty 2-D (rows, cols) mask, got shape {mask.shape}"
        )
    mask = mask.astype(bool)
    if not mask.any():
        raise BaselineInputError("visitable mask has no visitable cell; mark at least one True")
    starts = np.asarray(start)
    if not np.issubdtype(starts.dtype, np.integer) and not np.all(np.mod(starts, 1) == 0):
        raise BaselineInputError(f"start cells must be integer (row, col), got {start!r}")
    starts = starts.astype(np.int64)
    if num_uavs is not None and (int(num_uavs) != num_uavs or num_uavs < 1):
        raise BaselineInputError(f"num_uavs must be an integer >= 1, got {num_uavs!r}")
    if starts.shape == (2,):
        if num_uavs is None:
            raise BaselineInputError("num_uavs is required when one start cell is shared")
        starts = np.tile(starts, (int(num_uavs), 1))
    if starts.ndim != 2 or starts.shape[1] != 2 or starts.shape[0] < 1:
        raise BaselineInputError(
            f"start must be (row, col) or (num_uavs, 2), num_uavs >= 1; got shape {starts.shape}"
        )
    if num_uavs is not None and starts.shape[0] != num_uavs:
        raise BaselineInputError(f"{starts.shape[0]} start cells given for num_uavs={num_uavs}")
    rows, cols = mask.shape
    for row, col in starts:
        if not (0 <= row < rows and 0 <= col < cols):
            raise BaselineInputError(f"start cell ({row}, {col}) is outside the {rows}x{cols} grid")
        if not mask[row, col]:
            raise BaselineInputError(
                f"start cell ({row}, {col}) is not visitable; pick a True cell"
            )
    return mask, starts


def flood(mask: np.ndarray, sources: list[int]) -> np.ndarray:
    """``(rows * cols,)`` int64 BFS distance over visitable cells from ``sources``; -1 if none."""
    rows, cols = mask.shape
    flat_mask = mask.ravel()
    dist = np.full(rows * cols, -1, dtype=np.int64)
    queue = deque()
    for s in sources:
        if dist[s] < 0:
            dist[s] = 0
            queue.append(s)
    while queue:
        cur = queue.popleft()
        row, col = divmod(cur, cols)
        nd = dist[cur] + 1
        for nxt, ok in (
            (cur - 1, col > 0),
            (cur - cols, row > 0),
            (cur + 1, col < cols - 1),
            (cur + cols, row < rows - 1),
        ):
            if ok and flat_mask[nxt] and dist[nxt] < 0:
                dist[nxt] = nd
                queue.append(nxt)
    return dist


def build_grid(mask: np.ndarray, starts: np.ndarray) -> Grid:
    """The graph of the cells of ``mask`` reachable from ``starts`` ``(k, 2)``; each cell's
    neighbours in action order."""
    rows, cols = mask.shape
    flat_starts = [int(r * cols + c) for r, c in starts]
    reach = (flood(mask, flat_starts) >= 0).reshape(rows, cols)
    flat = reach.ravel()
    nbrs = []
    for cell in range(rows * cols):
        row, col = divmod(cell, cols)
        out = []
        if flat[cell]:
            for action, (dr, dc) in enumerate(MOVES.tolist()):
                r2, c2 = row + dr, col + dc
                if 0 <= r2 < rows and 0 <= c2 < cols and flat[r2 * cols + c2]:
                    out.append((action, r2 * cols + c2))
        nbrs.append(tuple(out))
    return Grid(rows, cols, reach, tuple(nbrs))


def reachable_mask(visitable: np.ndarray, start: np.ndarray | tuple[int, int]) -> np.ndarray:
    """``(rows, cols)`` bool: visitable cells 4-connected to some start cell."""
    mask, starts = check_inputs(visitable, start, None if np.ndim(start) == 2 else 1)
    return build_grid(mask, starts).reachable.copy()


# --------------------------------------------------------------------------- lower bounds


def lower_bounds(
    visitable: np.ndarray, start: np.ndarray | tuple[int, int], num_uavs: int | None = None
) -> dict[str, int]:
    """Named makespan lower bounds (steps); each is valid on its own.

    With ``N`` reachable cells, ``s`` distinct start cells and ``k`` UAVs:
    - ``counting``: each step adds at most ``k`` cells: ``ceil((N - s) / k)``;
    - ``dead_end``: a non-start cell with one reachable neighbour that is not a UAV's last cell
      is left by a move onto a visited cell; with ``L`` of them, ``ceil((N - s + max(0, L - k)) /
      k)``;
    - ``distance``: the largest BFS distance from the nearest start;
    - ``reach``: after ``t`` steps every visited cell lies within BFS distance ``t`` of a start,
      and each step adds at most ``k`` cells, so the visited count obeys ``V_0 = s``, ``V_t <=
      min(V_{t-1} + k, D_t)`` with ``D_t`` the cells within distance ``t``; the least ``T`` with
      ``V_T = N``. It is never below ``counting`` or ``distance``, and above both where the UAVs
      start in a corner: 3 UAVs from a corner of 5x5 add 2, 3 and 4 cells in their first
      three steps, so 9 steps where counting gives 8;
    - ``parity``: the grid is two-coloured and a UAV alternates colours, so in ``T`` moves it
      lands ``ceil(T / 2)`` times on the other colour and ``floor(T / 2)`` times on its own; the
      least ``T`` giving enough landings on both colours;
    - ``colour_reach``: reach per colour. At step ``t`` a UAV lands on one colour only, and only
      on cells within distance ``t``, so each colour's visited count grows by at most the UAVs
      landing on it and never past its cells within ``t``. Never below ``reach`` or ``parity``;
      3 UAVs from a corner of 6x6 can land on only 2 new cells at step 1, so that colour's 18
      cells need 7 odd steps: 13, where the others give 12.
    """
    mask, starts = check_inputs(visitable, start, num_uavs)
    grid = build_grid(mask, starts)
    k = starts.shape[0]
    cols = grid.cols
    start_cells = {int(r * cols + c) for r, c in starts}
    reach_flat = np.flatnonzero(grid.reachable.ravel())
    n_cells = reach_flat.size
    s = len(start_cells)
    todo = n_cells - s

    leaves = sum(1 for c in reach_flat if len(grid.nbrs[c]) == 1 and int(c) not in start_cells)
    dist = flood(grid.reachable, sorted(start_cells))
    within = np.bincount(dist[reach_flat])  # cells at each distance from the nearest start
    reach, visited = 0, s
    while visited < n_cells:
        reach += 1
        visited = min(visited + k, int(within[: reach + 1].sum()))

    colour = (reach_flat // cols + reach_flat % cols) % 2
    is_start = np.isin(reach_flat, list(start_cells))
    need = [int(np.sum((colour == c) & ~is_start)) for c in (0, 1)]
    on_colour = [int(np.sum((starts.sum(axis=1) % 2) == c)) for c in (0, 1)]
    parity = 0
    while True:
        own, other = parity // 2, (parity + 1) // 2
        if all(need[c] <= on_colour[c] * own + on_colour[1 - c] * other for c in (0, 1)):
            break
        parity += 1

    # both at once: at step t the UAVs that started on colour s land on colour (s + t) % 2, and
    # a cell visited by then lies within distance t of a start, so per colour c the visited
    # count obeys W_c(t) <= min(W_c(t-1) + (UAVs landing on c at t), cells of c within t)
    cells = [np.bincount(dist[reach_flat][colour == c], minlength=within.size) for c in (0, 1)]
    total = [int(cells[c].sum()) for c in (0, 1)]
    seen = [int(np.sum((colour == c) & is_start)) for c in (0, 1)]
    colour_reach = 0
    while seen != total:
        colour_reach += 1
        for c in (0, 1):
            landing = on_colour[(c + colour_reach) % 2]
            seen[c] = min(seen[c] + landing, int(cells[c][: colour_reach + 1].sum()))

    return {
        "counting": makespan_lower_bound(int(n_cells), k, s),
        "dead_end": -(-(todo + max(0, leaves - k)) // k),
        "distance": int(dist.max()),
        "reach": reach,
        "parity": parity,
        "colour_reach": colour_reach,
    }


def lower_bound(
    visitable: np.ndarray, start: np.ndarray | tuple[int, int], num_uavs: int | None = None
) -> int:
    """The largest of ``lower_bounds`` (steps)."""
    return max(lower_bounds(visitable, start, num_uavs).values())
