"""What the training loop stores, against a NumPy transcription of the published code's step loop.

``PublishedLoop`` below is written from the description of the published code
(``shared/reference/original-behaviour.md``: "One step of an episode" and defects 3 and 4), in
plain NumPy and with none of the package's code. It keeps the code's own maps:

- a visited map and a position ("drone") map, frozen at the start of each step;
- each UAV copies both, and only on a valid move clears its own old cell in its drone map and
  sets its new cell in both; its memory gets (frozen maps, its own copies);
- the next step's maps are the OR of the UAVs' copies; every visited copy gets the non-visitable
  cells added first (``actual_visited_map + (1 - environment)``);
- coverage is checked after each UAV; once the map is covered the later UAVs of the step do not
  act (``stop_at_coverage``), and the episode ends.

``train_step`` plays the same scripted actions (random, or one move for all UAVs: lockstep),
and after every step the newest memory entry of each UAV that acted must equal the
transcription's: the input, the "after" input, the terminal flag (what the code's setter would
have stored: the step covered the map; defect 2, never using it, is ``terminal_targets``), and
the inputs the targets are predicted from and the fit is given (defect 3).

The same loop with the current-positions channel and no early stop is the paper as written.
"""

from __future__ import annotations

from functools import partial

import jax
import numpy as np
import pytest

from jaxswarm.agents.paper.paper import training_input
from jaxswarm.agents.paper.train import make_stages, train_step
from jaxswarm.config import load_config, preset_path
from jaxswarm.env import env
from tests.xla_options import FAST_COMPILE

MOVES = {0: (0, -1), 1: (-1, 0), 2: (0, 1), 3: (1, 0)}  # left, up, right, down (Config.py)


class PublishedLoop:
    """The published code's maps, step by step; ``as_coded`` False: the paper as written
    (current positions, no holes in the visited map, every UAV acts in every step)."""

    def __init__(self, visitable: np.ndarray, start, k: int, budget: int, as_coded: bool):
        self.visitable, self.start, self.k, self.budget = visitable, start, k, budget
        self.trail = as_coded
        self.reset()

    def reset(self) -> None:
        self.visited = np.zeros(self.visitable.shape, bool)
        self.visited[self.start] = True
        self.drones = self.visited.copy()  # every UAV at the start cell
        self.cells = [self.start] * self.k
        self.t = 0

    def covered(self, visited: np.ndarray) -> bool:
        return bool(np.all(visited[self.visitable]))

    def position_map(self, cells) -> np.ndarray:
        out = np.zeros(self.visitable.shape, bool)
        for cell in cells:
            out[cell] = True
        return out

    def inputs(self, visited: np.ndarray, drones: np.ndarray) -> np.ndarray:
        return np.stack([visited, drones, self.visitable], axis=-1).reshape(-1)

    def step(self, actions) -> dict[int, tuple[np.ndarray, np.ndarray, bool]]:
        """One step; per UAV that acted: (input, after input, terminal)."""
        frozen_visited, frozen_drones = self.visited.copy(), self.drones.copy()
        if not self.trail:
            frozen_drones = self.position_map(self.cells)
        rows, cols = self.visitable.shape
        so_far = frozen_visited.copy()
        stored, copies, visited_copies, cells = {}, [], [], list(self.cells)
        for uav, action in enumerate(actions):
            if self.trail and self.covered(so_far):
                break  # the step ended when the map was covered: this UAV does not act
            row, col = self.cells[uav]
            d_row, d_col = MOVES[int(action)]
            to = (row + d_row, col + d_col)
            valid = 0 <= to[0] < rows and 0 <= to[1] < cols and bool(self.visitable[to])
            own_visited = frozen_visited.copy()
            if self.trail:
                own_drones = frozen_drones.copy()
                if valid:
                    own_drones[row, col] = False
                    own_drones[to] = True
            if valid:
                own_visited[to] = True
                cells[uav] = to
            if not self.trail:  # the others still at their old cells
                others = [*self.cells[:uav], cells[uav], *self.cells[uav + 1 :]]
                own_drones = self.position_map(others)
            so_far |= own_visited
            stored[uav] = [
                self.inputs(frozen_visited, frozen_drones),
                self.inputs(own_visited, own_drones),
            ]
            copies.append(own_drones)
            visited_copies.append(own_visited)
        done = self.covered(so_far)
        for entry in stored.values():
            entry.append(done)
        self.cells = cells
        self.t += 1
        if self.trail:  # the code's next maps: ORs of the copies, holes marked visited
            self.drones = np.any(copies, axis=0)
            self.visited = np.any([v | ~self.visitable for v in visited_copies], axis=0)
        else:
            self.visited = np.any(visited_copies, axis=0)
        if done or self.t >= self.budget:
            self.reset()
        return {uav: tuple(entry) for uav, entry in stored.items()}


def old_trail_model(inputs: np.ndarray, shape) -> np.ndarray:
    """The switch before this test: the position channel was the visited map."""
    maps = inputs.reshape(*shape, 3).copy()
    maps[..., 1] |= maps[..., 0]
    return maps.reshape(-1)


SQUARE = np.ones((3, 3), bool)
HOLED = np.ones((3, 4), bool)
HOLED[1, 2] = False  # non-square, with a hole
MAPS = {"square": SQUARE, "holed": HOLED}
BUDGET = 30
STEPS = 90


