"""Tests of the learner: network inputs, epsilon-greedy, Q targets, and the fit against NumPy.

The NumPy reference below is written from the spec, not from the code: the plain network
``q = head((x W1 + b1) W2 + b2)`` with explicit matrices in float64, Keras' MSE (mean over the
4 outputs and over the batch), its analytic gradient, and Keras' RMSprop
``v <- rho v + (1 - rho) g^2; w <- w - lr g / (sqrt(v) + eps)`` (eps outside the square root).
"""

from __future__ import annotations

from functools import partial

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm.agents.paper import replay as rb
from jaxswarm.agents.paper.nets import QNetwork, apply_collapsed, init_params
from jaxswarm.agents.paper.paper import (
    allowed_actions,
    fit,
    hparams_from_config,
    make_optimizer,
    next_drone_map,
    observe,
    own_drone_map,
    q_values,
    select_action,
    td_targets,
    training_input,
    visited_channel,
)
from jaxswarm.config import TrainConfig
from jaxswarm.env import env
from tests.conftest import assert_weights_agree
from tests.xla_options import FAST_COMPILE

L, U, R, D = env.LEFT, env.UP, env.RIGHT, env.DOWN
NEW, REV, INV = env.NEW_CELL_REWARD, env.REVISIT_REWARD, env.INVALID_REWARD


fit_jit = jax.jit(fit, static_argnames="cfg", compiler_options=FAST_COMPILE)
push_jit = jax.jit(rb.push)


# ---------------------------------------------------------------------------------------------
# NumPy reference of the network, the loss and Keras' RMSprop
# ---------------------------------------------------------------------------------------------


def to_np(params: dict) -> dict[str, np.ndarray]:
    p = params["params"]
    return {
        "W1": np.asarray(p["hidden"]["kernel"], np.float64),
        "b1": np.asarray(p["hidden"]["bias"], np.float64),
        "W2": np.asarray(p["out"]["kernel"], np.float64),
        "b2": np.asarray(p["out"]["bias"], np.float64),
    }


def np_forward(p, x, head):
    h = x @ p["W1"] + p["b1"]
    z = h @ p["W2"] + p["b2"]
    if head == "softmax":
        e = np.exp(z - z.max(axis=-1, keepdims=True))
        return h, e / e.sum(axis=-1, keepdims=True)
    return h, z


def np_loss_grad(p, x, y, head):
    """Keras MSE over a batch ``x (n, d)``, ``y (n, 4)`` and its gradient, by hand."""
    n = x.shape[0]
    h, q = np_forward(p, x, head)
    loss = np.mean((q - y) ** 2)
    dq = 2.0 * (q - y) / (4 * n)
    dz = q * (dq - np.sum(dq * q, axis=-1, keepdims=True)) if head == "softmax" else dq
    dh = dz @ p["W2"].T
    grads = {"W1": x.T @ dh, "b1": dh.sum(0), "W2": h.T @ dz, "b2": dz.sum(0)}
    return loss, grads


def np_rmsprop(p, v, g, cfg):
    v = {k: cfg.rms_decay * v[k] + (1 - cfg.rms_decay) * g[k] ** 2 for k in p}
    p = {k: p[k] - cfg.learning_rate * g[k] / (np.sqrt(v[k]) + cfg.rms_eps) for k in p}
    return p, v


def np_targets(p, obs, action, reward, next_obs, terminal, cfg):
    _, q_obs = np_forward(p, obs, cfg.head)
    _, q_next = np_forward(p, next_obs, cfg.head)
    best = q_next.max(-1) if cfg.target == "max" else q_next.argmax(-1).astype(np.float64)
    if cfg.terminal_targets:
        best = np.where(terminal, 0.0, best)
    y = q_obs.copy()
    y[np.arange(len(action)), action] = reward + cfg.gamma * best
    return y


def np_fit(p, v, samples, cfg, orders, fit_obs=None):
    """Targets once from ``p``, then per epoch the minibatches of ``orders[epoch]``, fitted on
    ``fit_obs`` (default: the inputs the targets were predicted from)."""
    obs, action, reward, next_obs, terminal = samples
    y = np_targets(p, obs, action, reward, next_obs, terminal, cfg)
    x = obs if fit_obs is None else fit_obs
    loss = None
    for order in orders:
        for start in range(0, len(order), cfg.batch_size):
            rows = order[start : start + cfg.batch_size]
            loss, g = np_loss_grad(p, x[rows], y[rows], cfg.head)
            p, v = np_rmsprop(p, v, g, cfg)
    return p, v, loss


def random_params(key, obs_dim, hidden, head, bias_scale=0.1):
    """Glorot kernels and non-zero biases (so the bias paths of the fold are exercised)."""
    del head  # the parameters do not depend on the head: one compilation for both
    return _random_params(key, obs_dim, hidden, bias_scale)


