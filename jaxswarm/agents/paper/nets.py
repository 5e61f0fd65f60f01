"""The paper's Q-network: flatten -> Dense(167, linear) -> Dense(4, softmax | linear).

Keras' defaults are kept where the paper relies on them: Glorot-uniform kernels, zero biases.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from jaxswarm.env.env import NUM_ACTIONS


class QNetwork(nn.Module):
    hidden: int = 167
    head: str = "softmax"  # "softmax" (the paper) or "linear" (a real Q-function)

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        """``x`` (..., obs_dim) float -> Q-values (..., 4)."""
        init = nn.initializers.glorot_uniform()
        h = nn.Dense(self.hidden, kernel_init=init, name="hidden")(x)
        z = nn.Dense(NUM_ACTIONS, kernel_init=init, name="out")(h)
        return jax.nn.softmax(z, axis=-1) if self.head == "softmax" else z


def init_params(key: jax.Array, obs_dim: int, hidden: int, head: str) -> dict:
    return QNetwork(hidden, head).init(key, jnp.zeros((obs_dim,), jnp.float32))


@jax.custom_vjp
def fold(w1: jax.Array, w2: jax.Array) -> jax.Array:
    """``w1 @ w2`` for ``w1`` (obs_dim, hidden), ``w2`` (hidden, 4), with a backward pass built for
    the optimiser that follows: ``dW1 = G W2^T`` is a rank-4 outer product, written as four
    broadcast multiply-adds so XLA fuses it with the elementwise RMSprop update instead of
    materialising the (obs_dim, hidden) gradient through a matmul."""
    return w1 @ w2


def _fold_fwd(w1, w2):
    return w1 @ w2, (w1, w2)


def _fold_bwd(residuals, g):  # g: (obs_dim, 4)
    w1, w2 = residuals
    dw1 = sum(g[:, a, None] * w2[None, :, a] for a in range(w2.shape[-1]))
    return dw1, w1.T @ g


fold.defvjp(_fold_fwd, _fold_bwd)


def collapsed(params: dict, fused: bool = True) -> tuple[jax.Array, jax.Array]:
    """The hidden layer is linear, so without gradients the net is one affine map.

    Returns ``(w (obs_dim, 4), b (4,))`` with ``logits = x @ w + b``; a forward pass that needs no
    gradient costs obs_dim x 4 multiply-adds instead of obs_dim x 167 + 167 x 4. ``fused``: the
    fold's backward is ``fold``'s four multiply-adds; else autodiff's matmul ``G W2^T``.
    """
    hidden, out = params["params"]["hidden"], params["params"]["out"]
    w = (fold if fused else jnp.matmul)(hidden["kernel"], out["kernel"])
    b = hidden["bias"] @ out["kernel"] + out["bias"]
    return w, b


def head_fn(head: str):
    return (lambda z: jax.nn.softmax(z, axis=-1)) if head == "softmax" else (lambda z: z)


def apply_collapsed(params: dict, x: jax.Array, head: str, fused: bool = True) -> jax.Array:
    """``QNetwork.apply`` computed through the collapsed affine map: the same function.

    Gradients flow through the fold too, so ``jax.grad`` yields the plain network's gradients
    without ever forming the ``(n, 167)`` hidden activations: with ``G = x^T dL/dz`` (obs_dim, 4),
    ``dW1 = G W2^T`` and ``dW2 = W1^T G + b1 (sum dL/dz)^T``. A fit on 60 samples of a 9x9 map
    then costs about 1.5 M multiply-adds instead of about 20 M (see ``tests/test_learner.py``
    for the agreement with the plain network).
    """
    w, b = collapsed(params, fused)
    return head_fn(head)(x @ w + b)
