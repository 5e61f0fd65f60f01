"""The paper's learner's cost per agent-step, counted by hand: FLOPs and bytes moved."""

from __future__ import annotations

from jaxswarm.config import TrainConfig
from jaxswarm.env.env import NUM_ACTIONS

F32 = 4  # bytes


def flops_per_agent_step(rows: int, cols: int, cfg: TrainConfig) -> dict[str, float]:
    """Analytic cost of one agent-step (one action + one fit) of the paper's learner.

    ``D = rows * cols * channels``, ``H = hidden``, ``A = 4``, ``M = memory_size``, ``E = epochs``;
    a multiply-add is 2 FLOPs; RMSprop is counted as 10 FLOPs per parameter and update.

    - ``paper``: the plain network, forward ``F = 2 (D H + H A)`` per sample: 1 forward to act,
      2 M forwards for the targets (obs and next_obs of the whole memory), E epochs of forward +
      backward (backward = 2 forward) over the memory: ``F (1 + 2 M + 3 E M)`` + RMSprop.
    - ``executed``: the collapsed network of ``network.py`` as written (XLA may merge the folds
      that see the same parameters): a fold ``W1 @ W2`` (``D H A`` MACs) for acting, for the
      targets and for each epoch's forward; per sample ``D A`` MACs forward; per epoch backward
      ``G = X^T dZ`` (``M D A``), ``dW1 = G W2^T`` (``D H A``), ``dW2 = W1^T G`` (``D H A``).
    - ``bytes``: parameter + RMSprop-state traffic, ``W1``-sized (``D H`` f32) arrays only: 2 reads
      (folds to act and for targets) + per epoch 6 (fold, ``W1^T G``, RMSprop reads ``W1`` and
      ``nu`` and writes both; ``dW1`` fused into the update), plus reading the bool replay memory
      (``2 M D`` bytes).

    With ``cfg.forward == "kernel"`` (concrete: "auto" counts as the XLA fit as written),
    ``executed`` and ``bytes`` are the fit kernel's own (``kernels/paper_fit.cc``): its first
    epoch runs on the targets' fold and, unless the fit zeroes an input channel
    (``train_third_channel = "zeros"``), on the targets' forward of the inputs; per epoch one
    pass reads and writes ``W1`` and ``nu`` while forming ``dW2``, and a fold follows every
    epoch but the last: 2 + 4 E + (E - 1) ``W1``-sized arrays move. Both are dense counts: the
    kernel also skips the sqrt and divide of the ``W1`` rows whose input no sample sets, which
    depends on the data, so for it they are an upper bound.
    """
    d = rows * cols * cfg.num_channels
    h, a, m, e = cfg.hidden, NUM_ACTIONS, cfg.memory_size, cfg.epochs
    params = d * h + h + h * a + a
    rmsprop = 10.0 * params * e
    forward = 2.0 * (d * h + h * a)
    paper = forward * (1 + 2 * m + 3 * e * m) + rmsprop
    fold = d * h * a + h * a  # MACs: W1 @ W2 and b1 @ W2
    macs = fold + d * a  # act
    macs += fold + 2 * m * d * a  # targets
    if cfg.forward == "kernel":
        shared = 0 if cfg.train_third_channel == "zeros" else 1  # the targets' forward reused
        macs += e * (m * d * a + 2 * d * h * a)  # epochs: G, dW1 and dW2
        macs += (e - shared) * m * d * a + (e - 1) * fold  # the other forwards and folds
        arrays = 2 + 4 * e + (e - 1)
    else:
        macs += e * (fold + m * d * a + m * d * a + 2 * d * h * a)  # epochs: fwd, G, dW1, dW2
        arrays = 2 + 6 * e
    executed = 2.0 * macs + rmsprop
    traffic = arrays * d * h * F32 + 2 * m * d
    return {
        "obs_dim": d,
        "params": params,
        "paper_flops": paper,
        "executed_flops": executed,
        "bytes": float(traffic),
        "working_set_bytes": float(3 * params * F32),  # params, nu, gradient
    }


def cost_of(record: dict) -> dict[str, float]:
    """``flops_per_agent_step`` of a record's map and the ``forward`` that ran (a record without
    the key ran the XLA fit)."""
    rows, cols = map(int, record["map"].split("x"))
    return flops_per_agent_step(rows, cols, TrainConfig(forward=record.get("forward", "folded")))
