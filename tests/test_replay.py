"""Tests of the per-UAV FIFO replay ring buffer: order, wrap-around, masks, per-UAV isolation.

The reference model is a Python ``collections.deque(maxlen=capacity)`` per UAV: the published
code's memory is a list that drops its oldest entry once it holds 60.
"""

from __future__ import annotations

from collections import deque

import chex
import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from jaxswarm.agents.paper import replay as rb

OBS_DIM = 6


def transition(i: int) -> tuple[jax.Array, ...]:
    """A transition whose every field encodes ``i``: obs/next_obs are the bits of i and i + 1."""
    bits = (np.arange(OBS_DIM) < (i % (OBS_DIM + 1))).astype(np.float32)  # i ones, then zeros
    next_bits = 1.0 - bits
    return (
        jnp.asarray(bits),
        jnp.asarray(i, jnp.int32),
        jnp.asarray(10.0 * i + 0.5, jnp.float32),
        jnp.asarray(next_bits),
        jnp.asarray(i % 2 == 1),
    )


def fill(buffer: rb.Replay, ids, push=rb.push) -> rb.Replay:
    for i in ids:
        buffer = push(buffer, *transition(i))
    return buffer


def oldest_first(buffer: rb.Replay) -> jax.Array:
    """``(capacity,)`` slot indices from the oldest transition to the newest (then empty slots)."""
    start = jnp.where(buffer.size < buffer.capacity, 0, buffer.ptr)
    return (start + jnp.arange(buffer.capacity)) % buffer.capacity


push_jit = jax.jit(rb.push)
oldest_first_jit = jax.jit(oldest_first)
valid_jit = jax.jit(rb.valid)


def actions_in_order(buffer: rb.Replay) -> list[int]:
    """Actions of the stored transitions, oldest first (valid slots only)."""
    order = np.asarray(oldest_first_jit(buffer))
    return [int(a) for a in np.asarray(buffer.action)[order][: int(buffer.size)]]


def test_init_is_empty():
    buffer = rb.init(5, OBS_DIM)
    assert buffer.capacity == 5
    assert int(buffer.size) == 0 and int(buffer.ptr) == 0
    assert buffer.obs.shape == (5, OBS_DIM) and buffer.obs.dtype == jnp.bool_
    assert buffer.next_obs.dtype == jnp.bool_ and buffer.terminal.dtype == jnp.bool_
    assert buffer.action.dtype == jnp.int32 and buffer.reward.dtype == jnp.float32
    assert not np.any(np.asarray(rb.valid(buffer)))


def test_fifo_order_before_full():
    buffer = fill(rb.init(5, OBS_DIM), range(3), push_jit)
    assert int(buffer.size) == 3 and int(buffer.ptr) == 3
    np.testing.assert_array_equal(rb.valid(buffer), [True, True, True, False, False])
    np.testing.assert_array_equal(oldest_first(buffer), [0, 1, 2, 3, 4])
    assert actions_in_order(buffer) == [0, 1, 2]
    np.testing.assert_allclose(buffer.reward[:3], [0.5, 10.5, 20.5])


def test_exactly_full_then_wrap_drops_the_oldest():
    buffer = fill(rb.init(5, OBS_DIM), range(5), push_jit)
    assert int(buffer.size) == 5 and int(buffer.ptr) == 0
    assert actions_in_order(buffer) == [0, 1, 2, 3, 4]
    buffer = fill(buffer, range(5, 7), push_jit)  # 7 pushes into 5 slots: 0 and 1 are gone
    assert int(buffer.size) == 5 and int(buffer.ptr) == 2
    np.testing.assert_array_equal(oldest_first(buffer), [2, 3, 4, 0, 1])
    assert actions_in_order(buffer) == [2, 3, 4, 5, 6]
    assert np.all(np.asarray(rb.valid(buffer)))
    # the write went to the slot of the oldest entry, in place
    np.testing.assert_array_equal(buffer.action, [5, 6, 2, 3, 4])


def test_capacity_one_keeps_only_the_newest():
    buffer = fill(rb.init(1, OBS_DIM), range(4), push_jit)
    assert int(buffer.size) == 1 and int(buffer.ptr) == 0
    assert actions_in_order(buffer) == [3]


@given(
    capacity=st.integers(1, 6),
    ids=st.lists(st.integers(0, 50), min_size=0, max_size=15),
)
def test_matches_a_deque(capacity, ids):
    buffer = fill(rb.init(capacity, OBS_DIM), ids, push_jit)
    reference = deque(ids, maxlen=capacity)
    assert int(buffer.size) == len(reference)
    assert int(buffer.ptr) == len(ids) % capacity
    assert actions_in_order(buffer) == list(reference)
    order = np.asarray(oldest_first_jit(buffer))[: len(reference)]
    expected_rewards = [10.0 * i + 0.5 for i in reference]
    np.testing.assert_allclose(np.asarray(buffer.reward)[order], expected_rewards)
    np.testing.assert_array_equal(valid_jit(buffer), np.arange(capacity) < len(reference))
    # oldest_first is always a permutation of the slots
    assert sorted(np.asarray(oldest_first_jit(buffer)).tolist()) == list(range(capacity))


