"""The paper's Deep Q-learner, unbatched: inputs, epsilon-greedy, Q targets, the fit.

All functions act on one UAV's view and one network; the training loop vmaps (per-UAV networks)
or scans (one global network, updated by each UAV in turn) over the UAV axis.

The numeric hyperparameters are leaves of ``PaperHParams`` (traced: a sweep vmaps over them and
compiles once); the structural ones (sizes, epochs, switches, RMSprop's ``rho`` and ``eps``) stay
static in ``TrainConfig``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax
from flax import struct

from jaxswarm.agents.common import epsilon_greedy
from jaxswarm.agents.paper import fit_kernel
from jaxswarm.agents.paper import replay as rb
from jaxswarm.agents.paper.config import TrainConfig
from jaxswarm.agents.paper.nets import QNetwork, apply_collapsed
from jaxswarm.env import env
from jaxswarm.env.env import MOVES, NUM_ACTIONS, EnvParams


@struct.dataclass
class PaperHParams:
    """The learner's numeric hyperparameters, float32 scalar leaves (a sweep adds leading axes).

    The reward constants are the task's (``env.EnvParams`` leaves, their one source): copied here
    by ``hparams_from_config`` so that ``train(key, hparams)`` vmaps over them too.
    """

    gamma: jax.Array  # discount of the Bellman target
    learning_rate: jax.Array  # RMSprop step size
    epsilon_start: jax.Array  # exploration rate of the first episode
    epsilon_decay: jax.Array  # epsilon <- max(epsilon_min, epsilon * decay) after each episode
    epsilon_min: jax.Array
    new_cell_reward: jax.Array  # env.step's reward constants (see ``with_rewards``)
    revisit_reward: jax.Array
    invalid_reward: jax.Array

    def with_rewards(self, env_params: EnvParams) -> EnvParams:
        """``env_params`` with these reward constants: the task the learner plays."""
        return env_params.replace(
            new_cell_reward=self.new_cell_reward,
            revisit_reward=self.revisit_reward,
            invalid_reward=self.invalid_reward,
        )


def hparams_from_config(cfg: TrainConfig, env_params: EnvParams) -> PaperHParams:
    """The config's learner values and reward constants (the task's where the config sets none),
    as float32 leaves.

    float32 is what the static Python floats became in the float32 arithmetic before: results
    are bit-identical to closing over the config.
    """

    def f32(x):
        return jnp.asarray(x, jnp.float32)

    return PaperHParams(
        gamma=f32(cfg.gamma),
        learning_rate=f32(cfg.learning_rate),
        epsilon_start=f32(cfg.epsilon_start),
        epsilon_decay=f32(cfg.epsilon_decay),
        epsilon_min=f32(cfg.epsilon_min),
        **{name: f32(value) for name, value in rewards_of(cfg, env_params).items()},
    )


def rewards_of(cfg: TrainConfig, env_params: EnvParams) -> dict[str, jax.Array | float]:
    """The three reward constants: the config's where it sets them, else the task's."""
    names = ("new_cell_reward", "revisit_reward", "invalid_reward")
    return {
        name: getattr(env_params, name) if getattr(cfg, name) is None else getattr(cfg, name)
        for name in names
    }


def task_step_budget(cfg: TrainConfig, env_params: EnvParams) -> int:
    """The task's ``max_steps`` (read on the host); the config must agree where it sets one.

    Raises ``ValueError`` (one line) on a mismatch in the number of UAVs or the budget.
    """
    if env_params.num_uavs != cfg.num_uavs:
        raise ValueError(
            f"task has {env_params.num_uavs} UAVs but the config says num_uavs = {cfg.num_uavs}"
        )
    budget = int(env_params.max_steps)
    if cfg.max_steps is not None and cfg.max_steps != budget:
        raise ValueError(f"task has max_steps = {budget} but the config says {cfg.max_steps}")
    return budget


def q_values(net: dict, x: jax.Array, cfg: TrainConfig) -> jax.Array:
    """The network's output for ``x`` (..., obs_dim) float32: ``cfg.forward = "folded"`` (or
    ``"folded-matmul"``, another backward of the fold) through the folded affine map
    (``nets.apply_collapsed``), ``"plain"`` through flax's two layers. The same function and
    gradients, to float32 rounding. ``"auto"`` is made concrete first (``fit_kernel.concrete``)."""
    cfg = fit_kernel.concrete(cfg)
    if cfg.forward == "plain" or (cfg.forward == "kernel" and x.ndim == 1):
        # one input (acting): x W1 W2 is 4x fewer multiply-adds than forming the fold W1 W2;
        # the kernel's fit folds inside itself
        return QNetwork(cfg.hidden, cfg.head).apply(net, x)
    return apply_collapsed(net, x, cfg.head, fused=cfg.forward == "folded")


def make_optimizer(
    cfg: TrainConfig, learning_rate: jax.Array | float | None = None
) -> optax.GradientTransformation:
    """RMSprop as Keras: ``v <- rho v + (1 - rho) g^2``, ``w <- w - lr g / (sqrt(v) + eps)``.

    ``learning_rate`` (default ``cfg.learning_rate``) may be traced: it only scales the update
    (``-lr * u``, the same float32 product as with a constant), and the state, one ``nu`` per
    weight, does not depend on it. ``rho`` and ``eps`` stay static: ``1 - rho`` folded on the
    host in float64 differs in its last bit from ``1 - rho`` computed in float32.
    """
    lr = cfg.learning_rate if learning_rate is None else learning_rate
    return optax.rmsprop(lr, decay=cfg.rms_decay, eps=cfg.rms_eps, eps_in_sqrt=False)


def observe(
    visited: jax.Array,
    here: jax.Array,
    own: jax.Array,
    env_params: EnvParams,
    cfg: TrainConfig,
) -> jax.Array:
    """One UAV's network input, flattened ``(rows * cols * channels,)`` bool, channels last.

    Channels: ``visited`` (``visited_channel``), the UAV-position map ``here`` (``position_map``
    or the published code's ``drone_map``), the visitable mask, and with ``ego_channel`` the cell
    ``own`` (2,) of the UAV itself. The same maps feed acting, the targets and the fit (the
    published code's fit alone zeroes the third channel: ``training_input``).
    """
    maps = [visited, here, env_params.visitable]
    if cfg.ego_channel:
        maps.append(env.occupancy(own[None], visited))
    return jnp.stack(maps, axis=-1).reshape(-1)


def visited_channel(
    visited: jax.Array, step_count: jax.Array, env_params: EnvParams, cfg: TrainConfig
) -> jax.Array:
    """The visited map as the network sees it at step ``step_count`` of an episode.

    With ``holes_as_visited`` (the published code) every non-visitable cell is marked visited
    from the second step on: its next map is ``actual_visited_map + (1 - environment)``. No effect
    on all-visitable maps; the environment's own ``visited`` (rewards, ``U``, coverage) is never
    changed by it.
    """
    if not cfg.holes_as_visited:
        return visited
    return visited | (~env_params.visitable & (step_count >= 1))


def own_drone_map(
    drone_map: jax.Array, position: jax.Array, moved_to: jax.Array, allowed: jax.Array
) -> jax.Array:
    """One UAV's copy of the published code's position map after its move (defect 4).

    It copies the frozen start-of-step map ``drone_map`` and, only if its move is valid
    (``allowed``), clears its old cell ``position`` and sets its new one ``moved_to``. The other
    UAVs' old cells stay set in the copy, whatever they did this step.
    """
    moved = drone_map.at[position[0], position[1]].set(False)
    moved = moved.at[moved_to[0], moved_to[1]].set(True)
    return jnp.where(allowed, moved, drone_map)


def next_drone_map(copies: jax.Array, acted: jax.Array | None = None) -> jax.Array:
    """The next step's position map: the OR of the UAVs' own copies ``(k, rows, cols)`` (those of
    the UAVs that ``acted``, when given). A cell drops out only when no copy holds it."""
    if acted is not None:
        copies = copies & acted[:, None, None]
    return jnp.any(copies, axis=0)


def training_input(obs: jax.Array, cfg: TrainConfig) -> jax.Array:
    """What the fit sees. ``train_third_channel="zeros"``: the published code's ``fit`` gets zeros
    in the visitable channel (defect 3), while acting and both target predictions use the
    visitable map (``fit`` computes its targets from the stored inputs, then zeroes them)."""
    if cfg.train_third_channel == "mask":
        return obs
    channel = jnp.arange(obs.shape[-1]) % cfg.num_channels
    return obs & (channel != 2)


def allowed_actions(position: jax.Array, env_params: EnvParams) -> jax.Array:
    """``(4,)`` bool: moves that stay on the grid and land on a visitable cell."""
    target = position + jnp.asarray(MOVES)  # (4, 2)
    rows, cols = env_params.rows, env_params.cols
    inside = (target[:, 0] >= 0) & (target[:, 0] < rows) & (target[:, 1] >= 0)
    inside &= target[:, 1] < cols
    row_c, col_c = jnp.clip(target[:, 0], 0, rows - 1), jnp.clip(target[:, 1], 0, cols - 1)
    return inside & env_params.visitable[row_c, col_c]


def select_action(
    key: jax.Array, q: jax.Array, epsilon: jax.Array, allowed: jax.Array | None
) -> jax.Array:
    """Epsilon-greedy over ``q`` (4,) (``agents.common.epsilon_greedy``); restricted to
    ``allowed`` moves when given."""
    return epsilon_greedy(key, q, epsilon, allowed)


def td_targets(
    q_obs: jax.Array,
    q_next: jax.Array,
    action: jax.Array,
    reward: jax.Array,
    terminal: jax.Array,
    cfg: TrainConfig,
    gamma: jax.Array | float | None = None,
) -> jax.Array:
    """Regression targets ``(n, 4)``: the network's own prediction, the taken action's entry set
    to ``r + gamma * best``; ``best`` is ``max Q(s')`` or, as the published code (and the paper's
    Eq. 1) write, the *index* ``argmax Q(s')``; zero after a terminal transition if enabled.
    ``gamma`` (default ``cfg.gamma``) may be traced."""
    gamma = cfg.gamma if gamma is None else gamma
    if cfg.target == "max":
        best = jnp.max(q_next, axis=-1)
    else:
        best = jnp.argmax(q_next, axis=-1).astype(q_next.dtype)
    discounted = gamma * best
    if cfg.terminal_targets:
        # zeroed after the product, not before: the same numbers (gamma >= 0), and the select
        # between the product and the sum keeps XLA's CPU backend from fusing them into one FMA
        # when gamma is traced, which it does not do with a constant: bit-identical either way
        discounted = jnp.where(terminal, 0.0, discounted)
    y = reward + discounted
    taken = jax.nn.one_hot(action, NUM_ACTIONS, dtype=jnp.bool_)
    return jnp.where(taken, y[..., None], q_obs)


def fit(
    net: dict,
    opt_state: optax.OptState,
    memory: rb.Replay,
    key: jax.Array,
    cfg: TrainConfig,
    hparams: PaperHParams | None = None,
) -> tuple[dict, optax.OptState, jax.Array]:
    """The update after one action: targets for the whole memory once, then ``epochs`` epochs of
    minibatch RMSprop on the mean squared error (Keras' ``fit``: mean over outputs and batch).
    The memory holds the inputs as acted on; targets are predicted from them, and the fit's
    inputs are ``training_input`` of them (zeros in the visitable channel: the published code).

    With ``memory_size <= batch_size`` (the paper: 60 <= 63) each epoch is one full batch, so the
    random order of the samples cannot change the result and is skipped.
    ``hparams`` gives gamma and the learning rate (traced); without it they are the config's.
    Returns ``(net, opt_state, loss of the last batch)``.
    """
    gamma = None if hparams is None else hparams.gamma
    cfg = fit_kernel.concrete(cfg)
    if cfg.forward == "kernel":
        learning_rate = cfg.learning_rate if hparams is None else hparams.learning_rate
        return fit_kernel.fit(
            net, opt_state, memory, cfg, cfg.gamma if gamma is None else gamma, learning_rate
        )
    optimizer = make_optimizer(cfg, None if hparams is None else hparams.learning_rate)
    obs = memory.obs.astype(jnp.float32)  # (capacity, obs_dim): the inputs as acted on
    next_obs = memory.next_obs.astype(jnp.float32)
    both = q_values(net, jnp.concatenate([obs, next_obs]), cfg)
    q_obs, q_next = jnp.split(both, 2)
    targets = jax.lax.stop_gradient(
        td_targets(q_obs, q_next, memory.action, memory.reward, memory.terminal, cfg, gamma)
    )
    if cfg.train_third_channel == "zeros":  # the fit alone sees zeros there (defect 3)
        obs = training_input(memory.obs, cfg).astype(jnp.float32)
    capacity = memory.capacity
    slot_valid = rb.valid(memory).astype(jnp.float32)

    def batch_loss(params, x, y, weight):
        per_sample = jnp.mean((q_values(params, x, cfg) - y) ** 2, axis=-1)
        return jnp.sum(per_sample * weight) / jnp.maximum(jnp.sum(weight), 1.0)

    def batch_step(net, opt_state, x, y, weight, last_loss, may_be_empty=True):
        loss, grads = jax.value_and_grad(batch_loss)(net, x, y, weight)
        updates, new_opt = optimizer.update(grads, opt_state, net)
        new = (optax.apply_updates(net, updates), new_opt, loss)
        if may_be_empty:  # Keras makes no step (and reports no loss) for a batch it lacks
            has_data = jnp.sum(weight) > 0
            old = (net, opt_state, last_loss)
            new = jax.tree.map(lambda a, b: jnp.where(has_data, a, b), new, old)
        return new

    loss = jnp.zeros(())
    num_batches = -(-capacity // cfg.batch_size)
    for epoch in range(cfg.epochs):
        if num_batches == 1:
            # the memory holds at least the transition just pushed: never an empty batch
            net, opt_state, loss = batch_step(net, opt_state, obs, targets, slot_valid, loss, False)
            continue
        # Valid samples first, in a random order, then the empty slots; cut into batches.
        noise = jax.random.uniform(jax.random.fold_in(key, epoch), (capacity,))
        order = jnp.argsort(jnp.where(slot_valid > 0, noise, 2.0))
        padded = jnp.pad(order, (0, num_batches * cfg.batch_size - capacity))
        for b in range(num_batches):
            position = b * cfg.batch_size + jnp.arange(cfg.batch_size)
            rows = padded[position]
            weight = ((position < memory.size) & (position < capacity)).astype(jnp.float32)
            net, opt_state, loss = batch_step(
                net, opt_state, obs[rows], targets[rows], weight, loss
            )
    return net, opt_state, loss
