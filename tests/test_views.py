"""UAV-centred views by hand on a 3x4 map with a hole and two UAVs."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm.env import views
from jaxswarm.env.views import BLOCKED, OTHERS, UNVISITED, ViewSpec

# 3x4 map, hole at (1, 2); UAV 0 at (0, 0), UAV 1 at (2, 3); visited: (0, 0), (0, 1), (2, 3)
VISITABLE = np.ones((3, 4), bool)
VISITABLE[1, 2] = False
VISITED = np.zeros((3, 4), bool)
VISITED[0, 0] = VISITED[0, 1] = VISITED[2, 3] = True
POSITIONS = np.array([[0, 0], [2, 3]], np.int32)
ACTIVE = np.array([True, True])


def full(uav, positions=POSITIONS, active=ACTIVE):
    maps = views.field_maps(
        jnp.asarray(VISITABLE), jnp.asarray(VISITED), jnp.asarray(positions), active, uav
    )
    return np.asarray(views.full_view(maps, jnp.asarray(positions)[uav]))


def test_full_view_of_the_uav_in_the_corner_by_hand():
    view = full(0)
    assert view.shape == (5, 7, 3)  # (2R - 1, 2C - 1, channels)
    # canvas (u, v) shows grid (u - 2, v - 3): the grid fills rows 2..4, cols 3..6
    unvisited = [
        [0, 0, 0, 0, 0, 0, 0],
        [0, 0, 0, 0, 0, 0, 0],
        [0, 0, 0, 0, 0, 1, 1],
        [0, 0, 0, 1, 1, 0, 1],
        [0, 0, 0, 1, 1, 1, 0],
    ]
    blocked = [
        [1, 1, 1, 1, 1, 1, 1],
        [1, 1, 1, 1, 1, 1, 1],
        [1, 1, 1, 0, 0, 0, 0],
        [1, 1, 1, 0, 0, 1, 0],
        [1, 1, 1, 0, 0, 0, 0],
    ]
    others = np.zeros((5, 7))
    others[4, 6] = 1  # UAV 1 at grid (2, 3)
    np.testing.assert_array_equal(view[..., UNVISITED], unvisited)
    np.testing.assert_array_equal(view[..., BLOCKED], blocked)
    np.testing.assert_array_equal(view[..., OTHERS], others)


def test_full_view_of_the_uav_in_the_far_corner_by_hand():
    view = full(1)
    # UAV 1 at (2, 3) sits at the centre (2, 3): canvas (u, v) shows grid (u, v)
    unvisited = [
        [0, 0, 1, 1, 0, 0, 0],
        [1, 1, 0, 1, 0, 0, 0],
        [1, 1, 1, 0, 0, 0, 0],
        [0, 0, 0, 0, 0, 0, 0],
        [0, 0, 0, 0, 0, 0, 0],
    ]
    blocked = [
        [0, 0, 0, 0, 1, 1, 1],
        [0, 0, 1, 0, 1, 1, 1],
        [0, 0, 0, 0, 1, 1, 1],
        [1, 1, 1, 1, 1, 1, 1],
        [1, 1, 1, 1, 1, 1, 1],
    ]
    others = np.zeros((5, 7))
    others[0, 0] = 1
    np.testing.assert_array_equal(view[..., UNVISITED], unvisited)
    np.testing.assert_array_equal(view[..., BLOCKED], blocked)
    np.testing.assert_array_equal(view[..., OTHERS], others)


def test_others_channel_counts_other_active_uavs_only():
    positions = np.array([[1, 1], [1, 1], [1, 1]], np.int32)
    active = np.array([True, True, False])
    view = full(0, positions, active)
    # UAV 0 itself is not shown; UAV 1 on the same cell is; inactive UAV 2 is not
    assert view[2, 3, OTHERS] == 1 and view[..., OTHERS].sum() == 1


class ObserveVariants(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_observe_is_the_flat_view_plus_the_uav_one_hot(self):
        spec = ViewSpec(mode="full", max_uavs=3)
        fn = self.variant(
            lambda uav: views.observe(spec, VISITABLE, VISITED, POSITIONS, ACTIVE, uav)
        )
        for uav in (0, 1):
            obs = np.asarray(fn(uav))
            assert obs.shape == (views.obs_size(spec, 3, 4),) == (5 * 7 * 3 + 3,)
            np.testing.assert_array_equal(obs[:-3], full(uav).reshape(-1))
            np.testing.assert_array_equal(obs[-3:], np.eye(3)[uav])


def test_crop_and_pooled_map_by_hand():
    spec = ViewSpec(mode="crop+pooled", view_radius=1, pooled_size=3, max_uavs=2)
    obs = np.asarray(views.observe(spec, VISITABLE, VISITED, POSITIONS, ACTIVE, 0))
    assert obs.shape == (views.obs_size(spec, 3, 4),) == (9 * 3 + 9 * 3 + 2,)
    crop = obs[:27].reshape(3, 3, 3)
    np.testing.assert_array_equal(crop[..., UNVISITED], [[0, 0, 0], [0, 0, 0], [0, 1, 1]])
    np.testing.assert_array_equal(crop[..., BLOCKED], [[1, 1, 1], [1, 0, 0], [1, 0, 0]])
    pooled = obs[27:54].reshape(3, 3, 3)
    # canvas 5x7 -> odd blocks of 3x3 (9x9 window): block (1, 1) covers grid rows/cols -1..1,
    # where (1, 0) and (1, 1) are unvisited and 5 of 9 cells lie off the grid
    assert views.pool_blocks(3, 4, 3) == (3, 3)
    np.testing.assert_allclose(pooled[1, 1, UNVISITED], 2 / 9)
    np.testing.assert_allclose(pooled[1, 1, BLOCKED], 5 / 9)
    np.testing.assert_allclose(pooled[..., UNVISITED].sum() * 9, 8)  # all 8 unvisited cells
    np.testing.assert_allclose(pooled[..., OTHERS].sum() * 9, 1)
    np.testing.assert_array_equal(obs[-2:], [1, 0])


def test_pooled_mean_and_max_by_hand():
    spec = ViewSpec(mode="crop+pooled", view_radius=1, pooled_size=3, max_uavs=2, pooled="mean+max")
    obs = np.asarray(views.observe(spec, VISITABLE, VISITED, POSITIONS, ACTIVE, 0))
    assert obs.shape == (views.obs_size(spec, 3, 4),) == (9 * 3 + 9 * 4 + 2,)
    mean_only = ViewSpec(mode="crop+pooled", view_radius=1, pooled_size=3, max_uavs=2)
    plain = np.asarray(views.observe(mean_only, VISITABLE, VISITED, POSITIONS, ACTIVE, 0))
    np.testing.assert_array_equal(obs[:27], plain[:27])  # the crop is unchanged
    pooled = obs[27:63].reshape(3, 3, 4)
    np.testing.assert_array_equal(pooled[..., :3], plain[27:54].reshape(3, 3, 3))
    # UAV 0 at (0, 0): block (i, j) covers grid rows 3i-4..3i-2 and cols 3j-4..3j-2; the 8
    # unvisited cells fall 2, 3, 2 and 1 into blocks (1, 1), (1, 2), (2, 1) and (2, 2)
    np.testing.assert_allclose(pooled[..., UNVISITED] * 9, [[0, 0, 0], [0, 2, 3], [0, 2, 1]])
    np.testing.assert_array_equal(pooled[..., 3], [[0, 0, 0], [0, 1, 1], [0, 1, 1]])
    np.testing.assert_array_equal(obs[-2:], [1, 0])
    with pytest.raises(ValueError, match="pooled must be mean or mean"):
        ViewSpec(mode="crop+pooled", pooled="max")


@pytest.mark.parametrize("rows,cols", [(3, 4), (5, 2), (1, 6)])
def test_views_vmap_over_uavs_and_the_centre_cell_is_the_uav(rows, cols):
    spec = ViewSpec(mode="full", max_uavs=3)
    visitable = jnp.ones((rows, cols), bool)
    visited = jnp.zeros((rows, cols), bool)
    positions = jnp.array([[0, 0], [rows - 1, cols - 1], [rows // 2, cols // 2]], jnp.int32)
    obs = jax.vmap(views.observe, in_axes=(None, None, None, None, None, 0))(
        spec, visitable, visited, positions, jnp.ones(3, bool), jnp.arange(3)
    )
    assert obs.shape == (3, views.obs_size(spec, rows, cols))
    canvas = np.asarray(obs[:, :-3]).reshape(3, 2 * rows - 1, 2 * cols - 1, 3)
    # every UAV sees exactly the R x C grid as not blocked, whatever its cell
    assert np.all((1 - canvas[..., BLOCKED]).sum(axis=(1, 2)) == rows * cols)
    assert np.all(canvas[:, rows - 1, cols - 1, BLOCKED] == 0)


# --------------------------------------------------------------------------- frontier guide

FAR = 12  # rows * cols of the 3x4 map: unreachable


class FrontierGuide(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_distances_and_flags_by_hand_around_the_hole(self):
        # only (1, 3) unvisited: the path from the left half goes round the hole at (1, 2)
        visited = VISITABLE.copy()
        visited[1, 3] = False
        dist = self.variant(views.frontier_distance)(VISITABLE, visited)
        expect = [[4, 3, 2, 1], [5, 4, FAR, 0], [4, 3, 2, 1]]
        np.testing.assert_array_equal(dist, expect)
        guide = self.variant(views.frontier_guide)
        # flags in MOVES order (left, up, right, down)
        cases = {
            (1, 1): [0, 1, 0, 1],
            (0, 0): [0, 0, 1, 0],
            (0, 3): [0, 0, 0, 1],
            (1, 0): [0, 1, 1, 1],
        }
        for cell, flags in cases.items():
            np.testing.assert_array_equal(guide(VISITABLE, visited, jnp.array(cell)), flags)

    @chex.variants(with_jit=True, without_jit=True)
    def test_all_visited_or_cut_off_flags_nothing(self):
        guide = self.variant(views.frontier_guide)
        np.testing.assert_array_equal(guide(VISITABLE, VISITABLE, jnp.array([0, 0])), [0] * 4)
        # 1x3 corridor with its middle blocked: (0, 2) is unvisited but cannot be reached
        visitable, visited = np.array([[True, False, True]]), np.array([[True, False, False]])
        dist = views.frontier_distance(visitable, visited)
        np.testing.assert_array_equal(dist, [[3, 3, 0]])
        np.testing.assert_array_equal(guide(visitable, visited, jnp.array([0, 0])), [0] * 4)


def test_guide_in_the_observation_by_hand():
    spec = ViewSpec(mode="full", max_uavs=2, guide="frontier")
    plain = ViewSpec(mode="full", max_uavs=2)
    assert views.obs_size(spec, 3, 4) == views.obs_size(plain, 3, 4) + 4
    for uav, flags in ((0, [0, 0, 0, 1]), (1, [1, 1, 0, 0])):
        # UAV 0 at (0, 0): (1, 0) is unvisited, (0, 1) is visited and 1 from (0, 2) like
        # (0, 0) itself; UAV 1 at (2, 3): (2, 2) and (1, 3) are unvisited
        obs = np.asarray(views.observe(spec, VISITABLE, VISITED, POSITIONS, ACTIVE, uav))
        without = np.asarray(views.observe(plain, VISITABLE, VISITED, POSITIONS, ACTIVE, uav))
        np.testing.assert_array_equal(obs[:-6], without[:-2])  # the view is unchanged
        np.testing.assert_array_equal(obs[-6:-2], flags)
        np.testing.assert_array_equal(obs[-2:], np.eye(2)[uav])
        np.testing.assert_array_equal(views.guide_q(spec, jnp.asarray(obs)), flags)
    with pytest.raises(ValueError, match="guide_q needs guide"):
        views.guide_q(plain, jnp.zeros(5))
    with pytest.raises(ValueError, match="guide must be none or frontier"):
        ViewSpec(guide="nearest")


def test_first_flag_by_hand():
    flags = jnp.array(
        [[0, 1, 1, 0], [1, 1, 1, 1], [0, 0, 0, 0], [0, 0, 0, 1], [0, 1, 0, 1]], jnp.float32
    )
    expected = [[0, 1, 0, 0], [1, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1], [0, 1, 0, 0]]
    np.testing.assert_array_equal(views.first_flag(flags), expected)
    np.testing.assert_array_equal(jax.jit(views.first_flag)(flags), expected)


@pytest.mark.parametrize(
    "spec",
    [
        ViewSpec(max_uavs=3),
        ViewSpec(mode="crop+pooled", view_radius=1, pooled_size=3, max_uavs=3),
        ViewSpec(mode="crop+pooled", view_radius=1, pooled_size=3, pooled="mean+max", max_uavs=3,
                 guide="frontier"),
    ],
)  # fmt: skip
def test_sees_others_by_hand(spec):
    # a 3x4 map with a hole; the crop of radius 1 around (0, 0) never shows (2, 3), the full view
    # and the pooled map do; a UAV in another's cell sees it; an inactive slot is no one
    visitable = np.ones((3, 4), bool)
    visitable[1, 2] = False
    visited = np.zeros((3, 4), bool)
    positions = jnp.array([[0, 0], [2, 3], [0, 0]])
    cases = {
        (True, False, False): [False, True, True],  # one UAV: slot 0 alone
        (True, True, False): [True, True, True],  # the far corner
        (True, False, True): [True, True, True],  # the same cell
    }
    for active, expected in cases.items():
        obs = jnp.stack(
            [
                views.observe(spec, visitable, visited, positions, jnp.array(active), u)
                for u in range(3)
            ]
        )
        assert [bool(views.sees_others(spec, o)) for o in obs] == expected
        np.testing.assert_array_equal(
            jax.jit(views.sees_others, static_argnums=0)(spec, obs), expected
        )


def test_guide_under_vmap_equals_one_map_at_a_time():
    # the relaxation runs as many rounds as the slowest map needs; each result stays its own
    key = jax.random.key(3)
    visitable = jax.random.uniform(key, (6, 5, 7)) > 0.2
    visited = jax.random.uniform(jax.random.key(4), (6, 5, 7)) > 0.1 * jnp.arange(6)[:, None, None]
    batched = jax.vmap(views.frontier_distance)(visitable, visited)
    for i in range(6):
        np.testing.assert_array_equal(batched[i], views.frontier_distance(visitable[i], visited[i]))
    reached = np.where(np.asarray(batched) < 35, np.asarray(batched), 0)
    assert len(np.unique(reached.max(axis=(1, 2)))) > 2  # the maps need different rounds
