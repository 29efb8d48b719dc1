"""Actor and critic MLPs (baselines' HER architecture)."""

from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax.numpy as jnp


class Actor(nn.Module):
  """pi(o, g) = max_u * tanh(MLP([o, g]))."""
  action_size: int
  hidden: Sequence[int] = (256, 256, 256)
  max_u: float = 1.0

  @nn.compact
  def __call__(self, o, g):
    x = jnp.concatenate([o, g], -1)
    for h in self.hidden:
      x = nn.relu(nn.Dense(h)(x))
    return self.max_u * jnp.tanh(nn.Dense(self.action_size)(x))


class Critic(nn.Module):
  """Q(o, g, u) = MLP([o, g, u / max_u]); with layer_norm, each hidden layer is normalised
  before its ReLU (the critic regularisation of large-batch off-policy recipes)."""
  hidden: Sequence[int] = (256, 256, 256)
  max_u: float = 1.0
  layer_norm: bool = False

  @nn.compact
  def __call__(self, o, g, u):
    x = jnp.concatenate([o, g, u / self.max_u], -1)
    for h in self.hidden:
      x = nn.Dense(h)(x)
      if self.layer_norm:
        x = nn.LayerNorm()(x)
      x = nn.relu(x)
    return nn.Dense(1)(x)[..., 0]
