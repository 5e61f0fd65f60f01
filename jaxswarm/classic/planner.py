"""Classic (non-learning) coverage planners, host-only NumPy/Python.

The task is the environment's (``jaxswarm.env.env``): a ``(rows, cols)`` bool mask of visitable
cells, ``k`` UAVs starting at one shared ``(row, col)`` cell or at ``(k, 2)`` per-UAV cells, moving
left/up/right/down all at once, one cell per step, onto visitable cells only. Every visitable cell
reachable (4-connected) from a start must be visited by some UAV; cells no start can reach are
ignored. The makespan is the number of simultaneous steps until full coverage, i.e. the longest
path's number of moves (a UAV that has finished simply stops).

Planner (``plan_classic``), deterministic:

1. Single-UAV coverage walks from the start: greedy nearest-unvisited walks. From the current cell
   the walker steps to an unvisited neighbour chosen by a fixed direction priority (a boustrophedon
   sweep: ``[R, L, D, U]`` snakes row by row on a rectangle) or by Warnsdorff's rule (fewest
   unvisited neighbours first, direction priority as tie-break); when no neighbour is unvisited it
   follows a BFS shortest path to the nearest unvisited cell (ties: the sweep order). All eight
   sweep orientations are tried with both rules; holes and concave fields only cost detours.
   Also Spanning Tree Coverage (Gabriely and Rimon 2001): the circumnavigation of a spanning tree
   of the complete 2x2 blocks (four block alignments, BFS/DFS trees), with the cells of partial
   blocks spliced in (pairs beside a tour edge cost nothing, single cells a two-move detour).
2. k UAVs: tour splitting in the family of Frederickson, Hecht and Kim (1978), "Approximation
   algorithms for some routing problems" (k-TSP by splitting one tour), in its open-path form: a
   covering walk is cut into ``k`` contiguous pieces, each flown by one UAV, forward or backward,
   after a BFS shortest path from its start to the nearer end of its piece. The cut minimising the
   largest ``travel + piece length`` is exact for a given walk (binary search on the makespan with
   an interval DP). Walks split: the walks of step 1 (an STC tour through the start splits into
   pieces flown outward from both of its ends), and "two-sided" walks made of two
   walkers growing greedily from the start at once (one walk through the start, like a tour).
   Besides splits, a greedy team (k walkers, each heading to the nearest unclaimed unvisited cell)
   is a candidate. The best makespan wins (ties: the earlier candidate); the search stops at a
   plan meeting the lower bound.
3. Paths are trimmed: a path's last cell is dropped while another visit covers it.

The lower bounds (counting, dead ends, BFS distance, parity) and the grid graph are in
``jaxswarm.classic.bounds``.
"""

from __future__ import annotations

import heapq
from collections import deque
from dataclasses import dataclass

import numpy as np

from jaxswarm.classic.bounds import (
    BaselineInputError,
    Grid,
    build_grid,
    check_inputs,
    flood,
    lower_bound,
)
from jaxswarm.env.actions import DOWN, LEFT, MOVES, RIGHT, UP

_OPPOSITE = (RIGHT, DOWN, LEFT, UP)
_NAMES = "LURD"

# The eight boustrophedon orientations: (first sweep direction, its opposite, advance, opposite).
SWEEP_ORDERS: tuple[tuple[int, int, int, int], ...] = tuple(
    (first, _OPPOSITE[first], advance, _OPPOSITE[advance])
    for first, advances in ((RIGHT, (DOWN, UP)), (LEFT, (DOWN, UP)), (DOWN, (RIGHT, LEFT)),
                            (UP, (RIGHT, LEFT)))
    for advance in advances
)  # fmt: skip

# Spanning trees tried by Spanning Tree Coverage: (search, neighbour order of actions).
STC_TREES = (("bfs", (RIGHT, DOWN, LEFT, UP)), ("bfs", (DOWN, RIGHT, UP, LEFT)),
             ("dfs", (RIGHT, DOWN, LEFT, UP)), ("dfs", (DOWN, RIGHT, UP, LEFT)))  # fmt: skip