def test_bool_storage_round_trip():
    obs = jnp.asarray([1.0, 0.0, 1.0, 1.0, 0.0, 0.0], jnp.float32)
    next_obs = jnp.asarray([0, 1, 1, 0, 0, 1], jnp.int32)
    buffer = push_jit(rb.init(3, OBS_DIM), obs, 2, -31.5, next_obs, True)
    assert buffer.obs.dtype == jnp.bool_ and buffer.next_obs.dtype == jnp.bool_
    np.testing.assert_array_equal(buffer.obs[0].astype(jnp.float32), obs)
    np.testing.assert_array_equal(buffer.next_obs[0].astype(jnp.int32), next_obs)
    assert int(buffer.action[0]) == 2
    assert float(buffer.reward[0]) == np.float32(-31.5)
    assert bool(buffer.terminal[0]) and not bool(buffer.terminal[1])


def stacked(num_uavs: int, capacity: int) -> rb.Replay:
    """A swarm's memories as the training loop builds them: leaves with a leading UAV axis."""
    one = rb.init(capacity, OBS_DIM)
    return jax.tree.map(lambda leaf: jnp.broadcast_to(leaf, (num_uavs, *leaf.shape)), one)


def push_one_uav(memory: rb.Replay, uav: int, i: int) -> rb.Replay:
    """The global controller's pattern: take UAV ``uav``'s buffer, push, write it back."""
    own = jax.tree.map(lambda leaf: leaf[uav], memory)
    own = rb.push(own, *transition(i))
    return jax.tree.map(lambda all_, one_: all_.at[uav].set(one_), memory, own)


push_one_uav_jit = jax.jit(push_one_uav, static_argnums=1)


def test_push_for_one_uav_never_touches_another():
    memory = stacked(3, 4)
    memory = push_one_uav_jit(memory, 0, 7)
    before = jax.tree.map(np.asarray, memory)
    for i in range(6):  # more pushes than capacity, all for UAV 1
        memory = push_one_uav_jit(memory, 1, 100 + i)
    for leaf_before, leaf_after in zip(
        jax.tree.leaves(before), jax.tree.leaves(memory), strict=True
    ):
        np.testing.assert_array_equal(leaf_after[0], leaf_before[0])  # UAV 0 unchanged
        np.testing.assert_array_equal(leaf_after[2], leaf_before[2])  # UAV 2 unchanged
    np.testing.assert_array_equal(memory.size, [1, 4, 0])
    np.testing.assert_array_equal(memory.ptr, [1, 2, 0])
    own = jax.tree.map(lambda leaf: leaf[1], memory)
    assert actions_in_order(own) == [102, 103, 104, 105]


def test_vmapped_push_keeps_uavs_apart():
    memory = stacked(2, 3)
    vpush = jax.jit(jax.vmap(rb.push))
    for i in range(4):
        batch = [transition(i), transition(50 + i)]  # UAV 0 gets i, UAV 1 gets 50 + i
        fields = [jnp.stack([a, b]) for a, b in zip(*batch, strict=True)]
        memory = vpush(memory, *fields)
    np.testing.assert_array_equal(memory.size, [3, 3])
    np.testing.assert_array_equal(memory.ptr, [1, 1])
    uav0 = jax.tree.map(lambda leaf: leaf[0], memory)
    uav1 = jax.tree.map(lambda leaf: leaf[1], memory)
    assert actions_in_order(uav0) == [1, 2, 3]
    assert actions_in_order(uav1) == [51, 52, 53]


@given(pushes=st.lists(st.integers(0, 2), min_size=1, max_size=12))
def test_interleaved_pushes_match_one_deque_per_uav(pushes):
    capacity = 3
    memory = stacked(3, capacity)
    reference = [deque(maxlen=capacity) for _ in range(3)]
    for n, uav in enumerate(pushes):
        memory = push_one_uav_jit(memory, uav, n)
        reference[uav].append(n)
    for uav in range(3):
        own = jax.tree.map(lambda leaf, u=uav: leaf[u], memory)
        assert actions_in_order(own) == list(reference[uav])


class ReplayVariantsTest(chex.TestCase):
    """The same pushes give the same buffer with and without jit."""

    @chex.variants(with_jit=True, without_jit=True)
    def test_push_sequence(self):
        push = self.variant(rb.push)
        buffer = fill(rb.init(4, OBS_DIM), range(6), push)
        expected = fill(rb.init(4, OBS_DIM), range(6), push_jit)
        chex.assert_trees_all_equal(buffer, expected)
        self.assertEqual(actions_in_order(buffer), [2, 3, 4, 5])

    @chex.variants(with_jit=True, without_jit=True)
    def test_valid_and_oldest_first(self):
        buffer = fill(rb.init(4, OBS_DIM), range(5), push_jit)
        np.testing.assert_array_equal(self.variant(oldest_first)(buffer), [1, 2, 3, 0])
        np.testing.assert_array_equal(self.variant(rb.valid)(buffer), [True] * 4)
        partial = fill(rb.init(4, OBS_DIM), range(2), push_jit)
        np.testing.assert_array_equal(self.variant(rb.valid)(partial), [True, True, False, False])
        np.testing.assert_array_equal(self.variant(oldest_first)(partial), [0, 1, 2, 3])


def test_push_traced_once_for_many_pushes():
    @jax.jit
    @chex.assert_max_traces(n=1)
    def push(buffer, *fields):
        return rb.push(buffer, *fields)

    buffer = fill(rb.init(3, OBS_DIM), range(8), push)
    assert actions_in_order(buffer) == [5, 6, 7]