L, U, R, D = 0, 1, 2, 3
SWEEPS = {  # one lawnmower pass from (0, 0) that covers the map (lockstep UAVs fly as one)
    "square": [R, R, D, L, L, D, R, R],
    "holed": [R, R, R, D, D, L, L, L, U, R],
}


def scripts(where: str, k: int, kind: str, steps: int) -> np.ndarray:
    """``(steps, k)`` actions: random, or lockstep (one move for all UAVs: a covering sweep,
    then random moves, some into walls and holes)."""
    rng = np.random.default_rng([k, len(where), len(kind)])
    if kind == "random":
        return rng.integers(0, 4, (steps, k))
    sweep = np.asarray(SWEEPS[where])
    moves = np.concatenate([sweep, rng.integers(0, 4, steps - len(sweep))])
    return np.repeat(moves[:, None], k, axis=1)


@partial(jax.jit, static_argnames="cfg", compiler_options=FAST_COMPILE)
def scripted_step(ts, task, actions, cfg):
    return train_step(ts, task, cfg, actions)


def play(preset: str, controller: str, where: str, k: int, kind: str, steps: int):
    """``(cfg, transcription, ours)``: per step, per UAV that acted, the stored entries."""
    visitable = MAPS[where]
    base = load_config(preset_path(preset))
    rows, cols = visitable.shape
    cfg = base.replace(rows=rows, cols=cols, num_uavs=k, controller=controller, max_steps=BUDGET)
    task = env.make_params(visitable, (0, 0), k, BUDGET)
    init, _ = make_stages(cfg, task)
    ts = init(jax.random.key(3))
    reference = PublishedLoop(visitable, (0, 0), k, BUDGET, as_coded=preset == "original-code")
    theirs, ours = [], []
    for actions in scripts(where, k, kind, steps):
        theirs.append(reference.step(actions))
        before = np.asarray(ts.memory.ptr)
        ts = scripted_step(ts, task, np.asarray(actions, np.int32), cfg)
        memory = jax.tree.map(np.asarray, ts.memory)
        step = {}
        for uav in range(k):
            if memory.ptr[uav] == before[uav]:
                continue  # no transition stored: it did not act
            slot = (memory.ptr[uav] - 1) % memory.capacity
            step[uav] = (
                memory.obs[uav, slot],
                memory.next_obs[uav, slot],
                bool(memory.terminal[uav, slot]),
            )
        ours.append(step)
    return cfg, theirs, ours


CASES = [
    (visitable, k, kind)
    for visitable in ("square", "holed")
    for k in (2, 3)
    for kind in ("random", "lockstep")
]


@pytest.mark.parametrize("controller", ["per-uav", "global"])
@pytest.mark.parametrize("preset", ["original-code", "paper"])
@pytest.mark.parametrize("where, k, kind", CASES)
def test_stored_transitions_match_the_transcription(preset, controller, where, k, kind):
    cfg, theirs, ours = play(preset, controller, where, k, kind, STEPS)
    ends = 0
    for t, (want, got) in enumerate(zip(theirs, ours, strict=True)):
        assert sorted(got) == sorted(want), f"step {t}: UAVs that acted"
        for uav, (obs, after, terminal) in want.items():
            stored_obs, stored_after, stored_terminal = got[uav]
            where_ = f"{preset} {controller} {where} k={k} {kind}: step {t}, UAV {uav}"
            np.testing.assert_array_equal(stored_obs, obs, err_msg=f"{where_}: input")
            np.testing.assert_array_equal(stored_after, after, err_msg=f"{where_}: after input")
            assert stored_terminal == terminal, f"{where_}: terminal flag"
            # the targets are predicted from the stored inputs (visitable map in channel 2);
            # the fit is given them with zeros there (original-code) or unchanged (paper)
            fitted = np.asarray(training_input(stored_obs, cfg))
            want_fit = obs.reshape(-1, 3).copy()
            if preset == "original-code":
                want_fit[:, 2] = False
            np.testing.assert_array_equal(fitted, want_fit.reshape(-1), err_msg=where_)
        ends += any(entry[2] for entry in want.values())
    assert ends >= 1, "the scripts should cover the map at least once (terminal flags, resets)"


@pytest.mark.parametrize("where", sorted(MAPS))
@pytest.mark.parametrize("kind", ["random", "lockstep"])
def test_the_old_trail_model_disagrees_with_the_transcription(where, kind):
    """The transcription separates the code from the old switch (position channel = the visited
    map), so the test above fails on it: checked on commit c01b970 with the scripted-action hook
    added. With 2 UAVs the inputs differ in some steps of every script; with 3 random UAVs on
    3x3 the code's trail happens to fill in to the visited map."""
    visitable = MAPS[where]
    for k in (2, 3):
        reference = PublishedLoop(visitable, (0, 0), k, BUDGET, as_coded=True)
        differ = 0
        for actions in scripts(where, k, kind, STEPS):
            for obs, _, _ in reference.step(actions).values():
                differ += not np.array_equal(old_trail_model(obs, visitable.shape), obs)
        assert differ > 0 or (k == 3 and kind == "random" and where == "square"), (k, differ)