@partial(jax.jit, static_argnums=(1, 2), compiler_options=FAST_COMPILE)
def _random_params(key, obs_dim, hidden, bias_scale):
    params = init_params(key, obs_dim, hidden, "linear")
    k1, k2 = jax.random.split(jax.random.fold_in(key, 7))
    p = params["params"]
    return {
        "params": {
            "hidden": {
                "kernel": p["hidden"]["kernel"],
                "bias": bias_scale * jax.random.normal(k1, (hidden,)),
            },
            "out": {"kernel": p["out"]["kernel"], "bias": bias_scale * jax.random.normal(k2, (4,))},
        }
    }


def random_memory(seed: int, capacity: int, pushes: int, obs_dim: int, same: bool = False):
    """A replay memory of ``pushes`` random transitions (0/1 inputs, the env's rewards)."""
    rng = np.random.default_rng(seed)
    memory = rb.init(capacity, obs_dim)
    first = None
    for _ in range(pushes):
        t = (
            rng.random(obs_dim) < 0.4,
            int(rng.integers(4)),
            float(rng.choice([NEW * 1.5, NEW * 4.0, REV - 0.1, INV])),
            rng.random(obs_dim) < 0.4,
            bool(rng.random() < 0.3),
        )
        if same:
            first = first or t
            t = first
        memory = push_jit(memory, jnp.asarray(t[0]), t[1], t[2], jnp.asarray(t[3]), t[4])
    return memory


def np_samples(memory: rb.Replay, slots: np.ndarray):
    return (
        np.asarray(memory.obs, np.float64)[slots],
        np.asarray(memory.action)[slots],
        np.asarray(memory.reward, np.float64)[slots],
        np.asarray(memory.next_obs, np.float64)[slots],
        np.asarray(memory.terminal)[slots],
    )


def zero_state(p):
    return {k: np.zeros_like(value) for k, value in p.items()}


def assert_params_close(params, expected, rtol=1e-5, atol=1e-6):
    got = to_np(params)
    for name in expected:
        np.testing.assert_allclose(got[name], expected[name], rtol=rtol, atol=atol, err_msg=name)


def rms_velocity(opt_state) -> dict[str, np.ndarray]:
    """The ``nu`` of optax's RMSprop state, renamed to the reference's keys."""
    states = jax.tree.leaves(opt_state, is_leaf=lambda node: hasattr(node, "nu"))
    (state,) = [node for node in states if hasattr(node, "nu")]
    return to_np(state.nu)


# ---------------------------------------------------------------------------------------------
# td_targets
# ---------------------------------------------------------------------------------------------

Q_OBS = np.array([[0.1, 0.2, 0.3, 0.4], [1.0, 2.0, 3.0, 4.0], [-1.0, 0.0, 5.0, 2.0]], np.float32)
Q_NEXT = np.array([[0.5, 0.9, 0.2, 0.1], [3.0, 1.0, 4.0, 1.0], [2.0, 7.0, 1.0, 8.0]], np.float32)
ACTION = np.array([R, L, D], np.int32)
REWARD = np.array([10.0, -5.0, 1.0], np.float32)
TERMINAL = np.array([False, True, False])


def hand_targets(y: list[float]) -> np.ndarray:
    """Q_OBS with the taken actions' entries (2, 0, 3) replaced by ``y``."""
    out = Q_OBS.copy()
    out[0, 2], out[1, 0], out[2, 3] = y
    return out


# gamma = 0.5; max Q(s') = 0.9, 4, 8; argmax Q(s') = 1, 2, 3; the second transition is terminal
TD_CASES = {
    ("max", True): hand_targets([10.0 + 0.5 * 0.9, -5.0, 1.0 + 0.5 * 8]),
    ("max", False): hand_targets([10.0 + 0.5 * 0.9, -5.0 + 0.5 * 4, 1.0 + 0.5 * 8]),
    ("argmax", True): hand_targets([10.0 + 0.5 * 1, -5.0, 1.0 + 0.5 * 3]),
    ("argmax", False): hand_targets([10.0 + 0.5 * 1, -5.0 + 0.5 * 2, 1.0 + 0.5 * 3]),
}


