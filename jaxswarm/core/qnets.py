"""The PQN learner's Q-network: an MLP with LayerNorm + ReLU on a UAV's flattened view.

LayerNorm is what lets PQN drop the target network (Gallici et al. 2025, section 4).
"""

from __future__ import annotations

import flax.linen as nn
import jax

from jaxswarm.core.env import NUM_ACTIONS


class QMLP(nn.Module):
    width: int = 256
    depth: int = 2

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        """``obs`` (..., obs_size) float32 -> Q-values (..., 4)."""
        x = obs
        for _ in range(self.depth):
            x = nn.Dense(self.width)(x)
            x = nn.LayerNorm()(x)
            x = nn.relu(x)
        return nn.Dense(NUM_ACTIONS)(x)
