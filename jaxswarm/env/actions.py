"""The action coding (the published code's): 0 left, 1 up, 2 right, 3 down, as (row, col) moves.

NumPy only, so host tools (the classic planner, bounds, analysis) use it without importing JAX.
"""

from __future__ import annotations

import numpy as np

LEFT, UP, RIGHT, DOWN = 0, 1, 2, 3
MOVES = np.array([[0, -1], [-1, 0], [0, 1], [1, 0]], dtype=np.int32)  # (4, 2): (drow, dcol)
