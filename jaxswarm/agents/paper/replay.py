"""Per-UAV FIFO replay memory as a fixed-size ring buffer pytree (paper section 3.2.5).

One buffer holds one UAV's own transitions; a swarm stacks buffers on a leading UAV axis and
vmaps. Observations are stored as bool (every input map is 0/1), a quarter of float32's memory.
Writing is an index update at ``ptr``, never a roll, so no copy of the buffer per push.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Replay:
    obs: jax.Array  # (capacity, obs_dim) bool: input before the action
    action: jax.Array  # (capacity,) int32
    reward: jax.Array  # (capacity,) float32
    next_obs: jax.Array  # (capacity, obs_dim) bool: input after the action
    terminal: jax.Array  # (capacity,) bool: the action completed the coverage
    ptr: jax.Array  # () int32: slot of the next write (the oldest entry once full)
    size: jax.Array  # () int32: filled slots, at most capacity

    @property
    def capacity(self) -> int:
        return self.action.shape[-1]


def init(capacity: int, obs_dim: int) -> Replay:
    return Replay(
        obs=jnp.zeros((capacity, obs_dim), jnp.bool_),
        action=jnp.zeros((capacity,), jnp.int32),
        reward=jnp.zeros((capacity,), jnp.float32),
        next_obs=jnp.zeros((capacity, obs_dim), jnp.bool_),
        terminal=jnp.zeros((capacity,), jnp.bool_),
        ptr=jnp.zeros((), jnp.int32),
        size=jnp.zeros((), jnp.int32),
    )


def push(
    buffer: Replay,
    obs: jax.Array,
    action: jax.Array,
    reward: jax.Array,
    next_obs: jax.Array,
    terminal: jax.Array,
) -> Replay:
    """Append one transition, dropping the oldest when full (FIFO)."""
    i = buffer.ptr
    return buffer.replace(
        obs=buffer.obs.at[i].set(obs.astype(jnp.bool_)),
        action=buffer.action.at[i].set(action),
        reward=buffer.reward.at[i].set(reward),
        next_obs=buffer.next_obs.at[i].set(next_obs.astype(jnp.bool_)),
        terminal=buffer.terminal.at[i].set(terminal),
        ptr=(i + 1) % buffer.capacity,
        size=jnp.minimum(buffer.size + 1, buffer.capacity),
    )


def valid(buffer: Replay) -> jax.Array:
    """``(capacity,)`` bool: slots holding a transition."""
    return jnp.arange(buffer.capacity) < buffer.size
