"""``paper.fit`` as one C++ kernel (``forward = "kernel"``): ``jaxswarm/kernels/paper_fit.cc``.

The same computation as ``paper.fit`` with ``forward = "folded"`` and the whole memory in one
batch (``memory_size <= batch_size``, as the paper's 60 <= 63): the targets from the network
before the fit, then ``epochs`` RMSprop steps, each through the folded affine map. XLA runs the
folded fit as about 66 kernels per call (9x9, 3 UAVs: 704 launches per agent-step against 639
with this one); this is one loop nest. Its rounding differs
from XLA's (other summation orders), so it is another ``forward`` value, not a replacement:
``tests/test_fit_kernel.py`` bounds the difference, and the committed rows made with the XLA fit
say ``forward = "folded"`` in their sweep files.

The default, ``forward = "auto"``, is this kernel wherever it can run (a CPU, a C++ compiler,
``jax.ffi``, the memory in one batch) and ``"folded"`` elsewhere: ``resolve_forward`` decides,
once per process, before anything is traced, and says why when it falls back.

vmap (seeds, per-UAV networks) passes the batch to the kernel, which loops over it.
"""

from __future__ import annotations

import functools
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxswarm.agents.paper import replay as rb
from jaxswarm.agents.paper.config import TrainConfig
from jaxswarm.kernels import build

_LAYERS = (("hidden", "kernel"), ("hidden", "bias"), ("out", "kernel"), ("out", "bias"))


FALLBACK = "folded"  # what "auto" runs where the kernel cannot: the same learner, XLA's rounding


@functools.cache
def kernel_unavailable() -> str | None:
    """Why this process cannot run the kernel (no compiler, no ``jax.ffi``, a failed build), or
    None once it is built and registered. Tried once per process (``cache_clear`` to retry)."""
    try:
        build.register("paper_fit")
    except build.KernelBuildError as error:
        return error.reason
    return None


def resolve_forward(
    cfg: TrainConfig, platform: str | None = None
) -> tuple[TrainConfig, str | None]:
    """``cfg`` with ``forward = "auto"`` made concrete for ``platform`` (default: JAX's default
    backend), and one line saying what it chose and why; any other value is returned as it is,
    with None.
    "auto" is ``"kernel"`` where the kernel can run, else ``"folded"`` (``FALLBACK``)."""
    if cfg.forward != "auto":
        return cfg, None
    platform = platform or jax.default_backend()
    if platform != "cpu":
        reason = f"the fit kernel runs on CPUs, and this run is on a {platform}"
    elif cfg.memory_size > cfg.batch_size:
        reason = (
            f"the fit kernel fits the memory in one batch, and memory_size ({cfg.memory_size}) "
            f"> batch_size ({cfg.batch_size})"
        )
    else:
        reason = kernel_unavailable()
    if reason is None:
        return cfg.replace(forward="kernel"), "forward: kernel (auto: the fit as one C++ kernel)"
    note = (
        f"forward: {FALLBACK} (auto, without the fit kernel: {reason}); the same learner, "
        "rounded as XLA rounds it"
    )
    return cfg.replace(forward=FALLBACK), note


@functools.cache
def _warn_once(note: str) -> None:
    warnings.warn(note, stacklevel=3)


def concrete(cfg: TrainConfig) -> TrainConfig:
    """``resolve_forward`` for library callers (``train.make_stages``, ``paper``). Where the
    kernel cannot be built on a CPU it warns once per process (on an accelerator, or with a
    memory larger than a batch, "folded" is simply the choice)."""
    resolved, note = resolve_forward(cfg)
    fell_back = cfg.forward == "auto" and resolved.forward != "kernel"
    if fell_back and cfg.memory_size <= cfg.batch_size and jax.default_backend() == "cpu":
        _warn_once(note)
    return resolved


def bits_free_of_vmap(cfg: TrainConfig) -> bool:
    """Whether a run's bits are the same with its seeds vmapped in blocks of any width, one
    included, or not vmapped at all: true of the kernel, which loops over whatever batch XLA
    hands it (tests/test_fit_kernel.py), not of XLA's fits, whose batched matmuls round
    differently. Where true, ``devices.map_blocks`` may play a block of one seed unvmapped."""
    return concrete(cfg).forward == "kernel"


def _rms_state(opt_state: optax.OptState) -> optax.ScaleByRmsState:
    state = opt_state[0]
    if not isinstance(state, optax.ScaleByRmsState) or any(
        jax.tree.leaves(rest) for rest in opt_state[1:]
    ):
        raise TypeError("fit_kernel expects the state of optax.rmsprop without momentum")
    return state


def fit(
    net: dict,
    opt_state: optax.OptState,
    memory: rb.Replay,
    cfg: TrainConfig,
    gamma: jax.Array | float,
    learning_rate: jax.Array | float,
) -> tuple[dict, optax.OptState, jax.Array]:
    """``paper.fit`` (one batch) by the kernel; returns ``(net, opt_state, loss)``."""
    target = build.register("paper_fit")
    params = net["params"]
    nu = _rms_state(opt_state).nu["params"]
    weights = [params[layer][leaf] for layer, leaf in _LAYERS]
    moments = [nu[layer][leaf] for layer, leaf in _LAYERS]
    if any(x.dtype != jnp.float32 for x in weights + moments):
        raise TypeError("fit_kernel computes in float32: the network and its moments must be")
    scalars = [jnp.asarray(gamma, jnp.float32), jnp.asarray(learning_rate, jnp.float32)]
    operands = [
        *weights,
        *moments,
        memory.obs,
        memory.next_obs,
        memory.action,
        memory.reward,
        memory.terminal,
        memory.size,
        *scalars,
    ]
    shapes = [jax.ShapeDtypeStruct(x.shape, x.dtype) for x in weights + moments]
    shapes.append(jax.ShapeDtypeStruct((), jnp.float32))
    call = jax.ffi.ffi_call(
        target, shapes, vmap_method="broadcast_all", input_output_aliases={i: i for i in range(8)}
    )
    rho = float(cfg.rms_decay)
    *new, loss = call(
        *operands,
        rho=np.float32(rho),
        one_minus_rho=np.float32(1 - rho),
        eps=np.float32(cfg.rms_eps),
        epochs=np.int64(cfg.epochs),
        softmax=cfg.head == "softmax",
        target_max=cfg.target == "max",
        terminal_targets=bool(cfg.terminal_targets),
        zero_channel_of=np.int64(cfg.num_channels if cfg.train_third_channel == "zeros" else 0),
    )
    new_params = {layer: {} for layer, _ in _LAYERS}
    new_nu = {layer: {} for layer, _ in _LAYERS}
    for (layer, leaf), w, v in zip(_LAYERS, new[:4], new[4:], strict=True):
        new_params[layer][leaf] = w
        new_nu[layer][leaf] = v
    state = _rms_state(opt_state)._replace(nu={"params": new_nu})
    return {"params": new_params}, (state, *opt_state[1:]), loss
