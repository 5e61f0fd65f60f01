"""What the learners share to act (pure JAX, unbatched over UAVs, vmappable): masked greedy
moves and epsilon-greedy exploration. One definition for both learners."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxswarm.env.env import NUM_ACTIONS


def greedy_actions(q: jax.Array, allowed: jax.Array) -> jax.Array:
    """``argmax`` of ``q`` (..., 4) over the ``allowed`` moves (first of ties: deterministic)."""
    return jnp.argmax(jnp.where(allowed, q, -jnp.inf), axis=-1).astype(jnp.int32)


def epsilon_greedy(
    key: jax.Array, q: jax.Array, epsilon, allowed: jax.Array | None = None
) -> jax.Array:
    """Per leading index of ``q`` (..., 4): with probability ``epsilon`` a uniform move, else the
    greedy one. ``allowed`` (..., 4) bool restricts both to the allowed moves (all four where a
    UAV has none); None keeps the four moves of the paper's action space."""
    explore_key, random_key = jax.random.split(key)
    if allowed is None:
        random = jax.random.randint(random_key, q.shape[:-1], 0, NUM_ACTIONS)
        greedy = jnp.argmax(q, axis=-1)
    else:
        some = jnp.any(allowed, axis=-1, keepdims=True)
        logits = jnp.where(allowed | ~some, 0.0, -jnp.inf)
        random = jax.random.categorical(random_key, logits).astype(jnp.int32)
        greedy = greedy_actions(q, allowed)
    explore = jax.random.uniform(explore_key, q.shape[:-1]) < epsilon
    return jnp.where(explore, random, greedy).astype(jnp.int32)
