"""A slow, obviously correct NumPy/Python reference of the coverage environment.

Written from the rules (paper section 3.2.4 and the published code's behaviour), not from
``jaxswarm/env.py``, so the two can be compared step by step. Plain loops, float64 rewards.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

NEW_CELL = 358.736076826821
REVISIT = -31.1376955791041
INVALID = -225.171111437135

# action -> (row delta, col delta): 0 left, 1 up, 2 right, 3 down; row 0 is the top.
DELTAS = {0: (0, -1), 1: (-1, 0), 2: (0, 1), 3: (1, 0)}


@dataclass
class RefEnv:
    """One episode. ``visitable`` (rows, cols) bool; ``starts`` one (row, col) per UAV."""

    visitable: np.ndarray
    starts: list[tuple[int, int]]
    max_steps: int
    visited: np.ndarray = field(init=False)
    positions: list[tuple[int, int]] = field(init=False)
    step_count: int = field(init=False)
    revisits: list[int] = field(init=False)
    valid_actions: list[int] = field(init=False)
    total_actions: list[int] = field(init=False)

    def __post_init__(self) -> None:
        self.visitable = np.array(self.visitable, dtype=bool)
        self.starts = [(int(r), int(c)) for r, c in self.starts]
        self.reset()

    @property
    def rows(self) -> int:
        return self.visitable.shape[0]

    @property
    def cols(self) -> int:
        return self.visitable.shape[1]

    def reset(self) -> np.ndarray:
        self.visited = np.zeros((self.rows, self.cols), dtype=bool)
        for r, c in self.starts:
            self.visited[r, c] = True
        self.positions = list(self.starts)
        self.step_count = 0
        k = len(self.starts)
        self.revisits = [0] * k
        self.valid_actions = [0] * k
        self.total_actions = [0] * k
        return self.obs()

    def unvisited_count(self) -> int:
        count = 0
        for r in range(self.rows):
            for c in range(self.cols):
                if self.visitable[r, c] and not self.visited[r, c]:
                    count += 1
        return count

    def step(self, actions: list[int]) -> tuple[np.ndarray, list[float], bool]:
        """Returns (obs, rewards per UAV, done)."""
        assert len(actions) == len(self.positions)
        # Every UAV is judged against this frozen start-of-step state.
        frozen_visited = self.visited.copy()
        frozen_positions = list(self.positions)
        unvisited = self.unvisited_count()
        rewards = []
        new_positions = []
        for i, action in enumerate(actions):
            r, c = frozen_positions[i]
            dr, dc = DELTAS[int(action)]
            tr, tc = r + dr, c + dc
            self.total_actions[i] += 1
            on_grid = 0 <= tr < self.rows and 0 <= tc < self.cols
            if not on_grid or not self.visitable[tr, tc]:
                rewards.append(INVALID)
                new_positions.append((r, c))
            elif frozen_visited[tr, tc]:
                self.revisits[i] += 1
                rewards.append(REVISIT - self.revisits[i] / (self.rows * self.cols))
                new_positions.append((tr, tc))
            else:
                rewards.append(NEW_CELL * (1 + max(self.rows, self.cols) / unvisited))
                self.valid_actions[i] += 1
                new_positions.append((tr, tc))
        for r, c in new_positions:
            self.visited[r, c] = True
        self.positions = new_positions
        self.step_count += 1
        done = self.covered() or self.step_count >= self.max_steps
        return self.obs(), rewards, done

    def covered(self) -> bool:
        return self.unvisited_count() == 0

    def obs(self) -> np.ndarray:
        """(rows, cols, 3) float32: visited, any-UAV positions, visitable."""
        out = np.zeros((self.rows, self.cols, 3), dtype=np.float32)
        for r in range(self.rows):
            for c in range(self.cols):
                out[r, c, 0] = 1.0 if self.visited[r, c] else 0.0
                out[r, c, 2] = 1.0 if self.visitable[r, c] else 0.0
        for r, c in self.positions:
            out[r, c, 1] = 1.0
        return out
