"""The PQN learner's Q-network: an MLP with LayerNorm + ReLU on a UAV's flattened view.

LayerNorm is what lets PQN drop the target network (Gallici et al. 2025, section 4).

With ``prior_scale > 0`` the Q-values are the MLP's plus ``prior_scale`` times the frontier
guide's four flags read from the observation (``views.guide_q``): a fixed, documented action
prior, and learning fits the correction to it (residual Q-learning). The targets bootstrap from
the same sum. ``prior_moves = "flagged"`` raises every flagged move, so the untrained network
moves toward the nearest unvisited cell but its (random) MLP breaks the ties between flagged
moves, which are about half of a field's steps; ``"heuristic"`` raises only the first flagged
move in ``env.MOVES`` order (``views.first_flag``), so the untrained network is the
nearest-frontier heuristic itself, tie-breaks included; ``"heuristic-alone"`` is
``"heuristic"`` for a UAV that sees no other UAV (``views.sees_others``: a one-UAV task) and
``"flagged"`` in a team, where the MLP's tie-breaks are what spread the UAVs apart.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from jaxswarm.env import views
from jaxswarm.env.env import NUM_ACTIONS


class QMLP(nn.Module):
    width: int = 256
    depth: int = 2
    prior_scale: float = 0.0  # > 0: add prior_scale x the guide's flags (needs view.guide)
    view: views.ViewSpec | None = None  # where the guide's flags sit in the observation
    # "flagged": every flagged move; "heuristic": the first one; "heuristic-alone": the first one
    # for a UAV that sees no other, every flagged one in a team
    prior_moves: str = "flagged"

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        """``obs`` (..., obs_size) float32 -> Q-values (..., 4)."""
        x = obs
        for _ in range(self.depth):
            x = nn.Dense(self.width)(x)
            x = nn.LayerNorm()(x)
            x = nn.relu(x)
        q = nn.Dense(NUM_ACTIONS)(x)
        if self.prior_scale:
            flags = views.guide_q(self.view, obs)
            if self.prior_moves == "heuristic":
                flags = views.first_flag(flags)
            elif self.prior_moves == "heuristic-alone":
                alone = ~views.sees_others(self.view, obs)
                flags = jnp.where(alone[..., None], views.first_flag(flags), flags)
            q = q + self.prior_scale * flags
        return q
