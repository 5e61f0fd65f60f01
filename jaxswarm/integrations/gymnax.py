"""The coverage environment as a gymnax ``Environment``, single-UAV and multi-UAV.

gymnax is an optional extra (``pip install 'jaxswarm[rejax]'``): importing this module without it
raises ``ImportError`` with the install line. The wrapper plays ``jaxswarm.env.env`` unchanged;
it only changes the interface:

- **Actions.** One ``Discrete(4 ** k)`` action per step, the joint move of the ``k`` UAVs in
  base 4, UAV 0 the least significant digit: ``a = sum_i move_i * 4 ** i``
  (moves 0 left, 1 up, 2 right, 3 down). With one UAV it is the move itself.
- **Observations.** ``observation="maps"`` (default): ``(rows * cols * (2 + k),)`` float32,
  channels last: visited, visitable, then one position map per UAV (the UAVs are told apart,
  unlike the paper's input). ``observation="centred"``: each UAV's UAV-centred view of the
  whole field, the pqn learner's input (``core.views``, full view), concatenated over the UAVs.
- **Rewards.** ``reward="table1"`` (default): the sum over UAVs of ``env.step``'s Table 1
  rewards, times ``reward_scale`` (default ``1 / new_cell_reward``, so a new cell is worth
  about 1 to 5 and learners see no rewards of several hundred). ``reward="shaped"``: the pqn
  preset's, per UAV ``+new_cell`` for a new cell and ``-step_cost`` otherwise, summed.
- **Episodes.** ``done`` when the map is covered or the step budget (``max_steps``) is spent;
  gymnax's ``step`` resets automatically.

Use it as any gymnax environment, e.g. with rejax::

    env = CoverageEnv(env.square_params(5, 5, 1, max_steps=100))
    algo = rejax.PQN.create(env=env, env_params=env.default_params, ...)
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from jaxswarm.env import env, views

try:
    from gymnax.environments import environment, spaces
except ImportError as error:  # pragma: no cover - the message is the point
    raise ImportError(
        "jaxswarm.integrations.gymnax needs gymnax: pip install 'jaxswarm[rejax]'"
    ) from error


@struct.dataclass
class CoverageParams(environment.EnvParams):
    """gymnax's parameters: the task (``env.EnvParams``) and the reward scale (leaves)."""

    task: env.EnvParams = None
    reward_scale: jax.Array | float = 1.0 / env.NEW_CELL_REWARD  # "table1"
    new_cell: jax.Array | float = 1.0  # "shaped"
    step_cost: jax.Array | float = 0.1  # "shaped"


def encode_joint(moves: jax.Array) -> jax.Array:
    """``(k,)`` moves -> the joint action ``sum_i move_i 4^i``."""
    k = moves.shape[-1]
    return jnp.sum(moves * env.NUM_ACTIONS ** jnp.arange(k), axis=-1).astype(jnp.int32)


def decode_joint(action: jax.Array, k: int) -> jax.Array:
    """The joint action -> ``(k,)`` moves, UAV 0 the least significant base-4 digit."""
    return (jnp.asarray(action, jnp.int32) // env.NUM_ACTIONS ** jnp.arange(k)) % env.NUM_ACTIONS


class CoverageEnv(environment.Environment):
    """``task``'s coverage problem as a gymnax environment (shapes fixed by the task).

    ``observation``: ``"maps"`` or ``"centred"``; ``reward``: ``"table1"`` (times
    ``reward_scale``) or ``"shaped"`` (``CoverageParams.new_cell`` / ``step_cost``); ``view``:
    the ``core.views.ViewSpec`` of the centred observation (default: the full view with a
    one-hot of ``k`` UAVs). Bad values raise ``ValueError`` with one line.
    """

    def __init__(
        self,
        task: env.EnvParams,
        reward_scale: float | None = None,
        observation: str = "maps",
        reward: str = "table1",
        view: views.ViewSpec | None = None,
    ):
        super().__init__()
        if observation not in ("maps", "centred"):
            raise ValueError(f"observation must be maps or centred, got {observation!r}")
        if reward not in ("table1", "shaped"):
            raise ValueError(f"reward must be table1 or shaped, got {reward!r}")
        self.observation, self.reward = observation, reward
        self.view = views.ViewSpec(mode="full", max_uavs=task.num_uavs) if view is None else view
        if task.num_uavs > 3:
            k = task.num_uavs
            raise ValueError(f"{k} UAVs: a joint action of 4^{k} moves is too many; use k <= 3")
        self.task = task
        self.k = task.num_uavs
        scale = 1.0 / env.NEW_CELL_REWARD if reward_scale is None else reward_scale
        self._params = CoverageParams(
            max_steps_in_episode=int(task.max_steps),
            task=task,
            reward_scale=jnp.asarray(scale, jnp.float32),
        )

    @property
    def default_params(self) -> CoverageParams:
        return self._params

    def step_env(
        self, key: jax.Array, state: env.EnvState, action: Any, params: CoverageParams
    ) -> tuple[jax.Array, env.EnvState, jax.Array, jax.Array, dict[str, Any]]:
        moves = decode_joint(action, self.k)
        _, state, rewards, done, info = env.step(key, state, moves, params.task)
        if self.reward == "shaped":
            reward = jnp.sum(jnp.where(info["new_cell"], params.new_cell, -params.step_cost))
        else:
            reward = jnp.sum(rewards) * params.reward_scale
        info = {"covered": info["covered"], "coverage": info["coverage"]}
        return self.get_obs(state, params), state, reward, done, info

    def reset_env(self, key: jax.Array, params: CoverageParams) -> tuple[jax.Array, env.EnvState]:
        _, state = env.reset(key, params.task)
        return self.get_obs(state, params), state

    def get_obs(self, state: env.EnvState, params: CoverageParams | None = None, key=None):
        params = self.default_params if params is None else params
        task = params.task
        if self.observation == "centred":
            active = jnp.ones((self.k,), bool)

            def one(uav):
                return views.observe(
                    self.view, task.visitable, state.visited, state.positions, active, uav
                )

            return jax.vmap(one)(jnp.arange(self.k)).reshape(-1)
        own = jax.vmap(lambda cell: env.occupancy(cell[None], task.visitable))(state.positions)
        maps = [state.visited, task.visitable, *own]
        return jnp.stack(maps, axis=-1).astype(jnp.float32).reshape(-1)

    def is_terminal(self, state: env.EnvState, params: CoverageParams) -> jax.Array:
        covered = env.num_unvisited(state.visited, params.task) == 0
        return covered | (state.step_count >= params.task.max_steps)

    @property
    def name(self) -> str:
        return f"jaxswarm-coverage-{self.task.rows}x{self.task.cols}-{self.k}uav"

    @property
    def num_actions(self) -> int:
        return env.NUM_ACTIONS**self.k

    def action_space(self, params: CoverageParams | None = None) -> spaces.Discrete:
        return spaces.Discrete(self.num_actions)

    def observation_space(self, params: CoverageParams | None = None) -> spaces.Box:
        if self.observation == "centred":
            shape = (self.k * views.obs_size(self.view, self.task.rows, self.task.cols),)
            return spaces.Box(0.0, 1.0, shape, jnp.float32)
        shape = (self.task.rows * self.task.cols * (2 + self.k),)
        return spaces.Box(0.0, 1.0, shape, jnp.float32)