@dataclass(frozen=True)
class ClassicPlan:
    """A multi-UAV coverage plan.

    ``paths[i]`` is ``(T_i + 1, 2)`` int64 ``(row, col)`` cells of UAV ``i``, first row its start;
    ``makespan = max_i T_i`` in simultaneous steps; ``gap_percent = 100 * (makespan / lower_bound
    - 1)`` (0 when both are 0).
    """

    paths: tuple[np.ndarray, ...]
    makespan: int
    lower_bound: int
    gap_percent: float
    method: str

    @property
    def num_uavs(self) -> int:
        return len(self.paths)


# --------------------------------------------------------------------------- single-walker greedy


def _sweep_key(grid: Grid, order: tuple[int, ...]):
    """Cell order of the boustrophedon ``order``: least advanced first, then sweep start."""
    first, advance = MOVES[order[0]], MOVES[order[2]]
    cols = grid.cols

    def key(cell: int) -> tuple[int, int]:
        row, col = divmod(cell, cols)
        return (int(advance[0] * row + advance[1] * col), int(first[0] * row + first[1] * col))

    return key


def _nearest_unvisited(grid: Grid, origin: int, free, key) -> list[int] | None:
    """BFS shortest path ``[first step, ..., target]`` to the nearest cell with ``free(cell)``.

    Among the nearest, the least ``key(cell)`` wins. ``None`` if no such cell is reachable.
    """
    parent = {origin: -1}
    level = [origin]
    while level:
        nxt_level = []
        for cur in level:
            for _, nxt in grid.nbrs[cur]:
                if nxt not in parent:
                    parent[nxt] = cur
                    nxt_level.append(nxt)
        hits = [c for c in nxt_level if free(c)]
        if hits:
            target = min(hits, key=key)
            route = []
            while target != origin:
                route.append(target)
                target = parent[target]
            return route[::-1]
        level = nxt_level
    return None


class _Coverage:
    """Visited flags and, per cell, its number of unvisited reachable neighbours."""

    def __init__(self, grid: Grid, starts: list[int]) -> None:
        self.grid = grid
        self.visited = bytearray(grid.rows * grid.cols)
        self.free_nbrs = [len(n) for n in grid.nbrs]
        self.remaining = int(grid.reachable.sum())
        for s in starts:
            self.visit(s)

    def visit(self, cell: int) -> None:
        if not self.visited[cell]:
            self.visited[cell] = 1
            self.remaining -= 1
            for _, n in self.grid.nbrs[cell]:
                self.free_nbrs[n] -= 1


def _greedy_team(
    grid: Grid, starts: list[int], rule: str, orders: list[tuple[int, ...]]
) -> list[list[int]]:
    """``len(starts)`` walkers moving at once; flat paths, first the starts.

    Each walker steps to an unvisited neighbour (``rule`` "sweep": the first in its direction
    ``order``; "warnsdorff": fewest unvisited neighbours, then ``order``), else follows a BFS
    path to the nearest unvisited cell no other walker targets (ties: the sweep order).
    """
    k = len(starts)
    cov = _Coverage(grid, starts)
    visited, free_nbrs = cov.visited, cov.free_nbrs
    ranks = []
    for order in orders:
        rank = [4] * 4
        for i, action in enumerate(order):
            rank[action] = i
        ranks.append(rank)
    sweep_keys = [_sweep_key(grid, order) for order in orders]
    if rule == "sweep":
        jump_keys = sweep_keys
    else:
        jump_keys = [lambda c, key=key: (free_nbrs[c], *key(c)) for key in sweep_keys]
    warnsdorff = rule == "warnsdorff"
    paths = [[s] for s in starts]
    routes: list[list[int]] = [[] for _ in range(k)]
    budget = 4 * (cov.remaining + 1) * k + 16
    while cov.remaining:
        budget -= 1
        if budget < 0:  # pragma: no cover - progress is guaranteed; guard against a bug
            raise RuntimeError("greedy team made no progress")
        targets = {route[-1] for route in routes if route}
        for u in range(k):
            cur = paths[u][-1]
            route = routes[u]
            if route and visited[route[-1]]:
                targets.discard(route[-1])
                route.clear()
            if not route:
                rank = ranks[u]
                best, best_key = -1, None
                for action, n in grid.nbrs[cur]:
                    if not visited[n]:
                        key = (free_nbrs[n], rank[action]) if warnsdorff else rank[action]
                        if best_key is None or key < best_key:
                            best, best_key = n, key
                if best >= 0:
                    route.append(best)
                else:
                    taken = targets

                    def free(c: int, taken: set[int] = taken) -> bool:
                        return not visited[c] and c not in taken

                    found = _nearest_unvisited(grid, cur, free, jump_keys[u])
                    if found is None:
                        continue
                    route.extend(found)
                targets.add(route[-1])
            nxt = route.pop(0)
            paths[u].append(nxt)
            if not visited[nxt]:
                cov.visit(nxt)
                if not route:
                    targets.discard(nxt)
            if not cov.remaining:
                break
    return paths