class TdTargetsTest(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_every_variant_by_hand(self):
        for (target, terminal_targets), expected in TD_CASES.items():
            cfg = TrainConfig(gamma=0.5, target=target, terminal_targets=terminal_targets)
            fn = self.variant(lambda *a, cfg=cfg: td_targets(*a, cfg))
            got = fn(Q_OBS, Q_NEXT, ACTION, REWARD, TERMINAL)
            chex.assert_shape(got, (3, 4))
            np.testing.assert_allclose(got, expected, rtol=1e-6, err_msg=f"{target}")

    @chex.variants(with_jit=True, without_jit=True)
    def test_unbatched_transition(self):
        cfg = TrainConfig(gamma=0.5)
        fn = self.variant(lambda *a: td_targets(*a, cfg))
        got = fn(Q_OBS[2], Q_NEXT[2], ACTION[2], REWARD[2], TERMINAL[2])
        np.testing.assert_allclose(got, [-1.0, 0.0, 5.0, 5.0], rtol=1e-6)


def test_argmax_target_is_the_published_index():
    """With rewards of hundreds, the index target is the reward plus at most 3 gamma."""
    cfg = TrainConfig(target="argmax", terminal_targets=False)
    q_next = jnp.asarray([[0.0, 0.0, 0.0, 100.0]])
    y = td_targets(jnp.zeros((1, 4)), q_next, jnp.asarray([1]), jnp.asarray([NEW]), False, cfg)
    np.testing.assert_allclose(y[0], [0.0, NEW + 3 * cfg.gamma, 0.0, 0.0], rtol=1e-6)


# ---------------------------------------------------------------------------------------------
# The network and its collapsed form
# ---------------------------------------------------------------------------------------------


def plain_forward(params, x, head):
    return QNetwork(167, head).apply(params, x)


def folded_forward(params, x, head):
    return apply_collapsed(params, x, head)


def mse_of(forward):
    def loss(params, x, y, head):
        return jnp.mean((forward(params, x, head) - y) ** 2)

    return loss


plain_value_and_grad = jax.jit(jax.value_and_grad(mse_of(plain_forward)), static_argnums=3)
folded_value_and_grad = jax.jit(jax.value_and_grad(mse_of(folded_forward)), static_argnums=3)


OBS_DIM = 2 * 3 * 3  # a 2x3 map, 3 channels: every network test shares these shapes


def random_batch(seed, n=7, scale=1.0):
    """``x (n, OBS_DIM)`` 0/1 inputs and ``y (n, 4)`` normal targets times ``scale``."""
    rng = np.random.default_rng(seed)
    x = (rng.random((n, OBS_DIM)) < 0.4).astype(np.float32)
    return jnp.asarray(x), jnp.asarray(scale * rng.standard_normal((n, 4)), jnp.float32)


def test_numpy_reference_matches_jax_grad_of_the_plain_network():
    """Check the reference itself against jax.grad of ``QNetwork.apply`` (no collapsing)."""
    for head in ("softmax", "linear"):
        params = random_params(jax.random.key(3), OBS_DIM, 167, head)
        x, y = random_batch(4, scale=50.0)
        value, grads = plain_value_and_grad(params, x, y, head)
        ref_value, ref_grads = np_loss_grad(to_np(params), np.asarray(x), np.asarray(y), head)
        np.testing.assert_allclose(value, ref_value, rtol=1e-5)
        for name, got in to_np(grads).items():
            np.testing.assert_allclose(got, ref_grads[name], rtol=1e-4, atol=1e-5, err_msg=name)


@pytest.mark.parametrize("head", ["softmax", "linear"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_apply_collapsed_equals_plain_network_values_and_grads(head, seed):
    params = random_params(jax.random.key(seed), OBS_DIM, 167, head)
    x, y = random_batch(seed, scale=1.0 if head == "softmax" else 100.0)

    plain = plain_forward(params, x, head)
    np.testing.assert_allclose(folded_forward(params, x, head), plain, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(folded_forward(params, x[0], head), plain[0], rtol=1e-5, atol=1e-6)

    loss_plain, g_plain = plain_value_and_grad(params, x, y, head)
    loss_folded, g_folded = folded_value_and_grad(params, x, y, head)
    np.testing.assert_allclose(loss_folded, loss_plain, rtol=1e-5)
    chex.assert_trees_all_equal_shapes(g_plain, g_folded)
    scale_g = max(float(jnp.max(jnp.abs(leaf))) for leaf in jax.tree.leaves(g_plain))
    for a, b in zip(jax.tree.leaves(g_plain), jax.tree.leaves(g_folded), strict=True):
        np.testing.assert_allclose(b, a, rtol=1e-5, atol=1e-6 * max(scale_g, 1.0))


def test_apply_collapsed_grads_under_vmap_per_uav():
    """Per-UAV networks: vmapped gradients of the fold equal the plain network's, UAV by UAV."""
    head = "linear"
    nets = [random_params(jax.random.key(9 + uav), OBS_DIM, 167, head) for uav in range(2)]
    params = jax.tree.map(lambda *leaves: jnp.stack(leaves), *nets)
    batches = [random_batch(20 + uav, scale=100.0) for uav in range(2)]
    x, y = (jnp.stack(parts) for parts in zip(*batches, strict=True))
    _, g_plain = jax.vmap(lambda p, x, y: plain_value_and_grad(p, x, y, head))(params, x, y)
    _, g_fold = jax.vmap(lambda p, x, y: folded_value_and_grad(p, x, y, head))(params, x, y)
    for uav in range(2):
        _, g_one = folded_value_and_grad(
            jax.tree.map(lambda leaf, u=uav: leaf[u], params), x[uav], y[uav], head
        )
        chex.assert_trees_all_close(
            jax.tree.map(lambda leaf, u=uav: leaf[u], g_fold), g_one, rtol=1e-5, atol=1e-4
        )
    for a, b in zip(jax.tree.leaves(g_plain), jax.tree.leaves(g_fold), strict=True):
        np.testing.assert_allclose(b, a, rtol=1e-5, atol=1e-4)


def test_network_shapes_and_init():
    params = random_params(jax.random.key(0), OBS_DIM, 167, "softmax", 0.0)  # plain init
    p = params["params"]
    assert p["hidden"]["kernel"].shape == (OBS_DIM, 167) and p["out"]["kernel"].shape == (167, 4)
    assert not np.any(np.asarray(p["hidden"]["bias"])) and not np.any(np.asarray(p["out"]["bias"]))
    limit = np.sqrt(6.0 / (OBS_DIM + 167))  # Glorot uniform
    kernel = np.asarray(p["hidden"]["kernel"])
    assert np.max(np.abs(kernel)) <= limit and np.max(np.abs(kernel)) > 0.8 * limit
    q = apply_collapsed(params, jnp.ones((5, OBS_DIM)), "softmax")
    np.testing.assert_allclose(jnp.sum(q, axis=-1), np.ones(5), rtol=1e-6)


# ---------------------------------------------------------------------------------------------
# fit against the NumPy reference
# ---------------------------------------------------------------------------------------------

FIT_VARIANTS = [
    dict(head="softmax", target="max", terminal_targets=True),  # the paper as written
    dict(head="softmax", target="argmax", terminal_targets=False),  # the published code
    dict(head="linear", target="max", terminal_targets=True),  # a real Q-function
]


@pytest.mark.parametrize("variant", FIT_VARIANTS)
@pytest.mark.parametrize("pushes", [4, 13])
def test_fit_full_batch_matches_numpy(variant, pushes):
    """Memory <= batch: 2 epochs of one batch each over the valid samples only."""
    obs_dim, capacity = OBS_DIM, 10
    cfg = TrainConfig(memory_size=capacity, **variant)
    params = random_params(jax.random.key(pushes), obs_dim, cfg.hidden, cfg.head)
    opt_state = make_optimizer(cfg).init(params)
    memory = random_memory(100 + pushes, capacity, pushes, obs_dim)
    new_params, new_state, loss = fit_jit(params, opt_state, memory, jax.random.key(1), cfg)

    slots = np.arange(min(pushes, capacity))
    p0 = to_np(params)
    expected, velocity, expected_loss = np_fit(
        p0, zero_state(p0), np_samples(memory, slots), cfg, [slots, slots]
    )
    assert_params_close(new_params, expected)
    got_velocity = rms_velocity(new_state)
    for name in velocity:
        np.testing.assert_allclose(got_velocity[name], velocity[name], rtol=1e-4, atol=1e-9)
    np.testing.assert_allclose(loss, expected_loss, rtol=1e-5)
    assert not np.allclose(to_np(new_params)["W2"], p0["W2"])  # it did learn something


def test_fit_zeros_predicts_targets_from_the_visitable_map_and_fits_on_zeros():
    """Defect 3 as coded: both target predictions see the stored inputs (visitable channel
    set); only the inputs given to the fit carry zeros in channel 2."""
    obs_dim, capacity, pushes = OBS_DIM, 10, 7
    cfg = TrainConfig(memory_size=capacity, train_third_channel="zeros", target="argmax")
    params = random_params(jax.random.key(5), obs_dim, cfg.hidden, cfg.head)
    memory = random_memory(205, capacity, pushes, obs_dim)
    third = np.arange(obs_dim) % 3 == 2
    memory = memory.replace(  # a visitable channel that is set, as the env's mask is
        obs=memory.obs | jnp.asarray(third), next_obs=memory.next_obs | jnp.asarray(third)
    )
    opt_state = make_optimizer(cfg).init(params)
    new_params, _, _ = fit_jit(params, opt_state, memory, jax.random.key(1), cfg)
    slots = np.arange(pushes)
    samples = np_samples(memory, slots)
    p0 = to_np(params)
    zeroed = samples[0] * ~third
    expected, _, _ = np_fit(p0, zero_state(p0), samples, cfg, [slots, slots], fit_obs=zeroed)
    assert_params_close(new_params, expected)
    # targets from the zeroed inputs (the old model of the defect) give other weights
    old = (zeroed, *samples[1:3], samples[3] * ~third, samples[4])
    other, _, _ = np_fit(p0, zero_state(p0), old, cfg, [slots, slots])
    assert not np.allclose(other["W1"], expected["W1"], rtol=1e-5, atol=1e-6)


def with_garbage(memory: rb.Replay) -> rb.Replay:
    """Fill the empty slots (beyond ``size``) with finite junk: a fit must never see them."""
    empty = ~np.asarray(rb.valid(memory))
    obs = np.asarray(memory.obs).copy()
    obs[empty] = True
    next_obs = np.asarray(memory.next_obs).copy()
    next_obs[empty] = True
    reward = np.asarray(memory.reward).copy()
    reward[empty] = 1e4
    action = np.asarray(memory.action).copy()
    action[empty] = 3
    return memory.replace(
        obs=jnp.asarray(obs),
        next_obs=jnp.asarray(next_obs),
        reward=jnp.asarray(reward),
        action=jnp.asarray(action),
        terminal=jnp.asarray(empty | np.asarray(memory.terminal)),
    )


@pytest.mark.parametrize("batch_size", [63, 4])
def test_fit_ignores_empty_slots(batch_size):
    obs_dim = OBS_DIM
    cfg = TrainConfig(memory_size=10, batch_size=batch_size, head="linear")
    params = random_params(jax.random.key(2), obs_dim, cfg.hidden, cfg.head)
    opt_state = make_optimizer(cfg).init(params)
    memory = random_memory(5, 10, 5, obs_dim)
    key = jax.random.key(4)
    clean = fit_jit(params, opt_state, memory, key, cfg)
    dirty = fit_jit(params, opt_state, with_garbage(memory), key, cfg)
    chex.assert_trees_all_close(clean, dirty, rtol=1e-6, atol=1e-7)


def keyed_orders(key, memory: rb.Replay, epochs: int) -> list[np.ndarray]:
    """The shuffle as ``fit`` documents it: per epoch, valid slots sorted by uniform noise from
    ``fold_in(key, epoch)`` (mirrors the implementation; update it if the shuffle changes)."""
    valid = np.asarray(rb.valid(memory))
    orders = []
    for epoch in range(epochs):
        noise = np.asarray(jax.random.uniform(jax.random.fold_in(key, epoch), (memory.capacity,)))
        order = np.argsort(np.where(valid, noise, 2.0), kind="stable")
        orders.append(order[: int(memory.size)])
    return orders


@pytest.mark.parametrize("pushes", [10, 13, 5])
def test_fit_minibatches_match_numpy_with_the_same_order(pushes):
    """Memory 10, batch 4: 3 minibatches (4, 4, 2) per epoch when full; with 5 samples (4, 1)."""
    obs_dim = OBS_DIM
    cfg = TrainConfig(memory_size=10, batch_size=4, head="linear", target="max")
    params = random_params(jax.random.key(pushes), obs_dim, cfg.hidden, cfg.head)
    opt_state = make_optimizer(cfg).init(params)
    memory = random_memory(pushes, 10, pushes, obs_dim)
    key = jax.random.key(11)
    new_params, new_state, loss = fit_jit(params, opt_state, memory, key, cfg)

    orders = keyed_orders(key, memory, cfg.epochs)
    for order in orders:  # every valid sample exactly once per epoch
        assert sorted(order.tolist()) == list(range(min(pushes, 10)))
    p0 = to_np(params)
    samples = np_samples(memory, np.arange(10))
    expected, velocity, expected_loss = np_fit(p0, zero_state(p0), samples, cfg, orders)
    assert_params_close(new_params, expected)
    got_velocity = rms_velocity(new_state)
    for name in velocity:
        np.testing.assert_allclose(got_velocity[name], velocity[name], rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(loss, expected_loss, rtol=1e-5)  # the last batch with samples


def test_fit_loss_is_that_of_the_last_batch_with_samples():
    """With 5 samples the third batch is empty: the loss reported is the second batch's."""
    cfg = TrainConfig(memory_size=10, batch_size=4, head="linear")
    params = random_params(jax.random.key(5), OBS_DIM, cfg.hidden, cfg.head)
    opt_state = make_optimizer(cfg).init(params)
    memory = random_memory(5, 10, 5, OBS_DIM)  # batches of 4, 1 and 0 samples per epoch
    key = jax.random.key(11)
    *_, loss = fit_jit(params, opt_state, memory, key, cfg)
    p0 = to_np(params)
    orders = keyed_orders(key, memory, cfg.epochs)
    *_, expected_loss = np_fit(p0, zero_state(p0), np_samples(memory, np.arange(10)), cfg, orders)
    assert expected_loss > 1.0
    np.testing.assert_allclose(loss, expected_loss, rtol=1e-5)


@pytest.mark.parametrize("pushes, steps_per_epoch", [(10, 3), (8, 2), (5, 2), (3, 1)])
def test_fit_minibatch_step_count_with_equal_samples(pushes, steps_per_epoch):
    """With identical samples every batch has the same gradient, whatever the order or its size:
    the result depends only on the number of RMSprop steps, ceil(size / batch) per epoch (no
    step, not even a decay of the RMS state, for a batch with no sample)."""
    obs_dim = OBS_DIM
    cfg = TrainConfig(memory_size=10, batch_size=4, head="linear")
    params = random_params(jax.random.key(6), obs_dim, cfg.hidden, cfg.head)
    opt_state = make_optimizer(cfg).init(params)
    memory = random_memory(3, 10, pushes, obs_dim, same=True)
    new_params, new_state, _ = fit_jit(params, opt_state, memory, jax.random.key(0), cfg)

    p0 = to_np(params)
    one = np.zeros(steps_per_epoch * cfg.epochs, int)  # sample 0, one step per batch
    orders = [one[:steps_per_epoch], one[steps_per_epoch:]]
    expected, velocity, _ = np_fit(
        p0, zero_state(p0), np_samples(memory, np.arange(10)), cfg.replace(batch_size=1), orders
    )
    assert_params_close(new_params, expected)
    got_velocity = rms_velocity(new_state)
    for name in velocity:
        np.testing.assert_allclose(got_velocity[name], velocity[name], rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("variant", FIT_VARIANTS)
@pytest.mark.parametrize("batch_size", [63, pytest.param(4, marks=pytest.mark.slow)])
def test_fit_with_traced_hparams_is_bit_identical_to_the_config_constants(variant, batch_size):
    """gamma and the learning rate as traced leaves change no bit (XLA must not fuse the target's
    ``r + gamma * best`` into an FMA that it does not form with a constant gamma)."""
    cfg = TrainConfig(memory_size=10, batch_size=batch_size, **variant)
    params = random_params(jax.random.key(7), OBS_DIM, cfg.hidden, cfg.head)
    opt_state = make_optimizer(cfg).init(params)
    memory = random_memory(8, 10, 10, OBS_DIM)
    hp = hparams_from_config(cfg, env.square_params(2, 3, 1))
    traced = jax.jit(lambda p, o, m, k, h: fit(p, o, m, k, cfg, h))
    constant = jax.jit(lambda p, o, m, k: fit(p, o, m, k, cfg))
    a, b = (params, opt_state), (params, opt_state)
    for step in range(5):
        key = jax.random.key(step)
        a = traced(*a, memory, key, hp)[:2]
        b = constant(*b, memory, key)[:2]
    chex.assert_trees_all_equal(a, b)
    # and the leaves are used: another learning rate, another result
    other = traced(params, opt_state, memory, key, hp.replace(learning_rate=jnp.float32(0.1)))
    assert not np.allclose(other[0]["params"]["out"]["kernel"], b[0]["params"]["out"]["kernel"])


class TracedGammaTest(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_a_traced_gamma_gives_the_config_targets(self):
        for (target, terminal_targets), expected in TD_CASES.items():
            cfg = TrainConfig(gamma=0.9, target=target, terminal_targets=terminal_targets)
            fn = self.variant(lambda *a, cfg=cfg: td_targets(*a, cfg, jnp.float32(0.5)))
            got = fn(Q_OBS, Q_NEXT, ACTION, REWARD, TERMINAL)
            np.testing.assert_allclose(got, expected, rtol=1e-6, err_msg=f"{target}")


def test_fit_traced_once_across_memory_contents():
    cfg = TrainConfig(memory_size=10, head="linear")

    @partial(jax.jit, compiler_options=FAST_COMPILE)
    @chex.assert_max_traces(n=1)
    def step(params, opt_state, memory, key):
        return fit(params, opt_state, memory, key, cfg)

    params = random_params(jax.random.key(0), OBS_DIM, cfg.hidden, cfg.head)
    opt_state = make_optimizer(cfg).init(params)
    for pushes in (1, 4, 9):
        params, opt_state, loss = step(
            params,
            opt_state,
            random_memory(pushes, 10, pushes, OBS_DIM),
            jax.random.key(pushes),
        )
        chex.assert_tree_all_finite((params, loss))


# ---------------------------------------------------------------------------------------------
# Epsilon-greedy and allowed moves
# ---------------------------------------------------------------------------------------------


def counts(actions) -> np.ndarray:
    return np.bincount(np.asarray(actions).ravel(), minlength=4)


KEYS = jax.random.split(jax.random.key(1), 4000)


@jax.jit
def select_many(q, epsilon):
    """``select_action`` for each of the 4000 ``KEYS`` and each row of ``q (m, 4)``: (m, 4000)."""
    per_key = jax.vmap(select_action, in_axes=(0, None, None, None))
    return jax.vmap(per_key, in_axes=(None, 0, None, None))(KEYS, q, epsilon, None)


@jax.jit
def select_many_allowed(q, epsilon, allowed):
    return jax.vmap(select_action, in_axes=(0, None, None, None))(KEYS, q, epsilon, allowed)


Q_ROWS = np.random.default_rng(0).standard_normal((8, 4)).astype(np.float32)


def test_epsilon_zero_is_greedy():
    actions = select_many(Q_ROWS, 0.0)
    assert actions.dtype == jnp.int32
    np.testing.assert_array_equal(actions, np.repeat(np.argmax(Q_ROWS, axis=1)[:, None], 4000, 1))
    assert len(set(np.argmax(Q_ROWS, axis=1).tolist())) > 1  # the rows prefer different moves


def test_epsilon_one_is_uniform_and_ignores_q():
    q = np.zeros((8, 4), np.float32)
    q[np.arange(8), np.arange(8) % 4] = 1e6  # a strong preference, ignored when exploring
    actions = np.asarray(select_many(q, 1.0))
    c = counts(actions[0])  # 4000 draws
    chi2 = np.sum((c - 1000) ** 2 / 1000)
    assert chi2 < 30.0, c  # 3 degrees of freedom: P(chi2 > 30) ~ 1e-6 for a uniform draw
    for row in actions[1:]:  # the same keys with another preferred move: the same draws
        np.testing.assert_array_equal(row, actions[0])


def test_epsilon_between():
    eps = 0.4
    actions = np.asarray(select_many(Q_ROWS, eps))
    greedy_share = np.mean(actions == np.argmax(Q_ROWS, axis=1)[:, None])
    assert abs(greedy_share - (1 - eps + eps / 4)) < 0.02  # 0.7, sd ~ 0.0025


allowed_jit = jax.jit(allowed_actions)


def non_square_params() -> env.EnvParams:
    mask = np.ones((3, 5), bool)
    mask[1, 3] = False  # a hole right of (1, 2) and below (0, 3)
    return env.make_params(mask, (0, 0), 1, 20)


@pytest.mark.parametrize(
    "position, expected",
    [
        ((0, 0), [False, False, True, True]),  # top-left corner: right, down
        ((2, 4), [True, True, False, False]),  # bottom-right corner of the 3x5 map
        ((0, 4), [True, False, False, True]),  # top-right
        ((1, 2), [True, True, False, True]),  # the hole at (1, 3) blocks right
        ((0, 3), [True, False, True, False]),  # the hole below
        ((2, 1), [True, True, True, False]),
    ],
)
def test_allowed_actions_non_square(position, expected):
    got = allowed_jit(jnp.asarray(position, jnp.int32), non_square_params())
    np.testing.assert_array_equal(got, expected)


@pytest.mark.parametrize("position", [(0, 0), (2, 4), (1, 2)])
def test_masked_selection_never_picks_a_disallowed_move(position):
    allowed = allowed_jit(jnp.asarray(position, jnp.int32), non_square_params())
    allowed_np = np.asarray(allowed)
    q = jnp.asarray([5.0, 4.0, 3.0, 2.0])  # prefers the disallowed moves first
    for eps in (1.0, 0.5, 0.0):
        actions = np.asarray(select_many_allowed(q, eps, allowed))
        assert np.all(allowed_np[actions]), (position, eps, counts(actions))
        if eps == 1.0:  # uniform over the allowed moves
            share = counts(actions)[allowed_np] / len(actions)
            assert np.all(np.abs(share - 1 / allowed_np.sum()) < 0.05), counts(actions)
        if eps == 0.0:  # the best allowed move by q
            assert np.all(actions == np.flatnonzero(allowed_np)[0])


# ---------------------------------------------------------------------------------------------
# Network inputs
# ---------------------------------------------------------------------------------------------


def scene():
    """3x5 map with a hole at (1, 3); two UAVs at (0, 1) and (2, 4)."""
    params = env.make_params(
        np.array([[1, 1, 1, 1, 1], [1, 1, 1, 0, 1], [1, 1, 1, 1, 1]], bool), (0, 0), 2, 20
    )
    visited = np.zeros((3, 5), bool)
    for row, col in [(0, 0), (0, 1), (1, 1), (2, 1), (2, 2), (2, 3), (2, 4)]:
        visited[row, col] = True
    positions = np.array([[0, 1], [2, 4]], np.int32)
    return jnp.asarray(visited), jnp.asarray(positions), params


def one_hot_map(cells, shape=(3, 5)) -> np.ndarray:
    out = np.zeros(shape, bool)
    for row, col in cells:
        out[row, col] = True
    return out


def observe_uav(visited, positions, uav, params, cfg):
    """The input of UAV ``uav`` with the current-positions channel."""
    here = env.occupancy(positions, visited)
    return observe(visited, here, positions[uav], params, cfg)


def test_observe_channels_non_square():
    visited, positions, params = scene()
    cfg = TrainConfig(rows=3, cols=5, num_uavs=2)
    obs = jax.jit(observe_uav, static_argnames="cfg")(visited, positions, 0, params, cfg)
    assert obs.shape == (3 * 5 * 3,) and obs.dtype == jnp.bool_
    maps = np.asarray(obs).reshape(3, 5, 3)
    np.testing.assert_array_equal(maps[..., 0], visited)
    np.testing.assert_array_equal(maps[..., 1], one_hot_map([(0, 1), (2, 4)]))
    np.testing.assert_array_equal(maps[..., 2], params.visitable)
    # channels last, row-major: cell (row, col), channel ch is at (row * cols + col) * 3 + ch
    assert bool(obs[(2 * 5 + 4) * 3 + 1]) and not bool(obs[(1 * 5 + 3) * 3 + 2])
    # same input for every UAV without the ego channel (defect 5)
    np.testing.assert_array_equal(observe_uav(visited, positions, 1, params, cfg), obs)


def test_own_drone_map_moves_only_its_own_cell_and_only_when_valid():
    # the published code's copy: UAV at (0, 1) moves to (1, 1); the other UAV's (2, 4) stays set
    frozen = jnp.asarray(one_hot_map([(0, 1), (2, 4), (2, 2)]))  # (2, 2): an older cell held
    moved = own_drone_map(frozen, jnp.asarray([0, 1]), jnp.asarray([1, 1]), jnp.asarray(True))
    np.testing.assert_array_equal(moved, one_hot_map([(1, 1), (2, 4), (2, 2)]))
    stayed = own_drone_map(frozen, jnp.asarray([0, 1]), jnp.asarray([0, 1]), jnp.asarray(False))
    np.testing.assert_array_equal(stayed, frozen)
    # the next map is the OR of the copies of the UAVs that acted
    other = jnp.asarray(one_hot_map([(0, 1), (2, 3), (2, 2)]))
    both = next_drone_map(jnp.stack([moved, other]))
    np.testing.assert_array_equal(both, one_hot_map([(0, 1), (1, 1), (2, 2), (2, 3), (2, 4)]))
    first = next_drone_map(jnp.stack([moved, other]), jnp.asarray([True, False]))
    np.testing.assert_array_equal(first, moved)


def test_visited_channel_marks_holes_from_the_second_step_with_the_switch():
    visited, _, params = scene()
    hole = one_hot_map([(1, 3)])
    cfg = TrainConfig(rows=3, cols=5, num_uavs=2, holes_as_visited=True)
    np.testing.assert_array_equal(visited_channel(visited, 0, params, cfg), visited)
    np.testing.assert_array_equal(visited_channel(visited, 1, params, cfg), visited | hole)
    off = cfg.replace(holes_as_visited=False)
    np.testing.assert_array_equal(visited_channel(visited, 5, params, off), visited)


def test_observe_ego_channel():
    visited, positions, params = scene()
    cfg = TrainConfig(rows=3, cols=5, num_uavs=2, ego_channel=True)
    obs0 = np.asarray(observe_uav(visited, positions, 0, params, cfg))
    obs1 = np.asarray(observe_uav(visited, positions, 1, params, cfg))
    assert obs0.shape == (3 * 5 * 4,)
    maps0, maps1 = obs0.reshape(3, 5, 4), obs1.reshape(3, 5, 4)
    np.testing.assert_array_equal(maps0[..., 3], one_hot_map([(0, 1)]))
    np.testing.assert_array_equal(maps1[..., 3], one_hot_map([(2, 4)]))
    np.testing.assert_array_equal(maps0[..., :3], maps1[..., :3])
    np.testing.assert_array_equal(maps0[..., 1], one_hot_map([(0, 1), (2, 4)]))


@pytest.mark.parametrize("ego", [False, True])
def test_training_input_zeros_exactly_the_visitable_channel(ego):
    visited, positions, params = scene()
    cfg = TrainConfig(rows=3, cols=5, num_uavs=2, ego_channel=ego, train_third_channel="zeros")
    c = cfg.num_channels
    obs = observe_uav(visited, positions, 1, params, cfg)
    got = np.asarray(training_input(obs, cfg)).reshape(3, 5, c)
    want = np.asarray(obs).reshape(3, 5, c).copy()
    assert want[..., 2].any()
    want[..., 2] = False
    np.testing.assert_array_equal(got, want)
    assert got.dtype == np.bool_
    same = training_input(obs, cfg.replace(train_third_channel="mask"))
    np.testing.assert_array_equal(same, obs)


@pytest.mark.parametrize("variant", ["plain", "folded-matmul"])
@pytest.mark.parametrize("head", ["softmax", "linear"])
def test_plain_forward_is_the_folded_network_to_float32_rounding(head, variant):
    """``forward = "plain"`` (flax's two layers, the bench's reference), ``"folded-matmul"`` (the
    fold with a matmul backward) and ``"folded"`` (the XLA fit) are one function: the same
    outputs and loss gradients to float32 rounding, and a fit gives the same weights.

    The fit's weights agree to 5e-5 except where RMSprop amplifies rounding: it divides each
    gradient by its own running magnitude, so a near-zero gradient whose sign rounding flips
    moves its weight by up to a whole step, lr / sqrt(1 - rho) = 3.2e-3, the other way. On an
    AMD EPYC one output bias of the linear head did so (6.2e-3 apart after two epochs) where an
    Intel Xeon agreed to 1e-6. So at most 1% of the weights may differ, each by at most two
    steps per epoch (``assert_weights_agree``)."""
    cfg = TrainConfig(memory_size=10, head=head, forward="folded")
    other = cfg.replace(forward=variant)
    params = random_params(jax.random.key(9), OBS_DIM, cfg.hidden, head)
    x = jax.random.bernoulli(jax.random.key(1), 0.5, (7, OBS_DIM)).astype(jnp.float32)
    np.testing.assert_allclose(
        q_values(params, x, other), q_values(params, x, cfg), rtol=1e-5, atol=1e-6
    )
    y = jax.random.normal(jax.random.key(2), (7, 4)) * (1.0 if head == "softmax" else 100.0)

    def loss(p, c):
        return jnp.mean((q_values(p, x, c) - y) ** 2)

    g_ref, g_other = jax.grad(loss)(params, cfg), jax.grad(loss)(params, other)
    scale = max(float(jnp.max(jnp.abs(leaf))) for leaf in jax.tree.leaves(g_ref))
    chex.assert_trees_all_close(g_other, g_ref, rtol=1e-5, atol=1e-6 * max(scale, 1.0))
    memory = random_memory(303, 10, 7, OBS_DIM)
    state = make_optimizer(cfg).init(params)
    folded_fit, _, loss_f = fit_jit(params, state, memory, jax.random.key(1), cfg)
    other_fit, _, loss_o = fit_jit(params, state, memory, jax.random.key(1), other)
    np.testing.assert_allclose(loss_o, loss_f, rtol=1e-5)
    step = cfg.learning_rate / np.sqrt(1 - cfg.rms_decay)  # one RMSprop step
    assert_weights_agree(other_fit, folded_fit, atol=5e-5, step=2 * cfg.epochs * step * 1.01)
    moved = jax.tree.map(lambda a, b: float(jnp.max(jnp.abs(a - b))), folded_fit, params)
    assert max(jax.tree.leaves(moved)) > 1e-3  # the fit moved the weights: a real comparison