def _greedy_walk(grid: Grid, start: int, rule: str, order: tuple[int, ...]) -> list[int]:
    """One walker covering every reachable cell: flat cells, first the start."""
    return _greedy_team(grid, [start], rule, [order])[0]


# --------------------------------------------------------------------------- spanning tree coverage


def _stc_walk(
    grid: Grid, start: int, offset: tuple[int, int], search: str, order, lifo: bool
) -> list[int]:
    """Spanning Tree Coverage (Gabriely and Rimon 2001) walk, starting at ``start``.

    Complete 2x2 blocks (aligned at ``offset``) form a coarse graph; a spanning tree of the block
    holding or nearest to the start (``search`` "bfs" or "dfs", neighbour ``order`` of actions) is
    circumnavigated, a Hamiltonian cycle of the blocks' cells. Cells outside complete blocks are
    spliced in: two neighbours of a cycle edge at zero waste, else a detour ``x, cell, x``.
    """
    rows, cols = grid.rows, grid.cols
    reach = grid.reachable
    r0, c0 = offset
    blocks = {}
    for br in range((rows - r0) // 2):
        for bc in range((cols - c0) // 2):
            row, col = r0 + 2 * br, c0 + 2 * bc
            if reach[row : row + 2, col : col + 2].all():
                blocks[(br, bc)] = (row, col)
    adj: dict[int, list[int]] = {}

    def link(a: tuple[int, int], b: tuple[int, int]) -> None:
        fa, fb = a[0] * cols + a[1], b[0] * cols + b[1]
        adj.setdefault(fa, []).append(fb)
        adj.setdefault(fb, []).append(fa)

    def unlink(a: tuple[int, int], b: tuple[int, int]) -> None:
        fa, fb = a[0] * cols + a[1], b[0] * cols + b[1]
        adj[fa].remove(fb)
        adj[fb].remove(fa)

    if blocks:
        srow, scol = grid.rc(start)
        root = min(blocks, key=lambda b: (abs(blocks[b][0] + 0.5 - srow)
                                          + abs(blocks[b][1] + 0.5 - scol), b))  # fmt: skip
        for row, col in blocks.values():
            tl, tr, br_, bl = (row, col), (row, col + 1), (row + 1, col + 1), (row + 1, col)
            link(tl, tr), link(tr, br_), link(br_, bl), link(bl, tl)
        seen = {root}
        frontier = deque([root])
        while frontier:
            blk = frontier.pop() if search == "dfs" else frontier.popleft()
            for action in order:
                nb = (blk[0] + int(MOVES[action][0]), blk[1] + int(MOVES[action][1]))
                if nb not in blocks or nb in seen:
                    continue
                seen.add(nb)
                frontier.append(nb)
                (ra, ca), (rb, cb) = blocks[min(blk, nb)], blocks[max(blk, nb)]
                if ra == rb:  # a left of b: open a's right side and b's left side
                    unlink((ra, ca + 1), (ra + 1, ca + 1)), unlink((rb, cb), (rb + 1, cb))
                    link((ra, ca + 1), (rb, cb)), link((ra + 1, ca + 1), (rb + 1, cb))
                else:  # a above b
                    unlink((ra + 1, ca), (ra + 1, ca + 1)), unlink((rb, cb), (rb, cb + 1))
                    link((ra + 1, ca), (rb, cb)), link((ra + 1, ca + 1), (rb, cb + 1))
        # Blocks the tree cannot reach keep their own 4-cycles off the tour; they are spliced
        # in below like cells outside blocks.
        cell0 = blocks[root][0] * cols + blocks[root][1]
        cycle = [cell0]
        prev, cur = -1, cell0
        while True:
            nxt = min(n for n in adj[cur] if n != prev) if prev >= 0 else min(adj[cur])
            if nxt == cell0:
                break
            cycle.append(nxt)
            prev, cur = cur, nxt
    else:
        cycle = [start]

    return _splice(grid, cycle, start, lifo)


def _splice(grid: Grid, cycle: list[int], start: int, lifo: bool) -> list[int]:
    """Extend the closed walk ``cycle`` to every reachable cell; the result begins at ``start``.

    A cycle edge ``x -> y`` with uncovered neighbours ``x + v``, ``y + v`` (a side step ``v``)
    becomes ``x, x + v, y + v, y`` (no wasted move); when none is left, the least uncovered cell
    next to the walk gets a detour ``x, cell, x``, and pairs are tried again. Edges are examined
    newest first (``lifo``) or oldest first.
    """
    cell_of = list(cycle)  # per node: its cell; nodes form a circular linked list
    nxt = [(i + 1) % len(cycle) for i in range(len(cycle))]
    node_at: dict[int, int] = {}
    for node, cell in enumerate(cell_of):
        node_at.setdefault(cell, node)
    todo = int(grid.reachable.sum()) - len(node_at)
    frontier: list[int] = []

    def cover(cell: int, node: int) -> None:
        node_at[cell] = node
        for _, n in grid.nbrs[cell]:
            if n not in node_at:
                heapq.heappush(frontier, n)

    def insert_after(node: int, cell: int) -> int:
        cell_of.append(cell)
        nxt.append(nxt[node])
        nxt[node] = len(cell_of) - 1
        return len(cell_of) - 1

    for cell, node in list(node_at.items()):
        cover(cell, node)
    edges = deque(range(len(cell_of)) if len(cell_of) > 1 else ())
    while todo:
        while edges:
            a = edges.pop() if lifo else edges.popleft()
            x, y = cell_of[a], cell_of[nxt[a]]
            step = y - x
            for _, l1 in grid.nbrs[x]:
                l2 = l1 + step
                if (
                    l1 not in node_at
                    and l2 not in node_at
                    and abs(l1 - x) != abs(step)
                    and any(n == l2 for _, n in grid.nbrs[l1])
                    and any(n == l2 for _, n in grid.nbrs[y])
                ):
                    n1 = insert_after(a, l1)
                    n2 = insert_after(n1, l2)
                    cover(l1, n1), cover(l2, n2)
                    todo -= 2
                    edges.extend((a, n1, n2))
                    break
        if not todo:
            break
        while frontier[0] in node_at:
            heapq.heappop(frontier)
        cell = heapq.heappop(frontier)
        host = node_at[min(n for _, n in grid.nbrs[cell] if n in node_at)]
        n1 = insert_after(host, cell)
        n2 = insert_after(n1, cell_of[host])
        cover(cell, n1)
        todo -= 1
        edges.extend((host, n1, n2))
    walk = [start]
    node = nxt[node_at[start]]
    while node != node_at[start]:
        walk.append(cell_of[node])
        node = nxt[node]
    return walk


# --------------------------------------------------------------------------- tour splitting


@dataclass(frozen=True)
class _Split:
    makespan: int
    paths: list[list[int]]


def _bfs_path(grid: Grid, dist_from: np.ndarray, source: int, target: int) -> list[int]:
    """Shortest path ``[source, ..., target]`` using the BFS field ``dist_from`` of ``source``."""
    path = [target]
    cur = target
    while cur != source:
        cur = min(n for _, n in grid.nbrs[cur] if dist_from[n] == dist_from[cur] - 1)
        path.append(cur)
    return path[::-1]


def _split_walk(
    grid: Grid,
    walk: list[int],
    starts: list[int],
    dists: dict[int, np.ndarray],
    lo: int = 0,
    cap: int | None = None,
) -> _Split | None:
    """Optimal contiguous cut of ``walk`` into ``len(starts)`` pieces, UAV ``m`` taking the
    ``m``-th piece (or none), entered from its nearer end.

    Cost of piece ``[i, j]`` over first-visit indices ``F``: ``min(d(F_i), d(F_j)) + F_j - F_i``.
    Along the walk ``d`` changes by at most one per move, so ``d(F_j) + F_j`` is non-decreasing
    and the pieces with cost ``<= T`` from ``i`` end at most at a prefix bound: each feasibility
    test is a layered interval sweep, and the least feasible ``T >= lo`` is found by bisection.
    ``None`` if no cut reaches ``cap`` steps.
    """
    k = len(starts)
    seen = set()
    first = []
    for idx, cell in enumerate(walk):
        if cell not in seen:
            seen.add(cell)
            first.append(idx)
    f_idx = np.asarray(first, dtype=np.int64)  # (n,) walk positions of first visits
    cells = np.asarray(walk, dtype=np.int64)[f_idx]
    n = f_idx.size
    d = [dists[s][cells] for s in starts]  # k x (n,)
    arange = np.arange(n)

    def reach_of(m: int, t: int) -> np.ndarray:
        fwd = np.searchsorted(f_idx, f_idx + t - d[m], side="right") - 1
        bwd = np.searchsorted(d[m] + f_idx, t + f_idx, side="right") - 1
        return np.where(d[m] <= t, np.maximum(fwd, bwd), -1)

    def layers(t: int) -> list[np.ndarray] | None:
        state = np.zeros(n + 1, dtype=bool)
        state[0] = True
        out = [state]
        for m in range(k):
            reach = reach_of(m, t)
            ok = state[:n] & (reach >= arange)
            diff = np.zeros(n + 2, dtype=np.int64)
            np.add.at(diff, arange[ok] + 1, 1)
            np.add.at(diff, reach[ok] + 2, -1)
            state = state | (np.cumsum(diff)[: n + 1] > 0)
            out.append(state)
        return out if state[n] else None

    hi = int(f_idx[-1])  # one UAV flying the whole walk is feasible
    if cap is not None and cap < hi:
        if layers(cap) is None:
            return None  # cannot beat the best plan so far
        hi = cap
    lo = min(lo, hi)
    while lo < hi:
        mid = (lo + hi) // 2
        if layers(mid) is None:
            lo = mid + 1
        else:
            hi = mid
    t = lo
    states = layers(t)
    paths = [[s] for s in starts]
    x = n
    for m in range(k - 1, -1, -1):
        if states[m][x]:
            continue  # UAV m stays at its start
        reach = reach_of(m, t)
        i = next(i for i in range(x) if states[m][i] and i <= reach[i] and x <= reach[i] + 1)
        j = x - 1
        span = int(f_idx[j] - f_idx[i])
        forward = d[m][i] + span <= d[m][j] + span
        piece = walk[f_idx[i] : f_idx[j] + 1]
        if not forward:
            piece = piece[::-1]
        paths[m] = _bfs_path(grid, dists[starts[m]], starts[m], piece[0]) + piece[1:]
        x = i
    return _Split(t, paths)


def _trim(paths: list[list[int]]) -> list[list[int]]:
    """Drop last cells covered by another visit, longest path first (a cell stays covered)."""
    paths = [list(p) for p in paths]
    count: dict[int, int] = {}
    for p in paths:
        for c in p:
            count[c] = count.get(c, 0) + 1
    while True:
        for p in sorted(paths, key=len, reverse=True):
            if len(p) > 1 and count[p[-1]] > 1:
                count[p.pop()] -= 1
                break
        else:
            return paths


# --------------------------------------------------------------------------- public planner


def _order_name(order: tuple[int, ...]) -> str:
    return "".join(_NAMES[a] for a in order)


def _candidates(grid: Grid, starts: list[int]):
    """Yield ``(kind, walk or paths, name)``: kind "walk" is split, "paths" is used as is."""
    k = len(starts)
    suffix = " tour-split" if k > 1 else ""
    for rule in ("sweep", "warnsdorff"):
        for order in SWEEP_ORDERS:
            yield (
                "walk",
                _greedy_walk(grid, starts[0], rule, order),
                f"{rule} {_order_name(order)}{suffix}",
            )
    for lifo in (True, False):
        for offset in ((0, 0), (1, 0), (0, 1), (1, 1)):
            for search, order in STC_TREES:
                walk = _stc_walk(grid, starts[0], offset, search, order, lifo)
                splice = "lifo" if lifo else "fifo"
                name = f"stc {search} {_order_name(order)} offset {offset} {splice}{suffix}"
                yield "walk", walk, name
    if k == 1:
        return
    for rule in ("sweep", "warnsdorff"):
        for i, order in enumerate(SWEEP_ORDERS):
            # Partner sweeps along the other axis, so the two walkers fan out.
            other = SWEEP_ORDERS[(i + 4) % 8]
            a, b = _greedy_team(grid, [starts[0], starts[0]], rule, [order, other])
            name = f"{rule} two-sided {_order_name(order)}/{_order_name(other)}{suffix}"
            yield "walk", b[::-1] + a[1:], name
            team_orders = [SWEEP_ORDERS[(i + 4 * u + u // 2) % 8] for u in range(k)]
            team = _greedy_team(grid, starts, rule, team_orders)
            yield "paths", team, f"{rule} greedy team from {_order_name(order)}"


def _plan_component(grid: Grid, starts: list[int], bound: int) -> tuple[list[list[int]], str]:
    """Best candidate plan for UAVs whose starts share one component of ``grid``; stops early
    once a plan meets the lower ``bound``."""
    k = len(starts)
    dists = {s: flood(grid.reachable, [s]) for s in set(starts)}
    uav_orders = [list(range(k))]
    if len(set(starts)) > 1:
        uav_orders.append(sorted(range(k), key=lambda u: (starts[u], u)))
    best: tuple[int, list[list[int]], str] | None = None
    for kind, item, name in _candidates(grid, starts):
        options = []
        if kind == "paths":
            options.append(item)
        else:
            for perm in uav_orders:
                cap = None if best is None else best[0]
                split = _split_walk(grid, item, [starts[u] for u in perm], dists, bound, cap)
                if split is not None:
                    paths: list[list[int]] = [[]] * k
                    for pos, u in enumerate(perm):
                        paths[u] = split.paths[pos]
                    options.append(paths)
        for paths in options:
            trimmed = _trim(paths)
            span = max(len(p) - 1 for p in trimmed)
            if best is None or span < best[0]:
                best = (span, trimmed, name)
        if best[0] <= bound:
            break
    return best[1], best[2]


def plan_classic(
    visitable: np.ndarray, start: np.ndarray | tuple[int, int], num_uavs: int | None = None
) -> ClassicPlan:
    """Plan coverage of every cell reachable from the start(s); see the module docstring.

    ``start`` is one ``(row, col)`` shared by ``num_uavs`` UAVs or a ``(num_uavs, 2)`` array.
    Raises ``BaselineInputError`` (a ``ValueError``) on bad input.
    """
    mask, starts = check_inputs(visitable, start, num_uavs)
    grid = build_grid(mask, starts)
    cols = grid.cols
    flat_starts = [int(r * cols + c) for r, c in starts]
    labels = _component_labels(grid, flat_starts)
    bound = lower_bound(mask, starts)
    paths: list[list[int]] = [[s] for s in flat_starts]
    methods = []
    for label in sorted(set(labels)):
        members = [u for u in range(len(flat_starts)) if labels[u] == label]
        sub_reach = flood(grid.reachable, [flat_starts[members[0]]]) >= 0
        sub = Grid(grid.rows, cols, sub_reach.reshape(grid.rows, cols), grid.nbrs)
        sub_paths, name = _plan_component(sub, [flat_starts[u] for u in members], bound)
        for u, p in zip(members, sub_paths, strict=True):
            paths[u] = p
        methods.append(name)
    out = tuple(np.array([grid.rc(c) for c in p], dtype=np.int64).reshape(-1, 2) for p in paths)
    makespan = max(len(p) - 1 for p in out)
    gap = 0.0 if makespan == bound else 100.0 * (makespan / bound - 1.0)
    return ClassicPlan(out, makespan, bound, gap, "; ".join(methods))


def _component_labels(grid: Grid, flat_starts: list[int]) -> list[int]:
    """Per UAV, the index of the first UAV whose start lies in the same component."""
    labels = []
    fields: list[tuple[int, np.ndarray]] = []
    for u, s in enumerate(flat_starts):
        for owner, field in fields:
            if field[s] >= 0:
                labels.append(owner)
                break
        else:
            fields.append((u, flood(grid.reachable, [s])))
            labels.append(u)
    return labels


# --------------------------------------------------------------------------- path utilities


def paths_to_array(plan: ClassicPlan) -> np.ndarray:
    """``(num_uavs, makespan + 1, 2)`` int64 cells; a finished UAV repeats its last cell."""
    out = np.empty((plan.num_uavs, plan.makespan + 1, 2), dtype=np.int64)
    for u, path in enumerate(plan.paths):
        out[u, : len(path)] = path
        out[u, len(path) :] = path[-1]
    return out


def actions_from_path(path: np.ndarray) -> np.ndarray:
    """``(T,)`` int32 env action codes (0 left, 1 up, 2 right, 3 down) of a ``(T + 1, 2)`` path."""
    cells = np.asarray(path, dtype=np.int64)
    if cells.ndim != 2 or cells.shape[1] != 2 or cells.shape[0] < 1:
        raise BaselineInputError(f"path must be (T + 1, 2) (row, col) cells, got {cells.shape}")
    delta = np.diff(cells, axis=0)  # (T, 2)
    match = np.all(delta[:, None, :] == MOVES[None, :, :], axis=-1)  # (T, 4)
    bad = np.flatnonzero(~match.any(axis=1))
    if bad.size:
        t = int(bad[0])
        raise BaselineInputError(
            f"path step {t}: {tuple(cells[t])} to {tuple(cells[t + 1])} is not a 4-adjacent move"
        )
    return np.argmax(match, axis=1).astype(np.int32)


def validate_paths(
    visitable: np.ndarray,
    start: np.ndarray | tuple[int, int],
    paths: tuple[np.ndarray, ...] | list[np.ndarray],
) -> None:
    """Raise ``ValueError`` on the first problem: a path not beginning at its UAV's start, a cell
    off the grid or not visitable, a move that is not 4-adjacent, or a reachable cell no path
    visits. ``start`` is shared by all paths or ``(len(paths), 2)``."""
    if len(paths) < 1:
        raise BaselineInputError("paths is empty; give one path per UAV")
    mask, starts = check_inputs(visitable, start, len(paths))
    rows, cols = mask.shape
    seen = np.zeros_like(mask)
    for u, path in enumerate(paths):
        cells = np.asarray(path, dtype=np.int64)
        if cells.ndim != 2 or cells.shape[1] != 2 or cells.shape[0] < 1:
            raise BaselineInputError(f"path {u} must be (T + 1, 2) cells, got shape {cells.shape}")
        if tuple(cells[0]) != tuple(starts[u]):
            raise BaselineInputError(
                f"path {u} begins at {tuple(cells[0])}, not at its start {tuple(starts[u])}"
            )
        for t, (row, col) in enumerate(cells):
            if not (0 <= row < rows and 0 <= col < cols):
                raise BaselineInputError(f"path {u} step {t}: ({row}, {col}) is off the grid")
            if not mask[row, col]:
                raise BaselineInputError(f"path {u} step {t}: ({row}, {col}) is not visitable")
            if t and abs(row - cells[t - 1, 0]) + abs(col - cells[t - 1, 1]) != 1:
                raise BaselineInputError(
                    f"path {u} step {t}: move from {tuple(cells[t - 1])} to ({row}, {col})"
                    " is not 4-adjacent"
                )
        seen[cells[:, 0], cells[:, 1]] = True
    missing = np.argwhere(build_grid(mask, starts).reachable & ~seen)
    if missing.size:
        row, col = missing[0]
        raise BaselineInputError(
            f"reachable cell ({row}, {col}) is not covered ({len(missing)} cells missing)"
        )
